//! Offline identification of the restitution coefficient and of the force⇄impulse map from
//! recorded impacts, as the paper does for its wooden bench (Sec. IV-A, ref. [18]).
//!
//! Two inputs: a table of impacts (`v_before,v_after,peak_force,impulse`), or a raw log of the
//! contact normal's velocity and force (`t,v_n,f_n`), from which [`extract_impacts`] cuts the
//! impacts. Estimates are medians (50 % breakdown: a few bad impacts do not move them), with a
//! MAD-based spread.

use crate::Error;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One recorded impact, along the surface's outward normal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImpactSample {
    /// Normal velocity just before contact, `v⁻ < 0` when approaching [m/s].
    pub v_before: f64,
    /// Normal velocity just after separation, `v⁺ ≥ 0` [m/s].
    pub v_after: f64,
    /// Peak normal force [N].
    pub peak_force: f64,
    /// Normal impulse `∫F dt` over the contact [N·s].
    pub impulse: f64,
}

/// How impacts are cut out of a raw `t, v_n, f_n` log.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExtractionSettings {
    /// A contact starts when `f_n` rises above this [N] and ends when it falls back below half of
    /// it (hysteresis against sensor noise). Default 2 N.
    pub force_threshold: f64,
    /// Contacts closer than this are one impact (chattering bounces) [s]. Default 5 ms.
    pub merge_gap: f64,
    /// Time skipped on each side of the contact before velocities are fitted, so the fit does
    /// not see the force's ramp [s]. Default 2 ms.
    pub guard: f64,
    /// Length of the window before (after) the contact over which `v_n` is fitted by a straight
    /// line, extrapolated to the contact's start (end) [s]. Default 20 ms.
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

/// The identified parameters and how well the impacts agree on them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Identification {
    /// Median of `e_i = −v⁺_i / v⁻_i`.
    pub restitution: f64,
    /// 1.4826 · MAD of the `e_i` (a robust standard deviation).
    pub restitution_spread: f64,
    /// Median of `T_i = impulse_i / peak_force_i` [s].
    pub effective_duration: f64,
    /// 1.4826 · MAD of the `T_i` [s].
    pub effective_duration_spread: f64,
    /// Impacts used.
    pub impacts: usize,
    /// Impacts rejected (not approaching, no force, non-finite values), with the reason of each.
    pub rejected: Vec<String>,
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

/// Robust estimates of `e` and `T_eff` from a set of impacts; impacts that cannot be used are
/// listed in `rejected`. Errors when none is usable.
pub fn identify(samples: &[ImpactSample]) -> Result<Identification, Error> {
    let mut e = Vec::new();
    let mut t = Vec::new();
    let mut rejected = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        let finite = [s.v_before, s.v_after, s.peak_force, s.impulse]
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            rejected.push(format!("impact {}: non-finite value", i + 1));
        } else if s.v_before >= 0.0 {
            rejected.push(format!(
                "impact {}: v_before = {} does not approach the surface",
                i + 1,
                s.v_before
            ));
        } else if s.peak_force <= 0.0 || s.impulse <= 0.0 {
            rejected.push(format!("impact {}: no positive force/impulse", i + 1));
        } else {
            e.push(-s.v_after / s.v_before);
            t.push(s.impulse / s.peak_force);
        }
    }
    if e.is_empty() {
        return Err(Error::OutOfRange {
            what: "usable impacts",
            value: 0.0,
            expected: "at least one impact with v_before < 0 and positive force",
        });
    }
    let impacts = e.len();
    let (restitution, restitution_spread) = median_and_spread(e);
    let (effective_duration, effective_duration_spread) = median_and_spread(t);
    Ok(Identification {
        restitution,
        restitution_spread,
        effective_duration,
        effective_duration_spread,
        impacts,
        rejected,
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
pub fn extract_impacts(
    t: &[f64],
    v_n: &[f64],
    f_n: &[f64],
    s: &ExtractionSettings,
) -> Vec<ImpactSample> {
    let n = t.len().min(v_n.len()).min(f_n.len());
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
            });
        }
    }
    out
}

/// What an impact file held.
#[derive(Clone, Debug, PartialEq)]
pub enum ImpactFile {
    /// A table of impacts (`v_before,v_after,peak_force,impulse`).
    Table(Vec<ImpactSample>),
    /// A raw log (`t,v_n,f_n`): time, normal velocity, normal force.
    Log {
        /// Time [s], increasing.
        t: Vec<f64>,
        /// Normal velocity [m/s].
        v_n: Vec<f64>,
        /// Normal force [N].
        f_n: Vec<f64>,
    },
}

/// Reads an impact CSV; the header says which kind it is. Errors name the line.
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
    let table = ["v_before", "v_after", "peak_force", "impulse"];
    let log = ["t", "v_n", "f_n"];
    let is_table = header.iter().map(String::as_str).eq(table);
    if !is_table && !header.iter().map(String::as_str).eq(log) {
        return Err(err(
            1,
            format!(
                "header must be '{}' or '{}', got '{}'",
                table.join(","),
                log.join(","),
                header.join(",")
            ),
        ));
    }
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
    Ok(if is_table {
        ImpactFile::Table(
            rows.iter()
                .map(|r| ImpactSample {
                    v_before: r[0],
                    v_after: r[1],
                    peak_force: r[2],
                    impulse: r[3],
                })
                .collect(),
        )
    } else {
        ImpactFile::Log {
            t: rows.iter().map(|r| r[0]).collect(),
            v_n: rows.iter().map(|r| r[1]).collect(),
            f_n: rows.iter().map(|r| r[2]).collect(),
        }
    })
}
