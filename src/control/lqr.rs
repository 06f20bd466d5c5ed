//! LQR design: continuous weights via the CARE (gain applied sampled-and-held at the
//! controller period) or discrete weights via the DARE on the ZOH model at that period.
//! The result is the state gain K of u = −K (x − x_ref) and its affine law on θ.

use nalgebra::{DMatrix, DVector};

use super::DesignError;
use super::law::{AffineLaw, ThetaLayout};
use crate::linalg;
use crate::model::StateSpace;

/// Continuous or discrete weighting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LqrTime {
    /// J = ∫ xᵀQx + uᵀRu dt, CARE on the continuous model.
    Continuous,
    /// J = Σ xᵀQx + uᵀRu, DARE on the model discretised at the controller period.
    Discrete,
}

/// Designs the LQR state gain (nu × nx). `continuous` must be the continuous-time internal
/// model for `LqrTime::Continuous`; `discrete` its ZOH at the controller period.
#[allow(non_snake_case, reason = "Q, R are the standard names")]
pub fn lqr_gain(
    name: &str,
    time: LqrTime,
    continuous: Option<&StateSpace>,
    discrete: &StateSpace,
    Q: &DMatrix<f64>,
    R: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DesignError> {
    let fail = |e: linalg::LinalgError| DesignError::Riccati { controller: name.into(), cause: e };
    match time {
        LqrTime::Continuous => {
            let c = continuous.ok_or_else(|| DesignError::Invalid {
                controller: name.into(),
                message: "continuous LQR weights need a continuous-time model; the model is \
                          discrete, use time = \"discrete\""
                    .into(),
            })?;
            Ok(linalg::lqr_gain(&c.a, &c.b, Q, R).map_err(fail)?.0)
        }
        LqrTime::Discrete => Ok(linalg::dlqr_gain(&discrete.a, &discrete.b, Q, R).map_err(fail)?.0),
    }
}

/// The affine law u = −K (x̂ − x_ref) on θ.
pub fn state_feedback_law(k: &DMatrix<f64>, layout: ThetaLayout) -> AffineLaw {
    let mut kt = DMatrix::zeros(layout.nu, layout.len());
    kt.columns_mut(layout.x(), layout.nx).copy_from(&(-k));
    kt.columns_mut(layout.x_ref(), layout.nx).copy_from(k);
    AffineLaw { k: kt, k0: DVector::zeros(layout.nu) }
}
