//! Continuous algebraic Riccati equation (CARE) and the continuous LQR gain.
//!
//! Equation (scipy `solve_continuous_are` convention): `AᵀX + XA − XBR⁻¹BᵀX + Q = 0`.
//!
//! Method (Chu, Fan, Lin & Wang 2004, "SDA for CARE"):
//! 1. Cayley transform. With G = BR⁻¹Bᵀ the Hamiltonian `H = [[A, −G], [−Q, −Aᵀ]]` has the
//!    stable invariant subspace span[I; X]. For γ > 0, `(H + γI)` and `(H − γI)` define a
//!    symplectic pencil with the same subspace whose eigenvalues (μ + γ)/(μ − γ) lie inside the
//!    unit disc for Re μ < 0. Eliminating to standard symplectic form gives, with
//!    `A_γ = A − γI` and `V = A_γ + G A_γ⁻ᵀ Q`:
//!    `E₀ = I + 2γ V⁻¹`, `G₀ = 2γ V⁻¹ G A_γ⁻ᵀ`, `H₀ = 2γ V⁻ᵀ Q A_γ⁻¹`.
//!    (Derivation: seek Z with Z(H − γI) = [[I, G₀], [0, E₀ᵀ]] and Z(H + γI) = [[E₀, 0],
//!    [−H₀, I]]; subtracting the block equations gives Z = (1/2γ)[[E₀ − I, −G₀], [−H₀, I − E₀ᵀ]]
//!    and back-substitution yields the formulas.)
//! 2. The doubling iteration shared with the DARE solver (`dare::sda`), whose H limit is X.
//! 3. Up to three Newton (Kleinman) steps in correction form (a Lyapunov equation for the
//!    closed loop with the residual as right-hand side), kept only if they lower the residual.
//! 4. Acceptance: relative residual ≤ 1e-8 and `A − BK`, K = R⁻¹BᵀX, Hurwitz.
//! 5. If (Q, A) is not detectable SDA converges to a non-stabilising solution; then Kleinman's
//!    iteration is run from the stabilising gain of the problem with `Q + αI`.
//! 6. Failing that, PBH tests name the reason: an uncontrollable mode with Re λ ≥ 0, or an
//!    imaginary-axis mode unobservable through Q (the Hamiltonian then has eigenvalues on the
//!    imaginary axis).
//!
//! γ trades convergence speed (slow stable modes contract by ≈ 1 − 2|Re μ|/γ per Riccati step,
//! which doubling makes logarithmic) against the conditioning of A_γ and V; γ ≈ 1.1 · max(‖A‖_F,
//! √(‖G‖_F‖Q‖_F)) keeps A_γ well away from singular (γ exceeds the spectral radius of A). In the
//! measure-zero case that γ is (close to) an eigenvalue of H, V is singular: other γ are tried.

use nalgebra::DMatrix;

use super::checks::{
    badly_scaled, fmt_eig, input_weight_overflow, riccati_inputs, uncontrollable_mode,
    unobservable_mode,
};
use super::dare::{NEWTON_MAX, REFINE_ABOVE, RICCATI_RESIDUAL_TOL, SdaFailure, input_weight, sda};
use super::lyapunov::lyap_continuous;
use super::{LinalgError, all_finite, symmetrise, try_eigenvalues};

/// Relative change in X below which Kleinman's iteration has converged (see the DARE solver's
/// identical SDA criteria for the reasoning).
const NEWTON_STOP: f64 = 1e-14;
/// Below this change, at most two more Kleinman steps are taken.
const NEWTON_NEAR: f64 = 1e-8;

/// Required margin of the closed-loop spectral abscissa below zero, relative to max(1, ‖A −
/// BK‖_F). An imaginary-axis mode the input cannot move is computed with a real part of a few ε
/// times ‖A‖, either sign; the margin makes such a loop count as not stable.
const HURWITZ_MARGIN: f64 = 1e-12;

/// `K = R⁻¹ BᵀX` by Cholesky of R (checked positive definite by the caller).
fn gain(b: &DMatrix<f64>, r: &DMatrix<f64>, x: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let rhs = b.transpose() * x;
    let k = r.clone().cholesky()?.solve(&rhs);
    all_finite(&k).then_some(k)
}

/// CARE residual matrix `AᵀX + XA − XBK + Q` (for K = R⁻¹BᵀX) and its relative size
/// ‖·‖_F / (2‖AᵀX‖_F + ‖XBK‖_F + ‖Q‖_F).
fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> (DMatrix<f64>, f64) {
    let atx = a.transpose() * x;
    let xbk = x * b * k;
    let res = symmetrise(&(&atx + atx.transpose() - &xbk + q));
    let scale = 2.0 * atx.norm() + xbk.norm() + q.norm();
    let rel = if scale > 0.0 { res.norm() / scale } else { res.norm() };
    (res, rel)
}

/// Spectral abscissa (max real part of the eigenvalues); NaN if they cannot be computed.
fn spectral_abscissa(m: &DMatrix<f64>) -> f64 {
    match try_eigenvalues(m) {
        Ok(e) => e.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max),
        Err(_) => f64::NAN,
    }
}

/// A candidate solution with gain, residual and closed-loop stability.
struct Candidate {
    x: DMatrix<f64>,
    k: DMatrix<f64>,
    /// Residual matrix, kept for the Newton correction.
    res: DMatrix<f64>,
    residual: f64,
    /// Whether the spectral abscissa of A − BK is below −margin (false for NaN).
    stable: bool,
}

impl Candidate {
    fn acceptable(&self) -> bool {
        self.residual <= RICCATI_RESIDUAL_TOL && self.stable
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
    let k = gain(b, r, &x)?;
    let (res, residual) = care_residual(a, b, q, &x, &k);
    let ac = a - b * &k;
    let abscissa = spectral_abscissa(&ac);
    let stable = abscissa < -HURWITZ_MARGIN * ac.norm().max(1.0);
    Some(Candidate { x, k, res, residual, stable })
}

/// One Newton (Kleinman) step in correction form: X' = X + Δ with
/// `Acᵀ Δ + Δ Ac + Res(X) = 0`, `Ac = A − BK(X)`. This equals Kleinman's step
/// (`Acᵀ X' + X' Ac + Q + KᵀRK = 0`; the bracket `AcᵀX + XAc + Q + KᵀRK` is exactly the CARE
/// residual for K = R⁻¹BᵀX), but the Lyapunov solver's rounding then only affects the small Δ,
/// which matters when ‖X‖ ≫ ‖Q‖ (nearly uncontrollable modes).
fn newton_step(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    c: &Candidate,
) -> Option<Candidate> {
    let ac = a - b * &c.k;
    let delta = lyap_continuous(&ac.transpose(), &c.res, "care (Newton step)").ok()?;
    evaluate(a, b, q, r, &c.x + delta)
}

/// Up to three Newton steps, each kept only if it lowers the residual and stays stabilising.
fn refine(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    mut best: Candidate,
) -> Candidate {
    for _ in 0..3 {
        if best.residual <= REFINE_ABOVE || !best.stable {
            break;
        }
        match newton_step(a, b, q, r, &best) {
            Some(c) if c.residual < best.residual && c.stable => best = c,
            _ => break,
        }
    }
    best
}

/// Kleinman's iteration from a stabilising gain: X₁ solves
/// `Acᵀ X + X Ac + Q + K₀ᵀRK₀ = 0`, then Newton steps follow; `None` unless it converges.
fn kleinman(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    k0: &DMatrix<f64>,
) -> Option<Candidate> {
    let ac = a - b * k0;
    let qk = q + k0.transpose() * r * k0;
    let x1 = lyap_continuous(&ac.transpose(), &qk, "care (Kleinman step)").ok()?;
    let mut c = evaluate(a, b, q, r, x1)?;
    let mut extra: Option<usize> = None;
    for _ in 0..NEWTON_MAX {
        let next = newton_step(a, b, q, r, &c)?;
        let change = (&next.x - &c.x).norm() / next.x.norm().max(f64::MIN_POSITIVE);
        c = next;
        if change <= NEWTON_STOP {
            return Some(c);
        }
        match extra {
            Some(0) => return Some(c),
            Some(left) => extra = Some(left - 1),
            None if change <= NEWTON_NEAR => extra = Some(1),
            None => {}
        }
    }
    // Still moving at the cap: creeping towards the stability boundary, not a solution.
    None
}

/// Cayley-transformed SDA for the CARE with shift γ; `None` if the transform is singular.
fn cayley_sda(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    gamma: f64,
) -> Option<Result<(DMatrix<f64>, usize), SdaFailure>> {
    let n = a.nrows();
    let ident = DMatrix::<f64>::identity(n, n);
    let a_g = a - &ident * gamma;
    let a_g_lu = a_g.clone().lu();
    let a_g_t_lu = a_g.transpose().lu();
    // A_γ⁻ᵀ Q and Q A_γ⁻¹ = (A_γ⁻ᵀ Q)ᵀ (Q symmetric).
    let at_inv_q = a_g_t_lu.solve(q).filter(all_finite)?;
    let v = &a_g + g * &at_inv_q;
    let v_lu = v.clone().lu();
    let v_inv = v_lu.try_inverse().filter(all_finite)?;
    let e0 = &ident + &v_inv * (2.0 * gamma);
    // G A_γ⁻ᵀ = (A_γ⁻¹ G)ᵀ (G symmetric).
    let a_inv_g = a_g_lu.solve(g).filter(all_finite)?;
    let g0 = &v_inv * a_inv_g.transpose() * (2.0 * gamma);
    // V⁻ᵀ Q A_γ⁻¹ = V⁻ᵀ (A_γ⁻ᵀ Q)ᵀ.
    let h0 = v_inv.transpose() * at_inv_q.transpose() * (2.0 * gamma);
    if !all_finite(&e0) || !all_finite(&g0) || !all_finite(&h0) {
        return None;
    }
    Some(sda(&e0, &g0, &h0))
}

/// Runs Cayley SDA with a few shifts, returning the first acceptable candidate or the best one.
fn solve_sda(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    g: &DMatrix<f64>,
    iterations: &mut usize,
) -> Option<Candidate> {
    let base = (a.norm().max((g.norm() * q.norm()).sqrt()) * 1.1).max(1e-3);
    let mut best: Option<Candidate> = None;
    for factor in [1.0, 2.7, 0.43] {
        let Some(run) = cayley_sda(a, g, q, base * factor) else {
            continue;
        };
        match run {
            Ok((x, k)) => {
                *iterations += k;
                if let Some(c) = evaluate(a, b, q, r, x) {
                    let c = refine(a, b, q, r, c);
                    if c.acceptable() {
                        return Some(c);
                    }
                    if best.as_ref().is_none_or(|bst| c.residual < bst.residual) {
                        best = Some(c);
                    }
                    // A converged but non-stabilising or inaccurate X is a property of the
                    // problem (e.g. undetectable), not of γ: other shifts give the same.
                    break;
                }
            }
            Err(SdaFailure::Breakdown(k) | SdaFailure::Cap(k)) => *iterations += k,
        }
    }
    best
}

/// Stabilising solution X of the continuous algebraic Riccati equation
/// `AᵀX + XA − XBR⁻¹BᵀX + Q = 0` (scipy `solve_continuous_are(a, b, q, r)`).
///
/// `A` n×n, `B` n×m, `Q` n×n symmetric (normally ⪰ 0), `R` m×m symmetric positive definite.
/// The returned X is symmetric, satisfies the equation to a relative residual ≤ 1e-8
/// (typically ~1e-14), and makes `A − BK`, `K = R⁻¹BᵀX`, Hurwitz.
///
/// Errors: [`LinalgError::Dimension`] for shapes or non-symmetric Q/R; [`LinalgError::Singular`]
/// if R is not positive definite; [`LinalgError::NoStabilisingSolution`] if an input is
/// non-finite, (A, B) is not stabilisable (an uncontrollable mode with Re λ ≥ 0), or the
/// Hamiltonian has imaginary-axis eigenvalues (an imaginary-axis mode unobservable through Q);
/// [`LinalgError::NotConverged`] if neither structural reason applies but no candidate passed
/// the residual and stability checks (a numerical failure on an extremely ill-conditioned
/// problem; `residual` is the best candidate's, NaN if none).
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LinalgError> {
    const WHAT: &str = "care";
    let inputs = riccati_inputs(WHAT, a, b, q, r)?;
    let (n, q, r) = (inputs.n, inputs.q, inputs.r);
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    if inputs.m > 0 && r.clone().cholesky().is_none() {
        return Err(LinalgError::Singular { what: "R" });
    }
    let g = input_weight(b, &r).ok_or_else(|| input_weight_overflow(WHAT, b, &r))?;
    let mut iterations = 0;

    let mut best = solve_sda(a, b, &q, &r, &g, &mut iterations);
    if let Some(c) = best.take_if(|c| c.acceptable()) {
        return Ok(c.x);
    }

    // Fallback: Kleinman's iteration from the gain of a detectable auxiliary problem.
    let alpha = q.norm().max(1.0);
    let q_aux = &q + DMatrix::<f64>::identity(n, n) * alpha;
    if let Some(aux) = solve_sda(a, b, &q_aux, &r, &g, &mut iterations)
        && aux.stable
        && let Some(c) = kleinman(a, b, &q, &r, &aux.k)
    {
        let c = refine(a, b, &q, &r, c);
        if c.acceptable() {
            return Ok(c.x);
        }
        if best.as_ref().is_none_or(|bst| c.residual < bst.residual) {
            best = Some(c);
        }
    }

    // Explain the failure: first scale, which makes the structural tests meaningless. The
    // margins are ~√ε-sized because a defective (Jordan) boundary eigenvalue is computed with
    // an error of that order; they only affect which error is reported, never whether a
    // solution is accepted.
    if let Some(detail) = badly_scaled(a, b, &q, &r) {
        return Err(LinalgError::BadlyScaled { what: WHAT, detail });
    }
    let scale = a.norm().max(1.0);
    let unstable = |re: f64, _im: f64| re >= -1e-7 * scale;
    if let Some(l) = uncontrollable_mode(a, b, &unstable) {
        return Err(LinalgError::NoStabilisingSolution {
            what: WHAT,
            detail: format!(
                "(A, B) not stabilisable: mode λ = {} (Re λ ≥ 0) is uncontrollable",
                fmt_eig(l)
            ),
        });
    }
    let on_axis = |re: f64, _im: f64| re.abs() <= 1e-7 * scale;
    if let Some(l) = unobservable_mode(a, &q, &on_axis) {
        return Err(LinalgError::NoStabilisingSolution {
            what: WHAT,
            detail: format!(
                "Hamiltonian has eigenvalues on the imaginary axis: mode λ = {} is on the \
                 imaginary axis and unobservable through Q",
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

/// Continuous LQR: returns `(K, X)` with X = [`care`]`(A, B, Q, R)` and `K = R⁻¹BᵀX`, so that
/// `u = −K x` minimises `∫ xᵀQx + uᵀRu dt` for `ẋ = Ax + Bu`.
///
/// Errors: as [`care`].
pub fn lqr_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>), LinalgError> {
    let x = care(a, b, q, r)?;
    let k = gain(b, &symmetrise(r), &x).ok_or(LinalgError::Singular { what: "R" })?;
    Ok((k, x))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scalar(v: f64) -> DMatrix<f64> {
        DMatrix::from_element(1, 1, v)
    }

    /// Positive root of the scalar CARE 2ax − b²x²/r + q = 0:
    /// x = r [a + √(a² + b²q/r)] / b²; the closed loop a − b²x/r = −√(a² + b²q/r) < 0.
    fn scalar_care(a: f64, b: f64, q: f64, r: f64) -> f64 {
        r * (a + (a * a + b * b * q / r).sqrt()) / (b * b)
    }

    #[test]
    fn scalar_closed_form() {
        for &(a, b, q, r) in &[(1.0, 1.0, 1.0, 1.0), (-2.0, 0.5, 3.0, 0.2), (0.0, 2.0, 1e-4, 1.0)] {
            let x = care(&scalar(a), &scalar(b), &scalar(q), &scalar(r)).expect("solvable");
            let want = scalar_care(a, b, q, r);
            assert!((x[(0, 0)] - want).abs() < 1e-12 * want, "{a} {b} {q} {r}: {x} vs {want}");
            let (k, _) = lqr_gain(&scalar(a), &scalar(b), &scalar(q), &scalar(r)).expect("ok");
            assert!((k[(0, 0)] - b * want / r).abs() < 1e-12 * (b * want / r).abs());
        }
    }

    #[test]
    fn double_integrator_closed_form() {
        // A = [[0,1],[0,0]], B = [0,1]ᵀ, Q = I, R = 1: X = [[√3, 1], [1, √3]]
        // (x12² = 1 from the (1,1) entry, x22² = 1 + 2 x12 = 3 from (2,2),
        //  x11 = x12 x22 from (1,2)).
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let x = care(&a, &b, &DMatrix::identity(2, 2), &scalar(1.0)).expect("solvable");
        let s3 = 3f64.sqrt();
        let want = DMatrix::from_row_slice(2, 2, &[s3, 1.0, 1.0, s3]);
        assert!((&x - &want).norm() < 1e-13, "{x}");
    }

    #[test]
    fn undetectable_unstable_mode_uses_newton_fallback() {
        // a = 1, b = 1, q = 0, r = 1: 2x − x² = 0 → x ∈ {0, 2}; only x = 2 stabilises
        // (closed loop 1 − 2 = −1). SDA from H₀ ∝ Q = 0 stays at 0.
        let x = care(&scalar(1.0), &scalar(1.0), &scalar(0.0), &scalar(1.0)).expect("solvable");
        assert!((x[(0, 0)] - 2.0).abs() < 1e-12, "{x}");
    }

    #[test]
    fn unstabilisable_is_reported() {
        // Mode +1 is unstable and B = [0, 1]ᵀ cannot reach it.
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let err = care(&a, &b, &DMatrix::identity(2, 2), &scalar(1.0)).expect_err("no solution");
        match err {
            LinalgError::NoStabilisingSolution { detail, .. } => {
                assert!(detail.contains("not stabilisable"), "{detail}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn imaginary_axis_mode_unobserved_is_reported() {
        // An undamped oscillator with Q = 0: the Hamiltonian has eigenvalues ±i.
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let err = care(&a, &b, &DMatrix::zeros(2, 2), &scalar(1.0)).expect_err("none");
        match err {
            LinalgError::NoStabilisingSolution { detail, .. } => {
                assert!(detail.contains("imaginary axis"), "{detail}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn bad_inputs() {
        let a = DMatrix::identity(2, 2);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        assert!(matches!(care(&a, &b, &q, &scalar(-1.0)), Err(LinalgError::Singular { .. })));
        let mut qn = q.clone();
        qn[(1, 1)] = f64::INFINITY;
        assert!(matches!(
            care(&a, &b, &qn, &scalar(1.0)),
            Err(LinalgError::NoStabilisingSolution { .. })
        ));
    }
}
