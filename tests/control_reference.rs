//! Control design and exact loop stability against independent references: scipy values in
//! tests/data/control_reference.json (generator: tests/data/gen_control_reference.py) and
//! the gain printed in the hexacopter seed (eq. 9).

mod common;

use common::{citation, diag, shipped_study, variant};
use serde_json::Value;
use squall::control::{
    self, AfterHorizon, ControllerSpec, EstimatorSpec, KalmanSettings, Law, LawSpec, LqrTime,
    MpcSettings, Terminal,
};
use squall::model::{self};
use squall::sim::stability;

fn reference() -> Value {
    serde_json::from_str(include_str!("data/control_reference.json")).expect("reference JSON")
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
}

fn lqr_spec(q: &[f64], r: f64, time: LqrTime) -> ControllerSpec {
    ControllerSpec {
        name: "lqr".into(),
        period_steps: 1,
        estimator: EstimatorSpec::FullState,
        law: LawSpec::Lqr { time, q: diag(q), r: diag(&[r]), q_outputs: vec![] },
        delay_steps: None,
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn citation_care_gains_match_scipy() {
    // Both of the seed's continuous-time designs; scipy solve_continuous_are. Tolerance 1e-7
    // relative: the first design's CARE is badly scaled (K_θ ≈ −2.4e3 next to K_u ≈ −3.6).
    let r = reference();
    let p = citation();
    for (key, q, rr) in [
        ("citation_lqr_gain", [10.0; 5], 0.1),
        ("citation_lqr_redesigned_gain", [1.0, 50.0, 10.0, 1.0, 1.0], 2e5),
    ] {
        let c = control::design(&lqr_spec(&q, rr, LqrTime::Continuous), &p, 0.002).expect("design");
        let k = c.state_gain.expect("gain");
        for (i, want) in vec_of(&r[key]).iter().enumerate() {
            assert!(rel(k[(0, i)], *want) < 1e-7, "{key}[{i}]: {} vs {want}", k[(0, i)]);
        }
    }
}

#[test]
fn citation_sampled_lqr_spectral_radius_matches_scipy() {
    // The sampled-and-held CARE gain: stable at 2 and 4 ms, unstable from 5 ms (MODELS.md's
    // K_θ ≈ −2.4e3 puts closed-loop poles near −219 ± 80j).
    let r = reference();
    let p = citation();
    for pair in r["citation_lqr_sampled_radius"].as_array().expect("array") {
        let v = vec_of(pair);
        let (dt, want) = (v[0], v[1]);
        let c = control::design(&lqr_spec(&[10.0; 5], 0.1, LqrTime::Continuous), &p, dt)
            .expect("design");
        let rho = stability::spectral_radius(&variant(&p, dt), &c, 0);
        assert!(rel(rho, want) < 1e-9, "dt {dt}: ρ {rho} vs scipy {want}");
    }
}

#[test]
fn citation_unconstrained_mpc_gain_matches_explicit_prediction_matrices() {
    // squall condenses by recursion over the horizon; the reference builds the seed's
    // prediction matrices F, Φ with move blocking explicitly. 1e-8 relative (H is well
    // conditioned with R = 0.1).
    let r = reference();
    let p = citation();
    let spec = ControllerSpec {
        name: "mpc".into(),
        period_steps: 500,
        estimator: EstimatorSpec::FullState,
        law: LawSpec::Mpc(MpcSettings {
            q_outputs: vec![],
            prediction_horizon: 30,
            control_horizon: 8,
            q: diag(&[10.0; 5]),
            r: diag(&[0.1]),
            terminal: Terminal::None,
            after: AfterHorizon::Hold,
            constrained: false,
            preview: false,
            preview_hold: false,
            delay_compensation: 0,
        }),
        delay_steps: None,
    };
    let c = control::design(&spec, &p, 0.002).expect("design");
    let Law::Affine(law) = &c.law else { panic!("unconstrained MPC must be affine") };
    let lay = c.layout;
    for (i, want) in vec_of(&r["citation_mpc_first_move_gain_x"]).iter().enumerate() {
        let got = law.k[(0, lay.x() + i)];
        assert!((got - want).abs() < 1e-8 * want.abs().max(1e-3), "x[{i}]: {got} vs {want}");
    }
    for (i, want) in vec_of(&r["citation_mpc_first_move_gain_ref"]).iter().enumerate() {
        let got = law.k[(0, lay.x_ref() + i)];
        assert!((got - want).abs() < 1e-8 * want.abs().max(1e-3), "ref[{i}]: {got} vs {want}");
    }
}

#[test]
fn lqg_loop_spectrum_is_the_union_of_regulator_and_estimator_spectra() {
    // Separation principle: the monodromy of plant + Kalman predictor + LQR has the
    // eigenvalues of A − BK and A − LC; scipy computes those directly.
    let r = reference();
    let p = citation();
    let dt = r["citation_lqg_dt"].as_f64().expect("dt");
    let spec = ControllerSpec {
        name: "lqg".into(),
        period_steps: 1,
        estimator: EstimatorSpec::Kalman(KalmanSettings {
            measured: vec!["h".into(), "q".into()],
            disturbance_noise: 0.0,
            state_noise: 1e-6,
            sensor_noise: 1e-4,
        }),
        law: LawSpec::Lqr {
            time: LqrTime::Discrete,
            q: diag(&[1.0, 50.0, 10.0, 1.0, 1.0]),
            r: diag(&[1e4]),
            q_outputs: vec![],
        },
        delay_steps: None,
    };
    let c = control::design(&spec, &p, dt).expect("design");
    let m = stability::monodromy(&variant(&p, dt), &c, 0);
    // State z = [x; x̂; u_hold]: the held input adds a zero eigenvalue.
    let mut moduli: Vec<f64> =
        squall::linalg::eigenvalues(&m).iter().map(|(re, im)| re.hypot(*im)).collect();
    moduli.sort_by(f64::total_cmp);
    let want = vec_of(&r["citation_lqg_eigen_moduli"]);
    assert_eq!(moduli.len(), want.len() + 1);
    assert!(moduli[0] < 1e-9, "the held-input eigenvalue must be zero: {}", moduli[0]);
    for (got, want) in moduli[1..].iter().zip(&want) {
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }
}

#[test]
fn hexacopter_lqr_gain_matches_the_seed() {
    // Suicmez & Kutay, eq. (9): K_lqr printed to four decimals (MATLAB lqr on the seed's A, B
    // with the given Q and R). Tolerance half a unit in the last printed digit.
    let m = model::builtin("hexacopter_linear").expect("hexacopter");
    let p = m.build(&m.nominal()).expect("build");
    let q = [5.0, 0.12, 5.0, 0.12, 10.0, 0.384, 4000.0, 100.0, 0.5, 0.5, 1.0, 500.0];
    let spec = ControllerSpec {
        name: "lqr".into(),
        period_steps: 1,
        estimator: EstimatorSpec::FullState,
        law: LawSpec::Lqr {
            time: LqrTime::Continuous,
            q: diag(&q),
            r: diag(&[100.0, 1000.0, 1000.0, 1000.0]),
            q_outputs: vec![],
        },
        delay_steps: None,
    };
    let k = control::design(&spec, &p, 0.01).expect("design").state_gain.expect("gain");
    let printed = [
        (0, 6, 7.4950),
        (0, 7, 3.3169),
        (0, 11, 2.2361),
        (1, 0, 0.0767),
        (1, 1, 0.0199),
        (1, 8, 0.0224),
        (2, 2, 0.0767),
        (2, 3, 0.0199),
        (2, 9, 0.0224),
        (3, 4, 0.1099),
        (3, 5, 0.0330),
    ];
    for (i, j, v) in printed {
        assert!((k[(i, j)] - v).abs() <= 5e-5, "K[{i},{j}] = {} vs seed {v}", k[(i, j)]);
    }
}

#[test]
fn citation_nominal_mpc_run_matches_an_independent_simulation() {
    // The shipped study's MPC on its nominal altitude step (its ±0.5 rad constraint never
    // binds, so Clarabel returns the unconstrained move) against a numpy loop using the
    // explicit-matrix gain. Tolerance 1e-6 relative: QP solution accuracy (1e-8 gap).
    let r = reference();
    let mut study = shipped_study("citation_altitude.toml");
    study.controllers.retain(|c| c.name == "mpc");
    study.claims.clear();
    study.criteria.clear();
    study.sim.steps = 30_000; // 60 s: the transient
    let res = squall::run::run(
        std::sync::Arc::new(study),
        &squall::run::RunOptions { samples: Some(1), ..Default::default() },
        &squall::run::Quiet,
    )
    .expect("run");
    let m = |name: &str| res.metrics.iter().position(|x| x.name == name).expect("metric");
    let nominal = &res.controllers[0].nominal[0].outcome.metrics;
    let (alpha, cmd) = (nominal[m("peak:alpha")], nominal[m("peak:cmd:de")]);
    let want_alpha = r["citation_mpc_nominal_peak_alpha"].as_f64().expect("alpha");
    let want_cmd = r["citation_mpc_nominal_peak_cmd"].as_f64().expect("cmd");
    assert!(rel(alpha, want_alpha) < 1e-6, "peak α {alpha} vs numpy {want_alpha}");
    assert!(rel(cmd, want_cmd) < 1e-6, "peak δe command {cmd} vs numpy {want_cmd}");
}
