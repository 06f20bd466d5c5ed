//! Mean, standard deviation, minimum and maximum of a metric, skipping non-finite values.
//!
//! Owns the moment computations. Both passes are sequential loops over the input order, so
//! results are bit-for-bit reproducible; accuracy comes from the algorithms, not from
//! reordering:
//!
//! * the mean is a Neumaier-compensated sum divided by the count;
//! * the variance uses the corrected two-pass formula (Chan, Golub & LeVeque 1983),
//!   `(Σd² - (Σd)²/n) / (n - 1)` with `d = x - mean` scaled by `max |d|`, which neither
//!   cancels catastrophically for data with a large offset (the naive `Σx² - n mean²`
//!   does) nor overflows for values near `f64::MAX`.
//!
//! The standard deviation is the *sample* one, with `n - 1` in the denominator (numpy's
//! `ddof=1`), because Monte Carlo outputs are samples of an unknown population.

/// Summary moments of the finite values of a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Moments {
    /// Number of finite values used.
    pub count: usize,
    /// Number of NaN or infinite values skipped.
    pub skipped: usize,
    /// Arithmetic mean; NaN when `count == 0`.
    pub mean: f64,
    /// Sample standard deviation (ddof = 1); NaN when `count < 2`.
    pub std: f64,
    /// Smallest finite value; NaN when `count == 0`.
    pub min: f64,
    /// Largest finite value; NaN when `count == 0`.
    pub max: f64,
}

/// All of [`Moments`] in two passes over `values`.
pub fn moments(values: &[f64]) -> Moments {
    let count = values.iter().filter(|v| v.is_finite()).count();
    let skipped = values.len() - count;
    let mean = finite_mean(values, count);
    let std = finite_std(values, count, mean);
    Moments { count, skipped, mean, std, min: min(values), max: max(values) }
}

/// Mean of the finite values (NaN if there are none).
pub fn mean(values: &[f64]) -> f64 {
    let count = values.iter().filter(|v| v.is_finite()).count();
    finite_mean(values, count)
}

/// Sample standard deviation (ddof = 1) of the finite values (NaN if fewer than two).
pub fn std(values: &[f64]) -> f64 {
    let count = values.iter().filter(|v| v.is_finite()).count();
    finite_std(values, count, finite_mean(values, count))
}

/// Smallest finite value (NaN if there are none). Of values that compare equal (`-0.0` and
/// `0.0`) the first one wins.
pub fn min(values: &[f64]) -> f64 {
    extreme(values, |candidate, best| candidate < best)
}

/// Largest finite value (NaN if there are none). Of values that compare equal the first one
/// wins.
pub fn max(values: &[f64]) -> f64 {
    extreme(values, |candidate, best| candidate > best)
}

/// First finite value that no later finite value `beats`.
fn extreme(values: &[f64], beats: impl Fn(f64, f64) -> bool) -> f64 {
    values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(None, |best: Option<f64>, v| match best {
            Some(b) if !beats(v, b) => Some(b),
            _ => Some(v),
        })
        .unwrap_or(f64::NAN)
}

/// Neumaier (improved Kahan) summation of the finite values, in input order.
fn compensated_sum(values: impl Iterator<Item = f64>) -> f64 {
    let mut sum = 0.0_f64;
    let mut compensation = 0.0_f64;
    for v in values {
        let t = sum + v;
        // Recover the low-order bits lost in `t` from whichever operand was smaller.
        compensation += if sum.abs() >= v.abs() { (sum - t) + v } else { (v - t) + sum };
        sum = t;
    }
    sum + compensation
}

fn finite_mean(values: &[f64], count: usize) -> f64 {
    if count == 0 {
        return f64::NAN;
    }
    let n = count as f64;
    let sum = compensated_sum(values.iter().copied().filter(|v| v.is_finite()));
    if sum.is_finite() {
        sum / n
    } else {
        // The sum overflowed (values near f64::MAX); dividing first cannot.
        compensated_sum(values.iter().copied().filter(|v| v.is_finite()).map(|v| v / n))
    }
}

fn finite_std(values: &[f64], count: usize, mean: f64) -> f64 {
    if count < 2 {
        return f64::NAN;
    }
    let deviations = || values.iter().copied().filter(|v| v.is_finite()).map(|v| v - mean);
    let scale = deviations().fold(0.0_f64, |m, d| m.max(d.abs()));
    if scale == 0.0 {
        return 0.0;
    }
    if !scale.is_finite() {
        // Deviations overflow only when values span more than f64::MAX; the spread is then
        // genuinely beyond representation.
        return f64::INFINITY;
    }
    let n = count as f64;
    let (sum_sq, sum) = deviations().fold((0.0, 0.0), |(sq, s), d| {
        let d = d / scale;
        (sq + d * d, s + d)
    });
    // The (Σd)²/n term corrects the rounding error of the mean to first order.
    let variance = ((sum_sq - sum * sum / n) / (n - 1.0)).max(0.0);
    scale * variance.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{int, num, nums, parse};

    const REFERENCE: &str = include_str!("../../tests/data/stats_reference.json");

    fn close(got: f64, want: f64, rel: f64) -> bool {
        (got - want).abs() <= rel * want.abs() + 1e-300
    }

    #[test]
    fn matches_numpy_moments() {
        let data = parse(REFERENCE);
        let cases = data["moments"].as_array().expect("cases");
        assert!(cases.len() >= 10);
        for case in cases {
            let name = case["name"].as_str().expect("name");
            let values = nums(&case["values"]);
            let m = moments(&values);
            assert_eq!(m.count as u64, int(&case["count"]), "{name}");
            assert_eq!(m.skipped as u64, int(&case["skipped"]), "{name}");
            if m.count == 0 {
                assert!(m.mean.is_nan() && m.std.is_nan() && m.min.is_nan() && m.max.is_nan());
                continue;
            }
            // numpy sums pairwise, squall with compensation: both are accurate to a few ulps,
            // so 1e-14 relative covers the difference. min/max must agree exactly.
            assert!(close(m.mean, num(&case["mean"]), 1e-14), "{name} mean {}", m.mean);
            assert_eq!(m.min.to_bits(), num(&case["min"]).to_bits(), "{name} min");
            assert_eq!(m.max.to_bits(), num(&case["max"]).to_bits(), "{name} max");
            if m.count >= 2 {
                // The offset_1e9 case (spread 1e-3 around 1e9) leaves only ~7 significant
                // digits in each deviation, so its std is held to 1e-6 relative; a naive
                // one-pass formula gets it wrong entirely.
                let rel = if name == "offset_1e9" { 1e-6 } else { 1e-12 };
                assert!(close(m.std, num(&case["std"]), rel), "{name} std {}", m.std);
            } else {
                assert!(m.std.is_nan(), "{name}: std of one value is undefined");
            }
        }
    }

    #[test]
    fn free_functions_agree_with_moments() {
        let xs = [3.0, f64::NAN, -1.5, 8.25, f64::INFINITY, 0.0];
        let m = moments(&xs);
        assert_eq!(mean(&xs).to_bits(), m.mean.to_bits());
        assert_eq!(std(&xs).to_bits(), m.std.to_bits());
        assert_eq!(min(&xs).to_bits(), (-1.5f64).to_bits());
        assert_eq!(max(&xs).to_bits(), 8.25f64.to_bits());
        assert_eq!((m.count, m.skipped), (4, 2));
    }

    #[test]
    fn extreme_values_do_not_overflow() {
        let big = f64::MAX / 2.0;
        let xs = [big, big, big, -big];
        let m = moments(&xs);
        assert!(m.mean.is_finite());
        assert!(close(m.mean, big / 2.0, 1e-15));
        // deviations 0.5b, 0.5b, 0.5b, -1.5b: Σd² = 3b², var = b², std = b.
        assert!(close(m.std, big, 1e-15), "{}", m.std);
        assert_eq!(std(&[1.0, 1.0, 1.0]).to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn first_of_equal_extremes_wins() {
        assert_eq!(min(&[0.0, -0.0]).to_bits(), 0.0f64.to_bits());
        assert_eq!(min(&[-0.0, 0.0]).to_bits(), (-0.0f64).to_bits());
        assert!(min(&[]).is_nan());
    }
}
