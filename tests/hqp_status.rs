//! Every period reports every HQP level's status (a successful solve once left `hqp_status`
//! at its first value, `Optimal`, forever). Here a level is made infeasible (eq. 1's constraints inconsistent: a
//! joint beyond its limit must move at v̄ while Cartesian limits of 1 µm/s hold the tool still)
//! and the status must say so, in the controller and in `preimpact step --json`, and recover
//! once the constraints are consistent again.

mod common;
use common::{list, run_json};
use preimpact::control::{Controller, Scenario, Targets};
use preimpact::hqp::LevelStatus;

const READY: [f64; 7] = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];

/// READY with joint 4 at 0 rad, beyond its upper limit (−0.0698 rad): its q̇ bound becomes
/// q̇₄ = −v̄₄, which no q̇ with J q̇ ≈ 0 meets.
const BEYOND: [f64; 7] = [0.0, -0.2, 0.0, 0.0, 0.0, 2.0, 0.785];

const STILL: &str = r#"{"cartesian_limits": {"linear": 1e-6, "angular": 1e-6}}"#;

#[test]
fn an_infeasible_level_is_reported_and_the_report_follows_every_period() {
    let mut ctl = Controller::new(Scenario::from_json(STILL).unwrap()).unwrap();
    let targets = Targets::default();
    let status = |ctl: &mut Controller, t: f64, q: &[f64; 7]| {
        ctl.step(t, q, &[0.0; 7], &targets)
            .unwrap()
            .diagnostics
            .hqp_status
            .clone()
    };
    assert_eq!(
        status(&mut ctl, 0.0, &READY),
        [LevelStatus::Optimal; 2],
        "consistent constraints"
    );
    assert_eq!(
        status(&mut ctl, 0.001, &BEYOND),
        [LevelStatus::Infeasible; 2],
        "inconsistent constraints: every level solved on the relaxation"
    );
    // Back inside the limits the constraints are consistent again once q̇* has braked back
    // within its acceleration bounds (it was being driven back from beyond the limit, and the
    // 1 µm/s Cartesian limit holds the tool still meanwhile): within 0.2 s, and from then on
    // every period reports optimal.
    let report: Vec<_> = (2..400)
        .map(|k| status(&mut ctl, k as f64 * 1e-3, &READY))
        .collect();
    let last_infeasible = report
        .iter()
        .rposition(|s| *s != [LevelStatus::Optimal; 2])
        .map_or(0, |k| k + 1);
    assert!(
        last_infeasible < 200,
        "back inside the limits, still infeasible {last_infeasible} periods later"
    );
}

#[test]
fn the_cli_prints_infeasible() {
    let dir = std::env::temp_dir().join(format!("preimpact-issue9-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let s = dir.join("still.json");
    std::fs::write(&s, STILL).unwrap();
    let step = |q: &[f64; 7]| {
        run_json(&[
            "step",
            "--scenario",
            s.to_str().unwrap(),
            "--q",
            &list(q),
            "--dq",
            &list(&[0.0; 7]),
            "--json",
        ])
    };
    let out = step(&BEYOND);
    assert_eq!(
        out["diagnostics"]["hqp_status"],
        serde_json::json!(["Infeasible", "Infeasible"])
    );
    for level in out["levels"].as_array().unwrap() {
        assert_eq!(level["status"], "Infeasible");
    }
    assert_eq!(
        step(&READY)["diagnostics"]["hqp_status"],
        serde_json::json!(["Optimal", "Optimal"])
    );
}
