use super::{Model, Payload};
use crate::spatial::{Force, Inertia, Motion, Se3, WorldInertia};
use crate::Error;
use nalgebra::{Cholesky, DMatrix, DVector, Dyn};

/// The preallocated workspace of every algorithm (Pinocchio's `Data`). [`Data::new`] allocates all
/// buffers once; the algorithms only write into them.
///
/// Spatial quantities are expressed with world axes at the world origin ("world frame").
#[derive(Clone, Debug)]
pub struct Data {
    /// World placement of each joint frame, dim nv (Pinocchio `oMi`).
    pub omi: Vec<Se3>,
    /// Joint motion subspace in the world frame, dim nv (Pinocchio's columns of `J`).
    pub motion_subspace: Vec<Motion>,
    /// Inertia of each body including the payload, in its joint frame, dim nv.
    pub body_inertias: Vec<Inertia>,
    /// Body inertias in the world frame, dim nv (Pinocchio `oinertias`).
    pub world_inertias: Vec<WorldInertia>,
    /// Composite inertia of each subtree in the world frame, dim nv (Pinocchio `oYcrb`).
    pub composite_inertias: Vec<WorldInertia>,
    /// Body twists in the world frame, dim nv (Pinocchio `ov`).
    pub v: Vec<Motion>,
    /// Body spatial accelerations in the world frame, dim nv (Pinocchio `oa`).
    pub a: Vec<Motion>,
    /// Wrench transmitted by each joint to its subtree, world frame, dim nv (Pinocchio `of`).
    pub f: Vec<Force>,
    /// Joint-space mass matrix M(q), nv × nv, both triangles filled (Pinocchio `M`).
    pub mass_matrix: DMatrix<f64>,
    /// Joint torques of the last [`crate::algorithm::rnea`], dim nv (Pinocchio `tau`).
    pub tau: DVector<f64>,
    /// Generalized gravity g(q), dim nv (Pinocchio `g`).
    pub gravity_torque: DVector<f64>,
    /// Nonlinear effects C(q, q̇) q̇ + g(q), dim nv (Pinocchio `nle`).
    pub nle: DVector<f64>,
    /// Coriolis and centrifugal torques C(q, q̇) q̇, dim nv.
    pub coriolis_torque: DVector<f64>,
    /// Cholesky factor of M; `None` only while it is being recomputed.
    pub(crate) mass_cholesky: Option<Cholesky<f64, Dyn>>,
    /// Whether `mass_cholesky` holds the factor of the current `mass_matrix`.
    pub(crate) cholesky_valid: bool,
    /// Attached payload and the frame it is attached to.
    payload: Option<(usize, Payload)>,
}

impl Data {
    /// Allocates every buffer for `model`.
    pub fn new(model: &Model) -> Data {
        let n = model.nv;
        Data {
            omi: vec![Se3::identity(); n],
            motion_subspace: vec![Motion::zero(); n],
            body_inertias: model.inertias.clone(),
            world_inertias: vec![WorldInertia::default(); n],
            composite_inertias: vec![WorldInertia::default(); n],
            v: vec![Motion::zero(); n],
            a: vec![Motion::zero(); n],
            f: vec![Force::zero(); n],
            mass_matrix: DMatrix::zeros(n, n),
            tau: DVector::zeros(n),
            gravity_torque: DVector::zeros(n),
            nle: DVector::zeros(n),
            coriolis_torque: DVector::zeros(n),
            mass_cholesky: Some(Cholesky::new_unchecked(DMatrix::identity(n, n))),
            cholesky_valid: false,
            payload: None,
        }
    }

    /// Attaches a rigid payload to frame `frame` (replacing any previous one). Allocation-free:
    /// it only rewrites the inertia of the body that carries the frame.
    pub fn set_payload(
        &mut self,
        model: &Model,
        frame: usize,
        payload: Payload,
    ) -> Result<(), Error> {
        crate::check::index("frame index", frame, model.frames.len())?;
        let fr = &model.frames[frame];
        let check = |ok: bool, why: &str| {
            if ok {
                Ok(())
            } else {
                Err(Error::InvalidPayload(why.to_owned()))
            }
        };
        check(
            payload.mass.is_finite() && payload.mass >= 0.0,
            "mass must be finite and ≥ 0 kg",
        )?;
        check(
            payload.com.iter().all(|x| x.is_finite()),
            "centre of mass must be finite",
        )?;
        let ic = &payload.inertia_com;
        check(ic.iter().all(|x| x.is_finite()), "inertia must be finite")?;
        check(
            (ic - ic.transpose()).amax() <= 1e-12 * (1.0 + ic.amax()),
            "inertia must be symmetric",
        )?;
        check(
            ic.symmetric_eigenvalues().iter().all(|&l| l >= -1e-12),
            "inertia must be positive semi-definite",
        )?;
        let Some(joint) = fr.parent else {
            return Err(Error::InvalidPayload(format!(
                "frame '{}' is fixed to the world: a payload there has no effect",
                fr.name
            )));
        };
        self.clear_payload(model);
        self.body_inertias[joint] =
            model.inertias[joint] + payload.inertia().transformed(&fr.placement);
        self.payload = Some((frame, payload));
        Ok(())
    }

    /// Removes the payload, restoring the model's inertias. Allocation-free.
    pub fn clear_payload(&mut self, model: &Model) {
        if let Some((frame, _)) = self.payload.take() {
            if let Some(j) = model.frames[frame].parent {
                self.body_inertias[j] = model.inertias[j];
            }
        }
    }

    /// The attached payload and its frame, if any.
    pub fn payload(&self) -> Option<(usize, Payload)> {
        self.payload
    }
}
