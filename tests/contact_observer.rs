//! The momentum observer (De Luca) and contact detection by force, in closed loop against the
//! built-in simulator (`sim`, the robot's own dynamics and a Hunt–Crossley table): surfaces 1 cm
//! above and below the nominal one are found within 5 ms of the first touch, free motion at the
//! Panda's speeds stays below the threshold, and the estimate matches the simulator's true contact
//! force while pressing steadily. `cargo nextest run --test contact_observer --no-capture` prints
//! the figures.

mod common;

use preimpact::control::{Controller, PayloadSpec, Scenario, ScheduledImpact};
use preimpact::plan::{ContactDetection, Phase};
use preimpact::sim::{RigidSim, Table};
use preimpact::Data;

const READY: [f64; 7] = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];
const NOMINAL: f64 = 0.1;
const MASS: f64 = 0.75;

fn scenario(schedule: Vec<ScheduledImpact>) -> Scenario {
    Scenario {
        payload: Some(PayloadSpec {
            mass: MASS,
            com: [0.0; 3],
            inertia: [[0.0; 3]; 3],
        }),
        schedule,
        ..Scenario::default()
    }
}

fn impact_at(t: f64, force: f64) -> ScheduledImpact {
    ScheduledImpact {
        t,
        position: [0.5, 0.0, NOMINAL],
        normal: [0.0, 0.0, 1.0],
        force,
        repetitions: 1,
    }
}

fn rig(scenario: Scenario, table: Option<Table>) -> (Controller, RigidSim) {
    common::closed_loop_rig(scenario, MASS, &READY, table)
}

struct Touch {
    /// Start of the control period in which the tool first touched [s].
    touch: f64,
    /// Time of the step that switched the planner to Retreat [s].
    detected: f64,
    /// Estimated normal force at detection [N].
    estimate: f64,
    misses: u32,
}

/// One impact on a table at `height`; `None` if the tool never touched within 10 s.
fn one_impact(height: f64, detection: ContactDetection) -> Option<Touch> {
    let mut sc = scenario(vec![impact_at(0.2, 20.0)]);
    sc.planner.contact_detection = detection;
    let dt = sc.control_period;
    let table = Table {
        height,
        ..Table::default()
    };
    let (mut ctl, mut sim) = rig(sc, Some(table));
    let mut touch = None;
    for k in 0..10_000 {
        let t = k as f64 * dt;
        let out = ctl.step(t, &sim.q, &sim.dq, &Default::default()).unwrap();
        let d = &out.diagnostics;
        if let Some(t0) = touch {
            if d.phase == Phase::Retreat {
                return Some(Touch {
                    touch: t0,
                    detected: t,
                    estimate: d.contact_force[2],
                    misses: d.impacts.missed,
                });
            }
        }
        let tau = out.tau.clone();
        sim.advance(&tau, dt).unwrap();
        if touch.is_none() && sim.take_peak_force() > 0.0 {
            touch = Some(t);
        }
    }
    touch.map(|t0| Touch {
        touch: t0,
        detected: f64::INFINITY,
        estimate: f64::NAN,
        misses: 0,
    })
}

#[test]
fn surfaces_off_the_nominal_height_are_found_within_5_ms() {
    for offset in [0.01, 0.0, -0.01] {
        let t = one_impact(NOMINAL + offset, ContactDetection::Force)
            .unwrap_or_else(|| panic!("surface at {offset:+} m: never touched"));
        let delay = t.detected - t.touch;
        println!(
            "surface {:+5.1} mm: touched at {:.3} s, detected {:.1} ms later, f̂_z = {:.1} N",
            offset * 1e3,
            t.touch,
            delay * 1e3,
            t.estimate
        );
        assert!(
            delay <= 0.005 + 1e-9,
            "surface at {offset:+} m: detected {delay} s after the first touch"
        );
        assert_eq!(t.misses, 0, "surface at {offset:+} m counted as a miss");
    }
}

#[test]
fn the_band_test_alone_misses_a_surface_1_cm_high() {
    // The older detection (kept as an option): a surface above the band is never a contact, the
    // tool stays pressed until the reference's overshoot ends the approach as a miss.
    let t = one_impact(NOMINAL + 0.01, ContactDetection::Band).expect("touched");
    assert!(
        t.detected - t.touch > 0.05,
        "the band test found it after {} s",
        t.detected - t.touch
    );
}

#[test]
fn free_motion_at_the_pandas_speeds_stays_below_the_threshold() {
    for move_duration in [3.0, 1.0] {
        // No table: moves to a pre-impact pose 0.25 m away and approaches a surface that is not
        // there (the miss path runs too).
        let mut sc = scenario(vec![ScheduledImpact {
            position: [0.3, 0.3, 0.25],
            ..impact_at(0.1, 30.0)
        }]);
        sc.planner.move_duration = move_duration;
        let threshold = sc.planner.contact_force_threshold;
        let dt = sc.control_period;
        let (mut ctl, mut sim) = rig(sc, None);
        let (mut worst, mut fastest, mut tool_speed) = (0.0_f64, 0.0_f64, 0.0_f64);
        for k in 0..(1000.0 * (move_duration + 3.0)) as usize {
            let t = k as f64 * dt;
            let out = ctl.step(t, &sim.q, &sim.dq, &Default::default()).unwrap();
            let d = &out.diagnostics;
            let f = d.contact_force;
            worst = worst.max((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
            fastest = sim.dq.iter().fold(fastest, |m, v| m.max(v.abs()));
            let v = &d.tool_velocity;
            tool_speed = tool_speed.max((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
            let tau = out.tau.clone();
            sim.advance(&tau, dt).unwrap();
        }
        println!(
            "free motion ({move_duration} s move): max |f̂| = {worst:.3} N, max |q̇| = {fastest:.2} rad/s, max tool speed {tool_speed:.2} m/s"
        );
        assert!(fastest > 0.3, "the motion is not fast: {fastest} rad/s");
        assert!(
            worst < threshold / 3.0,
            "free motion: |f̂| reached {worst} N (threshold {threshold} N)"
        );
    }
}

#[test]
fn the_estimate_matches_the_true_force_while_pressing() {
    // Hold the ready pose, raise the table 1 cm into the tool over 2 s, hold 2 s: the joint
    // impedance presses back with a steady force.
    let sc = scenario(vec![]);
    let dt = sc.control_period;
    let (mut ctl, mut sim) = rig(sc, None);
    let z0 = sim.tool_position().z;
    let mut worst = 0.0_f64;
    let mut last = (0.0, 0.0);
    for k in 0..5000 {
        let t = k as f64 * dt;
        let rise = (t - 0.5).clamp(0.0, 2.0) / 2.0;
        sim.set_table(Some(Table {
            height: z0 - 0.001 + 0.011 * rise,
            ..Table::default()
        }));
        let out = ctl.step(t, &sim.q, &sim.dq, &Default::default()).unwrap();
        let f = out.diagnostics.contact_force;
        let tau = out.tau.clone();
        sim.advance(&tau, dt).unwrap();
        if t > 4.0 {
            let truth = sim.contact_force;
            worst = worst.max((f[2] - truth).abs() / truth);
            last = (f[2], truth);
            assert!(
                f[0].abs() < 0.05 * truth && f[1].abs() < 0.05 * truth,
                "t = {t}: lateral estimate {f:?} for a vertical {truth} N"
            );
        }
    }
    println!(
        "steady pressing: f̂_z = {:.3} N, simulator {:.3} N, worst relative error over the last second {:.2} %",
        last.0,
        last.1,
        worst * 100.0
    );
    assert!(last.1 > 5.0, "the table barely presses: {} N", last.1);
    assert!(worst < 0.05, "estimate off by {:.1} %", worst * 100.0);
}

#[test]
fn an_observer_gain_beyond_the_control_rate_is_refused() {
    let mut sc = scenario(vec![]);
    sc.observer.gain = 1500.0; // K_O · 1 ms > 1: the explicit update would overshoot
    let err = Controller::new(sc).err().expect("refused").to_string();
    assert!(err.contains("observer.gain"), "{err}");
}

#[test]
fn the_contact_point_is_where_the_scenario_puts_it() {
    // A rotor face 12.5 mm beyond the TCP along tool z (the tool points down): the controller plans
    // and watches that point, so an impact at the table's height touches the table with the face
    // while the TCP stays 12.5 mm above it.
    let mut sc = scenario(vec![impact_at(0.2, 20.0)]);
    sc.contact_offset = [0.0, 0.0, 0.0125];
    let dt = sc.control_period;
    let table = Table {
        height: NOMINAL,
        ..Table::default()
    };
    let (mut ctl, mut sim) = rig(sc, Some(table));
    let model = ctl.model().clone();
    let tcp = model.frame_id(preimpact::sample_models::PANDA_TCP).unwrap();
    let face = model
        .frame_id(&format!("{}_contact", preimpact::sample_models::PANDA_TCP))
        .unwrap();
    assert_eq!(
        ctl.contact_frame(),
        face,
        "the simulator's table touches the face"
    );
    let mut check = Data::new(&model);
    let mut touched = None;
    for k in 0..8000 {
        let t = k as f64 * dt;
        let out = ctl.step(t, &sim.q, &sim.dq, &Default::default()).unwrap();
        let d = out.diagnostics.clone();
        preimpact::algorithm::forward_kinematics(&model, &mut check, &sim.q).unwrap();
        let p_tcp = preimpact::algorithm::frame_placement(&model, &check, tcp);
        let p_face = p_tcp.act_point(&nalgebra::Vector3::new(0.0, 0.0, 0.0125));
        for i in 0..3 {
            assert!(
                (d.tool_position[i] - p_face[i]).abs() < 1e-12,
                "the controller's tool point is not the face"
            );
        }
        let tau = out.tau.clone();
        sim.advance(&tau, dt).unwrap();
        if touched.is_none() && sim.take_peak_force() > 0.0 {
            touched = Some((p_tcp.translation.z, p_face.z));
        }
    }
    let (tcp_z, face_z) = touched.expect("the face never touched the table");
    assert!(
        (face_z - NOMINAL).abs() < 1e-3,
        "face at {face_z} m on touching"
    );
    assert!((tcp_z - NOMINAL - 0.0125).abs() < 1e-3, "TCP at {tcp_z} m");
    let impacts = ctl.output().diagnostics.impacts;
    assert_eq!((impacts.contacts, impacts.missed), (1, 0));
}
