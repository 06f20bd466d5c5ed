//! Special functions behind the exact binomial intervals: log-gamma, log-beta and the
//! regularized incomplete beta function with its inverse.
//!
//! Owns the numerics only; [`crate::stats::binomial`] turns them into confidence bounds.
//! Everything is implemented here rather than pulled from a crate because the algorithms are
//! short and classical, and the tests pin them to 50-digit mpmath values (worst errors seen:
//! 1e-14 relative for the function, 3e-15 for Clopper–Pearson bounds up to n = 1e5):
//!
//! * log-gamma: Stirling's series with eight Bernoulli terms for `x >= 10`, upward recurrence
//!   below that;
//! * log-beta: the Stirling-corrected form (as in R's `lbeta`) so large arguments do not
//!   cancel catastrophically;
//! * incomplete beta: for integer shapes up to 64, the finite sum of positive terms for the
//!   smaller tail (the binomial bounds' common case); otherwise the continued fraction
//!   evaluated with the modified Lentz method (Numerical Recipes §6.4) on whichever side of
//!   the mean converges fast, with its prefactor expanded about the mode for large shapes;
//! * inverse: safeguarded Newton iteration in a shrinking bracket, started from the
//!   Cornish–Fisher style guess of Abramowitz & Stegun 26.5.22, solving in the smaller tail.

/// ln(sqrt(2 pi)).
const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// Smallest magnitude the Lentz recurrences may reach before being nudged, so a zero
/// denominator cannot stop the continued fraction.
const LENTZ_TINY: f64 = 1e-300;

/// Continued-fraction iteration cap. Convergence takes O(sqrt(max(a, b))) terms, a few
/// hundred for a million samples, so hitting this means the inputs are far outside what the
/// binomial bounds produce.
const MAX_CF_TERMS: usize = 100_000;

/// Newton/bisection iteration cap for the inverse; each bisection halves the bracket, so
/// 400 steps reach any representable x in (0, 1).
const MAX_INVERSE_STEPS: usize = 400;

/// Natural log of the gamma function for `x > 0` (NaN for `x <= 0` or NaN, `inf` for `inf`).
///
/// Absolute accuracy is a few ulps of `|ln Γ(x)|`, which is what [`ln_beta`]-style
/// differences need (relative accuracy is lower near the zeros at 1 and 2).
pub fn ln_gamma(x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 {
        return f64::NAN;
    }
    if x.is_infinite() {
        return f64::INFINITY;
    }
    // Γ(x) = Γ(x + k) / (x (x + 1) ... (x + k - 1)): shift up to where Stirling's series
    // converges to full precision. The product has at most ten factors and cannot overflow.
    let mut shifted = x;
    let mut product = 1.0;
    while shifted < 10.0 {
        product *= shifted;
        shifted += 1.0;
    }
    let stirling =
        (shifted - 0.5) * shifted.ln() - shifted + LN_SQRT_2PI + stirling_correction(shifted);
    stirling - product.ln()
}

/// `ln Γ(x) - [(x - 1/2) ln x - x + ln sqrt(2 pi)]` for `x >= 10`, from the Bernoulli-number
/// series; eight terms leave an error below 2e-18 at x = 10.
fn stirling_correction(x: f64) -> f64 {
    // B_2k / (2k (2k - 1)) for k = 1..8.
    const COEFFS: [f64; 8] = [
        1.0 / 12.0,
        -1.0 / 360.0,
        1.0 / 1260.0,
        -1.0 / 1680.0,
        1.0 / 1188.0,
        -691.0 / 360_360.0,
        1.0 / 156.0,
        -3617.0 / 122_400.0,
    ];
    let inv = 1.0 / x;
    let inv_sq = inv * inv;
    inv * COEFFS.iter().rev().fold(0.0, |acc, &c| acc * inv_sq + c)
}

/// Natural log of the beta function `B(a, b) = Γ(a) Γ(b) / Γ(a + b)` for `a, b > 0`.
///
/// For large arguments the three log-gammas nearly cancel; the Stirling corrections are
/// combined first and the leading terms rewritten with `ln_1p`, which keeps the result
/// accurate to a few ulps of its own magnitude rather than of `ln Γ(a + b)`.
pub fn ln_beta(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() || a <= 0.0 || b <= 0.0 {
        return f64::NAN;
    }
    let (p, q) = if a <= b { (a, b) } else { (b, a) };
    let s = p + q;
    if p >= 10.0 {
        let corr = stirling_correction(p) + stirling_correction(q) - stirling_correction(s);
        -0.5 * q.ln() + LN_SQRT_2PI + corr + (p - 0.5) * (p / s).ln() + q * (-p / s).ln_1p()
    } else if q >= 10.0 {
        let corr = stirling_correction(q) - stirling_correction(s);
        ln_gamma(p) + corr + p - p * s.ln() + (q - 0.5) * (-p / s).ln_1p()
    } else {
        ln_gamma(p) + ln_gamma(q) - ln_gamma(s)
    }
}

/// Regularized incomplete beta function `I_x(a, b)`: the CDF at `x` of a Beta(a, b)
/// variable, for `a, b > 0`.
///
/// `x <= 0` gives 0 and `x >= 1` gives 1; NaN or non-positive `a`, `b` give NaN. Relative
/// accuracy is about 1e-14 for shapes up to 1e4 (tested against mpmath), degrading slowly
/// as the continued fraction needs more terms (O(sqrt(max(a, b)))).
pub fn regularized_incomplete_beta(x: f64, a: f64, b: f64) -> f64 {
    incomplete_beta_pair(x, a, b).0
}

/// `1 - I_x(a, b)` computed directly, so upper-tail probabilities keep their relative
/// accuracy when `I_x(a, b)` is close to 1.
pub fn regularized_incomplete_beta_complement(x: f64, a: f64, b: f64) -> f64 {
    incomplete_beta_pair(x, a, b).1
}

/// `(I_x(a, b), 1 - I_x(a, b))`, each computed on the side where it is accurate.
fn incomplete_beta_pair(x: f64, a: f64, b: f64) -> (f64, f64) {
    if x.is_nan() || a.is_nan() || b.is_nan() || a <= 0.0 || b <= 0.0 {
        return (f64::NAN, f64::NAN);
    }
    if x <= 0.0 {
        return (0.0, 1.0);
    }
    if x >= 1.0 {
        return (1.0, 0.0);
    }
    // Integer shapes, which are all the binomial bounds use, have finite sums of positive
    // terms for one tail. They are used when that tail is the smaller one (so it is the
    // accurate quantity); the continued fraction, whose leading terms can cancel near its
    // switch point, is left for the rest.
    if let Some(upper) = upper_tail_finite_sum(x, a, b)
        && upper <= 0.5
    {
        return (1.0 - upper, upper);
    }
    if let Some(lower) = lower_tail_finite_sum(x, a, b)
        && lower <= 0.5
    {
        return (lower, 1.0 - lower);
    }
    let y = 1.0 - x;
    let prefactor = ln_prefactor(x, a, b).exp();
    // The continued fraction converges quickly for x below the mean-ish point
    // (a + 1) / (a + b + 2); above it, use the symmetry I_x(a, b) = 1 - I_{1-x}(b, a).
    if x < (a + 1.0) / (a + b + 2.0) {
        let lower = prefactor * beta_continued_fraction(x, y, a, b) / a;
        (lower, 1.0 - lower)
    } else {
        let upper = prefactor * beta_continued_fraction(y, x, b, a) / b;
        (1.0 - upper, upper)
    }
}

/// Largest integer shape for which the finite tail sums are used (one term per unit).
const MAX_FINITE_SUM_TERMS: f64 = 64.0;

/// Below this log-magnitude the leading factor of a finite sum would underflow.
const MIN_LN_LEADING: f64 = -700.0;

/// `1 - I_x(a, b)` for integer `a` in 1..=64 as the finite negative-binomial sum
/// `(1 - x)^b Σ_{j<a} (b)_j / j! x^j` (DLMF 8.17.5 with the symmetry relation); `None` when
/// `a` is not such an integer or the leading power underflows.
fn upper_tail_finite_sum(x: f64, a: f64, b: f64) -> Option<f64> {
    finite_tail_sum(a, b, x, (-x).ln_1p())
}

/// `I_x(a, b)` for integer `b` in 1..=64 as `x^a Σ_{j<b} (a)_j / j! (1 - x)^j`; `None`
/// otherwise (see [`upper_tail_finite_sum`]).
fn lower_tail_finite_sum(x: f64, a: f64, b: f64) -> Option<f64> {
    finite_tail_sum(b, a, 1.0 - x, x.ln())
}

/// `exp(shape * ln_base) Σ_{j<terms} (shape)_j / j! ratio^j` for a small integer `terms`.
fn finite_tail_sum(terms: f64, shape: f64, ratio: f64, ln_base: f64) -> Option<f64> {
    if terms.fract() != 0.0 || !(1.0..=MAX_FINITE_SUM_TERMS).contains(&terms) {
        return None;
    }
    let ln_leading = shape * ln_base;
    if ln_leading < MIN_LN_LEADING {
        return None;
    }
    let mut term = 1.0;
    let mut sum = 1.0;
    for j in 1..(terms as u32) {
        let j = f64::from(j);
        term *= (shape + j - 1.0) / j * ratio;
        sum += term;
    }
    Some(ln_leading.exp() * sum)
}

/// `ln(x^a (1 - x)^b / B(a, b))`, the prefactor of the continued fraction (and `x (1 - x)`
/// times the Beta(a, b) density).
///
/// Written naively it is a difference of terms of size `a + b` whose rounding errors swamp
/// the result for large shapes (1e-12 relative at a + b = 1e4). For `a, b >= 10` it is
/// instead expanded about the mode `x0 = a / (a + b)` (DiDonato & Morris 1992, `brcomp`):
/// with `t = x / x0 - 1` and `u = (1 - x) / (1 - x0) - 1`, the linear terms `a t + b u`
/// cancel exactly, leaving `a (ln(1+t) - t) + b (ln(1+u) - u)` plus the small
/// Stirling remainder `ln sqrt(a b / (2 pi (a + b))) - corrections`.
fn ln_prefactor(x: f64, a: f64, b: f64) -> f64 {
    if a.min(b) < 10.0 {
        return a * x.ln() + b * (-x).ln_1p() - ln_beta(a, b);
    }
    let s = a + b;
    // x - a / s with a single rounding (fused multiply-add), so the distance from the mode
    // keeps its relative accuracy even when x is very close to it.
    let delta = x.mul_add(s, -a) / s;
    let t = delta * s / a;
    let u = -delta * s / b;
    let corr = stirling_correction(a) + stirling_correction(b) - stirling_correction(s);
    a * ln_1p_minus_x(t) + b * ln_1p_minus_x(u) + 0.5 * (a * b / s).ln() - LN_SQRT_2PI - corr
}

/// `ln(1 + t) - t` for `t > -1`, accurate also for small `t`, where the two terms cancel.
fn ln_1p_minus_x(t: f64) -> f64 {
    if t.abs() >= 0.5 {
        return t.ln_1p() - t;
    }
    // ln(1 + t) = 2 atanh(r) = 2 (r + r^3/3 + r^5/5 + ...) with r = t / (2 + t), and
    // 2 r - t = -t^2 / (2 + t) exactly, so no term of the sum cancels another.
    let r = t / (2.0 + t);
    let r2 = r * r;
    let mut power = 1.0;
    let mut series = 0.0;
    for k in 0..40 {
        let term = power / f64::from(2 * k + 3);
        series += term;
        if term <= f64::EPSILON * series {
            break;
        }
        power *= r2;
    }
    -t * t / (2.0 + t) + 2.0 * r * r2 * series
}

/// Continued fraction for the incomplete beta function, modified Lentz evaluation; `y` is
/// `1 - x`, passed separately because the caller may know it more accurately.
fn beta_continued_fraction(x: f64, y: f64, a: f64, b: f64) -> f64 {
    let nudge = |v: f64| if v.abs() < LENTZ_TINY { LENTZ_TINY } else { v };
    let qab = a + b;
    let qap = a + 1.0;
    let qam = a - 1.0;
    let mut c = 1.0;
    // 1 - (a + b) x / (a + 1), rewritten as ((a + 1) y - (b - 1) x) / (a + 1): near the
    // switch point the original form subtracts two numbers close to 1.
    let mut d = 1.0 / nudge((qap * y - (b - 1.0) * x) / qap);
    let mut h = d;
    for m in 1..=MAX_CF_TERMS {
        let m = m as f64;
        let m2 = 2.0 * m;
        // Even step of the recurrence.
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 / nudge(1.0 + aa * d);
        c = nudge(1.0 + aa / c);
        h *= d * c;
        // Odd step.
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 / nudge(1.0 + aa * d);
        c = nudge(1.0 + aa / c);
        let delta = d * c;
        h *= delta;
        if (delta - 1.0).abs() <= f64::EPSILON {
            break;
        }
    }
    h
}

/// Inverse of the regularized incomplete beta function: the `x` in [0, 1] with
/// `I_x(a, b) = p` (the Beta(a, b) quantile), for `a, b > 0`.
///
/// `p <= 0` gives 0, `p >= 1` gives 1; NaN or non-positive `a`, `b` give NaN. `a = 1` and
/// `b = 1` use the closed forms `1 - (1 - p)^(1/b)` and `p^(1/a)`. Otherwise the root is
/// found to within a few ulps of `x` (limited by the accuracy of
/// [`regularized_incomplete_beta`]).
pub fn inverse_regularized_incomplete_beta(p: f64, a: f64, b: f64) -> f64 {
    if p.is_nan() || a.is_nan() || b.is_nan() || a <= 0.0 || b <= 0.0 {
        return f64::NAN;
    }
    if p <= 0.0 {
        return 0.0;
    }
    if p >= 1.0 {
        return 1.0;
    }
    if p <= 0.5 {
        solve_incomplete_beta(p, Tail::Lower, a, b)
    } else {
        // 1 - p is exact for p >= 0.5, and the upper tail is the accurate side there.
        solve_incomplete_beta(1.0 - p, Tail::Upper, a, b)
    }
}

/// Which tail probability a target refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Tail {
    /// `I_x(a, b)`, the probability below `x`.
    Lower,
    /// `1 - I_x(a, b)`, the probability above `x`.
    Upper,
}

/// Finds `x` whose `tail` probability under Beta(a, b) equals `target` (in (0, 1)).
///
/// Taking the target as a tail probability lets callers pass small upper-tail
/// probabilities (like alpha/2 for an upper confidence bound) without forming `1 - alpha/2`
/// and losing their low-order digits.
#[allow(
    clippy::float_cmp,
    reason = "a or b exactly 1 selects a closed form; any other value takes the general path"
)]
pub(crate) fn solve_incomplete_beta(target: f64, tail: Tail, a: f64, b: f64) -> f64 {
    if target.is_nan() || a.is_nan() || b.is_nan() || a <= 0.0 || b <= 0.0 {
        return f64::NAN;
    }
    if target <= 0.0 {
        return if tail == Tail::Lower { 0.0 } else { 1.0 };
    }
    if target >= 1.0 {
        return if tail == Tail::Lower { 1.0 } else { 0.0 };
    }
    // Closed forms: I_x(1, b) = 1 - (1 - x)^b and I_x(a, 1) = x^a.
    if a == 1.0 {
        let ln_survival = match tail {
            Tail::Lower => (-target).ln_1p(),
            Tail::Upper => target.ln(),
        };
        return -(ln_survival / b).exp_m1();
    }
    if b == 1.0 {
        let ln_cdf = match tail {
            Tail::Lower => target.ln(),
            Tail::Upper => (-target).ln_1p(),
        };
        return (ln_cdf / a).exp();
    }

    // g(x) increases with x in both cases, so the bracket logic is shared.
    let g = |x: f64| {
        let (lower, upper) = incomplete_beta_pair(x, a, b);
        match tail {
            Tail::Lower => lower - target,
            Tail::Upper => target - upper,
        }
    };
    let density = |x: f64| ln_prefactor(x, a, b).exp() / (x * (1.0 - x));

    let lower_p = match tail {
        Tail::Lower => target,
        Tail::Upper => 1.0 - target,
    };
    let mut x = initial_guess(lower_p, a, b);
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    for _ in 0..MAX_INVERSE_STEPS {
        let gx = g(x);
        if gx == 0.0 {
            return x;
        }
        if gx < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let step = gx / density(x);
        let newton = x - step;
        let next = if newton.is_finite() && newton > lo && newton < hi {
            newton
        } else if lo > 0.0 && hi / lo > 4.0 {
            // The bracket spans orders of magnitude (a deep tail): bisect in log space so
            // tiny roots are reached in a few dozen steps rather than a thousand.
            (lo * hi).sqrt()
        } else if lo == 0.0 {
            hi / 16.0
        } else {
            0.5 * (lo + hi)
        };
        if (next - x).abs() <= 2.0 * f64::EPSILON * next.abs() || hi - lo <= f64::EPSILON * hi {
            return next;
        }
        x = next;
    }
    x
}

/// Starting point for the Newton iteration, from Abramowitz & Stegun 26.5.22 (a normal
/// approximation to the beta quantile) when both shapes are at least 1, and from the
/// leading power-law behaviour of each tail otherwise (as in Numerical Recipes `invbetai`).
fn initial_guess(p: f64, a: f64, b: f64) -> f64 {
    let guess = if a >= 1.0 && b >= 1.0 {
        let pp = if p < 0.5 { p } else { 1.0 - p };
        let t = (-2.0 * pp.ln()).sqrt();
        // Hastings' rational approximation to the upper normal quantile (A&S 26.2.22).
        let mut z = (2.30753 + t * 0.27061) / (1.0 + t * (0.99229 + t * 0.04481)) - t;
        if p < 0.5 {
            z = -z;
        }
        let al = (z * z - 3.0) / 6.0;
        let h = 2.0 / (1.0 / (2.0 * a - 1.0) + 1.0 / (2.0 * b - 1.0));
        let w = z * (al + h).sqrt() / h
            - (1.0 / (2.0 * b - 1.0) - 1.0 / (2.0 * a - 1.0)) * (al + 5.0 / 6.0 - 2.0 / (3.0 * h));
        a / (a + b * (2.0 * w).exp())
    } else {
        let lna = (a / (a + b)).ln();
        let lnb = (b / (a + b)).ln();
        let t = (a * lna).exp() / a;
        let u = (b * lnb).exp() / b;
        let w = t + u;
        if p < t / w { (a * w * p).powf(1.0 / a) } else { 1.0 - (b * w * (1.0 - p)).powf(1.0 / b) }
    };
    // The bracket is open, so keep the start strictly inside (0, 1).
    if guess.is_finite() && guess > 0.0 && guess < 1.0 { guess } else { 0.5 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{num, parse};
    use proptest::prelude::*;

    const REFERENCE: &str = include_str!("../../tests/data/stats_reference.json");

    fn rel_err(got: f64, want: f64) -> f64 {
        if want.abs() > 0.0 { ((got - want) / want).abs() } else { got.abs() }
    }

    #[test]
    fn ln_gamma_known_values() {
        // ln Γ(n) = ln((n-1)!) and Γ(1/2) = sqrt(pi).
        let factorial_20: f64 = (1..20).map(f64::from).product();
        assert!(rel_err(ln_gamma(20.0), factorial_20.ln()) < 1e-15);
        // Absolute accuracy near the zeros at 1 and 2: the shift to x >= 10 costs a few ulps
        // of ln Γ(10) ≈ 12.8.
        assert!(ln_gamma(1.0).abs() < 1e-14);
        assert!(ln_gamma(2.0).abs() < 1e-14);
        assert!(rel_err(ln_gamma(0.5), std::f64::consts::PI.sqrt().ln()) < 1e-14);
        // scipy.special.gammaln(1e-5) and gammaln(12345.678).
        assert!(rel_err(ln_gamma(1e-5), 11.512919692895826) < 1e-14);
        assert!(rel_err(ln_gamma(12345.678), 103959.91990554606) < 1e-14);
        assert!(ln_gamma(0.0).is_nan() && ln_gamma(-1.0).is_nan());
    }

    #[test]
    fn incomplete_beta_matches_scipy_betainc() {
        let data = parse(REFERENCE);
        let cases = data["betainc"].as_array().expect("cases");
        assert!(cases.len() >= 20);
        for case in cases {
            let (a, b, x) = (num(&case["a"]), num(&case["b"]), num(&case["x"]));
            let got = regularized_incomplete_beta(x, a, b);
            // 1e-13 relative against both mpmath (50 digits) and scipy (which agree to
            // ~1e-14 here); the worst case seen is 1.2e-14, at a = 5000, b = 5001, x = 0.5,
            // where the continued fraction needs ~100 terms.
            for key in ["value_exact", "value"] {
                let want = num(&case[key]);
                assert!(rel_err(got, want) < 1e-13, "I_{x}({a}, {b}): got {got:e}, {key} {want:e}");
            }
            let want = num(&case["value_exact"]);
            let complement = regularized_incomplete_beta_complement(x, a, b);
            assert!(
                (complement - (1.0 - want)).abs() <= 1e-13 * (1.0 - want) + 2e-16,
                "complement of I_{x}({a}, {b}): {complement:e}"
            );
        }
    }

    #[test]
    fn inverse_incomplete_beta_matches_scipy_betaincinv() {
        let data = parse(REFERENCE);
        let cases = data["betaincinv"].as_array().expect("cases");
        assert!(cases.len() >= 10);
        for case in cases {
            let (a, b, p) = (num(&case["a"]), num(&case["b"]), num(&case["p"]));
            let got = inverse_regularized_incomplete_beta(p, a, b);
            // 1e-13 relative against mpmath and scipy; worst seen 7e-15.
            for key in ["x_exact", "x"] {
                let want = num(&case[key]);
                assert!(
                    rel_err(got, want) < 1e-13,
                    "I^-1_{p}({a}, {b}): got {got:e}, {key} {want:e}"
                );
            }
        }
    }

    #[test]
    fn edges_and_invalid_inputs() {
        assert_eq!(regularized_incomplete_beta(0.0, 2.0, 3.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(regularized_incomplete_beta(1.0, 2.0, 3.0).to_bits(), 1.0f64.to_bits());
        assert!(regularized_incomplete_beta(0.5, 0.0, 3.0).is_nan());
        assert!(regularized_incomplete_beta(f64::NAN, 1.0, 3.0).is_nan());
        assert_eq!(inverse_regularized_incomplete_beta(0.0, 2.0, 3.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(inverse_regularized_incomplete_beta(1.0, 2.0, 3.0).to_bits(), 1.0f64.to_bits());
        assert!(inverse_regularized_incomplete_beta(0.5, -1.0, 3.0).is_nan());
        assert!(ln_beta(0.0, 1.0).is_nan());
    }

    proptest! {
        #[test]
        fn inverse_round_trips(p in 1e-10_f64..(1.0 - 1e-10), a in 0.2_f64..2000.0, b in 0.2_f64..2000.0) {
            let x = inverse_regularized_incomplete_beta(p, a, b);
            prop_assert!((0.0..=1.0).contains(&x));
            let back = regularized_incomplete_beta(x, a, b);
            // Compare in the smaller tail, with slack for x being rounded to a double:
            // a one-ulp change of x moves the CDF by density * ulp(x).
            let tail = p.min(1.0 - p);
            let ulp_effect = (((a - 1.0) * x.ln() + (b - 1.0) * (-x).ln_1p() - ln_beta(a, b)).exp()
                * x.max(1e-300) * 4.0 * f64::EPSILON).min(1.0);
            prop_assert!((back - p).abs() <= 1e-10 * tail + ulp_effect + 4.0 * f64::EPSILON * p,
                "p={} a={} b={} x={} back={}", p, a, b, x, back);
        }

        #[test]
        fn incomplete_beta_is_monotone(x1 in 0.0_f64..1.0, x2 in 0.0_f64..1.0, a in 0.3_f64..500.0, b in 0.3_f64..500.0) {
            let (lo, hi) = if x1 <= x2 { (x1, x2) } else { (x2, x1) };
            let (f_lo, f_hi) = (regularized_incomplete_beta(lo, a, b), regularized_incomplete_beta(hi, a, b));
            prop_assert!(f_lo <= f_hi + 1e-14, "{} > {}", f_lo, f_hi);
            prop_assert!((0.0..=1.0).contains(&f_lo) && (0.0..=1.0).contains(&f_hi));
        }
    }
}
