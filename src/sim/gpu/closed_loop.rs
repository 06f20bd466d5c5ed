//! Host of `shaders/closed_loop.wgsl`: the closed loop of a `Zero`, `Affine` or `Qp` law on
//! the GPU, the twin of `run_lanes` in [`crate::sim::cpu::batched`] (one invocation per lane).
//!
//! A `Qp` law (f64; [`GpuQp`]) is the batched kernel's `qp_tick` split between device and
//! host. On each solve tick the device forms θ, tries the unconstrained shortcut (m_u = U θ
//! with U = −H⁻¹F exactly as [`crate::sim::qp::QpSolver`] forms it, applied where G m_u ≤
//! w + S θ holds with no allowance) and then searches the explicit partition the lanes share
//! (its tree or stored order, the arithmetic of [`PwaTable::locate`] and
//! [`PwaTable::evaluate`]); a lane neither serves parks with its θ in the gather buffers.
//! After each dispatch the host reads the parked count, solves those lanes on rayon with one
//! reused solver per worker (the lane's own design: its shortcut, partition, Clarabel and the
//! polish), writes their moves back and dispatches the same window again until no lane is
//! parked. In f64 on a driver that does not contract (llvmpipe) every decision and command
//! is the CPU's bit for bit, so the routes, QP counters and metrics equal the batched
//! kernel's (`tests/gpu.rs`, `tests/conformance.rs`); [`GpuQp::handed_off`] counts the steps
//! handed to the host: exactly the Clarabel calls. The partition is searched inside the loop
//! when every lane of the chunk shares it and its worst search fits the driver's
//! loop-iteration budget together with one step (llvmpipe: 65 535 iterations); otherwise the
//! lanes the shortcut leaves park, the `explicit_eval` kernel ([`super::explicit`], which cuts
//! the table into region windows) locates them on the device, and only the lanes it locates
//! nowhere go to the host's solvers. A chunk whose lanes do not share one partition hands
//! its constrained lanes to the host's solvers, which search each lane's own.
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
use super::explicit::{
    ExplicitGpuRun, ExplicitGpuSettings, ExplicitKernel, GpuPwaTable, NO_REGION as NOWHERE,
};
use super::layout::{ClosedLoopParams, StepWindow};
use super::shader::{Kernel, MAX_STATES, WORKGROUP_SIZE};
use crate::control::explicit::{ExplicitLaw, PwaTable};
use crate::control::{Controller, ThetaLayout};
use crate::sim::cpu::Solvers;
use crate::sim::cpu::batched::Real;
use crate::sim::cpu::closed_loop::{dot_from, limit_scales, limit_tolerances};
use crate::sim::loop_data::{LoopData, LoopLaw};
use crate::sim::outcome::{LaneTotals, MetricTotals};
use crate::sim::plan::{GustInput, Plan, Scenario, TurbulenceField};
use crate::sim::qp::{QpRoute, QpSettings, QpStep, WarmStart};
use crate::sim::verdict::{Reason, Segments, Track};
use crate::sim::{Precision, QpCounters, SampleOutcome, SolveTimes};
use nalgebra::DVector;
use rayon::prelude::*;
use std::sync::{Arc, Mutex};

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
    /// Search a `Qp` law's partition inside the loop where it fits the loop budget (default
    /// true); false always parks the lanes the shortcut leaves and locates them with
    /// `explicit_eval` (tests cover both paths).
    pub search_in_loop: bool,
}

impl Default for ClosedLoopSettings {
    fn default() -> Self {
        ClosedLoopSettings {
            lane_steps_per_dispatch: 1 << 22,
            max_steps_per_dispatch: 4096,
            max_chunk_bytes: 1 << 30,
            max_chunk_lanes: None,
            search_in_loop: true,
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

/// The `closed_loop` pipeline for one precision, built once and reused, with the
/// `explicit_eval` pipeline that locates the parked lanes of a partition too large to search
/// inside the loop.
#[derive(Debug)]
pub struct ClosedLoopKernel {
    precision: Precision,
    kernel: GpuKernel,
    explicit: ExplicitKernel,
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
    /// The law's θ (a `Qp` law's device θ and the host's solves follow it).
    pub theta: ThetaLayout,
}

impl ChunkLayout {
    /// The layout for loops shaped like `ld` under `plan`, with `turbulence_ring` slots per
    /// lane for the turbulence field (the deepest lane's D + 1; 0 without turbulence).
    pub fn new(plan: &Plan, ld: &LoopData, turbulence_ring: usize) -> Result<Self, GpuError> {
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
            p.o_ug, p.o_g, p.o_gw, p.o_gs,
        ] = offs.try_into().map_err(|_| GpuError::Unsupported("loop record".into()))?;
        if let LoopLaw::Qp(q) = &ld.law {
            p.qp = 1;
            p.shortcut = 1;
            p.nmv = q.h.nrows() as u32;
            p.ncon = q.g.nrows() as u32;
        }
        p.t_root = NONE;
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
        p.i_qunc = i.take(1);
        p.i_qexp = i.take(1);
        let istate_totals = i.0 as usize;
        p.i_k = i.take(1);
        p.i_park = i.take(1);
        p.i_pslot = i.take(1);
        p.i_loop = i.take(1);
        p.i_refnext = i.take(1);
        p.i_refcount = i.take(1);
        p.i_refw = i.take(1);
        p.i_refr = i.take(1);
        p.i_gust = i.take(1);
        p.i_gbegin = i.take(1);
        p.i_glen = i.take(1);
        p.i_groff = i.take(1);
        p.i_tdepth = i.take(1);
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
        p.i_tdel = i.take(nw);
        p.s_tring = s.take(turbulence_ring);
        // Gust preview and delay compensation.
        let lay = ld.layout;
        p.n_prev = lay.preview as u32;
        p.du = lay.committed as u32;
        p.moves = lay.moves() as u32;
        p.prev_hold = u32::from(ld.preview_hold);
        p.s_prev = s.take(lay.preview * nw);
        p.s_comm = s.take(lay.committed * nu);
        p.s_uest = s.take(nu);
        p.s_theta = s.take(if p.qp != 0 { lay.len() } else { 0 });
        p.s_mu = s.take(p.nmv as usize);
        Ok(ChunkLayout {
            params: p,
            state_slots: s.0 as usize,
            istate_slots: i.0 as usize,
            state_totals,
            istate_totals,
            theta: lay,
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
        let turbulence = 11 + 2 * 13 + (nw + 1);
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
            + self.qp_iterations()
    }

    /// Loop iterations of a QP law's solve tick on the device without the partition search:
    /// forming θ, m_u = U θ, the constraint rows, the applied moves.
    fn qp_iterations(&self) -> u64 {
        let p = &self.params;
        if p.qp == 0 {
            return 0;
        }
        let nth = self.theta.len() as u64;
        let (nmv, ncon) = (u64::from(p.nmv), u64::from(p.ncon));
        let nout = u64::from(p.moves * p.nu);
        (nth + 6) + nmv * (nth + 2) + 1 + ncon * (nth + nmv + 3) + 1 + (nout + 1) + 2
    }
}

/// Lengths of the blocks of a loop record, in record order.
fn loop_lens(ld: &LoopData) -> [usize; 22] {
    let (k, k0) = match &ld.law {
        LoopLaw::Affine { k, k0 } => (k.len(), k0.len()),
        _ => (0, 0),
    };
    let (ug, g, gw, gs) = match &ld.law {
        LoopLaw::Qp(q) => (q.f.len(), q.g.len(), q.w.len(), q.s.len()),
        _ => (0, 0, 0, 0),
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
        // Limit tolerances, then the clip rule's limit scales.
        2 * na,
        ug,
        g,
        gw,
        gs,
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
    // The `ltol` block's second half: the limit scales of the clip rule (`clip_scale`).
    out.extend(limit_scales(&ld.lower, &ld.upper).iter().map(|&v| T::of(v)));
    // A QP law: U = −H⁻¹F as its solver forms it, G, w and S, matrices row-major.
    if let LoopLaw::Qp(q) = &ld.law {
        let u = crate::sim::qp::unconstrained_gain(q).unwrap_or_else(|| q.f.map(|_| f64::NAN));
        for m in [&u, &q.g] {
            for i in 0..m.nrows() {
                out.extend(m.row(i).iter().map(|&v| T::of(v)));
            }
        }
        out.extend(q.w.iter().map(|&v| T::of(v)));
        for i in 0..q.s.nrows() {
            out.extend(q.s.row(i).iter().map(|&v| T::of(v)));
        }
    }
}

/// Appends `table` to the chunk's pools (the layout of the `t_*`, `w_t*` and `r_t*` fields of
/// `ClosedLoopParams`), searched from region `first`, and sets those fields in `p`.
fn pack_table<T: GpuReal>(
    table: &PwaTable,
    first: usize,
    p: &mut ClosedLoopParams,
    words: &mut Vec<u32>,
    reals: &mut Vec<T>,
) {
    let put_r = |v: &[f64], reals: &mut Vec<T>| {
        let at = reals.len() as u32;
        reals.extend(v.iter().map(|&x| T::of(x)));
        at
    };
    let put_w = |v: &[u32], words: &mut Vec<u32>| {
        let at = words.len() as u32;
        words.extend_from_slice(v);
        at
    };
    p.tab = 1;
    p.t_first = first as u32;
    p.t_regions = table.regions() as u32;
    p.w_trs = put_w(&table.row_start, words);
    p.r_ta = put_r(&table.a, reals);
    p.r_tb = put_r(&table.b, reals);
    p.r_tgain = put_r(&table.gain, reals);
    p.r_toff = put_r(&table.offset, reals);
    let bx: Vec<f64> = table.theta_lo.iter().chain(&table.theta_hi).copied().collect();
    p.r_tbox = put_r(&bx, reals);
    if let Some(t) = &table.tree {
        let nodes: Vec<u32> =
            (0..t.dir.len()).flat_map(|i| [t.dir[i], t.child[i][0], t.child[i][1]]).collect();
        p.t_root = t.root;
        p.w_tnodes = put_w(&nodes, words);
        p.w_tleafs = put_w(&t.leaf_start, words);
        p.w_tleafr = put_w(&t.leaf_regions, words);
        p.r_tdirs = put_r(&t.dirs, reals);
        p.r_tvals = put_r(&t.value, reals);
    }
}

/// Loop iterations of the worst search of `table` from region `first` and the evaluation of
/// the law found (the box, the tree's descent and its fullest leaf, or every region).
fn table_iterations(table: &PwaTable, first: usize) -> u64 {
    let n = table.n_theta as u64;
    let region = |r: usize| {
        let rows = u64::from(table.row_start[r + 1] - table.row_start[r]);
        rows * (n + 2) + 2
    };
    let search = match &table.tree {
        Some(t) => {
            let leaf = (0..t.leaves())
                .map(|l| t.leaf(l).iter().map(|&r| region(r as usize)).sum::<u64>() + 1)
                .max()
                .unwrap_or(0);
            t.depth as u64 * (n + 3) + 1 + leaf
        }
        None => (first..table.regions()).map(region).sum::<u64>() + 1,
    };
    (n + 1) + search + table.nu as u64 * (n + 2) + 2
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
        Ok(ClosedLoopKernel {
            precision,
            kernel: Kernel::ClosedLoop.compile(ctx, precision)?,
            explicit: ExplicitKernel::new(ctx, precision)?,
        })
    }

    /// The kernel's precision.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// Runs lanes `loops[i]` under `scenarios[i]` for the whole window of `plan`; one outcome
    /// per lane, in order. Lanes of a `Qp` law need `qp` (their designs, for the host's
    /// solvers). `progress(done)` is called as dispatch windows complete with the fraction
    /// of this call's work done (0..=1). Any device failure is an `Err`.
    #[allow(clippy::too_many_arguments, reason = "a run's plan, lanes, QP host side and knobs")]
    pub fn run(
        &self,
        ctx: &GpuContext,
        plan: &Plan,
        loops: &[&LoopData],
        scenarios: &[&Scenario],
        qp: Option<&mut GpuQp<'_>>,
        settings: &ClosedLoopSettings,
        progress: &mut dyn FnMut(f64),
    ) -> Result<Vec<SampleOutcome>, GpuError> {
        let lanes = Lanes { plan, loops, scenarios };
        let k = (&self.kernel, &self.explicit);
        match self.precision {
            Precision::F32 => run::<f32>(k, ctx, &lanes, qp, settings, progress),
            Precision::F64 => run::<f64>(k, ctx, &lanes, qp, settings, progress),
        }
    }
}

/// The lanes of one run: the plan, per lane its loop and scenario.
struct Lanes<'a> {
    plan: &'a Plan,
    loops: &'a [&'a LoopData],
    scenarios: &'a [&'a Scenario],
}

/// The host side of a `Qp` law's lanes: per lane the design its loop was compiled from (the
/// solver is set up for it and searches its explicit partition), the QP settings, and the
/// histogram the Clarabel calls are timed into.
pub struct GpuQp<'a> {
    /// Per lane (as `loops`).
    pub designs: &'a [&'a Arc<Controller>],
    /// Settings of the solvers (the shortcut's switch applies on the device too).
    pub settings: &'a QpSettings,
    /// Wall times of the steps that called Clarabel.
    pub times: &'a mut SolveTimes,
    /// Controller steps the device handed to the host (counted up by the run): the steps
    /// neither the shortcut nor the device's search of the partition served.
    pub handed_off: u64,
}

/// The partition every lane of `designs` searches (one shared `Arc`), if there is one.
fn shared_partition(designs: &[&Arc<Controller>]) -> Option<Arc<ExplicitLaw>> {
    let first = designs.first()?.explicit.clone()?;
    designs
        .iter()
        .all(|d| d.explicit.as_ref().is_some_and(|x| Arc::ptr_eq(x, &first)))
        .then_some(first)
}

/// One parked lane solved on the host: its moves and how they were found.
type Solved = (Vec<f64>, QpStep);

/// Solves the parked lanes of one hand-off on the CPU, in parallel: lane `parked[q]` (of the
/// chunk starting at `start`) at θ = `theta[q · nθ ..]`, through its design's solver (the
/// shortcut, its partition, the lane's warm start `warm[q]`, Clarabel and the polish: the
/// batched kernel's `qp_tick` for one lane). Returns per parked lane its `nout` moves (a
/// failed solve holds the previous command, once per move) and its step.
fn solve_parked(
    qp: &GpuQp<'_>,
    pool: &[Mutex<Solvers>],
    start: usize,
    parked: &[u32],
    theta: &[f64],
    lay: &ThetaLayout,
    warm: &mut [WarmStart],
) -> Result<Vec<Solved>, GpuError> {
    let (nth, nout, nu, hold_at) = (lay.len(), lay.moves() * lay.nu, lay.nu, lay.u_prev());
    let per = parked.len().div_ceil(pool.len().max(1)).max(1);
    let pieces: Vec<Result<Vec<Solved>, GpuError>> = parked
        .par_chunks(per)
        .zip(warm.par_chunks_mut(per))
        .zip(pool.par_iter())
        .enumerate()
        .map(|(i, ((lanes, warm), solvers))| {
            let mut solvers = solvers.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            let mut out = Vec::with_capacity(lanes.len());
            let mut th = DVector::zeros(nth);
            let mut u = DVector::zeros(nout);
            for (j, &lane) in lanes.iter().enumerate() {
                let q = i * per + j;
                th.copy_from_slice(&theta[q * nth..(q + 1) * nth]);
                for (m, um) in u.iter_mut().enumerate() {
                    *um = th[hold_at + m % nu];
                }
                let design = qp.designs[start + lane as usize];
                let solver = solvers
                    .for_design(0, design, qp.settings)
                    .map_err(|e| GpuError::Unsupported(e.to_string()))?
                    .ok_or_else(|| {
                        GpuError::Unsupported("closed_loop: a QP lane without a QP law".into())
                    })?;
                let step = solver.solve_warm(&th, &mut u, &mut warm[j]);
                out.push((u.iter().copied().collect(), step));
            }
            Ok(out)
        })
        .collect();
    let mut all = Vec::with_capacity(parked.len());
    for p in pieces {
        all.extend(p?);
    }
    Ok(all)
}

/// The lanes parked in one dispatch: lane `lanes[q]` of the chunk starting at `start`, its θ
/// at `theta[q · nθ ..]`.
struct Parked<'a> {
    start: usize,
    lanes: &'a [u32],
    theta: &'a [f64],
}

/// The moves of the parked lanes (q-major, `nout` each) and their steps counted per chunk
/// lane in `counters`: the region `located` found on the device (the table's law), else the
/// host's solvers ([`solve_parked`], counted in `qp.handed_off` and its Clarabel calls timed).
fn answer_parked<T: GpuReal>(
    qp: &mut GpuQp<'_>,
    pool: &[Mutex<Solvers>],
    parked: &Parked<'_>,
    located: Option<&ExplicitGpuRun>,
    lay: &ThetaLayout,
    counters: &mut [QpCounters],
    warm: &mut [WarmStart],
) -> Result<Vec<T>, GpuError> {
    let (nth, nout) = (lay.len(), lay.moves() * lay.nu);
    let count = parked.lanes.len();
    let mut moves = vec![T::ZERO; count * nout];
    let mut put = |q: usize, u: &[f64]| {
        for (m, &v) in moves[q * nout..(q + 1) * nout].iter_mut().zip(u) {
            *m = T::of(v);
        }
    };
    let mut to_host = Vec::new();
    for q in 0..count {
        match located.map(|x| (x, x.regions[q])) {
            Some((x, r)) if r != NOWHERE => {
                let route = QpRoute::Explicit(r as usize);
                let step = QpStep { route, iterations: 0, retried: false, time_us: 0.0 };
                counters[parked.lanes[q] as usize].add(&step);
                put(q, &x.commands[q * nout..(q + 1) * nout]);
            }
            _ => to_host.push(q),
        }
    }
    let lanes: Vec<u32> = to_host.iter().map(|&q| parked.lanes[q]).collect();
    let theta: Vec<f64> =
        to_host.iter().flat_map(|&q| &parked.theta[q * nth..(q + 1) * nth]).copied().collect();
    let mut hints: Vec<WarmStart> =
        lanes.iter().map(|&l| std::mem::take(&mut warm[l as usize])).collect();
    let solved = solve_parked(qp, pool, parked.start, &lanes, &theta, lay, &mut hints)?;
    for (&l, h) in lanes.iter().zip(hints) {
        warm[l as usize] = h;
    }
    qp.handed_off += to_host.len() as u64;
    for (&q, (u, step)) in to_host.iter().zip(&solved) {
        counters[parked.lanes[q] as usize].add(step);
        qp.times.record(step);
        put(q, u);
    }
    Ok(moves)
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
        }
        if let Some(kf) = &ld.kalman {
            for (i, v) in kf.start(sc.x0.as_slice()).into_iter().enumerate() {
                put(p.s_xe + i as u32, T::of(v));
            }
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
        let turb_stations = sc.turbulence.as_ref().map(|tb| tb.stations(&ld.field, dt));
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
            // The field at index D (the device stores its value at step 0), the ring before it.
            let stations = turb_stations.as_deref().unwrap_or(&[]);
            let (depth, field) =
                (TurbulenceField::depth(stations), TurbulenceField::new(tb, stations));
            let st = field.state();
            put(p.s_turb, T::of(st[0]));
            put(p.s_turb + 1, T::of(st[1]));
            for m in 0..depth {
                put(p.s_tring + m as u32, T::of(field.behind(depth - m)));
            }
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
        let (tdepth, seed, stream) = match (&sc.turbulence, &turb_stations) {
            (Some(t), Some(st)) => (TurbulenceField::depth(st) as u32, t.seed, t.stream),
            _ => (NONE, 0, 0),
        };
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
        iput(p.i_tdepth, tdepth);
        for c in 0..ld.nw {
            iput(p.i_tdel + c as u32, NONE);
        }
        for st in turb_stations.iter().flatten() {
            iput(p.i_tdel + st.channel as u32, st.delay_steps as u32);
        }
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
    (kernel, explicit): (&GpuKernel, &ExplicitKernel),
    ctx: &GpuContext,
    lanes: &Lanes<'_>,
    mut qp: Option<&mut GpuQp<'_>>,
    settings: &ClosedLoopSettings,
    progress: &mut dyn FnMut(f64),
) -> Result<Vec<SampleOutcome>, GpuError> {
    let Lanes { plan, loops, scenarios } = *lanes;
    let total = loops.len();
    if total == 0 {
        return Ok(Vec::new());
    }
    if scenarios.len() != total {
        return Err(GpuError::Unsupported("closed_loop: one scenario per loop".into()));
    }
    let dt = plan.settings.dt_s;
    let ring = scenarios
        .iter()
        .zip(loops)
        .filter_map(|(s, ld)| {
            let tb = s.turbulence.as_ref()?;
            Some(TurbulenceField::depth(&tb.stations(&ld.field, dt)) + 1)
        })
        .max()
        .unwrap_or(0);
    let mut layout = ChunkLayout::new(plan, loops[0], ring)?;
    let is_qp = layout.params.qp != 0;
    if is_qp && qp.as_ref().is_none_or(|q| q.designs.len() != total) {
        return Err(GpuError::Unsupported(
            "closed_loop: a QP law's lanes need their designs".into(),
        ));
    }
    if let Some(q) = &qp {
        layout.params.shortcut = u32::from(q.settings.unconstrained_shortcut);
    }
    let nth = layout.theta.len();
    let nout = layout.theta.moves() * layout.theta.nu;
    let first = usize::from(layout.params.shortcut != 0);
    // The partition the lanes share, searched on the device where its worst search fits.
    let partition = qp
        .as_ref()
        .and_then(|q| shared_partition(q.designs))
        .filter(|x| x.table.n_theta == nth && x.table.nu == nout);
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
    let hand_off = if is_qp { (nth + nout) as u64 * size + 4 } else { 0 };
    let per_lane = [
        ("state", layout.state_slots as u64 * size),
        ("istate", layout.istate_slots as u64 * 4),
        ("reals", (u64::from(layout.params.loop_stride) + pool_per_lane) * size),
        ("words", 2 * pool_per_lane * 4),
        ("hand-off", hand_off),
    ];
    let limits =
        ChunkLimits::for_device(&ctx.limits(), settings.max_chunk_bytes, settings.max_chunk_lanes);
    let per_chunk = chunk::lanes_per_chunk(&per_lane, &limits)?.min(total);
    // The host's solvers, one per worker, reused over the run's hand-offs.
    let pool: Vec<Mutex<Solvers>> =
        (0..rayon::current_num_threads().max(1)).map(|_| Mutex::new(Solvers::new(1))).collect();
    // The partition on the device for `explicit_eval`, uploaded when a chunk first needs it.
    let mut uploaded: Option<GpuPwaTable> = None;
    let mut out = Vec::with_capacity(total);
    let mut done_lanes = 0usize;
    for range in chunk::chunks(total, per_chunk) {
        let len = range.len();
        let mut packed: Packed<T> =
            pack(plan, &layout, &loops[range.clone()], &scenarios[range.clone()])?;
        let mut params = layout.params;
        let mut per_step = layout.loop_iterations_per_step(packed.max_refs);
        // Where the worst search does not fit one step's loop budget, the lanes the shortcut
        // leaves park and `explicit_eval` (which cuts the table into windows) locates them.
        let mut locate_parked = None;
        if let Some(x) = &partition {
            let search = table_iterations(&x.table, first);
            let limit = ctx.loop_iteration_limit();
            let fits = limit.is_none_or(|l| per_step + search <= (l - l / 10).saturating_sub(16));
            if settings.search_in_loop && fits {
                pack_table(&x.table, first, &mut params, &mut packed.words, &mut packed.reals);
                per_step += search;
            } else {
                if uploaded.is_none() {
                    uploaded = Some(explicit.upload(ctx, &x.table)?);
                }
                locate_parked = uploaded.as_ref();
            }
        }
        let spd = steps_per_dispatch(settings, len, steps, per_step, ctx.loop_iteration_limit());
        let passes = steps.div_ceil(spd);
        params.lanes = len as u32;
        let words =
            ctx.buffer_from("closed_loop words", Binding::ReadOnlyStorage, &packed.words)?;
        let reals =
            ctx.buffer_from("closed_loop reals", Binding::ReadOnlyStorage, &packed.reals)?;
        let state = ctx.buffer_from("closed_loop state", Binding::Storage, &packed.state)?;
        let istate = ctx.buffer_from("closed_loop istate", Binding::Storage, &packed.istate)?;
        let uniform = ctx.buffer_from("closed_loop params", Binding::Uniform, &[params])?;
        let (gl, tl, al) = if is_qp { (1 + len, len * nth, len * nout) } else { (1, 1, 1) };
        let gather = ctx.buffer_zeroed("closed_loop gather", Binding::Storage, 4 * gl as u64)?;
        let gtheta = ctx.buffer_zeroed("closed_loop gtheta", Binding::Storage, size * tl as u64)?;
        let answers =
            ctx.buffer_zeroed("closed_loop answers", Binding::ReadOnlyStorage, size * al as u64)?;
        let bindings = ctx.bind(
            kernel,
            &[&uniform, &words, &reals, &state, &istate, &gather, &gtheta, &answers],
        )?;
        let window = |i: usize| {
            let begin = i * spd;
            StepWindow {
                step_begin: begin as u32,
                step_count: spd.min(steps - begin) as u32,
                total_steps: steps as u32,
                _pad: 0,
            }
        };
        let groups = (len as u32).div_ceil(WORKGROUP_SIZE);
        let mut report = |i: usize| {
            let w = window(i);
            let frac = (w.step_begin + w.step_count) as f64 / steps.max(1) as f64;
            progress((done_lanes as f64 + frac * len as f64) / total as f64);
        };
        let mut counters = vec![QpCounters::default(); if is_qp { len } else { 0 }];
        // Per chunk lane its warm start, as the CPU kernels keep one per sample.
        let mut warm = vec![WarmStart::default(); if is_qp { len } else { 0 }];
        if let Some(q) = qp.as_mut() {
            // Per window: dispatch, then while lanes parked, solve them on the host, write
            // their moves back and dispatch again (the others are done or parked again).
            for i in 0..passes {
                let mut pi = params;
                pi.window = window(i);
                ctx.write(&uniform, 0, &[pi])?;
                loop {
                    ctx.dispatch_passes(kernel, &bindings, groups, 1, |_| Ok(()), |_| {})?;
                    let count = ctx.read_back::<u32>(&gather, 1)?[0] as usize;
                    if count == 0 {
                        break;
                    }
                    if count > len {
                        return Err(GpuError::Internal {
                            label: "closed_loop".into(),
                            message: format!("{count} lanes parked of {len}"),
                        });
                    }
                    let lanes: Vec<u32> = ctx.read_back::<u32>(&gather, 1 + count)?[1..].to_vec();
                    let theta: Vec<f64> =
                        ctx.read_back::<T>(&gtheta, count * nth)?.iter().map(|v| v.f64()).collect();
                    let parked = Parked { start: range.start, lanes: &lanes, theta: &theta };
                    let located = match locate_parked {
                        Some(table) => Some(explicit.evaluate(
                            ctx,
                            table,
                            first,
                            &theta,
                            &ExplicitGpuSettings::default(),
                        )?),
                        None => None,
                    };
                    let moves: Vec<T> = answer_parked(
                        q,
                        &pool,
                        &parked,
                        located.as_ref(),
                        &layout.theta,
                        &mut counters,
                        &mut warm,
                    )?;
                    ctx.write(&answers, 0, &moves)?;
                    ctx.write(&gather, 0, &[0u32])?;
                }
                report(i);
            }
        } else {
            ctx.dispatch_passes(
                kernel,
                &bindings,
                groups,
                passes,
                |i| {
                    let mut pi = params;
                    pi.window = window(i);
                    ctx.write(&uniform, 0, &[pi])
                },
                &mut report,
            )?;
        }
        let st: Vec<T> = ctx.read_back(&state, layout.state_totals * len)?;
        let ist: Vec<u32> = ctx.read_back(&istate, layout.istate_totals * len)?;
        for l in 0..len {
            let lane = range.start + l;
            let t = totals(plan, &layout, &st, &ist, len, l, loops[lane], scenarios[lane]);
            let counts = is_qp.then(|| {
                let mut c = counters[l].clone();
                let w = |slot: u32| u64::from(ist[slot as usize * len + l]);
                c.unconstrained += w(layout.params.i_qunc);
                c.explicit += w(layout.params.i_qexp);
                c
            });
            out.push(t.outcome_with(plan, counts));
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
