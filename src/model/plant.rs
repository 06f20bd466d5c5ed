//! `Plant`: a state-space model together with what sits between the law and it — the
//! actuators (limits, rate limits, an optional mixer) — and the reference wiring; and the
//! `ModelFamily` trait that builds a plant for a parameter vector. The units of the plant's
//! signals ([`Units`]) travel with it.

use nalgebra::{DMatrix, DVector};

use super::{ModelError, StateSpace};

/// How law commands reach the plant: u_applied = to_input · clip(to_actuator · u + trim) − …
///
/// Without a mixer the actuators *are* the inputs (to_actuator = I, trim = 0). With a
/// mixer (the hexacopter: virtual wrench → six rotor thrusts) the limits act on each actuator
/// and the applied virtual input is mapped back: u = to_input · (a − trim).
#[derive(Debug, Clone, PartialEq)]
pub struct Actuation {
    /// Actuator names (equal to the input names without a mixer).
    pub names: Vec<String>,
    /// Actuator value per unit input (na × nu).
    pub to_actuator: DMatrix<f64>,
    /// Actuator value at trim (na), in the actuator's absolute units.
    pub trim: DVector<f64>,
    /// Input per actuator value deviation (nu × na); a left inverse of `to_actuator`.
    pub to_input: DMatrix<f64>,
    /// Lower limit per actuator, absolute (−∞ for none).
    pub lower: Vec<f64>,
    /// Upper limit per actuator, absolute (+∞ for none).
    pub upper: Vec<f64>,
    /// Rate limit per actuator in units per second (+∞ for none).
    pub rate_limit_per_s: Vec<f64>,
    /// Whether a mixer is present (otherwise actuators are the inputs themselves).
    pub mixer: bool,
}

impl Actuation {
    /// Actuators identical to the inputs, unlimited.
    pub fn direct(inputs: &[String]) -> Self {
        let n = inputs.len();
        Actuation {
            names: inputs.to_vec(),
            to_actuator: DMatrix::identity(n, n),
            trim: DVector::zeros(n),
            to_input: DMatrix::identity(n, n),
            lower: vec![f64::NEG_INFINITY; n],
            upper: vec![f64::INFINITY; n],
            rate_limit_per_s: vec![f64::INFINITY; n],
            mixer: false,
        }
    }

    /// Number of actuators.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there are no actuators.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}

/// The unit of every signal of a plant, aligned with the names of its model and actuators:
/// SI with angles in radians (`"m"`, `"m/s"`, `"rad"`, `"rad/s"`, `"N"`, `"N m"`, `"1"`
/// dimensionless; see [`crate::unit`]), `""` where unknown. Units never change with the
/// parameters; they are what the reports write beside every number.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Units {
    /// Per state (nx).
    pub states: Vec<String>,
    /// Per control input (nu).
    pub inputs: Vec<String>,
    /// Per disturbance input (nw).
    pub disturbances: Vec<String>,
    /// Per output (ny).
    pub outputs: Vec<String>,
    /// Per actuator (na); equal to `inputs` without a mixer.
    pub actuators: Vec<String>,
}

impl Units {
    /// Every unit unknown (`""`), sized for `model` and `actuation`.
    pub fn unknown(model: &StateSpace, actuation: &Actuation) -> Self {
        let blank = |n: usize| vec![String::new(); n];
        Units {
            states: blank(model.nx()),
            inputs: blank(model.nu()),
            disturbances: blank(model.nw()),
            outputs: blank(model.ny()),
            actuators: blank(actuation.len()),
        }
    }

    /// Units given as a list of strings (built-in models).
    pub fn of(states: &[&str], inputs: &[&str], disturbances: &[&str], outputs: &[&str]) -> Self {
        let v = |s: &[&str]| s.iter().map(|u| u.to_string()).collect::<Vec<_>>();
        Units {
            states: v(states),
            inputs: v(inputs),
            disturbances: v(disturbances),
            outputs: v(outputs),
            actuators: v(inputs),
        }
    }
}

/// A plant ready to simulate or design on: a model plus its actuation and reference wiring.
#[derive(Debug, Clone)]
pub struct Plant {
    /// The linear model (continuous or discrete), in deviation coordinates about trim.
    pub model: StateSpace,
    /// Actuators between law and plant.
    pub actuation: Actuation,
    /// Disturbance channels driven by the reference of a state: (state index, disturbance
    /// index). Integrators of a tracking error (the hexacopter's ∫φ …) read the reference here.
    pub reference_inputs: Vec<(usize, usize)>,
    /// Frozen-field gust stations: (disturbance index, distance in metres aft of the gust
    /// reference point). A disturbance listed here is a vertical gust velocity that the station
    /// meets `distance / V` seconds after the reference point does (V the true airspeed), so a
    /// frozen gust field is fed to it as w_g(t − distance/V). The reference point is the gust
    /// sensor (the transport's alpha probe, distance 0). Empty for models whose disturbances are
    /// not stationed gusts (every model but `transport_gla`). A study's gust that names no
    /// channel acts on every station.
    pub gust_stations: Vec<(usize, f64)>,
    /// Notes to print in every report (model provenance, flags on questionable data).
    pub notes: Vec<String>,
    /// Units of the states, inputs, disturbances, outputs and actuators.
    pub units: Units,
    /// True airspeed (m/s) at which the plant penetrates a gust field, when the model
    /// knows it (a study's gust may then leave `airspeed_m_s` out).
    pub airspeed_m_s: Option<f64>,
}

impl Plant {
    /// Sets the unit of every signal called `name` — a state, control or disturbance input,
    /// output or actuator (a state and the output that reads it usually share a name, and
    /// an actuator without a mixer is its input). False when nothing is called `name`.
    pub fn set_unit(&mut self, name: &str, unit: &str) -> bool {
        let m = &self.model;
        let u = &mut self.units;
        let mut found = false;
        for (names, units) in [
            (&m.states, &mut u.states),
            (&m.inputs, &mut u.inputs),
            (&m.disturbances, &mut u.disturbances),
            (&m.outputs, &mut u.outputs),
            (&self.actuation.names, &mut u.actuators),
        ] {
            units.resize(names.len(), String::new());
            for (n, slot) in names.iter().zip(units.iter_mut()) {
                if n == name {
                    *slot = unit.to_string();
                    found = true;
                }
            }
        }
        found
    }
}

/// One named parameter of a model family, with its nominal value.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamInfo {
    /// Name used in study files (`[uncertainty.<name>]`).
    pub name: String,
    /// Nominal value.
    pub nominal: f64,
    /// Unit and meaning, for reports.
    pub doc: String,
}

impl ParamInfo {
    /// Convenience constructor.
    pub fn new(name: &str, nominal: f64, doc: &str) -> Self {
        ParamInfo { name: name.into(), nominal, doc: doc.into() }
    }
}

/// A model that can be built for any parameter vector (in the order of `parameters()`).
pub trait ModelFamily: Send + Sync {
    /// Model name as written in study files.
    fn name(&self) -> &str;
    /// The parameters and their nominal values.
    fn parameters(&self) -> &[ParamInfo];
    /// Builds the plant at `values` (same order and length as `parameters()`).
    fn build(&self, values: &[f64]) -> Result<Plant, ModelError>;

    /// Nominal parameter vector.
    fn nominal(&self) -> Vec<f64> {
        self.parameters().iter().map(|p| p.nominal).collect()
    }
    /// Index of a parameter by name.
    fn parameter_index(&self, name: &str) -> Option<usize> {
        self.parameters().iter().position(|p| p.name == name)
    }
}

/// Looks a parameter up in a `values` slice built for `params` (helper for built-in models).
pub(crate) fn param(params: &[ParamInfo], values: &[f64], name: &str) -> f64 {
    let i = params
        .iter()
        .position(|p| p.name == name)
        .unwrap_or_else(|| panic!("built-in model lacks its own parameter `{name}`"));
    values[i]
}
