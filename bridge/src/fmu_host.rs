//! The FMU master side: one Co-Simulation instance of an FMI 2.0 or FMI 3.0 FMU through rust-fmi
//! (the `fmi` crate), variables found by name in the modelDescription (README, "Variables the
//! bridge needs from the FMU"), statuses mapped to the `command.status` codes of PROTOCOL.md
//! ("Per-step messages").
//!
//! A rust-fmi instance is not `Send`: an [`FmuHost`] lives on the thread that loaded it (the
//! robot's own thread). The unzipped FMU lives as long as its import value, so the instance is
//! dropped (`fmiFreeInstance`) before the import. Dropping a host that was not terminated
//! terminates it first.

use fmi::fmi2::import::Fmi2Import;
use fmi::fmi2::instance::{CoSimulation as _, Common as _};
use fmi::fmi2::{Fmi2Error, Fmi2Res};
use fmi::fmi3::import::Fmi3Import;
use fmi::fmi3::{CoSimulation as _, Common as _, Fmi3Error, Fmi3Model as _, GetSet as _};
use fmi::traits::FmiImport as _;
use std::collections::HashMap;
use std::ffi::CString;
use std::path::{Path, PathBuf};

/// The FMI standard an FMU implements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FmiVersion {
    /// FMI 2.0.
    Fmi2,
    /// FMI 3.0.
    Fmi3,
}

/// The status of an FMU call, in the order of severity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FmuStatus {
    /// fmiOK.
    Ok,
    /// fmiWarning.
    Warning,
    /// fmiDiscard.
    Discard,
    /// fmiError.
    Error,
    /// fmiFatal.
    Fatal,
}

impl FmuStatus {
    /// The `command.status` code (PROTOCOL.md): 0 OK, 1 Warning, 2 Discard, 3 Error (and Fatal).
    pub fn code(self) -> u32 {
        match self {
            Self::Ok => 0,
            Self::Warning => 1,
            Self::Discard => 2,
            Self::Error | Self::Fatal => 3,
        }
    }

    /// Error or Fatal: the run must stop.
    pub fn is_error(self) -> bool {
        self >= Self::Error
    }
}

fn status2(r: Result<Fmi2Res, Fmi2Error>) -> FmuStatus {
    match r {
        Ok(Fmi2Res::OK) => FmuStatus::Ok,
        // Pending needs an asynchronous doStep, which the bridge never asks for.
        Ok(Fmi2Res::Warning | Fmi2Res::Pending) => FmuStatus::Warning,
        Err(Fmi2Error::Discard) => FmuStatus::Discard,
        Err(Fmi2Error::Error | Fmi2Error::TypesPlatformMismatch(_)) => FmuStatus::Error,
        Err(Fmi2Error::Fatal) => FmuStatus::Fatal,
    }
}

fn status3(r: Result<fmi::fmi3::Fmi3Res, Fmi3Error>) -> FmuStatus {
    match r {
        Ok(fmi::fmi3::Fmi3Res::OK) => FmuStatus::Ok,
        Ok(fmi::fmi3::Fmi3Res::Warning) => FmuStatus::Warning,
        Err(Fmi3Error::Discard) => FmuStatus::Discard,
        Err(Fmi3Error::Error) => FmuStatus::Error,
        Err(Fmi3Error::Fatal) => FmuStatus::Fatal,
    }
}

/// The type of a variable, as far as the bridge can set it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarType {
    /// FMI 2 Real / FMI 3 Float64.
    Float64,
    /// FMI 3 Float32.
    Float32,
    /// FMI 2 Integer / FMI 3 Int32.
    Int32,
    /// FMI 3 Int64.
    Int64,
    /// FMI 3 UInt32.
    UInt32,
    /// FMI 3 UInt64.
    UInt64,
    /// Boolean.
    Boolean,
    /// String.
    String,
    /// Anything else (enumerations, small integers, binaries, clocks, FMI 3 arrays): not
    /// settable or recordable here.
    Other,
}

/// The causality of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    /// parameter (and structuralParameter).
    Parameter,
    /// input.
    Input,
    /// output.
    Output,
    /// Anything else.
    Other,
}

/// A variable of the FMU.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Var {
    /// Its name in the modelDescription.
    pub name: String,
    /// Its value reference.
    pub vr: u32,
    /// Its type.
    pub ty: VarType,
    /// Its causality.
    pub causality: Causality,
}

/// What went wrong loading or driving the FMU.
#[derive(Debug, thiserror::Error)]
pub enum FmuError {
    /// No file at the path.
    #[error("FMU {0} does not exist (run `cargo xtask fmu` to package PreImpact.fmu)")]
    NotFound(PathBuf),
    /// rust-fmi could not read or unpack it.
    #[error("cannot import FMU {path}: {message}")]
    Import {
        /// The FMU.
        path: PathBuf,
        /// rust-fmi's error.
        message: String,
    },
    /// Neither FMI 2 nor FMI 3 Co-Simulation.
    #[error("FMU {path}: {message}")]
    Unsupported {
        /// The FMU.
        path: PathBuf,
        /// What is missing.
        message: String,
    },
    /// A variable the run needs is not in the modelDescription.
    #[error("the FMU has no variable {0:?}")]
    UnknownVariable(String),
    /// A variable with the wrong causality or type.
    #[error("FMU variable {name:?}: {message}")]
    BadVariable {
        /// The variable.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// A call returned Discard, Error or Fatal where only OK or Warning can continue.
    #[error("{call} returned {status:?}")]
    Call {
        /// The FMI call.
        call: String,
        /// Its status.
        status: FmuStatus,
    },
}

/// The instance and the import it was created from; fields drop in this order. Boxed: the
/// FMI 3 bindings table is kilobytes, built once per robot.
enum Inner {
    V2 {
        inst: Box<fmi::fmi2::instance::InstanceCS>,
        _import: Fmi2Import,
    },
    V3 {
        inst: Box<fmi::fmi3::instance::InstanceCS>,
        _import: Fmi3Import,
    },
}

/// One Co-Simulation instance with the robot's variables looked up.
pub struct FmuHost {
    inner: Inner,
    /// Every variable, in modelDescription order.
    vars: Vec<Var>,
    /// Name → index into `vars`.
    by_name: HashMap<String, usize>,
    /// `q[1..n]`.
    q: Vec<u32>,
    /// `dq[1..n]`.
    dq: Vec<u32>,
    /// `tau[1..n]`.
    tau: Vec<u32>,
    /// Set after Error/Fatal (no more calls but free) or terminate.
    done: bool,
    initialized: bool,
}

fn ok_or_call(call: &str, status: FmuStatus) -> Result<FmuStatus, FmuError> {
    if status <= FmuStatus::Warning {
        Ok(status)
    } else {
        Err(FmuError::Call {
            call: call.to_owned(),
            status,
        })
    }
}

impl FmuHost {
    /// Loads the FMU at `path` (FMI version from its modelDescription), instantiates it for
    /// Co-Simulation as `instance_name` with logging on, and looks up `q`, `dq`, `tau`.
    pub fn load(path: &Path, instance_name: &str) -> Result<Self, FmuError> {
        if !path.is_file() {
            return Err(FmuError::NotFound(path.to_owned()));
        }
        let import_err = |e: fmi::Error| FmuError::Import {
            path: path.to_owned(),
            message: e.to_string(),
        };
        let peek = fmi::import::peek_descr_path(path).map_err(import_err)?;
        let unsupported = |message: String| FmuError::Unsupported {
            path: path.to_owned(),
            message,
        };
        let (inner, vars) = if peek.fmi_version.starts_with("2.") {
            let import: Fmi2Import = fmi::import::from_path(path).map_err(import_err)?;
            let md = import.model_description();
            if md.co_simulation.is_none() {
                return Err(unsupported("no FMI 2 Co-Simulation interface".into()));
            }
            let vars = vars2(md);
            let inst = import
                .instantiate_cs(instance_name, false, true)
                .map_err(import_err)?;
            (
                Inner::V2 {
                    inst: Box::new(inst),
                    _import: import,
                },
                vars,
            )
        } else if peek.fmi_version.starts_with("3.") {
            let import: Fmi3Import = fmi::import::from_path(path).map_err(import_err)?;
            let md = import.model_description();
            if md.co_simulation.is_none() {
                return Err(unsupported("no FMI 3 Co-Simulation interface".into()));
            }
            let vars = vars3(md);
            // No event mode, no early return, no intermediate update.
            let inst = import
                .instantiate_cs(instance_name, false, true, false, false, &[])
                .map_err(import_err)?;
            (
                Inner::V3 {
                    inst: Box::new(inst),
                    _import: import,
                },
                vars,
            )
        } else {
            return Err(unsupported(format!(
                "fmiVersion {:?} is neither 2.x nor 3.x",
                peek.fmi_version
            )));
        };
        let by_name = vars
            .iter()
            .enumerate()
            .map(|(i, v)| (v.name.clone(), i))
            .collect();
        let mut host = Self {
            inner,
            vars,
            by_name,
            q: Vec::new(),
            dq: Vec::new(),
            tau: Vec::new(),
            done: false,
            initialized: false,
        };
        let n = (1..)
            .take_while(|i| host.by_name.contains_key(&format!("q[{i}]")))
            .count();
        if n == 0 {
            return Err(FmuError::UnknownVariable("q[1]".into()));
        }
        for i in 1..=n {
            let q = host.var_of(&format!("q[{i}]"), Causality::Input, VarType::Float64)?;
            let dq = host.var_of(&format!("dq[{i}]"), Causality::Input, VarType::Float64)?;
            let tau = host.var_of(&format!("tau[{i}]"), Causality::Output, VarType::Float64)?;
            host.q.push(q.vr);
            host.dq.push(dq.vr);
            host.tau.push(tau.vr);
        }
        Ok(host)
    }

    /// The FMI version.
    pub fn version(&self) -> FmiVersion {
        match self.inner {
            Inner::V2 { .. } => FmiVersion::Fmi2,
            Inner::V3 { .. } => FmiVersion::Fmi3,
        }
    }

    /// The joint count n: the number of consecutive `q[1..n]` inputs.
    pub fn joints(&self) -> usize {
        self.q.len()
    }

    /// The variable `name`.
    pub fn var(&self, name: &str) -> Result<&Var, FmuError> {
        self.by_name
            .get(name)
            .map(|&i| &self.vars[i])
            .ok_or_else(|| FmuError::UnknownVariable(name.to_owned()))
    }

    /// Every variable, in modelDescription order.
    pub fn variables(&self) -> &[Var] {
        &self.vars
    }

    /// The variable `name`, checked to have `causality` and `ty`.
    pub fn var_of(&self, name: &str, causality: Causality, ty: VarType) -> Result<Var, FmuError> {
        let v = self.var(name)?;
        if v.causality != causality {
            return Err(FmuError::BadVariable {
                name: name.to_owned(),
                message: format!("causality {:?}, expected {causality:?}", v.causality),
            });
        }
        if v.ty != ty {
            return Err(FmuError::BadVariable {
                name: name.to_owned(),
                message: format!("type {:?}, expected {ty:?}", v.ty),
            });
        }
        Ok(v.clone())
    }

    /// An input `name` of an integer type (for `impact.request`, `impact.repetitions`).
    pub fn integer_input(&self, name: &str) -> Result<Var, FmuError> {
        let v = self.var(name)?.clone();
        let integer = matches!(
            v.ty,
            VarType::Int32 | VarType::Int64 | VarType::UInt32 | VarType::UInt64
        );
        if v.causality != Causality::Input || !integer {
            return Err(FmuError::BadVariable {
                name: name.to_owned(),
                message: format!("{:?} {:?}, expected an integer input", v.causality, v.ty),
            });
        }
        Ok(v)
    }

    /// Sets parameter (or input) `name` from a JSON value whose type must fit the variable's
    /// (README, "Run file": number → Real/Float, integer → Integer/Int, bool → Boolean,
    /// string → String). Call before [`Self::initialize`].
    pub fn set_parameter(&mut self, name: &str, value: &serde_json::Value) -> Result<(), FmuError> {
        let v = self.var(name)?.clone();
        if !matches!(v.causality, Causality::Parameter | Causality::Input) {
            return Err(FmuError::BadVariable {
                name: name.to_owned(),
                message: format!("causality {:?}, not a parameter or input", v.causality),
            });
        }
        let mismatch = |want: &str| FmuError::BadVariable {
            name: name.to_owned(),
            message: format!("{:?} needs {want}, got {value}", v.ty),
        };
        let call = format!("set {name}");
        match v.ty {
            VarType::Float64 | VarType::Float32 => {
                let x = value.as_f64().ok_or_else(|| mismatch("a number"))?;
                if !x.is_finite() {
                    return Err(mismatch("a finite number"));
                }
                let s = self.set_real_typed(&v, x);
                ok_or_call(&call, s)?;
            }
            VarType::Int32 | VarType::Int64 | VarType::UInt32 | VarType::UInt64 => {
                let x = value.as_i64().ok_or_else(|| mismatch("an integer"))?;
                let s = self
                    .set_integer(&v, x)
                    .ok_or_else(|| mismatch("an integer in range"))?;
                ok_or_call(&call, s)?;
            }
            VarType::Boolean => {
                let b = value.as_bool().ok_or_else(|| mismatch("a bool"))?;
                let s = self.set_boolean(&v, b);
                ok_or_call(&call, s)?;
            }
            VarType::String => {
                let s = value.as_str().ok_or_else(|| mismatch("a string"))?;
                let c = CString::new(s).map_err(|_| mismatch("a string without NUL"))?;
                let r = match &mut self.inner {
                    Inner::V2 { inst, .. } => inst
                        .set_string(&[v.vr], &[c])
                        .map_or_else(|e| status2(Err(e)), |()| FmuStatus::Ok),
                    Inner::V3 { inst, .. } => inst
                        .set_string(&[v.vr], &[c])
                        .map_or_else(|e| status3(Err(e)), |_| FmuStatus::Ok),
                };
                ok_or_call(&call, r)?;
            }
            VarType::Other => return Err(mismatch("a supported type")),
        }
        Ok(())
    }

    fn set_real_typed(&mut self, v: &Var, x: f64) -> FmuStatus {
        match &mut self.inner {
            Inner::V2 { inst, .. } => status2(inst.set_real(&[v.vr], &[x])),
            Inner::V3 { inst, .. } => match v.ty {
                VarType::Float32 => status3(inst.set_float32(&[v.vr], &[x as f32])),
                _ => status3(inst.set_float64(&[v.vr], &[x])),
            },
        }
    }

    /// Sets a Real/Float64 variable.
    pub fn set_real(&mut self, v: &Var, x: f64) -> FmuStatus {
        self.set_real_typed(v, x)
    }

    /// Sets an integer variable of whichever width it has; `None` if `x` does not fit.
    pub fn set_integer(&mut self, v: &Var, x: i64) -> Option<FmuStatus> {
        Some(match &mut self.inner {
            Inner::V2 { inst, .. } => status2(inst.set_integer(&[v.vr], &[i32::try_from(x).ok()?])),
            Inner::V3 { inst, .. } => match v.ty {
                VarType::Int32 => status3(inst.set_int32(&[v.vr], &[i32::try_from(x).ok()?])),
                VarType::Int64 => status3(inst.set_int64(&[v.vr], &[x])),
                VarType::UInt32 => status3(inst.set_uint32(&[v.vr], &[u32::try_from(x).ok()?])),
                VarType::UInt64 => status3(inst.set_uint64(&[v.vr], &[u64::try_from(x).ok()?])),
                _ => return None,
            },
        })
    }

    /// Reads an integer variable of whichever width it has.
    pub fn get_integer(&mut self, v: &Var) -> Result<i64, FmuError> {
        let fail = |status| FmuError::Call {
            call: format!("get {}", v.name),
            status,
        };
        match &mut self.inner {
            Inner::V2 { inst, .. } => {
                let mut x = [0];
                let s = status2(inst.get_integer(&[v.vr], &mut x));
                if s > FmuStatus::Warning {
                    return Err(fail(s));
                }
                Ok(x[0].into())
            }
            Inner::V3 { inst, .. } => {
                let s = match v.ty {
                    VarType::Int32 => {
                        let mut x = [0];
                        status3(inst.get_int32(&[v.vr], &mut x))
                            .le(&FmuStatus::Warning)
                            .then(|| i64::from(x[0]))
                    }
                    VarType::Int64 => {
                        let mut x = [0];
                        status3(inst.get_int64(&[v.vr], &mut x))
                            .le(&FmuStatus::Warning)
                            .then_some(x[0])
                    }
                    VarType::UInt32 => {
                        let mut x = [0];
                        status3(inst.get_uint32(&[v.vr], &mut x))
                            .le(&FmuStatus::Warning)
                            .then(|| i64::from(x[0]))
                    }
                    VarType::UInt64 => {
                        let mut x = [0];
                        status3(inst.get_uint64(&[v.vr], &mut x))
                            .le(&FmuStatus::Warning)
                            .then(|| i64::try_from(x[0]).unwrap_or(i64::MAX))
                    }
                    _ => None,
                };
                s.ok_or_else(|| fail(FmuStatus::Error))
            }
        }
    }

    /// Sets a Boolean variable.
    pub fn set_boolean(&mut self, v: &Var, b: bool) -> FmuStatus {
        match &mut self.inner {
            Inner::V2 { inst, .. } => status2(inst.set_boolean(&[v.vr], &[i32::from(b)])),
            Inner::V3 { inst, .. } => status3(inst.set_boolean(&[v.vr], &[b])),
        }
    }

    /// Initializes at `t0` s with inputs `q`, `dq` (PROTOCOL.md, "initialize"): setup /
    /// enter initialization mode, set the inputs, exit initialization mode.
    pub fn initialize(&mut self, t0: f64, q: &[f64], dq: &[f64]) -> Result<FmuStatus, FmuError> {
        let mut worst = FmuStatus::Ok;
        match &mut self.inner {
            Inner::V2 { inst, .. } => {
                worst = worst.max(ok_or_call(
                    "fmi2SetupExperiment",
                    status2(inst.setup_experiment(None, t0, None)),
                )?);
                worst = worst.max(ok_or_call(
                    "fmi2EnterInitializationMode",
                    status2(inst.enter_initialization_mode()),
                )?);
            }
            Inner::V3 { inst, .. } => {
                worst = worst.max(ok_or_call(
                    "fmi3EnterInitializationMode",
                    status3(inst.enter_initialization_mode(None, t0, None)),
                )?);
            }
        }
        worst = worst.max(ok_or_call("set q, dq", self.set_inputs(q, dq))?);
        let exit = match &mut self.inner {
            Inner::V2 { inst, .. } => status2(inst.exit_initialization_mode()),
            Inner::V3 { inst, .. } => status3(inst.exit_initialization_mode()),
        };
        if exit.is_error() {
            self.done = true;
        }
        worst = worst.max(ok_or_call("fmiExitInitializationMode", exit)?);
        self.initialized = true;
        Ok(worst)
    }

    /// Sets the inputs `q`, `dq` (n each); the worse of the two statuses.
    pub fn set_inputs(&mut self, q: &[f64], dq: &[f64]) -> FmuStatus {
        match &mut self.inner {
            Inner::V2 { inst, .. } => {
                status2(inst.set_real(&self.q, q)).max(status2(inst.set_real(&self.dq, dq)))
            }
            Inner::V3 { inst, .. } => {
                status3(inst.set_float64(&self.q, q)).max(status3(inst.set_float64(&self.dq, dq)))
            }
        }
    }

    /// One communication step from `t` over `h` s. After Error or Fatal the instance takes no
    /// more calls but terminate (Error) / free.
    pub fn do_step(&mut self, t: f64, h: f64) -> FmuStatus {
        let s = match &mut self.inner {
            Inner::V2 { inst, .. } => status2(inst.do_step(t, h, true)),
            Inner::V3 { inst, .. } => {
                let (mut event, mut terminate, mut early) = (false, false, false);
                let mut last = t;
                status3(inst.do_step(
                    t,
                    h,
                    true,
                    &mut event,
                    &mut terminate,
                    &mut early,
                    &mut last,
                ))
            }
        };
        if s == FmuStatus::Fatal {
            self.done = true;
        }
        s
    }

    /// Reads `tau[1..n]` into `out`.
    pub fn get_tau(&mut self, out: &mut [f64]) -> FmuStatus {
        match &mut self.inner {
            Inner::V2 { inst, .. } => status2(inst.get_real(&self.tau, out)),
            Inner::V3 { inst, .. } => status3(inst.get_float64(&self.tau, out)),
        }
    }

    /// Terminates the instance (once; not after Fatal). It is freed when the host is dropped.
    pub fn terminate(&mut self) -> FmuStatus {
        if self.done {
            return FmuStatus::Ok;
        }
        self.done = true;
        if !self.initialized {
            // Instantiated only: fmiTerminate is not allowed, fmiFreeInstance is.
            return FmuStatus::Ok;
        }
        match &mut self.inner {
            Inner::V2 { inst, .. } => status2(inst.terminate()),
            Inner::V3 { inst, .. } => status3(inst.terminate()),
        }
    }
}

/// One value read by [`FmuHost::read`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// Real / Float64.
    Float64(f64),
    /// Float32.
    Float32(f32),
    /// Integer / Int32 / Int64.
    Int(i64),
    /// UInt32 / UInt64.
    UInt(u64),
    /// Boolean.
    Boolean(bool),
}

/// The value-reference list of one type and its read buffer.
#[derive(Debug, Clone, Default)]
struct Group<T> {
    vrs: Vec<u32>,
    values: Vec<T>,
    /// Whether the last read of this group succeeded (OK or Warning).
    valid: bool,
}

impl<T: Default + Clone> Group<T> {
    /// Adds `vr`; its index in the group.
    fn push(&mut self, vr: u32) -> usize {
        self.vrs.push(vr);
        self.values.push(T::default());
        self.vrs.len() - 1
    }
}

/// Which group a variable of a [`Values`] set is in, and where.
#[derive(Debug, Clone, Copy)]
enum Slot {
    Float64(usize),
    Float32(usize),
    Int32(usize),
    Int64(usize),
    UInt32(usize),
    UInt64(usize),
    Boolean(usize),
}

/// A fixed set of variables whose values [`FmuHost::read`] fetches with one get call per
/// type: the value-reference lists and buffers are built once, a read allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Values {
    slots: Vec<Slot>,
    float64: Group<f64>,
    float32: Group<f32>,
    int32: Group<i32>,
    int64: Group<i64>,
    uint32: Group<u32>,
    uint64: Group<u64>,
    boolean: Group<bool>,
    /// FMI 2's `fmi2Boolean` buffer for `boolean`.
    boolean2: Vec<i32>,
}

impl Values {
    /// The set of `vars`, in this order; String and Other variables are refused.
    pub fn new<'a>(vars: impl IntoIterator<Item = &'a Var>) -> Result<Self, FmuError> {
        let mut s = Self::default();
        for v in vars {
            let slot = match v.ty {
                VarType::Float64 => Slot::Float64(s.float64.push(v.vr)),
                VarType::Float32 => Slot::Float32(s.float32.push(v.vr)),
                VarType::Int32 => Slot::Int32(s.int32.push(v.vr)),
                VarType::Int64 => Slot::Int64(s.int64.push(v.vr)),
                VarType::UInt32 => Slot::UInt32(s.uint32.push(v.vr)),
                VarType::UInt64 => Slot::UInt64(s.uint64.push(v.vr)),
                VarType::Boolean => Slot::Boolean(s.boolean.push(v.vr)),
                VarType::String | VarType::Other => {
                    return Err(FmuError::BadVariable {
                        name: v.name.clone(),
                        message: format!("type {:?} cannot be read as a number", v.ty),
                    })
                }
            };
            s.slots.push(slot);
        }
        s.boolean2 = vec![0; s.boolean.vrs.len()];
        Ok(s)
    }

    /// Number of variables.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The `i`-th variable's value from the last read; `None` if its type's get call failed
    /// (or none was made yet).
    pub fn get(&self, i: usize) -> Option<Value> {
        fn at<T: Copy>(g: &Group<T>, j: usize) -> Option<T> {
            g.valid.then(|| g.values[j])
        }
        match self.slots[i] {
            Slot::Float64(j) => at(&self.float64, j).map(Value::Float64),
            Slot::Float32(j) => at(&self.float32, j).map(Value::Float32),
            Slot::Int32(j) => at(&self.int32, j).map(|x| Value::Int(x.into())),
            Slot::Int64(j) => at(&self.int64, j).map(Value::Int),
            Slot::UInt32(j) => at(&self.uint32, j).map(|x| Value::UInt(x.into())),
            Slot::UInt64(j) => at(&self.uint64, j).map(Value::UInt),
            Slot::Boolean(j) => at(&self.boolean, j).map(Value::Boolean),
        }
    }

    /// Marks every value as not read.
    pub fn invalidate(&mut self) {
        self.float64.valid = false;
        self.float32.valid = false;
        self.int32.valid = false;
        self.int64.valid = false;
        self.uint32.valid = false;
        self.uint64.valid = false;
        self.boolean.valid = false;
    }
}

/// One get call for a non-empty group; marks it valid on OK / Warning.
fn read_group<T>(g: &mut Group<T>, get: impl FnOnce(&[u32], &mut [T]) -> FmuStatus) -> FmuStatus {
    if g.vrs.is_empty() {
        return FmuStatus::Ok;
    }
    let s = get(&g.vrs, &mut g.values);
    g.valid = s <= FmuStatus::Warning;
    s
}

impl FmuHost {
    /// Reads `values` with one get call per type present (allocation-free); the worst status.
    /// A type whose call fails reads as `None` ([`Values::get`]). Not after Fatal.
    pub fn read(&mut self, values: &mut Values) -> FmuStatus {
        let Values {
            float64,
            float32,
            int32,
            int64,
            uint32,
            uint64,
            boolean,
            boolean2,
            ..
        } = values;
        match &mut self.inner {
            Inner::V2 { inst, .. } => {
                let mut s = read_group(float64, |r, v| status2(inst.get_real(r, v)));
                s = s.max(read_group(int32, |r, v| status2(inst.get_integer(r, v))));
                s = s.max(read_group(boolean, |r, v| {
                    let st = status2(inst.get_boolean(r, boolean2));
                    for (b, x) in v.iter_mut().zip(boolean2.iter()) {
                        *b = *x != 0;
                    }
                    st
                }));
                // FMI 2 has no other types (vars2 never makes them): those groups are empty.
                s
            }
            Inner::V3 { inst, .. } => {
                let mut s = read_group(float64, |r, v| status3(inst.get_float64(r, v)));
                s = s.max(read_group(float32, |r, v| status3(inst.get_float32(r, v))));
                s = s.max(read_group(int32, |r, v| status3(inst.get_int32(r, v))));
                s = s.max(read_group(int64, |r, v| status3(inst.get_int64(r, v))));
                s = s.max(read_group(uint32, |r, v| status3(inst.get_uint32(r, v))));
                s = s.max(read_group(uint64, |r, v| status3(inst.get_uint64(r, v))));
                s.max(read_group(boolean, |r, v| status3(inst.get_boolean(r, v))))
            }
        }
    }
}

impl Drop for FmuHost {
    fn drop(&mut self) {
        let s = self.terminate();
        if s > FmuStatus::Warning {
            log::warn!("fmiTerminate returned {s:?}");
        }
    }
}

fn vars2(md: &fmi::fmi2::schema::Fmi2ModelDescription) -> Vec<Var> {
    use fmi::fmi2::schema::{Causality as C, ScalarVariableElement as E};
    md.get_model_variables()
        .map(|v| {
            let ty = match v.elem {
                E::Real(_) => VarType::Float64,
                E::Integer(_) => VarType::Int32,
                E::Boolean(_) => VarType::Boolean,
                E::String => VarType::String,
                E::Enumeration => VarType::Other,
            };
            let causality = match v.causality {
                C::Parameter => Causality::Parameter,
                C::Input => Causality::Input,
                C::Output => Causality::Output,
                _ => Causality::Other,
            };
            Var {
                name: v.name.clone(),
                vr: v.value_reference,
                ty,
                causality,
            }
        })
        .collect()
}

fn vars3(md: &fmi::fmi3::schema::Fmi3ModelDescription) -> Vec<Var> {
    use fmi::fmi3::schema::{ArrayableVariableTrait as _, Causality as C, Variable as V};
    md.model_variables
        .variables
        .iter()
        .map(|v| {
            // An array (a `Dimension`) holds several values under one value reference: the
            // scalar calls here would pass too short a buffer.
            let (ty, scalar) = match v {
                V::Float64(x) => (VarType::Float64, x.dimensions().is_empty()),
                V::Float32(x) => (VarType::Float32, x.dimensions().is_empty()),
                V::Int32(x) => (VarType::Int32, x.dimensions().is_empty()),
                V::Int64(x) => (VarType::Int64, x.dimensions().is_empty()),
                V::UInt32(x) => (VarType::UInt32, x.dimensions().is_empty()),
                V::UInt64(x) => (VarType::UInt64, x.dimensions().is_empty()),
                V::Boolean(x) => (VarType::Boolean, x.dimensions().is_empty()),
                V::String(x) => (VarType::String, x.dimensions().is_empty()),
                _ => (VarType::Other, true),
            };
            let a: &dyn fmi::fmi3::schema::AbstractVariableTrait = match v {
                V::Int8(x) => x,
                V::UInt8(x) => x,
                V::Int16(x) => x,
                V::UInt16(x) => x,
                V::Int32(x) => x,
                V::UInt32(x) => x,
                V::Int64(x) => x,
                V::UInt64(x) => x,
                V::Float32(x) => x,
                V::Float64(x) => x,
                V::Boolean(x) => x,
                V::String(x) => x,
                V::Binary(x) => x,
                V::Clock(x) => x,
            };
            let causality = match a.causality() {
                C::Parameter | C::StructuralParameter => Causality::Parameter,
                C::Input => Causality::Input,
                C::Output => Causality::Output,
                _ => Causality::Other,
            };
            Var {
                name: a.name().to_owned(),
                vr: a.value_reference(),
                ty: if scalar { ty } else { VarType::Other },
                causality,
            }
        })
        .collect()
}

// ------------------------------------------------------------------------------------------
// FMU log messages → stderr with the robot id (the thread's name).
// ------------------------------------------------------------------------------------------

/// Writes the FMU's messages (rust-fmi forwards FMI 2 ones from module `logger`, FMI 3 ones
/// from `fmu`) and other warnings to stderr, prefixed with the thread's name: the robot id.
struct StderrLogger;

static LOGGER: StderrLogger = StderrLogger;

impl log::Log for StderrLogger {
    fn enabled(&self, _: &log::Metadata) -> bool {
        true
    }

    fn log(&self, record: &log::Record) {
        let from_fmu = matches!(record.module_path(), Some("logger" | "fmu"));
        // rust-fmi logs an FMI 2 Discard's message at Trace; its own tracing is noise.
        if !from_fmu && record.level() > log::Level::Warn {
            return;
        }
        let thread = std::thread::current();
        let who = thread.name().unwrap_or("bridge");
        eprintln!("[{who}] {} {}", record.level(), record.args());
    }

    fn flush(&self) {}
}

/// Installs the stderr logger once (later calls, or another logger already set, do nothing).
pub fn install_logger() {
    if log::set_logger(&LOGGER).is_ok() {
        log::set_max_level(log::LevelFilter::Trace);
    }
}
