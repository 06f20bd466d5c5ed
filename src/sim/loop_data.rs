//! `LoopData`: one closed loop — a plant variant closed by one controller design — compiled
//! once into flat row-major `f64` arrays that every backend reads: the scalar reference
//! ([`crate::sim::cpu::closed_loop`]), the batched CPU kernels (which interleave lanes from
//! it) and the GPU uploader. Nothing here simulates.
//!
//! The step function these arrays serve is documented in `cpu::closed_loop`. Matrices are
//! row-major with the blocks that multiply one vector side by side, so one dot product per
//! row does the work of several small products: the plant `[A | B | Bw]` and outputs
//! `[C | D | Dw]` act on z = [x; u_plant; w]; the law's gain acts on
//! θ = [x̂; x_ref; w; u_prev]; the Kalman predictor's `[Ai | Bi | Bwi]` on [x̂; u_app; w] and
//! its measured rows of `[Ci | Di | Dwi]` on the same.

use super::cpu::closed_loop::dot_from;
use super::plan::{FrozenField, Variant};
use super::stability;
use crate::control::{Controller, Estimator, KalmanPredictor, Law, QpLaw, ThetaLayout};
use crate::linalg::ModalForm;

/// Matrices with equal row counts side by side, [M1 | M2 | …], as row-major data.
pub fn row_major(blocks: &[&nalgebra::DMatrix<f64>]) -> Vec<f64> {
    let rows = blocks.first().map_or(0, |b| b.nrows());
    (0..rows)
        .flat_map(|i| blocks.iter().flat_map(move |b| (0..b.ncols()).map(move |j| b[(i, j)])))
        .collect()
}

/// The law of a compiled loop.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopLaw {
    /// u = 0.
    Zero,
    /// u = K θ + k0, K row-major (nu × nθ).
    Affine {
        /// Gain, row-major.
        k: Vec<f64>,
        /// Constant term.
        k0: Vec<f64>,
    },
    /// A QP: the unconstrained shortcut, the explicit partition, then Clarabel on the CPU
    /// (every f64 backend; the GPU hands Clarabel's lanes to the host at the tick).
    Qp(Box<QpLaw>),
}

/// The Kalman predictor of a compiled loop (internal model, measured rows, gain), in
/// physical coordinates or, for an `Affine` or `Zero` law whose design found a trusted modal
/// form of the internal A = V Λ V⁻¹ ([`crate::linalg::modal_form`]), in modal coordinates
/// x̂_m = V⁻¹ x̂: `[Λ | V⁻¹Bi | V⁻¹Bwi]`, the measured rows of `[Ci V | Di | Dwi]`, gain V⁻¹L,
/// and the law's gain on x̂ becomes K_x V. The same predictor up to rounding (a similarity;
/// ‖V‖_F ‖V⁻¹‖_F ≤ 1e6 and the residual is checked at design), with Λ exactly
/// zero outside its small diagonal blocks, which the kernels leave out: on `transport_gla` the
/// predictor's state matrix keeps 96 of its 1600 entries. A QP law keeps physical
/// coordinates: its θ is the design's.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopKalman {
    /// Indices of the measured outputs.
    pub measured: Vec<usize>,
    /// `[Ai | Bi | Bwi]` row-major (nx × (nx + nu + nw)).
    pub m_x: Vec<f64>,
    /// Measured rows of `[Ci | Di | Dwi]` row-major (nm × (nx + nu + nw)).
    pub m_y: Vec<f64>,
    /// Gain L row-major (nx × nm).
    pub l: Vec<f64>,
    /// In modal coordinates: V⁻¹ row-major (nx × nx), which maps the physical start to the
    /// predictor's ([`LoopKalman::start`]).
    pub to_modal: Option<Vec<f64>>,
}

impl LoopKalman {
    fn compile(kf: &KalmanPredictor, modal: Option<&ModalForm>) -> Self {
        let im = &kf.model;
        let nx = im.nx();
        let (a, b, bw, c, l) = match modal {
            None => (im.a.clone(), im.b.clone(), im.bw.clone(), im.c.clone(), kf.l.clone()),
            Some(f) => {
                let w = &f.v_inv;
                (f.lambda.clone(), w * &im.b, w * &im.bw, &im.c * &f.v, w * &kf.l)
            }
        };
        let rows = row_major(&[&c, &im.d, &im.dw]);
        let nz = nx + im.nu() + im.nw();
        let m_y = kf.measured.iter().flat_map(|&i| rows[i * nz..(i + 1) * nz].to_vec()).collect();
        LoopKalman {
            measured: kf.measured.clone(),
            m_x: row_major(&[&a, &b, &bw]),
            m_y,
            l: row_major(&[&l]),
            to_modal: modal.map(|f| row_major(&[&f.v_inv])),
        }
    }

    /// The predictor's initial state for a plant that starts at `x0` (x̂(0) = x0): `x0` in
    /// physical coordinates, V⁻¹ x0 in modal ones (the reference's dot products, so every
    /// backend starts from the same bits).
    pub fn start(&self, x0: &[f64]) -> Vec<f64> {
        match &self.to_modal {
            None => x0.to_vec(),
            Some(w) => w.chunks_exact(x0.len()).map(|row| dot_from(0.0, row, x0)).collect(),
        }
    }
}

/// One compiled closed loop.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopData {
    /// States.
    pub nx: usize,
    /// Control inputs.
    pub nu: usize,
    /// Disturbance channels.
    pub nw: usize,
    /// Outputs.
    pub ny: usize,
    /// Actuators.
    pub na: usize,
    /// Controller period in simulation steps.
    pub period_steps: usize,
    /// The law's θ layout: its preview block and committed moves (du), if any.
    pub layout: ThetaLayout,
    /// Transport delay of this loop (simulation steps): the controller's own or the study's.
    pub delay_steps: usize,
    /// Beyond a station's lead the preview holds the last measured gust (else zero).
    pub preview_hold: bool,
    /// Plant `[A | B | Bw]`, row-major (nx × (nx + nu + nw)).
    pub m_x: Vec<f64>,
    /// Outputs `[C | D | Dw]`, row-major (ny × (nx + nu + nw)).
    pub m_y: Vec<f64>,
    /// The law.
    pub law: LoopLaw,
    /// The estimator (None: full state).
    pub kalman: Option<LoopKalman>,
    /// The controller's allocation: actuator demand per command (na × nu, row-major) …
    pub alloc: Vec<f64>,
    /// … plus its (nominal) trim (na).
    pub alloc_trim: Vec<f64>,
    /// The position limits the controller was designed with (`cmd:limit_excess`).
    pub design_lower: Vec<f64>,
    /// Upper design limits.
    pub design_upper: Vec<f64>,
    /// The variant's position limits (absolute, ±∞ for none).
    pub lower: Vec<f64>,
    /// Upper limits.
    pub upper: Vec<f64>,
    /// The variant's rate limits (units per second, +∞ for none).
    pub rate_per_s: Vec<f64>,
    /// Whether the variant has a mixer (applied inputs are mapped back from the actuators).
    pub mixer: bool,
    /// The variant's input per actuator deviation (nu × na, row-major).
    pub back: Vec<f64>,
    /// The variant's actuator trim (na).
    pub trim: Vec<f64>,
    /// Disturbance channels driven by a state reference: (state, channel).
    pub reference_inputs: Vec<(usize, usize)>,
    /// The variant's airspeed and gust stations (where a study's gust acts).
    pub field: FrozenField,
    /// Spectral radius of the linear(ised) loop over one controller period (monodromy; the
    /// unconstrained law for QP laws, limiters ignored).
    pub rho: f64,
}

impl LoopData {
    /// Compiles `variant` closed by `controller` in a simulation with `simulation_delay` steps
    /// of transport delay (the controller's own delay, when it has one, instead).
    pub fn compile(variant: &Variant, controller: &Controller, simulation_delay: usize) -> Self {
        let delay_steps = controller.loop_delay(simulation_delay);
        let p = &variant.plant;
        let act = &variant.actuation;
        // The predictor runs in modal coordinates under an affine (or zero) law; a QP law's θ is
        // its design's.
        let modal = match (&controller.estimator, &controller.law) {
            (Estimator::Kalman(kf), Law::Affine(_) | Law::Zero) => kf.modal.as_ref(),
            _ => None,
        };
        let law = match &controller.law {
            Law::Zero => LoopLaw::Zero,
            Law::Affine(l) => {
                let mut k = l.k.clone();
                if let Some(f) = modal {
                    let nx = f.v.nrows();
                    let kx = k.columns(0, nx) * &f.v;
                    k.columns_mut(0, nx).copy_from(&kx);
                }
                // A zero constant is stored as +0 (never −0): the batched kernels leave out terms
                // that are ±0, which is exact only for folds that do not start from −0.
                LoopLaw::Affine { k: row_major(&[&k]), k0: l.k0.iter().map(|&v| v + 0.0).collect() }
            }
            Law::Qp(q) => LoopLaw::Qp(Box::new(q.clone())),
        };
        let kalman = match &controller.estimator {
            Estimator::FullState => None,
            Estimator::Kalman(kf) => Some(LoopKalman::compile(kf, modal)),
        };
        LoopData {
            nx: p.nx(),
            nu: p.nu(),
            nw: p.nw(),
            ny: p.ny(),
            na: act.len(),
            period_steps: controller.period_steps,
            layout: controller.layout,
            delay_steps,
            preview_hold: controller.preview_hold,
            m_x: row_major(&[&p.a, &p.b, &p.bw]),
            m_y: row_major(&[&p.c, &p.d, &p.dw]),
            law,
            kalman,
            alloc: row_major(&[&controller.actuation.to_actuator]),
            alloc_trim: controller.actuation.trim.iter().copied().collect(),
            design_lower: controller.actuation.lower.clone(),
            design_upper: controller.actuation.upper.clone(),
            lower: act.lower.clone(),
            upper: act.upper.clone(),
            rate_per_s: act.rate_limit_per_s.clone(),
            mixer: act.mixer,
            back: row_major(&[&act.to_input]),
            trim: act.trim.iter().copied().collect(),
            reference_inputs: variant.reference_inputs.clone(),
            field: variant.field.clone(),
            rho: stability::spectral_radius(variant, controller, simulation_delay),
        }
    }

    /// Floating-point operations per simulation step, counting a multiply-add as two (the
    /// convention of GFLOP/s figures) and only the nonzero entries (the kernels leave exact
    /// zeros out): the plant and outputs every step, the estimator and allocation once per
    /// controller period, the law once per solve. Limiters and metrics are not counted.
    pub fn flops_per_step(&self) -> f64 {
        let nnz = |m: &[f64]| 2.0 * m.iter().filter(|&&v| v != 0.0).count() as f64;
        let plant = nnz(&self.m_x) + nnz(&self.m_y);
        let law = match &self.law {
            LoopLaw::Affine { k, .. } => nnz(k),
            _ => 0.0,
        };
        let kalman = self.kalman.as_ref().map_or(0.0, |k| nnz(&k.m_x) + nnz(&k.m_y) + nnz(&k.l));
        let alloc = nnz(&self.alloc) + if self.mixer { nnz(&self.back) } else { 0.0 };
        // The law runs once per solve (every du periods under delay compensation).
        let periods = self.period_steps.max(1) as f64;
        plant + law / (periods * self.layout.moves() as f64) + (kalman + alloc) / periods
    }

    /// Whether the law is a QP (solved online by Clarabel on the CPU).
    pub fn is_qp(&self) -> bool {
        matches!(self.law, LoopLaw::Qp(_))
    }

    /// Heap bytes held (memory estimates).
    pub fn heap_bytes(&self) -> usize {
        let v = |x: &Vec<f64>| 8 * x.capacity();
        let law = match &self.law {
            LoopLaw::Zero => 0,
            LoopLaw::Affine { k, k0 } => v(k) + v(k0),
            LoopLaw::Qp(q) => 8 * (q.h.len() + q.f.len() + q.g.len() + q.w.len() + q.s.len()),
        };
        let kal = self
            .kalman
            .as_ref()
            .map_or(0, |k| v(&k.m_x) + v(&k.m_y) + v(&k.l) + k.to_modal.as_ref().map_or(0, v));
        v(&self.m_x) + v(&self.m_y) + law + kal + v(&self.alloc) + v(&self.back) + 8 * 8 * self.na
    }
}
