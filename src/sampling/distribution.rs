//! Marginal distributions of uncertain parameters and their quantile (inverse CDF) maps.
//!
//! Owns [`Distribution`]: what a parameter's uncertainty looks like and how a point of the
//! unit hypercube (from [`crate::sampling::design`]) becomes a parameter value. Designs produce
//! uniforms; mapping them through `quantile` keeps the stratification of Latin hypercube and
//! Sobol designs, which sampling the distributions directly would lose.

use crate::sampling::rng::{normal_cdf, normal_inv_cdf};

/// Largest f64 below 1; uniforms are clamped to `[0, ONE_BELOW]` so 1.0 never reaches a
/// quantile map.
const ONE_BELOW: f64 = 1.0 - f64::EPSILON / 2.0;

/// Smallest probability fed to the normal inverse CDF, 2^-53, so an unclipped normal is
/// effectively limited to about ±8.2 standard deviations (a 1e-16 probability event) instead
/// of returning infinity for u = 0.
const MIN_PROBABILITY: f64 = f64::EPSILON / 2.0;

/// The marginal distribution of one uncertain parameter.
#[derive(Debug, Clone, PartialEq)]
pub enum Distribution {
    /// Uniform on `[lo, hi]`.
    Uniform {
        /// Lower bound (finite).
        lo: f64,
        /// Upper bound (finite, greater than `lo`).
        hi: f64,
    },
    /// Normal with the given mean and standard deviation, optionally truncated.
    ///
    /// With `clip: Some((lo, hi))` (bounds in parameter units, not standard deviations) the
    /// distribution is the *truncated* normal: the normal conditioned on `lo <= x <= hi`, with
    /// its density renormalised over the interval. It is not a normal whose out-of-range draws
    /// are clamped onto the bounds, which would put probability mass on the bounds
    /// themselves. Either bound may be infinite for one-sided truncation.
    Normal {
        /// Mean of the untruncated normal (finite).
        mean: f64,
        /// Standard deviation of the untruncated normal (finite, positive).
        std: f64,
        /// Optional truncation interval `(lo, hi)` with `lo < hi`.
        clip: Option<(f64, f64)>,
    },
    /// Equally likely choice among `values`, in the order given.
    Discrete {
        /// The candidate values (non-empty, finite). Duplicates act as extra weight.
        values: Vec<f64>,
    },
    /// A parameter held at one value.
    Fixed(f64),
}

impl Distribution {
    /// Maps a uniform `u` in [0, 1) to a value of this distribution (its quantile function).
    ///
    /// `u` outside [0, 1) is clamped into it; NaN gives NaN. The map is monotone
    /// non-decreasing in `u` for every variant except `Discrete`, which picks
    /// `values[floor(u * len)]` in the order given (so categorical parameters need no sort
    /// order). Results always lie within [`Distribution::bounds`]:
    ///
    /// * `Uniform`: `lo + u (hi - lo)`.
    /// * `Normal` without `clip`: `mean + std * normal_inv_cdf(max(u, 2^-53))`, finite for
    ///   every input (limited to about ±8.2 std).
    /// * `Normal` with `clip`: the truncated normal's exact quantile, `Φ⁻¹` of `u` rescaled
    ///   to `[Φ(lo), Φ(hi)]` (in standard units), computed in whichever tail keeps the
    ///   probabilities small and accurate. An infinite bound behaves like the unclipped
    ///   normal on that side (finite, about 8.2 std at the extreme). If the interval's probability underflows (bounds
    ///   beyond about 37 std on one side, which [`Distribution::validate`] rejects), the
    ///   asymptotic exponential tail of the truncated normal is used instead.
    /// * `Discrete`, `Fixed`: as above.
    pub fn quantile(&self, u: f64) -> f64 {
        if u.is_nan() {
            return f64::NAN;
        }
        let u = u.clamp(0.0, ONE_BELOW);
        match self {
            Distribution::Uniform { lo, hi } => within(lo + u * (hi - lo), *lo, *hi),
            Distribution::Normal { mean, std, clip: None } => {
                mean + std * normal_inv_cdf(u.max(MIN_PROBABILITY))
            }
            Distribution::Normal { mean, std, clip: Some((lo, hi)) } => {
                let a = (lo - mean) / std;
                let b = (hi - mean) / std;
                within(mean + std * truncated_standard_quantile(u, a, b), *lo, *hi)
            }
            Distribution::Discrete { values } => {
                if values.is_empty() {
                    return f64::NAN;
                }
                // Truncation toward zero is the floor here because u >= 0; the min guards
                // against u * len rounding up to len.
                let index = ((u * values.len() as f64) as usize).min(values.len() - 1);
                values[index]
            }
            Distribution::Fixed(value) => *value,
        }
    }

    /// Smallest and largest value [`Distribution::quantile`] can return.
    ///
    /// An unclipped normal reports `(-inf, inf)` even though its quantile map stays within
    /// about ±8.2 std; an empty `Discrete` reports `(NaN, NaN)`.
    pub fn bounds(&self) -> (f64, f64) {
        match self {
            Distribution::Uniform { lo, hi } => (*lo, *hi),
            Distribution::Normal { clip: Some((lo, hi)), .. } => (*lo, *hi),
            Distribution::Normal { clip: None, .. } => (f64::NEG_INFINITY, f64::INFINITY),
            Distribution::Discrete { values } => {
                if values.is_empty() {
                    return (f64::NAN, f64::NAN);
                }
                values
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
            }
            Distribution::Fixed(value) => (*value, *value),
        }
    }

    /// Checks the parameters: finite values, `lo < hi`, `std > 0`, non-empty `values`, and a
    /// truncation interval with non-negligible probability.
    ///
    /// Truncation bounds may be infinite (one-sided clipping) but not NaN. An interval whose
    /// probability under the untruncated normal underflows to zero (both bounds beyond about
    /// 37 std on the same side) is rejected because it almost certainly means the bounds
    /// were given in the wrong units.
    ///
    /// # Errors
    ///
    /// A message naming the first offending parameter and its value.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            Distribution::Uniform { lo, hi } => {
                if !lo.is_finite() || !hi.is_finite() {
                    return Err(format!("uniform bounds must be finite, got [{lo}, {hi}]"));
                }
                if lo >= hi {
                    return Err(format!("uniform needs lo < hi, got [{lo}, {hi}]"));
                }
                Ok(())
            }
            Distribution::Normal { mean, std, clip } => {
                if !mean.is_finite() {
                    return Err(format!("normal mean must be finite, got {mean}"));
                }
                if !std.is_finite() || *std <= 0.0 {
                    return Err(format!("normal std must be finite and positive, got {std}"));
                }
                if let Some((lo, hi)) = clip {
                    if lo.is_nan() || hi.is_nan() {
                        return Err(format!(
                            "normal clip bounds must not be NaN, got [{lo}, {hi}]"
                        ));
                    }
                    if lo >= hi {
                        return Err(format!("normal clip needs lo < hi, got [{lo}, {hi}]"));
                    }
                    let mass = standard_mass((lo - mean) / std, (hi - mean) / std);
                    if mass.is_nan() || mass <= 0.0 {
                        return Err(format!(
                            "normal clip [{lo}, {hi}] has zero probability under mean {mean}, \
                             std {std}"
                        ));
                    }
                }
                Ok(())
            }
            Distribution::Discrete { values } => {
                if values.is_empty() {
                    return Err("discrete distribution needs at least one value".to_string());
                }
                if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
                    return Err(format!("discrete values must be finite, got {bad}"));
                }
                Ok(())
            }
            Distribution::Fixed(value) => {
                if !value.is_finite() {
                    return Err(format!("fixed value must be finite, got {value}"));
                }
                Ok(())
            }
        }
    }
}

/// `x` limited to `[lo, hi]`. Unlike `f64::clamp` this never panics, because `quantile` may
/// be called on a distribution that was never validated (`lo > hi`, NaN bounds); it then
/// returns some value instead of aborting a whole Monte Carlo run.
fn within(x: f64, lo: f64, hi: f64) -> f64 {
    x.max(lo).min(hi)
}

/// Probability that a standard normal lies in `[a, b]`, each term taken from the tail where
/// it is small so that intervals far from 0 keep their relative accuracy.
fn standard_mass(a: f64, b: f64) -> f64 {
    if b <= 0.0 {
        normal_cdf(b) - normal_cdf(a)
    } else if a >= 0.0 {
        normal_cdf(-a) - normal_cdf(-b)
    } else {
        (0.5 - normal_cdf(a)) + (0.5 - normal_cdf(-b))
    }
}

/// Quantile at `u` in [0, 1) of the standard normal truncated to `[a, b]` (`a < b`).
fn truncated_standard_quantile(u: f64, a: f64, b: f64) -> f64 {
    // With no lower bound, u = 0 would reach Φ⁻¹(0) = -inf; the same 2^-53 floor as the
    // unclipped normal keeps the result finite. (The upper side needs no floor: 1 - u is at
    // least 2^-53 because u <= ONE_BELOW.)
    let u = if a.is_infinite() { u.max(MIN_PROBABILITY) } else { u };
    let below_a = normal_cdf(a);
    let above_b = normal_cdf(-b);
    let mass = standard_mass(a, b);
    if mass.is_nan() || mass < f64::MIN_POSITIVE {
        return exponential_tail_quantile(u, a, b);
    }
    // P(Z <= x) = below_a + u * mass. When that is past 0.5 its complement
    // P(Z > x) = above_b + (1 - u) * mass is the accurate quantity (1 - u is exact there),
    // so the inverse CDF is evaluated in the tail the answer lies in.
    let lower = below_a + u * mass;
    let z = if lower <= 0.5 {
        normal_inv_cdf(lower)
    } else {
        -normal_inv_cdf(above_b + (1.0 - u) * mass)
    };
    within(z, a, b)
}

/// Truncated normal quantile for intervals so deep in one tail that their probability
/// underflows: there the density is proportional to `exp(-a (x - a))` to first order (Mills
/// ratio), so `x - a` is an exponential with rate `|a|` truncated to the interval.
fn exponential_tail_quantile(u: f64, a: f64, b: f64) -> f64 {
    if a >= 0.0 {
        let width = b - a;
        a - (-u * (-(-a * width).exp_m1())).ln_1p() / a
    } else {
        // Mirror image: the mass sits against b, measured downward with 1 - u.
        let width = b - a;
        let rate = -b;
        b + (-(1.0 - u) * (-(-rate * width).exp_m1())).ln_1p() / rate
    }
}

impl std::fmt::Display for Distribution {
    /// Compact notation for reports: `U(0.8, 1.2)`, `N(1, 0.1) clipped to [0.8, 1.2]`,
    /// `one of [1, 2, 3]`, `= 4`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Distribution::Uniform { lo, hi } => write!(f, "U({lo}, {hi})"),
            Distribution::Normal { mean, std, clip: None } => write!(f, "N({mean}, {std})"),
            Distribution::Normal { mean, std, clip: Some((lo, hi)) } => {
                write!(f, "N({mean}, {std}) clipped to [{lo}, {hi}]")
            }
            Distribution::Discrete { values } => {
                let v: Vec<String> = values.iter().map(|x| x.to_string()).collect();
                write!(f, "one of [{}]", v.join(", "))
            }
            Distribution::Fixed(v) => write!(f, "= {v}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{nums, parse};
    use crate::sampling::rng::uniform;
    use proptest::prelude::*;

    const REFERENCE: &str = include_str!("../../tests/data/rng_reference.json");

    #[test]
    fn uniform_quantile_is_affine() {
        let d = Distribution::Uniform { lo: -2.0, hi: 6.0 };
        assert_eq!(d.quantile(0.0).to_bits(), (-2.0f64).to_bits());
        assert_eq!(d.quantile(0.25).to_bits(), 0.0f64.to_bits());
        assert_eq!(d.quantile(0.5).to_bits(), 2.0f64.to_bits());
        assert!(d.quantile(ONE_BELOW) <= 6.0);
        assert!(d.quantile(5.0) <= 6.0);
        assert_eq!(d.quantile(-1.0).to_bits(), (-2.0f64).to_bits());
        assert!(d.quantile(f64::NAN).is_nan());
    }

    #[test]
    fn normal_quantile_is_location_scale() {
        let d = Distribution::Normal { mean: 3.0, std: 2.0, clip: None };
        assert!((d.quantile(0.5) - 3.0).abs() < 1e-15);
        // Φ(1) = 0.8413447460685429 (scipy.special.ndtr(1)).
        assert!((d.quantile(0.8413447460685429) - 5.0).abs() < 1e-13);
        let lo = d.quantile(0.0);
        let hi = d.quantile(ONE_BELOW);
        assert!(lo.is_finite() && hi.is_finite());
        assert!(lo < 3.0 - 2.0 * 8.0 && hi > 3.0 + 2.0 * 8.0);
    }

    #[test]
    fn truncated_quantile_matches_scipy_truncnorm() {
        let data = parse(REFERENCE);
        let rows = data["truncnorm_ppf"].as_array().expect("rows");
        assert!(rows.len() >= 60);
        for row in rows {
            let row = nums(row);
            let (a, b, u, want) = (row[0], row[1], row[2], row[3]);
            // Shift and scale so the test also covers the standardisation.
            let (mean, std) = (10.0, 0.5);
            let d =
                Distribution::Normal { mean, std, clip: Some((mean + std * a, mean + std * b)) };
            let got = (d.quantile(u) - mean) / std;
            if want.is_infinite() {
                // scipy returns -inf at u = 0 with no lower bound; squall floors u at 2^-53.
                assert!(got.is_finite() && got.signum() == want.signum() && got.abs() > 8.0);
                continue;
            }
            // Absolute 1e-12 std covers u = 1 - 1e-9, where u itself is known only to 1e-16
            // and the tail slope amplifies that; relative 1e-12 covers the deep tails.
            let tol = 1e-12 * (1.0 + want.abs());
            assert!((got - want).abs() <= tol, "a={a} b={b} u={u}: got {got}, scipy {want}");
        }
    }

    #[test]
    fn truncated_normal_stays_in_bounds() {
        let cases = [
            (0.0, 1.0, -1.0, 1.0),
            (0.0, 1.0, 2.0, 2.5),
            (0.0, 1.0, -40.0, -39.0),
            (0.0, 1.0, 50.0, f64::INFINITY),
            (5.0, 0.1, 0.0, 5.0),
            (-3.0, 7.0, f64::NEG_INFINITY, -10.0),
        ];
        for (mean, std, lo, hi) in cases {
            let d = Distribution::Normal { mean, std, clip: Some((lo, hi)) };
            for i in 0..2000 {
                let x = d.quantile(uniform(1, 0, i));
                assert!(x >= lo && x <= hi, "{x} outside [{lo}, {hi}]");
            }
            for u in [0.0, 1e-300, 0.5, ONE_BELOW] {
                let x = d.quantile(u);
                assert!(x.is_finite() && x >= lo && x <= hi, "u={u}: {x} outside [{lo}, {hi}]");
            }
        }
    }

    #[test]
    fn deep_tail_truncation_uses_exponential_tail() {
        // Probability of [40, 41] std underflows, so quantile falls back to the Mills-ratio
        // exponential: the median excess is ln(2)/40.
        let d = Distribution::Normal { mean: 0.0, std: 1.0, clip: Some((40.0, 41.0)) };
        let median = d.quantile(0.5);
        assert!((median - (40.0 + std::f64::consts::LN_2 / 40.0)).abs() < 1e-3, "{median}");
        assert!(d.validate().is_err());
        let mirrored = Distribution::Normal { mean: 0.0, std: 1.0, clip: Some((-41.0, -40.0)) };
        assert!((mirrored.quantile(0.5) + median).abs() < 1e-12);
    }

    #[test]
    fn truncated_samples_follow_truncated_cdf() {
        let (mean, std, lo, hi) = (1.0, 2.0, 2.0, 6.0);
        let d = Distribution::Normal { mean, std, clip: Some((lo, hi)) };
        let n = 20_000_u64;
        let mut xs: Vec<f64> = (0..n).map(|i| d.quantile(uniform(8, 4, i))).collect();
        xs.sort_by(f64::total_cmp);
        let (a, b) = ((lo - mean) / std, (hi - mean) / std);
        let (fa, fb) = (normal_cdf(a), normal_cdf(b));
        let nf = n as f64;
        let ks = xs.iter().enumerate().fold(0.0_f64, |acc, (i, &x)| {
            let f = (normal_cdf((x - mean) / std) - fa) / (fb - fa);
            acc.max((i as f64 + 1.0) / nf - f).max(f - i as f64 / nf)
        });
        // KS critical value at the 0.1 % level.
        assert!(ks < 1.95 / nf.sqrt(), "KS {ks}");
    }

    #[test]
    fn discrete_picks_each_value_equally() {
        let d = Distribution::Discrete { values: vec![3.0, -1.0, 7.5] };
        assert_eq!(d.quantile(0.0).to_bits(), 3.0f64.to_bits());
        assert_eq!(d.quantile(0.34).to_bits(), (-1.0f64).to_bits());
        assert_eq!(d.quantile(0.9).to_bits(), 7.5f64.to_bits());
        assert_eq!(d.quantile(ONE_BELOW).to_bits(), 7.5f64.to_bits());
        let mut counts = [0_usize; 3];
        for i in 0..30_000 {
            let x = d.quantile(uniform(3, 9, i));
            let k = [3.0, -1.0, 7.5]
                .iter()
                .position(|v: &f64| v.to_bits() == x.to_bits())
                .expect("one of the values");
            counts[k] += 1;
        }
        // Binomial(30000, 1/3) has sd ~82; 5 sd is ~410.
        for c in counts {
            assert!((c as f64 - 10_000.0).abs() < 410.0, "{counts:?}");
        }
        assert_eq!(d.bounds(), (-1.0, 7.5));
    }

    #[test]
    fn fixed_ignores_u() {
        let d = Distribution::Fixed(4.25);
        assert_eq!(d.quantile(0.0).to_bits(), 4.25f64.to_bits());
        assert_eq!(d.quantile(0.999).to_bits(), 4.25f64.to_bits());
        assert_eq!(d.bounds(), (4.25, 4.25));
    }

    #[test]
    fn invalid_distributions_do_not_panic() {
        let bad = [
            Distribution::Uniform { lo: 2.0, hi: 1.0 },
            Distribution::Normal { mean: 0.0, std: 0.0, clip: Some((1.0, -1.0)) },
            Distribution::Normal { mean: f64::NAN, std: 1.0, clip: Some((f64::NAN, 1.0)) },
            Distribution::Discrete { values: vec![] },
        ];
        for d in &bad {
            for u in [0.0, 0.5, ONE_BELOW] {
                let _ = d.quantile(u);
            }
        }
    }

    #[test]
    fn validate_accepts_good_and_rejects_bad() {
        let good = [
            Distribution::Uniform { lo: 0.0, hi: 1.0 },
            Distribution::Normal { mean: 0.0, std: 1.0, clip: None },
            Distribution::Normal { mean: 0.0, std: 1.0, clip: Some((-2.0, 2.0)) },
            Distribution::Normal { mean: 0.0, std: 1.0, clip: Some((0.0, f64::INFINITY)) },
            Distribution::Normal { mean: 0.0, std: 1.0, clip: Some((30.0, 31.0)) },
            Distribution::Discrete { values: vec![1.0] },
            Distribution::Fixed(-3.0),
        ];
        for d in &good {
            assert!(d.validate().is_ok(), "{d:?}: {:?}", d.validate());
        }
        let bad = [
            Distribution::Uniform { lo: 1.0, hi: 1.0 },
            Distribution::Uniform { lo: 2.0, hi: 1.0 },
            Distribution::Uniform { lo: f64::NEG_INFINITY, hi: 1.0 },
            Distribution::Uniform { lo: 0.0, hi: f64::NAN },
            Distribution::Normal { mean: 0.0, std: 0.0, clip: None },
            Distribution::Normal { mean: 0.0, std: -1.0, clip: None },
            Distribution::Normal { mean: f64::NAN, std: 1.0, clip: None },
            Distribution::Normal { mean: 0.0, std: f64::INFINITY, clip: None },
            Distribution::Normal { mean: 0.0, std: 1.0, clip: Some((1.0, -1.0)) },
            Distribution::Normal { mean: 0.0, std: 1.0, clip: Some((f64::NAN, 1.0)) },
            Distribution::Normal { mean: 0.0, std: 1.0, clip: Some((60.0, 70.0)) },
            Distribution::Discrete { values: vec![] },
            Distribution::Discrete { values: vec![1.0, f64::INFINITY] },
            Distribution::Fixed(f64::NAN),
        ];
        for d in &bad {
            assert!(d.validate().is_err(), "{d:?} should be rejected");
        }
    }

    proptest! {
        #[test]
        fn clipped_normal_in_bounds_and_monotone(
            mean in -100.0_f64..100.0,
            std in 1e-3_f64..50.0,
            a in -10.0_f64..10.0,
            width in 1e-3_f64..10.0,
            u1 in 0.0_f64..1.0,
            u2 in 0.0_f64..1.0,
        ) {
            let lo = mean + std * a;
            let hi = lo + std * width;
            prop_assume!(lo < hi);
            let d = Distribution::Normal { mean, std, clip: Some((lo, hi)) };
            let (ua, ub) = if u1 <= u2 { (u1, u2) } else { (u2, u1) };
            let (xa, xb) = (d.quantile(ua), d.quantile(ub));
            prop_assert!(xa >= lo && xb <= hi);
            // Monotone up to rounding at the boundary between the two tail formulas.
            prop_assert!(xa <= xb + 1e-12 * std, "{} > {}", xa, xb);
        }

        #[test]
        fn uniform_in_bounds(lo in -1e6_f64..1e6, width in 1e-9_f64..1e6, u in 0.0_f64..1.0) {
            let hi = lo + width;
            prop_assume!(lo < hi);
            let x = Distribution::Uniform { lo, hi }.quantile(u);
            prop_assert!(x >= lo && x <= hi);
        }
    }
}
