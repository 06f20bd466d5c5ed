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
//!    from the equality system: it is implied by the kept rows where they are consistent.
//! 3. **KKT solve.** With the kept rows V_W = Q R: the minimiser of ½‖y − y_u‖² on
//!    V_Wᵀ y = b_W is y = y_u − Q (Qᵀ y_u − R⁻ᵀ b_W), its multipliers λ_W = R⁻¹(Qᵀ y_u − R⁻ᵀ b_W),
//!    and m = L⁻ᵀ y. This is the KKT system [H Aᵀ; A 0][m; λ] = [−q; b_A] solved by the
//!    range-space method, without forming A H⁻¹ Aᵀ (which would square its condition).
//! 4. **Degenerate multipliers.** When a kept row's multiplier is negative and more rows are
//!    active at m than were kept, the multipliers are not unique and the greedy choice of rows
//!    may have picked a wrong subset: λ ≥ 0 is then sought over all rows active at m by
//!    non-negative least squares ([`crate::linalg::nnls`]).
//! 5. **Certificate.** The candidate is accepted only when, with scale-aware tolerances
//!    ([`EPS_PRIMAL`], [`EPS_DUAL`], [`EPS_STATIONARITY`]):
//!    - primal feasibility: g_i m − b_i ≤ ε_p (1 + |b_i| + Σ_j |g_ij m_j|) for every row;
//!    - dual feasibility: λ_i ‖v_i‖ ≥ −ε_d (1 + ‖y_u‖_∞);
//!    - complementarity: every row with λ_i ≠ 0 has |g_i m − b_i| within its primal tolerance;
//!    - stationarity, checked in the original variables: ‖H m + q + Gᵀλ‖_∞ ≤
//!      ε_s (1 + ‖q‖_∞ + ‖H m‖_∞).
//!
//! A strictly convex QP has one minimiser, and a point that passes these checks is it to within
//! the tolerances (times the conditioning of H), whatever the active-set guess was: the guess
//! only decides whether the polish succeeds. The moves it returns come from a direct solve, so
//! they do not depend on the interior-point tolerance; a rejected polish is reported to the
//! caller, which falls back to the interior-point answer and counts it.

use nalgebra::{DMatrix, DVector};

use crate::linalg::nnls;

/// Relative primal-feasibility tolerance of the certificate. The polished m is exact up to
/// rounding (~1e-15 relative on the shipped QPs); 1e-9 leaves room for the conditioning of H
/// and still bounds the error of an accepted m far below the 1e-9 agreement the loops promise
/// on metrics of order one.
pub const EPS_PRIMAL: f64 = 1e-9;
/// Dual-feasibility tolerance: how negative a multiplier may be, as a y-length relative to
/// 1 + ‖y_u‖_∞ (a weakly active row's multiplier is 0 up to rounding).
pub const EPS_DUAL: f64 = 1e-9;
/// Stationarity tolerance, relative to 1 + ‖q‖_∞ + ‖H m‖_∞.
pub const EPS_STATIONARITY: f64 = 1e-9;
/// A guessed row whose Gram–Schmidt remainder is at most this fraction of its length is
/// treated as dependent on the rows kept before it. √ε: exact dependence leaves ~1e-16, and a
/// row dropped wrongly is caught by the certificate (it costs a fallback, never accuracy).
pub const RANK_TOL: f64 = 1.5e-8;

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

    /// Polishes the interior-point answer (duals `z`, slacks `s`) of the QP with Hessian `h`,
    /// linear term `q`, constraints `g m ≤ b`, whose unconstrained minimiser is `m_u`. On
    /// success [`Self::moves`] and [`Self::multipliers`] hold the certified solution.
    #[allow(clippy::too_many_arguments, reason = "the QP's data and the solver's answer")]
    pub fn polish(
        &mut self,
        h: &DMatrix<f64>,
        g: &DMatrix<f64>,
        q: &DVector<f64>,
        b: &DVector<f64>,
        m_u: &DVector<f64>,
        z: &[f64],
        s: &[f64],
    ) -> Result<(), Rejection> {
        let nc = g.nrows();
        if !z.iter().chain(s).all(|v| v.is_finite()) {
            return Err(Rejection::NotFinite);
        }
        // Pull z_i ‖v_i‖ and distance s_i / ‖v_i‖, both y-lengths.
        let pull = |i: usize| z[i] * self.v_norm[i];
        let mut guess: Vec<usize> =
            (0..nc).filter(|&i| pull(i) > s[i] / self.v_norm[i]).collect();
        guess.sort_by(|&a, &b| pull(b).total_cmp(&pull(a)).then(a.cmp(&b)));
        self.lambda.fill(0.0);
        let y_u = self.l.tr_mul(m_u);
        let y_scale = 1.0 + y_u.amax();
        let mut y = y_u.clone();
        if guess.is_empty() {
            // Bit for bit the unconstrained minimiser, as the shortcut applies it.
            self.m.copy_from(m_u);
        } else {
            let kept = self.kkt_solve(&guess, b, &y_u, &mut y);
            self.m = self.l.tr_solve_lower_triangular(&y).ok_or(Rejection::NotFinite)?;
            let negative =
                kept.iter().any(|&i| self.lambda[i] * self.v_norm[i] < -EPS_DUAL * y_scale);
            if negative {
                // More rows active than kept: look for λ ≥ 0 over all of them.
                let tol = primal_tolerances(g, b, &self.m);
                let slack = g * &self.m - b;
                let active: Vec<usize> = (0..nc).filter(|&i| slack[i] >= -tol[i]).collect();
                if active.len() > kept.len() {
                    let e = self.v.select_columns(&active);
                    let lam = nnls(&e, &(&y_u - &y)).ok_or(Rejection::Dual)?;
                    self.lambda.fill(0.0);
                    for (k, &i) in active.iter().enumerate() {
                        self.lambda[i] = lam[k];
                    }
                }
            }
        }
        if !self.m.iter().all(|v| v.is_finite()) {
            return Err(Rejection::NotFinite);
        }
        self.certify(h, g, q, b, y_scale)
    }

    /// Solves the KKT system of the independent rows among `guess` (in order): writes y and the
    /// multipliers, returns the rows kept.
    fn kkt_solve(
        &mut self,
        guess: &[usize],
        b: &DVector<f64>,
        y_u: &DVector<f64>,
        y: &mut DVector<f64>,
    ) -> Vec<usize> {
        let nm = self.l.nrows();
        let mut qs: Vec<DVector<f64>> = Vec::with_capacity(nm);
        let mut r = DMatrix::zeros(nm, nm);
        let mut kept = Vec::with_capacity(nm);
        for &i in guess {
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
        let k = kept.len();
        // c = R⁻ᵀ b_W (forward substitution), d = Qᵀ y_u − c.
        let mut c = vec![0.0; k];
        for a in 0..k {
            let acc = (0..a).fold(b[kept[a]], |acc, j| acc - r[(j, a)] * c[j]);
            c[a] = acc / r[(a, a)];
        }
        let d: Vec<f64> = (0..k).map(|a| qs[a].dot(y_u) - c[a]).collect();
        y.copy_from(y_u);
        for (da, qa) in d.iter().zip(&qs) {
            y.axpy(-da, qa, 1.0);
        }
        // λ_W = R⁻¹ d (back substitution).
        let mut lam = vec![0.0; k];
        for a in (0..k).rev() {
            let acc = (a + 1..k).fold(d[a], |acc, j| acc - r[(a, j)] * lam[j]);
            lam[a] = acc / r[(a, a)];
        }
        for (a, &i) in kept.iter().enumerate() {
            self.lambda[i] = lam[a];
        }
        kept
    }

    /// The KKT certificate of the module doc on (m, λ).
    fn certify(
        &self,
        h: &DMatrix<f64>,
        g: &DMatrix<f64>,
        q: &DVector<f64>,
        b: &DVector<f64>,
        y_scale: f64,
    ) -> Result<(), Rejection> {
        let m = &self.m;
        let tol = primal_tolerances(g, b, m);
        let slack = g * m - b;
        if (0..g.nrows()).any(|i| slack[i] > tol[i]) {
            return Err(Rejection::Primal);
        }
        let lam = &self.lambda;
        if (0..g.nrows()).any(|i| lam[i] * self.v_norm[i] < -EPS_DUAL * y_scale) {
            return Err(Rejection::Dual);
        }
        #[allow(clippy::float_cmp, reason = "λ_i = 0 exactly marks a row taken as inactive")]
        if (0..g.nrows()).any(|i| lam[i] != 0.0 && slack[i].abs() > tol[i]) {
            return Err(Rejection::Complementarity);
        }
        let hm = h * m;
        let residual = &hm + q + g.tr_mul(lam);
        let scale = 1.0 + q.amax() + hm.amax();
        if !(residual.amax() <= EPS_STATIONARITY * scale) {
            return Err(Rejection::Stationarity);
        }
        Ok(())
    }
}

/// Per row, the primal tolerance ε_p (1 + |b_i| + Σ_j |g_ij m_j|): rounding of g_i m − b_i
/// scales with its terms, not with their (possibly cancelling) sum.
fn primal_tolerances(g: &DMatrix<f64>, b: &DVector<f64>, m: &DVector<f64>) -> Vec<f64> {
    (0..g.nrows())
        .map(|i| {
            let terms: f64 = g.row(i).iter().zip(m.iter()).map(|(a, x)| (a * x).abs()).sum();
            EPS_PRIMAL * (1.0 + b[i].abs() + terms)
        })
        .collect()
}
