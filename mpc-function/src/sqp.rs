//! The nonlinear MPC of one horizon, for a spec with `dynamics`: sequential quadratic
//! programming whose QPs are the Riccati interior-point solver ([`crate::riccati`]) with
//! stage-varying dynamics ([`crate::qp::Stages`]).
//!
//! # The nonlinear program
//!
//! The MPC of [`crate::qp`] with the model replaced by one sample of the spec's
//! integrator, `x_{k+1} = F(x_k, u_k)` ([`plant_model::Dynamics::step`], deviations from
//! the operating point), in multiple shooting form (every `x_k`, `k = 1..N`, a variable):
//!
//! ```text
//! minimize    J(x, u) = Σ_{k<N} e_k'Q e_k + v_k'R v_k + e_N'P e_N      e = x - x_r, v = u - u_r
//! subject to  x_{k+1} = F(x_k, u_k)                                    k = 0..N-1, x_0 given
//!             x_min <= x_k <= x_max                                    k = 1..N-1
//!             u_min <= u_k <= u_max                                    k = 0..N-1
//!             H e_N <= h - G θ                                         (unless `terminal: none`)
//! ```
//!
//! the same cost, bounds, reference `(x_r, u_r)` and terminal set as the linear MPC (for a
//! nonlinear spec the design's terminal set is robust to the linearization error, so a
//! plan that ends in it ends where the LQR keeps the nonlinear model safe).
//!
//! # One iteration
//!
//! At the iterate `z̄ = (x̄, ū)` (`x̄_0 = x_0`) each stage is linearized exactly (the
//! compiled derivatives of `f` through the integrator's chain rule,
//! [`plant_model::Dynamics::linearize_in`]):
//! `F(x, u) ≈ F_k + A_k (x - x̄_k) + B_k (u - ū_k)`, which in the QP's deviations is
//! `e_{k+1} = A_k e_k + B_k v_k + c_k` with `c_k = F_k - x_r - A_k ē_k - B_k v̄_k`. The QP
//! with these stages and the cost, bounds and terminal rows above (all of them linear in
//! `z`, so the QP keeps them exactly) is solved by the Riccati solver; its solution `z̃`
//! gives the step `Δ = z̃ - z̄`.
//!
//! # The Hessian
//!
//! The QP's Hessian is the exact Hessian of the Lagrangian: per stage, in `(e_k, v_k)`
//! and for the halved objective, `H_k = blkdiag(Q, R) + Σ_i ν_{k,i} ∇²F_i(x̄_k, ū_k)`,
//! with `ν_k` the multipliers of stage k's dynamics from the QP before (the Riccati
//! solver's costates, [`RiccatiSolver::costates`]; the linear MPC's for the first QP of
//! a cold start) and `Σ_i ν_{k,i} ∇²F_i` exact (from the same pass,
//! [`plant_model::Dynamics::linearize_in`]), and the terminal block `P`. Its linear
//! terms make the QP's gradient at `z̄` the objective's ([`crate::qp::StageCost`]). The
//! stage blocks may be indefinite (on the ball and beam, the first stages of a step
//! towards a far reference have an eigenvalue near -4); the Riccati factorization only
//! needs the reduced Hessian (on the dynamics) positive definite, and succeeds exactly
//! then. When it does not (a pivot, or no convergence), the same iteration is solved
//! again with each stage block's eigenvalues raised to a small positive floor (from the
//! blocks already made: the model is not evaluated again). (Raising
//! them always, or leaving out the curvature, the Gauss-Newton Hessian, converges
//! linearly: from rest towards +0.45 m at N = 22, 29 and 60 iterations instead of 4.)
//! With `n + m` above [`plant_model::Dynamics::MAX_HESSIAN_VARIABLES`] the QP takes the
//! Gauss-Newton Hessian `blkdiag(Q, R)`. A different Hessian changes the path, not the
//! answer: at a point where the QP's step is zero, its KKT conditions are the nonlinear
//! program's whatever the Hessian.
//!
//! # Globalization
//!
//! A backtracking line search on the exact penalty `φ_ρ(z) = J(z) + ρ C(z)`, where
//! `C(z) = Σ_k ‖F(x_k, u_k) - x_{k+1}‖₁` (the dynamics' defects) plus the ℓ1 violation of
//! the state bounds and terminal rows. The full step `Δ` makes the linearized defects and
//! every linear violation zero, so the directional derivative of `φ_ρ` along `Δ` is at
//! most `∇J'Δ - ρ C(z̄)`. The penalty grows when needed to
//! `ρ >= 2 (∇J'Δ + ½ Δ'∇²J Δ) / C(z̄)` (Nocedal and Wright, eq. 18.36, with `σ = 1`),
//! which makes `Δ` a descent direction; without violations (`C = 0`) `z̄` is feasible for
//! the QP and `Δ` minimizes its convex model, so `∇J'Δ <= -½ Δ'∇²JΔ <= 0` already. The
//! step `α ∈ {1, ½, ¼, ...}` is the first with `φ_ρ(z̄ + αΔ) <= φ_ρ(z̄) + 10⁻⁴ α D`
//! (`D` the bound on the directional derivative above, and an allowance of 16 ulp of
//! `φ_ρ` for its rounding); none down to `2⁻³⁰` is `failed`. The full step is
//! linearized as the next iteration would linearize it (the same multipliers), its
//! defects from that pass (the same bits as one sample alone), and if it is accepted its
//! stages are the next QP's, so that it is evaluated once (about nine trials in ten are
//! the first, `α = 1`). A shorter step, and the full step once one was rejected in the
//! solve, is first evaluated by its defects alone (one sample per stage, about a sixth
//! of a linearization) and linearized only when accepted: the same points, the same
//! bits, and on `mpc-bench --states near` 1.4 % fewer instructions on the state that
//! has no plan, whose SQPs take short steps before their QPs turn infeasible.
//!
//! # Start
//!
//! Cold: the plan of the linear MPC (the design's QP, whose model is the linearization at
//! the operating point), its states and inputs as they are (multiple shooting: the
//! iterate has the defects of the linear model, which the first QP's linearized dynamics
//! close), and its multipliers for the first QP; when the linear MPC has no plan, the
//! LQR policy `u_k = u_r - K (x_k - x_r)`, clamped to the input bounds, rolled out on `F`.
//! (From the LQR policy, the linearization about its rollout can be far from the
//! solution: from the ball at -0.45 m towards +0.45 m its QP has no solution. The linear
//! plan rolled out on `F` instead of its own states can leave the bounds far behind:
//! from the ball at -0.52 m towards +0.45 m at N = 22 by 77 in ℓ1, where the SQP took
//! four iterations to find its QP infeasible instead of two; `mpc-bench --states near`
//! 30 % faster, the same answers in `tests/python/test_nonlinear_mpc_reference.py`.)
//!
//! The cold starts of one chain (one `x0` and target) share what they learn, which a
//! failed solve does not forget (kept with the [`WarmStart`]):
//!
//! - A linear MPC that the Riccati solver proved infeasible at `N'` (its certificate)
//!   is not solved again for `N < N'`: it is infeasible there too, since the terminal
//!   set is invariant for the design's model under the LQR within the bounds, so a plan
//!   of `N` stages extends to one of `N + 1` (with `terminal: none` nothing is
//!   skipped).
//! - The LQR start, whose rollout and linearization (with `ν = 0`) do not depend on
//!   the horizon, is taken from the longest horizon that made it.
//!
//! The outcome is bit for bit a lone solve's, in fewer iterations
//! (`tests/sqp.rs`); on `mpc-bench --states near`, the state whose 17 horizons all fail
//! takes 17 % fewer instructions.
//!
//! Warm ([`WarmStart`], the solution of another horizon of the same request, as the
//! linear warm chains): its multipliers start the first QP, and its multipliers of the
//! dynamics (kept with it by the SQP that solved it) weigh the first QP's curvature for
//! the stages both have, so that the first step is a Newton step too (with the
//! trial-point linearization below, about 7 % less time on nominal and mixed states).
//! From a longer horizon (the engine's chains run longest first) the iterate is the
//! first `N` stages of that solve's last iterate, and the first QP its stages as that
//! solve linearized them (kept with the warm start): the
//! linearization is exact for that iterate, so none is repeated (a shorter horizon's
//! first SQP iteration costs one QP; on `mpc-bench --states near`, the state whose 17
//! horizons are all optimal took 20 % less time). From a shorter one: its inputs for the
//! stages both horizons have, then the LQR policy, rolled out on `F`. The QPs of later
//! iterations start from the QP before them (the Riccati solver's own warm
//! start). A start changes the path, never the tests that end the solve. (A failed
//! horizon's last iterate as the next horizon's start was tried: 18 % fewer SQP
//! iterations on `mpc-bench --states near`, but 10 of 77 random problems that IPOPT and
//! a cold start solve failed from it, `tests/python/test_nonlinear_mpc_reference.py`; a
//! failed solve empties the warm start.)
//!
//! # Statuses
//!
//! - **optimal** when the KKT conditions of the nonlinear program hold at a point `z*`
//!   to the settings' tolerances, by either of two tests:
//!   - *At a QP's solution.* When the line search takes the full step, the new iterate
//!     is the QP's solution `z̃`. Its defects must be at most
//!     [`SqpSettings::tol_defect`]. Its gradient of the Lagrangian, with the QP's
//!     multipliers, must differ from the QP's own by at most
//!     [`SqpSettings::tol_stationarity`]` (1 + ‖ν‖∞)`: per stage,
//!     `([Â_k B̂_k] - [A_k B_k])'ν_k - W_k Δ_k`, with `[Â_k B̂_k]` the Jacobians at `z̃`
//!     (from the linearization the line search makes there anyway), `[A_k B_k]` the
//!     QP's and `W_k` the curvature part of the QP's Hessian. The objective is quadratic
//!     and the bounds linear, so nothing else differs, and the QP's own KKT conditions
//!     (its dual residual, complementarity, and the bounds and terminal rows, which are
//!     the program's) hold to the Riccati solver's tolerances. This test saves the QP
//!     that would only confirm the step: on `mpc-bench --states near`, a horizon
//!     started from a longer one takes one QP instead of two, and the state whose 17
//!     horizons are all optimal takes 10 % fewer instructions.
//!   - *By the step.* The QP at the iterate, solved to the Riccati solver's tolerances,
//!     moves no variable by more than [`SqpSettings::tol_step`]` (1 + ‖z̄‖∞)`, and the
//!     defects are at most [`SqpSettings::tol_defect`]. The QP's KKT conditions at `z̃`
//!     are then the nonlinear program's with the Jacobians of `z̄` instead of `z̃`: `z̃`
//!     is a KKT point of the nonlinear program up to a stationarity error of
//!     `‖(J_F(z̃) - J_F(z̄))'ν‖` (`O(‖Δ‖)`) and defects of `O(‖Δ‖²)`.
//!
//!   The plan returned is `z*`'s inputs rolled out on `F` from `x_0` (exactly the
//!   controller's rollout), and it must pass the plan check of every solver
//!   ([`crate::qp::plan_violation`]: state bounds and terminal rows within
//!   [`plant_model::tolerance::PLAN_TOL`]), else `failed`. A local solution: the
//!   program is not convex, and another plan may cost less.
//! - **infeasible** only when decided before any solve ([`crate::qp::precheck`]: the
//!   state outside its bounds, or a reference whose terminal set is empty). A QP of the
//!   iteration that the Riccati solver proves infeasible proves the linearization
//!   infeasible, not the nonlinear program, so it is `failed`, saying so.
//! - **failed** otherwise, with the SQP and QP iteration counts in its `message`: not
//!   converged within [`SqpSettings::max_iter`] iterations, no acceptable step, a QP the
//!   Riccati solver does not solve, or a non-finite rollout.
//!
//! `iterations` counts the interior-point iterations of all the QPs of the solve (what
//! the work is proportional to); the `message` of an `optimal` result gives the SQP
//! iterations too.

// Index loops over small row-major matrices mirror the formulas above.
#![allow(clippy::needless_range_loop)]

use std::sync::Arc;

use mpc_protocol::{Rows, Status};
use plant_model::{Dynamics, Workspace};

use crate::qp::{
    ColdStart, Linearized, Outcome, QpShape, Stage, StageCost, Target, before_solve,
    plan_violation, quad_form,
};
use crate::riccati::{RiccatiSettings, RiccatiSolver, WarmStart};

/// Settings of the SQP ([`SqpSolver`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SqpSettings {
    /// Largest number of SQP iterations (QPs solved); more is `failed`.
    pub max_iter: u32,
    /// Convergence: the largest change of any variable in the last step, relative to
    /// `1 + ‖z‖∞`.
    pub tol_step: f64,
    /// Convergence: the largest defect `|F(x_k, u_k) - x_{k+1}|` of the iterate.
    pub tol_defect: f64,
    /// Convergence at a QP's solution: the largest entry of the gradient of the
    /// Lagrangian there with the QP's multipliers, less the QP's own (in the halved
    /// objective's units), relative to `1 + ‖ν‖∞` (the largest multiplier of the
    /// dynamics).
    pub tol_stationarity: f64,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            max_iter: 60,
            tol_step: 1e-8,
            tol_defect: 1e-9,
            tol_stationarity: 1e-10,
        }
    }
}

impl SqpSettings {
    /// Checks that the tolerances are positive and finite and `max_iter >= 1`.
    ///
    /// # Errors
    ///
    /// A message naming the offending setting.
    pub fn validate(&self) -> Result<(), String> {
        for (name, value) in [
            ("tol_step", self.tol_step),
            ("tol_defect", self.tol_defect),
            ("tol_stationarity", self.tol_stationarity),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!("sqp setting {name} is {value}, expected > 0"));
            }
        }
        if self.max_iter == 0 {
            return Err("sqp setting max_iter is 0, expected >= 1".to_owned());
        }
        Ok(())
    }
}

/// The Armijo constant of the line search.
const ARMIJO: f64 = 1e-4;
/// The shortest step tried.
const MIN_STEP: f64 = 1.0 / (1u64 << 30) as f64;

/// The SQP solver of one horizon of one nonlinear problem: its QP (the design's
/// [`QpShape`] with one stage per `k`, relinearized in place every iteration), the
/// Riccati solver of that QP and the iterate's buffers, all allocated once.
#[derive(Debug, Clone)]
pub struct SqpSolver {
    horizon: usize,
    n: usize,
    m: usize,
    dynamics: Arc<Dynamics>,
    shape: QpShape,
    qp: RiccatiSolver,
    /// The design's own QP (its `A`, `B` for every stage) and its solver: the linear MPC
    /// whose plan, rolled out on `F`, is the cold start.
    linear_shape: QpShape,
    linear: RiccatiSolver,
    /// The iterate: states `(N + 1) n` (`x_0` first), inputs `N m`, absolute.
    x: Vec<f64>,
    u: Vec<f64>,
    /// A trial point of the line search.
    x_try: Vec<f64>,
    u_try: Vec<f64>,
    /// The step `Δ` in the same layout.
    dx: Vec<f64>,
    du: Vec<f64>,
    /// The multipliers `ν_k` of the dynamics (N n) that weigh the curvature of `F` in the
    /// next QP's Hessian: the last QP's costates (zero before any).
    nu: Vec<f64>,
    /// The defects `|F(x_k, u_k) - x_{k+1}|` (N n) of the point the stages were last
    /// linearized at.
    stage_defects: Vec<f64>,
    /// Whether the exact Hessian is used (`n + m` within
    /// [`Dynamics::MAX_HESSIAN_VARIABLES`]); else the Gauss-Newton Hessian.
    exact_hessian: bool,
    /// The QP's own warm start when the caller gives none.
    own_warm: WarmStart,
    /// The buffers of the dynamics' fast path ([`Dynamics::linearize_in`]) and a stage's
    /// Hessian of the Lagrangian ((n + m)², row-major).
    ws: Workspace,
    hessian: Vec<f64>,
    /// Whether the stages' costs are the last [`Self::linearize`]'s (not an adopted
    /// linearization's, [`Self::adopt`]), for [`Self::convexify`].
    linearized_here: bool,
    /// One stage's gradient of the Lagrangian (n + m, [`stage_stationarity`]).
    residual: Vec<f64>,
}

impl SqpSolver {
    /// The solver of `horizon >= 1` stages of `shape` (a design's QP) with the model
    /// `dynamics` (that design's spec's).
    ///
    /// # Errors
    ///
    /// A message for `horizon == 0`, invalid settings or dynamics of other dimensions.
    pub fn new(
        shape: &QpShape,
        dynamics: Arc<Dynamics>,
        horizon: usize,
        riccati: &RiccatiSettings,
    ) -> Result<Self, String> {
        let (n, m) = (shape.states(), shape.inputs());
        if dynamics.states() != n || dynamics.inputs() != m {
            return Err(format!(
                "the dynamics have {} states and {} inputs, the QP {n} and {m}",
                dynamics.states(),
                dynamics.inputs()
            ));
        }
        if horizon == 0 {
            return Err("horizon must be at least 1".to_owned());
        }
        let stage = || {
            let mut stage = Stage::new(n, m, vec![0.0; n * n], vec![0.0; n * m], vec![0.0; n])?;
            if n + m <= Dynamics::MAX_HESSIAN_VARIABLES {
                stage.cost = Some(StageCost::zeros(n, m));
            }
            Ok::<Stage, String>(stage)
        };
        let stages = (0..horizon)
            .map(|_| stage())
            .collect::<Result<Vec<_>, _>>()?;
        let linear_shape = shape.clone();
        let mut linear = RiccatiSolver::new(&linear_shape, horizon, riccati)?;
        linear.keep_costates();
        let shape = shape.clone().with_stages(stages)?;
        let mut qp = RiccatiSolver::new(&shape, horizon, riccati)?;
        qp.keep_costates();
        let states = (horizon + 1) * n;
        let inputs = horizon * m;
        Ok(Self {
            horizon,
            n,
            m,
            shape,
            qp,
            linear_shape,
            linear,
            x: vec![0.0; states],
            u: vec![0.0; inputs],
            x_try: vec![0.0; states],
            u_try: vec![0.0; inputs],
            dx: vec![0.0; states],
            du: vec![0.0; inputs],
            nu: vec![0.0; horizon * n],
            stage_defects: vec![0.0; horizon * n],
            exact_hessian: n + m <= Dynamics::MAX_HESSIAN_VARIABLES,
            own_warm: WarmStart::default(),
            ws: dynamics.workspace(),
            hessian: vec![0.0; (n + m) * (n + m)],
            linearized_here: false,
            residual: vec![0.0; n + m],
            dynamics,
        })
    }

    /// The horizon `N` of this solver.
    #[must_use]
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Solves the nonlinear MPC from `x0` towards `target` (of the design's
    /// [`QpShape`]), starting from the solution in `warm` if it holds one (another
    /// horizon's, of the same request) and leaving this solve's last QP solution in it
    /// when optimal (else emptying it); without one, from the absolute input rows
    /// `guess` if given (for the stages they cover, the LQR after them; e.g. the
    /// client's last plan, shifted), and again from the cold start if that does not end
    /// `optimal`, else from the linear MPC's plan. Statuses as in the module docs,
    /// whatever the start.
    pub fn solve(
        &mut self,
        x0: &[f64],
        target: &Target,
        settings: &SqpSettings,
        (warm, guess): (Option<&mut WarmStart>, Option<&Rows>),
    ) -> Outcome {
        if let Some(outcome) = before_solve(&self.shape, x0, target) {
            return outcome;
        }
        if let Err(e) = settings.validate() {
            return Outcome::without_plan(Status::Failed, 0, Some(e));
        }
        match warm {
            Some(warm) => self.run_or_cold(x0, target, settings, (warm, guess)),
            None => {
                let mut own = std::mem::take(&mut self.own_warm);
                own.clear();
                let outcome = self.run_or_cold(x0, target, settings, (&mut own, guess));
                self.own_warm = own;
                outcome
            }
        }
    }

    /// [`Self::run`]; a solve from a `guess` that does not end `optimal` is solved again
    /// from the cold start, so that a guess can save iterations but never cost an
    /// answer the cold start finds (measured: from the controller's shifted plans alone,
    /// 16 % of `nonlinear-assisted-shortest`'s horizons failed, against none from cold).
    fn run_or_cold(
        &mut self,
        x0: &[f64],
        target: &Target,
        settings: &SqpSettings,
        (warm, guess): (&mut WarmStart, Option<&Rows>),
    ) -> Outcome {
        let guessed = warm.is_empty() && guess.is_some_and(|rows| rows.width() == Some(self.m));
        let first = self.run(x0, target, settings, (warm, guess));
        if !guessed || first.status == Status::Optimal {
            return first;
        }
        warm.clear();
        let mut second = self.run(x0, target, settings, (warm, None));
        second.iterations = second.iterations.saturating_add(first.iterations);
        let why = first.message.unwrap_or_default();
        second.message = Some(match second.message {
            Some(m) => format!("{m}, from the cold start after the guess failed ({why})"),
            None => format!("from the cold start after the guess failed ({why})"),
        });
        second
    }

    fn run(
        &mut self,
        x0: &[f64],
        target: &Target,
        settings: &SqpSettings,
        (warm, guess): (&mut WarmStart, Option<&Rows>),
    ) -> Outcome {
        let mut qp_iterations = 0u32;
        self.nu.fill(0.0);
        // The linearization at the iterate when the start or the line search left it in
        // the stages.
        let mut pending: Option<Defects> = None;
        let guess = guess.filter(|rows| rows.width() == Some(self.m));
        if let (true, Some(rows)) = (warm.is_empty(), guess) {
            // From the guess (the first QP then has the Gauss-Newton Hessian: no
            // multipliers yet).
            self.start(x0, target, rows.row_major());
        } else if warm.is_empty() {
            // Cold: the linear MPC's plan (the design's model), or the LQR policy if it
            // has none, and the linear MPC's multipliers for the first QP. A linear MPC
            // that a longer horizon's proved infeasible is not solved again.
            let proven = warm.cold_start(x0, target).linear_infeasible >= self.horizon;
            let linear = (!proven).then(|| {
                let linear = self.linear.solve_warm(&self.linear_shape, x0, target, warm);
                qp_iterations = linear.iterations;
                linear
            });
            let status = linear.as_ref().map(|l| l.status);
            if let Some(Outcome {
                status: Status::Optimal,
                states: Some(states),
                inputs: Some(inputs),
                ..
            }) = &linear
            {
                // Multiple shooting: the linear MPC's states as they are, defects and all.
                self.x.copy_from_slice(states.row_major());
                self.u.copy_from_slice(inputs.row_major());
                self.nu.copy_from_slice(self.linear.costates());
            } else {
                let cold = warm.cold_start(x0, target);
                if status == Some(Status::Infeasible) && !self.shape.terminal_h_e.is_empty() {
                    cold.linear_infeasible = cold.linear_infeasible.max(self.horizon);
                }
                pending = Some(self.lqr_start(x0, target, cold));
            }
        } else {
            // Warm: the solution of another horizon, with its multipliers of the dynamics
            // for the stages both have (the first QP's curvature).
            let kept = warm.costates();
            let shared = kept.len().min(self.nu.len());
            self.nu[..shared].copy_from_slice(&kept[..shared]);
            pending = self.reuse(x0, warm);
            if pending.is_none() {
                self.start(x0, target, warm.inputs());
            }
        }
        let mut rho = 0.0;
        // Once a full step was rejected, the next ones are tried by their defects first.
        let mut full_step_rejected = false;
        let fail = |iterations: u32, why: String| {
            Outcome::without_plan(Status::Failed, iterations, Some(why))
        };
        for sqp in 1..=settings.max_iter {
            let defects = match pending.take() {
                Some(defects) => defects,
                None => self.linearize(target, false, Point::Iterate),
            };
            if !defects.sum.is_finite() {
                warm.clear();
                return fail(
                    qp_iterations,
                    format!("the model is not finite at the iterate of SQP iteration {sqp}"),
                );
            }
            let mut qp = self.qp.solve_warm(&self.shape, x0, target, warm);
            qp_iterations = qp_iterations.saturating_add(qp.iterations);
            if qp.status == Status::Failed && self.exact_hessian {
                // The exact Hessian's reduced Hessian is not positive definite here (a
                // Riccati pivot, or no convergence): the same iteration, convexified.
                self.convexify(target);
                qp = self.qp.solve_warm(&self.shape, x0, target, warm);
                qp_iterations = qp_iterations.saturating_add(qp.iterations);
            }
            if qp.status == Status::Optimal {
                self.nu.copy_from_slice(self.qp.costates());
            }
            let (Status::Optimal, Some(inputs), Some(states)) = (qp.status, &qp.inputs, &qp.states)
            else {
                let what = match qp.status {
                    Status::Infeasible => "infeasible (a certificate for the linearization, \
                                           not for the nonlinear program)"
                        .to_owned(),
                    _ => format!(
                        "not solved ({})",
                        qp.message.as_deref().unwrap_or("no message")
                    ),
                };
                warm.clear();
                return fail(
                    qp_iterations,
                    format!("the QP of SQP iteration {sqp} is {what}"),
                );
            };
            // Δ = z̃ - z̄ (Δx_0 = 0).
            let mut step_inf = 0.0f64;
            let mut scale = 0.0f64;
            for ((d, &new), &old) in self.dx.iter_mut().zip(states.row_major()).zip(&self.x) {
                *d = new - old;
                step_inf = step_inf.max(d.abs());
                scale = scale.max(old.abs());
            }
            for ((d, &new), &old) in self.du.iter_mut().zip(inputs.row_major()).zip(&self.u) {
                *d = new - old;
                step_inf = step_inf.max(d.abs());
                scale = scale.max(old.abs());
            }
            if step_inf <= settings.tol_step * (1.0 + scale) && defects.max <= settings.tol_defect {
                warm.set_costates(&self.nu);
                self.store(warm.linearized_mut());
                return self.finish(x0, target, inputs.clone(), sqp, qp_iterations);
            }
            // The line search on φ_ρ = J + ρ C.
            let violation = defects.sum + self.bound_violation(&self.x, target);
            let cost = self.cost(&self.x, &self.u, target);
            let slope = self.cost_slope(target);
            let curvature = self.step_curvature();
            if violation > 0.0 {
                rho = f64::max(rho, 2.0 * (slope + curvature) / violation);
            }
            let derivative = slope - rho * violation;
            let merit = cost + rho * violation;
            let mut alpha = 1.0;
            loop {
                for ((t, &x), &d) in self.x_try.iter_mut().zip(&self.x).zip(&self.dx) {
                    *t = x + alpha * d;
                }
                for ((t, &u), &d) in self.u_try.iter_mut().zip(&self.u).zip(&self.du) {
                    *t = u + alpha * d;
                }
                // The full step linearized as the next iteration would (the same `ν`):
                // its defects for the merit, its stages kept if it is accepted (nine
                // full steps in ten are). A shorter one only rolls its stages forward
                // for the defects, the same bits, and is linearized once accepted.
                let point = if alpha == 1.0 {
                    Point::FullStep
                } else {
                    Point::Trial
                };
                let linearized = point == Point::FullStep && !full_step_rejected;
                let at_trial = if linearized {
                    self.linearize(target, false, point)
                } else {
                    self.trial_defects()
                };
                let trial = self.cost(&self.x_try, &self.u_try, target)
                    + rho * (at_trial.staged + self.bound_violation(&self.x_try, target));
                // Near the solution the decrease is below the rounding of `φ` itself
                // (`J` is about 1e3 on the ball and beam); allow that rounding.
                let rounding = 16.0 * f64::EPSILON * merit.abs();
                if trial.is_finite()
                    && trial <= merit + ARMIJO * alpha * derivative.min(0.0) + rounding
                {
                    pending = Some(if linearized {
                        at_trial
                    } else {
                        self.linearize(target, false, point)
                    });
                    break;
                }
                full_step_rejected |= point == Point::FullStep;
                alpha *= 0.5;
                if alpha < MIN_STEP {
                    warm.clear();
                    return fail(
                        qp_iterations,
                        format!(
                            "SQP iteration {sqp} found no step that decreases the merit \
                             function ({qp_iterations} QP iterations)"
                        ),
                    );
                }
            }
            std::mem::swap(&mut self.x, &mut self.x_try);
            std::mem::swap(&mut self.u, &mut self.u_try);
            // At the QP's solution (the full step): converged when the KKT conditions
            // hold there with the QP's multipliers, without another QP.
            if let Some(Defects {
                stationarity: Some(stationarity),
                max,
                ..
            }) = pending
            {
                let scale = 1.0 + self.nu.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                if stationarity <= settings.tol_stationarity * scale && max <= settings.tol_defect {
                    warm.set_costates(&self.nu);
                    self.store(warm.linearized_mut());
                    let inputs = Rows::from_row_major(self.u.clone(), self.m);
                    return self.finish(x0, target, inputs, sqp, qp_iterations);
                }
            }
        }
        warm.clear();
        fail(
            qp_iterations,
            format!(
                "not converged in {} SQP iterations ({qp_iterations} QP iterations)",
                settings.max_iter
            ),
        )
    }

    /// The warm start's iterate and linearization when they were made for at least this
    /// horizon (a longer horizon's final iterate, from the same `x0`): [`Self::adopt`].
    fn reuse(&mut self, x0: &[f64], warm: &WarmStart) -> Option<Defects> {
        self.adopt(x0, warm.linearized(self.horizon)?)
    }

    /// An iterate and its linearization made for at least this horizon from `x0`
    /// (another horizon's, [`Self::store`]): its first `N` stages as this solve's
    /// iterate and first QP, and their defects. `None` otherwise (the iterate unchanged;
    /// the first iteration linearizes).
    fn adopt(&mut self, x0: &[f64], kept: &Linearized) -> Option<Defects> {
        let (n, m, horizon) = (self.n, self.m, self.horizon);
        if kept.horizon < horizon || kept.x.get(..n) != Some(x0) {
            return None;
        }
        self.linearized_here = false;
        let (stages, _, _) = self.shape.stages_mut_with_costs();
        let mut numbers = &kept.stages[..];
        for stage in stages.iter_mut() {
            numbers = stage.set_numbers(numbers)?;
        }
        self.x.copy_from_slice(&kept.x[..(horizon + 1) * n]);
        self.u.copy_from_slice(&kept.u[..horizon * m]);
        self.stage_defects
            .copy_from_slice(&kept.defects[..horizon * n]);
        Some(Defects::of(&self.stage_defects, n))
    }

    /// Leaves the iterate and its linearization (the stages of the QP about to be solved
    /// or just solved) in `kept`, for a shorter horizon ([`Self::adopt`]).
    fn store(&self, kept: &mut Linearized) {
        kept.x.clone_from(&self.x);
        kept.u.clone_from(&self.u);
        kept.stages.clear();
        for k in 0..self.horizon {
            self.shape.stages.at(k).extend_numbers(&mut kept.stages);
        }
        kept.defects.clone_from(&self.stage_defects);
        kept.horizon = self.horizon;
    }

    /// The cold start without a linear plan: the LQR policy's rollout from `x0`
    /// ([`Self::start`]) linearized with zero multipliers (`ν` is zero before the first
    /// QP). Both depend on the stage, not on the horizon, so a longer horizon's, kept in
    /// `cold`, is taken as it is; else this one is made and kept there.
    fn lqr_start(&mut self, x0: &[f64], target: &Target, cold: &mut ColdStart) -> Defects {
        if let Some(defects) = self.adopt(x0, &cold.lqr) {
            return defects;
        }
        let finite = self.start(x0, target, &[]);
        let defects = self.linearize(target, false, Point::Iterate);
        // A rollout that was not finite was replaced by one that depends on the horizon.
        if finite && cold.lqr.horizon < self.horizon {
            self.store(&mut cold.lqr);
        }
        defects
    }

    /// The start: `inputs` (absolute, another horizon's) for the stages they cover, then
    /// the LQR policy clamped to the input bounds, rolled out on `F` from `x0`. A rollout
    /// that is not finite is replaced by `x_k = x0` (the QP needs finite stages only);
    /// returns whether the rollout was finite.
    fn start(&mut self, x0: &[f64], target: &Target, inputs: &[f64]) -> bool {
        let (n, m) = (self.n, self.m);
        self.x[..n].copy_from_slice(x0);
        let shape = &self.shape;
        for k in 0..self.horizon {
            let (past, next) = self.x.split_at_mut((k + 1) * n);
            let xk = &past[k * n..];
            let uk = &mut self.u[k * m..(k + 1) * m];
            for j in 0..m {
                let mut v = target.u_r[j];
                for i in 0..n {
                    v -= shape.k[j * n + i] * (xk[i] - target.x_r[i]);
                }
                if let Some(&w) = inputs.get(k * m + j) {
                    v = w;
                }
                uk[j] = v.clamp(shape.u_min[j], shape.u_max[j]);
            }
            next[..n].copy_from_slice(self.dynamics.step_in(&mut self.ws, xk, uk));
        }
        let finite = self.x.iter().all(|v| v.is_finite());
        if !finite {
            for k in 1..=self.horizon {
                self.x.copy_within(..n, k * n);
            }
        }
        finite
    }

    /// Linearizes every stage at `point` (the iterate, or the line search's trial point)
    /// into the QP's stages (with the exact Hessian, also each stage's cost: module docs,
    /// "The Hessian"), and returns the defects `F(x̄_k, ū_k) - x̄_{k+1}`; at the full step,
    /// also the stationarity of the KKT test there (module docs, "Statuses").
    fn linearize(&mut self, target: &Target, convexify: bool, point: Point) -> Defects {
        let (n, m) = (self.n, self.m);
        let p = n + m;
        let exact = self.exact_hessian;
        let (x, u) = if point == Point::Iterate {
            (&self.x, &self.u)
        } else {
            (&self.x_try, &self.u_try)
        };
        let mut stationarity = 0.0f64;
        let (stages, q, r) = self.shape.stages_mut_with_costs();
        for (k, stage) in stages.iter_mut().enumerate() {
            let xk = &x[k * n..(k + 1) * n];
            let uk = &u[k * m..(k + 1) * m];
            let nu = exact.then(|| &self.nu[k * n..(k + 1) * n]);
            let lin = self.dynamics.linearize_in(&mut self.ws, xk, uk, nu);
            if point == Point::FullStep {
                let dz = (&self.dx[k * n..(k + 1) * n], &self.du[k * m..(k + 1) * m]);
                let residual = &mut self.residual;
                stage_stationarity(stage, (q, r), lin.ab, &self.nu[k * n..], dz, residual);
                // x_0 is given: its rows are not conditions.
                let from = if k == 0 { n } else { 0 };
                for &v in &residual[from..] {
                    stationarity = stationarity.max(v.abs());
                }
            }
            for i in 0..n {
                stage.a[i * n..(i + 1) * n].copy_from_slice(&lin.ab[i * p..i * p + n]);
                stage.b[i * m..(i + 1) * m].copy_from_slice(&lin.ab[i * p + n..(i + 1) * p]);
            }
            // c_k = F_k - x_r - A_k ē_k - B_k v̄_k
            for i in 0..n {
                let mut c = lin.f[i] - target.x_r[i];
                for j in 0..n {
                    c -= stage.a[i * n + j] * (xk[j] - target.x_r[j]);
                }
                for j in 0..m {
                    c -= stage.b[i * m + j] * (uk[j] - target.u_r[j]);
                }
                stage.c[i] = c;
                self.stage_defects[k * n + i] = (lin.f[i] - x[(k + 1) * n + i]).abs();
            }
            if let (Some(cost), Some(curvature)) = (stage.cost.as_mut(), lin.weighted_hessian) {
                self.hessian.copy_from_slice(curvature);
                stage_cost(cost, (q, r), &mut self.hessian, (xk, uk, target), convexify);
            }
        }
        self.linearized_here = true;
        let mut defects = Defects::of(&self.stage_defects, n);
        if point == Point::FullStep {
            defects.stationarity = Some(stationarity);
        }
        defects
    }

    /// The stage costs of the iterate's QP with each stage block's eigenvalues raised
    /// to the floor of [`stage_cost`], from the blocks `H_k` its linearization left in
    /// them (the same bits as linearizing it again with `convexify`); after an adopted
    /// linearization, by linearizing it again. The stages' dynamics stay the iterate's.
    fn convexify(&mut self, target: &Target) {
        if !self.linearized_here {
            self.linearize(target, true, Point::Iterate);
            return;
        }
        let (n, m) = (self.n, self.m);
        let p = n + m;
        let (stages, q, r) = self.shape.stages_mut_with_costs();
        for (k, stage) in stages.iter_mut().enumerate() {
            if let Some(cost) = stage.cost.as_mut() {
                let h = &mut self.hessian;
                for i in 0..n {
                    h[i * p..i * p + n].copy_from_slice(&cost.q[i * n..(i + 1) * n]);
                }
                for i in 0..m {
                    let row = (n + i) * p;
                    h[row..row + n].copy_from_slice(&cost.s[i * n..(i + 1) * n]);
                    h[row + n..row + p].copy_from_slice(&cost.r[i * m..(i + 1) * m]);
                    for j in 0..n {
                        h[j * p + n + i] = cost.s[i * n + j];
                    }
                }
                floor_eigenvalues(h, p);
                let xk = &self.x[k * n..(k + 1) * n];
                let uk = &self.u[k * m..(k + 1) * m];
                set_stage_cost(cost, (q, r), h, (xk, uk, target));
            }
        }
    }

    /// The defects of the trial point alone, from one sample of each stage
    /// ([`Dynamics::step_in`]: the bits of [`Self::linearize`]'s), without its
    /// derivatives.
    fn trial_defects(&mut self) -> Defects {
        let (n, m) = (self.n, self.m);
        for k in 0..self.horizon {
            let xk = &self.x_try[k * n..(k + 1) * n];
            let uk = &self.u_try[k * m..(k + 1) * m];
            let f = self.dynamics.step_in(&mut self.ws, xk, uk);
            for i in 0..n {
                self.stage_defects[k * n + i] = (f[i] - self.x_try[(k + 1) * n + i]).abs();
            }
        }
        Defects::of(&self.stage_defects, n)
    }

    /// The ℓ1 violation of the state bounds (k = 1..N-1) and terminal rows of a point's
    /// states (the inputs stay in their box: the start clamps them and every QP keeps
    /// them).
    fn bound_violation(&self, x: &[f64], target: &Target) -> f64 {
        let (n, shape) = (self.n, &self.shape);
        let mut sum = 0.0;
        for k in 1..self.horizon {
            for i in 0..n {
                let v = x[k * n + i];
                sum += (v - shape.x_max[i]).max(0.0) + (shape.x_min[i] - v).max(0.0);
            }
        }
        let x_n = &x[self.horizon * n..];
        for (h, &rhs) in shape.terminal_h_e.chunks_exact(n).zip(&target.terminal_rhs) {
            let he: f64 = (0..n).map(|i| h[i] * (x_n[i] - target.x_r[i])).sum();
            sum += (he - rhs).max(0.0);
        }
        sum
    }

    /// `J(x, u)` of a point.
    fn cost(&self, x: &[f64], u: &[f64], target: &Target) -> f64 {
        let (n, m, shape) = (self.n, self.m, &self.shape);
        let mut e = vec![0.0; n];
        let mut v = vec![0.0; m];
        let mut cost = 0.0;
        for k in 0..=self.horizon {
            for i in 0..n {
                e[i] = x[k * n + i] - target.x_r[i];
            }
            if k == self.horizon {
                cost += quad_form(&shape.p, &e);
            } else {
                cost += quad_form(&shape.q, &e);
                for j in 0..m {
                    v[j] = u[k * m + j] - target.u_r[j];
                }
                cost += quad_form(&shape.r, &v);
            }
        }
        cost
    }

    /// `∇J(z̄)'Δ = 2 Σ ē_k'Q Δx_k + v̄_k'R Δu_k + 2 ē_N'P Δx_N`.
    fn cost_slope(&self, target: &Target) -> f64 {
        let (n, m, shape) = (self.n, self.m, &self.shape);
        let mut slope = 0.0;
        for k in 0..=self.horizon {
            let weight = if k == self.horizon {
                &shape.p
            } else {
                &shape.q
            };
            for i in 0..n {
                let e = self.x[k * n + i] - target.x_r[i];
                for j in 0..n {
                    slope += 2.0 * e * weight[i * n + j] * self.dx[k * n + j];
                }
            }
            if k < self.horizon {
                for i in 0..m {
                    let v = self.u[k * m + i] - target.u_r[i];
                    for j in 0..m {
                        slope += 2.0 * v * shape.r[i * m + j] * self.du[k * m + j];
                    }
                }
            }
        }
        slope
    }

    /// `½ Δ'∇²J Δ = Σ Δx_k'Q Δx_k + Δu_k'R Δu_k + Δx_N'P Δx_N`.
    fn step_curvature(&self) -> f64 {
        let (n, m, shape) = (self.n, self.m, &self.shape);
        let mut sum = quad_form(&shape.p, &self.dx[self.horizon * n..]);
        for k in 0..self.horizon {
            sum += quad_form(&shape.q, &self.dx[k * n..(k + 1) * n]);
            sum += quad_form(&shape.r, &self.du[k * m..(k + 1) * m]);
        }
        sum
    }

    /// The converged solve's outcome: `inputs` rolled out on `F` from `x0` (by the tape of
    /// `f`, the same values as [`Dynamics::step`], which the controller rolls out with),
    /// its cost, and `optimal` only if that plan passes the plan check.
    fn finish(
        &mut self,
        x0: &[f64],
        target: &Target,
        inputs: Rows,
        sqp: u32,
        qp_iterations: u32,
    ) -> Outcome {
        let n = self.n;
        let mut states = Vec::with_capacity((self.horizon + 1) * n);
        states.extend_from_slice(x0);
        for (k, u) in inputs.iter().enumerate() {
            let next = self
                .dynamics
                .step_in(&mut self.ws, &states[k * n..(k + 1) * n], u);
            states.extend_from_slice(next);
        }
        let cost = self.cost(&states, inputs.row_major(), target);
        if !cost.is_finite() || states.iter().any(|v| !v.is_finite()) {
            return Outcome::without_plan(
                Status::Failed,
                qp_iterations,
                Some("the rolled-out plan is not finite".to_owned()),
            );
        }
        let states = Rows::from_row_major(states, n);
        if let Some(violation) = plan_violation(&self.shape, target, &states) {
            return Outcome::without_plan(
                Status::Failed,
                qp_iterations,
                Some(format!(
                    "the converged plan, rolled out on the model, violates {violation}; not \
                     reported as optimal"
                )),
            );
        }
        Outcome {
            status: Status::Optimal,
            cost: Some(cost),
            inputs: Some(inputs),
            states: Some(states),
            iterations: qp_iterations,
            message: Some(format!(
                "SQP: {sqp} iteration{}, {qp_iterations} QP iterations",
                if sqp == 1 { "" } else { "s" }
            )),
            terminal_inactive: false,
        }
    }
}

/// Where [`SqpSolver::linearize`] linearizes: the iterate, or the line search's trial
/// point, which for the full step is the QP's solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Point {
    Iterate,
    Trial,
    FullStep,
}

/// The defects of an iterate.
#[derive(Debug, Clone, Copy)]
struct Defects {
    max: f64,
    sum: f64,
    /// The same ℓ1 sum, stage by stage (the merit function's rounding).
    staged: f64,
    /// At the QP's solution ([`Point::FullStep`]): the largest entry of the gradient of
    /// the Lagrangian there with the QP's multipliers, less the QP's own dual residual
    /// ([`stage_stationarity`]).
    stationarity: Option<f64>,
}

impl Defects {
    /// The sums of `|F(x_k, u_k) - x_{k+1}|`, `n` per stage.
    fn of(stage_defects: &[f64], n: usize) -> Self {
        let mut defects = Defects {
            max: 0.0,
            sum: 0.0,
            staged: 0.0,
            stationarity: None,
        };
        for stage in stage_defects.chunks_exact(n) {
            let mut stage_sum = 0.0;
            for &d in stage {
                defects.max = defects.max.max(d);
                defects.sum += d;
                stage_sum += d;
            }
            defects.staged += stage_sum;
        }
        defects
    }
}

/// A stage's cost of the exact-Hessian QP: `H̃ = blkdiag(Q, R) + Σ_i ν_i ∇²F_i` (the
/// Lagrangian's Hessian in `(e_k, v_k)` for the halved objective; with `convexify`, its
/// eigenvalues raised to at least `δ = 1e-8 max(1, |λ|max)`), and the linear terms that
/// make the QP's gradient at the iterate `(ē, v̄)` the objective's:
/// `[q_k; r_k] = [Q ē; R v̄] - H̃ [ē; v̄]`.
fn stage_cost(
    cost: &mut StageCost,
    (q, r): (&[f64], &[f64]),
    h: &mut [f64],
    (x, u, target): (&[f64], &[f64], &Target),
    convexify: bool,
) {
    let (n, m) = (x.len(), u.len());
    let p = n + m;
    for i in 0..n {
        for j in 0..n {
            h[i * p + j] += q[i * n + j];
        }
    }
    for i in 0..m {
        for j in 0..m {
            h[(n + i) * p + n + j] += r[i * m + j];
        }
    }
    for i in 0..p {
        for j in 0..i {
            let mean = 0.5 * (h[i * p + j] + h[j * p + i]);
            h[i * p + j] = mean;
            h[j * p + i] = mean;
        }
    }
    if convexify {
        floor_eigenvalues(h, p);
    }
    set_stage_cost(cost, (q, r), h, (x, u, target));
}

/// `h` (p x p, symmetric) with its eigenvalues raised to at least
/// `δ = 1e-8 max(1, |λ|max)`.
fn floor_eigenvalues(h: &mut [f64], p: usize) {
    let eigen = nalgebra::SymmetricEigen::new(nalgebra::DMatrix::from_row_slice(p, p, h));
    let floor = 1e-8 * eigen.eigenvalues.amax().max(1.0);
    let clipped = eigen.eigenvalues.map(|l| l.max(floor));
    let floored = &eigen.eigenvectors
        * nalgebra::DMatrix::from_diagonal(&clipped)
        * eigen.eigenvectors.transpose();
    for i in 0..p {
        for j in 0..p {
            h[i * p + j] = floored[(i, j)];
        }
    }
}

/// The stage cost of the QP Hessian block `h` (`H̃` of [`stage_cost`]) at `(x, u)`: its
/// blocks, and the linear terms that make the QP's gradient there the objective's.
fn set_stage_cost(
    cost: &mut StageCost,
    (q, r): (&[f64], &[f64]),
    h: &[f64],
    (x, u, target): (&[f64], &[f64], &Target),
) {
    let (n, m) = (x.len(), u.len());
    let p = n + m;
    // z = [ē; v̄]
    let z = |j: usize| {
        if j < n {
            x[j] - target.x_r[j]
        } else {
            u[j - n] - target.u_r[j - n]
        }
    };
    for i in 0..n {
        cost.q[i * n..(i + 1) * n].copy_from_slice(&h[i * p..i * p + n]);
        let grad: f64 = (0..n).map(|j| q[i * n + j] * z(j)).sum();
        let hz: f64 = (0..p).map(|j| h[i * p + j] * z(j)).sum();
        cost.ql[i] = grad - hz;
    }
    for i in 0..m {
        let row = (n + i) * p;
        cost.s[i * n..(i + 1) * n].copy_from_slice(&h[row..row + n]);
        cost.r[i * m..(i + 1) * m].copy_from_slice(&h[row + n..row + p]);
        let grad: f64 = (0..m).map(|j| r[i * m + j] * z(n + j)).sum();
        let hz: f64 = (0..p).map(|j| h[row + j] * z(j)).sum();
        cost.rl[i] = grad - hz;
    }
}

/// Stage k's part of the gradient of the nonlinear program's Lagrangian at the QP's
/// solution `z̃ = z̄ + Δ`, with the QP's multipliers, less the QP's own gradient of its
/// Lagrangian there (zero in `e_k`, the dual residual in `v_k`): in `(e_k, v_k)`,
/// `([Â_k B̂_k] - [A_k B_k])'ν_k - W_k Δ_k`, where `[Â_k B̂_k]` are the Jacobians at `z̃`
/// (`ab`), `[A_k B_k]` and `H_k = blkdiag(Q, R) + W_k` the QP's stage (the Jacobians and
/// Hessian at `z̄`), and `ν_k` the QP's costates. The objective is quadratic and the
/// bounds linear, so the rest of the two gradients is the same.
fn stage_stationarity(
    stage: &Stage,
    (q, r): (&[f64], &[f64]),
    ab: &[f64],
    nu: &[f64],
    (dx, du): (&[f64], &[f64]),
    out: &mut [f64],
) {
    let (n, m) = (dx.len(), du.len());
    let p = n + m;
    out.fill(0.0);
    for i in 0..n {
        for j in 0..n {
            out[j] += (ab[i * p + j] - stage.a[i * n + j]) * nu[i];
        }
        for j in 0..m {
            out[n + j] += (ab[i * p + n + j] - stage.b[i * m + j]) * nu[i];
        }
    }
    if let Some(cost) = &stage.cost {
        // W Δ = H Δ - blkdiag(Q, R) Δ, H = [Q_k S_k'; S_k R_k]
        for i in 0..n {
            let mut w = 0.0;
            for j in 0..n {
                w += (cost.q[i * n + j] - q[i * n + j]) * dx[j];
            }
            for j in 0..m {
                w += cost.s[j * n + i] * du[j];
            }
            out[i] -= w;
        }
        for i in 0..m {
            let mut w = 0.0;
            for j in 0..n {
                w += cost.s[i * n + j] * dx[j];
            }
            for j in 0..m {
                w += (cost.r[i * m + j] - r[i * m + j]) * du[j];
            }
            out[n + i] -= w;
        }
    }
}

#[cfg(test)]
mod tests {
    use plant_model::{Design, catalog};

    use super::*;

    /// The ball and beam's SQP at N = 12, its iterate the LQR rollout from the ball at
    /// -0.45 m towards +0.4 m, with multipliers that make the exact Hessian indefinite.
    fn at_an_iterate() -> (SqpSolver, Target) {
        let d = Design::new(catalog::get("ball-and-beam-nonlinear").unwrap()).unwrap();
        let shape = QpShape::new(&d);
        let target = shape.target(&d.equilibrium_for_first_state(0.4).unwrap());
        let dynamics = Arc::clone(d.spec.dynamics.as_ref().unwrap());
        let mut sqp = SqpSolver::new(&shape, dynamics, 12, &RiccatiSettings::default()).unwrap();
        assert!(sqp.start(&[-0.45, 0.0, 0.0], &target, &[]));
        for (i, nu) in sqp.nu.iter_mut().enumerate() {
            *nu = 40.0 * ((i as f64) * 0.7).sin();
        }
        (sqp, target)
    }

    fn costs(sqp: &SqpSolver) -> Vec<u64> {
        (0..sqp.horizon)
            .filter_map(|k| sqp.shape.stages.at(k).cost.as_ref())
            .flat_map(|c| [&c.q, &c.s, &c.r, &c.ql, &c.rl])
            .flatten()
            .map(|v| v.to_bits())
            .collect()
    }

    #[test]
    fn convexifying_the_blocks_made_is_linearizing_again_convexified() {
        let (mut sqp, target) = at_an_iterate();
        sqp.linearize(&target, false, Point::Iterate);
        let exact = costs(&sqp);
        sqp.convexify(&target);
        let floored = costs(&sqp);
        assert_ne!(
            floored, exact,
            "the multipliers make some stage block indefinite"
        );
        sqp.linearize(&target, true, Point::Iterate);
        assert_eq!(costs(&sqp), floored);
    }

    #[test]
    fn a_trials_defects_alone_are_its_linearizations() {
        let (mut sqp, target) = at_an_iterate();
        sqp.x_try.clone_from(&sqp.x);
        sqp.u_try.clone_from(&sqp.u);
        for (i, x) in sqp.x_try.iter_mut().enumerate().skip(3) {
            *x += 1e-3 * (i as f64).cos();
        }
        let alone = sqp.trial_defects();
        let linearized = sqp.linearize(&target, false, Point::Trial);
        assert!(alone.sum > 0.0);
        assert_eq!(
            (
                alone.max.to_bits(),
                alone.sum.to_bits(),
                alone.staged.to_bits()
            ),
            (
                linearized.max.to_bits(),
                linearized.sum.to_bits(),
                linearized.staged.to_bits()
            )
        );
    }
}
