//! The FMI 3.0 Co-Simulation C ABI, hand-written (DESIGN.md, FMI: no bindgen, no `fmi-sys`).
//!
//! Only glue (STYLE.md item 11): pointer checks, conversion to Rust types, one call into
//! [`crate::instance`]. Every entry point taking an instance runs the one guard of the shared
//! glue (`abi.rs`, which `fmi2.rs` uses too): NULL and liveness check against this file's own
//! registry (a double `fmi3FreeInstance`, a stale pointer or an FMI 2.0 instance is an error, not
//! undefined behaviour), then the state mask of [`allowed`] (the FMI 3.0 Co-Simulation state
//! machine), then `catch_unwind` so that no panic crosses the ABI. Status escalation is
//! [`Instance::escalate`]: Error → `Terminated` (FMI 3.0 then allows only `fmi3SetFMUState`,
//! `fmi3Reset` and `fmi3FreeInstance`; reading outputs stays allowed, as in `Terminated`),
//! Fatal → `StartAndEnd` (nothing is allowed any more, not even `fmi3FreeInstance`).
//!
//! Every function of `fmi3Functions.h` is exported with the exact C types of
//! `fmi3PlatformTypes.h` and `fmi3FunctionTypes.h`. The FMU is Co-Simulation only, without Event
//! Mode, clocks, early return or intermediate update: `fmi3InstantiateModelExchange` and
//! `fmi3InstantiateScheduledExecution` return NULL, and every function of those interfaces and
//! features returns `fmi3Error` with the logged reason "not supported: ...".
//!
//! Variables: the table's Real, Integer, Boolean and String are FMI 3's Float64, Int32,
//! Boolean and String, all scalars, so `nValues` must equal `nValueReferences`. The getters and
//! setters of the other types (Float32, Int8, UInt8, Int16, UInt16, UInt32, Int64, UInt64,
//! Binary, Clock) exist and return `fmi3Error` naming the variable's real type.
//!
//! The logger of FMI 3.0 takes the message as a plain string (no printf format).
#![allow(non_camel_case_types, non_snake_case, non_upper_case_globals)]
// Every entry point has the same safety contract, the FMI 3.0 standard's: pointers are NULL or
// valid for the sizes passed, strings are NUL-terminated, an instance is one that
// fmi3InstantiateCoSimulation returned.
#![allow(clippy::missing_safety_doc)]

use crate::abi::{self, cstring, out, slice, slice_mut, string, unsupported, Face, Setup};
use crate::instance::{Instance, Logger, Problem, State, StateMask};
use crate::model::{ModelError, ModelInstance};
use crate::variables::{Causality, Kind, Vr};
use std::ffi::{c_char, c_int, c_void};
use std::fmt;
use std::path::{Path, PathBuf};

// ------------------------------------------------------------------------------------------
// The state machine: which call is allowed in which state (FMI 3.0, section 2.3 "Common State
// Machine" and section 4.2 "State Machine for Co-Simulation", with eventModeUsed = false: Event
// Mode, Intermediate Update Mode and Step Discarded are never entered). Step Mode is
// `State::StepComplete`; the FMI "error" state is `Terminated` here, "fatal" is `StartAndEnd`.
// ------------------------------------------------------------------------------------------

/// The FMI 3.0 variable types, for the typed getters and setters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Type {
    /// fmi3Float32
    Float32,
    /// fmi3Float64 (the table's Real)
    Float64,
    /// fmi3Int8
    Int8,
    /// fmi3UInt8
    UInt8,
    /// fmi3Int16
    Int16,
    /// fmi3UInt16
    UInt16,
    /// fmi3Int32 (the table's Integer)
    Int32,
    /// fmi3UInt32
    UInt32,
    /// fmi3Int64
    Int64,
    /// fmi3UInt64
    UInt64,
    /// fmi3Boolean
    Boolean,
    /// fmi3String
    String,
    /// fmi3Binary
    Binary,
    /// fmi3Clock
    Clock,
}

impl Type {
    /// The FMI 3.0 name (`Float64`).
    pub fn name(self) -> &'static str {
        use Type::*;
        match self {
            Float32 => "Float32",
            Float64 => "Float64",
            Int8 => "Int8",
            UInt8 => "UInt8",
            Int16 => "Int16",
            UInt16 => "UInt16",
            Int32 => "Int32",
            UInt32 => "UInt32",
            Int64 => "Int64",
            UInt64 => "UInt64",
            Boolean => "Boolean",
            String => "String",
            Binary => "Binary",
            Clock => "Clock",
        }
    }

    /// The FMI 3.0 type of a variable of the table.
    pub fn of(kind: &Kind) -> Type {
        match kind {
            Kind::Real(_) => Type::Float64,
            Kind::Integer(_) => Type::Int32,
            Kind::Boolean(_) => Type::Boolean,
            Kind::String(_) => Type::String,
        }
    }
}

/// The entry points that take an instance (and the instantiation functions), for the mask
/// table and messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Api {
    /// fmi3SetDebugLogging
    SetDebugLogging,
    /// fmi3InstantiateCoSimulation
    InstantiateCoSimulation,
    /// fmi3InstantiateModelExchange
    InstantiateModelExchange,
    /// fmi3InstantiateScheduledExecution
    InstantiateScheduledExecution,
    /// fmi3FreeInstance
    FreeInstance,
    /// fmi3EnterInitializationMode
    EnterInitializationMode,
    /// fmi3ExitInitializationMode
    ExitInitializationMode,
    /// fmi3Terminate
    Terminate,
    /// fmi3Reset
    Reset,
    /// fmi3Get{Type}
    Get(Type),
    /// fmi3Set{Type}
    Set(Type),
    /// fmi3GetNumberOfVariableDependencies
    GetNumberOfVariableDependencies,
    /// fmi3GetVariableDependencies
    GetVariableDependencies,
    /// fmi3GetFMUState
    GetFMUState,
    /// fmi3SetFMUState
    SetFMUState,
    /// fmi3FreeFMUState
    FreeFMUState,
    /// fmi3SerializedFMUStateSize
    SerializedFMUStateSize,
    /// fmi3SerializeFMUState
    SerializeFMUState,
    /// fmi3DeserializeFMUState
    DeserializeFMUState,
    /// fmi3GetDirectionalDerivative
    GetDirectionalDerivative,
    /// fmi3GetAdjointDerivative
    GetAdjointDerivative,
    /// fmi3EnterConfigurationMode
    EnterConfigurationMode,
    /// fmi3ExitConfigurationMode
    ExitConfigurationMode,
    /// fmi3GetOutputDerivatives
    GetOutputDerivatives,
    /// fmi3DoStep
    DoStep,
    /// A function of an interface or feature this FMU does not provide (Model Exchange,
    /// Scheduled Execution, Event Mode, clocks): its C name.
    Unsupported(&'static str),
}

impl Api {
    /// The C name, except for `Get`/`Set`, whose name is built from the type (see `Display`).
    fn fixed_name(self) -> Option<&'static str> {
        use Api::*;
        Some(match self {
            SetDebugLogging => "fmi3SetDebugLogging",
            InstantiateCoSimulation => "fmi3InstantiateCoSimulation",
            InstantiateModelExchange => "fmi3InstantiateModelExchange",
            InstantiateScheduledExecution => "fmi3InstantiateScheduledExecution",
            FreeInstance => "fmi3FreeInstance",
            EnterInitializationMode => "fmi3EnterInitializationMode",
            ExitInitializationMode => "fmi3ExitInitializationMode",
            Terminate => "fmi3Terminate",
            Reset => "fmi3Reset",
            Get(_) | Set(_) => return None,
            GetNumberOfVariableDependencies => "fmi3GetNumberOfVariableDependencies",
            GetVariableDependencies => "fmi3GetVariableDependencies",
            GetFMUState => "fmi3GetFMUState",
            SetFMUState => "fmi3SetFMUState",
            FreeFMUState => "fmi3FreeFMUState",
            SerializedFMUStateSize => "fmi3SerializedFMUStateSize",
            SerializeFMUState => "fmi3SerializeFMUState",
            DeserializeFMUState => "fmi3DeserializeFMUState",
            GetDirectionalDerivative => "fmi3GetDirectionalDerivative",
            GetAdjointDerivative => "fmi3GetAdjointDerivative",
            EnterConfigurationMode => "fmi3EnterConfigurationMode",
            ExitConfigurationMode => "fmi3ExitConfigurationMode",
            GetOutputDerivatives => "fmi3GetOutputDerivatives",
            DoStep => "fmi3DoStep",
            Unsupported(name) => name,
        })
    }
}

impl fmt::Display for Api {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self, self.fixed_name()) {
            (_, Some(name)) => f.write_str(name),
            (Api::Get(t), None) => write!(f, "fmi3Get{}", t.name()),
            (Api::Set(t), None) => write!(f, "fmi3Set{}", t.name()),
            (_, None) => unreachable!("only Get and Set have no fixed name"),
        }
    }
}

const START: StateMask = State::StartAndEnd.bit();
const INSTANTIATED: StateMask = State::Instantiated.bit();
const CONFIGURATION: StateMask = State::ConfigurationMode.bit();
const INIT: StateMask = State::InitializationMode.bit();
/// Step Mode.
const STEP: StateMask = State::StepComplete.bit();
const RECONFIGURATION: StateMask = State::ReconfigurationMode.bit();
const TERMINATED: StateMask = State::Terminated.bit();
/// Every state an instance can be in (all but `StartAndEnd`).
const LIVE: StateMask = INSTANTIATED | CONFIGURATION | INIT | STEP | RECONFIGURATION | TERMINATED;
/// The super state "FMU State Setable": (Re)Configuration Mode lies outside it.
const FMU_STATE_SETABLE: StateMask = INSTANTIATED | INIT | STEP | TERMINATED;
/// Where `fmi3Get{Type}` may be called: outputs in Initialization Mode and later. In
/// (Re)Configuration Mode only structural parameters may be read, and there are none.
const READABLE: StateMask = INIT | STEP | TERMINATED;
/// Where `fmi3Set{Type}` may be called: start values in Instantiated, inputs and parameters in
/// Initialization Mode, inputs in Step Mode (the model refuses a fixed parameter there).
const WRITABLE: StateMask = INSTANTIATED | INIT | STEP;

/// The states in which `api` may be called.
pub const fn allowed(api: Api) -> StateMask {
    use Api::*;
    match api {
        InstantiateCoSimulation | InstantiateModelExchange | InstantiateScheduledExecution => START,
        // fmi3Reset and fmi3FreeInstance end every state (FMI 3.0, 2.3: also after an error).
        SetDebugLogging | FreeInstance | Reset => LIVE,
        EnterInitializationMode => INSTANTIATED,
        // → Step Mode, since eventModeUsed is false.
        ExitInitializationMode => INIT,
        // From the super state Initialized (Step Mode and Reconfiguration Mode here).
        Terminate => STEP | RECONFIGURATION,
        Get(_) => READABLE,
        Set(_) => WRITABLE,
        GetFMUState | SetFMUState | FreeFMUState => FMU_STATE_SETABLE,
        SerializedFMUStateSize | SerializeFMUState | DeserializeFMUState => FMU_STATE_SETABLE,
        // The dependencies never change (no structural parameters): wherever FMU states may
        // be handled.
        GetNumberOfVariableDependencies | GetVariableDependencies => FMU_STATE_SETABLE,
        // Not provided, but where the standard allows them, so an illegal call says so.
        GetDirectionalDerivative | GetAdjointDerivative => READABLE,
        GetOutputDerivatives => STEP | TERMINATED,
        // Instantiated → Configuration Mode, Step Mode → Reconfiguration Mode, and back.
        EnterConfigurationMode => INSTANTIATED | STEP,
        ExitConfigurationMode => CONFIGURATION | RECONFIGURATION,
        DoStep => STEP,
        // Allowed everywhere so the caller learns the real reason: not supported.
        Unsupported(_) => LIVE,
    }
}

// ------------------------------------------------------------------------------------------
// fmi3PlatformTypes.h and fmi3FunctionTypes.h
// ------------------------------------------------------------------------------------------

/// An instance.
pub type fmi3Instance = *mut c_void;
/// The importer's pointer passed back to its callbacks.
pub type fmi3InstanceEnvironment = *mut c_void;
/// A stored FMU state.
pub type fmi3FMUState = *mut c_void;
/// Value reference (`uint32_t`).
pub type fmi3ValueReference = u32;
/// `float`.
pub type fmi3Float32 = f32;
/// `double`.
pub type fmi3Float64 = f64;
/// `int8_t`.
pub type fmi3Int8 = i8;
/// `uint8_t`.
pub type fmi3UInt8 = u8;
/// `int16_t`.
pub type fmi3Int16 = i16;
/// `uint16_t`.
pub type fmi3UInt16 = u16;
/// `int32_t`.
pub type fmi3Int32 = i32;
/// `uint32_t`.
pub type fmi3UInt32 = u32;
/// `int64_t`.
pub type fmi3Int64 = i64;
/// `uint64_t`.
pub type fmi3UInt64 = u64;
/// C99 `bool`.
pub type fmi3Boolean = bool;
/// Character.
pub type fmi3Char = c_char;
/// NUL-terminated UTF-8 string.
pub type fmi3String = *const fmi3Char;
/// `uint8_t`.
pub type fmi3Byte = u8;
/// Binary data (its length is passed out of band).
pub type fmi3Binary = *const fmi3Byte;
/// C99 `bool`.
pub type fmi3Clock = bool;

/// Status (a C enum).
pub type fmi3Status = c_int;
/// fmi3OK
pub const fmi3OK: fmi3Status = 0;
/// fmi3Warning
pub const fmi3Warning: fmi3Status = 1;
/// fmi3Discard
pub const fmi3Discard: fmi3Status = 2;
/// fmi3Error
pub const fmi3Error: fmi3Status = 3;
/// fmi3Fatal
pub const fmi3Fatal: fmi3Status = 4;

/// Dependency kinds of fmi3GetVariableDependencies (a C enum).
pub type fmi3DependencyKind = c_int;
/// fmi3Independent
pub const fmi3Independent: fmi3DependencyKind = 0;
/// fmi3Constant
pub const fmi3Constant: fmi3DependencyKind = 1;
/// fmi3Fixed
pub const fmi3Fixed: fmi3DependencyKind = 2;
/// fmi3Tunable
pub const fmi3Tunable: fmi3DependencyKind = 3;
/// fmi3Discrete
pub const fmi3Discrete: fmi3DependencyKind = 4;
/// fmi3Dependent
pub const fmi3Dependent: fmi3DependencyKind = 5;

/// Clock interval qualifiers (a C enum; only in the unsupported clock functions).
pub type fmi3IntervalQualifier = c_int;
/// fmi3IntervalNotYetKnown
pub const fmi3IntervalNotYetKnown: fmi3IntervalQualifier = 0;
/// fmi3IntervalUnchanged
pub const fmi3IntervalUnchanged: fmi3IntervalQualifier = 1;
/// fmi3IntervalChanged
pub const fmi3IntervalChanged: fmi3IntervalQualifier = 2;

/// The logger: instance environment, status, category, message (not variadic). May be NULL.
pub type fmi3LogMessageCallback =
    Option<unsafe extern "C" fn(fmi3InstanceEnvironment, fmi3Status, fmi3String, fmi3String)>;
/// Clock update (Scheduled Execution; unused).
pub type fmi3ClockUpdateCallback = Option<unsafe extern "C" fn(fmi3InstanceEnvironment)>;
/// Intermediate update (unused: no variable has intermediateUpdate, no early return).
pub type fmi3IntermediateUpdateCallback = Option<
    unsafe extern "C" fn(
        fmi3InstanceEnvironment,
        fmi3Float64,
        fmi3Boolean,
        fmi3Boolean,
        fmi3Boolean,
        fmi3Boolean,
        *mut fmi3Boolean,
        *mut fmi3Float64,
    ),
>;
/// Lock preemption (Scheduled Execution; unused).
pub type fmi3LockPreemptionCallback = Option<unsafe extern "C" fn()>;
/// Unlock preemption (Scheduled Execution; unused).
pub type fmi3UnlockPreemptionCallback = Option<unsafe extern "C" fn()>;

// ------------------------------------------------------------------------------------------
// The FMI 3.0 face of the shared glue (`abi.rs`), and this file's helpers.
// ------------------------------------------------------------------------------------------

/// The FMI 3.0 face: its registry, its table, its names.
struct Fmi3;

/// Addresses of the live FMI 3.0 instances.
static LIVE_INSTANCES: abi::Registry = abi::Registry::new();

impl Face for Fmi3 {
    type Api = Api;
    const FMU_STATE: &'static str = "FMUState";
    fn registry() -> &'static abi::Registry {
        &LIVE_INSTANCES
    }
    fn allowed(api: Api) -> StateMask {
        allowed(api)
    }
    fn state_name(state: State) -> String {
        match state {
            State::StepComplete => "StepMode".into(),
            s => format!("{s:?}"),
        }
    }
}

#[cfg(test)]
unsafe fn instance<'a>(c: fmi3Instance) -> Option<&'a mut Instance> {
    abi::instance::<Fmi3>(c)
}

/// [`abi::guard`] with FMI 3.0's table and status type.
unsafe fn guard(
    c: fmi3Instance,
    api: Api,
    body: impl FnOnce(&mut Instance) -> Result<(), Problem>,
) -> fmi3Status {
    abi::guard::<Fmi3>(c, api, body) as fmi3Status
}

/// [`abi::run`] with FMI 3.0's status type.
#[cfg(test)]
fn run(
    inst: &mut Instance,
    api: Api,
    body: impl FnOnce(&mut Instance) -> Result<(), Problem>,
) -> fmi3Status {
    abi::run(inst, api, body) as fmi3Status
}

fn make_logger(f: fmi3LogMessageCallback, env: fmi3InstanceEnvironment) -> Logger {
    Box::new(move |status, category, message| {
        if let Some(f) = f {
            let (category, message) = (cstring(category), cstring(message));
            // SAFETY: the importer's logger, called with valid NUL-terminated strings.
            unsafe {
                f(
                    env,
                    status as fmi3Status,
                    category.as_ptr(),
                    message.as_ptr(),
                )
            };
        }
    })
}

/// A model error in FMI 3.0's words: the table's Real and Integer are Float64 and Int32.
fn problem(e: ModelError) -> Problem {
    let fmi3 = |t: &'static str| match t {
        "Real" => Type::Float64.name(),
        "Integer" => Type::Int32.name(),
        other => other,
    };
    match e {
        ModelError::WrongType {
            name,
            actual,
            requested,
        } => ModelError::WrongType {
            name,
            actual: fmi3(actual),
            requested: fmi3(requested),
        }
        .into(),
        e => e.into(),
    }
}

/// The variable a value reference names, or "unknown value reference".
fn variable(vr: u32) -> Result<&'static crate::variables::Variable, Problem> {
    Vr::from_u32(vr)
        .map(Vr::variable)
        .ok_or_else(|| ModelError::UnknownValueReference(vr).into())
}

/// The value references of a get or set. Every variable is a scalar: `nValues` must equal
/// `nValueReferences`.
unsafe fn scalars<'a>(
    vr: *const fmi3ValueReference,
    nvr: usize,
    n_values: usize,
) -> Result<&'a [u32], Problem> {
    if n_values != nvr {
        return Err(Problem::error(format!(
            "nValues: expected nValueReferences = {nvr} (every variable is a scalar), received {n_values}"
        )));
    }
    slice(vr, nvr, "valueReferences")
}

/// A getter of a type the table has.
unsafe fn get<T>(
    c: fmi3Instance,
    ty: Type,
    vr: *const fmi3ValueReference,
    nvr: usize,
    values: *mut T,
    n_values: usize,
    mut read: impl FnMut(&mut ModelInstance, u32) -> Result<T, ModelError>,
) -> fmi3Status {
    guard(c, Api::Get(ty), |inst| {
        let vr = scalars(vr, nvr, n_values)?;
        let values = slice_mut(values, n_values, "values")?;
        abi::read(vr, values, |r| read(&mut inst.model, r).map_err(problem))
    })
}

/// A setter of a type the table has.
unsafe fn set<T: Copy>(
    c: fmi3Instance,
    ty: Type,
    vr: *const fmi3ValueReference,
    nvr: usize,
    values: *const T,
    n_values: usize,
    mut write: impl FnMut(&mut ModelInstance, u32, T) -> Result<(), ModelError>,
) -> fmi3Status {
    guard(c, Api::Set(ty), |inst| {
        let vr = scalars(vr, nvr, n_values)?;
        let values = slice(values, n_values, "values")?;
        abi::write(vr, values, |r, v| {
            write(&mut inst.model, r, v).map_err(problem)
        })
    })
}

/// A getter or setter of a type no variable has: an error naming the first variable's real
/// type (nothing is read or written; no value reference at all is a no-op).
unsafe fn wrong_type(
    c: fmi3Instance,
    api: Api,
    requested: Type,
    vr: *const fmi3ValueReference,
    nvr: usize,
    n_values: usize,
) -> fmi3Status {
    guard(c, api, |_| match scalars(vr, nvr, n_values)?.first() {
        None => Ok(()),
        Some(r) => {
            let v = variable(*r)?;
            Err(ModelError::WrongType {
                name: v.name,
                actual: Type::of(&v.kind).name(),
                requested: requested.name(),
            }
            .into())
        }
    })
}

unsafe fn not_supported(c: fmi3Instance, name: &'static str, what: &str) -> fmi3Status {
    guard(c, Api::Unsupported(name), |_| unsupported(what))
}

const MODEL_EXCHANGE: &str = "Model Exchange (this FMU is Co-Simulation only)";
const SCHEDULED_EXECUTION: &str = "Scheduled Execution (this FMU is Co-Simulation only)";
const EVENT_MODE: &str =
    "Event Mode (hasEventMode is false: the controller has no events; eventModeUsed is refused)";
const CLOCKS: &str = "clocks (the FMU has no Clock variables)";

/// `resourcePath`: NULL, or the absolute native path of the resources directory.
unsafe fn resource_dir(p: fmi3String) -> Result<Option<PathBuf>, String> {
    if p.is_null() {
        return Ok(None);
    }
    match string(p) {
        Some(s) if Path::new(s).is_absolute() => Ok(Some(PathBuf::from(s))),
        received => Err(format!(
            "resourcePath: expected NULL or an absolute directory path in UTF-8, received {}",
            abi::shown(received)
        )),
    }
}

/// Logs why an interface this FMU does not provide cannot be instantiated; NULL.
unsafe fn refuse_interface(
    api: Api,
    what: &str,
    env: fmi3InstanceEnvironment,
    logMessage: fmi3LogMessageCallback,
) -> fmi3Instance {
    let logger = make_logger(logMessage, env);
    let message = format!("not supported: {what}; use fmi3InstantiateCoSimulation");
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        abi::refuse(&logger, api, &message)
    }))
    .unwrap_or(std::ptr::null_mut())
}

// ------------------------------------------------------------------------------------------
// Inquire version, instantiate, free, logging.
// ------------------------------------------------------------------------------------------

/// "3.0".
#[no_mangle]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

/// Logging on/off; the categories must be those of modelDescription.xml (none: all).
#[no_mangle]
pub unsafe extern "C" fn fmi3SetDebugLogging(
    instance: fmi3Instance,
    loggingOn: fmi3Boolean,
    nCategories: usize,
    categories: *const fmi3String,
) -> fmi3Status {
    guard(instance, Api::SetDebugLogging, |inst| {
        let categories = slice(categories, nCategories, "categories")?;
        abi::set_debug_logging(inst, loggingOn, categories)
    })
}

/// Not supported: NULL, with the reason logged (if `logMessage` is not NULL).
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateModelExchange(
    _instanceName: fmi3String,
    _instantiationToken: fmi3String,
    _resourcePath: fmi3String,
    _visible: fmi3Boolean,
    _loggingOn: fmi3Boolean,
    instanceEnvironment: fmi3InstanceEnvironment,
    logMessage: fmi3LogMessageCallback,
) -> fmi3Instance {
    refuse_interface(
        Api::InstantiateModelExchange,
        MODEL_EXCHANGE,
        instanceEnvironment,
        logMessage,
    )
}

/// Creates a Co-Simulation instance; NULL (with the reason logged, if `logMessage` is not
/// NULL) on an empty name, a wrong instantiation token, a resource path that is not absolute,
/// or `eventModeUsed` (the FMU has no Event Mode).
///
/// `resourcePath` is the directory a relative `urdf` parameter is resolved against; NULL is
/// accepted (an absolute `urdf` is then needed). `earlyReturnAllowed`, the required
/// intermediate variables and `intermediateUpdate` are ignored: the FMU never returns early
/// from fmi3DoStep and no variable has intermediate access, so it never calls back.
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    instanceName: fmi3String,
    instantiationToken: fmi3String,
    resourcePath: fmi3String,
    _visible: fmi3Boolean,
    loggingOn: fmi3Boolean,
    eventModeUsed: fmi3Boolean,
    _earlyReturnAllowed: fmi3Boolean,
    _requiredIntermediateVariables: *const fmi3ValueReference,
    _nRequiredIntermediateVariables: usize,
    instanceEnvironment: fmi3InstanceEnvironment,
    logMessage: fmi3LogMessageCallback,
    _intermediateUpdate: fmi3IntermediateUpdateCallback,
) -> fmi3Instance {
    // A refused instantiation logs why even with logging off (there is no instance whose
    // logging could be off, and the reason is the importer's only clue), as Reference-FMUs do;
    // an instance with logging off never calls the logger (`silent_when_off`).
    let logger = make_logger(logMessage, instanceEnvironment);
    abi::instantiate::<Fmi3>(Api::InstantiateCoSimulation, logger, || {
        let name = abi::check_name(instanceName)?;
        abi::check_token("instantiationToken", instantiationToken)?;
        if eventModeUsed {
            return Err(
                "eventModeUsed: expected false (hasEventMode is false: the controller has no events), received true"
                    .into(),
            );
        }
        Ok(Setup {
            name,
            logging_on: loggingOn,
            silent_when_off: true,
            resources: resource_dir(resourcePath)?,
            notice: None,
        })
    })
}

/// Not supported: NULL, with the reason logged (if `logMessage` is not NULL).
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateScheduledExecution(
    _instanceName: fmi3String,
    _instantiationToken: fmi3String,
    _resourcePath: fmi3String,
    _visible: fmi3Boolean,
    _loggingOn: fmi3Boolean,
    instanceEnvironment: fmi3InstanceEnvironment,
    logMessage: fmi3LogMessageCallback,
    _clockUpdate: fmi3ClockUpdateCallback,
    _lockPreemption: fmi3LockPreemptionCallback,
    _unlockPreemption: fmi3UnlockPreemptionCallback,
) -> fmi3Instance {
    refuse_interface(
        Api::InstantiateScheduledExecution,
        SCHEDULED_EXECUTION,
        instanceEnvironment,
        logMessage,
    )
}

/// Frees an instance and the FMU states it owns. A NULL, unknown or already freed instance is
/// ignored.
#[no_mangle]
pub unsafe extern "C" fn fmi3FreeInstance(instance: fmi3Instance) {
    abi::free_instance::<Fmi3>(instance, Api::FreeInstance)
}

// ------------------------------------------------------------------------------------------
// Lifecycle.
// ------------------------------------------------------------------------------------------

/// Start and stop time, then Initialization Mode (the tolerance is unused: the controller is
/// discrete).
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterInitializationMode(
    instance: fmi3Instance,
    _toleranceDefined: fmi3Boolean,
    _tolerance: fmi3Float64,
    startTime: fmi3Float64,
    stopTimeDefined: fmi3Boolean,
    stopTime: fmi3Float64,
) -> fmi3Status {
    guard(instance, Api::EnterInitializationMode, |inst| {
        inst.setup_experiment(startTime, stopTimeDefined.then_some(stopTime))?;
        inst.enter_initialization()
    })
}

/// Builds the controller from the parameters; then Step Mode (eventModeUsed is false).
#[no_mangle]
pub unsafe extern "C" fn fmi3ExitInitializationMode(instance: fmi3Instance) -> fmi3Status {
    guard(
        instance,
        Api::ExitInitializationMode,
        Instance::exit_initialization,
    )
}

/// Not supported (Event Mode).
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterEventMode(instance: fmi3Instance) -> fmi3Status {
    not_supported(instance, "fmi3EnterEventMode", EVENT_MODE)
}

/// Terminates.
#[no_mangle]
pub unsafe extern "C" fn fmi3Terminate(instance: fmi3Instance) -> fmi3Status {
    guard(instance, Api::Terminate, Instance::terminate)
}

/// Back to the state after instantiation (start values; FMU states stay valid).
#[no_mangle]
pub unsafe extern "C" fn fmi3Reset(instance: fmi3Instance) -> fmi3Status {
    guard(instance, Api::Reset, Instance::reset)
}

// ------------------------------------------------------------------------------------------
// Get and set values: Float64, Int32, Boolean and String exist; the other types do not.
// ------------------------------------------------------------------------------------------

/// The count of a pair of arguments: the second if given, else the first.
macro_rules! last {
    ($a:expr) => {
        $a
    };
    ($a:expr, $b:expr) => {
        $b
    };
}

/// Emits the typed accessor `$name` of a type no variable has: after the usual checks it
/// refuses the call with [`wrong_type`]. The signatures are `fmi3Functions.h`'s: Binary has a
/// sizes array, and the Clock accessors pass one value per reference (no `nValues`).
macro_rules! unsupported {
    ($name:ident: $api:ident($ty:ident), $values:ty $(; sizes $sizes:ty)? $(, $count:ident)?) => {
        #[doc = concat!("Not supported: no variable is of type ", stringify!($ty), ".")]
        #[no_mangle]
        pub unsafe extern "C" fn $name(
            instance: fmi3Instance,
            valueReferences: *const fmi3ValueReference,
            nValueReferences: usize,
            $(_valueSizes: $sizes,)?
            _values: $values,
            $($count: usize,)?
        ) -> fmi3Status {
            let api = Api::$api(Type::$ty);
            let n = last!(nValueReferences $(, $count)?);
            wrong_type(instance, api, Type::$ty, valueReferences, nValueReferences, n)
        }
    };
}

unsupported!(fmi3GetFloat32: Get(Float32), *mut fmi3Float32, nValues);
unsupported!(fmi3GetInt8: Get(Int8), *mut fmi3Int8, nValues);
unsupported!(fmi3GetUInt8: Get(UInt8), *mut fmi3UInt8, nValues);
unsupported!(fmi3GetInt16: Get(Int16), *mut fmi3Int16, nValues);
unsupported!(fmi3GetUInt16: Get(UInt16), *mut fmi3UInt16, nValues);
unsupported!(fmi3GetUInt32: Get(UInt32), *mut fmi3UInt32, nValues);
unsupported!(fmi3GetInt64: Get(Int64), *mut fmi3Int64, nValues);
unsupported!(fmi3GetUInt64: Get(UInt64), *mut fmi3UInt64, nValues);
unsupported!(fmi3GetBinary: Get(Binary), *mut fmi3Binary; sizes *mut usize, nValues);
unsupported!(fmi3GetClock: Get(Clock), *mut fmi3Clock);
unsupported!(fmi3SetFloat32: Set(Float32), *const fmi3Float32, nValues);
unsupported!(fmi3SetInt8: Set(Int8), *const fmi3Int8, nValues);
unsupported!(fmi3SetUInt8: Set(UInt8), *const fmi3UInt8, nValues);
unsupported!(fmi3SetInt16: Set(Int16), *const fmi3Int16, nValues);
unsupported!(fmi3SetUInt16: Set(UInt16), *const fmi3UInt16, nValues);
unsupported!(fmi3SetUInt32: Set(UInt32), *const fmi3UInt32, nValues);
unsupported!(fmi3SetInt64: Set(Int64), *const fmi3Int64, nValues);
unsupported!(fmi3SetUInt64: Set(UInt64), *const fmi3UInt64, nValues);
unsupported!(fmi3SetBinary: Set(Binary), *const fmi3Binary; sizes *const usize, nValues);
unsupported!(fmi3SetClock: Set(Clock), *const fmi3Clock);

/// Reads Float64 variables (the table's Real).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetFloat64(
    instance: fmi3Instance,
    valueReferences: *const fmi3ValueReference,
    nValueReferences: usize,
    values: *mut fmi3Float64,
    nValues: usize,
) -> fmi3Status {
    get(
        instance,
        Type::Float64,
        valueReferences,
        nValueReferences,
        values,
        nValues,
        ModelInstance::get_real,
    )
}

/// Reads Int32 variables (the table's Integer).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetInt32(
    instance: fmi3Instance,
    valueReferences: *const fmi3ValueReference,
    nValueReferences: usize,
    values: *mut fmi3Int32,
    nValues: usize,
) -> fmi3Status {
    get(
        instance,
        Type::Int32,
        valueReferences,
        nValueReferences,
        values,
        nValues,
        ModelInstance::get_integer,
    )
}

/// Reads Boolean variables.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetBoolean(
    instance: fmi3Instance,
    valueReferences: *const fmi3ValueReference,
    nValueReferences: usize,
    values: *mut fmi3Boolean,
    nValues: usize,
) -> fmi3Status {
    // Written as bytes: the importer's buffer may hold bytes that are no valid `bool`, and a
    // `&mut [bool]` over it would be undefined behaviour before anything is written.
    let bytes = values.cast::<u8>();
    get(
        instance,
        Type::Boolean,
        valueReferences,
        nValueReferences,
        bytes,
        nValues,
        |m, r| m.get_boolean(r).map(u8::from),
    )
}

/// Reads String variables; the pointers stay valid until the next fmi3GetString of this
/// instance.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetString(
    instance: fmi3Instance,
    valueReferences: *const fmi3ValueReference,
    nValueReferences: usize,
    values: *mut fmi3String,
    nValues: usize,
) -> fmi3Status {
    guard(instance, Api::Get(Type::String), |inst| {
        let vr = scalars(valueReferences, nValueReferences, nValues)?;
        let values = slice_mut(values, nValues, "values")?;
        abi::read_strings(inst, vr, values, problem)
    })
}

/// Writes Float64 variables: inputs, and parameters before initialization ends.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetFloat64(
    instance: fmi3Instance,
    valueReferences: *const fmi3ValueReference,
    nValueReferences: usize,
    values: *const fmi3Float64,
    nValues: usize,
) -> fmi3Status {
    set(
        instance,
        Type::Float64,
        valueReferences,
        nValueReferences,
        values,
        nValues,
        ModelInstance::set_real,
    )
}

/// Writes Int32 variables: inputs, and parameters before initialization ends.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetInt32(
    instance: fmi3Instance,
    valueReferences: *const fmi3ValueReference,
    nValueReferences: usize,
    values: *const fmi3Int32,
    nValues: usize,
) -> fmi3Status {
    set(
        instance,
        Type::Int32,
        valueReferences,
        nValueReferences,
        values,
        nValues,
        ModelInstance::set_integer,
    )
}

/// Writes Boolean variables. The values are read as bytes: a C `bool` other than 0 or 1 (which
/// a C caller can produce through a cast) counts as true instead of being undefined behaviour.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetBoolean(
    instance: fmi3Instance,
    valueReferences: *const fmi3ValueReference,
    nValueReferences: usize,
    values: *const fmi3Boolean,
    nValues: usize,
) -> fmi3Status {
    let bytes = values.cast::<u8>();
    set(
        instance,
        Type::Boolean,
        valueReferences,
        nValueReferences,
        bytes,
        nValues,
        |m, r, v| m.set_boolean(r, v != 0),
    )
}

/// Writes String variables (the `urdf` parameter, before initialization ends).
#[no_mangle]
pub unsafe extern "C" fn fmi3SetString(
    instance: fmi3Instance,
    valueReferences: *const fmi3ValueReference,
    nValueReferences: usize,
    values: *const fmi3String,
    nValues: usize,
) -> fmi3Status {
    guard(instance, Api::Set(Type::String), |inst| {
        let vr = scalars(valueReferences, nValueReferences, nValues)?;
        let values = slice(values, nValues, "values")?;
        abi::write_strings(inst, vr, values, "values", problem)
    })
}

// ------------------------------------------------------------------------------------------
// Variable dependencies: the `<Output>` dependencies of modelDescription.xml's ModelStructure.
// The controller is sampled: an output changes only in fmi3DoStep, never directly with an
// input, so every output has none (dependencies=""). providesPerElementDependencies is false
// (every variable is a scalar, so the XML says it all); these functions answer anyway, with
// the communication-point dependencies in every state. The `<InitialUnknown>` dependencies
// (every known: the outputs are calculated from the inputs when initialization ends) are
// given by the XML only.
// ------------------------------------------------------------------------------------------

/// The output `vr` names; dependencies are defined for outputs only.
fn output(vr: fmi3ValueReference) -> Result<(), Problem> {
    let v = variable(vr)?;
    let causality = match v.causality {
        Causality::Output => return Ok(()),
        Causality::Input => "an input",
        Causality::Parameter => "a parameter",
        Causality::Independent => "the independent variable",
    };
    Err(Problem::error(format!(
        "variable {} is {causality}, not an output: only outputs have dependencies",
        v.name
    )))
}

/// The number of dependencies of an output: 0.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetNumberOfVariableDependencies(
    instance: fmi3Instance,
    valueReference: fmi3ValueReference,
    nDependencies: *mut usize,
) -> fmi3Status {
    guard(instance, Api::GetNumberOfVariableDependencies, |_| {
        let n = out(nDependencies, "nDependencies")?;
        output(valueReference)?;
        *n = 0;
        Ok(())
    })
}

/// The dependencies of an output: none, so `nDependencies` must be 0 (the arrays, which may
/// then be NULL, are not touched).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetVariableDependencies(
    instance: fmi3Instance,
    dependent: fmi3ValueReference,
    _elementIndicesOfDependent: *mut usize,
    _independents: *mut fmi3ValueReference,
    _elementIndicesOfIndependents: *mut usize,
    _dependencyKinds: *mut fmi3DependencyKind,
    nDependencies: usize,
) -> fmi3Status {
    guard(instance, Api::GetVariableDependencies, |_| {
        output(dependent)?;
        if nDependencies != 0 {
            return Err(Problem::error(format!(
                "nDependencies: expected 0 (fmi3GetNumberOfVariableDependencies), received {nDependencies}"
            )));
        }
        Ok(())
    })
}

// ------------------------------------------------------------------------------------------
// FMU states.
// ------------------------------------------------------------------------------------------

/// Stores the whole state (allocating a new FMU state if `*FMUState` is NULL, else reusing it).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetFMUState(
    instance: fmi3Instance,
    FMUState: *mut fmi3FMUState,
) -> fmi3Status {
    guard(instance, Api::GetFMUState, |inst| {
        abi::get_fmu_state::<Fmi3>(inst, FMUState)
    })
}

/// The lifecycle state FMI 3.0 continues in after restoring a stored one: a state FMI 2.0
/// stored after a discarded step continues in Step Mode (as FMI 3.0 does after a discard);
/// states outside "FMU State Setable" cannot be resumed.
fn resume(state: State) -> Option<State> {
    match state {
        State::StepFailed => Some(State::StepComplete),
        s if s.bit() & FMU_STATE_SETABLE != 0 => Some(s),
        _ => None,
    }
}

/// Restores a stored state, including the lifecycle state and the time.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetFMUState(
    instance: fmi3Instance,
    FMUState: fmi3FMUState,
) -> fmi3Status {
    guard(instance, Api::SetFMUState, |inst| {
        abi::set_fmu_state::<Fmi3>(inst, FMUState, resume)
    })
}

/// Frees a stored state and sets `*FMUState` to NULL; a NULL `*FMUState` is ignored, a state
/// freed already is an error.
#[no_mangle]
pub unsafe extern "C" fn fmi3FreeFMUState(
    instance: fmi3Instance,
    FMUState: *mut fmi3FMUState,
) -> fmi3Status {
    guard(instance, Api::FreeFMUState, |inst| {
        abi::free_fmu_state::<Fmi3>(inst, FMUState)
    })
}

/// The size of the serialized state.
#[no_mangle]
pub unsafe extern "C" fn fmi3SerializedFMUStateSize(
    instance: fmi3Instance,
    FMUState: fmi3FMUState,
    size: *mut usize,
) -> fmi3Status {
    guard(instance, Api::SerializedFMUStateSize, |inst| {
        abi::serialized_size::<Fmi3>(inst, FMUState, size)
    })
}

/// Serializes a stored state into `serializedState` (`size` bytes, at least the size
/// fmi3SerializedFMUStateSize returned). The format is that of FMI 2.0's states.
#[no_mangle]
pub unsafe extern "C" fn fmi3SerializeFMUState(
    instance: fmi3Instance,
    FMUState: fmi3FMUState,
    serializedState: *mut fmi3Byte,
    size: usize,
) -> fmi3Status {
    guard(instance, Api::SerializeFMUState, |inst| {
        abi::serialize::<Fmi3>(inst, FMUState, serializedState, size)
    })
}

/// Deserializes a state (into `*FMUState` if it holds one, else into a new one).
#[no_mangle]
pub unsafe extern "C" fn fmi3DeserializeFMUState(
    instance: fmi3Instance,
    serializedState: *const fmi3Byte,
    size: usize,
    FMUState: *mut fmi3FMUState,
) -> fmi3Status {
    guard(instance, Api::DeserializeFMUState, |inst| {
        abi::deserialize::<Fmi3>(inst, serializedState, size, FMUState)
    })
}

// ------------------------------------------------------------------------------------------
// Partial derivatives, configuration.
// ------------------------------------------------------------------------------------------

/// Not supported (providesDirectionalDerivatives is false).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetDirectionalDerivative(
    instance: fmi3Instance,
    _unknowns: *const fmi3ValueReference,
    _nUnknowns: usize,
    _knowns: *const fmi3ValueReference,
    _nKnowns: usize,
    _seed: *const fmi3Float64,
    _nSeed: usize,
    _sensitivity: *mut fmi3Float64,
    _nSensitivity: usize,
) -> fmi3Status {
    guard(instance, Api::GetDirectionalDerivative, |_| {
        unsupported("directional derivatives (providesDirectionalDerivatives is false)")
    })
}

/// Not supported (providesAdjointDerivatives is false).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetAdjointDerivative(
    instance: fmi3Instance,
    _unknowns: *const fmi3ValueReference,
    _nUnknowns: usize,
    _knowns: *const fmi3ValueReference,
    _nKnowns: usize,
    _seed: *const fmi3Float64,
    _nSeed: usize,
    _sensitivity: *mut fmi3Float64,
    _nSensitivity: usize,
) -> fmi3Status {
    guard(instance, Api::GetAdjointDerivative, |_| {
        unsupported("adjoint derivatives (providesAdjointDerivatives is false)")
    })
}

/// Instantiated → Configuration Mode, Step Mode → Reconfiguration Mode. The FMU has no
/// structural parameters, so there is nothing to configure: no variable may be set or read
/// there, and fmi3ExitConfigurationMode returns unchanged.
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterConfigurationMode(instance: fmi3Instance) -> fmi3Status {
    guard(instance, Api::EnterConfigurationMode, |inst| {
        inst.state = match inst.state {
            State::Instantiated => State::ConfigurationMode,
            _ => State::ReconfigurationMode,
        };
        Ok(())
    })
}

/// Configuration Mode → Instantiated, Reconfiguration Mode → Step Mode.
#[no_mangle]
pub unsafe extern "C" fn fmi3ExitConfigurationMode(instance: fmi3Instance) -> fmi3Status {
    guard(instance, Api::ExitConfigurationMode, |inst| {
        inst.state = match inst.state {
            State::ConfigurationMode => State::Instantiated,
            _ => State::StepComplete,
        };
        Ok(())
    })
}

// ------------------------------------------------------------------------------------------
// Clocks and discrete states: not supported (no clocks, no Event Mode).
// ------------------------------------------------------------------------------------------

/// Not supported (clocks).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetIntervalDecimal(
    instance: fmi3Instance,
    _valueReferences: *const fmi3ValueReference,
    _nValueReferences: usize,
    _intervals: *mut fmi3Float64,
    _qualifiers: *mut fmi3IntervalQualifier,
) -> fmi3Status {
    not_supported(instance, "fmi3GetIntervalDecimal", CLOCKS)
}

/// Not supported (clocks).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetIntervalFraction(
    instance: fmi3Instance,
    _valueReferences: *const fmi3ValueReference,
    _nValueReferences: usize,
    _counters: *mut fmi3UInt64,
    _resolutions: *mut fmi3UInt64,
    _qualifiers: *mut fmi3IntervalQualifier,
) -> fmi3Status {
    not_supported(instance, "fmi3GetIntervalFraction", CLOCKS)
}

/// Not supported (clocks).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetShiftDecimal(
    instance: fmi3Instance,
    _valueReferences: *const fmi3ValueReference,
    _nValueReferences: usize,
    _shifts: *mut fmi3Float64,
) -> fmi3Status {
    not_supported(instance, "fmi3GetShiftDecimal", CLOCKS)
}

/// Not supported (clocks).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetShiftFraction(
    instance: fmi3Instance,
    _valueReferences: *const fmi3ValueReference,
    _nValueReferences: usize,
    _counters: *mut fmi3UInt64,
    _resolutions: *mut fmi3UInt64,
) -> fmi3Status {
    not_supported(instance, "fmi3GetShiftFraction", CLOCKS)
}

/// Not supported (clocks).
#[no_mangle]
pub unsafe extern "C" fn fmi3SetIntervalDecimal(
    instance: fmi3Instance,
    _valueReferences: *const fmi3ValueReference,
    _nValueReferences: usize,
    _intervals: *const fmi3Float64,
) -> fmi3Status {
    not_supported(instance, "fmi3SetIntervalDecimal", CLOCKS)
}

/// Not supported (clocks).
#[no_mangle]
pub unsafe extern "C" fn fmi3SetIntervalFraction(
    instance: fmi3Instance,
    _valueReferences: *const fmi3ValueReference,
    _nValueReferences: usize,
    _counters: *const fmi3UInt64,
    _resolutions: *const fmi3UInt64,
) -> fmi3Status {
    not_supported(instance, "fmi3SetIntervalFraction", CLOCKS)
}

/// Not supported (clocks).
#[no_mangle]
pub unsafe extern "C" fn fmi3SetShiftDecimal(
    instance: fmi3Instance,
    _valueReferences: *const fmi3ValueReference,
    _nValueReferences: usize,
    _shifts: *const fmi3Float64,
) -> fmi3Status {
    not_supported(instance, "fmi3SetShiftDecimal", CLOCKS)
}

/// Not supported (clocks).
#[no_mangle]
pub unsafe extern "C" fn fmi3SetShiftFraction(
    instance: fmi3Instance,
    _valueReferences: *const fmi3ValueReference,
    _nValueReferences: usize,
    _counters: *const fmi3UInt64,
    _resolutions: *const fmi3UInt64,
) -> fmi3Status {
    not_supported(instance, "fmi3SetShiftFraction", CLOCKS)
}

/// Not supported (Event Mode).
#[no_mangle]
pub unsafe extern "C" fn fmi3EvaluateDiscreteStates(instance: fmi3Instance) -> fmi3Status {
    not_supported(instance, "fmi3EvaluateDiscreteStates", EVENT_MODE)
}

/// Not supported (Event Mode).
#[no_mangle]
pub unsafe extern "C" fn fmi3UpdateDiscreteStates(
    instance: fmi3Instance,
    _discreteStatesNeedUpdate: *mut fmi3Boolean,
    _terminateSimulation: *mut fmi3Boolean,
    _nominalsOfContinuousStatesChanged: *mut fmi3Boolean,
    _valuesOfContinuousStatesChanged: *mut fmi3Boolean,
    _nextEventTimeDefined: *mut fmi3Boolean,
    _nextEventTime: *mut fmi3Float64,
) -> fmi3Status {
    not_supported(instance, "fmi3UpdateDiscreteStates", EVENT_MODE)
}

// ------------------------------------------------------------------------------------------
// Model Exchange: not supported (the FMU is Co-Simulation only); exported for completeness.
// ------------------------------------------------------------------------------------------

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterContinuousTimeMode(instance: fmi3Instance) -> fmi3Status {
    not_supported(instance, "fmi3EnterContinuousTimeMode", MODEL_EXCHANGE)
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3CompletedIntegratorStep(
    instance: fmi3Instance,
    _noSetFMUStatePriorToCurrentPoint: fmi3Boolean,
    _enterEventMode: *mut fmi3Boolean,
    _terminateSimulation: *mut fmi3Boolean,
) -> fmi3Status {
    not_supported(instance, "fmi3CompletedIntegratorStep", MODEL_EXCHANGE)
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3SetTime(instance: fmi3Instance, _time: fmi3Float64) -> fmi3Status {
    not_supported(instance, "fmi3SetTime", MODEL_EXCHANGE)
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3SetContinuousStates(
    instance: fmi3Instance,
    _continuousStates: *const fmi3Float64,
    _nContinuousStates: usize,
) -> fmi3Status {
    not_supported(instance, "fmi3SetContinuousStates", MODEL_EXCHANGE)
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetContinuousStateDerivatives(
    instance: fmi3Instance,
    _derivatives: *mut fmi3Float64,
    _nContinuousStates: usize,
) -> fmi3Status {
    not_supported(
        instance,
        "fmi3GetContinuousStateDerivatives",
        MODEL_EXCHANGE,
    )
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetEventIndicators(
    instance: fmi3Instance,
    _eventIndicators: *mut fmi3Float64,
    _nEventIndicators: usize,
) -> fmi3Status {
    not_supported(instance, "fmi3GetEventIndicators", MODEL_EXCHANGE)
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetContinuousStates(
    instance: fmi3Instance,
    _continuousStates: *mut fmi3Float64,
    _nContinuousStates: usize,
) -> fmi3Status {
    not_supported(instance, "fmi3GetContinuousStates", MODEL_EXCHANGE)
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetNominalsOfContinuousStates(
    instance: fmi3Instance,
    _nominals: *mut fmi3Float64,
    _nContinuousStates: usize,
) -> fmi3Status {
    not_supported(
        instance,
        "fmi3GetNominalsOfContinuousStates",
        MODEL_EXCHANGE,
    )
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetNumberOfEventIndicators(
    instance: fmi3Instance,
    _nEventIndicators: *mut usize,
) -> fmi3Status {
    not_supported(instance, "fmi3GetNumberOfEventIndicators", MODEL_EXCHANGE)
}

/// Not supported (Model Exchange).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetNumberOfContinuousStates(
    instance: fmi3Instance,
    _nContinuousStates: *mut usize,
) -> fmi3Status {
    not_supported(instance, "fmi3GetNumberOfContinuousStates", MODEL_EXCHANGE)
}

// ------------------------------------------------------------------------------------------
// Co-Simulation.
// ------------------------------------------------------------------------------------------

/// Not supported (Event Mode: Step Mode is entered directly by fmi3ExitInitializationMode).
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterStepMode(instance: fmi3Instance) -> fmi3Status {
    not_supported(instance, "fmi3EnterStepMode", EVENT_MODE)
}

/// Not supported (maxOutputDerivativeOrder is 0).
#[no_mangle]
pub unsafe extern "C" fn fmi3GetOutputDerivatives(
    instance: fmi3Instance,
    _valueReferences: *const fmi3ValueReference,
    _nValueReferences: usize,
    _orders: *const fmi3Int32,
    _values: *mut fmi3Float64,
    _nValues: usize,
) -> fmi3Status {
    guard(instance, Api::GetOutputDerivatives, |_| {
        unsupported("output derivatives (maxOutputDerivativeOrder is 0)")
    })
}

/// One communication step: `currentCommunicationPoint` must be the FMU's time and the step
/// size finite and > 0; the control ticks in the step run (see `model.rs`). The out-parameters
/// must not be NULL: `eventHandlingNeeded`, `terminateSimulation` and `earlyReturn` are always
/// false (no events, the FMU never asks to stop, never returns early), `lastSuccessfulTime` is
/// the FMU's time afterwards.
///
/// Bad inputs discard the step: fmi3Discard, the instance is exactly as before the call (every
/// output keeps its value, bit for bit), the time stays (`lastSuccessfulTime` =
/// `currentCommunicationPoint`) and the FMU stays in Step Mode. FMI 3.0 has no Step Discarded
/// state in Co-Simulation without early return, and a discarded call leaves the FMU in the state
/// it was in: the importer can fix the inputs and repeat the step from the same point, restore
/// an FMU state, or terminate.
#[no_mangle]
pub unsafe extern "C" fn fmi3DoStep(
    instance: fmi3Instance,
    currentCommunicationPoint: fmi3Float64,
    communicationStepSize: fmi3Float64,
    _noSetFMUStatePriorToCurrentPoint: fmi3Boolean,
    eventHandlingNeeded: *mut fmi3Boolean,
    terminateSimulation: *mut fmi3Boolean,
    earlyReturn: *mut fmi3Boolean,
    lastSuccessfulTime: *mut fmi3Float64,
) -> fmi3Status {
    guard(instance, Api::DoStep, |inst| {
        // Raw writes after the NULL checks: the importer may pass one flag for several.
        let flags = [
            (eventHandlingNeeded, "eventHandlingNeeded"),
            (terminateSimulation, "terminateSimulation"),
            (earlyReturn, "earlyReturn"),
        ];
        for (p, what) in flags {
            out(p, what)?;
        }
        out(lastSuccessfulTime, "lastSuccessfulTime")?;
        let result = inst.do_step(currentCommunicationPoint, communicationStepSize);
        for (p, _) in flags {
            p.write(false);
        }
        lastSuccessfulTime.write(inst.time());
        result
    })
}

// ------------------------------------------------------------------------------------------
// Scheduled Execution: not supported.
// ------------------------------------------------------------------------------------------

/// Not supported (Scheduled Execution).
#[no_mangle]
pub unsafe extern "C" fn fmi3ActivateModelPartition(
    instance: fmi3Instance,
    _clockReference: fmi3ValueReference,
    _activationTime: fmi3Float64,
) -> fmi3Status {
    not_supported(instance, "fmi3ActivateModelPartition", SCHEDULED_EXECUTION)
}

#[cfg(test)]
mod tests;
