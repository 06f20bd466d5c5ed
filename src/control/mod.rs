//! Control design on the nominal (internal) model, in f64 on the CPU: LQR, Kalman
//! predictor, LQG, condensed MPC; the result is a [`Controller`] = estimator + [`law::Law`].
//! Evaluation in the loop is `sim`'s job.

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
}

/// Designs `spec` on the internal plant (continuous or discrete) for simulation step `dt_s`.
pub fn design(
    spec: &ControllerSpec,
    internal: &Plant,
    dt_s: f64,
) -> Result<Controller, DesignError> {
    let name = spec.name.as_str();
    if spec.period_steps == 0 {
        return Err(DesignError::Invalid {
            controller: name.into(),
            message: "the controller period must be at least one simulation step".into(),
        });
    }
    let period = dt_s * spec.period_steps as f64;
    let discrete = internal
        .model
        .discretise(period)
        .map_err(|e| DesignError::Model { controller: name.into(), cause: e })?;
    let (nx, nu, nw) = (discrete.nx(), discrete.nu(), discrete.nw());
    let layout = ThetaLayout { nx, nw, nu };
    let check = |m: &DMatrix<f64>, n: usize, what: &str| -> Result<(), DesignError> {
        if m.nrows() != n || m.ncols() != n {
            return Err(DesignError::Invalid {
                controller: name.into(),
                message: format!("{what} is {}×{}, the model needs {n}×{n}", m.nrows(), m.ncols()),
            });
        }
        let sym = (m - m.transpose()).norm() <= 1e-12 * m.norm().max(1.0);
        let min_eig = if sym { m.clone().symmetric_eigenvalues().min() } else { f64::NAN };
        let ok = if what.starts_with('R') { min_eig > 0.0 } else { min_eig >= 0.0 };
        if !ok {
            return Err(DesignError::Invalid {
                controller: name.into(),
                message: format!(
                    "{what} must be symmetric positive {}definite",
                    if what.starts_with('R') { "" } else { "semi-" }
                ),
            });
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
        LawSpec::Lqr { time, q, r } => {
            check(q, nx, "Q")?;
            check(r, nu, "R")?;
            let cont = internal.model.dt_s.is_none().then_some(&internal.model);
            let k = lqr::lqr_gain(name, *time, cont, &discrete, q, r)?;
            let kind = if matches!(estimator, Estimator::FullState) { "lqr" } else { "lqg" };
            (kind, Law::Affine(lqr::state_feedback_law(&k, layout)), Some(k), None)
        }
        LawSpec::Mpc(m) => {
            check(&m.q, nx, "Q")?;
            check(&m.r, nu, "R")?;
            let c = mpc::condense(name, &discrete, &internal.actuation, m)?;
            let size = Some((c.qp.h.nrows(), c.qp.g.nrows()));
            let law =
                if c.has_constraints { Law::Qp(c.qp) } else { Law::Affine(c.qp.unconstrained) };
            ("mpc", law, None, size)
        }
    };
    Ok(Controller {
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
    })
}
