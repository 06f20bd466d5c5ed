//! The `Plan`: plant variants × scenarios × controllers, with the metrics to compute.
//! Everything a backend needs, and nothing about files or studies.
//!
//! A plan does not hold its variants: a [`SampleSource`] builds each one when a backend asks
//! for it (samples of one variant are contiguous), so a backend streams blocks of samples
//! and memory stays O(samples × metrics), never O(samples × n²). [`FixedSource`] holds
//! explicit lists (tests, nominal runs).

use std::sync::Arc;

use nalgebra::DVector;

use super::SimError;
use super::signal::{MetricSpec, SignalSet};
use super::verdict::VerdictSettings;
use crate::control::Controller;
use crate::model::gust::{DrydenVertical, OneMinusCosine};
use crate::model::{Actuation, StateSpace};
use crate::sampling::normal_pair;

/// One plant variant: the discrete plant at the simulation step for one parameter set, and
/// the controller designs it is closed with.
#[derive(Debug, Clone)]
pub struct Variant {
    /// The full parameter vector of the model family (true plant).
    pub params: Vec<f64>,
    /// Discrete plant at the simulation step.
    pub plant: StateSpace,
    /// Actuators of this variant (limits may depend on parameters).
    pub actuation: Actuation,
    /// Disturbance channels driven by state references: (state, disturbance).
    pub reference_inputs: Vec<(usize, usize)>,
    /// How this variant meets a frozen gust field (its airspeed, its gust stations).
    pub field: FrozenField,
    /// The design of each controller of the plan for this variant: the nominal ones, or
    /// designs on this variant's own internal model (`acts_on = "both"`).
    pub designs: Vec<Arc<Controller>>,
}

/// How a plant variant meets a frozen gust field: the true airspeed it penetrates the field
/// at, and its gust stations — the disturbance channel of each aerodynamic station group and
/// its distance (m) aft of the gust reference point (the alpha probe of `transport_gla`).
/// Empty for plants without stations; a study's gust then names one channel.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrozenField {
    /// True airspeed of the variant (m/s), when the model knows it.
    pub airspeed_m_s: Option<f64>,
    /// (disturbance channel, distance aft of the reference point in m), in channel order.
    pub stations: Vec<(usize, f64)>,
}

impl FrozenField {
    /// The field of a plant (its airspeed and gust stations).
    pub fn of(plant: &crate::model::Plant) -> Self {
        FrozenField { airspeed_m_s: plant.airspeed_m_s, stations: plant.gust_stations.clone() }
    }
}

/// Where a gust acts on one loop: a disturbance channel, the penetration speed and the time
/// the gust front reaches that channel's station.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GustStation {
    /// Disturbance channel.
    pub channel: usize,
    /// True airspeed (m/s).
    pub airspeed_m_s: f64,
    /// Time the gust front reaches the station (s).
    pub start_s: f64,
    /// How long before the station the probe (the reference point) measures the gust that
    /// reaches it: x / V for a station x m aft of it (s); 0 for a gust on a named channel.
    pub lead_s: f64,
}

impl GustStation {
    /// Whole controller periods of `period_s` the probe's lead covers: ⌊lead (1 + 1e-12) /
    /// period⌋ (the margin lets a lead of exactly i periods cover the i-th); saturates.
    pub fn lead_periods(&self, period_s: f64) -> usize {
        let n = (self.lead_s * (1.0 + 1e-12) / period_s).floor();
        if n.is_finite() && n > 0.0 { n.min(u32::MAX as f64 - 1.0) as usize } else { 0 }
    }
}

/// A step in a state reference at `time_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceStep {
    /// When the step happens (s).
    pub time_s: f64,
    /// State index.
    pub state: usize,
    /// New reference value (absolute, deviation coordinates).
    pub value: f64,
}

/// One sample's gust values already evaluated by its previews, per station: consecutive
/// ticks look ahead over the same steps, so a tick evaluates about one new step per station
/// instead of its whole lead. A value is the same expression of its step either way, so the
/// preview is the same bit for bit with a fresh memo or a reused one (of the same sample).
#[derive(Debug, Clone, Default)]
pub struct PreviewMemo {
    /// The controller period the memo was set up for (steps).
    period_steps: usize,
    /// Per station.
    stations: Vec<StationMemo>,
    /// Per station: its channel and lead (whole periods), as [`preview_plan`] reads them.
    leads: Vec<(usize, usize)>,
    /// The sample's gust on the step grid, when its runner evaluated it once for every
    /// controller ([`GustTable`]): the values are read from it instead of evaluated.
    table: Option<Arc<GustTable>>,
}

impl PreviewMemo {
    /// An empty memo whose values are read from `table` when given (see [`GustTable`]).
    pub fn reading(table: Option<Arc<GustTable>>) -> Self {
        PreviewMemo { table, ..PreviewMemo::default() }
    }
}

/// One sample's gust at each of its stations on the simulation's step grid, evaluated once:
/// per station the values at the steps where its gust can be nonzero (the support with a
/// step's margin each side), each the expression the simulation evaluates, `at_time(m·dt)`
/// ([`GustInput::at_step`] evaluates any other step). Built per sample by a runner that flies
/// it under several controllers, so every controller reads the same values for w and for the
/// preview instead of evaluating the cosine again.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GustTable {
    /// Per station (in [`GustInput::stations`] order): the first step held and the values,
    /// exactly 0 before and after them; `None` where the support is not finite or too long.
    stations: Vec<Option<(usize, Vec<f64>)>>,
}

impl GustTable {
    /// Station `si`'s first held step and values, as [`GustInput::at_step`] reads them (it
    /// returns `values[m − first]` inside them and exactly 0 outside); None where the station
    /// is evaluated step by step instead.
    pub fn held(&self, si: usize) -> Option<(usize, &[f64])> {
        let (first, v) = self.stations.get(si)?.as_ref()?;
        Some((*first, v))
    }
}

/// The longest support a [`GustTable`] holds per station (steps); a longer one (a very slow
/// penetration) is evaluated step by step instead.
const GUST_TABLE_MAX: usize = 1 << 16;

/// The gust one station will see at the steps a preview reads: `count` values at steps
/// `first`, `first` + period, …, oldest at `values[head]`, in a ring.
#[derive(Debug, Clone, Default)]
struct StationMemo {
    /// The station's lead (whole controller periods).
    lead: usize,
    /// The ring.
    values: Vec<f64>,
    /// Slot of the oldest value.
    head: usize,
    /// Values held.
    count: usize,
    /// Step of the oldest value.
    first: usize,
}

impl StationMemo {
    /// Makes the ring hold the values at the `w` steps from `from`, `period` apart: keeps
    /// those it holds (the window of the last tick, moved on by one or more periods) and
    /// evaluates the others with `at` (in step order).
    #[inline]
    fn slide(&mut self, from: usize, period: usize, w: usize, mut at: impl FnMut(usize) -> f64) {
        // The window moved on by `drop` periods (one from tick to tick: no division then).
        let drop = if self.count == 0 || from < self.first {
            None
        } else if from == self.first + period {
            Some(1)
        } else {
            let d = from - self.first;
            d.is_multiple_of(period).then_some(d / period)
        };
        match drop.filter(|&d| d <= self.count && w <= self.values.len()) {
            Some(d) => {
                self.head = self.wrap(self.head + d);
                self.count -= d;
            }
            None => {
                self.values.resize(w.max(self.values.len()), 0.0);
                (self.head, self.count) = (0, 0);
            }
        }
        self.first = from;
        while self.count < w {
            let slot = self.wrap(self.head + self.count);
            self.values[slot] = at(from + self.count * period);
            self.count += 1;
        }
    }

    /// A slot index below twice the ring's length, wrapped into it (no division).
    #[inline(always)]
    fn wrap(&self, i: usize) -> usize {
        if i >= self.values.len() { i - self.values.len() } else { i }
    }

    /// The i-th value of the window.
    #[inline]
    fn value(&self, i: usize) -> f64 {
        self.values[self.wrap(self.head + i)]
    }
}

/// Where an entry of a gust preview block comes from ([`preview_plan`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PreviewSource {
    /// 0: beyond a station's lead without hold.
    Zero,
    /// The channel's current w: a channel without a station.
    Held,
    /// The gust `station` sees at simulation step `step` (0.0 + its value).
    Gust {
        /// The station (in [`GustInput::stations`] order).
        station: usize,
        /// The step.
        step: usize,
    },
}

/// The rule of [`GustInput::preview_entries`] for stations of `leads` (per station its
/// channel and lead in whole periods) on `nw` channels at the tick of step `k`: the entries
/// of the block of `blocks` periods that the block `moved` solve ticks older (moved to the
/// front) cannot supply, as `put(period i, channel, source)`; `moved` ≥ `blocks` puts
/// every entry. The same rule for every lane whose stations have these channels and leads,
/// whatever their gusts: a batched kernel applies it once for all its lanes.
#[allow(clippy::too_many_arguments, reason = "the tick and the block's shape")]
pub fn preview_plan(
    leads: &[(usize, usize)],
    nw: usize,
    k: usize,
    period_steps: usize,
    hold: bool,
    blocks: usize,
    moved: usize,
    mut put: impl FnMut(usize, usize, PreviewSource),
) {
    // Channels without a station hold their current w.
    for c in 0..nw {
        if !leads.iter().any(|&(ch, _)| ch == c) {
            for i in 0..blocks {
                put(i, c, PreviewSource::Held);
            }
        }
    }
    // Without hold the entries beyond the lead are 0 in every block, so a moved block
    // already holds them (moved from beyond the lead, or left in place there).
    let fill = if hold || moved >= blocks { blocks } else { 0 };
    for (station, &(c, lead)) in leads.iter().enumerate() {
        let w = if hold { lead } else { lead.min(blocks) };
        if w == 0 {
            // No lead: 0, or with hold the gust the station sees now.
            let v = if hold && blocks > 0 {
                PreviewSource::Gust { station, step: k }
            } else {
                PreviewSource::Zero
            };
            for i in 0..fill {
                put(i, c, v);
            }
            continue;
        }
        // Entry i: the gust at step k + (i + 1)·period, where the probe has measured it.
        let at = |i: usize| PreviewSource::Gust { station, step: k + (i + 1) * period_steps };
        let covered = lead.min(blocks);
        let beyond = if hold { at(w - 1) } else { PreviewSource::Zero };
        for i in covered.saturating_sub(moved)..covered {
            put(i, c, at(i));
        }
        for i in covered..fill.max(covered) {
            put(i, c, beyond);
        }
    }
}

/// A discrete gust in a frozen field: on one disturbance channel the study names, or on
/// every gust station of the plant, each seeing it when the front reaches it.
#[derive(Debug, Clone, PartialEq)]
pub struct GustInput {
    /// Disturbance channel named by the study; `None`: the variant's gust stations.
    pub channel: Option<usize>,
    /// The gust shape.
    pub gust: OneMinusCosine,
    /// True airspeed used to penetrate the frozen field (m/s); `None`: the variant's.
    pub airspeed_m_s: Option<f64>,
    /// Time the gust front reaches the reference point (s): the named channel, or the
    /// station at distance 0.
    pub start_s: f64,
}

impl GustInput {
    /// Where the gust acts on a variant with `field`, in station order. A station at x m aft
    /// of the reference point sees the front at start + x / V. Without an airspeed from
    /// the study or the variant (study validation prevents it) V is NaN and so is the gust.
    pub fn stations(&self, field: &FrozenField) -> Vec<GustStation> {
        let v = self.airspeed_m_s.or(field.airspeed_m_s).unwrap_or(f64::NAN);
        match self.channel {
            Some(channel) => {
                vec![GustStation { channel, airspeed_m_s: v, start_s: self.start_s, lead_s: 0.0 }]
            }
            None => field
                .stations
                .iter()
                .map(|&(channel, x)| GustStation {
                    channel,
                    airspeed_m_s: v,
                    start_s: self.start_s + x / v,
                    lead_s: x / v,
                })
                .collect(),
        }
    }

    /// Whether where and when the gust acts depends on the variant (its stations or its
    /// airspeed) rather than on the study alone.
    pub fn depends_on_variant(&self) -> bool {
        self.channel.is_none() || self.airspeed_m_s.is_none()
    }

    /// The time its tail leaves the last station (s).
    pub fn end_s(&self, field: &FrozenField) -> f64 {
        self.stations(field)
            .iter()
            .map(|s| s.start_s + 2.0 * self.gust.gradient_m / s.airspeed_m_s)
            .fold(self.start_s, f64::max)
    }

    /// The preview of the gust at the controller tick of simulation step `k`: for i = 1 …
    /// `periods`, the gust each station will see at step k + i·`period_steps` (evaluated at
    /// that step's time, exactly as the simulation will: 0.0 + the station's gust) where the
    /// probe has already measured it (i ≤ the station's [`GustStation::lead_periods`]);
    /// beyond the lead zero (the seed's rule) or, with `hold`, the last value the probe
    /// measured for that station; channels that are not stations keep `held` (the current
    /// w). Written period-major into `out` (periods × nw). One station per channel.
    /// `memo` keeps the values evaluated for one sample from tick to tick (one memo per
    /// sample; see [`PreviewMemo`]).
    #[allow(clippy::too_many_arguments, reason = "the tick and what fills its preview")]
    pub fn preview_into(
        &self,
        stations: &[GustStation],
        k: usize,
        period_steps: usize,
        dt: f64,
        hold: bool,
        held: &[f64],
        out: &mut [f64],
        memo: &mut PreviewMemo,
    ) {
        let nw = held.len().max(1);
        let blocks = out.len() / nw;
        let put = |i: usize, c: usize, v: f64| out[i * nw + c] = v;
        self.preview_entries(stations, k, period_steps, dt, hold, held, blocks, blocks, memo, put);
    }

    /// The entries of [`GustInput::preview_into`]'s block of `blocks` periods that a
    /// block `moved` solve ticks older cannot supply, as `put(period i, channel, value)`:
    /// block i of the last preview, `moved` blocks on, is block i − `moved` now, so where a
    /// station's covered values (its lead) reach that far they are the same values (the
    /// same steps, the same expression) and the caller keeps them, moved to the front (the
    /// blocks the move vacates left as they were); every other entry is put: the newly
    /// covered ones, with `hold` those beyond the lead and every entry of a station without
    /// lead (they change from tick to tick; without hold they are 0 in every block, so the
    /// moved block holds them already), and every entry of a channel without a station.
    /// `moved` ≥ `blocks` puts every entry (the whole block, no older one).
    #[allow(clippy::too_many_arguments, reason = "the tick and what fills its preview")]
    pub fn preview_entries(
        &self,
        stations: &[GustStation],
        k: usize,
        period_steps: usize,
        dt: f64,
        hold: bool,
        held: &[f64],
        blocks: usize,
        moved: usize,
        memo: &mut PreviewMemo,
        mut put: impl FnMut(usize, usize, f64),
    ) {
        let period_s = period_steps as f64 * dt;
        if memo.stations.len() != stations.len() || memo.period_steps != period_steps {
            memo.period_steps = period_steps;
            memo.stations = stations
                .iter()
                .map(|s| StationMemo { lead: s.lead_periods(period_s), ..Default::default() })
                .collect();
            memo.leads =
                stations.iter().zip(&memo.stations).map(|(s, m)| (s.channel, m.lead)).collect();
        }
        let PreviewMemo { stations: rings, leads, table, .. } = memo;
        let table = table.as_deref();
        // The gust station si sees at step m, as the simulation evaluates it (0.0 + …).
        let at = |si: usize, m: usize| {
            let s = &stations[si];
            0.0 + match table {
                Some(t) => self.at_step(t, si, s, m, dt),
                None => self.gust.at_time(m as f64 * dt, s.airspeed_m_s, s.start_s),
            }
        };
        // Without the table each station's ring keeps the values its window reads (steps
        // k + i·period for i = 1 … w) from tick to tick.
        if table.is_none() {
            for (si, sm) in rings.iter_mut().enumerate() {
                let w = if hold { sm.lead } else { sm.lead.min(blocks) };
                if w > 0 {
                    sm.slide(k + period_steps, period_steps, w, |m| at(si, m));
                }
            }
        }
        let value = |si: usize, m: usize| match table {
            Some(_) => at(si, m),
            None if m == k => at(si, m),
            None => rings[si].value((m - k) / period_steps - 1),
        };
        preview_plan(leads, held.len(), k, period_steps, hold, blocks, moved, |i, c, src| {
            let v = match src {
                PreviewSource::Zero => 0.0,
                PreviewSource::Held => held[c],
                PreviewSource::Gust { station, step } => value(station, step),
            };
            put(i, c, v);
        });
    }

    /// Adds the gust at time `t` to `w` (f64, per channel), station by station.
    pub fn add_at(&self, stations: &[GustStation], t: f64, w: &mut [f64]) {
        for s in stations {
            w[s.channel] += self.gust.at_time(t, s.airspeed_m_s, s.start_s);
        }
    }

    /// [`GustInput::add_at`] at step `k` (time k·dt), reading `table` (built by
    /// [`GustInput::table`] for these stations and dt): the same values.
    pub fn add_at_step(
        &self,
        stations: &[GustStation],
        table: &GustTable,
        k: usize,
        dt: f64,
        w: &mut [f64],
    ) {
        for (si, s) in stations.iter().enumerate() {
            w[s.channel] += self.at_step(table, si, s, k, dt);
        }
    }

    /// The gust station `si` (`s`) sees at step `m`, `at_time(m·dt)`: read from `table`
    /// (0 outside the steps it holds, as the gust is there), evaluated where it holds none.
    #[inline]
    pub fn at_step(&self, table: &GustTable, si: usize, s: &GustStation, m: usize, dt: f64) -> f64 {
        match table.stations.get(si) {
            Some(Some((first, v))) => {
                m.checked_sub(*first).and_then(|i| v.get(i)).map_or(0.0, |&x| x)
            }
            _ => self.gust.at_time(m as f64 * dt, s.airspeed_m_s, s.start_s),
        }
    }

    /// The gust at `stations` on the step grid of `dt` ([`GustTable`]): per station the steps
    /// from two before its front arrives (step ⌊t₀/dt⌋ − 1) to one after its tail leaves
    /// (⌈t₁/dt⌉ + 1, exclusive), so at every other step m the distance V (m·dt − t₀) is
    /// below 0 or beyond 2H by at least V·dt less rounding, where the gust is exactly 0;
    /// none where the airspeed, gradient or dt is not positive or that span not finite or
    /// longer than 65 536 steps.
    pub fn table(&self, stations: &[GustStation], dt: f64) -> GustTable {
        let held = |s: &GustStation| {
            let end = s.start_s + 2.0 * self.gust.gradient_m / s.airspeed_m_s;
            let (first, last) = ((s.start_s / dt).floor() - 1.0, (end / dt).ceil() + 1.0);
            let positive = s.airspeed_m_s > 0.0 && self.gust.gradient_m > 0.0 && dt > 0.0;
            let finite = positive && first.is_finite() && last.is_finite();
            if !(finite && last - first < GUST_TABLE_MAX as f64) {
                return None;
            }
            let (first, last) = (first.max(0.0) as usize, last.max(0.0) as usize);
            let at = |m: usize| self.gust.at_time(m as f64 * dt, s.airspeed_m_s, s.start_s);
            Some((first, (first..last.max(first)).map(at).collect()))
        };
        GustTable { stations: stations.iter().map(held).collect() }
    }
}

/// Dryden turbulence, one realisation per (seed, stream): on one disturbance channel the
/// study names, or as a frozen field on every gust station of the plant.
///
/// **Frozen field.** The filter runs at the reference point (the probe, distance 0); a
/// station x m aft of it sees the value the probe saw d = round(x / (V·dt)) steps earlier
/// (whole steps: the field is a sampled sequence), V the turbulence's airspeed. So that every
/// station sees one field from the first step, the field starts D = max d steps before the
/// simulation: field index m = k + D at simulation step k, η\[m\] drives index m (m = 0 is
/// the stationary start). On one named channel D = 0 and the field is the filter's output at
/// step k, as before stations existed.
#[derive(Debug, Clone, PartialEq)]
pub struct TurbulenceInput {
    /// Disturbance channel named by the study; `None`: the variant's gust stations.
    pub channel: Option<usize>,
    /// The discrete filter at the simulation step.
    pub filter: DrydenVertical,
    /// True airspeed the field is penetrated at (m/s): the filter's, and the stations' delays.
    pub airspeed_m_s: f64,
    /// The filter starts from rest (field index 0 is 0) instead of its stationary
    /// distribution: the field then fades in over a few L / V instead of meeting the plant,
    /// at rest, as a step of size σ at t = 0.
    pub quiet_start: bool,
    /// Seed of the noise.
    pub seed: u64,
    /// Realisation: white noise η\[m\] = normal_pair(seed, stream, m), so every controller of
    /// a sample sees the same turbulence (paired comparison) and runs are reproducible.
    pub stream: u64,
}

/// Where the turbulence field acts on one loop: a disturbance channel and its delay behind
/// the probe in whole simulation steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TurbulenceStation {
    /// Disturbance channel.
    pub channel: usize,
    /// Steps the station sees the field after the probe.
    pub delay_steps: usize,
}

impl TurbulenceStation {
    /// Whole controller periods of `period_steps` the probe's lead covers: ⌊d / period⌋.
    pub fn lead_periods(&self, period_steps: usize) -> usize {
        self.delay_steps / period_steps.max(1)
    }
}

impl TurbulenceInput {
    /// The two standard normals driving field index `m` (m = 0 draws the stationary start):
    /// both from the one Philox block at counter `m` ([`normal_pair`]), so a device draws one
    /// block per lane and step.
    pub fn eta(&self, m: usize) -> [f64; 2] {
        normal_pair(self.seed, self.stream, m as u64)
    }

    /// Where the field acts on a variant with `field` at simulation step `dt_s`, in station
    /// order (the named channel with no delay, or every gust station).
    pub fn stations(&self, field: &FrozenField, dt_s: f64) -> Vec<TurbulenceStation> {
        match self.channel {
            Some(channel) => vec![TurbulenceStation { channel, delay_steps: 0 }],
            None => field
                .stations
                .iter()
                .map(|&(channel, x)| {
                    let d = (x / (self.airspeed_m_s * dt_s)).round();
                    let delay_steps = if d.is_finite() && d > 0.0 { d as usize } else { 0 };
                    TurbulenceStation { channel, delay_steps }
                })
                .collect(),
        }
    }
}

/// The turbulence field of one loop while it runs (f64, on every backend's host side): the
/// filter state at the current field index and the last D + 1 values it took at the probe.
#[derive(Debug, Clone)]
pub struct TurbulenceField {
    state: [f64; 2],
    /// Field values by index m mod (D + 1).
    ring: Vec<f64>,
    /// Current field index (k + D at simulation step k).
    m: usize,
}

impl TurbulenceField {
    /// The field at simulation step 0 for `stations`: the stationary (or quiet) start at
    /// index 0 advanced to index D, the deepest station's delay.
    pub fn new(tb: &TurbulenceInput, stations: &[TurbulenceStation]) -> Self {
        let depth = Self::depth(stations);
        let state = if tb.quiet_start { [0.0; 2] } else { tb.filter.stationary_state(tb.eta(0)) };
        let mut f = TurbulenceField { state, ring: vec![0.0; depth + 1], m: 0 };
        f.ring[0] = f.output(tb);
        for _ in 0..depth {
            f.advance(tb);
        }
        f
    }

    /// The deepest delay of `stations` (the D of [`Self::new`]).
    pub fn depth(stations: &[TurbulenceStation]) -> usize {
        stations.iter().map(|s| s.delay_steps).max().unwrap_or(0)
    }

    fn output(&self, tb: &TurbulenceInput) -> f64 {
        tb.filter.c[0] * self.state[0] + tb.filter.c[1] * self.state[1]
    }

    /// Field index the filter state stands at.
    pub fn index(&self) -> usize {
        self.m
    }

    /// The filter state (what a device continues from).
    pub fn state(&self) -> [f64; 2] {
        self.state
    }

    /// The field value `behind` indices before the current one (0 ≤ behind ≤ D): what a
    /// station `behind` steps aft of the probe sees now.
    pub fn behind(&self, behind: usize) -> f64 {
        let r = self.ring.len();
        self.ring[(self.m + r - behind % r) % r]
    }

    /// Adds the field at each station to `w` (per channel).
    pub fn add_to(&self, stations: &[TurbulenceStation], w: &mut [f64]) {
        for s in stations {
            w[s.channel] += self.behind(s.delay_steps);
        }
    }

    /// Advances the filter one step (η of the next index) and stores the new value.
    pub fn advance(&mut self, tb: &TurbulenceInput) {
        self.m += 1;
        tb.filter.step(&mut self.state, tb.eta(self.m));
        let r = self.ring.len();
        self.ring[self.m % r] = self.output(tb);
    }

    /// The turbulence station `s` will see `ahead` steps from now where the probe has already
    /// measured it (ahead ≤ its delay), else `None`.
    pub fn ahead(&self, s: &TurbulenceStation, ahead: usize) -> Option<f64> {
        (ahead <= s.delay_steps).then(|| self.behind(s.delay_steps - ahead))
    }
}

/// White noise on the measurements the estimator reads (not on the outputs metrics see):
/// output i reads y_i + std_i η, η a standard normal from the same counter-based generator
/// as turbulence, keyed by the sample's seed and stream (tagged, so it is independent of the
/// sample's turbulence) and by (step, output): reproducible for any thread count or backend.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorNoise {
    /// Standard deviation per plant output (its unit; 0: that output is exact).
    pub std: Vec<f64>,
    /// Seed of the noise.
    pub seed: u64,
    /// The sample's stream (as turbulence's).
    pub stream: u64,
}

impl SensorNoise {
    /// XORed into the stream: sensor noise and turbulence of one sample are different draws
    /// (streams are sample indices, or u64::MAX for nominal runs: no collision below 2⁵⁶).
    pub const STREAM_TAG: u64 = 0x5345_4e53_0000_0000;

    /// The noise on output `output` at step `k`: outputs pair up on one Philox block per
    /// step (block index k·⌈ny/2⌉ + output/2, normal output mod 2).
    pub fn at(&self, k: usize, output: usize) -> f64 {
        let std = self.std[output];
        if std == 0.0 {
            return 0.0;
        }
        let pairs = self.std.len().div_ceil(2);
        let eta =
            normal_pair(self.seed, self.stream ^ Self::STREAM_TAG, (k * pairs + output / 2) as u64);
        std * eta[output % 2]
    }

    /// Whether output `output` is noisy.
    pub fn on(&self, output: usize) -> bool {
        self.std[output] != 0.0
    }
}

/// Exogenous inputs that do not change the plant matrices.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name (reports).
    pub name: String,
    /// Initial state.
    pub x0: DVector<f64>,
    /// Reference steps, in time order.
    pub reference: Vec<ReferenceStep>,
    /// Optional gust.
    pub gust: Option<GustInput>,
    /// Optional turbulence (added by the step function, which owns the filter state).
    pub turbulence: Option<TurbulenceInput>,
    /// Optional noise on the measured outputs.
    pub sensor_noise: Option<SensorNoise>,
}

impl Scenario {
    /// The state reference at time `t` (piecewise constant).
    pub fn x_ref_into(&self, t: f64, out: &mut DVector<f64>) {
        out.fill(0.0);
        for s in &self.reference {
            if t + 1e-12 >= s.time_s {
                out[s.state] = s.value;
            }
        }
    }
    /// When the scenario's last transient excitation is over (s): the last reference step,
    /// or the gust's tail leaving the aircraft; 0 for initial offsets alone. Turbulence is
    /// persistent ([`Scenario::persistent`]) and does not count here.
    pub fn excitation_end_s(&self, field: &FrozenField) -> f64 {
        let steps = self.reference.iter().map(|s| s.time_s).fold(0.0, f64::max);
        let gust = self.gust.as_ref().map_or(0.0, |g| g.end_s(field));
        steps.max(gust)
    }
    /// The steps at which the 1-cos gust can be non-zero (outside them `at_time` is exactly
    /// 0): from one step before it enters to one step after its tail leaves, within
    /// `0..steps`; every step when its times are not finite; `None` without a gust.
    pub fn gust_steps(
        &self,
        field: &FrozenField,
        dt: f64,
        steps: usize,
    ) -> Option<std::ops::Range<usize>> {
        let g = self.gust.as_ref()?;
        let start = g.stations(field).iter().map(|s| s.start_s).fold(g.start_s, f64::min);
        let end = g.end_s(field);
        if !(start.is_finite() && end.is_finite()) {
            return Some(0..steps);
        }
        let first = ((start / dt).floor() - 1.0).max(0.0).min(steps as f64);
        let last = ((end / dt).ceil() + 1.0).max(0.0).min(steps as f64);
        Some(first as usize..(last as usize).max(first as usize))
    }
    /// Whether the excitation never ends (turbulence): such loops never settle, and only the
    /// divergence tests of the verdict apply.
    pub fn persistent(&self) -> bool {
        self.turbulence.is_some() || self.sensor_noise.is_some()
    }
    /// The reference at the end of the window (for overshoot and settling).
    pub fn final_reference(&self, nx: usize) -> DVector<f64> {
        let mut r = DVector::zeros(nx);
        self.x_ref_into(f64::INFINITY, &mut r);
        r
    }
    /// The preview block of a tick at step `k` ([`GustInput::preview_into`]); without a gust
    /// every channel is held at `held`. With turbulence on stations, each turbulence station's
    /// channel previews the gust's part (0 where the gust does not act) plus the field the
    /// probe has measured for it `(i + 1)·period_steps` steps ahead, i < its
    /// [`TurbulenceStation::lead_periods`], and beyond that lead 0 or, with `hold`, the last
    /// covered value.
    #[allow(clippy::too_many_arguments, reason = "the tick and what fills its preview")]
    pub fn preview_into(
        &self,
        stations: &[GustStation],
        turbulence: Option<(&[TurbulenceStation], &TurbulenceField)>,
        k: usize,
        period_steps: usize,
        dt: f64,
        hold: bool,
        held: &[f64],
        out: &mut [f64],
        memo: &mut PreviewMemo,
    ) {
        match &self.gust {
            Some(g) => g.preview_into(stations, k, period_steps, dt, hold, held, out, memo),
            None => out.iter_mut().zip(held.iter().cycle()).for_each(|(o, h)| *o = *h),
        }
        let Some((turb, field)) = turbulence else { return };
        let gust_on = |c: usize| self.gust.is_some() && stations.iter().any(|g| g.channel == c);
        for (i, block) in out.chunks_exact_mut(held.len().max(1)).enumerate() {
            for s in turb {
                let lead = s.lead_periods(period_steps);
                let t = if i < lead {
                    field.ahead(s, (i + 1) * period_steps)
                } else if hold {
                    field.ahead(s, lead * period_steps)
                } else {
                    None
                };
                let g = if gust_on(s.channel) { block[s.channel] } else { 0.0 };
                block[s.channel] = g + t.unwrap_or(0.0);
            }
        }
    }

    /// The entries of [`Scenario::preview_into`]'s block that the block `moved` solve ticks
    /// older, moved to the front by the caller, cannot supply ([`GustInput::preview_entries`]).
    /// For a scenario without turbulence (its field's preview is written whole).
    #[allow(clippy::too_many_arguments, reason = "the tick and what fills its preview")]
    pub fn preview_entries(
        &self,
        stations: &[GustStation],
        k: usize,
        period_steps: usize,
        dt: f64,
        hold: bool,
        held: &[f64],
        blocks: usize,
        moved: usize,
        memo: &mut PreviewMemo,
        mut put: impl FnMut(usize, usize, f64),
    ) {
        debug_assert!(self.turbulence.is_none());
        match &self.gust {
            Some(g) => g.preview_entries(
                stations,
                k,
                period_steps,
                dt,
                hold,
                held,
                blocks,
                moved,
                memo,
                put,
            ),
            None => {
                for i in 0..blocks {
                    for (c, &h) in held.iter().enumerate() {
                        put(i, c, h);
                    }
                }
            }
        }
    }

    /// Disturbance vector at time `t`: the gust at its `stations` (see
    /// [`GustInput::stations`]) plus the reference channels.
    pub fn w_into(
        &self,
        t: f64,
        stations: &[GustStation],
        x_ref: &DVector<f64>,
        wiring: &[(usize, usize)],
        out: &mut DVector<f64>,
    ) {
        out.fill(0.0);
        if let Some(g) = &self.gust {
            g.add_at(stations, t, out.as_mut_slice());
        }
        for &(state, channel) in wiring {
            out[channel] += x_ref[state];
        }
    }
}

/// One Monte Carlo sample: a variant under a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    /// Variant index.
    pub variant: usize,
    /// Scenario index.
    pub scenario: usize,
}

/// A controller of the plan: its name and its nominal design (what reports describe;
/// variants carry the design each is closed with).
#[derive(Debug, Clone)]
pub struct ControllerSet {
    /// Name.
    pub name: String,
    /// The design on the nominal internal model.
    pub nominal: Arc<Controller>,
}

/// Builds the samples of a plan on demand. Samples of one variant are contiguous.
pub trait SampleSource: Send + Sync {
    /// Number of samples.
    fn samples(&self) -> usize;
    /// The plant variant of sample `sample`.
    fn variant_of(&self, sample: usize) -> usize;
    /// Builds variant `index` (plant at the simulation step and its designs).
    fn variant(&self, index: usize) -> Result<Variant, SimError>;
    /// The scenario of sample `sample`.
    fn scenario(&self, sample: usize) -> Result<Arc<Scenario>, SimError>;
    /// Whether some sample's scenario has sensor noise.
    fn sensor_noise(&self) -> bool;
}

/// A source from explicit lists.
#[derive(Debug, Clone)]
pub struct FixedSource {
    /// Variants.
    pub variants: Vec<Variant>,
    /// Scenarios.
    pub scenarios: Vec<Arc<Scenario>>,
    /// (variant, scenario) per sample; samples of one variant contiguous.
    pub samples: Vec<Sample>,
}

impl SampleSource for FixedSource {
    fn samples(&self) -> usize {
        self.samples.len()
    }
    fn variant_of(&self, sample: usize) -> usize {
        self.samples[sample].variant
    }
    fn variant(&self, index: usize) -> Result<Variant, SimError> {
        Ok(self.variants[index].clone())
    }
    fn scenario(&self, sample: usize) -> Result<Arc<Scenario>, SimError> {
        Ok(self.scenarios[self.samples[sample].scenario].clone())
    }
    fn sensor_noise(&self) -> bool {
        self.scenarios.iter().any(|s| s.sensor_noise.is_some())
    }
}

/// Simulation knobs.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// Simulation step (s).
    pub dt_s: f64,
    /// Number of steps.
    pub steps: usize,
    /// Transport delay between limiter and plant, in whole steps.
    pub delay_steps: usize,
    /// The verdict rule's knobs.
    pub verdict: VerdictSettings,
    /// `limit_fraction:` counts an actuator within this fraction of its range (upper −
    /// lower; of its largest finite limit, at least 1, when one side is open) of a limit.
    pub limit_tolerance: f64,
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            dt_s: 0.01,
            steps: 1000,
            delay_steps: 0,
            verdict: VerdictSettings::default(),
            limit_tolerance: 1e-3,
        }
    }
}

/// Everything a backend simulates.
#[derive(Clone)]
pub struct Plan {
    /// Simulation settings.
    pub settings: SimSettings,
    /// Builds the samples.
    pub source: Arc<dyn SampleSource>,
    /// Controllers (each sample is run with every one).
    pub controllers: Vec<ControllerSet>,
    /// Signals of the plant.
    pub signals: SignalSet,
    /// Metrics computed per (sample, controller). Reduction metrics are filled in by the
    /// caller from the open-loop controller's outcomes; backends leave them NaN.
    pub metrics: Vec<MetricSpec>,
}

impl Plan {
    /// A plan over explicit lists of variants, scenarios and samples.
    pub fn fixed(
        settings: SimSettings,
        source: FixedSource,
        controllers: Vec<ControllerSet>,
        signals: SignalSet,
        metrics: Vec<MetricSpec>,
    ) -> Self {
        Plan { settings, source: Arc::new(source), controllers, signals, metrics }
    }
    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.source.samples()
    }
    /// Number of (sample, controller) runs.
    pub fn runs(&self) -> usize {
        self.samples() * self.controllers.len()
    }
    /// Total sample-steps.
    pub fn sample_steps(&self) -> u64 {
        self.runs() as u64 * self.settings.steps as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gust(channel: Option<usize>, airspeed: Option<f64>) -> GustInput {
        GustInput {
            channel,
            gust: OneMinusCosine { gradient_m: 20.0, amplitude_m_s: 5.0 },
            airspeed_m_s: airspeed,
            start_s: 1.0,
        }
    }

    #[test]
    fn a_gust_table_reads_what_evaluating_the_gust_gives_at_every_step_bit_for_bit() {
        // Stations 0, 9 and 40 m aft at 100 and 37.3 m/s, on 10 ms and 7 ms steps, gusts
        // starting before the run, on a step and between steps, with gradients of 9 and
        // 20 m: every step of a long run (the front, the tail, both margins, after the
        // table) reads the value the simulation evaluates. A non-positive airspeed or a
        // non-finite start holds nothing and evaluates.
        let stations = vec![(0, 0.0), (2, 9.0), (3, 40.0)];
        for (v, dt, start, h) in
            [(100.0, 0.01, 1.0, 20.0), (37.3, 0.007, -0.25, 9.0), (100.0, 0.01, 0.123_456, 9.0)]
        {
            let field = FrozenField { airspeed_m_s: Some(v), stations: stations.clone() };
            let mut g = gust(None, None);
            (g.start_s, g.gust.gradient_m) = (start, h);
            let st = g.stations(&field);
            let table = g.table(&st, dt);
            assert!(table.stations.iter().all(Option::is_some));
            let mut nonzero = 0;
            for (si, s) in st.iter().enumerate() {
                for m in 0..2000 {
                    let want = g.gust.at_time(m as f64 * dt, s.airspeed_m_s, s.start_s);
                    let got = g.at_step(&table, si, s, m, dt);
                    assert_eq!(got.to_bits(), want.to_bits(), "station {si} step {m}");
                    nonzero += usize::from(want != 0.0);
                }
            }
            assert!(nonzero > 3 * 10, "the gust is seen: {nonzero} nonzero steps");
        }
        let field = FrozenField { airspeed_m_s: Some(-50.0), stations: stations.clone() };
        let g = gust(None, None);
        let st = g.stations(&field);
        let table = g.table(&st, 0.01);
        assert!(table.stations.iter().all(Option::is_none));
        for (si, s) in st.iter().enumerate() {
            for m in 0..500 {
                let want = g.gust.at_time(m as f64 * 0.01, s.airspeed_m_s, s.start_s);
                assert_eq!(g.at_step(&table, si, s, m, 0.01).to_bits(), want.to_bits());
            }
        }
    }

    #[test]
    fn each_station_sees_the_frozen_gust_distance_over_airspeed_later() {
        let field = FrozenField { airspeed_m_s: Some(100.0), stations: vec![(0, 0.0), (2, 25.0)] };
        let g = gust(None, None);
        let st = g.stations(&field);
        assert_eq!(st.len(), 2);
        assert_eq!(st[1].channel, 2);
        assert!((st[1].start_s - 1.25).abs() < 1e-15 && (st[1].airspeed_m_s - 100.0).abs() < 1e-15);
        // The tail (2H = 40 m) leaves the last station 0.4 s after the front reaches it.
        assert!((g.end_s(&field) - 1.65).abs() < 1e-12);
        // At any time, station 2 carries the gust the reference point had 0.25 s before.
        let mut w = vec![0.0; 3];
        for k in 0..200 {
            let t = 1.0 + k as f64 * 0.004;
            w.fill(0.0);
            g.add_at(&st, t, &mut w);
            let earlier = g.gust.at_time(t - 0.25, 100.0, 1.0);
            assert!((w[2] - earlier).abs() < 1e-12, "t = {t}: {} vs {earlier}", w[2]);
            assert_eq!(w[1].to_bits(), 0.0f64.to_bits());
        }
        // A study's airspeed wins over the variant's; a named channel ignores the stations.
        let named = gust(Some(1), Some(50.0)).stations(&field);
        assert_eq!(
            named,
            vec![GustStation { channel: 1, airspeed_m_s: 50.0, start_s: 1.0, lead_s: 0.0 }]
        );
        // The gust window spans both stations.
        let sc = Scenario {
            name: "g".into(),
            x0: DVector::zeros(1),
            reference: vec![],
            gust: Some(g),
            turbulence: None,
            sensor_noise: None,
        };
        assert_eq!(sc.gust_steps(&field, 0.01, 1000), Some(99..166));
    }

    #[test]
    fn a_gust_preview_through_a_memo_is_the_direct_evaluation_bit_for_bit() {
        // Stations 0 m, 9 m and 40 m aft at 100 m/s, a 30 ms period (3 steps of 10 ms):
        // leads of 0, 3 and 13 periods against a 5-period preview (a lead inside, one beyond
        // it), channel 1 no station; ticks every period and every 3 periods (delay
        // compensation), with a jump back in time, with and without hold.
        let field = FrozenField {
            airspeed_m_s: Some(100.0),
            stations: vec![(0, 0.0), (2, 9.0), (3, 40.0)],
        };
        let g = gust(None, None);
        let st = g.stations(&field);
        let (p, dt, blocks, nw) = (3, 0.01, 5, 4);
        let leads: Vec<usize> = st.iter().map(|s| s.lead_periods(p as f64 * dt)).collect();
        assert_eq!(leads, vec![0, 3, 13]);
        let held = [7.0, 8.0, 9.0, 10.0];
        let at = |s: &GustStation, m: usize| 0.0 + g.gust.at_time(m as f64 * dt, 100.0, s.start_s);
        for hold in [false, true] {
            for moves in [1, 3] {
                let mut memo = PreviewMemo::default();
                let ticks = (0..150).step_by(moves * p).chain([30, 33, 300]);
                for k in ticks {
                    let mut out = vec![f64::NAN; blocks * nw];
                    g.preview_into(&st, k, p, dt, hold, &held, &mut out, &mut memo);
                    for i in 0..blocks {
                        assert_eq!(out[i * nw + 1].to_bits(), 8.0f64.to_bits());
                        for (s, &lead) in st.iter().zip(&leads) {
                            let want = if i < lead {
                                at(s, k + (i + 1) * p)
                            } else if hold {
                                at(s, k + lead * p)
                            } else {
                                0.0
                            };
                            let got = out[i * nw + s.channel];
                            assert_eq!(got.to_bits(), want.to_bits(), "k {k} i {i} hold {hold}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_preview_block_moved_on_and_completed_is_the_direct_evaluation_bit_for_bit() {
        // As the batched kernels keep it: the last tick's block moved `moves` blocks to the
        // front (with hold the vacated blocks poisoned with NaN), then `preview_entries` puts
        // what the move cannot supply. Leads 0, 3 and 13 periods against 5 blocks, channel 1
        // without a station and held at a value that changes every tick, with and without
        // hold, the window moving 1, 2, 3 or 7 (more than the block) periods per solve.
        let field = FrozenField {
            airspeed_m_s: Some(100.0),
            stations: vec![(0, 0.0), (2, 9.0), (3, 40.0)],
        };
        let g = gust(None, None);
        let sc = Scenario {
            name: "g".into(),
            x0: DVector::zeros(1),
            reference: vec![],
            gust: Some(g.clone()),
            turbulence: None,
            sensor_noise: None,
        };
        let st = g.stations(&field);
        let (p, dt, blocks, nw) = (3, 0.01, 5, 4);
        // The memo reading the sample's gust table gives the same blocks.
        let table = Arc::new(g.table(&st, dt));
        for (hold, tabled) in [(false, false), (true, false), (false, true), (true, true)] {
            for moves in [1, 2, 3, 7] {
                let mut memo = PreviewMemo::reading(tabled.then(|| table.clone()));
                let mut direct_memo = PreviewMemo::default();
                let mut block = vec![f64::NAN; blocks * nw];
                for (n, k) in (0..240).step_by(moves * p).enumerate() {
                    let held = [7.0, n as f64, 9.0, 10.0];
                    let moved = if n == 0 { blocks } else { moves };
                    if moved < blocks {
                        block.copy_within(moved * nw.., 0);
                        // Without hold the vacated blocks as the move leaves them (their
                        // zeros beyond the leads stay); with hold every entry there is put.
                        if hold {
                            block[(blocks - moved) * nw..].fill(f64::NAN);
                        }
                    }
                    let put = |i: usize, c: usize, v: f64| block[i * nw + c] = v;
                    sc.preview_entries(&st, k, p, dt, hold, &held, blocks, moved, &mut memo, put);
                    let mut want = vec![f64::NAN; blocks * nw];
                    sc.preview_into(&st, None, k, p, dt, hold, &held, &mut want, &mut direct_memo);
                    for (i, (a, b)) in block.iter().zip(&want).enumerate() {
                        assert_eq!(a.to_bits(), b.to_bits(), "k {k} entry {i} hold {hold}");
                    }
                }
            }
        }
    }

    fn turbulence(channel: Option<usize>) -> TurbulenceInput {
        TurbulenceInput {
            channel,
            filter: DrydenVertical::new(2.0, 300.0, 100.0, 0.01).expect("filter"),
            airspeed_m_s: 100.0,
            quiet_start: false,
            seed: 7,
            stream: 3,
        }
    }

    #[test]
    fn turbulence_stations_see_the_probes_field_their_delay_later() {
        // Stations 0, 25.3 m and 40 m aft at 100 m/s and 10 ms: 0, 25 (rounded) and 40 steps.
        let field =
            FrozenField { airspeed_m_s: None, stations: vec![(0, 0.0), (1, 25.3), (2, 40.0)] };
        let tb = turbulence(None);
        let st = tb.stations(&field, 0.01);
        let delays: Vec<usize> = st.iter().map(|s| s.delay_steps).collect();
        assert_eq!(delays, vec![0, 25, 40]);
        assert_eq!(TurbulenceField::depth(&st), 40);
        // The probe's own sequence: the filter from its stationary start, η[m] at index m.
        let mut state = tb.filter.stationary_state(tb.eta(0));
        let mut probe = vec![tb.filter.c[0] * state[0] + tb.filter.c[1] * state[1]];
        for m in 1..300 {
            probe.push(tb.filter.step(&mut state, tb.eta(m)));
        }
        let mut f = TurbulenceField::new(&tb, &st);
        let mut w = [0.0; 3];
        for k in 0..250 {
            if k > 0 {
                f.advance(&tb);
            }
            assert_eq!(f.index(), k + 40);
            w.fill(0.0);
            f.add_to(&st, &mut w);
            // Station d steps aft sees index k + 40 − d, bit for bit.
            for (c, d) in [(0, 0), (1, 25), (2, 40)] {
                assert_eq!(w[c].to_bits(), (0.0 + probe[k + 40 - d]).to_bits(), "k {k} ch {c}");
            }
            // What the probe has measured for a station, `ahead` steps from now, is what the
            // station will see then; beyond its delay it is not known.
            for ahead in [0, 7, 25] {
                assert_eq!(f.ahead(&st[1], ahead), Some(probe[k + 40 - 25 + ahead]));
            }
            assert_eq!(f.ahead(&st[1], 26), None);
        }
        // On one named channel the field is the filter's own output from step 0.
        let tb = turbulence(Some(1));
        let st = tb.stations(&field, 0.01);
        assert_eq!(st, vec![TurbulenceStation { channel: 1, delay_steps: 0 }]);
        let mut f = TurbulenceField::new(&tb, &st);
        for (k, p) in probe.iter().enumerate().take(100) {
            if k > 0 {
                f.advance(&tb);
            }
            assert_eq!(f.behind(0).to_bits(), p.to_bits());
        }
        // A quiet start: index 0 is zero and index m follows the filter from rest.
        let tb = TurbulenceInput { quiet_start: true, ..turbulence(None) };
        let mut state = [0.0; 2];
        let quiet: Vec<f64> = (0..=40)
            .map(|m| if m == 0 { 0.0 } else { tb.filter.step(&mut state, tb.eta(m)) })
            .collect();
        let f = TurbulenceField::new(&tb, &tb.stations(&field, 0.01));
        for d in 0..=40 {
            assert_eq!(f.behind(d).to_bits(), quiet[40 - d].to_bits());
        }
    }

    #[test]
    fn turbulence_preview_is_what_each_station_will_see_within_the_lead() {
        // Station 1 is 25 steps aft: with a 4-step period the probe covers 6 periods of it.
        let field = FrozenField { airspeed_m_s: None, stations: vec![(0, 0.0), (1, 25.0)] };
        let tb = turbulence(None);
        let st = tb.stations(&field, 0.01);
        assert_eq!(st[1].lead_periods(4), 6);
        let sc = Scenario {
            name: "t".into(),
            x0: DVector::zeros(1),
            reference: vec![],
            gust: None,
            turbulence: Some(tb.clone()),
            sensor_noise: None,
        };
        let (periods, p) = (8, 4);
        // What each station sees at every step, from a field run ahead.
        let mut f = TurbulenceField::new(&tb, &st);
        let mut seen = Vec::new();
        for k in 0..200 {
            if k > 0 {
                f.advance(&tb);
            }
            let mut w = [0.0; 3];
            f.add_to(&st, &mut w);
            seen.push(w);
        }
        let mut f = TurbulenceField::new(&tb, &st);
        let held = [9.0, 9.0, 9.0];
        for k in 0..100 {
            if k > 0 {
                f.advance(&tb);
            }
            for hold in [false, true] {
                let mut out = vec![f64::NAN; periods * 3];
                let memo = &mut PreviewMemo::default();
                sc.preview_into(&[], Some((&st, &f)), k, p, 0.01, hold, &held, &mut out, memo);
                for i in 0..periods {
                    // Channel 2 is no station: held.
                    assert_eq!(out[i * 3 + 2].to_bits(), 9.0f64.to_bits());
                    // The probe itself has no lead: 0, or with hold its current value.
                    let probe = if hold { seen[k][0] } else { 0.0 };
                    assert_eq!(out[i * 3].to_bits(), probe.to_bits(), "k {k} i {i}");
                    let want = if i < 6 {
                        seen[k + (i + 1) * p][1]
                    } else if hold {
                        seen[k + 6 * p][1]
                    } else {
                        0.0
                    };
                    assert_eq!(out[i * 3 + 1].to_bits(), want.to_bits(), "k {k} i {i} hold {hold}");
                }
            }
        }
    }
}
