//! Uncertainty that acts on the internal model too (controllers redesigned per sample), and
//! grid parameters (full factorial, crossed with the sampled ones).

use std::sync::Arc;

use squall::run::{self, Quiet, RunOptions};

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
    let nominal = -24.0336;
    let mut cells: Vec<f64> = r.sample_params.iter().map(|p| p[mde] / nominal).collect();
    for w in [0.8, 1.0, 1.2] {
        assert_eq!(cells.iter().filter(|c| (**c - w).abs() < 1e-12).count(), 2, "grid value {w}");
    }
    cells.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
    assert_eq!(cells.len(), 3, "grid values in blocks, last axis fastest");
    assert!(r.sample_params.iter().all(|p| (p[mq] / -1.3017 - 1.0).abs() <= 0.1 + 1e-12));
}
