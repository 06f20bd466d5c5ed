//! The model-file findings of issue 5, end to end: a study that reads the file, then the
//! nominal designs (and, for one, the binary's exit code). Each used to panic, run on NaN
//! matrices, or blame the wrong cause; each must now be an error that names what to fix.

mod common;

use common::parse_with_files;

/// A study on `m.json` with one controller given by `controller` (TOML lines).
fn study(controller: &str, dt_s: f64) -> String {
    format!(
        "[study]\nname = \"t\"\nsamples = 2\ndt_s = {dt_s}\nduration_s = 1.0\n\n\
         [plant]\nfile = \"m.json\"\n\n[[scenario]]\nname = \"s\"\n\n\
         [[controller]]\nname = \"ctl\"\n{controller}\n\n\
         [metrics]\nlist = [\"peak:cmd:limit_excess\"]\n"
    )
}

const LQR1: &str = "kind = \"lqr\"\nq = [1.0]\nr = [1.0]";

fn one_state(a: &str, b: &str, extra: &str) -> String {
    format!(
        r#"{{"continuous": true, "A": [[{a}]], "B": [[{b}]], "C": [[1]], "states": ["x1"],
            "inputs": ["u"], "outputs": ["y"]{extra}}}"#
    )
}

/// The error of parsing and designing `study` on model `model`.
fn error(study: &str, model: &str) -> String {
    let s = match parse_with_files("t.toml", study, &[("m.json", model)]) {
        Err(e) => return e.to_string(),
        Ok(s) => s,
    };
    squall::run::design_nominal(&s).expect_err("must be refused").to_string()
}

#[test]
fn a_model_without_states_is_refused_at_the_file() {
    let m = r#"{"continuous": true, "A": [], "B": [], "C": [], "states": [], "inputs": [],
        "outputs": []}"#;
    let e = error(&study(LQR1, 0.01), m);
    assert!(e.contains("`plant.file`: model file m.json: the model has no states"), "{e}");
}

#[test]
fn feedback_with_every_input_a_disturbance_is_refused_and_open_loop_runs() {
    let m = one_state("-1", "1", r#", "disturbance_inputs": ["u"]"#);
    let e = error(&study("kind = \"lqr\"\nq = [1.0]\nr = []", 0.01), &m);
    assert!(
        e.contains(
            "controller `ctl`: an LQR needs at least one control input, but the model \
                    has none (its inputs `u` are all disturbance_inputs)"
        ),
        "{e}"
    );
    let s = parse_with_files("t.toml", &study("kind = \"open_loop\"", 0.01), &[("m.json", &m)])
        .expect("open loop study");
    assert!(squall::run::design_nominal(&s).is_ok());
}

#[test]
fn a_fast_unstable_mode_is_refused_naming_mode_and_step() {
    let e = error(&study(LQR1, 0.002), &one_state("4.1e5", "1", ""));
    assert!(
        e.contains(
            "discretising at dt = 0.002 s: the mode λ = 4.100000e5 1/s grows by e^(820) \
                    per step (overflow); reduce dt_s or check the model"
        ),
        "{e}"
    );
}

#[test]
fn python_nan_is_refused_naming_matrix_and_index() {
    let m = r#"{"continuous": true, "A": [[-1, 0], [NaN, -2]], "B": [[1], [0]],
        "C": [[1, 0]], "states": ["x1", "x2"], "inputs": ["u"], "outputs": ["y"]}"#;
    let e = error(&study("kind = \"open_loop\"", 0.01), m);
    assert!(
        e.contains(
            "model file m.json: A[1][0] is NaN (Python's json.dump writes NaN for \
                    float('nan')); every model entry must be finite"
        ),
        "{e}"
    );
}

#[test]
fn an_entry_of_1e300_is_out_of_range_not_an_uncontrollable_mode() {
    let e = error(&study(LQR1, 0.01), &one_state("-1", "1e300", ""));
    assert!(e.contains("model file m.json: B[0][0] = 1e300 is out of range"), "{e}");
    assert!(!e.contains("uncontrollable"), "{e}");
    // Within the file bound but far beyond what the Riccati iteration can carry: scale.
    let e = error(&study(LQR1, 0.01), &one_state("-1", "1e100", ""));
    assert!(
        e.contains("too badly scaled for the Riccati solver: largest |B| entry 1.0e100"),
        "{e}"
    );
    assert!(!e.contains("stabilisable"), "{e}");
}

#[test]
fn lqg_blind_to_an_unstable_mode_is_undetectable_not_unstabilisable() {
    let m = r#"{"continuous": true, "A": [[1, 0], [0, -1]], "B": [[1], [1]], "C": [[0, 1]],
        "states": ["x1", "x2"], "inputs": ["u"], "outputs": ["y"]}"#;
    let ctrl = "kind = \"lqg\"\nq = [1.0, 1.0]\nr = [1.0]\nmeasured = [\"y\"]";
    let e = error(&study(ctrl, 0.01), m);
    assert!(
        e.contains(
            "(A, C) is not detectable from the measured outputs [y]: the mode λ = \
                    1.010050e0"
        ),
        "{e}"
    );
    assert!(!e.contains("stabilisable"), "{e}");
}

#[test]
fn discrete_model_with_a_slower_controller_names_the_period_not_the_step() {
    let m = r#"{"continuous": false, "dt": 0.01, "A": [[0.9]], "B": [[1]], "C": [[1]],
        "states": ["x1"], "inputs": ["u"], "outputs": ["y"]}"#;
    let e = error(&study(&format!("{LQR1}\nsample_time_s = 0.02"), 0.01), m);
    assert!(
        e.contains(
            "controller `ctl`: its period sample_time_s = 0.02 s (2 simulation steps) \
                    differs from the discrete model's dt = 0.01 s"
        ),
        "{e}"
    );
    assert!(!e.contains("the simulation step is"), "{e}");
}

#[test]
fn the_binary_exits_2_without_panicking_on_the_former_panic() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(
        dir.path().join("m.json"),
        one_state("-1", "1", r#", "disturbance_inputs": ["u"]"#),
    )
    .expect("model");
    let toml = dir.path().join("t.toml");
    std::fs::write(&toml, study("kind = \"lqr\"\nq = [1.0]\nr = []", 0.01)).expect("study");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_squall"))
        .args(["check", toml.to_str().expect("utf-8")])
        .output()
        .expect("run squall");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("needs at least one control input") && !err.contains("panicked"), "{err}");
}
