//! Counter-based random numbers and the standard normal transforms built on them.
//!
//! Owns the one source of randomness in squall: Philox-4x64-10 (Salmon et al., "Parallel
//! random numbers: as easy as 1, 2, 3", SC'11), used as a keyed hash. A draw is a pure function
//! of `(seed, stream, index)`:
//!
//! * key = `[seed, stream]`, counter = `[index, 0, 0, 0]`;
//! * [`uniform`] takes output word 0 and [`normal`] output word 1 of that block.
//!
//! Because nothing is sequential, sample `i`'s draw for parameter `j` is the same whatever the
//! sample count, the thread that computes it or the order samples are visited in, which is what
//! makes parallel Monte Carlo runs reproducible. Philox is chosen over an ad-hoc hash because its
//! statistical quality is published (it passes TestU01 BigCrush for every key) and numpy ships
//! the same generator, so the implementation is checked against numpy's known answers.
//!
//! Also owns the standard normal CDF ([`normal_cdf`], Cody's erfc rationals) and its inverse
//! ([`normal_inv_cdf`], Wichura's AS241), which the distribution and design code share.

/// Philox-4x64 round multipliers (Random123 `PHILOX_M4x64_0/1`).
const PHILOX_M0: u64 = 0xD2E7_470E_E14C_6C93;
const PHILOX_M1: u64 = 0xCA5A_8263_9512_1157;
/// Philox-4x64 key schedule increments (Weyl constants: golden ratio and sqrt(3) - 1).
const PHILOX_W0: u64 = 0x9E37_79B9_7F4A_7C15;
const PHILOX_W1: u64 = 0xBB67_AE85_84CA_A73B;

/// 2^-53: one unit in the last place of a 53-bit fraction in [0, 1).
const TWO_POW_NEG_53: f64 = 1.0 / 9_007_199_254_740_992.0;

/// The Philox-4x64-10 block function: encrypts a 256-bit `counter` under a 128-bit `key`.
///
/// Words are little-endian (word 0 least significant), matching Random123 and
/// `numpy.random.Philox`. Exposed for callers that need more than the two words that
/// [`uniform`] and [`normal`] use.
pub fn philox4x64_10(counter: [u64; 4], key: [u64; 2]) -> [u64; 4] {
    let mut ctr = counter;
    let mut k = key;
    for round in 0..10 {
        if round > 0 {
            k[0] = k[0].wrapping_add(PHILOX_W0);
            k[1] = k[1].wrapping_add(PHILOX_W1);
        }
        let p0 = u128::from(PHILOX_M0) * u128::from(ctr[0]);
        let p1 = u128::from(PHILOX_M1) * u128::from(ctr[2]);
        // Truncating casts split the 128-bit products into their high and low halves.
        let (hi0, lo0) = ((p0 >> 64) as u64, p0 as u64);
        let (hi1, lo1) = ((p1 >> 64) as u64, p1 as u64);
        ctr = [hi1 ^ ctr[1] ^ k[0], lo1, hi0 ^ ctr[3] ^ k[1], lo0];
    }
    ctr
}

/// The full 256-bit Philox block for `(seed, stream, index)`.
///
/// Word 0 feeds [`uniform`] and word 1 feeds [`normal`]; words 2 and 3 are free for callers
/// that need extra bits tied to the same draw.
pub fn block(seed: u64, stream: u64, index: u64) -> [u64; 4] {
    philox4x64_10([index, 0, 0, 0], [seed, stream])
}

/// 64 random bits for `(seed, stream, index)` (word 0 of [`block`], the bits behind
/// [`uniform`]).
pub fn bits(seed: u64, stream: u64, index: u64) -> u64 {
    block(seed, stream, index)[0]
}

/// Uniform draw in [0, 1) with 53 random bits, a pure function of `(seed, stream, index)`.
///
/// The value is `k * 2^-53` for the top 53 bits `k` of word 0, so every representable
/// multiple of 2^-53 is equally likely and 1.0 is never returned.
pub fn uniform(seed: u64, stream: u64, index: u64) -> f64 {
    to_unit(bits(seed, stream, index))
}

/// Standard normal draw, a pure function of `(seed, stream, index)`.
///
/// Inverse-CDF method: word 1 of the block becomes the open-interval uniform
/// `(k + 0.5) * 2^-53` (never 0 or 1, so the result is always finite, |z| < 8.3) and is
/// mapped through [`normal_inv_cdf`]. Inverse CDF rather than Box–Muller keeps one draw per
/// value and makes the map monotone. Word 1 rather than word 0 keeps `normal` and [`uniform`]
/// at the same `(seed, stream, index)` independent.
pub fn normal(seed: u64, stream: u64, index: u64) -> f64 {
    let word = block(seed, stream, index)[1];
    normal_inv_cdf(((word >> 11) as f64 + 0.5) * TWO_POW_NEG_53)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference_data::{ints, nums, parse};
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

    #[test]
    fn philox_matches_numpy_known_answers() {
        let data = reference();
        let cases = data["philox4x64_10"].as_array().expect("cases");
        assert!(cases.len() >= 5);
        for case in cases {
            let c = ints(&case["counter"]);
            let k = ints(&case["key"]);
            let want = ints(&case["output"]);
            let got = philox4x64_10([c[0], c[1], c[2], c[3]], [k[0], k[1]]);
            assert_eq!(got.to_vec(), want, "counter {c:?} key {k:?}");
        }
    }

    #[test]
    fn philox_zero_block_is_random123_known_answer() {
        // Random123's kat_vectors line "philox4x64 10 0 0 0 0 0 0".
        let got = philox4x64_10([0; 4], [0; 2]);
        assert_eq!(
            got,
            [
                0x1655_4d9e_ca36_314c,
                0xdb20_fe9d_672d_0fdc,
                0xd7e7_72ce_e186_176b,
                0x7e68_b68a_ec7b_a23b
            ]
        );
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
