//! Status codes and the log messages an instance sends to its master.

use std::ffi::CStr;
use std::fmt;

/// `fmi2Status`, with the numeric values of the FMI 2.0 headers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(i32)]
pub enum Status {
    /// `fmi2OK`.
    Ok = 0,
    /// `fmi2Warning`.
    Warning = 1,
    /// `fmi2Discard`.
    Discard = 2,
    /// `fmi2Error`.
    Error = 3,
    /// `fmi2Fatal`.
    Fatal = 4,
    /// `fmi2Pending`.
    Pending = 5,
}

impl Status {
    /// The `fmi2Status` integer.
    #[must_use]
    pub const fn code(self) -> i32 {
        self as i32
    }
}

/// Log categories (`LogCategories` in `modelDescription.xml`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Category {
    /// Every call that returns `fmi2Error`, with the reason. Sent whether or not debug
    /// logging is on: it is the only diagnostic a master gets.
    StatusError,
    /// Calls that return `fmi2Warning` or `fmi2Discard`.
    StatusWarning,
    /// Controller events: mode changes, configuration, statistics at termination.
    Events,
    /// Every FMI call with its arguments.
    Calls,
}

impl Category {
    /// Every category, in `modelDescription.xml` order.
    pub const ALL: [Category; 4] = [
        Category::StatusError,
        Category::StatusWarning,
        Category::Events,
        Category::Calls,
    ];

    /// The category name, as the master passes it to `fmi2SetDebugLogging`.
    #[must_use]
    pub fn name(self) -> &'static str {
        self.c_name().to_str().unwrap_or_default()
    }

    /// The category name as a C string, for the logger callback.
    #[must_use]
    pub fn c_name(self) -> &'static CStr {
        match self {
            Category::StatusError => c"logStatusError",
            Category::StatusWarning => c"logStatusWarning",
            Category::Events => c"logEvents",
            Category::Calls => c"logCalls",
        }
    }

    /// The `Category description` of `modelDescription.xml`.
    #[must_use]
    pub fn description(self) -> &'static str {
        match self {
            Category::StatusError => "Calls that return fmi2Error, with the reason (always on)",
            Category::StatusWarning => "Calls that return fmi2Warning or fmi2Discard",
            Category::Events => {
                "Controller events: configuration, mode changes, statistics at termination"
            }
            Category::Calls => "Every FMI function call",
        }
    }

    /// The category of this name.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Category> {
        Category::ALL.into_iter().find(|c| c.name() == name)
    }

    fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where log messages go: the master's logger callback, wrapped by the ABI layer.
/// Arguments are the status, the category and the message.
pub type LogFn = Box<dyn Fn(Status, Category, &str)>;

/// The logger of one instance, with the categories the master enabled.
pub struct Logger {
    sink: Option<LogFn>,
    enabled: [bool; Category::ALL.len()],
}

impl fmt::Debug for Logger {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Logger")
            .field("sink", &self.sink.is_some())
            .field("enabled", &self.enabled)
            .finish()
    }
}

impl Logger {
    /// A logger sending to `sink` (none: messages are dropped); debug categories follow
    /// `logging_on`.
    #[must_use]
    pub fn new(sink: Option<LogFn>, logging_on: bool) -> Logger {
        let mut logger = Logger {
            sink,
            enabled: [false; Category::ALL.len()],
        };
        logger.set_all(logging_on);
        logger
    }

    /// Turns every debug category on or off.
    pub fn set_all(&mut self, on: bool) {
        self.enabled = [on; Category::ALL.len()];
    }

    /// Turns one category on or off.
    pub fn set(&mut self, category: Category, on: bool) {
        self.enabled[category.index()] = on;
    }

    /// True when messages of `category` reach the master.
    #[must_use]
    pub fn enabled(&self, category: Category) -> bool {
        self.sink.is_some() && (category == Category::StatusError || self.enabled[category.index()])
    }

    /// Sends a message if its category is enabled.
    pub fn log(&self, status: Status, category: Category, message: &str) {
        if let (true, Some(sink)) = (self.enabled(category), &self.sink) {
            sink(status, category, message);
        }
    }

    /// Sends a message built only when its category is enabled (for per-call logging).
    pub fn log_with(&self, status: Status, category: Category, message: impl FnOnce() -> String) {
        if self.enabled(category) {
            self.log(status, category, &message());
        }
    }
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;
    use std::rc::Rc;

    use super::*;

    type Seen = Rc<RefCell<Vec<(Status, Category, String)>>>;

    fn capture(logging_on: bool) -> (Logger, Seen) {
        let seen: Seen = Rc::default();
        let sink = Rc::clone(&seen);
        let logger = Logger::new(
            Some(Box::new(move |s, c, m: &str| {
                sink.borrow_mut().push((s, c, m.to_owned()));
            })),
            logging_on,
        );
        (logger, seen)
    }

    #[test]
    fn errors_always_reach_the_master_debug_categories_only_when_on() {
        let (mut logger, seen) = capture(false);
        logger.log(Status::Error, Category::StatusError, "bad");
        logger.log(Status::Ok, Category::Calls, "fmi2DoStep");
        assert_eq!(seen.borrow().len(), 1);
        logger.set(Category::Calls, true);
        logger.log_with(Status::Ok, Category::Calls, || "fmi2DoStep".to_owned());
        logger.log(Status::Ok, Category::Events, "mode");
        assert_eq!(
            *seen.borrow(),
            vec![
                (Status::Error, Category::StatusError, "bad".to_owned()),
                (Status::Ok, Category::Calls, "fmi2DoStep".to_owned()),
            ]
        );
    }

    #[test]
    fn without_a_sink_nothing_is_enabled() {
        let logger = Logger::new(None, true);
        assert!(!logger.enabled(Category::StatusError));
        logger.log(Status::Error, Category::StatusError, "dropped");
    }

    #[test]
    fn names_round_trip_and_codes_match_the_headers() {
        for c in Category::ALL {
            assert_eq!(Category::from_name(c.name()), Some(c));
        }
        assert_eq!(Category::from_name("logNothing"), None);
        assert_eq!(Status::Ok.code(), 0);
        assert_eq!(Status::Error.code(), 3);
        assert_eq!(Status::Pending.code(), 5);
    }
}
