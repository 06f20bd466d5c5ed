//! Choosing a backend: [`open_backend`] turns the user's choice into a backend and one line
//! saying which and why. The run then asks it, per controller, whether it supports that
//! controller and sends the rest to the CPU reference.

use super::cpu::{BatchedBackend, CpuBackend};
use super::gpu::{AdapterPolicy, GpuBackend, GpuContext, enumerate_adapters};
use super::qp::QpSettings;
use super::{Backend, Precision, SimError};

/// What the user asked for (`--backend`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendChoice {
    /// A hardware GPU adapter when there is one, else the batched CPU kernels.
    #[default]
    Auto,
    /// The batched CPU kernels (every law in f64; in f32, QP laws on the batched f64 kernels).
    Cpu,
    /// The scalar f64 CPU reference for every controller.
    CpuScalar,
    /// A wgpu adapter (software adapters accepted); an error when there is none.
    Gpu,
}

/// An opened backend and why it was chosen.
pub struct Opened {
    /// The backend.
    pub backend: Box<dyn Backend>,
    /// One line: which backend, and why.
    pub why: String,
}

/// Opens the backend for `choice` at `precision` (default f64 on the CPU, f32 on the GPU),
/// with the default QP settings.
pub fn open_backend(
    choice: BackendChoice,
    precision: Option<Precision>,
) -> Result<Opened, SimError> {
    open_backend_with(choice, precision, &QpSettings::default())
}

/// [`open_backend`] with the settings `qp` for the `Qp` laws a backend solves.
pub fn open_backend_with(
    choice: BackendChoice,
    precision: Option<Precision>,
    qp: &QpSettings,
) -> Result<Opened, SimError> {
    let cpu = |why: String| {
        let precision = precision.unwrap_or(Precision::F64);
        Opened { backend: Box::new(BatchedBackend { precision, qp: qp.clone() }), why }
    };
    match choice {
        BackendChoice::Cpu => Ok(cpu("batched CPU kernels, as asked".into())),
        BackendChoice::CpuScalar => {
            if precision == Some(Precision::F32) {
                return Err(SimError::Backend {
                    backend: "cpu-scalar".into(),
                    message: "the scalar reference runs in f64 only".into(),
                });
            }
            Ok(Opened {
                backend: Box::new(CpuBackend { qp: qp.clone() }),
                why: "the scalar f64 reference, as asked".into(),
            })
        }
        BackendChoice::Auto => {
            // One enumeration decides; a device is opened only for a hardware adapter.
            let found = enumerate_adapters();
            if !found.iter().any(|a| a.kind.is_hardware()) {
                let names: Vec<String> = found.into_iter().map(|a| a.name).collect();
                return Ok(cpu(if names.is_empty() {
                    "batched CPU kernels: no GPU adapter".to_string()
                } else {
                    format!(
                        "batched CPU kernels: no hardware GPU adapter (found only {})",
                        names.join(", ")
                    )
                }));
            }
            match GpuContext::new(AdapterPolicy::HardwareOnly) {
                Ok(ctx) => {
                    let why = format!("gpu: {}", ctx.reason());
                    gpu(ctx, precision, why, qp)
                }
                Err(e) => Ok(cpu(format!("batched CPU kernels: the GPU did not open ({e})"))),
            }
        }
        BackendChoice::Gpu => {
            let ctx = GpuContext::new(AdapterPolicy::AllowSoftware)
                .map_err(|e| SimError::Backend { backend: "gpu".into(), message: e.to_string() })?;
            let why = format!("gpu, as asked: {}", ctx.reason());
            gpu(ctx, precision, why, qp)
        }
    }
}

/// The GPU backend on `ctx` at `precision` (default f32).
fn gpu(
    ctx: GpuContext,
    precision: Option<Precision>,
    why: String,
    qp: &QpSettings,
) -> Result<Opened, SimError> {
    let precision = precision.unwrap_or(Precision::F32);
    let backend = GpuBackend::new(ctx, precision)
        .map_err(|e| SimError::Backend { backend: "gpu".into(), message: e.to_string() })?
        .with_qp(qp.clone());
    Ok(Opened { backend: Box::new(backend), why })
}
