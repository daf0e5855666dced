//! A plain rigid-body simulator of the robot's own dynamics, for closed-loop tests and
//! experiments without an external simulator: `M(q) q̈ + C(q, q̇) q̇ + g(q) + τ_f(q̇) = τ + J_vᵀ F`,
//! with an optional table under the tool (a compliant, dissipative contact along +z). Semi-implicit
//! Euler with substeps. MuJoCo and Drake (through the bridge) are the independent simulators; this
//! one shares the model and is only as good as it.

pub mod closed_loop;

use crate::algorithm::{
    compute_mass_and_gravity, compute_mass_cholesky, frame_jacobian, frame_placement,
    mass_inverse_mul_mut, nonlinear_effects,
};
use crate::{check, Data, Error, GazFriction, Model};
use nalgebra::{DVector, Matrix6xX};
use serde::{Deserialize, Serialize};

/// A horizontal table: the plane `z = height`, pushing the tool point up when it is below,
/// with the Hunt–Crossley force `F = k δ^1.5 (1 + 1.5 α δ̇)`, clamped ≥ 0 (no adhesion).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Table {
    /// Height of the surface \[m\]. Default 0.
    pub height: f64,
    /// Stiffness k [N/m^1.5]. Default 2e6 (a stiff tool on wood).
    pub stiffness: f64,
    /// Hunt–Crossley damping α [s/m]; larger is more plastic. Default 20.
    pub damping: f64,
}

impl Default for Table {
    fn default() -> Self {
        Self {
            height: 0.0,
            stiffness: 2e6,
            damping: 20.0,
        }
    }
}

/// Simulator settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Integration substep \[s\]. Default 1e-4.
    pub substep: f64,
    /// Apply the Gaz et al. joint friction (Panda only). Default false.
    pub friction: bool,
    /// The table under the tool, if any.
    pub table: Option<Table>,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            substep: 1e-4,
            friction: false,
            table: Some(Table::default()),
        }
    }
}

/// The simulated robot.
pub struct RigidSim {
    model: Model,
    data: Data,
    tool: usize,
    settings: SimSettings,
    friction: Option<GazFriction>,
    /// Joint positions \[rad\].
    pub q: Vec<f64>,
    /// Joint velocities [rad/s].
    pub dq: Vec<f64>,
    /// Simulated time \[s\].
    pub t: f64,
    /// Normal contact force of the last substep \[N\].
    pub contact_force: f64,
    /// Largest contact force since the last [`RigidSim::take_peak_force`] [N].
    peak_force: f64,
    jac: Matrix6xX<f64>,
    acc: DVector<f64>,
    tau_f: Vec<f64>,
}

impl RigidSim {
    /// A simulator of `model` with `data` (carrying the payload, if any), the contact at frame
    /// `tool`, starting at rest at `q0`.
    pub fn new(
        model: Model,
        data: Data,
        tool: usize,
        q0: &[f64],
        settings: SimSettings,
    ) -> Result<Self, Error> {
        check::joint_vector("q0", q0, model.nv)?;
        check::index("tool frame", tool, model.frames.len())?;
        check::positive("substep", settings.substep)?;
        let n = model.nv;
        let friction = (settings.friction && n == 7).then(GazFriction::panda);
        Ok(Self {
            jac: Matrix6xX::zeros(n),
            acc: DVector::zeros(n),
            tau_f: vec![0.0; n],
            q: q0.to_vec(),
            dq: vec![0.0; n],
            t: 0.0,
            contact_force: 0.0,
            peak_force: 0.0,
            model,
            data,
            tool,
            settings,
            friction,
        })
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Tool position \[m\].
    pub fn tool_position(&mut self) -> nalgebra::Vector3<f64> {
        // q is always finite here, so forward kinematics cannot fail.
        let _ = crate::algorithm::forward_kinematics(&self.model, &mut self.data, &self.q);
        frame_placement(&self.model, &self.data, self.tool).translation
    }

    /// Replaces the table (or removes it), e.g. to raise it under a holding tool.
    pub fn set_table(&mut self, table: Option<Table>) {
        self.settings.table = table;
    }

    /// The largest contact force since the last call, and resets it \[N\].
    pub fn take_peak_force(&mut self) -> f64 {
        std::mem::take(&mut self.peak_force)
    }

    /// Applies the constant torque `tau` for `duration` seconds. Allocation-free.
    pub fn advance(&mut self, tau: &[f64], duration: f64) -> Result<(), Error> {
        let n = self.model.nv;
        check::joint_vector("tau", tau, n)?;
        let steps = (duration / self.settings.substep).round().max(1.0) as usize;
        let h = duration / steps as f64;
        for _ in 0..steps {
            nonlinear_effects(&self.model, &mut self.data, &self.q, &self.dq)?;
            for (a, (t, b)) in self
                .acc
                .iter_mut()
                .zip(tau.iter().zip(self.data.nle.iter()))
            {
                *a = t - b;
            }
            if let Some(f) = &self.friction {
                f.torque_into(&self.dq, &mut self.tau_f)?;
                for i in 0..n {
                    self.acc[i] -= self.tau_f[i];
                }
            }
            compute_mass_and_gravity(&self.model, &mut self.data, &self.q)?;
            self.contact_force = 0.0;
            if let Some(table) = self.settings.table {
                let p = frame_placement(&self.model, &self.data, self.tool).translation;
                let depth = table.height - p.z;
                if depth > 0.0 {
                    frame_jacobian(&self.model, &self.data, self.tool, &mut self.jac)?;
                    let vz: f64 = (0..n).map(|c| self.jac[(2, c)] * self.dq[c]).sum();
                    let f = table.stiffness * depth.powf(1.5) * (1.0 - 1.5 * table.damping * vz);
                    let f = f.max(0.0);
                    self.contact_force = f;
                    self.peak_force = self.peak_force.max(f);
                    for c in 0..n {
                        self.acc[c] += self.jac[(2, c)] * f;
                    }
                }
            }
            compute_mass_cholesky(&mut self.data)?;
            mass_inverse_mul_mut(&self.data, &mut self.acc)?;
            for i in 0..n {
                self.dq[i] += h * self.acc[i];
                self.q[i] += h * self.dq[i];
            }
            self.t += h;
        }
        if self.q.iter().chain(&self.dq).any(|v| !v.is_finite()) {
            return Err(Error::InvalidProblem(
                "simulation diverged (non-finite state)".into(),
            ));
        }
        Ok(())
    }
}
