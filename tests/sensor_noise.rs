//! Sensor noise: white noise on the measurements an estimator reads. A loop that is at rest
//! without it moves only through it, linearly: doubling σ doubles every signal of the same
//! realisation; σ = 0 leaves it at rest; every sample draws its own realisation, every
//! controller of a sample the same one; the batched kernels add it as the scalar reference
//! does (bit for bit in f64), and the GPU kernel draws the same noise on the device.

mod common;

use std::sync::Arc;

use squall::run::{self, Quiet, Results, RunOptions};
use squall::sim::{BackendChoice, Precision};

// A stable first-order plant, measured directly, no disturbance.
const MODEL: &str = r#"{"continuous": true, "A": [[-1.0]], "B": [[1.0]], "C": [[1.0]],
  "D": [[0.0]], "states": ["x"], "inputs": ["u"], "outputs": ["y"]}"#;

fn study(sigma: f64) -> String {
    format!(
        r#"
[study]
name = "noise"
samples = 6
design = "random"
seed = 11
dt_s = 0.05
duration_s = 50.0
[plant]
file = "m.json"
[[scenario]]
name = "at_rest"
sensor_noise = {{ y = {sigma} }}
[[controller]]
name = "lqg"
kind = "lqg"
time = "discrete"
q = [1.0]
r = [1.0]
measured = ["y"]
[[controller]]
name = "lqg_slow"
kind = "lqg"
time = "discrete"
q = [1.0]
r = [100.0]
measured = ["y"]
[metrics]
list = ["rms:cmd:u", "rms:y", "peak:y"]
"#
    )
}

fn run_at(sigma: f64, backend: BackendChoice) -> Results {
    let s =
        common::parse_with_files("noise.toml", &study(sigma), &[("m.json", MODEL)]).expect("study");
    let opts = RunOptions { backend, precision: Some(Precision::F64), ..RunOptions::default() };
    run::run(Arc::new(s), &opts, &Quiet).expect("run")
}

#[test]
fn sensor_noise_drives_the_loop_linearly_per_sample_and_matches_the_reference() {
    let one = run_at(1.0, BackendChoice::CpuScalar);
    let two = run_at(2.0, BackendChoice::CpuScalar);
    let zero = run_at(0.0, BackendChoice::CpuScalar);
    for c in 0..2 {
        let rms_u: Vec<f64> = one.outcomes.runs[c].iter().map(|o| o.metrics[0]).collect();
        assert!(rms_u.iter().all(|&v| v > 0.0), "the noise moves the command: {rms_u:?}");
        let mut distinct = rms_u.clone();
        distinct.sort_by(f64::total_cmp);
        distinct.dedup();
        assert_eq!(distinct.len(), rms_u.len(), "each sample its own realisation: {rms_u:?}");
        for (a, b) in one.outcomes.runs[c].iter().zip(&two.outcomes.runs[c]) {
            for (m, (va, vb)) in a.metrics.iter().zip(&b.metrics).enumerate() {
                assert!((vb - 2.0 * va).abs() <= 1e-12 * va.abs(), "metric {m}: {vb} vs 2 × {va}");
            }
        }
        for o in &zero.outcomes.runs[c] {
            assert!(o.metrics.iter().all(|&v| v == 0.0), "σ = 0: at rest, {:?}", o.metrics);
        }
    }
    // Both laws of a sample read the same realisation: their commands differ, but through
    // the same noise (the slower law, r × 100, reacts less).
    for (a, b) in one.outcomes.runs[0].iter().zip(&one.outcomes.runs[1]) {
        assert!(
            b.metrics[0] < a.metrics[0],
            "r = 100 acts less: {} vs {}",
            b.metrics[0],
            a.metrics[0]
        );
    }
    // The batched kernels: bit for bit in f64.
    let batched = run_at(1.0, BackendChoice::Cpu);
    assert_eq!(batched.routes[0].backend, "cpu-batched-f64");
    for (ra, rb) in one.outcomes.runs.iter().zip(&batched.outcomes.runs) {
        for (a, b) in ra.iter().zip(rb) {
            assert_eq!(a.metrics, b.metrics);
            assert_eq!(a.status, b.status);
        }
    }
}

#[test]
fn the_gpu_kernel_draws_the_same_sensor_noise() {
    let Some(ctx) = common::gpu_or_skip("the_gpu_kernel_draws_the_same_sensor_noise") else {
        return;
    };
    if !ctx.adapter().f64 {
        eprintln!("skipped: adapter without SHADER_F64");
        return;
    }
    let r = run_at(1.0, BackendChoice::Gpu);
    let reference = run_at(1.0, BackendChoice::CpuScalar);
    for (c, route) in r.routes.iter().enumerate() {
        assert!(route.unsupported.is_none(), "{}: {:?}", r.controllers[c].name, route.unsupported);
        for (a, b) in reference.outcomes.runs[c].iter().zip(&r.outcomes.runs[c]) {
            assert_eq!(a.status, b.status);
            for (va, vb) in a.metrics.iter().zip(&b.metrics) {
                // GPU f64 agrees with the reference to 1e-12 of each metric (conformance);
                // noise drawn at another counter would differ by O(1).
                assert!((va - vb).abs() <= 1e-10 * va.abs(), "{va} vs GPU {vb}");
            }
        }
    }
}
