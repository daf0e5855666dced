//! `preimpact-fmu`: the preimpact controller as an FMI co-simulation unit (PreImpact.fmu).
//!
//! A thin shell over the core crate (DESIGN.md, FMI; STYLE.md items 11–15):
//! - [`variables`]: the ONE variable table, its value references and the GUID;
//! - [`description`]: the FMI 2.0 and FMI 3.0 `modelDescription.xml`, generated from the table;
//! - [`documentation`]: the FMU's `documentation/index.html`, generated from the table;
//! - [`model`]: the model adapter (parameters, inputs, outputs, the core `Controller`), no FMI types;
//! - [`clock`]: the experiment's time (start, stop, the communication clock), kept once;
//! - [`instance`]: one instance's FMI-version-independent lifecycle (state, logger, FMU states);
//! - [`resources`]: the resources directory from the importer's URI or path;
//! - [`fmi2`]: the FMI 2.0 Co-Simulation C ABI, hand-written;
//! - [`fmi3`]: the FMI 3.0 Co-Simulation C ABI, hand-written;
//! - `abi`: what the FMI 2.0 and FMI 3.0 C ABIs share (registry, guard, pointers, FMU states).
//!
//! It also carries what every FMI face shares: the model identifier and the robot description
//! the FMU ships as `resources/panda.urdf`.
#![warn(missing_docs)]

mod abi;
pub mod clock;
pub mod description;
pub mod documentation;
pub mod fmi2;
pub mod fmi3;
pub mod instance;
pub mod model;
pub mod resources;
pub mod variables;

/// The FMI `modelIdentifier`: the binary is `binaries/<platform>/PreImpact.so`.
pub const MODEL_IDENTIFIER: &str = "PreImpact";

/// The robot description the FMU ships in `resources/panda.urdf` (the repository's `models/panda.urdf`).
pub const RESOURCE_URDF: &str = preimpact::sample_models::PANDA_URDF;

/// Loads the model from the shipped resource, as the FMU's instantiation will.
pub fn resource_model() -> Result<preimpact::Model, preimpact::Error> {
    preimpact::Model::from_urdf_str(RESOURCE_URDF)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The repository's `models/` directory, which holds what the FMU ships in `resources/`.
    pub(crate) fn resources() -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
    }

    #[test]
    fn shipped_resource_is_the_seven_joint_panda() {
        let model = resource_model().expect("resource URDF parses");
        assert_eq!(model.nv, 7);
        assert!(model.frame_id(preimpact::sample_models::PANDA_TCP).is_ok());
        assert_eq!(MODEL_IDENTIFIER, "PreImpact");
    }
}
