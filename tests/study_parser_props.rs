//! Property test: no edit of a study file makes the parser or validator panic — every
//! outcome is `Ok` or an `Err` that names the file.

use proptest::prelude::*;

const MINIMAL: &str = include_str!("../studies/minimal.toml");
const HEXA: &str = include_str!("../studies/hexacopter_rotor_limits.toml");

const VALUES: &[&str] = &[
    "0",
    "-1",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-0.0",
    "\"\"",
    "\"x\"",
    "[]",
    "[1, 2]",
    "{}",
    "true",
    "[[1]]",
    "18446744073709551615",
    "-9223372036854775808",
    "0.5",
    "{ h = 1 }",
];

fn mutate(src: &str, line: usize, kind: u8, value: usize) -> String {
    let mut lines: Vec<String> = src.lines().map(str::to_string).collect();
    let i = line % lines.len();
    match kind % 4 {
        0 => {
            if let Some((k, _)) = lines[i].split_once('=') {
                lines[i] = format!("{k}= {}", VALUES[value % VALUES.len()]);
            }
        }
        1 => {
            lines.remove(i);
        }
        2 => {
            let l = lines[i].clone();
            lines.insert(i, l);
        }
        _ => {
            let l = lines[i].chars().rev().collect();
            lines[i] = l;
        }
    }
    lines.join("\n")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, .. ProptestConfig::default() })]

    #[test]
    fn study_parser_never_panics(
        which in 0u8..2,
        edits in proptest::collection::vec((0usize..200, 0u8..4, 0usize..64), 1..4),
    ) {
        let mut text = if which == 0 { MINIMAL.to_string() } else { HEXA.to_string() };
        for (line, kind, value) in edits {
            text = mutate(&text, line, kind, value);
        }
        match squall::study::parse("fuzz.toml", &text, &squall::study::no_files) {
            Ok(study) => {
                let size = squall::run::plan_size(&study, &Default::default());
                prop_assert!(size.samples >= 1);
                if let Err(e) = squall::run::design_nominal(&study) {
                    prop_assert!(!e.to_string().is_empty());
                }
            }
            Err(e) => prop_assert!(e.to_string().contains("fuzz.toml"), "{e}"),
        }
    }
}
