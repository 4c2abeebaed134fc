//! The state observer: identity when every state is measured, otherwise a
//! steady-state Kalman filter in predictor-corrector form.
//!
//! With `y = C x + v` and the prediction `x_{k|k-1} = A x_{k-1} + B u_{k-1}`, the
//! corrector is `x_k = x_{k|k-1} + L (y_k - C x_{k|k-1})`, where
//! `L = P C' (C P C' + V)^{-1}` and `P` (the a-priori covariance) solves the dual DARE
//! of `(A', C')` with weights `W` (process) and `V` (measurement) of [`ObserverConfig`].
//! The first estimate
//! is `C^+ y_0` (pseudo-inverse): the measured part exactly, the rest zero.
//!
//! For a spec with nonlinear `dynamics` the controller predicts with the nonlinear
//! model, `x_{k|k-1} = F(x_{k-1}, u_{k-1})` (one sample of the spec's integrator), and
//! corrects with the gain `L` of the linearization at the operating point: a
//! constant-gain extended Kalman filter. The outputs are linear (`y = C x`), so the
//! correction itself is exact; only the covariance is not propagated along the
//! trajectory, which keeps the observer's cost and its error dynamics those of the
//! linear design.

use nalgebra::{DMatrix, DVector};
use plant_model::{ProblemSpec, linalg};

use super::config::{ConfigError, ObserverConfig};

/// A state estimator for one problem.
#[derive(Debug, Clone)]
pub(crate) enum Observer {
    /// `C = I`: the measurement is the state.
    Identity,
    /// Steady-state Kalman predictor-corrector.
    Kalman {
        c: DMatrix<f64>,
        /// Corrector gain `L` (n x p).
        l: DMatrix<f64>,
        /// `C^+` (n x p), for the first estimate.
        c_pinv: DMatrix<f64>,
    },
}

impl Observer {
    /// The observer for `(A, C)`; identity when `C` is the n x n identity.
    pub(crate) fn new(spec: &ProblemSpec, noise: &ObserverConfig) -> Result<Self, ConfigError> {
        Self::with_output_matrix(spec, &spec.c, noise)
    }

    /// As [`Observer::new`] with another output matrix (for tests).
    fn with_output_matrix(
        spec: &ProblemSpec,
        c: &DMatrix<f64>,
        noise: &ObserverConfig,
    ) -> Result<Self, ConfigError> {
        let a = &spec.a;
        let n = a.nrows();
        if c.nrows() == n && c.ncols() == n && *c == DMatrix::<f64>::identity(n, n) {
            return Ok(Self::Identity);
        }
        let range = DVector::from_fn(n, |i, _| {
            let r = spec.x_max[i] - spec.x_min[i];
            if r.is_finite() && r > 0.0 { r } else { 2.0 }
        });
        let out_range = c.abs() * &range;
        let w = DMatrix::from_diagonal(&range.map(|r| (noise.process_std_frac * r).powi(2)));
        let v = DMatrix::from_diagonal(
            &out_range.map(|r| (noise.measurement_std_frac * r.max(f64::MIN_POSITIVE)).powi(2)),
        );
        let dual = linalg::dare(&a.transpose(), &c.transpose(), &w, &v).map_err(|err| {
            ConfigError::Observer(format!(
                "no steady-state Kalman filter for the measured outputs C ({err}); \
                 is every unstable mode of A observable from C?"
            ))
        })?;
        let cov = dual.p;
        let innovation = c * &cov * c.transpose() + &v;
        let inv = innovation
            .try_inverse()
            .ok_or_else(|| ConfigError::Observer("C P C' + V is singular".to_owned()))?;
        let l = &cov * c.transpose() * inv;
        let c_pinv = c
            .clone()
            .pseudo_inverse(1e-12)
            .map_err(|err| ConfigError::Observer(format!("no pseudo-inverse of C: {err}")))?;
        if l.iter().chain(c_pinv.iter()).any(|x| !x.is_finite()) {
            return Err(ConfigError::Observer(
                "the observer gain is not finite".to_owned(),
            ));
        }
        Ok(Self::Kalman {
            c: c.clone(),
            l,
            c_pinv,
        })
    }

    /// The first estimate, from the first measurement alone.
    pub(crate) fn initial(&self, y: &DVector<f64>) -> DVector<f64> {
        match self {
            Self::Identity => y.clone(),
            Self::Kalman { c_pinv, .. } => c_pinv * y,
        }
    }

    /// The corrected estimate `x_k` from the prediction `x_{k|k-1}` and `y_k`.
    pub(crate) fn correct(&self, prior: &DVector<f64>, y: &DVector<f64>) -> DVector<f64> {
        match self {
            Self::Identity => y.clone(),
            Self::Kalman { c, l, .. } => prior + l * (y - c * prior),
        }
    }

    /// Spectral radius of the estimation error dynamics `(I - L C) A` (0 for identity).
    pub(crate) fn error_spectral_radius(&self, a: &DMatrix<f64>) -> f64 {
        match self {
            Self::Identity => 0.0,
            Self::Kalman { c, l, .. } => {
                let n = a.nrows();
                linalg::spectral_radius(&((DMatrix::<f64>::identity(n, n) - l * c) * a))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant_model::catalog;

    #[test]
    fn identity_when_all_states_are_measured() {
        let spec = catalog::get("paper-example").unwrap();
        let obs = Observer::new(&spec, &ObserverConfig::default()).unwrap();
        assert!(matches!(obs, Observer::Identity));
        let y = DVector::from_column_slice(&[1.0, -2.0]);
        assert_eq!(obs.correct(&DVector::zeros(2), &y), y);
    }

    #[test]
    fn ball_and_beam_error_dynamics_are_stable() {
        let spec = catalog::get("ball-and-beam").unwrap();
        let obs = Observer::new(&spec, &ObserverConfig::default()).unwrap();
        let rho = obs.error_spectral_radius(&spec.a);
        assert!(rho < 0.5, "spectral radius {rho}");
        // The first estimate takes the measured states as they are.
        let x0 = obs.initial(&DVector::from_column_slice(&[0.3, 0.1]));
        assert!((x0[0] - 0.3).abs() < 1e-12 && x0[1].abs() < 1e-12 && (x0[2] - 0.1).abs() < 1e-12);
    }

    #[test]
    fn unobservable_unstable_mode_is_rejected() {
        // Measuring only the beam angle leaves the ball position (an integrator) unseen.
        let spec = catalog::get("ball-and-beam").unwrap();
        let c = DMatrix::from_row_slice(1, 3, &[0.0, 0.0, 1.0]);
        let err = Observer::with_output_matrix(&spec, &c, &ObserverConfig::default()).unwrap_err();
        assert!(err.to_string().starts_with("observer: "), "{err}");
    }
}
