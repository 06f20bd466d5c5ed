//! Exact binomial confidence bounds on a failure probability, and the zero-failure sample
//! size needed to demonstrate one.
//!
//! Owns the Clopper–Pearson interval ([`clopper_pearson`], [`clopper_pearson_upper`]) and
//! [`samples_needed`]. These are the statements a robustness campaign certifies ("with 95 %
//! confidence the probability of exceeding the limit is below 0.3 %"), so they use the exact
//! (conservative) interval rather than a normal approximation, which is badly wrong at the
//! zero or few failures such campaigns aim for.

use crate::stats::special::{Tail, solve_incomplete_beta};

/// Two-sided Clopper–Pearson interval `(lo, hi)` for the failure probability after
/// `failures` failures in `n` independent trials, at `confidence` (e.g. 0.95).
///
/// With `alpha = 1 - confidence`, `lo` is the `alpha / 2` quantile of
/// Beta(failures, n - failures + 1) and `hi` the `1 - alpha / 2` quantile of
/// Beta(failures + 1, n - failures), inverted from the regularized incomplete beta function
/// ([`crate::stats::special`]); `lo = 0` when `failures = 0` and `hi = 1` when
/// `failures = n`. Each side has at most `alpha / 2` non-coverage, so the interval is
/// conservative. For a one-sided demonstration use [`clopper_pearson_upper`], which puts
/// all of `alpha` on the upper side.
///
/// `n = 0` gives the vacuous `(0, 1)`. `failures > n`, or `confidence` NaN or outside
/// (0, 1), gives `(NaN, NaN)`.
pub fn clopper_pearson(failures: u64, n: u64, confidence: f64) -> (f64, f64) {
    if failures > n || !(confidence > 0.0 && confidence < 1.0) {
        return (f64::NAN, f64::NAN);
    }
    let half_alpha = (1.0 - confidence) / 2.0;
    let (k, n_f) = (failures as f64, n as f64);
    let lo = if failures == 0 {
        0.0
    } else {
        solve_incomplete_beta(half_alpha, Tail::Lower, k, n_f - k + 1.0)
    };
    // The upper bound's target 1 - alpha/2 is passed as its upper-tail complement alpha/2,
    // which keeps its digits.
    let hi = if failures == n {
        1.0
    } else {
        solve_incomplete_beta(half_alpha, Tail::Upper, k + 1.0, n_f - k)
    };
    (lo, hi)
}

/// One-sided Clopper–Pearson upper bound on the failure probability: the
/// `confidence` quantile of Beta(failures + 1, n - failures), or 1 when `failures = n`.
///
/// With zero failures this is `1 - (1 - confidence)^(1/n)`, the bound that
/// [`samples_needed`] inverts. `n = 0` gives 1; `failures > n` or an invalid `confidence`
/// gives NaN.
pub fn clopper_pearson_upper(failures: u64, n: u64, confidence: f64) -> f64 {
    if failures > n || !(confidence > 0.0 && confidence < 1.0) {
        return f64::NAN;
    }
    if failures == n {
        return 1.0;
    }
    let (k, n_f) = (failures as f64, n as f64);
    solve_incomplete_beta(1.0 - confidence, Tail::Upper, k + 1.0, n_f - k)
}

/// Number of failure-free trials needed to show, at `confidence`, that the failure
/// probability is below `p`: the smallest `n` with `(1 - p)^n <= 1 - confidence`, i.e.
/// `ceil(ln(1 - confidence) / ln(1 - p))`.
///
/// Logarithms use `ln_1p` so small `p` keeps full precision. A ratio within 4 ulps above an
/// integer is taken as that integer, because it is then rounding noise from an exact case
/// (p = 0.5, confidence = 0.75 needs exactly 2, not 3).
///
/// Edge cases, from the definition: `confidence <= 0` needs 0 trials; `p >= 1` needs 1;
/// `p <= 0`, `confidence >= 1` or any NaN can never be demonstrated and give `u64::MAX`,
/// as does a count too large for `u64`.
pub fn samples_needed(p: f64, confidence: f64) -> u64 {
    if p.is_nan() || confidence.is_nan() || p <= 0.0 || confidence >= 1.0 {
        return u64::MAX;
    }
    if confidence <= 0.0 {
        return 0;
    }
    if p >= 1.0 {
        return 1;
    }
    let ratio = (-confidence).ln_1p() / (-p).ln_1p();
    let up = ratio.ceil();
    let n = if up - 1.0 >= 1.0 && ratio - (up - 1.0) <= 4.0 * f64::EPSILON * ratio {
        up - 1.0
    } else {
        up
    };
    // Float-to-int `as` saturates, so astronomically small p gives u64::MAX.
    n as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{int, num, parse};
    use proptest::prelude::*;

    const REFERENCE: &str = include_str!("../../tests/data/stats_reference.json");

    fn rel_err(got: f64, want: f64) -> f64 {
        if want.abs() > 0.0 { ((got - want) / want).abs() } else { got.abs() }
    }

    #[test]
    fn matches_scipy_beta_ppf() {
        let data = parse(REFERENCE);
        let cases = data["clopper_pearson"].as_array().expect("cases");
        assert!(cases.len() >= 100);
        for case in cases {
            let (k, n, c) = (int(&case["k"]), int(&case["n"]), num(&case["confidence"]));
            let (lo, hi) = clopper_pearson(k, n, c);
            let upper = clopper_pearson_upper(k, n, c);
            for (got, key) in [(lo, "lo"), (hi, "hi"), (upper, "upper")] {
                // Against the 50-digit mpmath values: 1e-13 relative (worst seen 3e-15; the
                // finite tail sums and the mode-centred prefactor keep errors near rounding).
                let exact = num(&case[format!("{key}_exact").as_str()]);
                assert!(
                    rel_err(got, exact) <= 1e-13,
                    "k={k} n={n} c={c} {key}: got {got:e}, exact {exact:e}"
                );
                // Against scipy.stats.beta.ppf: 2e-12, because scipy itself is up to 9e-13
                // off the exact value at n = 1e5 (the generator prints its largest gap).
                let scipy = num(&case[key]);
                assert!(
                    rel_err(got, scipy) <= 2e-12,
                    "k={k} n={n} c={c} {key}: got {got:e}, scipy {scipy:e}"
                );
            }
        }
    }

    #[test]
    fn boundary_cases_are_exact() {
        let (lo, hi) = clopper_pearson(0, 10, 0.95);
        assert_eq!(lo.to_bits(), 0.0f64.to_bits());
        assert!(hi < 1.0);
        let (lo, hi) = clopper_pearson(10, 10, 0.95);
        assert_eq!(hi.to_bits(), 1.0f64.to_bits());
        assert!(lo > 0.0);
        // k = 0: hi = 1 - (alpha/2)^(1/n).
        let (_, hi) = clopper_pearson(0, 1, 0.9);
        assert!((hi - 0.95).abs() < 1e-15);
        let (lo, hi) = clopper_pearson(0, 0, 0.95);
        assert_eq!((lo.to_bits(), hi.to_bits()), (0.0f64.to_bits(), 1.0f64.to_bits()));
    }

    #[test]
    fn invalid_inputs_give_nan() {
        assert!(clopper_pearson(3, 2, 0.95).0.is_nan());
        assert!(clopper_pearson(1, 2, 1.0).1.is_nan());
        assert!(clopper_pearson(1, 2, 0.0).1.is_nan());
        assert!(clopper_pearson(1, 2, f64::NAN).0.is_nan());
        assert!(clopper_pearson_upper(3, 2, 0.95).is_nan());
    }

    #[test]
    fn samples_needed_matches_reference() {
        let data = parse(REFERENCE);
        let cases = data["samples_needed"].as_array().expect("cases");
        assert!(cases.len() >= 30);
        for case in cases {
            let (p, c) = (num(&case["p"]), num(&case["confidence"]));
            assert_eq!(samples_needed(p, c), int(&case["n"]), "p={p} c={c}");
        }
    }

    #[test]
    fn samples_needed_known_values_and_edges() {
        // The classic "rule of three": 95 % confidence of p < 1e-3 needs 2995 clean runs.
        assert_eq!(samples_needed(1e-3, 0.95), 2995);
        assert_eq!(samples_needed(0.01, 0.99), 459);
        // Exact case: 0.5^2 = 0.25 = 1 - 0.75.
        assert_eq!(samples_needed(0.5, 0.75), 2);
        assert_eq!(samples_needed(0.1, 0.0), 0);
        assert_eq!(samples_needed(1.0, 0.95), 1);
        assert_eq!(samples_needed(0.0, 0.95), u64::MAX);
        assert_eq!(samples_needed(0.1, 1.0), u64::MAX);
        assert_eq!(samples_needed(f64::NAN, 0.9), u64::MAX);
        assert_eq!(samples_needed(1e-300, 0.9), u64::MAX);
    }

    proptest! {
        #[test]
        fn interval_contains_estimate(n in 1_u64..20_000, frac in 0.0_f64..=1.0, c in 0.5_f64..0.9999) {
            let k = ((n as f64) * frac).round() as u64;
            let (lo, hi) = clopper_pearson(k, n, c);
            let estimate = k as f64 / n as f64;
            prop_assert!(lo <= estimate && estimate <= hi, "k={} n={} [{}, {}]", k, n, lo, hi);
            prop_assert!((0.0..=1.0).contains(&lo) && (0.0..=1.0).contains(&hi));
            // The one-sided bound spends all of alpha on one side, so it is tighter.
            prop_assert!(clopper_pearson_upper(k, n, c) <= hi);
        }

        #[test]
        fn samples_needed_is_minimal(p in 1e-5_f64..0.9, c in 0.01_f64..0.9999) {
            let n = samples_needed(p, c);
            // n clean runs demonstrate p, n - 1 do not: checked through the exact bound.
            prop_assert!(clopper_pearson_upper(0, n, c) <= p * (1.0 + 1e-12));
            if n > 1 {
                prop_assert!(clopper_pearson_upper(0, n - 1, c) > p * (1.0 - 1e-12));
            }
        }
    }
}
