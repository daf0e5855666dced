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

/// `out[k] = ⟨∂M/∂q_k, P⟩` for every k at once: the gradient of `⟨M(q), P⟩` with P held fixed,
/// what [`mass_matrix_derivative_dot`] gives one k at a time. Allocation-free.
///
/// The same three cases as [`mass_matrix_derivative`], with the sums over the row index i done
/// once per column j instead of once per (k, j): with `P̃_ij = P_ij + P_ji` (i ≠ j), `P̃_jj = P_jj`,
/// `V_j = Σ_{i ⪯ j} P̃_ij S_i` and `U_jk = Σ_{i ≺ k} P̃_ij S_i`, the identity
/// `S_iᵀ (S_k ×* f) = fᵀ (S_i ×ₘ S_k)` turns the entries into
/// `out_k += (I^c_j S_j)ᵀ (U_jk ×ₘ S_k)` for k ⪯ j and
/// `out_k += (I^c_k S_j)ᵀ (V_j ×ₘ S_k) − (I^c_k V_j)ᵀ (S_k ×ₘ S_j)` for k in j's subtree below j:
/// O(n²) spatial products instead of O(n³).
pub fn mass_matrix_derivative_dot_into(
    model: &Model,
    data: &Data,
    p: &DMatrix<f64>,
    out: &mut [f64],
) -> Result<(), Error> {
    let n = model.nv;
    check::size("P rows", p.nrows(), n)?;
    check::size("P columns", p.ncols(), n)?;
    check::size("output", out.len(), n)?;
    out.fill(0.0);
    let s = &data.motion_subspace;
    let weight = |i: usize, j: usize| {
        if i == j {
            p[(i, i)]
        } else {
            p[(i, j)] + p[(j, i)]
        }
    };
    for j in 0..n {
        let sj = s[j];
        let fj = data.composite_inertias[j].mul_motion(&sj);
        let mut v = Motion::zero();
        let mut step = Some(j);
        while let Some(i) = step {
            v = v + s[i] * weight(i, j);
            step = model.joints[i].parent;
        }
        // k ⪯ j: U_jk is V_j less the rows from j up to k.
        let mut below = Motion::zero();
        let mut step = Some(j);
        while let Some(k) = step {
            below = below + s[k] * weight(k, j);
            let u = v - below;
            out[k] += u.cross_motion(&s[k]).dot(&fj);
            step = model.joints[k].parent;
        }
        // k strictly in j's subtree.
        for k in j + 1..model.subtree_end[j] {
            let ick = &data.composite_inertias[k];
            let sk = s[k];
            out[k] += v.cross_motion(&sk).dot(&ick.mul_motion(&sj))
                - sk.cross_motion(&sj).dot(&ick.mul_motion(&v));
        }
    }
    Ok(())
}

/// `out[k] = ⟨∂J/∂q_k, T⟩` for every k at once, for the frame Jacobian of
/// [`frame_jacobian_derivative`]: what [`frame_jacobian_derivative_dot`] gives one k at a time.
/// Allocation-free.
///
/// With `a · (b × c) = b · (c × a)`, the two cases of [`frame_jacobian_derivative`] contract to
/// `out_k = ω_kᵀ Σ_{k ⪯ i} (v_i × t_v,i + ω_i × t_ω,i) + v_kᵀ Σ_{i ≺ k} (t_v,i × ω_i)` over the
/// frame's chain: two running sums, O(n).
pub fn frame_jacobian_derivative_dot_into(
    model: &Model,
    data: &Data,
    frame: usize,
    t: &Matrix6xX<f64>,
    out: &mut [f64],
) -> Result<(), Error> {
    check::index("frame index", frame, model.frames.len())?;
    check::size("T columns", t.ncols(), model.nv)?;
    check::size("output", out.len(), model.nv)?;
    out.fill(0.0);
    let Some(fj) = model.frames[frame].parent else {
        return Ok(());
    };
    let p = frame_placement(model, data, frame).translation;
    let column = |i: usize| {
        let s = &data.motion_subspace[i];
        let col = t.column(i);
        let tv: Vector3<f64> = col.fixed_rows::<3>(0).into_owned();
        let tw: Vector3<f64> = col.fixed_rows::<3>(3).into_owned();
        (s.linear_at(&p), s.angular, tv, tw)
    };
    let mut above = Vector3::zeros();
    let mut step = Some(fj);
    while let Some(i) = step {
        let (_, wi, tv, _) = column(i);
        above += tv.cross(&wi);
        step = model.joints[i].parent;
    }
    let mut turned = Vector3::zeros();
    let mut step = Some(fj);
    while let Some(k) = step {
        let (vk, wk, tv, tw) = column(k);
        turned += vk.cross(&tv) + wk.cross(&tw);
        above -= tv.cross(&wk);
        out[k] = wk.dot(&turned) + vk.dot(&above);
        step = model.joints[k].parent;
    }
    Ok(())
}

/// `out[k] = ∂T/∂q_k = ½ q̇ᵀ (∂M/∂q_k) q̇ = (C(q, q̇)ᵀ q̇)_k`, the kinetic energy's configuration
/// gradient (what a momentum observer needs), in O(n): [`mass_matrix_derivative_dot_into`] with
/// `P = ½ q̇ q̇ᵀ` without the O(n²) pairs. From the last forward kinematics and the world inertias
/// of the last [`super::crba`] / [`super::compute_mass_and_gravity`]; `v` and `h` are scratch
/// (dim nv each). Allocation-free.
///
/// Moving q_k moves the subtree of k rigidly with twist `S_k`: a body b in it has
/// `∂v_b = S_k ×ₘ (v_b − v_λ(k))` and `∂I_b = S_k ×* I_b − I_b (S_k ×ₘ ·)`, so
/// `∂(½ v_bᵀ I_b v_b) = (I_b v_b)ᵀ (v_λ(k) ×ₘ S_k)` and `∂T/∂q_k = (v_λ(k) ×ₘ S_k)ᵀ Σ_{b ⪰ k} I_b v_b`.
pub fn kinetic_energy_gradient_into(
    model: &Model,
    data: &Data,
    dq: &[f64],
    v: &mut [Motion],
    h: &mut [crate::spatial::Force],
    out: &mut [f64],
) -> Result<(), Error> {
    let n = model.nv;
    check::joint_vector("dq", dq, n)?;
    check::size("velocity scratch", v.len(), n)?;
    check::size("momentum scratch", h.len(), n)?;
    check::size("output", out.len(), n)?;
    for (i, joint) in model.joints.iter().enumerate() {
        let parent = joint.parent.map_or(Motion::zero(), |p| v[p]);
        v[i] = parent + data.motion_subspace[i] * dq[i];
        h[i] = data.world_inertias[i].mul_motion(&v[i]);
    }
    // Children have larger indices than their parents: one backward sweep sums each subtree.
    for i in (0..n).rev() {
        if let Some(p) = model.joints[i].parent {
            let hi = h[i];
            h[p] += hi;
        }
    }
    for (k, joint) in model.joints.iter().enumerate() {
        out[k] = match joint.parent {
            Some(p) => v[p].cross_motion(&data.motion_subspace[k]).dot(&h[k]),
            None => 0.0,
        };
    }
    Ok(())
}
