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
        .map_err(|e| DesignError::Riccati { controller: format!("{name} (Kalman)"), cause: e })?;
    let s = &cm * &p * cm.transpose() + rv;
    let l = linalg::solve(&s.transpose(), &(&cm * &p * internal.a.transpose()))
        .ok_or_else(|| DesignError::Invalid {
            controller: name.into(),
            message: "innovation covariance is singular".into(),
        })?
        .transpose();
    Ok(KalmanPredictor { measured, model: internal.clone(), l })
}
