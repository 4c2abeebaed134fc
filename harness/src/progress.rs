//! Progress on stderr for the long commands (`paper`, `sweep`, `probe`): a bar on a
//! terminal; elsewhere (CI logs, pipes) a line for every step when there are at most
//! [`EVERY_STEP_UP_TO`] (the paper's scenarios: each is named as it finishes), else a
//! line each time another tenth of the steps is done, so that a run of any length
//! prints at most about twenty lines.

use std::io::IsTerminal;
use std::sync::Mutex;

/// The most steps of which a non-terminal prints every one.
pub const EVERY_STEP_UP_TO: u64 = 20;

/// Progress of `total` steps.
#[derive(Debug)]
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    what: String,
    total: u64,
    /// Steps done; the count and its line are taken under one lock, so that lines
    /// from parallel runs come out in count order.
    done: Mutex<u64>,
}

impl Progress {
    /// A progress display for `total` steps of `what` (e.g. `sweep`); nothing but notes
    /// when `quiet`.
    pub fn new(total: u64, what: &str, quiet: bool) -> Progress {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(total);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {pos}/{len} {elapsed} {msg}",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar.set_prefix(what.to_string());
            bar
        });
        Progress {
            bar,
            quiet,
            what: what.to_string(),
            total,
            done: Mutex::new(0),
        }
    }

    /// One step done; `message` says which. Safe to call from many threads.
    pub fn step(&self, message: &str) {
        let mut done = self
            .done
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        *done += 1;
        match &self.bar {
            Some(bar) => {
                bar.set_message(message.to_string());
                bar.inc(1);
            }
            None if !self.quiet => {
                if let Some(line) = self.line(*done, message) {
                    eprintln!("{line}");
                }
            }
            None => {}
        }
    }

    /// The line a non-terminal prints after `done` steps, if it prints one.
    fn line(&self, done: u64, message: &str) -> Option<String> {
        let total = self.total.max(1);
        // Every step of a short run; of a long one the first, the first that reaches
        // each further tenth, and the last.
        let tenth = |n: u64| (n * 10) / total;
        let every = total <= EVERY_STEP_UP_TO;
        (every || done == 1 || tenth(done) > tenth(done - 1) || done == self.total).then(|| {
            format!(
                "harness: {} {done}/{} ({}%): {message}",
                self.what,
                self.total,
                100 * done / total
            )
        })
    }

    /// A line that is not a step (a warning: shown even when quiet).
    pub fn note(&self, message: &str) {
        match &self.bar {
            Some(bar) => bar.println(message),
            None => eprintln!("{message}"),
        }
    }

    /// Done.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn printed(total: u64) -> Vec<u64> {
        let p = Progress {
            bar: None,
            quiet: false,
            what: "t".into(),
            total,
            done: Mutex::new(0),
        };
        (1..=total).filter(|&d| p.line(d, "m").is_some()).collect()
    }

    #[test]
    fn a_non_terminal_prints_every_step_of_a_short_run_and_about_ten_lines_of_a_long_one() {
        for total in [1, 2, 7, 10, 13, EVERY_STEP_UP_TO] {
            assert_eq!(printed(total), (1..=total).collect::<Vec<_>>(), "{total}");
        }
        for total in [EVERY_STEP_UP_TO + 1, 100, 200, 1000, 12_345] {
            let lines = printed(total);
            assert!(lines.len() <= 11, "{total}: {lines:?}");
            assert!(lines.len() >= 10, "{total}: {lines:?}");
            assert_eq!(lines.first(), Some(&1), "{total}");
            assert_eq!(lines.last(), Some(&total), "{total}");
        }
        assert_eq!(printed(100), [1, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100]);
    }

    #[test]
    fn the_paper_names_every_one_of_its_steps() {
        let steps = crate::paper::steps();
        assert!(steps > 1 && steps <= EVERY_STEP_UP_TO, "{steps}");
        assert_eq!(printed(steps).len() as u64, steps);
    }

    #[test]
    fn the_line_names_the_count_and_the_step() {
        let p = Progress {
            bar: None,
            quiet: false,
            what: "sweep".into(),
            total: 40,
            done: Mutex::new(0),
        };
        assert_eq!(
            p.line(4, "seed 4").as_deref(),
            Some("harness: sweep 4/40 (10%): seed 4")
        );
        assert_eq!(p.line(5, "seed 5"), None);
    }
}
