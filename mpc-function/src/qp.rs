//! The MPC QP of one horizon, stated once, and what every solver of it shares: the data
//! of a design ([`QpShape`]), of a reference ([`Target`]), the answer ([`Outcome`]), the
//! checks before a solve ([`precheck`]) and after it ([`plan_outcome`]), and the LQR
//! continuation of a plan ([`extend_with_lqr`]). The solvers are [`crate::riccati`] (the
//! default) and [`crate::clarabel`] (the reference); [`crate::solvers`] chooses.
//!
//! # The QP
//!
//! For a design with `n` states, `m` inputs, a reference `r` and its equilibrium
//! `(x_r, u_r)` ([`plant_model::Design::equilibrium_for_state`], `x_r = r`), the
//! variables are the deviations `v_k = u_k - u_r` (k = 0..N-1) and `e_k = x_k - x_r`
//! (k = 1..N); `e_0 = x_0 - x_r`, from the request state, is data, not a variable:
//!
//! ```text
//! minimize    Σ_{k<N} e_k'Q e_k + v_k'R v_k + e_N'P e_N         (paper eq. 1, no factor 1/2)
//! subject to  e_{k+1} = A e_k + B v_k                           k = 0..N-1
//!             x_min - x_r <= e_k <= x_max - x_r                 k = 1..N-1
//!             u_min - u_r <= v_k <= u_max - u_r                 k = 0..N-1
//!             H e_N <= h - G θ                                  (unless `terminal: none`)
//! ```
//!
//! `P` is the DARE solution, `{e : H e <= h - G θ}` the terminal set of
//! [`plant_model::TerminalSet`] and `θ` the equilibrium's parameter. Rows of infinite
//! bounds are left out, and so are the rows of the terminal set that do not involve `e`
//! ([`ZERO_ROW`]): with the bound on `x_0` (k = 0, which the QP does not carry because
//! `e_0` is data) they are checked per request before any solve ([`precheck`]): a
//! violated one is `infeasible`. Only the right-hand sides depend on the state and the
//! reference, so one solver per (problem, N) serves every reference at the same cost.
//!
//! # Stage-varying dynamics
//!
//! The dynamics are held per stage ([`Stages`]): `e_{k+1} = A_k e_k + B_k v_k + c_k`. A
//! design's QP stores one stage (`A`, `B`, `c = 0`), which every `k` reads; a QP with `N`
//! stages of its own ([`QpShape::with_stages`], e.g. the linearizations of a sequential QP
//! about a trajectory) is solved by the same solvers, which read stage `k`'s matrices at
//! stage `k` and never copy them. The costs, bounds and terminal set stay those of the
//! design.
//!
//! # What a result means
//!
//! The plan returned is absolute: inputs `u_k = u_r + v_k` clamped to the input bounds
//! (a solver may overshoot them by its tolerance), states predicted by the model
//! `x_{k+1} - x_r = A_k (x_k - x_r) + B_k (u_k - u_r) + c_k` from the request state under
//! those inputs (`x_{k+1} = A x_k + B u_k` for a design's QP), so the
//! plan is exactly consistent with the model; its `cost` is the objective above on that
//! plan. Whichever solver produced it, and after a hand-over from one solver to the other,
//! it is `optimal` only if it meets every state bound (k = 1..N-1) and terminal row within
//! [`allowance`]`(`[`PLAN_TOL`]`, rhs)` ([`plant_model::tolerance`]); a converged solve
//! whose plan fails that check is `failed`, with a message naming the violated bound
//! ([`plan_outcome`]); the LQR continuation of a checked plan meets it by construction
//! ([`extend_with_lqr`]). `infeasible` is a solver's proof (the Riccati solver's
//! certificate, Clarabel's `PrimalInfeasible` or `AlmostPrimalInfeasible`) or a check
//! before the solve ([`precheck`]); anything else is `failed` with a `message`.

use mpc_protocol::{Rows, Status};
use plant_model::tolerance::{BOUND_TOL, PLAN_TOL, SET_TOL, ZERO_ROW, allowance, within};
use plant_model::{Design, Equilibrium};

/// Slack (distance, the rows having unit norm) by which every terminal row must hold at
/// the optimum for the terminal constraint to count as inactive. Far above the solvers'
/// accuracy (inputs and states within about 1e-5), so an inactive verdict is never an
/// artefact of tolerance.
pub const INACTIVE_SLACK: f64 = 1e-4;

/// The dynamics of one stage, `e_{k+1} = A_k e_k + B_k v_k + c_k`, and optionally a
/// cost of its own ([`StageCost`]) instead of the design's `Q`, `R`.
#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    /// Row-major `A_k` (n x n).
    pub(crate) a: Vec<f64>,
    /// Row-major `B_k` (n x m).
    pub(crate) b: Vec<f64>,
    /// `c_k` (n), or empty for `c_k = 0`.
    pub(crate) c: Vec<f64>,
    /// The stage's own cost, or `None` for the design's.
    pub(crate) cost: Option<StageCost>,
}

/// A sequential QP's last iterate and its linearization (the stages of its last QP and
/// the defects `|F(x_k, u_k) - x_{k+1}|`), kept with a warm start
/// ([`crate::riccati::WarmStart`]) so that a shorter horizon of the same request starts
/// from that iterate without linearizing it again ([`crate::sqp`], "Start").
#[derive(Debug, Clone, Default)]
pub(crate) struct Linearized {
    /// The horizon it was made for; 0 when empty.
    pub(crate) horizon: usize,
    /// Absolute states (`(N + 1) n`, `x_0` first) and inputs (`N m`).
    pub(crate) x: Vec<f64>,
    pub(crate) u: Vec<f64>,
    /// The stages' numbers, one stage after another ([`Stage::extend_numbers`]): a few
    /// buffers per warm start, however long the horizon, so that a request allocates
    /// little.
    pub(crate) stages: Vec<f64>,
    /// `|F(x_k, u_k) - x_{k+1}|`, `N n`.
    pub(crate) defects: Vec<f64>,
}

/// What the cold starts of a sequential QP learned from one `x0` towards one target,
/// kept with a warm start ([`crate::riccati::WarmStart`]) through the solves that fail
/// (forgetting the solution leaves it), for the shorter horizons of the same chain
/// ([`crate::sqp`], "Start").
#[derive(Debug, Clone, Default)]
pub(crate) struct ColdStart {
    /// The state and target it was learned for (`None` before any).
    x0: Vec<f64>,
    target: Option<Target>,
    /// The longest horizon whose linear MPC was proven infeasible; 0 for none.
    pub(crate) linear_infeasible: usize,
    /// The LQR policy's rollout and its linearization with zero multipliers (horizon 0
    /// for none).
    pub(crate) lqr: Linearized,
}

impl ColdStart {
    /// Itself if it was learned from `x0` towards `target`; else emptied and theirs.
    pub(crate) fn of(&mut self, x0: &[f64], target: &Target) -> &mut Self {
        if self.x0 != x0 || self.target.as_ref() != Some(target) {
            self.x0.clear();
            self.x0.extend_from_slice(x0);
            match &mut self.target {
                Some(kept) => kept.clone_from(target),
                None => self.target = Some(target.clone()),
            }
            self.linear_infeasible = 0;
            self.lqr.horizon = 0;
        }
        self
    }
}

impl Stage {
    /// Appends the stage's numbers to `out`: `A_k`, `B_k`, `c_k`, then its cost's
    /// `Q_k`, `S_k`, `R_k`, `q_k`, `r_k` if it has one of its own.
    pub(crate) fn extend_numbers(&self, out: &mut Vec<f64>) {
        for part in self.parts() {
            out.extend_from_slice(part);
        }
    }

    /// Overwrites the stage's numbers from the front of `from` (as
    /// [`Self::extend_numbers`] wrote them for a stage of the same sizes) and returns the
    /// rest; `None` (and the stage unchanged) if `from` is too short.
    pub(crate) fn set_numbers<'a>(&mut self, from: &'a [f64]) -> Option<&'a [f64]> {
        let total: usize = self.parts().map(<[f64]>::len).sum();
        if from.len() < total {
            return None;
        }
        let mut rest = from;
        let cost = self.cost.as_mut().map(|c| {
            [
                &mut c.q[..],
                &mut c.s[..],
                &mut c.r[..],
                &mut c.ql[..],
                &mut c.rl[..],
            ]
        });
        let own = [&mut self.a[..], &mut self.b[..], &mut self.c[..]];
        for part in own.into_iter().chain(cost.into_iter().flatten()) {
            let (head, tail) = rest.split_at(part.len());
            part.copy_from_slice(head);
            rest = tail;
        }
        Some(rest)
    }

    /// The stage's numbers in the order of [`Self::extend_numbers`].
    fn parts(&self) -> impl Iterator<Item = &[f64]> {
        let cost = self
            .cost
            .iter()
            .flat_map(|c| [&c.q[..], &c.s[..], &c.r[..], &c.ql[..], &c.rl[..]]);
        [&self.a[..], &self.b[..], &self.c[..]]
            .into_iter()
            .chain(cost)
    }
}

/// A stage cost of its own: `[e; v]'[Q_k S_k'; S_k R_k][e; v] + 2 q_k'e + 2 r_k'v` in
/// place of `e'Q e + v'R v` (e.g. a sequential QP's Hessian of the Lagrangian and its
/// linear terms). Read by the Riccati solver; Clarabel's [`crate::clarabel::HorizonSolver`]
/// rejects a QP with stage costs. The terminal cost stays `e_N'P e_N`. The block matrix
/// must be positive semidefinite with `R_k` positive definite (the Riccati
/// factorization's pivots), which the caller ensures.
#[derive(Debug, Clone, PartialEq)]
pub struct StageCost {
    /// Row-major `Q_k` (n x n), `S_k` (m x n), `R_k` (m x m).
    pub(crate) q: Vec<f64>,
    pub(crate) s: Vec<f64>,
    pub(crate) r: Vec<f64>,
    /// `q_k` (n), `r_k` (m).
    pub(crate) ql: Vec<f64>,
    pub(crate) rl: Vec<f64>,
}

impl StageCost {
    /// A zero cost of `n` states and `m` inputs (to be filled in place).
    pub(crate) fn zeros(n: usize, m: usize) -> Self {
        Self {
            q: vec![0.0; n * n],
            s: vec![0.0; m * n],
            r: vec![0.0; m * m],
            ql: vec![0.0; n],
            rl: vec![0.0; m],
        }
    }
}

impl Stage {
    /// A stage of `n` states and `m` inputs from row-major `A` (n x n), `B` (n x m) and
    /// `c` (n, or empty for 0).
    ///
    /// # Errors
    ///
    /// A message when a length does not fit `n` and `m` or an entry is not finite.
    pub fn new(n: usize, m: usize, a: Vec<f64>, b: Vec<f64>, c: Vec<f64>) -> Result<Self, String> {
        if a.len() != n * n || b.len() != n * m || !(c.is_empty() || c.len() == n) {
            return Err(format!(
                "a stage of {n} states and {m} inputs needs A of {}, B of {} and c of {n} or 0 entries, not {}, {} and {}",
                n * n,
                n * m,
                a.len(),
                b.len(),
                c.len()
            ));
        }
        if a.iter().chain(&b).chain(&c).any(|v| !v.is_finite()) {
            return Err("a stage's dynamics have a non-finite entry".to_owned());
        }
        Ok(Self {
            a,
            b,
            c,
            cost: None,
        })
    }

    /// `out = A_k x + B_k u` (row-major, `x` of n, `u` of m), the absolute form of a
    /// stage without `c_k` (a design's, whose `(x_r, u_r)` is an equilibrium of `A`, `B`).
    pub(crate) fn step(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        let (n, m) = (x.len(), u.len());
        for (i, o) in out.iter_mut().enumerate() {
            let ax: f64 = self.a[i * n..(i + 1) * n]
                .iter()
                .zip(x)
                .map(|(a, x)| a * x)
                .sum();
            let bu: f64 = self.b[i * m..(i + 1) * m]
                .iter()
                .zip(u)
                .map(|(b, u)| b * u)
                .sum();
            *o = ax + bu;
        }
    }

    /// The next absolute state: `x_{k+1} = x_r + A_k (x - x_r) + B_k (u - u_r) + c_k`,
    /// the stage's dynamics in the QP's deviations. Without `c_k` this is
    /// [`Self::step`]'s `A x + B u` (the same when `(x_r, u_r)` is an equilibrium of the
    /// stage, which a design's is), computed so, bit for bit as before stages had `c_k`.
    pub(crate) fn advance(&self, x: &[f64], u: &[f64], target: &Target, out: &mut [f64]) {
        if self.c.is_empty() {
            return self.step(x, u, out);
        }
        let (n, m) = (x.len(), u.len());
        for (i, o) in out.iter_mut().enumerate() {
            let ax: f64 = (0..n)
                .map(|j| self.a[i * n + j] * (x[j] - target.x_r[j]))
                .sum();
            let bu: f64 = (0..m)
                .map(|j| self.b[i * m + j] * (u[j] - target.u_r[j]))
                .sum();
            *o = target.x_r[i] + ax + bu + self.c[i];
        }
    }
}

/// The dynamics of every stage: one [`Stage`] that every `k` reads (a time-invariant
/// model), or one per stage.
#[derive(Debug, Clone, PartialEq)]
pub struct Stages(Vec<Stage>);

impl Stages {
    /// The dynamics of stage `k`.
    #[inline]
    #[must_use]
    pub fn at(&self, k: usize) -> &Stage {
        if self.0.len() == 1 {
            &self.0[0]
        } else {
            &self.0[k]
        }
    }

    /// Whether they give the dynamics of every stage of `horizon` (one stage for all, or
    /// at least `horizon` of them).
    #[must_use]
    pub fn covers(&self, horizon: usize) -> bool {
        self.0.len() == 1 || self.0.len() >= horizon
    }

    /// Whether any stage has a cost of its own ([`StageCost`]).
    #[must_use]
    pub fn has_costs(&self) -> bool {
        self.0.iter().any(|s| s.cost.is_some())
    }

    /// Whether one stage serves every `k`.
    #[must_use]
    pub fn is_time_invariant(&self) -> bool {
        self.0.len() == 1
    }
}

/// One finite box bound on a state or input entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BoundRow {
    /// Entry of the state or input vector.
    pub(crate) index: usize,
    /// `true` for `<= max`, `false` for `>= min`.
    pub(crate) upper: bool,
}

/// The horizon-independent data of a design's MPC: model, costs and the rows that the
/// QP of every horizon is assembled from. Built once per problem.
#[derive(Debug, Clone)]
pub struct QpShape {
    pub(crate) n: usize,
    pub(crate) m: usize,
    /// The dynamics of each stage ([`Stages`]).
    pub(crate) stages: Stages,
    /// Row-major `Q` (n x n), `R` (m x m), `P` (n x n).
    pub(crate) q: Vec<f64>,
    pub(crate) r: Vec<f64>,
    pub(crate) p: Vec<f64>,
    /// Row-major LQR gain `K` (m x n).
    pub(crate) k: Vec<f64>,
    /// Whether the design has a terminal set (as opposed to `terminal: none`).
    pub(crate) has_terminal: bool,
    pub(crate) x_min: Vec<f64>,
    pub(crate) x_max: Vec<f64>,
    pub(crate) u_min: Vec<f64>,
    pub(crate) u_max: Vec<f64>,
    pub(crate) state_rows: Vec<BoundRow>,
    pub(crate) input_rows: Vec<BoundRow>,
    /// Terminal rows that involve `e`: `H` (row-major, rows x n), `h`, `G` (row-major,
    /// rows x p).
    pub(crate) terminal_h_e: Vec<f64>,
    pub(crate) terminal_h: Vec<f64>,
    pub(crate) terminal_g: Vec<f64>,
    /// Euclidean norm of each terminal row of `H`, to measure slacks as distances.
    pub(crate) terminal_norms: Vec<f64>,
    /// Terminal rows that only involve `θ`: `0 <= h - G θ` says the reference is
    /// admissible.
    pub(crate) theta_h: Vec<f64>,
    pub(crate) theta_g: Vec<f64>,
    /// Dimension of `θ`.
    pub(crate) theta_dim: usize,
}

fn row_major(m: &nalgebra::DMatrix<f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(m.len());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out.push(m[(i, j)]);
        }
    }
    out
}

/// `out = M x` for a row-major `M` with `x.len()` columns.
pub(crate) fn mat_vec(m: &[f64], x: &[f64], out: &mut [f64]) {
    let cols = x.len();
    for (i, o) in out.iter_mut().enumerate() {
        *o = m[i * cols..(i + 1) * cols]
            .iter()
            .zip(x)
            .map(|(a, b)| a * b)
            .sum();
    }
}

/// `x' M x` for a row-major square `M`.
pub(crate) fn quad_form(m: &[f64], x: &[f64]) -> f64 {
    let k = x.len();
    let mut sum = 0.0;
    for i in 0..k {
        let row: f64 = m[i * k..(i + 1) * k]
            .iter()
            .zip(x)
            .map(|(a, b)| a * b)
            .sum();
        sum += x[i] * row;
    }
    sum
}

fn bound_rows(lo: &[f64], hi: &[f64]) -> Vec<BoundRow> {
    let mut rows = Vec::new();
    for (index, (l, h)) in lo.iter().zip(hi).enumerate() {
        if h.is_finite() {
            rows.push(BoundRow { index, upper: true });
        }
        if l.is_finite() {
            rows.push(BoundRow {
                index,
                upper: false,
            });
        }
    }
    rows
}

impl QpShape {
    /// The QP data of a design.
    #[must_use]
    pub fn new(design: &Design) -> Self {
        let spec = &design.spec;
        let n = spec.states();
        let m = spec.inputs();
        let vec = |v: &nalgebra::DVector<f64>| v.iter().copied().collect::<Vec<f64>>();
        let (x_min, x_max, u_min, u_max) = (
            vec(&spec.x_min),
            vec(&spec.x_max),
            vec(&spec.u_min),
            vec(&spec.u_max),
        );
        let theta_dim = design.reference_dim();
        let mut shape = Self {
            n,
            m,
            stages: Stages(vec![Stage {
                a: row_major(&spec.a),
                b: row_major(&spec.b),
                c: Vec::new(),
                cost: None,
            }]),
            q: row_major(&spec.q),
            r: row_major(&spec.r),
            p: row_major(&design.p),
            k: row_major(&design.k),
            has_terminal: design.terminal.is_some(),
            state_rows: bound_rows(&x_min, &x_max),
            input_rows: bound_rows(&u_min, &u_max),
            x_min,
            x_max,
            u_min,
            u_max,
            terminal_h_e: Vec::new(),
            terminal_h: Vec::new(),
            terminal_g: Vec::new(),
            terminal_norms: Vec::new(),
            theta_h: Vec::new(),
            theta_g: Vec::new(),
            theta_dim,
        };
        if let Some(terminal) = &design.terminal {
            for i in 0..terminal.rows() {
                let g_row = (0..theta_dim).map(|j| terminal.g[(i, j)]);
                if terminal.h_e.row(i).amax() < ZERO_ROW {
                    shape.theta_h.push(terminal.h[i]);
                    shape.theta_g.extend(g_row);
                } else {
                    shape.terminal_h.push(terminal.h[i]);
                    shape.terminal_g.extend(g_row);
                    shape
                        .terminal_h_e
                        .extend((0..n).map(|j| terminal.h_e[(i, j)]));
                    shape.terminal_norms.push(terminal.h_e.row(i).norm());
                }
            }
        }
        shape
    }

    /// The QP data of a design specialized to one reference: the terminal set's slice
    /// `{e : H e <= h - G θ}` for the equilibrium's `θ`, with the rows that are redundant
    /// for this `θ` removed (one LP each). The feasible set is the same as with
    /// [`QpShape::new`], but the solver has fewer rows and needs fewer iterations (on
    /// `ball-and-beam` at r = 0.52, 31 of 82 rows remain and a solve takes a third less).
    /// An inadmissible reference (empty slice) gives a shape whose target is inadmissible.
    #[must_use]
    pub fn for_reference(design: &Design, eq: &Equilibrium) -> Self {
        let mut shape = Self::new(design);
        let Some(terminal) = &design.terminal else {
            return shape;
        };
        let Some(slice) = terminal.slice(&eq.theta) else {
            // Keep the θ-only rows: they make the target inadmissible.
            return shape;
        };
        let pruned = slice.remove_redundant(SET_TOL);
        let n = shape.n;
        shape.terminal_h_e = row_major(&pruned.h_mat);
        shape.terminal_h = pruned.h_vec.iter().copied().collect();
        shape.terminal_g = vec![0.0; pruned.rows() * shape.theta_dim];
        shape.terminal_norms = (0..pruned.rows())
            .map(|i| pruned.h_mat.row(i).norm())
            .collect();
        shape.theta_h.clear();
        shape.theta_g.clear();
        debug_assert_eq!(shape.terminal_h_e.len(), pruned.rows() * n);
        shape
    }

    /// Rows of the terminal constraint in the QP.
    #[must_use]
    pub fn terminal_rows(&self) -> usize {
        self.terminal_h.len()
    }

    /// Number of states `n`.
    #[must_use]
    pub fn states(&self) -> usize {
        self.n
    }

    /// Number of inputs `m`.
    #[must_use]
    pub fn inputs(&self) -> usize {
        self.m
    }

    /// The reference-dependent right-hand sides for the equilibrium `eq` (of the same
    /// design), computed once per request and shared by all its horizons.
    #[must_use]
    pub fn target(&self, eq: &Equilibrium) -> Target {
        let x_r: Vec<f64> = eq.x.iter().copied().collect();
        let u_r: Vec<f64> = eq.u.iter().copied().collect();
        let theta: Vec<f64> = eq.theta.iter().copied().collect();
        let bound_rhs = |rows: &[BoundRow], lo: &[f64], hi: &[f64], at: &[f64]| {
            rows.iter()
                .map(|row| {
                    if row.upper {
                        hi[row.index] - at[row.index]
                    } else {
                        at[row.index] - lo[row.index]
                    }
                })
                .collect::<Vec<f64>>()
        };
        let state_rhs = bound_rhs(&self.state_rows, &self.x_min, &self.x_max, &x_r);
        let input_rhs = bound_rhs(&self.input_rows, &self.u_min, &self.u_max, &u_r);
        let rhs = |h: &[f64], g: &[f64]| {
            let mut out = vec![0.0; h.len()];
            if self.theta_dim > 0 {
                mat_vec(g, &theta, &mut out);
            }
            h.iter()
                .zip(&out)
                .map(|(h, gt)| h - gt)
                .collect::<Vec<f64>>()
        };
        let terminal_rhs = rhs(&self.terminal_h, &self.terminal_g);
        let admissible = rhs(&self.theta_h, &self.theta_g)
            .iter()
            .all(|&v| v >= -SET_TOL);
        Target {
            x_r,
            u_r,
            state_rhs,
            input_rhs,
            terminal_rhs,
            admissible,
        }
    }

    /// The same QP with the dynamics of each stage given (`stages[k]` for stage `k`),
    /// e.g. the linearizations of a sequential QP; costs, bounds and terminal set stay.
    ///
    /// # Errors
    ///
    /// A message when there are no stages or one does not have this shape's `n` and `m`.
    pub fn with_stages(mut self, stages: Vec<Stage>) -> Result<Self, String> {
        let (n, m) = (self.n, self.m);
        if stages.is_empty() {
            return Err("a QP needs the dynamics of at least one stage".to_owned());
        }
        if let Some(k) = stages.iter().position(|s| {
            s.a.len() != n * n || s.b.len() != n * m || !(s.c.is_empty() || s.c.len() == n)
        }) {
            return Err(format!("stage {k} does not have {n} states and {m} inputs"));
        }
        self.stages = Stages(stages);
        Ok(self)
    }

    /// The dynamics of each stage.
    #[must_use]
    pub fn stages(&self) -> &Stages {
        &self.stages
    }

    /// The stages' dynamics, to be updated in place (a sequential QP's relinearization),
    /// with the costs `Q` and `R` beside them.
    pub(crate) fn stages_mut_with_costs(&mut self) -> (&mut [Stage], &[f64], &[f64]) {
        (&mut self.stages.0, &self.q, &self.r)
    }
}

/// The reference-dependent data of one request: equilibrium and right-hand sides.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    pub(crate) x_r: Vec<f64>,
    pub(crate) u_r: Vec<f64>,
    /// `x_max - x_r` or `x_r - x_min` per finite state bound row.
    pub(crate) state_rhs: Vec<f64>,
    /// `u_max - u_r` or `u_r - u_min` per finite input bound row.
    pub(crate) input_rhs: Vec<f64>,
    /// `h - G θ` of the terminal rows that involve `e`.
    pub(crate) terminal_rhs: Vec<f64>,
    /// Whether the rows of the terminal set that only involve `θ` hold.
    pub(crate) admissible: bool,
}

impl Target {
    /// Whether the terminal set for this reference is non-empty (the equilibrium keeps
    /// the margin from the bounds the terminal set was computed with).
    #[must_use]
    pub fn is_admissible(&self) -> bool {
        self.admissible
    }
}

/// The result of one horizon's solve, before timing is attached.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// `optimal`, `infeasible` or `failed` (never `skipped`).
    pub status: Status,
    /// Cost of eq. (1) of the returned plan, when optimal.
    pub cost: Option<f64>,
    /// `N` rows of `m` absolute inputs, when optimal.
    pub inputs: Option<Rows>,
    /// `N + 1` rows of `n` absolute predicted states, when optimal.
    pub states: Option<Rows>,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Why the solve is not optimal (or how an optimal plan was obtained), for humans.
    pub message: Option<String>,
    /// Optimal, with the terminal set present and every terminal row at least
    /// [`INACTIVE_SLACK`] from active: the plan then solves every longer horizon too once
    /// continued by the LQR ([`extend_with_lqr`]).
    pub terminal_inactive: bool,
}

impl Outcome {
    /// The `failed` outcome of a state, target and solver that do not belong to the same
    /// QP.
    #[must_use]
    pub fn mismatch() -> Self {
        Self::without_plan(
            Status::Failed,
            0,
            Some("state, target and solver do not belong to the same QP".to_owned()),
        )
    }

    /// An outcome with the given status and no plan.
    #[must_use]
    pub fn without_plan(status: Status, iterations: u32, message: Option<String>) -> Self {
        Self {
            status,
            cost: None,
            inputs: None,
            states: None,
            iterations,
            message,
            terminal_inactive: false,
        }
    }
}

/// The outcome decided before any solve, if any: `failed` when `x0` or `target` do not
/// belong to `shape` (a caller's mix-up, reported, never a panic), else [`precheck`]'s.
#[must_use]
pub fn before_solve(shape: &QpShape, x0: &[f64], target: &Target) -> Option<Outcome> {
    let fits = x0.len() == shape.n
        && target.x_r.len() == shape.n
        && target.u_r.len() == shape.m
        && target.input_rhs.len() == shape.input_rows.len()
        && target.state_rhs.len() == shape.state_rows.len()
        && target.terminal_rhs.len() == shape.terminal_h.len();
    if !fits {
        return Some(Outcome::mismatch());
    }
    precheck(shape, x0, target)
}

/// The outcome decided without a solver, if any: `infeasible` when the reference is not
/// admissible or `x0` violates the state bounds (the bound at k = 0 of eq. 1, which the
/// QP does not carry because `e_0` is data).
#[must_use]
pub fn precheck(shape: &QpShape, x0: &[f64], target: &Target) -> Option<Outcome> {
    if !target.admissible {
        return Some(Outcome::without_plan(
            Status::Infeasible,
            0,
            Some(
                "the reference is not admissible: its terminal set is empty (the \
                 equilibrium is outside the bounds or within their steady-state margin)"
                    .to_owned(),
            ),
        ));
    }
    // A client that sends the prediction of a plan this function returned sees the
    // bounds met only to solver tolerance (e.g. -0.20000000002 for a bound of -0.2);
    // `x_0` is data, not a variable, so accepting it changes no constraint of the QP.
    let outside = |i: usize| !within(x0[i], shape.x_min[i], shape.x_max[i], BOUND_TOL);
    let i = (0..shape.n).find(|&i| outside(i))?;
    Some(Outcome::without_plan(
        Status::Infeasible,
        0,
        Some(format!(
            "state[{i}] = {} is outside its bounds [{}, {}]",
            x0[i], shape.x_min[i], shape.x_max[i]
        )),
    ))
}

/// The outcome of a converged solve's plan: the states predicted by the model from `x0`
/// under `inputs`, the cost of eq. (1) of that plan and whether its terminal constraint
/// is inactive; `optimal` only if the plan meets every state bound and terminal row
/// ([`plan_violation`]), else `failed` naming the violated row, as it is when anything is
/// not finite. Every solver's optimal result goes through here (module docs).
#[must_use]
pub fn plan_outcome(
    shape: &QpShape,
    target: &Target,
    x0: &[f64],
    inputs: Rows,
    iterations: u32,
) -> Outcome {
    rollout(shape, target, x0, inputs, iterations, true)
}

/// [`plan_outcome`], with the plan check only when `check` (see [`extend_with_lqr`] for
/// the one plan that needs none).
fn rollout(
    shape: &QpShape,
    target: &Target,
    x0: &[f64],
    inputs: Rows,
    iterations: u32,
    check: bool,
) -> Outcome {
    let (n, m) = (shape.n, shape.m);
    let horizon = inputs.len();
    // The states row-major in one buffer, then one scratch buffer for the deviations
    // (n, then m): two allocations besides the returned rows.
    let mut states = vec![0.0; (horizon + 1) * n];
    states[..n].copy_from_slice(x0);
    let mut cost = 0.0;
    let mut dev = vec![0.0; n + m];
    for (k, u) in inputs.iter().enumerate() {
        let (past, next) = states.split_at_mut((k + 1) * n);
        let x = &past[k * n..];
        for ((d, a), b) in dev.iter_mut().zip(x).zip(&target.x_r) {
            *d = a - b;
        }
        cost += quad_form(&shape.q, &dev[..n]);
        for ((d, a), b) in dev.iter_mut().zip(u).zip(&target.u_r) {
            *d = a - b;
        }
        cost += quad_form(&shape.r, &dev[..m]);
        shape.stages.at(k).advance(x, u, target, &mut next[..n]);
    }
    let e_n: Vec<f64> = states[horizon * n..]
        .iter()
        .zip(&target.x_r)
        .map(|(a, b)| a - b)
        .collect();
    cost += quad_form(&shape.p, &e_n);
    if !cost.is_finite() || states.iter().any(|v| !v.is_finite()) {
        return Outcome::without_plan(
            Status::Failed,
            iterations,
            Some("the predicted trajectory is not finite".to_owned()),
        );
    }
    let states = Rows::from_row_major(states, n);
    if let Some(violation) = check
        .then(|| plan_violation(shape, target, &states))
        .flatten()
    {
        return Outcome::without_plan(
            Status::Failed,
            iterations,
            Some(format!(
                "the converged plan violates {violation}; not reported as optimal"
            )),
        );
    }
    let terminal_inactive = shape.has_terminal && {
        let mut he = vec![0.0; shape.terminal_h.len()];
        mat_vec(&shape.terminal_h_e, &e_n, &mut he);
        (0..he.len())
            .all(|i| target.terminal_rhs[i] - he[i] >= INACTIVE_SLACK * shape.terminal_norms[i])
    };
    Outcome {
        status: Status::Optimal,
        cost: Some(cost),
        inputs: Some(inputs),
        states: Some(states),
        iterations,
        message: None,
        terminal_inactive,
    }
}

/// The optimal plan of a longer horizon from an optimal plan whose terminal constraint is
/// inactive: that plan continued by the LQR `u = u_r - K (x - x_r)` up to `horizon`.
///
/// Why it is optimal: with the terminal constraint inactive, the plan of horizon N also
/// solves the problem without it, whose cost bounds the infinite-horizon constrained
/// cost from below (`e_N'P e_N` is the unconstrained cost-to-go); continued by the LQR
/// inside the terminal set (invariant and admissible) it is feasible for the infinite
/// horizon at the same cost. So it attains the infinite-horizon optimum, and so does its
/// continuation for every horizon M > N, whose cost cannot be lower; the MPC of horizon M
/// is strictly convex (R > 0), so this is its unique solution. The continuation reports
/// 0 iterations: no solve was needed. Its plan is not checked again: `base` passed the
/// plan check with every terminal row at least [`INACTIVE_SLACK`] inside, and the LQR
/// keeps the continuation in the terminal set (invariant, and inside the bounds), so it
/// meets the bounds as `base` does (the set is computed to [`SET_TOL`], far within
/// [`PLAN_TOL`]); the check would cost a pass over every terminal row per derived horizon.
///
/// `None` if `base` is not such a plan (of this shape), `horizon` is not longer, or the
/// shape's dynamics vary by stage (the argument needs one model for every stage).
#[must_use]
pub fn extend_with_lqr(
    shape: &QpShape,
    target: &Target,
    base: &Outcome,
    horizon: usize,
) -> Option<Outcome> {
    let (inputs, states) = (base.inputs.as_ref()?, base.states.as_ref()?);
    let (n, m) = (shape.n, shape.m);
    let fits = states.len() == inputs.len() + 1
        && states.iter().all(|x| x.len() == n)
        && inputs.iter().all(|u| u.len() == m)
        && target.x_r.len() == n
        && target.terminal_rhs.len() == shape.terminal_h.len();
    let lti = shape.stages.is_time_invariant();
    if !fits || !lti || !base.terminal_inactive || base.status != Status::Optimal {
        return None;
    }
    if horizon <= inputs.len() {
        return None;
    }
    let mut plan = inputs.clone();
    let mut x = states[inputs.len()].to_vec();
    let mut kx = vec![0.0; m];
    let mut next = vec![0.0; n];
    let model = shape.stages.at(0);
    while plan.len() < horizon {
        let e: Vec<f64> = x.iter().zip(&target.x_r).map(|(x, r)| x - r).collect();
        mat_vec(&shape.k, &e, &mut kx);
        let u: Vec<f64> = (0..m)
            .map(|j| (target.u_r[j] - kx[j]).clamp(shape.u_min[j], shape.u_max[j]))
            .collect();
        model.step(&x, &u, &mut next);
        std::mem::swap(&mut x, &mut next);
        plan.push(&u);
    }
    let x0 = &states[0];
    let mut outcome = rollout(shape, target, x0, plan, 0, false);
    outcome.message = Some(format!(
        "horizon {} with its inactive terminal constraint, continued by the LQR (no solve needed)",
        inputs.len()
    ));
    Some(outcome)
}

/// The first state bound (k = 1..N-1) or terminal row that `states` violates by more
/// than [`allowance`]`(`[`PLAN_TOL`]`, rhs)`, named for the message.
#[must_use]
pub fn plan_violation(shape: &QpShape, target: &Target, states: &Rows) -> Option<String> {
    let n = shape.n;
    let horizon = states.len().checked_sub(1)?;
    let tol = |rhs: f64| allowance(PLAN_TOL, rhs);
    for (k, x) in states.iter().enumerate().take(horizon).skip(1) {
        let bounds = shape.x_min.iter().zip(&shape.x_max);
        for (i, (&xi, (&lo, &hi))) in x.iter().zip(bounds).enumerate() {
            if xi > hi + tol(hi) || xi < lo - tol(lo) {
                return Some(format!("the bound of state {i} at step {k}"));
            }
        }
    }
    let x_n = &states[horizon];
    for (r, (h, &rhs)) in shape
        .terminal_h_e
        .chunks_exact(n)
        .zip(&target.terminal_rhs)
        .enumerate()
    {
        let he: f64 = (0..n).map(|i| h[i] * (x_n[i] - target.x_r[i])).sum();
        if he > rhs + tol(rhs) {
            return Some(format!("terminal row {r}"));
        }
    }
    None
}
