use crate::{check, Error};
use serde::{Deserialize, Serialize};

/// What the controller needs to know about the surface it hits: the restitution coefficient `e`
/// of eq. 6/10, and the **force⇄impulse map** that turns the paper's desired impact *forces*
/// (20/25/30 N) into the *impulse* that eq. 10 relates to the approach speed.
///
/// The map is the contact's effective duration `T = ∫F dt / F_peak`, so a desired peak force `F`
/// asks for the impulse `‖F̂‖ = F · T`. How T depends on the impact follows from the contact law,
/// for a point of normal effective mass m hitting at speed v (`m = 1/(n̂ᵀ Ω n̂)`, eq. 11, for a
/// frictionless impact; up to `n̂ᵀ Ω⁻¹ n̂` when friction makes it stick,
/// [`crate::impact::NormalMass`]):
/// - a linear spring-damper of stiffness k [N/m] (a tool on wood, to first order): the contact is
///   a damped half-oscillation of `m` on k, `F_peak ∝ v √(k m)` and `‖F̂‖ = (1 + e) m v`, so
///   `T ∝ √(m/k)`: **exponent ½ in m, 0 in v**;
/// - a Hertzian contact `F = k δ^{3/2}`: `F_peak ∝ k^{2/5} m^{3/5} v^{6/5}`, so
///   `T ∝ m^{2/5} v^{−1/5}`;
/// - MuJoCo's soft contact, whose `solref` is an acceleration-level spring-damper (per unit
///   effective mass): the duration is the same for every mass and speed, exponents 0 and 0.
///
/// Pre-configuration changes m (that is its point), so the map is the power law
/// `T(m, v) = T₀ (m/m_ref)^a (v/v_ref)^b` with `T₀ = effective_duration` at the reference mass and
/// speed; a, b, m_ref and v_ref are identified with T₀ from calibration impacts that span a few
/// speeds and masses ([`crate::impact::identify`]). The defaults (a = b = 0) are a constant T.
/// Since `v = ‖F̂‖ / ((1 + e) m)` (eq. 10 along n̂), the impulse for a force solves
/// `‖F̂‖ = T₀ (m/m_ref)^a (‖F̂‖ / ((1 + e) m v_ref))^b F` in closed form
/// ([`ImpactMaterial::impulse_for_force`]; b < 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpactMaterial {
    /// Restitution coefficient `e = −v⁺/v⁻`, 0 (plastic) … 1 (elastic).
    pub restitution: f64,
    /// Effective contact duration `T₀ = impulse / peak force` at `reference_mass` and
    /// `reference_speed` \[s\], > 0.
    pub effective_duration: f64,
    /// Exponent a of the effective mass in T. Default 0.
    #[serde(default)]
    pub mass_exponent: f64,
    /// Exponent b of the approach speed in T, < 1. Default 0.
    #[serde(default)]
    pub speed_exponent: f64,
    /// m_ref \[kg\], > 0. Default 1.
    #[serde(default = "one")]
    pub reference_mass: f64,
    /// v_ref [m/s], > 0. Default 0.1.
    #[serde(default = "tenth")]
    pub reference_speed: f64,
    /// Coulomb friction coefficient μ ≥ 0 between the tool and the surface. 0 (the default) is the
    /// paper's frictionless impact (eq. 10, effective mass `1/(n̂ᵀΩn̂)`); with μ > 0 the impact may
    /// stick, and the normal effective mass grows up to `n̂ᵀΩ⁻¹n̂`
    /// ([`crate::impact::normal_effective_mass`]).
    #[serde(default)]
    pub friction: f64,
}

fn one() -> f64 {
    1.0
}

fn tenth() -> f64 {
    0.1
}

impl ImpactMaterial {
    /// The paper's wooden workbench: `e = 0.22` (identified in the paper). `T_eff = 0.01 s` is NOT
    /// from the paper (it reports no contact durations): it is a placeholder of the right order for
    /// a stiff tool on wood, to be replaced by [`crate::impact::identify`] on your own impacts.
    pub fn wood() -> Self {
        Self {
            restitution: 0.22,
            effective_duration: 0.01,
            mass_exponent: 0.0,
            speed_exponent: 0.0,
            reference_mass: 1.0,
            reference_speed: 0.1,
            friction: 0.0,
        }
    }

    /// Checks the domain of both parameters.
    pub fn validate(&self) -> Result<(), Error> {
        let e = self.restitution;
        check::within("restitution", e, (0.0..=1.0).contains(&e), "0 ≤ e ≤ 1")?;
        let t = self.effective_duration;
        check::within(
            "effective contact duration",
            t,
            t.is_finite() && t > 0.0,
            "finite and > 0 s",
        )?;
        check::positive("reference mass", self.reference_mass)?;
        check::positive("reference speed", self.reference_speed)?;
        check::non_negative("friction coefficient", self.friction)?;
        let a = self.mass_exponent;
        check::within(
            "mass exponent",
            a,
            a.is_finite() && a.abs() <= 2.0,
            "within [-2, 2] (linear contact 0.5, Hertz 0.4, MuJoCo 0)",
        )?;
        let b = self.speed_exponent;
        check::within(
            "speed exponent",
            b,
            b.is_finite() && (-2.0..=0.5).contains(&b),
            "within [-2, 0.5] (Hertz -0.2; the closed form needs < 1)",
        )?;
        Ok(())
    }

    /// The effective duration `T(m, v)` \[s\] of an impact of effective mass `m` \[kg\] at speed `v`
    /// [m/s].
    pub fn duration(&self, mass: f64, speed: f64) -> f64 {
        self.effective_duration
            * (mass / self.reference_mass).powf(self.mass_exponent)
            * (speed / self.reference_speed).powf(self.speed_exponent)
    }

    /// The impulse [N·s] that yields peak force `force` \[N\] for a point of effective mass `mass`
    /// \[kg\] along the normal: `‖F̂‖ = T(m, v) F` with `v = ‖F̂‖/((1 + e) m)`, solved in closed form,
    /// `‖F̂‖ = (T₀ F (m/m_ref)^a ((1 + e) m v_ref)^(−b))^(1/(1−b))`.
    pub fn impulse_for_force(&self, force: f64, mass: f64) -> f64 {
        let (a, b) = (self.mass_exponent, self.speed_exponent);
        let base = self.effective_duration
            * force
            * (mass / self.reference_mass).powf(a)
            * ((1.0 + self.restitution) * mass * self.reference_speed).powf(-b);
        base.powf(1.0 / (1.0 - b))
    }

    /// The peak force \[N\] of impulse `impulse` [N·s] for effective mass `mass` \[kg\].
    pub fn force_for_impulse(&self, impulse: f64, mass: f64) -> f64 {
        if impulse <= 0.0 {
            return 0.0;
        }
        let v = impulse / ((1.0 + self.restitution) * mass);
        impulse / self.duration(mass, v)
    }
}
