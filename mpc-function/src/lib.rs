//! The stateless MPC function of the cloud-assisted controller: one request carries the
//! predicted state, the reference and a list of horizons; the function solves one MPC
//! per horizon (paper eq. 1) and returns every result with its
//! status, plan, iterations and solve time.
//!
//! ```
//! use mpc_function::{Engine, EngineConfig};
//! use mpc_protocol::{SolveRequest, Status};
//!
//! let engine = Engine::with_catalog(EngineConfig::default())?;
//! let response = engine.solve(&SolveRequest {
//!     problem: Some("paper-example".into()),
//!     state: vec![3.0, 0.15],
//!     horizons: vec![8, 9],
//!     ..SolveRequest::default()
//! })?;
//! // The paper's section IV.E: infeasible for N < 9, the first input saturated from N = 9.
//! assert_eq!(response.results[0].status, Status::Infeasible);
//! assert_eq!(response.results[1].status, Status::Optimal);
//! let u0 = response.results[1].inputs.as_ref().unwrap()[0][0];
//! assert!((u0 + 1.75).abs() < 1e-5);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # The problem solved
//!
//! The MPC QP of each horizon, its statuses and what an `optimal` plan guarantees are
//! stated once in [`qp`]. By default it is solved by the structure-exploiting Riccati
//! interior-point solver of [`riccati`]; [`SolverKind::Clarabel`] solves it with Clarabel
//! ([`clarabel`]), the reference the Riccati solver is tested against, and the Riccati
//! path hands the horizons it cannot decide to Clarabel ([`solvers`]). A reference that
//! is not an equilibrium is rejected with 422 `invalid_reference`.
//!
//! # Concurrency and shortcuts
//!
//! [`Engine`] is `Clone + Send + Sync`. It designs each problem once ([`registry`]); per
//! (problem, N) it builds the solvers on first use and keeps them in a small pool. The
//! reference is only data (shifted bounds and the terminal right-hand side `h - G θ`), so
//! every reference costs the same and nothing is cached per reference.
//! The horizons of one request are solved in parallel on the engine's worker threads,
//! shortest first ([`schedule`]): under `deadline_ms`, a horizon whose turn comes after the budget is
//! spent is `skipped`. When a horizon's optimal plan leaves the terminal constraint
//! inactive, that plan continued by the LQR is the exact optimum of every longer horizon
//! ([`qp::extend_with_lqr`]), so those can be answered without a solve (0 iterations, a
//! `message` saying so; [`EngineConfig::derive_from_shorter`], on in the binary, off by
//! default in the library). Results
//! come back in the order asked, and their values do not depend on scheduling, on the
//! cache state or on which pooled solver ran them.
//!
//! # Serving
//!
//! [`app`] is the axum router of the function's HTTP API (see [`http`] for routes,
//! rejections and options); [`serve`] runs it with graceful shutdown, and [`lambda::run`]
//! feeds it AWS Lambda events. The binary `mpc-function` picks one of the two; its flags
//! and the deployment files are described in `mpc-function/README.md`, and so is the API
//! itself ("Endpoints": every route, field, status, error code and limit, with examples
//! that `tests/readme_api.rs` executes). The wire types are the crate `mpc_protocol`.

pub mod clarabel;
pub mod config;
pub mod designs;
pub mod engine;
pub mod error;
pub mod http;
pub mod lambda;
pub mod lanes;
pub mod qp;
pub mod registry;
pub mod riccati;
pub mod schedule;
pub mod solvers;
pub mod spec_files;
pub mod sqp;

pub use clarabel::SolverSettings;
pub use config::EngineConfig;
pub use engine::Engine;
pub use error::{ApiError, EngineError};
pub use http::{ApiKey, AppOptions, AppState, app, serve};
pub use registry::{Loaded, Skipped};
pub use riccati::RiccatiSettings;
pub use solvers::SolverKind;
pub use sqp::SqpSettings;
