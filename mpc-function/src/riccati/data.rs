//! The Riccati solver's data: every buffer of a solve, allocated once per (problem, N),
//! and the layout of the iterate (`z = (v, e)`, `v_k` at `k m`, `e_k` at `N m + k n`)
//! and of the rows (input bounds stage by stage, state bounds, terminal rows).

use crate::qp::{ColdStart, Linearized, QpShape, Target};

use super::dense::{Dims, dot};
use super::settings::RiccatiSettings;

/// The Riccati interior-point solver of one horizon of one [`QpShape`]: every buffer is
/// allocated here, so [`RiccatiSolver::solve`] allocates nothing until it builds the
/// returned plan.
#[derive(Debug, Clone)]
pub struct RiccatiSolver {
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) horizon: usize,
    /// Rows per stage: input bounds, state bounds; terminal rows.
    pub(super) niu: usize,
    pub(super) nix: usize,
    pub(super) nt: usize,
    /// Box rows (input and state bounds, `off_t` of them), then the terminal rows.
    pub(super) nbox: usize,
    pub(super) rows: usize,
    pub(super) settings: RiccatiSettings,
    /// The primal iterate `z = (v, e)`: `v_k` at `k m`, `e_k` at `N m + k n` (`e_0` is
    /// data), and the step `Δz` in the same layout (`Δe_0 = 0`).
    pub(super) z: Vec<f64>,
    pub(super) dz: Vec<f64>,
    /// Box row `i` is `sign[i] z[index[i]] <= g[i]`.
    pub(super) index: Vec<usize>,
    /// The terminal `H` (rows x n) this solver was built for, and per row the products
    /// `h_i h_j` (`i <= j`, row by row) that `H'WH` sums with the weights.
    pub(super) terminal_h_e: Vec<f64>,
    pub(super) terminal_hh: Vec<f64>,
    pub(super) sign: Vec<f64>,
    // Per row: slacks, multipliers, right-hand sides, G z, residual, weights, linear
    // term of the step, G Δz, the step in s and λ and the predictor's step.
    pub(super) s: Vec<f64>,
    pub(super) lam: Vec<f64>,
    pub(super) g: Vec<f64>,
    pub(super) gz: Vec<f64>,
    pub(super) rp: Vec<f64>,
    pub(super) w: Vec<f64>,
    pub(super) inv_s: Vec<f64>,
    pub(super) inv_lam: Vec<f64>,
    pub(super) t: Vec<f64>,
    pub(super) gdz: Vec<f64>,
    pub(super) ds: Vec<f64>,
    pub(super) dlam: Vec<f64>,
    pub(super) ds_aff: Vec<f64>,
    pub(super) dlam_aff: Vec<f64>,
    /// `G'λ` and the linear terms of the step (`G't`, plus the dual residual in the `v`
    /// part), in the layout of `z`.
    pub(super) glam: Vec<f64>,
    pub(super) lin: Vec<f64>,
    /// Dual residual `r_k` (N m).
    pub(super) rv: Vec<f64>,
    // Factorization: K_k (m x n row-major) and the Cholesky factor of M_k (m x m).
    pub(super) gain: Vec<f64>,
    pub(super) chol: Vec<f64>,
    // Scratch matrices and vectors.
    pub(super) p_next: Vec<f64>,
    pub(super) p_cur: Vec<f64>,
    pub(super) pa: Vec<f64>,
    pub(super) acl: Vec<f64>,
    pub(super) pb: Vec<f64>,
    pub(super) bpa: Vec<f64>,
    pub(super) vec_n: Vec<f64>,
    pub(super) vec_n2: Vec<f64>,
    pub(super) sol_p: Vec<f64>,
    pub(super) sol_p2: Vec<f64>,
    pub(super) vec_m: Vec<f64>,
    /// The costates `ν_k` of the last dual sweep, `ν_k` at `k n` (N n): the multipliers
    /// of the dynamics of stage k (in the halved objective's units); kept only when
    /// `keep_costates` (a sequential QP's solver).
    pub(super) costates: Vec<f64>,
    pub(super) keep_costates: bool,
    /// The certificate's costate and its scratch (n each).
    pub(super) cert_mu: Vec<f64>,
    pub(super) cert_next: Vec<f64>,
}

/// The solution of one horizon, kept to start another horizon of the same [`QpShape`]
/// from ([`RiccatiSolver::solve_warm`]): the inputs and the multipliers of every row.
///
/// Empty until a solve leaves an optimal solution in it; a solve that ends otherwise
/// empties it, so a chain of warm starts never starts from a failed or infeasible solve.
#[derive(Debug, Clone, Default)]
pub struct WarmStart {
    /// Horizon of the solution; 0 when empty.
    pub(super) horizon: usize,
    /// States, inputs and rows per stage of the shape it was solved for: a start whose
    /// sizes differ from the solver's is ignored (one of the same sizes is only
    /// meaningful for the same QP, which is the caller's to ensure; it can cost
    /// iterations, never a wrong status).
    pub(super) layout: (usize, usize, usize, usize, usize),
    /// Absolute inputs, `N m`.
    pub(super) inputs: Vec<f64>,
    /// Multipliers in the solver's row order (input rows, state rows, terminal rows).
    pub(super) lam: Vec<f64>,
    /// The SQP's multipliers of the dynamics at its solution (`N n`), empty unless an
    /// SQP left them ([`Self::set_costates`]).
    costates: Vec<f64>,
    /// The SQP's last iterate and its linearization, empty (horizon 0) unless an SQP
    /// left them ([`Self::linearized_mut`]).
    linearized: Linearized,
    /// What the SQP's cold starts learned for the state and target of the chain; kept
    /// when the solution is forgotten ([`Self::cold_start`]).
    cold: ColdStart,
}

impl WarmStart {
    /// Whether it holds a solution.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.horizon == 0
    }

    /// The solution's absolute inputs (`N m`, row-major), empty when there is none.
    pub(crate) fn inputs(&self) -> &[f64] {
        if self.is_empty() { &[] } else { &self.inputs }
    }

    /// Keeps an SQP's multipliers of the dynamics beside its solution, to weigh the
    /// curvature of the next horizon's first QP.
    pub(crate) fn set_costates(&mut self, costates: &[f64]) {
        self.costates.clear();
        self.costates.extend_from_slice(costates);
    }

    /// The SQP's multipliers of the dynamics kept with the solution (empty if none).
    pub(crate) fn costates(&self) -> &[f64] {
        if self.is_empty() { &[] } else { &self.costates }
    }

    /// The SQP's last iterate and linearization kept with the solution, if it was made
    /// for at least `horizon` stages.
    pub(crate) fn linearized(&self, horizon: usize) -> Option<&Linearized> {
        let kept = &self.linearized;
        (!self.is_empty() && kept.horizon >= horizon).then_some(kept)
    }

    /// The buffers of the SQP's iterate and linearization, to fill (its `horizon` last:
    /// a cleared warm start has it 0).
    pub(crate) fn linearized_mut(&mut self) -> &mut Linearized {
        &mut self.linearized
    }

    /// What the SQP's cold starts learned from `x0` towards `target` (emptied first if
    /// it was learned for others). Forgetting the solution ([`Self::clear`]) leaves it:
    /// what a cold start learns holds whatever the solves after it found.
    pub(crate) fn cold_start(&mut self, x0: &[f64], target: &Target) -> &mut ColdStart {
        self.cold.of(x0, target)
    }

    /// Forgets the solution (not what the nonlinear MPC's cold starts learned for its
    /// state and target, which holds whatever the solves after them found).
    pub fn clear(&mut self) {
        self.horizon = 0;
        self.linearized.horizon = 0;
    }
}

impl RiccatiSolver {
    /// A solver for `horizon >= 1` stages of `shape`.
    ///
    /// # Errors
    ///
    /// A message for `horizon == 0` or invalid settings.
    pub fn new(
        shape: &QpShape,
        horizon: usize,
        settings: &RiccatiSettings,
    ) -> Result<Self, String> {
        if horizon == 0 {
            return Err("horizon must be at least 1".to_owned());
        }
        if !shape.stages.covers(horizon) {
            return Err(format!(
                "the QP has the dynamics of fewer than {horizon} stages"
            ));
        }
        settings.validate()?;
        let (n, m) = (shape.n, shape.m);
        let niu = shape.input_rows.len();
        let nix = shape.state_rows.len();
        let nt = shape.terminal_h.len();
        let nbox = horizon * niu + (horizon - 1) * nix;
        let rows = nbox + nt;
        let mut index = Vec::with_capacity(nbox);
        let mut sign = Vec::with_capacity(nbox);
        for k in 0..horizon {
            for row in &shape.input_rows {
                index.push(k * m + row.index);
                sign.push(if row.upper { 1.0 } else { -1.0 });
            }
        }
        for k in 1..horizon {
            for row in &shape.state_rows {
                index.push(horizon * m + k * n + row.index);
                sign.push(if row.upper { 1.0 } else { -1.0 });
            }
        }
        let mut terminal_hh = Vec::with_capacity(nt * n * (n + 1) / 2);
        for h in shape.terminal_h_e.chunks_exact(n) {
            for i in 0..n {
                for j in i..n {
                    terminal_hh.push(h[i] * h[j]);
                }
            }
        }
        let z = |len: usize| vec![0.0; len];
        let vars = horizon * m + (horizon + 1) * n;
        Ok(Self {
            n,
            m,
            horizon,
            niu,
            nix,
            nt,
            nbox,
            rows,
            settings: settings.clone(),
            z: z(vars),
            dz: z(vars),
            index,
            sign,
            terminal_h_e: shape.terminal_h_e.clone(),
            terminal_hh,
            s: z(rows),
            lam: z(rows),
            g: z(rows),
            gz: z(rows),
            rp: z(rows),
            w: z(rows),
            inv_s: z(rows),
            inv_lam: z(rows),
            t: z(rows),
            gdz: z(rows),
            ds: z(rows),
            dlam: z(rows),
            ds_aff: z(rows),
            dlam_aff: z(rows),
            glam: z(vars),
            lin: z(vars),
            rv: z(horizon * m),
            gain: z(horizon * m * n),
            chol: z(horizon * m * m),
            p_next: z(n * n),
            p_cur: z(n * n),
            pa: z(n * n),
            acl: z(n * n),
            pb: z(n * m),
            bpa: z(m * n),
            vec_n: z(n),
            vec_n2: z(n),
            sol_p: z(n),
            sol_p2: z(n),
            vec_m: z(m),
            costates: z(horizon * n),
            keep_costates: false,
            cert_mu: z(n),
            cert_next: z(n),
        })
    }

    /// The horizon `N` of this solver.
    #[must_use]
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Keeps the costates of every solve from now on ([`Self::costates`]).
    pub(crate) fn keep_costates(&mut self) {
        self.keep_costates = true;
    }

    /// The costates `ν_k` (`k n` onwards, N n) of the last solve's final iterate, when
    /// kept (the SQP asks for them; zeros otherwise): the multipliers of stage k's dynamics `e_{k+1} = A_k e_k + B_k v_k + c_k` for the halved
    /// objective (so the Lagrangian's Hessian in `(e_k, v_k)` is the stage cost's plus
    /// `Σ_i ν_{k,i} ∇²` of the dynamics' row i).
    #[must_use]
    pub fn costates(&self) -> &[f64] {
        &self.costates
    }

    pub(super) fn off_u(&self, k: usize) -> usize {
        k * self.niu
    }

    pub(super) fn off_x(&self, k: usize) -> usize {
        self.horizon * self.niu + (k - 1) * self.nix
    }

    pub(super) fn off_t(&self) -> usize {
        self.nbox
    }

    /// The sizes a warm start must have to be used by this solver.
    pub(super) fn layout(&self) -> (usize, usize, usize, usize, usize) {
        (self.n, self.m, self.niu, self.nix, self.nt)
    }
}

/// `G z` into `out`: the signed entries of `z` that the box rows bound, then `H e_N`.
pub(super) fn gather<D: Dims>(
    d: D,
    shape: &QpShape,
    horizon: usize,
    index: &[usize],
    sign: &[f64],
    z: &[f64],
    out: &mut [f64],
) {
    let (n, m) = (d.n(), d.m());
    let nbox = index.len();
    let (boxes, terminal) = out.split_at_mut(nbox);
    for ((o, &j), &sg) in boxes.iter_mut().zip(index).zip(sign) {
        *o = sg * z[j];
    }
    let e_n = &z[horizon * m + horizon * n..horizon * m + (horizon + 1) * n];
    for (o, h) in terminal.iter_mut().zip(shape.terminal_h_e.chunks_exact(n)) {
        *o = dot(h, e_n);
    }
}
