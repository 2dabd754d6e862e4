//! Gaps and duplicates by sequence number, per stream: a stream is one iceoryx2 publisher on the
//! sending host, as the bridge that sent it tags it, and, for samples, one sensor. A restarted
//! driver has a new publisher, so its sequence starting over is a new stream, not duplicates; two
//! bridges relaying the same sensor index are two streams, whatever their publishers' ids.

use crate::wire::Tag;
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

/// One stream: the sending bridge, the publisher on its host, the sensor index (or
/// [`POSES`]).
pub type Stream = (u64, u128, u32);

/// The stream index of poses (a sample's is its sensor's).
pub const POSES: u32 = u32::MAX;

impl SequenceCheck {
    /// The verdict on message `sequence` of `stream` (a sensor index, or [`POSES`]) as `tag`
    /// tags it; an in-order message or one after a gap becomes the stream's last delivered.
    pub fn check(&mut self, tag: Tag, stream: u32, sequence: u64) -> Verdict {
        let key = Self::stream(tag, stream);
        match self.last.get_mut(&key) {
            None => {
                self.last.insert(key, sequence);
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

    /// The key of `stream` as `tag` tags it.
    pub fn stream(tag: Tag, stream: u32) -> Stream {
        (tag.bridge, tag.source, stream)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn from(source: u128) -> Tag {
        Tag { bridge: 1, source }
    }

    #[test]
    fn gaps_are_counted_duplicates_dropped_restarts_are_new_streams() {
        let mut c = SequenceCheck::default();
        assert_eq!(
            c.check(from(1), 0, 5),
            Verdict::InOrder,
            "joined mid-stream"
        );
        assert_eq!(c.check(from(1), 0, 6), Verdict::InOrder);
        assert_eq!(c.check(from(1), 1, 0), Verdict::InOrder, "another sensor");
        assert_eq!(c.check(from(1), 0, 6), Verdict::Duplicate);
        assert_eq!(c.check(from(1), 0, 3), Verdict::Duplicate);
        assert_eq!(
            c.check(from(1), 0, 10),
            Verdict::Gap {
                missing: 3,
                after: 6
            }
        );
        assert_eq!(c.check(from(2), 0, 0), Verdict::InOrder, "restarted driver");
        assert_eq!(c.check(from(1), 0, 11), Verdict::InOrder);
    }

    #[test]
    fn two_bridges_relaying_the_same_publisher_id_and_sensor_are_two_streams() {
        let mut c = SequenceCheck::default();
        let (a, b) = (
            Tag {
                bridge: 1,
                source: 7,
            },
            Tag {
                bridge: 3,
                source: 7,
            },
        );
        assert_eq!(c.check(a, 0, 100), Verdict::InOrder);
        assert_eq!(
            c.check(b, 0, 5),
            Verdict::InOrder,
            "not a duplicate of a's 100"
        );
        assert_eq!(c.check(a, 0, 101), Verdict::InOrder);
        assert_eq!(
            c.check(b, 0, 6),
            Verdict::InOrder,
            "not a gap after a's 101"
        );
        assert_eq!(c.check(a, POSES, 0), Verdict::InOrder);
        assert_eq!(c.check(b, POSES, 0), Verdict::InOrder);
    }
}
