use crate::spatial::Se3;

/// What a named frame stands for in the URDF.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameKind {
    /// A URDF link (Pinocchio `BODY`).
    Link,
    /// A URDF movable joint (Pinocchio `JOINT`).
    Joint,
    /// A URDF fixed joint (Pinocchio `FIXED_JOINT`).
    FixedJoint,
}

/// A named frame rigidly attached to a joint (or to the fixed root).
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Name, unique in the model.
    pub name: String,
    /// Link, joint or fixed joint.
    pub kind: FrameKind,
    /// The joint it moves with (`None`: the fixed root, i.e. the world).
    pub parent: Option<usize>,
    /// Placement in the parent joint's frame (Pinocchio `frame.placement`).
    pub placement: Se3,
}
