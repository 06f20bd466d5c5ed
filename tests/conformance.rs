//! The backend conformance suite: one function, [`conformance`], takes a backend choice and
//! precision and runs every shipped study it supports and randomised small loops against the
//! scalar f64 reference, sample by sample, with the tolerances of [`Tolerance`]. Each backend
//! calls it once. Constrained MPC (QP laws) is kept for the batched f64 kernel, which solves
//! it per lane and must match the reference bit for bit, QP counters and the number of timed
//! Clarabel calls included; elsewhere it is removed (f32 lanes and the GPU send QP laws to the
//! reference, so comparing them would compare the reference with itself).
//!
//! The randomised loops are user model files (2–6 states, 1–2 inputs, a disturbance channel)
//! closed by LQR or LQG (Kalman predictor on two measured outputs) at a random controller
//! period, with position and rate limits, a transport delay and a reference step, a 1-cos gust
//! or Dryden turbulence, with or without sensor noise: everything an `Affine` law uses.

mod common;

use std::fmt::Write as _;
use std::sync::Arc;

use nalgebra::DVector;
use squall::control::{
    self, AfterHorizon, ControllerSpec, EstimatorSpec, Law, LawSpec, MpcSettings, Terminal,
};
use squall::run::{self, Quiet, Results, RunOptions};
use squall::sim::cpu::{BatchedBackend, CpuBackend, batched};
use squall::sim::qp::QpSettings;
use squall::sim::{
    Backend, BackendChoice, ControllerSet, FixedSource, MetricKind, MetricSpec, NoProgress, Plan,
    Precision, Sample, SampleOutcome, SampleStatus, Scenario, SignalSet, SimSettings, Variant,
};
use squall::study::Study;

/// How close a backend must be to the scalar reference.
struct Tolerance {
    /// Per metric kind, the tolerance as a fraction of the metric's scale: for amplitudes
    /// (peak, rms, max, min, overshoot, exceedance, reductions) max(|reference|, the largest
    /// |value| of that metric over the study's samples, so a metric nearly zero on one sample
    /// is compared at the size it has elsewhere); for times (settling, peak time) the run's
    /// duration; for fractions of the run (saturation, limit) 1.
    rel: fn(MetricKind) -> f64,
    /// Statuses must be identical for samples with |ρ − 1| above this band; inside it, a
    /// loop at the edge of stability may legitimately land either side in another precision.
    rho_band: f64,
}

const F64_EXACT: Tolerance = Tolerance { rel: |_| 0.0, rho_band: 0.0 };

/// f32 lanes. Amplitude metrics accumulate rounding of ~6e-8 per step through thousands of
/// steps of a slow loop (the Citation's altitude mode has ρ = 0.99994 per 2 ms step, so an
/// error decays over ~10⁴ steps): 3e-3 of the metric's scale (measured: 1.2e-3, overshoot on
/// the Citation). Times and fractions move by whole steps when a rounding difference moves a
/// signal across a threshold (the 2% settling band, a limit): 1% of the run (measured: 0.5%, a
/// saturation fraction). Statuses: identical on every loop (measured).
fn f32_rel(kind: MetricKind) -> f64 {
    match kind {
        MetricKind::SettlingTime
        | MetricKind::PeakTime
        | MetricKind::SaturationFraction
        | MetricKind::LimitFraction => 1e-2,
        _ => 3e-3,
    }
}

/// Statuses of samples this close to ρ = 1 may differ in f32 (a loop at the edge of
/// stability): none of the shipped or random loops is this close.
const F32: Tolerance = Tolerance { rel: f32_rel, rho_band: 1e-6 };

/// Runs `study` on the scalar reference and on `choice`/`precision`; returns the mismatches.
fn compare(
    study: &Study,
    choice: BackendChoice,
    precision: Precision,
    tol: &Tolerance,
) -> (usize, Vec<String>, Vec<(String, f64)>) {
    let study = Arc::new(study.clone());
    let mut worst: Vec<(String, f64)> = Vec::new();
    let run_on = |backend, precision| -> Results {
        let opts = RunOptions { backend, precision, ..RunOptions::default() };
        run::run(study.clone(), &opts, &Quiet).expect("run")
    };
    let reference = run_on(BackendChoice::CpuScalar, None);
    let other = run_on(choice, Some(precision));
    let mut bad = Vec::new();
    let mut compared = 0;
    let duration = study.sim.steps as f64 * study.sim.dt_s;
    for (c, (ra, rb)) in reference.outcomes.runs.iter().zip(&other.outcomes.runs).enumerate() {
        let name = &reference.controllers[c].name;
        assert!(
            other.routes[c].unsupported.is_some() || other.routes[c].backend == other.backend,
            "{name}: routed to {} without a reason",
            other.routes[c].backend
        );
        for (m, spec) in reference.metrics.iter().enumerate() {
            let largest =
                ra.iter().map(|o| o.metrics[m].abs()).filter(|v| v.is_finite()).fold(0.0, f64::max);
            let scale = |x: f64| match spec.kind {
                MetricKind::SettlingTime | MetricKind::PeakTime => duration,
                MetricKind::SaturationFraction | MetricKind::LimitFraction => 1.0,
                _ => x.abs().max(largest),
            };
            for (s, (a, b)) in ra.iter().zip(rb).enumerate() {
                let (x, y) = (a.metrics[m], b.metrics[m]);
                if x.is_finite() && y.is_finite() && scale(x) > 0.0 {
                    let d = (x - y).abs() / scale(x);
                    let kind = format!("{:?}", spec.kind);
                    match worst.iter_mut().find(|(k, _)| *k == kind) {
                        Some((_, w)) => *w = w.max(d),
                        None => worst.push((kind, d)),
                    }
                }
                let ok = if x.is_nan() || y.is_nan() {
                    x.is_nan() && y.is_nan()
                } else {
                    let rel = (tol.rel)(spec.kind);
                    x.to_bits() == y.to_bits() || (x - y).abs() <= rel * scale(x)
                };
                if !ok && (a.spectral_radius - 1.0).abs() > tol.rho_band {
                    bad.push(format!(
                        "{}/{name}/{}: sample {s}: {x:e} vs {y:e}",
                        study.name, spec.name
                    ));
                }
            }
        }
        // QP laws: the same solver calls in the same places, so the same counters and the
        // same number of timed Clarabel calls (the times themselves are wall clock).
        let (ta, tb) = (&reference.outcomes.solve_times[c], &other.outcomes.solve_times[c]);
        let timed = |t: &squall::sim::SolveTimes| (t.clarabel.count(), t.warm.count());
        if timed(ta) != timed(tb) {
            bad.push(format!(
                "{}/{name}: {:?} vs {:?} timed (Clarabel calls, warm steps)",
                study.name,
                timed(ta),
                timed(tb)
            ));
        }
        for (s, (a, b)) in ra.iter().zip(rb).enumerate() {
            if a.qp != b.qp {
                bad.push(format!("{}/{name}: sample {s}: QP {:?} vs {:?}", study.name, a.qp, b.qp));
            }
        }
        for (s, (a, b)) in ra.iter().zip(rb).enumerate() {
            compared += 1;
            if a.status != b.status && (a.spectral_radius - 1.0).abs() > tol.rho_band {
                bad.push(format!(
                    "{}/{name}: sample {s} (rho {}): status {} vs {}",
                    study.name,
                    a.spectral_radius,
                    a.status.as_str(),
                    b.status.as_str()
                ));
            }
        }
    }
    (compared, bad, worst)
}

/// The shipped studies, QP laws kept only with `qp_laws`, samples capped.
fn shipped(qp_laws: bool) -> Vec<Study> {
    [
        "minimal.toml",
        "citation_altitude.toml",
        "hexacopter_rotor_limits.toml",
        "model_file_example.toml",
        "gla_gust_family.toml",
        "gla_envelope.toml",
        "gla_monte_carlo.toml",
        "gla_nominal.toml",
        "gla_modal_frequency.toml",
        "gla_mach_mismatch.toml",
        "gla_turbulence.toml",
        "gla_weights.toml",
    ]
    .iter()
    .map(|f| {
        let mut s = common::shipped_study(f);
        // gla_weights' ten QP laws are gla_nominal's constrained MPCs at other weights (and
        // with their limits active, a thousand Clarabel solves per sample): its affine laws
        // only.
        if !qp_laws || *f == "gla_weights.toml" {
            s.controllers.retain(|c| !matches!(&c.law, LawSpec::Mpc(m) if m.constrained));
        }
        s.claims.clear();
        s.criteria.clear();
        s.samples = s.samples.min(24);
        if *f == "gla_monte_carlo.toml" {
            // Each draw flies the 15-gradient gust grid on one plant: 2 draws, 30 runs.
            s.samples = 2;
        }
        if f.starts_with("citation") {
            // 25 000 steps at 500 Hz: 10 s of it is enough to settle.
            s.sim.steps = 5000;
        }
        if *f == "gla_turbulence.toml" {
            // 6 s of the 60 s window: the frozen field, its preview and the quiet start.
            s.sim.steps = 1200;
        }
        s
    })
    .collect()
}

/// A small deterministic generator for the randomised loops (not squall's own RNG).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 =
            self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn int(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next() * (hi - lo + 1) as f64) as usize % (hi - lo + 1)
    }
}

fn matrix(rows: usize, cols: usize, f: &mut impl FnMut(usize, usize) -> f64) -> String {
    let r: Vec<String> = (0..rows)
        .map(|i| {
            format!(
                "[{}]",
                (0..cols).map(|j| format!("{:e}", f(i, j))).collect::<Vec<_>>().join(", ")
            )
        })
        .collect();
    format!("[{}]", r.join(", "))
}

/// Randomised loop `case`: model file and study text.
fn random_case(case: u64) -> Study {
    let mut g = Lcg(0x5eed ^ case.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let nx = g.int(2, 6);
    let nu = g.int(1, 2);
    let ny = nx;
    // A: a lightly damped random matrix shifted to a mix of stable and marginal modes.
    let shift = g.range(-0.6, 0.1);
    let a_entries: Vec<f64> = (0..nx * nx).map(|_| g.range(-1.0, 1.0)).collect();
    let a = matrix(nx, nx, &mut |i, j| a_entries[i * nx + j] + if i == j { shift } else { 0.0 });
    // Two disturbance inputs: `w`, and `w2` at a gust station 25 m aft of `w`'s.
    let nb = nu + 2;
    let b_entries: Vec<f64> = (0..nx * nb).map(|_| g.range(-1.0, 1.0)).collect();
    let b = matrix(nx, nb, &mut |i, j| b_entries[i * nb + j]);
    let c = matrix(ny, nx, &mut |i, j| if i == j { 1.0 } else { 0.0 });
    let d = matrix(ny, nb, &mut |_, _| 0.0);
    let states: Vec<String> = (0..nx).map(|i| format!("\"x{i}\"")).collect();
    let outputs: Vec<String> = (0..ny).map(|i| format!("\"y{i}\"")).collect();
    let inputs: Vec<String> =
        (0..nu).map(|i| format!("\"u{i}\"")).chain(["\"w\"".into(), "\"w2\"".into()]).collect();
    let mut limits = String::new();
    let mut rates = String::new();
    for i in 0..nu {
        let lim = g.range(0.3, 3.0);
        write!(limits, "{}\"u{i}\": [{:e}, {:e}]", if i > 0 { ", " } else { "" }, -lim, lim)
            .expect("string");
        write!(rates, "{}\"u{i}\": {:e}", if i > 0 { ", " } else { "" }, g.range(0.5, 20.0))
            .expect("string");
    }
    let model = format!(
        r#"{{"continuous": true, "A": {a}, "B": {b}, "C": {c}, "D": {d},
  "states": [{}], "inputs": [{}], "outputs": [{}], "disturbance_inputs": ["w", "w2"],
  "gust_stations": {{"w": 0.0, "w2": 25.0}}, "airspeed_m_s": 80.0,
  "input_limits": {{{limits}}}, "rate_limits": {{{rates}}}}}"#,
        states.join(", "),
        inputs.join(", "),
        outputs.join(", ")
    );
    let dt = [0.01, 0.02, 0.05][g.int(0, 2)];
    let period = g.int(1, 3) as f64 * dt;
    let delay = g.int(0, 2);
    let step = g.range(-2.0, 2.0);
    let scenario = match g.int(0, 3) {
        0 => format!("[[scenario]]\nname = \"step\"\nreference = {{ x0 = {step:e} }}\n"),
        1 => "[[scenario]]\nname = \"gust\"\n[scenario.gust]\nchannel = \"w\"\ngradient_m = 30.0\naltitude_m = 3000.0\nairspeed_m_s = 100.0\nstart_s = 0.5\n".to_string(),
        // A frozen field: the gust on both stations at the model's airspeed.
        3 => "[[scenario]]\nname = \"field\"\n[scenario.gust]\ngradient_m = 20.0\naltitude_m = 3000.0\nstart_s = 0.5\n".to_string(),
        _ => "[[scenario]]\nname = \"dryden\"\n[scenario.turbulence]\nchannel = \"w\"\nsigma_m_s = 1.0\nlength_m = 300.0\nairspeed_m_s = 100.0\n".to_string(),
    };
    let q: Vec<String> = (0..nx).map(|_| format!("{:e}", g.range(0.1, 10.0))).collect();
    let r: Vec<String> = (0..nu).map(|_| format!("{:e}", g.range(0.05, 5.0))).collect();
    let lqg = g.next() < 0.5;
    let estimator = if lqg {
        "kind = \"lqg\"\nmeasured = [\"y0\", \"y1\"]\ndisturbance_noise = 1.0\nstate_noise = 1e-3\n"
    } else {
        "kind = \"lqr\"\n"
    };
    // Half the LQG cases read noisy sensors (drawn last: the other cases stay as they were).
    let scenario = if lqg && g.next() < 0.5 {
        let noise = format!(
            "sensor_noise = {{ y0 = {:e}, y1 = {:e} }}\n",
            g.range(0.01, 0.2),
            g.range(0.01, 0.2)
        );
        let name_end = scenario.find("\"\n").expect("name line") + 2;
        format!("{}{noise}{}", &scenario[..name_end], &scenario[name_end..])
    } else {
        scenario
    };
    // Half the LQG cases start away from trim (drawn after the noise, so the other cases stay
    // as they were): the predictor starts at the true state, in its own coordinates.
    let scenario = if lqg && g.next() < 0.5 {
        let initial = format!("initial = {{ x0 = {:e} }}\n", g.range(-1.0, 1.0));
        let name_end = scenario.find("\"\n").expect("name line") + 2;
        format!("{}{initial}{}", &scenario[..name_end], &scenario[name_end..])
    } else {
        scenario
    };
    // An MPC with gust preview and delay compensation beside the law, its loop delayed by the
    // du periods it compensates (drawn last: the other draws stay as they were).
    let du = g.int(0, 2);
    let hold = g.next() < 0.5;
    let period_steps = (period / dt).round() as usize;
    let mpc_estimator = if lqg {
        "measured = [\"y0\", \"y1\"]\ndisturbance_noise = 1.0\nstate_noise = 1e-3\n"
    } else {
        ""
    };
    let mpc = format!(
        "[[controller]]\nname = \"mpc\"\nkind = \"mpc\"\nsample_time_s = {period}\n\
         prediction_horizon = 6\ncontrol_horizon = 4\nterminal = \"lqr\"\n\
         after_control_horizon = \"lqr\"\nconstrained = false\npreview = {}\n\
         delay_compensation = {du}\ndelay_steps = {}\nq = [{}]\nr = [{}]\n{mpc_estimator}",
        if hold { "\"hold\"" } else { "true" },
        du * period_steps,
        q.join(", "),
        r.join(", ")
    );
    // Half the turbulence cases are a frozen field on both stations at the model's airspeed
    // (`w2` sees it 25 m later, in whole steps; the MPC previews it), drawn last.
    let scenario = if g.next() < 0.5 && scenario.contains("dryden") {
        scenario.replace("channel = \"w\"\n", "").replace("airspeed_m_s = 100.0\n", "")
    } else {
        scenario
    };
    let metrics = "\"peak:y0\", \"rms:y1\", \"max:cmd:u0\", \"min:u0\", \"overshoot:y0\", \"settling_time:y0\", \"peak_time:y1\", \"saturation_fraction:u0\"";
    let text = format!(
        r#"[study]
name = "random_{case}"
samples = 6
dt_s = {dt}
duration_s = 8.0
[plant]
file = "m.json"
[simulation]
delay_steps = {delay}
{scenario}
[[controller]]
name = "law"
{estimator}time = "continuous"
sample_time_s = {period}
q = [{}]
r = [{}]
{mpc}
[metrics]
list = [{metrics}]
"#,
        q.join(", "),
        r.join(", ")
    );
    common::parse_with_files(&format!("random_{case}.toml"), &text, &[("m.json", &model)])
        .unwrap_or_else(|e| panic!("random case {case}: {e}\n{text}\n{model}"))
}

/// The suite: every shipped study (with its QP laws when `qp_laws`) and `cases` randomised
/// loops.
fn conformance(
    choice: BackendChoice,
    precision: Precision,
    tol: &Tolerance,
    cases: u64,
    qp_laws: bool,
) {
    let mut studies = shipped(qp_laws);
    if qp_laws {
        let qp = |s: &Study| {
            s.controllers
                .iter()
                .filter(|c| matches!(&c.law, LawSpec::Mpc(m) if m.constrained))
                .count()
        };
        assert!(studies.iter().map(qp).sum::<usize>() >= 3, "the shipped QP laws are compared");
    }
    studies.extend((0..cases).map(random_case));
    let noisy = studies.iter().filter(|s| s.scenarios.iter().any(|c| !c.sensor_noise.is_empty()));
    assert!(cases < 24 || noisy.count() >= 2, "fewer than two randomised loops with sensor noise");
    let offset = studies.iter().filter(|s| {
        s.controllers.iter().any(|c| matches!(c.estimator, EstimatorSpec::Kalman(_)))
            && s.scenarios.iter().any(|c| !c.initial.is_empty())
    });
    assert!(cases < 24 || offset.count() >= 2, "fewer than two LQG loops starting off trim");
    let field = studies.iter().filter(|s| {
        s.scenarios.iter().any(|c| c.turbulence.as_ref().is_some_and(|t| t.channel.is_none()))
    });
    assert!(cases < 24 || field.count() >= 2, "fewer than two randomised turbulence fields");
    let mut total = 0;
    let mut bad = Vec::new();
    let mut worst: Vec<(String, f64)> = Vec::new();
    for s in &studies {
        let (n, b, w) = compare(s, choice, precision, tol);
        total += n;
        bad.extend(b);
        for (kind, d) in w {
            match worst.iter_mut().find(|(k, _)| *k == kind) {
                Some((_, x)) => *x = x.max(d),
                None => worst.push((kind, d)),
            }
        }
    }
    // The measured deviations, for the tolerance comments (`--nocapture` shows them).
    for (kind, d) in &worst {
        println!("{choice:?}/{precision:?}: worst {kind} deviation {d:.3e} of its scale");
    }
    let statuses: Vec<&str> = SampleStatus::ALL.iter().map(|s| s.as_str()).collect();
    assert!(
        bad.is_empty(),
        "{} of {total} (sample, controller) runs differ ({statuses:?}):\n{}",
        bad.len(),
        bad.iter().take(40).cloned().collect::<Vec<_>>().join("\n")
    );
    assert!(total >= 100 + 6 * cases as usize, "the suite compared only {total} runs");
}

#[test]
fn scalar_reference_conforms_to_itself() {
    conformance(BackendChoice::CpuScalar, Precision::F64, &F64_EXACT, 4, false);
}

#[test]
fn batched_f64_equals_the_scalar_reference_bit_for_bit() {
    conformance(BackendChoice::Cpu, Precision::F64, &F64_EXACT, 24, true);
}

#[test]
fn batched_f32_is_within_the_stated_tolerances() {
    conformance(BackendChoice::Cpu, Precision::F32, &F32, 24, false);
}

/// f64 on the GPU: the same operations in the same order as the batched CPU kernel, so
/// every metric should match to rounding; the only different arithmetic is the turbulence
/// noise's `ln` (hand-built from + − × ÷, a few ulps from the CPU's) and whatever
/// contraction the driver applies. Tolerance 1e-12 of the metric's scale, statuses identical.
fn gpu_f64_rel(_kind: MetricKind) -> f64 {
    1e-12
}

const GPU_F64: Tolerance = Tolerance { rel: gpu_f64_rel, rho_band: 0.0 };

/// Random loops for the GPU runs: fewer than the CPU's 24, because llvmpipe (CI's adapter)
/// runs the kernel a few hundred steps per dispatch at a few Msample-steps/s.
const GPU_CASES: u64 = 8;

#[test]
fn gpu_f32_is_within_the_stated_tolerances() {
    if common::gpu_or_skip("gpu_f32_is_within_the_stated_tolerances").is_none() {
        return;
    }
    conformance(BackendChoice::Gpu, Precision::F32, &F32, GPU_CASES, false);
}

#[test]
fn gpu_f64_is_within_1e_12_of_the_reference() {
    let Some(ctx) = common::gpu_or_skip("gpu_f64_is_within_1e_12_of_the_reference") else {
        return;
    };
    if !ctx.supports_f64() {
        println!("skipped: adapter `{}` has no SHADER_F64", ctx.adapter().name);
        return;
    }
    drop(ctx);
    conformance(BackendChoice::Gpu, Precision::F64, &GPU_F64, GPU_CASES, true);
}

/// The Citation plant (limits on) closed by `ctrl`, one sample per initial altitude in `h0`,
/// on the batched f64 kernel's lanes: peak and RMS of the altitude and the elevator command.
fn citation_lanes(ctrl: control::Controller, dt: f64, steps: usize, h0: &[f64]) -> Plan {
    let plant = common::citation();
    let signals = SignalSet::of(&plant);
    let ctrl = Arc::new(ctrl);
    let source = FixedSource {
        variants: vec![Variant {
            params: vec![],
            plant: plant.model.discretise(dt).expect("zoh"),
            actuation: plant.actuation.clone(),
            reference_inputs: vec![],
            field: Default::default(),
            designs: vec![ctrl.clone()],
        }],
        scenarios: h0
            .iter()
            .map(|&h| {
                Arc::new(Scenario {
                    name: format!("h0 = {h}"),
                    x0: DVector::from_vec(vec![2.0, 1.0, 0.0, 0.01, h]),
                    reference: vec![],
                    gust: None,
                    turbulence: None,
                    sensor_noise: None,
                })
            })
            .collect(),
        samples: (0..h0.len()).map(|scenario| Sample { variant: 0, scenario }).collect(),
    };
    let metric = |kind, name: &str| MetricSpec {
        name: name.to_string(),
        kind,
        signal: signals.index(name).expect("signal"),
        limits: None,
    };
    let metrics = vec![
        metric(MetricKind::Peak, "h"),
        metric(MetricKind::Rms, "h"),
        metric(MetricKind::Peak, "cmd:de"),
        metric(MetricKind::Rms, "cmd:de"),
    ];
    Plan::fixed(
        SimSettings { dt_s: dt, steps, ..SimSettings::default() },
        source,
        vec![ControllerSet { name: ctrl.name.clone(), nominal: ctrl.clone() }],
        signals,
        metrics,
    )
}

/// Outcomes equal in every bit (NaN metrics included) and in their QP counters; the evidence
/// by its shortest round-trip printing (its NaN fields are not `==`).
fn same_bits(a: &SampleOutcome, b: &SampleOutcome) -> bool {
    a.status == b.status
        && format!("{:?}", a.evidence) == format!("{:?}", b.evidence)
        && a.limited == b.limited
        && a.qp == b.qp
        && a.spectral_radius.to_bits() == b.spectral_radius.to_bits()
        && a.metrics.len() == b.metrics.len()
        && a.metrics.iter().zip(&b.metrics).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// The Citation MPC of these tests (every 10 steps, N = 20, N_c = 5, full state), as a `Qp`
/// law when `constrained`, else as its unconstrained `Affine` law.
fn citation_mpc(constrained: bool) -> ControllerSpec {
    ControllerSpec {
        name: "mpc".into(),
        period_steps: 10,
        estimator: EstimatorSpec::FullState,
        law: LawSpec::Mpc(MpcSettings {
            q_outputs: vec![],
            prediction_horizon: 20,
            control_horizon: 5,
            q: common::diag(&[1.0, 50.0, 10.0, 1.0, 1.0]),
            r: common::diag(&[1e4]),
            terminal: Terminal::Lqr,
            after: AfterHorizon::Hold,
            constrained,
            preview: false,
            preview_hold: false,
            delay_compensation: 0,
        }),
        delay_steps: None,
    }
}

#[test]
fn batched_lane_whose_qp_fails_holds_its_command_like_the_reference() {
    // The Citation MPC (|δe| ≤ 0.5 rad on every move) with two rows more, |m₁| ≤ T − h: the
    // QP is infeasible while the altitude h is above T = −10 m, Clarabel certifies it, the
    // step fails and the lane holds its previous command. The lanes start at different
    // altitudes, so they fail at different ticks; the lane starting above T fails from its
    // first tick (holding 0). Each lane must equal the scalar reference in every bit,
    // counters included, and a failed tick must leave the command as it was.
    let plant = common::citation();
    let dt = 0.05;
    let spec = citation_mpc(true);
    let mut ctrl = control::design(&spec, &plant, dt).expect("design");
    let ceiling = -10.0;
    let Law::Qp(q) = &mut ctrl.law else { panic!("a constrained MPC is a QP law") };
    let (nc, nm, ntheta) = (q.g.nrows(), q.g.ncols(), q.s.ncols());
    q.g = q.g.clone().insert_rows(nc, 2, 0.0);
    q.g[(nc, 0)] = 1.0;
    q.g[(nc + 1, 0)] = -1.0;
    q.w = q.w.clone().insert_rows(nc, 2, ceiling);
    // θ = [x̂; x_ref; w; u_prev]: x̂'s h (state 4) enters both bounds with −1.
    q.s = q.s.clone().insert_rows(nc, 2, 0.0);
    q.s[(nc, 4)] = -1.0;
    q.s[(nc + 1, 4)] = -1.0;
    assert!(nm >= 1 && ntheta > 4);
    let h0 = [-20.0, -14.0, -30.0, -5.0, -12.0];
    let plan = citation_lanes(ctrl, dt, 1200, &h0);
    let n = h0.len();
    let batched = BatchedBackend { precision: Precision::F64, qp: QpSettings::default() };
    let reference = CpuBackend::default();
    let a = reference.simulate(&plan, &[0], &NoProgress).expect("reference");
    let b = batched.simulate(&plan, &[0], &NoProgress).expect("batched");
    assert_eq!(b.runs[0].len(), n);
    for (s, (x, y)) in a.runs[0].iter().zip(&b.runs[0]).enumerate() {
        assert!(same_bits(x, y), "sample {s} (h0 = {}): {x:?}\nvs {y:?}", h0[s]);
        assert!(x.qp.failures > 0, "sample {s}: the QP must fail somewhere: {:?}", x.qp);
    }
    assert_eq!(a.solve_times[0].clarabel.count(), b.solve_times[0].clarabel.count());
    // Command histories, every step: the batched lane's equal the reference's, and on every
    // tick whose QP is empty (h above the ceiling) the command is the one held before it.
    let steps = plan.settings.steps;
    let (h, cmd) =
        (plan.signals.index("h").expect("h"), plan.signals.index("cmd:de").expect("cmd"));
    for s in 0..n {
        let (_, ta) = reference.trajectory(&plan, s, 0, steps).expect("reference");
        let (_, tb) = batched.trajectory(&plan, s, 0, steps).expect("batched");
        assert_eq!(ta.stride, 1, "every step recorded");
        for (sa, sb) in ta.signals.iter().zip(&tb.signals) {
            assert!(sa.iter().zip(sb).all(|(x, y)| x.to_bits() == y.to_bits()), "sample {s}");
        }
        let u = &tb.signals[cmd];
        let mut held = 0;
        for k in (0..u.len()).step_by(10) {
            if tb.signals[h][k] > ceiling + 1e-6 {
                let before = if k == 0 { 0.0 } else { u[k - 1] };
                assert_eq!(u[k].to_bits(), before.to_bits(), "sample {s}, step {k}: not held");
                held += 1;
            }
        }
        assert!(held > 0, "sample {s}: no tick above the ceiling");
    }
}

#[test]
fn batched_runs_without_verdict_tracks_equal_runs_with_them() {
    // The Citation MPC as an unconstrained (affine) law, limits on: lanes starting far below
    // the reference altitude saturate the elevator (the tracks judge them), near ones do not
    // (ρ judges). A group runs first without tracks and runs again, with them, the samples
    // that need them; every outcome must be the tracked run's in every bit, in f64 and f32,
    // both for a mixed group and for one whose every sample is limited (which stops early).
    let plant = common::citation();
    let dt = 0.05;
    let spec = citation_mpc(false);
    let ctrl = control::design(&spec, &plant, dt).expect("design");
    assert!(matches!(ctrl.law, Law::Affine(_)));
    let h0 = [-1.0, -2500.0, -0.5, -2.0, -4000.0, -0.1];
    let plan = citation_lanes(ctrl, dt, 1200, &h0);
    let n = h0.len();
    let block = squall::sim::cpu::build_block(&plan, &[0], 0..n).expect("block");
    let loops: Vec<_> = block.loops.iter().map(|l| l[0].as_ref()).collect();
    let scenarios: Vec<_> = block.scenarios.iter().map(|s| s.as_ref()).collect();
    for f32 in [false, true] {
        let mut times = squall::sim::SolveTimes::new();
        let run = |l: &[_], s: &[_], times: &mut _| {
            batched::run_samples(f32, &plan, l, s, &[], None, times, None).0
        };
        let tracked = run(&loops, &scenarios, &mut times);
        let limited: Vec<usize> = (0..n).filter(|&s| tracked[s].limited).collect();
        assert!(
            !limited.is_empty() && limited.len() < n,
            "f32 {f32}: a mix of limited and linear samples: {limited:?}"
        );
        for first_tracked in [false, true] {
            let (o, needed) =
                batched::run_samples_untracked(f32, &plan, &loops, &scenarios, &[], first_tracked);
            assert_eq!(needed, limited.len(), "f32 {f32}, tracked {first_tracked}");
            for (s, (x, y)) in tracked.iter().zip(&o).enumerate() {
                assert!(same_bits(x, y), "f32 {f32}, sample {s}: {x:?}\nvs {y:?}");
            }
        }
        // Every sample limited: the run without tracks stops early and all run again.
        let (l, s): (Vec<_>, Vec<_>) = limited.iter().map(|&i| (loops[i], scenarios[i])).unzip();
        let all = run(&l, &s, &mut times);
        let (o, needed) = batched::run_samples_untracked(f32, &plan, &l, &s, &[], false);
        assert_eq!(needed, l.len());
        for (i, (x, y)) in all.iter().zip(&o).enumerate() {
            assert!(same_bits(x, y), "f32 {f32}, limited sample {i}: {x:?}\nvs {y:?}");
            assert!(!matches!(x.status, SampleStatus::Stable | SampleStatus::Unstable));
        }
    }
}
