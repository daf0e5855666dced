//! Spatial algebra on nalgebra fixed-size types: rigid transforms, twists, wrenches and rigid-body
//! inertias. Linear parts come first everywhere (Pinocchio's convention), and all quantities used
//! by the algorithms are expressed in the world frame at the world origin unless a name says otherwise.

mod inertia;
mod motion;
mod se3;

pub use inertia::{Inertia, WorldInertia};
pub use motion::{Force, Motion};
pub use se3::{axis_angle, axis_angle_vector, log3, rpy_to_matrix, Se3};
