//! Small descriptive statistics: quantiles, mean, confidence intervals, box-plot
//! summaries, histograms and their bins. Sums run in input order, so results are reproducible.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

/// The `q` quantile of sorted data by linear interpolation between order statistics
/// (type 7 of Hyndman and Fan, the default of R and NumPy). `NaN` for no data.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

/// Arithmetic mean; `NaN` for no data.
pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        f64::NAN
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

/// Sample standard deviation (n - 1); 0 for fewer than two values.
pub fn std_dev(xs: &[f64]) -> f64 {
    if xs.len() < 2 {
        return 0.0;
    }
    let m = mean(xs);
    (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt()
}

/// Two-sided 97.5% quantile of Student's t with `dof` degrees of freedom (`NaN` for
/// none).
fn t_975(dof: usize) -> f64 {
    StudentsT::new(0.0, 1.0, dof as f64).map_or(f64::NAN, |t| t.inverse_cdf(0.975))
}

/// Mean and the half-width of its 95% confidence interval (Student's t).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanCi {
    /// Sample mean.
    pub mean: f64,
    /// Half-width of the 95% interval (0 for a single value).
    pub ci95: f64,
    /// Number of values.
    pub n: usize,
}

/// Mean with a 95% confidence interval.
pub fn mean_ci(xs: &[f64]) -> MeanCi {
    let n = xs.len();
    let ci95 = if n < 2 {
        0.0
    } else {
        t_975(n - 1) * std_dev(xs) / (n as f64).sqrt()
    };
    MeanCi {
        mean: mean(xs),
        ci95,
        n,
    }
}

/// The five numbers of a box plot with 1.5 IQR whiskers (outliers excluded, as in the
/// paper's Fig. 6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoxSummary {
    /// Lowest value within 1.5 IQR below the first quartile.
    pub whisker_low: f64,
    /// First quartile.
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// Third quartile.
    pub q3: f64,
    /// Highest value within 1.5 IQR above the third quartile.
    pub whisker_high: f64,
    /// Largest value, outliers included.
    pub max: f64,
    /// Number of values.
    pub n: usize,
}

/// Box-plot summary; `None` for no data.
pub fn box_summary(xs: &[f64]) -> Option<BoxSummary> {
    if xs.is_empty() {
        return None;
    }
    let mut s = xs.to_vec();
    s.sort_by(f64::total_cmp);
    let q1 = quantile_sorted(&s, 0.25);
    let q3 = quantile_sorted(&s, 0.75);
    let iqr = q3 - q1;
    let lo_fence = q1 - 1.5 * iqr;
    let hi_fence = q3 + 1.5 * iqr;
    let whisker_low = s.iter().copied().find(|&x| x >= lo_fence).unwrap_or(q1);
    let whisker_high = s
        .iter()
        .rev()
        .copied()
        .find(|&x| x <= hi_fence)
        .unwrap_or(q3);
    Some(BoxSummary {
        whisker_low,
        q1,
        median: quantile_sorted(&s, 0.5),
        q3,
        whisker_high,
        max: s[s.len() - 1],
        n: s.len(),
    })
}

/// Fractions of `xs` in bins of `width` starting at `start` (values outside are
/// counted in no bin but in the total).
pub fn histogram(xs: &[f64], start: f64, width: f64, bins: usize) -> Vec<f64> {
    let mut counts = vec![0usize; bins];
    for &x in xs {
        let i = ((x - start) / width).floor();
        if i >= 0.0 && (i as usize) < bins {
            counts[i as usize] += 1;
        }
    }
    let total = xs.len().max(1) as f64;
    counts.into_iter().map(|c| c as f64 / total).collect()
}

/// Bins of a histogram of `values`: `(start, width, count)`, about the square root of
/// their number (5 to 30), spanning them all; one bin around a constant.
pub fn bins(values: &[f64]) -> (f64, f64, usize) {
    let (lo, hi) = values
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0, 1);
    }
    if hi - lo <= 1e-12 * lo.abs().max(1.0) {
        let width = (lo.abs() * 0.1).max(1.0);
        return (lo - width / 2.0, width, 1);
    }
    let count = ((values.len() as f64).sqrt().ceil() as usize).clamp(5, 30);
    // A little wider than the span, so that the largest value falls in the last bin.
    let width = (hi - lo) / count as f64 * (1.0 + 1e-9);
    (lo, width, count)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate() {
        let s = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile_sorted(&s, 0.0), 1.0);
        assert_eq!(quantile_sorted(&s, 1.0), 4.0);
        assert!((quantile_sorted(&s, 0.5) - 2.5).abs() < 1e-12);
        assert!(quantile_sorted(&[], 0.5).is_nan());
    }

    #[test]
    fn ci_of_known_sample() {
        let xs = [1.0, 2.0, 3.0, 4.0, 5.0];
        let m = mean_ci(&xs);
        assert_eq!(m.mean, 3.0);
        // s = sqrt(2.5), t(4) = 2.7764451 (to 7 decimals in the usual tables)
        assert!((m.ci95 - 2.776_445_1 * 2.5_f64.sqrt() / 5.0_f64.sqrt()).abs() < 1e-7);
        assert!((t_975(1) - 12.706_204_7).abs() < 1e-6);
        assert!((t_975(31) - 2.039_513_4).abs() < 1e-6);
        assert!((t_975(1000) - 1.962_339_1).abs() < 1e-6);
        assert!(t_975(0).is_nan());
    }

    #[test]
    fn box_excludes_outliers() {
        let mut xs: Vec<f64> = (0..100).map(f64::from).collect();
        xs.push(1000.0);
        let b = box_summary(&xs).unwrap();
        assert_eq!(b.max, 1000.0);
        assert!(b.whisker_high < 200.0);
        assert!(b.q1 < b.median && b.median < b.q3);
    }

    #[test]
    fn histogram_fractions() {
        let h = histogram(&[0.5, 1.5, 1.6, 9.0], 0.0, 1.0, 3);
        assert_eq!(h, vec![0.25, 0.5, 0.0]);
    }

    #[test]
    fn bins_span_every_value() {
        let values: Vec<f64> = (0..100).map(|i| f64::from(i) * 0.37 - 4.0).collect();
        let (start, width, count) = bins(&values);
        assert_eq!(count, 10);
        let counts = histogram(&values, start, width, count);
        assert!(
            (counts.iter().sum::<f64>() - 1.0).abs() < 1e-12,
            "{counts:?}"
        );
        let (start, width, count) = bins(&[3.0; 20]);
        assert_eq!(count, 1);
        assert_eq!(histogram(&[3.0; 20], start, width, count), [1.0]);
        assert_eq!(bins(&[]).2, 1);
    }
}
