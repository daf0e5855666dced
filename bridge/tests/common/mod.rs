//! Shared by the integration tests: the packaged FMUs' paths, a child-process guard for the
//! built `preimpact-bridge`, and a minimal fake simulator that speaks PROTOCOL.md on its own
//! zenoh session (127.0.0.1 only, bounded in time and count everywhere).

#![allow(dead_code)] // Each test binary uses a different part.

use preimpact_bridge::protocol::{
    self, decode_command, encode_state, Command, Keys, SimState, State,
};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::Wait as _;

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("bridge/ lives inside the workspace")
        .to_path_buf()
}

/// `target/fmu/<file>` as `cargo xtask fmu` writes it, or a failure saying how to make it.
pub fn fmu_path(file: &str) -> PathBuf {
    let root = workspace();
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .map(|d| if d.is_absolute() { d } else { root.join(d) })
        .unwrap_or_else(|| root.join("target"));
    let path = target.join("fmu").join(file);
    assert!(
        path.is_file(),
        "{} does not exist: run `cargo xtask fmu` first to package the FMUs",
        path.display()
    );
    path
}

/// A free TCP port on 127.0.0.1 (bound to port 0, then released).
pub fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().expect("local addr").port()
}

/// A fresh directory under the system temp dir for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("preimpact-bridge-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create temp dir");
    d
}

/// The built bridge binary as a child, killed and reaped on drop.
pub struct Bridge {
    child: Option<Child>,
}

impl Bridge {
    /// Spawns `preimpact-bridge args…` with stdout piped, stderr inherited.
    pub fn spawn(args: &[&str]) -> Self {
        let child = Process::new(env!("CARGO_BIN_EXE_preimpact-bridge"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn preimpact-bridge");
        Self { child: Some(child) }
    }

    /// Waits (bounded) for the exit; its status and stdout. Fails the test on timeout.
    pub fn wait(mut self, limit: Duration) -> (ExitStatus, String) {
        let mut child = self.child.take().expect("child present");
        let deadline = Instant::now() + limit;
        loop {
            match child.try_wait().expect("try_wait") {
                Some(status) => {
                    let mut out = String::new();
                    if let Some(mut s) = child.stdout.take() {
                        use std::io::Read as _;
                        let _ = s.read_to_string(&mut out);
                    }
                    return (status, out);
                }
                None if Instant::now() >= deadline => {
                    let _ = child.kill();
                    let _ = child.wait();
                    panic!("preimpact-bridge did not exit within {limit:?}");
                }
                None => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    /// The child's pid (for signals).
    pub fn id(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Faults the fake simulator injects.
#[derive(Debug, Clone, Default)]
pub struct Faults {
    /// Before state k: a duplicate of state k−1, a stale state k−2, a malformed and a
    /// wrong-schema message.
    pub junk_before: Option<u64>,
    /// Close the session (vanish) right after publishing state k.
    pub vanish_at: Option<u64>,
    /// Publish no state k (a lost message: the bridge counts a gap).
    pub skip: Option<u64>,
    /// Publish replies at the default priority (Data) instead of RealTime: state 0 may then
    /// overtake the start ACK.
    pub slow_replies: bool,
}

/// What the fake simulator saw.
#[derive(Debug, Default)]
pub struct SimLog {
    /// Every valid command, in arrival order.
    pub commands: Vec<Command>,
    /// Commands that did not answer the outstanding state (k mismatch, extra, bad bytes).
    pub unexpected: Vec<String>,
    /// The `configure` request, as JSON.
    pub configure: serde_json::Value,
    /// Whether a `stop` arrived (and was ACKed).
    pub stopped: bool,
    /// The ops of the control requests, in order.
    pub ops: Vec<String>,
}

/// The fixed start pose of the fake plant (the FMU's ready pose).
pub const Q0: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];
const ZERO7: [f64; 7] = [0.0; 7];

/// How the fake simulator reaches the bridge.
#[derive(Debug, Clone, Copy)]
pub enum Link {
    /// The simulator listens on 127.0.0.1:port, the bridge connects.
    Listen(u16),
    /// The bridge listens on 127.0.0.1:port (its default direction), the simulator connects.
    Connect(u16),
}

/// Zenoh config for the fake simulator: the shipped file with `link`'s endpoint.
pub fn sim_config(link: Link) -> zenoh::Config {
    let path = workspace().join("bridge/config/zenoh-loopback.json5");
    let mut c = zenoh::Config::from_file(&path).expect("shipped zenoh config");
    match link {
        Link::Listen(port) => c
            .insert_json5("listen/endpoints", &format!(r#"["tcp/127.0.0.1:{port}"]"#))
            .expect("listen endpoint"),
        Link::Connect(port) => {
            c.insert_json5("connect/endpoints", &format!(r#"["tcp/127.0.0.1:{port}"]"#))
                .expect("connect endpoint");
            c.insert_json5("listen/endpoints", r#"["tcp/127.0.0.1:0"]"#)
                .expect("listen endpoint");
        }
    }
    c
}

/// The bridge's endpoint arguments for `link`.
pub fn bridge_link_args(link: Link) -> Vec<String> {
    match link {
        Link::Listen(port) => vec![
            "--connect".into(),
            format!("tcp/127.0.0.1:{port}"),
            "--listen".into(),
            "tcp/127.0.0.1:0".into(),
        ],
        Link::Connect(port) => vec!["--listen".into(), format!("tcp/127.0.0.1:{port}")],
    }
}

/// A minimal simulator node: handshake, `steps` states of a plant that holds q, one command
/// awaited per state (bounded), the injected `faults`, then `stop`. Runs on the calling
/// thread; every wait is bounded by `limit` in total.
pub fn fake_sim(
    link: Link,
    robot: &str,
    steps: u64,
    step_ns: i64,
    faults: &Faults,
    limit: Duration,
) -> Result<SimLog, String> {
    let deadline = Instant::now() + limit;
    let session = zenoh::open(sim_config(link))
        .wait()
        .map_err(|e| e.to_string())?;
    let base = format!("preimpact/{robot}");
    let keys = Keys::new(robot);
    let sub = session
        .declare_subscriber(format!("{base}/bridge/*"))
        .wait()
        .map_err(|e| e.to_string())?;
    let alive = session
        .liveliness()
        .declare_subscriber(keys.bridge_alive.clone())
        .history(true)
        .wait()
        .map_err(|e| e.to_string())?;
    let state_pub = session
        .declare_publisher(format!("{base}/sim/state"))
        .express(true)
        .priority(Priority::RealTime)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| e.to_string())?;
    let reply_priority = if faults.slow_replies {
        Priority::default()
    } else {
        Priority::RealTime
    };
    let reply_pub = session
        .declare_publisher(format!("{base}/sim/reply"))
        .priority(reply_priority)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| e.to_string())?;
    let token = session
        .liveliness()
        .declare_token(keys.sim_alive.clone())
        .wait()
        .map_err(|e| e.to_string())?;

    // The bridge's token.
    loop {
        if Instant::now() >= deadline {
            return Err("no bridge token".into());
        }
        if let Ok(Some(s)) = alive.recv_timeout(Duration::from_millis(100)) {
            if s.kind() == SampleKind::Put {
                break;
            }
        }
    }

    let n = Q0.len();
    let schema = protocol::schema(n);
    let mut log = SimLog::default();
    let mut sim_state = SimState::Alive;
    let reply = |seq: u64, ack: bool, state: SimState, extra: serde_json::Value| {
        let mut v = serde_json::json!({"seq": seq, "ack": ack, "state": state, "reason": null});
        if let (Some(o), Some(e)) = (v.as_object_mut(), extra.as_object()) {
            o.extend(e.clone());
        }
        reply_pub
            .put(serde_json::to_vec(&v).expect("json"))
            .wait()
            .map_err(|e| e.to_string())
    };

    // Control until RUNNING.
    while sim_state != SimState::Running {
        if Instant::now() >= deadline {
            return Err(format!("handshake timed out in {sim_state}"));
        }
        let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(100)) else {
            continue;
        };
        if !s.key_expr().as_str().ends_with("/control") {
            log.unexpected.push("a command before RUNNING".into());
            continue;
        }
        let req: serde_json::Value =
            serde_json::from_slice(&s.payload().to_bytes()).map_err(|e| e.to_string())?;
        let seq = req["seq"].as_u64().unwrap_or(0);
        let op = req["op"].as_str().unwrap_or("").to_owned();
        log.ops.push(op.clone());
        let expect_ok = req["expect"] == serde_json::to_value(sim_state).expect("state");
        match (op.as_str(), sim_state) {
            ("configure", SimState::Alive) if expect_ok => {
                let ok = req["layout"] == protocol::layout(n)
                    && req["schema"] == protocol::schema_hex(schema)
                    && req["joints"] == n
                    && req["steps"] == steps
                    && req["step_ns"] == step_ns;
                log.configure = req.clone();
                if ok {
                    sim_state = SimState::Configured;
                    reply(seq, true, sim_state, serde_json::json!({}))?;
                } else {
                    reply(
                        seq,
                        false,
                        sim_state,
                        serde_json::json!({"reason": "bad configure"}),
                    )?;
                    return Err(format!("bad configure {req}"));
                }
            }
            ("initialize", SimState::Configured) if expect_ok => {
                sim_state = SimState::Initialized;
                reply(
                    seq,
                    true,
                    sim_state,
                    serde_json::json!({"q": Q0, "dq": ZERO7, "t_ns": 0}),
                )?;
            }
            ("start", SimState::Initialized) if expect_ok => {
                sim_state = SimState::Running;
                reply(seq, true, sim_state, serde_json::json!({}))?;
            }
            _ => {
                reply(
                    seq,
                    false,
                    sim_state,
                    serde_json::json!({"reason": "not allowed"}),
                )?;
                return Err(format!("unexpected request {req} in {sim_state}"));
            }
        }
    }

    // RUNNING: one state, one awaited command.
    let mut buf = Vec::new();
    let mut state = State::zeros(n);
    state.q.copy_from_slice(&Q0);
    let mut applied = 0u64;
    for k in 0..steps {
        state.k = k;
        state.t_ns = k as i64 * step_ns;
        if faults.junk_before == Some(k) && k >= 2 {
            let mut dup = state.clone();
            dup.k = k - 1;
            dup.t_ns = (k as i64 - 1) * step_ns;
            encode_state(&dup, schema, &mut buf);
            state_pub
                .put(buf.clone())
                .wait()
                .map_err(|e| e.to_string())?;
            dup.k = k - 2;
            dup.t_ns = (k as i64 - 2) * step_ns;
            encode_state(&dup, schema, &mut buf);
            state_pub
                .put(buf.clone())
                .wait()
                .map_err(|e| e.to_string())?;
            state_pub
                .put(b"PIMP-short".to_vec())
                .wait()
                .map_err(|e| e.to_string())?;
            encode_state(&state, schema ^ 0xdead, &mut buf);
            state_pub
                .put(buf.clone())
                .wait()
                .map_err(|e| e.to_string())?;
        }
        if faults.skip == Some(k) {
            continue;
        }
        encode_state(&state, schema, &mut buf);
        state_pub
            .put(buf.clone())
            .wait()
            .map_err(|e| e.to_string())?;
        if faults.vanish_at == Some(k) {
            drop(token);
            let _ = session.close().wait();
            return Ok(log);
        }
        // Receive until command k (bounded).
        let wait_until = (Instant::now() + Duration::from_secs(5)).min(deadline);
        loop {
            let now = Instant::now();
            if now >= wait_until {
                return Err(format!("no command {k}"));
            }
            let Ok(Some(s)) = sub.recv_timeout(wait_until - now) else {
                continue;
            };
            if !s.key_expr().as_str().ends_with("/command") {
                let req: serde_json::Value =
                    serde_json::from_slice(&s.payload().to_bytes()).unwrap_or_default();
                let op = req["op"].as_str().unwrap_or("").to_owned();
                log.ops.push(op.clone());
                if op == "stop" && req["expect"] == "running" {
                    // A stop mid-run (the bridge was interrupted): ACK with the stats so far.
                    let stats = serde_json::json!({"steps": k, "applied": applied});
                    reply(
                        req["seq"].as_u64().unwrap_or(0),
                        true,
                        SimState::Stopped,
                        serde_json::json!({"stats": stats}),
                    )?;
                    log.stopped = true;
                    let _ = alive.recv_timeout(Duration::from_millis(200));
                    drop(token);
                    let _ = session.close().wait();
                    return Ok(log);
                }
                log.unexpected
                    .push(format!("{op} during RUNNING at k = {k}"));
                continue;
            }
            match decode_command(&s.payload().to_bytes(), schema, n) {
                Ok(c) if c.k == k && c.t_ns == state.t_ns => {
                    log.commands.push(c);
                    applied += 1;
                    break;
                }
                Ok(c) => log
                    .unexpected
                    .push(format!("command {} while waiting for {k}", c.k)),
                Err(e) => log.unexpected.push(format!("bad command: {e}")),
            }
        }
    }

    // Wait for stop (bounded), noting any extra command meanwhile.
    let stats = serde_json::json!({
        "steps": steps, "applied": applied, "missed": 0, "max_consecutive_missed": 0,
        "discarded": {"stale": 0, "future": 0, "duplicate": 0, "malformed": 0, "schema": 0},
        "overruns": 0, "rtt_us": {"p50": 1.0, "p99": 2.0, "max": 3.0}
    });
    let wait_until = (Instant::now() + Duration::from_secs(10)).min(deadline);
    while Instant::now() < wait_until {
        let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(100)) else {
            continue;
        };
        if s.key_expr().as_str().ends_with("/command") {
            log.unexpected.push("a command after the last state".into());
            continue;
        }
        let req: serde_json::Value =
            serde_json::from_slice(&s.payload().to_bytes()).map_err(|e| e.to_string())?;
        let op = req["op"].as_str().unwrap_or("").to_owned();
        log.ops.push(op.clone());
        if op == "stop" && req["expect"] == "running" {
            reply(
                req["seq"].as_u64().unwrap_or(0),
                true,
                SimState::Stopped,
                serde_json::json!({"stats": stats}),
            )?;
            log.stopped = true;
            break;
        }
    }
    // Give the reply time to leave before the session closes.
    let _ = alive.recv_timeout(Duration::from_millis(200));
    drop(token);
    let _ = session.close().wait();
    Ok(log)
}

/// Writes a run file for `robot` with `steps` steps of 1 ms and the given timeouts.
pub fn write_run_file(dir: &Path, robot: &str, steps: u64, extra_timeouts: &str) -> PathBuf {
    let fmu = fmu_path("PreImpact.fmu");
    let run = format!(
        r#"{{"fmu": {fmu:?}, "step_ns": 1000000, "steps": {steps},
            "timeouts": {{"connect_ns": 20000000000, "state_ns": 500000000, "max_state_timeouts": 10 {extra_timeouts}}},
            "robots": [{{"id": "{robot}", "parameters": {{"gains": 1}}}}]}}"#
    );
    let path = dir.join("run.json");
    std::fs::write(&path, run).expect("write run file");
    path
}

/// The names of the FMU's outputs in modelDescription order, and the number of String outputs
/// among them, by a plain text scan of `modelDescription.xml` (independent of the bridge's
/// parsing): every element inside `<ModelVariables>` with `causality="output"` — FMI 2's
/// `<ScalarVariable>`, FMI 3's `<Float64>`, `<Int32>`, …
pub fn fmu_outputs(file: &str) -> (Vec<String>, usize) {
    use fmi::traits::FmiImport as _;
    let path = fmu_path(file);
    // rust-fmi only unzips here; the XML is read as text.
    let version = fmi::import::peek_descr_path(&path)
        .expect("modelDescription")
        .fmi_version;
    let xml = if version.starts_with("2.") {
        let i: fmi::fmi2::import::Fmi2Import = fmi::import::from_path(&path).expect("unzip");
        std::fs::read_to_string(i.archive_path().join("modelDescription.xml"))
    } else {
        let i: fmi::fmi3::import::Fmi3Import = fmi::import::from_path(&path).expect("unzip");
        std::fs::read_to_string(i.archive_path().join("modelDescription.xml"))
    }
    .expect("read modelDescription.xml");
    let start = xml.find("<ModelVariables>").expect("<ModelVariables>");
    let end = xml.find("</ModelVariables>").expect("</ModelVariables>");
    let body = &xml[start..end];
    let attr = |tag: &str, key: &str| -> Option<String> {
        let at = tag.find(&format!(" {key}=\""))? + key.len() + 3;
        let len = tag[at..].find('"')?;
        Some(
            tag[at..at + len]
                .replace("&lt;", "<")
                .replace("&gt;", ">")
                .replace("&quot;", "\"")
                .replace("&apos;", "'")
                .replace("&amp;", "&"),
        )
    };
    let mut names = Vec::new();
    let mut strings = 0;
    // Each element (FMI 2: the ScalarVariable and its type child up to the closing tag).
    let mut rest = body;
    while let Some(open) = rest.find('<') {
        rest = &rest[open + 1..];
        let close = rest.find('>').expect("a closed tag");
        let tag = &rest[..close];
        if !tag.starts_with('/') && attr(tag, "causality").as_deref() == Some("output") {
            let kind = tag.split_whitespace().next().unwrap_or("");
            let is_string = if kind == "ScalarVariable" {
                // FMI 2: the type is the first child element.
                rest[close..]
                    .trim_start_matches(|c: char| c == '>' || c.is_whitespace())
                    .starts_with("<String")
            } else {
                kind == "String"
            };
            if is_string {
                strings += 1;
            } else {
                names.push(attr(tag, "name").expect("a name"));
            }
        }
        rest = &rest[close..];
    }
    (names, strings)
}
