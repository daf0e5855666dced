//! Models built without touching the file system, for tests, benchmarks and examples.

use super::Model;

/// The project's Panda description, `models/panda.urdf`, embedded at compile time.
pub const PANDA_URDF: &str = include_str!("../../models/panda.urdf");

/// The name of the tool-centre-point frame of [`panda`].
pub const PANDA_TCP: &str = "panda_hand_tcp";

/// The 7-DoF Franka Emika Panda of `models/panda.urdf` (Gaz et al. inertials, Franka limits).
pub fn panda() -> Model {
    // The embedded file is checked by the test suite; failing here is a build defect.
    Model::from_urdf_str(PANDA_URDF).expect("models/panda.urdf embedded in the crate is valid")
}
