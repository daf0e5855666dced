//! The approach quintic goes only towards the surface (with a duration of `max(0.5 s, 2h/v)` it
//! once moved away first above ~0.12 m/s): a rest-to-v quintic with zero end accelerations
//! over the height h is monotone only while v·T ≤ 2.5 h.
//! For every speed the planner accepts, and any valid timing settings, the reference must go
//! only towards the surface, never faster than v, and reach the surface at exactly v.

mod common;
use nalgebra::{Matrix3, Vector3};
use preimpact::plan::{ImpactRequest, Phase, Planner, PlannerSettings, ToolState};
use preimpact::spatial::Se3;
use proptest::prelude::*;

/// Runs one approach at speed `v` and checks it; `Err` says what went wrong.
fn check_approach(s: PlannerSettings, v: f64) -> Result<(), String> {
    let surface = Vector3::new(0.5, 0.0, 0.0);
    let start = Se3::new(Matrix3::identity(), Vector3::new(0.4, 0.1, 0.3));
    let mut planner = Planner::new(s, start, 0.0);
    planner.request(ImpactRequest {
        position: surface,
        normal: Vector3::z(),
        force: 20.0,
        repetitions: 1,
    });
    // A tool far above the surface never meets it: the approach runs to its end.
    let far = ToolState {
        position: Vector3::new(0.5, 0.0, 1.0),
        velocity: Vector3::zeros(),
        force: Vector3::zeros(),
    };
    let mut speed = |_: &ImpactRequest| v;
    planner.update(0.0, &far, &mut speed);
    let t0 = s.move_duration;
    let r = planner.update(t0, &far, &mut speed);
    if r.phase != Phase::Approach || r.approach_speed != v {
        return Err(format!("no approach at {v} m/s: {r:?}"));
    }
    let duration = s.min_approach_duration.max(2.0 * s.pre_impact_height / v);
    let n = 4000;
    let mut height = r.pose.translation.z;
    if (height - s.pre_impact_height).abs() > 1e-12 {
        return Err(format!("starts at {height} m, not at h"));
    }
    for k in 1..n {
        let t = t0 + duration * k as f64 / n as f64;
        let r = planner.update(t, &far, &mut speed);
        let z = r.pose.translation.z;
        let vz = r.twist[2];
        if r.phase != Phase::Approach {
            return Err(format!("left the approach at t = {t}: {:?}", r.phase));
        }
        if z > height + 1e-12 {
            return Err(format!(
                "moves away from the surface at t = {t}: {height} → {z} m"
            ));
        }
        if z < -1e-12 {
            return Err(format!("passes the surface early at t = {t}: z = {z}"));
        }
        if !(-v * (1.0 + 1e-9) <= vz && vz <= 1e-12) {
            return Err(format!("normal velocity {vz} at t = {t} outside [-{v}, 0]"));
        }
        height = z;
    }
    // The quintic's end, just before the approach turns into the press.
    let before = 1e-9 * duration;
    let r = planner.update(t0 + duration - before, &far, &mut speed);
    let vz = r.twist[2];
    if (r.pose.translation.z - v * before).abs() > 1e-12 || (-vz - v).abs() > 1e-9 * v {
        return Err(format!(
            "at the surface: z = {}, speed {} instead of {v}",
            r.pose.translation.z, -vz
        ));
    }
    Ok(())
}

#[test]
fn the_default_fastest_and_slowest_approaches_are_monotone() {
    let s = PlannerSettings::default();
    for v in [
        s.min_approach_speed,
        0.1,
        0.12,
        0.15,
        0.2,
        s.max_approach_speed,
    ] {
        check_approach(s, v).unwrap();
    }
}

proptest! {
    #![proptest_config(common::proptest_cases(64))]

    /// The default settings over their whole speed range.
    #[test]
    fn every_accepted_speed_gives_a_monotone_approach(
        x in 0.0..=1.0f64,
    ) {
        let s = PlannerSettings::default();
        let v = s.min_approach_speed + x * (s.max_approach_speed - s.min_approach_speed);
        prop_assert!(check_approach(s, v).is_ok(), "{:?}", check_approach(s, v));
    }

    /// Other heights, shortest durations and speed ranges.
    #[test]
    fn any_valid_timing_gives_a_monotone_approach(
        h in 0.005..0.1f64,
        min_duration in 0.01..2.0f64,
        lo in 0.01..0.2f64,
        span in 0.0..1.0f64,
        x in 0.0..=1.0f64,
    ) {
        let s = PlannerSettings {
            pre_impact_height: h,
            min_approach_duration: min_duration,
            min_approach_speed: lo,
            max_approach_speed: lo + span,
            ..PlannerSettings::default()
        };
        s.validate().unwrap();
        let v = lo + x * span;
        prop_assert!(check_approach(s, v).is_ok(), "{:?}", check_approach(s, v));
    }
}
