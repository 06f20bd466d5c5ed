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
//!
//! Validation, with the file, key and index named in every message:
//! * a model has at least one state (controls may all be disturbances: an open loop needs
//!   none, and the designs that do say so), and at most [`MAX_DIMENSION`] states, inputs and
//!   outputs;
//! * every matrix entry, `dt`, `at` and rate limit is finite with magnitude at most
//!   [`MAX_ENTRY`] (1e150), so that a product of two entries stays finite; Python's
//!   `json.dump` tokens `NaN`, `Infinity` and `-Infinity` are read only to be refused by
//!   name, except that `-Infinity`/`Infinity` may stand for "no
//!   limit" as the lower/upper value of an `input_limits` pair, as `-inf`/`inf` may in a
//!   study's `[plant] input_limits`.

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use serde::Deserialize;

use super::json_tokens::{self, Num};
use super::plant::{Actuation, ModelFamily, ParamInfo, Plant};
use super::{MAX_ENTRY, ModelError, StateSpace};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case, reason = "matrix keys of the file format")]
struct ModelJson {
    continuous: bool,
    #[serde(default)]
    dt: Option<Num>,
    A: Vec<Vec<Num>>,
    B: Vec<Vec<Num>>,
    C: Vec<Vec<Num>>,
    #[serde(default)]
    D: Option<Vec<Vec<Num>>>,
    states: Vec<String>,
    inputs: Vec<String>,
    outputs: Vec<String>,
    #[serde(default)]
    disturbance_inputs: Vec<String>,
    #[serde(default)]
    input_limits: BTreeMap<String, [Num; 2]>,
    #[serde(default)]
    rate_limits: BTreeMap<String, Num>,
    #[serde(default)]
    at: Option<Num>,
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

/// Most states, inputs or outputs a model file may have. Far above the models squall is
/// built for (typically 1..=60 states; the design step is O(n³)), and low enough that a file
/// that only lists names cannot make the reader allocate terabytes (D defaults to ny × ni).
pub const MAX_DIMENSION: usize = 2000;

/// Where a model's numbers came from, for the hint in messages about non-finite entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    Json,
    Npz,
}

/// Refuses a non-finite or out-of-range number, naming it by `key` (e.g. `A[1][2]`).
fn check_number(key: &str, v: f64, source: Source) -> Result<(), String> {
    let python = |token: &str, value: &str| match source {
        Source::Json => format!(" (Python's json.dump writes {token} for {value})"),
        Source::Npz => String::new(),
    };
    if v.is_nan() {
        Err(format!(
            "{key} is NaN{}; every model entry must be finite",
            python("NaN", "float('nan')")
        ))
    } else if v.is_infinite() {
        let token = if v > 0.0 { "Infinity" } else { "-Infinity" };
        let value = if v > 0.0 { "float('inf')" } else { "-float('inf')" };
        Err(format!("{key} is {token}{}; every model entry must be finite", python(token, value)))
    } else if v.abs() > MAX_ENTRY {
        Err(format!(
            "{key} = {v:e} is out of range: model entries must have |x| ≤ {MAX_ENTRY:e} so that \
             products of entries stay finite; rescale the model (other units for that state or \
             input)"
        ))
    } else {
        Ok(())
    }
}

fn to_matrix(
    what: &str,
    rows: &[Vec<Num>],
    want_cols: Option<usize>,
    source: Source,
) -> Result<DMatrix<f64>, ModelError> {
    let r = rows.len();
    let c = rows.first().map_or(want_cols.unwrap_or(0), |row| row.len());
    if let Some((i, row)) = rows.iter().enumerate().find(|(_, row)| row.len() != c) {
        return Err(ModelError::Invalid(format!(
            "{what}: row {i} has {} entries, row 0 has {c}",
            row.len()
        )));
    }
    for (i, row) in rows.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            check_number(&format!("{what}[{i}][{j}]"), v.0, source).map_err(ModelError::Invalid)?;
        }
    }
    Ok(DMatrix::from_fn(r, c, |i, j| rows[i][j].0))
}

fn plant_from_json(m: &ModelJson, context: &str, source: Source) -> Result<Plant, ModelError> {
    let nx = m.states.len();
    let ny = m.outputs.len();
    let ni = m.inputs.len();
    let invalid = |message: String| ModelError::Invalid(format!("{context}{message}"));
    for (what, n) in [("states", nx), ("inputs", ni), ("outputs", ny)] {
        // Checked before anything is allocated from the names (D defaults to ny × ni zeros).
        if n > MAX_DIMENSION {
            return Err(invalid(format!("{n} {what}: at most {MAX_DIMENSION} are supported")));
        }
    }
    if nx == 0 || m.A.is_empty() {
        return Err(invalid(format!(
            "the model has no states ({} state names, A has {} rows); a model needs at least \
             one state",
            nx,
            m.A.len()
        )));
    }
    let a = to_matrix(&format!("{context}A"), &m.A, Some(nx), source)?;
    let b_all = to_matrix(&format!("{context}B"), &m.B, Some(ni), source)?;
    let c = to_matrix(&format!("{context}C"), &m.C, Some(nx), source)?;
    let d_all = match &m.D {
        Some(d) => to_matrix(&format!("{context}D"), d, Some(ni), source)?,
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
        (false, Some(Num(dt))) => {
            check_number(&format!("{context}dt"), dt, source).map_err(ModelError::Invalid)?;
            Some(dt)
        }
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
    for (name, [Num(lo), Num(hi)]) in &m.input_limits {
        let i = model.input_index(name).ok_or_else(|| {
            ModelError::Invalid(format!("{context}input_limits names unknown input `{name}`"))
        })?;
        // An infinite bound on its own side means "none" (as `-inf`/`inf` in a study's
        // `[plant] input_limits`); anything else non-finite or huge is refused.
        for (k, v, upper) in [(0, *lo, false), (1, *hi, true)] {
            if !(v.is_infinite() && (v > 0.0) == upper) {
                check_number(&format!("{context}input_limits.{name}[{k}]"), v, source)
                    .map_err(ModelError::Invalid)?;
            }
        }
        if !(lo < hi) {
            return Err(ModelError::Invalid(format!(
                "{context}input_limits.{name}: lower {lo} must be below upper {hi}"
            )));
        }
        actuation.lower[i] = *lo;
        actuation.upper[i] = *hi;
    }
    for (name, Num(rate)) in &m.rate_limits {
        let i = model.input_index(name).ok_or_else(|| {
            ModelError::Invalid(format!("{context}rate_limits names unknown input `{name}`"))
        })?;
        check_number(&format!("{context}rate_limits.{name}"), *rate, source)
            .map_err(ModelError::Invalid)?;
        if !(*rate > 0.0) {
            return Err(ModelError::Invalid(format!(
                "{context}rate_limits.{name} must be positive, got {rate}"
            )));
        }
        actuation.rate_limit_per_s[i] = *rate;
    }
    let units = super::Units::unknown(&model, &actuation);
    let mut plant = Plant {
        model,
        actuation,
        reference_inputs: vec![],
        gust_stations: vec![],
        notes: vec![],
        units,
    };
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
        let nums = |rows: Vec<Vec<f64>>| -> Vec<Vec<Num>> {
            rows.into_iter().map(|r| r.into_iter().map(Num).collect()).collect()
        };
        let json = ModelJson {
            continuous: m.continuous,
            dt: m.dt.map(Num),
            A: nums(m.a),
            B: nums(m.b),
            C: nums(m.c),
            D: m.d.map(nums),
            states: m.states,
            inputs: m.inputs,
            outputs: m.outputs,
            disturbance_inputs: m.disturbance_inputs,
            input_limits: BTreeMap::new(),
            rate_limits: BTreeMap::new(),
            at: None,
            units: BTreeMap::new(),
        };
        let plant = plant_from_json(&json, "", Source::Npz).map_err(|e| err(e.to_string()))?;
        Ok(FileModel { name: name.into(), params: vec![], points: vec![(0.0, plant)] })
    }

    /// Parses a model file's text; `name` is used in messages (usually the path).
    pub fn from_json(name: &str, text: &str) -> Result<Self, ModelError> {
        let file_err = |message: String| ModelError::File { path: name.into(), message };
        // Python's NaN/Infinity tokens are read as numbers here, to be refused by name below.
        let rewritten = json_tokens::rewrite(text);
        let json_err = |e: serde_json::Error| file_err(rewritten.error(&e));
        let value: serde_json::Value = serde_json::from_str(&rewritten.text).map_err(json_err)?;
        if value.get("models").is_none() {
            // Typed parse of the text itself (not of `value`), so errors carry line/column.
            let m: ModelJson = serde_json::from_str(&rewritten.text).map_err(json_err)?;
            let plant =
                plant_from_json(&m, "", Source::Json).map_err(|e| file_err(e.to_string()))?;
            return Ok(FileModel { name: name.into(), params: vec![], points: vec![(0.0, plant)] });
        }
        let fam: FamilyJson = serde_json::from_str(&rewritten.text).map_err(json_err)?;
        if fam.models.len() < 2 {
            return Err(file_err("a model family needs at least two models".into()));
        }
        let mut points: Vec<(f64, Plant)> = Vec::new();
        for (i, m) in fam.models.iter().enumerate() {
            let Some(Num(at)) = m.at else {
                return Err(file_err(format!(
                    "models[{i}] lacks `at` (the value of {})",
                    fam.parameter
                )));
            };
            check_number(&format!("models[{i}].at"), at, Source::Json).map_err(file_err)?;
            if !m.units.is_empty() {
                return Err(file_err(format!(
                    "models[{i}].units: a family gives `units` once, beside `parameter`"
                )));
            }
            let mut plant = plant_from_json(m, &format!("models[{i}]."), Source::Json)
                .map_err(|e| file_err(e.to_string()))?;
            set_units(&mut plant, &fam.units, "").map_err(|e| file_err(e.to_string()))?;
            if let Some((prev, p0)) = points.last() {
                if at <= *prev {
                    return Err(file_err(format!(
                        "models[{i}].at = {at} is not above the previous ({prev})"
                    )));
                }
                if p0.model.states != plant.model.states
                    || p0.model.inputs != plant.model.inputs
                    || p0.model.outputs != plant.model.outputs
                    || p0.model.disturbances != plant.model.disturbances
                    || p0.model.dt_s != plant.model.dt_s
                {
                    return Err(file_err(format!(
                        "models[{i}] has other names, sizes or dt than models[0]"
                    )));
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
        let Some(&v) = values.first() else {
            return Err(ModelError::Invalid(format!(
                "{}: no value given for {}",
                self.name, self.params[0].name
            )));
        };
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

    fn err(name: &str, text: &str) -> String {
        FileModel::from_json(name, text).err().expect("must be refused").to_string()
    }

    #[test]
    fn python_tokens_are_refused_naming_matrix_and_index() {
        // What json.dump({"A": [[-1.0, 0.0], [float('nan'), -2.0]], ...}) writes.
        let nan = SINGLE.replace("[0, -2]", "[NaN, -2]");
        assert_eq!(
            err("m.json", &nan),
            "model file m.json: A[1][0] is NaN (Python's json.dump writes NaN for \
             float('nan')); every model entry must be finite"
        );
        let inf = SINGLE.replace("[1, 0.5]", "[1, -Infinity]");
        let e = err("m.json", &inf);
        assert!(e.contains("B[0][1] is -Infinity (Python's json.dump writes -Infinity"), "{e}");
        let d = SINGLE.replace("\"C\": [[1, 0]]", "\"C\": [[1, 0]], \"D\": [[0, Infinity]]");
        assert!(err("m.json", &d).contains("D[0][1] is Infinity"), "{d}");
        let dt = SINGLE.replace("\"continuous\": true", "\"continuous\": false, \"dt\": NaN");
        assert!(err("m.json", &dt).contains("dt is NaN"));
        let rate =
            SINGLE.replace("\"input_limits\"", "\"rate_limits\": {\"u\": NaN}, \"input_limits\"");
        assert!(err("m.json", &rate).contains("rate_limits.u is NaN"));
    }

    #[test]
    fn entries_beyond_the_bound_are_refused_by_name() {
        let huge = SINGLE.replace("[1, 0.5]", "[1e300, 0.5]");
        assert_eq!(
            err("m.json", &huge),
            "model file m.json: B[0][0] = 1e300 is out of range: model entries must have |x| ≤ \
             1e150 so that products of entries stay finite; rescale the model (other units for \
             that state or input)"
        );
        // The bound itself is allowed.
        assert!(
            FileModel::from_json("m.json", &SINGLE.replace("[1, 0.5]", "[1e150, 0.5]")).is_ok()
        );
    }

    #[test]
    fn a_model_without_states_is_refused() {
        let text = r#"{"continuous": true, "A": [], "B": [], "C": [], "states": [],
            "inputs": [], "outputs": []}"#;
        assert!(err("m.json", text).contains("the model has no states"));
    }

    #[test]
    fn infinite_input_limit_on_its_own_side_means_none() {
        let one_sided = SINGLE.replace("[-1, 2]", "[-Infinity, 2]");
        let p =
            FileModel::from_json("m.json", &one_sided).expect("one-sided").build(&[]).expect("b");
        assert!(
            p.actuation.lower[0].is_infinite()
                && p.actuation.lower[0] < 0.0
                && (p.actuation.upper[0] - 2.0).abs() < 1e-15
        );
        // On the wrong side it is no limit at all, and NaN never is.
        let e = err("m.json", &SINGLE.replace("[-1, 2]", "[Infinity, 2]"));
        assert!(e.contains("input_limits.u[0] is Infinity"), "{e}");
        let e = err("m.json", &SINGLE.replace("[-1, 2]", "[-1, NaN]"));
        assert!(e.contains("input_limits.u[1] is NaN"), "{e}");
    }

    #[test]
    fn family_errors_name_the_point_once() {
        let text = r#"{"parameter": "mach", "models": [
            {"at": 0.3, "continuous": true, "A": [[-1]], "B": [[1]], "C": [[1]],
             "states": ["x"], "inputs": ["u"], "outputs": ["y"]},
            {"at": 0.5, "continuous": true, "A": [[NaN]], "B": [[2]], "C": [[1]],
             "states": ["x"], "inputs": ["u"], "outputs": ["y"]}]}"#;
        let e = err("fam.json", text);
        assert!(e.starts_with("model file fam.json: models[1].A[0][0] is NaN"), "{e}");
        let e = err("fam.json", &text.replace("\"at\": 0.5", "\"at\": NaN"));
        assert!(e.contains("models[1].at is NaN"), "{e}");
    }

    #[test]
    fn syntax_errors_after_a_token_point_at_the_original_column() {
        // `]` missing after the NaN row: "B" reads as A's second row and serde_json stops at
        // the `:` after it. The rewritten line is longer; the column must be the original's.
        let text = r#"{"continuous": true, "A": [[NaN, Infinity], "B": [[1]]}"#;
        let colon = text.find("\"B\":").expect("B") + 4; // 1-based column of the `:`
        let e = err("m.json", text);
        assert_eq!(e, format!("model file m.json: expected `,` or `]` at line 1 column {colon}"));
        assert!(!e.contains('\u{1}'), "{e}");
        // And a typed error now has a position too (it used to come from a `Value`).
        let e = err("m.json", &SINGLE.replace("[1, 0]", "[1, \"x\"]"));
        assert!(e.contains("invalid type: string \"x\", expected a number at line 2"), "{e}");
    }

    #[test]
    fn dimensions_beyond_the_cap_are_refused_before_allocating() {
        // 3000 inputs and outputs would default D to 9e6 zeros; 1e6 of each to 8 TB.
        let many = |p: &str, n: usize| {
            let v: Vec<String> = (0..n).map(|i| format!("\"{p}{i}\"")).collect();
            format!("[{}]", v.join(","))
        };
        let text = format!(
            r#"{{"continuous": true, "A": [[-1]], "B": [[1]], "C": [[1]], "states": ["x"],
                "inputs": {}, "outputs": ["y"]}}"#,
            many("u", 3000)
        );
        assert!(err("m.json", &text).contains("3000 inputs: at most 2000 are supported"));
    }
}
