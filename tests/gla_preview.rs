//! Gust preview and delay compensation (Liu et al. §3.2(3), MODELS.md §6) on the flexible
//! transport of `gla_nominal`: a law compensating one period of delay on a loop with that
//! delay is, on an exact internal model without noise, the undelayed law itself (its estimate
//! is exact, its prediction of the next state and gust is exact, so the move it commits one
//! period ahead is the one the undelayed law takes then) — which checks the preview's
//! indexing, the committed moves and the estimator's delayed input together; the
//! unconstrained and the constrained (Clarabel) law agree whenever no constraint is active;
//! the seed's MPC_LQG > MPC_IH holds where the limits are reached, not at gla_nominal's
//! saturation-free weight (studies/gla_weights.toml); and bad keys name themselves.

use std::sync::Arc;

use squall::run::{self, Quiet, Results, RunOptions};
use squall::study;

const NOMINAL: &str = include_str!("../studies/gla_nominal.toml");

/// `gla_nominal` with the gusts H = 29 and 30 m (30 m is the worst for root bending) and
/// only the `controllers` given.
fn study_text(controllers: &str) -> String {
    let head = &NOMINAL[..NOMINAL.find("[[controller]]").expect("controllers")];
    let head =
        head.replace("lo = 9.0\nhi = 107.0\npoints = 15", "lo = 29.0\nhi = 30.0\npoints = 2");
    assert!(head.contains("lo = 29.0"), "the gust grid of gla_nominal moved");
    format!(
        "{head}{controllers}\n[metrics]\nlist = [\"peak:M_bend\", \"rms:M_bend\", \"peak:A_cg\", \
         \"peak:R_pitch\", \"peak:cmd:ail_cmd\", \"peak:cmd:elev_cmd\"]\n"
    )
}

/// The seed's MPC_LQG (N = 10) with `extra` lines.
fn mpc_lqg(name: &str, extra: &str) -> String {
    mpc(name, ("lqr", "lqr"), 100.0, extra)
}

/// An MPC of gla_nominal (N = 10) with the terminal cost and tail `(terminal, after)`, the
/// control weight `r` per rad² on both surfaces, and `extra` lines.
fn mpc(name: &str, (terminal, after): (&str, &str), r: f64, extra: &str) -> String {
    format!(
        "[[controller]]\nname = \"{name}\"\nkind = \"mpc\"\nprediction_horizon = 10\n\
         terminal = \"{terminal}\"\nafter_control_horizon = \"{after}\"\n\
         q_outputs = {{ M_bend = 1.0, A_cg = 1.0, R_pitch = 1.0 }}\n\
         output_scales = {{ M_bend = 2.202e5, A_cg = 19.33, R_pitch = 0.2857 }}\n\
         r = [{r:?}, {r:?}]\nmeasured = [\"A_tip\", \"A_cg\", \"R_pitch\"]\n{extra}\n"
    )
}

fn run_text(text: &str) -> Result<Results, squall::Error> {
    let s = Arc::new(study::parse("gla.toml", text, &study::no_files)?);
    run::run(s, &RunOptions::default(), &Quiet)
}

fn error_of(text: &str) -> String {
    match run_text(text) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

/// The largest relative difference of every metric of controllers `a` and `b`.
fn largest_difference(r: &Results, a: usize, b: usize) -> f64 {
    let (ra, rb) = (&r.outcomes.runs[a], &r.outcomes.runs[b]);
    let mut worst = 0.0f64;
    for (sa, sb) in ra.iter().zip(rb) {
        for (x, y) in sa.metrics.iter().zip(&sb.metrics) {
            worst = worst.max((x - y).abs() / y.abs().max(1e-300));
        }
    }
    worst
}

#[test]
fn one_period_of_compensation_on_one_period_of_delay_is_the_undelayed_law() {
    let text = study_text(
        &[
            mpc_lqg("undelayed", "constrained = false\npreview = true"),
            mpc_lqg(
                "compensated",
                "constrained = false\npreview = true\ndelay_steps = 1\ndelay_compensation = 1",
            ),
            mpc_lqg("uncompensated", "constrained = false\npreview = true\ndelay_steps = 1"),
        ]
        .concat(),
    );
    let r = run_text(&text).expect("run");
    let statuses = |c: usize| r.outcomes.runs[c].iter().map(|s| s.status).collect::<Vec<_>>();
    assert_eq!(statuses(0), statuses(1));
    let same = largest_difference(&r, 0, 1);
    assert!(same < 1e-9, "compensated vs undelayed: {same:e}");
    // … and the compensation is what makes them equal.
    let other = largest_difference(&r, 0, 2);
    assert!(other > 1e-4, "uncompensated vs undelayed: {other:e}");
    // The per-period growth factor of the compensated loop is the undelayed loop's: the
    // delay line and the committed move add only zero eigenvalues on an exact model.
    let rho = |c: usize| r.outcomes.runs[c][0].spectral_radius;
    assert!((rho(0) - rho(1)).abs() < 1e-9, "ρ {} vs {}", rho(0), rho(1));
}

#[test]
fn compensating_three_periods_changes_the_moves_not_the_stability_of_the_exact_model() {
    // du = 3 on 3 steps of delay: solved every third period, three moves applied; the
    // monodromy over the three periods, to the power 1/3, is again the undelayed loop's.
    let text = study_text(
        &[
            mpc_lqg("undelayed", "constrained = false\npreview = true"),
            mpc_lqg(
                "du3",
                "constrained = false\npreview = true\ndelay_steps = 3\ndelay_compensation = 3",
            ),
        ]
        .concat(),
    );
    let r = run_text(&text).expect("run");
    let rho = |c: usize| r.outcomes.runs[c][0].spectral_radius;
    assert!((rho(0) - rho(1)).abs() < 1e-9, "ρ {} vs {}", rho(0), rho(1));
    assert!(largest_difference(&r, 0, 1) > 1e-3);
}

#[test]
fn constrained_and_unconstrained_compensating_laws_agree_while_no_constraint_binds() {
    let law = "preview = true\ndelay_steps = 2\ndelay_compensation = 2";
    let text = study_text(
        &[
            mpc_lqg("affine", &format!("constrained = false\n{law}")),
            mpc_lqg("qp", &format!("constrained = true\n{law}")),
        ]
        .concat(),
    );
    let r = run_text(&text).expect("run");
    for s in &r.outcomes.runs[1] {
        let q = &s.qp;
        assert_eq!(q.unconstrained, q.steps(), "a constraint was active: {q:?}");
        // Solved every second period: half the 1200 periods.
        assert_eq!(q.steps(), 600);
    }
    let d = largest_difference(&r, 0, 1);
    assert!(d < 1e-9, "{d:e}");
}

#[test]
fn the_seeds_mpc_lqg_over_mpc_ih_holds_where_the_limits_are_reached() {
    // gla_weights.toml, measured at the worst gust (30 m): at r = 100 (gla_nominal, no limit
    // reached) MPC_IH reduces the peak root bending moment by 17.9%, MPC_LQG by 15.8%; as
    // constrained QPs at r = 1 (the limits reached, as the seed's MPCs reach them) MPC_LQG
    // 39.7%, MPC_IH 38.7%.
    let (ih, lqg) = (("lyapunov", "zero"), ("lqr", "lqr"));
    let (affine, qp) =
        ("preview = true\nconstrained = false", "preview = true\nconstrained = true");
    let text = study_text(
        &[
            mpc("ih_100", ih, 100.0, affine),
            mpc("lqg_100", lqg, 100.0, affine),
            mpc("ih_1", ih, 1.0, qp),
            mpc("lqg_1", lqg, 1.0, qp),
        ]
        .concat(),
    );
    let r = run_text(&text).expect("run");
    // Sample 1 is H = 30 m; metrics as study_text lists them.
    let at = |c: usize, m: usize| r.outcomes.runs[c][1].metrics[m];
    let (bend, ail, elev) = (0, 4, 5);
    let limit = 8f64.to_radians();
    let reaches = |c: usize| at(c, ail).max(at(c, elev)) > limit * (1.0 - 1e-6);
    assert!(!reaches(0) && !reaches(1), "r = 100 reaches a limit");
    assert!(reaches(2) && reaches(3), "r = 1 does not reach a limit");
    for c in [2, 3] {
        let q = &r.outcomes.runs[c][1].qp;
        assert!(q.unconstrained < q.steps() && q.failures == 0, "{q:?}");
    }
    assert!(
        at(0, bend) < at(1, bend),
        "r = 100: MPC_IH {} vs MPC_LQG {}",
        at(0, bend),
        at(1, bend)
    );
    assert!(
        at(3, bend) < at(2, bend),
        "r = 1, QP: MPC_LQG {} vs MPC_IH {}",
        at(3, bend),
        at(2, bend)
    );
    // Reaching the limits is what buys the larger reduction.
    assert!(at(2, bend) < at(0, bend), "{} vs {}", at(2, bend), at(0, bend));
}

#[test]
fn bad_preview_and_delay_keys_name_themselves() {
    let e = error_of(&study_text(&mpc_lqg("m", "preview = \"sometimes\"")));
    assert!(e.contains("`controller[0].preview`") && e.contains("unknown `sometimes`"), "{e}");
    let e = error_of(&study_text(&mpc_lqg("m", "delay_compensation = 11")));
    assert!(
        e.contains("`controller[0].delay_compensation`")
            && e.contains("between 0 and the control horizon 10"),
        "{e}"
    );
    let lqg = "[[controller]]\nname = \"l\"\nkind = \"lqg\"\nr = [1.0, 1.0]\nq_outputs = { M_bend = 1.0 }\nmeasured = [\"A_cg\"]\n";
    let e = error_of(&study_text(&format!("{lqg}preview = true\n")));
    assert!(e.contains("`preview` is not used by kind `lqg`"), "{e}");
    let e = error_of(&study_text(
        "[[controller]]\nname = \"o\"\nkind = \"open_loop\"\ndelay_steps = 2\n",
    ));
    assert!(e.contains("an open loop has no controller delay"), "{e}");
}

#[test]
fn design_json_says_what_each_law_previews_and_compensates() {
    let text = study_text(
        &[
            mpc_lqg("plain", "constrained = false"),
            mpc_lqg(
                "du3",
                "constrained = false\npreview = \"hold\"\ndelay_steps = 3\ndelay_compensation = 3",
            ),
        ]
        .concat(),
    );
    let r = run_text(&text).expect("run");
    let d = squall::report::json::design(&r);
    let c = |name: &str| {
        d["controllers"]
            .as_array()
            .expect("controllers")
            .iter()
            .find(|c| c["name"] == name)
            .expect("controller")
            .clone()
    };
    let (plain, du3) = (c("plain"), c("du3"));
    assert!(plain["preview"].is_null());
    assert_eq!(
        (plain["delay_compensation"].as_u64(), plain["loop_delay_steps"].as_u64()),
        (Some(0), Some(0))
    );
    // du + N_p − 1 = 12 periods of preview, held beyond the lead; six rows of moves.
    assert_eq!(du3["preview"]["periods"].as_u64(), Some(12));
    assert_eq!(du3["preview"]["beyond_lead"], "hold");
    assert_eq!(
        (du3["delay_compensation"].as_u64(), du3["loop_delay_steps"].as_u64()),
        (Some(3), Some(3))
    );
    assert_eq!(du3["gain"].as_array().map(Vec::len), Some(6));
    assert!(du3["eigenvalues_note"].as_str().is_some_and(|n| n.contains("du = 3")));
}
