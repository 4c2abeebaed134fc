//! `harness design PROBLEM`: the control design derived from a spec, as JSON or text.
//!
//! The JSON document:
//! `{"problem", "dt", "A", "B", "K", "P", "terminal_set": {"H", "h"}, "tracking":
//! {"M_x", "M_u", "H", "G", "h"}, "spec", "fingerprint"}` with the model after
//! discretization, the LQR gain (u = -K x), the DARE solution, the terminal set
//! `{x : H x <= h}` for the regulator problem (the slice of the tracking set at the
//! origin reference, redundant rows removed; `null` when the spec asks for `"terminal":
//! "none"`), the tracking design (the equilibria `x_r = M_x θ`, `u_r = M_u θ` and the
//! terminal set of every reference, `{e : H e + G θ <= h}` with `e = x - x_r`, every row;
//! `H`, `G`, `h` are `null` with `"terminal": "none"`), the spec itself in discrete form
//! (a document that reads back as the same spec) and its fingerprint
//! (`plant_model::ProblemSpec::fingerprint`), as the function reports it.

use nalgebra::{DMatrix, DVector};
use plant_model::{Design, Polytope, catalog};
use serde_json::{Value, json};

/// Tolerance of the redundancy LPs when the regulator slice is pruned.
pub const SLICE_REDUNDANCY_TOL: f64 = 1e-9;

/// Why `harness design` could not produce a design.
#[derive(Debug, thiserror::Error)]
pub enum DesignDocError {
    /// Not a catalog name, not a readable spec, or an invalid one.
    #[error(transparent)]
    Resolve(#[from] catalog::ResolveError),
    /// The spec parses but has no valid control design.
    #[error(transparent)]
    Design(#[from] plant_model::DesignError),
    /// The origin is not an admissible reference (the bounds exclude it).
    #[error(
        "problem {0:?}: the origin is outside the bounds, so there is no regulator terminal set"
    )]
    OriginInadmissible(String),
}

/// Resolves a catalog name or spec file and derives its design.
pub fn load_design(name_or_path: &str) -> Result<Design, DesignDocError> {
    let spec = catalog::resolve(name_or_path)?;
    Ok(Design::new(spec)?)
}

/// The terminal set of the regulator problem (reference at the origin), pruned.
/// `Ok(None)` when the spec has no terminal set.
pub fn regulator_terminal_set(design: &Design) -> Result<Option<Polytope>, DesignDocError> {
    let Some(terminal) = &design.terminal else {
        return Ok(None);
    };
    let slice = terminal
        .slice(&design.origin().theta)
        .ok_or_else(|| DesignDocError::OriginInadmissible(design.spec.name.clone()))?;
    Ok(Some(slice.remove_redundant(SLICE_REDUNDANCY_TOL)))
}

fn matrix_rows(m: &DMatrix<f64>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|i| Value::Array((0..m.ncols()).map(|j| json!(m[(i, j)])).collect()))
            .collect(),
    )
}

fn vector(v: &DVector<f64>) -> Value {
    Value::Array(v.iter().map(|x| json!(x)).collect())
}

/// The JSON document of a design (`harness design --json`; its keys are listed in
/// `harness/README.md`).
pub fn design_json(design: &Design) -> Result<Value, DesignDocError> {
    let terminal = regulator_terminal_set(design)?.map(|set| {
        json!({
            "H": matrix_rows(&set.h_mat),
            "h": vector(&set.h_vec),
        })
    });
    let set = design.terminal.as_ref();
    let tracking = json!({
        "M_x": matrix_rows(&design.m_x),
        "M_u": matrix_rows(&design.m_u),
        "H": set.map(|t| matrix_rows(&t.h_e)),
        "G": set.map(|t| matrix_rows(&t.g)),
        "h": set.map(|t| vector(&t.h)),
    });
    let mut doc = json!({
        "problem": design.spec.name,
        "dt": design.spec.dt_s,
        "A": matrix_rows(&design.spec.a),
        "B": matrix_rows(&design.spec.b),
        "K": matrix_rows(&design.k),
        "P": matrix_rows(&design.p),
        "terminal_set": terminal,
        "tracking": tracking,
        "spec": serde_json::to_value(design.spec.to_raw()).unwrap_or(Value::Null),
        "fingerprint": design.spec.fingerprint(),
    });
    // A nonlinear spec's terminal set is robust to its linearization error
    // (plant_model::robust); linear specs' documents stay as they were.
    if let (Some(robust), Some(map)) = (&design.robust, doc.as_object_mut()) {
        map.insert(
            "robust".into(),
            json!({
                "setpoint_limit": robust.setpoint_limit,
                "setpoint_range": [robust.setpoint_range.0, robust.setpoint_range.1],
                "bound_scales": robust.scales,
                "error_bound": robust.error_bound,
            }),
        );
    }
    Ok(doc)
}

fn write_matrix(out: &mut String, name: &str, m: &DMatrix<f64>) {
    out.push_str(&format!("{name} ({}x{}):\n", m.nrows(), m.ncols()));
    for i in 0..m.nrows() {
        let row: Vec<String> = (0..m.ncols())
            .map(|j| format!("{:>12.6}", m[(i, j)]))
            .collect();
        out.push_str(&format!("  {}\n", row.join(" ")));
    }
}

/// A human-readable rendering of the same content.
pub fn design_text(design: &Design) -> Result<String, DesignDocError> {
    let mut out = format!(
        "problem {} (dt = {} s, {}, {})\n",
        design.spec.name,
        design.spec.dt_s,
        crate::text::count(design.spec.states(), "state"),
        crate::text::count(design.spec.inputs(), "input")
    );
    write_matrix(&mut out, "A", &design.spec.a);
    write_matrix(&mut out, "B", &design.spec.b);
    write_matrix(&mut out, "K (u = -K x)", &design.k);
    write_matrix(&mut out, "P (DARE)", &design.p);
    match regulator_terminal_set(design)? {
        None => out.push_str("terminal set: none\n"),
        Some(set) => {
            out.push_str(&format!(
                "terminal set {{x : H x <= h}} at the origin reference: {} halfspaces\n",
                set.rows()
            ));
            let mut hh = DMatrix::zeros(set.rows(), set.dim() + 1);
            hh.columns_mut(0, set.dim()).copy_from(&set.h_mat);
            hh.column_mut(set.dim()).copy_from(&set.h_vec);
            write_matrix(&mut out, "[H | h]", &hh);
        }
    }
    if let Some(robust) = &design.robust {
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.4e}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        out.push_str(&format!(
            "robust to the linearization error (nonlinear dynamics): bounds scaled by [{}], \
             error bound per sample [{}]\n\
             safe set-point range {:.4} .. {:.4}; safe set-point limit {:.4} \
             (the governor keeps every bound with any setpoint_limit)\n",
            robust
                .scales
                .iter()
                .map(|s| format!("{s:.3}"))
                .collect::<Vec<_>>()
                .join(", "),
            list(&robust.error_bound),
            robust.setpoint_range.0,
            robust.setpoint_range.1,
            robust.setpoint_limit,
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_example_document_has_the_papers_gain_and_eight_facets() {
        let design = load_design("paper-example").unwrap();
        let doc = design_json(&design).unwrap();
        let k = doc["K"][0].as_array().unwrap();
        assert!((k[0].as_f64().unwrap() - 1.6478).abs() < 1e-4);
        assert!((k[1].as_f64().unwrap() - 11.8344).abs() < 1e-4);
        // The paper's terminal set is an octagon: eight irredundant halfspaces.
        let h = doc["terminal_set"]["h"].as_array().unwrap();
        assert_eq!(h.len(), 8);
        assert_eq!(doc["terminal_set"]["H"].as_array().unwrap().len(), 8);
        assert_eq!(doc["A"][1][1].as_f64().unwrap(), 0.9315);
    }

    #[test]
    fn no_terminal_gives_null() {
        let mut raw = catalog::raw("paper-example").unwrap();
        raw.terminal = Some("none".into());
        let spec = plant_model::ProblemSpec::from_raw(&raw).unwrap();
        let doc = design_json(&Design::new(spec).unwrap()).unwrap();
        assert!(doc["terminal_set"].is_null());
    }

    #[test]
    fn text_lists_every_block() {
        let design = load_design("ball-and-beam").unwrap();
        let text = design_text(&design).unwrap();
        for needle in [
            "problem ball-and-beam (dt = 0.05 s, 3 states, 1 input)\n",
            "A (3x3)",
            "B (3x1)",
            "K (u = -K x)",
            "P (DARE)",
            "terminal set",
        ] {
            assert!(text.contains(needle), "{needle} missing from\n{text}");
        }
    }
}
