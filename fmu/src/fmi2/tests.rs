//! The FMI 2.0 entry points called directly, in legal and illegal orders (STYLE.md item 15).

use super::*;
use crate::clock::is_close;
use crate::variables::{guid, Vr, COUNT};
use std::ffi::{CStr, CString};
use std::ptr::{null, null_mut};
use std::sync::Mutex;

/// Messages the test logger received: "status format message".
struct Log(Mutex<Vec<String>>);

/// The logger as C sees it, without the `...`: on x86-64 System V a variadic call passes its
/// first variadic pointer argument exactly like a sixth fixed one, so this receives the "%s"
/// format and its argument. (Rust cannot define a variadic function.)
unsafe extern "C" fn record(
    env: *mut c_void,
    _name: fmi2String,
    status: fmi2Status,
    _category: fmi2String,
    format: fmi2String,
    arg: fmi2String,
) {
    let log = &*(env as *const Log);
    let format = CStr::from_ptr(format).to_string_lossy();
    let message = CStr::from_ptr(arg).to_string_lossy();
    log.0
        .lock()
        .unwrap()
        .push(format!("{status} {format} {message}"));
}

/// A test case: an entry point called on a component.
type Call = Box<dyn Fn(fmi2Component) -> fmi2Status>;

const LOGS: bool = cfg!(all(target_arch = "x86_64", unix));

type Fixed =
    unsafe extern "C" fn(*mut c_void, fmi2String, fmi2Status, fmi2String, fmi2String, fmi2String);

fn log() -> &'static Log {
    Box::leak(Box::new(Log(Mutex::new(Vec::new()))))
}

fn callbacks(log: &'static Log) -> fmi2CallbackFunctions {
    let logger: fmi2CallbackLogger = if LOGS {
        // SAFETY: see `record`; both are non-null function pointers of the C ABI.
        unsafe { std::mem::transmute::<Fixed, fmi2CallbackLogger>(record as Fixed) }
    } else {
        None
    };
    fmi2CallbackFunctions {
        logger,
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: log as *const Log as *mut c_void,
    }
}

/// Asserts that some message contains `needle` (where the test logger works).
fn logged(log: &Log, needle: &str) {
    if LOGS {
        let messages = log.0.lock().unwrap();
        assert!(
            messages
                .iter()
                .any(|m| m.contains(needle) && m.contains(" %s ")),
            "no message with {needle:?} in {messages:#?}"
        );
    }
}

fn guid_c() -> CString {
    CString::new(guid()).unwrap()
}

/// The repository's models/ as a file: URI (what the FMU ships in resources/).
fn resource_uri() -> CString {
    let dir = crate::tests::resources().canonicalize().unwrap();
    CString::new(format!(
        "file://{}/",
        dir.display().to_string().replace(' ', "%20")
    ))
    .unwrap()
}

fn instantiate(log: &'static Log) -> fmi2Component {
    let cb = callbacks(log);
    let g = guid_c();
    let uri = resource_uri();
    let c = unsafe {
        fmi2Instantiate(
            c"test".as_ptr(),
            fmi2CoSimulation,
            g.as_ptr(),
            uri.as_ptr(),
            &cb,
            0,
            0,
        )
    };
    assert!(!c.is_null());
    c
}

fn initialized(log: &'static Log, stop: Option<f64>) -> fmi2Component {
    let c = instantiate(log);
    unsafe {
        assert_eq!(
            fmi2SetupExperiment(c, 0, 0.0, 0.0, stop.is_some() as i32, stop.unwrap_or(0.0)),
            fmi2OK
        );
        assert_eq!(fmi2EnterInitializationMode(c), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(c), fmi2OK);
    }
    c
}

fn state(c: fmi2Component) -> State {
    unsafe { instance(c) }.expect("live").state
}

fn set_real(c: fmi2Component, vr: Vr, v: f64) -> fmi2Status {
    unsafe { fmi2SetReal(c, &(vr as u32), 1, &v) }
}

fn get_real(c: fmi2Component, vr: Vr) -> f64 {
    let mut v = f64::NAN;
    assert_eq!(unsafe { fmi2GetReal(c, &(vr as u32), 1, &mut v) }, fmi2OK);
    v
}

/// Every output, as bits.
fn outputs(c: fmi2Component) -> Vec<u64> {
    crate::abi::tests::output_bits(
        |vr| {
            let mut x = 0.0;
            assert_eq!(unsafe { fmi2GetReal(c, &vr, 1, &mut x) }, fmi2OK);
            x
        },
        |vr| {
            let mut x = 0;
            assert_eq!(unsafe { fmi2GetInteger(c, &vr, 1, &mut x) }, fmi2OK);
            x
        },
    )
}

/// Steps `n` times from the current time; the outputs after each step.
fn run(c: fmi2Component, n: usize) -> Vec<Vec<u64>> {
    let mut t = 0.0;
    assert_eq!(
        unsafe { fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &mut t) },
        fmi2OK
    );
    (0..n)
        .map(|k| {
            let status = unsafe { fmi2DoStep(c, t + k as f64 * 0.001, 0.001, 0) };
            assert_eq!(status, fmi2OK, "step {k}");
            outputs(c)
        })
        .collect()
}

#[test]
fn platform_and_version() {
    unsafe {
        assert_eq!(CStr::from_ptr(fmi2GetTypesPlatform()), c"default");
        assert_eq!(CStr::from_ptr(fmi2GetVersion()), c"2.0");
    }
}

#[test]
fn legal_lifecycle_produces_finite_torques() {
    let log = log();
    let c = instantiate(log);
    unsafe {
        assert_eq!(fmi2SetDebugLogging(c, 1, 1, &c"logEvents".as_ptr()), fmi2OK);
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 1, 1.0), fmi2OK);
        assert_eq!(set_real(c, Vr::Alpha, 0.8), fmi2OK, "parameter before init");
        assert_eq!(fmi2EnterInitializationMode(c), fmi2OK);
        assert_eq!(set_real(c, Vr::Q1, 0.1), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(c), fmi2OK);
        assert_eq!(state(c), State::StepComplete);
        assert_eq!(get_real(c, Vr::QStar1), 0.1, "q* starts at q");
        let request = Vr::ImpactRequest as u32;
        assert_eq!(fmi2SetInteger(c, &request, 1, &1), fmi2OK);
        let pre = Vr::Preconfigure as u32;
        assert_eq!(fmi2SetBoolean(c, &pre, 1, &1), fmi2OK);
        let mut b = 0;
        assert_eq!(fmi2GetBoolean(c, &pre, 1, &mut b), fmi2OK);
        assert_eq!(b, 1);
        run(c, 10);
        let tau: Vec<f64> = (0..7)
            .map(|i| {
                let mut x = 0.0;
                fmi2GetReal(c, &(Vr::Tau1 as u32 + i), 1, &mut x);
                x
            })
            .collect();
        assert!(tau.iter().all(|t| t.is_finite()) && tau.iter().any(|t| *t != 0.0));
        let mut t = 0.0;
        assert_eq!(fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &mut t), fmi2OK);
        assert!(is_close(t, 0.01), "{t}");
        let mut terminated = 1;
        assert_eq!(
            fmi2GetBooleanStatus(c, fmi2Terminated, &mut terminated),
            fmi2OK
        );
        assert_eq!(terminated, 0);
        assert_eq!(fmi2Terminate(c), fmi2OK);
        assert_eq!(state(c), State::Terminated);
        assert!(
            get_real(c, Vr::Tau1).is_finite(),
            "outputs readable after terminate"
        );
        assert_eq!(fmi2Reset(c), fmi2OK);
        assert_eq!(state(c), State::Instantiated);
        assert_eq!(
            get_real_unchecked(c, Vr::Alpha),
            None,
            "GetReal illegal in Instantiated"
        );
        fmi2FreeInstance(c);
    }
}

fn get_real_unchecked(c: fmi2Component, vr: Vr) -> Option<f64> {
    let mut v = 0.0;
    (unsafe { fmi2GetReal(c, &(vr as u32), 1, &mut v) } == fmi2OK).then_some(v)
}

#[test]
fn reset_restores_start_values_and_allows_a_new_run() {
    let log = log();
    let c = initialized(log, None);
    run(c, 3);
    unsafe {
        assert_eq!(fmi2Reset(c), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(c), fmi2OK);
        assert_eq!(get_real(c, Vr::Tau1), 0.0);
        assert_eq!(fmi2ExitInitializationMode(c), fmi2OK);
        assert_eq!(fmi2DoStep(c, 0.0, 0.001, 0), fmi2OK, "time restarts at 0");
        fmi2FreeInstance(c);
    }
}

#[test]
fn instantiate_rejects_bad_arguments_with_the_reason() {
    let log = log();
    let cb = callbacks(log);
    let g = guid_c();
    unsafe {
        let name = c"x".as_ptr();
        assert!(
            fmi2Instantiate(name, fmi2CoSimulation, g.as_ptr(), null(), null(), 0, 0).is_null()
        );
        assert!(fmi2Instantiate(null(), fmi2CoSimulation, g.as_ptr(), null(), &cb, 0, 0).is_null());
        logged(log, "instanceName must be a non-empty");
        assert!(fmi2Instantiate(
            c"".as_ptr(),
            fmi2CoSimulation,
            g.as_ptr(),
            null(),
            &cb,
            0,
            0
        )
        .is_null());
        assert!(fmi2Instantiate(name, fmi2ModelExchange, g.as_ptr(), null(), &cb, 0, 0).is_null());
        logged(log, "expected fmi2CoSimulation (1), received 0");
        let wrong = c"{00000000-0000-0000-0000-000000000000}";
        assert!(
            fmi2Instantiate(name, fmi2CoSimulation, wrong.as_ptr(), null(), &cb, 0, 0).is_null()
        );
        logged(log, &format!("fmuGUID: expected {}, received", guid()));
        assert!(fmi2Instantiate(name, fmi2CoSimulation, null(), null(), &cb, 0, 0).is_null());
        // Without a logger, instantiation still works.
        let quiet = fmi2CallbackFunctions { logger: None, ..cb };
        let c = fmi2Instantiate(name, fmi2CoSimulation, g.as_ptr(), null(), &quiet, 0, 0);
        assert!(!c.is_null());
        assert_eq!(
            fmi2DoStep(c, 0.0, 0.001, 0),
            fmi2Error,
            "no logger, still an error"
        );
        fmi2FreeInstance(c);
    }
}

#[test]
fn illegal_call_sequences_are_errors_that_terminate() {
    let log = log();
    let c = instantiate(log);
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 0.001, 0), fmi2Error);
        logged(
            log,
            "fmi2DoStep: Illegal call sequence (in state Instantiated)",
        );
        assert_eq!(state(c), State::Terminated, "Error escalates to Terminated");
        assert_eq!(fmi2EnterInitializationMode(c), fmi2Error);
        assert_eq!(fmi2Reset(c), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(c), fmi2Error);
        assert_eq!(fmi2Reset(c), fmi2OK);
        assert_eq!(fmi2Terminate(c), fmi2Error);
        assert_eq!(fmi2Reset(c), fmi2OK);
        assert_eq!(fmi2CancelStep(c), fmi2Error);
        logged(log, "fmi2CancelStep: Illegal call sequence");
        fmi2FreeInstance(c);
    }
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), fmi2Error);
        logged(
            log,
            "fmi2SetupExperiment: Illegal call sequence (in state StepComplete)",
        );
        fmi2FreeInstance(c);
    }
    let c = initialized(log, None);
    assert_eq!(set_real(c, Vr::Alpha, 0.5), fmi2Error);
    logged(
        log,
        "fmi2SetReal: variable alpha cannot be set: a fixed parameter",
    );
    assert_eq!(state(c), State::Terminated);
    unsafe { fmi2FreeInstance(c) };
}

#[test]
fn null_pointers_are_errors_never_crashes() {
    let n = null_mut();
    let vr = 1u32;
    let mut x = 0.0;
    unsafe {
        assert_eq!(fmi2GetReal(n, &vr, 1, &mut x), fmi2Error);
        assert_eq!(fmi2SetReal(n, &vr, 1, &x), fmi2Error);
        assert_eq!(fmi2DoStep(n, 0.0, 0.001, 0), fmi2Error);
        assert_eq!(fmi2EnterInitializationMode(n), fmi2Error);
        assert_eq!(fmi2SetupExperiment(n, 0, 0.0, 0.0, 0, 0.0), fmi2Error);
        assert_eq!(fmi2GetFMUstate(n, null_mut()), fmi2Error);
        assert_eq!(fmi2SetTime(n, 0.0), fmi2Error);
        fmi2FreeInstance(n);
    }
    let log = log();
    let c = initialized(log, None);
    unsafe {
        assert_eq!(
            fmi2GetReal(c, null(), 0, null_mut()),
            fmi2OK,
            "nvr = 0 reads nothing"
        );
        assert_eq!(fmi2GetReal(c, &vr, 1, null_mut()), fmi2Error);
        logged(log, "fmi2GetReal: value is NULL (for 1 values)");
        fmi2FreeInstance(c);
    }
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi2SetReal(c, null(), 1, &x), fmi2Error);
        logged(log, "fmi2SetReal: vr is NULL");
        fmi2FreeInstance(c);
    }
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi2GetFMUstate(c, null_mut()), fmi2Error);
        logged(log, "fmi2GetFMUstate: FMUstate is NULL");
        fmi2FreeInstance(c);
    }
}

#[test]
fn bad_value_references_and_types_are_errors() {
    let log = log();
    let cases: [(&str, Call); 5] = [
        (
            "unknown value reference",
            Box::new(|c| unsafe {
                let mut x = 0.0;
                fmi2GetReal(c, &COUNT, 1, &mut x)
            }),
        ),
        (
            "variable q[1] is Real, not Integer",
            Box::new(|c| unsafe {
                let mut x = 0;
                fmi2GetInteger(c, &(Vr::Q1 as u32), 1, &mut x)
            }),
        ),
        (
            "variable time is Real, not String",
            Box::new(|c| unsafe {
                let mut s = null();
                fmi2GetString(c, &0, 1, &mut s)
            }),
        ),
        (
            "variable tau[1] cannot be set: an output",
            Box::new(|c| set_real(c, Vr::Tau1, 1.0)),
        ),
        (
            "variable time cannot be set",
            Box::new(|c| set_real(c, Vr::Time, 1.0)),
        ),
    ];
    for (needle, call) in cases {
        let c = initialized(log, None);
        assert_eq!(call(c), fmi2Error, "{needle}");
        logged(log, needle);
        unsafe { fmi2FreeInstance(c) };
    }
    let c = initialized(log, None);
    unsafe {
        let mut s = null();
        assert_eq!(fmi2GetString(c, null(), 0, &mut s), fmi2OK);
        assert_eq!(
            fmi2SetDebugLogging(c, 1, 1, &c"logNope".as_ptr()),
            fmi2Error
        );
        logged(
            log,
            "expected logStatusWarning, logStatusDiscard, logStatusError or logEvents, received \"logNope\"",
        );
        fmi2FreeInstance(c);
    }
}

#[test]
fn step_size_and_communication_point_are_checked() {
    let log = log();
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, -0.001, 0), fmi2Error);
        logged(
            log,
            "communicationStepSize must be finite and > 0, received -0.001",
        );
        fmi2FreeInstance(c);
    }
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 0.001, 0), fmi2OK);
        assert_eq!(fmi2DoStep(c, 0.5, 0.001, 0), fmi2Error);
        logged(
            log,
            "currentCommunicationPoint: expected 0.001, received 0.5",
        );
        fmi2FreeInstance(c);
    }
    // Any step size works: the control ticks in [t, t + h) run (0.0 and 0.001 here, then
    // none in [0.0015, 0.0019), then 0.002).
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 0.0015, 0), fmi2OK);
        assert_eq!(instance(c).unwrap().model.snapshot_ticks(), 2);
        assert_eq!(fmi2DoStep(c, 0.0015, 0.0004, 0), fmi2OK);
        assert_eq!(instance(c).unwrap().model.snapshot_ticks(), 2);
        assert_eq!(fmi2DoStep(c, 0.0019, 0.0002, 0), fmi2OK);
        assert_eq!(instance(c).unwrap().model.snapshot_ticks(), 3);
        fmi2FreeInstance(c);
    }
    let c = initialized(log, Some(0.002));
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 0.001, 0), fmi2OK);
        assert_eq!(fmi2DoStep(c, 0.001, 0.001, 0), fmi2OK);
        assert_eq!(fmi2DoStep(c, 0.002, 0.001, 0), fmi2Error);
        logged(log, "passes stopTime = 0.002");
        fmi2FreeInstance(c);
    }
    // A communication point off by round-off only is accepted.
    let c = initialized(log, None);
    unsafe {
        let mut t = 0.0;
        for _ in 0..10 {
            assert_eq!(fmi2DoStep(c, t, 0.001, 0), fmi2OK);
            t += 0.001;
        }
        fmi2FreeInstance(c);
    }
}

#[test]
fn double_free_and_stale_pointers_are_harmless() {
    let log = log();
    let c = initialized(log, None);
    unsafe {
        let mut s: fmi2FMUstate = null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut s), fmi2OK);
        let stale = s;
        assert_eq!(fmi2FreeFMUstate(c, &mut s), fmi2OK);
        assert!(s.is_null());
        assert_eq!(
            fmi2FreeFMUstate(c, &mut s),
            fmi2OK,
            "*FMUstate NULL is ignored"
        );
        let mut again = stale;
        assert_eq!(fmi2FreeFMUstate(c, &mut again), fmi2Error);
        logged(log, "not a live state of this instance");
        // Terminated now: FMU state calls stay legal, a bogus state is still an error.
        let mut bogus = 0xdead_usize as fmi2FMUstate;
        assert_eq!(fmi2SetFMUstate(c, bogus), fmi2Error);
        assert_eq!(fmi2FreeFMUstate(c, &mut bogus), fmi2Error);
        // States still held are freed with the instance.
        let mut held: fmi2FMUstate = null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut held), fmi2OK);
        fmi2FreeInstance(c);
        fmi2FreeInstance(c);
        let mut x = 0.0;
        assert_eq!(fmi2GetReal(c, &1, 1, &mut x), fmi2Error, "freed component");
        assert_eq!(fmi2DoStep(c, 0.0, 0.001, 0), fmi2Error);
    }
}

#[test]
fn fmu_states_reproduce_outputs_bit_for_bit_also_serialized() {
    let log = log();
    let c = initialized(log, None);
    unsafe {
        let (request, pre) = (Vr::ImpactRequest as u32, Vr::Preconfigure as u32);
        assert_eq!(fmi2SetInteger(c, &request, 1, &1), fmi2OK);
        assert_eq!(fmi2SetBoolean(c, &pre, 1, &1), fmi2OK);
        run(c, 30);
        let mut s: fmi2FMUstate = null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut s), fmi2OK);
        let reference = run(c, 30);
        assert_eq!(fmi2SetFMUstate(c, s), fmi2OK);
        assert_eq!(run(c, 30), reference, "in-memory state");
        // Reusing the state object overwrites it.
        assert_eq!(fmi2SetFMUstate(c, s), fmi2OK);
        run(c, 5);
        let mut same = s;
        assert_eq!(fmi2GetFMUstate(c, &mut same), fmi2OK);
        assert_eq!(same, s);
        assert_eq!(fmi2SetFMUstate(c, s), fmi2OK);
        assert_eq!(run(c, 25), reference[5..], "overwritten state");

        // Serialized (s holds step 35 now), into another instance that was only instantiated.
        let mut s0: fmi2FMUstate = null_mut();
        assert_eq!(fmi2SetFMUstate(c, s), fmi2OK);
        assert_eq!(fmi2GetFMUstate(c, &mut s0), fmi2OK);
        let mut size = 0;
        assert_eq!(fmi2SerializedFMUstateSize(c, s0, &mut size), fmi2OK);
        assert!(size > 0);
        let mut bytes = vec![0 as fmi2Byte; size + 16];
        assert_eq!(
            fmi2SerializeFMUstate(c, s0, bytes.as_mut_ptr(), bytes.len()),
            fmi2OK
        );
        let other = instantiate(log);
        let mut restored: fmi2FMUstate = null_mut();
        assert_eq!(
            fmi2DeSerializeFMUstate(other, bytes.as_ptr(), bytes.len(), &mut restored),
            fmi2OK
        );
        assert_eq!(fmi2SetFMUstate(other, restored), fmi2OK);
        assert_eq!(state(other), State::StepComplete);
        assert_eq!(run(other, 25), reference[5..], "serialized state");

        let mut small = vec![0 as fmi2Byte; size - 1];
        assert_eq!(
            fmi2SerializeFMUstate(c, s0, small.as_mut_ptr(), small.len()),
            fmi2Error
        );
        logged(
            log,
            &format!("expected at least {size} bytes, received {}", size - 1),
        );
        let garbage = [b'{' as fmi2Byte; 8];
        let mut g: fmi2FMUstate = null_mut();
        assert_eq!(
            fmi2DeSerializeFMUstate(other, garbage.as_ptr(), 8, &mut g),
            fmi2Error
        );
        assert!(g.is_null());
        fmi2FreeInstance(c);
        fmi2FreeInstance(other);
    }
}

#[test]
fn discarded_step_holds_torque_and_rolls_back() {
    let log = log();
    let c = initialized(log, None);
    unsafe {
        run(c, 2);
        let mut s: fmi2FMUstate = null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut s), fmi2OK);
        assert_eq!(set_real(c, Vr::Dq4, f64::INFINITY), fmi2OK);
        assert_eq!(fmi2DoStep(c, 0.002, 0.001, 0), fmi2Discard);
        logged(
            log,
            "input dq[4] is not finite (inf); step discarded, tau holds",
        );
        assert_eq!(state(c), State::StepFailed);
        assert!(get_real(c, Vr::Tau4).is_finite());
        let mut t = 0.0;
        assert_eq!(fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &mut t), fmi2OK);
        assert!(is_close(t, 0.002));
        assert_eq!(fmi2SetFMUstate(c, s), fmi2OK);
        assert_eq!(state(c), State::StepComplete);
        assert_eq!(get_real(c, Vr::Dq4), 0.0, "inputs restored too");
        assert_eq!(fmi2DoStep(c, 0.002, 0.001, 0), fmi2OK);
        fmi2FreeInstance(c);
    }
}

#[test]
fn status_queries_do_not_escalate() {
    let log = log();
    let c = initialized(log, None);
    unsafe {
        let mut s = 0;
        assert_eq!(fmi2GetStatus(c, fmi2DoStepStatus, &mut s), fmi2Discard);
        let mut i = 0;
        assert_eq!(
            fmi2GetIntegerStatus(c, fmi2PendingStatus, &mut i),
            fmi2Discard
        );
        let mut st = null();
        assert_eq!(
            fmi2GetStringStatus(c, fmi2PendingStatus, &mut st),
            fmi2Discard
        );
        assert_eq!(state(c), State::StepComplete);
        assert_eq!(fmi2DoStep(c, 0.0, 0.001, 0), fmi2OK);
        assert_eq!(
            fmi2GetRealStatus(c, fmi2LastSuccessfulTime, null_mut()),
            fmi2Error
        );
        fmi2FreeInstance(c);
    }
}

#[test]
fn unsupported_functions_are_errors_that_say_why() {
    let log = log();
    let calls: [(&str, Call); 7] = [
        (
            "fmi2GetRealOutputDerivatives: not supported",
            Box::new(|c| unsafe { fmi2GetRealOutputDerivatives(c, null(), 0, null(), null_mut()) }),
        ),
        (
            "fmi2SetRealInputDerivatives: not supported",
            Box::new(|c| unsafe { fmi2SetRealInputDerivatives(c, null(), 0, null(), null()) }),
        ),
        (
            "fmi2GetDirectionalDerivative: not supported",
            Box::new(|c| unsafe {
                fmi2GetDirectionalDerivative(c, null(), 0, null(), 0, null(), null_mut())
            }),
        ),
        (
            "fmi2SetTime: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi2SetTime(c, 0.0) }),
        ),
        (
            "fmi2EnterEventMode: not supported",
            Box::new(|c| unsafe { fmi2EnterEventMode(c) }),
        ),
        (
            "fmi2GetDerivatives: not supported",
            Box::new(|c| unsafe { fmi2GetDerivatives(c, null_mut(), 0) }),
        ),
        (
            "fmi2NewDiscreteStates: not supported",
            Box::new(|c| unsafe { fmi2NewDiscreteStates(c, null_mut()) }),
        ),
    ];
    for (needle, call) in calls {
        let c = initialized(log, None);
        assert_eq!(call(c), fmi2Error, "{needle}");
        logged(log, needle);
        unsafe { fmi2FreeInstance(c) };
    }
    // Every function of fmi2Functions.h exists with the C ABI.
    let all: &[*const ()] = &[
        fmi2EnterContinuousTimeMode as *const (),
        fmi2CompletedIntegratorStep as *const (),
        fmi2SetContinuousStates as *const (),
        fmi2GetEventIndicators as *const (),
        fmi2GetContinuousStates as *const (),
        fmi2GetNominalsOfContinuousStates as *const (),
        fmi2CancelStep as *const (),
    ];
    assert!(all.iter().all(|p| !p.is_null()));
}

#[test]
fn the_mask_table_follows_the_standard_where_it_matters() {
    assert_eq!(allowed(Api::Instantiate), START);
    assert_eq!(allowed(Api::DoStep), STEP_COMPLETE);
    assert_eq!(allowed(Api::ExitInitializationMode), INIT);
    assert_eq!(
        allowed(Api::GetReal) & INSTANTIATED,
        0,
        "no reads before initialization"
    );
    assert_ne!(
        allowed(Api::SetFMUstate) & STEP_FAILED,
        0,
        "roll back after a discard"
    );
    assert_ne!(allowed(Api::FreeInstance) & TERMINATED, 0);
    assert_eq!(allowed(Api::FreeInstance) & STEP_IN_PROGRESS, 0);
    assert_eq!(allowed(Api::SetInteger) & STEP_FAILED, 0);
}

#[test]
fn a_panic_never_crosses_the_abi_and_is_fatal() {
    let log = log();
    let c = initialized(log, None);
    let inst = unsafe { instance(c) }.expect("live");
    let status = super::run(inst, Api::DoStep, |_| panic!("boom"));
    assert_eq!(status, fmi2Fatal);
    logged(log, "fmi2DoStep: internal error: boom");
    assert_eq!(
        state(c),
        State::StartAndEnd,
        "Fatal escalates to StartAndEnd"
    );
    unsafe {
        assert_eq!(
            fmi2DoStep(c, 0.0, 0.001, 0),
            fmi2Error,
            "nothing is allowed after Fatal"
        );
        fmi2FreeInstance(c);
        assert!(
            instance(c).is_some(),
            "not even fmi2FreeInstance (the standard's table)"
        );
    }
}

/// Issue 9, item 1: `hqp_status` follows the solver every period. Joints 1, 3, 5 and 7 held
/// beyond their limits are driven back, accelerating within their acceleration bounds to v̄,
/// and together soon faster than the Cartesian limit allows: the constraints of eq. 1 are then
/// inconsistent and every level reports infeasible (code 1).
#[test]
fn hqp_status_reports_an_infeasible_level() {
    let log = log();
    let c = initialized(log, None);
    let status = |c| {
        let vrs = [Vr::HqpStatus1 as u32, Vr::HqpStatus2 as u32];
        let mut s = [-1; 2];
        assert_eq!(
            unsafe { fmi2GetInteger(c, vrs.as_ptr(), 2, s.as_mut_ptr()) },
            fmi2OK
        );
        s
    };
    run(c, 2);
    assert_eq!(status(c), [0, 0], "optimal at the start values");
    let beyond = [3.2, 0.0, 3.2, -1.5, 3.2, 1.5, 3.2];
    for (i, q) in beyond.iter().enumerate() {
        assert_eq!(
            set_real(c, Vr::from_u32(Vr::Q1 as u32 + i as u32).unwrap(), *q),
            fmi2OK
        );
    }
    let infeasible = (2..400).find(|&k| {
        assert_eq!(unsafe { fmi2DoStep(c, k as f64 * 0.001, 0.001, 0) }, fmi2OK);
        status(c) == [1, 1]
    });
    assert!(infeasible.is_some(), "infeasible beyond the limits");
    unsafe { fmi2FreeInstance(c) };
}

/// g(q) of the shipped Panda (the oracle of the initial outputs).
pub(crate) fn gravity(q: &[f64; 7]) -> [f64; 7] {
    let model = preimpact::sample_models::panda();
    let mut data = preimpact::Data::new(&model);
    preimpact::algorithm::compute_mass_and_gravity(&model, &mut data, q).unwrap();
    std::array::from_fn(|i| data.gravity_torque[i])
}

/// A posture other than the start values, inside the limits.
pub(crate) const OTHER_Q: [f64; 7] = [0.3, 0.4, -0.2, -1.8, 0.1, 1.7, 0.5];

/// Issue 9, item 6: in Initialization Mode the outputs are calculated at the inputs set so far
/// (τ = g(q)); before, they read 0 until initialization ended.
#[test]
fn outputs_in_initialization_mode_are_gravity_compensation_at_the_inputs() {
    let log = log();
    let c = instantiate(log);
    let tau = |c| {
        std::array::from_fn::<f64, 7, _>(|i| {
            get_real(c, Vr::from_u32(Vr::Tau1 as u32 + i as u32).unwrap())
        })
    };
    let near = |a: [f64; 7], b: [f64; 7]| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12);
    unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(c), fmi2OK);
        let start = crate::variables::READY_POSE;
        assert!(near(tau(c), gravity(&start)), "{:?}", tau(c));
        for (i, q) in OTHER_Q.iter().enumerate() {
            assert_eq!(
                set_real(c, Vr::from_u32(Vr::Q1 as u32 + i as u32).unwrap(), *q),
                fmi2OK
            );
        }
        assert!(
            near(tau(c), gravity(&OTHER_Q)),
            "after setting q: {:?}",
            tau(c)
        );
        assert_eq!(get_real(c, Vr::QStar2), OTHER_Q[1]);
        assert_eq!(fmi2ExitInitializationMode(c), fmi2OK);
        assert!(near(tau(c), gravity(&OTHER_Q)), "after initialization");
        fmi2FreeInstance(c);
    }
}

/// Serializes `c`'s current FMU state and deserializes it into `into`, then sets it there.
fn round_trip_state(c: fmi2Component, into: fmi2Component) -> fmi2Status {
    unsafe {
        let mut s: fmi2FMUstate = null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut s), fmi2OK);
        let mut size = 0;
        assert_eq!(fmi2SerializedFMUstateSize(c, s, &mut size), fmi2OK);
        let mut bytes = vec![0 as fmi2Byte; size];
        assert_eq!(
            fmi2SerializeFMUstate(c, s, bytes.as_mut_ptr(), size),
            fmi2OK
        );
        let mut restored: fmi2FMUstate = null_mut();
        let status = fmi2DeSerializeFMUstate(into, bytes.as_ptr(), size, &mut restored);
        if status != fmi2OK {
            return status;
        }
        fmi2SetFMUstate(into, restored)
    }
}

/// Issue 9, item 8: a NaN or ±∞ input or parameter was serialized as JSON `null`, which the
/// deserializer then refused, so such a state could be serialized but never read back.
#[test]
fn states_with_non_finite_inputs_and_parameters_round_trip() {
    let log = log();
    // A parameter before initialization, in Instantiated.
    let c = instantiate(log);
    let other = instantiate(log);
    assert_eq!(set_real(c, Vr::Alpha, f64::NAN), fmi2OK);
    assert_eq!(set_real(c, Vr::Beta, f64::NEG_INFINITY), fmi2OK);
    assert_eq!(
        round_trip_state(c, other),
        fmi2OK,
        "{:?}",
        log.0.lock().unwrap()
    );
    unsafe {
        assert_eq!(fmi2SetupExperiment(other, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(other), fmi2OK);
    }
    assert!(get_real(other, Vr::Alpha).is_nan());
    assert_eq!(get_real(other, Vr::Beta), f64::NEG_INFINITY);
    unsafe {
        fmi2FreeInstance(c);
        fmi2FreeInstance(other);
    }
    // Inputs after some steps.
    let c = initialized(log, None);
    let other = initialized(log, None);
    run(c, 3);
    assert_eq!(set_real(c, Vr::Dq4, f64::NAN), fmi2OK);
    assert_eq!(set_real(c, Vr::ImpactForce, f64::INFINITY), fmi2OK);
    assert_eq!(
        round_trip_state(c, other),
        fmi2OK,
        "{:?}",
        log.0.lock().unwrap()
    );
    assert!(get_real(other, Vr::Dq4).is_nan());
    assert_eq!(get_real(other, Vr::ImpactForce), f64::INFINITY);
    assert_eq!(outputs(other), outputs(c));
    unsafe {
        assert_eq!(
            fmi2DoStep(other, 0.003, 0.001, 0),
            fmi2Discard,
            "the NaN is still there"
        );
        fmi2FreeInstance(c);
        fmi2FreeInstance(other);
    }
}

/// Issue 9, item 10: a NULL or unusable `fmuResourceLocation` used to refuse the instance (an
/// http: URI) or fail initialization (NULL); both now run on the URDF built into the binary,
/// an unusable URI with a warning that says so.
#[test]
fn without_usable_resources_the_built_in_urdf_is_used() {
    for location in [
        None,
        Some(c"http://example.com/resources/"),
        Some(c"not a uri"),
    ] {
        let log = log();
        let cb = callbacks(log);
        let g = guid_c();
        let c = unsafe {
            fmi2Instantiate(
                c"test".as_ptr(),
                fmi2CoSimulation,
                g.as_ptr(),
                location.map_or(null(), |l| l.as_ptr()),
                &cb,
                0,
                0,
            )
        };
        assert!(!c.is_null(), "{location:?}");
        if location.is_some() {
            logged(log, "the URDF built into the binary is used");
        }
        unsafe {
            assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
            assert_eq!(fmi2EnterInitializationMode(c), fmi2OK);
            assert_eq!(fmi2ExitInitializationMode(c), fmi2OK, "{location:?}");
            let tau1 = get_real(c, Vr::Tau1);
            assert!((tau1 - gravity(&crate::variables::READY_POSE)[0]).abs() < 1e-12);
            run(c, 2);
            fmi2FreeInstance(c);
        }
    }
}
