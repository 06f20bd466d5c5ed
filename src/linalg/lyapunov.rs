//! Discrete Lyapunov (Stein) equation `A X Aᵀ − X + Q = 0` by Smith's doubling iteration, and
//! (crate-internal, for the Newton–Kleinman steps of the CARE solver) the continuous equation
//! `A X + X Aᵀ + Q = 0` by the Bartels–Stewart method.
//!
//! For Schur-stable A the solution is the convergent series `X = Σ_k A^k Q (Aᵀ)^k`. Smith's
//! doubling sums it in O(log) steps: with `X₀ = Q, A₀ = A`,
//! `X_{j+1} = X_j + A_j X_j A_jᵀ`, `A_{j+1} = A_j²`, so `X_j` holds the first 2^j terms. Lightly
//! damped systems (spectral radius 0.9999) need about 20 doublings.

use nalgebra::DMatrix;

use super::eig::real_schur;
use super::{LinalgError, all_finite, spectral_radius};

/// Maximum doublings: 2^64 series terms is far beyond any spectral radius representable below 1
/// that leaves the answer meaningful.
const MAX_DOUBLINGS: usize = 64;

/// Relative residual accepted for a Lyapunov solution,
/// ‖A X Aᵀ − X + Q‖_F / (‖A‖_F²‖X‖_F + ‖X‖_F + ‖Q‖_F) (a normwise backward error).
/// Smith's iteration attains ~1e-15 on well-conditioned problems; 1e-8 only rejects genuine
/// failures (divergence, catastrophic transient growth).
const RESIDUAL_TOL: f64 = 1e-8;

/// Solves the discrete Lyapunov equation `A X Aᵀ − X + Q = 0` (the convention of
/// `scipy.linalg.solve_discrete_lyapunov(a, q)`).
///
/// For the other common form `Aᵀ X A − X + Q = 0` (e.g. the cost-to-go of `x⁺ = A x`, or the
/// observability Gramian) pass `Aᵀ`: `dlyap(&a.transpose(), &q)`. `Q` need not be symmetric; if
/// it is, so is `X` up to rounding.
///
/// Errors: [`LinalgError::Dimension`] for mismatched shapes;
/// [`LinalgError::NoStabilisingSolution`] if an input is not finite or `A` is not Schur-stable
/// (spectral radius ≥ 1, where the series diverges and a solution, if any, is not the
/// Gramian-like one); [`LinalgError::NotConverged`] if the eigenvalues cannot be computed or the
/// residual check fails.
pub fn dlyap(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>, LinalgError> {
    const WHAT: &str = "dlyap";
    if !a.is_square() || q.shape() != a.shape() {
        return Err(LinalgError::Dimension {
            what: WHAT,
            detail: format!(
                "A must be square and Q the same shape, got A {}x{}, Q {}x{}",
                a.nrows(),
                a.ncols(),
                q.nrows(),
                q.ncols()
            ),
        });
    }
    if !all_finite(a) || !all_finite(q) {
        return Err(LinalgError::NoStabilisingSolution {
            what: WHAT,
            detail: "input contains NaN or infinity".into(),
        });
    }
    if a.nrows() == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    let rho = spectral_radius(a);
    if rho.is_nan() {
        return Err(LinalgError::NotConverged { what: WHAT, iterations: 0, residual: f64::NAN });
    }
    if rho >= 1.0 {
        return Err(LinalgError::NoStabilisingSolution {
            what: WHAT,
            detail: format!("A is not Schur-stable (spectral radius {rho:.17})"),
        });
    }
    smith(a, q, WHAT)
}

/// Smith doubling for `A X Aᵀ − X + Q = 0`, without the eigenvalue pre-check (callers inside
/// the crate know A is stable, or rely on the divergence / residual checks here).
pub(crate) fn smith(
    a: &DMatrix<f64>,
    q: &DMatrix<f64>,
    what: &'static str,
) -> Result<DMatrix<f64>, LinalgError> {
    let mut x = q.clone();
    let mut ak = a.clone();
    let mut iterations = 0;
    for j in 1..=MAX_DOUBLINGS {
        iterations = j;
        let inc = &ak * &x * ak.transpose();
        x += &inc;
        if !all_finite(&x) {
            return Err(LinalgError::NotConverged { what, iterations, residual: f64::NAN });
        }
        // The increment is the tail of a convergent series: once it is below rounding of X the
        // remaining terms (which shrink doubly exponentially) cannot change X.
        let xn = x.norm();
        if inc.norm() <= f64::EPSILON * xn || xn == 0.0 {
            break;
        }
        ak = &ak * &ak;
    }
    // Normwise backward error: relative to ‖A‖²‖X‖ rather than ‖A X Aᵀ‖, since for non-normal A
    // the product cancels internally and its rounding scales with ‖A‖²‖X‖.
    let res = (a * &x * a.transpose() - &x + q).norm();
    let scale = a.norm().powi(2) * x.norm() + x.norm() + q.norm();
    let rel = if scale > 0.0 { res / scale } else { res };
    if rel.is_nan() || rel > RESIDUAL_TOL {
        return Err(LinalgError::NotConverged { what, iterations, residual: rel });
    }
    Ok(x)
}

/// Solves the continuous Lyapunov equation `A X + X Aᵀ + Q = 0` by the Bartels–Stewart method.
///
/// With the real Schur form `A = Z T Zᵀ`, `Y = Zᵀ X Z` solves `T Y + Y Tᵀ + Zᵀ Q Z = 0`, which
/// is back-substituted block by block from the bottom-right corner (each block a Sylvester
/// equation of size ≤ 2×2, solved through its ≤ 4×4 Kronecker form). Orthogonal
/// transformations keep this backward stable however non-normal A is, which matters for the
/// closed loops of nearly uncontrollable plants (entries ~1e3 with eigenvalues ~1), where a
/// Cayley transform + Smith approach loses several digits. A must have no two eigenvalues with
/// λᵢ + λⱼ = 0 (true for Hurwitz A, the only use here).
pub(crate) fn lyap_continuous(
    a: &DMatrix<f64>,
    q: &DMatrix<f64>,
    what: &'static str,
) -> Result<DMatrix<f64>, LinalgError> {
    let n = a.nrows();
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    let (z, t) = real_schur(a)?;
    let c = z.transpose() * q * &z;
    // Block starts: a nonzero subdiagonal T[i+1][i] opens a 2x2 block at i.
    let mut blocks: Vec<(usize, usize)> = Vec::new();
    let mut i = 0;
    while i < n {
        let size = if i + 1 < n && t[(i + 1, i)] != 0.0 { 2 } else { 1 };
        blocks.push((i, size));
        i += size;
    }
    let mut y = DMatrix::<f64>::zeros(n, n);
    for &(bi, p) in blocks.iter().rev() {
        for &(bj, s) in blocks.iter().rev() {
            // RHS = −C_IJ − Σ_{K>I} T_IK Y_KJ − Σ_{L>J} Y_IL T_JLᵀ; every Y block used is
            // already known (rows below I from earlier outer passes, columns right of J from
            // earlier inner passes).
            let mut rhs = -c.view((bi, bj), (p, s)).into_owned();
            let i_end = bi + p;
            let j_end = bj + s;
            if i_end < n {
                rhs -= t.view((bi, i_end), (p, n - i_end)) * y.view((i_end, bj), (n - i_end, s));
            }
            if j_end < n {
                rhs -= y.view((bi, j_end), (p, n - j_end))
                    * t.view((bj, j_end), (s, n - j_end)).transpose();
            }
            // (I_s ⊗ T_II + T_JJ ⊗ I_p) vec(Y_IJ) = vec(RHS), column-major vec.
            let dim = p * s;
            let mut kron = DMatrix::<f64>::zeros(dim, dim);
            for col in 0..s {
                for row in 0..p {
                    let eq = col * p + row;
                    for k in 0..p {
                        kron[(eq, col * p + k)] += t[(bi + row, bi + k)];
                    }
                    for l in 0..s {
                        kron[(eq, l * p + row)] += t[(bj + col, bj + l)];
                    }
                }
            }
            let rhs_vec = DMatrix::from_column_slice(dim, 1, rhs.as_slice());
            let sol = kron
                .full_piv_lu()
                .solve(&rhs_vec)
                .filter(all_finite)
                .ok_or(LinalgError::Singular { what })?;
            y.view_mut((bi, bj), (p, s)).copy_from_slice(sol.as_slice());
        }
    }
    let x = &z * y * z.transpose();
    if !all_finite(&x) {
        return Err(LinalgError::NotConverged { what, iterations: 0, residual: f64::NAN });
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_closed_form() {
        // a x a - x + q = 0  =>  x = q / (1 - a²).
        let (a, q) = (0.9, 2.0);
        let x = dlyap(&DMatrix::from_element(1, 1, a), &DMatrix::from_element(1, 1, q))
            .expect("stable");
        assert!((x[(0, 0)] - q / (1.0 - a * a)).abs() < 1e-13);
    }

    #[test]
    fn diagonal_closed_form() {
        // Diagonal A = diag(a_i): X_ij = Q_ij / (1 - a_i a_j) entrywise.
        let d = [0.5, -0.8, 0.99];
        let a = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&d));
        let q = DMatrix::from_row_slice(3, 3, &[2.0, 0.3, -0.1, 0.3, 1.0, 0.2, -0.1, 0.2, 0.5]);
        let x = dlyap(&a, &q).expect("stable");
        for i in 0..3 {
            for j in 0..3 {
                let want = q[(i, j)] / (1.0 - d[i] * d[j]);
                assert!((x[(i, j)] - want).abs() < 1e-12 * want.abs().max(1.0));
            }
        }
    }

    #[test]
    fn transpose_convention() {
        // Aᵀ X A − X + Q = 0 is obtained by passing Aᵀ.
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.4, -0.1, 0.7]);
        let q = DMatrix::identity(2, 2);
        let x = dlyap(&a.transpose(), &q).expect("stable");
        let res = a.transpose() * &x * &a - &x + &q;
        assert!(res.norm() < 1e-14 * x.norm());
    }

    #[test]
    fn rejects_unstable_and_bad_input() {
        let q = DMatrix::identity(2, 2);
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, 0.5]);
        assert!(matches!(dlyap(&a, &q), Err(LinalgError::NoStabilisingSolution { .. })));
        assert!(matches!(
            dlyap(&DMatrix::zeros(2, 2), &DMatrix::zeros(3, 3)),
            Err(LinalgError::Dimension { .. })
        ));
        let mut qn = q.clone();
        qn[(0, 0)] = f64::NAN;
        assert!(matches!(dlyap(&(&a * 0.5), &qn), Err(LinalgError::NoStabilisingSolution { .. })));
        assert_eq!(dlyap(&DMatrix::zeros(0, 0), &DMatrix::zeros(0, 0)), Ok(DMatrix::zeros(0, 0)));
    }

    #[test]
    fn continuous_closed_form_and_residuals() {
        // Scalar: 2 a x + q = 0  =>  x = -q / (2a).
        let x = lyap_continuous(
            &DMatrix::from_element(1, 1, -0.5),
            &DMatrix::from_element(1, 1, 3.0),
            "t",
        )
        .expect("Hurwitz");
        assert!((x[(0, 0)] - 3.0).abs() < 1e-13);
        // Lightly damped oscillator A = [[0, 1], [-w², -2c]], Q = I, X = [[x1, x2], [x2, x3]]:
        // entry (1,1) gives 2 x2 + 1 = 0; (2,2) gives -2 w² x2 - 4c x3 + 1 = 0; (1,2) gives
        // x3 - w² x1 - 2c x2 = 0. So x2 = -1/2, x3 = (1 + w²)/(4c), x1 = (x3 + c)/w².
        let (w2, c) = (100.0, 0.01);
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w2, -2.0 * c]);
        let q = DMatrix::identity(2, 2);
        let x = lyap_continuous(&a, &q, "t").expect("Hurwitz");
        let x3 = (1.0 + w2) / (4.0 * c);
        let want = DMatrix::from_row_slice(2, 2, &[(x3 + c) / w2, -0.5, -0.5, x3]);
        assert!((&x - &want).norm() < 1e-14 * want.norm(), "{x}");
        // Strongly non-normal Hurwitz matrix (entries ~1e3, eigenvalues -0.84, -1.8), the kind
        // of closed loop a nearly uncontrollable plant produces; and a 5x5 with complex pairs.
        let a = DMatrix::from_row_slice(
            2,
            2,
            &[883.3875876238835, -1171.9457574747332, 667.8654668070754, -886.0217266987373],
        );
        let x = lyap_continuous(&a, &q, "t").expect("Hurwitz");
        let res = &a * &x + &x * a.transpose() + &q;
        // Relative to ‖A‖‖X‖: A X cancels massively here, so ‖A X‖ would understate the size
        // of the rounding in evaluating the residual itself.
        let scale = a.norm() * x.norm();
        assert!(res.norm() < 1e-14 * scale, "{:e}", res.norm() / scale);
        let a = DMatrix::from_row_slice(
            5,
            5,
            &[
                -0.1, 3.0, 0.5, 0.0, 1.0, -3.0, -0.1, 0.0, 2.0, 0.0, 0.0, 0.0, -1.0, 7.0, 0.3, 0.0,
                0.4, -7.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, -2.0,
            ],
        );
        let q = DMatrix::from_fn(5, 5, |i, j| 1.0 / (1.0 + i as f64 + j as f64));
        let x = lyap_continuous(&a, &q, "t").expect("Hurwitz");
        let res = &a * &x + &x * a.transpose() + &q;
        // Relative to ‖A‖‖X‖: A X cancels massively here, so ‖A X‖ would understate the size
        // of the rounding in evaluating the residual itself.
        let scale = a.norm() * x.norm();
        assert!(res.norm() < 1e-14 * scale, "{:e}", res.norm() / scale);
    }
}
