//! International Standard Atmosphere from −500 m to 20 km: temperature, pressure, density and
//! speed of sound at a geopotential altitude, and the airspeed conversions built on them (Mach
//! → TAS, dynamic pressure, EAS → TAS). It owns no gust or turbulence model (`model::gust`).
//!
//! Constants follow MODELS.md §1 (R = 287.053 J/(kg K), γ = 1.4, lapse 0.0065 K/m, exponent
//! 5.25588). The lower stratosphere (11–20 km) is isothermal at the tropopause temperature; its
//! exponential pressure decay uses g/R = 5.25588 · 0.0065 so that pressure *and its slope* are
//! continuous at 11 km (the exponent is g/(L R), rounded in the standard).

/// Specific gas constant of dry air, J/(kg K).
pub const GAS_CONSTANT_J_KG_K: f64 = 287.053;
/// Ratio of specific heats of air.
pub const HEAT_CAPACITY_RATIO: f64 = 1.4;
/// Sea-level standard temperature, K.
pub const SEA_LEVEL_TEMPERATURE_K: f64 = 288.15;
/// Sea-level standard pressure, Pa.
pub const SEA_LEVEL_PRESSURE_PA: f64 = 101_325.0;
/// Sea-level standard density, kg/m³ (p0 / (R T0) = 1.22500 kg/m³).
pub const SEA_LEVEL_DENSITY_KG_M3: f64 =
    SEA_LEVEL_PRESSURE_PA / (GAS_CONSTANT_J_KG_K * SEA_LEVEL_TEMPERATURE_K);
/// Tropospheric temperature lapse rate, K/m.
pub const LAPSE_RATE_K_M: f64 = 0.0065;
/// Tropopause altitude, m.
pub const TROPOPAUSE_M: f64 = 11_000.0;
/// Lowest altitude accepted by [`isa`], m.
pub const MIN_ALTITUDE_M: f64 = -500.0;
/// Highest altitude accepted by [`isa`] (top of the isothermal layer), m.
pub const MAX_ALTITUDE_M: f64 = 20_000.0;

/// Pressure exponent g/(L R) of the troposphere, as tabulated in the standard.
const PRESSURE_EXPONENT: f64 = 5.25588;

/// Air properties at one altitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Atmosphere {
    /// Static temperature, K.
    pub temperature_k: f64,
    /// Static pressure, Pa.
    pub pressure_pa: f64,
    /// Density, kg/m³.
    pub density_kg_m3: f64,
    /// Speed of sound, m/s.
    pub speed_of_sound_m_s: f64,
}

/// ISA air properties at `altitude_m` (geopotential, m).
///
/// Errors when the altitude is not finite or outside [−500, 20 000] m; above 20 km the
/// temperature rises again and this model does not cover it.
pub fn isa(altitude_m: f64) -> Result<Atmosphere, String> {
    if !altitude_m.is_finite() || !(MIN_ALTITUDE_M..=MAX_ALTITUDE_M).contains(&altitude_m) {
        return Err(format!(
            "altitude {altitude_m} m is outside the ISA range [{MIN_ALTITUDE_M}, \
             {MAX_ALTITUDE_M}] m"
        ));
    }
    let (temperature_k, pressure_pa) = if altitude_m <= TROPOPAUSE_M {
        let t = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * altitude_m;
        let p = SEA_LEVEL_PRESSURE_PA * (t / SEA_LEVEL_TEMPERATURE_K).powf(PRESSURE_EXPONENT);
        (t, p)
    } else {
        let t11 = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * TROPOPAUSE_M;
        let p11 = SEA_LEVEL_PRESSURE_PA * (t11 / SEA_LEVEL_TEMPERATURE_K).powf(PRESSURE_EXPONENT);
        // g/R expressed through the tabulated exponent keeps dp/dh continuous at 11 km.
        let g_over_r = PRESSURE_EXPONENT * LAPSE_RATE_K_M;
        let p = p11 * (-g_over_r * (altitude_m - TROPOPAUSE_M) / t11).exp();
        (t11, p)
    };
    Ok(Atmosphere {
        temperature_k,
        pressure_pa,
        density_kg_m3: pressure_pa / (GAS_CONSTANT_J_KG_K * temperature_k),
        speed_of_sound_m_s: (HEAT_CAPACITY_RATIO * GAS_CONSTANT_J_KG_K * temperature_k).sqrt(),
    })
}

fn check_speed(value: f64, what: &str) -> Result<(), String> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(format!("{what} {value} must be finite and non-negative"))
    }
}

/// True airspeed (m/s) for a Mach number at `altitude_m`.
///
/// Errors on a negative or non-finite Mach number and on an altitude outside [`isa`]'s range.
pub fn true_airspeed(mach: f64, altitude_m: f64) -> Result<f64, String> {
    check_speed(mach, "Mach number")?;
    Ok(mach * isa(altitude_m)?.speed_of_sound_m_s)
}

/// Dynamic pressure ½ ρ V² (Pa) for a Mach number at `altitude_m`.
///
/// Errors like [`true_airspeed`].
pub fn dynamic_pressure(mach: f64, altitude_m: f64) -> Result<f64, String> {
    check_speed(mach, "Mach number")?;
    let air = isa(altitude_m)?;
    let v = mach * air.speed_of_sound_m_s;
    Ok(0.5 * air.density_kg_m3 * v * v)
}

/// True airspeed (m/s) for an equivalent airspeed `eas` (m/s) at `altitude_m`:
/// V = V_E · √(ρ0/ρ).
///
/// Errors on a negative or non-finite EAS and on an altitude outside [`isa`]'s range. Gust
/// amplitudes may be signed, so callers converting a signed velocity should convert its
/// magnitude or multiply by [`tas_over_eas`].
pub fn eas_to_tas(eas: f64, altitude_m: f64) -> Result<f64, String> {
    check_speed(eas, "equivalent airspeed")?;
    Ok(eas * tas_over_eas(altitude_m)?)
}

/// The factor √(ρ0/ρ) that turns an equivalent airspeed (or any EAS velocity) into TAS.
///
/// Errors on an altitude outside [`isa`]'s range.
pub fn tas_over_eas(altitude_m: f64) -> Result<f64, String> {
    Ok((SEA_LEVEL_DENSITY_KG_M3 / isa(altitude_m)?.density_kg_m3).sqrt())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "a failed unwrap is a failed test")]
mod tests {
    use super::*;

    fn close(actual: f64, expected: f64, tol: f64) -> bool {
        (actual - expected).abs() <= tol
    }

    #[test]
    fn isa_sea_level_matches_standard() {
        let air = isa(0.0).unwrap();
        assert!(close(air.temperature_k, 288.15, 1e-12));
        assert!(close(air.pressure_pa, 101_325.0, 1e-9));
        assert!(close(air.density_kg_m3, 1.225, 5e-6));
        // a0 = sqrt(1.4 * 287.053 * 288.15) = 340.294 m/s
        assert!(close(air.speed_of_sound_m_s, 340.294, 5e-4));
    }

    #[test]
    fn isa_5km_matches_models_check_values() {
        let air = isa(5000.0).unwrap();
        assert!(close(air.temperature_k, 255.65, 1e-9));
        assert!(close(air.density_kg_m3, 0.73612, 5e-6));
        assert!(close(air.speed_of_sound_m_s, 320.53, 5e-3));
        // Independent: p(5 km) = 54 020 Pa (ISA table 54 019.9 Pa).
        assert!(close(air.pressure_pa, 54_020.0, 2.0));
    }

    #[test]
    fn mach_04_at_5km_gives_models_airspeed_and_dynamic_pressure() {
        assert!(close(true_airspeed(0.4, 5000.0).unwrap(), 128.21, 5e-3));
        let q = dynamic_pressure(0.4, 5000.0).unwrap();
        assert!(close(q, 6050.0, 1.0), "q = {q}");
        // Same number by q = γ/2 p M², an independent route through the pressure.
        let p = isa(5000.0).unwrap().pressure_pa;
        assert!(close(q, 0.7 * p * 0.16, 1e-6 * q));
    }

    #[test]
    fn isa_is_continuous_at_tropopause() {
        let below = isa(TROPOPAUSE_M - 1e-6).unwrap();
        let at = isa(TROPOPAUSE_M).unwrap();
        let above = isa(TROPOPAUSE_M + 1e-6).unwrap();
        for (a, b) in [(below, at), (at, above)] {
            assert!(close(a.temperature_k, b.temperature_k, 1e-8));
            assert!(close(a.pressure_pa, b.pressure_pa, 1e-5));
            assert!(close(a.density_kg_m3, b.density_kg_m3, 1e-10));
        }
        // T(11 km) = 216.65 K, p = 22 632 Pa (standard tables)
        assert!(close(at.temperature_k, 216.65, 1e-9));
        assert!(close(at.pressure_pa, 22_632.0, 2.0));
        // The slope dp/dh matches on both sides too (one-sided differences over 1 m).
        let slope_below = at.pressure_pa - isa(TROPOPAUSE_M - 1.0).unwrap().pressure_pa;
        let slope_above = isa(TROPOPAUSE_M + 1.0).unwrap().pressure_pa - at.pressure_pa;
        assert!(close(slope_below, slope_above, 1e-3 * slope_below.abs()));
    }

    #[test]
    fn isa_stratosphere_matches_table_at_20km() {
        // ISA 20 km: p = 5474.9 Pa, ρ = 0.08803 kg/m³
        let air = isa(20_000.0).unwrap();
        assert!(close(air.pressure_pa, 5474.9, 1.0), "p = {}", air.pressure_pa);
        assert!(close(air.density_kg_m3, 0.08803, 2e-5));
    }

    #[test]
    fn isa_rejects_out_of_range_altitude_naming_it() {
        let err = isa(20_001.0).unwrap_err();
        assert!(err.contains("20001"), "{err}");
        assert!(isa(-501.0).unwrap_err().contains("-501"));
        assert!(isa(f64::NAN).is_err());
        assert!(isa(-500.0).is_ok());
    }

    #[test]
    fn eas_to_tas_at_sea_level_is_identity_and_grows_with_altitude() {
        assert!(close(eas_to_tas(100.0, 0.0).unwrap(), 100.0, 1e-12));
        // sqrt(1.225 / 0.73612) = 1.29001
        assert!(close(eas_to_tas(100.0, 5000.0).unwrap(), 129.001, 5e-3));
        assert!(eas_to_tas(-1.0, 0.0).is_err());
        assert!(true_airspeed(f64::INFINITY, 0.0).is_err());
    }
}
