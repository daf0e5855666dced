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

/// The impulse of an impact along a surface normal: eq. 10 (frictionless), or with Coulomb friction
/// ([`impulse_with_friction`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Impulse {
    /// Normal component `‖F̂‖ = −(1 + e) vᵀn̂ · m_n` [N·s], with `m_n` the normal effective mass
    /// ([`NormalMass`]; `1/(n̂ᵀ Ω n̂)` without friction, eq. 10); 0 when the point does not approach
    /// the surface.
    pub magnitude: f64,
    /// Normal velocity `vᵀn̂` before the impact [m/s] (negative when approaching).
    pub normal_velocity: f64,
    /// Whether the point approaches the surface (`vᵀn̂ < 0`), i.e. whether there is an impact.
    pub approaching: bool,
    /// The unit normal used.
    pub normal: Vector3<f64>,
    /// The impulse per unit normal impulse, `n̂ + f` with `f ⟂ n̂` the friction part: the impulse
    /// on the robot is `‖F̂‖ (n̂ + f)`. Equal to `normal` without friction.
    pub direction: Vector3<f64>,
}

/// The normal effective mass of an impact with Coulomb friction μ, for a contact point that
/// approaches along n̂ (the planner's approach; a tangential velocity before the impact is not
/// modelled).
///
/// The impulse on the robot is `F̂ = p (n̂ + f)`, p its normal part and f ⟂ n̂ the friction part
/// per unit p; it changes the contact point's velocity by `Δv = Ω F̂` (eq. 8 through eq. 11), and
/// the normal part of Δv is `(1 + e)|vᵀn̂|` (eq. 6), so `p = (1 + e)|vᵀn̂| · m_n` with
/// `m_n = 1/(n̂ᵀ Ω (n̂ + f))`:
/// - **frictionless** (μ = 0, the paper's eq. 10): f = 0, `m_n = 1/(n̂ᵀΩn̂)`;
/// - **sticking**: the impulse also stops the tangential motion it would cause, `Δv ∥ n̂`, so
///   `F̂ ∝ Ω⁻¹n̂`: `f = f_s = (Ω⁻¹n̂)_t / (n̂ᵀΩ⁻¹n̂)` and `m_n = n̂ᵀΩ⁻¹n̂` (≥ `1/(n̂ᵀΩn̂)` by
///   Cauchy–Schwarz). Coulomb's law allows it when `‖f_s‖ ≤ μ`;
/// - **sliding** (`‖f_s‖ > μ`): the friction impulse is on the cone's boundary, taken in the
///   sticking direction, `f = μ f_s/‖f_s‖` (exact in the plane of n̂ and f_s; in 3-D the slip
///   direction can turn during the impact, which this does not follow). `n̂ᵀΩ(n̂ + f)` is linear in
///   μ, positive at μ = 0 and at μ = ‖f_s‖, so m_n is finite and lies between the two others.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalMass {
    /// `m_n` \[kg\].
    pub mass: f64,
    /// The friction impulse per unit normal impulse, f (⟂ n̂) [-].
    pub friction_ratio: Vector3<f64>,
    /// Whether the impact sticks (`‖f_s‖ ≤ μ`); false for μ = 0 unless f_s = 0.
    pub sticking: bool,
}

/// [`NormalMass`] at Ω for the unit normal `n` and friction coefficient `friction` (μ ≥ 0).
fn normal_mass_unit(omega: &Matrix3<f64>, n: &Vector3<f64>, friction: f64) -> Option<NormalMass> {
    let nwn = n.dot(&(omega * n));
    if friction == 0.0 {
        return Some(NormalMass {
            mass: 1.0 / nwn,
            friction_ratio: Vector3::zeros(),
            sticking: false,
        });
    }
    let lambda_n = omega.cholesky()?.solve(n); // Ω⁻¹n̂
    let m_stick = n.dot(&lambda_n);
    let f_stick = lambda_n / m_stick - n; // (Ω⁻¹n̂)/(n̂ᵀΩ⁻¹n̂) − n̂: its tangential part
    let slip = f_stick.norm();
    if slip <= friction {
        return Some(NormalMass {
            mass: m_stick,
            friction_ratio: f_stick,
            sticking: true,
        });
    }
    let f = f_stick * (friction / slip);
    Some(NormalMass {
        mass: 1.0 / n.dot(&(omega * (n + f))),
        friction_ratio: f,
        sticking: false,
    })
}

/// The normal effective mass of an impact along `normal` (any length; it is normalised) with
/// Coulomb friction `friction` (μ ≥ 0): see [`NormalMass`]. μ = 0 gives eq. 10's `1/(n̂ᵀΩn̂)`.
pub fn normal_effective_mass(
    terms: &ContactTerms,
    normal: &Vector3<f64>,
    friction: f64,
) -> Result<NormalMass, Error> {
    check_friction(friction)?;
    let n = unit_normal(normal)?;
    normal_mass_unit(&terms.omega, &n, friction).ok_or(Error::OutOfRange {
        what: "Ω at the contact point",
        value: terms.omega.determinant(),
        expected: "positive definite (a contact point the arm can move in every direction)",
    })
}

fn check_friction(mu: f64) -> Result<(), Error> {
    check::non_negative("friction coefficient", mu)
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
    check::within("restitution", e, (0.0..=1.0).contains(&e), "0 ≤ e ≤ 1")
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
    impulse_with_friction(terms, normal, restitution, 0.0)
}

/// Eq. 10 with Coulomb friction μ = `friction`: the normal impulse `−(1 + e) vᵀn̂ · m_n` and its
/// direction `n̂ + f` ([`NormalMass`]). μ = 0 is [`impulse`].
pub fn impulse_with_friction(
    terms: &ContactTerms,
    normal: &Vector3<f64>,
    restitution: f64,
    friction: f64,
) -> Result<Impulse, Error> {
    check_restitution(restitution)?;
    let nm = normal_effective_mass(terms, normal, friction)?;
    let n = unit_normal(normal)?;
    let vn = terms.velocity.dot(&n);
    let approaching = vn < 0.0;
    let magnitude = if approaching {
        -(1.0 + restitution) * vn * nm.mass
    } else {
        0.0
    };
    Ok(Impulse {
        magnitude,
        normal_velocity: vn,
        approaching,
        normal: n,
        direction: n + nm.friction_ratio,
    })
}

/// Eq. 10 inverted: the approach speed `−vᵀn̂ ≥ 0` along the normal that yields the normal
/// impulse `impulse` [N·s] with restitution `e` and friction μ = `friction`:
/// `‖F̂‖ / ((1 + e) m_n)` ([`NormalMass`]; `(n̂ᵀ Ω n̂) ‖F̂‖ / (1 + e)` for μ = 0).
pub fn approach_speed_for_impulse(
    terms: &ContactTerms,
    normal: &Vector3<f64>,
    restitution: f64,
    friction: f64,
    impulse: f64,
) -> Result<f64, Error> {
    check_restitution(restitution)?;
    check::within(
        "desired impulse",
        impulse,
        impulse.is_finite() && impulse >= 0.0,
        "finite and ≥ 0 N·s",
    )?;
    let nm = normal_effective_mass(terms, normal, friction)?;
    Ok(impulse / ((1.0 + restitution) * nm.mass))
}

/// Eq. 8: the joint-velocity jump `Δq̇ = M⁻¹ J_vᵀ F̂` of an impulse `F̂ = ‖F̂‖ (n̂ + f)`, from the
/// buffers of the last [`compute_contact_terms`]. Allocation-free.
pub fn velocity_jump_into(
    ws: &ContactWorkspace,
    impulse: &Impulse,
    dq_jump: &mut [f64],
) -> Result<(), Error> {
    check::size("dq_jump", dq_jump.len(), ws.minv_jvt.nrows())?;
    let f = impulse.direction * impulse.magnitude;
    for (k, out) in dq_jump.iter_mut().enumerate() {
        *out = ws.minv_jvt[(k, 0)] * f.x + ws.minv_jvt[(k, 1)] * f.y + ws.minv_jvt[(k, 2)] * f.z;
    }
    Ok(())
}
