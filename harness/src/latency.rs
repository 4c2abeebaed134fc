//! Network latency models of a function node, in milliseconds.
//!
//! A [`LatencyModel`] is what a scenario file says; a [`LatencySampler`] is the model
//! made ready to draw from (a trace loaded into memory). Every draw takes the caller's
//! random generator, so that each purpose has its own stream (see [`crate::rng`]).
//!
//! | kind        | one draw (ms)                                                     |
//! |-------------|-------------------------------------------------------------------|
//! | `fixed`     | `ms`                                                              |
//! | `lognormal` | `offset_ms + exp(N(mu, sigma^2))`                                 |
//! | `bimodal`   | with probability `weight_low` the `low` lognormal, else `high`    |
//! | `trace`     | the next (or a random) round-trip time of a measured CSV trace    |
//!
//! The paper's distributions (Fig. 7) are `lognormal` with `offset_ms = 38, mu = 0.8,
//! sigma = 0.8` (A, "Lambda-like") and `offset_ms = 14, mu = 4, sigma = 0.5` (B, "bad
//! network"). The paper took A as the *upper* mode of a bimodal distribution measured on
//! Amazon Lambda and drew the lower mode in gray between 30 and 37 ms without giving
//! its parameters; [`LatencyModel::lambda_bimodal`] fills it with `30 + LN(0.8, 0.5)`
//! (median 32.2 ms, 95% below 35.0 ms, so it lies where the gray bars are) and equal
//! weights, the simplest choice the figure does not contradict.

use std::path::{Path, PathBuf};

use rand::Rng;
use rand_distr::{Distribution, LogNormal};
use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, Normal};

/// One `offset_ms + exp(N(mu, sigma^2))` component.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lognormal {
    /// Constant part, ms.
    pub offset_ms: f64,
    /// Mean of the underlying normal (of ln ms).
    pub mu: f64,
    /// Standard deviation of the underlying normal.
    pub sigma: f64,
}

impl Lognormal {
    /// The paper's distribution A (Fig. 7-A): 38 + LN(0.8, 0.8).
    pub const PAPER_A: Lognormal = Lognormal {
        offset_ms: 38.0,
        mu: 0.8,
        sigma: 0.8,
    };
    /// The paper's distribution B (Fig. 7-B): 14 + LN(4, 0.5).
    pub const PAPER_B: Lognormal = Lognormal {
        offset_ms: 14.0,
        mu: 4.0,
        sigma: 0.5,
    };
    /// The lower Lambda mode this harness assumes (see the module docs).
    pub const LAMBDA_LOW: Lognormal = Lognormal {
        offset_ms: 30.0,
        mu: 0.8,
        sigma: 0.5,
    };

    /// `30 + LN(0.8, 0.5)`.
    pub fn short(&self) -> String {
        use crate::text::short;
        format!(
            "{} + LN({}, {})",
            short(self.offset_ms),
            short(self.mu),
            short(self.sigma)
        )
    }

    /// `38 + exp(N(0.8, 0.8^2)) ms`.
    pub fn describe(&self) -> String {
        use crate::text::short;
        format!(
            "{} + exp(N({}, {}^2)) ms",
            short(self.offset_ms),
            short(self.mu),
            short(self.sigma)
        )
    }

    fn check(&self, what: &str) -> Result<(), LatencyError> {
        if !(self.offset_ms.is_finite() && self.offset_ms >= 0.0) {
            return Err(LatencyError::Invalid(format!(
                "{what}offset_ms must be a finite number >= 0, got {}",
                self.offset_ms
            )));
        }
        if !self.mu.is_finite() || self.mu.abs() > 20.0 {
            return Err(LatencyError::Invalid(format!(
                "{what}mu must be finite and at most 20 in magnitude, got {}",
                self.mu
            )));
        }
        if !(self.sigma.is_finite() && self.sigma >= 0.0 && self.sigma <= 10.0) {
            return Err(LatencyError::Invalid(format!(
                "{what}sigma must be in [0, 10], got {}",
                self.sigma
            )));
        }
        Ok(())
    }

    /// P(draw <= ms).
    pub fn cdf(&self, ms: f64) -> f64 {
        let x = ms - self.offset_ms;
        if x <= 0.0 {
            return 0.0;
        }
        if self.sigma == 0.0 {
            return if x.ln() >= self.mu { 1.0 } else { 0.0 };
        }
        Normal::standard().cdf((x.ln() - self.mu) / self.sigma)
    }

    /// The `q` quantile.
    pub fn quantile(&self, q: f64) -> f64 {
        self.offset_ms + (self.mu + self.sigma * Normal::standard().inverse_cdf(q)).exp()
    }

    fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        if self.sigma == 0.0 {
            return self.offset_ms + self.mu.exp();
        }
        // Checked finite and in range in `check`, so construction cannot fail.
        let dist = LogNormal::new(self.mu, self.sigma)
            .unwrap_or_else(|_| LogNormal::new(0.0, 1.0).expect("standard lognormal is valid"));
        self.offset_ms + dist.sample(rng)
    }
}

/// In which order a trace's round-trip times are replayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TraceOrder {
    /// In file order, wrapping around at the end (reproduces the measured sequence,
    /// bursts included).
    #[default]
    Sequential,
    /// Uniformly at random with replacement (the empirical distribution).
    Random,
}

/// A latency model as written in a scenario file (`kind = "..."`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum LatencyModel {
    /// Always the same delay.
    Fixed {
        /// Delay, ms.
        ms: f64,
    },
    /// `offset_ms + exp(N(mu, sigma^2))`.
    Lognormal(Lognormal),
    /// A mixture of two lognormal components (Lambda-like: warm and fast paths).
    Bimodal {
        /// Probability of the `low` component.
        weight_low: f64,
        /// The lower mode.
        low: Lognormal,
        /// The upper mode.
        high: Lognormal,
    },
    /// Replay of a measured trace: a CSV file with a header, one round trip per row
    /// (as written by `harness probe`).
    Trace {
        /// CSV file; a relative path is taken relative to the scenario file.
        file: PathBuf,
        /// Column with the delays in ms (default `rtt_ms`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        column: Option<String>,
        /// Replay order (default sequential).
        #[serde(default)]
        order: TraceOrder,
    },
}

impl LatencyModel {
    /// No delay at all.
    pub const ZERO: LatencyModel = LatencyModel::Fixed { ms: 0.0 };

    /// The Lambda-like bimodal default (see the module docs): the paper's A as the
    /// upper mode, `30 + LN(0.8, 0.5)` as the lower, equal weights.
    pub fn lambda_bimodal() -> LatencyModel {
        LatencyModel::Bimodal {
            weight_low: 0.5,
            low: Lognormal::LAMBDA_LOW,
            high: Lognormal::PAPER_A,
        }
    }

    /// For titles and reports: `40 ms`, `14 + exp(N(4, 0.5^2)) ms`, `0.5 x 30 + LN(0.8,
    /// 0.5) + 0.5 x 38 + LN(0.8, 0.8) ms`, `trace trace.csv`.
    pub fn describe(&self) -> String {
        use crate::text::short;
        match self {
            LatencyModel::Fixed { ms } => format!("{} ms", short(*ms)),
            LatencyModel::Lognormal(c) => c.describe(),
            LatencyModel::Bimodal {
                weight_low,
                low,
                high,
            } => format!(
                "{} x {} + {} x {} ms",
                short(*weight_low),
                low.short(),
                short(1.0 - weight_low),
                high.short()
            ),
            LatencyModel::Trace { file, .. } => format!("trace {}", file.display()),
        }
    }

    /// Checks the parameters and loads a trace (relative to `base_dir`).
    pub fn sampler(&self, base_dir: &Path) -> Result<LatencySampler, LatencyError> {
        let kind = match self {
            LatencyModel::Fixed { ms } => {
                if !(ms.is_finite() && *ms >= 0.0) {
                    return Err(LatencyError::Invalid(format!(
                        "fixed latency ms must be a finite number >= 0, got {ms}"
                    )));
                }
                SamplerKind::Fixed(*ms)
            }
            LatencyModel::Lognormal(c) => {
                c.check("lognormal ")?;
                SamplerKind::Lognormal(*c)
            }
            LatencyModel::Bimodal {
                weight_low,
                low,
                high,
            } => {
                if !(weight_low.is_finite() && (0.0..=1.0).contains(weight_low)) {
                    return Err(LatencyError::Invalid(format!(
                        "bimodal weight_low must be in [0, 1], got {weight_low}"
                    )));
                }
                low.check("bimodal low.")?;
                high.check("bimodal high.")?;
                SamplerKind::Bimodal(*weight_low, *low, *high)
            }
            LatencyModel::Trace {
                file,
                column,
                order,
            } => {
                let path = if file.is_absolute() {
                    file.clone()
                } else {
                    base_dir.join(file)
                };
                let column = column.as_deref().unwrap_or(crate::trace::RTT_COLUMN);
                let values = crate::trace::read_column(&path, column)?;
                SamplerKind::Trace {
                    values,
                    order: *order,
                    next: 0,
                }
            }
        };
        Ok(LatencySampler { kind })
    }
}

/// Why a latency model cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LatencyError {
    /// A parameter out of range.
    #[error("latency: {0}")]
    Invalid(String),
    /// The trace file could not be used.
    #[error(transparent)]
    Trace(#[from] crate::trace::TraceError),
}

#[derive(Debug, Clone)]
enum SamplerKind {
    Fixed(f64),
    Lognormal(Lognormal),
    Bimodal(f64, Lognormal, Lognormal),
    Trace {
        values: Vec<f64>,
        order: TraceOrder,
        next: usize,
    },
}

/// A checked latency model, ready to draw from.
#[derive(Debug, Clone)]
pub struct LatencySampler {
    kind: SamplerKind,
}

impl LatencySampler {
    /// One delay in ms (finite and >= 0).
    pub fn sample<R: Rng + ?Sized>(&mut self, rng: &mut R) -> f64 {
        match &mut self.kind {
            SamplerKind::Fixed(ms) => *ms,
            SamplerKind::Lognormal(c) => c.sample(rng),
            SamplerKind::Bimodal(w, low, high) => {
                // Always draw the selector and the component so the stream advances the
                // same way whichever component is chosen.
                let pick_low = rng.random::<f64>() < *w;
                if pick_low {
                    low.sample(rng)
                } else {
                    high.sample(rng)
                }
            }
            SamplerKind::Trace {
                values,
                order,
                next,
            } => match order {
                TraceOrder::Sequential => {
                    let v = values[*next % values.len()];
                    *next = (*next + 1) % values.len();
                    v
                }
                TraceOrder::Random => values[rng.random_range(0..values.len())],
            },
        }
    }

    /// P(draw <= ms) of the model (the empirical distribution for a trace).
    pub fn cdf(&self, ms: f64) -> f64 {
        match &self.kind {
            SamplerKind::Fixed(v) => {
                if ms >= *v {
                    1.0
                } else {
                    0.0
                }
            }
            SamplerKind::Lognormal(c) => c.cdf(ms),
            SamplerKind::Bimodal(w, low, high) => w * low.cdf(ms) + (1.0 - w) * high.cdf(ms),
            SamplerKind::Trace { values, .. } => {
                values.iter().filter(|&&v| v <= ms).count() as f64 / values.len() as f64
            }
        }
    }

    /// The `q` quantile of the model (by bisection on [`Self::cdf`] where there is no
    /// closed form), for `q` in (0, 1).
    pub fn quantile(&self, q: f64) -> f64 {
        match &self.kind {
            SamplerKind::Fixed(v) => *v,
            SamplerKind::Lognormal(c) => c.quantile(q),
            SamplerKind::Bimodal(_, low, high) => {
                let mut lo = low.offset_ms.min(high.offset_ms);
                let mut hi = low.quantile(q.max(0.5)).max(high.quantile(q.max(0.5))) + 1.0;
                while self.cdf(hi) < q {
                    hi = 2.0 * hi + 1.0;
                }
                for _ in 0..200 {
                    let mid = 0.5 * (lo + hi);
                    if self.cdf(mid) < q {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                0.5 * (lo + hi)
            }
            SamplerKind::Trace { values, .. } => {
                let mut sorted = values.clone();
                sorted.sort_by(f64::total_cmp);
                crate::stats::quantile_sorted(&sorted, q)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::quantile_sorted;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const SAMPLES: usize = 100_000;
    const QUANTILES: [f64; 7] = [0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99];

    /// Draws 100k samples and compares empirical and model quantiles.
    ///
    /// The tolerance is in probability, where it means the same for every quantile:
    /// the empirical q-quantile must lie between the model's (q - 0.006)- and
    /// (q + 0.006)-quantiles, and the empirical CDF at the model's q-quantile within
    /// 0.006 of q. The standard error at n = 100k is at most 0.0016, so 0.006 is
    /// nearly four of them.
    fn check_quantiles(model: &LatencyModel, seed: u64) {
        const TOL: f64 = 0.006;
        let mut sampler = model.sampler(Path::new(".")).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut draws: Vec<f64> = (0..SAMPLES).map(|_| sampler.sample(&mut rng)).collect();
        assert!(draws.iter().all(|d| d.is_finite() && *d >= 0.0));
        draws.sort_by(f64::total_cmp);
        for q in QUANTILES {
            let model_q = sampler.quantile(q);
            let below = draws.partition_point(|&d| d <= model_q) as f64 / SAMPLES as f64;
            assert!(
                (below - q).abs() < TOL,
                "{model:?}: q = {q}: model quantile {model_q:.3} ms has empirical CDF {below:.4}"
            );
            let emp = quantile_sorted(&draws, q);
            let (lo, hi) = (sampler.quantile(q - TOL), sampler.quantile(q + TOL));
            assert!(
                lo <= emp && emp <= hi,
                "{model:?}: q = {q}: empirical {emp:.3} ms outside [{lo:.3}, {hi:.3}]"
            );
        }
    }

    #[test]
    fn paper_a_matches_its_distribution() {
        check_quantiles(&LatencyModel::Lognormal(Lognormal::PAPER_A), 11);
    }

    #[test]
    fn paper_b_matches_its_distribution() {
        check_quantiles(&LatencyModel::Lognormal(Lognormal::PAPER_B), 12);
    }

    #[test]
    fn bimodal_matches_its_mixture() {
        check_quantiles(&LatencyModel::lambda_bimodal(), 13);
        check_quantiles(
            &LatencyModel::Bimodal {
                weight_low: 0.8,
                low: Lognormal::LAMBDA_LOW,
                high: Lognormal::PAPER_B,
            },
            14,
        );
    }

    #[test]
    fn paper_b_loses_most_invocations_before_execution() {
        // The paper: "all delays above 50 ms (more than 76 percent in this set)".
        let s = LatencyModel::Lognormal(Lognormal::PAPER_B)
            .sampler(Path::new("."))
            .unwrap();
        let above = 1.0 - s.cdf(50.0);
        assert!(above > 0.76 && above < 0.85, "{above}");
        // And A arrives within the period but for its tail (about 1.8%).
        let a = LatencyModel::Lognormal(Lognormal::PAPER_A)
            .sampler(Path::new("."))
            .unwrap();
        let late = 1.0 - a.cdf(50.0);
        assert!(late > 0.01 && late < 0.03, "{late}");
    }

    #[test]
    fn fixed_is_fixed_and_bad_parameters_are_rejected() {
        let mut s = LatencyModel::Fixed { ms: 40.0 }
            .sampler(Path::new("."))
            .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert!((0..100).all(|_| s.sample(&mut rng) == 40.0));
        for bad in [
            LatencyModel::Fixed { ms: -1.0 },
            LatencyModel::Fixed { ms: f64::NAN },
            LatencyModel::Lognormal(Lognormal {
                offset_ms: 1.0,
                mu: 0.0,
                sigma: -0.5,
            }),
            LatencyModel::Bimodal {
                weight_low: 1.5,
                low: Lognormal::PAPER_A,
                high: Lognormal::PAPER_B,
            },
        ] {
            let e = bad.sampler(Path::new(".")).unwrap_err();
            assert!(e.to_string().starts_with("latency:"), "{e}");
        }
    }

    proptest::proptest! {
        #[test]
        fn draws_are_finite_and_above_the_offset(
            offset in 0.0..100.0f64, mu in -2.0..5.0f64, sigma in 0.0..2.0f64, seed in 0u64..1000,
        ) {
            let model = LatencyModel::Lognormal(Lognormal { offset_ms: offset, mu, sigma });
            let mut s = model.sampler(Path::new(".")).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..200 {
                let d = s.sample(&mut rng);
                proptest::prop_assert!(d.is_finite() && d >= offset);
            }
            // Quantiles are increasing and invert the CDF.
            let mut last = f64::NEG_INFINITY;
            for q in [0.01, 0.1, 0.5, 0.9, 0.99] {
                let x = s.quantile(q);
                proptest::prop_assert!(x >= last);
                last = x;
                if sigma > 0.0 {
                    proptest::prop_assert!((s.cdf(x) - q).abs() < 1e-9);
                }
            }
        }

        #[test]
        fn bimodal_quantile_inverts_its_cdf(w in 0.05..0.95f64, q in 0.01..0.99f64) {
            let s = LatencyModel::Bimodal { weight_low: w, low: Lognormal::LAMBDA_LOW, high: Lognormal::PAPER_B }
                .sampler(Path::new("."))
                .unwrap();
            proptest::prop_assert!((s.cdf(s.quantile(q)) - q).abs() < 1e-9);
        }
    }

    #[test]
    fn scenario_syntax_parses() {
        #[derive(Deserialize)]
        struct Wrap {
            latency: LatencyModel,
        }
        let w: Wrap = toml::from_str(
            "latency = { kind = \"lognormal\", offset_ms = 14, mu = 4, sigma = 0.5 }",
        )
        .unwrap();
        assert_eq!(w.latency, LatencyModel::Lognormal(Lognormal::PAPER_B));
        let w: Wrap = toml::from_str(
            "[latency]\nkind = \"bimodal\"\nweight_low = 0.5\nlow = { offset_ms = 30, mu = 0.8, sigma = 0.5 }\nhigh = { offset_ms = 38, mu = 0.8, sigma = 0.8 }",
        )
        .unwrap();
        assert_eq!(w.latency, LatencyModel::lambda_bimodal());
        assert!(toml::from_str::<Wrap>("latency = { kind = \"gaussian\", ms = 1 }").is_err());
    }
}
