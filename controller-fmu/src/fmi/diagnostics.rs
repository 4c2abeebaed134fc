//! What the controller discarded and why, told to the master through its logger
//! (category `logStatusWarning`), without flooding it.
//!
//! After every `fmi2DoStep` the instance hands the controller's discards of that step,
//! its counters and the transport's last error to [`Diagnostics::after_step`], which
//! returns the messages to send:
//!
//! * the **first discard of each kind** ([`DiscardReason`]) at once, with the
//!   controller's explanation (which node, horizon and entry, and by how much);
//! * the **first transport error** of each distinct message at once (an unreachable
//!   function, a rejected request, a bad API key);
//! * a **summary** every [`SUMMARY_INTERVAL_S`] of simulated time while discards or
//!   errors continue: how many, by reason, and how the samples were decided.
//!
//! Errors of the FMI calls themselves are always logged by the instance
//! (`logStatusError`); these are warnings about answers the controller refused to act on.

use crate::core::{Discard, DiscardCounts, DiscardReason, Stats};

/// How often, in simulated seconds, a summary is sent while discards continue.
pub const SUMMARY_INTERVAL_S: f64 = 10.0;

/// The rate-limiting state of one instance.
#[derive(Debug, Clone, Default)]
pub(crate) struct Diagnostics {
    /// Reasons already reported once.
    seen: Vec<DiscardReason>,
    /// Transport error messages already reported once (a handful at most: the set of
    /// distinct errors of one configuration is small; capped regardless).
    errors_seen: Vec<String>,
    /// Simulated time and counters at the last summary (or the start).
    since_s: f64,
    at_summary: Option<Stats>,
    errors_at_summary: u64,
}

/// Distinct transport errors reported individually; later ones only in summaries.
const MAX_DISTINCT_ERRORS: usize = 8;

impl Diagnostics {
    /// The messages to log after the step that ended at `t_s`.
    pub(crate) fn after_step(
        &mut self,
        t_s: f64,
        stats: &Stats,
        discards: &[Discard],
        transport_errors: u64,
        transport_error: Option<&str>,
    ) -> Vec<String> {
        let mut out = Vec::new();
        let base = *self.at_summary.get_or_insert(Stats::default());
        for d in discards {
            if !self.seen.contains(&d.reason) {
                self.seen.push(d.reason);
                out.push(format!(
                    "t = {t_s:.2} s: discarded a plan ({}): {}. Later discards are summarized every {SUMMARY_INTERVAL_S} s.",
                    d.reason, d.message
                ));
            }
        }
        if let Some(error) = transport_error {
            if transport_errors > self.errors_at_summary
                && self.errors_seen.len() < MAX_DISTINCT_ERRORS
                && !self.errors_seen.iter().any(|e| e == error)
            {
                self.errors_seen.push(error.to_owned());
                out.push(format!("t = {t_s:.2} s: a request failed: {error}"));
            }
        }
        if t_s - self.since_s >= SUMMARY_INTERVAL_S - 1e-9 {
            let discarded = diff(&stats.discarded, &base.discarded);
            let errors = transport_errors.saturating_sub(self.errors_at_summary);
            if discarded.total() > 0 || errors > 0 {
                out.push(format!(
                    "{:.2}-{t_s:.2} s: {} results discarded ({}), {errors} failed requests; \
                     samples assisted {}, transition {}, local {}",
                    self.since_s,
                    discarded.total(),
                    discarded.summary(),
                    stats.assisted - base.assisted,
                    stats.transition - base.transition,
                    stats.local - base.local,
                ));
            }
            self.since_s = t_s;
            self.at_summary = Some(*stats);
            self.errors_at_summary = transport_errors;
        }
        out
    }
}

fn diff(now: &DiscardCounts, then: &DiscardCounts) -> DiscardCounts {
    let mut d = DiscardCounts::default();
    for reason in DiscardReason::ALL {
        d.add(reason, now.get(reason).saturating_sub(then.get(reason)));
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn discard(reason: DiscardReason) -> Discard {
        Discard {
            reason,
            message: format!("Cloud node: horizon 6: {reason} broken"),
        }
    }

    #[test]
    fn the_first_of_each_kind_at_once_then_a_summary_per_interval() {
        let mut diag = Diagnostics::default();
        let mut stats = Stats::default();
        let mut sent = Vec::new();
        for k in 1..=400u32 {
            let t = f64::from(k) * 0.05;
            // Every sample: a model discard; from 5 s on also a terminal one.
            let mut now = vec![discard(DiscardReason::Model)];
            stats.discarded.add(DiscardReason::Model, 1);
            if t >= 5.0 {
                now.push(discard(DiscardReason::Terminal));
                stats.discarded.add(DiscardReason::Terminal, 1);
            }
            stats.local += 1;
            sent.extend(diag.after_step(t, &stats, &now, 0, None));
        }
        // Two firsts and two summaries (at 10 s and 20 s) in 20 s of discards.
        assert_eq!(sent.len(), 4, "{sent:#?}");
        assert!(sent[0].contains("(model)") && sent[0].contains("horizon 6"));
        assert!(sent[1].contains("(terminal)"));
        assert!(
            sent[2].contains("301 results discarded (model 200, terminal 101)"),
            "{}",
            sent[2]
        );
        assert!(
            sent[3].contains("400 results discarded (model 200, terminal 200)"),
            "{}",
            sent[3]
        );
        assert!(sent[3].contains("local 200"));
    }

    #[test]
    fn quiet_when_nothing_is_discarded_and_each_transport_error_once() {
        let mut diag = Diagnostics::default();
        let stats = Stats::default();
        let mut sent = Vec::new();
        for k in 1..=400u32 {
            let t = f64::from(k) * 0.05;
            let (errors, error) = if k < 100 {
                (0, None)
            } else {
                (u64::from(k - 99), Some("connection refused"))
            };
            sent.extend(diag.after_step(t, &stats, &[], errors, error));
        }
        assert_eq!(sent.len(), 3, "{sent:#?}");
        assert!(sent[0].contains("a request failed: connection refused"));
        assert!(
            sent[1].contains("0 results discarded (none), 101 failed requests"),
            "{}",
            sent[1]
        );
        assert!(sent[2].contains("200 failed requests"), "{}", sent[2]);
    }
}
