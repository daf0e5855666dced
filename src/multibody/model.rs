use super::{Frame, Joint};
use crate::spatial::Inertia;
use crate::Error;
use nalgebra::Vector3;
use std::path::Path;

/// The immutable robot model: a tree of one-DoF joints in topological order (a parent's index is
/// smaller than its children's), one rigid body per joint, and named frames.
/// Build it once with [`Model::from_urdf`]; runtime quantities (payload included) live in
/// [`crate::Data`].
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// URDF robot name.
    pub name: String,
    /// Number of configuration variables (= `nv`: every joint has one degree of freedom).
    pub nq: usize,
    /// Number of velocity variables.
    pub nv: usize,
    /// Movable joints, index = q/v index (Pinocchio's `joints` minus the universe).
    pub joints: Vec<Joint>,
    /// Inertia of the body moved by each joint, in that joint's frame, with the links attached by
    /// fixed joints merged in (Pinocchio `inertias`).
    pub inertias: Vec<Inertia>,
    /// Inertia of the links fixed to the world (the base); it never enters the dynamics.
    pub root_inertia: Inertia,
    /// Every URDF link, movable joint and fixed joint as a named frame.
    pub frames: Vec<Frame>,
    /// One past the last joint of each joint's subtree: joints are numbered depth-first, so the
    /// subtree of `i` is `i..subtree_end[i]` (Pinocchio `subtrees`, as a range).
    pub subtree_end: Vec<usize>,
    /// Gravity acceleration in the world frame [m/s²] (Pinocchio's default `(0, 0, −9.81)`).
    pub gravity: Vector3<f64>,
}

impl Model {
    /// Reads a URDF file (see [`crate::parsers::urdf`] for what is supported).
    pub fn from_urdf(path: impl AsRef<Path>) -> Result<Model, Error> {
        crate::parsers::urdf::model_from_file(path.as_ref())
    }

    /// Parses a URDF document held in memory.
    pub fn from_urdf_str(xml: &str) -> Result<Model, Error> {
        crate::parsers::urdf::model_from_str(xml)
    }

    /// The index of the frame called `name`.
    pub fn frame_id(&self, name: &str) -> Result<usize, Error> {
        self.frames
            .iter()
            .position(|f| f.name == name)
            .ok_or_else(|| Error::UnknownFrame {
                name: name.to_owned(),
                known: self.frames.len(),
            })
    }

    /// The index of the movable joint called `name`.
    pub fn joint_id(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// True if joint `ancestor` is `joint` or lies on its path to the root. O(1).
    #[inline]
    pub fn supports(&self, ancestor: usize, joint: usize) -> bool {
        ancestor <= joint && joint < self.subtree_end[ancestor]
    }

    /// Lower position limits, one per joint.
    pub fn lower_position_limit(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.limits.lower).collect()
    }

    /// Upper position limits, one per joint.
    pub fn upper_position_limit(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.limits.upper).collect()
    }

    /// Velocity limits, one per joint.
    pub fn velocity_limit(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.limits.velocity).collect()
    }

    /// Effort limits, one per joint.
    pub fn effort_limit(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.limits.effort).collect()
    }
}
