//! One FMU instance and its FMI-version-independent lifecycle (STYLE.md items 11, 13, 14): the
//! state, the logger, the FMU states it owns, and the calls into the [`ModelInstance`] (which
//! owns the experiment's time, [`crate::clock`]). The state-machine table itself sits at the top of each glue file (`fmi2.rs`).

use crate::model::{ModelError, ModelInstance, ModelSnapshot};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

/// Status of a call, with FMI's numeric values (FMI 2 and FMI 3 agree on 0–4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
#[repr(i32)]
pub enum Status {
    /// All well.
    Ok = 0,
    /// Something is odd, the results are usable.
    Warning = 1,
    /// The step was not taken; roll back or stop.
    Discard = 2,
    /// This instance cannot go on (except from a stored FMU state).
    Error = 3,
    /// No instance can go on.
    Fatal = 4,
}

/// The lifecycle states of FMI 2.0 and FMI 3.0 Co-Simulation, as bit flags so that a mask lists
/// the states in which a call is allowed. FMI 3's Step Mode is `StepComplete`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
pub enum State {
    /// Before instantiation, or after a fatal error.
    StartAndEnd = 1 << 0,
    /// After instantiation.
    Instantiated = 1 << 1,
    /// Between enter and exit initialization mode.
    InitializationMode = 1 << 2,
    /// Ready for the next step.
    StepComplete = 1 << 3,
    /// An asynchronous step runs (never: steps are synchronous).
    StepInProgress = 1 << 4,
    /// The last step was discarded.
    StepFailed = 1 << 5,
    /// An asynchronous step was cancelled (never).
    StepCanceled = 1 << 6,
    /// After terminate, or after an error.
    Terminated = 1 << 7,
    /// FMI 3: between fmi3EnterConfigurationMode and fmi3ExitConfigurationMode from Instantiated.
    ConfigurationMode = 1 << 8,
    /// FMI 3: the same from Step Mode.
    ReconfigurationMode = 1 << 9,
    /// FMI 3: Event Mode (only reachable with eventModeUsed, which this FMU declines).
    EventMode = 1 << 10,
}

/// A set of [`State`]s.
pub type StateMask = u32;

impl State {
    /// The state's bit.
    pub const fn bit(self) -> StateMask {
        self as u32
    }
}

/// A failed call: its status and a message saying what was expected and what was received.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// Discard, Error or Fatal.
    pub status: Status,
    /// The reason.
    pub message: String,
}

impl Problem {
    /// An error with `message`.
    pub fn error(message: impl Into<String>) -> Problem {
        Problem {
            status: Status::Error,
            message: message.into(),
        }
    }
}

impl From<ModelError> for Problem {
    fn from(e: ModelError) -> Problem {
        let status = match e {
            ModelError::Discard(_) => Status::Discard,
            _ => Status::Error,
        };
        Problem {
            status,
            message: e.to_string(),
        }
    }
}

/// The log category of a message with `status`: FMI's standardized `logStatus*` names (FMI 3.0
/// §2.4.5, declared in `modelDescription.xml`), `logEvents` for lifecycle messages.
pub fn category(status: Status) -> &'static str {
    match status {
        Status::Ok => "logEvents",
        Status::Warning => "logStatusWarning",
        Status::Discard => "logStatusDiscard",
        Status::Error | Status::Fatal => "logStatusError",
    }
}

/// Receives log messages: status, category, message.
pub type Logger = Box<dyn Fn(Status, &str, &str)>;

/// What an FMU state holds.
#[derive(Clone, Debug, PartialEq)]
pub struct InstanceSnapshot {
    state: State,
    model: ModelSnapshot,
}

/// Format tag of serialized FMU states.
const STATE_FORMAT: &str = "preimpact-fmu-state/2";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SerialState {
    format: String,
    guid: String,
    state: State,
    model: serde_json::Value,
}

impl InstanceSnapshot {
    /// The bytes of `fmi2SerializeFMUstate` (JSON, with a format tag and the GUID).
    pub fn to_bytes(&self) -> Result<Vec<u8>, Problem> {
        let s = SerialState {
            format: STATE_FORMAT.into(),
            guid: crate::variables::guid(),
            state: self.state,
            model: self.model.to_value()?,
        };
        serde_json::to_vec(&s).map_err(|e| Problem::error(format!("FMU state: {e}")))
    }

    /// Reads [`InstanceSnapshot::to_bytes`]' output; the format and GUID must match.
    pub fn from_bytes(bytes: &[u8]) -> Result<InstanceSnapshot, Problem> {
        let s: SerialState =
            serde_json::from_slice(bytes).map_err(|e| Problem::error(format!("FMU state: {e}")))?;
        if s.format != STATE_FORMAT {
            return Err(Problem::error(format!(
                "FMU state: expected format {STATE_FORMAT}, received {}",
                s.format
            )));
        }
        let guid = crate::variables::guid();
        if s.guid != guid {
            return Err(Problem::error(format!(
                "FMU state: expected GUID {guid}, received {}",
                s.guid
            )));
        }
        let model = ModelSnapshot::from_value(s.model)
            .map_err(|e| Problem::error(format!("FMU state: {e}")))?;
        Ok(InstanceSnapshot {
            state: s.state,
            model,
        })
    }
}

/// One instance.
pub struct Instance {
    /// The instance name given at instantiation.
    pub name: String,
    /// Lifecycle state.
    pub state: State,
    /// Whether `Ok`-level messages are logged (errors always are, unless `silent_when_off`).
    pub logging_on: bool,
    /// With logging off, log nothing at all (FMI 3: the logger is then not called); FMI 2
    /// still reports Warning and worse.
    pub silent_when_off: bool,
    /// The controller adapter; it owns the experiment's time.
    pub model: ModelInstance,
    logger: Logger,
    /// Addresses of the FMU states this instance handed out and has not freed.
    pub fmu_states: HashSet<usize>,
    /// The C strings the last String getter handed out (valid until the next call).
    pub strings: Vec<std::ffi::CString>,
}

impl Instance {
    /// A new instance in state `Instantiated`; `resources` is the FMU's resources directory.
    pub fn new(
        name: &str,
        logging_on: bool,
        logger: Logger,
        resources: Option<std::path::PathBuf>,
    ) -> Instance {
        Instance {
            name: name.to_owned(),
            state: State::Instantiated,
            logging_on,
            silent_when_off: false,
            model: ModelInstance::new(resources),
            logger,
            fmu_states: HashSet::new(),
            strings: Vec::new(),
        }
    }

    /// Logs under the category of `status` ([`category`]); with logging off `Ok` messages
    /// are dropped, and every message when `silent_when_off`.
    pub fn log(&self, status: Status, message: &str) {
        if !self.logging_on && (status == Status::Ok || self.silent_when_off) {
            return;
        }
        (self.logger)(status, category(status), message);
    }

    /// The one escalation rule: Error → `Terminated`, Fatal → `StartAndEnd`; returns `status`.
    pub fn escalate(&mut self, status: Status) -> Status {
        match status {
            Status::Error if self.state != State::StartAndEnd => self.state = State::Terminated,
            Status::Fatal => self.state = State::StartAndEnd,
            _ => {}
        }
        status
    }

    /// The current communication point.
    pub fn time(&self) -> f64 {
        self.model.time()
    }

    /// `fmi2SetupExperiment`: start time and optional stop time (tolerance is unused: the
    /// controller is discrete).
    pub fn setup_experiment(&mut self, start: f64, stop: Option<f64>) -> Result<(), Problem> {
        Ok(self.model.setup_experiment(start, stop)?)
    }

    /// Enter initialization mode.
    pub fn enter_initialization(&mut self) -> Result<(), Problem> {
        self.model.set_initializing(true);
        self.state = State::InitializationMode;
        Ok(())
    }

    /// Exit initialization mode: the controller is built from the parameters.
    pub fn exit_initialization(&mut self) -> Result<(), Problem> {
        self.model.exit_initialization()?;
        self.state = State::StepComplete;
        Ok(())
    }

    /// One communication step. `t` must be the current communication point and `h > 0`; the
    /// step may not pass the stop time. A discarded step keeps the time (the glue decides the
    /// state: FMI 2's StepFailed, FMI 3's Step Mode). A refused step (Error) also moves τ to
    /// the hold torque, so that an importer that keeps applying τ applies no stale command.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), Problem> {
        let result = self.model.do_step(t, h).map_err(Problem::from);
        if matches!(&result, Err(p) if p.status != Status::Discard) {
            self.model.hold();
        }
        result
    }

    /// Terminate.
    pub fn terminate(&mut self) -> Result<(), Problem> {
        self.state = State::Terminated;
        Ok(())
    }

    /// Reset to the state after instantiation (FMU states stay valid).
    pub fn reset(&mut self) -> Result<(), Problem> {
        self.model.set_start_values();
        self.state = State::Instantiated;
        Ok(())
    }

    /// A snapshot for `fmi2GetFMUstate`.
    pub fn snapshot(&self) -> InstanceSnapshot {
        InstanceSnapshot {
            state: self.state,
            model: self.model.snapshot(),
        }
    }

    /// `fmi2SetFMUstate`: everything, including the lifecycle state and the time.
    pub fn restore(&mut self, s: &InstanceSnapshot) -> Result<(), Problem> {
        self.model.restore(&s.model)?;
        self.model
            .set_initializing(s.state == State::InitializationMode);
        self.state = s.state;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::variables::Vr;
    use std::cell::RefCell;
    use std::rc::Rc;

    fn instance() -> (Instance, Rc<RefCell<Vec<String>>>) {
        let log = Rc::new(RefCell::new(Vec::new()));
        let sink = log.clone();
        let i = Instance::new(
            "test",
            false,
            Box::new(move |s, c, m| sink.borrow_mut().push(format!("{s:?} {c} {m}"))),
            Some(crate::tests::resources()),
        );
        (i, log)
    }

    #[test]
    fn time_checks_state_expected_and_received() {
        let (mut i, _) = instance();
        i.setup_experiment(0.0, Some(0.002)).unwrap();
        i.enter_initialization().unwrap();
        i.exit_initialization().unwrap();
        let e = i.do_step(0.5, 0.001).unwrap_err();
        assert!(
            e.message.contains("expected 0, received 0.5"),
            "{}",
            e.message
        );
        assert!(i.do_step(0.0, 0.0).is_err());
        assert!(i.do_step(0.0, f64::NAN).is_err());
        i.do_step(0.0, 0.001).unwrap();
        i.do_step(0.001, 0.0005).unwrap();
        i.do_step(0.0015, 0.0005).unwrap();
        // One owner of time: the communication point and the `time` variable are one value.
        let time = i.model.get_real(Vr::Time as u32).unwrap();
        assert_eq!(i.time().to_bits(), time.to_bits());
        let e = i.do_step(0.002, 0.001).unwrap_err();
        assert!(e.message.contains("stopTime"), "{}", e.message);
        assert!(i.setup_experiment(1.0, Some(0.5)).is_err());
    }

    /// Every reproducible output, as bits.
    fn output_bits(i: &mut Instance) -> Vec<u64> {
        let m = std::cell::RefCell::new(&mut i.model);
        crate::abi::tests::output_bits(
            |vr| m.borrow_mut().get_real(vr).unwrap(),
            |vr| m.borrow_mut().get_integer(vr).unwrap(),
        )
    }

    /// Issue 9, item 7: a discarded step used to move τ to the hold torque (and the rate
    /// limiter's anchor with it), so repeating the step after fixing the input gave other
    /// outputs than the step would have given. FMI 3 asks that a discarded call leave the
    /// instance as it was: bit for bit, and the retried step equals an undisturbed one.
    #[test]
    fn a_discarded_step_changes_nothing_and_its_retry_is_bit_identical() {
        let run = || {
            let (mut i, _) = instance();
            i.setup_experiment(0.0, None).unwrap();
            i.enter_initialization().unwrap();
            i.exit_initialization().unwrap();
            // q away from q*: τ differs from gravity compensation, so a hold would show.
            let q1 = i.model.get_real(Vr::Q1 as u32).unwrap();
            i.model.set_real(Vr::Q1 as u32, q1 + 0.2).unwrap();
            for k in 0..20 {
                i.do_step(k as f64 * 0.001, 0.001).unwrap();
            }
            i
        };
        let (mut a, mut b) = (run(), run());
        let before = output_bits(&mut a);
        let snapshot = a.snapshot();
        a.model.set_real(Vr::Dq4 as u32, f64::NAN).unwrap();
        let e = a.do_step(0.02, 0.001).unwrap_err();
        assert_eq!(e.status, Status::Discard);
        assert_eq!(output_bits(&mut a), before, "the outputs after the discard");
        a.model.set_real(Vr::Dq4 as u32, 0.0).unwrap();
        assert_eq!(a.snapshot(), snapshot, "everything else");
        a.do_step(0.02, 0.001).unwrap();
        b.do_step(0.02, 0.001).unwrap();
        assert_eq!(output_bits(&mut a), output_bits(&mut b), "the retried step");
    }

    #[test]
    fn a_refused_step_moves_tau_to_the_hold_torque() {
        let (mut i, _) = instance();
        i.setup_experiment(0.0, None).unwrap();
        i.enter_initialization().unwrap();
        i.exit_initialization().unwrap();
        let tau1 = Vr::Tau1 as u32;
        let g1 = i.model.get_real(tau1).unwrap();
        // After a first step (q* starts at q), push the measured q away from q*: the impedance
        // torque ramps away from g.
        i.do_step(0.0, 0.001).unwrap();
        let q1 = i.model.get_real(Vr::Q1 as u32).unwrap();
        i.model.set_real(Vr::Q1 as u32, q1 + 0.2).unwrap();
        for k in 1..21 {
            i.do_step(k as f64 * 0.001, 0.001).unwrap();
        }
        let before = i.model.get_real(tau1).unwrap();
        assert!((before - g1).abs() > 10.0, "tau[1] {before} vs g {g1}");
        let e = i.do_step(0.5, 0.001).unwrap_err();
        assert_eq!(e.status, Status::Error);
        let after = i.model.get_real(tau1).unwrap();
        assert!(
            (after - g1).abs() < (before - g1).abs(),
            "{before} -> {after}, g {g1}"
        );
        assert!(
            (after - before).abs() <= 1.0 + 1e-9,
            "rate limited: {before} -> {after}"
        );
    }

    #[test]
    fn each_status_logs_under_its_declared_category() {
        assert_eq!(category(Status::Ok), "logEvents");
        assert_eq!(category(Status::Warning), "logStatusWarning");
        assert_eq!(category(Status::Discard), "logStatusDiscard");
        assert_eq!(category(Status::Error), "logStatusError");
        let declared = crate::description::model_description_fmi3("2026-01-01T00:00:00Z");
        for s in [Status::Warning, Status::Discard, Status::Error] {
            assert!(
                declared.contains(&format!("<Category name=\"{}\"", category(s))),
                "{s:?}"
            );
            assert!(crate::abi::CATEGORIES.contains(&category(s)));
        }
    }

    #[test]
    fn escalation_and_logging() {
        let (mut i, log) = instance();
        i.log(Status::Ok, "quiet");
        assert!(log.borrow().is_empty());
        i.log(Status::Error, "loud");
        assert_eq!(log.borrow()[0], "Error logStatusError loud");
        assert_eq!(i.escalate(Status::Discard), Status::Discard);
        assert_eq!(i.state, State::Instantiated);
        i.escalate(Status::Error);
        assert_eq!(i.state, State::Terminated);
        i.escalate(Status::Fatal);
        assert_eq!(i.state, State::StartAndEnd);
        i.escalate(Status::Error);
        assert_eq!(
            i.state,
            State::StartAndEnd,
            "Error never revives a fatal instance"
        );
    }

    #[test]
    fn serialized_state_round_trips_and_checks_its_header() {
        let (mut i, _) = instance();
        i.enter_initialization().unwrap();
        i.exit_initialization().unwrap();
        i.do_step(0.0, 0.001).unwrap();
        let s = i.snapshot();
        let bytes = s.to_bytes().unwrap();
        assert_eq!(InstanceSnapshot::from_bytes(&bytes).unwrap(), s);
        let text = String::from_utf8(bytes).unwrap();
        let wrong = text.replace(STATE_FORMAT, "other/1");
        assert!(InstanceSnapshot::from_bytes(wrong.as_bytes()).is_err());
        let wrong = text.replace(&crate::variables::guid(), "{0}");
        let e = InstanceSnapshot::from_bytes(wrong.as_bytes()).unwrap_err();
        assert!(e.message.contains("expected GUID"), "{}", e.message);
        i.do_step(0.001, 0.001).unwrap();
        i.restore(&s).unwrap();
        assert_eq!(i.time(), 0.001);
        assert_eq!(i.model.get_real(Vr::Time as u32), Ok(0.001));
    }
}
