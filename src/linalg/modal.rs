//! A real block-diagonal (modal) similarity A = V Λ V⁻¹: Λ has small diagonal blocks — one
//! per real eigenvalue, one 2×2 per complex pair, and one block for each cluster of close
//! eigenvalues that cannot be split safely — and is exactly zero elsewhere.
//!
//! Method (Bavely & Stewart 1979; Golub & Van Loan §7.6.3): the real Schur form A = Z T Zᵀ
//! (`eig.rs`, the EISPACK `hqr2` updates), then, from the top-left, each leading diagonal
//! block T₁₁ is decoupled from the rest T₂₂ by the Sylvester equation T₁₁ X − X T₂₂ = −T₁₂ and the
//! similarity S = [I X; 0 I], so that S⁻¹ T S = diag(T₁₁, T₂₂). When ‖X‖ would exceed
//! [`MAX_COUPLING`] (T₁₁ and T₂₂ share or nearly share an eigenvalue, so splitting them
//! would make V ill-conditioned) the next diagonal block joins T₁₁ instead and the split is
//! tried again. The result is accepted only with a small reconstruction residual and a
//! bounded condition number of V ([`MAX_CONDITION`]); otherwise there is none, and a caller
//! keeps its dense matrix.

use nalgebra::DMatrix;

use super::eig::real_schur;

/// Largest ‖X‖_F of an accepted split (each split multiplies cond(V) by at most about
/// (1 + ‖X‖)²).
pub const MAX_COUPLING: f64 = 100.0;
/// Largest accepted ‖V‖_F ‖V⁻¹‖_F.
pub const MAX_CONDITION: f64 = 1e6;
/// Largest accepted ‖V Λ V⁻¹ − A‖_F / ‖A‖_F.
pub const MAX_RESIDUAL: f64 = 1e-12;

/// A = V Λ V⁻¹ with Λ block diagonal.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalForm {
    /// The basis V (columns: the modal coordinates' directions).
    pub v: DMatrix<f64>,
    /// V⁻¹.
    pub v_inv: DMatrix<f64>,
    /// Λ, exactly zero outside its diagonal blocks.
    pub lambda: DMatrix<f64>,
    /// The diagonal blocks' sizes, in order.
    pub blocks: Vec<usize>,
}

impl ModalForm {
    /// ‖V‖_F ‖V⁻¹‖_F (an upper bound of the 2-norm condition number).
    pub fn condition(&self) -> f64 {
        self.v.norm() * self.v_inv.norm()
    }
}

/// The modal form of `a`, or None where it cannot be trusted (see the module doc): a
/// non-finite or non-square matrix, a Schur form that did not converge, a basis worse
/// conditioned than [`MAX_CONDITION`] or a residual above [`MAX_RESIDUAL`].
pub fn modal_form(a: &DMatrix<f64>) -> Option<ModalForm> {
    let n = a.nrows();
    if n == 0 || !a.is_square() {
        return None;
    }
    let (z, mut t) = real_schur(a).ok()?;
    // Diagonal blocks of the Schur form: a nonzero subdiagonal joins two rows.
    let mut schur_blocks = Vec::new();
    let mut i = 0;
    while i < n {
        let size = if i + 1 < n && t[(i + 1, i)] != 0.0 { 2 } else { 1 };
        schur_blocks.push(size);
        i += size;
    }
    let mut v = z.clone();
    let mut v_inv = z.transpose();
    let mut blocks = Vec::new();
    let (mut start, mut next) = (0, 0);
    while start < n {
        let mut end = start;
        loop {
            end += schur_blocks[next];
            next += 1;
            if end == n {
                break;
            }
            let t11 = t.view((start, start), (end - start, end - start)).into_owned();
            let t22 = t.view((end, end), (n - end, n - end)).into_owned();
            let c = -t.view((start, end), (end - start, n - end)).into_owned();
            let Some(x) = sylvester_quasi_triangular(&t11, &t22, &c) else { continue };
            if !(x.norm() <= MAX_COUPLING) {
                continue;
            }
            // V ← V S, V⁻¹ ← S⁻¹ V⁻¹, T ← S⁻¹ T S with S = I + E, E[start..end, end..n] = X.
            let v_left = v.columns(start, end - start).into_owned();
            let mut v_right = v.columns_mut(end, n - end);
            v_right += &v_left * &x;
            let w_right = v_inv.rows(end, n - end).into_owned();
            let mut w_left = v_inv.rows_mut(start, end - start);
            w_left -= &x * &w_right;
            break;
        }
        // The rows of the block are decoupled from everything after it (by the split above,
        // or because nothing follows), and from everything before it by the earlier splits.
        for i in start..end {
            for j in end..n {
                t[(i, j)] = 0.0;
            }
        }
        blocks.push(end - start);
        start = end;
    }
    let form = ModalForm { v, v_inv, lambda: t, blocks };
    let residual = (&form.v * &form.lambda * &form.v_inv - a).norm();
    let trusted = residual <= MAX_RESIDUAL * a.norm() && form.condition() <= MAX_CONDITION;
    trusted.then_some(form)
}

/// X with A X − X B = C for quasi-upper-triangular A (k × k) and B (m × m) (real Schur
/// forms: 1×1 and 2×2 diagonal blocks, a nonzero subdiagonal joining two rows), column block
/// by column block of B (Bartels–Stewart): for B's block J, (A ⊗ I − I ⊗ B_JJᵀ) acting on
/// X_J equals C_J + Σ_{I < J} X_I B_IJ, solved by LU. None when a block's system is singular
/// or the result is not finite.
fn sylvester_quasi_triangular(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let (k, m) = (a.nrows(), b.nrows());
    let mut x = DMatrix::zeros(k, m);
    let mut j = 0;
    while j < m {
        let size = if j + 1 < m && b[(j + 1, j)] != 0.0 { 2 } else { 1 };
        // Right-hand side for columns j..j+size: C_J + X[:, ..j] B[..j, J].
        let mut rhs = c.columns(j, size).into_owned();
        if j > 0 {
            rhs += x.columns(0, j) * b.view((0, j), (j, size));
        }
        // Unknowns stacked column after column: vec(X_J) (k·size).
        let mut sys = DMatrix::zeros(k * size, k * size);
        for q in 0..size {
            for p in 0..size {
                // Column block q of A X_J − X_J B_JJ: A x_q δ_pq − Σ_p x_p B_JJ[p, q].
                let bpq = b[(j + p, j + q)];
                for r in 0..k {
                    if p == q {
                        for s in 0..k {
                            sys[(q * k + r, p * k + s)] = a[(r, s)];
                        }
                    }
                    sys[(q * k + r, p * k + r)] -= bpq;
                }
            }
        }
        let vec_rhs = DMatrix::from_column_slice(k * size, 1, rhs.as_slice());
        let sol = sys.lu().solve(&vec_rhs)?;
        if !sol.iter().all(|v| v.is_finite()) {
            return None;
        }
        for q in 0..size {
            for r in 0..k {
                x[(r, j + q)] = sol[(q * k + r, 0)];
            }
        }
        j += size;
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pseudo_random(seed: u64, n: usize) -> DMatrix<f64> {
        let mut s = seed;
        DMatrix::from_fn(n, n, |_, _| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        })
    }

    /// Off-block entries of Λ are exactly zero, blocks tile the matrix, and V Λ V⁻¹ = A.
    fn check(a: &DMatrix<f64>, f: &ModalForm) {
        let n = a.nrows();
        assert_eq!(f.blocks.iter().sum::<usize>(), n);
        let mut block_of = Vec::new();
        for (b, &size) in f.blocks.iter().enumerate() {
            block_of.extend(std::iter::repeat_n(b, size));
        }
        for i in 0..n {
            for j in 0..n {
                if block_of[i] != block_of[j] {
                    let v = f.lambda[(i, j)];
                    assert!(v == 0.0, "Λ[{i}, {j}] = {v} outside the blocks");
                }
            }
        }
        let residual = (&f.v * &f.lambda * &f.v_inv - a).norm() / a.norm();
        assert!(residual <= 1e-12, "residual {residual:e}");
        let identity = (&f.v * &f.v_inv - DMatrix::identity(n, n)).norm();
        assert!(identity <= 1e-10, "V V⁻¹ − I: {identity:e}");
    }

    #[test]
    fn a_generic_matrix_splits_into_one_and_two_by_two_blocks() {
        for seed in 1..6 {
            let a = pseudo_random(seed, 12);
            let f = modal_form(&a).expect("a random matrix has a well-conditioned modal form");
            check(&a, &f);
            assert!(f.blocks.iter().all(|&s| s <= 2), "blocks {:?}", f.blocks);
            // Each block's eigenvalues are eigenvalues of A: the traces add up.
            let trace: f64 = f.lambda.diagonal().sum();
            assert!((trace - a.trace()).abs() <= 1e-12 * a.norm());
        }
    }

    /// `d` mixed by a fixed well-conditioned basis.
    fn mixed(d: DMatrix<f64>) -> DMatrix<f64> {
        let n = d.nrows();
        let basis = DMatrix::identity(n, n) + pseudo_random(7, n) * 0.3;
        let inv = basis.clone().try_inverse().expect("an invertible basis");
        &basis * d * inv
    }

    #[test]
    fn a_jordan_block_is_kept_whole_and_a_semisimple_twin_splits_off() {
        // diag(J₃(0.5), 0.5, 0.9, rotation): J₃ cannot be split (its computed eigenvalues
        // differ by about ε^(1/3), with an O(1) coupling); the semisimple 0.5 beside it can.
        let mut d = DMatrix::zeros(7, 7);
        for i in 0..4 {
            d[(i, i)] = 0.5;
        }
        d[(0, 1)] = 1.0;
        d[(1, 2)] = 1.0;
        d[(4, 4)] = 0.9;
        d[(5, 5)] = 0.3;
        d[(5, 6)] = 0.4;
        d[(6, 5)] = -0.4;
        d[(6, 6)] = 0.3;
        let a = mixed(d);
        let f = modal_form(&a).expect("the blocks are well separated");
        check(&a, &f);
        let mut sizes = f.blocks.clone();
        sizes.sort_unstable();
        assert_eq!(sizes, [1, 1, 2, 3], "J₃ whole, 0.5, 0.9 and the rotation: {:?}", f.blocks);
    }

    #[test]
    fn close_eigenvalues_share_a_block() {
        // 0.97 and 0.97 + 1e-9 with an O(1) coupling: a split would need ‖X‖ ≈ 1e9.
        let mut d = DMatrix::zeros(4, 4);
        d[(0, 0)] = 0.97;
        d[(0, 1)] = 1.0;
        d[(1, 1)] = 0.97 + 1e-9;
        d[(2, 2)] = 0.2;
        d[(3, 3)] = -0.4;
        let a = mixed(d);
        let f = modal_form(&a).expect("well separated from the rest");
        check(&a, &f);
        let mut sizes = f.blocks.clone();
        sizes.sort_unstable();
        assert_eq!(sizes, [1, 1, 2], "{:?}", f.blocks);
    }

    #[test]
    fn non_finite_or_empty_input_has_no_modal_form() {
        let mut a = pseudo_random(3, 4);
        a[(1, 2)] = f64::NAN;
        assert!(modal_form(&a).is_none());
        assert!(modal_form(&DMatrix::zeros(0, 0)).is_none());
    }
}
