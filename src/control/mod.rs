//! Control design on the nominal (internal) model, in f64 on the CPU: LQR, Kalman
//! predictor, LQG, condensed MPC; the result is a [`Controller`] = estimator + [`law::Law`].
//! Evaluation in the loop is `sim`'s job.

pub mod explicit;
pub mod kalman;
pub mod law;
pub mod lqr;
pub mod mpc;

use nalgebra::DMatrix;

pub use kalman::{KalmanPredictor, KalmanSettings};
pub use law::{AffineLaw, Law, QpLaw, ThetaLayout};
pub use lqr::LqrTime;
pub use mpc::{AfterHorizon, MpcSettings, Terminal};

use crate::linalg::LinalgError;
use crate::model::{ModelError, Plant, StateSpace};

/// The state weight q + Σ wᵢ cᵢᵀ cᵢ for output weights (i, wᵢ) on `model` (its C rows cᵢ), so
/// that the cost weighs wᵢ yᵢ². Refused for an output with a direct feedthrough from the
/// control inputs (its weight would need a cross term) and for a negative or non-finite
/// weight.
pub fn with_output_weights(
    q: &DMatrix<f64>,
    outputs: &[(usize, f64)],
    model: &StateSpace,
) -> Result<DMatrix<f64>, String> {
    let mut total = q.clone();
    for &(i, w) in outputs {
        let name = &model.outputs[i];
        if !(w.is_finite() && w >= 0.0) {
            return Err(format!(
                "the weight on output `{name}` must be finite and non-negative, got {w}"
            ));
        }
        if model.d.row(i).iter().any(|&v| v != 0.0) {
            return Err(format!(
                "output `{name}` depends directly on the control inputs (a nonzero D row): an output weight on it needs a cross term, which the LQR does not take"
            ));
        }
        let c = model.c.row(i);
        total += c.transpose() * c * w;
    }
    Ok(total)
}

/// Errors designing a controller (exit code 2: the study asks for something impossible).
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    /// A Riccati/Lyapunov equation has no stabilising solution, or did not converge.
    #[error("controller `{controller}`: design failed: {cause}")]
    Riccati {
        /// Controller name.
        controller: String,
        /// The numerical cause (in the message; not chained, so it prints once).
        cause: LinalgError,
    },
    /// The design parameters do not fit the model.
    #[error("controller `{controller}`: {message}")]
    Invalid {
        /// Controller name.
        controller: String,
        /// What is wrong.
        message: String,
    },
    /// The internal model could not be built or discretised.
    #[error("controller `{controller}`: {cause}")]
    Model {
        /// Controller name.
        controller: String,
        /// The model error (in the message).
        cause: ModelError,
    },
}

/// How the law's state is obtained.
#[derive(Debug, Clone, PartialEq)]
pub enum EstimatorSpec {
    /// The full plant state is measured exactly.
    FullState,
    /// A Kalman predictor from the listed outputs.
    Kalman(KalmanSettings),
}

/// Which law to design.
#[derive(Debug, Clone, PartialEq)]
pub enum LawSpec {
    /// No control (u = 0): the open-loop reference for reduction metrics.
    OpenLoop,
    /// LQR u = −K (x̂ − x_ref).
    Lqr {
        /// Continuous (CARE) or discrete (DARE) weights.
        time: LqrTime,
        /// State weight.
        q: DMatrix<f64>,
        /// Input weight.
        r: DMatrix<f64>,
        /// Output weights (output index, weight), added to the state weight on the internal
        /// model as Cᵢᵀ wᵢ Cᵢ: J weighs y_i² (outputs without feedthrough from the inputs).
        q_outputs: Vec<(usize, f64)>,
    },
    /// Condensed MPC.
    Mpc(MpcSettings),
}

/// A controller to design.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSpec {
    /// Name (unique in a study).
    pub name: String,
    /// Controller period in simulation steps (≥ 1).
    pub period_steps: usize,
    /// The estimator.
    pub estimator: EstimatorSpec,
    /// The law.
    pub law: LawSpec,
    /// Transport delay of this controller's loop in simulation steps (its computation and
    /// conversions), over the study's `[simulation] delay_steps`; None: the study's.
    pub delay_steps: Option<usize>,
}

/// How the law's state is obtained, designed.
#[derive(Debug, Clone, PartialEq)]
pub enum Estimator {
    /// x̂ = x.
    FullState,
    /// Kalman predictor.
    Kalman(Box<KalmanPredictor>),
}

/// A designed controller.
#[derive(Debug, Clone)]
pub struct Controller {
    /// Name.
    pub name: String,
    /// "open_loop", "lqr", "lqg", "mpc".
    pub kind: &'static str,
    /// Controller period in simulation steps.
    pub period_steps: usize,
    /// Estimator.
    pub estimator: Estimator,
    /// Law.
    pub law: Law,
    /// Layout of θ.
    pub layout: ThetaLayout,
    /// The state gain K of u = −K (x − x_ref), for LQR/LQG (reports).
    pub state_gain: Option<DMatrix<f64>>,
    /// Internal model, discrete at the controller period.
    pub internal: StateSpace,
    /// QP size (variables, constraints) for MPC.
    pub qp_size: Option<(usize, usize)>,
    /// The actuation the controller believes in: its allocation (`to_actuator`, `trim`)
    /// turns commands into actuator demands on every plant variant; the variant's own
    /// limits, trim and `to_input` then act on them.
    pub actuation: crate::model::Actuation,
    /// The explicit partition of a `Qp` law (built after design by a pilot run or an
    /// enumeration; `None`: solved online).
    pub explicit: Option<std::sync::Arc<explicit::ExplicitLaw>>,
    /// Transport delay of this controller's loop (simulation steps), when it has its own.
    pub delay_steps: Option<usize>,
    /// Its gust preview holds the last measured value beyond a station's lead (else zero).
    pub preview_hold: bool,
}

impl Controller {
    /// The transport delay of this controller's loop in a simulation whose delay is
    /// `simulation_delay` steps.
    pub fn loop_delay(&self, simulation_delay: usize) -> usize {
        self.delay_steps.unwrap_or(simulation_delay)
    }
}

/// Designs `spec` on the internal plant (continuous or discrete) for simulation step `dt_s`.
///
/// Refused with a message naming the controller and the cause: a discrete model whose `dt`
/// differs from `dt_s` or from the controller period (a discrete model cannot be resampled);
/// an LQR/LQG/MPC on a model without control inputs; weights of the wrong size or
/// definiteness; a Riccati equation without a stabilising solution (the uncontrollable or,
/// for the Kalman predictor, undetectable mode named); and any design whose numbers come out
/// non-finite.
pub fn design(
    spec: &ControllerSpec,
    internal: &Plant,
    dt_s: f64,
) -> Result<Controller, DesignError> {
    let name = spec.name.as_str();
    let invalid = |message: String| DesignError::Invalid { controller: name.into(), message };
    if spec.period_steps == 0 {
        return Err(invalid("the controller period must be at least one simulation step".into()));
    }
    let period = dt_s * spec.period_steps as f64;
    check_discrete_periods(&internal.model, dt_s, spec.period_steps).map_err(invalid)?;
    check_dimensions(spec, &internal.model).map_err(invalid)?;
    let step = if spec.period_steps == 1 { "dt_s" } else { "sample_time_s" };
    let discrete = internal
        .model
        .discretise_at(period, step)
        .map_err(|e| DesignError::Model { controller: name.into(), cause: e })?;
    let (nx, nu, nw) = (discrete.nx(), discrete.nu(), discrete.nw());
    let layout = match &spec.law {
        LawSpec::Mpc(m) => m.layout(nx, nw, nu),
        _ => ThetaLayout::plain(nx, nw, nu),
    };
    let check = |m: &DMatrix<f64>, n: usize, what: &str| -> Result<(), DesignError> {
        if m.nrows() != n || m.ncols() != n {
            return Err(invalid(format!(
                "{what} is {}×{}, the model needs {n}×{n}",
                m.nrows(),
                m.ncols()
            )));
        }
        if n == 0 {
            // Nothing to weight (an empty R on a model without controls is refused above).
            return Ok(());
        }
        let positive = what.starts_with('R');
        let sym = m.iter().all(|v| v.is_finite())
            && (m - m.transpose()).norm() <= 1e-12 * m.norm().max(1.0);
        // Bounded iterations: nalgebra's `symmetric_eigenvalues` has none.
        let min_eig = sym
            .then(|| nalgebra::SymmetricEigen::try_new(m.clone(), f64::EPSILON, 10_000))
            .flatten()
            .map_or(f64::NAN, |e| e.eigenvalues.min());
        let ok = if positive { min_eig > 0.0 } else { min_eig >= 0.0 };
        if !ok {
            return Err(invalid(format!(
                "{what} must be finite, symmetric positive {}definite",
                if positive { "" } else { "semi-" }
            )));
        }
        Ok(())
    };
    let estimator = match &spec.estimator {
        EstimatorSpec::FullState => Estimator::FullState,
        EstimatorSpec::Kalman(k) => {
            Estimator::Kalman(Box::new(kalman::design(name, &discrete, k)?))
        }
    };
    let (kind, law, state_gain, qp_size) = match &spec.law {
        LawSpec::OpenLoop => ("open_loop", Law::Zero, None, None),
        LawSpec::Lqr { time, q, r, q_outputs } => {
            check(q, nx, "Q")?;
            check(r, nu, "R")?;
            let q = &with_output_weights(q, q_outputs, &internal.model).map_err(invalid)?;
            let cont = internal.model.dt_s.is_none().then_some(&internal.model);
            let k = lqr::lqr_gain(name, *time, cont, &discrete, q, r)?;
            let kind = if matches!(estimator, Estimator::FullState) { "lqr" } else { "lqg" };
            (kind, Law::Affine(lqr::state_feedback_law(&k, layout)), Some(k), None)
        }
        LawSpec::Mpc(m) => {
            check(&m.q, nx, "Q")?;
            check(&m.r, nu, "R")?;
            let mut m = m.clone();
            m.q = with_output_weights(&m.q, &m.q_outputs, &internal.model).map_err(invalid)?;
            let c = mpc::condense(name, &discrete, &internal.actuation, &m)?;
            let size = Some((c.qp.h.nrows(), c.qp.g.nrows()));
            let law =
                if c.has_constraints { Law::Qp(c.qp) } else { Law::Affine(c.qp.unconstrained) };
            ("mpc", law, None, size)
        }
    };
    let controller = Controller {
        name: name.into(),
        kind,
        period_steps: spec.period_steps,
        estimator,
        law,
        layout,
        state_gain,
        internal: discrete,
        qp_size,
        actuation: internal.actuation.clone(),
        explicit: None,
        delay_steps: spec.delay_steps,
        preview_hold: matches!(&spec.law, LawSpec::Mpc(m) if m.preview_hold),
    };
    check_finite(&controller).map_err(invalid)?;
    Ok(controller)
}

/// A discrete model can only be used at its own step, by the simulation and by every
/// controller: resampling it would need a matrix logarithm.
fn check_discrete_periods(
    model: &StateSpace,
    dt_s: f64,
    period_steps: usize,
) -> Result<(), String> {
    let Some(model_dt) = model.dt_s else { return Ok(()) };
    let same = |t: f64| ((model_dt - t) / t).abs() < 1e-12;
    if !same(dt_s) {
        return Err(format!(
            "the model is discrete with dt = {model_dt} s but the simulation step dt_s is \
             {dt_s} s, and a discrete model cannot be resampled: give a continuous model, or \
             set the study's dt_s = {model_dt}"
        ));
    }
    let period = dt_s * period_steps as f64;
    if !same(period) {
        // 3 × 0.01 prints as 0.030000000000000002; twelve digits are plenty for a period.
        let period =
            format!("{period:.12}").trim_end_matches('0').trim_end_matches('.').to_string();
        return Err(format!(
            "its period sample_time_s = {period} s ({period_steps} simulation steps) differs \
             from the discrete model's dt = {model_dt} s, and a discrete model cannot be \
             resampled: give a continuous model, or set sample_time_s = {model_dt} (or leave it \
             out)"
        ));
    }
    Ok(())
}

/// Feedback needs something to feed back and something to act with; an open loop needs
/// neither.
fn check_dimensions(spec: &ControllerSpec, model: &StateSpace) -> Result<(), String> {
    let kind = match (&spec.law, &spec.estimator) {
        (LawSpec::OpenLoop, EstimatorSpec::FullState) => return Ok(()),
        (LawSpec::OpenLoop, EstimatorSpec::Kalman(_)) => "a Kalman predictor",
        (LawSpec::Lqr { .. }, EstimatorSpec::FullState) => "an LQR",
        (LawSpec::Lqr { .. }, EstimatorSpec::Kalman(_)) => "an LQG",
        (LawSpec::Mpc(_), _) => "an MPC",
    };
    if model.nx() == 0 {
        return Err(format!("{kind} needs at least one state; the model has none"));
    }
    if model.nu() == 0 && !matches!(spec.law, LawSpec::OpenLoop) {
        let why = if model.disturbances.is_empty() {
            "it has no inputs".to_string()
        } else {
            format!(
                "its inputs {} are all disturbance_inputs",
                model.disturbances.iter().map(|d| format!("`{d}`")).collect::<Vec<_>>().join(", ")
            )
        };
        return Err(format!(
            "{kind} needs at least one control input, but the model has none ({why}); use kind = \
             \"open_loop\", or give the model a control input"
        ));
    }
    Ok(())
}

/// Last line of defence: no NaN or infinity leaves the design step, whatever produced it.
fn check_finite(c: &Controller) -> Result<(), String> {
    fn finite(parts: &[&[f64]]) -> bool {
        parts.iter().all(|p| p.iter().all(|v| v.is_finite()))
    }
    let m = &c.internal;
    let mut parts: Vec<(&str, bool)> =
        vec![("the internal model", finite(&[m.a.as_slice(), m.b.as_slice(), m.bw.as_slice()]))];
    if let Some(k) = &c.state_gain {
        parts.push(("the state gain K", finite(&[k.as_slice()])));
    }
    if let Estimator::Kalman(k) = &c.estimator {
        parts.push(("the Kalman gain L", finite(&[k.l.as_slice()])));
    }
    match &c.law {
        Law::Zero => {}
        Law::Affine(a) => {
            parts.push(("the law's gain", finite(&[a.k.as_slice(), a.k0.as_slice()])))
        }
        Law::Qp(q) => {
            let u = &q.unconstrained;
            parts.push((
                "the MPC's QP",
                finite(&[
                    q.h.as_slice(),
                    q.f.as_slice(),
                    q.g.as_slice(),
                    q.w.as_slice(),
                    q.s.as_slice(),
                    u.k.as_slice(),
                    u.k0.as_slice(),
                ]),
            ));
        }
    }
    match parts.iter().find(|(_, ok)| !ok) {
        None => Ok(()),
        Some((what, _)) => {
            let largest = m.a.iter().chain(m.b.iter()).fold(0.0f64, |acc, v| acc.max(v.abs()));
            Err(format!(
                "the design produced NaN or infinity in {what}: the model or the weights are \
                 too badly scaled (largest |entry| of the discrete A and B: {largest:.1e}); \
                 rescale the model's states or inputs, or the weights"
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Actuation;
    use crate::model::state_space::matrix;

    /// ẋ = diag(a) x + B u + Bw w, y = x, with the given control and disturbance columns.
    fn plant(a: &[f64], b: DMatrix<f64>, bw: DMatrix<f64>, dt_s: Option<f64>) -> Plant {
        let n = a.len();
        let names = |p: &str, k: usize| (1..=k).map(|i| format!("{p}{i}")).collect::<Vec<_>>();
        let model = StateSpace {
            a: DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(a)),
            d: DMatrix::zeros(n, b.ncols()),
            dw: DMatrix::zeros(n, bw.ncols()),
            states: names("x", n),
            inputs: names("u", b.ncols()),
            disturbances: names("w", bw.ncols()),
            outputs: names("y", n),
            b,
            bw,
            c: DMatrix::identity(n, n),
            dt_s,
        };
        model.validate().expect("test plant");
        let actuation = Actuation::direct(&model.inputs);
        let units = crate::model::Units::unknown(&model, &actuation);
        Plant {
            model,
            actuation,
            reference_inputs: vec![],
            notes: vec![],
            units,
            gust_stations: vec![],
            airspeed_m_s: None,
        }
    }

    fn lqr(period_steps: usize, nx: usize, nu: usize) -> ControllerSpec {
        ControllerSpec {
            name: "c".into(),
            period_steps,
            estimator: EstimatorSpec::FullState,
            law: LawSpec::Lqr {
                time: LqrTime::Discrete,
                q: DMatrix::identity(nx, nx),
                r: DMatrix::identity(nu, nu),
                q_outputs: vec![],
            },
            delay_steps: None,
        }
    }

    #[test]
    fn feedback_on_a_model_whose_inputs_are_all_disturbances_is_refused() {
        // This used to panic in the weight check (eigenvalues of the 0×0 R).
        let p = plant(&[-1.0], DMatrix::zeros(1, 0), matrix(&[&[1.0]]), None);
        let e = design(&lqr(1, 1, 0), &p, 0.01).expect_err("no controls").to_string();
        assert_eq!(
            e,
            "controller `c`: an LQR needs at least one control input, but the model has none \
             (its inputs `w1` are all disturbance_inputs); use kind = \"open_loop\", or give the \
             model a control input"
        );
        let open = ControllerSpec { law: LawSpec::OpenLoop, ..lqr(1, 1, 0) };
        assert_eq!(design(&open, &p, 0.01).expect("open loop").kind, "open_loop");
    }

    #[test]
    fn discrete_model_with_another_controller_period_names_both() {
        let p = plant(&[0.9], matrix(&[&[1.0]]), DMatrix::zeros(1, 0), Some(0.01));
        let e = design(&lqr(2, 1, 1), &p, 0.01).expect_err("period").to_string();
        assert_eq!(
            e,
            "controller `c`: its period sample_time_s = 0.02 s (2 simulation steps) differs from \
             the discrete model's dt = 0.01 s, and a discrete model cannot be resampled: give a \
             continuous model, or set sample_time_s = 0.01 (or leave it out)"
        );
        // Three steps of 0.01 print as 0.03, not 0.030000000000000002.
        let e = design(&lqr(3, 1, 1), &p, 0.01).expect_err("period").to_string();
        assert!(e.contains("sample_time_s = 0.03 s (3 simulation steps)"), "{e}");
        let e = design(&lqr(1, 1, 1), &p, 0.02).expect_err("step").to_string();
        assert!(e.contains("the simulation step dt_s is 0.02 s"), "{e}");
        assert!(design(&lqr(1, 1, 1), &p, 0.01).is_ok());
    }

    #[test]
    fn non_finite_weights_are_refused_not_iterated_on() {
        // nalgebra's symmetric eigensolver has no iteration cap; NaN must not reach it.
        let p = plant(&[-1.0], matrix(&[&[1.0]]), DMatrix::zeros(1, 0), None);
        let mut spec = lqr(1, 1, 1);
        spec.law = LawSpec::Lqr {
            time: LqrTime::Discrete,
            q: matrix(&[&[f64::NAN]]),
            r: matrix(&[&[1.0]]),
            q_outputs: vec![],
        };
        let e = design(&spec, &p, 0.01).expect_err("nan").to_string();
        assert!(e.contains("Q must be finite, symmetric positive semi-definite"), "{e}");
    }

    #[test]
    fn a_fast_unstable_mode_is_refused_at_discretisation() {
        let p = plant(&[4.1e5], matrix(&[&[1.0]]), DMatrix::zeros(1, 0), None);
        let e = design(&lqr(1, 1, 1), &p, 0.002).expect_err("overflow").to_string();
        assert!(e.starts_with("controller `c`: discretising at dt = 0.002 s: the mode λ"), "{e}");
        assert!(e.ends_with("reduce dt_s or check the model"), "{e}");
        // At a slower controller period it is that period the user must shorten.
        // λ = 2e4: e^40 per simulation step discretises; e^400 per 10-step period does not.
        let p = plant(&[2e4], matrix(&[&[1.0]]), DMatrix::zeros(1, 0), None);
        let at_step = design(&lqr(1, 1, 1), &p, 0.002).err().map(|e| e.to_string());
        assert!(at_step.is_none_or(|e| !e.contains("discretising")));
        let e = design(&lqr(10, 1, 1), &p, 0.002).expect_err("overflow").to_string();
        assert!(
            e.contains("at dt = 0.02 s") && e.ends_with("reduce sample_time_s or check the model"),
            "{e}"
        );
    }
    #[test]
    fn output_weights_are_state_weights_through_c_and_refuse_feedthrough() {
        // y = C x with C mixing the states: a weight w on y1 is the state weight w c1ᵀc1.
        let mut p = plant(&[-1.0, -2.0], matrix(&[&[1.0], &[0.5]]), DMatrix::zeros(2, 0), None);
        p.model.c = matrix(&[&[1.0, 2.0], &[0.0, 1.0]]);
        let law = |q: DMatrix<f64>, q_outputs: Vec<(usize, f64)>| {
            let mut spec = lqr(1, 2, 1);
            spec.law =
                LawSpec::Lqr { time: LqrTime::Continuous, q, r: matrix(&[&[0.3]]), q_outputs };
            design(&spec, &p, 0.01).expect("design").state_gain.expect("gain")
        };
        let by_output = law(DMatrix::identity(2, 2) * 0.1, vec![(0, 4.0)]);
        let by_state =
            law(DMatrix::identity(2, 2) * 0.1 + matrix(&[&[4.0, 8.0], &[8.0, 16.0]]), vec![]);
        assert!(
            (&by_output - &by_state).norm() <= 1e-12 * by_state.norm(),
            "{by_output} vs {by_state}"
        );
        assert!(by_output.norm() > 0.0);
        // An output with feedthrough from the input cannot be weighted without a cross term.
        p.model.d = matrix(&[&[0.5], &[0.0]]);
        let mut spec = lqr(1, 2, 1);
        spec.law = LawSpec::Lqr {
            time: LqrTime::Continuous,
            q: DMatrix::zeros(2, 2),
            r: matrix(&[&[0.3]]),
            q_outputs: vec![(0, 1.0)],
        };
        let e = design(&spec, &p, 0.01).expect_err("feedthrough").to_string();
        assert!(e.contains("output `y1` depends directly on the control inputs"), "{e}");
    }
}
