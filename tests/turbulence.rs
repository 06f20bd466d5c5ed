//! Dryden turbulence scenarios: a new, reproducible realisation per sample, identical for
//! every controller of that sample, with the intensity the filter promises.

mod common;

use std::sync::Arc;

use squall::run::{self, Quiet, RunOptions};

// y = wg through D: the output is the turbulence itself.
const MODEL: &str = r#"{"continuous": true, "A": [[-1.0]], "B": [[1.0, 0.0]], "C": [[0.0]],
  "D": [[0.0, 1.0]], "states": ["x"], "inputs": ["u", "wg"], "outputs": ["y"],
  "disturbance_inputs": ["wg"]}"#;

const STUDY: &str = r#"
[study]
name = "turb"
samples = 16
design = "random"
seed = 5
dt_s = 0.05
duration_s = 2000.0
[plant]
file = "m.json"
[[scenario]]
name = "dryden"
[scenario.turbulence]
channel = "wg"
sigma_m_s = 2.0
length_m = 533.4
airspeed_m_s = 100.0
[[controller]]
name = "a"
kind = "open_loop"
[[controller]]
name = "b"
kind = "lqr"
time = "discrete"
q = [1.0]
r = [1.0]
[metrics]
list = ["rms:y", "peak:y"]
"#;

fn run_it() -> run::Results {
    let s = common::parse_with_files("turb.toml", STUDY, &[("m.json", MODEL)]).expect("study");
    run::run(Arc::new(s), &RunOptions::default(), &Quiet).expect("run")
}

#[test]
fn turbulence_has_its_intensity_and_is_paired_and_reproducible() {
    let r = run_it();
    let (a, b) = (&r.outcomes.runs[0], &r.outcomes.runs[1]);
    // The control input does not reach y, so both controllers see the same realisation.
    for (oa, ob) in a.iter().zip(b) {
        assert_eq!(oa.metrics, ob.metrics, "controllers of one sample share the turbulence");
    }
    let rms: Vec<f64> = a.iter().map(|o| o.metrics[0]).collect();
    let mut distinct = rms.clone();
    distinct.dedup();
    assert_eq!(distinct.len(), rms.len(), "every sample draws a new realisation");
    // Stationary start, so E[y²] = σ² = 4 at every step. 16 samples × 2000 s with a
    // correlation time of about 2L/V ≈ 11 s: the mean-square estimate has a relative
    // standard deviation of about 2.5%; 12% is a 5-sigma bound.
    let ms = rms.iter().map(|v| v * v).sum::<f64>() / rms.len() as f64;
    assert!((ms / 4.0 - 1.0).abs() < 0.12, "mean square {ms} vs σ² = 4");
    // Same study and seed: the same numbers.
    let again = run_it();
    assert_eq!(again.outcomes.runs[0][3].metrics, r.outcomes.runs[0][3].metrics);
}
