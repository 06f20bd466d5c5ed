// common.wgsl — declarations shared by every squall kernel.
//
// WGSL has no #include: the host (src/sim/gpu/shader.rs) builds each module as
//   precision prelude + common.wgsl + <kernel>.wgsl
// where the prelude is one line, `alias real = f32;` or `alias real = f64;`. Every kernel is
// written once against `real`; the f64 module exists only where the device has SHADER_F64
// (wgpu then accepts `f64` without an `enable` directive). Abstract literals (`0.0`) take the
// type of `real` where they meet it, so the same text is valid for both.
//
// Every struct here and in a kernel that the host fills is mirrored in
// src/sim/gpu/layout.rs (same name, `#[repr(C)]`, explicit padding); a CPU-only test parses
// the composed modules with naga and checks sizes and member offsets against the mirrors.
// Such structs use only u32 members, so one mirror serves both precisions.

// Invocations per workgroup, one lane (sample) each. 64 is a whole number of subgroups on
// every vendor (32 on NVIDIA, 32/64 on AMD, 8–32 on Intel and Apple, 8 or 16 SIMD lanes on
// llvmpipe) and within WebGPU's default limit of 256.
const WORKGROUP_SIZE: u32 = 64u;

// Largest state dimension a kernel keeps in private (per-invocation) arrays.
const MAX_STATES: u32 = 128u;

// Largest number of outputs with on-device metrics.
const MAX_OUTPUTS: u32 = 8u;

// The bounded slice of a run that one dispatch advances. A long run is many short
// dispatches over the same storage buffers (no watchdog resets, progress between them).
struct StepWindow {
    // Index of the first step of this dispatch (into the run's input signal).
    step_begin: u32,
    // Steps this dispatch advances.
    step_count: u32,
    // Steps of the whole run (K).
    total_steps: u32,
    // Pads the struct to 16 bytes (uniform buffer layout).
    _pad: u32,
}

// Compensated (Kahan) accumulation of `v` into `sum` with compensation `comp`, returned as
// (new sum, new compensation); the true sum is `sum - comp`. Without it the f32 sum of
// squares over 10^5 steps loses about log2(K) bits. SPIR-V (what naga emits for Vulkan)
// forbids reassociation unless fast-math flags are set, and naga sets none; a driver that
// reassociated anyway would lose only the compensation, not the plain sum.
fn kahan_sum(sum: real, comp: real, v: real) -> vec2<real> {
    let y = v - comp;
    let t = sum + y;
    return vec2<real>(t, (t - sum) - y);
}
