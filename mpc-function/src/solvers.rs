//! The solver choice: the Riccati interior-point solver ([`crate::riccati`], the default)
//! or Clarabel ([`crate::clarabel::HorizonSolver`], the reference), and the hand-over between
//! them.
//!
//! With [`SolverKind::Riccati`] a horizon is solved by the Riccati solver; when it is
//! undecided (no convergence and no infeasibility certificate within its iteration
//! limit, or a converged plan that fails the constraint check) the same horizon is solved
//! again by Clarabel, whose status and plan are then the answer. Such a result reports
//! the iterations of both solvers and says so in its `message`. With
//! [`SolverKind::Clarabel`] only Clarabel runs, as before the Riccati solver existed.
//!
//! A problem whose spec has nonlinear `dynamics` is solved by the SQP of [`crate::sqp`]
//! instead ([`SolverSet::solve_nonlinear`]), whose QPs are the Riccati solver's whatever
//! the kind (Clarabel is the reference of the linear MPC; the nonlinear MPC's is CasADi
//! with IPOPT, in the Python tests).
//!
//! Both solvers take the same [`QpShape`] (every row of the terminal set) and the same
//! [`Target`] (the reference's right-hand sides), so one [`SolverSet`] per (problem, N)
//! serves every reference at the same cost.

use std::fmt;
use std::str::FromStr;

use mpc_protocol::Status;

use crate::clarabel::{HorizonSolver, SolverSettings};
use crate::qp::{Outcome, QpShape, Target};
use crate::riccati::{RiccatiSettings, RiccatiSolver, WarmStart};
use crate::sqp::{SqpSettings, SqpSolver};

/// Which QP solver answers the horizons.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SolverKind {
    /// The Riccati interior-point solver, handing undecided horizons to Clarabel.
    #[default]
    Riccati,
    /// Clarabel alone (the reference implementation).
    Clarabel,
}

impl SolverKind {
    /// The name used on the command line and in reports: `riccati` or `clarabel`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Riccati => "riccati",
            Self::Clarabel => "clarabel",
        }
    }
}

impl fmt::Display for SolverKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SolverKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "riccati" => Ok(Self::Riccati),
            "clarabel" => Ok(Self::Clarabel),
            other => Err(format!(
                "unknown solver {other:?}, expected riccati or clarabel"
            )),
        }
    }
}

/// The solvers of one (problem, N): built on first use, reused for every reference.
#[derive(Debug)]
pub struct SolverSet {
    kind: SolverKind,
    horizon: usize,
    riccati: Option<RiccatiSolver>,
    clarabel: Option<HorizonSolver>,
    sqp: Option<SqpSolver>,
}

impl SolverSet {
    /// An empty set for `horizon` (solvers are built by the first solve that needs them).
    #[must_use]
    pub fn new(kind: SolverKind, horizon: usize) -> Self {
        Self {
            kind,
            horizon,
            riccati: None,
            clarabel: None,
            sqp: None,
        }
    }

    /// Solves the horizon of a nonlinear problem (`dynamics`, its spec's) with the SQP of
    /// [`crate::sqp`], warm-started from (and leaving its solution in) `warm` if given,
    /// else from the input rows `guess` if given ([`SqpSolver::solve`]).
    pub fn solve_nonlinear(
        &mut self,
        shape: &QpShape,
        dynamics: &std::sync::Arc<plant_model::Dynamics>,
        x0: &[f64],
        target: &Target,
        settings: (&RiccatiSettings, &SqpSettings),
        (warm, guess): (Option<&mut WarmStart>, Option<&mpc_protocol::Rows>),
    ) -> Outcome {
        if self.sqp.is_none() {
            match SqpSolver::new(shape, dynamics.clone(), self.horizon, settings.0) {
                Ok(solver) => self.sqp = Some(solver),
                Err(e) => return Outcome::without_plan(Status::Failed, 0, Some(e)),
            }
        }
        match self.sqp.as_mut() {
            Some(solver) => solver.solve(x0, target, settings.1, (warm, guess)),
            None => Outcome::without_plan(Status::Failed, 0, None),
        }
    }

    /// Solves the horizon from `x0` towards `target` with the chosen solver (see the
    /// module docs for the hand-over). With `warm`, the Riccati solver starts from the
    /// solution in it and leaves its own there ([`RiccatiSolver::solve_warm`]); a horizon
    /// that Clarabel answers empties it.
    pub fn solve(
        &mut self,
        shape: &QpShape,
        x0: &[f64],
        target: &Target,
        settings: (&RiccatiSettings, &SolverSettings),
        warm: Option<&mut WarmStart>,
    ) -> Outcome {
        let (riccati, clarabel) = settings;
        if self.kind == SolverKind::Clarabel {
            return self.clarabel(shape, x0, target, clarabel);
        }
        if self.riccati.is_none() {
            match RiccatiSolver::new(shape, self.horizon, riccati) {
                Ok(solver) => self.riccati = Some(solver),
                Err(e) => return Outcome::without_plan(Status::Failed, 0, Some(e)),
            }
        }
        let Some(solver) = self.riccati.as_mut() else {
            return Outcome::without_plan(Status::Failed, 0, None);
        };
        // A failed warm solve has emptied `warm`: Clarabel's answer leaves no start.
        let first = match warm {
            Some(warm) => solver.solve_warm(shape, x0, target, warm),
            None => solver.solve(shape, x0, target),
        };
        if first.status != Status::Failed {
            return first;
        }
        let reason = first.message.unwrap_or_default();
        let mut second = self.clarabel(shape, x0, target, clarabel);
        second.iterations = second.iterations.saturating_add(first.iterations);
        let handed = format!(
            "handed to Clarabel after {} Riccati iterations ({reason})",
            first.iterations
        );
        second.message = Some(match second.message {
            Some(m) => format!("{handed}: {m}"),
            None => handed,
        });
        second
    }

    fn clarabel(
        &mut self,
        shape: &QpShape,
        x0: &[f64],
        target: &Target,
        settings: &SolverSettings,
    ) -> Outcome {
        if self.clarabel.is_none() {
            match HorizonSolver::new(shape, self.horizon, settings) {
                Ok(solver) => self.clarabel = Some(solver),
                Err(e) => return Outcome::without_plan(Status::Failed, 0, Some(e.to_string())),
            }
        }
        match self.clarabel.as_mut() {
            Some(solver) => solver.solve(shape, x0, target),
            None => Outcome::without_plan(Status::Failed, 0, None),
        }
    }
}
