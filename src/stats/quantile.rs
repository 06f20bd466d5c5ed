//! Empirical quantiles of Monte Carlo metrics, and the non-finite filtering every statistic
//! shares.
//!
//! Owns the quantile definition (linear interpolation between order statistics, numpy's
//! default `method="linear"`, Hyndman & Fan type 7) and [`FiniteSorted`], the sorted finite
//! subset of a metric's values together with how many non-finite values were dropped. A
//! diverged simulation typically reports NaN or infinity; statistics skip those values and
//! report the count so callers can flag the runs instead of silently averaging them in.

/// Quantile `p` of already-sorted, finite values, numpy's default linear interpolation.
///
/// With `n` values, `h = (n - 1) p`, and the result interpolates between `sorted[floor(h)]`
/// and the next value. `p = 0` and `p = 1` give the minimum and maximum exactly. Returns NaN
/// if `sorted` is empty or `p` is NaN or outside [0, 1].
///
/// `sorted` must be in non-decreasing order and finite (as [`FiniteSorted::values`] is);
/// debug builds check the order.
pub fn quantile_sorted(sorted: &[f64], p: f64) -> f64 {
    debug_assert!(sorted.windows(2).all(|w| w[0] <= w[1]), "quantile_sorted needs sorted input");
    let n = sorted.len();
    if n == 0 || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    let h = (n - 1) as f64 * p;
    // h is in [0, n - 1], so truncation is the floor and the index is in range.
    let below = (h as usize).min(n - 1);
    if below == n - 1 {
        return sorted[n - 1];
    }
    lerp(sorted[below], sorted[below + 1], h - below as f64)
}

/// Linear interpolation as numpy's `_lerp` does it: from the nearer end, so `t = 1` returns
/// `b` exactly and the result is monotone in `t`.
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    let diff = b - a;
    if t >= 0.5 { b - diff * (1.0 - t) } else { a + diff * t }
}

/// Number of values that are NaN or infinite.
pub fn count_non_finite(values: &[f64]) -> usize {
    values.iter().filter(|v| !v.is_finite()).count()
}

/// The finite values of a sample, sorted ascending, and how many non-finite ones were
/// dropped.
///
/// Sorting uses `f64::total_cmp`, so the order is fully deterministic (including `-0.0`
/// before `0.0`, which compare equal and so never change a quantile).
#[derive(Debug, Clone, PartialEq)]
pub struct FiniteSorted {
    values: Vec<f64>,
    skipped: usize,
}

impl FiniteSorted {
    /// Filters and sorts `values`.
    pub fn new(values: &[f64]) -> Self {
        let mut finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        finite.sort_by(f64::total_cmp);
        let skipped = values.len() - finite.len();
        FiniteSorted { values: finite, skipped }
    }

    /// The finite values in ascending order.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// How many input values were NaN or infinite.
    pub fn skipped(&self) -> usize {
        self.skipped
    }

    /// Number of finite values.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether no finite value remains.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Quantile `p` of the finite values ([`quantile_sorted`]); NaN if there are none.
    pub fn quantile(&self, p: f64) -> f64 {
        quantile_sorted(&self.values, p)
    }
}

/// Quantile `p` of the finite entries of unsorted `values`, and the number of non-finite
/// entries skipped. For several quantiles of one sample, build a [`FiniteSorted`] once.
pub fn quantile(values: &[f64], p: f64) -> (f64, usize) {
    let sorted = FiniteSorted::new(values);
    (sorted.quantile(p), sorted.skipped())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{nums, parse};
    use proptest::prelude::*;

    const REFERENCE: &str = include_str!("../../tests/data/stats_reference.json");

    #[test]
    fn matches_numpy_quantile() {
        let data = parse(REFERENCE);
        let cases = data["quantiles"].as_array().expect("cases");
        assert!(cases.len() >= 8);
        for case in cases {
            let name = case["name"].as_str().expect("name");
            let values = nums(&case["values"]);
            let sorted = FiniteSorted::new(&values);
            assert_eq!(sorted.skipped(), count_non_finite(&values));
            for (p, want) in nums(&case["ps"]).into_iter().zip(nums(&case["quantiles"])) {
                let got = sorted.quantile(p);
                // numpy forms the index as n p + (1 - p) - 1 rather than (n - 1) p, which can
                // differ in the last bit; 1e-14 relative (plus 1e-300 absolute for zeros)
                // absorbs that.
                let tol = 1e-14 * want.abs() + 1e-300;
                assert!((got - want).abs() <= tol, "{name} p={p}: got {got}, numpy {want}");
            }
        }
    }

    #[test]
    fn endpoints_and_invalid_p() {
        let xs = [1.0, 2.0, 4.0, 8.0];
        assert_eq!(quantile_sorted(&xs, 0.0).to_bits(), 1.0f64.to_bits());
        assert_eq!(quantile_sorted(&xs, 1.0).to_bits(), 8.0f64.to_bits());
        assert_eq!(quantile_sorted(&xs, 0.5).to_bits(), 3.0f64.to_bits());
        assert!(quantile_sorted(&xs, -0.1).is_nan());
        assert!(quantile_sorted(&xs, 1.1).is_nan());
        assert!(quantile_sorted(&xs, f64::NAN).is_nan());
        assert!(quantile_sorted(&[], 0.5).is_nan());
        assert_eq!(quantile_sorted(&[7.0], 0.3).to_bits(), 7.0f64.to_bits());
    }

    #[test]
    fn skips_non_finite_and_counts_them() {
        let xs = [f64::NAN, 3.0, f64::INFINITY, 1.0, f64::NEG_INFINITY, 2.0];
        let (median, skipped) = quantile(&xs, 0.5);
        assert_eq!(skipped, 3);
        assert_eq!(median.to_bits(), 2.0f64.to_bits());
        let none = FiniteSorted::new(&[f64::NAN, f64::NAN]);
        assert!(none.is_empty());
        assert_eq!(none.skipped(), 2);
        assert!(none.quantile(0.5).is_nan());
    }

    proptest! {
        #[test]
        fn monotone_in_p_and_bounded(
            mut xs in prop::collection::vec(-1e6_f64..1e6, 1..60),
            p1 in 0.0_f64..=1.0,
            p2 in 0.0_f64..=1.0,
        ) {
            xs.sort_by(f64::total_cmp);
            let (lo, hi) = if p1 <= p2 { (p1, p2) } else { (p2, p1) };
            let (q_lo, q_hi) = (quantile_sorted(&xs, lo), quantile_sorted(&xs, hi));
            prop_assert!(q_lo <= q_hi);
            prop_assert!(q_lo >= xs[0] && q_hi <= xs[xs.len() - 1]);
        }
    }
}
