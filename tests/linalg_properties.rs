//! Property tests for `squall::linalg` on random small systems (n ≤ 6): Riccati residuals and
//! closed-loop stability, ZOH stability preservation, Lyapunov reconstruction, eigenvalue
//! invariants.
//!
//! Riccati tolerance: relative residual ≤ 1e-13 + 1e-16·‖X‖/‖Q‖. The second term is the
//! conditioning of the draw: when weakly controllable unstable modes make ‖X‖ ≫ ‖Q‖, the
//! equation balances terms of size ‖X‖ against Q and rounding in those terms is amplified by
//! that ratio (worst observed over 60 000 draws: 4.5e-18·‖X‖/‖Q‖, e.g. 3e-10 at ‖X‖/‖Q‖ = 9e8,
//! where scipy's own residual is 9e-9). Draws whose controllability matrix has
//! σ_min/σ_max ≤ 1e-3 are excluded: they reach ‖X‖/‖Q‖ ~ 1e9 and beyond, where no f64 method
//! meets the solvers' 1e-8 acceptance (scipy included) and an error is the correct answer.
//! Other tolerances are a few hundred ulps of backward-stable computations.

use nalgebra::DMatrix;
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use squall::linalg::*;

fn matrix(r: usize, c: usize, lo: f64, hi: f64) -> impl Strategy<Value = DMatrix<f64>> {
    prop::collection::vec(lo..hi, r * c).prop_map(move |v| DMatrix::from_vec(r, c, v))
}

/// (A, B, C, D) with A n×n, B n×m, C (n×n), D (m×m); weights are built as Q = CᵀC + δI,
/// R = DᵀD + 0.1 I.
fn system(
    scale: f64,
) -> impl Strategy<Value = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)> {
    (1usize..=6, 1usize..=3).prop_flat_map(move |(n, m)| {
        (
            matrix(n, n, -scale, scale),
            matrix(n, m, -1.0, 1.0),
            matrix(n, n, -1.0, 1.0),
            matrix(m, m, -1.0, 1.0),
        )
    })
}

/// Smallest over largest singular value of the controllability matrix [B, AB, …, A^{n−1}B].
/// Random draws are controllable with probability one; the nearly uncontrollable ones are
/// excluded (see the header).
fn controllability_ratio(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    let n = a.nrows();
    let m = b.ncols();
    let mut ctrb = DMatrix::zeros(n, n * m);
    let mut block = b.clone();
    for k in 0..n {
        ctrb.view_mut((0, k * m), (n, m)).copy_from(&block);
        block = a * block;
    }
    let sv = ctrb.singular_values();
    let max = sv.max();
    if max > 0.0 { sv.min() / max } else { 0.0 }
}

fn weights(c: &DMatrix<f64>, d: &DMatrix<f64>, delta: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = c.ncols();
    let m = d.nrows();
    let q = c.transpose() * c + DMatrix::identity(n, n) * delta;
    let r = d.transpose() * d + DMatrix::identity(m, m) * 0.1;
    (q, r)
}

/// Conditioning-aware Riccati residual tolerance (see the header).
fn riccati_tol(x: &DMatrix<f64>, q: &DMatrix<f64>) -> f64 {
    1e-13 + 1e-16 * x.norm() / q.norm().max(f64::MIN_POSITIVE)
}

fn fail(e: LinalgError) -> TestCaseError {
    TestCaseError::fail(e.to_string())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn dare_residual_small_and_closed_loop_stable(
        (a, b, c, d) in system(1.5),
        singular_q in any::<bool>(),
    ) {
        prop_assume!(controllability_ratio(&a, &b) > 1e-3);
        // Half the cases use a rank-deficient Q (first row of C only): (C, A) is then observable
        // only generically, and when not, the Newton fallback must still find the stabilising X.
        let c = if singular_q { c.rows(0, 1).into_owned() } else { c };
        let (q, r) = weights(&c, &d, if singular_q { 0.0 } else { 1e-2 });
        let (k, x) = dlqr_gain(&a, &b, &q, &r).map_err(fail)?;
        let atxa = a.transpose() * &x * &a;
        let atxbk = a.transpose() * &x * &b * &k;
        let res = (&atxa - &x - &atxbk + &q).norm()
            / (atxa.norm() + x.norm() + atxbk.norm() + q.norm());
        let tol = riccati_tol(&x, &q);
        prop_assert!(res <= tol, "residual {res:e} > {tol:e}");
        prop_assert!(spectral_radius(&(&a - &b * &k)) < 1.0);
        prop_assert!((&x - x.transpose()).norm() <= 1e-13 * x.norm());
    }

    #[test]
    fn care_residual_small_and_closed_loop_stable(
        (a, b, c, d) in system(2.0),
        singular_q in any::<bool>(),
    ) {
        prop_assume!(controllability_ratio(&a, &b) > 1e-3);
        let c = if singular_q { c.rows(0, 1).into_owned() } else { c };
        let (q, r) = weights(&c, &d, if singular_q { 0.0 } else { 1e-2 });
        let (k, x) = lqr_gain(&a, &b, &q, &r).map_err(fail)?;
        let atx = a.transpose() * &x;
        let xbk = &x * &b * &k;
        let res = (&atx + atx.transpose() - &xbk + &q).norm()
            / (2.0 * atx.norm() + xbk.norm() + q.norm());
        let tol = riccati_tol(&x, &q);
        prop_assert!(res <= tol, "residual {res:e} > {tol:e}");
        let abscissa = eigenvalues(&(&a - &b * &k)).iter().map(|e| e.0).fold(f64::NEG_INFINITY, f64::max);
        prop_assert!(abscissa < 0.0, "abscissa {abscissa}");
    }

    #[test]
    fn zoh_of_stable_a_is_schur_stable(
        (m, b) in (1usize..=6, 1usize..=3).prop_flat_map(|(n, k)| (matrix(n, n, -3.0, 3.0), matrix(n, k, -1.0, 1.0))),
        dt in 1e-3f64..2.0,
    ) {
        // Shifting by more than ‖M‖_F ≥ ‖M‖₂ puts every eigenvalue in Re < −0.1.
        let n = m.nrows();
        let a = &m - DMatrix::identity(n, n) * (m.norm() + 0.1);
        let (ad, _bd) = zoh(&a, &b, dt);
        let rho = spectral_radius(&ad);
        prop_assert!(rho < 1.0, "rho {rho}");
        // Spectral mapping: ρ(e^{A dt}) = e^{α dt}, α the spectral abscissa of A.
        let alpha = eigenvalues(&a).iter().map(|e| e.0).fold(f64::NEG_INFINITY, f64::max);
        prop_assert!((rho - (alpha * dt).exp()).abs() < 1e-10, "{rho} vs {}", (alpha * dt).exp());
    }

    #[test]
    fn zoh_sum_equals_zoh_of_multiple_step(
        (a, b) in (1usize..=5, 1usize..=3).prop_flat_map(|(n, k)| (matrix(n, n, -2.0, 2.0), matrix(n, k, -1.0, 1.0))),
        dt in 1e-3f64..0.05,
        steps in 0usize..40,
    ) {
        let (ad, bd) = zoh(&a, &b, dt);
        let (p, s) = zoh_sum(&ad, &bd, steps);
        let (p_want, s_want) = zoh(&a, &b, steps as f64 * dt);
        prop_assert!((&p - &p_want).norm() <= 1e-12 * p_want.norm().max(1.0));
        prop_assert!((&s - &s_want).norm() <= 1e-12 * s_want.norm().max(1.0));
    }

    #[test]
    fn dlyap_reconstructs(
        (m, c) in (1usize..=6).prop_flat_map(|n| (matrix(n, n, -1.0, 1.0), matrix(n, n, -1.0, 1.0))),
        radius in 0.1f64..0.999,
    ) {
        // ρ(A) ≤ ‖A‖₂ ≤ ‖A‖_F = radius < 1.
        let norm = m.norm();
        prop_assume!(norm > 1e-6);
        let a = &m * (radius / norm);
        let q = c.transpose() * &c;
        let x = dlyap(&a, &q).map_err(fail)?;
        let res = (&a * &x * a.transpose() - &x + &q).norm();
        prop_assert!(res <= 1e-13 * (x.norm() + q.norm()), "residual {:e}", res / x.norm());
        prop_assert!((&x - x.transpose()).norm() <= 1e-13 * x.norm().max(f64::MIN_POSITIVE));
    }

    #[test]
    fn eigenvalue_invariants(a in (1usize..=8).prop_flat_map(|n| matrix(n, n, -5.0, 5.0))) {
        let n = a.nrows();
        let e = eigenvalues(&a);
        prop_assert_eq!(e.len(), n);
        let scale = a.norm().max(1.0);
        // Σλ = trace A, and the spectrum is closed under conjugation.
        let sum_re: f64 = e.iter().map(|p| p.0).sum();
        let sum_im: f64 = e.iter().map(|p| p.1).sum();
        prop_assert!((sum_re - a.trace()).abs() <= 1e-12 * scale * n as f64);
        prop_assert!(sum_im.abs() <= 1e-12 * scale * n as f64);
        for &(re, im) in &e {
            if im != 0.0 {
                prop_assert!(e.iter().any(|&(r2, i2)| (r2 - re).abs() <= 1e-12 * scale && (i2 + im).abs() <= 1e-12 * scale));
            }
        }
        let rho = spectral_radius(&a);
        prop_assert!((rho - e[0].0.hypot(e[0].1)).abs() <= f64::EPSILON * rho);
        // Each λ is an eigenvalue: A − λI is (numerically) singular. For complex λ use the real
        // 2n×2n form [[A − re I, im I], [−im I, A − re I]].
        for &(re, im) in &e {
            let mut big = DMatrix::zeros(2 * n, 2 * n);
            let shifted = &a - DMatrix::identity(n, n) * re;
            big.view_mut((0, 0), (n, n)).copy_from(&shifted);
            big.view_mut((n, n), (n, n)).copy_from(&shifted);
            big.view_mut((0, n), (n, n)).fill_diagonal(im);
            big.view_mut((n, 0), (n, n)).fill_diagonal(-im);
            let smin = big.singular_values().min();
            prop_assert!(smin <= 1e-9 * scale, "σ_min {smin:e} for λ = {re} + {im}i");
        }
    }

    #[test]
    fn eigenvalues_of_known_spectrum_under_orthogonal_similarity(
        n_pairs in 1usize..=4,
        seed in matrix(8, 8, -1.0, 1.0),
        radii in prop::collection::vec(0.5f64..0.99999, 4),
        angles in prop::collection::vec(0.001f64..3.0, 4),
    ) {
        // Block-diagonal rotations r_k [[cos, −sin], [sin, cos]] (eigenvalues r_k e^{±iθ_k},
        // lightly damped when r_k → 1) conjugated by a random orthogonal Q: eigenvalues are
        // perfectly conditioned, so they must be recovered to ~ε‖A‖.
        let n = 2 * n_pairs;
        let mut d = DMatrix::zeros(n, n);
        let mut want = Vec::new();
        for k in 0..n_pairs {
            let (r, t) = (radii[k], angles[k]);
            d[(2 * k, 2 * k)] = r * t.cos();
            d[(2 * k, 2 * k + 1)] = -r * t.sin();
            d[(2 * k + 1, 2 * k)] = r * t.sin();
            d[(2 * k + 1, 2 * k + 1)] = r * t.cos();
            want.push((r * t.cos(), r * t.sin()));
            want.push((r * t.cos(), -r * t.sin()));
        }
        let qr = seed.view((0, 0), (n, n)).into_owned().qr();
        let q = qr.q();
        let a = &q * &d * q.transpose();
        let got = eigenvalues(&a);
        for w in &want {
            let best = got.iter().map(|g| (g.0 - w.0).hypot(g.1 - w.1)).fold(f64::INFINITY, f64::min);
            prop_assert!(best <= 1e-13, "{w:?} missing from {got:?}");
        }
        let rho_want = radii[..n_pairs].iter().cloned().fold(0.0, f64::max);
        prop_assert!((spectral_radius(&a) - rho_want).abs() <= 1e-13);
    }
}
