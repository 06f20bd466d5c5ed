//! The active-set polish of an interior-point QP solution: from Clarabel's approximate answer
//! to min ½ mᵀHm + qᵀm s.t. G m ≤ b (H positive definite), guess the active set, solve its
//! equality-constrained KKT system exactly, and accept the result only with a KKT certificate.
//! It does not call the interior-point solver; [`super::QpSolver`] does and decides what to
//! apply.
//!
//! # Method
//!
//! Everything happens in the Hessian's own metric: with H = L Lᵀ (Cholesky), y = Lᵀ m and
//! v_i = L⁻¹ g_iᵀ the QP is min ½‖y − y_u‖² s.t. v_iᵀ y ≤ b_i, where y_u = Lᵀ m_u is the
//! unconstrained minimiser. Lengths of y are the square root of cost, so slacks and
//! multipliers are compared in the same unit:
//!
//! 1. **Guess.** Row i is taken as active when z_i ‖v_i‖ > s_i / ‖v_i‖ (Clarabel's dual z_i
//!    and slack s_i, both expressed as y-lengths: the multiplier's pull and the distance to the
//!    face). At an interior-point solution z_i s_i ≈ μ → 0, so strictly active rows have
//!    z_i ≫ s_i and inactive ones z_i ≪ s_i; a weakly active row (both ≈ √μ) may go either
//!    way, and either is correct (its multiplier is 0 and its slack is 0).
//! 2. **Independent rows.** The guessed rows, strongest pull first, are orthogonalised by
//!    modified Gram–Schmidt with re-orthogonalisation; a row whose remainder is below
//!    [`RANK_TOL`] of its length depends on those already kept (LICQ fails: more active rows
//!    than independent ones, e.g. three constraints through one vertex in 2-D) and is dropped
//!    from the equality system: it is implied by the kept rows where they are consistent. The
//!    kept rows are then factorised again in index order, so the polished point depends on
//!    the active set only, not on the interior-point duals that ordered it.
//! 3. **KKT solve.** With the kept rows V_W = Q R: the minimiser of ½‖y − y_u‖² on
//!    V_Wᵀ y = b_W is y = y_u − Q (Qᵀ y_u − R⁻ᵀ b_W), its multipliers λ_W = R⁻¹(Qᵀ y_u − R⁻ᵀ b_W),
//!    and m = L⁻ᵀ y. This is the KKT system [H Aᵀ; A 0][m; λ] = [−q; b_A] solved by the
//!    range-space method, without forming A H⁻¹ Aᵀ (which would square its condition), then
//!    refined ([`REFINEMENT_STEPS`]) with the same factors against its residuals.
//! 4. **Degenerate multipliers.** When a kept row's multiplier is negative and more rows are
//!    active at m than were kept, the multipliers are not unique and the greedy choice of rows
//!    may have picked a wrong subset: λ ≥ 0 is then sought over all rows active at m by
//!    non-negative least squares ([`crate::linalg::nnls`]).
//! 5. **Corrections.** Clarabel stops on a relative gap, so on a QP with a large objective
//!    (the Citation `mpc_fast` QP: multipliers of 10³–10⁵) its complementarity products z_i s_i
//!    can stay near 10⁻², and a row can look active that is not, or the reverse. So while the
//!    candidate has a negative multiplier, the most negative row leaves the working set, and
//!    while it violates a row, the most violated one (in y-distance) joins it; each change is
//!    one more KKT solve, at most [`MAX_CORRECTIONS`] (or one per row, if more), and a working
//!    set seen before stops the loop (no cycling). This is a primal–dual active-set method
//!    warm-started at the interior-point answer; it needs no step lengths because nothing is
//!    accepted without step 6.
//! 6. **Certificate.** The candidate is accepted only when, with scale-aware tolerances
//!    ([`EPS_PRIMAL`], [`EPS_DUAL`], [`EPS_STATIONARITY`]):
//!    - primal feasibility: g_i m − b_i ≤ ε_p (1 + |w_i| + (|S||θ|)_i + Σ_j |g_ij m_j|) for
//!      every row;
//!    - dual feasibility: λ_i ‖v_i‖ ≥ −ε_d (1 + ‖y_u‖_∞);
//!    - complementarity: every row with λ_i ≠ 0 has |g_i m − b_i| within its primal tolerance;
//!    - stationarity, checked in the original variables, componentwise: |H m + q + Gᵀλ|_j ≤
//!      ε_s (1 + (|H|(|U||θ|))_j + (|F||θ|)_j + (|H||m|)_j + (|G|ᵀ|λ|)_j).
//!
//!    Each tolerance is rounding level (ε ≈ 1e-12 against the magnitudes of the terms that
//!    were summed, [`Instance`]): the data q = F θ, b = w + S θ and m_u = U θ are themselves
//!    only known to that accuracy, so nothing finer can be certified, and anything coarser
//!    would let two different active sets both pass.
//!
//! A strictly convex QP has one minimiser, and a point that passes these checks is it to within
//! the tolerances (times the conditioning of H), whatever the active-set guess was: the guess
//! only decides whether the polish succeeds. The moves it returns come from a direct solve, so
//! they do not depend on the interior-point tolerance; a rejected polish is reported to the
//! caller, which falls back to the interior-point answer and counts it.

use nalgebra::{DMatrix, DVector};

use crate::linalg::nnls;

/// Relative primal-feasibility tolerance of the certificate: rounding level (≈ 5000 ε). A
/// refined KKT solve meets its working rows to a few ulps; a row outside the working set that
/// is violated by more is a wrong active set, not rounding, and must send the polish round the
/// corrections again. (At 1e-9 the unconstrained minimiser of an `mpc_fast` step that
/// overshot +0.5 rad by 4.5e-10 passed with an empty active set at Clarabel tolerance 1e-8,
/// and the same step came out exactly on the bound at 1e-10: two certified answers, and the
/// unstable loop amplified the difference into its metrics.)
pub const EPS_PRIMAL: f64 = 1e-12;
/// Dual-feasibility tolerance: how negative a multiplier may be, as a y-length relative to
/// 1 + ‖y_u‖_∞ (a weakly active row's multiplier is 0 up to rounding). Rounding level, for the
/// reason given at [`EPS_PRIMAL`].
pub const EPS_DUAL: f64 = 1e-12;
/// Stationarity tolerance, componentwise against the magnitudes of the terms of
/// H m + q + Gᵀλ (see the module doc).
pub const EPS_STATIONARITY: f64 = 1e-12;
/// A guessed row whose Gram–Schmidt remainder is at most this fraction of its length is
/// treated as dependent on the rows kept before it. √ε: exact dependence leaves ~1e-16, and a
/// row dropped wrongly is caught by the certificate (it costs a fallback, never accuracy).
pub const RANK_TOL: f64 = 1.5e-8;
/// Working-set corrections before a polish gives up (at least one per constraint row): the
/// interior-point guess is usually right or one row off.
pub const MAX_CORRECTIONS: usize = 16;
/// Steps of iterative refinement of each KKT solve (one usually suffices; the second costs a
/// few matrix-vector products and covers the worse-conditioned working sets).
pub const REFINEMENT_STEPS: usize = 2;

/// Why a polish was rejected (the caller applies the interior-point answer instead).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Clarabel's duals or slacks, or the polished point, are not finite.
    NotFinite,
    /// The polished m violates a constraint: the guess missed an active row.
    Primal,
    /// A multiplier is negative: the guess holds a row that is not active at the optimum.
    Dual,
    /// A row with a non-zero multiplier is not active.
    Complementarity,
    /// The stationarity residual exceeds its tolerance (ill-conditioned active set).
    Stationarity,
}

/// One QP instance, min ½ mᵀHm + qᵀm s.t. G m ≤ b, with its unconstrained minimiser and the
/// magnitudes of the terms that formed q and b: q = F θ and b = w + S θ are rounded with their
/// terms, not with their (possibly cancelling) sums, and so is m_u = U θ (U = −H⁻¹F), so the
/// certificate measures its residuals against these.
#[derive(Debug, Clone, Copy)]
pub struct Instance<'a> {
    /// Hessian H (nm × nm), positive definite.
    pub h: &'a DMatrix<f64>,
    /// Constraint matrix G (nc × nm).
    pub g: &'a DMatrix<f64>,
    /// Linear term q (nm).
    pub q: &'a DVector<f64>,
    /// Constraint bound b (nc).
    pub b: &'a DVector<f64>,
    /// The unconstrained minimiser −H⁻¹q (nm).
    pub m_u: &'a DVector<f64>,
    /// Per variable, |H| (|U| |θ|) + |F| |θ|: the scale of the rounding of H m_u + q.
    pub q_terms: &'a DVector<f64>,
    /// Per row, |w| + |S| |θ|: the scale of the rounding of b.
    pub b_terms: &'a DVector<f64>,
}

/// The factorisations a polish reuses for every solve of one QP law.
#[derive(Debug, Clone)]
pub struct Polisher {
    /// H = L Lᵀ, L lower triangular.
    l: DMatrix<f64>,
    /// V = L⁻¹ Gᵀ (nm × nc): the constraint rows in the Hessian's metric.
    v: DMatrix<f64>,
    /// ‖v_i‖.
    v_norm: Vec<f64>,
    /// The last polished moves (all nm of them).
    m: DVector<f64>,
    /// The last multipliers (nc; zero on rows taken as inactive).
    lambda: DVector<f64>,
}

impl Polisher {
    /// Factorises for the Hessian `h` (its Cholesky factor `l`) and constraint matrix `g`.
    pub fn new(l: &DMatrix<f64>, g: &DMatrix<f64>) -> Option<Self> {
        let v = l.solve_lower_triangular(&g.transpose())?;
        let v_norm = v.column_iter().map(|c| c.norm()).collect();
        Some(Polisher {
            l: l.clone(),
            v,
            v_norm,
            m: DVector::zeros(g.ncols()),
            lambda: DVector::zeros(g.nrows()),
        })
    }

    /// The moves of the last accepted polish.
    pub fn moves(&self) -> &DVector<f64> {
        &self.m
    }

    /// The multipliers of the last accepted polish (one per constraint row, ≥ −tolerance).
    pub fn multipliers(&self) -> &DVector<f64> {
        &self.lambda
    }

    /// Polishes the interior-point answer (duals `z`, slacks `s`) of `qp`. On success
    /// [`Self::moves`] and [`Self::multipliers`] hold the certified solution.
    pub fn polish(&mut self, qp: &Instance, z: &[f64], s: &[f64]) -> Result<(), Rejection> {
        let nc = qp.g.nrows();
        if !z.iter().chain(s).all(|v| v.is_finite()) {
            return Err(Rejection::NotFinite);
        }
        // Pull z_i ‖v_i‖ and distance s_i / ‖v_i‖, both y-lengths.
        let pull = |i: usize| z[i] * self.v_norm[i];
        let mut working: Vec<usize> =
            (0..nc).filter(|&i| pull(i) > s[i] / self.v_norm[i]).collect();
        working.sort_by(|&a, &b| pull(b).total_cmp(&pull(a)).then(a.cmp(&b)));
        self.correct_and_certify(qp, working, MAX_CORRECTIONS.max(nc))
    }

    /// Solves `qp` from the working set `rows` (e.g. the active set certified at a
    /// neighbouring θ) instead of an interior-point answer: the same corrections (at most
    /// `corrections` of them) and the same certificate as [`Self::polish`], so an accepted
    /// point is the minimiser whatever the start was.
    pub fn solve_from(
        &mut self,
        qp: &Instance,
        rows: &[usize],
        corrections: usize,
    ) -> Result<(), Rejection> {
        self.correct_and_certify(qp, rows.to_vec(), corrections)
    }

    /// Steps 2–6 of the method from the working set `working` (strongest first).
    fn correct_and_certify(
        &mut self,
        qp: &Instance,
        mut working: Vec<usize>,
        corrections: usize,
    ) -> Result<(), Rejection> {
        let (g, b, m_u) = (qp.g, qp.b, qp.m_u);
        let nc = g.nrows();
        let y_u = self.l.tr_mul(m_u);
        let y_scale = 1.0 + y_u.amax();
        let dual_tol = EPS_DUAL * y_scale;
        let mut y = y_u.clone();
        let mut seen: Vec<Vec<usize>> = Vec::new();
        let mut last = Rejection::Primal;
        for _ in 0..=corrections {
            self.lambda.fill(0.0);
            if working.is_empty() {
                // Bit for bit the unconstrained minimiser, as the shortcut applies it.
                self.m.copy_from(m_u);
                y.copy_from(&y_u);
            } else {
                working = self.kkt_solve(qp, &working, &y_u, &mut y);
            }
            if !self.m.iter().all(|v| v.is_finite()) {
                return Err(Rejection::NotFinite);
            }
            let mut key = working.clone();
            key.sort_unstable();
            if seen.contains(&key) {
                // The corrections cycle: give up with the reason that sent us round.
                return Err(last);
            }
            seen.push(key);
            let tol = primal_tolerances(qp, &self.m);
            let slack = g * &self.m - b;
            let scaled = |i: usize| self.lambda[i] * self.v_norm[i];
            let negative = working
                .iter()
                .copied()
                .filter(|&i| scaled(i) < -dual_tol)
                .min_by(|&a, &b| scaled(a).total_cmp(&scaled(b)));
            if let Some(j) = negative {
                // A dependent row active at m but dropped may carry the multipliers the kept
                // ones cannot (primal degeneracy): λ ≥ 0 over all rows active at m.
                let active: Vec<usize> = (0..nc).filter(|&i| slack[i] >= -tol[i]).collect();
                if !(active.len() > working.len() && self.degenerate_multipliers(&active, &y_u, &y))
                {
                    last = Rejection::Dual;
                    working.retain(|&i| i != j);
                    continue;
                }
            }
            // The most violated row, in y-distance, joins the working set first in line.
            let violated = (0..nc).filter(|&i| slack[i] > tol[i]).max_by(|&a, &b| {
                (slack[a] / self.v_norm[a]).total_cmp(&(slack[b] / self.v_norm[b]))
            });
            if let Some(i) = violated {
                last = Rejection::Primal;
                working.insert(0, i);
                continue;
            }
            return self.certify(qp, y_scale);
        }
        Err(last)
    }

    /// Non-negative multipliers over the rows `active` at the current point, when they
    /// reproduce its stationarity (y_u − y = V_A λ to the stationarity tolerance); on success
    /// they replace the multipliers.
    fn degenerate_multipliers(
        &mut self,
        active: &[usize],
        y_u: &DVector<f64>,
        y: &DVector<f64>,
    ) -> bool {
        let e = self.v.select_columns(active);
        let d = y_u - y;
        let Some(lam) = nnls(&e, &d) else { return false };
        let scale = 1.0 + y_u.amax();
        if !((&e * &lam - &d).amax() <= EPS_STATIONARITY * scale) {
            return false;
        }
        self.lambda.fill(0.0);
        for (k, &i) in active.iter().enumerate() {
            self.lambda[i] = lam[k];
        }
        true
    }

    /// Solves the KKT system of the independent rows among `guess` (strongest pull first):
    /// writes m, y = Lᵀ m and the multipliers, returns the rows kept (in `guess` order).
    fn kkt_solve(
        &mut self,
        qp: &Instance,
        guess: &[usize],
        y_u: &DVector<f64>,
        y: &mut DVector<f64>,
    ) -> Vec<usize> {
        let (h, g, q, b) = (qp.h, qp.g, qp.q, qp.b);
        // Which rows: greedy in pull order, so a dependent row loses to the ones that pull
        // harder. Then the factorisation again in index order, so that the polished point
        // depends only on the set, not on Clarabel's duals (bit for bit the same answer at any
        // interior-point tolerance that finds the same active set).
        let (chosen, _, _) = self.orthogonalise(guess);
        let mut sorted = chosen.clone();
        sorted.sort_unstable();
        let (kept, qs, r) = self.orthogonalise(&sorted);
        let b_w: Vec<f64> = kept.iter().map(|&i| b[i]).collect();
        let (y0, mut lam) = range_space(&qs, &r, y_u, &b_w);
        let mut m = self.l.tr_solve_lower_triangular(&y0).unwrap_or_else(|| y0.map(|_| f64::NAN));
        // Iterative refinement with the same factors: forming y = y_u − Q(…) cancels when the
        // multipliers are large (10⁵ on the Citation QP), which left active rows off by 1e-11;
        // the correction [H Aᵀ; A 0][δm; δλ] = [−(H m + q + Aᵀλ); b_W − A m] restores them to
        // rounding.
        for _ in 0..REFINEMENT_STEPS {
            let mut r_d = -(h * &m + q);
            for (a, &i) in kept.iter().enumerate() {
                r_d.axpy(-lam[a], &g.row(i).transpose(), 1.0);
            }
            let r_p: Vec<f64> = kept.iter().map(|&i| b[i] - g.row(i).dot(&m.transpose())).collect();
            let Some(t) = self.l.solve_lower_triangular(&r_d) else { break };
            let (dy, dlam) = range_space(&qs, &r, &t, &r_p);
            let Some(dm) = self.l.tr_solve_lower_triangular(&dy) else { break };
            m += dm;
            for (l, d) in lam.iter_mut().zip(&dlam) {
                *l += d;
            }
        }
        y.copy_from(&self.l.tr_mul(&m));
        self.m = m;
        for (a, &i) in kept.iter().enumerate() {
            self.lambda[i] = lam[a];
        }
        // Rows the second pass dropped (a borderline rank decision) leave the working set.
        chosen.into_iter().filter(|i| kept.contains(i)).collect()
    }

    /// Modified Gram–Schmidt on the columns `rows` of V in the given order, skipping those
    /// that depend on the ones before: the rows kept, Q's columns and R (V_kept = Q R).
    fn orthogonalise(&self, rows: &[usize]) -> (Vec<usize>, Vec<DVector<f64>>, DMatrix<f64>) {
        let nm = self.l.nrows();
        let mut qs: Vec<DVector<f64>> = Vec::with_capacity(nm);
        let mut r = DMatrix::zeros(nm, nm);
        let mut kept = Vec::with_capacity(nm);
        for &i in rows {
            if kept.len() == nm {
                break;
            }
            let mut u = self.v.column(i).clone_owned();
            let mut coef = vec![0.0; kept.len()];
            // Gram–Schmidt twice ("twice is enough", Giraud et al. 2005): orthogonal to
            // rounding even for nearly dependent rows.
            for _ in 0..2 {
                for (j, qj) in qs.iter().enumerate() {
                    let c = qj.dot(&u);
                    coef[j] += c;
                    u.axpy(-c, qj, 1.0);
                }
            }
            let norm = u.norm();
            if !(norm > RANK_TOL * self.v_norm[i]) {
                continue;
            }
            let k = kept.len();
            for (j, c) in coef.iter().enumerate() {
                r[(j, k)] = *c;
            }
            r[(k, k)] = norm;
            qs.push(u / norm);
            kept.push(i);
        }
        (kept, qs, r)
    }

    /// The KKT certificate of the module doc on (m, λ).
    fn certify(&self, qp: &Instance, y_scale: f64) -> Result<(), Rejection> {
        let (h, g) = (qp.h, qp.g);
        let (m, lam) = (&self.m, &self.lambda);
        let tol = primal_tolerances(qp, m);
        let slack = g * m - qp.b;
        if (0..g.nrows()).any(|i| slack[i] > tol[i]) {
            return Err(Rejection::Primal);
        }
        if (0..g.nrows()).any(|i| lam[i] * self.v_norm[i] < -EPS_DUAL * y_scale) {
            return Err(Rejection::Dual);
        }
        #[allow(clippy::float_cmp, reason = "λ_i = 0 exactly marks a row taken as inactive")]
        if (0..g.nrows()).any(|i| lam[i] != 0.0 && slack[i].abs() > tol[i]) {
            return Err(Rejection::Complementarity);
        }
        let residual = h * m + qp.q + g.tr_mul(lam);
        for j in 0..m.len() {
            // Rounding of H m + q + Gᵀλ: its terms' magnitudes, componentwise.
            let hm: f64 = h.row(j).iter().zip(m.iter()).map(|(a, x)| (a * x).abs()).sum();
            let gl: f64 = g.column(j).iter().zip(lam.iter()).map(|(a, l)| (a * l).abs()).sum();
            let scale = 1.0 + qp.q_terms[j] + hm + gl;
            if !(residual[j].abs() <= EPS_STATIONARITY * scale) {
                return Err(Rejection::Stationarity);
            }
        }
        Ok(())
    }
}

/// The range-space solve with V_W = Q R: the minimiser y of ½‖y − y_u‖² on V_Wᵀ y = b_W,
/// y = y_u − Q (Qᵀ y_u − R⁻ᵀ b_W), and its multipliers λ_W = R⁻¹ (Qᵀ y_u − R⁻ᵀ b_W).
fn range_space(
    qs: &[DVector<f64>],
    r: &DMatrix<f64>,
    y_u: &DVector<f64>,
    b_w: &[f64],
) -> (DVector<f64>, Vec<f64>) {
    let k = qs.len();
    // c = R⁻ᵀ b_W (forward substitution), d = Qᵀ y_u − c.
    let mut c = vec![0.0; k];
    for a in 0..k {
        let acc = (0..a).fold(b_w[a], |acc, j| acc - r[(j, a)] * c[j]);
        c[a] = acc / r[(a, a)];
    }
    let d: Vec<f64> = (0..k).map(|a| qs[a].dot(y_u) - c[a]).collect();
    let mut y = y_u.clone();
    for (da, qa) in d.iter().zip(qs) {
        y.axpy(-da, qa, 1.0);
    }
    // λ_W = R⁻¹ d (back substitution).
    let mut lam = vec![0.0; k];
    for a in (0..k).rev() {
        let acc = (a + 1..k).fold(d[a], |acc, j| acc - r[(a, j)] * lam[j]);
        lam[a] = acc / r[(a, a)];
    }
    (y, lam)
}

/// Per row, the primal tolerance ε_p (1 + |w_i| + (|S||θ|)_i + Σ_j |g_ij m_j|): rounding of
/// g_i m − b_i scales with its terms, not with their (possibly cancelling) sum.
fn primal_tolerances(qp: &Instance, m: &DVector<f64>) -> Vec<f64> {
    (0..qp.g.nrows())
        .map(|i| {
            let terms: f64 = qp.g.row(i).iter().zip(m.iter()).map(|(a, x)| (a * x).abs()).sum();
            EPS_PRIMAL * (1.0 + qp.b_terms[i] + terms)
        })
        .collect()
}
