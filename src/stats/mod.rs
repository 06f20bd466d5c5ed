//! TEMPORARY stats placeholder (replaced by the real module before commit).
#![allow(missing_docs)]
#[derive(Debug, Clone, Copy)]
pub enum Worst {
    Max,
    Min,
}
#[derive(Debug, Clone, PartialEq)]
pub struct MetricSummary {
    pub count: usize,
    pub skipped: usize,
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub p05: f64,
    pub p50: f64,
    pub p95: f64,
    pub p99: f64,
    pub worst_index: Option<usize>,
    pub worst_value: f64,
}
pub fn summarise(values: &[f64], worst: Worst) -> MetricSummary {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let q = |p: f64| if n == 0 { f64::NAN } else { v[((n - 1) as f64 * p) as usize] };
    let mean = v.iter().sum::<f64>() / n as f64;
    let wi = values.iter().enumerate().filter(|(_, x)| x.is_finite()).fold(
        None,
        |b: Option<(usize, f64)>, (i, &x)| match (b, worst) {
            (None, _) => Some((i, x)),
            (Some((_, bv)), Worst::Max) if x > bv => Some((i, x)),
            (Some((_, bv)), Worst::Min) if x < bv => Some((i, x)),
            _ => b,
        },
    );
    MetricSummary {
        count: n,
        skipped: values.len() - n,
        mean,
        std: 0.0,
        min: q(0.0),
        max: q(1.0),
        p05: q(0.05),
        p50: q(0.5),
        p95: q(0.95),
        p99: q(0.99),
        worst_index: wi.map(|w| w.0),
        worst_value: wi.map_or(f64::NAN, |w| w.1),
    }
}
pub fn clopper_pearson(failures: u64, n: u64, _c: f64) -> (f64, f64) {
    (0.0, failures as f64 / n as f64)
}
pub fn samples_needed(p: f64, confidence: f64) -> u64 {
    ((1.0 - confidence).ln() / (1.0 - p).ln()).ceil() as u64
}
pub fn spearman(_x: &[f64], _y: &[f64]) -> Option<f64> {
    None
}
