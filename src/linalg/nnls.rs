//! Non-negative least squares, min ‖E λ − d‖₂ subject to λ ≥ 0, by the active-set method of
//! Lawson and Hanson (1974, *Solving Least Squares Problems*, ch. 23, algorithm NNLS).
//!
//! Sized for the multipliers of a QP's active constraints (a few to a few dozen columns): each
//! passive-set least-squares problem is solved by an SVD, so a rank-deficient passive set (the
//! dependent active rows of a primal-degenerate QP) still gives an answer instead of a division
//! by a tiny pivot.

use nalgebra::{DMatrix, DVector};

/// Solves min ‖E λ − d‖₂ subject to λ ≥ 0.
///
/// Returns `None` when an input is not finite, the shapes disagree or the iteration cap
/// (3 · columns + 10 passive-set changes, Lawson–Hanson's own safeguard) is reached; the
/// caller decides what a residual is good enough (this routine does not judge it).
#[allow(non_snake_case, reason = "E is the matrix of the least-squares problem")]
pub fn nnls(E: &DMatrix<f64>, d: &DVector<f64>) -> Option<DVector<f64>> {
    let (rows, cols) = E.shape();
    if d.len() != rows || !E.iter().chain(d.iter()).all(|v| v.is_finite()) {
        return None;
    }
    let mut lambda = DVector::zeros(cols);
    if cols == 0 {
        return Some(lambda);
    }
    // Lawson–Hanson's stopping tolerance on the gradient: rounding of Eᵀ(d − Eλ).
    let scale = E.iter().fold(0.0f64, |m, v| m.max(v.abs())) * d.amax().max(1.0);
    let tol = 10.0 * f64::EPSILON * scale * rows.max(cols) as f64;
    let mut passive = vec![false; cols];
    let max_iter = 3 * cols + 10;
    let mut iterations = 0;
    loop {
        let gradient = E.tr_mul(&(d - E * &lambda));
        let entering = (0..cols)
            .filter(|&j| !passive[j] && gradient[j] > tol)
            .max_by(|&a, &b| gradient[a].total_cmp(&gradient[b]));
        let Some(t) = entering else { return Some(lambda) };
        passive[t] = true;
        loop {
            iterations += 1;
            if iterations > max_iter {
                return None;
            }
            let s = passive_solution(E, d, &passive)?;
            if (0..cols).all(|j| !passive[j] || s[j] > 0.0) {
                lambda = s;
                break;
            }
            // Step from λ towards s as far as feasibility allows, then release the passive
            // entries that reached zero.
            let alpha = (0..cols)
                .filter(|&j| passive[j] && s[j] <= 0.0)
                .map(|j| lambda[j] / (lambda[j] - s[j]))
                .fold(f64::INFINITY, f64::min);
            for j in 0..cols {
                lambda[j] += alpha * (s[j] - lambda[j]);
                if passive[j] && lambda[j] <= tol {
                    passive[j] = false;
                    lambda[j] = 0.0;
                }
            }
        }
    }
}

/// The unconstrained least-squares solution on the passive columns (zero elsewhere).
#[allow(non_snake_case, reason = "E is the matrix of the least-squares problem")]
fn passive_solution(E: &DMatrix<f64>, d: &DVector<f64>, passive: &[bool]) -> Option<DVector<f64>> {
    let idx: Vec<usize> = (0..passive.len()).filter(|&j| passive[j]).collect();
    let sub = E.select_columns(&idx);
    // Singular values below rounding of the largest are treated as zero: the minimum-norm
    // solution on a dependent passive set.
    let svd = sub.svd(true, true);
    let eps = svd.singular_values.amax() * f64::EPSILON * E.nrows().max(idx.len()) as f64;
    let x = svd.solve(d, eps).ok()?;
    let mut s = DVector::zeros(passive.len());
    for (k, &j) in idx.iter().enumerate() {
        s[j] = x[k];
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nnls_clips_the_negative_component() {
        // E = I: the least-squares solution is d itself; λ ≥ 0 clips its negative entry to 0.
        let e = DMatrix::identity(3, 3);
        let d = DVector::from_vec(vec![1.0, -2.0, 0.5]);
        let l = nnls(&e, &d).expect("nnls");
        assert!((l - DVector::from_vec(vec![1.0, 0.0, 0.5])).amax() < 1e-15);
    }

    #[test]
    fn nnls_finds_the_cone_combination_with_dependent_columns() {
        // Three generators of the plane's first quadrant, (1,0), (0,1), (1,1); d = (1, 2) lies
        // in the cone, so the residual is zero although the columns are dependent.
        let e = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 1.0, 0.0, 1.0, 1.0]);
        let d = DVector::from_vec(vec![1.0, 2.0]);
        let l = nnls(&e, &d).expect("nnls");
        assert!(l.iter().all(|v| *v >= 0.0));
        assert!((&e * &l - &d).amax() < 1e-14, "residual {}", (&e * &l - &d).amax());
    }

    #[test]
    fn nnls_projects_onto_the_cone_when_d_lies_outside() {
        // Cone of (1,0) and (1,1); d = (0, 1) is outside: the nearest cone point is the
        // projection onto the ray (1,1), ½(1,1), with λ = (0, ½).
        let e = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let d = DVector::from_vec(vec![0.0, 1.0]);
        let l = nnls(&e, &d).expect("nnls");
        assert!((l - DVector::from_vec(vec![0.0, 0.5])).amax() < 1e-15);
    }
}
