//! The batched closed loop: `L` samples of one controller advance together, one per SIMD
//! lane, in `f64` or `f32`. It is the step function of [`super::closed_loop`] — the same
//! operations in the same order (see the reference arithmetic there) — applied lane by lane
//! to interleaved per-lane data (`[T; L]` per matrix entry and state), so the compiler turns
//! every lane loop into vector instructions; [`crate::simd`] picks the widest flavour the CPU
//! has at run time. In `f64` a lane equals the scalar reference bit for bit; `f32` lanes are
//! the same loop in single precision, each product's multiply-adds fused
//! ([`Real::add_mul`]).
//!
//! Laws: `Zero`, `Affine` (lane products) and `Qp`. A `Qp` law is solved per lane at each
//! controller tick by the worker's [`QpSolver`] (Clarabel behind the unconstrained shortcut,
//! see [`crate::sim::qp`]), lane 0 first: θ = [x̂; x_ref; w; u_prev] is gathered from the
//! lane into `f64` exactly as the reference assembles it, the first move is written back to
//! the lane (on failure the lane holds its previous command), and the lane's QP counters and
//! the Clarabel call times are counted as the reference counts them. Every lane of one call
//! must then be closed by the design the solver was set up for; the backend groups lanes so.
//! The solves are scalar work between the vector steps: worth it where the QP runs once per
//! many simulation steps (the plant, metrics and verdict stay batched). `f32` lanes would
//! widen θ to `f64` and round the command, but [`super::BatchedBackend`] refuses `Qp` laws in
//! `f32` (see its `supports`), so they run in `f64` only.
//!
//! What is per lane: the plant variant (matrices, limits, trim), the law's gains, the Kalman
//! predictor, the scenario (initial state, reference steps, gust, turbulence), every state,
//! every metric accumulator, the QP counters and the verdict tracks. What is shared by the
//! lanes of a block: dimensions, the controller period, the delay, the estimator's measured
//! outputs, the metric list (one controller, one model family) and a `Qp` law's solver.
//! Limiter clipping, divergence stops and settling are lane masks; a lane that stops is
//! frozen at zero, its verdict kept and its QP no longer solved.
//! Gusts and turbulence are evaluated per lane in `f64` (as the reference does) and rounded
//! to `T`; a 1-cos gust is read from the sample's [`crate::sim::plan::GustTable`] when the
//! runner built one (each station's gust on the step grid, evaluated once for every
//! controller flying the sample: the same values), and per job the stations' tables are
//! interleaved by lane once (`station_tables`), so that each step reads the plant's gust,
//! and the preview its entries, one vector per station. The gust preview moves on from solve to
//! solve: from a law's second solve on, the block moves to the front by the periods since the
//! last solve, one copy for every lane, and only the entries the move cannot supply are
//! written ([`crate::sim::plan::preview_plan`]), for all lanes at once where the rule is the
//! same for every lane (one plant's stations, every lane with a gust table), else lane by
//! lane ([`crate::sim::plan::Scenario::preview_entries`]; with turbulence, the whole block).
//! The divergence tests take one pass over x with per-lane maxima in registers.
//!
//! Verdict tracks: only a run that a limiter acted on (or a QP law, or ρ unknown) is judged
//! by them ([`LaneTotals::needs_tracks`]), and the loop never reads them, so an `Affine` or
//! `Zero` law's group runs first without them and runs again, with them, just the samples
//! that turn out to need them ([`run_samples_untracked`]); a group whose every sample has
//! been limited stops there. The outcomes are those of a tracked run bit for bit; the runner
//! starts a law's next group tracked when most of the last one needed the tracks (the
//! `gla_monte_carlo` du = 3 law, whose every run saturates), which changes only the time.
//!
//! Products: a matrix every lane shares bit for bit (the nominal law and estimator, and the
//! plant when the lanes are runs of one plant variant) is broadcast entry by entry. In the
//! narrow kernels ([`PLANT_LANES_F64`], [`PLANT_LANES_F32`]: 64 bytes per lane vector) its
//! product is tiled (`Tiles`): [`Real::TILE_ROWS`] rows advance together, so each element of
//! the vector is loaded once per tile and the sums stay in registers. Per-lane matrices (lanes
//! on different plants, the wide kernels) fold row by row over their nonzero terms, which is
//! bound by loading every lane's entries. Either way each row's sum keeps the reference's
//! column order and its products are the reference's, so `f64` stays bit for bit. The
//! vectors the products read (x, u, w, x̂, x_ref, the held command, the preview, the
//! committed moves) live in one workspace, each in its own slot, and a product reads its
//! parts where they are (a tile column holds its element's workspace index): no product
//! gathers [x; u; w] or θ into a vector of its own first.

#![allow(
    clippy::needless_range_loop,
    reason = "a lane index addresses several per-lane arrays at once; that is the kernel's shape"
)]

use std::ops::{Add, Mul, Sub};
use std::sync::Arc;

use nalgebra::DVector;

use super::closed_loop::{CLIP_ULPS, limit_scales, limit_tolerances};
use crate::sim::loop_data::{LoopData, LoopLaw};
use crate::sim::outcome::{LaneTotals, MetricTotals};
use crate::sim::plan::{
    GustInput, GustStation, GustTable, Plan, PreviewMemo, PreviewSource, Scenario, TurbulenceField,
    TurbulenceInput, TurbulenceStation, preview_plan,
};
use crate::sim::qp::{QpSolver, WarmStart};
use crate::sim::signal::MetricKind;
use crate::sim::trajectory::{Recorder, Trajectory};
use crate::sim::verdict::{Reason, Segments, Track};
use crate::sim::{QpCounters, SampleOutcome, SolveTimes};
use crate::simd::{Isa, isa_flavours, run_isa};

/// The element type of the batched kernels.
pub trait Real:
    Copy
    + Default
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Send
    + Sync
    + 'static
{
    /// 0.
    const ZERO: Self;
    /// The largest finite value.
    const MAX: Self;
    /// From f64 (rounded).
    fn of(v: f64) -> Self;
    /// To f64.
    fn f64(self) -> f64;
    /// |x|.
    fn abs(self) -> Self;
    /// Whether finite.
    fn is_finite(self) -> bool;
    /// −x.
    fn neg(self) -> Self;
    /// The limiter's clip tolerance per unit magnitude: `CLIP_ULPS` ulps of this type.
    const CLIP_REL: Self;
    /// Whether `affine_tiles` folds two columns per pass into local accumulators
    /// (`fold_tile_pairs`) rather than one column per pass into the caller's
    /// (`fold_tile`). Same sums bit for bit either way; the code LLVM 22 makes of them is
    /// not: two columns per pass keep the `f32` sums in registers with no moves between
    /// passes (about 10% more `bench loop gla_monte_carlo` throughput in `f32` on the 2-core
    /// AMD EPYC VM), but merge a column's four `f64` entries into one vector load and
    /// shuffles (1.4-1.6x slower in `f64`).
    const PAIRED_TILES: bool;
    /// Rows of a shared matrix's tile (`Tiles`) that advance together, at most
    /// `MAX_TILE_ROWS`: as many as keep their sums and the loaded vector elements in the 16
    /// vector registers of AVX2 with two of them per lane vector — 4 in `f64`, whose
    /// separate multiply and add need a register for the product; 6 in `f32`, whose fused
    /// multiply-add does not (3% more `gla_monte_carlo` throughput than 4 on the 2-core AMD
    /// EPYC VM; 6 in `f64` was 10% slower).
    const TILE_ROWS: usize;
    /// `self + m·z`, the one multiply-add of every product: `f64` rounds the product and
    /// then the sum (the reference's arithmetic, so a lane equals it bit for bit); `f32`
    /// fuses them (one rounding, `mul_add`): one instruction where there were two, and
    /// about 12% more `gla_monte_carlo` throughput in `f32` on the 2-core AMD EPYC VM. The
    /// kernels have hardware FMA in every x86 flavour but the portable one, where `mul_add`
    /// is the library's correctly rounded `fmaf`: the same bits, slower.
    fn add_mul(self, m: Self, z: Self) -> Self;
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const MAX: Self = f64::MAX;
    const CLIP_REL: Self = CLIP_ULPS * f64::EPSILON;
    const PAIRED_TILES: bool = false;
    const TILE_ROWS: usize = 4;
    #[inline(always)]
    fn add_mul(self, m: Self, z: Self) -> Self {
        self + m * z
    }
    #[inline(always)]
    fn of(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn neg(self) -> Self {
        -self
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const MAX: Self = f32::MAX;
    const CLIP_REL: Self = CLIP_ULPS as f32 * f32::EPSILON;
    const PAIRED_TILES: bool = true;
    const TILE_ROWS: usize = 6;
    #[inline(always)]
    fn add_mul(self, m: Self, z: Self) -> Self {
        m.mul_add(z, self)
    }
    #[inline(always)]
    fn of(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn f64(self) -> f64 {
        f64::from(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f32::abs(self)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f32::is_finite(self)
    }
    #[inline(always)]
    fn neg(self) -> Self {
        -self
    }
}

/// One value per lane.
type V<T, const L: usize> = [T; L];

/// Per-lane copies of a matrix or vector of the lanes' `LoopData`, entry-major.
fn interleave<T: Real, const L: usize>(
    loops: &[&LoopData; L],
    get: impl Fn(&LoopData) -> &[f64],
) -> Vec<V<T, L>> {
    let n = get(loops[0]).len();
    (0..n).map(|i| std::array::from_fn(|l| T::of(get(loops[l])[i]))).collect()
}

/// Matrix entries as the lane products read them: one value per lane, either stored per lane
/// (`[V<T, L>]`, interleaved) or shared by every lane ([`Splat`], broadcast on read) — the
/// law, estimator and allocation of a nominal design, and the plant of lanes on one variant,
/// are the same in every lane, and a shared copy is L times less memory to stream per step.
trait Entries<T: Real, const L: usize> {
    /// Entry `e` in every lane.
    fn entry(&self, e: usize) -> V<T, L>;
    /// Number of entries.
    fn count(&self) -> usize;
}

impl<T: Real, const L: usize> Entries<T, L> for [V<T, L>] {
    #[inline(always)]
    fn entry(&self, e: usize) -> V<T, L> {
        self[e]
    }
    fn count(&self) -> usize {
        self.len()
    }
}

/// Entries shared by every lane.
struct Splat<'a, T>(&'a [T]);

impl<T: Real, const L: usize> Entries<T, L> for Splat<'_, T> {
    #[inline(always)]
    fn entry(&self, e: usize) -> V<T, L> {
        [self.0[e]; L]
    }
    fn count(&self) -> usize {
        self.0.len()
    }
}

/// A matrix of the lanes' loops: shared when every lane's is the same bit for bit.
enum Coefs<T: Real, const L: usize> {
    Lanes(Vec<V<T, L>>),
    Shared(Vec<T>),
}

impl<T: Real, const L: usize> Coefs<T, L> {
    /// The matrix `get` of every lane's loop.
    fn of(loops: &[&LoopData; L], get: impl Fn(&LoopData) -> Vec<f64>) -> Self {
        let first = get(loops[0]);
        let same = loops.iter().all(|d| {
            std::ptr::eq(*d, loops[0])
                || get(d).iter().zip(&first).all(|(a, b)| a.to_bits() == b.to_bits())
        });
        if same {
            Coefs::Shared(first.iter().map(|&v| T::of(v)).collect())
        } else {
            let per: Vec<Vec<f64>> = loops.iter().map(|d| get(d)).collect();
            Coefs::Lanes(
                (0..first.len()).map(|i| std::array::from_fn(|l| T::of(per[l][i]))).collect(),
            )
        }
    }
}

/// Calls `$f` with the matrix `$m` as per-lane or shared entries (one monomorphic call each).
macro_rules! with_coefs {
    ($m:expr, |$e:ident| $body:expr) => {
        match $m {
            Coefs::Lanes(v) => {
                let $e = v.as_slice();
                $body
            }
            Coefs::Shared(v) => {
                let $e = &Splat(v.as_slice());
                $body
            }
        }
    };
}

/// The per-lane reference schedule: (time, state, value) in time order.
struct Steps {
    list: Vec<(f64, usize, f64)>,
    next: usize,
}

/// A `Qp` law's per-worker solver and the histogram its Clarabel calls are timed into.
pub struct LaneQp<'a> {
    /// Set up for the design every lane of the job is closed by.
    pub solver: &'a mut QpSolver,
    /// Wall times of the steps that called Clarabel.
    pub times: &'a mut SolveTimes,
}

/// Inputs of one block of `L` lanes (the lanes' loops and scenarios; a short block repeats
/// its last sample).
pub struct LaneJob<'a, const L: usize> {
    /// The plan (settings, signals, metrics).
    pub plan: &'a Plan,
    /// Per lane: the compiled loop.
    pub loops: [&'a LoopData; L],
    /// Per lane: the scenario.
    pub scenarios: [&'a Scenario; L],
    /// Per lane: its gust on the step grid, when the runner built it ([`GustTable`]; the
    /// same values as evaluating the gust, read instead).
    pub gusts: [Option<&'a Arc<GustTable>>; L],
    /// Lanes that are samples (1..=L); the others repeat the last of them.
    pub samples: usize,
    /// The solver of a `Qp` law (None for other laws; a `Qp` law without one holds its
    /// command, as the reference does).
    pub qp: Option<LaneQp<'a>>,
    /// Record lane 0's first n steps.
    pub record: Option<usize>,
    /// Keep the verdict tracks (false: leave them out, see [`run_samples_untracked`]; only
    /// for `Affine` and `Zero` laws without a recording).
    pub tracks: bool,
    /// Results per lane (filled by the kernel).
    pub out: Vec<SampleOutcome>,
    /// Lanes (of the samples) whose outcome needs the tracks ([`LaneTotals::needs_tracks`]),
    /// filled by the kernel. A run without tracks that finds every sample needing them
    /// stops early (their outcomes are then void); either way they must be run again with
    /// tracks.
    pub needs_tracks: Vec<usize>,
    /// Lane 0's histories, when recorded.
    pub trajectory: Option<Trajectory>,
}

/// A gust preview whose rule ([`preview_plan`]) is the same for every lane of a job: per
/// lane a gust with its table, on stations of the same channels and leads, with the same
/// hold.
struct LaneGusts<'a, const L: usize> {
    /// The stations' channels and leads (whole periods).
    leads: Vec<(usize, usize)>,
    /// Per lane: the gust and its table.
    gusts: [(&'a GustInput, &'a GustTable); L],
}

/// One gust station's values in every lane from the lanes' first held step on (see
/// [`station_tables`]).
type StationTable<T, const L: usize> = (usize, Vec<V<T, L>>);

/// Per gust station, where every lane with a gust has it tabulated ([`GustTable::held`]): the
/// steps from the lanes' first held one to their last, and each step's value in every lane as
/// the loop enters it, `T::of(0.0 + g)` (the plant's disturbance and the preview both start
/// from `0.0` in `f64` and add the station's gust), so `GustInput::at_step`'s value, read from
/// the lanes' tables in one pass each. Exactly 0 in a lane outside its own held steps (the
/// gust is 0 there) and in a lane without a gust. None for a station some lane evaluates step
/// by step.
fn station_tables<T: Real, const L: usize>(
    job: &LaneJob<'_, L>,
    stations: &[Vec<GustStation>],
) -> Vec<Option<StationTable<T, L>>> {
    let count = stations.iter().map(Vec::len).max().unwrap_or(0);
    let table = |si: usize| -> Option<StationTable<T, L>> {
        // Per lane with a gust: its held steps of the station (a lane without one stays 0).
        let mut held: [Option<(usize, &[f64])>; L] = [None; L];
        for (l, h) in held.iter_mut().enumerate() {
            if !stations[l].is_empty() {
                *h = Some(job.gusts[l]?.held(si)?);
            }
        }
        let first = held.iter().flatten().map(|h| h.0).min()?;
        let end = held.iter().flatten().map(|h| h.0 + h.1.len()).max()?;
        let mut values = vec![[T::ZERO; L]; end - first];
        for (l, h) in held.iter().enumerate() {
            let Some((start, g)) = h else { continue };
            for (v, &x) in values[start - first..].iter_mut().zip(*g) {
                v[l] = T::of(0.0 + x);
            }
        }
        Some((first, values))
    };
    (0..count).map(table).collect()
}

impl<'a, const L: usize> LaneGusts<'a, L> {
    /// The lanes' shared rule, if they have one, for `stations` (per lane) and controller
    /// periods of `period_s`.
    fn of(job: &LaneJob<'a, L>, stations: &[Vec<GustStation>], period_s: f64) -> Option<Self> {
        let leads_of = |l: usize| -> Vec<(usize, usize)> {
            stations[l].iter().map(|s| (s.channel, s.lead_periods(period_s))).collect()
        };
        let (leads, hold) = (leads_of(0), job.loops[0].preview_hold);
        let lane = |l: usize| {
            let same = job.loops[l].preview_hold == hold && leads_of(l) == leads;
            Some((job.scenarios[l].gust.as_ref().filter(|_| same)?, job.gusts[l]?.as_ref()))
        };
        let gusts: [_; L] = std::array::from_fn(lane);
        if gusts.iter().any(Option::is_none) {
            return None;
        }
        let gusts = gusts.map(|g| g.expect("every lane has one"));
        Some(LaneGusts { leads, gusts })
    }

    /// Station `si`'s gust at step `m` in every lane, as the preview enters it: one read of
    /// the job's [`station_tables`] where they hold the station, else one table lookup per
    /// lane.
    #[inline(always)]
    fn at<T: Real>(
        &self,
        tables: &[Option<StationTable<T, L>>],
        si: usize,
        m: usize,
        stations: &[Vec<GustStation>],
        dt: f64,
    ) -> V<T, L> {
        match &tables[si] {
            Some((first, values)) => {
                m.checked_sub(*first).and_then(|i| values.get(i)).copied().unwrap_or([T::ZERO; L])
            }
            None => lanes(|l| {
                let (g, table) = self.gusts[l];
                T::of(0.0 + g.at_step(table, si, &stations[l][si], m, dt))
            }),
        }
    }
}

/// Metric accumulators of one metric, per lane (the reference's `Acc`, interleaved).
struct Accs<T: Real, const L: usize> {
    peak: V<T, L>,
    peak_t: V<f64, L>,
    sum_sq: V<T, L>,
    max: V<T, L>,
    min: V<T, L>,
    first: V<T, L>,
    reference: V<T, L>,
    err_max: V<T, L>,
    err_min: V<T, L>,
    err_peak: V<T, L>,
    stepped: V<bool, L>,
    band_step: V<T, L>,
    last_out: V<i64, L>,
    exceed: V<u64, L>,
}

/// Verdict tracks of one signal, per lane (the reference's `Track`, interleaved).
struct Tracks<T: Real, const L: usize> {
    reference: V<T, L>,
    lo: V<T, L>,
    hi: V<T, L>,
    lo2: V<T, L>,
    hi2: V<T, L>,
    lo3: V<T, L>,
    hi3: V<T, L>,
    err2: V<T, L>,
    err3: V<T, L>,
    side: V<i8, L>,
    crossings: V<u32, L>,
}

/// Where a signal of the signal vector comes from in the loop state.
#[derive(Clone, Copy)]
enum SigSrc {
    Output(usize),
    Input(usize),
    Command(usize),
    Actuator(usize),
    ActuatorCommand(usize),
}

/// Which accumulators a metric kind reads (the others keep their initial values).
#[derive(Clone, Copy)]
struct Needs {
    peak: bool,
    sum_sq: bool,
    max_min: bool,
    error: bool,
    settle: bool,
}

impl Needs {
    fn of(kind: MetricKind) -> Self {
        use MetricKind as K;
        Needs {
            peak: matches!(kind, K::Peak | K::PeakTime),
            sum_sq: matches!(kind, K::Rms),
            max_min: matches!(kind, K::Max | K::Min),
            error: matches!(kind, K::Overshoot),
            settle: matches!(kind, K::SettlingTime),
        }
    }
}

/// One value per lane from `f(lane)`. A plain loop, not `std::array::from_fn`: that one is
/// not always inlined, and out of line it runs without the kernel's target features.
#[inline(always)]
fn lanes<T: Copy + Default, const L: usize>(mut f: impl FnMut(usize) -> T) -> V<T, L> {
    let mut out = [T::default(); L];
    for (l, o) in out.iter_mut().enumerate() {
        *o = f(l);
    }
    out
}

/// `field(items[i])[l] = f(l, field(items[i])[l])` for every lane, the new values written to
/// `items[i + zero]` with `zero` = 0 unknown to the compiler (see `zero` in [`run_lanes`]):
/// one accumulator per call, so the old and new values fit the registers.
#[inline(always)]
fn update<S, T: Copy + Default, const L: usize>(
    items: &mut [S],
    i: usize,
    zero: usize,
    field: impl Fn(&mut S) -> &mut V<T, L>,
    mut f: impl FnMut(usize, T) -> T,
) {
    let old = *field(&mut items[i]);
    let new = lanes(|l| f(l, old[l]));
    *field(&mut items[i + zero]) = new;
}

/// Where one verdict segment (S2 or S3) keeps its accumulators in a track.
struct Segment<T: Real, const L: usize> {
    lo: fn(&mut Tracks<T, L>) -> &mut V<T, L>,
    hi: fn(&mut Tracks<T, L>) -> &mut V<T, L>,
    err: fn(&mut Tracks<T, L>) -> &mut V<T, L>,
}

/// A segment's accumulators of track `i` for the value `v`: its extremes and its largest
/// distance from the reference (the reference's `Track::push`), written as [`update`] does.
#[inline(always)]
fn push_segment<T: Real, const L: usize>(
    tracks: &mut [Tracks<T, L>],
    i: usize,
    zero: usize,
    v: &V<T, L>,
    fields: Segment<T, L>,
) {
    let reference = tracks[i].reference;
    update(tracks, i, zero, fields.lo, |l, a| sel_min(a, v[l]));
    update(tracks, i, zero, fields.hi, |l, a| sel_max(a, v[l]));
    update(tracks, i, zero, fields.err, |l, a| sel_max(a, (v[l] - reference[l]).abs()));
}

#[inline(always)]
fn sel_max<T: Real>(a: T, b: T) -> T {
    if b > a { b } else { a }
}

#[inline(always)]
fn sel_min<T: Real>(a: T, b: T) -> T {
    if b < a { b } else { a }
}

/// out\[i\] = c\[i\] + Σ_j m\[i·n + j\] z\[j\], folded in column order, per lane, where z is
/// the concatenation of `parts` (read in place: no stacked copy). Four rows advance together
/// (four independent add chains hide the add latency); each row's sum keeps the reference's
/// order, so the result is the same bit for bit.
#[inline(always)]
fn affine_parts<T: Real, const L: usize, M: Entries<T, L> + ?Sized>(
    m: &M,
    parts: &[&[V<T, L>]],
    c: Option<&[V<T, L>]>,
    out: &mut [V<T, L>],
) {
    let n: usize = parts.iter().map(|p| p.len()).sum();
    debug_assert!(m.count() >= out.len() * n);
    let init = |i: usize| c.map_or([T::ZERO; L], |c| c[i]);
    let rows = out.len();
    let mut i = 0;
    while i + 4 <= rows {
        let mut acc = [init(i), init(i + 1), init(i + 2), init(i + 3)];
        let mut off = 0;
        for part in parts {
            for (j, zj) in part.iter().enumerate() {
                for (r, a) in acc.iter_mut().enumerate() {
                    let mij = m.entry((i + r) * n + off + j);
                    for l in 0..L {
                        a[l] = a[l].add_mul(mij[l], zj[l]);
                    }
                }
            }
            off += part.len();
        }
        out[i..i + 4].copy_from_slice(&acc);
        i += 4;
    }
    for (i, o) in out.iter_mut().enumerate().skip(i) {
        let mut acc = init(i);
        let mut off = 0;
        for part in parts {
            for (j, zj) in part.iter().enumerate() {
                let mij = m.entry(i * n + off + j);
                for l in 0..L {
                    acc[l] = acc[l].add_mul(mij[l], zj[l]);
                }
            }
            off += part.len();
        }
        *o = acc;
    }
}

/// [`affine_parts`] of one vector.
#[inline(always)]
fn affine_lanes<T: Real, const L: usize, M: Entries<T, L> + ?Sized>(
    m: &M,
    z: &[V<T, L>],
    c: Option<&[V<T, L>]>,
    out: &mut [V<T, L>],
) {
    affine_parts(m, &[z], c, out);
}

/// The terms of a product `c + M z` that can be nonzero, per row in column order, as
/// (entry of M, part of z, index in the part). A term is left out only where its product is
/// ±0 in every lane: M's entry is 0 in every lane and the vector element is known finite
/// (`finite[part]`), or the whole part is known to be 0 this step (`zero[part]`; M is
/// finite). Leaving out ±0 terms keeps the fold bit for bit: it starts from +0 or from a
/// constant that is not −0 (`LoopData` stores +0 for a zero constant), adding ±0 to a nonzero
/// sum leaves it unchanged, and a fold from +0 never reaches −0 (x + (−x) is +0), so the
/// partial sums of the full and the shortened folds agree at every term both contain.
struct Terms {
    rows: Vec<Vec<(u32, u16, u16)>>,
}

impl Terms {
    fn new<T: Real, const L: usize, M: Entries<T, L> + ?Sized>(
        m: &M,
        lens: &[usize],
        finite: &[bool],
        zero: &[bool],
    ) -> Self {
        let n: usize = lens.iter().sum();
        let rows = m.count().checked_div(n).unwrap_or(0);
        let rows = (0..rows)
            .map(|i| {
                let mut row = Vec::new();
                let mut col = 0;
                for (p, &len) in lens.iter().enumerate() {
                    for j in 0..len {
                        let e = i * n + col + j;
                        #[allow(clippy::float_cmp, reason = "an exact zero entry")]
                        let all_zero = m.entry(e).iter().all(|v| v.f64() == 0.0);
                        if !(zero[p] || (finite[p] && all_zero)) {
                            row.push((e as u32, p as u16, j as u16));
                        }
                    }
                    col += len;
                }
                row
            })
            .collect();
        Terms { rows }
    }

    /// Number of terms (for tests and the flop count).
    #[cfg(test)]
    fn len(&self) -> usize {
        self.rows.iter().map(Vec::len).sum()
    }
}

/// out\[i\] = c\[i\] + Σ m\[e\] z\[p\]\[j\] over the row's [`Terms`], per lane.
#[inline(always)]
fn affine_terms<T: Real, const L: usize, M: Entries<T, L> + ?Sized>(
    terms: &Terms,
    m: &M,
    parts: &[&[V<T, L>]],
    c: Option<&[V<T, L>]>,
    out: &mut [V<T, L>],
) {
    for (i, (row, o)) in terms.rows.iter().zip(out.iter_mut()).enumerate() {
        let mut acc = c.map_or([T::ZERO; L], |c| c[i]);
        for &(e, p, j) in row {
            let (mij, zj) = (m.entry(e as usize), &parts[p as usize][j as usize]);
            for l in 0..L {
                acc[l] = acc[l].add_mul(mij[l], zj[l]);
            }
        }
        *o = acc;
    }
}

/// The most rows of a shared matrix's [`Terms`] advanced together by [`affine_tiles`]
/// (each element type's own height is [`Real::TILE_ROWS`]).
const MAX_TILE_ROWS: usize = 6;

/// One column of a tile: its element's index in the workspace and the tile's rows' entries
/// (the first [`Real::TILE_ROWS`] used).
type TileColumn<T> = (u32, [T; MAX_TILE_ROWS]);

/// A shared matrix's [`Terms`] cut into tiles of [`Real::TILE_ROWS`] rows, for
/// [`affine_tiles`]:
/// per tile the union of its rows' terms in column order, each as the index of its element in
/// the kernel's workspace (part p's element j at `at[p] + j`: the product's parts are read
/// where they live, never gathered into one vector), with the tile's entries of that column
/// packed beside it (0 for a row that does
/// not have the term; a last tile may be short). A row's fold then runs over more
/// terms than its own, but every added term is an exact 0 times an element its part's
/// `finite` flag vouches for (a part `Terms` drops whole is dropped from the union too, and
/// a part not known finite keeps every entry in every row), so each added product is ±0 and
/// the fold is the same bit for bit (the argument of [`Terms`]).
struct Tiles<T> {
    /// Per tile: its first row and its columns.
    tiles: Vec<(usize, Vec<TileColumn<T>>)>,
    /// Rows of the product.
    rows: usize,
}

impl<T: Real> Tiles<T> {
    fn new(terms: &Terms, m: &[T], lens: &[usize], at: &[usize]) -> Self {
        let n: usize = lens.iter().sum();
        let rows = terms.rows.len();
        let tiles = (0..rows)
            .step_by(T::TILE_ROWS)
            .map(|row0| {
                let end = (row0 + T::TILE_ROWS).min(rows);
                // A term's column (its index in [part 0; part 1; …], the fold's order) and
                // where its element lives.
                let mut cols: Vec<(usize, usize)> = terms.rows[row0..end]
                    .iter()
                    .flatten()
                    .map(|&(e, p, j)| (e as usize % n, at[p as usize] + j as usize))
                    .collect();
                cols.sort_unstable();
                cols.dedup();
                let packed = cols
                    .iter()
                    .map(|&(col, slot)| {
                        let entries = std::array::from_fn(|r| {
                            let row = row0 + r;
                            if row < end { m[row * n + col] } else { T::ZERO }
                        });
                        (slot as u32, entries)
                    })
                    .collect();
                (row0, packed)
            })
            .collect();
        Tiles { tiles, rows }
    }
}

/// The first `R` rows of a tile: each row's sum in its own accumulator, one element of z
/// loaded per column.
#[inline(always)]
fn fold_tile<T: Real, const L: usize, const R: usize>(
    cols: &[TileColumn<T>],
    z: &[V<T, L>],
    acc: &mut [V<T, L>; MAX_TILE_ROWS],
) {
    for (zi, m) in cols {
        let zj = &z[*zi as usize];
        for r in 0..R {
            axpy(&mut acc[r], m[r], zj);
        }
    }
}

/// One tile of `R` rows, out\[r\] = c\[r\] + Σ m\[r\] z\[col\] over its columns: the sums in
/// a local array of constant size (read from `c`, written to `out` by constant-size copies,
/// no library call), two columns per pass, each row still adding its terms in column order
/// (see [`Real::PAIRED_TILES`]).
#[inline(always)]
fn fold_tile_pairs<T: Real, const L: usize, const R: usize>(
    cols: &[TileColumn<T>],
    z: &[V<T, L>],
    c: Option<&[V<T, L>]>,
    out: &mut [V<T, L>],
) {
    let mut a: [V<T, L>; R] = match c {
        Some(c) => std::array::from_fn(|r| c[r]),
        None => [[T::ZERO; L]; R],
    };
    let mut pairs = cols.chunks_exact(2);
    for pair in &mut pairs {
        let (z0, z1) = (&z[pair[0].0 as usize], &z[pair[1].0 as usize]);
        for r in 0..R {
            axpy(&mut a[r], pair[0].1[r], z0);
            axpy(&mut a[r], pair[1].1[r], z1);
        }
    }
    for (zi, m) in pairs.remainder() {
        let zj = &z[*zi as usize];
        for r in 0..R {
            axpy(&mut a[r], m[r], zj);
        }
    }
    out[..R].copy_from_slice(&a);
}

/// Whether every element of `v` is finite in every lane: Σ 0·v_i from +0 is +0 exactly
/// then, and NaN once some element is ±∞ or NaN (one multiply-add per element, no branch).
#[inline(always)]
fn finite_lanes<T: Real, const L: usize>(v: &[V<T, L>]) -> bool {
    let mut s: V<T, L> = [T::ZERO; L];
    for vi in v {
        for l in 0..L {
            s[l] = s[l] + T::ZERO * vi[l];
        }
    }
    #[allow(clippy::float_cmp, reason = "exactly +0 or NaN")]
    s.iter().all(|&x| x.f64() == 0.0)
}

/// a += m z, per lane.
#[inline(always)]
fn axpy<T: Real, const L: usize>(a: &mut V<T, L>, m: T, z: &V<T, L>) {
    for l in 0..L {
        a[l] = a[l].add_mul(m, z[l]);
    }
}

/// out\[i\] = c\[i\] + Σ m\[i, col\] z\[col\] over a shared matrix's [`Tiles`], per lane: the
/// rows of a tile advance together (independent add chains, each entry broadcast, each
/// element of z loaded once per tile), each row's sum in column order as [`affine_terms`]
/// folds it. `z` is the workspace the tiles index.
#[inline(always)]
fn affine_tiles<T: Real, const L: usize>(
    tiles: &Tiles<T>,
    z: &[V<T, L>],
    c: Option<&[V<T, L>]>,
    out: &mut [V<T, L>],
) {
    debug_assert_eq!(out.len(), tiles.rows);
    for (row0, cols) in &tiles.tiles {
        let row0 = *row0;
        let rows = (tiles.rows - row0).min(T::TILE_ROWS);
        // One loop per tile height (the last tile may be short).
        if T::PAIRED_TILES {
            let (c, out) = (c.map(|c| &c[row0..]), &mut out[row0..]);
            match rows {
                6 => fold_tile_pairs::<T, L, 6>(cols, z, c, out),
                5 => fold_tile_pairs::<T, L, 5>(cols, z, c, out),
                4 => fold_tile_pairs::<T, L, 4>(cols, z, c, out),
                3 => fold_tile_pairs::<T, L, 3>(cols, z, c, out),
                2 => fold_tile_pairs::<T, L, 2>(cols, z, c, out),
                _ => fold_tile_pairs::<T, L, 1>(cols, z, c, out),
            }
            continue;
        }
        let mut acc: [V<T, L>; MAX_TILE_ROWS] = [[T::ZERO; L]; MAX_TILE_ROWS];
        if let Some(c) = c {
            acc[..rows].copy_from_slice(&c[row0..row0 + rows]);
        }
        match rows {
            4 => fold_tile::<T, L, 4>(cols, z, &mut acc),
            3 => fold_tile::<T, L, 3>(cols, z, &mut acc),
            2 => fold_tile::<T, L, 2>(cols, z, &mut acc),
            _ => fold_tile::<T, L, 1>(cols, z, &mut acc),
        }
        out[row0..row0 + rows].copy_from_slice(&acc[..rows]);
    }
}

/// The tiles of a product's terms when its matrix is shared by the lanes and the lanes are
/// narrow enough ([`PLANT_LANES_F64`], [`PLANT_LANES_F32`]: 64 bytes) for a tile's
/// [`Real::TILE_ROWS`] sums to stay in registers; wider lanes fold row by row. The parts live
/// in the workspace at `at` ([`Tiles::new`]).
fn shared_tiles<T: Real, const L: usize>(
    m: &Coefs<T, L>,
    terms: &Terms,
    lens: &[usize],
    at: &[usize],
) -> Option<Tiles<T>> {
    match m {
        Coefs::Shared(v) if L * std::mem::size_of::<T>() <= 64 => {
            Some(Tiles::new(terms, v, lens, at))
        }
        _ => None,
    }
}

/// Every term of a dense product over parts of lengths `lens`, tiled when its matrix is
/// shared (products whose vector is not known finite, folded in full as the reference does).
fn dense_tiles<T: Real, const L: usize>(
    m: &Coefs<T, L>,
    lens: &[usize],
    at: &[usize],
) -> Option<Tiles<T>> {
    let Coefs::Shared(v) = m else { return None };
    let none = vec![false; lens.len()];
    shared_tiles(m, &Terms::new::<T, L, _>(&Splat(v), lens, &none, &none), lens, at)
}

/// A vector's place in the kernel's workspace: `len` elements from `at`.
#[derive(Debug, Clone, Copy)]
struct Slot {
    at: usize,
    len: usize,
}

impl Slot {
    /// Slots of lengths `lens`, one after the other from 0.
    fn packed<const N: usize>(lens: [usize; N]) -> [Slot; N] {
        let mut at = 0;
        lens.map(|len| {
            let s = Slot { at, len };
            at += len;
            s
        })
    }

    /// One past the last element.
    fn end(self) -> usize {
        self.at + self.len
    }

    #[inline(always)]
    fn of<E>(self, ws: &[E]) -> &[E] {
        &ws[self.at..self.end()]
    }

    #[inline(always)]
    fn of_mut<E>(self, ws: &mut [E]) -> &mut [E] {
        &mut ws[self.at..self.end()]
    }
}

/// The `f64` buffers of a `Qp` law's per-lane solves.
struct QpScratch {
    /// θ = [x̂; x_ref; w; u_prev; preview; committed] of one lane.
    theta: DVector<f64>,
    /// The lane's moves: its previous command (once per move) in, the solver's out
    /// (untouched on failure).
    u: DVector<f64>,
    /// Per lane.
    counters: Vec<QpCounters>,
    /// Per lane: its warm start (the reference keeps one per sample too).
    warm: Vec<WarmStart>,
}

/// One solve of a `Qp` law: per live sample lane, lane 0 first, θ in `f64` as the reference
/// assembles it (`T` → `f64` is exact), the solve, the moves back to the lane (a failed
/// solve leaves `u` as it was: the lane holds its previous command), the counters
/// and the Clarabel call times as the reference counts them. Lanes past `samples` repeat
/// the last sample and take its command, so they stay its exact copies without a solve of
/// their own (which would be counted twice in the times). Kept out of line: scalar solver
/// work has no place in the vector flavours of the kernel.
#[inline(never)]
#[allow(clippy::too_many_arguments, reason = "the loop state one tick reads and writes")]
fn qp_tick<T: Real, const L: usize>(
    qp: &mut LaneQp<'_>,
    scratch: &mut QpScratch,
    samples: usize,
    alive: &V<bool, L>,
    est: &[V<T, L>],
    x_ref: &[V<T, L>],
    w: &[V<T, L>],
    u_hold: &[V<T, L>],
    extra: [&[V<T, L>]; 2],
    moves: &mut [V<T, L>],
) {
    let (nx, nw, nu) = (x_ref.len(), w.len(), u_hold.len());
    let QpScratch { theta, u, counters, warm } = scratch;
    for l in 0..samples {
        if !alive[l] {
            continue;
        }
        for i in 0..nx {
            theta[i] = est[i][l].f64();
            theta[nx + i] = x_ref[i][l].f64();
        }
        for i in 0..nw {
            theta[2 * nx + i] = w[i][l].f64();
        }
        for (j, uj) in u_hold.iter().enumerate() {
            theta[2 * nx + nw + j] = uj[l].f64();
        }
        for (i, v) in extra.iter().flat_map(|b| b.iter()).enumerate() {
            theta[2 * nx + nw + nu + i] = v[l].f64();
        }
        for (i, ui) in u.iter_mut().enumerate() {
            *ui = u_hold[i % nu][l].f64();
        }
        let r = qp.solver.solve_warm(theta, u, &mut warm[l]);
        counters[l].add(&r);
        // The histograms time Clarabel calls (with their polish) and warm steps, not the
        // shortcut's matrix-vector products.
        qp.times.record(&r);
        for (i, mi) in moves.iter_mut().enumerate() {
            mi[l] = T::of(u[i]);
        }
    }
    for mi in moves.iter_mut() {
        for l in samples..L {
            mi[l] = mi[samples - 1];
        }
    }
}

/// The kernel: runs the job's lanes for the whole window.
#[inline(always)]
fn run_lanes<T: Real, const L: usize>(job: &mut LaneJob<'_, L>) {
    let plan = job.plan;
    let set = &plan.settings;
    let vs = &set.verdict;
    let ld0 = job.loops[0];
    let (nx, nu, nw, ny, na) = (ld0.nx, ld0.nu, ld0.nw, ld0.ny, ld0.na);
    let nz = nx + nu + nw;
    let dt = set.dt_s;
    let steps = set.steps;
    let delay = ld0.delay_steps;
    let period = ld0.period_steps;
    let mixer = ld0.mixer;
    let zero_law = matches!(ld0.law, LoopLaw::Zero);
    let qp_law = matches!(ld0.law, LoopLaw::Qp(_));
    let keep_tracks = job.tracks || qp_law || job.record.is_some();
    let mut qp = job.qp.take();
    let samples = job.samples.clamp(1, L);
    let kalman = ld0.kalman.as_ref();
    let measured: Vec<usize> = kalman.map_or(Vec::new(), |k| k.measured.clone());
    let nm = measured.len();
    let reference_inputs = ld0.reference_inputs.clone();

    // Per-lane data.
    // [x_next; y] = [A | B | Bw; C | D | Dw] [x; u; w] in one product (both read the same
    // vector; more rows per pass), with only the output rows something reads (a metric, the
    // estimator, the recording).
    let y_rows: Vec<usize> = (0..ny)
        .filter(|&i| {
            job.record.is_some()
                || measured.contains(&i)
                || plan.metrics.iter().any(|m| m.signal == i)
        })
        .collect();
    // Shared by all lanes when they are on one variant (Coefs::of compares bit for bit).
    let m_xy: Coefs<T, L> = Coefs::of(&job.loops, |d| {
        let mut m = d.m_x.clone();
        m.extend(y_rows.iter().flat_map(|&i| d.m_y[i * nz..(i + 1) * nz].iter().copied()));
        m
    });
    let mut xy: Vec<V<T, L>> = vec![[T::ZERO; L]; nx + y_rows.len()];
    // The workspace: every vector a product reads, each in its own slot, read where it
    // lives (the tiles index the workspace; the parts of a row-by-row product are its slots),
    // so no product gathers its vector. θ's blocks: x̂ (x without an estimator), x_ref, w,
    // u_prev, then the preview and the committed moves (empty without them).
    let lay = ld0.layout;
    let (du, moves) = (lay.committed, lay.moves());
    let nxe = if kalman.is_some() { nx } else { 0 };
    let [sx, su_plant, sw, sxe, su_est, sx_ref, su_hold, spreview, scommitted] =
        Slot::packed([nx, nu, nw, nxe, nu, nx, nu, lay.preview * nw, du * nu]);
    let mut ws: Vec<V<T, L>> = vec![[T::ZERO; L]; scommitted.end()];
    let sest = if kalman.is_some() { sxe } else { sx };
    const EMPTY: &[f64] = &[];
    let k_law: Coefs<T, L> = Coefs::of(&job.loops, |d| match &d.law {
        LoopLaw::Affine { k, .. } => k.clone(),
        _ => Vec::new(),
    });
    let k0: Vec<V<T, L>> = interleave(&job.loops, |d| match &d.law {
        LoopLaw::Affine { k0, .. } => &k0[..],
        _ => EMPTY,
    });
    // The terms of the plant and law products that can be nonzero, with and without w (w is
    // exactly 0 on steps without gust, turbulence or reference inputs).
    let kalman_free = kalman.is_none();
    let plant_parts = [nx, nu, nw];
    let plant_finite = [true, false, true];
    let (plant_terms, plant_terms_quiet) = with_coefs!(&m_xy, |m| (
        Terms::new::<T, L, _>(m, &plant_parts, &plant_finite, &[false, false, false]),
        Terms::new::<T, L, _>(m, &plant_parts, &plant_finite, &[false, false, true])
    ));
    // Lanes on one plant: its product tiled (more rows per pass over z).
    let plant_at = [sx.at, su_plant.at, sw.at];
    let plant_tiles = shared_tiles(&m_xy, &plant_terms, &plant_parts, &plant_at).zip(shared_tiles(
        &m_xy,
        &plant_terms_quiet,
        &plant_parts,
        &plant_at,
    ));
    // The preview is the gust ahead, nonzero before w is: never dropped. x_ref starts at 0
    // and changes only at a reference step: without any in the block it is 0 at every step
    // (every GLA study), and its part is dropped.
    let law_parts = [nx, nx, nw, nu, lay.preview * nw, du * nu];
    let law_finite = [kalman_free, true, true, false, true, false];
    let no_reference = job.scenarios.iter().all(|s| s.reference.is_empty());
    // The parts known 0: x_ref without reference steps, and w on a quiet step.
    let law_zero = |quiet: bool| [false, no_reference, quiet, false, false, false];
    let (law_terms, law_terms_quiet) = with_coefs!(&k_law, |m| (
        Terms::new::<T, L, _>(m, &law_parts, &law_finite, &law_zero(false)),
        Terms::new::<T, L, _>(m, &law_parts, &law_finite, &law_zero(true))
    ));
    let law_slots = [sest, sx_ref, sw, su_hold, spreview, scommitted];
    let law_at = law_slots.map(|s| s.at);
    let law_tiles = shared_tiles(&k_law, &law_terms, &law_parts, &law_at).zip(shared_tiles(
        &k_law,
        &law_terms_quiet,
        &law_parts,
        &law_at,
    ));
    let kal = |get: fn(&super::super::loop_data::LoopKalman) -> &Vec<f64>| {
        Coefs::<T, L>::of(&job.loops, move |d| {
            d.kalman.as_ref().map_or(Vec::new(), |k| get(k).clone())
        })
    };
    let ke_x = kal(|k| &k.m_x);
    let ke_y = kal(|k| &k.m_y);
    let ke_l = kal(|k| &k.l);
    let est_at = [sxe.at, su_est.at, sw.at];
    let ke_y_tiles = dense_tiles(&ke_y, &plant_parts, &est_at);
    // The predictor's update in full, tiled: only for a step where x̂ is not finite in some
    // lane, so built when one first comes.
    let mut ke_x_dense: Option<Option<Tiles<T>>> = None;
    // The predictor's state update on a step where x̂ is finite in every lane leaves out the
    // entries that are zero in every lane (in modal coordinates its state matrix is block
    // diagonal, see `LoopKalman`); x̂ is not one of the tested states, so the kernel checks
    // it first and folds in full when it is not finite, as the reference does.
    let ke_x_terms = with_coefs!(&ke_x, |m| Terms::new::<T, L, _>(
        m,
        &plant_parts,
        &[true, false, true],
        &[false, false, false]
    ));
    let ke_x_tiles = shared_tiles(&ke_x, &ke_x_terms, &plant_parts, &est_at);
    let ke_l_tiles = dense_tiles(&ke_l, &[nm], &[0]);
    let alloc: Coefs<T, L> = Coefs::of(&job.loops, |d| d.alloc.clone());
    let alloc_trim: Vec<V<T, L>> = interleave(&job.loops, |d| &d.alloc_trim);
    let design_lower: Vec<V<T, L>> = interleave(&job.loops, |d| &d.design_lower);
    let design_upper: Vec<V<T, L>> = interleave(&job.loops, |d| &d.design_upper);
    let lower: Vec<V<T, L>> = interleave(&job.loops, |d| &d.lower);
    let upper: Vec<V<T, L>> = interleave(&job.loops, |d| &d.upper);
    let back: Coefs<T, L> = Coefs::of(&job.loops, |d| d.back.clone());
    let trim: Vec<V<T, L>> = interleave(&job.loops, |d| &d.trim);
    // Rate step and limit tolerance in f64 as the reference forms them, then rounded. Without
    // a rate limit the step is +∞: the clamp to [a − ∞, a + ∞] changes nothing, as the
    // reference's skipped clamp (no branch in the lane loop).
    let rate_step: Vec<V<T, L>> = (0..na)
        .map(|j| {
            std::array::from_fn(|l| {
                let step = job.loops[l].rate_per_s[j] * dt;
                T::of(if step.is_finite() { step } else { f64::INFINITY })
            })
        })
        .collect();
    let tols: Vec<Vec<f64>> = job
        .loops
        .iter()
        .map(|d| limit_tolerances(&d.lower, &d.upper, set.limit_tolerance))
        .collect();
    let limit_tol: Vec<V<T, L>> =
        (0..na).map(|j| std::array::from_fn(|l| T::of(tols[l][j]))).collect();
    // The reference's `clip_scale` without a branch: the largest finite |position limit|, and
    // the rate window's edge |a| + step weighted by whether the rate limit is finite (1 or 0;
    // the step itself 0 then, not +∞).
    let scales: Vec<Vec<f64>> =
        job.loops.iter().map(|d| limit_scales(&d.lower, &d.upper)).collect();
    let limit_scale: Vec<V<T, L>> =
        (0..na).map(|j| std::array::from_fn(|l| T::of(scales[l][j]))).collect();
    let rate_on: Vec<V<T, L>> = (0..na)
        .map(|j| {
            std::array::from_fn(|l| {
                T::of(if (job.loops[l].rate_per_s[j] * dt).is_finite() { 1.0 } else { 0.0 })
            })
        })
        .collect();
    let rate_fin: Vec<V<T, L>> = (0..na)
        .map(|j| {
            std::array::from_fn(|l| {
                let step = job.loops[l].rate_per_s[j] * dt;
                T::of(if step.is_finite() { step } else { 0.0 })
            })
        })
        .collect();
    let rho: V<f64, L> = std::array::from_fn(|l| job.loops[l].rho);

    // Per-lane scenario.
    // x starts at x0 and x̂ at the predictor's start for it; everything else in the workspace
    // at 0.
    for (i, v) in sx.of_mut(&mut ws).iter_mut().enumerate() {
        *v = std::array::from_fn(|l| T::of(job.scenarios[l].x0[i]));
    }
    if kalman.is_some() {
        let starts: Vec<Vec<f64>> = (0..L)
            .map(|l| {
                let kf =
                    job.loops[l].kalman.as_ref().expect("every lane has the block's estimator");
                kf.start(job.scenarios[l].x0.as_slice())
            })
            .collect();
        for (i, v) in sxe.of_mut(&mut ws).iter_mut().enumerate() {
            *v = std::array::from_fn(|l| T::of(starts[l][i]));
        }
    }
    let mut steps_of: Vec<Steps> = job
        .scenarios
        .iter()
        .map(|s| Steps {
            list: s.reference.iter().map(|r| (r.time_s, r.state, r.value)).collect(),
            next: 0,
        })
        .collect();
    // Per lane: the turbulence, its stations on the lane's variant and its field (f64).
    let turb: Vec<Option<&TurbulenceInput>> =
        job.scenarios.iter().map(|s| s.turbulence.as_ref()).collect();
    let turb_stations: Vec<Vec<TurbulenceStation>> = (0..L)
        .map(|l| turb[l].map_or(Vec::new(), |tb| tb.stations(&job.loops[l].field, set.dt_s)))
        .collect();
    let mut turb_field: Vec<Option<TurbulenceField>> =
        (0..L).map(|l| turb[l].map(|tb| TurbulenceField::new(tb, &turb_stations[l]))).collect();
    let final_ref: Vec<Vec<f64>> =
        job.scenarios.iter().map(|s| s.final_reference(nx).iter().copied().collect()).collect();

    // Loop state.
    let mut qp_scratch = QpScratch {
        theta: DVector::zeros(lay.len()),
        u: DVector::zeros(moves * nu),
        counters: vec![QpCounters::default(); L],
        warm: vec![WarmStart::default(); L],
    };
    // The moves of the last solve (one per period), the commands of the last du periods, the
    // estimator's input, and the preview (per lane in f64 as the reference forms it).
    let mut u_new: Vec<V<T, L>> = vec![[T::ZERO; L]; moves * nu];
    let mut preview_f64 = vec![0.0f64; lay.preview * nw];
    let mut memos: Vec<PreviewMemo> =
        (0..L).map(|l| PreviewMemo::reading(job.gusts[l].cloned())).collect();
    let mut held_f64 = vec![0.0f64; nw];
    let mut a_cmd: Vec<V<T, L>> = vec![[T::ZERO; L]; na];
    let mut a: Vec<V<T, L>> = trim.clone();
    let mut a_dev: Vec<V<T, L>> = vec![[T::ZERO; L]; na];
    let mut u_app: Vec<V<T, L>> = vec![[T::ZERO; L]; nu];
    let mut fifo: Vec<Vec<V<T, L>>> = vec![vec![[T::ZERO; L]; nu]; delay];
    let mut fifo_pos = 0usize;
    let mut y: Vec<V<T, L>> = vec![[T::ZERO; L]; ny];
    let mut innov: Vec<V<T, L>> = vec![[T::ZERO; L]; nm];
    let mut pred: Vec<V<T, L>> = vec![[T::ZERO; L]; nm];
    let mut xe_pred: Vec<V<T, L>> = vec![[T::ZERO; L]; if kalman.is_some() { nx } else { 0 }];
    let nsig = plan.signals.len();
    let mut sig: Vec<V<T, L>> = vec![[T::ZERO; L]; nsig];
    let mut sat: Vec<V<u64, L>> = vec![[0; L]; na];
    let mut any_sat: V<u64, L> = [0; L];
    let mut at_lim: Vec<V<u64, L>> = vec![[0; L]; na];
    let mut any_at: V<u64, L> = [0; L];
    let mut limited: V<bool, L> = [false; L];
    let (io, co, ao) =
        (plan.signals.input_offset(), plan.signals.cmd_offset(), plan.signals.actuator_offset());
    let n_act_sig = plan.signals.actuators;
    // The signals something reads (a metric, or every one when recording), and where each
    // comes from; the others are never written.
    let read = |i: usize| job.record.is_some() || plan.metrics.iter().any(|m| m.signal == i);
    let mut sig_src: Vec<(usize, SigSrc)> = Vec::new();
    sig_src.extend((0..ny).map(|j| (j, SigSrc::Output(j))));
    sig_src.extend((0..nu).map(|j| (io + j, SigSrc::Input(j))));
    sig_src.extend((0..nu).map(|j| (co + j, SigSrc::Command(j))));
    if n_act_sig > 0 {
        sig_src.extend((0..na).map(|j| (ao + j, SigSrc::Actuator(j))));
        sig_src.extend((0..na).map(|j| (ao + na + j, SigSrc::ActuatorCommand(j))));
    }
    sig_src.retain(|&(i, _)| read(i));
    let need_extremes = n_act_sig > 0 && (0..4).any(|e| read(plan.signals.extremes_offset() + e));
    let ex = plan.signals.excess_index();
    let need_excess = read(ex);

    // Metrics.
    let y_ref: Vec<V<T, L>> = (0..ny)
        .map(|i| {
            std::array::from_fn(|l| {
                let row = &job.loops[l].m_y[i * nz..i * nz + nx];
                T::of(super::closed_loop::dot_from(0.0, row, &final_ref[l]))
            })
        })
        .collect();
    let mut accs: Vec<Accs<T, L>> = plan
        .metrics
        .iter()
        .map(|m| {
            let reference =
                if plan.signals.is_output(m.signal) { y_ref[m.signal] } else { [T::ZERO; L] };
            Accs {
                peak: [T::ZERO; L],
                peak_t: [0.0; L],
                sum_sq: [T::ZERO; L],
                max: [T::of(f64::NEG_INFINITY); L],
                min: [T::of(f64::INFINITY); L],
                first: [T::ZERO; L],
                reference,
                err_max: [T::of(f64::NEG_INFINITY); L],
                err_min: [T::of(f64::INFINITY); L],
                err_peak: [T::ZERO; L],
                stepped: [false; L],
                band_step: [T::ZERO; L],
                last_out: [-1; L],
                exceed: [0; L],
            }
        })
        .collect();
    let needs: Vec<Needs> = plan.metrics.iter().map(|m| Needs::of(m.kind)).collect();
    let limits: Vec<Option<(T, T)>> =
        plan.metrics.iter().map(|m| m.limits.map(|(lo, hi)| (T::of(lo), T::of(hi)))).collect();

    // Verdict.
    let segments = Segments::new(steps, vs.settle_window);
    let mut tracks: Vec<Tracks<T, L>> = (0..nx + na)
        .map(|i| Tracks {
            reference: std::array::from_fn(|l| {
                T::of(if i < nx { final_ref[l][i] } else { job.loops[l].alloc_trim[i - nx] })
            }),
            lo: [T::of(f64::INFINITY); L],
            hi: [T::of(f64::NEG_INFINITY); L],
            lo2: [T::of(f64::INFINITY); L],
            hi2: [T::of(f64::NEG_INFINITY); L],
            lo3: [T::of(f64::INFINITY); L],
            hi3: [T::of(f64::NEG_INFINITY); L],
            err2: [T::ZERO; L],
            err3: [T::ZERO; L],
            side: [0; L],
            crossings: [0; L],
        })
        .collect();
    let window_s = vs.settle_window * steps as f64 * dt;
    let scale_until: V<usize, L> = std::array::from_fn(|l| {
        (((job.scenarios[l].excitation_end_s(&job.loops[l].field) + window_s) / dt).ceil() as usize)
            .min(steps.saturating_sub(1))
    });
    // Two slots: read from 0, written to `zero` (0; see `zero`), so the bounds check does not
    // tell the compiler the slots are one.
    let sigma0: V<T, L> = std::array::from_fn(|l| {
        let s = job.scenarios[l];
        T::of(
            s.x0.iter()
                .chain(s.reference.iter().map(|st| &st.value))
                .fold(0.0f64, |m, v| m.max(v.abs())),
        )
    });
    let mut sigma: [V<T, L>; 2] = [sigma0; 2];
    let mut scale_limit: V<T, L> = [T::of(f64::INFINITY); L];
    let factor = T::of(vs.divergence_factor);
    let bound = T::of(vs.divergence_bound);
    let bound_ok = if bound < T::MAX { bound } else { T::MAX };
    let scale_first = scale_until.iter().copied().min().unwrap_or(0);
    let scale_last = scale_until.iter().copied().max().unwrap_or(0);
    let mut stopped: Vec<Option<(Reason, f64, Option<usize>)>> = vec![None; L];
    let mut alive: V<bool, L> = [true; L];
    let mut recorder = job.record.map(|n| Recorder::new(nsig, n.min(steps)));
    let mut row0 = vec![0.0f64; nsig];
    let mut count = 0u64;
    // 0, unknown to the compiler. The accumulators are read at index i and written back at
    // i + zero: LLVM 22 folds "load p, per-lane select, store p" into a masked store
    // (`vmaskmovpd`), which AMD Zen microcodes (llvm/llvm-project#213195, fixed after LLVM
    // 22). Different address expressions keep it a plain load, min/max or blend, and store.
    let zero = std::hint::black_box(0usize);
    // A run without tracks stopped because every sample needs them.
    let mut untracked_void = false;
    let persistent: V<bool, L> = lanes(|l| job.scenarios[l].persistent());

    // Per-lane work that most steps skip: the earliest pending reference step of any lane,
    // the steps where some lane's gust can be non-zero (outside them it is exactly 0, as `w`
    // is reset), whether any lane has turbulence, whether any lane has stopped.
    let pending = |steps_of: &[Steps]| {
        steps_of
            .iter()
            .filter_map(|st| st.list.get(st.next).map(|s| s.0))
            .fold(f64::INFINITY, f64::min)
    };
    let mut next_ref_s = pending(&steps_of);
    let gust_range = (0..L)
        .filter_map(|l| job.scenarios[l].gust_steps(&job.loops[l].field, dt, steps))
        .filter(|r| !r.is_empty())
        .reduce(|a, b| a.start.min(b.start)..a.end.max(b.end));
    let any_turbulence = turb.iter().any(Option::is_some);
    let any_noise = job.scenarios.iter().any(|s| s.sensor_noise.is_some());
    // Per lane: where its gust acts (its variant's stations), and the gust in f64 per channel.
    let stations: Vec<Vec<GustStation>> = (0..L)
        .map(|l| {
            job.scenarios[l].gust.as_ref().map_or(Vec::new(), |g| g.stations(&job.loops[l].field))
        })
        .collect();
    let mut gust_w = vec![0.0f64; nw];
    let mut any_stopped = false;
    let tables = station_tables::<T, L>(job, &stations);
    let lane_gusts = if lay.preview == 0 || any_turbulence {
        None
    } else {
        LaneGusts::<L>::of(job, &stations, period as f64 * dt)
    };
    // The plant's gust read from the station tables: where every lane with a gust has its
    // stations on the same channels, one station per channel, and every station tabulated,
    // channel c's entry is station c's table value (the `f64` sum from 0.0 is that one term).
    let channels = stations
        .iter()
        .find(|s| !s.is_empty())
        .map(|s| -> Vec<usize> { s.iter().map(|st| st.channel).collect() });
    let plant_gust: Option<Vec<(usize, &StationTable<T, L>)>> = channels
        .filter(|ch| (0..ch.len()).all(|i| !ch[..i].contains(&ch[i])))
        .filter(|ch| {
            let same = |s: &Vec<GustStation>| s.iter().map(|st| st.channel).eq(ch.iter().copied());
            stations.iter().all(|s| s.is_empty() || same(s))
        })
        .and_then(|ch| {
            ch.iter().zip(&tables).map(|(&c, t)| Some((sw.at + c, t.as_ref()?))).collect()
        });

    for k in 0..steps {
        let t = k as f64 * dt;
        // References: each lane applies its steps due by t, in time order.
        if t + 1e-12 >= next_ref_s {
            for (l, st) in steps_of.iter_mut().enumerate() {
                while st.next < st.list.len() && t + 1e-12 >= st.list[st.next].0 {
                    let (_, i, v) = st.list[st.next];
                    ws[sx_ref.at + i][l] = T::of(v);
                    st.next += 1;
                }
            }
            next_ref_s = pending(&steps_of);
        }
        // Disturbances: the gust, the reference channels, then turbulence (f64 per lane).
        for wc in sw.of_mut(&mut ws) {
            *wc = [T::ZERO; L];
        }
        let gust_now = gust_range.as_ref().is_some_and(|r| r.contains(&k));
        let quiet = !gust_now && !any_turbulence && reference_inputs.is_empty();
        if let (true, Some(plant_gust)) = (gust_now, &plant_gust) {
            for &(c, (first, values)) in plant_gust {
                if let Some(v) = k.checked_sub(*first).and_then(|i| values.get(i)) {
                    ws[c] = *v;
                }
            }
        } else if gust_now {
            for (l, s) in job.scenarios.iter().enumerate() {
                if let Some(g) = &s.gust {
                    gust_w.fill(0.0);
                    match job.gusts[l] {
                        Some(table) => g.add_at_step(&stations[l], table, k, dt, &mut gust_w),
                        None => g.add_at(&stations[l], t, &mut gust_w),
                    }
                    for (wc, &v) in sw.of_mut(&mut ws).iter_mut().zip(&gust_w) {
                        wc[l] = T::of(v);
                    }
                }
            }
        }
        for &(state, ch) in &reference_inputs {
            let (c, r) = (sw.at + ch, sx_ref.at + state);
            for l in 0..L {
                ws[c][l] = ws[c][l] + ws[r][l];
            }
        }
        if any_turbulence {
            for l in 0..L {
                if let (Some(tb), Some(f)) = (turb[l], turb_field[l].as_mut()) {
                    // Field index k + D.
                    if k > 0 {
                        f.advance(tb);
                    }
                    for st in &turb_stations[l] {
                        let c = sw.at + st.channel;
                        ws[c][l] = T::of(ws[c][l].f64() + f.behind(st.delay_steps));
                    }
                }
            }
        }
        // Divergence of the state the step starts from: one pass over x keeps, per lane, the
        // largest |x_i|, the largest |x_i − x_ref,i| and Σ 0·x_i (±0, or NaN once some
        // x_i is not finite) in registers, then the tests are lane masks and the (rare) stop
        // itself is per lane. `bad`: a non-finite state or some |x_i| beyond min(bound,
        // MAX); `beyond` (tested once some lane is past its scaling window): the largest
        // distance beyond the lane's scale limit. The maxima are selects, which never pick a
        // NaN, so they equal the tests element by element wherever x is finite; where it is
        // not, `bad` stops the lane whatever the others say. The scale is measured only while
        // some lane is in its window.
        let (x, x_ref) = (sx.of(&ws), sx_ref.of(&ws));
        let mut big: V<T, L> = [T::ZERO; L];
        let mut err: V<T, L> = [T::ZERO; L];
        let mut nan: V<T, L> = [T::ZERO; L];
        for (xi, ri) in x.iter().zip(x_ref) {
            for l in 0..L {
                big[l] = sel_max(big[l], xi[l].abs());
                err[l] = sel_max(err[l], (xi[l] - ri[l]).abs());
                nan[l] = nan[l] + xi[l] * T::ZERO;
            }
        }
        let bad: V<bool, L> = lanes(|l| !(big[l] + nan[l] <= bound_ok));
        let scaling: V<bool, L> = lanes(|l| k <= scale_until[l]);
        if k <= scale_last {
            let cur = sigma[0];
            sigma[zero] = lanes(|l| if scaling[l] { sel_max(cur[l], err[l]) } else { cur[l] });
        }
        let past = k > scale_first;
        let beyond: V<bool, L> = lanes(|l| past & !(err[l] <= scale_limit[l]));
        // Any lane to look at (a stop, or its scale fixed this step)? Most steps none.
        let mut act = false;
        for l in 0..L {
            let fix = scaling[l] & (k == scale_until[l]);
            let stop = bad[l] | (!scaling[l] & beyond[l]);
            act |= alive[l] & (fix | stop);
        }
        for l in 0..L {
            if !act {
                break;
            }
            if !alive[l] {
                continue;
            }
            if scaling[l] && k == scale_until[l] {
                scale_limit[l] = factor * sel_max(sigma[0][l], T::of(f64::MIN_POSITIVE));
            }
            let finite = x.iter().all(|xi| xi[l].is_finite());
            let norm = x.iter().fold(T::ZERO, |m, xi| sel_max(m, xi[l].abs()));
            let reason = if !finite {
                Some((Reason::NonFinite, None))
            } else if norm > bound {
                Some((Reason::BeyondBound, None))
            } else if !scaling[l] && beyond[l] {
                (0..nx)
                    .position(|i| !((x[i][l] - x_ref[i][l]).abs() <= scale_limit[l]))
                    .map(|i| (Reason::BeyondScale, Some(i)))
            } else {
                None
            };
            if let Some((r, sig_i)) = reason {
                stopped[l] = Some((r, t, sig_i));
                alive[l] = false;
                any_stopped = true;
            }
        }
        if any_stopped {
            if !alive.iter().any(|&a| a) {
                break;
            }
            // A stopped lane is frozen at zero so it cannot poison its neighbours' speed.
            for l in 0..L {
                if !alive[l] {
                    for s in [sx, sxe, su_hold, scommitted] {
                        for v in s.of_mut(&mut ws) {
                            v[l] = T::ZERO;
                        }
                    }
                    for v in &mut u_new {
                        v[l] = T::ZERO;
                    }
                }
            }
        }
        let tick = k % period == 0;
        let tick_index = k / period;
        if tick && tick_index.is_multiple_of(moves) {
            if lay.preview > 0 {
                // From the second solve on the window has moved `moves` periods: the entries
                // still covered move to the front with it, one copy for every lane, and the
                // others are written (`preview_plan`): for every lane at once where the rule
                // is the same for all (`lane_gusts`), else lane by lane
                // (`Scenario::preview_entries`). With turbulence every lane writes its whole
                // block.
                let blocks = lay.preview;
                let moved = if k > 0 && !any_turbulence { moves } else { blocks };
                if moved < blocks {
                    ws.copy_within(spreview.at + moved * nw..spreview.end(), spreview.at);
                }
                if let Some(lg) = &lane_gusts {
                    // One rule for every lane, each entry read from the lanes' gust tables.
                    let (hold, at, w_at) = (job.loops[0].preview_hold, spreview.at, sw.at);
                    preview_plan(&lg.leads, nw, k, period, hold, blocks, moved, |i, c, src| {
                        ws[at + i * nw + c] = match src {
                            PreviewSource::Zero => [T::ZERO; L],
                            PreviewSource::Held => ws[w_at + c],
                            PreviewSource::Gust { station, step } => {
                                lg.at(&tables, station, step, &stations, dt)
                            }
                        };
                    });
                } else {
                    for l in 0..L {
                        for (h, wc) in held_f64.iter_mut().zip(sw.of(&ws)) {
                            *h = wc[l].f64();
                        }
                        let hold = job.loops[l].preview_hold;
                        if any_turbulence {
                            let tf = turb_field[l].as_ref().map(|f| (&turb_stations[l][..], f));
                            job.scenarios[l].preview_into(
                                &stations[l],
                                tf,
                                k,
                                period,
                                dt,
                                hold,
                                &held_f64,
                                &mut preview_f64,
                                &mut memos[l],
                            );
                            for (p, &v) in spreview.of_mut(&mut ws).iter_mut().zip(&preview_f64) {
                                p[l] = T::of(v);
                            }
                        } else {
                            let block = spreview.of_mut(&mut ws);
                            job.scenarios[l].preview_entries(
                                &stations[l],
                                k,
                                period,
                                dt,
                                hold,
                                &held_f64,
                                blocks,
                                moved,
                                &mut memos[l],
                                |i, c, v| block[i * nw + c][l] = T::of(v),
                            );
                        }
                    }
                }
            }
            if zero_law {
                for u in u_new.iter_mut() {
                    *u = [T::ZERO; L];
                }
            } else if qp_law {
                if let Some(qp) = qp.as_mut() {
                    let extra: [&[V<T, L>]; 2] = [spreview.of(&ws), scommitted.of(&ws)];
                    qp_tick(
                        qp,
                        &mut qp_scratch,
                        samples,
                        &alive,
                        sest.of(&ws),
                        sx_ref.of(&ws),
                        sw.of(&ws),
                        su_hold.of(&ws),
                        extra,
                        &mut u_new,
                    );
                } else {
                    // No solver: the command is held, as the reference does.
                    for (i, m) in u_new.iter_mut().enumerate() {
                        *m = ws[su_hold.at + i % nu];
                    }
                }
            } else {
                if let Some((loud, calm)) = &law_tiles {
                    affine_tiles(if quiet { calm } else { loud }, &ws, Some(&k0), &mut u_new);
                } else {
                    let z: [&[V<T, L>]; 6] = law_slots.map(|s| s.of(&ws));
                    let terms = if quiet { &law_terms_quiet } else { &law_terms };
                    with_coefs!(&k_law, |m| affine_terms(terms, m, &z, Some(&k0), &mut u_new));
                }
            }
        }
        if tick {
            let m = tick_index % moves;
            su_hold.of_mut(&mut ws).copy_from_slice(&u_new[m * nu..(m + 1) * nu]);
        }
        let u_hold = su_hold.of(&ws);
        with_coefs!(&alloc, |m| affine_lanes(m, u_hold, Some(&alloc_trim), &mut a_cmd));
        // The limiter, per actuator: every per-lane array borrowed once outside the lane loop
        // (so no bounds check or reload inside it) and the flags kept as 0/1 counts of the
        // counters' width, so the lane loop is one vector operation per line.
        let mut any: V<u64, L> = [0; L];
        let mut any_at_now: V<u64, L> = [0; L];
        for j in 0..na {
            let (aj, cmd, step) = (&mut a[j], &a_cmd[j], &rate_step[j]);
            let (lo_j, hi_j, tol) = (&lower[j], &upper[j], &limit_tol[j]);
            let (lim, on, fin) = (&limit_scale[j], &rate_on[j], &rate_fin[j]);
            let (sat_j, at_j) = (&mut sat[j], &mut at_lim[j]);
            for l in 0..L {
                let mut v = cmd[l];
                let (lo, hi) = (aj[l] - step[l], aj[l] + step[l]);
                v = if v < lo { lo } else { v };
                v = if v > hi { hi } else { v };
                v = if v < lo_j[l] { lo_j[l] } else { v };
                v = if v > hi_j[l] { hi_j[l] } else { v };
                // The reference's `clipped`, as a select: changed by more than CLIP_REL of
                // the largest magnitude (command, output, limits, rate window), or NaN.
                let window = on[l] * aj[l].abs() + fin[l];
                let scale = sel_max(lim[l], window);
                let (d, m) = ((v - cmd[l]).abs(), sel_max(sel_max(v.abs(), cmd[l].abs()), scale));
                #[allow(clippy::float_cmp, reason = "an unchanged value is not clipped")]
                let c = u64::from((v != cmd[l]) & !(d <= T::CLIP_REL * m));
                sat_j[l] += c;
                any[l] |= c;
                let at = u64::from((v >= hi_j[l] - tol[l]) | (v <= lo_j[l] + tol[l]));
                at_j[l] += at;
                any_at_now[l] |= at;
                aj[l] = v;
            }
        }
        for l in 0..L {
            any_sat[l] += any[l];
            limited[l] |= any[l] != 0 && alive[l];
            any_at[l] += any_at_now[l];
        }
        // Without tracks: once every sample still running has been limited (and is not
        // judged as persistently excited), each needs the tracks and will run again.
        if !keep_tracks
            && (0..samples).all(|l| !alive[l] || (limited[l] && !persistent[l]))
            && (0..samples).any(|l| alive[l])
        {
            untracked_void = true;
            break;
        }
        if mixer {
            for j in 0..na {
                for l in 0..L {
                    a_dev[j][l] = a[j][l] - trim[j][l];
                }
            }
            with_coefs!(&back, |m| affine_lanes(m, &a_dev, None, &mut u_app));
        } else {
            u_app.copy_from_slice(&a);
        }
        if delay == 0 {
            su_plant.of_mut(&mut ws).copy_from_slice(&u_app);
        } else {
            su_plant.of_mut(&mut ws).copy_from_slice(&fifo[fifo_pos]);
            fifo[fifo_pos].copy_from_slice(&u_app);
            fifo_pos = (fifo_pos + 1) % delay;
        }
        if let Some((loud, calm)) = &plant_tiles {
            affine_tiles(if quiet { calm } else { loud }, &ws, None, &mut xy);
        } else {
            let terms = if quiet { &plant_terms_quiet } else { &plant_terms };
            let z: [&[V<T, L>]; 3] = [sx.of(&ws), su_plant.of(&ws), sw.of(&ws)];
            with_coefs!(&m_xy, |m| affine_terms(terms, m, &z, None, &mut xy));
        }
        for (&i, v) in y_rows.iter().zip(&xy[nx..]) {
            y[i] = *v;
        }
        if tick {
            // The estimator's input: the command applied now, or du periods ago; then this
            // period's command joins the committed moves.
            if du > 0 {
                let c = scommitted.at;
                ws.copy_within(c..c + nu, su_est.at);
                ws.copy_within(c + nu..scommitted.end(), c);
                ws[c + (du - 1) * nu..scommitted.end()].copy_from_slice(&u_app);
            } else {
                su_est.of_mut(&mut ws).copy_from_slice(&u_app);
            }
        }
        if tick && kalman.is_some() {
            let ze: [&[V<T, L>]; 3] = [sxe.of(&ws), su_est.of(&ws), sw.of(&ws)];
            match &ke_y_tiles {
                Some(t) => affine_tiles(t, &ws, None, &mut pred),
                None => with_coefs!(&ke_y, |m| affine_parts(m, &ze, None, &mut pred)),
            }
            for (r, &oi) in measured.iter().enumerate() {
                for l in 0..L {
                    innov[r][l] = y[oi][l] - pred[r][l];
                }
                // Sensor noise, per lane in f64 as the reference adds it, then rounded.
                if any_noise {
                    for (l, s) in job.scenarios.iter().enumerate() {
                        if let Some(n) = s.sensor_noise.as_ref().filter(|n| n.on(oi)) {
                            let measured = T::of(y[oi][l].f64() + n.at(k, oi));
                            innov[r][l] = measured - pred[r][l];
                        }
                    }
                }
            }
            if finite_lanes(ze[0]) {
                match &ke_x_tiles {
                    Some(t) => affine_tiles(t, &ws, None, &mut xe_pred),
                    None => with_coefs!(&ke_x, |m| affine_terms(
                        &ke_x_terms,
                        m,
                        &ze,
                        None,
                        &mut xe_pred
                    )),
                }
            } else {
                match ke_x_dense.get_or_insert_with(|| dense_tiles(&ke_x, &plant_parts, &est_at)) {
                    Some(t) => affine_tiles(t, &ws, None, &mut xe_pred),
                    None => with_coefs!(&ke_x, |m| affine_parts(m, &ze, None, &mut xe_pred)),
                }
            }
            let xe = sxe.of_mut(&mut ws);
            match &ke_l_tiles {
                Some(t) => affine_tiles(t, &innov, Some(&xe_pred), xe),
                None => with_coefs!(&ke_l, |m| affine_lanes(m, &innov, Some(&xe_pred), xe)),
            }
        }
        // Signal vector.
        for &(i, src) in &sig_src {
            sig[i] = match src {
                SigSrc::Output(j) => y[j],
                SigSrc::Input(j) => ws[su_plant.at + j],
                SigSrc::Command(j) => ws[su_hold.at + j],
                SigSrc::Actuator(j) => a[j],
                SigSrc::ActuatorCommand(j) => a_cmd[j],
            };
        }
        if need_extremes {
            let eo = plan.signals.extremes_offset();
            for l in 0..L {
                let (mut amax, mut amin, mut cmax, mut cmin) =
                    (a[0][l], a[0][l], a_cmd[0][l], a_cmd[0][l]);
                for j in 0..na {
                    amax = sel_max(amax, a[j][l]);
                    amin = sel_min(amin, a[j][l]);
                    cmax = sel_max(cmax, a_cmd[j][l]);
                    cmin = sel_min(cmin, a_cmd[j][l]);
                }
                sig[eo][l] = amax;
                sig[eo + 1][l] = amin;
                sig[eo + 2][l] = cmax;
                sig[eo + 3][l] = cmin;
            }
        }
        if need_excess {
            let mut excess: V<T, L> = [T::ZERO; L];
            for j in 0..na {
                for l in 0..L {
                    excess[l] = sel_max(excess[l], design_lower[j][l] - a_cmd[j][l]);
                    excess[l] = sel_max(excess[l], a_cmd[j][l] - design_upper[j][l]);
                }
            }
            sig[ex] = excess;
        }
        // Metrics (the reference's `Acc::push`, per lane): each metric updates only the
        // accumulators its kind reads, with selects rather than branches so every lane loop
        // is one vector operation.
        let two = T::of(0.02);
        let rel = T::of(1e-12);
        let one = T::of(1.0);
        for (mi, m) in plan.metrics.iter().enumerate() {
            let s = &sig[m.signal];
            let need = needs[mi];
            if k == 0 {
                let acc = &mut accs[mi];
                for l in 0..L {
                    acc.first[l] = s[l];
                    let step = (acc.reference[l] - s[l]).abs();
                    acc.stepped[l] = step > rel * sel_max(acc.reference[l].abs(), one);
                    // −1 marks "no step": the band then follows the error peak.
                    acc.band_step[l] = if acc.stepped[l] {
                        two * (acc.reference[l] - acc.first[l]).abs()
                    } else {
                        T::of(-1.0)
                    };
                }
            }
            // Each accumulator is read at `mi` and written at `mi + zero` (see `zero`).
            if need.peak {
                let peak = accs[mi].peak;
                update(
                    &mut accs,
                    mi,
                    zero,
                    |a| &mut a.peak_t,
                    |l, p| {
                        if s[l].abs() > peak[l] { t } else { p }
                    },
                );
                update(&mut accs, mi, zero, |a| &mut a.peak, |l, p| sel_max(p, s[l].abs()));
            }
            if need.sum_sq {
                update(&mut accs, mi, zero, |a| &mut a.sum_sq, |l, q| q + s[l] * s[l]);
            }
            if need.max_min {
                update(&mut accs, mi, zero, |a| &mut a.max, |l, v| sel_max(v, s[l]));
                update(&mut accs, mi, zero, |a| &mut a.min, |l, v| sel_min(v, s[l]));
            }
            if need.error {
                let reference = accs[mi].reference;
                let e = |l: usize| s[l] - reference[l];
                update(&mut accs, mi, zero, |a| &mut a.err_max, |l, v| sel_max(v, e(l)));
                update(&mut accs, mi, zero, |a| &mut a.err_min, |l, v| sel_min(v, e(l)));
            }
            if need.settle {
                let kk = k as i64;
                let reference = accs[mi].reference;
                let ae = |l: usize| (s[l] - reference[l]).abs();
                update(&mut accs, mi, zero, |a| &mut a.err_peak, |l, p| sel_max(p, ae(l)));
                // band_step is −1 for a signal that did not step (see k == 0).
                let (err_peak, band_step) = (accs[mi].err_peak, accs[mi].band_step);
                update(
                    &mut accs,
                    mi,
                    zero,
                    |a| &mut a.last_out,
                    |l, last| {
                        let band =
                            if band_step[l] < T::ZERO { two * err_peak[l] } else { band_step[l] };
                        if ae(l) > band { kk } else { last }
                    },
                );
            }
            if let Some((lo, hi)) = limits[mi] {
                let acc = &mut accs[mi];
                for l in 0..L {
                    acc.exceed[l] += u64::from((s[l] < lo) | (s[l] > hi));
                }
            }
        }
        count += 1;
        // Verdict tracks on [x; a_cmd] (the reference's `Track::push`, per lane).
        let phase = segments.phase(k);
        for i in 0..if keep_tracks { tracks.len() } else { 0 } {
            let v = if i < nx { &ws[sx.at + i] } else { &a_cmd[i - nx] };
            // Each accumulator is read at `i` and written at `i + zero` (see `zero`).
            update(&mut tracks, i, zero, |t| &mut t.lo, |l, a| sel_min(a, v[l]));
            update(&mut tracks, i, zero, |t| &mut t.hi, |l, a| sel_max(a, v[l]));
            match phase {
                crate::sim::verdict::Phase::Early => {}
                crate::sim::verdict::Phase::S2 => {
                    let fields =
                        Segment { lo: |t| &mut t.lo2, hi: |t| &mut t.hi2, err: |t| &mut t.err2 };
                    push_segment(&mut tracks, i, zero, v, fields);
                }
                crate::sim::verdict::Phase::S3 => {
                    let fields =
                        Segment { lo: |t| &mut t.lo3, hi: |t| &mut t.hi3, err: |t| &mut t.err3 };
                    push_segment(&mut tracks, i, zero, v, fields);
                    // The side of the band v is on (0 inside it); a change of side is one
                    // crossing. Selects, not branches.
                    let (half, quarter) = (T::of(0.5), T::of(0.25));
                    let (lo2, hi2) = (tracks[i].lo2, tracks[i].hi2);
                    let side: V<i8, L> = lanes(|l| {
                        let mid = half * (lo2[l] + hi2[l]);
                        let width = quarter * (hi2[l] - lo2[l]);
                        i8::from(v[l] > mid + width) - i8::from(v[l] < mid - width)
                    });
                    let old = tracks[i].side;
                    update(
                        &mut tracks,
                        i,
                        zero,
                        |t| &mut t.crossings,
                        |l, c| c + u32::from((side[l] != 0) & (old[l] != 0) & (side[l] != old[l])),
                    );
                    update(
                        &mut tracks,
                        i,
                        zero,
                        |t| &mut t.side,
                        |l, o| {
                            if side[l] != 0 { side[l] } else { o }
                        },
                    );
                }
            }
        }
        if let Some(r) = recorder.as_mut() {
            for (o, s) in row0.iter_mut().zip(&sig) {
                *o = s[0].f64();
            }
            r.push(k, t, &row0);
        }
        sx.of_mut(&mut ws).copy_from_slice(&xy[..nx]);
    }

    // Per lane: the totals, turned into status and metrics as every backend does.
    let mut needs_tracks = Vec::new();
    job.out = (0..L)
        .map(|l| {
            let totals = LaneTotals {
                metrics: accs
                    .iter()
                    .map(|a| MetricTotals {
                        peak: a.peak[l].f64(),
                        peak_t: a.peak_t[l],
                        sum_sq: a.sum_sq[l].f64(),
                        max: a.max[l].f64(),
                        min: a.min[l].f64(),
                        first: a.first[l].f64(),
                        reference: a.reference[l].f64(),
                        err_max: a.err_max[l].f64(),
                        err_min: a.err_min[l].f64(),
                        stepped: a.stepped[l],
                        last_out: a.last_out[l],
                        exceed: a.exceed[l],
                    })
                    .collect(),
                tracks: tracks
                    .iter()
                    .map(|t| Track {
                        reference: t.reference[l].f64(),
                        lo: t.lo[l].f64(),
                        hi: t.hi[l].f64(),
                        lo2: t.lo2[l].f64(),
                        hi2: t.hi2[l].f64(),
                        lo3: t.lo3[l].f64(),
                        hi3: t.hi3[l].f64(),
                        err2: t.err2[l].f64(),
                        err3: t.err3[l].f64(),
                        side: t.side[l],
                        crossings: t.crossings[l],
                    })
                    .collect(),
                saturated: sat.iter().map(|c| c[l]).collect(),
                any_saturated: any_sat[l],
                at_limit: at_lim.iter().map(|c| c[l]).collect(),
                any_at_limit: any_at[l],
                limited: limited[l],
                stopped: stopped[l],
                steps: count,
                rho: rho[l],
                persistent: job.scenarios[l].persistent(),
                mixer,
            };
            let counters = qp_law.then(|| qp_scratch.counters[l].clone());
            if l < samples && (untracked_void || totals.needs_tracks(counters.as_ref())) {
                needs_tracks.push(l);
            }
            totals.outcome_with(plan, counters)
        })
        .collect();
    if untracked_void {
        needs_tracks = (0..samples).collect();
    }
    job.needs_tracks = needs_tracks;
    job.trajectory = recorder.map(Recorder::finish);
}

/// Flavours of [`run_lanes`] for one (T, L).
macro_rules! lane_kernels {
    ($name:ident, $t:ty, $l:literal) => {
        isa_flavours!($name, 'a, LaneJob<'a, $l>, run_lanes::<$t, $l>);
    };
}

lane_kernels!(f64_lanes, f64, 32);
lane_kernels!(f32_lanes, f32, 64);
lane_kernels!(f64_plant_lanes, f64, 8);
lane_kernels!(f32_plant_lanes, f32, 16);

// [`run_lanes`] on one lane, for a group of one sample (the recorded re-runs of reports; a
// QP law's lone sample on a redesigned variant): the wide kernels would simulate 31 or 63
// copies of it. One lane is scalar code whatever the ISA, but its `f32` products want the
// hardware FMA (see `Real::add_mul`), so it has flavours too.
lane_kernels!(f64_one_lane, f64, 1);
lane_kernels!(f32_one_lane, f32, 1);

/// Lanes per group: 32 in f64, 64 in f32 (four 512-bit registers per lane vector, so the
/// loop bookkeeping of every operation is shared by four vector instructions).
pub const LANES_F64: usize = 32;
/// See [`LANES_F64`].
pub const LANES_F32: usize = 64;
/// Lanes per group of samples on one plant variant (the runs of one draw across a grid):
/// 8 in f64, 16 in f32 (two 256-bit registers per lane vector, so the four rows of a
/// tiled product keep their sums in registers).
pub const PLANT_LANES_F64: usize = 8;
/// See [`PLANT_LANES_F64`].
pub const PLANT_LANES_F32: usize = 16;

/// Runs up to `L` samples (loops and scenarios; fewer are padded by repeating the last) in
/// `kernel`; returns one outcome per given sample and lane 0's trajectory.
#[allow(clippy::too_many_arguments, reason = "the group and what it reads")]
fn run_group<'a, const L: usize>(
    kernel: impl FnOnce(&mut LaneJob<'a, L>),
    plan: &'a Plan,
    loops: &[&'a LoopData],
    scenarios: &[&'a Scenario],
    gusts: &'a [Option<Arc<GustTable>>],
    qp: Option<LaneQp<'a>>,
    record: Option<usize>,
    tracks: bool,
) -> Group {
    let n = loops.len();
    assert!((1..=L).contains(&n), "a group holds 1..={L} samples, not {n}");
    let pick = |i: usize| i.min(n - 1);
    let mut job = LaneJob::<L> {
        plan,
        loops: std::array::from_fn(|l| loops[pick(l)]),
        scenarios: std::array::from_fn(|l| scenarios[pick(l)]),
        gusts: std::array::from_fn(|l| gusts.get(pick(l)).and_then(Option::as_ref)),
        samples: n,
        qp,
        record,
        tracks,
        out: Vec::new(),
        needs_tracks: Vec::new(),
        trajectory: None,
    };
    kernel(&mut job);
    job.out.truncate(n);
    Group { out: job.out, trajectory: job.trajectory, needs_tracks: job.needs_tracks }
}

/// What one kernel call returns: the samples' outcomes, lane 0's trajectory when recorded,
/// and the samples whose outcome needs the verdict tracks (`LaneJob::needs_tracks`).
struct Group {
    out: Vec<SampleOutcome>,
    trajectory: Option<Trajectory>,
    needs_tracks: Vec<usize>,
}

/// Runs a group of 1 to [`LANES_F64`] (f64) or [`LANES_F32`] (f32) samples in the batched
/// kernel (a lone sample in a one-lane kernel). `qp` must be a solver for the loops' law when
/// it is a QP — one design for every sample of the group — as in
/// [`super::closed_loop::run`]; its Clarabel call times are added to `solve_times`. With
/// `record = Some(n)` the first sample's first n steps are recorded. `gusts`: per sample its
/// [`GustTable`] (for its variant's stations and the plan's dt), or empty.
#[allow(clippy::too_many_arguments, reason = "the group and what it reads")]
pub fn run_samples<'a>(
    f32_lanes: bool,
    plan: &'a Plan,
    loops: &[&'a LoopData],
    scenarios: &[&'a Scenario],
    gusts: &'a [Option<Arc<GustTable>>],
    qp: Option<&'a mut QpSolver>,
    solve_times: &'a mut SolveTimes,
    record: Option<usize>,
) -> (Vec<SampleOutcome>, Option<Trajectory>) {
    let g = run_kernel(f32_lanes, plan, loops, scenarios, gusts, qp, solve_times, record, true);
    (g.out, g.trajectory)
}

/// [`run_samples`] of an `Affine` or `Zero` law, first without the verdict tracks, which
/// judge only the samples a limiter acted on (leaving them out took 9% off the simulate
/// time of `gla_monte_carlo`'s LQG in f32 on the 2-core AMD EPYC VM). The samples whose
/// outcome needs them ([`LaneTotals::needs_tracks`]) run again with them, so every outcome
/// is the one [`run_samples`] gives, bit for bit (the loop does not read its tracks); a run
/// in which every sample has been limited stops as soon as that is so. `tracked` runs the
/// group once, with the tracks, instead (for laws whose samples mostly need them). Returns
/// the outcomes and how many of the samples needed the tracks, from which the caller
/// chooses `tracked` for the next group (the choice changes only the time taken).
pub fn run_samples_untracked<'a>(
    f32_lanes: bool,
    plan: &'a Plan,
    loops: &[&'a LoopData],
    scenarios: &[&'a Scenario],
    gusts: &'a [Option<Arc<GustTable>>],
    tracked: bool,
) -> (Vec<SampleOutcome>, usize) {
    let mut times = SolveTimes::new();
    let g = run_kernel(f32_lanes, plan, loops, scenarios, gusts, None, &mut times, None, tracked);
    let (mut out, again) = (g.out, g.needs_tracks);
    if !tracked && !again.is_empty() {
        let pick = |i: &usize| (loops[*i], scenarios[*i], gusts.get(*i).cloned().flatten());
        let (l, s, g): (Vec<_>, Vec<_>, Vec<_>) = again.iter().map(pick).collect();
        let (redo, _) = run_samples(f32_lanes, plan, &l, &s, &g, None, &mut times, None);
        for (&i, o) in again.iter().zip(redo) {
            out[i] = o;
        }
    }
    (out, again.len())
}

/// The kernel call of [`run_samples`], with or without the verdict tracks.
#[allow(clippy::too_many_arguments, reason = "the group and what it reads")]
fn run_kernel<'a>(
    f32_lanes: bool,
    plan: &'a Plan,
    loops: &[&'a LoopData],
    scenarios: &[&'a Scenario],
    gusts: &'a [Option<Arc<GustTable>>],
    qp: Option<&'a mut QpSolver>,
    solve_times: &'a mut SolveTimes,
    record: Option<usize>,
    tracks: bool,
) -> Group {
    let isa = Isa::best();
    let qp = qp.map(|solver| LaneQp { solver, times: solve_times });
    let one_plant = loops.iter().all(|d| std::ptr::eq(*d, loops[0]));
    let small = if f32_lanes { PLANT_LANES_F32 } else { PLANT_LANES_F64 };
    match (f32_lanes, loops.len()) {
        (false, 1) => {
            let kernels = f64_one_lane::kernels();
            let kernel = |job: &mut LaneJob<'a, 1>| run_isa(isa, &kernels, job);
            run_group(kernel, plan, loops, scenarios, gusts, qp, record, tracks)
        }
        (true, 1) => {
            let kernels = f32_one_lane::kernels();
            let kernel = |job: &mut LaneJob<'a, 1>| run_isa(isa, &kernels, job);
            run_group(kernel, plan, loops, scenarios, gusts, qp, record, tracks)
        }
        (false, n) if one_plant && n <= small => {
            let kernels = f64_plant_lanes::kernels();
            let kernel = |job: &mut LaneJob<'a, PLANT_LANES_F64>| run_isa(isa, &kernels, job);
            run_group(kernel, plan, loops, scenarios, gusts, qp, record, tracks)
        }
        (true, n) if one_plant && n <= small => {
            let kernels = f32_plant_lanes::kernels();
            let kernel = |job: &mut LaneJob<'a, PLANT_LANES_F32>| run_isa(isa, &kernels, job);
            run_group(kernel, plan, loops, scenarios, gusts, qp, record, tracks)
        }
        (false, _) => {
            let kernels = f64_lanes::kernels();
            let kernel = |job: &mut LaneJob<'a, LANES_F64>| run_isa(isa, &kernels, job);
            run_group(kernel, plan, loops, scenarios, gusts, qp, record, tracks)
        }
        (true, _) => {
            let kernels = f32_lanes::kernels();
            let kernel = |job: &mut LaneJob<'a, LANES_F32>| run_isa(isa, &kernels, job);
            run_group(kernel, plan, loops, scenarios, gusts, qp, record, tracks)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_lanes_is_false_exactly_when_some_lane_holds_an_infinity_or_a_nan() {
        let finite: Vec<V<f64, 4>> =
            vec![[0.0, -0.0, f64::MAX, -f64::MAX], [1e-320, -3.0, 5e300, f64::MIN_POSITIVE]];
        assert!(finite_lanes(&finite));
        assert!(finite_lanes::<f32, 4>(&[[f32::MAX, -0.0, 1.0, f32::MIN_POSITIVE]]));
        assert!(finite_lanes::<f64, 4>(&[]));
        for bad in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN] {
            for lane in 0..4 {
                for row in 0..2 {
                    let mut v = finite.clone();
                    v[row][lane] = bad;
                    assert!(!finite_lanes(&v), "{bad} in lane {lane}, row {row}");
                }
            }
        }
    }

    /// A small deterministic generator (xorshift) for test data.
    fn values(seed: u64, n: usize) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
            })
            .collect()
    }

    #[test]
    fn terms_leave_out_only_entries_zero_in_every_lane_of_finite_parts() {
        // 2 rows, parts of 2 and 1 columns; lanes 0 and 1.
        let m: Vec<V<f64, 2>> = vec![
            [0.0, 0.0], // row 0, part 0: zero in both lanes → out (part finite)
            [0.0, 1.0], // zero in one lane only → kept
            [0.0, 0.0], // part 1: zero but not known finite → kept
            [2.0, 3.0],
            [-0.0, 0.0], // row 1, part 0: ±0 in both → out
            [4.0, 0.0],
        ];
        let t = Terms::new(&m[..], &[2, 1], &[true, false], &[false, false]);
        assert_eq!(t.rows, vec![vec![(1, 0, 1), (2, 1, 0)], vec![(3, 0, 0), (5, 1, 0)]]);
        // A part known to be zero this step is left out whatever its entries.
        let quiet = Terms::new(&m[..], &[2, 1], &[true, false], &[false, true]);
        assert_eq!(quiet.len(), 2);
    }

    #[test]
    fn shortened_products_equal_the_full_fold_bit_for_bit() {
        // Sparse rows, vectors with ±0, constants with +0: the shortened fold equals the
        // full one (the reference's) in every bit, signs of zero included.
        for seed in 1..200u64 {
            let v = values(seed, 200);
            let (rows, n1, n2) = (5, 4, 3);
            let n = n1 + n2;
            let m: Vec<V<f64, 4>> = (0..rows * n)
                .map(|e| {
                    let zero_col = (e % n) % 3 == 0 || v[e] < -0.3;
                    std::array::from_fn(|l| if zero_col { 0.0 } else { v[(e + 31 * l) % 200] })
                })
                .collect();
            let z1: Vec<V<f64, 4>> = (0..n1)
                .map(|j| {
                    std::array::from_fn(|l| if (j + l) % 3 == 0 { -0.0 } else { v[60 + j + 7 * l] })
                })
                .collect();
            let z2: Vec<V<f64, 4>> = (0..n2)
                .map(|j| {
                    std::array::from_fn(|l| if seed % 2 == 0 { 0.0 } else { v[90 + j + 5 * l] })
                })
                .collect();
            let c: Vec<V<f64, 4>> = (0..rows)
                .map(|i| std::array::from_fn(|l| if i % 2 == 0 { 0.0 } else { v[120 + i + l] }))
                .collect();
            let mut full = vec![[0.0; 4]; rows];
            affine_parts(&m[..], &[&z1, &z2], Some(&c), &mut full);
            let z2_zero = seed % 2 == 0;
            let terms = Terms::new(&m[..], &[n1, n2], &[true, true], &[false, z2_zero]);
            let mut short = vec![[0.0; 4]; rows];
            affine_terms(&terms, &m[..], &[&z1, &z2], Some(&c), &mut short);
            for (a, b) in full.iter().flatten().zip(short.iter().flatten()) {
                assert_eq!(a.to_bits(), b.to_bits(), "seed {seed}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn tiled_products_of_a_shared_matrix_equal_the_full_fold_bit_for_bit() {
        // A shared matrix whose rows have different zero patterns (so a tile's union adds
        // exact-zero terms to some rows), 1 to 9 rows (short last tiles), odd and even column
        // counts per tile (the two-column passes and their remainder), ±0 in z, a part not
        // known finite that holds ±∞, constants with +0 or none, the parts apart and out of
        // order in the workspace: every row equals the reference's fold over all its entries
        // in every bit.
        for seed in 1..200u64 {
            let v = values(seed, 300);
            let rows = 1 + (seed as usize % 9);
            let (n1, n2) = (5, 3);
            let n = n1 + n2;
            let m: Vec<f64> = (0..rows * n)
                .map(|e| if v[e] < 0.0 || (e / n + e % n) % 4 == 0 { 0.0 } else { v[e] })
                .collect();
            let z1: Vec<V<f64, 4>> = (0..n1)
                .map(|j| {
                    std::array::from_fn(
                        |l| if (j + l) % 3 == 0 { -0.0 } else { v[100 + j + 7 * l] },
                    )
                })
                .collect();
            let z2: Vec<V<f64, 4>> = (0..n2)
                .map(|j| {
                    std::array::from_fn(|l| match (j + l + seed as usize) % 5 {
                        0 => f64::INFINITY,
                        1 => f64::NEG_INFINITY,
                        _ => v[150 + j + 5 * l],
                    })
                })
                .collect();
            let c: Vec<V<f64, 4>> = (0..rows)
                .map(|i| std::array::from_fn(|l| if i % 2 == 0 { 0.0 } else { v[200 + i + l] }))
                .collect();
            // With and without the constant (odd seeds start from zero).
            let c = (seed % 2 == 0).then_some(&c[..]);
            let mut full = vec![[0.0; 4]; rows];
            affine_parts(&Splat(&m[..]), &[&z1, &z2], c, &mut full);
            let terms =
                Terms::new::<f64, 4, _>(&Splat(&m[..]), &[n1, n2], &[true, false], &[false, false]);
            // The parts where a workspace keeps them: the second first, NaN around and
            // between them (read by mistake, it would show in every bit).
            let gap = [f64::NAN; 4];
            let mut ws = vec![gap; 2];
            ws.extend(&z2);
            ws.push(gap);
            ws.extend(&z1);
            ws.push(gap);
            let tiles = Tiles::new(&terms, &m, &[n1, n2], &[3 + n2, 2]);
            let mut tiled = vec![[0.0; 4]; rows];
            affine_tiles(&tiles, &ws, c, &mut tiled);
            for (a, b) in full.iter().flatten().zip(tiled.iter().flatten()) {
                assert_eq!(a.to_bits(), b.to_bits(), "seed {seed}, {rows} rows: {a} vs {b}");
            }
        }
    }
}
