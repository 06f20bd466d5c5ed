//! The binary as a user runs it: every shipped study validates, the minimal study runs end
//! to end and writes its outputs, results are identical for any thread count, and bad input
//! gives exit code 2 with a message naming the key and line (or the cause).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn squall(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_squall"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run squall")
}

fn studies() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies");
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("studies/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_shipped_study_validates() {
    let all = studies();
    assert!(all.len() >= 3, "expected minimal, citation and hexacopter studies");
    for s in all {
        let out = squall(&["check", s.to_str().expect("utf-8 path")]);
        assert!(
            out.status.success(),
            "{} failed check: {}",
            s.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("is valid") && text.contains("sample-steps"), "{text}");
    }
}

/// The draws of `check`'s pilot, from its time-estimate line: (pilot, run).
fn pilot_draws(text: &str) -> (usize, usize) {
    let at = text.find("measured on a pilot of ").unwrap_or_else(|| panic!("no pilot: {text}"));
    let words: Vec<&str> = text[at..].split_whitespace().collect();
    let n = |w: &str| w.parse::<usize>().unwrap_or_else(|_| panic!("not a count: {w} in {text}"));
    (n(words[5]), n(words[7]))
}

#[test]
fn check_times_a_pilot_of_the_first_draws_and_the_whole_run_when_it_is_small() {
    // A run far too long to time whole: the pilot (64 samples per controller to start,
    // grown at its measured rate) stops once its simulate stage takes 0.25 s, well before
    // 10⁵ draws of the minimal study.
    let out = squall(&["check", "studies/minimal.toml", "--samples", "100000"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (pilot, run) = pilot_draws(&text);
    assert_eq!(run, 100_000, "{text}");
    assert!((64..100_000).contains(&pilot), "{text}");
    // A run smaller than the first pilot is timed whole.
    let out = squall(&["check", "studies/minimal.toml", "--samples", "3"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(pilot_draws(&text), (3, 3), "{text}");
}

#[test]
fn minimal_study_runs_end_to_end_and_writes_every_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out_dir = dir.path().join("minimal");
    let out = squall(&["run", "studies/minimal.toml", "--out", out_dir.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["summary.json", "design.json", "samples.csv", "report.md", "run.json"] {
        assert!(out_dir.join(f).is_file(), "missing {f}");
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("summary.json")).expect("read"))
            .expect("summary.json parses");
    assert_eq!(summary["schema"], 1);
    assert_eq!(summary["samples"], 32);
    let ctrls = summary["controllers"].as_array().expect("controllers");
    assert_eq!(ctrls.len(), 2);
    for c in ctrls {
        let m = &c["metrics"]["peak:cmd:de"];
        for k in ["mean", "std", "min", "max", "p05", "p50", "p95", "p99"] {
            assert!(m[k].is_number(), "{k} missing for {}", c["name"]);
        }
        assert!(m["worst"]["params"]["Mde"].is_number());
        assert_eq!(m["unit"], "rad", "peak:cmd:de carries the elevator's unit");
        assert!(c["stability"]["ci95"].as_array().is_some_and(|a| a.len() == 2));
    }
    // The MPC's QP steps: Clarabel calls plus steps its feasible unconstrained minimiser
    // served; the fraction is theirs.
    let qp = &ctrls[1]["qp"];
    let (steps, solves) = (qp["steps"].as_u64(), qp["solves"].as_u64());
    assert!(steps.is_some_and(|n| n > 0), "MPC must report its QP steps: {qp}");
    assert_eq!(
        steps,
        Some(
            solves.expect("solves")
                + qp["unconstrained_steps"].as_u64().expect("unconstrained_steps")
        )
    );
    let fraction = qp["clarabel_fraction"].as_f64().expect("clarabel_fraction");
    assert!((0.0..=1.0).contains(&fraction), "{qp}");
    assert_eq!(qp["polish_fallbacks"].as_u64(), Some(0), "{qp}");
    let design: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("design.json")).expect("read"))
            .expect("design.json parses");
    assert_eq!(design["plant"]["A"].as_array().map(Vec::len), Some(5));
    assert_eq!(summary["signals"]["h"]["unit"], "m");
    assert_eq!(design["plant"]["units"]["states"][3], "rad", "theta");
    let report = std::fs::read_to_string(out_dir.join("report.md")).expect("report.md");
    assert!(report.contains(" peak:cmd:de [rad] |"), "metric headers carry units");
    assert!(
        !report.contains("- `mpc` ran on"),
        "the batched f64 kernel runs the QP law itself: no controller to name as sent on"
    );
    // In f32 the batched kernels refuse the QP law; the report says where it ran and why.
    let f32_dir = dir.path().join("minimal-f32");
    let f32_out = f32_dir.to_str().expect("utf-8");
    let out = squall(&["run", "studies/minimal.toml", "--precision", "f32", "--out", f32_out]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let report = std::fs::read_to_string(f32_dir.join("report.md")).expect("report.md");
    assert!(
        report.contains("- `mpc` ran on `cpu-batched-f64`: a QP law runs in f64 lanes only"),
        "the report names a controller the chosen backend could not run"
    );
    assert!(
        design["controllers"][0]["closed_loop_eigenvalues"]
            .as_array()
            .is_some_and(|e| e.len() >= 5)
    );
    let figures: Vec<_> = std::fs::read_dir(out_dir.join("figures")).expect("figures").collect();
    assert!(figures.len() >= 4, "expected time histories and histograms");
    let csv = std::fs::read_to_string(out_dir.join("samples.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 1 + 32 * 2, "one row per sample and controller");
}

#[test]
fn samples_csv_is_identical_for_one_and_two_threads() {
    // `minimal` (one block); the hexacopter's 130 samples make three blocks of which threads
    // can take any, the last group of lanes short, and its QP law (constrained MPC) runs in
    // the batched f64 kernel, one reused solver per worker.
    let dir = tempfile::tempdir().expect("tempdir");
    for (study, samples) in
        [("studies/minimal.toml", None), ("studies/hexacopter_rotor_limits.toml", Some("130"))]
    {
        let mut files = Vec::new();
        for t in ["1", "2"] {
            let name = Path::new(study).file_stem().expect("file").to_string_lossy();
            let o = dir.path().join(format!("{name}-t{t}"));
            let mut args = vec!["run", study, "--threads", t, "--out", o.to_str().expect("utf-8")];
            args.extend(samples.iter().flat_map(|n| ["--samples", *n]));
            let out = squall(&args);
            assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
            files.push(std::fs::read(o.join("samples.csv")).expect("csv"));
            let run: serde_json::Value =
                serde_json::from_slice(&std::fs::read(o.join("run.json")).expect("run.json"))
                    .expect("json");
            let routes = run["routes"].as_array().expect("routes");
            assert!(
                routes.iter().all(|r| r["backend"] == "cpu-batched-f64"),
                "{study}: every controller, QP laws included, on the batched kernel: {routes:?}"
            );
        }
        assert!(files[0] == files[1], "{study}: samples.csv differs between 1 and 2 threads");
    }
}

fn bad_study(name: &str, edit: impl Fn(&str) -> String) -> (tempfile::TempDir, PathBuf) {
    let src =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/minimal.toml"))
            .expect("minimal.toml");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join(name);
    let edited = edit(&src);
    assert_ne!(edited, src, "the edit did not apply");
    std::fs::write(&path, edited).expect("write");
    (dir, path)
}

fn expect_error(path: &Path, must_contain: &[&str]) {
    for cmd in ["check", "run"] {
        let out = squall(&[cmd, path.to_str().expect("utf-8")]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "`squall {cmd}` should exit 2; stderr: {err}");
        for s in must_contain {
            assert!(err.contains(s), "`squall {cmd}` message lacks `{s}`: {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn misspelt_key_names_the_key_and_line() {
    let (_d, p) = bad_study("typo.toml", |s| s.replacen("samples = 32", "smaples = 32", 1));
    expect_error(&p, &["smaples", "line 8"]);
}

#[test]
fn wrong_type_names_the_line() {
    let (_d, p) = bad_study("type.toml", |s| s.replacen("seed = 1", "seed = \"one\"", 1));
    expect_error(&p, &["line 7", "seed"]);
}

#[test]
fn negative_step_names_the_key_and_line() {
    let (_d, p) = bad_study("neg.toml", |s| s.replacen("dt_s = 0.05", "dt_s = -0.05", 1));
    expect_error(&p, &["study.dt_s", ":10:", "positive"]);
}

#[test]
fn non_stabilisable_design_is_reported_with_its_cause() {
    // With M_δe = Z_δe = 0 and X_δe = 0 the elevator moves nothing: (A, B) is not
    // stabilisable (the altitude integrator is uncontrollable), so the DARE has no
    // stabilising solution.
    let (_d, p) = bad_study("unstab.toml", |s| {
        s.replacen(
            "model = \"citation\"",
            "model = \"citation\"\nparameters = { Mde = 0.0, Xde = 0.0 }",
            1,
        )
    });
    expect_error(
        &p,
        &["controller `lqr`", "not stabilisable from the control inputs [de]", "moves it"],
    );
}

#[test]
fn unknown_controller_kind_and_unknown_signal_are_named() {
    let (_d, p) = bad_study("kind.toml", |s| s.replacen("kind = \"lqr\"", "kind = \"lqq\"", 1));
    expect_error(&p, &["controller[0].kind", "lqq", "open_loop, lqr, lqg or mpc"]);
    let (_d, p) = bad_study("sig.toml", |s| s.replacen("\"peak:alpha\"", "\"peak:alfa\"", 1));
    expect_error(&p, &["metrics.list[2]", "alfa", "signals are"]);
}

#[test]
fn bench_lti_prints_one_json_line_with_throughput_and_baseline() {
    let out = squall(&[
        "bench",
        "lti",
        "--states",
        "6",
        "--samples",
        "8",
        "--steps",
        "50",
        "--precision",
        "f64",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.lines().count(), 1, "{text}");
    let v: serde_json::Value = serde_json::from_str(text.trim()).expect("JSON line");
    assert_eq!(v["bench"], "sim/cpu/lti/n=6/S=8/K=50");
    for k in ["sample_steps_per_s", "gflops", "seconds"] {
        assert!(v[k].as_f64().is_some_and(|x| x > 0.0), "{k}: {v}");
    }
    assert!(v["baseline"]["sample_steps_per_s"].as_f64().is_some_and(|x| x > 0.0));
    // The fast kernel agrees with the naive f64 reference of the same run.
    assert!(v["max_rel_diff"].as_f64().is_some_and(|d| d < 1e-10), "{v}");
}

#[test]
fn zero_samples_is_an_error_not_an_empty_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let o = dir.path().join("z");
    let out = squall(&[
        "run",
        "studies/minimal.toml",
        "--samples",
        "0",
        "--out",
        o.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--samples"));
    assert!(!o.exists(), "nothing written on a setup error");
}

/// Every file under `dir` with its bytes (relative path, bytes), sorted.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("list") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).expect("prefix").display().to_string();
                out.push((rel, std::fs::read(&p).expect("read")));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn out_refuses_foreign_folders_the_current_folder_files_and_unwritable_paths_before_running() {
    let base = tempfile::tempdir().expect("tempdir");
    let root = base.path();
    let study = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/minimal.toml");
    let study = study.to_str().expect("utf-8");
    let user = root.join("studies");
    std::fs::create_dir(&user).expect("mkdir");
    std::fs::write(user.join("mine.toml"), b"[study]\nname = \"precious\"\n").expect("write");
    let file = root.join("results.csv");
    std::fs::write(&file, b"a,b\n1,2\n").expect("write");
    let blocker = root.join("blocker");
    std::fs::write(&blocker, b"x").expect("write");
    let cases: Vec<(String, &str)> = vec![
        (user.display().to_string(), "not an output folder of squall"),
        (".".to_string(), "current folder"),
        (root.display().to_string(), "current folder"),
        (file.display().to_string(), "existing file"),
        (blocker.join("sub").display().to_string(), "blocker"),
        ("/proc/squall-out".to_string(), "/proc"),
    ];
    let before = snapshot(root);
    for (out_arg, why) in &cases {
        let out = Command::new(env!("CARGO_BIN_EXE_squall"))
            .args(["run", study, "--out", out_arg])
            .current_dir(root)
            .output()
            .expect("run squall");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "--out {out_arg}: {err}");
        assert!(err.contains(why), "--out {out_arg}: message lacks `{why}`: {err}");
        // Refused before anything ran: the run announces its backend only once it starts.
        assert!(!err.contains("backend:"), "--out {out_arg} ran the study: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(snapshot(root), before, "--out {out_arg} changed files");
        let hidden: Vec<_> = std::fs::read_dir(root)
            .expect("list")
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
            .collect();
        assert!(hidden.is_empty(), "--out {out_arg} left {hidden:?}");
    }
}

#[test]
fn out_replaces_its_own_earlier_output_and_refuses_it_once_a_user_file_is_added() {
    let base = tempfile::tempdir().expect("tempdir");
    let out_dir = base.path().join("minimal");
    let arg = out_dir.to_str().expect("utf-8");
    for _ in 0..2 {
        let out = squall(&["run", "studies/minimal.toml", "--samples", "4", "--out", arg]);
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("run.json")).expect("read"))
            .expect("run.json");
    let listed = run["files"].as_array().expect("files").len();
    assert_eq!(listed, snapshot(&out_dir).len(), "run.json lists every file it wrote");
    assert!(run["peak_memory_bytes"].as_u64().is_some_and(|b| b > 1 << 20), "{run}");
    std::fs::write(out_dir.join("notes.md"), b"my notes").expect("write");
    let out = squall(&["run", "studies/minimal.toml", "--samples", "4", "--out", arg]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("notes.md"), "{err}");
    assert_eq!(std::fs::read(out_dir.join("notes.md")).expect("kept"), b"my notes");
}

#[test]
fn a_45_million_step_run_stays_within_bounded_memory() {
    // 45 000 s at 1 kHz: 4.5e7 steps per run. Nothing may grow with the number of steps
    // (figure histories are decimated, settling time and the verdict are O(1)).
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(
        dir.path().join("m.json"),
        r#"{"continuous": true, "A": [[0.0]], "B": [[1.0]], "C": [[1.0]], "states": ["x"],
            "inputs": ["u"], "outputs": ["y"], "input_limits": {"u": [-0.5, 0.5]}}"#,
    )
    .expect("model");
    let study = dir.path().join("long.toml");
    std::fs::write(
        &study,
        r#"[study]
name = "long"
samples = 1
dt_s = 0.001
duration_s = 45000.0
[plant]
file = "m.json"
[[scenario]]
name = "step"
reference = { x = 1.0 }
[[controller]]
name = "lqr"
kind = "lqr"
q = [1.0]
r = [1.0]
[metrics]
list = ["settling_time:y", "peak:y", "limit_fraction:u"]
plot = ["y", "u"]
"#,
    )
    .expect("study");
    let out_dir = dir.path().join("out");
    let out =
        squall(&["run", study.to_str().expect("utf-8"), "--out", out_dir.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("run.json")).expect("read"))
            .expect("run.json");
    assert_eq!(run["sample_steps"].as_u64(), Some(45_000_000));
    let peak = run["peak_memory_bytes"].as_u64().expect("peak memory measured");
    assert!(peak < 1 << 30, "peak memory {peak} bytes");
}

/// `bench loop` on a study with a QP law beside its Affine one: one line per backend for the
/// Affine controller only, the scalar reference first, and the rate counts that controller's
/// sample-steps alone (a rate over every controller of the plan once inflated it 2–4×).
#[test]
fn bench_loop_rates_count_only_the_simulated_controller() {
    let study = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/minimal.toml");
    let out = squall(&[
        "bench",
        "loop",
        study.to_str().expect("utf-8 path"),
        "--backend",
        "cpu",
        "--samples",
        "16",
        "--repeats",
        "1",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    let backends: Vec<&str> = lines.iter().map(|l| l["backend"].as_str().expect("name")).collect();
    assert_eq!(backends, ["cpu-scalar", "cpu-batched-f64", "cpu-batched-f32"]);
    for l in &lines {
        assert_eq!(l["bench"], "loop/minimal/lqr", "the MPC is a QP law: not benched here");
        let samples = l["samples"].as_f64().expect("samples");
        let steps = l["steps"].as_f64().expect("steps");
        let done =
            l["sample_steps_per_s"].as_f64().expect("rate") * l["seconds"].as_f64().expect("s");
        assert!((done / (samples * steps) - 1.0).abs() < 1e-9, "{l}: {done} sample-steps");
    }
}
