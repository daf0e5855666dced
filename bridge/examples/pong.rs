//! Plain zenoh ping-pong, the baseline of `scripts/bench_bridge.sh`: answers every sample on
//! `bench/<id>/ping` with a payload of `--reply-bytes` on `bench/<id>/pong`, through the same zenoh
//! configuration and publisher settings the bridge uses for commands (express, priority RealTime,
//! congestion control Block), and nothing else: no protocol, no FMU. An empty ping ends it; so does
//! `--max-wall-s` (bounded, for scripts).
//!
//! ```sh
//! cargo run --release -p preimpact-bridge --example pong -- --zenoh-config bridge/config/zenoh-loopback.json5 \
//!     --listen tcp/127.0.0.1:7447 --id bench0 --reply-bytes 96
//! ```

use std::process::ExitCode;
use std::time::{Duration, Instant};

use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait as _;

struct Args {
    config: String,
    listen: Vec<String>,
    connect: Vec<String>,
    id: String,
    reply_bytes: usize,
    max_wall: Duration,
}

fn parse() -> Result<Args, String> {
    let mut args = Args {
        config: String::new(),
        listen: Vec::new(),
        connect: Vec::new(),
        id: "bench0".into(),
        reply_bytes: 96,
        max_wall: Duration::from_secs(300),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--zenoh-config" => args.config = value()?,
            "--listen" => args.listen.push(value()?),
            "--connect" => args.connect.push(value()?),
            "--id" => args.id = value()?,
            "--reply-bytes" => {
                args.reply_bytes = value()?
                    .parse()
                    .map_err(|e| format!("--reply-bytes: {e}"))?
            }
            "--max-wall-s" => {
                let s: f64 = value()?.parse().map_err(|e| format!("--max-wall-s: {e}"))?;
                if !(s.is_finite() && s > 0.0) {
                    return Err(format!("--max-wall-s must be finite and > 0, got {s}"));
                }
                args.max_wall = Duration::from_secs_f64(s);
            }
            other => return Err(format!("unknown option {other}")),
        }
    }
    if args.config.is_empty() {
        return Err("--zenoh-config is required".into());
    }
    Ok(args)
}

fn run(args: Args) -> Result<u64, String> {
    let mut config =
        zenoh::Config::from_file(&args.config).map_err(|e| format!("{}: {e}", args.config))?;
    for (key, endpoints) in [
        ("listen/endpoints", &args.listen),
        ("connect/endpoints", &args.connect),
    ] {
        if !endpoints.is_empty() {
            let json = serde_json::to_string(endpoints).map_err(|e| e.to_string())?;
            config
                .insert_json5(key, &json)
                .map_err(|e| format!("{key}: {e}"))?;
        }
    }
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| format!("zenoh: {e}"))?;
    let sub = session
        .declare_subscriber(format!("bench/{}/ping", args.id))
        .wait()
        .map_err(|e| format!("subscriber: {e}"))?;
    let publisher = session
        .declare_publisher(format!("bench/{}/pong", args.id))
        .express(true)
        .priority(Priority::RealTime)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| format!("publisher: {e}"))?;
    let _token = session
        .liveliness()
        .declare_token(format!("bench/{}/pong", args.id))
        .wait()
        .map_err(|e| format!("token: {e}"))?;
    let reply = vec![0u8; args.reply_bytes];
    let end = Instant::now() + args.max_wall;
    let mut answered = 0u64;
    loop {
        let Some(sample) = sub
            .recv_deadline(end)
            .map_err(|e| format!("receive: {e}"))?
        else {
            return Err(format!(
                "no ping within --max-wall-s after {answered} answers"
            ));
        };
        if sample.payload().is_empty() {
            break;
        }
        publisher
            .put(reply.clone())
            .wait()
            .map_err(|e| format!("put: {e}"))?;
        answered += 1;
    }
    session.close().wait().map_err(|e| format!("close: {e}"))?;
    Ok(answered)
}

fn main() -> ExitCode {
    match parse().and_then(run) {
        Ok(n) => {
            eprintln!("pong: answered {n} pings");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
