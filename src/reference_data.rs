//! Test-only readers for the committed reference files in `tests/data/`.
//!
//! The generators write every float as its Python `repr` string because serde_json's default
//! float parser is only best-effort (it can be an ulp off, and reads 0.9999999999999999 as 1.0)
//! while `str::parse::<f64>` is correctly rounded and also reads "nan", "inf" and "-inf",
//! which JSON cannot express. Integers are plain JSON integers, which serde_json reads exactly.

use serde_json::Value;

/// A float stored as a repr string (or, leniently, as a JSON number).
pub(crate) fn num(v: &Value) -> f64 {
    match v {
        Value::String(s) => s.parse().unwrap_or_else(|_| panic!("not a float: {s:?}")),
        other => other.as_f64().unwrap_or_else(|| panic!("not a number: {other}")),
    }
}

/// An array of floats.
pub(crate) fn nums(v: &Value) -> Vec<f64> {
    v.as_array().unwrap_or_else(|| panic!("not an array: {v}")).iter().map(num).collect()
}

/// A JSON integer that fits in u64.
pub(crate) fn int(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a u64: {v}"))
}

/// An array of u64 integers.
pub(crate) fn ints(v: &Value) -> Vec<u64> {
    v.as_array().unwrap_or_else(|| panic!("not an array: {v}")).iter().map(int).collect()
}

/// Parses a committed reference file.
pub(crate) fn parse(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("reference JSON does not parse: {e}"))
}
