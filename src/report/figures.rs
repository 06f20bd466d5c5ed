//! The SVG figures of a run: nominal time histories (all controllers overlaid, one figure per
//! scenario and signal, limits drawn), worst-case time histories per controller (the worst
//! failing sample and the worst by each metric), and histograms of each metric over the
//! Monte Carlo.

use super::markdown::with_unit;
use super::svg::{HeatMap, Histogram, LinePlot, Series, small_multiples};
use crate::run::{ControllerResult, Results, WorstBy, WorstCase};
use crate::sim::{MetricKind, Trajectory};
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

fn history(r: &Results, title: &str, signal: usize, runs: &[(&str, &Trajectory)]) -> String {
    let name = &r.plan.signals.names[signal];
    let y_label = unit::label(name, r.plan.signals.unit(signal));
    let mut plot = LinePlot::new(title, "time [s]", y_label);
    for (i, (label, t)) in runs.iter().enumerate() {
        let mut s = Series::new(*label, t.time_s[signal].clone(), t.signals[signal].clone());
        // Every other series dashed, and the pattern flips each time the palette's colours
        // come round again, so series i and i + PALETTE_LEN never look the same.
        if (i + i / crate::report::svg::PALETTE_LEN) % 2 == 1 {
            s = s.dashed();
        }
        plot.series.push(s);
    }
    plot.hlines = limit_lines(r, signal);
    plot.render()
}

/// File name of a worst-case figure (without folder).
pub fn worst_file(r: &Results, c: &ControllerResult, w: &WorstCase) -> String {
    let what = match w.by {
        WorstBy::Failure(_) => "failure".to_string(),
        WorstBy::Metric(mi) => slug(&r.metrics[mi].name),
    };
    format!("worst_{}_{what}.svg", slug(&c.name))
}

/// Title of a worst-case figure of controller `ci`: which sample and why.
pub fn worst_title(r: &Results, ci: usize, w: &WorstCase) -> String {
    let c = &r.controllers[ci];
    let o = &r.outcomes.runs[ci][w.sample];
    match w.by {
        WorstBy::Failure(s) => {
            format!(
                "{}: worst failing sample {} ({}, ρ = {:.4})",
                c.name,
                w.sample,
                s.as_str(),
                o.spectral_radius
            )
        }
        WorstBy::Metric(mi) => format!(
            "{}: worst sample {} by {} = {}",
            c.name,
            w.sample,
            r.metrics[mi].name,
            super::markdown::with_unit(o.metrics[mi], &r.metrics[mi].unit(&r.plan.signals))
        ),
    }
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
                history(r, &format!("Nominal plant, scenario {}: {name}", sc.name), sig, &runs),
            ));
        }
    }
    for (ci, c) in r.controllers.iter().enumerate() {
        for w in &c.worst {
            let title = worst_title(r, ci, w);
            let panels: Vec<String> = r
                .study
                .plot
                .iter()
                .map(|&sig| history(r, &title, sig, &[(c.name.as_str(), &w.trajectory)]))
                .collect();
            out.push((format!("figures/{}", worst_file(r, c, w)), small_multiples(&panels, 2)));
        }
    }
    let (runs, per_draw) = (r.plan.samples(), r.study.runs_per_draw());
    let over = if per_draw > 1 {
        format!("{runs} runs ({} samples)", runs / per_draw)
    } else {
        format!("{runs} samples")
    };
    for (mi, m) in r.metrics.iter().enumerate() {
        let mut h = Histogram::new(
            format!("{} over {over}", m.name),
            unit::label(&m.name, &m.unit(&r.plan.signals)),
        );
        // A reduction versus the open loop is 0 for the open loop itself: no bar for it.
        let reduction = matches!(m.kind, MetricKind::ReductionPeak | MetricKind::ReductionRms);
        for (ci, c) in r.controllers.iter().enumerate() {
            if reduction && c.kind == "open_loop" {
                continue;
            }
            h.groups.push((
                c.name.clone(),
                r.outcomes.runs[ci].iter().map(|o| o.metrics[mi]).collect(),
            ));
        }
        out.push((format!("figures/hist_{}.svg", slug(&m.name)), h.render()));
    }
    out
}

/// The envelope figures: per controller a heat map of ρ over two axes with the ρ = 1
/// boundary, or for one axis a line plot of ρ with every controller and the line ρ = 1.
pub fn envelope_figures(e: &crate::run::envelope::EnvelopeResult) -> Vec<(String, String)> {
    let label = |name: &str| name.to_string();
    match e.axes.as_slice() {
        [(x, xs)] => {
            let mut plot = LinePlot::new(
                format!("Stability envelope over {x}"),
                label(x),
                "spectral radius ρ per controller period",
            );
            for (name, rho) in e.controllers.iter().zip(&e.rho) {
                plot.series.push(Series::new(name.clone(), xs.clone(), rho.clone()));
            }
            plot.hlines = vec![(1.0, "ρ = 1".into())];
            vec![("figures/envelope.svg".into(), plot.render())]
        }
        [(x, xs), (y, ys)] => e
            .controllers
            .iter()
            .zip(&e.rho)
            .map(|(name, rho)| {
                let map = HeatMap {
                    title: format!("{name}: spectral radius ρ (blue < 1 ≤ red)"),
                    x_label: label(x),
                    y_label: label(y),
                    x: xs.clone(),
                    y: ys.clone(),
                    values: rho.clone(),
                    level: 1.0,
                    level_label: "ρ = 1".into(),
                };
                (format!("figures/envelope_{}.svg", slug(name)), map.render())
            })
            .collect(),
        _ => Vec::new(),
    }
}
