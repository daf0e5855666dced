use crate::{Data, Error, Model};

/// World-frame body inertias and subtree composites from the last forward kinematics.
fn composite_inertias(model: &Model, data: &mut Data) {
    for i in 0..model.nv {
        let wi = data.body_inertias[i].to_world(&data.omi[i]);
        data.world_inertias[i] = wi;
        data.composite_inertias[i] = wi;
    }
    // Children have larger indices than their parents: one backward sweep sums each subtree.
    for i in (0..model.nv).rev() {
        if let Some(p) = model.joints[i].parent {
            let c = data.composite_inertias[i];
            data.composite_inertias[p] += c;
        }
    }
}

/// Fills the mass matrix from the composites: `M_ji = S_jᵀ (I^c_i S_i)` for every `j` supporting `i`.
fn mass_from_composites(model: &Model, data: &mut Data) {
    let m = &mut data.mass_matrix;
    m.fill(0.0);
    for i in 0..model.nv {
        let f = data.composite_inertias[i].mul_motion(&data.motion_subspace[i]);
        let mut k = Some(i);
        while let Some(j) = k {
            let mji = data.motion_subspace[j].dot(&f);
            m[(j, i)] = mji;
            m[(i, j)] = mji;
            k = model.joints[j].parent;
        }
    }
}

/// `g_i = S_iᵀ I^c_i a_g`, with `a_g = (−g, 0)` the spatial acceleration that stands for gravity.
fn gravity_from_composites(model: &Model, data: &mut Data) {
    let minus_g = -model.gravity;
    for i in 0..model.nv {
        let c = &data.composite_inertias[i];
        let f = crate::spatial::Force {
            linear: minus_g * c.mass,
            angular: c.first_moment.cross(&minus_g),
        };
        data.gravity_torque[i] = data.motion_subspace[i].dot(&f);
    }
}

/// Composite Rigid Body Algorithm: the joint-space mass matrix M(q) into `data.mass_matrix`
/// (both triangles), payload included. Runs forward kinematics. Pinocchio `crba` (+ symmetrisation).
/// Allocation-free.
pub fn crba(model: &Model, data: &mut Data, q: &[f64]) -> Result<(), Error> {
    super::forward_kinematics(model, data, q)?;
    composite_inertias(model, data);
    mass_from_composites(model, data);
    data.cholesky_valid = false;
    Ok(())
}

/// One sweep for the terms a torque controller needs every period: forward kinematics, M(q) into
/// `data.mass_matrix` and g(q) into `data.gravity_torque`, sharing the composite inertias.
/// Equals [`crba`] followed by [`super::generalized_gravity`]. Allocation-free.
pub fn compute_mass_and_gravity(model: &Model, data: &mut Data, q: &[f64]) -> Result<(), Error> {
    super::forward_kinematics(model, data, q)?;
    composite_inertias(model, data);
    mass_from_composites(model, data);
    gravity_from_composites(model, data);
    data.cholesky_valid = false;
    Ok(())
}

pub(super) fn gravity(model: &Model, data: &mut Data, q: &[f64]) -> Result<(), Error> {
    super::forward_kinematics(model, data, q)?;
    composite_inertias(model, data);
    gravity_from_composites(model, data);
    Ok(())
}
