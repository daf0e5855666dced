//! Recorded joint trajectories (`t, q1..qn, dq1..dqn, tau1..taun` CSV, non-uniform time stamps),
//! the joint-acceleration estimate they lack, and the inverse-dynamics residual against them.

mod csv;
mod derivative;
mod replay;

pub use csv::Recording;
pub use derivative::{local_polynomial_derivative, DerivativeSettings};
pub use replay::{replay_dynamics, ReplayReport};
