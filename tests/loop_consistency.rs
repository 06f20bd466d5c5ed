//! The simulated loop and the exact stability analysis describe the same system: with no
//! limiter active, the CPU step function's states at controller-period boundaries equal
//! powers of the monodromy matrix applied to the initial loop state — for a Kalman-based law,
//! a multi-rate controller and a transport delay together. And a QP law whose constraints
//! never bind reproduces its unconstrained affine law.

mod common;

use std::sync::Arc;

use common::diag;

use nalgebra::DVector;
use squall::control::{
    self, AfterHorizon, ControllerSpec, EstimatorSpec, KalmanSettings, Law, LawSpec, LqrTime,
    MpcSettings, Terminal,
};
use squall::model::Plant;
use squall::sim::cpu::CpuBackend;
use squall::sim::{
    Backend, ControllerSet, FixedSource, MetricKind, MetricSpec, NoProgress, Plan, Sample,
    Scenario, SignalSet, SimSettings, Variant, stability,
};

fn citation() -> Plant {
    let mut p = common::citation();
    // Limits off: this test is about the linear loop.
    p.actuation.lower = vec![f64::NEG_INFINITY];
    p.actuation.upper = vec![f64::INFINITY];
    p
}

fn plan_for(
    plant: &Plant,
    ctrls: Vec<control::Controller>,
    dt: f64,
    steps: usize,
    delay: usize,
    x0: DVector<f64>,
) -> Plan {
    let signals = SignalSet::of(plant);
    let ctrls: Vec<Arc<control::Controller>> = ctrls.into_iter().map(Arc::new).collect();
    let source = FixedSource {
        variants: vec![Variant {
            params: vec![],
            plant: plant.model.discretise(dt).expect("zoh"),
            actuation: plant.actuation.clone(),
            reference_inputs: vec![],
            field: Default::default(),
            designs: ctrls.clone(),
        }],
        scenarios: vec![Arc::new(Scenario {
            name: "ic".into(),
            x0,
            reference: vec![],
            gust: None,
            turbulence: None,
            sensor_noise: None,
        })],
        samples: vec![Sample { variant: 0, scenario: 0 }],
    };
    let metrics = vec![MetricSpec {
        name: "peak:h".into(),
        kind: MetricKind::Peak,
        signal: signals.index("h").expect("h"),
        limits: None,
    }];
    Plan::fixed(
        SimSettings { dt_s: dt, steps, delay_steps: delay, ..SimSettings::default() },
        source,
        ctrls.iter().map(|c| ControllerSet { name: c.name.clone(), nominal: c.clone() }).collect(),
        signals,
        metrics,
    )
}

#[test]
fn simulated_states_follow_the_monodromy_matrix() {
    let plant = citation();
    let (dt, period, delay) = (0.05, 3, 2);
    let spec = ControllerSpec {
        name: "lqg".into(),
        period_steps: period,
        estimator: EstimatorSpec::Kalman(KalmanSettings {
            measured: vec!["h".into(), "q".into(), "theta".into()],
            disturbance_noise: 1.0,
            state_noise: 1e-4,
            sensor_noise: 1e-3,
        }),
        law: LawSpec::Lqr {
            time: LqrTime::Discrete,
            q: diag(&[1.0, 50.0, 10.0, 1.0, 1.0]),
            r: diag(&[1e4]),
            q_outputs: vec![],
        },
    };
    let ctrl = control::design(&spec, &plant, dt).expect("design");
    let x0 = DVector::from_vec(vec![1.0, -0.5, 0.01, 0.02, 10.0]);
    let periods = 40;
    let plan = plan_for(&plant, vec![ctrl], dt, periods * period + 1, delay, x0.clone());
    let m = stability::monodromy(
        &plan.source.variant(0).expect("variant"),
        &plan.controllers[0].nominal,
        delay,
    );
    let steps = plan.settings.steps;
    let (_, traj) = CpuBackend::default().trajectory(&plan, 0, 0, steps).expect("simulate");
    // Loop state z = [x; x̂; u_hold; delay line]; the estimator starts at x0, u and the line at 0.
    let nz = m.nrows();
    let mut z = DVector::zeros(nz);
    z.rows_mut(0, 5).copy_from(&x0);
    z.rows_mut(5, 5).copy_from(&x0);
    let h = plan.signals.index("h").expect("h");
    let theta = plan.signals.index("theta").expect("theta");
    for k in 0..=periods {
        let step = k * period;
        for (sig, state) in [(h, 4), (theta, 3)] {
            let sim = traj.signals[sig][step];
            let lin = z[state];
            assert!(
                (sim - lin).abs() <= 1e-9 * (1.0 + lin.abs()),
                "period {k}: signal {sig} {sim} vs monodromy {lin}"
            );
        }
        z = &m * z;
    }
}

#[test]
fn multirate_monodromy_matches_the_lifted_closed_form() {
    // State feedback held for p steps: x ← (A^p − Γ_p K) x with Γ_p = Σ_{j<p} A^j B; the
    // loop state [x; u_hold] adds only zero eigenvalues.
    let plant = citation();
    let (dt, p) = (0.02, 5);
    let spec = ControllerSpec {
        name: "lqr".into(),
        period_steps: p,
        estimator: EstimatorSpec::FullState,
        law: LawSpec::Lqr {
            time: LqrTime::Discrete,
            q: diag(&[1.0, 50.0, 10.0, 1.0, 1.0]),
            r: diag(&[1e4]),
            q_outputs: vec![],
        },
    };
    let ctrl = control::design(&spec, &plant, dt).expect("design");
    let k = ctrl.state_gain.clone().expect("gain");
    let d = plant.model.discretise(dt).expect("zoh");
    let (ap, gp) = squall::linalg::zoh_sum(&d.a, &d.b, p);
    let lifted = &ap - &gp * &k;
    let want = squall::linalg::spectral_radius(&lifted);
    let plan = plan_for(&plant, vec![ctrl], dt, 10, 0, DVector::zeros(5));
    let variant = plan.source.variant(0).expect("variant");
    let got = stability::spectral_radius(&variant, &plan.controllers[0].nominal, 0);
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
}

#[test]
fn qp_law_with_inactive_constraints_reproduces_the_affine_law() {
    // Wide limits: the constrained MPC never touches them, so Clarabel's solution is the
    // unconstrained optimum and the whole run must agree with the affine law to solver
    // tolerance.
    let mut plant = citation();
    plant.actuation.lower = vec![-50.0];
    plant.actuation.upper = vec![50.0];
    let dt = 0.05;
    let mpc = |constrained| ControllerSpec {
        name: if constrained { "qp".into() } else { "affine".into() },
        period_steps: 10,
        estimator: EstimatorSpec::FullState,
        law: LawSpec::Mpc(MpcSettings {
            q_outputs: vec![],
            prediction_horizon: 20,
            control_horizon: 5,
            q: diag(&[1.0, 50.0, 10.0, 1.0, 1.0]),
            r: diag(&[1e4]),
            terminal: Terminal::Lqr,
            after: AfterHorizon::Hold,
            constrained,
        }),
    };
    let qp = control::design(&mpc(true), &plant, dt).expect("qp");
    let aff = control::design(&mpc(false), &plant, dt).expect("affine");
    assert!(matches!(qp.law, Law::Qp(_)) && matches!(aff.law, Law::Affine(_)));
    let x0 = DVector::from_vec(vec![2.0, 1.0, 0.0, 0.01, -20.0]);
    let plan = plan_for(&plant, vec![qp, aff], dt, 1200, 0, x0);
    let out = CpuBackend::default().simulate(&plan, &[0, 1], &NoProgress).expect("simulate");
    let (a, b) = (out.runs[0][0].metrics[0], out.runs[1][0].metrics[0]);
    assert!((a - b).abs() < 1e-5 * b.abs(), "QP {a} vs affine {b}");
    assert_eq!(out.runs[0][0].qp.failures, 0);
    assert_eq!(out.runs[0][0].qp.solves, 120);
}
