//! A scenario: everything a [`super::Controller`] is built from, as JSON (serde). Unknown fields
//! are errors; every field has a documented default, so `{}` is a valid scenario.

use super::{DampingDiscretization, ImpedanceGains, ObserverSettings};
use crate::hqp::HqpSettings;
use crate::impact::ImpactMaterial;
use crate::plan::PlannerSettings;
use crate::tasks::VelocityBoundSettings;
use crate::{check, Error, Payload};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The controller's whole configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Control period Δt \[s\]: q* integrates q̇* over it, the rate limiter uses it. Default 0.001 (1 kHz, the paper's).
    pub control_period: f64,
    /// URDF to load; `null` (default) is the bundled `models/panda.urdf`.
    pub urdf: Option<PathBuf>,
    /// Tool frame: its origin is the contact point and its Jacobian enters CLIK and w. Default `panda_hand_tcp`.
    pub tool_frame: String,
    /// The contact point in the tool frame \[m\]: where the tool (or the payload it holds) touches
    /// the surface, e.g. the face of a rotor held at the TCP. The controller works at this point:
    /// Ω (eq. 11) and the impulse (eq. 10), CLIK (eq. 4), w (eq. 12) and the contact force
    /// estimate; an impact target is where this point meets the surface. Default the tool frame's
    /// origin. For an offset along the impact normal Ω's normal component n̂ᵀΩn̂ equals the
    /// origin's (the rotational part of the point's velocity, ω × r, is normal to n̂).
    pub contact_offset: [f64; 3],
    /// Payload held by the tool frame (the paper's rotors: 0.75 kg, 1.5 kg), its COM in the tool
    /// frame (independent of `contact_offset`). Default none.
    pub payload: Option<PayloadSpec>,
    /// Joint impedance gains of eq. 5. Default `precise`.
    pub gains: GainPreset,
    /// How eq. 5's damping is sampled: `explicit` (default, the measured q̇) or `implicit` (the q̇
    /// the period ends with, stable at any Δt; [`DampingDiscretization`]).
    pub damping_discretization: DampingDiscretization,
    /// CLIK task (level 1, eq. 4).
    pub clik: ClikSettings,
    /// Pre-impact reconfiguration (level 2, eq. 16–17).
    pub preconfiguration: PreconfigurationSettings,
    /// Weight of the joint-velocity damping task at level 2 (least-norm tie-break). Default 1e-6.
    pub damping: f64,
    /// Joint position/velocity limits as q̇ bounds.
    pub bounds: VelocityBoundSettings,
    /// Optional Cartesian velocity limits of the tool, as general rows at every level. Default
    /// Franka's 1.7 m/s and 2.5 rad/s.
    pub cartesian_limits: Option<CartesianLimits>,
    /// Restitution and force⇄impulse map of the surface. Default wood (e = 0.22).
    pub material: ImpactMaterial,
    /// Impact-sequence timing and geometry, and how contact is detected.
    pub planner: PlannerSettings,
    /// The external-torque observer that estimates the contact force.
    pub observer: ObserverSettings,
    /// HQP solver settings.
    pub hqp: HqpSettings,
    /// Torque saturation and rate limits.
    pub torque: TorqueSettings,
    /// If the measured q is farther than this from q* in any joint \[rad\], q* is reset to q (after
    /// a collision or a stall) rather than pulling with a large spring. Default 0.3.
    pub max_tracking_error: f64,
    /// Impacts to request at given times (used by `preimpact simulate`/experiments; the FMU and
    /// the bridge request impacts through their inputs instead). Default none.
    pub schedule: Vec<ScheduledImpact>,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            control_period: 0.001,
            urdf: None,
            tool_frame: crate::sample_models::PANDA_TCP.to_owned(),
            contact_offset: [0.0; 3],
            payload: None,
            gains: GainPreset::Precise,
            damping_discretization: DampingDiscretization::Explicit,
            clik: ClikSettings::default(),
            preconfiguration: PreconfigurationSettings::default(),
            damping: 1e-6,
            bounds: VelocityBoundSettings::default(),
            cartesian_limits: Some(CartesianLimits::default()),
            material: ImpactMaterial::wood(),
            planner: PlannerSettings::default(),
            observer: ObserverSettings::default(),
            hqp: HqpSettings::default(),
            torque: TorqueSettings::default(),
            max_tracking_error: 0.3,
            schedule: Vec::new(),
        }
    }
}

/// A payload in the tool frame's axes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadSpec {
    /// Mass \[kg\].
    pub mass: f64,
    /// Centre of mass in the tool frame \[m\]. Default the origin.
    #[serde(default)]
    pub com: [f64; 3],
    /// Inertia about the centre of mass, tool-frame axes [kg·m²]. Default zero (point mass).
    #[serde(default)]
    pub inertia: [[f64; 3]; 3],
}

impl From<&PayloadSpec> for Payload {
    fn from(p: &PayloadSpec) -> Self {
        Payload {
            mass: p.mass,
            com: Vector3::from(p.com),
            inertia_com: Matrix3::from_fn(|r, c| p.inertia[r][c]),
        }
    }
}

/// Which impedance gains eq. 5 uses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum GainPreset {
    /// The paper's `K_p = 10 I`, `K_d = 2 I` ([`ImpedanceGains::paper`]).
    Paper,
    /// Franka's example gains, precise in simulation ([`ImpedanceGains::precise`]).
    Precise,
    /// Given per joint.
    Custom(ImpedanceGains),
}

impl GainPreset {
    /// The gains for a model of `n` joints.
    pub fn gains(&self, n: usize) -> Result<ImpedanceGains, Error> {
        let g = match self {
            GainPreset::Paper => ImpedanceGains::paper(),
            GainPreset::Precise => ImpedanceGains::precise(),
            GainPreset::Custom(g) => g.clone(),
        };
        check::size("gains.stiffness", g.stiffness.len(), n)?;
        check::size("gains.damping", g.damping.len(), n)?;
        for &v in g.stiffness.iter().chain(&g.damping) {
            check::non_negative("gains", v)?;
        }
        Ok(g)
    }
}

/// Level 1, eq. 4.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClikSettings {
    /// Diagonal of K_p, linear x, y, z then angular [1/s]. Default (20, 20, 20, 10, 10, 10).
    pub gains: [f64; 6],
    /// Which pose x enters the error `e = x_d − x` of eq. 4. Default `reference`
    /// ([`ClikErrorFrom`] says why).
    pub error_from: ClikErrorFrom,
}

impl Default for ClikSettings {
    fn default() -> Self {
        Self {
            gains: [20.0, 20.0, 20.0, 10.0, 10.0, 10.0],
            error_from: ClikErrorFrom::Reference,
        }
    }
}

/// The pose x of eq. 4's error `e = x_d − x`. The Jacobian is J(q*) either way: the HQP's
/// variable is q̇*, and q* is its integral.
///
/// The default is `reference`, the textbook closed-loop inverse kinematics (Siciliano): eq. 4
/// here produces q* for the joint impedance (eq. 5), and its error at x(q*) corrects the drift of
/// integrating q̇* into q*. q* is then a function of the plan alone: no noise from the measured
/// q, one feedback loop (eq. 5 closes the loop on q), and a surface that stops the tool does not
/// feed back into q* (with `measured` the error grows for as long as the tool is held, and the
/// CLIK pushes q* into the surface until contact ends the press or `max_tracking_error` resets
/// q*). `measured` is the paper's literal x: a second, Cartesian loop around eq. 5 that also
/// removes eq. 5's steady tracking error. In the built-in simulator (one 20 N impact from the
/// ready pose, 6 s) the two give 17.63 and 17.64 N peak force, no resyncs, and 0.44 and 0.12 mm
/// tool tracking RMS.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClikErrorFrom {
    /// x = x(q*), the pose of the integrated reference.
    Reference,
    /// x = x(q), the measured tool pose.
    Measured,
}

/// Level 2: `β · eq. 16 + α · eq. 17`, with β switched on and off by a smooth ramp.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreconfigurationSettings {
    /// Weight α of the mid-range task (eq. 17). Default 1 (the paper's).
    pub alpha: f64,
    /// Weight β of the impact-measure task (eq. 16) when active. Default 0.7 (the paper's).
    pub beta: f64,
    /// Time over which β ramps between 0 and its value (smoothstep, no torque jump) \[s\]. Default 1.
    pub ramp_time: f64,
    /// Whether the pre-configuration is active from the start (the FMU/bridge input overrides
    /// it). Default false.
    pub active: bool,
    /// Time at which it switches on, if any (the paper's t_m). Default none.
    pub activate_at: Option<f64>,
    /// `paper` only: the Δt of eq. 14–17, how far ahead the linearised w and q are evaluated
    /// \[s\]. The paper's literal choice is the control period, which makes both tasks ask for q̇
    /// of order 1/Δt so that level 2 always saturates the velocity bounds (bang-bang null-space
    /// motion); the default 1 s asks for about one mid-range-error per second instead (eq. 16
    /// still runs on the bounds: [`PreconfigurationFormulation::Paper`]).
    pub horizon: f64,
    /// Divide w and ∇w by w when the pre-configuration switches on (or at the first step), so
    /// that β weighs a dimensionless, relative improvement (w of the Panda is ~1e-3 in SI units,
    /// which would make β = 0.7 negligible next to α = 1; w at the first step would make the
    /// weight depend on the start pose: w is 8 times larger 0.37 m above the table than at it).
    /// Default true.
    pub normalize_measure: bool,
    /// Which measure level 2 improves with weight β. Default `walker` (the paper's eq. 16).
    pub measure: PreconfigurationMeasure,
    /// How level 2 moves towards its optimum. Default `newton` ([`PreconfigurationFormulation`]).
    pub formulation: PreconfigurationFormulation,
    /// `newton` only: the time constant T with which level 2 closes the last stretch to its
    /// optimum \[s\]: the request is the Newton step over T, so the approach is exponential and
    /// decelerates at about `velocity_budget`·v̄/T. Default 0.5.
    pub time_constant: f64,
    /// `newton` only: the fraction of its velocity bound (`bounds.velocity_scale` × the URDF
    /// limit) that the fastest joint may reach in the null-space motion, in (0, 1]. Default 0.25.
    pub velocity_budget: f64,
}

/// How level 2 reaches the optimum of β · eq. 16 + α · eq. 17 (both have the same optimum:
/// [`mod@crate::tasks::newton_step`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PreconfigurationFormulation {
    /// A Newton step on the level-2 potential along its projected gradient, closed with
    /// `time_constant` under `velocity_budget` ([`mod@crate::tasks::newton_step`]): smooth, and
    /// at rest at the optimum. Beyond the paper.
    Newton,
    /// Eq. 16 and eq. 17 as the paper writes them, with `horizon` as their Δt: eq. 16 asks w to
    /// double every `horizon`, so the null-space motion runs on the velocity bounds until the
    /// gradient turns, then stops within a few periods (only the acceleration and jerk bounds
    /// shape that stop).
    Paper,
}

/// The measure of level 2's pre-configuration task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PreconfigurationMeasure {
    /// Walker's dynamic impact measure w, maximised (eq. 12, 16): the paper's.
    Walker,
    /// The limit-weighted joint torque per newton along the impact normal,
    /// `½ Σ ((J_vᵀ n̂)_i / τ_max,i)²`, minimised ([`mod@crate::tasks::impact_load`]; beyond the paper).
    ImpactLoad,
}

impl Default for PreconfigurationSettings {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 0.7,
            ramp_time: 1.0,
            active: false,
            activate_at: None,
            horizon: 1.0,
            normalize_measure: true,
            measure: PreconfigurationMeasure::Walker,
            formulation: PreconfigurationFormulation::Newton,
            time_constant: 0.5,
            velocity_budget: 0.25,
        }
    }
}

/// Tool velocity limits, enforced per world axis as `−v ≤ J q̇ ≤ v`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartesianLimits {
    /// Linear [m/s]. Default 1.7 (Franka).
    pub linear: f64,
    /// Angular [rad/s]. Default 2.5 (Franka).
    pub angular: f64,
}

impl Default for CartesianLimits {
    fn default() -> Self {
        Self {
            linear: 1.7,
            angular: 2.5,
        }
    }
}

/// Torque output limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TorqueSettings {
    /// Rate limit [N·m/s]. Default 1000 (Panda).
    pub rate_limit: f64,
    /// Saturation per joint [N·m]; default the URDF effort limits.
    pub max: Option<Vec<f64>>,
}

impl Default for TorqueSettings {
    fn default() -> Self {
        Self {
            rate_limit: 1000.0,
            max: None,
        }
    }
}

/// An impact requested at a given time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledImpact {
    /// Request time \[s\].
    pub t: f64,
    /// Impact point \[m\].
    pub position: [f64; 3],
    /// Outward surface normal. Default +z.
    #[serde(default = "up")]
    pub normal: [f64; 3],
    /// Desired peak force \[N\].
    pub force: f64,
    /// Number of impacts. Default 1.
    #[serde(default = "one")]
    pub repetitions: u32,
}

fn up() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

fn one() -> u32 {
    1
}

impl Scenario {
    /// Parses JSON text; errors say which field is wrong.
    pub fn from_json(text: &str) -> Result<Scenario, Error> {
        let s: Scenario = serde_json::from_str(text)
            .map_err(|e| Error::InvalidProblem(format!("scenario: {e}")))?;
        s.validate()?;
        Ok(s)
    }

    /// Reads a JSON file; a relative `urdf` path is taken relative to the file's folder.
    pub fn from_file(path: &Path) -> Result<Scenario, Error> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::InvalidProblem(format!("scenario '{}': {e}", path.display())))?;
        let mut s = Self::from_json(&text).map_err(|e| match e {
            Error::InvalidProblem(m) => Error::InvalidProblem(format!("{}: {m}", path.display())),
            other => other,
        })?;
        if let (Some(u), Some(dir)) = (&s.urdf, path.parent()) {
            if u.is_relative() {
                s.urdf = Some(dir.join(u));
            }
        }
        Ok(s)
    }

    /// Checks the domain of every number.
    pub fn validate(&self) -> Result<(), Error> {
        let positive = [
            ("control_period", self.control_period),
            (
                "preconfiguration.ramp_time",
                self.preconfiguration.ramp_time,
            ),
            ("preconfiguration.horizon", self.preconfiguration.horizon),
            (
                "preconfiguration.time_constant",
                self.preconfiguration.time_constant,
            ),
            (
                "preconfiguration.velocity_budget",
                self.preconfiguration.velocity_budget,
            ),
            ("torque.rate_limit", self.torque.rate_limit),
            ("max_tracking_error", self.max_tracking_error),
        ];
        for (what, v) in positive {
            check::positive(what, v)?;
        }
        let non_negative = [
            ("preconfiguration.alpha", self.preconfiguration.alpha),
            ("preconfiguration.beta", self.preconfiguration.beta),
            ("damping", self.damping),
        ];
        for (what, v) in non_negative {
            check::non_negative(what, v)?;
        }
        self.bounds.validate(None)?;
        let budget = self.preconfiguration.velocity_budget;
        check::within(
            "preconfiguration.velocity_budget",
            budget,
            budget <= 1.0,
            "≤ 1",
        )?;
        for &g in &self.clik.gains {
            check::non_negative("clik.gains", g)?;
        }
        if let Some(c) = &self.cartesian_limits {
            check::positive("cartesian_limits.linear", c.linear)?;
            check::positive("cartesian_limits.angular", c.angular)?;
        }
        if let Some(p) = &self.payload {
            check::non_negative("payload.mass", p.mass)?;
            check::finite("payload.com", &p.com)?;
            check::finite("payload.inertia", p.inertia.as_flattened())?;
        }
        for (i, s) in self.schedule.iter().enumerate() {
            let finite = s.position.iter().chain(&s.normal).all(|v| v.is_finite());
            if !(finite && s.t.is_finite() && s.force.is_finite() && s.force >= 0.0) {
                return Err(Error::InvalidProblem(format!(
                    "schedule[{i}]: finite values and force ≥ 0 required"
                )));
            }
            if s.normal.iter().map(|v| v * v).sum::<f64>() < 1e-12 {
                return Err(Error::InvalidProblem(format!(
                    "schedule[{i}].normal must be non-zero"
                )));
            }
        }
        self.material.validate()?;
        self.planner.validate()?;
        self.observer.validate(self.control_period)?;
        self.hqp.validate()?;
        Ok(())
    }
}
