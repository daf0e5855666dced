//! Joint impedance with gravity compensation, eq. 5:
//! `τ = K_d (q̇* − q̇) + K_p (q* − q) + g(q)`, then saturated and rate limited; its damping
//! sampled explicitly (the measured q̇) or implicitly (the q̇ the period ends with).

use crate::Error;
use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use serde::{Deserialize, Serialize};

/// How eq. 5's damping term is sampled at the control period Δt, the torque being held over it.
///
/// Explicit sampling is stable only while the eigenvalues of `M⁻¹K_d Δt` stay below 2: each
/// period multiplies a velocity error along an eigenvector by `1 − λΔt`. The URDF's Panda has so
/// little inertia at its wrist (M₇₇ ≈ 0.008 kg·m² with the rotor) that Franka's example gains reach
/// λΔt ≈ 3 at 1 kHz in some postures: a period-2 oscillation, bounded only by the torque rate
/// limit (the real arm's motor inertia, absent from the URDF, hides it on hardware).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DampingDiscretization {
    /// `K_d (q̇* − q̇)` with the measured q̇ (eq. 5 sampled as written).
    #[default]
    Explicit,
    /// `K_d (q̇* − q̇⁺)` with q̇⁺ the velocity at the end of the period under the held torque,
    /// by backward Euler on `M q̈ = τ − g` (gravity compensated, Coriolis neglected over Δt):
    /// `(M + Δt K_d) q̇⁺ = M q̇ + Δt (K_p (q* − q) + K_d q̇*)` — the "stable PD" of Tan, Liu and
    /// Turk (2011). The closed loop then contracts by `(M + Δt K_d)⁻¹M` per period, stable for every
    /// Δt, and equals the explicit law to first order in `Δt K_d M⁻¹`.
    Implicit,
}

/// Buffers of [`ImpedanceGains::implicit_torque_into`], sized for one model.
#[derive(Clone, Debug)]
pub struct ImplicitDampingWorkspace {
    factor: Option<Cholesky<f64, Dyn>>,
    storage: Option<DMatrix<f64>>,
    rhs: DVector<f64>,
}

impl ImplicitDampingWorkspace {
    /// Buffers for `nv` joints.
    pub fn new(nv: usize) -> Self {
        Self {
            factor: None,
            storage: Some(DMatrix::zeros(nv, nv)),
            rhs: DVector::zeros(nv),
        }
    }
}

/// Diagonal stiffness `K_p` [N·m/rad] and damping `K_d` [N·m·s/rad] of eq. 5.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpedanceGains {
    /// Joint stiffness per joint.
    pub stiffness: Vec<f64>,
    /// Joint damping per joint.
    pub damping: Vec<f64>,
}

impl ImpedanceGains {
    /// The paper's gains, `K_p = 10 I₇`, `K_d = 2 I₇` (Sec. IV-A). They are soft: on the real
    /// Panda, whose own torque loop compensates friction, they tracked q* well enough; in a
    /// simulator without that inner loop they leave centimetre tracking errors under load.
    pub fn paper() -> Self {
        Self {
            stiffness: vec![10.0; 7],
            damping: vec![2.0; 7],
        }
    }

    /// Stiff gains that track q* precisely in simulation: those of Franka's own
    /// `joint_impedance_example_controller` (franka_ros), K_p = (600, 600, 600, 600, 250, 150, 50),
    /// K_d = (50, 50, 50, 50, 30, 25, 15).
    pub fn precise() -> Self {
        Self {
            stiffness: vec![600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
            damping: vec![50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0],
        }
    }

    /// Eq. 5 into `tau`. Allocation-free.
    pub fn torque_into(
        &self,
        q_star: &[f64],
        dq_star: &[f64],
        q: &[f64],
        dq: &[f64],
        g: &[f64],
        tau: &mut [f64],
    ) {
        for i in 0..tau.len() {
            tau[i] = self.damping[i] * (dq_star[i] - dq[i])
                + self.stiffness[i] * (q_star[i] - q[i])
                + g[i];
        }
    }

    /// Eq. 5 with [`DampingDiscretization::Implicit`] damping into `tau`, for the joint-space
    /// inertia `mass` at q and the period `dt`. Allocation-free after the first call.
    #[allow(clippy::too_many_arguments)]
    pub fn implicit_torque_into(
        &self,
        ws: &mut ImplicitDampingWorkspace,
        mass: &DMatrix<f64>,
        dt: f64,
        (q_star, dq_star): (&[f64], &[f64]),
        (q, dq): (&[f64], &[f64]),
        g: &[f64],
        tau: &mut [f64],
    ) -> Result<(), Error> {
        let n = tau.len();
        let mut a = match (ws.factor.take(), ws.storage.take()) {
            (Some(c), _) => c.unpack_dirty(),
            (None, Some(m)) => m,
            (None, None) => DMatrix::zeros(n, n),
        };
        a.copy_from(mass);
        for i in 0..n {
            a[(i, i)] += dt * self.damping[i];
            let mq: f64 = (0..n).map(|k| mass[(i, k)] * dq[k]).sum();
            ws.rhs[i] =
                mq + dt * (self.stiffness[i] * (q_star[i] - q[i]) + self.damping[i] * dq_star[i]);
        }
        let Some(factor) = Cholesky::new(a) else {
            return Err(Error::InvalidProblem(
                "M + Δt K_d is not positive definite (negative damping?)".into(),
            ));
        };
        factor.solve_mut(&mut ws.rhs); // q̇⁺
        for i in 0..n {
            tau[i] = self.damping[i] * (dq_star[i] - ws.rhs[i])
                + self.stiffness[i] * (q_star[i] - q[i])
                + g[i];
        }
        ws.factor = Some(factor);
        Ok(())
    }
}

/// Saturation to `±τ_max` and rate limiting to `±rate·Δt` per period around the last command.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TorqueLimiter {
    /// Per-joint torque limit [N·m].
    pub max: Vec<f64>,
    /// Per-joint torque rate limit [N·m/s] (Panda: 1000).
    pub rate: f64,
}

impl TorqueLimiter {
    /// Limits `tau` in place given the previous command `last` and the period `dt`; returns
    /// whether any joint was limited. A non-finite entry becomes the previous command (held),
    /// so the output is always finite and within limits. Allocation-free.
    pub fn apply(&self, tau: &mut [f64], last: &[f64], dt: f64) -> bool {
        let mut limited = false;
        let step = self.rate * dt;
        for i in 0..tau.len() {
            let want = if tau[i].is_finite() { tau[i] } else { last[i] };
            let lim = want
                .clamp(last[i] - step, last[i] + step)
                .clamp(-self.max[i], self.max[i]);
            limited |= lim != tau[i];
            tau[i] = lim;
        }
        limited
    }
}
