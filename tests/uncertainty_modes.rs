//! Uncertainty that acts on the internal model too (controllers redesigned per sample), and
//! grid parameters (full factorial, crossed with the sampled ones).

use std::sync::Arc;

use squall::run::{self, Quiet, RunOptions, StabilityResult};
use squall::sim::{Evidence, QpCounters, Reason, SampleOutcome, SampleStatus};

mod common;

const MINIMAL: &str = include_str!("../studies/minimal.toml");

fn run_text(text: &str) -> run::Results {
    let s = squall::study::parse("t.toml", text, &squall::study::no_files).expect("study");
    run::run(Arc::new(s), &RunOptions::default(), &Quiet).expect("run")
}

#[test]
fn acts_on_both_redesigns_the_controllers_per_sample() {
    let text = MINIMAL
        .replace("lo = 0.8\nhi = 1.2", "lo = 0.8\nhi = 1.2\nacts_on = \"both\"")
        .replace("samples = 32", "samples = 4");
    assert_ne!(text, MINIMAL);
    let r = run_text(&text);
    let nominal = r.plan.controllers[0].nominal.clone();
    // Each variant is built with its own design, on its own internal model.
    let variants: Vec<_> = (0..4).map(|i| r.plan.source.variant(i).expect("variant")).collect();
    let k = |i: usize| variants[i].designs[0].state_gain.clone().expect("gain");
    assert!((k(1) - k(2)).norm() > 1e-9, "different internal models give different gains");
    for v in &variants {
        assert!(!std::sync::Arc::ptr_eq(&v.designs[0], &nominal), "not the nominal design");
    }
}

#[test]
fn grid_parameters_form_a_full_factorial_crossed_with_samples() {
    let text = MINIMAL.replace("samples = 32", "samples = 2").replace(
        "distribution = \"uniform\"\nrelative = true\nlo = 0.8\nhi = 1.2",
        "distribution = \"grid\"\nrelative = true\nlo = 0.8\nhi = 1.2\npoints = 3",
    ) + "\n[uncertainty.Mq]\ndistribution = \"uniform\"\nrelative = true\nlo = 0.9\nhi = 1.1\n";
    let r = run_text(&text);
    assert_eq!(r.plan.samples(), 6);
    let mde = r.param_names.iter().position(|n| n == "Mde").expect("Mde");
    let mq = r.param_names.iter().position(|n| n == "Mq").expect("Mq");
    let (nominal_mde, nominal_mq) = (-24.0336, -1.3017);
    // Draw-major, the grid fastest: draw 0 in cells 0.8, 1.0, 1.2, then draw 1.
    let cells: Vec<f64> = r.sample_params.iter().map(|p| p[mde] / nominal_mde).collect();
    for (got, want) in cells.iter().zip([0.8, 1.0, 1.2, 0.8, 1.0, 1.2]) {
        assert!((got - want).abs() < 1e-12, "cells {cells:?}");
    }
    // Common random numbers: every cell of a draw has the draw's Mq, bit for bit.
    let draws: Vec<u64> = r.sample_params.iter().map(|p| p[mq].to_bits()).collect();
    assert!(draws[..3].iter().all(|&d| d == draws[0]) && draws[3..].iter().all(|&d| d == draws[3]));
    assert_ne!(draws[0], draws[3], "two draws");
    assert!(r.sample_params.iter().all(|p| (p[mq] / nominal_mq - 1.0).abs() <= 0.1 + 1e-12));
    // The grid changes the plant: each parameter sample is its own variant.
    assert_eq!((0..6).map(|s| r.plan.source.variant_of(s)).collect::<Vec<_>>(), [0, 1, 2, 3, 4, 5]);
    // The trials of p_fail are the two draws, each run in three cells.
    for c in &r.controllers {
        assert_eq!((c.stability.samples, c.stability.runs), (2, 6), "{}", c.name);
    }
}

fn outcome(status: SampleStatus) -> SampleOutcome {
    SampleOutcome {
        status,
        evidence: Evidence {
            reason: Reason::SpectralRadius,
            signal: None,
            ratio: f64::NAN,
            cycles: f64::NAN,
            stopped_s: None,
        },
        spectral_radius: 0.5,
        limited: false,
        metrics: Vec::new(),
        qp: QpCounters::default(),
    }
}

#[test]
fn stability_counts_draws_not_runs() {
    use SampleStatus::*;
    // Three draws of four runs: all stable; two settled, one diverged, one limit cycle;
    // all unstable.
    let runs: Vec<SampleOutcome> = [
        Stable, Stable, Stable, Stable, Settled, Diverged, LimitCycle, Settled, Unstable, Unstable,
        Unstable, Unstable,
    ]
    .into_iter()
    .map(outcome)
    .collect();
    let failures = SampleStatus::DEFAULT_FAILURES;
    let st = StabilityResult::of(&runs, &failures, 4);
    assert_eq!((st.samples, st.runs, st.failures), (3, 12, 2));
    assert_eq!(st.p_fail.to_bits(), (2.0f64 / 3.0).to_bits());
    assert_eq!(st.ci95, squall::stats::clopper_pearson(2, 3, 0.95));
    let by: Vec<(SampleStatus, u64, u64)> =
        st.by_status.iter().map(|c| (c.status, c.count, c.draws)).collect();
    assert_eq!(
        by,
        [(Stable, 4, 1), (Unstable, 4, 1), (Settled, 2, 1), (LimitCycle, 1, 1), (Diverged, 1, 1)]
    );
    let unstable = &st.by_status[1];
    assert_eq!(unstable.fraction.to_bits(), (4.0f64 / 12.0).to_bits());
    assert_eq!(unstable.ci95, squall::stats::clopper_pearson(1, 3, 0.95));
    // One run per draw: the runs are the trials.
    let single = StabilityResult::of(&runs, &failures, 1);
    assert_eq!((single.samples, single.runs, single.failures), (12, 12, 6));
    assert_eq!(single.ci95, squall::stats::clopper_pearson(6, 12, 0.95));
}

#[test]
fn a_gust_grid_flies_every_draw_s_plant_through_every_gust() {
    // gla_monte_carlo: 2 draws × the 15-gradient gust grid; the LQG (and the open loop).
    let mut study = common::shipped_study("gla_monte_carlo.toml");
    study.samples = 2;
    study.controllers.truncate(1);
    study.claims.clear();
    study.criteria.clear();
    let r = run::run(Arc::new(study), &RunOptions::default(), &Quiet).expect("run");
    assert_eq!(r.plan.samples(), 30);
    let name = |n: &str| r.param_names.iter().position(|p| p == n).expect(n);
    let (mach, gust) = (name("mach"), name("gust_gradient_m"));
    for d in 0..2 {
        let rows = &r.sample_params[15 * d..15 * (d + 1)];
        assert!(rows.iter().all(|p| p[mach].to_bits() == rows[0][mach].to_bits()));
        let h: Vec<f64> = rows.iter().map(|p| p[gust]).collect();
        assert_eq!(h, (0..15).map(|i| 9.0 + 7.0 * i as f64).collect::<Vec<_>>());
        // One plant per draw: the variant of every run is the draw's first row.
        assert!((15 * d..15 * (d + 1)).all(|s| r.plan.source.variant_of(s) == 15 * d));
    }
    assert_ne!(r.sample_params[0][mach].to_bits(), r.sample_params[15][mach].to_bits());
    for c in &r.controllers {
        assert_eq!((c.stability.samples, c.stability.runs), (2, 30), "{}", c.name);
    }
    // The same plant and law in every gust: the same loop, so the same ρ bit for bit; the
    // gusts differ, so the loads do.
    let lqg = &r.outcomes.runs[0];
    for d in 0..2 {
        let draw = &lqg[15 * d..15 * (d + 1)];
        assert!(
            draw.iter().all(|o| o.spectral_radius.to_bits() == draw[0].spectral_radius.to_bits())
        );
        let peak: Vec<u64> = draw.iter().map(|o| o.metrics[0].to_bits()).collect();
        assert!(peak.windows(2).all(|w| w[0] != w[1]), "peaks differ by gust");
    }
    // The report's table by gust gradient: per value the mean over the draws, [min, max].
    let report = squall::report::markdown::report(&r);
    assert!(report.contains("## Monte Carlo (2 samples × 15 runs each = 30 runs)"));
    // The header counts the same way (draws × runs), not the runs as samples.
    assert!(
        report.contains("; 2 samples × 15 runs each = 30 runs (latin_hypercube design"),
        "{report}"
    );
    let f = squall::report::markdown::fmt;
    let row = |h: usize| {
        let (a, b) = (lqg[h].metrics[0], lqg[15 + h].metrics[0]);
        format!(
            "| {} | {} [{}, {}] |",
            f(9.0 + 7.0 * h as f64),
            f((a + b) / 2.0),
            f(a.min(b)),
            f(a.max(b))
        )
    };
    for h in [0, 7, 14] {
        assert!(report.contains(&row(h)), "{} not in the report", row(h));
    }
    // Histograms count runs; a reduction's has no bar for the open loop (0 by definition).
    let files = squall::report::render_all(&r);
    let fig = |name: &str| {
        let f = files.iter().find(|(n, _)| n == name).unwrap_or_else(|| panic!("{name}"));
        String::from_utf8_lossy(f.1.as_ref()).into_owned()
    };
    let peak = fig("figures/hist_peak_M_bend.svg");
    let reduction = fig("figures/hist_reduction_peak_M_bend.svg");
    assert!(peak.contains("over 30 runs (2 samples)") && peak.contains("open_loop (n = 30)"));
    assert!(reduction.contains("lqg (n = 30)") && !reduction.contains("open_loop"));
}
