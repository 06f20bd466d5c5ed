//! Counter-based random numbers and the standard normal transforms built on them.
//!
//! Owns the one source of randomness in squall, Philox-4x32-10 (Salmon, Moraes, Dror and Shaw,
//! "Parallel random numbers: as easy as 1, 2, 3", SC'11, as in the Random123 library) used as a
//! keyed hash, and the maps from its 32-bit words to uniforms and standard normals, in f64 (the
//! reference) and f32 (what an f32 device computes). Also owns the standard normal CDF
//! ([`normal_cdf`], Cody's erfc rationals) and its inverse ([`normal_inv_cdf`], Wichura's
//! AS241), which the distribution and design code share.
//!
//! A draw is a pure function of `(seed, stream, index)`: sample `i`'s draw for parameter `j` is
//! the same whatever the sample count, the thread that computes it or the order samples are
//! visited in, which is what makes parallel Monte Carlo runs reproducible. Philox is chosen over
//! an ad-hoc hash because its statistical quality is published (it passes TestU01 BigCrush for
//! every key), and the 4x32 variant over 4x64 because it needs nothing but 32-bit integer
//! multiplies, which WGSL has (it has no 64-bit integers), so the GPU kernels draw the same
//! turbulence noise as the CPU, word for word.
//!
//! # The contract: `(seed, stream, index)` to numbers
//!
//! Every implementation (this module, the WGSL kernels) follows these steps. A u64 `x` splits
//! into the 32-bit halves `x_lo = x mod 2^32` and `x_hi = x >> 32`.
//!
//! **Block.** key = `[seed_lo, seed_hi]`, counter = `[index_lo, index_hi, stream_lo,
//! stream_hi]`, and `[w0, w1, w2, w3] =` [`philox4x32_10`]`(counter, key)` (this is
//! [`block`]). The 64-bit seed is the whole 64-bit key; stream and index share the 128-bit
//! counter, so no two `(stream, index)` pairs of a seed encrypt the same counter.
//!
//! **Words to values in f64** (the reference):
//!
//! | value | words | definition |
//! | --- | --- | --- |
//! | [`bits`] | w0, w1 | `w0 · 2^32 + w1`, for integer draws (permutations, keys) |
//! | [`uniform`] | w0, w1 | `((w0 >> 5) · 2^26 + (w1 >> 6)) · 2^-53`, in [0, 1) |
//! | [`normal`] | w2, w3 | `Φ⁻¹(u)` of the open uniform `u = ((w2 >> 5) · 2^26 + (w3 >> 6) + ½) · 2^-53` |
//! | [`normal_pair`] | all four | `[Φ⁻¹(u01), normal]`, `u01` the open uniform of `(w0, w1)` |
//!
//! **Words to values in f32** (what an f32 device computes; the same words, so the same draws):
//!
//! | value | words | definition |
//! | --- | --- | --- |
//! | [`uniform_f32`] | w0 | `(w0 >> 8) · 2^-24`: [`uniform`] truncated to 24 bits |
//! | [`normal_f32`] | w2, w3 | [`normal`] evaluated in f32 ([`normal_f32_from_words`] lists the steps) |
//! | [`normal_pair_f32`] | all four | [`normal_pair`] evaluated in f32 |
//!
//! `Φ⁻¹` of a word pair `(hi, lo)` (first word `hi`) is always evaluated on the lower tail, where
//! it is accurate and the probability is exact. With `k = (hi >> 5) · 2^26 + (lo >> 6)`
//! (53 bits), `u > ½` exactly when bit 31 of `hi` is set; then both words are complemented
//! (`!hi`, `!lo`), which turns `k` into `2^53 − 1 − k`. Call the result `m` (`m < 2^52`): the
//! tail probability `t = min(u, 1 − u) = (2m + 1) · 2^-54` is exact in f64, and
//! `z = Φ⁻¹(t)` for the lower half, `z = −Φ⁻¹(t)` for the upper. So `|z| < 8.3` (no draw is
//! infinite) and complementing both words negates the normal exactly.
//!
//! The transform is the inverse CDF, not Box–Muller: one uniform per normal, a monotone map,
//! and no sine or cosine (WGSL bounds `sin` and `cos` only to 2^-11 absolute). [`uniform`] and
//! [`normal`] at the same counter use disjoint words and so are independent; the first
//! normal of [`normal_pair`] is a monotone function of nearly the same bits as [`uniform`], so a
//! stream used for pairs should not also be used for uniforms.
//!
//! # What agrees with what
//!
//! * The words are bit-identical everywhere: integer operations only.
//! * [`uniform`] (on a device with f64) and [`uniform_f32`] are bit-identical everywhere:
//!   converting an integer below 2^53 (2^24) and scaling by a power of two are exact, so
//!   neither rounding nor fusion nor reassociation can change them.
//! * [`normal`] is the reference. Its tail probability is exact; AS241 then holds it to about
//!   1e-16 relative (tests: 1e-15 against scipy's `ndtri`).
//! * [`normal_f32`]: its inputs (side, exponent and 24-bit mantissa of the tail probability)
//!   are built with integer operations and are bit-identical everywhere; the rest uses `+ − ×
//!   ÷` and one `sqrt` (its `ln` is built from those too, on the exact exponent). On the CPU
//!   it is within [`NORMAL_F32_TOLERANCE`]` · max(1, |z|)` of [`normal`] (the tests sweep
//!   every binade of the tail probability). WGSL rounds `+ − ×` correctly but allows 2.5 ulp
//!   for `÷`, inherits `sqrt` from `1 / inverseSqrt`, and lets a compiler fuse and
//!   reassociate, so a shader following the steps agrees with [`normal_f32`] to a few f32
//!   ulps, not bit for bit (one with IEEE `÷` and `sqrt` and no contraction reproduces it
//!   exactly), and with [`normal`] within the same tolerance plus those ulps.
//! * [`normal`] on an f64 device: WGSL has no f64 `ln`; a shader supplies one, and the normal
//!   then agrees with [`normal`] to about that `ln`'s relative accuracy.

/// Philox-4x32 round multipliers (Random123 `PHILOX_M4x32_0/1`).
const PHILOX_M0: u32 = 0xD251_1F53;
const PHILOX_M1: u32 = 0xCD9E_8D57;
/// Philox-4x32 key schedule increments (Random123 `PHILOX_W32_0/1`: the golden ratio and
/// sqrt(3) - 1 as 32-bit fractions).
const PHILOX_W0: u32 = 0x9E37_79B9;
const PHILOX_W1: u32 = 0xBB67_AE85;

/// 2^-53: one unit in the last place of a 53-bit fraction in [0, 1).
const TWO_POW_NEG_53: f64 = 1.0 / 9_007_199_254_740_992.0;

/// 2^-54: the tail probability `(2m + 1) · 2^-54` of a word pair.
const TWO_POW_NEG_54: f64 = TWO_POW_NEG_53 / 2.0;

/// 2^-24: one unit in the last place of a 24-bit fraction in [0, 1).
const TWO_POW_NEG_24_F32: f32 = 1.0 / 16_777_216.0;

/// Bound on `|normal_f32 − normal| / max(1, |z|)` for the same words: 2^-20 ≈ 9.5e-7, eight
/// f32 ulps at 1. The worst case measured over 2.1e7 inputs spread over every binade of the
/// tail probability is 4.8e-7, at |z| ≈ 5 where the degree-7 rationals evaluated in f32 lose
/// about four ulps; near z = 0 the 24-bit truncation of the tail probability dominates (it
/// moves `t` by up to 2^-23 relative, about 1.5e-7 in `z`). The bound leaves a factor of two.
pub const NORMAL_F32_TOLERANCE: f64 = 1.0 / 1_048_576.0;

/// The Philox-4x32-10 block function: encrypts a 128-bit `counter` under a 64-bit `key`.
///
/// Word 0 is the least significant and each round is Random123's `philox4x32round`: with the
/// 64-bit products `p0 = M0 · c0` and `p1 = M1 · c2` split into high and low halves, the new
/// counter is `[hi(p1) ^ c1 ^ k0, lo(p1), hi(p0) ^ c3 ^ k1, lo(p0)]`; the key gains the Weyl
/// increments `(W0, W1)` before every round but the first. Ten rounds. Exposed for callers that
/// need the raw words; the module documentation says how squall maps draws onto it.
pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let mut ctr = counter;
    let mut k = key;
    for round in 0..10 {
        if round > 0 {
            k[0] = k[0].wrapping_add(PHILOX_W0);
            k[1] = k[1].wrapping_add(PHILOX_W1);
        }
        let p0 = u64::from(PHILOX_M0) * u64::from(ctr[0]);
        let p1 = u64::from(PHILOX_M1) * u64::from(ctr[2]);
        // Truncating casts split the 64-bit products into their high and low halves (WGSL,
        // without u64, forms the same halves from 16-bit partial products).
        let (hi0, lo0) = ((p0 >> 32) as u32, p0 as u32);
        let (hi1, lo1) = ((p1 >> 32) as u32, p1 as u32);
        ctr = [hi1 ^ ctr[1] ^ k[0], lo1, hi0 ^ ctr[3] ^ k[1], lo0];
    }
    ctr
}

/// The low and high 32-bit halves of `x`.
fn halves(x: u64) -> [u32; 2] {
    // Truncating casts take the low half by definition.
    [x as u32, (x >> 32) as u32]
}

/// The Philox block `[w0, w1, w2, w3]` of `(seed, stream, index)`: key `[seed_lo, seed_hi]`,
/// counter `[index_lo, index_hi, stream_lo, stream_hi]`.
///
/// Words 0 and 1 feed [`uniform`] and [`bits`], words 2 and 3 [`normal`]; [`normal_pair`] uses
/// all four.
pub fn block(seed: u64, stream: u64, index: u64) -> [u32; 4] {
    let [i0, i1] = halves(index);
    let [s0, s1] = halves(stream);
    philox4x32_10([i0, i1, s0, s1], halves(seed))
}

/// 64 random bits for `(seed, stream, index)`: `w0 · 2^32 + w1` of [`block`] (the words behind
/// [`uniform`]).
pub fn bits(seed: u64, stream: u64, index: u64) -> u64 {
    let w = block(seed, stream, index);
    (u64::from(w[0]) << 32) | u64::from(w[1])
}

/// Uniform draw in [0, 1) with 53 random bits, a pure function of `(seed, stream, index)`.
///
/// [`uniform_from_words`] of words 0 and 1 of [`block`]; every multiple of 2^-53 in [0, 1) is
/// equally likely and 1.0 is never returned.
pub fn uniform(seed: u64, stream: u64, index: u64) -> f64 {
    let w = block(seed, stream, index);
    uniform_from_words(w[0], w[1])
}

/// `((hi >> 5) · 2^26 + (lo >> 6)) · 2^-53`: 27 bits of `hi` above 26 of `lo`, the standard
/// 53-bit double from two 32-bit words. Every step is exact.
pub fn uniform_from_words(hi: u32, lo: u32) -> f64 {
    (f64::from(hi >> 5) * 67_108_864.0 + f64::from(lo >> 6)) * TWO_POW_NEG_53
}

/// Standard normal draw, a pure function of `(seed, stream, index)`: [`normal_from_words`] of
/// words 2 and 3 of [`block`], so it is independent of [`uniform`] at the same counter.
pub fn normal(seed: u64, stream: u64, index: u64) -> f64 {
    let w = block(seed, stream, index);
    normal_from_words(w[2], w[3])
}

/// Two independent standard normals from one block: `[normal_from_words(w0, w1),
/// normal_from_words(w2, w3)]`, so the second equals [`normal`] at the same counter. One block
/// per step for the two white-noise inputs of the Dryden filter.
pub fn normal_pair(seed: u64, stream: u64, index: u64) -> [f64; 2] {
    let w = block(seed, stream, index);
    [normal_from_words(w[0], w[1]), normal_from_words(w[2], w[3])]
}

/// Which side of ½ the open uniform of `(hi, lo)` lies on, and the words with the upper half
/// folded onto the lower (both complemented), so `(hi >> 5) · 2^26 + (lo >> 6)` is `m < 2^52`.
fn fold(hi: u32, lo: u32) -> (bool, u32, u32) {
    let upper = hi >> 31 == 1;
    if upper { (true, !hi, !lo) } else { (false, hi, lo) }
}

/// `Φ⁻¹(u)` for the open uniform `u = ((hi >> 5) · 2^26 + (lo >> 6) + ½) · 2^-53`, evaluated on
/// the exact tail probability `t = min(u, 1 − u) = (2m + 1) · 2^-54` (see the module
/// documentation): `|z| < 8.3`, never infinite.
pub fn normal_from_words(hi: u32, lo: u32) -> f64 {
    let (upper, hi, lo) = fold(hi, lo);
    let m = (u64::from(hi >> 5) << 26) | u64::from(lo >> 6);
    // 2m + 1 < 2^53: exact, and so is the power-of-two scaling.
    let t = (2 * m + 1) as f64 * TWO_POW_NEG_54;
    // AS241 is exactly odd about ½ (1 − t is exact and its tail branch takes t back), so the
    // upper half is the negated lower one.
    let z = normal_inv_cdf(t);
    if upper { -z } else { z }
}

/// Uniform draw in [0, 1) as f32 with 24 random bits: `(w0 >> 8) · 2^-24` of [`block`].
///
/// Exact, so bit-identical on any device; equal to [`uniform`] at the same counter rounded down
/// to a multiple of 2^-24.
pub fn uniform_f32(seed: u64, stream: u64, index: u64) -> f32 {
    let w = block(seed, stream, index);
    // w0 >> 8 < 2^24 converts exactly.
    (w[0] >> 8) as f32 * TWO_POW_NEG_24_F32
}

/// [`normal`] evaluated in f32: [`normal_f32_from_words`] of words 2 and 3 of [`block`].
pub fn normal_f32(seed: u64, stream: u64, index: u64) -> f32 {
    let w = block(seed, stream, index);
    normal_f32_from_words(w[2], w[3])
}

/// [`normal_pair`] evaluated in f32.
pub fn normal_pair_f32(seed: u64, stream: u64, index: u64) -> [f32; 2] {
    let w = block(seed, stream, index);
    [normal_f32_from_words(w[0], w[1]), normal_f32_from_words(w[2], w[3])]
}

/// The tail probability of `(hi, lo)` as f32, bit for bit: `(side, exponent, fraction)` with
/// `t ≈ 1.fraction · 2^exponent`, the 53-bit odd integer `2m + 1` truncated (toward zero) to
/// its 24 leading bits. Integer operations only.
fn tail_f32_parts(hi: u32, lo: u32) -> (bool, i32, u32) {
    let (upper, hi, lo) = fold(hi, lo);
    let (m_hi, m_lo) = (hi >> 5, lo >> 6); // 26 bits each (bit 31 of hi is clear)
    // n = 2m + 1 = m_hi · 2^27 + 2 m_lo + 1, as the two words of a 64-bit integer.
    let n_hi = m_hi >> 5;
    let n_lo = (m_hi << 27) | (2 * m_lo + 1);
    // Left-align n in 32 bits. n_hi < 2^21, so a non-zero n_hi has at least 11 leading zeros
    // and no shift below is by 0 or 32 (which WGSL forbids).
    let (lz, top) = if n_hi != 0 {
        let s = n_hi.leading_zeros();
        (s, (n_hi << s) | (n_lo >> (32 - s)))
    } else {
        // n is odd, so n_lo > 0.
        let s = n_lo.leading_zeros();
        (32 + s, n_lo << s)
    };
    // n's leading 1 is bit 63 - lz, so t = n · 2^-54 has exponent 9 - lz (at most -2).
    (upper, 9 - lz as i32, (top >> 8) & 0x007F_FFFF)
}

/// The steps of [`normal_f32`] for the word pair `(hi, lo)`, for a shader to follow one by one.
///
/// 1. Fold the upper half onto the lower and build the tail probability `t` from integers:
///    `side`, `e` and the 23-bit `fraction` of `2m + 1` truncated to 24 bits (see the
///    module documentation for `m`); `t = bitcast<f32>((127 + e) << 23 | fraction)`.
/// 2. `q = 0.5 − t`. If `q ≤ 0.425`: `r = 0.180625 − q·q`, `z = q · A(r) / B(r)`.
/// 3. Otherwise `r = sqrt(−ln t)` with `ln t = f32(e) · LN_2 + ln(1.fraction)` from
///    [`ln_f32_parts`]; `z = C(r − 1.6) / D(r − 1.6)` if `r ≤ 5`, else
///    `z = E(r − 5) / F(r − 5)`.
/// 4. Negate `z` for the lower side (bit 31 of `hi` clear).
///
/// `A … F` are AS241's polynomials (as in [`normal_inv_cdf`]) with every coefficient rounded to
/// the nearest f32, evaluated by Horner from the highest power (`acc = c7; acc = acc·x + c6;
/// …`). Every constant is an f32 value fixed here: a shader should spell them as bit patterns
/// (`bitcast<f32>(0x…u)` of `f32::to_bits`), because WGSL lets a decimal literal that is not
/// exactly representable round either way.
pub fn normal_f32_from_words(hi: u32, lo: u32) -> f32 {
    let (upper, e, fraction) = tail_f32_parts(hi, lo);
    // Biased exponent 127 + e is in 73..=125: a normal f32 below ½.
    let t = f32::from_bits(((127 + e) as u32) << 23 | fraction);
    let q = 0.5 - t;
    let z = if q <= 0.425 {
        let r = 0.180625 - q * q;
        q * poly_f32(&AS241_A_F32, r) / poly_f32(&AS241_B_F32, r)
    } else {
        let r = (-ln_f32_parts(e, fraction)).sqrt();
        if r <= 5.0 {
            let r = r - 1.6;
            poly_f32(&AS241_C_F32, r) / poly_f32(&AS241_D_F32, r)
        } else {
            let r = r - 5.0;
            poly_f32(&AS241_E_F32, r) / poly_f32(&AS241_F_F32, r)
        }
    };
    if upper { z } else { -z }
}

/// `ln(1.fraction · 2^e)` in f32 from `+ − × ÷` on the exact exponent, for [`normal_f32`]
/// (WGSL's own `log` is only bounded to 3 ulp and differs between devices).
///
/// The mantissa `m = 1.fraction` is halved (and `e` raised) when `fraction > 0x3504F3`, the
/// fraction of √2 in f32, so `m ∈ [√½, √2)` and `f = m − 1` is exact. Then
/// `ln m = 2 atanh(s) = 2s (1 + s²/3 + s⁴/5 + s⁶/7 + s⁸/9 + …)` with `s = f / (2 + f)`,
/// `|s| ≤ 0.172`: the first omitted term is below 2e-9 relative. Returns
/// `f32(e) · LN_2 + 2s · (1 + s²·(1/3 + s²·(1/5 + s²·(1/7 + s²·(1/9)))))`, the reciprocals and
/// `LN_2` rounded to the nearest f32. Only the tail branch of [`normal_f32`] calls it, on
/// `t < 0.075`, where `e ≤ −4` and `f32(e) · LN_2` dominates, so the absolute error (about
/// 1e-6 at e = −54) is a relative one of 3e-8.
pub fn ln_f32_parts(e: i32, fraction: u32) -> f32 {
    let (m, e) = if fraction > 0x0035_04F3 {
        (f32::from_bits(0x3F00_0000 | fraction), e + 1)
    } else {
        (f32::from_bits(0x3F80_0000 | fraction), e)
    };
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let s2 = s * s;
    let series = 1.0 + s2 * (1.0 / 3.0 + s2 * (1.0 / 5.0 + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0))));
    // e is in -54..=0: exact in f32.
    e as f32 * std::f32::consts::LN_2 + 2.0 * s * series
}

/// Maps 64 random bits to [0, 1) using the top 53 (the low bits are discarded because an f64
/// fraction holds only 53).
pub(crate) fn to_unit(word: u64) -> f64 {
    (word >> 11) as f64 * TWO_POW_NEG_53
}

/// Uniform integer in `0..n` from 64 random bits (`n > 0`).
///
/// Multiply-shift (Lemire) without the rejection step: a fixed number of draws keeps the
/// result a pure function of the counter, at the cost of a bias below `n / 2^64`, which is
/// far under anything a Monte Carlo study can detect.
pub(crate) fn below(word: u64, n: u64) -> u64 {
    ((u128::from(word) * u128::from(n)) >> 64) as u64
}

/// Inverse of the standard normal CDF (probit), Wichura's algorithm AS241 (`PPND16`).
///
/// Relative accuracy is about 1e-16 over (0, 1) (tests hold it to 1e-15 against
/// `scipy.special.ndtri`). Returns `-inf` for `p <= 0`, `+inf` for `p >= 1` and NaN for NaN.
pub fn normal_inv_cdf(p: f64) -> f64 {
    if p.is_nan() {
        return f64::NAN;
    }
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        return q * poly(&AS241_A, r) / poly(&AS241_B, r);
    }
    // For p > 0.5, 1 - p is exact (Sterbenz), so the upper tail is as accurate as the lower
    // one given p itself.
    let tail = if q < 0.0 { p } else { 1.0 - p };
    let r = (-tail.ln()).sqrt();
    let magnitude = if r <= 5.0 {
        let r = r - 1.6;
        poly(&AS241_C, r) / poly(&AS241_D, r)
    } else {
        let r = r - 5.0;
        poly(&AS241_E, r) / poly(&AS241_F, r)
    };
    if q < 0.0 { -magnitude } else { magnitude }
}

/// Standard normal CDF, `0.5 * erfc(-x / sqrt(2))`.
///
/// Uses Cody's rational approximations for erfc (W. J. Cody, Math. Comp. 1969 and SPECFUN
/// `CALERF`), accurate to a few ulps; the lower tail keeps full relative accuracy down to
/// about x = -37.5, below which the result is subnormal and then 0. NaN maps to NaN.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x * std::f64::consts::FRAC_1_SQRT_2)
}

/// Complementary error function, Cody's `CALERF` rationals.
fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    let y = x.abs();
    if y <= 0.46875 {
        // erf is the accurate quantity near 0 and erfc = 1 - erf loses nothing there.
        let ysq = y * y;
        let mut num = CODY_A[4] * ysq;
        let mut den = ysq;
        for i in 0..3 {
            num = (num + CODY_A[i]) * ysq;
            den = (den + CODY_B[i]) * ysq;
        }
        return 1.0 - x * (num + CODY_A[3]) / (den + CODY_B[3]);
    }
    let upper = if y > 27.3 {
        // erfc(27.3) is below the smallest subnormal; returning 0 here also keeps
        // exp_neg_square away from inf - inf for infinite x.
        0.0
    } else if y <= 4.0 {
        let mut num = CODY_C[8] * y;
        let mut den = y;
        for i in 0..7 {
            num = (num + CODY_C[i]) * y;
            den = (den + CODY_D[i]) * y;
        }
        (num + CODY_C[7]) / (den + CODY_D[7]) * exp_neg_square(y)
    } else {
        let z = 1.0 / (y * y);
        let mut num = CODY_P[5] * z;
        let mut den = z;
        for i in 0..4 {
            num = (num + CODY_P[i]) * z;
            den = (den + CODY_Q[i]) * z;
        }
        let r = z * (num + CODY_P[4]) / (den + CODY_Q[4]);
        // 1/sqrt(pi), exactly half of FRAC_2_SQRT_PI.
        let frac_1_sqrt_pi = 0.5 * std::f64::consts::FRAC_2_SQRT_PI;
        (frac_1_sqrt_pi - r) / y * exp_neg_square(y)
    };
    if x < 0.0 { 2.0 - upper } else { upper }
}

/// `exp(-y^2)` without the relative error that rounding `y * y` would amplify for large `y`:
/// `y` is split into a 4-bit-fraction head (whose square is exact) and a small tail.
fn exp_neg_square(y: f64) -> f64 {
    let head = (y * 16.0).trunc() / 16.0;
    let tail = (y - head) * (y + head);
    (-head * head).exp() * (-tail).exp()
}

/// Horner evaluation of `c[0] + c[1] x + ... + c[n-1] x^(n-1)`.
fn poly(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &ci| acc * x + ci)
}

// Published coefficients are kept digit for digit, beyond f64 precision, so they can be checked
// against the papers by eye; the compiler rounds them correctly.
#[allow(clippy::excessive_precision)]
const AS241_A: [f64; 8] = [
    3.3871328727963666080e0,
    1.3314166789178437745e2,
    1.9715909503065514427e3,
    1.3731693765509461125e4,
    4.5921953931549871457e4,
    6.7265770927008700853e4,
    3.3430575583588128105e4,
    2.5090809287301226727e3,
];
#[allow(clippy::excessive_precision)]
const AS241_B: [f64; 8] = [
    1.0,
    4.2313330701600911252e1,
    6.8718700749205790830e2,
    5.3941960214247511077e3,
    2.1213794301586595867e4,
    3.9307895800092710610e4,
    2.8729085735721942674e4,
    5.2264952788528545610e3,
];
#[allow(clippy::excessive_precision)]
const AS241_C: [f64; 8] = [
    1.42343711074968357734e0,
    4.63033784615654529590e0,
    5.76949722146069140550e0,
    3.64784832476320460504e0,
    1.27045825245236838258e0,
    2.41780725177450611770e-1,
    2.27238449892691845833e-2,
    7.74545014278341407640e-4,
];
#[allow(clippy::excessive_precision)]
const AS241_D: [f64; 8] = [
    1.0,
    2.05319162663775882187e0,
    1.67638483018380384940e0,
    6.89767334985100004550e-1,
    1.48103976427480074590e-1,
    1.51986665636164571966e-2,
    5.47593808499534494600e-4,
    1.05075007164441684324e-9,
];
#[allow(clippy::excessive_precision)]
const AS241_E: [f64; 8] = [
    6.65790464350110377720e0,
    5.46378491116411436990e0,
    1.78482653991729133580e0,
    2.96560571828504891230e-1,
    2.65321895265761230930e-2,
    1.24266094738807843860e-3,
    2.71155556874348757815e-5,
    2.01033439929228813265e-7,
];
#[allow(clippy::excessive_precision)]
const AS241_F: [f64; 8] = [
    1.0,
    5.99832206555887937690e-1,
    1.36929880922735805310e-1,
    1.48753612908506148525e-2,
    7.86869131145613259100e-4,
    1.84631831751005468180e-5,
    1.42151175831644588870e-7,
    2.04426310338993978564e-15,
];

#[allow(clippy::excessive_precision)]
const CODY_A: [f64; 5] = [
    3.16112374387056560e0,
    1.13864154151050156e2,
    3.77485237685302021e2,
    3.20937758913846947e3,
    1.85777706184603153e-1,
];
#[allow(clippy::excessive_precision)]
const CODY_B: [f64; 4] =
    [2.36012909523441209e1, 2.44024637934444173e2, 1.28261652607737228e3, 2.84423683343917062e3];
#[allow(clippy::excessive_precision)]
const CODY_C: [f64; 9] = [
    5.64188496988670089e-1,
    8.88314979438837594e0,
    6.61191906371416295e1,
    2.98635138197400131e2,
    8.81952221241769090e2,
    1.71204761263407058e3,
    2.05107837782607147e3,
    1.23033935479799725e3,
    2.15311535474403846e-8,
];
#[allow(clippy::excessive_precision)]
const CODY_D: [f64; 8] = [
    1.57449261107098347e1,
    1.17693950891312499e2,
    5.37181101862009858e2,
    1.62138957456669019e3,
    3.29079923573345963e3,
    4.36261909014324716e3,
    3.43936767414372164e3,
    1.23033935480374942e3,
];
#[allow(clippy::excessive_precision)]
const CODY_P: [f64; 6] = [
    3.05326634961232344e-1,
    3.60344899949804439e-1,
    1.25781726111229246e-1,
    1.60837851487422766e-2,
    6.58749161529837803e-4,
    1.63153871373020978e-2,
];
#[allow(clippy::excessive_precision)]
const CODY_Q: [f64; 5] = [
    2.56852019228982242e0,
    1.87295284992346047e0,
    5.27905102951428412e-1,
    6.05183413124413191e-2,
    2.33520497626869185e-3,
];

/// Horner evaluation in f32 of `c[0] + c[1] x + ... + c[n-1] x^(n-1)`, from the highest power.
fn poly_f32(c: &[f32], x: f32) -> f32 {
    c.iter().rev().fold(0.0, |acc, &ci| acc * x + ci)
}

/// AS241's coefficients rounded to the nearest f32, for [`normal_f32_from_words`].
const fn to_f32(c: [f64; 8]) -> [f32; 8] {
    let mut out = [0.0_f32; 8];
    let mut i = 0;
    while i < 8 {
        out[i] = c[i] as f32;
        i += 1;
    }
    out
}

/// AS241 `A` (central numerator) in f32.
pub(crate) const AS241_A_F32: [f32; 8] = to_f32(AS241_A);
/// AS241 `B` (central denominator) in f32.
pub(crate) const AS241_B_F32: [f32; 8] = to_f32(AS241_B);
/// AS241 `C` (near-tail numerator) in f32.
pub(crate) const AS241_C_F32: [f32; 8] = to_f32(AS241_C);
/// AS241 `D` (near-tail denominator) in f32.
pub(crate) const AS241_D_F32: [f32; 8] = to_f32(AS241_D);
/// AS241 `E` (far-tail numerator) in f32.
pub(crate) const AS241_E_F32: [f32; 8] = to_f32(AS241_E);
/// AS241 `F` (far-tail denominator) in f32.
pub(crate) const AS241_F_F32: [f32; 8] = to_f32(AS241_F);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{int, ints, num, nums, parse};
    use proptest::prelude::*;
    use serde_json::Value;

    const REFERENCE: &str = include_str!("../../tests/data/rng_reference.json");

    fn reference() -> Value {
        parse(REFERENCE)
    }

    /// Rows `[x, f(x)]` of a reference table.
    fn pairs(v: &Value) -> Vec<(f64, f64)> {
        v.as_array()
            .expect("array")
            .iter()
            .map(|row| {
                let row = nums(row);
                (row[0], row[1])
            })
            .collect()
    }

    fn rel_err(got: f64, want: f64) -> f64 {
        if want.abs() > 0.0 { ((got - want) / want).abs() } else { got.abs() }
    }

    /// Words of a JSON array of u32.
    fn words<const N: usize>(v: &Value) -> [u32; N] {
        let w: Vec<u32> =
            ints(v).into_iter().map(|x| u32::try_from(x).expect("a 32-bit word")).collect();
        w.try_into().expect("word count")
    }

    #[test]
    fn philox_matches_random123_known_answers() {
        // Random123's kat_vectors lines for philox4x32 10 (counter words 0-3, key words 0-1,
        // then the output), confirmed with randomgen 2.5.1 by tests/data/gen_rng.py.
        assert_eq!(
            philox4x32_10([0; 4], [0; 2]),
            [0x6627_e8d5, 0xe169_c58d, 0xbc57_ac4c, 0x9b00_dbd8]
        );
        assert_eq!(
            philox4x32_10([u32::MAX; 4], [u32::MAX; 2]),
            [0x408f_276d, 0x41c8_3b0e, 0xa20b_c7c6, 0x6d54_51fd]
        );
        assert_eq!(
            philox4x32_10(
                [0x243f_6a88, 0x85a3_08d3, 0x1319_8a2e, 0x0370_7344],
                [0xa409_3822, 0x299f_31d0]
            ),
            [0xd16c_fe09, 0x94fd_cceb, 0x5001_e420, 0x2412_6ea1]
        );
    }

    #[test]
    fn philox_matches_randomgen_blocks() {
        let data = reference();
        let cases = data["philox4x32_10"].as_array().expect("cases");
        assert!(cases.len() >= 7);
        for case in cases {
            let (c, k) = (words::<4>(&case["counter"]), words::<2>(&case["key"]));
            assert_eq!(
                philox4x32_10(c, k),
                words::<4>(&case["output"]),
                "counter {c:x?} key {k:x?}"
            );
        }
    }

    #[test]
    fn draws_follow_the_documented_mapping() {
        // gen_rng.py builds key and counter from (seed, stream, index) by the module
        // documentation, encrypts them with randomgen and maps the words with exact rationals
        // and scipy's ndtri: an independent implementation of the whole contract.
        let data = reference();
        let draws = data["draws"].as_array().expect("draws");
        assert_eq!(draws.len(), 125);
        for d in draws {
            let (seed, stream, index) = (int(&d["seed"]), int(&d["stream"]), int(&d["index"]));
            let at = format!("(seed {seed}, stream {stream}, index {index})");
            let w = words::<4>(&d["block"]);
            assert_eq!(block(seed, stream, index), w, "{at}");
            assert_eq!(bits(seed, stream, index), (u64::from(w[0]) << 32) | u64::from(w[1]));
            assert_eq!(
                uniform(seed, stream, index).to_bits(),
                num(&d["uniform"]).to_bits(),
                "{at}"
            );
            let u32_want = num(&d["uniform_f32"]);
            assert_eq!(f64::from(uniform_f32(seed, stream, index)).to_bits(), u32_want.to_bits());
            let [first, second] = normal_pair(seed, stream, index);
            assert_eq!(second.to_bits(), normal(seed, stream, index).to_bits(), "{at}");
            for (got, key) in [(second, "normal"), (first, "normal_first")] {
                let want = num(&d[key]);
                assert!(rel_err(got, want) <= 1e-15, "{at} {key}: {got:e}, scipy {want:e}");
            }
            // The f32 path against the exact quantile of its own (truncated) input: the f32
            // evaluation error alone, a few ulps, within the same bound.
            let z32 = f64::from(normal_f32(seed, stream, index));
            let want = num(&d["normal_f32_exact"]);
            let err = (z32 - want).abs() / want.abs().max(1.0);
            assert!(err <= NORMAL_F32_TOLERANCE, "{at}: {z32} vs {want}");
            let pair32 = normal_pair_f32(seed, stream, index);
            assert_eq!(pair32[1].to_bits(), normal_f32(seed, stream, index).to_bits());
            for (z32, z) in [(pair32[0], first), (pair32[1], second)] {
                let err = (f64::from(z32) - z).abs() / z.abs().max(1.0);
                assert!(err <= NORMAL_F32_TOLERANCE, "{at}: f32 {z32} vs f64 {z}");
            }
        }
    }

    /// Word pairs whose tail probability spans every binade: the 53-bit integer `k` shifted
    /// right by 0..=52 (so `m` runs from 2^52 down to 1), with junk in the 11 unused low bits,
    /// on both sides of ½.
    fn words_in_every_binade(per_shift: u64) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        for shift in 0..=52_u64 {
            for i in 0..per_shift {
                let r = bits(7, shift, i);
                let k = (r >> 11) >> shift;
                let junk = r as u32;
                let hi = (((k >> 26) as u32) << 5) | (junk & 31);
                let lo = (((k & ((1 << 26) - 1)) as u32) << 6) | ((junk >> 5) & 63);
                out.push((hi, lo));
                out.push((!hi, !lo));
            }
        }
        out
    }

    #[test]
    fn normal_f32_tracks_the_f64_reference_in_every_binade() {
        let mut worst = 0.0_f64;
        for (hi, lo) in words_in_every_binade(4000) {
            let z = normal_from_words(hi, lo);
            let z32 = f64::from(normal_f32_from_words(hi, lo));
            let err = (z32 - z).abs() / z.abs().max(1.0);
            assert!(err <= NORMAL_F32_TOLERANCE, "words {hi:08x} {lo:08x}: {z32} vs {z}");
            worst = worst.max(err);
        }
        // The bound is not loose by orders of magnitude (it is stated to the GPU backend).
        assert!(worst > NORMAL_F32_TOLERANCE / 8.0, "worst {worst:e}");
    }

    #[test]
    fn tail_f32_is_2m_plus_1_truncated_to_24_bits() {
        for (hi, lo) in words_in_every_binade(200) {
            let (upper, e, fraction) = tail_f32_parts(hi, lo);
            let k = (u64::from(hi >> 5) << 26) | u64::from(lo >> 6);
            assert_eq!(upper, k >= 1 << 52);
            let m = if upper { (1 << 53) - 1 - k } else { k };
            let n = 2 * m + 1;
            let drop = (64 - n.leading_zeros()).saturating_sub(24);
            let want = ((n >> drop) << drop) as f64 * TWO_POW_NEG_54;
            let got = f64::from(f32::from_bits(((127 + e) as u32) << 23 | fraction));
            assert_eq!(got.to_bits(), want.to_bits(), "words {hi:08x} {lo:08x}");
        }
    }

    #[test]
    fn ln_f32_parts_is_within_two_ulps_of_ln() {
        for e in -54..=0 {
            for i in 0..2000_u64 {
                let fraction = (bits(3, 0, i) >> 41) as u32;
                let x = f64::from(f32::from_bits(((127 + e) as u32) << 23 | fraction));
                let got = f64::from(ln_f32_parts(e, fraction));
                let want = x.ln();
                // Two ulps of the result, or two ulps of ln 2 where the result is near 0 (an
                // absolute error, as WGSL bounds its own log on [0.5, 2]).
                let ulp = f64::from(f32::EPSILON) * want.abs().max(std::f64::consts::LN_2);
                assert!((got - want).abs() <= 2.0 * ulp, "ln {x:e}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn normals_are_odd_under_complemented_words_and_never_infinite() {
        for (hi, lo) in words_in_every_binade(50) {
            let z = normal_from_words(hi, lo);
            assert_eq!((-z).to_bits(), normal_from_words(!hi, !lo).to_bits());
            let z32 = normal_f32_from_words(hi, lo);
            assert_eq!((-z32).to_bits(), normal_f32_from_words(!hi, !lo).to_bits());
        }
        // The extreme words: t = 2^-54 on either side; Φ⁻¹(2^-54) from scipy.special.ndtri.
        for (hi, lo, sign) in [(0, 0, -1.0), (u32::MAX, u32::MAX, 1.0)] {
            let z = normal_from_words(hi, lo);
            assert!((z - sign * 8.292_361_075_813_597).abs() < 1e-12, "{z}");
            let z32 = f64::from(normal_f32_from_words(hi, lo));
            assert!((z32 - z).abs() < 8.3 * NORMAL_F32_TOLERANCE, "{z32}");
        }
    }

    #[test]
    fn uniform_words_map_to_the_documented_extremes() {
        assert_eq!(uniform_from_words(0, 0).to_bits(), 0.0_f64.to_bits());
        assert_eq!(
            uniform_from_words(u32::MAX, u32::MAX).to_bits(),
            (1.0 - TWO_POW_NEG_53).to_bits()
        );
        assert_eq!(uniform_from_words(1 << 31, 0).to_bits(), 0.5_f64.to_bits());
        // The low 5 bits of w0 and 6 of w1 are discarded.
        assert_eq!(uniform_from_words(31, 63).to_bits(), 0.0_f64.to_bits());
        assert_eq!(uniform_from_words(32, 0).to_bits(), (67_108_864.0 * TWO_POW_NEG_53).to_bits());
        assert_eq!(uniform_from_words(0, 64).to_bits(), TWO_POW_NEG_53.to_bits());
    }

    #[test]
    fn normal_inv_cdf_matches_scipy_ndtri() {
        let data = reference();
        let cases = pairs(&data["ndtri"]);
        assert!(cases.len() > 40);
        for (p, want) in cases {
            let got = normal_inv_cdf(p);
            // AS241 is good to ~1e-16 relative; 1e-15 leaves room for a few rounding steps.
            assert!(rel_err(got, want) <= 1e-15, "p={p:e}: got {got:e}, scipy {want:e}");
        }
    }

    #[test]
    fn normal_inv_cdf_edges() {
        assert!(normal_inv_cdf(0.0).is_infinite() && normal_inv_cdf(0.0) < 0.0);
        assert!(normal_inv_cdf(-1.0).is_infinite() && normal_inv_cdf(-1.0) < 0.0);
        assert!(normal_inv_cdf(1.0).is_infinite() && normal_inv_cdf(1.0) > 0.0);
        assert!(normal_inv_cdf(f64::NAN).is_nan());
        assert_eq!(normal_inv_cdf(0.5).to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn normal_cdf_matches_scipy_ndtr() {
        let data = reference();
        let cases = pairs(&data["ndtr"]);
        assert!(cases.len() > 30);
        for (x, want) in cases {
            let got = normal_cdf(x);
            // Cody's rationals are good to a few ulps; scaling x by 1/sqrt(2) adds a relative
            // error of about x^2 * 1e-16 in the deep tail (x = -38 gives ~2e-13).
            let tol = 1e-15_f64.max(x * x * 2e-16);
            assert!(rel_err(got, want) <= tol, "x={x}: got {got:e}, scipy {want:e}");
        }
        assert!(normal_cdf(f64::NAN).is_nan());
        assert_eq!(normal_cdf(f64::INFINITY).to_bits(), 1.0f64.to_bits());
        assert_eq!(normal_cdf(f64::NEG_INFINITY).to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn draws_are_pure_functions_of_the_counter() {
        for (seed, stream, index) in [(0, 0, 0), (1, 2, 3), (u64::MAX, 7, 1 << 40)] {
            assert_eq!(
                uniform(seed, stream, index).to_bits(),
                uniform(seed, stream, index).to_bits()
            );
            assert_eq!(
                normal(seed, stream, index).to_bits(),
                normal(seed, stream, index).to_bits()
            );
        }
        // Changing any coordinate changes the draw.
        let base = bits(5, 6, 7);
        assert_ne!(base, bits(4, 6, 7));
        assert_ne!(base, bits(5, 5, 7));
        assert_ne!(base, bits(5, 6, 8));
    }

    /// Kolmogorov–Smirnov statistic of `sample` against the continuous CDF `cdf`.
    fn ks_statistic(sample: &mut [f64], cdf: impl Fn(f64) -> f64) -> f64 {
        sample.sort_by(f64::total_cmp);
        let n = sample.len() as f64;
        sample.iter().enumerate().fold(0.0_f64, |d, (i, &x)| {
            let f = cdf(x);
            d.max((i as f64 + 1.0) / n - f).max(f - i as f64 / n)
        })
    }

    #[test]
    fn uniform_moments_and_ks() {
        let n = 100_000_u64;
        let mut xs: Vec<f64> = (0..n).map(|i| uniform(2024, 3, i)).collect();
        assert!(xs.iter().all(|&x| (0.0..1.0).contains(&x)));
        let nf = n as f64;
        let mean = xs.iter().sum::<f64>() / nf;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (nf - 1.0);
        // Mean of U(0,1) has sd sqrt(1/12/n); the sample variance has sd sqrt(1/180/n).
        assert!((mean - 0.5).abs() < 5.0 * (1.0 / 12.0 / nf).sqrt(), "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 5.0 * (1.0 / 180.0 / nf).sqrt(), "var {var}");
        // 1.95 / sqrt(n) is the KS critical value at a 0.1 % significance level.
        let d = ks_statistic(&mut xs, |x| x);
        assert!(d < 1.95 / nf.sqrt(), "KS {d}");
    }

    #[test]
    fn normal_moments_and_ks() {
        let n = 100_000_u64;
        let mut xs: Vec<f64> = (0..n).map(|i| normal(99, 0, i)).collect();
        let nf = n as f64;
        let mean = xs.iter().sum::<f64>() / nf;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (nf - 1.0);
        // sd of the mean is 1/sqrt(n); of the sample variance sqrt(2/n).
        assert!(mean.abs() < 5.0 / nf.sqrt(), "mean {mean}");
        assert!((var - 1.0).abs() < 5.0 * (2.0 / nf).sqrt(), "var {var}");
        let d = ks_statistic(&mut xs, normal_cdf);
        assert!(d < 1.95 / nf.sqrt(), "KS {d}");
    }

    #[test]
    fn uniform_and_normal_at_one_counter_are_uncorrelated() {
        let n = 50_000_u64;
        let nf = n as f64;
        let cov = (0..n).map(|i| (uniform(11, 1, i) - 0.5) * normal(11, 1, i)).sum::<f64>() / nf;
        // sd of the product mean is sqrt(1/12 / n).
        assert!(cov.abs() < 5.0 * (1.0 / 12.0 / nf).sqrt(), "cov {cov}");
    }

    #[test]
    fn normal_f32_moments_and_ks() {
        let n = 100_000_u64;
        let mut xs: Vec<f64> = (0..n).map(|i| f64::from(normal_f32(99, 1, i))).collect();
        let nf = n as f64;
        let mean = xs.iter().sum::<f64>() / nf;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (nf - 1.0);
        assert!(mean.abs() < 5.0 / nf.sqrt(), "mean {mean}");
        assert!((var - 1.0).abs() < 5.0 * (2.0 / nf).sqrt(), "var {var}");
        let d = ks_statistic(&mut xs, normal_cdf);
        assert!(d < 1.95 / nf.sqrt(), "KS {d}");
    }

    /// Sample correlation of two equally long series.
    fn correlation(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
        let va: f64 = a.iter().map(|x| (x - ma) * (x - ma)).sum();
        let vb: f64 = b.iter().map(|y| (y - mb) * (y - mb)).sum();
        cov / (va * vb).sqrt()
    }

    #[test]
    fn neighbouring_streams_seeds_and_indices_are_uncorrelated() {
        // Neighbours differ in one counter or key bit, where a weak mixer would show: streams
        // s and s + 1 (the Dryden channels of neighbouring samples), seeds s and s + 1, index
        // i against i + 1 (lag-1 autocorrelation), and the two normals of one pair.
        let n = 50_000_u64;
        let series = |seed: u64, stream: u64, shift: u64| -> Vec<f64> {
            (0..n).map(|i| normal(seed, stream, i + shift)).collect()
        };
        let base = series(5, 40, 0);
        let pairs: Vec<[f64; 2]> = (0..n).map(|i| normal_pair(5, 40, i)).collect();
        let (p0, p1): (Vec<f64>, Vec<f64>) = pairs.iter().map(|p| (p[0], p[1])).unzip();
        let cases = [
            ("stream + 1", correlation(&base, &series(5, 41, 0))),
            ("seed + 1", correlation(&base, &series(6, 40, 0))),
            ("index + 1", correlation(&base, &series(5, 40, 1))),
            ("stream + 2^32", correlation(&base, &series(5, 40 + (1 << 32), 0))),
            ("pair", correlation(&p0, &p1)),
        ];
        for (what, r) in cases {
            // Under independence r has sd 1/sqrt(n) ≈ 0.0045; 5 sd.
            assert!(r.abs() < 5.0 / (n as f64).sqrt(), "{what}: correlation {r}");
        }
        assert_eq!(p1, base);
    }

    #[test]
    fn below_covers_range_without_exceeding() {
        for n in [1_u64, 2, 3, 10, 1000] {
            for i in 0..200 {
                assert!(below(bits(1, 1, i), n) < n);
            }
        }
        assert_eq!(below(u64::MAX, 10), 9);
        assert_eq!(below(0, 10), 0);
    }

    proptest! {
        #[test]
        fn uniform_in_unit_interval(seed: u64, stream: u64, index: u64) {
            let u = uniform(seed, stream, index);
            prop_assert!((0.0..1.0).contains(&u));
        }

        #[test]
        fn normal_is_finite(seed: u64, stream: u64, index: u64) {
            prop_assert!(normal(seed, stream, index).abs() < 8.3);
            prop_assert!(normal_f32(seed, stream, index).abs() < 8.3);
        }

        #[test]
        fn uniform_f32_is_the_uniform_truncated_to_24_bits(seed: u64, stream: u64, index: u64) {
            let u = uniform(seed, stream, index);
            let u32_ = f64::from(uniform_f32(seed, stream, index));
            prop_assert_eq!(u32_.to_bits(), ((u * 16_777_216.0).floor() / 16_777_216.0).to_bits());
        }

        #[test]
        fn normal_f32_is_within_tolerance_of_normal(hi: u32, lo: u32) {
            let z = normal_from_words(hi, lo);
            let z32 = f64::from(normal_f32_from_words(hi, lo));
            prop_assert!((z32 - z).abs() <= NORMAL_F32_TOLERANCE * z.abs().max(1.0));
        }

        #[test]
        fn inv_cdf_round_trips_through_cdf(p in 1e-12_f64..(1.0 - 1e-12)) {
            let x = normal_inv_cdf(p);
            let back = normal_cdf(x);
            // Relative to the smaller tail, where the CDF is well conditioned, plus the
            // rounding of p itself, which bounds what the upper tail can resolve.
            let tail = p.min(1.0 - p);
            let tol = 1e-13 * tail + 2.0 * f64::EPSILON * p;
            prop_assert!((back - p).abs() <= tol, "p={} back={}", p, back);
        }

        #[test]
        fn inv_cdf_is_monotone(a in 0.0_f64..1.0, b in 0.0_f64..1.0) {
            let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
            prop_assert!(normal_inv_cdf(lo) <= normal_inv_cdf(hi));
        }
    }
}
