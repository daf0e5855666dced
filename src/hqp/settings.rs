//! Solver settings, shared by [`super::DenseHqp`] and [`super::ClarabelHqp`].

use crate::{check, Error};
use serde::{Deserialize, Serialize};

/// Settings of the HQP solvers, fixed at construction. A scenario's JSON deserialises into it;
/// absent fields take their defaults and unknown fields are an error.
///
/// There is no Tikhonov regularisation: the dense path resolves rank deficiency with
/// rank-revealing orthogonal factorisations and takes the minimum-norm step on every face (the
/// limit of a damped step as the damping goes to 0), so no level's objective is perturbed and the
/// optimal set carried to the levels below is exactly `{A_k χ = A_k χ*_k}` within the constraints.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HqpSettings {
    /// Active-set iterations allowed per level (and for the phase-1 problem). Default 100.
    pub max_iterations: usize,
    /// Largest constraint violation (a distance in χ-space: rows are normalised) still counted as feasible. Default 1e-9.
    pub feasibility_tolerance: f64,
    /// Relative threshold below which a pivot, a singular direction or a row in the reduced space counts as zero. Default 1e-10.
    pub rank_tolerance: f64,
    /// Relative threshold (to the gradient's scale) below which a wrong-signed multiplier still counts as optimal. Default 1e-11.
    pub optimality_tolerance: f64,
    /// Whether [`super::DenseHqp::solve_from`] starts each level from the working set it is given
    /// (the controller's previous period); false: every solve starts cold, the working sets are
    /// only recorded. Default true.
    pub warm_start: bool,
}

impl Default for HqpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            feasibility_tolerance: 1e-9,
            rank_tolerance: 1e-10,
            optimality_tolerance: 1e-11,
            warm_start: true,
        }
    }
}

impl HqpSettings {
    /// `Err(OutOfRange)` for a zero iteration limit or a tolerance that is not in `(0, 1)`.
    pub fn validate(&self) -> Result<(), Error> {
        let iterations = self.max_iterations;
        check::within(
            "max_iterations",
            iterations as f64,
            iterations > 0,
            "at least 1",
        )?;
        for (what, value) in [
            ("feasibility_tolerance", self.feasibility_tolerance),
            ("rank_tolerance", self.rank_tolerance),
            ("optimality_tolerance", self.optimality_tolerance),
        ] {
            check::within(what, value, value > 0.0 && value < 1.0, "in (0, 1)")?;
        }
        Ok(())
    }
}
