//! Plan compilation: a validated study, its designs and its drawn parameter samples become
//! a [`Plan`] whose [`StudySource`] builds each plant variant (and, with `acts_on = "both"`,
//! its redesigned controllers) and each scenario instance only when a backend asks for it.
//! Nothing is simulated here.

use std::sync::Arc;

use nalgebra::DVector;

use crate::control::{self, Controller, ControllerSpec};
use crate::model::gust::{GustDesign, OneMinusCosine};
use crate::sim::plan::FrozenField;
use crate::sim::{
    ControllerSet, FixedSource, GustInput, MetricSpec, Plan, ReferenceStep, Sample, SampleSource,
    Scenario, SensorNoise, SimError, TurbulenceInput, Variant,
};
use crate::study::{ActsOn, ScenarioSpec, Study, UncertainTarget};

/// Stream of the nominal runs' turbulence realisation (Monte Carlo samples use their
/// parameter-sample index).
pub const NOMINAL_STREAM: u64 = u64::MAX;

/// One instance of a scenario: the study's spec with a gust gradient (sampled, or the
/// spec's) and the turbulence noise stream.
pub fn scenario_instance(
    study: &Study,
    spec: &ScenarioSpec,
    gust_gradient: Option<f64>,
    seed: u64,
    stream: u64,
) -> Result<Scenario, crate::Error> {
    let nx = study.nominal_plant.model.nx();
    let mut x0 = DVector::zeros(nx);
    for &(i, v) in &spec.initial {
        x0[i] = v;
    }
    let gust = match &spec.gust {
        None => None,
        Some(g) => {
            let h = gust_gradient.unwrap_or(g.gradient_m);
            let amplitude = match g.amplitude_m_s {
                Some(a) => a,
                None => GustDesign::new(g.altitude_m).design_amplitude_tas(h).map_err(|e| {
                    crate::study::StudyError::Invalid {
                        file: study.file.clone(),
                        key: format!("scenario.{}.gust", spec.name),
                        line: None,
                        message: e,
                    }
                })?,
            };
            Some(GustInput {
                channel: g.channel,
                gust: OneMinusCosine { gradient_m: h, amplitude_m_s: amplitude },
                airspeed_m_s: g.airspeed_m_s,
                start_s: g.start_s,
            })
        }
    };
    Ok(Scenario {
        name: spec.name.clone(),
        x0,
        reference: spec
            .steps
            .iter()
            .map(|&(time_s, state, value)| ReferenceStep { time_s, state, value })
            .collect(),
        gust,
        turbulence: spec.turbulence.map(|t| TurbulenceInput {
            channel: t.channel,
            filter: t.filter,
            airspeed_m_s: t.airspeed_m_s,
            quiet_start: t.quiet_start,
            seed,
            stream,
        }),
        sensor_noise: (!spec.sensor_noise.is_empty()).then(|| SensorNoise {
            std: spec.sensor_noise.clone(),
            seed,
            stream,
        }),
    })
}

/// Designs every controller of `specs` on the study's plant at parameters `internal`, or, for
/// a controller with its own internal-model parameters (`Study::design_overrides`), at
/// `internal` with those set.
pub fn design_all(
    specs: &[ControllerSpec],
    study: &Study,
    internal: &[f64],
) -> Result<Vec<Arc<Controller>>, crate::Error> {
    let plant = study.plant(internal)?;
    specs
        .iter()
        .map(|s| {
            let design = match study.design_overrides.get(&s.name) {
                None => control::design(s, &plant, study.sim.dt_s)?,
                Some(over) => {
                    let mut params = internal.to_vec();
                    for &(i, v) in over {
                        params[i] = v;
                    }
                    control::design(s, &study.plant(&params)?, study.sim.dt_s)?
                }
            };
            Ok(Arc::new(design))
        })
        .collect()
}

/// The plant variant at `params`, closed with `designs`.
pub fn make_variant(
    study: &Study,
    params: Vec<f64>,
    designs: Vec<Arc<Controller>>,
) -> Result<Variant, crate::Error> {
    let plant = study.plant(&params)?;
    let discrete = plant.model.discretise(study.sim.dt_s)?;
    let field = FrozenField::of(&plant);
    Ok(Variant {
        params,
        plant: discrete,
        actuation: plant.actuation,
        reference_inputs: plant.reference_inputs,
        field,
        designs,
    })
}

/// The Monte Carlo samples of a study: parameter sample i × Monte Carlo scenario j is
/// sample i·(scenarios) + j. The plant variant of sample s is the first parameter sample of
/// its draw with the same model parameters (the rows of one draw differ only in their grid
/// values, and a grid that changes no model parameter — the gust gradient — keeps the
/// plant), or the nominal plant when no plant parameter is uncertain.
pub struct StudySource {
    study: Arc<Study>,
    specs: Vec<ControllerSpec>,
    nominal: Vec<Arc<Controller>>,
    params: Arc<Vec<Vec<f64>>>,
    mc: Vec<ScenarioSpec>,
    /// Built once when no sample changes them (no sampled gust gradient, turbulence or sensor
    /// noise).
    shared: Vec<Option<Arc<Scenario>>>,
    seed: u64,
    plant_varies: bool,
    redesign: bool,
    gust: Option<usize>,
    /// Grid cells per draw (1 without grids): parameter samples i and i + 1 are one draw
    /// unless i + 1 is a multiple of it.
    cells: usize,
}

impl StudySource {
    /// The source of `study`'s Monte Carlo with controllers `specs` (designed nominally as
    /// `nominal`) over the uncertain values `params` (one row per parameter sample).
    pub fn new(
        study: Arc<Study>,
        specs: Vec<ControllerSpec>,
        nominal: Vec<Arc<Controller>>,
        params: Arc<Vec<Vec<f64>>>,
        seed: u64,
    ) -> Result<Self, crate::Error> {
        let plant_varies =
            study.uncertain.iter().any(|u| matches!(u.target, UncertainTarget::Param(_)));
        let redesign = study.uncertain.iter().any(|u| u.acts_on == ActsOn::Both);
        let gust = study.uncertain.iter().position(|u| u.target == UncertainTarget::GustGradient);
        let cells = study.grid_cells();
        let mc: Vec<ScenarioSpec> =
            study.scenarios.iter().filter(|s| s.monte_carlo).cloned().collect();
        let shared = mc
            .iter()
            .map(|spec| {
                // Noise draws a new realisation per sample: never shared.
                if gust.is_some() || spec.turbulence.is_some() || !spec.sensor_noise.is_empty() {
                    Ok(None)
                } else {
                    scenario_instance(&study, spec, None, seed, 0).map(|s| Some(Arc::new(s)))
                }
            })
            .collect::<Result<_, crate::Error>>()?;
        Ok(StudySource {
            study,
            specs,
            nominal,
            params,
            mc,
            shared,
            seed,
            plant_varies,
            redesign,
            gust,
            cells,
        })
    }

    /// The model parameters of parameter sample `values`: of the true plant, or of the
    /// controllers' internal model (which sees only `acts_on = "both"` parameters).
    fn model_params(&self, values: &[f64], internal: bool) -> Vec<f64> {
        let s = &self.study;
        let mut p = if internal { s.internal.clone() } else { s.nominal.clone() };
        for (u, v) in s.uncertain.iter().zip(values) {
            if let UncertainTarget::Param(i) = u.target
                && (!internal || u.acts_on == ActsOn::Both)
            {
                p[i] = *v;
            }
        }
        p
    }

    /// Number of Monte Carlo scenarios per parameter sample.
    pub fn scenarios_per_sample(&self) -> usize {
        self.mc.len()
    }

    /// Whether parameter samples `a` and `b` give the same plant and designs: every
    /// uncertain model parameter equal, bit for bit.
    fn same_plant(&self, a: usize, b: usize) -> bool {
        self.study.uncertain.iter().enumerate().all(|(k, u)| {
            !matches!(u.target, UncertainTarget::Param(_))
                || self.params[a][k].to_bits() == self.params[b][k].to_bits()
        })
    }
}

fn sample_error(sample: usize, e: crate::Error) -> SimError {
    SimError::Sample { sample, message: e.to_string() }
}

impl SampleSource for StudySource {
    fn samples(&self) -> usize {
        self.params.len() * self.mc.len()
    }

    fn variant_of(&self, sample: usize) -> usize {
        if !self.plant_varies {
            return 0;
        }
        let mut row = sample / self.mc.len();
        while !row.is_multiple_of(self.cells) && self.same_plant(row - 1, row) {
            row -= 1;
        }
        row
    }

    fn variant(&self, index: usize) -> Result<Variant, SimError> {
        if !self.plant_varies {
            return make_variant(&self.study, self.study.nominal.clone(), self.nominal.clone())
                .map_err(|e| sample_error(0, e));
        }
        let values = &self.params[index];
        let first = index * self.mc.len();
        let designs = if self.redesign {
            design_all(&self.specs, &self.study, &self.model_params(values, true))
                .map_err(|e| sample_error(first, e))?
        } else {
            self.nominal.clone()
        };
        make_variant(&self.study, self.model_params(values, false), designs)
            .map_err(|e| sample_error(first, e))
    }

    fn scenario(&self, sample: usize) -> Result<Arc<Scenario>, SimError> {
        let (i, j) = (sample / self.mc.len(), sample % self.mc.len());
        if let Some(s) = &self.shared[j] {
            return Ok(s.clone());
        }
        let gradient = self.gust.map(|g| self.params[i][g]);
        scenario_instance(&self.study, &self.mc[j], gradient, self.seed, i as u64)
            .map(Arc::new)
            .map_err(|e| sample_error(sample, e))
    }
    fn sensor_noise(&self) -> bool {
        self.mc.iter().any(|s| !s.sensor_noise.is_empty())
    }
}

/// The Monte Carlo plan of `study`.
pub fn monte_carlo_plan(
    study: &Arc<Study>,
    specs: &[ControllerSpec],
    nominal: &[Arc<Controller>],
    metrics: &[MetricSpec],
    params: Arc<Vec<Vec<f64>>>,
    seed: u64,
) -> Result<Plan, crate::Error> {
    let source = StudySource::new(study.clone(), specs.to_vec(), nominal.to_vec(), params, seed)?;
    Ok(Plan {
        settings: study.sim.clone(),
        source: Arc::new(source),
        controllers: controller_sets(nominal),
        signals: study.signals.clone(),
        metrics: metrics.to_vec(),
    })
}

/// The nominal plan: the nominal plant under every scenario of the study (sample j is
/// scenario j), turbulence from the nominal stream.
pub fn nominal_plan(
    study: &Study,
    nominal: &[Arc<Controller>],
    metrics: &[MetricSpec],
    seed: u64,
) -> Result<Plan, crate::Error> {
    let variant = make_variant(study, study.nominal.clone(), nominal.to_vec())?;
    let scenarios = study
        .scenarios
        .iter()
        .map(|s| scenario_instance(study, s, None, seed, NOMINAL_STREAM).map(Arc::new))
        .collect::<Result<Vec<_>, _>>()?;
    let samples = (0..scenarios.len()).map(|j| Sample { variant: 0, scenario: j }).collect();
    Ok(Plan::fixed(
        study.sim.clone(),
        FixedSource { variants: vec![variant], scenarios, samples },
        controller_sets(nominal),
        study.signals.clone(),
        metrics.to_vec(),
    ))
}

fn controller_sets(nominal: &[Arc<Controller>]) -> Vec<ControllerSet> {
    nominal.iter().map(|d| ControllerSet { name: d.name.clone(), nominal: d.clone() }).collect()
}
