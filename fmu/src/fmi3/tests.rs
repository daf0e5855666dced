//! The FMI 3.0 entry points called directly, in legal and illegal orders (STYLE.md item 15).

use super::*;
use crate::clock::is_close;
use crate::variables::{guid, Causality, Kind, Vr, COUNT, VARIABLES};
use std::ffi::{CStr, CString};
use std::ptr::{null, null_mut};
use std::sync::Mutex;

/// Messages the test logger received: "status category message".
struct Log(Mutex<Vec<String>>);

/// The logger, with fmi3LogMessageCallback's exact signature.
unsafe extern "C" fn record(
    env: fmi3InstanceEnvironment,
    status: fmi3Status,
    category: fmi3String,
    message: fmi3String,
) {
    let log = &*(env as *const Log);
    let category = CStr::from_ptr(category).to_string_lossy();
    let message = CStr::from_ptr(message).to_string_lossy();
    log.0
        .lock()
        .unwrap()
        .push(format!("{status} {category} {message}"));
}

/// A test case: an entry point called on an instance.
type Call = Box<dyn Fn(fmi3Instance) -> fmi3Status>;

fn log() -> &'static Log {
    Box::leak(Box::new(Log(Mutex::new(Vec::new()))))
}

fn env(log: &'static Log) -> fmi3InstanceEnvironment {
    log as *const Log as fmi3InstanceEnvironment
}

/// Asserts that some message contains `needle`.
fn logged(log: &Log, needle: &str) {
    let messages = log.0.lock().unwrap();
    assert!(
        messages.iter().any(|m| m.contains(needle)),
        "no message with {needle:?} in {messages:#?}"
    );
}

fn token() -> CString {
    CString::new(guid()).unwrap()
}

/// The repository's models/ as an absolute path with a trailing separator (what the FMU
/// ships in resources/).
fn resource_path() -> CString {
    let dir = crate::tests::resources().canonicalize().unwrap();
    CString::new(format!("{}/", dir.display())).unwrap()
}

/// fmi3InstantiateCoSimulation with the usual arguments and these three.
fn instantiate_with(
    log: &'static Log,
    name: fmi3String,
    token: fmi3String,
    resources: fmi3String,
    event_mode_used: bool,
) -> fmi3Instance {
    unsafe {
        fmi3InstantiateCoSimulation(
            name,
            token,
            resources,
            false,
            true, // loggingOn: the tests read the messages (with it off there are none)
            event_mode_used,
            false,
            null(),
            0,
            env(log),
            Some(record),
            None,
        )
    }
}

fn instantiate(log: &'static Log) -> fmi3Instance {
    let (t, r) = (token(), resource_path());
    let c = instantiate_with(log, c"test".as_ptr(), t.as_ptr(), r.as_ptr(), false);
    assert!(!c.is_null());
    c
}

fn enter_initialization(c: fmi3Instance, stop: Option<f64>) -> fmi3Status {
    let (defined, stop) = (stop.is_some(), stop.unwrap_or(0.0));
    unsafe { fmi3EnterInitializationMode(c, false, 0.0, 0.0, defined, stop) }
}

fn initialized(log: &'static Log, stop: Option<f64>) -> fmi3Instance {
    let c = instantiate(log);
    assert_eq!(enter_initialization(c, stop), fmi3OK);
    assert_eq!(unsafe { fmi3ExitInitializationMode(c) }, fmi3OK);
    c
}

fn state(c: fmi3Instance) -> State {
    unsafe { instance(c) }.expect("live").state
}

fn set_f64(c: fmi3Instance, vr: Vr, v: f64) -> fmi3Status {
    unsafe { fmi3SetFloat64(c, &(vr as u32), 1, &v, 1) }
}

fn get_f64(c: fmi3Instance, vr: Vr) -> f64 {
    let mut v = f64::NAN;
    assert_eq!(
        unsafe { fmi3GetFloat64(c, &(vr as u32), 1, &mut v, 1) },
        fmi3OK
    );
    v
}

/// What fmi3DoStep returned: status, (eventHandlingNeeded, terminateSimulation, earlyReturn),
/// lastSuccessfulTime.
struct Step {
    status: fmi3Status,
    flags: (bool, bool, bool),
    last: f64,
}

fn do_step(c: fmi3Instance, t: f64, h: f64) -> Step {
    let (mut e, mut s, mut r, mut last) = (true, true, true, f64::NAN);
    let status = unsafe { fmi3DoStep(c, t, h, false, &mut e, &mut s, &mut r, &mut last) };
    Step {
        status,
        flags: (e, s, r),
        last,
    }
}

/// Every output, as bits: through fmi3GetFloat64 and fmi3GetInt32.
fn outputs(c: fmi3Instance) -> Vec<u64> {
    crate::abi::tests::output_bits(
        |vr| get_f64(c, Vr::from_u32(vr).expect("an output")),
        |vr| {
            let mut x = 0;
            assert_eq!(unsafe { fmi3GetInt32(c, &vr, 1, &mut x, 1) }, fmi3OK);
            x
        },
    )
}

/// Steps `n` times from the current time (read from `time`); the outputs after each step.
fn run(c: fmi3Instance, n: usize) -> Vec<Vec<u64>> {
    let t = get_f64(c, Vr::Time);
    (0..n)
        .map(|k| {
            let s = do_step(c, t + k as f64 * 0.001, 0.001);
            assert_eq!(s.status, fmi3OK, "step {k}");
            assert_eq!(s.flags, (false, false, false));
            assert!(is_close(s.last, t + (k + 1) as f64 * 0.001), "{}", s.last);
            outputs(c)
        })
        .collect()
}

#[test]
fn version() {
    assert_eq!(unsafe { CStr::from_ptr(fmi3GetVersion()) }, c"3.0");
}

#[test]
fn legal_lifecycle_produces_finite_torques() {
    let log = log();
    let c = instantiate(log);
    unsafe {
        assert_eq!(
            fmi3SetDebugLogging(c, true, 1, &c"logEvents".as_ptr()),
            fmi3OK
        );
        assert_eq!(set_f64(c, Vr::Alpha, 0.8), fmi3OK, "parameter before init");
        assert_eq!(fmi3EnterConfigurationMode(c), fmi3OK);
        assert_eq!(state(c), State::ConfigurationMode);
        assert_eq!(fmi3ExitConfigurationMode(c), fmi3OK);
        assert_eq!(state(c), State::Instantiated);
        assert_eq!(enter_initialization(c, Some(1.0)), fmi3OK);
        assert_eq!(state(c), State::InitializationMode);
        assert_eq!(set_f64(c, Vr::Q1, 0.1), fmi3OK);
        assert_eq!(fmi3ExitInitializationMode(c), fmi3OK);
        assert_eq!(state(c), State::StepComplete, "Step Mode");
        assert_eq!(get_f64(c, Vr::QStar1), 0.1, "q* starts at q");
        assert_eq!(get_f64(c, Vr::Alpha), 0.8);
        let (request, pre) = (Vr::ImpactRequest as u32, Vr::Preconfigure as u32);
        assert_eq!(fmi3SetInt32(c, &request, 1, &1, 1), fmi3OK);
        assert_eq!(fmi3SetBoolean(c, &pre, 1, &true, 1), fmi3OK);
        let mut b = false;
        assert_eq!(fmi3GetBoolean(c, &pre, 1, &mut b, 1), fmi3OK);
        assert!(b);
        let urdf = Vr::Urdf as u32;
        let mut s = null();
        assert_eq!(fmi3GetString(c, &urdf, 1, &mut s, 1), fmi3OK);
        assert_eq!(CStr::from_ptr(s), c"panda.urdf");
        run(c, 10);
        let vrs: Vec<u32> = (0..7).map(|i| Vr::Tau1 as u32 + i).collect();
        let mut tau = [f64::NAN; 7];
        assert_eq!(
            fmi3GetFloat64(c, vrs.as_ptr(), 7, tau.as_mut_ptr(), 7),
            fmi3OK
        );
        assert!(tau.iter().all(|t| t.is_finite()) && tau.iter().any(|t| *t != 0.0));
        assert!(is_close(get_f64(c, Vr::Time), 0.01));
        // Reconfiguration Mode from Step Mode and back: nothing to configure, time unchanged.
        assert_eq!(fmi3EnterConfigurationMode(c), fmi3OK);
        assert_eq!(state(c), State::ReconfigurationMode);
        assert_eq!(fmi3ExitConfigurationMode(c), fmi3OK);
        assert_eq!(state(c), State::StepComplete);
        assert_eq!(do_step(c, 0.01, 0.001).status, fmi3OK);
        assert_eq!(fmi3Terminate(c), fmi3OK);
        assert_eq!(state(c), State::Terminated);
        assert!(
            get_f64(c, Vr::Tau1).is_finite(),
            "outputs readable after terminate"
        );
        assert_eq!(fmi3Reset(c), fmi3OK);
        assert_eq!(state(c), State::Instantiated);
        let mut x = 0.0;
        assert_eq!(
            fmi3GetFloat64(c, &(Vr::Alpha as u32), 1, &mut x, 1),
            fmi3Error,
            "no reads in Instantiated"
        );
        fmi3FreeInstance(c);
    }
}

#[test]
fn reset_restores_start_values_and_allows_a_new_run() {
    let log = log();
    let c = initialized(log, None);
    run(c, 3);
    unsafe {
        assert_eq!(fmi3Reset(c), fmi3OK, "Reset is allowed in Step Mode");
        assert_eq!(enter_initialization(c, None), fmi3OK);
        assert_eq!(get_f64(c, Vr::Tau1), 0.0);
        assert_eq!(fmi3ExitInitializationMode(c), fmi3OK);
        assert_eq!(do_step(c, 0.0, 0.001).status, fmi3OK, "time restarts at 0");
        fmi3FreeInstance(c);
    }
    // A start time other than 0.
    let c = instantiate(log);
    unsafe {
        assert_eq!(
            fmi3EnterInitializationMode(c, true, 1e-6, 2.5, false, 0.0),
            fmi3OK
        );
        assert_eq!(fmi3ExitInitializationMode(c), fmi3OK);
        assert_eq!(do_step(c, 0.0, 0.001).status, fmi3Error);
        fmi3FreeInstance(c);
    }
    logged(log, "currentCommunicationPoint: expected 2.5, received 0");
}

#[test]
fn instantiate_checks_its_arguments_and_says_why() {
    let log = log();
    let (t, r) = (token(), resource_path());
    let name = c"x".as_ptr();
    for (bad_name, what) in [
        (null(), "NULL or invalid UTF-8"),
        (c"".as_ptr(), "\"\""),
        (c" \t".as_ptr(), "\" \\t\""),
    ] {
        assert!(instantiate_with(log, bad_name, t.as_ptr(), r.as_ptr(), false).is_null());
        logged(
            log,
            &format!("fmi3InstantiateCoSimulation: instanceName must be a non-empty UTF-8 string with a character that is not white space, received {what}"),
        );
    }
    let wrong = c"{00000000-0000-0000-0000-000000000000}";
    assert!(instantiate_with(log, name, wrong.as_ptr(), r.as_ptr(), false).is_null());
    logged(
        log,
        &format!("3 logStatusError fmi3InstantiateCoSimulation: instantiationToken: expected {}, received \"{{0000", guid()),
    );
    assert!(instantiate_with(log, name, null(), r.as_ptr(), false).is_null());
    logged(log, "instantiationToken: expected");
    assert!(instantiate_with(log, name, t.as_ptr(), r.as_ptr(), true).is_null());
    logged(log, "eventModeUsed: expected false (hasEventMode is false");
    assert!(instantiate_with(log, name, t.as_ptr(), c"models/".as_ptr(), false).is_null());
    logged(
        log,
        "resourcePath: expected NULL or an absolute directory path in UTF-8, received \"models/\"",
    );
    let not_utf8 = [0xffu8, 0xfe, 0];
    assert!(instantiate_with(log, name, t.as_ptr(), not_utf8.as_ptr().cast(), false).is_null());
    logged(
        log,
        "resourcePath: expected NULL or an absolute directory path in UTF-8, received NULL or invalid UTF-8",
    );
    unsafe {
        // NULL resources: the shipped urdf is the copy built into the binary (issue 9, item
        // 10); another relative urdf fails at initialization.
        let c = instantiate_with(log, name, t.as_ptr(), null(), false);
        assert!(!c.is_null());
        assert_eq!(enter_initialization(c, None), fmi3OK);
        assert_eq!(fmi3ExitInitializationMode(c), fmi3OK);
        let g = crate::fmi2::tests::gravity(&crate::variables::READY_POSE);
        assert!((get_f64(c, Vr::Tau1) - g[0]).abs() < 1e-12);
        assert_eq!(do_step(c, 0.0, 0.001).status, fmi3OK);
        fmi3FreeInstance(c);
        let c = instantiate_with(log, name, t.as_ptr(), null(), false);
        let other = c"other.urdf";
        assert_eq!(
            fmi3SetString(c, &(Vr::Urdf as u32), 1, &other.as_ptr(), 1),
            fmi3OK
        );
        assert_eq!(enter_initialization(c, None), fmi3OK);
        assert_eq!(fmi3ExitInitializationMode(c), fmi3Error);
        logged(log, "needs the FMU's resources directory");
        fmi3FreeInstance(c);
        // Without a logger, instantiation works and errors are still errors.
        let c = fmi3InstantiateCoSimulation(
            name,
            t.as_ptr(),
            r.as_ptr(),
            true,
            true,
            false,
            true,
            null(),
            0,
            null_mut(),
            None,
            None,
        );
        assert!(!c.is_null());
        assert_eq!(do_step(c, 0.0, 0.001).status, fmi3Error);
        fmi3FreeInstance(c);
        assert!(fmi3InstantiateCoSimulation(
            null(),
            null(),
            null(),
            false,
            false,
            true,
            false,
            null(),
            0,
            null_mut(),
            None,
            None
        )
        .is_null());
        // Requested intermediate variables are ignored (there are none to give).
        let vr = [Vr::Tau1 as u32];
        let c = fmi3InstantiateCoSimulation(
            name,
            t.as_ptr(),
            r.as_ptr(),
            false,
            false,
            false,
            true,
            vr.as_ptr(),
            1,
            env(log),
            Some(record),
            None,
        );
        assert!(!c.is_null());
        fmi3FreeInstance(c);
        // The other interfaces: NULL, with the reason.
        let me = fmi3InstantiateModelExchange(
            name,
            t.as_ptr(),
            r.as_ptr(),
            false,
            false,
            env(log),
            Some(record),
        );
        assert!(me.is_null());
        logged(
            log,
            "3 logStatusError fmi3InstantiateModelExchange: not supported: Model Exchange",
        );
        let se = fmi3InstantiateScheduledExecution(
            name,
            t.as_ptr(),
            r.as_ptr(),
            false,
            false,
            env(log),
            Some(record),
            None,
            None,
            None,
        );
        assert!(se.is_null());
        logged(
            log,
            "fmi3InstantiateScheduledExecution: not supported: Scheduled Execution",
        );
        assert!(fmi3InstantiateModelExchange(
            null(),
            null(),
            null(),
            false,
            false,
            null_mut(),
            None
        )
        .is_null());
    }
}

#[test]
fn illegal_call_sequences_are_errors_that_terminate() {
    let log = log();
    let c = instantiate(log);
    unsafe {
        assert_eq!(do_step(c, 0.0, 0.001).status, fmi3Error);
        logged(
            log,
            "fmi3DoStep: Illegal call sequence (in state Instantiated)",
        );
        assert_eq!(state(c), State::Terminated, "Error escalates to Terminated");
        assert_eq!(enter_initialization(c, None), fmi3Error);
        logged(
            log,
            "fmi3EnterInitializationMode: Illegal call sequence (in state Terminated)",
        );
        let cases: [(&str, Call); 6] = [
            (
                "fmi3ExitInitializationMode",
                Box::new(|c| fmi3ExitInitializationMode(c)),
            ),
            ("fmi3Terminate", Box::new(|c| fmi3Terminate(c))),
            (
                "fmi3ExitConfigurationMode",
                Box::new(|c| fmi3ExitConfigurationMode(c)),
            ),
            (
                "fmi3GetInt32",
                Box::new(|c| fmi3GetInt32(c, null(), 0, null_mut(), 0)),
            ),
            (
                "fmi3GetOutputDerivatives",
                Box::new(|c| fmi3GetOutputDerivatives(c, null(), 0, null(), null_mut(), 0)),
            ),
            (
                "fmi3GetDirectionalDerivative",
                Box::new(|c| {
                    fmi3GetDirectionalDerivative(c, null(), 0, null(), 0, null(), 0, null_mut(), 0)
                }),
            ),
        ];
        for (name, call) in cases {
            assert_eq!(fmi3Reset(c), fmi3OK, "Reset leaves the error state");
            assert_eq!(call(c), fmi3Error, "{name}");
            logged(
                log,
                &format!("{name}: Illegal call sequence (in state Instantiated)"),
            );
            assert_eq!(state(c), State::Terminated);
        }
        // Initialization Mode: no Terminate, no configuration, no step.
        for (name, call) in [
            (
                "fmi3Terminate",
                fmi3Terminate as unsafe extern "C" fn(fmi3Instance) -> fmi3Status,
            ),
            ("fmi3EnterConfigurationMode", fmi3EnterConfigurationMode),
        ] {
            assert_eq!(fmi3Reset(c), fmi3OK);
            assert_eq!(enter_initialization(c, None), fmi3OK);
            assert_eq!(call(c), fmi3Error, "{name}");
            logged(
                log,
                &format!("{name}: Illegal call sequence (in state InitializationMode)"),
            );
        }
        // Configuration Mode: no variable may be read or set (there are no structural
        // parameters), no FMU state, no initialization.
        let cases: [(&str, Call); 4] = [
            ("fmi3SetFloat64", Box::new(|c| set_f64(c, Vr::Alpha, 0.5))),
            (
                "fmi3GetFloat64",
                Box::new(|c| fmi3GetFloat64(c, null(), 0, null_mut(), 0)),
            ),
            (
                "fmi3GetFMUState",
                Box::new(|c| {
                    let mut s = null_mut();
                    fmi3GetFMUState(c, &mut s)
                }),
            ),
            (
                "fmi3EnterInitializationMode",
                Box::new(|c| enter_initialization(c, None)),
            ),
        ];
        for (name, call) in cases {
            assert_eq!(fmi3Reset(c), fmi3OK);
            assert_eq!(fmi3EnterConfigurationMode(c), fmi3OK);
            assert_eq!(call(c), fmi3Error, "{name}");
            logged(
                log,
                &format!("{name}: Illegal call sequence (in state ConfigurationMode)"),
            );
        }
        fmi3FreeInstance(c);
    }
    let c = initialized(log, None);
    unsafe {
        assert_eq!(enter_initialization(c, None), fmi3Error);
        logged(
            log,
            "fmi3EnterInitializationMode: Illegal call sequence (in state StepMode)",
        );
        fmi3FreeInstance(c);
    }
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi3ExitConfigurationMode(c), fmi3Error);
        logged(
            log,
            "fmi3ExitConfigurationMode: Illegal call sequence (in state StepMode)",
        );
        fmi3FreeInstance(c);
    }
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi3EnterConfigurationMode(c), fmi3OK);
        assert_eq!(do_step(c, 0.0, 0.001).status, fmi3Error);
        logged(
            log,
            "fmi3DoStep: Illegal call sequence (in state ReconfigurationMode)",
        );
        fmi3FreeInstance(c);
    }
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi3EnterConfigurationMode(c), fmi3OK);
        assert_eq!(
            fmi3Terminate(c),
            fmi3OK,
            "Terminate from Reconfiguration Mode"
        );
        assert_eq!(
            set_f64(c, Vr::Q1, 0.0),
            fmi3Error,
            "no inputs after terminate"
        );
        logged(
            log,
            "fmi3SetFloat64: Illegal call sequence (in state Terminated)",
        );
        fmi3FreeInstance(c);
    }
    let c = initialized(log, None);
    assert_eq!(set_f64(c, Vr::Alpha, 0.5), fmi3Error);
    logged(
        log,
        "fmi3SetFloat64: variable alpha cannot be set: a fixed parameter",
    );
    assert_eq!(state(c), State::Terminated);
    unsafe { fmi3FreeInstance(c) };
}

#[test]
fn null_pointers_are_errors_never_crashes() {
    let n = null_mut();
    let vr = 1u32;
    let mut x = 0.0;
    unsafe {
        // A NULL instance, for a sample of every kind of entry point.
        assert_eq!(fmi3GetFloat64(n, &vr, 1, &mut x, 1), fmi3Error);
        assert_eq!(fmi3SetFloat64(n, &vr, 1, &x, 1), fmi3Error);
        assert_eq!(fmi3GetInt8(n, &vr, 1, null_mut(), 1), fmi3Error);
        assert_eq!(do_step(n, 0.0, 0.001).status, fmi3Error);
        assert_eq!(
            fmi3EnterInitializationMode(n, false, 0.0, 0.0, false, 0.0),
            fmi3Error
        );
        assert_eq!(fmi3GetFMUState(n, null_mut()), fmi3Error);
        assert_eq!(fmi3SetDebugLogging(n, true, 0, null()), fmi3Error);
        assert_eq!(fmi3EnterConfigurationMode(n), fmi3Error);
        assert_eq!(
            fmi3GetNumberOfVariableDependencies(n, 0, null_mut()),
            fmi3Error
        );
        assert_eq!(fmi3SetTime(n, 0.0), fmi3Error);
        assert_eq!(fmi3Reset(n), fmi3Error);
        fmi3FreeInstance(n);
    }
    let log = log();
    let c = initialized(log, None);
    let cases: [(&str, Call); 16] = [
        (
            "fmi3GetFloat64: values is NULL (for 1 values)",
            Box::new(|c| unsafe { fmi3GetFloat64(c, &1, 1, null_mut(), 1) }),
        ),
        (
            "fmi3SetFloat64: valueReferences is NULL (for 1 values)",
            Box::new(|c| unsafe { fmi3SetFloat64(c, null(), 1, &0.0, 1) }),
        ),
        (
            "fmi3GetInt32: values is NULL",
            Box::new(|c| unsafe { fmi3GetInt32(c, &(Vr::Phase as u32), 1, null_mut(), 1) }),
        ),
        (
            "fmi3SetBoolean: values is NULL",
            Box::new(|c| unsafe { fmi3SetBoolean(c, &(Vr::Preconfigure as u32), 1, null(), 1) }),
        ),
        (
            "fmi3GetString: values is NULL",
            Box::new(|c| unsafe { fmi3GetString(c, &(Vr::Urdf as u32), 1, null_mut(), 1) }),
        ),
        (
            "fmi3GetFMUState: FMUState is NULL",
            Box::new(|c| unsafe { fmi3GetFMUState(c, null_mut()) }),
        ),
        (
            "fmi3SetFMUState: FMUState is NULL",
            Box::new(|c| unsafe { fmi3SetFMUState(c, null_mut()) }),
        ),
        (
            "fmi3FreeFMUState: FMUState is NULL",
            Box::new(|c| unsafe { fmi3FreeFMUState(c, null_mut()) }),
        ),
        (
            "fmi3SerializedFMUStateSize: FMUState is NULL",
            Box::new(|c| unsafe { fmi3SerializedFMUStateSize(c, null_mut(), null_mut()) }),
        ),
        (
            "fmi3DeserializeFMUState: serializedState is NULL (for 4 values)",
            Box::new(|c| unsafe { fmi3DeserializeFMUState(c, null(), 4, null_mut()) }),
        ),
        (
            "fmi3SetDebugLogging: categories is NULL (for 2 values)",
            Box::new(|c| unsafe { fmi3SetDebugLogging(c, true, 2, null()) }),
        ),
        (
            "fmi3GetNumberOfVariableDependencies: nDependencies is NULL",
            Box::new(|c| unsafe {
                fmi3GetNumberOfVariableDependencies(c, Vr::Tau1 as u32, null_mut())
            }),
        ),
        (
            "fmi3DoStep: eventHandlingNeeded is NULL",
            Box::new(|c| unsafe {
                let (mut b, mut t) = (false, 0.0);
                fmi3DoStep(c, 0.0, 0.001, false, null_mut(), &mut b, &mut b, &mut t)
            }),
        ),
        (
            "fmi3DoStep: terminateSimulation is NULL",
            Box::new(|c| unsafe {
                let (mut b, mut t) = (false, 0.0);
                fmi3DoStep(c, 0.0, 0.001, false, &mut b, null_mut(), &mut b, &mut t)
            }),
        ),
        (
            "fmi3DoStep: earlyReturn is NULL",
            Box::new(|c| unsafe {
                let (mut b, mut t) = (false, 0.0);
                fmi3DoStep(c, 0.0, 0.001, false, &mut b, &mut b, null_mut(), &mut t)
            }),
        ),
        (
            "fmi3DoStep: lastSuccessfulTime is NULL",
            Box::new(|c| unsafe {
                let mut b = false;
                fmi3DoStep(c, 0.0, 0.001, false, &mut b, &mut b, &mut b, null_mut())
            }),
        ),
    ];
    for (needle, call) in cases {
        unsafe {
            let mut s = null_mut();
            assert_eq!(fmi3GetFMUState(c, &mut s), fmi3OK);
            assert_eq!(call(c), fmi3Error, "{needle}");
            logged(log, needle);
            assert_eq!(fmi3SetFMUState(c, s), fmi3OK, "roll back after the error");
            assert_eq!(fmi3FreeFMUState(c, &mut s), fmi3OK);
        }
    }
    unsafe {
        assert_eq!(state(c), State::StepComplete);
        assert_eq!(
            get_f64(c, Vr::Time),
            0.0,
            "no NULL-argument step advanced the time"
        );
        assert_eq!(
            fmi3GetFloat64(c, null(), 0, null_mut(), 0),
            fmi3OK,
            "nothing to read"
        );
        assert_eq!(
            fmi3SetString(c, null(), 0, null(), 0),
            fmi3OK,
            "nothing to write"
        );
        let urdf = Vr::Urdf as u32;
        fmi3Reset(c);
        assert_eq!(fmi3SetString(c, &urdf, 1, &null(), 1), fmi3Error);
        logged(
            log,
            "fmi3SetString: values[0]: expected a UTF-8 string, received NULL or invalid UTF-8",
        );
        fmi3FreeInstance(c);
    }
}

#[test]
fn bad_value_references_and_wrong_types_are_errors_that_say_which() {
    let log = log();
    let q1 = Vr::Q1 as u32;
    let cases: [(&str, Call); 17] = [
        ("fmi3GetFloat64: unknown value reference", Box::new(|c| unsafe { let mut x = 0.0; fmi3GetFloat64(c, &COUNT, 1, &mut x, 1) })),
        ("fmi3GetInt32: variable q[1] is Float64, not Int32", Box::new(move |c| unsafe { let mut x = 0; fmi3GetInt32(c, &q1, 1, &mut x, 1) })),
        ("fmi3GetString: variable time is Float64, not String", Box::new(|c| unsafe { let mut s = null(); fmi3GetString(c, &0, 1, &mut s, 1) })),
        ("fmi3SetFloat64: variable impact.request is Int32, not Float64", Box::new(|c| set_f64(c, Vr::ImpactRequest, 1.0))),
        ("fmi3SetBoolean: variable tau[1] is Float64, not Boolean", Box::new(|c| unsafe { fmi3SetBoolean(c, &(Vr::Tau1 as u32), 1, &true, 1) })),
        ("fmi3SetFloat64: variable tau[1] cannot be set: an output", Box::new(|c| set_f64(c, Vr::Tau1, 1.0))),
        ("fmi3SetFloat64: variable time cannot be set", Box::new(|c| set_f64(c, Vr::Time, 1.0))),
        (
            "fmi3GetFloat64: nValues: expected nValueReferences = 1 (every variable is a scalar), received 2",
            Box::new(move |c| unsafe { let mut x = [0.0; 2]; fmi3GetFloat64(c, &q1, 1, x.as_mut_ptr(), 2) }),
        ),
        ("fmi3SetInt32: nValues: expected nValueReferences = 2", Box::new(|c| unsafe { fmi3SetInt32(c, [22, 23].as_ptr(), 2, &1, 1) })),
        // The types no variable has name the variable's real type.
        ("fmi3GetFloat32: variable q[1] is Float64, not Float32", Box::new(move |c| unsafe { let mut x = 0f32; fmi3GetFloat32(c, &q1, 1, &mut x, 1) })),
        ("fmi3GetUInt64: variable impact.request is Int32, not UInt64", Box::new(|c| unsafe { let mut x = 0; fmi3GetUInt64(c, &(Vr::ImpactRequest as u32), 1, &mut x, 1) })),
        ("fmi3SetInt16: variable preconfigure is Boolean, not Int16", Box::new(|c| unsafe { fmi3SetInt16(c, &(Vr::Preconfigure as u32), 1, &1, 1) })),
        ("fmi3SetBinary: variable urdf is String, not Binary", Box::new(|c| unsafe { fmi3SetBinary(c, &(Vr::Urdf as u32), 1, &1, &null(), 1) })),
        ("fmi3GetClock: variable phase is Int32, not Clock", Box::new(|c| unsafe { let mut x = false; fmi3GetClock(c, &(Vr::Phase as u32), 1, &mut x) })),
        ("fmi3SetClock: unknown value reference 4294967295", Box::new(|c| unsafe { fmi3SetClock(c, &u32::MAX, 1, &true) })),
        ("fmi3GetUInt8: nValues: expected nValueReferences = 1", Box::new(move |c| unsafe { fmi3GetUInt8(c, &q1, 1, null_mut(), 0) })),
        ("fmi3SetDebugLogging: categories[1]: expected logStatusWarning, logStatusDiscard, logStatusError or logEvents, received \"logNope\"", Box::new(|c| unsafe { fmi3SetDebugLogging(c, true, 2, [c"logEvents".as_ptr(), c"logNope".as_ptr()].as_ptr()) })),
    ];
    for (needle, call) in cases {
        let c = initialized(log, None);
        assert_eq!(call(c), fmi3Error, "{needle}");
        logged(log, needle);
        assert_eq!(state(c), State::Terminated);
        unsafe { fmi3FreeInstance(c) };
    }
    // Each wrong-type accessor with no value reference reads or writes nothing: fmi3OK.
    let c = initialized(log, None);
    unsafe {
        assert_eq!(fmi3GetInt64(c, null(), 0, null_mut(), 0), fmi3OK);
        assert_eq!(fmi3SetUInt32(c, null(), 0, null(), 0), fmi3OK);
        assert_eq!(
            fmi3GetBinary(c, null(), 0, null_mut(), null_mut(), 0),
            fmi3OK
        );
        let mut s = null();
        assert_eq!(fmi3GetString(c, null(), 0, &mut s, 0), fmi3OK);
        // Non-0/1 bytes passed as fmi3Boolean count as true.
        let byte = 7u8;
        let pre = Vr::Preconfigure as u32;
        assert_eq!(
            fmi3SetBoolean(c, &pre, 1, (&byte as *const u8).cast(), 1),
            fmi3OK
        );
        let mut b = false;
        assert_eq!(fmi3GetBoolean(c, &pre, 1, &mut b, 1), fmi3OK);
        assert!(b);
        fmi3FreeInstance(c);
    }
}

#[test]
fn step_size_and_communication_point_are_checked() {
    let log = log();
    for (h, says) in [
        (-0.001, "received -0.001"),
        (0.0, "received 0"),
        (f64::NAN, "received NaN"),
        (f64::INFINITY, "received inf"),
    ] {
        let c = initialized(log, None);
        let s = do_step(c, 0.0, h);
        assert_eq!(s.status, fmi3Error, "{h}");
        logged(
            log,
            &format!("fmi3DoStep: communicationStepSize must be finite and > 0, {says}"),
        );
        assert_eq!(s.last, 0.0, "lastSuccessfulTime is the unchanged time");
        unsafe { fmi3FreeInstance(c) };
    }
    let c = initialized(log, None);
    assert_eq!(do_step(c, 0.0, 0.001).status, fmi3OK);
    let s = do_step(c, 0.5, 0.001);
    assert_eq!(s.status, fmi3Error);
    logged(
        log,
        "currentCommunicationPoint: expected 0.001, received 0.5",
    );
    assert_eq!(s.last, 0.001);
    unsafe { fmi3FreeInstance(c) };
    // Any step size works: the control ticks in [t, t + h) run.
    let c = initialized(log, None);
    let ticks = |c| unsafe { instance(c) }.unwrap().model.snapshot_ticks();
    assert_eq!(do_step(c, 0.0, 0.0015).status, fmi3OK);
    assert_eq!(ticks(c), 2);
    assert_eq!(do_step(c, 0.0015, 0.0004).status, fmi3OK);
    assert_eq!(ticks(c), 2);
    let s = do_step(c, 0.0019, 0.0002);
    assert_eq!((s.status, s.flags), (fmi3OK, (false, false, false)));
    assert!(is_close(s.last, 0.0021), "{}", s.last);
    assert_eq!(ticks(c), 3);
    unsafe { fmi3FreeInstance(c) };
    let c = initialized(log, Some(0.002));
    assert_eq!(do_step(c, 0.0, 0.001).status, fmi3OK);
    assert_eq!(do_step(c, 0.001, 0.001).status, fmi3OK);
    assert_eq!(do_step(c, 0.002, 0.001).status, fmi3Error);
    logged(log, "passes stopTime = 0.002");
    unsafe { fmi3FreeInstance(c) };
    // A communication point off by round-off only is accepted.
    let c = initialized(log, None);
    let mut t = 0.0;
    for _ in 0..10 {
        assert_eq!(do_step(c, t, 0.001).status, fmi3OK);
        t += 0.001;
    }
    unsafe { fmi3FreeInstance(c) };
    // Start and stop time are checked when initialization starts.
    let c = instantiate(log);
    unsafe {
        assert_eq!(
            fmi3EnterInitializationMode(c, false, 0.0, 1.0, true, 0.5),
            fmi3Error
        );
        logged(
            log,
            "fmi3EnterInitializationMode: stopTime must be >= startTime = 1, received 0.5",
        );
        assert_eq!(fmi3Reset(c), fmi3OK);
        assert_eq!(
            fmi3EnterInitializationMode(c, false, 0.0, f64::NAN, false, 0.0),
            fmi3Error
        );
        logged(log, "startTime must be finite, received NaN");
        fmi3FreeInstance(c);
    }
}

#[test]
fn double_free_and_stale_pointers_are_harmless() {
    let log = log();
    let c = initialized(log, None);
    unsafe {
        let mut s: fmi3FMUState = null_mut();
        assert_eq!(fmi3GetFMUState(c, &mut s), fmi3OK);
        let stale = s;
        assert_eq!(fmi3FreeFMUState(c, &mut s), fmi3OK);
        assert!(s.is_null());
        assert_eq!(
            fmi3FreeFMUState(c, &mut s),
            fmi3OK,
            "*FMUState NULL is ignored"
        );
        let mut again = stale;
        assert_eq!(fmi3FreeFMUState(c, &mut again), fmi3Error);
        logged(
            log,
            "fmi3FreeFMUState: FMUState is not a live state of this instance",
        );
        // Terminated now: FMU state calls stay legal, a bogus state is still an error.
        let mut bogus = 0xdead_usize as fmi3FMUState;
        assert_eq!(fmi3SetFMUState(c, bogus), fmi3Error);
        assert_eq!(fmi3FreeFMUState(c, &mut bogus), fmi3Error);
        // A state of another instance is not one of this instance.
        let other = initialized(log, None);
        let mut theirs = null_mut();
        assert_eq!(fmi3GetFMUState(other, &mut theirs), fmi3OK);
        assert_eq!(fmi3SetFMUState(c, theirs), fmi3Error);
        fmi3FreeInstance(other);
        // States still held are freed with the instance.
        let mut held: fmi3FMUState = null_mut();
        assert_eq!(fmi3GetFMUState(c, &mut held), fmi3OK);
        fmi3FreeInstance(c);
        fmi3FreeInstance(c);
        let mut x = 0.0;
        assert_eq!(
            fmi3GetFloat64(c, &1, 1, &mut x, 1),
            fmi3Error,
            "freed instance"
        );
        assert_eq!(do_step(c, 0.0, 0.001).status, fmi3Error);
        assert_eq!(fmi3Reset(c), fmi3Error);
        assert_eq!(fmi3GetFMUState(c, &mut held), fmi3Error);
        fmi3FreeInstance(0x10 as fmi3Instance);
    }
    // The FMI 2.0 and FMI 3.0 faces keep their instances apart.
    let c = initialized(log, None);
    unsafe {
        assert_eq!(
            crate::fmi2::fmi2DoStep(c, 0.0, 0.001, 0),
            crate::fmi2::fmi2Error
        );
        crate::fmi2::fmi2FreeInstance(c);
        assert_eq!(
            do_step(c, 0.0, 0.001).status,
            fmi3OK,
            "still live for FMI 3.0"
        );
        fmi3FreeInstance(c);
    }
}

/// Replaces the one `"state":"<from>"` of a serialized FMU state.
fn with_lifecycle_state(bytes: &[u8], from: &str, to: &str) -> Vec<u8> {
    let text = std::str::from_utf8(bytes).unwrap().trim_end_matches('\0');
    let (from, to) = (
        format!("\"state\":\"{from}\""),
        format!("\"state\":\"{to}\""),
    );
    assert_eq!(text.matches(&from).count(), 1, "{text}");
    text.replacen(&from, &to, 1).into_bytes()
}

#[test]
fn fmu_states_reproduce_outputs_bit_for_bit_also_serialized() {
    let log = log();
    let c = initialized(log, None);
    unsafe {
        let (request, pre) = (Vr::ImpactRequest as u32, Vr::Preconfigure as u32);
        assert_eq!(fmi3SetInt32(c, &request, 1, &1, 1), fmi3OK);
        assert_eq!(fmi3SetBoolean(c, &pre, 1, &true, 1), fmi3OK);
        run(c, 30);
        let mut s: fmi3FMUState = null_mut();
        assert_eq!(fmi3GetFMUState(c, &mut s), fmi3OK);
        let reference = run(c, 30);
        assert_eq!(fmi3SetFMUState(c, s), fmi3OK);
        assert_eq!(run(c, 30), reference, "in-memory state");
        // Reusing the state object overwrites it.
        assert_eq!(fmi3SetFMUState(c, s), fmi3OK);
        run(c, 5);
        let mut same = s;
        assert_eq!(fmi3GetFMUState(c, &mut same), fmi3OK);
        assert_eq!(same, s);
        assert_eq!(fmi3SetFMUState(c, s), fmi3OK);
        assert_eq!(run(c, 25), reference[5..], "overwritten state");
        // From Terminated back into Step Mode.
        assert_eq!(fmi3Terminate(c), fmi3OK);
        assert_eq!(fmi3SetFMUState(c, s), fmi3OK);
        assert_eq!(state(c), State::StepComplete);

        // Serialized (s holds step 35), into a fresh instance that was only instantiated.
        let mut size = 0;
        assert_eq!(fmi3SerializedFMUStateSize(c, s, &mut size), fmi3OK);
        assert!(size > 0);
        let mut bytes = vec![0u8; size + 16];
        assert_eq!(
            fmi3SerializeFMUState(c, s, bytes.as_mut_ptr(), bytes.len()),
            fmi3OK
        );
        let fresh = instantiate(log);
        let mut restored: fmi3FMUState = null_mut();
        assert_eq!(
            fmi3DeserializeFMUState(fresh, bytes.as_ptr(), bytes.len(), &mut restored),
            fmi3OK
        );
        assert_eq!(fmi3SetFMUState(fresh, restored), fmi3OK);
        assert_eq!(state(fresh), State::StepComplete);
        assert_eq!(
            run(fresh, 25),
            reference[5..],
            "serialized state, fresh instance"
        );
        // Deserializing into a state object this instance holds overwrites it.
        let mut into = restored;
        assert_eq!(
            fmi3DeserializeFMUState(fresh, bytes.as_ptr(), size, &mut into),
            fmi3OK
        );
        assert_eq!(into, restored);

        let mut small = vec![0u8; size - 1];
        assert_eq!(
            fmi3SerializeFMUState(c, s, small.as_mut_ptr(), small.len()),
            fmi3Error
        );
        logged(
            log,
            &format!(
                "fmi3SerializeFMUState: size: expected at least {size} bytes, received {}",
                size - 1
            ),
        );
        let garbage = [b'{'; 8];
        let mut g: fmi3FMUState = null_mut();
        assert_eq!(
            fmi3DeserializeFMUState(fresh, garbage.as_ptr(), 8, &mut g),
            fmi3Error
        );
        assert!(g.is_null());
        logged(log, "fmi3DeserializeFMUState: FMU state:");

        // An FMI 2.0 state stored after a discarded step resumes in Step Mode; a lifecycle
        // state outside "FMU State Setable" cannot be resumed.
        let fresh = instantiate(log);
        let fmi2_failed = with_lifecycle_state(&bytes, "StepComplete", "StepFailed");
        let mut t: fmi3FMUState = null_mut();
        assert_eq!(
            fmi3DeserializeFMUState(fresh, fmi2_failed.as_ptr(), fmi2_failed.len(), &mut t),
            fmi3OK
        );
        assert_eq!(fmi3SetFMUState(fresh, t), fmi3OK);
        assert_eq!(state(fresh), State::StepComplete);
        assert_eq!(run(fresh, 25), reference[5..], "FMI 2.0 state");
        let dead = with_lifecycle_state(&bytes, "StepComplete", "StartAndEnd");
        assert_eq!(
            fmi3DeserializeFMUState(fresh, dead.as_ptr(), dead.len(), &mut t),
            fmi3OK
        );
        assert_eq!(fmi3SetFMUState(fresh, t), fmi3Error);
        logged(log, "fmi3SetFMUState: FMUState holds the lifecycle state StartAndEnd, which this interface cannot resume");
        assert_eq!(state(fresh), State::Terminated, "not stuck in StartAndEnd");
        fmi3FreeInstance(fresh);
        fmi3FreeInstance(c);
    }
}

#[test]
fn a_discarded_step_holds_torque_keeps_the_time_and_stays_in_step_mode() {
    let log = log();
    let c = initialized(log, None);
    unsafe {
        run(c, 2);
        let mut s: fmi3FMUState = null_mut();
        assert_eq!(fmi3GetFMUState(c, &mut s), fmi3OK);
        let tau_before = get_f64(c, Vr::Tau4);
        assert_eq!(set_f64(c, Vr::Dq4, f64::NAN), fmi3OK);
        let step = do_step(c, 0.002, 0.001);
        assert_eq!(step.status, fmi3Discard);
        assert_eq!(
            step.flags,
            (false, false, false),
            "the FMU does not ask to stop"
        );
        assert_eq!(
            step.last, 0.002,
            "lastSuccessfulTime: the time has not moved"
        );
        logged(log, "2 logStatusDiscard fmi3DoStep: input dq[4] is not finite (NaN); step discarded, tau holds");
        assert_eq!(state(c), State::StepComplete, "Step Mode after a discard");
        let held = get_f64(c, Vr::Tau4);
        assert!(held.is_finite() && (held - tau_before).abs() < 1.0);
        assert_eq!(get_f64(c, Vr::Time), 0.002);
        // Fix the input and repeat the step from the same point...
        assert_eq!(set_f64(c, Vr::Dq4, 0.0), fmi3OK);
        assert_eq!(do_step(c, 0.002, 0.001).status, fmi3OK);
        // ...or roll back to the stored state.
        assert_eq!(fmi3SetFMUState(c, s), fmi3OK);
        assert_eq!(get_f64(c, Vr::Time), 0.002);
        assert_eq!(do_step(c, 0.002, 0.001).status, fmi3OK);
        fmi3FreeInstance(c);
    }
}

#[test]
fn dependencies_are_those_of_the_model_structure() {
    let log = log();
    let c = instantiate(log);
    unsafe {
        for v in VARIABLES
            .iter()
            .filter(|v| v.causality == Causality::Output)
        {
            let mut n = 99;
            assert_eq!(
                fmi3GetNumberOfVariableDependencies(c, v.vr as u32, &mut n),
                fmi3OK
            );
            assert_eq!(n, 0, "{}", v.name);
            assert_eq!(
                fmi3GetVariableDependencies(
                    c,
                    v.vr as u32,
                    null_mut(),
                    null_mut(),
                    null_mut(),
                    null_mut(),
                    0
                ),
                fmi3OK
            );
        }
        let (mut i, mut r, mut k) = (0usize, 0u32, 0 as fmi3DependencyKind);
        let tau = Vr::Tau1 as u32;
        assert_eq!(
            fmi3GetVariableDependencies(c, tau, &mut i, &mut r, &mut i, &mut k, 1),
            fmi3Error
        );
        logged(
            log,
            "fmi3GetVariableDependencies: nDependencies: expected 0",
        );
        fmi3Reset(c);
        let mut n = 0;
        assert_eq!(
            fmi3GetNumberOfVariableDependencies(c, Vr::Q2 as u32, &mut n),
            fmi3Error
        );
        logged(
            log,
            "variable q[2] is an input, not an output: only outputs have dependencies",
        );
        fmi3Reset(c);
        assert_eq!(
            fmi3GetNumberOfVariableDependencies(c, COUNT, &mut n),
            fmi3Error
        );
        logged(
            log,
            &format!("fmi3GetNumberOfVariableDependencies: unknown value reference {COUNT}"),
        );
        fmi3FreeInstance(c);
    }
}

#[test]
fn unsupported_functions_are_errors_that_say_why() {
    let log = log();
    let calls: [(&str, Call); 27] = [
        (
            "fmi3EnterEventMode: not supported: Event Mode",
            Box::new(|c| unsafe { fmi3EnterEventMode(c) }),
        ),
        (
            "fmi3EnterStepMode: not supported: Event Mode",
            Box::new(|c| unsafe { fmi3EnterStepMode(c) }),
        ),
        (
            "fmi3EvaluateDiscreteStates: not supported: Event Mode",
            Box::new(|c| unsafe { fmi3EvaluateDiscreteStates(c) }),
        ),
        (
            "fmi3UpdateDiscreteStates: not supported: Event Mode",
            Box::new(|c| unsafe {
                fmi3UpdateDiscreteStates(
                    c,
                    null_mut(),
                    null_mut(),
                    null_mut(),
                    null_mut(),
                    null_mut(),
                    null_mut(),
                )
            }),
        ),
        (
            "fmi3GetIntervalDecimal: not supported: clocks",
            Box::new(|c| unsafe { fmi3GetIntervalDecimal(c, null(), 0, null_mut(), null_mut()) }),
        ),
        (
            "fmi3GetIntervalFraction: not supported: clocks",
            Box::new(|c| unsafe {
                fmi3GetIntervalFraction(c, null(), 0, null_mut(), null_mut(), null_mut())
            }),
        ),
        (
            "fmi3GetShiftDecimal: not supported: clocks",
            Box::new(|c| unsafe { fmi3GetShiftDecimal(c, null(), 0, null_mut()) }),
        ),
        (
            "fmi3GetShiftFraction: not supported: clocks",
            Box::new(|c| unsafe { fmi3GetShiftFraction(c, null(), 0, null_mut(), null_mut()) }),
        ),
        (
            "fmi3SetIntervalDecimal: not supported: clocks",
            Box::new(|c| unsafe { fmi3SetIntervalDecimal(c, null(), 0, null()) }),
        ),
        (
            "fmi3SetIntervalFraction: not supported: clocks",
            Box::new(|c| unsafe { fmi3SetIntervalFraction(c, null(), 0, null(), null()) }),
        ),
        (
            "fmi3SetShiftDecimal: not supported: clocks",
            Box::new(|c| unsafe { fmi3SetShiftDecimal(c, null(), 0, null()) }),
        ),
        (
            "fmi3SetShiftFraction: not supported: clocks",
            Box::new(|c| unsafe { fmi3SetShiftFraction(c, null(), 0, null(), null()) }),
        ),
        (
            "fmi3EnterContinuousTimeMode: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3EnterContinuousTimeMode(c) }),
        ),
        (
            "fmi3CompletedIntegratorStep: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3CompletedIntegratorStep(c, false, null_mut(), null_mut()) }),
        ),
        (
            "fmi3SetTime: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3SetTime(c, 0.0) }),
        ),
        (
            "fmi3SetContinuousStates: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3SetContinuousStates(c, null(), 0) }),
        ),
        (
            "fmi3GetContinuousStateDerivatives: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3GetContinuousStateDerivatives(c, null_mut(), 0) }),
        ),
        (
            "fmi3GetEventIndicators: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3GetEventIndicators(c, null_mut(), 0) }),
        ),
        (
            "fmi3GetContinuousStates: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3GetContinuousStates(c, null_mut(), 0) }),
        ),
        (
            "fmi3GetNominalsOfContinuousStates: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3GetNominalsOfContinuousStates(c, null_mut(), 0) }),
        ),
        (
            "fmi3GetNumberOfEventIndicators: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3GetNumberOfEventIndicators(c, null_mut()) }),
        ),
        (
            "fmi3GetNumberOfContinuousStates: not supported: Model Exchange",
            Box::new(|c| unsafe { fmi3GetNumberOfContinuousStates(c, null_mut()) }),
        ),
        (
            "fmi3ActivateModelPartition: not supported: Scheduled Execution",
            Box::new(|c| unsafe { fmi3ActivateModelPartition(c, 0, 0.0) }),
        ),
        (
            "fmi3GetDirectionalDerivative: not supported: directional derivatives",
            Box::new(|c| unsafe {
                fmi3GetDirectionalDerivative(c, null(), 0, null(), 0, null(), 0, null_mut(), 0)
            }),
        ),
        (
            "fmi3GetAdjointDerivative: not supported: adjoint derivatives",
            Box::new(|c| unsafe {
                fmi3GetAdjointDerivative(c, null(), 0, null(), 0, null(), 0, null_mut(), 0)
            }),
        ),
        (
            "fmi3GetOutputDerivatives: not supported: output derivatives",
            Box::new(|c| unsafe { fmi3GetOutputDerivatives(c, null(), 0, null(), null_mut(), 0) }),
        ),
        (
            "fmi3GetOutputDerivatives: not supported",
            Box::new(|c| unsafe {
                fmi3Terminate(c);
                fmi3GetOutputDerivatives(c, null(), 0, null(), null_mut(), 0)
            }),
        ),
    ];
    for (needle, call) in calls {
        let c = initialized(log, None);
        assert_eq!(call(c), fmi3Error, "{needle}");
        logged(log, &format!("3 logStatusError {needle}"));
        unsafe { fmi3FreeInstance(c) };
    }
}

// The types of fmi3FunctionTypes.h, transcribed a second time from the header: assigning each
// entry point to its type checks every exported signature (argument count, order and types).
type Inst = fmi3Instance;
type Vrs = *const fmi3ValueReference;
type GetTYPE<T> = unsafe extern "C" fn(Inst, Vrs, usize, *mut T, usize) -> fmi3Status;
type SetTYPE<T> = unsafe extern "C" fn(Inst, Vrs, usize, *const T, usize) -> fmi3Status;
type InstanceTYPE = unsafe extern "C" fn(Inst) -> fmi3Status;
type DerivativeTYPE = unsafe extern "C" fn(
    Inst,
    Vrs,
    usize,
    Vrs,
    usize,
    *const fmi3Float64,
    usize,
    *mut fmi3Float64,
    usize,
) -> fmi3Status;
type ArrayTYPE = unsafe extern "C" fn(Inst, *mut fmi3Float64, usize) -> fmi3Status;

#[test]
fn every_function_of_fmi3_functions_h_is_exported_with_its_c_type() {
    let _: unsafe extern "C" fn() -> *const c_char = fmi3GetVersion;
    let _: unsafe extern "C" fn(Inst, fmi3Boolean, usize, *const fmi3String) -> fmi3Status =
        fmi3SetDebugLogging;
    let _: unsafe extern "C" fn(
        fmi3String,
        fmi3String,
        fmi3String,
        fmi3Boolean,
        fmi3Boolean,
        fmi3InstanceEnvironment,
        fmi3LogMessageCallback,
    ) -> Inst = fmi3InstantiateModelExchange;
    let _: unsafe extern "C" fn(
        fmi3String,
        fmi3String,
        fmi3String,
        fmi3Boolean,
        fmi3Boolean,
        fmi3Boolean,
        fmi3Boolean,
        Vrs,
        usize,
        fmi3InstanceEnvironment,
        fmi3LogMessageCallback,
        fmi3IntermediateUpdateCallback,
    ) -> Inst = fmi3InstantiateCoSimulation;
    let _: unsafe extern "C" fn(
        fmi3String,
        fmi3String,
        fmi3String,
        fmi3Boolean,
        fmi3Boolean,
        fmi3InstanceEnvironment,
        fmi3LogMessageCallback,
        fmi3ClockUpdateCallback,
        fmi3LockPreemptionCallback,
        fmi3UnlockPreemptionCallback,
    ) -> Inst = fmi3InstantiateScheduledExecution;
    let _: unsafe extern "C" fn(Inst) = fmi3FreeInstance;
    let _: unsafe extern "C" fn(
        Inst,
        fmi3Boolean,
        fmi3Float64,
        fmi3Float64,
        fmi3Boolean,
        fmi3Float64,
    ) -> fmi3Status = fmi3EnterInitializationMode;
    let lifecycle: [InstanceTYPE; 9] = [
        fmi3ExitInitializationMode,
        fmi3EnterEventMode,
        fmi3Terminate,
        fmi3Reset,
        fmi3EnterConfigurationMode,
        fmi3ExitConfigurationMode,
        fmi3EvaluateDiscreteStates,
        fmi3EnterContinuousTimeMode,
        fmi3EnterStepMode,
    ];
    assert_eq!(lifecycle.len(), 9);
    let _: GetTYPE<fmi3Float32> = fmi3GetFloat32;
    let _: GetTYPE<fmi3Float64> = fmi3GetFloat64;
    let _: GetTYPE<fmi3Int8> = fmi3GetInt8;
    let _: GetTYPE<fmi3UInt8> = fmi3GetUInt8;
    let _: GetTYPE<fmi3Int16> = fmi3GetInt16;
    let _: GetTYPE<fmi3UInt16> = fmi3GetUInt16;
    let _: GetTYPE<fmi3Int32> = fmi3GetInt32;
    let _: GetTYPE<fmi3UInt32> = fmi3GetUInt32;
    let _: GetTYPE<fmi3Int64> = fmi3GetInt64;
    let _: GetTYPE<fmi3UInt64> = fmi3GetUInt64;
    let _: GetTYPE<fmi3Boolean> = fmi3GetBoolean;
    let _: GetTYPE<fmi3String> = fmi3GetString;
    let _: unsafe extern "C" fn(
        Inst,
        Vrs,
        usize,
        *mut usize,
        *mut fmi3Binary,
        usize,
    ) -> fmi3Status = fmi3GetBinary;
    let _: unsafe extern "C" fn(Inst, Vrs, usize, *mut fmi3Clock) -> fmi3Status = fmi3GetClock;
    let _: SetTYPE<fmi3Float32> = fmi3SetFloat32;
    let _: SetTYPE<fmi3Float64> = fmi3SetFloat64;
    let _: SetTYPE<fmi3Int8> = fmi3SetInt8;
    let _: SetTYPE<fmi3UInt8> = fmi3SetUInt8;
    let _: SetTYPE<fmi3Int16> = fmi3SetInt16;
    let _: SetTYPE<fmi3UInt16> = fmi3SetUInt16;
    let _: SetTYPE<fmi3Int32> = fmi3SetInt32;
    let _: SetTYPE<fmi3UInt32> = fmi3SetUInt32;
    let _: SetTYPE<fmi3Int64> = fmi3SetInt64;
    let _: SetTYPE<fmi3UInt64> = fmi3SetUInt64;
    let _: SetTYPE<fmi3Boolean> = fmi3SetBoolean;
    let _: SetTYPE<fmi3String> = fmi3SetString;
    let _: unsafe extern "C" fn(
        Inst,
        Vrs,
        usize,
        *const usize,
        *const fmi3Binary,
        usize,
    ) -> fmi3Status = fmi3SetBinary;
    let _: unsafe extern "C" fn(Inst, Vrs, usize, *const fmi3Clock) -> fmi3Status = fmi3SetClock;
    let _: unsafe extern "C" fn(Inst, fmi3ValueReference, *mut usize) -> fmi3Status =
        fmi3GetNumberOfVariableDependencies;
    let _: unsafe extern "C" fn(
        Inst,
        fmi3ValueReference,
        *mut usize,
        *mut fmi3ValueReference,
        *mut usize,
        *mut fmi3DependencyKind,
        usize,
    ) -> fmi3Status = fmi3GetVariableDependencies;
    let _: unsafe extern "C" fn(Inst, *mut fmi3FMUState) -> fmi3Status = fmi3GetFMUState;
    let _: unsafe extern "C" fn(Inst, fmi3FMUState) -> fmi3Status = fmi3SetFMUState;
    let _: unsafe extern "C" fn(Inst, *mut fmi3FMUState) -> fmi3Status = fmi3FreeFMUState;
    let _: unsafe extern "C" fn(Inst, fmi3FMUState, *mut usize) -> fmi3Status =
        fmi3SerializedFMUStateSize;
    let _: unsafe extern "C" fn(Inst, fmi3FMUState, *mut fmi3Byte, usize) -> fmi3Status =
        fmi3SerializeFMUState;
    let _: unsafe extern "C" fn(Inst, *const fmi3Byte, usize, *mut fmi3FMUState) -> fmi3Status =
        fmi3DeserializeFMUState;
    let _: DerivativeTYPE = fmi3GetDirectionalDerivative;
    let _: DerivativeTYPE = fmi3GetAdjointDerivative;
    let _: unsafe extern "C" fn(
        Inst,
        Vrs,
        usize,
        *mut fmi3Float64,
        *mut fmi3IntervalQualifier,
    ) -> fmi3Status = fmi3GetIntervalDecimal;
    let _: unsafe extern "C" fn(
        Inst,
        Vrs,
        usize,
        *mut fmi3UInt64,
        *mut fmi3UInt64,
        *mut fmi3IntervalQualifier,
    ) -> fmi3Status = fmi3GetIntervalFraction;
    let _: unsafe extern "C" fn(Inst, Vrs, usize, *mut fmi3Float64) -> fmi3Status =
        fmi3GetShiftDecimal;
    let _: unsafe extern "C" fn(Inst, Vrs, usize, *mut fmi3UInt64, *mut fmi3UInt64) -> fmi3Status =
        fmi3GetShiftFraction;
    let _: unsafe extern "C" fn(Inst, Vrs, usize, *const fmi3Float64) -> fmi3Status =
        fmi3SetIntervalDecimal;
    let _: unsafe extern "C" fn(
        Inst,
        Vrs,
        usize,
        *const fmi3UInt64,
        *const fmi3UInt64,
    ) -> fmi3Status = fmi3SetIntervalFraction;
    let _: unsafe extern "C" fn(Inst, Vrs, usize, *const fmi3Float64) -> fmi3Status =
        fmi3SetShiftDecimal;
    let _: unsafe extern "C" fn(
        Inst,
        Vrs,
        usize,
        *const fmi3UInt64,
        *const fmi3UInt64,
    ) -> fmi3Status = fmi3SetShiftFraction;
    let _: unsafe extern "C" fn(
        Inst,
        *mut fmi3Boolean,
        *mut fmi3Boolean,
        *mut fmi3Boolean,
        *mut fmi3Boolean,
        *mut fmi3Boolean,
        *mut fmi3Float64,
    ) -> fmi3Status = fmi3UpdateDiscreteStates;
    let _: unsafe extern "C" fn(
        Inst,
        fmi3Boolean,
        *mut fmi3Boolean,
        *mut fmi3Boolean,
    ) -> fmi3Status = fmi3CompletedIntegratorStep;
    let _: unsafe extern "C" fn(Inst, fmi3Float64) -> fmi3Status = fmi3SetTime;
    let _: unsafe extern "C" fn(Inst, *const fmi3Float64, usize) -> fmi3Status =
        fmi3SetContinuousStates;
    let arrays: [ArrayTYPE; 4] = [
        fmi3GetContinuousStateDerivatives,
        fmi3GetEventIndicators,
        fmi3GetContinuousStates,
        fmi3GetNominalsOfContinuousStates,
    ];
    assert_eq!(arrays.len(), 4);
    let _: unsafe extern "C" fn(Inst, *mut usize) -> fmi3Status = fmi3GetNumberOfEventIndicators;
    let _: unsafe extern "C" fn(Inst, *mut usize) -> fmi3Status = fmi3GetNumberOfContinuousStates;
    let _: unsafe extern "C" fn(
        Inst,
        Vrs,
        usize,
        *const fmi3Int32,
        *mut fmi3Float64,
        usize,
    ) -> fmi3Status = fmi3GetOutputDerivatives;
    let _: unsafe extern "C" fn(
        Inst,
        fmi3Float64,
        fmi3Float64,
        fmi3Boolean,
        *mut fmi3Boolean,
        *mut fmi3Boolean,
        *mut fmi3Boolean,
        *mut fmi3Float64,
    ) -> fmi3Status = fmi3DoStep;
    let _: unsafe extern "C" fn(Inst, fmi3ValueReference, fmi3Float64) -> fmi3Status =
        fmi3ActivateModelPartition;
    // The C enums and bool have the sizes of the C ABI.
    assert_eq!(
        std::mem::size_of::<fmi3Status>(),
        std::mem::size_of::<c_int>()
    );
    assert_eq!(std::mem::size_of::<fmi3Boolean>(), 1);
    assert_eq!(
        std::mem::size_of::<fmi3LogMessageCallback>(),
        std::mem::size_of::<usize>()
    );
    assert_eq!(
        (fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal),
        (0, 1, 2, 3, 4)
    );
    assert_eq!((fmi3Independent, fmi3Dependent), (0, 5));
    assert_eq!((fmi3IntervalNotYetKnown, fmi3IntervalChanged), (0, 2));
}

#[test]
fn the_mask_table_follows_the_standard_where_it_matters() {
    assert_eq!(allowed(Api::InstantiateCoSimulation), START);
    assert_eq!(allowed(Api::DoStep), STEP);
    assert_eq!(allowed(Api::EnterInitializationMode), INSTANTIATED);
    assert_eq!(allowed(Api::ExitInitializationMode), INIT);
    assert_eq!(allowed(Api::EnterConfigurationMode), INSTANTIATED | STEP);
    assert_eq!(
        allowed(Api::ExitConfigurationMode),
        CONFIGURATION | RECONFIGURATION
    );
    assert_eq!(
        allowed(Api::Get(Type::Float64)) & INSTANTIATED,
        0,
        "no reads before initialization"
    );
    assert_eq!(
        allowed(Api::Get(Type::Int32)) & (CONFIGURATION | RECONFIGURATION),
        0
    );
    assert_eq!(allowed(Api::Set(Type::Boolean)) & TERMINATED, 0);
    assert_eq!(
        allowed(Api::Terminate) & INIT,
        0,
        "Terminate only from the Initialized states"
    );
    for api in [Api::FreeInstance, Api::Reset] {
        assert_eq!(allowed(api), LIVE, "{api}: every state but StartAndEnd");
    }
    assert_ne!(
        allowed(Api::SetFMUState) & TERMINATED,
        0,
        "roll back after an error"
    );
    assert_eq!(
        allowed(Api::GetFMUState) & (CONFIGURATION | RECONFIGURATION),
        0
    );
    for state in [
        State::StepInProgress,
        State::StepFailed,
        State::StepCanceled,
        State::EventMode,
    ] {
        assert_eq!(
            LIVE & state.bit(),
            0,
            "{state:?} is never entered in FMI 3.0 CS here"
        );
    }
    assert_eq!(Api::Get(Type::UInt16).to_string(), "fmi3GetUInt16");
    assert_eq!(Api::Set(Type::Clock).to_string(), "fmi3SetClock");
    assert_eq!(Fmi3::state_name(State::StepComplete), "StepMode");
}

#[test]
fn a_panic_never_crosses_the_abi_and_is_fatal() {
    let log = log();
    let c = initialized(log, None);
    let inst = unsafe { instance(c) }.expect("live");
    let status = super::run(inst, Api::DoStep, |_| panic!("boom"));
    assert_eq!(status, fmi3Fatal);
    logged(log, "4 logStatusError fmi3DoStep: internal error: boom");
    assert_eq!(
        state(c),
        State::StartAndEnd,
        "Fatal escalates to StartAndEnd"
    );
    unsafe {
        assert_eq!(
            do_step(c, 0.0, 0.001).status,
            fmi3Error,
            "nothing is allowed after Fatal"
        );
        assert_eq!(fmi3Reset(c), fmi3Error);
        fmi3FreeInstance(c);
        assert!(
            instance(c).is_some(),
            "not even fmi3FreeInstance (the standard)"
        );
    }
}

// ------------------------------------------------------------------------------------------
// Random call sequences: whatever an importer calls, with whatever arguments (within the
// sizes of the buffers it passes), nothing crashes, every status is a status, and an instance
// is only ever in a state of the FMI 3.0 table.
// ------------------------------------------------------------------------------------------

/// xorshift64*: deterministic, seeded.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    /// True with probability `percent` %.
    fn chance(&mut self, percent: u64) -> bool {
        self.next() % 100 < percent
    }

    fn pick<T: Copy>(&mut self, xs: &[T]) -> T {
        xs[self.below(xs.len())]
    }
}

/// Counts log messages (storing 20 000 sequences' worth would only cost memory).
unsafe extern "C" fn count(
    env: fmi3InstanceEnvironment,
    status: fmi3Status,
    c: fmi3String,
    m: fmi3String,
) {
    assert!((0..=4).contains(&status) && !c.is_null() && !m.is_null());
    (*(env as *const std::sync::atomic::AtomicUsize))
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
}

/// Memory that is no instance and no FMU state: the registries must refuse it unread.
static GARBAGE: [u64; 64] = [0xdead_beef; 64];

const F64S: [f64; 14] = [
    0.0,
    0.001,
    -0.001,
    0.5,
    1.0,
    -1.0,
    2.5,
    20.0,
    0.1,
    -3.0,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    1e3,
];
const I32S: [i32; 9] = [0, 1, 2, 3, -1, 7, 100, i32::MAX, i32::MIN];
const STEPS: [f64; 10] = [
    0.001,
    0.001,
    0.0005,
    0.0025,
    0.002,
    1e-9,
    0.0,
    -0.001,
    f64::NAN,
    f64::INFINITY,
];

struct Fuzz {
    rng: Rng,
    messages: &'static std::sync::atomic::AtomicUsize,
    slots: [fmi3Instance; 4],
    /// A state each slot's instance stored in Step Mode, to come back to after an error.
    home: [fmi3FMUState; 4],
    /// Successful fmi3ExitInitializationMode calls (each builds a controller: the cost).
    builds: usize,
    stale: Vec<fmi3Instance>,
    states: Vec<fmi3FMUState>,
    blobs: Vec<Vec<u8>>,
    strings: Vec<CString>,
    token: CString,
    resources: CString,
    /// How often each status came back.
    statuses: [usize; 5],
    calls: usize,
}

impl Fuzz {
    fn new(seed: u64) -> Fuzz {
        let urdf = crate::tests::resources()
            .canonicalize()
            .unwrap()
            .join("panda.urdf");
        let strings = [
            "panda.urdf",
            "",
            "missing.urdf",
            urdf.to_str().unwrap(),
            "logEvents",
            "logStatusError",
            "logNope",
        ]
        .iter()
        .map(|s| CString::new(*s).unwrap())
        .collect();
        Fuzz {
            rng: Rng(seed),
            messages: Box::leak(Box::new(std::sync::atomic::AtomicUsize::new(0))),
            slots: [null_mut(); 4],
            home: [null_mut(); 4],
            builds: 0,
            stale: Vec::new(),
            states: Vec::new(),
            blobs: Vec::new(),
            strings,
            token: token(),
            resources: resource_path(),
            statuses: [0; 5],
            calls: 0,
        }
    }

    fn status(&mut self, s: fmi3Status) {
        assert!((0..=4).contains(&s), "status {s}");
        self.statuses[s as usize] += 1;
        self.calls += 1;
    }

    fn remember<T: PartialEq>(pool: &mut Vec<T>, x: T, cap: usize) {
        if !pool.contains(&x) {
            if pool.len() == cap {
                pool.remove(0);
            }
            pool.push(x);
        }
    }

    /// Mostly the slot's instance; sometimes NULL, a freed one or memory that is none.
    fn instance(&mut self, slot: usize) -> fmi3Instance {
        match self.rng.below(100) {
            0..=3 => null_mut(),
            4..=7 if !self.stale.is_empty() => self.rng.pick(&self.stale),
            8..=10 => GARBAGE.as_ptr().wrapping_add(self.rng.below(8)) as fmi3Instance,
            _ => self.slots[slot],
        }
    }

    fn string(&mut self) -> fmi3String {
        match self.rng.below(10) {
            0 => null(),
            1 => [0xffu8, 0xfe, 0].as_ptr().cast(),
            _ => self
                .rng
                .pick(&self.strings.iter().map(|s| s.as_ptr()).collect::<Vec<_>>()),
        }
    }

    fn fmu_state(&mut self) -> fmi3FMUState {
        match self.rng.below(10) {
            0 => null_mut(),
            1 => GARBAGE.as_ptr() as fmi3FMUState,
            _ if self.states.is_empty() => null_mut(),
            _ => self.rng.pick(&self.states),
        }
    }

    /// Value references (mostly valid ones), their count, the count of values, and whether the
    /// arrays are passed as NULL.
    fn vrs(&mut self, buf: &mut [u32; 8]) -> (usize, usize, bool) {
        for r in buf.iter_mut() {
            *r = match self.rng.below(20) {
                0 => u32::MAX,
                1 => COUNT + self.rng.below(3) as u32,
                _ => self.rng.below(COUNT as usize) as u32,
            };
        }
        let n = self.rng.pick(&[0, 1, 1, 1, 2, 3, 8]);
        let n_values = if self.rng.chance(8) {
            self.rng.below(9)
        } else {
            n
        };
        (n, n_values, self.rng.chance(4))
    }

    fn instantiate(&mut self) -> fmi3Instance {
        let good = self.rng.chance(85);
        let name = if good || self.rng.chance(50) {
            c"fuzz".as_ptr()
        } else {
            self.string()
        };
        let token = if good || self.rng.chance(50) {
            self.token.as_ptr()
        } else {
            self.string()
        };
        let resources = match self.rng.below(10) {
            0 => null(),
            1 if !good => self.string(),
            _ => self.resources.as_ptr(),
        };
        let event_mode = !good && self.rng.chance(30);
        let logger: fmi3LogMessageCallback = if self.rng.chance(90) {
            Some(count)
        } else {
            None
        };
        let env = self.messages as *const _ as fmi3InstanceEnvironment;
        unsafe {
            match self.rng.below(20) {
                0 => {
                    fmi3InstantiateModelExchange(name, token, resources, false, false, env, logger)
                }
                1 => fmi3InstantiateScheduledExecution(
                    name, token, resources, false, false, env, logger, None, None, None,
                ),
                _ => fmi3InstantiateCoSimulation(
                    name,
                    token,
                    resources,
                    self.rng.chance(50),
                    self.rng.chance(30),
                    event_mode,
                    self.rng.chance(50),
                    null(),
                    0,
                    env,
                    logger,
                    None,
                ),
            }
        }
    }

    /// A new instance in `slot`.
    fn replace(&mut self, slot: usize) {
        Self::remember(&mut self.stale, self.slots[slot], 16);
        self.slots[slot] = self.instantiate();
        self.home[slot] = null_mut();
    }

    /// One call on the instance in `slot`: a guided one (what an importer would call next in
    /// that state, so that the sequences reach Step Mode and stay there) or a random one.
    unsafe fn call(&mut self, slot: usize) {
        let status = if self.rng.chance(45) {
            self.guided(slot)
        } else {
            self.random(slot)
        };
        self.status(status);
        if let Some(inst) = instance(self.slots[slot]) {
            assert_ne!(
                inst.state.bit() & (LIVE | START),
                0,
                "{:?} after a call",
                inst.state
            );
            assert!(inst.time().is_finite());
        }
    }

    /// Mostly in-range input values, sometimes bad ones (which discard the next step).
    unsafe fn set_input(&mut self, c: fmi3Instance) -> fmi3Status {
        let vr = 1 + self.rng.below(Vr::Preconfigure as usize) as u32;
        match Vr::from_u32(vr).map(|v| v.variable().kind) {
            Some(Kind::Real(_)) => {
                let x = if self.rng.chance(10) {
                    self.rng.pick(&F64S)
                } else {
                    self.rng.pick(&[0.0, 0.1, -0.1, 0.3])
                };
                fmi3SetFloat64(c, &vr, 1, &x, 1)
            }
            Some(Kind::Integer(_)) => fmi3SetInt32(c, &vr, 1, &self.rng.pick(&[0, 1, 2, 1, -1]), 1),
            _ => fmi3SetBoolean(c, &vr, 1, &self.rng.chance(50), 1),
        }
    }

    unsafe fn guided(&mut self, slot: usize) -> fmi3Status {
        let c = self.slots[slot];
        let Some(inst) = instance(c) else {
            return fmi3OK;
        };
        match inst.state {
            State::Instantiated | State::InitializationMode if self.rng.chance(20) => {
                self.set_input(c)
            }
            State::Instantiated => {
                fmi3EnterInitializationMode(c, false, 0.0, 0.0, self.rng.chance(30), 100.0)
            }
            State::InitializationMode => {
                let status = fmi3ExitInitializationMode(c);
                self.builds += usize::from(status == fmi3OK);
                status
            }
            State::StepComplete => match self.rng.below(10) {
                0..=4 => {
                    let (t, h) = (inst.time(), self.rng.pick(&[0.001, 0.001, 0.0005, 0.002]));
                    do_step(c, t, h).status
                }
                5..=7 => self.set_input(c),
                8 => fmi3GetFMUState(c, &mut self.home[slot]),
                _ => {
                    let mut tau = [0.0; 7];
                    let vr: Vec<u32> = (0..7).map(|k| Vr::Tau1 as u32 + k).collect();
                    fmi3GetFloat64(c, vr.as_ptr(), 7, tau.as_mut_ptr(), 7)
                }
            },
            // Back to a stored state (cheap: the controller is kept), or start over.
            State::Terminated if !self.home[slot].is_null() && self.rng.chance(95) => {
                let status = fmi3SetFMUState(c, self.home[slot]);
                if status != fmi3OK {
                    self.home[slot] = null_mut();
                }
                status
            }
            State::Terminated => fmi3Reset(c),
            State::ConfigurationMode | State::ReconfigurationMode => fmi3ExitConfigurationMode(c),
            State::StartAndEnd => fmi3OK,
            s => panic!("{s:?} is not an FMI 3.0 CS state"),
        }
    }

    /// A random call with random arguments on (mostly) the instance in `slot`.
    unsafe fn random(&mut self, slot: usize) -> fmi3Status {
        let c = self.instance(slot);
        let mut vr = [0u32; 8];
        let (n, n_values, null_arrays) = self.vrs(&mut vr);
        let vp = if null_arrays { null() } else { vr.as_ptr() };
        let mut f = [0.0f64; 8];
        let mut i = [0i32; 8];
        let mut b = [0u8; 8];
        let mut s = [null::<c_char>(); 8];
        for k in 0..8 {
            f[k] = self.rng.pick(&F64S);
            i[k] = self.rng.pick(&I32S);
            b[k] = self.rng.pick(&[0, 1, 1, 2, 255]);
            s[k] = self.string();
        }
        let (fp, ip, bp, sp) = if null_arrays {
            (null_mut(), null_mut(), null_mut(), null_mut())
        } else {
            (
                f.as_mut_ptr(),
                i.as_mut_ptr(),
                b.as_mut_ptr(),
                s.as_mut_ptr(),
            )
        };
        match self.rng.below(34) {
            0 => fmi3SetDebugLogging(c, self.rng.chance(50), n, sp),
            1 | 2 => {
                let start = self.rng.pick(&[0.0, 0.0, 0.0, 1.0, -1.0, f64::NAN]);
                let stop = self.rng.pick(&[1.0, 10.0, 0.002, 0.0, f64::NAN]);
                fmi3EnterInitializationMode(
                    c,
                    self.rng.chance(50),
                    1e-6,
                    start,
                    self.rng.chance(40),
                    stop,
                )
            }
            3 => {
                let status = fmi3ExitInitializationMode(c);
                self.builds += usize::from(status == fmi3OK);
                status
            }
            // Reset at half the weight of the others: each one costs a controller build.
            4 if self.rng.chance(50) => fmi3Reset(c),
            4 | 5 => fmi3Terminate(c),
            6 | 7 => fmi3GetFloat64(c, vp, n, fp, n_values),
            8 => fmi3GetInt32(c, vp, n, ip, n_values),
            9 => fmi3GetBoolean(c, vp, n, bp.cast(), n_values),
            10 => fmi3GetString(c, vp, n, sp, n_values),
            11 | 12 => fmi3SetFloat64(c, vp, n, fp, n_values),
            13 => fmi3SetInt32(c, vp, n, ip, n_values),
            // Bytes other than 0 and 1 included: the FMU reads them as bytes.
            14 => fmi3SetBoolean(c, vp, n, bp.cast::<bool>(), n_values),
            15 => fmi3SetString(c, vp, n, sp, n_values),
            16 => self.wrong_type(c, vp, n, n_values, fp),
            17 => {
                let mut count = 0;
                let out = if self.rng.chance(10) {
                    null_mut()
                } else {
                    &mut count
                };
                fmi3GetNumberOfVariableDependencies(c, vr[0], out)
            }
            18 => {
                let mut idx = [0usize; 4];
                let mut kinds = [0 as fmi3DependencyKind; 4];
                let k = self.rng.pick(&[0, 0, 1, 4]);
                fmi3GetVariableDependencies(
                    c,
                    vr[0],
                    idx.as_mut_ptr(),
                    vr.as_mut_ptr(),
                    idx.as_mut_ptr(),
                    kinds.as_mut_ptr(),
                    k,
                )
            }
            19 | 20 => {
                let mut state = if self.rng.chance(60) {
                    null_mut()
                } else {
                    self.fmu_state()
                };
                let slot = if self.rng.chance(5) {
                    null_mut()
                } else {
                    &mut state
                };
                let status = fmi3GetFMUState(c, slot);
                if status == fmi3OK {
                    Self::remember(&mut self.states, state, 16);
                }
                status
            }
            21 | 22 => fmi3SetFMUState(c, self.fmu_state()),
            23 => {
                let mut state = self.fmu_state();
                let slot = if self.rng.chance(5) {
                    null_mut()
                } else {
                    &mut state
                };
                fmi3FreeFMUState(c, slot)
            }
            24 => self.serialize(c),
            25 => self.deserialize(c),
            26 => fmi3EnterConfigurationMode(c),
            27 => fmi3ExitConfigurationMode(c),
            28..=31 => self.step(c),
            32 => self.unsupported(c, vp, n, fp),
            _ => {
                fmi3FreeInstance(c);
                if c == self.slots[slot] && instance(c).is_none() {
                    self.replace(slot);
                }
                fmi3OK
            }
        }
    }

    unsafe fn step(&mut self, c: fmi3Instance) -> fmi3Status {
        let t = match instance(c) {
            Some(inst) if self.rng.chance(85) => inst.time(),
            _ => self.rng.pick(&F64S),
        };
        let h = self.rng.pick(&STEPS);
        let (mut e, mut s, mut r, mut last) = (true, true, true, f64::NAN);
        let flag = |rng: &mut Rng, p: *mut bool| if rng.chance(3) { null_mut() } else { p };
        let (pe, ps, pr) = (
            flag(&mut self.rng, &mut e),
            flag(&mut self.rng, &mut s),
            flag(&mut self.rng, &mut r),
        );
        let pl = if self.rng.chance(3) {
            null_mut()
        } else {
            &mut last
        };
        let status = fmi3DoStep(c, t, h, self.rng.chance(50), pe, ps, pr, pl);
        if status == fmi3OK || status == fmi3Discard {
            assert_eq!((e, s, r), (false, false, false));
            assert!(last.is_finite());
        }
        status
    }

    unsafe fn serialize(&mut self, c: fmi3Instance) -> fmi3Status {
        let state = self.fmu_state();
        let mut size = 0usize;
        let status = fmi3SerializedFMUStateSize(
            c,
            state,
            if self.rng.chance(5) {
                null_mut()
            } else {
                &mut size
            },
        );
        if status != fmi3OK {
            return status;
        }
        self.status(status);
        let capacity = match self.rng.below(4) {
            0 => size.saturating_sub(1),
            1 => size + 10,
            _ => size,
        };
        let mut bytes = vec![0u8; capacity];
        let status = fmi3SerializeFMUState(c, state, bytes.as_mut_ptr(), capacity);
        if status == fmi3OK {
            Self::remember(&mut self.blobs, bytes, 4);
        }
        status
    }

    unsafe fn deserialize(&mut self, c: fmi3Instance) -> fmi3Status {
        let mut bytes = if self.blobs.is_empty() || self.rng.chance(20) {
            (0..self.rng.below(64))
                .map(|_| self.rng.next() as u8)
                .collect()
        } else {
            let k = self.rng.below(self.blobs.len());
            self.blobs[k].clone()
        };
        match self.rng.below(5) {
            0 if !bytes.is_empty() => {
                let k = self.rng.below(bytes.len());
                bytes[k] = self.rng.next() as u8;
            }
            1 => bytes.truncate(self.rng.below(bytes.len() + 1)),
            _ => {}
        }
        let mut state = if self.rng.chance(70) {
            null_mut()
        } else {
            self.fmu_state()
        };
        let buffer = if self.rng.chance(5) {
            null()
        } else {
            bytes.as_ptr()
        };
        let status = fmi3DeserializeFMUState(c, buffer, bytes.len(), &mut state);
        if status == fmi3OK {
            Self::remember(&mut self.states, state, 16);
        }
        status
    }

    unsafe fn wrong_type(
        &mut self,
        c: fmi3Instance,
        vp: Vrs,
        n: usize,
        nv: usize,
        fp: *mut f64,
    ) -> fmi3Status {
        // Every buffer is 8 doubles (64 bytes), enough for 8 values of any type; they are
        // never written anyway.
        let (m, k) = (fp.cast::<u8>(), fp.cast::<usize>());
        match self.rng.below(20) {
            0 => fmi3GetFloat32(c, vp, n, m.cast(), nv),
            1 => fmi3GetInt8(c, vp, n, m.cast(), nv),
            2 => fmi3GetUInt8(c, vp, n, m, nv),
            3 => fmi3GetInt16(c, vp, n, m.cast(), nv),
            4 => fmi3GetUInt16(c, vp, n, m.cast(), nv),
            5 => fmi3GetUInt32(c, vp, n, m.cast(), nv),
            6 => fmi3GetInt64(c, vp, n, m.cast(), nv),
            7 => fmi3GetUInt64(c, vp, n, m.cast(), nv),
            8 => fmi3GetBinary(c, vp, n, k, m.cast(), nv),
            9 => fmi3GetClock(c, vp, n, m.cast()),
            10 => fmi3SetFloat32(c, vp, n, m.cast(), nv),
            11 => fmi3SetInt8(c, vp, n, m.cast(), nv),
            12 => fmi3SetUInt8(c, vp, n, m, nv),
            13 => fmi3SetInt16(c, vp, n, m.cast(), nv),
            14 => fmi3SetUInt16(c, vp, n, m.cast(), nv),
            15 => fmi3SetUInt32(c, vp, n, m.cast(), nv),
            16 => fmi3SetInt64(c, vp, n, m.cast(), nv),
            17 => fmi3SetUInt64(c, vp, n, m.cast(), nv),
            18 => fmi3SetBinary(c, vp, n, k, m.cast(), nv),
            _ => fmi3SetClock(c, vp, n, m.cast()),
        }
    }

    unsafe fn unsupported(
        &mut self,
        c: fmi3Instance,
        vp: Vrs,
        n: usize,
        fp: *mut f64,
    ) -> fmi3Status {
        let (u, b) = (fp.cast::<u64>(), fp.cast::<bool>());
        match self.rng.below(16) {
            0 => fmi3EnterEventMode(c),
            1 => fmi3EnterStepMode(c),
            2 => fmi3EvaluateDiscreteStates(c),
            3 => fmi3UpdateDiscreteStates(c, b, b, b, b, b, fp),
            4 => fmi3GetIntervalDecimal(c, vp, n, fp, null_mut()),
            5 => fmi3SetIntervalFraction(c, vp, n, u, u),
            6 => fmi3GetShiftFraction(c, vp, n, u, u),
            7 => fmi3SetTime(c, 0.0),
            8 => fmi3GetContinuousStates(c, fp, n),
            9 => fmi3GetNumberOfContinuousStates(c, u.cast()),
            10 => fmi3CompletedIntegratorStep(c, false, b, b),
            11 => fmi3ActivateModelPartition(c, 0, 0.0),
            12 => fmi3GetDirectionalDerivative(c, vp, n, vp, n, fp, n, fp, n),
            13 => fmi3GetAdjointDerivative(c, vp, n, vp, n, fp, n, fp, n),
            14 => fmi3GetOutputDerivatives(c, vp, n, null(), fp, n),
            _ => fmi3EnterContinuousTimeMode(c),
        }
    }
}

#[test]
fn random_call_sequences_never_crash_and_only_return_statuses() {
    const SEQUENCES: usize = 20_000;
    let mut fuzz = Fuzz::new(0x5eed_1234_abcd_0001);
    for k in 0..fuzz.slots.len() {
        fuzz.replace(k);
    }
    let mut fatal = 0;
    for _ in 0..SEQUENCES {
        let slot = fuzz.rng.below(fuzz.slots.len());
        // Now and then a new instance (with random arguments: it may not come to be).
        let c = fuzz.slots[slot];
        let dead = match unsafe { instance(c) } {
            None => true,
            Some(inst) => inst.state == State::StartAndEnd,
        };
        if dead || fuzz.rng.chance(1) {
            if dead && !c.is_null() && unsafe { instance(c) }.is_some() {
                fatal += 1;
            }
            unsafe { fmi3FreeInstance(c) };
            fuzz.replace(slot);
        }
        for _ in 0..1 + fuzz.rng.below(12) {
            unsafe { fuzz.call(slot) };
        }
    }
    for c in fuzz.slots {
        unsafe { fmi3FreeInstance(c) };
    }
    let s = fuzz.statuses;
    eprintln!(
        "{} calls: {} OK, {} Warning, {} Discard, {} Error, {} Fatal; {} messages, {} controllers built",
        fuzz.calls, s[0], s[1], s[2], s[3], s[4],
        fuzz.messages.load(std::sync::atomic::Ordering::Relaxed), fuzz.builds
    );
    assert_eq!(
        s[4], 0,
        "no panic inside the FMU ({fatal} instances ended Fatal)"
    );
    // The sequences reached every kind of outcome, deep states included.
    assert!(
        s[0] > SEQUENCES && s[3] > SEQUENCES / 2 && s[2] > 0,
        "{s:?}"
    );
}

/// What the re-entrant logger saw: the instance it calls back into, and the statuses.
struct Reentry {
    instance: std::sync::atomic::AtomicPtr<c_void>,
    statuses: Mutex<Vec<fmi3Status>>,
}

/// A logger that calls back into the instance that logs (FMI forbids it; a careless importer
/// does it anyway): a read, a step and a free, each of which must be refused untouched.
unsafe extern "C" fn reenter(
    env: fmi3InstanceEnvironment,
    _status: fmi3Status,
    _category: fmi3String,
    _message: fmi3String,
) {
    let r = &*(env as *const Reentry);
    let c = r.instance.load(std::sync::atomic::Ordering::SeqCst);
    if c.is_null() {
        return;
    }
    let vr = [Vr::Time as fmi3ValueReference];
    let mut t = [f64::NAN];
    let (mut a, mut b, mut d, mut last) = (false, false, false, 0.0);
    let statuses = [
        fmi3GetFloat64(c, vr.as_ptr(), 1, t.as_mut_ptr(), 1),
        fmi3DoStep(c, 0.0, 1e-3, true, &mut a, &mut b, &mut d, &mut last),
    ];
    fmi3FreeInstance(c);
    r.statuses.lock().unwrap().extend(statuses);
}

#[test]
fn a_logger_that_calls_back_into_the_instance_is_refused() {
    let r: &'static Reentry = Box::leak(Box::new(Reentry {
        instance: std::sync::atomic::AtomicPtr::new(null_mut()),
        statuses: Mutex::new(Vec::new()),
    }));
    let (t, res) = (token(), resource_path());
    let c = unsafe {
        fmi3InstantiateCoSimulation(
            c"reentrant".as_ptr(),
            t.as_ptr(),
            res.as_ptr(),
            false,
            true,
            false,
            false,
            null(),
            0,
            r as *const Reentry as fmi3InstanceEnvironment,
            Some(reenter),
            None,
        )
    };
    assert!(!c.is_null());
    assert_eq!(enter_initialization(c, None), fmi3OK);
    assert_eq!(unsafe { fmi3ExitInitializationMode(c) }, fmi3OK);
    r.instance.store(c, std::sync::atomic::Ordering::SeqCst);
    // An unknown value reference: the FMU logs an error, and the logger calls back.
    let bad = [COUNT];
    let v = [0.0];
    assert_eq!(
        unsafe { fmi3SetFloat64(c, bad.as_ptr(), 1, v.as_ptr(), 1) },
        fmi3Error
    );
    assert_eq!(*r.statuses.lock().unwrap(), vec![fmi3Error, fmi3Error]);
    r.instance
        .store(null_mut(), std::sync::atomic::Ordering::SeqCst);
    // The instance survived the nested free and is usable: reset, initialize, step, free.
    assert_eq!(unsafe { fmi3Reset(c) }, fmi3OK);
    assert_eq!(enter_initialization(c, None), fmi3OK);
    assert_eq!(unsafe { fmi3ExitInitializationMode(c) }, fmi3OK);
    let (mut a, mut b, mut d, mut last) = (false, false, false, 0.0);
    assert_eq!(
        unsafe { fmi3DoStep(c, 0.0, 1e-3, true, &mut a, &mut b, &mut d, &mut last) },
        fmi3OK
    );
    unsafe { fmi3FreeInstance(c) };
}

/// Issue 9, item 6 (FMI 3.0 §2.3.3): in Initialization Mode the outputs are calculated at the
/// inputs set so far, τ = g(q); an FMU state taken there restores that too.
#[test]
fn outputs_in_initialization_mode_are_gravity_compensation_at_the_inputs() {
    use crate::fmi2::tests::{gravity, OTHER_Q};
    let log = log();
    let c = instantiate(log);
    let tau = |c| {
        std::array::from_fn::<f64, 7, _>(|i| {
            get_f64(c, Vr::from_u32(Vr::Tau1 as u32 + i as u32).unwrap())
        })
    };
    let near = |a: [f64; 7], b: [f64; 7]| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12);
    assert_eq!(enter_initialization(c, None), fmi3OK);
    assert!(near(tau(c), gravity(&crate::variables::READY_POSE)));
    unsafe {
        let mut s: fmi3FMUState = null_mut();
        assert_eq!(fmi3GetFMUState(c, &mut s), fmi3OK);
        let vrs: Vec<u32> = (0..7).map(|i| Vr::Q1 as u32 + i).collect();
        assert_eq!(
            fmi3SetFloat64(c, vrs.as_ptr(), 7, OTHER_Q.as_ptr(), 7),
            fmi3OK
        );
        assert!(
            near(tau(c), gravity(&OTHER_Q)),
            "after setting q: {:?}",
            tau(c)
        );
        assert_eq!(fmi3SetFMUState(c, s), fmi3OK);
        assert!(
            near(tau(c), gravity(&crate::variables::READY_POSE)),
            "restored"
        );
        assert_eq!(
            fmi3SetFloat64(c, vrs.as_ptr(), 7, OTHER_Q.as_ptr(), 7),
            fmi3OK
        );
        assert_eq!(fmi3ExitInitializationMode(c), fmi3OK);
        assert!(near(tau(c), gravity(&OTHER_Q)), "after initialization");
        fmi3FreeInstance(c);
    }
}

/// Issue 9, item 9: with logging off the logger was still called for every Discard and Error
/// (FMI 3 says it is not called then), and a discarded step was logged as `logStatusError`.
#[test]
fn logging_off_calls_no_logger_and_discards_go_to_log_status_discard() {
    let log = log();
    let (t, r) = (token(), resource_path());
    let c = unsafe {
        fmi3InstantiateCoSimulation(
            c"quiet".as_ptr(),
            t.as_ptr(),
            r.as_ptr(),
            false,
            false,
            false,
            false,
            null(),
            0,
            env(log),
            Some(record),
            None,
        )
    };
    assert!(!c.is_null());
    assert_eq!(enter_initialization(c, None), fmi3OK);
    assert_eq!(unsafe { fmi3ExitInitializationMode(c) }, fmi3OK);
    assert_eq!(set_f64(c, Vr::Dq4, f64::NAN), fmi3OK);
    assert_eq!(do_step(c, 0.0, 0.001).status, fmi3Discard);
    let bad = [c"logNope".as_ptr()];
    assert_eq!(
        unsafe { fmi3SetDebugLogging(c, false, 1, bad.as_ptr()) },
        fmi3Error
    );
    assert!(
        log.0.lock().unwrap().is_empty(),
        "{:?}",
        log.0.lock().unwrap()
    );
    // On again: the same discard is logged, under logStatusDiscard.
    let mut s: fmi3FMUState = null_mut();
    let c2 = initialized(log, None);
    unsafe {
        assert_eq!(fmi3GetFMUState(c2, &mut s), fmi3OK);
        let all = crate::abi::CATEGORIES.map(|c| CString::new(c).unwrap());
        let ptrs = all.each_ref().map(|c| c.as_ptr());
        assert_eq!(
            fmi3SetDebugLogging(c2, true, ptrs.len(), ptrs.as_ptr()),
            fmi3OK
        );
        assert_eq!(set_f64(c2, Vr::Dq4, f64::NAN), fmi3OK);
        assert_eq!(do_step(c2, 0.0, 0.001).status, fmi3Discard);
        logged(
            log,
            "2 logStatusDiscard fmi3DoStep: input dq[4] is not finite",
        );
        assert!(!log
            .0
            .lock()
            .unwrap()
            .iter()
            .any(|m| m.starts_with("2 logStatusError")));
        fmi3FreeFMUState(c2, &mut s);
        fmi3FreeInstance(c2);
        fmi3FreeInstance(c);
    }
}
