//! The SVG figures of a run: nominal time histories (all controllers overlaid, one figure per
//! scenario and signal, limits drawn), worst-case time histories per controller, and
//! histograms of each metric over the Monte Carlo.

use super::markdown::with_unit;
use super::svg::{Histogram, LinePlot, Series, small_multiples};
use crate::run::Results;
use crate::sim::cpu::closed_loop::Trajectory;
use crate::unit;

/// File-name-safe form of a name (`cmd:de` → `cmd_de`).
pub fn slug(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect()
}

/// Limit lines for a signal: study `[metrics.limits]`, else the actuator limits for an input,
/// command or actuator signal.
fn limit_lines(r: &Results, signal: usize) -> Vec<(f64, String)> {
    let name = &r.plan.signals.names[signal];
    let u = r.plan.signals.unit(signal);
    if let Some((lo, hi)) = r.study.limits.get(name) {
        return vec![(*lo, with_unit(*lo, u)), (*hi, with_unit(*hi, u))];
    }
    let act = &r.study.nominal_plant.actuation;
    let base = name.strip_prefix("cmd:").unwrap_or(name);
    let (lo, hi) = match base {
        "actuator_max" | "actuator_min" => (
            act.lower.iter().copied().fold(f64::INFINITY, f64::min),
            act.upper.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        ),
        _ => match act.names.iter().position(|n| n == base) {
            Some(j) => (act.lower[j], act.upper[j]),
            None => return vec![],
        },
    };
    [(lo, "min"), (hi, "max")]
        .into_iter()
        .filter(|(v, _)| v.is_finite())
        .map(|(v, l)| (v, format!("{l} {v:.3}{} (nominal)", unit::suffix(u))))
        .collect()
}

fn history(
    r: &Results,
    title: &str,
    signal: usize,
    runs: &[(&str, &Trajectory)],
    until_s: f64,
) -> String {
    let name = &r.plan.signals.names[signal];
    let y_label = unit::label(name, r.plan.signals.unit(signal));
    let mut plot = LinePlot::new(title, "time [s]", y_label);
    for (i, (label, t)) in runs.iter().enumerate() {
        let n = t.time_s.partition_point(|&x| x <= until_s + 1e-9);
        let mut s = Series::new(*label, t.time_s[..n].to_vec(), t.signals[signal][..n].to_vec());
        if i % 2 == 1 {
            s = s.dashed();
        }
        plot.series.push(s);
    }
    plot.hlines = limit_lines(r, signal);
    plot.render()
}

/// All figures as (relative path, SVG text).
pub fn figures(r: &Results) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (j, sc) in r.study.scenarios.iter().enumerate() {
        for &sig in &r.study.plot {
            let runs: Vec<(&str, &Trajectory)> =
                r.controllers.iter().map(|c| (c.name.as_str(), &c.nominal[j].trajectory)).collect();
            let name = &r.plan.signals.names[sig];
            out.push((
                format!("figures/nominal_{}_{}.svg", slug(&sc.name), slug(name)),
                history(
                    r,
                    &format!("Nominal plant, scenario {}: {name}", sc.name),
                    sig,
                    &runs,
                    r.study.plot_until_s,
                ),
            ));
        }
    }
    for c in &r.controllers {
        if let Some((w, t)) = &c.worst {
            let panels: Vec<String> = r
                .study
                .plot
                .iter()
                .map(|&sig| {
                    history(
                        r,
                        &format!("{}: worst sample {w} by {}", c.name, r.metrics[0].name),
                        sig,
                        &[(c.name.as_str(), t)],
                        // Worst cases can be slow: always the whole window.
                        f64::INFINITY,
                    )
                })
                .collect();
            out.push((format!("figures/worst_{}.svg", slug(&c.name)), small_multiples(&panels, 2)));
        }
    }
    for (mi, m) in r.metrics.iter().enumerate() {
        let mut h = Histogram::new(
            format!("{} over {} samples", m.name, r.plan.samples.len()),
            unit::label(&m.name, &m.unit(&r.plan.signals)),
        );
        for (ci, c) in r.controllers.iter().enumerate() {
            h.groups.push((
                c.name.clone(),
                r.outcomes.runs[ci].iter().map(|o| o.metrics[mi]).collect(),
            ));
        }
        out.push((format!("figures/hist_{}.svg", slug(&m.name)), h.render()));
    }
    out
}
