//! Closed loop against the robot's own dynamics (the `sim` integrator, with a table): the
//! controller brings a 1.5 kg rotor to the pre-impact pose, approaches along −z at the speed the
//! impact model plans, detects the contact, retreats; the tool tracks the planned path, τ stays
//! within the Panda's limits, and the impact happens.

use preimpact::control::{Controller, Scenario, ScheduledImpact};
use preimpact::sim::{RigidSim, SimSettings, Table};
use preimpact::{Data, Payload};

const READY: [f64; 7] = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];

#[test]
fn a_planned_impact_in_closed_loop() {
    let scenario = Scenario {
        payload: Some(preimpact::control::PayloadSpec {
            mass: 1.5,
            com: [0.0, 0.0, 0.0],
            inertia: [[0.0; 3]; 3],
        }),
        schedule: vec![ScheduledImpact {
            t: 0.5,
            position: [0.5, 0.0, 0.1],
            normal: [0.0, 0.0, 1.0],
            force: 20.0,
            repetitions: 2,
        }],
        ..Scenario::default()
    };
    let dt = scenario.control_period;
    let mut ctl = Controller::new(scenario).unwrap();
    let model = ctl.model().clone();
    let tool = model.frame_id(preimpact::sample_models::PANDA_TCP).unwrap();
    let mut data = Data::new(&model);
    data.set_payload(
        &model,
        tool,
        Payload::point_mass(1.5, [0.0, 0.0, 0.0].into()),
    )
    .unwrap();
    let table = Table {
        height: 0.1,
        ..Table::default()
    };
    let mut sim = RigidSim::new(
        model.clone(),
        data,
        tool,
        &READY,
        SimSettings {
            table: Some(table),
            ..Default::default()
        },
    )
    .unwrap();
    let limits = model.effort_limit();
    let (mut err_sq, mut samples, mut max_err) = (0.0, 0usize, 0.0f64);
    let mut peak_force = 0.0f64;
    for k in 0..12_000 {
        let t = k as f64 * dt;
        let out = ctl.step(t, &sim.q, &sim.dq, &Default::default()).unwrap();
        for (i, tau) in out.tau.iter().enumerate() {
            assert!(
                tau.is_finite() && tau.abs() <= limits[i],
                "t = {t}: τ{} = {tau}",
                i + 1
            );
        }
        let d = &out.diagnostics;
        if matches!(d.phase as u8, 1 | 3) {
            // Moving to the pre-impact pose and approaching: free motion, tracked closely.
            let e: f64 = (0..3)
                .map(|i| (d.tool_position[i] - d.reference_position[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            err_sq += e * e;
            samples += 1;
            max_err = max_err.max(e);
        }
        let tau = out.tau.clone();
        sim.advance(&tau, dt).unwrap();
        peak_force = peak_force.max(sim.contact_force);
    }
    let d = &ctl.output().diagnostics;
    assert_eq!(
        (d.impacts.contacts, d.impacts.missed),
        (2, 0),
        "both impacts hit the table and were detected"
    );
    let rms = (err_sq / samples as f64).sqrt();
    assert!(
        rms < 0.002 && max_err < 0.006,
        "tracking RMS {rms} m, max {max_err} m"
    );
    assert!(
        peak_force > 1.0,
        "the tool hit the table (peak {peak_force} N)"
    );
    assert!(d.approach_speed > 0.0 && d.predicted_impulse > 0.0);
    assert_eq!(ctl.state().resyncs, 0);
}

#[test]
fn starting_outside_the_joint_limits_recovers() {
    // Joints 1 and 7 start 0.05 rad beyond their limits: the q̇ bounds must drive them back
    // (never make the HQP infeasible) and τ must stay within the limits meanwhile.
    let scenario = Scenario::default();
    let dt = scenario.control_period;
    let mut ctl = Controller::new(scenario).unwrap();
    let model = ctl.model().clone();
    let tool = model.frame_id(preimpact::sample_models::PANDA_TCP).unwrap();
    let mut q0 = READY;
    q0[0] = model.joints[0].limits.upper + 0.05;
    q0[6] = model.joints[6].limits.lower - 0.05;
    let data = Data::new(&model);
    let mut sim = RigidSim::new(
        model.clone(),
        data,
        tool,
        &q0,
        SimSettings {
            table: None,
            ..Default::default()
        },
    )
    .unwrap();
    let limits = model.effort_limit();
    let mut inside_at = None;
    for k in 0..3000 {
        let t = k as f64 * dt;
        let out = ctl.step(t, &sim.q, &sim.dq, &Default::default()).unwrap();
        for (i, tau) in out.tau.iter().enumerate() {
            assert!(
                tau.is_finite() && tau.abs() <= limits[i],
                "t = {t}: τ{} = {tau}",
                i + 1
            );
        }
        assert!(out
            .diagnostics
            .hqp_status
            .iter()
            .all(|s| *s == preimpact::hqp::LevelStatus::Optimal));
        let tau = out.tau.clone();
        sim.advance(&tau, dt).unwrap();
        let inside = model
            .joints
            .iter()
            .zip(&sim.q)
            .all(|(j, q)| *q >= j.limits.lower && *q <= j.limits.upper);
        if inside && inside_at.is_none() {
            inside_at = Some(t);
        }
    }
    let t_in = inside_at.expect("the joints came back inside their limits");
    assert!(t_in < 1.0, "back inside after {t_in} s");
    for (j, q) in model.joints.iter().zip(&sim.q) {
        assert!(
            *q >= j.limits.lower && *q <= j.limits.upper,
            "{} = {q} after 3 s",
            j.name
        );
    }
}
