//! Signals a metric can read (outputs, applied inputs, raw commands, actuators) and the
//! metric specifications evaluated on them.
//!
//! Signal vector per step, in this order: the model outputs; the applied inputs `<input>`
//! (after limits and delay); the law's raw commands `cmd:<input>`; with a mixer, the applied
//! actuator values `<actuator>` and the commanded ones `cmd:<actuator>` (absolute units),
//! then their extremes over the actuators `actuator_max`, `actuator_min`,
//! `cmd:actuator_max`, `cmd:actuator_min`; last, always, `cmd:limit_excess`: how far the
//! commanded actuators are outside the position limits *the controller was designed with*
//! (max over actuators of max(lower − a, a − upper, 0), actuator units; 0 when every command
//! is within them). Clipping by the plant variant's true limits shows in
//! `saturation_fraction:`.

use crate::model::Plant;

/// Names of all signals of a plant, in signal-vector order.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalSet {
    /// All names.
    pub names: Vec<String>,
    /// Number of outputs (the first block).
    pub outputs: usize,
    /// Number of inputs.
    pub inputs: usize,
    /// Number of actuators listed (0 without a mixer).
    pub actuators: usize,
}

impl SignalSet {
    /// The signals of `plant`.
    pub fn of(plant: &Plant) -> Self {
        let m = &plant.model;
        let mut names: Vec<String> = m.outputs.clone();
        names.extend(m.inputs.iter().cloned());
        names.extend(m.inputs.iter().map(|n| format!("cmd:{n}")));
        let actuators = if plant.actuation.mixer { plant.actuation.len() } else { 0 };
        if actuators > 0 {
            names.extend(plant.actuation.names.iter().cloned());
            names.extend(plant.actuation.names.iter().map(|n| format!("cmd:{n}")));
            names.extend(
                ["actuator_max", "actuator_min", "cmd:actuator_max", "cmd:actuator_min"]
                    .iter()
                    .map(|s| s.to_string()),
            );
        }
        names.push("cmd:limit_excess".into());
        SignalSet { names, outputs: m.ny(), inputs: m.nu(), actuators }
    }
    /// Number of signals.
    pub fn len(&self) -> usize {
        self.names.len()
    }
    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
    /// Index of a signal by name.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
    /// Offset of the applied inputs.
    pub fn input_offset(&self) -> usize {
        self.outputs
    }
    /// Offset of the raw commands.
    pub fn cmd_offset(&self) -> usize {
        self.outputs + self.inputs
    }
    /// Offset of the applied actuators.
    pub fn actuator_offset(&self) -> usize {
        self.outputs + 2 * self.inputs
    }
    /// Offset of the actuator extremes (mixer only): max, min, cmd max, cmd min.
    pub fn extremes_offset(&self) -> usize {
        self.outputs + 2 * self.inputs + 2 * self.actuators
    }
    /// Index of `cmd:limit_excess` (the last signal).
    pub fn excess_index(&self) -> usize {
        self.names.len() - 1
    }
    /// Whether signal `i` is an output (has a reference through C x_ref).
    pub fn is_output(&self, i: usize) -> bool {
        i < self.outputs
    }
    /// For an applied input or actuator signal, the limiter channel it reports saturation of:
    /// `Input(j)` or `Actuator(j)`; None for other signals.
    pub fn limiter_channel(&self, i: usize) -> Option<LimiterChannel> {
        let io = self.input_offset();
        let ao = self.actuator_offset();
        if (io..io + self.inputs).contains(&i) {
            Some(LimiterChannel::Input(i - io))
        } else if self.actuators > 0 && (ao..ao + self.actuators).contains(&i) {
            Some(LimiterChannel::Actuator(i - ao))
        } else {
            None
        }
    }
}

/// What a saturation fraction counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimiterChannel {
    /// An input (with a mixer: any actuator limited).
    Input(usize),
    /// One actuator.
    Actuator(usize),
}

/// What a metric computes over the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MetricKind {
    /// max |s|.
    Peak,
    /// √(mean s²).
    Rms,
    /// max s.
    Max,
    /// min s.
    Min,
    /// Time (s) of the peak |s|.
    PeakTime,
    /// Excursion beyond the final reference in the direction of the step (signal units);
    /// for a zero step, the peak |s − ref|. Outputs only.
    Overshoot,
    /// Time after which |s − ref| stays within 2% of the step (or of the peak error for a
    /// zero step); NaN if it never settles within the window. Outputs only.
    SettlingTime,
    /// Fraction of steps in which the limiter clipped this input/actuator.
    SaturationFraction,
    /// Fraction of steps in which the applied input/actuator was at a position limit
    /// (within the plan's `limit_tolerance`), whoever enforced it: limiter or QP.
    LimitFraction,
    /// Fraction of steps in which s is outside the study's limits for it.
    Exceedance,
    /// 100 (1 − peak/peak_open_loop), same sample.
    ReductionPeak,
    /// 100 (1 − rms/rms_open_loop), same sample.
    ReductionRms,
}

impl MetricKind {
    /// Parses the prefix of a metric name.
    pub fn parse(prefix: &str) -> Option<Self> {
        Some(match prefix {
            "peak" => MetricKind::Peak,
            "rms" => MetricKind::Rms,
            "max" => MetricKind::Max,
            "min" => MetricKind::Min,
            "peak_time" => MetricKind::PeakTime,
            "overshoot" => MetricKind::Overshoot,
            "settling_time" => MetricKind::SettlingTime,
            "saturation_fraction" => MetricKind::SaturationFraction,
            "limit_fraction" => MetricKind::LimitFraction,
            "exceedance" => MetricKind::Exceedance,
            "reduction_peak" => MetricKind::ReductionPeak,
            "reduction_rms" => MetricKind::ReductionRms,
            _ => return None,
        })
    }
    /// All prefixes, for error messages.
    pub const PREFIXES: &'static [&'static str] = &[
        "peak",
        "rms",
        "max",
        "min",
        "peak_time",
        "overshoot",
        "settling_time",
        "saturation_fraction",
        "limit_fraction",
        "exceedance",
        "reduction_peak",
        "reduction_rms",
    ];
    /// Whether a larger value is worse (reductions: a smaller value is worse).
    pub fn larger_is_worse(&self) -> bool {
        !matches!(self, MetricKind::ReductionPeak | MetricKind::ReductionRms | MetricKind::Min)
    }
}

/// One metric: `<kind>:<signal>`.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricSpec {
    /// Full name, e.g. `peak:cmd:de`.
    pub name: String,
    /// Kind.
    pub kind: MetricKind,
    /// Signal index.
    pub signal: usize,
    /// Limits for `Exceedance` (lower, upper).
    pub limits: Option<(f64, f64)>,
}
