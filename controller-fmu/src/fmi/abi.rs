//! The FMI 2.0 C ABI: all 44 `fmi2*` functions, the only `unsafe` code of the
//! workspace.
//!
//! Each function is a thin `extern "C"` shim: it checks its pointers, turns C arrays
//! into slices and C strings into `&CStr`, and calls one method of the safe
//! [`Component`] (the controller's [`Instance`](super::Instance) or a plant's
//! [`PlantInstance`](super::plant::PlantInstance), see [`component`]) inside
//! `catch_unwind`, so that a panic becomes a logged `fmi2Error` (and the error state),
//! never an unwind into C. An instance handle is a `Box<Box<dyn Component>>`; an FMU
//! state handle is a small integer id, never dereferenced, so
//! a stale or foreign handle is an error, not undefined behaviour.
//!
//! All 44 shims stay in this one file (about 1,300 lines, over the workspace's ~800)
//! because it is the whole `unsafe` boundary of the workspace: one file to review, each
//! shim with its `// SAFETY:` comment, and nothing else in it.
//!
//! The C types keep their FMI names; cbindgen is told not to emit them (see
//! `cbindgen.toml`), so the generated header only declares prototypes and includes
//! the official `fmi2Functions.h` for the types.

#![allow(unsafe_code, non_camel_case_types, non_snake_case)]

use std::any::Any;
use std::ffi::{CStr, CString, c_char, c_int, c_uint, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::ptr;

use super::calls::Call;
use super::component::{self, Component};
use super::instance::FmuType;
use super::log::{Category, LogFn, Logger, Status};

/// `fmi2Component`: the instance handle.
pub type fmi2Component = *mut c_void;
/// `fmi2ComponentEnvironment`: the master's pointer, passed back to its logger.
pub type fmi2ComponentEnvironment = *mut c_void;
/// `fmi2FMUstate`: an FMU state handle.
pub type fmi2FMUstate = *mut c_void;
/// `fmi2ValueReference`.
pub type fmi2ValueReference = c_uint;
/// `fmi2Real`.
pub type fmi2Real = f64;
/// `fmi2Integer`.
pub type fmi2Integer = c_int;
/// `fmi2Boolean`.
pub type fmi2Boolean = c_int;
/// `fmi2Char`.
pub type fmi2Char = c_char;
/// `fmi2String`.
pub type fmi2String = *const fmi2Char;
/// `fmi2Byte`.
pub type fmi2Byte = c_char;
/// `fmi2Status` (a C enum, passed as `int`).
pub type fmi2Status = c_int;
/// `fmi2Type` (a C enum, passed as `int`).
pub type fmi2Type = c_int;
/// `fmi2StatusKind` (a C enum, passed as `int`).
pub type fmi2StatusKind = c_int;

/// `fmi2CallbackLogger`: C-variadic; called with the format `"%s"` and one message.
pub type fmi2CallbackLogger = unsafe extern "C" fn(
    componentEnvironment: fmi2ComponentEnvironment,
    instanceName: fmi2String,
    status: fmi2Status,
    category: fmi2String,
    message: fmi2String,
    ...
);

/// `fmi2CallbackFunctions`; every member may be NULL (fmpy passes NULL for
/// `stepFinished` and `componentEnvironment`).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct fmi2CallbackFunctions {
    /// Logger, or NULL for none.
    pub logger: Option<fmi2CallbackLogger>,
    /// Not used (`canNotUseMemoryManagementFunctions`).
    pub allocateMemory: Option<unsafe extern "C" fn(nobj: usize, size: usize) -> *mut c_void>,
    /// Not used (`canNotUseMemoryManagementFunctions`).
    pub freeMemory: Option<unsafe extern "C" fn(obj: *mut c_void)>,
    /// Not used (`fmi2DoStep` never returns `fmi2Pending`).
    pub stepFinished: Option<
        unsafe extern "C" fn(componentEnvironment: fmi2ComponentEnvironment, status: fmi2Status),
    >,
    /// Passed back to the logger.
    pub componentEnvironment: fmi2ComponentEnvironment,
}

/// `fmi2EventInfo` (Model Exchange only; present for the prototype).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct fmi2EventInfo {
    /// `newDiscreteStatesNeeded`.
    pub newDiscreteStatesNeeded: fmi2Boolean,
    /// `terminateSimulation`.
    pub terminateSimulation: fmi2Boolean,
    /// `nominalsOfContinuousStatesChanged`.
    pub nominalsOfContinuousStatesChanged: fmi2Boolean,
    /// `valuesOfContinuousStatesChanged`.
    pub valuesOfContinuousStatesChanged: fmi2Boolean,
    /// `nextEventTimeDefined`.
    pub nextEventTimeDefined: fmi2Boolean,
    /// `nextEventTime`.
    pub nextEventTime: fmi2Real,
}

const ERROR: fmi2Status = Status::Error.code();

fn panic_message(payload: &(dyn Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic payload".to_owned())
}

/// Runs `f` on the instance behind `c`, turning a panic into the error state.
///
/// # Safety
///
/// `c` is NULL or a handle from [`fmi2Instantiate`] not yet freed, and no other call
/// on it runs concurrently (the FMI standard forbids it).
unsafe fn with_instance(
    c: fmi2Component,
    call: Call,
    f: impl FnOnce(&mut dyn Component) -> Status,
) -> fmi2Status {
    if c.is_null() {
        // No instance, so no logger to tell.
        return ERROR;
    }
    let instance = c.cast::<Box<dyn Component>>();
    // SAFETY: by the contract above, `instance` is a live `Box<Box<dyn Component>>`
    // allocation and this is the only reference to it for the duration of the call.
    let result = catch_unwind(AssertUnwindSafe(|| f(unsafe { &mut **instance })));
    match result {
        Ok(status) => status.code(),
        Err(payload) => {
            let message = panic_message(payload.as_ref());
            // SAFETY: as above; the reference made inside the closure is gone.
            let instance = unsafe { &mut **instance };
            let _ = catch_unwind(AssertUnwindSafe(|| instance.on_panic(call, &message)));
            ERROR
        }
    }
}

/// The C array `ptr[0..n]` as a slice; `None` for NULL with `n > 0` or an impossible
/// length. Zero elements need no pointer.
///
/// # Safety
///
/// A non-NULL `ptr` points to `n` initialized elements that stay valid and unchanged
/// for `'a`.
unsafe fn slice<'a, T>(ptr: *const T, n: usize) -> Option<&'a [T]> {
    if n == 0 {
        return Some(&[]);
    }
    if ptr.is_null() || n > isize::MAX as usize / size_of::<T>().max(1) {
        return None;
    }
    // SAFETY: non-NULL, length checked against isize::MAX, validity by the contract.
    Some(unsafe { std::slice::from_raw_parts(ptr, n) })
}

/// The writable C array `ptr[0..n]`; as [`slice`].
///
/// # Safety
///
/// A non-NULL `ptr` points to `n` elements writable and not aliased for `'a`.
unsafe fn slice_mut<'a, T>(ptr: *mut T, n: usize) -> Option<&'a mut [T]> {
    if n == 0 {
        return Some(&mut []);
    }
    if ptr.is_null() || n > isize::MAX as usize / size_of::<T>().max(1) {
        return None;
    }
    // SAFETY: non-NULL, length checked, exclusivity by the contract.
    Some(unsafe { std::slice::from_raw_parts_mut(ptr, n) })
}

/// The C strings of `ptrs`; `None` if one is NULL.
///
/// # Safety
///
/// Every non-NULL pointer is a NUL-terminated string valid for `'a`.
unsafe fn c_strs<'a>(ptrs: &[fmi2String]) -> Result<Vec<&'a CStr>, usize> {
    ptrs.iter()
        .enumerate()
        .map(|(i, &p)| {
            if p.is_null() {
                Err(i)
            } else {
                // SAFETY: non-NULL and NUL-terminated by the contract.
                Ok(unsafe { CStr::from_ptr(p) })
            }
        })
        .collect()
}

fn null_arg(instance: &dyn Component, call: Call, arg: &str) -> Status {
    instance.reject(call, &format!("argument {arg} must not be NULL"))
}

fn state_handle(id: u64) -> fmi2FMUstate {
    // A handle is an id, never dereferenced; ids are never 0, so never NULL (the
    // FMU is linux64 only: 64-bit pointers hold every id).
    ptr::without_provenance_mut(usize::try_from(id).unwrap_or(usize::MAX))
}

fn state_id(handle: fmi2FMUstate) -> Option<u64> {
    (!handle.is_null()).then(|| handle.addr() as u64)
}

fn c_logger(
    logger: fmi2CallbackLogger,
    env: fmi2ComponentEnvironment,
    instance_name: CString,
) -> LogFn {
    Box::new(move |status: Status, category: Category, message: &str| {
        let message = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
        // SAFETY: the master's logger, called as FMI 2.0 specifies: its own environment
        // pointer and NUL-terminated strings that outlive the call. The message is the
        // argument of a "%s" format, so a '%' in it is never read as a conversion.
        unsafe {
            logger(
                env,
                instance_name.as_ptr(),
                status.code(),
                category.c_name().as_ptr(),
                c"%s".as_ptr(),
                message.as_ptr(),
            );
        }
    })
}

// --- Inquire version numbers and set debug logging ---------------------------------

/// Returns `"default"`: the standard FMI 2.0 type definitions.
#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    // Cannot panic; wrapped like every other function all the same.
    catch_unwind(|| c"default".as_ptr()).unwrap_or(ptr::null())
}

/// Returns `"2.0"`.
#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    catch_unwind(|| c"2.0".as_ptr()).unwrap_or(ptr::null())
}

/// Turns the log categories `categories[0..nCategories]` (all when none) on or off.
///
/// # Safety
///
/// FMI 2.0 calling conventions: `c` from `fmi2Instantiate`, arrays of the given length.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: fmi2Component,
    loggingOn: fmi2Boolean,
    nCategories: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    let call = Call::SetDebugLogging;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `categories` holds `nCategories` strings.
        let Some(ptrs) = (unsafe { slice(categories, nCategories) }) else {
            return null_arg(inst, call, "categories");
        };
        // SAFETY: each entry is a NUL-terminated string.
        let names = match unsafe { c_strs(ptrs) } {
            Ok(names) => names,
            Err(i) => return null_arg(inst, call, &format!("categories[{i}]")),
        };
        let names: Vec<String> = names
            .iter()
            .map(|n| n.to_string_lossy().into_owned())
            .collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        inst.set_debug_logging(loggingOn != 0, &names)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

// --- Create and destroy instances ------------------------------------------------------

/// Creates a Co-Simulation instance, or returns NULL with a logged reason.
///
/// NULL when the arguments do not fit this binary: NULL or empty name, Model Exchange,
/// a resources folder without a valid `problem.json`, another GUID.
///
/// # Safety
///
/// FMI 2.0 calling conventions: NUL-terminated strings (or NULL), `functions` NULL or a
/// valid `fmi2CallbackFunctions`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Instantiate(
    instanceName: fmi2String,
    fmuType: fmi2Type,
    fmuGUID: fmi2String,
    fmuResourceLocation: fmi2String,
    functions: *const fmi2CallbackFunctions,
    visible: fmi2Boolean,
    loggingOn: fmi2Boolean,
) -> fmi2Component {
    // The instance is not visual.
    let _ = visible;
    let made = catch_unwind(|| {
        // SAFETY: `functions` is NULL or points to a valid struct; copied at once, so
        // the master may free it after the call.
        let callbacks = unsafe { functions.as_ref() }.copied();
        let name = if instanceName.is_null() {
            None
        } else {
            // SAFETY: non-NULL, NUL-terminated by the FMI calling conventions.
            Some(
                unsafe { CStr::from_ptr(instanceName) }
                    .to_string_lossy()
                    .into_owned(),
            )
        };
        let sink = callbacks.and_then(|cb| {
            cb.logger.map(|logger| {
                let shown = name.clone().unwrap_or_else(|| "?".to_owned());
                c_logger(
                    logger,
                    cb.componentEnvironment,
                    CString::new(shown.replace('\0', "")).unwrap_or_default(),
                )
            })
        });
        let logger = Logger::new(sink, loggingOn != 0);
        let refuse = |message: &str| {
            logger.log(
                Status::Error,
                Category::StatusError,
                &format!("fmi2Instantiate: {message}"),
            );
        };
        let Some(name) = name else {
            refuse("instanceName must not be NULL");
            return None;
        };
        if fmuGUID.is_null() {
            refuse("fmuGUID must not be NULL");
            return None;
        }
        // SAFETY: non-NULL, NUL-terminated.
        let guid = unsafe { CStr::from_ptr(fmuGUID) }
            .to_string_lossy()
            .into_owned();
        let fmu_type = match fmuType {
            0 => FmuType::ModelExchange,
            1 => FmuType::CoSimulation,
            other => {
                refuse(&format!(
                    "unknown fmuType {other} (0 = fmi2ModelExchange, 1 = fmi2CoSimulation)"
                ));
                return None;
            }
        };
        let resources = if fmuResourceLocation.is_null() {
            None
        } else {
            // SAFETY: non-NULL, NUL-terminated by the FMI calling conventions.
            Some(
                unsafe { CStr::from_ptr(fmuResourceLocation) }
                    .to_string_lossy()
                    .into_owned(),
            )
        };
        component::instantiate(&name, fmu_type, &guid, resources.as_deref(), logger)
    });
    match made {
        // A thin pointer: the box of the (fat) trait-object box.
        Ok(Some(instance)) => Box::into_raw(Box::new(instance)).cast::<c_void>(),
        _ => ptr::null_mut(),
    }
}

/// Frees an instance and everything it holds (FMU states included). NULL is ignored.
///
/// # Safety
///
/// `c` is NULL or a handle from `fmi2Instantiate`, not used afterwards.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
    if c.is_null() {
        return;
    }
    // SAFETY: `c` came from `Box::into_raw` in `fmi2Instantiate` and is freed once.
    let instance = unsafe { Box::from_raw(c.cast::<Box<dyn Component>>()) };
    let _ = catch_unwind(AssertUnwindSafe(move || {
        instance.free();
        drop(instance);
    }));
}

// --- Initialization, termination, reset ------------------------------------------------

/// Sets the start time (and checks the stop time); the tolerance is not used.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: fmi2Component,
    toleranceDefined: fmi2Boolean,
    tolerance: fmi2Real,
    startTime: fmi2Real,
    stopTimeDefined: fmi2Boolean,
    stopTime: fmi2Real,
) -> fmi2Status {
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe {
        with_instance(c, Call::SetupExperiment, |inst| {
            inst.setup_experiment(
                (toleranceDefined != 0).then_some(tolerance),
                startTime,
                (stopTimeDefined != 0).then_some(stopTime),
            )
        })
    }
}

/// Enters initialization mode.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe {
        with_instance(
            c,
            Call::EnterInitializationMode,
            |inst: &mut dyn Component| inst.enter_initialization_mode(),
        )
    }
}

/// Builds the controller from the parameters (problem, horizons, endpoints, ...).
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe {
        with_instance(
            c,
            Call::ExitInitializationMode,
            |inst: &mut dyn Component| inst.exit_initialization_mode(),
        )
    }
}

/// Ends the simulation; outputs stay readable.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe {
        with_instance(c, Call::Terminate, |inst: &mut dyn Component| {
            inst.terminate()
        })
    }
}

/// Returns to the state after `fmi2Instantiate`, parameters at their start values.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, Call::Reset, |inst: &mut dyn Component| inst.reset()) }
}

// --- Get and set variable values --------------------------------------------------------

/// Reads Real variables.
///
/// # Safety
///
/// FMI calling conventions: `vr` and `value` hold `nvr` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Real,
) -> fmi2Status {
    let call = Call::GetReal;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `vr` holds `nvr` value references.
        let Some(vr) = (unsafe { slice(vr, nvr) }) else {
            return null_arg(inst, call, "vr");
        };
        // SAFETY: `value` has room for `nvr` values.
        let Some(value) = (unsafe { slice_mut(value, nvr) }) else {
            return null_arg(inst, call, "value");
        };
        inst.get_real(vr, value)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Reads Integer variables.
///
/// # Safety
///
/// FMI calling conventions: `vr` and `value` hold `nvr` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Integer,
) -> fmi2Status {
    let call = Call::GetInteger;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `vr` holds `nvr` value references.
        let Some(vr) = (unsafe { slice(vr, nvr) }) else {
            return null_arg(inst, call, "vr");
        };
        // SAFETY: `value` has room for `nvr` values.
        let Some(value) = (unsafe { slice_mut(value, nvr) }) else {
            return null_arg(inst, call, "value");
        };
        inst.get_integer(vr, value)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Reads Boolean variables (this FMU has none).
///
/// # Safety
///
/// FMI calling conventions: `vr` and `value` hold `nvr` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetBoolean(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    let call = Call::GetBoolean;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `vr` holds `nvr` value references.
        let Some(vr) = (unsafe { slice(vr, nvr) }) else {
            return null_arg(inst, call, "vr");
        };
        // SAFETY: `value` has room for `nvr` values.
        let Some(value) = (unsafe { slice_mut(value, nvr) }) else {
            return null_arg(inst, call, "value");
        };
        let mut bools = vec![false; vr.len()];
        let status = inst.get_boolean(vr, &mut bools);
        for (out, b) in value.iter_mut().zip(bools) {
            *out = fmi2Boolean::from(b);
        }
        status
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Reads String variables (valid until set again, reset or freed).
///
/// # Safety
///
/// FMI calling conventions: `vr` and `value` hold `nvr` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2String,
) -> fmi2Status {
    let call = Call::GetString;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `vr` holds `nvr` value references.
        let Some(vr) = (unsafe { slice(vr, nvr) }) else {
            return null_arg(inst, call, "vr");
        };
        // SAFETY: `value` has room for `nvr` pointers.
        let Some(value) = (unsafe { slice_mut(value, nvr) }) else {
            return null_arg(inst, call, "value");
        };
        let mut strings = Vec::with_capacity(vr.len());
        let status = inst.get_string(vr, &mut strings);
        for (out, s) in value.iter_mut().zip(strings) {
            *out = s.as_ptr();
        }
        status
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Sets Real parameters and inputs (all checked before any is stored).
///
/// # Safety
///
/// FMI calling conventions: `vr` and `value` hold `nvr` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Real,
) -> fmi2Status {
    let call = Call::SetReal;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `vr` holds `nvr` value references.
        let Some(vr) = (unsafe { slice(vr, nvr) }) else {
            return null_arg(inst, call, "vr");
        };
        // SAFETY: `value` holds `nvr` values.
        let Some(value) = (unsafe { slice(value, nvr) }) else {
            return null_arg(inst, call, "value");
        };
        inst.set_real(vr, value)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Sets Integer variables (this FMU has no settable ones).
///
/// # Safety
///
/// FMI calling conventions: `vr` and `value` hold `nvr` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Integer,
) -> fmi2Status {
    let call = Call::SetInteger;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `vr` holds `nvr` value references.
        let Some(vr) = (unsafe { slice(vr, nvr) }) else {
            return null_arg(inst, call, "vr");
        };
        // SAFETY: `value` holds `nvr` values.
        let Some(value) = (unsafe { slice(value, nvr) }) else {
            return null_arg(inst, call, "value");
        };
        inst.set_integer(vr, value)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Sets Boolean variables (this FMU has none).
///
/// # Safety
///
/// FMI calling conventions: `vr` and `value` hold `nvr` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Boolean,
) -> fmi2Status {
    let call = Call::SetBoolean;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `vr` holds `nvr` value references.
        let Some(vr) = (unsafe { slice(vr, nvr) }) else {
            return null_arg(inst, call, "vr");
        };
        // SAFETY: `value` holds `nvr` values.
        let Some(value) = (unsafe { slice(value, nvr) }) else {
            return null_arg(inst, call, "value");
        };
        let bools: Vec<bool> = value.iter().map(|&b| b != 0).collect();
        inst.set_boolean(vr, &bools)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Sets String parameters (copied; checked before any is stored).
///
/// # Safety
///
/// FMI calling conventions: `vr` and `value` hold `nvr` elements, each string
/// NUL-terminated.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2String,
) -> fmi2Status {
    let call = Call::SetString;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `vr` holds `nvr` value references.
        let Some(vr) = (unsafe { slice(vr, nvr) }) else {
            return null_arg(inst, call, "vr");
        };
        // SAFETY: `value` holds `nvr` string pointers.
        let Some(ptrs) = (unsafe { slice(value, nvr) }) else {
            return null_arg(inst, call, "value");
        };
        // SAFETY: each non-NULL entry is a NUL-terminated string.
        let strings = match unsafe { c_strs(ptrs) } {
            Ok(strings) => strings,
            Err(i) => return null_arg(inst, call, &format!("value[{i}]")),
        };
        inst.set_string(vr, &strings)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

// --- FMU states -------------------------------------------------------------------------

/// Saves the complete state; reuses `*FMUstate` when it is a state of this instance.
///
/// # Safety
///
/// FMI calling conventions: `FMUstate` points to a handle (NULL or from this instance).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetFMUstate(
    c: fmi2Component,
    FMUstate: *mut fmi2FMUstate,
) -> fmi2Status {
    let call = Call::GetFMUstate;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `FMUstate` is NULL or points to one writable handle.
        let Some(slot) = (unsafe { FMUstate.as_mut() }) else {
            return null_arg(inst, call, "FMUstate");
        };
        match inst.get_fmu_state(state_id(*slot)) {
            Ok(id) => {
                *slot = state_handle(id);
                Status::Ok
            }
            Err(status) => status,
        }
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Restores a state saved by `fmi2GetFMUstate` or `fmi2DeSerializeFMUstate`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; the handle is only compared, never dereferenced.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetFMUstate(c: fmi2Component, FMUstate: fmi2FMUstate) -> fmi2Status {
    let call = Call::SetFMUstate;
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe {
        with_instance(c, call, |inst| match state_id(FMUstate) {
            Some(id) => inst.set_fmu_state(id),
            None => null_arg(inst, call, "FMUstate"),
        })
    }
}

/// Frees a state and sets `*FMUstate` to NULL; a NULL `*FMUstate` is ignored.
///
/// # Safety
///
/// FMI calling conventions: `FMUstate` points to a handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeFMUstate(
    c: fmi2Component,
    FMUstate: *mut fmi2FMUstate,
) -> fmi2Status {
    let call = Call::FreeFMUstate;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `FMUstate` is NULL or points to one writable handle.
        let Some(slot) = (unsafe { FMUstate.as_mut() }) else {
            return null_arg(inst, call, "FMUstate");
        };
        let Some(id) = state_id(*slot) else {
            return Status::Ok;
        };
        let status = inst.free_fmu_state(id);
        if status == Status::Ok {
            *slot = ptr::null_mut();
        }
        status
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// The size in bytes of the serialized state.
///
/// # Safety
///
/// FMI calling conventions: `size` points to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: fmi2Component,
    FMUstate: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    let call = Call::SerializedFMUstateSize;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `size` is NULL or points to a writable size_t.
        let Some(size) = (unsafe { size.as_mut() }) else {
            return null_arg(inst, call, "size");
        };
        let Some(id) = state_id(FMUstate) else {
            return null_arg(inst, call, "FMUstate");
        };
        match inst.serialized_fmu_state_size(id) {
            Ok(n) => {
                *size = n;
                Status::Ok
            }
            Err(status) => status,
        }
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Writes the state into `serializedState[0..size]` (plain bytes, no pointers).
///
/// # Safety
///
/// FMI calling conventions: `serializedState` has room for `size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: fmi2Component,
    FMUstate: fmi2FMUstate,
    serializedState: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    let call = Call::SerializeFMUstate;
    let body = |inst: &mut dyn Component| {
        let Some(id) = state_id(FMUstate) else {
            return null_arg(inst, call, "FMUstate");
        };
        // SAFETY: `serializedState` has room for `size` bytes.
        let Some(out) = (unsafe { slice_mut(serializedState.cast::<u8>(), size) }) else {
            return null_arg(inst, call, "serializedState");
        };
        inst.serialize_fmu_state(id, out)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// Reads a serialized state into a new handle (or the existing `*FMUstate`).
///
/// # Safety
///
/// FMI calling conventions: `serializedState` holds `size` bytes, `FMUstate` points to
/// a handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: fmi2Component,
    serializedState: *const fmi2Byte,
    size: usize,
    FMUstate: *mut fmi2FMUstate,
) -> fmi2Status {
    let call = Call::DeSerializeFMUstate;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `serializedState` holds `size` bytes.
        let Some(bytes) = (unsafe { slice(serializedState.cast::<u8>(), size) }) else {
            return null_arg(inst, call, "serializedState");
        };
        // SAFETY: `FMUstate` is NULL or points to one writable handle.
        let Some(slot) = (unsafe { FMUstate.as_mut() }) else {
            return null_arg(inst, call, "FMUstate");
        };
        match inst.deserialize_fmu_state(bytes, state_id(*slot)) {
            Ok(id) => {
                *slot = state_handle(id);
                Status::Ok
            }
            Err(status) => status,
        }
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

// --- Not provided: directional derivatives, Model Exchange, input/output derivatives ---

/// Not provided (`providesDirectionalDerivative="false"`): logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; no array is read.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: fmi2Component,
    vUnknown_ref: *const fmi2ValueReference,
    nUnknown: usize,
    vKnown_ref: *const fmi2ValueReference,
    nKnown: usize,
    dvKnown: *const fmi2Real,
    dvUnknown: *mut fmi2Real,
) -> fmi2Status {
    let _ = (
        vUnknown_ref,
        nUnknown,
        vKnown_ref,
        nKnown,
        dvKnown,
        dvUnknown,
    );
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::GetDirectionalDerivative) }
}

/// # Safety
///
/// As [`with_instance`].
unsafe fn unsupported(c: fmi2Component, call: Call) -> fmi2Status {
    // SAFETY: forwarded contract.
    unsafe { with_instance(c, call, |inst| inst.unsupported(call)) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2EnterEventMode(c: fmi2Component) -> fmi2Status {
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::EnterEventMode) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; `fmi2eventInfo` is not read.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2NewDiscreteStates(
    c: fmi2Component,
    fmi2eventInfo: *mut fmi2EventInfo,
) -> fmi2Status {
    let _ = fmi2eventInfo;
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::NewDiscreteStates) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2EnterContinuousTimeMode(c: fmi2Component) -> fmi2Status {
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::EnterContinuousTimeMode) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; the pointers are not written.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2CompletedIntegratorStep(
    c: fmi2Component,
    noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
    enterEventMode: *mut fmi2Boolean,
    terminateSimulation: *mut fmi2Boolean,
) -> fmi2Status {
    let _ = (
        noSetFMUStatePriorToCurrentPoint,
        enterEventMode,
        terminateSimulation,
    );
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::CompletedIntegratorStep) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetTime(c: fmi2Component, time: fmi2Real) -> fmi2Status {
    let _ = time;
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::SetTime) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; `x` is not read.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetContinuousStates(
    c: fmi2Component,
    x: *const fmi2Real,
    nx: usize,
) -> fmi2Status {
    let _ = (x, nx);
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::SetContinuousStates) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; `derivatives` is not written.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetDerivatives(
    c: fmi2Component,
    derivatives: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    let _ = (derivatives, nx);
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::GetDerivatives) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; `eventIndicators` is not written.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetEventIndicators(
    c: fmi2Component,
    eventIndicators: *mut fmi2Real,
    ni: usize,
) -> fmi2Status {
    let _ = (eventIndicators, ni);
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::GetEventIndicators) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; `x` is not written.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetContinuousStates(
    c: fmi2Component,
    x: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    let _ = (x, nx);
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::GetContinuousStates) }
}

/// Model Exchange only: logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; `x_nominal` is not written.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetNominalsOfContinuousStates(
    c: fmi2Component,
    x_nominal: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    let _ = (x_nominal, nx);
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::GetNominalsOfContinuousStates) }
}

// --- Co-Simulation ------------------------------------------------------------------------

/// Not provided (`canInterpolateInputs="false"`): logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; no array is read.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    order: *const fmi2Integer,
    value: *const fmi2Real,
) -> fmi2Status {
    let _ = (vr, nvr, order, value);
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::SetRealInputDerivatives) }
}

/// Not provided (`maxOutputDerivativeOrder="0"`): logs and returns `fmi2Error`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`; no array is touched.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    order: *const fmi2Integer,
    value: *mut fmi2Real,
) -> fmi2Status {
    let _ = (vr, nvr, order, value);
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { unsupported(c, Call::GetRealOutputDerivatives) }
}

/// One controller sample: reads y(t) and r(t), sets the outputs for t + h.
///
/// Asks the MPC function, waiting at most `deadline_ms` of wall time. `h` must be the
/// problem's `dt`.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2DoStep(
    c: fmi2Component,
    currentCommunicationPoint: fmi2Real,
    communicationStepSize: fmi2Real,
    noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
) -> fmi2Status {
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe {
        with_instance(c, Call::DoStep, |inst| {
            inst.do_step(
                currentCommunicationPoint,
                communicationStepSize,
                noSetFMUStatePriorToCurrentPoint != 0,
            )
        })
    }
}

/// Never legal: `fmi2DoStep` is synchronous, so no step is ever in progress.
///
/// # Safety
///
/// `c` from `fmi2Instantiate`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, Call::CancelStep, |inst| inst.cancel_step()) }
}

/// No status kind applies (steps are never pending): `fmi2Discard`.
///
/// # Safety
///
/// FMI calling conventions: `value` points to a writable `fmi2Status`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Status,
) -> fmi2Status {
    let call = Call::GetStatus;
    let body = |inst: &mut dyn Component| {
        if value.is_null() {
            return null_arg(inst, call, "value");
        }
        inst.get_status(s)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// `fmi2LastSuccessfulTime`: the end of the last successful step.
///
/// # Safety
///
/// FMI calling conventions: `value` points to a writable `fmi2Real`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetRealStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Real,
) -> fmi2Status {
    let call = Call::GetRealStatus;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `value` is NULL or points to a writable double.
        let Some(value) = (unsafe { value.as_mut() }) else {
            return null_arg(inst, call, "value");
        };
        inst.get_real_status(s, value)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// No integer status exists: `fmi2Discard`.
///
/// # Safety
///
/// FMI calling conventions: `value` points to a writable `fmi2Integer`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Integer,
) -> fmi2Status {
    let call = Call::GetIntegerStatus;
    let body = |inst: &mut dyn Component| {
        if value.is_null() {
            return null_arg(inst, call, "value");
        }
        inst.get_integer_status(s)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// `fmi2Terminated`: false, the FMU never asks to stop.
///
/// # Safety
///
/// FMI calling conventions: `value` points to a writable `fmi2Boolean`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    let call = Call::GetBooleanStatus;
    let body = |inst: &mut dyn Component| {
        // SAFETY: `value` is NULL or points to a writable int.
        let Some(value) = (unsafe { value.as_mut() }) else {
            return null_arg(inst, call, "value");
        };
        let mut b = false;
        let status = inst.get_boolean_status(s, &mut b);
        if status == Status::Ok {
            *value = fmi2Boolean::from(b);
        }
        status
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}

/// No string status exists: `fmi2Discard`.
///
/// # Safety
///
/// FMI calling conventions: `value` points to a writable `fmi2String`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2String,
) -> fmi2Status {
    let call = Call::GetStringStatus;
    let body = |inst: &mut dyn Component| {
        if value.is_null() {
            return null_arg(inst, call, "value");
        }
        inst.get_string_status(s)
    };
    // SAFETY: FMI calling conventions: `c` is NULL or a live instance, used by one
    // thread at a time.
    unsafe { with_instance(c, call, body) }
}
