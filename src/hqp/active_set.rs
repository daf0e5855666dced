//! Primal active-set method for one reduced level of the cascade: the convex, possibly
//! rank-deficient least-squares QP
//!
//! ```text
//! min_z ½‖H z − g‖² + cᵀz   s.t.   lo ≤ G z ≤ hi   (rows two-sided, ±∞ allowed)
//! ```
//!
//! started from a feasible `z`. Each iteration solves the level on the face of the working set W
//! (the rows held at a bound) exactly, by orthogonal factorisations only, so that `HᵀH` is never
//! formed and rank deficiency costs no accuracy:
//!
//! - `N`: an orthonormal basis of `null(G_W)` (Householder QR of `G_Wᵀ`; when every row of W is a
//!   coordinate row, N is a set of unit vectors and no factorisation is needed);
//! - `B = H N = Q [R₁ R₂] Πᵀ` by pivoted QR, whose rank ρ is decided by `rank_tolerance · ‖H‖_F`;
//!   for ρ < dim N a second QR, `[R₁ R₂]ᵀ = V [L; 0]`, completes the orthogonal decomposition;
//! - the step is the **minimum-norm** minimiser of the face problem (the pseudo-inverse step, the
//!   limit of a Tikhonov-damped step as the damping goes to 0), unless the linear term has a
//!   component in the flat directions `N Π V₂` of the face: then the objective falls linearly
//!   along `d = −(flat part of c)` and the step is that ray, cut by the first blocking row (no
//!   blocking row: the level is unbounded below).
//!
//! A full step reaches the face's minimiser; the multipliers of W then come from the same QR of
//! `G_Wᵀ`. A row with a wrong-signed multiplier (beyond `optimality_tolerance` times the gradient
//! scale) is dropped; rows with `lo = hi` are never dropped.
//!
//! Every non-zero step is a strict descent (the minimum-norm minimiser is 0 whenever 0 already
//! minimises the face problem), so the method can only cycle through zero-length steps at a
//! degenerate point. **Anti-cycling**: the ratio test takes the smallest row index among equal
//! step lengths, and from a zero-length step until the next step of positive length the dropped
//! row is the one of smallest index with a wrong-signed multiplier (Bland's least-index rule)
//! instead of the most negative one. `max_iterations` bounds the loop regardless.
//!
//! A row is added only if the step moves it by more than `rank_tolerance · ‖p‖` (rows are unit
//! vectors in χ-space, so this is a distance), which keeps W linearly independent: rows parallel
//! to W, duplicates and rows that are constant on the face are never added.
//!
//! Two shortcuts, both exact: with one variable (level 2 of a 6-D level 1 on 7 joints) every row
//! is an interval on z and the optimum is the clamped scalar least-squares step; when every row
//! is a bound on its own coordinate (level 1 with box bounds only), the method starts from the
//! unconstrained minimum-norm step clamped into the box, with the clamped bounds as W (a crash
//! start: valid for any feasible point and independent W, and usually W is then already the
//! optimal active set). The first step from an empty W reuses the caller's QR of `Hᵀ`.
//!
//! A warm start, when the caller has one: the working set a previous, similar problem ended with
//! (the last control period's). Its face minimiser, if it satisfies every other row, is a valid
//! start and usually the optimum; otherwise the cold start runs ([`ActiveSet::warm_start`]).

use super::kernels::Kernels;
use super::linalg::{
    amax, apply_q, apply_qt, axpy, col, dot, matvec, matvec_t, norm, qr, solve_upper,
    solve_upper_t, ColMajor, ColMajorMut,
};

/// One reduced QP, borrowed from the caller's buffers (all column-major).
pub(crate) struct QpView<'a> {
    /// Number of variables.
    pub nv: usize,
    /// Rows of H.
    pub mh: usize,
    /// `H`, mh × nv, leading dimension `ldh`.
    pub h: &'a [f64],
    /// Leading dimension of `h`.
    pub ldh: usize,
    /// `g`, dim mh.
    pub g: &'a [f64],
    /// Linear term `c`, dim nv.
    pub c: &'a [f64],
    /// Number of constraint rows.
    pub nr: usize,
    /// `G`, nr × nv, leading dimension `ldr`.
    pub rows: &'a [f64],
    /// Leading dimension of `rows`.
    pub ldr: usize,
    /// Lower bounds of `G z`, dim nr (−∞ allowed).
    pub lo: &'a [f64],
    /// Upper bounds of `G z`, dim nr (+∞ allowed).
    pub hi: &'a [f64],
    /// The caller's pivoted QR of `Hᵀ`, if it has one: used for the first step (W = ∅).
    pub ht: Option<HtFactor<'a>>,
}

/// A pivoted QR `Hᵀ Π = Q R` (nv × mh) from [`super::linalg::qr`], with the same rank tolerance
/// as the solve (`rank_tolerance · ‖H‖_F`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct HtFactor<'a> {
    /// Reflectors and R, leading dimension `ld`.
    pub qr: &'a [f64],
    /// Leading dimension of `qr`.
    pub ld: usize,
    /// Reflector coefficients.
    pub tau: &'a [f64],
    /// Column permutation (rows of H).
    pub perm: &'a [usize],
    /// Numerical rank.
    pub rank: usize,
}

/// Tolerances and limits of one solve.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tolerances {
    /// Relative rank threshold (see [`super::HqpSettings::rank_tolerance`]).
    pub rank: f64,
    /// Relative multiplier threshold (see [`super::HqpSettings::optimality_tolerance`]).
    pub optimality: f64,
    /// Iteration limit.
    pub max_iterations: usize,
}

/// How a solve ended. In every case `z` is feasible and no worse than the start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum QpOutcome {
    /// The KKT conditions hold.
    Optimal,
    /// The objective decreases without bound along a feasible ray.
    Unbounded,
    /// `max_iterations` reached.
    IterationLimit,
    /// A non-finite value appeared; `z` is the last finite iterate.
    NumericalError,
}

const NOT_COORD: usize = usize::MAX;

/// Preallocated buffers for QPs of up to `nv_max` variables, `mh_max` objective rows and `nr_max`
/// constraint rows. [`ActiveSet::solve`] allocates nothing.
#[derive(Clone, Debug)]
pub(crate) struct ActiveSet {
    nv_max: usize,
    mh_max: usize,
    /// Row usable (not constant on z-space, not both bounds infinite).
    row_ok: Vec<bool>,
    /// Column of a coordinate row (a single entry ±1), or `NOT_COORD`.
    coord: Vec<usize>,
    /// Every row is a coordinate row (then `G x` is a gather).
    all_coord: bool,
    /// Every usable row is a coordinate row of its own column (a plain box: crash start).
    box_only: bool,
    /// Usable row of each column (box case).
    col_row: Vec<usize>,
    in_w: Vec<bool>,
    /// Working set: row indices, side (+1 upper, −1 lower) and "equality" (lo = hi).
    w_rows: Vec<usize>,
    w_side: Vec<f64>,
    w_len: usize,
    /// `G z` and `G p`.
    gz: Vec<f64>,
    gp: Vec<f64>,
    res: Vec<f64>,
    grad: Vec<f64>,
    p: Vec<f64>,
    u: Vec<f64>,
    z_prev: Vec<f64>,
    /// QR of `G_Wᵀ` (nv × w, ld nv_max) and the null-space basis N (nv × q, ld nv_max).
    gw: Vec<f64>,
    tau_g: Vec<f64>,
    perm_g: Vec<usize>,
    nmat: Vec<f64>,
    /// Coordinate path: N is the unit vectors of `free`.
    free: Vec<usize>,
    coord_path: bool,
    q: usize,
    /// Pivoted QR of `B = H N` (mh × q, ld mh_max).
    bmat: Vec<f64>,
    tau_b: Vec<f64>,
    perm_b: Vec<usize>,
    /// QR of `[R₁ R₂]ᵀ` (q × ρ, ld nv_max).
    vmat: Vec<f64>,
    tau_v: Vec<f64>,
    perm_v: Vec<usize>,
    norms: Vec<f64>,
    tm: Vec<f64>,
    t1: Vec<f64>,
    t2: Vec<f64>,
    /// The products `H N` and the working set's QR: today's kernels or faer's (`kernels.rs`).
    kernels: Kernels,
}

/// Result of the face subproblem.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Step {
    /// Step to the face's minimiser.
    Newton,
    /// Linear descent along a flat direction.
    Ray,
}

impl ActiveSet {
    /// Buffers for QPs of up to `nv_max` variables, `mh_max` objective rows, `nr_max` rows.
    pub(crate) fn new(nv_max: usize, mh_max: usize, nr_max: usize, kernels: Kernels) -> Self {
        let nv = nv_max.max(1);
        let mh = mh_max.max(1);
        Self {
            nv_max: nv,
            mh_max: mh,
            row_ok: vec![false; nr_max],
            coord: vec![NOT_COORD; nr_max],
            all_coord: false,
            box_only: false,
            col_row: vec![NOT_COORD; nv],
            in_w: vec![false; nr_max],
            w_rows: vec![0; nv],
            w_side: vec![0.0; nv],
            w_len: 0,
            gz: vec![0.0; nr_max],
            gp: vec![0.0; nr_max],
            res: vec![0.0; mh],
            grad: vec![0.0; nv],
            p: vec![0.0; nv],
            u: vec![0.0; nv],
            z_prev: vec![0.0; nv],
            gw: vec![0.0; nv * nv],
            tau_g: vec![0.0; nv],
            perm_g: vec![0; nv],
            nmat: vec![0.0; nv * nv],
            free: vec![0; nv],
            coord_path: true,
            q: 0,
            bmat: vec![0.0; mh * nv],
            tau_b: vec![0.0; nv],
            perm_b: vec![0; nv],
            vmat: vec![0.0; nv * nv],
            tau_v: vec![0.0; nv],
            perm_v: vec![0; nv],
            norms: vec![0.0; 2 * nv],
            tm: vec![0.0; mh],
            t1: vec![0.0; nv],
            t2: vec![0.0; nv],
            kernels,
        }
    }

    /// Minimises `qp` from the feasible point `z` (dim nv), which it overwrites with the result.
    /// `hint`, if given (one entry per row: −1 at its lower bound, +1 at its upper, 0 free), is
    /// the working set to try first ([`ActiveSet::warm_start`]); the method's result does not
    /// depend on it beyond round-off. Returns the outcome and the number of iterations.
    /// Allocation-free.
    pub(crate) fn solve(
        &mut self,
        qp: &QpView,
        z: &mut [f64],
        tol: &Tolerances,
        hint: Option<&[i8]>,
    ) -> (QpOutcome, usize) {
        debug_assert!(qp.nv <= self.nv_max && qp.mh <= self.mh_max && qp.nr <= self.row_ok.len());
        let nv = qp.nv;
        let z = &mut z[..nv];
        let h_scale = frobenius(qp.h, qp.ldh, qp.mh, nv);
        let c_norm = norm(&qp.c[..nv]);
        if !h_scale.is_finite() || !c_norm.is_finite() {
            return (QpOutcome::NumericalError, 0);
        }
        self.classify_rows(qp, tol.rank);
        self.w_len = 0;
        self.update_values(qp, z);
        // Gradient scale, fixed for the whole solve so that every decision uses the same yardstick.
        let gamma = h_scale * norm(&self.res[..qp.mh]) + c_norm + f64::MIN_POSITIVE;
        let flat_tol = tol.rank * gamma;
        let mult_tol = tol.optimality * gamma;
        let rank_tol = tol.rank * h_scale;
        if nv == 1 {
            return (self.solve_scalar(qp, z, flat_tol), 1);
        }
        let mut degenerate = false;
        let mut first = 1;
        if let Some(hint) = hint {
            self.z_prev[..nv].copy_from_slice(z);
            if self.warm_start(qp, z, hint, tol.rank, rank_tol, flat_tol) {
                // At the face's minimiser with W factored: the multipliers decide at once.
                match self.drop_candidate(qp, mult_tol, false) {
                    None => return (QpOutcome::Optimal, 1),
                    Some(k) => self.remove(k),
                }
                first = 2;
            } else {
                z.copy_from_slice(&self.z_prev[..nv]);
                self.w_len = 0;
                self.in_w[..qp.nr].fill(false);
                self.update_values(qp, z);
            }
        }
        if first == 1 && self.box_only && qp.nr > 0 {
            self.z_prev[..nv].copy_from_slice(z);
            if self.crash_box(qp, z, rank_tol, flat_tol) {
                if z.iter().all(|v| v.is_finite()) {
                    self.update_values(qp, z);
                    first = 2;
                } else {
                    z.copy_from_slice(&self.z_prev[..nv]);
                    self.w_len = 0;
                    self.in_w[..qp.nr].fill(false);
                }
            }
        }

        for iter in first..=tol.max_iterations {
            self.factor_working_set(qp);
            let step = self.face_step(qp, z, rank_tol, flat_tol);
            let p_inf = amax(&self.p[..nv]);
            if !p_inf.is_finite() {
                return (QpOutcome::NumericalError, iter);
            }
            if step == Step::Newton && p_inf <= 1e-14 * (1.0 + amax(z)) {
                match self.drop_candidate(qp, mult_tol, degenerate) {
                    None => return (QpOutcome::Optimal, iter),
                    Some(k) => {
                        self.remove(k);
                        continue;
                    }
                }
            }
            // Ratio test (smallest index wins ties).
            rows_times(qp, self.all_coord, &self.coord, &self.p, &mut self.gp);
            let thr = tol.rank * norm(&self.p[..nv]);
            let mut alpha = f64::INFINITY;
            let mut block = None;
            for i in 0..qp.nr {
                if !self.row_ok[i] || self.in_w[i] {
                    continue;
                }
                let a = self.gp[i];
                let (room, rate, side) = if a > thr && qp.hi[i] < f64::INFINITY {
                    (qp.hi[i] - self.gz[i], a, 1.0)
                } else if a < -thr && qp.lo[i] > f64::NEG_INFINITY {
                    (self.gz[i] - qp.lo[i], -a, -1.0)
                } else {
                    continue;
                };
                let ai = room.max(0.0) / rate;
                if ai < alpha {
                    alpha = ai;
                    block = Some((i, side));
                }
            }
            let full = step == Step::Newton && alpha >= 1.0;
            if full {
                alpha = 1.0;
                block = None;
            } else if block.is_none() {
                return (QpOutcome::Unbounded, iter);
            }
            self.z_prev[..nv].copy_from_slice(z);
            axpy(alpha, &self.p[..nv], z);
            if z.iter().any(|v| !v.is_finite()) {
                z.copy_from_slice(&self.z_prev[..nv]);
                return (QpOutcome::NumericalError, iter);
            }
            degenerate = alpha * p_inf <= 1e-15 * (1.0 + amax(z));
            self.update_values(qp, z);
            if let Some((i, side)) = block {
                self.add(i, side);
            } else {
                // At the face's minimiser; W is unchanged, so its factorisation still holds.
                match self.drop_candidate(qp, mult_tol, degenerate) {
                    None => return (QpOutcome::Optimal, iter),
                    Some(k) => self.remove(k),
                }
            }
        }
        (QpOutcome::IterationLimit, tol.max_iterations)
    }

    /// Marks usable rows and coordinate rows.
    fn classify_rows(&mut self, qp: &QpView, rank_tol: f64) {
        self.all_coord = true;
        self.box_only = true;
        self.col_row[..qp.nv].fill(NOT_COORD);
        for i in 0..qp.nr {
            self.in_w[i] = false;
            let mut n2 = 0.0;
            let mut nnz = 0;
            let mut last = 0;
            for j in 0..qp.nv {
                let v = qp.rows[i + j * qp.ldr];
                if v != 0.0 {
                    n2 += v * v;
                    nnz += 1;
                    last = j;
                }
            }
            let bounded = qp.lo[i] > f64::NEG_INFINITY || qp.hi[i] < f64::INFINITY;
            self.row_ok[i] = bounded && n2.sqrt() > rank_tol;
            self.coord[i] = if nnz == 1 && qp.rows[i + last * qp.ldr].abs() == 1.0 {
                last
            } else {
                NOT_COORD
            };
            self.all_coord &= self.coord[i] != NOT_COORD;
            if self.row_ok[i] {
                match self.coord[i] {
                    NOT_COORD => self.box_only = false,
                    j if self.col_row[j] != NOT_COORD => self.box_only = false,
                    j => self.col_row[j] = i,
                }
            }
        }
    }

    /// One variable (level 2 of a 6-D level 1 on 7 joints): every row bounds z to an interval, so
    /// the optimum is the scalar least-squares minimiser clamped to their intersection (or, with
    /// no curvature, the end the linear term points to). Exact; z = 0 lies in the interval.
    fn solve_scalar(&mut self, qp: &QpView, z: &mut [f64], flat_tol: f64) -> QpOutcome {
        let (mut a, mut b) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..qp.nr {
            if !self.row_ok[i] {
                continue;
            }
            let r = qp.rows[i];
            let (l, u) = ((qp.lo[i] - self.gz[i]) / r, (qp.hi[i] - self.gz[i]) / r);
            let (l, u) = if r > 0.0 { (l, u) } else { (u, l) };
            a = a.max(l);
            b = b.min(u);
        }
        // z is feasible: round-off must not move the interval past it.
        let (a, b) = (a.min(0.0), b.max(0.0));
        let h = &qp.h[..qp.mh];
        let hh = dot(h, h);
        // Slope and curvature at the current z (res = H z − g).
        let slope = dot(h, &self.res[..qp.mh]) + qp.c[0];
        let step = if hh > 0.0 {
            -slope / hh
        } else if slope.abs() > flat_tol {
            -slope * f64::INFINITY
        } else {
            0.0
        };
        let step = step.max(a).min(b);
        if !step.is_finite() {
            return QpOutcome::Unbounded;
        }
        z[0] += step;
        QpOutcome::Optimal
    }

    /// Crash start for a plain box: the unconstrained (minimum-norm) step, clamped into the box,
    /// with the clamped bounds as the initial working set. Any feasible start with independent
    /// working rows is valid for the primal method; this one is usually the optimum's active set
    /// already, which saves one iteration per active bound. Returns whether it moved z.
    fn crash_box(&mut self, qp: &QpView, z: &mut [f64], rank_tol: f64, flat_tol: f64) -> bool {
        self.w_len = 0;
        self.factor_working_set(qp);
        if self.face_step(qp, z, rank_tol, flat_tol) != Step::Newton {
            return false;
        }
        for (j, zj) in z.iter_mut().enumerate().take(qp.nv) {
            let target = *zj + self.p[j];
            let i = self.col_row[j];
            *zj = target;
            if i == NOT_COORD {
                continue;
            }
            // Row i is s·z_j with s = ±1.
            let s = qp.rows[i + j * qp.ldr];
            let v = s * target;
            if v > qp.hi[i] {
                *zj = qp.hi[i] * s;
                self.add(i, 1.0);
            } else if v < qp.lo[i] {
                *zj = qp.lo[i] * s;
                self.add(i, -1.0);
            }
        }
        true
    }

    /// Warm start from the working set of a previous, similar problem (`hint`: −1/+1 for a row
    /// held at its lower/upper bound, 0 free): put those rows in W, project z onto their face
    /// (the nearest point with `G_W z = bound_W`), and step to the face's minimiser. If that point
    /// satisfies every other row, it is a valid start for the primal method (feasible, W active
    /// and independent), usually already optimal: one iteration instead of one per active row.
    /// Returns false (z and W to be reset by the caller) when the hint does not fit this problem:
    /// a row unusable or unbounded on its side, W dependent (a repeated coordinate, or a pivot of
    /// `G_Wᵀ` below `√rank_tolerance`), a flat face, or a minimiser outside another row's bounds.
    fn warm_start(
        &mut self,
        qp: &QpView,
        z: &mut [f64],
        hint: &[i8],
        rank_rel: f64,
        rank_tol: f64,
        flat_tol: f64,
    ) -> bool {
        let nv = qp.nv;
        self.w_len = 0;
        // `free` as scratch until W is factored: 1 marks a column already bounded in W.
        self.free[..nv].fill(0);
        for (i, &side) in hint.iter().enumerate().take(qp.nr) {
            if side == 0 || !self.row_ok[i] {
                continue;
            }
            let bound = if side > 0 { qp.hi[i] } else { qp.lo[i] };
            let repeated = match self.coord[i] {
                NOT_COORD => false,
                j => std::mem::replace(&mut self.free[j], 1) == 1,
            };
            if !bound.is_finite() || repeated || self.w_len == nv {
                return false;
            }
            self.add(i, f64::from(side.signum()));
        }
        if self.w_len == 0 {
            return false;
        }
        self.factor_working_set(qp);
        let (w, ld) = (self.w_len, self.nv_max);
        if self.coord_path {
            for k in 0..w {
                let i = self.w_rows[k];
                let j = self.coord[i];
                let bound = if self.w_side[k] > 0.0 {
                    qp.hi[i]
                } else {
                    qp.lo[i]
                };
                z[j] = bound * qp.rows[i + j * qp.ldr];
            }
        } else {
            let pivot_tol = rank_rel.sqrt();
            if (0..w).any(|k| self.gw[k + k * ld].abs() <= pivot_tol) {
                return false;
            }
            // z += Q₁ R⁻ᵀ (bound_W − G_W z), with G_Wᵀ = Q₁ R.
            for k in 0..w {
                let i = self.w_rows[k];
                let bound = if self.w_side[k] > 0.0 {
                    qp.hi[i]
                } else {
                    qp.lo[i]
                };
                self.u[k] = bound - self.gz[i];
            }
            solve_upper_t(&self.gw, ld, w, &mut self.u);
            self.u[w..nv].fill(0.0);
            apply_q(&self.gw, ld, nv, &self.tau_g, w, &mut self.u);
            axpy(1.0, &self.u[..nv], z);
        }
        self.update_values(qp, z);
        if self.face_step(qp, z, rank_tol, flat_tol) != Step::Newton {
            return false;
        }
        axpy(1.0, &self.p[..nv], z);
        if z.iter().any(|v| !v.is_finite()) {
            return false;
        }
        self.update_values(qp, z);
        (0..qp.nr).all(|i| {
            !self.row_ok[i] || self.in_w[i] || (self.gz[i] >= qp.lo[i] && self.gz[i] <= qp.hi[i])
        })
    }

    /// The working set the last solve ended with, in [`ActiveSet::solve`]'s `hint` form (one
    /// entry per row of the last QP, the first `out.len()` of them).
    pub(crate) fn working_set_into(&self, out: &mut [i8]) {
        out.fill(0);
        for (&i, &side) in self.w_rows[..self.w_len].iter().zip(&self.w_side) {
            if let Some(o) = out.get_mut(i) {
                *o = if side > 0.0 { 1 } else { -1 };
            }
        }
    }

    /// `G z` and the residual `H z − g`.
    fn update_values(&mut self, qp: &QpView, z: &[f64]) {
        rows_times(qp, self.all_coord, &self.coord, z, &mut self.gz);
        matvec(qp.h, qp.ldh, qp.mh, qp.nv, z, &mut self.res);
        for (r, g) in self.res[..qp.mh].iter_mut().zip(qp.g) {
            *r -= g;
        }
    }

    fn add(&mut self, row: usize, side: f64) {
        self.w_rows[self.w_len] = row;
        self.w_side[self.w_len] = side;
        self.w_len += 1;
        self.in_w[row] = true;
    }

    fn remove(&mut self, k: usize) {
        self.in_w[self.w_rows[k]] = false;
        for j in k..self.w_len - 1 {
            self.w_rows[j] = self.w_rows[j + 1];
            self.w_side[j] = self.w_side[j + 1];
        }
        self.w_len -= 1;
    }

    /// The null-space basis N of the working set (and the QR of `G_Wᵀ` for the multipliers).
    fn factor_working_set(&mut self, qp: &QpView) {
        let (nv, w, ld) = (qp.nv, self.w_len, self.nv_max);
        self.coord_path = self.w_rows[..w].iter().all(|&i| self.coord[i] != NOT_COORD);
        self.q = nv - w;
        if self.coord_path {
            let mut k = 0;
            for j in 0..nv {
                if !self.w_rows[..w].iter().any(|&i| self.coord[i] == j) {
                    self.free[k] = j;
                    k += 1;
                }
            }
            debug_assert_eq!(k, self.q);
            return;
        }
        for (k, &i) in self.w_rows[..w].iter().enumerate() {
            for j in 0..nv {
                self.gw[j + k * ld] = qp.rows[i + j * qp.ldr];
            }
        }
        self.kernels.working_set_basis(
            &mut self.gw,
            ld,
            nv,
            w,
            &mut self.tau_g,
            &mut self.perm_g,
            &mut self.norms,
            &mut self.nmat,
        );
    }

    /// Puts the face step in `self.p`: the minimum-norm minimiser of the face problem, or a
    /// descent ray along a flat direction carrying part of the linear term.
    fn face_step(&mut self, qp: &QpView, z: &[f64], rank_tol: f64, flat_tol: f64) -> Step {
        let (nv, mh, q) = (qp.nv, qp.mh, self.q);
        let (ldb, ldv) = (self.mh_max, self.nv_max);
        self.p[..nv].fill(0.0);
        if q == 0 {
            return Step::Newton;
        }
        if let Some(ht) = qp.ht.filter(|f| self.w_len == 0 && f.rank == mh && mh > 0) {
            return self.first_step(qp, &ht, flat_tol);
        }
        // B = H N and c̃ = Nᵀ c.
        if self.coord_path {
            for (k, &j) in self.free[..q].iter().enumerate() {
                self.bmat[k * ldb..k * ldb + mh].copy_from_slice(col(qp.h, qp.ldh, mh, j));
                self.t1[k] = qp.c[j];
            }
        } else {
            self.kernels.matmul(
                ColMajor::new(qp.h, qp.ldh, mh, nv),
                ColMajor::new(&self.nmat, ldv, nv, q),
                ColMajorMut::new(&mut self.bmat, ldb, mh, q),
            );
            matvec_t(&self.nmat, ldv, nv, q, qp.c, &mut self.t1);
        }
        let rho = self.kernels.pivoted_qr(
            ColMajorMut::new(&mut self.bmat, ldb, mh, q),
            &mut self.tau_b,
            &mut self.perm_b,
            &mut self.norms,
            rank_tol,
        );
        // c̃ in pivoted order → t2.
        for k in 0..q {
            self.t2[k] = self.t1[self.perm_b[k]];
        }
        // y = (Q_Bᵀ (−res))[0..ρ] → tm.
        for (t, r) in self.tm[..mh].iter_mut().zip(&self.res[..mh]) {
            *t = -r;
        }
        apply_qt(&self.bmat, ldb, mh, &self.tau_b, rho, &mut self.tm);
        let step;
        if rho == q {
            // u_Π = R₁⁻¹ (y − R₁⁻ᵀ c̃_Π).
            solve_upper_t(&self.bmat, ldb, rho, &mut self.t2);
            for k in 0..rho {
                self.u[k] = self.tm[k] - self.t2[k];
            }
            solve_upper(&self.bmat, ldb, rho, &mut self.u);
            step = Step::Newton;
        } else {
            // Complete orthogonal decomposition: [R₁ R₂]ᵀ = V [L; 0].
            for i in 0..rho {
                let c = &mut self.vmat[i * ldv..i * ldv + q];
                for (j, v) in c.iter_mut().enumerate() {
                    *v = if j >= i { self.bmat[i + j * ldb] } else { 0.0 };
                }
            }
            qr(
                ColMajorMut::new(&mut self.vmat, ldv, q, rho),
                &mut self.tau_v,
                &mut self.perm_v,
                &mut self.norms,
                0.0,
                false,
            );
            apply_qt(&self.vmat, ldv, q, &self.tau_v, rho, &mut self.t2);
            let flat = norm(&self.t2[rho..q]);
            if flat > flat_tol {
                for k in 0..q {
                    self.u[k] = if k < rho { 0.0 } else { -self.t2[k] };
                }
                step = Step::Ray;
            } else {
                // T = Lᵀ: a = L⁻ᵀ (y − L⁻¹ V₁ᵀ c̃_Π).
                solve_upper(&self.vmat, ldv, rho, &mut self.t2);
                for k in 0..rho {
                    self.u[k] = self.tm[k] - self.t2[k];
                }
                solve_upper_t(&self.vmat, ldv, rho, &mut self.u);
                self.u[rho..q].fill(0.0);
                step = Step::Newton;
            }
            apply_q(&self.vmat, ldv, q, &self.tau_v, rho, &mut self.u);
        }
        // Undo the column pivoting (u_Π → u in t1) and map to z-space.
        for k in 0..q {
            self.t1[self.perm_b[k]] = self.u[k];
        }
        if self.coord_path {
            for (k, &j) in self.free[..q].iter().enumerate() {
                self.p[j] = self.t1[k];
            }
        } else {
            matvec(&self.nmat, ldv, nv, q, &self.t1, &mut self.p);
        }
        let _ = z;
        step
    }

    /// The face step for W = ∅ from `Hᵀ Π = Q R` of full column rank (H of full row rank):
    /// with `p = Q y`, `H p = Π Rᵀ y₁`, so the minimiser is `y₁ = R⁻ᵀ(−Πᵀ res − R⁻¹ c₁)`,
    /// `y₂ = 0` (minimum norm); if `c₂ = (Qᵀc)₂` is not negligible, the ray `p = −Q₂ c₂`.
    fn first_step(&mut self, qp: &QpView, ht: &HtFactor, flat_tol: f64) -> Step {
        let (nv, mh, rho) = (qp.nv, qp.mh, ht.rank);
        let y = &mut self.u[..nv];
        y.copy_from_slice(&qp.c[..nv]);
        apply_qt(ht.qr, ht.ld, nv, ht.tau, rho, y);
        let step = if norm(&y[rho..]) > flat_tol {
            y[..rho].fill(0.0);
            for v in y[rho..].iter_mut() {
                *v = -*v;
            }
            Step::Ray
        } else {
            solve_upper(ht.qr, ht.ld, rho, y);
            for (v, &row) in y[..mh].iter_mut().zip(ht.perm) {
                *v = -self.res[row] - *v;
            }
            solve_upper_t(ht.qr, ht.ld, rho, y);
            y[rho..].fill(0.0);
            Step::Newton
        };
        apply_q(ht.qr, ht.ld, nv, ht.tau, rho, y);
        self.p[..nv].copy_from_slice(y);
        step
    }

    /// The working-set position of the row to drop, or `None` if every multiplier has the right
    /// sign (then z is optimal). Uses the current factorisation of W and the residual at z.
    fn drop_candidate(&mut self, qp: &QpView, mult_tol: f64, bland: bool) -> Option<usize> {
        let (nv, w) = (qp.nv, self.w_len);
        if w == 0 {
            return None;
        }
        // ∇f = Hᵀ res + c; the multipliers ν solve G_Wᵀ ν = −∇f.
        matvec_t(qp.h, qp.ldh, qp.mh, nv, &self.res, &mut self.grad);
        for (g, c) in self.grad[..nv].iter_mut().zip(qp.c) {
            *g = -(*g + c);
        }
        if self.coord_path {
            for k in 0..w {
                let i = self.w_rows[k];
                let j = self.coord[i];
                self.t1[k] = self.grad[j] / qp.rows[i + j * qp.ldr];
            }
        } else {
            let ld = self.nv_max;
            apply_qt(&self.gw, ld, nv, &self.tau_g, w, &mut self.grad);
            self.t1[..w].copy_from_slice(&self.grad[..w]);
            solve_upper(&self.gw, ld, w, &mut self.t1);
        }
        let mut pick = None;
        let mut most = -mult_tol;
        for k in 0..w {
            let i = self.w_rows[k];
            if qp.lo[i] == qp.hi[i] {
                continue;
            }
            let lambda = self.w_side[k] * self.t1[k];
            if !lambda.is_finite() {
                continue;
            }
            if bland {
                if lambda < -mult_tol && pick.is_none_or(|p: usize| i < self.w_rows[p]) {
                    pick = Some(k);
                }
            } else if lambda < most {
                most = lambda;
                pick = Some(k);
            }
        }
        pick
    }
}

/// `out = G x`: a gather when every row is a coordinate row.
fn rows_times(qp: &QpView, all_coord: bool, coord: &[usize], x: &[f64], out: &mut [f64]) {
    if all_coord {
        for i in 0..qp.nr {
            let j = coord[i];
            out[i] = qp.rows[i + j * qp.ldr] * x[j];
        }
    } else {
        matvec(qp.rows, qp.ldr, qp.nr, qp.nv, x, out);
    }
}

/// Frobenius norm of an m × n block.
pub(crate) fn frobenius(a: &[f64], lda: usize, m: usize, n: usize) -> f64 {
    (0..n)
        .map(|j| {
            let c = col(a, lda, m, j);
            dot(c, c)
        })
        .sum::<f64>()
        .sqrt()
}
