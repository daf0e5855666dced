//! The paper's Section III: the impulsive contact model (eq. 6–11), the force⇄impulse map and its
//! identification with the restitution coefficient, and Walker's dynamic impact measure (eq. 12)
//! with its exact gradient; eq. 16's least-squares row is [`crate::tasks::write_impact_measure_rows`].

mod contact;
mod identification;
mod material;
mod measure;

pub use contact::{
    approach_speed_for_impulse, compute_contact_terms, impulse, impulse_with_friction,
    normal_effective_mass, velocity_jump_into, ContactTerms, ContactWorkspace, Impulse, NormalMass,
};
pub use identification::{
    extract_impacts, identify, read_impact_file, ExtractionSettings, Identification,
    IdentifiedImpact, ImpactFile, ImpactSample, MAX_CORRELATION, MIN_SPAN,
};
pub use material::ImpactMaterial;
pub use measure::{
    impact_measure, impact_measure_at, impact_measure_value, MeasureStatus, MeasureWorkspace,
};
