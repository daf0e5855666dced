#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod algorithm;
mod check;
pub mod control;
mod error;
pub mod hqp;
pub mod impact;
pub mod multibody;
pub mod parsers;
pub mod plan;
pub mod recording;
pub mod sim;
pub mod spatial;
pub mod tasks;

pub use error::Error;
pub use multibody::{
    sample_models, Data, Frame, FrameKind, GazFriction, Joint, JointKind, JointLimits, Model,
    Payload,
};
