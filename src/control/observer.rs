//! The generalized-momentum observer of external joint torques (De Luca & Mattone 2003; what
//! Franka's `tau_ext_hat_filtered` is), and the contact force it implies at the tool.
//!
//! With the momentum `p = M(q) q̇`, the dynamics `M q̈ + C q̇ + g = τ + τ_ext` read
//! `ṗ = τ + Cᵀq̇ − g + τ_ext` (because `Ṁ = C + Cᵀ`), which needs no q̈. The residual
//!
//! `r = K_O (p − p₀ − ∫ (τ + Cᵀq̇ − g + r) dt)`
//!
//! obeys `ṙ = K_O (τ_ext − r)`: a first-order low-pass of the external torque with bandwidth
//! `K_O` [1/s], from the measured (q, q̇), the controller's own τ and the model. `Cᵀq̇` is computed
//! exactly as `½ ∂(q̇ᵀ M q̇)/∂q` (the Christoffel symbols' symmetric part), in O(n) from each
//! subtree's momentum ([`crate::algorithm::kinetic_energy_gradient_into`], equal to the
//! contraction with `∂M/∂q_k`).
//!
//! Discretisation at the control period h: τ is what the controller commanded for the period just
//! ended, held over it (exact for a zero-order hold); `Cᵀq̇ − g` is integrated by the trapezoid
//! between the period's two measurements; r by its value at the period's start (explicit Euler,
//! stable for `K_O h < 2`, monotone for `K_O h ≤ 1`).
//!
//! The contact force estimate is the force part of the least-squares wrench `ŵ` at the tool that
//! explains r: `Jᵀ ŵ = r` with the 6 × n tool Jacobian, `ŵ = (J Jᵀ + λ² I)⁻¹ J r` (λ = 1e-6, only
//! to keep a singular J finite). A point contact at the tool frame's origin (the contact point of
//! eq. 11) exerts no moment there, so for n ≥ 6 and J of full rank the force is recovered exactly.

use crate::algorithm::kinetic_energy_gradient_into;
use crate::spatial::{Force, Motion};
use crate::{check, Data, Error, Model};
use nalgebra::{Matrix6, Matrix6xX, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// Observer settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverSettings {
    /// Observer bandwidth K_O [1/s]; `K_O · control_period` must be ≤ 1 (at 1, r is the
    /// one-period momentum balance: no filtering of measurement noise). Default 500 (a 2 ms time
    /// constant: the estimate lags a slow contact's force by about 2 ms, and a 5 ms impact pulse
    /// still reaches most of its peak).
    pub gain: f64,
}

impl Default for ObserverSettings {
    fn default() -> Self {
        Self { gain: 500.0 }
    }
}

impl ObserverSettings {
    /// Checks the domain; `period` is the control period \[s\].
    pub fn validate(&self, period: f64) -> Result<(), Error> {
        let k = self.gain;
        check::within(
            "observer.gain",
            k,
            k.is_finite() && k > 0.0 && k * period <= 1.0,
            "finite, > 0 and at most 1/control_period",
        )
    }
}

/// The observer's evolving state (part of a controller snapshot).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObserverState {
    /// Whether the first measurement has been taken.
    pub initialized: bool,
    /// `p₀ + ∫ (τ + Cᵀq̇ − g + r) dt` so far [N·m·s].
    pub integral: Vec<f64>,
    /// The residual r: the estimated external joint torque [N·m].
    pub residual: Vec<f64>,
    /// `Cᵀq̇ − g` at the last measurement (the trapezoid's left end) [N·m].
    pub beta: Vec<f64>,
}

impl ObserverState {
    /// The state before any measurement, for `n` joints.
    pub fn new(n: usize) -> Self {
        Self {
            initialized: false,
            integral: vec![0.0; n],
            residual: vec![0.0; n],
            beta: vec![0.0; n],
        }
    }

    /// Sizes and finiteness (a snapshot may come from untrusted bytes).
    pub fn validate(&self, n: usize) -> Result<(), Error> {
        for (what, v) in [
            ("observer.integral", &self.integral),
            ("observer.residual", &self.residual),
            ("observer.beta", &self.beta),
        ] {
            check::joint_vector(what, v, n)?;
        }
        Ok(())
    }
}

/// The observer's gain and period, and its buffers (allocation-free updates).
#[derive(Clone, Debug)]
pub struct MomentumObserver {
    gain: f64,
    dt: f64,
    velocities: Vec<Motion>,
    momenta: Vec<Force>,
    momentum: Vec<f64>,
    beta: Vec<f64>,
}

impl MomentumObserver {
    /// An observer of `model` with bandwidth `settings.gain`, updated every `dt` seconds.
    pub fn new(model: &Model, settings: &ObserverSettings, dt: f64) -> Self {
        let n = model.nv;
        Self {
            gain: settings.gain,
            dt,
            velocities: vec![Motion::zero(); n],
            momenta: vec![Force::zero(); n],
            momentum: vec![0.0; n],
            beta: vec![0.0; n],
        }
    }

    /// One observer update with the measurement (q, q̇) at the end of a period over which
    /// `tau_applied` was commanded. `data` must hold M(q) and g(q) at this q and the composites
    /// of the same [`crate::algorithm::compute_mass_and_gravity`]. The first call only
    /// initialises (r = 0). Allocation-free.
    pub fn update(
        &mut self,
        model: &Model,
        data: &Data,
        dq: &[f64],
        tau_applied: &[f64],
        state: &mut ObserverState,
    ) -> Result<(), Error> {
        let n = model.nv;
        // (Cᵀq̇)_k = ½ q̇ᵀ (∂M/∂q_k) q̇ = ∂T/∂q_k, for all k in one O(n) pass.
        kinetic_energy_gradient_into(
            model,
            data,
            dq,
            &mut self.velocities,
            &mut self.momenta,
            &mut self.beta,
        )?;
        for k in 0..n {
            self.beta[k] -= data.gravity_torque[k];
            self.momentum[k] = (0..n).map(|j| data.mass_matrix[(k, j)] * dq[j]).sum();
        }
        if !state.initialized {
            state.initialized = true;
            state.integral.copy_from_slice(&self.momentum);
            state.residual.fill(0.0);
            state.beta.copy_from_slice(&self.beta);
            return Ok(());
        }
        let rows = state.integral.iter_mut().zip(state.residual.iter_mut());
        let inputs = tau_applied.iter().zip(&state.beta).zip(&self.beta);
        for (((sum, r), ((tau, b0), b1)), p) in rows.zip(inputs).zip(&self.momentum) {
            *sum += (tau + 0.5 * (b0 + b1) + *r) * self.dt;
            *r = self.gain * (p - *sum);
        }
        state.beta.copy_from_slice(&self.beta);
        Ok(())
    }
}

/// The force part of the least-squares tool wrench ŵ with `Jᵀ ŵ = r` (world axes, at the tool
/// frame's origin) \[N\]. `jacobian` is the 6 × n tool Jacobian (linear rows first).
pub fn contact_force_estimate(jacobian: &Matrix6xX<f64>, residual: &[f64]) -> Vector3<f64> {
    let n = jacobian.ncols();
    let mut jjt = Matrix6::<f64>::identity() * 1e-12;
    let mut jr = Vector6::<f64>::zeros();
    for (c, r) in residual.iter().enumerate().take(n) {
        let col = jacobian.column(c);
        jjt += col * col.transpose();
        jr += col * *r;
    }
    match jjt.cholesky() {
        Some(ch) => {
            let w = ch.solve(&jr);
            Vector3::new(w[0], w[1], w[2])
        }
        None => Vector3::zeros(),
    }
}
