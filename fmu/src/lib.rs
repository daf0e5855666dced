//! `preimpact-fmu`: the preimpact controller as an FMI co-simulation unit (PreImpact.fmu).
//!
//! This crate is a thin shell over the core crate: it will hold only the FMI entry points, the
//! one variable table and the packaging (see the FMU issue). For now it carries what every FMI
//! face shares: the model identifier and the robot description the FMU ships as
//! `resources/panda.urdf`.
#![warn(missing_docs)]

/// The FMI `modelIdentifier`: the binary is `binaries/<platform>/PreImpact.so`.
pub const MODEL_IDENTIFIER: &str = "PreImpact";

/// The robot description the FMU ships in `resources/panda.urdf` (the repository's `models/panda.urdf`).
pub const RESOURCE_URDF: &str = preimpact::sample_models::PANDA_URDF;

/// Loads the model from the shipped resource, as the FMU's instantiation will.
pub fn resource_model() -> Result<preimpact::Model, preimpact::Error> {
    preimpact::Model::from_urdf_str(RESOURCE_URDF)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_resource_is_the_seven_joint_panda() {
        let model = resource_model().expect("resource URDF parses");
        assert_eq!(model.nv, 7);
        assert!(model.frame_id(preimpact::sample_models::PANDA_TCP).is_ok());
        assert_eq!(MODEL_IDENTIFIER, "PreImpact");
    }
}
