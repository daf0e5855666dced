//! A closed-loop run of a [`Controller`] against the [`RigidSim`]: the bookkeeping of
//! `preimpact simulate` (peaks, tracking error, one window per impact), so that the CLI only
//! parses arguments and prints what a run returns.

use super::{RigidSim, SimSettings};
use crate::control::{Controller, Targets};
use crate::{Data, Error, Payload};
use serde::Serialize;

/// How long after its first contact force an impact's peaks are collected \[s\].
pub const IMPACT_WINDOW: f64 = 0.1;

/// A simulator for `ctl`: its model at rest at `q0`, the scenario's payload hanging at the tool
/// frame, and the contact (the table) at the controller's contact point.
pub fn rig(ctl: &Controller, q0: &[f64], settings: SimSettings) -> Result<RigidSim, Error> {
    let model = ctl.model().clone();
    let scenario = ctl.scenario();
    let tool = model.frame_id(&scenario.tool_frame)?;
    let mut data = Data::new(&model);
    if let Some(p) = &scenario.payload {
        data.set_payload(&model, tool, Payload::from(p))?;
    }
    RigidSim::new(model, data, ctl.contact_frame(), q0, settings)
}

/// One control period of a run: what the controller commanded and where the robot went.
#[derive(Clone, Copy, Debug)]
pub struct Period<'a> {
    /// Time at the start of the period \[s\].
    pub t: f64,
    /// Joint positions at the end of the period \[rad\].
    pub q: &'a [f64],
    /// The torque applied over the period [N·m].
    pub tau: &'a [f64],
    /// Measured tool height at the start of the period \[m\].
    pub tool_z: f64,
    /// The planner's reference tool height \[m\].
    pub reference_z: f64,
    /// Normal contact force of the period's last substep \[N\].
    pub contact_force: f64,
    /// Planner phase code ([`crate::plan::Phase`] `as u8`).
    pub phase: u8,
    /// β in force.
    pub beta: f64,
    /// Dynamic impact measure w(q*) (eq. 12).
    pub w: f64,
    /// The observer's contact force estimate, world frame \[N\].
    pub contact_force_estimate: [f64; 3],
    /// The observer's external joint torques [N·m].
    pub external_torque: &'a [f64],
    /// The HQP's q̇* of the period [rad/s].
    pub dq_star: &'a [f64],
    /// Distance of the measured tool position from the planner's reference \[m\].
    pub tool_error: f64,
}

/// The peaks of one impact over [`IMPACT_WINDOW`] from its first contact force.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ImpactPeaks {
    /// Time of the first contact force \[s\].
    pub t: f64,
    /// Peak simulated contact force \[N\].
    pub peak_force: f64,
    /// Peak of the observer's contact force estimate along z \[N\].
    pub peak_force_estimate: f64,
    /// Peak |τ_i|, gravity included [N·m].
    pub peak_abs_tau: Vec<f64>,
    /// β at the first contact.
    pub beta: f64,
}

/// What a run reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunSummary {
    /// Control periods run.
    pub steps: usize,
    /// Impacts with detected contact.
    pub impacts_with_contact: u32,
    /// Impacts that overshot without contact.
    pub impacts_missed: u32,
    /// Peak |τ_i| over the run [N·m].
    pub peak_abs_tau: Vec<f64>,
    /// Peak contact force over the run \[N\].
    pub peak_contact_force: f64,
    /// RMS of the tool's distance from the planner's reference \[m\].
    pub tracking_rms: f64,
    /// How often q* was reset to the measured q.
    pub resyncs: u64,
    /// One entry per impact whose window closed within the run.
    pub impacts: Vec<ImpactPeaks>,
}

/// Runs `ctl` against `sim` for `duration` seconds from t = 0 with the default [`Targets`]
/// (the scenario's schedule requests the impacts), calling `each` after every period.
pub fn run<E: From<Error>>(
    ctl: &mut Controller,
    sim: &mut RigidSim,
    duration: f64,
    mut each: impl FnMut(&Period) -> Result<(), E>,
) -> Result<RunSummary, E> {
    let dt = ctl.scenario().control_period;
    let n = sim.model().nv;
    let steps = (duration / dt).round() as usize;
    let targets = Targets::default();
    let mut peak_tau = vec![0.0f64; n];
    let mut peak_force = 0.0f64;
    let mut track_sq = 0.0;
    let mut impacts = Vec::new();
    let mut window: Option<ImpactPeaks> = None;
    for k in 0..steps {
        let t = k as f64 * dt;
        let out = ctl.step(t, &sim.q, &sim.dq, &targets)?;
        let tau = out.tau.clone();
        let d = &out.diagnostics;
        let err: f64 = (0..3)
            .map(|i| (d.tool_position[i] - d.reference_position[i]).powi(2))
            .sum();
        track_sq += err;
        for i in 0..n {
            peak_tau[i] = peak_tau[i].max(tau[i].abs());
        }
        let (phase, beta, w, reference_z, tool_z) = (
            d.phase as u8,
            d.beta,
            d.w,
            d.reference_position[2],
            d.tool_position[2],
        );
        let (fhat, tau_ext) = (d.contact_force, d.external_torque.clone());
        let dq_star = d.dq_star.clone();
        sim.advance(&tau, dt)?;
        let force = sim.take_peak_force();
        peak_force = peak_force.max(force);
        if window.is_none() && force > 0.0 {
            window = Some(ImpactPeaks {
                t,
                peak_force: 0.0,
                peak_force_estimate: 0.0,
                peak_abs_tau: vec![0.0; n],
                beta,
            });
        }
        if let Some(w) = window.as_mut() {
            w.peak_force = w.peak_force.max(force);
            w.peak_force_estimate = w.peak_force_estimate.max(fhat[2]);
            for (p, t) in w.peak_abs_tau.iter_mut().zip(&tau) {
                *p = p.max(t.abs());
            }
            if t - w.t >= IMPACT_WINDOW {
                impacts.extend(window.take());
            }
        }
        each(&Period {
            t,
            q: &sim.q,
            tau: &tau,
            tool_z,
            reference_z,
            contact_force: sim.contact_force,
            phase,
            beta,
            w,
            contact_force_estimate: fhat,
            external_torque: &tau_ext,
            dq_star: &dq_star,
            tool_error: err.sqrt(),
        })?;
    }
    let counts = ctl.output().diagnostics.impacts;
    Ok(RunSummary {
        steps,
        impacts_with_contact: counts.contacts,
        impacts_missed: counts.missed,
        peak_abs_tau: peak_tau,
        peak_contact_force: peak_force,
        tracking_rms: (track_sq / steps.max(1) as f64).sqrt(),
        resyncs: ctl.state().resyncs,
        impacts,
    })
}
