//! [`GpuBackend`]: the [`Backend`] that runs `Affine` and `Zero` laws in the closed-loop WGSL
//! kernel ([`super::closed_loop`]), f32 everywhere or f64 where the adapter has `SHADER_F64`,
//! and `Qp` laws in f64: the device tries the unconstrained shortcut and the explicit
//! partition, and hands the lanes they do not serve to Clarabel on the CPU at that tick
//! ([`super::closed_loop::GpuQp`]).
//!
//! It streams the plan in blocks as the CPU backends do (each block's variants built and
//! compiled once, on rayon, then dropped), only larger ([`GPU_BLOCK_SAMPLES`]), so the device
//! gets enough lanes and memory stays O(samples × metrics). A device failure mid-run (lost,
//! out of memory, internal error) finishes the remaining blocks on the batched CPU kernels at
//! the same precision, with one line on stderr saying so; any other GPU error is a
//! [`SimError`].

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

use super::closed_loop::{ClosedLoopKernel, ClosedLoopSettings, GpuQp};
use super::shader::MAX_STATES;
use super::{GpuContext, GpuError};
use crate::control::Law;
use crate::sim::cpu::{BLOCK_SAMPLES, BatchedBackend, Block, Solvers, build_block, check_qp_setup};
use crate::sim::gpu::chunk;
use crate::sim::loop_data::LoopData;
use crate::sim::qp::QpSettings;
use crate::sim::{
    Backend, Outcomes, Plan, Precision, Progress, SampleOutcome, Scenario, SimError, SolveTimes,
    Trajectory, Unsupported,
};

/// Samples per streamed block on the GPU: enough lanes to fill a large device, while the
/// host keeps only one block's compiled loops at a time.
pub const GPU_BLOCK_SAMPLES: usize = 65_536;

/// The wgpu closed-loop backend.
pub struct GpuBackend {
    ctx: GpuContext,
    precision: Precision,
    /// None when f64 was asked of an adapter without `SHADER_F64` (`supports` says so).
    kernel: Option<ClosedLoopKernel>,
    settings: ClosedLoopSettings,
    block_samples: usize,
    /// Set once a device failure has moved the run to the CPU.
    failed: AtomicBool,
    /// Serialises runs on the device (one queue, one run at a time).
    busy: Mutex<()>,
    /// Settings of the host's QP solvers (`Qp` laws).
    qp: QpSettings,
}

impl std::fmt::Debug for GpuBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuBackend")
            .field("adapter", &self.ctx.adapter().name)
            .field("precision", &self.precision)
            .finish()
    }
}

impl GpuBackend {
    /// The backend on `ctx` at `precision`; compiles the kernel (a shader that does not
    /// validate is an `Err`). f64 on an adapter without `SHADER_F64` opens, and `supports`
    /// refuses every controller with [`Unsupported::NoF64`].
    pub fn new(ctx: GpuContext, precision: Precision) -> Result<Self, GpuError> {
        let kernel = if precision == Precision::F64 && !ctx.supports_f64() {
            None
        } else {
            Some(ClosedLoopKernel::new(&ctx, precision)?)
        };
        Ok(GpuBackend {
            ctx,
            precision,
            kernel,
            settings: ClosedLoopSettings::default(),
            block_samples: GPU_BLOCK_SAMPLES,
            failed: AtomicBool::new(false),
            busy: Mutex::new(()),
            qp: QpSettings::default(),
        })
    }

    /// The same backend with `qp` for the host's QP solvers.
    pub fn with_qp(mut self, qp: QpSettings) -> Self {
        self.qp = qp;
        self
    }

    /// The same backend with other chunk and dispatch settings (tests force tiny chunks).
    pub fn with_settings(mut self, settings: ClosedLoopSettings) -> Self {
        self.settings = settings;
        self
    }

    /// The same backend with `samples` per streamed block (≥ 1).
    pub fn with_block_samples(mut self, samples: usize) -> Self {
        self.block_samples = samples.max(1);
        self
    }

    /// The GPU context.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// The batched CPU kernel at this precision, with the same QP settings.
    fn cpu(&self) -> BatchedBackend {
        BatchedBackend { precision: self.precision, qp: self.qp.clone() }
    }

    /// Builds samples `range` on rayon in CPU-sized pieces and joins them into one block.
    fn build(
        &self,
        plan: &Plan,
        controllers: &[usize],
        range: std::ops::Range<usize>,
    ) -> Result<Block, SimError> {
        let pieces: Vec<std::ops::Range<usize>> = chunk::chunks(range.len(), BLOCK_SAMPLES)
            .map(|r| range.start + r.start..range.start + r.end)
            .collect();
        let parts: Vec<Block> = pieces
            .into_par_iter()
            .map(|r| build_block(plan, controllers, r))
            .collect::<Result<_, _>>()?;
        let mut block = Block::empty(range.start, range.len());
        for p in parts {
            block.append(p);
        }
        Ok(block)
    }

    /// Runs one block on the device: outcomes per asked controller.
    fn run_block(
        &self,
        kernel: &ClosedLoopKernel,
        plan: &Plan,
        block: &Block,
        progress: &dyn Progress,
        solve_times: &mut [SolveTimes],
        handed_off: &mut [Option<u64>],
    ) -> Result<Vec<Vec<SampleOutcome>>, GpuError> {
        let nc = block.loops.first().map_or(0, Vec::len);
        let n = block.scenarios.len();
        let scenarios: Vec<&Scenario> = block.scenarios.iter().map(|s| s.as_ref()).collect();
        let mut out = Vec::with_capacity(nc);
        // Progress in samples: this block's n, shared out over controllers and windows.
        let mut reported = 0u64;
        for slot in 0..nc {
            let loops: Vec<&LoopData> = block.loops.iter().map(|l| l[slot].as_ref()).collect();
            let mut tick = |frac: f64| {
                let target = ((slot as f64 + frac) / nc as f64 * n as f64).floor() as u64;
                if target > reported {
                    progress.inc(target - reported);
                    reported = target;
                }
            };
            let designs: Vec<&std::sync::Arc<crate::control::Controller>> =
                block.designs.iter().map(|d| &d[slot]).collect();
            let mut qp =
                matches!(designs.first().map(|d| &d.law), Some(Law::Qp(_))).then(|| GpuQp {
                    designs: &designs,
                    settings: &self.qp,
                    times: &mut solve_times[slot],
                    handed_off: 0,
                });
            out.push(kernel.run(
                &self.ctx,
                plan,
                &loops,
                &scenarios,
                qp.as_mut(),
                &self.settings,
                &mut tick,
            )?);
            if let Some(q) = qp {
                *handed_off[slot].get_or_insert(0) += q.handed_off;
            }
        }
        if (n as u64) > reported {
            progress.inc(n as u64 - reported);
        }
        Ok(out)
    }
}

impl Backend for GpuBackend {
    fn name(&self) -> String {
        format!("gpu-{}", self.precision.as_str())
    }

    fn precision(&self) -> Precision {
        self.precision
    }

    fn adapter(&self) -> Option<String> {
        let a = self.ctx.adapter();
        Some(format!("{} (driver {} {})", a.name, a.driver, a.driver_info))
    }

    fn supports(&self, plan: &Plan, controller: usize) -> Result<(), Unsupported> {
        if matches!(plan.controllers[controller].nominal.law, Law::Qp(_))
            && self.precision == Precision::F32
        {
            return Err(Unsupported::QpLawF32);
        }
        if self.kernel.is_none() {
            return Err(Unsupported::NoF64 { adapter: self.ctx.adapter().name.clone() });
        }
        let (steps, outputs) = (plan.settings.steps, plan.signals.outputs);
        if plan.source.sensor_noise()
            && (steps as u64) * (outputs.div_ceil(2) as u64) > u64::from(u32::MAX)
        {
            return Err(Unsupported::SensorNoiseCounters { steps, outputs });
        }
        // The state dimension is the plant's; every variant of a family has the same. A
        // variant that does not build is `simulate`'s error to report, not a refusal.
        if plan.samples() > 0
            && let Ok(v) = plan.source.variant(plan.source.variant_of(0))
            && v.plant.nx() > MAX_STATES
        {
            return Err(Unsupported::StateDimension { states: v.plant.nx(), limit: MAX_STATES });
        }
        Ok(())
    }

    fn simulate(
        &self,
        plan: &Plan,
        controllers: &[usize],
        progress: &dyn Progress,
    ) -> Result<Outcomes, SimError> {
        let n = plan.samples();
        let nc = controllers.len();
        let mut runs: Vec<Vec<SampleOutcome>> = (0..nc).map(|_| Vec::with_capacity(n)).collect();
        check_qp_setup(plan, controllers, &self.qp)?;
        let _device = self.busy.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        // The CPU fallback's state.
        let mut solvers = Solvers::new(nc);
        let mut solve_times = vec![SolveTimes::new(); nc];
        let mut handed_off = vec![None; nc];
        for range in chunk::chunks(n, self.block_samples) {
            let len = range.len() as u64;
            let block = self.build(plan, controllers, range)?;
            let on_gpu = match (&self.kernel, self.failed.load(Ordering::Relaxed)) {
                (Some(kernel), false) => match self.run_block(
                    kernel,
                    plan,
                    &block,
                    progress,
                    &mut solve_times,
                    &mut handed_off,
                ) {
                    Ok(out) => Some(out),
                    Err(e) if e.is_device_failure() => {
                        eprintln!("{}", e.fallback_line());
                        self.failed.store(true, Ordering::Relaxed);
                        None
                    }
                    Err(e) => return Err(SimError::Gpu(e)),
                },
                (None, _) => {
                    return Err(SimError::Gpu(GpuError::NoF64 {
                        adapter: self.ctx.adapter().name.clone(),
                    }));
                }
                (Some(_), true) => None,
            };
            let per_controller = match on_gpu {
                Some(out) => out,
                None => {
                    let out = self.cpu().run_block(plan, &block, &mut solvers, &mut solve_times)?;
                    progress.inc(len);
                    out
                }
            };
            for (slot, outcomes) in per_controller.into_iter().enumerate() {
                runs[slot].extend(outcomes);
            }
        }
        Ok(Outcomes { runs, solve_times, handed_off })
    }

    /// The few recorded re-runs (nominal and worst-case figures) go to the batched CPU
    /// kernel at the same precision: a recorded history per step is host work, and the
    /// outcome it returns is the CPU twin's of the same loop.
    fn trajectory(
        &self,
        plan: &Plan,
        sample: usize,
        controller: usize,
        record_steps: usize,
    ) -> Result<(SampleOutcome, Trajectory), SimError> {
        self.cpu().trajectory(plan, sample, controller, record_steps)
    }
}
