//! The event queue: events by simulated time (integer nanoseconds), at equal times
//! connection-loss window edges before arrivals before sample instants, then by
//! insertion (see the [module docs](super)).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use controller_fmu::core::Node;

#[derive(Debug)]
pub(super) enum EventKind {
    OutageStart(Node),
    OutageEnd(Node),
    Arrival {
        invocation: usize,
        response: Box<mpc_protocol::SolveResponse>,
    },
    Sample(u64),
}

#[derive(Debug)]
pub(super) struct Event {
    pub(super) t_ns: i64,
    class: u8,
    order: u64,
    pub(super) kind: EventKind,
}

impl PartialEq for Event {
    fn eq(&self, other: &Self) -> bool {
        (self.t_ns, self.class, self.order) == (other.t_ns, other.class, other.order)
    }
}
impl Eq for Event {}
impl PartialOrd for Event {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Event {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.t_ns, self.class, self.order).cmp(&(other.t_ns, other.class, other.order))
    }
}

#[derive(Debug, Default)]
pub(super) struct Queue {
    heap: BinaryHeap<Reverse<Event>>,
    order: u64,
}

impl Queue {
    pub(super) fn push(&mut self, t_ns: i64, kind: EventKind) {
        let class = match kind {
            EventKind::OutageStart(_) | EventKind::OutageEnd(_) => 0,
            EventKind::Arrival { .. } => 1,
            EventKind::Sample(_) => 2,
        };
        self.order += 1;
        self.heap.push(Reverse(Event {
            t_ns,
            class,
            order: self.order,
            kind,
        }));
    }

    pub(super) fn pop(&mut self) -> Option<Event> {
        self.heap.pop().map(|Reverse(e)| e)
    }
}

pub(super) fn ns(seconds: f64) -> i64 {
    (seconds * 1e9).round() as i64
}

pub(super) fn ms_to_ns(ms: f64) -> i64 {
    (ms * 1e6).round() as i64
}
