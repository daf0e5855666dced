use crate::spatial::{Motion, Se3};
use crate::{check, Data, Error, Model};

/// Forward kinematics: world placement `oMi` of every joint frame and the world-frame motion
/// subspace `S_i` (linear part at the world origin) of every joint, for configuration `q`.
/// Pinocchio `forwardKinematics(model, data, q)` + the columns of `computeJointJacobians`.
/// Allocation-free.
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) -> Result<(), Error> {
    check::joint_vector("q", q, model.nq)?;
    for (i, joint) in model.joints.iter().enumerate() {
        let li_mi = joint.placement.compose(&joint.motion(q[i]));
        let omi = match joint.parent {
            Some(p) => data.omi[p].compose(&li_mi),
            None => li_mi,
        };
        let axis = omi.rotation * joint.axis();
        data.motion_subspace[i] = match joint.kind {
            crate::JointKind::Revolute { .. } => Motion {
                linear: omi.translation.cross(&axis),
                angular: axis,
            },
            crate::JointKind::Prismatic { .. } => Motion {
                linear: axis,
                angular: nalgebra::Vector3::zeros(),
            },
        };
        data.omi[i] = omi;
    }
    Ok(())
}

/// World placement `oMf` of frame `frame`, from the joint placements of the last
/// [`forward_kinematics`]. Pinocchio `updateFramePlacement`.
#[inline]
pub fn frame_placement(model: &Model, data: &Data, frame: usize) -> Se3 {
    let f = &model.frames[frame];
    match f.parent {
        Some(j) => data.omi[j].compose(&f.placement),
        None => f.placement,
    }
}
