//! `StateSpace`: a linear model with named states, control inputs, disturbance inputs and
//! outputs, continuous or discrete; and its exact ZOH discretisation.
//!
//! Control inputs (`B`, `D`) and disturbance inputs (`Bw`, `Dw`) are kept apart because the
//! law drives the former and the scenario the latter. Both are held constant over a sample
//! when discretising (zero-order hold on `[u; w]`).

use nalgebra::DMatrix;

use super::ModelError;
use crate::linalg;

/// x' = A x + B u + Bw w, y = C x + D u + Dw w (continuous: x' = dx/dt; discrete: x[k+1]).
#[allow(non_snake_case, reason = "A, B, C, D are the standard names")]
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    /// State matrix (nx × nx).
    pub a: DMatrix<f64>,
    /// Control input matrix (nx × nu).
    pub b: DMatrix<f64>,
    /// Disturbance input matrix (nx × nw).
    pub bw: DMatrix<f64>,
    /// Output matrix (ny × nx).
    pub c: DMatrix<f64>,
    /// Control feedthrough (ny × nu).
    pub d: DMatrix<f64>,
    /// Disturbance feedthrough (ny × nw).
    pub dw: DMatrix<f64>,
    /// `None` for a continuous model, `Some(dt)` (seconds) for a discrete one.
    pub dt_s: Option<f64>,
    /// State names (nx).
    pub states: Vec<String>,
    /// Control input names (nu).
    pub inputs: Vec<String>,
    /// Disturbance input names (nw).
    pub disturbances: Vec<String>,
    /// Output names (ny).
    pub outputs: Vec<String>,
}

impl StateSpace {
    /// Number of states.
    pub fn nx(&self) -> usize {
        self.a.nrows()
    }
    /// Number of control inputs.
    pub fn nu(&self) -> usize {
        self.b.ncols()
    }
    /// Number of disturbance inputs.
    pub fn nw(&self) -> usize {
        self.bw.ncols()
    }
    /// Number of outputs.
    pub fn ny(&self) -> usize {
        self.c.nrows()
    }

    /// Checks that every matrix has the size the names imply and every entry is finite.
    pub fn validate(&self) -> Result<(), ModelError> {
        let (nx, nu, nw, ny) =
            (self.states.len(), self.inputs.len(), self.disturbances.len(), self.outputs.len());
        let checks = [
            ("A", &self.a, nx, nx),
            ("B", &self.b, nx, nu),
            ("Bw", &self.bw, nx, nw),
            ("C", &self.c, ny, nx),
            ("D", &self.d, ny, nu),
            ("Dw", &self.dw, ny, nw),
        ];
        for (name, m, r, c) in checks {
            if m.nrows() != r || m.ncols() != c {
                return Err(ModelError::Invalid(format!(
                    "matrix {name} is {}×{}, expected {r}×{c} from the names \
                     ({nx} states, {nu} inputs, {nw} disturbances, {ny} outputs)",
                    m.nrows(),
                    m.ncols()
                )));
            }
            if let Some(i) = m.iter().position(|v| !v.is_finite()) {
                return Err(ModelError::Invalid(format!(
                    "matrix {name} has a non-finite entry at row {}, column {}",
                    i % r.max(1),
                    i / r.max(1)
                )));
            }
        }
        if let Some(dt) = self.dt_s
            && !(dt.is_finite() && dt > 0.0)
        {
            return Err(ModelError::Invalid(format!("dt must be positive, got {dt}")));
        }
        for (kind, names) in [
            ("state", &self.states),
            ("input", &self.inputs),
            ("disturbance", &self.disturbances),
            ("output", &self.outputs),
        ] {
            for (i, n) in names.iter().enumerate() {
                if names[..i].contains(n) {
                    return Err(ModelError::Invalid(format!("duplicate {kind} name `{n}`")));
                }
            }
        }
        Ok(())
    }

    /// Exact zero-order-hold discretisation at `dt_s`. A discrete model is returned as is
    /// when its step equals `dt_s` (to 1e-12 relative) and is otherwise an error: resampling
    /// a discrete model is not supported (it would need a matrix logarithm).
    pub fn discretise(&self, dt_s: f64) -> Result<StateSpace, ModelError> {
        if let Some(dt) = self.dt_s {
            if ((dt - dt_s) / dt_s).abs() < 1e-12 {
                return Ok(self.clone());
            }
            return Err(ModelError::Invalid(format!(
                "the model is discrete with dt = {dt} s but the simulation step is {dt_s} s; \
                 give a continuous model or set the study's dt_s to the model's"
            )));
        }
        let (nu, nw) = (self.nu(), self.nw());
        let mut bb = DMatrix::zeros(self.nx(), nu + nw);
        bb.columns_mut(0, nu).copy_from(&self.b);
        bb.columns_mut(nu, nw).copy_from(&self.bw);
        let (ad, bd) = linalg::zoh(&self.a, &bb, dt_s);
        Ok(StateSpace {
            a: ad,
            b: bd.columns(0, nu).into_owned(),
            bw: bd.columns(nu, nw).into_owned(),
            dt_s: Some(dt_s),
            ..self.clone()
        })
    }

    /// Index of a state by name.
    pub fn state_index(&self, name: &str) -> Option<usize> {
        self.states.iter().position(|s| s == name)
    }
    /// Index of an output by name.
    pub fn output_index(&self, name: &str) -> Option<usize> {
        self.outputs.iter().position(|s| s == name)
    }
    /// Index of a control input by name.
    pub fn input_index(&self, name: &str) -> Option<usize> {
        self.inputs.iter().position(|s| s == name)
    }
}

/// Builds a `DMatrix` from row-major rows (test and model-building helper).
pub fn matrix(rows: &[&[f64]]) -> DMatrix<f64> {
    let r = rows.len();
    let c = rows.first().map_or(0, |row| row.len());
    DMatrix::from_fn(r, c, |i, j| rows[i][j])
}

/// Names `prefix1..prefixN`.
pub fn numbered(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("{prefix}{i}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn double_integrator() -> StateSpace {
        StateSpace {
            a: matrix(&[&[0.0, 1.0], &[0.0, 0.0]]),
            b: matrix(&[&[0.0], &[1.0]]),
            bw: matrix(&[&[1.0], &[0.0]]),
            c: matrix(&[&[1.0, 0.0]]),
            d: DMatrix::zeros(1, 1),
            dw: DMatrix::zeros(1, 1),
            dt_s: None,
            states: vec!["p".into(), "v".into()],
            inputs: vec!["f".into()],
            disturbances: vec!["g".into()],
            outputs: vec!["p".into()],
        }
    }

    #[test]
    fn discretise_double_integrator_matches_closed_form() {
        // Ad = [[1, T], [0, 1]], Bd = [T²/2, T], Bwd = [T, 0] for x' = [v; u] + [w; 0].
        let t = 0.1;
        let d = double_integrator().discretise(t).expect("discretise");
        let want_a = matrix(&[&[1.0, t], &[0.0, 1.0]]);
        assert!((d.a - want_a).norm() < 1e-14);
        assert!((d.b - matrix(&[&[t * t / 2.0], &[t]])).norm() < 1e-14);
        assert!((d.bw - matrix(&[&[t], &[0.0]])).norm() < 1e-14);
    }

    #[test]
    fn validate_rejects_wrong_sizes_and_duplicates() {
        let mut s = double_integrator();
        s.c = DMatrix::zeros(2, 2);
        assert!(s.validate().is_err());
        let mut s = double_integrator();
        s.states = vec!["p".into(), "p".into()];
        assert!(s.validate().is_err());
        assert!(double_integrator().validate().is_ok());
    }

    #[test]
    fn discrete_model_with_other_step_is_rejected() {
        let d = double_integrator().discretise(0.1).expect("discretise");
        assert!(d.discretise(0.2).is_err());
        assert!(d.discretise(0.1).is_ok());
    }
}
