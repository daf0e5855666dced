//! Joint impedance with gravity compensation, eq. 5:
//! `τ = K_d (q̇* − q̇) + K_p (q* − q) + g(q)`, then saturated and rate limited.

use serde::{Deserialize, Serialize};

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
