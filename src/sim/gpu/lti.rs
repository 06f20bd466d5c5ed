//! Host of `shaders/lti_step.wgsl`: batched open-loop LTI propagation on the GPU, the twin of
//! [`crate::sim::cpu::lti::propagate_naive`] (same model, same metrics, same input).
//!
//! Owns: the problem description ([`LtiProblem`]), the dispatch and chunk sizing
//! ([`LtiGpuSettings`]), packing systems into the kernel's lane-interleaved layout, and the
//! conversion of the device accumulators into [`LtiMetrics`]. Everything that touches wgpu
//! goes through [`GpuContext`].
//!
//! A run is: upload the system pool once if it fits (else each chunk uploads its own
//! systems); per chunk of lanes (sized by [`super::chunk`] to the device's limits), clear
//! its state and accumulators, run `ceil(K / steps_per_dispatch)` dispatches of `lti_step`
//! over the same buffers, read the accumulators back once. Results are bit-identical for any
//! chunking, residency and steps per dispatch (each lane's arithmetic is the same sequence;
//! the state and the compensated sums round-trip through storage exactly).

use std::time::Instant;

use bytemuck::Pod;
use rayon::prelude::*;

use super::GpuError;
use super::chunk::{self, ChunkLimits};
use super::context::{Binding, GpuBuffer, GpuContext, GpuKernel};
use super::layout::{LtiParams, LtiShape, StepWindow};
use super::shader::{Kernel, MAX_OUTPUTS, MAX_STATES, WORKGROUP_SIZE};
use crate::bench::lti_flops_per_sample_step;
use crate::sim::cpu::lti::{LtiFloat, LtiMetrics};
use crate::sim::{Precision, Progress};

/// A batch of LTI systems driven by one input signal, in the row-major per-system layout of
/// [`crate::sim::cpu::lti::propagate_naive`].
///
/// The matrices describe a *pool* of `P = a.len() / n²` distinct systems; the batch has
/// `systems` lanes, lane `i` running pool system `i mod P` (so a benchmark can run 10⁶ lanes
/// from a pool that fits the host; `systems == P` is the plain case).
#[derive(Debug, Clone, Copy)]
pub struct LtiProblem<'a> {
    /// States per system `n` (1..=128).
    pub states: usize,
    /// Outputs per system `p` (0..=8).
    pub outputs: usize,
    /// Lanes `S`.
    pub systems: usize,
    /// `A` of each pool system, `P·n·n`, row-major.
    pub a: &'a [f64],
    /// `b` of each pool system, `P·n`.
    pub b: &'a [f64],
    /// `C` of each pool system, `P·p·n`, row-major.
    pub c: &'a [f64],
    /// The input `w_k`, `k = 0..K`, shared by all lanes.
    pub w: &'a [f64],
}

impl LtiProblem<'_> {
    /// Distinct systems in the pool.
    pub fn pool(&self) -> usize {
        self.a.len() / (self.states * self.states).max(1)
    }

    fn check(&self) -> Result<(), GpuError> {
        let (n, p) = (self.states, self.outputs);
        if n == 0 || n > MAX_STATES {
            return Err(GpuError::Unsupported(format!(
                "lti_step: {n} states; the kernel takes 1..={MAX_STATES}"
            )));
        }
        if p > MAX_OUTPUTS {
            return Err(GpuError::Unsupported(format!(
                "lti_step: {p} outputs; the kernel takes at most {MAX_OUTPUTS}"
            )));
        }
        let pool = self.pool();
        let shapes_ok = self.a.len() == pool * n * n
            && self.b.len() == pool * n
            && self.c.len() == pool * p * n
            && (pool > 0 || self.systems == 0);
        if !shapes_ok {
            return Err(GpuError::Unsupported(format!(
                "lti_step: a, b, c hold {}, {}, {} values, not P·n², P·n, P·p·n for n = {n}, p = {p}",
                self.a.len(),
                self.b.len(),
                self.c.len()
            )));
        }
        Ok(())
    }
}

/// How a run is cut into dispatches and chunks.
#[derive(Debug, Clone, PartialEq)]
pub struct LtiGpuSettings {
    /// Arithmetic per dispatch over a whole chunk, flops (formula of
    /// [`lti_flops_per_sample_step`]); sets the steps per dispatch. Default 2e10: ≈ 0.5 ms
    /// on a datacenter GPU, ≈ 40 ms on a 0.5 TFLOP/s integrated one — far below any
    /// watchdog — and a few seconds on a software adapter.
    pub flops_per_dispatch: f64,
    /// Upper bound on steps per dispatch (≥ 1). Default 4096.
    pub max_steps_per_dispatch: usize,
    /// Budget for one chunk's device buffers (a resident pool included), bytes. The pool
    /// stays resident when it takes at most half of it. Default 1 GiB.
    pub max_chunk_bytes: u64,
    /// Cap on systems per chunk; `None` (default) leaves it to the device limits and budget.
    pub max_chunk_systems: Option<usize>,
}

impl Default for LtiGpuSettings {
    fn default() -> Self {
        LtiGpuSettings {
            flops_per_dispatch: 2e10,
            max_steps_per_dispatch: 4096,
            max_chunk_bytes: 1 << 30,
            max_chunk_systems: None,
        }
    }
}

/// What a GPU run produced and how it was cut.
#[derive(Debug, Clone, PartialEq)]
pub struct LtiGpuRun {
    /// Per-lane metrics, `S·p` each (same layout as the CPU's).
    pub metrics: LtiMetrics,
    /// Chunks the batch was split into.
    pub chunks: usize,
    /// Lanes per chunk (the last may have fewer).
    pub systems_per_chunk: usize,
    /// Whether the whole system pool stayed on the device for all chunks (else each chunk
    /// uploaded its own systems).
    pub pool_resident: bool,
    /// Steps each dispatch advanced (the last of a chunk may do fewer).
    pub steps_per_dispatch: usize,
    /// Dispatches over all chunks.
    pub dispatches: usize,
    /// Host packing and upload, seconds.
    pub upload_seconds: f64,
    /// The dispatch loops, from first submission to last completion, seconds.
    pub dispatch_seconds: f64,
    /// Readback and conversion, seconds.
    pub readback_seconds: f64,
}

/// The `lti_step` pipeline for one precision, built once and reused across runs.
#[derive(Debug)]
pub struct LtiKernel {
    precision: Precision,
    kernel: GpuKernel,
}

impl LtiKernel {
    /// Compiles `lti_step` for `precision` (f64 needs `SHADER_F64` on the device).
    pub fn new(ctx: &GpuContext, precision: Precision) -> Result<Self, GpuError> {
        Ok(LtiKernel { precision, kernel: Kernel::LtiStep.compile(ctx, precision)? })
    }

    /// The kernel's precision.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// Propagates every lane of `problem` from a zero state; `progress` counts sample-steps
    /// as dispatches complete. Any device failure is an `Err` (the caller may finish on the
    /// CPU; see [`GpuError::is_device_failure`]).
    pub fn propagate(
        &self,
        ctx: &GpuContext,
        problem: &LtiProblem<'_>,
        settings: &LtiGpuSettings,
        progress: &dyn Progress,
    ) -> Result<LtiGpuRun, GpuError> {
        match self.precision {
            Precision::F32 => run::<f32>(&self.kernel, ctx, problem, settings, progress),
            Precision::F64 => run::<f64>(&self.kernel, ctx, problem, settings, progress),
        }
    }
}

/// Loop iterations one `lti_step` invocation executes, counting every condition check as the
/// drivers with a loop limit do: `(per step, once per dispatch)`. Follows the loop structure
/// of `lti_step.wgsl` (matrix rows and columns, the copy, outputs and their rows; the load and
/// store loops and the step loop's exit).
fn loop_iterations(n: usize, p: usize) -> (u64, u64) {
    let (n1, p1) = (n as u64 + 1, p as u64 + 1);
    (1 + n1 * n1 + n1 * p1 + p1, 2 * (n1 + p1) + 1)
}

/// Steps per dispatch for a chunk of `lanes` lanes under `settings`, and within the driver's
/// loop-iteration limit (`loop_limit`, with a 10% margin) where it has one.
fn steps_per_dispatch(
    settings: &LtiGpuSettings,
    lanes: usize,
    (n, p, k): (usize, usize, usize),
    loop_limit: Option<u64>,
) -> usize {
    let per_step = lanes as f64 * lti_flops_per_sample_step(n, p);
    let steps = (settings.flops_per_dispatch / per_step).floor();
    let mut steps = if steps.is_finite() && steps >= 1.0 { steps as usize } else { 1 };
    if let Some(limit) = loop_limit {
        let (per_step, once) = loop_iterations(n, p);
        let budget = (limit - limit / 10).saturating_sub(once);
        steps = steps.min(usize::try_from(budget / per_step).unwrap_or(usize::MAX).max(1));
    }
    steps.min(settings.max_steps_per_dispatch.max(1)).min(k.max(1))
}

/// Lane-interleaves `elems` values per system for the lanes `range` (`out[e·len + l]` =
/// element `e` of lane `range.start + l`), rounding to `T`.
fn interleave<T: LtiFloat>(
    src: &[f64],
    elems: usize,
    pool: usize,
    range: std::ops::Range<usize>,
) -> Vec<T> {
    let len = range.len();
    let mut out = vec![T::ZERO; elems * len];
    if len == 0 {
        return out;
    }
    out.par_chunks_mut(len).enumerate().for_each(|(e, row)| {
        for (l, v) in row.iter_mut().enumerate() {
            let sys = (range.start + l) % pool;
            *v = T::from_f64(src[sys * elems + e]);
        }
    });
    out
}

/// The device buffers of one run, sized for its largest chunk.
struct LtiBuffers {
    params: GpuBuffer,
    a: GpuBuffer,
    b: GpuBuffer,
    c: GpuBuffer,
    state: GpuBuffer,
    acc: GpuBuffer,
}

fn run<T: LtiFloat + Pod>(
    kernel: &GpuKernel,
    ctx: &GpuContext,
    problem: &LtiProblem<'_>,
    settings: &LtiGpuSettings,
    progress: &dyn Progress,
) -> Result<LtiGpuRun, GpuError> {
    problem.check()?;
    let (n, p, total, k) = (problem.states, problem.outputs, problem.systems, problem.w.len());
    let pool = problem.pool();
    let mut run = LtiGpuRun {
        metrics: LtiMetrics { peak_abs: vec![0.0; total * p], rms: vec![0.0; total * p] },
        chunks: 0,
        systems_per_chunk: 0,
        pool_resident: false,
        steps_per_dispatch: 0,
        dispatches: 0,
        upload_seconds: 0.0,
        dispatch_seconds: 0.0,
        readback_seconds: 0.0,
    };
    if total == 0 {
        return Ok(run);
    }
    let size = std::mem::size_of::<T>() as u64;
    let (nu, pu) = (n as u64, p as u64);
    let matrices = [("a", nu * nu * size), ("b", nu * size), ("c", pu * nu * size)];
    let lane_state = [("state", nu * size), ("acc", 3 * pu * size)];
    let limits = ctx.limits();
    let loop_limit = ctx.loop_iteration_limit();
    let binding = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
    if k as u64 * size > binding {
        return Err(GpuError::Unsupported(format!(
            "lti_step: {k} input samples need {} bytes, over the device's {binding}-byte binding limit",
            k as u64 * size
        )));
    }
    // The pool stays resident (uploaded once, shared by all chunks) when it fits every
    // binding and half the chunk budget; otherwise each chunk packs its own systems.
    let pool_bytes: u64 = matrices.iter().map(|(_, b)| b * pool as u64).sum();
    let resident = matrices.iter().all(|(_, b)| b * pool as u64 <= binding)
        && pool_bytes <= settings.max_chunk_bytes / 2;
    let chunk_limits = ChunkLimits::for_device(
        &limits,
        if resident { settings.max_chunk_bytes - pool_bytes } else { settings.max_chunk_bytes },
        settings.max_chunk_systems,
    );
    let per_lane: Vec<(&str, u64)> = if resident {
        lane_state.to_vec()
    } else {
        matrices.iter().chain(&lane_state).copied().collect()
    };
    let per_chunk = chunk::lanes_per_chunk(&per_lane, &chunk_limits)?.min(total);
    run.systems_per_chunk = per_chunk;
    run.pool_resident = resident;
    run.steps_per_dispatch = steps_per_dispatch(settings, per_chunk, (n, p, k), loop_limit);

    let t = Instant::now();
    let matrix_lanes = if resident { pool } else { per_chunk } as u64;
    let zeroed = |name: &str, kind: Binding, bytes: u64| {
        ctx.buffer_zeroed(&format!("lti_step {name}"), kind, bytes)
    };
    let lanes = per_chunk as u64;
    let bufs = LtiBuffers {
        params: ctx.buffer_from("lti_step params", Binding::Uniform, &[LtiParams::default()])?,
        a: zeroed("a", Binding::ReadOnlyStorage, matrix_lanes * matrices[0].1)?,
        b: zeroed("b", Binding::ReadOnlyStorage, matrix_lanes * matrices[1].1)?,
        c: zeroed("c", Binding::ReadOnlyStorage, matrix_lanes * matrices[2].1)?,
        state: zeroed("state", Binding::Storage, lanes * lane_state[0].1)?,
        acc: zeroed("acc", Binding::Storage, lanes * lane_state[1].1)?,
    };
    let upload = |range: std::ops::Range<usize>| -> Result<(), GpuError> {
        ctx.write(&bufs.a, 0, &interleave::<T>(problem.a, n * n, pool, range.clone()))?;
        ctx.write(&bufs.b, 0, &interleave::<T>(problem.b, n, pool, range.clone()))?;
        ctx.write(&bufs.c, 0, &interleave::<T>(problem.c, p * n, pool, range))
    };
    if resident {
        upload(0..pool)?;
    }
    let w: Vec<T> = problem.w.iter().map(|&v| T::from_f64(v)).collect();
    let w_buf = ctx.buffer_from("lti_step w", Binding::ReadOnlyStorage, &w)?;
    let bindings = ctx
        .bind(kernel, &[&bufs.params, &bufs.a, &bufs.b, &bufs.c, &w_buf, &bufs.state, &bufs.acc])?;
    run.upload_seconds += t.elapsed().as_secs_f64();

    for range in chunk::chunks(total, per_chunk) {
        let len = range.len();
        let t = Instant::now();
        if !resident {
            upload(range.clone())?;
        }
        ctx.clear(&bufs.state)?;
        ctx.clear(&bufs.acc)?;
        run.upload_seconds += t.elapsed().as_secs_f64();

        let steps = steps_per_dispatch(settings, len, (n, p, k), loop_limit);
        let passes = k.div_ceil(steps);
        let (pool_size, pool_offset) = if resident { (pool, range.start % pool) } else { (len, 0) };
        let shape = LtiShape {
            systems: len as u32,
            states: n as u32,
            outputs: p as u32,
            pool_size: pool_size as u32,
            pool_offset: pool_offset as u32,
            ..LtiShape::default()
        };
        let window = |i: usize| {
            let begin = i * steps;
            StepWindow {
                step_begin: begin as u32,
                step_count: steps.min(k - begin) as u32,
                total_steps: k as u32,
                _pad: 0,
            }
        };
        let t = Instant::now();
        ctx.dispatch_passes(
            kernel,
            &bindings,
            (len as u32).div_ceil(WORKGROUP_SIZE),
            passes,
            |i| ctx.write(&bufs.params, 0, &[LtiParams { shape, window: window(i) }]),
            |i| progress.inc(len as u64 * u64::from(window(i).step_count)),
        )?;
        run.dispatch_seconds += t.elapsed().as_secs_f64();
        run.dispatches += passes;
        run.chunks += 1;

        let t = Instant::now();
        let acc: Vec<T> = ctx.read_back(&bufs.acc, 3 * p * len)?;
        for (l, lane) in range.enumerate() {
            for j in 0..p {
                let peak = acc[j * len + l].to_f64();
                let sum = acc[(p + j) * len + l].to_f64() - acc[(2 * p + j) * len + l].to_f64();
                run.metrics.peak_abs[lane * p + j] = peak;
                run.metrics.rms[lane * p + j] =
                    if k == 0 { 0.0 } else { (sum.max(0.0) / k as f64).sqrt() };
            }
        }
        run.readback_seconds += t.elapsed().as_secs_f64();
    }
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_per_dispatch_follows_the_work_budget() {
        let s = LtiGpuSettings { flops_per_dispatch: 1e6, ..LtiGpuSettings::default() };
        // n = 4, p = 3: 2·16 + 8 + 24 + 12 = 76 flops per sample-step; 100 lanes → 7600.
        assert_eq!(steps_per_dispatch(&s, 100, (4, 3, 10_000), None), 131);
        assert_eq!(steps_per_dispatch(&s, 100, (4, 3, 50), None), 50, "never more than K");
        assert_eq!(steps_per_dispatch(&s, 1 << 30, (4, 3, 50), None), 1, "at least one step");
        let capped = LtiGpuSettings { max_steps_per_dispatch: 7, ..s };
        assert_eq!(steps_per_dispatch(&capped, 1, (4, 3, 10_000), None), 7);
    }

    #[test]
    fn loop_limit_bounds_the_steps_per_dispatch() {
        // Measured on llvmpipe (context.rs, loop_iteration_limit): n = 38, p = 3 is exact for
        // 38 steps in one dispatch and cut short from 39; the count must put the edge there.
        let (per_step, once) = loop_iterations(38, 3);
        assert!(once + 38 * per_step <= 65_535 && once + 39 * per_step > 65_535);
        let s = LtiGpuSettings::default();
        // 90% of the limit: 35 steps at n = 38, 3 at n = 128 (never 0).
        assert_eq!(steps_per_dispatch(&s, 1, (38, 3, 1000), Some(65_535)), 35);
        assert_eq!(steps_per_dispatch(&s, 1, (128, 3, 1000), Some(65_535)), 3);
        assert_eq!(steps_per_dispatch(&s, 1, (38, 3, 1000), None), 1000);
    }

    #[test]
    fn interleave_puts_lanes_side_by_side_and_wraps_the_pool() {
        // Pool of 2 systems with 3 elements each; lanes 1..4 are systems 1, 0, 1.
        let src = [10.0, 11.0, 12.0, 20.0, 21.0, 22.0];
        let v: Vec<f64> = interleave(&src, 3, 2, 1..4);
        assert_eq!(v, vec![20.0, 10.0, 20.0, 21.0, 11.0, 21.0, 22.0, 12.0, 22.0]);
    }

    #[test]
    fn problem_limits_are_named() {
        let w = [0.0; 3];
        let a = vec![0.0; 129 * 129];
        let big = LtiProblem { states: 129, outputs: 0, systems: 1, a: &a, b: &[], c: &[], w: &w };
        assert!(matches!(big.check(), Err(GpuError::Unsupported(m)) if m.contains("1..=128")));
        let bad = LtiProblem {
            states: 2,
            outputs: 1,
            systems: 1,
            a: &[0.0; 4],
            b: &[0.0; 2],
            c: &[],
            w: &w,
        };
        assert!(bad.check().is_err());
    }
}
