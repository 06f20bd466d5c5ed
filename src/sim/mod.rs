//! Simulation: the [`Plan`], per-sample outcomes, the [`Backend`] trait and the backends
//! (the CPU reference in [`cpu`]; the Clarabel runner for QP laws in [`qp`]; exact linear
//! stability in [`stability`]).

pub mod backend;
pub mod cpu;
pub mod gpu;
pub mod loop_data;
pub mod outcome;
pub mod plan;
pub mod qp;
pub mod signal;
pub mod stability;
pub mod trajectory;
pub mod verdict;

pub use backend::{BackendChoice, Opened, open_backend, open_backend_with};
pub use loop_data::LoopData;
pub use plan::{
    ControllerSet, FixedSource, GustInput, Plan, ReferenceStep, Sample, SampleSource, Scenario,
    SensorNoise, SimSettings, TurbulenceInput, Variant,
};
pub use signal::{MetricKind, MetricSpec, SignalSet};
pub use trajectory::Trajectory;
pub use verdict::{Evidence, Reason, VerdictSettings};

/// Per-sample outcome of one closed loop: data, never an error. The rule that assigns it is
/// documented in [`verdict`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SampleStatus {
    /// Linear loop (no limiter active), spectral radius < 1.
    Stable,
    /// Linear loop (no limiter active), spectral radius ≥ 1.
    Unstable,
    /// Simulated loop: every state and command settled by the end of the window.
    Settled,
    /// Simulated loop still decaying at the end of the window (converging, not settled).
    Converging,
    /// Persistently excited loop (turbulence) whose response stayed bounded.
    Bounded,
    /// Simulated loop with a sustained oscillation (limit cycle) at the end of the window.
    LimitCycle,
    /// Non-finite, beyond its own scale or the bound, growing, or drifting.
    Diverged,
    /// At least one QP solve did not return a solution (the previous command was held).
    SolverFailed,
}

impl SampleStatus {
    /// Every status, in report order.
    pub const ALL: [SampleStatus; 8] = [
        SampleStatus::Stable,
        SampleStatus::Unstable,
        SampleStatus::Settled,
        SampleStatus::Converging,
        SampleStatus::Bounded,
        SampleStatus::LimitCycle,
        SampleStatus::Diverged,
        SampleStatus::SolverFailed,
    ];
    /// The failure modes counted in p_fail unless a study says otherwise.
    pub const DEFAULT_FAILURES: [SampleStatus; 4] = [
        SampleStatus::Unstable,
        SampleStatus::Diverged,
        SampleStatus::LimitCycle,
        SampleStatus::SolverFailed,
    ];
    /// Name used in files.
    pub fn as_str(&self) -> &'static str {
        match self {
            SampleStatus::Stable => "stable",
            SampleStatus::Unstable => "unstable",
            SampleStatus::Settled => "settled",
            SampleStatus::Converging => "converging",
            SampleStatus::Bounded => "bounded",
            SampleStatus::LimitCycle => "limit_cycle",
            SampleStatus::Diverged => "diverged",
            SampleStatus::SolverFailed => "solver_failed",
        }
    }
    /// Parses a name used in files.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == name)
    }
}

/// QP statistics of one run. Controller steps of the law = `solves` + `unconstrained`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct QpCounters {
    /// Clarabel calls.
    pub solves: u64,
    /// Steps served by the feasible unconstrained minimiser (region 0), without calling
    /// Clarabel.
    pub unconstrained: u64,
    /// Steps served by another region of the explicit partition, without calling Clarabel.
    pub explicit: u64,
    /// Steps served by the lane's warm start (its last certified active set, certified
    /// again), without calling Clarabel.
    pub warm: u64,
    /// Clarabel calls that wrote no command: no `Solved`/`AlmostSolved` after the retry, and
    /// no certified polish of the last iterate.
    pub failures: u64,
    /// Clarabel calls retried on a solver set up for the step's data (the reused solver had
    /// stopped without a solution).
    pub retries: u64,
    /// Clarabel answers whose polish failed its certificate (the interior-point answer was
    /// applied).
    pub polish_fallbacks: u64,
    /// Interior-point iterations, summed.
    pub iterations: u64,
}

impl QpCounters {
    /// Counts one step.
    pub fn add(&mut self, step: &qp::QpStep) {
        match step.route {
            qp::QpRoute::Unconstrained => {
                self.unconstrained += 1;
                return;
            }
            qp::QpRoute::Explicit(_) => {
                self.explicit += 1;
                return;
            }
            qp::QpRoute::Warm => {
                self.warm += 1;
                return;
            }
            _ => {}
        }
        self.solves += 1;
        self.iterations += u64::from(step.iterations);
        self.retries += u64::from(step.retried);
        match step.route {
            qp::QpRoute::Failed => self.failures += 1,
            qp::QpRoute::PolishRejected(_) => self.polish_fallbacks += 1,
            _ => {}
        }
    }

    /// Controller steps of the QP law.
    pub fn steps(&self) -> u64 {
        self.solves + self.unconstrained + self.explicit + self.warm
    }
}

/// Outcome of one (sample, controller) run.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleOutcome {
    /// Status.
    pub status: SampleStatus,
    /// What decided the status.
    pub evidence: Evidence,
    /// Spectral radius of the linear(ised) loop over one controller period (monodromy; the
    /// unconstrained law for QP laws, limiters ignored).
    pub spectral_radius: f64,
    /// Whether any limiter clipped during the run.
    pub limited: bool,
    /// Metric values, in `Plan::metrics` order (NaN where undefined).
    pub metrics: Vec<f64>,
    /// QP counters (zero for non-QP laws).
    pub qp: QpCounters,
}

/// A wall-time histogram (log-spaced bins, so memory stays O(1) per run).
#[derive(Debug, Clone, PartialEq)]
pub struct TimeHistogram {
    /// Counts per bin.
    pub bins: Vec<u64>,
    /// Largest time seen (µs).
    pub max_us: f64,
}

impl TimeHistogram {
    const BINS: usize = 1200;
    const LO_US: f64 = 0.1;
    const DECADES: f64 = 6.0;

    /// Empty histogram.
    pub fn new() -> Self {
        TimeHistogram { bins: vec![0; Self::BINS], max_us: 0.0 }
    }
    /// Adds one time.
    pub fn add(&mut self, us: f64) {
        let pos = ((us.max(Self::LO_US) / Self::LO_US).log10() / Self::DECADES * Self::BINS as f64)
            as usize;
        self.bins[pos.min(Self::BINS - 1)] += 1;
        self.max_us = self.max_us.max(us);
    }
    /// Merges another histogram.
    pub fn merge(&mut self, other: &TimeHistogram) {
        for (a, b) in self.bins.iter_mut().zip(&other.bins) {
            *a += b;
        }
        self.max_us = self.max_us.max(other.max_us);
    }
    /// Number of times recorded.
    pub fn count(&self) -> u64 {
        self.bins.iter().sum()
    }
    /// Quantile (bin centre; resolution 1.2% of the value; NaN when empty).
    pub fn quantile_us(&self, p: f64) -> f64 {
        let n = self.count();
        if n == 0 {
            return f64::NAN;
        }
        let target = (p * n as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (i, c) in self.bins.iter().enumerate() {
            acc += c;
            if acc >= target {
                let centre = (i as f64 + 0.5) / Self::BINS as f64 * Self::DECADES;
                return (Self::LO_US * 10f64.powf(centre)).min(self.max_us);
            }
        }
        self.max_us
    }
}

impl Default for TimeHistogram {
    fn default() -> Self {
        Self::new()
    }
}

/// Per-solve wall times of a QP law: the steps that called Clarabel (with their polish,
/// retry and any failed warm start before them), and apart the steps a warm start served.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SolveTimes {
    /// Clarabel calls.
    pub clarabel: TimeHistogram,
    /// Warm-start steps.
    pub warm: TimeHistogram,
}

impl SolveTimes {
    /// Empty histograms.
    pub fn new() -> Self {
        Self::default()
    }
    /// Adds one QP step's time where it belongs: a Clarabel call, or a warm-start step (the
    /// shortcut and the partition are not timed).
    pub fn record(&mut self, step: &qp::QpStep) {
        if step.called_clarabel() {
            self.clarabel.add(step.time_us);
        } else if step.route == qp::QpRoute::Warm {
            self.warm.add(step.time_us);
        }
    }
    /// Merges another run's times.
    pub fn merge(&mut self, other: &SolveTimes) {
        self.clarabel.merge(&other.clarabel);
        self.warm.merge(&other.warm);
    }
}

/// What a backend returns: outcomes\[controller\]\[sample\] for the controllers it was
/// asked to run (in that order), and QP timings per controller.
#[derive(Debug, Clone)]
pub struct Outcomes {
    /// Outcomes by controller, then sample.
    pub runs: Vec<Vec<SampleOutcome>>,
    /// Per-solve times per controller (empty for non-QP laws).
    pub solve_times: Vec<SolveTimes>,
    /// Per controller: the `Qp`-law steps a device handed to the host's solvers (None where
    /// the host ran the whole loop: CPU backends, laws that are not QPs).
    pub handed_off: Vec<Option<u64>>,
}

/// Numeric precision of a backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// 64-bit.
    F64,
    /// 32-bit.
    F32,
}

impl Precision {
    /// Name used in files.
    pub fn as_str(&self) -> &'static str {
        match self {
            Precision::F64 => "f64",
            Precision::F32 => "f32",
        }
    }
}

/// Why a backend cannot run a controller (the run sends it to the CPU reference instead).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Unsupported {
    /// A QP law in f32 lanes: its QP data and solver are f64, so the law runs where the loop
    /// is f64 too (the batched kernel at f64, or the reference).
    #[error("a QP law runs in f64 lanes only (its QP data and solver are f64)")]
    QpLawF32,
    /// The loop is larger than the kernel supports.
    #[error("{states} states exceed the kernel limit of {limit}")]
    StateDimension {
        /// States of the loop.
        states: usize,
        /// The kernel's limit.
        limit: usize,
    },
    /// The kernel's 32-bit sensor-noise counters (step × ⌈outputs/2⌉) would wrap.
    #[error("sensor noise over {steps} steps and {outputs} outputs needs counters beyond 2^32")]
    SensorNoiseCounters {
        /// Steps of the run.
        steps: usize,
        /// Plant outputs.
        outputs: usize,
    },
    /// f64 was asked for and the adapter has no SHADER_F64.
    #[error("adapter `{adapter}` has no f64 support")]
    NoF64 {
        /// Adapter name.
        adapter: String,
    },
}

/// Simulation errors (setup problems only; per-sample trouble is a `SampleStatus`).
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A QP could not be set up.
    #[error("controller `{controller}`: QP setup failed: {message}")]
    QpSetup {
        /// Controller name.
        controller: String,
        /// Solver message.
        message: String,
    },
    /// A sample's plant variant or scenario could not be built.
    #[error("sample {sample}: {message}")]
    Sample {
        /// Sample index.
        sample: usize,
        /// What went wrong.
        message: String,
    },
    /// A backend failed (GPU device lost, out of memory, shader error).
    #[error("backend `{backend}`: {message}")]
    Backend {
        /// Backend name.
        backend: String,
        /// What went wrong.
        message: String,
    },
    /// The GPU backend failed (no adapter, shader, memory, device lost).
    #[error("GPU backend: {0}")]
    Gpu(#[from] gpu::GpuError),
}

/// Progress reporting (the CLI draws a bar; the library only counts).
pub trait Progress: Sync {
    /// `n` more units done.
    fn inc(&self, n: u64);
}

/// No progress reporting.
pub struct NoProgress;

impl Progress for NoProgress {
    fn inc(&self, _n: u64) {}
}

/// A simulation backend. The run asks `supports` per controller and sends what a backend
/// cannot run to the CPU reference; reports never simulate, they ask `trajectory`.
pub trait Backend: Sync {
    /// Name ("cpu-scalar", "cpu-batched-f64", "gpu-f32", …).
    fn name(&self) -> String;
    /// Precision.
    fn precision(&self) -> Precision;
    /// The device it runs on, for `run.json` (GPU adapter and driver; None on the CPU).
    fn adapter(&self) -> Option<String> {
        None
    }
    /// Whether this backend runs controller `controller` of `plan`.
    fn supports(&self, plan: &Plan, controller: usize) -> Result<(), Unsupported>;
    /// Simulates every sample of `plan` with each of `controllers`; progress counts samples.
    fn simulate(
        &self,
        plan: &Plan,
        controllers: &[usize],
        progress: &dyn Progress,
    ) -> Result<Outcomes, SimError>;
    /// Re-runs one (sample, controller) with the first `record_steps` steps of its
    /// trajectory recorded (nominal and worst-case figures; bounded memory).
    fn trajectory(
        &self,
        plan: &Plan,
        sample: usize,
        controller: usize,
        record_steps: usize,
    ) -> Result<(SampleOutcome, Trajectory), SimError>;
}

#[cfg(test)]
mod tests {
    use super::qp::{QpRoute, QpStep};
    use super::*;

    #[test]
    fn solve_times_keep_clarabel_calls_and_warm_steps_apart() {
        let step = |route, time_us| QpStep { route, iterations: 0, retried: false, time_us };
        let mut t = SolveTimes::new();
        for us in [200.0, 220.0, 240.0] {
            t.record(&step(QpRoute::Polished, us));
        }
        t.record(&step(QpRoute::Warm, 20.0));
        t.record(&step(QpRoute::Unconstrained, 0.0));
        t.record(&step(QpRoute::Explicit(3), 0.0));
        assert_eq!((t.clarabel.count(), t.warm.count()), (3, 1));
        let (median, warm) = (t.clarabel.quantile_us(0.5), t.warm.quantile_us(0.5));
        assert!((median / 220.0 - 1.0).abs() < 0.012 && (warm / 20.0 - 1.0).abs() < 0.012);
        assert_eq!((t.clarabel.max_us, t.warm.max_us), (240.0, 20.0));
        let mut merged = SolveTimes::new();
        merged.merge(&t);
        merged.merge(&t);
        assert_eq!((merged.clarabel.count(), merged.warm.count()), (6, 2));
        assert!(SolveTimes::new().warm.quantile_us(0.5).is_nan());
    }
}
