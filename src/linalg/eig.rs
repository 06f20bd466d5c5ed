//! Eigenvalues of a general real matrix and its spectral radius.
//!
//! Pipeline: the eigenvalues a permutation isolates are split off ([`isolate`], the first step
//! of LAPACK `dgebal`) → diagonal balancing of the rest by powers of two (Parlett–Reinsch) →
//! orthogonal Hessenberg reduction (Householder, EISPACK `orthes`) → Francis implicit
//! double-shift QR on the Hessenberg matrix (the EISPACK `hqr` algorithm, with its
//! exceptional shifts). Balancing matters for flight-dynamics models, whose entries span many
//! orders of magnitude: it reduces ‖A‖ without changing eigenvalues, and the QR errors scale
//! with ‖A‖. The last three run in the widest ISA flavour the CPU has ([`crate::simd`]; the
//! same bits in every flavour): with the loop monodromy they took a fifth of
//! `gla_monte_carlo`'s time in f32 before (perf), as every sample's loop has its spectral
//! radius computed.
//!
//! nalgebra's own `Schur` is not used because it has no exceptional shifts, so it can cycle on
//! matrices such as permutations; here every loop has an explicit iteration cap, so the routines
//! never hang and never panic (failure shows up as an error or as NaN).

use std::cmp::Ordering;

use nalgebra::{DMatrix, Hessenberg};

use super::{LinalgError, all_finite};
use crate::simd::{Isa, isa_flavours, run_isa};

/// Eigenvalues of a square matrix as `(re, im)` pairs, in a deterministic order: descending
/// modulus, then descending real part, then descending imaginary part (so a complex-conjugate
/// pair appears as `(re, +im)` followed by `(re, −im)`).
///
/// Errors: [`LinalgError::Dimension`] if `A` is not square; [`LinalgError::NotConverged`] if
/// `A` contains NaN/infinity (reported with 0 iterations) or the QR iteration exceeds its
/// cap of 30·max(n, 10) iterations (which does not happen in practice for finite input).
pub fn try_eigenvalues(a: &DMatrix<f64>) -> Result<Vec<(f64, f64)>, LinalgError> {
    let mut eigs = unsorted_eigenvalues(a)?;
    sort_eigenvalues(&mut eigs);
    Ok(eigs)
}

/// [`try_eigenvalues`] in the order the QR iteration finds them.
fn unsorted_eigenvalues(a: &DMatrix<f64>) -> Result<Vec<(f64, f64)>, LinalgError> {
    if !a.is_square() {
        return Err(LinalgError::Dimension {
            what: "eigenvalues",
            detail: format!("matrix must be square, got {}x{}", a.nrows(), a.ncols()),
        });
    }
    let n = a.nrows();
    if n == 0 {
        return Ok(Vec::new());
    }
    if !all_finite(a) {
        return Err(LinalgError::NotConverged {
            what: "eigenvalues (input contains NaN or infinity)",
            iterations: 0,
            residual: f64::NAN,
        });
    }
    let (mut out, rest) = isolate(a);
    let k = rest.len();
    if k == 0 {
        return Ok(out);
    }
    let mut job =
        EigenJob { m: DMatrix::from_fn(k, k, |i, j| a[(rest[i], rest[j])]), found: Err(0) };
    run_isa(Isa::best(), &eigen_flavours::kernels(), &mut job);
    let found = job.found.map_err(|iterations| LinalgError::NotConverged {
        what: "eigenvalues (Hessenberg QR)",
        iterations,
        residual: f64::NAN,
    })?;
    out.extend(found);
    Ok(out)
}

/// The matrix whose eigenvalues [`eigen_pipeline`] finds (destroyed), and its result.
struct EigenJob {
    m: DMatrix<f64>,
    found: Result<Vec<(f64, f64)>, usize>,
}

/// Balancing, Hessenberg reduction and QR of `job.m`, compiled into each ISA flavour.
#[inline(always)]
fn eigen_pipeline(job: &mut EigenJob) {
    balance(&mut job.m);
    if job.m.nrows() > 2 {
        hessenberg(&mut job.m);
    }
    job.found = hqr(&mut job.m, None);
}

isa_flavours!(eigen_flavours, EigenJob, eigen_pipeline);

/// In-place reduction of a square matrix to upper Hessenberg form H = Qᵀ A Q by Householder
/// reflections (EISPACK `orthes`; below the subdiagonal the result is exactly 0). On the
/// column-major storage both halves of each reflection run down columns: the left half takes
/// a dot product per column (four partial sums, a fixed order in every ISA flavour), the
/// right half builds A v as a sum of columns (so each row's sum keeps column order).
#[inline(always)]
fn hessenberg(a: &mut DMatrix<f64>) {
    let n = a.nrows();
    let mut v = vec![0.0; n];
    let mut w = vec![0.0; n];
    for m in 1..n.saturating_sub(1) {
        let scale: f64 = (m..n).map(|i| a[(i, m - 1)].abs()).sum();
        if scale == 0.0 {
            continue;
        }
        let mut h = 0.0;
        for i in (m..n).rev() {
            v[i] = a[(i, m - 1)] / scale;
            h += v[i] * v[i];
        }
        let g = -sign(h.sqrt(), v[m]);
        h -= v[m] * g;
        v[m] -= g;
        let (vm, cols) = (&v[m..n], a.as_mut_slice());
        // Left: every column j ≥ m gets a_j −= (vᵀ a_j / h) v (columns before m are zero
        // below row m but for column m − 1, which becomes (…, scale·g, 0, …) below).
        for col in cols[m * n..].chunks_exact_mut(n) {
            let f = dot4(vm, &col[m..]) / h;
            for (c, &vi) in col[m..].iter_mut().zip(vm) {
                *c -= f * vi;
            }
        }
        // Right: every row gets a_i −= ((a_i · v) / h) vᵀ, with a_i · v summed over columns.
        w.fill(0.0);
        for (j, col) in cols.chunks_exact(n).enumerate().skip(m) {
            let vj = v[j];
            for (wi, &c) in w.iter_mut().zip(col) {
                *wi += c * vj;
            }
        }
        for wi in &mut w {
            *wi /= h;
        }
        for (j, col) in cols.chunks_exact_mut(n).enumerate().skip(m) {
            let vj = v[j];
            for (c, &wi) in col.iter_mut().zip(&w) {
                *c -= wi * vj;
            }
        }
        a[(m, m - 1)] = scale * g;
        for i in (m + 1)..n {
            a[(i, m - 1)] = 0.0;
        }
    }
}

/// x · y with four partial sums (element i into sum i mod 4, then (s0 + s1) + (s2 + s3)): a
/// fixed order, which vectorises in every ISA flavour with the same result.
#[inline(always)]
fn dot4(x: &[f64], y: &[f64]) -> f64 {
    let mut s = [0.0; 4];
    let (xc, yc) = (x.chunks_exact(4), y.chunks_exact(4));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (a, b) in xc.zip(yc) {
        for k in 0..4 {
            s[k] += a[k] * b[k];
        }
    }
    for (k, (a, b)) in xr.iter().zip(yr).enumerate() {
        s[k] += a * b;
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// The eigenvalues a permutation isolates (the first step of EISPACK `balanc`, LAPACK
/// `dgebal`), and the indices of the rest, in order. A row j whose entries off the diagonal
/// are exactly 0 over the indices left, or such a column, makes the matrix over those indices
/// block triangular once j is moved to the end (the front): a_jj is an eigenvalue, exactly,
/// and the others are the eigenvalues of the matrix over the indices without j. The loop
/// monodromies of the `transport_gla` laws so lose 6 of their 82–94 states (counted on
/// `gla_monte_carlo`'s nominal plant) before the Hessenberg QR, whose cost grows as n³.
#[allow(clippy::float_cmp, reason = "an exact zero entry isolates")]
fn isolate(a: &DMatrix<f64>) -> (Vec<(f64, f64)>, Vec<usize>) {
    let mut rest: Vec<usize> = (0..a.nrows()).collect();
    let mut isolated = Vec::new();
    loop {
        let free = |j: usize| {
            let row = rest.iter().all(|&i| i == j || a[(j, i)] == 0.0);
            row || rest.iter().all(|&i| i == j || a[(i, j)] == 0.0)
        };
        let Some(at) = rest.iter().position(|&j| free(j)) else {
            return (isolated, rest);
        };
        isolated.push((a[(rest[at], rest[at])], 0.0));
        rest.remove(at);
    }
}

/// Eigenvalues of a square matrix as `(re, im)` pairs, sorted as in [`try_eigenvalues`].
///
/// Never panics: if the eigenvalues cannot be computed (non-square or non-finite input, QR not
/// converged) the result is `nrows` pairs of `(NaN, NaN)`.
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<(f64, f64)> {
    try_eigenvalues(a).unwrap_or_else(|_| vec![(f64::NAN, f64::NAN); a.nrows()])
}

/// Spectral radius max |λᵢ| of a square matrix (0 for an empty matrix).
///
/// Returns NaN if the eigenvalues cannot be computed (see [`eigenvalues`]); callers testing
/// stability with `rho < 1.0` therefore treat that case as "not stable".
pub fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    // The largest modulus does not depend on the order: no sort.
    match unsorted_eigenvalues(a) {
        Ok(e) => e.iter().map(|&(re, im)| re.hypot(im)).fold(0.0, f64::max),
        Err(_) => f64::NAN,
    }
}

/// Real Schur decomposition `A = Z T Zᵀ` (Z orthogonal, T quasi-upper-triangular with 1×1 and
/// 2×2 diagonal blocks; below the first subdiagonal T is exactly zero, and a zero subdiagonal
/// entry separates blocks). No balancing, since that would make the transformation
/// non-orthogonal. Returns `(Z, T)`.
pub(crate) fn real_schur(a: &DMatrix<f64>) -> Result<(DMatrix<f64>, DMatrix<f64>), LinalgError> {
    let n = a.nrows();
    if !a.is_square() || !all_finite(a) {
        return Err(LinalgError::NotConverged {
            what: "real Schur",
            iterations: 0,
            residual: f64::NAN,
        });
    }
    let (mut z, mut t) = if n > 2 {
        let (p, h) = Hessenberg::new(a.clone()).unpack();
        (p, h)
    } else {
        (DMatrix::identity(n, n), a.clone())
    };
    hqr(&mut t, Some(&mut z)).map_err(|iterations| LinalgError::NotConverged {
        what: "real Schur (Hessenberg QR)",
        iterations,
        residual: f64::NAN,
    })?;
    for j in 0..n {
        for i in (j + 2)..n {
            t[(i, j)] = 0.0;
        }
    }
    Ok((z, t))
}

/// Sorts by descending modulus, then descending real part, then descending imaginary part.
/// `total_cmp` keeps the order total even if NaN ever slipped in.
pub(crate) fn sort_eigenvalues(e: &mut [(f64, f64)]) {
    e.sort_by(|x, y| {
        let mx = x.0.hypot(x.1);
        let my = y.0.hypot(y.1);
        my.total_cmp(&mx)
            .then_with(|| y.0.total_cmp(&x.0))
            .then_with(|| y.1.total_cmp(&x.1))
            .then(Ordering::Equal)
    });
}

/// In-place diagonal similarity scaling D⁻¹ A D with D a power-of-two diagonal, so that each row
/// and column pair has comparable 1-norms (Parlett & Reinsch 1969; EISPACK `balanc`). Powers of
/// two make the scaling exact, so eigenvalues are unchanged. The sweep count is capped; the
/// classical algorithm converges in a handful of sweeps.
#[inline(always)]
fn balance(a: &mut DMatrix<f64>) {
    const RADIX: f64 = 2.0;
    const MAX_SWEEPS: usize = 100;
    let n = a.nrows();
    for _ in 0..MAX_SWEEPS {
        let mut done = true;
        for i in 0..n {
            let mut c = 0.0;
            let mut r = 0.0;
            for j in 0..n {
                if j != i {
                    c += a[(j, i)].abs();
                    r += a[(i, j)].abs();
                }
            }
            // Zero: nothing to balance. Non-finite (sums overflowing for entries near f64::MAX):
            // the scaling loops below would never end, so leave such a row unbalanced.
            if c == 0.0 || r == 0.0 || !(c + r).is_finite() {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            // Both loops terminate for finite positive c, r: c moves by RADIX² towards r.
            let g = r / RADIX;
            while c < g {
                f *= RADIX;
                c *= RADIX * RADIX;
            }
            let g = r * RADIX;
            while c > g {
                f /= RADIX;
                c /= RADIX * RADIX;
            }
            // Only rescale if it reduces the row+column norm by a worthwhile 5 %.
            if (c + r) / f < 0.95 * s {
                done = false;
                let inv = 1.0 / f;
                for j in 0..n {
                    a[(i, j)] *= inv;
                }
                for j in 0..n {
                    a[(j, i)] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
}

/// `|a|` with the sign of `b` (Fortran `SIGN`), treating `b = 0` as positive.
fn sign(a: f64, b: f64) -> f64 {
    if b >= 0.0 { a.abs() } else { -a.abs() }
}

/// Eigenvalues of an upper Hessenberg matrix by the Francis double-shift QR algorithm
/// (EISPACK `hqr`, as in Numerical Recipes §11.6), destroying `h`.
///
/// Deflation uses the strict test `|h[l][l-1]| + s == s` with s the adjacent diagonal
/// magnitudes, so eigenvalues are as accurate as the backward-stable QR allows. Exceptional
/// shifts every 10 iterations on one eigenvalue break cycles. Returns `Err(iterations)` after
/// 30·max(n, 10) iterations in total (the LAPACK `dlahqr` budget).
///
/// With `acc = Some(z)` the transformations are applied to the whole matrix and accumulated
/// into `z` (the update ranges of EISPACK `hqr2`), so that on return `h` holds a real Schur
/// form T (quasi-upper-triangular, 1×1 and 2×2 diagonal blocks) with `H_in = Z T Zᵀ` for
/// `Z = z_in · (accumulated rotations)`. Without it only the active window is updated, which
/// is all the eigenvalues need.
#[allow(clippy::float_cmp)] // Exact comparisons are the deflation tests; see above.
#[inline(always)]
fn hqr(h: &mut DMatrix<f64>, mut acc: Option<&mut DMatrix<f64>>) -> Result<Vec<(f64, f64)>, usize> {
    let schur = acc.is_some();
    let n = h.nrows();
    let mut out = Vec::with_capacity(n);
    if n == 0 {
        return Ok(out);
    }
    let mut anorm = 0.0;
    for i in 0..n {
        for j in i.saturating_sub(1)..n {
            anorm += h[(i, j)].abs();
        }
    }
    let max_total = 30 * n.max(10);
    let mut total = 0usize;
    // Accumulated exceptional shift.
    let mut t = 0.0;
    // `nn` is the last row of the active (not yet deflated) block; `active` is false once every
    // eigenvalue has been found.
    let mut nn = n - 1;
    let mut active = true;
    while active {
        let mut its = 0usize;
        loop {
            // Find l: the start of the unreduced block ending at nn.
            let mut l = nn;
            while l >= 1 {
                let mut s = h[(l - 1, l - 1)].abs() + h[(l, l)].abs();
                if s == 0.0 {
                    s = anorm;
                }
                if h[(l, l - 1)].abs() + s == s {
                    h[(l, l - 1)] = 0.0;
                    break;
                }
                l -= 1;
            }
            let mut x = h[(nn, nn)];
            if l == nn {
                // One real root.
                out.push((x + t, 0.0));
                if schur {
                    h[(nn, nn)] = x + t;
                }
                if nn == 0 {
                    active = false;
                } else {
                    nn -= 1;
                }
                break;
            }
            let mut y = h[(nn - 1, nn - 1)];
            let mut w = h[(nn, nn - 1)] * h[(nn - 1, nn)];
            if l == nn - 1 {
                // A 2x2 block: two real roots or a complex pair.
                let p = 0.5 * (y - x);
                let q = p * p + w;
                let z = q.abs().sqrt();
                if schur {
                    // Undo the accumulated exceptional shift on the block's diagonal; the block
                    // itself is left as computed (its eigenvalues are the pair pushed below).
                    h[(nn, nn)] = x + t;
                    h[(nn - 1, nn - 1)] = y + t;
                }
                x += t;
                if q >= 0.0 {
                    let z = p + sign(z, p);
                    let r1 = x + z;
                    // The smaller root from the product (avoids cancellation).
                    let r2 = if z != 0.0 { x - w / z } else { r1 };
                    out.push((r1, 0.0));
                    out.push((r2, 0.0));
                } else {
                    out.push((x + p, z));
                    out.push((x + p, -z));
                }
                if nn < 2 {
                    active = false;
                } else {
                    nn -= 2;
                }
                break;
            }
            // No deflation yet: one double-shift QR sweep on rows/columns l..=nn.
            if total >= max_total {
                return Err(total);
            }
            if its > 0 && its.is_multiple_of(10) {
                // Exceptional (ad hoc) shift, as EISPACK.
                t += x;
                for i in 0..=nn {
                    h[(i, i)] -= x;
                }
                let s = h[(nn, nn - 1)].abs() + h[(nn - 1, nn - 2)].abs();
                x = 0.75 * s;
                y = x;
                w = -0.4375 * s * s;
            }
            its += 1;
            total += 1;

            // Look for two consecutive small sub-diagonal elements, to start the bulge at m.
            let mut m = nn - 2;
            let (mut p, mut q, mut r);
            loop {
                let z = h[(m, m)];
                let r0 = x - z;
                let s0 = y - z;
                p = (r0 * s0 - w) / h[(m + 1, m)] + h[(m, m + 1)];
                q = h[(m + 1, m + 1)] - z - r0 - s0;
                r = h[(m + 2, m + 1)];
                let s = p.abs() + q.abs() + r.abs();
                p /= s;
                q /= s;
                r /= s;
                if m == l {
                    break;
                }
                let u = h[(m, m - 1)].abs() * (q.abs() + r.abs());
                let v = p.abs() * (h[(m - 1, m - 1)].abs() + z.abs() + h[(m + 1, m + 1)].abs());
                if u + v == v {
                    break;
                }
                m -= 1;
            }
            for i in (m + 2)..=nn {
                h[(i, i - 2)] = 0.0;
                if i != m + 2 {
                    h[(i, i - 3)] = 0.0;
                }
            }
            // Chase the bulge down with 3x3 Householder reflections.
            for k in m..nn {
                if k != m {
                    p = h[(k, k - 1)];
                    q = h[(k + 1, k - 1)];
                    r = if k != nn - 1 { h[(k + 2, k - 1)] } else { 0.0 };
                    x = p.abs() + q.abs() + r.abs();
                    if x != 0.0 {
                        p /= x;
                        q /= x;
                        r /= x;
                    }
                }
                let s = sign((p * p + q * q + r * r).sqrt(), p);
                if s != 0.0 {
                    if k == m {
                        if l != m {
                            h[(k, k - 1)] = -h[(k, k - 1)];
                        }
                    } else {
                        h[(k, k - 1)] = -s * x;
                    }
                    p += s;
                    x = p / s;
                    y = q / s;
                    let zz = r / s;
                    q /= p;
                    r /= p;
                    // Row updates: the active window only, or through the last column for the
                    // Schur form.
                    // (On the column-major storage, a column at a time: the same operations in
                    // the same order as indexing entry by entry, without its bounds checks.)
                    let three = k != nn - 1;
                    let j_end = if schur { n - 1 } else { nn };
                    for col in h.as_mut_slice()[k * n..(j_end + 1) * n].chunks_exact_mut(n) {
                        let c = &mut col[k..(k + if three { 3 } else { 2 })];
                        let mut pp = c[0] + q * c[1];
                        if three {
                            pp += r * c[2];
                            c[2] -= pp * zz;
                        }
                        c[1] -= pp * y;
                        c[0] -= pp * x;
                    }
                    let mmin = nn.min(k + 3);
                    let i_start = if schur { 0 } else { l };
                    let (rows, coef) = (i_start..=mmin, [x, y, zz, q, r]);
                    reflect_columns(h.as_mut_slice(), n, k, three, rows, coef);
                    if let Some(zm) = acc.as_deref_mut() {
                        reflect_columns(zm.as_mut_slice(), n, k, three, 0..=n - 1, coef);
                    }
                }
            }
        }
    }
    Ok(out)
}

/// The column half of a bulge-chasing reflection on column-major `m` (n rows): columns k,
/// k + 1 (and k + 2 when `three`) over `rows`, with `coef` = (x, y, zz, q, r).
#[inline(always)]
fn reflect_columns(
    m: &mut [f64],
    n: usize,
    k: usize,
    three: bool,
    rows: std::ops::RangeInclusive<usize>,
    coef: [f64; 5],
) {
    let [x, y, zz, q, r] = coef;
    let (ck, rest) = m[k * n..].split_at_mut(n);
    let (ck1, rest) = rest.split_at_mut(n);
    let (ck, ck1) = (&mut ck[rows.clone()], &mut ck1[rows.clone()]);
    if three {
        let ck2 = &mut rest[..n][rows];
        for ((a, b), c) in ck.iter_mut().zip(ck1.iter_mut()).zip(ck2.iter_mut()) {
            let mut pp = x * *a + y * *b;
            pp += zz * *c;
            *c -= pp * r;
            *b -= pp * q;
            *a -= pp;
        }
    } else {
        for (a, b) in ck.iter_mut().zip(ck1.iter_mut()) {
            let pp = x * *a + y * *b;
            *b -= pp * q;
            *a -= pp;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_close(got: &[(f64, f64)], want: &[(f64, f64)], tol: f64) {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((g.0 - w.0).abs() < tol && (g.1 - w.1).abs() < tol, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn triangular_and_ordering() {
        // Eigenvalues of a triangular matrix are its diagonal; sorted by descending modulus,
        // ties (|-3| = |3|) by descending real part.
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[-3.0, 1.0, 2.0, 0.5, 0.0, 3.0, -1.0, 4.0, 0.0, 0.0, 0.5, 7.0, 0.0, 0.0, 0.0, 1.0],
        );
        assert_close(&eigenvalues(&a), &[(3.0, 0.0), (-3.0, 0.0), (1.0, 0.0), (0.5, 0.0)], 1e-14);
        assert!((spectral_radius(&a) - 3.0).abs() < 1e-14);
    }

    #[test]
    fn isolated_eigenvalues_are_split_off_exactly() {
        // Hidden by a permutation: column 0 holds only its diagonal (0.25), row 1 only its
        // own (7), and once both are gone so does row 3 (−2); the rest, indices 2 and 4, is a
        // rotation block of eigenvalues 0.5 ± 0.5i.
        let a = DMatrix::from_row_slice(
            5,
            5,
            &[
                0.25, 0.0, 3.0, 1.0, 0.0, //
                0.0, 7.0, 0.0, 0.0, 0.0, //
                0.0, 5.0, 0.5, 9.0, -0.5, //
                0.0, 0.0, 0.0, -2.0, 0.0, //
                0.0, 1.0, 0.5, 4.0, 0.5,
            ],
        );
        let (isolated, rest) = isolate(&a);
        assert_eq!(isolated, [(0.25, 0.0), (7.0, 0.0), (-2.0, 0.0)]);
        assert_eq!(rest, [2, 4]);
        let want = [(7.0, 0.0), (-2.0, 0.0), (0.5, 0.5), (0.5, -0.5), (0.25, 0.0)];
        assert_close(&eigenvalues(&a), &want, 1e-15);
        // Every eigenvalue isolated: a permuted triangular matrix.
        let p = DMatrix::from_row_slice(3, 3, &[2.0, 0.0, 0.0, 1.0, 3.0, 4.0, 5.0, 0.0, -1.0]);
        assert_eq!(isolate(&p).1, Vec::<usize>::new());
        assert_close(&eigenvalues(&p), &[(3.0, 0.0), (2.0, 0.0), (-1.0, 0.0)], f64::MIN_POSITIVE);
    }

    #[test]
    fn rotation_block_complex_pair() {
        // r [[cos t, -sin t], [sin t, cos t]] has eigenvalues r e^{±it}.
        let (r, t) = (0.999f64, 0.01f64);
        let a =
            DMatrix::from_row_slice(2, 2, &[r * t.cos(), -r * t.sin(), r * t.sin(), r * t.cos()]);
        let e = eigenvalues(&a);
        assert_close(&e, &[(r * t.cos(), r * t.sin()), (r * t.cos(), -r * t.sin())], 1e-15);
        assert!((spectral_radius(&a) - r).abs() < 1e-15);
    }

    /// Order-independent comparison, for spectra with ties in modulus that rounding may break
    /// either way.
    fn assert_same_set(got: &[(f64, f64)], want: &[(f64, f64)], tol: f64) {
        assert_eq!(got.len(), want.len());
        let mut used = vec![false; got.len()];
        for w in want {
            let hit = (0..got.len()).find(|&i| {
                !used[i] && (got[i].0 - w.0).abs() < tol && (got[i].1 - w.1).abs() < tol
            });
            match hit {
                Some(i) => used[i] = true,
                None => panic!("{w:?} not in {got:?}"),
            }
        }
    }

    #[test]
    fn companion_matrix() {
        // (z-1)(z+2)(z-3) = z^3 - 2z^2 - 5z + 6; times (z^2 + 1) gives
        // z^5 - 2z^4 - 4z^3 + 4z^2 - 5z + 6. Its companion matrix (ones on the subdiagonal,
        // last column -c_0..-c_4 for z^5 + c_4 z^4 + ... + c_0) has the roots 3, -2, 1, ±i.
        let c = [6.0, -5.0, 4.0, -4.0, -2.0];
        let mut a = DMatrix::zeros(5, 5);
        for i in 1..5 {
            a[(i, i - 1)] = 1.0;
        }
        for (k, ck) in c.iter().enumerate() {
            a[(k, 4)] = -ck;
        }
        let e = eigenvalues(&a);
        assert_same_set(&e, &[(3.0, 0.0), (-2.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.0, -1.0)], 1e-12);
        // Descending modulus regardless of the tie between 1 and ±i.
        assert!(e.windows(2).all(|w| w[0].0.hypot(w[0].1) >= w[1].0.hypot(w[1].1)));
    }

    #[test]
    fn permutation_matrix_does_not_cycle() {
        // The cyclic shift is a classic case where unshifted/standard-shift QR stalls; its
        // eigenvalues are the 6th roots of unity.
        let n = 6;
        let mut a = DMatrix::zeros(n, n);
        for i in 0..n {
            a[((i + 1) % n, i)] = 1.0;
        }
        let e = try_eigenvalues(&a).expect("converges with exceptional shifts");
        for &(re, im) in &e {
            assert!((re.hypot(im) - 1.0).abs() < 1e-13);
        }
        let sum: f64 = e.iter().map(|p| p.0).sum();
        assert!(sum.abs() < 1e-13);
    }

    #[test]
    fn hessenberg_reduction_is_an_orthogonal_similarity() {
        // A dense 9×9 of mixed signs (an LCG, reproducible).
        let mut state = 7u64;
        let a = DMatrix::from_fn(9, 9, |_, _| {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        });
        let mut h = a.clone();
        hessenberg(&mut h);
        for j in 0..9 {
            for i in (j + 2)..9 {
                assert!(h[(i, j)].to_bits() == 0, "H[{i}, {j}] below the subdiagonal");
            }
        }
        // An orthogonal similarity keeps the Frobenius norm, the trace and the spectrum
        // (here against nalgebra's Householder Hessenberg form, through the same QR).
        assert!((h.norm() - a.norm()).abs() < 1e-14 * a.norm());
        assert!((h.trace() - a.trace()).abs() < 1e-14 * a.norm());
        let mut theirs = Hessenberg::new(a.clone()).unpack_h();
        let mut ours = hqr(&mut h, None).expect("converges");
        let mut want = hqr(&mut theirs, None).expect("converges");
        sort_eigenvalues(&mut ours);
        sort_eigenvalues(&mut want);
        assert_close(&ours, &want, 1e-13);
        // The four partial sums of its dot products, with a remainder.
        let (x, y) = ([1.0; 5], [1e16, 1.0, 1.0, 1.0, 1.0]);
        // Sums 1e16 + 1, 1, 1 and 1, then paired: 1e16 + 2, where the sequential order
        // loses every 1 to rounding.
        let want: f64 = ((1e16 + 1.0) + 1.0) + (1.0 + 1.0);
        assert_eq!(dot4(&x, &y).to_bits(), want.to_bits());
        let sequential: f64 = x.iter().zip(&y).map(|(a, b)| a * b).sum();
        assert_ne!(sequential.to_bits(), want.to_bits());
    }

    #[test]
    fn badly_scaled_matrix_is_balanced() {
        // Similar to diag(1, 2) through D = diag(1, 1e8): entries span 16 orders of magnitude.
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1e8, 0.0, 2.0]);
        let a = &a + DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 1e-12, 0.0]);
        // Exact eigenvalues: 1.5 ± sqrt(0.25 + 1e-4).
        let d = (0.25f64 + 1e-4).sqrt();
        assert_close(&eigenvalues(&a), &[(1.5 + d, 0.0), (1.5 - d, 0.0)], 1e-12);
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        assert!(eigenvalues(&DMatrix::zeros(0, 0)).is_empty());
        assert!(spectral_radius(&DMatrix::zeros(0, 0)).abs() < f64::MIN_POSITIVE);
        assert!(eigenvalues(&DMatrix::zeros(3, 3)).iter().all(|p| p.0.abs() + p.1.abs() == 0.0));
        let mut a = DMatrix::identity(3, 3);
        a[(1, 2)] = f64::NAN;
        assert!(spectral_radius(&a).is_nan());
        assert!(eigenvalues(&a).iter().all(|p| p.0.is_nan()));
        assert!(matches!(
            try_eigenvalues(&DMatrix::zeros(2, 3)),
            Err(LinalgError::Dimension { .. })
        ));
        assert_eq!(eigenvalues(&DMatrix::zeros(2, 3)).len(), 2);
        assert!(spectral_radius(&DMatrix::zeros(2, 3)).is_nan());
    }

    #[test]
    fn extreme_magnitudes_terminate() {
        // Row/column sums overflow to infinity: balancing must skip rather than loop, and the
        // QR iteration must stop (converged or capped) rather than hang.
        let a = DMatrix::from_row_slice(
            3,
            3,
            &[1e308, 1e308, 0.0, 1e308, -1e308, 1e-300, 0.0, 1.0, 1e-300],
        );
        let _ = eigenvalues(&a);
        let _ = spectral_radius(&a);
        // Widely spread but representable: diag(1e150, 1, 1e-150) under a similarity.
        let d = DMatrix::from_row_slice(3, 3, &[1e150, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1e-150]);
        let e = eigenvalues(&d);
        assert!((e[0].0 - 1e150).abs() <= 1e136 && (e[1].0 - 1.0).abs() < 1e-15);
        assert!((e[2].0 - 1e-150).abs() <= 1e-164);
    }
}
