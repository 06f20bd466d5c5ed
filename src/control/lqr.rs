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
    match time {
        LqrTime::Continuous => {
            let c = continuous.ok_or_else(|| DesignError::Invalid {
                controller: name.into(),
                message: "continuous LQR weights need a continuous-time model; the model is \
                          discrete, use time = \"discrete\""
                    .into(),
            })?;
            let fail = |e| riccati_failure(name, c, e);
            Ok(linalg::lqr_gain(&c.a, &c.b, Q, R).map_err(fail)?.0)
        }
        LqrTime::Discrete => {
            let fail = |e| riccati_failure(name, discrete, e);
            Ok(linalg::dlqr_gain(&discrete.a, &discrete.b, Q, R).map_err(fail)?.0)
        }
    }
}

/// The error for a failed LQR Riccati equation on `model` (continuous or discrete, as its
/// `dt_s` says): when an unstable mode is out of reach of every control input, that mode and
/// the inputs, in the model's terms; otherwise the solver's own diagnosis.
pub(crate) fn riccati_failure(
    name: &str,
    model: &StateSpace,
    cause: linalg::LinalgError,
) -> DesignError {
    if !matches!(cause, linalg::LinalgError::NoStabilisingSolution { .. }) {
        return DesignError::Riccati { controller: name.into(), cause };
    }
    // The solvers' own margins, so that this agrees with their verdict.
    let scale = model.a.norm().max(1.0);
    let (found, unstable) = match model.dt_s {
        None => (
            linalg::uncontrollable_mode(&model.a, &model.b, &|re, _| re >= -1e-7 * scale),
            "Re λ ≥ 0",
        ),
        Some(_) => (
            linalg::uncontrollable_mode(&model.a, &model.b, &|re, im| re.hypot(im) >= 1.0 - 1e-7),
            "|λ| ≥ 1",
        ),
    };
    let Some(mode) = found else {
        return DesignError::Riccati { controller: name.into(), cause };
    };
    let size = match model.dt_s {
        None => unstable.to_string(),
        Some(dt) => format!("{unstable}: |λ| = {:.6} per step of {dt} s", mode.0.hypot(mode.1)),
    };
    DesignError::Invalid {
        controller: name.into(),
        message: format!(
            "(A, B) is not stabilisable from the control inputs [{}]: the mode λ = {} ({size}) \
             is unstable and no control input moves it; give the model an input that reaches \
             it, or stabilise that mode",
            model.inputs.join(", "),
            linalg::fmt_eig(mode),
        ),
    }
}

/// The affine law u = −K (x̂ − x_ref) on θ.
pub fn state_feedback_law(k: &DMatrix<f64>, layout: ThetaLayout) -> AffineLaw {
    let mut kt = DMatrix::zeros(layout.nu, layout.len());
    kt.columns_mut(layout.x(), layout.nx).copy_from(&(-k));
    kt.columns_mut(layout.x_ref(), layout.nx).copy_from(k);
    AffineLaw { k: kt, k0: DVector::zeros(layout.nu) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::state_space::matrix;

    #[test]
    fn an_unstable_mode_no_input_moves_is_named_with_the_inputs() {
        // ẋ1 = x1 (unstable), ẋ2 = −x2 + u: the input reaches only the stable mode.
        let m = StateSpace {
            a: matrix(&[&[1.0, 0.0], &[0.0, -1.0]]),
            b: matrix(&[&[0.0], &[1.0]]),
            bw: DMatrix::zeros(2, 0),
            c: matrix(&[&[1.0, 1.0]]),
            d: DMatrix::zeros(1, 1),
            dw: DMatrix::zeros(1, 0),
            dt_s: None,
            states: vec!["x1".into(), "x2".into()],
            inputs: vec!["de".into()],
            disturbances: vec![],
            outputs: vec!["y".into()],
        };
        let (q, r) = (DMatrix::identity(2, 2), DMatrix::identity(1, 1));
        let e = lqr_gain("c", LqrTime::Continuous, Some(&m), &m, &q, &r)
            .expect_err("uncontrollable")
            .to_string();
        assert_eq!(
            e,
            "controller `c`: (A, B) is not stabilisable from the control inputs [de]: the mode \
             λ = 1.000000e0 (Re λ ≥ 0) is unstable and no control input moves it; give the model \
             an input that reaches it, or stabilise that mode"
        );
        let d = m.discretise(0.1).expect("zoh");
        let e = lqr_gain("c", LqrTime::Discrete, None, &d, &q, &r).expect_err("dare").to_string();
        assert!(e.contains("(|λ| ≥ 1: |λ| = 1.105171 per step of 0.1 s)"), "{e}");
    }
}
