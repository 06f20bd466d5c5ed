//! `summary.json`, `design.json` and `run.json` (schema 1), rendered from [`Results`].
//! Non-finite numbers are written as `null`.

use nalgebra::DMatrix;
use serde_json::{Map, Value, json};

use crate::control::Law;
use crate::run::{CheckResult, Results};
use crate::stats::MetricSummary;

/// Schema version of the JSON outputs.
pub const SCHEMA: u32 = 1;

fn num(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

fn rows(m: &DMatrix<f64>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|i| Value::Array((0..m.ncols()).map(|j| num(m[(i, j)])).collect()))
            .collect(),
    )
}

fn summary_value(
    unit: &str,
    s: &MetricSummary,
    worst_params: &[(String, f64)],
    spearman: &[(String, Option<f64>)],
) -> Value {
    let params: Map<String, Value> =
        worst_params.iter().map(|(n, v)| (n.clone(), num(*v))).collect();
    let rho: Map<String, Value> =
        spearman.iter().map(|(n, v)| (n.clone(), v.map_or(Value::Null, num))).collect();
    json!({
        "unit": unit,
        "count": s.count, "skipped": s.skipped,
        "mean": num(s.mean), "std": num(s.std), "min": num(s.min), "max": num(s.max),
        "p05": num(s.p05), "p50": num(s.p50), "p95": num(s.p95), "p99": num(s.p99),
        "worst": {"sample": s.worst_index, "value": num(s.worst_value), "params": params},
        "spearman": rho,
    })
}

fn quantity_value(q: &crate::study::Quantity, r: &Results) -> Value {
    json!({
        "controller": r.controllers[q.controller].name,
        "metric": q.metric.map_or("p_fail".to_string(), |m| r.metrics[m].name.clone()),
        "statistic": q.statistic.label(),
        "scenario": match q.statistic {
            crate::study::Statistic::Nominal(j) => Some(r.study.scenarios[j].name.clone()),
            _ => None,
        },
    })
}

fn check_value(c: &CheckResult, r: &Results) -> Value {
    json!({
        "text": c.check.text,
        "quantity": quantity_value(&c.check.quantity, r),
        "relative_to": c.check.denominator.as_ref().map(|d| quantity_value(d, r)),
        "op": c.check.op.symbol(), "value": num(c.check.value),
        "measured": num(c.measured), "holds": c.holds,
        // `value` and `measured` are in `unit`; `stated` is the threshold as written.
        "unit": c.check.unit,
        "stated": c.check.stated.as_ref().map(|(v, u)| json!({"value": num(*v), "unit": u})),
    })
}

fn verdict_value(r: &Results) -> Value {
    let v = &r.study.sim.verdict;
    json!({
        "failures": r.study.failures.iter().map(|s| s.as_str()).collect::<Vec<_>>(),
        "failures_from": if r.study.failures_custom { "study" } else { "default" },
        "settle_window": v.settle_window, "settle_tolerance": v.settle_tolerance,
        "decay_tolerance": v.decay_tolerance, "oscillation_cycles": v.oscillation_cycles,
        "divergence_factor": num(v.divergence_factor),
        "divergence_bound": num(v.divergence_bound),
        "limit_tolerance": r.study.sim.limit_tolerance,
    })
}

/// `summary.json`.
pub fn summary(r: &Results) -> Value {
    let sig = &r.plan.signals;
    let signals: Map<String, Value> =
        (0..sig.len()).map(|i| (sig.names[i].clone(), json!({"unit": sig.unit(i)}))).collect();
    let controllers: Vec<Value> = r
        .controllers
        .iter()
        .map(|c| {
            let metrics: Map<String, Value> = r
                .metrics
                .iter()
                .zip(&c.metrics)
                .map(|(m, mr)| {
                    let unit = m.unit(&r.plan.signals);
                    let v = summary_value(&unit, &mr.summary, &mr.worst_params, &mr.spearman);
                    (m.name.clone(), v)
                })
                .collect();
            let by_status: Map<String, Value> = c
                .stability
                .by_status
                .iter()
                .map(|sc| {
                    (
                        sc.status.as_str().to_string(),
                        json!({
                            "count": sc.count, "fraction": num(sc.fraction), "draws": sc.draws,
                            "ci95": [num(sc.ci95.0), num(sc.ci95.1)], "failure": sc.failure,
                        }),
                    )
                })
                .collect();
            let worst_failure = c.worst.iter().find_map(|w| match w.by {
                crate::run::WorstBy::Failure(s) => {
                    Some(json!({"sample": w.sample, "status": s.as_str()}))
                }
                _ => None,
            });
            let nominal: Map<String, Value> = c
                .nominal
                .iter()
                .map(|run| {
                    let mut m: Map<String, Value> = r
                        .metrics
                        .iter()
                        .zip(&run.outcome.metrics)
                        .map(|(spec, v)| (spec.name.clone(), num(*v)))
                        .collect();
                    m.insert("status".into(), json!(run.outcome.status.as_str()));
                    m.insert("spectral_radius".into(), num(run.outcome.spectral_radius));
                    (run.scenario.clone(), Value::Object(m))
                })
                .collect();
            let mut v = json!({
                "name": c.name, "kind": c.kind, "metrics": metrics,
                "stability": {
                    "samples": c.stability.samples, "runs": c.stability.runs,
                    "failures": c.stability.failures,
                    "p_fail": num(c.stability.p_fail),
                    "ci95": [num(c.stability.ci95.0), num(c.stability.ci95.1)],
                    "by_status": by_status,
                    "worst_failure": worst_failure,
                    "spectral_radius": [num(c.stability.rho_range.0), num(c.stability.rho_range.1)],
                },
                "nominal": nominal,
            });
            if let Some(q) = &c.qp {
                // `solves` counts Clarabel calls (the timings are theirs, polish included);
                // `steps` every controller step, `unconstrained_steps` those the feasible
                // unconstrained minimiser (region 0) served without Clarabel,
                // `explicit_steps` those another region of the explicit partition served,
                // `warm_steps` those the lane's last certified active set served (certified
                // again by the polish's active-set steps).
                let frac = |n: u64| num(q.share(n));
                v["qp"] = json!({
                    "steps": q.steps, "solves": q.solves,
                    "unconstrained_steps": q.unconstrained,
                    "explicit_steps": q.explicit,
                    "region0_fraction": frac(q.unconstrained),
                    "other_regions_fraction": frac(q.explicit),
                    "warm_steps": q.warm,
                    "warm_fraction": frac(q.warm),
                    "warm_median_us": num(q.warm_us.0), "warm_p99_us": num(q.warm_us.1),
                    "clarabel_fraction": num(q.clarabel_fraction()),
                    "median_us": num(q.median_us), "p99_us": num(q.p99_us),
                    "max_us": num(q.max_us), "failures": q.failures, "retries": q.retries,
                    "polish_fallbacks": q.polish_fallbacks,
                    "mean_iterations": num(q.mean_iterations),
                    "variables": q.size.0, "constraints": q.size.1,
                });
            }
            v
        })
        .collect();
    json!({
        "schema": SCHEMA,
        "study": r.study.name,
        "backend": r.backend,
        "samples": r.plan.samples(),
        "seed": r.seed,
        "design": crate::run::design_name(r.study.design),
        "parameters": r.param_names,
        "verdict": verdict_value(r),
        "signals": signals,
        "controllers": controllers,
        "claims": r.claims.iter().map(|c| check_value(c, r)).collect::<Vec<_>>(),
        "published": r.study.published.iter().map(|p| {
            let ours = r.published_ours(p);
            json!({
                "table": p.table, "label": p.label, "controller": p.controller,
                "scenario": r.study.scenarios[p.scenario].name,
                "values": p.values.iter().zip(&ours).map(|(&(mi, seed), &v)| json!({
                    "metric": r.metrics[mi].name, "seed": num(seed), "squall": num(v),
                })).collect::<Vec<_>>(),
            })
        }).collect::<Vec<_>>(),
        "criteria": r.criteria.iter().map(|c| check_value(c, r)).collect::<Vec<_>>(),
        "criteria_met": r.criteria_met(),
        "envelope": r.envelope.as_ref().map(envelope_value),
    })
}

/// `design.json`: nominal plant (discrete, as simulated) and each controller's design.
pub fn design(r: &Results) -> Value {
    let plant = &r.study.nominal_plant;
    let d = plant.model.discretise(r.study.sim.dt_s);
    let plant_v = match d {
        Ok(p) => json!({
            "A": rows(&p.a), "B": rows(&p.b), "Bw": rows(&p.bw), "C": rows(&p.c), "D": rows(&p.d),
            "Dw": rows(&p.dw), "dt": num(r.study.sim.dt_s),
            "states": p.states, "inputs": p.inputs, "disturbances": p.disturbances,
            "outputs": p.outputs, "actuators": plant.actuation.names, "notes": plant.notes,
            "units": {
                "states": plant.units.states, "inputs": plant.units.inputs,
                "disturbances": plant.units.disturbances, "outputs": plant.units.outputs,
                "actuators": plant.units.actuators,
            },
        }),
        Err(e) => json!({"error": e.to_string()}),
    };
    let controllers: Vec<Value> = r
        .controllers
        .iter()
        .map(|c| {
            let des = &c.design;
            let lay = des.layout;
            let lin = des.law.linear_part(lay);
            let gain = -lin.k.columns(lay.x(), lay.nx).into_owned();
            let eigenvalues_note = match lay.moves() {
                1 => "discrete-time, of the loop over one controller period (monodromy), nominal plant"
                    .to_string(),
                du => format!(
                    "discrete-time, of the loop over one solve cycle of du = {du} controller \
                     periods (monodromy), nominal plant"
                ),
            };
            let mut v = json!({
                "name": c.name, "kind": c.kind,
                "period_s": num(des.period_steps as f64 * r.study.sim.dt_s),
                "gain": rows(&gain),
                "gain_note": "u = −gain·x̂ + (reference, disturbance, previous-input, preview and committed-move terms); for MPC the unconstrained law; under delay compensation du rows of moves, one per period",
                "closed_loop_eigenvalues": c.eigenvalues.iter().map(|(re, im)| json!([num(*re), num(*im)])).collect::<Vec<_>>(),
                "eigenvalues_note": eigenvalues_note,
                "loop_delay_steps": des.loop_delay(r.study.sim.delay_steps),
                "delay_compensation": lay.committed,
                "preview": (lay.preview > 0).then(|| json!({
                    "periods": lay.preview,
                    "beyond_lead": if des.preview_hold { "hold" } else { "zero" },
                })),
                "law": match &des.law { Law::Zero => "zero", Law::Affine(_) => "affine", Law::Qp(_) => "qp" },
            });
            if let Some(k) = &des.state_gain {
                v["state_gain"] = rows(k);
            }
            if let Some((nv, nc)) = des.qp_size {
                v["qp"] = json!({"variables": nv, "constraints": nc});
            }
            if let Some(x) = &des.explicit {
                v["explicit"] = explicit_json(x);
            }
            if let Some(over) = r.study.design_overrides.get(&c.name) {
                let params = r.study.model.parameters();
                v["internal_model"] = over
                    .iter()
                    .map(|&(i, val)| (params[i].name.clone(), num(val)))
                    .collect::<serde_json::Map<_, _>>()
                    .into();
            }
            v
        })
        .collect();
    json!({"schema": SCHEMA, "plant": plant_v, "controllers": controllers})
}

/// An explicit partition in design.json: kind, size, Θ, cost, coverage.
fn explicit_json(x: &crate::control::explicit::ExplicitLaw) -> Value {
    use crate::control::explicit::PartitionKind;
    let t = &x.table;
    let bound = |v: &[f64]| v.iter().map(|b| num(*b)).collect::<Vec<_>>();
    let mut v = json!({
        "kind": match x.kind { PartitionKind::Visited => "visited", PartitionKind::Enumerated => "enumerated" },
        "regions": t.regions(),
        "half_spaces": t.rows(),
        "storage_bytes": t.storage_bytes(),
        "build_s": num(x.build_s),
        "pilot_steps": x.pilot_steps,
        "pilot_visits": x.pilot_visits,
        "active_sets": x.active_sets,
        "thin_regions": x.thin,
        "search": if t.tree.is_some() { "tree" } else { "sequential" },
        "pilot_mean_sequential_tests": num(crate::control::explicit::mean_sequential_tests(&x.pilot_visits)),
        "note": "region 0 is the unconstrained law; a θ in no region (or outside theta_box) is solved online by Clarabel; search: how a θ is located (sequential in stored order where the pilot's mean tests per constrained step are few, else the search tree; both give the same region)",
    });
    if x.kind == PartitionKind::Enumerated {
        v["theta_box"] = json!({"lo": bound(&t.theta_lo), "hi": bound(&t.theta_hi)});
    }
    if let Some(tree) = &t.tree {
        v["search_tree"] = json!({
            "nodes": tree.nodes(), "leaves": tree.leaves(), "depth": tree.depth,
            "leaf_entries": tree.entries(), "bytes": tree.storage_bytes(),
            "note": "binary search tree (Tøndel–Johansen–Bemporad greedy splits) over the regions' extents along Θ's axes and region 0's normals; a leaf's regions are tested in stored order, so it locates what the sequential search locates",
        });
    }
    if let Some(c) = &x.coverage {
        v["coverage"] = json!({
            "points": c.points, "feasible": c.feasible, "located": c.located,
            "fraction": num(c.fraction()), "overlapping": c.overlapping,
            "max_error": num(c.max_error),
            "note": "uniform low-discrepancy points of Θ; located = in a stored region, max_error = largest |explicit − online| applied move there",
        });
    }
    v
}

/// Provenance known only at the edge (CLI).
#[derive(Debug, Clone, Default)]
pub struct Provenance {
    /// Git revision of the squall checkout, if known.
    pub git_revision: Option<String>,
    /// FNV-1a 64 hash of the study file's bytes (hex).
    pub study_hash: String,
    /// Study file path.
    pub study_path: String,
    /// Worker threads.
    pub threads: usize,
    /// Total wall time (s).
    pub wall_s: f64,
    /// Command line.
    pub command: String,
    /// Peak resident memory of the process (bytes), where the OS reports it.
    pub peak_memory_bytes: Option<u64>,
}

/// `run.json`.
pub fn run_info(r: &Results, p: &Provenance, files: &[String]) -> Value {
    let stages: Map<String, Value> = r.timings.iter().map(|(n, t)| (n.clone(), num(*t))).collect();
    let routes: Vec<Value> = r
        .controllers
        .iter()
        .zip(&r.routes)
        .map(|(c, route)| {
            json!({
                "controller": c.name,
                "backend": route.backend,
                "unsupported": route.unsupported,
                "handed_off": route.handed_off,
            })
        })
        .collect();
    json!({
        "schema": SCHEMA,
        "squall_version": env!("CARGO_PKG_VERSION"),
        "git_revision": p.git_revision,
        "study": r.study.name, "study_path": p.study_path, "study_hash_fnv1a64": p.study_hash,
        "seed": r.seed, "backend": r.backend, "backend_why": r.backend_why, "adapter": r.adapter,
        "precision": r.precision.as_str(), "routes": routes,
        "threads": p.threads, "wall_s": num(p.wall_s), "stages_s": stages,
        "samples": r.plan.samples(), "controllers": r.controllers.len(),
        "steps": r.study.sim.steps, "dt_s": r.study.sim.dt_s,
        "sample_steps": r.plan.sample_steps(),
        "command": p.command,
        "peak_memory_bytes": p.peak_memory_bytes,
        "files": files,
    })
}

/// FNV-1a 64-bit hash (hex) — provenance, not security.
pub fn fnv1a64(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The envelope in `summary.json`: axes, per controller the stable-cell count and ρ range,
/// and the bisection boundary (the cells themselves are in `envelope.csv`).
fn envelope_value(e: &crate::run::envelope::EnvelopeResult) -> Value {
    let controllers: Vec<Value> = e
        .controllers
        .iter()
        .enumerate()
        .map(|(ci, name)| {
            let (stable, (lo, hi)) = e.stable_and_range(ci);
            let mut v = json!({
                "name": name,
                "cells": e.rho[ci].len(),
                "stable_cells": stable,
                "rho_min": num(lo),
                "rho_max": num(hi),
            });
            if let Some(b) = &e.boundary {
                let c = &b.found[ci];
                v["boundary"] = json!({
                    "value": c.value().map_or(Value::Null, num),
                    "bracket": c.bracket.map(|(a, z)| json!([num(a), num(z)])),
                    "rho_lo": num(c.rho_lo), "rho_hi": num(c.rho_hi),
                    "evaluations": c.evaluations,
                });
            }
            v
        })
        .collect();
    json!({
        "axes": e.axes.iter().map(|(n, v)| json!({"parameter": n, "lo": num(v[0]), "hi": num(v[v.len() - 1]), "points": v.len()})).collect::<Vec<_>>(),
        "boundary": e.boundary.as_ref().map(|b| json!({"parameter": b.parameter, "lo": num(b.lo), "hi": num(b.hi), "tolerance": num(b.tolerance)})),
        "controllers": controllers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_matches_published_vectors() {
        // FNV-1a 64 test vectors: "" → cbf29ce484222325, "a" → af63dc4c8601ec8c.
        assert_eq!(fnv1a64(b""), "cbf29ce484222325");
        assert_eq!(fnv1a64(b"a"), "af63dc4c8601ec8c");
    }

    #[test]
    fn non_finite_numbers_become_null() {
        assert_eq!(num(f64::NAN), Value::Null);
        assert_eq!(num(f64::INFINITY), Value::Null);
        assert_eq!(num(1.5), json!(1.5));
    }
}
