use crate::algorithm::{
    compute_mass_and_gravity, compute_mass_cholesky, frame_jacobian, mass_inverse_mul_mut,
};
use crate::{check, Data, Error, Model};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix6xX, Vector3};

/// Preallocated buffers of the contact model for one model. Allocation-free after [`ContactWorkspace::new`].
#[derive(Clone, Debug)]
pub struct ContactWorkspace {
    /// Frame Jacobian at the contact frame, 6 × nv (world-aligned, linear rows first).
    pub jacobian: Matrix6xX<f64>,
    /// `M⁻¹ J_vᵀ`, nv × 3, with `J_v` the linear rows of `jacobian`.
    pub minv_jvt: DMatrix<f64>,
    column: DVector<f64>,
}

impl ContactWorkspace {
    /// Buffers for `model`.
    pub fn new(model: &Model) -> Self {
        Self {
            jacobian: Matrix6xX::zeros(model.nv),
            minv_jvt: DMatrix::zeros(model.nv, 3),
            column: DVector::zeros(model.nv),
        }
    }
}

/// The configuration-dependent terms of the contact model at a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactTerms {
    /// `Ω(q) = J_v M⁻¹ J_vᵀ` (eq. 11) with `J_v` the 3 × nv linear Jacobian of the contact point
    /// (payload included in M): the inverse of the point's operational-space inertia [1/kg].
    pub omega: Matrix3<f64>,
    /// Velocity of the contact point `v = J_v q̇` in world axes [m/s].
    pub velocity: Vector3<f64>,
}

/// Fills `data` (kinematics, M, its Cholesky) and `ws` at state (q, q̇) and returns Ω (eq. 11) and
/// the contact-point velocity. Allocation-free.
pub fn compute_contact_terms(
    model: &Model,
    data: &mut Data,
    ws: &mut ContactWorkspace,
    q: &[f64],
    dq: &[f64],
    frame: usize,
) -> Result<ContactTerms, Error> {
    check::joint_vector("dq", dq, model.nv)?;
    compute_mass_and_gravity(model, data, q)?;
    compute_mass_cholesky(data)?;
    frame_jacobian(model, data, frame, &mut ws.jacobian)?;
    for r in 0..3 {
        for c in 0..model.nv {
            ws.column[c] = ws.jacobian[(r, c)];
        }
        mass_inverse_mul_mut(data, &mut ws.column)?;
        ws.minv_jvt.set_column(r, &ws.column);
    }
    let mut omega = Matrix3::zeros();
    let mut velocity = Vector3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            omega[(r, c)] = (0..model.nv)
                .map(|k| ws.jacobian[(r, k)] * ws.minv_jvt[(k, c)])
                .sum();
        }
        velocity[r] = (0..model.nv).map(|k| ws.jacobian[(r, k)] * dq[k]).sum();
    }
    // Ω is symmetric in exact arithmetic; make it so in floating point too.
    let omega = (omega + omega.transpose()) * 0.5;
    Ok(ContactTerms { omega, velocity })
}

/// The impulse of a frictionless impact along a surface normal (eq. 10).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Impulse {
    /// `‖F̂‖ = −(1 + e) vᵀn̂ / (n̂ᵀ Ω n̂)` [N·s]; 0 when the point does not approach the surface.
    pub magnitude: f64,
    /// Normal velocity `vᵀn̂` before the impact [m/s] (negative when approaching).
    pub normal_velocity: f64,
    /// Whether the point approaches the surface (`vᵀn̂ < 0`), i.e. whether there is an impact.
    pub approaching: bool,
    /// The unit normal used.
    pub normal: Vector3<f64>,
}

/// Unit normal from a user-given direction, or an error saying what is wrong with it.
fn unit_normal(normal: &Vector3<f64>) -> Result<Vector3<f64>, Error> {
    let n = normal.norm();
    if !(n.is_finite() && n > 1e-12) {
        return Err(Error::OutOfRange {
            what: "normal",
            value: n,
            expected: "a finite, non-zero direction",
        });
    }
    Ok(normal / n)
}

fn check_restitution(e: f64) -> Result<(), Error> {
    if (0.0..=1.0).contains(&e) {
        Ok(())
    } else {
        Err(Error::OutOfRange {
            what: "restitution",
            value: e,
            expected: "0 ≤ e ≤ 1",
        })
    }
}

/// Eq. 10: impulse magnitude for contact-point velocity `v`, Ω, restitution `e` and the surface
/// normal `normal` (any length; it is normalised). Convention: `normal` is the surface's outward
/// normal, pointing from the environment towards the robot, so an approaching point has `vᵀn̂ < 0`
/// and the impulse on the robot is `F̂ = ‖F̂‖ n̂` (eq. 7), pushing it back out. Pinocchio's
/// `impulseDynamics(model, data, q, v, n̂ᵀJ_v, e)` computes the same impulse.
pub fn impulse(
    terms: &ContactTerms,
    normal: &Vector3<f64>,
    restitution: f64,
) -> Result<Impulse, Error> {
    check_restitution(restitution)?;
    let n = unit_normal(normal)?;
    let vn = terms.velocity.dot(&n);
    let nωn = n.dot(&(terms.omega * n));
    let approaching = vn < 0.0;
    let magnitude = if approaching {
        -(1.0 + restitution) * vn / nωn
    } else {
        0.0
    };
    Ok(Impulse {
        magnitude,
        normal_velocity: vn,
        approaching,
        normal: n,
    })
}

/// Eq. 10 inverted: the approach speed `−vᵀn̂ ≥ 0` along the normal that yields impulse
/// `impulse` [N·s] with restitution `e`: `(n̂ᵀ Ω n̂) ‖F̂‖ / (1 + e)`.
pub fn approach_speed_for_impulse(
    terms: &ContactTerms,
    normal: &Vector3<f64>,
    restitution: f64,
    impulse: f64,
) -> Result<f64, Error> {
    check_restitution(restitution)?;
    if !(impulse.is_finite() && impulse >= 0.0) {
        return Err(Error::OutOfRange {
            what: "desired impulse",
            value: impulse,
            expected: "finite and ≥ 0 N·s",
        });
    }
    let n = unit_normal(normal)?;
    Ok(n.dot(&(terms.omega * n)) * impulse / (1.0 + restitution))
}

/// Eq. 8: the joint-velocity jump `Δq̇ = M⁻¹ J_vᵀ F̂` of an impulse `F̂ = ‖F̂‖ n̂`, from the
/// buffers of the last [`compute_contact_terms`]. Allocation-free.
pub fn velocity_jump_into(
    ws: &ContactWorkspace,
    impulse: &Impulse,
    dq_jump: &mut [f64],
) -> Result<(), Error> {
    check::size("dq_jump", dq_jump.len(), ws.minv_jvt.nrows())?;
    let f = impulse.normal * impulse.magnitude;
    for (k, out) in dq_jump.iter_mut().enumerate() {
        *out = ws.minv_jvt[(k, 0)] * f.x + ws.minv_jvt[(k, 1)] * f.y + ws.minv_jvt[(k, 2)] * f.z;
    }
    Ok(())
}
