//! The CPU backends: rayon over blocks of samples into the f64 step function of
//! [`closed_loop`] (the reference, [`CpuBackend`]) or the SIMD-lane kernels of [`batched`]
//! ([`BatchedBackend`]); both solve `Qp` laws with Clarabel through one reused solver per
//! worker and controller design. The batched open-loop LTI kernel is in [`lti`]
//! (benchmarks, wide plants).
//!
//! Streaming: a block of consecutive samples builds its plant variants (once per variant)
//! and compiles their [`LoopData`], simulates, keeps only the outcomes and drops the rest,
//! so memory is O(samples × metrics) whatever the number of samples.
//!
//! Determinism: every run depends only on its (sample, controller); blocks are fixed by the
//! sample count, results are collected by sample index, so the output is identical for any
//! thread count or work split.

pub mod batched;
pub mod closed_loop;
pub mod lti;

use std::sync::Arc;

use rayon::prelude::*;

use super::loop_data::LoopData;
use super::plan::GustTable;
use super::qp::{QpSettings, QpSolver};
use super::{
    Backend, Outcomes, Plan, Precision, Progress, SampleOutcome, Scenario, SimError, SolveTimes,
    Trajectory, Unsupported, Variant,
};
use crate::control::{Controller, Law};

/// Samples per block of the streaming loop: large enough to amortise variant builds shared
/// by neighbouring samples, small enough to keep every thread busy and memory flat.
pub const BLOCK_SAMPLES: usize = 64;

/// The samples of one block, built: per sample its scenario and per controller its loop.
pub struct Block {
    /// First sample index.
    pub start: usize,
    /// Per sample: the scenario.
    pub scenarios: Vec<Arc<Scenario>>,
    /// Per sample and asked controller: the compiled loop (shared by the samples of a
    /// variant).
    pub loops: Vec<Vec<Arc<LoopData>>>,
    /// Per sample and asked controller: the design (QP laws need it).
    pub designs: Vec<Vec<Arc<Controller>>>,
}

impl Block {
    /// An empty block starting at sample `start`, room for `len` samples.
    pub fn empty(start: usize, len: usize) -> Self {
        Block {
            start,
            scenarios: Vec::with_capacity(len),
            loops: Vec::with_capacity(len),
            designs: Vec::with_capacity(len),
        }
    }

    /// Appends `next`, the block of the samples that follow.
    pub fn append(&mut self, next: Block) {
        self.scenarios.extend(next.scenarios);
        self.loops.extend(next.loops);
        self.designs.extend(next.designs);
    }
}

/// Builds samples `range` of `plan` for `controllers`: each variant once, its loops compiled
/// once per controller.
pub fn build_block(
    plan: &Plan,
    controllers: &[usize],
    range: std::ops::Range<usize>,
) -> Result<Block, SimError> {
    type Built = (usize, Vec<Arc<LoopData>>, Vec<Arc<Controller>>);
    let mut cached: Option<Built> = None;
    let mut block = Block::empty(range.start, range.len());
    for s in range {
        let v = plan.source.variant_of(s);
        if cached.as_ref().is_none_or(|c| c.0 != v) {
            let variant: Variant = plan.source.variant(v)?;
            let designs: Vec<Arc<Controller>> =
                controllers.iter().map(|&c| variant.designs[c].clone()).collect();
            let loops = designs
                .iter()
                .map(|d| Arc::new(LoopData::compile(&variant, d, plan.settings.delay_steps)))
                .collect();
            cached = Some((v, loops, designs));
        }
        let (_, loops, designs) = cached.as_ref().expect("cached above");
        block.scenarios.push(plan.source.scenario(s)?);
        block.loops.push(loops.clone());
        block.designs.push(designs.clone());
    }
    Ok(block)
}

/// The rayon CPU reference backend (f64 scalar step function; Clarabel for QP laws).
#[derive(Debug, Clone, Default)]
pub struct CpuBackend {
    /// QP solver settings for `Qp` laws.
    pub qp: QpSettings,
}

/// A worker's reusable solvers: per asked controller, the last design it solved for.
pub(crate) struct Solvers {
    /// Per asked controller: the design its solver was set up for, and the solver.
    qp: Vec<Option<(usize, QpSolver)>>,
    /// Per asked controller: whether its next group of an `Affine` or `Zero` law runs with
    /// the verdict tracks from the start (its last group's samples mostly needed them; see
    /// [`batched::run_samples_untracked`]). A choice of speed only: the outcomes are the same.
    tracked: Vec<bool>,
}

impl Solvers {
    /// No solver yet, for `controllers` asked controllers.
    pub(crate) fn new(controllers: usize) -> Self {
        Solvers { qp: (0..controllers).map(|_| None).collect(), tracked: vec![false; controllers] }
    }

    /// The solver of asked controller `slot` for `design` (None unless a `Qp` law), set up
    /// anew when the slot last solved another design.
    pub(crate) fn for_design(
        &mut self,
        slot: usize,
        design: &Arc<Controller>,
        settings: &QpSettings,
    ) -> Result<Option<&mut QpSolver>, SimError> {
        let Law::Qp(q) = &design.law else { return Ok(None) };
        let key = Arc::as_ptr(design) as usize;
        if self.qp[slot].as_ref().is_none_or(|(k, _)| *k != key) {
            let solver = QpSolver::new(q, settings)
                .map_err(|message| SimError::QpSetup { controller: design.name.clone(), message })?
                .with_explicit(design.explicit.clone());
            self.qp[slot] = Some((key, solver));
        }
        Ok(self.qp[slot].as_mut().map(|(_, s)| s))
    }
}

impl CpuBackend {
    /// Runs one built block: outcomes per asked controller (in block order).
    fn run_block(
        &self,
        plan: &Plan,
        block: &Block,
        solvers: &mut Solvers,
        times: &mut [SolveTimes],
    ) -> Result<Vec<Vec<SampleOutcome>>, SimError> {
        let nc = times.len();
        let mut out: Vec<Vec<SampleOutcome>> = vec![Vec::with_capacity(block.loops.len()); nc];
        for (i, scenario) in block.scenarios.iter().enumerate() {
            for slot in 0..nc {
                let solver = solvers.for_design(slot, &block.designs[i][slot], &self.qp)?;
                let (o, _) = closed_loop::run(
                    plan,
                    &block.loops[i][slot],
                    scenario,
                    solver,
                    &mut times[slot],
                    None,
                );
                out[slot].push(o);
            }
        }
        Ok(out)
    }
}

/// The streaming blocks of `plan`: consecutive samples, at most [`BLOCK_SAMPLES`] each, a
/// block ending where a plant variant ends when one starts in it (so the runs of one plant —
/// a draw flown through a grid of gusts — stay in one block and fill the lanes of one kernel
/// call on that plant, instead of a few of them filling a call of their own). A variant
/// longer than a block is cut at the block size.
fn block_ranges(plan: &Plan) -> Vec<std::ops::Range<usize>> {
    let n = plan.samples();
    let variant = |s: usize| plan.source.variant_of(s);
    let mut out = Vec::with_capacity(n.div_ceil(BLOCK_SAMPLES));
    let mut start = 0;
    while start < n {
        let mut end = (start + BLOCK_SAMPLES).min(n);
        if end < n {
            let v = variant(end);
            let mut first = end;
            while first > start && variant(first - 1) == v {
                first -= 1;
            }
            if first > start {
                end = first;
            }
        }
        out.push(start..end);
        start = end;
    }
    out
}

/// Runs `f` over the blocks of `plan` in parallel and assembles the outcomes by sample index
/// (identical for any thread count). `f` gets a worker state made by `init`.
pub fn simulate_blocks<W: Send>(
    plan: &Plan,
    controllers: &[usize],
    progress: &dyn Progress,
    init: impl Fn() -> W + Sync + Send,
    f: impl Fn(&mut W, &Block, &mut [SolveTimes]) -> Result<Vec<Vec<SampleOutcome>>, SimError>
    + Sync
    + Send,
) -> Result<Outcomes, SimError> {
    let nc = controllers.len();
    let ranges = block_ranges(plan);
    let blocks = ranges.len();
    type Done = Vec<(usize, Vec<Vec<SampleOutcome>>)>;
    type Acc<W> = (W, Done, Vec<SolveTimes>);
    let parts: Vec<(Done, Vec<SolveTimes>)> = (0..blocks)
        .into_par_iter()
        .try_fold(
            || -> Acc<W> { (init(), Vec::new(), vec![SolveTimes::new(); nc]) },
            |(mut w, mut done, mut times), b| {
                let range = ranges[b].clone();
                let len = range.len();
                let block = build_block(plan, controllers, range)?;
                done.push((b, f(&mut w, &block, &mut times)?));
                progress.inc(len as u64);
                Ok::<_, SimError>((w, done, times))
            },
        )
        .map(|r| r.map(|(_, done, times)| (done, times)))
        .collect::<Result<_, _>>()?;
    let mut times = vec![SolveTimes::new(); nc];
    let mut done: Vec<(usize, Vec<Vec<SampleOutcome>>)> = Vec::with_capacity(blocks);
    for (d, t) in parts {
        done.extend(d);
        for (a, b) in times.iter_mut().zip(&t) {
            a.merge(b);
        }
    }
    done.sort_by_key(|(b, _)| *b);
    let mut runs: Vec<Vec<SampleOutcome>> =
        (0..nc).map(|_| Vec::with_capacity(plan.samples())).collect();
    for (_, per_controller) in done {
        for (slot, outcomes) in per_controller.into_iter().enumerate() {
            runs[slot].extend(outcomes);
        }
    }
    let handed_off = vec![None; runs.len()];
    Ok(Outcomes { runs, solve_times: times, handed_off })
}

/// Sets up every nominal QP once, so setup errors surface before the parallel loop.
pub fn check_qp_setup(
    plan: &Plan,
    controllers: &[usize],
    settings: &QpSettings,
) -> Result<(), SimError> {
    for &c in controllers {
        let d = &plan.controllers[c].nominal;
        if let Law::Qp(q) = &d.law {
            QpSolver::new(q, settings)
                .map_err(|message| SimError::QpSetup { controller: d.name.clone(), message })?;
        }
    }
    Ok(())
}

/// The batched CPU backend: samples of one controller in SIMD lanes ([`batched`]), f64
/// (equal to the reference bit for bit) or f32. `Zero` and `Affine` laws in both; `Qp` laws
/// in f64 only, each lane solved by the worker's [`QpSolver`] at its controller ticks, with
/// the reference's counters and solve times. In f32 it refuses them
/// ([`Unsupported::QpLawF32`]): θ and the command would be rounded around an f64 QP, so a
/// run at f32 sends them on (to the f64 reference) and their results keep the reference's
/// precision.
#[derive(Debug, Clone)]
pub struct BatchedBackend {
    /// Precision of the lanes.
    pub precision: Precision,
    /// QP solver settings for `Qp` laws.
    pub qp: QpSettings,
}

impl BatchedBackend {
    fn lanes(&self) -> usize {
        match self.precision {
            Precision::F64 => batched::LANES_F64,
            Precision::F32 => batched::LANES_F32,
        }
    }

    /// Lanes of the narrow kernel, for runs on one plant.
    fn plant_lanes(&self) -> usize {
        match self.precision {
            Precision::F64 => batched::PLANT_LANES_F64,
            Precision::F32 => batched::PLANT_LANES_F32,
        }
    }

    /// Runs one built block: outcomes per asked controller (in block order), a `Qp` law's
    /// Clarabel call times added to `times[slot]` (also the GPU backend's fallback).
    ///
    /// Lanes of one kernel call share a `Qp` law's solver, so they must share its design:
    /// a QP slot is cut into groups of consecutive samples closed by one design (all of them
    /// unless the study redesigns per variant), each group into calls of at most the lane
    /// count. Other laws are cut by lane count, except that a run of consecutive samples on
    /// one plant variant shorter than the lane count and at least half of
    /// [`batched::PLANT_LANES_F64`] / [`batched::PLANT_LANES_F32`] (a draw flown through a
    /// grid of gusts) goes to the narrow kernel on its own, whose products read the shared
    /// plant once per tile of rows. Lanes do not depend on one another, so the grouping changes no result.
    pub(crate) fn run_block(
        &self,
        plan: &Plan,
        block: &Block,
        solvers: &mut Solvers,
        times: &mut [SolveTimes],
    ) -> Result<Vec<Vec<SampleOutcome>>, SimError> {
        let f32 = self.precision == Precision::F32;
        let n = block.scenarios.len();
        let scenarios: Vec<&Scenario> = block.scenarios.iter().map(|s| s.as_ref()).collect();
        // Each sample's gust on the step grid, evaluated once for every controller.
        let gusts: Vec<Option<Arc<GustTable>>> = (0..n)
            .map(|i| {
                let (g, field) = (scenarios[i].gust.as_ref()?, &block.loops[i].first()?.field);
                Some(Arc::new(g.table(&g.stations(field), plan.settings.dt_s)))
            })
            .collect();
        let mut out = Vec::with_capacity(times.len());
        for (slot, slot_times) in times.iter_mut().enumerate() {
            let loops: Vec<&LoopData> = block.loops.iter().map(|l| l[slot].as_ref()).collect();
            let mut outcomes = Vec::with_capacity(n);
            let mut start = 0;
            while start < n {
                let design = &block.designs[start][slot];
                let solver = solvers.for_design(slot, design, &self.qp)?;
                // A short run on one plant variant (a draw across a grid) goes to the narrow
                // kernel, whose products are tiled over the shared plant; a run that fills
                // the wide kernel (a study on one plant) stays there: its matrices are shared
                // too, and the rest of the step costs less per lane on more lanes.
                let plant_lanes = self.plant_lanes();
                let same_plant = loops[start..]
                    .iter()
                    .take(self.lanes())
                    .take_while(|d| std::ptr::eq(**d, loops[start]))
                    .count();
                let narrow =
                    solver.is_none() && 2 * same_plant >= plant_lanes && same_plant < self.lanes();
                let mut end = if narrow {
                    start + same_plant.min(plant_lanes)
                } else {
                    (start + self.lanes()).min(n)
                };
                if solver.is_some() {
                    let same = block.designs[start..end].iter();
                    end = start + same.take_while(|d| Arc::ptr_eq(&d[slot], design)).count();
                }
                let (l, s, g) = (&loops[start..end], &scenarios[start..end], &gusts[start..end]);
                let o = if solver.is_none() && !loops[start].is_qp() {
                    let tracked = solvers.tracked[slot];
                    let (o, needed) = batched::run_samples_untracked(f32, plan, l, s, g, tracked);
                    solvers.tracked[slot] = 2 * needed > end - start;
                    o
                } else {
                    batched::run_samples(f32, plan, l, s, g, solver, slot_times, None).0
                };
                outcomes.extend(o);
                start = end;
            }
            out.push(outcomes);
        }
        Ok(out)
    }
}

impl Backend for BatchedBackend {
    fn name(&self) -> String {
        format!("cpu-batched-{}", self.precision.as_str())
    }

    fn precision(&self) -> Precision {
        self.precision
    }

    fn supports(&self, plan: &Plan, controller: usize) -> Result<(), Unsupported> {
        match (&plan.controllers[controller].nominal.law, self.precision) {
            (Law::Qp(_), Precision::F32) => Err(Unsupported::QpLawF32),
            _ => Ok(()),
        }
    }

    fn simulate(
        &self,
        plan: &Plan,
        controllers: &[usize],
        progress: &dyn Progress,
    ) -> Result<Outcomes, SimError> {
        check_qp_setup(plan, controllers, &self.qp)?;
        let nc = controllers.len();
        simulate_blocks(
            plan,
            controllers,
            progress,
            || Solvers::new(nc),
            |solvers, block, times| self.run_block(plan, block, solvers, times),
        )
    }

    fn trajectory(
        &self,
        plan: &Plan,
        sample: usize,
        controller: usize,
        record_steps: usize,
    ) -> Result<(SampleOutcome, Trajectory), SimError> {
        let block = build_block(plan, &[controller], sample..sample + 1)?;
        let mut solvers = Solvers::new(1);
        let solver = solvers.for_design(0, &block.designs[0][0], &self.qp)?;
        let mut times = SolveTimes::new();
        let (mut out, t) = batched::run_samples(
            self.precision == Precision::F32,
            plan,
            &[block.loops[0][0].as_ref()],
            &[block.scenarios[0].as_ref()],
            &[],
            solver,
            &mut times,
            Some(record_steps),
        );
        Ok((out.remove(0), t.expect("recording was asked")))
    }
}

impl Backend for CpuBackend {
    fn name(&self) -> String {
        "cpu-scalar".into()
    }

    fn precision(&self) -> Precision {
        Precision::F64
    }

    fn supports(&self, _plan: &Plan, _controller: usize) -> Result<(), Unsupported> {
        Ok(())
    }

    fn simulate(
        &self,
        plan: &Plan,
        controllers: &[usize],
        progress: &dyn Progress,
    ) -> Result<Outcomes, SimError> {
        check_qp_setup(plan, controllers, &self.qp)?;
        let nc = controllers.len();
        simulate_blocks(
            plan,
            controllers,
            progress,
            || Solvers::new(nc),
            |solvers, block, times| self.run_block(plan, block, solvers, times),
        )
    }

    fn trajectory(
        &self,
        plan: &Plan,
        sample: usize,
        controller: usize,
        record_steps: usize,
    ) -> Result<(SampleOutcome, Trajectory), SimError> {
        let block = build_block(plan, &[controller], sample..sample + 1)?;
        let mut solvers = Solvers::new(1);
        let solver = solvers.for_design(0, &block.designs[0][0], &self.qp)?;
        let mut times = SolveTimes::new();
        let (o, t) = closed_loop::run(
            plan,
            &block.loops[0][0],
            &block.scenarios[0],
            solver,
            &mut times,
            Some(record_steps),
        );
        Ok((o, t.expect("recording was asked")))
    }
}
