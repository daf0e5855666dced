//! What the FMI 2.0 and FMI 3.0 C ABIs share (STYLE.md items 11 and 13): the registry of live
//! instances, the one guard of every entry point, pointer conversions, and the bodies of the
//! calls both standards define alike (debug logging, value loops, FMU states, the checks of
//! instantiation). Each glue file (`fmi2.rs`, `fmi3.rs`) keeps what differs: its C types, its
//! mask table, its names and its logger. It implements [`Face`] to plug those in here.
//!
//! The guard: NULL and liveness check (each face keeps a [`Registry`] of the instances it handed
//! out, so that a double free, a stale pointer or an instance of the other FMI version is an
//! error, not undefined behaviour), then the face's state mask (logging "fmi3DoStep: Illegal
//! call sequence (in state ...)"), then `catch_unwind` so that no panic crosses the ABI, then
//! the one escalation rule [`Instance::escalate`]: Error → `Terminated`, Fatal → `StartAndEnd`.

use crate::instance::{Instance, InstanceSnapshot, Logger, Problem, State, StateMask, Status};
use crate::model::ModelError;
use std::ffi::{c_char, c_void, CStr, CString};
use std::fmt::Display;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::ptr::null_mut;
use std::sync::{Mutex, MutexGuard};

/// One FMI version's C ABI, as the shared glue needs it.
pub(crate) trait Face {
    /// The entry points, for the mask table and messages (`Display` gives the C name).
    type Api: Copy + Display;
    /// The instances this face handed out and has not freed.
    fn registry() -> &'static Registry;
    /// The states in which `api` may be called (the face's table).
    fn allowed(api: Self::Api) -> StateMask;
    /// The standard's spelling of the FMU state parameter (`FMUstate`, `FMUState`), for messages.
    const FMU_STATE: &'static str;
    /// The standard's name of a lifecycle state, for messages.
    fn state_name(state: State) -> String {
        format!("{state:?}")
    }
}

/// Addresses of the live instances of one face, each with whether a call is using it.
pub(crate) struct Registry(Mutex<Vec<(usize, bool)>>);

impl Registry {
    /// An empty registry (for a `static`).
    pub(crate) const fn new() -> Registry {
        Registry(Mutex::new(Vec::new()))
    }

    fn lock(&self) -> MutexGuard<'_, Vec<(usize, bool)>> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The instance behind `c`, or `None` for NULL and for anything this registry does not hold.
    ///
    /// # Safety
    /// The importer uses an instance from one thread at a time (FMI's rule), and no call is
    /// using it (tests only; entry points go through [`Registry::take`]).
    #[cfg(test)]
    pub(crate) unsafe fn get<'a>(&self, c: *mut c_void) -> Option<&'a mut Instance> {
        if c.is_null() || !self.lock().iter().any(|(p, _)| *p == c as usize) {
            return None;
        }
        Some(&mut *(c as *mut Instance))
    }

    /// The instance behind `c` for the length of one call, or `None` for NULL, for anything
    /// this registry does not hold, and for an instance a call is using already (a logger
    /// callback calling back into the FMU): the one `&mut Instance` is never aliased.
    ///
    /// # Safety
    /// The importer uses an instance from one thread at a time (FMI's rule).
    unsafe fn take(&'static self, c: *mut c_void) -> Option<Lease> {
        if c.is_null() {
            return None;
        }
        let mut live = self.lock();
        let entry = live.iter_mut().find(|(p, _)| *p == c as usize)?;
        if entry.1 {
            return None;
        }
        entry.1 = true;
        Some(Lease {
            registry: self,
            addr: c as usize,
        })
    }

    fn release(&self, addr: usize) {
        if let Some(entry) = self.lock().iter_mut().find(|(p, _)| *p == addr) {
            entry.1 = false;
        }
    }

    fn adopt(&self, inst: Instance) -> *mut c_void {
        let p = Box::into_raw(Box::new(inst));
        self.lock().push((p as usize, false));
        p.cast()
    }
}

/// One call's hold on an instance (see [`Registry::take`]); released when dropped.
struct Lease {
    registry: &'static Registry,
    addr: usize,
}

impl Lease {
    /// The instance, for as long as the lease lives.
    ///
    /// # Safety
    /// The address is a live instance of the registry (it was found there), and while the
    /// lease is out no other call can take it, so the reference is the only one.
    unsafe fn instance(&mut self) -> &mut Instance {
        &mut *(self.addr as *mut Instance)
    }
}

impl Drop for Lease {
    fn drop(&mut self) {
        self.registry.release(self.addr);
    }
}

/// A live instance of face `F`, or `None` (see [`Registry::get`]; tests only).
#[cfg(test)]
pub(crate) unsafe fn instance<'a, F: Face>(c: *mut c_void) -> Option<&'a mut Instance> {
    F::registry().get(c)
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Runs `body` under `catch_unwind`, logs a failure with the function's name and escalates.
pub(crate) fn run(
    inst: &mut Instance,
    api: impl Display,
    body: impl FnOnce(&mut Instance) -> Result<(), Problem>,
) -> Status {
    let status = match catch_unwind(AssertUnwindSafe(|| body(&mut *inst))) {
        Ok(Ok(())) => Status::Ok,
        Ok(Err(p)) => {
            inst.log(p.status, &format!("{api}: {}", p.message));
            p.status
        }
        Err(payload) => {
            let m = panic_message(payload.as_ref());
            inst.log(Status::Fatal, &format!("{api}: internal error: {m}"));
            Status::Fatal
        }
    };
    inst.escalate(status)
}

fn illegal<F: Face>(inst: &Instance, api: F::Api) {
    inst.log(
        Status::Error,
        &format!(
            "{api}: Illegal call sequence (in state {})",
            F::state_name(inst.state)
        ),
    );
}

/// The one guard of every entry point with an instance: NULL/liveness, state mask, catch_unwind.
pub(crate) unsafe fn guard<F: Face>(
    c: *mut c_void,
    api: F::Api,
    body: impl FnOnce(&mut Instance) -> Result<(), Problem>,
) -> Status {
    let Some(mut lease) = F::registry().take(c) else {
        return Status::Error;
    };
    let inst = lease.instance();
    if inst.state.bit() & F::allowed(api) == 0 {
        illegal::<F>(inst, api);
        return inst.escalate(Status::Error);
    }
    run(inst, api, body)
}

/// Frees an instance and the FMU states it owns. NULL, unknown or freed pointers are ignored; in
/// a state the table forbids (after Fatal) the call is logged and nothing is freed.
pub(crate) unsafe fn free_instance<F: Face>(c: *mut c_void, api: F::Api) {
    let Some(mut lease) = F::registry().take(c) else {
        return;
    };
    let inst = lease.instance();
    if inst.state.bit() & F::allowed(api) == 0 {
        illegal::<F>(inst, api);
        return;
    }
    F::registry().lock().retain(|(p, _)| *p != c as usize);
    drop(lease);
    let inst = Box::from_raw(c as *mut Instance);
    let _ = catch_unwind(AssertUnwindSafe(move || {
        for s in &inst.fmu_states {
            drop(Box::from_raw(*s as *mut InstanceSnapshot));
        }
        drop(inst);
    }));
}

/// What a checked instantiation call gives [`Instance::new`].
pub(crate) struct Setup {
    /// The instance name.
    pub(crate) name: String,
    /// Whether `Ok`-level messages are logged.
    pub(crate) logging_on: bool,
    /// Whether logging off means no messages at all (FMI 3).
    pub(crate) silent_when_off: bool,
    /// The FMU's resources directory, if the importer passed one.
    pub(crate) resources: Option<PathBuf>,
    /// A warning to log once the instance exists.
    pub(crate) notice: Option<String>,
}

/// Logs a refused instantiation with the function's name; always NULL.
pub(crate) fn refuse(logger: &Logger, api: impl Display, message: &str) -> *mut c_void {
    logger(
        Status::Error,
        "logStatusError",
        &format!("{api}: {message}"),
    );
    null_mut()
}

/// The common end of every instantiation: `check` validates the arguments (the reason of a
/// refusal is logged and gives NULL), then the instance is built and registered, all under
/// `catch_unwind`.
pub(crate) fn instantiate<F: Face>(
    api: F::Api,
    logger: Logger,
    check: impl FnOnce() -> Result<Setup, String>,
) -> *mut c_void {
    catch_unwind(AssertUnwindSafe(move || match check() {
        Ok(s) => {
            let mut inst = Instance::new(&s.name, s.logging_on, logger, s.resources);
            inst.silent_when_off = s.silent_when_off;
            if let Some(n) = &s.notice {
                inst.log(Status::Warning, &format!("{api}: {n}"));
            }
            F::registry().adopt(inst)
        }
        Err(message) => refuse(&logger, api, &message),
    }))
    .unwrap_or(null_mut())
}

/// A C string argument as a log message shows it: quoted, or "NULL or invalid UTF-8".
pub(crate) fn shown(s: Option<&str>) -> String {
    match s {
        Some(s) => format!("{s:?}"),
        None => "NULL or invalid UTF-8".to_owned(),
    }
}

/// `instanceName`: a UTF-8 string with a character that is not white space (both standards).
pub(crate) unsafe fn check_name(name: *const c_char) -> Result<String, String> {
    match string(name) {
        Some(n) if !n.trim().is_empty() => Ok(n.to_owned()),
        received => Err(format!(
            "instanceName must be a non-empty UTF-8 string with a character that is not white space, received {}",
            shown(received)
        )),
    }
}

/// The GUID (FMI 2 `fmuGUID`) or instantiation token (FMI 3) must be that of the variable table.
pub(crate) unsafe fn check_token(what: &str, token: *const c_char) -> Result<(), String> {
    let expected = crate::variables::guid();
    match string(token) {
        Some(t) if t == expected => Ok(()),
        received => Err(format!(
            "{what}: expected {expected}, received {}",
            shown(received)
        )),
    }
}

// ------------------------------------------------------------------------------------------
// Pointer conversions.
// ------------------------------------------------------------------------------------------

/// `n` values at `p`; NULL is an error unless `n` is 0.
pub(crate) unsafe fn slice<'a, T>(p: *const T, n: usize, what: &str) -> Result<&'a [T], Problem> {
    if n == 0 {
        Ok(&[])
    } else if p.is_null() {
        Err(Problem::error(format!("{what} is NULL (for {n} values)")))
    } else {
        Ok(std::slice::from_raw_parts(p, n))
    }
}

/// `n` writable values at `p`; NULL is an error unless `n` is 0.
pub(crate) unsafe fn slice_mut<'a, T>(
    p: *mut T,
    n: usize,
    what: &str,
) -> Result<&'a mut [T], Problem> {
    if n == 0 {
        Ok(&mut [])
    } else if p.is_null() {
        Err(Problem::error(format!("{what} is NULL (for {n} values)")))
    } else {
        Ok(std::slice::from_raw_parts_mut(p, n))
    }
}

/// An out-parameter; NULL is an error.
pub(crate) unsafe fn out<'a, T>(p: *mut T, what: &str) -> Result<&'a mut T, Problem> {
    p.as_mut()
        .ok_or_else(|| Problem::error(format!("{what} is NULL")))
}

/// A NUL-terminated UTF-8 string, or `None` for NULL or invalid UTF-8.
pub(crate) unsafe fn string<'a>(p: *const c_char) -> Option<&'a str> {
    if p.is_null() {
        None
    } else {
        CStr::from_ptr(p).to_str().ok()
    }
}

/// `s` as a C string (a NUL inside becomes a space).
pub(crate) fn cstring(s: &str) -> CString {
    CString::new(s.replace('\0', " ")).unwrap_or_default()
}

// ------------------------------------------------------------------------------------------
// Bodies both standards define alike.
// ------------------------------------------------------------------------------------------

/// The log categories of `modelDescription.xml`.
pub(crate) const CATEGORIES: [&str; 4] = [
    "logStatusWarning",
    "logStatusDiscard",
    "logStatusError",
    "logEvents",
];

/// Logging on/off; the categories must be those of `modelDescription.xml`.
pub(crate) unsafe fn set_debug_logging(
    inst: &mut Instance,
    logging_on: bool,
    categories: &[*const c_char],
) -> Result<(), Problem> {
    for (i, cat) in categories.iter().enumerate() {
        match string(*cat) {
            Some(c) if CATEGORIES.contains(&c) => {}
            other => {
                return Err(Problem::error(format!(
                    "categories[{i}]: expected logStatusWarning, logStatusDiscard, logStatusError or logEvents, received {}",
                    shown(other)
                )))
            }
        }
    }
    inst.logging_on = logging_on;
    Ok(())
}

/// Reads one value per value reference.
pub(crate) fn read<T>(
    vr: &[u32],
    values: &mut [T],
    mut get: impl FnMut(u32) -> Result<T, Problem>,
) -> Result<(), Problem> {
    for (r, v) in vr.iter().zip(values) {
        *v = get(*r)?;
    }
    Ok(())
}

/// Writes one value per value reference.
pub(crate) fn write<T: Copy>(
    vr: &[u32],
    values: &[T],
    mut set: impl FnMut(u32, T) -> Result<(), Problem>,
) -> Result<(), Problem> {
    for (r, v) in vr.iter().zip(values) {
        set(*r, *v)?;
    }
    Ok(())
}

/// Reads Strings: the pointers stay valid until the next String getter of this instance.
pub(crate) fn read_strings(
    inst: &mut Instance,
    vr: &[u32],
    values: &mut [*const c_char],
    problem: impl Fn(ModelError) -> Problem,
) -> Result<(), Problem> {
    // Grown as read (no allocation sized by an importer's count before a value is checked).
    let strings = vr
        .iter()
        .map(|r| Ok(cstring(inst.model.get_string(*r).map_err(&problem)?)))
        .collect::<Result<Vec<_>, Problem>>()?;
    for (v, s) in values.iter_mut().zip(&strings) {
        *v = s.as_ptr();
    }
    inst.strings = strings;
    Ok(())
}

/// Writes Strings (NULL or invalid UTF-8 is an error naming the index).
pub(crate) unsafe fn write_strings(
    inst: &mut Instance,
    vr: &[u32],
    values: &[*const c_char],
    what: &str,
    problem: impl Fn(ModelError) -> Problem,
) -> Result<(), Problem> {
    for (i, (r, v)) in vr.iter().zip(values).enumerate() {
        let s = string(*v).ok_or_else(|| {
            Problem::error(format!(
                "{what}[{i}]: expected a UTF-8 string, received NULL or invalid UTF-8"
            ))
        })?;
        inst.model.set_string(*r, s).map_err(&problem)?;
    }
    Ok(())
}

/// The FMU state behind a pointer this instance handed out.
unsafe fn fmu_state<'a, F: Face>(
    inst: &Instance,
    s: *mut c_void,
) -> Result<&'a mut InstanceSnapshot, Problem> {
    if s.is_null() {
        return Err(Problem::error(format!("{} is NULL", F::FMU_STATE)));
    }
    if !inst.fmu_states.contains(&(s as usize)) {
        return Err(Problem::error(format!(
            "{} is not a live state of this instance (freed already?)",
            F::FMU_STATE
        )));
    }
    Ok(&mut *(s as *mut InstanceSnapshot))
}

/// Stores `snap` in `*slot`: reuses the state there if there is one, else allocates.
unsafe fn store_state<F: Face>(
    inst: &mut Instance,
    slot: *mut *mut c_void,
    snap: InstanceSnapshot,
) -> Result<(), Problem> {
    let slot = out(slot, F::FMU_STATE)?;
    if slot.is_null() {
        let p = Box::into_raw(Box::new(snap));
        inst.fmu_states.insert(p as usize);
        *slot = p.cast();
    } else {
        *fmu_state::<F>(inst, *slot)? = snap;
    }
    Ok(())
}

/// Get FMU state: the whole state (a new one if `*slot` is NULL, else the one there, overwritten).
pub(crate) unsafe fn get_fmu_state<F: Face>(
    inst: &mut Instance,
    slot: *mut *mut c_void,
) -> Result<(), Problem> {
    let snap = inst.snapshot();
    store_state::<F>(inst, slot, snap)
}

/// Set FMU state: everything, including the lifecycle state and the time. `resume` maps the
/// stored lifecycle state to the one this face continues in, or refuses it (a state of the
/// other FMI version, or a crafted serialized state): then the instance ends in `Terminated`.
pub(crate) unsafe fn set_fmu_state<F: Face>(
    inst: &mut Instance,
    s: *mut c_void,
    resume: impl Fn(State) -> Option<State>,
) -> Result<(), Problem> {
    let snap = fmu_state::<F>(inst, s)?.clone();
    inst.restore(&snap)?;
    match resume(inst.state) {
        Some(state) => {
            inst.state = state;
            Ok(())
        }
        None => {
            let held = inst.state;
            inst.state = State::Terminated;
            Err(Problem::error(format!(
                "{} holds the lifecycle state {held:?}, which this interface cannot resume",
                F::FMU_STATE
            )))
        }
    }
}

/// Free FMU state: frees it and sets `*slot` to NULL; a NULL `*slot` is ignored, a state freed
/// already is an error.
pub(crate) unsafe fn free_fmu_state<F: Face>(
    inst: &mut Instance,
    slot: *mut *mut c_void,
) -> Result<(), Problem> {
    let slot = out(slot, F::FMU_STATE)?;
    if slot.is_null() {
        return Ok(());
    }
    fmu_state::<F>(inst, *slot)?;
    inst.fmu_states.remove(&(*slot as usize));
    drop(Box::from_raw(*slot as *mut InstanceSnapshot));
    *slot = null_mut();
    Ok(())
}

/// The size of the serialized state.
pub(crate) unsafe fn serialized_size<F: Face>(
    inst: &mut Instance,
    s: *mut c_void,
    size: *mut usize,
) -> Result<(), Problem> {
    let n = fmu_state::<F>(inst, s)?.to_bytes()?.len();
    *out(size, "size")? = n;
    Ok(())
}

/// Serializes a stored state into `buffer` (`size` bytes, at least the serialized size).
pub(crate) unsafe fn serialize<F: Face>(
    inst: &mut Instance,
    s: *mut c_void,
    buffer: *mut u8,
    size: usize,
) -> Result<(), Problem> {
    let bytes = fmu_state::<F>(inst, s)?.to_bytes()?;
    if size < bytes.len() {
        return Err(Problem::error(format!(
            "size: expected at least {} bytes, received {size}",
            bytes.len()
        )));
    }
    let buffer = slice_mut(buffer, size, "serializedState")?;
    buffer[..bytes.len()].copy_from_slice(&bytes);
    Ok(())
}

/// Deserializes a state (into `*slot` if it holds one, else into a new one).
pub(crate) unsafe fn deserialize<F: Face>(
    inst: &mut Instance,
    buffer: *const u8,
    size: usize,
    slot: *mut *mut c_void,
) -> Result<(), Problem> {
    let bytes = slice(buffer, size, "serializedState")?;
    // Trailing NULs of a buffer larger than the state are not part of it.
    let end = bytes.iter().rposition(|b| *b != 0).map_or(0, |i| i + 1);
    let snap = InstanceSnapshot::from_bytes(&bytes[..end])?;
    store_state::<F>(inst, slot, snap)
}

/// An error "not supported: `what`".
pub(crate) fn unsupported(what: &str) -> Result<(), Problem> {
    Err(Problem::error(format!("not supported: {what}")))
}

#[cfg(test)]
pub(crate) mod tests {
    use crate::variables::{Causality, Kind, NOT_REPRODUCIBLE, VARIABLES};

    /// Every output but the [`NOT_REPRODUCIBLE`] ones, as bits, read through a face's Real
    /// (Float64) and Integer (Int32) getters.
    pub(crate) fn output_bits(
        mut real: impl FnMut(u32) -> f64,
        mut integer: impl FnMut(u32) -> i32,
    ) -> Vec<u64> {
        VARIABLES
            .iter()
            .filter(|v| v.causality == Causality::Output && !NOT_REPRODUCIBLE.contains(&v.vr))
            .map(|v| match v.kind {
                Kind::Real(_) => real(v.vr as u32).to_bits(),
                _ => integer(v.vr as u32) as u64,
            })
            .collect()
    }
}
