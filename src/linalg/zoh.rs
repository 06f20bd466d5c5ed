//! Exact zero-order-hold (ZOH) discretisation of `ẋ = A x + B u`, and the composed map over
//! several simulation steps with the input held (multi-rate controllers).
//!
//! With the input held constant over a sample of length dt,
//! `x[k+1] = A_d x[k] + B_d u[k]`, `A_d = e^{A dt}`, `B_d = ∫₀^dt e^{A s} ds B`. Both blocks come
//! from one exponential of the augmented matrix `[[A, B], [0, 0]] dt` (Van Loan 1978), which is
//! accurate even for singular `A` (integrators), unlike `A⁻¹ (A_d − I) B`. This is what
//! `scipy.signal.cont2discrete(..., method="zoh")` does.

use nalgebra::DMatrix;

use super::expm;

/// Exact ZOH discretisation: returns `(A_d, B_d)` for sample time `dt_s` seconds.
///
/// `A` is n×n and `B` is n×m (m may be 0). `dt_s = 0` gives `(I, 0)`; a negative `dt_s` gives
/// the backward map. Non-finite inputs propagate as NaN (see [`expm`]).
///
/// # Panics
/// If `A` is not square or `B` does not have as many rows as `A`.
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt_s: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    assert!(a.is_square(), "zoh: A must be square, got {}x{}", a.nrows(), a.ncols());
    assert_eq!(a.nrows(), b.nrows(), "zoh: B must have as many rows as A");
    let n = a.nrows();
    let m = b.ncols();
    let mut aug = DMatrix::<f64>::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * dt_s));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * dt_s));
    let e = expm(&aug);
    let a_d = e.view((0, 0), (n, n)).into_owned();
    let b_d = e.view((0, n), (n, m)).into_owned();
    (a_d, b_d)
}

/// The discrete map over `steps` steps of a ZOH model with the input held throughout:
/// returns `(A_dᵗ, Σ_{j<t} A_dʲ B_d)` with t = `steps`, so that
/// `x[k+t] = A_dᵗ x[k] + (Σ_{j<t} A_dʲ B_d) u[k]`.
///
/// For `(A_d, B_d) = zoh(A, B, dt)` this equals `zoh(A, B, steps · dt)` up to rounding. It is
/// computed by binary powering — the pair for t₁ + t₂ steps is
/// `(P₁ P₂, S₁ + P₁ S₂)` — so rounding grows with log₂(steps) rather than steps.
/// `steps = 0` gives `(I, 0)`.
///
/// # Panics
/// If `A_d` is not square or `B_d` does not have as many rows as `A_d`.
pub fn zoh_sum(
    a_d: &DMatrix<f64>,
    b_d: &DMatrix<f64>,
    steps: usize,
) -> (DMatrix<f64>, DMatrix<f64>) {
    assert!(a_d.is_square(), "zoh_sum: A_d must be square, got {}x{}", a_d.nrows(), a_d.ncols());
    assert_eq!(a_d.nrows(), b_d.nrows(), "zoh_sum: B_d must have as many rows as A_d");
    let n = a_d.nrows();
    let m = b_d.ncols();
    // Accumulated result (P, S) for the bits of `steps` consumed so far, and the base pair for
    // 2^k steps.
    let mut p = DMatrix::<f64>::identity(n, n);
    let mut s = DMatrix::<f64>::zeros(n, m);
    let mut base_p = a_d.clone();
    let mut base_s = b_d.clone();
    let mut rest = steps;
    while rest > 0 {
        if rest & 1 == 1 {
            // Powers of A_d commute, so appending the base block on either side is the same.
            s = &s + &p * &base_s;
            p = &p * &base_p;
        }
        rest >>= 1;
        if rest > 0 {
            base_s = &base_s + &base_p * &base_s;
            base_p = &base_p * &base_p;
        }
    }
    (p, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_abs_diff(x: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
        (x - y).iter().fold(0.0, |m, v| m.max(v.abs()))
    }

    #[test]
    fn double_integrator() {
        // A = [[0,1],[0,0]] is nilpotent: e^{A dt} = I + A dt = [[1, dt], [0, 1]], and
        // B_d = ∫₀^dt [[1, s], [0, 1]] ds [0, 1]ᵀ = [dt²/2, dt]ᵀ.
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let dt = 0.1;
        let (ad, bd) = zoh(&a, &b, dt);
        let ad_want = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        let bd_want = DMatrix::from_row_slice(2, 1, &[dt * dt / 2.0, dt]);
        assert!(max_abs_diff(&ad, &ad_want) < 1e-15);
        assert!(max_abs_diff(&bd, &bd_want) < 1e-15);
    }

    #[test]
    fn first_order_lag() {
        // ẋ = a x + b u: A_d = e^{a dt}, B_d = (e^{a dt} - 1) b / a.
        let (a, b, dt) = (-3.0, 2.0, 0.05);
        let (ad, bd) = zoh(&DMatrix::from_element(1, 1, a), &DMatrix::from_element(1, 1, b), dt);
        let e = (a * dt).exp();
        assert!((ad[(0, 0)] - e).abs() < 1e-15);
        assert!((bd[(0, 0)] - (e - 1.0) * b / a).abs() < 1e-15);
    }

    #[test]
    fn zero_dt_and_no_inputs() {
        let a = DMatrix::from_row_slice(2, 2, &[0.3, 1.0, -2.0, -0.1]);
        let b = DMatrix::from_row_slice(2, 1, &[1.0, 0.5]);
        let (ad, bd) = zoh(&a, &b, 0.0);
        assert_eq!(ad, DMatrix::identity(2, 2));
        assert_eq!(bd, DMatrix::zeros(2, 1));
        let (ad0, bd0) = zoh(&a, &DMatrix::zeros(2, 0), 0.2);
        assert!(max_abs_diff(&ad0, &expm(&(&a * 0.2))) < 1e-15);
        assert_eq!(bd0.shape(), (2, 0));
    }

    #[test]
    fn zoh_sum_matches_longer_zoh() {
        // Holding u for t steps of dt is one ZOH step of t·dt.
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, -4.0, -0.1, 1.0, 0.0, 0.0, -2.0]);
        let b = DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 0.0, 1.0, 2.0, 0.0]);
        let dt = 0.01;
        let (ad, bd) = zoh(&a, &b, dt);
        for steps in [0usize, 1, 2, 7, 64, 100] {
            let (p, s) = zoh_sum(&ad, &bd, steps);
            let (p_want, s_want) = zoh(&a, &b, steps as f64 * dt);
            assert!(max_abs_diff(&p, &p_want) < 1e-13, "steps={steps}");
            assert!(max_abs_diff(&s, &s_want) < 1e-13, "steps={steps}");
        }
        let (p1, s1) = zoh_sum(&ad, &bd, 1);
        assert_eq!((p1, s1), (ad, bd));
    }

    #[test]
    #[should_panic(expected = "B must have as many rows")]
    fn shape_mismatch_panics() {
        let _ = zoh(&DMatrix::zeros(2, 2), &DMatrix::zeros(3, 1), 0.1);
    }
}
