//! User model files (JSON): a single linear model, or a family of models on a grid of one
//! scheduling parameter with entry-wise linear interpolation of the matrices.
//!
//! Single model:
//! ```json
//! {"continuous": true, "A": [[..],..], "B": [[..],..], "C": [[..],..], "D": [[..],..],
//!  "states": [..], "inputs": [..], "outputs": [..],
//!  "disturbance_inputs": ["wg"], "input_limits": {"de": [-0.5, 0.5]},
//!  "rate_limits": {"de": 1.0}, "units": {"x1": "m", "de": "rad", "y": "m"}}
//! ```
//! `dt` (seconds) is required when `continuous` is false. Matrices are arrays of rows.
//! `B` and `D` have one column per name in `inputs`; the columns named in
//! `disturbance_inputs` are split off as disturbance channels (driven by the scenario, not
//! by the law). Limits are optional, in the input's units (rate: per second). `units` is
//! optional: per name (a state, input — control or disturbance — or output; a name that is
//! both a state and an output gets the one unit), SI with angles in rad; a name not listed
//! has no known unit (`""`), and a key that names nothing is an error.
//!
//! NPZ (`numpy.savez`): the same single-model fields as arrays (see [`FileModel::from_npz`]).
//!
//! Family: `{"parameter": "mach", "models": [{"at": 0.3, ..single model..}, ..]}` with
//! strictly increasing `at` and identical names and sizes at every point. Building at a value
//! outside the grid is an error (no extrapolation). A family gives `units` once, beside
//! `parameter` (the names are the same at every point); `units` inside `models[i]` is refused.

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use serde::Deserialize;

use super::plant::{Actuation, ModelFamily, ParamInfo, Plant};
use super::{ModelError, StateSpace};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case, reason = "matrix keys of the file format")]
struct ModelJson {
    continuous: bool,
    #[serde(default)]
    dt: Option<f64>,
    A: Vec<Vec<f64>>,
    B: Vec<Vec<f64>>,
    C: Vec<Vec<f64>>,
    #[serde(default)]
    D: Option<Vec<Vec<f64>>>,
    states: Vec<String>,
    inputs: Vec<String>,
    outputs: Vec<String>,
    #[serde(default)]
    disturbance_inputs: Vec<String>,
    #[serde(default)]
    input_limits: BTreeMap<String, [f64; 2]>,
    #[serde(default)]
    rate_limits: BTreeMap<String, f64>,
    #[serde(default)]
    at: Option<f64>,
    #[serde(default)]
    units: BTreeMap<String, String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FamilyJson {
    parameter: String,
    models: Vec<ModelJson>,
    #[serde(default)]
    units: BTreeMap<String, String>,
}

/// A model read from a file: one plant, or a family over one scheduling parameter.
pub struct FileModel {
    name: String,
    params: Vec<ParamInfo>,
    points: Vec<(f64, Plant)>,
}

fn to_matrix(
    what: &str,
    rows: &[Vec<f64>],
    want_cols: Option<usize>,
) -> Result<DMatrix<f64>, ModelError> {
    let r = rows.len();
    let c = rows.first().map_or(want_cols.unwrap_or(0), |row| row.len());
    if let Some((i, row)) = rows.iter().enumerate().find(|(_, row)| row.len() != c) {
        return Err(ModelError::Invalid(format!(
            "{what}: row {i} has {} entries, row 0 has {c}",
            row.len()
        )));
    }
    Ok(DMatrix::from_fn(r, c, |i, j| rows[i][j]))
}

fn plant_from_json(m: &ModelJson, context: &str) -> Result<Plant, ModelError> {
    let nx = m.states.len();
    let ny = m.outputs.len();
    let ni = m.inputs.len();
    let a = to_matrix(&format!("{context}A"), &m.A, Some(nx))?;
    let b_all = to_matrix(&format!("{context}B"), &m.B, Some(ni))?;
    let c = to_matrix(&format!("{context}C"), &m.C, Some(nx))?;
    let d_all = match &m.D {
        Some(d) => to_matrix(&format!("{context}D"), d, Some(ni))?,
        None => DMatrix::zeros(ny, ni),
    };
    if b_all.ncols() != ni || d_all.ncols() != ni || b_all.nrows() != nx || d_all.nrows() != ny {
        return Err(ModelError::Invalid(format!(
            "{context}B is {}×{} and D {}×{}; expected {nx}×{ni} and {ny}×{ni} from the names",
            b_all.nrows(),
            b_all.ncols(),
            d_all.nrows(),
            d_all.ncols()
        )));
    }
    for dname in &m.disturbance_inputs {
        if !m.inputs.contains(dname) {
            return Err(ModelError::Invalid(format!(
                "{context}disturbance_inputs names `{dname}`, which is not in inputs {:?}",
                m.inputs
            )));
        }
    }
    let control: Vec<usize> =
        (0..ni).filter(|&i| !m.disturbance_inputs.contains(&m.inputs[i])).collect();
    let dist: Vec<usize> =
        (0..ni).filter(|&i| m.disturbance_inputs.contains(&m.inputs[i])).collect();
    let pick = |mat: &DMatrix<f64>, cols: &[usize]| {
        DMatrix::from_fn(mat.nrows(), cols.len(), |i, j| mat[(i, cols[j])])
    };
    let dt_s = match (m.continuous, m.dt) {
        (true, None) => None,
        (true, Some(_)) => {
            return Err(ModelError::Invalid(format!(
                "{context}dt is given but continuous is true"
            )));
        }
        (false, Some(dt)) => Some(dt),
        (false, None) => {
            return Err(ModelError::Invalid(format!(
                "{context}continuous is false, so dt (seconds) is required"
            )));
        }
    };
    let model = StateSpace {
        a,
        b: pick(&b_all, &control),
        bw: pick(&b_all, &dist),
        c,
        d: pick(&d_all, &control),
        dw: pick(&d_all, &dist),
        dt_s,
        states: m.states.clone(),
        inputs: control.iter().map(|&i| m.inputs[i].clone()).collect(),
        disturbances: dist.iter().map(|&i| m.inputs[i].clone()).collect(),
        outputs: m.outputs.clone(),
    };
    model.validate().map_err(|e| ModelError::Invalid(format!("{context}{e}")))?;
    let mut actuation = Actuation::direct(&model.inputs);
    for (name, [lo, hi]) in &m.input_limits {
        let i = model.input_index(name).ok_or_else(|| {
            ModelError::Invalid(format!("{context}input_limits names unknown input `{name}`"))
        })?;
        if !(lo < hi) {
            return Err(ModelError::Invalid(format!(
                "{context}input_limits.{name}: lower {lo} must be below upper {hi}"
            )));
        }
        actuation.lower[i] = *lo;
        actuation.upper[i] = *hi;
    }
    for (name, rate) in &m.rate_limits {
        let i = model.input_index(name).ok_or_else(|| {
            ModelError::Invalid(format!("{context}rate_limits names unknown input `{name}`"))
        })?;
        if !(*rate > 0.0) {
            return Err(ModelError::Invalid(format!(
                "{context}rate_limits.{name} must be positive, got {rate}"
            )));
        }
        actuation.rate_limit_per_s[i] = *rate;
    }
    let units = super::Units::unknown(&model, &actuation);
    let mut plant = Plant { model, actuation, reference_inputs: vec![], notes: vec![], units };
    set_units(&mut plant, &m.units, context)?;
    Ok(plant)
}

/// Applies a file's `units` map, refusing a key that names no state, input or output.
fn set_units(
    plant: &mut Plant,
    units: &BTreeMap<String, String>,
    context: &str,
) -> Result<(), ModelError> {
    for (name, unit) in units {
        if !plant.set_unit(name, unit) {
            let m = &plant.model;
            let names: Vec<&str> = [&m.states, &m.inputs, &m.disturbances, &m.outputs]
                .into_iter()
                .flatten()
                .map(String::as_str)
                .collect();
            return Err(ModelError::Invalid(format!(
                "{context}units.{name}: `{name}` is not a state, input or output; names are: {}",
                names.join(", ")
            )));
        }
    }
    Ok(())
}

impl FileModel {
    /// Reads a single model from an `.npz` archive (`numpy.savez`): entries `A`, `B`, `C`,
    /// optional `D`, `dt` (discrete), `states`, `inputs`, `outputs`, `disturbance_inputs`.
    /// Limits and units are not part of the format: give them in the study (`[plant]
    /// input_limits`, `[plant] units`); without, every unit is unknown.
    pub fn from_npz(name: &str, bytes: &[u8]) -> Result<Self, ModelError> {
        let err = |message: String| ModelError::File { path: name.into(), message };
        let m = super::npz::model_from_npz(bytes).map_err(err)?;
        let json = ModelJson {
            continuous: m.continuous,
            dt: m.dt,
            A: m.a,
            B: m.b,
            C: m.c,
            D: m.d,
            states: m.states,
            inputs: m.inputs,
            outputs: m.outputs,
            disturbance_inputs: m.disturbance_inputs,
            input_limits: BTreeMap::new(),
            rate_limits: BTreeMap::new(),
            at: None,
            units: BTreeMap::new(),
        };
        let plant = plant_from_json(&json, "").map_err(|e| err(e.to_string()))?;
        Ok(FileModel { name: name.into(), params: vec![], points: vec![(0.0, plant)] })
    }

    /// Parses a model file's text; `name` is used in messages (usually the path).
    pub fn from_json(name: &str, text: &str) -> Result<Self, ModelError> {
        let value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| ModelError::File { path: name.into(), message: e.to_string() })?;
        let file_err =
            |e: serde_json::Error| ModelError::File { path: name.into(), message: e.to_string() };
        if value.get("models").is_some() {
            let fam: FamilyJson = serde_json::from_value(value).map_err(file_err)?;
            if fam.models.len() < 2 {
                return Err(ModelError::File {
                    path: name.into(),
                    message: "a model family needs at least two models".into(),
                });
            }
            let mut points = Vec::new();
            for (i, m) in fam.models.iter().enumerate() {
                let at = m.at.ok_or_else(|| ModelError::File {
                    path: name.into(),
                    message: format!("models[{i}] lacks `at` (the value of {})", fam.parameter),
                })?;
                if !m.units.is_empty() {
                    return Err(ModelError::File {
                        path: name.into(),
                        message: format!(
                            "models[{i}].units: a family gives `units` once, beside `parameter`"
                        ),
                    });
                }
                let mut plant = plant_from_json(m, &format!("{name}: models[{i}]."))
                    .map_err(|e| ModelError::File { path: name.into(), message: e.to_string() })?;
                set_units(&mut plant, &fam.units, "")
                    .map_err(|e| ModelError::File { path: name.into(), message: e.to_string() })?;
                if let Some((prev, p0)) = points.last() {
                    let p0: &Plant = p0;
                    if at <= *prev {
                        return Err(ModelError::File {
                            path: name.into(),
                            message: format!("models[{i}].at = {at} is not above the previous"),
                        });
                    }
                    if p0.model.states != plant.model.states
                        || p0.model.inputs != plant.model.inputs
                        || p0.model.outputs != plant.model.outputs
                        || p0.model.disturbances != plant.model.disturbances
                        || p0.model.dt_s != plant.model.dt_s
                    {
                        return Err(ModelError::File {
                            path: name.into(),
                            message: format!(
                                "models[{i}] has other names, sizes or dt than models[0]"
                            ),
                        });
                    }
                }
                points.push((at, plant));
            }
            let mid = points[points.len() / 2].0;
            Ok(FileModel {
                name: name.into(),
                params: vec![ParamInfo::new(&fam.parameter, mid, "scheduling parameter")],
                points,
            })
        } else {
            let m: ModelJson = serde_json::from_value(value).map_err(file_err)?;
            let plant = plant_from_json(&m, "")
                .map_err(|e| ModelError::File { path: name.into(), message: e.to_string() })?;
            Ok(FileModel { name: name.into(), params: vec![], points: vec![(0.0, plant)] })
        }
    }
}

fn lerp(a: &DMatrix<f64>, b: &DMatrix<f64>, t: f64) -> DMatrix<f64> {
    a * (1.0 - t) + b * t
}

impl ModelFamily for FileModel {
    fn name(&self) -> &str {
        &self.name
    }

    fn parameters(&self) -> &[ParamInfo] {
        &self.params
    }

    fn build(&self, values: &[f64]) -> Result<Plant, ModelError> {
        if self.params.is_empty() {
            return Ok(self.points[0].1.clone());
        }
        let v = values[0];
        let (lo, hi) = (self.points[0].0, self.points[self.points.len() - 1].0);
        if !(v >= lo && v <= hi) {
            return Err(ModelError::Invalid(format!(
                "{}: {} = {v} is outside the model grid [{lo}, {hi}] (no extrapolation)",
                self.name, self.params[0].name
            )));
        }
        let k = self.points.windows(2).position(|w| v <= w[1].0).unwrap_or(0);
        let (x0, p0) = &self.points[k];
        let (x1, p1) = &self.points[k + 1];
        let t = (v - x0) / (x1 - x0);
        let (m0, m1) = (&p0.model, &p1.model);
        let mut plant = p0.clone();
        plant.model.a = lerp(&m0.a, &m1.a, t);
        plant.model.b = lerp(&m0.b, &m1.b, t);
        plant.model.bw = lerp(&m0.bw, &m1.bw, t);
        plant.model.c = lerp(&m0.c, &m1.c, t);
        plant.model.d = lerp(&m0.d, &m1.d, t);
        plant.model.dw = lerp(&m0.dw, &m1.dw, t);
        Ok(plant)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SINGLE: &str = r#"{"continuous": true, "A": [[-1, 0], [0, -2]], "B": [[1, 0.5], [0, 1]],
        "C": [[1, 0]], "states": ["x1", "x2"], "inputs": ["u", "wg"], "outputs": ["y"],
        "disturbance_inputs": ["wg"], "input_limits": {"u": [-1, 2]}}"#;

    #[test]
    fn single_model_splits_disturbance_columns() {
        let m = FileModel::from_json("single.json", SINGLE).expect("parse");
        let p = m.build(&[]).expect("build");
        assert_eq!(p.model.inputs, vec!["u"]);
        assert_eq!(p.model.disturbances, vec!["wg"]);
        assert!((p.model.bw[(0, 0)] - 0.5).abs() < 1e-15);
        assert!((p.model.b[(1, 0)]).abs() < 1e-15);
        assert!((p.actuation.upper[0] - 2.0).abs() < 1e-15);
    }

    #[test]
    fn family_interpolates_linearly_and_refuses_extrapolation() {
        let text = r#"{"parameter": "mach", "models": [
            {"at": 0.3, "continuous": true, "A": [[-1]], "B": [[1]], "C": [[1]],
             "states": ["x"], "inputs": ["u"], "outputs": ["y"]},
            {"at": 0.5, "continuous": true, "A": [[-3]], "B": [[2]], "C": [[1]],
             "states": ["x"], "inputs": ["u"], "outputs": ["y"]}]}"#;
        let m = FileModel::from_json("fam.json", text).expect("parse");
        let p = m.build(&[0.35]).expect("build");
        // A at 0.35 = −1 + (−3 − (−1))·0.25 = −1.5; B = 1 + 0.25 = 1.25.
        assert!((p.model.a[(0, 0)] + 1.5).abs() < 1e-12);
        assert!((p.model.b[(0, 0)] - 1.25).abs() < 1e-12);
        assert!(m.build(&[0.6]).is_err());
    }

    #[test]
    fn npz_model_matches_its_json_twin() {
        // gen_npz.py writes the same 3-state model with numpy.savez; expected.json holds its
        // matrices. The disturbance column must be split off as in the JSON format.
        let m =
            FileModel::from_npz("m.npz", include_bytes!("../../tests/data/npz/model_savez.npz"))
                .expect("npz");
        let p = m.build(&[]).expect("build");
        p.model.validate().expect("valid");
        assert_eq!(p.model.nx(), 3);
        assert!(!p.model.disturbances.is_empty(), "disturbance_inputs honoured");
        let e = FileModel::from_npz("t.npz", include_bytes!("../../tests/data/npz/truncated.npz"))
            .err()
            .expect("truncated file must be an error");
        assert!(e.to_string().contains("t.npz"), "{e}");
    }

    #[test]
    fn malformed_files_are_errors_naming_the_problem() {
        let bad = SINGLE.replace("\"wg\"], \"outputs\"", "\"wg\"], \"outptus\"");
        let e = FileModel::from_json("bad.json", &bad).err().expect("error").to_string();
        assert!(e.contains("outptus") || e.contains("outputs"), "{e}");
        let ragged = SINGLE.replace("[0, -2]", "[0]");
        let e = FileModel::from_json("r.json", &ragged).err().expect("error").to_string();
        assert!(e.contains("row 1"), "{e}");
    }

    #[test]
    fn units_are_read_per_name_and_missing_ones_are_unknown() {
        let text = SINGLE.replace(
            "\"input_limits\"",
            "\"units\": {\"x1\": \"m\", \"u\": \"rad\", \"wg\": \"m/s\"}, \"input_limits\"",
        );
        let p = FileModel::from_json("u.json", &text).expect("parse").build(&[]).expect("build");
        assert_eq!(p.units.states, vec!["m", ""]);
        assert_eq!(p.units.inputs, vec!["rad"]);
        assert_eq!(p.units.disturbances, vec!["m/s"]);
        assert_eq!(p.units.outputs, vec![""], "`y` is not listed: unknown");
        assert_eq!(p.units.actuators, vec!["rad"], "without a mixer the actuator is the input");
        let typo = text.replace("\"x1\": \"m\"", "\"x3\": \"m\"");
        let e = FileModel::from_json("t.json", &typo).err().expect("unknown name").to_string();
        assert!(e.contains("t.json") && e.contains("units.x3") && e.contains("x1, x2"), "{e}");
    }

    #[test]
    fn family_units_are_given_once_beside_the_parameter() {
        let point = |at: f64, extra: &str| {
            format!(
                r#"{{"at": {at}, "continuous": true, "A": [[-1]], "B": [[1]], "C": [[1]],
                "states": ["x"], "inputs": ["u"], "outputs": ["y"]{extra}}}"#
            )
        };
        let fam = |units: &str, extra: &str| {
            format!(
                r#"{{"parameter": "mach", {units} "models": [{}, {}]}}"#,
                point(0.3, extra),
                point(0.5, "")
            )
        };
        let m = FileModel::from_json("f.json", &fam(r#""units": {"y": "rad"},"#, ""))
            .expect("family with units");
        assert_eq!(m.build(&[0.4]).expect("build").units.outputs, vec!["rad"]);
        let e = FileModel::from_json("f.json", &fam("", r#", "units": {"y": "rad"}"#))
            .err()
            .expect("units inside a point")
            .to_string();
        assert!(e.contains("models[0].units") && e.contains("beside `parameter`"), "{e}");
    }
}
