//! What a run holds in memory, estimated from the real sizes of the things it builds (one
//! variant, the designs, the scenario instances, the outcomes, the bounded figure histories
//! and the rendered files), for `squall check`. The run itself measures its peak (run.json).

use std::mem::size_of;
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use super::plan::{NOMINAL_STREAM, make_variant, scenario_instance};
use super::{PlanSize, with_open_loop};
use crate::control::{Controller, Estimator, Law};
use crate::model::{Actuation, StateSpace};
use crate::sim::trajectory::MAX_POINTS;
use crate::sim::{LoopData, SampleOutcome, Scenario, Variant};
use crate::study::{ActsOn, Study, UncertainTarget};

fn mat(m: &DMatrix<f64>) -> u64 {
    8 * m.len() as u64 + size_of::<DMatrix<f64>>() as u64
}

fn vec(v: &DVector<f64>) -> u64 {
    8 * v.len() as u64 + size_of::<DVector<f64>>() as u64
}

fn names(v: &[String]) -> u64 {
    v.iter().map(|s| s.capacity() as u64 + 24).sum::<u64>() + 24
}

fn state_space(s: &StateSpace) -> u64 {
    [&s.a, &s.b, &s.bw, &s.c, &s.d, &s.dw].iter().map(|m| mat(m)).sum::<u64>()
        + names(&s.states)
        + names(&s.inputs)
        + names(&s.disturbances)
        + names(&s.outputs)
}

fn actuation(a: &Actuation) -> u64 {
    mat(&a.to_actuator) + mat(&a.to_input) + vec(&a.trim) + names(&a.names) + 24 * a.len() as u64
}

fn variant(v: &Variant) -> u64 {
    size_of::<Variant>() as u64
        + 8 * v.params.len() as u64
        + state_space(&v.plant)
        + actuation(&v.actuation)
        + 16 * v.reference_inputs.len() as u64
}

fn controller(c: &Controller) -> u64 {
    let law = match &c.law {
        Law::Zero => 0,
        Law::Affine(l) => mat(&l.k) + vec(&l.k0),
        Law::Qp(q) => {
            mat(&q.h)
                + mat(&q.f)
                + mat(&q.g)
                + vec(&q.w)
                + mat(&q.s)
                + mat(&q.unconstrained.k)
                + vec(&q.unconstrained.k0)
        }
    };
    let est = match &c.estimator {
        Estimator::FullState => 0,
        Estimator::Kalman(k) => {
            state_space(&k.model)
                + mat(&k.l)
                + k.modal.as_ref().map_or(0, |f| mat(&f.v) + mat(&f.v_inv) + mat(&f.lambda))
        }
    };
    size_of::<Controller>() as u64
        + law
        + est
        + state_space(&c.internal)
        + actuation(&c.actuation)
        + c.state_gain.as_ref().map_or(0, mat)
}

fn scenario(s: &Scenario) -> u64 {
    size_of::<Scenario>() as u64
        + vec(&s.x0)
        + s.name.capacity() as u64
        + 32 * s.reference.len() as u64
}

/// Bytes a run of `study` of `size` holds at its peak, by item.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryEstimate {
    /// (what, bytes).
    pub items: Vec<(String, u64)>,
}

impl MemoryEstimate {
    /// Sum of the items.
    pub fn total(&self) -> u64 {
        self.items.iter().map(|(_, b)| b).sum()
    }
}

/// Estimates the memory of a run from the sizes of one nominal variant, the nominal designs
/// `designs` and one scenario instance.
pub fn estimate(
    study: &Study,
    size: &PlanSize,
    designs: &[Arc<Controller>],
) -> Result<MemoryEstimate, crate::Error> {
    let (_, metrics) = with_open_loop(study);
    let one = make_variant(study, study.nominal.clone(), designs.to_vec())?;
    let plant_varies =
        study.uncertain.iter().any(|u| matches!(u.target, UncertainTarget::Param(_)));
    let redesign = study.uncertain.iter().any(|u| u.acts_on == ActsOn::Both);
    let per_sample_scenarios =
        study.uncertain.iter().any(|u| u.target == UncertainTarget::GustGradient)
            || study.scenarios.iter().any(|s| s.turbulence.is_some());
    // Variants are built per block of samples as the backend streams them: at most one
    // block per worker thread is alive at a time, with one compiled loop per controller.
    let in_flight = (rayon::current_num_threads() * crate::sim::cpu::BLOCK_SAMPLES) as u64;
    let variants = if plant_varies { (size.parameter_samples as u64).min(in_flight) } else { 1 };
    let sc =
        scenario(&scenario_instance(study, &study.scenarios[0], None, study.seed, NOMINAL_STREAM)?);
    let scenarios =
        if per_sample_scenarios { size.samples as u64 } else { study.scenarios.len() as u64 };
    let design_bytes: u64 = designs.iter().map(|d| controller(d)).sum();
    let runs = (size.samples * size.controllers) as u64;
    let params = study.uncertain.len() as u64;
    let signals = study.signals.len() as u64;
    let plot_steps = ((study.plot_until_s / study.sim.dt_s) as u64 + 1).min(size.steps as u64);
    let worst_steps = if study.worst_whole_window { size.steps as u64 } else { plot_steps };
    let points = |steps: u64| steps.min(MAX_POINTS as u64);
    let histories =
        study.scenarios.len() as u64 * size.controllers as u64 * signals * points(plot_steps)
            + size.controllers as u64 * (metrics.len() as u64 + 1) * signals * points(worst_steps);
    // samples.csv: about 20 characters per numeric cell; each figure's SVG about 12 bytes
    // per drawn point.
    let cells = (size.samples * size.controllers) as u64 * (params + metrics.len() as u64 + 10);
    let figures = histories * 12 + metrics.len() as u64 * 64 * 1024;
    Ok(MemoryEstimate {
        items: vec![
            (
                "plant variants and compiled loops in flight".into(),
                variants
                    * (variant(&one)
                        + designs
                            .iter()
                            .map(|d| {
                                LoopData::compile(&one, d, study.sim.delay_steps).heap_bytes()
                                    as u64
                            })
                            .sum::<u64>()),
            ),
            (
                "controller designs".into(),
                if redesign { (variants + 1) * design_bytes } else { design_bytes },
            ),
            ("scenario instances".into(), scenarios * sc),
            ("sample parameters".into(), size.samples as u64 * (8 * params + 24) * 2),
            (
                "per-sample outcomes".into(),
                runs * (size_of::<SampleOutcome>() as u64 + 8 * metrics.len() as u64),
            ),
            ("statistics (one metric at a time)".into(), 16 * size.samples as u64),
            ("figure histories".into(), 16 * histories),
            ("rendered files".into(), 20 * cells + figures),
        ],
    })
}
