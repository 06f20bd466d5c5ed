//! Control laws as evaluated in the loop: the parameter vector θ, and the `Affine` and `Qp`
//! laws that map it to a command. Building these is `lqr`/`mpc`'s job; running `Qp` laws
//! (Clarabel) is `sim::qp`'s.
//!
//! θ = [x̂ (nx); x_ref (nx); w (nw); u_prev (nu)]: the state estimate, the state reference,
//! the measured disturbance/reference channels, and the law's previous command. Every law
//! sees the same θ, so the step functions of every backend build it one way.

use nalgebra::{DMatrix, DVector};

/// Where each block of θ sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThetaLayout {
    /// Number of states of the internal model.
    pub nx: usize,
    /// Number of disturbance channels.
    pub nw: usize,
    /// Number of control inputs.
    pub nu: usize,
}

impl ThetaLayout {
    /// Length of θ.
    pub fn len(&self) -> usize {
        2 * self.nx + self.nw + self.nu
    }
    /// Whether θ is empty (never, for a real model).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Offset of x̂.
    pub fn x(&self) -> usize {
        0
    }
    /// Offset of x_ref.
    pub fn x_ref(&self) -> usize {
        self.nx
    }
    /// Offset of w.
    pub fn w(&self) -> usize {
        2 * self.nx
    }
    /// Offset of u_prev.
    pub fn u_prev(&self) -> usize {
        2 * self.nx + self.nw
    }
    /// The selection matrix picking a block of `rows` entries at `offset` out of θ.
    pub fn selector(&self, offset: usize, rows: usize) -> DMatrix<f64> {
        let mut s = DMatrix::zeros(rows, self.len());
        for i in 0..rows {
            s[(i, offset + i)] = 1.0;
        }
        s
    }
}

/// u = K θ + k0.
#[derive(Debug, Clone, PartialEq)]
pub struct AffineLaw {
    /// Gain on θ (nu × nθ).
    pub k: DMatrix<f64>,
    /// Constant term (nu).
    pub k0: DVector<f64>,
}

/// Condensed MPC QP: minimise ½ mᵀ H m + mᵀ (F θ) subject to G m ≤ w + S θ; the command is
/// the first `nu` entries of m.
#[derive(Debug, Clone, PartialEq)]
pub struct QpLaw {
    /// Hessian (nm × nm), symmetric positive definite.
    pub h: DMatrix<f64>,
    /// Linear term per θ (nm × nθ).
    pub f: DMatrix<f64>,
    /// Constraint matrix (nc × nm).
    pub g: DMatrix<f64>,
    /// Constraint bound (nc).
    pub w: DVector<f64>,
    /// Constraint bound per θ (nc × nθ).
    pub s: DMatrix<f64>,
    /// Number of control inputs (the first `nu` decision variables are applied).
    pub nu: usize,
    /// The unconstrained solution as an affine law (what the QP returns when no constraint
    /// is active); used for the linear stability margin and as a cross-check.
    pub unconstrained: AffineLaw,
}

/// A law: what maps θ to a command.
#[derive(Debug, Clone, PartialEq)]
pub enum Law {
    /// u = 0 (open loop).
    Zero,
    /// An affine law (LQR, LQG, unconstrained MPC).
    Affine(AffineLaw),
    /// A constrained MPC solved online.
    Qp(QpLaw),
}

impl Law {
    /// The affine law that governs the loop when no constraint is active (None for `Zero`
    /// means u = 0, which is affine too; returned as a zero gain).
    pub fn linear_part(&self, layout: ThetaLayout) -> AffineLaw {
        match self {
            Law::Zero => AffineLaw {
                k: DMatrix::zeros(layout.nu, layout.len()),
                k0: DVector::zeros(layout.nu),
            },
            Law::Affine(a) => a.clone(),
            Law::Qp(q) => q.unconstrained.clone(),
        }
    }
}
