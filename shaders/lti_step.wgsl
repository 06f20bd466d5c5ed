// lti_step.wgsl — batched open-loop LTI propagation, the twin of `propagate_naive` in
// src/sim/cpu/lti.rs (host side: src/sim/gpu/lti.rs, Rust const LTI_STEP_WGSL, label
// "lti_step").
//
// For every system (lane) s and step k in this dispatch's window:
//   x_{k+1} = A_s x_k + b_s w_k,   y = C_s x_{k+1}   (p outputs)
//   peak_j = max(peak_j, |y_j|),   sumsq_j += y_j²   (compensated)
// RMS = sqrt(sumsq / K) is formed on the host after the one readback.
//
// Design
// * One invocation per lane, WORKGROUP_SIZE (64) per workgroup, a 1-D grid of
//   ceil(S / 64) workgroups (the host chunks the lanes so the grid stays within
//   max_compute_workgroups_per_dimension and every buffer within the binding limits).
// * Lanes and systems: the a/b/c buffers hold a pool of P systems and lane s runs system
//   v = (pool_offset + s) mod P. The host either keeps the whole pool resident (uploaded
//   once; lanes that share a system share its matrices, as samples of one plant variant
//   will) or, when the pool is too large, packs each chunk's own systems (P = S,
//   pool_offset = 0, v = s).
// * Lane-interleaved ("structure of arrays") storage: element e of system v is at
//   [e * P + v] and element e of lane s's state at [e * S + s], so the 32/64 lanes of a
//   subgroup read 32/64 consecutive words for the same matrix entry: every load of A, b, C,
//   x and the accumulators is coalesced.
// * Workgroup memory is NOT used: every system has its own matrix, read by exactly one
//   invocation, so staging it in workgroup memory would add a copy and a barrier without
//   any reuse across invocations, and 64 matrices of n = 24 f32 (147 KiB) already exceed
//   the 16–48 KiB most adapters offer (f64, n = 96: 4.7 MiB). The closed-loop kernels,
//   where many lanes share one plant variant and all lanes share the controller, are where
//   workgroup memory pays.
// * The state lives in private arrays (`x`, `xn`, MAX_STATES entries) during a dispatch and
//   in the `state` storage buffer between dispatches; the accumulators likewise. A dispatch
//   advances `window.step_count` steps (the host bounds the work per dispatch), so results
//   are bit-identical for any split of the run into dispatches and chunks.
// * Memory traffic per sample-step: n² + n (A, b) + p·n (C) words read, one broadcast w_k
//   (f32, n = 24: 2.7 KB); the state and accumulators only at the start and end of a
//   dispatch. Distinct systems make the kernel bandwidth-bound wherever the pool does not
//   fit the GPU's L2.
//
// Bindings (group 0), declared explicitly on the host (src/sim/gpu/lti.rs):
//   0 uniform LtiParams, 1 a, 2 b, 3 c, 4 w (read-only storage), 5 state, 6 acc (read-write).

// Shape of the lanes of this chunk and of the system pool they read.
struct LtiShape {
    // Lanes in this chunk: the stride of `state` and `acc`.
    systems: u32,
    // States per system, 1..=MAX_STATES.
    states: u32,
    // Outputs per system, 0..=MAX_OUTPUTS.
    outputs: u32,
    // Systems in the a/b/c buffers (P): their stride.
    pool_size: u32,
    // Lane s of this chunk runs system (pool_offset + s) mod pool_size.
    pool_offset: u32,
    // Pad the struct to 32 bytes (a multiple of 16 for the uniform layout).
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Uniform parameters of one lti_step dispatch.
struct LtiParams {
    shape: LtiShape,
    window: StepWindow,
}

@group(0) @binding(0) var<uniform> params: LtiParams;
// A, row-major per system, interleaved: A_v[r][j] at (r * n + j) * P + v.
@group(0) @binding(1) var<storage, read> a: array<real>;
// b: b_v[r] at r * P + v.
@group(0) @binding(2) var<storage, read> b: array<real>;
// C: C_v[j][r] at (j * n + r) * P + v.
@group(0) @binding(3) var<storage, read> c: array<real>;
// The input w_k of the whole run, k = 0..K-1.
@group(0) @binding(4) var<storage, read> w: array<real>;
// The state: x_s[r] at r * S + s.
@group(0) @binding(5) var<storage, read_write> state: array<real>;
// Accumulators, three planes of p·S: peak |y_j| at j * S + s, the sum of squares at
// (p + j) * S + s, its Kahan compensation at (2p + j) * S + s.
@group(0) @binding(6) var<storage, read_write> acc: array<real>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn lti_step(@builtin(global_invocation_id) gid: vec3<u32>) {
    let S = params.shape.systems;
    let s = gid.x;
    if (s >= S) {
        return;
    }
    let n = min(params.shape.states, MAX_STATES);
    let p = min(params.shape.outputs, MAX_OUTPUTS);
    let P = params.shape.pool_size;
    let v = (params.shape.pool_offset + s) % P;

    var x: array<real, MAX_STATES>;
    var xn: array<real, MAX_STATES>;
    for (var r = 0u; r < n; r++) {
        x[r] = state[r * S + s];
    }
    var peak: array<real, MAX_OUTPUTS>;
    var sumsq: array<real, MAX_OUTPUTS>;
    var comp: array<real, MAX_OUTPUTS>;
    for (var j = 0u; j < p; j++) {
        peak[j] = acc[j * S + s];
        sumsq[j] = acc[(p + j) * S + s];
        comp[j] = acc[(2u * p + j) * S + s];
    }

    let k_end = params.window.step_begin + params.window.step_count;
    for (var k = params.window.step_begin; k < k_end; k++) {
        let wk = w[k];
        // Same operation order as the scalar reference: acc = b·w, then + A[r][j]·x[j].
        for (var r = 0u; r < n; r++) {
            var xr = b[r * P + v] * wk;
            let row = r * n;
            for (var j = 0u; j < n; j++) {
                xr = xr + a[(row + j) * P + v] * x[j];
            }
            xn[r] = xr;
        }
        for (var r = 0u; r < n; r++) {
            x[r] = xn[r];
        }
        for (var j = 0u; j < p; j++) {
            var y: real = 0.0;
            let row = j * n;
            for (var r = 0u; r < n; r++) {
                y = y + c[(row + r) * P + v] * x[r];
            }
            peak[j] = max(peak[j], abs(y));
            let sc = kahan_sum(sumsq[j], comp[j], y * y);
            sumsq[j] = sc.x;
            comp[j] = sc.y;
        }
    }

    for (var r = 0u; r < n; r++) {
        state[r * S + s] = x[r];
    }
    for (var j = 0u; j < p; j++) {
        acc[j * S + s] = peak[j];
        acc[(p + j) * S + s] = sumsq[j];
        acc[(2u * p + j) * S + s] = comp[j];
    }
}
