use super::frame_placement;
use crate::spatial::Motion;
use crate::{check, Data, Error, Model};
use nalgebra::{DMatrix, Matrix6xX, Vector3};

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
    check::index("joint index", k, model.nv)?;
    check::size("dM rows", dm.nrows(), model.nv)?;
    check::size("dM columns", dm.ncols(), model.nv)?;
    dm.fill(0.0);
    for_each_mass_derivative(model, data, k, |i, j, v| {
        dm[(i, j)] = v;
        dm[(j, i)] = v;
    });
    Ok(())
}

/// `⟨∂M/∂q_k, P⟩ = Σ_ij ∂M_ij P_ij` without forming `∂M/∂q_k` (what gradients of functions of M
/// need). Allocation-free.
pub fn mass_matrix_derivative_dot(
    model: &Model,
    data: &Data,
    k: usize,
    p: &DMatrix<f64>,
) -> Result<f64, Error> {
    check::index("joint index", k, model.nv)?;
    check::size("P rows", p.nrows(), model.nv)?;
    check::size("P columns", p.ncols(), model.nv)?;
    let mut sum = 0.0;
    for_each_mass_derivative(model, data, k, |i, j, v| {
        sum += if i == j {
            v * p[(i, i)]
        } else {
            v * (p[(i, j)] + p[(j, i)])
        };
    });
    Ok(sum)
}

/// Calls `f(i, j, ∂M_ij/∂q_k)` for every `i` supporting `j` whose entry can be non-zero.
#[inline]
fn for_each_mass_derivative(
    model: &Model,
    data: &Data,
    k: usize,
    mut f: impl FnMut(usize, usize, f64),
) {
    let sk = data.motion_subspace[k];
    for j in 0..model.nv {
        let sj = data.motion_subspace[j];
        // The wrench whose pairing with S_i gives ∂M_ij, by where k lies relative to j, and the
        // first i on j's path to the root whose entry moves: when k supports j, the entries with
        // i between k and j are zero (that part moves rigidly), so i starts above k.
        let (moved, start) = if model.supports(k, j) {
            (
                sk.cross_force(&data.composite_inertias[j].mul_motion(&sj)),
                model.joints[k].parent,
            )
        } else if model.supports(j, k) {
            let ick = &data.composite_inertias[k];
            let a = sk.cross_force(&ick.mul_motion(&sj));
            let b = ick.mul_motion(&sk.cross_motion(&sj));
            let force = crate::spatial::Force {
                linear: a.linear - b.linear,
                angular: a.angular - b.angular,
            };
            (force, Some(j))
        } else {
            continue;
        };
        let mut step = start;
        while let Some(i) = step {
            f(i, j, data.motion_subspace[i].dot(&moved));
            step = model.joints[i].parent;
        }
    }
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
    check::index("joint index", k, model.nv)?;
    check::index("frame index", frame, model.frames.len())?;
    check::size("dJ columns", dj.ncols(), model.nv)?;
    dj.fill(0.0);
    for_each_jacobian_derivative(model, data, frame, k, |i, dv, dw| {
        let mut col = dj.column_mut(i);
        col.fixed_rows_mut::<3>(0).copy_from(&dv);
        col.fixed_rows_mut::<3>(3).copy_from(&dw);
    });
    Ok(())
}

/// `⟨∂J/∂q_k, T⟩` for the frame Jacobian of [`frame_jacobian_derivative`], without forming it.
/// Allocation-free.
pub fn frame_jacobian_derivative_dot(
    model: &Model,
    data: &Data,
    frame: usize,
    k: usize,
    t: &Matrix6xX<f64>,
) -> Result<f64, Error> {
    check::index("joint index", k, model.nv)?;
    check::index("frame index", frame, model.frames.len())?;
    check::size("T columns", t.ncols(), model.nv)?;
    let mut sum = 0.0;
    for_each_jacobian_derivative(model, data, frame, k, |i, dv, dw| {
        let col = t.column(i);
        sum += col.fixed_rows::<3>(0).dot(&dv) + col.fixed_rows::<3>(3).dot(&dw);
    });
    Ok(sum)
}

/// Calls `f(i, ∂v_i, ∂ω_i)` for every column i of the frame Jacobian that moves with q_k.
#[inline]
fn for_each_jacobian_derivative(
    model: &Model,
    data: &Data,
    frame: usize,
    k: usize,
    mut f: impl FnMut(usize, Vector3<f64>, Vector3<f64>),
) {
    let Some(fj) = model.frames[frame].parent else {
        return;
    };
    if !model.supports(k, fj) {
        return;
    }
    let p = frame_placement(model, data, frame).translation;
    let column = |s: &Motion| (s.linear_at(&p), s.angular);
    let (vk, wk) = column(&data.motion_subspace[k]);
    let mut step = Some(fj);
    while let Some(i) = step {
        let (vi, wi) = column(&data.motion_subspace[i]);
        if model.supports(k, i) {
            f(i, wk.cross(&vi), wk.cross(&wi));
        } else {
            f(i, wi.cross(&vk), Vector3::zeros());
        }
        step = model.joints[i].parent;
    }
}
