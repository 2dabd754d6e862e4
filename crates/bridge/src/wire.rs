//! What crosses Zenoh: the payloads' fields in order, little-endian, each as many bytes as in the
//! `#[repr(C)]` struct (neither struct has padding), so on a little-endian host the bytes sent are
//! the payload's bytes in shared memory (a sample by the payload crate's own codec, the one the
//! recordings use too); and the tag each message carries as its attachment.

pub use magtrack_payload::sample_codec::{decode_sample, encode_sample, SAMPLE_BYTES};

use magtrack_payload::PosePayload;
/// Bytes of an encoded [`PosePayload`].
pub const POSE_BYTES: usize = 784;

struct Writer<const N: usize> {
    bytes: [u8; N],
    at: usize,
}

impl<const N: usize> Writer<N> {
    fn new() -> Self {
        Writer {
            bytes: [0; N],
            at: 0,
        }
    }
    fn put(&mut self, b: &[u8]) {
        self.bytes[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    fn u32(&mut self, v: u32) {
        self.put(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.put(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.put(&x.to_bits().to_le_bytes());
        }
    }
    fn done(self) -> [u8; N] {
        debug_assert_eq!(self.at, N);
        self.bytes
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
}

impl Reader<'_> {
    fn take<const K: usize>(&mut self) -> [u8; K] {
        let (head, rest) = self.bytes.split_at(K);
        self.bytes = rest;
        head.try_into().expect("split at K")
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }
    fn f64s<const K: usize>(&mut self) -> [f64; K] {
        std::array::from_fn(|_| self.f64())
    }
}

/// The bytes of a pose as they cross Zenoh (see the module doc).
pub fn encode_pose(p: &PosePayload) -> [u8; POSE_BYTES] {
    let mut w = Writer::new();
    w.u64(p.t_ns);
    w.u64(p.sequence);
    w.u32(p.magnet);
    w.u32(p.dof);
    w.f64s(&p.position);
    w.f64s(&p.orientation);
    w.f64s(&[p.strength]);
    w.f64s(&p.background);
    w.f64s(&p.covariance);
    w.f64s(&[p.cost]);
    w.u32(p.iterations);
    w.u32(p.status);
    w.u64(p.sensors);
    w.done()
}

/// `None` when `bytes` is not one encoded pose.
pub fn decode_pose(bytes: &[u8]) -> Option<PosePayload> {
    if bytes.len() != POSE_BYTES {
        return None;
    }
    let mut r = Reader { bytes };
    Some(PosePayload {
        t_ns: r.u64(),
        sequence: r.u64(),
        magnet: r.u32(),
        dof: r.u32(),
        position: r.f64s(),
        orientation: r.f64s(),
        strength: r.f64(),
        background: r.f64s(),
        covariance: r.f64s(),
        cost: r.f64(),
        iterations: r.u32(),
        status: r.u32(),
        sensors: r.u64(),
    })
}

/// The attachment of every relayed message: which bridge put it on Zenoh (a bridge drops what
/// it sent itself) and which iceoryx2 publisher it came from on that bridge's host (sequence
/// numbers count per publisher: a restarted driver is a new stream, not a run of duplicates).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tag {
    /// The id of the bridge that put the message on Zenoh (new each run, odd).
    pub bridge: u64,
    /// The iceoryx2 publisher the message came from on that bridge's host
    /// ([`magtrack_ipc::Origin::value`]).
    pub source: u128,
}

const MAGIC: &[u8; 4] = b"MTB1";
/// Bytes of an encoded [`Tag`]: a 4-byte magic, the bridge id, the source.
pub const TAG_BYTES: usize = 28;

impl Tag {
    /// The tag's bytes, little-endian after the magic.
    pub fn encode(&self) -> [u8; TAG_BYTES] {
        let mut b = [0; TAG_BYTES];
        b[..4].copy_from_slice(MAGIC);
        b[4..12].copy_from_slice(&self.bridge.to_le_bytes());
        b[12..].copy_from_slice(&self.source.to_le_bytes());
        b
    }

    /// `None` for anything not a bridge's tag (a message put by some other Zenoh program).
    pub fn decode(b: &[u8]) -> Option<Tag> {
        if b.len() != TAG_BYTES || &b[..4] != MAGIC {
            return None;
        }
        Some(Tag {
            bridge: u64::from_le_bytes(b[4..12].try_into().ok()?),
            source: u128::from_le_bytes(b[12..].try_into().ok()?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use magtrack_payload::SamplePayload;

    fn pose() -> PosePayload {
        PosePayload {
            t_ns: 1_765_000_000_123_456_789,
            sequence: 42,
            magnet: 1,
            dof: 3,
            position: [0.01, -0.02, 0.2],
            orientation: [1.0, 0.0, -0.0, 1e-300],
            strength: 0.123,
            background: [1e-6, f64::NAN, -3e-7],
            covariance: std::array::from_fn(|k| k as f64 * 1e-9 - 3e-8),
            cost: 2.5,
            iterations: 7,
            status: 9,
            sensors: 0b1011,
        }
    }

    fn sample() -> SamplePayload {
        SamplePayload {
            sensor: 7,
            reserved: 0,
            sequence: u64::MAX - 1,
            t_ns: 1_765_000_000_000_000_001,
            field: [1e-5, -2.5e-5, f64::MIN_POSITIVE],
        }
    }

    /// The bytes of a `#[repr(C)]` value as it sits in memory.
    fn memory<T>(v: &T) -> Vec<u8> {
        // SAFETY: T is one of the payloads, plain data without padding (asserted by size below).
        unsafe { std::slice::from_raw_parts(v as *const T as *const u8, size_of::<T>()).to_vec() }
    }

    #[test]
    fn sizes_are_the_structs_without_padding() {
        assert_eq!(size_of::<SamplePayload>(), SAMPLE_BYTES);
        assert_eq!(size_of::<PosePayload>(), POSE_BYTES);
    }

    #[test]
    fn the_bytes_sent_are_the_payloads_bytes() {
        if cfg!(target_endian = "little") {
            assert_eq!(encode_sample(&sample()).to_vec(), memory(&sample()));
            assert_eq!(encode_pose(&pose()).to_vec(), memory(&pose()));
        }
    }

    #[test]
    fn decoding_gives_back_every_bit() {
        let p = decode_pose(&encode_pose(&pose())).unwrap();
        assert_eq!(memory(&p), memory(&pose()), "NaN and -0.0 kept to the bit");
        assert_eq!(decode_sample(&encode_sample(&sample())), Some(sample()));
        assert_eq!(decode_sample(&[0; SAMPLE_BYTES - 1]), None);
        assert_eq!(decode_pose(&encode_sample(&sample())), None);
    }

    #[test]
    fn tags_round_trip_and_strangers_are_refused() {
        let t = Tag {
            bridge: 0xdead_beef_0102_0304,
            source: u128::MAX / 3,
        };
        assert_eq!(Tag::decode(&t.encode()), Some(t));
        let mut other = t.encode();
        other[0] = b'X';
        assert_eq!(Tag::decode(&other), None);
        assert_eq!(Tag::decode(b"MTB1"), None);
    }
}
