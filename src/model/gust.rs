//! Vertical gust inputs seen by the aircraft: the CS-25.341(a) discrete 1−cos gust with its
//! design amplitude, and Dryden turbulence shaping filters discretised exactly for a sample time.
//! It owns the gust velocity as a function of distance or time; it does not own the random
//! numbers that drive the turbulence (callers pass η, drawn from the counter-based generator) nor
//! the delay line feeding stations aft of the gust sensor.
//!
//! **Noise convention.** The Dryden filters are driven by *unit-intensity* white noise
//! η(t), E[η(t) η(t+τ)] = δ(τ), whose two-sided spectral density is 1. With that convention
//! the filters below have output variance exactly σ². References that write the spectra as
//! Φ(Ω) over one-sided frequency carry an extra 1/√π in the filter gain (e.g. MIL-F-8785C's
//! σ√(2L/(πV))); do not add it here. The discrete filters take η\[k\] ~ N(0, 1) per sample and
//! already contain the √T scaling of the sampled noise.

use crate::model::atmosphere;

/// Shortest design gust gradient H of CS-25.341(a), m.
pub const MIN_GRADIENT_M: f64 = 9.0;
/// Longest design gust gradient H of CS-25.341(a), m.
pub const MAX_GRADIENT_M: f64 = 107.0;

/// Discrete "1 − cos" gust of CS-25.341(a), a frozen field penetrated at the true airspeed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OneMinusCosine {
    /// Gust gradient H: the distance from zero to peak velocity (half the gust length), m.
    pub gradient_m: f64,
    /// Peak gust velocity U_ds in true airspeed, m/s (positive = upward).
    pub amplitude_m_s: f64,
}

impl OneMinusCosine {
    /// Gust velocity (m/s TAS) at `distance_m` into the gust:
    /// (U_ds/2)(1 − cos(π s/H)) for 0 ≤ s ≤ 2H, zero elsewhere (and for a non-finite s).
    pub fn velocity(&self, distance_m: f64) -> f64 {
        if !(0.0..=2.0 * self.gradient_m).contains(&distance_m) {
            return 0.0;
        }
        0.5 * self.amplitude_m_s
            * (1.0 - (std::f64::consts::PI * distance_m / self.gradient_m).cos())
    }

    /// Gust velocity (m/s TAS) at time `t_s` for a point that enters the gust at `start_s`
    /// flying at `airspeed_m_s` (TAS): the frozen-field distance is V (t − t0).
    pub fn at_time(&self, t_s: f64, airspeed_m_s: f64, start_s: f64) -> f64 {
        self.velocity(airspeed_m_s * (t_s - start_s))
    }
}

/// Design conditions for the CS-25.341(a) gust amplitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GustDesign {
    /// Flight altitude, m (within the ISA range of [`atmosphere::isa`]).
    pub altitude_m: f64,
    /// Flight-profile alleviation factor F_g in (0, 1]; 1 unless the study gives weights
    /// (see [`flight_profile_alleviation`]).
    pub flight_profile_alleviation: f64,
    /// True at the design dive speed V_D, where the reference velocity is halved.
    pub at_vd: bool,
}

impl GustDesign {
    /// Design at `altitude_m`, speed V_C, with F_g = 1.
    pub fn new(altitude_m: f64) -> Self {
        Self { altitude_m, flight_profile_alleviation: 1.0, at_vd: false }
    }

    /// Reference gust velocity U_ref at V_C (m/s EAS) of CS-25.341(a)(5): 17.07 m/s at sea
    /// level, linear to 13.41 m/s at 4572 m (15 000 ft), then linear to 6.36 m/s at 18 288 m
    /// (60 000 ft).
    ///
    /// The rule is only given between sea level and 60 000 ft; below sea level the sea-level
    /// value and above 18 288 m the 6.36 m/s value are held (an assumption, not CS-25 text).
    pub fn u_ref_eas(altitude_m: f64) -> f64 {
        const H1: f64 = 4572.0;
        const H2: f64 = 18_288.0;
        const U0: f64 = 17.07;
        const U1: f64 = 13.41;
        const U2: f64 = 6.36;
        let h = altitude_m.clamp(0.0, H2);
        if h <= H1 { U0 + (U1 - U0) * h / H1 } else { U1 + (U2 - U1) * (h - H1) / (H2 - H1) }
    }

    /// Reference velocity for this design point (m/s EAS): [`Self::u_ref_eas`], halved at V_D.
    pub fn reference_eas(&self) -> f64 {
        let u = Self::u_ref_eas(self.altitude_m);
        if self.at_vd { 0.5 * u } else { u }
    }

    /// Design gust amplitude U_ds = U_ref · F_g · (H/107)^(1/6) in m/s EAS.
    ///
    /// Errors when H is outside [9, 107] m or F_g is outside (0, 1].
    pub fn design_amplitude_eas(&self, gradient_m: f64) -> Result<f64, String> {
        if !(MIN_GRADIENT_M..=MAX_GRADIENT_M).contains(&gradient_m) {
            return Err(format!(
                "gust gradient H = {gradient_m} m is outside the CS-25.341(a) range \
                 [{MIN_GRADIENT_M}, {MAX_GRADIENT_M}] m"
            ));
        }
        let f_g = self.flight_profile_alleviation;
        if !(f_g > 0.0 && f_g <= 1.0) {
            return Err(format!("flight-profile alleviation factor F_g = {f_g} must be in (0, 1]"));
        }
        Ok(self.reference_eas() * f_g * (gradient_m / MAX_GRADIENT_M).powf(1.0 / 6.0))
    }

    /// Design gust amplitude U_ds in m/s TAS at this altitude (EAS · √(ρ0/ρ)).
    ///
    /// Errors like [`Self::design_amplitude_eas`], and when the altitude is outside the ISA
    /// range.
    pub fn design_amplitude_tas(&self, gradient_m: f64) -> Result<f64, String> {
        let eas = self.design_amplitude_eas(gradient_m)?;
        Ok(eas * atmosphere::tas_over_eas(self.altitude_m)?)
    }

    /// The design 1−cos gust of gradient `gradient_m` at this design point (amplitude in TAS).
    ///
    /// Errors like [`Self::design_amplitude_tas`].
    pub fn gust(&self, gradient_m: f64) -> Result<OneMinusCosine, String> {
        Ok(OneMinusCosine { gradient_m, amplitude_m_s: self.design_amplitude_tas(gradient_m)? })
    }
}

/// Flight-profile alleviation factor F_g of CS-25.341(a)(6) at `altitude_m`.
///
/// R1 = MLW/MTOW, R2 = MZFW/MTOW, Z_mo = maximum operating altitude (m):
/// F_gm = √(R2 · tan(π R1/4)), F_gz = 1 − Z_mo/76 200, F_g(0) = ½(F_gz + F_gm), rising
/// linearly to 1 at Z_mo and held at 1 above it (and at F_g(0) below sea level). The ratios
/// are expected in (0, 1] and Z_mo > 0; other inputs give a value outside (0, 1] (or NaN) that
/// [`GustDesign::design_amplitude_eas`] rejects.
pub fn flight_profile_alleviation(
    mlw_over_mtow: f64,
    mzfw_over_mtow: f64,
    zmo_m: f64,
    altitude_m: f64,
) -> f64 {
    let f_gm = (mzfw_over_mtow * (std::f64::consts::FRAC_PI_4 * mlw_over_mtow).tan()).sqrt();
    let f_gz = 1.0 - zmo_m / 76_200.0;
    let f_g0 = 0.5 * (f_gz + f_gm);
    if altitude_m >= zmo_m {
        1.0
    } else {
        let h = altitude_m.max(0.0);
        f_g0 + (1.0 - f_g0) * h / zmo_m
    }
}

fn check_turbulence_inputs(
    sigma_m_s: f64,
    length_m: f64,
    airspeed_m_s: f64,
    dt_s: f64,
) -> Result<(), String> {
    if !(sigma_m_s.is_finite() && sigma_m_s >= 0.0) {
        return Err(format!("turbulence intensity σ = {sigma_m_s} m/s must be finite and ≥ 0"));
    }
    for (value, what) in [
        (length_m, "turbulence scale length L (m)"),
        (airspeed_m_s, "airspeed V (m/s)"),
        (dt_s, "sample time T (s)"),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(format!("{what} = {value} must be finite and > 0"));
        }
    }
    Ok(())
}

/// First-order Dryden filter (longitudinal u_g, or any exponentially correlated component),
/// exact for its sample time: u\[k+1\] = a u\[k\] + σ √(1 − a²) η\[k\], a = exp(−V T/L).
///
/// This is the sampled Ornstein–Uhlenbeck process, the output of σ √(2L/V)/(1 + (L/V) s)
/// driven by unit-intensity white noise, with autocorrelation σ² exp(−V|t|/L); its stationary
/// variance is σ² for any a.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrydenFirstOrder {
    /// Pole of the discrete filter, exp(−V T/L).
    pub a: f64,
    /// Noise gain σ √(1 − a²), m/s per unit η.
    pub gain: f64,
}

impl DrydenFirstOrder {
    /// Filter with intensity `sigma_m_s`, scale length `length_m`, true airspeed
    /// `airspeed_m_s` and sample time `dt_s`.
    ///
    /// Errors on a negative σ or a non-positive L, V or T (and on non-finite values).
    pub fn new(
        sigma_m_s: f64,
        length_m: f64,
        airspeed_m_s: f64,
        dt_s: f64,
    ) -> Result<Self, String> {
        check_turbulence_inputs(sigma_m_s, length_m, airspeed_m_s, dt_s)?;
        let a = (-airspeed_m_s * dt_s / length_m).exp();
        // 1 − a² = −expm1(−2VT/L) keeps precision when VT/L is tiny.
        let one_minus_a2 = -(-2.0 * airspeed_m_s * dt_s / length_m).exp_m1();
        Ok(Self { a, gain: sigma_m_s * one_minus_a2.sqrt() })
    }

    /// Advances `state` one sample with the standard normal draw `eta` and returns the new
    /// gust velocity (m/s). Start from `state = σ·η₀` for a stationary history, or 0 for a
    /// quiet start.
    pub fn step(&self, state: &mut f64, eta: f64) -> f64 {
        *state = self.a * *state + self.gain * eta;
        *state
    }
}

/// Second-order Dryden vertical filter, H_w(s) = σ √(L/V) (1 + √3 (L/V) s)/(1 + (L/V) s)²,
/// exact for its sample time.
///
/// Realisation (controllable canonical form, τ = L/V): ẋ₁ = x₂, ẋ₂ = −x₁/τ² − 2x₂/τ + η,
/// w_g = σ τ^(−3/2) (x₁ + √3 τ x₂). Sampled exactly: x\[k+1\] = Φ x\[k\] + chol(Q_d) η\[k\] with
/// Φ = e^{F T} and Q_d = ∫₀ᵀ e^{Fs} G Gᵀ e^{Fᵀs} ds from Van Loan's method; η\[k\] are two
/// independent standard normals per sample. The output autocorrelation at lag k is then exactly
/// the Dryden σ² (1 − ξ/(2L)) e^{−ξ/L}, ξ = V k T.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrydenVertical {
    /// State transition e^{F T}.
    pub phi: [[f64; 2]; 2],
    /// Lower-triangular Cholesky factor of the discrete noise covariance Q_d.
    pub gamma_chol: [[f64; 2]; 2],
    /// Output row: w_g = c · x, m/s per unit state.
    pub c: [f64; 2],
}

impl DrydenVertical {
    /// Filter with intensity `sigma_m_s`, scale length `length_m`, true airspeed
    /// `airspeed_m_s` and sample time `dt_s`.
    ///
    /// Errors on a negative σ or a non-positive L, V or T (and on non-finite values), and if
    /// the discrete noise covariance is not positive definite (it is for any valid input
    /// unless T/τ underflows).
    pub fn new(
        sigma_m_s: f64,
        length_m: f64,
        airspeed_m_s: f64,
        dt_s: f64,
    ) -> Result<Self, String> {
        check_turbulence_inputs(sigma_m_s, length_m, airspeed_m_s, dt_s)?;
        let tau = length_m / airspeed_m_s;
        let f = [[0.0, 1.0], [-1.0 / (tau * tau), -2.0 / tau]];
        let (phi, q_d) = van_loan_noise_g2(&f, dt_s);
        let gamma_chol = cholesky2(&q_d).ok_or_else(|| {
            format!(
                "Dryden vertical filter: discrete noise covariance is not positive definite \
                 (L = {length_m} m, V = {airspeed_m_s} m/s, T = {dt_s} s)"
            )
        })?;
        let gain = sigma_m_s / (tau * tau.sqrt());
        Ok(Self { phi, gamma_chol, c: [gain, gain * 3.0_f64.sqrt() * tau] })
    }

    /// Advances `state` one sample with two independent standard normal draws `eta` and
    /// returns the new vertical gust velocity w_g (m/s). Start from
    /// [`Self::stationary_state`] for a stationary history, or zeros for a quiet start.
    pub fn step(&self, state: &mut [f64; 2], eta: [f64; 2]) -> f64 {
        let x = *state;
        let g = &self.gamma_chol;
        let p = &self.phi;
        state[0] = p[0][0] * x[0] + p[0][1] * x[1] + g[0][0] * eta[0] + g[0][1] * eta[1];
        state[1] = p[1][0] * x[0] + p[1][1] * x[1] + g[1][0] * eta[0] + g[1][1] * eta[1];
        self.c[0] * state[0] + self.c[1] * state[1]
    }

    /// Stationary state covariance P = Φ P Φᵀ + Q_d of the discrete filter.
    pub fn stationary_covariance(&self) -> [[f64; 2]; 2] {
        let q = mul2(&self.gamma_chol, &transpose2(&self.gamma_chol));
        // Smith's doubling: after n rounds P sums 2ⁿ terms Φᵏ Q Φᵀᵏ. Stop when Φ^(2ⁿ) has
        // decayed below round-off (e^{−2ⁿT/τ} < 1e-18), i.e. after about log2(42 τ/T) rounds.
        let mut p = q;
        let mut a = self.phi;
        for _ in 0..200 {
            if norm1(&a) < 1e-18 {
                break;
            }
            p = add(&p, &mul2(&mul2(&a, &p), &transpose2(&a)));
            a = mul2(&a, &a);
        }
        p
    }

    /// A state drawn from the stationary distribution with two standard normals `eta`:
    /// chol(P) · η. Starting here avoids the quiet-start transient of a few τ.
    pub fn stationary_state(&self, eta: [f64; 2]) -> [f64; 2] {
        // P is positive definite whenever Q_d is (checked in `new`); the zero fallback can
        // only be reached for a hand-built, invalid filter.
        let l = cholesky2(&self.stationary_covariance()).unwrap_or([[0.0; 2]; 2]);
        [l[0][0] * eta[0], l[1][0] * eta[0] + l[1][1] * eta[1]]
    }
}

/// Φ = e^{F T} and Q_d = ∫₀ᵀ e^{Fs} G Gᵀ e^{Fᵀs} ds for G = [0, 1]ᵀ (unit intensity).
///
/// Van Loan: exp([[−F, GGᵀ], [0, Fᵀ]] h) = [[e^{−Fh}, e^{−Fh} Q(h)], [0, e^{Fᵀh}]]. The
/// e^{−Fh} block grows like e^{h/τ}, so for T ≫ τ a single exponential would lose all digits
/// of Q to cancellation. We therefore apply Van Loan over h = T/2ʲ with ‖F h‖₁ ≤ ½ and double
/// back up with Q(2h) = Q(h) + Φ(h) Q(h) Φ(h)ᵀ, Φ(2h) = Φ(h)², which is exact.
#[allow(non_snake_case, reason = "matrix names follow the Van Loan paper")]
fn van_loan_noise_g2(F: &[[f64; 2]; 2], dt_s: f64) -> ([[f64; 2]; 2], [[f64; 2]; 2]) {
    let mut doublings = 0_i32;
    let mut h = dt_s;
    // Capped: beyond 2⁶⁰ sub-steps Φ(T) has underflowed to zero anyway.
    while norm1(F) * h > 0.5 && doublings < 60 {
        doublings += 1;
        h *= 0.5;
    }
    let mut m = [[0.0; 4]; 4];
    for i in 0..2 {
        for j in 0..2 {
            m[i][j] = -F[i][j] * h;
            m[i + 2][j + 2] = F[j][i] * h;
        }
    }
    m[1][3] = h; // G Gᵀ = [[0, 0], [0, 1]]
    let e = expm(&m);
    let mut phi = [[0.0; 2]; 2];
    let mut e12 = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            phi[i][j] = e[j + 2][i + 2];
            e12[i][j] = e[i][j + 2];
        }
    }
    let mut q = symmetrize(&mul2(&phi, &e12));
    for _ in 0..doublings {
        q = symmetrize(&add(&q, &mul2(&mul2(&phi, &q), &transpose2(&phi))));
        phi = mul2(&phi, &phi);
    }
    (phi, q)
}

/// Matrix exponential of a small dense matrix by Taylor series with scaling and squaring.
///
/// A is scaled by 2⁻ˢ so that ‖A 2⁻ˢ‖₁ ≤ ½; the series is then summed until the next term is
/// below 1e-17 of the sum (the truncation error is below ½¹⁹/19! ≈ 2e-23 after 18 terms, so
/// round-off dominates) and squared s times. For the ‖A‖₁ ≤ ~1 matrices used here (Van Loan
/// sub-steps) that gives a relative accuracy of a few ulp, well inside 1e-13; squaring many
/// times amplifies round-off for large non-normal A, which is why callers subdivide first.
fn expm<const N: usize>(a: &[[f64; N]; N]) -> [[f64; N]; N] {
    let norm = norm1(a);
    let mut squarings = 0_i32;
    // Bounded loop: a finite norm needs at most ~1025 halvings; a non-finite one is a caller bug
    // and yields non-finite output rather than a hang.
    while norm * 2f64.powi(-squarings) > 0.5 && squarings < 1100 {
        squarings += 1;
    }
    let scale = 2f64.powi(-squarings);
    let mut scaled = *a;
    for row in scaled.iter_mut() {
        for v in row.iter_mut() {
            *v *= scale;
        }
    }
    let mut sum = identity::<N>();
    let mut term = identity::<N>();
    for k in 1..=30 {
        term = mul(&term, &scaled);
        let inv_k = 1.0 / f64::from(k);
        for row in term.iter_mut() {
            for v in row.iter_mut() {
                *v *= inv_k;
            }
        }
        sum = add(&sum, &term);
        if norm1(&term) <= 1e-17 * norm1(&sum) {
            break;
        }
    }
    for _ in 0..squarings {
        sum = mul(&sum, &sum);
    }
    sum
}

/// Lower-triangular L with L Lᵀ = Q for a symmetric 2×2 Q; `None` unless Q is positive
/// definite (up to a round-off margin on the Schur complement, clamped to zero).
fn cholesky2(q: &[[f64; 2]; 2]) -> Option<[[f64; 2]; 2]> {
    if !(q[0][0] > 0.0 && q[0][0].is_finite()) {
        return None;
    }
    let l11 = q[0][0].sqrt();
    let l21 = q[1][0] / l11;
    let schur = q[1][1] - l21 * l21;
    // A Schur complement a few ulp below zero is round-off of a (near-)singular Q.
    if schur.is_nan() || schur < -1e-14 * q[1][1].abs() {
        return None;
    }
    Some([[l11, 0.0], [l21, schur.max(0.0).sqrt()]])
}

fn identity<const N: usize>() -> [[f64; N]; N] {
    let mut m = [[0.0; N]; N];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    m
}

fn mul<const N: usize>(a: &[[f64; N]; N], b: &[[f64; N]; N]) -> [[f64; N]; N] {
    let mut c = [[0.0; N]; N];
    for i in 0..N {
        for k in 0..N {
            for j in 0..N {
                c[i][j] += a[i][k] * b[k][j];
            }
        }
    }
    c
}

fn mul2(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    mul(a, b)
}

fn add<const N: usize>(a: &[[f64; N]; N], b: &[[f64; N]; N]) -> [[f64; N]; N] {
    let mut c = *a;
    for i in 0..N {
        for j in 0..N {
            c[i][j] += b[i][j];
        }
    }
    c
}

fn transpose2(a: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [[a[0][0], a[1][0]], [a[0][1], a[1][1]]]
}

fn symmetrize(a: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let off = 0.5 * (a[0][1] + a[1][0]);
    [[a[0][0], off], [off, a[1][1]]]
}

/// Induced 1-norm (maximum absolute column sum).
fn norm1<const N: usize>(a: &[[f64; N]; N]) -> f64 {
    (0..N).map(|j| (0..N).map(|i| a[i][j].abs()).sum::<f64>()).fold(0.0, f64::max)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "a failed unwrap is a failed test")]
mod tests {
    use super::*;

    fn close(actual: f64, expected: f64, tol: f64) -> bool {
        (actual - expected).abs() <= tol
    }

    fn rel_close(actual: f64, expected: f64, rel: f64) -> bool {
        (actual - expected).abs() <= rel * expected.abs()
    }

    /// White noise from the crate's generator: the pair of stream `stream` at step `k`, as
    /// the simulation draws it.
    fn eta(stream: u64, k: u64) -> [f64; 2] {
        crate::sampling::normal_pair(2024, stream, k)
    }

    #[test]
    fn one_minus_cosine_shape_peak_and_support() {
        let g = OneMinusCosine { gradient_m: 30.0, amplitude_m_s: 10.0 };
        assert!(close(g.velocity(0.0), 0.0, 1e-15));
        assert!(close(g.velocity(15.0), 5.0, 1e-12));
        assert!(close(g.velocity(30.0), 10.0, 1e-12));
        assert!(close(g.velocity(60.0), 0.0, 1e-12));
        assert!(close(g.velocity(-1.0), 0.0, 0.0));
        assert!(close(g.velocity(60.001), 0.0, 0.0));
        assert!(close(g.velocity(f64::NAN), 0.0, 0.0));
        // at V = 100 m/s entering at t = 1 s the peak (s = H = 30 m) comes at t = 1.3 s
        assert!(close(g.at_time(1.3, 100.0, 1.0), 10.0, 1e-9));
        assert!(close(g.at_time(0.9, 100.0, 1.0), 0.0, 0.0));
    }

    #[test]
    fn u_ref_matches_cs25_breakpoints_and_models_check_value() {
        assert!(close(GustDesign::u_ref_eas(0.0), 17.07, 1e-12));
        assert!(close(GustDesign::u_ref_eas(4572.0), 13.41, 1e-12));
        assert!(close(GustDesign::u_ref_eas(18_288.0), 6.36, 1e-12));
        assert!(close(GustDesign::u_ref_eas(20_000.0), 6.36, 1e-12));
        assert!(close(GustDesign::u_ref_eas(-300.0), 17.07, 1e-12));
        // 13.41 − 7.05 · 428/13716 = 13.190
        assert!(close(GustDesign::u_ref_eas(5000.0), 13.19, 5e-3));
        let at_vd = GustDesign { at_vd: true, ..GustDesign::new(5000.0) };
        assert!(close(at_vd.reference_eas(), 0.5 * GustDesign::u_ref_eas(5000.0), 1e-12));
    }

    #[test]
    fn design_amplitude_matches_models_check_values_at_5km() {
        let design = GustDesign::new(5000.0);
        assert!(close(design.design_amplitude_eas(9.0).unwrap(), 8.73, 5e-3));
        assert!(close(design.design_amplitude_tas(9.0).unwrap(), 11.26, 5e-3));
        assert!(close(design.design_amplitude_eas(107.0).unwrap(), 13.19, 5e-3));
        assert!(close(design.design_amplitude_tas(107.0).unwrap(), 17.02, 5e-3));
        let gust = design.gust(107.0).unwrap();
        assert!(close(gust.velocity(107.0), gust.amplitude_m_s, 1e-12));
    }

    #[test]
    fn design_amplitude_rejects_gradient_and_alleviation_out_of_range() {
        let design = GustDesign::new(5000.0);
        assert!(design.design_amplitude_tas(8.9).unwrap_err().contains("8.9"));
        assert!(design.design_amplitude_tas(107.5).is_err());
        assert!(design.design_amplitude_tas(f64::NAN).is_err());
        let bad = GustDesign { flight_profile_alleviation: 1.2, ..design };
        assert!(bad.design_amplitude_eas(50.0).unwrap_err().contains("1.2"));
        let too_high = GustDesign::new(25_000.0);
        assert!(too_high.design_amplitude_tas(50.0).is_err());
    }

    #[test]
    fn flight_profile_alleviation_follows_cs25_formula() {
        // R1 = 0.9, R2 = 0.8, Z_mo = 12 500 m:
        // F_gm = sqrt(0.8 tan(0.225 π)) = sqrt(0.8 · 0.854081) = 0.826598
        // F_gz = 1 − 12500/76200 = 0.835958;  F_g(0) = 0.831278
        let f0 = flight_profile_alleviation(0.9, 0.8, 12_500.0, 0.0);
        assert!(close(f0, 0.831278, 2e-6), "{f0}");
        let half = flight_profile_alleviation(0.9, 0.8, 12_500.0, 6250.0);
        assert!(close(half, 0.5 * (f0 + 1.0), 1e-12));
        assert!(close(flight_profile_alleviation(0.9, 0.8, 12_500.0, 12_500.0), 1.0, 0.0));
        assert!(close(flight_profile_alleviation(0.9, 0.8, 12_500.0, 15_000.0), 1.0, 0.0));
        assert!(close(flight_profile_alleviation(0.9, 0.8, 12_500.0, -100.0), f0, 0.0));
    }

    #[test]
    fn expm_matches_closed_forms() {
        let d = expm(&[[1.0, 0.0], [0.0, -3.0]]);
        assert!(rel_close(d[0][0], 1f64.exp(), 1e-14), "{}", d[0][0] - 1f64.exp());
        assert!(rel_close(d[1][1], (-3f64).exp(), 1e-13), "{}", d[1][1] / (-3f64).exp() - 1.0);
        // nilpotent: exp([[0, 1], [0, 0]]) = [[1, 1], [0, 1]] exactly
        let n = expm(&[[0.0, 1.0], [0.0, 0.0]]);
        assert!(close(n[0][1], 1.0, 1e-15) && close(n[1][0], 0.0, 0.0));
        // rotation by 10 rad: scaling and squaring exercised (‖A‖₁ = 10 → 5 squarings)
        let r = expm(&[[0.0, 10.0], [-10.0, 0.0]]);
        assert!(close(r[0][0], 10f64.cos(), 1e-13) && close(r[0][1], 10f64.sin(), 1e-13));
        assert!(close(r[1][0], -10f64.sin(), 1e-13) && close(r[1][1], 10f64.cos(), 1e-13));
    }

    #[test]
    fn expm_of_double_pole_matches_closed_form() {
        // F = [[0, 1], [−1/τ², −2/τ]]: e^{Ft} = e^{−t/τ} [[1 + t/τ, t], [−t/τ², 1 − t/τ]]
        for (tau, t) in [(4.0, 0.005), (0.3, 0.2), (2.0, 3.0)] {
            let f = [[0.0, t], [-t / (tau * tau), -2.0 * t / tau]];
            let e = expm(&f);
            let u: f64 = t / tau;
            let k = (-u).exp();
            let want = [[k * (1.0 + u), k * t], [-k * t / (tau * tau), k * (1.0 - u)]];
            for i in 0..2 {
                for j in 0..2 {
                    assert!(close(e[i][j], want[i][j], 1e-13 * (1.0 + want[i][j].abs())));
                }
            }
        }
    }

    #[test]
    fn cholesky2_reconstructs_and_rejects_indefinite() {
        let q = [[4.0, 2.0], [2.0, 5.0]];
        let l = cholesky2(&q).unwrap();
        let r = mul2(&l, &transpose2(&l));
        for i in 0..2 {
            for j in 0..2 {
                assert!(close(r[i][j], q[i][j], 1e-14));
            }
        }
        assert!(close(l[0][1], 0.0, 0.0));
        assert!(cholesky2(&[[1.0, 2.0], [2.0, 1.0]]).is_none());
        assert!(cholesky2(&[[0.0, 0.0], [0.0, 1.0]]).is_none());
    }

    /// Continuous stationary covariance of the canonical realisation, diag(τ³/4, τ/4) (from
    /// F P + P Fᵀ + G Gᵀ = 0), so Q_d must equal P − Φ P Φᵀ.
    #[test]
    fn van_loan_noise_matches_lyapunov_identity() {
        for (tau, dt) in [(4.0, 0.005), (0.5, 0.1), (0.1, 5.0), (50.0, 0.001)] {
            let f = [[0.0, 1.0], [-1.0 / (tau * tau), -2.0 / tau]];
            let (phi, q) = van_loan_noise_g2(&f, dt);
            let p = [[tau * tau * tau / 4.0, 0.0], [0.0, tau / 4.0]];
            let want = add(&p, &mul2(&mul2(&phi, &p), &transpose2(&phi)).map(|r| r.map(|v| -v)));
            for i in 0..2 {
                for j in 0..2 {
                    // Absolute error relative to the entry scale of P: the identity itself
                    // cancels when T ≪ τ.
                    let scale = p[i][i].sqrt() * p[j][j].sqrt();
                    assert!(
                        close(q[i][j], want[i][j], 1e-12 * scale),
                        "τ={tau} T={dt} Q[{i}][{j}] = {} vs {}",
                        q[i][j],
                        want[i][j]
                    );
                }
            }
        }
    }

    /// Stationary covariance by solving the 3-unknown discrete Lyapunov system
    /// P = Φ P Φᵀ + Q for symmetric P with Cramer's rule — independent of the doubling
    /// iteration used in `stationary_covariance`.
    fn discrete_lyapunov_direct(phi: &[[f64; 2]; 2], q: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
        let [[a, b], [c, d]] = *phi;
        // unknowns (p11, p12, p22):
        // p11 = a²p11 + 2ab p12 + b² p22 + q11
        // p12 = ac p11 + (ad + bc) p12 + bd p22 + q12
        // p22 = c² p11 + 2cd p12 + d² p22 + q22
        let m = [
            [1.0 - a * a, -2.0 * a * b, -b * b],
            [-a * c, 1.0 - (a * d + b * c), -b * d],
            [-c * c, -2.0 * c * d, 1.0 - d * d],
        ];
        let rhs = [q[0][0], q[0][1], q[1][1]];
        let det3 = |m: &[[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let det = det3(&m);
        let mut x = [0.0; 3];
        for (k, xk) in x.iter_mut().enumerate() {
            let mut mk = m;
            for i in 0..3 {
                mk[i][k] = rhs[i];
            }
            *xk = det3(&mk) / det;
        }
        [[x[0], x[1]], [x[1], x[2]]]
    }

    fn quad(c: &[f64; 2], p: &[[f64; 2]; 2]) -> f64 {
        c[0] * (p[0][0] * c[0] + p[0][1] * c[1]) + c[1] * (p[1][0] * c[0] + p[1][1] * c[1])
    }

    #[test]
    fn dryden_vertical_stationary_variance_is_sigma_squared() {
        // (σ, L, V, T): the Liu case (L_w = 533 m, V = 128 m/s, 5 ms), short and long T/τ.
        let cases = [
            (1.5, 533.0, 128.21, 0.005),
            (3.0, 300.0, 60.0, 0.02),
            (2.0, 50.0, 200.0, 0.1),
            (0.7, 10.0, 250.0, 1.0),
            (1.0, 1750.0, 225.0, 1.0),
            (1.0, 2000.0, 50.0, 0.001),
        ];
        for (sigma, length, v, dt) in cases {
            let f = DrydenVertical::new(sigma, length, v, dt).unwrap();
            let q = mul2(&f.gamma_chol, &transpose2(&f.gamma_chol));
            let p = discrete_lyapunov_direct(&f.phi, &q);
            let var = quad(&f.c, &p);
            assert!(rel_close(var, sigma * sigma, 1e-9), "σ²={} var={var}", sigma * sigma);
            let p_doubling = f.stationary_covariance();
            assert!(rel_close(quad(&f.c, &p_doubling), sigma * sigma, 1e-9));
        }
    }

    #[test]
    fn dryden_vertical_autocorrelation_matches_dryden_function() {
        // R(ξ) = σ² (1 − ξ/(2L)) e^{−ξ/L}, ξ = V k T: the sampled filter is exact at every lag.
        let (sigma, length, v, dt) = (2.0, 300.0, 100.0, 0.05);
        let f = DrydenVertical::new(sigma, length, v, dt).unwrap();
        let p = f.stationary_covariance();
        let mut phik_p = p;
        for k in 0..200 {
            let xi = v * dt * f64::from(k);
            let want = sigma * sigma * (1.0 - xi / (2.0 * length)) * (-xi / length).exp();
            // c Φᵏ P cᵀ
            let got = quad(&f.c, &phik_p);
            assert!(close(got, want, 1e-10 * sigma * sigma), "lag {k}: {got} vs {want}");
            phik_p = mul2(&f.phi, &phik_p);
        }
    }

    #[test]
    fn dryden_vertical_simulated_variance_is_near_sigma_squared() {
        let (sigma, length, v, dt) = (1.5, 100.0, 100.0, 0.1);
        let f = DrydenVertical::new(sigma, length, v, dt).unwrap();
        let mut x = f.stationary_state(eta(7, 0));
        let n = 200_000_u32;
        let mut sum2 = 0.0;
        for k in 1..=n {
            let w = f.step(&mut x, eta(7, u64::from(k)));
            sum2 += w * w;
        }
        // ~n T/(2τ) = 10⁴ effective samples → std error of the variance ≈ 1.4 %.
        let var = sum2 / f64::from(n);
        assert!(rel_close(var, sigma * sigma, 0.06), "var = {var}");
    }

    #[test]
    fn dryden_first_order_is_exact_ou_with_variance_sigma_squared() {
        for (sigma, length, v, dt) in [(1.0, 533.0, 128.0, 0.005), (2.5, 10.0, 250.0, 2.0)] {
            let f = DrydenFirstOrder::new(sigma, length, v, dt).unwrap();
            assert!(rel_close(f.a, (-v * dt / length).exp(), 1e-15));
            let var = f.gain * f.gain / (1.0 - f.a * f.a);
            assert!(rel_close(var, sigma * sigma, 1e-12), "var = {var}");
        }
        let f = DrydenFirstOrder::new(2.0, 200.0, 100.0, 0.1).unwrap();
        let mut u = 2.0 * eta(11, 0)[0];
        let (mut s2, mut s11) = (0.0, 0.0);
        let n = 100_000_u32;
        for k in 1..=n {
            let prev = u;
            f.step(&mut u, eta(11, u64::from(k))[0]);
            s2 += u * u;
            s11 += u * prev;
        }
        assert!(rel_close(s2 / f64::from(n), 4.0, 0.06));
        // lag-1 autocorrelation ≈ a = e^{−0.05}
        assert!(close(s11 / s2, f.a, 0.01));
    }

    #[test]
    fn dryden_rejects_bad_inputs_naming_them() {
        assert!(DrydenVertical::new(-1.0, 100.0, 100.0, 0.01).unwrap_err().contains("-1"));
        assert!(DrydenVertical::new(1.0, 0.0, 100.0, 0.01).unwrap_err().contains("L"));
        assert!(DrydenFirstOrder::new(1.0, 100.0, f64::NAN, 0.01).is_err());
        assert!(DrydenFirstOrder::new(1.0, 100.0, 100.0, 0.0).is_err());
        // σ = 0 is a valid calm filter
        let calm = DrydenVertical::new(0.0, 100.0, 100.0, 0.01).unwrap();
        let mut x = [0.0; 2];
        assert!(close(calm.step(&mut x, [1.0, -1.0]), 0.0, 0.0));
    }
}
