//! TEMPORARY sampling placeholder (replaced by the real module before commit).
#![allow(missing_docs)]
#[derive(Debug, Clone, PartialEq)]
pub enum Distribution {
    Uniform { lo: f64, hi: f64 },
    Normal { mean: f64, std: f64, clip: Option<(f64, f64)> },
    Discrete { values: Vec<f64> },
    Fixed(f64),
}
impl Distribution {
    pub fn quantile(&self, u: f64) -> f64 {
        match self {
            Distribution::Uniform { lo, hi } => lo + (hi - lo) * u,
            Distribution::Normal { mean, std, .. } => mean + std * (u - 0.5),
            Distribution::Discrete { values } => {
                values[((u * values.len() as f64) as usize).min(values.len() - 1)]
            }
            Distribution::Fixed(v) => *v,
        }
    }
    pub fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Design {
    Random,
    LatinHypercube,
    Sobol,
}
pub fn unit_sample(_d: Design, seed: u64, dims: usize, _count: usize, index: usize) -> Vec<f64> {
    (0..dims)
        .map(|j| {
            let mut z = seed ^ ((j as u64) << 32) ^ (index as u64).wrapping_mul(0x9E3779B97F4A7C15);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}
pub fn linspace(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n).map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64).collect()
}
