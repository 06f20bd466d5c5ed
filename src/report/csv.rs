//! `samples.csv`: one row per sample and controller — parameters, status, metrics. Numbers
//! use Rust's shortest round-trip formatting, so the file is byte-identical for identical
//! results (no timings in it).

use std::fmt::Write;

use crate::run::Results;

fn cell(v: f64) -> String {
    if v.is_nan() { "NaN".into() } else { format!("{v}") }
}

/// Renders `samples.csv`.
pub fn samples(r: &Results) -> String {
    let mut out = String::new();
    let mut header = vec!["sample".to_string(), "scenario".into()];
    header.extend(r.param_names.iter().cloned());
    header.extend([
        "controller".into(),
        "status".into(),
        "verdict_reason".into(),
        "verdict_signal".into(),
        "tail_ratio".into(),
        "tail_cycles".into(),
        "stopped_s".into(),
        "spectral_radius".into(),
        "qp_failures".into(),
    ]);
    header.extend(r.metrics.iter().map(|m| m.name.clone()));
    out.push_str(&header.join(","));
    out.push('\n');
    for i in 0..r.plan.samples() {
        for (ci, c) in r.controllers.iter().enumerate() {
            let o = &r.outcomes.runs[ci][i];
            let _ = write!(out, "{i},{}", r.scenario_of(i));
            for v in &r.sample_params[i] {
                let _ = write!(out, ",{}", cell(*v));
            }
            let ev = &o.evidence;
            let _ = write!(
                out,
                ",{},{},{},{},{},{},{},{},{}",
                c.name,
                o.status.as_str(),
                ev.reason.as_str(),
                ev.signal.map_or("", |i| r.tracked[i].as_str()),
                cell(ev.ratio),
                cell(ev.cycles),
                ev.stopped_s.map_or(String::new(), cell),
                cell(o.spectral_radius),
                o.qp.failures
            );
            for v in &o.metrics {
                let _ = write!(out, ",{}", cell(*v));
            }
            out.push('\n');
        }
    }
    out
}

/// Renders `envelope.csv`: one row per grid cell and controller — the axis values, ρ and
/// whether the linear loop is stable (ρ < 1).
pub fn envelope(e: &crate::run::envelope::EnvelopeResult) -> String {
    let mut out = String::new();
    let mut header: Vec<String> = e.axes.iter().map(|a| a.0.clone()).collect();
    header.extend(["controller".into(), "spectral_radius".into(), "stable".into()]);
    out.push_str(&header.join(","));
    out.push('\n');
    let cells = e.rho.first().map_or(0, Vec::len);
    for (ci, name) in e.controllers.iter().enumerate() {
        for cell_i in 0..cells {
            for v in e.cell_values(cell_i) {
                let _ = write!(out, "{},", cell(v));
            }
            let rho = e.rho[ci][cell_i];
            let _ = writeln!(out, "{name},{},{}", cell(rho), rho < 1.0);
        }
    }
    out
}
