//! What was recorded of each stream — one topic from one producer (`header.source`) — against
//! what its publisher numbered: every payload carries a per-publisher sequence, +1 a message,
//! so a gap between two recorded messages is messages the recorder never received (dropped
//! by its full queue, or lost), counted here, never silent.

use std::collections::BTreeMap;

/// One stream's account.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct StreamAccount {
    /// Messages recorded.
    pub recorded: u64,
    /// The first recorded sequence.
    pub first_sequence: u64,
    /// The last recorded sequence.
    pub last_sequence: u64,
    /// Sequences skipped between recorded messages (published, not recorded).
    pub missed: u64,
    /// Messages whose sequence did not follow the last one (a restarted publisher starts at 0
    /// again; a repeat or a step back): each starts the count afresh.
    pub restarts: u64,
}

/// The accounts of all streams, by (topic, source).
#[derive(Debug, Clone, Default)]
pub struct Streams {
    accounts: BTreeMap<(String, u16), StreamAccount>,
}

impl Streams {
    /// Counts one recorded message of `topic` from `source` with `sequence`.
    pub fn record(&mut self, topic: &str, source: u16, sequence: u64) {
        let a = self
            .accounts
            .entry((topic.to_string(), source))
            .or_insert(StreamAccount {
                recorded: 0,
                first_sequence: sequence,
                last_sequence: sequence,
                missed: 0,
                restarts: 0,
            });
        if a.recorded > 0 {
            if sequence > a.last_sequence {
                a.missed += sequence - a.last_sequence - 1;
            } else {
                a.restarts += 1;
            }
        }
        a.recorded += 1;
        a.last_sequence = sequence;
    }

    /// Sequences missed over all streams.
    pub fn missed(&self) -> u64 {
        self.accounts.values().map(|a| a.missed).sum()
    }

    /// Every stream's account, as (topic, source, account).
    pub fn accounts(&self) -> impl Iterator<Item = (&str, u16, &StreamAccount)> {
        self.accounts.iter().map(|((t, s), a)| (t.as_str(), *s, a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_missed_messages_and_a_step_back_is_a_restart() {
        let mut s = Streams::default();
        for q in [5, 6, 7, 10, 11] {
            s.record("detections", 1, q);
        }
        // another producer on the same topic keeps its own count
        for q in [0, 1] {
            s.record("detections", 2, q);
        }
        // a restarted producer starts at 0 again
        for q in [0, 1, 2] {
            s.record("heartbeat", 3, q);
        }
        for q in [0, 1] {
            s.record("heartbeat", 3, q);
        }
        let a: Vec<_> = s.accounts().collect();
        assert_eq!(a.len(), 3);
        let (t, src, d1) = a[0];
        assert_eq!((t, src), ("detections", 1));
        // 8 and 9 never arrived
        assert_eq!(
            *d1,
            StreamAccount {
                recorded: 5,
                first_sequence: 5,
                last_sequence: 11,
                missed: 2,
                restarts: 0
            }
        );
        assert_eq!(a[1].2.missed, 0);
        assert_eq!(a[2].2.restarts, 1);
        assert_eq!(a[2].2.recorded, 5);
        assert_eq!(s.missed(), 2);
    }
}
