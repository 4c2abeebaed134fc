//! The single definition of a control problem and everything derived from it.
//!
//! ```
//! use plant_model::{catalog, Design};
//!
//! let spec = catalog::get("paper-example").unwrap();
//! let design = Design::new(spec).unwrap();
//! // The paper's LQR gain (eq. exlqr), u = -K x.
//! assert!((design.k[(0, 0)] - 1.6478).abs() < 1e-4);
//! assert!((design.k[(0, 1)] - 11.8344).abs() < 1e-4);
//! // alpha = (-1, 0.16) is inside the terminal set.
//! let terminal = design.terminal.as_ref().unwrap();
//! let alpha = nalgebra::DVector::from_column_slice(&[-1.0, 0.16]);
//! assert!(terminal.contains(&alpha, &design.origin().theta, 0.0));
//! ```
//!
//! The spec format (every field, its default, units and validation rules, JSON and
//! TOML examples) is documented in [`spec`], which is the crate's `README.md`.
//!
//! # The math, once
//!
//! A spec gives a discrete model `x+ = A x + B u` at period `dt` seconds (or a
//! continuous one `x' = Ac x + Bc u`, discretized by zero-order hold), costs `Q >= 0`,
//! `R > 0` and box bounds on states and inputs. From it:
//!
//! * `P` solves the DARE `P = A'PA - A'PB (R + B'PB)^{-1} B'PA + Q` and
//!   `K = (R + B'PB)^{-1} B'PA`; the LQR is `u = -K x` ([`linalg::dare`]).
//! * The equilibria `(x_r, u_r) = (M_x θ, M_u θ)` span the null space of `[A - I, B]`.
//!   The steady state with given values of some states (the target of their
//!   set-points) is the closest of them, or for a nonlinear spec the fixed point of its
//!   own step near it ([`steady`]).
//! * The terminal set is the maximal positively invariant set of `e+ = (A - BK) e` under
//!   the absolute bounds, for every admissible reference at once:
//!   `{e : H e <= h - G θ}` ([`design`]).
//! * The MPC QP of horizon N (paper eq. 1) built from these is stated in `mpc-function`'s
//!   module `qp`.

pub mod budget;
pub mod catalog;
mod compiled;
pub mod design;
pub mod dynamics;
pub mod error;
pub mod expr;
pub mod fingerprint;
pub mod interval;
pub mod linalg;
pub mod linearize;
pub mod plant;
pub mod polytope;
pub mod robust;
pub mod spec;
pub mod steady;
pub mod tape;
pub mod tolerance;

pub use budget::{Budget, Exhausted};
pub use design::{Design, DesignError, Equilibrium, ReferenceError, TerminalSet, WorkFloor};
pub use dynamics::{Dynamics, RawDynamics, SecondOrder};
pub use linearize::{Linearization, Workspace};
pub use plant::{Disturbances, Plant, PlantConfig, PlantError};
pub use polytope::Polytope;
pub use spec::{Names, ProblemSpec, RawSpec, SpecError, TerminalKind, TruePlant};
