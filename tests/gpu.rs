//! GPU tests: the WGSL kernels run for real on whatever adapter wgpu finds (llvmpipe in CI)
//! and are checked against the CPU reference. Without an adapter each test prints
//! `skipped: no wgpu adapter` and passes; with `SQUALL_REQUIRE_GPU=1` it fails instead
//! (`common::gpu_or_skip`). Sizes are chosen so the whole file takes seconds on llvmpipe.

mod common;

use std::sync::atomic::{AtomicUsize, Ordering};

use squall::bench::{LtiBenchConfig, lti_workload};
use squall::sim::cpu::lti::{LtiMetrics, propagate_naive};
use squall::sim::gpu::shader::{Kernel, compose};
use squall::sim::gpu::{
    AdapterPolicy, Binding, GpuContext, GpuError, KernelSpec, LtiGpuSettings, LtiKernel, LtiProblem,
};
use squall::sim::{NoProgress, Precision, Progress};

/// Outputs of the workload systems.
const P: usize = 3;

/// The benchmark workload (`n` states, `s` systems, `k` steps of the 1-cos gust).
fn workload(n: usize, s: usize, k: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    lti_workload(&LtiBenchConfig { states: n, samples: s, steps: k, f32: false, seed: 11 })
}

fn problem<'a>(
    n: usize,
    systems: usize,
    (a, b, c, w): &'a (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>),
) -> LtiProblem<'a> {
    LtiProblem { states: n, outputs: P, systems, a, b, c, w }
}

/// Largest |gpu − ref| relative to each system's largest reference metric, for peaks and RMS
/// separately (the measure of `bench`'s `max_rel_diff`).
fn rel_diff(gpu: &LtiMetrics, reference: &LtiMetrics) -> (f64, f64) {
    let part = |g: &[f64], r: &[f64]| {
        assert_eq!(g.len(), r.len());
        let mut worst: f64 = 0.0;
        for (gs, rs) in g.chunks(P).zip(r.chunks(P)) {
            let scale = rs.iter().fold(1e-300, |m: f64, v| m.max(v.abs()));
            for (x, y) in gs.iter().zip(rs) {
                worst = worst.max((x - y).abs() / scale);
            }
        }
        worst
    };
    (part(&gpu.peak_abs, &reference.peak_abs), part(&gpu.rms, &reference.rms))
}

/// Settings that force several dispatches per chunk (64 steps each), as a long run has.
fn short_dispatches() -> LtiGpuSettings {
    LtiGpuSettings { max_steps_per_dispatch: 64, ..LtiGpuSettings::default() }
}

/// Runs the GPU kernel against `propagate_naive` (f64) for each state dimension and checks
/// peak and RMS within `tol`, relative to each system's largest metric.
fn check_against_reference(ctx: &GpuContext, precision: Precision, tol: f64) {
    let kernel = LtiKernel::new(ctx, precision).expect("lti_step compiles");
    // 200 systems: three full workgroups of 64 and a partial one; 300 steps: the gust
    // (29 steps) and 270 steps of free, lightly damped response; several dispatches.
    let (s, k) = (200, 300);
    for n in [1, 5, 24, 96] {
        let data = workload(n, s, k);
        let pr = problem(n, s, &data);
        let run = kernel.propagate(ctx, &pr, &short_dispatches(), &NoProgress).expect("gpu run");
        assert!(run.dispatches >= k.div_ceil(64), "n={n}: {} dispatches", run.dispatches);
        let (a, b, c, w) = &data;
        let reference = propagate_naive(n, P, a, b, c, w, None);
        let (d_peak, d_rms) = rel_diff(&run.metrics, &reference);
        println!("{precision:?} n={n}: max rel diff peak {d_peak:.2e}, rms {d_rms:.2e}");
        assert!(
            d_peak <= tol && d_rms <= tol,
            "{precision:?} n={n}: peak {d_peak:e}, rms {d_rms:e} over {tol:e}"
        );
        assert!(reference.peak_abs.iter().all(|&v| v > 0.0), "the gust excites every output");
    }
}

#[test]
fn gpu_lti_matches_cpu_reference_f64() {
    let Some(ctx) = common::gpu_or_skip("gpu_lti_matches_cpu_reference_f64") else { return };
    if !ctx.supports_f64() {
        println!("skipped: adapter `{}` has no SHADER_F64", ctx.adapter().name);
        return;
    }
    // Rounding-level agreement, the CPU kernels' own bound (sim/cpu/lti.rs TOL_F64): the
    // recurrences are contractive (|λ| ≤ 0.995) with well-conditioned eigenvectors, and the
    // only differences are FMA contraction and summation rounding (~1e-14 observed).
    check_against_reference(&ctx, Precision::F64, 1e-12);
}

#[test]
fn gpu_lti_matches_cpu_reference_f32() {
    let Some(ctx) = common::gpu_or_skip("gpu_lti_matches_cpu_reference_f32") else { return };
    // f32 unit roundoff is 6e-8; matrices and input are rounded to f32 once, and the
    // response memory 1/(1−|λ|) ≤ 200 amplifies that (the workload's eigenvectors are well
    // conditioned at every n: T = I + 0.3·randn/√n). The CPU f32 kernels differ from the f64
    // reference by ≤ 8e-7 for n = 24, 96 and 130; 1e-5 leaves a margin of ten.
    check_against_reference(&ctx, Precision::F32, 1e-5);
}

#[test]
fn gpu_lti_chunking_and_dispatch_split_give_identical_results() {
    let Some(ctx) = common::gpu_or_skip("gpu_lti_chunking_and_dispatch_split") else { return };
    let (n, pool, k) = (6, 50, 120);
    let data = workload(n, pool, k);
    // 130 lanes over a pool of 50 systems: lane i runs system i mod 50.
    let pr = problem(n, 130, &data);
    for precision in [Precision::F32, Precision::F64] {
        if precision == Precision::F64 && !ctx.supports_f64() {
            continue;
        }
        let kernel = LtiKernel::new(&ctx, precision).expect("compiles");
        let whole = kernel.propagate(&ctx, &pr, &LtiGpuSettings::default(), &NoProgress);
        let whole = whole.expect("one chunk");
        assert_eq!((whole.chunks, whole.dispatches), (1, 1), "{precision:?}");
        assert!(whole.pool_resident, "{precision:?}");
        // Tiny chunks over a resident pool, one step per dispatch.
        let tiny = LtiGpuSettings {
            max_chunk_systems: Some(7),
            max_steps_per_dispatch: 1,
            ..LtiGpuSettings::default()
        };
        let split = kernel.propagate(&ctx, &pr, &tiny, &NoProgress).expect("19 chunks");
        assert_eq!(split.chunks, 130usize.div_ceil(7), "{precision:?}");
        assert_eq!(split.dispatches, split.chunks * k, "{precision:?}");
        // A budget too small for the pool: every chunk packs its own systems.
        let packed = LtiGpuSettings {
            max_chunk_bytes: 8192,
            max_steps_per_dispatch: 17,
            ..LtiGpuSettings::default()
        };
        let packed = kernel.propagate(&ctx, &pr, &packed, &NoProgress).expect("packed chunks");
        assert!(!packed.pool_resident && packed.chunks >= 5, "{precision:?}: {}", packed.chunks);
        // Bit for bit: each lane runs the same arithmetic whatever the split.
        assert_eq!(whole.metrics, split.metrics, "{precision:?}");
        assert_eq!(whole.metrics, packed.metrics, "{precision:?}");
        for lane in 0..80 {
            let (x, y) = (lane * P, (lane + pool) * P);
            assert_eq!(whole.metrics.rms[x..x + P], whole.metrics.rms[y..y + P], "lane {lane}");
        }
    }
}

#[test]
fn gpu_lti_edge_cases_and_limits() {
    let Some(ctx) = common::gpu_or_skip("gpu_lti_edge_cases_and_limits") else { return };
    let kernel = LtiKernel::new(&ctx, Precision::F32).expect("compiles");
    let data = workload(3, 4, 0);
    // No steps: zero metrics, no dispatch.
    let run =
        kernel.propagate(&ctx, &problem(3, 4, &data), &LtiGpuSettings::default(), &NoProgress);
    let run = run.expect("K = 0");
    assert_eq!(run.dispatches, 0);
    assert!(run.metrics.peak_abs.iter().chain(&run.metrics.rms).all(|&v| v == 0.0));
    // No systems: nothing at all.
    let run =
        kernel.propagate(&ctx, &problem(3, 0, &data), &LtiGpuSettings::default(), &NoProgress);
    assert!(run.expect("S = 0").metrics.peak_abs.is_empty());
    // A state dimension over the kernel's limit is refused with the limit named.
    let big = workload(129, 1, 2);
    let e = kernel.propagate(&ctx, &problem(129, 1, &big), &LtiGpuSettings::default(), &NoProgress);
    assert!(matches!(&e, Err(GpuError::Unsupported(m)) if m.contains("1..=128")), "{e:?}");
}

#[test]
fn gpu_shader_and_layout_errors_are_errs_not_panics() {
    let Some(ctx) = common::gpu_or_skip("gpu_shader_and_layout_errors_are_errs") else { return };
    // A module that does not validate (a float returned as u32), through the same helper
    // every kernel uses.
    let broken =
        compose(Precision::F32, "@compute @workgroup_size(64) fn broken() { let x: u32 = 1.5; }");
    let e = ctx.create_kernel(&KernelSpec {
        label: "broken",
        source: &broken,
        entry_point: "broken",
        bindings: &[],
    });
    match e {
        Err(GpuError::Validation { label, message }) => {
            assert_eq!(label, "broken");
            assert!(!message.is_empty());
        }
        other => panic!("expected a validation error, got {other:?}"),
    }
    // A valid module with a host layout that contradicts it (a uniform where the shader
    // has read-write storage).
    let source = Kernel::LtiStep.module(Precision::F32);
    let mut wrong = Kernel::LtiStep.bindings().to_vec();
    wrong[5] = Binding::Uniform;
    let e = ctx.create_kernel(&KernelSpec {
        label: "lti_step",
        source: &source,
        entry_point: "lti_step",
        bindings: &wrong,
    });
    assert!(matches!(e, Err(GpuError::Validation { .. })), "{e:?}");
    // A missing entry point.
    let e = ctx.create_kernel(&KernelSpec {
        label: "lti_step",
        source: &source,
        entry_point: "no_such_entry",
        bindings: Kernel::LtiStep.bindings(),
    });
    assert!(matches!(e, Err(GpuError::Validation { .. })), "{e:?}");
    // The context stays usable after captured errors.
    let kernel = LtiKernel::new(&ctx, Precision::F32).expect("a good kernel still compiles");
    let data = workload(2, 3, 10);
    assert!(
        kernel
            .propagate(&ctx, &problem(2, 3, &data), &LtiGpuSettings::default(), &NoProgress)
            .is_ok()
    );
}

/// Loses the device after the first completed dispatch.
struct LoseAfterFirst<'a> {
    ctx: &'a GpuContext,
    calls: AtomicUsize,
}

impl Progress for LoseAfterFirst<'_> {
    fn inc(&self, _n: u64) {
        if self.calls.fetch_add(1, Ordering::SeqCst) == 0 {
            self.ctx.lose_device_for_test();
        }
    }
}

#[test]
fn gpu_device_loss_mid_run_is_an_err() {
    let Some(ctx) = common::gpu_or_skip("gpu_device_loss_mid_run_is_an_err") else { return };
    let kernel = LtiKernel::new(&ctx, Precision::F32).expect("compiles");
    let data = workload(4, 20, 40);
    let settings = LtiGpuSettings { max_steps_per_dispatch: 2, ..LtiGpuSettings::default() };
    let progress = LoseAfterFirst { ctx: &ctx, calls: AtomicUsize::new(0) };
    let e = kernel.propagate(&ctx, &problem(4, 20, &data), &settings, &progress);
    let e = e.expect_err("a lost device must end the run with an Err");
    assert!(e.is_device_failure(), "{e:?}");
    assert!(e.fallback_line().contains("finishing on the cpu"));
    // And every later call says so too.
    assert!(LtiKernel::new(&ctx, Precision::F32).is_err());
}

#[test]
fn gpu_bench_reports_parity_and_throughput() {
    let Some(_ctx) = common::gpu_or_skip("gpu_bench_reports_parity_and_throughput") else { return };
    let cfg = LtiBenchConfig { states: 8, samples: 100, steps: 60, f32: true, seed: 3 };
    let v = squall::bench::run_lti_bench_gpu(&cfg, AdapterPolicy::AllowSoftware).expect("bench");
    assert_eq!(v["bench"], "sim/gpu/lti/n=8/S=100/K=60");
    for key in ["seconds", "sample_steps_per_s", "gflops", "end_to_end_seconds"] {
        assert!(v[key].as_f64().is_some_and(|x| x > 0.0), "{key}: {}", v[key]);
    }
    assert!(v["adapter"]["name"].as_str().is_some_and(|s| !s.is_empty()));
    assert!(v["parity"]["max_rel_diff_peak"].as_f64().is_some_and(|d| d < 1e-4), "{v}");
    assert!(v["parity"]["max_rel_diff_rms"].as_f64().is_some_and(|d| d < 1e-4), "{v}");
    assert!(v["cpu_kernel"]["sample_steps_per_s"].as_f64().is_some_and(|x| x > 0.0));
    assert_eq!(v["baseline"]["name"], "naive_rowmajor_1thread");
}

#[test]
fn backends_lists_the_adapter_and_the_auto_choice() {
    let Some(ctx) = common::gpu_or_skip("backends_lists_the_adapter") else { return };
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_squall"))
        .arg("backends")
        .output()
        .expect("runs");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.lines().any(|l| l.starts_with("cpu\tavailable")), "{text}");
    assert!(text.contains(&ctx.adapter().name), "{text}");
    assert!(text.contains("f64 "), "{text}");
    let auto = text.lines().find(|l| l.starts_with("auto\t")).expect("an auto line");
    if ctx.adapter().kind.is_hardware() {
        assert!(auto.starts_with("auto\tgpu"), "{auto}");
    } else {
        assert!(auto.starts_with("auto\tcpu"), "a software adapter is never auto: {auto}");
    }
}
