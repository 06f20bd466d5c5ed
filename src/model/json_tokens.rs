//! The non-standard number tokens `NaN`, `Infinity` and `-Infinity` in model-file JSON: what
//! Python's `json.dump` writes for `float('nan')` and `±float('inf')` unless given
//! `allow_nan=False`. serde_json rejects them with a bare "expected value"; this module
//! accepts them at the token level only, so that the model reader can reject them with the
//! matrix and index named.
//!
//! [`rewrite`] replaces each bare token outside strings by a JSON string sentinel, which
//! [`Num`] (the type of every number in a model file) decodes back to NaN or ±∞; the caller
//! then refuses every non-finite entry by name. [`Rewritten::error`] maps serde_json's
//! line/column back to the original text and names the token instead of the sentinel, so
//! syntax errors still point at the right place. Strings that contain "NaN" are untouched.

use serde::de::{self, Deserialize, Deserializer, Visitor};

/// A token, its value and the sentinel string that stands for it after [`rewrite`]. The
/// sentinels start with U+0001, which a model file has no reason to contain, so a user string
/// "NaN" stays a string (and is then refused as one).
const TOKENS: [(&str, f64, &str); 3] = [
    ("-Infinity", f64::NEG_INFINITY, "\u{1}-Infinity"),
    ("Infinity", f64::INFINITY, "\u{1}Infinity"),
    ("NaN", f64::NAN, "\u{1}NaN"),
];

/// One replaced token: where it starts in the rewritten line (byte offset from the line
/// start, as serde_json counts columns) and its lengths before and after.
#[derive(Debug, Clone, Copy)]
struct Replacement {
    line: usize,
    new_start: usize,
    new_len: usize,
    orig_len: usize,
}

/// Model-file text with the non-standard tokens replaced, and the map back to the original.
#[derive(Debug)]
pub(crate) struct Rewritten {
    /// Standard JSON (if the input was JSON apart from the tokens).
    pub text: String,
    replacements: Vec<Replacement>,
}

fn is_word_byte(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_' || b == b'.' || b == b'+' || b == b'-'
}

/// Replaces every bare `NaN`, `Infinity` and `-Infinity` token outside strings by its
/// sentinel. A token glued to other word characters (`NaNx`, `1NaN`) is left alone, so that
/// serde_json reports it as the syntax error it is.
pub(crate) fn rewrite(text: &str) -> Rewritten {
    let bytes = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut replacements = Vec::new();
    let (mut line, mut line_start_new) = (1usize, 0usize);
    let (mut in_string, mut escaped) = (false, false);
    // Start of the run of bytes not yet copied to `out`.
    let mut copied = 0usize;
    let mut i = 0usize;
    while i < bytes.len() {
        let b = bytes[i];
        if b == b'\n' {
            // serde_json counts every newline byte, inside strings or not; so does this.
            out.push_str(&text[copied..=i]);
            copied = i + 1;
            line += 1;
            line_start_new = out.len();
            i += 1;
            continue;
        }
        if in_string {
            if escaped {
                escaped = false;
            } else if b == b'\\' {
                escaped = true;
            } else if b == b'"' {
                in_string = false;
            }
            i += 1;
            continue;
        }
        if b == b'"' {
            in_string = true;
            i += 1;
            continue;
        }
        let boundary_before = i == 0 || !is_word_byte(bytes[i - 1]);
        let hit = TOKENS.iter().find(|(tok, _, _)| {
            bytes[i..].starts_with(tok.as_bytes())
                && bytes.get(i + tok.len()).is_none_or(|&n| !is_word_byte(n))
        });
        if let (true, Some((tok, _, sentinel))) = (boundary_before, hit) {
            out.push_str(&text[copied..i]);
            let quoted = serde_json::to_string(sentinel).unwrap_or_default();
            replacements.push(Replacement {
                line,
                new_start: out.len() - line_start_new,
                new_len: quoted.len(),
                orig_len: tok.len(),
            });
            out.push_str(&quoted);
            i += tok.len();
            copied = i;
            continue;
        }
        i += 1;
    }
    out.push_str(&text[copied..]);
    Rewritten { text: out, replacements }
}

impl Rewritten {
    /// The column in the original text of a serde_json column on `line` of the rewritten text.
    fn original_column(&self, line: usize, column: usize) -> usize {
        let mut shift = 0usize;
        for r in self.replacements.iter().filter(|r| r.line == line) {
            if column >= r.new_start + r.new_len {
                shift += r.new_len - r.orig_len;
            } else if column > r.new_start {
                // Inside the sentinel: point into the token it replaced.
                return r.new_start - shift + (column - r.new_start).min(r.orig_len);
            } else {
                break;
            }
        }
        column - shift
    }

    /// serde_json's message for an error in the rewritten text, with the position mapped
    /// back to the original text and sentinels shown as the tokens they replaced.
    pub(crate) fn error(&self, e: &serde_json::Error) -> String {
        let mut msg = e.to_string();
        if e.line() > 0 {
            let suffix = format!(" at line {} column {}", e.line(), e.column());
            if let Some(head) = msg.strip_suffix(&suffix) {
                let column = self.original_column(e.line(), e.column());
                msg = format!("{head} at line {} column {column}", e.line());
            }
        }
        for (tok, _, sentinel) in TOKENS {
            // serde's "invalid type: string \"\u{1}NaN\"" and "unknown field `\u{1}NaN`".
            msg = msg.replace(&format!("string {sentinel:?}"), tok).replace(sentinel, tok);
        }
        msg
    }
}

/// A number in a model file: any JSON number, or one of the tokens [`rewrite`] turned into
/// sentinels (decoded to NaN or ±∞, for the reader to refuse by name).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Num(pub f64);

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct NumVisitor;
        impl Visitor<'_> for NumVisitor {
            type Value = Num;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Num, E> {
                Ok(Num(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Num, E> {
                match TOKENS.iter().find(|(_, _, s)| *s == v) {
                    Some((_, value, _)) => Ok(Num(*value)),
                    None => Err(E::invalid_type(de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(NumVisitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<Num>, String> {
        let r = rewrite(text);
        serde_json::from_str(&r.text).map_err(|e| r.error(&e))
    }

    #[test]
    fn python_tokens_decode_to_non_finite_numbers() {
        // json.dumps([float('nan'), float('inf'), -float('inf'), 1.5]) == '[NaN, Infinity, -Infinity, 1.5]'
        let v = parse("[NaN, Infinity, -Infinity, 1.5]").expect("parse");
        assert!(v[0].0.is_nan());
        assert!(v[1].0.is_infinite() && v[1].0 > 0.0);
        assert!(v[2].0.is_infinite() && v[2].0 < 0.0);
        assert!((v[3].0 - 1.5).abs() < 1e-15);
    }

    #[test]
    fn strings_containing_the_tokens_are_untouched() {
        let text = r#"{"a": "NaN", "b": "x \" NaN Infinity", "c": NaN}"#;
        let r = rewrite(text);
        let v: serde_json::Value = serde_json::from_str(&r.text).expect("json");
        assert_eq!(v["a"], "NaN");
        assert_eq!(v["b"], "x \" NaN Infinity");
        assert_eq!(r.replacements.len(), 1);
        // A string "NaN" where a number belongs is a type error, not a NaN.
        let e = parse(r#"["NaN"]"#).expect_err("string");
        assert!(e.contains("invalid type: string \"NaN\", expected a number"), "{e}");
    }

    #[test]
    fn glued_tokens_stay_syntax_errors() {
        for text in ["[NaNx]", "[1NaN]", "[Infinityy]", "[nan]", "[-NaN]"] {
            assert!(parse(text).is_err(), "{text}");
        }
    }

    #[test]
    fn syntax_error_columns_refer_to_the_original_text() {
        // The `x` after the tokens is at column 29 of line 2 (1-based, as serde_json counts).
        let text = "[1,\n NaN, Infinity, -Infinity, x]";
        let e = parse(text).expect_err("syntax");
        let col = text.lines().nth(1).and_then(|l| l.find('x')).expect("x") + 1;
        assert!(e.ends_with(&format!("at line 2 column {col}")), "{e}");
        // Without tokens the message is serde_json's own.
        let plain = "[1,\n 2, 3, 4, x]";
        let want = serde_json::from_str::<Vec<f64>>(plain).expect_err("syntax").to_string();
        assert_eq!(parse(plain).expect_err("syntax"), want);
    }

    #[test]
    fn messages_show_tokens_not_sentinels() {
        let e = serde_json::from_str::<Vec<Vec<f64>>>(&rewrite("[NaN]").text).expect_err("type");
        let msg = rewrite("[NaN]").error(&e);
        assert!(msg.contains("invalid type: NaN") && !msg.contains('\u{1}'), "{msg}");
    }
}
