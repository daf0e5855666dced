//! The data of one strict hierarchical QP (eq. 1), allocated once for a fixed structure and
//! rewritten in place every control period.

use crate::{check, Error};
use nalgebra::{DMatrix, DVector};

/// One priority level: minimise `½‖a χ − b‖² + linearᵀχ` (eq. 1's `½‖A_k χ − b_k‖²`, plus a
/// linear term for tasks such as eq. 16 whose gradient is not a least-squares residual).
///
/// Task weights are folded in by the caller as `√w` row scaling; a level that is a weighted sum
/// of tasks is just their rows stacked.
#[derive(Clone, Debug, PartialEq)]
pub struct Level {
    /// `A_k`, rows × n.
    pub a: DMatrix<f64>,
    /// `b_k`, dim rows.
    pub b: DVector<f64>,
    /// Linear term, dim n (zero for a pure least-squares level).
    pub linear: DVector<f64>,
}

/// Constraints that hold at **every** level (eq. 1's `C χ ≤ d` and `E χ = f` of all levels).
#[derive(Clone, Debug, PartialEq)]
pub struct Constraints {
    /// Lower bounds on χ, dim n (−∞ allowed).
    pub lower: DVector<f64>,
    /// Upper bounds on χ, dim n (+∞ allowed).
    pub upper: DVector<f64>,
    /// General rows `C`, m × n.
    pub c: DMatrix<f64>,
    /// Lower bounds of `C χ`, dim m (−∞ allowed).
    pub c_lower: DVector<f64>,
    /// Upper bounds of `C χ`, dim m (+∞ allowed).
    pub c_upper: DVector<f64>,
    /// Equality rows `E`, me × n.
    pub e: DMatrix<f64>,
    /// Right-hand side of `E χ = f`, dim me.
    pub f: DVector<f64>,
}

/// The sizes a solver is built for: a problem with other sizes is refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HqpStructure {
    /// Number of variables.
    pub n: usize,
    /// Rows of each level's `A_k`, highest priority first.
    pub level_rows: Vec<usize>,
    /// Rows of the general constraints `C`.
    pub general_rows: usize,
    /// Rows of the equalities `E`.
    pub equality_rows: usize,
}

impl HqpStructure {
    /// `Err(SizeMismatch)` unless `problem` has exactly this structure: the one check both
    /// solvers run before a solve, as a solver built for one sparsity pattern refuses data of
    /// another (Clarabel's `check_data_update_allowed`). Allocation-free.
    pub fn check(&self, problem: &HqpProblem) -> Result<(), Error> {
        check::size("HQP variables", problem.n, self.n)?;
        check::size("HQP levels", problem.levels.len(), self.level_rows.len())?;
        for (l, &m) in problem.levels.iter().zip(&self.level_rows) {
            check::size("HQP level rows", l.a.nrows(), m)?;
        }
        let c = &problem.constraints;
        check::size("HQP general rows", c.c.nrows(), self.general_rows)?;
        check::size("HQP equality rows", c.e.nrows(), self.equality_rows)?;
        Ok(())
    }
}

/// A strict hierarchical QP over `χ ∈ ℝⁿ`: `levels[0]` has the highest priority.
#[derive(Clone, Debug, PartialEq)]
pub struct HqpProblem {
    /// Number of variables.
    pub n: usize,
    /// The levels, highest priority first.
    pub levels: Vec<Level>,
    /// Constraints shared by all levels.
    pub constraints: Constraints,
}

impl HqpProblem {
    /// Zero-filled problem with `level_rows[k]` rows at level k, `general_rows` two-sided rows
    /// and `equality_rows` equalities; the box starts as `(−∞, ∞)` and the general rows as
    /// `−∞ ≤ C χ ≤ ∞`, so that a fresh problem is valid.
    pub fn new(
        n: usize,
        level_rows: &[usize],
        general_rows: usize,
        equality_rows: usize,
    ) -> Result<Self, Error> {
        check_not_empty(n, level_rows.len())?;
        Ok(Self {
            n,
            levels: level_rows
                .iter()
                .map(|&m| Level {
                    a: DMatrix::zeros(m, n),
                    b: DVector::zeros(m),
                    linear: DVector::zeros(n),
                })
                .collect(),
            constraints: Constraints {
                lower: DVector::from_element(n, f64::NEG_INFINITY),
                upper: DVector::from_element(n, f64::INFINITY),
                c: DMatrix::zeros(general_rows, n),
                c_lower: DVector::from_element(general_rows, f64::NEG_INFINITY),
                c_upper: DVector::from_element(general_rows, f64::INFINITY),
                e: DMatrix::zeros(equality_rows, n),
                f: DVector::zeros(equality_rows),
            },
        })
    }

    /// Rows per level, general rows and equality rows: the structure a solver is built for.
    pub fn structure(&self) -> HqpStructure {
        HqpStructure {
            n: self.n,
            level_rows: self.levels.iter().map(|l| l.a.nrows()).collect(),
            general_rows: self.constraints.c.nrows(),
            equality_rows: self.constraints.e.nrows(),
        }
    }

    /// `Err` unless every size is consistent with `n`: what [`HqpProblem::validate`] checks first.
    /// Allocation-free on success.
    pub fn validate_sizes(&self) -> Result<(), Error> {
        let n = self.n;
        check_not_empty(n, self.levels.len())?;
        for (k, l) in self.levels.iter().enumerate() {
            if l.a.ncols() != n {
                return Err(Error::InvalidProblem(format!(
                    "level {k}: a has {} columns, expected n = {n}",
                    l.a.ncols()
                )));
            }
            if l.b.len() != l.a.nrows() {
                return Err(Error::InvalidProblem(format!(
                    "level {k}: b has {} entries, a has {} rows",
                    l.b.len(),
                    l.a.nrows()
                )));
            }
            if l.linear.len() != n {
                return Err(Error::InvalidProblem(format!(
                    "level {k}: linear has {} entries, expected n = {n}",
                    l.linear.len()
                )));
            }
        }
        let c = &self.constraints;
        check::size("constraints.lower", c.lower.len(), n)?;
        check::size("constraints.upper", c.upper.len(), n)?;
        check::size("constraints.c columns", c.c.ncols(), n)?;
        check::size("constraints.c_lower", c.c_lower.len(), c.c.nrows())?;
        check::size("constraints.c_upper", c.c_upper.len(), c.c.nrows())?;
        check::size("constraints.e columns", c.e.ncols(), n)?;
        check::size("constraints.f", c.f.len(), c.e.nrows())?;
        Ok(())
    }

    /// `Err` on inconsistent sizes, a non-finite entry in any `a`, `b`, `linear`, `c`, `e` or `f`,
    /// a NaN bound, a lower bound of +∞ or an upper bound of −∞, or `lower > upper`. Solvers call
    /// it on every solve, so that they never run on garbage; callers clamp bounds before.
    /// Allocation-free on success.
    pub fn validate(&self) -> Result<(), Error> {
        self.validate_sizes()?;
        for (k, l) in self.levels.iter().enumerate() {
            finite_level(k, "a", l.a.as_slice())?;
            finite_level(k, "b", l.b.as_slice())?;
            finite_level(k, "linear", l.linear.as_slice())?;
        }
        let c = &self.constraints;
        check::finite("constraints.c", c.c.as_slice())?;
        check::finite("constraints.e", c.e.as_slice())?;
        check::finite("constraints.f", c.f.as_slice())?;
        bounds(
            "constraints.lower/upper",
            c.lower.as_slice(),
            c.upper.as_slice(),
        )?;
        bounds(
            "constraints.c_lower/c_upper",
            c.c_lower.as_slice(),
            c.c_upper.as_slice(),
        )?;
        Ok(())
    }
}

/// An HQP has at least one variable and one level.
fn check_not_empty(n: usize, levels: usize) -> Result<(), Error> {
    if n == 0 {
        return Err(Error::InvalidProblem(
            "an HQP needs at least one variable".into(),
        ));
    }
    if levels == 0 {
        return Err(Error::InvalidProblem(
            "an HQP needs at least one level".into(),
        ));
    }
    Ok(())
}

fn finite_level(k: usize, what: &str, x: &[f64]) -> Result<(), Error> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(Error::InvalidProblem(format!(
            "level {k}: {what}[{i}] is not finite ({}); column-major index",
            x[i]
        ))),
        None => Ok(()),
    }
}

fn bounds(what: &'static str, lo: &[f64], hi: &[f64]) -> Result<(), Error> {
    for (i, (&l, &u)) in lo.iter().zip(hi).enumerate() {
        if l.is_nan() || u.is_nan() {
            return Err(Error::NotFinite {
                what,
                index: i,
                value: f64::NAN,
            });
        }
        if l == f64::INFINITY || u == f64::NEG_INFINITY || l > u {
            return Err(Error::InvalidProblem(format!(
                "{what}[{i}]: lower {l} > upper {u} (or an infinite bound on the wrong side)"
            )));
        }
    }
    Ok(())
}
