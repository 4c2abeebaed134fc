//! Round-trip traces: written by `harness probe`, replayed by the `trace` latency model.
//!
//! A trace is a CSV file with a header row. `harness probe` writes the columns
//! [`TRACE_HEADER`]: the probe's sequence number, its send time in seconds since the
//! probe started, the measured round trip in ms (`rtt_ms`, empty when the request
//! failed), the function's own handler time in ms (`server_ms`, from
//! `total_time_us`), and `ok` or the error. Replay reads one numeric column; rows
//! where it is empty (failed probes) are skipped.

use std::path::Path;

/// Header of a trace written by `harness probe`.
pub const TRACE_HEADER: &str = "seq,t_s,rtt_ms,server_ms,status";

/// The column replayed by default.
pub const RTT_COLUMN: &str = "rtt_ms";

/// Why a trace cannot be replayed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TraceError {
    /// The file could not be read.
    #[error("trace {path}: {message}")]
    Io {
        /// File.
        path: String,
        /// OS error.
        message: String,
    },
    /// The file's content is not a usable trace.
    #[error("trace {path}: {message}")]
    Format {
        /// File.
        path: String,
        /// What is wrong, naming the line.
        message: String,
    },
}

/// Reads the values of `column` (finite, >= 0, in ms) from a CSV trace.
pub fn read_column(path: &Path, column: &str) -> Result<Vec<f64>, TraceError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| TraceError::Io {
        path: shown.clone(),
        message: e.to_string(),
    })?;
    parse_column(&text, column).map_err(|message| TraceError::Format {
        path: shown,
        message,
    })
}

/// Parses the values of `column` from CSV text (see [`read_column`]).
pub fn parse_column(text: &str, column: &str) -> Result<Vec<f64>, String> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err("empty file (expected a header row)".into());
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let Some(index) = names.iter().position(|n| *n == column) else {
        return Err(format!(
            "no column {column:?} in the header (columns: {})",
            names.join(", ")
        ));
    };
    let mut values = Vec::new();
    for (i, line) in lines {
        let cell = line.split(',').nth(index).map(str::trim).unwrap_or("");
        if cell.is_empty() {
            continue;
        }
        let v: f64 = cell
            .parse()
            .map_err(|_| format!("line {}: {column} = {cell:?} is not a number", i + 1))?;
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!(
                "line {}: {column} = {v} must be a finite number >= 0",
                i + 1
            ));
        }
        values.push(v);
    }
    if values.is_empty() {
        return Err(format!("no values in column {column:?}"));
    }
    Ok(values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_probe_output_and_skips_failures() {
        let text = format!(
            "{TRACE_HEADER}\n0,0.000,12.5,0.4,ok\n1,0.050,,,timeout\n2,0.100,13.25,0.5,ok\n"
        );
        assert_eq!(parse_column(&text, RTT_COLUMN).unwrap(), vec![12.5, 13.25]);
        assert_eq!(parse_column(&text, "server_ms").unwrap(), vec![0.4, 0.5]);
    }

    #[test]
    fn errors_name_the_problem() {
        let e = parse_column("a,b\n1,2\n", "rtt_ms").unwrap_err();
        assert!(e.contains("no column \"rtt_ms\""), "{e}");
        let e = parse_column("rtt_ms\n1\nx\n", "rtt_ms").unwrap_err();
        assert!(e.contains("line 3"), "{e}");
        let e = parse_column("rtt_ms\n-1\n", "rtt_ms").unwrap_err();
        assert!(e.contains(">= 0"), "{e}");
        assert!(parse_column("", "rtt_ms").is_err());
        assert!(parse_column("rtt_ms\n\n", "rtt_ms").is_err());
    }
}
