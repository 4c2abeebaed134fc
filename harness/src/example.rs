//! The paper's section IV.E example on `paper-example`, in the state plane.
//!
//! * **Horizons** (Fig. "lqr_and_mpc" and "cloudcontrol"): from `β = (3.0, 0.15)`,
//!   the LQR `u = sat(-K x)` and receding-horizon MPCs with `N = 5, 8, 10, 13` on the
//!   nominal model, each applying the first input of [`Engine::solve`]'s answer every
//!   sample (no delay, no fallback: these are the plain controllers the assisted one is
//!   built from). An MPC trajectory ends where its problem becomes infeasible. The
//!   paper's `β = (3.2, 0.15)` is outside every horizon's feasible set for the nominal
//!   model with these bounds (checked in the tests), so the nearest start of the same
//!   shape that the longer horizons can steer is used.
//! * **Connection loss** (Fig. "openloop" and "finale"): the built-in scenarios
//!   `example-continuous`, `example-gradual` and `example-open-loop` run the real
//!   controller on the model-error plant; [`predicted_path`] is the nominal prediction
//!   of the one plan that arrived.

use mpc_function::Engine;
use mpc_protocol::{SolveRequest, Status};
use nalgebra::DVector;
use plant_model::{Design, Polytope};

/// The example's start: the paper's β moved to where N = 10 is feasible.
pub const BETA: [f64; 2] = [3.0, 0.15];

/// The paper's β.
pub const PAPER_BETA: [f64; 2] = [3.2, 0.15];

/// The paper's α, inside the terminal set.
pub const ALPHA: [f64; 2] = [-1.0, 0.16];

/// Horizons of Fig. "cloudcontrol".
pub const HORIZONS: [u32; 4] = [5, 8, 10, 13];

/// Samples simulated per trajectory.
pub const STEPS: usize = 80;

/// One state-plane trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Path2 {
    /// Legend label.
    pub label: String,
    /// States visited.
    pub points: Vec<[f64; 2]>,
    /// True when it ended because the MPC became infeasible (at the last point).
    pub ended_infeasible: bool,
}

/// Everything the horizon figure draws.
#[derive(Debug, Clone, PartialEq)]
pub struct HorizonFigure {
    /// State bounds `(x_min, x_max)`.
    pub bounds: ([f64; 2], [f64; 2]),
    /// Terminal set vertices (counter-clockwise).
    pub terminal: Vec<[f64; 2]>,
    /// LQR then the MPCs.
    pub paths: Vec<Path2>,
    /// Start.
    pub beta: [f64; 2],
}

/// Why the example could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum ExampleError {
    /// The engine does not know `paper-example` or rejected a request.
    #[error("section IV.E example: {0}")]
    Engine(String),
}

fn design(engine: &Engine, name: &str) -> Result<std::sync::Arc<Design>, ExampleError> {
    engine
        .design(name)
        .ok_or_else(|| ExampleError::Engine(format!("problem {name} is not loaded")))
}

/// Terminal set vertices of the regulator problem (origin reference).
pub fn terminal_vertices(design: &Design) -> Vec<[f64; 2]> {
    design
        .terminal
        .as_ref()
        .and_then(|t| t.slice(&design.origin().theta))
        .map(|p: Polytope| p.remove_redundant(1e-9).vertices_2d(1e-7))
        .unwrap_or_default()
}

/// Status and first input of the MPC of horizon `n` at `x` (nominal model).
fn mpc_step(
    engine: &Engine,
    x: &[f64],
    n: u32,
) -> Result<(Status, Option<Vec<f64>>), ExampleError> {
    let request = SolveRequest {
        problem: Some("paper-example".into()),
        state: x.to_vec(),
        horizons: vec![n],
        ..SolveRequest::default()
    };
    let response = engine
        .solve(&request)
        .map_err(|e| ExampleError::Engine(format!("{} {}: {}", e.status, e.code, e.message)))?;
    let r = response
        .results
        .into_iter()
        .next()
        .ok_or_else(|| ExampleError::Engine("empty response".into()))?;
    let first = r.inputs.and_then(|u| u.row(0).map(<[f64]>::to_vec));
    Ok((r.status, first))
}

/// True when the MPC of horizon `n` is feasible at `x`.
pub fn feasible(engine: &Engine, x: [f64; 2], n: u32) -> Result<bool, ExampleError> {
    Ok(mpc_step(engine, &x, n)?.0 == Status::Optimal)
}

/// The horizon figure's data.
pub fn horizon_figure(engine: &Engine) -> Result<HorizonFigure, ExampleError> {
    let d = design(engine, "paper-example")?;
    let spec = &d.spec;
    let step = |x: &DVector<f64>, u: &DVector<f64>| &spec.a * x + &spec.b * d.saturate(u);
    let mut paths = Vec::new();
    // The LQR, saturated by the actuator.
    let mut x = DVector::from_column_slice(&BETA);
    let mut points = vec![BETA];
    for _ in 0..STEPS {
        let u = -&d.k * &x;
        x = step(&x, &u);
        points.push([x[0], x[1]]);
    }
    paths.push(Path2 {
        label: "LQR".into(),
        points,
        ended_infeasible: false,
    });
    for n in HORIZONS {
        let mut x = DVector::from_column_slice(&BETA);
        let mut points = vec![BETA];
        let mut ended_infeasible = false;
        for _ in 0..STEPS {
            let (status, u0) = mpc_step(engine, x.as_slice(), n)?;
            let Some(u0) = u0.filter(|_| status == Status::Optimal) else {
                ended_infeasible = true;
                break;
            };
            x = step(&x, &DVector::from_vec(u0));
            points.push([x[0], x[1]]);
        }
        let label = match (ended_infeasible, points.len()) {
            (true, 1) => format!("MPC N = {n}: infeasible at beta"),
            (true, k) => format!("MPC N = {n}: infeasible after {} steps", k - 1),
            (false, _) => format!("MPC N = {n}"),
        };
        paths.push(Path2 {
            label,
            points,
            ended_infeasible,
        });
    }
    Ok(HorizonFigure {
        bounds: (
            [spec.x_min[0], spec.x_min[1]],
            [spec.x_max[0], spec.x_max[1]],
        ),
        terminal: terminal_vertices(&d),
        paths,
        beta: BETA,
    })
}

/// The nominal prediction of the plan the controller received first in the
/// connection-loss scenarios: the MPC of horizon `n` at `x̂_1 = A β` (the controller's
/// one-sample-ahead prediction with its initial output `u_0 = 0`).
pub fn predicted_path(engine: &Engine, n: u32) -> Result<Vec<[f64; 2]>, ExampleError> {
    let d = design(engine, "paper-example-model-error")?;
    let x1 = &d.spec.a * DVector::from_column_slice(&BETA);
    let request = SolveRequest {
        problem: Some("paper-example-model-error".into()),
        state: x1.iter().copied().collect(),
        horizons: vec![n],
        ..SolveRequest::default()
    };
    let response = engine
        .solve(&request)
        .map_err(|e| ExampleError::Engine(format!("{} {}: {}", e.status, e.code, e.message)))?;
    Ok(response
        .results
        .first()
        .and_then(|r| r.states.clone())
        .unwrap_or_default()
        .into_iter()
        .filter(|s| s.len() == 2)
        .map(|s| [s[0], s[1]])
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn engine() -> Engine {
        Engine::with_catalog(Default::default()).unwrap()
    }

    #[test]
    fn papers_beta_is_infeasible_and_ours_is_not() {
        let e = engine();
        for n in [5, 10, 13, 22, 40] {
            assert!(
                !feasible(&e, PAPER_BETA, n).unwrap(),
                "N = {n} feasible at the paper's beta"
            );
        }
        assert!(feasible(&e, BETA, 10).unwrap());
        assert!(feasible(&e, BETA, 13).unwrap());
        // alpha is inside the terminal set: even N = 1 is feasible.
        assert!(feasible(&e, ALPHA, 1).unwrap());
    }

    #[test]
    fn horizon_figure_shows_what_the_paper_says() {
        let fig = horizon_figure(&engine()).unwrap();
        assert_eq!(fig.terminal.len(), 8, "{:?}", fig.terminal);
        let lqr = &fig.paths[0];
        // The LQR leaves the state constraints from beta ...
        assert!(lqr.points.iter().any(|p| p[1].abs() > 0.2 + 1e-6));
        // ... the long horizons do not, and converge.
        for path in &fig.paths[3..] {
            assert!(!path.ended_infeasible, "{}", path.label);
            assert!(
                path.points.iter().all(|p| p[1].abs() <= 0.2 + 1e-6),
                "{}",
                path.label
            );
            let last = path.points.last().unwrap();
            assert!(
                last[0].abs() < 0.05 && last[1].abs() < 0.01,
                "{}: {last:?}",
                path.label
            );
        }
        // The shortest horizon is infeasible from beta or becomes so.
        assert!(fig.paths[1].ended_infeasible);
    }
}
