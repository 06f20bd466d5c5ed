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

// ---- The closed-loop kernel ------------------------------------------------------------

/// A test kernel over `common.wgsl` and the precision's normal transform: per item of six
/// input words (seed, stream, index as (lo, hi) pairs) the Philox block, the two normals of
/// the block and the normal of the first two input words taken as a raw (hi, lo) pair.
const PHILOX_PROBE: &str = r#"
@group(0) @binding(0) var<storage, read> inp: array<u32>;
@group(0) @binding(1) var<storage, read_write> words_out: array<u32>;
@group(0) @binding(2) var<storage, read_write> normals_out: array<real>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn philox_probe(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&inp) / 6u) {
        return;
    }
    let b = 6u * i;
    let w = philox_block(vec2<u32>(inp[b], inp[b + 1u]), vec2<u32>(inp[b + 2u], inp[b + 3u]),
        vec2<u32>(inp[b + 4u], inp[b + 5u]));
    words_out[4u * i] = w.x;
    words_out[4u * i + 1u] = w.y;
    words_out[4u * i + 2u] = w.z;
    words_out[4u * i + 3u] = w.w;
    normals_out[3u * i] = normal_from_words(w.x, w.y);
    normals_out[3u * i + 1u] = normal_from_words(w.z, w.w);
    normals_out[3u * i + 2u] = normal_from_words(inp[b], inp[b + 1u]);
}
"#;

/// (seed, stream, index) triples: edges, and word pairs in every binade of the tail
/// probability (the first two words double as a raw (hi, lo) pair), both halves.
fn philox_inputs() -> Vec<(u64, u64, u64)> {
    let mut v = vec![(0, 0, 0), (u64::MAX, u64::MAX, u64::MAX), (1, 2, 3), (0x5eed, 7, 1 << 40)];
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for s in 0..32u32 {
        for _ in 0..4 {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            let lo = (x >> 32) as u32;
            let hi = (1u32 << s) | ((x as u32) & ((1u32 << s) - 1).min(0x7FFF_FFFF));
            let seed = (u64::from(hi) << 32) | u64::from(lo);
            v.push((seed.swap_bytes(), x, x >> 7));
            // Low words first in the kernel's input: seed_lo = hi, seed_hi = lo of the pair.
            v.push(((u64::from(lo) << 32) | u64::from(hi), x ^ 1, x >> 3));
            v.push(((u64::from(!lo) << 32) | u64::from(!hi), x ^ 2, x >> 5));
        }
    }
    v
}

/// (seed, stream, index) inputs, the device's Philox words, and its normals.
type Probe = (Vec<(u64, u64, u64)>, Vec<u32>, Vec<f64>);

fn probe(ctx: &GpuContext, precision: Precision) -> Probe {
    use squall::sim::gpu::shader::normal_source;
    let source = compose(precision, &format!("{}\n{PHILOX_PROBE}", normal_source(precision)));
    let kernel = ctx
        .create_kernel(&KernelSpec {
            label: "philox_probe",
            source: &source,
            entry_point: "philox_probe",
            bindings: &[Binding::ReadOnlyStorage, Binding::Storage, Binding::Storage],
        })
        .expect("probe compiles");
    let inputs = philox_inputs();
    let words: Vec<u32> = inputs
        .iter()
        .flat_map(|&(seed, stream, index)| {
            [seed as u32, (seed >> 32) as u32, stream as u32, (stream >> 32) as u32]
                .into_iter()
                .chain([index as u32, (index >> 32) as u32])
        })
        .collect();
    let n = inputs.len();
    let inp = ctx.buffer_from("probe in", Binding::ReadOnlyStorage, &words).expect("buffer");
    let out = ctx.buffer_zeroed("probe words", Binding::Storage, 16 * n as u64).expect("buffer");
    let size = if precision == Precision::F64 { 8 } else { 4 };
    let normals =
        ctx.buffer_zeroed("probe normals", Binding::Storage, 3 * size * n as u64).expect("buffer");
    let bind = ctx.bind(&kernel, &[&inp, &out, &normals]).expect("bind");
    ctx.dispatch_passes(&kernel, &bind, (n as u32).div_ceil(64), 1, |_| Ok(()), |_| {})
        .expect("dispatch");
    let w: Vec<u32> = ctx.read_back(&out, 4 * n).expect("read");
    let z: Vec<f64> = if precision == Precision::F64 {
        ctx.read_back::<f64>(&normals, 3 * n).expect("read")
    } else {
        ctx.read_back::<f32>(&normals, 3 * n).expect("read").into_iter().map(f64::from).collect()
    };
    (inputs, w, z)
}

#[test]
fn gpu_philox_words_equal_rng_block_and_normals_track_the_cpu() {
    use squall::sampling::rng;
    let Some(ctx) = common::gpu_or_skip("gpu_philox_words_equal_rng_block") else { return };
    for precision in [Precision::F32, Precision::F64] {
        if precision == Precision::F64 && !ctx.supports_f64() {
            continue;
        }
        let (inputs, w, z) = probe(&ctx, precision);
        let mut worst: f64 = 0.0;
        for (i, &(seed, stream, index)) in inputs.iter().enumerate() {
            let b = rng::block(seed, stream, index);
            assert_eq!(&w[4 * i..4 * i + 4], &b, "block({seed}, {stream}, {index})");
            let pairs = [(b[0], b[1]), (b[2], b[3]), (seed as u32, (seed >> 32) as u32)];
            for (j, &(hi, lo)) in pairs.iter().enumerate() {
                let want = match precision {
                    Precision::F32 => f64::from(rng::normal_f32_from_words(hi, lo)),
                    Precision::F64 => rng::normal_from_words(hi, lo),
                };
                let got = z[3 * i + j];
                worst = worst.max((got - want).abs() / want.abs().max(1.0));
            }
        }
        println!("{precision:?}: worst normal deviation {worst:.2e} (relative to max(1, |z|))");
        // f32: a few ulps of the same steps (WGSL's ÷ and sqrt may differ by 2.5 ulp); f64:
        // only the hand-built ln differs from the CPU's, by a few ulps.
        let tol = match precision {
            Precision::F32 => 4.0 * f64::from(f32::EPSILON),
            Precision::F64 => 1e-14,
        };
        assert!(worst <= tol, "{precision:?}: normals off by {worst:e}");
    }
}

/// The nominal plan of `file` with its samples repeated to `n` (sample i runs scenario
/// i mod scenarios on the nominal variant).
fn repeated_plan(file: &str, n: usize) -> squall::sim::Plan {
    use squall::sim::{FixedSource, Plan, Sample};
    let study = common::shipped_study(file);
    let designs = squall::run::design_nominal(&study).expect("designs");
    let nominal = squall::run::plan::nominal_plan(&study, &designs, &study.metrics, study.seed)
        .expect("plan");
    let variant = nominal.source.variant(0).expect("variant");
    let scenarios: Vec<_> =
        (0..nominal.samples()).map(|s| nominal.source.scenario(s).expect("scenario")).collect();
    let ns = scenarios.len();
    let samples = (0..n).map(|i| Sample { variant: 0, scenario: i % ns }).collect();
    Plan::fixed(
        nominal.settings.clone(),
        FixedSource { variants: vec![variant], scenarios, samples },
        nominal.controllers.clone(),
        nominal.signals.clone(),
        nominal.metrics.clone(),
    )
}

/// `study` run through `squall::run::run` on `backend` at `precision`.
fn run_study(
    study: &std::sync::Arc<squall::study::Study>,
    backend: squall::sim::BackendChoice,
    precision: Precision,
) -> squall::run::Results {
    let opts =
        squall::run::RunOptions { backend, precision: Some(precision), ..Default::default() };
    squall::run::run(study.clone(), &opts, &squall::run::Quiet).expect("run")
}

fn same_outcomes(a: &squall::sim::Outcomes, b: &squall::sim::Outcomes) -> Result<(), String> {
    for (c, (ra, rb)) in a.runs.iter().zip(&b.runs).enumerate() {
        if ra.len() != rb.len() {
            return Err(format!("controller {c}: {} vs {} outcomes", ra.len(), rb.len()));
        }
        for (s, (x, y)) in ra.iter().zip(rb).enumerate() {
            let bits = |o: &squall::sim::SampleOutcome| -> Vec<u64> {
                o.metrics.iter().map(|v| v.to_bits()).collect()
            };
            if x.status != y.status
                || format!("{:?}", x.evidence) != format!("{:?}", y.evidence)
                || bits(x) != bits(y)
                || x.limited != y.limited
            {
                return Err(format!("controller {c}, sample {s}: {x:?} vs {y:?}"));
            }
        }
    }
    Ok(())
}

#[test]
fn gpu_closed_loop_chunks_and_dispatch_windows_do_not_change_results() {
    use squall::sim::Backend;
    use squall::sim::gpu::{ClosedLoopSettings, GpuBackend};
    let Some(ctx) = common::gpu_or_skip("gpu_closed_loop_chunks") else { return };
    let plan = repeated_plan("minimal.toml", 40);
    let lqr = plan.controllers.iter().position(|c| c.name == "lqr").expect("lqr");
    let one = GpuBackend::new(ctx, Precision::F32).expect("backend");
    assert!(one.supports(&plan, lqr).is_ok());
    let whole = one.simulate(&plan, &[lqr], &NoProgress).expect("one chunk");
    let ctx = common::gpu_or_skip("gpu_closed_loop_chunks").expect("opened above");
    let small = ClosedLoopSettings {
        max_chunk_lanes: Some(7),
        max_steps_per_dispatch: 13,
        ..ClosedLoopSettings::default()
    };
    let split = GpuBackend::new(ctx, Precision::F32)
        .expect("backend")
        .with_settings(small)
        .with_block_samples(17);
    let parts = split.simulate(&plan, &[lqr], &NoProgress).expect("chunks");
    same_outcomes(&whole, &parts).expect("identical for any chunking");
    assert_eq!(whole.runs[0].len(), 40);
}

#[test]
fn gpu_backend_refuses_loops_over_the_state_limit_and_f32_qp_laws() {
    use squall::sim::gpu::GpuBackend;
    use squall::sim::gpu::shader::MAX_STATES;
    use squall::sim::{Backend, Unsupported};
    let Some(ctx) = common::gpu_or_skip("gpu_backend_refuses") else { return };
    let backend = GpuBackend::new(ctx, Precision::F32).expect("backend");
    // A stable diagonal plant of MAX_STATES + 1 states with one input, closed by LQR.
    let n = MAX_STATES + 1;
    let rows = |f: &dyn Fn(usize, usize) -> f64, r: usize, c: usize| -> String {
        let v: Vec<String> = (0..r)
            .map(|i| {
                format!(
                    "[{}]",
                    (0..c).map(|j| format!("{:e}", f(i, j))).collect::<Vec<_>>().join(",")
                )
            })
            .collect();
        format!("[{}]", v.join(","))
    };
    let names = |p: &str, k: usize| -> String {
        (0..k).map(|i| format!("\"{p}{i}\"")).collect::<Vec<_>>().join(",")
    };
    let model = format!(
        r#"{{"continuous": true, "A": {}, "B": {}, "C": {}, "D": {},
  "states": [{}], "inputs": ["u"], "outputs": ["y"]}}"#,
        rows(&|i, j| if i == j { -1.0 - i as f64 * 0.01 } else { 0.0 }, n, n),
        rows(&|_, _| 1.0, n, 1),
        rows(&|_, j| if j == 0 { 1.0 } else { 0.0 }, 1, n),
        rows(&|_, _| 0.0, 1, 1),
        names("x", n)
    );
    let text = r#"[study]
name = "big"
samples = 1
dt_s = 0.1
duration_s = 1.0
[plant]
file = "m.json"
[[scenario]]
name = "step"
reference = { x0 = 1.0 }
[[controller]]
name = "law"
kind = "lqr"
time = "discrete"
q = [1.0]
r = [1.0]
[metrics]
list = ["peak:y"]
"#
    .replace("q = [1.0]", &format!("q = [{}]", vec!["1.0"; n].join(",")));
    let study = common::parse_with_files("big.toml", &text, &[("m.json", &model)]).expect("study");
    let designs = squall::run::design_nominal(&study).expect("designs");
    let plan = squall::run::plan::nominal_plan(&study, &designs, &study.metrics, 1).expect("plan");
    assert_eq!(
        backend.supports(&plan, 0),
        Err(Unsupported::StateDimension { states: n, limit: MAX_STATES })
    );
    // A run on the GPU sends that controller to the batched CPU kernels (not the scalar
    // reference), naming the limit, and gives the CPU's outcome.
    drop(backend);
    let study = std::sync::Arc::new(study);
    let on = |backend| run_study(&study, backend, Precision::F32);
    let gpu = on(squall::sim::BackendChoice::Gpu);
    let cpu = on(squall::sim::BackendChoice::Cpu);
    assert_eq!(gpu.routes[0].backend, "cpu-batched-f32");
    let why = gpu.routes[0].unsupported.clone().expect("a refusal");
    assert!(why.contains(&n.to_string()) && why.contains(&MAX_STATES.to_string()), "{why}");
    assert_eq!(format!("{:?}", gpu.outcomes.runs[0]), format!("{:?}", cpu.outcomes.runs[0]));
    let backend = GpuBackend::new(
        common::gpu_or_skip("gpu_backend_refuses").expect("the adapter again"),
        Precision::F32,
    )
    .expect("backend");
    // The minimal study's MPC is a QP law: f64 lanes only (its solver is f64), so the f32
    // kernel refuses it and the f64 kernel (where the adapter has SHADER_F64) runs it.
    let minimal = repeated_plan("minimal.toml", 1);
    let mpc = minimal.controllers.iter().position(|c| c.name == "mpc").expect("mpc");
    let lqr = minimal.controllers.iter().position(|c| c.name == "lqr").expect("lqr");
    assert_eq!(backend.supports(&minimal, mpc), Err(Unsupported::QpLawF32));
    assert_eq!(backend.supports(&minimal, lqr), Ok(()));
    let ctx = common::gpu_or_skip("gpu_backend_refuses").expect("the adapter again");
    if ctx.supports_f64() {
        let backend = GpuBackend::new(ctx, Precision::F64).expect("backend");
        assert_eq!(backend.supports(&minimal, mpc), Ok(()));
    }
}

#[test]
fn gpu_device_loss_finishes_the_run_on_the_cpu() {
    use squall::sim::Backend;
    use squall::sim::cpu::BatchedBackend;
    use squall::sim::gpu::GpuBackend;
    let Some(ctx) = common::gpu_or_skip("gpu_device_loss_finishes_on_the_cpu") else { return };
    let plan = repeated_plan("minimal.toml", 5);
    let lqr = plan.controllers.iter().position(|c| c.name == "lqr").expect("lqr");
    let backend = GpuBackend::new(ctx, Precision::F32).expect("backend");
    backend.context().lose_device_for_test();
    let out = backend.simulate(&plan, &[lqr], &NoProgress).expect("finished on the cpu");
    let cpu = BatchedBackend { precision: Precision::F32, qp: Default::default() }
        .simulate(&plan, &[lqr], &NoProgress)
        .expect("cpu");
    same_outcomes(&out, &cpu).expect("the cpu's outcomes");
}

// ---- explicit_eval: explicit-MPC point location and evaluation ------------------------------

use squall::control::explicit::PwaTable;
use squall::sim::gpu::explicit::{
    self as gx, ExplicitGpuRun, ExplicitGpuSettings, ExplicitKernel, NO_REGION, evaluate_cpu,
};

/// Box [−2, 2]², nu = 2 (every value and every product an exact f32, so both precisions must
/// give the answers below bit for bit):
/// * region 0, the square |θ|∞ ≤ 1: u = (θ₀/2 − θ₁, 1);
/// * region 1, θ₀ ≥ 1: u = (θ₀ − 1/2, θ₁ + 2);
/// * region 2, 3/2 ≤ θ₁ ≤ 2: u = (3, 4).
///
/// The strip 1 < θ₁ < 3/2 (θ₀ < 1) and θ₁ < −1 (θ₀ < 1) are in no region.
fn hand_table() -> PwaTable {
    let mut t = PwaTable::new(2, 2, vec![-2.0, -2.0], vec![2.0, 2.0]);
    let square = [1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0];
    t.push(&square, &[1.0; 4], &[0.5, -1.0, 0.0, 0.0], &[0.0, 1.0]);
    t.push(&[-1.0, 0.0], &[-1.0], &[1.0, 0.0, 0.0, 1.0], &[-0.5, 2.0]);
    t.push(&[0.0, 1.0, 0.0, -1.0], &[2.0, -1.5], &[0.0; 4], &[3.0, 4.0]);
    t
}

/// (θ, first, region, u) worked out by hand from [`hand_table`].
fn hand_answers() -> Vec<([f64; 2], usize, u32, [f64; 2])> {
    let none = [f64::NAN; 2];
    vec![
        ([0.5, -0.5], 0, 0, [0.75, 1.0]),
        ([1.0, 0.0], 0, 0, [0.5, 1.0]), // on the square's facet: the first region wins
        ([1.0, 0.0], 1, 1, [0.5, 2.0]), // … unless the search starts after it
        ([1.5, 0.0], 0, 1, [1.0, 2.0]),
        ([0.0, 1.75], 0, 2, [3.0, 4.0]),
        ([0.0, 1.25], 0, NO_REGION, none), // the strip between regions 0 and 2
        ([-1.5, -1.5], 0, NO_REGION, none),
        ([0.5, -0.5], 1, NO_REGION, none),
        ([0.0, 1.75], 3, NO_REGION, none), // first past the last region
        ([3.0, 0.0], 0, NO_REGION, none),  // outside the box
        ([2.0, 2.0], 0, 1, [1.5, 4.0]),    // the box's corner is in it
        ([f64::NAN, 0.0], 0, NO_REGION, none),
        ([f64::INFINITY, 0.0], 0, NO_REGION, none),
    ]
}

fn bits(v: &[f64]) -> Vec<u64> {
    // Every NaN compares as one value: "no command".
    v.iter().map(|x| if x.is_nan() { u64::MAX } else { x.to_bits() }).collect()
}

fn precisions(ctx: &GpuContext) -> Vec<Precision> {
    let mut p = vec![Precision::F32];
    if ctx.supports_f64() {
        p.push(Precision::F64);
    } else {
        println!("note: adapter `{}` has no SHADER_F64; f64 parity not run", ctx.adapter().name);
    }
    p
}

fn gpu_eval(
    ctx: &GpuContext,
    precision: Precision,
    table: &PwaTable,
    first: usize,
    points: &[f64],
    settings: &ExplicitGpuSettings,
) -> ExplicitGpuRun {
    let kernel = ExplicitKernel::new(ctx, precision).expect("explicit_eval compiles");
    let gpu_table = kernel.upload(ctx, table).expect("table uploads");
    kernel.evaluate(ctx, &gpu_table, first, points, settings).expect("evaluates")
}

/// How the f32 kernel's answers relate to the CPU twin's (module doc of sim/gpu/explicit.rs).
#[derive(Debug, Default)]
struct F32Agreement {
    /// Points whose every decisive test clears the f32 tolerance.
    clear: usize,
    /// Points located differently from the CPU twin (none of them clear).
    differing: usize,
    /// Largest |Δu| over differing points located by both.
    max_du_differing: f64,
    /// Largest |u_f32 − f64 law of the GPU's region| relative to its tolerance.
    worst_command_ratio: f64,
}

/// Checks the f32 kernel's `gpu` answers against the CPU twin's `(regions, commands)`:
/// every answer is the sequential search on facets moved by at most the stated tolerance,
/// clear points are located as on the CPU, commands are the f64 law within tolerance.
fn check_f32(
    t: &PwaTable,
    first: usize,
    points: &[f64],
    gpu: &ExplicitGpuRun,
    (regions, commands): (&[u32], &[f64]),
) -> F32Agreement {
    let (n, nu) = (t.n_theta, t.nu);
    // A test `s ≥ 0` with tolerance `tol`: may it hold, may it fail, after rounding?
    let may_hold = |s: f64, tol: f64| s >= -tol;
    let may_fail = |s: f64, tol: f64| s < tol;
    let mut out = F32Agreement::default();
    for (p, theta) in points.chunks(n).enumerate() {
        let (g, c) = (gpu.regions[p], regions[p]);
        let at = format!("point {p} θ = {theta:?}: gpu {g:#x}, cpu {c:#x}");
        if theta.iter().any(|v| !v.is_finite()) {
            assert_eq!(g, c, "{at}: non-finite points are the CPU's");
            continue;
        }
        // (slack, tolerance) of every box side and every row of a region.
        let sides: Vec<(f64, f64)> = (0..n)
            .flat_map(|j| {
                let (lo, hi, x) = (t.theta_lo[j], t.theta_hi[j], theta[j]);
                [(x - lo, gx::f32_bound_tolerance(x, lo)), (hi - x, gx::f32_bound_tolerance(x, hi))]
            })
            .collect();
        let rows = |r: usize| -> Vec<(f64, f64)> {
            (t.row_start[r] as usize..t.row_start[r + 1] as usize)
                .map(|i| {
                    let a = &t.a[i * n..(i + 1) * n];
                    let d: f64 = a.iter().zip(theta).map(|(x, y)| x * y).sum();
                    (t.b[i] - d, gx::f32_facet_tolerance(a, t.b[i], theta))
                })
                .collect()
        };
        let holds = |s: &[(f64, f64)]| s.iter().all(|&(v, e)| may_hold(v, e));
        let fails = |s: &[(f64, f64)]| s.iter().any(|&(v, e)| may_fail(v, e));
        let clear_verdict = |s: &[(f64, f64)]| !(holds(s) && fails(s));
        // Justified: the sequential search with every test perturbed within its tolerance.
        let last = if g == NO_REGION { t.regions() } else { g as usize };
        let box_ok = if g == NO_REGION {
            fails(&sides) || (first..last).all(|r| fails(&rows(r)))
        } else {
            holds(&sides) && (first..last).all(|r| fails(&rows(r))) && holds(&rows(g as usize))
        };
        assert!(box_ok, "{at}: not the search on facets moved within the f32 tolerance");
        // Clear points: every test the CPU's search decided is beyond the tolerance.
        let cpu_last = if c == NO_REGION { t.regions() } else { c as usize + 1 };
        let clear = clear_verdict(&sides)
            && (!t.in_box(theta) || (first..cpu_last).all(|r| clear_verdict(&rows(r))));
        if clear {
            out.clear += 1;
            assert_eq!(g, c, "{at}: a clear point located elsewhere");
        }
        if g != c {
            out.differing += 1;
        }
        if g != NO_REGION {
            let r = g as usize;
            let mut exact = vec![0.0; nu];
            t.evaluate(r, theta, &mut exact);
            for k in 0..nu {
                let row = &t.gain[(r * nu + k) * n..(r * nu + k + 1) * n];
                let tol = gx::f32_command_tolerance(row, t.offset[r * nu + k], theta);
                let du = (gpu.commands[p * nu + k] - exact[k]).abs();
                assert!(du <= tol, "{at}: u[{k}] off by {du:e} > {tol:e}");
                out.worst_command_ratio = out.worst_command_ratio.max(du / tol);
                if c != NO_REGION && g != c {
                    let d = (gpu.commands[p * nu + k] - commands[p * nu + k]).abs();
                    out.max_du_differing = out.max_du_differing.max(d);
                }
            }
        }
    }
    out
}

#[test]
fn gpu_explicit_locates_and_evaluates_a_hand_built_table() {
    let Some(ctx) = common::gpu_or_skip("gpu_explicit_locates_a_hand_built_table") else { return };
    let t = hand_table();
    let default = ExplicitGpuSettings::default();
    for precision in precisions(&ctx) {
        for (theta, first, region, u) in hand_answers() {
            let at = format!("{precision:?} θ = {theta:?} from {first}");
            let cpu = evaluate_cpu(&t, first, &theta, false);
            assert_eq!((cpu.0[0], bits(&cpu.1)), (region, bits(&u)), "{at}: the CPU twin");
            let run = gpu_eval(&ctx, precision, &t, first, &theta, &default);
            assert_eq!((run.regions[0], bits(&run.commands)), (region, bits(&u)), "{at}");
        }
        // A grid over the box and beyond it, on the facets included (multiples of 1/8, all
        // exact in f32): every answer equals the CPU twin's bit for bit, whatever the cut into
        // chunks (5 points) and region windows (one region per dispatch).
        let grid: Vec<f64> = (0..41 * 41)
            .flat_map(|i| [(i / 41) as f64 / 8.0 - 2.5, (i % 41) as f64 / 8.0 - 2.5])
            .collect();
        let tiny = ExplicitGpuSettings {
            row_tests_per_dispatch: 1,
            max_chunk_points: Some(5),
            ..ExplicitGpuSettings::default()
        };
        for first in [0, 1, 2] {
            let (r, u) = evaluate_cpu(&t, first, &grid, true);
            for settings in [&default, &tiny] {
                let run = gpu_eval(&ctx, precision, &t, first, &grid, settings);
                assert_eq!(run.regions, r, "{precision:?} from {first}: regions");
                assert_eq!(bits(&run.commands), bits(&u), "{precision:?} from {first}: commands");
            }
            let cut = gpu_eval(&ctx, precision, &t, first, &grid, &tiny);
            assert_eq!((cut.windows, cut.chunks), (3 - first, (grid.len() / 2).div_ceil(5)));
        }
        // Off the grid: f32 within its tolerance, f64 bit for bit.
        let points = squall::bench::explicit::explicit_points(&t, 3000, 9);
        let cpu = evaluate_cpu(&t, 0, &points, true);
        let run = gpu_eval(&ctx, precision, &t, 0, &points, &default);
        match precision {
            Precision::F64 => {
                assert_eq!(run.regions, cpu.0);
                assert_eq!(bits(&run.commands), bits(&cpu.1));
            }
            Precision::F32 => {
                let a = check_f32(&t, 0, &points, &run, (&cpu.0, &cpu.1));
                assert!(a.clear > 2900, "{a:?}");
            }
        }
        // No points, and a table of the other precision, are answered without a dispatch.
        let kernel = ExplicitKernel::new(&ctx, precision).expect("compiles");
        let table = kernel.upload(&ctx, &t).expect("uploads");
        let empty = kernel.evaluate(&ctx, &table, 0, &[], &default).expect("empty batch");
        assert!(empty.regions.is_empty() && empty.dispatches == 0);
        let ragged = kernel.evaluate(&ctx, &table, 0, &[1.0, 2.0, 3.0], &default);
        assert!(matches!(ragged, Err(GpuError::Unsupported(m)) if m.contains("whole points")));
    }
    if ctx.supports_f64() {
        let f32_table = ExplicitKernel::new(&ctx, Precision::F32)
            .and_then(|k| k.upload(&ctx, &t))
            .expect("f32 table");
        let k64 = ExplicitKernel::new(&ctx, Precision::F64).expect("f64 kernel");
        let e = k64.evaluate(&ctx, &f32_table, 0, &[0.0, 0.0], &default);
        assert!(matches!(e, Err(GpuError::Unsupported(m)) if m.contains("F32")));
    }
    // A value beyond f32's range is refused by name, not rounded to infinity.
    let mut huge = hand_table();
    huge.b[0] = 1e300;
    let k32 = ExplicitKernel::new(&ctx, Precision::F32).expect("f32 kernel");
    let e = k32.upload(&ctx, &huge);
    assert!(matches!(&e, Err(GpuError::Unsupported(m)) if m.contains("rows (a | b)[2]")), "{e:?}");
}

/// The Citation study's `mpc_fast` with an enumerated explicit partition (≈ 800 regions,
/// n_theta = 12, nu = 1), designed by a one-sample run.
fn citation_table() -> PwaTable {
    let text = include_str!("../studies/citation_altitude.toml");
    let at = text.find("name = \"mpc_fast\"").expect("mpc_fast");
    let end = at + text[at..].find("[metrics]").expect("[metrics] after the controllers");
    let text = if text[at..end].contains("explicit") {
        text.to_string()
    } else {
        let line = at + text[at..].find("constrained = true\n").expect("constrained mpc_fast");
        let cut = line + "constrained = true\n".len();
        format!("{}explicit = {{ mode = \"enumerated\" }}\n{}", &text[..cut], &text[cut..])
    };
    let study = squall::study::parse("citation_altitude.toml", &text, &squall::study::no_files)
        .expect("study");
    let opts = squall::run::RunOptions { samples: Some(1), ..Default::default() };
    let r = squall::run::run(std::sync::Arc::new(study), &opts, &squall::run::Quiet).expect("run");
    let c = r.controllers.iter().find(|c| c.name == "mpc_fast").expect("mpc_fast");
    c.design.explicit.as_ref().expect("an explicit partition").table.clone()
}

#[test]
fn gpu_explicit_matches_the_cpu_twin_on_the_citation_table() {
    let Some(ctx) = common::gpu_or_skip("gpu_explicit_matches_the_cpu_twin_on_citation") else {
        return;
    };
    let t = citation_table();
    assert!(t.regions() > 500 && t.n_theta == 12 && t.nu == 1, "{} regions", t.regions());
    let n = t.n_theta;
    let mut points = squall::bench::explicit::explicit_points(&t, 20_000, 5);
    // And the points the device is not asked about: NaN and ±∞ in the unbounded coordinate
    // (where the CPU twin can still locate one: that coordinate has no weight in any row).
    let base = points[..n].to_vec();
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut p = base.clone();
        p[n - 1] = v;
        points.extend(p);
    }
    let total = points.len() / n;
    let outside = points.chunks(n).filter(|p| !t.in_box(p)).count();
    // From region 0 the enumerated partition covers nearly all of the box; from the middle of
    // the table on most points in the box are in no region (each searched to the table's end).
    for first in [0, t.regions() / 2] {
        let (regions, commands) = evaluate_cpu(&t, first, &points, true);
        let nowhere = regions.iter().filter(|&&r| r == NO_REGION).count() - outside;
        println!(
            "from {first}: {total} points, {outside} outside the box, {nowhere} in it but in no region"
        );
        assert!(outside > 1000 && nowhere >= 1 && total - outside - nowhere > 1000);
        if first > 0 {
            assert!(nowhere > 5000);
        }
        for precision in precisions(&ctx) {
            let run =
                gpu_eval(&ctx, precision, &t, first, &points, &ExplicitGpuSettings::default());
            assert_eq!(run.host_points, 3);
            if ctx.loop_iteration_limit().is_some() && first == 0 {
                // The table is far over llvmpipe's loop limit in one search: windows are needed.
                assert!(run.windows > 1, "{} windows", run.windows);
            }
            match precision {
                Precision::F64 => {
                    assert_eq!(run.regions, regions, "f64 from {first}: regions");
                    let same = bits(&run.commands) == bits(&commands);
                    let worst = run
                        .commands
                        .iter()
                        .zip(&commands)
                        .filter(|(g, _)| !g.is_nan())
                        .map(|(g, c)| (g - c).abs() / c.abs().max(1e-300))
                        .fold(0.0, f64::max);
                    println!(
                        "f64 from {first}: {} windows, commands bit-identical: {same}, worst rel {worst:e}",
                        run.windows
                    );
                    assert!(worst <= 1e-12, "f64 commands off by {worst:e}");
                    if ctx.adapter().driver.eq_ignore_ascii_case("llvmpipe") {
                        // llvmpipe neither contracts nor reorders: the CPU's arithmetic.
                        assert!(same, "f64 on llvmpipe: commands not bit-identical");
                    }
                }
                Precision::F32 => {
                    let a = check_f32(&t, first, &points, &run, (&regions, &commands));
                    println!("f32 from {first}: {a:?}");
                    assert!(a.clear * 100 >= total * 95, "{a:?}");
                }
            }
        }
    }
}

#[test]
fn gpu_explicit_on_the_citation_facets_f32_is_within_its_tolerance_f64_exact() {
    let Some(ctx) = common::gpu_or_skip("gpu_explicit_on_the_citation_facets") else { return };
    let t = citation_table();
    let n = t.n_theta;
    let random = squall::bench::explicit::explicit_points(&t, 4000, 6);
    let (located, _) = evaluate_cpu(&t, 0, &random, true);
    // Each located point moved onto its region's first facet (a·θ = b), then off it by −2, 0
    // and 2 times that facet's f32 tolerance: points the f32 kernel may place either side.
    let mut points = Vec::new();
    for (theta, &r) in random.chunks(n).zip(&located) {
        if r == NO_REGION {
            continue;
        }
        let i = t.row_start[r as usize] as usize;
        let (a, b) = (&t.a[i * n..(i + 1) * n], t.b[i]);
        // Move along the normal's part in the coordinates the box leaves free (a pinned one
        // moved would leave the box).
        let free = |j: usize| t.theta_lo[j] < t.theta_hi[j];
        let d: Vec<f64> = (0..n).map(|j| if free(j) { a[j] } else { 0.0 }).collect();
        let ad: f64 = a.iter().zip(&d).map(|(x, y)| x * y).sum();
        let slack = b - a.iter().zip(theta).map(|(x, y)| x * y).sum::<f64>();
        let tol = gx::f32_facet_tolerance(a, b, theta);
        for k in [-2.0, 0.0, 2.0] {
            points.extend(theta.iter().zip(&d).map(|(x, dj)| x + dj * (slack + k * tol) / ad));
        }
    }
    let total = points.len() / n;
    let (regions, commands) = evaluate_cpu(&t, 0, &points, true);
    for precision in precisions(&ctx) {
        let run = gpu_eval(&ctx, precision, &t, 0, &points, &ExplicitGpuSettings::default());
        match precision {
            Precision::F64 => {
                // On the facets, too, the f64 kernel decides every tie as the CPU does.
                assert_eq!(run.regions, regions, "f64 on the facets: regions");
                if ctx.adapter().driver.eq_ignore_ascii_case("llvmpipe") {
                    assert_eq!(bits(&run.commands), bits(&commands), "f64 on the facets");
                }
            }
            Precision::F32 => {
                let a = check_f32(&t, 0, &points, &run, (&regions, &commands));
                println!("f32 on {total} facet points: {a:?}");
                // The rounding is real (some points land in a neighbour) and the law is
                // continuous across the facets: the commands stay within 1e-5 rad.
                assert!(a.differing > 0, "{a:?}");
                assert!(a.max_du_differing <= 1e-5, "{a:?}");
            }
        }
    }
}

/// The WGSL kernel's search tree on the Citation table (tree built here): in f64 the regions
/// and commands of the CPU's search (bit for bit on llvmpipe) from region 0 and 1, at
/// uniform points and at points moved onto facets, in one dispatch per chunk; in f32 every
/// located region holds θ within the facet tolerance, commands within the command
/// tolerance, and the points located elsewhere than on the CPU stay within 1e-5 rad.
#[test]
fn gpu_explicit_tree_search_matches_the_cpu_on_the_citation_table() {
    let Some(ctx) = common::gpu_or_skip("gpu_explicit_tree_search_matches_the_cpu") else {
        return;
    };
    let mut t = citation_table();
    assert!(
        t.build_tree(squall::control::explicit::tree::TREE_MIN_REGIONS),
        "a tree over {} regions",
        t.regions()
    );
    let n = t.n_theta;
    let mut points = squall::bench::explicit::explicit_points(&t, 20_000, 8);
    let (located, _) = evaluate_cpu(&t, 0, &points[..4000 * n], true);
    for (p, &r) in located.iter().enumerate() {
        if r == NO_REGION {
            continue;
        }
        let theta = points[p * n..(p + 1) * n].to_vec();
        let i = t.row_start[r as usize] as usize;
        let (a, b) = (&t.a[i * n..(i + 1) * n], t.b[i]);
        let free = |j: usize| t.theta_lo[j] < t.theta_hi[j];
        let d: Vec<f64> = (0..n).map(|j| if free(j) { a[j] } else { 0.0 }).collect();
        let ad: f64 = a.iter().zip(&d).map(|(x, y)| x * y).sum();
        let slack = b - a.iter().zip(&theta).map(|(x, y)| x * y).sum::<f64>();
        points.extend(theta.iter().zip(&d).map(|(x, dj)| x + dj * slack / ad));
    }
    for first in [0, 1] {
        let (regions, commands) = evaluate_cpu(&t, first, &points, true);
        for precision in precisions(&ctx) {
            let run =
                gpu_eval(&ctx, precision, &t, first, &points, &ExplicitGpuSettings::default());
            assert!(run.tree && run.windows == 1, "tree {} windows {}", run.tree, run.windows);
            match precision {
                Precision::F64 => {
                    assert_eq!(run.regions, regions, "f64 tree from {first}: regions");
                    if ctx.adapter().driver.eq_ignore_ascii_case("llvmpipe") {
                        assert_eq!(bits(&run.commands), bits(&commands), "f64 tree commands");
                    }
                }
                Precision::F32 => {
                    let (mut differing, mut worst) = (0usize, 0.0f64);
                    for (p, theta) in points.chunks(n).enumerate() {
                        let (g, c) = (run.regions[p], regions[p]);
                        if g == NO_REGION {
                            differing += usize::from(c != NO_REGION);
                            continue;
                        }
                        let r = g as usize;
                        for i in t.row_start[r] as usize..t.row_start[r + 1] as usize {
                            let a = &t.a[i * n..(i + 1) * n];
                            let d: f64 = a.iter().zip(theta).map(|(x, y)| x * y).sum();
                            let tol = gx::f32_facet_tolerance(a, t.b[i], theta);
                            assert!(d - t.b[i] <= tol, "point {p}: region {r} row {i}");
                        }
                        let mut exact = [0.0];
                        t.evaluate(r, theta, &mut exact);
                        let tol = gx::f32_command_tolerance(
                            &t.gain[r * n..(r + 1) * n],
                            t.offset[r],
                            theta,
                        );
                        assert!((run.commands[p] - exact[0]).abs() <= tol, "point {p}: command");
                        if g != c {
                            differing += 1;
                            if c != NO_REGION {
                                worst = worst.max((run.commands[p] - commands[p]).abs());
                            }
                        }
                    }
                    let total = points.len() / n;
                    println!(
                        "f32 tree from {first}: {differing} of {total} differ, worst {worst:e}"
                    );
                    assert!(differing * 100 <= total, "{differing} of {total}");
                    assert!(worst <= 1e-5, "{worst:e}");
                }
            }
        }
    }
}

#[test]
fn gpu_explicit_bench_reports_cpu_and_gpu_rates() {
    let Some(_ctx) = common::gpu_or_skip("gpu_explicit_bench_reports_rates") else { return };
    let t = hand_table();
    let lines = squall::bench::explicit::bench_explicit_table(
        "hand",
        &t,
        500,
        squall::sim::gpu::AdapterPolicy::AllowSoftware,
    );
    let backends: Vec<&str> = lines.iter().filter_map(|v| v["backend"].as_str()).collect();
    assert_eq!(
        &backends[..4],
        ["cpu-1thread-sequential", "cpu-1thread", "cpu-rayon", "gpu-f32"],
        "{lines:?}"
    );
    // Three regions: below the tree's minimum, so every CPU line searches sequentially.
    assert!(lines[..3].iter().all(|v| v["search"] == "sequential"), "{lines:?}");
    for v in &lines {
        assert!(v["evaluations_per_s"].as_f64().is_some_and(|x| x > 0.0), "{v}");
        assert!(v["mean_regions_tested"].as_f64().is_some_and(|x| x > 0.0 && x <= 3.0), "{v}");
        assert_eq!(v["points"], 500);
    }
    for v in &lines[3..] {
        assert!(v["adapter"]["name"].as_str().is_some_and(|s| !s.is_empty()), "{v}");
        assert_eq!(v["parity"]["regions_differing"], 0, "{v}");
    }
}

/// `Qp` laws in the f64 GPU closed loop: the device tries the unconstrained shortcut and
/// searches the explicit partition (the search tree of the enumerated one, the visited
/// regions in order), and hands only what neither serves to Clarabel on the CPU at that
/// tick. On the Citation MPC online, hybrid and explicit, the GPU gives the batched CPU
/// kernel's outcomes bit for bit with the same step routes, and hands off exactly the steps
/// that called Clarabel (a device search that missed a region would hand off more; one that
/// found a wrong region would change the metrics or the routes).
#[test]
fn gpu_f64_qp_laws_hand_off_exactly_the_clarabel_steps() {
    let Some(ctx) = common::gpu_or_skip("gpu_f64_qp_laws_hand_off") else { return };
    if !ctx.supports_f64() {
        println!("skipped: adapter `{}` has no SHADER_F64", ctx.adapter().name);
        return;
    }
    drop(ctx);
    let mut study = common::shipped_study("citation_explicit.toml");
    study.samples = 6;
    study.sim.steps = 5000;
    study.claims.clear();
    study.criteria.clear();
    let study = std::sync::Arc::new(study);
    let on = |backend| run_study(&study, backend, Precision::F64);
    let gpu = on(squall::sim::BackendChoice::Gpu);
    let cpu = on(squall::sim::BackendChoice::Cpu);
    same_outcomes(&gpu.outcomes, &cpu.outcomes).expect("GPU f64 = batched CPU f64");
    let (mut clarabel, mut handed, mut regions) = (0, 0, 0);
    for (c, ctrl) in gpu.controllers.iter().enumerate() {
        let route = &gpu.routes[c];
        assert!(route.backend.starts_with("gpu"), "{}: {route:?}", ctrl.name);
        let (g, q) = (ctrl.qp.clone().expect("qp"), cpu.controllers[c].qp.clone().expect("qp"));
        let routes = |q: &squall::run::QpResult| {
            (q.steps, q.unconstrained, q.explicit, q.warm, q.solves, q.failures, q.retries)
        };
        assert_eq!(routes(&g), routes(&q), "{}: step routes", ctrl.name);
        for (s, (a, b)) in gpu.outcomes.runs[c].iter().zip(&cpu.outcomes.runs[c]).enumerate() {
            assert_eq!(a.qp, b.qp, "{} sample {s}", ctrl.name);
        }
        assert_eq!(route.handed_off, Some(g.solves + g.warm), "{}: {g:?}", ctrl.name);
        assert_eq!(cpu.routes[c].handed_off, None);
        clarabel += g.solves;
        handed += g.solves + g.warm;
        regions += g.explicit;
    }
    assert!(
        handed > 100 && clarabel > 0 && regions > 200,
        "handed to the CPU {handed} (Clarabel {clarabel}), other regions {regions}"
    );
    // The report says how many steps went to the CPU.
    let report = squall::report::markdown::report(&gpu);
    let online = gpu.controllers.iter().position(|c| c.name == "mpc_fast_online").expect("online");
    let line = format!(
        "- `mpc_fast_online` (QP law) ran on `gpu-f64`: {} controller steps handed to the CPU",
        gpu.controllers[online].qp.clone().map(|q| q.solves + q.warm).expect("qp")
    );
    assert!(report.contains(&line), "{line}");
    // Both ways of locating on the device — inside the loop where the search fits its budget,
    // `explicit_eval` over the parked lanes — give the same outcomes and hand-offs.
    let all: Vec<usize> = (0..cpu.controllers.len()).collect();
    for in_loop in [true, false] {
        use squall::sim::Backend;
        let ctx = common::gpu_or_skip("gpu_f64_qp_laws_hand_off").expect("the adapter again");
        let settings =
            squall::sim::gpu::ClosedLoopSettings { search_in_loop: in_loop, ..Default::default() };
        let backend = squall::sim::gpu::GpuBackend::new(ctx, Precision::F64)
            .expect("backend")
            .with_settings(settings);
        let out = backend.simulate(&cpu.plan, &all, &NoProgress).expect("simulate");
        same_outcomes(&out, &cpu.outcomes).expect("GPU f64 = batched CPU f64");
        for (c, ctrl) in cpu.controllers.iter().enumerate() {
            let q = ctrl.qp.clone().expect("qp");
            assert_eq!(
                out.handed_off[c],
                Some(q.solves + q.warm),
                "in loop {in_loop}: {}",
                ctrl.name
            );
            for (s, (a, b)) in out.runs[c].iter().zip(&cpu.outcomes.runs[c]).enumerate() {
                assert_eq!(a.qp, b.qp, "in loop {in_loop}: {} sample {s}", ctrl.name);
            }
        }
    }
}
