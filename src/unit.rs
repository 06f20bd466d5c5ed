//! Units as strings: the vocabulary (SI, angles in radians — what squall computes in), the
//! conversion of a value a study states in another unit of the same dimension (`deg` → `rad`),
//! and how a unit is written beside a value or a name. Which signal has which unit is the
//! model's business ([`crate::model::Units`]); which unit a metric has is the metric's
//! ([`crate::sim::MetricSpec::unit`]).
//!
//! A unit is a plain string: `"m"`, `"m/s"`, `"rad"`, `"rad/s"`, `"N"`, `"N m"` (a space
//! multiplies, as in the SI brochure), `"1"` for a dimensionless quantity (fractions, ratios),
//! `"%"` for a percentage, and `""` when unknown (a model file that gives none). Strings are
//! compared exactly; only the ones in [`CONVERTIBLE`] and [`SI`] take part in conversions.

use std::f64::consts::PI;

/// Units squall computes in that a stated value may be converted to (factor 1 to themselves).
pub const SI: &[&str] =
    &["1", "m", "m/s", "m/s²", "rad", "rad/s", "rad/s²", "s", "N", "N m", "kg", "Pa"];

/// Units a study may state a threshold in: (unit, the SI unit of [`SI`] it converts to,
/// factor) with value_in_si = value · factor.
pub const CONVERTIBLE: &[(&str, &str, f64)] = &[
    ("deg", "rad", PI / 180.0),
    ("deg/s", "rad/s", PI / 180.0),
    ("deg/s²", "rad/s²", PI / 180.0),
    ("rpm", "rad/s", 2.0 * PI / 60.0),
    ("ft", "m", 0.3048),
    ("ft/s", "m/s", 0.3048),
    // The international knot: 1852 m per hour.
    ("kt", "m/s", 1852.0 / 3600.0),
    ("km/h", "m/s", 1.0 / 3.6),
    ("ms", "s", 1e-3),
    ("min", "s", 60.0),
    ("kN", "N", 1e3),
    ("kN m", "N m", 1e3),
    ("%", "1", 1e-2),
];

/// The SI unit `unit` is a multiple of, and the factor; None for a unit outside the tables.
fn si(unit: &str) -> Option<(&'static str, f64)> {
    if let Some(&s) = SI.iter().find(|&&s| s == unit) {
        return Some((s, 1.0));
    }
    CONVERTIBLE.iter().find(|(u, _, _)| *u == unit).map(|&(_, s, f)| (s, f))
}

/// Converts `value` stated in `from` to the unit `to` of the quantity it is compared with.
///
/// Equal strings need no conversion (whatever they are); otherwise both must be in the tables
/// and of the same dimension. The message says what is wrong and lists the known units, for
/// the caller to prefix with the key and line.
pub fn convert(value: f64, from: &str, to: &str) -> Result<f64, String> {
    if from == to {
        return Ok(value);
    }
    let known = || {
        let mut all: Vec<&str> = CONVERTIBLE.iter().map(|c| c.0).collect();
        all.extend(SI);
        all.iter().map(|u| format!("`{u}`")).collect::<Vec<_>>().join(", ")
    };
    let Some((from_si, from_factor)) = si(from) else {
        return Err(format!("unknown unit `{from}`; known units: {}", known()));
    };
    if to.is_empty() {
        return Err(format!(
            "`{from}` cannot be converted: the quantity has no known unit (the model gives \
             none; drop `unit` and state the value in the quantity's own unit)"
        ));
    }
    match si(to) {
        Some((to_si, to_factor)) if to_si == from_si => Ok(value * from_factor / to_factor),
        _ => Err(format!(
            "`{from}` ({from_si}) cannot be converted to `{to}`, the unit of the quantity"
        )),
    }
}

/// A unit written after a value: `" rad"`, `" %"`; nothing for `"1"` (a fraction or a ratio
/// reads as a bare number) and for an unknown unit.
pub fn suffix(unit: &str) -> String {
    if unit.is_empty() || unit == "1" { String::new() } else { format!(" {unit}") }
}

/// A name with its unit for table headers and axis labels: `alpha [rad]`, `time [s]`,
/// `saturation_fraction:de [1]`; the bare name when the unit is unknown.
pub fn label(name: &str, unit: &str) -> String {
    if unit.is_empty() { name.to_string() } else { format!("{name} [{unit}]") }
}

/// A value in radians (or rad/s, rad/s²) in degrees, with the degree unit to write after it
/// (`"°"`, `"°/s"`, `"°/s²"`); None for other units. Engineers read angles in degrees.
pub fn degrees(value: f64, unit: &str) -> Option<(f64, &'static str)> {
    let d = value.to_degrees();
    match unit {
        "rad" => Some((d, "°")),
        "rad/s" => Some((d, "°/s")),
        "rad/s²" => Some((d, "°/s²")),
        _ => None,
    }
}

/// A value as a study stated it: `14°`, `2 ft`, `5 %`.
pub fn stated(value: f64, unit: &str) -> String {
    match unit {
        "deg" => format!("{value}°"),
        "deg/s" => format!("{value}°/s"),
        "deg/s²" => format!("{value}°/s²"),
        _ => format!("{value}{}", suffix(unit)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn degrees_convert_to_radians_exactly() {
        // 14° = 14 π / 180 rad = 0.244346095… rad (the citation study's stall angle).
        let v = convert(14.0, "deg", "rad").expect("deg → rad");
        assert!((v - 14.0 * PI / 180.0).abs() < 1e-16);
        assert!((v - 0.244_346_095_279_206).abs() < 1e-15);
        let r = convert(90.0, "deg/s", "rad/s").expect("deg/s → rad/s");
        assert!((r - PI / 2.0).abs() < 1e-15);
        // Between two non-SI units of one dimension: 1 kt = 1852/3600 m/s = 1.68781 ft/s.
        let f = convert(1.0, "kt", "ft/s").expect("kt → ft/s");
        assert!((f - 1852.0 / 3600.0 / 0.3048).abs() < 1e-14);
        // A percentage of a fraction: 5 % = 0.05.
        assert!((convert(5.0, "%", "1").expect("% → 1") - 0.05).abs() < 1e-16);
    }

    #[test]
    fn equal_units_pass_through_even_when_unknown() {
        assert!((convert(3.0, "rad", "rad").expect("same") - 3.0).abs() < 1e-16);
        assert!((convert(3.0, "furlong", "furlong").expect("same") - 3.0).abs() < 1e-16);
    }

    #[test]
    fn other_dimensions_unknown_units_and_unitless_targets_are_refused() {
        let e = convert(14.0, "deg", "m").expect_err("deg is not a length");
        assert!(e.contains("`deg`") && e.contains("`m`"), "{e}");
        let e = convert(14.0, "degs", "rad").expect_err("unknown unit");
        assert!(e.contains("unknown unit `degs`") && e.contains("`deg`"), "{e}");
        let e = convert(14.0, "deg", "").expect_err("no unit to convert to");
        assert!(e.contains("no known unit"), "{e}");
        assert!(convert(14.0, "deg", "1").is_err(), "an angle is not a ratio");
    }

    #[test]
    fn labels_and_suffixes_leave_out_unknown_and_dimensionless_units() {
        assert_eq!(label("alpha", "rad"), "alpha [rad]");
        assert_eq!(label("y", ""), "y");
        assert_eq!(suffix("1"), "");
        assert_eq!(suffix("N m"), " N m");
        assert_eq!(stated(14.0, "deg"), "14°");
        assert_eq!(stated(2.5, "ft"), "2.5 ft");
        let (d, u) = degrees(PI / 4.0, "rad").expect("rad");
        assert!((d - 45.0).abs() < 1e-12);
        assert_eq!(u, "°");
        assert!(degrees(1.0, "m").is_none());
    }
}
