//! The f64 closed-loop step function of the CPU backend: one (sample, controller) run from
//! t = 0 to the end of the window, with every metric and the verdict accumulated on the fly
//! in O(1) memory per signal (figure histories, when asked, are bounded by
//! [`Recorder`]).
//!
//! Order within simulation step k (t = k·dt), shared with `sim::stability`:
//! 1. references x_ref(t) and disturbances w(t) from the scenario (gust, reference channels,
//!    Dryden turbulence: output of the filter state, which then advances);
//! 2. at the first step of each controller period: θ = [x̂; x_ref; w; u_prev], the law gives
//!    the command u_hold (QP failure ⇒ the previous command is held). A law with gust preview
//!    also sees w(k+1) … w(k+P) at the following period starts: at each gust station the
//!    gust where the probe has already measured it (i periods ahead ≤ the station's lead
//!    x / V), zero beyond (or the last measured value, `preview = "hold"`), and every other
//!    channel held at its current value. A law with
//!    delay compensation du is solved at every du-th period start only, with the commands
//!    u_app the actuators applied at the last du period starts as its committed moves; its du
//!    moves become u_hold one period at a time;
//! 3. actuators: the controller's allocation demands a_cmd = to_actuator·u_hold + trim (its
//!    nominal trim); the variant's actuators give a = clip(rate_limit(a_cmd)) and
//!    u_app = to_input·(a − trim_true) (a trim mismatch acts as a constant disturbance);
//! 4. transport delay: u_plant = u_app from `delay_steps` steps ago (zero before);
//! 5. outputs y = C x + D u_plant + Dw w; at a period start the Kalman predictor updates from
//!    the measured outputs with the input it applied (u_app) — a law compensating du periods
//!    with the u_app of du periods before (the input the plant receives when the delay is du
//!    periods);
//! 6. metrics on the signal vector [y; u_plant; u_hold; a; a_cmd]; verdict tracks on
//!    [x; a_cmd] and the divergence tests on x (see [`crate::sim::verdict`]);
//! 7. x ← A x + B u_plant + Bw w.

use nalgebra::DVector;

use super::super::loop_data::{LoopData, LoopLaw};
use super::super::outcome::{LaneTotals, MetricTotals};
use super::super::plan::{Plan, Scenario, TurbulenceField};
use super::super::qp::{QpSolver, WarmStart};
use super::super::trajectory::{Recorder, Trajectory};
use super::super::verdict::{Reason, ScaleWatch, Segments, Track, VerdictSettings};
use super::super::{QpCounters, SampleOutcome, SolveTimes};

/// Per-metric accumulator, O(1): settling time is exact without a history (see
/// [`Acc::push`]).
#[derive(Debug, Clone)]
struct Acc {
    peak: f64,
    peak_t: f64,
    sum_sq: f64,
    max: f64,
    min: f64,
    count: u64,
    first: f64,
    reference: f64,
    err_max: f64,
    err_min: f64,
    /// Largest |s − ref| so far.
    err_peak: f64,
    /// Whether the signal steps (|ref − first| not negligible); known from step 0.
    stepped: bool,
    /// Last step whose error was outside the settling band.
    last_out: Option<u64>,
}

impl Acc {
    fn new(reference: f64) -> Self {
        Acc {
            peak: 0.0,
            peak_t: 0.0,
            sum_sq: 0.0,
            max: f64::NEG_INFINITY,
            min: f64::INFINITY,
            count: 0,
            first: f64::NAN,
            reference,
            err_max: f64::NEG_INFINITY,
            err_min: f64::INFINITY,
            err_peak: 0.0,
            stepped: false,
            last_out: None,
        }
    }

    /// Adds the value of step k at time t.
    ///
    /// Settling band: 2% of the step |ref − s(0)| — fixed from step 0 — or, for a zero step,
    /// 2% of the final peak error P. The last step outside the band is exact in O(1) for the
    /// latter too: the running peak only grows, the step that sets the final peak is itself
    /// outside 2% P (|e| = P), and from then on the running band is the final one, so
    /// tracking "outside 2% of the running peak" ends on the same last step.
    #[inline]
    fn push(&mut self, s: f64, t: f64) {
        let k = self.count;
        if k == 0 {
            self.first = s;
            let step = (self.reference - s).abs();
            self.stepped = step > 1e-12 * max_sel(self.reference.abs(), 1.0);
        }
        let mag = s.abs();
        if mag > self.peak {
            self.peak = mag;
            self.peak_t = t;
        }
        self.sum_sq += s * s;
        self.max = max_sel(self.max, s);
        self.min = min_sel(self.min, s);
        self.count += 1;
        let e = s - self.reference;
        self.err_max = max_sel(self.err_max, e);
        self.err_min = min_sel(self.err_min, e);
        let ae = e.abs();
        if ae > self.err_peak {
            self.err_peak = ae;
        }
        let band = if self.stepped {
            0.02 * (self.reference - self.first).abs()
        } else {
            0.02 * self.err_peak
        };
        if ae > band {
            self.last_out = Some(k);
        }
    }

    /// The accumulators as every backend hands them to `sim::outcome`.
    fn totals(&self, exceed: u64) -> MetricTotals {
        MetricTotals {
            peak: self.peak,
            peak_t: self.peak_t,
            sum_sq: self.sum_sq,
            max: self.max,
            min: self.min,
            first: self.first,
            reference: self.reference,
            err_max: self.err_max,
            err_min: self.err_min,
            stepped: self.stepped,
            last_out: self.last_out.map_or(-1, |k| k as i64),
            exceed,
        }
    }
}

// The reference arithmetic. The batched kernels (`super::batched`) apply exactly these
// operations, in this order, lane by lane, so that their f64 lanes equal this loop bit for
// bit: dot products are folds from 0 (or from a constant) in column order with separate
// multiply and add (never fused), and running extremes are compare-and-select.

/// c + row · z, folded from c in column order.
#[inline]
pub(crate) fn dot_from(c: f64, row: &[f64], z: &[f64]) -> f64 {
    row.iter().zip(z).fold(c, |acc, (a, b)| acc + a * b)
}

/// The larger of a and b by compare-and-select (b only when b > a).
#[inline]
pub(crate) fn max_sel(a: f64, b: f64) -> f64 {
    if b > a { b } else { a }
}

/// The smaller of a and b by compare-and-select (b only when b < a).
#[inline]
pub(crate) fn min_sel(a: f64, b: f64) -> f64 {
    if b < a { b } else { a }
}

/// out = M z for a row-major M with `z.len()` columns.
fn matvec(m: &[f64], z: &[f64], out: &mut [f64]) {
    for (o, row) in out.iter_mut().zip(m.chunks_exact(z.len().max(1))) {
        *o = dot_from(0.0, row, z);
    }
}

/// out = c + M z, summed from c in column order.
fn affine(m: &[f64], z: &[f64], c: &[f64], out: &mut [f64]) {
    for ((o, row), c) in out.iter_mut().zip(m.chunks_exact(z.len().max(1))).zip(c) {
        *o = dot_from(*c, row, z);
    }
}

/// How many ulps (of the largest magnitude the limiter works with) it may move a command
/// without it counting as clipped; see [`clipped`].
pub(crate) const CLIP_ULPS: f64 = 64.0;

/// Whether the limiter clipped: its output `v` differs from the command `cmd` by more than
/// [`CLIP_ULPS`] ulps of the largest magnitude its arithmetic works with — `v`, `cmd` and
/// `scale` ([`clip_scale`]: the actuator's position limits and rate window) — or either is
/// NaN. A constrained law at an active rate or position constraint hands over a command a
/// little past the bound: its u_prev ± rate·dt and the limiter's a ± step round differently,
/// and its command is the sum of a gain row times θ, certified to rounding of those terms.
/// Measured before this rule: on `gla_nominal` 104 of the limiter's 1 137 changes were
/// 1e-16–1e-15 of the value, the rest 1e-5 or more; on `gla_weights`' QPs the changes at the
/// rate bound were 4e-17–9e-16 rad (up to 130 ulps of the value, 1e-11 of it where a ± step
/// cancels to 4e-6 rad), against a window a ± step of 9e-3 rad and limits of ±0.14 rad.
/// Trimming that is neither saturation nor a nonlinearity of the loop. Every backend applies
/// this rule (the batched kernels in their element type's ulps).
pub(crate) fn clipped(v: f64, cmd: f64, scale: f64) -> bool {
    #[allow(clippy::float_cmp, reason = "an unchanged value is not clipped")]
    let changed = v != cmd;
    changed && !((v - cmd).abs() <= CLIP_ULPS * f64::EPSILON * v.abs().max(cmd.abs()).max(scale))
}

/// The magnitude scale of one actuator's limiter step for [`clipped`]: its largest finite
/// position limit `limit` ([`limit_scales`]) and, with a finite rate `step`, the rate
/// window's edge |a| + step (a: the actuator's last output).
pub(crate) fn clip_scale(limit: f64, a: f64, step: f64) -> f64 {
    if step.is_finite() { limit.max(a.abs() + step) } else { limit }
}

/// Per actuator its largest finite |position limit| (0 with none), for [`clip_scale`].
pub(crate) fn limit_scales(lower: &[f64], upper: &[f64]) -> Vec<f64> {
    lower
        .iter()
        .zip(upper)
        .map(|(&lo, &hi)| {
            [lo, hi].into_iter().filter(|b| b.is_finite()).fold(0.0_f64, |m, b| m.max(b.abs()))
        })
        .collect()
}

/// Tolerance of `limit_fraction` per actuator: `fraction` of its range, or of its largest
/// finite limit (at least 1) when one side is open.
pub(crate) fn limit_tolerances(lower: &[f64], upper: &[f64], fraction: f64) -> Vec<f64> {
    lower
        .iter()
        .zip(upper)
        .map(|(&lo, &hi)| {
            if lo.is_finite() && hi.is_finite() {
                fraction * (hi - lo)
            } else {
                let m =
                    [lo, hi].iter().filter(|v| v.is_finite()).fold(1.0f64, |m, v| m.max(v.abs()));
                fraction * m
            }
        })
        .collect()
}

/// Runs the compiled loop `ld` under `scenario` with the settings, signals and metrics of
/// `plan`; `qp` must be a solver for the loop's law when it is a QP. With
/// `record = Some(n)` the first n steps of every signal are recorded (bounded).
pub fn run(
    plan: &Plan,
    ld: &LoopData,
    scenario: &Scenario,
    mut qp: Option<&mut QpSolver>,
    solve_times: &mut SolveTimes,
    record: Option<usize>,
) -> (SampleOutcome, Option<Trajectory>) {
    let set = &plan.settings;
    let vs: &VerdictSettings = &set.verdict;
    let (nx, nu, nw, ny, na) = (ld.nx, ld.nu, ld.nw, ld.ny, ld.na);
    let dt = set.dt_s;
    let rho = ld.rho;
    let nz = nx + nu + nw;

    let mut x = scenario.x0.clone();
    let mut xe = match &ld.kalman {
        Some(kf) => DVector::from_vec(kf.start(scenario.x0.as_slice())),
        None => DVector::zeros(0),
    };
    let mut x_ref = DVector::zeros(nx);
    let mut w = DVector::zeros(nw);
    // θ = [x̂; x_ref; w; u_prev; preview; committed].
    let lay = ld.layout;
    let mut theta = vec![0.0; lay.len()];
    // The sample's own warm start: its answers never depend on the worker's other samples.
    let mut warm = WarmStart::default();
    let (du, moves) = (lay.committed, lay.moves());
    // The moves of the last solve (one per period) and the commands of the last du periods.
    let mut schedule = DVector::zeros(moves * nu);
    let mut committed = vec![0.0; du * nu];
    let mut memo = crate::sim::plan::PreviewMemo::default();
    let mut u_est = vec![0.0; nu];
    let mut u_hold = DVector::zeros(nu);
    let mut a_cmd = DVector::zeros(na);
    let mut a = DVector::from_column_slice(&ld.trim);
    let mut a_dev = DVector::zeros(na);
    let mut u_app = DVector::zeros(nu);
    let mut fifo: Vec<DVector<f64>> = vec![DVector::zeros(nu); ld.delay_steps];
    let mut fifo_pos = 0usize;
    let mut u_plant = DVector::zeros(nu);
    let mut y = DVector::zeros(ny);
    let mut x_next = DVector::zeros(nx);
    let zero_u = vec![0.0; nu];
    let mut z = vec![0.0; nz];
    // The Kalman predictor's input [x̂; u_app; w] and its innovation.
    let mut ze = vec![0.0; nz];
    let mut innov = vec![0.0; ld.kalman.as_ref().map_or(0, |k| k.measured.len())];
    let mut sig = vec![0.0; plan.signals.len()];
    let mut sat_counts = vec![0u64; na];
    let mut any_sat_steps = 0u64;
    let mut at_limit_counts = vec![0u64; na];
    let mut any_at_limit_steps = 0u64;
    let limit_tol = limit_tolerances(&ld.lower, &ld.upper, set.limit_tolerance);
    let limit_scale = limit_scales(&ld.lower, &ld.upper);
    let mut limited = false;
    let mut qp_counters = QpCounters::default();

    let final_ref = scenario.final_reference(nx);
    // Output references C x_ref (the D and Dw columns see no reference).
    let y_ref: Vec<f64> = (0..ny)
        .map(|i| dot_from(0.0, &ld.m_y[i * nz..i * nz + nx], final_ref.as_slice()))
        .collect();
    let mut accs: Vec<Acc> = plan
        .metrics
        .iter()
        .map(|m| Acc::new(if plan.signals.is_output(m.signal) { y_ref[m.signal] } else { 0.0 }))
        .collect();
    let mut exceed_counts = vec![0u64; plan.metrics.len()];

    // Verdict: tracks on [x; a_cmd], the relative divergence watch on x − x_ref.
    let segments = Segments::new(set.steps, vs.settle_window);
    let tracks_ref = final_ref.iter().chain(ld.alloc_trim.iter());
    let mut tracks: Vec<Track> = tracks_ref.map(|&r| Track::new(r)).collect();
    let base = scenario.x0.iter().chain(scenario.reference.iter().map(|st| &st.value));
    let base = base.fold(0.0f64, |m, v| m.max(v.abs()));
    let window_s = vs.settle_window * set.steps as f64 * dt;
    let scale_until = (((scenario.excitation_end_s(&ld.field) + window_s) / dt).ceil() as usize)
        .min(set.steps.saturating_sub(1));
    let mut watch = ScaleWatch::new(base, scale_until, vs.divergence_factor);
    let mut stopped: Option<(Reason, f64)> = None;
    let mut stopped_signal: Option<usize> = None;
    let mut recorder = record.map(|n| Recorder::new(plan.signals.len(), n.min(set.steps)));
    let (io, co, ao) =
        (plan.signals.input_offset(), plan.signals.cmd_offset(), plan.signals.actuator_offset());
    let n_act_sig = plan.signals.actuators;

    let stations = scenario.gust.as_ref().map_or(Vec::new(), |g| g.stations(&ld.field));
    // Turbulence: its stations on this variant and its field, D steps ahead of them
    // (`TurbulenceInput`).
    let turb_stations = scenario.turbulence.as_ref().map(|tb| tb.stations(&ld.field, dt));
    let mut turb_field = scenario
        .turbulence
        .as_ref()
        .map(|tb| TurbulenceField::new(tb, turb_stations.as_deref().unwrap_or(&[])));

    for k in 0..set.steps {
        let t = k as f64 * dt;
        scenario.x_ref_into(t, &mut x_ref);
        scenario.w_into(t, &stations, &x_ref, &ld.reference_inputs, &mut w);
        if let (Some(f), Some(ts), Some(tb)) =
            (turb_field.as_mut(), &turb_stations, &scenario.turbulence)
        {
            // Field index k + D.
            if k > 0 {
                f.advance(tb);
            }
            f.add_to(ts, w.as_mut_slice());
        }
        // Divergence of the state the step starts from.
        let norm = x.amax();
        if !norm.is_finite() || x.iter().any(|v| v.is_nan()) {
            stopped = Some((Reason::NonFinite, t));
            break;
        }
        if norm > vs.divergence_bound {
            stopped = Some((Reason::BeyondBound, t));
            break;
        }
        if let Some(j) = watch.beyond(k, x.iter().zip(x_ref.iter()).map(|(a, b)| a - b)) {
            stopped = Some((Reason::BeyondScale, t));
            stopped_signal = Some(j);
            break;
        }
        let tick = k % ld.period_steps == 0;
        let tick_index = k / ld.period_steps;
        if tick && tick_index.is_multiple_of(moves) {
            let est = if ld.kalman.is_some() { &xe } else { &x };
            theta[..nx].copy_from_slice(est.as_slice());
            theta[nx..2 * nx].copy_from_slice(x_ref.as_slice());
            theta[2 * nx..2 * nx + nw].copy_from_slice(w.as_slice());
            theta[2 * nx + nw..lay.preview_at()].copy_from_slice(u_hold.as_slice());
            if lay.preview > 0 {
                let block = &mut theta[lay.preview_at()..lay.committed_at()];
                let hold = ld.preview_hold;
                let turb = turb_stations.as_deref().zip(turb_field.as_ref());
                scenario.preview_into(
                    &stations,
                    turb,
                    k,
                    ld.period_steps,
                    dt,
                    hold,
                    w.as_slice(),
                    block,
                    &mut memo,
                );
            }
            theta[lay.committed_at()..].copy_from_slice(&committed);
            match &ld.law {
                LoopLaw::Zero => schedule.fill(0.0),
                LoopLaw::Affine { k, k0 } => affine(k, &theta, k0, schedule.as_mut_slice()),
                LoopLaw::Qp(_) => {
                    let solved = qp.as_deref_mut().is_some_and(|solver| {
                        let theta = DVector::from_column_slice(&theta);
                        let r = solver.solve_warm(&theta, &mut schedule, &mut warm);
                        qp_counters.add(&r);
                        // The histograms time Clarabel calls (with their polish) and warm
                        // steps, not the shortcut's matrix-vector products.
                        solve_times.record(&r);
                        r.solved()
                    });
                    if !solved {
                        // The previous command is held (not the last solve's moves).
                        for m in 0..moves {
                            schedule.rows_mut(m * nu, nu).copy_from(&u_hold);
                        }
                    }
                }
            }
        }
        if tick {
            let m = tick_index % moves;
            u_hold.copy_from(&schedule.rows(m * nu, nu));
        }
        // Actuators: rate limit, then position limit, in actuator space.
        // The controller's allocation (nominal trim) demands; the true actuators respond.
        affine(&ld.alloc, u_hold.as_slice(), &ld.alloc_trim, a_cmd.as_mut_slice());
        let mut any = false;
        let mut any_at = false;
        for j in 0..na {
            let step = ld.rate_per_s[j] * dt;
            let mut v = a_cmd[j];
            if step.is_finite() {
                v = v.clamp(a[j] - step, a[j] + step);
            }
            v = v.clamp(ld.lower[j], ld.upper[j]);
            let c = clipped(v, a_cmd[j], clip_scale(limit_scale[j], a[j], step));
            if c {
                sat_counts[j] += 1;
                any = true;
            }
            if v >= ld.upper[j] - limit_tol[j] || v <= ld.lower[j] + limit_tol[j] {
                at_limit_counts[j] += 1;
                any_at = true;
            }
            a[j] = v;
        }
        if any {
            any_sat_steps += 1;
            limited = true;
        }
        if any_at {
            any_at_limit_steps += 1;
        }
        if ld.mixer {
            for j in 0..na {
                a_dev[j] = a[j] - ld.trim[j];
            }
            affine(&ld.back, a_dev.as_slice(), &zero_u, u_app.as_mut_slice());
        } else {
            u_app.copy_from(&a);
        }
        if ld.delay_steps == 0 {
            u_plant.copy_from(&u_app);
        } else {
            u_plant.copy_from(&fifo[fifo_pos]);
            fifo[fifo_pos].copy_from(&u_app);
            fifo_pos = (fifo_pos + 1) % ld.delay_steps;
        }
        z[..nx].copy_from_slice(x.as_slice());
        z[nx..nx + nu].copy_from_slice(u_plant.as_slice());
        z[nx + nu..].copy_from_slice(w.as_slice());
        matvec(&ld.m_y, &z, y.as_mut_slice());
        if tick {
            // The estimator's input: the command applied now, or du periods ago; then this
            // period's command joins the committed moves.
            if du > 0 {
                u_est.copy_from_slice(&committed[..nu]);
                committed.copy_within(nu.., 0);
                committed[(du - 1) * nu..].copy_from_slice(u_app.as_slice());
            } else {
                u_est.copy_from_slice(u_app.as_slice());
            }
        }
        if tick && let Some(kf) = &ld.kalman {
            // x̂ ← [Ai | Bi | Bwi] [x̂; u_est; w] + L (y_m − [Ci | Di | Dwi]_m [x̂; u_est; w]),
            // fed the input it applied (after saturation; du periods ago under compensation).
            ze[..nx].copy_from_slice(xe.as_slice());
            ze[nx..nx + nu].copy_from_slice(&u_est);
            ze[nx + nu..].copy_from_slice(w.as_slice());
            for (r, &oi) in kf.measured.iter().enumerate() {
                let pred: f64 = dot_from(0.0, &kf.m_y[r * nz..(r + 1) * nz], &ze);
                // The sensor reads the output with its noise (metrics see the true output).
                let measured = match &scenario.sensor_noise {
                    Some(n) if n.on(oi) => y[oi] + n.at(k, oi),
                    _ => y[oi],
                };
                innov[r] = measured - pred;
            }
            let nm = innov.len();
            for i in 0..nx {
                let v = dot_from(0.0, &kf.m_x[i * nz..(i + 1) * nz], &ze);
                xe[i] = dot_from(v, &kf.l[i * nm..(i + 1) * nm], &innov);
            }
        }
        // Signal vector.
        sig[..ny].copy_from_slice(y.as_slice());
        sig[io..io + nu].copy_from_slice(u_plant.as_slice());
        sig[co..co + nu].copy_from_slice(u_hold.as_slice());
        if n_act_sig > 0 {
            sig[ao..ao + na].copy_from_slice(a.as_slice());
            sig[ao + na..ao + 2 * na].copy_from_slice(a_cmd.as_slice());
            let eo = plan.signals.extremes_offset();
            let ext = |v: &DVector<f64>, f: fn(f64, f64) -> f64| v.iter().copied().fold(v[0], f);
            sig[eo] = ext(&a, max_sel);
            sig[eo + 1] = ext(&a, min_sel);
            sig[eo + 2] = ext(&a_cmd, max_sel);
            sig[eo + 3] = ext(&a_cmd, min_sel);
        }
        // Against the limits the controller was designed with (its "by construction" promise);
        // the true limits of the variant act through the limiter above.
        let mut excess = 0.0f64;
        for j in 0..na {
            let (lo, hi) = (ld.design_lower[j], ld.design_upper[j]);
            excess = max_sel(max_sel(excess, lo - a_cmd[j]), a_cmd[j] - hi);
        }
        sig[plan.signals.excess_index()] = excess;
        for (mi, m) in plan.metrics.iter().enumerate() {
            let s = sig[m.signal];
            accs[mi].push(s, t);
            if let Some((lo, hi)) = m.limits
                && (s < lo || s > hi)
            {
                exceed_counts[mi] += 1;
            }
        }
        let phase = segments.phase(k);
        for (tr, v) in tracks.iter_mut().zip(x.iter().chain(a_cmd.iter())) {
            tr.push(*v, phase);
        }
        if let Some(r) = recorder.as_mut() {
            r.push(k, t, &sig);
        }
        // Plant update.
        matvec(&ld.m_x, &z, x_next.as_mut_slice());
        std::mem::swap(&mut x, &mut x_next);
    }

    // The one finalisation every backend shares (`sim::outcome`).
    let totals = LaneTotals {
        metrics: accs.iter().zip(&exceed_counts).map(|(acc, &e)| acc.totals(e)).collect(),
        tracks,
        saturated: sat_counts,
        any_saturated: any_sat_steps,
        at_limit: at_limit_counts,
        any_at_limit: any_at_limit_steps,
        limited,
        stopped: stopped.map(|(reason, at)| (reason, at, stopped_signal)),
        steps: accs.first().map_or(0, |a| a.count),
        rho,
        persistent: scenario.persistent(),
        mixer: ld.mixer,
    };
    (totals.outcome_with(plan, ld.is_qp().then_some(qp_counters)), recorder.map(Recorder::finish))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limiter_clips_beyond_rounding_only() {
        let bound: f64 = 0.008_726_646_259_971_648; // 100°/s over 5 ms, rad
        // A few ulps past the bound, as a QP at an active rate constraint hands it over.
        let past = f64::from_bits(bound.to_bits() + 3);
        assert!(!clipped(bound, past, 0.0) && !clipped(-bound, -past, 0.0));
        assert!(!clipped(bound, bound, 0.0));
        // The rule's edge: 64 ulps of the magnitude in, beyond it out.
        assert!(!clipped(bound, bound * (1.0 + 62.0 * f64::EPSILON), 0.0));
        assert!(clipped(bound, bound * (1.0 + 65.0 * f64::EPSILON), 0.0));
        // Real clips, however small against the value, and NaN.
        assert!(clipped(bound, bound * (1.0 + 1e-12), 0.0) && clipped(0.0, 1e-300, 0.0));
        assert!(clipped(f64::NAN, f64::NAN, 0.0) && clipped(bound, f64::NAN, 0.0));
        // The limiter's own magnitudes set the scale: at a rate window a ± step that cancels
        // (a = −step: v = a + step ≈ 0), a change of 24 ulps of the window's edge is rounding
        // (gla_weights' QP at k = 80: cmd −3.65984045360912e-6, v −3.65984045365073e-6).
        let (a, lim) = (-bound, 0.139_626_340_159_546_37); // 8°
        let (v, cmd) = (-3.659_840_453_650_725_6e-6, -3.659_840_453_609_122_8e-6);
        assert!(clipped(v, cmd, 0.0), "against the value alone it is 1.1e-11 of it");
        assert!(!clipped(v, cmd, clip_scale(0.0, a, bound)) && !clipped(v, cmd, lim));
        // …and the position limits: 64 ulps of 8° is 2e-15 rad; 1e-14 rad is a clip.
        assert!(!clipped(0.05, 0.05 + 1.5e-15, clip_scale(lim, 0.05, f64::INFINITY)));
        assert!(clipped(0.05, 0.05 + 1e-14, clip_scale(lim, 0.05, f64::INFINITY)));
        assert_eq!(limit_scales(&[-lim, f64::NEG_INFINITY], &[0.1, f64::INFINITY]), [lim, 0.0]);
    }

    /// The settling time by its definition, from the whole history.
    fn settling_by_definition(s: &[f64], reference: f64, dt: f64) -> f64 {
        let step = (reference - s[0]).abs();
        let errors: Vec<f64> = s.iter().map(|v| (v - reference).abs()).collect();
        let band = if step > 1e-12 * reference.abs().max(1.0) {
            0.02 * step
        } else {
            0.02 * errors.iter().copied().fold(0.0, f64::max)
        };
        match errors.iter().rposition(|&e| e > band) {
            None => 0.0,
            Some(last) if last + 1 >= errors.len() => f64::NAN,
            Some(last) => (last + 1) as f64 * dt,
        }
    }

    #[test]
    fn o1_settling_time_equals_the_definition_on_random_histories() {
        // Random walks that decay, with and without a step, some ending outside the band;
        // the zero-step band (2% of the final peak error) is the case that needs the argument.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for case in 0..2000 {
            let n = 1 + (case % 300);
            let reference = if case % 3 == 0 { 0.0 } else { 10.0 * rnd() };
            let mut v = 10.0 * rnd();
            let decay = 0.9 + 0.1 * (rnd() + 0.5);
            let hist: Vec<f64> = (0..n)
                .map(|k| {
                    v = reference + (v - reference) * decay + rnd() * 0.3f64.powi(k % 7);
                    v
                })
                .collect();
            let mut acc = Acc::new(reference);
            for (k, &s) in hist.iter().enumerate() {
                acc.push(s, k as f64 * 0.01);
            }
            let got = acc.totals(0).settling_time(acc.count, 0.01);
            let want = settling_by_definition(&hist, reference, 0.01);
            assert!(
                got.to_bits() == want.to_bits() || (got - want).abs() < 1e-12,
                "case {case}: O(1) {got} vs definition {want}"
            );
        }
    }
}
