//! A design's memory is bounded by its dimensions (issue 27): the DARE and its Newton
//! step hold `O(n^2)` numbers, so a 200-state design fits well within a gigabyte and
//! within [`linalg::dense_design_bytes`]. (Its Lyapunov step used to build the
//! `n^2 x n^2` Kronecker system: 101 MB of peak memory at 50 states, 1.5 GB at 100,
//! 12.8 GB at 200.)
//!
//! One test in this file, so that the process's peak resident memory is this design's.

use std::time::Instant;

use nalgebra::DMatrix;
use plant_model::spec::ProblemSpec;
use plant_model::{Design, linalg};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// `VmRSS` or `VmHWM` of this process, in bytes.
fn status_bytes(key: &str) -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("Linux /proc");
    let line = status
        .lines()
        .find(|l| l.starts_with(key))
        .unwrap_or_else(|| panic!("no {key} in /proc/self/status"));
    let kb: u64 = line
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("unreadable {line:?}"));
    kb * 1024
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

/// A random open-loop stable (spectral radius 0.9) spec of `n` states and `m` inputs
/// without terminal set, as the JSON value a user would write.
fn random_stable_spec(n: usize, m: usize, seed: u64) -> serde_json::Value {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a = DMatrix::<f64>::from_fn(n, n, |_, _| rng.sample(StandardNormal));
    let a = &a * (0.9 / linalg::spectral_radius(&a));
    let b = DMatrix::<f64>::from_fn(n, m, |_, _| rng.sample(StandardNormal));
    serde_json::json!({
        "name": format!("random-{n}"),
        "dt": 0.05,
        "A": rows(&a),
        "B": rows(&b),
        "Q": rows(&DMatrix::<f64>::identity(n, n)),
        "R": rows(&DMatrix::<f64>::identity(m, m)),
        "terminal": "none",
    })
}

#[test]
fn a_200_state_design_stays_within_its_memory_bound() {
    let (n, m) = (200, 4);
    let value = random_stable_spec(n, m, 200);
    let before = status_bytes("VmRSS:");
    let start = Instant::now();
    let spec = ProblemSpec::from_json_value(&value).expect("a valid spec");
    let design = Design::new(spec).expect("a design");
    let elapsed = start.elapsed();
    let peak = status_bytes("VmHWM:");
    let grown = peak.saturating_sub(before);
    let bound = linalg::dense_design_bytes(n, m);
    eprintln!(
        "{n} states, {m} inputs: design in {:.2} s, peak resident memory {:.1} MB above the \
         {:.1} MB before (bound {:.1} MB), relative DARE residual {:e}",
        elapsed.as_secs_f64(),
        grown as f64 / 1e6,
        before as f64 / 1e6,
        bound as f64 / 1e6,
        design.dare_residual
    );
    assert!(
        grown <= bound,
        "grew by {grown} bytes, beyond dense_design_bytes = {bound}"
    );
    assert!(bound <= 1 << 30, "the bound itself is {bound} bytes");
    assert!(
        design.dare_residual < 1e-12,
        "residual {}",
        design.dare_residual
    );
    assert!(linalg::spectral_radius(&design.closed_loop()) < 1.0);
    assert_eq!(design.k.shape(), (m, n));
}
