//! `report.md`: what a reader wants first — the seed's claims beside squall's numbers,
//! nominal results, Monte Carlo statistics, stability with intervals, QP timing, the
//! parameters that drive the worst case, and links to the figures.

use std::fmt::Write;

use super::figures::slug;
use crate::run::{Results, design_name};
use crate::stats::samples_needed;
use crate::unit;

/// Compact number formatting for tables.
pub fn fmt(v: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.3e}")
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.4}")
    }
}

/// A value with its unit, and in degrees too when it is an angle (or a rate) in radians:
/// `0.6806 rad (39.00°)`, `2000 m`, `0.25` (a fraction).
pub fn with_unit(v: f64, unit: &str) -> String {
    let mut s = format!("{}{}", fmt(v), unit::suffix(unit));
    // Two decimals read well for angles; beyond 10⁴° (the first LQR's 2000 rad elevator
    // command) degrees add nothing.
    if let Some((d, deg)) = unit::degrees(v, unit)
        && d.abs() < 1e4
    {
        let _ = write!(s, " ({d:.2}{deg})");
    }
    s
}

/// A check's threshold in the quantity's unit, with the value as the study stated it when
/// that was another unit: `0.2443 rad (14°)`.
pub fn threshold(c: &crate::study::Check) -> String {
    match &c.stated {
        Some((v, u)) => {
            format!("{}{} ({})", fmt(c.value), unit::suffix(&c.unit), unit::stated(*v, u))
        }
        None => with_unit(c.value, &c.unit),
    }
}

/// "nominal (scenario) `metric` of controller" or "Monte Carlo p95 `metric` of controller".
fn quantity_label(r: &Results, q: &crate::study::Quantity) -> String {
    let metric = q.metric.map_or("p_fail".to_string(), |m| r.metrics[m].name.clone());
    let stat = match q.statistic {
        crate::study::Statistic::Nominal(j) => format!("nominal ({})", r.study.scenarios[j].name),
        other => format!("Monte Carlo {}", other.label()),
    };
    format!("{stat} `{metric}` of {}", r.controllers[q.controller].name)
}

/// Renders `report.md`.
pub fn report(r: &Results) -> String {
    let s = &r.study;
    let mut o = String::new();
    let _ = writeln!(o, "# {}\n", s.name);
    if !s.description.is_empty() {
        let _ = writeln!(o, "{}\n", s.description);
    }
    if let Some(rf) = &s.reference {
        let _ = writeln!(o, "Seed: {rf}\n");
    }
    let _ = writeln!(
        o,
        "Model `{}`; {} samples ({} design, seed {}), {} steps of {} s per run, backend `{}`.\n",
        s.model.name(),
        r.plan.samples.len(),
        design_name(s.design),
        r.seed,
        s.sim.steps,
        s.sim.dt_s,
        r.backend
    );
    if !s.nominal_plant.notes.is_empty() {
        let _ = writeln!(o, "## Model notes\n");
        for n in &s.nominal_plant.notes {
            let _ = writeln!(o, "- {n}");
        }
        o.push('\n');
    }

    if !r.claims.is_empty() {
        let _ = writeln!(o, "## The seed's claims and what squall measured\n");
        let _ = writeln!(
            o,
            "| claim | quantity | squall measured | test | holds |\n|---|---|---|---|---|"
        );
        for c in &r.claims {
            let ch = &c.check;
            let qty = match &ch.denominator {
                Some(d) => {
                    format!("{} ÷ {}", quantity_label(r, &ch.quantity), quantity_label(r, d))
                }
                None => quantity_label(r, &ch.quantity),
            };
            let _ = writeln!(
                o,
                "| {} | {qty} | {} | {} {} | {} |",
                ch.text,
                with_unit(c.measured, &ch.unit),
                ch.op.symbol(),
                threshold(ch),
                if c.holds { "yes" } else { "**no**" }
            );
        }
        o.push('\n');
    }
    if !r.criteria.is_empty() {
        let _ = writeln!(o, "## Criteria\n");
        for c in &r.criteria {
            let _ = writeln!(
                o,
                "- {} — measured {} (needs {} {}): {}",
                c.check.text,
                with_unit(c.measured, &c.check.unit),
                c.check.op.symbol(),
                threshold(&c.check),
                if c.holds { "pass" } else { "**FAIL**" }
            );
        }
        o.push('\n');
    }

    let _ = writeln!(o, "## Nominal runs\n");
    for (j, sc) in s.scenarios.iter().enumerate() {
        let _ = writeln!(o, "Scenario `{}`:\n", sc.name);
        let mut head = "| controller | status | ρ |".to_string();
        let mut rule = "|---|---|---|".to_string();
        for m in &r.metrics {
            let _ = write!(head, " {} |", unit::label(&m.name, &m.unit(&r.plan.signals)));
            rule.push_str("---|");
        }
        let _ = writeln!(o, "{head}\n{rule}");
        for c in &r.controllers {
            let run = &c.nominal[j];
            let _ = write!(
                o,
                "| {} | {} | {} |",
                c.name,
                run.outcome.status.as_str(),
                fmt(run.outcome.spectral_radius)
            );
            for v in &run.outcome.metrics {
                let _ = write!(o, " {} |", fmt(*v));
            }
            o.push('\n');
        }
        o.push('\n');
        for &sig in &s.plot {
            let _ = writeln!(
                o,
                "![{}](figures/nominal_{}_{}.svg)",
                r.plan.signals.names[sig],
                slug(&sc.name),
                slug(&r.plan.signals.names[sig])
            );
        }
        o.push('\n');
    }

    let _ = writeln!(o, "## Monte Carlo ({} samples)\n", r.plan.samples.len());
    if !s.uncertain.is_empty() {
        let _ = writeln!(
            o,
            "Uncertain parameters:\n\n| parameter | distribution | values | acts on |\n|---|---|---|---|"
        );
        for u in &s.uncertain {
            let dist = match &u.grid {
                Some(g) => format!(
                    "grid of {} from {} to {}",
                    g.len(),
                    g.first().copied().unwrap_or(f64::NAN),
                    g.last().copied().unwrap_or(f64::NAN)
                ),
                None => u.distribution.to_string(),
            };
            let acts = match u.acts_on {
                crate::study::ActsOn::Plant => "plant (controllers keep the nominal model)",
                crate::study::ActsOn::Both => "plant and internal model (redesigned per sample)",
            };
            let scale = if u.relative { "× nominal" } else { "absolute" };
            // The parameter's meaning and unit, as the model documents it.
            let doc = match u.target {
                crate::study::UncertainTarget::Param(p) => s.model.parameters()[p].doc.clone(),
                crate::study::UncertainTarget::GustGradient => "gust gradient H, m".into(),
            };
            let _ = writeln!(o, "| {} ({doc}) | {dist} | {scale} | {acts} |", u.name);
        }
        o.push('\n');
    }
    for (mi, m) in r.metrics.iter().enumerate() {
        let m_unit = m.unit(&r.plan.signals);
        let _ = writeln!(o, "### `{}`{}\n", m.name, unit::label("", &m_unit));
        let _ = writeln!(
            o,
            "| controller | mean | std | p05 | p50 | p95 | p99 | max | worst sample | strongest driver (Spearman) |\n|---|---|---|---|---|---|---|---|---|---|"
        );
        for c in &r.controllers {
            let mr = &c.metrics[mi];
            let sm = &mr.summary;
            let driver = mr
                .spearman
                .iter()
                .filter_map(|(n, v)| v.map(|v| (n, v)))
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .map_or("—".into(), |(n, v)| format!("{n} ({v:+.2})"));
            let worst = sm.worst_index.map_or("—".into(), |w| {
                let params: Vec<String> =
                    mr.worst_params.iter().map(|(n, v)| format!("{n}={}", fmt(*v))).collect();
                let value = format!("{}{}", fmt(sm.worst_value), unit::suffix(&m_unit));
                format!("#{w} = {value} ({})", params.join(", "))
            });
            let _ = writeln!(
                o,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                c.name,
                fmt(sm.mean),
                fmt(sm.std),
                fmt(sm.p05),
                fmt(sm.p50),
                fmt(sm.p95),
                fmt(sm.p99),
                fmt(sm.max),
                worst,
                driver
            );
        }
        let _ = writeln!(o, "\n![histogram](figures/hist_{}.svg)\n", slug(&m.name));
    }

    let _ = writeln!(o, "## Stability\n");
    let _ = writeln!(
        o,
        "Linear loops without an active limiter are judged exactly by the spectral radius ρ of the loop over one controller period (stable iff ρ < 1). Loops where a limiter acted, and QP laws, are judged by simulation: *diverged* (non-finite or |x|∞ > {}), *settled* (every state within {}% of its excursion of its final value over the last {}% of the window), else *not settled*. Failures = unstable + diverged.\n",
        fmt(s.sim.divergence_bound),
        s.sim.settle_tolerance * 100.0,
        s.sim.settle_window * 100.0
    );
    let _ = writeln!(
        o,
        "| controller | samples | failures | p_fail | 95% CI (Clopper–Pearson) | statuses | ρ range |\n|---|---|---|---|---|---|---|"
    );
    for c in &r.controllers {
        let st = &c.stability;
        let statuses: Vec<String> =
            st.by_status.iter().map(|(s, n)| format!("{} {n}", s.as_str())).collect();
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | [{}, {}] | {} | {} – {} |",
            c.name,
            st.samples,
            st.unstable,
            fmt(st.p_fail),
            fmt(st.ci95.0),
            fmt(st.ci95.1),
            statuses.join(", "),
            fmt(st.rho_range.0),
            fmt(st.rho_range.1)
        );
    }
    let _ = writeln!(
        o,
        "\nTo claim P_fail < 1e-3 at 95% confidence takes {} failure-free samples.\n",
        samples_needed(1e-3, 0.95)
    );

    let qps: Vec<_> = r.controllers.iter().filter_map(|c| c.qp.as_ref().map(|q| (c, q))).collect();
    if !qps.is_empty() {
        let _ = writeln!(o, "## QP solves (Clarabel, solver reused per worker)\n");
        let _ = writeln!(
            o,
            "| controller | variables | constraints | solves | median µs | p99 µs | max µs | mean iterations | failures |\n|---|---|---|---|---|---|---|---|---|"
        );
        for (c, q) in qps {
            let _ = writeln!(
                o,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                c.name,
                q.size.0,
                q.size.1,
                q.solves,
                fmt(q.median_us),
                fmt(q.p99_us),
                fmt(q.max_us),
                fmt(q.mean_iterations),
                q.failures
            );
        }
        o.push('\n');
    }
    let worst: Vec<_> = r.controllers.iter().filter(|c| c.worst.is_some()).collect();
    if !worst.is_empty() {
        let _ = writeln!(o, "## Worst cases (by `{}`)\n", r.metrics[0].name);
        for c in worst {
            let _ = writeln!(o, "![{}](figures/worst_{}.svg)", c.name, slug(&c.name));
        }
        o.push('\n');
    }
    let _ = writeln!(
        o,
        "Timings: {}.",
        r.timings.iter().map(|(n, t)| format!("{n} {t:.2} s")).collect::<Vec<_>>().join(", ")
    );
    o
}
