//! The time budget of a design: a deadline, and a question "is anyone still waiting?".
//!
//! A design's cost grows fast with cheap inputs (the states, the expressions, the
//! sub-steps of the integrator, the rows of the terminal set), so whoever designs a spec
//! they did not write (the MPC function, for an inline spec) gives it a [`Budget`].
//! [`crate::Design::within`] checks it between its steps (every LP of the terminal set
//! and of its redundancy removal, every box of the linearization error bound, every
//! shrinking of the robust set's bounds) and stops with [`DesignError::Budget`] once it is
//! spent or cancelled. No step between two checks is long: an LP of the terminal set is
//! one Clarabel solve with a time limit of what remains, a box of the error bound is
//! `n + m + 1` integrator steps in interval arithmetic.
//!
//! [`Budget::unlimited`] is what [`crate::Design::new`] uses: the command-line tools
//! design the user's own specs, whose cost the user chose.
//!
//! [`DesignError::Budget`]: crate::DesignError::Budget

use std::fmt;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Why a design stopped before it was done.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Exhausted {
    /// The budget's time ran out.
    #[error("the design did not finish within its time budget of {} ms", budget.as_millis())]
    Deadline {
        /// The budget it was given.
        budget: Duration,
    },
    /// Nobody waits for the design any more (its requests were answered or gone).
    #[error("the design was cancelled: nobody waits for it")]
    Cancelled,
}

/// A deadline and a cancellation flag, checked between the steps of a design.
#[derive(Clone, Default)]
pub struct Budget {
    /// When the time runs out, and how long the budget was.
    deadline: Option<(Instant, Duration)>,
    /// True once nobody waits for the result.
    cancelled: Option<Arc<dyn Fn() -> bool + Send + Sync>>,
}

impl fmt::Debug for Budget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Budget")
            .field("deadline", &self.deadline)
            .field("cancellable", &self.cancelled.is_some())
            .finish()
    }
}

impl Budget {
    /// No deadline and never cancelled.
    #[must_use]
    pub fn unlimited() -> Self {
        Self::default()
    }

    /// `time` from now.
    #[must_use]
    pub fn of(time: Duration) -> Self {
        Self {
            // A budget too long to add to `now` is no deadline.
            deadline: Instant::now().checked_add(time).map(|at| (at, time)),
            cancelled: None,
        }
    }

    /// The same budget, also spent once `cancelled` returns true.
    #[must_use]
    pub fn cancelled_by(mut self, cancelled: impl Fn() -> bool + Send + Sync + 'static) -> Self {
        self.cancelled = Some(Arc::new(cancelled));
        self
    }

    /// `Err` once the time is spent or the design is cancelled.
    ///
    /// # Errors
    ///
    /// [`Exhausted`], saying which.
    pub fn check(&self) -> Result<(), Exhausted> {
        if self.cancelled.as_ref().is_some_and(|c| c()) {
            return Err(Exhausted::Cancelled);
        }
        match self.deadline {
            Some((at, budget)) if Instant::now() >= at => Err(Exhausted::Deadline { budget }),
            _ => Ok(()),
        }
    }

    /// The time left (`None`: no deadline).
    #[must_use]
    pub fn remaining(&self) -> Option<Duration> {
        self.deadline
            .map(|(at, _)| at.saturating_duration_since(Instant::now()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};

    #[test]
    fn a_budget_is_spent_by_time_or_by_cancellation() {
        assert_eq!(Budget::unlimited().check(), Ok(()));
        assert_eq!(Budget::unlimited().remaining(), None);
        let spent = Budget::of(Duration::ZERO);
        assert_eq!(
            spent.check(),
            Err(Exhausted::Deadline {
                budget: Duration::ZERO
            })
        );
        let long = Budget::of(Duration::from_secs(3600));
        assert_eq!(long.check(), Ok(()));
        assert!(long.remaining().unwrap() > Duration::from_secs(3599));
        assert_eq!(Budget::of(Duration::MAX).check(), Ok(()), "no deadline");
        let flag = Arc::new(AtomicBool::new(false));
        let seen = Arc::clone(&flag);
        let cancellable = long.cancelled_by(move || seen.load(Ordering::Relaxed));
        assert_eq!(cancellable.check(), Ok(()));
        flag.store(true, Ordering::Relaxed);
        assert_eq!(cancellable.check(), Err(Exhausted::Cancelled));
    }
}
