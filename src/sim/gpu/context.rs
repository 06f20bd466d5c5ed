//! The GPU context: the only file that calls wgpu for setup (instance, adapter, device),
//! resource creation, submission and readback.
//!
//! Owns: adapter enumeration and the choice policy ([`AdapterPolicy`], [`choose_adapter`]),
//! the [`GpuContext`] built once per run (device with `SHADER_F64` where the adapter has it,
//! the adapter's full limits), and the generic helpers every kernel host uses — pipelines with
//! explicit bind-group layouts ([`GpuContext::create_kernel`]), `Pod` uploads, bounded
//! dispatch loops ([`GpuContext::dispatch_passes`]) and readback. Kernel hosts
//! ([`super::lti`]) never name a wgpu type.
//!
//! Errors: wgpu's default uncaptured-error handler panics. Here every operation runs inside
//! error scopes (validation, out-of-memory, internal), an uncaptured-error handler and a
//! device-lost callback record anything that escapes them, and every helper checks both, so
//! each failure surfaces as a [`GpuError`] from the call that caused it (or the next one).

use std::collections::VecDeque;
use std::future::Future;
use std::sync::{Arc, Mutex, PoisonError};
use std::task::{Context, Poll, Wake, Waker};
use std::time::Duration;

use bytemuck::Pod;

use super::GpuError;

/// What kind of device an adapter drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum AdapterKind {
    /// A discrete GPU.
    Discrete,
    /// A GPU sharing memory with the CPU.
    Integrated,
    /// A virtual or hosted GPU (may or may not be backed by hardware).
    Virtual,
    /// Software rendering on the CPU (llvmpipe, lavapipe, WARP, SwiftShader).
    Cpu,
    /// Unknown.
    Other,
}

impl AdapterKind {
    /// Discrete or integrated: the only kinds `--backend auto` uses.
    pub fn is_hardware(self) -> bool {
        matches!(self, AdapterKind::Discrete | AdapterKind::Integrated)
    }

    /// Name used in listings.
    pub fn as_str(self) -> &'static str {
        match self {
            AdapterKind::Discrete => "discrete",
            AdapterKind::Integrated => "integrated",
            AdapterKind::Virtual => "virtual",
            AdapterKind::Cpu => "cpu",
            AdapterKind::Other => "other",
        }
    }

    fn from_wgpu(t: wgpu::DeviceType) -> Self {
        match t {
            wgpu::DeviceType::DiscreteGpu => AdapterKind::Discrete,
            wgpu::DeviceType::IntegratedGpu => AdapterKind::Integrated,
            wgpu::DeviceType::VirtualGpu => AdapterKind::Virtual,
            wgpu::DeviceType::Cpu => AdapterKind::Cpu,
            wgpu::DeviceType::Other => AdapterKind::Other,
        }
    }
}

/// The device limits the kernels and the chunking depend on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceLimits {
    /// Largest storage-buffer binding, bytes.
    pub max_storage_buffer_binding_size: u64,
    /// Largest buffer, bytes.
    pub max_buffer_size: u64,
    /// Largest dispatch per dimension, workgroups.
    pub max_compute_workgroups_per_dimension: u32,
    /// Workgroup memory per workgroup, bytes.
    pub max_compute_workgroup_storage_size: u32,
    /// Storage buffers one shader stage may bind.
    pub max_storage_buffers_per_shader_stage: u32,
    /// Invocations per workgroup.
    pub max_compute_invocations_per_workgroup: u32,
}

impl DeviceLimits {
    fn from_wgpu(l: &wgpu::Limits) -> Self {
        DeviceLimits {
            max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
            max_buffer_size: l.max_buffer_size,
            max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
            max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
            max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
            max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
        }
    }
}

/// One wgpu adapter as `squall backends` lists it and the choice policy sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct AdapterSummary {
    /// Position in the enumeration.
    pub index: usize,
    /// Device name (`llvmpipe (LLVM 15.0.6, 256 bits)`, `NVIDIA H100 80GB HBM3`).
    pub name: String,
    /// Driver name.
    pub driver: String,
    /// Driver version details.
    pub driver_info: String,
    /// Graphics API (`Vulkan`, `Metal`).
    pub backend: String,
    /// Device kind.
    pub kind: AdapterKind,
    /// Whether the adapter offers `SHADER_F64` (f64 kernels).
    pub f64: bool,
    /// The adapter's limits (the device is opened with all of them).
    pub limits: DeviceLimits,
    /// Loop iterations one invocation may execute, summed over all its loops, where the
    /// driver cuts shaders off silently (see [`loop_iteration_limit`]); `None`: no limit.
    pub loop_iteration_limit: Option<u64>,
}

impl AdapterSummary {
    fn from_adapter(index: usize, adapter: &wgpu::Adapter) -> Self {
        let info = adapter.get_info();
        let loop_iteration_limit = loop_iteration_limit(&info.driver);
        AdapterSummary {
            index,
            name: info.name,
            driver: info.driver,
            driver_info: info.driver_info,
            backend: format!("{:?}", info.backend),
            kind: AdapterKind::from_wgpu(info.device_type),
            f64: adapter.features().contains(wgpu::Features::SHADER_F64),
            limits: DeviceLimits::from_wgpu(&adapter.limits()),
            loop_iteration_limit,
        }
    }

    /// One line for listings: name, driver, API, kind, f64 and the limits that matter.
    pub fn describe(&self) -> String {
        let mib = |b: u64| format!("{} MiB", b >> 20);
        let loops = self
            .loop_iteration_limit
            .map_or(String::new(), |l| format!(" | loops cut after {l} iterations per invocation"));
        format!(
            "{} | driver {} {} | {} | {}{} | f64 {} | max storage binding {} | max buffer {} | max workgroups/dim {}{loops}",
            self.name,
            self.driver,
            self.driver_info,
            self.backend,
            self.kind.as_str(),
            if self.kind.is_hardware() { "" } else { " (software or virtual)" },
            if self.f64 { "yes" } else { "no" },
            mib(self.limits.max_storage_buffer_binding_size),
            mib(self.limits.max_buffer_size),
            self.limits.max_compute_workgroups_per_dimension
        )
    }
}

/// Loop iterations per invocation after which `driver` silently ends every loop of a shader.
///
/// Mesa's llvmpipe (also behind lavapipe, the Vulkan driver CI uses) keeps one counter per
/// invocation, shared by every loop, starting at 65535 (`LP_MAX_TGSI_LOOP_ITERATIONS` in
/// gallivm); when it runs out, all loops exit early and the shader finishes with wrong
/// results and no error. Measured here with Mesa 22.3.6: `lti_step` at n = 38 is exact for
/// 38 steps per dispatch (64 003 iterations) and wrong from 39 (65 685). Kernels therefore
/// bound the steps of one dispatch by this count. Hardware drivers have no such limit.
pub fn loop_iteration_limit(driver: &str) -> Option<u64> {
    driver.eq_ignore_ascii_case("llvmpipe").then_some(65_535)
}

/// Which adapters a backend choice accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdapterPolicy {
    /// `--backend auto`: a hardware adapter (discrete, then integrated) only; software and
    /// virtual adapters are never picked on their own (they are slower than the CPU backend).
    HardwareOnly,
    /// `--backend gpu`: the best adapter there is, software included (CI runs the kernels on
    /// llvmpipe this way); an error only when there is none at all.
    AllowSoftware,
}

/// The adapter a policy picked and why, in one line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AdapterChoice {
    /// Index into the enumeration.
    pub index: usize,
    /// Why this one.
    pub reason: String,
}

/// Lists every adapter wgpu finds (all compiled-in backends). Empty without a driver.
pub fn enumerate_adapters() -> Vec<AdapterSummary> {
    let instance = new_instance();
    enumerate_with(&instance).iter().map(|(s, _)| s.clone()).collect()
}

fn new_instance() -> wgpu::Instance {
    // `with_env` honours WGPU_BACKEND / WGPU_ADAPTER_NAME-style overrides of the instance.
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle().with_env())
}

fn enumerate_with(instance: &wgpu::Instance) -> Vec<(AdapterSummary, wgpu::Adapter)> {
    block_on(instance.enumerate_adapters(wgpu::Backends::all()))
        .into_iter()
        .enumerate()
        .map(|(i, a)| (AdapterSummary::from_adapter(i, &a), a))
        .collect()
}

/// Rank of an adapter under `policy` (lower is better), `None` if the policy refuses it.
fn rank(a: &AdapterSummary, policy: AdapterPolicy) -> Option<(u8, bool, std::cmp::Reverse<u64>)> {
    let kind = match a.kind {
        AdapterKind::Discrete => 0,
        AdapterKind::Integrated => 1,
        _ if policy == AdapterPolicy::HardwareOnly => return None,
        AdapterKind::Virtual => 2,
        AdapterKind::Cpu => 3,
        AdapterKind::Other => 4,
    };
    // Among equals: f64 support first, then the larger buffers (fewer chunks).
    Some((kind, !a.f64, std::cmp::Reverse(a.limits.max_storage_buffer_binding_size)))
}

/// Picks an adapter under `policy`: discrete before integrated (before virtual, software
/// and unknown where allowed), then f64 support, then larger buffers, then enumeration order.
pub fn choose_adapter(
    adapters: &[AdapterSummary],
    policy: AdapterPolicy,
) -> Result<AdapterChoice, GpuError> {
    let best = adapters
        .iter()
        .filter_map(|a| rank(a, policy).map(|r| (r, a.index, a)))
        .min_by(|x, y| (x.0, x.1).cmp(&(y.0, y.1)));
    let found = || {
        adapters
            .iter()
            .map(|a| format!("{} ({}, {})", a.name, a.kind.as_str(), a.backend))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match (best, policy) {
        (Some((_, index, a)), AdapterPolicy::HardwareOnly) => Ok(AdapterChoice {
            index,
            reason: format!("{} is a {} GPU ({})", a.name, a.kind.as_str(), a.backend),
        }),
        (Some((_, index, a)), AdapterPolicy::AllowSoftware) => Ok(AdapterChoice {
            index,
            reason: if a.kind.is_hardware() {
                format!("{} is a {} GPU ({})", a.name, a.kind.as_str(), a.backend)
            } else {
                format!(
                    "{} is a {} adapter ({}), the best there is: slower than the cpu backend, it proves the kernels",
                    a.name,
                    a.kind.as_str(),
                    a.backend
                )
            },
        }),
        (None, _) if adapters.is_empty() => Err(GpuError::NoAdapter(
            "wgpu found none (no Vulkan/Metal driver; on Debian: apt-get install mesa-vulkan-drivers libvulkan1)"
                .into(),
        )),
        (None, _) => Err(GpuError::NoAdapter(format!(
            "no hardware (discrete or integrated) GPU; found only {} — `--backend gpu` uses it",
            found()
        ))),
    }
}

/// The kind of one binding of a kernel's bind group 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Binding {
    /// `var<uniform>`.
    Uniform,
    /// `var<storage, read>`.
    ReadOnlyStorage,
    /// `var<storage, read_write>`.
    Storage,
}

/// What [`GpuContext::create_kernel`] builds a pipeline from.
#[derive(Debug, Clone, Copy)]
pub struct KernelSpec<'a> {
    /// Label of the module, layout and pipeline (the kernel's file stem, `"lti_step"`).
    pub label: &'a str,
    /// The complete WGSL module.
    pub source: &'a str,
    /// Entry point.
    pub entry_point: &'a str,
    /// Bind group 0, binding `i` = `bindings[i]`.
    pub bindings: &'a [Binding],
}

/// A compute pipeline with its explicit bind-group layout.
#[derive(Debug)]
pub struct GpuKernel {
    label: String,
    bindings: Vec<Binding>,
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

impl GpuKernel {
    /// The kernel's label.
    pub fn label(&self) -> &str {
        &self.label
    }
}

/// A device buffer.
#[derive(Debug)]
pub struct GpuBuffer {
    label: String,
    kind: Binding,
    buffer: wgpu::Buffer,
}

impl GpuBuffer {
    /// Size in bytes.
    pub fn size(&self) -> u64 {
        self.buffer.size()
    }
    /// The buffer's label.
    pub fn label(&self) -> &str {
        &self.label
    }
}

/// A kernel's buffers bound to its layout.
#[derive(Debug)]
pub struct GpuBindings {
    kernel: String,
    group: wgpu::BindGroup,
}

/// Errors that escaped the error scopes, and device loss, as reported by wgpu's callbacks.
#[derive(Default)]
struct ErrorSink {
    /// First uncaptured error.
    uncaptured: Mutex<Option<GpuError>>,
    /// Device-lost message.
    lost: Mutex<Option<String>>,
}

/// The GPU context built once per run: adapter, device and queue, with wgpu's panicking
/// error handler replaced (see the module header).
pub struct GpuContext {
    adapter: AdapterSummary,
    reason: String,
    device: wgpu::Device,
    queue: wgpu::Queue,
    sink: Arc<ErrorSink>,
    // Kept alive for the device's lifetime.
    _adapter: wgpu::Adapter,
    _instance: wgpu::Instance,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext").field("adapter", &self.adapter.name).finish_non_exhaustive()
    }
}

/// Submissions a bounded dispatch loop keeps queued: the next dispatch is recorded and
/// submitted while the previous one runs, so the device does not idle between them, and
/// progress still moves one dispatch at a time.
pub const MAX_IN_FLIGHT: usize = 2;

impl GpuContext {
    /// Enumerates adapters, picks one under `policy`, and opens its device with every limit
    /// the adapter offers and `SHADER_F64` where available.
    pub fn new(policy: AdapterPolicy) -> Result<Self, GpuError> {
        let instance = new_instance();
        let mut adapters = enumerate_with(&instance);
        let summaries: Vec<AdapterSummary> = adapters.iter().map(|(s, _)| s.clone()).collect();
        let choice = choose_adapter(&summaries, policy)?;
        let (summary, adapter) = adapters.swap_remove(choice.index);
        let features =
            if summary.f64 { wgpu::Features::SHADER_F64 } else { wgpu::Features::empty() };
        let desc = wgpu::DeviceDescriptor {
            label: Some("squall"),
            required_features: features,
            required_limits: adapter.limits(),
            ..Default::default()
        };
        let (device, queue) = block_on(adapter.request_device(&desc)).map_err(|e| {
            GpuError::RequestDevice { adapter: summary.name.clone(), message: e.to_string() }
        })?;
        let sink = Arc::new(ErrorSink::default());
        let s = sink.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut slot = s.uncaptured.lock().unwrap_or_else(PoisonError::into_inner);
            slot.get_or_insert_with(|| from_wgpu("uncaptured", e));
        }));
        let s = sink.clone();
        device.set_device_lost_callback(move |reason, message| {
            let mut slot = s.lost.lock().unwrap_or_else(PoisonError::into_inner);
            slot.get_or_insert_with(|| format!("{reason:?}: {message}"));
        });
        Ok(GpuContext {
            adapter: summary,
            reason: choice.reason,
            device,
            queue,
            sink,
            _adapter: adapter,
            _instance: instance,
        })
    }

    /// The adapter in use.
    pub fn adapter(&self) -> &AdapterSummary {
        &self.adapter
    }

    /// Why the policy picked it (one line).
    pub fn reason(&self) -> &str {
        &self.reason
    }

    /// Whether the device runs f64 kernels (`SHADER_F64` enabled).
    pub fn supports_f64(&self) -> bool {
        self.device.features().contains(wgpu::Features::SHADER_F64)
    }

    /// Loop iterations per invocation the driver allows ([`loop_iteration_limit`]).
    pub fn loop_iteration_limit(&self) -> Option<u64> {
        self.adapter.loop_iteration_limit
    }

    /// The device's limits.
    pub fn limits(&self) -> DeviceLimits {
        DeviceLimits::from_wgpu(&self.device.limits())
    }

    /// Fails if the device was lost or an error escaped the scopes since the last check.
    pub fn check(&self) -> Result<(), GpuError> {
        if let Some(m) = self.sink.lost.lock().unwrap_or_else(PoisonError::into_inner).clone() {
            return Err(GpuError::DeviceLost { adapter: self.adapter.name.clone(), message: m });
        }
        match self.sink.uncaptured.lock().unwrap_or_else(PoisonError::into_inner).take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Runs `f` inside validation, out-of-memory and internal error scopes; the first error
    /// any of them caught (or a lost device) becomes the `Err`, labelled `label`.
    fn scoped<R>(&self, label: &str, f: impl FnOnce() -> R) -> Result<R, GpuError> {
        self.check()?;
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let internal = self.device.push_error_scope(wgpu::ErrorFilter::Internal);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        // Scopes pop in reverse order of their pushes.
        let v = block_on(validation.pop());
        let i = block_on(internal.pop());
        let o = block_on(oom.pop());
        if let Some(e) = v.or(i).or(o) {
            // On a lost device every object is invalid: give the loss callback its chance
            // to run, so the error says "lost" (and the run falls back) rather than
            // "invalid buffer".
            let _ = self.device.poll(wgpu::PollType::Poll);
            self.check()?;
            return Err(from_wgpu(label, e));
        }
        self.check()?;
        Ok(out)
    }

    /// Compiles `spec.source` and builds its pipeline with an explicit bind-group layout
    /// (`spec.bindings`, compute stage). A module that does not validate, a layout that
    /// does not match the shader, or a missing entry point is a [`GpuError::Validation`].
    pub fn create_kernel(&self, spec: &KernelSpec<'_>) -> Result<GpuKernel, GpuError> {
        self.scoped(spec.label, || {
            let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(spec.label),
                source: wgpu::ShaderSource::Wgsl(spec.source.into()),
            });
            let entries: Vec<wgpu::BindGroupLayoutEntry> = spec
                .bindings
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupLayoutEntry {
                    binding: i as u32,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: match b {
                            Binding::Uniform => wgpu::BufferBindingType::Uniform,
                            Binding::ReadOnlyStorage => {
                                wgpu::BufferBindingType::Storage { read_only: true }
                            }
                            Binding::Storage => {
                                wgpu::BufferBindingType::Storage { read_only: false }
                            }
                        },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                })
                .collect();
            let layout = self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(spec.label),
                entries: &entries,
            });
            let pipeline_layout =
                self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                    label: Some(spec.label),
                    bind_group_layouts: &[Some(&layout)],
                    immediate_size: 0,
                });
            let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(spec.label),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(spec.entry_point),
                compilation_options: Default::default(),
                cache: None,
            });
            GpuKernel {
                label: spec.label.to_string(),
                bindings: spec.bindings.to_vec(),
                layout,
                pipeline,
            }
        })
    }

    fn usage(kind: Binding) -> wgpu::BufferUsages {
        let copy = wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
        match kind {
            Binding::Uniform => wgpu::BufferUsages::UNIFORM | copy,
            Binding::ReadOnlyStorage | Binding::Storage => wgpu::BufferUsages::STORAGE | copy,
        }
    }

    /// A buffer for a `kind` binding holding `data`.
    pub fn buffer_from<T: Pod>(
        &self,
        label: &str,
        kind: Binding,
        data: &[T],
    ) -> Result<GpuBuffer, GpuError> {
        // A zeroed buffer and a queued write rather than `mapped_at_creation`: on a lost
        // device wgpu panics mapping the new buffer, while a write is a captured error.
        let bytes = std::mem::size_of_val(data) as u64;
        let buffer = self.buffer_zeroed(label, kind, bytes)?;
        self.write(&buffer, 0, data)?;
        Ok(buffer)
    }

    /// A zero-filled buffer of `bytes` bytes for a `kind` binding, rounded up to a multiple
    /// of 4 and to at least 16 bytes (a binding must hold one element of its array, and
    /// elements are up to 16 bytes).
    pub fn buffer_zeroed(
        &self,
        label: &str,
        kind: Binding,
        bytes: u64,
    ) -> Result<GpuBuffer, GpuError> {
        let size = bytes.max(16).next_multiple_of(4);
        let buffer = self.scoped(label, || {
            // wgpu zero-initialises buffers that are not mapped at creation.
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: Self::usage(kind),
                mapped_at_creation: false,
            })
        })?;
        Ok(GpuBuffer { label: label.to_string(), kind, buffer })
    }

    /// Queues a write of `data` at byte `offset` of `buffer` (applied before the next
    /// submission; earlier submissions see the old contents).
    pub fn write<T: Pod>(
        &self,
        buffer: &GpuBuffer,
        offset: u64,
        data: &[T],
    ) -> Result<(), GpuError> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if bytes.is_empty() {
            return Ok(());
        }
        if offset + bytes.len() as u64 > buffer.size() {
            return Err(GpuError::Validation {
                label: buffer.label.clone(),
                message: format!(
                    "write of {} bytes at {offset} past the end ({} bytes)",
                    bytes.len(),
                    buffer.size()
                ),
            });
        }
        self.scoped(&buffer.label, || self.queue.write_buffer(&buffer.buffer, offset, bytes))
    }

    /// Zero-fills `buffer` on the device (ordered with the submissions).
    pub fn clear(&self, buffer: &GpuBuffer) -> Result<(), GpuError> {
        self.scoped(&buffer.label, || {
            let mut enc = self.device.create_command_encoder(&Default::default());
            enc.clear_buffer(&buffer.buffer, 0, None);
            self.queue.submit([enc.finish()]);
        })
    }

    /// Binds `buffers` (binding `i` = `buffers[i]`) to `kernel`'s layout; the buffers' kinds
    /// must be the layout's.
    pub fn bind(
        &self,
        kernel: &GpuKernel,
        buffers: &[&GpuBuffer],
    ) -> Result<GpuBindings, GpuError> {
        let kinds: Vec<Binding> = buffers.iter().map(|b| b.kind).collect();
        // Storage bindings of either access take a storage buffer; uniforms a uniform one.
        let uniform = |b: &Binding| *b == Binding::Uniform;
        let compatible = kinds.len() == kernel.bindings.len()
            && kinds
                .iter()
                .zip(&kernel.bindings)
                .all(|(have, want)| uniform(have) == uniform(want));
        if !compatible {
            return Err(GpuError::Validation {
                label: kernel.label.clone(),
                message: format!(
                    "bindings {kinds:?} do not match the layout {:?}",
                    kernel.bindings
                ),
            });
        }
        let group = self.scoped(&kernel.label, || {
            let entries: Vec<wgpu::BindGroupEntry> = buffers
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: b.buffer.as_entire_binding(),
                })
                .collect();
            self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&kernel.label),
                layout: &kernel.layout,
                entries: &entries,
            })
        })?;
        Ok(GpuBindings { kernel: kernel.label.clone(), group })
    }

    /// Runs `passes` dispatches of `workgroups` workgroups of `kernel`, one per submission,
    /// so each is bounded by what the caller put in it. `prepare(i)` runs before pass `i` is
    /// submitted (it writes that pass's uniforms with [`GpuContext::write`]); `done(i)` runs
    /// once pass `i` has finished on the device (progress). At most [`MAX_IN_FLIGHT`]
    /// passes are queued. A lost device or any error ends the loop with an `Err`.
    pub fn dispatch_passes(
        &self,
        kernel: &GpuKernel,
        bindings: &GpuBindings,
        workgroups: u32,
        passes: usize,
        mut prepare: impl FnMut(usize) -> Result<(), GpuError>,
        mut done: impl FnMut(usize),
    ) -> Result<(), GpuError> {
        if bindings.kernel != kernel.label {
            return Err(GpuError::Validation {
                label: kernel.label.clone(),
                message: format!("bindings were made for `{}`", bindings.kernel),
            });
        }
        let max = self.limits().max_compute_workgroups_per_dimension;
        if workgroups > max {
            return Err(GpuError::Validation {
                label: kernel.label.clone(),
                message: format!("{workgroups} workgroups exceed the device's {max} per dimension"),
            });
        }
        let mut in_flight: VecDeque<(usize, wgpu::SubmissionIndex)> = VecDeque::new();
        for i in 0..passes {
            prepare(i)?;
            let index = self.scoped(&kernel.label, || {
                let mut enc = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some(&kernel.label),
                });
                {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some(&kernel.label),
                        timestamp_writes: None,
                    });
                    pass.set_pipeline(&kernel.pipeline);
                    pass.set_bind_group(0, &bindings.group, &[]);
                    pass.dispatch_workgroups(workgroups, 1, 1);
                }
                self.queue.submit([enc.finish()])
            })?;
            in_flight.push_back((i, index));
            if in_flight.len() >= MAX_IN_FLIGHT
                && let Some((j, index)) = in_flight.pop_front()
            {
                self.wait(&kernel.label, index)?;
                done(j);
            }
        }
        while let Some((j, index)) = in_flight.pop_front() {
            self.wait(&kernel.label, index)?;
            done(j);
        }
        Ok(())
    }

    /// Blocks until submission `index` has finished.
    fn wait(&self, label: &str, index: wgpu::SubmissionIndex) -> Result<(), GpuError> {
        let poll = wgpu::PollType::Wait { submission_index: Some(index), timeout: None };
        self.device.poll(poll).map_err(|e| GpuError::DeviceLost {
            adapter: self.adapter.name.clone(),
            message: format!("waiting for `{label}`: {e}"),
        })?;
        self.check()
    }

    /// Copies the first `count` elements of `buffer` back to the host (one staging buffer,
    /// one map).
    pub fn read_back<T: Pod>(&self, buffer: &GpuBuffer, count: usize) -> Result<Vec<T>, GpuError> {
        let bytes = (count * std::mem::size_of::<T>()) as u64;
        if bytes == 0 {
            return Ok(Vec::new());
        }
        if bytes > buffer.size() {
            return Err(GpuError::Validation {
                label: buffer.label.clone(),
                message: format!("read of {bytes} bytes from a {}-byte buffer", buffer.size()),
            });
        }
        let size = bytes.next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT);
        let label = format!("{} readback", buffer.label);
        let staging = self.scoped(&label, || {
            let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&label),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let mut enc = self.device.create_command_encoder(&Default::default());
            enc.copy_buffer_to_buffer(&buffer.buffer, 0, &staging, 0, size);
            self.queue.submit([enc.finish()]);
            staging
        })?;
        let mapped: Arc<Mutex<Option<Result<(), wgpu::BufferAsyncError>>>> = Arc::default();
        let slot = mapped.clone();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            *slot.lock().unwrap_or_else(PoisonError::into_inner) = Some(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| {
            GpuError::DeviceLost { adapter: self.adapter.name.clone(), message: e.to_string() }
        })?;
        self.check()?;
        let state = mapped.lock().unwrap_or_else(PoisonError::into_inner).take();
        match state {
            Some(Ok(())) => {}
            other => {
                return Err(GpuError::DeviceLost {
                    adapter: self.adapter.name.clone(),
                    message: format!("mapping `{label}` failed ({other:?})"),
                });
            }
        }
        let out = {
            let view = staging.get_mapped_range(..).map_err(|e| GpuError::Validation {
                label: label.clone(),
                message: e.to_string(),
            })?;
            bytemuck::pod_collect_to_vec::<u8, T>(&view[..bytes as usize])
        };
        staging.unmap();
        Ok(out)
    }

    /// Destroys the device, as a driver reset would: every later call returns
    /// [`GpuError::DeviceLost`]. For tests of the failure path.
    #[doc(hidden)]
    pub fn lose_device_for_test(&self) {
        self.device.destroy();
    }
}

/// A wgpu error as a [`GpuError`] about `label`.
fn from_wgpu(label: &str, e: wgpu::Error) -> GpuError {
    match e {
        wgpu::Error::OutOfMemory { .. } => GpuError::OutOfMemory { label: label.to_string() },
        wgpu::Error::Validation { description, .. } => {
            GpuError::Validation { label: label.to_string(), message: description }
        }
        wgpu::Error::Internal { description, .. } => {
            GpuError::Internal { label: label.to_string(), message: description }
        }
    }
}

/// Wakes the thread blocked in [`block_on`].
struct ThreadWaker(std::thread::Thread);

impl Wake for ThreadWaker {
    fn wake(self: Arc<Self>) {
        self.0.unpark();
    }
}

/// Drives a wgpu future to completion on this thread. On native backends wgpu's futures
/// (adapter and device requests, error scopes) are ready at once; the timed park only
/// guards against a missed wake-up.
fn block_on<F: Future>(fut: F) -> F::Output {
    let mut fut = std::pin::pin!(fut);
    let waker = Waker::from(Arc::new(ThreadWaker(std::thread::current())));
    let mut cx = Context::from_waker(&waker);
    loop {
        if let Poll::Ready(v) = fut.as_mut().poll(&mut cx) {
            return v;
        }
        std::thread::park_timeout(Duration::from_millis(1));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn adapter(index: usize, kind: AdapterKind, f64: bool, binding_mib: u64) -> AdapterSummary {
        AdapterSummary {
            index,
            name: format!("a{index}"),
            driver: String::new(),
            driver_info: String::new(),
            backend: "Vulkan".into(),
            kind,
            f64,
            limits: DeviceLimits {
                max_storage_buffer_binding_size: binding_mib << 20,
                max_buffer_size: binding_mib << 20,
                max_compute_workgroups_per_dimension: 65535,
                max_compute_workgroup_storage_size: 16384,
                max_storage_buffers_per_shader_stage: 8,
                max_compute_invocations_per_workgroup: 256,
            },
            loop_iteration_limit: None,
        }
    }

    #[test]
    fn auto_never_picks_a_software_adapter() {
        let only_cpu = [adapter(0, AdapterKind::Cpu, true, 128)];
        let e = choose_adapter(&only_cpu, AdapterPolicy::HardwareOnly);
        assert!(matches!(&e, Err(GpuError::NoAdapter(m)) if m.contains("a0 (cpu, Vulkan)")));
        let virt = [adapter(0, AdapterKind::Virtual, true, 128)];
        assert!(choose_adapter(&virt, AdapterPolicy::HardwareOnly).is_err());
        let gpu = choose_adapter(&only_cpu, AdapterPolicy::AllowSoftware).expect("gpu accepts cpu");
        assert_eq!(gpu.index, 0);
        assert!(gpu.reason.contains("proves the kernels"));
        let none = choose_adapter(&[], AdapterPolicy::AllowSoftware);
        assert!(matches!(none, Err(GpuError::NoAdapter(m)) if m.contains("mesa-vulkan-drivers")));
    }

    #[test]
    fn discrete_before_integrated_before_software_then_f64_then_buffers() {
        let set = [
            adapter(0, AdapterKind::Cpu, true, 4096),
            adapter(1, AdapterKind::Integrated, true, 4096),
            adapter(2, AdapterKind::Discrete, false, 4096),
            adapter(3, AdapterKind::Discrete, true, 128),
            adapter(4, AdapterKind::Discrete, true, 2048),
        ];
        for policy in [AdapterPolicy::HardwareOnly, AdapterPolicy::AllowSoftware] {
            assert_eq!(choose_adapter(&set, policy).map(|c| c.index), Ok(4));
            assert_eq!(choose_adapter(&set[..2], policy).map(|c| c.index), Ok(1));
        }
        let soft =
            [adapter(0, AdapterKind::Other, true, 64), adapter(1, AdapterKind::Cpu, false, 64)];
        assert_eq!(choose_adapter(&soft, AdapterPolicy::AllowSoftware).map(|c| c.index), Ok(1));
    }
}
