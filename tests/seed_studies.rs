//! The two seed studies end to end through the library (fewer samples than the shipped
//! files): the constraint claims of MODELS.md §3 and §5 must hold — MPC keeps |δe| ≤ 0.5 rad
//! and the per-rotor thrust limits by construction, the LQRs command beyond them.

mod common;

use std::sync::Arc;

use squall::run::{self, Quiet, Results, RunOptions};

fn run_study(file: &str, samples: usize) -> Results {
    let study = Arc::new(common::shipped_study(file));
    run::run(study, &RunOptions { samples: Some(samples), ..RunOptions::default() }, &Quiet)
        .expect("run")
}

fn metric(r: &Results, name: &str) -> usize {
    r.metrics.iter().position(|m| m.name == name).unwrap_or_else(|| panic!("no metric {name}"))
}

fn controller<'a>(r: &'a Results, name: &str) -> &'a run::ControllerResult {
    r.controllers.iter().find(|c| c.name == name).unwrap_or_else(|| panic!("no controller {name}"))
}

#[test]
fn citation_mpc_respects_the_elevator_limit_and_the_first_lqr_does_not() {
    let r = run_study("citation_altitude.toml", 4);
    let cmd = metric(&r, "peak:cmd:de");
    let sat = metric(&r, "saturation_fraction:de");
    let mpc = controller(&r, "mpc");
    // The polish applies the certified KKT point of the active set: the limit holds to
    // rounding, far inside 1e-6 rad (Clarabel's own tolerance is 1e-6, relative).
    assert!(
        mpc.metrics[cmd].summary.max <= 0.5 + 1e-6,
        "MPC commanded {}",
        mpc.metrics[cmd].summary.max
    );
    assert_eq!(mpc.qp.as_ref().expect("qp stats").failures, 0);
    // The faster MPC's constraint binds, and is still respected to solver tolerance.
    let fast = controller(&r, "mpc_fast");
    assert!(
        fast.metrics[cmd].summary.max <= 0.5 + 1e-6,
        "fast MPC commanded {}",
        fast.metrics[cmd].summary.max
    );
    assert!(fast.nominal[0].outcome.metrics[cmd] > 0.4999, "the fast MPC's limit should be active");
    let lqr = controller(&r, "lqr");
    for run in &lqr.nominal {
        assert!(run.outcome.metrics[cmd] > 0.5, "first LQR must command beyond ±0.5 rad");
        assert!(run.outcome.metrics[sat] > 0.0, "…and the elevator must saturate in simulation");
    }
    assert!(lqr.metrics[cmd].summary.min > 0.5, "on every sample");
    // The redesigned LQR stays within the limit (that was the point of the redesign).
    let red = controller(&r, "lqr_redesigned");
    assert!(red.nominal[0].outcome.metrics[cmd] < 0.5);
    assert!(r.criteria_met());
}

#[test]
fn hexacopter_mpc_respects_rotor_limits_and_lqr_does_not() {
    let r = run_study("hexacopter_rotor_limits.toml", 4);
    let excess = metric(&r, "peak:cmd:limit_excess");
    let mpc = controller(&r, "mpc");
    let lqr = controller(&r, "lqr");
    assert!(mpc.nominal[0].outcome.metrics[excess] <= 1e-6, "MPC rotor demand outside limits");
    assert!(lqr.nominal[0].outcome.metrics[excess] > 0.1, "LQR should demand beyond a rotor limit");
    // Applied thrusts never leave the limits (the limiter is in the loop for every law).
    let amax = metric(&r, "max:cmd:actuator_max");
    assert!(lqr.nominal[0].outcome.metrics[amax] > 1.7243, "LQR demands more than k_f·5500²");
    assert_eq!(mpc.qp.as_ref().expect("qp stats").failures, 0);
}
