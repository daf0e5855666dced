//! The ONE variable table of the FMU (DESIGN.md, "One variable table"; STYLE.md item 12).
//!
//! [`VARIABLES`] lists every variable once: name, value reference, causality, variability,
//! initial, type and start, unit and description. [`crate::description`] derives the FMI 2.0 and
//! FMI 3.0 `modelDescription.xml` from it, and the model's get/set dispatch (`model.rs`) matches
//! exhaustively on [`Vr`], so a variable cannot exist in one and not the other (the tests check
//! both directions).
//!
//! Value references are the row indices of [`VARIABLES`]: `VARIABLES[vr].vr as u32 == vr`.

use preimpact::tasks::{PANDA_MAX_ACCELERATION, PANDA_MAX_JERK};
use std::fmt::Write as _;

/// Value references. `#[repr(u32)]`: the discriminant is the FMI value reference.
#[allow(missing_docs)] // each variant is documented by its row in VARIABLES
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Vr {
    Time = 0,
    // Inputs.
    Q1,
    Q2,
    Q3,
    Q4,
    Q5,
    Q6,
    Q7,
    Dq1,
    Dq2,
    Dq3,
    Dq4,
    Dq5,
    Dq6,
    Dq7,
    ImpactPosition1,
    ImpactPosition2,
    ImpactPosition3,
    ImpactNormal1,
    ImpactNormal2,
    ImpactNormal3,
    ImpactForce,
    ImpactRequest,
    ImpactRepetitions,
    Preconfigure,
    // Outputs.
    Tau1,
    Tau2,
    Tau3,
    Tau4,
    Tau5,
    Tau6,
    Tau7,
    QStar1,
    QStar2,
    QStar3,
    QStar4,
    QStar5,
    QStar6,
    QStar7,
    DqStar1,
    DqStar2,
    DqStar3,
    DqStar4,
    DqStar5,
    DqStar6,
    DqStar7,
    ToolPosition1,
    ToolPosition2,
    ToolPosition3,
    ToolVelocity1,
    ToolVelocity2,
    ToolVelocity3,
    W,
    PredictedImpulse,
    Phase,
    HqpStatus1,
    HqpStatus2,
    ImpactContacts,
    ImpactMisses,
    ComputeTime,
    ReferencePosition1,
    ReferencePosition2,
    ReferencePosition3,
    ReferenceVelocity1,
    ReferenceVelocity2,
    ReferenceVelocity3,
    EffectiveMass,
    TauExt1,
    TauExt2,
    TauExt3,
    TauExt4,
    TauExt5,
    TauExt6,
    TauExt7,
    ContactForce1,
    ContactForce2,
    ContactForce3,
    // Parameters.
    ControlPeriod,
    Gains,
    Stiffness1,
    Stiffness2,
    Stiffness3,
    Stiffness4,
    Stiffness5,
    Stiffness6,
    Stiffness7,
    Damping1,
    Damping2,
    Damping3,
    Damping4,
    Damping5,
    Damping6,
    Damping7,
    DampingDiscretization,
    Alpha,
    Beta,
    RampTime,
    Measure,
    Restitution,
    EffectiveDuration,
    MassExponent,
    SpeedExponent,
    ReferenceMass,
    ReferenceSpeed,
    Friction,
    ObserverGain,
    ContactThreshold,
    ContactDetection,
    ContactOffset1,
    ContactOffset2,
    ContactOffset3,
    PreImpactHeight,
    PayloadMass,
    PayloadCom1,
    PayloadCom2,
    PayloadCom3,
    Urdf,
    ToolFrame,
    Formulation,
    TimeConstant,
    VelocityBudget,
    Acceleration1,
    Acceleration2,
    Acceleration3,
    Acceleration4,
    Acceleration5,
    Acceleration6,
    Acceleration7,
    Jerk1,
    Jerk2,
    Jerk3,
    Jerk4,
    Jerk5,
    Jerk6,
    Jerk7,
}

/// Number of value references (`0..COUNT` are all valid).
pub const COUNT: u32 = Vr::Jerk7 as u32 + 1;

impl Vr {
    /// The value reference as FMI passes it, or `None` if no variable has it.
    pub fn from_u32(vr: u32) -> Option<Vr> {
        VARIABLES
            .get(vr as usize)
            .map(|v| v.vr)
            .filter(|v| *v as u32 == vr)
    }

    /// Index of `self` in the array variable starting at `first` (`Q3.offset(Q1) == 2`).
    pub fn offset(self, first: Vr) -> usize {
        (self as u32 - first as u32) as usize
    }

    /// Its row in [`VARIABLES`].
    pub fn variable(self) -> &'static Variable {
        &VARIABLES[self as usize]
    }
}

/// FMI causality.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Causality {
    /// Set before initialization, fixed afterwards.
    Parameter,
    /// Set by the importer between steps.
    Input,
    /// Computed by the FMU.
    Output,
    /// Time.
    Independent,
}

/// FMI variability.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variability {
    /// Fixed after initialization.
    Fixed,
    /// Changes only at communication points (Integer/Boolean).
    Discrete,
    /// May change continuously.
    Continuous,
}

/// FMI `initial`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Initial {
    /// The start value is used.
    Exact,
    /// Computed by the FMU during initialization.
    Calculated,
}

/// The FMI type and start value of a variable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    /// `Real`, with its start value (if any).
    Real(Option<f64>),
    /// `Integer`.
    Integer(Option<i32>),
    /// `Boolean`.
    Boolean(Option<bool>),
    /// `String`.
    String(Option<&'static str>),
}

impl Kind {
    /// The FMI 2 element name (`Real`, `Integer`, `Boolean`, `String`); FMI 3 renames the first
    /// two `Float64` and `Int32` (`crate::description`).
    pub fn type_name(&self) -> &'static str {
        match self {
            Kind::Real(_) => "Real",
            Kind::Integer(_) => "Integer",
            Kind::Boolean(_) => "Boolean",
            Kind::String(_) => "String",
        }
    }
}

/// One row of the variable table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Variable {
    /// FMI name (structured naming convention).
    pub name: &'static str,
    /// Value reference.
    pub vr: Vr,
    /// Causality.
    pub causality: Causality,
    /// Variability.
    pub variability: Variability,
    /// `initial`, where FMI 2 allows one.
    pub initial: Option<Initial>,
    /// Type and start value.
    pub kind: Kind,
    /// Unit (declared in `UnitDefinitions`).
    pub unit: Option<&'static str>,
    /// Description.
    pub description: &'static str,
}

/// The Panda's "ready" pose, the start value of `q` (inside every joint's limits).
pub const READY_POSE: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

const fn input(
    name: &'static str,
    vr: Vr,
    start: f64,
    unit: Option<&'static str>,
    description: &'static str,
) -> Variable {
    Variable {
        name,
        vr,
        causality: Causality::Input,
        variability: Variability::Continuous,
        initial: None,
        kind: Kind::Real(Some(start)),
        unit,
        description,
    }
}

const fn discrete_input(
    name: &'static str,
    vr: Vr,
    kind: Kind,
    description: &'static str,
) -> Variable {
    Variable {
        name,
        vr,
        causality: Causality::Input,
        variability: Variability::Discrete,
        initial: None,
        kind,
        unit: None,
        description,
    }
}

const fn output(
    name: &'static str,
    vr: Vr,
    unit: Option<&'static str>,
    description: &'static str,
) -> Variable {
    Variable {
        name,
        vr,
        causality: Causality::Output,
        variability: Variability::Continuous,
        initial: Some(Initial::Calculated),
        kind: Kind::Real(None),
        unit,
        description,
    }
}

const fn integer_output(name: &'static str, vr: Vr, description: &'static str) -> Variable {
    Variable {
        name,
        vr,
        causality: Causality::Output,
        variability: Variability::Discrete,
        initial: Some(Initial::Calculated),
        kind: Kind::Integer(None),
        unit: None,
        description,
    }
}

const fn parameter(
    name: &'static str,
    vr: Vr,
    kind: Kind,
    unit: Option<&'static str>,
    description: &'static str,
) -> Variable {
    Variable {
        name,
        vr,
        causality: Causality::Parameter,
        variability: Variability::Fixed,
        initial: Some(Initial::Exact),
        kind,
        unit,
        description,
    }
}

const RAD: Option<&str> = Some("rad");
const RAD_S: Option<&str> = Some("rad/s");
const RAD_S2: Option<&str> = Some("rad/s2");
const RAD_S3: Option<&str> = Some("rad/s3");
const M: Option<&str> = Some("m");
const NM: Option<&str> = Some("N.m");
const N: Option<&str> = Some("N");
const S: Option<&str> = Some("s");
const M_S: Option<&str> = Some("m/s");
const NM_RAD: Option<&str> = Some("N.m/rad");
const NMS_RAD: Option<&str> = Some("N.m.s/rad");

/// The start values of the custom gains: the `precise` preset's K_p (a test checks they agree).
pub const PRECISE_STIFFNESS: [f64; 7] = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0];
/// The start values of the custom gains: the `precise` preset's K_d.
pub const PRECISE_DAMPING: [f64; 7] = [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0];

const fn tau_ext(name: &'static str, vr: Vr) -> Variable {
    output(
        name,
        vr,
        NM,
        "External joint torque estimated by the momentum observer (De Luca), like Franka's tau_ext_hat_filtered",
    )
}

const fn stiffness(name: &'static str, vr: Vr, start: f64) -> Variable {
    parameter(
        name,
        vr,
        Kind::Real(Some(start)),
        NM_RAD,
        "Joint stiffness K_p of eq. 5 when gains = 2",
    )
}

const fn acceleration(name: &'static str, vr: Vr, start: f64) -> Variable {
    parameter(
        name,
        vr,
        Kind::Real(Some(start)),
        RAD_S2,
        "Limit of |d(dq_star)/dt| of this joint, a hard bound of the HQP (default libfranka's Panda limit; inf for none)",
    )
}

const fn jerk(name: &'static str, vr: Vr, start: f64) -> Variable {
    parameter(
        name,
        vr,
        Kind::Real(Some(start)),
        RAD_S3,
        "Limit of the jerk of dq_star for this joint, a hard bound of the HQP that yields to the acceleration and position bounds (default libfranka's Panda limit; inf for none)",
    )
}

const fn damping(name: &'static str, vr: Vr, start: f64) -> Variable {
    parameter(
        name,
        vr,
        Kind::Real(Some(start)),
        NMS_RAD,
        "Joint damping K_d of eq. 5 when gains = 2",
    )
}

/// Every variable, indexed by value reference. Parameter start values are the core
/// [`preimpact::control::Scenario`] defaults (a test checks this).
pub const VARIABLES: &[Variable] = &[
    Variable {
        name: "time",
        vr: Vr::Time,
        causality: Causality::Independent,
        variability: Variability::Continuous,
        initial: None,
        kind: Kind::Real(None),
        unit: S,
        description: "Simulation time",
    },
    input(
        "q[1]",
        Vr::Q1,
        READY_POSE[0],
        RAD,
        "Measured joint position 1",
    ),
    input(
        "q[2]",
        Vr::Q2,
        READY_POSE[1],
        RAD,
        "Measured joint position 2",
    ),
    input(
        "q[3]",
        Vr::Q3,
        READY_POSE[2],
        RAD,
        "Measured joint position 3",
    ),
    input(
        "q[4]",
        Vr::Q4,
        READY_POSE[3],
        RAD,
        "Measured joint position 4",
    ),
    input(
        "q[5]",
        Vr::Q5,
        READY_POSE[4],
        RAD,
        "Measured joint position 5",
    ),
    input(
        "q[6]",
        Vr::Q6,
        READY_POSE[5],
        RAD,
        "Measured joint position 6",
    ),
    input(
        "q[7]",
        Vr::Q7,
        READY_POSE[6],
        RAD,
        "Measured joint position 7",
    ),
    input("dq[1]", Vr::Dq1, 0.0, RAD_S, "Measured joint velocity 1"),
    input("dq[2]", Vr::Dq2, 0.0, RAD_S, "Measured joint velocity 2"),
    input("dq[3]", Vr::Dq3, 0.0, RAD_S, "Measured joint velocity 3"),
    input("dq[4]", Vr::Dq4, 0.0, RAD_S, "Measured joint velocity 4"),
    input("dq[5]", Vr::Dq5, 0.0, RAD_S, "Measured joint velocity 5"),
    input("dq[6]", Vr::Dq6, 0.0, RAD_S, "Measured joint velocity 6"),
    input("dq[7]", Vr::Dq7, 0.0, RAD_S, "Measured joint velocity 7"),
    input(
        "impact.position[1]",
        Vr::ImpactPosition1,
        0.5,
        M,
        "Impact point x, world frame",
    ),
    input(
        "impact.position[2]",
        Vr::ImpactPosition2,
        0.0,
        M,
        "Impact point y, world frame",
    ),
    input(
        "impact.position[3]",
        Vr::ImpactPosition3,
        0.0,
        M,
        "Impact point z, world frame",
    ),
    input(
        "impact.normal[1]",
        Vr::ImpactNormal1,
        0.0,
        None,
        "Outward surface normal x (normalised internally)",
    ),
    input(
        "impact.normal[2]",
        Vr::ImpactNormal2,
        0.0,
        None,
        "Outward surface normal y",
    ),
    input(
        "impact.normal[3]",
        Vr::ImpactNormal3,
        1.0,
        None,
        "Outward surface normal z",
    ),
    input(
        "impact.force",
        Vr::ImpactForce,
        20.0,
        Some("N"),
        "Desired peak impact force (>= 0)",
    ),
    discrete_input(
        "impact.request",
        Vr::ImpactRequest,
        Kind::Integer(Some(0)),
        "Request counter (>= 0): each change requests one impact sequence",
    ),
    discrete_input(
        "impact.repetitions",
        Vr::ImpactRepetitions,
        Kind::Integer(Some(1)),
        "Impacts per request (>= 1)",
    ),
    discrete_input(
        "preconfigure",
        Vr::Preconfigure,
        Kind::Boolean(Some(false)),
        "Pre-impact reconfiguration on/off",
    ),
    output("tau[1]", Vr::Tau1, NM, "Joint torque command 1"),
    output("tau[2]", Vr::Tau2, NM, "Joint torque command 2"),
    output("tau[3]", Vr::Tau3, NM, "Joint torque command 3"),
    output("tau[4]", Vr::Tau4, NM, "Joint torque command 4"),
    output("tau[5]", Vr::Tau5, NM, "Joint torque command 5"),
    output("tau[6]", Vr::Tau6, NM, "Joint torque command 6"),
    output("tau[7]", Vr::Tau7, NM, "Joint torque command 7"),
    output("q_star[1]", Vr::QStar1, RAD, "Reference joint position 1"),
    output("q_star[2]", Vr::QStar2, RAD, "Reference joint position 2"),
    output("q_star[3]", Vr::QStar3, RAD, "Reference joint position 3"),
    output("q_star[4]", Vr::QStar4, RAD, "Reference joint position 4"),
    output("q_star[5]", Vr::QStar5, RAD, "Reference joint position 5"),
    output("q_star[6]", Vr::QStar6, RAD, "Reference joint position 6"),
    output("q_star[7]", Vr::QStar7, RAD, "Reference joint position 7"),
    output("dq_star[1]", Vr::DqStar1, RAD_S, "HQP joint velocity 1"),
    output("dq_star[2]", Vr::DqStar2, RAD_S, "HQP joint velocity 2"),
    output("dq_star[3]", Vr::DqStar3, RAD_S, "HQP joint velocity 3"),
    output("dq_star[4]", Vr::DqStar4, RAD_S, "HQP joint velocity 4"),
    output("dq_star[5]", Vr::DqStar5, RAD_S, "HQP joint velocity 5"),
    output("dq_star[6]", Vr::DqStar6, RAD_S, "HQP joint velocity 6"),
    output("dq_star[7]", Vr::DqStar7, RAD_S, "HQP joint velocity 7"),
    output(
        "tool.position[1]",
        Vr::ToolPosition1,
        M,
        "Measured tool position x, world frame",
    ),
    output(
        "tool.position[2]",
        Vr::ToolPosition2,
        M,
        "Measured tool position y, world frame",
    ),
    output(
        "tool.position[3]",
        Vr::ToolPosition3,
        M,
        "Measured tool position z, world frame",
    ),
    output(
        "tool.velocity[1]",
        Vr::ToolVelocity1,
        M_S,
        "Measured tool linear velocity x, world frame",
    ),
    output(
        "tool.velocity[2]",
        Vr::ToolVelocity2,
        M_S,
        "Measured tool linear velocity y, world frame",
    ),
    output(
        "tool.velocity[3]",
        Vr::ToolVelocity3,
        M_S,
        "Measured tool linear velocity z, world frame",
    ),
    output(
        "w",
        Vr::W,
        None,
        "Dynamic impact measure w(q*) (eq. 12), unnormalised",
    ),
    output(
        "predicted_impulse",
        Vr::PredictedImpulse,
        Some("N.s"),
        "Impulse eq. 10 predicts for the current impact",
    ),
    integer_output(
        "phase",
        Vr::Phase,
        "Planner phase: 0 hold, 1 to pre-impact, 2 dwell, 3 approach, 4 press, 5 retreat",
    ),
    integer_output(
        "hqp_status[1]",
        Vr::HqpStatus1,
        "HQP level 1 status: 0 optimal, 1 infeasible, 2 iteration limit, 3 numerical error",
    ),
    integer_output(
        "hqp_status[2]",
        Vr::HqpStatus2,
        "HQP level 2 status (codes as hqp_status[1])",
    ),
    integer_output(
        "impact.contacts",
        Vr::ImpactContacts,
        "Impacts so far whose contact the planner detected (tool stopped within the contact band)",
    ),
    integer_output(
        "impact.misses",
        Vr::ImpactMisses,
        "Impacts so far that found no surface (the reference went 1 cm past the target)",
    ),
    output(
        "compute_time",
        Vr::ComputeTime,
        S,
        "Wall-clock time the last step spent in the controller (diagnostic, not reproducible)",
    ),
    output("reference.position[1]", Vr::ReferencePosition1, M, "Planner's tool position x, world frame"),
    output("reference.position[2]", Vr::ReferencePosition2, M, "Planner's tool position y, world frame"),
    output("reference.position[3]", Vr::ReferencePosition3, M, "Planner's tool position z, world frame"),
    output("reference.velocity[1]", Vr::ReferenceVelocity1, M_S, "Planner's tool linear velocity x, world frame"),
    output("reference.velocity[2]", Vr::ReferenceVelocity2, M_S, "Planner's tool linear velocity y, world frame"),
    output("reference.velocity[3]", Vr::ReferenceVelocity3, M_S, "Planner's tool linear velocity z, world frame"),
    output(
        "effective_mass",
        Vr::EffectiveMass,
        Some("kg"),
        "Normal effective mass of the current impact at its approach's start: 1/(n'Omega n) (eq. 11) without friction, up to n'Omega^-1 n when the impact sticks (parameter friction)",
    ),
    tau_ext("tau_ext[1]", Vr::TauExt1),
    tau_ext("tau_ext[2]", Vr::TauExt2),
    tau_ext("tau_ext[3]", Vr::TauExt3),
    tau_ext("tau_ext[4]", Vr::TauExt4),
    tau_ext("tau_ext[5]", Vr::TauExt5),
    tau_ext("tau_ext[6]", Vr::TauExt6),
    tau_ext("tau_ext[7]", Vr::TauExt7),
    output("contact.force[1]", Vr::ContactForce1, N, "Estimated contact force on the tool x, world frame: (J')+ tau_ext"),
    output("contact.force[2]", Vr::ContactForce2, N, "Estimated contact force on the tool y, world frame: (J')+ tau_ext"),
    output("contact.force[3]", Vr::ContactForce3, N, "Estimated contact force on the tool z, world frame: (J')+ tau_ext"),
    parameter(
        "control_period",
        Vr::ControlPeriod,
        Kind::Real(Some(0.001)),
        S,
        "Control period: the controller ticks at start + k·control_period, any communication step size works",
    ),
    parameter(
        "gains",
        Vr::Gains,
        Kind::Integer(Some(1)),
        None,
        "Impedance gains of eq. 5: 0 paper (Kp = 10, Kd = 2), 1 precise (Franka's), 2 custom (gains.stiffness, gains.damping)",
    ),
    stiffness("gains.stiffness[1]", Vr::Stiffness1, PRECISE_STIFFNESS[0]),
    stiffness("gains.stiffness[2]", Vr::Stiffness2, PRECISE_STIFFNESS[1]),
    stiffness("gains.stiffness[3]", Vr::Stiffness3, PRECISE_STIFFNESS[2]),
    stiffness("gains.stiffness[4]", Vr::Stiffness4, PRECISE_STIFFNESS[3]),
    stiffness("gains.stiffness[5]", Vr::Stiffness5, PRECISE_STIFFNESS[4]),
    stiffness("gains.stiffness[6]", Vr::Stiffness6, PRECISE_STIFFNESS[5]),
    stiffness("gains.stiffness[7]", Vr::Stiffness7, PRECISE_STIFFNESS[6]),
    damping("gains.damping[1]", Vr::Damping1, PRECISE_DAMPING[0]),
    damping("gains.damping[2]", Vr::Damping2, PRECISE_DAMPING[1]),
    damping("gains.damping[3]", Vr::Damping3, PRECISE_DAMPING[2]),
    damping("gains.damping[4]", Vr::Damping4, PRECISE_DAMPING[3]),
    damping("gains.damping[5]", Vr::Damping5, PRECISE_DAMPING[4]),
    damping("gains.damping[6]", Vr::Damping6, PRECISE_DAMPING[5]),
    damping("gains.damping[7]", Vr::Damping7, PRECISE_DAMPING[6]),
    parameter(
        "gains.damping_discretization",
        Vr::DampingDiscretization,
        Kind::Integer(Some(0)),
        None,
        "How eq. 5's damping is sampled: 0 explicit (the measured dq, held over the period; stable while eig(M^-1 Kd) control_period < 2), 1 implicit (the dq the period ends with: (M + dt Kd) dq+ = M dq + dt (Kp (q* - q) + Kd dq*), stable for every period)",
    ),
    parameter(
        "alpha",
        Vr::Alpha,
        Kind::Real(Some(1.0)),
        None,
        "Weight alpha of the mid-range task (eq. 17)",
    ),
    parameter(
        "beta",
        Vr::Beta,
        Kind::Real(Some(0.7)),
        None,
        "Weight beta of the impact-measure task (eq. 16) when active",
    ),
    parameter(
        "ramp_time",
        Vr::RampTime,
        Kind::Real(Some(1.0)),
        S,
        "Duration of the smoothstep ramp of beta",
    ),
    parameter(
        "preconfiguration.measure",
        Vr::Measure,
        Kind::Integer(Some(0)),
        None,
        "What level 2 improves with weight beta: 0 Walker's w, maximised (eq. 16, the paper's); 1 the limit-weighted joint torque per newton along impact.normal, minimised (beyond the paper)",
    ),
    parameter(
        "restitution",
        Vr::Restitution,
        Kind::Real(Some(0.22)),
        None,
        "Restitution coefficient e of the surface (0..1)",
    ),
    parameter(
        "effective_duration",
        Vr::EffectiveDuration,
        Kind::Real(Some(0.01)),
        S,
        "Force-impulse map T(m, v) = effective_duration (m/reference_mass)^mass_exponent (v/reference_speed)^speed_exponent: impulse / peak force at the reference mass and speed",
    ),
    parameter(
        "mass_exponent",
        Vr::MassExponent,
        Kind::Real(Some(0.0)),
        None,
        "Exponent of the effective mass in T(m, v) (linear spring 0.5, Hertz 0.4, MuJoCo 0)",
    ),
    parameter(
        "speed_exponent",
        Vr::SpeedExponent,
        Kind::Real(Some(0.0)),
        None,
        "Exponent of the approach speed in T(m, v) (Hertz -0.2), at most 0.5",
    ),
    parameter(
        "reference_mass",
        Vr::ReferenceMass,
        Kind::Real(Some(1.0)),
        Some("kg"),
        "Reference effective mass of T(m, v)",
    ),
    parameter(
        "reference_speed",
        Vr::ReferenceSpeed,
        Kind::Real(Some(0.1)),
        M_S,
        "Reference approach speed of T(m, v)",
    ),
    parameter(
        "friction",
        Vr::Friction,
        Kind::Real(Some(0.0)),
        None,
        "Coulomb friction coefficient of the tool on the surface (>= 0). 0 is the paper's frictionless impact (eq. 10, effective mass 1/(n'Omega n)); with friction the impact may stick and the normal effective mass (output effective_mass) grows up to n'Omega^-1 n",
    ),
    parameter(
        "observer.gain",
        Vr::ObserverGain,
        Kind::Real(Some(500.0)),
        Some("1/s"),
        "Bandwidth K_O of the momentum observer of tau_ext, at most 1/control_period",
    ),
    parameter(
        "contact.threshold",
        Vr::ContactThreshold,
        Kind::Real(Some(1.0)),
        N,
        "Contact is detected when contact.force along impact.normal exceeds this",
    ),
    parameter(
        "contact.detection",
        Vr::ContactDetection,
        Kind::Integer(Some(0)),
        None,
        "How contact ends an approach: 0 force (observer; needs fresh q, dq every control tick), 1 band (tool within 5 mm of the nominal surface and slowed), 2 either",
    ),
    parameter(
        "contact.offset[1]",
        Vr::ContactOffset1,
        Kind::Real(Some(0.0)),
        M,
        "Contact point x in the tool frame (e.g. a held rotor's face); impact targets are where it meets the surface",
    ),
    parameter(
        "contact.offset[2]",
        Vr::ContactOffset2,
        Kind::Real(Some(0.0)),
        M,
        "Contact point y in the tool frame",
    ),
    parameter(
        "contact.offset[3]",
        Vr::ContactOffset3,
        Kind::Real(Some(0.0)),
        M,
        "Contact point z in the tool frame",
    ),
    parameter(
        "planner.pre_impact_height",
        Vr::PreImpactHeight,
        Kind::Real(Some(0.03)),
        M,
        "Height of the pre-impact pose above the impact point along impact.normal; the approach from it lasts 2 h / v",
    ),
    parameter(
        "payload.mass",
        Vr::PayloadMass,
        Kind::Real(Some(0.0)),
        Some("kg"),
        "Payload mass held by the tool frame (0: none)",
    ),
    parameter(
        "payload.com[1]",
        Vr::PayloadCom1,
        Kind::Real(Some(0.0)),
        M,
        "Payload centre of mass x, tool frame",
    ),
    parameter(
        "payload.com[2]",
        Vr::PayloadCom2,
        Kind::Real(Some(0.0)),
        M,
        "Payload centre of mass y, tool frame",
    ),
    parameter(
        "payload.com[3]",
        Vr::PayloadCom3,
        Kind::Real(Some(0.0)),
        M,
        "Payload centre of mass z, tool frame",
    ),
    parameter(
        "urdf",
        Vr::Urdf,
        Kind::String(Some("panda.urdf")),
        None,
        "Robot description: a path relative to the FMU's resources directory, or absolute",
    ),
    parameter(
        "tool_frame",
        Vr::ToolFrame,
        Kind::String(Some(preimpact::sample_models::PANDA_TCP)),
        None,
        "The URDF frame that hits: the impact target is where this frame's origin touches the surface",
    ),
    parameter(
        "preconfiguration.formulation",
        Vr::Formulation,
        Kind::Integer(Some(0)),
        None,
        "How level 2 reaches the optimum of beta (eq. 16) + alpha (eq. 17): 0 a Newton step on their potential along its null-space gradient, closed with preconfiguration.time_constant under preconfiguration.velocity_budget (smooth, at rest at the optimum; beyond the paper); 1 eq. 16 and eq. 17 as written (w asked to double every second: the motion runs on the velocity bounds, then stops within a few periods)",
    ),
    parameter(
        "preconfiguration.time_constant",
        Vr::TimeConstant,
        Kind::Real(Some(0.5)),
        S,
        "formulation 0: the time constant with which level 2 closes the last stretch to its optimum",
    ),
    parameter(
        "preconfiguration.velocity_budget",
        Vr::VelocityBudget,
        Kind::Real(Some(0.25)),
        None,
        "formulation 0: the fraction (0..1] of its velocity bound the fastest joint may reach in the null-space motion",
    ),
    acceleration("bounds.acceleration[1]", Vr::Acceleration1, PANDA_MAX_ACCELERATION[0]),
    acceleration("bounds.acceleration[2]", Vr::Acceleration2, PANDA_MAX_ACCELERATION[1]),
    acceleration("bounds.acceleration[3]", Vr::Acceleration3, PANDA_MAX_ACCELERATION[2]),
    acceleration("bounds.acceleration[4]", Vr::Acceleration4, PANDA_MAX_ACCELERATION[3]),
    acceleration("bounds.acceleration[5]", Vr::Acceleration5, PANDA_MAX_ACCELERATION[4]),
    acceleration("bounds.acceleration[6]", Vr::Acceleration6, PANDA_MAX_ACCELERATION[5]),
    acceleration("bounds.acceleration[7]", Vr::Acceleration7, PANDA_MAX_ACCELERATION[6]),
    jerk("bounds.jerk[1]", Vr::Jerk1, PANDA_MAX_JERK[0]),
    jerk("bounds.jerk[2]", Vr::Jerk2, PANDA_MAX_JERK[1]),
    jerk("bounds.jerk[3]", Vr::Jerk3, PANDA_MAX_JERK[2]),
    jerk("bounds.jerk[4]", Vr::Jerk4, PANDA_MAX_JERK[3]),
    jerk("bounds.jerk[5]", Vr::Jerk5, PANDA_MAX_JERK[4]),
    jerk("bounds.jerk[6]", Vr::Jerk6, PANDA_MAX_JERK[5]),
    jerk("bounds.jerk[7]", Vr::Jerk7, PANDA_MAX_JERK[6]),
];

/// Outputs that are not a function of the inputs and the FMU state: the wall-clock
/// `compute_time`. Restoring an FMU state reproduces every other output bit for bit.
pub const NOT_REPRODUCIBLE: &[Vr] = &[Vr::ComputeTime];

/// Every unit the table uses: its name, SI base-unit exponents (kg, m, s, rad) and the quantity
/// (the name of its FMI 3 `Float64Type`).
pub(crate) const UNITS: &[(&str, [i32; 4], &str)] = &[
    ("rad", [0, 0, 0, 1], "Angle"),
    ("rad/s", [0, 0, -1, 1], "AngularVelocity"),
    ("rad/s2", [0, 0, -2, 1], "AngularAcceleration"),
    ("rad/s3", [0, 0, -3, 1], "AngularJerk"),
    ("m/s", [0, 1, -1, 0], "Velocity"),
    ("N.m/rad", [1, 2, -2, -1], "RotationalStiffness"),
    ("N.m.s/rad", [1, 2, -1, -1], "RotationalDamping"),
    ("m", [0, 1, 0, 0], "Length"),
    ("N", [1, 1, -2, 0], "Force"),
    ("N.m", [1, 2, -2, 0], "Torque"),
    ("N.s", [1, 1, -1, 0], "Impulse"),
    ("s", [0, 0, 1, 0], "Time"),
    ("kg", [1, 0, 0, 0], "Mass"),
    ("1/s", [0, 0, -1, 0], "Frequency"),
];

fn fnv1a(seed: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(seed, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The GUID: a 128-bit FNV-1a hash of every row of the table (and the model identifier), so
/// any change of a variable changes it and a stale `modelDescription.xml` is rejected.
pub fn guid() -> String {
    let mut text = String::from(crate::MODEL_IDENTIFIER);
    for v in VARIABLES {
        let _ = writeln!(text, "{v:?}");
    }
    let a = fnv1a(0xcbf2_9ce4_8422_2325, text.as_bytes());
    let b = fnv1a(0x6c62_272e_07bb_0142, text.as_bytes());
    format!(
        "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
        a >> 32,
        (a >> 16) & 0xffff,
        a & 0xffff,
        b >> 48,
        b & 0xffff_ffff_ffff
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn table_is_indexed_by_value_reference() {
        assert_eq!(VARIABLES.len() as u32, COUNT);
        for (i, v) in VARIABLES.iter().enumerate() {
            assert_eq!(v.vr as usize, i, "row {i} is {}", v.name);
            assert_eq!(Vr::from_u32(i as u32), Some(v.vr));
        }
        assert_eq!(Vr::from_u32(COUNT), None);
        assert_eq!(Vr::from_u32(u32::MAX), None);
    }

    #[test]
    fn names_and_value_references_are_unique() {
        let names: HashSet<_> = VARIABLES.iter().map(|v| v.name).collect();
        let vrs: HashSet<_> = VARIABLES.iter().map(|v| v.vr as u32).collect();
        assert_eq!(names.len(), VARIABLES.len());
        assert_eq!(vrs.len(), VARIABLES.len());
    }

    #[test]
    fn attributes_follow_the_fmi2_and_fmi3_rules() {
        let independent = VARIABLES
            .iter()
            .filter(|v| v.causality == Causality::Independent)
            .count();
        assert_eq!(independent, 1);
        for v in VARIABLES {
            let has_start = !matches!(
                v.kind,
                Kind::Real(None) | Kind::Integer(None) | Kind::Boolean(None) | Kind::String(None)
            );
            match v.causality {
                Causality::Input => assert!(has_start && v.initial.is_none(), "{}", v.name),
                Causality::Parameter => {
                    assert!(has_start && v.initial == Some(Initial::Exact), "{}", v.name);
                    assert_eq!(v.variability, Variability::Fixed, "{}", v.name);
                }
                Causality::Output => {
                    assert!(
                        !has_start && v.initial == Some(Initial::Calculated),
                        "{}",
                        v.name
                    )
                }
                Causality::Independent => assert!(!has_start && v.initial.is_none()),
            }
            if !matches!(v.kind, Kind::Real(_)) {
                assert_ne!(v.variability, Variability::Continuous, "{}", v.name);
                assert!(v.unit.is_none(), "{}", v.name);
            }
            if let Some(u) = v.unit {
                assert!(
                    UNITS.iter().any(|(n, _, _)| *n == u),
                    "unit {u} of {} undeclared",
                    v.name
                );
            }
        }
    }

    #[test]
    fn parameter_starts_are_the_scenario_defaults() {
        let s = preimpact::control::Scenario::default();
        let real = |vr: Vr| match vr.variable().kind {
            Kind::Real(Some(x)) => x,
            k => panic!("{vr:?} is {k:?}"),
        };
        assert_eq!(real(Vr::ControlPeriod), s.control_period);
        assert_eq!(real(Vr::Alpha), s.preconfiguration.alpha);
        assert_eq!(real(Vr::Beta), s.preconfiguration.beta);
        assert_eq!(real(Vr::RampTime), s.preconfiguration.ramp_time);
        assert_eq!(real(Vr::Restitution), s.material.restitution);
        assert_eq!(real(Vr::EffectiveDuration), s.material.effective_duration);
        assert_eq!(real(Vr::MassExponent), s.material.mass_exponent);
        assert_eq!(real(Vr::SpeedExponent), s.material.speed_exponent);
        assert_eq!(real(Vr::ReferenceMass), s.material.reference_mass);
        assert_eq!(real(Vr::ReferenceSpeed), s.material.reference_speed);
        assert_eq!(real(Vr::Friction), s.material.friction);
        assert_eq!(real(Vr::ObserverGain), s.observer.gain);
        assert_eq!(real(Vr::PreImpactHeight), s.planner.pre_impact_height);
        assert_eq!(real(Vr::TimeConstant), s.preconfiguration.time_constant);
        assert_eq!(real(Vr::VelocityBudget), s.preconfiguration.velocity_budget);
        let table = |first: Vr| {
            (0..7)
                .map(|i| real(VARIABLES[first as usize + i].vr))
                .collect::<Vec<_>>()
        };
        assert_eq!(Some(table(Vr::Acceleration1)), s.bounds.acceleration);
        assert_eq!(Some(table(Vr::Jerk1)), s.bounds.jerk);
        assert_eq!(
            s.preconfiguration.formulation,
            preimpact::control::PreconfigurationFormulation::Newton
        );
        assert!(matches!(
            Vr::Formulation.variable().kind,
            Kind::Integer(Some(0))
        ));
        assert_eq!(
            real(Vr::ContactThreshold),
            s.planner.contact_force_threshold
        );
        assert_eq!(
            s.planner.contact_detection,
            preimpact::plan::ContactDetection::Force
        );
        assert_eq!(Vr::ContactDetection.variable().kind, Kind::Integer(Some(0)));
        assert_eq!(
            s.damping_discretization,
            preimpact::control::DampingDiscretization::Explicit
        );
        assert_eq!(
            Vr::DampingDiscretization.variable().kind,
            Kind::Integer(Some(0))
        );
        assert_eq!(s.payload, None);
        match Vr::ToolFrame.variable().kind {
            Kind::String(Some(frame)) => assert_eq!(frame, s.tool_frame),
            k => panic!("tool_frame is {k:?}"),
        }
        assert_eq!(s.gains, preimpact::control::GainPreset::Precise);
        let precise = preimpact::control::ImpedanceGains::precise();
        assert_eq!(precise.stiffness, PRECISE_STIFFNESS);
        assert_eq!(precise.damping, PRECISE_DAMPING);
        assert_eq!(Vr::Gains.variable().kind, Kind::Integer(Some(1)));
        assert_eq!(
            Vr::Preconfigure.variable().kind,
            Kind::Boolean(Some(s.preconfiguration.active))
        );
        let t = preimpact::control::Targets::default();
        assert_eq!(real(Vr::ImpactForce), t.impact_force);
        assert_eq!(
            [
                real(Vr::ImpactNormal1),
                real(Vr::ImpactNormal2),
                real(Vr::ImpactNormal3)
            ],
            t.impact_normal
        );
    }

    #[test]
    fn guid_has_the_uuid_shape_and_depends_on_the_table() {
        let g = guid();
        assert_eq!(g.len(), 38);
        let parts: Vec<_> = g
            .trim_matches(['{', '}'])
            .split('-')
            .map(str::len)
            .collect();
        assert_eq!(parts, [8, 4, 4, 4, 12]);
        assert_ne!(fnv1a(1, b"a"), fnv1a(1, b"b"));
    }
}
