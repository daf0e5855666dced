//! Helpers shared by the integration tests: run the binary, parse its JSON, check its errors;
//! draw states inside the Panda's limits.
#![allow(dead_code)] // reason: each test crate uses its own subset of the helpers

use preimpact::sample_models;
use serde_json::Value;
use std::ops::Range;
use std::process::{Command, Output};

/// Runs the `preimpact` binary in the repository root.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_preimpact"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs")
}

/// Comma-separated values that parse back to exactly the same numbers.
pub fn list(x: &[f64]) -> String {
    x.iter().map(f64::to_string).collect::<Vec<_>>().join(",")
}

/// Runs a command expected to succeed with one JSON object on stdout.
pub fn run_json(args: &[&str]) -> serde_json::Map<String, Value> {
    let out = run(args);
    let stdout = String::from_utf8(out.stdout).expect("UTF-8 output");
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        stdout.trim_end().lines().count(),
        1,
        "one line of JSON: {stdout}"
    );
    match serde_json::from_str(&stdout).expect("valid JSON") {
        Value::Object(map) => map,
        other => panic!("expected a JSON object, got {other}"),
    }
}

/// Runs a command expected to fail and returns its single `error:` line.
pub fn run_err(args: &[&str]) -> String {
    let out = run(args);
    let stderr = String::from_utf8(out.stderr).expect("UTF-8 stderr");
    assert!(
        !out.status.success(),
        "{args:?} succeeded; stderr: {stderr}"
    );
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(
        lines.len(),
        1,
        "{args:?}: exactly one line on stderr, got:\n{stderr}"
    );
    assert!(lines[0].starts_with("error:"), "{args:?}: {stderr}");
    lines[0].to_owned()
}

pub fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("expected an array, got {v}"))
        .iter()
        .map(|x| {
            x.as_f64()
                .unwrap_or_else(|| panic!("expected a number, got {x}"))
        })
        .collect()
}

pub fn matrix(v: &Value, rows: usize, cols: usize) -> Vec<Vec<f64>> {
    let m: Vec<Vec<f64>> = v
        .as_array()
        .unwrap_or_else(|| panic!("expected an array of rows, got {v}"))
        .iter()
        .map(numbers)
        .collect();
    assert_eq!(m.len(), rows, "{v}");
    assert!(m.iter().all(|r| r.len() == cols), "{v}");
    m
}

pub fn assert_close(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-12 * (1.0 + w.abs()),
            "{what}[{i}]: CLI {g} vs library {w}"
        );
    }
}

/// Configurations drawn uniformly inside the joint limits of the Panda.
pub fn q_in_limits() -> Vec<Range<f64>> {
    sample_models::panda()
        .joints
        .iter()
        .map(|j| j.limits.lower..j.limits.upper)
        .collect()
}

/// Velocities drawn uniformly inside the velocity limits.
pub fn dq_in_limits() -> Vec<Range<f64>> {
    sample_models::panda()
        .joints
        .iter()
        .map(|j| -j.limits.velocity..j.limits.velocity)
        .collect()
}

/// Proptest settings running `cases` cases times `PREIMPACT_PROPTEST_SCALE` (a whole number ≥ 1,
/// default 1): `bash scripts/soak_proptests.sh` runs every property many times more often than
/// CI does, which is how fragile oracles are found before CI's random seeds find them.
pub fn proptest_cases(cases: u32) -> proptest::test_runner::Config {
    let scale = match std::env::var("PREIMPACT_PROPTEST_SCALE") {
        Err(_) => 1,
        Ok(s) => match s.trim().parse::<u32>() {
            Ok(k) if k >= 1 => k,
            _ => panic!("PREIMPACT_PROPTEST_SCALE must be a whole number ≥ 1, got {s:?}"),
        },
    };
    proptest::test_runner::Config::with_cases(cases.saturating_mul(scale))
}

/// A controller built from `scenario` and the built-in simulator of its model, starting at rest at
/// `q0`: the payload a point mass of `payload_kg` at the tool frame's origin (as the scenario's
/// `payload` should say), the table, if any, touching the controller's contact point.
pub fn closed_loop_rig(
    scenario: preimpact::control::Scenario,
    payload_kg: f64,
    q0: &[f64],
    table: Option<preimpact::sim::Table>,
) -> (preimpact::control::Controller, preimpact::sim::RigidSim) {
    let ctl = preimpact::control::Controller::new(scenario).unwrap();
    let model = ctl.model().clone();
    let tool = model.frame_id(sample_models::PANDA_TCP).unwrap();
    let mut data = preimpact::Data::new(&model);
    let payload = preimpact::Payload::point_mass(payload_kg, [0.0; 3].into());
    data.set_payload(&model, tool, payload).unwrap();
    let settings = preimpact::sim::SimSettings {
        table,
        ..Default::default()
    };
    let contact = ctl.contact_frame();
    let sim = preimpact::sim::RigidSim::new(model, data, contact, q0, settings).unwrap();
    (ctl, sim)
}
