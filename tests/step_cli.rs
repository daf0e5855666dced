//! `preimpact step` and `preimpact simulate`: the JSON that defines each HQP level, consistency
//! of q̇* with it, and one-line errors for bad scenarios and arguments.

mod common;
use common::{list, numbers, run_err, run_json};

const READY: [f64; 7] = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];

fn scenario(dir: &std::path::Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_owned()
}

#[test]
fn step_prints_what_defines_each_level() {
    let dir = std::env::temp_dir().join(format!("preimpact-step-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let s = scenario(&dir, "s.json", r#"{"preconfiguration": {"active": true}}"#);
    let out = run_json(&[
        "step",
        "--scenario",
        &s,
        "--q",
        &list(&READY),
        "--dq",
        &list(&[0.0; 7]),
        "--json",
    ]);
    let tau = numbers(&out["tau"]);
    let dq_star = numbers(&out["qdot_star"]);
    assert_eq!((tau.len(), dq_star.len()), (7, 7));
    let levels = out["levels"].as_array().unwrap();
    assert_eq!(levels.len(), 2);
    assert_eq!(
        levels[0]["A"].as_array().unwrap().len(),
        6,
        "CLIK has 6 rows"
    );
    assert_eq!(
        levels[1]["A"].as_array().unwrap().len(),
        15,
        "1 + 7 + 7 rows at level 2"
    );
    assert!(levels[0]["carried_A"].as_array().unwrap().is_empty());
    // Level 2 was solved under level 1's optimality equalities A₁χ = A₁χ*₁: q̇* satisfies them.
    let ca = levels[1]["carried_A"].as_array().unwrap();
    let cb = numbers(&levels[1]["carried_b"]);
    assert_eq!(ca.len(), 6);
    for (row, b) in ca.iter().zip(&cb) {
        let r = numbers(row);
        let v: f64 = r.iter().zip(&dq_star).map(|(a, x)| a * x).sum();
        assert!((v - b).abs() < 1e-9, "{v} vs {b}");
    }
    let lower = numbers(&out["bounds"]["lower"]);
    let upper = numbers(&out["bounds"]["upper"]);
    for i in 0..7 {
        assert!(lower[i] - 1e-12 <= dq_star[i] && dq_star[i] <= upper[i] + 1e-12);
    }
    // The default level 2 is the Newton step (tasks::newton_step): eq. 16's row is left zero.
    assert_eq!(out["formulation"], "newton");
    let tasks = levels[1]["tasks"].as_array().unwrap();
    assert_eq!(tasks[0]["name"], "unused");
    assert_eq!(tasks[1]["name"], "newton_step");
    assert!(numbers(&levels[1]["A"][0]).iter().all(|&a| a == 0.0));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_scenarios_and_arguments_are_one_error_line() {
    let dir = std::env::temp_dir().join(format!("preimpact-step-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let q = list(&READY);
    let dq = list(&[0.0; 7]);
    let typo = scenario(&dir, "typo.json", r#"{"control_perod": 0.001}"#);
    let e = run_err(&["step", "--scenario", &typo, "--q", &q, "--dq", &dq]);
    assert!(e.contains("control_perod"), "{e}");
    let neg = scenario(&dir, "neg.json", r#"{"control_period": -1}"#);
    assert!(
        run_err(&["step", "--scenario", &neg, "--q", &q, "--dq", &dq]).contains("control_period")
    );
    let gains = scenario(
        &dir,
        "gains.json",
        r#"{"gains": {"custom": {"stiffness": [1, 2], "damping": [1, 2]}}}"#,
    );
    assert!(run_err(&["step", "--scenario", &gains, "--q", &q, "--dq", &dq]).contains("gains"));
    let missing = dir.join("nope.json");
    assert!(run_err(&[
        "step",
        "--scenario",
        missing.to_str().unwrap(),
        "--q",
        &q,
        "--dq",
        &dq
    ])
    .contains("nope.json"));
    let ok = scenario(&dir, "ok.json", "{}");
    assert!(run_err(&["step", "--scenario", &ok, "--q", "1,2", "--dq", &dq]).contains("--q"));
    assert!(run_err(&[
        "step",
        "--scenario",
        &ok,
        "--q",
        &q,
        "--dq",
        &dq,
        "--targets",
        "{\"impact_forse\": 1}"
    ])
    .contains("impact_forse"));
    assert!(run_err(&["simulate", "--scenario", &ok, "--duration", "-1"]).contains("--duration"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn simulate_runs_a_scheduled_impact() {
    let dir = std::env::temp_dir().join(format!("preimpact-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let s = scenario(
        &dir,
        "s.json",
        r#"{"schedule": [{"t": 0.2, "position": [0.5, 0.0, 0.1], "force": 20}]}"#,
    );
    let csv = dir.join("log.csv");
    let out = run_json(&[
        "simulate",
        "--scenario",
        &s,
        "--duration",
        "8",
        "--csv",
        csv.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out["impacts_with_contact"].as_u64(), Some(1), "{out:?}");
    assert!(out["peak_contact_force"].as_f64().unwrap() > 1.0);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(
        text.lines().count(),
        8001,
        "a header and one row per period"
    );
    // The observer's force estimate is in the log and sees the impact the simulator saw.
    let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (force, fhat) = (col("force"), col("fhat_z"));
    assert_eq!(col("dq_star1"), col("tau_ext7") + 1);
    assert_eq!(col("tool_error"), head.len() - 1);
    let (mut peak, mut peak_hat, mut free) = (0.0_f64, 0.0_f64, 0.0_f64);
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        peak = peak.max(v[force]);
        peak_hat = peak_hat.max(v[fhat]);
        if peak == 0.0 {
            free = free.max(v[fhat].abs());
        }
    }
    assert!(
        peak_hat > 0.5 * peak,
        "estimate peaks at {peak_hat} N, the simulator at {peak} N"
    );
    assert!(free < 0.1, "estimate {free} N before any contact");
    std::fs::remove_dir_all(&dir).unwrap();
}
