//! End to end over loopback zenoh: the built `preimpact-bridge` (a child process) against a
//! minimal Rust fake simulator (tests/common) on its own session, 127.0.0.1 only.
//!
//! - a clean run: exactly one command per state with matching k and t_ns, finite τ, the
//!   bridge exits 0 and its statistics say completed with every count right;
//! - injected junk (a duplicate, a stale, a malformed and a wrong-schema state) and a lost
//!   state: each counted exactly once by the bridge, the run still completes;
//! - the simulator vanishes mid-run: the bridge exits 3 within its timeout, result `lost`;
//! - `echo`: the same handshake without an FMU, zero torques, the bridge listening.

mod common;

use common::{
    bridge_link_args, fake_sim, free_port, temp_dir, write_run_file, Bridge, Faults, Link, SimLog,
};
use std::path::Path;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

const LIMIT: Duration = Duration::from_secs(60);

struct Outcome {
    status: ExitStatus,
    json: serde_json::Value,
    sim: Result<SimLog, String>,
    took: Duration,
}

/// Runs the bridge with `args(dir, robot)` (plus the link's and the output options) against
/// the fake sim.
fn run_pair(
    name: &str,
    link: Link,
    steps: u64,
    faults: Faults,
    args: impl FnOnce(&Path, &str) -> Vec<String>,
) -> Outcome {
    let dir = temp_dir(name);
    let robot = format!("{name}{}", std::process::id());
    let sim_robot = robot.clone();
    let sim =
        std::thread::spawn(move || fake_sim(link, &sim_robot, steps, 1_000_000, &faults, LIMIT));
    let stats = dir.join("stats.json");
    let mut all = args(&dir, &robot);
    all.extend(bridge_link_args(link));
    all.extend([
        "--stats-json".into(),
        stats.display().to_string(),
        "--quiet".into(),
    ]);
    let argv: Vec<&str> = all.iter().map(String::as_str).collect();
    let started = Instant::now();
    let (status, stdout) = Bridge::spawn(&argv).wait(LIMIT);
    let took = started.elapsed();
    let sim = sim.join().expect("fake sim thread");
    let json: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("bridge stdout is not JSON ({e}): {stdout:?}"));
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).expect("--stats-json written"))
            .expect("--stats-json is JSON");
    assert_eq!(json, file, "stdout and --stats-json agree");
    let _ = std::fs::remove_dir_all(&dir);
    Outcome {
        status,
        json,
        sim,
        took,
    }
}

fn run_args(steps: u64, timeouts: &'static str) -> impl FnOnce(&Path, &str) -> Vec<String> {
    move |dir, robot| {
        let run = write_run_file(dir, robot, steps, timeouts);
        vec!["run".into(), "--run-file".into(), run.display().to_string()]
    }
}

fn check_commands(log: &SimLog, ks: impl Iterator<Item = u64>) {
    let mut n = 0;
    for (c, k) in log.commands.iter().zip(ks) {
        assert_eq!(c.k, k, "command order");
        assert_eq!(c.t_ns, k as i64 * 1_000_000);
        assert!(
            c.tau.iter().all(|t| t.is_finite()),
            "tau at k = {k}: {:?}",
            c.tau
        );
        assert_eq!(c.status, 0, "FMU status at k = {k}");
        n += 1;
    }
    assert_eq!(n, log.commands.len());
    assert!(log.unexpected.is_empty(), "{:?}", log.unexpected);
}

#[test]
fn lockstep_run_completes_with_one_command_per_state() {
    let steps = 200;
    let o = run_pair(
        "clean",
        Link::Listen(free_port()),
        steps,
        Faults::default(),
        run_args(steps, ""),
    );
    let log = o
        .sim
        .unwrap_or_else(|e| panic!("fake sim: {e}; bridge stats {}", o.json));
    assert_eq!(o.status.code(), Some(0), "exit status; stats {}", o.json);
    assert_eq!(log.commands.len() as u64, steps, "one command per state");
    check_commands(&log, 0..steps);
    assert!(log.stopped, "stop was sent");
    assert_eq!(log.ops, ["configure", "initialize", "start", "stop"]);
    assert_eq!(log.configure["pacing"], "afap");
    assert_eq!(
        log.configure["safe_hold"]["damping"]
            .as_array()
            .map(Vec::len),
        Some(7)
    );
    assert_eq!(log.configure["timeouts"]["command_ns"], 200_000_000);

    assert_eq!(o.json["result"], "completed");
    let r = &o.json["robots"][0];
    assert_eq!(r["result"], "completed");
    assert_eq!(r["steps"], steps);
    assert_eq!(
        r["fmu_steps"],
        steps - 1,
        "the first state only sets inputs"
    );
    assert_eq!(r["statuses"]["ok"], steps);
    for key in [
        "stale",
        "duplicate",
        "malformed",
        "schema",
        "unexpected_reply",
    ] {
        assert_eq!(r["discarded"][key], 0, "discarded.{key}");
    }
    assert_eq!(r["gaps"], 0);
    assert_eq!(r["state_timeouts"], 0);
    assert_eq!(
        r["sim"]["applied"], steps,
        "the sim's stats from the stop ACK"
    );
    let p = &r["service_us"];
    assert!(p["p50"].as_f64() > Some(0.0), "{p}");
    assert!(p["p50"].as_f64() <= p["p99"].as_f64() && p["p99"].as_f64() <= p["max"].as_f64());
    assert!(r["cycle_us"]["p50"].as_f64() > Some(0.0));
}

#[test]
fn junk_states_are_each_counted_once_and_the_run_completes() {
    let steps = 120;
    let faults = Faults {
        junk_before: Some(50),
        skip: Some(80),
        slow_replies: true,
        ..Faults::default()
    };
    let o = run_pair(
        "junk",
        Link::Listen(free_port()),
        steps,
        faults,
        run_args(steps, ""),
    );
    let log = o
        .sim
        .unwrap_or_else(|e| panic!("fake sim: {e}; bridge stats {}", o.json));
    assert_eq!(o.status.code(), Some(0), "exit status; stats {}", o.json);
    check_commands(&log, (0..steps).filter(|k| *k != 80));
    let r = &o.json["robots"][0];
    assert_eq!(r["result"], "completed");
    assert_eq!(r["discarded"]["duplicate"], 1, "{r}");
    assert_eq!(r["discarded"]["stale"], 1, "{r}");
    assert_eq!(r["discarded"]["malformed"], 1, "{r}");
    assert_eq!(r["discarded"]["schema"], 1, "{r}");
    assert_eq!(r["gaps"], 1, "state 80 was never sent");
    assert_eq!(r["steps"], steps - 1);
}

#[test]
fn a_vanished_simulator_is_lost_with_exit_status_3() {
    let steps = 400;
    let faults = Faults {
        vanish_at: Some(100),
        ..Faults::default()
    };
    let o = run_pair(
        "vanish",
        Link::Listen(free_port()),
        steps,
        faults,
        run_args(steps, ""),
    );
    o.sim.expect("fake sim vanished as planned");
    assert_eq!(o.status.code(), Some(3), "exit status; stats {}", o.json);
    // state_ns 0.5 s × max_state_timeouts 10 bound it; the token's loss is seen much sooner.
    assert!(o.took < Duration::from_secs(15), "took {:?}", o.took);
    assert_eq!(o.json["result"], "lost");
    let r = &o.json["robots"][0];
    assert_eq!(r["result"], "lost");
    assert!(r["steps"].as_u64() >= Some(100), "{r}");
    assert!(r["reason"].as_str().is_some_and(|s| !s.is_empty()));
}

#[test]
fn echo_answers_with_zero_torques_while_listening() {
    let steps = 150;
    let o = run_pair(
        "echo",
        Link::Connect(free_port()),
        steps,
        Faults::default(),
        |_, robot| {
            vec![
                "echo".into(),
                "--robot".into(),
                robot.into(),
                "--steps".into(),
                steps.to_string(),
            ]
        },
    );
    let log = o
        .sim
        .unwrap_or_else(|e| panic!("fake sim: {e}; bridge stats {}", o.json));
    assert_eq!(o.status.code(), Some(0), "exit status; stats {}", o.json);
    check_commands(&log, 0..steps);
    assert_eq!(log.commands.len() as u64, steps);
    assert!(log.commands.iter().all(|c| c.tau.iter().all(|t| *t == 0.0)));
    let r = &o.json["robots"][0];
    assert_eq!(r["result"], "completed");
    assert_eq!(r["steps"], steps);
    assert_eq!(r["fmu_steps"], 0);
}

#[test]
fn sigterm_stops_the_run_cleanly_with_exit_status_130() {
    let steps = 10_000_000;
    let port = free_port();
    let dir = temp_dir("sigterm");
    let robot = format!("sigterm{}", std::process::id());
    let sim_robot = robot.clone();
    let sim = std::thread::spawn(move || {
        fake_sim(
            Link::Listen(port),
            &sim_robot,
            steps,
            1_000_000,
            &Faults::default(),
            LIMIT,
        )
    });
    let run = write_run_file(&dir, &robot, steps, "");
    let mut args = vec![
        "run".to_owned(),
        "--run-file".into(),
        run.display().to_string(),
        "--quiet".into(),
    ];
    args.extend(bridge_link_args(Link::Listen(port)));
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let bridge = Bridge::spawn(&argv);
    std::thread::sleep(Duration::from_millis(1500));
    let killed = std::process::Command::new("kill")
        .args(["-TERM", &bridge.id().to_string()])
        .status()
        .expect("run kill");
    assert!(killed.success());
    let (status, stdout) = bridge.wait(Duration::from_secs(20));
    let log = sim.join().expect("fake sim thread");
    let _ = std::fs::remove_dir_all(&dir);
    let json: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("bridge stdout is not JSON ({e}): {stdout:?}"));
    assert_eq!(status.code(), Some(130), "exit status; stats {json}");
    let log = log.unwrap_or_else(|e| panic!("fake sim: {e}; bridge stats {json}"));
    assert!(log.stopped, "stop was sent on SIGTERM: ops {:?}", log.ops);
    assert_eq!(json["result"], "interrupted");
    let r = &json["robots"][0];
    assert_eq!(r["result"], "interrupted");
    assert!(r["steps"].as_u64() > Some(0), "{r}");
    assert_eq!(
        r["sim"]["applied"].as_u64(),
        Some(log.commands.len() as u64)
    );
    check_commands(&log, 0..steps);
}

#[test]
fn two_robots_run_on_one_session_each_on_its_own_thread() {
    let steps = 150;
    let (p1, p2) = (free_port(), free_port());
    let dir = temp_dir("two");
    let ids = [
        format!("two{}a", std::process::id()),
        format!("two{}b", std::process::id()),
    ];
    let sims: Vec<_> = [(p1, ids[0].clone()), (p2, ids[1].clone())]
        .into_iter()
        .map(|(port, id)| {
            std::thread::spawn(move || {
                fake_sim(
                    Link::Listen(port),
                    &id,
                    steps,
                    1_000_000,
                    &Faults::default(),
                    LIMIT,
                )
            })
        })
        .collect();
    let fmu = common::fmu_path("PreImpact-fmi3.fmu");
    let run = dir.join("run.json");
    std::fs::write(
        &run,
        format!(
            r#"{{"fmu": {fmu:?}, "step_ns": 1000000, "steps": {steps},
                "robots": [{{"id": "{}"}}, {{"id": "{}", "parameters": {{"gains": 0}}}}]}}"#,
            ids[0], ids[1]
        ),
    )
    .expect("write run file");
    let run = run.display().to_string();
    let c1 = format!("tcp/127.0.0.1:{p1}");
    let c2 = format!("tcp/127.0.0.1:{p2}");
    let argv = [
        "run",
        "--run-file",
        &run,
        "--connect",
        &c1,
        "--connect",
        &c2,
        "--listen",
        "tcp/127.0.0.1:0",
        "--progress-ms",
        "100",
    ];
    let (status, stdout) = Bridge::spawn(&argv).wait(LIMIT);
    let _ = std::fs::remove_dir_all(&dir);
    let json: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("bridge stdout is not JSON ({e}): {stdout:?}"));
    for sim in sims {
        let log = sim
            .join()
            .expect("fake sim thread")
            .unwrap_or_else(|e| panic!("fake sim: {e}; bridge stats {json}"));
        check_commands(&log, 0..steps);
        assert_eq!(log.commands.len() as u64, steps);
    }
    assert_eq!(status.code(), Some(0), "{json}");
    assert_eq!(json["result"], "completed");
    for (r, id) in json["robots"].as_array().expect("robots").iter().zip(&ids) {
        assert_eq!(&r["id"], id);
        assert_eq!(r["result"], "completed");
        assert_eq!(r["steps"], steps);
    }
}
