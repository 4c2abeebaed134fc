//! Numbers and lists as text, the same in every file, figure and report: fixed
//! decimals for data ([`num`]), the shortest exact form for facts ([`short`]).

/// `x` with `decimals` decimals; negative zero written as zero.
pub fn num(x: f64, decimals: usize) -> String {
    let s = format!("{x:.decimals$}");
    if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
        s[1..].to_string()
    } else {
        s
    }
}

/// `x` as short as it reads exactly, after rounding to nine decimals: `0.55`, `20`
/// (for 1 / 0.05), `-0.52`. For facts in titles and the report.
pub fn short(x: f64) -> String {
    let r = (x * 1e9).round() / 1e9;
    if r == 0.0 { "0".into() } else { format!("{r}") }
}

/// `x` with at least one decimal: `4.0`, `0.5`, `0.25` (times in seconds).
pub fn decimal(x: f64) -> String {
    let s = short(x);
    if s.contains('.') || s.contains('e') || !x.is_finite() {
        s
    } else {
        format!("{s}.0")
    }
}

/// `n` things, singular for one: `1 input`, `3 inputs`, `0 states` (`noun` the
/// singular, the plural with an `s`).
pub fn count(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

/// A point of the state plane: `(3.0, 0.15)`.
pub fn point(p: [f64; 2]) -> String {
    format!("({:?}, {:?})", p[0], p[1])
}

/// `+-0.55` for a symmetric interval, else `[-1, 2]`.
pub fn interval(lo: f64, hi: f64) -> String {
    if lo == -hi {
        format!("+-{}", short(hi))
    } else {
        format!("[{}, {}]", short(lo), short(hi))
    }
}

/// A horizon list as ranges: `6-22`, `3,5`, `6-10,15`.
pub fn horizons_text(horizons: &[u32]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < horizons.len() {
        let mut j = i;
        while j + 1 < horizons.len() && horizons[j + 1] == horizons[j] + 1 {
            j += 1;
        }
        parts.push(if j > i {
            format!("{}-{}", horizons[i], horizons[j])
        } else {
            horizons[i].to_string()
        });
        i = j + 1;
    }
    parts.join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_are_singular_for_one() {
        assert_eq!(count(1, "input"), "1 input");
        assert_eq!(count(3, "state"), "3 states");
        assert_eq!(count(0, "input"), "0 inputs");
    }

    #[test]
    fn numbers_are_fixed_and_unsigned_zero() {
        assert_eq!(num(-0.0, 3), "0.000");
        assert_eq!(num(-1e-12, 6), "0.000000");
        assert_eq!(num(-0.5, 2), "-0.50");
        assert_eq!(num(0.15000000000000002, 3), "0.150");
    }

    #[test]
    fn short_numbers_and_horizon_ranges() {
        assert_eq!(short(0.55), "0.55");
        assert_eq!(short(1.0 / 0.05), "20");
        assert_eq!(short(-0.0), "0");
        assert_eq!(short(100.0 * (0.05 + 0.05 + 0.05 + 0.05)), "20");
        assert_eq!(short(-0.52), "-0.52");
        assert_eq!(horizons_text(&(6..=22).collect::<Vec<u32>>()), "6-22");
        assert_eq!(horizons_text(&[3, 5]), "3,5");
        assert_eq!(horizons_text(&[6, 7, 8, 9, 10, 15]), "6-10,15");
        assert_eq!(horizons_text(&[]), "");
        assert_eq!(point([3.0, 0.15]), "(3.0, 0.15)");
        assert_eq!(decimal(4.0), "4.0");
        assert_eq!(decimal(0.25), "0.25");
        assert_eq!(decimal(0.0), "0.0");
        assert_eq!(interval(-0.55, 0.55), "+-0.55");
        assert_eq!(interval(-1.0, 2.0), "[-1, 2]");
    }
}
