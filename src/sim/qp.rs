//! The runner for `Qp` laws, min ½ mᵀHm + θᵀFᵀm s.t. G m ≤ w + S θ, one per worker and
//! controller, set up once. Per controller step, in order:
//!
//! 1. **Unconstrained shortcut.** m_u = −H⁻¹F θ (the gain −H⁻¹F precomputed once per law, all
//!    moves, not only the applied ones). If G m_u ≤ w + S θ holds in floating point it is
//!    applied and Clarabel is not called: for a strictly convex QP a feasible unconstrained
//!    minimiser is *the* minimiser. The test has no slack allowance (tolerance 0): the
//!    decision is then exact up to the rounding of m_u itself, and a borderline step (a
//!    constraint active with a zero multiplier) goes to Clarabel and the polish, which return
//!    the same point to rounding. Where θ makes m_u not finite the comparison fails and the
//!    step goes to Clarabel as before. The products with θ (S θ, U θ, and F θ and the
//!    certificate's scales on the later routes) fold only its nonzero entries — x_ref is zero
//!    in every GLA study, and w and the preview are zero outside the gust — with the same
//!    bits as the full products (see `gemv`): in `callgrind`, `bench qp gla_nominal` runs 58%
//!    fewer instructions in them (11.7e9 → 4.9e9).
//! 2. **Warm start** ([`WarmStart`], [`QpSolver::solve_warm`]; after the explicit partition
//!    when there is one). The lane's last certified active set, corrected and certified by
//!    the polish's active-set steps ([`polish::Polisher::solve_from`]): in MPC the active set
//!    rarely changes from one step to the next (`gla_nominal`'s `mpc_lqg_du3_qp`, counted once
//!    with a scratch harness: 26 040 of 26 084 Clarabel calls had the previous call's set),
//!    and this costs a KKT solve and the certificate (22 µs median there, `bench qp`) instead
//!    of an interior-point solve (150–180 µs at the default settings).
//! 3. **Clarabel.** Only q = F θ and b = w + S θ change (`update_q` / `update_b`, which need
//!    presolve off).
//! 4. **Polish** ([`polish`]): the active set guessed from Clarabel's duals and slacks, its KKT
//!    system solved directly, the candidate accepted only with a KKT certificate; a rejected
//!    polish applies the interior-point answer and is counted. The applied moves then do not
//!    depend on Clarabel's tolerance.
//!
//! A solve that does not return a solution is counted, and the caller holds the previous
//! command: data, never a panic.

pub mod polish;

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

use std::sync::Arc;

use crate::control::QpLaw;
use crate::control::explicit::{ExplicitLaw, Learner, RegionBuilder};
use polish::Polisher;
use std::collections::HashMap;

/// Settings of the online MPC QPs.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSettings {
    /// Iteration limit (Clarabel default 200).
    pub max_iter: u32,
    /// Absolute and relative gap / feasibility tolerance (default 1e-6; Clarabel's own
    /// default is 1e-8). Clarabel only has to reveal the active set: the polish then solves
    /// its KKT system directly and certifies it, so with `polish` the applied moves do not
    /// carry this tolerance (see the module doc).
    pub tolerance: f64,
    /// Clarabel's iterative refinement of each KKT solve (default false). Off, a solve is one
    /// LDL back-substitution; the interior-point iterations stay the same on the shipped QPs
    /// (`bench qp`), and the polish makes the answer exact.
    pub refinement: bool,
    /// Polish every interior-point answer on its active set (default true; false applies
    /// Clarabel's answer as it is, so the moves carry its tolerance).
    pub polish: bool,
    /// Apply the unconstrained minimiser without calling Clarabel when it is feasible
    /// (default true; false sends every step to Clarabel, for comparisons).
    pub unconstrained_shortcut: bool,
    /// Before Clarabel, try the lane's last certified active set ([`WarmStart`]; default
    /// true; false sends those steps to Clarabel, for comparisons).
    pub warm_start: bool,
}

impl Default for QpSettings {
    fn default() -> Self {
        QpSettings {
            max_iter: 200,
            tolerance: 1e-6,
            refinement: false,
            polish: true,
            unconstrained_shortcut: true,
            warm_start: true,
        }
    }
}

/// How one step's command was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpRoute {
    /// The unconstrained minimiser was feasible; Clarabel was not called.
    Unconstrained,
    /// θ lay in a stored region of the explicit partition (its index, ≥ 1: region 0 is the
    /// unconstrained law, served by the shortcut); Clarabel was not called.
    Explicit(usize),
    /// The lane's last certified active set ([`WarmStart`]), corrected and certified by the
    /// polish's active-set steps; Clarabel was not called.
    Warm,
    /// Clarabel, then a polish that passed its certificate (also from an iterate that
    /// stopped short of Clarabel's own tolerances).
    Polished,
    /// Clarabel's answer as it is: the polish was rejected (a counted fallback).
    PolishRejected(polish::Rejection),
    /// Clarabel's answer as it is, polish switched off.
    InteriorPoint,
    /// Clarabel returned no solution and none could be certified from its last iterate (the
    /// command is left untouched).
    Failed,
}

/// Result of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpStep {
    /// How the command was found.
    pub route: QpRoute,
    /// Interior-point iterations (0 for the shortcut; a retry's included).
    pub iterations: u32,
    /// Whether the solve was retried on a solver set up for this step's data.
    pub retried: bool,
    /// Wall time of the Clarabel call and its polish (µs; 0 for the shortcut, which is not
    /// timed).
    pub time_us: f64,
}

impl QpStep {
    /// Whether a command was written.
    pub fn solved(&self) -> bool {
        self.route != QpRoute::Failed
    }

    /// Whether Clarabel was called.
    pub fn called_clarabel(&self) -> bool {
        !matches!(self.route, QpRoute::Unconstrained | QpRoute::Explicit(_) | QpRoute::Warm)
    }
}

/// A reusable solver for one `QpLaw`.
pub struct QpSolver {
    solver: DefaultSolver<f64>,
    /// P (upper triangle of H), A = G, the cones and Clarabel's settings: a retry sets up a
    /// solver for one step's data from them.
    p: CscMatrix<f64>,
    a: CscMatrix<f64>,
    cones: Vec<SupportedConeT<f64>>,
    clarabel: DefaultSettings<f64>,
    law: QpLaw,
    settings: QpSettings,
    /// −H⁻¹F (nm × nθ): the unconstrained minimiser per θ.
    unconstrained_gain: DMatrix<f64>,
    /// |H| |U|, |F| and |S| (U = −H⁻¹F): the rounding scales of H m_u + q and of b.
    abs_hu: DMatrix<f64>,
    abs_f: DMatrix<f64>,
    abs_s: DMatrix<f64>,
    polisher: Polisher,
    q: DVector<f64>,
    b: DVector<f64>,
    m_u: DVector<f64>,
    /// The last applied moves (all nm).
    m: DVector<f64>,
    /// The multipliers that go with them (see [`Self::multipliers`]).
    lambda: DVector<f64>,
    /// G row-major (the shortcut's feasibility test reads it row by row).
    g_rows: Vec<f64>,
    /// Whether S, F and |H| |U| are finite: the products with θ may then leave out θ's
    /// zeros (see [`gemv`]).
    skip_zeros: bool,
    /// The columns of θ the products fold at this step: its nonzero entries with
    /// `skip_zeros`, all of them otherwise.
    theta_cols: Vec<usize>,
    /// |θ| and the certificate's rounding scales of q and b (see `polish::Instance`), and a
    /// scratch vector of nm.
    abs_theta: DVector<f64>,
    q_terms: DVector<f64>,
    b_terms: DVector<f64>,
    scratch: DVector<f64>,
    /// The explicit partition searched after the shortcut, frozen or being learned.
    partition: Partition,
    /// The regions' laws, for the applied move of a polished step.
    builder: RegionBuilder,
    /// Per certified active set met so far, its applied law (gain rows, nu × nθ row-major,
    /// and offset), or None for a dependent set. A cache: each entry depends only on its key,
    /// so answers never depend on what the worker solved before.
    laws: HashMap<Vec<usize>, Option<AppliedLaw>>,
}

/// Working-set corrections a warm start may take before the step goes to Clarabel (a
/// neighbouring θ's active set is usually right or one row off; the polish of a Clarabel
/// answer may take more).
pub const WARM_CORRECTIONS: usize = 4;

/// One lane's warm start: the rows with a positive multiplier at its last certified step,
/// sorted (empty before its first). It belongs to the lane, not to the worker's solver, so a
/// lane's answers never depend on which lanes the worker solved before; a certified warm
/// step is the minimiser and applies its active set's law, the bits a Clarabel step that
/// certifies the same set applies.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WarmStart(Vec<usize>);

/// An active set's law for the applied inputs: gain rows (nu × nθ, row-major) and offsets.
type AppliedLaw = (Vec<f64>, Vec<f64>);

/// What a solver searches between the shortcut and Clarabel.
#[derive(Debug, Clone)]
enum Partition {
    /// Nothing: every constrained step goes to Clarabel.
    None,
    /// A built partition (read only: answers never depend on what was solved before).
    Frozen(Arc<ExplicitLaw>),
    /// A pilot run's partition, growing with each certified Clarabel step.
    Learning(Box<Learner>),
}

/// −H⁻¹F (nm × nθ), the unconstrained minimiser per θ, exactly as the solver forms it (the
/// GPU kernel's shortcut applies the same matrix); None when H is not positive definite.
pub fn unconstrained_gain(law: &QpLaw) -> Option<DMatrix<f64>> {
    law.h.clone().cholesky().map(|c| -c.solve(&law.f))
}

fn dense_to_csc(
    rows: usize,
    cols: usize,
    get: impl Fn(usize, usize) -> f64,
    upper_only: bool,
) -> CscMatrix<f64> {
    let (mut ii, mut jj, mut vv) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..cols {
        for i in 0..rows {
            if upper_only && i > j {
                continue;
            }
            let v = get(i, j);
            // Keep the Hessian's upper triangle dense so its pattern never changes; drop exact
            // zeros of the constraint matrix (it is never updated).
            if upper_only || v != 0.0 {
                ii.push(i);
                jj.push(j);
                vv.push(v);
            }
        }
    }
    CscMatrix::new_from_triplets(rows, cols, ii, jj, vv)
}

impl QpSolver {
    /// Sets the solver up for `law` (at θ = 0). Errors when Clarabel refuses the data or the
    /// Hessian is not positive definite (the shortcut and the polish need a strictly convex
    /// QP; the MPC design already guarantees one).
    pub fn new(law: &QpLaw, settings: &QpSettings) -> Result<Self, String> {
        let nm = law.h.nrows();
        let nc = law.g.nrows();
        let chol = law.h.clone().cholesky().ok_or("the QP Hessian is not positive definite")?;
        let unconstrained_gain =
            unconstrained_gain(law).ok_or("the QP Hessian is not positive definite")?;
        let polisher = Polisher::new(&chol.l(), &law.g)
            .ok_or("the QP Hessian's Cholesky factor is singular")?;
        if !unconstrained_gain.iter().all(|v| v.is_finite()) {
            return Err("the QP's unconstrained minimiser is not finite".into());
        }
        let p = dense_to_csc(nm, nm, |i, j| law.h[(i, j)], true);
        let a = dense_to_csc(nc, nm, |i, j| law.g[(i, j)], false);
        let q = vec![0.0; nm];
        let b: Vec<f64> = law.w.iter().copied().collect();
        let cones = vec![SupportedConeT::NonnegativeConeT(nc)];
        let clarabel = DefaultSettings {
            verbose: false,
            presolve_enable: false,
            max_iter: settings.max_iter,
            tol_gap_abs: settings.tolerance,
            tol_gap_rel: settings.tolerance,
            tol_feas: settings.tolerance,
            iterative_refinement_enable: settings.refinement,
            ..DefaultSettings::default()
        };
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, clarabel.clone())
            .map_err(|e| e.to_string())?;
        let abs_hu = law.h.abs() * unconstrained_gain.abs();
        let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
        let skip_zeros = finite(&law.s) && finite(&law.f) && finite(&abs_hu);
        Ok(QpSolver {
            solver,
            p,
            a,
            cones,
            clarabel,
            law: law.clone(),
            settings: settings.clone(),
            unconstrained_gain,
            abs_hu,
            abs_f: law.f.abs(),
            abs_s: law.s.abs(),
            polisher,
            q: DVector::zeros(nm),
            b: DVector::from_vec(b),
            m_u: DVector::zeros(nm),
            m: DVector::zeros(nm),
            lambda: DVector::zeros(nc),
            g_rows: (0..nc)
                .flat_map(|i| law.g.row(i).iter().copied().collect::<Vec<_>>())
                .collect(),
            skip_zeros,
            theta_cols: Vec::with_capacity(law.f.ncols()),
            abs_theta: DVector::zeros(law.f.ncols()),
            q_terms: DVector::zeros(nm),
            b_terms: DVector::zeros(nc),
            scratch: DVector::zeros(nm),
            partition: Partition::None,
            builder: RegionBuilder::new(law).ok_or("the QP Hessian is not positive definite")?,
            laws: HashMap::new(),
        })
    }

    /// Searches `law`'s regions after the shortcut (before Clarabel); `None` leaves the solver
    /// online.
    pub fn with_explicit(mut self, law: Option<Arc<ExplicitLaw>>) -> Self {
        self.partition = law.map_or(Partition::None, Partition::Frozen);
        self
    }

    /// Learns the regions of the active sets its Clarabel steps certify (a pilot run).
    pub fn learning(mut self) -> Result<Self, String> {
        let l = Learner::new(&self.law).ok_or("the QP Hessian is not positive definite")?;
        self.partition = Partition::Learning(Box::new(l));
        Ok(self)
    }

    /// The learner of a pilot run (None for other solvers).
    pub fn into_learner(self) -> Option<Learner> {
        match self.partition {
            Partition::Learning(l) => Some(*l),
            _ => None,
        }
    }

    /// All moves of the last step that wrote a command (nm): the unconstrained minimiser
    /// after a shortcut step, the polish's KKT solution after a polished one (whose applied
    /// command is its active set's affine law: the same point to rounding), Clarabel's answer
    /// otherwise; not updated by a step an explicit region served.
    pub fn moves(&self) -> &DVector<f64> {
        &self.m
    }

    /// The multipliers (one per constraint row) certified with the last polished step; zero
    /// after a shortcut step (no constraint active), not meaningful after any other route.
    pub fn multipliers(&self) -> &DVector<f64> {
        &self.lambda
    }

    /// Solves at θ and writes the first move into `u`. On failure `u` is left untouched.
    /// No warm start (see [`Self::solve_warm`]).
    pub fn solve(&mut self, theta: &DVector<f64>, u: &mut DVector<f64>) -> QpStep {
        self.solve_warm(theta, u, &mut WarmStart::default())
    }

    /// [`Self::solve`] for a lane that carries its `warm` start: after the shortcut and the
    /// partition, the lane's last certified active set is corrected and certified by the
    /// polish's active-set steps (at most [`WARM_CORRECTIONS`]) before Clarabel is called;
    /// `warm` then holds this step's certified set.
    pub fn solve_warm(
        &mut self,
        theta: &DVector<f64>,
        u: &mut DVector<f64>,
        warm: &mut WarmStart,
    ) -> QpStep {
        let law = &self.law;
        let (th, cols) = (theta.as_slice(), &mut self.theta_cols);
        cols.clear();
        cols.extend((0..th.len()).filter(|&j| !self.skip_zeros || th[j] != 0.0));
        self.b.copy_from(&law.w);
        gemv(&law.s, th, cols, self.b.as_mut_slice(), true);
        gemv(&self.unconstrained_gain, th, cols, self.m_u.as_mut_slice(), false);
        if let Partition::Learning(l) = &mut self.partition {
            l.observe(theta);
        }
        let shortcut = self.settings.unconstrained_shortcut;
        if shortcut && feasible(&self.g_rows, &self.m_u, &self.b) {
            self.m.copy_from(&self.m_u);
            self.lambda.fill(0.0);
            u.rows_mut(0, law.nu).copy_from(&self.m.rows(0, law.nu));
            if let Partition::Learning(l) = &mut self.partition {
                l.count_unconstrained();
            }
            let route = QpRoute::Unconstrained;
            return QpStep { route, iterations: 0, retried: false, time_us: 0.0 };
        }
        // The partition from region 1 on (region 0 is the shortcut's; without the shortcut
        // its rows are searched too). After such a step only the applied moves are known.
        let first = usize::from(shortcut);
        let found = match &mut self.partition {
            Partition::None => None,
            Partition::Frozen(x) => x.table.locate(first, theta.as_slice()).inspect(|&r| {
                x.table.evaluate(r, theta.as_slice(), &mut u.as_mut_slice()[..law.nu]);
            }),
            Partition::Learning(l) => l.serve(first, theta, u),
        };
        if let Some(r) = found {
            let route = QpRoute::Explicit(r);
            return QpStep { route, iterations: 0, retried: false, time_us: 0.0 };
        }
        gemv(&law.f, theta.as_slice(), &self.theta_cols, self.q.as_mut_slice(), false);
        let start = Instant::now();
        // The certificate's rounding scales (see `polish::Instance`): |H| |U| |θ| + |F| |θ|
        // and |w| + |S| |θ|, each product folded as nalgebra's, each sum as its `+`. |θ| has
        // θ's zeros.
        for (a, t) in self.abs_theta.iter_mut().zip(theta.iter()) {
            *a = t.abs();
        }
        let (at, cols) = (self.abs_theta.as_slice(), &self.theta_cols);
        let (q_terms, b_terms, tmp) = (&mut self.q_terms, &mut self.b_terms, &mut self.scratch);
        gemv(&self.abs_hu, at, cols, q_terms.as_mut_slice(), false);
        gemv(&self.abs_f, at, cols, tmp.as_mut_slice(), false);
        *q_terms += &*tmp;
        gemv(&self.abs_s, at, cols, b_terms.as_mut_slice(), false);
        for (b, w) in b_terms.iter_mut().zip(law.w.iter()) {
            *b += w.abs();
        }
        let qp = polish::Instance {
            h: &law.h,
            g: &law.g,
            q: &self.q,
            b: &self.b,
            m_u: &self.m_u,
            q_terms: &self.q_terms,
            b_terms: &self.b_terms,
        };
        if self.settings.warm_start
            && !warm.0.is_empty()
            && self.polisher.solve_from(&qp, &warm.0, WARM_CORRECTIONS).is_ok()
        {
            self.apply_certified(theta, u, warm);
            let time_us = start.elapsed().as_secs_f64() * 1e6;
            return QpStep { route: QpRoute::Warm, iterations: 0, retried: false, time_us };
        }
        let updated = self
            .solver
            .update_q(self.q.data.as_vec())
            .and_then(|_| self.solver.update_b(self.b.data.as_vec()));
        if updated.is_err() {
            return QpStep { route: QpRoute::Failed, iterations: 0, retried: false, time_us: 0.0 };
        }
        self.solver.solve();
        let mut iterations = self.solver.solution.iterations;
        // Clarabel equilibrates at setup, here at θ = 0 (q = 0). On some data the updated
        // solver then oscillates to its iteration limit where a solver set up at this step's q
        // solves in ~10 iterations (found by the property test below: MaxIterations vs Solved
        // in 11). So a solve that stops without a solution or an infeasibility certificate is
        // retried once on a solver set up for this step's data, then dropped: the worker's
        // solver stays as it was, so results never depend on which samples a worker ran before.
        let fresh = if retryable(self.solver.solution.status) {
            let mut s = DefaultSolver::new(
                &self.p,
                self.q.data.as_vec(),
                &self.a,
                self.b.data.as_vec(),
                &self.cones,
                self.clarabel.clone(),
            )
            .ok();
            if let Some(s) = s.as_mut() {
                s.solve();
                iterations += s.solution.iterations;
            }
            s
        } else {
            None
        };
        let retried = fresh.is_some();
        let sol = fresh.as_ref().map_or(&self.solver.solution, |s| &s.solution);
        let solved = matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved)
            && sol.x.iter().all(|v| v.is_finite());
        // The certificate, not Clarabel's status, decides whether a point is the minimiser: an
        // iterate that stopped short (even after the retry; e.g. at a vertex where every
        // multiplier is zero) is polished too, and applied if certified. An infeasibility
        // certificate is not a primal point and is not polished.
        let polishable = solved || retryable(sol.status);
        let route = if !polishable || !self.settings.polish {
            if solved { QpRoute::InteriorPoint } else { QpRoute::Failed }
        } else {
            match self.polisher.polish(&qp, &sol.z, &sol.s) {
                Ok(()) => QpRoute::Polished,
                Err(why) if solved => QpRoute::PolishRejected(why),
                Err(_) => QpRoute::Failed,
            }
        };
        match route {
            QpRoute::Polished => self.apply_certified(theta, u, warm),
            QpRoute::InteriorPoint | QpRoute::PolishRejected(_) => {
                self.m.copy_from_slice(&sol.x);
                u.rows_mut(0, law.nu).copy_from(&self.m.rows(0, law.nu));
            }
            QpRoute::Failed | QpRoute::Unconstrained | QpRoute::Explicit(_) | QpRoute::Warm => {}
        }
        let time_us = start.elapsed().as_secs_f64() * 1e6;
        QpStep { route, iterations, retried, time_us }
    }

    /// Applies the polisher's certified solution: its moves and multipliers, the learner's
    /// region, the command of its active set's law into `u`, and the set into `warm`.
    fn apply_certified(
        &mut self,
        theta: &DVector<f64>,
        u: &mut DVector<f64>,
        warm: &mut WarmStart,
    ) {
        self.m.copy_from(self.polisher.moves());
        self.lambda.copy_from(self.polisher.multipliers());
        if let Partition::Learning(l) = &mut self.partition {
            l.learn(theta, &self.lambda);
        }
        // The applied move is the affine law of the certified active set (rows with a
        // positive multiplier) at θ: the same arithmetic as the explicit table's, so an
        // online step and a step located in that set's stored region apply the same bits,
        // and online, hybrid and explicit runs agree exactly wherever they find the same set
        // (a warm and a Clarabel step too). A dependent set (no law of its own) applies the
        // polished moves.
        let nc = self.law.g.nrows();
        let key: Vec<usize> = (0..nc).filter(|&i| self.lambda[i] > 0.0).collect();
        warm.0.clone_from(&key);
        let (builder, nu) = (&self.builder, self.law.nu);
        let entry = self.laws.entry(key).or_insert_with_key(|k| {
            builder.law(k).map(|(gain, offset)| {
                let rows = (0..nu).flat_map(|j| gain.row(j).iter().copied().collect::<Vec<_>>());
                (rows.collect(), (0..nu).map(|j| offset[j] + 0.0).collect())
            })
        });
        match entry {
            Some((gain, offset)) => {
                let nt = theta.len();
                for j in 0..nu {
                    u[j] = gain[j * nt..(j + 1) * nt]
                        .iter()
                        .zip(theta.iter())
                        .fold(offset[j], |acc, (a, t)| acc + a * t);
                }
            }
            None => u.rows_mut(0, nu).copy_from(&self.m.rows(0, nu)),
        }
    }
}

/// Whether a Clarabel status is worth a retry on a fresh solver: it stopped without a solution
/// and without an infeasibility certificate.
fn retryable(status: SolverStatus) -> bool {
    matches!(
        status,
        SolverStatus::MaxIterations
            | SolverStatus::MaxTime
            | SolverStatus::NumericalError
            | SolverStatus::InsufficientProgress
    )
}

/// G m ≤ b row by row, in floating point with no allowance (see the module doc); false for a
/// non-finite m. Each row's sum is `Iterator::sum`'s (from −0 in column order); four rows at
/// a time, so that four independent add chains hide the add latency (the test stops at the
/// first block with a violated row).
fn feasible(g_rows: &[f64], m: &DVector<f64>, b: &DVector<f64>) -> bool {
    let (m, b) = (m.as_slice(), b.as_slice());
    let n = m.len().max(1);
    let blocks = g_rows.chunks_exact(4 * n);
    let (tail, tail_b) = (blocks.remainder(), &b[b.len() / 4 * 4..]);
    for (rows, bi) in blocks.zip(b.chunks_exact(4)) {
        let (r0, rest) = rows.split_at(n);
        let (r1, rest) = rest.split_at(n);
        let (r2, r3) = rest.split_at(n);
        let mut s = [-0.0f64; 4];
        for (j, &x) in m.iter().enumerate() {
            s[0] += r0[j] * x;
            s[1] += r1[j] * x;
            s[2] += r2[j] * x;
            s[3] += r3[j] * x;
        }
        if !(s[0] <= bi[0] && s[1] <= bi[1] && s[2] <= bi[2] && s[3] <= bi[3]) {
            return false;
        }
    }
    let dot = |row: &[f64]| row.iter().zip(m).map(|(a, x)| a * x).sum::<f64>();
    tail.chunks_exact(n).zip(tail_b).all(|(row, bi)| dot(row) <= *bi)
}

/// Rows advanced together by [`gemv`].
const GEMV_ROWS: usize = 8;

/// y = A x (or y + A x with `add`), A column-major, folding the products of the columns
/// `cols` (ascending) only: nalgebra's `gemv(1, A, x, 0 or 1)` bit for bit when `cols` is
/// every column, and also when it leaves out only columns with x_j = ±0 and A is finite.
///
/// Each row is y_i [+ nothing] (or −0 without `add`, the sum's identity: −0 + p = p for every
/// p), then + a_ij x_j in column order; nalgebra starts from a_i0 x_0 [+ y_i], the same bits.
/// A left-out term a_ij · ±0 is ±0 for finite a_ij, and adding ±0 leaves a nonzero sum as it
/// is and a zero sum zero: so each row has the same value either way and only the sign of a
/// zero can differ. A sum (from its start) is −0 only when every term is −0 (x + (−x) is +0,
/// and +0 + ±0 is +0), so a +0 of the shortened fold is the full fold's +0 too; a row that
/// sums to −0 is folded again over every column.
/// [`GEMV_ROWS`] rows' sums stay in registers across the columns instead of y being loaded
/// and stored once per column. (An AVX2 flavour measured no faster: the shortcut's S and U,
/// 105 KB for the GLA du = 3 QP, stream from L2.)
fn gemv(a: &DMatrix<f64>, x: &[f64], cols: &[usize], y: &mut [f64], add: bool) {
    let rows = a.nrows();
    assert!(x.len() == a.ncols() && y.len() == rows, "gemv: dimensions");
    debug_assert!(cols.windows(2).all(|w| w[0] < w[1]) && cols.iter().all(|&j| j < x.len()));
    if x.is_empty() {
        // nalgebra's empty product: y = 0 (or y as it is).
        if !add {
            y.fill(0.0);
        }
        return;
    }
    let data = a.as_slice();
    let start = |yi: f64| if add { yi } else { -0.0 };
    let partial = cols.len() < x.len();
    for (block, yb) in y.chunks_mut(GEMV_ROWS).enumerate() {
        let i0 = block * GEMV_ROWS;
        let y0: [f64; GEMV_ROWS] = std::array::from_fn(|r| yb.get(r).copied().unwrap_or(0.0));
        if yb.len() < GEMV_ROWS {
            for (r, yi) in yb.iter_mut().enumerate() {
                *yi = fold_row(data, rows, i0 + r, x, cols.iter().copied(), start(y0[r]));
            }
        } else {
            let mut acc = y0.map(start);
            for &j in cols {
                let (c, xj) = (&data[j * rows + i0..j * rows + i0 + GEMV_ROWS], x[j]);
                for r in 0..GEMV_ROWS {
                    acc[r] += c[r] * xj;
                }
            }
            yb.copy_from_slice(&acc);
        }
        if partial {
            for (r, yi) in yb.iter_mut().enumerate() {
                if *yi == 0.0 && yi.is_sign_negative() {
                    *yi = fold_row(data, rows, i0 + r, x, 0..x.len(), start(y0[r]));
                }
            }
        }
    }
}

/// start + Σ a_ij x_j over the columns `js` in their order (A column-major with `rows` rows).
#[inline(always)]
fn fold_row(
    data: &[f64],
    rows: usize,
    i: usize,
    x: &[f64],
    js: impl Iterator<Item = usize>,
    start: f64,
) -> f64 {
    js.fold(start, |acc, j| acc + data[j * rows + i] * x[j])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::AffineLaw;
    use nalgebra::DMatrix;
    use proptest::prelude::*;

    /// Values with ±0, ±∞ and NaN among finite ones of mixed magnitude.
    fn awkward(seed: u64, n: usize) -> Vec<f64> {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                match x % 23 {
                    0 => 0.0,
                    1 => -0.0,
                    2 if seed.is_multiple_of(5) => f64::INFINITY,
                    3 if seed.is_multiple_of(7) => f64::NAN,
                    _ => {
                        ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
                            * 10f64.powi((x % 7) as i32 - 3)
                    }
                }
            })
            .collect()
    }

    #[test]
    fn gemv_and_feasible_equal_nalgebra_and_the_sequential_sums_bit_for_bit() {
        for seed in 0..400u64 {
            let (rows, cols) = (seed as usize % 23, (seed as usize / 23) % 19);
            let v = awkward(seed, rows * cols + cols + rows);
            let a = DMatrix::from_column_slice(rows, cols, &v[..rows * cols]);
            let x = DVector::from_column_slice(&v[rows * cols..rows * cols + cols]);
            let y0 = DVector::from_column_slice(&v[rows * cols + cols..]);
            // Every column; and, for A made finite (its ∞ and NaN turned into ±0), only the
            // columns where x is not ±0, also with x's every other entry (or every entry)
            // turned into ±0, so that many rows sum to a zero of either sign.
            let zero = |i: usize| if i.is_multiple_of(3) { -0.0 } else { 0.0 };
            let a_finite = DMatrix::from_fn(rows, cols, |i, j| {
                let v = a[(i, j)];
                if v.is_finite() { v } else { zero(i + j) }
            });
            let x_half =
                DVector::from_fn(cols, |j, _| if j.is_multiple_of(2) { zero(j) } else { x[j] });
            let x_zero = DVector::from_fn(cols, |j, _| zero(j + seed as usize));
            let all: Vec<usize> = (0..cols).collect();
            let nonzero = |x: &DVector<f64>| (0..cols).filter(|&j| x[j] != 0.0).collect::<Vec<_>>();
            let cases = [
                (&a, &x, all.clone()),
                (&a_finite, &x, nonzero(&x)),
                (&a_finite, &x_half, nonzero(&x_half)),
                (&a_finite, &x_zero, nonzero(&x_zero)),
            ];
            for (case, (a, x, js)) in cases.iter().enumerate() {
                for add in [false, true] {
                    let mut expected = y0.clone();
                    expected.gemv(1.0, *a, *x, if add { 1.0 } else { 0.0 });
                    let mut got = y0.clone();
                    gemv(a, x.as_slice(), js, got.as_mut_slice(), add);
                    // Every bit, but of a NaN (Rust leaves a NaN's sign and payload unspecified).
                    for (e, g) in expected.iter().zip(got.iter()) {
                        let same = e.to_bits() == g.to_bits() || (e.is_nan() && g.is_nan());
                        assert!(same, "seed {seed} case {case} add {add}: {e} vs {g}");
                    }
                }
            }
            // G (rows × cols, row-major) m ≤ b against one iterator sum per row.
            let g_rows: Vec<f64> =
                (0..rows).flat_map(|i| a.row(i).iter().copied().collect::<Vec<_>>()).collect();
            let m = x.clone();
            let sums: Vec<f64> = (0..rows)
                .map(|i| {
                    g_rows[i * cols..(i + 1) * cols].iter().zip(m.iter()).map(|(a, x)| a * x).sum()
                })
                .collect();
            // b at the sums or one ulp below, so that both outcomes occur.
            let b = DVector::from_iterator(
                rows,
                sums.iter().enumerate().map(|(i, s)| {
                    if (i as u64 + seed).is_multiple_of(9) { s.next_down() } else { *s }
                }),
            );
            let expected = sums.iter().zip(b.iter()).all(|(s, bi)| s <= bi);
            if cols > 0 {
                assert_eq!(feasible(&g_rows, &m, &b), expected, "seed {seed}");
            }
        }
    }

    /// min ½ mᵀHm + θᵀm s.t. G m ≤ w: F = I, S = 0, every move applied.
    fn law(h: DMatrix<f64>, g: DMatrix<f64>, w: DVector<f64>) -> QpLaw {
        let n = h.nrows();
        let k = -h.clone().cholesky().expect("H > 0").inverse();
        QpLaw {
            f: DMatrix::identity(n, n),
            s: DMatrix::zeros(g.nrows(), n),
            nu: n,
            unconstrained: AffineLaw { k, k0: DVector::zeros(n) },
            h,
            g,
            w,
        }
    }

    /// The polish's view of `l` at q (S = 0): `terms` holds |q| and |w|, the magnitudes of
    /// data given exactly.
    fn instance<'a>(
        l: &'a QpLaw,
        q: &'a DVector<f64>,
        m_u: &'a DVector<f64>,
        terms: &'a (DVector<f64>, DVector<f64>),
    ) -> polish::Instance<'a> {
        polish::Instance { h: &l.h, g: &l.g, q, b: &l.w, m_u, q_terms: &terms.0, b_terms: &terms.1 }
    }

    fn settings(shortcut: bool) -> QpSettings {
        QpSettings { unconstrained_shortcut: shortcut, ..QpSettings::default() }
    }

    /// The KKT residuals of (m, λ), each relative to the magnitudes it is made of: primal
    /// violation against 1 + ‖w‖_∞ + ‖G‖_∞‖m‖_∞, the most negative multiplier and the largest
    /// |λ_i · slack_i| against 1 + ‖λ‖_∞, stationarity ‖H m + q + Gᵀλ‖_∞ against
    /// 1 + ‖q‖_∞ + ‖H‖_∞‖m‖_∞ + ‖G‖_∞‖λ‖_∞ (‖·‖_∞ of a matrix: its largest entry).
    fn kkt_residuals(
        law: &QpLaw,
        q: &DVector<f64>,
        m: &DVector<f64>,
        lam: &DVector<f64>,
    ) -> (f64, f64, f64, f64) {
        let slack = &law.g * m - &law.w;
        let (g, h, l) = (law.g.amax(), law.h.amax(), lam.amax());
        let primal = slack.max().max(0.0) / (1.0 + law.w.amax() + g * m.amax());
        let dual = (-lam.min()).max(0.0) / (1.0 + l);
        let comp = slack.component_mul(lam).amax() / (1.0 + l);
        let stat =
            (&law.h * m + q + law.g.tr_mul(lam)).amax() / (1.0 + q.amax() + h * m.amax() + g * l);
        (primal, dual, comp, stat)
    }

    /// The minimiser by enumeration: every set of at most n independent rows, its KKT system
    /// [H Aᵀ; A 0] solved by LU with one step of refinement, kept when primal and dual feasible
    /// to 1e-9 of the magnitudes involved (Carathéodory: some independent subset of the active
    /// rows carries non-negative multipliers, so the optimum is among them, degenerate
    /// vertices included); the cheapest such point.
    fn brute_force(law: &QpLaw, q: &DVector<f64>) -> Option<DVector<f64>> {
        let (nc, n) = law.g.shape();
        let mut best: Option<(f64, DVector<f64>)> = None;
        for mask in 0u32..(1 << nc) {
            let rows: Vec<usize> = (0..nc).filter(|&i| mask & (1 << i) != 0).collect();
            let k = rows.len();
            if k > n {
                continue;
            }
            let a = law.g.select_rows(&rows);
            if k > 0 {
                // Dependent rows: their optimum is also reached by an independent subset.
                let sv = a.singular_values();
                if sv.min() <= 1e-9 * sv.max() {
                    continue;
                }
            }
            let mut kkt = DMatrix::zeros(n + k, n + k);
            let mut rhs = DVector::zeros(n + k);
            kkt.view_mut((0, 0), (n, n)).copy_from(&law.h);
            kkt.view_mut((n, 0), (k, n)).copy_from(&a);
            kkt.view_mut((0, n), (n, k)).copy_from(&a.transpose());
            rhs.rows_mut(0, n).copy_from(&(-q));
            for (r, &i) in rows.iter().enumerate() {
                rhs[n + r] = law.w[i];
            }
            let lu = kkt.clone().lu();
            let Some(mut sol) = lu.solve(&rhs) else { continue };
            if let Some(d) = lu.solve(&(&rhs - &kkt * &sol)) {
                sol += d;
            }
            let (m, lam) = (sol.rows(0, n).clone_owned(), sol.rows(n, k).clone_owned());
            let terms = law.g.abs() * m.abs() + law.w.abs();
            let slack = &law.g * &m - &law.w;
            let primal_ok = (0..nc).all(|i| slack[i] <= 1e-9 * (1.0 + terms[i]));
            let dual_ok = lam.iter().all(|v| *v >= -1e-9 * (1.0 + lam.amax()));
            if primal_ok && dual_ok {
                let cost = 0.5 * m.dot(&(&law.h * &m)) + q.dot(&m);
                if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                    best = Some((cost, m));
                }
            }
        }
        best.map(|(_, m)| m)
    }

    #[test]
    fn box_qp_is_exact_and_routed() {
        // min ½·2 m² + m·θ s.t. |m| ≤ 0.5: m* = −θ/2 inside (the shortcut), ±0.5 exactly
        // outside (Clarabel stops short of the bound; the polish lands on it).
        let l = law(
            DMatrix::from_element(1, 1, 2.0),
            DMatrix::from_column_slice(2, 1, &[1.0, -1.0]),
            DVector::from_vec(vec![0.5, 0.5]),
        );
        let mut s = QpSolver::new(&l, &QpSettings::default()).expect("setup");
        let mut u = DVector::zeros(1);
        for (theta, want, route) in [
            (0.4, -0.2, QpRoute::Unconstrained),
            (3.0, -0.5, QpRoute::Polished),
            (-5.0, 0.5, QpRoute::Polished),
        ] {
            let r = s.solve(&DVector::from_element(1, theta), &mut u);
            assert_eq!(r.route, route, "theta {theta}");
            assert!((u[0] - want).abs() <= 1e-15, "theta {theta}: {} vs {want}", u[0]);
        }
        // The multiplier of the upper bound at θ = 3: 2·(−0.5) + 3 + λ·(−1)·… — stationarity
        // 2 m + θ − λ_lower = 0 at m = −0.5 gives λ_lower = 2.
        s.solve(&DVector::from_element(1, 3.0), &mut u);
        assert!((s.multipliers()[1] - 2.0).abs() < 1e-12, "{}", s.multipliers());
        assert!(s.multipliers()[0].abs() < 1e-12);
    }

    #[test]
    fn degenerate_vertex_in_2d_is_polished_exactly() {
        // min ½‖m‖² + θᵀm s.t. m1 ≤ 1, m2 ≤ 1, m1 + m2 ≤ 2 with θ = (−5, −1.5): the
        // unconstrained minimiser (5, 1.5) is cut off at the vertex (1, 1), where all three
        // rows are active (two variables: LICQ fails). −∇ = (4, 0.5) = 3.5·(1,0) + 0.5·(1,1)
        // = 4·(1,0) + 0.5·(0,1): multipliers exist, not unique; rows 2 and 3 alone would need
        // λ₂ = −3.5.
        let l = law(
            DMatrix::identity(2, 2),
            DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]),
            DVector::from_vec(vec![1.0, 1.0, 2.0]),
        );
        let theta = DVector::from_vec(vec![-5.0, -1.5]);
        for shortcut in [true, false] {
            let mut s = QpSolver::new(&l, &settings(shortcut)).expect("setup");
            let mut u = DVector::zeros(2);
            let r = s.solve(&theta, &mut u);
            assert_eq!(r.route, QpRoute::Polished);
            assert!((&u - DVector::from_vec(vec![1.0, 1.0])).amax() <= 1e-14, "{u}");
            let (p, d, c, st) = kkt_residuals(&l, &theta, &u, s.multipliers());
            assert!(p <= 1e-14 && d <= 1e-12 && c <= 1e-12 && st <= 1e-12, "{p} {d} {c} {st}");
        }
    }

    #[test]
    fn a_vertex_with_zero_multipliers_is_solved_exactly() {
        // Primal and dual degenerate at once: the unconstrained minimiser (1, 1) of ½‖m‖² − mᵀ1
        // sits on the vertex where m1 ≤ 1, m2 ≤ 1 and m1 + m2 ≤ 2 meet, every multiplier 0.
        let l = law(
            DMatrix::identity(2, 2),
            DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]),
            DVector::from_vec(vec![1.0, 1.0, 2.0]),
        );
        let theta = DVector::from_vec(vec![-1.0, -1.0]);
        for shortcut in [true, false] {
            let mut s = QpSolver::new(&l, &settings(shortcut)).expect("setup");
            let mut u = DVector::zeros(2);
            let r = s.solve(&theta, &mut u);
            let want = if shortcut { QpRoute::Unconstrained } else { QpRoute::Polished };
            assert_eq!(r.route, want);
            assert!((&u - DVector::from_vec(vec![1.0, 1.0])).amax() <= 1e-15, "{u}");
            assert!(s.multipliers().amax() <= 1e-12, "{}", s.multipliers());
        }
    }

    #[test]
    fn polisher_certifies_a_degenerate_vertex_from_a_wrong_pair() {
        // The vertex above, with duals that put rows 3 and 2 first: the greedy pair gives
        // λ₂ = −3.5 at the right point; the polish must still certify the vertex with valid
        // multipliers (non-negative least squares over the three active rows), neither
        // rejecting it nor moving the point.
        let l = law(
            DMatrix::identity(2, 2),
            DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]),
            DVector::from_vec(vec![1.0, 1.0, 2.0]),
        );
        let q = DVector::from_vec(vec![-5.0, -1.5]);
        let chol = l.h.clone().cholesky().expect("H > 0");
        let mut p = Polisher::new(&chol.l(), &l.g).expect("factor");
        let m_u = -&q;
        let (z, s) = ([0.0, 1.0, 10.0], [1e-9, 1e-9, 1e-9]);
        p.polish(&instance(&l, &q, &m_u, &(q.abs(), l.w.abs())), &z, &s).expect("certified");
        assert!((p.moves() - DVector::from_vec(vec![1.0, 1.0])).amax() <= 1e-14);
        let (pr, d, c, st) = kkt_residuals(&l, &q, p.moves(), p.multipliers());
        assert!(pr <= 1e-14 && d <= 1e-12 && c <= 1e-12 && st <= 1e-12, "{pr} {d} {c} {st}");
        assert!(p.multipliers()[0] > 3.0, "row 1 must carry the pull: {}", p.multipliers());
    }

    #[test]
    fn polisher_corrects_a_wrong_guess() {
        // The box QP at θ = 3 (m* = −0.5 on the lower bound, row 2), guessed as the upper bound
        // (row 1) active: the first solve gives m = 0.5 with λ₁ < 0; dropping it gives the
        // unconstrained point −1.5, which violates row 2; adding it gives the optimum.
        let l = law(
            DMatrix::from_element(1, 1, 2.0),
            DMatrix::from_column_slice(2, 1, &[1.0, -1.0]),
            DVector::from_vec(vec![0.5, 0.5]),
        );
        let q = DVector::from_element(1, 3.0);
        let chol = l.h.clone().cholesky().expect("H > 0");
        let mut p = Polisher::new(&chol.l(), &l.g).expect("factor");
        let m_u = DVector::from_element(1, -1.5);
        p.polish(&instance(&l, &q, &m_u, &(q.abs(), l.w.abs())), &[5.0, 0.0], &[0.0, 1.0])
            .expect("certified");
        assert!((p.moves()[0] + 0.5).abs() <= 1e-15, "{}", p.moves());
        assert!((p.multipliers()[1] - 2.0).abs() <= 1e-12, "{}", p.multipliers());
    }

    #[test]
    fn polisher_rejects_what_it_cannot_certify() {
        // Non-finite duals from a broken solve are refused, not polished.
        let l = law(
            DMatrix::from_element(1, 1, 2.0),
            DMatrix::from_column_slice(2, 1, &[1.0, -1.0]),
            DVector::from_vec(vec![0.5, 0.5]),
        );
        let chol = l.h.clone().cholesky().expect("H > 0");
        let mut p = Polisher::new(&chol.l(), &l.g).expect("factor");
        let q = DVector::from_element(1, 3.0);
        let m_u = DVector::from_element(1, -1.5);
        let r =
            p.polish(&instance(&l, &q, &m_u, &(q.abs(), l.w.abs())), &[f64::NAN, 0.0], &[0.0, 1.0]);
        assert_eq!(r, Err(polish::Rejection::NotFinite));
    }

    /// A random strictly convex QP in n ≤ 3 variables with nc ≤ 6 rows, feasible at m0: H =
    /// MᵀM + 0.1 I, unit rows, w = G m0 + slack with some slacks exactly 0.
    fn random_qp(
        n: usize,
        nc: usize,
        raw: &[f64],
        zero_slack: &[bool],
    ) -> Option<(QpLaw, DVector<f64>)> {
        let mut it = raw.iter().copied();
        let mut next = || it.next().expect("enough numbers");
        let m = DMatrix::from_fn(n, n, |_, _| next());
        let h = m.transpose() * &m + DMatrix::identity(n, n) * 0.1;
        let mut g = DMatrix::from_fn(nc, n, |_, _| next());
        for mut row in g.row_iter_mut() {
            let norm = row.norm();
            if norm < 0.1 {
                return None;
            }
            row /= norm;
        }
        let m0 = DVector::from_fn(n, |_, _| next());
        let slack = DVector::from_fn(nc, |i, _| if zero_slack[i] { 0.0 } else { next().abs() });
        let w = &g * &m0 + slack;
        let theta = DVector::from_fn(n, |_, _| 3.0 * next());
        Some((law(h, g, w), theta))
    }

    #[test]
    fn a_stalled_reused_solver_is_retried_on_fresh_data() {
        // A case the property test found: set up at q = 0 and updated, Clarabel oscillates to
        // its iteration limit (the gap stays near 1e-2); set up at this q it solves in 11
        // iterations. The step must come out polished, through the retry.
        let raw = [
            -0.9003921948023879,
            -0.7175012517163181,
            -0.8533746048805294,
            -0.9640458587579394,
            -0.46487729850909404,
            -0.7546022163893736,
            -0.11601119039199567,
            0.41389766748396273,
            0.8233917959328791,
            -0.8633983267120263,
            0.8088638962869826,
            0.6093211360515661,
            0.8230426825331406,
            -0.6308058251937672,
            -0.500096969442738,
            0.6889479572239342,
            0.5060784144022487,
            0.82184632768068,
            -0.1652426200250417,
            -0.09873696366699436,
            0.1532345989657376,
            -0.03635126309435943,
            0.2105603969938301,
            0.8004199257773972,
            -0.15284955462148117,
            0.68462891761238,
            -0.9593078700114316,
            0.09993953054686722,
            -0.3193394560495835,
            0.9695434305070686,
            -0.8023420646742773,
            0.6861790181020394,
            -0.019886408357548718,
        ];
        let zero_slack = [true, false, true, false, false];
        let (l, theta) = random_qp(3, 5, &raw, &zero_slack).expect("rows long enough");
        let mut s = QpSolver::new(&l, &settings(false)).expect("setup");
        let mut u = DVector::zeros(3);
        let r = s.solve(&theta, &mut u);
        assert!(r.retried, "{r:?}");
        assert_eq!(r.route, QpRoute::Polished);
        let want = brute_force(&l, &theta).expect("minimiser");
        assert!((&u - &want).amax() <= 1e-9 * (1.0 + want.amax()), "{u} vs {want}");
    }

    proptest! {
        // Cheap cases (n ≤ 3): many, because the rare ones (nearly opposite rows through a
        // vertex, a stalled Clarabel) are what they are for.
        #![proptest_config(ProptestConfig {
            cases: 4096,
            max_global_rejects: 65536,
            ..ProptestConfig::default()
        })]

        #[test]
        fn polished_solution_satisfies_kkt_and_matches_enumeration(
            n in 1usize..=3,
            nc in 1usize..=6,
            raw in prop::collection::vec(-1.0f64..1.0, 40),
            zero_slack in prop::collection::vec(any::<bool>(), 6),
        ) {
            let Some((l, theta)) = random_qp(n, nc, &raw, &zero_slack) else {
                return Err(TestCaseError::reject("a row too short to normalise"));
            };
            let want = brute_force(&l, &theta).expect("a feasible strictly convex QP has a minimiser");
            for shortcut in [true, false] {
                let mut s = QpSolver::new(&l, &settings(shortcut)).expect("setup");
                let mut u = DVector::zeros(n);
                let r = s.solve(&theta, &mut u);
                prop_assert!(
                    matches!(r.route, QpRoute::Polished | QpRoute::Unconstrained),
                    "route {:?}", r.route
                );
                let scale = 1.0 + want.amax();
                prop_assert!((&u - &want).amax() <= 1e-9 * scale, "{} vs {}", u, want);
                let (p, d, c, st) = kkt_residuals(&l, &theta, s.moves(), s.multipliers());
                prop_assert!(p <= 1e-9 && d <= 1e-9 && c <= 1e-9 && st <= 1e-9,
                    "KKT residuals {} {} {} {}", p, d, c, st);
            }
        }

        #[test]
        fn degenerate_vertex_qps_are_solved_exactly(
            n in 1usize..=3,
            through in 1usize..=6,
            extra in 0usize..=2,
            raw in prop::collection::vec(-1.0f64..1.0, 60),
        ) {
            // `through` rows pass through m0 (more than n: primal degenerate), `extra` more
            // have slack; q = −H m0 − Σ μ_i g_i with μ ≥ 0 on the rows through m0 makes m0
            // the minimiser by construction (KKT holds there, H > 0).
            let nc = through + extra;
            let mut it = raw.iter().copied();
            let mut next = || it.next().expect("enough numbers");
            let m = DMatrix::from_fn(n, n, |_, _| next());
            let h = m.transpose() * &m + DMatrix::identity(n, n) * 0.1;
            let g = DMatrix::from_fn(nc, n, |_, _| next());
            prop_assume!(g.row_iter().all(|r| r.norm() > 0.1));
            let m0 = DVector::from_fn(n, |_, _| next());
            let w = DVector::from_fn(nc, |i, _| {
                let b = g.row(i).dot(&m0.transpose());
                if i < through { b } else { b + 0.05 + next().abs() }
            });
            let mut q = -(&h * &m0);
            for i in 0..through {
                let mu = 2.0 * next().abs();
                q.axpy(-mu, &g.row(i).transpose(), 1.0);
            }
            let l = law(h, g, w);
            for shortcut in [true, false] {
                let mut s = QpSolver::new(&l, &settings(shortcut)).expect("setup");
                let mut u = DVector::zeros(n);
                let r = s.solve(&q, &mut u);
                prop_assert!(
                    matches!(r.route, QpRoute::Polished | QpRoute::Unconstrained),
                    "route {:?}", r.route
                );
                prop_assert!((&u - &m0).amax() <= 1e-9 * (1.0 + m0.amax()), "{} vs {}", u, m0);
                let (p, d, c, st) = kkt_residuals(&l, &q, s.moves(), s.multipliers());
                prop_assert!(p <= 1e-9 && d <= 1e-9 && c <= 1e-9 && st <= 1e-9,
                    "KKT residuals {} {} {} {}", p, d, c, st);
            }
        }
    }

    #[test]
    fn box_qp_matches_hand_solution() {
        // min ½·2 m² + m·θ s.t. m ≤ 0.5, −m ≤ 0.5: unconstrained m* = −θ/2, clipped to ±0.5.
        let law = QpLaw {
            h: DMatrix::from_element(1, 1, 2.0),
            f: DMatrix::from_element(1, 1, 1.0),
            g: DMatrix::from_column_slice(2, 1, &[1.0, -1.0]),
            w: DVector::from_vec(vec![0.5, 0.5]),
            s: DMatrix::zeros(2, 1),
            nu: 1,
            unconstrained: AffineLaw {
                k: DMatrix::from_element(1, 1, -0.5),
                k0: DVector::zeros(1),
            },
        };
        let mut s = QpSolver::new(&law, &QpSettings::default()).expect("setup");
        let mut u = DVector::zeros(1);
        for (theta, want) in [(0.4, -0.2), (3.0, -0.5), (-5.0, 0.5), (0.0, 0.0)] {
            let r = s.solve(&DVector::from_element(1, theta), &mut u);
            assert!(r.solved());
            assert!((u[0] - want).abs() < 1e-6, "theta {theta}: {} vs {want}", u[0]);
        }
    }

    #[test]
    fn infeasible_qp_is_reported_not_panicked() {
        // m ≤ −1 and −m ≤ −1 (m ≥ 1): empty.
        let law = QpLaw {
            h: DMatrix::from_element(1, 1, 1.0),
            f: DMatrix::zeros(1, 1),
            g: DMatrix::from_column_slice(2, 1, &[1.0, -1.0]),
            w: DVector::from_vec(vec![-1.0, -1.0]),
            s: DMatrix::zeros(2, 1),
            nu: 1,
            unconstrained: AffineLaw { k: DMatrix::zeros(1, 1), k0: DVector::zeros(1) },
        };
        let mut s = QpSolver::new(&law, &QpSettings::default()).expect("setup");
        let mut u = DVector::from_element(1, 7.0);
        let r = s.solve(&DVector::zeros(1), &mut u);
        assert!(!r.solved());
        assert!((u[0] - 7.0).abs() < 1e-15, "u must be left untouched on failure");
    }
}
