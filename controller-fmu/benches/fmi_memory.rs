//! Memory over a long run: 1,000,000 local-mode samples through the exported C
//! functions (set inputs, step, read outputs), with an FMU state saved, serialized and
//! freed every 1,000 samples. Prints the resident set size along the way and exits
//! with an error if it grows by more than 1 MiB after the first 100,000 samples.
//!
//! Run with `cargo bench -p controller-fmu --bench fmi_memory` (`-- --steps N` for
//! another count).

// Calling a C ABI needs `unsafe`; each call states the argument contract it relies on.
#![allow(unsafe_code)]

use std::ffi::{CString, c_char};
use std::process::ExitCode;
use std::ptr;
use std::time::Instant;

use controller_fmu::fmi::FmuSpec;
use controller_fmu::fmi::abi::*;

const DT: f64 = 0.05;

/// Resident set size in KiB (`VmRSS` of `/proc/self/status`). Panics when it cannot be
/// read: a reading of 0 would let the leak check below pass without measuring anything.
fn rss_kib() -> u64 {
    procfs::process::Process::myself()
        .and_then(|p| p.status())
        .map(|status| status.vmrss)
        .unwrap_or_else(|e| panic!("cannot read the RSS from /proc/self/status: {e}"))
        .expect("/proc/self/status has no VmRSS line")
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let steps: u64 = args
        .iter()
        .position(|a| a == "--steps")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let spec = FmuSpec::catalog("ball-and-beam").expect("catalog");
    let table = spec.table();
    let v = |n: &str| table.vr(n).expect("variable");
    let inputs = [v("y[1]"), v("y[2]"), v("r")];
    let outputs = [
        v("u[1]"),
        v("beta"),
        v("x_hat[1]"),
        v("x_hat[2]"),
        v("x_hat[3]"),
    ];
    let cb = fmi2CallbackFunctions {
        logger: None,
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: ptr::null_mut(),
    };
    let g = CString::new(spec.guid()).expect("guid");
    let dir = std::env::temp_dir().join(format!("fmi-memory-{}", std::process::id()));
    let res = CString::new(spec.write_resources(&dir).expect("resources")).expect("uri");
    let limit = [v("setpoint_limit")];
    // SAFETY: valid strings, callbacks and arrays of the counts passed; `c` is used by
    // this thread only and freed at the end; state handles are only passed back.
    unsafe {
        let c = fmi2Instantiate(c"memory".as_ptr(), 1, g.as_ptr(), res.as_ptr(), &cb, 0, 0);
        assert!(!c.is_null());
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), 0);
        assert_eq!(fmi2EnterInitializationMode(c), 0);
        assert_eq!(fmi2SetReal(c, limit.as_ptr(), 1, [0.4].as_ptr()), 0);
        assert_eq!(fmi2ExitInitializationMode(c), 0);
        let mut out = [0.0; 5];
        let mut baseline = 0;
        let start = Instant::now();
        for k in 0..steps {
            let t = k as f64 * DT;
            // A ball wandering over the beam and set-points that keep changing.
            let y = [
                0.4 * (t * 0.3).sin(),
                0.1 * (t * 0.7).cos(),
                0.5 * (t * 0.05).sin(),
            ];
            assert_eq!(fmi2SetReal(c, inputs.as_ptr(), 3, y.as_ptr()), 0);
            assert_eq!(fmi2DoStep(c, t, DT, 1), 0);
            assert_eq!(fmi2GetReal(c, outputs.as_ptr(), 5, out.as_mut_ptr()), 0);
            assert!(out.iter().all(|x| x.is_finite()) && out[0].abs() <= 10.0);
            if k % 1000 == 0 {
                let mut state: fmi2FMUstate = ptr::null_mut();
                assert_eq!(fmi2GetFMUstate(c, &mut state), 0);
                let mut size = 0;
                assert_eq!(fmi2SerializedFMUstateSize(c, state, &mut size), 0);
                let mut bytes = vec![0 as c_char; size];
                assert_eq!(fmi2SerializeFMUstate(c, state, bytes.as_mut_ptr(), size), 0);
                assert_eq!(fmi2FreeFMUstate(c, &mut state), 0);
            }
            if k == 100_000.min(steps / 10) {
                baseline = rss_kib();
            }
            if (k + 1) % 100_000 == 0 || k + 1 == steps {
                println!("{:>9} samples: RSS {} KiB", k + 1, rss_kib());
            }
        }
        let per_step = start.elapsed().as_secs_f64() / steps as f64;
        fmi2FreeInstance(c);
        let growth = rss_kib().saturating_sub(baseline);
        println!(
            "{steps} samples, {:.2} µs per sample; RSS growth after the first tenth: {growth} KiB",
            per_step * 1e6
        );
        if growth > 1024 {
            eprintln!("memory grew by {growth} KiB: a leak");
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}
