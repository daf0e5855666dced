use serde::{Deserialize, Serialize};

/// How joint accelerations are estimated from recorded velocities.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DerivativeSettings {
    /// Half-width of the time window around each sample \[s\]. Default 0.1 s (see `replay_dynamics` for how it was chosen).
    pub half_window: f64,
    /// Degree of the local polynomial (≥ 1). Default 2.
    pub degree: usize,
}

impl Default for DerivativeSettings {
    fn default() -> Self {
        Self {
            half_window: 0.1,
            degree: 2,
        }
    }
}

/// Derivative of sampled signals with non-uniform time stamps by local polynomial regression:
/// at each sample `k`, the samples with `|t_j − t_k| ≤ half_window` are fitted by least squares
/// with a polynomial of `degree` in `(t − t_k)`, and its slope at `t_k` is the estimate. On a
/// uniform grid this is exactly the Savitzky–Golay derivative filter; on the recording's jittery
/// grid (gaps up to ~9 ms) it uses the true time stamps instead of a resample, so gaps neither
/// distort the time axis nor need interpolated data. Near the ends the window is one-sided.
///
/// `x[k]` is the vector of signals at sample `k`; the result has the same shape.
pub fn local_polynomial_derivative(
    t: &[f64],
    x: &[Vec<f64>],
    settings: &DerivativeSettings,
) -> Vec<Vec<f64>> {
    let deg = settings.degree.max(1);
    let p = deg + 1;
    let n = t.len();
    let dim = x.first().map_or(0, Vec::len);
    let mut out = vec![vec![0.0; dim]; n];
    let (mut lo, mut hi) = (0usize, 0usize);
    let mut ata = nalgebra::DMatrix::<f64>::zeros(p, p);
    let mut atb = nalgebra::DMatrix::<f64>::zeros(p, dim);
    let mut powers = vec![0.0; p];
    for k in 0..n {
        while t[k] - t[lo] > settings.half_window {
            lo += 1;
        }
        while hi + 1 < n && t[hi + 1] - t[k] <= settings.half_window {
            hi += 1;
        }
        // Too few samples for the degree: widen symmetrically until the fit is determined.
        let (mut a, mut b) = (lo, hi);
        while b - a < p && (a > 0 || b + 1 < n) {
            a = a.saturating_sub(1);
            b = (b + 1).min(n - 1);
        }
        ata.fill(0.0);
        atb.fill(0.0);
        // Scale time to the window so the normal equations stay well conditioned.
        let scale = settings.half_window.max(1e-6);
        for j in a..=b {
            let s = (t[j] - t[k]) / scale;
            powers[0] = 1.0;
            for d in 1..p {
                powers[d] = powers[d - 1] * s;
            }
            for r in 0..p {
                for c in 0..p {
                    ata[(r, c)] += powers[r] * powers[c];
                }
                for c in 0..dim {
                    atb[(r, c)] += powers[r] * x[j][c];
                }
            }
        }
        if let Some(sol) = ata.clone().cholesky().map(|ch| ch.solve(&atb)) {
            for c in 0..dim {
                out[k][c] = sol[(1, c)] / scale;
            }
        }
    }
    out
}
