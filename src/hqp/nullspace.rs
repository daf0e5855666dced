//! The null-space cascade's basis updates: `χ = χ₀ + Z z` with Z (n × r) an orthonormal basis of
//! the null space of every equality so far. Eliminating rows `M` (given in z-coordinates) replaces
//! Z by `Z Q₂`, Q₂ an orthonormal basis of `null(M)`; all allocation-free.

use super::kernels::Kernels;
use super::linalg::{
    apply_reflector, make_reflector, matvec, matvec_t, q_column, ColMajor, ColMajorMut,
};

/// The orthonormal basis Z of the current null space, n × r (column-major, leading dimension n),
/// and the scratch its updates need.
#[derive(Clone, Debug)]
pub(crate) struct NullSpace {
    /// Number of variables.
    pub n: usize,
    /// Current dimension r.
    pub r: usize,
    /// Z, n × r used out of n × n.
    pub z: Vec<f64>,
    /// Z is still the identity (no elimination since [`NullSpace::reset`]): products with it
    /// are copies, which saves level 1 of an HQP without equalities two n × n products.
    pub identity: bool,
    tmp: Vec<f64>,
    w: Vec<f64>,
    v: Vec<f64>,
}

impl NullSpace {
    pub(crate) fn new(n: usize) -> Self {
        let mut s = Self {
            n,
            r: n,
            z: vec![0.0; n * n],
            identity: true,
            tmp: vec![0.0; n * n],
            w: vec![0.0; n],
            v: vec![0.0; n],
        };
        s.reset();
        s
    }

    /// `Z = I`, r = n.
    pub(crate) fn reset(&mut self) {
        let n = self.n;
        self.r = n;
        self.identity = true;
        self.z.fill(0.0);
        for i in 0..n {
            self.z[i + i * n] = 1.0;
        }
    }

    /// Keeps only `null(M)` given the pivoted QR `Mᵀ Π = Q R` of rank `rank` (in `qr`, r × p,
    /// leading dimension `ldq`, reflectors `tau`): `Z ← Z Q[:, rank..r]`.
    pub(crate) fn eliminate_qr(&mut self, qr: &[f64], ldq: usize, tau: &[f64], rank: usize) {
        let (n, r) = (self.n, self.r);
        if rank == 0 {
            return;
        }
        let keep = r - rank;
        for k in 0..keep {
            q_column(qr, ldq, r, tau, rank, rank + k, &mut self.w);
            let out = &mut self.tmp[k * n..(k + 1) * n];
            times_z(&self.z, self.identity, n, r, &self.w[..r], out);
        }
        self.z[..keep * n].copy_from_slice(&self.tmp[..keep * n]);
        self.r = keep;
        self.identity = false;
    }

    /// Keeps only the orthogonal complement of the single z-coordinate row `v` (dim r, non-zero):
    /// with the reflector P mapping v to a multiple of e₁, `Z ← (Z P)[:, 1..]`.
    pub(crate) fn eliminate_vector(&mut self, v: &[f64]) {
        let (n, r) = (self.n, self.r);
        if r == 0 {
            return;
        }
        let u = &mut self.v[..r];
        u.copy_from_slice(&v[..r]);
        let tau = make_reflector(u);
        u[0] = 1.0;
        // Column j of Z P is Z (P e_j); P e_j = e_j − τ u u_j.
        for j in 1..r {
            let w = &mut self.w[..r];
            w.fill(0.0);
            w[j] = 1.0;
            apply_reflector(&u[1..], tau, w);
            let out = &mut self.tmp[(j - 1) * n..j * n];
            times_z(&self.z, self.identity, n, r, &self.w[..r], out);
        }
        self.z[..(r - 1) * n].copy_from_slice(&self.tmp[..(r - 1) * n]);
        self.r = r - 1;
        self.identity = false;
    }

    /// `out = A Z` (A m × n, out m × r) by `kernels`, a copy while Z is the identity.
    pub(crate) fn right_multiply(&self, kernels: &Kernels, a: ColMajor, out: ColMajorMut) {
        if self.identity {
            for j in 0..self.n {
                let src = &a.data[j * a.ld..j * a.ld + a.rows];
                out.data[j * out.ld..j * out.ld + a.rows].copy_from_slice(src);
            }
        } else {
            kernels.matmul(a, ColMajor::new(&self.z, self.n, self.n, self.r), out);
        }
    }

    /// `out = Zᵀ x` (x dim n, out dim r), a copy while Z is the identity.
    pub(crate) fn transpose_times(&self, x: &[f64], out: &mut [f64]) {
        if self.identity {
            out[..self.n].copy_from_slice(&x[..self.n]);
        } else {
            matvec_t(&self.z, self.n, self.n, self.r, x, out);
        }
    }

    /// `out = Z x` (dim n; x dim r), a copy while Z is the identity.
    pub(crate) fn times(&self, x: &[f64], out: &mut [f64]) {
        times_z(&self.z, self.identity, self.n, self.r, x, out);
    }
}

/// `out = Z x` for Z (n × r, leading dimension n), a copy if `identity` (then r = n).
fn times_z(z: &[f64], identity: bool, n: usize, r: usize, x: &[f64], out: &mut [f64]) {
    if identity {
        out[..n].copy_from_slice(&x[..n]);
    } else {
        matvec(z, n, n, r, x, out);
    }
}
