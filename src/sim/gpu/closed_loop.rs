//! Host of `shaders/closed_loop.wgsl`: the closed loop of an `Affine` or `Zero` law on the
//! GPU, the twin of `run_lanes` in [`crate::sim::cpu::batched`] (one invocation per lane).
//!
//! Owns: the buffer layout of one chunk of lanes ([`ChunkLayout`], mirrored in the shader's
//! `ClosedLoopParams`), packing the lanes' [`LoopData`] and [`Scenario`]s into it (a pool of
//! distinct loops, so the lanes of one plant variant share a record; per-lane initial state;
//! the scenario pool of gust samples and reference steps), chunking to the device limits
//! ([`super::chunk`]), the bounded dispatch windows, and turning the one readback of per-lane
//! totals into [`LaneTotals`] — whose [`LaneTotals::outcome`] is the one finalisation every
//! batched kernel shares. Everything that touches wgpu goes through [`GpuContext`].
//!
//! Host-side precomputation, each exactly as the CPU kernel computes it: the 1-cos gust of
//! every step where it is non-zero (`at_time` in f64, then rounded: WGSL has no f64 `cos`), the
//! step index at which each reference step applies (`t + 1e-12 >= time_s` with `t = k · dt`),
//! the turbulence filter's stationary start (k = 0), the limit tolerances, rate steps, output
//! references and the problem scale. The device draws the turbulence noise of steps k ≥ 1 and
//! the sensor noise itself (Philox-4x32-10 and the normal transform of `normal_<real>.wgsl`).

use std::collections::HashMap;

use bytemuck::Pod;

use super::GpuError;
use super::chunk::{self, ChunkLimits};
use super::context::{Binding, GpuContext, GpuKernel};
use super::layout::{ClosedLoopParams, StepWindow};
use super::shader::{Kernel, MAX_STATES, WORKGROUP_SIZE};
use crate::sim::cpu::batched::Real;
use crate::sim::cpu::closed_loop::{dot_from, limit_tolerances};
use crate::sim::loop_data::{LoopData, LoopLaw};
use crate::sim::outcome::{LaneTotals, MetricTotals};
use crate::sim::plan::{GustInput, Plan, Scenario};
use crate::sim::verdict::{Reason, Segments, Track};
use crate::sim::{Precision, SampleOutcome};

/// "No channel / no signal / never" in the kernel's integer slots.
const NONE: u32 = u32::MAX;
/// Plan constants ahead of the metric limits in `reals` (`R_METRIC_LIMITS` in the shader).
const PLAN_REALS: usize = 9;
/// Real slots per metric and per track, integer slots per metric and per track (the
/// shader's `M_REALS`, `T_REALS`, `M_WORDS`, `T_WORDS`).
const M_REALS: usize = 9;
const T_REALS: usize = 8;
const M_WORDS: usize = 4;
const T_WORDS: usize = 2;

/// How a run is cut into chunks and dispatches.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopSettings {
    /// Lane-steps per dispatch over a whole chunk (sets the steps per dispatch). Default
    /// 2^22: 64 steps of a 65 536-lane chunk, well under a millisecond-to-second dispatch on
    /// any adapter at the state sizes of the shipped studies.
    pub lane_steps_per_dispatch: u64,
    /// Upper bound on steps per dispatch (≥ 1). Default 4096.
    pub max_steps_per_dispatch: usize,
    /// Budget for one chunk's device buffers, bytes. Default 1 GiB.
    pub max_chunk_bytes: u64,
    /// Cap on lanes per chunk; `None` (default) leaves it to the device limits and budget.
    pub max_chunk_lanes: Option<usize>,
}

impl Default for ClosedLoopSettings {
    fn default() -> Self {
        ClosedLoopSettings {
            lane_steps_per_dispatch: 1 << 22,
            max_steps_per_dispatch: 4096,
            max_chunk_bytes: 1 << 30,
            max_chunk_lanes: None,
        }
    }
}

/// The element type of a closed-loop kernel: f32 or f64 as [`Real`] and [`Pod`].
pub trait GpuReal: Real + Pod {
    /// The largest finite value (the shader's finiteness test is |v| ≤ this).
    const MAX_FINITE: f64;
}

impl GpuReal for f32 {
    const MAX_FINITE: f64 = f32::MAX as f64;
}

impl GpuReal for f64 {
    const MAX_FINITE: f64 = f64::MAX;
}

/// The `closed_loop` pipeline for one precision, built once and reused.
#[derive(Debug)]
pub struct ClosedLoopKernel {
    precision: Precision,
    kernel: GpuKernel,
}

/// Slot allocator: hands out consecutive ranges.
#[derive(Default)]
struct Slots(u32);

impl Slots {
    fn take(&mut self, n: usize) -> u32 {
        let at = self.0;
        self.0 += n as u32;
        at
    }
}

/// The dimensions shared by the lanes of one chunk and where everything lives.
#[derive(Debug, Clone)]
pub struct ChunkLayout {
    /// The uniform (without lanes and window).
    pub params: ClosedLoopParams,
    /// Real state slots per lane.
    pub state_slots: usize,
    /// Integer state slots per lane.
    pub istate_slots: usize,
    /// Leading real slots that hold the totals (read back).
    pub state_totals: usize,
    /// Leading integer slots that hold the totals (read back).
    pub istate_totals: usize,
}

impl ChunkLayout {
    /// The layout for loops shaped like `ld` under `plan`.
    pub fn new(plan: &Plan, ld: &LoopData) -> Result<Self, GpuError> {
        let (nx, nu, nw, ny, na) = (ld.nx, ld.nu, ld.nw, ld.ny, ld.na);
        if nx > MAX_STATES {
            return Err(GpuError::Unsupported(format!(
                "closed_loop: {nx} states exceed the kernel limit of {MAX_STATES}"
            )));
        }
        let nm = ld.kalman.as_ref().map_or(0, |k| k.measured.len());
        let nmet = plan.metrics.len();
        let ntrack = nx + na;
        let set = &plan.settings;
        let steps = u32::try_from(set.steps)
            .map_err(|_| GpuError::Unsupported(format!("closed_loop: {} steps", set.steps)))?;
        let seg = Segments::new(set.steps, set.verdict.settle_window);
        let mut p = ClosedLoopParams {
            nx: nx as u32,
            nu: nu as u32,
            nw: nw as u32,
            ny: ny as u32,
            na: na as u32,
            nm: nm as u32,
            nmet: nmet as u32,
            period: ld.period_steps.max(1) as u32,
            delay: ld.delay_steps as u32,
            mixer: u32::from(ld.mixer),
            zero_law: u32::from(matches!(ld.law, LoopLaw::Zero)),
            kalman: u32::from(ld.kalman.is_some()),
            n_refin: ld.reference_inputs.len() as u32,
            seg_s2: seg.s2 as u32,
            seg_s3: seg.s3 as u32,
            ..ClosedLoopParams::default()
        };
        p.window.total_steps = steps;
        // The loop record, in the order `pack_loop` writes it.
        let lens = loop_lens(ld);
        let mut r = Slots::default();
        let offs: Vec<u32> = lens.iter().map(|&n| r.take(n)).collect();
        [
            p.o_mx, p.o_my, p.o_k, p.o_k0, p.o_kex, p.o_key, p.o_kel, p.o_alloc, p.o_atrim,
            p.o_dlo, p.o_dhi, p.o_lo, p.o_hi, p.o_back, p.o_trim, p.o_rstep, p.o_rfin, p.o_ltol,
        ] = offs.try_into().map_err(|_| GpuError::Unsupported("loop record".into()))?;
        p.loop_stride = r.0.max(1);
        // `reals`: the plan constants and metric limits, then the loop pool.
        p.r_loops = (PLAN_REALS + 2 * nmet) as u32;
        // Words: metrics, measured outputs, reference channels.
        let mut w = Slots::default();
        p.w_metrics = w.take(2 * nmet);
        p.w_measured = w.take(nm);
        p.w_refin = w.take(2 * ld.reference_inputs.len());
        // Real state: totals first.
        let mut s = Slots::default();
        p.s_macc = s.take(M_REALS * nmet);
        p.s_track = s.take(T_REALS * ntrack);
        // The references the totals are finalised against (written by the host).
        p.s_mref = s.take(nmet);
        p.s_tref = s.take(ntrack);
        let state_totals = s.0 as usize;
        p.s_x = s.take(nx);
        p.s_xn = s.take(nx);
        p.s_xe = s.take(nx);
        p.s_xref = s.take(nx);
        p.s_w = s.take(nw);
        p.s_uhold = s.take(nu);
        p.s_unew = s.take(ld.layout.moves() * nu);
        p.s_acmd = s.take(na);
        p.s_a = s.take(na);
        p.s_adev = s.take(na);
        p.s_uapp = s.take(nu);
        p.s_fifo = s.take(ld.delay_steps * nu);
        p.s_uplant = s.take(nu);
        p.s_y = s.take(ny);
        p.s_pred = s.take(nm);
        p.s_innov = s.take(nm);
        p.s_v = s.take(nx);
        p.s_ext = s.take(5);
        p.s_turb = s.take(2);
        p.s_sigma = s.take(1);
        p.s_scale = s.take(1);
        p.s_tcoef = s.take(10);
        p.s_nstd = s.take(ny);
        // Integer state: totals first.
        let mut i = Slots::default();
        p.i_alive = i.take(1);
        p.i_reason = i.take(1);
        p.i_stop_k = i.take(1);
        p.i_stop_sig = i.take(1);
        p.i_limited = i.take(1);
        p.i_count = i.take(1);
        p.i_sat = i.take(na);
        p.i_anysat = i.take(1);
        p.i_atlim = i.take(na);
        p.i_anyat = i.take(1);
        p.i_macc = i.take(M_WORDS * nmet);
        p.i_track = i.take(T_WORDS * ntrack);
        let istate_totals = i.0 as usize;
        p.i_loop = i.take(1);
        p.i_refnext = i.take(1);
        p.i_refcount = i.take(1);
        p.i_refw = i.take(1);
        p.i_refr = i.take(1);
        p.i_gust = i.take(1);
        p.i_gbegin = i.take(1);
        p.i_glen = i.take(1);
        p.i_groff = i.take(1);
        p.i_tch = i.take(1);
        p.i_seed_lo = i.take(1);
        p.i_seed_hi = i.take(1);
        p.i_stream_lo = i.take(1);
        p.i_stream_hi = i.take(1);
        p.i_scale_until = i.take(1);
        p.i_noise = i.take(1);
        p.i_nseed_lo = i.take(1);
        p.i_nseed_hi = i.take(1);
        p.i_nstream_lo = i.take(1);
        p.i_nstream_hi = i.take(1);
        p.i_nlead = i.take(nw);
        // Gust preview and delay compensation.
        let lay = ld.layout;
        p.n_prev = lay.preview as u32;
        p.du = lay.committed as u32;
        p.moves = lay.moves() as u32;
        p.prev_hold = u32::from(ld.preview_hold);
        p.s_prev = s.take(lay.preview * nw);
        p.s_comm = s.take(lay.committed * nu);
        p.s_uest = s.take(nu);
        Ok(ChunkLayout {
            params: p,
            state_slots: s.0 as usize,
            istate_slots: i.0 as usize,
            state_totals,
            istate_totals,
        })
    }

    /// Loop iterations one step of one invocation executes, counting every loop's exit check
    /// as llvmpipe's shared loop counter does (an upper bound: every branch taken, every
    /// reference step due at once), for `max_refs` reference steps per scenario.
    pub fn loop_iterations_per_step(&self, max_refs: usize) -> u64 {
        let p = &self.params;
        let (nx, nu, nw, ny, na, nm) =
            (p.nx as u64, p.nu as u64, p.nw as u64, p.ny as u64, p.na as u64, p.nm as u64);
        let nz = nx + nu + nw;
        let dot = |n: u64| n + 4;
        let rows = |r: u64, n: u64| (r + 1) + r * dot(n);
        let turbulence = 11 + 2 * 13;
        // Sensor noise: per measured output one Philox block and up to two normals.
        let noise = nm * (11 + 2 * 13);
        1 + (max_refs as u64 + 1)
            + (nw + 1)
            + (u64::from(p.n_refin) + 1)
            + turbulence
            + noise
            + 2 * (nx + 1)
            + u64::from(p.n_prev) * (nw + 1)
            + 1
            + rows(
                u64::from(p.moves) * nu,
                2 * nx + nw + nu + u64::from(p.n_prev) * nw + u64::from(p.du) * nu + 4,
            )
            + (nu + 1)
            + 3 * (nu + 1)
            + u64::from(p.du) * nu
            + rows(na, nu)
            + (na + 1)
            + (na + 1)
            + rows(nu, na)
            + (nu + 1)
            + rows(ny, nz)
            + rows(nm, nz)
            + rows(nx, nz)
            + rows(nx, nm)
            + (na + 1)
            + (u64::from(p.nmet) + 1)
            + (nx + na + 1)
            + rows(nx, nz)
            + (nx + 1)
            + 8
    }
}

/// Lengths of the blocks of a loop record, in record order.
fn loop_lens(ld: &LoopData) -> [usize; 18] {
    let (k, k0) = match &ld.law {
        LoopLaw::Affine { k, k0 } => (k.len(), k0.len()),
        _ => (0, 0),
    };
    let (kex, key, kel) =
        ld.kalman.as_ref().map_or((0, 0, 0), |k| (k.m_x.len(), k.m_y.len(), k.l.len()));
    let na = ld.na;
    [
        ld.m_x.len(),
        ld.m_y.len(),
        k,
        k0,
        kex,
        key,
        kel,
        ld.alloc.len(),
        ld.alloc_trim.len(),
        ld.design_lower.len(),
        ld.design_upper.len(),
        ld.lower.len(),
        ld.upper.len(),
        ld.back.len(),
        ld.trim.len(),
        na,
        na,
        na,
    ]
}

/// Appends `ld`'s record (the order of [`loop_lens`]) to `out`, rounded to `T`.
fn pack_loop<T: GpuReal>(plan: &Plan, ld: &LoopData, out: &mut Vec<T>) {
    let dt = plan.settings.dt_s;
    let empty: &[f64] = &[];
    let (k, k0) = match &ld.law {
        LoopLaw::Affine { k, k0 } => (&k[..], &k0[..]),
        _ => (empty, empty),
    };
    let (kex, key, kel) =
        ld.kalman.as_ref().map_or((empty, empty, empty), |k| (&k.m_x[..], &k.m_y[..], &k.l[..]));
    for block in [
        &ld.m_x[..],
        &ld.m_y[..],
        k,
        k0,
        kex,
        key,
        kel,
        &ld.alloc[..],
        &ld.alloc_trim[..],
        &ld.design_lower[..],
        &ld.design_upper[..],
        &ld.lower[..],
        &ld.upper[..],
        &ld.back[..],
        &ld.trim[..],
    ] {
        out.extend(block.iter().map(|&v| T::of(v)));
    }
    // Rate step and limit tolerance in f64 as the CPU kernel forms them, then rounded.
    out.extend(ld.rate_per_s.iter().map(|&r| T::of(r * dt)));
    out.extend(ld.rate_per_s.iter().map(|&r| T::of(if (r * dt).is_finite() { 1.0 } else { 0.0 })));
    let tols = limit_tolerances(&ld.lower, &ld.upper, plan.settings.limit_tolerance);
    out.extend(tols.iter().map(|&v| T::of(v)));
}

/// The first step k with `k · dt + 1e-12 >= time_s` (the CPU's test), or `u32::MAX` when no
/// step of the run reaches it.
pub fn reference_step_index(time_s: f64, dt: f64, steps: usize) -> u32 {
    let due = |k: usize| k as f64 * dt + 1e-12 >= time_s;
    if due(0) {
        return 0;
    }
    if !time_s.is_finite() || time_s / dt > steps as f64 + 2.0 {
        return NONE;
    }
    // Start a little below the estimate and walk up: the test itself decides.
    let mut k = ((time_s / dt).floor() as usize).saturating_sub(2);
    while k > 0 && due(k) {
        k -= 1;
    }
    while !due(k) {
        k += 1;
        if k > steps + 2 {
            return NONE;
        }
    }
    u32::try_from(k).unwrap_or(NONE)
}

/// The steps where `scenario`'s gust can be non-zero on a loop of `ld`'s variant
/// ([`Scenario::gust_steps`]): (first step, per step the gust on each of the `ld.nw`
/// channels, summed station by station from 0.0 in f64 as the CPU kernels do).
pub fn gust_samples(
    scenario: &Scenario,
    ld: &LoopData,
    dt: f64,
    steps: usize,
) -> Option<(usize, Vec<f64>)> {
    let g = scenario.gust.as_ref()?;
    let range = scenario.gust_steps(&ld.field, dt, steps)?;
    let stations = g.stations(&ld.field);
    let first = range.start;
    let mut w = vec![0.0f64; ld.nw];
    let mut v = Vec::with_capacity(range.len() * ld.nw);
    for k in range {
        w.fill(0.0);
        g.add_at(&stations, k as f64 * dt, &mut w);
        v.extend_from_slice(&w);
    }
    Some((first, v))
}

impl ClosedLoopKernel {
    /// Compiles `closed_loop` for `precision` (f64 needs `SHADER_F64`).
    pub fn new(ctx: &GpuContext, precision: Precision) -> Result<Self, GpuError> {
        Ok(ClosedLoopKernel { precision, kernel: Kernel::ClosedLoop.compile(ctx, precision)? })
    }

    /// The kernel's precision.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// Runs lanes `loops[i]` under `scenarios[i]` for the whole window of `plan`; one outcome
    /// per lane, in order. `progress(done)` is called as dispatch windows complete with the
    /// fraction of this call's work done (0..=1). Any device failure is an `Err`.
    pub fn run(
        &self,
        ctx: &GpuContext,
        plan: &Plan,
        loops: &[&LoopData],
        scenarios: &[&Scenario],
        settings: &ClosedLoopSettings,
        progress: &mut dyn FnMut(f64),
    ) -> Result<Vec<SampleOutcome>, GpuError> {
        match self.precision {
            Precision::F32 => {
                run::<f32>(&self.kernel, ctx, plan, loops, scenarios, settings, progress)
            }
            Precision::F64 => {
                run::<f64>(&self.kernel, ctx, plan, loops, scenarios, settings, progress)
            }
        }
    }
}

/// The packed inputs of one chunk.
struct Packed<T> {
    words: Vec<u32>,
    reals: Vec<T>,
    state: Vec<T>,
    istate: Vec<u32>,
    max_refs: usize,
}

/// State slot of metric signal `signal` (outputs, applied inputs, commands, actuators,
/// commanded actuators, extremes, limit excess).
fn signal_slot(plan: &Plan, p: &ClosedLoopParams, signal: usize) -> Result<u32, GpuError> {
    let sig = &plan.signals;
    let (io, co, ao) = (sig.input_offset(), sig.cmd_offset(), sig.actuator_offset());
    let (nu, na) = (p.nu as usize, p.na as usize);
    let s = signal;
    let slot = if s < sig.outputs {
        p.s_y as usize + s
    } else if (io..io + nu).contains(&s) {
        p.s_uplant as usize + s - io
    } else if (co..co + nu).contains(&s) {
        p.s_uhold as usize + s - co
    } else if s == sig.excess_index() {
        p.s_ext as usize + 4
    } else if sig.actuators > 0 && (ao..ao + na).contains(&s) {
        p.s_a as usize + s - ao
    } else if sig.actuators > 0 && (ao + na..ao + 2 * na).contains(&s) {
        p.s_acmd as usize + s - ao - na
    } else if sig.actuators > 0 && (sig.extremes_offset()..sig.extremes_offset() + 4).contains(&s) {
        p.s_ext as usize + s - sig.extremes_offset()
    } else {
        return Err(GpuError::Unsupported(format!("closed_loop: signal {s} has no slot")));
    };
    Ok(slot as u32)
}

/// Packs the chunk's lanes under `layout`.
fn pack<T: GpuReal>(
    plan: &Plan,
    layout: &ChunkLayout,
    loops: &[&LoopData],
    scenarios: &[&Scenario],
) -> Result<Packed<T>, GpuError> {
    let p = &layout.params;
    let lanes = loops.len();
    let ld0 = loops[0];
    let set = &plan.settings;
    let vs = &set.verdict;
    let (nx, na) = (ld0.nx, ld0.na);
    let dt = set.dt_s;
    let steps = set.steps;
    // Plan words and reals.
    let mut words: Vec<u32> = Vec::new();
    for m in &plan.metrics {
        words.push(signal_slot(plan, p, m.signal)?);
        words.push(u32::from(m.limits.is_some()));
    }
    if let Some(k) = &ld0.kalman {
        words.extend(k.measured.iter().map(|&i| i as u32));
    }
    for &(s, c) in &ld0.reference_inputs {
        words.extend([s as u32, c as u32]);
    }
    let mut reals: Vec<T> = [
        vs.divergence_bound,
        vs.divergence_factor,
        f64::MIN_POSITIVE,
        T::MAX_FINITE,
        0.02,
        1e-12,
        1.0,
        0.5,
        0.25,
    ]
    .iter()
    .map(|&v| T::of(v))
    .collect();
    debug_assert_eq!(reals.len(), PLAN_REALS);
    for m in &plan.metrics {
        let (lo, hi) = m.limits.unwrap_or((0.0, 0.0));
        reals.extend([T::of(lo), T::of(hi)]);
    }
    // The loop pool.
    let shape = loop_lens(ld0);
    let mut loop_index: HashMap<*const LoopData, u32> = HashMap::new();
    let r_loops = reals.len();
    debug_assert_eq!(r_loops, p.r_loops as usize);
    let mut lane_loop = Vec::with_capacity(lanes);
    for &ld in loops {
        let same_shape = loop_lens(ld) == shape
            && ld.period_steps == ld0.period_steps
            && ld.mixer == ld0.mixer
            && ld.reference_inputs == ld0.reference_inputs
            && ld.kalman.as_ref().map(|k| &k.measured) == ld0.kalman.as_ref().map(|k| &k.measured)
            && matches!(ld.law, LoopLaw::Zero) == matches!(ld0.law, LoopLaw::Zero);
        if !same_shape {
            return Err(GpuError::Unsupported(
                "closed_loop: the lanes of one chunk must share dimensions, period and wiring"
                    .into(),
            ));
        }
        let next = loop_index.len() as u32;
        let idx = *loop_index.entry(std::ptr::from_ref(ld)).or_insert_with(|| {
            pack_loop(plan, ld, &mut reals);
            next
        });
        lane_loop.push(idx);
    }
    debug_assert_eq!(reals.len() - r_loops, loop_index.len() * p.loop_stride as usize);
    // Per-lane state, slot-major and lane-interleaved.
    let ss = layout.state_slots;
    let is = layout.istate_slots;
    let mut state = vec![T::ZERO; ss * lanes];
    let mut istate = vec![0u32; is * lanes];
    let (inf, ninf) = (T::of(f64::INFINITY), T::of(f64::NEG_INFINITY));
    // Keyed by scenario and, for a gust whose timing depends on the variant (its airspeed or
    // stations), by loop.
    let mut scen_pool: HashMap<(*const Scenario, *const LoopData), [u32; 7]> = HashMap::new();
    let mut max_refs = 0;
    let window_s = vs.settle_window * steps as f64 * dt;
    for (l, (&ld, &sc)) in loops.iter().zip(scenarios).enumerate() {
        let mut put = |slot: u32, v: T| state[slot as usize * lanes + l] = v;
        for m in 0..plan.metrics.len() {
            let b = p.s_macc + (M_REALS * m) as u32;
            put(b + 2, ninf);
            put(b + 3, inf);
            put(b + 5, ninf);
            put(b + 6, inf);
        }
        for t in 0..nx + na {
            let b = p.s_track + (T_REALS * t) as u32;
            put(b, inf);
            put(b + 1, ninf);
            put(b + 2, inf);
            put(b + 3, ninf);
            put(b + 4, inf);
            put(b + 5, ninf);
        }
        for i in 0..nx {
            put(p.s_x + i as u32, T::of(sc.x0[i]));
            put(p.s_xe + i as u32, T::of(sc.x0[i]));
        }
        for j in 0..na {
            put(p.s_a + j as u32, T::of(ld.trim[j]));
        }
        let sigma = sc
            .x0
            .iter()
            .chain(sc.reference.iter().map(|st| &st.value))
            .fold(0.0f64, |m, v| m.max(v.abs()));
        put(p.s_sigma, T::of(sigma));
        put(p.s_scale, inf);
        let final_ref: Vec<f64> = sc.final_reference(nx).iter().copied().collect();
        let nz = ld.nx + ld.nu + ld.nw;
        for (m, spec) in plan.metrics.iter().enumerate() {
            let r = if plan.signals.is_output(spec.signal) {
                let i = spec.signal;
                T::of(dot_from(0.0, &ld.m_y[i * nz..i * nz + nx], &final_ref))
            } else {
                T::ZERO
            };
            put(p.s_mref + m as u32, r);
        }
        // Track references: the final state reference, then the actuator trims.
        for (t, &r) in final_ref[..nx].iter().chain(&ld.alloc_trim[..na]).enumerate() {
            put(p.s_tref + t as u32, T::of(r));
        }
        if let Some(tb) = &sc.turbulence {
            let f = &tb.filter;
            let coef = [
                f.phi[0][0],
                f.phi[0][1],
                f.phi[1][0],
                f.phi[1][1],
                f.gamma_chol[0][0],
                f.gamma_chol[0][1],
                f.gamma_chol[1][0],
                f.gamma_chol[1][1],
                f.c[0],
                f.c[1],
            ];
            for (i, c) in coef.iter().enumerate() {
                put(p.s_tcoef + i as u32, T::of(*c));
            }
            let st = f.stationary_state(tb.eta(0));
            put(p.s_turb, T::of(st[0]));
            put(p.s_turb + 1, T::of(st[1]));
        }
        if let Some(n) = &sc.sensor_noise {
            for (i, &sd) in n.std.iter().enumerate() {
                put(p.s_nstd + i as u32, T::of(sd));
            }
        }
        // Scenario pool: reference steps and gust samples, once per distinct scenario.
        let per_loop = sc.gust.as_ref().is_some_and(GustInput::depends_on_variant);
        let pool_loop = if per_loop { std::ptr::from_ref(ld) } else { std::ptr::null() };
        let sp = *scen_pool.entry((std::ptr::from_ref(sc), pool_loop)).or_insert_with(|| {
            let refw = words.len() as u32;
            let refr = reals.len() as u32;
            for st in &sc.reference {
                words.extend([reference_step_index(st.time_s, dt, steps), st.state as u32]);
                reals.push(T::of(st.value));
            }
            // A preview reads the gust up to its reach beyond the run's last step.
            let reach = (ld.layout.preview + 1) * ld.period_steps * ld.layout.moves();
            let (gust, gbegin, glen, groff) = match gust_samples(sc, ld, dt, steps + reach) {
                Some((first, v)) => {
                    let off = reals.len() as u32;
                    reals.extend(v.iter().map(|&x| T::of(x)));
                    (0, first as u32, (v.len() / ld.nw.max(1)) as u32, off)
                }
                None => (NONE, 0, 0, 0),
            };
            [sc.reference.len() as u32, refw, refr, gust, gbegin, glen, groff]
        });
        max_refs = max_refs.max(sc.reference.len());
        let scale_until = (((sc.excitation_end_s(&ld.field) + window_s) / dt).ceil() as usize)
            .min(steps.saturating_sub(1));
        let (tch, seed, stream) =
            sc.turbulence.as_ref().map_or((NONE, 0, 0), |t| (t.channel as u32, t.seed, t.stream));
        let mut iput = |slot: u32, v: u32| istate[slot as usize * lanes + l] = v;
        iput(p.i_alive, 1);
        iput(p.i_stop_sig, NONE);
        for m in 0..plan.metrics.len() {
            iput(p.i_macc + (M_WORDS * m) as u32 + 2, NONE);
        }
        iput(p.i_loop, lane_loop[l]);
        iput(p.i_refcount, sp[0]);
        iput(p.i_refw, sp[1]);
        iput(p.i_refr, sp[2]);
        iput(p.i_gust, sp[3]);
        iput(p.i_gbegin, sp[4]);
        iput(p.i_glen, sp[5]);
        iput(p.i_groff, sp[6]);
        iput(p.i_tch, tch);
        iput(p.i_seed_lo, seed as u32);
        iput(p.i_seed_hi, (seed >> 32) as u32);
        iput(p.i_stream_lo, stream as u32);
        iput(p.i_stream_hi, (stream >> 32) as u32);
        iput(p.i_scale_until, u32::try_from(scale_until).unwrap_or(NONE));
        let (noise, nseed, nstream) = sc
            .sensor_noise
            .as_ref()
            .map_or((NONE, 0, 0), |n| (0, n.seed, n.stream ^ crate::sim::SensorNoise::STREAM_TAG));
        iput(p.i_noise, noise);
        iput(p.i_nseed_lo, nseed as u32);
        iput(p.i_nseed_hi, (nseed >> 32) as u32);
        iput(p.i_nstream_lo, nstream as u32);
        iput(p.i_nstream_hi, (nstream >> 32) as u32);
        // The periods the probe's lead covers, per gust-station channel (the others held).
        let period_s = ld.period_steps as f64 * dt;
        for c in 0..ld.nw {
            iput(p.i_nlead + c as u32, NONE);
        }
        if let Some(g) = &sc.gust {
            for s in g.stations(&ld.field) {
                // `lead_periods` saturates below NONE.
                iput(p.i_nlead + s.channel as u32, s.lead_periods(period_s) as u32);
            }
        }
    }
    if words.is_empty() {
        words.push(0);
    }
    Ok(Packed { words, reals, state, istate, max_refs })
}

/// Steps per dispatch for a chunk of `lanes` lanes: the lane-step budget, the cap, and the
/// driver's loop-iteration limit (with a 10% margin) where it has one.
fn steps_per_dispatch(
    settings: &ClosedLoopSettings,
    lanes: usize,
    steps: usize,
    per_step_loops: u64,
    loop_limit: Option<u64>,
) -> usize {
    let mut s = usize::try_from(settings.lane_steps_per_dispatch / lanes.max(1) as u64)
        .unwrap_or(usize::MAX)
        .max(1);
    if let Some(limit) = loop_limit {
        let budget = (limit - limit / 10).saturating_sub(16);
        s = s.min(usize::try_from(budget / per_step_loops.max(1)).unwrap_or(usize::MAX).max(1));
    }
    s.min(settings.max_steps_per_dispatch.max(1)).min(steps.max(1))
}

fn run<T: GpuReal>(
    kernel: &GpuKernel,
    ctx: &GpuContext,
    plan: &Plan,
    loops: &[&LoopData],
    scenarios: &[&Scenario],
    settings: &ClosedLoopSettings,
    progress: &mut dyn FnMut(f64),
) -> Result<Vec<SampleOutcome>, GpuError> {
    let total = loops.len();
    if total == 0 {
        return Ok(Vec::new());
    }
    if scenarios.len() != total {
        return Err(GpuError::Unsupported("closed_loop: one scenario per loop".into()));
    }
    let layout = ChunkLayout::new(plan, loops[0])?;
    let size = std::mem::size_of::<T>() as u64;
    let steps = plan.settings.steps;
    // Per lane: its state, and (at worst, every lane its own loop and scenario) a loop
    // record and its scenario's pool entries.
    let pool_per_lane = scenarios
        .iter()
        .zip(loops)
        .map(|(s, ld)| {
            let gust = s.gust_steps(&ld.field, plan.settings.dt_s, steps);
            s.reference.len() as u64 + gust.map_or(0, |r| (r.len() * ld.nw) as u64)
        })
        .max()
        .unwrap_or(0);
    let per_lane = [
        ("state", layout.state_slots as u64 * size),
        ("istate", layout.istate_slots as u64 * 4),
        ("reals", (u64::from(layout.params.loop_stride) + pool_per_lane) * size),
        ("words", 2 * pool_per_lane * 4),
    ];
    let limits =
        ChunkLimits::for_device(&ctx.limits(), settings.max_chunk_bytes, settings.max_chunk_lanes);
    let per_chunk = chunk::lanes_per_chunk(&per_lane, &limits)?.min(total);
    let mut out = Vec::with_capacity(total);
    let mut done_lanes = 0usize;
    for range in chunk::chunks(total, per_chunk) {
        let len = range.len();
        let packed: Packed<T> =
            pack(plan, &layout, &loops[range.clone()], &scenarios[range.clone()])?;
        let per_step = layout.loop_iterations_per_step(packed.max_refs);
        let spd = steps_per_dispatch(settings, len, steps, per_step, ctx.loop_iteration_limit());
        let passes = steps.div_ceil(spd);
        let mut params = layout.params;
        params.lanes = len as u32;
        let words =
            ctx.buffer_from("closed_loop words", Binding::ReadOnlyStorage, &packed.words)?;
        let reals =
            ctx.buffer_from("closed_loop reals", Binding::ReadOnlyStorage, &packed.reals)?;
        let state = ctx.buffer_from("closed_loop state", Binding::Storage, &packed.state)?;
        let istate = ctx.buffer_from("closed_loop istate", Binding::Storage, &packed.istate)?;
        let uniform = ctx.buffer_from("closed_loop params", Binding::Uniform, &[params])?;
        let bindings = ctx.bind(kernel, &[&uniform, &words, &reals, &state, &istate])?;
        let window = |i: usize| {
            let begin = i * spd;
            StepWindow {
                step_begin: begin as u32,
                step_count: spd.min(steps - begin) as u32,
                total_steps: steps as u32,
                _pad: 0,
            }
        };
        ctx.dispatch_passes(
            kernel,
            &bindings,
            (len as u32).div_ceil(WORKGROUP_SIZE),
            passes,
            |i| {
                let mut pi = params;
                pi.window = window(i);
                ctx.write(&uniform, 0, &[pi])
            },
            |i| {
                let w = window(i);
                let frac = (w.step_begin + w.step_count) as f64 / steps.max(1) as f64;
                progress((done_lanes as f64 + frac * len as f64) / total as f64);
            },
        )?;
        let st: Vec<T> = ctx.read_back(&state, layout.state_totals * len)?;
        let ist: Vec<u32> = ctx.read_back(&istate, layout.istate_totals * len)?;
        for l in 0..len {
            let lane = range.start + l;
            out.push(
                totals(plan, &layout, &st, &ist, len, l, loops[lane], scenarios[lane])
                    .outcome(plan),
            );
        }
        done_lanes += len;
    }
    Ok(out)
}

/// Lane `l`'s totals from the read-back leading slots (`lanes` lanes interleaved).
#[allow(clippy::too_many_arguments, reason = "one lane's view of the read-back buffers")]
fn totals<T: GpuReal>(
    plan: &Plan,
    layout: &ChunkLayout,
    st: &[T],
    ist: &[u32],
    lanes: usize,
    l: usize,
    ld: &LoopData,
    sc: &Scenario,
) -> LaneTotals {
    let p = &layout.params;
    let r = |slot: u32| st[slot as usize * lanes + l].f64();
    let w = |slot: u32| ist[slot as usize * lanes + l];
    let dt = plan.settings.dt_s;
    let metrics = (0..plan.metrics.len())
        .map(|m| {
            let b = p.s_macc + (M_REALS * m) as u32;
            let bw = p.i_macc + (M_WORDS * m) as u32;
            let reference = r(p.s_mref + m as u32);
            MetricTotals {
                peak: r(b),
                peak_t: w(bw) as f64 * dt,
                sum_sq: r(b + 1),
                max: r(b + 2),
                min: r(b + 3),
                first: r(b + 4),
                reference,
                err_max: r(b + 5),
                err_min: r(b + 6),
                stepped: w(bw + 1) != 0,
                last_out: if w(bw + 2) == NONE { -1 } else { i64::from(w(bw + 2)) },
                exceed: u64::from(w(bw + 3)),
            }
        })
        .collect();
    let ntrack = p.nx as usize + p.na as usize;
    let tracks = (0..ntrack)
        .map(|t| {
            let b = p.s_track + (T_REALS * t) as u32;
            let bw = p.i_track + (T_WORDS * t) as u32;
            Track {
                reference: r(p.s_tref + t as u32),
                lo: r(b),
                hi: r(b + 1),
                lo2: r(b + 2),
                hi2: r(b + 3),
                lo3: r(b + 4),
                hi3: r(b + 5),
                err2: r(b + 6),
                err3: r(b + 7),
                side: (w(bw) as i32).clamp(-1, 1) as i8,
                crossings: w(bw + 1),
            }
        })
        .collect();
    let na = p.na;
    let stopped = match w(p.i_reason) {
        0 => None,
        code => {
            let reason = match code {
                1 => Reason::NonFinite,
                2 => Reason::BeyondBound,
                _ => Reason::BeyondScale,
            };
            let sig = w(p.i_stop_sig);
            let signal = (sig != NONE).then_some(sig as usize);
            Some((reason, f64::from(w(p.i_stop_k)) * dt, signal))
        }
    };
    LaneTotals {
        metrics,
        tracks,
        saturated: (0..na).map(|j| u64::from(w(p.i_sat + j))).collect(),
        any_saturated: u64::from(w(p.i_anysat)),
        at_limit: (0..na).map(|j| u64::from(w(p.i_atlim + j))).collect(),
        any_at_limit: u64::from(w(p.i_anyat)),
        limited: w(p.i_limited) != 0,
        stopped,
        steps: u64::from(w(p.i_count)),
        rho: ld.rho,
        persistent: sc.persistent(),
        mixer: ld.mixer,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_steps_apply_at_the_first_due_step() {
        // 0.3 / 0.1 is 2.9999999999999996 in f64: k = 3 is due (3 · 0.1 = 0.30000000000000004).
        assert_eq!(reference_step_index(0.3, 0.1, 100), 3);
        assert_eq!(reference_step_index(0.0, 0.1, 100), 0);
        assert_eq!(reference_step_index(-1.0, 0.1, 100), 0);
        assert_eq!(reference_step_index(1e9, 0.1, 100), NONE);
        for (t, dt) in [(0.5, 0.01), (1.0 / 3.0, 0.002), (2.0, 0.05), (0.07, 0.01)] {
            let k = reference_step_index(t, dt, 100_000) as usize;
            assert!(k as f64 * dt + 1e-12 >= t, "{t} {dt}");
            assert!(k == 0 || (k - 1) as f64 * dt + 1e-12 < t, "{t} {dt}: not the first");
        }
    }

    #[test]
    fn steps_per_dispatch_respects_budget_cap_and_loop_limit() {
        let s = ClosedLoopSettings { lane_steps_per_dispatch: 1000, ..Default::default() };
        assert_eq!(steps_per_dispatch(&s, 10, 10_000, 100, None), 100);
        assert_eq!(steps_per_dispatch(&s, 10, 50, 100, None), 50, "never more than the run");
        assert_eq!(steps_per_dispatch(&s, 10_000, 50, 100, None), 1, "at least one step");
        // 90% of 65 535 less 16, over 1000 iterations per step: 58.
        assert_eq!(steps_per_dispatch(&s, 1, 10_000, 1000, Some(65_535)), 58);
    }
}
