//! The paper's controller (Fig. 2): HQP (eq. 1) with CLIK (eq. 4) at level 1 and the
//! pre-impact reconfiguration β·(eq. 16) + α·(eq. 17) at level 2 (by default reached by a Newton
//! step, [`mod@crate::tasks::newton_step`]), every level within the position, velocity,
//! acceleration and jerk bounds ([`mod@crate::tasks::limits`]), q̇* integrated into q*, and the
//! joint impedance law (eq. 5).

use super::{
    contact_force_estimate, ClikErrorFrom, DampingDiscretization, ImpedanceGains,
    ImplicitDampingWorkspace, MomentumObserver, ObserverState, PreconfigurationFormulation,
    PreconfigurationMeasure, Scenario, TorqueLimiter,
};
use crate::algorithm::{compute_mass_and_gravity, frame_jacobian, frame_placement};
use crate::hqp::{DenseHqp, HqpProblem, LevelStatus, WorkingSets};
use crate::impact::{
    approach_speed_for_impulse, compute_contact_terms, impact_measure, normal_effective_mass,
    ContactWorkspace, MeasureStatus, MeasureWorkspace,
};
use crate::plan::{ImpactCounts, ImpactRequest, Phase, Planner, Reference, ToolState};
use crate::spatial::Se3;
use crate::tasks::newton_step::{
    budget_speed, midrange_curvature, newton_speed, potential_gradient, project_onto_null_space,
    write_velocity_rows,
};
use crate::tasks::{
    impact_load, motion_bounds_into, pose_error, write_clik_rows, write_damping_rows,
    write_impact_load_rows, write_impact_measure_rows, write_midrange_rows, ClikTerms,
    ImpactLoadWorkspace, PreviousMotion,
};
use crate::{check, sample_models, Data, Error, Model, Payload};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix6xX, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// The runtime inputs besides the robot state: where and how hard to hit, and whether to
/// pre-configure. The FMU's impact inputs map one to one onto these fields.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Targets {
    /// Impact point on the surface, world frame \[m\].
    pub impact_position: [f64; 3],
    /// Outward surface normal, world frame (normalised internally).
    pub impact_normal: [f64; 3],
    /// Desired peak impact force \[N\].
    pub impact_force: f64,
    /// Impacts per request.
    pub impact_repetitions: u32,
    /// A request counter: each change requests one impact sequence with the values above.
    pub impact_request: u64,
    /// Pre-configuration on/off; `None` follows the scenario (`active` / `activate_at`).
    pub preconfigure: Option<bool>,
}

impl Default for Targets {
    fn default() -> Self {
        Self {
            impact_position: [0.5, 0.0, 0.0],
            impact_normal: [0.0, 0.0, 1.0],
            impact_force: 20.0,
            impact_repetitions: 1,
            impact_request: 0,
            preconfigure: None,
        }
    }
}

/// Everything that evolves from step to step: a snapshot restores the controller exactly
/// (the FMU's get/set state).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerState {
    /// Whether the first step has happened (q* starts at the first measured q).
    pub initialized: bool,
    /// Time of the last step \[s\].
    pub t: f64,
    /// The integrated reference q* \[rad\].
    pub q_star: Vec<f64>,
    /// The last HQP solution q̇* [rad/s] (the centre of the next period's acceleration band;
    /// 0 before the first step).
    pub dq_star: Vec<f64>,
    /// The last q̈* = (q̇*ₖ − q̇*ₖ₋₁)/Δt [rad/s²] (the centre of the next period's jerk band);
    /// empty (zero) in snapshots that predate it.
    #[serde(default)]
    pub ddq_star: Vec<f64>,
    /// The velocity level 2 asked last period (`newton` formulation) [rad/s]: its change per
    /// period is bounded; empty (zero) in snapshots that predate it.
    #[serde(default)]
    pub level2_request: Vec<f64>,
    /// The last torque command [N·m] (the rate limiter's anchor).
    pub tau: Vec<f64>,
    /// The β ramp of level 2.
    pub beta_ramp: BetaRamp,
    /// The last `Targets::impact_request` seen.
    pub last_request: u64,
    /// Index of the next scheduled impact of the scenario.
    pub next_scheduled: usize,
    /// `w` at the first step (normalisation of eq. 16), 0 until known.
    pub w_ref: f64,
    /// The impact load ℓ at its first evaluation (its normalisation), 0 until known.
    #[serde(default)]
    pub load_ref: f64,
    /// Impulse predicted by eq. 10 for the current impact [N·s].
    pub predicted_impulse: f64,
    /// How often q* was reset to the measured q (tracking error above the limit).
    pub resyncs: u64,
    /// Normal effective mass of the current impact (`1/(n̂ᵀ Ω n̂)`, eq. 11, without friction; see
    /// [`crate::impact::NormalMass`]), at q* when its approach started \[kg\]; 0 before the first
    /// approach.
    pub effective_mass: f64,
    /// The external-torque observer.
    pub observer: ObserverState,
    /// The impact-sequence planner.
    pub planner: Option<Planner>,
    /// The HQP's working sets at the end of the last step, the next step's warm start
    /// ([`DenseHqp::solve_from`]); empty (a cold start) in snapshots that predate it.
    #[serde(default)]
    pub hqp_working_sets: WorkingSets,
}

/// What a step reports besides τ.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Diagnostics {
    /// q* after this step \[rad\].
    pub q_star: Vec<f64>,
    /// q̇* of this step [rad/s].
    pub dq_star: Vec<f64>,
    /// Measured tool position \[m\] and linear, angular velocity (world) [m/s, rad/s].
    pub tool_position: [f64; 3],
    /// See `tool_position`.
    pub tool_velocity: [f64; 6],
    /// Reference tool position of the planner \[m\].
    pub reference_position: [f64; 3],
    /// Dynamic impact measure w(q*) (eq. 12), unnormalised.
    pub w: f64,
    /// ∇w(q*).
    pub grad_w: Vec<f64>,
    /// β in force this step.
    pub beta: f64,
    /// Planner phase.
    pub phase: Phase,
    /// Approach speed of the current impact [m/s].
    pub approach_speed: f64,
    /// Impulse eq. 10 predicts for it [N·s].
    pub predicted_impulse: f64,
    /// Normal effective mass (`1/(n̂ᵀ Ω n̂)`, eq. 11, without friction;
    /// [`crate::impact::NormalMass`]) \[kg\].
    pub effective_mass: f64,
    /// Reference tool linear velocity of the planner, world frame [m/s].
    pub reference_velocity: [f64; 3],
    /// The momentum observer's estimate of the external joint torques r [N·m].
    pub external_torque: Vec<f64>,
    /// The contact force at the tool that explains r, `(Jᵀ)⁺ r`, world frame \[N\].
    pub contact_force: [f64; 3],
    /// Status of each HQP level.
    pub hqp_status: Vec<LevelStatus>,
    /// Whether saturation or the rate limit changed τ.
    pub torque_limited: bool,
    /// Whether q* was reset to q this step.
    pub resynced: bool,
    /// Impacts with contact and impacts missed so far.
    pub impacts: ImpactCounts,
}

/// τ and diagnostics of one step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepOutput {
    /// Joint torque command [N·m]: finite and within the limits, always.
    pub tau: Vec<f64>,
    /// Diagnostics.
    pub diagnostics: Diagnostics,
}

/// The controller. Built once from a [`Scenario`]; [`Controller::step`] allocates nothing and
/// never reads the clock.
pub struct Controller {
    scenario: Scenario,
    model: Model,
    data: Data,
    tool: usize,
    gains: ImpedanceGains,
    implicit: ImplicitDampingWorkspace,
    /// M(q) at the measured q, kept for implicit damping (the model data moves on to q*).
    mass_q: DMatrix<f64>,
    limiter: TorqueLimiter,
    problem: HqpProblem,
    hqp: DenseHqp,
    measure: MeasureWorkspace,
    load: ImpactLoadWorkspace,
    contact: ContactWorkspace,
    observer: MomentumObserver,
    jac: Matrix6xX<f64>,
    g: Vec<f64>,
    zeros: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// q̇* of the period before, while a step computes q̈*.
    last_dq_star: Vec<f64>,
    newton: NewtonWorkspace,
    state: ControllerState,
    out: StepOutput,
}

/// The buffers of level 2's Newton step ([`mod@crate::tasks::newton_step`]): ∇Φ, its projection
/// d, the request, and a second model workspace for the measure at the probe q* + ε d̂.
struct NewtonWorkspace {
    grad: DVector<f64>,
    direction: DVector<f64>,
    request: DVector<f64>,
    probe_q: Vec<f64>,
    probe_data: Data,
    probe_measure: MeasureWorkspace,
    probe_load: ImpactLoadWorkspace,
    probe_jac: Matrix6xX<f64>,
}

/// The finite-difference step of the curvature probe along d̂ \[rad\]: the measure's gradient is
/// exact, so the forward difference's error is ε times its third derivative (≪ 1 %), and its
/// round-off ~1e-15/ε relative.
const PROBE_STEP: f64 = 1e-4;

/// The weight β of level 2's impact task over time: a smoothstep from `from` at `start` to
/// `to`, so that switching the pre-configuration on or off makes no torque jump. Serialised as
/// the triple `[from, to, start]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "(f64, f64, f64)", into = "(f64, f64, f64)")]
pub struct BetaRamp {
    /// β at the ramp's start.
    pub from: f64,
    /// β the ramp moves to.
    pub to: f64,
    /// Time the ramp started \[s\].
    pub start: f64,
}

impl BetaRamp {
    /// A ramp that stands at `beta` from `t` on.
    pub fn hold(beta: f64, t: f64) -> Self {
        Self {
            from: beta,
            to: beta,
            start: t,
        }
    }

    /// β at time `t` for a ramp lasting `ramp_time` \[s\].
    pub fn at(&self, t: f64, ramp_time: f64) -> f64 {
        self.from + (self.to - self.from) * smoothstep((t - self.start) / ramp_time)
    }
}

impl From<(f64, f64, f64)> for BetaRamp {
    fn from((from, to, start): (f64, f64, f64)) -> Self {
        Self { from, to, start }
    }
}

impl From<BetaRamp> for (f64, f64, f64) {
    fn from(r: BetaRamp) -> Self {
        (r.from, r.to, r.start)
    }
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

impl Controller {
    /// Builds the controller: loads the model, attaches the payload, allocates every buffer,
    /// and checks the whole scenario.
    pub fn new(scenario: Scenario) -> Result<Controller, Error> {
        scenario.validate()?;
        let mut model = match &scenario.urdf {
            Some(p) => Model::from_urdf(p)?,
            None => Model::from_urdf_str(sample_models::PANDA_URDF)?,
        };
        let n = model.nv;
        let mounted = model.frame_id(&scenario.tool_frame)?;
        let tool = contact_frame(&mut model, mounted, scenario.contact_offset)?;
        let mut data = Data::new(&model);
        if let Some(p) = &scenario.payload {
            data.set_payload(&model, mounted, Payload::from(p))?;
        }
        let probe_data = data.clone();
        let gains = scenario.gains.gains(n)?;
        scenario.bounds.validate(Some(n))?;
        let max = match &scenario.torque.max {
            Some(m) => {
                check::size("torque.max", m.len(), n)?;
                m.clone()
            }
            None => model.effort_limit(),
        };
        for &m in &max {
            check::within(
                "torque.max",
                m,
                m.is_finite() && m > 0.0,
                "finite and > 0 (check the URDF efforts)",
            )?;
        }
        let limiter = TorqueLimiter {
            max,
            rate: scenario.torque.rate_limit,
        };
        let general = if scenario.cartesian_limits.is_some() {
            6
        } else {
            0
        };
        let problem = HqpProblem::new(n, &[6, 1 + 2 * n], general, 0)?;
        let hqp = DenseHqp::new(&problem, scenario.hqp)?;
        let state = ControllerState {
            initialized: false,
            t: 0.0,
            q_star: vec![0.0; n],
            dq_star: vec![0.0; n],
            ddq_star: vec![0.0; n],
            level2_request: vec![0.0; n],
            tau: vec![0.0; n],
            beta_ramp: BetaRamp::default(),
            last_request: 0,
            next_scheduled: 0,
            w_ref: 0.0,
            load_ref: 0.0,
            predicted_impulse: 0.0,
            resyncs: 0,
            effective_mass: 0.0,
            observer: ObserverState::new(n),
            planner: None,
            hqp_working_sets: WorkingSets::new(&problem.structure()),
        };
        let out = StepOutput {
            tau: vec![0.0; n],
            diagnostics: Diagnostics {
                q_star: vec![0.0; n],
                dq_star: vec![0.0; n],
                tool_position: [0.0; 3],
                tool_velocity: [0.0; 6],
                reference_position: [0.0; 3],
                w: 0.0,
                grad_w: vec![0.0; n],
                beta: 0.0,
                phase: Phase::Hold,
                approach_speed: 0.0,
                predicted_impulse: 0.0,
                effective_mass: 0.0,
                reference_velocity: [0.0; 3],
                external_torque: vec![0.0; n],
                contact_force: [0.0; 3],
                hqp_status: vec![LevelStatus::Optimal; 2],
                torque_limited: false,
                resynced: false,
                impacts: ImpactCounts::default(),
            },
        };
        Ok(Controller {
            measure: MeasureWorkspace::new(&model),
            load: ImpactLoadWorkspace::new(&model),
            contact: ContactWorkspace::new(&model),
            observer: MomentumObserver::new(&model, &scenario.observer, scenario.control_period),
            jac: Matrix6xX::zeros(n),
            g: vec![0.0; n],
            zeros: vec![0.0; n],
            lower: vec![0.0; n],
            upper: vec![0.0; n],
            last_dq_star: vec![0.0; n],
            newton: NewtonWorkspace {
                grad: DVector::zeros(n),
                direction: DVector::zeros(n),
                request: DVector::zeros(n),
                probe_q: vec![0.0; n],
                probe_data,
                probe_measure: MeasureWorkspace::new(&model),
                probe_load: ImpactLoadWorkspace::new(&model),
                probe_jac: Matrix6xX::zeros(n),
            },
            scenario,
            model,
            data,
            tool,
            gains,
            implicit: ImplicitDampingWorkspace::new(n),
            mass_q: DMatrix::zeros(n, n),
            limiter,
            problem,
            hqp,
            state,
            out,
        })
    }

    /// The model the controller runs on.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The frame the controller works at: the tool frame, or the contact point `contact_offset`
    /// from it (a frame `<tool_frame>_contact` added to [`Controller::model`]).
    pub fn contact_frame(&self) -> usize {
        self.tool
    }

    /// The torque limits τ is saturated to [N·m] (the scenario's, else the URDF efforts).
    pub fn torque_limits(&self) -> &[f64] {
        &self.limiter.max
    }

    /// The scenario it was built from.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The HQP problem of the last step (each level's rows, the bounds, the general rows).
    pub fn hqp_problem(&self) -> &HqpProblem {
        &self.problem
    }

    /// The dense HQP solver (for the optimality equalities it carried between levels).
    pub fn hqp_solver(&self) -> &DenseHqp {
        &self.hqp
    }

    /// The evolving state, for snapshots.
    pub fn state(&self) -> &ControllerState {
        &self.state
    }

    /// Restores a snapshot taken with [`Controller::state`]. A snapshot may come from untrusted
    /// bytes, so it is checked before anything changes: sizes, finite values, the torque anchor
    /// within the limits, the β ramp within [0, β] and the planner ([`Planner::validate`]).
    pub fn restore(&mut self, state: &ControllerState) -> Result<(), Error> {
        let n = self.model.nv;
        for (what, v) in [
            ("q_star", &state.q_star),
            ("dq_star", &state.dq_star),
            ("tau", &state.tau),
        ] {
            check::joint_vector(what, v, n)?;
        }
        for (what, v) in [
            ("ddq_star", &state.ddq_star),
            ("level2_request", &state.level2_request),
        ] {
            if !v.is_empty() {
                check::joint_vector(what, v, n)?;
            }
        }
        // The rate limiter's anchor must be a torque the limiter could have produced.
        if let Some(i) = (0..n).find(|&i| state.tau[i].abs() > self.limiter.max[i]) {
            return Err(Error::InvalidProblem(format!(
                "snapshot: tau[{}] = {} exceeds the limit {}",
                i + 1,
                state.tau[i],
                self.limiter.max[i]
            )));
        }
        state.observer.validate(n)?;
        let BetaRamp {
            from: b0,
            to: b1,
            start: bt,
        } = state.beta_ramp;
        let scalars = [
            state.t,
            b0,
            b1,
            bt,
            state.w_ref,
            state.load_ref,
            state.predicted_impulse,
            state.effective_mass,
        ];
        if scalars.iter().any(|x| !x.is_finite())
            || state.w_ref < 0.0
            || state.load_ref < 0.0
            || state.effective_mass < 0.0
        {
            return Err(Error::InvalidProblem(
                "snapshot: t, the beta ramp, w_ref, the predicted impulse or the effective mass is \
                 not finite (or negative)"
                    .into(),
            ));
        }
        // β only ever moves between 0 and the scenario's β.
        let beta = self.scenario.preconfiguration.beta;
        if [b0, b1]
            .iter()
            .any(|b| !(0.0..=beta * (1.0 + 1e-12)).contains(b))
        {
            return Err(Error::InvalidProblem(format!(
                "snapshot: the beta ramp ({b0}, {b1}) leaves [0, {beta}]"
            )));
        }
        if let Some(p) = &state.planner {
            p.validate()
                .map_err(|e| Error::InvalidProblem(format!("snapshot: {e}")))?;
        }
        let structure = self.problem.structure();
        let cold = state.hqp_working_sets.levels.is_empty();
        if !cold {
            state
                .hqp_working_sets
                .validate(&structure)
                .map_err(|e| Error::InvalidProblem(format!("snapshot: {e}")))?;
        }
        self.state = state.clone();
        for v in [&mut self.state.ddq_star, &mut self.state.level2_request] {
            if v.is_empty() {
                *v = vec![0.0; n];
            }
        }
        if cold {
            self.state.hqp_working_sets = WorkingSets::new(&structure);
        }
        Ok(())
    }

    /// The last output (τ and diagnostics).
    pub fn output(&self) -> &StepOutput {
        &self.out
    }

    /// A safe command when no valid step can be taken: the last torque, rate limited towards
    /// gravity compensation at the last valid q*, within the limits. Allocation-free.
    pub fn hold_torque(&mut self) -> &[f64] {
        let dt = self.scenario.control_period;
        if self.state.initialized
            && compute_mass_and_gravity(&self.model, &mut self.data, &self.state.q_star).is_ok()
        {
            for i in 0..self.model.nv {
                self.out.tau[i] = self.data.gravity_torque[i];
            }
        } else {
            self.out.tau.copy_from_slice(&self.state.tau);
        }
        self.limiter.apply(&mut self.out.tau, &self.state.tau, dt);
        self.state.tau.copy_from_slice(&self.out.tau);
        &self.out.tau
    }

    /// The output before the first step, for importers that read outputs as soon as
    /// initialization ends (FMI's `initial="calculated"`): τ = g(q) within the limits (the
    /// torque the first [`Controller::step`] starts from), q* = q, q̇* = 0, the tool's pose and
    /// velocity at (q, q̇), w(q) (eq. 12). The controller's state does not change. Bad input →
    /// `Err`, as in [`Controller::step`]. Allocation-free.
    pub fn initial_output(&mut self, q: &[f64], dq: &[f64]) -> Result<&StepOutput, Error> {
        let n = self.model.nv;
        check::joint_vector("q", q, n)?;
        check::joint_vector("dq", dq, n)?;
        let (tool_pose, tool_twist) = self.tool_at(q, dq)?;
        // A singular pose leaves w = 0 (and ∇w = 0) in the workspace.
        impact_measure(&self.model, &self.data, &mut self.measure, self.tool)?;
        for i in 0..n {
            let m = self.limiter.max[i];
            self.out.tau[i] = self.data.gravity_torque[i].clamp(-m, m);
        }
        let measured = Measured {
            tool_pose,
            tool_twist,
            contact_force: Vector3::zeros(),
        };
        let at_rest = Reference {
            pose: tool_pose,
            twist: Vector6::zeros(),
            phase: Phase::Hold,
            approach_speed: 0.0,
        };
        let d = &mut self.out.diagnostics;
        d.hqp_status.fill(LevelStatus::Optimal);
        report(
            d,
            &self.measure,
            &self.state,
            &Report {
                q_star: q,
                dq_star: &self.zeros,
                measured: &measured,
                reference: &at_rest,
                beta: 0.0,
                predicted_impulse: 0.0,
                external_torque: &self.zeros,
                torque_limited: false,
                resynced: false,
            },
        );
        Ok(&self.out)
    }

    /// One control period at time `t` with the measured `q`, `q̇` and the `targets`.
    /// Bad input (wrong sizes, NaN/Inf) returns `Err` and changes nothing. Allocation-free.
    pub fn step(
        &mut self,
        t: f64,
        q: &[f64],
        dq: &[f64],
        targets: &Targets,
    ) -> Result<&StepOutput, Error> {
        self.check_inputs(t, q, dq, targets)?;
        let measured = self.measure(q, dq)?;
        let first = self.start(t, q, &measured);
        let resynced = self.resync(t, q);
        self.requests(t, targets)?;
        let beta = self.beta(t, targets, first);
        let pose_star = self.model_at_q_star()?;
        let reference = self.plan(t, &measured)?;
        self.levels(targets, &measured, &pose_star, &reference, beta)?;
        self.solve();
        let torque_limited = self.low_level(q, dq)?;
        report(
            &mut self.out.diagnostics,
            &self.measure,
            &self.state,
            &Report {
                q_star: &self.state.q_star,
                dq_star: &self.state.dq_star,
                measured: &measured,
                reference: &reference,
                beta,
                predicted_impulse: self.state.predicted_impulse,
                external_torque: &self.state.observer.residual,
                torque_limited,
                resynced,
            },
        );
        Ok(&self.out)
    }

    /// Inputs: sizes and finiteness of everything a step reads.
    fn check_inputs(&self, t: f64, q: &[f64], dq: &[f64], targets: &Targets) -> Result<(), Error> {
        let n = self.model.nv;
        check::joint_vector("q", q, n)?;
        check::joint_vector("dq", dq, n)?;
        if !t.is_finite() {
            return Err(Error::NotFinite {
                what: "t",
                index: 0,
                value: t,
            });
        }
        let tf = [targets.impact_force];
        let target_values = targets
            .impact_position
            .iter()
            .chain(&targets.impact_normal)
            .chain(&tf);
        if let Some((index, &value)) = target_values.enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NotFinite {
                what: "targets",
                index,
                value,
            });
        }
        Ok(())
    }

    /// Kinematics and M, g at the measured `q`; the tool's pose and twist `J q̇` there.
    fn tool_at(&mut self, q: &[f64], dq: &[f64]) -> Result<(Se3, Vector6<f64>), Error> {
        compute_mass_and_gravity(&self.model, &mut self.data, q)?;
        frame_jacobian(&self.model, &self.data, self.tool, &mut self.jac)?;
        let pose = frame_placement(&self.model, &self.data, self.tool);
        let mut twist = Vector6::zeros();
        for (c, v) in dq.iter().enumerate() {
            twist += self.jac.column(c) * *v;
        }
        Ok((pose, twist))
    }

    /// Measured state: g(q) for eq. 5 (and M(q) for its implicit damping), the tool's pose and
    /// velocity for contact detection, and the momentum observer's τ_ext from this measurement
    /// and the torque of the period just ended, with the contact force at the tool that
    /// explains it.
    fn measure(&mut self, q: &[f64], dq: &[f64]) -> Result<Measured, Error> {
        let (tool_pose, tool_twist) = self.tool_at(q, dq)?;
        self.g.copy_from_slice(self.data.gravity_torque.as_slice());
        if self.scenario.damping_discretization == DampingDiscretization::Implicit {
            self.mass_q.copy_from(&self.data.mass_matrix);
        }
        let st = &mut self.state;
        self.observer
            .update(&self.model, &self.data, dq, &st.tau, &mut st.observer)?;
        Ok(Measured {
            tool_pose,
            tool_twist,
            contact_force: contact_force_estimate(&self.jac, &st.observer.residual),
        })
    }

    /// The first step starts q* at the measured q, q̇* and q̈* at rest (the first acceleration
    /// band is centred on 0, so q̇* does not jump: a measured q̇ beyond the velocity or Cartesian
    /// limits would pin the first bands outside them), τ at g(q) and the planner at the tool's
    /// pose. Returns whether this is the first step.
    fn start(&mut self, t: f64, q: &[f64], measured: &Measured) -> bool {
        let st = &mut self.state;
        let first = !st.initialized;
        if first {
            st.initialized = true;
            st.q_star.copy_from_slice(q);
            st.dq_star.fill(0.0);
            st.ddq_star.fill(0.0);
            for i in 0..self.model.nv {
                st.tau[i] = self.g[i].clamp(-self.limiter.max[i], self.limiter.max[i]);
            }
            st.planner = Some(Planner::new(self.scenario.planner, measured.tool_pose, t));
            st.last_request = 0;
        }
        first
    }

    /// Takes the time; resets q* to the measured q when the tracking error exceeds its limit.
    /// Returns whether it did.
    fn resync(&mut self, t: f64, q: &[f64]) -> bool {
        let st = &mut self.state;
        st.t = t;
        let resynced = st
            .q_star
            .iter()
            .zip(q)
            .any(|(a, b)| (a - b).abs() > self.scenario.max_tracking_error);
        if resynced {
            st.q_star.copy_from_slice(q);
            st.resyncs = st.resyncs.saturating_add(1);
        }
        resynced
    }

    /// Requests: the scenario's schedule, then the request counter of the inputs.
    fn requests(&mut self, t: f64, targets: &Targets) -> Result<(), Error> {
        let sc = &self.scenario;
        let st = &mut self.state;
        let planner = planner_mut(&mut st.planner)?;
        while let Some(s) = sc.schedule.get(st.next_scheduled) {
            if s.t > t {
                break;
            }
            planner.request(ImpactRequest {
                position: Vector3::from(s.position),
                normal: Vector3::from(s.normal).normalize(),
                force: s.force,
                repetitions: s.repetitions,
            });
            st.next_scheduled += 1;
        }
        if targets.impact_request != st.last_request {
            st.last_request = targets.impact_request;
            let normal = Vector3::from(targets.impact_normal);
            if normal.norm() > 1e-9 && targets.impact_force >= 0.0 {
                planner.request(ImpactRequest {
                    position: Vector3::from(targets.impact_position),
                    normal: normal.normalize(),
                    force: targets.impact_force,
                    repetitions: targets.impact_repetitions.max(1),
                });
            }
        }
        Ok(())
    }

    /// β: the smoothstep ramp towards the requested activation (no torque jump).
    fn beta(&mut self, t: f64, targets: &Targets, first: bool) -> f64 {
        let pc = &self.scenario.preconfiguration;
        let st = &mut self.state;
        let active = targets
            .preconfigure
            .unwrap_or(pc.active || pc.activate_at.is_some_and(|ta| t >= ta));
        let want = if active { pc.beta } else { 0.0 };
        if first {
            // First step: start at the requested weight (there is no earlier torque to jump from).
            st.beta_ramp = BetaRamp::hold(want, t);
        }
        if want != st.beta_ramp.to {
            st.beta_ramp = BetaRamp {
                from: st.beta_ramp.at(t, pc.ramp_time),
                to: want,
                start: t,
            };
            if want > 0.0 {
                // Switching on: the measure is normalised by its value now (taken below), so β
                // weighs a relative improvement whatever pose the controller started in.
                st.w_ref = 0.0;
                st.load_ref = 0.0;
            }
        }
        st.beta_ramp.at(t, pc.ramp_time)
    }

    /// Model terms at q*: M, J, w and ∇w (eq. 12) for the HQP, and w's normalisation. Returns
    /// the tool's pose at q*.
    fn model_at_q_star(&mut self) -> Result<Se3, Error> {
        let pc = &self.scenario.preconfiguration;
        let st = &mut self.state;
        compute_mass_and_gravity(&self.model, &mut self.data, &st.q_star)?;
        let measure_ok = impact_measure(&self.model, &self.data, &mut self.measure, self.tool)?
            == MeasureStatus::Ok;
        if pc.normalize_measure && st.w_ref == 0.0 && measure_ok && self.measure.w > 0.0 {
            st.w_ref = self.measure.w;
        }
        Ok(frame_placement(&self.model, &self.data, self.tool))
    }

    /// Plan: the planner's reference; the impact model gives each approach its speed (eq. 10
    /// inverted), and the impulse it predicts.
    fn plan(&mut self, t: f64, measured: &Measured) -> Result<Reference, Error> {
        let (model, data, contact, tool, material, zeros) = (
            &self.model,
            &mut self.data,
            &mut self.contact,
            self.tool,
            self.scenario.material,
            &self.zeros,
        );
        let st = &mut self.state;
        let q_star = &st.q_star;
        let mut predicted = None;
        let mut speed = |r: &ImpactRequest| -> f64 {
            let Ok(terms) = compute_contact_terms(model, data, contact, q_star, zeros, tool) else {
                return f64::NAN;
            };
            let Ok(nm) = normal_effective_mass(&terms, &r.normal, material.friction) else {
                return f64::NAN;
            };
            let p = material.impulse_for_force(r.force, nm.mass);
            let v = approach_speed_for_impulse(
                &terms,
                &r.normal,
                material.restitution,
                material.friction,
                p,
            )
            .unwrap_or(f64::NAN);
            predicted = Some(nm.mass);
            v
        };
        let tool_state = ToolState {
            position: measured.tool_pose.translation,
            velocity: measured.tool_twist.fixed_rows::<3>(0).into_owned(),
            force: measured.contact_force,
        };
        let reference = planner_mut(&mut st.planner)?.update(t, &tool_state, &mut speed);
        if let Some(mass) = predicted {
            st.predicted_impulse = (1.0 + material.restitution) * reference.approach_speed * mass;
            st.effective_mass = mass;
        }
        Ok(reference)
    }

    /// Levels: level 1 is CLIK (eq. 4), level 2 β · eq. 16 (or the impact load) + α · eq. 17 +
    /// damping; the constraints of every level are the q̇ bounds from the joint limits and the
    /// Cartesian velocity rows.
    fn levels(
        &mut self,
        targets: &Targets,
        measured: &Measured,
        pose_star: &Se3,
        reference: &Reference,
        beta: f64,
    ) -> Result<(), Error> {
        let n = self.model.nv;
        let sc = &self.scenario;
        let pc = &sc.preconfiguration;
        let st = &mut self.state;
        // Level 1 with J(q*), e = x_d − x at q* or at the measured q.
        let x = match sc.clik.error_from {
            ClikErrorFrom::Reference => pose_star,
            ClikErrorFrom::Measured => &measured.tool_pose,
        };
        let error = pose_error(&reference.pose, x);
        let gains = Vector6::from_column_slice(&sc.clik.gains);
        let [l1, l2] = &mut self.problem.levels[..] else {
            return Err(Error::InvalidProblem("the HQP must have two levels".into()));
        };
        let clik = ClikTerms {
            jacobian: &self.measure.jacobian,
            desired_twist: reference.twist,
            error,
            gains,
        };
        write_clik_rows(&mut l1.a, &mut l1.b, 0, &clik, 1.0);
        l1.linear.fill(0.0);
        // Level 2: the measure (normalised, with the sign that makes Φ's maximum its goal), then
        // the paper's rows or the Newton step on the same optimum. The impact load is taken along
        // the impact's normal, at q* and at the Newton step's probe alike.
        let normal = match pc.measure {
            PreconfigurationMeasure::Walker => Vector3::z(),
            PreconfigurationMeasure::ImpactLoad => impact_normal(&mut st.planner, targets)?,
        };
        let (value, grad, sign, scale) = match pc.measure {
            PreconfigurationMeasure::Walker => {
                // With normalisation the row is eq. 16 for w/w_ref: w and ∇w scale by 1/w_ref.
                let scale = if pc.normalize_measure && st.w_ref > 0.0 {
                    1.0 / st.w_ref
                } else {
                    1.0
                };
                (self.measure.w, &self.measure.grad, 1.0, scale)
            }
            PreconfigurationMeasure::ImpactLoad => {
                impact_load(
                    &self.model,
                    &self.data,
                    &self.measure.jacobian,
                    self.tool,
                    &normal,
                    &self.limiter.max,
                    &mut self.load,
                )?;
                if st.load_ref == 0.0 && self.load.value > 0.0 {
                    st.load_ref = self.load.value;
                }
                let scale = if pc.normalize_measure && st.load_ref > 0.0 {
                    1.0 / st.load_ref
                } else {
                    1.0
                };
                (self.load.value, &self.load.grad, -1.0, scale)
            }
        };
        match pc.formulation {
            PreconfigurationFormulation::Paper => {
                match pc.measure {
                    PreconfigurationMeasure::Walker => write_impact_measure_rows(
                        &mut l2.a,
                        &mut l2.b,
                        0,
                        value * scale,
                        grad,
                        pc.horizon * scale,
                        beta,
                    ),
                    PreconfigurationMeasure::ImpactLoad => write_impact_load_rows(
                        &mut l2.a, &mut l2.b, 0, &self.load, pc.horizon, scale, beta,
                    ),
                }
                write_midrange_rows(
                    &mut l2.a,
                    &mut l2.b,
                    1,
                    &self.model,
                    &st.q_star,
                    pc.horizon,
                    pc.alpha,
                );
                st.level2_request.fill(0.0);
            }
            PreconfigurationFormulation::Newton => {
                let coefficient = sign * beta * value * scale * scale;
                let nw = &mut self.newton;
                potential_gradient(
                    &self.model,
                    &st.q_star,
                    coefficient,
                    grad,
                    pc.alpha,
                    &mut nw.grad,
                );
                project_onto_null_space(&self.measure.jacobian, &nw.grad, &mut nw.direction);
                let norm = nw.direction.norm();
                nw.request.fill(0.0);
                // While an impact is under way level 2 holds the posture (the request falls to
                // zero at its bounded rate): eq. 10 planned the approach speed from the
                // posture at the approach's start, and a posture that kept changing would hit
                // with another effective mass (the first impact after t_m in the experiments
                // missed its force by −3.3 % and −4.2 % so, the 34 others by at most 2.7 %).
                let impact_under_way = matches!(reference.phase, Phase::Approach | Phase::Press);
                if !impact_under_way && norm > 1e-12 * (1.0 + nw.grad.norm()) && norm.is_finite() {
                    nw.direction /= norm;
                    // ∇Φᵀd̂ = ‖P∇Φ‖ for d̂ in the null space; taken as ‖d‖, not as the product,
                    // whose round-off in the row space (|∇Φ| ≫ |d| near the optimum) would
                    // not vanish with d.
                    let slope = norm;
                    let mut curvature = midrange_curvature(&self.model, &nw.direction, pc.alpha);
                    if coefficient != 0.0 {
                        curvature += sign
                            * beta
                            * scale
                            * scale
                            * probe_curvature(
                                &self.model,
                                self.tool,
                                &st.q_star,
                                (value, grad),
                                nw,
                                pc.measure,
                                &self.limiter.max,
                                &normal,
                            )?;
                    }
                    let budget = budget_speed(
                        &self.model,
                        &nw.direction,
                        sc.bounds.velocity_scale,
                        pc.velocity_budget,
                    );
                    let speed = newton_speed(slope, curvature, budget, pc.time_constant);
                    nw.request.axpy(speed, &nw.direction, 0.0);
                }
                // The request's own acceleration is bounded by the deceleration its exponential
                // approach asks (budget · v̄ / T per joint), so that switching it on (the first
                // step, t_m) ramps instead of stepping: a step would be taken at the hard
                // acceleration limits, an inertial torque of M ā.
                for (i, j) in self.model.joints.iter().enumerate() {
                    let rate = pc.velocity_budget * sc.bounds.velocity_scale * j.limits.velocity
                        / pc.time_constant;
                    let step = rate * sc.control_period;
                    let last = st.level2_request[i];
                    let next = last + (nw.request[i] - last).clamp(-step, step);
                    st.level2_request[i] = next;
                    nw.request[i] = next;
                }
                for c in 0..n {
                    l2.a[(0, c)] = 0.0;
                }
                l2.b[0] = 0.0;
                write_velocity_rows(&mut l2.a, &mut l2.b, 1, &nw.request);
            }
        }
        write_damping_rows(&mut l2.a, &mut l2.b, 1 + n, n, sc.damping);
        l2.linear.fill(0.0);
        // Constraints: position, velocity, acceleration and jerk bounds around the last q̇*, q̈*.
        motion_bounds_into(
            &self.model,
            &sc.bounds,
            &st.q_star,
            &PreviousMotion {
                velocity: &st.dq_star,
                acceleration: &st.ddq_star,
                period: sc.control_period,
            },
            &mut self.lower,
            &mut self.upper,
        );
        let c = &mut self.problem.constraints;
        c.lower.copy_from_slice(&self.lower);
        c.upper.copy_from_slice(&self.upper);
        if let Some(lim) = &sc.cartesian_limits {
            c.c.copy_from(&self.measure.jacobian);
            for r in 0..6 {
                let v = if r < 3 { lim.linear } else { lim.angular };
                c.c_lower[r] = -v;
                c.c_upper[r] = v;
            }
        }
        Ok(())
    }

    /// Solve: q̇* from the HQP (eq. 1) with every level's status, q̈*, and the integral q*. A
    /// solver failure (non-finite rows) brakes instead of jumping: q̇* is the point of the bounds
    /// nearest rest (within one period's acceleration of the last q̇*).
    fn solve(&mut self) {
        let n = self.model.nv;
        let st = &mut self.state;
        let d = &mut self.out.diagnostics;
        let dt = self.scenario.control_period;
        let brake = |i: usize| 0.0f64.clamp(self.lower[i], self.upper[i]);
        let previous = &mut self.last_dq_star;
        previous.copy_from_slice(&st.dq_star);
        match self.hqp.solve_from(&self.problem, &mut st.hqp_working_sets) {
            Ok(sol) => {
                for i in 0..n {
                    // Within the bounds exactly (the solver meets them to its tolerance).
                    let v = sol.chi[i];
                    st.dq_star[i] = if v.is_finite() {
                        v.clamp(self.lower[i], self.upper[i])
                    } else {
                        brake(i)
                    };
                }
                // Every level's status, every period (eq. 1 may relax a level's constraints).
                d.hqp_status.copy_from_slice(&sol.status);
            }
            Err(_) => {
                // The model produced data the solver refuses (non-finite rows): brake.
                for i in 0..n {
                    st.dq_star[i] = brake(i);
                }
                d.hqp_status.fill(LevelStatus::NumericalError);
            }
        }
        for (i, last) in previous.iter().enumerate() {
            st.ddq_star[i] = (st.dq_star[i] - last) / dt;
            st.q_star[i] += dt * st.dq_star[i];
        }
    }

    /// Low level: eq. 5, then the torque limits. Returns whether saturation or the rate limit
    /// changed τ.
    fn low_level(&mut self, q: &[f64], dq: &[f64]) -> Result<bool, Error> {
        let dt = self.scenario.control_period;
        let st = &mut self.state;
        let tau = &mut self.out.tau;
        match self.scenario.damping_discretization {
            DampingDiscretization::Explicit => {
                self.gains
                    .torque_into(&st.q_star, &st.dq_star, q, dq, &self.g, tau)
            }
            DampingDiscretization::Implicit => self.gains.implicit_torque_into(
                &mut self.implicit,
                &self.mass_q,
                dt,
                (&st.q_star, &st.dq_star),
                (q, dq),
                &self.g,
                tau,
            )?,
        }
        let limited = self.limiter.apply(tau, &st.tau, dt);
        st.tau.copy_from_slice(tau);
        Ok(limited)
    }
}

/// The measured side of a period: the tool's pose and world twist at (q, q̇), and the contact
/// force that explains the observer's residual.
struct Measured {
    tool_pose: Se3,
    tool_twist: Vector6<f64>,
    contact_force: Vector3<f64>,
}

/// What a period reports besides τ, the HQP statuses and what the measure workspace and the
/// state hold.
struct Report<'a> {
    q_star: &'a [f64],
    dq_star: &'a [f64],
    measured: &'a Measured,
    reference: &'a Reference,
    beta: f64,
    predicted_impulse: f64,
    external_torque: &'a [f64],
    torque_limited: bool,
    resynced: bool,
}

/// Diagnostics: the one fill of [`Diagnostics`] (besides `hqp_status`) for a step and for the
/// output before the first step.
fn report(d: &mut Diagnostics, measure: &MeasureWorkspace, st: &ControllerState, r: &Report) {
    let (tool, reference) = (r.measured, r.reference);
    d.q_star.copy_from_slice(r.q_star);
    d.dq_star.copy_from_slice(r.dq_star);
    d.tool_position
        .copy_from_slice(tool.tool_pose.translation.as_slice());
    d.tool_velocity.copy_from_slice(tool.tool_twist.as_slice());
    d.reference_position
        .copy_from_slice(reference.pose.translation.as_slice());
    d.w = measure.w;
    d.grad_w.copy_from_slice(measure.grad.as_slice());
    d.beta = r.beta;
    d.phase = reference.phase;
    d.approach_speed = reference.approach_speed;
    d.predicted_impulse = r.predicted_impulse;
    d.effective_mass = st.effective_mass;
    d.reference_velocity
        .copy_from_slice(&reference.twist.as_slice()[..3]);
    d.external_torque.copy_from_slice(r.external_torque);
    d.contact_force
        .copy_from_slice(tool.contact_force.as_slice());
    d.torque_limited = r.torque_limited;
    d.resynced = r.resynced;
    d.impacts = planner_counts(&st.planner);
}

fn planner_mut(p: &mut Option<Planner>) -> Result<&mut Planner, Error> {
    p.as_mut()
        .ok_or_else(|| Error::InvalidProblem("planner missing".into()))
}

/// The frame the controller works at: `mounted` itself for a zero offset, else a new frame
/// `<mounted>_contact` at `offset` in `mounted`'s axes (same orientation).
fn contact_frame(model: &mut Model, mounted: usize, offset: [f64; 3]) -> Result<usize, Error> {
    if offset.iter().any(|x| !x.is_finite()) {
        return Err(Error::InvalidProblem(format!(
            "contact_offset must be finite, got {offset:?}"
        )));
    }
    if offset == [0.0; 3] {
        return Ok(mounted);
    }
    let base = model.frames[mounted].clone();
    let placement = base.placement.compose(&crate::spatial::Se3::new(
        Matrix3::identity(),
        Vector3::from(offset),
    ));
    model.frames.push(crate::multibody::Frame {
        name: format!("{}_contact", base.name),
        kind: crate::multibody::FrameKind::FixedJoint,
        parent: base.parent,
        placement,
    });
    Ok(model.frames.len() - 1)
}

fn planner_counts(p: &Option<Planner>) -> ImpactCounts {
    p.as_ref().map_or(ImpactCounts::default(), Planner::counts)
}

/// The outward normal of the impact under way (or pending, or the inputs'; +z without one): the
/// direction the impact load ℓ is taken along.
fn impact_normal(planner: &mut Option<Planner>, targets: &Targets) -> Result<Vector3<f64>, Error> {
    let given = Vector3::from(targets.impact_normal);
    Ok(planner_mut(planner)?
        .normal()
        .unwrap_or(if given.norm() > 1e-9 {
            given.normalize()
        } else {
            Vector3::z()
        }))
}

/// `d̂ᵀ∇²(½ m²) d̂` (unscaled) for the measure m with value and exact gradient `at` q: one forward
/// difference of `m ∇m` along `nw.direction`, with the measure evaluated at q + ε d̂ in the
/// probe workspace (the controller's own model data stays at q*). A singular probe pose gives 0
/// (no curvature information: level 2 then asks its budget). Allocation-free.
#[allow(clippy::too_many_arguments)]
fn probe_curvature(
    model: &Model,
    tool: usize,
    q: &[f64],
    at: (f64, &DVector<f64>),
    nw: &mut NewtonWorkspace,
    measure: PreconfigurationMeasure,
    limits: &[f64],
    normal: &Vector3<f64>,
) -> Result<f64, Error> {
    for (i, p) in nw.probe_q.iter_mut().enumerate() {
        *p = q[i] + PROBE_STEP * nw.direction[i];
    }
    compute_mass_and_gravity(model, &mut nw.probe_data, &nw.probe_q)?;
    let (value, grad) = match measure {
        PreconfigurationMeasure::Walker => {
            let status = impact_measure(model, &nw.probe_data, &mut nw.probe_measure, tool)?;
            if status != MeasureStatus::Ok {
                return Ok(0.0);
            }
            (nw.probe_measure.w, &nw.probe_measure.grad)
        }
        PreconfigurationMeasure::ImpactLoad => {
            frame_jacobian(model, &nw.probe_data, tool, &mut nw.probe_jac)?;
            impact_load(
                model,
                &nw.probe_data,
                &nw.probe_jac,
                tool,
                normal,
                limits,
                &mut nw.probe_load,
            )?;
            (nw.probe_load.value, &nw.probe_load.grad)
        }
    };
    let (v0, g0) = at;
    let change: f64 = (0..q.len())
        .map(|i| (value * grad[i] - v0 * g0[i]) * nw.direction[i])
        .sum();
    Ok(if change.is_finite() {
        change / PROBE_STEP
    } else {
        0.0
    })
}
