//! From a lane's totals to its [`SampleOutcome`]: the one place that turns what a batched
//! kernel accumulated over a run (metric accumulators, verdict tracks, limiter counters, the
//! divergence stop) into a status, its evidence and the metric values. The batched CPU
//! kernels and the GPU kernels both fill a [`LaneTotals`] per sample (in f64: a kernel's
//! `f32` values convert exactly, so the order relations below are those of the kernel's own
//! precision) and call [`LaneTotals::outcome`]; the scalar reference computes the same rule
//! in `cpu::closed_loop`.

use super::plan::Plan;
use super::signal::{LimiterChannel, MetricKind};
use super::verdict::{Evidence, Reason, Track, judge_tail};
use super::{QpCounters, SampleOutcome, SampleStatus};

/// What one metric accumulated over a run (the reference's `Acc`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricTotals {
    /// Largest |s|.
    pub peak: f64,
    /// Time of the first largest |s| (s).
    pub peak_t: f64,
    /// Σ s².
    pub sum_sq: f64,
    /// Largest s.
    pub max: f64,
    /// Smallest s.
    pub min: f64,
    /// s at step 0.
    pub first: f64,
    /// The signal's final reference (0 for non-outputs).
    pub reference: f64,
    /// Largest s − reference.
    pub err_max: f64,
    /// Smallest s − reference.
    pub err_min: f64,
    /// Whether the run starts away from the reference (a step response).
    pub stepped: bool,
    /// Last step outside the settling band (−1: never).
    pub last_out: i64,
    /// Steps outside the metric's limits.
    pub exceed: u64,
}

/// What one lane accumulated over a run.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneTotals {
    /// Per metric of the plan.
    pub metrics: Vec<MetricTotals>,
    /// Verdict tracks on [x; commanded actuators].
    pub tracks: Vec<Track>,
    /// Per actuator: steps its limiter clipped.
    pub saturated: Vec<u64>,
    /// Steps any limiter clipped.
    pub any_saturated: u64,
    /// Per actuator: steps at a position limit.
    pub at_limit: Vec<u64>,
    /// Steps any actuator was at a limit.
    pub any_at_limit: u64,
    /// Whether any limiter clipped while the run was alive.
    pub limited: bool,
    /// The divergence stop: reason, time (s), signal.
    pub stopped: Option<(Reason, f64, Option<usize>)>,
    /// Steps simulated.
    pub steps: u64,
    /// Spectral radius of the linear loop.
    pub rho: f64,
    /// Whether the scenario is persistently excited (turbulence).
    pub persistent: bool,
    /// Whether the variant has a mixer.
    pub mixer: bool,
}

impl MetricTotals {
    /// Overshoot past the final reference (a step), or the largest error either way (no
    /// step); max(v, 0) as the kernels select it (NaN and −0 pass through).
    pub fn overshoot(&self) -> f64 {
        let pos = |v: f64| if 0.0 > v { 0.0 } else { v };
        if self.stepped {
            if self.reference > self.first { pos(self.err_max) } else { pos(-self.err_min) }
        } else {
            let (a, b) = (self.err_max.abs(), self.err_min.abs());
            if b > a { b } else { a }
        }
    }

    /// Settling time after `steps` steps of `dt`: 0 when never outside the band, NaN when
    /// still outside it at the last step.
    pub fn settling_time(&self, steps: u64, dt: f64) -> f64 {
        match self.last_out {
            -1 => 0.0,
            last if last as u64 + 1 >= steps => f64::NAN,
            last => (last + 1) as f64 * dt,
        }
    }
}

impl LaneTotals {
    /// Status, evidence and metric values of an `Affine` or `Zero` loop (QP counters zero).
    pub fn outcome(&self, plan: &Plan) -> SampleOutcome {
        self.outcome_with(plan, None)
    }

    /// The same, for any law: `qp` holds a `Qp` law's solver counters (such a loop is never
    /// judged by ρ, and a solver failure is its status).
    pub fn outcome_with(&self, plan: &Plan, qp: Option<QpCounters>) -> SampleOutcome {
        let linear = self.linear(qp.is_some());
        let failures = qp.as_ref().map_or(0, |q| q.failures);
        let stop = self.stopped;
        let (status, evidence) = match stop {
            _ if linear && self.rho >= 1.0 => (
                SampleStatus::Unstable,
                Evidence { stopped_s: stop.map(|s| s.1), ..Evidence::of(Reason::SpectralRadius) },
            ),
            Some((reason, at, signal)) => (
                SampleStatus::Diverged,
                Evidence { stopped_s: Some(at), signal, ..Evidence::of(reason) },
            ),
            None if linear => (SampleStatus::Stable, Evidence::of(Reason::SpectralRadius)),
            None if failures > 0 => {
                (SampleStatus::SolverFailed, Evidence::of(Reason::SolverFailure))
            }
            None if self.persistent => (SampleStatus::Bounded, Evidence::of(Reason::Bounded)),
            None => {
                debug_assert!(self.needs_tracks(qp.as_ref()), "the tracks judge exactly here");
                judge_tail(&self.tracks, &plan.settings.verdict)
            }
        };
        let complete = stop.is_none();
        let count = self.steps;
        let n = count as f64;
        let dt = plan.settings.dt_s;
        let metrics = plan
            .metrics
            .iter()
            .zip(&self.metrics)
            .map(|(m, acc)| {
                if !complete || count == 0 {
                    return f64::NAN;
                }
                let fraction =
                    |counts: &[u64], any: u64| match plan.signals.limiter_channel(m.signal) {
                        Some(LimiterChannel::Actuator(j)) => counts[j] as f64 / n,
                        Some(LimiterChannel::Input(j)) => {
                            if self.mixer {
                                any as f64 / n
                            } else {
                                counts[j] as f64 / n
                            }
                        }
                        None => f64::NAN,
                    };
                match m.kind {
                    MetricKind::Peak => acc.peak,
                    MetricKind::Rms => (acc.sum_sq / n).sqrt(),
                    MetricKind::Max => acc.max,
                    MetricKind::Min => acc.min,
                    MetricKind::PeakTime => acc.peak_t,
                    MetricKind::Overshoot => acc.overshoot(),
                    MetricKind::SettlingTime => acc.settling_time(count, dt),
                    MetricKind::SaturationFraction => fraction(&self.saturated, self.any_saturated),
                    MetricKind::LimitFraction => fraction(&self.at_limit, self.any_at_limit),
                    MetricKind::Exceedance => acc.exceed as f64 / n,
                    MetricKind::ReductionPeak | MetricKind::ReductionRms => f64::NAN,
                }
            })
            .collect();
        SampleOutcome {
            status,
            evidence,
            spectral_radius: self.rho,
            limited: self.limited,
            metrics,
            qp: qp.unwrap_or_default(),
        }
    }

    /// Whether the status comes from the verdict tracks ([`judge_tail`]): a run that did not
    /// stop, is not judged by ρ (a limiter acted, a QP law, or ρ unknown), had no solver
    /// failure and no persistent excitation. Nothing else reads the tracks, and nothing the
    /// loop computes depends on them, so a kernel may leave them out of a run that turns out
    /// not to need them and run again the lanes that do (see `batched::run_samples_untracked`).
    pub fn needs_tracks(&self, qp: Option<&QpCounters>) -> bool {
        let failures = qp.map_or(0, |q| q.failures);
        self.stopped.is_none() && !self.linear(qp.is_some()) && failures == 0 && !self.persistent
    }

    /// Whether the loop is judged by ρ: an affine law (not `qp`) that no limiter acted on,
    /// with ρ known.
    fn linear(&self, qp: bool) -> bool {
        !self.limited && !qp && self.rho.is_finite()
    }
}
