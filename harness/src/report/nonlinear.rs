//! The nonlinear section of `report.html`: the runs on the ball and beam's nonlinear
//! physics ([`PaperResult::nonlinear`]), their table, their figure and a text per run of
//! why the ball leaves the beam, every number from the runs
//! ([`crate::nonlinear::facts`]).

use std::fmt::Write as _;

use plant_model::ProblemSpec;
use plant_model::tolerance::{BOUND_TOL, allowance};

use super::{TABLE_CLOSE, TABLE_OPEN, discards, esc, figure, file_item, model_error, x1_bounds};
use crate::results::{Outcome, PaperResult};
use crate::text::num;

/// A measured value in text: four decimals without trailing zeros (`0.3486`, `10`),
/// `2.1e-7` below 0.001.
fn value_text(x: f64) -> String {
    if x != 0.0 && x.abs() < 1e-3 {
        return format!("{x:.1e}");
    }
    let s = num(x, 4);
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// `ball position 0.0086 m` for a value of a quantity named `ball position m` (its last
/// word the unit), `x2 0.35` (the `symbol`) when it has no name.
fn named_value(name: Option<&str>, symbol: String, value: f64) -> String {
    match name.and_then(|n| n.rsplit_once(' ')) {
        Some((name, unit)) => format!("{name} {} {unit}", value_text(value)),
        None => format!("{symbol} {}", value_text(value)),
    }
}

/// A value of state `i` of `spec`, with its name ([`named_value`]).
fn state_value(spec: &ProblemSpec, i: usize, value: f64) -> String {
    named_value(spec.names.state(i), format!("x{}", i + 1), value)
}

/// `10 (its bound)` for an input at one of its bounds, else the value.
fn input_value(spec: &ProblemSpec, j: usize, u: f64) -> String {
    let at_bound = (u - spec.u_max[j]).abs() < 1e-9 || (u - spec.u_min[j]).abs() < 1e-9;
    format!(
        "{}{}",
        value_text(u),
        if at_bound { " (its bound)" } else { "" }
    )
}

/// `r' = v, v' = 5/7*(...), a' = 0.44*V (RK4, 4 steps per sample)`: the plant's
/// dynamics as its spec writes them.
fn dynamics_text(o: &Outcome) -> Option<String> {
    let d = o.run.prepared.plant.plant_dynamics()?;
    let f: Vec<String> = d
        .state_symbols()
        .iter()
        .zip(d.f_text())
        .map(|(x, f)| format!("{x}' = {f}"))
        .collect();
    let integrator = d.integrator();
    Some(format!(
        "{} ({}, {} steps per sample)",
        f.join(", "),
        integrator.method.as_str(),
        integrator.substeps
    ))
}

/// The table of the nonlinear section.
fn nonlinear_table(out: &mut String, outcomes: &[Outcome]) {
    out.push_str(TABLE_OPEN);
    out.push_str(
        "><tr><th>scenario</th><th>controller's model</th><th>true plant</th><th>closed loop %</th>\
         <th>max |x1|</th><th>samples off the beam</th><th>first off the beam</th>\
         <th>largest one-sample prediction error of the controller's model</th></tr>\n",
    );
    for o in outcomes {
        let m = &o.metrics;
        let facts = crate::nonlinear::facts(o);
        let spec = o.run.prepared.spec();
        let errors: Vec<String> = facts
            .model_error
            .iter()
            .enumerate()
            .map(|(i, e)| state_value(spec, i, *e))
            .collect();
        let cls = if m.leaves_x1_bounds {
            " class=\"worse\""
        } else {
            ""
        };
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td class=\"text\">{}</td><td>{}</td><td{cls}>{}</td><td{cls}>{} of {}</td><td>{}</td><td class=\"text\">{}</td></tr>",
            esc(&m.scenario),
            esc(&o.run.prepared.problem),
            esc(&model_error(o)),
            num(m.closed_loop_pct, 1),
            num(m.max_abs_x1, 4),
            facts.samples_outside_x1,
            m.samples,
            facts.first_outside_x1.map_or_else(
                || "-".into(),
                |f| format!(
                    "{} s, {}",
                    num(f.t_s, 2),
                    crate::nonlinear::mode_text(f.mode)
                )
            ),
            esc(&errors.join(", "))
        );
    }
    out.push_str(TABLE_CLOSE);
    out.push('\n');
}

/// What a run of the nonlinear section did and why, from its results: where the ball
/// left the beam, how far the controller's model is from the plant, and the run it is
/// compared with. `None` for a run on a linear plant (a counterpart).
fn nonlinear_text(o: &Outcome, result: &PaperResult) -> Option<String> {
    let plant = &o.run.prepared.plant;
    plant.plant_dynamics()?;
    let spec = o.run.prepared.spec();
    let m = &o.metrics;
    let facts = crate::nonlinear::facts(o);
    let bound = x1_bounds(std::slice::from_ref(o), |_| true);
    let mut text = format!("{}: ", o.run.name());
    if spec.dynamics.is_some() {
        let _ = write!(
            text,
            "the controller predicts with the plant's own nonlinear dynamics ({}; its one-sample \
             prediction is off the plant by at most {}, the plant integrating finer), and its LQR \
             gain is designed on their linearization. ",
            esc(&plant.name),
            esc(&largest_error(spec, &facts.model_error))
        );
        if let Some(robust) = &o.run.prepared.design.robust {
            let _ = write!(
                text,
                "Its terminal set is robust to the linearization error (at most {} per sample \
                 over the bounds scaled by {}), and in local mode a reference governor moves the \
                 LQR's set-point only to set-points whose set holds the predicted state (safe \
                 range {} to {}). ",
                esc(&robust
                    .error_bound
                    .iter()
                    .enumerate()
                    .map(|(i, e)| state_value(spec, i, *e))
                    .collect::<Vec<_>>()
                    .join(", ")),
                esc(&robust
                    .scales
                    .iter()
                    .map(|v| value_text(*v))
                    .collect::<Vec<_>>()
                    .join(", ")),
                value_text(robust.setpoint_range.0),
                value_text(robust.setpoint_range.1),
            );
        }
        if m.invocations.total > 0 {
            let _ = write!(
                text,
                "The cloud solves the nonlinear MPC of the same spec (sequential quadratic                  programming on the Riccati solver, the exact Hessian, mpc_function::sqp)                  towards the nearest set-point of that range; the execution-time model ({})                  counts the interior-point iterations of every QP of the SQP, and {} of {}                  answers arrived too late. ",
                esc(&o
                    .run
                    .prepared
                    .scenario
                    .file
                    .cloud
                    .as_ref()
                    .map_or_else(String::new, |c| c.exec.describe())),
                m.invocations.late,
                m.invocations.total
            );
        }
    } else {
        let linearization =
            (&spec.a - &plant.a).amax() < 1e-9 && (&spec.b - &plant.b).amax() < 1e-9;
        let _ = write!(
            text,
            "the controller certifies every plan on its own linear model {}, {} of {}'s dynamics, \
             and the MPC's plans use the room that model leaves them{}. \
             On the plant its one-sample prediction is off by up to {}",
            esc(&o.run.prepared.problem),
            if linearization {
                "the linearization at the operating point"
            } else {
                "a linear model that is not the linearization"
            },
            esc(&plant.name),
            esc(&at_bounds(spec, &facts)),
            esc(&facts
                .model_error
                .iter()
                .enumerate()
                .map(|(i, e)| state_value(spec, i, *e))
                .collect::<Vec<_>>()
                .join(", "))
        );
        if let Some(w) = &facts.worst_prediction {
            let inputs: Vec<String> =
                w.u.iter()
                    .enumerate()
                    .map(|(j, u)| input_value(spec, j, *u))
                    .collect();
            let _ = write!(
                text,
                "; the most (for its range) at t = {} s, with x1 = {} and the input at {}: \
                 that is what the linear model leaves out of f there",
                num(w.t_s, 2),
                value_text(w.x[0]),
                esc(&inputs.join(", "))
            );
        }
        text.push_str(". ");
    }
    let _ = write!(
        text,
        "The ball reaches max |x1| = {} (the beam ends at {bound}) and is off the beam in {} of {} samples",
        value_text(m.max_abs_x1),
        facts.samples_outside_x1,
        m.samples
    );
    let asks = m.invocations.total > 0;
    if asks {
        let _ = write!(
            text,
            " ({} of them assisted)",
            facts.samples_outside_x1_assisted
        );
    }
    if let Some(first) = facts.first_outside_x1 {
        let _ = write!(
            text,
            ", first at t = {} s in {} mode{}",
            num(first.t_s, 2),
            crate::nonlinear::mode_text(first.mode),
            if first.horizon > 0 {
                format!(" (horizon {})", first.horizon)
            } else {
                String::new()
            }
        );
    }
    if asks {
        let _ = write!(
            text,
            "; {}% of the samples were assisted and {} answers were discarded",
            num(m.closed_loop_pct, 1),
            esc(&discards(m))
        );
    }
    text.push('.');
    if let Some(c) = result.counterpart(o.run.name()) {
        let _ = write!(
            text,
            " {}, the same on {} as the true plant, reaches max |x1| = {}{}.",
            esc(c.run.name()),
            esc(&c.run.prepared.plant.name),
            value_text(c.metrics.max_abs_x1),
            if c.metrics.leaves_x1_bounds {
                " and leaves the beam too"
            } else {
                " and keeps the ball on the beam"
            }
        );
    }
    Some(text)
}

/// `: while assisted, beam angle 0.7854 rad and input 10 reach their bounds`: the
/// states (but x1) and inputs whose largest assisted `|value|` comes within
/// [`BOUND_TOL`](plant_model::tolerance::BOUND_TOL) of their bound; empty when none does.
fn at_bounds(spec: &ProblemSpec, facts: &crate::nonlinear::Facts) -> String {
    // Within the tolerance of the smaller bound magnitude (both bounds finite, nonzero).
    let near = |peak: f64, lo: f64, hi: f64| {
        let bound = lo.abs().min(hi.abs());
        bound.is_finite() && bound > 0.0 && peak >= bound - allowance(BOUND_TOL, bound)
    };
    let mut parts = Vec::new();
    for (i, &peak) in facts.assisted_peak_x.iter().enumerate().skip(1) {
        if near(peak, spec.x_min[i], spec.x_max[i]) {
            parts.push(state_value(spec, i, peak));
        }
    }
    for (j, &peak) in facts.assisted_peak_u.iter().enumerate() {
        if near(peak, spec.u_min[j], spec.u_max[j]) {
            parts.push(named_value(
                spec.names.input(j),
                format!("u{}", j + 1),
                peak,
            ));
        }
    }
    if parts.is_empty() {
        String::new()
    } else {
        format!(
            ": while assisted, {} reach{} {} bound{}",
            parts.join(" and "),
            if parts.len() == 1 { "es" } else { "" },
            if parts.len() == 1 { "its" } else { "their" },
            if parts.len() == 1 { "" } else { "s" }
        )
    }
}

/// The largest entry of `errors`, relative to its state's bound range, as
/// [`state_value`] writes it.
fn largest_error(spec: &ProblemSpec, errors: &[f64]) -> String {
    let relative = |i: usize| {
        let range = spec.x_max[i] - spec.x_min[i];
        if range.is_finite() && range > 0.0 {
            errors[i] / range
        } else {
            errors[i]
        }
    };
    (0..errors.len())
        .max_by(|&a, &b| relative(a).total_cmp(&relative(b)))
        .map_or_else(|| "-".into(), |i| state_value(spec, i, errors[i]))
}

/// The nonlinear section: its table, its figure and what its runs show.
pub(super) fn section(out: &mut String, result: &PaperResult) {
    let Some(first) = result.nonlinear.first() else {
        return;
    };
    let plant = result
        .nonlinear
        .iter()
        .find(|o| o.run.prepared.plant.plant_dynamics().is_some())
        .unwrap_or(first);
    let _ = writeln!(
        out,
        "<h2>Beyond the paper: the nonlinear ball and beam</h2>\n<p class=\"note\">The paper's process is \
         linear. These runs put the ball and beam's physics in the loop, {} ({}), with the paper's costs, bounds \
         and settings; a run on a linear plant beside each is what it is compared with. From \
         <a href=\"nonlinear.csv\">nonlinear.csv</a>; every number is under <code>nonlinear</code> in \
         <a href=\"summary.json\">summary.json</a>.</p>",
        esc(&plant.run.prepared.plant.name),
        esc(&dynamics_text(plant).unwrap_or_else(|| "linear".into()))
    );
    nonlinear_table(out, &result.nonlinear);
    figure(
        out,
        "nonlinear_ball_position",
        &format!(
            "Ball position x1 against time on the nonlinear plant (red) and on a linear one (dashed), with the {} m ends of the beam and the reference (gray, dashed)",
            x1_bounds(&result.nonlinear, |_| true)
        ),
    );
    out.push_str("<h3>Why the ball leaves the beam, or stays on it</h3><ul>\n");
    for o in &result.nonlinear {
        if let Some(text) = nonlinear_text(o, result) {
            let _ = writeln!(out, "<li>{text}</li>");
        }
    }
    out.push_str("</ul>\n<ul>\n");
    for o in &result.nonlinear {
        file_item(out, o);
    }
    out.push_str("</ul>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_in_text_drop_trailing_zeros_and_small_ones_are_scientific() {
        assert_eq!(value_text(10.0), "10");
        assert_eq!(value_text(0.34857), "0.3486");
        assert_eq!(value_text(0.0), "0");
        assert_eq!(value_text(-0.0), "0");
        assert_eq!(value_text(3.4e-9), "3.4e-9");
        assert_eq!(value_text(-0.5), "-0.5");
    }
}
