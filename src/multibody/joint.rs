use crate::spatial::{axis_angle, Se3};
use nalgebra::Vector3;

/// The kind of a one-degree-of-freedom joint. URDF `fixed` joints do not become joints: their
/// child links are merged into the parent body and kept as frames (as Pinocchio does).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointKind {
    /// Rotation about a unit axis of the joint frame (URDF `revolute` and `continuous`).
    Revolute {
        /// Unit axis in the joint frame.
        axis: Vector3<f64>,
    },
    /// Translation along a unit axis of the joint frame (URDF `prismatic`).
    Prismatic {
        /// Unit axis in the joint frame.
        axis: Vector3<f64>,
    },
}

/// Position, velocity and effort limits of one joint (URDF `<limit>`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower position limit [rad or m] (−∞ for a continuous joint).
    pub lower: f64,
    /// Upper position limit [rad or m] (+∞ for a continuous joint).
    pub upper: f64,
    /// Velocity limit [rad/s or m/s].
    pub velocity: f64,
    /// Effort limit [N·m or N].
    pub effort: f64,
}

/// One movable joint of the tree; its index is both its `q` and its `v` index.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// URDF joint name.
    pub name: String,
    /// Revolute or prismatic, with its axis.
    pub kind: JointKind,
    /// Parent joint (`None`: attached to the fixed root).
    pub parent: Option<usize>,
    /// Placement of this joint's frame in the parent joint's frame at q = 0 (Pinocchio `jointPlacements`).
    pub placement: Se3,
    /// Limits.
    pub limits: JointLimits,
}

impl Joint {
    /// The joint's own motion `jMj(q)`, the transform from its moving frame to its q = 0 frame.
    #[inline]
    pub fn motion(&self, q: f64) -> Se3 {
        match self.kind {
            JointKind::Revolute { axis } => Se3::new(axis_angle(&axis, q), Vector3::zeros()),
            JointKind::Prismatic { axis } => Se3::new(nalgebra::Matrix3::identity(), axis * q),
        }
    }

    /// Whether this is a revolute joint about its own z axis (every Panda joint), whose motion
    /// `Rz(q)` forward kinematics applies without the general Rodrigues formula.
    #[inline]
    pub fn is_revolute_z(&self) -> bool {
        matches!(self.kind, JointKind::Revolute { axis } if axis == Vector3::z())
    }

    /// The joint axis in its own frame.
    #[inline]
    pub fn axis(&self) -> Vector3<f64> {
        match self.kind {
            JointKind::Revolute { axis } | JointKind::Prismatic { axis } => axis,
        }
    }
}
