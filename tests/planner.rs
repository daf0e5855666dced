//! The impact sequence: a tool that follows the reference exactly but cannot pass a table at
//! z = 0 goes to the pre-impact pose, approaches along −n̂ reaching the requested speed at the
//! surface, detects the contact, retreats, and repeats `repetitions` times `impact_period`
//! apart; a tool with no surface under it overshoots by at most the allowed depth and retreats.

use nalgebra::{Matrix3, Vector3};
use preimpact::plan::{ImpactRequest, Phase, Planner, PlannerSettings, ToolState};
use preimpact::spatial::Se3;

const DT: f64 = 0.001;

struct Run {
    phases: Vec<(f64, Phase)>,
    speed_at_surface: Vec<f64>,
    lowest: f64,
    counts: (u32, u32),
    asked: usize,
}

fn run(table: bool, repetitions: u32, duration: f64) -> Run {
    let settings = PlannerSettings::default();
    let start = Se3::new(Matrix3::identity(), Vector3::new(0.4, 0.1, 0.3));
    let mut planner = Planner::new(settings, start, 0.0);
    planner.request(ImpactRequest {
        position: Vector3::new(0.5, 0.0, 0.0),
        normal: Vector3::z(),
        force: 20.0,
        repetitions,
    });
    let mut tool = ToolState {
        position: start.translation,
        velocity: Vector3::zeros(),
        force: Vector3::zeros(),
    };
    let mut out = Run {
        phases: vec![],
        speed_at_surface: vec![],
        lowest: f64::INFINITY,
        counts: (0, 0),
        asked: 0,
    };
    let mut asked = 0;
    let mut last = None;
    let mut prev_ref_z = f64::INFINITY;
    let steps = (duration / DT) as usize;
    for k in 0..steps {
        let t = k as f64 * DT;
        let r = planner.update(t, &tool, &mut |req| {
            asked += 1;
            assert_eq!(req.force, 20.0);
            0.03
        });
        if last != Some(r.phase) {
            out.phases.push((t, r.phase));
            last = Some(r.phase);
        }
        // The tool follows the reference, stopped by the table.
        let mut p = r.pose.translation;
        let mut v = r.twist.fixed_rows::<3>(0).into_owned();
        if p.z < 0.0 && prev_ref_z >= 0.0 {
            out.speed_at_surface.push(-v.z);
        }
        prev_ref_z = p.z;
        // The table stops it and pushes back (the force the controller's observer would see).
        let mut force = Vector3::zeros();
        if table && p.z < 0.0 {
            p.z = 0.0;
            v.z = 0.0;
            force.z = 10.0;
        }
        out.lowest = out.lowest.min(p.z);
        tool = ToolState {
            position: p,
            velocity: v,
            force,
        };
    }
    out.counts = planner.counts().into();
    out.asked = asked;
    out
}

#[test]
fn three_impacts_with_contact_three_seconds_apart() {
    let r = run(true, 3, 16.0);
    assert_eq!(r.counts, (3, 0), "phases {:?}", r.phases);
    assert_eq!(r.asked, 3, "the impact model is asked once per approach");
    let approaches: Vec<f64> = r
        .phases
        .iter()
        .filter(|(_, p)| *p == Phase::Approach)
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(approaches.len(), 3);
    for w in approaches.windows(2) {
        assert!((w[1] - w[0] - 3.0).abs() < 2.0 * DT, "{approaches:?}");
    }
    // The reference reaches the surface at the planned speed.
    assert!(r.speed_at_surface.len() >= 3);
    for s in &r.speed_at_surface {
        assert!(
            (s - 0.03).abs() < 1e-3,
            "speed at the surface {s}: {:?}",
            r.speed_at_surface
        );
    }
    assert_eq!(r.phases.last().map(|p| p.1), Some(Phase::Hold));
    // The request starts at once; with a 2 s approach and a 1 s retreat the 3 s period leaves
    // no dwell between impacts.
    let order: Vec<Phase> = r.phases.iter().map(|p| p.1).take(6).collect();
    assert_eq!(
        order,
        [
            Phase::ToPreImpact,
            Phase::Approach,
            Phase::Press,
            Phase::Retreat,
            Phase::Approach,
            Phase::Press
        ]
    );
}

#[test]
fn missing_surface_overshoots_by_at_most_the_allowed_depth() {
    let r = run(false, 1, 8.0);
    assert_eq!(r.counts, (0, 1));
    let allowed = PlannerSettings::default().overshoot;
    assert!(
        r.lowest >= -allowed - 0.03 * DT - 1e-9,
        "lowest {}",
        r.lowest
    );
    assert!(r.lowest < -0.5 * allowed);
}

#[test]
fn settings_are_validated() {
    let mut s = PlannerSettings::default();
    s.validate().unwrap();
    s.impact_period = -1.0;
    assert!(s.validate().is_err());
    let s = PlannerSettings {
        min_approach_speed: 1.0,
        ..PlannerSettings::default()
    };
    assert!(s.validate().is_err());
}

#[test]
fn slow_approaches_push_the_next_impact_back_instead_of_overlapping() {
    // 0.03 m/s over 0.05 m needs 3.33 s of approach: with the 1 s retreat the period grows.
    let settings = PlannerSettings {
        pre_impact_height: 0.05,
        ..PlannerSettings::default()
    };
    let start = Se3::new(Matrix3::identity(), Vector3::new(0.5, 0.0, 0.2));
    let mut planner = Planner::new(settings, start, 0.0);
    planner.request(ImpactRequest {
        position: Vector3::new(0.5, 0.0, 0.0),
        normal: Vector3::z(),
        force: 20.0,
        repetitions: 2,
    });
    let mut tool = ToolState {
        position: start.translation,
        velocity: Vector3::zeros(),
        force: Vector3::zeros(),
    };
    let mut starts = vec![];
    let mut last = Phase::Hold;
    for k in 0..14_000 {
        let t = k as f64 * DT;
        let r = planner.update(t, &tool, &mut |_| 0.03);
        if r.phase == Phase::Approach && last != Phase::Approach {
            starts.push(t);
        }
        last = r.phase;
        let mut p = r.pose.translation;
        let mut v = r.twist.fixed_rows::<3>(0).into_owned();
        let mut force = Vector3::zeros();
        if p.z < 0.0 {
            p.z = 0.0;
            v.z = 0.0;
            force.z = 10.0;
        }
        tool = ToolState {
            position: p,
            velocity: v,
            force,
        };
    }
    assert_eq!(starts.len(), 2);
    assert!(starts[1] - starts[0] > 4.3, "{starts:?}");
    assert_eq!(<(u32, u32)>::from(planner.counts()), (2, 0));
}
