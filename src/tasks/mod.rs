//! The tasks of the paper's stack, each writing its rows `(A, b)` of a least-squares objective
//! `½‖A χ − b‖²` in the joint velocity χ = q̇ into a caller's buffer (weights enter as a `√w`
//! row scaling), and the joint-velocity bounds every level obeys. Allocation-free.
//!
//! Level 1 is [`clik`] (eq. 4); level 2 is β · [`impact_measure`] (eq. 16) + α ·
//! [`joint_midrange`] (eq. 17) + [`damping`]; [`mod@impact_load`] replaces eq. 16 as an option that
//! knows the impact's direction (beyond the paper). [`newton_step`] is the default level 2: the
//! same optimum as eq. 16 + eq. 17, approached smoothly (beyond the paper).

pub mod clik;
pub mod damping;
pub mod impact_load;
pub mod impact_measure;
pub mod joint_midrange;
pub mod limits;
pub mod newton_step;

pub use clik::{pose_error, write_clik_rows, ClikTerms};
pub use damping::write_damping_rows;
pub use impact_load::{impact_load, write_impact_load_rows, ImpactLoadWorkspace};
pub use impact_measure::write_impact_measure_rows;
pub use joint_midrange::write_midrange_rows;
pub use limits::{
    motion_bounds_into, velocity_bounds_into, PreviousMotion, VelocityBoundSettings,
    PANDA_MAX_ACCELERATION, PANDA_MAX_JERK,
};
