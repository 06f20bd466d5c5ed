//! Matrix exponential by Padé approximation with scaling and squaring (Higham 2005).
//!
//! N. J. Higham, "The scaling and squaring method for the matrix exponential revisited",
//! SIAM J. Matrix Anal. Appl. 26(4), 2005. The degree m ∈ {3, 5, 7, 9, 13} and the number of
//! squarings s are chosen from the 1-norm of `A` so that the backward error of the `[m/m]` Padé
//! approximant of `exp(A / 2^s)` is below the unit roundoff (the θ_m thresholds of Table 2.3).
//! scipy uses the same Padé family (with the later Al-Mohy–Higham refinement of the choice of
//! s), so results agree with `scipy.linalg.expm` to within the conditioning of `exp` at `A`.

use nalgebra::DMatrix;

use super::{all_finite, norm1};

/// Largest 1-norms for which the `[m/m]` Padé approximant has backward error ≤ 2⁻⁵³
/// (Higham 2005, Table 2.3), for m = 3, 5, 7, 9, 13.
const THETA_3: f64 = 1.495_585_217_958_292e-2;
const THETA_5: f64 = 2.539_398_330_063_23e-1;
const THETA_7: f64 = 9.504_178_996_162_932e-1;
const THETA_9: f64 = 2.097_847_961_257_068e0;
const THETA_13: f64 = 5.371_920_351_148_152e0;

/// Padé coefficients b_0..b_m of the `[m/m]` approximant (Higham 2005, eq. 2.2 scaled to
/// integers).
const B3: [f64; 4] = [120.0, 60.0, 12.0, 1.0];
const B5: [f64; 6] = [30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0];
const B7: [f64; 8] = [17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0];
const B9: [f64; 10] = [
    17643225600.0,
    8821612800.0,
    2075673600.0,
    302702400.0,
    30270240.0,
    2162160.0,
    110880.0,
    3960.0,
    90.0,
    1.0,
];
const B13: [f64; 14] = [
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
];

/// Matrix exponential `e^A` of a square matrix.
///
/// Uses Higham's (2005) scaling-and-squaring Padé algorithm. An empty matrix gives an empty
/// matrix. If `A` contains NaN or infinity, its 1-norm overflows, or the Padé denominator is
/// numerically singular (which the degree selection rules out for finite input), the result is
/// filled with NaN rather than panicking. Overflow of the true exponential yields infinities, as `f64::exp` does.
///
/// # Panics
/// If `A` is not square.
pub fn expm(a: &DMatrix<f64>) -> DMatrix<f64> {
    assert!(a.is_square(), "expm: matrix must be square, got {}x{}", a.nrows(), a.ncols());
    let n = a.nrows();
    if n == 0 {
        return DMatrix::zeros(0, 0);
    }
    if !all_finite(a) {
        return DMatrix::from_element(n, n, f64::NAN);
    }
    let norm = norm1(a);
    if !norm.is_finite() {
        // Finite entries whose column sum overflows: the scaling exponent below would be
        // log2(∞), saturating to 2^31 squarings (a hang, not an answer).
        return DMatrix::from_element(n, n, f64::NAN);
    }
    let ident = DMatrix::<f64>::identity(n, n);

    // Low degrees need only a few products; pick the cheapest degree whose θ covers ‖A‖₁.
    if norm <= THETA_9 {
        let a2 = a * a;
        let (u, v) = if norm <= THETA_3 {
            let u = a * (&a2 * B3[3] + &ident * B3[1]);
            let v = &a2 * B3[2] + &ident * B3[0];
            (u, v)
        } else if norm <= THETA_5 {
            let a4 = &a2 * &a2;
            let u = a * (&a4 * B5[5] + &a2 * B5[3] + &ident * B5[1]);
            let v = &a4 * B5[4] + &a2 * B5[2] + &ident * B5[0];
            (u, v)
        } else if norm <= THETA_7 {
            let a4 = &a2 * &a2;
            let a6 = &a4 * &a2;
            let u = a * (&a6 * B7[7] + &a4 * B7[5] + &a2 * B7[3] + &ident * B7[1]);
            let v = &a6 * B7[6] + &a4 * B7[4] + &a2 * B7[2] + &ident * B7[0];
            (u, v)
        } else {
            let a4 = &a2 * &a2;
            let a6 = &a4 * &a2;
            let a8 = &a4 * &a4;
            let u = a * (&a8 * B9[9] + &a6 * B9[7] + &a4 * B9[5] + &a2 * B9[3] + &ident * B9[1]);
            let v = &a8 * B9[8] + &a6 * B9[6] + &a4 * B9[4] + &a2 * B9[2] + &ident * B9[0];
            (u, v)
        };
        return pade_quotient(&u, &v).unwrap_or_else(|| DMatrix::from_element(n, n, f64::NAN));
    }

    // Degree 13 on A / 2^s with the smallest s that brings the norm under θ₁₃. For finite A,
    // s ≤ 1024, so the cast cannot truncate; repeated squaring may overflow to ±inf, which is the
    // honest answer when e^A itself overflows.
    let s = (norm / THETA_13).log2().ceil().max(0.0) as i32;
    let scaled = a * 2f64.powi(-s);
    let a2 = &scaled * &scaled;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let u_inner = &a6 * (&a6 * B13[13] + &a4 * B13[11] + &a2 * B13[9])
        + &a6 * B13[7]
        + &a4 * B13[5]
        + &a2 * B13[3]
        + &ident * B13[1];
    let u = &scaled * u_inner;
    let v = &a6 * (&a6 * B13[12] + &a4 * B13[10] + &a2 * B13[8])
        + &a6 * B13[6]
        + &a4 * B13[4]
        + &a2 * B13[2]
        + &ident * B13[0];
    let Some(mut r) = pade_quotient(&u, &v) else {
        return DMatrix::from_element(n, n, f64::NAN);
    };
    for _ in 0..s {
        r = &r * &r;
    }
    r
}

/// `(V − U)⁻¹ (V + U)`, the `[m/m]` Padé approximant from its odd part `U` and even part `V`.
fn pade_quotient(u: &DMatrix<f64>, v: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let p = v + u;
    let q = v - u;
    q.lu().solve(&p).filter(all_finite)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_abs_diff(x: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
        (x - y).iter().fold(0.0, |m, v| m.max(v.abs()))
    }

    #[test]
    fn scalar_matches_exp_for_every_pade_degree() {
        // 1x1 matrices whose norms land in each degree's θ-range (3, 5, 7, 9, 13) and in the
        // scaling-and-squaring range; e^a is known exactly via f64::exp. The relative condition
        // number of exp at a scalar a is |a|, so allow (|a| + 1) · a few ulps.
        for &x in &[0.01, -0.2, 0.9, -2.0, 5.0, 40.0, -30.0] {
            let e = expm(&DMatrix::from_element(1, 1, x))[(0, 0)];
            let want = f64::exp(x);
            let rel = ((e - want) / want).abs();
            assert!(rel < (x.abs() + 1.0) * 8.0 * f64::EPSILON, "a={x}: {e} vs {want}, {rel:e}");
        }
    }

    #[test]
    fn diagonal() {
        // exp(diag(d)) = diag(exp(d)).
        let d = [-3.0, 0.0, 0.5, 2.5];
        let a = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&d));
        let e = expm(&a);
        for i in 0..4 {
            for j in 0..4 {
                let want = if i == j { d[i].exp() } else { 0.0 };
                assert!((e[(i, j)] - want).abs() < 1e-14 * want.abs().max(1.0));
            }
        }
    }

    #[test]
    fn nilpotent() {
        // N = [[0, a, b], [0, 0, c], [0, 0, 0]], N² has only (0,2) = a c, N³ = 0, so
        // exp(N) = I + N + N²/2 exactly.
        let (a, b, c) = (2.0, -1.0, 3.0);
        let n = DMatrix::from_row_slice(3, 3, &[0.0, a, b, 0.0, 0.0, c, 0.0, 0.0, 0.0]);
        let want =
            DMatrix::from_row_slice(3, 3, &[1.0, a, b + a * c / 2.0, 0.0, 1.0, c, 0.0, 0.0, 1.0]);
        assert!(max_abs_diff(&expm(&n), &want) < 1e-14);
    }

    #[test]
    fn rotation_small_and_large_angle() {
        // exp([[0, -t], [t, 0]]) = [[cos t, -sin t], [sin t, cos t]]. t = 50 forces several
        // squarings; the exponential is orthogonal so errors stay at ~t · eps.
        for &t in &[0.3f64, 50.0] {
            let a = DMatrix::from_row_slice(2, 2, &[0.0, -t, t, 0.0]);
            let want = DMatrix::from_row_slice(2, 2, &[t.cos(), -t.sin(), t.sin(), t.cos()]);
            let err = max_abs_diff(&expm(&a), &want);
            assert!(err < 1e-13 * t.max(1.0), "t={t}: err {err:e}");
        }
    }

    #[test]
    fn inverse_property() {
        // exp(A) exp(-A) = I for any A (A and -A commute).
        let a = DMatrix::from_row_slice(3, 3, &[0.1, 2.0, -1.0, -0.5, 0.3, 4.0, 1.5, -2.0, -0.7]);
        let prod = expm(&a) * expm(&(-&a));
        assert!(max_abs_diff(&prod, &DMatrix::identity(3, 3)) < 1e-11);
    }

    #[test]
    fn zero_empty_and_non_finite() {
        assert_eq!(expm(&DMatrix::zeros(3, 3)), DMatrix::identity(3, 3));
        assert_eq!(expm(&DMatrix::zeros(0, 0)).nrows(), 0);
        let mut a = DMatrix::zeros(2, 2);
        a[(0, 1)] = f64::NAN;
        assert!(expm(&a).iter().all(|v| v.is_nan()));
        a[(0, 1)] = f64::INFINITY;
        assert!(expm(&a).iter().all(|v| v.is_nan()));
    }

    #[test]
    fn overflowing_norm_gives_nan_without_hanging() {
        // Each entry is finite, the column sum is not.
        let a = DMatrix::from_element(2, 2, 1.5e308);
        assert!(expm(&a).iter().all(|v| v.is_nan()));
    }
}
