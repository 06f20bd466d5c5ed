//! Reports: render [`crate::run::Results`] to JSON, CSV, Markdown and SVG, and write them
//! atomically into an output folder ([`mod@write`], the only file-system code of the library).

pub mod csv;
pub mod figures;
pub mod json;
pub mod markdown;
pub mod svg;
pub mod write;

use crate::run::Results;

/// Errors writing outputs.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file system operation failed.
    #[error("{path}: {message}")]
    Io {
        /// Path.
        path: String,
        /// OS message.
        message: String,
    },
}

/// Every output file of a run: (relative path, bytes).
pub fn render_all(r: &Results, provenance: &json::Provenance) -> Vec<(String, Vec<u8>)> {
    let pretty = |v: serde_json::Value| {
        let mut s = serde_json::to_string_pretty(&v).expect("JSON values always serialise");
        s.push('\n');
        s.into_bytes()
    };
    let mut files = vec![
        ("summary.json".to_string(), pretty(json::summary(r))),
        ("design.json".to_string(), pretty(json::design(r))),
        ("run.json".to_string(), pretty(json::run_info(r, provenance))),
        ("samples.csv".to_string(), csv::samples(r).into_bytes()),
        ("report.md".to_string(), markdown::report(r).into_bytes()),
    ];
    for (path, svg) in figures::figures(r) {
        files.push((path, svg.into_bytes()));
    }
    files
}
