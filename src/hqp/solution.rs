//! What a solve returns, and what defines each level of a solved cascade.

use super::problem::{Constraints, HqpProblem};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// Numerical outcome of one level. `as u8` gives the code the FMU reports (as for
/// [`crate::plan::Phase`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[repr(u8)]
pub enum LevelStatus {
    /// The level's optimum within the constraints and the optimal sets of the levels above.
    Optimal = 0,
    /// The level has no optimum as posed. Either the constraints are inconsistent, and the level
    /// was then solved optimally on their least-violation relaxation (see
    /// [`super::DenseHqp::effective_constraints`]); or its objective is unbounded below on its
    /// feasible set, and χ is the last feasible point reached.
    Infeasible = 1,
    /// The iteration limit was reached; χ is the last (feasible) iterate.
    IterationLimit = 2,
    /// A numerical failure; χ is the best feasible point found before it (at worst the level
    /// above's optimum).
    NumericalError = 3,
}

/// The result of solving every level.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HqpSolution {
    /// The final χ, dim n. Always finite. Serialised as a plain array.
    #[serde(serialize_with = "plain_array")]
    pub chi: DVector<f64>,
    /// One status per level.
    pub status: Vec<LevelStatus>,
    /// Each level's objective `½‖A_k χ − b_k‖² + linear_kᵀχ` at the final χ.
    pub objective: Vec<f64>,
    /// Iterations per level (the dense path counts its phase-1 iterations in level 0).
    pub iterations: Vec<usize>,
}

fn plain_array<S: serde::Serializer>(v: &DVector<f64>, s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(v.iter())
}

impl HqpSolution {
    pub(crate) fn new(n: usize, levels: usize) -> Self {
        Self {
            chi: DVector::zeros(n),
            status: vec![LevelStatus::Optimal; levels],
            objective: vec![0.0; levels],
            iterations: vec![0; levels],
        }
    }

    /// `true` if every level ended `Optimal`.
    pub fn all_optimal(&self) -> bool {
        self.status.iter().all(|s| *s == LevelStatus::Optimal)
    }
}

/// What a solver carried from each level to the ones below, in χ-space.
#[derive(Clone, Debug)]
pub(crate) struct Carried {
    /// χ*_k after each level k, n × levels.
    pub chi_star: DMatrix<f64>,
    /// The row `ℓ_⊥ᵀ` of each level whose linear term is not in its row space (n × levels).
    pub perp: DMatrix<f64>,
    /// Whether level k carries `ℓ_⊥ᵀχ = ℓ_⊥ᵀχ*_k`.
    pub has_perp: Vec<bool>,
    /// Whether the levels were solved on the least-violation relaxation below.
    pub relaxed: bool,
    /// Relaxed `f`, `c_lower`, `c_upper` (valid if `relaxed`).
    pub f: DVector<f64>,
    pub c_lower: DVector<f64>,
    pub c_upper: DVector<f64>,
}

impl Carried {
    pub(crate) fn new(problem: &HqpProblem) -> Self {
        let (n, k) = (problem.n, problem.levels.len());
        let c = &problem.constraints;
        Self {
            chi_star: DMatrix::zeros(n, k),
            perp: DMatrix::zeros(n, k),
            has_perp: vec![false; k],
            relaxed: false,
            f: DVector::zeros(c.f.len()),
            c_lower: DVector::zeros(c.c_lower.len()),
            c_upper: DVector::zeros(c.c_upper.len()),
        }
    }

    /// χ*_k of level `level` (a column of `chi_star`), if there is such a level.
    pub(crate) fn level_solution(&self, level: usize) -> Option<&[f64]> {
        let n = self.chi_star.nrows();
        (level < self.chi_star.ncols())
            .then(|| &self.chi_star.as_slice()[level * n..(level + 1) * n])
    }

    /// The constraints the levels were solved under: the problem's, or (if `relaxed`) their
    /// least-violation relaxation. Allocates.
    pub(crate) fn effective(&self, problem: &HqpProblem) -> Constraints {
        let mut c = problem.constraints.clone();
        if self.relaxed {
            c.f.copy_from(&self.f);
            c.c_lower.copy_from(&self.c_lower);
            c.c_upper.copy_from(&self.c_upper);
        }
        c
    }

    /// The equalities level `level` is solved under (eq. 1): the problem's `E χ = f` (relaxed
    /// `f` if infeasible), then for every level j above `A_j χ = A_j χ*_j` and, where level j
    /// carries one, `ℓ_⊥ᵀχ = ℓ_⊥ᵀχ*_j`. Allocates.
    pub(crate) fn equalities(
        &self,
        problem: &HqpProblem,
        level: usize,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let n = problem.n;
        let level = level.min(problem.levels.len());
        let e = &problem.constraints.e;
        let f = if self.relaxed {
            &self.f
        } else {
            &problem.constraints.f
        };
        let count = e.nrows()
            + (0..level)
                .map(|j| problem.levels[j].a.nrows() + usize::from(self.has_perp[j]))
                .sum::<usize>();
        let mut m = DMatrix::zeros(count, n);
        let mut rhs = DVector::zeros(count);
        let mut i = 0;
        for r in 0..e.nrows() {
            m.row_mut(i).copy_from(&e.row(r));
            rhs[i] = f[r];
            i += 1;
        }
        for j in 0..level {
            let a = &problem.levels[j].a;
            let chi = self.chi_star.column(j);
            for r in 0..a.nrows() {
                m.row_mut(i).copy_from(&a.row(r));
                rhs[i] = a.row(r).transpose().dot(&chi);
                i += 1;
            }
            if self.has_perp[j] {
                let p = self.perp.column(j);
                m.row_mut(i).copy_from(&p.transpose());
                rhs[i] = p.dot(&chi);
                i += 1;
            }
        }
        (m, rhs)
    }
}
