//! Checks of one MPC response against the request it answers.

use mpc_protocol::{HorizonResult, ProblemDims, Status};
use nalgebra::DVector;
use plant_model::Design;

/// Relative tolerance on the input bounds: `u_min - tol <= u <= u_max + tol` with
/// `tol = INPUT_BOUND_TOL · (1 + |bound|)`. A QP solver meets its bounds to about its
/// own tolerance (1e-8); anything beyond 1e-6 is not a rounding artefact.
pub const INPUT_BOUND_TOL: f64 = 1e-6;

/// Relative tolerance on the first predicted state: `|x_0 - x_req| <= tol · (1 + |x_req|)`
/// per entry. The function echoes the requested state as its `x_0`; a larger difference
/// means the plan was made for another state.
pub const FIRST_STATE_TOL: f64 = 1e-6;

/// Why an `optimal` result was discarded.
pub(crate) fn check_optimal(
    design: &Design,
    dims: ProblemDims,
    requested_state: &DVector<f64>,
    result: &HorizonResult,
) -> Result<(), String> {
    debug_assert_eq!(result.status, Status::Optimal);
    if !plan_is_well_formed(dims, result) {
        // The slow path names the offending entry (it formats a field name per row,
        // which costs more than the whole check, hence only on failure).
        let why = match result.validate_plan(dims) {
            Err(err) => err.to_string(),
            Ok(()) => "malformed plan".to_owned(),
        };
        return Err(format!("horizon {}: {why}", result.horizon));
    }
    let (Some(inputs), Some(states)) = (&result.inputs, &result.states) else {
        // validate_plan requires both for an optimal result.
        return Err(format!("horizon {}: no plan", result.horizon));
    };
    let spec = &design.spec;
    for (row, u) in inputs.iter().enumerate() {
        for (i, &value) in u.iter().enumerate() {
            let (lo, hi) = (spec.u_min[i], spec.u_max[i]);
            let below = lo.is_finite() && value < lo - INPUT_BOUND_TOL * (1.0 + lo.abs());
            let above = hi.is_finite() && value > hi + INPUT_BOUND_TOL * (1.0 + hi.abs());
            if below || above {
                return Err(format!(
                    "horizon {}: inputs[{row}][{i}] = {value} is outside [{lo}, {hi}]",
                    result.horizon
                ));
            }
        }
    }
    for (i, (&got, &want)) in states[0].iter().zip(requested_state.iter()).enumerate() {
        if (got - want).abs() > FIRST_STATE_TOL * (1.0 + want.abs()) {
            return Err(format!(
                "horizon {}: states[0][{i}] = {got} is not the requested state {want}",
                result.horizon
            ));
        }
    }
    Ok(())
}

/// What [`HorizonResult::validate_plan`] checks, without building error messages:
/// `N` finite input rows of length `m`, `N + 1` finite state rows of length `n`, a
/// finite cost if any.
fn plan_is_well_formed(dims: ProblemDims, result: &HorizonResult) -> bool {
    let rows_ok = |rows: &Option<Vec<Vec<f64>>>, count: usize, len: usize| {
        rows.as_ref().is_some_and(|rows| {
            rows.len() == count
                && rows
                    .iter()
                    .all(|row| row.len() == len && row.iter().all(|v| v.is_finite()))
        })
    };
    let horizon = result.horizon as usize;
    result.cost.is_none_or(f64::is_finite)
        && rows_ok(&result.inputs, horizon, dims.inputs)
        && rows_ok(&result.states, horizon + 1, dims.states)
}
