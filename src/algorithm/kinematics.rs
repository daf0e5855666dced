use crate::spatial::{Motion, Se3};
use crate::{check, Data, Error, Model};

/// Forward kinematics: world placement `oMi` of every joint frame and the world-frame motion
/// subspace `S_i` (linear part at the world origin) of every joint, for configuration `q`.
/// Pinocchio `forwardKinematics(model, data, q)` + the columns of `computeJointJacobians`.
/// Allocation-free.
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) -> Result<(), Error> {
    check::joint_vector("q", q, model.nq)?;
    for (i, joint) in model.joints.iter().enumerate() {
        let omi = if joint.is_revolute_z() {
            // Every Panda joint: oMi = (oMparent · placement) · Rz(q), a rotation of two columns.
            let a = match joint.parent {
                Some(p) => data.omi[p].compose(&joint.placement),
                None => joint.placement,
            };
            rotated_about_z(&a, q[i])
        } else {
            let li_mi = joint.placement.compose(&joint.motion(q[i]));
            match joint.parent {
                Some(p) => data.omi[p].compose(&li_mi),
                None => li_mi,
            }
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

/// `a · Rz(θ)`: turns the first two columns of a's rotation, keeps the third and the translation.
#[inline]
fn rotated_about_z(a: &Se3, theta: f64) -> Se3 {
    let (s, c) = theta.sin_cos();
    let r = &a.rotation;
    let (x, y) = (r.column(0), r.column(1));
    Se3 {
        rotation: nalgebra::Matrix3::from_columns(&[
            x * c + y * s,
            y * c - x * s,
            r.column(2).into(),
        ]),
        translation: a.translation,
    }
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
