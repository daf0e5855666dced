//! The fast path: the null-space cascade with a dense primal active-set method per level,
//! preallocated for one problem structure and allocation-free per solve.

use super::active_set::{frobenius, ActiveSet, HtFactor, QpOutcome, QpView, Tolerances};
use super::kernels::{DenseKernels, Kernels};
use super::linalg::{apply_q, apply_qt, dot, matvec, norm, solve_upper_t, ColMajor, ColMajorMut};
use super::nullspace::NullSpace;
use super::problem::{Constraints, HqpProblem, HqpStructure};
use super::settings::HqpSettings;
use super::solution::{Carried, HqpSolution, LevelStatus};
use super::working_set::WorkingSets;
use crate::Error;
use nalgebra::{DMatrix, DVector};

/// Dense strict-HQP solver (eq. 1) by the null-space cascade; see the [module docs](super).
///
/// Per solve:
/// 1. **Equalities.** `E χ = f` (rows normalised) gives the particular solution of minimum norm
///    and `Z = null(E)` by pivoted QR of `Eᵀ`.
/// 2. **Feasible start.** With only box bounds, clamping that point into the box is feasible.
///    Otherwise, unless the clamped point already satisfies every row, a phase 1 minimises the
///    violation `Σ dist(rowᵢ)²` over the box with the same active-set method (variables χ and
///    one slack per general row). If the least violation exceeds `feasibility_tolerance`, the
///    constraints are inconsistent: `f` and the violated general bounds are relaxed to their
///    least-violation values (the violation vector of that problem is unique, so the relaxation
///    is well defined), every level is solved on the relaxation and reports `Infeasible`.
/// 3. **Levels.** Level k is the small QP `min ½‖A_k(χ₀ + Z z) − b_k‖² + ℓ_kᵀ Z z` over the box
///    and general rows mapped through `χ₀ + Z z`, solved from `z = 0` (the level above's optimum,
///    hence feasible). Then `χ₀ ← χ₀ + Z z*` and Z loses the row space of `A_k Z` (the
///    optimality equalities `A_k χ = A_k χ*_k` of eq. 1) and, if `Zᵀℓ_k` is not in the row space of
///    `A_k Z`, the direction of its remainder `ℓ_⊥` (the equality `ℓ_⊥ᵀχ = ℓ_⊥ᵀχ*_k`). Both come
///    from one pivoted QR of `(A_k Z)ᵀ`. A level that ends without an optimum (iteration limit,
///    numerical failure, unbounded) still freezes its task value at the returned point, so the
///    levels below cannot worsen it.
///
/// [`DenseHqp::solve`] depends on the problem only, never on the solves before it.
/// [`DenseHqp::solve_from`] also starts each level from a working set the caller keeps (the
/// last solve's, in a control loop), which changes the number of iterations, not the optimum
/// (to round-off); the result depends on the problem and that working set only, so a
/// controller that keeps the working sets in its state replays bit for bit.
#[derive(Clone, Debug)]
pub struct DenseHqp {
    settings: HqpSettings,
    structure: HqpStructure,
    mh_max: usize,
    nr_max: usize,
    solution: HqpSolution,
    carried: Carried,
    /// Normalised general rows C̄ (mc × n), their norms, and the effective normalised bounds
    /// of `C̄ χ`.
    cbar: Vec<f64>,
    cnorm: Vec<f64>,
    c_lower_bar: Vec<f64>,
    c_upper_bar: Vec<f64>,
    /// Normalised equality rows (me × n), norms, effective normalised right-hand side.
    ebar: Vec<f64>,
    enorm: Vec<f64>,
    fbar: Vec<f64>,
    chi0: Vec<f64>,
    chi_prev: Vec<f64>,
    ns: NullSpace,
    /// Level / phase-1 QP: H (mh_max × nv_max), g, c, G (nr_max × nv_max), bounds, z.
    hbuf: Vec<f64>,
    gbuf: Vec<f64>,
    cbuf: Vec<f64>,
    rows: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    zvec: Vec<f64>,
    /// Pivoted QR of `(A_k Z)ᵀ` or `Eᵀ` (n × ·, leading dimension n).
    ht: Vec<f64>,
    tau_h: Vec<f64>,
    perm_h: Vec<usize>,
    norms: Vec<f64>,
    tmp_n: Vec<f64>,
    tmp_m: Vec<f64>,
    active: ActiveSet,
    /// The factorisations and products of the cascade: today's kernels or faer's, by size.
    kernels: Kernels,
}

impl DenseHqp {
    /// Preallocates every buffer for the structure of `problem` (its sizes; its values are not
    /// read), with the kernels [`DenseKernels::Auto`] picks for its size: faer's from
    /// [`super::FAER_MIN_VARIABLES`] variables up where they are allocation-free, today's below.
    /// A solve on the thread that built the solver allocates nothing.
    pub fn new(problem: &HqpProblem, settings: HqpSettings) -> Result<Self, Error> {
        Self::with_kernels(problem, settings, DenseKernels::Auto)
    }

    /// Whether this solver's factorisations and products run on faer's kernels (chosen at
    /// construction, see [`DenseKernels`]).
    pub fn on_faer(&self) -> bool {
        matches!(self.kernels, Kernels::Faer(_))
    }

    /// [`DenseHqp::new`] with the dense kernels chosen by the caller ([`DenseKernels::Native`]
    /// or [`DenseKernels::Faer`] at every size, to compare them); the results agree with each
    /// other to round-off.
    pub fn with_kernels(
        problem: &HqpProblem,
        settings: HqpSettings,
        kernels: DenseKernels,
    ) -> Result<Self, Error> {
        settings.validate()?;
        problem.validate_sizes()?;
        let structure = problem.structure();
        let HqpStructure {
            n,
            general_rows: mc,
            equality_rows: me,
            ..
        } = structure;
        let level_rows = &structure.level_rows;
        let phase1 = mc > 0 || me > 0;
        let nv_max = if phase1 { n + mc } else { n };
        let mh_max = level_rows
            .iter()
            .copied()
            .chain([if phase1 { me + mc } else { 0 }, 1])
            .max()
            .unwrap_or(1);
        let nr_max = n + 2 * mc;
        let k = level_rows.len();
        Ok(Self {
            settings,
            mh_max,
            nr_max,
            solution: HqpSolution::new(n, k),
            carried: Carried::new(problem),
            structure,
            cbar: vec![0.0; mc * n],
            cnorm: vec![0.0; mc],
            c_lower_bar: vec![0.0; mc],
            c_upper_bar: vec![0.0; mc],
            ebar: vec![0.0; me * n],
            enorm: vec![0.0; me],
            fbar: vec![0.0; me],
            chi0: vec![0.0; n],
            chi_prev: vec![0.0; n],
            ns: NullSpace::new(n),
            hbuf: vec![0.0; mh_max * nv_max],
            gbuf: vec![0.0; mh_max],
            cbuf: vec![0.0; nv_max],
            rows: vec![0.0; nr_max * nv_max],
            lo: vec![0.0; nr_max],
            hi: vec![0.0; nr_max],
            zvec: vec![0.0; nv_max],
            ht: vec![0.0; n * mh_max.max(me)],
            tau_h: vec![0.0; n.max(me)],
            perm_h: vec![0; mh_max.max(me).max(n)],
            norms: vec![0.0; 2 * mh_max.max(me)],
            tmp_n: vec![0.0; n.max(mh_max)],
            tmp_m: vec![0.0; mh_max.max(me).max(mc).max(n)],
            active: ActiveSet::new(nv_max, mh_max, nr_max, Kernels::new(kernels, n, nv_max)),
            kernels: Kernels::new(kernels, n, n),
        })
    }

    /// Solves every level of `problem`, which must have the structure given to
    /// [`DenseHqp::new`]. Bad input (sizes, non-finite data, crossed bounds) is an `Err`; every
    /// numerical outcome is in the solution's statuses, with a finite χ. Allocation-free.
    pub fn solve(&mut self, problem: &HqpProblem) -> Result<&HqpSolution, Error> {
        self.solve_with(problem, None)
    }

    /// As [`DenseHqp::solve`], warm-started: each level's active-set method first tries the
    /// working set in `warm` (see [`WorkingSets`]; a row that does not fit is dropped, and the
    /// cold start is the fallback), then `warm` is overwritten with the working sets this solve
    /// ended with (all free for a level that did not end `Optimal`). With
    /// [`HqpSettings::warm_start`] false the hint is not used, only recorded. `Err` also if `warm`
    /// does not fit the structure ([`WorkingSets::validate`]). Allocation-free.
    pub fn solve_from(
        &mut self,
        problem: &HqpProblem,
        warm: &mut WorkingSets,
    ) -> Result<&HqpSolution, Error> {
        warm.validate(&self.structure)?;
        self.solve_with(problem, Some(warm))
    }

    fn solve_with(
        &mut self,
        problem: &HqpProblem,
        mut warm: Option<&mut WorkingSets>,
    ) -> Result<&HqpSolution, Error> {
        self.structure.check(problem)?;
        problem.validate()?;
        self.normalise(problem);
        self.solution.iterations.fill(0);
        self.carried.relaxed = false;
        self.carried.has_perp.fill(false);
        let (phase1, iters) = self.initial_point(problem);
        self.solution.iterations[0] = iters;
        for k in 0..self.structure.level_rows.len() {
            let hint = warm.as_deref_mut().map(|w| w.levels[k].as_mut_slice());
            let status = self.level(problem, k, hint);
            self.solution.status[k] = match (k, phase1, status) {
                (0, Some(s), LevelStatus::Optimal) => s,
                (_, _, LevelStatus::Optimal) if self.carried.relaxed => LevelStatus::Infeasible,
                (_, _, s) => s,
            };
        }
        if self.carried.relaxed {
            self.export_relaxation();
        }
        self.solution.chi.as_mut_slice().copy_from_slice(&self.chi0);
        for (k, level) in problem.levels.iter().enumerate() {
            let m = level.a.nrows();
            matvec(
                level.a.as_slice(),
                m,
                m,
                self.structure.n,
                &self.chi0,
                &mut self.tmp_m,
            );
            let mut obj = 0.0;
            for (ax, b) in self.tmp_m[..m].iter().zip(level.b.iter()) {
                obj += 0.5 * (ax - b) * (ax - b);
            }
            self.solution.objective[k] = obj + dot(level.linear.as_slice(), &self.chi0);
        }
        Ok(&self.solution)
    }

    /// The last solution.
    pub fn solution(&self) -> &HqpSolution {
        &self.solution
    }

    /// χ*_k, the point level k handed to the levels below (eq. 1's `χ*_k`), from the last solve.
    pub fn level_solution(&self, level: usize) -> Option<&[f64]> {
        self.carried.level_solution(level)
    }

    /// The row `ℓ_⊥ᵀ` (χ-space) if level `level` carried `ℓ_⊥ᵀχ = ℓ_⊥ᵀχ*_k` because its linear term
    /// is not in the row space of its `A` within the levels above; `None` otherwise.
    pub fn linear_equality(&self, level: usize) -> Option<&[f64]> {
        (level < self.structure.level_rows.len() && self.carried.has_perp[level]).then(|| {
            let n = self.structure.n;
            &self.carried.perp.as_slice()[level * n..(level + 1) * n]
        })
    }

    /// The equalities (rows, right-hand sides) in χ-space that level `level` was solved under in
    /// the last solve: `E χ = f`, then `A_j χ = A_j χ*_j` (and any `ℓ_⊥ᵀχ = ℓ_⊥ᵀχ*_j`) for every
    /// level j above. With [`DenseHqp::effective_constraints`] they define each level of eq. 1
    /// completely, so that the cascade can be re-solved independently. Allocates.
    pub fn carried_equalities(
        &self,
        problem: &HqpProblem,
        level: usize,
    ) -> (DMatrix<f64>, DVector<f64>) {
        self.carried.equalities(problem, level)
    }

    /// The constraints the last solve's levels were solved under: `problem.constraints`, or their
    /// least-violation relaxation if the constraints were inconsistent. Allocates.
    pub fn effective_constraints(&self, problem: &HqpProblem) -> Constraints {
        self.carried.effective(problem)
    }

    /// Whether the last solve relaxed inconsistent constraints.
    pub fn relaxed(&self) -> bool {
        self.carried.relaxed
    }

    /// Dimension of the null space left after the last level: 0 means χ was fully determined by
    /// the equalities of eq. 1 (then any solver of eq. 1 returns the same χ).
    pub fn free_dimension(&self) -> usize {
        self.ns.r
    }

    /// Variables, general rows and equality rows of the structure it was built for.
    fn sizes(&self) -> (usize, usize, usize) {
        let s = &self.structure;
        (s.n, s.general_rows, s.equality_rows)
    }

    fn tolerances(&self) -> Tolerances {
        Tolerances {
            rank: self.settings.rank_tolerance,
            optimality: self.settings.optimality_tolerance,
            max_iterations: self.settings.max_iterations,
        }
    }

    /// Rows of C and E scaled to unit norm (zero rows stay zero), so that every violation and
    /// tolerance is a distance in χ-space.
    fn normalise(&mut self, problem: &HqpProblem) {
        let (n, mc, me) = self.sizes();
        let c = &problem.constraints;
        normalise_rows(c.c.as_slice(), mc, n, &mut self.cbar, &mut self.cnorm);
        for j in 0..mc {
            let s = 1.0 / norm_or_one(self.cnorm[j]);
            self.c_lower_bar[j] = c.c_lower[j] * s;
            self.c_upper_bar[j] = c.c_upper[j] * s;
        }
        normalise_rows(c.e.as_slice(), me, n, &mut self.ebar, &mut self.enorm);
        for i in 0..me {
            let s = 1.0 / norm_or_one(self.enorm[i]);
            self.fbar[i] = c.f[i] * s;
        }
    }

    /// Largest violation of the (normalised) equality and general rows at χ.
    fn max_violation(&mut self, chi: &[f64]) -> f64 {
        let (n, mc, me) = self.sizes();
        let mut v: f64 = 0.0;
        matvec(&self.ebar, me, me, n, chi, &mut self.tmp_m);
        for i in 0..me {
            v = v.max((self.tmp_m[i] - self.fbar[i]).abs());
        }
        matvec(&self.cbar, mc, mc, n, chi, &mut self.tmp_m);
        for j in 0..mc {
            let s = self.tmp_m[j];
            v = v.max(self.c_lower_bar[j] - s).max(s - self.c_upper_bar[j]);
        }
        v
    }

    /// Steps 1–2: χ₀ and Z for the equalities, then a feasible χ₀ (or the least-violation point
    /// and the relaxation). Returns a phase-1 failure status, if any, and its iterations.
    fn initial_point(&mut self, problem: &HqpProblem) -> (Option<LevelStatus>, usize) {
        let (n, mc, me) = self.sizes();
        let rank_tol = self.settings.rank_tolerance;
        self.ns.reset();
        self.chi0.fill(0.0);
        if me > 0 {
            // Eᵀ Π = Q R: χ_E = Q₁ R₁₁⁻ᵀ (Πᵀ f)₁, Z = Q₂.
            for i in 0..me {
                for j in 0..n {
                    self.ht[j + i * n] = self.ebar[i + j * me];
                }
            }
            let rank = self.kernels.pivoted_qr(
                ColMajorMut::new(&mut self.ht, n, n, me),
                &mut self.tau_h,
                &mut self.perm_h,
                &mut self.norms,
                rank_tol,
            );
            let y = &mut self.chi0;
            for (v, &row) in y[..rank].iter_mut().zip(&self.perm_h) {
                *v = self.fbar[row];
            }
            solve_upper_t(&self.ht, n, rank, y);
            apply_q(&self.ht, n, n, &self.tau_h, rank, y);
            self.kernels
                .eliminate_qr(&mut self.ns, &self.ht, n, &self.tau_h, rank);
        }
        let c = &problem.constraints;
        clamp_box(&mut self.chi0, c.lower.as_slice(), c.upper.as_slice());
        if mc == 0 && me == 0 {
            return (None, 0);
        }
        let chi = std::mem::take(&mut self.chi0);
        let viol = self.max_violation(&chi);
        self.chi0 = chi;
        if viol <= self.settings.feasibility_tolerance {
            return (None, 0);
        }
        let (outcome, iters) = self.least_violation(problem);
        let chi = std::mem::take(&mut self.chi0);
        let viol = self.max_violation(&chi);
        self.chi0 = chi;
        if viol > self.settings.feasibility_tolerance {
            self.relax();
        }
        let status = match outcome {
            QpOutcome::Optimal | QpOutcome::Unbounded => None,
            QpOutcome::IterationLimit => Some(LevelStatus::IterationLimit),
            QpOutcome::NumericalError => Some(LevelStatus::NumericalError),
        };
        (status, iters)
    }

    /// Phase 1: `min ½‖Ē χ − f̄‖² + ½‖t‖²` over χ in the box and `t`, with
    /// `c̄_j χ − t_j ≤ hi_j` and `c̄_j χ + t_j ≥ lo_j`, started from the clamped χ₀ (at the optimum
    /// `t_j` is row j's violation). Writes the χ part into χ₀.
    fn least_violation(&mut self, problem: &HqpProblem) -> (QpOutcome, usize) {
        let (n, mc, me) = self.sizes();
        let (ldh, ldr) = (self.mh_max, self.nr_max);
        let nv = n + mc;
        let mh = me + mc;
        let nr = n + 2 * mc;
        let c = &problem.constraints;
        self.hbuf.fill(0.0);
        for j in 0..n {
            for i in 0..me {
                self.hbuf[i + j * ldh] = self.ebar[i + j * me];
            }
        }
        for j in 0..mc {
            self.hbuf[me + j + (n + j) * ldh] = 1.0;
        }
        self.gbuf[..me].copy_from_slice(&self.fbar);
        self.gbuf[me..mh].fill(0.0);
        self.cbuf[..nv].fill(0.0);
        self.rows.fill(0.0);
        for i in 0..n {
            self.rows[i + i * ldr] = 1.0;
            self.lo[i] = c.lower[i];
            self.hi[i] = c.upper[i];
        }
        matvec(&self.cbar, mc, mc, n, &self.chi0, &mut self.tmp_m);
        for j in 0..mc {
            let (up, dn) = (n + 2 * j, n + 2 * j + 1);
            for col in 0..n {
                let v = self.cbar[j + col * mc];
                self.rows[up + col * ldr] = v;
                self.rows[dn + col * ldr] = v;
            }
            self.rows[up + (n + j) * ldr] = -1.0;
            self.rows[dn + (n + j) * ldr] = 1.0;
            self.lo[up] = f64::NEG_INFINITY;
            self.hi[up] = self.c_upper_bar[j];
            self.lo[dn] = self.c_lower_bar[j];
            self.hi[dn] = f64::INFINITY;
            let s = self.tmp_m[j];
            self.zvec[n + j] = 0.0_f64
                .max(s - self.c_upper_bar[j])
                .max(self.c_lower_bar[j] - s);
        }
        self.zvec[..n].copy_from_slice(&self.chi0);
        let qp = QpView {
            nv,
            mh,
            h: &self.hbuf,
            ldh,
            g: &self.gbuf,
            c: &self.cbuf,
            nr,
            rows: &self.rows,
            ldr,
            lo: &self.lo,
            hi: &self.hi,
            ht: None,
        };
        let tol = self.tolerances();
        let out = self.active.solve(&qp, &mut self.zvec, &tol, None);
        self.chi0.copy_from_slice(&self.zvec[..n]);
        clamp_box(&mut self.chi0, c.lower.as_slice(), c.upper.as_slice());
        out
    }

    /// Relaxes `f̄` and the violated general bounds to their values at χ₀ (the least-violation
    /// point), so that χ₀ satisfies the relaxed constraints exactly.
    fn relax(&mut self) {
        let (n, mc, me) = self.sizes();
        self.carried.relaxed = true;
        matvec(&self.ebar, me, me, n, &self.chi0, &mut self.tmp_m);
        self.fbar.copy_from_slice(&self.tmp_m[..me]);
        matvec(&self.cbar, mc, mc, n, &self.chi0, &mut self.tmp_m);
        for j in 0..mc {
            let s = self.tmp_m[j];
            self.c_lower_bar[j] = self.c_lower_bar[j].min(s);
            self.c_upper_bar[j] = self.c_upper_bar[j].max(s);
        }
    }

    /// The relaxed bounds in the problem's units, for [`DenseHqp::effective_constraints`].
    fn export_relaxation(&mut self) {
        for i in 0..self.structure.equality_rows {
            let s = norm_or_one(self.enorm[i]);
            self.carried.f[i] = self.fbar[i] * s;
        }
        for j in 0..self.structure.general_rows {
            let s = norm_or_one(self.cnorm[j]);
            self.carried.c_lower[j] = self.c_lower_bar[j] * s;
            self.carried.c_upper[j] = self.c_upper_bar[j] * s;
        }
    }

    /// Step 3 for level k: solve its reduced QP from χ₀ (trying the working set `hint` first, then
    /// recording the final one in it), move χ₀ to its optimum and carry the optimality equalities
    /// down by shrinking Z.
    fn level(
        &mut self,
        problem: &HqpProblem,
        k: usize,
        mut hint: Option<&mut [i8]>,
    ) -> LevelStatus {
        let (n, mc, _) = self.sizes();
        let (ldh, ldr) = (self.mh_max, self.nr_max);
        let level = &problem.levels[k];
        let m = level.a.nrows();
        let r = self.ns.r;
        let c = &problem.constraints;
        self.chi_prev.copy_from_slice(&self.chi0);
        let status = 'solve: {
            if r == 0 {
                break 'solve LevelStatus::Optimal;
            }
            // H = A Z, g = b − A χ₀, c = Zᵀ ℓ.
            self.ns.right_multiply(
                &self.kernels,
                ColMajor::new(level.a.as_slice(), m, m, n),
                ColMajorMut::new(&mut self.hbuf, ldh, m, r),
            );
            matvec(level.a.as_slice(), m, m, n, &self.chi0, &mut self.gbuf);
            for (g, b) in self.gbuf[..m].iter_mut().zip(level.b.iter()) {
                *g = b - *g;
            }
            self.ns
                .transpose_times(level.linear.as_slice(), &mut self.cbuf);
            let h_norm = frobenius(&self.hbuf, ldh, m, r);
            let gamma = h_norm * norm(&self.gbuf[..m]) + norm(&self.cbuf[..r]);
            if !gamma.is_finite() {
                break 'solve LevelStatus::NumericalError;
            }
            // (A Z)ᵀ Π = Q R: its rank is what level k fixes; Qᵀ c splits ℓ into row space + ℓ_⊥.
            for i in 0..m {
                for j in 0..r {
                    self.ht[j + i * n] = self.hbuf[i + j * ldh];
                }
            }
            let rank = self.kernels.pivoted_qr(
                ColMajorMut::new(&mut self.ht, n, r, m),
                &mut self.tau_h,
                &mut self.perm_h,
                &mut self.norms,
                self.settings.rank_tolerance * h_norm,
            );
            self.tmp_n[..r].copy_from_slice(&self.cbuf[..r]);
            apply_qt(&self.ht, n, r, &self.tau_h, rank, &mut self.tmp_n);
            let perp_norm = norm(&self.tmp_n[rank..r]);
            let has_perp = perp_norm > 0.0 && perp_norm > self.settings.rank_tolerance * gamma;
            if rank == 0 && !has_perp {
                break 'solve LevelStatus::Optimal;
            }
            // G = [Z; C̄ Z] with bounds relative to χ₀.
            for col in 0..r {
                for i in 0..n {
                    self.rows[i + col * ldr] = self.ns.z[i + col * n];
                }
            }
            for i in 0..n {
                self.lo[i] = c.lower[i] - self.chi0[i];
                self.hi[i] = c.upper[i] - self.chi0[i];
            }
            if mc > 0 {
                self.ns.right_multiply(
                    &self.kernels,
                    ColMajor::new(&self.cbar, mc, mc, n),
                    ColMajorMut::new(&mut self.rows[n..], ldr, mc, r),
                );
                matvec(&self.cbar, mc, mc, n, &self.chi0, &mut self.tmp_m);
                for j in 0..mc {
                    self.lo[n + j] = self.c_lower_bar[j] - self.tmp_m[j];
                    self.hi[n + j] = self.c_upper_bar[j] - self.tmp_m[j];
                }
            }
            self.zvec[..r].fill(0.0);
            let qp = QpView {
                nv: r,
                mh: m,
                h: &self.hbuf,
                ldh,
                g: &self.gbuf,
                c: &self.cbuf,
                nr: n + mc,
                rows: &self.rows,
                ldr,
                lo: &self.lo,
                hi: &self.hi,
                ht: Some(HtFactor {
                    qr: &self.ht,
                    ld: n,
                    tau: &self.tau_h,
                    perm: &self.perm_h,
                    rank,
                }),
            };
            let tol = self.tolerances();
            let start = hint.as_deref().filter(|_| self.settings.warm_start);
            let (outcome, iters) = self.active.solve(&qp, &mut self.zvec, &tol, start);
            self.solution.iterations[k] += iters;
            if let Some(h) = hint.take() {
                match outcome {
                    QpOutcome::Optimal => self.active.working_set_into(h),
                    _ => h.fill(0),
                }
            }
            // χ₀ ← χ₀ + Z z*, clamped against round-off into the box (never relaxed).
            let mut moved = std::mem::take(&mut self.tmp_m);
            self.ns.times(&self.zvec, &mut moved);
            for (x, d) in self.chi0.iter_mut().zip(&moved) {
                *x += d;
            }
            self.tmp_m = moved;
            clamp_box(&mut self.chi0, c.lower.as_slice(), c.upper.as_slice());
            let status = if self.chi0.iter().all(|x| x.is_finite()) {
                match outcome {
                    QpOutcome::Optimal => LevelStatus::Optimal,
                    QpOutcome::Unbounded => LevelStatus::Infeasible,
                    QpOutcome::IterationLimit => LevelStatus::IterationLimit,
                    QpOutcome::NumericalError => LevelStatus::NumericalError,
                }
            } else {
                self.chi0.copy_from_slice(&self.chi_prev);
                LevelStatus::NumericalError
            };
            // Carry eq. 1's optimality equalities: Z ← Z Q₂, then the ℓ_⊥ direction.
            if has_perp {
                let v = &mut self.zvec;
                v[..r].fill(0.0);
                v[rank..r].copy_from_slice(&self.tmp_n[rank..r]);
                apply_q(&self.ht, n, r, &self.tau_h, rank, v);
                let perp = &mut self.carried.perp.as_mut_slice()[k * n..(k + 1) * n];
                self.ns.times(v, perp);
                let s = 1.0 / norm(perp);
                for p in perp.iter_mut() {
                    *p *= s;
                }
            }
            self.kernels
                .eliminate_qr(&mut self.ns, &self.ht, n, &self.tau_h, rank);
            if has_perp {
                self.ns.eliminate_vector(&self.tmp_n[rank..r]);
            }
            self.carried.has_perp[k] = has_perp;
            status
        };
        if let Some(h) = hint {
            // The level did not run its active-set method (nothing left to fix, or bad data).
            h.fill(0);
        }
        self.carried.chi_star.as_mut_slice()[k * n..(k + 1) * n].copy_from_slice(&self.chi0);
        status
    }
}

/// Row-normalised copy of the m × n column-major `a` into `out`, with the norms in `norms`.
fn normalise_rows(a: &[f64], m: usize, n: usize, out: &mut [f64], norms: &mut [f64]) {
    for i in 0..m {
        let n2: f64 = (0..n).map(|j| a[i + j * m] * a[i + j * m]).sum();
        norms[i] = n2.sqrt();
        let s = if n2 > 0.0 { 1.0 / norms[i] } else { 0.0 };
        for j in 0..n {
            out[i + j * m] = a[i + j * m] * s;
        }
    }
}

/// A row's norm, or 1 for a zero row (which normalisation leaves at zero, its bound as given).
fn norm_or_one(norm: f64) -> f64 {
    if norm > 0.0 {
        norm
    } else {
        1.0
    }
}

/// `x ← clamp(x, lower, upper)` (bounds validated: lower ≤ upper, no NaN).
fn clamp_box(x: &mut [f64], lower: &[f64], upper: &[f64]) {
    for ((x, &l), &u) in x.iter_mut().zip(lower).zip(upper) {
        *x = x.max(l).min(u);
    }
}
