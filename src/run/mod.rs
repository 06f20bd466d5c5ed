//! The main job: a validated [`Study`] → nominal designs → seeded samples → [`Plan`] →
//! backend → reductions, statistics, checks → [`Results`] (what the report writers render).
//! No files and no printing here; progress goes through [`Progress`].

pub mod bench;
pub mod envelope;
pub mod explicit;
pub mod memory;
pub mod plan;

use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;

use crate::control::{self, Controller, ControllerSpec, EstimatorSpec, LawSpec};
use crate::sampling::{self, Design};
use crate::sim::cpu::{BatchedBackend, CpuBackend};
use crate::sim::qp::QpSettings;
use crate::sim::{
    Backend, BackendChoice, MetricKind, MetricSpec, Outcomes, Plan, Precision, Progress,
    SampleOutcome, SampleStatus, Trajectory, stability,
};
use crate::stats::{self, MetricSummary, Worst};
use crate::study::{Check, Quantity, Statistic, Study, UncertainTarget};
use plan::{design_all, make_variant};

/// Options that override the study file (CLI flags).
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Override `[study] samples`.
    pub samples: Option<usize>,
    /// Override `[study] seed`.
    pub seed: Option<u64>,
    /// The backend asked for.
    pub backend: BackendChoice,
    /// Its precision (default f64 on the CPU).
    pub precision: Option<Precision>,
    /// Settings of the online QP solves (`Qp` laws; not a CLI flag: for comparisons).
    pub qp: QpSettings,
}

/// Stage progress: the CLI draws one bar per stage.
pub trait StageProgress: Sync {
    /// A stage starts with `total` units.
    fn stage(&self, name: &str, total: u64) -> Box<dyn Progress + '_>;
}

/// No progress display.
pub struct Quiet;

impl StageProgress for Quiet {
    fn stage(&self, _name: &str, _total: u64) -> Box<dyn Progress + '_> {
        Box::new(crate::sim::NoProgress)
    }
}

/// Which backend ran a controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// Backend name.
    pub backend: String,
    /// Why the chosen backend could not run it (None: it did).
    pub unsupported: Option<String>,
    /// A `Qp` law on the GPU: the controller steps the device handed to the CPU's solvers
    /// (neither the unconstrained shortcut nor the device's search of the partition served
    /// them). None where the CPU ran the whole loop.
    pub handed_off: Option<u64>,
}

/// Summary of one metric for one controller.
#[derive(Debug, Clone)]
pub struct MetricResult {
    /// Statistics over the Monte Carlo samples.
    pub summary: MetricSummary,
    /// Uncertain-parameter values of the worst sample.
    pub worst_params: Vec<(String, f64)>,
    /// Spearman rank correlation of each uncertain parameter with this metric.
    pub spearman: Vec<(String, Option<f64>)>,
}

/// How many samples of one controller got one status.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusCount {
    /// The status.
    pub status: SampleStatus,
    /// Runs with it.
    pub count: u64,
    /// Fraction of the runs.
    pub fraction: f64,
    /// Draws with at least one run in it (= `count` when each draw is one run).
    pub draws: u64,
    /// 95% Clopper–Pearson interval of the probability that a draw has a run in it.
    pub ci95: (f64, f64),
    /// Whether the study counts it as a failure.
    pub failure: bool,
}

/// Stability counts of one controller over the Monte Carlo.
///
/// The trials are the random draws: a draw is one point of the sampling design, run in
/// every grid cell and Monte Carlo scenario (`runs_per_draw` runs, consecutive in sample
/// order; one run when the study has neither). Runs of one draw share its random values
/// (one plant seen by every gust of a gust grid), so they are not independent trials: a
/// draw fails when any of its runs fails, and `p_fail` and its interval count draws.
#[derive(Debug, Clone, PartialEq)]
pub struct StabilityResult {
    /// Draws (independent trials).
    pub samples: u64,
    /// Runs (draws × runs per draw).
    pub runs: u64,
    /// Draws with at least one run whose status is in the study's failure set.
    pub failures: u64,
    /// Counts per status present, in [`SampleStatus::ALL`] order.
    pub by_status: Vec<StatusCount>,
    /// Failure probability estimate: failures / draws.
    pub p_fail: f64,
    /// 95% Clopper–Pearson interval.
    pub ci95: (f64, f64),
    /// Smallest and largest spectral radius of the linear(ised) loop.
    pub rho_range: (f64, f64),
}

impl StabilityResult {
    /// Counts `runs` (draws of `runs_per_draw` consecutive runs) against the failure set
    /// `failures`.
    pub fn of(runs: &[SampleOutcome], failures: &[SampleStatus], runs_per_draw: usize) -> Self {
        let per = runs_per_draw.max(1);
        debug_assert!(runs.len().is_multiple_of(per), "{} runs in draws of {per}", runs.len());
        let n = runs.chunks(per).len() as u64;
        let draws_with = |hit: &dyn Fn(&SampleOutcome) -> bool| -> u64 {
            runs.chunks(per).filter(|d| d.iter().any(hit)).count() as u64
        };
        let by_status: Vec<StatusCount> = SampleStatus::ALL
            .iter()
            .filter_map(|&status| {
                let count = runs.iter().filter(|o| o.status == status).count() as u64;
                let draws = draws_with(&|o| o.status == status);
                (count > 0).then(|| StatusCount {
                    status,
                    count,
                    fraction: count as f64 / runs.len() as f64,
                    draws,
                    ci95: stats::clopper_pearson(draws, n, 0.95),
                    failure: failures.contains(&status),
                })
            })
            .collect();
        let failed = draws_with(&|o| failures.contains(&o.status));
        let rhos = runs.iter().map(|o| o.spectral_radius).filter(|r| r.is_finite());
        let rho_range =
            rhos.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| (lo.min(r), hi.max(r)));
        StabilityResult {
            samples: n,
            runs: runs.len() as u64,
            failures: failed,
            by_status,
            p_fail: if n > 0 { failed as f64 / n as f64 } else { f64::NAN },
            ci95: stats::clopper_pearson(failed, n, 0.95),
            rho_range,
        }
    }
}

/// Why a sample is shown as a worst case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WorstBy {
    /// The worst failing sample (by failure severity, then spectral radius).
    Failure(SampleStatus),
    /// The worst sample by a metric (index into `Results::metrics`).
    Metric(usize),
}

/// A worst sample of one controller, re-run with its trajectory.
#[derive(Debug, Clone)]
pub struct WorstCase {
    /// Sample index.
    pub sample: usize,
    /// Why it is shown.
    pub by: WorstBy,
    /// Signal histories (bounded).
    pub trajectory: Arc<Trajectory>,
}

/// QP solve statistics of one controller.
#[derive(Debug, Clone, PartialEq)]
pub struct QpResult {
    /// Clarabel calls.
    pub solves: u64,
    /// Median per-solve time (µs; Clarabel calls with their polish).
    pub median_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// Largest (µs).
    pub max_us: f64,
    /// Controller steps of the law (Clarabel calls plus steps served by the unconstrained
    /// minimiser).
    pub steps: u64,
    /// Steps served by the feasible unconstrained minimiser, without Clarabel.
    pub unconstrained: u64,
    /// Steps served by another region of the explicit partition, without Clarabel.
    pub explicit: u64,
    /// Steps served by the lane's warm start (its last certified active set), without
    /// Clarabel.
    pub warm: u64,
    /// Median and 99th percentile of the warm-start steps' times (µs; NaN without any).
    pub warm_us: (f64, f64),
    /// Failed solves.
    pub failures: u64,
    /// Solves retried on a solver set up for the step's data.
    pub retries: u64,
    /// Clarabel answers whose active-set polish failed its certificate (the interior-point
    /// answer was applied).
    pub polish_fallbacks: u64,
    /// Mean interior-point iterations.
    pub mean_iterations: f64,
    /// Variables and constraints.
    pub size: (usize, usize),
}

impl QpResult {
    /// The share of controller steps that called Clarabel (NaN without steps).
    pub fn clarabel_fraction(&self) -> f64 {
        self.share(self.solves)
    }

    /// `n` as a share of the controller steps (NaN without steps).
    pub fn share(&self, n: u64) -> f64 {
        if self.steps == 0 { f64::NAN } else { n as f64 / self.steps as f64 }
    }
}

/// The nominal run of one scenario under one controller.
#[derive(Debug, Clone)]
pub struct NominalRun {
    /// Scenario name.
    pub scenario: String,
    /// Outcome.
    pub outcome: SampleOutcome,
    /// Signal histories.
    pub trajectory: Trajectory,
}

/// Everything about one controller.
#[derive(Debug, Clone)]
pub struct ControllerResult {
    /// Name.
    pub name: String,
    /// Kind.
    pub kind: String,
    /// Per metric, in `Results::metrics` order.
    pub metrics: Vec<MetricResult>,
    /// Stability over the Monte Carlo.
    pub stability: StabilityResult,
    /// QP statistics (Qp laws).
    pub qp: Option<QpResult>,
    /// Nominal runs, one per scenario.
    pub nominal: Vec<NominalRun>,
    /// Worst samples: the worst failing one (if any), then the worst by each metric.
    pub worst: Vec<WorstCase>,
    /// Nominal design.
    pub design: Arc<Controller>,
    /// Closed-loop eigenvalues of the nominal loop (discrete, per controller period).
    pub eigenvalues: Vec<(f64, f64)>,
}

/// A checked claim or criterion.
#[derive(Debug, Clone)]
pub struct CheckResult {
    /// The check.
    pub check: Check,
    /// Measured value (ratio when relative).
    pub measured: f64,
    /// Whether it holds.
    pub holds: bool,
}

/// Results of a run.
pub struct Results {
    /// The study.
    pub study: Arc<Study>,
    /// The chosen backend's name.
    pub backend: String,
    /// Why it was chosen (one line).
    pub backend_why: String,
    /// Its precision.
    pub precision: Precision,
    /// Its device (GPU adapter and driver), if any.
    pub adapter: Option<String>,
    /// Per controller: which backend ran it, and why not the chosen one.
    pub routes: Vec<Route>,
    /// Seed used.
    pub seed: u64,
    /// The Monte Carlo plan (variants, scenarios, samples).
    pub plan: Plan,
    /// Metric specs (study metrics plus any base metrics reductions needed).
    pub metrics: Vec<MetricSpec>,
    /// Names of the uncertain parameters.
    pub param_names: Vec<String>,
    /// Uncertain parameter values per sample.
    pub sample_params: Vec<Vec<f64>>,
    /// Names of the Monte Carlo scenarios (sample s runs scenario s mod their count).
    pub mc_scenarios: Vec<String>,
    /// Names of the verdict's tracked signals: the states, then `cmd:<actuator>`.
    pub tracked: Vec<String>,
    /// Outcomes\[controller\]\[sample\].
    pub outcomes: Outcomes,
    /// Per controller.
    pub controllers: Vec<ControllerResult>,
    /// Claims.
    pub claims: Vec<CheckResult>,
    /// Criteria.
    pub criteria: Vec<CheckResult>,
    /// Wall time per stage (s).
    pub timings: Vec<(String, f64)>,
    /// The stability envelope, when the study asks for one.
    pub envelope: Option<envelope::EnvelopeResult>,
}

impl Results {
    /// squall's values beside a published row: the row's metrics in its controller's
    /// nominal run at the row's scenario, or, for a row with `parameters`, in the first Monte
    /// Carlo sample of that scenario at those parameter values (to 1e-9 relative); NaN where
    /// there is no such run or metric.
    pub fn published_ours(&self, p: &crate::study::Published) -> Vec<f64> {
        let Some(ci) = self.controllers.iter().position(|c| c.name == p.controller) else {
            return vec![f64::NAN; p.values.len()];
        };
        let metrics: Option<&[f64]> = if p.parameters.is_empty() {
            self.controllers[ci].nominal.get(p.scenario).map(|n| &n.outcome.metrics[..])
        } else {
            let scenario = &self.study.scenarios[p.scenario].name;
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
            (0..self.sample_params.len())
                .find(|&s| {
                    self.scenario_of(s) == scenario
                        && p.parameters.iter().all(|&(ui, v)| close(self.sample_params[s][ui], v))
                })
                .map(|s| &self.outcomes.runs[ci][s].metrics[..])
        };
        p.values
            .iter()
            .map(|&(mi, _)| metrics.and_then(|m| m.get(mi).copied()).unwrap_or(f64::NAN))
            .collect()
    }

    /// The Monte Carlo scenario of sample `sample`.
    pub fn scenario_of(&self, sample: usize) -> &str {
        &self.mc_scenarios[sample % self.mc_scenarios.len()]
    }
    /// Whether every criterion holds.
    pub fn criteria_met(&self) -> bool {
        self.criteria.iter().all(|c| c.holds)
    }
}

/// Size of the Monte Carlo (for `squall check`).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanSize {
    /// Random draws (the study's samples; each is run in every grid cell and scenario).
    pub draws: usize,
    /// Parameter samples = draws × grid cells.
    pub parameter_samples: usize,
    /// Monte Carlo scenarios per parameter sample.
    pub scenarios: usize,
    /// Samples = parameter samples × scenarios.
    pub samples: usize,
    /// Controllers (incl. an added open loop).
    pub controllers: usize,
    /// Steps per run.
    pub steps: usize,
}

pub(crate) fn with_open_loop(study: &Study) -> (Vec<ControllerSpec>, Vec<MetricSpec>) {
    let mut specs = study.controllers.clone();
    let mut metrics = study.metrics.clone();
    let needs = metrics
        .iter()
        .any(|m| matches!(m.kind, MetricKind::ReductionPeak | MetricKind::ReductionRms));
    if needs {
        if !specs.iter().any(|s| s.law == LawSpec::OpenLoop) {
            specs.push(ControllerSpec {
                name: "open_loop".into(),
                period_steps: 1,
                estimator: EstimatorSpec::FullState,
                law: LawSpec::OpenLoop,
                delay_steps: None,
            });
        }
        for m in study.metrics.iter() {
            let base = match m.kind {
                MetricKind::ReductionPeak => MetricKind::Peak,
                MetricKind::ReductionRms => MetricKind::Rms,
                _ => continue,
            };
            let prefix = if base == MetricKind::Peak { "peak" } else { "rms" };
            let name = format!("{prefix}:{}", study.signals.names[m.signal]);
            if !metrics.iter().any(|x| x.name == name) {
                metrics.push(MetricSpec { name, kind: base, signal: m.signal, limits: None });
            }
        }
    }
    (specs, metrics)
}

/// (reduction metric, its base metric) index pairs: `reduction_peak:s` reads `peak:s`.
fn reduction_pairs(metrics: &[MetricSpec], signal_names: &[String]) -> Vec<(usize, usize)> {
    metrics
        .iter()
        .enumerate()
        .filter_map(|(mi, m)| {
            let prefix = match m.kind {
                MetricKind::ReductionPeak => "peak",
                MetricKind::ReductionRms => "rms",
                _ => return None,
            };
            let base = format!("{prefix}:{}", signal_names[m.signal]);
            let bi = metrics.iter().position(|x| x.name == base).expect("base metric added");
            Some((mi, bi))
        })
        .collect()
}

/// 100 (1 − closed/open) for each reduction metric (NaN when the open loop does not move).
fn apply_reductions(pairs: &[(usize, usize)], closed: &mut SampleOutcome, open: &SampleOutcome) {
    for &(mi, bi) in pairs {
        let o = open.metrics[bi];
        closed.metrics[mi] =
            if o > 0.0 { 100.0 * (1.0 - closed.metrics[bi] / o) } else { f64::NAN };
    }
}

/// The plan size without running.
pub fn plan_size(study: &Study, opts: &RunOptions) -> PlanSize {
    let (specs, _) = with_open_loop(study);
    let draws = opts.samples.unwrap_or(study.samples);
    let parameter_samples = draws * study.grid_cells();
    let scenarios = study.monte_carlo_scenarios();
    let samples = parameter_samples * scenarios;
    PlanSize {
        draws,
        parameter_samples,
        scenarios,
        samples,
        controllers: specs.len(),
        steps: study.sim.steps,
    }
}

/// Draws the uncertain parameter values of every parameter sample (actual values: factor ×
/// nominal for relative ones): `draws` random draws, each crossed with the full factorial of
/// the grid parameters (last axis fastest). Parameter sample i is draw i / cells in grid
/// cell i % cells, and every cell sees the same draws (common random numbers), so that the
/// rows of one draw are consecutive and, where the grid changes no model parameter (a
/// gust-gradient grid), share one plant. Draw d depends only on (seed, design, draws, d).
pub(crate) fn draw_all(
    study: &Study,
    seed: u64,
    draws: usize,
) -> Result<Vec<Vec<f64>>, crate::Error> {
    let grids: Vec<&Vec<f64>> = study.uncertain.iter().filter_map(|u| u.grid.as_ref()).collect();
    let cells = study.grid_cells();
    let random_dims = study.uncertain.iter().filter(|u| u.grid.is_none()).count();
    let sampler =
        sampling::UnitSampler::new(study.design, seed, random_dims, draws).map_err(|e| {
            crate::study::StudyError::Invalid {
                file: study.file.clone(),
                key: "study.design".into(),
                line: None,
                message: e,
            }
        })?;
    Ok((0..draws * cells)
        .map(|i| {
            let unit = sampler.point(i / cells);
            let mut rest = i % cells;
            let mut grid_values = vec![0.0; grids.len()];
            for (gi, g) in grids.iter().enumerate().rev() {
                grid_values[gi] = g[rest % g.len()];
                rest /= g.len();
            }
            let (mut ri, mut gi) = (0, 0);
            study
                .uncertain
                .iter()
                .map(|u| {
                    let raw = if u.grid.is_some() {
                        gi += 1;
                        grid_values[gi - 1]
                    } else {
                        ri += 1;
                        u.distribution.quantile(unit[ri - 1])
                    };
                    let nominal = match u.target {
                        UncertainTarget::Param(p) => study.nominal[p],
                        UncertainTarget::GustGradient => 1.0,
                    };
                    if u.relative { raw * nominal } else { raw }
                })
                .collect()
        })
        .collect())
}

/// Runs the study on the CPU backend.
pub fn run(
    study: Arc<Study>,
    opts: &RunOptions,
    progress: &dyn StageProgress,
) -> Result<Results, crate::Error> {
    if opts.samples == Some(0) {
        return Err(crate::study::StudyError::Invalid {
            file: study.file.clone(),
            key: "--samples".into(),
            line: None,
            message: "must be at least 1".into(),
        }
        .into());
    }
    let opened = crate::sim::open_backend_with(opts.backend, opts.precision, &opts.qp)?;
    let main: &dyn Backend = opened.backend.as_ref();
    let reference = CpuBackend { qp: opts.qp.clone() };
    let batched = BatchedBackend { precision: main.precision(), qp: opts.qp.clone() };
    let batched_f64 = BatchedBackend { precision: Precision::F64, qp: opts.qp.clone() };
    // Where a controller goes: the chosen backend when it can run it; after a device backend
    // (a GPU) the batched CPU kernels at its precision; in an f32 run the batched f64 kernels
    // (QP laws: their solver is f64, and batched f64 equals the reference bit for bit); last
    // the scalar reference. `cpu-scalar` is the reference itself: it runs everything, with the
    // run's QP settings.
    let mut chain: Vec<&dyn Backend> = vec![main];
    if main.adapter().is_some() {
        chain.push(&batched);
    }
    if main.precision() == Precision::F32 {
        chain.push(&batched_f64);
    }
    chain.push(&reference);
    if opts.backend == BackendChoice::CpuScalar {
        chain = vec![&reference];
    }
    let mut timings = Vec::new();
    let seed = opts.seed.unwrap_or(study.seed);
    let size = plan_size(&study, opts);
    let (specs, metrics) = with_open_loop(&study);

    // Design on the internal model.
    let t0 = Instant::now();
    let p = progress.stage("design", specs.len() as u64);
    let mut nominal_designs = design_all(&specs, &study, &study.internal)?;
    p.inc(specs.len() as u64);
    drop(p);

    // Samples: the plan builds variants and scenarios as the backend streams them.
    let param_values = Arc::new(draw_all(&study, seed, size.draws)?);
    let mc_plan = |designs: &[Arc<Controller>]| {
        plan::monte_carlo_plan(&study, &specs, designs, &metrics, param_values.clone(), seed)
    };
    let mut plan = mc_plan(&nominal_designs)?;
    // Explicit partitions (a pilot run, an enumeration) join the nominal designs.
    if !study.explicit.is_empty() {
        let p = progress.stage("explicit", 1);
        let names = crate::study::theta_names(&study.nominal_plant.model);
        let nominal = plan::nominal_plan(&study, &nominal_designs, &metrics, seed)?;
        nominal_designs =
            explicit::attach(&study.explicit, &nominal_designs, &nominal, &plan, &opts.qp, &names)?;
        plan = mc_plan(&nominal_designs)?;
        p.inc(1);
    }
    let sample_params: Vec<Vec<f64>> =
        (0..plan.samples()).map(|s| param_values[s / size.scenarios].clone()).collect();
    timings.push(("design".into(), t0.elapsed().as_secs_f64()));

    // Simulate.
    let t1 = Instant::now();
    // Each controller to the first backend of the chain that can run it; the route keeps
    // the chosen backend's refusal.
    let choice: Vec<usize> = (0..plan.controllers.len())
        .map(|c| chain.iter().position(|b| b.supports(&plan, c).is_ok()).unwrap_or(chain.len() - 1))
        .collect();
    let mut routes: Vec<Route> = (0..plan.controllers.len())
        .map(|c| Route {
            backend: chain[choice[c]].name(),
            unsupported: main.supports(&plan, c).err().map(|u| u.to_string()),
            handed_off: None,
        })
        .collect();
    let groups: Vec<Vec<usize>> =
        (0..chain.len()).map(|b| (0..choice.len()).filter(|&c| choice[c] == b).collect()).collect();
    let busy = groups.iter().filter(|g| !g.is_empty()).count();
    let p = progress.stage("simulate", (plan.samples() * busy) as u64);
    let mut runs: Vec<Vec<SampleOutcome>> = vec![Vec::new(); routes.len()];
    let mut solve_times = vec![crate::sim::SolveTimes::new(); routes.len()];
    let mut handed_off = vec![None; routes.len()];
    for (backend, which) in chain.iter().zip(&groups) {
        if which.is_empty() {
            continue;
        }
        let out = backend.simulate(&plan, which, p.as_ref())?;
        for (((&c, r), t), h) in which.iter().zip(out.runs).zip(out.solve_times).zip(out.handed_off)
        {
            runs[c] = r;
            solve_times[c] = t;
            handed_off[c] = h;
            routes[c].handed_off = h;
        }
    }
    let mut outcomes = Outcomes { runs, solve_times, handed_off };
    drop(p);
    let backend_of = |c: usize| -> &dyn Backend { chain[choice[c]] };
    timings.push(("simulate".into(), t1.elapsed().as_secs_f64()));

    // Reductions versus the same sample's open loop.
    let ol = specs.iter().position(|s| s.law == LawSpec::OpenLoop);
    let pairs = reduction_pairs(&metrics, &plan.signals.names);
    if let Some(ol) = ol {
        let ol_runs = outcomes.runs[ol].clone();
        for runs in outcomes.runs.iter_mut() {
            for (o, open) in runs.iter_mut().zip(&ol_runs) {
                apply_reductions(&pairs, o, open);
            }
        }
    }

    // Statistics, nominal runs, worst cases.
    let t2 = Instant::now();
    let p = progress.stage("statistics", specs.len() as u64);
    let param_names: Vec<String> = study.uncertain.iter().map(|u| u.name.clone()).collect();
    let nominal_plan = plan::nominal_plan(&study, &nominal_designs, &metrics, seed)?;
    let steps_until = |t: f64| ((t / study.sim.dt_s).round() as usize + 1).min(study.sim.steps);
    let plot_steps = steps_until(study.plot_until_s);
    let worst_steps = if study.worst_whole_window { study.sim.steps } else { plot_steps };
    // One controller per task (its nominal and worst-case trajectories re-run the loop, with
    // QP solves for MPC): collected in controller order, so nothing depends on the split.
    let mut controllers: Vec<ControllerResult> = specs
        .par_iter()
        .enumerate()
        .map(|(ci, spec)| -> Result<ControllerResult, crate::Error> {
            let runs = &outcomes.runs[ci];
            let mut mres = Vec::new();
            for (mi, m) in metrics.iter().enumerate() {
                let values: Vec<f64> = runs.iter().map(|o| o.metrics[mi]).collect();
                let summary = stats::summarise(
                    &values,
                    if m.kind.larger_is_worse() { Worst::Max } else { Worst::Min },
                );
                let worst_params = summary
                    .worst_index
                    .map(|w| {
                        param_names.iter().cloned().zip(sample_params[w].iter().copied()).collect()
                    })
                    .unwrap_or_default();
                let spearman = param_names
                    .iter()
                    .enumerate()
                    .map(|(pi, n)| {
                        let x: Vec<f64> = sample_params.iter().map(|v| v[pi]).collect();
                        (n.clone(), stats::spearman(&x, &values))
                    })
                    .collect();
                mres.push(MetricResult { summary, worst_params, spearman });
            }
            let stability = StabilityResult::of(runs, &study.failures, study.runs_per_draw());
            let design = nominal_designs[ci].clone();
            let qp =
                design.qp_size.filter(|_| matches!(design.law, control::Law::Qp(_))).map(|size| {
                    let t = &outcomes.solve_times[ci];
                    let solves: u64 = runs.iter().map(|o| o.qp.solves).sum();
                    let iters: u64 = runs.iter().map(|o| o.qp.iterations).sum();
                    let unconstrained: u64 = runs.iter().map(|o| o.qp.unconstrained).sum();
                    let explicit: u64 = runs.iter().map(|o| o.qp.explicit).sum();
                    let warm: u64 = runs.iter().map(|o| o.qp.warm).sum();
                    QpResult {
                        solves,
                        steps: solves + unconstrained + explicit + warm,
                        unconstrained,
                        explicit,
                        warm,
                        warm_us: (t.warm.quantile_us(0.5), t.warm.quantile_us(0.99)),
                        polish_fallbacks: runs.iter().map(|o| o.qp.polish_fallbacks).sum(),
                        median_us: t.clarabel.quantile_us(0.5),
                        p99_us: t.clarabel.quantile_us(0.99),
                        max_us: t.clarabel.max_us,
                        failures: runs.iter().map(|o| o.qp.failures).sum(),
                        retries: runs.iter().map(|o| o.qp.retries).sum(),
                        mean_iterations: if solves > 0 {
                            iters as f64 / solves as f64
                        } else {
                            f64::NAN
                        },
                        size,
                    }
                });
            let mut nominal = Vec::new();
            for (j, s) in study.scenarios.iter().enumerate() {
                let (outcome, trajectory) =
                    backend_of(ci).trajectory(&nominal_plan, j, ci, plot_steps)?;
                nominal.push(NominalRun { scenario: s.name.clone(), outcome, trajectory });
            }
            let mut worst: Vec<WorstCase> = Vec::new();
            let mut picks: Vec<(usize, WorstBy)> = Vec::new();
            if let Some((w, status)) = worst_failure(runs, &study.failures) {
                picks.push((w, WorstBy::Failure(status)));
            }
            // A metric equal on every sample has no worst sample to show.
            for (mi, m) in mres.iter().enumerate() {
                if let Some(w) = m.summary.worst_index
                    && m.summary.max > m.summary.min
                {
                    picks.push((w, WorstBy::Metric(mi)));
                }
            }
            for (w, by) in picks {
                let trajectory = match worst.iter().find(|c| c.sample == w) {
                    Some(c) => c.trajectory.clone(),
                    None => Arc::new(backend_of(ci).trajectory(&plan, w, ci, worst_steps)?.1),
                };
                worst.push(WorstCase { sample: w, by, trajectory });
            }
            let nominal_variant =
                make_variant(&study, study.nominal.clone(), nominal_designs.clone())?;
            let eigenvalues = crate::linalg::eigenvalues(&stability::monodromy(
                &nominal_variant,
                &design,
                study.sim.delay_steps,
            ));
            p.inc(1);
            Ok(ControllerResult {
                name: spec.name.clone(),
                kind: design.kind.to_string(),
                metrics: mres,
                stability,
                qp,
                nominal,
                worst,
                design,
                eigenvalues,
            })
        })
        .collect::<Result<_, _>>()?;
    drop(p);
    // Nominal reductions for the nominal runs (same definition as the Monte Carlo).
    if let Some(ol) = ol {
        let open: Vec<SampleOutcome> =
            controllers[ol].nominal.iter().map(|r| r.outcome.clone()).collect();
        for c in controllers.iter_mut() {
            for (run, open) in c.nominal.iter_mut().zip(&open) {
                apply_reductions(&pairs, &mut run.outcome, open);
            }
        }
    }
    timings.push(("statistics".into(), t2.elapsed().as_secs_f64()));

    // The stability envelope (exact ρ per grid cell; no simulation).
    let t3 = Instant::now();
    let names: Vec<String> = specs.iter().map(|s| s.name.clone()).collect();
    let envelope = envelope::envelope(&study, &names, &nominal_designs)?;
    if envelope.is_some() {
        timings.push(("envelope".into(), t3.elapsed().as_secs_f64()));
    }

    let value = |q: &Quantity| -> f64 {
        let cr: &ControllerResult = &controllers[q.controller];
        match q.metric {
            None => cr.stability.p_fail,
            Some(mi) => {
                let s = &cr.metrics[mi].summary;
                match q.statistic {
                    Statistic::Nominal(j) => cr.nominal[j].outcome.metrics[mi],
                    Statistic::Mean => s.mean,
                    Statistic::Min => s.min,
                    Statistic::Max => s.max,
                    Statistic::P05 => s.p05,
                    Statistic::P50 => s.p50,
                    Statistic::P95 => s.p95,
                    Statistic::P99 => s.p99,
                }
            }
        }
    };
    let evaluate = |c: &Check| -> CheckResult {
        let mut measured = value(&c.quantity);
        if let Some(d) = &c.denominator {
            measured /= value(d);
        }
        CheckResult {
            check: c.clone(),
            measured,
            holds: measured.is_finite() && c.op.holds(measured, c.value),
        }
    };
    let claims = study.claims.iter().map(evaluate).collect();
    let criteria = study.criteria.iter().map(evaluate).collect();

    Ok(Results {
        study: study.clone(),
        backend: main.name(),
        backend_why: opened.why.clone(),
        precision: main.precision(),
        adapter: main.adapter(),
        routes,
        seed,
        plan,
        metrics,
        param_names,
        sample_params,
        mc_scenarios: study
            .scenarios
            .iter()
            .filter(|s| s.monte_carlo)
            .map(|s| s.name.clone())
            .collect(),
        tracked: {
            let p = &study.nominal_plant;
            let mut t = p.model.states.clone();
            t.extend(p.actuation.names.iter().map(|n| format!("cmd:{n}")));
            t
        },
        outcomes,
        controllers,
        claims,
        criteria,
        timings,
        envelope,
    })
}

/// Severity of a failure mode, for picking the worst failing sample.
fn failure_severity(s: SampleStatus) -> u8 {
    match s {
        SampleStatus::Diverged => 6,
        SampleStatus::LimitCycle => 5,
        SampleStatus::SolverFailed => 4,
        SampleStatus::Unstable => 3,
        SampleStatus::Converging => 2,
        _ => 1,
    }
}

/// The worst failing sample: the most severe failure mode, then the largest spectral radius,
/// then the lowest index.
fn worst_failure(
    runs: &[SampleOutcome],
    failures: &[SampleStatus],
) -> Option<(usize, SampleStatus)> {
    runs.iter()
        .enumerate()
        .filter(|(_, o)| failures.contains(&o.status))
        .max_by(|(ia, a), (ib, b)| {
            failure_severity(a.status)
                .cmp(&failure_severity(b.status))
                .then(a.spectral_radius.total_cmp(&b.spectral_radius))
                .then(ib.cmp(ia))
        })
        .map(|(i, o)| (i, o.status))
}

/// The sampling design's name.
pub fn design_name(d: Design) -> &'static str {
    match d {
        Design::Random => "random",
        Design::LatinHypercube => "latin_hypercube",
        Design::Sobol => "sobol",
    }
}

/// Designs every controller of the study on its internal model (what `run` does first);
/// `squall check` and the parser property test use it to surface design errors.
pub fn design_nominal(study: &Study) -> Result<Vec<Arc<Controller>>, crate::Error> {
    let (specs, _) = with_open_loop(study);
    design_all(&specs, study, &study.internal)
}

/// What `squall check` expects `run` to take, measured on a pilot: the study itself, through
/// [`run`] with the run's backends and QP settings, on one thread and with its first draws
/// only (the same draws the full run starts with, so runs of one plant variant stay
/// together as they do there). A pilot that grows to the whole run is the run itself, on
/// every thread, and the estimate is then its measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeEstimate {
    /// Draws the pilot ran.
    pub pilot_draws: usize,
    /// Draws of the run estimated.
    pub draws: usize,
    /// The pilot's simulate stage: sample-steps per second on its `pilot_threads`.
    pub rate: f64,
    /// Threads the pilot ran on: 1, or all of them when it is the whole run.
    pub pilot_threads: usize,
    /// The run's simulate stage: its sample-steps at the pilot's rate on every thread (from a
    /// one-thread pilot as if the threads scaled perfectly; on the 2-core VM of the README
    /// they give 1.5–1.9× on large runs).
    pub simulate_s: f64,
    /// The stages that do not grow with the draws (design, explicit partitions, statistics
    /// with the nominal and worst-case re-runs, envelope, boundary search) as the pilot
    /// timed them.
    pub other_s: f64,
    /// Threads the run would use.
    pub threads: usize,
}

impl TimeEstimate {
    /// The whole estimate (s).
    pub fn seconds(&self) -> f64 {
        self.simulate_s + self.other_s
    }
}

/// The pilot's first size: enough samples per controller to fill the widest batched kernel
/// (64 lanes), but at most [`PILOT_SAMPLE_STEPS`] sample-steps (at least one draw).
const PILOT_SAMPLES: usize = 64;

/// The first pilot's sample-steps at most (a long-horizon study: 0.2–5 s on one thread at
/// the batched kernels' rates).
const PILOT_SAMPLE_STEPS: usize = 10_000_000;

/// The pilot grows until its simulate stage takes this long (s) or it is the run: toward
/// twice this at its measured rate, at least ×2 and at most ×16 a round.
const PILOT_SECONDS: f64 = 0.25;

/// Runs the pilot of [`TimeEstimate`] for `study` under `opts` (its `samples`, if any, is the
/// run's size).
pub fn estimate_time(study: &Arc<Study>, opts: &RunOptions) -> Result<TimeEstimate, crate::Error> {
    let full = plan_size(study, opts);
    let sample_steps = |s: &PlanSize| (s.samples * s.controllers * s.steps) as f64;
    let per_draw = (full.samples / full.draws.max(1)).max(1);
    let per_draw_steps = (per_draw * full.controllers * full.steps).max(1);
    let affordable = (PILOT_SAMPLE_STEPS / per_draw_steps).max(1);
    let mut draws = PILOT_SAMPLES.div_ceil(per_draw).min(affordable).clamp(1, full.draws.max(1));
    let threads = rayon::current_num_threads();
    loop {
        let pilot = RunOptions { samples: Some(draws), ..opts.clone() };
        // A pilot that is the whole run is the run itself, on every thread.
        let whole = draws >= full.draws;
        let results = if whole {
            run(study.clone(), &pilot, &Quiet)?
        } else {
            crate::rayon_single(|| run(study.clone(), &pilot, &Quiet))?
        };
        let simulate: f64 =
            results.timings.iter().filter(|(n, _)| n == "simulate").map(|t| t.1).sum();
        if simulate < PILOT_SECONDS && !whole {
            let factor = (2.0 * PILOT_SECONDS / simulate.max(1e-6)).ceil().clamp(2.0, 16.0);
            draws = (draws * factor as usize).min(full.draws);
            continue;
        }
        let other = results.timings.iter().filter(|(n, _)| n != "simulate").map(|t| t.1).sum();
        let rate = sample_steps(&plan_size(study, &pilot)) / simulate.max(1e-9);
        return Ok(TimeEstimate {
            pilot_draws: draws,
            draws: full.draws,
            rate,
            pilot_threads: if whole { threads } else { 1 },
            simulate_s: if whole {
                simulate
            } else {
                sample_steps(&full) / (rate * threads as f64)
            },
            other_s: other,
            threads,
        });
    }
}
