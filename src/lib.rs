//! squall — Monte Carlo robustness analysis of flight control laws.
//!
//! The modules follow the data flow of the design (study → design → sampling → plan →
//! backend → statistics → report):
//!
//! - [`study`] reads and validates a study file into a [`study::Study`];
//! - [`model`] builds plants (built-in or from model files) for a parameter set;
//! - [`control`] designs control laws on the nominal (internal) model;
//! - [`sampling`] draws the uncertain parameters, reproducibly;
//! - [`sim`] turns all of it into a [`sim::Plan`] and simulates it on a backend;
//! - [`stats`] aggregates per-sample metrics;
//! - [`mod@unit`] holds the unit vocabulary, conversions (deg → rad) and how units are written;
//! - [`report`] renders results to JSON, CSV, Markdown and SVG (as strings and bytes; only
//!   the writer in [`report::write`] touches the file system).
//!
//! The library never prints; the binary's `cli` module is the only edge.

pub mod bench;
pub mod control;
pub mod error;
pub mod linalg;
pub mod model;
pub mod report;
pub mod run;
pub mod sampling;
pub mod sim;
pub mod simd;
pub mod stats;
pub mod study;
pub mod unit;

pub use error::Error;

#[cfg(test)]
mod reference_data;

/// Runs `f` on a one-thread rayon pool (calibration without contention).
pub fn rayon_single<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        Ok(pool) => pool.install(f),
        Err(_) => f(),
    }
}
