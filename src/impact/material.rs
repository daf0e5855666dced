use crate::Error;
use serde::{Deserialize, Serialize};

/// What the controller needs to know about the surface it hits: the restitution coefficient `e`
/// of eq. 6/10, and the **force⇄impulse map** that turns the paper's desired impact *forces*
/// (20/25/30 N) into the *impulse* that eq. 10 relates to the approach speed.
///
/// The map is an effective contact duration `T_eff = ∫F dt / F_peak`: a desired peak force `F`
/// asks for the impulse `‖F̂‖ = F · T_eff`. For a contact that behaves like a linear spring-damper
/// (the usual model of a robot tool on a wooden bench), peak force and impulse both scale with the
/// approach speed, so `T_eff` is a constant of the material and the tool, like `e`; it is
/// identified from recorded impacts in the same offline experiments that give `e` (the paper
/// identifies `e ≈ 0.22` for wood this way) — see [`crate::impact::identify`]. For a Hertzian
/// contact `T_eff` drifts weakly with speed (∝ v^(−1/5)); identify it near the speeds you use.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpactMaterial {
    /// Restitution coefficient `e = −v⁺/v⁻`, 0 (plastic) … 1 (elastic).
    pub restitution: f64,
    /// Effective contact duration `T_eff = impulse / peak force` [s], > 0.
    pub effective_duration: f64,
}

impl ImpactMaterial {
    /// The paper's wooden workbench: `e = 0.22` (identified in the paper). `T_eff = 0.01 s` is NOT
    /// from the paper (it reports no contact durations): it is a placeholder of the right order for
    /// a stiff tool on wood, to be replaced by [`crate::impact::identify`] on your own impacts.
    pub fn wood() -> Self {
        Self {
            restitution: 0.22,
            effective_duration: 0.01,
        }
    }

    /// Checks the domain of both parameters.
    pub fn validate(&self) -> Result<(), Error> {
        if !(0.0..=1.0).contains(&self.restitution) {
            return Err(Error::OutOfRange {
                what: "restitution",
                value: self.restitution,
                expected: "0 ≤ e ≤ 1",
            });
        }
        if !(self.effective_duration.is_finite() && self.effective_duration > 0.0) {
            return Err(Error::OutOfRange {
                what: "effective contact duration",
                value: self.effective_duration,
                expected: "finite and > 0 s",
            });
        }
        Ok(())
    }

    /// The impulse [N·s] that yields peak force `force` [N].
    pub fn impulse_for_force(&self, force: f64) -> f64 {
        force * self.effective_duration
    }

    /// The peak force [N] of impulse `impulse` [N·s].
    pub fn force_for_impulse(&self, impulse: f64) -> f64 {
        impulse / self.effective_duration
    }
}
