//! `report.md`: what a reader wants first — the seed's claims beside squall's numbers,
//! nominal results, Monte Carlo statistics, stability with intervals, QP timing, the
//! parameters that drive the worst case, and links to the figures.

use std::fmt::Write;

use super::figures::slug;
use crate::run::{Results, design_name};
use crate::stats::moments::moments;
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
    let Some(mi) = q.metric else {
        return format!("Monte Carlo `p_fail` of {}", r.controllers[q.controller].name);
    };
    let metric = &r.metrics[mi].name;
    let stat = match q.statistic {
        crate::study::Statistic::Nominal(j) => format!("nominal ({})", r.study.scenarios[j].name),
        other => format!("Monte Carlo {}", other.label()),
    };
    format!("{stat} `{metric}` of {}", r.controllers[q.controller].name)
}

/// A fraction as a percentage without trailing zeros (0.1 → "10").
fn pct(v: f64) -> String {
    format!("{}", (v * 100.0 * 1e9).round() / 1e9)
}

/// The verdict rule in words, with the study's knobs.
fn verdict_rule(r: &Results) -> String {
    let v = &r.study.sim.verdict;
    let bound = if v.divergence_bound.is_finite() {
        format!(", or |x|∞ > {}", fmt(v.divergence_bound))
    } else {
        String::new()
    };
    format!(
        "Linear loops (affine law, no limiter ever active) are judged exactly by the spectral radius ρ of the loop over one controller period: *stable* iff ρ < 1, else *unstable*. \
         Every other loop (a limiter acted, or a QP law; ρ is then that of the unconstrained law, limiters ignored) is judged by simulation, on every state and every commanded actuator. \
         *diverged*: a non-finite state, a state error beyond {} × the problem's scale once the excitation is over (the largest initial offset, reference or state error up to {}% of the window after the excitation){bound}; or, over the last two segments of {}% of the window each, a signal whose range grows by more than {}% (or that keeps moving at a steady rate without oscillating) while its error from its reference does not shrink. \
         *settled*: every signal's range over the last segment within {}% of its range over the run. \
         *converging*: not settled, but every unsettled signal's range shrinks by more than {}% from the second-to-last segment to the last, or its error from its reference does (converging but not settled: a performance finding). \
         *limit_cycle*: a signal with sustained amplitude (range within ±{}%) crossing the middle band of its range at least {} times in the last segment ({} full cycles). \
         *bounded*: turbulence never lets a loop settle; only the divergence tests apply. \
         *solver_failed*: a QP solve returned no solution (the previous command was held). \
         The worst signal decides; samples.csv gives it with its range ratio and cycles.",
        v.divergence_factor,
        pct(v.settle_window),
        pct(v.settle_window),
        pct(v.decay_tolerance),
        pct(v.settle_tolerance),
        pct(v.decay_tolerance),
        pct(v.decay_tolerance),
        2 * v.oscillation_cycles,
        v.oscillation_cycles,
    )
}

/// Metric `mi` per value of each grid parameter (the random draws crossed with a grid: every
/// draw runs in every cell): per controller the mean over the runs at that value, and their
/// range.
fn by_grid_cell(o: &mut String, r: &Results, mi: usize, m_unit: &str) {
    for (pi, u) in r.study.uncertain.iter().enumerate() {
        if u.grid.is_none() {
            continue;
        }
        // The parameter's values in grid order (the order of their first run).
        let mut values: Vec<f64> = Vec::new();
        for p in &r.sample_params {
            if !values.iter().any(|v| v.to_bits() == p[pi].to_bits()) {
                values.push(p[pi]);
            }
        }
        let names: Vec<&str> = r.controllers.iter().map(|c| c.name.as_str()).collect();
        let _ = writeln!(
            o,
            "By `{}` (per controller: the mean over the runs at that value, [min, max]{}):\n\n| {} | {} |\n|---|{}",
            u.name,
            if m_unit.is_empty() { String::new() } else { format!("; {m_unit}") },
            u.name,
            names.join(" | "),
            "---|".repeat(names.len())
        );
        for v in values {
            let cells: Vec<String> = (0..r.controllers.len())
                .map(|ci| {
                    let x: Vec<f64> = r.outcomes.runs[ci]
                        .iter()
                        .zip(&r.sample_params)
                        .filter(|(_, p)| p[pi].to_bits() == v.to_bits())
                        .map(|(o, _)| o.metrics[mi])
                        .collect();
                    let m = moments(&x);
                    if m.count == 0 {
                        return "—".into();
                    }
                    format!("{} [{}, {}]", fmt(m.mean), fmt(m.min), fmt(m.max))
                })
                .collect();
            let _ = writeln!(o, "| {} | {} |", fmt(v), cells.join(" | "));
        }
        o.push('\n');
    }
}

fn stability_section(o: &mut String, r: &Results) {
    let _ = writeln!(o, "## Stability and failures\n");
    let _ = writeln!(o, "{}\n", verdict_rule(r));
    let set: Vec<&str> = r.study.failures.iter().map(|s| s.as_str()).collect();
    let _ = writeln!(
        o,
        "Failures counted in p_fail: **{}** ({}).\n",
        set.join(", "),
        if r.study.failures_custom {
            "chosen by the study's `[verdict] failures`; the default is unstable, diverged, limit_cycle, solver_failed"
        } else {
            "the default"
        }
    );
    let per_draw = r.study.runs_per_draw();
    if per_draw > 1 {
        let _ = writeln!(
            o,
            "Each of the {} draws (samples) is run {per_draw} times (every grid cell and Monte Carlo scenario: {} runs). The runs of a draw share its random values, so they are not independent trials: a draw fails when any of its runs fails, and `p_fail` and the intervals count draws.\n",
            r.plan.samples() / per_draw,
            r.plan.samples()
        );
    }
    let _ = writeln!(
        o,
        "| controller | samples | failures | p_fail | 95% CI (Clopper–Pearson) | ρ range |\n|---|---|---|---|---|---|"
    );
    for c in &r.controllers {
        let st = &c.stability;
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | [{}, {}] | {} – {} |",
            c.name,
            st.samples,
            st.failures,
            fmt(st.p_fail),
            fmt(st.ci95.0),
            fmt(st.ci95.1),
            fmt(st.rho_range.0),
            fmt(st.rho_range.1)
        );
    }
    let _ = writeln!(
        o,
        "\nBy status (runs in it; samples with at least one run in it, with its 95% interval):\n\n| controller | status | runs | fraction of runs | samples | 95% CI | failure |\n|---|---|---|---|---|---|---|"
    );
    for c in &r.controllers {
        for sc in &c.stability.by_status {
            let _ = writeln!(
                o,
                "| {} | {} | {} | {} | {} | [{}, {}] | {} |",
                c.name,
                sc.status.as_str(),
                sc.count,
                fmt(sc.fraction),
                sc.draws,
                fmt(sc.ci95.0),
                fmt(sc.ci95.1),
                if sc.failure { "**yes**" } else { "no" }
            );
        }
    }
    let _ = writeln!(
        o,
        "\nTo claim P_fail < 1e-3 at 95% confidence takes {} failure-free samples.\n",
        samples_needed(1e-3, 0.95)
    );
}

/// The seed's tables (`[[published]]`), one per table title: a row per published controller,
/// a column per metric, each cell "squall (seed)" from the controller's nominal run.
fn published_section(o: &mut String, r: &Results) {
    let rows = &r.study.published;
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        o,
        "## Beside the seed's tables\n\nEach cell: squall's value (the nominal run, or the Monte Carlo sample at the row's parameters), then the seed's published value in brackets.\n"
    );
    let mut tables: Vec<&str> = Vec::new();
    for p in rows {
        if !tables.contains(&p.table.as_str()) {
            tables.push(&p.table);
        }
    }
    for t in tables {
        let in_table: Vec<_> = rows.iter().filter(|p| p.table == t).collect();
        let mut cols: Vec<usize> =
            in_table.iter().flat_map(|p| p.values.iter().map(|v| v.0)).collect();
        cols.sort_unstable();
        cols.dedup();
        let _ = writeln!(o, "{t}:\n");
        let mut head = "| controller |".to_string();
        let mut rule = "|---|".to_string();
        for &mi in &cols {
            let m = &r.metrics[mi];
            let _ = write!(head, " {} |", unit::label(&m.name, &m.unit(&r.plan.signals)));
            rule.push_str("---|");
        }
        let _ = writeln!(o, "{head}\n{rule}");
        for p in in_table {
            let ours = r.published_ours(p);
            let label = if p.label == p.controller {
                format!("`{}`", p.controller)
            } else {
                format!("{} (`{}`)", p.label, p.controller)
            };
            let _ = write!(o, "| {label} |");
            for &mi in &cols {
                match p.values.iter().position(|v| v.0 == mi) {
                    Some(j) => {
                        let _ = write!(o, " {} ({}) |", fmt(ours[j]), p.values[j].1);
                    }
                    None => o.push_str(" |"),
                }
            }
            o.push('\n');
        }
        o.push('\n');
    }
}

fn worst_section(o: &mut String, r: &Results) {
    if r.controllers.iter().all(|c| c.worst.is_empty()) {
        return;
    }
    let s = &r.study;
    let until = if s.worst_whole_window { s.sim.steps as f64 * s.sim.dt_s } else { s.plot_until_s };
    let _ = writeln!(
        o,
        "## Worst cases\n\nPer controller: the worst failing sample (most severe failure mode, then largest ρ), then the worst sample by each metric, re-run with its time histories. Figures end at {} s{}.\n",
        fmt(until),
        if s.worst_whole_window {
            " (the whole window)"
        } else {
            " (`[metrics] worst_whole_window = true` shows the whole window)"
        }
    );
    let _ = writeln!(
        o,
        "| controller | shown for | sample | status | verdict | ρ | figure |\n|---|---|---|---|---|---|---|"
    );
    let mut failing = Vec::new();
    for (ci, c) in r.controllers.iter().enumerate() {
        for w in &c.worst {
            let run = &r.outcomes.runs[ci][w.sample];
            let ev = &run.evidence;
            let verdict = match ev.signal {
                Some(i) => format!(
                    "{} {} (range ratio {}, {} cycles in the last segment)",
                    r.tracked[i].clone(),
                    ev.reason.as_str(),
                    fmt(ev.ratio),
                    fmt(ev.cycles)
                ),
                None => ev.reason.as_str().to_string(),
            };
            let shown = match w.by {
                crate::run::WorstBy::Failure(st) => format!("**failure: {}**", st.as_str()),
                crate::run::WorstBy::Metric(mi) => format!(
                    "`{}` = {}",
                    r.metrics[mi].name,
                    with_unit(run.metrics[mi], &r.metrics[mi].unit(&r.plan.signals))
                ),
            };
            let file = super::figures::worst_file(r, c, w);
            let _ = writeln!(
                o,
                "| {} | {shown} | #{} | {} | {verdict} | {} | [svg](figures/{file}) |",
                c.name,
                w.sample,
                run.status.as_str(),
                fmt(run.spectral_radius)
            );
            if matches!(w.by, crate::run::WorstBy::Failure(_)) {
                failing.push((super::figures::worst_title(r, ci, w), file));
            }
        }
    }
    o.push('\n');
    for (title, file) in failing {
        let _ = writeln!(o, "{title}:\n\n![{title}](figures/{file})\n");
    }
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
    let per_draw = s.runs_per_draw();
    let draws = r.plan.samples() / per_draw;
    let noun = if draws == 1 { "sample" } else { "samples" };
    let runs = match per_draw {
        1 => format!("{draws} {noun}"),
        _ => format!("{draws} {noun} × {per_draw} runs each = {} runs", r.plan.samples()),
    };
    let _ = writeln!(
        o,
        "Model `{}`; {runs} ({} design, seed {}), {} steps of {} s per run, backend `{}`.\n",
        s.model.name(),
        design_name(s.design),
        r.seed,
        s.sim.steps,
        s.sim.dt_s,
        r.backend
    );
    // Controllers the chosen backend could not run, and where they ran instead.
    for (c, route) in r.routes.iter().enumerate().filter(|(_, rt)| rt.backend != r.backend) {
        let why = route.unsupported.as_deref().unwrap_or("");
        let _ = writeln!(o, "- `{}` ran on `{}`: {why}", r.plan.controllers[c].name, route.backend);
    }
    // QP laws on the GPU: the steps the device handed to the CPU's solvers.
    for (c, route) in r.routes.iter().enumerate() {
        if let Some(n) = route.handed_off {
            let name = &r.plan.controllers[c].name;
            let _ = writeln!(
                o,
                "- `{name}` (QP law) ran on `{}`: {n} controller steps handed to the CPU (its \
                 warm start, then Clarabel: the QP table counts each), the others served on the \
                 device by the unconstrained law or the partition",
                route.backend
            );
        }
    }
    if r.routes.iter().any(|rt| rt.backend != r.backend || rt.handed_off.is_some()) {
        let _ = writeln!(o);
    }
    // Controllers designed on another internal model than the study's.
    for (name, over) in &s.design_overrides {
        let _ = writeln!(
            o,
            "- `{name}` is designed on the internal model at {}",
            s.override_text(over)
        );
    }
    if !s.design_overrides.is_empty() {
        let _ = writeln!(o);
    }
    if !s.nominal_plant.notes.is_empty() {
        let _ = writeln!(o, "## Model notes\n");
        for n in &s.nominal_plant.notes {
            let _ = writeln!(o, "- {n}");
        }
        o.push('\n');
    }

    published_section(&mut o, r);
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

    let _ = writeln!(o, "## Monte Carlo ({runs})\n");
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
                if params.is_empty() {
                    format!("#{w} = {value}")
                } else {
                    format!("#{w} = {value} ({})", params.join(", "))
                }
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
        if draws > 1 {
            by_grid_cell(&mut o, r, mi, &m_unit);
        }
    }

    stability_section(&mut o, r);

    let qps: Vec<_> = r.controllers.iter().filter_map(|c| c.qp.as_ref().map(|q| (c, q))).collect();
    if !qps.is_empty() {
        let _ = writeln!(o, "## QP solves (Clarabel, solver reused per worker)\n");
        let _ = writeln!(
            o,
            "Each controller step first tries the unconstrained minimiser (region 0), then, for a \
             controller with an explicit partition, its other regions in order of visits (or those \
             of its search tree's leaf, the same region), then the sample's last certified active set \
             (warm start: corrected and certified by the polish's active-set steps); Clarabel is \
             called only when none holds, and its answer is polished on its active set (a \
             fallback applies the interior-point answer). A call that stops without a solution is \
             retried once on a solver set up for that step's data. Times are per Clarabel call, \
             polish, retry and a failed warm start before it included; a warm step's own median \
             is given beside its share.\n"
        );
        let _ = writeln!(
            o,
            "| controller | variables | constraints | partition | steps | region 0 | other regions | warm start | Clarabel calls | Clarabel fraction | median µs | p99 µs | max µs | mean iterations | retries | failures | polish fallbacks |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for (c, q) in qps {
            let frac = |n: u64| fmt(q.share(n));
            let partition = match &c.design.explicit {
                None => "online".to_string(),
                Some(x) => format!(
                    "{} ({} regions)",
                    match x.kind {
                        crate::control::explicit::PartitionKind::Visited => "visited",
                        crate::control::explicit::PartitionKind::Enumerated => "enumerated",
                    },
                    x.table.regions()
                ),
            };
            let _ = writeln!(
                o,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                c.name,
                q.size.0,
                q.size.1,
                partition,
                q.steps,
                frac(q.unconstrained),
                frac(q.explicit),
                if q.warm == 0 {
                    frac(q.warm)
                } else {
                    format!("{} (median {:.1} µs)", frac(q.warm), q.warm_us.0)
                },
                q.solves,
                fmt(q.clarabel_fraction()),
                fmt(q.median_us),
                fmt(q.p99_us),
                fmt(q.max_us),
                fmt(q.mean_iterations),
                q.retries,
                q.failures,
                q.polish_fallbacks
            );
        }
        o.push('\n');
        for c in r.controllers.iter() {
            let Some(x) = &c.design.explicit else { continue };
            let kind = match x.kind {
                crate::control::explicit::PartitionKind::Visited => "visited (hybrid)",
                crate::control::explicit::PartitionKind::Enumerated => "enumerated (explicit)",
            };
            let _ = write!(
                o,
                "- `{}`: {kind} partition, {} regions, {} half-spaces, {} bytes, built in {} s \
                 (pilot: {} controller steps)",
                c.name,
                x.table.regions(),
                x.table.rows(),
                x.table.storage_bytes(),
                fmt(x.build_s),
                x.pilot_steps
            );
            if let Some(t) = &x.table.tree {
                let _ = write!(
                    o,
                    "; point location by a search tree of depth {} ({} leaves, {} region entries)",
                    t.depth,
                    t.leaves(),
                    t.entries()
                );
            }
            if let Some(cov) = &x.coverage {
                let _ = write!(
                    o,
                    "; Θ covered at {} of {} feasible points ({}), largest |explicit − online| \
                     move {}",
                    cov.located,
                    cov.feasible,
                    fmt(cov.fraction()),
                    fmt(cov.max_error)
                );
            }
            let _ = writeln!(o, ". A θ in no region is solved by Clarabel.");
        }
        o.push('\n');
    }
    worst_section(&mut o, r);
    if let Some(e) = &r.envelope {
        envelope_section(&mut o, e);
    }
    let _ = writeln!(
        o,
        "Timings: {}.",
        r.timings.iter().map(|(n, t)| format!("{n} {t:.2} s")).collect::<Vec<_>>().join(", ")
    );
    o
}

/// The stability envelope: the grid, per controller the stable share of the cells and the ρ
/// range, the figures, and the boundary found by bisection.
fn envelope_section(o: &mut String, e: &crate::run::envelope::EnvelopeResult) {
    let _ = writeln!(o, "## Stability envelope\n");
    let grid: Vec<String> = e
        .axes
        .iter()
        .map(|(n, v)| format!("`{n}` {} … {} ({} points)", fmt(v[0]), fmt(v[v.len() - 1]), v.len()))
        .collect();
    let _ = writeln!(
        o,
        "Exact spectral radius ρ of each linear loop (a QP controller's unconstrained law, limiters ignored) over {}; other parameters nominal, controllers keep their nominal designs. `envelope.csv` holds every cell.\n",
        grid.join(" × ")
    );
    let _ = writeln!(o, "| controller | stable cells | ρ min | ρ max |\n|---|---|---|---|");
    for (ci, name) in e.controllers.iter().enumerate() {
        let (stable, (lo, hi)) = e.stable_and_range(ci);
        let cells = e.rho[ci].len();
        let _ = writeln!(o, "| {name} | {stable} of {cells} | {} | {} |", fmt(lo), fmt(hi));
    }
    o.push('\n');
    if e.axes.len() == 1 {
        let _ = writeln!(o, "![envelope](figures/envelope.svg)\n");
    } else {
        for name in &e.controllers {
            let _ = writeln!(o, "![{name}](figures/envelope_{}.svg)", super::figures::slug(name));
        }
        o.push('\n');
    }
    if let Some(b) = &e.boundary {
        let _ = writeln!(
            o,
            "Boundary ρ = 1 along `{}` in [{}, {}] by bisection to {}:\n",
            b.parameter,
            fmt(b.lo),
            fmt(b.hi),
            fmt(b.tolerance)
        );
        let _ = writeln!(
            o,
            "| controller | ρ at {} | ρ at {} | boundary | bracket |\n|---|---|---|---|---|",
            fmt(b.lo),
            fmt(b.hi)
        );
        for (name, c) in e.controllers.iter().zip(&b.found) {
            let (value, bracket) = match (c.value(), c.bracket) {
                (Some(v), Some((a, z))) => (fmt(v), format!("[{}, {}]", fmt(a), fmt(z))),
                _ if c.rho_lo < 1.0 && c.rho_hi < 1.0 => {
                    ("none: stable at both ends".into(), String::new())
                }
                _ => ("none: unstable at both ends".into(), String::new()),
            };
            let _ = writeln!(
                o,
                "| {name} | {} | {} | {value} | {bracket} |",
                fmt(c.rho_lo),
                fmt(c.rho_hi)
            );
        }
        o.push('\n');
    }
}
