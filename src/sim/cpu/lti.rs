//! Batched propagation of many *distinct* dense discrete-time LTI systems on the CPU.
//!
//! Owns: the cache-friendly storage of a batch of systems ([`LtiBatch`]), the fast propagation
//! kernels and their run-time selection (AVX-512, AVX2+FMA, portable), the per-system output
//! metrics ([`LtiMetrics`]) and the straightforward scalar reference ([`propagate_naive`]) that
//! the fast path is tested and benchmarked against.
//!
//! # Model
//! For every system `s` and step `k = 0..K-1`:
//! `x_{k+1} = A_s x_k + b_s w_k`, `y_{k+1} = C_s x_{k+1}` (`p` outputs), `x_0` given (zero by
//! default). The metrics are taken over `y_1..y_K`: peak `|y_j|` and `rms y_j = sqrt(Σ y_j² / K)`.
//!
//! # Why it is laid out like this
//! Every system has its own matrix, so the work is `S` independent matrix–vector recurrences
//! and the speed is decided by how fast matrix entries reach the FMA units. On the target Xeon
//! an FMA with a 512-bit L1 operand sustains ~1.3 per cycle per core, so the kernel is bound by
//! L1 load bandwidth: the design minimises matrix bytes per step and keeps everything else in
//! registers.
//! * **Groups in L1.** A small group of systems is propagated for *all* `K` steps while its
//!   matrices sit in L1 (group size from a per-shape table, ≲ 36 KiB of the 48 KiB L1).
//! * **Column-major 64-byte blocks.** Each matrix column is stored as `nv` blocks of 16 `f32`
//!   / 8 `f64` lanes (one cache line, one zmm register), rows zero-padded. The product is
//!   formed in axpy form, `acc += M[:, j] · x[j]`: one broadcast of `x[j]` feeds `nv` vertical
//!   FMAs and there are no horizontal reductions at all.
//! * **Outputs folded in.** Rows `n..` of the stored matrix hold `C·A` (and `C·b`), so the same
//!   FMAs produce the outputs next to the new state; peak and sum of squares are then
//!   lane-wise vector updates.
//! * **Time lifting.** With lifting `m`, one iteration advances `m` steps:
//!   `x_{k+m} = A^m x_k + Σ_l A^{m-1-l} b w_{k+l}` and `y_{k+t+1}` for `t < m` come from one
//!   `(n + m·p) × (n + m)` matrix–vector product (inputs as `m` extra columns). The matrix data
//!   per step shrink from `≈ n²` to `≈ n²/m + n·p`, which directly raises the load-bound
//!   throughput (×2..×5 at n = 40). `m` is chosen per shape by a load-count cost model
//!   ([`LtiBatch::from_row_major`]); `m = 1` is plain stepping
//!   ([`LtiBatch::from_row_major_with_lift`]). The lifted matrices are formed in `f64`.
//! * **Latency hiding.** The systems of a group are interleaved column by column
//!   (`[group][column][system][block]`, one sequential stream) and their accumulators form
//!   `group × nv × split` independent FMA chains (`split` = interleaved column partial sums),
//!   enough to cover the 4-cycle FMA latency at 2 FMAs per cycle.
//! * **Fixed sizes.** Block counts `nv = 1..=8` have const-generic kernels (fixed trip counts,
//!   accumulators in registers); anything larger uses a row-blocked kernel for any size.
//!
//! The wide kernels are compiled as `#[target_feature]` functions and picked at run time, so
//! the binary stays portable; the only `unsafe` in this file is the call into them after the
//! feature check (`run_isa`). No `std::arch` intrinsics: fixed-size arrays with `mul_add`
//! auto-vectorise to `vfmadd231ps zmm, zmm, [mem]` streams (checked in the disassembly).
//!
//! Results do not depend on the number of threads: each group is computed by one thread in a
//! fixed order and written to its own slots. They do depend (at rounding level) on the kernel
//! flavour and on the lifting.

use std::ops::{Add, Mul};

use rayon::prelude::*;

/// Steps after which the narrow-precision sum-of-squares accumulators are added into `f64`,
/// which keeps the `f32` RMS accurate for long runs at negligible cost.
const FLUSH_STEPS: usize = 256;

/// Largest number of 64-byte row blocks that has a const-generic kernel.
const MAX_FIXED_NV: usize = 8;

/// Floating-point element type of a batch (`f32` or `f64`). Sealed: only those two.
pub trait LtiFloat:
    private::Sealed + Copy + Send + Sync + PartialOrd + Add<Output = Self> + Mul<Output = Self>
{
    /// Additive identity.
    const ZERO: Self;
    /// Name used in reports (`"f32"` / `"f64"`).
    const NAME: &'static str;
    /// Rounds an `f64` to this type.
    fn from_f64(v: f64) -> Self;
    /// Widens to `f64`.
    fn to_f64(self) -> f64;
    /// Fused `self * a + b` with one rounding (`mul_add` of the primitive type).
    fn mul_add(self, a: Self, b: Self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
}

/// Machinery behind [`LtiFloat`] (storage block, per-group job, per-type kernel entry). The
/// items are `pub` only so that the sealed trait can name them; the module is private, so
/// none of it is reachable from outside this file.
mod private {
    use super::Isa;

    /// One 64-byte row block: a cache line, and one zmm register on AVX-512.
    #[derive(Clone, Copy)]
    #[repr(C, align(64))]
    pub struct Lanes<T, const L: usize>(pub [T; L]);

    /// Everything one group's kernel needs; built by `propagate_with`, one per group.
    pub struct GroupJob<'a, T: Sealed> {
        /// States per system.
        pub n: usize,
        /// Outputs per system.
        pub p: usize,
        /// Row blocks per column.
        pub nv: usize,
        /// Time lifting `m`.
        pub lift: usize,
        /// Whether the fixed kernels apply.
        pub fixed: bool,
        /// Number of real steps `K`.
        pub steps: usize,
        /// This group's matrix blocks, `(n + m)·group·nv`.
        pub a: &'a [T::Block],
        /// Disturbance samples, zero-padded to a multiple of `m`.
        pub w: &'a [T],
        /// Initial states of this group's real systems (`n` each), if any.
        pub x0: Option<&'a [T]>,
        /// Output: peaks, `group·p`.
        pub peak: &'a mut [f64],
        /// Output: RMS, `group·p`.
        pub rms: &'a mut [f64],
    }

    /// Per-type storage block and kernel entry; not implementable outside this module.
    pub trait Sealed: Sized {
        /// One 64-byte, 64-byte aligned block of lanes.
        type Block: Copy + Send + Sync;
        /// Lanes per block.
        const LANES: usize;
        /// The all-zero block.
        const ZERO_BLOCK: Self::Block;
        /// Mutable view of a block's lanes.
        fn lanes_mut(b: &mut Self::Block) -> &mut [Self];
        /// Systems per group for a fixed-kernel block count `nv`.
        fn group_size(nv: usize) -> usize;
        /// Propagates one group with the given instruction set.
        fn run_group(isa: Isa, job: &mut GroupJob<'_, Self>);
    }
}

impl<T: LtiFloat, const L: usize> Lanes<T, L> {
    const ZERO: Self = Lanes([T::ZERO; L]);

    /// `self · s + acc` lane-wise (one broadcast, one vector FMA).
    #[inline(always)]
    fn fma_scalar<M: Madd>(self, s: T, acc: Self) -> Self {
        Lanes(std::array::from_fn(|l| M::madd(self.0[l], s, acc.0[l])))
    }

    /// `self · m + acc` lane-wise.
    #[inline(always)]
    fn fma_lanes<M: Madd>(self, m: Self, acc: Self) -> Self {
        Lanes(std::array::from_fn(|l| M::madd(self.0[l], m.0[l], acc.0[l])))
    }

    /// `self + o` lane-wise.
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Lanes(std::array::from_fn(|l| self.0[l] + o.0[l]))
    }

    /// `max(self, |v|)` lane-wise; a plain compare so it maps onto one `vmaxps`.
    #[inline(always)]
    fn max_abs(self, v: Self) -> Self {
        Lanes(std::array::from_fn(|l| {
            let a = v.0[l].abs();
            if a > self.0[l] { a } else { self.0[l] }
        }))
    }
}

/// How a kernel forms `a·b + c`.
trait Madd {
    /// `a·b + c`.
    fn madd<T: LtiFloat>(a: T, b: T, c: T) -> T;
}

/// One rounding via the hardware FMA (only used where FMA is known to exist: without it
/// `mul_add` becomes a slow library call).
struct Fused;

impl Madd for Fused {
    #[inline(always)]
    fn madd<T: LtiFloat>(a: T, b: T, c: T) -> T {
        a.mul_add(b, c)
    }
}

/// Separate multiply and add, for targets without FMA.
#[cfg_attr(any(target_arch = "aarch64", target_feature = "fma"), allow(dead_code))]
struct Unfused;

impl Madd for Unfused {
    #[inline(always)]
    fn madd<T: LtiFloat>(a: T, b: T, c: T) -> T {
        a * b + c
    }
}

/// Multiply–add of the portable kernels: fused where the compilation target guarantees FMA.
#[cfg(any(target_arch = "aarch64", target_feature = "fma"))]
type PortableMadd = Fused;
/// Multiply–add of the portable kernels: fused where the compilation target guarantees FMA.
#[cfg(not(any(target_arch = "aarch64", target_feature = "fma")))]
type PortableMadd = Unfused;

use crate::simd::{Isa, IsaKernels, run_isa};
use private::{GroupJob, Lanes};

/// `S` dense systems with `n` states, one disturbance input and `p` outputs, stored in the
/// kernel layout described in the module docs: per system the `(n + m·p) × (n + m)` lifted
/// matrix, column-major in 64-byte blocks, systems interleaved in groups.
pub struct LtiBatch<T: LtiFloat> {
    /// States per system.
    n: usize,
    /// Outputs per system.
    p: usize,
    /// Number of real systems (the last group may be padded with zero systems).
    systems: usize,
    /// Steps advanced per kernel iteration (`m`, time lifting; 1 = plain stepping).
    lift: usize,
    /// Row blocks per column (`ceil((n + m·p) / LANES)`).
    nv: usize,
    /// Systems per interleaved group.
    group: usize,
    /// Whether a const-generic kernel handles this shape (`nv <= MAX_FIXED_NV`).
    fixed: bool,
    /// `[group][column][system][block]`, `n + m` columns (states, then the `m` inputs).
    a: Vec<T::Block>,
}

/// One row-major `(rows × n)·(n × n)` product of the set-up (the powers of `A`), as a job
/// so that it can run through [`run_isa`] with FMA and wide vectors where available.
struct MatMul<'a> {
    /// Inner and column dimension.
    n: usize,
    /// Left factor, `rows × n`.
    x: &'a [f64],
    /// Right factor, `n × n`.
    y: &'a [f64],
    /// Product, `rows × n`, zero on entry.
    out: Vec<f64>,
}

/// [`MatMul`] with a register-blocked micro-kernel: a `6 × 16` tile of the product stays in
/// 12 vector accumulators (12 independent FMA chains) while `k` runs over the inner
/// dimension, so each loaded 8-lane block of `y` feeds 6 FMAs. Operands are first copied
/// with zero padding (columns of `y` to a multiple of 16, rows of `x` to a multiple of 6).
#[inline(always)]
#[allow(clippy::needless_range_loop, reason = "fixed index loops unroll into registers")]
fn matmul_impl<M: Madd>(job: &mut MatMul<'_>) {
    /// Rows per tile.
    const R: usize = 6;
    /// 8-lane blocks per tile row.
    const CB: usize = 2;
    let n = job.n;
    let rows = job.out.len() / n.max(1);
    let stride = n.div_ceil(8 * CB) * 8 * CB;
    let mut y = vec![0.0; n * stride];
    for (dst, src) in y.chunks_exact_mut(stride).zip(job.y.chunks_exact(n)) {
        dst[..n].copy_from_slice(src);
    }
    let mut x = vec![0.0; rows.div_ceil(R) * R * n];
    x[..rows * n].copy_from_slice(&job.x[..rows * n]);
    let (yb, _) = y.as_chunks::<8>(); // [k][8-lane block]
    let nb = stride / 8;
    for (r0, xt) in x.chunks_exact(R * n).enumerate().map(|(t, xt)| (t * R, xt)) {
        for c in (0..nb).step_by(CB) {
            let mut acc = [[Lanes::<f64, 8>::ZERO; CB]; R];
            for k in 0..n {
                // Keeps LLVM's loop vectoriser off this loop (see `sub_group_fixed`).
                let k = std::hint::black_box(k);
                let yk: [Lanes<f64, 8>; CB] = std::array::from_fn(|b| Lanes(yb[k * nb + c + b]));
                for r in 0..R {
                    let xr = xt[r * n + k];
                    for b in 0..CB {
                        acc[r][b] = yk[b].fma_scalar::<M>(xr, acc[r][b]);
                    }
                }
            }
            for r in 0..R.min(rows - r0) {
                let orow = &mut job.out[(r0 + r) * n..(r0 + r + 1) * n];
                for (i, o) in orow.iter_mut().enumerate().skip(c * 8).take(CB * 8) {
                    *o = acc[r][i / 8 - c].0[i % 8];
                }
            }
        }
    }
}

/// Flavours of [`matmul_impl`].
mod matmul_kernels {
    use super::*;

    /// AVX-512 flavour.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,fma")]
    pub(super) fn avx512(job: &mut MatMul<'_>) {
        matmul_impl::<Fused>(job)
    }

    /// AVX2 + FMA flavour.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn avx2(job: &mut MatMul<'_>) {
        matmul_impl::<Fused>(job)
    }

    /// Base-target flavour.
    pub(super) fn portable(job: &mut MatMul<'_>) {
        matmul_impl::<PortableMadd>(job)
    }
}

/// `x · y` for row-major `x` (`rows × n`) and `y` (`n × n`) with the fastest flavour the CPU
/// supports; for set-up code elsewhere in the crate (the benchmark workload).
pub(crate) fn matmul_f64(n: usize, x: &[f64], y: &[f64], rows: usize) -> Vec<f64> {
    matmul(Isa::best(), n, x, y, rows)
}

/// `x · y` for row-major `x` (`rows × n`) and `y` (`n × n`).
fn matmul(isa: Isa, n: usize, x: &[f64], y: &[f64], rows: usize) -> Vec<f64> {
    let mut job = MatMul { n, x: &x[..rows * n], y: &y[..n * n], out: vec![0.0; rows * n] };
    let kernels = IsaKernels {
        #[cfg(target_arch = "x86_64")]
        avx512: matmul_kernels::avx512,
        #[cfg(target_arch = "x86_64")]
        avx2: matmul_kernels::avx2,
        portable: matmul_kernels::portable,
    };
    run_isa(isa, &kernels, &mut job);
    job.out
}

/// The lifted system of one plant, dense `f64`, column-major `rows × cols` with
/// `rows = n + m·p` and `cols = n + m`:
/// rows `0..n` map `(x_k, w_k..w_{k+m-1})` to `x_{k+m}`
/// (`A^m` and `A^{m-1-l} b`), row `n + t·p + j` to `y_j(k+t+1)` (`C A^{t+1}` and
/// `C A^{t-l} b` for `l ≤ t`, else 0).
fn lifted_system(
    isa: Isa,
    n: usize,
    p: usize,
    m: usize,
    a: &[f64],
    b: &[f64],
    c: &[f64],
) -> Vec<f64> {
    let matmul = |x: &[f64], y: &[f64], rows: usize| matmul(isa, n, x, y, rows);
    // A^m by binary powering (≤ 2·log2(m) products, so the set-up stays cheap).
    let mut am: Option<Vec<f64>> = None;
    let mut base = a.to_vec();
    let mut e = m;
    while e > 0 {
        if e & 1 == 1 {
            am = Some(match am {
                Some(acc) => matmul(&acc, &base, n),
                None => base.clone(),
            });
        }
        e >>= 1;
        if e > 0 {
            base = matmul(&base, &base, n);
        }
    }
    let am = am.unwrap_or_else(|| a.to_vec());
    // u_t = A^t b, t = 0..m-1.
    let mut u = vec![b.to_vec()];
    for t in 1..m {
        let prev = &u[t - 1];
        u.push((0..n).map(|r| (0..n).map(|j| a[r * n + j] * prev[j]).sum()).collect());
    }
    // R_t = C A^{t+1}, t = 0..m-1 (p × n each).
    let mut rt = vec![matmul(c, a, p)];
    for t in 1..m {
        let next = matmul(&rt[t - 1], a, p);
        rt.push(next);
    }
    // d_t = C A^t b.
    let d: Vec<Vec<f64>> = u
        .iter()
        .map(|ut| (0..p).map(|j| (0..n).map(|r| c[j * n + r] * ut[r]).sum()).collect())
        .collect();
    let rows = n + m * p;
    let mut out = vec![0.0; rows * (n + m)];
    for j in 0..n {
        let col = &mut out[j * rows..(j + 1) * rows];
        for r in 0..n {
            col[r] = am[r * n + j];
        }
        for (t, rtt) in rt.iter().enumerate() {
            for jj in 0..p {
                col[n + t * p + jj] = rtt[jj * n + j];
            }
        }
    }
    for l in 0..m {
        let col = &mut out[(n + l) * rows..(n + l + 1) * rows];
        col[..n].copy_from_slice(&u[m - 1 - l]);
        for t in l..m {
            for jj in 0..p {
                col[n + t * p + jj] = d[t - l][jj];
            }
        }
    }
    out
}

/// Largest time lifting the automatic choice considers.
pub const MAX_LIFT: usize = 8;

/// L1 data the matrices of one group should stay within (of 48 KiB on the target Xeon).
const L1_BUDGET: usize = 36 * 1024;

/// Blocks per column and group size for `n` states, `p` outputs and lifting `m`.
fn shape<T: LtiFloat>(n: usize, p: usize, m: usize) -> (usize, usize, bool) {
    // `p.max(1)`: the fixed kernels also need rows n..n+m of the state buffer for the inputs.
    let nv = (n + m * p.max(1)).div_ceil(T::LANES).max(1);
    let fixed = nv <= MAX_FIXED_NV;
    (nv, if fixed { T::group_size(nv) } else { 1 }, fixed)
}

/// Automatic lifting: the `m` in `1..=MAX_LIFT` with the least estimated 64-byte block loads
/// per step: `(n + m)·nv` matrix blocks + a quarter per broadcast + the metric blocks, per `m`
/// steps, doubled when the group's matrices overflow L1. Only a clearly better (> 3 %) larger
/// `m` replaces a smaller one, as larger `m` costs set-up time.
fn choose_lift<T: LtiFloat>(n: usize, p: usize) -> usize {
    let mut best = (f64::INFINITY, 1);
    for m in 1..=MAX_LIFT {
        let (nv, group, _) = shape::<T>(n, p, m);
        let cols = n + m;
        let metric_blocks = nv - n / T::LANES;
        let mut cost = (cols * nv) as f64 + 0.25 * cols as f64 + 2.0 * metric_blocks as f64;
        if group * cols * nv * 64 > L1_BUDGET {
            cost *= 2.0;
        }
        cost /= m as f64;
        if cost < best.0 * 0.97 {
            best = (cost, m);
        }
    }
    best.1
}

impl<T: LtiFloat> LtiBatch<T> {
    /// Builds a batch from row-major `f64` data: `a` holds `S·n·n` (system after system, each
    /// row-major), `b` holds `S·n`, `c` holds `S·p·n` (each `p × n` row-major). The time
    /// lifting `m` is chosen automatically (see [`LtiBatch::from_row_major_with_lift`]) by a
    /// cost model of the propagation alone. Forming `A^m` costs `O(n³ log m)` per system once;
    /// measured at n = 40, m = 8 on one core of the 2-core Xeon: ≈ 30 µs more set-up per
    /// system than `m = 1`, ≈ 38 µs less propagation per 1000 steps, so it pays off from
    /// about 1000 steps (or when one batch is propagated through several disturbances).
    ///
    /// # Panics
    /// If `n == 0` or the slice lengths are inconsistent.
    pub fn from_row_major(n: usize, p: usize, a: &[f64], b: &[f64], c: &[f64]) -> Self {
        Self::from_row_major_with_lift(n, p, a, b, c, choose_lift::<T>(n.max(1), p))
    }

    /// As [`LtiBatch::from_row_major`] with an explicit time lifting `lift = m ≥ 1`: each kernel
    /// iteration advances `m` steps at once, `x_{k+m} = A^m x_k + Σ_l A^{m-1-l} b w_{k+l}`,
    /// and produces the `m` outputs `y_{k+1..k+m}` from the same matrix–vector product. The
    /// results are those of plain stepping up to rounding; the matrix data per step shrink by
    /// about `m·n / (n + m·p)`, which is what bounds the kernel. `m = 1` is plain stepping.
    /// The lifted matrices are formed in `f64` before rounding to `T`.
    ///
    /// # Panics
    /// If `n == 0`, `lift == 0` or the slice lengths are inconsistent.
    pub fn from_row_major_with_lift(
        n: usize,
        p: usize,
        a: &[f64],
        b: &[f64],
        c: &[f64],
        lift: usize,
    ) -> Self {
        assert!(n > 0, "LtiBatch needs at least one state");
        assert!(lift > 0, "lift must be at least 1");
        assert!(a.len().is_multiple_of(n * n), "a must hold S·n·n values");
        let systems = a.len() / (n * n);
        assert_eq!(b.len(), systems * n, "b must hold S·n values");
        assert_eq!(c.len(), systems * p * n, "c must hold S·p·n values");
        let m = lift;
        let lanes = T::LANES;
        let (nv, group, fixed) = shape::<T>(n, p, m);
        let cols = n + m;
        let rows = n + m * p;
        let groups = systems.div_ceil(group);
        let isa = Isa::best();
        let mut store = vec![T::ZERO_BLOCK; groups * cols * group * nv];
        if systems > 0 {
            store.par_chunks_mut(cols * group * nv).enumerate().for_each(|(g, ga)| {
                for q in 0..group {
                    let s = g * group + q;
                    if s >= systems {
                        break;
                    }
                    let lifted = lifted_system(
                        isa,
                        n,
                        p,
                        m,
                        &a[s * n * n..(s + 1) * n * n],
                        &b[s * n..(s + 1) * n],
                        &c[s * p * n..(s + 1) * p * n],
                    );
                    for (j, src) in lifted.chunks_exact(rows).enumerate() {
                        let dst = &mut ga[(j * group + q) * nv..(j * group + q + 1) * nv];
                        for (blk, vals) in dst.iter_mut().zip(src.chunks(lanes)) {
                            for (d, &v) in T::lanes_mut(blk).iter_mut().zip(vals) {
                                *d = T::from_f64(v);
                            }
                        }
                    }
                }
            });
        }
        LtiBatch { n, p, systems, lift: m, nv, group, fixed, a: store }
    }

    /// Number of systems `S`.
    pub fn systems(&self) -> usize {
        self.systems
    }

    /// States per system `n`.
    pub fn states(&self) -> usize {
        self.n
    }

    /// Outputs per system `p`.
    pub fn outputs(&self) -> usize {
        self.p
    }

    /// Steps advanced per kernel iteration (time lifting `m`; 1 = plain stepping).
    pub fn lift(&self) -> usize {
        self.lift
    }

    /// Which kernel [`propagate`] will use on this CPU, e.g. `"avx512/fixed nv=4 group=2 lift=8"`.
    pub fn kernel_name(&self) -> String {
        let isa = Isa::best().name();
        if self.fixed {
            format!("{isa}/fixed nv={} group={} lift={}", self.nv, self.group, self.lift)
        } else {
            format!("{isa}/blocked nv={} lift={}", self.nv, self.lift)
        }
    }
}

/// Per-system output metrics, `S·p` values each, index `s·p + j`.
#[derive(Clone, Debug, PartialEq)]
pub struct LtiMetrics {
    /// Peak `|y_j|` over steps `1..=K`.
    pub peak_abs: Vec<f64>,
    /// `sqrt(Σ_k y_j(k)² / K)` over steps `1..=K` (0 when `K == 0`).
    pub rms: Vec<f64>,
}

/// Propagates every system of `batch` through the `K` disturbance samples `w` (shared by all
/// systems) from `x0` (`S·n` values, zero when `None`), in parallel on the current rayon pool,
/// with the fastest kernel the CPU supports. Deterministic for any number of threads.
///
/// # Panics
/// If `x0` is given with a length other than `S·n`.
pub fn propagate<T: LtiFloat>(batch: &LtiBatch<T>, w: &[f64], x0: Option<&[f64]>) -> LtiMetrics {
    propagate_with(batch, w, x0, Isa::best())
}

/// [`propagate`] with an explicit kernel flavour (the tests cover every flavour).
fn propagate_with<T: LtiFloat>(
    batch: &LtiBatch<T>,
    w: &[f64],
    x0: Option<&[f64]>,
    isa: Isa,
) -> LtiMetrics {
    let (n, p, s, gl, m) = (batch.n, batch.p, batch.systems, batch.group, batch.lift);
    if let Some(x0) = x0 {
        assert_eq!(x0.len(), s * n, "x0 must hold S·n values");
    }
    // Zero inputs past K complete the last lifted block; its outputs past K are ignored.
    let mut wt: Vec<T> = w.iter().map(|&v| T::from_f64(v)).collect();
    wt.resize(w.len().div_ceil(m) * m, T::ZERO);
    let x0t: Option<Vec<T>> = x0.map(|x| x.iter().map(|&v| T::from_f64(v)).collect());
    let groups = s.div_ceil(gl);
    let mut peak = vec![0.0; groups * gl * p];
    let mut rms = vec![0.0; groups * gl * p];
    let per_a = (n + m) * gl * batch.nv;
    let run = |g: usize, pk: &mut [f64], rm: &mut [f64]| {
        let x0g =
            x0t.as_deref().map(|x| &x[(g * gl * n).min(s * n)..((g + 1) * gl * n).min(s * n)]);
        let mut job = GroupJob {
            n,
            p,
            nv: batch.nv,
            lift: m,
            fixed: batch.fixed,
            steps: w.len(),
            a: &batch.a[g * per_a..(g + 1) * per_a],
            w: &wt,
            x0: x0g,
            peak: pk,
            rms: rm,
        };
        T::run_group(isa, &mut job);
    };
    // One work item per group; each writes only its own output slots, so the result is the
    // same whichever thread runs it.
    if p == 0 {
        (0..groups).into_par_iter().for_each(|g| run(g, &mut [], &mut []));
    } else {
        peak.par_chunks_mut(gl * p)
            .zip(rms.par_chunks_mut(gl * p))
            .enumerate()
            .for_each(|(g, (pk, rm))| run(g, pk, rm));
    }
    peak.truncate(s * p);
    rms.truncate(s * p);
    LtiMetrics { peak_abs: peak, rms }
}

/// Output bookkeeping shared by both kernels: `f64` sums of squares per output lane and the
/// exact scalar handling of a final, partial lifted block.
struct OutAcc {
    /// Outputs per system.
    p: usize,
    /// Time lifting.
    m: usize,
    /// `[system][t][j]` sums of `y²` flushed from the vector accumulators.
    sum: Vec<f64>,
    /// `[system][j]` peak from scalar updates (blocked kernel, partial block).
    peak: Vec<f64>,
}

impl OutAcc {
    /// Zeroed accumulators for `g` systems.
    fn new(g: usize, p: usize, m: usize) -> Self {
        OutAcc { p, m, sum: vec![0.0; g * m * p], peak: vec![0.0; g * p] }
    }

    /// Scalar update with output `j` of system `q` at lifted time `t`.
    #[inline]
    fn scalar(&mut self, q: usize, t: usize, j: usize, y: f64) {
        let i = q * self.p + j;
        self.peak[i] = self.peak[i].max(y.abs());
        self.sum[(q * self.m + t) * self.p + j] += y * y;
    }

    /// Writes peak (max of `vec_peak(q, t, j)` and the scalar peak) and RMS over `k` steps
    /// for system `q` into slot `q0 + q`.
    fn finish(
        &self,
        g: usize,
        q0: usize,
        k: usize,
        vec_peak: impl Fn(usize, usize, usize) -> f64,
        peak: &mut [f64],
        rms: &mut [f64],
    ) {
        let (p, m) = (self.p, self.m);
        for q in 0..g {
            for j in 0..p {
                let mut pk = self.peak[q * p + j];
                let mut ss = 0.0;
                for t in 0..m {
                    pk = pk.max(vec_peak(q, t, j));
                    ss += self.sum[(q * m + t) * p + j];
                }
                peak[(q0 + q) * p + j] = pk;
                rms[(q0 + q) * p + j] = if k > 0 { (ss / k as f64).sqrt() } else { 0.0 };
            }
        }
    }
}

/// Const-generic kernel for one layout group of `GL` interleaved systems with `NV` row blocks,
/// processed `G` systems at a time (`G == GL` for AVX-512; narrower ISAs have fewer registers
/// and take the group in strided sub-groups) with `S2` interleaved column partial sums.
#[inline(always)]
fn kernel_fixed<
    T,
    M,
    const L: usize,
    const NV: usize,
    const GL: usize,
    const G: usize,
    const S2: usize,
>(
    job: &mut GroupJob<'_, T>,
) where
    T: LtiFloat + private::Sealed<Block = Lanes<T, L>>,
    M: Madd,
{
    let cols = job.n + job.lift;
    let (blocks, _) = job.a.as_chunks::<NV>();
    let (blocks, _) = blocks.as_chunks::<GL>();
    let Some(blocks) = blocks.get(..cols) else {
        panic!("LtiBatch layout invariant violated");
    };
    let mut q0 = 0;
    while q0 + G <= GL {
        sub_group_fixed::<T, M, L, NV, GL, G, S2>(job, blocks, q0);
        q0 += G;
    }
}

/// Propagates systems `q0..q0+G` of a layout group for all steps; see [`kernel_fixed`].
#[inline(always)]
#[allow(clippy::needless_range_loop, reason = "fixed index loops unroll into registers")]
fn sub_group_fixed<
    T,
    M,
    const L: usize,
    const NV: usize,
    const GL: usize,
    const G: usize,
    const S2: usize,
>(
    job: &mut GroupJob<'_, T>,
    cols: &[[[Lanes<T, L>; NV]; GL]],
    q0: usize,
) where
    T: LtiFloat + private::Sealed<Block = Lanes<T, L>>,
    M: Madd,
{
    let (n, p, m, k) = (job.n, job.p, job.lift, job.steps);
    // All n + m columns are handled alike: the block's inputs are written into rows n..n+m
    // of each system's broadcast source `x` (rows that held the previous block's outputs).
    // One uniform column loop keeps LLVM from turning a separate input loop into gathers.
    let (pairs, rest) = cols.as_chunks::<S2>();
    let j_rest = pairs.len() * S2;
    // Output rows are n..n+m·p: blocks ov0..NV hold them (plus some state or padding lanes,
    // which are harmless to track).
    let ov0 = n / L;
    let lane = |x: &[[Lanes<T, L>; NV]; G], q: usize, r: usize| x[q][r / L].0[r % L];
    let mut x = [[Lanes::<T, L>::ZERO; NV]; G];
    if let Some(x0) = job.x0 {
        for (q, xq) in x.iter_mut().enumerate() {
            let s = q0 + q;
            if let Some(init) = x0.get(s * n..(s + 1) * n) {
                for (j, &v) in init.iter().enumerate() {
                    xq[j / L].0[j % L] = v;
                }
            }
        }
    }
    let mut peak = [[Lanes::<T, L>::ZERO; NV]; G];
    let mut ss = [[Lanes::<T, L>::ZERO; NV]; G];
    let mut out = OutAcc::new(G, p, m);
    let full_blocks = k / m;
    let flush_every = (FLUSH_STEPS / m).max(1);
    // Countdown rather than `blk % flush_every`: a division per block is noticeable for n ≈ 10.
    let mut until_flush = flush_every;
    let flush = |ss: &mut [[Lanes<T, L>; NV]; G], out: &mut OutAcc| {
        for q in 0..G {
            for t in 0..m {
                for j in 0..p {
                    let r = n + t * p + j;
                    out.sum[(q * m + t) * p + j] += ss[q][r / L].0[r % L].to_f64();
                }
            }
            ss[q] = [Lanes::ZERO; NV];
        }
    };
    for (blk, wb) in job.w.chunks_exact(m).enumerate() {
        for xq in x.iter_mut() {
            for (l, &wl) in wb.iter().enumerate() {
                xq[(n + l) / L].0[(n + l) % L] = wl;
            }
        }
        // G·NV·S2 independent accumulator chains, all in registers.
        let mut acc = [[[Lanes::<T, L>::ZERO; NV]; G]; S2];
        for (jp, pair) in pairs.iter().enumerate() {
            // Opaque to LLVM's loop vectoriser, which would otherwise "vectorise" the column
            // loop across columns with gathers (it did for nv = 1) and force the accumulators
            // out of registers. Costs one register move per column; never affects results.
            let jp = std::hint::black_box(jp);
            for s in 0..S2 {
                let j = jp * S2 + s;
                for q in 0..G {
                    let xj = x[q][j / L].0[j % L];
                    for v in 0..NV {
                        acc[s][q][v] = pair[s][q0 + q][v].fma_scalar::<M>(xj, acc[s][q][v]);
                    }
                }
            }
        }
        for (jr, col) in rest.iter().enumerate() {
            let j = std::hint::black_box(j_rest + jr);
            for q in 0..G {
                let xj = x[q][j / L].0[j % L];
                for v in 0..NV {
                    acc[0][q][v] = col[q0 + q][v].fma_scalar::<M>(xj, acc[0][q][v]);
                }
            }
        }
        for s in 1..S2 {
            for q in 0..G {
                for v in 0..NV {
                    acc[0][q][v] = acc[0][q][v].add(acc[s][q][v]);
                }
            }
        }
        x = acc[0];
        if blk < full_blocks {
            for q in 0..G {
                for v in ov0..NV {
                    peak[q][v] = peak[q][v].max_abs(x[q][v]);
                    ss[q][v] = x[q][v].fma_lanes::<M>(x[q][v], ss[q][v]);
                }
            }
            until_flush -= 1;
            if until_flush == 0 {
                until_flush = flush_every;
                flush(&mut ss, &mut out);
            }
        } else {
            // Final partial block: only the first k - blk·m output times are real.
            for q in 0..G {
                for t in 0..k - blk * m {
                    for j in 0..p {
                        out.scalar(q, t, j, lane(&x, q, n + t * p + j).to_f64());
                    }
                }
            }
        }
    }
    flush(&mut ss, &mut out);
    out.finish(G, q0, k, |q, t, j| lane(&peak, q, n + t * p + j).to_f64(), job.peak, job.rms);
}

/// Row-blocked kernel for any size (one system per group): each iteration computes the new
/// lifted state `RB` row blocks at a time over all columns, with the accumulators in
/// registers. Used where the fixed kernels stop (`nv > MAX_FIXED_NV`; such matrices exceed L1
/// anyway).
#[inline(always)]
fn kernel_blocked<T, M, const L: usize>(job: &mut GroupJob<'_, T>)
where
    T: LtiFloat + private::Sealed<Block = Lanes<T, L>>,
    M: Madd,
{
    let (n, p, nv, m, k) = (job.n, job.p, job.nv, job.lift, job.steps);
    let a = &job.a[..(n + m) * nv];
    let mut x = vec![Lanes::<T, L>::ZERO; nv];
    let mut xn = vec![Lanes::<T, L>::ZERO; nv];
    if let Some(init) = job.x0.and_then(|x0| x0.get(..n)) {
        for (j, &v) in init.iter().enumerate() {
            x[j / L].0[j % L] = v;
        }
    }
    let mut out = OutAcc::new(1, p, m);
    for (blk, wb) in job.w.chunks_exact(m).enumerate() {
        let mut v0 = 0;
        while v0 + 4 <= nv {
            row_block::<T, M, L, 4>(a, nv, n, v0, &x, wb, &mut xn);
            v0 += 4;
        }
        match nv - v0 {
            1 => row_block::<T, M, L, 1>(a, nv, n, v0, &x, wb, &mut xn),
            2 => row_block::<T, M, L, 2>(a, nv, n, v0, &x, wb, &mut xn),
            3 => row_block::<T, M, L, 3>(a, nv, n, v0, &x, wb, &mut xn),
            _ => {}
        }
        std::mem::swap(&mut x, &mut xn);
        for t in 0..m.min(k - blk * m) {
            for j in 0..p {
                let r = n + t * p + j;
                out.scalar(0, t, j, x[r / L].0[r % L].to_f64());
            }
        }
    }
    out.finish(1, 0, k, |_, _, _| 0.0, job.peak, job.rms);
}

/// Rows `v0·L .. (v0+RB)·L` of the lifted product into `xn`, two column partial sums.
#[inline(always)]
#[allow(clippy::too_many_arguments, reason = "hot inner helper, kept flat for inlining")]
#[allow(clippy::needless_range_loop, reason = "fixed index loops unroll into registers")]
fn row_block<T, M, const L: usize, const RB: usize>(
    a: &[Lanes<T, L>],
    nv: usize,
    n: usize,
    v0: usize,
    x: &[Lanes<T, L>],
    wb: &[T],
    xn: &mut [Lanes<T, L>],
) where
    T: LtiFloat,
    M: Madd,
{
    let mut acc = [[Lanes::<T, L>::ZERO; RB]; 2];
    for (j, col) in a.chunks_exact(nv).enumerate() {
        // See `sub_group_fixed`: keeps the loop vectoriser away from the column loop.
        let j = std::hint::black_box(j);
        let xj = if j < n { x[j / L].0[j % L] } else { wb[j - n] };
        let Some(blk) = col.get(v0..v0 + RB) else {
            break;
        };
        let h = j & 1;
        for v in 0..RB {
            acc[h][v] = blk[v].fma_scalar::<M>(xj, acc[h][v]);
        }
    }
    for v in 0..RB {
        xn[v0 + v] = acc[0][v].add(acc[1][v]);
    }
}

/// Implements [`LtiFloat`] for a primitive float with its kernel table.
///
/// Table rows: `nv => (group, split)` for AVX-512 (group = layout group size; chosen so the
/// group's matrices take ≲ 32 KiB of the 48 KiB L1 and `group·nv·split` accumulators fit the
/// 32 zmm registers next to `2·group` metric registers) and `(sub_group, split)` for AVX2 and
/// portable (a 64-byte block is two ymm registers there, of which there are only 16).
macro_rules! impl_lti_float {
    ($t:ident, $lanes:literal, $modname:ident,
     [$($nv:literal => ($gl:literal, $s2:literal), ($g2:literal, $s22:literal)),* $(,)?]) => {
        impl LtiFloat for $t {
            const ZERO: Self = 0.0;
            const NAME: &'static str = stringify!($t);
            #[inline(always)]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                f64::from(self)
            }
            #[inline(always)]
            fn mul_add(self, a: Self, b: Self) -> Self {
                <$t>::mul_add(self, a, b)
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
        }

        impl private::Sealed for $t {
            type Block = Lanes<$t, $lanes>;
            const LANES: usize = $lanes;
            const ZERO_BLOCK: Self::Block = Lanes([0.0; $lanes]);
            fn lanes_mut(b: &mut Self::Block) -> &mut [Self] {
                &mut b.0
            }
            fn group_size(nv: usize) -> usize {
                match nv {
                    $($nv => $gl,)*
                    _ => 1,
                }
            }
            fn run_group(isa: Isa, job: &mut GroupJob<'_, Self>) {
                let kernels = IsaKernels {
                    #[cfg(target_arch = "x86_64")]
                    avx512: $modname::avx512,
                    #[cfg(target_arch = "x86_64")]
                    avx2: $modname::avx2,
                    portable: $modname::portable,
                };
                run_isa(isa, &kernels, job);
            }
        }

        /// Kernel flavours for this element type.
        mod $modname {
            use super::*;

            /// Fixed kernels with the AVX-512 table.
            #[inline(always)]
            fn dispatch_wide<M: Madd>(job: &mut GroupJob<'_, $t>) {
                match (job.fixed, job.nv) {
                    $((true, $nv) => kernel_fixed::<$t, M, $lanes, $nv, $gl, $gl, $s2>(job),)*
                    _ => kernel_blocked::<$t, M, $lanes>(job),
                }
            }

            /// Fixed kernels with the narrow (16-register) table.
            #[inline(always)]
            fn dispatch_narrow<M: Madd>(job: &mut GroupJob<'_, $t>) {
                match (job.fixed, job.nv) {
                    $((true, $nv) => kernel_fixed::<$t, M, $lanes, $nv, $gl, $g2, $s22>(job),)*
                    _ => kernel_blocked::<$t, M, $lanes>(job),
                }
            }

            /// AVX-512 flavour (512-bit vectors).
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,fma")]
            pub(super) fn avx512(job: &mut GroupJob<'_, $t>) {
                dispatch_wide::<Fused>(job)
            }

            /// AVX2 + FMA flavour.
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            pub(super) fn avx2(job: &mut GroupJob<'_, $t>) {
                dispatch_narrow::<Fused>(job)
            }

            /// Base-target flavour.
            pub(super) fn portable(job: &mut GroupJob<'_, $t>) {
                dispatch_narrow::<PortableMadd>(job)
            }
        }
    };
}

impl_lti_float!(f32, 16, kernels_f32, [
    1 => (4, 2), (4, 1),
    2 => (4, 2), (2, 1),
    3 => (4, 1), (2, 1),
    4 => (2, 2), (1, 1),
    5 => (1, 2), (1, 1),
    6 => (1, 2), (1, 1),
    7 => (1, 2), (1, 1),
    8 => (1, 2), (1, 1),
]);

impl_lti_float!(f64, 8, kernels_f64, [
    1 => (4, 2), (4, 1),
    2 => (4, 2), (2, 1),
    3 => (4, 2), (2, 1),
    4 => (4, 1), (2, 1),
    5 => (2, 2), (1, 1),
    6 => (2, 2), (1, 1),
    7 => (1, 2), (1, 1),
    8 => (1, 2), (1, 1),
]);

/// Straightforward scalar reference: row-major `f64`, one system after another, one thread.
/// Same model and data layout as [`LtiBatch::from_row_major`]; used as the test oracle and
/// the benchmark baseline.
///
/// # Panics
/// If the slice lengths are inconsistent.
pub fn propagate_naive(
    n: usize,
    p: usize,
    a: &[f64],
    b: &[f64],
    c: &[f64],
    w: &[f64],
    x0: Option<&[f64]>,
) -> LtiMetrics {
    assert!(n > 0 && a.len().is_multiple_of(n * n), "a must hold S·n·n values");
    let s = a.len() / (n * n);
    assert_eq!(b.len(), s * n, "b must hold S·n values");
    assert_eq!(c.len(), s * p * n, "c must hold S·p·n values");
    let mut peak = vec![0.0; s * p];
    let mut rms = vec![0.0; s * p];
    let mut x = vec![0.0; n];
    let mut xn = vec![0.0; n];
    for i in 0..s {
        let (ai, bi, ci) = (&a[i * n * n..][..n * n], &b[i * n..][..n], &c[i * p * n..][..p * n]);
        match x0 {
            Some(x0) => x.copy_from_slice(&x0[i * n..(i + 1) * n]),
            None => x.fill(0.0),
        }
        let mut ss = vec![0.0; p];
        for &wk in w {
            for r in 0..n {
                let mut acc = bi[r] * wk;
                for j in 0..n {
                    acc += ai[r * n + j] * x[j];
                }
                xn[r] = acc;
            }
            std::mem::swap(&mut x, &mut xn);
            for j in 0..p {
                let mut y = 0.0;
                for r in 0..n {
                    y += ci[j * n + r] * x[r];
                }
                peak[i * p + j] = f64::max(peak[i * p + j], y.abs());
                ss[j] += y * y;
            }
        }
        for j in 0..p {
            rms[i * p + j] = if w.is_empty() { 0.0 } else { (ss[j] / w.len() as f64).sqrt() };
        }
    }
    LtiMetrics { peak_abs: peak, rms }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::{LtiBenchConfig, lti_workload};

    /// Workload systems with `p` outputs: the benchmark's `A`, `b`, and a deterministic `C`.
    fn systems(n: usize, s: usize, p: usize, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let cfg = LtiBenchConfig { states: n, samples: s, steps: 0, f32: false, seed };
        let (a, b, _, _) = lti_workload(&cfg);
        let c = (0..s * p * n)
            .map(|i| ((i as f64 * 0.754_877_666).fract() - 0.5) * 2.0 / (n as f64).sqrt())
            .collect();
        (a, b, c)
    }

    /// A disturbance with a gust-like bump and some broadband content.
    fn input(k: usize) -> Vec<f64> {
        (0..k).map(|i| (i as f64 * 0.37).sin() * 3.0 + if i < 20 { 5.0 } else { 0.0 }).collect()
    }

    /// Largest difference relative to each system's largest metric (peaks and RMS apart).
    fn rel_diff(x: &LtiMetrics, y: &LtiMetrics, p: usize) -> f64 {
        let mut worst: f64 = 0.0;
        for (f, r) in [(&x.peak_abs, &y.peak_abs), (&x.rms, &y.rms)] {
            assert_eq!(f.len(), r.len());
            for (fs, rs) in f.chunks(p).zip(r.chunks(p)) {
                let scale = rs.iter().fold(1e-300, |m: f64, v| m.max(v.abs()));
                for (a, b) in fs.iter().zip(rs) {
                    worst = worst.max((a - b).abs() / scale);
                }
            }
        }
        worst
    }

    /// Checks every ISA flavour and several liftings of one shape against the reference.
    fn check<T: LtiFloat>(n: usize, s: usize, p: usize, k: usize, x0: bool, tol: f64) {
        let (a, b, c) = systems(n, s, p, 7 + n as u64);
        let w = input(k);
        let x0v: Vec<f64> = (0..s * n).map(|i| ((i % 5) as f64 - 2.0) * 0.3).collect();
        let x0 = x0.then_some(&x0v[..]);
        let reference = propagate_naive(n, p, &a, &b, &c, &w, x0);
        for lift in [1, 3, MAX_LIFT, choose_lift::<T>(n, p)] {
            let batch = LtiBatch::<T>::from_row_major_with_lift(n, p, &a, &b, &c, lift);
            assert_eq!(batch.systems(), s);
            for isa in Isa::available() {
                let got = propagate_with(&batch, &w, x0, isa);
                let d = rel_diff(&got, &reference, p);
                assert!(
                    d <= tol,
                    "{} n={n} p={p} S={s} K={k} lift={lift} {}: rel diff {d:e} > {tol:e}",
                    T::NAME,
                    isa.name()
                );
            }
        }
    }

    /// f64: rounding-level agreement with the naive loop. 1e-12 relative to the system's
    /// largest metric: the recurrences are contractive (|λ| ≤ 0.995) with well-conditioned
    /// eigenvectors, so rounding differences (FMA, lifting, summation order) stay ~1e-14.
    const TOL_F64: f64 = 1e-12;
    /// f32: unit roundoff 6e-8; the differences observed up to n = 70 are ≤ 6e-6, i.e. an
    /// amplification of ~100 (the response memory 1/(1-|λ|) ≤ 200 times the eigenvector
    /// conditioning), so 1e-4 relative leaves more than an order of magnitude of margin.
    const TOL_F32: f64 = 1e-4;

    #[test]
    fn f64_matches_naive_for_many_sizes() {
        for n in [1, 3, 17, 40, 41, 64, 70] {
            check::<f64>(n, 5, 3, 157, false, TOL_F64);
        }
    }

    #[test]
    fn f32_matches_naive_for_many_sizes() {
        for n in [1, 3, 17, 40, 41, 64, 70] {
            check::<f32>(n, 5, 3, 157, false, TOL_F32);
        }
    }

    #[test]
    fn blocked_kernel_matches_naive() {
        // 130 states (f32) / 70 states (f64) exceed the fixed kernels' 8 blocks. The workload's
        // T = I + 0.3·randn/√n is well conditioned at any n, so the f32 bound is the same as
        // for small systems.
        check::<f32>(130, 2, 3, 41, false, TOL_F32);
        check::<f64>(70, 2, 3, 41, true, TOL_F64);
    }

    #[test]
    fn initial_state_and_output_counts() {
        check::<f64>(17, 3, 3, 50, true, TOL_F64);
        check::<f32>(17, 3, 3, 50, true, TOL_F32);
        // One output; many outputs spanning several blocks.
        check::<f64>(12, 3, 1, 50, true, TOL_F64);
        check::<f64>(12, 3, 11, 50, false, TOL_F64);
        check::<f32>(5, 9, 20, 50, true, TOL_F32);
    }

    #[test]
    fn short_runs() {
        // K = 0, and K shorter than the lifting.
        for k in [0, 1, 2, 5] {
            check::<f64>(9, 3, 3, k, true, TOL_F64);
            check::<f32>(9, 3, 3, k, true, TOL_F32);
        }
        let (a, b, c) = systems(4, 2, 3, 1);
        let m = propagate(&LtiBatch::<f64>::from_row_major(4, 3, &a, &b, &c), &[], None);
        assert!(m.rms.iter().chain(&m.peak_abs).all(|&v| v == 0.0));
    }

    #[test]
    fn empty_batch() {
        let batch = LtiBatch::<f32>::from_row_major(6, 3, &[], &[], &[]);
        assert_eq!(batch.systems(), 0);
        let m = propagate(&batch, &input(10), None);
        assert!(m.peak_abs.is_empty() && m.rms.is_empty());
    }

    #[test]
    fn identical_for_any_thread_count() -> Result<(), rayon::ThreadPoolBuildError> {
        fn run<T: LtiFloat>(threads: usize) -> Result<LtiMetrics, rayon::ThreadPoolBuildError> {
            let (a, b, c) = systems(17, 37, 3, 3);
            let batch = LtiBatch::<T>::from_row_major(17, 3, &a, &b, &c);
            let w = input(300);
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
            Ok(pool.install(|| propagate(&batch, &w, None)))
        }
        assert_eq!(run::<f32>(1)?, run::<f32>(2)?);
        assert_eq!(run::<f64>(1)?, run::<f64>(2)?);
        assert_eq!(run::<f32>(1)?, run::<f32>(3)?);
        Ok(())
    }

    #[test]
    fn automatic_lift_is_in_range() {
        for n in 1..100 {
            for p in [0, 1, 3, 9] {
                let m32 = choose_lift::<f32>(n, p);
                let m64 = choose_lift::<f64>(n, p);
                assert!((1..=MAX_LIFT).contains(&m32) && (1..=MAX_LIFT).contains(&m64));
            }
        }
    }

    #[test]
    fn no_outputs() {
        let (a, b, _) = systems(5, 3, 0, 2);
        let batch = LtiBatch::<f64>::from_row_major(5, 0, &a, &b, &[]);
        let m = propagate(&batch, &input(20), None);
        assert!(m.peak_abs.is_empty() && m.rms.is_empty());
    }
}
