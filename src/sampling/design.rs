//! Experimental designs: where in the unit hypercube each Monte Carlo sample goes.
//!
//! Owns [`Design`] and [`unit_sample`], the point of `[0, 1)^dims` for sample `index`, plus the
//! structures behind them ([`LatinHypercube`], [`SobolSequence`]) and the deterministic
//! full-factorial helpers [`grid`] and [`linspace`]. Every point is a pure function of its
//! arguments, so samples can be generated in any order, on any thread, and a single failing
//! sample can be regenerated from its index alone.
//!
//! Random-stream layout (the `stream` argument of [`crate::sampling::rng`]):
//!
//! | streams | used for |
//! | --- | --- |
//! | `j` for dimension `j` | `Random` draws and Latin hypercube jitter |
//! | [`LHS_PERMUTATION_STREAM_BASE`]` + j` | Latin hypercube stratum permutation of dimension `j` |
//! | [`SOBOL_SCRAMBLE_STREAM_BASE`]` + j` | Sobol scrambling flips of dimension `j` |
//!
//! Streams below 2^62 other than the dimension indices are free for other uses.

use crate::sampling::rng::{below, bits, block, to_unit, uniform};
use crate::sampling::sobol_directions::{JOE_KUO_6_21201, SOBOL_MAX_DIMS};
use std::sync::OnceLock;

/// First RNG stream of the Latin hypercube permutations (dimension `j` uses base + `j`).
pub const LHS_PERMUTATION_STREAM_BASE: u64 = 1 << 62;

/// First RNG stream of the Sobol scrambling flips (dimension `j` uses base + `j`).
pub const SOBOL_SCRAMBLE_STREAM_BASE: u64 = 1 << 63;

/// Number of points of the Sobol sequence that 32-bit direction numbers define.
pub const SOBOL_MAX_POINTS: u64 = 1 << 32;

/// Bits of Sobol direction numbers (and so of every unscrambled coordinate).
const SOBOL_BITS: usize = 32;

/// 2^-32, the resolution of an unscrambled Sobol coordinate.
const TWO_POW_NEG_32: f64 = 1.0 / 4_294_967_296.0;

/// Largest f64 below 1, the ceiling for coordinates that rounding could push to 1.
const ONE_BELOW: f64 = 1.0 - f64::EPSILON / 2.0;

/// How sample points are spread over the unit hypercube.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Design {
    /// Independent uniforms: coordinate `j` of sample `i` is `rng::uniform(seed, j, i)`.
    #[default]
    Random,
    /// Latin hypercube: in every dimension each of the `count` equal strata holds exactly one
    /// sample, at a uniformly jittered position inside it.
    LatinHypercube,
    /// Owen-scrambled Sobol low-discrepancy sequence (Joe–Kuo direction numbers); see
    /// [`SobolSequence`].
    Sobol,
}

impl Design {
    /// Checks that this design can produce `count` samples of `dims` dimensions, so a run can
    /// fail fast instead of panicking in [`unit_sample`] part way through.
    ///
    /// # Errors
    ///
    /// For `Sobol`, when `dims` exceeds [`SOBOL_MAX_DIMS`] or `count` exceeds
    /// [`SOBOL_MAX_POINTS`]; the message says which. The other designs accept any size.
    pub fn check(&self, dims: usize, count: usize) -> Result<(), String> {
        match self {
            Design::Random | Design::LatinHypercube => Ok(()),
            Design::Sobol => {
                if dims > SOBOL_MAX_DIMS {
                    return Err(format!(
                        "Sobol design supports at most {SOBOL_MAX_DIMS} dimensions, got {dims}"
                    ));
                }
                if count as u64 > SOBOL_MAX_POINTS {
                    return Err(format!(
                        "Sobol design supports at most {SOBOL_MAX_POINTS} samples, got {count}"
                    ));
                }
                Ok(())
            }
        }
    }
}

/// The point in `[0, 1)^dims` of sample `index` out of `count` under `design`.
///
/// * `Random`: `[rng::uniform(seed, j, index) for j in 0..dims]`; `count` is ignored, so a
///   sample does not change when the run grows.
/// * `LatinHypercube`: as [`LatinHypercube::new`]`(seed, dims, count).point(index)`; depends
///   on `(seed, count, index)`. This rebuilds the permutations, O(`dims * count`) per call,
///   so loops over many samples should build one [`LatinHypercube`] instead.
/// * `Sobol`: as [`SobolSequence::new`]`(dims, Some(seed)).point(index)`; `count` is ignored.
///   Direction numbers are expanded once per process and scrambling needs no set-up, so this
///   costs what [`SobolSequence::point`] does.
///
/// # Panics
///
/// For `LatinHypercube` if `index >= count`; for `Sobol` if `dims` exceeds
/// [`SOBOL_MAX_DIMS`] or `index >= 2^32`. [`Design::check`] reports the Sobol limits up
/// front; keeping `index < count` is the caller's loop bound.
pub fn unit_sample(design: Design, seed: u64, dims: usize, count: usize, index: usize) -> Vec<f64> {
    match design {
        Design::Random => (0..dims).map(|j| uniform(seed, j as u64, index as u64)).collect(),
        Design::LatinHypercube => {
            assert!(index < count, "Latin hypercube sample {index} out of range 0..{count}");
            (0..dims)
                .map(|j| {
                    let stratum = lhs_permutation(seed, j, count)[index];
                    lhs_coordinate(seed, j, count, index, stratum)
                })
                .collect()
        }
        Design::Sobol => match SobolSequence::new(dims, Some(seed)) {
            Ok(sobol) => sobol.point(index as u64),
            Err(message) => panic!("{message}"),
        },
    }
}

/// A design set up once for `count` points of `dims` dimensions, so that drawing every point
/// costs O(dims) each (`unit_sample` rebuilds Latin-hypercube permutations per call).
#[derive(Debug, Clone)]
pub enum UnitSampler {
    /// Counter-based uniforms.
    Random {
        /// Seed.
        seed: u64,
        /// Dimensions.
        dims: usize,
    },
    /// Latin hypercube.
    LatinHypercube(LatinHypercube),
    /// Scrambled Sobol.
    Sobol(SobolSequence),
}

impl UnitSampler {
    /// Sets the design up; errors if it cannot serve `dims` × `count` (Sobol limits).
    pub fn new(design: Design, seed: u64, dims: usize, count: usize) -> Result<Self, String> {
        design.check(dims, count)?;
        Ok(match design {
            Design::Random => UnitSampler::Random { seed, dims },
            Design::LatinHypercube => {
                UnitSampler::LatinHypercube(LatinHypercube::new(seed, dims, count))
            }
            Design::Sobol => UnitSampler::Sobol(SobolSequence::new(dims, Some(seed))?),
        })
    }

    /// Point `index` in [0, 1)^dims; identical to `unit_sample` for the same arguments.
    pub fn point(&self, index: usize) -> Vec<f64> {
        match self {
            UnitSampler::Random { seed, dims } => {
                (0..*dims).map(|j| uniform(*seed, j as u64, index as u64)).collect()
            }
            UnitSampler::LatinHypercube(l) => l.point(index),
            UnitSampler::Sobol(s) => s.point(index as u64),
        }
    }
}

/// A Latin hypercube design with its stratum permutations precomputed.
///
/// Dimension `j`'s permutation of the `count` strata is a Fisher–Yates shuffle driven by
/// `rng::bits(seed, LHS_PERMUTATION_STREAM_BASE + j, k)`, so it depends only on
/// `(seed, j, count)`. Sample `i` sits in stratum `perm_j[i]` of dimension `j`, at offset
/// `rng::uniform(seed, j, i)` within it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LatinHypercube {
    seed: u64,
    count: usize,
    permutations: Vec<Vec<usize>>,
}

impl LatinHypercube {
    /// Builds the design for `count` samples in `dims` dimensions (memory `dims * count`
    /// words).
    pub fn new(seed: u64, dims: usize, count: usize) -> Self {
        let permutations = (0..dims).map(|j| lhs_permutation(seed, j, count)).collect();
        LatinHypercube { seed, count, permutations }
    }

    /// Number of dimensions.
    pub fn dims(&self) -> usize {
        self.permutations.len()
    }

    /// Number of samples (and of strata per dimension).
    pub fn count(&self) -> usize {
        self.count
    }

    /// Stratum (0-based, out of [`LatinHypercube::count`]) that sample `index` occupies in
    /// dimension `dim`.
    ///
    /// # Panics
    ///
    /// If `dim >= dims` or `index >= count`.
    pub fn stratum(&self, dim: usize, index: usize) -> usize {
        self.permutations[dim][index]
    }

    /// The point of sample `index`, identical to
    /// [`unit_sample`]`(Design::LatinHypercube, seed, dims, count, index)`.
    ///
    /// # Panics
    ///
    /// If `index >= count`.
    pub fn point(&self, index: usize) -> Vec<f64> {
        assert!(
            index < self.count,
            "Latin hypercube sample {index} out of range 0..{}",
            self.count
        );
        self.permutations
            .iter()
            .enumerate()
            .map(|(j, perm)| lhs_coordinate(self.seed, j, self.count, index, perm[index]))
            .collect()
    }
}

/// Fisher–Yates permutation of `0..count` for dimension `dim`, a pure function of
/// `(seed, dim, count)`.
fn lhs_permutation(seed: u64, dim: usize, count: usize) -> Vec<usize> {
    let stream = LHS_PERMUTATION_STREAM_BASE + dim as u64;
    let mut perm: Vec<usize> = (0..count).collect();
    for k in (1..count).rev() {
        let r = below(bits(seed, stream, k as u64), k as u64 + 1) as usize;
        perm.swap(k, r);
    }
    perm
}

/// Coordinate of sample `index` in dimension `dim`: a uniform position inside `stratum`.
fn lhs_coordinate(seed: u64, dim: usize, count: usize, index: usize, stratum: usize) -> f64 {
    let jitter = uniform(seed, dim as u64, index as u64);
    // (stratum + jitter) / count can round up to 1.0 for the top stratum; clamp keeps the
    // point in [0, 1) at a cost of at most one ulp.
    ((stratum as f64 + jitter) / count as f64).min(ONE_BELOW)
}

/// A Sobol sequence generator for a fixed number of dimensions, optionally scrambled.
///
/// Direction numbers are Joe & Kuo's `new-joe-kuo-6.21201` (32 bits, up to
/// [`SOBOL_MAX_DIMS`] dimensions). Point `n` of the sequence is computed directly, with no
/// state carried from point `n - 1`: its coordinate in dimension `j` is the XOR of the
/// direction numbers `v_j[b]` over the set bits `b` of the Gray code `n ^ (n >> 1)`. That is
/// the Gray-code order used by Antonov–Saleev, Joe–Kuo's `sobol.cc` and
/// `scipy.stats.qmc.Sobol`, so unscrambled points agree with scipy bit for bit.
///
/// Scrambling (`Some(seed)`) is Owen's nested uniform scrambling, made deterministic with the
/// crate's generator: digit `k` of a coordinate (counting from the most significant) is flipped
/// by a random bit that belongs to its node, the `k` leading original digits (the node of the
/// binary tree Owen's scramble permutes), so flips depend on the original digits as Owen's do.
/// One Philox block (128 bits) holds the flips of a whole subtree seven levels deep
/// (1 + 2 + ... + 64 = 127 nodes), so a coordinate costs six blocks: the subtrees rooted at
/// levels 0, 7, 14, 21 and 28, and the leaf. In dimension `j` the subtree rooted at level `l`
/// under the prefix `p` (the `l` leading digits) is
/// `rng::block(seed, SOBOL_SCRAMBLE_STREAM_BASE + j, l · 2^32 + p)`, and the node `d` levels
/// below its root with the next `d` digits `s` takes bit `2^d − 1 + s` of it (bit `b` is bit
/// `b mod 32` of word `b / 32`). Below the 32 sequence digits, the 21 remaining bits of the
/// 53-bit fraction are the top bits of word 0 of the leaf block (level 32, prefix the whole
/// coordinate), which is what nested scrambling does to the (all-zero) digits beyond the
/// direction numbers' precision. Owen scrambling keeps every (t, m, s)-net property of the
/// sequence, makes each point uniform on the cube, and gives unbiased estimates whose variance
/// can be estimated from independent seeds; a random digital shift would keep the nets but not
/// remove the sequence's structure.
///
/// Sample indices: scrambled, sample `i` is sequence point `i`, so the first `2^m` samples
/// form a net. Unscrambled, sample `i` is sequence point `i + 1`: point 0 is the origin,
/// a corner every sample would share with every other unscrambled run, and which maps to
/// minus infinity under unbounded inverse CDFs. The price of the skip is that the first `2^m`
/// unscrambled samples are not exactly a net.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SobolSequence {
    directions: &'static [[u32; SOBOL_BITS]],
    scramble_seed: Option<u64>,
}

/// Direction numbers of every embedded dimension, expanded once per process (128 KiB) so
/// that per-sample calls such as [`unit_sample`] do not redo the recurrence.
fn all_direction_numbers() -> &'static [[u32; SOBOL_BITS]] {
    static TABLE: OnceLock<Vec<[u32; SOBOL_BITS]>> = OnceLock::new();
    TABLE.get_or_init(|| (0..SOBOL_MAX_DIMS).map(direction_numbers).collect())
}

impl SobolSequence {
    /// Builds the generator; `scramble_seed = None` gives the plain (unscrambled) sequence.
    ///
    /// # Errors
    ///
    /// When `dims` exceeds [`SOBOL_MAX_DIMS`], the size of the embedded Joe–Kuo table.
    pub fn new(dims: usize, scramble_seed: Option<u64>) -> Result<Self, String> {
        if dims > SOBOL_MAX_DIMS {
            return Err(format!(
                "Sobol sequence supports at most {SOBOL_MAX_DIMS} dimensions, got {dims}"
            ));
        }
        let directions = &all_direction_numbers()[..dims];
        Ok(SobolSequence { directions, scramble_seed })
    }

    /// Number of dimensions.
    pub fn dims(&self) -> usize {
        self.directions.len()
    }

    /// Whether points are Owen-scrambled.
    pub fn is_scrambled(&self) -> bool {
        self.scramble_seed.is_some()
    }

    /// The point of sample `index` in `[0, 1)^dims` (sequence point `index` when scrambled,
    /// `index + 1` when not; see the type's documentation).
    ///
    /// # Panics
    ///
    /// If the sequence point is 2^32 or beyond, where 32-bit direction numbers repeat.
    pub fn point(&self, index: u64) -> Vec<f64> {
        let n = if self.is_scrambled() { index } else { index.saturating_add(1) };
        assert!(
            n < SOBOL_MAX_POINTS,
            "Sobol sample {index} is beyond the {SOBOL_MAX_POINTS} points of the sequence"
        );
        let gray = n ^ (n >> 1);
        match self.scramble_seed {
            None => self
                .directions
                .iter()
                .map(|v| f64::from(gray_xor(v, gray)) * TWO_POW_NEG_32)
                .collect(),
            Some(seed) => self
                .directions
                .iter()
                .enumerate()
                .map(|(j, v)| {
                    let stream = SOBOL_SCRAMBLE_STREAM_BASE + j as u64;
                    to_unit(owen_scramble(gray_xor(v, gray), seed, stream) << 11)
                })
                .collect(),
        }
    }

    /// Unscrambled 32-bit coordinate of sequence point `n` (no index shift) in dimension
    /// `dim`; the raw sequence the reference tests compare with scipy.
    #[cfg(test)]
    fn raw_bits(&self, dim: usize, n: u64) -> u32 {
        gray_xor(&self.directions[dim], n ^ (n >> 1))
    }
}

/// XOR of the direction numbers selected by the set bits of `gray`.
fn gray_xor(v: &[u32; SOBOL_BITS], gray: u64) -> u32 {
    v.iter().enumerate().filter(|(b, _)| (gray >> b) & 1 == 1).fold(0, |acc, (_, &vb)| acc ^ vb)
}

/// The 32 direction numbers `v[k] = m_k << (31 - k)` of dimension `dim` (0-based), extending
/// the Joe–Kuo initial values with Bratley & Fox's recurrence.
fn direction_numbers(dim: usize) -> [u32; SOBOL_BITS] {
    let mut v = [0_u32; SOBOL_BITS];
    if dim == 0 {
        // Dimension 1 is van der Corput: every m_k is 1.
        for (k, vk) in v.iter_mut().enumerate() {
            *vk = 1 << (31 - k);
        }
        return v;
    }
    let (s, a, m) = JOE_KUO_6_21201[dim - 1];
    let s = s as usize;
    for k in 0..SOBOL_BITS {
        v[k] = if k < s {
            m[k] << (31 - k)
        } else {
            let mut x = v[k - s] ^ (v[k - s] >> s);
            for l in 1..s {
                if (a >> (s - 1 - l)) & 1 == 1 {
                    x ^= v[k - l];
                }
            }
            x
        };
    }
    v
}

/// Levels of the scrambling tree whose flips one Philox block holds: 2^7 − 1 = 127 nodes of
/// its 128 bits.
const FLIP_LEVELS: u32 = 7;

/// Owen-scrambles the 32-digit binary fraction `x` with the flips of `(seed, stream)` (see
/// [`SobolSequence`]), returning a 53-bit fraction (as an integer below 2^53).
fn owen_scramble(x: u32, seed: u64, stream: u64) -> u64 {
    let digits = SOBOL_BITS as u32;
    let mut out = 0_u32;
    for root in (0..digits).step_by(FLIP_LEVELS as usize) {
        // The subtree's root is the path to digit `root`: its `root` leading original digits.
        let prefix = if root == 0 { 0 } else { x >> (digits - root) };
        let flips = block(seed, stream, (u64::from(root) << 32) | u64::from(prefix));
        for depth in 0..FLIP_LEVELS.min(digits - root) {
            let level = root + depth;
            let below_root =
                if depth == 0 { 0 } else { (x >> (digits - level)) & ((1 << depth) - 1) };
            let node = (1 << depth) - 1 + below_root;
            let flip = (flips[(node / 32) as usize] >> (node % 32)) & 1;
            let shift = digits - 1 - level;
            out |= (((x >> shift) & 1) ^ flip) << shift;
        }
    }
    let leaf = block(seed, stream, (u64::from(digits) << 32) | u64::from(x));
    (u64::from(out) << 21) | u64::from(leaf[0] >> 11)
}

/// Full-factorial grid over `axes`, in row-major order: the last axis varies fastest.
///
/// Each returned point has one coordinate per axis. With no axes the grid is the single
/// empty point; with any empty axis it has no points.
///
/// # Panics
///
/// If the number of points overflows `usize` (the grid could not be stored anyway).
pub fn grid(axes: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let total = axes.iter().try_fold(1_usize, |acc, axis| acc.checked_mul(axis.len()));
    let Some(total) = total else {
        panic!("grid over {} axes has more points than fit in memory", axes.len());
    };
    let mut points = Vec::with_capacity(total);
    for flat in 0..total {
        let mut point = vec![0.0; axes.len()];
        let mut rest = flat;
        // Peel mixed-radix digits from the last axis, which is the fastest-varying one.
        for (coord, axis) in point.iter_mut().zip(axes).rev() {
            *coord = axis[rest % axis.len()];
            rest /= axis.len();
        }
        points.push(point);
    }
    points
}

/// `n` evenly spaced values from `lo` to `hi` inclusive, as `numpy.linspace(lo, hi, n)`.
///
/// Value `k` is `lo + k * step` with `step = (hi - lo) / (n - 1)`, and the last value is
/// exactly `hi`. `n = 0` gives an empty vector and `n = 1` gives `[lo]`.
pub fn linspace(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    match n {
        0 => Vec::new(),
        1 => vec![lo],
        _ => {
            let div = (n - 1) as f64;
            let delta = hi - lo;
            let step = delta / div;
            let mut out: Vec<f64> = if step == 0.0 {
                // A subnormal step underflows to zero; numpy then scales k / div by delta
                // instead, and so do we to stay bit-compatible.
                (0..n).map(|k| lo + k as f64 / div * delta).collect()
            } else {
                (0..n).map(|k| lo + k as f64 * step).collect()
            };
            out[n - 1] = hi;
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{int, ints, nums, parse};
    use proptest::prelude::*;
    use serde_json::Value;

    const REFERENCE: &str = include_str!("../../tests/data/sobol_reference.json");

    fn reference() -> Value {
        parse(REFERENCE)
    }

    fn matrix_u64(v: &Value) -> Vec<Vec<u64>> {
        v.as_array().expect("rows").iter().map(ints).collect()
    }

    #[test]
    fn unit_sampler_matches_unit_sample_for_every_design() {
        for design in [Design::Random, Design::LatinHypercube, Design::Sobol] {
            let sampler = UnitSampler::new(design, 11, 3, 40).expect("design");
            for i in [0, 7, 39] {
                assert_eq!(
                    sampler.point(i),
                    unit_sample(design, 11, 3, 40, i),
                    "{design:?} point {i}"
                );
            }
        }
    }

    #[test]
    fn sobol_first_points_dims_1_to_3_match_scipy() {
        let data = reference();
        let rows = data["dims1to3_first16"].as_array().expect("rows");
        assert_eq!(rows.len(), 16);
        let sobol = SobolSequence::new(3, None).expect("3 dims");
        for (n, row) in rows.iter().enumerate() {
            let want = nums(row);
            let got: Vec<f64> =
                (0..3).map(|j| f64::from(sobol.raw_bits(j, n as u64)) * TWO_POW_NEG_32).collect();
            // Unscrambled coordinates are dyadic rationals: exact equality is expected.
            assert_eq!(got, want, "point {n}");
        }
        // The published start of the sequence, in scipy's (Gray-code) order.
        let first: Vec<f64> =
            (0..4).map(|n| f64::from(sobol.raw_bits(0, n)) * TWO_POW_NEG_32).collect();
        assert_eq!(first, vec![0.0, 0.5, 0.75, 0.25]);
        let second: Vec<f64> =
            (0..4).map(|n| f64::from(sobol.raw_bits(1, n)) * TWO_POW_NEG_32).collect();
        assert_eq!(second, vec![0.0, 0.5, 0.25, 0.75]);
    }

    #[test]
    fn sobol_first_256_points_of_32_dims_match_scipy() {
        let data = reference();
        let block = &data["first256_dims32_scaled"];
        assert_eq!(int(&block["scale"]), 1 << 32);
        let points = matrix_u64(&block["points"]);
        assert_eq!(points.len(), 256);
        let sobol = SobolSequence::new(32, None).expect("32 dims");
        for (n, want) in points.iter().enumerate() {
            let got: Vec<u64> = (0..32).map(|j| u64::from(sobol.raw_bits(j, n as u64))).collect();
            assert_eq!(&got, want, "point {n}");
        }
    }

    #[test]
    fn sobol_far_points_of_all_embedded_dims_match_scipy() {
        let data = reference();
        let block = &data["far_points_scaled"];
        assert_eq!(int(&block["dims"]), SOBOL_MAX_DIMS as u64);
        let indices = ints(&block["indices"]);
        let points = matrix_u64(&block["points"]);
        assert_eq!(indices.len(), points.len());
        // Indices up to 2^32 - 1 set every one of the 32 direction-number bits, so this checks
        // the whole recurrence for every embedded dimension.
        assert!(indices.contains(&(SOBOL_MAX_POINTS - 1)));
        let sobol = SobolSequence::new(SOBOL_MAX_DIMS, None).expect("max dims");
        for (&n, want) in indices.iter().zip(&points) {
            let got: Vec<u64> =
                (0..SOBOL_MAX_DIMS).map(|j| u64::from(sobol.raw_bits(j, n))).collect();
            let first_bad = got.iter().zip(want).position(|(g, w)| g != w);
            assert_eq!(first_bad, None, "point {n}");
        }
    }

    #[test]
    fn unscrambled_samples_skip_the_origin() {
        let sobol = SobolSequence::new(3, None).expect("3 dims");
        assert!(!sobol.is_scrambled());
        assert_eq!(sobol.point(0), vec![0.5, 0.5, 0.5]);
        assert_eq!(sobol.point(1), vec![0.75, 0.25, 0.25]);
        assert_eq!(sobol.point(2), vec![0.25, 0.75, 0.75]);
    }

    #[test]
    fn scrambled_sobol_is_deterministic_and_seeded() {
        let a = unit_sample(Design::Sobol, 7, 5, 100, 17);
        let b = unit_sample(Design::Sobol, 7, 5, 100, 17);
        let c = unit_sample(Design::Sobol, 8, 5, 100, 17);
        let bits_of = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits_of(&a), bits_of(&b));
        assert_ne!(bits_of(&a), bits_of(&c));
        // count does not matter for Sobol.
        assert_eq!(bits_of(&a), bits_of(&unit_sample(Design::Sobol, 7, 5, 5000, 17)));
        let seq = SobolSequence::new(5, Some(7)).expect("5 dims");
        assert_eq!(bits_of(&a), bits_of(&seq.point(17)));
        assert!(a.iter().all(|x| (0.0..1.0).contains(x)));
    }

    #[test]
    fn scrambled_sobol_keeps_one_dimensional_stratification() {
        // The first 2^m points of each coordinate of a Sobol sequence hit each of the 2^m
        // dyadic intervals once, and Owen scrambling preserves that.
        let m = 10;
        let n = 1_usize << m;
        let dims = 40;
        let sobol = SobolSequence::new(dims, Some(123)).expect("dims");
        let points: Vec<Vec<f64>> = (0..n as u64).map(|i| sobol.point(i)).collect();
        for j in 0..dims {
            let mut hit = vec![false; n];
            for p in &points {
                let cell = (p[j] * n as f64) as usize;
                assert!(!hit[cell], "dim {j} cell {cell} hit twice");
                hit[cell] = true;
            }
        }
    }

    #[test]
    fn scrambled_sobol_keeps_two_dimensional_net() {
        // Dimensions 1 and 2 form a (0, 2)-sequence: the first 2^m points put exactly one point
        // in every dyadic box of area 2^-m, for every split of the m bits between the axes.
        let m = 8;
        let n = 1_usize << m;
        for scramble in [None, Some(5_u64)] {
            let sobol = SobolSequence::new(2, scramble).expect("2 dims");
            // Unscrambled samples are shifted by one point, so use the raw sequence there.
            let points: Vec<(f64, f64)> = (0..n as u64)
                .map(|i| match scramble {
                    Some(_) => {
                        let p = sobol.point(i);
                        (p[0], p[1])
                    }
                    None => (
                        f64::from(sobol.raw_bits(0, i)) * TWO_POW_NEG_32,
                        f64::from(sobol.raw_bits(1, i)) * TWO_POW_NEG_32,
                    ),
                })
                .collect();
            for kx in 0..=m {
                let (nx, ny) = (1_usize << kx, 1_usize << (m - kx));
                let mut hit = vec![false; n];
                for &(x, y) in &points {
                    let cell = (x * nx as f64) as usize * ny + (y * ny as f64) as usize;
                    assert!(!hit[cell], "{scramble:?} split {kx}: box hit twice");
                    hit[cell] = true;
                }
            }
        }
    }

    #[test]
    fn scrambled_sobol_mean_is_centred() {
        let sobol = SobolSequence::new(8, Some(99)).expect("8 dims");
        let n = 4096;
        let mut sums = [0.0; 8];
        for i in 0..n {
            for (s, x) in sums.iter_mut().zip(sobol.point(i)) {
                *s += x;
            }
        }
        for s in sums {
            // A stratified estimate is far tighter than Monte Carlo's sqrt(1/12/n) ~ 0.0045.
            assert!((s / n as f64 - 0.5).abs() < 1e-3, "{}", s / n as f64);
        }
    }

    #[test]
    fn scrambled_points_are_uniform_over_seeds() {
        // Owen scrambling makes every single point uniform on the cube, including point 0
        // (the origin before scrambling): a KS test over many seeds checks the hash flips.
        for index in [0_u64, 1, 1000] {
            let seeds = 20_000_u64;
            let mut xs: Vec<f64> = (0..seeds)
                .map(|seed| SobolSequence::new(3, Some(seed)).expect("3 dims").point(index)[2])
                .collect();
            xs.sort_by(f64::total_cmp);
            let n = seeds as f64;
            let ks = xs
                .iter()
                .enumerate()
                .fold(0.0_f64, |d, (i, &x)| d.max((i as f64 + 1.0) / n - x).max(x - i as f64 / n));
            // KS critical value at the 0.1 % level.
            assert!(ks < 1.95 / n.sqrt(), "point {index}: KS {ks}");
        }
    }

    #[test]
    fn sobol_rejects_too_many_dims() {
        assert!(SobolSequence::new(SOBOL_MAX_DIMS + 1, None).is_err());
        assert!(SobolSequence::new(SOBOL_MAX_DIMS, Some(1)).is_ok());
        assert!(Design::Sobol.check(SOBOL_MAX_DIMS + 1, 10).is_err());
        assert!(Design::Sobol.check(3, 10).is_ok());
        assert!(Design::Random.check(100_000, 10).is_ok());
    }

    #[test]
    #[should_panic(expected = "at most")]
    fn unit_sample_panics_beyond_sobol_table() {
        let _ = unit_sample(Design::Sobol, 0, SOBOL_MAX_DIMS + 1, 1, 0);
    }

    #[test]
    #[should_panic(expected = "beyond")]
    fn sobol_panics_past_last_point() {
        let _ = SobolSequence::new(1, None).expect("1 dim").point(SOBOL_MAX_POINTS - 1);
    }

    #[test]
    fn random_design_is_counter_uniform_and_count_free() {
        let p = unit_sample(Design::Random, 42, 4, 10, 3);
        let q = unit_sample(Design::Random, 42, 4, 1_000_000, 3);
        for j in 0..4 {
            assert_eq!(p[j].to_bits(), uniform(42, j as u64, 3).to_bits());
            assert_eq!(p[j].to_bits(), q[j].to_bits());
        }
        // A longer point extends a shorter one: dimension j does not depend on dims.
        let wide = unit_sample(Design::Random, 42, 9, 10, 3);
        assert_eq!(&wide[..4], &p[..]);
    }

    #[test]
    fn latin_hypercube_hits_each_stratum_once() {
        for count in [1_usize, 2, 3, 7, 100, 1000] {
            let dims = 6;
            let lhs = LatinHypercube::new(2718, dims, count);
            assert_eq!((lhs.dims(), lhs.count()), (dims, count));
            let points: Vec<Vec<f64>> = (0..count).map(|i| lhs.point(i)).collect();
            for j in 0..dims {
                let mut hit = vec![false; count];
                for (i, p) in points.iter().enumerate() {
                    assert!((0.0..1.0).contains(&p[j]));
                    let cell = ((p[j] * count as f64) as usize).min(count - 1);
                    assert_eq!(cell, lhs.stratum(j, i), "count {count} dim {j} sample {i}");
                    assert!(!hit[cell], "count {count} dim {j}: stratum {cell} hit twice");
                    hit[cell] = true;
                }
                assert!(hit.iter().all(|&h| h));
            }
        }
    }

    #[test]
    fn latin_hypercube_struct_matches_unit_sample() {
        let (seed, dims, count) = (31, 5, 64);
        let lhs = LatinHypercube::new(seed, dims, count);
        for i in [0, 1, 17, 63] {
            let a = lhs.point(i);
            let b = unit_sample(Design::LatinHypercube, seed, dims, count, i);
            assert_eq!(
                a.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            );
        }
        // Dimensions are independent of how many there are.
        let narrow = LatinHypercube::new(seed, 2, count);
        assert_eq!(&lhs.point(9)[..2], &narrow.point(9)[..]);
        // Different seeds give different permutations.
        let other = LatinHypercube::new(seed + 1, dims, count);
        assert_ne!(lhs, other);
    }

    #[test]
    fn latin_hypercube_permutations_look_uniform() {
        // Position of stratum 0 after shuffling 4 strata, over many seeds: each of the 4
        // positions should come up about a quarter of the time.
        let trials = 4000;
        let mut counts = [0_usize; 4];
        for seed in 0..trials {
            let perm = lhs_permutation(seed, 0, 4);
            let pos = perm.iter().position(|&s| s == 0).expect("stratum 0 present");
            counts[pos] += 1;
        }
        // Binomial(4000, 1/4) has sd ~27; allow 5 sd.
        for c in counts {
            assert!((c as f64 - 1000.0).abs() < 137.0, "{counts:?}");
        }
    }

    #[test]
    #[should_panic(expected = "out of range")]
    fn latin_hypercube_rejects_index_past_count() {
        let _ = unit_sample(Design::LatinHypercube, 0, 2, 5, 5);
    }

    #[test]
    fn zero_dims_give_empty_points() {
        for design in [Design::Random, Design::LatinHypercube, Design::Sobol] {
            assert!(unit_sample(design, 1, 0, 3, 1).is_empty());
        }
    }

    #[test]
    fn grid_is_row_major_with_last_axis_fastest() {
        let g = grid(&[vec![1.0, 2.0], vec![10.0, 20.0, 30.0]]);
        let want = vec![
            vec![1.0, 10.0],
            vec![1.0, 20.0],
            vec![1.0, 30.0],
            vec![2.0, 10.0],
            vec![2.0, 20.0],
            vec![2.0, 30.0],
        ];
        assert_eq!(g, want);
        assert_eq!(grid(&[]), vec![Vec::<f64>::new()]);
        assert!(grid(&[vec![1.0], vec![]]).is_empty());
        assert_eq!(grid(&[vec![5.0, 6.0, 7.0]]), vec![vec![5.0], vec![6.0], vec![7.0]]);
    }

    #[test]
    fn linspace_matches_numpy_conventions() {
        assert!(linspace(0.0, 1.0, 0).is_empty());
        assert_eq!(linspace(3.0, 9.0, 1), vec![3.0]);
        assert_eq!(linspace(0.0, 1.0, 5), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        // numpy.linspace(-1.3, 2.9, 7).tolist(), numpy 2.4.
        let want: [f64; 7] = [-1.3, -0.6, 0.10000000000000009, 0.8, 1.5000000000000002, 2.2, 2.9];
        let got = linspace(-1.3, 2.9, 7);
        assert_eq!(
            got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            want.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(linspace(2.0, -2.0, 3), vec![2.0, 0.0, -2.0]);
    }

    proptest! {
        #[test]
        fn grid_size_is_product_and_points_come_from_axes(
            axes in prop::collection::vec(prop::collection::vec(-10.0_f64..10.0, 0..4), 0..4)
        ) {
            let g = grid(&axes);
            let expected: usize = axes.iter().map(Vec::len).product();
            prop_assert_eq!(g.len(), expected);
            for p in &g {
                prop_assert_eq!(p.len(), axes.len());
                for (x, axis) in p.iter().zip(&axes) {
                    prop_assert!(axis.iter().any(|a| a.to_bits() == x.to_bits()));
                }
            }
        }

        #[test]
        fn linspace_endpoints_and_monotone(lo in -1e3_f64..1e3, span in 1e-3_f64..1e3, n in 2_usize..200) {
            let hi = lo + span;
            let xs = linspace(lo, hi, n);
            prop_assert_eq!(xs.len(), n);
            prop_assert_eq!(xs[0].to_bits(), lo.to_bits());
            prop_assert_eq!(xs[n - 1].to_bits(), hi.to_bits());
            prop_assert!(xs.windows(2).all(|w| w[0] <= w[1]));
        }

        #[test]
        fn owen_scramble_is_nested(x: u32, y: u32, seed: u64) {
            // A nested scramble permutes the digit tree: two coordinates keep their common
            // leading digits common and still differ in the first digit where they differed.
            let (sx, sy) = (owen_scramble(x, seed, 9), owen_scramble(y, seed, 9));
            let common = (x ^ y).leading_zeros();
            let scrambled_common = ((sx ^ sy) << 11).leading_zeros();
            if x == y {
                prop_assert_eq!(sx, sy);
            } else {
                prop_assert_eq!(scrambled_common, common);
            }
        }

        #[test]
        fn unit_samples_in_unit_cube(seed: u64, index in 0_usize..1000, extra in 1_usize..1000) {
            let count = index + extra;
            for design in [Design::Random, Design::LatinHypercube, Design::Sobol] {
                let p = unit_sample(design, seed, 3, count, index);
                prop_assert!(p.iter().all(|x| (0.0..1.0).contains(x)), "{:?} {:?}", design, p);
            }
        }
    }
}
