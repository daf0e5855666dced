//! Offline identification of the restitution coefficient and of the force⇄impulse map from
//! recorded impacts, as the paper does for its wooden bench (Sec. IV-A, ref. [18]).
//!
//! Two inputs: a table of impacts (`v_before,v_after,peak_force,impulse[,m_eff]`), or a raw log
//! of the contact normal's velocity and force (`t,v_n,f_n[,m_eff]`), from which
//! [`extract_impacts`] cuts the impacts. `m_eff = 1/(n̂ᵀ Ω n̂)` (eq. 11) is the effective mass the
//! contact saw; without the column it is unknown.
//!
//! The estimator ([`identify`]):
//! - **restitution**: the median of `e_i = −v⁺_i / v⁻_i` (50 % breakdown: a few bad impacts do not
//!   move it), with 1.4826 · MAD as a robust standard deviation;
//! - **force⇄impulse map** `T(m, v) = T₀ (m/m_ref)^a (v/v_ref)^b` ([`ImpactMaterial`]): least
//!   squares on logs of the durations `T_i = P_i / peak_i`, where P_i is the impulse the
//!   controller's model attributes to the impact: with the masses known, eq. 10's
//!   `P_i = (1 + e) m_i |v⁻_i|` (e the median restitution), else the measured `∫F dt`. The map
//!   turns a desired peak force into eq. 10's impulse, which the controller inverts into an
//!   approach speed, so it must be calibrated against eq. 10's impulse: the measured ∫F dt also
//!   holds what the controller and gravity push through the contact while it lasts (in MuJoCo
//!   with Franka's gains, about a third more over a 15–25 ms contact), which eq. 10 does not
//!   model; a map of the measured impulse would ask for approaches that fast too;
//!   `ln T_i = ln T₀ + a ln(m_i/m_ref) + b ln(|v⁻_i|/v_ref) + r_i`,
//!   with m_ref and v_ref the geometric means of the impacts' m and |v⁻| (m_ref = 1 kg when the
//!   masses are unknown). The regressors are then centred, so `ln T₀` is the mean of `ln T_i`:
//!   T₀ is the duration at the calibration set's centre, and for a constant map the geometric
//!   mean of the T_i. An exponent is fitted only when its regressor spans enough to identify it
//!   (max/min ≥ [`MIN_SPAN`]); both are fitted only with ≥ 3 impacts and regressors that are not
//!   collinear (|corr(ln m, ln v)| < [`MAX_CORRELATION`]: calibrate with speed and configuration
//!   varied independently, not at a fixed desired impulse, which makes v ∝ 1/m). An exponent not
//!   fitted is 0, flagged `*_identified: false`, and `notes` says why.
//! - **outliers**: one pass of a fit on all usable impacts, then impacts whose log residual lies
//!   beyond `max(3 · 1.4826 · MAD, 0.1)` of the residuals' median are rejected (the 10 % floor
//!   keeps an exact fit, MAD ≈ 0, from rejecting rounding noise or a power law's misfit of a
//!   curved map), and the map is refitted on the rest; with fewer than 6 impacts nothing is
//!   rejected. A rejected impact is dropped from the restitution median too: every estimate is over
//!   the same impacts, listed in `samples`. One pass handles a minority of gross outliers (a
//!   double hit, a clipped force sensor); it is not a general robust regression.
//! - **domain**: an identified exponent outside [`ImpactMaterial::validate`]'s domain (a in
//!   [−2, 2], b in [−2, 0.5]) is an error, since the controller would refuse the map.

use super::ImpactMaterial;
use crate::Error;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Smallest max/min ratio of the impacts' effective masses (speeds) with which the mass (speed)
/// exponent is identified.
pub const MIN_SPAN: f64 = 1.1;

/// Largest |correlation| of `ln m` and `ln v` with which both exponents are identified; beyond it
/// the two effects cannot be told apart (a variance inflation of 1/(1 − 0.98²) ≈ 25).
pub const MAX_CORRELATION: f64 = 0.98;

/// Smallest log residual that is ever rejected as an outlier (10 %: a calibration's map has
/// curvature a power law does not follow exactly, which is not an outlier).
const REJECTION_FLOOR: f64 = 0.1;

/// Fewest impacts with which outliers are rejected: with fewer, one odd impact cannot be told
/// from the map's curvature (three impacts and two parameters leave one residual's freedom).
const MIN_FOR_REJECTION: usize = 6;

/// One recorded impact, along the surface's outward normal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImpactSample {
    /// Normal velocity just before contact, `v⁻ < 0` when approaching [m/s].
    pub v_before: f64,
    /// Normal velocity just after separation, `v⁺ ≥ 0` [m/s].
    pub v_after: f64,
    /// Peak normal force \[N\].
    pub peak_force: f64,
    /// Normal impulse `∫F dt` over the contact [N·s].
    pub impulse: f64,
    /// Effective mass along the normal `m_eff = 1/(n̂ᵀ Ω n̂)` (eq. 11) \[kg\], if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub effective_mass: Option<f64>,
}

/// How impacts are cut out of a raw `t, v_n, f_n` log.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExtractionSettings {
    /// A contact starts when `f_n` rises above this \[N\] and ends when it falls back below half of
    /// it (hysteresis against sensor noise). Default 2 N.
    pub force_threshold: f64,
    /// Contacts closer than this are one impact (chattering bounces) \[s\]. Default 5 ms.
    pub merge_gap: f64,
    /// Time skipped on each side of the contact before velocities are fitted, so the fit does
    /// not see the force's ramp \[s\]. Default 2 ms.
    pub guard: f64,
    /// Length of the window before (after) the contact over which `v_n` is fitted by a straight
    /// line, extrapolated to the contact's start (end) \[s\]. Default 20 ms.
    pub window: f64,
}

impl Default for ExtractionSettings {
    fn default() -> Self {
        Self {
            force_threshold: 2.0,
            merge_gap: 0.005,
            guard: 0.002,
            window: 0.02,
        }
    }
}

/// An impact the identification used, with its own restitution and duration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct IdentifiedImpact {
    /// `v⁻` [m/s].
    pub v_before: f64,
    /// `v⁺` [m/s].
    pub v_after: f64,
    /// Peak normal force \[N\].
    pub peak_force: f64,
    /// Normal impulse [N·s].
    pub impulse: f64,
    /// Effective mass \[kg\], if known.
    pub effective_mass: Option<f64>,
    /// `e_i = −v⁺/v⁻`.
    pub restitution: f64,
    /// `T_i = P_i / peak force` \[s\], P_i eq. 10's impulse `(1 + e) m_i |v⁻_i|` when the mass is
    /// known (e the identified restitution), else the measured impulse (module doc).
    pub duration: f64,
    /// `impulse / peak force` \[s\], the measured ratio.
    pub measured_duration: f64,
}

/// The identified parameters and how well the impacts agree on them (estimator: module doc).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Identification {
    /// Median of `e_i = −v⁺_i / v⁻_i`.
    pub restitution: f64,
    /// 1.4826 · MAD of the `e_i` (a robust standard deviation).
    pub restitution_spread: f64,
    /// T₀ of the fitted map, the duration at (`reference_mass`, `reference_speed`) \[s\]; with no
    /// exponent identified, the geometric mean of the `T_i = impulse_i / peak_force_i`.
    pub effective_duration: f64,
    /// T₀ · 1.4826 · MAD of the ratios `T_i / T(m_i, v_i)`: the impacts' robust scatter about the
    /// fitted map, in seconds at the reference point \[s\]. With no exponent identified this is
    /// 1.4826 · MAD of the `T_i`.
    pub effective_duration_spread: f64,
    /// Exponent a of the effective mass in T (0 when not identified).
    pub mass_exponent: f64,
    /// Exponent b of the approach speed in T (0 when not identified).
    pub speed_exponent: f64,
    /// m_ref: geometric mean of the used impacts' effective masses, 1 kg when unknown \[kg\].
    pub reference_mass: f64,
    /// v_ref: geometric mean of the used impacts' approach speeds |v⁻| [m/s].
    pub reference_speed: f64,
    /// Whether `mass_exponent` was fitted (else it is 0; `notes` says why).
    pub mass_exponent_identified: bool,
    /// Whether `speed_exponent` was fitted (else it is 0; `notes` says why).
    pub speed_exponent_identified: bool,
    /// Standard error of `mass_exponent` from the residuals (none when not identified or when no
    /// degree of freedom is left).
    pub mass_exponent_std_error: Option<f64>,
    /// Standard error of `speed_exponent`, as for the mass.
    pub speed_exponent_std_error: Option<f64>,
    /// RMS of the log residuals `ln T_i − ln T(m_i, v_i)`, i.e. the relative misfit of the map.
    pub duration_fit_rms: f64,
    /// Impacts used.
    pub impacts: usize,
    /// Impacts rejected (not approaching, no force, non-finite values, unknown or bad effective
    /// mass, outliers of the map fit), with the reason of each.
    pub rejected: Vec<String>,
    /// Why an exponent was not identified.
    pub notes: Vec<String>,
    /// The used impacts, in input order.
    pub samples: Vec<IdentifiedImpact>,
}

impl Identification {
    /// The material this identification implies, for the controller's force⇄impulse map, with
    /// the tool–surface friction coefficient `friction` (given, not identified: the one the
    /// samples' effective masses were computed with, [`crate::impact::normal_effective_mass`]);
    /// errors if it is outside [`ImpactMaterial::validate`]'s domain (e.g. `e > 1`).
    pub fn material(&self, friction: f64) -> Result<ImpactMaterial, Error> {
        let m = ImpactMaterial {
            restitution: self.restitution,
            effective_duration: self.effective_duration,
            mass_exponent: self.mass_exponent,
            speed_exponent: self.speed_exponent,
            reference_mass: self.reference_mass,
            reference_speed: self.reference_speed,
            friction,
        };
        m.validate()?;
        Ok(m)
    }
}

fn median(x: &mut [f64]) -> f64 {
    x.sort_by(f64::total_cmp);
    let n = x.len();
    if n % 2 == 1 {
        x[n / 2]
    } else {
        0.5 * (x[n / 2 - 1] + x[n / 2])
    }
}

fn median_and_spread(mut x: Vec<f64>) -> (f64, f64) {
    let m = median(&mut x);
    let mut dev: Vec<f64> = x.iter().map(|v| (v - m).abs()).collect();
    (m, 1.4826 * median(&mut dev))
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// `ln T(m, v)` fitted on logs (module doc): which exponents were fitted and why not.
struct MapFit {
    ln_t0: f64,
    reference_mass: f64,
    reference_speed: f64,
    mass_exponent: Option<f64>,
    speed_exponent: Option<f64>,
    mass_std_error: Option<f64>,
    speed_std_error: Option<f64>,
    residuals: Vec<f64>,
    notes: Vec<String>,
}

/// Least squares of `ln_t` on the centred `ln_m` (None: masses unknown) and `ln_v`.
fn fit_map(ln_m: Option<&[f64]>, ln_v: &[f64], ln_t: &[f64]) -> MapFit {
    let n = ln_t.len();
    let span = |x: &[f64]| {
        let (lo, hi) = x
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        (hi - lo).exp()
    };
    // A ratio of exactly MIN_SPAN passes despite rounding in exp(ln).
    let spans = |x: &[f64]| span(x) >= MIN_SPAN * (1.0 - 1e-12);
    let mut notes = Vec::new();
    let mean_m = ln_m.map_or(0.0, mean);
    let mean_v = mean(ln_v);
    let mut use_m = match ln_m {
        None => {
            notes.push(
                "mass exponent not identified (a = 0): the impacts carry no effective mass \
                 (add an m_eff column)"
                    .to_owned(),
            );
            false
        }
        Some(m) if !spans(m) => {
            notes.push(format!(
                "mass exponent not identified (a = 0): the effective masses span a ratio of \
                 {:.4}, below {MIN_SPAN} (calibrate in configurations of different m_eff)",
                span(m)
            ));
            false
        }
        Some(_) => true,
    };
    let mut use_v = spans(ln_v);
    if !use_v {
        notes.push(format!(
            "speed exponent not identified (b = 0): the approach speeds span a ratio of {:.4}, \
             below {MIN_SPAN} (calibrate at different speeds)",
            span(ln_v)
        ));
    }
    let x1: Vec<f64> = ln_m.map_or(vec![0.0; n], |m| m.iter().map(|v| v - mean_m).collect());
    let x2: Vec<f64> = ln_v.iter().map(|v| v - mean_v).collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let (s11, s22, s12) = (dot(&x1, &x1), dot(&x2, &x2), dot(&x1, &x2));
    if use_m && use_v {
        let r = s12 / (s11 * s22).sqrt();
        if n < 3 {
            notes.push(format!(
                "mass and speed exponents not identified (a = b = 0): {n} impacts cannot \
                 separate them (3 or more are needed)"
            ));
            (use_m, use_v) = (false, false);
        } else if r.abs() >= MAX_CORRELATION {
            notes.push(format!(
                "mass and speed exponents not identified (a = b = 0): ln m_eff and ln |v⁻| are \
                 collinear (correlation {r:.4}); vary speed and configuration independently"
            ));
            (use_m, use_v) = (false, false);
        }
    }
    let ln_t0 = mean(ln_t);
    let yc: Vec<f64> = ln_t.iter().map(|y| y - ln_t0).collect();
    let (g1, g2) = (dot(&x1, &yc), dot(&x2, &yc));
    // Normal equations of the centred problem and the inverse's diagonal (for the errors).
    let (a, b, inv11, inv22) = match (use_m, use_v) {
        (true, true) => {
            let det = s11 * s22 - s12 * s12;
            (
                (s22 * g1 - s12 * g2) / det,
                (s11 * g2 - s12 * g1) / det,
                s22 / det,
                s11 / det,
            )
        }
        (true, false) => (g1 / s11, 0.0, 1.0 / s11, 0.0),
        (false, true) => (0.0, g2 / s22, 0.0, 1.0 / s22),
        (false, false) => (0.0, 0.0, 0.0, 0.0),
    };
    let residuals: Vec<f64> = (0..n).map(|i| yc[i] - a * x1[i] - b * x2[i]).collect();
    let dof = n as isize - 1 - isize::from(use_m) - isize::from(use_v);
    let sigma2 = (dof > 0).then(|| dot(&residuals, &residuals) / dof as f64);
    MapFit {
        ln_t0,
        reference_mass: mean_m.exp(),
        reference_speed: mean_v.exp(),
        mass_exponent: use_m.then_some(a),
        speed_exponent: use_v.then_some(b),
        mass_std_error: sigma2.filter(|_| use_m).map(|s| (s * inv11).sqrt()),
        speed_std_error: sigma2.filter(|_| use_v).map(|s| (s * inv22).sqrt()),
        residuals,
        notes,
    }
}

/// Robust estimates of `e` and of the map `T(m, v)` from a set of impacts (estimator: module
/// doc); impacts that cannot be used are listed in `rejected`. Errors when none is usable, or
/// when an identified exponent is outside [`ImpactMaterial`]'s domain.
pub fn identify(samples: &[ImpactSample]) -> Result<Identification, Error> {
    let masses_known = samples.iter().any(|s| s.effective_mass.is_some());
    let mut used: Vec<(usize, IdentifiedImpact)> = Vec::new();
    let mut rejected = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        let finite = [s.v_before, s.v_after, s.peak_force, s.impulse]
            .iter()
            .all(|v| v.is_finite());
        let reason = if !finite {
            Some("non-finite value".to_owned())
        } else if s.v_before >= 0.0 {
            Some(format!(
                "v_before = {} does not approach the surface",
                s.v_before
            ))
        } else if s.peak_force <= 0.0 || s.impulse <= 0.0 {
            Some("no positive force/impulse".to_owned())
        } else {
            match s.effective_mass {
                None if masses_known => {
                    Some("effective mass unknown while other impacts have one".to_owned())
                }
                Some(m) if !(m.is_finite() && m > 0.0) => {
                    Some(format!("effective mass {m} is not finite and > 0 kg"))
                }
                _ => None,
            }
        };
        match reason {
            Some(r) => rejected.push(format!("impact {}: {r}", i + 1)),
            None => used.push((
                i,
                IdentifiedImpact {
                    v_before: s.v_before,
                    v_after: s.v_after,
                    peak_force: s.peak_force,
                    impulse: s.impulse,
                    effective_mass: s.effective_mass,
                    restitution: -s.v_after / s.v_before,
                    duration: s.impulse / s.peak_force,
                    measured_duration: s.impulse / s.peak_force,
                },
            )),
        }
    }
    if used.is_empty() {
        return Err(Error::OutOfRange {
            what: "usable impacts",
            value: 0.0,
            expected: "at least one impact with v_before < 0 and positive force",
        });
    }
    // Eq. 10's impulse with the set's median restitution, where the masses are known.
    let model_durations = |used: &mut [(usize, IdentifiedImpact)]| {
        if masses_known {
            let e = median_and_spread(used.iter().map(|(_, s)| s.restitution).collect()).0;
            for (_, s) in used.iter_mut() {
                let m = s.effective_mass.unwrap_or(f64::NAN);
                s.duration = (1.0 + e) * m * (-s.v_before) / s.peak_force;
            }
        }
    };
    model_durations(&mut used);
    let fit_of = |used: &[(usize, IdentifiedImpact)]| {
        let ln_m: Option<Vec<f64>> = masses_known.then(|| {
            used.iter()
                .map(|(_, s)| s.effective_mass.unwrap_or(1.0).ln())
                .collect()
        });
        let ln_v: Vec<f64> = used.iter().map(|(_, s)| (-s.v_before).ln()).collect();
        let ln_t: Vec<f64> = used.iter().map(|(_, s)| s.duration.ln()).collect();
        fit_map(ln_m.as_deref(), &ln_v, &ln_t)
    };
    let first = fit_of(&used);
    let (centre, sigma) = median_and_spread(first.residuals.clone());
    // Too few impacts to tell an outlier from the map's curvature: no rejection.
    let threshold = if used.len() >= MIN_FOR_REJECTION {
        (3.0 * sigma).max(REJECTION_FLOOR)
    } else {
        f64::INFINITY
    };
    let mut kept = Vec::with_capacity(used.len());
    for ((i, s), r) in used.into_iter().zip(&first.residuals) {
        if (r - centre).abs() > threshold {
            rejected.push(format!(
                "impact {}: duration {:.6} s is off the map fitted to all impacts by {:+.1} % \
                 (log residual {:+.3} beyond the outlier threshold ±{:.3})",
                i + 1,
                s.duration,
                100.0 * (r - centre).exp_m1(),
                r - centre,
                threshold
            ));
        } else {
            kept.push((i, s));
        }
    }
    model_durations(&mut kept);
    let fit = fit_of(&kept);
    for (what, value, domain, expected) in [
        (
            "identified mass exponent",
            fit.mass_exponent,
            -2.0..=2.0,
            "within [-2, 2], the domain ImpactMaterial accepts (the controller would refuse this \
             map; check the m_eff column's values and units)",
        ),
        (
            "identified speed exponent",
            fit.speed_exponent,
            -2.0..=0.5,
            "within [-2, 0.5], the domain ImpactMaterial accepts (the controller would refuse \
             this map; check the velocity and impulse columns)",
        ),
    ] {
        if let Some(v) = value {
            if !domain.contains(&v) {
                return Err(Error::OutOfRange {
                    what,
                    value: v,
                    expected,
                });
            }
        }
    }
    let effective_duration = fit.ln_t0.exp();
    let ratios: Vec<f64> = fit.residuals.iter().map(|r| r.exp()).collect();
    let rms = (fit.residuals.iter().map(|r| r * r).sum::<f64>() / kept.len() as f64).sqrt();
    let samples: Vec<IdentifiedImpact> = kept.into_iter().map(|(_, s)| s).collect();
    let (restitution, restitution_spread) =
        median_and_spread(samples.iter().map(|s| s.restitution).collect());
    Ok(Identification {
        restitution,
        restitution_spread,
        effective_duration,
        effective_duration_spread: effective_duration * median_and_spread(ratios).1,
        mass_exponent: fit.mass_exponent.unwrap_or(0.0),
        speed_exponent: fit.speed_exponent.unwrap_or(0.0),
        reference_mass: fit.reference_mass,
        reference_speed: fit.reference_speed,
        mass_exponent_identified: fit.mass_exponent.is_some(),
        speed_exponent_identified: fit.speed_exponent.is_some(),
        mass_exponent_std_error: fit.mass_std_error,
        speed_exponent_std_error: fit.speed_std_error,
        duration_fit_rms: rms,
        impacts: samples.len(),
        rejected,
        notes: fit.notes,
        samples,
    })
}
/// Least-squares line through `(t_j, v_j)` for `t_j` in `[a, b]`, evaluated at `at`.
fn line_fit(t: &[f64], v: &[f64], a: f64, b: f64, at: f64) -> Option<f64> {
    let (mut n, mut st, mut sv, mut stt, mut stv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (&tj, &vj) in t.iter().zip(v) {
        if tj >= a && tj <= b {
            let x = tj - at;
            n += 1.0;
            st += x;
            sv += vj;
            stt += x * x;
            stv += x * vj;
        }
    }
    if n < 2.0 {
        return None;
    }
    let det = n * stt - st * st;
    if det.abs() < 1e-300 {
        return Some(sv / n);
    }
    Some((stt * sv - st * stv) / det)
}

/// Cuts impacts out of a log of normal velocity `v_n` and normal force `f_n` over time `t`
/// (increasing). Each contact is a run with `f_n` above the threshold (down to half of it);
/// runs closer than `merge_gap` merge. For each: the impulse is the trapezoidal `∫ max(f_n, 0) dt`
/// from the last sample below the threshold before the run to the first after it; the peak is the
/// largest `f_n`; `v⁻` (`v⁺`) is a straight-line fit of `v_n` over `window` ending (starting)
/// `guard` before (after) the contact, both extrapolated to the force centroid `∫t f dt / ∫f dt`,
/// the instant at which the impulsive model (eq. 7, Δt → 0) places the jump. This removes the bias
/// that the free motion's acceleration (gravity, the controller) gives a plain average, and the
/// bias of evaluating the two sides at different, threshold-dependent instants. Impacts whose
/// windows hold fewer than two samples are skipped (reported by [`identify`] only if kept).
/// With an effective-mass series `m_eff` (eq. 11, one value per sample), an impact's mass is its
/// value at the contact's first sample above the threshold, the configuration the impact hit in.
pub fn extract_impacts(
    t: &[f64],
    v_n: &[f64],
    f_n: &[f64],
    m_eff: Option<&[f64]>,
    s: &ExtractionSettings,
) -> Vec<ImpactSample> {
    let n = t
        .len()
        .min(v_n.len())
        .min(f_n.len())
        .min(m_eff.map_or(usize::MAX, <[f64]>::len));
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut k = 0;
    while k < n {
        if f_n[k] > s.force_threshold {
            let start = k;
            while k + 1 < n && f_n[k + 1] > 0.5 * s.force_threshold {
                k += 1;
            }
            match runs.last_mut() {
                Some(last) if t[start] - t[last.1] < s.merge_gap => last.1 = k,
                _ => runs.push((start, k)),
            }
        }
        k += 1;
    }
    let mut out = Vec::new();
    for (a, b) in runs {
        let lo = a.saturating_sub(1);
        let hi = (b + 1).min(n - 1);
        let (mut impulse, mut moment) = (0.0, 0.0);
        for j in lo..hi {
            let p = 0.5 * (f_n[j].max(0.0) + f_n[j + 1].max(0.0)) * (t[j + 1] - t[j]);
            impulse += p;
            moment += p * 0.5 * (t[j] + t[j + 1]);
        }
        // The impulsive model puts the whole velocity jump at one instant: the force centroid.
        let t_c = if impulse > 0.0 {
            moment / impulse
        } else {
            0.5 * (t[a] + t[b])
        };
        let peak = f_n[a..=b].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (t_on, t_off) = (t[a], t[b]);
        let before = line_fit(
            &t[..n],
            &v_n[..n],
            t_on - s.guard - s.window,
            t_on - s.guard,
            t_c,
        );
        let after = line_fit(
            &t[..n],
            &v_n[..n],
            t_off + s.guard,
            t_off + s.guard + s.window,
            t_c,
        );
        if let (Some(v_before), Some(v_after)) = (before, after) {
            out.push(ImpactSample {
                v_before,
                v_after,
                peak_force: peak,
                impulse,
                effective_mass: m_eff.map(|m| m[a]),
            });
        }
    }
    out
}

/// What an impact file held.
#[derive(Clone, Debug, PartialEq)]
pub enum ImpactFile {
    /// A table of impacts (`v_before,v_after,peak_force,impulse[,m_eff]`).
    Table(Vec<ImpactSample>),
    /// A raw log (`t,v_n,f_n[,m_eff]`): time, normal velocity, normal force, effective mass.
    Log {
        /// Time \[s\], increasing.
        t: Vec<f64>,
        /// Normal velocity [m/s].
        v_n: Vec<f64>,
        /// Normal force \[N\].
        f_n: Vec<f64>,
        /// Effective mass along the normal (eq. 11) \[kg\], if the log has the column.
        m_eff: Option<Vec<f64>>,
    },
}

/// Reads an impact CSV; the header says which kind it is, and whether it has the optional last
/// column `m_eff` (finite and > 0 kg). Errors name the line (and the column).
pub fn read_impact_file(path: &Path) -> Result<ImpactFile, Error> {
    let err = |line: usize, message: String| Error::Recording {
        path: path.to_owned(),
        line,
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(0, e.to_string()))?;
    let mut lines = text.lines().enumerate();
    let header: Vec<String> = lines
        .next()
        .map(|(_, h)| h.split(',').map(|c| c.trim().to_owned()).collect())
        .ok_or_else(|| err(1, "empty file: expected a header".into()))?;
    const TABLE: [&str; 4] = ["v_before", "v_after", "peak_force", "impulse"];
    const LOG: [&str; 3] = ["t", "v_n", "f_n"];
    const MASS: &str = "m_eff";
    let kind = |columns: &[&str]| {
        let h: Vec<&str> = header.iter().map(String::as_str).collect();
        if h == columns {
            Some(false)
        } else if h.len() == columns.len() + 1
            && h[..columns.len()] == *columns
            && h[columns.len()] == MASS
        {
            Some(true)
        } else {
            None
        }
    };
    let (is_table, has_mass) = match (kind(&TABLE), kind(&LOG)) {
        (Some(m), _) => (true, m),
        (None, Some(m)) => (false, m),
        (None, None) => {
            return Err(err(
                1,
                format!(
                    "header must be '{}[,{MASS}]' or '{}[,{MASS}]', got '{}'",
                    TABLE.join(","),
                    LOG.join(","),
                    header.join(",")
                ),
            ))
        }
    };
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let row: Result<Vec<f64>, String> = line
            .split(',')
            .enumerate()
            .map(|(c, f)| match f.trim().parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(format!(
                    "column {} ('{}'): '{}' is not a finite number",
                    c + 1,
                    header.get(c).map_or("?", |s| s),
                    f.trim()
                )),
            })
            .collect();
        let row = row.map_err(|m| err(i + 1, m))?;
        if row.len() != header.len() {
            return Err(err(
                i + 1,
                format!("expected {} fields, got {}", header.len(), row.len()),
            ));
        }
        if has_mass {
            let (c, m) = (row.len(), row[row.len() - 1]);
            if m <= 0.0 {
                return Err(err(
                    i + 1,
                    format!("column {c} ('{MASS}'): effective mass {m} is not > 0 kg"),
                ));
            }
        }
        if !is_table {
            if let Some(last) = rows.last() {
                if row[0] <= last[0] {
                    return Err(err(
                        i + 1,
                        format!("time {} does not increase (previous {})", row[0], last[0]),
                    ));
                }
            }
        }
        rows.push(row);
    }
    if rows.is_empty() {
        return Err(err(0, "no rows after the header".into()));
    }
    let column = |c: usize| rows.iter().map(|r| r[c]).collect::<Vec<f64>>();
    Ok(if is_table {
        ImpactFile::Table(
            rows.iter()
                .map(|r| ImpactSample {
                    v_before: r[0],
                    v_after: r[1],
                    peak_force: r[2],
                    impulse: r[3],
                    effective_mass: has_mass.then(|| r[4]),
                })
                .collect(),
        )
    } else {
        ImpactFile::Log {
            t: column(0),
            v_n: column(1),
            f_n: column(2),
            m_eff: has_mass.then(|| column(3)),
        }
    })
}
