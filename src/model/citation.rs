//! The Cessna Citation II longitudinal model of Nikkhah et al. (MODELS.md §3), with the two
//! typo corrections, as a `ModelFamily` whose parameters are the stability derivatives.
//!
//! States [u, w, q, theta, h] (m/s, m/s, rad/s, rad, m), input δe (rad), one disturbance: a
//! vertical gust velocity `wg` (m/s, positive up-wash entering like −w in the aerodynamic
//! terms; not in the seed, added so gust studies can use the model). Outputs: the five states
//! plus the angle of attack α = w/U0 (rad) and the flight-path angle γ = θ − α (rad).

use nalgebra::DMatrix;

use super::plant::{Actuation, ModelFamily, ParamInfo, Plant, Units, param};
use super::{ModelError, StateSpace};

/// Built-in `citation` model.
pub struct Citation {
    params: Vec<ParamInfo>,
}

impl Default for Citation {
    fn default() -> Self {
        let p = ParamInfo::new;
        Citation {
            params: vec![
                p("Xu", -0.0072, "X_u, 1/s"),
                p("Xw", 0.1532, "X_w, 1/s"),
                p("Xde", 15.8181, "X_δe, m/s² per rad"),
                p("Zu", -0.6753, "Z_u, 1/s"),
                p("Zw", -1.7716, "Z_w, 1/s"),
                p("Zde", 0.0, "Z_δe, m/s² per rad"),
                p("Mu", 0.0, "M_u, 1/(m s)"),
                p("Mw", -0.0593, "M_w, 1/(m s)"),
                p("Mq", -1.3017, "M_q, 1/s"),
                p("Mde", -24.0336, "M_δe, 1/s² per rad"),
                p("U0", 225.0, "trim airspeed, m/s"),
                p("g", 9.81, "gravity, m/s²"),
                p("theta0", 0.0, "trim pitch angle, rad"),
                p("de_max", 0.5, "elevator deflection limit |δe|, rad"),
            ],
        }
    }
}

/// The flags MODELS.md asks every Citation report to print (not to "fix").
pub const CITATION_NOTES: &[&str] = &[
    "Citation II model of Nikkhah et al. (2023), corrected: the θ row is θ' = q (the paper \
     prints a spurious 1 in the h column) and M_δe sits in the q row of B (printed in the θ row).",
    "Flag: Z_u = −0.6753 1/s is 6–8× larger than public Citation data suggest.",
    "Flag: X_δe = 15.8 with Z_δe = 0 looks like a throttle column, not an elevator.",
    "Flag: U0 = 225 m/s is above the Citation II cruise speed.",
];

impl ModelFamily for Citation {
    fn name(&self) -> &str {
        "citation"
    }

    fn parameters(&self) -> &[ParamInfo] {
        &self.params
    }

    #[allow(non_snake_case, reason = "stability-derivative names")]
    fn build(&self, v: &[f64]) -> Result<Plant, ModelError> {
        let g = |n| param(&self.params, v, n);
        let (Xu, Xw, Xde, Zu, Zw, Zde) = (g("Xu"), g("Xw"), g("Xde"), g("Zu"), g("Zw"), g("Zde"));
        let (Mu, Mw, Mq, Mde) = (g("Mu"), g("Mw"), g("Mq"), g("Mde"));
        let (U0, grav, th0, de_max) = (g("U0"), g("g"), g("theta0"), g("de_max"));
        if !(U0 > 0.0) {
            return Err(ModelError::Invalid(format!("citation: U0 must be positive, got {U0}")));
        }
        if !(de_max > 0.0) {
            return Err(ModelError::Invalid(format!("citation: de_max must be > 0, got {de_max}")));
        }
        #[rustfmt::skip]
        let a = DMatrix::from_row_slice(5, 5, &[
            Xu,  Xw,   0.0, -grav * th0.cos(), 0.0,
            Zu,  Zw,   U0,  -grav * th0.sin(), 0.0,
            Mu,  Mw,   Mq,   0.0,              0.0,
            0.0, 0.0,  1.0,  0.0,              0.0,
            0.0, -1.0, 0.0,  U0,               0.0,
        ]);
        let b = DMatrix::from_column_slice(5, 1, &[Xde, Zde, Mde, 0.0, 0.0]);
        // A vertical gust wg changes the aerodynamic angle of attack like −w does.
        let bw = DMatrix::from_column_slice(5, 1, &[-Xw, -Zw, -Mw, 0.0, 0.0]);
        let mut c = DMatrix::zeros(7, 5);
        for i in 0..5 {
            c[(i, i)] = 1.0;
        }
        c[(5, 1)] = 1.0 / U0;
        c[(6, 3)] = 1.0;
        c[(6, 1)] = -1.0 / U0;
        let names = |s: &[&str]| s.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let model = StateSpace {
            a,
            b,
            bw,
            c,
            d: DMatrix::zeros(7, 1),
            dw: DMatrix::zeros(7, 1),
            dt_s: None,
            states: names(&["u", "w", "q", "theta", "h"]),
            inputs: names(&["de"]),
            disturbances: names(&["wg"]),
            outputs: names(&["u", "w", "q", "theta", "h", "alpha", "gamma"]),
        };
        model.validate()?;
        let mut actuation = Actuation::direct(&model.inputs);
        actuation.lower = vec![-de_max];
        actuation.upper = vec![de_max];
        Ok(Plant {
            model,
            actuation,
            gust_stations: vec![],
            reference_inputs: vec![],
            notes: CITATION_NOTES.iter().map(|s| s.to_string()).collect(),
            units: Units::of(
                &["m/s", "m/s", "rad/s", "rad", "m"],
                &["rad"],
                &["m/s"],
                &["m/s", "m/s", "rad/s", "rad", "m", "rad", "rad"],
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg;

    #[test]
    fn citation_open_loop_eigenvalues_match_models_md() {
        // MODELS.md §3: 0 (altitude), short period −1.535 ± 3.655j, phugoid −0.0054 ± 0.158j.
        let c = Citation::default();
        let p = c.build(&c.nominal()).expect("build");
        let mut ev = linalg::eigenvalues(&p.model.a);
        ev.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
        let want = [(-1.535, -3.655), (-1.535, 3.655), (-0.0054, -0.158), (-0.0054, 0.158)];
        for (re, im) in want {
            assert!(
                ev.iter().any(|e| (e.0 - re).abs() < 2e-3 && (e.1 - im).abs() < 2e-3),
                "missing eigenvalue {re}+{im}j in {ev:?}"
            );
        }
        assert!(ev.iter().any(|e| e.0.abs() < 1e-9 && e.1.abs() < 1e-9), "no zero eigenvalue");
    }

    #[test]
    fn citation_alpha_output_is_w_over_u0() {
        let c = Citation::default();
        let p = c.build(&c.nominal()).expect("build");
        let i = p.model.output_index("alpha").expect("alpha");
        assert!((p.model.c[(i, 1)] - 1.0 / 225.0).abs() < 1e-15);
    }
}
