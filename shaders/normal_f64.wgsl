// normal_f64.wgsl — `normal_from_words` for the f64 kernels: `rng::normal_from_words`, i.e.
// AS241 (`normal_inv_cdf`) in f64 on the exact tail probability. WGSL/SPIR-V has no f64 `log`,
// so `ln_f64_parts` builds ln t from its exact exponent and mantissa with + − × ÷ (the
// atanh series of `rng::ln_f32_parts` carried to s^22, |s| ≤ 0.172, first omitted term below
// 1e-18 relative; ln 2 split as in fdlibm so e · ln2_hi is exact). The normal then agrees
// with the CPU's to a few f64 ulps (the CPU's `ln` is correctly rounded or nearly; this one is
// within about 2 ulps). Composed by src/sim/gpu/shader.rs after common.wgsl for the f64
// closed-loop module only.

const AS241_A0_F64: f64 = 0x1.b18d91e9eef75p+1; // 3.3871328727963666080e0
const AS241_A1_F64: f64 = 0x1.0a4888b1a436ep+7; // 1.3314166789178437745e2
const AS241_A2_F64: f64 = 0x1.ece5d2213c0ccp+10; // 1.9715909503065514427e3
const AS241_A3_F64: f64 = 0x1.ad1d8cd4ee71dp+13; // 1.3731693765509461125e4
const AS241_A4_F64: f64 = 0x1.66c3e869b752ap+15; // 4.5921953931549871457e4
const AS241_A5_F64: f64 = 0x1.06c1c55b78f20p+16; // 6.7265770927008700853e4
const AS241_A6_F64: f64 = 0x1.052d26b2e45e4p+15; // 3.3430575583588128105e4
const AS241_A7_F64: f64 = 0x1.39a296f7d925ep+11; // 2.5090809287301226727e3
const AS241_B0_F64: f64 = 0x1.0000000000000p+0; // 1.0
const AS241_B1_F64: f64 = 0x1.5281b386e1ab5p+5; // 4.2313330701600911252e1
const AS241_B2_F64: f64 = 0x1.5797efdc8b3f7p+9; // 6.8718700749205790830e2
const AS241_B3_F64: f64 = 0x1.512322e75c89fp+12; // 5.3941960214247511077e3
const AS241_B4_F64: f64 = 0x1.4b772d5d65266p+14; // 2.1213794301586595867e4
const AS241_B5_F64: f64 = 0x1.3317caa64f4bep+15; // 3.9307895800092710610e4
const AS241_B6_F64: f64 = 0x1.c0e457cb1ae76p+14; // 2.8729085735721942674e4
const AS241_B7_F64: f64 = 0x1.46a7eca984b69p+12; // 5.2264952788528545610e3
const AS241_C0_F64: f64 = 0x1.6c665fde9526ap+0; // 1.42343711074968357734e0
const AS241_C1_F64: f64 = 0x1.2857748cab19bp+2; // 4.63033784615654529590e0
const AS241_C2_F64: f64 = 0x1.713f71462256ap+2; // 5.76949722146069140550e0
const AS241_C3_F64: f64 = 0x1.d2ecb1a3d02c4p+1; // 3.64784832476320460504e0
const AS241_C4_F64: f64 = 0x1.453cc085375b2p+0; // 1.27045825245236838258e0
const AS241_C5_F64: f64 = 0x1.ef2abb9b85c37p-3; // 2.41780725177450611770e-1
const AS241_C6_F64: f64 = 0x1.744eb6c45ec67p-6; // 2.27238449892691845833e-2
const AS241_C7_F64: f64 = 0x1.9615ac0b7ace9p-11; // 7.74545014278341407640e-4
const AS241_D0_F64: f64 = 0x1.0000000000000p+0; // 1.0
const AS241_D1_F64: f64 = 0x1.06cefbb46a449p+1; // 2.05319162663775882187e0
const AS241_D2_F64: f64 = 0x1.ad278e6526633p+0; // 1.67638483018380384940e0
const AS241_D3_F64: f64 = 0x1.61292f23385c9p-1; // 6.89767334985100004550e-1
const AS241_D4_F64: f64 = 0x1.2f5123394f040p-3; // 1.48103976427480074590e-1
const AS241_D5_F64: f64 = 0x1.f207a7eab17bfp-7; // 1.51986665636164571966e-2
const AS241_D6_F64: f64 = 0x1.1f18cbfdf2728p-11; // 5.47593808499534494600e-4
const AS241_D7_F64: f64 = 0x1.20d3f686439e4p-30; // 1.05075007164441684324e-9
const AS241_E0_F64: f64 = 0x1.aa1b1c13ee526p+2; // 6.65790464350110377720e0
const AS241_E1_F64: f64 = 0x1.5daea6e875003p+2; // 5.46378491116411436990e0
const AS241_E2_F64: f64 = 0x1.c8ea6461fa445p+0; // 1.78482653991729133580e0
const AS241_E3_F64: f64 = 0x1.2fad9315255cfp-2; // 2.96560571828504891230e-1
const AS241_E4_F64: f64 = 0x1.b2b41193b4ee7p-6; // 2.65321895265761230930e-2
const AS241_E5_F64: f64 = 0x1.45c1908425345p-10; // 1.24266094738807843860e-3
const AS241_E6_F64: f64 = 0x1.c6ec6cc59e02ap-16; // 2.71155556874348757815e-5
const AS241_E7_F64: f64 = 0x1.afb74d693bf93p-23; // 2.01033439929228813265e-7
const AS241_F0_F64: f64 = 0x1.0000000000000p+0; // 1.0
const AS241_F1_F64: f64 = 0x1.331d34fc7d77fp-1; // 5.99832206555887937690e-1
const AS241_F2_F64: f64 = 0x1.186eb183443fbp-3; // 1.36929880922735805310e-1
const AS241_F3_F64: f64 = 0x1.e76f93215462ap-7; // 1.48753612908506148525e-2
const AS241_F4_F64: f64 = 0x1.9c8bc979dc5d7p-11; // 7.86869131145613259100e-4
const AS241_F5_F64: f64 = 0x1.35c2c496374bfp-16; // 1.84631831751005468180e-5
const AS241_F6_F64: f64 = 0x1.31446f740b9e0p-23; // 1.42151175831644588870e-7
const AS241_F7_F64: f64 = 0x1.269bff1f8c190p-49; // 2.04426310338993978564e-15

// 1 / (2k + 1), k = 0..11, correctly rounded.
const LN_F64_INV: array<f64, 12> = array<f64, 12>(0x1.0000000000000p+0, 0x1.5555555555555p-2, 0x1.999999999999ap-3, 0x1.2492492492492p-3, 0x1.c71c71c71c71cp-4, 0x1.745d1745d1746p-4, 0x1.3b13b13b13b14p-4, 0x1.1111111111111p-4, 0x1.e1e1e1e1e1e1ep-5, 0x1.af286bca1af28p-5, 0x1.8618618618618p-5, 0x1.642c8590b2164p-5);
// fdlibm's ln 2 = LN2_HI + LN2_LO, LN2_HI with 32 trailing zero bits.
const LN2_HI_F64: f64 = 0x1.62e42fee00000p-1;
const LN2_LO_F64: f64 = 0x1.a39ef35793c76p-33;
// √2 (the split point of the mantissa range).
const SQRT2_F64: f64 = 0x1.6a09e667f3bcdp+0;

fn poly8_f64(c0: f64, c1: f64, c2: f64, c3: f64, c4: f64, c5: f64, c6: f64, c7: f64, x: f64) -> f64 {
    var acc = c7;
    acc = acc * x + c6;
    acc = acc * x + c5;
    acc = acc * x + c4;
    acc = acc * x + c3;
    acc = acc * x + c2;
    acc = acc * x + c1;
    acc = acc * x + c0;
    return acc;
}

// ln(mant · 2^e) for mant in [1, 2).
fn ln_f64_parts(e_in: i32, mant_in: f64) -> f64 {
    var m = mant_in;
    var e = e_in;
    if (m > SQRT2_F64) {
        m = m * 0.5;
        e = e_in + 1;
    }
    // m in [√½, √2]: m − 1 is exact.
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let s2 = s * s;
    var series = LN_F64_INV[11];
    for (var k = 10; k >= 0; k--) {
        series = series * s2 + LN_F64_INV[k];
    }
    let ef = f64(e);
    return ef * LN2_HI_F64 + (ef * LN2_LO_F64 + 2.0 * s * series);
}

// `rng::normal_from_words(hi, lo)`.
fn normal_from_words(hi: u32, lo: u32) -> f64 {
    let p = tail_parts(hi, lo);
    // n < 2^53 and the scalings are by powers of two: t and the mantissa are exact.
    let t = (f64(p.n_hi) * 4294967296.0 + f64(p.n_lo)) * 0x1p-54;
    let q = t - 0.5;
    var z: f64;
    if (abs(q) <= 0.425) {
        let r = 0.180625 - q * q;
        z = q * poly8_f64(AS241_A0_F64, AS241_A1_F64, AS241_A2_F64, AS241_A3_F64, AS241_A4_F64, AS241_A5_F64, AS241_A6_F64, AS241_A7_F64, r)
            / poly8_f64(AS241_B0_F64, AS241_B1_F64, AS241_B2_F64, AS241_B3_F64, AS241_B4_F64, AS241_B5_F64, AS241_B6_F64, AS241_B7_F64, r);
    } else {
        let mant = f64(p.top_hi) * 0x1p-31 + f64(p.top_lo) * 0x1p-63;
        let r0 = sqrt(-ln_f64_parts(9 - i32(p.lz), mant));
        var mag: f64;
        if (r0 <= 5.0) {
            let r = r0 - 1.6;
            mag = poly8_f64(AS241_C0_F64, AS241_C1_F64, AS241_C2_F64, AS241_C3_F64, AS241_C4_F64, AS241_C5_F64, AS241_C6_F64, AS241_C7_F64, r)
                / poly8_f64(AS241_D0_F64, AS241_D1_F64, AS241_D2_F64, AS241_D3_F64, AS241_D4_F64, AS241_D5_F64, AS241_D6_F64, AS241_D7_F64, r);
        } else {
            let r = r0 - 5.0;
            mag = poly8_f64(AS241_E0_F64, AS241_E1_F64, AS241_E2_F64, AS241_E3_F64, AS241_E4_F64, AS241_E5_F64, AS241_E6_F64, AS241_E7_F64, r)
                / poly8_f64(AS241_F0_F64, AS241_F1_F64, AS241_F2_F64, AS241_F3_F64, AS241_F4_F64, AS241_F5_F64, AS241_F6_F64, AS241_F7_F64, r);
        }
        // q < 0: the lower tail.
        z = -mag;
    }
    if (p.upper) {
        return -z;
    }
    return z;
}
