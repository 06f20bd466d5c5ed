//! Explicit MPC: the partitions of `control::explicit` are exact where they answer, cover Θ,
//! do not overlap, start with the unconstrained law, survive a degenerate QP, and the
//! online, visited (hybrid) and enumerated (explicit) runs of one MPC give the same samples.
//! Bad settings are errors naming the key; a cap or a Θ without the nominal point says how
//! to fix it.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use squall::control::explicit::{self, ExactQp, ExplicitLaw, ExplicitSettings, PartitionKind};
use squall::control::{AffineLaw, Law, QpLaw};
use squall::run::{self, Quiet, RunOptions};
use squall::sim::qp::{QpRoute, QpSettings, QpSolver};
use squall::study::{self, Study};

const CITATION: &str = include_str!("../studies/citation_altitude.toml");

/// The Citation study with only `mpc_fast`, in the modes given (one controller each, named
/// `mpc_fast_<mode>`), on a shortened window.
fn citation_mpc_fast(modes: &[&str], extra: &str) -> String {
    let start = CITATION.find("[[controller]]").expect("controllers");
    let fast = CITATION.find("name = \"mpc_fast\"").expect("mpc_fast");
    let metrics = CITATION.find("[metrics]").expect("metrics");
    let claims = CITATION.find("[[claim]]").expect("claims");
    // The shipped law without its own `explicit` line.
    let body: String = CITATION[fast..metrics]
        .lines()
        .filter(|l| !l.starts_with("explicit ="))
        .map(|l| format!("{l}\n"))
        .collect();
    let mut controllers = String::new();
    for m in modes {
        let law = body.replace("name = \"mpc_fast\"", &format!("name = \"mpc_fast_{m}\""));
        let explicit = if *m == "online" {
            String::new()
        } else {
            format!("explicit = {{ mode = \"{m}\"{extra} }}\n")
        };
        controllers.push_str(&format!(
            "[[controller]]\n{}{explicit}\n",
            law.trim_end().to_string() + "\n"
        ));
    }
    let head = CITATION[..start].replace("duration_s = 250.0", "duration_s = 60.0");
    format!("{head}{controllers}{}", &CITATION[metrics..claims])
}

fn parse(text: &str) -> Result<Study, squall::Error> {
    study::parse("explicit.toml", text, &study::no_files)
}

/// The error of a call that must fail.
fn error_of<T>(r: Result<T, squall::Error>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

fn run_text(text: &str, samples: usize) -> Result<run::Results, squall::Error> {
    let s = Arc::new(parse(text)?);
    run::run(s, &RunOptions { samples: Some(samples), ..RunOptions::default() }, &Quiet)
}

/// The online solver as an exact QP (active set from the certified multipliers).
struct Online(QpSolver, usize);

impl ExactQp for Online {
    fn solve_at(&mut self, theta: &DVector<f64>) -> Option<(Vec<usize>, DVector<f64>)> {
        let mut u = DVector::zeros(self.1);
        let r = self.0.solve(theta, &mut u);
        match r.route {
            QpRoute::Unconstrained => Some((Vec::new(), u)),
            // The polish's own KKT solution, not the applied move (which is the certified
            // active set's affine law, the table's arithmetic): the comparison is then with an
            // independent computation of the minimiser.
            QpRoute::Polished => {
                let l = self.0.multipliers();
                let m = self.0.moves().rows(0, self.1).clone_owned();
                Some(((0..l.len()).filter(|&i| l[i] > 0.0).collect(), m))
            }
            _ => None,
        }
    }
}

/// xorshift64* in [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Checks `x` against the online solution at `n` uniform θ of its box (components without a
/// finite box are left at 0): located answers equal the online move to 1e-9, no point lies in
/// two regions with different laws, and returns the located share of the feasible points.
fn check_against_online(x: &ExplicitLaw, law: &QpLaw, n: usize, seed: u64) -> f64 {
    let t = &x.table;
    let mut online = Online(QpSolver::new(law, &QpSettings::default()).expect("setup"), law.nu);
    let mut rng = Rng(seed);
    let (mut feasible, mut located) = (0usize, 0usize);
    let mut u = vec![0.0; t.nu];
    let mut v = vec![0.0; t.nu];
    for _ in 0..n {
        let theta = DVector::from_fn(t.n_theta, |k, _| {
            let (lo, hi) = (t.theta_lo[k], t.theta_hi[k]);
            if lo.is_finite() && hi.is_finite() { lo + (hi - lo) * rng.next() } else { 0.0 }
        });
        let Some((_, m)) = online.solve_at(&theta) else { continue };
        feasible += 1;
        let holding: Vec<usize> =
            (0..t.regions()).filter(|&r| t.contains(r, theta.as_slice())).collect();
        if let Some(&r) = holding.first() {
            located += 1;
            t.evaluate(r, theta.as_slice(), &mut u);
            let scale = 1.0 + m.amax();
            for j in 0..t.nu {
                assert!(
                    (u[j] - m[j]).abs() <= 1e-9 * scale,
                    "region {r} ({:?}) at θ = {theta}: explicit {} vs online {}",
                    x.active_sets[r],
                    u[j],
                    m[j]
                );
            }
            // Overlap: any other region holding θ must give the same move (a boundary, or a
            // degenerate vertex whose independent subsets share one law).
            for &q in &holding[1..] {
                t.evaluate(q, theta.as_slice(), &mut v);
                for j in 0..t.nu {
                    assert!(
                        (u[j] - v[j]).abs() <= 1e-9 * scale,
                        "regions {r} and {q} overlap at {theta}"
                    );
                }
            }
        }
    }
    assert!(feasible > n / 2, "only {feasible} of {n} points feasible");
    located as f64 / feasible as f64
}

#[test]
fn enumerated_citation_partition_is_exact_covers_theta_and_starts_with_the_unconstrained_law() {
    let text = citation_mpc_fast(&["enumerated"], "");
    let r = run_text(&text, 2).expect("run");
    let c = r.controllers.iter().find(|c| c.name == "mpc_fast_enumerated").expect("controller");
    let x = c.design.explicit.as_ref().expect("a partition");
    let Law::Qp(law) = &c.design.law else { panic!("a QP law") };
    assert_eq!(x.kind, PartitionKind::Enumerated);
    assert!(x.table.regions() > 100, "{} regions", x.table.regions());
    // Region 0 is the unconstrained law: the QP's own unconstrained gain, no constant.
    assert!(x.active_sets[0].is_empty());
    let t = &x.table;
    let AffineLaw { k, .. } = &law.unconstrained;
    for j in 0..t.nu {
        for i in 0..t.n_theta {
            let g = t.gain[j * t.n_theta + i];
            assert!((g - k[(j, i)]).abs() <= 1e-12 * (1.0 + k[(j, i)].abs()), "gain[{j},{i}]");
        }
        assert_eq!(t.offset[j].to_bits(), 0.0f64.to_bits(), "offset[{j}] must be +0");
    }
    // ≥ 10⁴ random θ in Θ: exact where located, no overlap with different laws.
    let share = check_against_online(x, law, 10_000, 0x5eed);
    // The build's own coverage measure (4000 low-discrepancy points) and this one: all of Θ
    // up to the measure of what ε-stepping can miss (stated: ≥ 99.9%).
    assert!(share >= 0.999, "located {share}");
    let cov = x.coverage.expect("coverage");
    assert!(cov.fraction() >= 0.999 && cov.max_error <= 1e-9, "{cov:?}");
    // Every step of the run was answered without Clarabel or by it, never approximated.
    let q = c.qp.as_ref().expect("qp statistics");
    assert_eq!(q.steps, q.unconstrained + q.explicit + q.warm + q.solves);
    assert_eq!(q.failures, 0);
}

/// The enumeration runs its waves, region tests and coverage points in parallel: one thread
/// and three build the same partition (regions, order, rows and laws bit for bit, coverage).
#[test]
fn enumerated_partition_does_not_depend_on_the_thread_count() {
    let text = citation_mpc_fast(&["enumerated"], "");
    let build = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        let r = pool.install(|| run_text(&text, 1)).expect("run");
        let c = r.controllers.iter().find(|c| c.name == "mpc_fast_enumerated").expect("mpc");
        let x = c.design.explicit.as_ref().expect("a partition");
        (x.table.clone(), x.active_sets.clone(), x.coverage, x.thin)
    };
    let (one, three) = (build(1), build(3));
    assert!(one.0.regions() > 100);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(one.1, three.1, "active sets and their order");
    assert_eq!(bits(&one.0.a), bits(&three.0.a));
    assert_eq!(bits(&one.0.b), bits(&three.0.b));
    assert_eq!(bits(&one.0.gain), bits(&three.0.gain));
    assert_eq!(one.0.row_start, three.0.row_start);
    assert_eq!(one.2, three.2, "coverage");
    assert_eq!(one.3, three.3, "thin regions");
}

/// The search tree over the Citation partition locates, from any first region, exactly the
/// region the sequential search locates: at uniform points of Θ and around it, at points
/// moved onto region facets, at points outside the box, and where two regions hold the point
/// and the first must win (copies of 40 regions, with another law, are appended to the table
/// for that); and it tests far fewer regions on average.
#[test]
fn search_tree_locates_what_the_sequential_search_locates() {
    let text = citation_mpc_fast(&["enumerated"], "");
    let r = run_text(&text, 1).expect("run");
    let c = r.controllers.iter().find(|c| c.name == "mpc_fast_enumerated").expect("controller");
    let mut t = c.design.explicit.as_ref().expect("a partition").table.clone();
    let n = t.n_theta;
    for r in (0..40).map(|k| 1 + 7 * k) {
        let (s, e) = (t.row_start[r] as usize, t.row_start[r + 1] as usize);
        let (a, b) = (t.a[s * n..e * n].to_vec(), t.b[s..e].to_vec());
        let gain = t.gain[r * t.nu * n..(r + 1) * t.nu * n].to_vec();
        let offset: Vec<f64> = t.offset[r * t.nu..(r + 1) * t.nu].iter().map(|v| v + 1.0).collect();
        t.push(&a, &b, &gain, &offset);
    }
    assert!(t.build_tree(explicit::tree::TREE_MIN_REGIONS), "{} regions", t.regions());
    let tree = t.tree.clone().expect("tree");
    assert!(tree.depth >= 4 && tree.entries() < 100 * t.regions(), "{tree:?}");
    let mut rng = Rng(0x7ee);
    let (mut tested_tree, mut tested_seq, mut shared, mut located) = (0, 0, 0, 0);
    for p in 0..30_000 {
        let mut theta: Vec<f64> = (0..n)
            .map(|k| {
                let (lo, hi) = (t.theta_lo[k], t.theta_hi[k]);
                if lo.is_finite() && hi.is_finite() {
                    lo - 0.01 * (hi - lo) + 1.02 * (hi - lo) * rng.next()
                } else {
                    0.0
                }
            })
            .collect();
        if p % 3 == 1 {
            // Onto a facet of a random region: θ − (a·θ − b) a (unit normals).
            let reg = (rng.next() * t.regions() as f64) as usize;
            let (s, e) = (t.row_start[reg] as usize, t.row_start[reg + 1] as usize);
            let i = s + ((rng.next() * (e - s) as f64) as usize).min(e - s - 1);
            let a = &t.a[i * n..(i + 1) * n];
            let excess = a.iter().zip(&theta).map(|(x, y)| x * y).sum::<f64>() - t.b[i];
            for (th, ak) in theta.iter_mut().zip(a) {
                *th -= excess * ak;
            }
        }
        if (0..t.regions()).filter(|&q| t.in_box(&theta) && t.contains(q, &theta)).count() > 1 {
            shared += 1;
        }
        for first in [0, 1] {
            let seq = t.locate_from(first, &theta);
            assert_eq!(t.locate(first, &theta), seq, "θ = {theta:?}, first {first}");
            if first == 0 {
                located += usize::from(seq.is_some());
                tested_tree += t.regions_tested(0, &theta);
                tested_seq += match seq {
                    Some(r) => r + 1,
                    None if t.in_box(&theta) => t.regions(),
                    None => 0,
                };
            }
        }
    }
    assert!(shared > 200, "only {shared} points in two regions");
    assert!(located > 10_000, "{located}");
    assert!(tested_tree * 5 < tested_seq, "tree {tested_tree} vs sequential {tested_seq}");
}

#[test]
fn online_visited_and_enumerated_runs_give_identical_samples() {
    let text = citation_mpc_fast(&["online", "visited", "enumerated"], "");
    let r = run_text(&text, 12).expect("run");
    let idx = |n: &str| r.controllers.iter().position(|c| c.name == n).expect(n);
    let (on, vi, en) =
        (idx("mpc_fast_online"), idx("mpc_fast_visited"), idx("mpc_fast_enumerated"));
    let runs = &r.outcomes.runs;
    let mut limit_cycles = 0;
    for (s, a) in runs[on].iter().enumerate() {
        for other in [vi, en] {
            let b = &runs[other][s];
            assert_eq!(a.status, b.status, "sample {s}");
            for (m, (x, y)) in a.metrics.iter().zip(&b.metrics).enumerate() {
                assert!(
                    x.to_bits() == y.to_bits() || (x - y).abs() <= 1e-9 * (1.0 + x.abs()),
                    "sample {s} metric {m}: online {x} vs {y}"
                );
            }
        }
        limit_cycles += usize::from(format!("{:?}", a.status).contains("LimitCycle"));
    }
    // The comparison covers constrained steps: online, Clarabel and the samples' warm starts
    // served them (Clarabel at each sample's first active constraint and where the warm start
    // failed), the partitions took most of them over.
    let q = |c: usize| r.controllers[c].qp.clone().expect("qp");
    let online = q(on).solves + q(on).warm;
    assert!(online > 1000 && q(on).solves > 0, "online constrained steps: {:?}", q(on));
    assert!(q(vi).explicit > q(vi).solves + q(vi).warm, "visited: {:?}", q(vi));
    let en_online = q(en).solves + q(en).warm;
    assert!(q(en).explicit > 0 && en_online * 100 < online, "enumerated: {:?}", q(en));
    // …and the loops that ride the limits all along (the hardest case for equality).
    assert!(limit_cycles > 0, "no limit-cycling sample among the {} run", runs[on].len());
}

/// The closed loop through the search tree (`search = "tree"`) and through the sequential
/// search (`search = "sequential"`) on the same samples: the same region at every step, so
/// the same statuses and metrics bit for bit and the same step routes.
#[test]
fn tree_and_sequential_search_runs_give_identical_samples() {
    let run = |search: &str| {
        let text = citation_mpc_fast(&["enumerated"], &format!(", search = \"{search}\""));
        let r = run_text(&text, 12).expect("run");
        let c = r.controllers.iter().position(|c| c.name == "mpc_fast_enumerated").expect("c");
        let tree = r.controllers[c].design.explicit.as_ref().expect("partition").table.tree.clone();
        (r.outcomes.runs[c].clone(), r.controllers[c].qp.clone().expect("qp"), tree)
    };
    let (tree_runs, tree_qp, tree) = run("tree");
    let (seq_runs, seq_qp, none) = run("sequential");
    assert!(tree.is_some() && none.is_none());
    for (s, (a, b)) in tree_runs.iter().zip(&seq_runs).enumerate() {
        assert_eq!(a.status, b.status, "sample {s}");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.metrics), bits(&b.metrics), "sample {s}");
    }
    assert!(tree_qp.explicit > 1000, "{tree_qp:?}");
    assert_eq!(
        (tree_qp.unconstrained, tree_qp.explicit, tree_qp.solves),
        (seq_qp.unconstrained, seq_qp.explicit, seq_qp.solves)
    );
}

#[test]
fn a_degenerate_qp_is_partitioned_exactly() {
    // min ½‖m‖² + θᵀm s.t. m1 ≤ 1, m2 ≤ 1, m1 + m2 ≤ 2 over θ ∈ [−5, 5]²: all three rows meet
    // at the vertex (1, 1) (primal degenerate, LICQ fails there), which is optimal for every
    // θ ≤ (−1, −1) componentwise — a full-dimensional set served by the independent pair
    // {m1 ≤ 1, m2 ≤ 1}, with {1, 3} and {2, 3} lower-dimensional or overlapping with the
    // same law.
    let h = DMatrix::identity(2, 2);
    let g = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
    let law = QpLaw {
        f: DMatrix::identity(2, 2),
        s: DMatrix::zeros(3, 2),
        nu: 2,
        unconstrained: AffineLaw { k: -DMatrix::identity(2, 2), k0: DVector::zeros(2) },
        h,
        g,
        w: DVector::from_vec(vec![1.0, 1.0, 2.0]),
    };
    let settings = ExplicitSettings { coverage_points: 2000, ..ExplicitSettings::default() };
    let online = || -> Box<dyn ExactQp> {
        Box::new(Online(QpSolver::new(&law, &QpSettings::default()).expect("setup"), 2))
    };
    let x = explicit::enumerate(
        &law,
        &[-5.0, -5.0],
        &[5.0, 5.0],
        &[],
        0,
        &settings,
        &online,
        Instant::now(),
    )
    .expect("partition");
    let share = check_against_online(&x, &law, 10_000, 7);
    assert!(share >= 0.999, "located {share}; regions {:?}", x.active_sets);
    // The vertex is served by independent pairs of its three rows (found here: {1, 3} and
    // {2, 3}, whose cones of normals together make the quadrant), never by the dependent
    // triple.
    assert!(x.active_sets.iter().all(|s| s.len() <= 2), "{:?}", x.active_sets);
    let t = &x.table;
    for theta in [[-3.0, -3.0], [-1.5, -4.0], [-4.9, -1.01]] {
        let r = t.locate_from(0, &theta).expect("the vertex region is covered");
        let mut u = [0.0; 2];
        t.evaluate(r, &theta, &mut u);
        assert!((u[0] - 1.0).abs() <= 1e-12 && (u[1] - 1.0).abs() <= 1e-12, "{theta:?}: {u:?}");
    }
}

#[test]
fn a_partition_over_its_cap_says_how_to_raise_it() {
    let text = citation_mpc_fast(&["enumerated"], ", max_regions = 5");
    let e = error_of(run_text(&text, 1));
    assert!(e.contains("cap of 5 regions") && e.contains("explicit.max_regions"), "{e}");
    assert!(e.contains("mpc_fast_enumerated"), "{e}");
}

#[test]
fn a_theta_box_without_the_nominal_point_is_refused() {
    // The altitude estimate starts at 0 in the nominal run.
    let text = citation_mpc_fast(&["enumerated"], ", bounds = { h = [10.0, 20.0] }");
    let e = error_of(run_text(&text, 1));
    assert!(e.contains("excludes the nominal operating point") && e.contains("`h`"), "{e}");
}

#[test]
fn wrong_explicit_settings_name_the_key() {
    let bad_mode = citation_mpc_fast(&["sometimes"], "");
    let e = error_of(parse(&bad_mode));
    assert!(e.contains("explicit.mode") && e.contains("sometimes"), "{e}");
    let bad_bound = citation_mpc_fast(&["enumerated"], ", bounds = { altitude = [0.0, 1.0] }");
    let e = error_of(parse(&bad_bound));
    assert!(e.contains("explicit.bounds.altitude") && e.contains("ref:h"), "{e}");
    let unused = citation_mpc_fast(&["visited"], ", margin = 0.5");
    let e = error_of(parse(&unused));
    assert!(e.contains("explicit.margin") && e.contains("not used by mode `visited`"), "{e}");
    let bad_search = citation_mpc_fast(&["enumerated"], ", search = \"binary\"");
    let e = error_of(parse(&bad_search));
    assert!(e.contains("explicit.search") && e.contains("`tree`"), "{e}");
    let unused = citation_mpc_fast(&["visited"], ", search = \"tree\"");
    let e = error_of(parse(&unused));
    assert!(e.contains("explicit.search") && e.contains("not used by mode `visited`"), "{e}");
    let lqr = CITATION.replacen(
        "kind = \"lqr\"\n",
        "kind = \"lqr\"\nexplicit = { mode = \"visited\" }\n",
        1,
    );
    let e = error_of(parse(&lqr));
    assert!(e.contains("controller[0].explicit") && e.contains("constrained MPC"), "{e}");
}

/// The Citation `mpc_fast` mp-QP in the unit-cube coordinates of its enumerated Θ (free
/// components φ ∈ [−1, 1]^d; fixed ones substituted), as JSON: H, F φ-term, f, G, w, S.
fn citation_reduced_mpqp() -> serde_json::Value {
    let text = citation_mpc_fast(&["enumerated"], "");
    let r = run_text(&text, 2).expect("run");
    let c = r.controllers.iter().find(|c| c.name == "mpc_fast_enumerated").expect("controller");
    let x = c.design.explicit.as_ref().expect("a partition");
    let Law::Qp(law) = &c.design.law else { panic!("a QP law") };
    let t = &x.table;
    let relevant = explicit::relevant_components(law);
    let free: Vec<usize> =
        (0..t.n_theta).filter(|&k| relevant[k] && t.theta_hi[k] > t.theta_lo[k]).collect();
    let centre: Vec<f64> = (0..t.n_theta)
        .map(|k| if relevant[k] { 0.5 * (t.theta_lo[k] + t.theta_hi[k]) } else { 0.0 })
        .collect();
    let half: Vec<f64> = free.iter().map(|&k| 0.5 * (t.theta_hi[k] - t.theta_lo[k])).collect();
    let c0 = DVector::from_vec(centre.clone());
    let e =
        DMatrix::from_fn(t.n_theta, free.len(), |i, j| if i == free[j] { half[j] } else { 0.0 });
    let rows = |m: &DMatrix<f64>| -> Vec<Vec<f64>> {
        (0..m.nrows()).map(|i| m.row(i).iter().copied().collect()).collect()
    };
    serde_json::json!({
        "note": "Citation mpc_fast QP (citation_altitude.toml, 2 samples) on its enumerated Θ: theta = centre + half ∘ φ on `free`, φ ∈ [-1, 1]^d; min ½ mᵀHm + mᵀ(F φ + f) s.t. G m ≤ w + S φ",
        "free": free, "centre": centre, "half": half,
        "H": rows(&law.h), "F": rows(&(&law.f * &e)), "f": (&law.f * &c0).iter().copied().collect::<Vec<_>>(),
        "G": rows(&law.g), "w": (&law.w + &law.s * &c0).iter().copied().collect::<Vec<_>>(), "S": rows(&(&law.s * &e)),
        "nu": law.nu, "regions_squall": t.regions(),
    })
}

#[test]
#[ignore = "writes the input of tests/data/gen_mpqp_ppopt.py"]
fn export_citation_mpqp() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/mpqp_citation_input.json");
    let v = citation_reduced_mpqp();
    std::fs::write(path, serde_json::to_string_pretty(&v).expect("json")).expect("write");
}

#[test]
fn citation_partition_matches_ppopt() {
    // tests/data/gen_mpqp_ppopt.py: PPOPT's graph algorithm on the same mp-QP (exported by
    // `export_citation_mpqp`) found its regions and solved 2000 random points of Θ.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/");
    let read = |f: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(format!("{dir}{f}")).expect("reference"))
            .expect("json")
    };
    let (input, reference) =
        (read("mpqp_citation_input.json"), read("mpqp_citation_reference.json"));
    let now = citation_reduced_mpqp();
    // The reference is for today's QP: same data to rounding.
    for key in ["H", "F", "f", "G", "w", "S", "centre", "half"] {
        let flat = |v: &serde_json::Value| -> Vec<f64> {
            match v {
                serde_json::Value::Array(a) => a
                    .iter()
                    .flat_map(|x| match x {
                        serde_json::Value::Array(r) => {
                            r.iter().map(|y| y.as_f64().expect("num")).collect()
                        }
                        y => vec![y.as_f64().expect("num")],
                    })
                    .collect(),
                _ => panic!("array"),
            }
        };
        let (a, b) = (flat(&input[key]), flat(&now[key]));
        assert_eq!(a.len(), b.len(), "{key}");
        for (x, y) in a.iter().zip(&b) {
            assert!(
                (x - y).abs() <= 1e-9 * (1.0 + x.abs()),
                "{key}: reference {x} vs now {y}: regenerate the reference"
            );
        }
    }
    let ours = now["regions_squall"].as_u64().expect("count") as f64;
    let theirs = reference["regions"].as_u64().expect("count") as f64;
    // Measured: squall 830, PPOPT 838 (ε-stepping can step over a region thinner than its
    // step; the missed θ go to Clarabel). Within 2% either way.
    assert!((ours - theirs).abs() <= 0.02 * theirs, "squall {ours} regions, PPOPT {theirs}");
    // PPOPT's optimal moves at its points: where our table locates the point, the same move.
    let text = citation_mpc_fast(&["enumerated"], "");
    let r = run_text(&text, 2).expect("run");
    let c = r.controllers.iter().find(|c| c.name == "mpc_fast_enumerated").expect("controller");
    let t = &c.design.explicit.as_ref().expect("partition").table;
    let free: Vec<usize> = now["free"]
        .as_array()
        .expect("free")
        .iter()
        .map(|v| v.as_u64().expect("k") as usize)
        .collect();
    let centre: Vec<f64> =
        now["centre"].as_array().expect("c").iter().map(|v| v.as_f64().expect("c")).collect();
    let half: Vec<f64> =
        now["half"].as_array().expect("h").iter().map(|v| v.as_f64().expect("h")).collect();
    let points = reference["points"].as_array().expect("points");
    let moves = reference["moves"].as_array().expect("moves");
    let (mut located, mut worst) = (0usize, 0.0f64);
    let mut u = vec![0.0; t.nu];
    for (p, m) in points.iter().zip(moves) {
        let mut theta = centre.clone();
        for ((&k, h), phi) in free.iter().zip(&half).zip(p.as_array().expect("p")) {
            theta[k] = centre[k] + h * phi.as_f64().expect("phi");
        }
        let Some(reg) = t.locate_from(0, &theta) else { continue };
        located += 1;
        t.evaluate(reg, &theta, &mut u);
        let want = m[0].as_f64().expect("move");
        worst = worst.max((u[0] - want).abs() / (1.0 + want.abs()));
    }
    assert!(located as f64 >= 0.999 * points.len() as f64, "located {located} of {}", points.len());
    assert!(worst <= 1e-8, "largest difference from PPOPT's move: {worst:e}");
    eprintln!(
        "squall {ours} regions, PPOPT {theirs}; {located}/{} located, worst {worst:e}",
        points.len()
    );
}
