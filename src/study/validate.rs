//! Validation: the raw [`StudyFile`] becomes a checked [`Study`] (model resolved, names
//! resolved to indices, ranges checked), or an error naming the key and its line.

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::DMatrix;

use super::file::{
    CheckSection, ControllerSection, PreviewKey, StudyFile, UncertaintySection, VerdictSection,
};
use super::{Seg, StudyError, locate, path_string};
use crate::control::{
    AfterHorizon, ControllerSpec, EstimatorSpec, KalmanSettings, LawSpec, LqrTime, MpcSettings,
    Terminal,
};
use crate::model::file::FileModel;
use crate::model::gust::DrydenVertical;
use crate::model::{self, ModelFamily, Plant};
use crate::sampling::{Design, Distribution};
use crate::sim::{MetricKind, MetricSpec, SampleStatus, SignalSet, SimSettings, VerdictSettings};

/// Which model an uncertain parameter perturbs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActsOn {
    /// The true plant only; controllers keep the nominal internal model.
    Plant,
    /// Plant and internal model (controllers are redesigned per sample).
    Both,
}

/// What an uncertain parameter sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UncertainTarget {
    /// A model parameter (index into the model family's parameters).
    Param(usize),
    /// The gust gradient H (m) of every gust scenario.
    GustGradient,
}

/// One uncertain parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Uncertain {
    /// Name as in the study.
    pub name: String,
    /// What it sets.
    pub target: UncertainTarget,
    /// Its distribution (of the factor when `relative`).
    pub distribution: Distribution,
    /// Grid points for `distribution = "grid"` (full factorial with the other grids).
    pub grid: Option<Vec<f64>>,
    /// Whether values multiply the nominal value.
    pub relative: bool,
    /// Which models it perturbs.
    pub acts_on: ActsOn,
}

/// A gust of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct GustSpec {
    /// Disturbance channel index; `None`: the plant's gust stations.
    pub channel: Option<usize>,
    /// Gradient H (m).
    pub gradient_m: f64,
    /// U_ds (TAS); None = CS-25 design value at `altitude_m`.
    pub amplitude_m_s: Option<f64>,
    /// Altitude for the design amplitude (m).
    pub altitude_m: f64,
    /// True airspeed (m/s); `None`: each variant's own.
    pub airspeed_m_s: Option<f64>,
    /// Start time (s).
    pub start_s: f64,
}

/// A scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioSpec {
    /// Name.
    pub name: String,
    /// Reference steps (time, state, value), sorted by time.
    pub steps: Vec<(f64, usize, f64)>,
    /// Initial state offsets.
    pub initial: Vec<(usize, f64)>,
    /// Gust.
    pub gust: Option<GustSpec>,
    /// Dryden turbulence.
    pub turbulence: Option<TurbulenceSpec>,
    /// Sensor-noise standard deviation per plant output (empty: none).
    pub sensor_noise: Vec<f64>,
    /// Used by the Monte Carlo (otherwise nominal run only).
    pub monte_carlo: bool,
}

/// A scenario's Dryden turbulence, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurbulenceSpec {
    /// The filter at the simulation step.
    pub filter: DrydenVertical,
    /// The channel it acts on (`None`: every gust station of the plant).
    pub channel: Option<usize>,
    /// The airspeed the field is penetrated at (m/s).
    pub airspeed_m_s: f64,
    /// The filter starts from rest instead of its stationary distribution.
    pub quiet_start: bool,
}

/// A statistic a check reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    /// The nominal run of a scenario.
    Nominal(usize),
    /// Monte Carlo mean.
    Mean,
    /// Monte Carlo min.
    Min,
    /// Monte Carlo max.
    Max,
    /// Quantiles.
    P05,
    /// Median.
    P50,
    /// 95th percentile.
    P95,
    /// 99th percentile.
    P99,
}

impl Statistic {
    /// Name as in study files.
    pub fn label(&self) -> String {
        match self {
            Statistic::Nominal(_) => "nominal".into(),
            Statistic::Mean => "mean".into(),
            Statistic::Min => "min".into(),
            Statistic::Max => "max".into(),
            Statistic::P05 => "p05".into(),
            Statistic::P50 => "p50".into(),
            Statistic::P95 => "p95".into(),
            Statistic::P99 => "p99".into(),
        }
    }
}

/// Comparison of a check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckOp {
    /// <
    Lt,
    /// <=
    Le,
    /// >
    Gt,
    /// >=
    Ge,
    /// |measured − 1| > value: a ratio that differs from one (asymmetry claims).
    Differs,
    /// |measured − 1| ≤ value: a ratio close to one.
    Within,
}

impl CheckOp {
    /// Whether `a op b`.
    pub fn holds(&self, a: f64, b: f64) -> bool {
        match self {
            CheckOp::Lt => a < b,
            CheckOp::Le => a <= b,
            CheckOp::Gt => a > b,
            CheckOp::Ge => a >= b,
            CheckOp::Differs => (a - 1.0).abs() > b,
            CheckOp::Within => (a - 1.0).abs() <= b,
        }
    }
    /// Symbol.
    pub fn symbol(&self) -> &'static str {
        match self {
            CheckOp::Lt => "<",
            CheckOp::Le => "≤",
            CheckOp::Gt => ">",
            CheckOp::Ge => "≥",
            CheckOp::Differs => "differs (from 1) by >",
            CheckOp::Within => "within (of 1)",
        }
    }
}

/// What a check reads: a statistic of one controller's metric (or its failure probability).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantity {
    /// Controller index.
    pub controller: usize,
    /// Metric index, or None for the failure probability `p_fail`.
    pub metric: Option<usize>,
    /// Statistic.
    pub statistic: Statistic,
}

/// One row of a seed's table: its values of some metrics for one controller's nominal run.
#[derive(Debug, Clone, PartialEq)]
pub struct Published {
    /// The table it belongs to.
    pub table: String,
    /// Controller name (a study controller, or `open_loop`).
    pub controller: String,
    /// The row's label in the seed.
    pub label: String,
    /// Nominal scenario index.
    pub scenario: usize,
    /// (metric index in `Study::metrics`, the seed's value), in metric order.
    pub values: Vec<(usize, f64)>,
    /// (index in `Study::uncertain`, value): compare with the Monte Carlo sample there;
    /// empty: with the nominal run.
    pub parameters: Vec<(usize, f64)>,
}

/// A claim or criterion: `quantity [/ denominator] op value`.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    /// Wording.
    pub text: String,
    /// The quantity.
    pub quantity: Quantity,
    /// Compare the ratio to this quantity (another controller, metric or scenario).
    pub denominator: Option<Quantity>,
    /// Comparison.
    pub op: CheckOp,
    /// Threshold, in `unit`.
    pub value: f64,
    /// Unit of the measured quantity and of `value`: the metric's ([`MetricSpec::unit`]),
    /// `1` for p_fail and for a ratio; `""` when the model gives none.
    pub unit: String,
    /// The threshold as the study stated it, when in another unit (`value = 14, unit =
    /// "deg"` gives `Some((14.0, "deg"))` and `value` = 14 π/180).
    pub stated: Option<(f64, String)>,
}

/// A checked study.
#[derive(Clone)]
pub struct Study {
    /// Study file path (messages).
    pub file: String,
    /// Name.
    pub name: String,
    /// Description.
    pub description: String,
    /// The seed paper.
    pub reference: Option<String>,
    /// Seed.
    pub seed: u64,
    /// Monte Carlo samples (per grid cell when grids are given).
    pub samples: usize,
    /// Sampling design.
    pub design: Design,
    /// Model family.
    pub model: Arc<dyn ModelFamily>,
    /// Nominal parameter vector (with overrides).
    pub nominal: Vec<f64>,
    /// Internal-model parameter vector.
    pub internal: Vec<f64>,
    /// Per controller (by name): the parameters (index, value) its internal model sets over
    /// `internal` — a law designed at another flight point than the others. Absent for most.
    pub design_overrides: BTreeMap<String, Vec<(usize, f64)>>,
    /// Per constrained MPC controller (by name) with an `explicit` table: how its QP is
    /// evaluated. Absent: online.
    pub explicit: BTreeMap<String, crate::control::explicit::ExplicitSettings>,
    /// Nominal plant (with the study's limit and unit overrides).
    pub nominal_plant: Plant,
    /// Actuator limit overrides: (actuator, position limits, rate limit).
    pub limit_overrides: Vec<LimitOverride>,
    /// Uncertain parameters.
    pub uncertain: Vec<Uncertain>,
    /// Scenarios.
    pub scenarios: Vec<ScenarioSpec>,
    /// Controllers.
    pub controllers: Vec<ControllerSpec>,
    /// Signals.
    pub signals: SignalSet,
    /// Metrics.
    pub metrics: Vec<MetricSpec>,
    /// Signals drawn in time-history figures.
    pub plot: Vec<usize>,
    /// Time-history figures end here (s).
    pub plot_until_s: f64,
    /// Limits per signal (exceedance metrics, figure lines).
    pub limits: BTreeMap<String, (f64, f64)>,
    /// Simulation settings.
    pub sim: SimSettings,
    /// Seed claims.
    pub claims: Vec<Check>,
    /// A seed's published values, beside squall's (`[[published]]`).
    pub published: Vec<Published>,
    /// Pass/fail criteria.
    pub criteria: Vec<Check>,
    /// Statuses counted as failures in p_fail.
    pub failures: Vec<SampleStatus>,
    /// Whether the study chose its failure set (`[verdict] failures`); reports say so.
    pub failures_custom: bool,
    /// Worst-case figures show the whole window instead of ending at `plot_until_s`.
    pub worst_whole_window: bool,
    /// The stability envelope asked for, if any.
    pub envelope: Option<EnvelopeSpec>,
}

/// One axis of an envelope grid: a model parameter and its grid.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvelopeAxis {
    /// Parameter index in the model family.
    pub param: usize,
    /// Parameter name.
    pub name: String,
    /// Grid values, ascending.
    pub values: Vec<f64>,
}

/// `[envelope]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvelopeSpec {
    /// One or two axes.
    pub axes: Vec<EnvelopeAxis>,
    /// Boundary search: (parameter index, name, lo, hi, tolerance).
    pub boundary: Option<(usize, String, f64, f64, f64)>,
}

/// A study's override of one actuator's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitOverride {
    /// Actuator index.
    pub actuator: usize,
    /// New position limits (lower, upper).
    pub position: Option<(f64, f64)>,
    /// New rate limit (units per second).
    pub rate: Option<f64>,
}

/// Applies the study's actuator limit overrides to a built plant.
fn apply_limits(plant: &mut Plant, overrides: &[LimitOverride]) {
    for &LimitOverride { actuator: j, position: pos, rate } in overrides {
        if let Some((lo, hi)) = pos {
            plant.actuation.lower[j] = lo;
            plant.actuation.upper[j] = hi;
        }
        if let Some(r) = rate {
            plant.actuation.rate_limit_per_s[j] = r;
        }
    }
}

/// Cells of the full factorial over the grid parameters of `uncertain` (1 without grids).
fn grid_cells(uncertain: &[Uncertain]) -> usize {
    uncertain.iter().filter_map(|u| u.grid.as_ref().map(Vec::len)).product()
}

impl Study {
    /// Cells of the full factorial over the study's grid parameters (1 without grids): each
    /// random draw runs in every one.
    pub fn grid_cells(&self) -> usize {
        grid_cells(&self.uncertain)
    }

    /// Monte Carlo scenarios: each parameter sample runs in every one.
    pub fn monte_carlo_scenarios(&self) -> usize {
        self.scenarios.iter().filter(|s| s.monte_carlo).count()
    }

    /// Runs of one random draw (every grid cell × every Monte Carlo scenario), consecutive in
    /// sample order: the draws, not the runs, are the independent trials.
    pub fn runs_per_draw(&self) -> usize {
        self.grid_cells() * self.monte_carlo_scenarios()
    }

    /// "mach = 0.5, …": a controller's internal-model parameters, for reports.
    pub fn override_text(&self, over: &[(usize, f64)]) -> String {
        let params = self.model.parameters();
        over.iter()
            .map(|&(i, v)| format!("{} = {v}", params[i].name))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Builds the plant at `params` with the study's actuator limit overrides: the one way
    /// every stage (design, variants, nominal runs) obtains a plant.
    pub fn plant(&self, params: &[f64]) -> Result<Plant, crate::model::ModelError> {
        let mut p = self.model.build(params)?;
        apply_limits(&mut p, &self.limit_overrides);
        // Units do not depend on the parameters: the nominal plant's carry the overrides.
        p.units = self.nominal_plant.units.clone();
        Ok(p)
    }
}

struct Ctx<'a> {
    file: &'a str,
    src: &'a str,
}

impl Ctx<'_> {
    fn err(&self, path: &[Seg], message: impl Into<String>) -> crate::Error {
        StudyError::Invalid {
            file: self.file.into(),
            key: path_string(path),
            line: locate(self.src, path),
            message: message.into(),
        }
        .into()
    }
}

fn k(s: &str) -> Seg {
    Seg::Key(s.into())
}

fn positive(ctx: &Ctx, path: &[Seg], v: f64) -> Result<f64, crate::Error> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(ctx.err(path, format!("must be a positive number, got {v}")))
    }
}

/// Validates a parsed study file.
pub fn validate(
    file: &str,
    src: &str,
    raw: &StudyFile,
    read: super::ReadFile<'_>,
) -> Result<Study, crate::Error> {
    let ctx = Ctx { file, src };
    let st = &raw.study;
    if st.name.is_empty()
        || !st.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(ctx.err(&[k("study"), k("name")], "must be non-empty and use only letters, digits, '_' and '-' (it names the output folder)"));
    }
    let dt_s = positive(&ctx, &[k("study"), k("dt_s")], st.dt_s)?;
    let duration_s = positive(&ctx, &[k("study"), k("duration_s")], st.duration_s)?;
    let steps_f = (duration_s / dt_s).round();
    if steps_f > 5e7 {
        return Err(ctx.err(
            &[k("study"), k("duration_s")],
            format!("{steps_f} steps is more than 5e7; raise dt_s"),
        ));
    }
    let steps = (steps_f as usize).max(1);
    let samples = match st.samples {
        None => 100,
        Some(n) if (1..=100_000_000).contains(&n) => n as usize,
        Some(n) => {
            return Err(
                ctx.err(&[k("study"), k("samples")], format!("must be between 1 and 1e8, got {n}"))
            );
        }
    };
    let design = match st.design.as_deref() {
        None | Some("latin_hypercube") => Design::LatinHypercube,
        Some("random") => Design::Random,
        Some("sobol") => Design::Sobol,
        Some(other) => {
            return Err(ctx.err(
                &[k("study"), k("design")],
                format!("unknown design `{other}`; use random, latin_hypercube or sobol"),
            ));
        }
    };

    // Model.
    let model: Arc<dyn ModelFamily> = match (&raw.plant.model, &raw.plant.file) {
        (Some(name), None) => Arc::from(
            model::builtin(name).map_err(|e| ctx.err(&[k("plant"), k("model")], e.to_string()))?,
        ),
        (None, Some(f)) => {
            let bytes = read(f).map_err(|e| ctx.err(&[k("plant"), k("file")], e))?;
            let label = f.clone();
            let parsed = if f.ends_with(".npz") {
                FileModel::from_npz(&label, &bytes)
            } else {
                FileModel::from_json(&label, &String::from_utf8_lossy(&bytes))
            };
            Arc::new(parsed.map_err(|e| ctx.err(&[k("plant"), k("file")], e.to_string()))?)
        }
        _ => {
            return Err(ctx.err(
                &[k("plant")],
                "give exactly one of `model` (built-in) or `file` (model file)",
            ));
        }
    };
    let param_names =
        || model.parameters().iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(", ");
    // A model parameter named at `path`, or an error listing the model's parameters.
    let param_index = |path: &[Seg], name: &str| {
        model.parameter_index(name).ok_or_else(|| {
            ctx.err(
                path,
                format!(
                    "model `{}` has no parameter `{name}`; it has: {}",
                    model.name(),
                    param_names()
                ),
            )
        })
    };
    let mut nominal = model.nominal();
    for (name, v) in &raw.plant.parameters {
        let i = param_index(&[k("plant"), k("parameters"), k(name)], name)?;
        if !v.is_finite() {
            return Err(ctx.err(&[k("plant"), k("parameters"), k(name)], "must be finite"));
        }
        nominal[i] = *v;
    }
    let mut internal = nominal.clone();
    for (name, v) in &raw.plant.internal {
        let i = param_index(&[k("plant"), k("internal"), k(name)], name)?;
        internal[i] = *v;
    }
    let mut nominal_plant =
        model.build(&nominal).map_err(|e| ctx.err(&[k("plant")], e.to_string()))?;
    model.build(&internal).map_err(|e| ctx.err(&[k("plant"), k("internal")], e.to_string()))?;
    let mut limit_overrides: Vec<LimitOverride> = Vec::new();
    let act_names = nominal_plant.actuation.names.clone();
    let actuator = |key: &str, n: &str| {
        act_names.iter().position(|a| a == n).ok_or_else(|| {
            ctx.err(
                &[k("plant"), k(key), k(n)],
                format!("`{n}` is not an actuator; actuators are: {}", act_names.join(", ")),
            )
        })
    };
    for (n, [lo, hi]) in &raw.plant.input_limits {
        let j = actuator("input_limits", n)?;
        if !(lo < hi) {
            return Err(
                ctx.err(&[k("plant"), k("input_limits"), k(n)], "lower limit must be below upper")
            );
        }
        limit_overrides.push(LimitOverride { actuator: j, position: Some((*lo, *hi)), rate: None });
    }
    for (n, rate) in &raw.plant.rate_limits {
        let j = actuator("rate_limits", n)?;
        positive(&ctx, &[k("plant"), k("rate_limits"), k(n)], *rate)?;
        limit_overrides.push(LimitOverride { actuator: j, position: None, rate: Some(*rate) });
    }
    apply_limits(&mut nominal_plant, &limit_overrides);
    set_study_units(&ctx, &raw.plant.units, &mut nominal_plant)?;
    let m = &nominal_plant.model;
    let (nx, nu) = (m.nx(), m.nu());

    // Simulation.
    let mut sim = SimSettings { dt_s, steps, ..SimSettings::default() };
    if let Some(d) = raw.simulation.as_ref().and_then(|s| s.delay_steps) {
        if !(0..=10_000).contains(&d) {
            return Err(ctx.err(
                &[k("simulation"), k("delay_steps")],
                format!("must be between 0 and 10000, got {d}"),
            ));
        }
        sim.delay_steps = d as usize;
    }
    let failures = match &raw.verdict {
        Some(v) => validate_verdict(&ctx, v, &mut sim.verdict)?,
        None => None,
    };

    // Uncertainty.
    let mut uncertain = Vec::new();
    for (name, u) in &raw.uncertainty {
        uncertain.push(validate_uncertain(&ctx, name, u, model.as_ref(), &nominal)?);
    }
    let grid_cells = grid_cells(&uncertain);
    if samples.saturating_mul(grid_cells) > 100_000_000 {
        return Err(ctx.err(&[k("study"), k("samples")], "samples × grid cells exceeds 1e8"));
    }
    let random_dims = uncertain.iter().filter(|u| u.grid.is_none()).count();
    design.check(random_dims, samples).map_err(|e| ctx.err(&[k("study"), k("design")], e))?;

    // Scenarios.
    if raw.scenario.is_empty() {
        return Err(ctx.err(&[k("scenario")], "at least one [[scenario]] is needed"));
    }
    let mut scenarios = Vec::new();
    for (si, s) in raw.scenario.iter().enumerate() {
        let base = [k("scenario"), Seg::Index(si)];
        let at = |rest: &[Seg]| [&base[..], rest].concat();
        if scenarios.iter().any(|x: &ScenarioSpec| x.name == s.name) {
            return Err(ctx.err(&at(&[k("name")]), format!("duplicate scenario name `{}`", s.name)));
        }
        let state = |key: &[Seg], n: &str| {
            m.state_index(n).ok_or_else(|| {
                ctx.err(key, format!("`{n}` is not a state; states are: {}", m.states.join(", ")))
            })
        };
        // The channel a gust or turbulence (`what`, at `key`) names, or `None` for every gust
        // station of the model (an error when it has none).
        let field_channel = |key: &[Seg], name: &Option<String>, what: &str| {
            match name {
                Some(name) => m.disturbances.iter().position(|d| d == name).map(Some).ok_or_else(|| {
                    ctx.err(
                        &[key, &[k("channel")]].concat(),
                        format!(
                            "`{name}` is not a disturbance input; the model has: {}",
                            m.disturbances.join(", ")
                        ),
                    )
                }),
                None if nominal_plant.gust_stations.is_empty() => Err(ctx.err(
                    key,
                    format!(
                        "the model has no gust stations: name the disturbance channel the {what} acts on (`channel = \"…\"`, one of: {})",
                        m.disturbances.join(", ")
                    ),
                )),
                None => Ok(None),
            }
        };
        let t0 = s.reference_time_s.unwrap_or(0.0);
        if !(t0 >= 0.0 && t0.is_finite()) {
            return Err(ctx.err(&at(&[k("reference_time_s")]), "must be ≥ 0"));
        }
        let mut steps_v = Vec::new();
        for (n, v) in &s.reference {
            steps_v.push((t0, state(&at(&[k("reference"), k(n)]), n)?, *v));
        }
        for (j, st) in s.step.iter().enumerate() {
            let p = at(&[k("step"), Seg::Index(j)]);
            if !(st.time_s >= 0.0 && st.time_s.is_finite()) {
                return Err(ctx.err(&[&p[..], &[k("time_s")]].concat(), "must be ≥ 0"));
            }
            steps_v.push((
                st.time_s,
                state(&[&p[..], &[k("state")]].concat(), &st.state)?,
                st.value,
            ));
        }
        steps_v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut initial = Vec::new();
        for (n, v) in &s.initial {
            initial.push((state(&at(&[k("initial"), k(n)]), n)?, *v));
        }
        let gust = match &s.gust {
            None => None,
            Some(g) => {
                let gp = at(&[k("gust")]);
                let channel = field_channel(&gp, &g.channel, "gust")?;
                if g.airspeed_m_s.is_none() && nominal_plant.airspeed_m_s.is_none() {
                    return Err(ctx.err(
                        &gp,
                        "the model has no airspeed: give the gust's `airspeed_m_s` (true airspeed, m/s)",
                    ));
                }
                if !(9.0..=107.0).contains(&g.gradient_m) {
                    return Err(ctx.err(
                        &[&gp[..], &[k("gradient_m")]].concat(),
                        format!("CS-25 gust gradients are 9–107 m, got {}", g.gradient_m),
                    ));
                }
                if let Some(v) = g.airspeed_m_s {
                    positive(&ctx, &[&gp[..], &[k("airspeed_m_s")]].concat(), v)?;
                }
                Some(GustSpec {
                    channel,
                    gradient_m: g.gradient_m,
                    amplitude_m_s: g.amplitude_m_s,
                    altitude_m: g.altitude_m.unwrap_or(0.0),
                    airspeed_m_s: g.airspeed_m_s,
                    start_s: g.start_s.unwrap_or(0.0),
                })
            }
        };
        let turbulence = match &s.turbulence {
            None => None,
            Some(t) => {
                let tp = at(&[k("turbulence")]);
                let channel = field_channel(&tp, &t.channel, "turbulence")?;
                let airspeed = match t.airspeed_m_s.or(nominal_plant.airspeed_m_s) {
                    Some(v) => v,
                    None => {
                        return Err(ctx.err(
                            &tp,
                            "the model has no airspeed: give the turbulence's `airspeed_m_s` (true airspeed, m/s)",
                        ));
                    }
                };
                let length = t.length_m.unwrap_or(533.4);
                let filter = DrydenVertical::new(t.sigma_m_s, length, airspeed, dt_s)
                    .map_err(|e| ctx.err(&tp, e))?;
                let quiet = match t.start.as_deref() {
                    None | Some("stationary") => false,
                    Some("quiet") => true,
                    Some(other) => {
                        return Err(ctx.err(
                            &[&tp[..], &[k("start")]].concat(),
                            format!("`{other}`: the turbulence starts \"stationary\" or \"quiet\""),
                        ));
                    }
                };
                Some(TurbulenceSpec { filter, channel, airspeed_m_s: airspeed, quiet_start: quiet })
            }
        };
        // The verdict judges the last two segments of the window: the excitation must be
        // over before they start (with the longest gust a sampled gradient can give).
        let judged_from = duration_s * (1.0 - 2.0 * sim.verdict.settle_window);
        let last_step = steps_v.last().map_or(0.0, |st| st.0);
        if last_step >= judged_from {
            return Err(ctx.err(
                &at(&[k("step")]),
                format!(
                    "the last reference step at {last_step} s falls in the judged end of the window (from {judged_from} s = duration_s × (1 − 2 × settle_window)); lengthen duration_s or shorten [verdict] settle_window"
                ),
            ));
        }
        if let Some(g) = &gust {
            let longest = uncertain
                .iter()
                .find(|u| u.target == UncertainTarget::GustGradient)
                .map_or(g.gradient_m, |u| match &u.grid {
                    Some(gr) => gr.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    None => u.distribution.bounds().1 * if u.relative { g.gradient_m } else { 1.0 },
                });
            // On the nominal plant: its airspeed and its farthest station.
            let v = g.airspeed_m_s.or(nominal_plant.airspeed_m_s).unwrap_or(f64::NAN);
            let farthest = match g.channel {
                Some(_) => 0.0,
                None => nominal_plant.gust_stations.iter().map(|s| s.1).fold(0.0, f64::max),
            };
            let end = g.start_s + (farthest + 2.0 * longest) / v;
            if !(end < judged_from) {
                return Err(ctx.err(
                    &at(&[k("gust")]),
                    format!(
                        "the gust (H up to {longest} m) has passed only at {end} s, inside the judged end of the window (from {judged_from} s); lengthen duration_s, start the gust earlier or shorten [verdict] settle_window"
                    ),
                ));
            }
        }
        let mut sensor_noise = Vec::new();
        if !s.sensor_noise.is_empty() {
            sensor_noise = vec![0.0; m.outputs.len()];
            for (name, &std) in &s.sensor_noise {
                let key = at(&[k("sensor_noise"), k(name)]);
                let i = m.outputs.iter().position(|o| o == name).ok_or_else(|| {
                    ctx.err(
                        &key,
                        format!("`{name}` is not an output; outputs are: {}", m.outputs.join(", ")),
                    )
                })?;
                if !(std.is_finite() && std >= 0.0) {
                    return Err(ctx.err(&key, "a standard deviation: finite and ≥ 0"));
                }
                sensor_noise[i] = std;
            }
        }
        scenarios.push(ScenarioSpec {
            turbulence,
            sensor_noise,
            name: s.name.clone(),
            steps: steps_v,
            initial,
            gust,
            monte_carlo: s.monte_carlo.unwrap_or(true),
        });
    }
    if !scenarios.iter().any(|s| s.monte_carlo) {
        return Err(ctx.err(
            &[k("scenario")],
            "every scenario has monte_carlo = false; the Monte Carlo needs at least one",
        ));
    }

    // Controllers.
    if raw.controller.is_empty() {
        return Err(ctx.err(&[k("controller")], "at least one [[controller]] is needed"));
    }
    let mut controllers: Vec<ControllerSpec> = Vec::new();
    let mut design_overrides: BTreeMap<String, Vec<(usize, f64)>> = BTreeMap::new();
    let mut explicit = BTreeMap::new();
    for (ci, c) in raw.controller.iter().enumerate() {
        let spec =
            validate_controller(&ctx, ci, c, nx, nu, dt_s, m.dt_s.is_none(), &nominal_plant)?;
        if !c.internal.is_empty() {
            let at = |name: &str| [k("controller"), Seg::Index(ci), k("internal"), k(name)];
            let mut params = internal.clone();
            let mut over = Vec::new();
            for (name, &v) in &c.internal {
                let i = param_index(&at(name), name)?;
                if !v.is_finite() {
                    return Err(ctx.err(&at(name), "must be finite"));
                }
                params[i] = v;
                over.push((i, v));
            }
            model.build(&params).map_err(|e| {
                ctx.err(&[k("controller"), Seg::Index(ci), k("internal")], e.to_string())
            })?;
            design_overrides.insert(spec.name.clone(), over);
        }
        if let Some(e) = &c.explicit {
            let settings = validate_explicit(&ctx, ci, c, e, &nominal_plant)?;
            explicit.insert(spec.name.clone(), settings);
        }
        if controllers.iter().any(|x| x.name == spec.name) {
            return Err(ctx.err(
                &[k("controller"), Seg::Index(ci), k("name")],
                format!("duplicate controller name `{}`", spec.name),
            ));
        }
        controllers.push(spec);
    }

    // Metrics.
    let signals = SignalSet::of(&nominal_plant);
    let msec = raw.metrics.clone().unwrap_or_default();
    let mut limits = BTreeMap::new();
    for (n, [lo, hi]) in &msec.limits {
        let Some(si) = signals.index(n) else {
            return Err(ctx.err(
                &[k("metrics"), k("limits"), k(n)],
                format!("`{n}` is not a signal; signals are: {}", signals.names.join(", ")),
            ));
        };
        if !(lo < hi) {
            return Err(
                ctx.err(&[k("metrics"), k("limits"), k(n)], "lower limit must be below upper")
            );
        }
        let (lo, hi) = match msec.limit_units.get(n) {
            None => (*lo, *hi),
            Some(from) => {
                let to = signals.unit(si);
                let conv = |v: f64| {
                    crate::unit::convert(v, from, to).map_err(|e| {
                        ctx.err(
                            &[k("metrics"), k("limit_units"), k(n)],
                            format!("{e} (`{n}` is in `{to}`)"),
                        )
                    })
                };
                (conv(*lo)?, conv(*hi)?)
            }
        };
        limits.insert(n.clone(), (lo, hi));
    }
    if let Some(n) = msec.limit_units.keys().find(|n| !msec.limits.contains_key(*n)) {
        return Err(ctx.err(
            &[k("metrics"), k("limit_units"), k(n)],
            format!("`{n}` has no limits: add `{n} = [lo, hi]` to [metrics] limits"),
        ));
    }
    let list = if msec.list.is_empty() {
        m.outputs.iter().flat_map(|o| [format!("peak:{o}"), format!("rms:{o}")]).collect()
    } else {
        msec.list.clone()
    };
    let mut metrics = Vec::new();
    for (i, name) in list.iter().enumerate() {
        let key = [k("metrics"), k("list"), Seg::Index(i)];
        let (prefix, sig) = name.split_once(':').ok_or_else(|| {
            ctx.err(
                &key,
                format!(
                    "`{name}` is not `<kind>:<signal>`; kinds: {}",
                    MetricKind::PREFIXES.join(", ")
                ),
            )
        })?;
        let kind = MetricKind::parse(prefix).ok_or_else(|| {
            ctx.err(
                &key,
                format!(
                    "unknown metric kind `{prefix}`; kinds: {}",
                    MetricKind::PREFIXES.join(", ")
                ),
            )
        })?;
        let signal = signals.index(sig).ok_or_else(|| {
            ctx.err(
                &key,
                format!("`{sig}` is not a signal; signals are: {}", signals.names.join(", ")),
            )
        })?;
        match kind {
            MetricKind::Overshoot | MetricKind::SettlingTime if !signals.is_output(signal) => {
                return Err(ctx.err(&key, format!("{prefix} needs a model output (it compares with the reference), `{sig}` is not one")));
            }
            MetricKind::SaturationFraction | MetricKind::LimitFraction
                if signals.limiter_channel(signal).is_none() =>
            {
                return Err(ctx.err(
                    &key,
                    format!("{prefix} needs an applied input or actuator, `{sig}` is not one"),
                ));
            }
            MetricKind::Exceedance if !limits.contains_key(sig) => {
                return Err(ctx.err(
                    &key,
                    format!(
                        "exceedance:{sig} needs limits: add `{sig} = [lo, hi]` to [metrics.limits]"
                    ),
                ));
            }
            _ => {}
        }
        if metrics.iter().any(|x: &MetricSpec| &x.name == name) {
            return Err(ctx.err(&key, format!("metric `{name}` is listed twice")));
        }
        metrics.push(MetricSpec {
            name: name.clone(),
            kind,
            signal,
            limits: limits.get(sig).copied(),
        });
    }
    let plot = match &msec.plot {
        Some(p) => p
            .iter()
            .enumerate()
            .map(|(i, n)| {
                signals.index(n).ok_or_else(|| {
                    ctx.err(
                        &[k("metrics"), k("plot"), Seg::Index(i)],
                        format!("`{n}` is not a signal; signals are: {}", signals.names.join(", ")),
                    )
                })
            })
            .collect::<Result<Vec<_>, _>>()?,
        None => {
            let mut v: Vec<usize> = Vec::new();
            for mm in &metrics {
                if !v.contains(&mm.signal) {
                    v.push(mm.signal);
                }
            }
            v
        }
    };

    if let Some(t) = msec.limit_tolerance {
        if !(0.0..0.5).contains(&t) {
            return Err(ctx.err(
                &[k("metrics"), k("limit_tolerance")],
                format!("must be in [0, 0.5) (a fraction of the actuator range), got {t}"),
            ));
        }
        sim.limit_tolerance = t;
    }
    // Reduction metrics add an open loop named `open_loop`: a user law may not take the name.
    let reductions = metrics
        .iter()
        .any(|m| matches!(m.kind, MetricKind::ReductionPeak | MetricKind::ReductionRms));
    if reductions
        && let Some(ci) =
            controllers.iter().position(|c| c.name == "open_loop" && c.law != LawSpec::OpenLoop)
    {
        return Err(ctx.err(
            &[k("controller"), Seg::Index(ci), k("name")],
            "`open_loop` names the open loop that reduction metrics compare with (added when the study has none of kind open_loop); give this controller another name",
        ));
    }
    let plot_until_s = match msec.plot_until_s {
        None => duration_s,
        Some(t) => positive(&ctx, &[k("metrics"), k("plot_until_s")], t)?.min(duration_s),
    };
    let check = |section: &str, i: usize, c: &CheckSection| -> Result<Check, crate::Error> {
        let base = [k(section), Seg::Index(i)];
        let at = |s: &str| [&base[..], &[k(s)]].concat();
        let ctrl = |n: &str, key: &str| {
            controllers
                .iter()
                .position(|x| x.name == n)
                .ok_or_else(|| ctx.err(&at(key), format!("no controller named `{n}`")))
        };
        let metric_of = |name: &str, key: &str| -> Result<Option<usize>, crate::Error> {
            if name == "p_fail" {
                return Ok(None);
            }
            Ok(Some(metrics.iter().position(|x| x.name == name).ok_or_else(|| {
                ctx.err(&at(key), format!("`{name}` is not in [metrics] list (or use p_fail)"))
            })?))
        };
        let scenario_of = |name: &Option<String>, key: &str| -> Result<usize, crate::Error> {
            match name {
                None => Ok(0),
                Some(n) => scenarios
                    .iter()
                    .position(|x| &x.name == n)
                    .ok_or_else(|| ctx.err(&at(key), format!("no scenario named `{n}`"))),
            }
        };
        let statistic = match c.statistic.as_deref().unwrap_or("nominal") {
            "nominal" => Statistic::Nominal(scenario_of(&c.scenario, "scenario")?),
            "mean" => Statistic::Mean,
            "min" => Statistic::Min,
            "max" => Statistic::Max,
            "p05" => Statistic::P05,
            "p50" => Statistic::P50,
            "p95" => Statistic::P95,
            "p99" => Statistic::P99,
            other => return Err(ctx.err(
                &at("statistic"),
                format!(
                    "unknown statistic `{other}`; use nominal, mean, min, max, p05, p50, p95, p99"
                ),
            )),
        };
        let quantity = Quantity {
            controller: ctrl(&c.controller, "controller")?,
            metric: metric_of(&c.metric, "metric")?,
            statistic,
        };
        if quantity.metric.is_none() && c.statistic.is_some() {
            return Err(
                ctx.err(&at("statistic"), "p_fail is a Monte Carlo quantity; drop `statistic`")
            );
        }
        if c.relative_scenario.is_some() && !matches!(statistic, Statistic::Nominal(_)) {
            return Err(ctx.err(&at("relative_scenario"), "needs statistic = \"nominal\""));
        }
        let denominator = if c.relative_to.is_some()
            || c.relative_metric.is_some()
            || c.relative_scenario.is_some()
        {
            Some(Quantity {
                controller: match &c.relative_to {
                    Some(n) => ctrl(n, "relative_to")?,
                    None => quantity.controller,
                },
                metric: match &c.relative_metric {
                    Some(m) => metric_of(m, "relative_metric")?,
                    None => quantity.metric,
                },
                statistic: match (&c.relative_scenario, statistic) {
                    (Some(_), _) => {
                        Statistic::Nominal(scenario_of(&c.relative_scenario, "relative_scenario")?)
                    }
                    (None, st) => st,
                },
            })
        } else {
            None
        };
        let op = match c.op.as_str() {
            "<" => CheckOp::Lt,
            "<=" => CheckOp::Le,
            ">" => CheckOp::Gt,
            ">=" => CheckOp::Ge,
            "differs" | "within" if denominator.is_none() => {
                return Err(ctx.err(
                    &at("op"),
                    "`differs`/`within` compare a ratio with 1: give relative_to, relative_metric or relative_scenario",
                ));
            }
            "differs" => CheckOp::Differs,
            "within" => CheckOp::Within,
            other => {
                return Err(ctx.err(
                    &at("op"),
                    format!("unknown comparison `{other}`; use <, <=, >, >=, differs, within"),
                ));
            }
        };
        // A ratio is dimensionless whatever its parts are; p_fail is a probability.
        let unit = match (&denominator, quantity.metric) {
            (Some(_), _) | (None, None) => "1".to_string(),
            (None, Some(mi)) => metrics[mi].unit(&signals),
        };
        let (value, stated) = match &c.unit {
            None => (c.value, None),
            Some(from) => {
                let v = crate::unit::convert(c.value, from, &unit).map_err(|e| {
                    let what = match (&denominator, quantity.metric) {
                        (Some(_), _) => "a ratio, unit `1`".to_string(),
                        (None, None) => "p_fail, unit `1`".to_string(),
                        (None, Some(mi)) => format!("`{}`, unit `{unit}`", metrics[mi].name),
                    };
                    ctx.err(&at("unit"), format!("{e} (the check compares {what})"))
                })?;
                (v, (from != &unit).then(|| (c.value, from.clone())))
            }
        };
        Ok(Check { text: c.text.clone(), quantity, denominator, op, value, unit, stated })
    };
    let claims = raw
        .claim
        .iter()
        .enumerate()
        .map(|(i, c)| check("claim", i, c))
        .collect::<Result<Vec<_>, _>>()?;
    let criteria = raw
        .criterion
        .iter()
        .enumerate()
        .map(|(i, c)| check("criterion", i, c))
        .collect::<Result<Vec<_>, _>>()?;
    let published = raw
        .published
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let base = [k("published"), Seg::Index(i)];
            let at = |s: &str| [&base[..], &[k(s)]].concat();
            let known = controllers.iter().any(|x| x.name == p.controller)
                || (reductions && p.controller == "open_loop");
            if !known {
                return Err(ctx.err(&at("controller"), format!("no controller named `{}`", p.controller)));
            }
            let scenario = match &p.scenario {
                None => 0,
                Some(n) => scenarios
                    .iter()
                    .position(|x| &x.name == n)
                    .ok_or_else(|| ctx.err(&at("scenario"), format!("no scenario named `{n}`")))?,
            };
            if p.values.is_empty() {
                return Err(ctx.err(&at("values"), "give at least one metric's value"));
            }
            let mut values = p
                .values
                .iter()
                .map(|(name, &v)| {
                    let key = [&base[..], &[k("values"), k(name)]].concat();
                    let mi = metrics.iter().position(|m| &m.name == name).ok_or_else(|| {
                        ctx.err(&key, format!("`{name}` is not in [metrics] list"))
                    })?;
                    if !v.is_finite() {
                        return Err(ctx.err(&key, "must be finite"));
                    }
                    Ok((mi, v))
                })
                .collect::<Result<Vec<_>, crate::Error>>()?;
            values.sort_by_key(|&(mi, _)| mi);
            let parameters = p
                .parameters
                .iter()
                .map(|(name, &v)| {
                    let key = [&base[..], &[k("parameters"), k(name)]].concat();
                    let ui = uncertain.iter().position(|u| &u.name == name).ok_or_else(|| {
                        ctx.err(&key, format!("`{name}` is not an uncertain parameter of the study"))
                    })?;
                    // Stated as the [uncertainty] entry states it (a factor when relative);
                    // held as the sample holds it (the value).
                    let u = &uncertain[ui];
                    let v = match (u.relative, u.target) {
                        (true, UncertainTarget::Param(pi)) => v * nominal[pi],
                        _ => v,
                    };
                    Ok((ui, v))
                })
                .collect::<Result<Vec<_>, crate::Error>>()?;
            if !parameters.is_empty() && !scenarios[scenario].monte_carlo {
                return Err(ctx.err(&at("scenario"), "a row with `parameters` compares with a Monte Carlo sample: name a Monte Carlo scenario"));
            }
            Ok(Published {
                parameters,
                table: p.table.clone(),
                controller: p.controller.clone(),
                label: p.label.clone().unwrap_or_else(|| p.controller.clone()),
                scenario,
                values,
            })
        })
        .collect::<Result<Vec<_>, crate::Error>>()?;

    let envelope = match &raw.envelope {
        None => None,
        Some(e) => Some(validate_envelope(&ctx, e, model.as_ref())?),
    };
    Ok(Study {
        file: file.into(),
        name: st.name.clone(),
        description: st.description.clone().unwrap_or_default(),
        reference: st.reference.clone(),
        seed: st.seed.unwrap_or(1),
        samples,
        design,
        model,
        nominal,
        internal,
        design_overrides,
        explicit,
        nominal_plant,
        limit_overrides,
        uncertain,
        scenarios,
        controllers,
        signals,
        metrics,
        plot,
        plot_until_s,
        limits,
        sim,
        claims,
        published,
        criteria,
        failures_custom: failures.is_some(),
        failures: failures.unwrap_or_else(|| SampleStatus::DEFAULT_FAILURES.to_vec()),
        worst_whole_window: msec.worst_whole_window.unwrap_or(false),
        envelope,
    })
}

/// `[envelope]`: axes and boundary parameter are model parameters, ranges and counts sane.
fn validate_envelope(
    ctx: &Ctx,
    e: &crate::study::file::EnvelopeSection,
    model: &dyn ModelFamily,
) -> Result<EnvelopeSpec, crate::Error> {
    let at = |s: &str| [k("envelope"), k(s)];
    let param = |key: &[Seg], name: &str| {
        model.parameter_index(name).ok_or_else(|| {
            let known: Vec<&str> = model.parameters().iter().map(|p| p.name.as_str()).collect();
            ctx.err(
                key,
                format!(
                    "model `{}` has no parameter `{name}`; parameters: {}",
                    model.name(),
                    known.join(", ")
                ),
            )
        })
    };
    let n = e.axes.len();
    if !(1..=2).contains(&n) {
        return Err(ctx.err(&at("axes"), format!("an envelope has one or two axes, got {n}")));
    }
    for (key, len) in [("lo", e.lo.len()), ("hi", e.hi.len()), ("points", e.points.len())] {
        if len != n {
            return Err(ctx.err(&at(key), format!("needs {n} values (one per axis), got {len}")));
        }
    }
    let mut axes: Vec<EnvelopeAxis> = Vec::new();
    for (i, name) in e.axes.iter().enumerate() {
        let key = |s: &str| [&at(s)[..], &[Seg::Index(i)]].concat();
        let p = param(&key("axes"), name)?;
        if axes.iter().any(|a| a.param == p) {
            return Err(ctx.err(&key("axes"), format!("`{name}` is already an axis")));
        }
        let (lo, hi) = (e.lo[i], e.hi[i]);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(ctx.err(&key("lo"), format!("needs finite lo < hi, got {lo} and {hi}")));
        }
        let pts = e.points[i];
        if !(2..=201).contains(&pts) {
            return Err(
                ctx.err(&key("points"), format!("2 to 201 grid points per axis, got {pts}"))
            );
        }
        let m = pts as usize;
        let values = (0..m).map(|j| lo + (hi - lo) * j as f64 / (m - 1) as f64).collect();
        axes.push(EnvelopeAxis { param: p, name: name.clone(), values });
    }
    let boundary = match &e.boundary {
        None => None,
        Some(b) => {
            let bat = |s: &str| [k("envelope"), k("boundary"), k(s)];
            let p = param(&bat("parameter"), &b.parameter)?;
            if !(b.lo.is_finite() && b.hi.is_finite() && b.lo < b.hi) {
                return Err(
                    ctx.err(&bat("lo"), format!("needs finite lo < hi, got {} and {}", b.lo, b.hi))
                );
            }
            if !(b.tolerance > 0.0 && b.tolerance < b.hi - b.lo) {
                return Err(ctx.err(
                    &bat("tolerance"),
                    format!("needs 0 < tolerance < hi − lo, got {}", b.tolerance),
                ));
            }
            Some((p, b.parameter.clone(), b.lo, b.hi, b.tolerance))
        }
    };
    Ok(EnvelopeSpec { axes, boundary })
}

/// `[verdict]`: the rule's knobs into `settings`; returns the failure set if the study gives
/// one.
fn validate_verdict(
    ctx: &Ctx,
    v: &VerdictSection,
    settings: &mut VerdictSettings,
) -> Result<Option<Vec<SampleStatus>>, crate::Error> {
    let at = |s: &str| [k("verdict"), k(s)];
    let fraction = |key: &str, x: f64, hi: f64| {
        if x > 0.0 && x <= hi {
            Ok(x)
        } else {
            Err(ctx.err(&at(key), format!("must be in (0, {hi}], got {x}")))
        }
    };
    if let Some(w) = v.settle_window {
        // Two judged segments plus the scale phase must fit in the window.
        settings.settle_window = fraction("settle_window", w, 0.25)?;
    }
    if let Some(t) = v.settle_tolerance {
        settings.settle_tolerance = fraction("settle_tolerance", t, 0.5)?;
    }
    if let Some(t) = v.decay_tolerance {
        settings.decay_tolerance = fraction("decay_tolerance", t, 0.5)?;
    }
    if let Some(c) = v.oscillation_cycles {
        if !(1..=10_000).contains(&c) {
            return Err(ctx.err(&at("oscillation_cycles"), format!("must be 1–10000, got {c}")));
        }
        settings.oscillation_cycles = c as u32;
    }
    if let Some(f) = v.divergence_factor {
        if !(f.is_finite() && f > 1.0) {
            return Err(ctx.err(&at("divergence_factor"), format!("must be above 1, got {f}")));
        }
        settings.divergence_factor = f;
    }
    if let Some(b) = v.divergence_bound {
        settings.divergence_bound = positive(ctx, &at("divergence_bound"), b)?;
    }
    let Some(list) = &v.failures else { return Ok(None) };
    let names = || SampleStatus::ALL.map(|s| s.as_str()).join(", ");
    let mut out = Vec::new();
    for (i, n) in list.iter().enumerate() {
        let key = [k("verdict"), k("failures"), Seg::Index(i)];
        let s = SampleStatus::parse(n)
            .ok_or_else(|| ctx.err(&key, format!("unknown status `{n}`; statuses: {}", names())))?;
        if matches!(s, SampleStatus::Stable | SampleStatus::Settled) {
            return Err(ctx.err(&key, format!("`{n}` is a success by definition")));
        }
        if out.contains(&s) {
            return Err(ctx.err(&key, format!("`{n}` is listed twice")));
        }
        out.push(s);
    }
    Ok(Some(out))
}

/// Applies `[plant] units` (overriding the model's), refusing a name the plant lacks.
fn set_study_units(
    ctx: &Ctx,
    units: &BTreeMap<String, String>,
    plant: &mut Plant,
) -> Result<(), crate::Error> {
    for (n, unit) in units {
        if !plant.set_unit(n, unit) {
            let pm = &plant.model;
            let mut names: Vec<&str> = Vec::new();
            for name in
                [&pm.states, &pm.inputs, &pm.disturbances, &pm.outputs, &plant.actuation.names]
                    .into_iter()
                    .flatten()
            {
                if !names.contains(&name.as_str()) {
                    names.push(name);
                }
            }
            return Err(ctx.err(
                &[k("plant"), k("units"), k(n)],
                format!(
                    "`{n}` is not a state, input, output or actuator; names are: {}",
                    names.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

fn validate_uncertain(
    ctx: &Ctx,
    name: &str,
    u: &UncertaintySection,
    model: &dyn ModelFamily,
    nominal: &[f64],
) -> Result<Uncertain, crate::Error> {
    let base = [k("uncertainty"), k(name)];
    let at = |s: &str| [&base[..], &[k(s)]].concat();
    let target = if name == "gust_gradient_m" {
        UncertainTarget::GustGradient
    } else {
        UncertainTarget::Param(model.parameter_index(name).ok_or_else(|| {
            ctx.err(&base, format!("model `{}` has no parameter `{name}` (nor is it gust_gradient_m); parameters: {}", model.name(), model.parameters().iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(", ")))
        })?)
    };
    let acts_on = match u.acts_on.as_deref() {
        None | Some("plant") => ActsOn::Plant,
        Some("both") => ActsOn::Both,
        Some(o) => return Err(ctx.err(&at("acts_on"), format!("unknown `{o}`; use plant or both"))),
    };
    if u.relative && target == UncertainTarget::GustGradient {
        return Err(
            ctx.err(&at("relative"), "gust_gradient_m takes absolute gradients in metres (9–107)")
        );
    }
    if acts_on == ActsOn::Both && target == UncertainTarget::GustGradient {
        return Err(ctx.err(&at("acts_on"), "a gust parameter has no internal model to act on"));
    }
    let need = |v: Option<f64>, key: &str| {
        v.ok_or_else(|| ctx.err(&base, format!("distribution `{}` needs `{key}`", u.distribution)))
    };
    let nominal_value = match target {
        UncertainTarget::Param(i) => nominal[i],
        UncertainTarget::GustGradient => f64::NAN,
    };
    let unused = |keys: &[(&str, bool)]| -> Result<(), crate::Error> {
        for (key, present) in keys {
            if *present {
                return Err(ctx.err(
                    &at(key),
                    format!("`{key}` is not used by distribution `{}`", u.distribution),
                ));
            }
        }
        Ok(())
    };
    let (distribution, grid) = match u.distribution.as_str() {
        "uniform" => {
            unused(&[
                ("mean", u.mean.is_some()),
                ("std", u.std.is_some()),
                ("values", u.values.is_some()),
                ("points", u.points.is_some()),
            ])?;
            (Distribution::Uniform { lo: need(u.lo, "lo")?, hi: need(u.hi, "hi")? }, None)
        }
        "normal" => {
            unused(&[("values", u.values.is_some()), ("points", u.points.is_some())])?;
            let mean = u.mean.unwrap_or(if u.relative { 1.0 } else { nominal_value });
            let clip = match (u.lo, u.hi) {
                (Some(lo), Some(hi)) => Some((lo, hi)),
                (None, None) => None,
                _ => return Err(ctx.err(&base, "normal clipping needs both `lo` and `hi`")),
            };
            (Distribution::Normal { mean, std: need(u.std, "std")?, clip }, None)
        }
        "discrete" => {
            unused(&[
                ("lo", u.lo.is_some()),
                ("hi", u.hi.is_some()),
                ("mean", u.mean.is_some()),
                ("std", u.std.is_some()),
                ("points", u.points.is_some()),
            ])?;
            (
                Distribution::Discrete {
                    values: u
                        .values
                        .clone()
                        .ok_or_else(|| ctx.err(&base, "distribution `discrete` needs `values`"))?,
                },
                None,
            )
        }
        "grid" => {
            unused(&[
                ("mean", u.mean.is_some()),
                ("std", u.std.is_some()),
                ("values", u.values.is_some()),
            ])?;
            let (lo, hi) = (need(u.lo, "lo")?, need(u.hi, "hi")?);
            let n = u.points.ok_or_else(|| ctx.err(&base, "distribution `grid` needs `points`"))?;
            if !(2..=10_000).contains(&n) {
                return Err(ctx.err(&at("points"), format!("must be between 2 and 10000, got {n}")));
            }
            if !(lo < hi) {
                return Err(ctx.err(&at("lo"), "lo must be below hi"));
            }
            (Distribution::Fixed(lo), Some(crate::sampling::linspace(lo, hi, n as usize)))
        }
        other => {
            return Err(ctx.err(
                &at("distribution"),
                format!("unknown distribution `{other}`; use uniform, normal, discrete or grid"),
            ));
        }
    };
    distribution.validate().map_err(|e| ctx.err(&base, e))?;
    Ok(Uncertain { name: name.into(), target, distribution, grid, relative: u.relative, acts_on })
}

/// The θ component names of `model`: a state `x` (its estimate), `ref:x`, `w:channel`,
/// `prev:input`, in θ order.
pub fn theta_names(model: &crate::model::StateSpace) -> Vec<String> {
    let mut v: Vec<String> = model.states.clone();
    v.extend(model.states.iter().map(|s| format!("ref:{s}")));
    v.extend(model.disturbances.iter().map(|d| format!("w:{d}")));
    v.extend(model.inputs.iter().map(|u| format!("prev:{u}")));
    v
}

/// `explicit = { … }`: only on a constrained MPC; the mode, counts and Θ bounds checked.
fn validate_explicit(
    ctx: &Ctx,
    ci: usize,
    c: &ControllerSection,
    e: &super::file::ExplicitSection,
    plant: &Plant,
) -> Result<crate::control::explicit::ExplicitSettings, crate::Error> {
    use crate::control::explicit::{ExplicitMode, ExplicitSearch, ExplicitSettings};
    let at = |s: &[&str]| {
        let mut p = vec![k("controller"), Seg::Index(ci), k("explicit")];
        p.extend(s.iter().map(|x| k(x)));
        p
    };
    if c.kind != "mpc" || c.constrained == Some(false) {
        return Err(ctx.err(
            &at(&[]),
            format!(
                "`explicit` needs a constrained MPC (kind = \"mpc\", constrained = true); this controller is kind `{}`{}",
                c.kind,
                if c.constrained == Some(false) { " with constrained = false" } else { "" }
            ),
        ));
    }
    let mode = match e.mode.as_str() {
        "online" => ExplicitMode::Online,
        "visited" => ExplicitMode::Visited,
        "enumerated" => ExplicitMode::Enumerated,
        other => {
            return Err(ctx.err(
                &at(&["mode"]),
                format!("must be `online`, `visited` or `enumerated`, got `{other}`"),
            ));
        }
    };
    let mut s = ExplicitSettings { mode, ..ExplicitSettings::default() };
    let count = |key: &str, v: Option<i64>, min: i64, default: usize| match v {
        None => Ok(default),
        Some(n) if n >= min => Ok(n as usize),
        Some(n) => Err(ctx.err(&at(&[key]), format!("must be at least {min}, got {n}"))),
    };
    s.pilot_samples = count("pilot_samples", e.pilot_samples, 0, s.pilot_samples)?;
    s.max_regions = count("max_regions", e.max_regions, 1, s.max_regions)?;
    s.coverage_points = count("coverage_points", e.coverage_points, 0, s.coverage_points)?;
    if let Some(m) = e.margin {
        if !(m.is_finite() && m >= 0.0) {
            return Err(ctx.err(&at(&["margin"]), format!("must be finite and ≥ 0, got {m}")));
        }
        s.margin = m;
    }
    if let Some(v) = &e.search {
        s.search = match v.as_str() {
            "auto" => ExplicitSearch::Auto,
            "tree" => ExplicitSearch::Tree,
            "sequential" => ExplicitSearch::Sequential,
            other => {
                return Err(ctx.err(
                    &at(&["search"]),
                    format!("must be `auto`, `tree` or `sequential`, got `{other}`"),
                ));
            }
        };
    }
    if mode != ExplicitMode::Enumerated {
        for (key, p) in [
            ("search", e.search.is_some()),
            ("margin", e.margin.is_some()),
            ("bounds", !e.bounds.is_empty()),
            ("coverage_points", e.coverage_points.is_some()),
            ("max_regions", e.max_regions.is_some() && mode == ExplicitMode::Online),
            ("pilot_samples", e.pilot_samples.is_some() && mode == ExplicitMode::Online),
        ] {
            if p {
                return Err(ctx
                    .err(&at(&[key]), format!("`{key}` is not used by mode `{}`", mode.as_str())));
            }
        }
    }
    let names = theta_names(&plant.model);
    for (name, [lo, hi]) in &e.bounds {
        let Some(i) = names.iter().position(|n| n == name) else {
            return Err(ctx.err(
                &at(&["bounds", name]),
                format!("unknown θ component `{name}`; θ is [{}]", names.join(", ")),
            ));
        };
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(ctx.err(
                &at(&["bounds", name]),
                format!("needs finite [lo, hi] with lo ≤ hi, got [{lo}, {hi}]"),
            ));
        }
        s.bounds.push((i, *lo, *hi));
    }
    Ok(s)
}

#[allow(clippy::too_many_arguments, reason = "validation context")]
fn validate_controller(
    ctx: &Ctx,
    ci: usize,
    c: &ControllerSection,
    nx: usize,
    nu: usize,
    dt_s: f64,
    continuous_model: bool,
    plant: &Plant,
) -> Result<ControllerSpec, crate::Error> {
    let base = [k("controller"), Seg::Index(ci)];
    let at = |s: &str| [&base[..], &[k(s)]].concat();
    let period_steps = match c.sample_time_s {
        None => 1,
        Some(ts) => {
            positive(ctx, &at("sample_time_s"), ts)?;
            let r = ts / dt_s;
            if (r - r.round()).abs() > 1e-9 * r.max(1.0) || r.round() < 1.0 {
                return Err(ctx.err(&at("sample_time_s"), format!("must be a whole multiple of the simulation step dt_s = {dt_s} s, got {ts} s")));
            }
            r.round() as usize
        }
    };
    let diag = |key: &str, v: &Option<Vec<f64>>, n: usize| -> Result<DMatrix<f64>, crate::Error> {
        let v = v.as_ref().ok_or_else(|| {
            ctx.err(&base, format!("kind `{}` needs `{key}` (the diagonal, {n} values)", c.kind))
        })?;
        if v.len() != n {
            return Err(ctx.err(
                &at(key),
                format!(
                    "needs {n} values (one per {}), got {}",
                    if key == "q" { "state" } else { "input" },
                    v.len()
                ),
            ));
        }
        if let Some(i) =
            v.iter().position(|x| !x.is_finite() || *x < 0.0 || (key == "r" && *x <= 0.0))
        {
            return Err(ctx.err(
                &[&at(key)[..], &[Seg::Index(i)]].concat(),
                format!(
                    "weights must be {} and finite, got {}",
                    if key == "r" { "positive" } else { "non-negative" },
                    v[i]
                ),
            ));
        }
        Ok(DMatrix::from_diagonal(&nalgebra::DVector::from_vec(v.clone())))
    };
    let only = |allowed: &[&str]| -> Result<(), crate::Error> {
        let present: [(&str, bool); 17] = [
            ("q", c.q.is_some()),
            ("q_outputs", c.q_outputs.is_some()),
            ("output_scales", c.output_scales.is_some()),
            ("r", c.r.is_some()),
            ("time", c.time.is_some()),
            ("prediction_horizon", c.prediction_horizon.is_some()),
            ("control_horizon", c.control_horizon.is_some()),
            ("terminal", c.terminal.is_some()),
            ("after_control_horizon", c.after_control_horizon.is_some()),
            ("constrained", c.constrained.is_some()),
            ("preview", c.preview.is_some()),
            ("delay_compensation", c.delay_compensation.is_some()),
            ("measured", c.measured.is_some()),
            ("disturbance_noise", c.disturbance_noise.is_some()),
            ("state_noise", c.state_noise.is_some()),
            ("sensor_noise", c.sensor_noise.is_some()),
            ("sample_time_s", false),
        ];
        for (key, p) in present {
            if p && !allowed.contains(&key) {
                return Err(ctx.err(&at(key), format!("`{key}` is not used by kind `{}`", c.kind)));
            }
        }
        Ok(())
    };
    let kalman = || -> Result<EstimatorSpec, crate::Error> {
        match &c.measured {
            None => Ok(EstimatorSpec::FullState),
            Some(meas) => {
                for (i, n) in meas.iter().enumerate() {
                    if plant.model.output_index(n).is_none() {
                        return Err(ctx.err(
                            &[&at("measured")[..], &[Seg::Index(i)]].concat(),
                            format!(
                                "`{n}` is not an output; outputs are: {}",
                                plant.model.outputs.join(", ")
                            ),
                        ));
                    }
                }
                let pos = |key: &str, v: Option<f64>, d: f64| {
                    v.map_or(Ok(d), |x| positive(ctx, &at(key), x))
                };
                Ok(EstimatorSpec::Kalman(KalmanSettings {
                    measured: meas.clone(),
                    disturbance_noise: pos("disturbance_noise", c.disturbance_noise, 1.0)?,
                    state_noise: pos("state_noise", c.state_noise, 1e-6)?,
                    sensor_noise: pos("sensor_noise", c.sensor_noise, 1e-4)?,
                }))
            }
        }
    };
    let time = || -> Result<LqrTime, crate::Error> {
        match c.time.as_deref() {
            None if continuous_model => Ok(LqrTime::Continuous),
            None => Ok(LqrTime::Discrete),
            Some("continuous") => Ok(LqrTime::Continuous),
            Some("discrete") => Ok(LqrTime::Discrete),
            Some(o) => {
                Err(ctx.err(&at("time"), format!("unknown `{o}`; use continuous or discrete")))
            }
        }
    };
    // Output weights (lqr, lqg): (output, weight / scale²); `q` defaults to zero with them.
    let q_outputs = || -> Result<Vec<(usize, f64)>, crate::Error> {
        let Some(map) = &c.q_outputs else {
            if c.output_scales.is_some() {
                return Err(ctx.err(&at("output_scales"), "`output_scales` needs `q_outputs`"));
            }
            return Ok(Vec::new());
        };
        let scales = c.output_scales.clone().unwrap_or_default();
        for name in scales.keys() {
            if !map.contains_key(name) {
                return Err(ctx.err(
                    &[&at("output_scales")[..], &[k(name)]].concat(),
                    format!("`{name}` has a scale but no weight in `q_outputs`"),
                ));
            }
        }
        map.iter()
            .map(|(name, &w)| {
                let key = [&at("q_outputs")[..], &[k(name)]].concat();
                let i = plant.model.output_index(name).ok_or_else(|| {
                    ctx.err(
                        &key,
                        format!(
                            "`{name}` is not an output; outputs are: {}",
                            plant.model.outputs.join(", ")
                        ),
                    )
                })?;
                if !(w.is_finite() && w >= 0.0) {
                    return Err(
                        ctx.err(&key, format!("weights must be non-negative and finite, got {w}"))
                    );
                }
                let s = match scales.get(name) {
                    None => 1.0,
                    Some(&s) => positive(ctx, &[&at("output_scales")[..], &[k(name)]].concat(), s)?,
                };
                Ok((i, w / (s * s)))
            })
            .collect()
    };
    let state_weight = |outputs: &[(usize, f64)]| -> Result<DMatrix<f64>, crate::Error> {
        if c.q.is_none() && !outputs.is_empty() {
            return Ok(DMatrix::zeros(nx, nx));
        }
        diag("q", &c.q, nx)
    };
    let lqr = || -> Result<LawSpec, crate::Error> {
        let q_outputs = q_outputs()?;
        Ok(LawSpec::Lqr {
            time: time()?,
            q: state_weight(&q_outputs)?,
            r: diag("r", &c.r, nu)?,
            q_outputs,
        })
    };
    const KALMAN_KEYS: [&str; 4] = ["measured", "disturbance_noise", "state_noise", "sensor_noise"];
    let (estimator, law) = match c.kind.as_str() {
        "open_loop" => {
            only(&[])?;
            (EstimatorSpec::FullState, LawSpec::OpenLoop)
        }
        "lqr" => {
            only(&["q", "r", "time", "q_outputs", "output_scales"])?;
            (EstimatorSpec::FullState, lqr()?)
        }
        "lqg" => {
            only(
                &[&["q", "r", "time", "q_outputs", "output_scales"][..], &KALMAN_KEYS[..]].concat(),
            )?;
            if c.measured.is_none() {
                return Err(ctx.err(
                    &base,
                    "kind `lqg` needs `measured` (the outputs the Kalman predictor reads)",
                ));
            }
            (kalman()?, lqr()?)
        }
        "mpc" => {
            only(
                &[
                    &[
                        "q",
                        "q_outputs",
                        "output_scales",
                        "r",
                        "prediction_horizon",
                        "control_horizon",
                        "terminal",
                        "after_control_horizon",
                        "constrained",
                        "preview",
                        "delay_compensation",
                    ][..],
                    &KALMAN_KEYS[..],
                ]
                .concat(),
            )?;
            let q_outputs = q_outputs()?;
            let np = c
                .prediction_horizon
                .ok_or_else(|| ctx.err(&base, "kind `mpc` needs `prediction_horizon`"))?;
            if !(1..=1000).contains(&np) {
                return Err(ctx.err(
                    &at("prediction_horizon"),
                    format!("must be between 1 and 1000, got {np}"),
                ));
            }
            let nc = c.control_horizon.unwrap_or(np);
            if !(1..=np).contains(&nc) {
                return Err(ctx.err(
                    &at("control_horizon"),
                    format!("must be between 1 and prediction_horizon = {np}, got {nc}"),
                ));
            }
            let (preview, preview_hold) = match &c.preview {
                None | Some(PreviewKey::On(false)) => (false, false),
                Some(PreviewKey::On(true)) => (true, false),
                Some(PreviewKey::Mode(m)) if m == "hold" => (true, true),
                Some(PreviewKey::Mode(m)) => {
                    return Err(ctx.err(
                        &at("preview"),
                        format!(
                            "unknown `{m}`; use true (zero beyond the probe's lead), \"hold\" \
                             (the last measured value beyond it) or false"
                        ),
                    ));
                }
            };
            let du = c.delay_compensation.unwrap_or(0);
            if !(0..=nc).contains(&du) {
                return Err(ctx.err(
                    &at("delay_compensation"),
                    format!(
                        "must be between 0 and the control horizon {nc} (du free moves are \
                         applied per solve), got {du}"
                    ),
                ));
            }
            let terminal = match c.terminal.as_deref() {
                None | Some("none") => Terminal::None,
                Some("lyapunov") => Terminal::Lyapunov,
                Some("lqr") => Terminal::Lqr,
                Some("lq_tail") => Terminal::LqTail,
                Some(o) => {
                    return Err(ctx.err(
                        &at("terminal"),
                        format!("unknown `{o}`; use none, lyapunov, lqr or lq_tail"),
                    ));
                }
            };
            let after = match c.after_control_horizon.as_deref() {
                None | Some("hold") => AfterHorizon::Hold,
                Some("zero") => AfterHorizon::Zero,
                Some("lqr") => AfterHorizon::Lqr,
                Some(o) => {
                    return Err(ctx.err(
                        &at("after_control_horizon"),
                        format!("unknown `{o}`; use hold, zero or lqr"),
                    ));
                }
            };
            (
                kalman()?,
                LawSpec::Mpc(MpcSettings {
                    prediction_horizon: np as usize,
                    control_horizon: nc as usize,
                    q: state_weight(&q_outputs)?,
                    q_outputs,
                    r: diag("r", &c.r, nu)?,
                    terminal,
                    after,
                    constrained: c.constrained.unwrap_or(true),
                    preview,
                    preview_hold,
                    delay_compensation: du as usize,
                }),
            )
        }
        other => {
            return Err(ctx.err(
                &at("kind"),
                format!("unknown controller kind `{other}`; use open_loop, lqr, lqg or mpc"),
            ));
        }
    };
    if c.name.is_empty() || c.name.contains(',') || c.name.contains('"') {
        return Err(ctx.err(&at("name"), "must be non-empty, without commas or quotes"));
    }
    let delay_steps = match c.delay_steps {
        None => None,
        Some(_) if law == LawSpec::OpenLoop => {
            return Err(ctx.err(&at("delay_steps"), "an open loop has no controller delay"));
        }
        Some(d) if !(0..=100_000).contains(&d) => {
            return Err(ctx.err(
                &at("delay_steps"),
                format!("must be between 0 and 100000 simulation steps, got {d}"),
            ));
        }
        Some(d) => Some(d as usize),
    };
    Ok(ControllerSpec { name: c.name.clone(), period_steps, estimator, law, delay_steps })
}

#[cfg(test)]
mod tests {
    use super::super::{Study, no_files, parse};

    const MINIMAL: &str = include_str!("../../studies/minimal.toml");

    fn with(extra: &str) -> Result<Study, crate::Error> {
        parse("minimal.toml", &format!("{MINIMAL}\n{extra}"), &no_files)
    }

    /// The 1-based line of the first line of `extra` in `with(extra)`.
    fn first_extra_line() -> usize {
        MINIMAL.lines().count() + 2
    }

    const STALL_CLAIM: &str = "[[claim]]\ntext = \"stall\"\ncontroller = \"lqr\"\n\
                               metric = \"peak:alpha\"\nop = \"<\"\nvalue = 14\nunit = \"deg\"\n";

    #[test]
    fn claim_in_degrees_is_converted_to_the_metric_unit_and_keeps_what_was_stated() {
        let s = with(STALL_CLAIM).expect("valid");
        let c = &s.claims[0];
        // 14° = 14 π / 180 rad = 0.2443461 rad; peak:alpha is in rad.
        assert!((c.value - 14f64.to_radians()).abs() < 1e-15, "{}", c.value);
        assert_eq!(c.unit, "rad");
        assert_eq!(c.stated, Some((14.0, "deg".to_string())));
        // Stated in the metric's own unit: nothing to show besides.
        let s =
            with(&STALL_CLAIM.replace("value = 14\nunit = \"deg\"", "value = 0.2\nunit = \"rad\""))
                .expect("valid");
        assert_eq!(s.claims[0].stated, None);
        assert!((s.claims[0].value - 0.2).abs() < 1e-16);
    }

    #[test]
    fn claim_unit_of_another_dimension_or_unknown_names_key_and_line() {
        let unit_line = first_extra_line() + 6;
        let e = with(&STALL_CLAIM.replace("peak:alpha", "rms:h")).err().expect("deg for metres");
        let msg = e.to_string();
        assert!(msg.contains(&format!("minimal.toml:{unit_line}: `claim[0].unit`")), "{msg}");
        assert!(msg.contains("`deg`") && msg.contains("`m`") && msg.contains("rms:h"), "{msg}");
        let e = with(&STALL_CLAIM.replace("\"deg\"", "\"degree\"")).err().expect("unknown unit");
        assert!(e.to_string().contains("unknown unit `degree`"), "{e}");
        let ratio = STALL_CLAIM.replace("op = \"<\"", "relative_to = \"mpc\"\nop = \"<\"");
        let e = with(&ratio).err().expect("a ratio has no angle unit");
        assert!(e.to_string().contains("a ratio, unit `1`"), "{e}");
    }

    #[test]
    fn check_units_are_the_metric_unit_or_one() {
        let s = with(&STALL_CLAIM.replace("unit = \"deg\"\n", "")).expect("valid");
        assert_eq!(s.claims[0].unit, "rad");
        assert!((s.claims[0].value - 14.0).abs() < 1e-15, "no unit: taken as the metric's");
        // minimal.toml's criterion reads peak:cmd:de (rad); p_fail and ratios are `1`.
        assert_eq!(s.criteria[0].unit, "rad");
        let pf = "[[claim]]\ntext = \"p\"\ncontroller = \"mpc\"\nmetric = \"p_fail\"\n\
                  op = \"<\"\nvalue = 1\nunit = \"%\"\n";
        let s = with(pf).expect("valid");
        assert_eq!(s.claims[0].unit, "1");
        assert!((s.claims[0].value - 0.01).abs() < 1e-16, "1 % = 0.01");
    }

    #[test]
    fn limits_may_be_stated_in_degrees() {
        let text = MINIMAL.replace(
            "plot = [",
            "limits = { alpha = [-14, 14] }\nlimit_units = { alpha = \"deg\" }\nplot = [",
        );
        let s = parse("m.toml", &text, &no_files).expect("valid");
        let (lo, hi) = s.limits["alpha"];
        assert!((hi - 14f64.to_radians()).abs() < 1e-15 && (lo + hi).abs() < 1e-16);
        let bad = text.replace("alpha = \"deg\"", "alpha = \"ft\"");
        let e = parse("m.toml", &bad, &no_files).err().expect("ft for rad");
        assert!(e.to_string().contains("metrics.limit_units.alpha"), "{e}");
        let orphan = text.replace("alpha = \"deg\"", "h = \"ft\"");
        let e = parse("m.toml", &orphan, &no_files).err().expect("no limits for h");
        assert!(e.to_string().contains("`h` has no limits"), "{e}");
    }

    #[test]
    fn plant_units_override_the_model_and_unknown_names_are_refused() {
        let text =
            MINIMAL.replace("model = \"citation\"", "model = \"citation\"\nunits = { h = \"ft\" }");
        let s = parse("m.toml", &text, &no_files).expect("valid");
        assert_eq!(s.signals.unit(s.signals.index("h").expect("h")), "ft");
        assert_eq!(s.plant(&s.nominal).expect("plant").units.states[4], "ft");
        let bad = text.replace("h = \"ft\"", "hh = \"ft\"");
        let e = parse("m.toml", &bad, &no_files).err().expect("unknown name");
        assert!(e.to_string().contains("plant.units.hh") && e.to_string().contains("theta"), "{e}");
    }
}
