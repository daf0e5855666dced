//! Strict hierarchical QP (eq. 1).
//!
//! Level k of eq. 1 minimises `½‖A_k χ − b_k‖²` (here plus a linear term `ℓ_kᵀχ`) subject to
//! the inequality constraints `C χ ≤ d` and the equalities `E χ = f` that hold at every level,
//! and to the optimality equalities `A_j χ = A_j χ*_j` of every level j < k (`E_k = A_{k−1}`,
//! `f_k = A_{k−1} χ*_{k−1}`). Because `½‖A χ − b‖²` is strictly convex in `A χ`, every optimum of
//! a level has the same `A_k χ`, so these equalities (with the constraints) describe the level's
//! optimal set exactly; a linear term outside the row space of `A_k` adds one more equality,
//! `ℓ_⊥ᵀχ = ℓ_⊥ᵀχ*_k`.
//!
//! Two solvers share one problem type ([`HqpProblem`]), one settings type ([`HqpSettings`]) and
//! one solution type ([`HqpSolution`]):
//!
//! - [`DenseHqp`], the controller's path: the **null-space cascade**. Writing `χ = χ₀ + Z z`
//!   with Z an orthonormal basis of the null space of every equality so far, the optimality
//!   equalities hold by construction, so level k is the small QP in z
//!   `min ½‖A_k(χ₀ + Z z) − b_k‖² + ℓ_kᵀ Z z` over the constraints mapped through `χ₀ + Z z`,
//!   solved by a primal active-set method (`active_set.rs`) that is exact for rank-deficient
//!   levels and degenerate, parallel or redundant constraints. For the Panda (7 joints) level 1
//!   has 7 variables and a 6-D task, so level 2 is usually a 1-variable bounded problem. It is
//!   equivalent to eq. 1 (same feasible set at every level) but never hands a solver the
//!   linearly dependent equality rows that eq. 1 produces once bounds are active.
//!   [`DenseHqp::solve_from`] warm-starts each level from the working sets of a previous solve
//!   ([`WorkingSets`], the controller's last period), the cold [`DenseHqp::solve`] its fallback and
//!   oracle.
//! - [`ClarabelHqp`], the reference: eq. 1 literally, one Clarabel interior-point QP per level.
//!
//! ```
//! use nalgebra::{DMatrix, DVector};
//! use preimpact::hqp::{ClarabelHqp, DenseHqp, HqpProblem, HqpSettings, LevelStatus};
//!
//! // Level 1: χ₁ + χ₂ = 2 (one task row); level 2: χ₂ as close to 3 as allowed; χ ∈ [−1, 1.5]².
//! let mut p = HqpProblem::new(2, &[1, 1], 0, 0)?;
//! p.levels[0].a = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
//! p.levels[0].b[0] = 2.0;
//! p.levels[1].a = DMatrix::from_row_slice(1, 2, &[0.0, 1.0]);
//! p.levels[1].b[0] = 3.0;
//! p.constraints.lower.fill(-1.0);
//! p.constraints.upper.fill(1.5);
//!
//! let mut dense = DenseHqp::new(&p, HqpSettings::default())?; // allocates once
//! let s = dense.solve(&p)?; // allocation-free
//! assert_eq!(s.status, [LevelStatus::Optimal, LevelStatus::Optimal]);
//! assert!((s.chi[0] - 0.5).abs() < 1e-12 && (s.chi[1] - 1.5).abs() < 1e-12);
//!
//! let mut reference = ClarabelHqp::new(&p, HqpSettings::default())?;
//! assert!((&reference.solve(&p)?.chi - DVector::from_vec(vec![0.5, 1.5])).amax() < 1e-6);
//! # Ok::<(), preimpact::Error>(())
//! ```
//!
//! The dense path exists for speed: Clarabel takes 44–78 µs per 7-variable level on these
//! machines (an interior-point method cannot warm-start), while the controller's whole step has
//! to fit in 20 µs. Clarabel stays as the independent reference the dense path is tested
//! against (`tests/hqp.rs`).

mod active_set;
mod clarabel;
mod dense;
mod kernels;
mod linalg;
mod nullspace;
mod problem;
mod settings;
mod solution;
mod working_set;

pub use clarabel::{ClarabelHqp, KktSolver};
pub use dense::DenseHqp;
pub use kernels::{faer_is_allocation_free, DenseKernels, FAER_MIN_VARIABLES};
pub use problem::{Constraints, HqpProblem, HqpStructure, Level};
pub use settings::HqpSettings;
pub use solution::{HqpSolution, LevelStatus};
pub use working_set::WorkingSets;
