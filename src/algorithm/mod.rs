//! Rigid-body algorithms as free functions `(&Model, &mut Data, q, v, …)`, one family per file,
//! named after Pinocchio's. Every one is allocation-free and checks its inputs' sizes and
//! finiteness, returning [`crate::Error`] rather than computing on garbage.

mod cholesky;
mod crba;
mod derivatives;
mod jacobian;
mod kinematics;
mod rnea;

pub use cholesky::{compute_mass_cholesky, mass_inverse_mul_mut};
pub use crba::{compute_mass_and_gravity, crba};
pub use derivatives::{
    frame_jacobian_derivative, frame_jacobian_derivative_dot, frame_jacobian_derivative_dot_into,
    kinetic_energy_gradient_into, mass_matrix_derivative, mass_matrix_derivative_dot,
    mass_matrix_derivative_dot_into,
};
pub use jacobian::{frame_classical_acceleration_bias, frame_jacobian};
pub use kinematics::{forward_kinematics, frame_placement};
pub use rnea::{coriolis_torque, generalized_gravity, nonlinear_effects, rnea};
