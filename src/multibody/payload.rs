use crate::spatial::Inertia;
use nalgebra::{Matrix3, Vector3};

/// A rigid payload held by the robot (the paper's rotors: 0.75 kg and 1.5 kg), given in the axes
/// of the frame it is attached to. Attach it with [`crate::Data::set_payload`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Payload {
    /// Mass \[kg\], ≥ 0.
    pub mass: f64,
    /// Centre of mass in the attachment frame \[m\].
    pub com: Vector3<f64>,
    /// Rotational inertia about its centre of mass, attachment-frame axes [kg·m²]; zero for a point mass.
    pub inertia_com: Matrix3<f64>,
}

impl Payload {
    /// A point mass at `com`.
    pub fn point_mass(mass: f64, com: Vector3<f64>) -> Self {
        Self {
            mass,
            com,
            inertia_com: Matrix3::zeros(),
        }
    }

    /// The payload as a rigid-body inertia in its attachment frame.
    pub fn inertia(&self) -> Inertia {
        Inertia::new(self.mass, self.com, self.inertia_com)
    }
}
