//! Stability envelopes: the exact spectral radius ρ of every controller's linear loop (the
//! unconstrained law of a QP controller, limiters ignored; the monodromy over one controller
//! period, transport delay included) on a grid over one or two plant parameters, and the
//! boundary ρ = 1 along one parameter by bisection. The other parameters stay nominal and
//! the controllers keep their nominal designs (the plant changes, the laws do not), as for
//! `acts_on = "plant"` uncertainty. Nothing here simulates: the envelope is the linear
//! stability verdict, the same ρ that samples.csv reports per sample.

use std::sync::Arc;

use rayon::prelude::*;

use super::plan::make_variant;
use crate::control::Controller;
use crate::sim::stability;
use crate::study::Study;

/// The envelope of a study.
#[derive(Debug, Clone)]
pub struct EnvelopeResult {
    /// Axis names and grid values.
    pub axes: Vec<(String, Vec<f64>)>,
    /// Controller names, in study order.
    pub controllers: Vec<String>,
    /// Per controller, ρ per cell, row-major over the axes (the first axis fastest).
    pub rho: Vec<Vec<f64>>,
    /// The boundary search along one parameter, if asked.
    pub boundary: Option<BoundaryResult>,
}

/// Where ρ crosses 1 along one parameter, per controller.
#[derive(Debug, Clone)]
pub struct BoundaryResult {
    /// Parameter name.
    pub parameter: String,
    /// Search interval and tolerance.
    pub lo: f64,
    /// Search interval.
    pub hi: f64,
    /// Bracket width at which the search stops.
    pub tolerance: f64,
    /// Per controller: ρ at lo and hi, and the crossing bracket (None when ρ − 1 has the same
    /// sign at both ends: stable or unstable throughout, as far as the ends tell).
    pub found: Vec<Crossing>,
}

/// One controller's boundary.
#[derive(Debug, Clone, Copy)]
pub struct Crossing {
    /// ρ at the interval's lower end.
    pub rho_lo: f64,
    /// ρ at the upper end.
    pub rho_hi: f64,
    /// Final bracket [a, b] (a < b) containing the crossing, a on the side of `lo`.
    pub bracket: Option<(f64, f64)>,
    /// Spectral-radius evaluations made.
    pub evaluations: usize,
}

impl EnvelopeResult {
    /// The axis values of cell `cell` (the first axis fastest).
    pub fn cell_values(&self, cell: usize) -> Vec<f64> {
        let mut rest = cell;
        self.axes
            .iter()
            .map(|(_, values)| {
                let v = values[rest % values.len()];
                rest /= values.len();
                v
            })
            .collect()
    }

    /// Controller `ci`'s stable cells (ρ < 1) and its finite ρ range.
    pub fn stable_and_range(&self, ci: usize) -> (usize, (f64, f64)) {
        let rho = &self.rho[ci];
        let stable = rho.iter().filter(|&&v| v < 1.0).count();
        let range = rho
            .iter()
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        (stable, range)
    }
}

impl Crossing {
    /// The boundary estimate: the bracket's midpoint.
    pub fn value(&self) -> Option<f64> {
        self.bracket.map(|(a, b)| 0.5 * (a + b))
    }
}

/// ρ of each of `designs` on the plant at the study's nominal parameters with `set` applied
/// (the plant built once for all of them).
fn rho_at(
    study: &Study,
    designs: &[Arc<Controller>],
    set: &[(usize, f64)],
) -> Result<Vec<f64>, crate::Error> {
    let mut params = study.nominal.clone();
    for &(p, v) in set {
        params[p] = v;
    }
    let variant = make_variant(study, params, designs.to_vec())?;
    Ok(designs
        .iter()
        .map(|d| stability::spectral_radius(&variant, d, study.sim.delay_steps))
        .collect())
}

/// Computes the study's envelope for `designs` (nominal, one per controller of `names`);
/// `None` when the study asks for none.
pub fn envelope(
    study: &Study,
    names: &[String],
    designs: &[Arc<Controller>],
) -> Result<Option<EnvelopeResult>, crate::Error> {
    let Some(spec) = &study.envelope else { return Ok(None) };
    let counts: Vec<usize> = spec.axes.iter().map(|a| a.values.len()).collect();
    let cells: usize = counts.iter().product();
    let cell_set = |cell: usize| -> Vec<(usize, f64)> {
        let mut rest = cell;
        spec.axes
            .iter()
            .map(|a| {
                let i = rest % a.values.len();
                rest /= a.values.len();
                (a.param, a.values[i])
            })
            .collect()
    };
    // Per cell all controllers (one plant build), then transposed to per controller.
    let per_cell = (0..cells)
        .into_par_iter()
        .map(|c| rho_at(study, designs, &cell_set(c)))
        .collect::<Result<Vec<Vec<f64>>, _>>()?;
    let rho = (0..designs.len()).map(|d| per_cell.iter().map(|r| r[d]).collect()).collect();
    let boundary = match &spec.boundary {
        None => None,
        Some((p, name, lo, hi, tol)) => {
            let found = designs
                .par_iter()
                .map(|d| {
                    let one = std::slice::from_ref(d);
                    bisect(|v| Ok(rho_at(study, one, &[(*p, v)])?[0]), *lo, *hi, *tol)
                })
                .collect::<Result<Vec<_>, _>>()?;
            Some(BoundaryResult {
                parameter: name.clone(),
                lo: *lo,
                hi: *hi,
                tolerance: *tol,
                found,
            })
        }
    };
    Ok(Some(EnvelopeResult {
        axes: spec.axes.iter().map(|a| (a.name.clone(), a.values.clone())).collect(),
        controllers: names.to_vec(),
        rho,
        boundary,
    }))
}

/// Bisection of ρ(v) − 1 on [lo, hi] to a bracket of width `tol`. A non-finite ρ counts as
/// unstable (the eigenvalue solver failed or the loop blew up).
pub fn bisect(
    mut rho: impl FnMut(f64) -> Result<f64, crate::Error>,
    lo: f64,
    hi: f64,
    tol: f64,
) -> Result<Crossing, crate::Error> {
    let stable = |r: f64| r < 1.0;
    let (rho_lo, rho_hi) = (rho(lo)?, rho(hi)?);
    let mut evaluations = 2;
    if stable(rho_lo) == stable(rho_hi) {
        return Ok(Crossing { rho_lo, rho_hi, bracket: None, evaluations });
    }
    let side_lo = stable(rho_lo);
    let (mut a, mut b) = (lo, hi);
    while b - a > tol {
        let m = 0.5 * (a + b);
        let r = rho(m)?;
        evaluations += 1;
        if stable(r) == side_lo {
            a = m;
        } else {
            b = m;
        }
    }
    Ok(Crossing { rho_lo, rho_hi, bracket: Some((a, b)), evaluations })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bisection_brackets_the_crossing_to_the_tolerance() {
        // ρ(v) = 0.5 + v: crosses 1 at v = 0.5.
        let c = bisect(|v| Ok(0.5 + v), 0.0, 2.0, 1e-3).expect("bisect");
        let (a, b) = c.bracket.expect("crossing");
        assert!(b - a <= 1e-3 && a <= 0.5 && 0.5 <= b, "{a} {b}");
        assert!(c.rho_lo < 1.0 && c.rho_hi > 1.0);
        // Decreasing ρ: the bracket's first end stays on the side of lo (unstable there).
        let c = bisect(|v| Ok(2.0 - v), 0.0, 2.0, 1e-3).expect("bisect");
        let (a, b) = c.bracket.expect("crossing");
        assert!(a <= 1.0 && 1.0 <= b && 2.0 - a >= 1.0, "{a} {b}");
        // No sign change: no bracket.
        let c = bisect(|_| Ok(0.9), 0.0, 2.0, 1e-3).expect("bisect");
        assert!(c.bracket.is_none() && c.evaluations == 2);
        // NaN counts as unstable.
        let c =
            bisect(|v| Ok(if v > 1.0 { f64::NAN } else { 0.5 }), 0.0, 2.0, 1e-3).expect("bisect");
        let (a, b) = c.bracket.expect("crossing");
        assert!(a <= 1.0 && b >= 1.0 && b - a <= 1e-3);
    }
}
