//! Helpers shared by the integration tests (each test binary uses a subset).
#![allow(dead_code, reason = "every test binary compiles this module but uses only part of it")]

use nalgebra::{DMatrix, DVector};
use squall::model::{self, Plant};
use squall::sim::Variant;

/// A diagonal matrix.
pub fn diag(v: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_vec(v.to_vec()))
}

/// The nominal built-in Citation II plant.
pub fn citation() -> Plant {
    let m = model::builtin("citation").expect("citation");
    m.build(&m.nominal()).expect("build")
}

/// `plant` discretised at `dt` as a variant of a plan (with no designs: for stability
/// analyses that take the controller separately).
pub fn variant(plant: &Plant, dt: f64) -> Variant {
    Variant {
        params: vec![],
        plant: plant.model.discretise(dt).expect("zoh"),
        actuation: plant.actuation.clone(),
        reference_inputs: plant.reference_inputs.clone(),
        field: Default::default(),
        designs: vec![],
    }
}

/// Parses study text whose model files are `files` (name, contents), written to a temporary
/// folder that the study reads them from.
pub fn parse_with_files(
    name: &str,
    text: &str,
    files: &[(&str, &str)],
) -> Result<squall::study::Study, squall::Error> {
    let dir = tempfile::tempdir().expect("tempdir");
    for (f, contents) in files {
        std::fs::write(dir.path().join(f), contents).expect("write model file");
    }
    squall::study::parse(name, text, &|rel: &str| {
        std::fs::read(dir.path().join(rel)).map_err(|e| e.to_string())
    })
}

/// A shipped study from `studies/`.
pub fn shipped_study(file: &str) -> squall::study::Study {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("studies").join(file);
    let text = std::fs::read_to_string(&path).expect("study file");
    let dir = path.parent().expect("studies/").to_path_buf();
    squall::study::parse(&path.display().to_string(), &text, &|rel: &str| {
        std::fs::read(dir.join(rel)).map_err(|e| e.to_string())
    })
    .expect("study loads")
}

/// The GPU context for a GPU test (any adapter, software included), or `None` after printing
/// `skipped: no wgpu adapter` when there is none. With `SQUALL_REQUIRE_GPU=1` (CI, after it
/// installed software Vulkan) a missing adapter fails the test instead of skipping it.
pub fn gpu_or_skip(test: &str) -> Option<squall::sim::gpu::GpuContext> {
    use squall::sim::gpu::{AdapterPolicy, GpuContext};
    match GpuContext::new(AdapterPolicy::AllowSoftware) {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            assert!(
                std::env::var("SQUALL_REQUIRE_GPU").as_deref() != Ok("1"),
                "{test}: SQUALL_REQUIRE_GPU=1 but no GPU context: {e}"
            );
            println!("skipped: no wgpu adapter ({test}: {e})");
            None
        }
    }
}
