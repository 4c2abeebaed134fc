//! The exported C functions called as a master calls them: handles, NULL arguments,
//! arrays, strings and FMU states through raw pointers.
//!
//! Calling a C ABI needs `unsafe`; this test is the one place outside the ABI module
//! that does, each call with the argument contract it relies on. (The logger is
//! C-variadic and cannot be defined in stable Rust: these tests pass none, and the
//! Python tests check the messages through fmpy's logger.)

#![allow(unsafe_code)]

use std::ffi::{CStr, CString, c_char};
use std::ptr;
use std::sync::OnceLock;

use controller_fmu::fmi::abi::*;
use controller_fmu::fmi::{FmuSpec, VariableTable};

const OK: fmi2Status = 0;
const DISCARD: fmi2Status = 2;
const ERROR: fmi2Status = 3;
const CO_SIMULATION: fmi2Type = 1;
const MODEL_EXCHANGE: fmi2Type = 0;

fn callbacks() -> fmi2CallbackFunctions {
    fmi2CallbackFunctions {
        logger: None,
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: ptr::null_mut(),
    }
}

fn fmu() -> &'static FmuSpec {
    static FMU: OnceLock<FmuSpec> = OnceLock::new();
    FMU.get_or_init(|| FmuSpec::catalog("ball-and-beam").unwrap())
}

fn table() -> &'static VariableTable {
    fmu().table()
}

fn guid() -> String {
    fmu().guid().to_owned()
}

/// A resources folder holding the ball-and-beam spec, as a file:// URI (a space in the
/// path, percent-encoded, as tools pass it).
fn resources() -> &'static CString {
    static URI: OnceLock<CString> = OnceLock::new();
    URI.get_or_init(|| {
        let dir = std::env::temp_dir()
            .join(format!("fmi abi {}", std::process::id()))
            .join("resources");
        let uri = fmu().write_resources(&dir).unwrap();
        assert!(uri.contains("%20"), "{uri}");
        CString::new(uri).unwrap()
    })
}

fn instantiate(name: &str, fmu_type: fmi2Type, guid_text: &str) -> fmi2Component {
    let name = CString::new(name).unwrap();
    let guid_c = CString::new(guid_text).unwrap();
    let cb = callbacks();
    // SAFETY: NUL-terminated strings and a valid callbacks struct, all alive for the call.
    unsafe {
        fmi2Instantiate(
            name.as_ptr(),
            fmu_type,
            guid_c.as_ptr(),
            resources().as_ptr(),
            &cb,
            0,
            0,
        )
    }
}

fn vr(name: &str) -> fmi2ValueReference {
    table().vr(name).unwrap()
}

/// An initialized instance.
fn ready() -> fmi2Component {
    let c = instantiate("abi", CO_SIMULATION, &guid());
    assert!(!c.is_null());
    // SAFETY: `c` is a live instance.
    unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), OK);
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2ExitInitializationMode(c), OK);
    }
    c
}

#[test]
fn version_and_platform() {
    // SAFETY: both return pointers to static NUL-terminated strings.
    unsafe {
        assert_eq!(CStr::from_ptr(fmi2GetVersion()), c"2.0");
        assert_eq!(CStr::from_ptr(fmi2GetTypesPlatform()), c"default");
    }
}

#[test]
fn instantiate_refuses_wrong_arguments_with_null() {
    let g = guid();
    assert!(instantiate("x", CO_SIMULATION, "{not-this-one}").is_null());
    assert!(instantiate("x", MODEL_EXCHANGE, &g).is_null());
    assert!(instantiate("x", 7, &g).is_null());
    assert!(instantiate("", CO_SIMULATION, &g).is_null());
    let cb = callbacks();
    let gc = CString::new(g).unwrap();
    // SAFETY: a NULL resources folder is an allowed argument (refused); the rest is valid.
    unsafe {
        // No resources folder, or one without the spec: NULL.
        assert!(fmi2Instantiate(c"x".as_ptr(), 1, gc.as_ptr(), ptr::null(), &cb, 0, 0).is_null());
        assert!(
            fmi2Instantiate(
                c"x".as_ptr(),
                1,
                gc.as_ptr(),
                c"file:///nonexistent/resources".as_ptr(),
                &cb,
                0,
                0
            )
            .is_null()
        );
        // No callbacks at all: an instance without a logger.
        let c = fmi2Instantiate(
            c"x".as_ptr(),
            1,
            gc.as_ptr(),
            resources().as_ptr(),
            ptr::null(),
            0,
            0,
        );
        assert!(!c.is_null());
        fmi2FreeInstance(c);
    }
}

/// `fmi2Instantiate` with valid arguments except the one at `null` (0 the instance name,
/// 2 the GUID), which is NULL; the valid call is accepted, so a NULL result is the
/// refusal of that one argument.
fn instantiate_with_null(null: usize) -> fmi2Component {
    let gc = CString::new(guid()).unwrap();
    let cb = callbacks();
    let arg = |i: usize, valid: *const c_char| if i == null { ptr::null() } else { valid };
    // SAFETY: NUL-terminated strings (or the NULL under test, which the FMI calling
    // conventions allow the function to refuse), a valid callbacks struct and the
    // resources folder holding the spec, all alive for the call.
    unsafe {
        fmi2Instantiate(
            arg(0, c"x".as_ptr()),
            CO_SIMULATION,
            arg(2, gc.as_ptr()),
            resources().as_ptr(),
            &cb,
            0,
            0,
        )
    }
}

#[test]
fn a_null_instance_name_alone_is_refused() {
    let valid = instantiate_with_null(usize::MAX);
    assert!(
        !valid.is_null(),
        "the same call with every argument valid is accepted"
    );
    // SAFETY: a live instance, freed once.
    unsafe { fmi2FreeInstance(valid) };
    assert!(instantiate_with_null(0).is_null());
}

#[test]
fn a_null_guid_alone_is_refused() {
    let valid = instantiate_with_null(usize::MAX);
    assert!(
        !valid.is_null(),
        "the same call with every argument valid is accepted"
    );
    // SAFETY: a live instance, freed once.
    unsafe { fmi2FreeInstance(valid) };
    assert!(instantiate_with_null(2).is_null());
}

#[test]
fn null_handles_and_arrays_are_errors_not_crashes() {
    let c = ready();
    let mut value = [0.0f64; 2];
    let vrs = [vr("u[1]"), vr("beta")];
    // SAFETY: NULL handles and NULL arrays are what is being tested; every non-NULL
    // array has `nvr` elements.
    unsafe {
        assert_eq!(fmi2DoStep(ptr::null_mut(), 0.0, 0.05, 1), ERROR);
        assert_eq!(
            fmi2GetReal(ptr::null_mut(), vrs.as_ptr(), 2, value.as_mut_ptr()),
            ERROR
        );
        fmi2FreeInstance(ptr::null_mut());
        assert_eq!(fmi2GetReal(c, ptr::null(), 2, value.as_mut_ptr()), ERROR);
        assert_eq!(fmi2GetReal(c, vrs.as_ptr(), 2, ptr::null_mut()), ERROR);
        assert_eq!(fmi2SetReal(c, vrs.as_ptr(), 1, ptr::null()), ERROR);
        assert_eq!(fmi2SetString(c, ptr::null(), 1, ptr::null()), ERROR);
        let null_str: [fmi2String; 1] = [ptr::null()];
        let api = [vr("api_key")];
        assert_eq!(fmi2SetString(c, api.as_ptr(), 1, null_str.as_ptr()), ERROR);
        // Zero elements need no arrays.
        assert_eq!(fmi2GetReal(c, ptr::null(), 0, ptr::null_mut()), OK);
        assert_eq!(fmi2SetReal(c, ptr::null(), 0, ptr::null()), OK);
        assert_eq!(fmi2GetRealStatus(c, 2, ptr::null_mut()), ERROR);
        assert_eq!(fmi2GetFMUstate(c, ptr::null_mut()), ERROR);
        assert_eq!(fmi2SetFMUstate(c, ptr::null_mut()), ERROR);
        // Unknown value references.
        let bad = [vr("u[1]"), 4242];
        assert_eq!(fmi2GetReal(c, bad.as_ptr(), 2, value.as_mut_ptr()), ERROR);
        // The instance still works.
        assert_eq!(fmi2GetReal(c, vrs.as_ptr(), 2, value.as_mut_ptr()), OK);
        assert_eq!(value, [0.0, 1.0]);
        fmi2FreeInstance(c);
    }
}

#[test]
fn a_full_run_through_the_c_functions() {
    let c = instantiate("run", CO_SIMULATION, &guid());
    let inputs = [vr("y[1]"), vr("y[2]"), vr("r")];
    let outputs = [vr("u[1]"), vr("beta"), vr("x_hat[1]")];
    let ints = [vr("mode"), vr("horizon")];
    let strings = [vr("horizons"), vr("selection")];
    let values: [fmi2String; 2] = [c"6-9".as_ptr(), c"longest".as_ptr()];
    let limit = [vr("setpoint_limit")];
    // SAFETY: `c` is a live instance; every array has the count passed with it and
    // outlives the call.
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 0.05, 1), ERROR, "before initialization");
        assert_eq!(fmi2SetupExperiment(c, 1, 1e-6, 0.0, 1, 12.0), OK);
        assert_eq!(fmi2EnterInitializationMode(c), OK);
        assert_eq!(fmi2SetString(c, strings.as_ptr(), 2, values.as_ptr()), OK);
        assert_eq!(fmi2SetReal(c, limit.as_ptr(), 1, [0.4].as_ptr()), OK);
        assert_eq!(fmi2ExitInitializationMode(c), OK);
        let mut got: [fmi2String; 2] = [ptr::null(); 2];
        assert_eq!(fmi2GetString(c, strings.as_ptr(), 2, got.as_mut_ptr()), OK);
        assert_eq!(CStr::from_ptr(got[0]), c"6-9");
        assert_eq!(CStr::from_ptr(got[1]), c"longest");

        let mut t = 0.0;
        for _ in 0..40 {
            assert_eq!(
                fmi2SetReal(c, inputs.as_ptr(), 3, [0.1, 0.0, 0.3].as_ptr()),
                OK
            );
            assert_eq!(fmi2DoStep(c, t, 0.05, 1), OK);
            t += 0.05;
        }
        let mut out = [f64::NAN; 3];
        assert_eq!(fmi2GetReal(c, outputs.as_ptr(), 3, out.as_mut_ptr()), OK);
        assert!(out.iter().all(|x| x.is_finite()) && out[0].abs() <= 10.0);
        let mut mode = [-1; 2];
        assert_eq!(fmi2GetInteger(c, ints.as_ptr(), 2, mode.as_mut_ptr()), OK);
        assert_eq!(mode, [0, 0]);
        let mut last = 0.0;
        assert_eq!(fmi2GetRealStatus(c, 2, &mut last), OK);
        assert!((last - 2.0).abs() < 1e-9, "{last}");
        let mut status = -1;
        assert_eq!(fmi2GetStatus(c, 0, &mut status), DISCARD);
        let mut terminated = 1;
        assert_eq!(fmi2GetBooleanStatus(c, 3, &mut terminated), OK);
        assert_eq!(terminated, 0);
        let nan_input = [vr("r")];
        assert_eq!(
            fmi2SetReal(c, nan_input.as_ptr(), 1, [f64::NAN].as_ptr()),
            ERROR
        );
        assert_eq!(fmi2DoStep(c, t, 0.1, 1), ERROR, "h != dt");
        assert_eq!(fmi2CancelStep(c), ERROR);
        assert_eq!(fmi2Terminate(c), OK);
        assert_eq!(fmi2Terminate(c), ERROR);
        assert_eq!(fmi2Reset(c), OK);
        fmi2FreeInstance(c);
    }
}

#[test]
fn fmu_state_handles_round_trip_through_bytes() {
    let c = ready();
    let d = ready();
    let inputs = [vr("y[1]"), vr("y[2]"), vr("r")];
    let u = [vr("u[1]")];
    // SAFETY: `c` and `d` are live instances; arrays have the counts passed; state
    // handles are only passed back, never dereferenced by this test.
    unsafe {
        let step = |c: fmi2Component, k: usize| {
            let y = [0.05 * k as f64, 0.0, 0.2];
            assert_eq!(fmi2SetReal(c, inputs.as_ptr(), 3, y.as_ptr()), OK);
            assert_eq!(fmi2DoStep(c, k as f64 * 0.05, 0.05, 0), OK);
            let mut v = [f64::NAN];
            assert_eq!(fmi2GetReal(c, u.as_ptr(), 1, v.as_mut_ptr()), OK);
            v[0]
        };
        for k in 0..5 {
            step(c, k);
        }
        let mut state: fmi2FMUstate = ptr::null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut state), OK);
        assert!(!state.is_null());
        let ahead: Vec<f64> = (5..10).map(|k| step(c, k)).collect();

        let mut size = 0usize;
        assert_eq!(fmi2SerializedFMUstateSize(c, state, &mut size), OK);
        let mut bytes = vec![0 as c_char; size];
        assert_eq!(
            fmi2SerializeFMUstate(c, state, bytes.as_mut_ptr(), size),
            OK
        );
        let mut restored: fmi2FMUstate = ptr::null_mut();
        assert_eq!(
            fmi2DeSerializeFMUstate(d, bytes.as_ptr(), size, &mut restored),
            OK
        );
        assert_eq!(fmi2SetFMUstate(d, restored), OK);
        let replay: Vec<f64> = (5..10).map(|k| step(d, k)).collect();
        assert_eq!(ahead, replay);

        // A handle of one instance means nothing to another.
        assert_eq!(fmi2SetFMUstate(d, state), ERROR);
        let foreign = ptr::without_provenance_mut(0xdead_beef);
        assert_eq!(fmi2SetFMUstate(c, foreign), ERROR);
        assert_eq!(
            fmi2DeSerializeFMUstate(d, bytes.as_ptr(), 3, &mut restored),
            ERROR
        );

        assert_eq!(fmi2FreeFMUstate(c, &mut state), OK);
        assert!(state.is_null());
        assert_eq!(fmi2FreeFMUstate(c, &mut state), OK, "NULL is ignored");
        let mut freed = restored;
        assert_eq!(fmi2FreeFMUstate(d, &mut freed), OK);
        assert_eq!(fmi2SetFMUstate(d, restored), ERROR, "freed handle");
        fmi2FreeInstance(c);
        fmi2FreeInstance(d);
    }
}

#[test]
fn unsupported_functions_return_error() {
    let c = ready();
    let mut x = [0.0f64; 3];
    let mut flag = 0;
    let mut flag2 = 0;
    let vrs = [vr("u[1]")];
    let order = [1];
    // SAFETY: `c` is live; the functions under test read or write no array.
    unsafe {
        assert_eq!(
            fmi2GetDirectionalDerivative(
                c,
                vrs.as_ptr(),
                1,
                vrs.as_ptr(),
                1,
                x.as_ptr(),
                x.as_mut_ptr()
            ),
            ERROR
        );
        assert_eq!(fmi2EnterEventMode(c), ERROR);
        assert_eq!(fmi2NewDiscreteStates(c, ptr::null_mut()), ERROR);
        assert_eq!(fmi2EnterContinuousTimeMode(c), ERROR);
        assert_eq!(
            fmi2CompletedIntegratorStep(c, 1, &mut flag, &mut flag2),
            ERROR
        );
        assert_eq!(fmi2SetTime(c, 0.0), ERROR);
        assert_eq!(fmi2SetContinuousStates(c, x.as_ptr(), 3), ERROR);
        assert_eq!(fmi2GetDerivatives(c, x.as_mut_ptr(), 3), ERROR);
        assert_eq!(fmi2GetEventIndicators(c, x.as_mut_ptr(), 0), ERROR);
        assert_eq!(fmi2GetContinuousStates(c, x.as_mut_ptr(), 3), ERROR);
        assert_eq!(
            fmi2GetNominalsOfContinuousStates(c, x.as_mut_ptr(), 3),
            ERROR
        );
        assert_eq!(
            fmi2SetRealInputDerivatives(c, vrs.as_ptr(), 1, order.as_ptr(), x.as_ptr()),
            ERROR
        );
        assert_eq!(
            fmi2GetRealOutputDerivatives(c, vrs.as_ptr(), 1, order.as_ptr(), x.as_mut_ptr()),
            ERROR
        );
        let mut i = 0;
        assert_eq!(fmi2GetIntegerStatus(c, 0, &mut i), DISCARD);
        let mut s: fmi2String = ptr::null();
        assert_eq!(fmi2GetStringStatus(c, 1, &mut s), DISCARD);
        let cats = [c"logCalls".as_ptr()];
        assert_eq!(fmi2SetDebugLogging(c, 1, 1, cats.as_ptr()), OK);
        let bad = [c"logEverything".as_ptr()];
        assert_eq!(fmi2SetDebugLogging(c, 1, 1, bad.as_ptr()), ERROR);
        assert_eq!(fmi2SetDebugLogging(c, 0, 0, ptr::null()), OK);
        // Still usable afterwards.
        assert_eq!(fmi2DoStep(c, 0.0, 0.05, 1), OK);
        fmi2FreeInstance(c);
    }
}
