//! Gaps and duplicates by sequence number, per stream: a stream is one iceoryx2 publisher on the
//! sending host (the message's tag names it) and, for samples, one sensor. A restarted driver has
//! a new publisher, so its sequence starting over is a new stream, not duplicates; a restarted
//! bridge relays the same publishers, so what was lost while it was down is a gap.

use std::collections::HashMap;

/// What to do with a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Next in its stream, or the first of a stream.
    InOrder,
    /// `missing` messages were lost before this one (delivered).
    Gap {
        /// Messages lost between the last delivered and this one.
        missing: u64,
        /// The sequence number of the last message delivered in the stream.
        after: u64,
    },
    /// Seen already, or older than what was delivered: dropped.
    Duplicate,
}

/// The last sequence number delivered per stream, to judge the next message of each.
#[derive(Debug, Default)]
pub struct SequenceCheck {
    last: HashMap<Stream, u64>,
}

/// One stream: the publisher (its id on the sending host), the sensor index or [`POSES`].
pub type Stream = (u128, u32);

/// The stream index of poses (a sample's is its sensor's).
pub const POSES: u32 = u32::MAX;

impl SequenceCheck {
    /// The verdict on message `sequence` of stream `stream` (a sensor index, or [`POSES`]) from publisher `source`; an in-order message or one after a gap becomes the
    /// stream's last delivered.
    pub fn check(&mut self, source: u128, stream: u32, sequence: u64) -> Verdict {
        match self.last.get_mut(&(source, stream)) {
            None => {
                self.last.insert((source, stream), sequence);
                Verdict::InOrder
            }
            Some(last) if sequence <= *last => Verdict::Duplicate,
            Some(last) => {
                let after = *last;
                *last = sequence;
                if sequence == after + 1 {
                    Verdict::InOrder
                } else {
                    Verdict::Gap {
                        missing: sequence - after - 1,
                        after,
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_counted_duplicates_dropped_restarts_are_new_streams() {
        let mut c = SequenceCheck::default();
        assert_eq!(c.check(1, 0, 5), Verdict::InOrder, "joined mid-stream");
        assert_eq!(c.check(1, 0, 6), Verdict::InOrder);
        assert_eq!(c.check(1, 1, 0), Verdict::InOrder, "another sensor");
        assert_eq!(c.check(1, 0, 6), Verdict::Duplicate);
        assert_eq!(c.check(1, 0, 3), Verdict::Duplicate);
        assert_eq!(
            c.check(1, 0, 10),
            Verdict::Gap {
                missing: 3,
                after: 6
            }
        );
        assert_eq!(c.check(2, 0, 0), Verdict::InOrder, "restarted driver");
        assert_eq!(c.check(1, 0, 11), Verdict::InOrder);
    }
}
