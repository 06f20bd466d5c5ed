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

// ---- Philox-4x32-10 (src/sampling/rng.rs, `philox4x32_10` and `block`) --------------------
//
// WGSL has no u64: the 32×32→64 products of a round are formed from 16-bit partial products.
// Integer operations only, so the words are bit-identical to the CPU's on every device (a
// test compares them with `rng::block`).

// The high and low halves of a · b, as (hi, lo).
fn mul_hi_lo(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xFFFFu;
    let a1 = a >> 16u;
    let b0 = b & 0xFFFFu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    // Middle column: at most 3 · (2^16 − 1) + carry, no overflow.
    let mid = (p00 >> 16u) + (p01 & 0xFFFFu) + (p10 & 0xFFFFu);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(hi, a * b);
}

// Philox-4x32-10 of `counter` under `key` (Random123's philox4x32round, ten rounds).
fn philox4x32_10(counter: vec4<u32>, key: vec2<u32>) -> vec4<u32> {
    var c = counter;
    var k = key;
    for (var round = 0u; round < 10u; round++) {
        if (round > 0u) {
            k = k + vec2<u32>(0x9E3779B9u, 0xBB67AE85u);
        }
        let p0 = mul_hi_lo(0xD2511F53u, c.x);
        let p1 = mul_hi_lo(0xCD9E8D57u, c.z);
        c = vec4<u32>(p1.x ^ c.y ^ k.x, p1.y, p0.x ^ c.w ^ k.y, p0.y);
    }
    return c;
}

// `rng::block(seed, stream, index)` with each u64 given as (lo, hi).
fn philox_block(seed: vec2<u32>, stream: vec2<u32>, index: vec2<u32>) -> vec4<u32> {
    return philox4x32_10(vec4<u32>(index.x, index.y, stream.x, stream.y), seed);
}

// The exact tail probability t = (2m + 1) · 2^-54 of the word pair (hi, lo) (rng.rs, module
// documentation), as integers: `upper` (the uniform was above ½), the odd 53-bit n = 2m + 1 as
// two words, its leading zeros `lz` in 64 bits (t = 1.f · 2^(9 − lz)), and n left-aligned in
// 64 bits (`top_hi`, `top_lo`).
struct TailParts {
    upper: bool,
    n_hi: u32,
    n_lo: u32,
    lz: u32,
    top_hi: u32,
    top_lo: u32,
}

fn tail_parts(hi_in: u32, lo_in: u32) -> TailParts {
    let upper = (hi_in >> 31u) == 1u;
    var hi = hi_in;
    var lo = lo_in;
    if (upper) {
        hi = ~hi_in;
        lo = ~lo_in;
    }
    let m_hi = hi >> 5u;
    let m_lo = lo >> 6u;
    let n_hi = m_hi >> 5u;
    let n_lo = (m_hi << 27u) | (2u * m_lo + 1u);
    var out: TailParts;
    out.upper = upper;
    out.n_hi = n_hi;
    out.n_lo = n_lo;
    if (n_hi != 0u) {
        // n_hi < 2^21: the shift is in 11..=31, never 0 or 32.
        let s = countLeadingZeros(n_hi);
        out.lz = s;
        out.top_hi = (n_hi << s) | (n_lo >> (32u - s));
        out.top_lo = n_lo << s;
    } else {
        // n is odd, so n_lo > 0.
        let s = countLeadingZeros(n_lo);
        out.lz = 32u + s;
        out.top_hi = n_lo << s;
        out.top_lo = 0u;
    }
    return out;
}
