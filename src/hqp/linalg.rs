//! Small dense kernels on column-major slices, for the dense HQP path. Every function works in
//! caller-provided storage and is allocation-free: nalgebra's dynamic `gemm` hands these sizes
//! to `matrixmultiply`, which allocates packing buffers on every call.
//!
//! Matrices are column-major with a leading dimension `ld` (entry (i, j) at `i + j·ld`).
//! Householder reflectors follow LAPACK's convention: `H = I − τ v vᵀ` with `v₀ = 1` implicit and
//! `v₁..` stored below the diagonal.

/// `Σ aᵢ bᵢ`.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `y += s x`.
#[inline]
pub(crate) fn axpy(s: f64, x: &[f64], y: &mut [f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += s * x;
    }
}

/// Euclidean norm.
#[inline]
pub(crate) fn norm(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

/// Largest absolute entry (0 for an empty slice).
#[inline]
pub(crate) fn amax(x: &[f64]) -> f64 {
    x.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// Column `j` of a column-major matrix with leading dimension `ld`, rows `0..rows`.
#[inline]
pub(crate) fn col(a: &[f64], ld: usize, rows: usize, j: usize) -> &[f64] {
    &a[j * ld..j * ld + rows]
}

/// Mutable column `j`, rows `0..rows`.
#[inline]
pub(crate) fn col_mut(a: &mut [f64], ld: usize, rows: usize, j: usize) -> &mut [f64] {
    &mut a[j * ld..j * ld + rows]
}

/// A borrowed column-major matrix: `rows × cols` in `data` with leading dimension `ld`
/// (BLAS's `A, lda` together with its sizes).
#[derive(Clone, Copy)]
pub(crate) struct ColMajor<'a> {
    pub data: &'a [f64],
    pub ld: usize,
    pub rows: usize,
    pub cols: usize,
}

impl<'a> ColMajor<'a> {
    /// The `rows × cols` matrix in `data` with leading dimension `ld`.
    #[inline]
    pub(crate) fn new(data: &'a [f64], ld: usize, rows: usize, cols: usize) -> Self {
        Self {
            data,
            ld,
            rows,
            cols,
        }
    }
}

/// [`ColMajor`], writable.
pub(crate) struct ColMajorMut<'a> {
    pub data: &'a mut [f64],
    pub ld: usize,
    pub rows: usize,
    pub cols: usize,
}

impl<'a> ColMajorMut<'a> {
    /// The `rows × cols` matrix in `data` with leading dimension `ld`.
    #[inline]
    pub(crate) fn new(data: &'a mut [f64], ld: usize, rows: usize, cols: usize) -> Self {
        Self {
            data,
            ld,
            rows,
            cols,
        }
    }
}

/// `out (m × q) = a (m × k) · b (k × q)`; `out` must be m × q.
pub(crate) fn matmul(a: ColMajor, b: ColMajor, out: ColMajorMut) {
    debug_assert!(b.rows == a.cols && out.rows == a.rows && out.cols == b.cols);
    let ColMajor {
        data: a,
        ld: lda,
        rows: m,
        cols: k,
    } = a;
    let ColMajor {
        data: b,
        ld: ldb,
        cols: q,
        ..
    } = b;
    let ColMajorMut {
        data: out, ld: ldo, ..
    } = out;
    for j in 0..q {
        let oc = col_mut(out, ldo, m, j);
        oc.fill(0.0);
        for l in 0..k {
            let s = b[l + j * ldb];
            if s != 0.0 {
                axpy(s, col(a, lda, m, l), oc);
            }
        }
    }
}

/// `out (k) = aᵀ x` for `a` m × k.
pub(crate) fn matvec_t(a: &[f64], lda: usize, m: usize, k: usize, x: &[f64], out: &mut [f64]) {
    for (j, o) in out[..k].iter_mut().enumerate() {
        *o = dot(col(a, lda, m, j), &x[..m]);
    }
}

/// `out (m) = a x` for `a` m × k.
pub(crate) fn matvec(a: &[f64], lda: usize, m: usize, k: usize, x: &[f64], out: &mut [f64]) {
    let out = &mut out[..m];
    out.fill(0.0);
    for (j, &s) in x[..k].iter().enumerate() {
        if s != 0.0 {
            axpy(s, col(a, lda, m, j), out);
        }
    }
}

/// Turns `x` into the Householder vector that maps it to `β e₁`: on return `x₀ = β` and `x₁..`
/// holds `v₁..`; returns τ (0 when `x₁.. = 0`, so that `H = I`).
pub(crate) fn make_reflector(x: &mut [f64]) -> f64 {
    let Some((alpha, tail)) = x.split_first_mut() else {
        return 0.0;
    };
    let sigma = dot(tail, tail);
    if sigma == 0.0 {
        return 0.0;
    }
    let a = *alpha;
    let r = (a * a + sigma).sqrt();
    let beta = if a <= 0.0 { r } else { -r };
    let scale = 1.0 / (a - beta);
    for v in tail.iter_mut() {
        *v *= scale;
    }
    *alpha = beta;
    (beta - a) / beta
}

/// `y ← (I − τ v vᵀ) y` with `v = [1, v_tail]`.
#[inline]
pub(crate) fn apply_reflector(v_tail: &[f64], tau: f64, y: &mut [f64]) {
    if tau == 0.0 {
        return;
    }
    let (y0, rest) = match y.split_first_mut() {
        Some(s) => s,
        None => return,
    };
    let s = tau * (*y0 + dot(v_tail, rest));
    *y0 -= s;
    axpy(-s, v_tail, rest);
}

/// Householder QR of the m × q matrix in `a`, `A P = Q R`, in place; with `pivot` the column of
/// largest remaining norm goes first (LAPACK `geqp3`: norms downdated, recomputed when
/// cancellation makes the downdate unreliable) and the factorisation stops at the first pivot
/// with norm ≤ `tol`.
///
/// Returns the rank r: `R` is `a`'s upper trapezoid (rows `0..r`), the reflectors `0..r` are
/// below the diagonal with their τ in `tau`, and `perm[j]` is the original index of column j.
/// Without `pivot`, all `min(m, q)` reflectors are made and the rank counts the diagonal entries
/// with `|R_jj| > tol`. `norms` is scratch of length ≥ 2q. Allocation-free.
pub(crate) fn qr(
    a: ColMajorMut,
    tau: &mut [f64],
    perm: &mut [usize],
    norms: &mut [f64],
    tol: f64,
    pivot: bool,
) -> usize {
    let ColMajorMut {
        data: a,
        ld: lda,
        rows: m,
        cols: q,
    } = a;
    for (j, p) in perm[..q].iter_mut().enumerate() {
        *p = j;
    }
    let (n2, n2_ref) = norms[..2 * q].split_at_mut(q);
    if pivot {
        for c in 0..q {
            let v = &a[c * lda..c * lda + m];
            n2[c] = dot(v, v);
            n2_ref[c] = n2[c];
        }
    }
    let k = m.min(q);
    let mut rank = 0;
    for j in 0..k {
        if pivot {
            let mut best = j;
            for c in j + 1..q {
                if n2[c] > n2[best] {
                    best = c;
                }
            }
            if n2[best].sqrt() <= tol {
                return rank;
            }
            if best != j {
                let (lo, hi) = a.split_at_mut(best * lda);
                lo[j * lda..j * lda + m].swap_with_slice(&mut hi[..m]);
                perm.swap(j, best);
                n2.swap(j, best);
                n2_ref.swap(j, best);
            }
        }
        let (head, tail) = a.split_at_mut((j + 1) * lda);
        let colj = &mut head[j * lda + j..j * lda + m];
        let t = make_reflector(colj);
        tau[j] = t;
        if colj[0].abs() > tol {
            rank += 1;
        }
        let v = &colj[1..];
        for (c, y) in tail.chunks_mut(lda).take(q - j - 1).enumerate() {
            let y = &mut y[j..m];
            if t != 0.0 {
                let (y0, ys) = y.split_at_mut(1);
                let s = t * (y0[0] + dot(v, ys));
                y0[0] -= s;
                axpy(-s, v, ys);
            }
            if pivot {
                let c = j + 1 + c;
                let r = n2[c] - y[0] * y[0];
                if r <= 1e-4 * n2_ref[c] {
                    let ys = &y[1..];
                    n2[c] = dot(ys, ys);
                    n2_ref[c] = n2[c];
                } else {
                    n2[c] = r;
                }
            }
        }
    }
    rank
}

/// `y ← Qᵀ y` with the first `nref` reflectors of a [`qr`] factorisation (m rows).
pub(crate) fn apply_qt(a: &[f64], lda: usize, m: usize, tau: &[f64], nref: usize, y: &mut [f64]) {
    for j in 0..nref {
        apply_reflector(&a[j * lda + j + 1..j * lda + m], tau[j], &mut y[j..m]);
    }
}

/// `out = Q e_j`, column j of the orthogonal factor of a [`qr`] factorisation (its first `nref`
/// reflectors, m rows); `out` has length ≥ m.
pub(crate) fn q_column(
    a: &[f64],
    lda: usize,
    m: usize,
    tau: &[f64],
    nref: usize,
    j: usize,
    out: &mut [f64],
) {
    let out = &mut out[..m];
    out.fill(0.0);
    out[j] = 1.0;
    apply_q(a, lda, m, tau, nref, out);
}

/// `y ← Q y` with the first `nref` reflectors of a [`qr`] factorisation (m rows).
pub(crate) fn apply_q(a: &[f64], lda: usize, m: usize, tau: &[f64], nref: usize, y: &mut [f64]) {
    for j in (0..nref).rev() {
        apply_reflector(&a[j * lda + j + 1..j * lda + m], tau[j], &mut y[j..m]);
    }
}

/// Solves `R x = y` in place (`R` the leading r × r upper triangle of `a`).
pub(crate) fn solve_upper(a: &[f64], lda: usize, r: usize, y: &mut [f64]) {
    for i in (0..r).rev() {
        let mut s = y[i];
        for j in i + 1..r {
            s -= a[i + j * lda] * y[j];
        }
        y[i] = s / a[i + i * lda];
    }
}

/// Solves `Rᵀ x = y` in place (`R` the leading r × r upper triangle of `a`).
pub(crate) fn solve_upper_t(a: &[f64], lda: usize, r: usize, y: &mut [f64]) {
    for i in 0..r {
        let s = y[i] - dot(&a[i * lda..i * lda + i], &y[..i]);
        y[i] = s / a[i + i * lda];
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Deterministic test data in [−1, 1) (also used by `kernels.rs`'s tests).
    pub(crate) fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn pivoted_qr_reconstructs_and_finds_rank() {
        let (m, q) = (6, 7);
        let mut s = 7;
        // rank 4: the last three columns are combinations of the first four.
        let mut a = vec![0.0; m * q];
        for v in a[..4 * m].iter_mut() {
            *v = lcg(&mut s);
        }
        for c in 4..q {
            for i in 0..m {
                a[i + c * m] = a[i] * (c as f64) - 0.5 * a[i + 2 * m];
            }
        }
        let orig = a.clone();
        let mut tau = vec![0.0; q];
        let mut perm = vec![0; q];
        let mut norms = vec![0.0; 2 * q];
        let r = qr(
            ColMajorMut::new(&mut a, m, m, q),
            &mut tau,
            &mut perm,
            &mut norms,
            1e-10,
            true,
        );
        assert_eq!(r, 4);
        // Q R P^T reproduces the rank-r part: column perm[j] = Q [R_:j; 0].
        for j in 0..q {
            let mut y = vec![0.0; m];
            for i in 0..=j.min(r - 1) {
                y[i] = a[i + j * m];
            }
            apply_q(&a, m, m, &tau, r, &mut y);
            for i in 0..m {
                assert!((y[i] - orig[i + perm[j] * m]).abs() < 1e-12, "{j} {i}");
            }
        }
        // Triangular solves.
        let mut y = vec![1.0, 2.0, 3.0, 4.0];
        let y0 = y.clone();
        solve_upper(&a, m, 4, &mut y);
        for i in 0..4 {
            let s: f64 = (i..4).map(|j| a[i + j * m] * y[j]).sum();
            assert!((s - y0[i]).abs() < 1e-9);
        }
        let mut y = y0.clone();
        solve_upper_t(&a, m, 4, &mut y);
        for i in 0..4 {
            let s: f64 = (0..=i).map(|j| a[j + i * m] * y[j]).sum();
            assert!((s - y0[i]).abs() < 1e-9);
        }
    }
}
