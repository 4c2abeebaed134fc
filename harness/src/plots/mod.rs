//! Figures, each written as SVG and PNG with plotters. Text is drawn with DejaVu Sans
//! embedded in the binary (the `dejavu` crate), so a machine without fonts renders the
//! same PNGs.
//!
//! * [`frame`]: what every figure shares ([`Figure`], [`render`], fonts, colors).
//! * [`time`]: Fig. 5 (the ball position against time, per panel).
//! * [`boxes`]: Fig. 6 (execution times per horizon).
//! * [`histogram`]: Fig. 7 (latency histograms).
//! * [`phase`]: the section IV.E example's phase planes.
//! * [`sweep`]: the figures of `harness sweep`.
//!
//! Which runs each figure of `harness paper` draws is [`crate::figures`].

pub mod boxes;
pub mod frame;
pub mod histogram;
pub mod phase;
pub mod sweep;
pub mod time;

pub use boxes::Fig6;
pub use frame::{Figure, PlotError, color, render};
pub use histogram::{Fig7, Histogram};
pub use phase::{PhasePlane, PlotPath};
pub use sweep::{Distribution, SeedSweepPlot, SweepPlot, SweepSeries};
pub use time::{Fig5, TimeLine, TimePanel};
