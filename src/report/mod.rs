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
    /// The output path may not be written (it would destroy data).
    #[error("--out {path} {reason}")]
    Refused {
        /// Path.
        path: String,
        /// Why.
        reason: String,
    },
}

fn pretty(v: serde_json::Value) -> Vec<u8> {
    let mut s = serde_json::to_string_pretty(&v).expect("JSON values always serialise");
    s.push('\n');
    s.into_bytes()
}

/// Every output file of a run but `run.json`: (relative path, bytes).
pub fn render_all(r: &Results) -> Vec<(String, Vec<u8>)> {
    let mut files = vec![
        ("summary.json".to_string(), pretty(json::summary(r))),
        ("design.json".to_string(), pretty(json::design(r))),
        ("samples.csv".to_string(), csv::samples(r).into_bytes()),
        ("report.md".to_string(), markdown::report(r).into_bytes()),
    ];
    for (path, svg) in figures::figures(r) {
        files.push((path, svg.into_bytes()));
    }
    files
}

/// Appends `run.json` (provenance, rendered last so that it can report the peak memory of
/// everything before it) listing every file of the folder: squall replaces only what it wrote.
pub fn add_run_json(
    files: &mut Vec<(String, Vec<u8>)>,
    r: &Results,
    provenance: &json::Provenance,
) {
    let mut names: Vec<String> = files.iter().map(|(n, _)| n.clone()).collect();
    names.push("run.json".into());
    files.push(("run.json".to_string(), pretty(json::run_info(r, provenance, &names))));
}
