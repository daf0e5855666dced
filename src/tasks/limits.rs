//! Joint position, velocity, acceleration and jerk limits as bounds on the velocity χ = q̇* that
//! hold at every level (the HQP's hard constraints, eq. 1's `C χ ≤ d`).
//!
//! The HQP's variable is a velocity, so an acceleration limit `|q̈*| ≤ ā` is the band
//! `|q̇*ₖ − q̇*ₖ₋₁| ≤ ā Δt` around the previous period's solution, and a jerk limit `|q⃛*| ≤ j̄` the
//! band `|q̇*ₖ − q̇*ₖ₋₁ − q̈*ₖ₋₁ Δt| ≤ j̄ Δt²`. Position, velocity and acceleration bounds together
//! can contradict each other in discrete time: a joint that is too fast near its position limit
//! cannot stop in time. The position bound is therefore a *viability* bound (Del Prete, "Joint
//! position and velocity bounds in discrete-time acceleration/torque control of robot
//! manipulators", RA-L 2018): a joint may move towards a limit at distance d only as fast as it
//! can still stop before it with half the acceleration limit, `|q̇| ≤ √(ā d)`, and no faster than
//! the velocity damper `d/T` of the paper's ref. \[14\]. Riding either bound asks at most ā (the
//! damper takes over where `d < ā T²`, and there `d/T²` ≤ ā), so from every state that met the
//! previous period's bounds the three bands intersect. Where they do not (the first period, a
//! restored snapshot, a q* reset, a state outside the limits), the acceleration band wins over
//! the position and velocity bounds and the jerk band yields to both: the bound becomes the
//! point of the acceleration band nearest the velocity interval, which moves the joint back at
//! the largest allowed acceleration. So the bounds are never crossed (`lower ≤ upper` always)
//! and the solution never jumps.

use crate::Model;
use serde::{Deserialize, Serialize};

/// libfranka's joint acceleration limits for the Panda (`rate_limiting.h`,
/// `kMaxJointAcceleration`) [rad/s²].
pub const PANDA_MAX_ACCELERATION: [f64; 7] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// libfranka's joint jerk limits for the Panda (`rate_limiting.h`, `kMaxJointJerk`) [rad/s³].
pub const PANDA_MAX_JERK: [f64; 7] = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];

/// How the limits become bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VelocityBoundSettings {
    /// Fraction of the URDF velocity limits the controller may command, in (0, 1]. Default 0.5.
    pub velocity_scale: f64,
    /// Time over which a joint may close the gap to its position limit \[s\] (the velocity damper
    /// `q̇ ≤ (q_max − q)/T`); ≥ the control period. Default 0.05 s.
    pub position_horizon: f64,
    /// Margin kept from each position limit \[rad\]. Default 0.01 rad.
    pub position_margin: f64,
    /// Per-joint limits of |q̈*| [rad/s²] (+∞ leaves a joint unbounded); `null` for none.
    /// Default libfranka's Panda table ([`PANDA_MAX_ACCELERATION`]); another robot gives its own.
    pub acceleration: Option<Vec<f64>>,
    /// Per-joint limits of |q⃛*| [rad/s³] (+∞ leaves a joint unbounded); `null` for none. Default
    /// libfranka's Panda table ([`PANDA_MAX_JERK`]). Jerk is bounded because a real Panda checks
    /// it (its reflexes stop the robot on a discontinuous command) and because the joint
    /// impedance turns a step in q̈* into a step in torque; it yields to the acceleration and
    /// position bounds where they conflict (the module docs).
    pub jerk: Option<Vec<f64>>,
}

impl Default for VelocityBoundSettings {
    fn default() -> Self {
        Self {
            velocity_scale: 0.5,
            position_horizon: 0.05,
            position_margin: 0.01,
            acceleration: Some(PANDA_MAX_ACCELERATION.to_vec()),
            jerk: Some(PANDA_MAX_JERK.to_vec()),
        }
    }
}

impl VelocityBoundSettings {
    /// `Err` unless every field is in its domain and the per-joint tables have `n` entries.
    pub fn validate(&self, n: Option<usize>) -> Result<(), crate::Error> {
        crate::check::positive("bounds.velocity_scale", self.velocity_scale)?;
        crate::check::within(
            "bounds.velocity_scale",
            self.velocity_scale,
            self.velocity_scale <= 1.0,
            "≤ 1",
        )?;
        crate::check::positive("bounds.position_horizon", self.position_horizon)?;
        crate::check::non_negative("bounds.position_margin", self.position_margin)?;
        for (what, table) in [
            ("bounds.acceleration", &self.acceleration),
            ("bounds.jerk", &self.jerk),
        ] {
            let Some(t) = table else { continue };
            if let Some(n) = n {
                if t.len() != n {
                    return Err(crate::Error::InvalidProblem(format!(
                        "{what} has {} entries but the model has {n} joints (the default is \
                         libfranka's Panda table: give this robot's limits, or null for none)",
                        t.len()
                    )));
                }
            }
            for (i, &v) in t.iter().enumerate() {
                if v.is_nan() || v <= 0.0 {
                    return Err(crate::Error::InvalidProblem(format!(
                        "{what}[{}] = {v}: must be > 0 (+inf for no limit)",
                        i + 1
                    )));
                }
            }
        }
        Ok(())
    }
}

/// The reference of the period just ended: the centres of the acceleration and jerk bands.
#[derive(Clone, Copy, Debug)]
pub struct PreviousMotion<'a> {
    /// q̇*ₖ₋₁ [rad/s].
    pub velocity: &'a [f64],
    /// q̈*ₖ₋₁ [rad/s²].
    pub acceleration: &'a [f64],
    /// The control period Δt \[s\].
    pub period: f64,
}

/// Writes the position and velocity bounds for configuration `q` (no acceleration or jerk
/// band): `max(−v̄, −b(q − q_min − m)) ≤ q̇ ≤ min(v̄, b(q_max − m − q))` with the viability bound
/// `b(d) = min(d/T, √(ā d))` for `d ≥ 0` and `b(d) = d/T` (drive back) beyond the limit; ā = ∞
/// without an acceleration table, which is the velocity damper alone. Allocation-free.
pub fn velocity_bounds_into(
    model: &Model,
    settings: &VelocityBoundSettings,
    q: &[f64],
    lower: &mut [f64],
    upper: &mut [f64],
) {
    for (i, j) in model.joints.iter().enumerate() {
        let (lo, hi) = velocity_interval(settings, j, i, q[i]);
        lower[i] = lo;
        upper[i] = hi;
    }
}

/// Writes the bounds of every limit for configuration `q` after the period `previous`: the
/// velocity interval of [`velocity_bounds_into`], the acceleration band around
/// `previous.velocity` (it wins where they do not meet), then the jerk band (it yields to both).
/// `lower ≤ upper` always. Allocation-free.
pub fn motion_bounds_into(
    model: &Model,
    settings: &VelocityBoundSettings,
    q: &[f64],
    previous: &PreviousMotion,
    lower: &mut [f64],
    upper: &mut [f64],
) {
    let dt = previous.period;
    for (i, j) in model.joints.iter().enumerate() {
        let velocity = velocity_interval(settings, j, i, q[i]);
        let (v, a) = (previous.velocity[i], previous.acceleration[i]);
        let amax = limit(&settings.acceleration, i);
        let jmax = limit(&settings.jerk, i);
        let acceleration = (v - amax * dt, v + amax * dt);
        let kept = nearest_part(acceleration, velocity);
        let jerk = (v + (a - jmax * dt) * dt, v + (a + jmax * dt) * dt);
        let (lo, hi) = nearest_part(kept, jerk);
        lower[i] = lo;
        upper[i] = hi;
    }
}

/// Entry `i` of an optional per-joint table, +∞ without one.
fn limit(table: &Option<Vec<f64>>, i: usize) -> f64 {
    table
        .as_ref()
        .and_then(|t| t.get(i).copied())
        .unwrap_or(f64::INFINITY)
}

/// The part of `want` inside `keep`; where they do not meet, the point of `keep` nearest `want`.
fn nearest_part(keep: (f64, f64), want: (f64, f64)) -> (f64, f64) {
    if want.1 < keep.0 {
        (keep.0, keep.0)
    } else if want.0 > keep.1 {
        (keep.1, keep.1)
    } else {
        (want.0.max(keep.0), want.1.min(keep.1))
    }
}

/// The viability bound `b(d)` on the speed towards a limit at distance `d` (module docs).
fn towards_limit(d: f64, horizon: f64, amax: f64) -> f64 {
    if d >= 0.0 {
        (d / horizon).min((amax * d).sqrt())
    } else {
        d / horizon
    }
}

fn velocity_interval(
    settings: &VelocityBoundSettings,
    j: &crate::multibody::Joint,
    i: usize,
    q: f64,
) -> (f64, f64) {
    let v = (settings.velocity_scale * j.limits.velocity).max(0.0);
    let (t, m) = (settings.position_horizon, settings.position_margin);
    let amax = limit(&settings.acceleration, i);
    let hi = towards_limit(j.limits.upper - m - q, t, amax).clamp(-v, v);
    let lo = (-towards_limit(q - (j.limits.lower + m), t, amax)).clamp(-v, v);
    // Both limits violated cannot happen for a sane model; keep the interval ordered anyway.
    let (lo, hi) = if lo <= hi {
        (lo, hi)
    } else {
        (0.5 * (lo + hi), 0.5 * (lo + hi))
    };
    (
        if lo.is_nan() { -v } else { lo },
        if hi.is_nan() { v } else { hi },
    )
}
