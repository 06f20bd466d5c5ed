//! The CPU backend (the reference): rayon over samples, f64 step function in
//! [`closed_loop`], Clarabel for `Qp` laws with one solver per worker and controller, and the
//! batched open-loop LTI kernel in [`lti`] (benchmarks, wide plants).
//!
//! Determinism: every run depends only on its (sample, controller); results are collected by
//! sample index, so the output is identical for any thread count or work split.

pub mod closed_loop;
pub mod lti;

use std::collections::HashMap;

use rayon::prelude::*;

use super::qp::{QpSettings, QpSolver};
use super::stability;
use super::{
    Backend, Outcomes, Plan, Precision, Progress, SampleOutcome, SimError, SolveTimes, Trajectory,
    Unsupported,
};
use crate::control::Law;

/// The rayon CPU backend.
#[derive(Debug, Clone, Default)]
pub struct CpuBackend {
    /// QP solver settings for `Qp` laws.
    pub qp: QpSettings,
}

struct Worker {
    solvers: HashMap<(usize, usize), QpSolver>,
    results: Vec<(usize, Vec<SampleOutcome>)>,
    times: Vec<SolveTimes>,
}

impl CpuBackend {
    /// Spectral radius per (variant, controller), computed in parallel over variants.
    fn spectral_radii(plan: &Plan) -> Vec<Vec<f64>> {
        plan.variants
            .par_iter()
            .map(|v| {
                plan.controllers
                    .iter()
                    .map(|c| {
                        stability::spectral_radius(
                            v,
                            &c.designs[v.design],
                            plan.settings.delay_steps,
                        )
                    })
                    .collect()
            })
            .collect()
    }

    /// Re-runs one (sample, controller) with the first `record_steps` steps of its trajectory
    /// recorded (nominal and worst-case figures; bounded memory).
    pub fn trajectory(
        &self,
        plan: &Plan,
        sample: usize,
        controller: usize,
        record_steps: usize,
    ) -> Result<(SampleOutcome, Trajectory), SimError> {
        let s = plan.samples[sample];
        let v = &plan.variants[s.variant];
        let design = &plan.controllers[controller].designs[v.design];
        let rho = stability::spectral_radius(v, design, plan.settings.delay_steps);
        let mut solver = match &design.law {
            Law::Qp(q) => Some(QpSolver::new(q, &self.qp).map_err(|message| {
                SimError::QpSetup { controller: design.name.clone(), message }
            })?),
            _ => None,
        };
        let mut times = SolveTimes::new();
        let (o, t) = closed_loop::run(
            plan,
            s,
            controller,
            rho,
            solver.as_mut(),
            &mut times,
            Some(record_steps),
        );
        Ok((o, t.expect("recording was asked")))
    }
}

impl Backend for CpuBackend {
    fn name(&self) -> &str {
        "cpu"
    }

    fn precision(&self) -> Precision {
        Precision::F64
    }

    fn supports(&self, _plan: &Plan) -> Result<(), Unsupported> {
        Ok(())
    }

    fn simulate(&self, plan: &Plan, progress: &dyn Progress) -> Result<Outcomes, SimError> {
        let nc = plan.controllers.len();
        // Set every QP up once here so setup errors surface before the parallel loop.
        for set in &plan.controllers {
            for d in &set.designs {
                if let Law::Qp(q) = &d.law {
                    QpSolver::new(q, &self.qp).map_err(|message| SimError::QpSetup {
                        controller: d.name.clone(),
                        message,
                    })?;
                }
            }
        }
        let rho = Self::spectral_radii(plan);
        let new_worker = || Worker {
            solvers: HashMap::new(),
            results: Vec::new(),
            times: vec![SolveTimes::new(); nc],
        };
        let merged = plan
            .samples
            .par_iter()
            .enumerate()
            .with_min_len(4)
            .fold(new_worker, |mut w, (i, s)| {
                let mut row = Vec::with_capacity(nc);
                for (ci, &rho_ci) in rho[s.variant].iter().enumerate() {
                    let design = &plan.controllers[ci].designs[plan.variants[s.variant].design];
                    let solver = match &design.law {
                        Law::Qp(q) => Some(
                            w.solvers.entry((ci, plan.variants[s.variant].design)).or_insert_with(
                                || QpSolver::new(q, &self.qp).expect("QP setup was checked above"),
                            ),
                        ),
                        _ => None,
                    };
                    let (o, _) =
                        closed_loop::run(plan, *s, ci, rho_ci, solver, &mut w.times[ci], None);
                    row.push(o);
                }
                progress.inc(1);
                w.results.push((i, row));
                w
            })
            .map(|w| (w.results, w.times))
            .reduce(
                || (Vec::new(), vec![SolveTimes::new(); nc]),
                |(mut ra, mut ta), (rb, tb)| {
                    ra.extend(rb);
                    for (a, b) in ta.iter_mut().zip(&tb) {
                        a.merge(b);
                    }
                    (ra, ta)
                },
            );
        let (mut results, solve_times) = merged;
        results.sort_by_key(|(i, _)| *i);
        let mut runs: Vec<Vec<SampleOutcome>> =
            (0..nc).map(|_| Vec::with_capacity(results.len())).collect();
        for (_, row) in results {
            for (ci, o) in row.into_iter().enumerate() {
                runs[ci].push(o);
            }
        }
        Ok(Outcomes { runs, solve_times })
    }
}
