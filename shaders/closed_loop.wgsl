// closed_loop.wgsl — the closed loop of a `Zero`, `Affine` or `Qp` law, one invocation per lane
// (sample), the twin of `run_lanes` in src/sim/cpu/batched.rs: the same operations in the
// same order, per lane (host side: src/sim/gpu/closed_loop.rs, Rust const CLOSED_LOOP_WGSL,
// label "closed_loop"). Composed as prelude + common.wgsl + normal_<real>.wgsl + this file.
//
// One step k of a live lane, in the order of `run_lanes`:
//   1. reference steps due at k (the host turned each step's time into the first step index
//      with t + 1e-12 >= time_s, so the device compares integers);
//   2. w = 0; the 1-cos gust of step k on every channel (host-precomputed in f64 station by
//      station, rounded to `real`);
//      the reference-driven channels; Dryden turbulence (the field at index k + D is c·s,
//      stored in the lane's ring; each station adds the value d steps behind it; then the
//      filter state advanced with the Philox normals of counter k + D + 1);
//   3. the divergence stop on the state the step starts from (non-finite, beyond the bound,
//      beyond the problem scale fixed at scale_until);
//   4. on a controller tick that starts a solve (every max(du, 1) ticks), the preview (the
//      gust each station sees i periods ahead, read from the gust samples, where the
//      probe's lead covers it; zero or the last covered value beyond; other channels held)
//      and the moves K [x̂; x_ref; w; u_hold; preview; committed] + k0 (or 0), or for a QP
//      law (f64 only) θ = [x̂; …; committed], then QpSolver::solve's routes in its order: the
//      unconstrained minimiser m_u = U θ where G m_u ≤ w + S θ holds; else the region of
//      the explicit partition that holds θ (its search tree or its regions in stored order,
//      PwaTable::locate) and its law; else the lane *parks*: it appends itself and θ to the
//      gather buffers and stops for this dispatch. The host solves the parked lanes on the
//      CPU (Clarabel and the polish, src/sim/gpu/closed_loop.rs), writes their moves to
//      `answers` and dispatches the same window again: a resumed lane reads its moves and
//      finishes step k from here. Each lane keeps its own next step (i_k), so the lanes
//      that did not park are never held back. On every tick u_hold = the tick's move;
//   5. allocation, rate and position limits with their counters, mixer, delay FIFO;
//   6. outputs y = [C | D | Dw] z; on a tick the committed moves shift (the estimator's input
//      is the applied command, or the one of du periods before), then the Kalman predictor
//      update;
//   7. every metric accumulator and the verdict tracks;
//   8. x = [A | B | Bw] z.
// A lane that stops keeps its totals and does nothing more (the CPU freezes it at zero; its
// later counters are never read for a stopped lane).
//
// Layout
// * Everything per lane lives in two storage buffers, `state` (real) and `istate` (u32),
//   slot-major and lane-interleaved: slot i of lane l at [i * lanes + l], so a subgroup's
//   loads of one slot are coalesced. The host writes the initial state (x0, trim, ±∞
//   extremes, the scenario's integers) and reads back only the leading totals slots once,
//   at the end. A dispatch advances at most `window.step_count` steps, so a long run is many
//   bounded dispatches over the same buffers (no watchdog, progress between them) and the
//   result does not depend on the split.
// * `reals` holds the plan's constants (metric limits, verdict knobs, each rounded on the
//   host exactly as the CPU rounds them), then a pool of compiled loops (one record per
//   distinct `LoopData` of the chunk, `loop_stride` reals each; the lanes of one plant
//   variant share a record and so read the same addresses), then the scenario pool (gust
//   samples, reference values). `words` holds the plan's integers and the scenario pool's
//   (reference step indices and states).
// * No private arrays: the state dimension is bounded by MAX_STATES (common.wgsl) only so
//   that one step stays within a driver's loop budget.
//
// * A QP law's data sit in its loop record (U = −H⁻¹F as the CPU solver forms it, G, w, S);
//   the partition the chunk's lanes share sits after the pools in `words` and `reals`. It is
//   searched here only where the worst search fits the driver's loop budget with the rest
//   of a step; otherwise the lanes the shortcut does not serve park and the host locates
//   them with explicit_eval.wgsl (region windows) before Clarabel takes what is left.
//
// Bindings (group 0), declared explicitly on the host:
//   0 uniform ClosedLoopParams, 1 words, 2 reals (read-only), 3 state, 4 istate, 5 gather,
//   6 gtheta (read-write), 7 answers (read-only).

// Shape and layout of one chunk's dispatch: dimensions, offsets of every section. All u32.
struct ClosedLoopParams {
    window: StepWindow,
    lanes: u32,
    nx: u32,
    nu: u32,
    nw: u32,
    ny: u32,
    na: u32,
    nm: u32,
    nmet: u32,
    period: u32,
    delay: u32,
    mixer: u32,
    zero_law: u32,
    kalman: u32,
    n_refin: u32,
    seg_s2: u32,
    seg_s3: u32,
    // The loop pool: first real, reals per loop, and the offsets of a record's blocks.
    r_loops: u32,
    loop_stride: u32,
    o_mx: u32,
    o_my: u32,
    o_k: u32,
    o_k0: u32,
    o_kex: u32,
    o_key: u32,
    o_kel: u32,
    o_alloc: u32,
    o_atrim: u32,
    o_dlo: u32,
    o_dhi: u32,
    o_lo: u32,
    o_hi: u32,
    o_back: u32,
    o_trim: u32,
    o_rstep: u32,
    o_rfin: u32,
    o_ltol: u32,
    // Sections of `words`: per metric (state slot of its signal, has limits); measured
    // outputs; reference-driven channels (state, channel) pairs.
    w_metrics: u32,
    w_measured: u32,
    w_refin: u32,
    // State slots (real).
    s_macc: u32,
    s_track: u32,
    s_x: u32,
    s_xn: u32,
    s_xe: u32,
    s_xref: u32,
    s_w: u32,
    s_uhold: u32,
    s_unew: u32,
    s_acmd: u32,
    s_a: u32,
    s_adev: u32,
    s_uapp: u32,
    s_fifo: u32,
    s_uplant: u32,
    s_y: u32,
    s_pred: u32,
    s_innov: u32,
    s_v: u32,
    s_ext: u32,
    s_turb: u32,
    s_sigma: u32,
    s_scale: u32,
    s_mref: u32,
    s_tref: u32,
    s_tcoef: u32,
    s_nstd: u32,
    // Integer slots (u32).
    i_alive: u32,
    i_reason: u32,
    i_stop_k: u32,
    i_stop_sig: u32,
    i_limited: u32,
    i_count: u32,
    i_sat: u32,
    i_anysat: u32,
    i_atlim: u32,
    i_anyat: u32,
    i_macc: u32,
    i_track: u32,
    i_loop: u32,
    i_refnext: u32,
    i_refcount: u32,
    i_refw: u32,
    i_refr: u32,
    i_gust: u32,
    i_gbegin: u32,
    i_glen: u32,
    i_groff: u32,
    i_tdepth: u32,
    i_seed_lo: u32,
    i_seed_hi: u32,
    i_stream_lo: u32,
    i_stream_hi: u32,
    i_scale_until: u32,
    i_noise: u32,
    i_nseed_lo: u32,
    i_nseed_hi: u32,
    i_nstream_lo: u32,
    i_nstream_hi: u32,
    // Gust preview and delay compensation (θ's last two blocks): future periods previewed,
    // committed moves du, moves per solve max(du, 1), hold beyond the lead (0/1); their state
    // slots (preview P·nw, committed du·nu, the estimator's input nu) and per channel the
    // periods the probe's lead covers (NONE: not a gust station, held).
    n_prev: u32,
    du: u32,
    moves: u32,
    prev_hold: u32,
    s_prev: u32,
    s_comm: u32,
    s_uest: u32,
    i_nlead: u32,
    // A QP law (1): on a solve tick θ is formed in s_theta (nθ), the unconstrained minimiser
    // m_u = U θ of all `nmv` moves in s_mu, and it is applied when G m_u ≤ w + S θ holds row
    // by row (`shortcut` = 1; ncon rows); loop-record offsets of U (nmv × nθ), G (ncon ×
    // nmv), w (ncon) and S (ncon × nθ). Per-lane integers: the lane's next step (i_k), parked
    // for the host's QP solver (i_park) at gather position i_pslot, and the steps served on
    // the device by region 0 (i_qunc) and by another region of the partition (i_qexp).
    qp: u32,
    shortcut: u32,
    nmv: u32,
    ncon: u32,
    o_ug: u32,
    o_g: u32,
    o_gw: u32,
    o_gs: u32,
    s_theta: u32,
    s_mu: u32,
    i_k: u32,
    i_park: u32,
    i_pslot: u32,
    i_qunc: u32,
    i_qexp: u32,
    // The explicit partition searched on the device after the shortcut (tab = 1), from
    // region t_first of t_regions: in `words` the row starts (regions + 1) at w_trs, the
    // search tree's nodes (direction, child 0, child 1) at w_tnodes, its leaf starts at
    // w_tleafs and leaf region lists at w_tleafr, its root t_root (NONE: sequential search);
    // in `reals` the half-space normals (rows × nθ) at r_ta and bounds at r_tb, the laws'
    // gains ((region · nout + k) × nθ) at r_tgain and offsets at r_toff, the box (lo then hi)
    // at r_tbox, the tree's directions (nθ each) at r_tdirs and node values at r_tvals.
    tab: u32,
    t_first: u32,
    t_regions: u32,
    t_root: u32,
    w_trs: u32,
    w_tnodes: u32,
    w_tleafs: u32,
    w_tleafr: u32,
    r_ta: u32,
    r_tb: u32,
    r_tgain: u32,
    r_toff: u32,
    r_tbox: u32,
    r_tdirs: u32,
    r_tvals: u32,
    // Turbulence on stations: per channel its delay behind the probe in steps (i_tdel, nw
    // words; NONE: not a station) and the ring of the field's values at the probe (s_tring,
    // D + 1 slots, field index m at m mod (D + 1); D at i_tdepth, NONE without turbulence).
    i_tdel: u32,
    s_tring: u32,
    // Pads the struct to 576 bytes, a multiple of 16.
    _pad0: u32,
}

@group(0) @binding(0) var<uniform> P: ClosedLoopParams;
@group(0) @binding(1) var<storage, read> words: array<u32>;
@group(0) @binding(2) var<storage, read> reals: array<real>;
@group(0) @binding(3) var<storage, read_write> state: array<real>;
@group(0) @binding(4) var<storage, read_write> istate: array<u32>;
// The per-tick hand-off of a QP law: gather[0] counts the lanes parked in this dispatch,
// gather[1 + q] is the q-th one's lane; its θ at gtheta[q · nθ + j]; the host's answer (the
// nout applied moves) at answers[q · nout + i] when the lane resumes.
@group(0) @binding(5) var<storage, read_write> gather: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read_write> gtheta: array<real>;
@group(0) @binding(7) var<storage, read> answers: array<real>;

// "No channel / no signal".
const NONE: u32 = 0xFFFFFFFFu;
// A search-tree child that is a leaf: TREE_LEAF | leaf index (tree.rs's LEAF).
const TREE_LEAF: u32 = 0x80000000u;
// What `law_step` left the lane doing.
const STOPPED: u32 = 0u;
const RUNNING: u32 = 1u;
const PARKED: u32 = 2u;

// Plan constants at the start of `reals` (closed_loop.rs, `PlanReals`), each rounded to
// `real` on the host as the CPU kernel rounds it.
const R_BOUND: u32 = 0u;
const R_FACTOR: u32 = 1u;
const R_MIN_POSITIVE: u32 = 2u;
const R_MAX_FINITE: u32 = 3u;
const R_TWO_PERCENT: u32 = 4u;
const R_REL: u32 = 5u;
const R_ONE: u32 = 6u;
const R_HALF: u32 = 7u;
const R_QUARTER: u32 = 8u;
// Metric limits (lo, hi) from here on.
const R_METRIC_LIMITS: u32 = 9u;

// Metric accumulator slots per metric (real), from s_macc + 9 · metric.
const M_PEAK: u32 = 0u;
const M_SUM_SQ: u32 = 1u;
const M_MAX: u32 = 2u;
const M_MIN: u32 = 3u;
const M_FIRST: u32 = 4u;
const M_ERR_MAX: u32 = 5u;
const M_ERR_MIN: u32 = 6u;
const M_ERR_PEAK: u32 = 7u;
const M_BAND_STEP: u32 = 8u;
const M_REALS: u32 = 9u;
// … and (u32), from i_macc + 4 · metric.
const MI_PEAK_K: u32 = 0u;
const MI_STEPPED: u32 = 1u;
const MI_LAST_OUT: u32 = 2u;
const MI_EXCEED: u32 = 3u;
const M_WORDS: u32 = 4u;
// Track slots (real), from s_track + 8 · track, and (u32) from i_track + 2 · track.
const T_LO: u32 = 0u;
const T_HI: u32 = 1u;
const T_LO2: u32 = 2u;
const T_HI2: u32 = 3u;
const T_LO3: u32 = 4u;
const T_HI3: u32 = 5u;
const T_ERR2: u32 = 6u;
const T_ERR3: u32 = 7u;
const T_REALS: u32 = 8u;
const TI_SIDE: u32 = 0u;
const TI_CROSSINGS: u32 = 1u;
const T_WORDS: u32 = 2u;

var<private> LN: u32;
var<private> LANE: u32;
var<private> LOOPB: u32;

fn sg(i: u32) -> real {
    return state[i * LN + LANE];
}
fn ss(i: u32, v: real) {
    state[i * LN + LANE] = v;
}
fn ig(i: u32) -> u32 {
    return istate[i * LN + LANE];
}
fn iset(i: u32, v: u32) {
    istate[i * LN + LANE] = v;
}
fn ld(i: u32) -> real {
    return reals[LOOPB + i];
}
fn pr(i: u32) -> real {
    return reals[i];
}

// The CPU's compare-and-select max and min (b only when b > a; NaN keeps a).
fn sel_max(a: real, b: real) -> real {
    return select(a, b, b > a);
}
fn sel_min(a: real, b: real) -> real {
    return select(a, b, b < a);
}

// acc + Σ_j row[j] · v[j] over the concatenation of up to four state segments, folded in
// column order from `acc` (the CPU's `affine_lanes`/`dot_from`).
fn dot4(acc0: real, row: u32, s0: u32, n0: u32, s1: u32, n1: u32, s2: u32, n2: u32, s3: u32, n3: u32) -> real {
    var acc = acc0;
    var c = row;
    for (var j = 0u; j < n0; j++) {
        acc = acc + ld(c) * sg(s0 + j);
        c++;
    }
    for (var j = 0u; j < n1; j++) {
        acc = acc + ld(c) * sg(s1 + j);
        c++;
    }
    for (var j = 0u; j < n2; j++) {
        acc = acc + ld(c) * sg(s2 + j);
        c++;
    }
    for (var j = 0u; j < n3; j++) {
        acc = acc + ld(c) * sg(s3 + j);
        c++;
    }
    return acc;
}

// The 1-cos gust of step kk on channel c, from the lane's gust samples (0 outside them).
fn gust_at(kk: u32, c: u32) -> real {
    if (ig(P.i_gust) == NONE) {
        return 0.0;
    }
    let gb = ig(P.i_gbegin);
    if (kk >= gb && kk - gb < ig(P.i_glen)) {
        return reals[ig(P.i_groff) + (kk - gb) * P.nw + c];
    }
    return 0.0;
}

// acc + Σ_j row[j] · θ[j], the loop record's row against s_theta, folded in column order.
fn dot_theta(acc0: real, row: u32, n: u32) -> real {
    var acc = acc0;
    for (var j = 0u; j < n; j++) {
        acc = acc + ld(row + j) * sg(P.s_theta + j);
    }
    return acc;
}

// The unconstrained minimiser m_u = U θ into s_mu (each row from its first product, as
// nalgebra's gemv forms it), and whether G m_u ≤ w + S θ holds row by row with no allowance
// (QpSolver::solve's shortcut; false for a non-finite m_u).
fn qp_shortcut(nth: u32) -> bool {
    let nmv = P.nmv;
    for (var i = 0u; i < nmv; i++) {
        var v: real = 0.0;
        if (nth > 0u) {
            let row = P.o_ug + i * nth;
            v = ld(row) * sg(P.s_theta);
            for (var j = 1u; j < nth; j++) {
                v = v + ld(row + j) * sg(P.s_theta + j);
            }
        }
        ss(P.s_mu + i, v);
    }
    for (var r = 0u; r < P.ncon; r++) {
        let b = dot_theta(ld(P.o_gw + r), P.o_gs + r * nth, nth);
        var g: real = 0.0;
        for (var j = 0u; j < nmv; j++) {
            g = g + ld(P.o_g + r * nmv + j) * sg(P.s_mu + j);
        }
        if (!(g <= b)) {
            return false;
        }
    }
    return true;
}

// Σ_j reals[at + j] · θ[j] from 0 (a table row against s_theta).
fn table_dot(at: u32, n: u32) -> real {
    var d: real = 0.0;
    for (var j = 0u; j < n; j++) {
        d = d + reals[at + j] * sg(P.s_theta + j);
    }
    return d;
}

// Whether θ satisfies every row of region r of the table (PwaTable::contains).
fn table_holds(r: u32, n: u32) -> bool {
    let row_end = words[P.w_trs + r + 1u];
    for (var i = words[P.w_trs + r]; i < row_end; i++) {
        if (!(table_dot(P.r_ta + i * n, n) <= reals[P.r_tb + i])) {
            return false;
        }
    }
    return true;
}

// The region of the table that holds θ (PwaTable::locate from t_first: the box, then the
// tree's leaf or the regions in stored order), NONE where there is none.
fn table_locate(n: u32) -> u32 {
    for (var j = 0u; j < n; j++) {
        let t = sg(P.s_theta + j);
        if (!(t >= reals[P.r_tbox + j] && t <= reals[P.r_tbox + n + j])) {
            return NONE;
        }
    }
    if (P.t_root == NONE) {
        for (var r = P.t_first; r < P.t_regions; r++) {
            if (table_holds(r, n)) {
                return r;
            }
        }
        return NONE;
    }
    var at = P.t_root;
    loop {
        if ((at & TREE_LEAF) != 0u) {
            break;
        }
        let node = P.w_tnodes + 3u * at;
        let d = table_dot(P.r_tdirs + words[node] * n, n);
        if (d <= reals[P.r_tvals + at]) {
            at = words[node + 1u];
        } else {
            at = words[node + 2u];
        }
    }
    let leaf = P.w_tleafs + (at & ~TREE_LEAF);
    let leaf_end = P.w_tleafr + words[leaf + 1u];
    for (var q = P.w_tleafr + words[leaf]; q < leaf_end; q++) {
        let r = words[q];
        if (r >= P.t_first && table_holds(r, n)) {
            return r;
        }
    }
    return NONE;
}

// Stops the lane at step k with `reason` (1 non-finite, 2 beyond the bound, 3 beyond the
// scale) and state `signal`.
fn stop(k: u32, reason: u32, signal: u32) {
    iset(P.i_alive, 0u);
    iset(P.i_reason, reason);
    iset(P.i_stop_k, k);
    iset(P.i_stop_sig, signal);
}

// Steps 1–4 of step k: STOPPED once the lane has stopped, PARKED when its QP law needs the
// host's solver (θ gathered, the step to be finished by `plant_step` on resume), else RUNNING.
fn law_step(k: u32) -> u32 {
    let nx = P.nx;
    let nu = P.nu;
    let nw = P.nw;
    let nth = 2u * nx + nw + nu + P.n_prev * nw + P.du * nu;

    // 1. References due by step k, in time order.
    var next = ig(P.i_refnext);
    let count = ig(P.i_refcount);
    let rw = ig(P.i_refw);
    let rr = ig(P.i_refr);
    loop {
        if (next >= count) {
            break;
        }
        if (k < words[rw + 2u * next]) {
            break;
        }
        ss(P.s_xref + words[rw + 2u * next + 1u], reals[rr + next]);
        next++;
    }
    iset(P.i_refnext, next);

    // 2. Disturbances: the gust, the reference channels, then turbulence.
    for (var c = 0u; c < nw; c++) {
        ss(P.s_w + c, 0.0);
    }
    if (ig(P.i_gust) != NONE) {
        let gb = ig(P.i_gbegin);
        if (k >= gb && k - gb < ig(P.i_glen)) {
            let base = ig(P.i_groff) + (k - gb) * nw;
            for (var c = 0u; c < nw; c++) {
                ss(P.s_w + c, reals[base + c]);
            }
        }
    }
    for (var r = 0u; r < P.n_refin; r++) {
        let st = words[P.w_refin + 2u * r];
        let ch = words[P.w_refin + 2u * r + 1u];
        ss(P.s_w + ch, sg(P.s_w + ch) + sg(P.s_xref + st));
    }
    let td = ig(P.i_tdepth);
    if (td != NONE) {
        let s0 = sg(P.s_turb);
        let s1 = sg(P.s_turb + 1u);
        let tc = P.s_tcoef;
        let ring = td + 1u;
        ss(P.s_tring + (k + td) % ring, sg(tc + 8u) * s0 + sg(tc + 9u) * s1);
        for (var c = 0u; c < nw; c++) {
            let d = ig(P.i_tdel + c);
            if (d != NONE) {
                ss(P.s_w + c, sg(P.s_w + c) + sg(P.s_tring + (k + td - d) % ring));
            }
        }
        let words4 = philox_block(
            vec2<u32>(ig(P.i_seed_lo), ig(P.i_seed_hi)),
            vec2<u32>(ig(P.i_stream_lo), ig(P.i_stream_hi)),
            vec2<u32>(k + td + 1u, 0u),
        );
        let e0 = normal_from_words(words4.x, words4.y);
        let e1 = normal_from_words(words4.z, words4.w);
        // phi (row-major), gamma_chol (row-major), c.
        ss(P.s_turb, sg(tc) * s0 + sg(tc + 1u) * s1 + sg(tc + 4u) * e0 + sg(tc + 5u) * e1);
        ss(P.s_turb + 1u, sg(tc + 2u) * s0 + sg(tc + 3u) * s1 + sg(tc + 6u) * e0 + sg(tc + 7u) * e1);
    }

    // 3. Divergence of the state the step starts from.
    var norm: real = 0.0;
    var finite = true;
    let max_finite = pr(R_MAX_FINITE);
    for (var i = 0u; i < nx; i++) {
        let v = sg(P.s_x + i);
        // |v| <= MAX is false for ±∞ and NaN, and needs no fast-math-sensitive v − v.
        finite = finite && (abs(v) <= max_finite);
        norm = sel_max(norm, abs(v));
    }
    let scale_until = ig(P.i_scale_until);
    if (!finite) {
        stop(k, 1u, NONE);
        return STOPPED;
    } else if (norm > pr(R_BOUND)) {
        stop(k, 2u, NONE);
        return STOPPED;
    } else if (k <= scale_until) {
        var sigma = sg(P.s_sigma);
        for (var i = 0u; i < nx; i++) {
            sigma = sel_max(sigma, abs(sg(P.s_x + i) - sg(P.s_xref + i)));
        }
        ss(P.s_sigma, sigma);
        if (k == scale_until) {
            ss(P.s_scale, pr(R_FACTOR) * sel_max(sigma, pr(R_MIN_POSITIVE)));
        }
    } else {
        let limit = sg(P.s_scale);
        for (var i = 0u; i < nx; i++) {
            if (!(abs(sg(P.s_x + i) - sg(P.s_xref + i)) <= limit)) {
                stop(k, 3u, i);
                return STOPPED;
            }
        }
    }

    // 4. The law on a controller tick.
    let tick = (k % P.period) == 0u;
    let tick_index = k / P.period;
    if (tick && (tick_index % P.moves) == 0u) {
        var est = P.s_x;
        if (P.kalman != 0u) {
            est = P.s_xe;
        }
        let td = ig(P.i_tdepth);
        for (var i = 0u; i < P.n_prev; i++) {
            for (var c = 0u; c < nw; c++) {
                let nl = ig(P.i_nlead + c);
                let d = ig(P.i_tdel + c);
                var v = sg(P.s_w + c);
                if (nl != NONE || d != NONE) {
                    // The gust's part (0 where it does not act), then the turbulence's.
                    var g: real = 0.0;
                    if (nl != NONE) {
                        if (i < nl) {
                            g = gust_at(k + (i + 1u) * P.period, c);
                        } else if (P.prev_hold != 0u) {
                            g = gust_at(k + nl * P.period, c);
                        }
                    }
                    v = g;
                    if (d != NONE) {
                        let tl = d / P.period;
                        var t: real = 0.0;
                        if (i < tl) {
                            t = sg(P.s_tring + (k + td - d + (i + 1u) * P.period) % (td + 1u));
                        } else if (P.prev_hold != 0u) {
                            t = sg(P.s_tring + (k + td - d + tl * P.period) % (td + 1u));
                        }
                        v = g + t;
                    }
                }
                ss(P.s_prev + i * nw + c, v);
            }
        }
        let nout = P.moves * nu;
        let tail = 2u * nx + nw + nu;
        if (P.zero_law != 0u) {
            for (var i = 0u; i < nout; i++) {
                ss(P.s_unew + i, 0.0);
            }
        } else if (P.qp != 0u) {
            // θ = [x̂; x_ref; w; u_hold; preview; committed], as QpSolver::solve receives it.
            var t = P.s_theta;
            for (var i = 0u; i < nx; i++) {
                ss(t, sg(est + i));
                t++;
            }
            for (var i = 0u; i < nx; i++) {
                ss(t, sg(P.s_xref + i));
                t++;
            }
            for (var i = 0u; i < nw; i++) {
                ss(t, sg(P.s_w + i));
                t++;
            }
            for (var i = 0u; i < nu; i++) {
                ss(t, sg(P.s_uhold + i));
                t++;
            }
            for (var i = 0u; i < P.n_prev * nw; i++) {
                ss(t, sg(P.s_prev + i));
                t++;
            }
            for (var i = 0u; i < P.du * nu; i++) {
                ss(t, sg(P.s_comm + i));
                t++;
            }
            var served = false;
            if (P.shortcut != 0u && qp_shortcut(nth)) {
                for (var i = 0u; i < nout; i++) {
                    ss(P.s_unew + i, sg(P.s_mu + i));
                }
                iset(P.i_qunc, ig(P.i_qunc) + 1u);
                served = true;
            }
            if (!served && P.tab != 0u) {
                let r = table_locate(nth);
                if (r != NONE) {
                    // u = offset_r + gain_r θ (PwaTable::evaluate).
                    for (var i = 0u; i < nout; i++) {
                        let row = r * nout + i;
                        var v = reals[P.r_toff + row];
                        let g = P.r_tgain + row * nth;
                        for (var j = 0u; j < nth; j++) {
                            v = v + reals[g + j] * sg(P.s_theta + j);
                        }
                        ss(P.s_unew + i, v);
                    }
                    iset(P.i_qexp, ig(P.i_qexp) + 1u);
                    served = true;
                }
            }
            if (!served) {
                let q = atomicAdd(&gather[0], 1u);
                atomicStore(&gather[1u + q], LANE);
                for (var j = 0u; j < nth; j++) {
                    gtheta[q * nth + j] = sg(P.s_theta + j);
                }
                iset(P.i_pslot, q);
                iset(P.i_park, 1u);
                return PARKED;
            }
        } else {
            for (var i = 0u; i < nout; i++) {
                let row = P.o_k + i * nth;
                var v = dot4(ld(P.o_k0 + i), row, est, nx, P.s_xref, nx, P.s_w, nw, P.s_uhold, nu);
                v = dot4(v, row + tail, P.s_prev, P.n_prev * nw, P.s_comm, P.du * nu, 0u, 0u, 0u, 0u);
                ss(P.s_unew + i, v);
            }
        }
    }
    return RUNNING;
}

// Steps 4 (the tick's move into u_hold) to 8 of step k.
fn plant_step(k: u32) {
    let nx = P.nx;
    let nu = P.nu;
    let nw = P.nw;
    let ny = P.ny;
    let na = P.na;
    let nm = P.nm;
    let nz = nx + nu + nw;
    let tick = (k % P.period) == 0u;
    let tick_index = k / P.period;
    if (tick) {
        let m = tick_index % P.moves;
        for (var i = 0u; i < nu; i++) {
            ss(P.s_uhold + i, sg(P.s_unew + m * nu + i));
        }
    }

    // 5. Allocation, limiters, mixer, delay.
    for (var j = 0u; j < na; j++) {
        ss(P.s_acmd + j, dot4(ld(P.o_atrim + j), P.o_alloc + j * nu, P.s_uhold, nu, 0u, 0u, 0u, 0u, 0u, 0u));
    }
    var any_clip = false;
    var any_at_now = false;
    for (var j = 0u; j < na; j++) {
        let cmd = sg(P.s_acmd + j);
        var v = cmd;
        // squall's `clip_scale`: the largest finite |position limit| (the `ltol` block's
        // second half), and with a finite rate limit the window's edge |a| + step.
        var scale = ld(P.o_ltol + na + j);
        if (ld(P.o_rfin + j) != 0.0) {
            let aj = sg(P.s_a + j);
            let rs = ld(P.o_rstep + j);
            let lo = aj - rs;
            let hi = aj + rs;
            v = select(v, lo, v < lo);
            v = select(v, hi, v > hi);
            scale = max(scale, abs(aj) + rs);
        }
        let lower = ld(P.o_lo + j);
        let upper = ld(P.o_hi + j);
        v = select(v, lower, v < lower);
        v = select(v, upper, v > upper);
        // squall's `clipped` (src/sim/cpu/closed_loop.rs): changed by more than CLIP_ULPS ulps
        // of the largest magnitude (command, output, limits, rate window), or NaN.
        let c = v != cmd && !(abs(v - cmd) <= CLIP_REL * max(max(abs(v), abs(cmd)), scale));
        iset(P.i_sat + j, ig(P.i_sat + j) + select(0u, 1u, c));
        any_clip = any_clip || c;
        let tol = ld(P.o_ltol + j);
        let at = v >= upper - tol || v <= lower + tol;
        iset(P.i_atlim + j, ig(P.i_atlim + j) + select(0u, 1u, at));
        any_at_now = any_at_now || at;
        ss(P.s_a + j, v);
    }
    iset(P.i_anysat, ig(P.i_anysat) + select(0u, 1u, any_clip));
    if (any_clip) {
        iset(P.i_limited, 1u);
    }
    iset(P.i_anyat, ig(P.i_anyat) + select(0u, 1u, any_at_now));
    if (P.mixer != 0u) {
        for (var j = 0u; j < na; j++) {
            ss(P.s_adev + j, sg(P.s_a + j) - ld(P.o_trim + j));
        }
        for (var i = 0u; i < nu; i++) {
            ss(P.s_uapp + i, dot4(0.0, P.o_back + i * na, P.s_adev, na, 0u, 0u, 0u, 0u, 0u, 0u));
        }
    } else {
        for (var i = 0u; i < nu; i++) {
            ss(P.s_uapp + i, sg(P.s_a + i));
        }
    }
    if (P.delay == 0u) {
        for (var i = 0u; i < nu; i++) {
            ss(P.s_uplant + i, sg(P.s_uapp + i));
        }
    } else {
        let pos = P.s_fifo + (k % P.delay) * nu;
        for (var i = 0u; i < nu; i++) {
            ss(P.s_uplant + i, sg(pos + i));
            ss(pos + i, sg(P.s_uapp + i));
        }
    }

    // 6. Outputs, then the Kalman predictor on a tick.
    for (var i = 0u; i < ny; i++) {
        ss(P.s_y + i, dot4(0.0, P.o_my + i * nz, P.s_x, nx, P.s_uplant, nu, P.s_w, nw, 0u, 0u));
    }
    if (tick) {
        if (P.du > 0u) {
            for (var i = 0u; i < nu; i++) {
                ss(P.s_uest + i, sg(P.s_comm + i));
            }
            for (var i = 0u; i < (P.du - 1u) * nu; i++) {
                ss(P.s_comm + i, sg(P.s_comm + nu + i));
            }
            for (var i = 0u; i < nu; i++) {
                ss(P.s_comm + (P.du - 1u) * nu + i, sg(P.s_uapp + i));
            }
        } else {
            for (var i = 0u; i < nu; i++) {
                ss(P.s_uest + i, sg(P.s_uapp + i));
            }
        }
    }
    if (tick && P.kalman != 0u) {
        for (var r = 0u; r < nm; r++) {
            let pred = dot4(0.0, P.o_key + r * nz, P.s_xe, nx, P.s_uest, nu, P.s_w, nw, 0u, 0u);
            let oi = words[P.w_measured + r];
            var measured = sg(P.s_y + oi);
            // Sensor noise (SensorNoise::at): outputs pair up on one Philox block per step.
            let sd = sg(P.s_nstd + oi);
            if (ig(P.i_noise) != NONE && sd != 0.0) {
                let w4 = philox_block(
                    vec2<u32>(ig(P.i_nseed_lo), ig(P.i_nseed_hi)),
                    vec2<u32>(ig(P.i_nstream_lo), ig(P.i_nstream_hi)),
                    vec2<u32>(k * ((ny + 1u) / 2u) + oi / 2u, 0u),
                );
                var e = normal_from_words(w4.x, w4.y);
                if (oi % 2u == 1u) {
                    e = normal_from_words(w4.z, w4.w);
                }
                measured = measured + sd * e;
            }
            ss(P.s_innov + r, measured - pred);
        }
        for (var i = 0u; i < nx; i++) {
            ss(P.s_v + i, dot4(0.0, P.o_kex + i * nz, P.s_xe, nx, P.s_uest, nu, P.s_w, nw, 0u, 0u));
        }
        for (var i = 0u; i < nx; i++) {
            ss(P.s_xe + i, dot4(sg(P.s_v + i), P.o_kel + i * nm, P.s_innov, nm, 0u, 0u, 0u, 0u, 0u, 0u));
        }
    }

    // 7. Derived signals (actuator extremes, limit excess), metrics, tracks.
    if (na > 0u) {
        var amax = sg(P.s_a);
        var amin = amax;
        var cmax = sg(P.s_acmd);
        var cmin = cmax;
        var excess: real = 0.0;
        for (var j = 0u; j < na; j++) {
            let aj = sg(P.s_a + j);
            let cj = sg(P.s_acmd + j);
            amax = sel_max(amax, aj);
            amin = sel_min(amin, aj);
            cmax = sel_max(cmax, cj);
            cmin = sel_min(cmin, cj);
            excess = sel_max(excess, ld(P.o_dlo + j) - cj);
            excess = sel_max(excess, cj - ld(P.o_dhi + j));
        }
        ss(P.s_ext, amax);
        ss(P.s_ext + 1u, amin);
        ss(P.s_ext + 2u, cmax);
        ss(P.s_ext + 3u, cmin);
        ss(P.s_ext + 4u, excess);
    } else {
        ss(P.s_ext + 4u, 0.0);
    }
    let two = pr(R_TWO_PERCENT);
    for (var mi = 0u; mi < P.nmet; mi++) {
        let v = sg(words[P.w_metrics + 2u * mi]);
        let ma = P.s_macc + M_REALS * mi;
        let mw = P.i_macc + M_WORDS * mi;
        let reference = sg(P.s_mref + mi);
        if (k == 0u) {
            ss(ma + M_FIRST, v);
            let stp = abs(reference - v);
            let stepped = stp > pr(R_REL) * sel_max(abs(reference), pr(R_ONE));
            iset(mw + MI_STEPPED, select(0u, 1u, stepped));
            ss(ma + M_BAND_STEP, two * abs(reference - v));
        }
        let mag = abs(v);
        if (mag > sg(ma + M_PEAK)) {
            ss(ma + M_PEAK, mag);
            iset(mw + MI_PEAK_K, k);
        }
        ss(ma + M_SUM_SQ, sg(ma + M_SUM_SQ) + v * v);
        ss(ma + M_MAX, sel_max(sg(ma + M_MAX), v));
        ss(ma + M_MIN, sel_min(sg(ma + M_MIN), v));
        let e = v - reference;
        ss(ma + M_ERR_MAX, sel_max(sg(ma + M_ERR_MAX), e));
        ss(ma + M_ERR_MIN, sel_min(sg(ma + M_ERR_MIN), e));
        let ae = abs(e);
        var err_peak = sg(ma + M_ERR_PEAK);
        if (ae > err_peak) {
            err_peak = ae;
            ss(ma + M_ERR_PEAK, ae);
        }
        var band = two * err_peak;
        if (ig(mw + MI_STEPPED) != 0u) {
            band = sg(ma + M_BAND_STEP);
        }
        if (ae > band) {
            iset(mw + MI_LAST_OUT, k);
        }
        if (words[P.w_metrics + 2u * mi + 1u] != 0u) {
            let lo = pr(R_METRIC_LIMITS + 2u * mi);
            let hi = pr(R_METRIC_LIMITS + 2u * mi + 1u);
            if (v < lo || v > hi) {
                iset(mw + MI_EXCEED, ig(mw + MI_EXCEED) + 1u);
            }
        }
    }
    iset(P.i_count, k + 1u);
    let half = pr(R_HALF);
    let quarter = pr(R_QUARTER);
    for (var i = 0u; i < nx + na; i++) {
        var v: real;
        if (i < nx) {
            v = sg(P.s_x + i);
        } else {
            v = sg(P.s_acmd + i - nx);
        }
        let ta = P.s_track + T_REALS * i;
        let tw = P.i_track + T_WORDS * i;
        let reference = sg(P.s_tref + i);
        ss(ta + T_LO, sel_min(sg(ta + T_LO), v));
        ss(ta + T_HI, sel_max(sg(ta + T_HI), v));
        if (k >= P.seg_s3) {
            ss(ta + T_LO3, sel_min(sg(ta + T_LO3), v));
            ss(ta + T_HI3, sel_max(sg(ta + T_HI3), v));
            ss(ta + T_ERR3, sel_max(sg(ta + T_ERR3), abs(v - reference)));
            let lo2 = sg(ta + T_LO2);
            let hi2 = sg(ta + T_HI2);
            let mid = half * (lo2 + hi2);
            let width = quarter * (hi2 - lo2);
            var side = 0i;
            if (v > mid + width) {
                side = 1i;
            } else if (v < mid - width) {
                side = -1i;
            }
            if (side != 0i) {
                let old = bitcast<i32>(ig(tw + TI_SIDE));
                if (old != 0i && side != old) {
                    iset(tw + TI_CROSSINGS, ig(tw + TI_CROSSINGS) + 1u);
                }
                iset(tw + TI_SIDE, bitcast<u32>(side));
            }
        } else if (k >= P.seg_s2) {
            ss(ta + T_LO2, sel_min(sg(ta + T_LO2), v));
            ss(ta + T_HI2, sel_max(sg(ta + T_HI2), v));
            ss(ta + T_ERR2, sel_max(sg(ta + T_ERR2), abs(v - reference)));
        }
    }

    // 8. The plant.
    for (var i = 0u; i < nx; i++) {
        ss(P.s_xn + i, dot4(0.0, P.o_mx + i * nz, P.s_x, nx, P.s_uplant, nu, P.s_w, nw, 0u, 0u));
    }
    for (var i = 0u; i < nx; i++) {
        ss(P.s_x + i, sg(P.s_xn + i));
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn closed_loop(@builtin(global_invocation_id) gid: vec3<u32>) {
    LN = P.lanes;
    LANE = gid.x;
    if (LANE >= LN) {
        return;
    }
    if (ig(P.i_alive) == 0u) {
        return;
    }
    LOOPB = P.r_loops + ig(P.i_loop) * P.loop_stride;
    let k_end = P.window.step_begin + P.window.step_count;
    // A lane's own next step: a parked lane is behind the window's until the host answers.
    var k = ig(P.i_k);
    if (ig(P.i_park) != 0u) {
        // Resumed: the host's moves for step k, then the rest of the step.
        let q = ig(P.i_pslot);
        let nout = P.moves * P.nu;
        for (var i = 0u; i < nout; i++) {
            ss(P.s_unew + i, answers[q * nout + i]);
        }
        iset(P.i_park, 0u);
        plant_step(k);
        k++;
    }
    for (; k < k_end; k++) {
        let st = law_step(k);
        if (st == PARKED) {
            break;
        }
        if (st == STOPPED) {
            return;
        }
        plant_step(k);
    }
    iset(P.i_k, k);
}
