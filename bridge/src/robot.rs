//! The bridge side of one robot's lock-step run (PROTOCOL.md): the start barrier ("Liveliness
//! and the start barrier"), the control handshake with `seq` / `expect` and bounded reply waits
//! ("Control messages"), the step loop ("Exactly one command per state", bridge part) and the
//! fault handling ("Faults and what each side does").
//!
//! Everything the simulator publishes under `preimpact/<robot>/sim/*`, and its liveliness
//! token, reaches this robot's thread through ONE channel: the zenoh callbacks only stamp the
//! arrival time and hand the sample over. The loop does one blocking, time-bounded receive on
//! that channel at a time (in slices of [`POLL`] so Ctrl-C is seen promptly).
//!
//! The FMU (or the zero responder of `echo`) sits behind [`Stepper`]: this module never calls
//! FMI itself.

use crate::fmu_host::FmuStatus;
use crate::protocol::{
    self, decode_state_into, encode_command, Command, Configure, DecodeError, Event, Keys, Op,
    Pacing, Reply, Request, SimState, SimTimeouts, State,
};
use crate::runfile::Timeouts;
use crate::stats::{Discarded, Outcome, RobotReport, Samples, Statuses};
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::Wait as _;

/// The longest single blocking receive: the granularity at which Ctrl-C is noticed.
pub const POLL: Duration = Duration::from_millis(50);
/// Pause between retries of a request NACKed with "bridge not alive".
const RETRY: Duration = Duration::from_millis(100);
/// Bound on the reply to the `stop` / `reset` sent on Ctrl-C.
const SHUTDOWN_WAIT: Duration = Duration::from_secs(3);

/// What one robot's run is.
#[derive(Debug, Clone)]
pub struct RobotSpec {
    /// Robot id.
    pub id: String,
    /// Step, ns.
    pub step_ns: u64,
    /// Exchanges of the run.
    pub steps: u64,
    /// Pacing.
    pub pacing: Pacing,
    /// Timeouts (the simulator's are sent in `configure`).
    pub timeouts: Timeouts,
    /// Safe-hold damping, one per joint.
    pub damping: Vec<f64>,
    /// Simulator-specific options.
    pub scene: serde_json::Value,
}

/// What answered one state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Answer {
    /// The worst status of the step's calls (set inputs, doStep, get τ).
    pub status: FmuStatus,
    /// Whether a `doStep` ran.
    pub stepped: bool,
    /// Whether τ is valid to publish (false only if it could not be read after an error).
    pub publish: bool,
}

/// The responder behind the protocol: the FMU for `run`, zeros for `echo`.
pub trait Stepper {
    /// Joint count n.
    fn joints(&self) -> usize;
    /// Initializes at `t_ns` with the simulator's initial `q`, `dq`.
    fn initialize(&mut self, t_ns: i64, q: &[f64], dq: &[f64]) -> Result<(), String>;
    /// Answers `state`: set its inputs (and the schedule's due at its `t_ns`), step from
    /// `t_prev_ns` to `state.t_ns` if later, write τ into `tau`.
    fn step(&mut self, state: &State, t_prev_ns: i64, tau: &mut [f64]) -> Answer;
    /// Whether [`Stepper::record`] writes anything (`run --record`).
    fn records(&self) -> bool {
        false
    }
    /// Writes the row of the state just answered, whose step had `status` (README,
    /// "Recording"). Called after its command was published (or withheld); an error ends the
    /// run as failed.
    fn record(&mut self, _state: &State, _status: FmuStatus) -> Result<(), String> {
        Ok(())
    }
    /// Flushes the recording and terminates the FMU (idempotent: later calls do nothing); the
    /// recording's flush error, if any.
    fn finish(&mut self) -> Result<(), String>;
}

/// Progress shared with the main thread's progress line.
#[derive(Debug, Default)]
pub struct Progress {
    /// Exchanges of the run.
    pub total: AtomicU64,
    /// Accepted states.
    pub steps: AtomicU64,
    /// Simulated time of the last accepted state, ns.
    pub t_ns: AtomicI64,
    /// Simulated time of the first accepted state, ns.
    pub t0_ns: AtomicI64,
    /// Wall time of the first accepted state, ns since the `epoch` passed to [`serve`]; 0 = not yet.
    pub wall0_ns: AtomicU64,
    /// Set when the robot's thread is done.
    pub done: AtomicBool,
}

/// What reaches the robot's thread, stamped on arrival.
enum Incoming {
    /// A sample on `sim/*`.
    Data(zenoh::sample::Sample, Instant),
    /// The simulator's token appeared (true) or vanished (false).
    Alive(bool),
}

/// The end of a run before or instead of completion.
#[derive(Debug)]
struct End {
    outcome: Outcome,
    reason: String,
}

fn end(outcome: Outcome, reason: impl Into<String>) -> End {
    End {
        outcome,
        reason: reason.into(),
    }
}

enum Wait {
    Msg(Incoming),
    Timeout,
}

/// The zenoh side of one robot: its channel, publishers and token.
struct Link<'a> {
    rx: mpsc::Receiver<Incoming>,
    command: zenoh::pubsub::Publisher<'static>,
    control: zenoh::pubsub::Publisher<'static>,
    stop: &'a AtomicBool,
    /// Set while leaving after Ctrl-C: the shutdown exchange itself must not be interrupted.
    ignore_stop: bool,
    seq: u64,
    state: SimState,
    sim_seen: bool,
    discarded: Discarded,
    sim_stats: serde_json::Value,
    /// States that arrived while `start` was outstanding: kept for the step loop (a reply and
    /// a state may arrive in either order, PROTOCOL.md "start").
    early: std::collections::VecDeque<Incoming>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _liveliness: zenoh::pubsub::Subscriber<()>,
    _token: zenoh::liveliness::LivelinessToken,
}

fn zerr(what: &str, e: zenoh::Error) -> End {
    end(Outcome::Failed, format!("{what}: {e}"))
}

impl<'a> Link<'a> {
    /// Declares the subscribers, then the publishers, then the bridge's token (PROTOCOL.md,
    /// "Liveliness and the start barrier", 1).
    fn declare(session: &zenoh::Session, keys: &Keys, stop: &'a AtomicBool) -> Result<Self, End> {
        let (tx, rx) = mpsc::channel();
        let data_tx = tx.clone();
        let subscriber = session
            .declare_subscriber(keys.sim_all.clone())
            .callback(move |s| {
                let _ = data_tx.send(Incoming::Data(s, Instant::now()));
            })
            .wait()
            .map_err(|e| zerr("declare subscriber", e))?;
        let liveliness = session
            .liveliness()
            .declare_subscriber(keys.sim_alive.clone())
            .history(true)
            .callback(move |s| {
                let _ = tx.send(Incoming::Alive(s.kind() == SampleKind::Put));
            })
            .wait()
            .map_err(|e| zerr("declare liveliness subscriber", e))?;
        let command = session
            .declare_publisher(keys.command.clone())
            .express(true)
            .priority(Priority::RealTime)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| zerr("declare command publisher", e))?;
        // The same priority as the commands, so a `stop` never overtakes the last command.
        let control = session
            .declare_publisher(keys.control.clone())
            .priority(Priority::RealTime)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| zerr("declare control publisher", e))?;
        let token = session
            .liveliness()
            .declare_token(keys.bridge_alive.clone())
            .wait()
            .map_err(|e| zerr("declare liveliness token", e))?;
        Ok(Self {
            rx,
            command,
            control,
            stop,
            ignore_stop: false,
            seq: 0,
            state: SimState::Alive,
            sim_seen: false,
            discarded: Discarded::default(),
            sim_stats: serde_json::Value::Null,
            early: std::collections::VecDeque::new(),
            _subscriber: subscriber,
            _liveliness: liveliness,
            _token: token,
        })
    }

    /// One bounded receive until `deadline`; Ctrl-C ends it with `interrupted`.
    fn recv(&mut self, deadline: Instant) -> Result<Wait, End> {
        if self.state == SimState::Running {
            if let Some(m) = self.early.pop_front() {
                return Ok(Wait::Msg(m));
            }
        }
        loop {
            if !self.ignore_stop && self.stop.load(Ordering::Relaxed) {
                return Err(end(Outcome::Interrupted, "interrupted"));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(Wait::Timeout);
            }
            match self.rx.recv_timeout((deadline - now).min(POLL)) {
                Ok(Incoming::Alive(false)) if self.sim_seen => {
                    return Err(end(
                        Outcome::Lost,
                        "the simulator's liveliness token vanished",
                    ))
                }
                Ok(Incoming::Alive(true)) => {
                    self.sim_seen = true;
                    return Ok(Wait::Msg(Incoming::Alive(true)));
                }
                Ok(Incoming::Alive(false)) => {}
                Ok(m) => return Ok(Wait::Msg(m)),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(end(Outcome::Lost, "the zenoh session closed"))
                }
            }
        }
    }

    /// Waits for the simulator's token (bounded by `connect_ns`).
    fn wait_for_sim(&mut self, timeouts: &Timeouts) -> Result<(), End> {
        let deadline = Instant::now() + Duration::from_nanos(timeouts.connect_ns);
        while !self.sim_seen {
            match self.recv(deadline)? {
                Wait::Timeout => {
                    return Err(end(
                        Outcome::Lost,
                        format!(
                            "no simulator token within {} s (timeouts.connect_ns)",
                            timeouts.connect_ns as f64 * 1e-9
                        ),
                    ))
                }
                Wait::Msg(Incoming::Data(s, _)) => self.off_loop(&s)?,
                Wait::Msg(Incoming::Alive(_)) => {}
            }
        }
        Ok(())
    }

    /// A sample outside the step loop and not the awaited reply: discarded and counted; an
    /// `error` event ends the run.
    fn off_loop(&mut self, s: &zenoh::sample::Sample) -> Result<(), End> {
        let key = s.key_expr().as_str();
        if key.ends_with("/reply") {
            self.discarded.unexpected_reply += 1;
        } else if key.ends_with("/event") {
            return self.event(s);
        } else if key.ends_with("/state") {
            // A state outside RUNNING (a previous run's, or a misbehaving simulator's).
            self.discarded.stale += 1;
        }
        Ok(())
    }

    /// Handles an event: `error` fails the run; `stopped` records the simulator's stats and
    /// returns Ok (the caller decides whether that is the end).
    fn event(&mut self, s: &zenoh::sample::Sample) -> Result<(), End> {
        let bytes = s.payload().to_bytes();
        let Ok(e) = serde_json::from_slice::<Event>(&bytes) else {
            self.discarded.malformed += 1;
            return Ok(());
        };
        match e.state {
            SimState::Error => {
                self.state = SimState::Error;
                Err(end(
                    Outcome::Failed,
                    format!(
                        "the simulator went to ERROR at k = {}: {}",
                        e.k.map_or_else(|| "?".into(), |k| k.to_string()),
                        e.reason.unwrap_or_default()
                    ),
                ))
            }
            SimState::Stopped => {
                self.state = SimState::Stopped;
                if let Some(stats) = e.stats {
                    self.sim_stats = stats;
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// Publishes `op` and waits (bounded by `wait`) for the reply with its `seq`. With
    /// `stopped_ends`, a `stopped` event also ends the wait (`Ok(None)`).
    fn request(
        &mut self,
        op: Op,
        configure: Option<Configure>,
        wait: Duration,
        stopped_ends: bool,
    ) -> Result<Option<Reply>, End> {
        self.seq += 1;
        let req = Request {
            seq: self.seq,
            op,
            expect: self.state,
            configure,
        };
        let json = serde_json::to_vec(&req)
            .map_err(|e| end(Outcome::Failed, format!("encode {op:?}: {e}")))?;
        self.control
            .put(json)
            .wait()
            .map_err(|e| zerr("publish control", e))?;
        let deadline = Instant::now() + wait;
        loop {
            match self.recv(deadline)? {
                Wait::Timeout => {
                    return Err(end(
                        Outcome::Failed,
                        format!(
                            "no reply to {op:?} (seq {}) within {:.1} s",
                            self.seq,
                            wait.as_secs_f64()
                        ),
                    ))
                }
                Wait::Msg(Incoming::Alive(_)) => {}
                Wait::Msg(Incoming::Data(s, at)) => {
                    let key = s.key_expr().as_str();
                    if key.ends_with("/reply") {
                        let bytes = s.payload().to_bytes();
                        match serde_json::from_slice::<Reply>(&bytes) {
                            Ok(r) if r.seq == self.seq => {
                                self.state = r.state;
                                return Ok(Some(r));
                            }
                            _ => self.discarded.unexpected_reply += 1,
                        }
                    } else if key.ends_with("/event") {
                        self.event(&s)?;
                        if stopped_ends && self.state == SimState::Stopped {
                            return Ok(None);
                        }
                    } else if op == Op::Start && key.ends_with("/state") {
                        self.early.push_back(Incoming::Data(s, at));
                    } else {
                        self.off_loop(&s)?;
                    }
                }
            }
        }
    }

    /// A request that must be ACKed; a NACK with "bridge not alive" is retried until the
    /// deadline (the simulator may see our token a moment after we see its).
    fn must(
        &mut self,
        op: Op,
        configure: Option<Configure>,
        timeouts: &Timeouts,
    ) -> Result<Reply, End> {
        let wait = Duration::from_nanos(timeouts.connect_ns);
        let deadline = Instant::now() + wait;
        loop {
            let r = self
                .request(op, configure.clone(), wait, false)?
                .ok_or_else(|| end(Outcome::Failed, "the simulator stopped"))?;
            if r.ack {
                return Ok(r);
            }
            let reason = r.reason.unwrap_or_default();
            if reason == "bridge not alive" && Instant::now() + RETRY < deadline {
                std::thread::sleep(RETRY);
                continue;
            }
            return Err(end(
                Outcome::Failed,
                format!("{op:?} NACKed in state {}: {reason}", r.state),
            ));
        }
    }

    /// Best-effort end of the simulator's run: `stop` when RUNNING (collecting its stats),
    /// `reset` when CONFIGURED / INITIALIZED. Errors are returned for the report.
    fn leave(&mut self, wait: Duration) -> Result<(), End> {
        match self.state {
            SimState::Running => {
                match self.request(Op::Stop, None, wait, true)? {
                    // The simulator stopped by itself: its `stopped` event has the stats.
                    None => Ok(()),
                    Some(r) if r.ack => {
                        if let Some(stats) = r.stats {
                            self.sim_stats = stats;
                        }
                        Ok(())
                    }
                    Some(r) if r.state == SimState::Stopped => Ok(()),
                    Some(r) => Err(end(
                        Outcome::Failed,
                        format!(
                            "stop NACKed in state {}: {}",
                            r.state,
                            r.reason.unwrap_or_default()
                        ),
                    )),
                }
            }
            SimState::Configured | SimState::Initialized => {
                self.request(Op::Reset, None, wait, false).map(|_| ())
            }
            _ => Ok(()),
        }
    }
}

/// Counters of the step loop.
struct Counters {
    steps: u64,
    fmu_steps: u64,
    statuses: Statuses,
    service: Samples,
    cycle: Samples,
    /// Duration of each `--record` row (read, format, buffered write).
    record: Samples,
    gaps: u64,
    state_timeouts: u64,
}

/// Serves one robot's run on this thread and reports it; never panics on peer input.
pub fn serve(
    session: &zenoh::Session,
    spec: &RobotSpec,
    stepper: &mut dyn Stepper,
    stop: &AtomicBool,
    progress: &Progress,
    epoch: Instant,
) -> RobotReport {
    let mut c = Counters {
        steps: 0,
        fmu_steps: 0,
        statuses: Statuses::default(),
        service: Samples::with_capacity(usize::try_from(spec.steps).unwrap_or(usize::MAX)),
        cycle: Samples::with_capacity(usize::try_from(spec.steps).unwrap_or(usize::MAX)),
        record: Samples::with_capacity(if stepper.records() {
            usize::try_from(spec.steps).unwrap_or(usize::MAX)
        } else {
            0
        }),
        gaps: 0,
        state_timeouts: 0,
    };
    progress.total.store(spec.steps, Ordering::Relaxed);
    let keys = Keys::new(&spec.id);
    let (result, link) = match Link::declare(session, &keys, stop) {
        Ok(mut link) => {
            let r = run(&mut link, spec, stepper, &mut c, progress, epoch);
            (r, Some(link))
        }
        Err(e) => (Err(e), None),
    };
    // Every end of a run passes here: the recording is flushed (README, "Recording").
    let result = match (result, stepper.finish()) {
        (Ok(()), Err(f)) => Err(end(Outcome::Failed, f)),
        (Err(mut e), Err(f)) => {
            e.reason = format!("{}; {f}", e.reason);
            Err(e)
        }
        (r, Ok(())) => r,
    };
    progress.done.store(true, Ordering::Relaxed);
    let mut report = RobotReport::new(&spec.id, Outcome::Completed);
    if let Err(e) = result {
        report.result = e.outcome;
        report.reason = Some(e.reason);
    }
    report.steps = c.steps;
    report.fmu_steps = c.fmu_steps;
    report.statuses = c.statuses;
    report.service_us = c.service.percentiles();
    report.cycle_us = c.cycle.percentiles();
    report.record_us = stepper.records().then(|| c.record.percentiles());
    report.gaps = c.gaps;
    report.state_timeouts = c.state_timeouts;
    if let Some(link) = link {
        report.discarded = link.discarded;
        report.sim = link.sim_stats;
    }
    report
}

/// Handshake, step loop, stop. On any end other than completion it still tries to leave the
/// simulator in a clean state (stop / reset), except when the simulator is lost.
fn run(
    link: &mut Link<'_>,
    spec: &RobotSpec,
    stepper: &mut dyn Stepper,
    c: &mut Counters,
    progress: &Progress,
    epoch: Instant,
) -> Result<(), End> {
    let r = handshake_and_steps(link, spec, stepper, c, progress, epoch);
    match r {
        Ok(()) => {
            // The run's last command is out (or the simulator stopped by itself).
            if link.state == SimState::Running {
                link.leave(Duration::from_nanos(spec.timeouts.connect_ns))?;
            }
            Ok(())
        }
        Err(e) if e.outcome == Outcome::Lost => Err(e),
        Err(mut e) => {
            // Interrupted or failed: stop the FMU (and flush the recording) first, then tell
            // the simulator.
            if let Err(f) = stepper.finish() {
                e.reason = format!("{}; {f}", e.reason);
            }
            let wait = SHUTDOWN_WAIT.min(Duration::from_nanos(spec.timeouts.connect_ns));
            // Ctrl-C may have set the flag; let this one bounded exchange through.
            link.ignore_stop = true;
            let left = link.leave(wait);
            link.ignore_stop = false;
            if let Err(l) = left {
                log::warn!("{}: leaving the simulator: {}", spec.id, l.reason);
            }
            Err(e)
        }
    }
}

fn handshake_and_steps(
    link: &mut Link<'_>,
    spec: &RobotSpec,
    stepper: &mut dyn Stepper,
    c: &mut Counters,
    progress: &Progress,
    epoch: Instant,
) -> Result<(), End> {
    let n = stepper.joints();
    let t = &spec.timeouts;
    link.wait_for_sim(t)?;

    let configure = Configure::new(
        n,
        spec.step_ns,
        spec.steps,
        spec.pacing,
        SimTimeouts {
            command_ns: t.command_ns,
            max_misses: t.max_misses,
        },
        spec.damping.clone(),
        spec.scene.clone(),
    );
    link.must(Op::Configure, Some(configure), t)?;
    let init = link.must(Op::Initialize, None, t)?;
    let (q, dq, t0) = match (init.q, init.dq, init.t_ns) {
        (Some(q), Some(dq), Some(t0))
            if q.len() == n && dq.len() == n && q.iter().chain(&dq).all(|x| x.is_finite()) =>
        {
            (q, dq, t0)
        }
        (q, dq, t0) => {
            return Err(end(
                Outcome::Failed,
                format!(
                    "protocol violation: the initialize ACK needs q and dq of {n} finite numbers \
                     and t_ns, got q {q:?}, dq {dq:?}, t_ns {t0:?}"
                ),
            ))
        }
    };
    stepper
        .initialize(t0, &q, &dq)
        .map_err(|e| end(Outcome::Failed, format!("FMU initialization: {e}")))?;
    link.must(Op::Start, None, t)?;
    steps(link, spec, stepper, c, progress, epoch, t0)
}

/// The step loop (PROTOCOL.md, "Exactly one command per state", bridge 1–4).
fn steps(
    link: &mut Link<'_>,
    spec: &RobotSpec,
    stepper: &mut dyn Stepper,
    c: &mut Counters,
    progress: &Progress,
    epoch: Instant,
    t0: i64,
) -> Result<(), End> {
    let n = stepper.joints();
    let schema = protocol::schema(n);
    let t = &spec.timeouts;
    let state_wait = Duration::from_nanos(t.state_ns);
    let mut state = State::zeros(n);
    let mut cmd = Command {
        k: 0,
        t_ns: 0,
        tau: vec![0.0; n],
        status: 0,
    };
    let mut buf = Vec::with_capacity(protocol::command_len(n));
    let mut last_k: Option<u64> = None;
    let mut t_prev = t0;
    let mut last_publish: Option<Instant> = None;
    let mut timeouts_in_a_row = 0u32;
    loop {
        if last_k == Some(spec.steps - 1) {
            return Ok(());
        }
        let (sample, arrived) = match link.recv(Instant::now() + state_wait)? {
            Wait::Timeout => {
                c.state_timeouts += 1;
                timeouts_in_a_row += 1;
                if timeouts_in_a_row >= t.max_state_timeouts {
                    return Err(end(
                        Outcome::Lost,
                        format!(
                            "{timeouts_in_a_row} state waits of {} s in a row timed out",
                            state_wait.as_secs_f64()
                        ),
                    ));
                }
                continue;
            }
            Wait::Msg(Incoming::Alive(_)) => continue,
            Wait::Msg(Incoming::Data(s, at)) => (s, at),
        };
        let key = sample.key_expr().as_str();
        if !key.ends_with("/state") {
            if key.ends_with("/event") {
                link.event(&sample)?;
                if link.state == SimState::Stopped {
                    // A simulator whose world ended (PROTOCOL.md, "stop").
                    return Ok(());
                }
            } else {
                link.off_loop(&sample)?;
            }
            continue;
        }
        let bytes = sample.payload().to_bytes();
        match decode_state_into(&bytes, schema, &mut state) {
            Ok(()) => {}
            Err(DecodeError::Schema { .. }) => {
                link.discarded.schema += 1;
                continue;
            }
            Err(DecodeError::Malformed(_) | DecodeError::Kind { .. }) => {
                link.discarded.malformed += 1;
                continue;
            }
        }
        match last_k {
            Some(l) if state.k == l => {
                link.discarded.duplicate += 1;
                continue;
            }
            Some(l) if state.k < l => {
                link.discarded.stale += 1;
                continue;
            }
            _ => {}
        }
        if state.k >= spec.steps {
            // Beyond the configured run: not a state of this run.
            link.discarded.malformed += 1;
            continue;
        }
        let increasing = if last_k.is_some() {
            state.t_ns > t_prev
        } else {
            state.t_ns >= t_prev
        };
        if !increasing {
            link.discarded.stale += 1;
            continue;
        }
        let expected = last_k.map_or(0, |l| l + 1);
        c.gaps += state.k - expected;
        if let Some(p) = last_publish {
            c.cycle
                .push(duration_ns(arrived.saturating_duration_since(p)));
        }
        timeouts_in_a_row = 0;

        let answer = stepper.step(&state, t_prev, &mut cmd.tau);
        if answer.stepped {
            c.fmu_steps += 1;
        }
        match answer.status {
            FmuStatus::Ok => c.statuses.ok += 1,
            FmuStatus::Warning => c.statuses.warning += 1,
            FmuStatus::Discard => c.statuses.discard += 1,
            FmuStatus::Error | FmuStatus::Fatal => c.statuses.error += 1,
        }
        last_k = Some(state.k);
        t_prev = state.t_ns;
        if answer.publish {
            cmd.k = state.k;
            cmd.t_ns = state.t_ns;
            cmd.status = answer.status.code();
            encode_command(&cmd, schema, &mut buf);
            link.command
                .put(buf.clone())
                .wait()
                .map_err(|e| zerr("publish command", e))?;
            let now = Instant::now();
            last_publish = Some(now);
            c.steps += 1;
            c.service
                .push(duration_ns(now.saturating_duration_since(arrived)));
        }
        if c.steps == 1 {
            progress.t0_ns.store(state.t_ns, Ordering::Relaxed);
            progress.wall0_ns.store(
                duration_ns(arrived.saturating_duration_since(epoch)).max(1),
                Ordering::Relaxed,
            );
        }
        progress.steps.store(c.steps, Ordering::Relaxed);
        progress.t_ns.store(state.t_ns, Ordering::Relaxed);
        // After the command is out (safety first): a write error fails the run from here.
        let recorded = if stepper.records() {
            let started = Instant::now();
            let r = stepper.record(&state, answer.status);
            c.record.push(duration_ns(started.elapsed()));
            r
        } else {
            Ok(())
        };
        if answer.status.is_error() {
            return Err(end(
                Outcome::Failed,
                format!(
                    "the FMU returned {:?} at k = {} (t = {} s)",
                    answer.status,
                    state.k,
                    state.t_ns as f64 * 1e-9
                ),
            ));
        }
        recorded.map_err(|e| end(Outcome::Failed, e))?;
    }
}

fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}
