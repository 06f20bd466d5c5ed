//! Sampling: how uncertain parameters are drawn for a Monte Carlo robustness study.
//!
//! The pipeline is `design` → `distribution`: a [`Design`] places sample `i` at a point of the
//! unit hypercube ([`unit_sample`]), and each parameter's [`Distribution::quantile`] maps its
//! coordinate to a physical value. All randomness comes from the counter-based generator in
//! [`rng`] (Philox-4x32-10 keyed by the seed, with stream and index in its counter), so every
//! value is a pure function of `(seed, parameter, sample index)` and runs are reproducible
//! regardless of thread count, evaluation order or backend.
//!
//! * [`rng`]: counter-based uniforms and normals (f64 reference and the f32 device path),
//!   normal CDF and inverse CDF.
//! * [`distribution`]: uniform, (truncated) normal, discrete and fixed marginals.
//! * [`design`]: random, Latin hypercube and scrambled Sobol designs; grids and linspace.

pub mod design;
pub mod distribution;
pub mod rng;
mod sobol_directions;

pub use design::{
    Design, LHS_PERMUTATION_STREAM_BASE, LatinHypercube, SOBOL_MAX_POINTS,
    SOBOL_SCRAMBLE_STREAM_BASE, SobolSequence, UnitSampler, grid, linspace, unit_sample,
};
pub use distribution::Distribution;
pub use rng::{normal, normal_cdf, normal_inv_cdf, normal_pair, uniform};
pub use sobol_directions::SOBOL_MAX_DIMS;
