//! Control laws as evaluated in the loop: the parameter vector θ, and the `Affine` and `Qp`
//! laws that map it to a command. Building these is `lqr`/`mpc`'s job; running `Qp` laws
//! (Clarabel) is `sim::qp`'s.
//!
//! θ = [x̂ (nx); x_ref (nx); w (nw); u_prev (nu); preview (P·nw); committed (du·nu)]: the
//! state estimate, the state reference, the measured disturbance/reference channels, the
//! law's previous command, then two blocks only an MPC with gust preview or delay
//! compensation has (empty otherwise): the disturbance w(k+1) … w(k+P) the preview knows
//! (zero beyond a gust station's lead, see `sim::cpu::closed_loop`), and the du moves already
//! committed for the plant's next du periods. Every law of a layout sees the same θ, so the
//! step functions of every backend build it one way.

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
    /// Future controller periods of w in the preview block (0: no preview).
    pub preview: usize,
    /// Committed moves du (0: no delay compensation). A law with du > 0 is solved every du
    /// periods and returns du moves, applied one per period.
    pub committed: usize,
}

impl ThetaLayout {
    /// The layout of a law without preview or committed moves.
    pub fn plain(nx: usize, nw: usize, nu: usize) -> Self {
        ThetaLayout { nx, nw, nu, preview: 0, committed: 0 }
    }
    /// Length of θ.
    pub fn len(&self) -> usize {
        2 * self.nx + self.nw + self.nu + self.preview * self.nw + self.committed * self.nu
    }
    /// Moves the law returns per solve (max(du, 1)).
    pub fn moves(&self) -> usize {
        self.committed.max(1)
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
    /// Offset of the preview block (w(k+1) first, channel-major within a period).
    pub fn preview_at(&self) -> usize {
        2 * self.nx + self.nw + self.nu
    }
    /// Offset of the committed moves (the oldest first).
    pub fn committed_at(&self) -> usize {
        self.preview_at() + self.preview * self.nw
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

/// u = K θ + k0 (K has moves × nu rows for a law with committed moves: the moves of the
/// next du periods, in order).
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
    /// Decision variables applied per solve: the first moves × inputs entries of m (the
    /// number of control inputs for a law without delay compensation).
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
                k: DMatrix::zeros(layout.moves() * layout.nu, layout.len()),
                k0: DVector::zeros(layout.moves() * layout.nu),
            },
            Law::Affine(a) => a.clone(),
            Law::Qp(q) => q.unconstrained.clone(),
        }
    }
}
