//! The configuration of an [`Engine`](crate::Engine).

use mpc_protocol::Limits;

use crate::mpc::SolverSettings;
use crate::riccati::RiccatiSettings;
use crate::solvers::SolverKind;

/// Configuration of an [`Engine`](crate::Engine).
#[derive(Debug, Clone, PartialEq)]
pub struct EngineConfig {
    /// What one request may ask for.
    pub limits: Limits,
    /// Which QP solver answers the horizons ([`SolverKind::Riccati`] by default, handing
    /// undecided horizons to Clarabel; [`SolverKind::Clarabel`] for the reference).
    pub solver: SolverKind,
    /// Settings of the Riccati interior-point solver.
    pub riccati: RiccatiSettings,
    /// Clarabel's interior-point settings (the [`SolverKind::Clarabel`] path and the
    /// hand-over).
    pub clarabel: SolverSettings,
    /// Worker threads for the horizons of a request; 0 means one per core.
    pub threads: usize,
    /// How many distinct inline specs keep their design and solvers (least recently used
    /// evicted); 0 disables the cache.
    pub inline_cache: usize,
    /// Most states an inline spec may have (422 beyond). Designing a problem costs time
    /// and memory that grow fast with its size (a Lyapunov solve on `n^2 x n^2`
    /// matrices, the terminal set's LPs), so a small request must not be able to ask
    /// for a large design; problems loaded with `--problems` are not limited.
    pub max_inline_states: usize,
    /// Answer the horizons longer than the shortest one whose terminal constraint is
    /// inactive by continuing its plan with the LQR, which is their exact optimum
    /// ([`crate::mpc::extend_with_lqr`]), instead of solving them. Such results report 0
    /// iterations. Off by default, so that in-process users (the harness, whose paper
    /// execution-time model counts iterations) see every horizon solved; the
    /// `mpc-function` binary turns it on (`--solve-every-horizon` turns it off).
    pub derive_from_shorter: bool,
}

impl EngineConfig {
    /// Default of [`EngineConfig::inline_cache`].
    pub const DEFAULT_INLINE_CACHE: usize = 16;
    /// Default of [`EngineConfig::max_inline_states`].
    pub const DEFAULT_MAX_INLINE_STATES: usize = 20;
}

impl Default for EngineConfig {
    fn default() -> Self {
        Self {
            limits: Limits::default(),
            solver: SolverKind::default(),
            riccati: RiccatiSettings::default(),
            clarabel: SolverSettings::default(),
            threads: 0,
            inline_cache: Self::DEFAULT_INLINE_CACHE,
            max_inline_states: Self::DEFAULT_MAX_INLINE_STATES,
            derive_from_shorter: false,
        }
    }
}
