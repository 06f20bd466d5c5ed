//! Stability envelopes: the bisection boundary agrees with the grid, every cell's ρ is the
//! spectral radius a Monte Carlo sample at those parameters reports, and a wrong `[envelope]`
//! is an error naming the key.

mod common;

use squall::run::{self, Quiet, RunOptions};
use squall::study::{self, Study};

/// citation_altitude with only `mpc_fast` (unconstrained: its ρ > 1 on a third of the plants)
/// and the envelope text appended.
fn citation_with(envelope: &str) -> Result<Study, squall::Error> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/studies/citation_altitude.toml");
    let text = std::fs::read_to_string(path).expect("study");
    let cut = text.find("[[claim]]").expect("claims");
    let text = format!("{}\n{envelope}\n", &text[..cut]);
    study::parse("citation_env.toml", &text, &study::no_files)
}

#[test]
fn bisection_boundary_lies_in_the_grid_cell_where_rho_crosses_one() {
    let s = citation_with(
        "[envelope]\naxes = [\"Mde\"]\nlo = [-30.0]\nhi = [-15.0]\npoints = [31]\n\
         [envelope.boundary]\nparameter = \"Mde\"\nlo = -30.0\nhi = -15.0\ntolerance = 0.001\n",
    )
    .expect("study");
    let designs = run::design_nominal(&s).expect("designs");
    let names: Vec<String> = s.controllers.iter().map(|c| c.name.clone()).collect();
    let e = run::envelope::envelope(&s, &names, &designs[..names.len()])
        .expect("envelope")
        .expect("asked for");
    let fast = names.iter().position(|n| n == "mpc_fast").expect("mpc_fast");
    let grid = &e.axes[0].1;
    let rho = &e.rho[fast];
    // The grid has exactly one sign change of ρ − 1 for mpc_fast (unstable at large |Mde|).
    let changes: Vec<usize> =
        (0..grid.len() - 1).filter(|&i| (rho[i] < 1.0) != (rho[i + 1] < 1.0)).collect();
    assert_eq!(changes.len(), 1, "ρ over Mde: {rho:?}");
    let i = changes[0];
    let b = e.boundary.as_ref().expect("boundary").found[fast];
    let (a, z) = b.bracket.expect("a crossing");
    assert!((a - z).abs() <= 0.001);
    let v = b.value().expect("value");
    assert!(
        grid[i] <= v && v <= grid[i + 1],
        "boundary {v} outside cell [{}, {}]",
        grid[i],
        grid[i + 1]
    );
    // The seed's MPC is stable everywhere on the grid, and the bisection says so.
    let mpc = names.iter().position(|n| n == "mpc").expect("mpc");
    assert!(e.rho[mpc].iter().all(|&r| r < 1.0));
    assert!(e.boundary.as_ref().expect("boundary").found[mpc].bracket.is_none());
}

#[test]
fn envelope_rho_is_the_spectral_radius_a_sample_reports() {
    // A 3 × 2 envelope over (Mde, Mq); cell 4 is (−24, −1.1).
    let mut s = citation_with(
        "[envelope]\naxes = [\"Mde\", \"Mq\"]\nlo = [-28.0, -1.5]\nhi = [-20.0, -1.1]\npoints = [3, 2]\n",
    )
    .expect("study");
    s.controllers.retain(|c| c.name == "lqr" || c.name == "mpc_fast");
    s.uncertain.clear();
    // The nominal plant moved to the cell (Mde = −24, Mq = −1.1): index 1 + 3 · 1 = 4.
    let mde = s.model.parameter_index("Mde").expect("Mde");
    let mq = s.model.parameter_index("Mq").expect("Mq");
    let designs = run::design_nominal(&s).expect("designs");
    let names: Vec<String> = s.controllers.iter().map(|c| c.name.clone()).collect();
    let e = run::envelope::envelope(&s, &names, &designs[..names.len()]).expect("e").expect("e");
    // The same study flown at that cell (nominal plant moved there; the controllers keep
    // their designs on the unchanged internal model): its one Monte Carlo sample's ρ, which
    // comes through the plan and the compiled loop, equals the envelope's cell.
    let mut moved = s.clone();
    moved.nominal[mde] = -24.0;
    moved.nominal[mq] = -1.1;
    moved.sim.steps = 10;
    let opts = RunOptions { samples: Some(1), ..RunOptions::default() };
    let r = run::run(std::sync::Arc::new(moved), &opts, &Quiet).expect("run");
    for (ci, name) in names.iter().enumerate() {
        let rho = r.outcomes.runs[ci][0].spectral_radius;
        assert_eq!(e.rho[ci][4].to_bits(), rho.to_bits(), "{name}: {} vs {rho}", e.rho[ci][4]);
    }
    // And a run writes the envelope into the results.
    assert_eq!(r.envelope.as_ref().map(|e| e.rho[0].len()), Some(6));
}

#[test]
fn a_wrong_envelope_names_the_key() {
    for (text, needle) in [
        (
            "[envelope]\naxes = [\"Mxx\"]\nlo = [0.0]\nhi = [1.0]\npoints = [3]\n",
            "no parameter `Mxx`",
        ),
        (
            "[envelope]\naxes = [\"Mde\"]\nlo = [0.0, 1.0]\nhi = [1.0]\npoints = [3]\n",
            "envelope.lo",
        ),
        ("[envelope]\naxes = [\"Mde\"]\nlo = [1.0]\nhi = [0.0]\npoints = [3]\n", "finite lo < hi"),
        ("[envelope]\naxes = [\"Mde\"]\nlo = [0.0]\nhi = [1.0]\npoints = [1]\n", "2 to 201"),
        (
            "[envelope]\naxes = [\"Mde\", \"Mde\"]\nlo = [0.0, 0.0]\nhi = [1.0, 1.0]\npoints = [3, 3]\n",
            "already an axis",
        ),
        (
            "[envelope]\naxes = [\"Mde\"]\nlo = [0.0]\nhi = [1.0]\npoints = [3]\n[envelope.boundary]\nparameter = \"Mq\"\nlo = 0.0\nhi = 1.0\ntolerance = 2.0\n",
            "envelope.boundary.tolerance",
        ),
    ] {
        let e = citation_with(text).err().expect("refused").to_string();
        assert!(e.contains(needle), "{needle}: {e}");
    }
}
