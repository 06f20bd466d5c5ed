//! `StateSpace`: a linear model with named states, control inputs, disturbance inputs and
//! outputs, continuous or discrete; and its exact ZOH discretisation.
//!
//! Control inputs (`B`, `D`) and disturbance inputs (`Bw`, `Dw`) are kept apart because the
//! law drives the former and the scenario the latter. Both are held constant over a sample
//! when discretising (zero-order hold on `[u; w]`).

use nalgebra::DMatrix;

use super::ModelError;
use crate::linalg;

/// Largest magnitude of a model entry (model files, built-in models, and the discrete model
/// after ZOH). Any product of two entries then stays finite (1e300 < f64::MAX ≈ 1.8e308),
/// which the design step (Riccati iterations form products like `B R⁻¹ Bᵀ`) relies on; no
/// physical model in consistent units comes near it.
pub const MAX_ENTRY: f64 = 1e150;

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

    /// Checks that there is at least one state, every matrix has the size the names imply,
    /// and every entry is finite with magnitude at most [`MAX_ENTRY`].
    pub fn validate(&self) -> Result<(), ModelError> {
        let (nx, nu, nw, ny) =
            (self.states.len(), self.inputs.len(), self.disturbances.len(), self.outputs.len());
        if nx == 0 {
            return Err(ModelError::Invalid(
                "the model has no states; a model needs at least one state".into(),
            ));
        }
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
            if let Some(i) = m.iter().position(|v| !(v.abs() <= MAX_ENTRY)) {
                // Column-major storage: entry i is row i % r, column i / r.
                let (row, col, v) = (i % r.max(1), i / r.max(1), m[i]);
                let what = if v.is_finite() {
                    format!("= {v:e} is beyond the bound |x| ≤ {MAX_ENTRY:e}")
                } else {
                    format!("is {v}; every model entry must be finite")
                };
                return Err(ModelError::Invalid(format!("{name}[{row}][{col}] {what}")));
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
    ///
    /// Errors also when the result is not finite or has an entry beyond [`MAX_ENTRY`] (a fast
    /// unstable mode, or a badly scaled `A`), naming the fastest mode and its growth per step.
    pub fn discretise(&self, dt_s: f64) -> Result<StateSpace, ModelError> {
        self.discretise_at(dt_s, "dt_s")
    }

    /// [`discretise`](Self::discretise), with `step` the study key that sets `dt_s`
    /// (`dt_s` for the simulation step, `sample_time_s` for a controller period), for the
    /// advice in an overflow message.
    pub(crate) fn discretise_at(&self, dt_s: f64, step: &str) -> Result<StateSpace, ModelError> {
        if let Some(dt) = self.dt_s {
            if ((dt - dt_s) / dt_s).abs() < 1e-12 {
                return Ok(self.clone());
            }
            return Err(ModelError::Invalid(format!(
                "the model is discrete with dt = {dt} s and cannot be resampled to a step of \
                 {dt_s} s (that would need a matrix logarithm); give a continuous model, or use \
                 the model's dt"
            )));
        }
        let (nx, nu, nw) = (self.nx(), self.nu(), self.nw());
        if !self.a.is_square() || self.b.nrows() != nx || self.bw.nrows() != nx {
            return Err(ModelError::Invalid(format!(
                "cannot discretise: A is {}×{}, B {}×{}, Bw {}×{}",
                self.a.nrows(),
                self.a.ncols(),
                self.b.nrows(),
                nu,
                self.bw.nrows(),
                nw
            )));
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(ModelError::Invalid(format!("cannot discretise at dt = {dt_s} s")));
        }
        let mut bb = DMatrix::zeros(nx, nu + nw);
        bb.columns_mut(0, nu).copy_from(&self.b);
        bb.columns_mut(nu, nw).copy_from(&self.bw);
        let (ad, bd) = linalg::zoh(&self.a, &bb, dt_s);
        // NaN counts as out of range (`!(NaN <= x)`).
        let largest =
            ad.iter().chain(bd.iter()).fold(0.0f64, |m, v| if v.abs() <= m { m } else { v.abs() });
        if !(largest <= MAX_ENTRY) {
            return Err(ModelError::Invalid(self.discretisation_overflow(dt_s, largest, step)));
        }
        Ok(StateSpace {
            a: ad,
            b: bd.columns(0, nu).into_owned(),
            bw: bd.columns(nu, nw).into_owned(),
            dt_s: Some(dt_s),
            ..self.clone()
        })
    }

    /// Why the ZOH at `dt_s` left the range of finite, bounded entries: the fastest mode of A
    /// when it explains it, else the scale of A.
    fn discretisation_overflow(&self, dt_s: f64, largest: f64, step: &str) -> String {
        let what = if largest.is_finite() {
            format!("entries up to {largest:.1e}, beyond the bound {MAX_ENTRY:e}")
        } else {
            "overflow".to_string()
        };
        let fastest = linalg::try_eigenvalues(&self.a).ok().and_then(|eigs| {
            eigs.into_iter().filter(|l| l.0.is_finite()).max_by(|x, y| x.0.total_cmp(&y.0))
        });
        // e^(growth) ≥ the bound: the mode alone explains the result.
        match fastest {
            Some(mode) if mode.0 * dt_s >= MAX_ENTRY.ln() => format!(
                "discretising at dt = {dt_s} s: the mode λ = {} 1/s grows by e^({:.0}) per step \
                 ({what}); reduce {step} or check the model",
                linalg::fmt_eig(mode),
                mode.0 * dt_s
            ),
            _ => {
                let a_max = self.a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                format!(
                    "discretising at dt = {dt_s} s: e^(A·dt) has {what} although no mode grows \
                     that fast: the model is too badly scaled (largest |A| entry {a_max:.1e}, \
                     times dt = {:.1e}); check its units",
                    a_max * dt_s
                )
            }
        }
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
        let e = d.discretise(0.2).expect_err("resampling").to_string();
        assert!(e.contains("discrete with dt = 0.1 s and cannot be resampled to a step of 0.2 s"));
        assert!(d.discretise(0.1).is_ok());
    }

    fn scalar(a: f64) -> StateSpace {
        StateSpace {
            a: matrix(&[&[a]]),
            b: matrix(&[&[1.0]]),
            bw: DMatrix::zeros(1, 0),
            c: matrix(&[&[1.0]]),
            d: DMatrix::zeros(1, 1),
            dw: DMatrix::zeros(1, 0),
            dt_s: None,
            states: vec!["x".into()],
            inputs: vec!["u".into()],
            disturbances: vec![],
            outputs: vec!["y".into()],
        }
    }

    #[test]
    fn discretise_refuses_a_fast_unstable_mode_naming_it_and_the_step() {
        // e^(4.1e5 · 0.002) = e^820 overflows f64 (e^709.8 is the largest finite).
        let e = scalar(4.1e5).discretise(0.002).expect_err("overflow").to_string();
        assert_eq!(
            e,
            "discretising at dt = 0.002 s: the mode λ = 4.100000e5 1/s grows by e^(820) per \
             step (overflow); reduce dt_s or check the model"
        );
        // e^(200 · 2) = 5.2e173 is finite but beyond the entry bound.
        let e = scalar(200.0).discretise(2.0).expect_err("beyond bound").to_string();
        assert!(
            e.contains("grows by e^(400) per step (entries up to 5.2e173, beyond the bound 1e150)"),
            "{e}"
        );
        // A fast *stable* mode is fine: e^(−820) is 0.
        assert!(scalar(-4.1e5).discretise(0.002).is_ok());
    }

    #[test]
    fn discretise_blames_scaling_when_no_mode_explains_the_overflow() {
        // Nilpotent A (both modes at 0): e^(A·10) = I + A·10 has an entry of 1e151.
        let mut s = double_integrator();
        s.a = matrix(&[&[0.0, 1e150], &[0.0, 0.0]]);
        let e = s.discretise(10.0).expect_err("beyond bound").to_string();
        assert!(
            e.contains("although no mode grows that fast: the model is too badly scaled"),
            "{e}"
        );
    }

    #[test]
    fn validate_refuses_no_states_and_names_bad_entries() {
        let mut s = double_integrator();
        s.states.clear();
        assert!(s.validate().expect_err("no states").to_string().contains("no states"));
        let mut s = double_integrator();
        s.c[(0, 1)] = f64::NAN;
        assert_eq!(
            s.validate().expect_err("nan").to_string(),
            "C[0][1] is NaN; every model entry must be finite"
        );
        let mut s = double_integrator();
        s.bw[(1, 0)] = -1e200;
        assert_eq!(
            s.validate().expect_err("huge").to_string(),
            "Bw[1][0] = -1e200 is beyond the bound |x| ≤ 1e150"
        );
    }
}
