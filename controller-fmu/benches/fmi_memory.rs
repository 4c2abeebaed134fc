//! Memory over a long run: 1,000,000 local-mode samples through the exported C
//! functions (set inputs, step, read outputs), with an FMU state saved, serialized and
//! freed every 1,000 samples. Prints the resident set size along the way and exits
//! with an error if it grows by more than 1 MiB after the first 100,000 samples.
//!
//! Run with `cargo bench -p controller-fmu --bench fmi_memory` (`-- --steps N` for
//! another count).

// Calling a C ABI needs `unsafe`; each call states the argument contract it relies on.
#![allow(unsafe_code)]

mod common;

use std::ffi::c_char;
use std::process::ExitCode;
use std::ptr;
use std::time::Instant;

use controller_fmu::fmi::abi::*;

use common::{DT, instance, vr};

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
    let inputs = [vr("y[1]"), vr("y[2]"), vr("r")];
    let outputs = [
        vr("u[1]"),
        vr("beta"),
        vr("x_hat[1]"),
        vr("x_hat[2]"),
        vr("x_hat[3]"),
    ];
    let c = instance(&[], &[("setpoint_limit", 0.4)]);
    // SAFETY: `c` is live and used by this thread only, freed at the end; the arrays
    // have the counts passed; state handles are only passed back.
    unsafe {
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
