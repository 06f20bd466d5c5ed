//! One-line statistical summary of a Monte Carlo metric, including which sample was worst.
//!
//! Owns [`MetricSummary`] and [`summarise`]. Worst-case identification matters as much as the
//! percentiles in robustness analysis: the worst sample's index lets the caller regenerate
//! exactly that parameter set (designs are counter-based) and re-simulate it.

use crate::stats::moments::moments;
use crate::stats::quantile::FiniteSorted;

/// Which end of a metric's range is the bad one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Worst {
    /// Larger is worse (overshoot, tracking error, peak load): the default.
    #[default]
    Max,
    /// Smaller is worse (stability margins, any "reduction" metric).
    Min,
}

/// Statistics of the finite values of one metric over a Monte Carlo run.
///
/// Undefined statistics are NaN: all of them when `count == 0`, `std` when `count < 2`.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricSummary {
    /// Number of finite values summarised.
    pub count: usize,
    /// Number of NaN or infinite values skipped (typically diverged or failed runs, which
    /// deserve separate attention rather than being averaged in).
    pub skipped: usize,
    /// Mean of the finite values.
    pub mean: f64,
    /// Sample standard deviation (ddof = 1).
    pub std: f64,
    /// Smallest finite value.
    pub min: f64,
    /// Largest finite value.
    pub max: f64,
    /// 5th percentile (numpy linear interpolation).
    pub p05: f64,
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Index into the input slice of the worst finite value; the lowest such index when
    /// several tie. `None` when there is no finite value.
    pub worst_index: Option<usize>,
    /// The worst finite value (`max` or `min` per [`Worst`]); NaN when there is none.
    pub worst_value: f64,
}

/// Summarises the finite entries of `values`, treating the `worst` end as the bad one.
///
/// Non-finite entries are skipped (and counted in `skipped`), including for the worst-case
/// search: a diverged run is reported through `skipped`, not as the worst value, because
/// "infinitely bad" hides which finite sample was the worst that actually completed.
/// `worst_index` indexes `values` itself, non-finite entries included, so it is the sample
/// index when `values` is ordered by sample.
pub fn summarise(values: &[f64], worst: Worst) -> MetricSummary {
    let m = moments(values);
    let sorted = FiniteSorted::new(values);
    let worst_index = worst_position(values, worst);
    MetricSummary {
        count: m.count,
        skipped: m.skipped,
        mean: m.mean,
        std: m.std,
        min: m.min,
        max: m.max,
        p05: sorted.quantile(0.05),
        p50: sorted.quantile(0.50),
        p95: sorted.quantile(0.95),
        p99: sorted.quantile(0.99),
        worst_index,
        worst_value: worst_index.map_or(f64::NAN, |i| values[i]),
    }
}

/// Lowest index of the worst finite value.
fn worst_position(values: &[f64], worst: Worst) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, &v) in values.iter().enumerate() {
        if !v.is_finite() {
            continue;
        }
        // Strict comparison keeps the earliest index on ties.
        let better = match (best, worst) {
            (None, _) => true,
            (Some((_, b)), Worst::Max) => v > b,
            (Some((_, b)), Worst::Min) => v < b,
        };
        if better {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{int, num, nums, parse};

    const REFERENCE: &str = include_str!("../../tests/data/stats_reference.json");

    #[test]
    fn matches_numpy_summaries() {
        let data = parse(REFERENCE);
        let cases = data["summaries"].as_array().expect("cases");
        assert!(cases.len() >= 8);
        for case in cases {
            let name = case["name"].as_str().expect("name");
            let values = nums(&case["values"]);
            let s = summarise(&values, Worst::Max);
            for (got, key) in [(s.p05, "p05"), (s.p50, "p50"), (s.p95, "p95"), (s.p99, "p99")] {
                let want = num(&case[key]);
                // Same 1e-14 relative tolerance as the quantile tests (index rounding).
                assert!((got - want).abs() <= 1e-14 * want.abs() + 1e-300, "{name} {key}");
            }
            let argmax = int(&case["argmax"]) as usize;
            assert_eq!(s.worst_index, Some(argmax), "{name} argmax");
            assert_eq!(s.worst_value.to_bits(), values[argmax].to_bits());
            assert_eq!(s.worst_value.to_bits(), s.max.to_bits());
            let low = summarise(&values, Worst::Min);
            let argmin = int(&case["argmin"]) as usize;
            assert_eq!(low.worst_index, Some(argmin), "{name} argmin");
            assert_eq!(low.worst_value.to_bits(), low.min.to_bits());
        }
    }

    #[test]
    fn ties_go_to_lowest_index_and_non_finite_never_wins() {
        let xs = [1.0, f64::INFINITY, 5.0, f64::NAN, 5.0, -2.0, -2.0];
        let hi = summarise(&xs, Worst::Max);
        assert_eq!(hi.worst_index, Some(2));
        assert_eq!((hi.count, hi.skipped), (5, 2));
        let lo = summarise(&xs, Worst::Min);
        assert_eq!(lo.worst_index, Some(5));
        assert_eq!(lo.worst_value.to_bits(), (-2.0f64).to_bits());
    }

    #[test]
    fn empty_and_all_non_finite() {
        for xs in [vec![], vec![f64::NAN, f64::NEG_INFINITY]] {
            let s = summarise(&xs, Worst::default());
            assert_eq!(s.count, 0);
            assert_eq!(s.skipped, xs.len());
            assert_eq!(s.worst_index, None);
            assert!(s.worst_value.is_nan() && s.mean.is_nan() && s.p50.is_nan());
        }
        let one = summarise(&[4.0], Worst::Max);
        assert_eq!(one.p99.to_bits(), 4.0f64.to_bits());
        assert!(one.std.is_nan());
        assert_eq!(one.worst_index, Some(0));
    }

    #[test]
    fn default_worst_is_max() {
        assert_eq!(Worst::default(), Worst::Max);
    }
}
