use super::frame_placement;
use crate::spatial::Motion;
use crate::{check, Data, Error, Model};
use nalgebra::{DMatrix, Matrix6xX};

/// `∂M/∂q_k` into `dm` (n × n), exact, from the composites of the last [`super::crba`] or
/// [`super::compute_mass_and_gravity`]. Allocation-free.
///
/// With world-frame quantities, moving joint k moves its subtree rigidly with twist `S_k`, so for
/// `i` supporting `j` (`M_ij = S_iᵀ I^c_j S_j`): the entry is unchanged when k supports i (the whole
/// pair moves rigidly); when k lies on the path from i to j, `∂M_ij = S_iᵀ (S_k ×* I^c_j S_j)`;
/// when k lies in j's subtree below j, only the part `I^c_k` moves:
/// `∂M_ij = S_iᵀ (S_k ×* (I^c_k S_j) − I^c_k (S_k ×ₘ S_j))`.
pub fn mass_matrix_derivative(
    model: &Model,
    data: &Data,
    k: usize,
    dm: &mut DMatrix<f64>,
) -> Result<(), Error> {
    check::size("joint index", k.min(model.nv), k)?;
    check::size("dM rows", dm.nrows(), model.nv)?;
    check::size("dM columns", dm.ncols(), model.nv)?;
    dm.fill(0.0);
    let sk = data.motion_subspace[k];
    for j in 0..model.nv {
        let sj = data.motion_subspace[j];
        let fj = data.composite_inertias[j].mul_motion(&sj);
        let below = if model.supports(j, k) && k != j {
            let ick = &data.composite_inertias[k];
            let f = sk.cross_force(&ick.mul_motion(&sj));
            let g = ick.mul_motion(&sk.cross_motion(&sj));
            Some(crate::spatial::Force {
                linear: f.linear - g.linear,
                angular: f.angular - g.angular,
            })
        } else {
            None
        };
        let on_path = model.supports(k, j);
        let mut step = Some(j);
        while let Some(i) = step {
            let si = &data.motion_subspace[i];
            let val = if model.supports(k, i) {
                0.0
            } else if on_path {
                si.dot(&sk.cross_force(&fj))
            } else if let Some(f) = &below {
                si.dot(f)
            } else {
                0.0
            };
            dm[(i, j)] = val;
            dm[(j, i)] = val;
            step = model.joints[i].parent;
        }
    }
    Ok(())
}

/// `∂J/∂q_k` of the world-aligned frame Jacobian of [`super::frame_jacobian`] into `dj` (6 × n),
/// exact, from the last forward kinematics. Allocation-free.
///
/// For a joint i on the frame's chain, column `J_i = (v_i, ω_i)` with `v_i` the velocity it gives
/// the frame origin: if k supports i, the column turns with joint k, `∂J_i = (ω_k × v_i, ω_k × ω_i)`;
/// if k lies between i and the frame, only the origin moves, `∂J_i = (ω_i × v_k, 0)`.
pub fn frame_jacobian_derivative(
    model: &Model,
    data: &Data,
    frame: usize,
    k: usize,
    dj: &mut Matrix6xX<f64>,
) -> Result<(), Error> {
    check::size("joint index", k.min(model.nv), k)?;
    check::size("frame index", frame.min(model.frames.len()), frame)?;
    check::size("dJ columns", dj.ncols(), model.nv)?;
    dj.fill(0.0);
    let Some(fj) = model.frames[frame].parent else {
        return Ok(());
    };
    if !model.supports(k, fj) {
        return Ok(());
    }
    let p = frame_placement(model, data, frame).translation;
    let column = |s: &Motion| (s.linear_at(&p), s.angular);
    let (vk, wk) = column(&data.motion_subspace[k]);
    let mut step = Some(fj);
    while let Some(i) = step {
        let (vi, wi) = column(&data.motion_subspace[i]);
        let (dv, dw) = if model.supports(k, i) {
            (wk.cross(&vi), wk.cross(&wi))
        } else {
            (wi.cross(&vk), nalgebra::Vector3::zeros())
        };
        let mut col = dj.column_mut(i);
        col.fixed_rows_mut::<3>(0).copy_from(&dv);
        col.fixed_rows_mut::<3>(3).copy_from(&dw);
        step = model.joints[i].parent;
    }
    Ok(())
}
