//! Verdicts on real loops: the shipped Citation `mpc_fast` limit cycles exactly where its
//! unconstrained law is unstable (on the study's first 64 samples every one whose
//! unconstrained law has ρ > 1 rides a ±0.5 rad, 5 Hz bang-bang cycle, any with ρ just below 1
//! is still decaying at 250 s, and the rest settle), a slow exponential divergence far below
//! any absolute bound, a fast one stopped at its own scale, and a QP law riding its limit.
//!
//! The count of ρ > 1 samples depends on the draws, so the test checks the rule and that the
//! count is a real share (about a third), not a number: under the former Philox-4x64 draws it
//! was 20, which an independent re-implementation of that loop matched; under Philox-4x32 it
//! is 21, none of the 64 falls in (0.9995, 1) (the converging status is also checked on the
//! minimal study below), and one, ρ = 1.0025, grows slowly enough to reach the limit only
//! for the last 37 % of the run.

mod common;

use std::sync::Arc;

use squall::run::{self, Quiet, Results, RunOptions};
use squall::sim::{BackendChoice, Precision, Reason, SampleStatus};

fn metric(r: &Results, name: &str) -> usize {
    r.metrics.iter().position(|m| m.name == name).unwrap_or_else(|| panic!("no metric {name}"))
}

/// The shipped Citation study with only its `mpc_fast` controller.
fn only_mpc_fast(mut study: squall::study::Study) -> squall::study::Study {
    study.controllers.retain(|c| c.name == "mpc_fast");
    study.claims.clear();
    study.criteria.clear();
    study
}

fn run_samples(study: squall::study::Study, samples: usize) -> Results {
    run::run(
        Arc::new(study),
        &RunOptions { samples: Some(samples), ..RunOptions::default() },
        &Quiet,
    )
    .expect("run")
}

#[test]
fn citation_mpc_fast_limit_cycles_exactly_where_its_unconstrained_law_is_unstable() {
    let r = run_samples(only_mpc_fast(common::shipped_study("citation_altitude.toml")), 64);
    let runs = &r.outcomes.runs[0];
    let limit = metric(&r, "limit_fraction:de");
    let sat = metric(&r, "saturation_fraction:de");
    let mut cycles = 0;
    for (i, o) in runs.iter().enumerate() {
        let rho = o.spectral_radius;
        if rho > 1.0 {
            cycles += 1;
            assert_eq!(
                o.status,
                SampleStatus::LimitCycle,
                "sample {i}, ρ = {rho}: {:?}",
                o.evidence
            );
            // The elevator command itself decides: 5 Hz over the last 25 s.
            let ev = o.evidence;
            let nx = r.study.nominal_plant.model.nx();
            assert_eq!(ev.signal, Some(nx), "sample {i}: decided by cmd:de, {ev:?}");
            assert!((ev.cycles - 125.0).abs() <= 1.0, "sample {i}: {} cycles", ev.cycles);
            assert!((ev.ratio - 1.0).abs() < 0.02, "sample {i}: ratio {}", ev.ratio);
            // It rides the ±0.5 rad limit (the QP, not the limiter, enforces it), and reaches it
            // the sooner the faster the law diverges: a marginal ρ takes most of the run to grow
            // there (ρ = 1.0025: the last 37 %), ρ > 1.1 rides it for over 80 % of the run (the
            // bang-bang steps in transition keep the share below 1).
            let at = o.metrics[limit];
            assert!(at > 0.3, "sample {i}, ρ = {rho}: at the limit {at}");
            assert!(rho < 1.1 || at > 0.8, "sample {i}, ρ = {rho}: at the limit {at}");
            assert!(o.metrics[sat] < 1e-3, "sample {i}: the limiter clipped {}", o.metrics[sat]);
        } else if rho > 0.9995 {
            assert_eq!(o.status, SampleStatus::Converging, "sample {i}, ρ = {rho}");
            assert!(o.evidence.ratio < 0.98 && o.evidence.ratio > 0.8, "{:?}", o.evidence);
        } else {
            assert_eq!(o.status, SampleStatus::Settled, "sample {i}, ρ = {rho}: {:?}", o.evidence);
        }
    }
    // About a third of the samples make the unconstrained law unstable (21 with these draws).
    assert!(cycles >= 10, "only {cycles} samples with ρ > 1");
    let c = &r.controllers[0];
    assert_eq!(c.stability.failures, cycles);
    let lc = c.stability.by_status.iter().find(|s| s.status == SampleStatus::LimitCycle);
    let lc = lc.expect("a limit-cycle count");
    let share = cycles as f64 / 64.0;
    assert!(lc.failure && lc.count == cycles && lc.ci95.0 < share && lc.ci95.1 > share);
    // The worst failing sample is shown first, then the worst by each metric.
    assert!(matches!(
        c.worst.first().map(|w| w.by),
        Some(run::WorstBy::Failure(SampleStatus::LimitCycle))
    ));
    // (metrics equal on every sample, like saturation_fraction:de here, have no worst sample)
    let varying = c.metrics.iter().filter(|m| m.summary.max > m.summary.min).count();
    assert_eq!(c.worst.len(), 1 + varying);
    assert!(varying >= 5, "{varying}");
}

/// A one-state unstable plant x' = a x + u, |u| ≤ 0.1, under an LQR that saturates from
/// x0 = 10 (it asks for more than the limit can give: a·x0 > 0.1), so the loop is nonlinear
/// and judged by simulation.
fn unstable_saturated(a: f64, duration_s: f64) -> Results {
    let model = format!(
        r#"{{"continuous": true, "A": [[{a}]], "B": [[1.0]], "C": [[1.0]], "states": ["x"],
            "inputs": ["u"], "outputs": ["y"], "input_limits": {{"u": [-0.1, 0.1]}}}}"#
    );
    let text = format!(
        r#"[study]
name = "unstable"
samples = 1
dt_s = 0.01
duration_s = {duration_s}
[plant]
file = "m.json"
[[scenario]]
name = "offset"
initial = {{ x = 10.0 }}
[[controller]]
name = "lqr"
kind = "lqr"
q = [1.0]
r = [1.0]
[metrics]
list = ["peak:y", "limit_fraction:u", "saturation_fraction:u"]
"#
    );
    let study =
        common::parse_with_files("unstable.toml", &text, &[("m.json", &model)]).expect("study");
    run::run(Arc::new(study), &RunOptions::default(), &Quiet).expect("run")
}

#[test]
fn a_slow_exponential_divergence_far_below_any_bound_is_diverged() {
    // x = 5 + 5 e^{0.02 t}: 747 at 250 s, 57× its scale (its value at the end of the scale
    // phase, 10% of the window: 5 + 5 e^{0.5} = 13.2) — far below 1000× and any absolute
    // bound, but growing by e^{0.02·25} = 1.65 from one judged segment to the next.
    let r = unstable_saturated(0.02, 250.0);
    let o = &r.controllers[0].nominal[0].outcome;
    assert_eq!(o.status, SampleStatus::Diverged, "{:?}", o.evidence);
    assert_eq!(o.evidence.reason, Reason::Growing);
    assert!((o.evidence.ratio - (0.02f64 * 25.0).exp()).abs() < 0.01, "{:?}", o.evidence);
    let peak = o.metrics[metric(&r, "peak:y")];
    let expect = 5.0 + 5.0 * (0.02f64 * 249.99).exp();
    assert!((peak - expect).abs() < 0.05 * expect, "peak {peak} vs {expect}");
    assert!(peak < 1e4, "far below 1000× its scale");
    assert!(o.spectral_radius < 1.0, "the unconstrained loop is stable; saturation is not");
    assert_eq!(r.controllers[0].stability.failures, 1);
}

#[test]
fn a_fast_divergence_stops_when_the_state_leaves_its_own_scale() {
    // x = 2 + 8 e^{0.05 t}. Its scale is its largest error up to the end of the scale phase
    // (10% of the window after the excitation, here 25 s): σ = 2 + 8 e^{1.25}; it passes
    // 1000 σ at t = ln((1000 σ − 2)/8)/0.05 = 164.5 s.
    let r = unstable_saturated(0.05, 250.0);
    let o = &r.controllers[0].nominal[0].outcome;
    assert_eq!((o.status, o.evidence.reason), (SampleStatus::Diverged, Reason::BeyondScale));
    let t = o.evidence.stopped_s.expect("stopped");
    let sigma = 2.0 + 8.0 * 1.25f64.exp();
    let expect = ((1000.0 * sigma - 2.0) / 8.0).ln() / 0.05;
    assert!((t - expect).abs() < 0.1, "stopped at {t}, expected {expect}");
    assert!(o.metrics[0].is_nan(), "the window was not simulated: no metrics");
}

#[test]
fn a_qp_law_riding_its_limit_is_at_the_limit_without_the_limiter_clipping() {
    // The nominal Citation `mpc_fast` run: its first moves ride −0.5 rad (QP-enforced, up
    // to solver tolerance inside the limit), then it settles.
    let r = run_samples(only_mpc_fast(common::shipped_study("citation_altitude.toml")), 1);
    let o = &r.controllers[0].nominal[0].outcome;
    assert_eq!(o.status, SampleStatus::Settled, "{:?}", o.evidence);
    let at = o.metrics[metric(&r, "limit_fraction:de")];
    let clipped = o.metrics[metric(&r, "saturation_fraction:de")];
    assert!(at > 0.0 && at < 0.05, "at the limit {at}");
    assert!(clipped < at / 10.0, "the limiter clipped {clipped} of the steps");
}

#[test]
fn a_study_may_choose_its_failure_set_and_the_report_says_so() {
    // The minimal study's MPC (R = 1e4, a 60 s window) is still converging at the end on
    // every sample: not a failure by default; a strict study counts it.
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/minimal.toml"),
    )
    .expect("study");
    let parse = |t: &str| squall::study::parse("m.toml", t, &squall::study::no_files);
    let default = run_samples(parse(&text).expect("parse"), 8);
    let strict = format!("{text}\n[verdict]\nfailures = [\"limit_cycle\", \"converging\"]\n");
    let custom = parse(&strict).expect("parse");
    assert!(custom.failures_custom);
    assert_eq!(custom.failures, vec![SampleStatus::LimitCycle, SampleStatus::Converging]);
    let r = run_samples(custom, 8);
    // Same samples, same statuses; only what counts changes.
    let statuses = |r: &Results| r.outcomes.runs[1].iter().map(|o| o.status).collect::<Vec<_>>();
    assert_eq!(statuses(&default), statuses(&r));
    assert!(statuses(&r).iter().all(|s| *s == SampleStatus::Converging), "{:?}", statuses(&r));
    assert_eq!(default.controllers[1].stability.failures, 0);
    assert_eq!(r.controllers[1].stability.failures, 8);
    let md = squall::report::markdown::report(&r);
    assert!(md.contains("**limit_cycle, converging**"), "{md}");
    assert!(md.contains("chosen by the study's `[verdict] failures`"), "{md}");
    let bad = format!("{text}\n[verdict]\nfailures = [\"settled\"]\n");
    let e = parse(&bad).err().expect("a success is not a failure mode");
    assert!(e.to_string().contains("verdict.failures[0]"), "{e}");
}

#[test]
fn a_user_controller_may_not_take_the_name_of_the_added_open_loop() {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/minimal.toml"),
    )
    .expect("study")
    .replace("name = \"lqr\"", "name = \"open_loop\"")
    .replace("\"rms:h\"]", "\"rms:h\", \"reduction_peak:h\"]");
    let e = squall::study::parse("m.toml", &text, &squall::study::no_files).err().expect("err");
    let msg = e.to_string();
    assert!(msg.contains("controller[0].name") && msg.contains("another name"), "{msg}");
    assert!(msg.starts_with("m.toml:27:"), "names the line: {msg}");
}

#[test]
fn overflow_bound_and_scale_stops_agree_with_the_reference_lane_by_lane() {
    // x' = 3000 x + u (e^30 ≈ 1.07e13 per 10 ms step) under a discrete LQR, stable (ρ < 1)
    // but |u| ≤ 0.1, so any |x| beyond about 0.1 / 3000 grows as the open loop does; |x| ≤
    // 1e300 as the absolute bound; four initial states flown side by side in the batched
    // kernel's lanes (one plant):
    // 0 stays 0; 1e270 passes 1.2e296 and then overflows to +∞ in one step (non-finite);
    // 1e275 passes the bound at its second step (1.2e301); 1 is 3.9e261 at the end of its
    // scale phase (20 steps) and leaves 1000× that scale the step after (4.2e274, within the
    // bound). The batched f64 kernel must stop each lane at the reference's step with its
    // reason; f32 lanes (1e270 is +∞ there from the start) must give the same statuses.
    let model = r#"{"continuous": true, "A": [[3000.0]], "B": [[1.0]], "C": [[1.0]],
        "states": ["x"], "inputs": ["u"], "outputs": ["y"], "input_limits": {"u": [-0.1, 0.1]}}"#;
    let mut text = String::from(
        "[study]\nname = \"overflow\"\nsamples = 1\ndt_s = 0.01\nduration_s = 2.0\n\
         [plant]\nfile = \"m.json\"\n[verdict]\ndivergence_bound = 1e300\n\
         [[controller]]\nname = \"lqr\"\nkind = \"lqr\"\ntime = \"discrete\"\nq = [1.0]\nr = [1.0]\n\
         [metrics]\nlist = [\"peak:y\"]\n",
    );
    for (name, x0) in [("zero", "0.0"), ("overflow", "1e270"), ("bound", "1e275"), ("scale", "1.0")]
    {
        text.push_str(&format!("[[scenario]]\nname = \"{name}\"\ninitial = {{ x = {x0} }}\n"));
    }
    let study =
        common::parse_with_files("overflow.toml", &text, &[("m.json", model)]).expect("study");
    let study = Arc::new(study);
    let on = |backend, precision| {
        let opts = RunOptions { backend, precision, ..RunOptions::default() };
        run::run(study.clone(), &opts, &Quiet).expect("run")
    };
    let reference = on(BackendChoice::CpuScalar, None);
    let batched = on(BackendChoice::Cpu, Some(Precision::F64));
    let f32_lanes = on(BackendChoice::Cpu, Some(Precision::F32));
    // The Monte Carlo runs (the four scenarios of the one sample, grouped on one plant: the
    // batched kernel's lanes) and the nominal runs (one lane each, recorded).
    let lanes = |r: &Results, s: usize| r.outcomes.runs[0][s].clone();
    let nominal = |r: &Results, s: usize| r.controllers[0].nominal[s].outcome.clone();
    let want =
        [None, Some(Reason::NonFinite), Some(Reason::BeyondBound), Some(Reason::BeyondScale)];
    assert_eq!(batched.outcomes.runs[0].len(), want.len());
    for (s, reason) in want.iter().enumerate() {
        let a = lanes(&reference, s);
        match reason {
            Some(r) => {
                assert_eq!((a.status, a.evidence.reason), (SampleStatus::Diverged, *r), "{s}");
            }
            None => assert_ne!(a.status, SampleStatus::Diverged, "{s}: {:?}", a.evidence),
        }
        for (what, b) in [("lanes", lanes(&batched, s)), ("nominal", nominal(&batched, s))] {
            assert_eq!(a.status, b.status, "scenario {s}, {what}");
            let (ea, eb) = (format!("{:?}", a.evidence), format!("{:?}", b.evidence));
            assert_eq!(ea, eb, "scenario {s}, {what}");
            assert_eq!(a.metrics[0].to_bits(), b.metrics[0].to_bits(), "scenario {s}, {what}");
        }
        let c = lanes(&f32_lanes, s);
        assert_eq!(a.status, c.status, "scenario {s}, f32: {:?}", c.evidence);
    }
    // The stops: the overflow at step 3, the bound at step 2, the scale at step 21.
    let stop = |s: usize| lanes(&reference, s).evidence.stopped_s.expect("stopped");
    assert!((stop(1) - 0.03).abs() < 1e-9, "{}", stop(1));
    assert!((stop(2) - 0.02).abs() < 1e-9, "{}", stop(2));
    assert!((stop(3) - 0.21).abs() < 1e-9, "{}", stop(3));
}
