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
//!    step goes to Clarabel as before.
//! 2. **Clarabel.** Only q = F θ and b = w + S θ change (`update_q` / `update_b`, which need
//!    presolve off).
//! 3. **Polish** ([`polish`]): the active set guessed from Clarabel's duals and slacks, its KKT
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

use crate::control::QpLaw;
use polish::Polisher;

/// Settings of the online MPC QPs.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSettings {
    /// Iteration limit (Clarabel default 200).
    pub max_iter: u32,
    /// Absolute and relative gap / feasibility tolerance (Clarabel default 1e-8).
    pub tolerance: f64,
    /// Polish every interior-point answer on its active set (default true; false applies
    /// Clarabel's answer as it is, so the moves carry its tolerance).
    pub polish: bool,
    /// Apply the unconstrained minimiser without calling Clarabel when it is feasible
    /// (default true; false sends every step to Clarabel, for comparisons).
    pub unconstrained_shortcut: bool,
}

impl Default for QpSettings {
    fn default() -> Self {
        QpSettings { max_iter: 200, tolerance: 1e-8, polish: true, unconstrained_shortcut: true }
    }
}

/// How one step's command was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpRoute {
    /// The unconstrained minimiser was feasible; Clarabel was not called.
    Unconstrained,
    /// Clarabel, then a polish that passed its certificate.
    Polished,
    /// Clarabel's answer as it is: the polish was rejected (a counted fallback).
    PolishRejected(polish::Rejection),
    /// Clarabel's answer as it is, polish switched off.
    InteriorPoint,
    /// Clarabel returned no solution (the command is left untouched).
    Failed,
}

/// Result of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpStep {
    /// How the command was found.
    pub route: QpRoute,
    /// Interior-point iterations (0 for the shortcut).
    pub iterations: u32,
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
        self.route != QpRoute::Unconstrained
    }
}

/// A reusable solver for one `QpLaw`.
pub struct QpSolver {
    solver: DefaultSolver<f64>,
    law: QpLaw,
    settings: QpSettings,
    /// −H⁻¹F (nm × nθ): the unconstrained minimiser per θ.
    unconstrained_gain: DMatrix<f64>,
    polisher: Polisher,
    q: DVector<f64>,
    b: DVector<f64>,
    m_u: DVector<f64>,
    /// The last applied moves (all nm).
    m: DVector<f64>,
    /// The multipliers that go with them (see [`Self::multipliers`]).
    lambda: DVector<f64>,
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
        let unconstrained_gain = -chol.solve(&law.f);
        let polisher = Polisher::new(&chol.l(), &law.g)
            .ok_or("the QP Hessian's Cholesky factor is singular")?;
        if !unconstrained_gain.iter().all(|v| v.is_finite()) {
            return Err("the QP's unconstrained minimiser is not finite".into());
        }
        let p = dense_to_csc(nm, nm, |i, j| law.h[(i, j)], true);
        let a = dense_to_csc(nc, nm, |i, j| law.g[(i, j)], false);
        let q = vec![0.0; nm];
        let b: Vec<f64> = law.w.iter().copied().collect();
        let cones = [SupportedConeT::NonnegativeConeT(nc)];
        let s = DefaultSettings {
            verbose: false,
            presolve_enable: false,
            max_iter: settings.max_iter,
            tol_gap_abs: settings.tolerance,
            tol_gap_rel: settings.tolerance,
            tol_feas: settings.tolerance,
            ..DefaultSettings::default()
        };
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, s).map_err(|e| e.to_string())?;
        Ok(QpSolver {
            solver,
            law: law.clone(),
            settings: settings.clone(),
            unconstrained_gain,
            polisher,
            q: DVector::zeros(nm),
            b: DVector::from_vec(b),
            m_u: DVector::zeros(nm),
            m: DVector::zeros(nm),
            lambda: DVector::zeros(nc),
        })
    }

    /// All moves of the last step that wrote a command (nm; the first `nu` are applied).
    pub fn moves(&self) -> &DVector<f64> {
        &self.m
    }

    /// The multipliers (one per constraint row) certified with the last polished step; zero
    /// after a shortcut step (no constraint active), not meaningful after any other route.
    pub fn multipliers(&self) -> &DVector<f64> {
        &self.lambda
    }

    /// Solves at θ and writes the first move into `u`. On failure `u` is left untouched.
    pub fn solve(&mut self, theta: &DVector<f64>, u: &mut DVector<f64>) -> QpStep {
        let law = &self.law;
        self.b.copy_from(&law.w);
        self.b.gemv(1.0, &law.s, theta, 1.0);
        self.m_u.gemv(1.0, &self.unconstrained_gain, theta, 0.0);
        if self.settings.unconstrained_shortcut && feasible(&law.g, &self.m_u, &self.b) {
            self.m.copy_from(&self.m_u);
            self.lambda.fill(0.0);
            u.rows_mut(0, law.nu).copy_from(&self.m.rows(0, law.nu));
            return QpStep { route: QpRoute::Unconstrained, iterations: 0, time_us: 0.0 };
        }
        self.q.gemv(1.0, &law.f, theta, 0.0);
        let start = Instant::now();
        let updated = self
            .solver
            .update_q(self.q.data.as_vec())
            .and_then(|_| self.solver.update_b(self.b.data.as_vec()));
        if updated.is_err() {
            return QpStep { route: QpRoute::Failed, iterations: 0, time_us: 0.0 };
        }
        self.solver.solve();
        let sol = &self.solver.solution;
        let iterations = sol.iterations;
        let solved = matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved)
            && sol.x.iter().all(|v| v.is_finite());
        let route = if !solved {
            QpRoute::Failed
        } else if !self.settings.polish {
            QpRoute::InteriorPoint
        } else {
            match self.polisher.polish(
                &law.h, &law.g, &self.q, &self.b, &self.m_u, &sol.z, &sol.s,
            ) {
                Ok(()) => QpRoute::Polished,
                Err(why) => QpRoute::PolishRejected(why),
            }
        };
        match route {
            QpRoute::Polished => {
                self.m.copy_from(self.polisher.moves());
                self.lambda.copy_from(self.polisher.multipliers());
            }
            QpRoute::InteriorPoint | QpRoute::PolishRejected(_) => {
                self.m.copy_from_slice(&sol.x);
            }
            QpRoute::Failed | QpRoute::Unconstrained => {}
        }
        if route != QpRoute::Failed {
            u.rows_mut(0, law.nu).copy_from(&self.m.rows(0, law.nu));
        }
        let time_us = start.elapsed().as_secs_f64() * 1e6;
        QpStep { route, iterations, time_us }
    }
}

/// G m ≤ b row by row, in floating point with no allowance (see the module doc); false for a
/// non-finite m.
fn feasible(g: &DMatrix<f64>, m: &DVector<f64>, b: &DVector<f64>) -> bool {
    (0..g.nrows()).all(|i| g.row(i).iter().zip(m.iter()).map(|(a, x)| a * x).sum::<f64>() <= b[i])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::AffineLaw;
    use nalgebra::DMatrix;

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
