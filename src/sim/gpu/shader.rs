//! The WGSL sources (embedded from `shaders/` with `include_str!`) and how a kernel's module
//! is composed from them for one precision.
//!
//! Naming: `shaders/lti_step.wgsl` ⇄ [`LTI_STEP_WGSL`] ⇄ label and entry point `"lti_step"`.
//! WGSL has no include: a module is `alias real = f32;` (or `f64`) + [`COMMON_WGSL`] + the
//! kernel, so each kernel has one source for both precisions.

use crate::sim::Precision;
use crate::sim::gpu::GpuError;
use crate::sim::gpu::context::{Binding, GpuContext, GpuKernel, KernelSpec};

/// `shaders/common.wgsl`: shared constants, structs and helpers.
pub const COMMON_WGSL: &str = include_str!("../../../shaders/common.wgsl");
/// `shaders/lti_step.wgsl`: batched open-loop LTI propagation.
pub const LTI_STEP_WGSL: &str = include_str!("../../../shaders/lti_step.wgsl");
/// `shaders/closed_loop.wgsl`: the closed loop of a `Zero`, `Affine` or `Qp` law.
pub const CLOSED_LOOP_WGSL: &str = include_str!("../../../shaders/closed_loop.wgsl");
/// `shaders/explicit_eval.wgsl`: point location and evaluation of an explicit MPC law.
pub const EXPLICIT_EVAL_WGSL: &str = include_str!("../../../shaders/explicit_eval.wgsl");
/// `shaders/normal_f32.wgsl`: `normal_from_words` of the f32 kernels.
pub const NORMAL_F32_WGSL: &str = include_str!("../../../shaders/normal_f32.wgsl");
/// `shaders/normal_f64.wgsl`: `normal_from_words` of the f64 kernels.
pub const NORMAL_F64_WGSL: &str = include_str!("../../../shaders/normal_f64.wgsl");

/// Invocations per workgroup (`WORKGROUP_SIZE` in `common.wgsl`; checked by a test).
pub const WORKGROUP_SIZE: u32 = 64;
/// Largest state dimension of the kernels (`MAX_STATES` in `common.wgsl`; checked by a test):
/// the LTI kernel's private arrays and the closed loop's limit (`GpuBackend::supports` refuses
/// a larger loop with `Unsupported::StateDimension`).
pub const MAX_STATES: usize = 128;
/// Largest number of outputs with on-device metrics (`MAX_OUTPUTS`; checked by a test).
pub const MAX_OUTPUTS: usize = 8;

/// A compute kernel of `shaders/`: one file, one entry point of the same name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// `lti_step.wgsl`.
    LtiStep,
    /// `closed_loop.wgsl` (with `normal_f32.wgsl` or `normal_f64.wgsl` before it).
    ClosedLoop,
    /// `explicit_eval.wgsl`.
    ExplicitEval,
}

impl Kernel {
    /// Every kernel (the validation test walks them all).
    pub const ALL: [Kernel; 3] = [Kernel::LtiStep, Kernel::ClosedLoop, Kernel::ExplicitEval];

    /// Compiles this kernel for `precision` on `ctx` (f64 needs `SHADER_F64`).
    pub fn compile(self, ctx: &GpuContext, precision: Precision) -> Result<GpuKernel, GpuError> {
        if precision == Precision::F64 && !ctx.supports_f64() {
            return Err(GpuError::NoF64 { adapter: ctx.adapter().name.clone() });
        }
        let source = self.module(precision);
        ctx.create_kernel(&KernelSpec {
            label: self.label(),
            source: &source,
            entry_point: self.label(),
            bindings: self.bindings(),
        })
    }

    /// Label of its pipeline and name of its entry point.
    pub fn label(self) -> &'static str {
        match self {
            Kernel::LtiStep => "lti_step",
            Kernel::ClosedLoop => "closed_loop",
            Kernel::ExplicitEval => "explicit_eval",
        }
    }

    /// Its bind group 0, binding by binding: the explicit layout the host creates (a test
    /// checks it against the shader's globals).
    pub fn bindings(self) -> &'static [Binding] {
        use Binding::{ReadOnlyStorage as R, Storage as W, Uniform as U};
        match self {
            // params, a, b, c, w, state, acc
            Kernel::LtiStep => &[U, R, R, R, R, W, W],
            // params, words, reals, state, istate, gather, gtheta, answers
            Kernel::ClosedLoop => &[U, R, R, W, W, W, W, R],
            // params, row_start, rows, laws, bounds, theta, region, u
            Kernel::ExplicitEval => &[U, R, R, R, R, R, W, W],
        }
    }

    /// Its WGSL file's text.
    pub fn source(self) -> &'static str {
        match self {
            Kernel::LtiStep => LTI_STEP_WGSL,
            Kernel::ClosedLoop => CLOSED_LOOP_WGSL,
            Kernel::ExplicitEval => EXPLICIT_EVAL_WGSL,
        }
    }

    /// The complete module for `precision`: the precision prelude, `common.wgsl`, the
    /// precision's normal transform where the kernel draws noise, the kernel.
    pub fn module(self, precision: Precision) -> String {
        match self {
            Kernel::LtiStep | Kernel::ExplicitEval => compose(precision, self.source()),
            Kernel::ClosedLoop => {
                compose(precision, &format!("{}\n{}", normal_source(precision), self.source()))
            }
        }
    }
}

/// `normal_from_words` for `precision` (`normal_f32.wgsl` or `normal_f64.wgsl`).
pub fn normal_source(precision: Precision) -> &'static str {
    match precision {
        Precision::F32 => NORMAL_F32_WGSL,
        Precision::F64 => NORMAL_F64_WGSL,
    }
}

/// WGSL name of the element type of `precision`.
pub fn real_type(precision: Precision) -> &'static str {
    match precision {
        Precision::F32 => "f32",
        Precision::F64 => "f64",
    }
}

/// `alias real = …;` + [`COMMON_WGSL`] + `kernel_source`: a module for `precision`. Public so
/// that kernels outside [`Kernel`] (and tests) go through the same composition.
pub fn compose(precision: Precision, kernel_source: &str) -> String {
    // The limiter's clip tolerance per unit magnitude: CLIP_ULPS ulps of `real` (a power of
    // two, exact in both types).
    let eps = match precision {
        Precision::F32 => f64::from(f32::EPSILON),
        Precision::F64 => f64::EPSILON,
    };
    let clip = crate::sim::cpu::closed_loop::CLIP_ULPS * eps;
    format!(
        "// precision prelude (src/sim/gpu/shader.rs)\nalias real = {};\nconst CLIP_REL: real = {clip:e};\n\n{COMMON_WGSL}\n{kernel_source}",
        real_type(precision)
    )
}
