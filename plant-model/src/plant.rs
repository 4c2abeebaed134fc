//! Simulation of the true plant: `x+ = A_p x + B_p (sat(u) + d)`, `y = C x + v`.
//!
//! A plant with nonlinear dynamics (the spec's `dynamics`, or those of its `plant`
//! section) is integrated instead, with the spec's method at
//! [`PLANT_REFINEMENT`] times its sub-steps per sample, the input held over the
//! sample: `x+ = F_fine(x, sat(u) + d)`.
//!
//! The true plant may differ from the controller's model (the spec's `plant`
//! override), the actuator saturates at the spec's input bounds, and measurement noise
//! `v` and an input disturbance `d` are optional. All randomness comes from a ChaCha
//! generator seeded by [`PlantConfig::seed`], so a run is reproducible on any platform.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use std::sync::Arc;

use crate::dynamics::Dynamics;
use crate::spec::ProblemSpec;

/// How many times finer than the controller's model the true plant integrates a
/// nonlinear spec: the spec's sub-steps times this per sample. With RK4 the plant's
/// own integration error is then `10^4` times smaller than the model's, so what the
/// evaluation shows is the physics, not the integrator.
pub const PLANT_REFINEMENT: u32 = 10;

/// How the simulated plant departs from the ideal model.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    /// Initial state.
    pub x0: Vec<f64>,
    /// Standard deviation of the measurement noise, one per output (empty: none).
    pub noise_std: Vec<f64>,
    /// Constant input disturbance added after saturation, one per input (empty: none).
    pub input_disturbance: Vec<f64>,
    /// Standard deviation of a white input disturbance, one per input (empty: none).
    pub input_noise_std: Vec<f64>,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl PlantConfig {
    /// A noiseless plant starting at `x0`.
    pub fn at(x0: Vec<f64>) -> Self {
        PlantConfig {
            x0,
            noise_std: Vec::new(),
            input_disturbance: Vec::new(),
            input_noise_std: Vec::new(),
            seed: 0,
        }
    }
}

/// Why a plant could not be built or stepped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A vector has the wrong length.
    #[error("{field} has {got} entries, expected {want}")]
    Dimension {
        /// Which vector.
        field: &'static str,
        /// Entries given.
        got: usize,
        /// Entries expected.
        want: usize,
    },
    /// A number is not finite or a deviation is negative.
    #[error("{field} must be finite (and standard deviations non-negative)")]
    Invalid {
        /// Which vector.
        field: &'static str,
    },
}

/// What happens between the controller and the physics, whatever the physics are: the
/// actuator's saturation at the spec's input bounds, the input disturbance (constant
/// and white) and the measurement noise, all drawn from one seeded generator.
///
/// [`Plant`] applies it around the spec's own model; a plant of another kind (the
/// harness's plant FMU) applies the same to its own physics, so the same seed gives the
/// same noise whatever the plant is.
#[derive(Debug, Clone)]
pub struct Disturbances {
    u_min: DVector<f64>,
    u_max: DVector<f64>,
    noise: Vec<Option<Normal<f64>>>,
    input_noise: Vec<Option<Normal<f64>>>,
    disturbance: DVector<f64>,
    rng: ChaCha8Rng,
}

impl Disturbances {
    /// The disturbances of `config` at the input bounds of `spec`.
    ///
    /// # Errors
    ///
    /// A vector of `config` with the wrong length or a non-finite entry.
    pub fn new(spec: &ProblemSpec, config: &PlantConfig) -> Result<Disturbances, PlantError> {
        let m = spec.inputs();
        check_len("input_disturbance", &config.input_disturbance, m, true)?;
        let disturbance = if config.input_disturbance.is_empty() {
            DVector::zeros(m)
        } else {
            DVector::from_column_slice(&config.input_disturbance)
        };
        Ok(Disturbances {
            u_min: spec.u_min.clone(),
            u_max: spec.u_max.clone(),
            noise: normals("noise_std", &config.noise_std, spec.outputs())?,
            input_noise: normals("input_noise_std", &config.input_noise_std, m)?,
            disturbance,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
        })
    }

    /// The input the actuator applies for command `u` (saturated; non-finite
    /// commands are treated as zero, as a real actuator would ignore them).
    pub fn actuate(&self, u: &DVector<f64>) -> DVector<f64> {
        DVector::from_fn(u.len(), |i, _| {
            let v = if u[i].is_finite() { u[i] } else { 0.0 };
            v.clamp(self.u_min[i], self.u_max[i])
        })
    }

    /// The input that reaches the physics for command `u`: saturated, plus the
    /// constant and the white input disturbance.
    ///
    /// # Errors
    ///
    /// `u` has the wrong length.
    pub fn applied(&mut self, u: &DVector<f64>) -> Result<DVector<f64>, PlantError> {
        if u.len() != self.u_min.len() {
            return Err(PlantError::Dimension {
                field: "u",
                got: u.len(),
                want: self.u_min.len(),
            });
        }
        let mut applied = self.actuate(u);
        applied += &self.disturbance;
        for (i, dist) in self.input_noise.iter().enumerate() {
            if let Some(d) = dist {
                applied[i] += d.sample(&mut self.rng);
            }
        }
        Ok(applied)
    }

    /// The measured outputs for the noiseless outputs `y`: `y + v`.
    pub fn measured(&mut self, mut y: DVector<f64>) -> DVector<f64> {
        for (i, dist) in self.noise.iter().enumerate() {
            if let Some(d) = dist {
                y[i] += d.sample(&mut self.rng);
            }
        }
        y
    }
}

/// A simulated plant: the spec's model (its `plant` override when present) with
/// [`Disturbances`].
#[derive(Debug, Clone)]
pub struct Plant {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    dynamics: Option<Arc<Dynamics>>,
    c: DMatrix<f64>,
    x: DVector<f64>,
    disturbances: Disturbances,
}

fn check_len(
    field: &'static str,
    v: &[f64],
    want: usize,
    allow_empty: bool,
) -> Result<(), PlantError> {
    if (allow_empty && v.is_empty()) || v.len() == want {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(PlantError::Invalid { field })
        }
    } else {
        Err(PlantError::Dimension {
            field,
            got: v.len(),
            want,
        })
    }
}

fn normals(
    field: &'static str,
    std: &[f64],
    len: usize,
) -> Result<Vec<Option<Normal<f64>>>, PlantError> {
    check_len(field, std, len, true)?;
    (0..len)
        .map(|i| match std.get(i) {
            None => Ok(None),
            Some(&0.0) => Ok(None),
            Some(&s) => Normal::new(0.0, s)
                .map(Some)
                .map_err(|_| PlantError::Invalid { field }),
        })
        .collect()
}

impl Plant {
    /// The true plant of `spec` (its `plant` override when present).
    ///
    /// # Errors
    ///
    /// A vector of `config` with the wrong length or a non-finite entry.
    pub fn new(spec: &ProblemSpec, config: &PlantConfig) -> Result<Plant, PlantError> {
        let (a, b) = spec.plant_model();
        check_len("x0", &config.x0, spec.states(), false)?;
        Ok(Plant {
            a: a.clone(),
            b: b.clone(),
            dynamics: spec.plant_dynamics().cloned(),
            c: spec.c.clone(),
            x: DVector::from_column_slice(&config.x0),
            disturbances: Disturbances::new(spec, config)?,
        })
    }

    /// The true state.
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }

    /// Overwrites the true state.
    pub fn set_state(&mut self, x: DVector<f64>) {
        self.x = x;
    }

    /// Measured outputs `C x + v`.
    pub fn measure(&mut self) -> DVector<f64> {
        let y = &self.c * &self.x;
        self.disturbances.measured(y)
    }

    /// The input the actuator applies for command `u` (see [`Disturbances::actuate`]).
    pub fn actuate(&self, u: &DVector<f64>) -> DVector<f64> {
        self.disturbances.actuate(u)
    }

    /// Advances one sample with command `u`; returns the input actually applied.
    ///
    /// # Errors
    ///
    /// `u` has the wrong length.
    pub fn step(&mut self, u: &DVector<f64>) -> Result<DVector<f64>, PlantError> {
        let applied = self.disturbances.applied(u)?;
        self.advance(&applied);
        Ok(applied)
    }

    /// Advances one sample with `applied` reaching the physics as it is: no
    /// saturation, no disturbance (what [`Plant::step`] does after them).
    ///
    /// # Panics
    ///
    /// `applied` has not one entry per input.
    pub fn advance(&mut self, applied: &DVector<f64>) {
        self.x = match &self.dynamics {
            Some(d) => {
                let steps = d.integrator().substeps * PLANT_REFINEMENT;
                DVector::from_vec(d.integrate::<f64>(
                    self.x.as_slice(),
                    applied.as_slice(),
                    d.dt(),
                    steps,
                ))
            }
            None => &self.a * &self.x + &self.b * applied,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catalog;

    #[test]
    fn saturates_and_uses_the_true_plant() {
        let spec = catalog::get("paper-example-model-error").unwrap();
        let mut plant = Plant::new(&spec, &PlantConfig::at(vec![1.0, 0.0])).unwrap();
        let applied = plant.step(&DVector::from_element(1, 100.0)).unwrap();
        assert_eq!(applied[0], 1.75);
        assert!((plant.state()[0] - (0.95 + 0.0248 * 1.75)).abs() < 1e-12);
    }

    #[test]
    fn noise_is_deterministic_per_seed() {
        let spec = catalog::get("ball-and-beam").unwrap();
        let cfg = PlantConfig {
            noise_std: vec![0.01, 0.01],
            seed: 7,
            ..PlantConfig::at(vec![0.0; 3])
        };
        let mut a = Plant::new(&spec, &cfg).unwrap();
        let mut b = Plant::new(&spec, &cfg).unwrap();
        let mut c = Plant::new(
            &spec,
            &PlantConfig {
                seed: 8,
                ..cfg.clone()
            },
        )
        .unwrap();
        let (ya, yb, yc) = (a.measure(), b.measure(), c.measure());
        assert_eq!(ya, yb);
        assert_ne!(ya, yc);
    }

    #[test]
    fn rejects_wrong_dimensions() {
        let spec = catalog::get("ball-and-beam").unwrap();
        let e = Plant::new(&spec, &PlantConfig::at(vec![0.0; 2])).unwrap_err();
        assert!(e.to_string().contains("x0"));
    }
}
