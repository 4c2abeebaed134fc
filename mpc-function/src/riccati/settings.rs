//! The settings of the Riccati interior-point solver ([`crate::riccati`]).

/// Settings of the Riccati interior-point solver.
#[derive(Debug, Clone, PartialEq)]
pub struct RiccatiSettings {
    /// Primal and dual residual tolerance (relative, see the module docs).
    pub tol: f64,
    /// Absolute tolerance on the complementarity `s'λ` (in the halved objective's units;
    /// the rows whose slack or multiplier is at the floor `1e-14` count as complementary,
    /// module docs, "Statuses").
    pub tol_gap: f64,
    /// Largest number of iterations; a solve that needs more is `failed`.
    pub max_iter: u32,
}

impl Default for RiccatiSettings {
    fn default() -> Self {
        Self {
            tol: 1e-9,
            tol_gap: 1e-9,
            max_iter: 50,
        }
    }
}

impl RiccatiSettings {
    /// Checks that the tolerances are positive and finite and `max_iter >= 1`.
    ///
    /// # Errors
    ///
    /// A message naming the offending setting.
    pub fn validate(&self) -> Result<(), String> {
        for (name, value) in [("tol", self.tol), ("tol_gap", self.tol_gap)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!("riccati setting {name} is {value}, expected > 0"));
            }
        }
        if self.max_iter == 0 {
            return Err("riccati setting max_iter is 0, expected >= 1".to_owned());
        }
        Ok(())
    }
}
