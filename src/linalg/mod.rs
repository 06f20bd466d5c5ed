//! Dense `f64` linear algebra for squall's control-law analysis: matrix exponential,
//! zero-order-hold discretisation, discrete and continuous algebraic Riccati equations (and the
//! LQR gains built on them), the discrete Lyapunov (Stein) equation, eigenvalues and
//! non-negative least squares (the multipliers of a degenerate QP active set).
//!
//! Everything works on `nalgebra::DMatrix<f64>` and is sized for the plant models squall
//! analyses (n up to a few hundred, typically 1..=60 states). One algorithm lives in each file:
//!
//! | file           | owns                                                            |
//! |----------------|-----------------------------------------------------------------|
//! | `expm.rs`      | [`expm`]: Higham (2005) Padé scaling and squaring               |
//! | `zoh.rs`       | [`zoh`], [`zoh_sum`]: exact zero-order-hold discretisation      |
//! | `dare.rs`      | [`dare`], [`dlqr_gain`]: structure-preserving doubling (SDA)    |
//! | `care.rs`      | [`care`], [`lqr_gain`]: Cayley transform + SDA                  |
//! | `lyapunov.rs`  | [`dlyap`]: Smith doubling for `A X Aᵀ − X + Q = 0`              |
//! | `eig.rs`       | [`eigenvalues`], [`try_eigenvalues`], [`spectral_radius`]       |
//! | `modal.rs`     | [`modal_form`]: real block-diagonal similarity (Bavely–Stewart) |
//! | `nnls.rs`      | [`nnls`]: Lawson–Hanson non-negative least squares              |
//! | `checks.rs`    | input validation and PBH diagnostics shared by the solvers      |
//!
//! The solvers never panic on numerical trouble: Riccati and Lyapunov solvers return a
//! [`LinalgError`], and the infallible-looking functions ([`expm`], [`eigenvalues`],
//! [`spectral_radius`]) return NaN where no answer can be computed, as documented on each.
//! Shape mismatches passed to the infallible functions are programming errors and panic with a
//! message (documented under `# Panics`).
//!
//! ```
//! use nalgebra::DMatrix;
//! use squall::linalg::{dlqr_gain, spectral_radius, zoh};
//!
//! // Double integrator sampled at 100 Hz, discrete LQR.
//! let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
//! let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
//! let (ad, bd) = zoh(&a, &b, 0.01);
//! let (k, _x) = dlqr_gain(&ad, &bd, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1))?;
//! assert!(spectral_radius(&(&ad - &bd * &k)) < 1.0);
//! # Ok::<(), squall::linalg::LinalgError>(())
//! ```

mod care;
mod checks;
mod dare;
mod eig;
mod expm;
mod lyapunov;
pub mod modal;
mod nnls;
mod zoh;

pub use care::{care, lqr_gain};
#[cfg(test)]
pub(crate) use checks::weakest_pbh_mode;
pub(crate) use checks::{fmt_eig, uncontrollable_mode};
pub use dare::{dare, dlqr_gain};
pub use eig::{eigenvalues, spectral_radius, try_eigenvalues};
pub use expm::expm;
pub use lyapunov::dlyap;
pub use modal::{ModalForm, modal_form};
pub use nnls::nnls;
pub use zoh::{zoh, zoh_sum};

use nalgebra::DMatrix;

/// Why a linear-algebra routine could not produce an answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinalgError {
    /// The equation has no stabilising solution: an unstable mode is uncontrollable, the
    /// Hamiltonian / symplectic pencil has eigenvalues on the stability boundary, an input
    /// contains NaN or infinity, or (for [`dlyap`]) `A` is not Schur-stable. `detail` says
    /// which.
    #[error("{what}: no stabilising solution: {detail}")]
    NoStabilisingSolution {
        /// The routine that failed.
        what: &'static str,
        /// Human-readable reason.
        detail: String,
    },
    /// A matrix that must be invertible (or positive definite) is not.
    #[error("{what} is singular (or not positive definite)")]
    Singular {
        /// The matrix that was singular.
        what: &'static str,
    },
    /// An iteration did not reach the required accuracy, or (Riccati solvers) a solution exists
    /// by the structural tests but none could be computed to the acceptance residual.
    #[error("{what} did not converge after {iterations} iterations (residual {residual:e})")]
    NotConverged {
        /// The routine that failed.
        what: &'static str,
        /// Iterations performed.
        iterations: usize,
        /// Last relative residual (or NaN where none was defined).
        residual: f64,
    },
    /// The data span so many orders of magnitude that the iteration's intermediate products
    /// overflow (or would, so that a structural diagnosis cannot be trusted): e.g. `B R⁻¹ Bᵀ`
    /// is not finite. `detail` names the largest entries; rescaling the model's states or
    /// inputs (other units) or the weights is the remedy.
    #[error("{what}: the problem is too badly scaled for the Riccati solver: {detail}")]
    BadlyScaled {
        /// The routine that failed.
        what: &'static str,
        /// Which data are out of scale, and by how much.
        detail: String,
    },
    /// Inputs of incompatible shapes, or violating a structural requirement (e.g. `Q` not
    /// symmetric).
    #[error("{what}: bad input: {detail}")]
    Dimension {
        /// The routine or argument at fault.
        what: &'static str,
        /// Human-readable description of the mismatch.
        detail: String,
    },
}

/// Solves `A X = B` by LU decomposition with partial pivoting.
///
/// Returns `None` if `A` is not square, the row counts differ, `A` is exactly singular, or the
/// result is not finite (which is how near-singularity shows up in floating point).
pub fn solve(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if !a.is_square() || a.nrows() != b.nrows() {
        return None;
    }
    let x = a.clone().lu().solve(b)?;
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// `(M + Mᵀ) / 2`: removes the round-off asymmetry that accumulates in iterations whose exact
/// iterates are symmetric, so it cannot grow.
pub(crate) fn symmetrise(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Whether every entry is finite.
pub(crate) fn all_finite(m: &DMatrix<f64>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// Induced 1-norm (maximum absolute column sum).
pub(crate) fn norm1(m: &DMatrix<f64>) -> f64 {
    m.column_iter().map(|c| c.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solve_small_system() {
        // [[2, 1], [1, 3]] x = [3, 5]  =>  x = [0.8, 1.4] (Cramer: det 5, x1 = (9-5)/5, x2 = 7/5).
        let a = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 3.0]);
        let b = DMatrix::from_row_slice(2, 1, &[3.0, 5.0]);
        let x = solve(&a, &b).expect("nonsingular");
        assert!((x[(0, 0)] - 0.8).abs() < 1e-15);
        assert!((x[(1, 0)] - 1.4).abs() < 1e-15);
    }

    #[test]
    fn solve_rejects_singular_and_bad_shapes() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        let b = DMatrix::from_row_slice(2, 1, &[1.0, 1.0]);
        assert!(solve(&a, &b).is_none());
        assert!(solve(&DMatrix::zeros(2, 3), &b).is_none());
        assert!(solve(&DMatrix::identity(3, 3), &b).is_none());
    }

    #[test]
    fn errors_display() {
        let e = LinalgError::NotConverged { what: "dare", iterations: 3, residual: 1e-3 };
        assert!(e.to_string().contains("dare did not converge after 3 iterations"));
    }
}
