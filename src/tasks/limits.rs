//! Joint position and velocity limits as bounds on the velocity χ = q̇ that hold at every level.

use crate::Model;
use serde::{Deserialize, Serialize};

/// How the limits become bounds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VelocityBoundSettings {
    /// Fraction of the URDF velocity limits the controller may command, in (0, 1]. Default 0.5.
    pub velocity_scale: f64,
    /// Time over which a joint may close the gap to its position limit \[s\] (the velocity damper
    /// `q̇ ≤ (q_max − q)/T`); ≥ the control period. Default 0.05 s.
    pub position_horizon: f64,
    /// Margin kept from each position limit \[rad\]. Default 0.01 rad.
    pub position_margin: f64,
}

impl Default for VelocityBoundSettings {
    fn default() -> Self {
        Self {
            velocity_scale: 0.5,
            position_horizon: 0.05,
            position_margin: 0.01,
        }
    }
}

/// Writes the velocity bounds for configuration `q`:
/// `max(−v̄, (q_min + m − q)/T) ≤ q̇ ≤ min(v̄, (q_max − m − q)/T)`, each clamped into `[−v̄, v̄]`.
/// Outside a limit the bound changes sign, so the joint is driven back at up to `v̄` instead of
/// making the QP infeasible (Escande et al., the paper's ref. \[14\]); the bounds are never
/// crossed (`lower ≤ upper` always). Allocation-free.
pub fn velocity_bounds_into(
    model: &Model,
    settings: &VelocityBoundSettings,
    q: &[f64],
    lower: &mut [f64],
    upper: &mut [f64],
) {
    for (i, j) in model.joints.iter().enumerate() {
        let v = (settings.velocity_scale * j.limits.velocity).max(0.0);
        let t = settings.position_horizon;
        let lo = ((j.limits.lower + settings.position_margin - q[i]) / t).clamp(-v, v);
        let hi = ((j.limits.upper - settings.position_margin - q[i]) / t).clamp(-v, v);
        // Both limits violated cannot happen for a sane model; keep the interval ordered anyway.
        let (lo, hi) = if lo <= hi {
            (lo, hi)
        } else {
            (0.5 * (lo + hi), 0.5 * (lo + hi))
        };
        lower[i] = if lo.is_nan() { -v } else { lo };
        upper[i] = if hi.is_nan() { v } else { hi };
    }
}
