//! The raw serde mirror of a study file (TOML). Every table denies unknown keys, so a
//! misspelt key is an error naming the key and its line. Nothing here is checked beyond
//! types; `validate` turns this into a `Study`.

use std::collections::BTreeMap;

use serde::Deserialize;

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    /// `[study]`.
    pub study: StudySection,
    /// `[plant]`.
    pub plant: PlantSection,
    /// `[simulation]` (optional).
    #[serde(default)]
    pub simulation: Option<SimulationSection>,
    /// `[verdict]` (optional): how sample statuses are decided and which count as failures.
    #[serde(default)]
    pub verdict: Option<VerdictSection>,
    /// `[uncertainty.<parameter>]`.
    #[serde(default)]
    pub uncertainty: BTreeMap<String, UncertaintySection>,
    /// `[[scenario]]`.
    #[serde(default)]
    pub scenario: Vec<ScenarioSection>,
    /// `[[controller]]`.
    #[serde(default)]
    pub controller: Vec<ControllerSection>,
    /// `[metrics]`.
    #[serde(default)]
    pub metrics: Option<MetricsSection>,
    /// `[[claim]]`: a seed's claim, checked and reported (does not change the exit code).
    #[serde(default)]
    pub claim: Vec<CheckSection>,
    /// `[[criterion]]`: a pass/fail criterion (exit code 1 when it fails).
    #[serde(default)]
    pub criterion: Vec<CheckSection>,
    /// `[envelope]`: a stability envelope over one or two plant parameters.
    #[serde(default)]
    pub envelope: Option<EnvelopeSection>,
    /// `[[published]]`: a seed's published values, reported beside squall's.
    #[serde(default)]
    pub published: Vec<PublishedSection>,
}

/// `[[published]]`: one row of a seed's table — a controller's published values of some
/// metrics — shown in report.md and summary.json beside the same metrics of the controller's
/// nominal run. Rows with the same `table` form one table, in file order.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PublishedSection {
    /// The seed's table (its title, e.g. "Table 2 — no control delay").
    pub table: String,
    /// The controller whose nominal run is compared.
    pub controller: String,
    /// The nominal scenario (default the first).
    #[serde(default)]
    pub scenario: Option<String>,
    /// The row's label in the seed (default the controller's name).
    #[serde(default)]
    pub label: Option<String>,
    /// Metric name → the seed's value, in the metric's unit.
    pub values: BTreeMap<String, f64>,
    /// Compare with the Monte Carlo sample at these values of uncertain parameters (grid
    /// points, say; a factor of the nominal value for a `relative` one) instead of the
    /// nominal run.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
}

/// `[study]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySection {
    /// Study name (output folder).
    pub name: String,
    /// One-line description.
    #[serde(default)]
    pub description: Option<String>,
    /// The seed paper, for reports.
    #[serde(default)]
    pub reference: Option<String>,
    /// Random seed.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Monte Carlo samples (per grid cell when grids are given).
    #[serde(default)]
    pub samples: Option<i64>,
    /// Sampling design: random | latin_hypercube | sobol.
    #[serde(default)]
    pub design: Option<String>,
    /// Simulated time (s).
    pub duration_s: f64,
    /// Simulation step (s).
    pub dt_s: f64,
}

/// `[plant]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// Built-in model name.
    #[serde(default)]
    pub model: Option<String>,
    /// Model file (JSON), relative to the study file.
    #[serde(default)]
    pub file: Option<String>,
    /// Nominal parameter overrides.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
    /// Parameter values of the controllers' internal model (default: the nominal values).
    #[serde(default)]
    pub internal: BTreeMap<String, f64>,
    /// Position limits per actuator (input, or mixer actuator), overriding the model's.
    #[serde(default)]
    pub input_limits: BTreeMap<String, [f64; 2]>,
    /// Rate limits per actuator (units per second), overriding the model's.
    #[serde(default)]
    pub rate_limits: BTreeMap<String, f64>,
    /// Units per state, input, output or actuator name, overriding the model's (NPZ model
    /// files carry none).
    #[serde(default)]
    pub units: BTreeMap<String, String>,
}

/// `[simulation]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSection {
    /// Transport delay between actuator and plant (whole steps).
    #[serde(default)]
    pub delay_steps: Option<i64>,
}

/// `[verdict]`: the knobs of the verdict rule (see `sim::verdict`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VerdictSection {
    /// Statuses counted in p_fail (default unstable, diverged, limit_cycle, solver_failed).
    #[serde(default)]
    pub failures: Option<Vec<String>>,
    /// Length of each judged segment at the end of the window (fraction, default 0.1).
    #[serde(default)]
    pub settle_window: Option<f64>,
    /// Settled: range over the last segment within this fraction of the run's (default 0.02).
    #[serde(default)]
    pub settle_tolerance: Option<f64>,
    /// Relative change of the range between the judged segments that is decay or growth
    /// (default 0.02).
    #[serde(default)]
    pub decay_tolerance: Option<f64>,
    /// Full cycles in the last segment that make a sustained amplitude a limit cycle
    /// (default 2).
    #[serde(default)]
    pub oscillation_cycles: Option<i64>,
    /// A state error beyond this multiple of its own scale is divergence (default 1000).
    #[serde(default)]
    pub divergence_factor: Option<f64>,
    /// Absolute backstop on |x|∞ (default none).
    #[serde(default)]
    pub divergence_bound: Option<f64>,
}

/// `[uncertainty.<parameter>]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UncertaintySection {
    /// uniform | normal | discrete | grid.
    pub distribution: String,
    /// Values multiply the nominal value (default false: absolute values).
    #[serde(default)]
    pub relative: bool,
    /// plant (default: the controller keeps the nominal internal model) | both.
    #[serde(default)]
    pub acts_on: Option<String>,
    /// Uniform/grid lower bound; normal clip lower bound.
    #[serde(default)]
    pub lo: Option<f64>,
    /// Uniform/grid upper bound; normal clip upper bound.
    #[serde(default)]
    pub hi: Option<f64>,
    /// Normal mean (default: 1 if relative, else the nominal value).
    #[serde(default)]
    pub mean: Option<f64>,
    /// Normal standard deviation.
    #[serde(default)]
    pub std: Option<f64>,
    /// Discrete values.
    #[serde(default)]
    pub values: Option<Vec<f64>>,
    /// Grid points.
    #[serde(default)]
    pub points: Option<i64>,
}

/// `[envelope]`: per cell of a grid over one or two model parameters (the others nominal;
/// controllers keep their nominal designs), the exact spectral radius of every linear loop;
/// optionally the boundary ρ = 1 along one parameter by bisection.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvelopeSection {
    /// Model parameter names (one or two).
    pub axes: Vec<String>,
    /// Lower end per axis.
    pub lo: Vec<f64>,
    /// Upper end per axis.
    pub hi: Vec<f64>,
    /// Grid points per axis (2–201).
    pub points: Vec<i64>,
    /// `[envelope.boundary]`.
    #[serde(default)]
    pub boundary: Option<BoundarySection>,
}

/// `[envelope.boundary]`: where ρ crosses 1 along one model parameter (others nominal).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundarySection {
    /// Model parameter name.
    pub parameter: String,
    /// Search interval.
    pub lo: f64,
    /// Search interval.
    pub hi: f64,
    /// Bisection stops when the bracket is this wide (absolute, in the parameter's units).
    pub tolerance: f64,
}

/// `[[scenario]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSection {
    /// Name.
    pub name: String,
    /// State references from t = `reference_time_s` on.
    #[serde(default)]
    pub reference: BTreeMap<String, f64>,
    /// When `reference` applies (s, default 0).
    #[serde(default)]
    pub reference_time_s: Option<f64>,
    /// Further reference steps.
    #[serde(default)]
    pub step: Vec<StepSection>,
    /// Initial state offsets.
    #[serde(default)]
    pub initial: BTreeMap<String, f64>,
    /// A discrete 1-cos gust.
    #[serde(default)]
    pub gust: Option<GustSection>,
    /// White noise on measured outputs: output name → standard deviation (its unit), a new
    /// realisation per sample; off by default.
    #[serde(default)]
    pub sensor_noise: BTreeMap<String, f64>,
    /// Continuous (Dryden) turbulence, a new realisation per sample.
    #[serde(default)]
    pub turbulence: Option<TurbulenceSection>,
    /// Whether the Monte Carlo uses this scenario (default true; false = nominal run only).
    #[serde(default)]
    pub monte_carlo: Option<bool>,
}

/// `[[scenario.step]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSection {
    /// Time (s).
    pub time_s: f64,
    /// State name.
    pub state: String,
    /// New reference value.
    pub value: f64,
}

/// `[scenario.gust]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GustSection {
    /// Disturbance channel name; omitted: every gust station of the model (a frozen field).
    #[serde(default)]
    pub channel: Option<String>,
    /// Gust gradient H (m), 9–107.
    pub gradient_m: f64,
    /// Design velocity U_ds (TAS, m/s); default from CS-25.341(a) at `altitude_m`.
    #[serde(default)]
    pub amplitude_m_s: Option<f64>,
    /// Altitude for the CS-25 amplitude (m).
    #[serde(default)]
    pub altitude_m: Option<f64>,
    /// True airspeed (m/s); omitted: the model's (each plant variant's own).
    #[serde(default)]
    pub airspeed_m_s: Option<f64>,
    /// Time the gust starts (s).
    #[serde(default)]
    pub start_s: Option<f64>,
}

/// `[scenario.turbulence]`: Dryden vertical turbulence (MIL-F-8785C), MODELS.md §1.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurbulenceSection {
    /// Disturbance channel name; without it the turbulence is a frozen field on every gust
    /// station of the plant, each seeing it x / V later (whole steps).
    #[serde(default)]
    pub channel: Option<String>,
    /// RMS intensity σ (m/s).
    pub sigma_m_s: f64,
    /// Scale length L (m); default 533.4 m (1750 ft, MIL-F-8785C above 2000 ft).
    #[serde(default)]
    pub length_m: Option<f64>,
    /// True airspeed (m/s) of the filter and the field; default the nominal plant's.
    #[serde(default)]
    pub airspeed_m_s: Option<f64>,
    /// `"stationary"` (default): the field starts in its stationary distribution, so a plant
    /// at rest meets it as a step at t = 0; `"quiet"`: the filter starts from rest and the
    /// field fades in over a few L / V.
    #[serde(default)]
    pub start: Option<String>,
}

/// `[[controller]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// Name.
    pub name: String,
    /// open_loop | lqr | lqg | mpc.
    pub kind: String,
    /// Controller sample time (s); default the simulation step. Must be a whole multiple.
    #[serde(default)]
    pub sample_time_s: Option<f64>,
    /// Diagonal state weight.
    #[serde(default)]
    pub q: Option<Vec<f64>>,
    /// Diagonal input weight.
    #[serde(default)]
    pub r: Option<Vec<f64>>,
    /// LQR/LQG: weights on outputs (per output name), added to the state weight as
    /// (weight / scale²) cᵢᵀcᵢ; `q` may then be left out (zero).
    #[serde(default)]
    pub q_outputs: Option<BTreeMap<String, f64>>,
    /// Normalising magnitude per weighted output (default 1), e.g. its open-loop peak under
    /// the worst gust.
    #[serde(default)]
    pub output_scales: Option<BTreeMap<String, f64>>,
    /// LQR weights: continuous | discrete (default continuous for lqr, discrete for lqg).
    #[serde(default)]
    pub time: Option<String>,
    /// MPC prediction horizon (controller periods).
    #[serde(default)]
    pub prediction_horizon: Option<i64>,
    /// MPC control horizon (default = prediction horizon).
    #[serde(default)]
    pub control_horizon: Option<i64>,
    /// MPC terminal cost: none | lyapunov | lqr.
    #[serde(default)]
    pub terminal: Option<String>,
    /// MPC inputs after the control horizon: hold | zero | lqr.
    #[serde(default)]
    pub after_control_horizon: Option<String>,
    /// MPC: impose actuator limits as constraints (default true).
    #[serde(default)]
    pub constrained: Option<bool>,
    /// MPC: predict the gust from the probe's preview: false (default: hold the current w),
    /// true (beyond the lead zero, the seed's rule) or "hold" (beyond the lead the last value
    /// the probe measured).
    #[serde(default)]
    pub preview: Option<PreviewKey>,
    /// MPC: delay compensation du in controller periods (default 0).
    #[serde(default)]
    pub delay_compensation: Option<i64>,
    /// Transport delay of this controller's loop in simulation steps (default the study's
    /// `[simulation] delay_steps`).
    #[serde(default)]
    pub delay_steps: Option<i64>,
    /// Kalman: measured outputs (lqg, or mpc with an estimator).
    #[serde(default)]
    pub measured: Option<Vec<String>>,
    /// Kalman: disturbance process-noise variance.
    #[serde(default)]
    pub disturbance_noise: Option<f64>,
    /// Kalman: fictitious state process-noise variance.
    #[serde(default)]
    pub state_noise: Option<f64>,
    /// Kalman: sensor-noise variance.
    #[serde(default)]
    pub sensor_noise: Option<f64>,
    /// Model parameters of this controller's internal (design) model, over the study's
    /// `[plant.internal]` (a design at another flight point: `internal = { mach = 0.5 }`).
    #[serde(default)]
    pub internal: BTreeMap<String, f64>,
    /// MPC with constraints: how the QP is evaluated (`explicit = { mode = "visited" }`).
    #[serde(default)]
    pub explicit: Option<ExplicitSection>,
}

/// `preview = true | false | "hold"`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum PreviewKey {
    /// true / false.
    On(bool),
    /// A named mode ("hold").
    Mode(String),
}

/// `explicit = { … }` on a constrained MPC controller.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExplicitSection {
    /// online | visited | enumerated.
    pub mode: String,
    /// Monte Carlo samples of the pilot run (after the nominal scenarios).
    #[serde(default)]
    pub pilot_samples: Option<i64>,
    /// Region cap.
    #[serde(default)]
    pub max_regions: Option<i64>,
    /// Θ: the visited range widened by this fraction of its span on each side.
    #[serde(default)]
    pub margin: Option<f64>,
    /// Θ bounds per θ component: a state `x`, `ref:x`, `w:channel`, `prev:input`.
    #[serde(default)]
    pub bounds: BTreeMap<String, [f64; 2]>,
    /// Uniform points of Θ at which an enumeration's coverage is measured.
    #[serde(default)]
    pub coverage_points: Option<i64>,
    /// Point location of an enumerated partition: auto | tree | sequential.
    #[serde(default)]
    pub search: Option<String>,
}

/// `[metrics]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricsSection {
    /// Metric names `<kind>:<signal>`.
    #[serde(default)]
    pub list: Vec<String>,
    /// Limits per signal for `exceedance:` metrics and figure lines: [lower, upper].
    #[serde(default)]
    pub limits: BTreeMap<String, [f64; 2]>,
    /// The unit a limit is stated in, per signal (default the signal's unit), e.g. `deg`.
    #[serde(default)]
    pub limit_units: BTreeMap<String, String>,
    /// Signals drawn in the time-history figures (default: the metrics' signals).
    #[serde(default)]
    pub plot: Option<Vec<String>>,
    /// Time-history figures end here (s); default the whole window.
    #[serde(default)]
    pub plot_until_s: Option<f64>,
    /// Worst-case figures show the whole window instead of ending at `plot_until_s`.
    #[serde(default)]
    pub worst_whole_window: Option<bool>,
    /// `limit_fraction:` counts an actuator within this fraction of its range of a limit
    /// (default 1e-3).
    #[serde(default)]
    pub limit_tolerance: Option<f64>,
}

/// `[[claim]]` / `[[criterion]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckSection {
    /// What is claimed, in words (the seed's wording).
    pub text: String,
    /// Controller name.
    pub controller: String,
    /// Metric name, or `p_fail`.
    pub metric: String,
    /// nominal | mean | min | max | p05 | p50 | p95 | p99 (default nominal).
    #[serde(default)]
    pub statistic: Option<String>,
    /// Scenario for `nominal` (default the first).
    #[serde(default)]
    pub scenario: Option<String>,
    /// Compare the ratio to this controller's same statistic.
    #[serde(default)]
    pub relative_to: Option<String>,
    /// … or to this metric (default the same).
    #[serde(default)]
    pub relative_metric: Option<String>,
    /// … or to the nominal run of this scenario (default the same).
    #[serde(default)]
    pub relative_scenario: Option<String>,
    /// One of < <= > >=.
    pub op: String,
    /// Threshold.
    pub value: f64,
    /// The unit `value` is stated in (default the quantity's unit), e.g. `deg` for an angle
    /// in rad; converted to the quantity's unit.
    #[serde(default)]
    pub unit: Option<String>,
}
