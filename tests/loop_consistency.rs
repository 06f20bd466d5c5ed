//! The simulated loop and the exact stability analysis describe the same system: with no
//! limiter active, the CPU step function's states at controller-period boundaries equal
//! powers of the monodromy matrix applied to the initial loop state — for a Kalman-based law,
//! a multi-rate controller and a transport delay together. And a QP law whose constraints
//! never bind reproduces its unconstrained affine law; with the active-set polish its moves
//! and metrics do not depend on Clarabel's tolerance, and the unconstrained shortcut changes
//! nothing but the number of Clarabel calls.

mod common;

use std::sync::Arc;

use common::diag;

use nalgebra::DVector;
use squall::control::{
    self, AfterHorizon, ControllerSpec, Estimator, EstimatorSpec, KalmanSettings, Law, LawSpec,
    LqrTime, MpcSettings, Terminal,
};
use squall::model::Plant;
use squall::run::{self, Quiet, Results, RunOptions};
use squall::sim::cpu::CpuBackend;
use squall::sim::qp::QpSettings;
use squall::sim::{
    Backend, ControllerSet, FixedSource, LoopData, MetricKind, MetricSpec, NoProgress, Plan,
    Sample, SampleStatus, Scenario, SignalSet, SimSettings, Trajectory, Variant, stability,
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
    let variant = Variant {
        params: vec![],
        plant: plant.model.discretise(dt).expect("zoh"),
        actuation: plant.actuation.clone(),
        reference_inputs: vec![],
        field: Default::default(),
        designs: vec![],
    };
    plan_on(variant, SignalSet::of(plant), "h", ctrls, dt, steps, delay, x0)
}

/// One sample of `variant` from `x0` closed by each of `ctrls`, with the peak of `metric`.
#[allow(clippy::too_many_arguments, reason = "the plan's parts")]
fn plan_on(
    variant: Variant,
    signals: SignalSet,
    metric: &str,
    ctrls: Vec<control::Controller>,
    dt: f64,
    steps: usize,
    delay: usize,
    x0: DVector<f64>,
) -> Plan {
    let ctrls: Vec<Arc<control::Controller>> = ctrls.into_iter().map(Arc::new).collect();
    let source = FixedSource {
        variants: vec![Variant { designs: ctrls.clone(), ..variant }],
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
        name: format!("peak:{metric}"),
        kind: MetricKind::Peak,
        signal: signals.index(metric).expect("the metric's signal"),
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

/// A Kalman predictor of the Citation from h, q and θ.
fn kalman_h_q_theta() -> EstimatorSpec {
    EstimatorSpec::Kalman(KalmanSettings {
        measured: vec!["h".into(), "q".into(), "theta".into()],
        disturbance_noise: 1.0,
        state_noise: 1e-4,
        sensor_noise: 1e-3,
    })
}

/// A discrete LQG of the Citation from h, q and θ, solved every `period` steps.
fn citation_lqg(period: usize) -> ControllerSpec {
    ControllerSpec {
        name: "lqg".into(),
        period_steps: period,
        estimator: kalman_h_q_theta(),
        law: LawSpec::Lqr {
            time: LqrTime::Discrete,
            q: diag(&[1.0, 50.0, 10.0, 1.0, 1.0]),
            r: diag(&[1e4]),
            q_outputs: vec![],
        },
        delay_steps: None,
    }
}

#[test]
fn simulated_states_follow_the_monodromy_matrix() {
    let plant = citation();
    let (dt, period, delay) = (0.05, 3, 2);
    let ctrl = control::design(&citation_lqg(period), &plant, dt).expect("design");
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

/// `ctrl` with its Kalman predictor's modal form removed: the loop then runs the predictor
/// in physical coordinates.
fn physical(ctrl: &control::Controller) -> control::Controller {
    let mut c = ctrl.clone();
    match &mut c.estimator {
        Estimator::Kalman(k) => k.modal = None,
        Estimator::FullState => panic!("{} has no predictor", c.name),
    }
    c
}

/// Every signal of the modal run `a` within `bound` × that signal's largest |value| in the
/// physical run `b`, at every step.
fn assert_same_signals(name: &str, a: &Trajectory, b: &Trajectory, bound: f64) {
    for (sig, (sa, sb)) in a.signals.iter().zip(&b.signals).enumerate() {
        let scale = sb.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (k, (va, vb)) in sa.iter().zip(sb).enumerate() {
            assert!(
                (va - vb).abs() <= bound * scale,
                "{name}: signal {sig} step {k}: modal {va} vs physical {vb} (scale {scale}, \
                 bound {bound:e})"
            );
        }
    }
}

/// An affine law's Kalman predictor runs in modal coordinates (`LoopKalman`): x̂_m = V⁻¹ x̂,
/// a block-diagonal state matrix, the law's gain K_x V and the start V⁻¹ x0. Every signal of
/// the run equals the run of the same design in physical coordinates to rounding (and
/// `simulated_states_follow_the_monodromy_matrix` checks the modal run against the
/// physical monodromy).
#[test]
fn the_modal_predictor_flies_the_physical_predictors_loop() {
    let plant = citation();
    let (dt, delay) = (0.05, 2);
    let modal = control::design(&citation_lqg(1), &plant, dt).expect("design");
    let Estimator::Kalman(kf) = &modal.estimator else { panic!("an LQG") };
    let form = kf.modal.as_ref().expect("the Citation's internal model has a modal form");
    assert!(form.blocks.len() > 1, "block diagonal, not one block: {:?}", form.blocks);
    let phys = physical(&modal);
    let x0 = DVector::from_vec(vec![1.0, -0.5, 0.01, 0.02, 10.0]);
    let steps = 200;
    let run = |ctrl: control::Controller| {
        let plan = plan_for(&plant, vec![ctrl], dt, steps, delay, x0.clone());
        let variant = plan.source.variant(0).expect("variant");
        let ld = LoopData::compile(&variant, &plan.controllers[0].nominal, delay);
        let to_modal = ld.kalman.as_ref().expect("a predictor").to_modal.is_some();
        let (_, traj) = CpuBackend::default().trajectory(&plan, 0, 0, steps).expect("simulate");
        (to_modal, traj)
    };
    let ((is_modal, a), (is_phys_modal, b)) = (run(modal), run(phys));
    assert!(is_modal && !is_phys_modal, "the two loops are the two realisations");
    assert_same_signals("lqg", &a, &b, 1e-11);
}

/// The flexible transport's LQG and MPC_LQG predictors (gla_monte_carlo) run in modal form,
/// with a state matrix that keeps at most a tenth of its entries (the saving the kernels
/// see), and the modal loop's signals equal the physical loop's to rounding from a bending
/// offset.
#[test]
fn the_transport_predictor_is_block_diagonal_and_flies_the_same_loop() {
    let study = Arc::new(common::shipped_study("gla_monte_carlo.toml"));
    let specs: Vec<ControllerSpec> = study.controllers.clone();
    let designs = run::plan::design_all(&specs, &study, &study.internal).expect("designs");
    let variant =
        run::plan::make_variant(&study, study.nominal.clone(), designs.clone()).expect("variant");
    // Each affine law in both realisations from a wing-bending offset (the first elastic
    // mode's displacement, state 2) on the nominal plant: every signal to rounding.
    let signals = SignalSet::of(&study.nominal_plant);
    let mut x0 = DVector::zeros(variant.plant.nx());
    x0[2] = 0.05;
    let (dt, steps) = (study.sim.dt_s, 400);
    for ctrl in designs.iter().filter(|c| matches!(c.law, Law::Affine(_))) {
        let ld = LoopData::compile(&variant, ctrl, 0);
        let kf = ld.kalman.as_ref().expect("a predictor");
        assert!(kf.to_modal.is_some(), "{}: no modal form", ctrl.name);
        let nx = ld.nx;
        let nz = kf.m_x.len() / nx;
        let kept = (0..nx)
            .flat_map(|i| (0..nx).map(move |j| (i, j)))
            .filter(|&(i, j)| kf.m_x[i * nz + j] != 0.0)
            .count();
        assert!(kept * 10 <= nx * nx, "{}: Λ keeps {kept} of {} entries", ctrl.name, nx * nx);
        // Rounding, amplified by the basis's condition number κ(V) (≈ 1.7e4 here) and summed
        // over the loop's memory 1/(1 − ρ) (ρ ≈ 0.993): about 5e-10 of each signal's scale.
        let Estimator::Kalman(design) = &ctrl.estimator else { panic!("an LQG") };
        let kappa = design.modal.as_ref().expect("modal").condition();
        let bound = kappa * f64::EPSILON / (1.0 - ld.rho);
        assert!(bound < 1e-9, "{}: κ {kappa:e}, ρ {}", ctrl.name, ld.rho);
        let run = |c: control::Controller| {
            let plan = plan_on(
                variant.clone(),
                signals.clone(),
                "M_bend",
                vec![c],
                dt,
                steps,
                0,
                x0.clone(),
            );
            CpuBackend::default().trajectory(&plan, 0, 0, steps).expect("simulate").1
        };
        let (a, b) = (run((**ctrl).clone()), run(physical(ctrl)));
        assert_same_signals(&ctrl.name, &a, &b, bound);
    }
}

#[test]
fn compensating_law_states_follow_its_monodromy_matrix() {
    // An MPC solved every du = 2 periods of 3 steps with a Kalman predictor fed the command of
    // du periods before, on a loop whose delay is du periods (6 steps) and on one whose delay
    // is not (4 steps): at every solve cycle the simulated states equal the cycle's monodromy
    // matrix applied to the loop state [x; x̂; u_hold; delay line; committed moves].
    let plant = citation();
    let (dt, period, du) = (0.05, 3, 2);
    for delay in [6, 4] {
        let spec = ControllerSpec {
            name: "mpc".into(),
            period_steps: period,
            estimator: kalman_h_q_theta(),
            law: LawSpec::Mpc(MpcSettings {
                q_outputs: vec![],
                prediction_horizon: 12,
                control_horizon: 4,
                q: diag(&[1.0, 50.0, 10.0, 1.0, 1.0]),
                r: diag(&[1e4]),
                terminal: Terminal::Lqr,
                after: AfterHorizon::Lqr,
                constrained: false,
                preview: false,
                preview_hold: false,
                delay_compensation: du,
            }),
            delay_steps: None,
        };
        let ctrl = control::design(&spec, &plant, dt).expect("design");
        assert_eq!(ctrl.layout.moves(), du);
        let x0 = DVector::from_vec(vec![1.0, -0.5, 0.01, 0.02, 10.0]);
        let cycles = 30;
        let plan = plan_for(&plant, vec![ctrl], dt, cycles * du * period + 1, delay, x0.clone());
        let m = stability::monodromy(
            &plan.source.variant(0).expect("variant"),
            &plan.controllers[0].nominal,
            delay,
        );
        assert_eq!(m.nrows(), 5 + 5 + 1 + delay + du);
        let steps = plan.settings.steps;
        let (_, traj) = CpuBackend::default().trajectory(&plan, 0, 0, steps).expect("simulate");
        let mut z = DVector::zeros(m.nrows());
        z.rows_mut(0, 5).copy_from(&x0);
        z.rows_mut(5, 5).copy_from(&x0);
        let h = plan.signals.index("h").expect("h");
        let theta = plan.signals.index("theta").expect("theta");
        let mut moved = 0.0f64;
        for k in 0..=cycles {
            let step = k * du * period;
            for (sig, state) in [(h, 4), (theta, 3)] {
                let sim = traj.signals[sig][step];
                let lin = z[state];
                assert!(
                    (sim - lin).abs() <= 1e-9 * (1.0 + lin.abs()),
                    "delay {delay}, cycle {k}: signal {sig} {sim} vs monodromy {lin}"
                );
            }
            moved = moved.max((z[4] - x0[4]).abs());
            z = &m * z;
        }
        assert!(moved > 1.0, "the loop did something: h moved by {moved}");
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
        delay_steps: None,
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
    // Wide limits: the constrained MPC never touches them, so every step is served by the
    // feasible unconstrained minimiser (Clarabel is never called) and the whole run agrees
    // with the affine law to rounding (the two gains are computed separately).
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
            preview: false,
            preview_hold: false,
            delay_compensation: 0,
        }),
        delay_steps: None,
    };
    let qp = control::design(&mpc(true), &plant, dt).expect("qp");
    let aff = control::design(&mpc(false), &plant, dt).expect("affine");
    assert!(matches!(qp.law, Law::Qp(_)) && matches!(aff.law, Law::Affine(_)));
    let x0 = DVector::from_vec(vec![2.0, 1.0, 0.0, 0.01, -20.0]);
    let plan = plan_for(&plant, vec![qp, aff], dt, 1200, 0, x0);
    let out = CpuBackend::default().simulate(&plan, &[0, 1], &NoProgress).expect("simulate");
    let (a, b) = (out.runs[0][0].metrics[0], out.runs[1][0].metrics[0]);
    assert!((a - b).abs() < 1e-9 * b.abs(), "QP {a} vs affine {b}");
    let counters = &out.runs[0][0].qp;
    assert_eq!(counters.failures, 0);
    assert_eq!(counters.steps(), 120);
    assert_eq!(counters.unconstrained, 120, "{counters:?}");
}

/// The shipped study `file` with only the controllers `names` (claims and criteria dropped),
/// run on its first `samples` samples with the QP settings `qp`.
fn qp_run(file: &str, names: &[&str], samples: usize, qp: QpSettings) -> Results {
    let mut study = common::shipped_study(file);
    study.controllers.retain(|c| names.contains(&c.name.as_str()));
    assert_eq!(study.controllers.len(), names.len(), "{file}: {names:?}");
    study.claims.clear();
    study.criteria.clear();
    // Online: these runs are about Clarabel, its polish and the shortcut, so no explicit
    // partition takes steps over (tests/explicit.rs compares the modes).
    study.explicit.clear();
    let opts = RunOptions { samples: Some(samples), qp, ..RunOptions::default() };
    run::run(Arc::new(study), &opts, &Quiet).expect("run")
}

/// The largest difference between two runs' metrics over all samples and controllers,
/// relative to max(1, |value|); NaN matches NaN. Panics on a status that differs.
fn largest_metric_change(a: &Results, b: &Results) -> f64 {
    let mut worst = 0.0f64;
    for (ra, rb) in a.outcomes.runs.iter().zip(&b.outcomes.runs) {
        assert_eq!(ra.len(), rb.len());
        for (i, (oa, ob)) in ra.iter().zip(rb).enumerate() {
            assert_eq!(oa.status, ob.status, "sample {i}: {:?} vs {:?}", oa.evidence, ob.evidence);
            for (x, y) in oa.metrics.iter().zip(&ob.metrics) {
                if x.is_nan() && y.is_nan() {
                    continue;
                }
                let d = (x - y).abs() / x.abs().max(y.abs()).max(1.0);
                worst = worst.max(if d.is_nan() { f64::INFINITY } else { d });
            }
        }
    }
    worst
}

/// The largest difference of the elevator command (controller 0 of `r`'s plan) between the
/// QP settings `a` and `b`, over the first steps that a trajectory keeps step by step, on each
/// of the plan's samples.
fn largest_move_change(r: &Results, a: &QpSettings, b: &QpSettings) -> f64 {
    let cmd = r.plan.signals.index("cmd:de").expect("cmd:de");
    let steps = squall::sim::trajectory::MAX_POINTS;
    let mut worst = 0.0f64;
    for s in 0..r.plan.samples() {
        let (_, ta) = CpuBackend { qp: a.clone() }.trajectory(&r.plan, s, 0, steps).expect("a");
        let (_, tb) = CpuBackend { qp: b.clone() }.trajectory(&r.plan, s, 0, steps).expect("b");
        assert_eq!(ta.stride, 1, "every step recorded");
        for (x, y) in ta.signals[cmd].iter().zip(&tb.signals[cmd]) {
            worst = worst.max((x - y).abs());
        }
    }
    worst
}

#[test]
fn qp_polished_moves_do_not_depend_on_clarabel_tolerance() {
    // The Citation `mpc_fast` QP (8 moves, ±0.5 rad: active in the altitude step's first
    // seconds and, on the plants whose unconstrained law is unstable, all along the limit
    // cycle: two of the first four samples). Clarabel alone stops on a relative gap, so its
    // moves change by far more than 1e-9 between tolerances 1e-8 and 1e-10. Polished, the
    // moves of the first 8 s and every metric of the 250 s runs agree to 1e-9, statuses
    // identical.
    let at = |tolerance, exact| QpSettings {
        tolerance,
        polish: exact,
        unconstrained_shortcut: exact,
        ..QpSettings::default()
    };
    let run_at = |qp| qp_run("citation_altitude.toml", &["mpc_fast"], 4, qp);
    let (raw8, raw10) = (at(1e-8, false), at(1e-10, false));
    let (pol8, pol10) = (at(1e-8, true), at(1e-10, true));
    let before = (run_at(raw8.clone()), run_at(raw10.clone()));
    let after = (run_at(pol8.clone()), run_at(pol10.clone()));
    for r in [&after.0, &after.1] {
        let q = r.controllers[0].qp.as_ref().expect("qp");
        assert_eq!((q.failures, q.polish_fallbacks), (0, 0), "{q:?}");
        assert!(q.solves > 0, "the constraint must be active somewhere: {q:?}");
        let cycles = r.outcomes.runs[0].iter().filter(|o| o.status == SampleStatus::LimitCycle);
        assert!(cycles.count() > 0, "the sensitive case, a limit cycle, must be among them");
    }
    let moves_before = largest_move_change(&after.0, &raw8, &raw10);
    let moves_after = largest_move_change(&after.0, &pol8, &pol10);
    assert!(moves_before > 1e-6, "Clarabel alone: moves differ by {moves_before:e} rad");
    assert!(moves_after <= 1e-9, "polished: moves differ by {moves_after:e} rad");
    let metrics_before = largest_metric_change(&before.0, &before.1);
    let metrics_after = largest_metric_change(&after.0, &after.1);
    assert!(metrics_before > 1e-6, "Clarabel alone: metrics differ by {metrics_before:e}");
    assert!(metrics_after <= 1e-9, "polished: metrics differ by {metrics_after:e}");
}

#[test]
fn qp_warm_start_equals_cold_runs() {
    // Every shipped QP law: the run that first tries each sample's last certified active set
    // equals the run that sends those steps to Clarabel, with identical statuses, while
    // calling Clarabel on fewer steps (gla_nominal's constrained MPCs: once per sample, at its
    // first active constraint). Bit for bit where the optimum's active set is unique (a
    // certified set applies its law, whichever route found it): the Citation and GLA laws.
    // The hexacopter's QP meets degenerate vertices, 12 rows active on its 12 moves where
    // two different certified sets (e.g. rows 26 and 28 exchanged) give the same point to
    // 8e-15; the two runs' metrics then differ by rounding (measured 1.3e-13), as online and
    // explicit runs do where they find different sets (tests/explicit.rs).
    for (file, names, samples, exact) in [
        ("citation_altitude.toml", &["mpc", "mpc_fast"][..], 4, true),
        ("hexacopter_rotor_limits.toml", &["mpc"][..], 32, false),
        ("gla_nominal.toml", &["mpc_lqg_qp", "mpc_lqg_du3_qp"][..], 1, true),
    ] {
        let warm = qp_run(file, names, samples, QpSettings::default());
        let cold =
            qp_run(file, names, samples, QpSettings { warm_start: false, ..QpSettings::default() });
        let change = largest_metric_change(&warm, &cold);
        assert!(change <= if exact { 0.0 } else { 1e-11 }, "{file}: metrics differ by {change:e}");
        let qp_laws = warm.controllers.iter().zip(&cold.controllers);
        for (a, b) in qp_laws.filter(|(a, _)| names.contains(&a.name.as_str())) {
            let (qa, qb) = (a.qp.as_ref().expect("qp"), b.qp.as_ref().expect("qp"));
            assert_eq!(qa.steps, qb.steps, "{file} {}", a.name);
            assert_eq!(qb.warm, 0, "{file} {}: no warm start when off", a.name);
            assert_eq!(qa.unconstrained, qb.unconstrained, "{file} {}", a.name);
            assert_eq!(qa.solves + qa.warm, qb.solves, "{file} {}: {qa:?}", a.name);
            for q in [qa, qb] {
                assert_eq!((q.failures, q.polish_fallbacks), (0, 0), "{file} {}: {q:?}", a.name);
            }
            if qb.solves > 0 {
                assert!(qa.warm > 0, "{file} {}: the warm start served no step: {qa:?}", a.name);
            }
            println!(
                "{file} {}: Clarabel calls {} -> {}, warm {}",
                a.name, qb.solves, qa.solves, qa.warm
            );
        }
        for (ra, rb) in warm.outcomes.runs.iter().zip(&cold.outcomes.runs).filter(|_| exact) {
            for (oa, ob) in ra.iter().zip(rb) {
                assert_eq!(oa.metrics.len(), ob.metrics.len());
                for (x, y) in oa.metrics.iter().zip(&ob.metrics) {
                    assert!(x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()), "{x} vs {y}");
                }
            }
        }
    }
}

#[test]
fn qp_unconstrained_shortcut_equals_all_clarabel_runs() {
    // Every shipped QP law: the run that applies the feasible unconstrained minimiser without
    // Clarabel equals the run that sends every step to Clarabel and the polish, to 1e-9 on
    // every metric with identical statuses, while calling Clarabel on only part of the steps.
    for (file, names, samples) in [
        ("citation_altitude.toml", &["mpc", "mpc_fast"][..], 4),
        ("hexacopter_rotor_limits.toml", &["mpc"][..], 32),
        // One plant, the 15 gusts of its family.
        ("gla_nominal.toml", &["mpc_lqg_qp", "mpc_lqg_du3_qp"][..], 1),
    ] {
        let shortcut = qp_run(file, names, samples, QpSettings::default());
        let all = qp_run(
            file,
            names,
            samples,
            QpSettings {
                unconstrained_shortcut: false,
                warm_start: false,
                ..QpSettings::default()
            },
        );
        let change = largest_metric_change(&shortcut, &all);
        assert!(change <= 1e-9, "{file}: metrics differ by {change:e}");
        // The study's open loop (a reduction baseline) runs too; it has no QP.
        let qp_laws = shortcut.controllers.iter().zip(&all.controllers);
        for (a, b) in qp_laws.filter(|(a, _)| names.contains(&a.name.as_str())) {
            let (qa, qb) = (a.qp.as_ref().expect("qp"), b.qp.as_ref().expect("qp"));
            assert_eq!(qa.steps, qb.steps, "{file} {}", a.name);
            assert_eq!(qb.solves, qb.steps, "{file} {}: every step to Clarabel", a.name);
            assert!(qa.unconstrained > 0, "{file} {}: the shortcut served no step", a.name);
            for q in [qa, qb] {
                assert_eq!((q.failures, q.polish_fallbacks), (0, 0), "{file} {}: {q:?}", a.name);
            }
        }
    }
}
