//! The Clarabel runner for `Qp` laws: one solver per worker and controller, set up once from
//! the constant Hessian and constraint matrix; per step only q = F θ and b = w + S θ change
//! (`update_q` / `update_b`, which need presolve off). A solve that does not return a
//! solution is counted, and the caller holds the previous command: data, never a panic.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::DVector;

use crate::control::QpLaw;

/// Interior-point settings for the online MPC QPs.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSettings {
    /// Iteration limit (Clarabel default 200).
    pub max_iter: u32,
    /// Absolute and relative gap / feasibility tolerance (Clarabel default 1e-8).
    pub tolerance: f64,
}

impl Default for QpSettings {
    fn default() -> Self {
        QpSettings { max_iter: 200, tolerance: 1e-8 }
    }
}

/// Result of one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpStep {
    /// Whether a solution (Solved or AlmostSolved) was returned.
    pub solved: bool,
    /// Iterations used.
    pub iterations: u32,
    /// Wall time of the solve (µs).
    pub time_us: f64,
}

/// A reusable solver for one `QpLaw`.
pub struct QpSolver {
    solver: DefaultSolver<f64>,
    law: QpLaw,
    q: Vec<f64>,
    b: Vec<f64>,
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
    /// Sets the solver up for `law` (at θ = 0).
    pub fn new(law: &QpLaw, settings: &QpSettings) -> Result<Self, String> {
        let nm = law.h.nrows();
        let nc = law.g.nrows();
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
        Ok(QpSolver { solver, law: law.clone(), q, b })
    }

    /// Solves at θ and writes the first move into `u`. On failure `u` is left untouched.
    pub fn solve(&mut self, theta: &DVector<f64>, u: &mut DVector<f64>) -> QpStep {
        let law = &self.law;
        for (i, qi) in self.q.iter_mut().enumerate() {
            *qi = law.f.row(i).dot(&theta.transpose());
        }
        for (i, bi) in self.b.iter_mut().enumerate() {
            *bi = law.w[i] + law.s.row(i).dot(&theta.transpose());
        }
        let start = Instant::now();
        let updated = self.solver.update_q(&self.q).and_then(|_| self.solver.update_b(&self.b));
        if updated.is_err() {
            return QpStep { solved: false, iterations: 0, time_us: 0.0 };
        }
        self.solver.solve();
        let time_us = start.elapsed().as_secs_f64() * 1e6;
        let sol = &self.solver.solution;
        let solved = matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved)
            && sol.x.iter().all(|v| v.is_finite());
        if solved {
            for j in 0..law.nu {
                u[j] = sol.x[j];
            }
        }
        QpStep { solved, iterations: sol.iterations, time_us }
    }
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
            assert!(r.solved);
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
        assert!(!r.solved);
        assert!((u[0] - 7.0).abs() < 1e-15, "u must be left untouched on failure");
    }
}
