use super::frame_placement;
use crate::spatial::Motion;
use crate::{check, Data, Error, Model};
use nalgebra::Matrix6xX;

/// The 6 × nv geometric Jacobian of frame `frame`, world-aligned at the frame origin, linear rows
/// first: `[v_f; ω] = J q̇` with `v_f` the velocity of the frame origin in world axes. Pinocchio
/// `getFrameJacobian(..., LOCAL_WORLD_ALIGNED)`. Uses the last [`super::forward_kinematics`].
/// Allocation-free.
pub fn frame_jacobian(
    model: &Model,
    data: &Data,
    frame: usize,
    j: &mut Matrix6xX<f64>,
) -> Result<(), Error> {
    check::size("jacobian columns", j.ncols(), model.nv)?;
    check::index("frame index", frame, model.frames.len())?;
    j.fill(0.0);
    let p = frame_placement(model, data, frame).translation;
    let mut k = model.frames[frame].parent;
    while let Some(i) = k {
        let s = &data.motion_subspace[i];
        let lin = s.linear_at(&p);
        let mut col = j.column_mut(i);
        col[0] = lin.x;
        col[1] = lin.y;
        col[2] = lin.z;
        col[3] = s.angular.x;
        col[4] = s.angular.y;
        col[5] = s.angular.z;
        k = model.joints[i].parent;
    }
    Ok(())
}

/// `J̇ q̇` of frame `frame` (world-aligned, linear first): the classical acceleration of the frame
/// origin and the angular acceleration when q̈ = 0, i.e. what `J q̈` is added to. Pinocchio
/// `forwardKinematics(q, v, 0)` + `getFrameClassicalAcceleration(..., LOCAL_WORLD_ALIGNED)`.
/// Runs its own forward kinematics and velocity pass (fills `data.v`, `data.a`). Allocation-free.
pub fn frame_classical_acceleration_bias(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    v: &[f64],
    frame: usize,
) -> Result<Motion, Error> {
    super::forward_kinematics(model, data, q)?;
    check::joint_vector("dq", v, model.nv)?;
    check::index("frame index", frame, model.frames.len())?;
    for (i, joint) in model.joints.iter().enumerate() {
        let s = data.motion_subspace[i] * v[i];
        let (vp, ap) = match joint.parent {
            Some(p) => (data.v[p], data.a[p]),
            None => (Motion::zero(), Motion::zero()),
        };
        let vi = vp + s;
        data.a[i] = ap + vi.cross_motion(&s);
        data.v[i] = vi;
    }
    let Some(j) = model.frames[frame].parent else {
        return Ok(Motion::zero());
    };
    let p = frame_placement(model, data, frame).translation;
    let (vel, acc) = (data.v[j], data.a[j]);
    let vp = vel.linear_at(&p);
    Ok(Motion {
        linear: acc.linear_at(&p) + vel.angular.cross(&vp),
        angular: acc.angular,
    })
}
