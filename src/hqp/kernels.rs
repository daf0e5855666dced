//! The dense cascade's heavy kernels behind one interface: the matrix products (`A_k Z`, `C̄ Z`,
//! the active-set method's `H N`), the basis update `Z ← Z Q₂`, and the working set's QR with
//! the basis N of its null space.
//!
//! Two implementations, chosen once per [`super::DenseHqp`] ([`DenseKernels`]; the default,
//! `Auto`, by the number of variables against [`FAER_MIN_VARIABLES`]):
//! today's hand-written kernels of [`super::linalg`] (unblocked Householder, axpy products),
//! which win at the Panda's size, and faer's (SIMD blocked matrix products, blocked Householder
//! QR applied as block reflectors), which win on the larger levels of dual arms and humanoids.
//! Every factorisation is left in the same LAPACK layout (`H = I − τ v vᵀ`, `v₀ = 1` implicit,
//! R above the diagonal), so everything downstream (`apply_q`, the triangular solves, the
//! multipliers) reads either. The crossover, [`FAER_MIN_VARIABLES`], comes from
//! `cargo bench --bench hqp` (its scaling section).
//!
//! The rank-revealing (column-pivoted) QRs (`Eᵀ`, `(A_k Z)ᵀ`, the active-set method's
//! `B = H N`) take faer's `col_pivoting::factor::qr_in_place` from 40 rows up and today's below;
//! both pick the column of largest remaining norm, and the rank is decided on R's diagonal by the
//! same rule (`|R_jj| > tol`, stopping at the first that is not). faer 0.21's was slower at every
//! shape; 0.24's updates the trailing norms with SIMD and wins from 40 × 40 (`cargo test --release
//! --lib kernel_timings -- --ignored --nocapture`: 40×40 20.1 vs 29.0 µs, 60×120 174 vs 301 µs,
//! 120×60 75 vs 227 µs; it loses on the wide 15×30 and 33×150, 11.8 vs 7.5 and 97 vs 93 µs).
//!
//! **Allocation-free.** faer runs with `Par::Seq` (no threads), its QR and block reflectors in
//! workspace sized at construction. faer 0.24 hands a matrix product to nano-gemm (small sizes)
//! or, on x86-64 with AVX2 + FMA or AVX-512, to its own kernels, which pack into one per-thread
//! buffer made at the thread's first product; [`Kernels::new`] makes that product, so a solve on
//! the thread that built the solver allocates nothing (`tests/hqp_no_alloc.rs` counts, at n = 60
//! and 120 on faer). On a thread of its own the first solve allocates that buffer once. Without
//! those instruction sets faer's products go to `gemm`, which allocates its packing buffers on
//! every call (faer 0.21, on `gemm` 0.18, did so everywhere: 1122 allocations in one n = 60
//! solve); there [`DenseKernels::Auto`] keeps today's kernels at every size
//! ([`faer_is_allocation_free`]).

use super::linalg::{q_column, qr, ColMajor, ColMajorMut};
use super::nullspace::NullSpace;
use faer::dyn_stack::MemStack;
use faer::linalg::householder::{
    apply_block_householder_sequence_on_the_left_in_place_scratch,
    apply_block_householder_sequence_on_the_left_in_place_with_conj,
};
use faer::linalg::qr::col_pivoting::factor as colpiv;
use faer::linalg::qr::no_pivoting::factor as nopiv;
use faer::{Accum, Conj, MatMut, MatRef, Par};
use std::mem::MaybeUninit;

/// Smallest number of variables for which [`DenseKernels::Auto`] picks faer: the crossover
/// measured by the scaling section of `cargo bench --bench hqp` (faer's kernels faster at this
/// size and above).
pub const FAER_MIN_VARIABLES: usize = 30;

/// Smallest `m·k·q` of a product `(m × k)(k × q)` that faer takes: below it the set-up of its
/// SIMD kernels costs more than the product (measured in the whole solve at n = 14).
const FAER_MIN_PRODUCT: usize = 16 * 16 * 16;

/// Smallest working set (`nv` variables) whose QR and basis faer takes: its blocked QR and
/// block reflectors tied at 30 × 10 and 30 × 15 and won from 60 × 4 on (`kernel_timings`,
/// faer 0.24: 60 × 4 10.2 vs 22.8 µs, 150 × 4 31.6 vs 115.5 µs, 120 × 60 260 vs 672 µs).
fn faer_working_set(nv: usize) -> bool {
    nv >= 40
}

/// Smallest pivoted QR (`m × q`) that faer takes: its column-pivoted QR lost at 15 × 30 and
/// 30 × 15, tied at 30 × 60 and won from 60 × 20 (`kernel_timings`, faer 0.24).
fn faer_pivoted(m: usize, q: usize) -> bool {
    m >= 40 && q >= 16
}

/// faer's recommended block size for an m × n QR, at most n (and at least 1).
fn blocksize(m: usize, n: usize) -> usize {
    nopiv::recommended_block_size::<f64>(m, n).min(n).max(1)
}

/// Whether faer's matrix products run allocation-free on this machine: x86-64 with AVX-512, or
/// with AVX2 and FMA (module docs). [`DenseKernels::Auto`] uses faer only then.
pub fn faer_is_allocation_free() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
            || (std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Which dense kernels a [`super::DenseHqp`] uses for its factorisations and products.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DenseKernels {
    /// faer from [`FAER_MIN_VARIABLES`] variables up where its products are allocation-free
    /// ([`faer_is_allocation_free`]), the hand-written kernels otherwise: the choice of
    /// [`super::DenseHqp::new`]. The Panda's HQP (7 variables) runs on the hand-written ones.
    #[default]
    Auto,
    /// Always the hand-written kernels: bit for bit the solver before faer.
    Native,
    /// faer at every size and on every machine (to measure the crossover, and to test faer on
    /// small problems; allocates per solve where [`faer_is_allocation_free`] is false); still
    /// today's kernels for the products and working sets too small for faer to win.
    Faer,
}

impl DenseKernels {
    /// Whether a problem of `n` variables runs on faer.
    pub(crate) fn uses_faer(self, n: usize) -> bool {
        match self {
            Self::Auto => n >= FAER_MIN_VARIABLES && faer_is_allocation_free(),
            Self::Native => false,
            Self::Faer => true,
        }
    }
}

/// The chosen kernels with their preallocated workspace.
#[derive(Clone, Debug)]
pub(crate) enum Kernels {
    Native,
    Faer(Box<FaerWork>),
}

/// faer's scratch, sized at construction for matrices of up to `size × size`.
#[derive(Clone, Debug)]
pub(crate) struct FaerWork {
    size: usize,
    /// `MemStack` storage for the blocked QR and the block reflectors.
    stack: Vec<MaybeUninit<u8>>,
    /// faer's block Householder factors (`blocksize × size`; its diagonal holds `t = 1/τ`).
    coeff: Vec<f64>,
    /// `Q₂ = Q[:, rank..r]` explicitly (r × (r − rank), leading dimension n).
    q2: Vec<f64>,
    /// `Z Q₂` before it replaces Z.
    zq: Vec<f64>,
    /// `G_Wᵀ` before faer's QR, for today's if faer finds it rank deficient.
    gw: Vec<f64>,
    /// The inverse column permutation of faer's pivoted QR.
    perm_inv: Vec<usize>,
}

impl Kernels {
    /// Kernels for a problem of `n` variables whose matrices are at most `size × size`.
    /// Allocates.
    pub(crate) fn new(choice: DenseKernels, n: usize, size: usize) -> Self {
        if !choice.uses_faer(n) {
            return Self::Native;
        }
        let size = size.max(1);
        let bs = blocksize(size, size);
        let qr = nopiv::qr_in_place_scratch::<f64>(size, size, bs, Par::Seq, Default::default());
        let apply =
            apply_block_householder_sequence_on_the_left_in_place_scratch::<f64>(size, bs, size);
        let pivoted =
            colpiv::qr_in_place_scratch::<usize, f64>(size, size, 1, Par::Seq, Default::default());
        let bytes = qr
            .size_bytes()
            .max(apply.size_bytes())
            .max(pivoted.size_bytes());
        let mut k = Self::Faer(Box::new(FaerWork {
            size,
            // Room for the request plus its alignment.
            stack: vec![MaybeUninit::new(0); bytes + 256],
            coeff: vec![0.0; bs * size],
            q2: vec![0.0; size * size],
            zq: vec![0.0; size * size],
            gw: vec![0.0; size * size],
            perm_inv: vec![0; size],
        }));
        k.warm_up(size);
        k
    }

    /// One product at the largest size, so that faer's first-use set-up (cache sizes, the
    /// per-thread packing buffer of its matrix product) happens here, not in a solve.
    fn warm_up(&mut self, n: usize) {
        if let Self::Faer(w) = self {
            let a = vec![1.0; n * n];
            let mut out = std::mem::take(&mut w.zq);
            self.matmul(
                ColMajor::new(&a, n, n, n),
                ColMajor::new(&a, n, n, n),
                ColMajorMut::new(&mut out, n, n, n),
            );
            if let Self::Faer(w) = self {
                w.zq = out;
            }
        }
    }

    /// `out (m × q) = a (m × k) · b (k × q)`, as [`super::linalg::matmul`]. Allocation-free.
    #[inline]
    pub(crate) fn matmul(&self, a: ColMajor, b: ColMajor, out: ColMajorMut) {
        match self {
            Self::Faer(_) if a.rows * a.cols * b.cols >= FAER_MIN_PRODUCT => {
                let (m, q) = (a.rows, b.cols);
                let dst = MatMut::from_column_major_slice_with_stride_mut(out.data, m, q, out.ld);
                let lhs = MatRef::from_column_major_slice_with_stride(a.data, m, a.cols, a.ld);
                let rhs = MatRef::from_column_major_slice_with_stride(b.data, b.rows, q, b.ld);
                faer::linalg::matmul::matmul(dst, Accum::Replace, lhs, rhs, 1.0, Par::Seq);
            }
            _ => super::linalg::matmul(a, b, out),
        }
    }

    /// Column-pivoted Householder QR `A Π = Q R` of `a` (m × q) in place with rank tolerance
    /// `tol`, as [`super::linalg::qr`] with `pivot`: the same layout, `perm`, and rank (the
    /// leading diagonal entries of R with `|R_jj| > tol`, stopping at the first that is not;
    /// faer factors every column, today's kernel stops there, and nothing reads past the rank).
    /// Allocation-free.
    #[inline]
    pub(crate) fn pivoted_qr(
        &mut self,
        a: ColMajorMut,
        tau: &mut [f64],
        perm: &mut [usize],
        norms: &mut [f64],
        tol: f64,
    ) -> usize {
        match self {
            Self::Faer(work) if faer_pivoted(a.rows, a.cols) && a.cols <= work.size => {
                Self::faer_pivoted_qr(work, a, tau, perm, norms, tol)
            }
            _ => qr(a, tau, perm, norms, tol, true),
        }
    }

    /// [`Kernels::pivoted_qr`] on faer.
    fn faer_pivoted_qr(
        work: &mut FaerWork,
        a: ColMajorMut,
        tau: &mut [f64],
        perm: &mut [usize],
        norms: &mut [f64],
        tol: f64,
    ) -> usize {
        let (m, q) = (a.rows, a.cols);
        // faer scales by the largest column norm: a zero (or subnormal) matrix has rank 0 by
        // either kernel, and today's says so without dividing by it.
        let largest = (0..q)
            .map(|j| super::linalg::norm(&a.data[j * a.ld..j * a.ld + m]))
            .fold(0.0, f64::max);
        if largest <= tol.max(1e-290) {
            return qr(a, tau, perm, norms, tol, true);
        }
        let size = m.min(q);
        let ColMajorMut { data, ld, .. } = a;
        let mut mat = MatMut::from_column_major_slice_with_stride_mut(data, m, q, ld);
        let h = MatMut::from_column_major_slice_with_stride_mut(&mut work.coeff, 1, size, 1);
        colpiv::qr_in_place(
            mat.as_mut(),
            h,
            &mut perm[..q],
            &mut work.perm_inv[..q],
            Par::Seq,
            MemStack::new(&mut work.stack),
            Default::default(),
        );
        let mut rank = 0;
        while rank < size && mat[(rank, rank)].abs() > tol {
            // faer's t (H = I − v vᵀ / t): LAPACK's τ = 1/t (t = ∞: H = I).
            tau[rank] = 1.0 / work.coeff[rank];
            rank += 1;
        }
        rank
    }

    /// Householder QR of `G_Wᵀ` (`gw`, nv × w, leading dimension `ld`) in place, as
    /// `linalg::qr` without pivoting (reflectors and τ in its layout, for the multipliers), and
    /// `N = Q[:, w..nv]` into `nmat` (nv × (nv − w), leading dimension `ld`): the basis of the
    /// working set's null space. Allocation-free.
    ///
    /// faer's QR leaves a column whose remaining norm is below `16 (nv − j) ε` of its norm
    /// without a reflector (a staircase R); the active-set method keeps W independent, but if
    /// that happens anyway `G_Wᵀ` is restored and factored by today's kernel, which always
    /// makes w reflectors.
    #[allow(clippy::too_many_arguments)] // reason: LAPACK-style buffers, as `linalg::qr`
    pub(crate) fn working_set_basis(
        &mut self,
        gw: &mut [f64],
        ld: usize,
        nv: usize,
        w: usize,
        tau: &mut [f64],
        perm: &mut [usize],
        norms: &mut [f64],
        nmat: &mut [f64],
    ) {
        let work = match self {
            Self::Faer(work) if nv > w && w > 0 && faer_working_set(nv) => Some(work),
            _ => None,
        };
        if let Some(work) = work {
            if Self::faer_working_set_basis(work, gw, ld, nv, w, tau, nmat) {
                return;
            }
        }
        qr(
            ColMajorMut::new(gw, ld, nv, w),
            tau,
            perm,
            norms,
            0.0,
            false,
        );
        for (k, j) in (w..nv).enumerate() {
            q_column(gw, ld, nv, tau, w, j, &mut nmat[k * ld..]);
        }
    }

    /// [`Kernels::working_set_basis`] on faer; false (with `gw` restored) if faer's QR found
    /// fewer than w independent columns.
    fn faer_working_set_basis(
        work: &mut FaerWork,
        gw: &mut [f64],
        ld: usize,
        nv: usize,
        w: usize,
        tau: &mut [f64],
        nmat: &mut [f64],
    ) -> bool {
        debug_assert!(nv <= work.size);
        for j in 0..w {
            work.gw[j * nv..(j + 1) * nv].copy_from_slice(&gw[j * ld..j * ld + nv]);
        }
        let bs = blocksize(nv, w);
        let mut a = MatMut::from_column_major_slice_with_stride_mut(gw, nv, w, ld);
        let mut h = MatMut::from_column_major_slice_with_stride_mut(&mut work.coeff, bs, w, bs);
        let info = nopiv::qr_in_place(
            a.as_mut(),
            h.as_mut(),
            Par::Seq,
            MemStack::new(&mut work.stack),
            Default::default(),
        );
        if info.rank < w {
            for j in 0..w {
                gw[j * ld..j * ld + nv].copy_from_slice(&work.gw[j * nv..(j + 1) * nv]);
            }
            return false;
        }
        // Block j0.. holds its reflectors' t on its diagonal: LAPACK's τ = 1/t (t = ∞: H = I).
        for (j, t) in tau[..w].iter_mut().enumerate() {
            *t = 1.0 / h[(j % bs, j)];
        }
        let q = nv - w;
        let mut n = MatMut::from_column_major_slice_with_stride_mut(nmat, nv, q, ld);
        n.fill(0.0);
        for k in 0..q {
            n[(w + k, k)] = 1.0;
        }
        apply_block_householder_sequence_on_the_left_in_place_with_conj(
            a.as_ref(),
            h.as_ref(),
            Conj::No,
            n,
            Par::Seq,
            MemStack::new(&mut work.stack),
        );
        true
    }

    /// `Z ← Z Q[:, rank..r]`, as [`NullSpace::eliminate_qr`]: faer forms `Q₂` once and takes one
    /// matrix product instead of a matrix–vector product per kept column. Allocation-free.
    pub(crate) fn eliminate_qr(
        &mut self,
        ns: &mut NullSpace,
        qr: &[f64],
        ldq: usize,
        tau: &[f64],
        rank: usize,
    ) {
        let (n, r) = (ns.n, ns.r);
        let w = match self {
            Self::Faer(w) if n * r * (r - rank) >= FAER_MIN_PRODUCT => w,
            _ => return ns.eliminate_qr(qr, ldq, tau, rank),
        };
        if rank == 0 {
            return;
        }
        let keep = r - rank;
        for k in 0..keep {
            q_column(qr, ldq, r, tau, rank, rank + k, &mut w.q2[k * n..]);
        }
        if keep > 0 {
            let dst = MatMut::from_column_major_slice_with_stride_mut(&mut w.zq, n, keep, n);
            let z = MatRef::from_column_major_slice_with_stride(&ns.z, n, r, n);
            let q2 = MatRef::from_column_major_slice_with_stride(&w.q2, r, keep, n);
            faer::linalg::matmul::matmul(dst, Accum::Replace, z, q2, 1.0, Par::Seq);
            ns.z[..keep * n].copy_from_slice(&w.zq[..keep * n]);
        }
        ns.r = keep;
        ns.identity = false;
    }
}

#[cfg(test)]
mod tests {
    use super::super::linalg::tests::lcg;
    use super::*;
    use std::time::Instant;

    /// faer's column-pivoted QR, for the timing comparison only.
    fn faer_pivoted_qr(a: &mut [f64], m: usize, q: usize, perm: &mut [usize]) {
        use faer::linalg::qr::col_pivoting::factor as colpiv;
        let size = m.min(q);
        let req = colpiv::qr_in_place_scratch::<usize, f64>(m, q, 1, Par::Seq, Default::default());
        thread_local! {
            static BUF: std::cell::RefCell<Vec<MaybeUninit<u8>>> = const { std::cell::RefCell::new(Vec::new()) };
        }
        BUF.with(|b| {
            let mut b = b.borrow_mut();
            b.resize(req.size_bytes() + 256, MaybeUninit::new(0));
            let mut coeff = [0.0; 256];
            let mut inv = [0usize; 256];
            colpiv::qr_in_place(
                MatMut::from_column_major_slice_with_stride_mut(a, m, q, m),
                MatMut::from_column_major_slice_with_stride_mut(&mut coeff[..size], 1, size, 1),
                &mut perm[..q],
                &mut inv[..q],
                Par::Seq,
                MemStack::new(&mut b),
                Default::default(),
            );
        });
    }

    /// Timings of each kernel at the cascade's shapes (release: `cargo test --release --lib
    /// kernel_timings -- --ignored --nocapture`).
    #[test]
    #[ignore = "timing, not a check"]
    fn kernel_timings() {
        let mut s = 3;
        for (m, q) in [
            (6, 7),
            (15, 30),
            (30, 60),
            (60, 120),
            (120, 60),
            (60, 36),
            (30, 15),
            (14, 7),
            (30, 10),
            (60, 20),
            (60, 40),
            (120, 40),
            (120, 80),
            (120, 120),
            (20, 60),
            (20, 120),
            (30, 120),
            (33, 150),
            (40, 40),
            (60, 4),
            (150, 4),
            (150, 8),
            (150, 30),
        ] {
            let a0: Vec<f64> = (0..m * q).map(|_| lcg(&mut s)).collect();
            let mut a = a0.clone();
            let mut tau = vec![0.0; m.max(q)];
            let mut perm = vec![0; q];
            let mut norms = vec![0.0; 2 * q];
            let mut t = [0.0; 2];
            for (i, choice) in [DenseKernels::Native, DenseKernels::Faer]
                .into_iter()
                .enumerate()
            {
                let reps = (2_000_000 / (m * q * q.min(m))).max(20);
                let t0 = Instant::now();
                for _ in 0..reps {
                    a.copy_from_slice(&a0);
                    if choice == DenseKernels::Native {
                        let a = ColMajorMut::new(&mut a, m, m, q);
                        std::hint::black_box(qr(a, &mut tau, &mut perm, &mut norms, 1e-10, true));
                    } else {
                        faer_pivoted_qr(&mut a, m, q, &mut perm);
                    }
                    std::hint::black_box(&a);
                }
                t[i] = t0.elapsed().as_secs_f64() * 1e6 / reps as f64;
            }
            let b0: Vec<f64> = (0..q * q).map(|_| lcg(&mut s)).collect();
            let mut out = vec![0.0; m * q];
            let mut tm = [0.0; 2];
            for (i, choice) in [DenseKernels::Native, DenseKernels::Faer]
                .into_iter()
                .enumerate()
            {
                let k = Kernels::new(choice, m.max(q), q);
                let reps = (2_000_000 / (m * q * q)).max(20);
                let t0 = Instant::now();
                for _ in 0..reps {
                    k.matmul(
                        ColMajor::new(&a0, m, m, q),
                        ColMajor::new(&b0, q, q, q),
                        ColMajorMut::new(&mut out, m, m, q),
                    );
                    std::hint::black_box(&out);
                }
                tm[i] = t0.elapsed().as_secs_f64() * 1e6 / reps as f64;
            }
            if q < m {
                // The working set's QR and null-space basis, G_Wᵀ m × q.
                let mut nmat = vec![0.0; m * m];
                let mut tw = [0.0; 2];
                for (i, choice) in [DenseKernels::Native, DenseKernels::Faer]
                    .into_iter()
                    .enumerate()
                {
                    let mut k = Kernels::new(choice, m, m);
                    let reps = (2_000_000 / (m * m * q)).max(20);
                    let t0 = Instant::now();
                    for _ in 0..reps {
                        a.copy_from_slice(&a0);
                        k.working_set_basis(
                            &mut a, m, m, q, &mut tau, &mut perm, &mut norms, &mut nmat,
                        );
                        std::hint::black_box(&nmat);
                    }
                    tw[i] = t0.elapsed().as_secs_f64() * 1e6 / reps as f64;
                }
                println!(
                    "{m:>4}×{q:<4} working-set QR + N native {:>8.2} µs faer {:>8.2} µs",
                    tw[0], tw[1]
                );
            }
            println!(
                "{m:>4}×{q:<4} pivoted QR native {:>8.2} µs faer {:>8.2} µs | ({m}×{q})·({q}×{q}) native {:>8.2} µs faer {:>8.2} µs",
                t[0], t[1], tm[0], tm[1]
            );
        }
    }
}
