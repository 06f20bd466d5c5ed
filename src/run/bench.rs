//! Closed-loop benchmarks: `squall bench loop` (a study's `Affine` loops on a backend, the
//! scalar reference beside it, same plan, same run) and `squall bench qp` (QP-in-the-loop
//! solve times, with the lanes' warm starts and without: the latter sends every constrained
//! step to Clarabel, so its per-solve times are Clarabel's own). Throughput is sample-steps/s;
//! GFLOP/s counts the multiply-adds of the plant, law, estimator and allocation
//! ([`LoopData::flops_per_step`]) on the nominal loop.

use std::sync::Arc;
use std::time::Instant;

use super::plan::{self, design_all};
use super::{Quiet, RunOptions, draw_all, plan_size, run, with_open_loop};
use crate::control::{Law, LawSpec};
use crate::sim::cpu::CpuBackend;
use crate::sim::loop_data::LoopData;
use crate::sim::qp::QpSettings;
use crate::sim::{Backend, BackendChoice, MetricKind, NoProgress, Precision, open_backend};
use crate::study::Study;

/// What `squall bench loop` runs.
#[derive(Debug, Clone)]
pub struct LoopBench {
    /// Samples (default: the study's).
    pub samples: Option<usize>,
    /// The backend measured.
    pub backend: BackendChoice,
    /// Its precisions (empty: f64 and f32).
    pub precisions: Vec<Precision>,
    /// Timed repetitions; the fastest is reported.
    pub repeats: usize,
}

/// Times every `Affine` controller of `study` on the asked backend and on the scalar
/// reference, one JSON line per (controller, backend), the reference first.
pub fn bench_loop(
    study: Arc<Study>,
    cfg: &LoopBench,
) -> Result<Vec<serde_json::Value>, crate::Error> {
    let opts = RunOptions { samples: cfg.samples, ..RunOptions::default() };
    let (specs, metrics) = with_open_loop(&study);
    let designs = design_all(&specs, &study, &study.internal)?;
    let size = plan_size(&study, &opts);
    let params = Arc::new(draw_all(&study, study.seed, size.draws)?);
    let plan = plan::monte_carlo_plan(&study, &specs, &designs, &metrics, params, study.seed)?;
    let nominal = plan::make_variant(&study, study.nominal.clone(), designs.clone())?;
    let precisions = if cfg.precisions.is_empty() {
        vec![Precision::F64, Precision::F32]
    } else {
        cfg.precisions.clone()
    };
    let mut backends: Vec<Box<dyn Backend>> = vec![Box::new(CpuBackend::default())];
    for &p in &precisions {
        backends.push(open_backend(cfg.backend, Some(p))?.backend);
    }
    let mut lines = Vec::new();
    for (c, set) in plan.controllers.iter().enumerate() {
        if matches!(set.nominal.law, Law::Qp(_)) || set.name == "open_loop" {
            continue;
        }
        let flops =
            LoopData::compile(&nominal, &set.nominal, plan.settings.delay_steps).flops_per_step();
        let mut reference_rate = None;
        for b in &backends {
            if b.supports(&plan, c).is_err() {
                continue;
            }
            let mut best = f64::INFINITY;
            for _ in 0..cfg.repeats.max(1) {
                let t = Instant::now();
                b.simulate(&plan, &[c], &NoProgress)?;
                best = best.min(t.elapsed().as_secs_f64());
            }
            // One controller simulated: its samples × steps (not `plan.sample_steps()`, which
            // counts every controller of the plan).
            let rate = plan.samples() as f64 * plan.settings.steps as f64 / best;
            let reference = *reference_rate.get_or_insert(rate);
            lines.push(serde_json::json!({
                "bench": format!("loop/{}/{}", study.name, set.name),
                "backend": b.name(),
                "adapter": b.adapter(),
                "threads": rayon::current_num_threads(),
                "samples": plan.samples(),
                "steps": study.sim.steps,
                "states": nominal.plant.nx(),
                "seconds": best,
                "sample_steps_per_s": rate,
                "gflop_per_s": rate * flops * 1e-9,
                "flop_per_sample_step": flops,
                "speedup_vs_scalar": rate / reference,
            }));
        }
    }
    Ok(lines)
}

/// QP-in-the-loop benchmark: each constrained MPC of the study alone on `samples` Monte
/// Carlo samples; one JSON line per controller with per-solve times and loop throughput.
pub fn bench_qp(study: Arc<Study>, samples: usize) -> Result<Vec<serde_json::Value>, crate::Error> {
    let mut lines = Vec::new();
    for spec in study.controllers.iter().filter(|c| matches!(c.law, LawSpec::Mpc(_))) {
        let mut one = (*study).clone();
        one.controllers = vec![spec.clone()];
        one.claims.clear();
        one.criteria.clear();
        one.metrics
            .retain(|m| !matches!(m.kind, MetricKind::ReductionPeak | MetricKind::ReductionRms));
        if one.metrics.is_empty() {
            continue;
        }
        // The default run (the lanes' warm starts on), then every constrained step to
        // Clarabel (warm start off): its per-solve times are Clarabel's own.
        let one = Arc::new(one);
        let at = |warm_start| -> Result<_, crate::Error> {
            let qp = QpSettings { warm_start, ..QpSettings::default() };
            let opts = RunOptions { samples: Some(samples), qp, ..RunOptions::default() };
            let r = run(one.clone(), &opts, &Quiet)?;
            let sim_s = r.timings.iter().find(|(n, _)| n == "simulate").map_or(f64::NAN, |t| t.1);
            Ok((r, sim_s))
        };
        let (r, sim_s) = at(true)?;
        let (cold, cold_s) = at(false)?;
        let c = &r.controllers[0];
        let (Some(q), Some(qc)) = (&c.qp, &cold.controllers[0].qp) else { continue };
        lines.push(serde_json::json!({
            "bench": format!("qp/{}/{}", study.name, c.name),
            "threads": rayon::current_num_threads(),
            "samples": r.plan.samples(),
            "variables": q.size.0, "constraints": q.size.1,
            "steps": q.steps, "solves": q.solves, "failures": q.failures,
            "warm_fraction": q.share(q.warm),
            "warm_median_us": q.warm_us.0, "warm_p99_us": q.warm_us.1,
            "clarabel_fraction": q.clarabel_fraction(), "polish_fallbacks": q.polish_fallbacks,
            "median_us": q.median_us, "p99_us": q.p99_us, "max_us": q.max_us,
            "mean_iterations": q.mean_iterations,
            "qp_steps_per_s": q.steps as f64 / sim_s,
            "sample_steps_per_s": r.plan.sample_steps() as f64 / sim_s,
            "without_warm_start": {
                "solves": qc.solves, "clarabel_fraction": qc.clarabel_fraction(),
                "median_us": qc.median_us, "p99_us": qc.p99_us, "max_us": qc.max_us,
                "mean_iterations": qc.mean_iterations,
                "polish_fallbacks": qc.polish_fallbacks, "failures": qc.failures,
                "qp_steps_per_s": qc.steps as f64 / cold_s,
                "sample_steps_per_s": cold.plan.sample_steps() as f64 / cold_s,
            },
        }));
    }
    Ok(lines)
}

/// Explicit-law evaluation benchmark: designs `study` (one Monte Carlo sample, which builds
/// the explicit partitions its controllers ask for) and runs
/// [`crate::bench::explicit::bench_explicit_table`] on each controller's table with `points`
/// θ points. A study with no explicit controller is an error naming the key to add.
pub fn bench_explicit(
    study: Arc<Study>,
    points: usize,
) -> Result<Vec<serde_json::Value>, crate::Error> {
    let name = study.name.clone();
    let mut one = (*study).clone();
    one.claims.clear();
    one.criteria.clear();
    let opts = RunOptions { samples: Some(1), ..RunOptions::default() };
    let r = run(Arc::new(one), &opts, &Quiet)?;
    let mut lines = Vec::new();
    for c in &r.controllers {
        if let Some(x) = &c.design.explicit {
            lines.extend(crate::bench::explicit::bench_explicit_table(
                &format!("{name}/{}", c.name),
                &x.table,
                points,
                crate::sim::gpu::AdapterPolicy::AllowSoftware,
            ));
        }
    }
    if lines.is_empty() {
        return Err(crate::sim::SimError::Backend {
            backend: "explicit".into(),
            message: format!(
                "study `{name}` has no controller with an explicit partition (add `explicit = {{ mode = \"enumerated\" }}` to a constrained MPC controller)"
            ),
        }
        .into());
    }
    Ok(lines)
}
