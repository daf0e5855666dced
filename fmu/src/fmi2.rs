//! The FMI 2.0 Co-Simulation C ABI, hand-written (DESIGN.md, FMI: no bindgen, no `fmi-sys`).
//!
//! Only glue (STYLE.md item 11): pointer checks, conversion to Rust types, one call into
//! [`crate::instance`]. Every entry point taking a component runs the one guard of the shared
//! glue (`abi.rs`, which `fmi3.rs` uses too): NULL and liveness check (a registry of live
//! instances makes a double `fmi2FreeInstance` or a stale pointer an error, not undefined
//! behaviour), then the state mask of [`allowed`] (the FMI 2.0 CS call table), then
//! `catch_unwind` so that no panic crosses the ABI. Status escalation is
//! [`Instance::escalate`]: Error → `Terminated`, Fatal → `StartAndEnd`.
//!
//! Every function of `fmi2Functions.h` is exported. Those this FMU does not support (Model
//! Exchange, derivatives, asynchronous steps) return `fmi2Error` and log why.
//!
//! Messages go to the importer's logger with the format `"%s"` and the message as its argument,
//! so a `%` in a message is never read as a conversion.
#![allow(non_camel_case_types, non_snake_case, non_upper_case_globals)]
// Every entry point has the same safety contract, the FMI 2.0 standard's: pointers are NULL or
// valid for the sizes passed, strings are NUL-terminated, a component is one fmi2Instantiate
// returned.
#![allow(clippy::missing_safety_doc)]

use crate::abi::{self, cstring, out, slice, slice_mut, string, unsupported, Face, Setup};
use crate::instance::{Instance, Logger, Problem, State, StateMask, Status};
use std::ffi::{c_char, c_int, c_uint, c_void};
use std::fmt;

// ------------------------------------------------------------------------------------------
// The state machine: which call is allowed in which state (FMI 2.0, section 4.2.4 call table
// for Co-Simulation; the FMI "error" state is `Terminated` here, "fatal" is `StartAndEnd`).
// ------------------------------------------------------------------------------------------

/// The entry points, for the mask table and messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Api {
    /// fmi2GetTypesPlatform
    GetTypesPlatform,
    /// fmi2GetVersion
    GetVersion,
    /// fmi2SetDebugLogging
    SetDebugLogging,
    /// fmi2Instantiate
    Instantiate,
    /// fmi2FreeInstance
    FreeInstance,
    /// fmi2SetupExperiment
    SetupExperiment,
    /// fmi2EnterInitializationMode
    EnterInitializationMode,
    /// fmi2ExitInitializationMode
    ExitInitializationMode,
    /// fmi2Terminate
    Terminate,
    /// fmi2Reset
    Reset,
    /// fmi2GetReal
    GetReal,
    /// fmi2GetInteger
    GetInteger,
    /// fmi2GetBoolean
    GetBoolean,
    /// fmi2GetString
    GetString,
    /// fmi2SetReal
    SetReal,
    /// fmi2SetInteger
    SetInteger,
    /// fmi2SetBoolean
    SetBoolean,
    /// fmi2SetString
    SetString,
    /// fmi2GetFMUstate
    GetFMUstate,
    /// fmi2SetFMUstate
    SetFMUstate,
    /// fmi2FreeFMUstate
    FreeFMUstate,
    /// fmi2SerializedFMUstateSize
    SerializedFMUstateSize,
    /// fmi2SerializeFMUstate
    SerializeFMUstate,
    /// fmi2DeSerializeFMUstate
    DeSerializeFMUstate,
    /// fmi2GetDirectionalDerivative
    GetDirectionalDerivative,
    /// fmi2SetRealInputDerivatives
    SetRealInputDerivatives,
    /// fmi2GetRealOutputDerivatives
    GetRealOutputDerivatives,
    /// fmi2DoStep
    DoStep,
    /// fmi2CancelStep
    CancelStep,
    /// fmi2GetStatus
    GetStatus,
    /// fmi2GetRealStatus
    GetRealStatus,
    /// fmi2GetIntegerStatus
    GetIntegerStatus,
    /// fmi2GetBooleanStatus
    GetBooleanStatus,
    /// fmi2GetStringStatus
    GetStringStatus,
    /// Any Model Exchange function (the name is passed separately).
    ModelExchange(&'static str),
}

impl Api {
    /// The C name.
    pub fn name(self) -> &'static str {
        use Api::*;
        match self {
            GetTypesPlatform => "fmi2GetTypesPlatform",
            GetVersion => "fmi2GetVersion",
            SetDebugLogging => "fmi2SetDebugLogging",
            Instantiate => "fmi2Instantiate",
            FreeInstance => "fmi2FreeInstance",
            SetupExperiment => "fmi2SetupExperiment",
            EnterInitializationMode => "fmi2EnterInitializationMode",
            ExitInitializationMode => "fmi2ExitInitializationMode",
            Terminate => "fmi2Terminate",
            Reset => "fmi2Reset",
            GetReal => "fmi2GetReal",
            GetInteger => "fmi2GetInteger",
            GetBoolean => "fmi2GetBoolean",
            GetString => "fmi2GetString",
            SetReal => "fmi2SetReal",
            SetInteger => "fmi2SetInteger",
            SetBoolean => "fmi2SetBoolean",
            SetString => "fmi2SetString",
            GetFMUstate => "fmi2GetFMUstate",
            SetFMUstate => "fmi2SetFMUstate",
            FreeFMUstate => "fmi2FreeFMUstate",
            SerializedFMUstateSize => "fmi2SerializedFMUstateSize",
            SerializeFMUstate => "fmi2SerializeFMUstate",
            DeSerializeFMUstate => "fmi2DeSerializeFMUstate",
            GetDirectionalDerivative => "fmi2GetDirectionalDerivative",
            SetRealInputDerivatives => "fmi2SetRealInputDerivatives",
            GetRealOutputDerivatives => "fmi2GetRealOutputDerivatives",
            DoStep => "fmi2DoStep",
            CancelStep => "fmi2CancelStep",
            GetStatus => "fmi2GetStatus",
            GetRealStatus => "fmi2GetRealStatus",
            GetIntegerStatus => "fmi2GetIntegerStatus",
            GetBooleanStatus => "fmi2GetBooleanStatus",
            GetStringStatus => "fmi2GetStringStatus",
            ModelExchange(name) => name,
        }
    }
}

const START: StateMask = State::StartAndEnd.bit();
const INSTANTIATED: StateMask = State::Instantiated.bit();
const INIT: StateMask = State::InitializationMode.bit();
const STEP_COMPLETE: StateMask = State::StepComplete.bit();
const STEP_IN_PROGRESS: StateMask = State::StepInProgress.bit();
const STEP_FAILED: StateMask = State::StepFailed.bit();
const STEP_CANCELED: StateMask = State::StepCanceled.bit();
const TERMINATED: StateMask = State::Terminated.bit();
const ANY_BUT_START: StateMask = INSTANTIATED
    | INIT
    | STEP_COMPLETE
    | STEP_IN_PROGRESS
    | STEP_FAILED
    | STEP_CANCELED
    | TERMINATED;
const LIVE_STATES: StateMask =
    INSTANTIATED | INIT | STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | TERMINATED;
const READABLE: StateMask = INIT | STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | TERMINATED;

/// The states in which `api` may be called.
pub const fn allowed(api: Api) -> StateMask {
    use Api::*;
    match api {
        GetTypesPlatform | GetVersion => START | ANY_BUT_START,
        SetDebugLogging => ANY_BUT_START,
        Instantiate => START,
        FreeInstance | Reset => LIVE_STATES,
        GetFMUstate | SetFMUstate | FreeFMUstate => LIVE_STATES,
        SerializedFMUstateSize | SerializeFMUstate | DeSerializeFMUstate => LIVE_STATES,
        SetupExperiment | EnterInitializationMode => INSTANTIATED,
        ExitInitializationMode => INIT,
        Terminate => STEP_COMPLETE | STEP_FAILED,
        GetReal | GetInteger | GetBoolean | GetString | GetDirectionalDerivative => READABLE,
        SetReal | SetInteger | SetBoolean | SetString => INSTANTIATED | INIT | STEP_COMPLETE,
        SetRealInputDerivatives => INSTANTIATED | INIT | STEP_COMPLETE,
        GetRealOutputDerivatives => STEP_COMPLETE | STEP_FAILED | STEP_CANCELED | TERMINATED,
        DoStep => STEP_COMPLETE,
        CancelStep => STEP_IN_PROGRESS,
        GetStatus | GetRealStatus | GetIntegerStatus | GetBooleanStatus | GetStringStatus => {
            STEP_COMPLETE | STEP_IN_PROGRESS | STEP_FAILED | TERMINATED
        }
        // Allowed everywhere so the caller learns the real reason: not supported.
        ModelExchange(_) => ANY_BUT_START,
    }
}

// ------------------------------------------------------------------------------------------
// fmi2TypesPlatform.h and fmi2FunctionTypes.h
// ------------------------------------------------------------------------------------------

/// An instance.
pub type fmi2Component = *mut c_void;
/// The importer's pointer passed back to its callbacks.
pub type fmi2ComponentEnvironment = *mut c_void;
/// A stored FMU state.
pub type fmi2FMUstate = *mut c_void;
/// Value reference.
pub type fmi2ValueReference = c_uint;
/// Real.
pub type fmi2Real = f64;
/// Integer.
pub type fmi2Integer = c_int;
/// Boolean (0 false, otherwise true).
pub type fmi2Boolean = c_int;
/// Character.
pub type fmi2Char = c_char;
/// NUL-terminated string.
pub type fmi2String = *const fmi2Char;
/// Byte of a serialized FMU state.
pub type fmi2Byte = c_char;
/// Status.
pub type fmi2Status = c_int;
/// fmi2OK
pub const fmi2OK: fmi2Status = 0;
/// fmi2Warning
pub const fmi2Warning: fmi2Status = 1;
/// fmi2Discard
pub const fmi2Discard: fmi2Status = 2;
/// fmi2Error
pub const fmi2Error: fmi2Status = 3;
/// fmi2Fatal
pub const fmi2Fatal: fmi2Status = 4;
/// fmi2Pending
pub const fmi2Pending: fmi2Status = 5;
/// FMU kind.
pub type fmi2Type = c_int;
/// fmi2ModelExchange
pub const fmi2ModelExchange: fmi2Type = 0;
/// fmi2CoSimulation
pub const fmi2CoSimulation: fmi2Type = 1;
/// Status kinds of fmi2Get*Status.
pub type fmi2StatusKind = c_int;
/// fmi2DoStepStatus
pub const fmi2DoStepStatus: fmi2StatusKind = 0;
/// fmi2PendingStatus
pub const fmi2PendingStatus: fmi2StatusKind = 1;
/// fmi2LastSuccessfulTime
pub const fmi2LastSuccessfulTime: fmi2StatusKind = 2;
/// fmi2Terminated
pub const fmi2Terminated: fmi2StatusKind = 3;

/// The logger: printf-style, variadic.
pub type fmi2CallbackLogger = Option<
    unsafe extern "C" fn(
        fmi2ComponentEnvironment,
        fmi2String,
        fmi2Status,
        fmi2String,
        fmi2String,
        ...
    ),
>;
/// calloc-like allocator (unused: canNotUseMemoryManagementFunctions).
pub type fmi2CallbackAllocateMemory = Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>;
/// free-like deallocator (unused).
pub type fmi2CallbackFreeMemory = Option<unsafe extern "C" fn(*mut c_void)>;
/// Asynchronous step completion (unused: steps are synchronous).
pub type fmi2StepFinished = Option<unsafe extern "C" fn(fmi2ComponentEnvironment, fmi2Status)>;

/// The importer's callbacks.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct fmi2CallbackFunctions {
    /// Logger.
    pub logger: fmi2CallbackLogger,
    /// Allocator.
    pub allocateMemory: fmi2CallbackAllocateMemory,
    /// Deallocator.
    pub freeMemory: fmi2CallbackFreeMemory,
    /// Step finished.
    pub stepFinished: fmi2StepFinished,
    /// Passed back to the callbacks.
    pub componentEnvironment: fmi2ComponentEnvironment,
}

/// Model Exchange event info (only in the unsupported fmi2NewDiscreteStates).
#[repr(C)]
pub struct fmi2EventInfo {
    /// newDiscreteStatesNeeded
    pub newDiscreteStatesNeeded: fmi2Boolean,
    /// terminateSimulation
    pub terminateSimulation: fmi2Boolean,
    /// nominalsOfContinuousStatesChanged
    pub nominalsOfContinuousStatesChanged: fmi2Boolean,
    /// valuesOfContinuousStatesChanged
    pub valuesOfContinuousStatesChanged: fmi2Boolean,
    /// nextEventTimeDefined
    pub nextEventTimeDefined: fmi2Boolean,
    /// nextEventTime
    pub nextEventTime: fmi2Real,
}

// ------------------------------------------------------------------------------------------
// The FMI 2.0 face of the shared glue (`abi.rs`).
// ------------------------------------------------------------------------------------------

impl fmt::Display for Api {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The FMI 2.0 face: its registry and its table.
struct Fmi2;

/// Addresses of the live FMI 2.0 instances.
static LIVE: abi::Registry = abi::Registry::new();

impl Face for Fmi2 {
    type Api = Api;
    const FMU_STATE: &'static str = "FMUstate";
    fn registry() -> &'static abi::Registry {
        &LIVE
    }
    fn allowed(api: Api) -> StateMask {
        allowed(api)
    }
}

#[cfg(test)]
unsafe fn instance<'a>(c: fmi2Component) -> Option<&'a mut Instance> {
    abi::instance::<Fmi2>(c)
}

/// [`abi::run`] with FMI 2.0's status type.
#[cfg(test)]
fn run(
    inst: &mut Instance,
    api: Api,
    body: impl FnOnce(&mut Instance) -> Result<(), Problem>,
) -> fmi2Status {
    abi::run(inst, api, body) as fmi2Status
}

/// [`abi::guard`] with FMI 2.0's table and status type.
unsafe fn guard(
    c: fmi2Component,
    api: Api,
    body: impl FnOnce(&mut Instance) -> Result<(), Problem>,
) -> fmi2Status {
    abi::guard::<Fmi2>(c, api, body) as fmi2Status
}

fn make_logger(f: fmi2CallbackLogger, env: fmi2ComponentEnvironment, name: &str) -> Logger {
    let name = cstring(name);
    Box::new(move |status: Status, category: &str, message: &str| {
        if let Some(f) = f {
            let (category, message) = (cstring(category), cstring(message));
            // SAFETY: the importer's logger, called with valid NUL-terminated strings and a
            // "%s" format consuming exactly the one string argument.
            unsafe {
                f(
                    env,
                    name.as_ptr(),
                    status as fmi2Status,
                    category.as_ptr(),
                    c"%s".as_ptr(),
                    message.as_ptr(),
                )
            };
        }
    })
}

// ------------------------------------------------------------------------------------------
// Inquire platform and version, instantiate, free, logging.
// ------------------------------------------------------------------------------------------

/// "default".
#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

/// "2.0".
#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

/// Creates an instance; NULL (with a logged reason) on a wrong GUID, type or argument.
/// `fmuResourceLocation` (a `file:` URI) is the directory a relative `urdf` parameter is
/// resolved against; NULL is accepted (an absolute `urdf` is then needed), a malformed URI is
/// an error.
#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instanceName: fmi2String,
    fmuType: fmi2Type,
    fmuGUID: fmi2String,
    fmuResourceLocation: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    loggingOn: fmi2Boolean,
) -> fmi2Component {
    let Some(functions) = functions.as_ref() else {
        return std::ptr::null_mut();
    };
    let name = string(instanceName).unwrap_or("");
    let logger = make_logger(functions.logger, functions.componentEnvironment, name);
    abi::instantiate::<Fmi2>(Api::Instantiate, logger, || {
        let name = abi::check_name(instanceName)?;
        if fmuType != fmi2CoSimulation {
            return Err(format!(
                "fmuType: expected fmi2CoSimulation (1), received {fmuType}"
            ));
        }
        abi::check_token("fmuGUID", fmuGUID)?;
        // NULL or unusable (not a local file: URI): the built-in URDF (see `model.rs`),
        // with a warning that says why.
        let (resources, notice) = if fmuResourceLocation.is_null() {
            (None, None)
        } else {
            let dir = string(fmuResourceLocation)
                .ok_or_else(|| "expected a UTF-8 string".to_owned())
                .and_then(crate::resources::from_file_uri);
            match dir {
                Ok(d) => (Some(d), None),
                Err(e) => (
                    None,
                    Some(format!(
                        "fmuResourceLocation: {e}; the URDF built into the binary is used"
                    )),
                ),
            }
        };
        Ok(Setup {
            name,
            logging_on: loggingOn != 0,
            silent_when_off: false,
            resources,
            notice,
        })
    })
}

/// Frees an instance and the FMU states it owns. A NULL, unknown or already freed component
/// is ignored.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
    abi::free_instance::<Fmi2>(c, Api::FreeInstance)
}

/// Logging on/off; the categories must be those of modelDescription.xml.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: fmi2Component,
    loggingOn: fmi2Boolean,
    nCategories: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    guard(c, Api::SetDebugLogging, |inst| {
        let categories = slice(categories, nCategories, "categories")?;
        abi::set_debug_logging(inst, loggingOn != 0, categories)
    })
}

// ------------------------------------------------------------------------------------------
// Lifecycle.
// ------------------------------------------------------------------------------------------

/// Start and stop time (the tolerance is unused: the controller is discrete).
#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: fmi2Component,
    _toleranceDefined: fmi2Boolean,
    _tolerance: fmi2Real,
    startTime: fmi2Real,
    stopTimeDefined: fmi2Boolean,
    stopTime: fmi2Real,
) -> fmi2Status {
    guard(c, Api::SetupExperiment, |inst| {
        inst.setup_experiment(startTime, (stopTimeDefined != 0).then_some(stopTime))
    })
}

/// Enters initialization mode.
#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
    guard(
        c,
        Api::EnterInitializationMode,
        Instance::enter_initialization,
    )
}

/// Exits initialization mode: builds the controller from the parameters.
#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
    guard(
        c,
        Api::ExitInitializationMode,
        Instance::exit_initialization,
    )
}

/// Terminates.
#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
    guard(c, Api::Terminate, Instance::terminate)
}

/// Back to the state after instantiation.
#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
    guard(c, Api::Reset, Instance::reset)
}

// ------------------------------------------------------------------------------------------
// Get and set values.
// ------------------------------------------------------------------------------------------

/// Reads Reals.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Real,
) -> fmi2Status {
    guard(c, Api::GetReal, |inst| {
        let (vr, value) = (slice(vr, nvr, "vr")?, slice_mut(value, nvr, "value")?);
        abi::read(vr, value, |r| Ok(inst.model.get_real(r)?))
    })
}

/// Reads Integers.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Integer,
) -> fmi2Status {
    guard(c, Api::GetInteger, |inst| {
        let (vr, value) = (slice(vr, nvr, "vr")?, slice_mut(value, nvr, "value")?);
        abi::read(vr, value, |r| Ok(inst.model.get_integer(r)?))
    })
}

/// Reads Booleans.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBoolean(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    guard(c, Api::GetBoolean, |inst| {
        let (vr, value) = (slice(vr, nvr, "vr")?, slice_mut(value, nvr, "value")?);
        abi::read(vr, value, |r| {
            Ok(fmi2Boolean::from(inst.model.get_boolean(r)?))
        })
    })
}

/// Reads Strings; the pointers stay valid until the next fmi2GetString of this instance.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2String,
) -> fmi2Status {
    guard(c, Api::GetString, |inst| {
        let (vr, value) = (slice(vr, nvr, "vr")?, slice_mut(value, nvr, "value")?);
        abi::read_strings(inst, vr, value, Problem::from)
    })
}

/// Writes Reals (inputs; parameters before initialization ends).
#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Real,
) -> fmi2Status {
    guard(c, Api::SetReal, |inst| {
        let (vr, value) = (slice(vr, nvr, "vr")?, slice(value, nvr, "value")?);
        abi::write(vr, value, |r, v| Ok(inst.model.set_real(r, v)?))
    })
}

/// Writes Integers.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Integer,
) -> fmi2Status {
    guard(c, Api::SetInteger, |inst| {
        let (vr, value) = (slice(vr, nvr, "vr")?, slice(value, nvr, "value")?);
        abi::write(vr, value, |r, v| Ok(inst.model.set_integer(r, v)?))
    })
}

/// Writes Booleans.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Boolean,
) -> fmi2Status {
    guard(c, Api::SetBoolean, |inst| {
        let (vr, value) = (slice(vr, nvr, "vr")?, slice(value, nvr, "value")?);
        abi::write(vr, value, |r, v| Ok(inst.model.set_boolean(r, v != 0)?))
    })
}

/// Writes Strings (the `urdf` parameter, before initialization ends).
#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2String,
) -> fmi2Status {
    guard(c, Api::SetString, |inst| {
        let (vr, value) = (slice(vr, nvr, "vr")?, slice(value, nvr, "value")?);
        abi::write_strings(inst, vr, value, "value", Problem::from)
    })
}

// ------------------------------------------------------------------------------------------
// FMU states.
// ------------------------------------------------------------------------------------------

/// Stores the whole state (allocating a new FMU state if `*FMUstate` is NULL, else reusing it).
#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(
    c: fmi2Component,
    FMUstate: *mut fmi2FMUstate,
) -> fmi2Status {
    guard(c, Api::GetFMUstate, |inst| {
        abi::get_fmu_state::<Fmi2>(inst, FMUstate)
    })
}

/// Restores a stored state, including the lifecycle state and the time (a state that FMI 2.0
/// cannot resume, such as a crafted serialized one, is an error).
#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: fmi2Component, FMUstate: fmi2FMUstate) -> fmi2Status {
    guard(c, Api::SetFMUstate, |inst| {
        abi::set_fmu_state::<Fmi2>(inst, FMUstate, |s| {
            (s.bit() & LIVE_STATES != 0).then_some(s)
        })
    })
}

/// Frees a stored state and sets `*FMUstate` to NULL; a NULL `*FMUstate` is ignored, a state
/// freed already is an error.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(
    c: fmi2Component,
    FMUstate: *mut fmi2FMUstate,
) -> fmi2Status {
    guard(c, Api::FreeFMUstate, |inst| {
        abi::free_fmu_state::<Fmi2>(inst, FMUstate)
    })
}

/// The size of the serialized state.
#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: fmi2Component,
    FMUstate: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    guard(c, Api::SerializedFMUstateSize, |inst| {
        abi::serialized_size::<Fmi2>(inst, FMUstate, size)
    })
}

/// Serializes a stored state into `serializedState` (`size` bytes, at least the size
/// fmi2SerializedFMUstateSize returned).
#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: fmi2Component,
    FMUstate: fmi2FMUstate,
    serializedState: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    guard(c, Api::SerializeFMUstate, |inst| {
        abi::serialize::<Fmi2>(inst, FMUstate, serializedState.cast(), size)
    })
}

/// Deserializes a state (into `*FMUstate` if it holds one, else into a new one).
#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: fmi2Component,
    serializedState: *const fmi2Byte,
    size: usize,
    FMUstate: *mut fmi2FMUstate,
) -> fmi2Status {
    guard(c, Api::DeSerializeFMUstate, |inst| {
        abi::deserialize::<Fmi2>(inst, serializedState.cast(), size, FMUstate)
    })
}

/// Not supported (providesDirectionalDerivative is false).
#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: fmi2Component,
    _vUnknown_ref: *const fmi2ValueReference,
    _nUnknown: usize,
    _vKnown_ref: *const fmi2ValueReference,
    _nKnown: usize,
    _dvKnown: *const fmi2Real,
    _dvUnknown: *mut fmi2Real,
) -> fmi2Status {
    guard(c, Api::GetDirectionalDerivative, |_| {
        unsupported("directional derivatives (providesDirectionalDerivative is false)")
    })
}

// ------------------------------------------------------------------------------------------
// Co-Simulation.
// ------------------------------------------------------------------------------------------

/// Not supported (canInterpolateInputs is false).
#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *const fmi2Real,
) -> fmi2Status {
    guard(c, Api::SetRealInputDerivatives, |_| {
        unsupported("input derivatives (canInterpolateInputs is false)")
    })
}

/// Not supported (maxOutputDerivativeOrder is 0).
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *mut fmi2Real,
) -> fmi2Status {
    guard(c, Api::GetRealOutputDerivatives, |_| {
        unsupported("output derivatives (maxOutputDerivativeOrder is 0)")
    })
}

/// One communication step: `currentCommunicationPoint` must be the FMU's time and the step
/// size finite and > 0; the control ticks in the step run (see `model.rs`). Bad inputs discard
/// the step (nothing changes, every output keeps its value) and leave the instance in StepFailed.
#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: fmi2Component,
    currentCommunicationPoint: fmi2Real,
    communicationStepSize: fmi2Real,
    _noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
) -> fmi2Status {
    guard(c, Api::DoStep, |inst| {
        let r = inst.do_step(currentCommunicationPoint, communicationStepSize);
        if matches!(&r, Err(p) if p.status == Status::Discard) {
            inst.state = State::StepFailed;
        }
        r
    })
}

/// Steps are synchronous: there is never a step to cancel.
#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
    guard(c, Api::CancelStep, |_| unsupported("asynchronous steps"))
}

fn status_unavailable(kind: fmi2StatusKind) -> Result<(), Problem> {
    Err(Problem {
        status: Status::Discard,
        message: format!("status kind {kind} is not available (steps are synchronous)"),
    })
}

/// No asynchronous step is ever pending: fmi2Discard.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Status,
) -> fmi2Status {
    guard(c, Api::GetStatus, |_| {
        out(value, "value")?;
        status_unavailable(s)
    })
}

/// fmi2LastSuccessfulTime: the time after the last successful step.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Real,
) -> fmi2Status {
    guard(c, Api::GetRealStatus, |inst| {
        let value = out(value, "value")?;
        if s != fmi2LastSuccessfulTime {
            return status_unavailable(s);
        }
        *value = inst.time();
        Ok(())
    })
}

/// No Integer status: fmi2Discard.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Integer,
) -> fmi2Status {
    guard(c, Api::GetIntegerStatus, |_| {
        out(value, "value")?;
        status_unavailable(s)
    })
}

/// fmi2Terminated: the FMU never asks to end the simulation (false).
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    guard(c, Api::GetBooleanStatus, |_| {
        let value = out(value, "value")?;
        if s != fmi2Terminated {
            return status_unavailable(s);
        }
        *value = 0;
        Ok(())
    })
}

/// No String status: fmi2Discard.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2String,
) -> fmi2Status {
    guard(c, Api::GetStringStatus, |_| {
        out(value, "value")?;
        status_unavailable(s)
    })
}

// ------------------------------------------------------------------------------------------
// Model Exchange: not supported (the FMU is Co-Simulation only); exported for completeness.
// ------------------------------------------------------------------------------------------

unsafe fn model_exchange(c: fmi2Component, name: &'static str) -> fmi2Status {
    guard(c, Api::ModelExchange(name), |_| {
        unsupported("Model Exchange (this FMU is Co-Simulation only)")
    })
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2EnterEventMode(c: fmi2Component) -> fmi2Status {
    model_exchange(c, "fmi2EnterEventMode")
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2NewDiscreteStates(
    c: fmi2Component,
    _eventInfo: *mut fmi2EventInfo,
) -> fmi2Status {
    model_exchange(c, "fmi2NewDiscreteStates")
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2EnterContinuousTimeMode(c: fmi2Component) -> fmi2Status {
    model_exchange(c, "fmi2EnterContinuousTimeMode")
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2CompletedIntegratorStep(
    c: fmi2Component,
    _noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
    _enterEventMode: *mut fmi2Boolean,
    _terminateSimulation: *mut fmi2Boolean,
) -> fmi2Status {
    model_exchange(c, "fmi2CompletedIntegratorStep")
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2SetTime(c: fmi2Component, _time: fmi2Real) -> fmi2Status {
    model_exchange(c, "fmi2SetTime")
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2SetContinuousStates(
    c: fmi2Component,
    _x: *const fmi2Real,
    _nx: usize,
) -> fmi2Status {
    model_exchange(c, "fmi2SetContinuousStates")
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2GetDerivatives(
    c: fmi2Component,
    _derivatives: *mut fmi2Real,
    _nx: usize,
) -> fmi2Status {
    model_exchange(c, "fmi2GetDerivatives")
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2GetEventIndicators(
    c: fmi2Component,
    _eventIndicators: *mut fmi2Real,
    _ni: usize,
) -> fmi2Status {
    model_exchange(c, "fmi2GetEventIndicators")
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2GetContinuousStates(
    c: fmi2Component,
    _x: *mut fmi2Real,
    _nx: usize,
) -> fmi2Status {
    model_exchange(c, "fmi2GetContinuousStates")
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi2GetNominalsOfContinuousStates(
    c: fmi2Component,
    _x_nominal: *mut fmi2Real,
    _nx: usize,
) -> fmi2Status {
    model_exchange(c, "fmi2GetNominalsOfContinuousStates")
}

#[cfg(test)]
pub(crate) mod tests;
