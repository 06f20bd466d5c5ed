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

// Two gust stations, 25 m apart at 100 m/s; y1, y2 read the turbulence at each through D.
fn field_model(stations_and_airspeed: &str) -> String {
    format!(
        r#"{{"continuous": true, "A": [[-1.0]], "B": [[1.0, 0.0, 0.0]],
  "C": [[0.0], [0.0]], "D": [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "states": ["x"],
  "inputs": ["u", "w1", "w2"], "outputs": ["y1", "y2"], "disturbance_inputs": ["w1", "w2"]
  {stations_and_airspeed}}}"#
    )
}

const FIELD: &str = r#", "gust_stations": {"w1": 0.0, "w2": 25.0}, "airspeed_m_s": 100.0"#;

fn field_study(turbulence: &str) -> String {
    format!(
        r#"
[study]
name = "field"
samples = 2
dt_s = 0.01
duration_s = 4.0
[plant]
file = "m.json"
[[scenario]]
name = "dryden"
[scenario.turbulence]
{turbulence}
[[controller]]
name = "a"
kind = "open_loop"
[metrics]
list = ["rms:y1", "rms:y2"]
plot = ["y1", "y2"]
"#
    )
}

#[test]
fn a_frozen_turbulence_field_reaches_each_station_its_delay_later() {
    for (start, quiet) in [("", false), ("start = \"quiet\"\n", true)] {
        let text = field_study(&format!("sigma_m_s = 2.0\nlength_m = 300.0\n{start}"));
        let model = field_model(FIELD);
        let s =
            common::parse_with_files("field.toml", &text, &[("m.json", &model)]).expect("study");
        let r = run::run(Arc::new(s), &RunOptions::default(), &Quiet).expect("run");
        let tr = &r.controllers[0].nominal[0].trajectory;
        assert_eq!(tr.stride, 1);
        let index = |n: &str| r.plan.signals.index(n).expect("signal");
        let (i1, i2) = (index("y1"), index("y2"));
        let (y1, y2) = (&tr.signals[i1], &tr.signals[i2]);
        assert_eq!(y1.len(), 400);
        // The station 25 m aft sees, 25 steps later, the value the probe saw: bit for bit.
        for k in 25..400 {
            assert_eq!(y2[k].to_bits(), y1[k - 25].to_bits(), "step {k}");
        }
        // Before that it sees the field the probe met before t = 0: turbulence already (a
        // stationary start), or the quiet start's fade-in (zero at the first step only).
        assert!(y2[..25].iter().skip(1).all(|v| *v != 0.0), "{:?}", &y2[..25]);
        assert_eq!(y2[0] == 0.0, quiet, "{}", y2[0]);
        assert!(y1[0] != 0.0, "the probe is 25 steps into the field at t = 0");
    }
}

#[test]
fn turbulence_keys_are_checked_by_name() {
    let bad = |turbulence: &str, model: &str| {
        let text = field_study(turbulence);
        match common::parse_with_files("field.toml", &text, &[("m.json", model)]) {
            Ok(_) => panic!("accepted: {turbulence}"),
            Err(e) => e.to_string(),
        }
    };
    let e = bad("sigma_m_s = 1.0\nstart = \"calm\"\n", &field_model(FIELD));
    assert!(e.contains("start") && e.contains("quiet"), "{e}");
    let e = bad("sigma_m_s = 1.0\nchannel = \"w3\"\n", &field_model(FIELD));
    assert!(e.contains("channel") && e.contains("w1, w2"), "{e}");
    // A model without stations or airspeed: name the channel, give the airspeed.
    let e = bad("sigma_m_s = 1.0\n", &field_model(r#", "airspeed_m_s": 100.0"#));
    assert!(e.contains("gust stations") && e.contains("channel"), "{e}");
    let e = bad("sigma_m_s = 1.0\nchannel = \"w1\"\n", &field_model(""));
    assert!(e.contains("airspeed_m_s"), "{e}");
}
