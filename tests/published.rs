//! Controllers designed at another flight point (`internal = { … }` per controller) and the
//! seed's published values beside squall's (`[[published]]`): the per-controller internal
//! model is the same design as a study-wide `[plant.internal]`, a published row reads the
//! run it names, and wrong keys are errors naming key and line.

use std::sync::Arc;

use squall::run::{self, Quiet, RunOptions};
use squall::study::{self, Study};

const MINIMAL: &str = include_str!("../studies/minimal.toml");

fn parse(text: &str) -> Result<Study, squall::Error> {
    study::parse("published.toml", text, &study::no_files)
}

/// minimal.toml with the MPC dropped (faster) and `extra` appended.
fn lqr_only(extra: &str) -> String {
    let cut = MINIMAL.find("[[controller]]\nname = \"mpc\"").expect("mpc");
    let metrics = MINIMAL.find("[metrics]").expect("metrics");
    let end = MINIMAL.find("[[criterion]]").expect("criterion");
    format!("{}{}\n{extra}\n", &MINIMAL[..cut], &MINIMAL[metrics..end])
}

const LQR_AT: &str = "[[controller]]\nname = \"lqr_at\"\nkind = \"lqr\"\ntime = \"discrete\"\n\
                      q = [1.0, 50.0, 10.0, 1.0, 1.0]\nr = [10000.0]\ninternal = { Mde = -30.0 }\n";

#[test]
fn a_controllers_internal_model_is_the_design_a_study_wide_internal_model_gives() {
    let own = parse(&lqr_only(LQR_AT)).expect("study");
    let designs = run::design_nominal(&own).expect("designs");
    let gain = |name: &str, s: &Study, d: &[Arc<squall::control::Controller>]| {
        let i = s.controllers.iter().position(|c| c.name == name).expect("controller");
        d[i].state_gain.clone().expect("an LQR gain")
    };
    // The same law with [plant.internal] Mde = −30 for the whole study.
    let text = lqr_only("")
        .replace("model = \"citation\"\n", "model = \"citation\"\n[plant.internal]\nMde = -30.0\n");
    let wide = parse(&text).expect("study");
    let wide_designs = run::design_nominal(&wide).expect("designs");
    let at = gain("lqr_at", &own, &designs);
    let want = gain("lqr", &wide, &wide_designs);
    assert_eq!(at.as_slice(), want.as_slice(), "per-controller Mde = −30 vs study-wide");
    // And it is not the nominal design (the override did something).
    let nominal = gain("lqr", &own, &designs);
    let diff = (&at - &nominal).abs().max();
    assert!(diff > 1e-6 * nominal.abs().max(), "the M_δe = −30 design equals the nominal one");
}

#[test]
fn a_published_row_reads_the_nominal_run_or_the_sample_at_its_parameters() {
    // A three-point grid over the M_δe factor: 0.8, 1.0, 1.2; 1.0 is the nominal plant.
    let rows = "[[published]]\ntable = \"T\"\ncontroller = \"lqr\"\nvalues = { \"peak:alpha\" = 1.0, \"rms:h\" = 2.0 }\n\
                [[published]]\ntable = \"T\"\ncontroller = \"lqr\"\nparameters = { Mde = 1.0 }\nvalues = { \"peak:alpha\" = 1.0, \"rms:h\" = 2.0 }\n\
                [[published]]\ntable = \"T\"\ncontroller = \"lqr\"\nparameters = { Mde = 0.8 }\nvalues = { \"peak:alpha\" = 1.0, \"rms:h\" = 2.0 }\n\
                [[published]]\ntable = \"T\"\ncontroller = \"lqr\"\nparameters = { Mde = 0.9 }\nvalues = { \"peak:alpha\" = 1.0 }\n";
    let text = lqr_only(rows).replace(
        "distribution = \"uniform\"\nrelative = true\nlo = 0.8\nhi = 1.2",
        "distribution = \"grid\"\nrelative = true\nlo = 0.8\nhi = 1.2\npoints = 3",
    );
    let s = parse(&text).expect("study");
    let r = run::run(Arc::new(s), &RunOptions::default(), &Quiet).expect("run");
    let p = &r.study.published;
    let nominal = r.published_ours(&p[0]);
    let at_one = r.published_ours(&p[1]);
    let at_low = r.published_ours(&p[2]);
    assert!(nominal.iter().all(|v| v.is_finite() && *v > 0.0), "{nominal:?}");
    // The grid sample on the nominal plant is the nominal run (same plant, same law).
    for (a, b) in nominal.iter().zip(&at_one) {
        assert!((a - b).abs() <= 1e-12 * a.abs(), "nominal {a} vs sample at Mde = 1: {b}");
    }
    // A weaker elevator is another run.
    assert!((nominal[0] - at_low[0]).abs() > 1e-6 * nominal[0], "{nominal:?} vs {at_low:?}");
    // No sample at 0.9: nothing to compare, said as NaN (not a neighbour's value).
    assert!(r.published_ours(&p[3])[0].is_nan());
    // The report shows "squall (seed)".
    let md = squall::report::markdown::report(&r);
    assert!(md.contains("## Beside the seed's tables"), "{md}");
    assert!(md.contains(&format!("{} (1) |", squall::report::markdown::fmt(nominal[0]))), "{md}");
}

#[test]
fn wrong_published_and_internal_keys_name_key_and_line() {
    let cases = [
        (
            "[[published]]\ntable = \"T\"\ncontroller = \"nope\"\nvalues = { \"rms:h\" = 1.0 }\n",
            "`published[0].controller`",
            "no controller named `nope`",
        ),
        (
            "[[published]]\ntable = \"T\"\ncontroller = \"lqr\"\nvalues = { \"rms:q\" = 1.0 }\n",
            "`published[0].values.rms:q`",
            "not in [metrics] list",
        ),
        (
            "[[published]]\ntable = \"T\"\ncontroller = \"lqr\"\nparameters = { Mq = 1.0 }\nvalues = { \"rms:h\" = 1.0 }\n",
            "`published[0].parameters.Mq`",
            "not an uncertain parameter",
        ),
        (
            &LQR_AT.replace("Mde = -30.0", "mach = 0.5"),
            "`controller[1].internal.mach`",
            "has no parameter `mach`",
        ),
    ];
    for (extra, key, why) in cases {
        let text = lqr_only(extra);
        let Err(e) = parse(&text) else { panic!("must be refused: {extra}") };
        let msg = e.to_string();
        assert!(msg.contains(key) && msg.contains(why), "{msg}");
        // The line is the one the key is on (or its table's).
        let line: usize = msg.split(':').nth(1).and_then(|l| l.trim().parse().ok()).expect("line");
        let lines: Vec<&str> = text.lines().collect();
        let last = key.trim_matches('`').rsplit('.').next().expect("key");
        let last = last.split('[').next().expect("key");
        assert!(
            lines[line - 1].contains(last) || lines[line - 1].starts_with('['),
            "{msg}: line {line} is `{}`",
            lines[line - 1]
        );
    }
}
