//! The crate error: one variant per layer, each wrapping that layer's own error enum.
//!
//! Setup problems are errors (exit code 2); per-sample numerical outcomes are data
//! ([`crate::sim::SampleStatus`]) and never appear here.

use crate::control::DesignError;
use crate::model::ModelError;
use crate::report::ReportError;
use crate::sim::SimError;
use crate::study::StudyError;

/// Any setup error squall can report.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The study file is malformed or inconsistent.
    #[error(transparent)]
    Study(#[from] StudyError),
    /// A plant could not be built.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A controller could not be designed.
    #[error(transparent)]
    Design(#[from] DesignError),
    /// The plan could not be simulated on the chosen backend.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Outputs could not be written.
    #[error(transparent)]
    Report(#[from] ReportError),
}
