//! Counting what a subscriber (the recorder, the viewer) missed, from the publishers' own
//! numbering.
//!
//! Every [`crate::Outbox`] stamps `header.pub_seq` = 0, 1, 2, … per publisher port. In real time
//! a publisher never waits for a sink (a full queue loses the new sample), so a jump in
//! `pub_seq` of one (topic, publisher) pair is exactly the number of samples this subscriber
//! lost. `seq` (the control index k) cannot be used: it restarts with every episode
//! and is the same for samples of different publishers.
//!
//! A publisher's first sample may carry `pub_seq > 0` when the subscriber joined after that
//! publisher had already sent (a late start, or history): those samples were never queued for
//! it, so they are counted apart (`before_first`), not as lost.

use std::collections::HashMap;

/// What one observation revealed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    /// The next sample of a known publisher.
    InOrder,
    /// `lost` samples of a known publisher were skipped before this one.
    Gap { lost: u64 },
    /// The first sample of a new publisher; `before` samples were sent before the subscriber saw it.
    FirstOfPublisher { before: u64 },
    /// `pub_seq` went backwards (not produced by [`crate::Outbox`]); counting restarts there.
    Backwards,
}

/// Per-topic totals.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct TopicCount {
    /// Samples received.
    pub received: u64,
    /// Samples lost between received ones (sum of the `pub_seq` jumps).
    pub lost: u64,
    /// Samples publishers sent before the subscriber received their first one (not lost).
    pub before_first: u64,
    /// Publisher ports seen.
    pub publishers: u64,
    /// Times `pub_seq` went backwards.
    pub backwards: u64,
}

/// Loss counter of one topic over all its publishers.
#[derive(Debug, Clone, Default)]
pub struct LossCounter {
    /// Next expected `pub_seq` per publisher port id.
    next: HashMap<u128, u64>,
    count: TopicCount,
}

impl LossCounter {
    /// Account for a sample with `pub_seq` from publisher `publisher`.
    pub fn observe(&mut self, publisher: u128, pub_seq: u64) -> Seen {
        self.count.received += 1;
        let seen = match self.next.get(&publisher).copied() {
            None => {
                self.count.publishers += 1;
                self.count.before_first += pub_seq;
                Seen::FirstOfPublisher { before: pub_seq }
            }
            Some(expected) if pub_seq == expected => Seen::InOrder,
            Some(expected) if pub_seq > expected => {
                let lost = pub_seq - expected;
                self.count.lost += lost;
                Seen::Gap { lost }
            }
            Some(_) => {
                self.count.backwards += 1;
                Seen::Backwards
            }
        };
        self.next.insert(publisher, pub_seq.saturating_add(1));
        seen
    }

    pub fn count(&self) -> TopicCount {
        self.count
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unbroken_sequence_loses_nothing() {
        let mut c = LossCounter::default();
        assert_eq!(c.observe(7, 0), Seen::FirstOfPublisher { before: 0 });
        for s in 1..100 {
            assert_eq!(c.observe(7, s), Seen::InOrder);
        }
        assert_eq!(
            c.count(),
            TopicCount {
                received: 100,
                lost: 0,
                before_first: 0,
                publishers: 1,
                backwards: 0
            }
        );
    }

    #[test]
    fn jumps_count_as_lost_per_publisher() {
        let mut c = LossCounter::default();
        c.observe(1, 0);
        c.observe(2, 0);
        assert_eq!(c.observe(1, 4), Seen::Gap { lost: 3 });
        // Publisher 2 is unaffected by publisher 1's numbering.
        assert_eq!(c.observe(2, 1), Seen::InOrder);
        assert_eq!(c.observe(2, 3), Seen::Gap { lost: 1 });
        assert_eq!(c.observe(1, 5), Seen::InOrder);
        let n = c.count();
        assert_eq!((n.received, n.lost, n.publishers), (6, 4, 2));
    }

    #[test]
    fn a_late_start_is_not_a_loss_and_a_restart_is_a_new_publisher() {
        let mut c = LossCounter::default();
        assert_eq!(c.observe(1, 500), Seen::FirstOfPublisher { before: 500 });
        assert_eq!(c.observe(1, 501), Seen::InOrder);
        // A restarted process is a new publisher port whose numbering starts at 0 again.
        assert_eq!(c.observe(9, 0), Seen::FirstOfPublisher { before: 0 });
        let n = c.count();
        assert_eq!((n.lost, n.before_first, n.publishers), (0, 500, 2));
    }

    #[test]
    fn backwards_numbering_restarts_the_count() {
        let mut c = LossCounter::default();
        c.observe(1, 10);
        assert_eq!(c.observe(1, 3), Seen::Backwards);
        assert_eq!(c.observe(1, 4), Seen::InOrder);
        assert_eq!(c.count().backwards, 1);
        assert_eq!(c.count().lost, 0);
    }
}
