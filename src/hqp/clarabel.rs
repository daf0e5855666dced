//! The reference path: eq. 1 taken literally, one Clarabel QP per level.

use super::problem::{Constraints, HqpProblem, HqpStructure};
use super::settings::HqpSettings;
use super::solution::{Carried, HqpSolution, LevelStatus};
use crate::Error;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

/// Clarabel's duality-gap and feasibility tolerances (its defaults are 1e-8), tightened so that
/// the reference agrees with the dense path to ~1e-8 in χ.
const TOLERANCE: f64 = 1e-12;
/// Clarabel's iteration limit (it needs 8–30).
const MAX_ITER: u32 = 200;

/// Reference strict-HQP solver: level k is **one** Clarabel QP, exactly eq. 1,
///
/// ```text
/// min ½ χᵀ(A_kᵀA_k)χ + (ℓ_k − A_kᵀb_k)ᵀχ
/// s.t. E χ = f,  A_j χ = A_j χ*_j and ℓ_⊥,jᵀχ = ℓ_⊥,jᵀχ*_j for j < k   (ZeroCone rows)
///      lower ≤ χ ≤ upper,  c_lower ≤ C χ ≤ c_upper                     (NonnegativeCone rows)
/// ```
///
/// where `ℓ_⊥,j` is the part of level j's linear term outside the row space of `A_j` (present only
/// when not negligible; without it a level with such a term would not pin its optimal set).
/// One `DefaultSolver` per level is built at construction with the full, dense structural
/// pattern (explicit zeros kept), `presolve_enable(false)`, `input_sparse_dropzeros(false)` and
/// one warm-up solve; each solve only overwrites values with `update_P/q/A/b`. Equilibration is
/// off: Clarabel computes it once at construction and reapplies it to every update, so it would
/// be fixed by the placeholder data. An infinite bound becomes the row `0·χ ≤ 1`, which keeps the
/// pattern fixed.
///
/// If level 1 is primal infeasible, a least-violation QP (the same slack formulation as the
/// dense path's phase 1, `min Σ dist(rowᵢ)²` over the box) gives the relaxation on which all
/// levels are re-solved, reporting `Infeasible`. Not allocation-free.
pub struct ClarabelHqp {
    structure: HqpStructure,
    settings: HqpSettings,
    levels: Vec<LevelSolver>,
    /// The least-violation QP (phase 1), when there are general or equality rows.
    phase1: Option<LevelSolver>,
    solution: HqpSolution,
    carried: Carried,
    chi: DVector<f64>,
}

struct LevelSolver {
    solver: DefaultSolver<f64>,
    m_eq: usize,
    p: Vec<f64>,
    q: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
}

impl LevelSolver {
    /// Builds with the pattern `(p_cols, a_cols)` (row indices per column), zero values, `b` =
    /// 1 on inequality rows, and solves once.
    fn new(
        p_cols: &[Vec<usize>],
        a_cols: &[Vec<usize>],
        m_eq: usize,
        m_ineq: usize,
        settings: DefaultSettings<f64>,
    ) -> Result<Self, Error> {
        let nv = p_cols.len();
        let m = m_eq + m_ineq;
        let p = csc(nv, nv, p_cols);
        let a = csc(m, nv, a_cols);
        let q = vec![0.0; nv];
        let mut b = vec![0.0; m];
        b[m_eq..].fill(1.0);
        let mut cones = Vec::new();
        if m_eq > 0 {
            cones.push(SupportedConeT::ZeroConeT(m_eq));
        }
        if m_ineq > 0 {
            cones.push(SupportedConeT::NonnegativeConeT(m_ineq));
        }
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| Error::InvalidProblem(format!("Clarabel set-up: {e}")))?;
        solver.solve();
        Ok(Self {
            solver,
            m_eq,
            p: p.nzval,
            q,
            a: a.nzval,
            b,
        })
    }

    /// Pushes the current values and solves.
    fn solve(&mut self) -> Result<(), Error> {
        let s = &mut self.solver;
        let err = |e: clarabel::solver::DataUpdateError| {
            Error::InvalidProblem(format!("Clarabel update: {e}"))
        };
        s.update_P(&self.p).map_err(err)?;
        s.update_q(&self.q).map_err(err)?;
        s.update_A(&self.a).map_err(err)?;
        s.update_b(&self.b).map_err(err)?;
        s.solve();
        Ok(())
    }
}

fn csc(m: usize, n: usize, cols: &[Vec<usize>]) -> CscMatrix<f64> {
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    colptr.push(0);
    for c in cols {
        rowval.extend_from_slice(c);
        colptr.push(rowval.len());
    }
    let nnz = rowval.len();
    CscMatrix::new(m, n, colptr, rowval, vec![0.0; nnz])
}

/// The sparse LDLᵀ factorisation Clarabel solves its KKT systems with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum KktSolver {
    /// QDLDL, Clarabel's default (unchanged behaviour).
    #[default]
    Qdldl,
    /// faer's supernodal sparse LDLᵀ (Clarabel's `faer-sparse` feature,
    /// `direct_solve_method = "faer"`), single-threaded; faster on the larger levels.
    Faer,
}

fn clarabel_settings(kkt: KktSolver) -> Result<DefaultSettings<f64>, Error> {
    let method = match kkt {
        KktSolver::Qdldl => "qdldl",
        KktSolver::Faer => "faer",
    };
    DefaultSettingsBuilder::default()
        .verbose(false)
        .direct_solve_method(method.to_string())
        .max_threads(1)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .equilibrate_enable(false)
        .max_iter(MAX_ITER)
        .tol_gap_abs(TOLERANCE)
        .tol_gap_rel(TOLERANCE)
        .tol_feas(TOLERANCE)
        .tol_ktratio(1e-8)
        .build()
        .map_err(|e| Error::InvalidProblem(format!("Clarabel settings: {e}")))
}

fn map_status(s: SolverStatus) -> LevelStatus {
    match s {
        SolverStatus::Solved | SolverStatus::AlmostSolved => LevelStatus::Optimal,
        SolverStatus::PrimalInfeasible
        | SolverStatus::AlmostPrimalInfeasible
        | SolverStatus::DualInfeasible
        | SolverStatus::AlmostDualInfeasible => LevelStatus::Infeasible,
        SolverStatus::MaxIterations | SolverStatus::MaxTime => LevelStatus::IterationLimit,
        _ => LevelStatus::NumericalError,
    }
}

impl ClarabelHqp {
    /// Builds and warms up one Clarabel solver per level (and one for the least-violation
    /// problem when there are general or equality rows) for the structure of `problem`.
    pub fn new(problem: &HqpProblem, settings: HqpSettings) -> Result<Self, Error> {
        Self::with_kkt_solver(problem, settings, KktSolver::Qdldl)
    }

    /// [`ClarabelHqp::new`] with the KKT factorisation chosen (the reference is the same QP per
    /// level either way; the choice changes its speed and round-off only).
    pub fn with_kkt_solver(
        problem: &HqpProblem,
        settings: HqpSettings,
        kkt: KktSolver,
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
        let cs = clarabel_settings(kkt)?;
        let m_ineq = 2 * n + 2 * mc;
        let p_cols: Vec<Vec<usize>> = (0..n).map(|j| (0..=j).collect()).collect();
        let mut levels = Vec::with_capacity(level_rows.len());
        let mut m_eq = me;
        for &rows in level_rows {
            let a_cols: Vec<Vec<usize>> = (0..n)
                .map(|j| {
                    let mut c: Vec<usize> = (0..m_eq).collect();
                    c.push(m_eq + j);
                    c.push(m_eq + n + j);
                    c.extend(m_eq + 2 * n..m_eq + m_ineq);
                    c
                })
                .collect();
            levels.push(LevelSolver::new(
                &p_cols,
                &a_cols,
                m_eq,
                m_ineq,
                cs.clone(),
            )?);
            m_eq += rows + 1;
        }
        let phase1 = if mc + me > 0 {
            let nv = n + mc;
            let p_cols: Vec<Vec<usize>> = (0..nv)
                .map(|j| if j < n { (0..=j).collect() } else { vec![j] })
                .collect();
            let a_cols: Vec<Vec<usize>> = (0..nv)
                .map(|j| {
                    if j < n {
                        let mut c = vec![j, n + j];
                        c.extend(2 * n..2 * n + 2 * mc);
                        c
                    } else {
                        vec![2 * n + (j - n), 2 * n + mc + (j - n)]
                    }
                })
                .collect();
            Some(LevelSolver::new(&p_cols, &a_cols, 0, m_ineq, cs)?)
        } else {
            None
        };
        Ok(Self {
            settings,
            levels,
            phase1,
            solution: HqpSolution::new(n, level_rows.len()),
            carried: Carried::new(problem),
            chi: DVector::zeros(n),
            structure,
        })
    }

    /// Solves every level of `problem` (same structure as at construction).
    pub fn solve(&mut self, problem: &HqpProblem) -> Result<&HqpSolution, Error> {
        self.structure.check(problem)?;
        problem.validate()?;
        let c = &problem.constraints;
        self.carried.relaxed = false;
        self.carried.f.copy_from(&c.f);
        self.carried.c_lower.copy_from(&c.c_lower);
        self.carried.c_upper.copy_from(&c.c_upper);
        self.carried.has_perp.fill(false);
        for (x, (&l, &u)) in self.chi.iter_mut().zip(c.lower.iter().zip(c.upper.iter())) {
            *x = 0.0_f64.max(l).min(u);
        }
        let mut k = 0;
        while k < self.structure.level_rows.len() {
            let status = self.level(problem, k)?;
            if k == 0 && status == LevelStatus::Infeasible && !self.carried.relaxed {
                let primal = matches!(
                    self.levels[0].solver.solution.status,
                    SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
                );
                if primal && self.least_violation(problem)? {
                    continue;
                }
            }
            self.solution.status[k] = match status {
                LevelStatus::Optimal if self.carried.relaxed => LevelStatus::Infeasible,
                s => s,
            };
            k += 1;
        }
        self.solution.chi.copy_from(&self.chi);
        for (k, level) in problem.levels.iter().enumerate() {
            let r = &level.a * &self.chi - &level.b;
            self.solution.objective[k] = 0.5 * r.norm_squared() + level.linear.dot(&self.chi);
        }
        Ok(&self.solution)
    }

    /// The last solution.
    pub fn solution(&self) -> &HqpSolution {
        &self.solution
    }

    /// χ*_k after level k in the last solve.
    pub fn level_solution(&self, level: usize) -> Option<&[f64]> {
        self.carried.level_solution(level)
    }

    /// The equalities level `level` was solved under, as for
    /// [`super::DenseHqp::carried_equalities`].
    pub fn carried_equalities(
        &self,
        problem: &HqpProblem,
        level: usize,
    ) -> (DMatrix<f64>, DVector<f64>) {
        self.carried.equalities(problem, level)
    }

    /// The constraints the last solve's levels were solved under (relaxed if inconsistent).
    pub fn effective_constraints(&self, problem: &HqpProblem) -> Constraints {
        self.carried.effective(problem)
    }

    /// Whether the last solve relaxed inconsistent constraints.
    pub fn relaxed(&self) -> bool {
        self.carried.relaxed
    }

    /// Level k as one Clarabel QP from the current carried data; moves `self.chi` to its
    /// solution when it has one.
    fn level(&mut self, problem: &HqpProblem, k: usize) -> Result<LevelStatus, Error> {
        let (n, mc) = (self.structure.n, self.structure.general_rows);
        let level = &problem.levels[k];
        let c = &problem.constraints;
        let cr = &self.carried;
        let ls = &mut self.levels[k];
        // P = AᵀA (upper triangle, column by column), q = ℓ − Aᵀb.
        let mut idx = 0;
        for j in 0..n {
            for i in 0..=j {
                ls.p[idx] = level.a.column(i).dot(&level.a.column(j));
                idx += 1;
            }
        }
        let q = level.linear.clone() - level.a.transpose() * &level.b;
        ls.q.copy_from_slice(q.as_slice());
        // A: [E; A_j, ℓ_⊥,j (j < k); I; −I; C; −C], infinite bounds as zero rows with b = 1.
        let m_eq = ls.m_eq;
        let mut idx = 0;
        for col in 0..n {
            for i in 0..c.e.nrows() {
                ls.a[idx] = c.e[(i, col)];
                idx += 1;
            }
            for j in 0..k {
                let a = &problem.levels[j].a;
                for i in 0..a.nrows() {
                    ls.a[idx] = a[(i, col)];
                    idx += 1;
                }
                ls.a[idx] = if cr.has_perp[j] {
                    cr.perp[(col, j)]
                } else {
                    0.0
                };
                idx += 1;
            }
            ls.a[idx] = if c.upper[col].is_finite() { 1.0 } else { 0.0 };
            ls.a[idx + 1] = if c.lower[col].is_finite() { -1.0 } else { 0.0 };
            idx += 2;
            for j in 0..mc {
                ls.a[idx + j] = if cr.c_upper[j].is_finite() {
                    c.c[(j, col)]
                } else {
                    0.0
                };
                ls.a[idx + mc + j] = if cr.c_lower[j].is_finite() {
                    -c.c[(j, col)]
                } else {
                    0.0
                };
            }
            idx += 2 * mc;
        }
        let mut r = 0;
        for i in 0..c.e.nrows() {
            ls.b[r] = cr.f[i];
            r += 1;
        }
        for j in 0..k {
            let a = &problem.levels[j].a;
            let chi = cr.chi_star.column(j);
            for i in 0..a.nrows() {
                ls.b[r] = a.row(i).transpose().dot(&chi);
                r += 1;
            }
            ls.b[r] = if cr.has_perp[j] {
                cr.perp.column(j).dot(&chi)
            } else {
                0.0
            };
            r += 1;
        }
        debug_assert_eq!(r, m_eq);
        let or_one = |v: f64| if v.is_finite() { v } else { 1.0 };
        for i in 0..n {
            ls.b[m_eq + i] = or_one(c.upper[i]);
            ls.b[m_eq + n + i] = or_one(-c.lower[i]);
        }
        for j in 0..mc {
            ls.b[m_eq + 2 * n + j] = or_one(cr.c_upper[j]);
            ls.b[m_eq + 2 * n + mc + j] = or_one(-cr.c_lower[j]);
        }
        // ℓ_⊥: the linear term's part outside the row space of A_k, judged against the
        // gradient's scale at the level's start (as the dense path does).
        let residual = (&level.a * &self.chi - &level.b).norm();
        let perp = perp_part(&level.a, &level.linear, self.settings.rank_tolerance);
        let gamma = level.a.norm() * residual + level.linear.norm();
        let has_perp = perp.norm() > 0.0 && perp.norm() > self.settings.rank_tolerance * gamma;
        ls.solve()?;
        let sol = &ls.solver.solution;
        let status = map_status(sol.status);
        self.solution.iterations[k] = sol.iterations as usize;
        if status == LevelStatus::Optimal && sol.x.iter().all(|x| x.is_finite()) {
            self.chi.as_mut_slice().copy_from_slice(&sol.x);
        }
        self.carried.has_perp[k] = has_perp;
        if has_perp {
            self.carried.perp.set_column(k, &perp.normalize());
        }
        self.carried.chi_star.set_column(k, &self.chi);
        Ok(status)
    }

    /// The least-violation QP; sets the relaxation from its solution. `Ok(false)` if it failed.
    fn least_violation(&mut self, problem: &HqpProblem) -> Result<bool, Error> {
        let (n, mc) = (self.structure.n, self.structure.general_rows);
        let Some(p1) = self.phase1.as_mut() else {
            return Ok(false);
        };
        let c = &problem.constraints;
        let (ebar, fbar) = normalised(&c.e, &c.f);
        let (cbar, cscale) = normalised_rows(&c.c);
        let ete = ebar.transpose() * &ebar;
        let mut idx = 0;
        for j in 0..n + mc {
            if j < n {
                for i in 0..=j {
                    p1.p[idx] = ete[(i, j)];
                    idx += 1;
                }
            } else {
                p1.p[idx] = 1.0;
                idx += 1;
            }
        }
        let q = -(ebar.transpose() * &fbar);
        p1.q[..n].copy_from_slice(q.as_slice());
        p1.q[n..].fill(0.0);
        let mut idx = 0;
        for col in 0..n + mc {
            if col < n {
                p1.a[idx] = if c.upper[col].is_finite() { 1.0 } else { 0.0 };
                p1.a[idx + 1] = if c.lower[col].is_finite() { -1.0 } else { 0.0 };
                idx += 2;
                for j in 0..mc {
                    let up = c.c_upper[j].is_finite();
                    let lo = c.c_lower[j].is_finite();
                    p1.a[idx + j] = if up { cbar[(j, col)] } else { 0.0 };
                    p1.a[idx + mc + j] = if lo { -cbar[(j, col)] } else { 0.0 };
                }
                idx += 2 * mc;
            } else {
                let j = col - n;
                p1.a[idx] = if c.c_upper[j].is_finite() { -1.0 } else { 0.0 };
                p1.a[idx + 1] = if c.c_lower[j].is_finite() { -1.0 } else { 0.0 };
                idx += 2;
            }
        }
        let or_one = |v: f64| if v.is_finite() { v } else { 1.0 };
        for i in 0..n {
            p1.b[i] = or_one(c.upper[i]);
            p1.b[n + i] = or_one(-c.lower[i]);
        }
        for (j, s) in cscale.iter().enumerate() {
            p1.b[2 * n + j] = or_one(c.c_upper[j] / s);
            p1.b[2 * n + mc + j] = or_one(-c.c_lower[j] / s);
        }
        p1.solve()?;
        let sol = &p1.solver.solution;
        if map_status(sol.status) != LevelStatus::Optimal {
            return Ok(false);
        }
        let chi = DVector::from_column_slice(&sol.x[..n]);
        let ec = &c.e * &chi;
        let cc = &c.c * &chi;
        self.carried.f.copy_from(&ec);
        for j in 0..mc {
            self.carried.c_lower[j] = c.c_lower[j].min(cc[j]);
            self.carried.c_upper[j] = c.c_upper[j].max(cc[j]);
        }
        self.carried.relaxed = true;
        self.chi.copy_from(&chi);
        Ok(true)
    }
}

/// `ℓ` minus its projection on the row space of `a` (by SVD, singular values below
/// `tol · σ_max` counted as zero).
fn perp_part(a: &DMatrix<f64>, l: &DVector<f64>, tol: f64) -> DVector<f64> {
    if a.nrows() == 0 || l.norm() == 0.0 {
        return l.clone();
    }
    let svd = a.clone().svd(false, true);
    let Some(vt) = svd.v_t else {
        return l.clone();
    };
    let smax = svd.singular_values.max();
    let mut out = l.clone();
    for (i, &s) in svd.singular_values.iter().enumerate() {
        if s > tol * smax {
            let v = vt.row(i).transpose();
            out -= &v * v.dot(l);
        }
    }
    out
}

/// Rows scaled to unit norm (zero rows kept) and the right-hand side scaled alike.
fn normalised(e: &DMatrix<f64>, f: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
    let (ebar, s) = normalised_rows(e);
    let fbar = DVector::from_iterator(f.len(), f.iter().zip(s.iter()).map(|(f, s)| f / s));
    (ebar, fbar)
}

/// Rows scaled to unit norm and the scale of each (1 for a zero row).
fn normalised_rows(c: &DMatrix<f64>) -> (DMatrix<f64>, Vec<f64>) {
    let mut out = c.clone();
    let mut scale = vec![1.0; c.nrows()];
    for (i, s) in scale.iter_mut().enumerate() {
        let nrm = c.row(i).norm();
        if nrm > 0.0 {
            *s = nrm;
            out.row_mut(i).scale_mut(1.0 / nrm);
        }
    }
    (out, scale)
}
