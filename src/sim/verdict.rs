//! Verdicts: the one documented rule that turns a closed-loop run into a [`SampleStatus`],
//! with O(1) accumulators per tracked signal (no per-step history), so the scalar reference
//! and the batched kernels judge identically.
//!
//! # The rule
//!
//! 1. **Linear loops** (an affine law and no limiter ever active) are judged exactly by the
//!    spectral radius ρ of the loop over one controller period: `stable` iff ρ < 1, else
//!    `unstable` (a simulation that blew up with ρ < 1 is `diverged`).
//! 2. Any **QP solve that returned no solution** makes the sample `solver_failed` (unless it
//!    also diverged).
//! 3. Every other loop (a limiter acted, or a QP law) is judged by simulation, on the
//!    *tracked signals*: every plant state and every commanded actuator (the law's demand
//!    before the limiter — a QP law that rides its limit is seen here).
//!    - `diverged` (stopped early): a non-finite state, |x|∞ beyond the absolute backstop
//!      `divergence_bound` (none by default), or a state error |x_j − r_j| beyond
//!      `divergence_factor` × the problem's own scale σ once the excitation is over. σ is the
//!      largest of the initial offsets |x0_j|, the references |r_j| and the errors
//!      |x_j − r_j| seen up to one judged segment after the excitation ends (last reference
//!      step, gust passed). This early stop catches runs that plainly explode; slower growth
//!      of any one state, whatever its units, is judged by the segment tests below.
//!    - The last two segments of the window, each `settle_window` of it long (S2 then S3),
//!      decide the rest. A signal is *settled* when its range (max − min) over S3 is within
//!      `settle_tolerance` of its range over the whole run. When every tracked signal is
//!      settled the sample is `settled`. Otherwise, for each unsettled signal, with
//!      q = range(S3) / range(S2) and m = error(S3) / error(S2), where a segment's error is
//!      the largest |s − ref| in it (ref: the state's reference; for a command, the trim):
//!      - q < 1 − `decay_tolerance`: the motion is dying out → `converging` (converging but
//!        not settled: a performance finding, not a failure by default);
//!      - otherwise, if m < 1 − `decay_tolerance` the signal is still heading back towards
//!        its reference (a recovery that speeds up, or a steady return) → `converging`;
//!      - else, q > 1 + `decay_tolerance`: growing away → `diverged`;
//!      - else the amplitude is sustained: if the signal crosses the band
//!        mid(S2) ± range(S2)/4 at least 2 × `oscillation_cycles` times in S3 it is a
//!        `limit_cycle` (sustained oscillation), else it is drifting away at a steady rate →
//!        `diverged`.
//!
//!      The sample takes the worst verdict over its signals (diverged > limit cycle >
//!      converging > settled) and reports that signal, its q and its cycles as evidence.
//!    - Under **persistent excitation** (turbulence) a loop never settles: only the
//!      divergence tests apply, and a loop that passes them is `bounded`.
//!
//! Excitation (reference steps, gusts) must end before S2 starts; the study validation
//! refuses a window where it does not.

use super::SampleStatus;

/// Knobs of the verdict rule (`[verdict]` in a study file).
#[derive(Debug, Clone, PartialEq)]
pub struct VerdictSettings {
    /// Length of each of the two judged segments at the end of the window, as a fraction of
    /// the window (default 0.1; at most 0.25).
    pub settle_window: f64,
    /// A signal is settled when its range over the last segment is within this fraction of
    /// its range over the whole run (default 0.02).
    pub settle_tolerance: f64,
    /// Relative change of the range between the two judged segments that counts as decay
    /// or growth (default 0.02).
    pub decay_tolerance: f64,
    /// Full oscillation cycles in the last segment that make a sustained amplitude a limit
    /// cycle (default 2).
    pub oscillation_cycles: u32,
    /// A state error beyond this multiple of its own scale, after the excitation, is
    /// divergence (default 1000).
    pub divergence_factor: f64,
    /// Absolute backstop on |x|∞ (default +∞: none; the relative test applies).
    pub divergence_bound: f64,
}

impl Default for VerdictSettings {
    fn default() -> Self {
        VerdictSettings {
            settle_window: 0.1,
            settle_tolerance: 0.02,
            decay_tolerance: 0.02,
            oscillation_cycles: 2,
            divergence_factor: 1000.0,
            divergence_bound: f64::INFINITY,
        }
    }
}

/// Why a simulated sample got its status: the deciding signal and what was measured on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evidence {
    /// What decided.
    pub reason: Reason,
    /// Index of the deciding tracked signal (states first, then commanded actuators).
    pub signal: Option<usize>,
    /// range(S3) / range(S2) of that signal (NaN when not measured).
    pub ratio: f64,
    /// Full oscillation cycles of that signal in the last segment.
    pub cycles: f64,
    /// Time the run stopped early (s), for divergence during the run.
    pub stopped_s: Option<f64>,
}

impl Evidence {
    /// Evidence with only a reason.
    pub fn of(reason: Reason) -> Self {
        Evidence { reason, signal: None, ratio: f64::NAN, cycles: f64::NAN, stopped_s: None }
    }
}

/// What decided a status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// The spectral radius (linear loop).
    SpectralRadius,
    /// Every tracked signal settled.
    Settled,
    /// A signal whose motion is still dying out at the end.
    Decaying,
    /// A signal still heading back towards its reference (its error shrinking).
    Returning,
    /// A signal oscillating with sustained amplitude.
    Oscillating,
    /// A signal's range growing between the judged segments.
    Growing,
    /// A signal moving at a sustained rate without oscillating.
    Drifting,
    /// A non-finite state.
    NonFinite,
    /// A state error beyond `divergence_factor` × its scale.
    BeyondScale,
    /// |x|∞ beyond the absolute backstop.
    BeyondBound,
    /// A QP solve failed.
    SolverFailure,
    /// Persistent excitation, no divergence.
    Bounded,
}

impl Reason {
    /// Name used in files.
    pub fn as_str(&self) -> &'static str {
        match self {
            Reason::SpectralRadius => "spectral_radius",
            Reason::Settled => "settled",
            Reason::Decaying => "decaying",
            Reason::Returning => "returning",
            Reason::Oscillating => "oscillating",
            Reason::Growing => "growing",
            Reason::Drifting => "drifting",
            Reason::NonFinite => "non_finite",
            Reason::BeyondScale => "beyond_scale",
            Reason::BeyondBound => "beyond_bound",
            Reason::SolverFailure => "solver_failure",
            Reason::Bounded => "bounded",
        }
    }
}

/// Where a step lies in the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Before the judged segments.
    Early,
    /// The second-to-last segment S2.
    S2,
    /// The last segment S3.
    S3,
}

/// The judged segments of a window of `steps` steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segments {
    /// First step of S2.
    pub s2: usize,
    /// First step of S3.
    pub s3: usize,
}

impl Segments {
    /// Segments of `settle_window` of `steps` each (at least one step; S2 may be empty for
    /// runs of one step).
    pub fn new(steps: usize, settle_window: f64) -> Self {
        let w = ((settle_window * steps as f64).ceil() as usize).clamp(1, (steps / 2).max(1));
        let s3 = steps.saturating_sub(w);
        Segments { s2: s3.saturating_sub(w), s3 }
    }
    /// Phase of step `k`.
    pub fn phase(&self, k: usize) -> Phase {
        if k >= self.s3 {
            Phase::S3
        } else if k >= self.s2 {
            Phase::S2
        } else {
            Phase::Early
        }
    }
}

/// O(1) accumulator of one tracked signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    pub(crate) reference: f64,
    pub(crate) lo: f64,
    pub(crate) hi: f64,
    pub(crate) lo2: f64,
    pub(crate) hi2: f64,
    pub(crate) lo3: f64,
    pub(crate) hi3: f64,
    pub(crate) err2: f64,
    pub(crate) err3: f64,
    /// -1 below the band, +1 above, 0 inside and never outside yet.
    pub(crate) side: i8,
    pub(crate) crossings: u32,
}

impl Track {
    /// A track of a signal whose value at rest is `reference` (a state's final reference, a
    /// command's trim).
    pub fn new(reference: f64) -> Self {
        Track {
            reference,
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
            lo2: f64::INFINITY,
            hi2: f64::NEG_INFINITY,
            lo3: f64::INFINITY,
            hi3: f64::NEG_INFINITY,
            err2: 0.0,
            err3: 0.0,
            side: 0,
            crossings: 0,
        }
    }

    /// Adds the value of step `k` in `phase`.
    #[inline]
    pub fn push(&mut self, v: f64, phase: Phase) {
        // Compare-and-select (b only when strictly beyond), as the batched kernels do.
        let (lo, hi) = (
            |a: f64, b: f64| if b < a { b } else { a },
            |a: f64, b: f64| if b > a { b } else { a },
        );
        self.lo = lo(self.lo, v);
        self.hi = hi(self.hi, v);
        match phase {
            Phase::Early => {}
            Phase::S2 => {
                self.lo2 = lo(self.lo2, v);
                self.hi2 = hi(self.hi2, v);
                self.err2 = hi(self.err2, (v - self.reference).abs());
            }
            Phase::S3 => {
                self.lo3 = lo(self.lo3, v);
                self.hi3 = hi(self.hi3, v);
                self.err3 = hi(self.err3, (v - self.reference).abs());
                // Band mid(S2) ± range(S2)/4: a crossing is a move from one side to the other.
                let mid = 0.5 * (self.lo2 + self.hi2);
                let half = 0.25 * (self.hi2 - self.lo2);
                let side = if v > mid + half {
                    1
                } else if v < mid - half {
                    -1
                } else {
                    0
                };
                if side != 0 {
                    if self.side != 0 && side != self.side {
                        self.crossings += 1;
                    }
                    self.side = side;
                }
            }
        }
    }

    fn range(lo: f64, hi: f64) -> f64 {
        if hi >= lo { hi - lo } else { 0.0 }
    }

    /// The per-signal verdict: None when settled, else (reason, ratio, cycles, share) with
    /// share = range(S3) / range(run), how much of its own scale the signal still moves.
    fn judge(&self, s: &VerdictSettings) -> Option<(Reason, f64, f64, f64)> {
        let whole = Self::range(self.lo, self.hi);
        let r3 = Self::range(self.lo3, self.hi3);
        let scale = self.lo.abs().max(self.hi.abs());
        if r3 <= s.settle_tolerance * whole + 1e-9 * (1.0 + scale) {
            return None;
        }
        let r2 = Self::range(self.lo2, self.hi2);
        let ratio = r3 / r2;
        let cycles = self.crossings as f64 / 2.0;
        let returning = self.err3 < (1.0 - s.decay_tolerance) * self.err2;
        let reason = if ratio < 1.0 - s.decay_tolerance {
            Reason::Decaying
        } else if returning {
            Reason::Returning
        } else if !(ratio <= 1.0 + s.decay_tolerance) {
            Reason::Growing
        } else if self.crossings >= 2 * s.oscillation_cycles {
            Reason::Oscillating
        } else {
            Reason::Drifting
        };
        Some((reason, ratio, cycles, r3 / whole))
    }
}

fn severity(r: Reason) -> u8 {
    match r {
        Reason::Decaying | Reason::Returning => 1,
        Reason::Oscillating => 2,
        Reason::Growing | Reason::Drifting => 3,
        _ => 0,
    }
}

/// The status of the judged segments of a run that did not stop early: the most severe
/// per-signal verdict; among equals, the signal that still moves most relative to its range
/// over the run (the bang-bang command rather than the state it barely shakes).
pub fn judge_tail(tracks: &[Track], s: &VerdictSettings) -> (SampleStatus, Evidence) {
    let mut worst: Option<(usize, Reason, f64, f64, f64)> = None;
    for (i, t) in tracks.iter().enumerate() {
        if let Some((reason, ratio, cycles, share)) = t.judge(s)
            && worst.is_none_or(|w| (severity(reason), share) > (severity(w.1), w.4))
        {
            worst = Some((i, reason, ratio, cycles, share));
        }
    }
    match worst {
        None => (SampleStatus::Settled, Evidence::of(Reason::Settled)),
        Some((i, reason, ratio, cycles, _)) => {
            let status = match reason {
                Reason::Decaying | Reason::Returning => SampleStatus::Converging,
                Reason::Oscillating => SampleStatus::LimitCycle,
                _ => SampleStatus::Diverged,
            };
            (status, Evidence { reason, signal: Some(i), ratio, cycles, stopped_s: None })
        }
    }
}

/// The relative divergence test of the states (the early stop): the problem's scale σ is
/// the largest of |x0_j|, |r_j| and the errors |x_j − r_j| seen through the scale phase, over
/// all states; afterwards a state error beyond `factor` · σ stops the run.
///
/// One scale for the whole state, not one per state: a state that barely moved while the
/// excitation lasted (a rate the controller had not yet asked for) has no scale of its own,
/// and judging it against its own near-zero transient would call ordinary motion divergence.
/// Growth of any single state, whatever its units, is judged at the end of the window by the
/// segment tests; this test stops runs that are plainly exploding, long before overflow.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaleWatch {
    sigma: f64,
    /// Last step of the scale phase (inclusive).
    scale_until: usize,
    limit: f64,
    factor: f64,
}

impl ScaleWatch {
    /// `base` = max over states of |x0_j| and |r_j|; the scale phase lasts through step
    /// `scale_until`.
    pub fn new(base: f64, scale_until: usize, factor: f64) -> Self {
        ScaleWatch { sigma: base, scale_until, limit: f64::INFINITY, factor }
    }

    /// Observes the state error e = x − r at step `k`; the first state beyond the limit, if
    /// any.
    #[inline]
    pub fn beyond(&mut self, k: usize, err: impl Iterator<Item = f64>) -> Option<usize> {
        if k <= self.scale_until {
            for e in err {
                let e = e.abs();
                if e > self.sigma {
                    self.sigma = e;
                }
            }
            if k == self.scale_until {
                let s = if f64::MIN_POSITIVE > self.sigma { f64::MIN_POSITIVE } else { self.sigma };
                self.limit = self.factor * s;
            }
            None
        } else {
            // `!(a <= b)` so that NaN errors count as beyond.
            let limit = self.limit;
            err.into_iter().position(|e| !(e.abs() <= limit))
        }
    }

    /// The problem's scale σ (after the scale phase).
    pub fn sigma(&self) -> f64 {
        self.sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(signal: impl Fn(f64) -> f64, steps: usize) -> (SampleStatus, Evidence) {
        let s = VerdictSettings::default();
        let seg = Segments::new(steps, s.settle_window);
        let mut t = Track::new(0.0);
        for k in 0..steps {
            t.push(signal(k as f64 / steps as f64), seg.phase(k));
        }
        judge_tail(&[t], &s)
    }

    #[test]
    fn segments_split_the_end_of_the_window() {
        let seg = Segments::new(1000, 0.1);
        assert_eq!(seg, Segments { s2: 800, s3: 900 });
        assert_eq!(seg.phase(799), Phase::Early);
        assert_eq!(seg.phase(800), Phase::S2);
        assert_eq!(seg.phase(999), Phase::S3);
        // Never longer than half the window each.
        assert_eq!(Segments::new(3, 0.9), Segments { s2: 1, s3: 2 });
    }

    #[test]
    fn a_fast_decay_is_settled() {
        let (st, ev) = run(|t| (-50.0 * t).exp(), 10_000);
        assert_eq!(st, SampleStatus::Settled);
        assert_eq!(ev.reason, Reason::Settled);
    }

    #[test]
    fn a_slow_decay_is_converging_with_its_ratio() {
        // e^{−t/τ}, τ = 2 windows: range ratio between consecutive segments e^{−0.1/2}.
        let (st, ev) = run(|t| (-0.5 * t).exp(), 10_000);
        assert_eq!(st, SampleStatus::Converging);
        assert!((ev.ratio - (-0.05f64).exp()).abs() < 1e-3, "ratio {}", ev.ratio);
    }

    #[test]
    fn a_sustained_oscillation_is_a_limit_cycle_and_a_growing_one_diverges() {
        // 50 cycles per window: 5 in the last segment.
        let w = 2.0 * std::f64::consts::PI * 50.0;
        let (st, ev) = run(|t| 0.5 * (w * t).sin().signum(), 10_000);
        assert_eq!(st, SampleStatus::LimitCycle);
        assert!((ev.cycles - 5.0).abs() <= 0.5, "cycles {}", ev.cycles);
        assert!((ev.ratio - 1.0).abs() < 1e-12);
        let (st, ev) = run(|t| (2.0 * t).exp() * (w * t).sin(), 10_000);
        assert_eq!((st, ev.reason), (SampleStatus::Diverged, Reason::Growing));
        // A decaying oscillation converges.
        let (st, _) = run(|t| (-3.0 * t).exp() * (w * t).sin(), 10_000);
        assert_eq!(st, SampleStatus::Converging);
    }

    #[test]
    fn a_steady_ramp_away_is_drifting_divergence_and_one_back_is_converging() {
        let (st, ev) = run(|t| 3.0 * t, 10_000);
        assert_eq!((st, ev.reason), (SampleStatus::Diverged, Reason::Drifting));
        assert!(ev.cycles < 1.0);
        // Heading back to the reference 0, at a steady rate or speeding up (a recovery).
        let (st, ev) = run(|t| 3.0 - 2.0 * t, 10_000);
        assert_eq!((st, ev.reason), (SampleStatus::Converging, Reason::Returning));
        let (st, ev) = run(|t| 3.0 - 2.5 * t * t, 10_000);
        assert_eq!((st, ev.reason), (SampleStatus::Converging, Reason::Returning));
        // Speeding up away from it is growth.
        let (st, ev) = run(|t| 3.0 + 2.5 * t * t, 10_000);
        assert_eq!((st, ev.reason), (SampleStatus::Diverged, Reason::Growing));
    }

    #[test]
    fn the_worst_signal_decides() {
        let s = VerdictSettings::default();
        let steps = 10_000;
        let seg = Segments::new(steps, s.settle_window);
        let w = 2.0 * std::f64::consts::PI * 50.0;
        let mut tracks = [Track::new(0.0); 3];
        for k in 0..steps {
            let t = k as f64 / steps as f64;
            tracks[0].push((-50.0 * t).exp(), seg.phase(k));
            tracks[1].push((-0.5 * t).exp(), seg.phase(k));
            tracks[2].push(1e-3 * (w * t).sin(), seg.phase(k));
        }
        let (st, ev) = judge_tail(&tracks, &s);
        assert_eq!((st, ev.signal), (SampleStatus::LimitCycle, Some(2)));
    }

    #[test]
    fn the_scale_watch_stops_at_a_factor_of_the_problem_scale() {
        // A 0.3 rad initial offset, then a transient error of 0.5: σ = 0.5, the limit 500.
        // A state that never moved during the scale phase may move later (no false stop).
        let mut w = ScaleWatch::new(0.3, 10, 1000.0);
        for k in 0..=10 {
            assert_eq!(w.beyond(k, [0.5 * k as f64 / 10.0, 0.0].into_iter()), None);
        }
        assert!((w.sigma() - 0.5).abs() < 1e-15);
        assert_eq!(w.beyond(11, [0.1, 499.0].into_iter()), None);
        assert_eq!(w.beyond(12, [0.1, 501.0].into_iter()), Some(1));
        assert_eq!(w.beyond(13, [f64::NAN, 0.0].into_iter()), Some(0));
    }
}
