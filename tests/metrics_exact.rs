//! Metrics, limiters and delay on a loop whose answer is known in closed form: a user model
//! file with one integrator x' = u under the LQR of q = r = 1 (CARE: X = 1, K = 1), applied
//! sampled and held, so the tracking error obeys e[k+1] = (1 − dt) e[k] exactly.

mod common;

use std::sync::Arc;

use squall::run::{self, Quiet, Results, RunOptions};

const MODEL: &str = r#"{"continuous": true, "A": [[0.0]], "B": [[1.0]], "C": [[1.0]],
  "states": ["x"], "inputs": ["u"], "outputs": ["y"], "input_limits": {"u": [-0.5, 0.5]},
  "rate_limits": {"u": 2.0}}"#;

/// The same model without the rate limit.
const MODEL_NO_RATE: &str = r#"{"continuous": true, "A": [[0.0]], "B": [[1.0]], "C": [[1.0]],
  "states": ["x"], "inputs": ["u"], "outputs": ["y"], "input_limits": {"u": [-0.5, 0.5]}}"#;

fn study(extra_sim: &str, metrics: &str) -> String {
    format!(
        r#"[study]
name = "integrator"
samples = 1
dt_s = 0.01
duration_s = 10.0
[plant]
file = "integrator.json"
{extra_sim}
[[scenario]]
name = "step"
reference = {{ x = 0.2 }}
[[controller]]
name = "lqr"
kind = "lqr"
time = "continuous"
q = [1.0]
r = [1.0]
[metrics]
list = [{metrics}]
"#
    )
}

fn run_text(text: &str) -> Results {
    run_with(MODEL, text)
}

fn run_with(model: &str, text: &str) -> Results {
    let s = common::parse_with_files("integrator.toml", text, &[("integrator.json", model)])
        .expect("study");
    run::run(Arc::new(s), &RunOptions::default(), &Quiet).expect("run")
}

fn nominal(r: &Results, name: &str) -> f64 {
    let i = r.metrics.iter().position(|m| m.name == name).expect("metric");
    r.controllers[0].nominal[0].outcome.metrics[i]
}

#[test]
fn settling_overshoot_and_rms_match_the_closed_form() {
    // Step 0.2 < 0.5 and no rate limit: the limiter never acts (|u| = |e| ≤ 0.2).
    let text = study("", r#""settling_time:y", "overshoot:y", "rms:y", "peak:cmd:u""#);
    let r = run_with(MODEL_NO_RATE, &text);
    let dt: f64 = 0.01;
    // e_k = 0.2 (1 − dt)^k; settled from the first k with e_k ≤ 2% of the step.
    let k = (0.02f64.ln() / (1.0 - dt).ln()).ceil();
    assert!(
        (nominal(&r, "settling_time:y") - k * dt).abs() < 1e-9,
        "{}",
        nominal(&r, "settling_time:y")
    );
    assert!(nominal(&r, "overshoot:y").abs() < 1e-15, "monotone response has no overshoot");
    // y_k = 0.2 (1 − (1 − dt)^k), k = 0..999: RMS by direct summation.
    let n = 1000;
    let ms: f64 =
        (0..n).map(|k| (0.2 * (1.0 - (1.0 - dt).powi(k))).powi(2)).sum::<f64>() / n as f64;
    assert!((nominal(&r, "rms:y") - ms.sqrt()).abs() < 1e-12);
    assert!((nominal(&r, "peak:cmd:u") - 0.2).abs() < 1e-12, "u = K e0 = 0.2 at t = 0");
    assert_eq!(r.controllers[0].nominal[0].outcome.status.as_str(), "stable");
}

#[test]
fn rate_limit_ramps_the_applied_input_and_is_counted() {
    // u_cmd(0) = 0.2 but |Δu| ≤ 2 · 0.01 per step: the applied input ramps 0.02, 0.04, …
    let r = run_text(&study("", r#""peak:u", "saturation_fraction:u", "peak:cmd:u""#));
    let run0 = &r.controllers[0].nominal[0];
    let u = r.plan.signals.index("u").expect("u");
    let t = &run0.trajectory.signals[u];
    assert!((t[0] - 0.02).abs() < 1e-15 && (t[1] - 0.04).abs() < 1e-15, "{:?}", &t[..3]);
    assert!(nominal(&r, "saturation_fraction:u") > 0.0);
    assert!(nominal(&r, "peak:u") < nominal(&r, "peak:cmd:u") + 1e-15);
    // A limiter acted, so the status comes from the simulation.
    assert_eq!(run0.outcome.status.as_str(), "settled");
}

#[test]
fn transport_delay_shifts_the_applied_input_by_whole_steps() {
    let r = run_text(&study("[simulation]\ndelay_steps = 3", r#""peak:u""#));
    let t = &r.controllers[0].nominal[0].trajectory;
    let u = r.plan.signals.index("u").expect("u");
    let cmd = r.plan.signals.index("cmd:u").expect("cmd");
    assert_eq!(&t.signals[u][..3], &[0.0, 0.0, 0.0]);
    assert!((t.signals[u][3] - 0.02).abs() < 1e-15, "first rate-limited move arrives 3 steps late");
    assert!((t.signals[cmd][0] - 0.2).abs() < 1e-15);
}

#[test]
fn a_diverging_linear_loop_is_a_status_with_an_interval_not_a_panic() {
    // Sampled at 2.5 s the same LQR gives e[k+1] = (1 − 2.5) e[k]: |−1.5| > 1. No limits, so
    // the loop is linear and judged by ρ; its state leaves 1000× its scale and the run stops.
    let text = study("", r#""peak:y""#)
        .replace("dt_s = 0.01", "dt_s = 2.5")
        .replace("duration_s = 10.0", "duration_s = 250.0");
    let r = run_with(
        r#"{"continuous": true, "A": [[0.0]], "B": [[1.0]], "C": [[1.0]], "states": ["x"], "inputs": ["u"], "outputs": ["y"]}"#,
        &text,
    );
    let c = &r.controllers[0];
    let o = &c.nominal[0].outcome;
    assert_eq!(o.status.as_str(), "unstable");
    assert!((o.spectral_radius - 1.5).abs() < 1e-12, "ρ = {}", o.spectral_radius);
    assert_eq!(o.evidence.reason.as_str(), "spectral_radius", "a linear loop's verdict is ρ");
    assert!(o.evidence.stopped_s.is_some(), "the run stopped when the state left its scale");
    assert!(o.metrics[0].is_nan(), "metrics of a run that stopped early are not numbers");
    assert_eq!(c.stability.failures, 1);
    assert!((c.stability.p_fail - 1.0).abs() < 1e-15);
    // One failure in one sample: the 95% Clopper–Pearson interval is [0.025, 1].
    assert!((c.stability.ci95.0 - 0.025).abs() < 1e-12 && (c.stability.ci95.1 - 1.0).abs() < 1e-15);
    assert_eq!(c.metrics[0].summary.skipped, 1);
}

#[test]
fn study_limit_overrides_replace_the_model_file_limits() {
    // [plant] input_limits tightens |u| ≤ 0.5 to 0.1: the command (0.2 at t = 0) is clipped.
    let text = study(
        "input_limits = { u = [-0.1, 0.1] }",
        r#""peak:u", "peak:cmd:u", "saturation_fraction:u""#,
    );
    let r = run_with(MODEL_NO_RATE, &text);
    assert!((nominal(&r, "peak:u") - 0.1).abs() < 1e-15);
    assert!((nominal(&r, "peak:cmd:u") - 0.2).abs() < 1e-12);
    assert!(nominal(&r, "saturation_fraction:u") > 0.0);
    let bad = study("input_limits = { v = [-0.1, 0.1] }", r#""peak:u""#);
    let e =
        common::parse_with_files("integrator.toml", &bad, &[("integrator.json", MODEL_NO_RATE)])
            .err()
            .expect("error");
    let msg = e.to_string();
    assert!(msg.contains("plant.input_limits.v") && msg.contains("actuators are: u"), "{msg}");
}
