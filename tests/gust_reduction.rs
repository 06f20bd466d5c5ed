//! A CS-25 gust scenario with reduction metrics: the open loop is added automatically, each
//! sample's reduction pairs it with the same sample's open-loop run, and a gust with a
//! sampled gradient reaches the plant.

use std::sync::Arc;

use squall::run::{self, Quiet, RunOptions};

const STUDY: &str = r#"
[study]
name = "gust"
samples = 6
design = "random"
dt_s = 0.01
duration_s = 20.0
[plant]
model = "citation"
parameters = { U0 = 128.2 }
[uncertainty.gust_gradient_m]
distribution = "uniform"
lo = 9.0
hi = 107.0
[uncertainty.Mw]
distribution = "uniform"
relative = true
lo = 0.8
hi = 1.2
[[scenario]]
name = "gust"
reference = { h = 0.0 }
[scenario.gust]
channel = "wg"
gradient_m = 30.0
altitude_m = 5000.0
airspeed_m_s = 128.2
start_s = 1.0
[[controller]]
name = "lqr"
kind = "lqr"
time = "discrete"
q = [1.0, 50.0, 10.0, 1.0, 1.0]
r = [100.0]
[metrics]
list = ["peak:alpha", "reduction_peak:alpha", "reduction_rms:q"]
"#;

#[test]
fn reductions_pair_each_sample_with_its_own_open_loop() {
    let study = squall::study::parse("gust.toml", STUDY, &squall::study::no_files).expect("study");
    let r = run::run(Arc::new(study), &RunOptions::default(), &Quiet).expect("run");
    let names: Vec<&str> = r.controllers.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["lqr", "open_loop"], "the open loop is added for reduction metrics");
    let peak = r.metrics.iter().position(|m| m.name == "peak:alpha").expect("peak");
    let red = r.metrics.iter().position(|m| m.name == "reduction_peak:alpha").expect("red");
    let rms_q = r.metrics.iter().position(|m| m.name == "rms:q").expect("base metric added");
    assert!(r.metrics.iter().any(|m| m.name == "reduction_rms:q"));
    let (cl, ol) = (&r.outcomes.runs[0], &r.outcomes.runs[1]);
    let mut gradients = Vec::new();
    for i in 0..r.plan.samples() {
        let open = ol[i].metrics[peak];
        assert!(open > 1e-4, "the gust must disturb the open loop (sample {i}: {open})");
        let want = 100.0 * (1.0 - cl[i].metrics[peak] / open);
        assert!((cl[i].metrics[red] - want).abs() < 1e-12, "sample {i}");
        assert!(ol[i].metrics[red].abs() < 1e-12, "the open loop reduces nothing");
        assert!(ol[i].metrics[rms_q] > 0.0);
        let scenario = r.plan.source.scenario(i).expect("scenario");
        let g = scenario.gust.as_ref().expect("gust");
        assert!((9.0..=107.0).contains(&g.gust.gradient_m));
        gradients.push(g.gust.gradient_m);
    }
    gradients.dedup();
    assert!(gradients.len() > 1, "the gradient is sampled per sample");
}
