//! The command line (README, "The bridge"): `run`, `echo`, `layout`; the robot threads on one
//! shared zenoh session, the progress line, the final table and JSON, the exit status.

use crate::fmu_host::{install_logger, FmuError, FmuHost};
use crate::protocol::{self, Pacing};
use crate::record;
use crate::robot::{serve, Progress, RobotSpec, Stepper};
use crate::runfile::{RunFile, Timeouts};
use crate::stats::{Outcome, RobotReport, RunReport};
use crate::stepper::{FmuStepper, ZeroStepper};
use crate::zconfig;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

/// Runs PreImpact.fmu in lock-step over Zenoh against remote simulators.
#[derive(Parser, Debug)]
#[command(name = "preimpact-bridge", version, about)]
pub struct Cli {
    /// The command.
    #[command(subcommand)]
    pub cmd: Cmd,
}

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Cmd {
    /// Serve the robots of a run file with the FMU.
    Run(RunArgs),
    /// Baseline: answer each state with a zero command, no FMU.
    Echo(EchoArgs),
    /// Print the canonical layout string and its schema hash (JSON).
    Layout(LayoutArgs),
}

/// The zenoh options shared by `run` and `echo`.
#[derive(Args, Debug)]
pub struct ZenohArgs {
    /// zenoh json5 configuration [default: bridge/config/zenoh-loopback.json5 of the source tree].
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Endpoint to listen on (repeatable) [default: tcp/127.0.0.1:7447 if no --connect].
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint to connect to (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
}

/// The output options shared by `run` and `echo`.
#[derive(Args, Debug)]
pub struct OutputArgs {
    /// Also write the statistics JSON to this file.
    #[arg(long, value_name = "PATH")]
    pub stats_json: Option<PathBuf>,
    /// Period of the progress line on stderr, ms.
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub progress_ms: u64,
    /// No progress line and no table (the JSON on stdout stays).
    #[arg(long)]
    pub quiet: bool,
}

/// `preimpact-bridge run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// The run file (JSON, README "Run file").
    #[arg(long, value_name = "RUN.json")]
    pub run_file: PathBuf,
    /// The FMU to load instead of the run file's `fmu`.
    #[arg(long, value_name = "PATH")]
    pub fmu: Option<PathBuf>,
    /// Zenoh options.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Output options.
    #[command(flatten)]
    pub output: OutputArgs,
    /// Write every FMU output at every step to DIR/ROBOT.fmu.csv, one file per robot id
    /// (README, "Recording"); DIR is created if missing.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
}

/// `preimpact-bridge echo`.
#[derive(Args, Debug)]
pub struct EchoArgs {
    /// The robot id to serve.
    #[arg(long, value_name = "ID")]
    pub robot: String,
    /// Joint count of the layout.
    #[arg(long, value_name = "N", default_value_t = 7)]
    pub joints: usize,
    /// Exchanges of the run (sent in `configure`).
    #[arg(long, value_name = "N", default_value_t = 10_000)]
    pub steps: u64,
    /// Step, ns.
    #[arg(long, value_name = "NS", default_value_t = 1_000_000)]
    pub step_ns: u64,
    /// Pacing: afap or realtime.
    #[arg(long, value_parser = parse_pacing, default_value = "afap")]
    pub pacing: Pacing,
    /// Zenoh options.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Output options.
    #[command(flatten)]
    pub output: OutputArgs,
}

/// `preimpact-bridge layout`.
#[derive(Args, Debug)]
pub struct LayoutArgs {
    /// Joint count.
    #[arg(long, value_name = "N", default_value_t = 7)]
    pub joints: usize,
}

fn parse_pacing(s: &str) -> Result<Pacing, String> {
    match s {
        "afap" => Ok(Pacing::Afap),
        "realtime" => Ok(Pacing::Realtime),
        _ => Err(format!("{s:?} is neither afap nor realtime")),
    }
}

/// Set by SIGINT / SIGTERM; every loop checks it.
static STOP: AtomicBool = AtomicBool::new(false);

/// Runs the command line `args`; returns the exit status (README, "The bridge").
pub fn main_with(args: impl IntoIterator<Item = std::ffi::OsString>) -> u8 {
    let cli = match Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            let code = match e.kind() {
                ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => 0,
                _ => 1,
            };
            let _ = e.print();
            return code;
        }
    };
    let r = match cli.cmd {
        Cmd::Layout(a) => layout(&a),
        Cmd::Run(a) => run(&a),
        Cmd::Echo(a) => echo(&a),
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            1
        }
    }
}

type AppResult = Result<u8, String>;

fn layout(a: &LayoutArgs) -> AppResult {
    if a.joints == 0 {
        return Err("--joints must be >= 1".into());
    }
    let v = serde_json::json!({
        "layout": protocol::layout(a.joints),
        "schema": protocol::schema_hex(protocol::schema(a.joints)),
    });
    println!("{v}");
    Ok(0)
}

fn install_signals() -> Result<(), String> {
    ctrlc::set_handler(|| STOP.store(true, Ordering::Relaxed))
        .map_err(|e| format!("cannot install the SIGINT/SIGTERM handler: {e}"))
}

/// Makes a robot's responder on the robot's own thread (rust-fmi instances are not `Send`).
type Factory = Box<dyn FnOnce() -> Result<Box<dyn Stepper>, String> + Send>;

fn run(a: &RunArgs) -> AppResult {
    let run = RunFile::load(&a.run_file, a.fmu.as_deref()).map_err(|e| e.to_string())?;
    if !run.fmu.is_file() {
        return Err(FmuError::NotFound(run.fmu.clone()).to_string());
    }
    let config = zconfig::load(
        a.zenoh.zenoh_config.as_deref(),
        &a.zenoh.listen,
        &a.zenoh.connect,
    )
    .map_err(|e| e.to_string())?;
    // Before any zenoh session: a path that cannot be written is a bad command line.
    let files: Vec<Option<_>> = match &a.record {
        Some(dir) => record::create_files(dir, run.robots.iter().map(|r| r.id.as_str()))?
            .into_iter()
            .map(Some)
            .collect(),
        None => run.robots.iter().map(|_| None).collect(),
    };
    install_logger();
    let robots: Vec<(RobotSpec, Factory)> = run
        .robots
        .iter()
        .zip(files)
        .map(|(robot, file)| {
            let spec = RobotSpec {
                id: robot.id.clone(),
                step_ns: run.step_ns,
                steps: run.steps,
                pacing: run.pacing,
                timeouts: run.timeouts,
                damping: run.safe_hold.damping.clone(),
                scene: robot.scene.clone(),
            };
            let fmu = run.fmu.clone();
            let robot = robot.clone();
            let damping = run.safe_hold.damping.clone();
            let factory: Factory = Box::new(move || {
                let host = FmuHost::load(&fmu, &robot.id)
                    .map_err(|e| format!("robot {}: {e}", robot.id))?;
                let mut s = FmuStepper::new(host, &robot, &damping)?;
                if let Some((path, file)) = file {
                    s.record_to(file, path)?;
                }
                Ok(Box::new(s) as Box<dyn Stepper>)
            });
            (spec, factory)
        })
        .collect();
    serve_all(config, robots, &a.output)
}

fn echo(a: &EchoArgs) -> AppResult {
    if !protocol::valid_robot_id(&a.robot) {
        return Err(format!(
            "--robot {:?} is not a single key chunk [A-Za-z0-9_-]+",
            a.robot
        ));
    }
    if a.joints == 0 || a.steps == 0 || a.step_ns == 0 {
        return Err("--joints, --steps and --step-ns must be >= 1".into());
    }
    let config = zconfig::load(
        a.zenoh.zenoh_config.as_deref(),
        &a.zenoh.listen,
        &a.zenoh.connect,
    )
    .map_err(|e| e.to_string())?;
    let damping = (0..a.joints)
        .map(|i| if i < 4 { 10.0 } else { 3.0 })
        .collect();
    let spec = RobotSpec {
        id: a.robot.clone(),
        step_ns: a.step_ns,
        steps: a.steps,
        pacing: a.pacing,
        timeouts: Timeouts::default(),
        damping,
        scene: serde_json::json!({}),
    };
    let joints = a.joints;
    let factory: Factory =
        Box::new(move || Ok(Box::new(ZeroStepper { joints }) as Box<dyn Stepper>));
    serve_all(config, vec![(spec, factory)], &a.output)
}

/// Bound on one robot thread's set-up (unzipping and instantiating the FMU).
const SETUP_WAIT: Duration = Duration::from_secs(120);

/// One thread per robot on one session: set up every responder first (any error → exit 1
/// before anything is declared), then serve, print progress, report.
fn serve_all(
    config: zenoh::Config,
    robots: Vec<(RobotSpec, Factory)>,
    output: &OutputArgs,
) -> AppResult {
    install_signals()?;
    let session = zconfig::open(config).map_err(|e| e.to_string())?;
    let epoch = Instant::now();
    let (ready_tx, ready_rx) = mpsc::channel::<(usize, Result<(), String>)>();
    let mut threads: Vec<Thread> = Vec::new();
    for (i, (spec, factory)) in robots.into_iter().enumerate() {
        let (go_tx, go_rx) = mpsc::channel::<bool>();
        let progress = Arc::new(Progress::default());
        let p = Arc::clone(&progress);
        let session = session.clone();
        let ready_tx = ready_tx.clone();
        let id = spec.id.clone();
        let handle = std::thread::Builder::new()
            .name(spec.id.clone())
            .spawn(move || -> Option<RobotReport> {
                let mut stepper = match factory() {
                    Ok(s) => {
                        let _ = ready_tx.send((i, Ok(())));
                        s
                    }
                    Err(e) => {
                        let _ = ready_tx.send((i, Err(e)));
                        return None;
                    }
                };
                if !go_rx.recv_timeout(SETUP_WAIT * 2).unwrap_or(false) {
                    // Another robot's set-up failed: that error is the one reported.
                    let _ = stepper.finish();
                    return None;
                }
                Some(serve(&session, &spec, stepper.as_mut(), &STOP, &p, epoch))
            })
            .map_err(|e| format!("cannot start the thread of robot {id}: {e}"))?;
        threads.push((id, handle, go_tx, progress));
    }
    drop(ready_tx);
    let mut setup_error = None;
    for _ in 0..threads.len() {
        match ready_rx.recv_timeout(SETUP_WAIT) {
            Ok((_, Ok(()))) => {}
            Ok((_, Err(e))) => {
                setup_error.get_or_insert(e);
            }
            Err(_) => {
                setup_error.get_or_insert("a robot's FMU set-up did not finish".into());
                break;
            }
        }
    }
    let go = setup_error.is_none();
    for (_, _, go_tx, _) in &threads {
        let _ = go_tx.send(go);
    }
    if !go {
        for (_, handle, _, _) in threads {
            let _ = handle.join();
        }
        let _ = zenoh::Wait::wait(session.close());
        return Err(setup_error.unwrap_or_default());
    }

    let period = Duration::from_millis(output.progress_ms.max(1));
    let mut next_print = Instant::now() + period;
    while !threads.iter().all(|(_, h, _, _)| h.is_finished()) {
        std::thread::sleep(Duration::from_millis(20).min(period));
        if !output.quiet && output.progress_ms > 0 && Instant::now() >= next_print {
            next_print += period;
            eprintln!("{}", progress_line(&threads, epoch));
        }
    }
    let mut reports = Vec::new();
    for (id, handle, _, _) in threads {
        match handle.join() {
            Ok(Some(r)) => reports.push(r),
            Ok(None) | Err(_) => {
                let mut r = RobotReport::new(&id, Outcome::Failed);
                r.reason = Some("the robot's thread ended abnormally".into());
                reports.push(r);
            }
        }
    }
    let _ = zenoh::Wait::wait(session.close());
    let report = RunReport::new(reports);
    if !output.quiet {
        eprint!("{}", report.table());
    }
    let json = serde_json::to_string(&report).map_err(|e| e.to_string())?;
    println!("{json}");
    if let Some(path) = &output.stats_json {
        std::fs::write(path, format!("{json}\n"))
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(report.result.exit_code())
}

type Thread = (
    String,
    std::thread::JoinHandle<Option<RobotReport>>,
    mpsc::Sender<bool>,
    Arc<Progress>,
);

fn progress_line(threads: &[Thread], epoch: Instant) -> String {
    let now = Instant::now().saturating_duration_since(epoch).as_nanos() as f64;
    threads
        .iter()
        .map(|(id, _, _, p)| {
            let steps = p.steps.load(Ordering::Relaxed);
            let total = p.total.load(Ordering::Relaxed);
            let t = p.t_ns.load(Ordering::Relaxed) as f64 * 1e-9;
            let wall0 = p.wall0_ns.load(Ordering::Relaxed);
            let rtf = if wall0 > 0 && now > wall0 as f64 {
                let sim = (p.t_ns.load(Ordering::Relaxed) - p.t0_ns.load(Ordering::Relaxed)) as f64;
                sim / (now - wall0 as f64)
            } else {
                0.0
            };
            format!("{id} {steps}/{total} t={t:.3} s rtf={rtf:.2}")
        })
        .collect::<Vec<_>>()
        .join(" | ")
}
