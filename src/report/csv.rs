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
