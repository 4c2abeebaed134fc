//! The assisted controller (a local LQR assisted by a cloud MPC, paper section V) and
//! its transport to the MPC function.
//!
//! * [`core`]: the controller itself, with no clock and no I/O; the FMU and the
//!   harness both drive it.
//! * [`transport`]: sending a sample's requests and collecting the answers by a
//!   deadline, over HTTP on a background runtime.
//! * [`fmi`]: the FMI 2.0 Co-Simulation FMU around the two, made for one problem spec,
//!   the only `unsafe` code of the workspace.
//!
//! ```
//! use std::sync::Arc;
//!
//! use controller_fmu::core::{Config, Controller};
//! use plant_model::{catalog, Design};
//!
//! let design = Arc::new(Design::new(catalog::get("ball-and-beam").unwrap()).unwrap());
//! let mut controller = Controller::new(design, Config::new("ball-and-beam"))?;
//! controller.begin_step(&[0.1, 0.0], 0.0)?; // ball position, beam angle
//! let output = controller.finish_step(Vec::new());
//! assert!(output.u[0].abs() <= 10.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod codec;
pub mod core;
pub mod fmi;
pub mod transport;
