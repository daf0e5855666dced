use super::{local_polynomial_derivative, DerivativeSettings, Recording};
use crate::algorithm::rnea;
use crate::{check, Data, Error, GazFriction, Model};
use serde::Serialize;

/// Per-joint residual of the inverse-dynamics model against measured torques.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayReport {
    /// RMS of `τ_measured − τ_model` per joint [N·m].
    pub rms: Vec<f64>,
    /// Number of samples compared.
    pub samples: usize,
}

/// Replays a recording through `τ_model = RNEA(q, q̇, q̈̂) + τ_f(q̇)` (friction optional), with
/// q̈̂ from [`local_polynomial_derivative`] of the recorded q̇, and returns the per-joint RMS
/// residual against the recorded torques over all samples.
pub fn replay_dynamics(
    model: &Model,
    data: &mut Data,
    friction: Option<&GazFriction>,
    rec: &Recording,
    settings: &DerivativeSettings,
) -> Result<ReplayReport, Error> {
    check::size("recording joints", rec.nv, model.nv)?;
    if let Some(f) = friction {
        check::size("friction joints", f.len(), model.nv)?;
    }
    let ddq = local_polynomial_derivative(&rec.t, &rec.dq, settings);
    let mut sum = vec![0.0; model.nv];
    let mut tau_f = vec![0.0; model.nv];
    for (((q, dq), ddq), tau) in rec.q.iter().zip(&rec.dq).zip(&ddq).zip(&rec.tau) {
        rnea(model, data, q, dq, ddq)?;
        if let Some(f) = friction {
            f.torque_into(dq, &mut tau_f)?;
        }
        for (i, s) in sum.iter_mut().enumerate() {
            let r = tau[i] - data.tau[i] - tau_f[i];
            *s += r * r;
        }
    }
    let n = rec.len() as f64;
    Ok(ReplayReport {
        rms: sum.iter().map(|s| (s / n).sqrt()).collect(),
        samples: rec.len(),
    })
}
