//! The true plant of a run: the spec's model ([`Plant`]) or a plant FMU
//! ([`FmuPlant`]), with the same noise and disturbances either way.

use nalgebra::DVector;
use plant_model::{Plant, PlantConfig};

use super::prepared::Prepared;
use crate::plant_fmu::FmuPlant;

/// The true plant of one run.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)] // one per run, never moved in a loop
pub(super) enum TruePlant {
    /// The spec's model (its `plant` override when present).
    Model(Plant),
    /// A plant FMU.
    Fmu(FmuPlant),
}

impl TruePlant {
    /// The plant of `prepared` at `config`'s initial state, noise and disturbances.
    pub(super) fn start(prepared: &Prepared, config: &PlantConfig) -> Result<TruePlant, String> {
        match &prepared.plant_fmu {
            Some(fmu) => FmuPlant::start(fmu, &prepared.plant, config)
                .map(TruePlant::Fmu)
                .map_err(|e| e.to_string()),
            None => Plant::new(&prepared.plant, config)
                .map(TruePlant::Model)
                .map_err(|e| e.to_string()),
        }
    }

    /// The true state (a plant FMU without state variables: its outputs).
    pub(super) fn state(&self) -> &DVector<f64> {
        match self {
            TruePlant::Model(p) => p.state(),
            TruePlant::Fmu(p) => p.state(),
        }
    }

    /// The measured outputs.
    pub(super) fn measure(&mut self) -> Result<DVector<f64>, String> {
        match self {
            TruePlant::Model(p) => Ok(p.measure()),
            TruePlant::Fmu(p) => p.measure().map_err(|e| e.to_string()),
        }
    }

    /// Advances one sample with command `u`.
    pub(super) fn step(&mut self, u: &DVector<f64>) -> Result<(), String> {
        match self {
            TruePlant::Model(p) => p.step(u).map(drop).map_err(|e| e.to_string()),
            TruePlant::Fmu(p) => p.step(u).map(drop).map_err(|e| e.to_string()),
        }
    }
}
