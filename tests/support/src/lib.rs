//! Fixtures shared by the workspace's tests and benchmarks: answers of the MPC function
//! made without it, so that a test controls every number the controller receives, the
//! fenced examples of a README, for the tests that run them, and the headless Chromium
//! of the browser tests.
//!
//! ```
//! use plant_model::{Design, catalog};
//!
//! let design = Design::new(catalog::get("paper-example").unwrap()).unwrap();
//! let plan = test_support::lqr_rollout(&design, &[1.0, 0.0], None, 5);
//! assert_eq!(plan.inputs.as_ref().unwrap().len(), 5);
//! assert_eq!(plan.states.as_ref().unwrap().len(), 6);
//! assert_eq!(plan.validate_plan(mpc_protocol::ProblemDims { states: 2, inputs: 1 }), Ok(()));
//! ```

use mpc_protocol::{HorizonResult, Rows, Status};
use nalgebra::DVector;
use plant_model::Design;

/// An `optimal` result with the given inputs (`horizon` rows of `m`, row-major) from
/// `state`, its states rolled out by the design's model (`x_{k+1} = A x_k + B u_k`, or
/// one sample of the nonlinear dynamics when the spec has them): honest for that
/// model, though the inputs need not keep any bound.
#[must_use]
pub fn rollout(design: &Design, state: &[f64], inputs: &[f64]) -> HorizonResult {
    let m = design.spec.inputs();
    let mut x = DVector::from_column_slice(state);
    let mut states = Rows::with_capacity(inputs.len() / m + 1, state.len());
    states.push(state);
    for u in inputs.chunks_exact(m) {
        x = design.spec.model_step(&x, &DVector::from_column_slice(u));
        states.push(x.as_slice());
    }
    HorizonResult {
        horizon: u32::try_from(inputs.len() / m).unwrap_or(u32::MAX),
        status: Status::Optimal,
        cost: Some(1.0),
        inputs: Some(Rows::from_row_major(inputs.to_vec(), m)),
        states: Some(states),
        iterations: 10,
        solve_time_us: 100,
        message: None,
    }
}

/// [`rollout`] of the saturated LQR in closed loop toward `reference` (a state whose
/// equilibrium the design has; the origin if `None`): inside the terminal set, a plan
/// that passes every certification rule.
///
/// # Panics
///
/// If `reference` has no equilibrium (a test's mistake).
#[must_use]
pub fn lqr_rollout(
    design: &Design,
    state: &[f64],
    reference: Option<&[f64]>,
    horizon: u32,
) -> HorizonResult {
    let eq = match reference {
        Some(r) => design
            .equilibrium_for_state(r)
            .expect("the reference is an equilibrium"),
        None => design.origin(),
    };
    let mut x = DVector::from_column_slice(state);
    let mut inputs = Vec::new();
    for _ in 0..horizon {
        let u = design.saturate(&design.lqr_input(&x, &eq));
        x = design.spec.model_step(&x, &u);
        inputs.extend(u.iter());
    }
    rollout(design, state, &inputs)
}

/// The fenced blocks of a Markdown `text` whose info string is exactly `lang`
/// (```` ```toml ````), each with its lines and a newline after each.
///
/// # Panics
///
/// If a `lang` block is not closed (the README is broken).
///
/// ```
/// let text = "a\n```toml\nx = 1\n```\n```json\n{}\n```\n";
/// assert_eq!(test_support::fenced_blocks(text, "toml"), vec!["x = 1\n".to_owned()]);
/// ```
#[must_use]
pub fn fenced_blocks(text: &str, lang: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut current: Option<String> = None;
    for line in text.lines() {
        match &mut current {
            None if line.trim().strip_prefix("```") == Some(lang) => {
                current = Some(String::new());
            }
            None => {}
            Some(block) if line.trim_start().starts_with("```") => {
                out.push(std::mem::take(block));
                current = None;
            }
            Some(block) => {
                block.push_str(line);
                block.push('\n');
            }
        }
    }
    assert!(current.is_none(), "an unclosed ```{lang} block");
    out
}

/// Headless Chromium for the browser tests: `$CHROMIUM` if set and a file, else
/// Debian's `/usr/bin/chromium` or `/usr/bin/chromium-browser`.
///
/// # Panics
///
/// If there is none, with how to get one (`tests/run` installs it as root, else skips
/// the browser tests).
#[must_use]
pub fn chromium() -> std::path::PathBuf {
    [
        std::env::var("CHROMIUM").unwrap_or_default(),
        "/usr/bin/chromium".into(),
        "/usr/bin/chromium-browser".into(),
    ]
    .iter()
    .filter(|c| !c.is_empty())
    .map(std::path::PathBuf::from)
    .find(|p| p.is_file())
    .expect("headless Chromium is needed for this test: apt-get install chromium (or set CHROMIUM)")
}

/// A linear chain of `states` states driven by one input at its end, every state
/// bounded: its terminal set takes long to design (about a second at 20 states).
#[must_use]
pub fn linear_chain_spec(states: usize) -> serde_json::Value {
    let n = states;
    let a: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| match j.cmp(&i) {
                    std::cmp::Ordering::Equal => 0.98,
                    std::cmp::Ordering::Greater if j == i + 1 => 0.1,
                    _ => 0.0,
                })
                .collect()
        })
        .collect();
    let b: Vec<Vec<f64>> = (0..n)
        .map(|i| vec![if i + 1 == n { 0.1 } else { 0.0 }])
        .collect();
    let eye = |k: usize| -> Vec<Vec<f64>> {
        (0..k)
            .map(|i| (0..k).map(|j| f64::from(u8::from(i == j))).collect())
            .collect()
    };
    serde_json::json!({
        "name": format!("costly-{n}"),
        "dt": 0.05,
        "A": a, "B": b, "Q": eye(n), "R": eye(1),
        "x_min": vec![-1.0; n], "x_max": vec![1.0; n],
        "u_min": [-0.5], "u_max": [0.5],
    })
}
