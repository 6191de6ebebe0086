//! The loop's end of the telemetry channel: one bounded FIFO whose last slots are kept for
//! events, so a flood of cycle records never pushes out a transition, and a full channel
//! counts a drop instead of waiting.

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};
use serde::Serialize;

use super::Telemetry;

/// Capacity of the telemetry channel (records).
pub const CHANNEL_CAPACITY: usize = 8192;

/// The loop's end of the telemetry channel.
///
/// One FIFO channel carries every record, so the log keeps the loop's order; the last
/// [`EVENT_RESERVE`] slots are kept for events (transitions, refusals, notes): a cycle record
/// is sent only while fewer than the cycle capacity are queued, so a flood of cycle records
/// can fill the channel up to its cycle capacity and never further. Drops are counted per
/// class.
#[derive(Debug, Clone)]
pub struct TelemetryTx {
    /// `None`: nobody asked for a log, and records are discarded (not dropped).
    tx: Option<Sender<Telemetry>>,
    /// Queued records beyond which cycle records are dropped.
    cycle_capacity: usize,
    dropped: Dropped,
}

/// Records dropped, per class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Dropped {
    /// Cycle records (channel at its cycle capacity, or the logger gone).
    pub cycles: u64,
    /// Transitions, refusals and notes (the reserve full too, or the logger gone).
    pub events: u64,
}

impl TelemetryTx {
    /// A sender for a run without a log: every record is discarded, none counts as dropped.
    pub fn discard() -> TelemetryTx {
        TelemetryTx {
            tx: None,
            cycle_capacity: 0,
            dropped: Dropped::default(),
        }
    }

    /// Hands a record over without waiting: a lock-free length check and `try_send`, which
    /// takes no lock as long as no receiver blocks on the channel (the logger polls). A cycle
    /// record finding the cycle capacity used, an event finding the reserve used too (or a
    /// logger that has gone), counts a drop of its class.
    pub fn send(&mut self, record: Telemetry) {
        let Some(tx) = &self.tx else { return };
        let is_cycle = matches!(record, Telemetry::Cycle(_));
        let sent = if is_cycle && tx.len() >= self.cycle_capacity {
            false
        } else {
            match tx.try_send(record) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => false,
            }
        };
        if !sent {
            if is_cycle {
                self.dropped.cycles += 1;
            } else {
                self.dropped.events += 1;
            }
        }
    }

    /// Records dropped because the channel was full (or the logger gone), both classes.
    pub fn dropped(&self) -> u64 {
        self.dropped.cycles + self.dropped.events
    }

    /// Records dropped, per class.
    pub fn dropped_by_class(&self) -> Dropped {
        self.dropped
    }
}

/// Slots of the telemetry channel kept for events (transitions, refusals, notes).
pub const EVENT_RESERVE: usize = 1024;

/// A telemetry channel for up to `capacity` cycle records plus [`EVENT_RESERVE`] events: the
/// loop's sender and the receiver for a logger.
pub fn channel(capacity: usize) -> (TelemetryTx, Receiver<Telemetry>) {
    channel_with_reserve(capacity, EVENT_RESERVE)
}

/// [`channel`] with a reserve of `events` slots for events.
pub fn channel_with_reserve(capacity: usize, events: usize) -> (TelemetryTx, Receiver<Telemetry>) {
    let (tx, rx) = bounded(capacity + events.max(1));
    (
        TelemetryTx {
            tx: Some(tx),
            cycle_capacity: capacity,
            dropped: Dropped::default(),
        },
        rx,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::Note;
    use crate::telemetry::fixtures::{cycle, start};

    #[test]
    fn a_full_channel_drops_instead_of_waiting() {
        let (mut tx, rx) = channel_with_reserve(2, 1);
        for k in 0..5 {
            tx.send(cycle(k, "pass"));
        }
        for _ in 0..3 {
            tx.send(Telemetry::Note {
                t_s: 0.0,
                what: Note::DrivesOff,
                detail: "",
                value: 0.0,
            });
        }
        assert_eq!(
            tx.dropped_by_class(),
            Dropped {
                cycles: 3,
                events: 2
            }
        );
        assert_eq!(tx.dropped(), 5);
        assert_eq!(rx.try_iter().count(), 3);
    }

    /// A logger that falls behind fills the channel with cycle records; the transition that
    /// explains the run still gets through, in order.
    #[test]
    fn a_flood_of_cycle_records_never_drops_a_transition() {
        let (mut tx, rx) = channel(2);
        for k in 0..100 {
            tx.send(cycle(k, "pass"));
        }
        tx.send(start());
        tx.send(cycle(100, "pass"));
        let got: Vec<Telemetry> = rx.try_iter().collect();
        assert!(got.contains(&start()), "the transition was dropped");
        assert_eq!(got.len(), 3);
        assert_eq!(got[2], start());
        assert_eq!(tx.dropped(), 99);
    }
}
