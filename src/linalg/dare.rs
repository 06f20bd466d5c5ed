//! Discrete algebraic Riccati equation (DARE) and the discrete LQR gain.
//!
//! Equation (scipy `solve_discrete_are` convention):
//! `AᵀXA − X − AᵀXB (R + BᵀXB)⁻¹ BᵀXA + Q = 0`, equivalently `X = Aᵀ X (I + G X)⁻¹ A + Q`
//! with `G = B R⁻¹ Bᵀ`.
//!
//! Method:
//! 1. Structure-preserving doubling (SDA; Chu, Fan & Lin 2005), which also serves the CARE
//!    solver after a Cayley transform. With `E₀ = A, G₀ = G, H₀ = Q` and `W = I + G_k H_k`:
//!    `E_{k+1} = E_k W⁻¹ E_k`, `G_{k+1} = G_k + E_k W⁻¹ G_k E_kᵀ`,
//!    `H_{k+1} = H_k + E_kᵀ H_k W⁻¹ E_k`. H_k → X quadratically, with error ~ ρ(A − BK)^{2^{k+1}},
//!    so even a closed loop with spectral radius 0.9999 needs only ~20 steps. For Q ⪰ 0 only
//!    symmetric positive semi-definite G and H appear, so `W` (similar to I + G^{½} H G^{½}) is
//!    always invertible.
//! 2. Up to three Newton (Hewer) refinement steps in correction form (a Stein equation for the
//!    closed loop with the residual as right-hand side), kept only if they lower the residual.
//! 3. Acceptance: relative residual ≤ 1e-8 and closed loop `A − BK` Schur-stable.
//! 4. SDA converges to the stabilising solution when (A, B) is stabilisable and (Q, A) is
//!    detectable. When (Q, A) is not detectable (e.g. an unstable mode Q does not weight), SDA
//!    finds a non-stabilising solution; then Hewer's iteration is run from a stabilising gain
//!    (that of the same problem with `Q + αI`), which converges to the stabilising solution
//!    whenever one exists.
//! 5. If all fails, PBH tests name the structural reason: an uncontrollable mode with |λ| ≥ 1
//!    ("(A, B) not stabilisable"), or a mode on the unit circle unobservable through Q (the
//!    symplectic pencil then has eigenvalues on the unit circle).

use nalgebra::DMatrix;

use super::checks::{
    badly_scaled, fmt_eig, input_weight_overflow, riccati_inputs, uncontrollable_mode,
    unobservable_mode,
};
use super::lyapunov::smith;
use super::{LinalgError, all_finite, spectral_radius, symmetrise};

/// SDA stops when the relative change of H falls below this: with quadratic convergence the
/// next change would be far below rounding.
const SDA_STOP: f64 = 1e-14;
/// Once the relative change is below this, at most [`SDA_EXTRA`] more steps are taken: the
/// error after the next step is about the square of this (1e-16), so any further changes are
/// round-off noise, which must not keep the loop spinning.
const SDA_NEAR: f64 = 1e-8;
/// See [`SDA_NEAR`].
const SDA_EXTRA: usize = 2;
/// Cap on doubling steps: 2^60 Riccati steps. Reached only when the symplectic pencil has
/// (near-)unit-circle eigenvalues, where convergence degrades to linear.
const SDA_MAX: usize = 60;
/// Accepted relative residual of a Riccati solution (see [`dare_residual`]). Well-posed problems
/// reach 1e-15..1e-12; 1e-8 rejects only genuinely wrong answers.
pub(crate) const RICCATI_RESIDUAL_TOL: f64 = 1e-8;
/// Refinement is attempted only above this relative residual; below it a Newton step cannot
/// improve X meaningfully.
pub(crate) const REFINE_ABOVE: f64 = 1e-13;
/// Cap on Hewer/Kleinman iterations in the fallback (each is one Lyapunov solve; convergence is
/// monotone and eventually quadratic).
pub(crate) const NEWTON_MAX: usize = 50;

/// Why SDA stopped without a usable result.
#[derive(Debug)]
pub(crate) enum SdaFailure {
    /// `I + G H` became numerically singular or an iterate became non-finite.
    Breakdown(usize),
    /// The iteration cap was reached.
    Cap(usize),
}

/// Structure-preserving doubling on the standard symplectic form `(E, G, H)`; returns the limit
/// of H and the number of steps.
pub(crate) fn sda(
    e0: &DMatrix<f64>,
    g0: &DMatrix<f64>,
    h0: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, usize), SdaFailure> {
    let n = e0.nrows();
    let ident = DMatrix::<f64>::identity(n, n);
    let mut e = e0.clone();
    let mut g = symmetrise(g0);
    let mut h = symmetrise(h0);
    let mut extra: Option<usize> = None;
    for k in 1..=SDA_MAX {
        let w = &ident + &g * &h;
        let lu = w.lu();
        // W⁻¹ [E | G] in one factorisation.
        let mut rhs = DMatrix::zeros(n, 2 * n);
        rhs.view_mut((0, 0), (n, n)).copy_from(&e);
        rhs.view_mut((0, n), (n, n)).copy_from(&g);
        let Some(sol) = lu.solve(&rhs).filter(all_finite) else {
            return Err(SdaFailure::Breakdown(k));
        };
        let w_e = sol.view((0, 0), (n, n));
        let w_g = sol.view((0, n), (n, n));
        let e_next = &e * w_e;
        let g_next = symmetrise(&(&g + &e * w_g * e.transpose()));
        let h_next = symmetrise(&(&h + e.transpose() * &h * w_e));
        if !all_finite(&e_next) || !all_finite(&g_next) || !all_finite(&h_next) {
            return Err(SdaFailure::Breakdown(k));
        }
        let hn = h_next.norm();
        let change = (&h_next - &h).norm() / hn.max(f64::MIN_POSITIVE);
        e = e_next;
        g = g_next;
        h = h_next;
        if change <= SDA_STOP || hn == 0.0 {
            return Ok((h, k));
        }
        match extra {
            Some(0) => return Ok((h, k)),
            Some(left) => extra = Some(left - 1),
            None if change <= SDA_NEAR => extra = Some(SDA_EXTRA - 1),
            None => {}
        }
    }
    Err(SdaFailure::Cap(SDA_MAX))
}

/// `K = (R + BᵀXB)⁻¹ BᵀXA`, by Cholesky (the matrix is SPD for R ≻ 0, X ⪰ 0), falling back to
/// LU for the indefinite X met during failed attempts.
fn gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let btx = b.transpose() * x;
    let s = symmetrise(&(r + &btx * b));
    let rhs = btx * a;
    let k = match s.clone().cholesky() {
        Some(ch) => ch.solve(&rhs),
        None => s.lu().solve(&rhs)?,
    };
    all_finite(&k).then_some(k)
}

/// DARE residual matrix `AᵀXA − X − AᵀXBK + Q` (for K = K(X)) and its relative size: the
/// Frobenius norm divided by the sum of the norms of the terms, so that it measures
/// cancellation relative to the size of the equation's parts.
fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> (DMatrix<f64>, f64) {
    let atxa = a.transpose() * x * a;
    let atxbk = a.transpose() * x * b * k;
    let res = symmetrise(&(&atxa - x - &atxbk + q));
    let scale = atxa.norm() + x.norm() + atxbk.norm() + q.norm();
    let rel = if scale > 0.0 { res.norm() / scale } else { res.norm() };
    (res, rel)
}

/// A candidate solution with its gain, residual and closed-loop spectral radius.
struct Candidate {
    x: DMatrix<f64>,
    k: DMatrix<f64>,
    /// Residual matrix, kept for the Newton correction.
    res: DMatrix<f64>,
    residual: f64,
    rho: f64,
}

/// Margin below 1 required of the closed-loop spectral radius. A mode exactly on the unit circle
/// that the input cannot move is computed as 1 ± a few ε; the margin makes such a loop count as
/// not stable, and is far below any physically meaningful decay rate.
const SCHUR_MARGIN: f64 = 1e-12;

/// Schur stability with margin; NaN (eigenvalues not computable) counts as not stable.
fn schur_stable(rho: f64) -> bool {
    rho < 1.0 - SCHUR_MARGIN
}

impl Candidate {
    fn acceptable(&self) -> bool {
        self.residual <= RICCATI_RESIDUAL_TOL && schur_stable(self.rho)
    }
}

fn evaluate(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: DMatrix<f64>,
) -> Option<Candidate> {
    let x = symmetrise(&x);
    let k = gain(a, b, r, &x)?;
    let (res, residual) = dare_residual(a, b, q, &x, &k);
    // NaN radius (eigenvalues failed) compares as not stable in `acceptable`.
    let rho = spectral_radius(&(a - b * &k));
    Some(Candidate { x, k, res, residual, rho })
}

/// One Newton (Hewer) step in correction form: X' = X + Δ with
/// `Acᵀ Δ Ac − Δ + Res(X) = 0`, `Ac = A − BK(X)`. This equals Hewer's step
/// (`Acᵀ X' Ac − X' + Q + KᵀRK = 0`, since the bracket `AcᵀXAc − X + Q + KᵀRK` is exactly the
/// residual for K = K(X)), but solving for the small Δ instead of the large X' puts the Stein
/// solver's rounding error on Δ only: on nearly uncontrollable problems (‖X‖ ≫ ‖Q‖) that is the
/// difference between ~1e-10 and ~1e-13 relative accuracy.
fn newton_step(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    c: &Candidate,
) -> Option<Candidate> {
    let ac = a - b * &c.k;
    let delta = smith(&ac.transpose(), &c.res, "dare (Newton step)").ok()?;
    evaluate(a, b, q, r, &c.x + delta)
}

/// Newton refinement: up to three steps, each kept only if it lowers the residual and keeps the
/// closed loop stable.
fn refine(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    mut best: Candidate,
) -> Candidate {
    for _ in 0..3 {
        if best.residual <= REFINE_ABOVE || !schur_stable(best.rho) {
            break;
        }
        match newton_step(a, b, q, r, &best) {
            Some(c) if c.residual < best.residual && schur_stable(c.rho) => best = c,
            _ => break,
        }
    }
    best
}

/// Residual below which a Hewer iterate that is still moving at the cap is accepted. By the
/// Hewer identity the residual of an iterate is −ΔKᵀ(R + BᵀXB)ΔK for the last gain change ΔK,
/// so creeping towards the stability boundary (gains still changing) leaves a residual of the
/// size of the steps squared, while an ill-conditioned X (a fast unstable mode against a tiny
/// Q: ‖X‖ ~ 1e7 in one direction, ~1e-6 in another) wanders in a direction the equation
/// barely constrains with every iterate solving it to rounding (~1e-14).
const STALLED_RESIDUAL: f64 = 1e-12;
/// Closed-loop spectral radius a stalled iterate must stay below to be accepted: well inside
/// the unit disc, so that no iterate near the boundary is taken for the stabilising solution.
const STALLED_RHO: f64 = 1.0 - 1e-6;

/// Hewer's iteration from the stabilising gain `k0`: X₁ solves the closed-loop Stein equation
/// `Acᵀ X Ac − X + Q + K₀ᵀRK₀ = 0`, then Newton steps follow. Converges monotonically to the
/// stabilising solution when (A, B) is stabilisable and no unit-circle mode is unobservable
/// through Q; `None` unless it converges (or stalls on an ill-conditioned X with every iterate
/// a solution to rounding, see [`STALLED_RESIDUAL`]).
fn hewer(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    k0: &DMatrix<f64>,
) -> Option<Candidate> {
    let ac = a - b * k0;
    let qk = q + k0.transpose() * r * k0;
    let x1 = smith(&ac.transpose(), &qk, "dare (Hewer step)").ok()?;
    let mut c = evaluate(a, b, q, r, x1)?;
    let mut extra: Option<usize> = None;
    let mut best: Option<Candidate> = None;
    for _ in 0..NEWTON_MAX {
        let next = newton_step(a, b, q, r, &c)?;
        let change = (&next.x - &c.x).norm() / next.x.norm().max(f64::MIN_POSITIVE);
        let prev = std::mem::replace(&mut c, next);
        if prev.rho < STALLED_RHO && best.as_ref().is_none_or(|b| prev.residual < b.residual) {
            best = Some(prev);
        }
        if change <= SDA_STOP {
            return Some(c);
        }
        match extra {
            Some(0) => return Some(c),
            Some(left) => extra = Some(left - 1),
            None if change <= SDA_NEAR => extra = Some(SDA_EXTRA - 1),
            None => {}
        }
    }
    // Still moving at the cap: either creeping towards the stability boundary (a unit-circle
    // mode unobservable through Q), whose iterates must not be mistaken for a solution, or
    // stalled on an ill-conditioned X whose iterates all solve the equation to rounding.
    best.filter(|b| b.residual <= STALLED_RESIDUAL)
}

/// Stabilising solution X of the discrete algebraic Riccati equation
/// `AᵀXA − X − AᵀXB (R + BᵀXB)⁻¹ BᵀXA + Q = 0` (scipy `solve_discrete_are(a, b, q, r)`).
///
/// `A` n×n, `B` n×m, `Q` n×n symmetric (normally ⪰ 0), `R` m×m symmetric positive definite.
/// The returned X is symmetric, satisfies the equation to a relative residual ≤ 1e-8
/// (typically ~1e-14), and makes `A − BK`, `K = (R + BᵀXB)⁻¹BᵀXA`, Schur-stable.
///
/// Errors: [`LinalgError::Dimension`] for shapes or non-symmetric Q/R; [`LinalgError::Singular`]
/// if R is not positive definite; [`LinalgError::NoStabilisingSolution`] if an input is
/// non-finite, (A, B) is not stabilisable (an uncontrollable mode with |λ| ≥ 1), or the
/// symplectic pencil has unit-circle eigenvalues (a unit-circle mode unobservable through Q);
/// [`LinalgError::NotConverged`] if neither structural reason applies but no candidate passed
/// the residual and stability checks (a numerical failure on an extremely ill-conditioned
/// problem; `residual` is the best candidate's, NaN if none).
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LinalgError> {
    const WHAT: &str = "dare";
    let inputs = riccati_inputs(WHAT, a, b, q, r)?;
    let (n, q, r) = (inputs.n, inputs.q, inputs.r);
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    if inputs.m > 0 && r.clone().cholesky().is_none() {
        return Err(LinalgError::Singular { what: "R" });
    }
    let g = input_weight(b, &r).ok_or_else(|| input_weight_overflow(WHAT, b, &r))?;

    let sda_result = sda(a, &g, &q);
    let mut iterations = match &sda_result {
        Ok((_, k)) => *k,
        Err(SdaFailure::Breakdown(k) | SdaFailure::Cap(k)) => *k,
    };
    let mut best: Option<Candidate> = None;
    if let Ok((x, _)) = sda_result
        && let Some(c) = evaluate(a, b, &q, &r, x)
    {
        let c = refine(a, b, &q, &r, c);
        if c.acceptable() {
            return Ok(c.x);
        }
        best = Some(c);
    }

    // Fallback: Hewer's iteration from the gain of a detectable auxiliary problem.
    let alpha = q.norm().max(1.0);
    let q_aux = &q + DMatrix::<f64>::identity(n, n) * alpha;
    if let Ok((x_aux, k_aux)) = sda(a, &g, &q_aux) {
        iterations += k_aux;
        if let Some(aux) = evaluate(a, b, &q_aux, &r, x_aux)
            && schur_stable(aux.rho)
            && let Some(c) = hewer(a, b, &q, &r, &aux.k)
        {
            let c = refine(a, b, &q, &r, c);
            if c.acceptable() {
                return Ok(c.x);
            }
            if best.as_ref().is_none_or(|b| c.residual < b.residual) {
                best = Some(c);
            }
        }
    }

    // Explain the failure: first scale, which makes the structural tests meaningless. The
    // margins are ~√ε-sized because a defective (Jordan) boundary eigenvalue is computed with
    // an error of that order; they only affect which error is reported, never whether a
    // solution is accepted.
    if let Some(detail) = badly_scaled(a, b, &q, &r) {
        return Err(LinalgError::BadlyScaled { what: WHAT, detail });
    }
    let unstable = |re: f64, im: f64| re.hypot(im) >= 1.0 - 1e-7;
    if let Some(l) = uncontrollable_mode(a, b, &unstable) {
        return Err(LinalgError::NoStabilisingSolution {
            what: WHAT,
            detail: format!(
                "(A, B) not stabilisable: mode λ = {} (|λ| = {:.6}) is uncontrollable",
                fmt_eig(l),
                l.0.hypot(l.1)
            ),
        });
    }
    let on_circle = |re: f64, im: f64| (re.hypot(im) - 1.0).abs() <= 1e-7;
    if let Some(l) = unobservable_mode(a, &q, &on_circle) {
        return Err(LinalgError::NoStabilisingSolution {
            what: WHAT,
            detail: format!(
                "symplectic pencil has eigenvalues on the unit circle: mode λ = {} is on the \
                 unit circle and unobservable through Q",
                fmt_eig(l)
            ),
        });
    }
    // No structural reason: (A, B) is stabilisable and no boundary mode is hidden from Q, so
    // a stabilising solution exists and the failure is numerical (typically an extremely
    // ill-conditioned problem, ‖X‖/‖Q‖ ≳ 1e9).
    Err(LinalgError::NotConverged {
        what: WHAT,
        iterations,
        residual: best.map_or(f64::NAN, |c| c.residual),
    })
}

/// `G = B R⁻¹ Bᵀ` via a Cholesky solve; `None` if R is not positive definite.
pub(crate) fn input_weight(b: &DMatrix<f64>, r: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = b.nrows();
    if b.ncols() == 0 {
        return Some(DMatrix::zeros(n, n));
    }
    let ch = r.clone().cholesky()?;
    let rinv_bt = ch.solve(&b.transpose());
    let g = symmetrise(&(b * rinv_bt));
    all_finite(&g).then_some(g)
}

/// Discrete LQR: returns `(K, X)` with X = [`dare`]`(A, B, Q, R)` and
/// `K = (R + BᵀXB)⁻¹ BᵀXA`, so that `u = −K x` minimises `Σ xᵀQx + uᵀRu` for `x⁺ = Ax + Bu`.
///
/// Errors: as [`dare`]; additionally [`LinalgError::Singular`] if `R + BᵀXB` cannot be solved.
pub fn dlqr_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>), LinalgError> {
    let x = dare(a, b, q, r)?;
    let k = gain(a, b, &symmetrise(r), &x).ok_or(LinalgError::Singular { what: "R + BᵀXB" })?;
    Ok((k, x))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scalar(v: f64) -> DMatrix<f64> {
        DMatrix::from_element(1, 1, v)
    }

    /// Positive root of the scalar DARE. Multiplying a²x − x − a²b²x²/(r + b²x) + q = 0 by
    /// (r + b²x) gives b²x² − (a²r − r + qb²) x − qr = 0, so
    /// x = [c + √(c² + 4b²qr)] / (2b²) with c = a²r − r + qb².
    fn scalar_dare(a: f64, b: f64, q: f64, r: f64) -> f64 {
        let c = a * a * r - r + q * b * b;
        (c + (c * c + 4.0 * b * b * q * r).sqrt()) / (2.0 * b * b)
    }

    #[test]
    fn scalar_closed_form() {
        for &(a, b, q, r) in &[(1.2, 0.5, 2.0, 0.3), (0.5, 1.0, 1.0, 1.0), (0.9999, 0.01, 1.0, 1.0)]
        {
            let x = dare(&scalar(a), &scalar(b), &scalar(q), &scalar(r)).expect("solvable");
            let want = scalar_dare(a, b, q, r);
            assert!((x[(0, 0)] - want).abs() < 1e-12 * want, "{a} {b} {q} {r}: {x} vs {want}");
            let (k, _) = dlqr_gain(&scalar(a), &scalar(b), &scalar(q), &scalar(r)).expect("ok");
            let k_want = b * want * a / (r + b * b * want);
            assert!((k[(0, 0)] - k_want).abs() < 1e-12 * k_want.abs());
        }
    }

    #[test]
    fn undetectable_unstable_mode_uses_newton_fallback() {
        // a = 2, b = 1, q = 0, r = 1: b²x² − (a²r − r) x = 0 → x ∈ {0, 3}. SDA with H₀ = Q = 0
        // stays at the non-stabilising x = 0 (closed loop 2); the stabilising x = 3 gives
        // k = 1.5 and closed loop 0.5.
        let x = dare(&scalar(2.0), &scalar(1.0), &scalar(0.0), &scalar(1.0)).expect("solvable");
        assert!((x[(0, 0)] - 3.0).abs() < 1e-12, "{x}");
    }

    #[test]
    fn double_integrator_residual_and_stability() {
        // Checked by the defining properties rather than a closed form.
        let dt = 0.1;
        let a = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[dt * dt / 2.0, dt]);
        let q = DMatrix::identity(2, 2);
        let r = scalar(0.1);
        let (k, x) = dlqr_gain(&a, &b, &q, &r).expect("solvable");
        let res = a.transpose() * &x * &a - &x - a.transpose() * &x * &b * &k + &q;
        assert!(res.norm() < 1e-12 * x.norm());
        assert!(spectral_radius(&(&a - &b * &k)) < 1.0);
        assert!((&x - x.transpose()).norm() < 1e-14 * x.norm());
    }

    #[test]
    fn unstabilisable_is_reported() {
        // Mode 1.5 is unstable and B = [0, 1]ᵀ cannot reach it.
        let a = DMatrix::from_row_slice(2, 2, &[1.5, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let err = dare(&a, &b, &DMatrix::identity(2, 2), &scalar(1.0)).expect_err("no solution");
        match err {
            LinalgError::NoStabilisingSolution { detail, .. } => {
                assert!(detail.contains("not stabilisable"), "{detail}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn unit_circle_mode_unobserved_is_reported() {
        // a = 1, q = 0: the only solution is x = 0 with closed loop 1 (not stabilising); the
        // symplectic pencil has a double eigenvalue at 1.
        let err = dare(&scalar(1.0), &scalar(1.0), &scalar(0.0), &scalar(1.0)).expect_err("none");
        match err {
            LinalgError::NoStabilisingSolution { detail, .. } => {
                assert!(detail.contains("unit circle"), "{detail}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn bad_inputs() {
        let a = DMatrix::identity(2, 2);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        assert!(matches!(dare(&a, &b, &q, &scalar(-1.0)), Err(LinalgError::Singular { .. })));
        assert!(matches!(dare(&a, &b, &q, &scalar(0.0)), Err(LinalgError::Singular { .. })));
        assert!(matches!(
            dare(&a, &b, &DMatrix::identity(3, 3), &scalar(1.0)),
            Err(LinalgError::Dimension { .. })
        ));
        assert_eq!(
            dare(
                &DMatrix::zeros(0, 0),
                &DMatrix::zeros(0, 0),
                &DMatrix::zeros(0, 0),
                &DMatrix::zeros(0, 0)
            ),
            Ok(DMatrix::zeros(0, 0))
        );
    }

    #[test]
    fn no_inputs_is_a_stein_equation() {
        // With m = 0 the DARE reduces to AᵀXA − X + Q = 0, solvable for stable A.
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.2, 0.0, -0.3]);
        let q = DMatrix::identity(2, 2);
        let x = dare(&a, &DMatrix::zeros(2, 0), &q, &DMatrix::zeros(0, 0)).expect("stable");
        let want = crate::linalg::dlyap(&a.transpose(), &q).expect("stable");
        assert!((&x - &want).norm() < 1e-13 * want.norm());
    }

    #[test]
    fn ill_conditioned_dual_problem_with_tiny_q_is_solved() {
        // Found by the model-file fuzzer: the Kalman dual of a 2-state model with a mode
        // e^(2.578·3) ≈ 2294 per 3 s period, C = [−0.753, −0.077], Q = 1e-6·I, R = 1. SDA breaks
        // down (I + GH is singular to rounding) and Hewer's iterates, each a solution to ~1e-14,
        // wander in the direction the 1e-6 Q barely fixes, so "converged" was never reached.
        // The stabilising solution is unique, so residual and stability identify it.
        let ad = DMatrix::from_row_slice(
            2,
            2,
            &[419.95498954754214, -2102.1752937458905, -374.2916099219648, 1874.563044791549],
        );
        let c = DMatrix::from_row_slice(1, 2, &[-0.752658134472891, -0.07673574155848231]);
        let (a, b) = (ad.transpose(), c.transpose());
        let (q, r) = (DMatrix::identity(2, 2) * 1e-6, scalar(1.0));
        let (k, x) = dlqr_gain(&a, &b, &q, &r).expect("stabilising solution exists");
        let (_, rel) = dare_residual(&a, &b, &q, &x, &k);
        assert!(rel <= RICCATI_RESIDUAL_TOL, "residual {rel:e}");
        assert!(spectral_radius(&(&a - &b * &k)) < 1.0);
    }

    #[test]
    fn overflowing_input_weight_is_reported_as_scale_not_singular_r() {
        // B R⁻¹ Bᵀ = 1e400 overflows although R = 1 is perfectly positive definite.
        let err =
            dare(&scalar(0.5), &scalar(1e200), &scalar(1.0), &scalar(1.0)).expect_err("scale");
        assert!(
            matches!(&err, LinalgError::BadlyScaled { detail, .. }
                if detail.contains("B R⁻¹ Bᵀ overflows") && detail.contains("largest |B| entry 1.0e200")),
            "{err}"
        );
        assert!(matches!(
            dare(&scalar(0.5), &scalar(1.0), &scalar(1.0), &scalar(-1.0)),
            Err(LinalgError::Singular { what: "R" })
        ));
    }
}
