//! Property test (fuzzer): no model file makes the readers or the design step panic.
//!
//! Inputs are JSON single models, JSON families and NPZ archives, either structurally valid
//! with adversarial numbers (0, tiny, huge, NaN/Infinity tokens, fast unstable modes,
//! uncontrollable and unobservable modes, duplicate names, mismatched sizes, every input a
//! disturbance) or byte-level mutations of valid files (truncation, bit flips, inserted
//! tokens, corrupted zip and .npy headers). Every model that reads is built, discretised and
//! handed to one design (open loop, LQR, LQG or MPC) and, when that succeeds, to the exact
//! stability analysis; a few thousand go through `squall::study::parse` with the file served by
//! the reader closure. Every outcome must be `Ok` or an `Err` with a message; a panic fails
//! the test (proptest reports and shrinks the input). About 1.1e5 cases in all.

mod common;

use std::io::Write;

use proptest::prelude::*;
use squall::control::{
    self, AfterHorizon, ControllerSpec, EstimatorSpec, KalmanSettings, LawSpec, LqrTime,
    MpcSettings, Terminal,
};
use squall::model::file::FileModel;
use squall::model::{ModelFamily, Plant};
use squall::sim::Variant;

// ---------------------------------------------------------------------------------------
// Numbers and models
// ---------------------------------------------------------------------------------------

/// A number as written in a model file: a finite value, or one of Python's tokens.
#[derive(Debug, Clone, Copy)]
enum Val {
    Num(f64),
    Tok(&'static str),
}

impl Val {
    fn json(self) -> String {
        match self {
            // `{:?}` round-trips and always has a `.` or exponent, so the JSON is a number.
            Val::Num(v) => format!("{v:?}"),
            Val::Tok(t) => t.to_string(),
        }
    }
    fn f64(self) -> f64 {
        match self {
            Val::Num(v) => v,
            Val::Tok("NaN") => f64::NAN,
            Val::Tok("-Infinity") => f64::NEG_INFINITY,
            Val::Tok(_) => f64::INFINITY,
        }
    }
}

const ODD_NUMBERS: &[f64] = &[
    0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 5e-324, 1e-8, 1e5, 4.1e5, -1e8, 1e75, -1e80, 1e140,
    1e150, -1e151, 1e300, 1.7e308,
];

fn val() -> impl Strategy<Value = Val> {
    prop_oneof![
        8 => (-3.0..3.0f64).prop_map(Val::Num),
        3 => Just(Val::Num(0.0)),
        2 => proptest::sample::select(ODD_NUMBERS).prop_map(Val::Num),
        1 => proptest::sample::select(&["NaN", "Infinity", "-Infinity"][..]).prop_map(Val::Tok),
    ]
}

/// A mostly sane number: what most entries of an "adversarial" model still are, so that the
/// designs get past the readers often enough to be exercised.
fn sane() -> impl Strategy<Value = Val> {
    prop_oneof![
        30 => (-3.0..3.0f64).prop_map(Val::Num),
        8 => Just(Val::Num(0.0)),
        1 => val(),
    ]
}

/// A limit: mostly an ordinary magnitude (its sign decides which side it can be).
fn limit() -> impl Strategy<Value = Val> {
    prop_oneof![
        12 => (-2.0..2.0f64).prop_map(Val::Num),
        1 => val(),
    ]
}

fn matrix(rows: usize, cols: usize, adversarial: bool) -> BoxedStrategy<Vec<Vec<Val>>> {
    let v = if adversarial { val().boxed() } else { sane().boxed() };
    proptest::collection::vec(proptest::collection::vec(v, cols), rows).boxed()
}

/// One model as its file fields (inputs include the disturbances).
#[derive(Debug, Clone)]
struct Spec {
    a: Vec<Vec<Val>>,
    b: Vec<Vec<Val>>,
    c: Vec<Vec<Val>>,
    d: Option<Vec<Vec<Val>>>,
    states: Vec<String>,
    inputs: Vec<String>,
    outputs: Vec<String>,
    disturbances: Vec<String>,
    dt: Option<Val>,
    limits: Vec<(String, Val, Val)>,
    rates: Vec<(String, Val)>,
}

fn names(prefix: &str, n: usize, dup: bool) -> Vec<String> {
    let mut v: Vec<String> = (1..=n).map(|i| format!("{prefix}{i}")).collect();
    if dup && n >= 2 {
        v[1] = v[0].clone();
    }
    v
}

/// Sizes 0..=4 states (0 rarely), 0..=3 inputs, 0..=3 outputs; `glitch` breaks one size or
/// name in ~1 of 11 models; one in six models draws every entry from the adversarial set.
fn spec() -> impl Strategy<Value = Spec> {
    (
        prop_oneof![1 => Just(0usize), 20 => 1usize..=4],
        prop_oneof![1 => Just(0usize), 6 => 1usize..=3],
        prop_oneof![1 => Just(0usize), 8 => 1usize..=3],
        prop_oneof![5 => Just(false), 1 => Just(true)],
        0u8..80,
        0u8..16,
        any::<bool>(),
    )
        .prop_flat_map(|(nx, ni, ny, adversarial, glitch, dist, discrete)| {
            let (ra, rb, rc) = match glitch {
                0 => (nx + 1, nx, ny),
                1 => (nx, nx.saturating_sub(1), ny),
                _ => (nx, nx, ny),
            };
            let cb = if glitch == 2 { ni + 1 } else { ni };
            let ca = if glitch == 3 { nx + 1 } else { nx };
            (
                matrix(ra, ca, adversarial),
                matrix(rb, cb, adversarial),
                matrix(rc, nx, adversarial),
                proptest::option::of(matrix(ny, ni, adversarial)),
                Just((nx, ni, ny, glitch, dist)),
                if discrete {
                    // Mostly the step the designs use, so that discrete models get through.
                    prop_oneof![
                        3 => Just(Val::Num(0.01)),
                        1 => proptest::sample::select(&[0.002, 0.02, 1.0][..]).prop_map(Val::Num),
                        1 => val(),
                    ]
                    .prop_map(Some)
                    .boxed()
                } else {
                    Just(None).boxed()
                },
                proptest::collection::vec((0usize..16, limit(), limit()), 0..3),
                proptest::collection::vec((0usize..16, limit()), 0..2),
            )
        })
        .prop_map(|(a, b, c, d, (nx, ni, ny, glitch, dist), dt, lim, rate)| {
            let inputs = names("u", ni, glitch == 4);
            let disturbances: Vec<String> = match dist {
                // Every input a disturbance.
                0 => inputs.clone(),
                1 => vec!["nope".into()],
                2..=3 => inputs.iter().take(1).cloned().collect(),
                _ => inputs.iter().skip(1).take(1).cloned().collect(),
            };
            let controls: Vec<String> =
                inputs.iter().filter(|i| !disturbances.contains(i)).cloned().collect();
            // Mostly a control input; now and then one that is not there.
            let input_name = |i: usize| match (i, controls.len()) {
                (15, _) | (_, 0) => "ghost".to_string(),
                (i, n) => controls[i % n].clone(),
            };
            // Limits on a model without controls can only name a ghost; keep them rare.
            let keep = |i: &usize| !controls.is_empty() || *i == 15;
            Spec {
                a,
                b,
                c,
                d,
                states: names("x", nx, glitch == 5),
                outputs: names("y", ny, glitch == 6),
                limits: lim
                    .into_iter()
                    .filter(|l| keep(&l.0))
                    .map(|(i, lo, hi)| (input_name(i), lo, hi))
                    .collect(),
                rates: rate
                    .into_iter()
                    .filter(|r| keep(&r.0))
                    .map(|(i, r)| (input_name(i), r))
                    .collect(),
                inputs,
                disturbances,
                dt,
            }
        })
}

fn rows_json(rows: &[Vec<Val>]) -> String {
    let r: Vec<String> = rows
        .iter()
        .map(|row| format!("[{}]", row.iter().map(|v| v.json()).collect::<Vec<_>>().join(", ")))
        .collect();
    format!("[{}]", r.join(", "))
}

fn names_json(n: &[String]) -> String {
    serde_json::to_string(n).expect("names")
}

fn key(n: &str) -> String {
    serde_json::to_string(n).expect("key")
}

fn model_json(s: &Spec, at: Option<f64>) -> String {
    let mut f = vec![
        format!("\"continuous\": {}", s.dt.is_none()),
        format!("\"A\": {}", rows_json(&s.a)),
        format!("\"B\": {}", rows_json(&s.b)),
        format!("\"C\": {}", rows_json(&s.c)),
        format!("\"states\": {}", names_json(&s.states)),
        format!("\"inputs\": {}", names_json(&s.inputs)),
        format!("\"outputs\": {}", names_json(&s.outputs)),
        format!("\"disturbance_inputs\": {}", names_json(&s.disturbances)),
    ];
    if let Some(d) = &s.d {
        f.push(format!("\"D\": {}", rows_json(d)));
    }
    if let Some(dt) = s.dt {
        f.push(format!("\"dt\": {}", dt.json()));
    }
    if !s.limits.is_empty() {
        let l: Vec<String> = s
            .limits
            .iter()
            .map(|(n, lo, hi)| format!("{}: [{}, {}]", key(n), lo.json(), hi.json()))
            .collect();
        f.push(format!("\"input_limits\": {{{}}}", l.join(", ")));
    }
    if !s.rates.is_empty() {
        let l: Vec<String> =
            s.rates.iter().map(|(n, r)| format!("{}: {}", key(n), r.json())).collect();
        f.push(format!("\"rate_limits\": {{{}}}", l.join(", ")));
    }
    if let Some(at) = at {
        f.push(format!("\"at\": {at:?}"));
    }
    format!("{{{}}}", f.join(", "))
}

// ---------------------------------------------------------------------------------------
// NPZ writing (numpy's format, by hand: no numpy here)
// ---------------------------------------------------------------------------------------

fn npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    let shape_txt = match shape.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // numpy pads the header with spaces so that the data starts 64-byte aligned.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(data);
    out
}

fn npy_matrix(rows: &[Vec<Val>]) -> Vec<u8> {
    let cols = rows.first().map_or(0, Vec::len);
    let flat: Vec<u8> = rows
        .iter()
        .flat_map(|r| (0..cols).map(move |j| r.get(j).map_or(0.0, |v| v.f64())))
        .flat_map(f64::to_le_bytes)
        .collect();
    npy("<f8", &[rows.len(), cols], &flat)
}

fn npy_strings(names: &[String]) -> Vec<u8> {
    let width = names.iter().map(|n| n.chars().count()).max().unwrap_or(1).max(1);
    let mut data = Vec::new();
    for n in names {
        let mut units: Vec<u32> = n.chars().map(u32::from).collect();
        units.resize(width, 0);
        data.extend(units.iter().flat_map(|u| u.to_le_bytes()));
    }
    npy(&format!("<U{width}"), &[names.len()], &data)
}

fn zip(entries: &[(String, Vec<u8>)], deflate: bool) -> Vec<u8> {
    let method =
        if deflate { zip::CompressionMethod::Deflated } else { zip::CompressionMethod::Stored };
    let options = zip::write::SimpleFileOptions::default().compression_method(method);
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, data) in entries {
        w.start_file(name.as_str(), options).expect("zip entry");
        w.write_all(data).expect("zip data");
    }
    w.finish().expect("zip").into_inner()
}

fn npz_entries(s: &Spec) -> Vec<(String, Vec<u8>)> {
    let mut e = vec![
        ("A.npy".to_string(), npy_matrix(&s.a)),
        ("B.npy".to_string(), npy_matrix(&s.b)),
        ("C.npy".to_string(), npy_matrix(&s.c)),
        ("states.npy".to_string(), npy_strings(&s.states)),
        ("inputs.npy".to_string(), npy_strings(&s.inputs)),
        ("outputs.npy".to_string(), npy_strings(&s.outputs)),
        ("disturbance_inputs.npy".to_string(), npy_strings(&s.disturbances)),
    ];
    if let Some(d) = &s.d {
        e.push(("D.npy".to_string(), npy_matrix(d)));
    }
    if let Some(dt) = s.dt {
        e.push(("dt.npy".to_string(), npy("<f8", &[], &dt.f64().to_le_bytes())));
    }
    e
}

// ---------------------------------------------------------------------------------------
// Mutations
// ---------------------------------------------------------------------------------------

const INSERTS: &[&[u8]] = &[
    b"NaN",
    b"-Infinity",
    b"Infinity",
    b"1e400",
    b"-",
    b"\"",
    b"]",
    b"[",
    b",",
    b"{}",
    b"null",
    b"\0",
    b"\xff",
    b"PK\x05\x06",
    b"\x93NUMPY",
    b"'shape': (",
    b"\xff\xff\xff\xff",
];

/// One byte-level edit: (kind, position as a fraction of the length, a byte or an index).
type Edit = (u8, f64, u8);

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    proptest::collection::vec((0u8..6, 0.0..1.0f64, any::<u8>()), 1..4)
}

fn mutate(mut bytes: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for &(kind, where_, x) in edits {
        let n = bytes.len();
        let at = ((where_ * n as f64) as usize).min(n);
        match kind {
            0 => bytes.truncate(at),
            1 if at < n => bytes[at] ^= 1 << (x % 8),
            2 if at < n => bytes[at] = x,
            3 => {
                let ins = INSERTS[usize::from(x) % INSERTS.len()];
                bytes.splice(at..at, ins.iter().copied());
            }
            4 => {
                let end = (at + 1 + usize::from(x % 16)).min(n);
                bytes.drain(at..end);
            }
            // A 32-bit field (zip sizes, offsets, counts; .npy header length) set to an extreme.
            _ if at + 4 <= n => {
                let v: u32 = [0, 1, 0x7FFF_FFFF, 0xFFFF_FFFF][usize::from(x % 4)];
                bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
            _ => {}
        }
    }
    bytes
}

// ---------------------------------------------------------------------------------------
// The design step
// ---------------------------------------------------------------------------------------

/// Which design to run on a model that reads, with its knobs.
#[derive(Debug, Clone)]
struct DesignCase {
    kind: u8,
    dt_s: f64,
    period_steps: usize,
    q: f64,
    r: f64,
    horizon: usize,
    noise: f64,
    /// Design at a discrete model's own step (else at `dt_s`, mostly refused).
    match_dt: bool,
}

fn design_case() -> impl Strategy<Value = DesignCase> {
    (
        0u8..6,
        proptest::sample::select(&[0.01, 0.002, 0.1, 1.0][..]),
        prop_oneof![4 => Just(1usize), 1 => 2usize..=3],
        proptest::sample::select(&[1.0, 1.0, 1.0, 0.0, 1e-3, 1e3, 1e-300, 1e300][..]),
        proptest::sample::select(&[1.0, 1.0, 1.0, 1e-6, 1e6, 1e-300, 1e300][..]),
        1usize..=4,
        proptest::sample::select(&[1e-4, 1e-4, 1.0, 1e-300, 1e300][..]),
        prop_oneof![4 => Just(true), 1 => Just(false)],
    )
        .prop_map(|(kind, dt_s, period_steps, q, r, horizon, noise, match_dt)| DesignCase {
            kind,
            dt_s,
            period_steps,
            q,
            r,
            horizon,
            noise,
            match_dt,
        })
}

fn spec_for(plant: &Plant, d: &DesignCase) -> ControllerSpec {
    let m = &plant.model;
    let (nx, nu) = (m.nx(), m.nu());
    let q = common::diag(&vec![d.q.max(0.0); nx]);
    let r = common::diag(&vec![d.r; nu]);
    let kalman = || {
        EstimatorSpec::Kalman(KalmanSettings {
            measured: m.outputs.iter().take(2).cloned().collect(),
            disturbance_noise: 1.0,
            state_noise: 1e-6,
            sensor_noise: d.noise,
        })
    };
    let (estimator, law) = match d.kind {
        0 => (EstimatorSpec::FullState, LawSpec::OpenLoop),
        1 => (
            EstimatorSpec::FullState,
            LawSpec::Lqr { time: LqrTime::Continuous, q, r, q_outputs: vec![] },
        ),
        2 => (
            EstimatorSpec::FullState,
            LawSpec::Lqr { time: LqrTime::Discrete, q, r, q_outputs: vec![] },
        ),
        3 => (kalman(), LawSpec::Lqr { time: LqrTime::Discrete, q, r, q_outputs: vec![] }),
        k => (
            if k == 4 { EstimatorSpec::FullState } else { kalman() },
            LawSpec::Mpc(MpcSettings {
                q_outputs: vec![],
                prediction_horizon: d.horizon + 1,
                control_horizon: d.horizon,
                q,
                r,
                terminal: [Terminal::None, Terminal::Lqr, Terminal::Lyapunov][d.horizon % 3],
                after: [AfterHorizon::Hold, AfterHorizon::Zero, AfterHorizon::Lqr][d.horizon % 3],
                constrained: d.horizon.is_multiple_of(2),
                preview: false,
                preview_hold: false,
                delay_compensation: 0,
            }),
        ),
    };
    ControllerSpec {
        name: "fuzz".into(),
        period_steps: d.period_steps,
        estimator,
        law,
        delay_steps: None,
    }
}

/// Builds the plant at its nominal point, designs one controller on it and, if that works,
/// computes the exact closed-loop spectral radius. Errors are fine; they must say something.
fn exercise(model: &dyn ModelFamily, d: &DesignCase) -> Result<(), TestCaseError> {
    let plant = match model.build(&model.nominal()) {
        Ok(p) => p,
        Err(e) => {
            prop_assert!(!e.to_string().is_empty());
            return Ok(());
        }
    };
    let spec = spec_for(&plant, d);
    let dt_s = match plant.model.dt_s {
        Some(dt) if d.match_dt => dt,
        _ => d.dt_s,
    };
    match control::design(&spec, &plant, dt_s) {
        Ok(c) => {
            prop_assert!(c.law.linear_part(c.layout).k.iter().all(|v| v.is_finite()));
            if let Ok(plant_d) = plant.model.discretise(dt_s) {
                let variant = Variant {
                    params: vec![],
                    plant: plant_d,
                    actuation: plant.actuation.clone(),
                    reference_inputs: plant.reference_inputs.clone(),
                    field: Default::default(),
                    designs: vec![],
                };
                let _rho = squall::sim::stability::spectral_radius(&variant, &c, d.horizon % 2);
            }
        }
        // `fuzz` or `fuzz (Kalman)`.
        Err(e) => prop_assert!(e.to_string().contains("controller `fuzz"), "{e}"),
    }
    Ok(())
}

fn check_read(
    read: Result<FileModel, squall::model::ModelError>,
    name: &str,
    d: &DesignCase,
) -> Result<(), TestCaseError> {
    match read {
        Ok(m) => exercise(&m, d),
        Err(e) => {
            prop_assert!(e.to_string().contains(name), "{e}");
            Ok(())
        }
    }
}

/// `cases` cases; failures persisted where `git` will see them (proptest's default looks for
/// a `lib.rs` beside the test and finds none for an integration test).
///
/// `SQUALL_FUZZ_SCALE=k` multiplies every count by k for a deeper run than CI's.
fn config(cases: u32) -> ProptestConfig {
    let scale = std::env::var("SQUALL_FUZZ_SCALE").ok().and_then(|s| s.parse().ok()).unwrap_or(1);
    ProptestConfig {
        cases: cases * scale,
        failure_persistence: Some(Box::new(proptest::test_runner::FileFailurePersistence::Direct(
            "proptest-regressions/model_file_fuzz.txt",
        ))),
        ..ProptestConfig::default()
    }
}

const FIXTURES: &[&[u8]] = &[
    include_bytes!("data/npz/model_savez.npz"),
    include_bytes!("data/npz/model_compressed.npz"),
    include_bytes!("data/npz/model_discrete.npz"),
    include_bytes!("data/npz/streamed.npz"),
    include_bytes!("data/npz/zip64_full.npz"),
    include_bytes!("data/npz/dtypes.npz"),
    include_bytes!("data/npz/object_array.npz"),
    include_bytes!("data/npz/truncated.npz"),
];

const FAMILY: &str = include_str!("../studies/models/short_period_family.json");

proptest! {
    #![proptest_config(config(40_000))]

    #[test]
    fn json_models_never_panic(s in spec(), d in design_case()) {
        let text = model_json(&s, None);
        check_read(FileModel::from_json("m.json", &text), "m.json", &d)?;
    }
}

proptest! {
    #![proptest_config(config(10_000))]

    #[test]
    fn json_families_never_panic(
        s0 in spec(),
        other in spec(),
        same_shape in prop_oneof![4 => Just(true), 1 => Just(false)],
        scale in val(),
        at in proptest::collection::vec(proptest::sample::select(&[0.3, 0.5, 0.5, -1.0, 1e300][..]), 2),
        d in design_case(),
    ) {
        // The second point: the first with its entries scaled (names and sizes shared, as a
        // family needs), or an unrelated model.
        let s1 = if same_shape {
            let f = scale.f64();
            let sc = |m: &Vec<Vec<Val>>| -> Vec<Vec<Val>> {
                m.iter().map(|r| r.iter().map(|v| match v {
                    Val::Num(x) => Val::Num(x * f),
                    t => *t,
                }).collect()).collect()
            };
            Spec { a: sc(&s0.a), b: sc(&s0.b), c: sc(&s0.c), d: s0.d.as_ref().map(sc), ..s0.clone() }
        } else {
            other
        };
        let text = format!(
            "{{\"parameter\": \"mach\", \"models\": [{}, {}]}}",
            model_json(&s0, Some(at[0])),
            model_json(&s1, Some(at[1])),
        );
        check_read(FileModel::from_json("fam.json", &text), "fam.json", &d)?;
    }
}

proptest! {
    #![proptest_config(config(25_000))]

    #[test]
    fn mutated_json_never_panics(
        which in 0u8..2,
        s in spec(),
        e in edits(),
        d in design_case(),
    ) {
        let base = if which == 0 { FAMILY.as_bytes().to_vec() } else { model_json(&s, None).into_bytes() };
        let bytes = mutate(base, &e);
        // As the study reader does: lossy UTF-8.
        let text = String::from_utf8_lossy(&bytes);
        check_read(FileModel::from_json("mut.json", &text), "mut.json", &d)?;
    }
}

proptest! {
    #![proptest_config(config(10_000))]

    #[test]
    fn npz_models_never_panic(s in spec(), deflate in any::<bool>(), d in design_case()) {
        let bytes = zip(&npz_entries(&s), deflate);
        check_read(FileModel::from_npz("m.npz", &bytes), "m.npz", &d)?;
    }
}

proptest! {
    #![proptest_config(config(25_000))]

    #[test]
    fn mutated_npz_never_panics(
        which in 0usize..(FIXTURES.len() + 2),
        s in spec(),
        deflate in any::<bool>(),
        npy_level in any::<bool>(),
        e in edits(),
        d in design_case(),
    ) {
        let bytes = if which < FIXTURES.len() {
            mutate(FIXTURES[which].to_vec(), &e)
        } else if npy_level {
            // Damage inside one .npy entry, with the zip layer intact (CRCs recomputed), so the
            // .npy parser and the model layer see it.
            let mut entries = npz_entries(&s);
            let k = usize::from(e[0].2) % entries.len();
            entries[k].1 = mutate(std::mem::take(&mut entries[k].1), &e);
            zip(&entries, deflate)
        } else {
            mutate(zip(&npz_entries(&s), deflate), &e)
        };
        check_read(FileModel::from_npz("mut.npz", &bytes), "mut.npz", &d)?;
    }
}

/// A study that reads its plant from `file` and designs every kind of controller on it.
fn study_text(file: &str, nx: usize, nu: usize, outputs: &[String]) -> String {
    let q = vec!["1.0"; nx].join(", ");
    let r = vec!["1.0"; nu].join(", ");
    let measured =
        serde_json::to_string(&outputs.iter().take(1).collect::<Vec<_>>()).expect("json");
    format!(
        r#"[study]
name = "fuzz"
samples = 2
dt_s = 0.01
duration_s = 0.1

[plant]
file = "{file}"

[[scenario]]
name = "s"

[[controller]]
name = "ol"
kind = "open_loop"

[[controller]]
name = "lqr"
kind = "lqr"
q = [{q}]
r = [{r}]

[[controller]]
name = "lqg"
kind = "lqg"
sample_time_s = 0.02
q = [{q}]
r = [{r}]
measured = {measured}

[[controller]]
name = "mpc"
kind = "mpc"
prediction_horizon = 3
q = [{q}]
r = [{r}]

[metrics]
list = ["peak:cmd:limit_excess"]
"#
    )
}

proptest! {
    #![proptest_config(config(3_000))]

    #[test]
    fn studies_reading_model_files_never_panic(s in spec(), npz in any::<bool>(), e in edits(), mutated in any::<bool>()) {
        let (file, mut bytes) = if npz {
            ("m.npz", zip(&npz_entries(&s), false))
        } else {
            ("m.json", model_json(&s, None).into_bytes())
        };
        if mutated {
            bytes = mutate(bytes, &e);
        }
        let nu = s.inputs.iter().filter(|i| !s.disturbances.contains(i)).count();
        let text = study_text(file, s.states.len(), nu, &s.outputs);
        let read = |path: &str| -> Result<Vec<u8>, String> {
            if path == file { Ok(bytes.clone()) } else { Err(format!("{path}: no such file")) }
        };
        match squall::study::parse("fuzz.toml", &text, &read) {
            Ok(study) => {
                if let Err(e) = squall::run::design_nominal(&study) {
                    prop_assert!(!e.to_string().is_empty());
                }
            }
            Err(e) => prop_assert!(e.to_string().contains("fuzz.toml"), "{e}"),
        }
    }
}

#[test]
fn the_generators_reach_the_design_step() {
    // Guard against a fuzzer that only ever exercises parse errors: a plain model from the
    // same writers reads and designs.
    let s = Spec {
        a: vec![vec![Val::Num(-1.0), Val::Num(1.0)], vec![Val::Num(0.0), Val::Num(0.5)]],
        b: vec![vec![Val::Num(1.0), Val::Num(0.0)], vec![Val::Num(0.0), Val::Num(1.0)]],
        c: vec![vec![Val::Num(1.0), Val::Num(1.0)]],
        d: None,
        states: names("x", 2, false),
        inputs: names("u", 2, false),
        outputs: names("y", 1, false),
        disturbances: vec!["u1".into()],
        dt: None,
        limits: vec![("u2".into(), Val::Num(-1.0), Val::Num(1.0))],
        rates: vec![],
    };
    let d = DesignCase {
        kind: 5,
        dt_s: 0.01,
        period_steps: 1,
        q: 1.0,
        r: 1.0,
        horizon: 4,
        noise: 1e-4,
        match_dt: true,
    };
    for m in [
        FileModel::from_json("m.json", &model_json(&s, None)).expect("json reads"),
        FileModel::from_npz("m.npz", &zip(&npz_entries(&s), true)).expect("npz reads"),
    ] {
        let plant = m.build(&[]).expect("build");
        let c = control::design(&spec_for(&plant, &d), &plant, d.dt_s).expect("design");
        assert_eq!(c.kind, "mpc");
    }
}

#[test]
fn generated_models_often_reach_the_design_step() {
    // The adversarial generators must not be so adversarial that almost nothing gets past
    // the reader: count, over a fixed sample, how far each JSON model gets.
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let (n, mut designed, mut succeeded) = (2000, 0, 0);
    for _ in 0..n {
        let s = spec().new_tree(&mut runner).expect("spec").current();
        let d = design_case().new_tree(&mut runner).expect("case").current();
        let Ok(m) = FileModel::from_json("m.json", &model_json(&s, None)) else { continue };
        let Ok(p) = m.build(&[]) else { continue };
        designed += 1;
        let dt = p.model.dt_s.filter(|_| d.match_dt).unwrap_or(d.dt_s);
        succeeded += usize::from(control::design(&spec_for(&p, &d), &p, dt).is_ok());
    }
    assert!(designed * 4 > n, "only {designed} of {n} generated models reach the design step");
    assert!(succeeded * 10 > n, "only {succeeded} of {n} generated models design");
}
