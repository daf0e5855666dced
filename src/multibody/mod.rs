//! The robot: an immutable [`Model`] (kinematic tree, inertias, limits, frames) and the
//! preallocated [`Data`] workspace the algorithms write into (Pinocchio's Model/Data split).

mod data;
mod frame;
mod friction;
mod joint;
mod model;
mod payload;
pub mod sample_models;

pub use data::Data;
pub use frame::{Frame, FrameKind};
pub use friction::GazFriction;
pub use joint::{Joint, JointKind, JointLimits};
pub use model::Model;
pub use payload::Payload;
