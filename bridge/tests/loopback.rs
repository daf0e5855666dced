//! End to end over loopback zenoh: the built `preimpact-bridge` (a child process) against a
//! minimal Rust fake simulator (tests/common) on its own session, 127.0.0.1 only.
//!
//! - a clean run: exactly one command per state with matching k and t_ns, finite τ, the
//!   bridge exits 0 and its statistics say completed with every count right;
//! - injected junk (a duplicate, a stale, a malformed and a wrong-schema state) and a lost
//!   state: each counted exactly once by the bridge, the run still completes;
//! - the simulator vanishes mid-run: the bridge exits 3 within its timeout, result `lost`, and
//!   its `--record` file holds a row for every command sent (likewise after SIGTERM);
//! - `echo`: the same handshake without an FMU, zero torques, the bridge listening;
//! - `--record`: a row per step with the header from the FMU's own modelDescription, τ equal
//!   to the commands bit for bit, the schedule's inputs; an unusable path exits 1 before
//!   anything is declared; a write error mid-run fails the run after that step's command.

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
    /// `DIR/rec/<robot>.fmu.csv`, if the run wrote it (`--record DIR/rec`).
    recorded: Option<String>,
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
    let recorded = std::fs::read_to_string(dir.join("rec").join(format!("{robot}.fmu.csv"))).ok();
    let _ = std::fs::remove_dir_all(&dir);
    Outcome {
        status,
        json,
        sim,
        took,
        recorded,
    }
}

fn run_args(steps: u64, timeouts: &'static str) -> impl FnOnce(&Path, &str) -> Vec<String> {
    move |dir, robot| {
        let run = write_run_file(dir, robot, steps, timeouts);
        vec!["run".into(), "--run-file".into(), run.display().to_string()]
    }
}

/// [`run_args`] with `--record DIR/rec`.
fn recorded_run_args(steps: u64) -> impl FnOnce(&Path, &str) -> Vec<String> {
    move |dir, robot| {
        let mut a = run_args(steps, "")(dir, robot);
        a.extend(["--record".into(), dir.join("rec").display().to_string()]);
        a
    }
}

/// A recording that ended with the run: complete lines, one row per command the bridge
/// published (`steps` of its statistics), k = 0, 1, … (what `--record` flushes on every exit
/// path).
fn check_complete_recording(text: &str, report: &serde_json::Value) {
    assert!(text.ends_with('\n'), "the last row is complete");
    let ks: Vec<u64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().and_then(|k| k.parse().ok()).expect("k"))
        .collect();
    let steps = report["steps"].as_u64().expect("steps");
    assert!(steps > 0, "{report}");
    assert_eq!(
        ks,
        (0..steps).collect::<Vec<_>>(),
        "one row per command sent"
    );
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
        recorded_run_args(steps),
    );
    o.sim.expect("fake sim vanished as planned");
    let recorded = o.recorded.as_deref().expect("--record file");
    check_complete_recording(recorded, &o.json["robots"][0]);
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
    let rec = dir.join("rec");
    let mut args = vec![
        "run".to_owned(),
        "--run-file".into(),
        run.display().to_string(),
        "--quiet".into(),
        "--record".into(),
        rec.display().to_string(),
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
    let recorded = std::fs::read_to_string(rec.join(format!("{robot}.fmu.csv")));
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
    check_complete_recording(&recorded.expect("--record file"), r);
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

/// A run of `fmu_file` with a `preconfigure` change at 50 ms and an impact request at 100 ms
/// (25 N),
/// recorded into `DIR/rec` (not there yet: `--record` creates it).
fn scheduled_run(fmu_file: &'static str, steps: u64) -> impl FnOnce(&Path, &str) -> Vec<String> {
    move |dir, robot| {
        let fmu = common::fmu_path(fmu_file);
        let run = dir.join("run.json");
        std::fs::write(
            &run,
            format!(
                r#"{{"fmu": {fmu:?}, "step_ns": 1000000, "steps": {steps},
                    "timeouts": {{"connect_ns": 20000000000, "state_ns": 500000000, "max_state_timeouts": 10}},
                    "robots": [{{"id": "{robot}", "parameters": {{"gains": 1}},
                      "preconfigure": [{{"t": 0.05, "on": true}}],
                      "impacts": [{{"t": 0.1, "position": [0.5, 0.0, 0.1], "force": 25.0}}]}}]}}"#
            ),
        )
        .expect("write run file");
        vec![
            "run".into(),
            "--run-file".into(),
            run.display().to_string(),
            "--record".into(),
            dir.join("rec").display().to_string(),
        ]
    }
}

/// The inputs the bridge sets from the schedule, as `--record` names them.
const IN_COLUMNS: [&str; 3] = ["in.impact.request", "in.impact.force", "in.preconfigure"];

fn check_recording(name: &str, fmu_file: &'static str) {
    let steps = 200u64;
    let o = run_pair(
        name,
        Link::Listen(free_port()),
        steps,
        Faults::default(),
        scheduled_run(fmu_file, steps),
    );
    let log = o
        .sim
        .unwrap_or_else(|e| panic!("fake sim: {e}; bridge stats {}", o.json));
    assert_eq!(o.status.code(), Some(0), "exit status; stats {}", o.json);
    assert_eq!(log.commands.len() as u64, steps);
    let text = o.recorded.expect("DIR/<robot>.fmu.csv written");
    eprintln!(
        "TMPDEBUG {}",
        text.lines()
            .take(3)
            .chain(text.lines().skip(99).take(3))
            .collect::<Vec<_>>()
            .join("\n")
    );

    let (outputs, strings) = common::fmu_outputs(fmu_file);
    assert_eq!(strings, 0, "no String outputs today (they are left out)");
    for must in [
        "tau[7]",
        "reference.position[3]",
        "contact.force[3]",
        "w",
        "phase",
    ] {
        assert!(outputs.iter().any(|o| o == must), "{must} in {outputs:?}");
    }
    let mut expected = vec!["k".to_owned(), "t".to_owned()];
    expected.extend(IN_COLUMNS.map(String::from));
    expected.extend(outputs.iter().cloned());
    expected.push("status".into());
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    assert_eq!(
        header, expected,
        "header: k, t, in.*, outputs in modelDescription order, status"
    );
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };

    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len() as u64, steps, "one row per step");
    let mut taus = std::collections::HashSet::new();
    for (k, (row, cmd)) in rows.iter().zip(&log.commands).enumerate() {
        assert_eq!(row.len(), header.len(), "k = {k}: {row:?}");
        assert_eq!(row[0], k.to_string(), "k consecutive");
        assert_eq!(cmd.k, k as u64);
        let t: f64 = row[1].parse().expect("t is a number");
        assert_eq!(
            t.to_bits(),
            (k as f64 / 1000.0).to_bits(),
            "t = k·step: {}",
            row[1]
        );
        for i in 0..7 {
            let x: f64 = row[col(&format!("tau[{}]", i + 1))].parse().expect("tau");
            assert_eq!(
                x.to_bits(),
                cmd.tau[i].to_bits(),
                "k = {k}: tau[{}] {x} recorded, {} sent",
                i + 1,
                cmd.tau[i]
            );
        }
        taus.insert(cmd.tau[0].to_bits());
        let on = |due: usize| if k >= due { "1" } else { "0" };
        assert_eq!(row[col("in.preconfigure")], on(50), "k = {k}");
        assert_eq!(row[col("in.impact.request")], on(100), "k = {k}");
        // The FMU's start value is 20 N; the schedule sets 25 N.
        let force = if k >= 100 { "25" } else { "20" };
        assert_eq!(row[col("in.impact.force")], force, "k = {k}");
        let status = ["ok", "warning", "discard", "error"][cmd.status as usize];
        assert_eq!(row[col("status")], status, "k = {k}");
        row[col("phase")].parse::<i64>().unwrap_or_else(|e| {
            panic!("k = {k}: phase {:?} is an integer: {e}", row[col("phase")])
        });
        for (h, v) in header.iter().zip(row).skip(2) {
            if *h != "status" {
                assert!(v.parse::<f64>().is_ok(), "k = {k}: {h} = {v:?}");
            }
        }
    }
    assert!(
        taus.len() > 10,
        "τ changes over the run (so each row's bit equality is a per-step read)"
    );
    let r = &o.json["robots"][0];
    assert!(r["record_us"]["p50"].as_f64() > Some(0.0), "{r}");
}

#[test]
fn record_writes_every_fmi2_output_at_every_step() {
    check_recording("rec2", "PreImpact.fmu");
}

#[test]
fn record_writes_every_fmi3_output_at_every_step() {
    check_recording("rec3", "PreImpact-fmi3.fmu");
}

#[test]
fn an_unusable_record_path_exits_1_before_anything_is_sent() {
    let port = free_port();
    let dir = temp_dir("recbad");
    let robot = format!("recbad{}", std::process::id());
    let sim_robot = robot.clone();
    let sim = std::thread::spawn(move || {
        fake_sim(
            Link::Listen(port),
            &sim_robot,
            10,
            1_000_000,
            &Faults::default(),
            Duration::from_secs(4),
        )
    });
    let run = write_run_file(&dir, &robot, 10, "");
    // A directory cannot be made below a plain file (whoever runs the test, root included).
    let blocker = dir.join("plain");
    std::fs::write(&blocker, "not a directory").expect("write");
    let bad = blocker.join("rec");
    let mut args = vec![
        "run".to_owned(),
        "--run-file".into(),
        run.display().to_string(),
        "--record".into(),
        bad.display().to_string(),
    ];
    args.extend(bridge_link_args(Link::Listen(port)));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_preimpact-bridge"))
        .args(&args)
        .output()
        .expect("run preimpact-bridge");
    let sim = sim.join().expect("fake sim thread");
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        out.stdout.is_empty(),
        "no statistics: the run never started"
    );
    assert!(
        err.lines()
            .any(|l| l.starts_with("error:") && l.contains(&bad.display().to_string())),
        "{err}"
    );
    assert_eq!(
        sim.err().as_deref(),
        Some("no bridge token"),
        "the bridge declared nothing"
    );
}

#[test]
fn a_record_write_error_fails_the_run_after_that_steps_command() {
    let steps = 2000;
    let port = free_port();
    let dir = temp_dir("recpipe");
    let robot = format!("recpipe{}", std::process::id());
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
    let rec = dir.join("rec");
    std::fs::create_dir_all(&rec).expect("mkdir");
    // The recording is a pipe whose reader leaves after the header: later writes fail (EPIPE).
    let fifo = rec.join(format!("{robot}.fmu.csv"));
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("run mkfifo");
    assert!(made.success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            use std::io::BufRead as _;
            let mut line = String::new();
            let f = std::fs::File::open(&fifo).expect("open the pipe");
            let _ = std::io::BufReader::new(f).read_line(&mut line);
            line
        })
    };
    let mut args = vec![
        "run".to_owned(),
        "--run-file".into(),
        run.display().to_string(),
        "--record".into(),
        rec.display().to_string(),
        "--quiet".into(),
    ];
    args.extend(bridge_link_args(Link::Listen(port)));
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let (status, stdout) = Bridge::spawn(&argv).wait(LIMIT);
    if !reader.is_finished() {
        // The bridge never opened the pipe: release the reader so the test ends.
        let _ = std::fs::OpenOptions::new().write(true).open(&fifo);
    }
    let header = reader.join().expect("reader thread");
    let log = sim.join().expect("fake sim thread");
    let _ = std::fs::remove_dir_all(&dir);
    let json: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("bridge stdout is not JSON ({e}): {stdout:?}"));
    assert!(header.starts_with("k,t,in.impact.request,"), "{header:?}");
    assert_eq!(status.code(), Some(2), "exit status; stats {json}");
    let r = &json["robots"][0];
    assert_eq!(r["result"], "failed");
    let reason = r["reason"].as_str().expect("a reason");
    assert!(reason.contains(&fifo.display().to_string()), "{reason}");
    let k: u64 = reason
        .split("k = ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("the reason names k: {reason}"));
    assert!(k > 0 && k < steps - 1, "failed mid-run, at k = {k}");
    let log = log.unwrap_or_else(|e| panic!("fake sim: {e}; bridge stats {json}"));
    check_commands(&log, 0..=k);
    assert_eq!(
        log.commands.len() as u64,
        k + 1,
        "the failing step's command was still sent, and no later one"
    );
    assert_eq!(r["steps"], k + 1);
    assert!(log.stopped, "the simulator was stopped: ops {:?}", log.ops);
}

/// The cost of `--record` per step on the loopback set-up (not a check: figures for the
/// README). `cargo nextest run -p preimpact-bridge --run-ignored only record_cost --no-capture`
#[test]
#[ignore = "a measurement, run by hand"]
fn record_cost() {
    let steps = 5000;
    let mut rows = Vec::new();
    for round in 0..3 {
        for record in [false, true] {
            let name = format!("cost{round}{}", u8::from(record));
            let o = run_pair(
                &name,
                Link::Listen(free_port()),
                steps,
                Faults::default(),
                move |dir, robot| {
                    let run = write_run_file(dir, robot, steps, "");
                    let mut a = vec!["run".into(), "--run-file".into(), run.display().to_string()];
                    if record {
                        a.extend(["--record".into(), dir.join("rec").display().to_string()]);
                    }
                    a
                },
            );
            assert_eq!(o.status.code(), Some(0), "{}", o.json);
            let r = &o.json["robots"][0];
            rows.push(format!(
                "record={record:<5} service p50 {:>6.1} us  cycle p50 {:>6.1} us  record p50/p99/max {} us  wall {:.2} s  file {} bytes",
                r["service_us"]["p50"].as_f64().unwrap_or(f64::NAN),
                r["cycle_us"]["p50"].as_f64().unwrap_or(f64::NAN),
                if record {
                    format!(
                        "{:.1}/{:.1}/{:.1}",
                        r["record_us"]["p50"].as_f64().unwrap_or(f64::NAN),
                        r["record_us"]["p99"].as_f64().unwrap_or(f64::NAN),
                        r["record_us"]["max"].as_f64().unwrap_or(f64::NAN)
                    )
                } else {
                    "-".into()
                },
                o.took.as_secs_f64(),
                o.recorded.as_ref().map_or(0, String::len),
            ));
        }
    }
    for row in rows {
        eprintln!("{row}");
    }
}
