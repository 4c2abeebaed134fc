//! `harness ... | head -c 1` (issue 27): a command whose stdout is closed by its reader
//! stops quietly with exit code 0, without the panic of `println!` ("failed printing to
//! stdout: Broken pipe") and its exit code 101.

use std::io::Read;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const HARNESS: &str = env!("CARGO_BIN_EXE_harness");

fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("harness-pipe-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The write end of a pipe whose read end is already closed everywhere: the stdin of
/// a process that has exited. Every write to it fails with EPIPE, whatever the timing.
fn closed_pipe() -> Stdio {
    let mut reader = Command::new(HARNESS)
        .arg("--version")
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let write_end = reader.stdin.take().unwrap();
    assert!(reader.wait().unwrap().success());
    Stdio::from(write_end)
}

/// Exit code 0 and nothing on stderr but what `allowed` accepts, none of it a panic.
fn assert_quiet(args: &[&str], out: &Output, allowed: impl Fn(&str) -> bool) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "harness {args:?}: {err}");
    assert_ne!(out.status.code(), Some(101), "harness {args:?}: {err}");
    assert_eq!(out.status.code(), Some(0), "harness {args:?}: {err}");
    for line in err.lines() {
        assert!(allowed(line), "harness {args:?}: unexpected {line:?}");
    }
}

fn run_into_closed_pipe(args: &[&str]) -> Output {
    Command::new(HARNESS)
        .args(args)
        .stdout(closed_pipe())
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

#[test]
fn every_command_stops_quietly_when_stdout_is_closed() {
    let dir = tempdir("commands");
    let d = dir.to_str().unwrap();
    let nothing = |_: &str| false;
    for args in [
        &["design", "ball-and-beam"][..],
        &["design", "--json", "paper-example"],
        &["scenarios"],
        &["scenarios", "lqr-limited"],
        &["--help"],
        &["sweep", "--help"],
    ] {
        assert_quiet(args, &run_into_closed_pipe(args), nothing);
    }
    // The commands that write files: the files are written before stdout is.
    let run = ["run", "lqr-limited", "--out", d];
    // `run` reports the plant on stderr after its table on stdout: not reached.
    assert_quiet(&run, &run_into_closed_pipe(&run), nothing);
    assert!(dir.join("lqr-limited.csv").exists());
    let sweep_dir = dir.join("sweep");
    let s = sweep_dir.to_str().unwrap();
    let sweep = [
        "sweep",
        "lqr-limited",
        "--seeds",
        "2",
        "--quiet",
        "--out",
        s,
    ];
    assert_quiet(&sweep, &run_into_closed_pipe(&sweep), nothing);
    assert!(sweep_dir.join("sweep.csv").exists());
    let paper_dir = dir.join("paper");
    let p = paper_dir.to_str().unwrap();
    let paper = ["paper", "--quiet", "--out", p];
    assert_quiet(&paper, &run_into_closed_pipe(&paper), nothing);
    assert!(paper_dir.join("table1.csv").exists());
}

/// A spec whose design is printed in about 180 kB of JSON, more than a pipe holds
/// (64 kB on Linux): 50 states with random couplings (spectral radius about 0.5), one
/// input, no terminal set.
fn large_spec(dir: &std::path::Path) -> PathBuf {
    let n = 50;
    let mut rng = ChaCha8Rng::seed_from_u64(50);
    let scale = 0.5 * 3.0_f64.sqrt() / 50.0_f64.sqrt();
    let a: Vec<Vec<f64>> = (0..n)
        .map(|_| {
            (0..n)
                .map(|_| scale * rng.random_range(-1.0..1.0))
                .collect()
        })
        .collect();
    let b: Vec<Vec<f64>> = (0..n).map(|_| vec![rng.random_range(-1.0..1.0)]).collect();
    let q: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| f64::from(u8::from(i == j))).collect())
        .collect();
    let spec = serde_json::json!({
        "name": "fifty-states", "dt": 0.05, "A": a, "B": b, "Q": q, "R": [[1.0]],
        "terminal": "none",
    });
    let path = dir.join("fifty.json");
    std::fs::write(&path, spec.to_string()).unwrap();
    path
}

/// `harness design --json FILE | head -c 1`: the reader takes one byte and goes while
/// the harness is still writing (its output is larger than the pipe).
#[test]
fn a_reader_that_leaves_after_one_byte_stops_the_design_quietly() {
    let dir = tempdir("head");
    let spec = large_spec(&dir);
    let spec = spec.to_str().unwrap();
    let full = Command::new(HARNESS)
        .args(["design", "--json", spec])
        .output()
        .unwrap();
    assert!(
        full.status.success(),
        "{}",
        String::from_utf8_lossy(&full.stderr)
    );
    assert!(
        full.stdout.len() > 128 * 1024,
        "{} bytes",
        full.stdout.len()
    );
    let mut child = Command::new(HARNESS)
        .args(["design", "--json", spec])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut byte = [0_u8; 1];
    stdout.read_exact(&mut byte).unwrap();
    assert_eq!(byte[0], full.stdout[0]);
    drop(stdout);
    let out = child.wait_with_output().unwrap();
    assert_quiet(&["design", "--json", spec], &out, |_| false);
}
