//! Input validation and structural diagnostics shared by the Riccati solvers: shape and
//! symmetry checks, and Popov–Belevitch–Hautus (PBH) rank tests that explain *why* a Riccati
//! equation has no stabilising solution (an uncontrollable unstable mode, or a mode on the
//! stability boundary that the state weight cannot see).

use nalgebra::{DMatrix, SVD};

use super::{LinalgError, all_finite, norm1, symmetrise};

/// Validated, symmetrised Riccati data.
pub(crate) struct RiccatiInputs {
    /// Number of states.
    pub n: usize,
    /// Number of inputs.
    pub m: usize,
    /// `(Q + Qᵀ) / 2`.
    pub q: DMatrix<f64>,
    /// `(R + Rᵀ) / 2`.
    pub r: DMatrix<f64>,
}

/// Checks shapes (A n×n, B n×m, Q n×n, R m×m), finiteness and symmetry of Q and R.
///
/// Symmetry uses scipy's rule (`‖M − Mᵀ‖₁ ≤ 100 ε ‖M‖₁`), so weights built in floating point
/// (e.g. `CᵀC`) pass, and a genuinely non-symmetric weight, which would make the Riccati
/// solution non-symmetric and the LQR interpretation meaningless, is rejected.
pub(crate) fn riccati_inputs(
    what: &'static str,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<RiccatiInputs, LinalgError> {
    let n = a.nrows();
    let m = b.ncols();
    let bad = |detail: String| Err(LinalgError::Dimension { what, detail });
    if !a.is_square() {
        return bad(format!("A must be square, got {}x{}", a.nrows(), a.ncols()));
    }
    if b.nrows() != n {
        return bad(format!("B must have {n} rows, got {}x{}", b.nrows(), b.ncols()));
    }
    if q.shape() != (n, n) {
        return bad(format!("Q must be {n}x{n}, got {}x{}", q.nrows(), q.ncols()));
    }
    if r.shape() != (m, m) {
        return bad(format!("R must be {m}x{m}, got {}x{}", r.nrows(), r.ncols()));
    }
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        if !all_finite(mat) {
            return Err(LinalgError::NoStabilisingSolution {
                what,
                detail: format!("{name} contains NaN or infinity"),
            });
        }
    }
    for (name, mat) in [("Q", q), ("R", r)] {
        let asym = norm1(&(mat - mat.transpose()));
        if asym > 100.0 * f64::EPSILON * norm1(mat) {
            return bad(format!("{name} must be symmetric (‖{name} − {name}ᵀ‖₁ = {asym:e})"));
        }
    }
    Ok(RiccatiInputs { n, m, q: symmetrise(q), r: symmetrise(r) })
}

/// Magnitude above which a Riccati problem's data are called badly scaled once the solver has
/// failed. The doubling iteration multiplies up to four such factors (`E W⁻¹ G Eᵀ`), so with
/// entries beyond 1e75 its products can overflow, and a PBH verdict relative to ‖A‖ + ‖B‖
/// is then meaningless.
pub(crate) const SCALE_LIMIT: f64 = 1e75;

fn max_abs(m: &DMatrix<f64>) -> f64 {
    m.iter().fold(0.0, |acc, v| acc.max(v.abs()))
}

/// After a Riccati failure: names the data beyond [`SCALE_LIMIT`] (entries of A, B, Q, R, or
/// of R⁻¹ through R's smallest eigenvalue), or `None` if the problem is within scale and the
/// failure has a structural or numerical cause to look for.
pub(crate) fn badly_scaled(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Option<String> {
    // Bounded iterations (nalgebra's `symmetric_eigenvalues` has none); NaN if it fails.
    let r_min = if r.is_empty() {
        1.0
    } else {
        nalgebra::SymmetricEigen::try_new(r.clone(), f64::EPSILON, 10_000)
            .map_or(f64::NAN, |e| e.eigenvalues.iter().copied().fold(f64::INFINITY, f64::min))
    };
    let mut parts: Vec<String> = [("A", a), ("B", b), ("Q", q), ("R", r)]
        .into_iter()
        .map(|(name, m)| (name, max_abs(m)))
        .filter(|&(_, v)| !(v <= SCALE_LIMIT))
        .map(|(name, v)| format!("largest |{name}| entry {v:.1e}"))
        .collect();
    if !(1.0 / r_min <= SCALE_LIMIT) {
        parts.push(format!("smallest eigenvalue of R {r_min:.1e}"));
    }
    (!parts.is_empty()).then(|| {
        format!(
            "{} (beyond {SCALE_LIMIT:.0e}, products in the iteration overflow); rescale the \
             model's states or inputs (other units) or the weights",
            parts.join(", ")
        )
    })
}

/// The error for `G = B R⁻¹ Bᵀ` not finite (R itself is positive definite).
pub(crate) fn input_weight_overflow(
    what: &'static str,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> LinalgError {
    let detail = badly_scaled(&DMatrix::zeros(0, 0), b, &DMatrix::zeros(0, 0), r)
        .unwrap_or_else(|| format!("largest |B| entry {:.1e}", max_abs(b)));
    LinalgError::BadlyScaled { what, detail: format!("B R⁻¹ Bᵀ overflows: {detail}") }
}

/// Relative size of a singular value below which a PBH test matrix is deemed rank deficient.
/// The eigenvalue fed to the test carries an error of about ε‖A‖·cond(λ), which makes an exactly
/// uncontrollable mode's smallest singular value about that size; 1e-8 leaves ample margin above
/// it while staying far below the weakest genuinely controllable modes in practice. The tests are
/// only run after a solver has already failed, to explain the failure.
const PBH_RANK_TOL: f64 = 1e-8;

/// Smallest singular value of the complex matrix `Mr + i Mi`, via its real 2×2-block form
/// `[[Mr, −Mi], [Mi, Mr]]` (whose singular values are those of the complex matrix, each
/// doubled). `None` if the SVD does not converge.
fn min_singular_value(mr: &DMatrix<f64>, mi: &DMatrix<f64>) -> Option<f64> {
    let (r, c) = mr.shape();
    let mut big = DMatrix::zeros(2 * r, 2 * c);
    big.view_mut((0, 0), (r, c)).copy_from(mr);
    big.view_mut((r, c), (r, c)).copy_from(mr);
    big.view_mut((0, c), (r, c)).copy_from(&(-mi));
    big.view_mut((r, 0), (r, c)).copy_from(mi);
    let svd = SVD::try_new(big, false, false, f64::EPSILON, 10_000)?;
    svd.singular_values.iter().copied().reduce(f64::min)
}

/// Eigenvalues of `A` (each conjugate pair once, `im ≥ 0`) selected by `pick(re, im)`.
fn picked_eigenvalues(a: &DMatrix<f64>, pick: &dyn Fn(f64, f64) -> bool) -> Vec<(f64, f64)> {
    super::try_eigenvalues(a)
        .unwrap_or_default()
        .into_iter()
        .filter(|&(re, im)| im >= 0.0 && pick(re, im))
        .collect()
}

/// PBH controllability test: returns an eigenvalue λ of `A` selected by `pick` for which
/// `[A − λI, B]` is rank deficient, i.e. a mode that no input can move.
///
/// B's columns are scaled to unit norm first: controllability does not depend on the input
/// units, and without this an input matrix of 1e10 would make every mode look uncontrollable
/// relative to the tolerance (and one of 1e-10 every mode controllable).
pub(crate) fn uncontrollable_mode(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    pick: &dyn Fn(f64, f64) -> bool,
) -> Option<(f64, f64)> {
    let ratio = pbh_ratio(a, b);
    picked_eigenvalues(a, pick).into_iter().find(|&l| ratio(l).is_some_and(|r| r <= PBH_RANK_TOL))
}

/// The least controllable mode by the PBH measure of [`uncontrollable_mode`]: over the
/// eigenvalues λ of `A` selected by `pick`, the smallest σ_min([A − λI, B]) / (‖A‖ + ‖B‖ + |λ|)
/// (B's columns normalised), with its λ. A mode that is uncontrollable in exact arithmetic
/// leaves a ratio at rounding level (~1e-16); the caller picks its own threshold.
#[cfg(test)]
pub(crate) fn weakest_pbh_mode(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    pick: &dyn Fn(f64, f64) -> bool,
) -> Option<((f64, f64), f64)> {
    let ratio = pbh_ratio(a, b);
    picked_eigenvalues(a, pick)
        .into_iter()
        .filter_map(|l| ratio(l).map(|r| (l, r)))
        .min_by(|x, y| x.1.total_cmp(&y.1))
}

/// λ ↦ σ_min([A − λI, B]) / (‖A‖ + ‖B‖ + |λ|), B's columns normalised to unit length
/// (`None` if the SVD does not converge).
fn pbh_ratio<'a>(a: &'a DMatrix<f64>, b: &DMatrix<f64>) -> impl Fn((f64, f64)) -> Option<f64> + 'a {
    let n = a.nrows();
    let m = b.ncols();
    let mut b = b.clone();
    for mut col in b.column_iter_mut() {
        let norm = col.norm();
        if norm > 0.0 && norm.is_finite() {
            col /= norm;
        }
    }
    let scale = (a.norm() + b.norm()).max(f64::MIN_POSITIVE);
    move |(re, im)| {
        let mut mr = DMatrix::zeros(n, n + m);
        mr.view_mut((0, 0), (n, n)).copy_from(&(a - DMatrix::identity(n, n) * re));
        mr.view_mut((0, n), (n, m)).copy_from(&b);
        let mut mi = DMatrix::zeros(n, n + m);
        mi.view_mut((0, 0), (n, n)).fill_diagonal(-im);
        min_singular_value(&mr, &mi).map(|s| s / (scale + re.hypot(im)))
    }
}

/// PBH observability test against the state weight: returns an eigenvalue λ of `A` selected by
/// `pick` for which `[A − λI; Q]` is rank deficient, i.e. a mode the cost does not see (for
/// Q = CᵀC ⪰ 0, Q v = 0 ⇔ C v = 0).
pub(crate) fn unobservable_mode(
    a: &DMatrix<f64>,
    q: &DMatrix<f64>,
    pick: &dyn Fn(f64, f64) -> bool,
) -> Option<(f64, f64)> {
    let n = a.nrows();
    // Scaling Q changes neither its null space nor the test, only the tolerance: unit norm.
    let qn = q.norm();
    let q = &if qn > 0.0 && qn.is_finite() { q / qn } else { q.clone() };
    let scale = (a.norm() + q.norm()).max(f64::MIN_POSITIVE);
    picked_eigenvalues(a, pick).into_iter().find(|&(re, im)| {
        let mut mr = DMatrix::zeros(2 * n, n);
        mr.view_mut((0, 0), (n, n)).copy_from(&(a - DMatrix::identity(n, n) * re));
        mr.view_mut((n, 0), (n, n)).copy_from(q);
        let mut mi = DMatrix::zeros(2 * n, n);
        mi.view_mut((0, 0), (n, n)).fill_diagonal(-im);
        min_singular_value(&mr, &mi).is_some_and(|s| s <= PBH_RANK_TOL * (scale + re.hypot(im)))
    })
}

/// Formats an eigenvalue for error messages.
pub(crate) fn fmt_eig((re, im): (f64, f64)) -> String {
    if im == 0.0 { format!("{re:.6e}") } else { format!("{re:.6e} ± {:.6e}i", im.abs()) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pbh_finds_uncontrollable_unstable_mode() {
        // diag(2, 0.5) with B = [0, 1]ᵀ: the mode at 2 is untouched by the input.
        let a = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let unstable = |re: f64, im: f64| re.hypot(im) >= 1.0;
        let found = uncontrollable_mode(&a, &b, &unstable).expect("uncontrollable");
        assert!((found.0 - 2.0).abs() < 1e-12);
        // With B = [1, 1]ᵀ both modes are controllable.
        let b2 = DMatrix::from_row_slice(2, 1, &[1.0, 1.0]);
        assert!(uncontrollable_mode(&a, &b2, &unstable).is_none());
    }

    #[test]
    fn pbh_verdict_does_not_depend_on_input_or_weight_units() {
        // Both modes of diag(2, 0.5) are reached by B = [1, 1]ᵀ in any units: 1e100 used to
        // put every mode below the tolerance (relative to ‖B‖) and 1e-12 every mode above it.
        let a = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.5]);
        let unstable = |re: f64, im: f64| re.hypot(im) >= 1.0;
        for scale in [1e-12, 1.0, 1e100] {
            let b = DMatrix::from_row_slice(2, 1, &[scale, scale]);
            assert!(uncontrollable_mode(&a, &b, &unstable).is_none(), "scale {scale}");
            let b0 = DMatrix::from_row_slice(2, 1, &[0.0, scale]);
            assert!(uncontrollable_mode(&a, &b0, &unstable).is_some(), "scale {scale}");
            let q = DMatrix::from_row_slice(2, 2, &[scale, 0.0, 0.0, 0.0]);
            assert!(unobservable_mode(&a, &q, &unstable).is_none(), "scale {scale}");
        }
    }

    #[test]
    fn badly_scaled_names_the_offending_data() {
        let one = DMatrix::identity(1, 1);
        assert!(badly_scaled(&one, &one, &one, &one).is_none());
        let big = &one * 1e80;
        let d = badly_scaled(&one, &big, &one, &(&one * 1e-90)).expect("scale");
        assert!(
            d.contains("largest |B| entry 1.0e80")
                && d.contains("smallest eigenvalue of R 1.0e-90"),
            "{d}"
        );
    }

    #[test]
    fn pbh_complex_mode() {
        // A rotation block (eigenvalues ±i) decoupled from the input is uncontrollable.
        let a = DMatrix::from_row_slice(3, 3, &[0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
        let b = DMatrix::from_row_slice(3, 1, &[0.0, 0.0, 1.0]);
        let on_axis = |re: f64, _im: f64| re >= -1e-9;
        let found = uncontrollable_mode(&a, &b, &on_axis).expect("uncontrollable");
        assert!(found.0.abs() < 1e-12 && (found.1 - 1.0).abs() < 1e-12);
        // ... and unobservable through Q = diag(0, 0, 1).
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&[0.0, 0.0, 1.0]));
        assert!(unobservable_mode(&a, &q, &on_axis).is_some());
        assert!(unobservable_mode(&a, &DMatrix::identity(3, 3), &on_axis).is_none());
    }

    #[test]
    fn validation() {
        let a = DMatrix::identity(2, 2);
        let b = DMatrix::zeros(2, 1);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::identity(1, 1);
        assert!(riccati_inputs("t", &a, &b, &q, &r).is_ok());
        let bad_q = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(matches!(
            riccati_inputs("t", &a, &b, &bad_q, &r),
            Err(LinalgError::Dimension { .. })
        ));
        assert!(matches!(
            riccati_inputs("t", &a, &b, &q, &DMatrix::identity(2, 2)),
            Err(LinalgError::Dimension { .. })
        ));
        let mut nan_a = a.clone();
        nan_a[(0, 0)] = f64::NAN;
        assert!(matches!(
            riccati_inputs("t", &nan_a, &b, &q, &r),
            Err(LinalgError::NoStabilisingSolution { .. })
        ));
    }
}
