//! What the benches that call the exported C functions share: the ball-and-beam FMU
//! and an initialized instance of it made through `fmi2Instantiate`.

use std::ffi::CString;
use std::ptr;
use std::sync::OnceLock;

use controller_fmu::fmi::FmuSpec;
use controller_fmu::fmi::abi::*;

/// The sample period (s).
pub const DT: f64 = 0.05;

/// The value reference of the variable `name`.
pub fn vr(name: &str) -> fmi2ValueReference {
    fmu().table().vr(name).expect("variable")
}

/// The ball-and-beam FMU.
pub fn fmu() -> &'static FmuSpec {
    static FMU: OnceLock<FmuSpec> = OnceLock::new();
    FMU.get_or_init(|| FmuSpec::catalog("ball-and-beam").expect("catalog"))
}

/// Its resources folder, as `fmuResourceLocation`.
fn resources() -> &'static CString {
    static URI: OnceLock<CString> = OnceLock::new();
    URI.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("fmi-bench-{}", std::process::id()));
        CString::new(fmu().write_resources(&dir).expect("resources")).expect("uri")
    })
}

/// An initialized instance made through `fmi2Instantiate`.
pub fn instance(strings: &[(&str, &str)], reals: &[(&str, f64)]) -> fmi2Component {
    let cb = fmi2CallbackFunctions {
        logger: None,
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: ptr::null_mut(),
    };
    let g = CString::new(fmu().guid()).expect("guid");
    let res = resources();
    // SAFETY: valid strings and callbacks for the call; the handle is used by this
    // thread only and freed by the caller.
    unsafe {
        let c = fmi2Instantiate(c"bench".as_ptr(), 1, g.as_ptr(), res.as_ptr(), &cb, 0, 0);
        assert!(!c.is_null());
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), 0);
        assert_eq!(fmi2EnterInitializationMode(c), 0);
        for (name, value) in strings {
            let v = CString::new(*value).expect("value");
            let p = [v.as_ptr()];
            assert_eq!(fmi2SetString(c, [vr(name)].as_ptr(), 1, p.as_ptr()), 0);
        }
        for (name, value) in reals {
            assert_eq!(fmi2SetReal(c, [vr(name)].as_ptr(), 1, [*value].as_ptr()), 0);
        }
        assert_eq!(fmi2ExitInitializationMode(c), 0);
        c
    }
}
