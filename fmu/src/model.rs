//! The model adapter (STYLE.md item 11, after Reference-FMUs' `include/model.h`): it holds the
//! FMU's parameters, inputs and outputs as plain values, builds the core [`Controller`] when
//! initialization ends, and steps it. It never sees an FMI type; the glue never sees the robot.
//!
//! Behaviour worth knowing:
//! - Parameters are `fixed`: settable until [`ModelInstance::exit_initialization`], rejected afterwards.
//!   Outputs and `time` are never settable.
//! - The robot description is the `urdf` parameter: a path relative to the FMU's resources
//!   directory (default `panda.urdf`, the shipped `resources/panda.urdf`) or an absolute path.
//!   Without a usable resources directory the default falls back to the same URDF built into
//!   the binary.
//! - When initialization ends the outputs are calculated at the inputs (q, q̇):
//!   [`Controller::initial_output`], i.e. τ = g(q) within the limits, q* = q.
//! - The model owns the experiment's time ([`Experiment`]: start, stop, the communication
//!   clock) and checks every step against it. The controller is sampled at
//!   `start + k·control_period`. A communication step [t, t + h) runs every control tick that
//!   falls in it with the inputs held (zero-order hold), so any
//!   h > 0 works: h = n·Δt runs n ticks, a shorter step may run none (the outputs hold); a step of
//!   more than [`MAX_TICKS_PER_STEP`] ticks is refused, so no call blocks the importer. Inputs
//!   set before a step act in that step, so outputs never depend directly on inputs.
//! - Non-finite inputs, `impact.force < 0`, `impact.repetitions < 1` or `impact.request < 0` (and
//!   any input the core rejects) make the step [`ModelError::Discard`]: nothing changes (every
//!   output, `time` and the controller stay as before the call, as FMI 3 asks of a discarded
//!   step), so fixing the inputs and repeating the step gives bit for bit what the step would
//!   have given. Only a refused step (an error of the caller) moves τ to [`ModelInstance::hold`].
//! - `compute_time` is the wall-clock time of the last step's controller work: a diagnostic,
//!   the one output that is not reproducible.

use crate::clock::Experiment;
use crate::variables::{Causality, Kind, Vr, VARIABLES};
use preimpact::control::{
    Controller, ControllerState, GainPreset, ImpedanceGains, PayloadSpec, Scenario, StepOutput,
    Targets,
};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The most control ticks one communication step may run (100 s at 1 kHz, ~1 s of computing).
pub const MAX_TICKS_PER_STEP: u64 = 100_000;

/// Why a model hook failed.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelError {
    /// No variable has this value reference.
    UnknownValueReference(u32),
    /// The variable exists with another type.
    WrongType {
        /// Its name.
        name: &'static str,
        /// Its FMI type.
        actual: &'static str,
        /// The type of the call.
        requested: &'static str,
    },
    /// The variable cannot be set now.
    NotSettable {
        /// Its name.
        name: &'static str,
        /// Why.
        reason: &'static str,
    },
    /// The step was not taken; τ holds (see the module doc).
    Discard(String),
    /// Invalid parameters, step size, call or snapshot.
    Invalid(String),
}

impl std::fmt::Display for ModelError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ModelError::UnknownValueReference(vr) => write!(
                f,
                "unknown value reference {vr} (expected 0..={})",
                crate::variables::COUNT - 1
            ),
            ModelError::WrongType {
                name,
                actual,
                requested,
            } => write!(f, "variable {name} is {actual}, not {requested}"),
            ModelError::NotSettable { name, reason } => {
                write!(f, "variable {name} cannot be set: {reason}")
            }
            ModelError::Discard(m) | ModelError::Invalid(m) => f.write_str(m),
        }
    }
}

/// The parameters (see their rows in [`VARIABLES`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameters {
    #[serde(with = "any_f64")]
    control_period: f64,
    gains: i32,
    #[serde(with = "any_f64")]
    stiffness: [f64; 7],
    #[serde(with = "any_f64")]
    damping: [f64; 7],
    #[serde(with = "any_f64")]
    alpha: f64,
    #[serde(with = "any_f64")]
    beta: f64,
    #[serde(with = "any_f64")]
    ramp_time: f64,
    measure: i32,
    #[serde(with = "any_f64")]
    restitution: f64,
    #[serde(with = "any_f64")]
    effective_duration: f64,
    #[serde(with = "any_f64")]
    mass_exponent: f64,
    #[serde(with = "any_f64")]
    speed_exponent: f64,
    #[serde(with = "any_f64")]
    reference_mass: f64,
    #[serde(with = "any_f64")]
    reference_speed: f64,
    #[serde(with = "any_f64")]
    friction: f64,
    #[serde(with = "any_f64")]
    observer_gain: f64,
    #[serde(with = "any_f64")]
    contact_threshold: f64,
    contact_detection: i32,
    damping_discretization: i32,
    #[serde(with = "any_f64")]
    contact_offset: [f64; 3],
    #[serde(with = "any_f64")]
    pre_impact_height: f64,
    #[serde(with = "any_f64")]
    payload_mass: f64,
    #[serde(with = "any_f64")]
    payload_com: [f64; 3],
    urdf: String,
    tool_frame: String,
    formulation: i32,
    #[serde(with = "any_f64")]
    time_constant: f64,
    #[serde(with = "any_f64")]
    velocity_budget: f64,
    #[serde(with = "any_f64")]
    acceleration: [f64; 7],
    #[serde(with = "any_f64")]
    jerk: [f64; 7],
}

/// The inputs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inputs {
    #[serde(with = "any_f64")]
    q: [f64; 7],
    #[serde(with = "any_f64")]
    dq: [f64; 7],
    #[serde(with = "any_f64")]
    impact_position: [f64; 3],
    #[serde(with = "any_f64")]
    impact_normal: [f64; 3],
    #[serde(with = "any_f64")]
    impact_force: f64,
    impact_request: i32,
    impact_repetitions: i32,
    preconfigure: bool,
}

/// Serde for the reals an importer may set to anything (inputs, parameters before they are
/// checked): JSON has no NaN or ±∞, which serde_json writes as `null` and then cannot read, so
/// those three are the strings `"NaN"`, `"inf"`, `"-inf"`; finite values stay numbers (exact,
/// `float_roundtrip`).
mod any_f64 {
    use serde::{de::Error as _, Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    enum Repr {
        Number(f64),
        Text(String),
    }

    impl Repr {
        fn of(x: f64) -> Repr {
            match x {
                x if x.is_finite() => Repr::Number(x),
                x if x.is_nan() => Repr::Text("NaN".into()),
                x if x > 0.0 => Repr::Text("inf".into()),
                _ => Repr::Text("-inf".into()),
            }
        }

        fn value<E: serde::de::Error>(self) -> Result<f64, E> {
            match self {
                Repr::Number(x) => Ok(x),
                Repr::Text(t) => match t.as_str() {
                    "NaN" => Ok(f64::NAN),
                    "inf" => Ok(f64::INFINITY),
                    "-inf" => Ok(f64::NEG_INFINITY),
                    _ => Err(E::custom(format!(
                        "expected a number, \"NaN\", \"inf\" or \"-inf\", received {t:?}"
                    ))),
                },
            }
        }
    }

    /// A scalar or an array of reals.
    pub trait Reals: Sized {
        fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error>;
        fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error>;
    }

    impl Reals for f64 {
        fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            Repr::of(*self).serialize(s)
        }
        fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            Repr::deserialize(d)?.value()
        }
    }

    impl<const N: usize> Reals for [f64; N] {
        fn write<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            s.collect_seq(self.iter().map(|x| Repr::of(*x)))
        }
        fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            let v = Vec::<Repr>::deserialize(d)?;
            if v.len() != N {
                return Err(D::Error::custom(format!(
                    "expected {N} values, received {}",
                    v.len()
                )));
            }
            let mut out = [0.0; N];
            for (o, r) in out.iter_mut().zip(v) {
                *o = r.value()?;
            }
            Ok(out)
        }
    }

    pub fn serialize<T: Reals, S: Serializer>(x: &T, s: S) -> Result<S::Ok, S::Error> {
        x.write(s)
    }

    pub fn deserialize<'de, T: Reals, D: Deserializer<'de>>(d: D) -> Result<T, D::Error> {
        T::read(d)
    }
}

/// The outputs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Outputs {
    tau: [f64; 7],
    q_star: [f64; 7],
    dq_star: [f64; 7],
    tool_position: [f64; 3],
    tool_velocity: [f64; 3],
    w: f64,
    predicted_impulse: f64,
    phase: i32,
    hqp_status: [i32; 2],
    impact_contacts: i32,
    impact_misses: i32,
    compute_time: f64,
    reference_position: [f64; 3],
    reference_velocity: [f64; 3],
    effective_mass: f64,
    tau_ext: [f64; 7],
    contact_force: [f64; 3],
}

/// Everything that restores a [`ModelInstance`] exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSnapshot {
    experiment: Experiment,
    ticks: u64,
    parameters: Parameters,
    inputs: Inputs,
    outputs: Outputs,
    /// `None` before initialization ended.
    controller: Option<ControllerState>,
}

impl ModelSnapshot {
    /// The snapshot as JSON (numbers round-trip bit for bit).
    pub fn to_json(&self) -> Result<Vec<u8>, ModelError> {
        serde_json::to_vec(&self.to_value()?)
            .map_err(|e| ModelError::Invalid(format!("snapshot: {e}")))
    }

    /// Reads [`ModelSnapshot::to_json`]'s output.
    pub fn from_json(bytes: &[u8]) -> Result<ModelSnapshot, ModelError> {
        let v: serde_json::Value = serde_json::from_slice(bytes)
            .map_err(|e| ModelError::Invalid(format!("snapshot: {e}")))?;
        Self::from_value(v)
    }

    /// The snapshot as a JSON value: numbers exactly (serde_json's `float_roundtrip`), the
    /// non-finite inputs and parameters an importer may have set as strings (`any_f64`).
    pub fn to_value(&self) -> Result<serde_json::Value, ModelError> {
        serde_json::to_value(self).map_err(|e| ModelError::Invalid(format!("snapshot: {e}")))
    }

    /// Reads [`ModelSnapshot::to_value`]'s output.
    pub fn from_value(v: serde_json::Value) -> Result<ModelSnapshot, ModelError> {
        serde_json::from_value(v).map_err(|e| ModelError::Invalid(format!("snapshot: {e}")))
    }
}

/// A mutable reference to the storage of one variable.
enum Slot<'a> {
    /// `time`, read from the clock (never settable).
    Time(f64),
    Real(&'a mut f64),
    Integer(&'a mut i32),
    Boolean(&'a mut bool),
    String(&'a mut String),
}

impl Slot<'_> {
    fn type_name(&self) -> &'static str {
        match self {
            Slot::Time(_) | Slot::Real(_) => "Real",
            Slot::Integer(_) => "Integer",
            Slot::Boolean(_) => "Boolean",
            Slot::String(_) => "String",
        }
    }
}

/// The controller as the FMU sees it.
pub struct ModelInstance {
    /// Start, stop and the communication clock; control tick 0 is at the start.
    experiment: Experiment,
    /// Control ticks run since the start.
    ticks: u64,
    parameters: Parameters,
    inputs: Inputs,
    outputs: Outputs,
    controller: Option<Controller>,
    /// The FMU's resources directory, if the importer gave one.
    resources: Option<PathBuf>,
    /// In Initialization Mode (the outputs are calculated at the inputs when read).
    initializing: bool,
    /// An input or parameter changed since the outputs were last calculated.
    dirty: bool,
    /// Initialization Mode's controller and the parameters it was built from (reused when
    /// initialization ends with the same parameters).
    preview: Option<(Parameters, Controller)>,
}

impl ModelInstance {
    /// A model holding the start values of the table; no controller yet. `resources` is the
    /// FMU's resources directory, against which a relative `urdf` is resolved.
    pub fn new(resources: Option<PathBuf>) -> ModelInstance {
        let mut m = ModelInstance {
            experiment: Experiment::default(),
            ticks: 0,
            parameters: Parameters::default(),
            inputs: Inputs::default(),
            outputs: Outputs::default(),
            controller: None,
            resources,
            initializing: false,
            dirty: true,
            preview: None,
        };
        m.set_start_values();
        m
    }

    /// Hook: every variable with a start value in [`VARIABLES`] takes it; the controller is dropped.
    pub fn set_start_values(&mut self) {
        self.controller = None;
        self.initializing = false;
        self.dirty = true;
        self.preview = None;
        self.outputs = Outputs::default();
        self.experiment = Experiment::default();
        self.ticks = 0;
        for v in VARIABLES {
            match (self.slot(v.vr), v.kind) {
                (Slot::Real(x), Kind::Real(Some(s))) => *x = s,
                (Slot::Integer(x), Kind::Integer(Some(s))) => *x = s,
                (Slot::Boolean(x), Kind::Boolean(Some(s))) => *x = s,
                (Slot::String(x), Kind::String(Some(s))) => s.clone_into(x),
                _ => {}
            }
        }
    }

    /// The one dispatch from value reference to storage: exhaustive over [`Vr`], so a variable of
    /// the table without storage does not compile.
    fn slot(&mut self, vr: Vr) -> Slot<'_> {
        use Vr::*;
        let (i, o, p) = (&mut self.inputs, &mut self.outputs, &mut self.parameters);
        match vr {
            Time => Slot::Time(self.experiment.time()),
            Q1 | Q2 | Q3 | Q4 | Q5 | Q6 | Q7 => Slot::Real(&mut i.q[vr.offset(Q1)]),
            Dq1 | Dq2 | Dq3 | Dq4 | Dq5 | Dq6 | Dq7 => Slot::Real(&mut i.dq[vr.offset(Dq1)]),
            ImpactPosition1 | ImpactPosition2 | ImpactPosition3 => {
                Slot::Real(&mut i.impact_position[vr.offset(ImpactPosition1)])
            }
            ImpactNormal1 | ImpactNormal2 | ImpactNormal3 => {
                Slot::Real(&mut i.impact_normal[vr.offset(ImpactNormal1)])
            }
            ImpactForce => Slot::Real(&mut i.impact_force),
            ImpactRequest => Slot::Integer(&mut i.impact_request),
            ImpactRepetitions => Slot::Integer(&mut i.impact_repetitions),
            Preconfigure => Slot::Boolean(&mut i.preconfigure),
            Tau1 | Tau2 | Tau3 | Tau4 | Tau5 | Tau6 | Tau7 => {
                Slot::Real(&mut o.tau[vr.offset(Tau1)])
            }
            QStar1 | QStar2 | QStar3 | QStar4 | QStar5 | QStar6 | QStar7 => {
                Slot::Real(&mut o.q_star[vr.offset(QStar1)])
            }
            DqStar1 | DqStar2 | DqStar3 | DqStar4 | DqStar5 | DqStar6 | DqStar7 => {
                Slot::Real(&mut o.dq_star[vr.offset(DqStar1)])
            }
            ToolPosition1 | ToolPosition2 | ToolPosition3 => {
                Slot::Real(&mut o.tool_position[vr.offset(ToolPosition1)])
            }
            ToolVelocity1 | ToolVelocity2 | ToolVelocity3 => {
                Slot::Real(&mut o.tool_velocity[vr.offset(ToolVelocity1)])
            }
            W => Slot::Real(&mut o.w),
            PredictedImpulse => Slot::Real(&mut o.predicted_impulse),
            Phase => Slot::Integer(&mut o.phase),
            HqpStatus1 | HqpStatus2 => Slot::Integer(&mut o.hqp_status[vr.offset(HqpStatus1)]),
            ImpactContacts => Slot::Integer(&mut o.impact_contacts),
            ImpactMisses => Slot::Integer(&mut o.impact_misses),
            ComputeTime => Slot::Real(&mut o.compute_time),
            ReferencePosition1 | ReferencePosition2 | ReferencePosition3 => {
                Slot::Real(&mut o.reference_position[vr.offset(ReferencePosition1)])
            }
            ReferenceVelocity1 | ReferenceVelocity2 | ReferenceVelocity3 => {
                Slot::Real(&mut o.reference_velocity[vr.offset(ReferenceVelocity1)])
            }
            EffectiveMass => Slot::Real(&mut o.effective_mass),
            TauExt1 | TauExt2 | TauExt3 | TauExt4 | TauExt5 | TauExt6 | TauExt7 => {
                Slot::Real(&mut o.tau_ext[vr.offset(TauExt1)])
            }
            ContactForce1 | ContactForce2 | ContactForce3 => {
                Slot::Real(&mut o.contact_force[vr.offset(ContactForce1)])
            }
            ControlPeriod => Slot::Real(&mut p.control_period),
            Gains => Slot::Integer(&mut p.gains),
            Stiffness1 | Stiffness2 | Stiffness3 | Stiffness4 | Stiffness5 | Stiffness6
            | Stiffness7 => Slot::Real(&mut p.stiffness[vr.offset(Stiffness1)]),
            Damping1 | Damping2 | Damping3 | Damping4 | Damping5 | Damping6 | Damping7 => {
                Slot::Real(&mut p.damping[vr.offset(Damping1)])
            }
            Alpha => Slot::Real(&mut p.alpha),
            Beta => Slot::Real(&mut p.beta),
            RampTime => Slot::Real(&mut p.ramp_time),
            Measure => Slot::Integer(&mut p.measure),
            Restitution => Slot::Real(&mut p.restitution),
            EffectiveDuration => Slot::Real(&mut p.effective_duration),
            MassExponent => Slot::Real(&mut p.mass_exponent),
            SpeedExponent => Slot::Real(&mut p.speed_exponent),
            ReferenceMass => Slot::Real(&mut p.reference_mass),
            ReferenceSpeed => Slot::Real(&mut p.reference_speed),
            Friction => Slot::Real(&mut p.friction),
            ObserverGain => Slot::Real(&mut p.observer_gain),
            ContactThreshold => Slot::Real(&mut p.contact_threshold),
            ContactDetection => Slot::Integer(&mut p.contact_detection),
            DampingDiscretization => Slot::Integer(&mut p.damping_discretization),
            ContactOffset1 | ContactOffset2 | ContactOffset3 => {
                Slot::Real(&mut p.contact_offset[vr.offset(ContactOffset1)])
            }
            PreImpactHeight => Slot::Real(&mut p.pre_impact_height),
            PayloadMass => Slot::Real(&mut p.payload_mass),
            PayloadCom1 | PayloadCom2 | PayloadCom3 => {
                Slot::Real(&mut p.payload_com[vr.offset(PayloadCom1)])
            }
            Urdf => Slot::String(&mut p.urdf),
            ToolFrame => Slot::String(&mut p.tool_frame),
            Formulation => Slot::Integer(&mut p.formulation),
            TimeConstant => Slot::Real(&mut p.time_constant),
            VelocityBudget => Slot::Real(&mut p.velocity_budget),
            Acceleration1 | Acceleration2 | Acceleration3 | Acceleration4 | Acceleration5
            | Acceleration6 | Acceleration7 => {
                Slot::Real(&mut p.acceleration[vr.offset(Acceleration1)])
            }
            Jerk1 | Jerk2 | Jerk3 | Jerk4 | Jerk5 | Jerk6 | Jerk7 => {
                Slot::Real(&mut p.jerk[vr.offset(Jerk1)])
            }
        }
    }

    fn lookup(&mut self, vr: u32, requested: &'static str) -> Result<Slot<'_>, ModelError> {
        let v = Vr::from_u32(vr).ok_or(ModelError::UnknownValueReference(vr))?;
        let slot = self.slot(v);
        if slot.type_name() != requested {
            return Err(ModelError::WrongType {
                name: v.variable().name,
                actual: slot.type_name(),
                requested,
            });
        }
        Ok(slot)
    }

    fn settable(&self, vr: u32) -> Result<(), ModelError> {
        let Some(v) = Vr::from_u32(vr) else {
            return Err(ModelError::UnknownValueReference(vr));
        };
        let v = v.variable();
        let reason = match v.causality {
            Causality::Input => return Ok(()),
            Causality::Parameter if self.controller.is_none() => return Ok(()),
            Causality::Parameter => "a fixed parameter, settable only before initialization ends",
            Causality::Output => "an output",
            Causality::Independent => "the independent variable",
        };
        Err(ModelError::NotSettable {
            name: v.name,
            reason,
        })
    }

    /// Hook (Reference-FMUs' `calculateValues`): in Initialization Mode, reading an output
    /// first calculates the outputs at the current inputs and parameters,
    /// [`Controller::initial_output`] (τ = g(q) within the limits), as FMI 3.0 §2.3.3 asks
    /// (importers such as libcosim and OMSimulator read outputs there). Parameters or inputs the
    /// controller refuses leave the outputs at their last calculated values; exiting
    /// initialization then fails with the reason.
    fn calculate_values(&mut self, vr: u32) {
        let output = Vr::from_u32(vr).is_some_and(|v| v.variable().causality == Causality::Output);
        if !(self.initializing && self.dirty && output) {
            return;
        }
        let stale = self
            .preview
            .as_ref()
            .is_none_or(|(p, _)| *p != self.parameters);
        if stale {
            self.preview = self
                .scenario()
                .ok()
                .and_then(|s| Controller::new(s).ok())
                .map(|c| (self.parameters.clone(), c));
        }
        if let Some((_, c)) = self.preview.as_mut() {
            if let Ok(out) = c.initial_output(&self.inputs.q, &self.inputs.dq) {
                Self::write_outputs(&mut self.outputs, out);
            }
        }
        self.dirty = false;
    }

    /// Hook: whether the instance is in Initialization Mode (outputs are then calculated when
    /// read); set on entering it and on restoring an FMU state.
    pub fn set_initializing(&mut self, on: bool) {
        self.initializing = on && self.controller.is_none();
        self.dirty = true;
    }

    /// Hook: reads a Real.
    pub fn get_real(&mut self, vr: u32) -> Result<f64, ModelError> {
        self.calculate_values(vr);
        match self.lookup(vr, "Real")? {
            Slot::Time(t) => Ok(t),
            Slot::Real(x) => Ok(*x),
            _ => unreachable!("lookup checked the type"),
        }
    }

    /// Hook: reads an Integer.
    pub fn get_integer(&mut self, vr: u32) -> Result<i32, ModelError> {
        self.calculate_values(vr);
        match self.lookup(vr, "Integer")? {
            Slot::Integer(x) => Ok(*x),
            _ => unreachable!("lookup checked the type"),
        }
    }

    /// Hook: reads a Boolean.
    pub fn get_boolean(&mut self, vr: u32) -> Result<bool, ModelError> {
        match self.lookup(vr, "Boolean")? {
            Slot::Boolean(x) => Ok(*x),
            _ => unreachable!("lookup checked the type"),
        }
    }

    /// Hook: reads a String.
    pub fn get_string(&mut self, vr: u32) -> Result<&str, ModelError> {
        match self.lookup(vr, "String")? {
            Slot::String(x) => Ok(x.as_str()),
            _ => unreachable!("lookup checked the type"),
        }
    }

    /// Hook: writes a String parameter (before initialization ends).
    pub fn set_string(&mut self, vr: u32, value: &str) -> Result<(), ModelError> {
        self.lookup(vr, "String")?;
        self.settable(vr)?;
        self.dirty = true;
        if let Slot::String(x) = self.lookup(vr, "String")? {
            value.clone_into(x);
        }
        Ok(())
    }

    /// Hook: writes a Real input or (before initialization ends) parameter.
    pub fn set_real(&mut self, vr: u32, value: f64) -> Result<(), ModelError> {
        self.lookup(vr, "Real")?;
        self.settable(vr)?;
        self.dirty = true;
        if let Slot::Real(x) = self.lookup(vr, "Real")? {
            *x = value;
        }
        Ok(())
    }

    /// Hook: writes an Integer input or parameter.
    pub fn set_integer(&mut self, vr: u32, value: i32) -> Result<(), ModelError> {
        self.lookup(vr, "Integer")?;
        self.settable(vr)?;
        self.dirty = true;
        if let Slot::Integer(x) = self.lookup(vr, "Integer")? {
            *x = value;
        }
        Ok(())
    }

    /// Hook: writes a Boolean input.
    pub fn set_boolean(&mut self, vr: u32, value: bool) -> Result<(), ModelError> {
        self.lookup(vr, "Boolean")?;
        self.settable(vr)?;
        self.dirty = true;
        if let Slot::Boolean(x) = self.lookup(vr, "Boolean")? {
            *x = value;
        }
        Ok(())
    }

    /// Whether initialization has ended (the controller exists).
    pub fn initialized(&self) -> bool {
        self.controller.is_some()
    }

    /// The scenario the parameters describe (the core defaults for everything else).
    pub fn scenario(&self) -> Result<Scenario, ModelError> {
        scenario_of(&self.parameters, self.resources.as_deref())
    }

    /// The robot description the `urdf` parameter names: relative paths are resolved against
    /// the FMU's resources directory.
    pub fn urdf_path(&self) -> Result<PathBuf, ModelError> {
        urdf_path_of(&self.parameters, self.resources.as_deref())
    }

    /// The current communication point.
    pub fn time(&self) -> f64 {
        self.experiment.time()
    }

    /// Hook: `startTime` and the optional `stopTime` (before initialization ends; the
    /// lifecycle enforces it): the clock stands at the start.
    pub fn setup_experiment(&mut self, start: f64, stop: Option<f64>) -> Result<(), ModelError> {
        self.experiment = Experiment::new(start, stop).map_err(ModelError::Invalid)?;
        Ok(())
    }

    /// Hook: ends initialization at the experiment's start: builds the controller from the
    /// parameters and calculates the initial outputs at the inputs.
    pub fn exit_initialization(&mut self) -> Result<(), ModelError> {
        let mut controller = match self.preview.take() {
            Some((p, c)) if p == self.parameters => c,
            _ => Controller::new(self.scenario()?)
                .map_err(|e| ModelError::Invalid(format!("parameters: {e}")))?,
        };
        let initial = controller
            .initial_output(&self.inputs.q, &self.inputs.dq)
            .map_err(|e| {
                ModelError::Invalid(format!("inputs at the end of initialization: {e}"))
            })?;
        let mut outputs = Outputs::default();
        Self::write_outputs(&mut outputs, initial);
        self.outputs = outputs;
        self.controller = Some(controller);
        self.initializing = false;
        self.ticks = 0;
        Ok(())
    }

    /// The first input that is not finite or out of range, by name.
    fn check_inputs(&mut self) -> Result<(), String> {
        for v in VARIABLES.iter().filter(|v| v.causality == Causality::Input) {
            match self.slot(v.vr) {
                Slot::Real(x) if !x.is_finite() => {
                    return Err(format!("input {} is not finite ({x})", v.name))
                }
                _ => {}
            }
        }
        let i = &self.inputs;
        if i.impact_force < 0.0 {
            return Err(format!(
                "input impact.force must be >= 0, received {}",
                i.impact_force
            ));
        }
        if i.impact_repetitions < 1 {
            return Err(format!(
                "input impact.repetitions must be >= 1, received {}",
                i.impact_repetitions
            ));
        }
        if i.impact_request < 0 {
            return Err(format!(
                "input impact.request must be >= 0, received {}",
                i.impact_request
            ));
        }
        Ok(())
    }

    fn targets(&self) -> Targets {
        let i = &self.inputs;
        Targets {
            impact_position: i.impact_position,
            impact_normal: i.impact_normal,
            impact_force: i.impact_force,
            // Both checked non-negative by check_inputs.
            impact_repetitions: i.impact_repetitions.max(1) as u32,
            impact_request: i.impact_request.max(0) as u64,
            preconfigure: Some(i.preconfigure),
        }
    }

    fn write_outputs(outputs: &mut Outputs, out: &StepOutput) {
        outputs.tau.copy_from_slice(&out.tau);
        let d = &out.diagnostics;
        outputs.q_star.copy_from_slice(&d.q_star);
        outputs.dq_star.copy_from_slice(&d.dq_star);
        outputs.tool_position = d.tool_position;
        outputs.tool_velocity.copy_from_slice(&d.tool_velocity[..3]);
        outputs.w = d.w;
        outputs.predicted_impulse = d.predicted_impulse;
        outputs.phase = d.phase as i32;
        for (s, l) in outputs.hqp_status.iter_mut().zip(&d.hqp_status) {
            *s = *l as i32;
        }
        let clamp = |n: u32| i32::try_from(n).unwrap_or(i32::MAX);
        outputs.impact_contacts = clamp(d.impacts.contacts);
        outputs.impact_misses = clamp(d.impacts.missed);
        outputs.reference_position = d.reference_position;
        outputs.reference_velocity = d.reference_velocity;
        outputs.effective_mass = d.effective_mass;
        outputs.tau_ext.copy_from_slice(&d.external_torque);
        outputs.contact_force = d.contact_force;
    }

    /// Hook: one communication step [t, t + h): `t` must be the current communication point,
    /// `h` finite and > 0, `t + h` not past the stop time ([`Experiment::check_step`]); runs
    /// every control tick in it (see the module doc). Only a step that ran advances the clock.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), ModelError> {
        self.experiment
            .check_step(t, h)
            .map_err(ModelError::Invalid)?;
        // The clock's point, not the caller's (they agree to rounding).
        let t = self.experiment.time();
        if self.controller.is_none() {
            return Err(ModelError::Invalid("do_step before initialization".into()));
        }
        // A tick belongs to the step whose interval holds it; a tick within rounding error
        // of t + h belongs to the next step.
        let end = t + h;
        let end = end - (1e-9 * 1f64.max(end.abs())).min(1e-3 * h);
        let first_tick = self.ticks;
        let (start, dt) = (self.experiment.start, self.parameters.control_period);
        // The ticks this step would run, bounded so that no call blocks the importer for long.
        let ticks = ((end - (start + first_tick as f64 * dt)) / dt)
            .ceil()
            .max(0.0);
        if ticks > MAX_TICKS_PER_STEP as f64 {
            return Err(ModelError::Invalid(format!(
                "a communication step of {h} s runs {ticks:.0} control ticks of {dt} s, more than {MAX_TICKS_PER_STEP}: use shorter steps"
            )));
        }
        let checked = self.check_inputs();
        let targets = self.targets();
        let Some(c) = self.controller.as_mut() else {
            unreachable!("checked above");
        };
        let mut result = checked;
        let mut k = first_tick;
        let clock = Instant::now();
        #[cfg(feature = "passthrough")]
        if result.is_ok() {
            // The benchmark baseline (Cargo feature `passthrough`): no controller.
            while start + k as f64 * dt < end {
                k += 1;
            }
            self.outputs.q_star = self.inputs.q;
            self.outputs.dq_star = self.inputs.dq;
            self.outputs.tau = [0.0; 7];
            self.outputs.compute_time = clock.elapsed().as_secs_f64();
            self.ticks = k;
            self.experiment.clock.advance(h);
            return Ok(());
        }
        // `ticks` bounds the loop whatever the floating-point comparison does.
        let last = first_tick.saturating_add(ticks as u64 + 1);
        if result.is_ok() {
            while k < last && start + k as f64 * dt < end {
                match c.step(
                    start + k as f64 * dt,
                    &self.inputs.q,
                    &self.inputs.dq,
                    &targets,
                ) {
                    Ok(_) => k += 1,
                    Err(e) => {
                        result = Err(format!("the controller rejected the inputs: {e}"));
                        break;
                    }
                }
            }
        }
        match result {
            Ok(()) => {
                if k > first_tick {
                    Self::write_outputs(&mut self.outputs, c.output());
                }
                self.outputs.compute_time = clock.elapsed().as_secs_f64();
                self.ticks = k;
                self.experiment.clock.advance(h);
                Ok(())
            }
            Err(reason) => {
                // The core checks its inputs before it changes anything and the inputs are
                // held over the step, so a rejection happens at the step's first tick: no
                // tick ran, nothing changed.
                Err(ModelError::Discard(format!(
                    "{reason}; step discarded, tau holds"
                )))
            }
        }
    }

    /// After a refused step (not a discarded one): τ moves (rate limited) towards gravity compensation
    /// at the last q*. Before the first control tick the controller has no torque to hold from:
    /// τ stays at the initial output, g(q) within the limits.
    pub fn hold(&mut self) {
        if let Some(c) = self.controller.as_mut() {
            if c.state().initialized {
                self.outputs.tau.copy_from_slice(c.hold_torque());
            }
        }
    }

    /// Control ticks run since initialization ended.
    pub fn snapshot_ticks(&self) -> u64 {
        self.ticks
    }

    /// A snapshot of everything that evolves.
    pub fn snapshot(&self) -> ModelSnapshot {
        ModelSnapshot {
            experiment: self.experiment,
            ticks: self.ticks,
            parameters: self.parameters.clone(),
            inputs: self.inputs.clone(),
            // Before initialization ends the outputs are calculated from the rest when read.
            outputs: match self.controller {
                Some(_) => self.outputs.clone(),
                None => Outputs::default(),
            },
            controller: self.controller.as_ref().map(|c| c.state().clone()),
        }
    }

    /// Restores a snapshot (rebuilding the controller if the parameters differ). All or
    /// nothing: the snapshot is checked first (it may come from untrusted bytes): an experiment
    /// [`Experiment::validate`] accepts, a tick count that agrees with it, finite outputs with τ
    /// within the effort limits, and a controller state the core accepts; on any error the model
    /// is unchanged.
    pub fn restore(&mut self, s: &ModelSnapshot) -> Result<(), ModelError> {
        let bad = |what: String| Err(ModelError::Invalid(format!("snapshot: {what}")));
        if let Err(e) = s.experiment.validate() {
            return bad(e);
        }
        let (time, start) = (s.experiment.time(), s.experiment.start);
        if s.controller.is_none() {
            // Before initialization ended: parameters and inputs are anything the importer
            // set (checked when initialization ends), time and outputs are at their starts.
            if !(time == start && s.ticks == 0) {
                return bad(format!(
                    "before initialization: expected the clock at the start time and 0 control ticks, received {time} s, {start} s and {} ticks",
                    s.ticks
                ));
            }
            if s.outputs != Outputs::default() {
                return bad("outputs before initialization must be at their defaults".into());
            }
            self.controller = None;
            self.preview = None;
            self.assign(s);
            return Ok(());
        }
        let dt = s.parameters.control_period;
        if !(dt.is_finite() && dt > 0.0) {
            return bad(format!(
                "control_period must be finite and > 0, received {dt}"
            ));
        }
        // After a step [t, t + h) the ticks run are those at start + k·dt < t + h.
        let expected = (time - start) / dt;
        if s.ticks >= 1 << 53 || (s.ticks as f64 - expected).abs() > 1.0 + 1e-9 * expected {
            return bad(format!(
                "{} control ticks do not agree with time {time} since {start} at {dt} s",
                s.ticks
            ));
        }
        let o = &s.outputs;
        let reals = o.tau.iter().chain(&o.q_star).chain(&o.dq_star);
        let reals = reals.chain(&o.tool_position).chain(&o.tool_velocity);
        let reals = reals
            .chain(&o.reference_position)
            .chain(&o.reference_velocity);
        let reals = reals.chain(&o.tau_ext).chain(&o.contact_force);
        let mut reals = reals.chain([
            &o.w,
            &o.predicted_impulse,
            &o.compute_time,
            &o.effective_mass,
        ]);
        if !reals.all(|x| x.is_finite()) {
            return bad("an output is not finite".into());
        }
        let Some(state) = &s.controller else {
            unreachable!("a snapshot without a controller returned above");
        };
        let rebuild = self.controller.is_none() || self.parameters != s.parameters;
        let mut fresh = None;
        if rebuild {
            let scenario = scenario_of(&s.parameters, self.resources.as_deref())?;
            fresh = Some(
                Controller::new(scenario)
                    .map_err(|e| ModelError::Invalid(format!("snapshot: {e}")))?,
            );
        }
        let Some(c) = fresh.as_mut().or(self.controller.as_mut()) else {
            unreachable!("a controller exists or was built above");
        };
        let limits = c.torque_limits();
        let over = o.tau.iter().zip(limits).position(|(t, m)| t.abs() > *m);
        if let Some(i) = over {
            return bad(format!(
                "output tau[{}] = {} exceeds the limit {}",
                i + 1,
                o.tau[i],
                limits[i]
            ));
        }
        // The core's restore checks before it changes anything.
        c.restore(state)
            .map_err(|e| ModelError::Invalid(format!("snapshot: {e}")))?;
        if let Some(c) = fresh {
            self.controller = Some(c);
        }
        self.assign(s);
        Ok(())
    }

    fn assign(&mut self, s: &ModelSnapshot) {
        self.experiment = s.experiment;
        self.ticks = s.ticks;
        self.parameters = s.parameters.clone();
        self.inputs = s.inputs.clone();
        self.outputs = s.outputs.clone();
        self.dirty = true;
    }
}

/// The scenario `parameters` describe (the core defaults for everything else); a relative
/// `urdf` is resolved against `resources`.
fn scenario_of(p: &Parameters, resources: Option<&Path>) -> Result<Scenario, ModelError> {
    let gains = match p.gains {
        0 => GainPreset::Paper,
        1 => GainPreset::Precise,
        2 => GainPreset::Custom(ImpedanceGains {
            stiffness: p.stiffness.to_vec(),
            damping: p.damping.to_vec(),
        }),
        g => {
            return Err(ModelError::Invalid(format!(
                "gains: expected 0 (paper), 1 (precise) or 2 (custom), received {g}"
            )))
        }
    };
    let mut s = Scenario {
        control_period: p.control_period,
        urdf: urdf_of(p, resources)?,
        tool_frame: p.tool_frame.clone(),
        gains,
        ..Scenario::default()
    };
    s.preconfiguration.alpha = p.alpha;
    s.preconfiguration.beta = p.beta;
    s.preconfiguration.ramp_time = p.ramp_time;
    s.preconfiguration.measure = match p.measure {
        0 => preimpact::control::PreconfigurationMeasure::Walker,
        1 => preimpact::control::PreconfigurationMeasure::ImpactLoad,
        m => {
            return Err(ModelError::Invalid(format!(
                "preconfiguration.measure: expected 0 (walker) or 1 (impact load), received {m}"
            )))
        }
    };
    s.preconfiguration.formulation = match p.formulation {
        0 => preimpact::control::PreconfigurationFormulation::Newton,
        1 => preimpact::control::PreconfigurationFormulation::Paper,
        f => {
            return Err(ModelError::Invalid(format!(
                "preconfiguration.formulation: expected 0 (newton) or 1 (paper), received {f}"
            )))
        }
    };
    s.preconfiguration.time_constant = p.time_constant;
    s.preconfiguration.velocity_budget = p.velocity_budget;
    s.bounds.acceleration = Some(p.acceleration.to_vec());
    s.bounds.jerk = Some(p.jerk.to_vec());
    s.material.restitution = p.restitution;
    s.material.effective_duration = p.effective_duration;
    s.material.mass_exponent = p.mass_exponent;
    s.material.speed_exponent = p.speed_exponent;
    s.material.reference_mass = p.reference_mass;
    s.material.reference_speed = p.reference_speed;
    s.material.friction = p.friction;
    s.observer.gain = p.observer_gain;
    s.contact_offset = p.contact_offset;
    s.planner.pre_impact_height = p.pre_impact_height;
    s.planner.contact_force_threshold = p.contact_threshold;
    s.planner.contact_detection = match p.contact_detection {
        0 => preimpact::plan::ContactDetection::Force,
        1 => preimpact::plan::ContactDetection::Band,
        2 => preimpact::plan::ContactDetection::Either,
        d => {
            return Err(ModelError::Invalid(format!(
                "contact.detection: expected 0 (force), 1 (band) or 2 (either), received {d}"
            )))
        }
    };
    s.damping_discretization = match p.damping_discretization {
        0 => preimpact::control::DampingDiscretization::Explicit,
        1 => preimpact::control::DampingDiscretization::Implicit,
        d => {
            return Err(ModelError::Invalid(format!(
                "gains.damping_discretization: expected 0 (explicit) or 1 (implicit), received {d}"
            )))
        }
    };
    if p.payload_mass != 0.0 || p.payload_com != [0.0; 3] {
        s.payload = Some(PayloadSpec {
            mass: p.payload_mass,
            com: p.payload_com,
            inertia: [[0.0; 3]; 3],
        });
    }
    Ok(s)
}

/// The URDF to load, `None` for the one built into the binary: the default `urdf` parameter
/// (`panda.urdf`, shipped in `resources/`) falls back to the built-in copy of the same file when
/// the importer passed no usable resources directory (NULL, not a local `file:` URI, or a
/// directory without it); any other `urdf` must exist.
fn urdf_of(p: &Parameters, resources: Option<&Path>) -> Result<Option<PathBuf>, ModelError> {
    let shipped = matches!(Vr::Urdf.variable().kind, Kind::String(Some(u)) if u == p.urdf);
    let found = resources.is_some_and(|dir| dir.join(&p.urdf).is_file());
    if shipped && !found {
        return Ok(None);
    }
    urdf_path_of(p, resources).map(Some)
}

/// The robot description the `urdf` parameter names: relative paths are resolved against
/// the FMU's resources directory.
fn urdf_path_of(parameters: &Parameters, resources: Option<&Path>) -> Result<PathBuf, ModelError> {
    let urdf = Path::new(&parameters.urdf);
    if parameters.urdf.is_empty() {
        return Err(ModelError::Invalid(
            "urdf: expected a path, received an empty string".into(),
        ));
    }
    if urdf.is_absolute() {
        return Ok(urdf.to_path_buf());
    }
    match resources {
        Some(dir) => Ok(dir.join(urdf)),
        None => Err(ModelError::Invalid(format!(
            "urdf: the relative path {:?} needs the FMU's resources directory, which the importer did not pass (give an absolute path instead)",
            parameters.urdf
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::description::model_description_fmi2;
    use crate::variables::COUNT;

    fn ready() -> ModelInstance {
        let mut m = ModelInstance::new(Some(crate::tests::resources()));
        m.exit_initialization()
            .expect("default parameters are valid");
        m
    }

    fn outputs_bits(m: &mut ModelInstance) -> Vec<u64> {
        VARIABLES
            .iter()
            .filter(|v| {
                v.causality == Causality::Output
                    && !crate::variables::NOT_REPRODUCIBLE.contains(&v.vr)
            })
            .map(|v| match v.kind {
                Kind::Real(_) => m.get_real(v.vr as u32).unwrap().to_bits(),
                _ => m.get_integer(v.vr as u32).unwrap() as u64,
            })
            .collect()
    }

    #[test]
    fn every_xml_variable_is_dispatched_with_its_type_and_nothing_else_is() {
        let xml = model_description_fmi2("2026-01-01T00:00:00Z");
        let vars = crate::description::tests::parse_variables(&xml);
        let mut m = ModelInstance::new(Some(crate::tests::resources()));
        for (vr, ty, name) in &vars {
            let (r, i, b) = (
                m.get_real(*vr).is_ok(),
                m.get_integer(*vr).is_ok(),
                m.get_boolean(*vr).is_ok(),
            );
            let expect = (ty == "Real", ty == "Integer", ty == "Boolean");
            assert_eq!((r, i, b), expect, "{name}");
        }
        // The reverse: whatever the dispatch accepts is in the XML with that type.
        for vr in 0..COUNT + 100 {
            for (ty, ok) in [
                ("Real", m.get_real(vr).is_ok()),
                ("Integer", m.get_integer(vr).is_ok()),
                ("Boolean", m.get_boolean(vr).is_ok()),
            ] {
                if ok {
                    assert!(
                        vars.iter().any(|(v, t, _)| *v == vr && t == ty),
                        "vr {vr} {ty}"
                    );
                }
            }
        }
        assert_eq!(
            m.get_real(COUNT),
            Err(ModelError::UnknownValueReference(COUNT))
        );
    }

    #[test]
    fn start_values_are_those_of_the_table() {
        let mut m = ModelInstance::new(Some(crate::tests::resources()));
        for v in VARIABLES {
            match v.kind {
                Kind::Real(Some(s)) => assert_eq!(m.get_real(v.vr as u32), Ok(s), "{}", v.name),
                Kind::Integer(Some(s)) => {
                    assert_eq!(m.get_integer(v.vr as u32), Ok(s), "{}", v.name)
                }
                Kind::Boolean(Some(s)) => {
                    assert_eq!(m.get_boolean(v.vr as u32), Ok(s), "{}", v.name)
                }
                _ => {}
            }
        }
    }

    #[test]
    fn set_respects_causality_type_and_phase() {
        let mut m = ModelInstance::new(Some(crate::tests::resources()));
        assert!(m.set_real(Vr::Alpha as u32, 0.5).is_ok());
        assert!(m.set_real(Vr::Q3 as u32, 0.1).is_ok());
        assert!(matches!(
            m.set_real(Vr::Tau1 as u32, 1.0),
            Err(ModelError::NotSettable { name: "tau[1]", .. })
        ));
        assert!(matches!(
            m.set_real(Vr::Time as u32, 1.0),
            Err(ModelError::NotSettable { .. })
        ));
        assert!(matches!(
            m.set_real(Vr::ImpactRequest as u32, 1.0),
            Err(ModelError::WrongType {
                actual: "Integer",
                ..
            })
        ));
        assert!(m.set_boolean(Vr::Preconfigure as u32, true).is_ok());
        m.exit_initialization().unwrap();
        assert!(matches!(
            m.set_real(Vr::Alpha as u32, 0.7),
            Err(ModelError::NotSettable { name: "alpha", .. })
        ));
        assert_eq!(m.get_real(Vr::Alpha as u32), Ok(0.5));
        assert!(m.set_integer(Vr::ImpactRequest as u32, 1).is_ok());
    }

    #[test]
    fn bad_parameters_fail_initialization_with_the_reason() {
        let mut m = ModelInstance::new(Some(crate::tests::resources()));
        m.set_integer(Vr::Gains as u32, 7).unwrap();
        let e = m.exit_initialization().unwrap_err();
        assert!(e.to_string().contains("received 7"), "{e}");
        let mut m = ModelInstance::new(Some(crate::tests::resources()));
        m.set_real(Vr::ControlPeriod as u32, -1.0).unwrap();
        assert!(m.exit_initialization().is_err());
        assert!(!m.initialized());
    }

    fn tau(m: &mut ModelInstance) -> Vec<f64> {
        (0..7)
            .map(|i| m.get_real(Vr::Tau1 as u32 + i).unwrap())
            .collect()
    }

    #[test]
    fn initial_outputs_are_gravity_compensation_at_the_inputs() {
        let mut m = ready();
        let model = preimpact::sample_models::panda();
        let mut data = preimpact::Data::new(&model);
        let q = crate::variables::READY_POSE;
        preimpact::algorithm::compute_mass_and_gravity(&model, &mut data, &q).unwrap();
        for (i, t) in tau(&mut m).iter().enumerate() {
            assert!((t - data.gravity_torque[i]).abs() < 1e-12, "tau[{}]", i + 1);
        }
        assert_eq!(m.get_real(Vr::QStar4 as u32), Ok(q[3]));
        assert!(m.get_real(Vr::ToolPosition3 as u32).unwrap() > 0.1);
        assert!(m.get_real(Vr::W as u32).unwrap() > 0.0);
        // Non-finite inputs at the end of initialization are refused with the reason.
        let mut bad = ModelInstance::new(Some(crate::tests::resources()));
        bad.set_real(Vr::Q2 as u32, f64::NAN).unwrap();
        let e = bad.exit_initialization().unwrap_err().to_string();
        assert!(e.contains("inputs at the end of initialization"), "{e}");
    }

    #[test]
    fn the_urdf_parameter_is_resolved_against_the_resources() {
        let mut m = ModelInstance::new(Some(crate::tests::resources()));
        assert_eq!(m.get_string(Vr::Urdf as u32), Ok("panda.urdf"));
        assert_eq!(
            m.urdf_path().unwrap(),
            crate::tests::resources().join("panda.urdf")
        );
        m.set_string(Vr::Urdf as u32, "missing.urdf").unwrap();
        let e = m.exit_initialization().unwrap_err().to_string();
        assert!(e.contains("missing.urdf"), "{e}");
        // Issue 9, item 10: without resources the shipped urdf is the built-in copy...
        for resources in [None, Some(PathBuf::from("/nonexistent/resources"))] {
            let mut m = ModelInstance::new(resources);
            m.exit_initialization().unwrap();
            assert_eq!(tau(&mut m), {
                let mut r = ready();
                tau(&mut r)
            });
        }
        // ...but another relative urdf needs them.
        let mut m = ModelInstance::new(None);
        m.set_string(Vr::Urdf as u32, "other.urdf").unwrap();
        let e = m.exit_initialization().unwrap_err().to_string();
        assert!(e.contains("resources directory"), "{e}");
        let absolute = crate::tests::resources().join("panda.urdf");
        m.set_string(Vr::Urdf as u32, absolute.to_str().unwrap())
            .unwrap();
        m.exit_initialization().unwrap();
        assert!(matches!(
            m.set_string(Vr::Urdf as u32, "other.urdf"),
            Err(ModelError::NotSettable { name: "urdf", .. })
        ));
        m.set_string(Vr::Urdf as u32, "").unwrap_err();
    }

    #[test]
    fn custom_gains_act_and_bad_ones_are_refused() {
        let run = |gains: i32, kp1: f64| {
            let mut m = ModelInstance::new(Some(crate::tests::resources()));
            m.set_integer(Vr::Gains as u32, gains).unwrap();
            m.set_real(Vr::Stiffness1 as u32, kp1).unwrap();
            m.exit_initialization()?;
            // Joint 1 held 0.02 rad away from where it started (0.3 s, past the rate limit's
            // transient): the stiffness shows in τ₁.
            m.set_real(Vr::Q1 as u32, 0.02).unwrap();
            m.do_step(0.0, 0.001)?;
            m.set_real(Vr::Q1 as u32, 0.0).unwrap();
            m.do_step(0.001, 0.3)?;
            Ok::<f64, ModelError>(m.get_real(Vr::Tau1 as u32).unwrap())
        };
        let precise = run(1, 1.0).unwrap();
        let custom_same = run(2, crate::variables::PRECISE_STIFFNESS[0]).unwrap();
        assert_eq!(
            precise, custom_same,
            "custom = precise with the start values"
        );
        let soft = run(2, 10.0).unwrap();
        assert!(soft.abs() < precise.abs(), "{soft} vs {precise}");
        let e = run(2, -1.0).unwrap_err().to_string();
        assert!(e.contains("gains"), "{e}");
    }

    #[test]
    fn a_step_produces_finite_torques_and_advances_time() {
        let mut m = ready();
        m.do_step(0.0, 0.001).unwrap();
        let tau: Vec<f64> = (0..7)
            .map(|i| m.get_real(Vr::Tau1 as u32 + i).unwrap())
            .collect();
        assert!(tau.iter().all(|t| t.is_finite()));
        assert!(
            tau.iter().any(|t| *t != 0.0),
            "gravity compensation is not zero"
        );
        assert_eq!(m.get_real(Vr::Time as u32), Ok(0.001));
        assert!(m.get_real(Vr::ToolPosition3 as u32).unwrap() > 0.0);
        // A multiple of the period runs several control steps.
        m.do_step(0.001, 0.005).unwrap();
        assert_eq!(m.get_real(Vr::Time as u32), Ok(0.006));
        assert_eq!(m.snapshot_ticks(), 6);
        // Any step: the ticks in [t, t + h) run, here those at 0.006 and 0.007.
        m.do_step(0.006, 0.0015).unwrap();
        assert_eq!(m.snapshot_ticks(), 8);
        m.do_step(0.0075, 0.0004).unwrap();
        assert_eq!(m.snapshot_ticks(), 8, "no tick in [0.0075, 0.0079)");
        assert!(m.do_step(0.0079, -0.001).is_err());
        let e = m.do_step(0.0079, 1e300).unwrap_err().to_string();
        assert!(e.contains("use shorter steps"), "{e}");
        assert_eq!(m.snapshot_ticks(), 8, "a refused step runs nothing");
        assert!(m.do_step(0.0079, f64::INFINITY).is_err());
    }

    #[test]
    fn non_finite_or_out_of_range_inputs_discard_with_the_hold_torque() {
        let mut m = ready();
        m.do_step(0.0, 0.001).unwrap();
        let before = m.get_real(Vr::Tau2 as u32).unwrap();
        m.set_real(Vr::Dq4 as u32, f64::NAN).unwrap();
        match m.do_step(0.001, 0.001) {
            Err(ModelError::Discard(msg)) => assert!(msg.contains("dq[4]"), "{msg}"),
            other => panic!("{other:?}"),
        }
        let held = m.get_real(Vr::Tau2 as u32).unwrap();
        assert_eq!(
            held.to_bits(),
            before.to_bits(),
            "a discard changes nothing"
        );
        assert_eq!(m.get_real(Vr::Time as u32), Ok(0.001), "time stays");
        m.set_real(Vr::Dq4 as u32, 0.0).unwrap();
        m.set_integer(Vr::ImpactRepetitions as u32, 0).unwrap();
        assert!(matches!(
            m.do_step(0.001, 0.001),
            Err(ModelError::Discard(_))
        ));
        m.set_integer(Vr::ImpactRepetitions as u32, 1).unwrap();
        m.set_real(Vr::ImpactForce as u32, -1.0).unwrap();
        assert!(matches!(
            m.do_step(0.001, 0.001),
            Err(ModelError::Discard(_))
        ));
        m.set_real(Vr::ImpactForce as u32, 20.0).unwrap();
        m.do_step(0.001, 0.001).unwrap();
    }

    #[test]
    fn a_discarded_first_step_keeps_the_initial_gravity_compensation() {
        let mut m = ready();
        let initial: Vec<f64> = (0..7)
            .map(|i| m.get_real(Vr::Tau1 as u32 + i).unwrap())
            .collect();
        assert!(
            initial[3].abs() > 1.0,
            "g(q) loads joint 4 at the ready pose"
        );
        m.set_real(Vr::Q1 as u32, f64::NAN).unwrap();
        assert!(matches!(m.do_step(0.0, 0.001), Err(ModelError::Discard(_))));
        let held: Vec<f64> = (0..7)
            .map(|i| m.get_real(Vr::Tau1 as u32 + i).unwrap())
            .collect();
        assert_eq!(held, initial, "no tick ran: tau stays g(q)");
        m.set_real(Vr::Q1 as u32, 0.0).unwrap();
        m.do_step(0.0, 0.001).unwrap();
        let first = m.get_real(Vr::Tau4 as u32).unwrap();
        assert!(
            (first - initial[3]).abs() < 1.0,
            "the first tick starts from g(q)"
        );
    }

    /// A snapshot after 20 steps as JSON, `edit` applied, restored into `m`.
    fn restore_edited(
        m: &mut ModelInstance,
        edit: impl FnOnce(&mut serde_json::Value),
    ) -> Result<(), ModelError> {
        let mut v = m.snapshot().to_value().unwrap();
        edit(&mut v);
        let snap = ModelSnapshot::from_value(v)?;
        m.restore(&snap)
    }

    #[test]
    fn tampered_snapshots_are_refused_and_change_nothing() {
        let mut m = ready();
        m.set_integer(Vr::ImpactRequest as u32, 1).unwrap();
        for k in 0..20 {
            m.do_step(k as f64 * 0.001, 0.001).unwrap();
        }
        let before = m.snapshot();
        type Edit = Box<dyn FnOnce(&mut serde_json::Value)>;
        let cases: Vec<(&str, Edit)> = vec![
            (
                "output tau[1]",
                Box::new(|v| v["outputs"]["tau"][0] = 1e300.into()),
            ),
            (
                "output tau[5] = 12.5",
                Box::new(|v| v["outputs"]["tau"][4] = 12.5.into()),
            ),
            (
                "controller tau",
                Box::new(|v| v["controller"]["tau"][1] = (-1e300).into()),
            ),
            ("ticks", Box::new(|v| v["ticks"] = u64::MAX.into())),
            (
                "ticks and start",
                Box::new(|v| {
                    v["ticks"] = u64::MAX.into();
                    v["experiment"]["start"] = (-(u64::MAX as f64) * 0.001).into();
                }),
            ),
            (
                "time before start",
                Box::new(|v| v["experiment"]["clock"]["base"] = (-1.0).into()),
            ),
            (
                "stop before start",
                Box::new(|v| v["experiment"]["stop"] = (-1.0).into()),
            ),
            (
                "control period",
                Box::new(|v| v["parameters"]["control_period"] = 0.0.into()),
            ),
            (
                "planner duration",
                Box::new(|v| {
                    v["controller"]["planner"]["segment"]["timing"]["duration"] = (-1.0).into()
                }),
            ),
            (
                "planner settings",
                Box::new(|v| {
                    v["controller"]["planner"]["settings"]["min_approach_speed"] = 10.0.into()
                }),
            ),
            (
                "planner rotation",
                Box::new(|v| {
                    v["controller"]["planner"]["segment"]["end"]["rotation"][0] = 3.0.into()
                }),
            ),
            (
                "beta ramp",
                Box::new(|v| v["controller"]["beta_ramp"][0] = 1e308.into()),
            ),
            (
                "w_ref",
                Box::new(|v| v["controller"]["w_ref"] = (-1.0).into()),
            ),
            (
                "urdf /dev/zero",
                Box::new(|v| v["parameters"]["urdf"] = "/dev/zero".into()),
            ),
            (
                "urdf a directory",
                Box::new(|v| v["parameters"]["urdf"] = "/".into()),
            ),
        ];
        for (what, edit) in cases {
            let result = restore_edited(&mut m, edit);
            assert!(
                matches!(result, Err(ModelError::Invalid(_))),
                "{what}: {result:?}"
            );
            assert_eq!(m.snapshot(), before, "{what}: the model changed");
        }
        m.do_step(0.02, 0.001).unwrap();
    }

    #[test]
    fn snapshots_restore_outputs_bit_for_bit_also_through_json() {
        let mut m = ready();
        m.set_boolean(Vr::Preconfigure as u32, true).unwrap();
        m.set_integer(Vr::ImpactRequest as u32, 1).unwrap();
        for k in 0..20 {
            m.do_step(k as f64 * 0.001, 0.001).unwrap();
        }
        let snap = m.snapshot();
        let json = snap.to_json().unwrap();
        assert_eq!(ModelSnapshot::from_json(&json).unwrap(), snap);
        let run = |m: &mut ModelInstance| {
            for k in 20..40 {
                m.do_step(k as f64 * 0.001, 0.001).unwrap();
            }
            outputs_bits(m)
        };
        let reference = run(&mut m);
        m.restore(&snap).unwrap();
        assert_eq!(run(&mut m), reference);
        let mut fresh = ModelInstance::new(Some(crate::tests::resources()));
        fresh
            .restore(&ModelSnapshot::from_json(&json).unwrap())
            .unwrap();
        assert_eq!(run(&mut fresh), reference);
    }

    #[test]
    fn the_untouched_controller_state_round_trips() {
        let m = ready();
        let snap = m.snapshot();
        assert!(snap.controller.is_some());
        let back = ModelSnapshot::from_json(&snap.to_json().unwrap()).unwrap();
        assert_eq!(back, snap);
        assert!(ModelSnapshot::from_json(b"{}").is_err());
        assert!(ModelSnapshot::from_json(b"not json").is_err());
    }
}
