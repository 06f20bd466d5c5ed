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
    if let Some(e) = &r.envelope {
        files.push(("envelope.csv".to_string(), csv::envelope(e).into_bytes()));
        for (path, svg) in figures::envelope_figures(e) {
            files.push((path, svg.into_bytes()));
        }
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

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::{figures, json, markdown};
    use crate::run::{self, Quiet, RunOptions};

    /// minimal.toml (4 samples) with a claim stated in degrees.
    fn minimal_results() -> run::Results {
        let text = format!(
            "{}\n[[claim]]\ntext = \"alpha below stall\"\ncontroller = \"mpc\"\n\
             metric = \"peak:alpha\"\nop = \"<\"\nvalue = 14\nunit = \"deg\"\n",
            include_str!("../../studies/minimal.toml")
        );
        let study =
            crate::study::parse("minimal.toml", &text, &crate::study::no_files).expect("study");
        run::run(Arc::new(study), &RunOptions { samples: Some(4), ..RunOptions::default() }, &Quiet)
            .expect("run")
    }

    #[test]
    fn units_appear_in_tables_axes_claims_and_json() {
        let r = minimal_results();
        let md = markdown::report(&r);
        for header in [
            "| overshoot:h [m] |",
            " settling_time:h [s] |",
            " peak:alpha [rad] |",
            " peak:cmd:de [rad] |",
            "### `peak:alpha` [rad]",
            "### `settling_time:h` [s]",
        ] {
            assert!(md.contains(header), "report.md lacks `{header}`:\n{md}");
        }
        // The claim's threshold in rad and as stated; the measured angle in rad and degrees.
        let claim = md.lines().find(|l| l.starts_with("| alpha below stall |")).expect("claim");
        assert!(claim.contains("< 0.2443 rad (14°)"), "{claim}");
        assert!(claim.contains(" rad (") && claim.contains("°) |"), "{claim}");
        let criterion = md.lines().find(|l| l.contains("MPC keeps")).expect("criterion");
        assert!(criterion.contains("(needs ≤ 0.5000 rad (28.65°))"), "{criterion}");

        let figs = figures::figures(&r);
        let fig = |path: &str| &figs.iter().find(|(p, _)| p == path).expect(path).1;
        let h = fig("figures/nominal_altitude_step_h.svg");
        assert!(h.contains(">time [s]<") && h.contains(">h [m]<"), "axis labels of h");
        assert!(fig("figures/nominal_altitude_step_cmd_de.svg").contains(">cmd:de [rad]<"));
        assert!(fig("figures/hist_peak_alpha.svg").contains(">peak:alpha [rad]<"));

        let s = json::summary(&r);
        assert_eq!(s["signals"]["alpha"]["unit"], "rad");
        assert_eq!(s["signals"]["cmd:limit_excess"]["unit"], "rad");
        assert_eq!(s["controllers"][0]["metrics"]["settling_time:h"]["unit"], "s");
        assert_eq!(s["controllers"][0]["metrics"]["overshoot:h"]["unit"], "m");
        let c = &s["claims"][0];
        assert_eq!(c["unit"], "rad");
        assert_eq!(c["stated"]["unit"], "deg");
        assert!((c["value"].as_f64().expect("value") - 14f64.to_radians()).abs() < 1e-15);
        let d = json::design(&r);
        assert_eq!(d["plant"]["units"]["states"][4], "m");
        assert_eq!(d["plant"]["units"]["inputs"][0], "rad");
        assert_eq!(d["plant"]["units"]["outputs"][5], "rad");
    }
}
