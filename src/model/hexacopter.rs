//! The linear hover model of the hexacopter of Suicmez & Kutay (MODELS.md §5), with the
//! rotor mixer and per-rotor thrust limits, as a `ModelFamily` over mass, inertias, drag and
//! rotor constants.
//!
//! States [φ, φ', θ, θ', ψ, ψ', z, z', ∫φ, ∫θ, ∫ψ, ∫z] (rad, rad/s, …, m, m/s, rad s, …,
//! m s); inputs the virtual wrench deviation [Fz, Mx, My, Mz] (N, N m); references (rad, m).
//! The integrators integrate the *tracking error*: the references
//! φ_ref, θ_ref, ψ_ref, z_ref enter as disturbance channels on the integrator rows (−1), so a
//! commanded attitude is an equilibrium. Outputs are the twelve states (C = I as in the seed).
//! Actuators are the six rotor thrusts T1..T6 (N, absolute): the mixer maps the wrench to
//! thrusts with pinv(T) about the hover thrust m g / 6, limits k_f n_min² ≤ T_i ≤ k_f n_max².

use nalgebra::{DMatrix, DVector};

use super::plant::{Actuation, ModelFamily, ParamInfo, Plant, Units, param};
use super::state_space::numbered;
use super::{ModelError, StateSpace};

/// Built-in `hexacopter_linear` model.
pub struct Hexacopter {
    params: Vec<ParamInfo>,
}

impl Default for Hexacopter {
    fn default() -> Self {
        let p = ParamInfo::new;
        Hexacopter {
            params: vec![
                p("mass", 0.8, "mass, kg"),
                p("Ixx", 1.8e-3, "roll inertia, kg m²"),
                p("Iyy", 1.8e-3, "pitch inertia, kg m²"),
                p("Izz", 3.2e-3, "yaw inertia, kg m²"),
                p("kdv", 0.3, "vertical drag, N s/m"),
                p("kf", 5.7e-8, "rotor thrust constant, N/rpm²"),
                p("kt", 0.016, "rotor torque per thrust, m"),
                p("arm", 0.17, "rotor arm (assumed, not in the seed), m"),
                p("n_min", 2000.0, "minimum rotor speed, rpm"),
                p("n_max", 5500.0, "maximum rotor speed, rpm"),
                p("g", 9.81, "gravity, m/s²"),
            ],
        }
    }
}

/// The wrench-per-thrust matrix T (4 × 6) of the seed's eq. (3), with cos 30° exact.
pub fn mixer_matrix(arm_m: f64, kt_m: f64) -> DMatrix<f64> {
    let s = 3f64.sqrt() / 2.0 * arm_m;
    let d = arm_m;
    let k = kt_m;
    #[rustfmt::skip]
    let t = DMatrix::from_row_slice(4, 6, &[
        1.0,  1.0,      1.0,     1.0, 1.0,     1.0,
        0.0,  -s,       -s,      0.0, s,       s,
        -d,   -0.5 * d, 0.5 * d, d,   0.5 * d, -0.5 * d,
        -k,   k,        -k,      k,   -k,      k,
    ]);
    t
}

impl ModelFamily for Hexacopter {
    fn name(&self) -> &str {
        "hexacopter_linear"
    }

    fn parameters(&self) -> &[ParamInfo] {
        &self.params
    }

    #[allow(non_snake_case, reason = "inertia names")]
    fn build(&self, v: &[f64]) -> Result<Plant, ModelError> {
        let g = |n| param(&self.params, v, n);
        let (m, Ixx, Iyy, Izz, kdv) = (g("mass"), g("Ixx"), g("Iyy"), g("Izz"), g("kdv"));
        let (kf, kt, arm, n_min, n_max, grav) =
            (g("kf"), g("kt"), g("arm"), g("n_min"), g("n_max"), g("g"));
        for (name, val) in [("mass", m), ("Ixx", Ixx), ("Iyy", Iyy), ("Izz", Izz), ("kf", kf)] {
            if !(val > 0.0) {
                return Err(ModelError::Invalid(format!(
                    "hexacopter_linear: {name} must be positive, got {val}"
                )));
            }
        }
        if !(n_min < n_max) {
            return Err(ModelError::Invalid("hexacopter_linear: n_min must be < n_max".into()));
        }
        let mut a = DMatrix::zeros(12, 12);
        for (row, col) in [(0, 1), (2, 3), (4, 5), (6, 7), (8, 0), (9, 2), (10, 4), (11, 6)] {
            a[(row, col)] = 1.0;
        }
        a[(7, 7)] = -kdv / m;
        let mut b = DMatrix::zeros(12, 4);
        b[(7, 0)] = 1.0 / m;
        b[(1, 1)] = 1.0 / Ixx;
        b[(3, 2)] = 1.0 / Iyy;
        b[(5, 3)] = 1.0 / Izz;
        let mut bw = DMatrix::zeros(12, 4);
        for (k, row) in [8, 9, 10, 11].into_iter().enumerate() {
            bw[(row, k)] = -1.0;
        }
        let states: Vec<String> =
            ["phi", "phi_dot", "theta", "theta_dot", "psi", "psi_dot", "z", "z_dot"]
                .iter()
                .map(|s| s.to_string())
                .chain(["int_phi", "int_theta", "int_psi", "int_z"].iter().map(|s| s.to_string()))
                .collect();
        let model = StateSpace {
            a,
            b,
            bw,
            c: DMatrix::identity(12, 12),
            d: DMatrix::zeros(12, 4),
            dw: DMatrix::zeros(12, 4),
            dt_s: None,
            outputs: states.clone(),
            states,
            inputs: ["Fz", "Mx", "My", "Mz"].iter().map(|s| s.to_string()).collect(),
            disturbances: ["phi_ref", "theta_ref", "psi_ref", "z_ref"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
        };
        model.validate()?;
        let t = mixer_matrix(arm, kt);
        let pinv = t.clone().pseudo_inverse(1e-12).map_err(|e| {
            ModelError::Invalid(format!("hexacopter_linear: mixer has no pseudo-inverse: {e}"))
        })?;
        let hover = m * grav / 6.0;
        let actuation = Actuation {
            names: numbered("T", 6),
            to_actuator: pinv,
            trim: DVector::from_element(6, hover),
            to_input: t,
            lower: vec![kf * n_min * n_min; 6],
            upper: vec![kf * n_max * n_max; 6],
            rate_limit_per_s: vec![f64::INFINITY; 6],
            mixer: true,
        };
        // The integrators integrate a tracking error over time: rad s and m s.
        let kinematic = ["rad", "rad/s", "rad", "rad/s", "rad", "rad/s", "m", "m/s"];
        let state_units: Vec<&str> =
            kinematic.iter().copied().chain(["rad s", "rad s", "rad s", "m s"]).collect();
        let mut units = Units::of(
            &state_units,
            &["N", "N m", "N m", "N m"],
            &["rad", "rad", "rad", "m"],
            &state_units,
        );
        // Rotor thrusts, absolute (the limits k_f n² are thrusts too).
        units.actuators = vec!["N".to_string(); 6];
        Ok(Plant {
            model,
            actuation,
            units,
            gust_stations: vec![],
            reference_inputs: vec![(0, 0), (2, 1), (4, 2), (6, 3)],
            notes: vec![
                "Linear hover model of Suicmez & Kutay (eq. 7–8); the integrators integrate the \
                 tracking error. Mixer of eq. (3) with arm d = 0.17 m (assumed); per-rotor thrust \
                 limits k_f n² for 2000 ≤ n ≤ 5500 rpm (the paper constrained net force only)."
                    .into(),
                format!(
                    "Hover thrust {hover:.3} N per rotor ({:.0} rpm); limits {:.3}–{:.3} N, i.e. \
                     +{:.3} / −{:.3} N about trim: asymmetric.",
                    (hover / kf).sqrt(),
                    kf * n_min * n_min,
                    kf * n_max * n_max,
                    kf * n_max * n_max - hover,
                    hover - kf * n_min * n_min
                ),
            ],
        })
    }
}

/// Rotor speed (rpm) for a thrust (N) under k_f (N/rpm²); NaN for negative thrust.
pub fn rotor_speed_rpm(thrust_n: f64, kf: f64) -> f64 {
    if thrust_n < 0.0 { f64::NAN } else { (thrust_n / kf).sqrt() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hexacopter_b_matches_seed_entries() {
        // Seed eq. (8): 555.56 (φ'' ← Mx, θ'' ← My), 312.5 (ψ'' ← Mz), 1.25 (z'' ← Fz), −0.375.
        let h = Hexacopter::default();
        let p = h.build(&h.nominal()).expect("build");
        let b = &p.model.b;
        assert!((b[(1, 1)] - 555.555_555).abs() < 1e-3);
        assert!((b[(3, 2)] - 555.555_555).abs() < 1e-3);
        assert!((b[(5, 3)] - 312.5).abs() < 1e-9);
        assert!((b[(7, 0)] - 1.25).abs() < 1e-12);
        assert!((p.model.a[(7, 7)] + 0.375).abs() < 1e-12);
    }

    #[test]
    fn hexacopter_limits_and_hover_match_models_md() {
        // MODELS.md §5: hover 4790 rpm; T ∈ [0.228, 1.724] N; +0.416 / −1.08 N about trim.
        let h = Hexacopter::default();
        let p = h.build(&h.nominal()).expect("build");
        let act = &p.actuation;
        assert!((rotor_speed_rpm(act.trim[0], 5.7e-8) - 4790.0).abs() < 5.0);
        assert!((act.lower[0] - 0.228).abs() < 1e-9);
        assert!((act.upper[0] - 1.72425).abs() < 1e-9);
        assert!((act.upper[0] - act.trim[0] - 0.416).abs() < 1e-3);
        assert!((act.trim[0] - act.lower[0] - 1.08).abs() < 1e-3);
        // The mixer round trip is the identity on the wrench: T · pinv(T) = I.
        let rt = &act.to_input * &act.to_actuator;
        assert!((rt - DMatrix::<f64>::identity(4, 4)).norm() < 1e-10);
    }
}
