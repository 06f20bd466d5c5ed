//! Rank correlation between a parameter and a metric, the basic sensitivity measure of a
//! Monte Carlo study.
//!
//! Owns [`spearman`] and its building blocks [`average_ranks`] and [`pearson`]. Spearman's
//! rank correlation is used rather than Pearson's because control-law metrics respond to
//! parameters monotonically but rarely linearly, and ranks are insensitive to the outliers
//! that near-unstable samples produce.

/// Spearman rank correlation of the pairs `(x[i], y[i])`.
///
/// Pairs in which either value is NaN or infinite are dropped first. Tied values get the
/// average of the ranks they span (scipy's `rankdata(method="average")`), and the result
/// is the Pearson correlation of the ranks, as `scipy.stats.spearmanr` computes it.
///
/// Returns `None` when `x` and `y` differ in length, when fewer than 3 pairs remain, or
/// when either side's ranks have zero variance (all values tied), where the correlation is
/// undefined.
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() {
        return None;
    }
    let (fx, fy): (Vec<f64>, Vec<f64>) = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(&a, &b)| (a, b))
        .unzip();
    if fx.len() < 3 {
        return None;
    }
    pearson(&average_ranks(&fx), &average_ranks(&fy))
}

/// 1-based ranks of `values`, ties sharing the average of their ranks.
///
/// NaN entries (which [`spearman`] never passes) would be ranked last. `-0.0` and `0.0` are
/// treated as the tie they are numerically. The sort is stable on the original index, so
/// the result is deterministic.
pub fn average_ranks(values: &[f64]) -> Vec<f64> {
    // Adding 0.0 turns -0.0 into +0.0, so total_cmp groups them as one tie.
    let keys: Vec<f64> = values.iter().map(|v| v + 0.0).collect();
    let mut order: Vec<usize> = (0..keys.len()).collect();
    order.sort_by(|&i, &j| keys[i].total_cmp(&keys[j]).then(i.cmp(&j)));
    let mut ranks = vec![0.0; keys.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && keys[order[end]].total_cmp(&keys[order[start]]).is_eq() {
            end += 1;
        }
        // Positions start..end hold ranks start+1..=end; their mean is (start + 1 + end) / 2.
        let rank = (start + 1 + end) as f64 / 2.0;
        for &i in &order[start..end] {
            ranks[i] = rank;
        }
        start = end;
    }
    ranks
}

/// Pearson correlation of the pairs `(x[i], y[i])` after dropping pairs with a non-finite
/// value; `None` for mismatched lengths, fewer than 2 pairs, or zero variance on either
/// side. The result is clamped to [-1, 1] against rounding.
pub fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() {
        return None;
    }
    let pairs: Vec<(f64, f64)> = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(&a, &b)| (a, b))
        .collect();
    if pairs.len() < 2 {
        return None;
    }
    let n = pairs.len() as f64;
    let mean_x = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let mean_y = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    // Two-pass (centred) sums avoid the cancellation of the one-pass formula.
    let (sxx, syy, sxy) = pairs.iter().fold((0.0, 0.0, 0.0), |(sxx, syy, sxy), &(a, b)| {
        let (dx, dy) = (a - mean_x, b - mean_y);
        (sxx + dx * dx, syy + dy * dy, sxy + dx * dy)
    });
    if sxx <= 0.0 || syy <= 0.0 {
        return None;
    }
    Some((sxy / (sxx.sqrt() * syy.sqrt())).clamp(-1.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{num, nums, parse};
    use proptest::prelude::*;

    const REFERENCE: &str = include_str!("../../tests/data/stats_reference.json");

    #[test]
    fn matches_scipy_spearmanr() {
        let data = parse(REFERENCE);
        let cases = data["spearman"].as_array().expect("cases");
        assert!(cases.len() >= 6);
        for case in cases {
            let name = case["name"].as_str().expect("name");
            let (x, y) = (nums(&case["x"]), nums(&case["y"]));
            let want = num(&case["rho"]);
            let got = spearman(&x, &y).expect("defined");
            // Ranks are exact half-integers, so only the final Pearson arithmetic rounds;
            // 1e-14 absolute covers the two implementations' different summation orders.
            assert!((got - want).abs() <= 1e-14, "{name}: got {got}, scipy {want}");
        }
    }

    #[test]
    fn average_ranks_with_ties() {
        // scipy.stats.rankdata([3, 1, 4, 1, 5, 9, 2, 6, 5]).
        let ranks = average_ranks(&[3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0, 5.0]);
        assert_eq!(ranks, vec![4.0, 1.5, 5.0, 1.5, 6.5, 9.0, 3.0, 8.0, 6.5]);
        assert_eq!(average_ranks(&[-0.0, 0.0, 1.0]), vec![1.5, 1.5, 3.0]);
        assert!(average_ranks(&[]).is_empty());
    }

    #[test]
    fn undefined_cases_give_none() {
        assert_eq!(spearman(&[1.0, 2.0], &[1.0, 2.0]), None);
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[1.0, 2.0]), None);
        assert_eq!(spearman(&[1.0, 1.0, 1.0, 1.0], &[1.0, 2.0, 3.0, 4.0]), None);
        // Four pairs, but dropping non-finite ones leaves two.
        assert_eq!(spearman(&[1.0, f64::NAN, 3.0, 4.0], &[1.0, 2.0, f64::INFINITY, 4.0]), None);
        assert_eq!(pearson(&[1.0], &[2.0]), None);
    }

    #[test]
    fn monotone_relation_is_perfect() {
        let x: Vec<f64> = (0..20).map(f64::from).collect();
        let y: Vec<f64> = x.iter().map(|v| (v * 0.3).exp()).collect();
        let rho = spearman(&x, &y).expect("defined");
        assert!((rho - 1.0).abs() < 1e-15);
        let neg: Vec<f64> = y.iter().map(|v| -v).collect();
        assert!((spearman(&x, &neg).expect("defined") + 1.0).abs() < 1e-15);
    }

    proptest! {
        #[test]
        fn bounded_symmetric_and_rank_invariant(
            pairs in prop::collection::vec((-100.0_f64..100.0, -100.0_f64..100.0), 3..40)
        ) {
            let (x, y): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
            if let Some(rho) = spearman(&x, &y) {
                prop_assert!((-1.0..=1.0).contains(&rho));
                let swapped = spearman(&y, &x).expect("defined both ways");
                prop_assert!((rho - swapped).abs() < 1e-14);
                // A strictly increasing transform of x keeps every rank.
                let cubed: Vec<f64> = x.iter().map(|v| v * v * v + 2.0 * v).collect();
                let again = spearman(&cubed, &y).expect("defined");
                prop_assert!((rho - again).abs() < 1e-14);
            }
        }
    }
}
