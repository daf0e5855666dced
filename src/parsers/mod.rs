//! Readers of robot descriptions. No parser type leaks out of this module.

pub mod urdf;
