//! Kalman predictor with known inputs and measured disturbances, designed by the dual DARE
//! on the internal model at the controller period:
//! x̂[k+1] = A x̂ + B u + Bw w + L (y_m − C_m x̂ − D_m u − Dw_m w).
//!
//! Process noise: `disturbance_noise` (variance per disturbance channel, through Bw) plus a
//! small fictitious white noise on every state (`state_noise`, tunable: the Liu seed's
//! "improved LQG" raises it); sensor noise variance `sensor_noise` per measured output.

use nalgebra::DMatrix;

use super::DesignError;
use crate::linalg;
use crate::model::StateSpace;

/// Kalman design knobs.
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanSettings {
    /// Names of the measured outputs.
    pub measured: Vec<String>,
    /// Process-noise variance on each disturbance channel (through Bw). Default 1.
    pub disturbance_noise: f64,
    /// Fictitious process-noise variance on every state. Default 1e-6.
    pub state_noise: f64,
    /// Sensor-noise variance per measured output. Default 1e-4.
    pub sensor_noise: f64,
}

/// A designed predictor: the measured rows of the internal model and the gain L.
#[allow(non_snake_case, reason = "standard names")]
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanPredictor {
    /// Indices of the measured outputs in the model's outputs.
    pub measured: Vec<usize>,
    /// Internal model at the controller period.
    pub model: StateSpace,
    /// Predictor gain (nx × n_measured).
    pub l: DMatrix<f64>,
    /// The internal model's A in modal form (A = V Λ V⁻¹, Λ block diagonal), when it has a
    /// trusted one ([`linalg::modal_form`]): the simulation runs the predictor of an `Affine`
    /// law in these coordinates (see [`crate::sim::loop_data`]).
    pub modal: Option<linalg::ModalForm>,
}

/// Designs the predictor gain L = A P C_mᵀ (C_m P C_mᵀ + R_v)⁻¹ with P the dual DARE solution.
pub fn design(
    name: &str,
    internal: &StateSpace,
    settings: &KalmanSettings,
) -> Result<KalmanPredictor, DesignError> {
    let mut measured = Vec::new();
    for m in &settings.measured {
        let i = internal.output_index(m).ok_or_else(|| DesignError::Invalid {
            controller: name.into(),
            message: format!(
                "measured output `{m}` is not an output of the model {:?}",
                internal.outputs
            ),
        })?;
        measured.push(i);
    }
    if measured.is_empty() {
        return Err(DesignError::Invalid {
            controller: name.into(),
            message: "a Kalman estimator needs at least one measured output".into(),
        });
    }
    let nx = internal.nx();
    let cm = DMatrix::from_fn(measured.len(), nx, |i, j| internal.c[(measured[i], j)]);
    let qw = &internal.bw * internal.bw.transpose() * settings.disturbance_noise
        + DMatrix::<f64>::identity(nx, nx) * settings.state_noise;
    let rv = DMatrix::<f64>::identity(measured.len(), measured.len()) * settings.sensor_noise;
    let p = linalg::dare(&internal.a.transpose(), &cm.transpose(), &qw, &rv)
        .map_err(|e| dual_failure(name, internal, &cm, settings, e))?;
    let s = &cm * &p * cm.transpose() + rv;
    let l = linalg::solve(&s.transpose(), &(&cm * &p * internal.a.transpose()))
        .ok_or_else(|| DesignError::Invalid {
            controller: name.into(),
            message: "innovation covariance is singular".into(),
        })?
        .transpose();
    let modal = linalg::modal_form(&internal.a);
    Ok(KalmanPredictor { measured, model: internal.clone(), l, modal })
}

/// The error for a failed dual DARE (Aᵀ, C_mᵀ): in the estimator's own terms — a mode the
/// measured outputs cannot see (detectability, not the stabilisability of the LQR), or the
/// scale of the noise settings — rather than the dual problem's.
fn dual_failure(
    name: &str,
    internal: &StateSpace,
    cm: &DMatrix<f64>,
    settings: &KalmanSettings,
    cause: linalg::LinalgError,
) -> DesignError {
    let measured = settings.measured.join(", ");
    // PBH on (A, C_m): a mode with |λ| ≥ 1 (the DARE's own margin) and C_m v = 0.
    let unstable = |re: f64, im: f64| re.hypot(im) >= 1.0 - 1e-7;
    if let Some(mode) =
        linalg::uncontrollable_mode(&internal.a.transpose(), &cm.transpose(), &unstable)
    {
        let step = internal.dt_s.map_or(String::new(), |dt| format!(" per step of {dt} s"));
        return DesignError::Invalid {
            controller: name.into(),
            message: format!(
                "the Kalman predictor cannot be designed: (A, C) is not detectable from the \
                 measured outputs [{measured}]: the mode λ = {} (|λ| = {:.6}{step}) is unstable \
                 and invisible to them; measure an output that sees it",
                linalg::fmt_eig(mode),
                mode.0.hypot(mode.1)
            ),
        };
    }
    match cause {
        linalg::LinalgError::BadlyScaled { detail, .. } => DesignError::Invalid {
            controller: name.into(),
            message: format!(
                "the Kalman predictor cannot be designed: its dual Riccati equation (A → Aᵀ, \
                 B → the measured rows of C [{measured}], Q → process noise, R → sensor_noise = \
                 {:e}) is too badly scaled: {detail}",
                settings.sensor_noise
            ),
        },
        cause => DesignError::Riccati { controller: format!("{name} (Kalman)"), cause },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::state_space::matrix;

    #[test]
    fn an_unstable_mode_the_measurements_cannot_see_is_named_as_undetectable() {
        // x1[k+1] = 1.1 x1 (unstable), x2[k+1] = 0.5 x2, only y = x2 measured: (A, C) is not
        // detectable. The dual DARE's own wording would be "(A, B) not stabilisable".
        let m = StateSpace {
            a: matrix(&[&[1.1, 0.0], &[0.0, 0.5]]),
            b: matrix(&[&[1.0], &[1.0]]),
            bw: DMatrix::zeros(2, 0),
            c: matrix(&[&[1.0, 0.0], &[0.0, 1.0]]),
            d: DMatrix::zeros(2, 1),
            dw: DMatrix::zeros(2, 0),
            dt_s: Some(0.1),
            states: vec!["x1".into(), "x2".into()],
            inputs: vec!["u".into()],
            disturbances: vec![],
            outputs: vec!["y1".into(), "y2".into()],
        };
        let settings = |measured: &[&str]| KalmanSettings {
            measured: measured.iter().map(|s| s.to_string()).collect(),
            disturbance_noise: 1.0,
            state_noise: 1e-6,
            sensor_noise: 1e-4,
        };
        let e = design("lqg", &m, &settings(&["y2"])).expect_err("undetectable").to_string();
        assert_eq!(
            e,
            "controller `lqg`: the Kalman predictor cannot be designed: (A, C) is not detectable \
             from the measured outputs [y2]: the mode λ = 1.100000e0 (|λ| = 1.100000 per step of \
             0.1 s) is unstable and invisible to them; measure an output that sees it"
        );
        assert!(design("lqg", &m, &settings(&["y1"])).is_ok());
    }
}
