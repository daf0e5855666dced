use crate::spatial::Motion;
use crate::{check, Data, Error, Model};
use nalgebra::Vector3;

/// The Recursive Newton–Euler sweep in world coordinates with base acceleration `a0`
/// (`(−g, 0)` to include gravity); `a = None` means q̈ = 0. Writes `data.v`, `data.a`, `data.f`
/// and returns the torques through `out`.
fn sweep(model: &Model, data: &mut Data, v: &[f64], a: Option<&[f64]>, a0: Motion, out: Out) {
    for (i, joint) in model.joints.iter().enumerate() {
        let s = data.motion_subspace[i];
        let (vp, ap) = match joint.parent {
            Some(p) => (data.v[p], data.a[p]),
            None => (Motion::zero(), a0),
        };
        let sv = s * v[i];
        let vi = vp + sv;
        let ddq = a.map_or(0.0, |a| a[i]);
        let ai = ap + s * ddq + vi.cross_motion(&sv);
        let inertia = data.world_inertias[i];
        let h = inertia.mul_motion(&vi);
        data.f[i] = inertia.mul_motion(&ai) + vi.cross_force(&h);
        data.v[i] = vi;
        data.a[i] = ai;
    }
    for i in (0..model.nv).rev() {
        let tau = data.motion_subspace[i].dot(&data.f[i]);
        match out {
            Out::Tau => data.tau[i] = tau,
            Out::Nle => data.nle[i] = tau,
            Out::Coriolis => data.coriolis_torque[i] = tau,
        }
        if let Some(p) = model.joints[i].parent {
            let fi = data.f[i];
            data.f[p] += fi;
        }
    }
}

#[derive(Clone, Copy)]
enum Out {
    Tau,
    Nle,
    Coriolis,
}

fn prepare(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) -> Result<(), Error> {
    super::forward_kinematics(model, data, q)?;
    check::joint_vector("dq", v, model.nv)?;
    for i in 0..model.nv {
        data.world_inertias[i] = data.body_inertias[i].to_world(&data.omi[i]);
    }
    Ok(())
}

fn gravity_base(model: &Model) -> Motion {
    Motion {
        linear: -model.gravity,
        angular: Vector3::zeros(),
    }
}

/// Inverse dynamics by the Recursive Newton–Euler Algorithm:
/// `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)` into `data.tau`, payload included, friction excluded
/// (add [`crate::GazFriction`]). Pinocchio `rnea(model, data, q, v, a)`. Allocation-free.
pub fn rnea(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<(), Error> {
    prepare(model, data, q, v)?;
    check::joint_vector("ddq", a, model.nv)?;
    sweep(model, data, v, Some(a), gravity_base(model), Out::Tau);
    Ok(())
}

/// `C(q, q̇) q̇ + g(q)` = RNEA(q, q̇, 0) into `data.nle`. Pinocchio `nonLinearEffects`. Allocation-free.
pub fn nonlinear_effects(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    v: &[f64],
) -> Result<(), Error> {
    prepare(model, data, q, v)?;
    sweep(model, data, v, None, gravity_base(model), Out::Nle);
    Ok(())
}

/// `C(q, q̇) q̇` = RNEA(q, q̇, 0) without gravity into `data.coriolis_torque`. Allocation-free.
pub fn coriolis_torque(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) -> Result<(), Error> {
    prepare(model, data, q, v)?;
    sweep(model, data, v, None, Motion::zero(), Out::Coriolis);
    Ok(())
}

/// Generalized gravity `g(q)` = RNEA(q, 0, 0) into `data.gravity_torque`, computed from subtree
/// masses and first moments (no velocity sweep). Pinocchio `computeGeneralizedGravity`.
/// Allocation-free.
pub fn generalized_gravity(model: &Model, data: &mut Data, q: &[f64]) -> Result<(), Error> {
    super::crba::gravity(model, data, q)
}
