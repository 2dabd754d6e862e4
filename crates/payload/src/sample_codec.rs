//! A [`SamplePayload`] as bytes, written once for everything that stores or sends samples outside
//! shared memory (the recordings, the Zenoh bridge): the fields in order (sensor u32, reserved
//! u32, sequence u64, t_ns u64, field x y z f64), little-endian, the f64s' bits as they are (NaN
//! and -0.0 kept). The struct has no padding, so on a little-endian host these are its bytes.

use crate::SamplePayload;

/// Bytes of an encoded [`SamplePayload`].
pub const SAMPLE_BYTES: usize = 48;

/// The [`SAMPLE_BYTES`] bytes of `s` in the layout above.
pub fn encode_sample(s: &SamplePayload) -> [u8; SAMPLE_BYTES] {
    let mut bytes = [0u8; SAMPLE_BYTES];
    bytes[0..4].copy_from_slice(&s.sensor.to_le_bytes());
    bytes[4..8].copy_from_slice(&s.reserved.to_le_bytes());
    bytes[8..16].copy_from_slice(&s.sequence.to_le_bytes());
    bytes[16..24].copy_from_slice(&s.t_ns.to_le_bytes());
    for (i, b) in s.field.iter().enumerate() {
        bytes[24 + 8 * i..32 + 8 * i].copy_from_slice(&b.to_bits().to_le_bytes());
    }
    bytes
}

/// The sample [`encode_sample`] wrote into `bytes`, bit for bit.
/// `None` when `bytes` is not one encoded sample (not [`SAMPLE_BYTES`] long).
pub fn decode_sample(bytes: &[u8]) -> Option<SamplePayload> {
    let bytes: &[u8; SAMPLE_BYTES] = bytes.try_into().ok()?;
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    Some(SamplePayload {
        sensor: u32_at(0),
        reserved: u32_at(4),
        sequence: u64_at(8),
        t_ns: u64_at(16),
        field: [0, 1, 2].map(|i| f64::from_bits(u64_at(24 + 8 * i))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> SamplePayload {
        SamplePayload {
            sensor: 0x0102_0304,
            reserved: 0x0506_0708,
            sequence: 0x1112_1314_1516_1718,
            t_ns: 1_797_000_000_123_456_789,
            field: [f64::NAN, -0.0, f64::MIN_POSITIVE],
        }
    }

    #[test]
    fn the_bytes_are_the_structs_bytes_without_padding() {
        assert_eq!(size_of::<SamplePayload>(), SAMPLE_BYTES);
        if cfg!(target_endian = "little") {
            let s = sample();
            // SAFETY: SamplePayload is plain `#[repr(C)]` data without padding (asserted above).
            let memory = unsafe {
                std::slice::from_raw_parts(&s as *const SamplePayload as *const u8, SAMPLE_BYTES)
            };
            assert_eq!(encode_sample(&s), memory);
        }
    }

    #[test]
    fn decoding_gives_back_every_bit_and_refuses_other_lengths() {
        let s = decode_sample(&encode_sample(&sample())).unwrap();
        assert_eq!(encode_sample(&s), encode_sample(&sample()));
        assert!(s.field[0].is_nan() && s.field[1].is_sign_negative());
        assert_eq!(decode_sample(&[0; SAMPLE_BYTES - 1]), None);
        assert_eq!(decode_sample(&[0; SAMPLE_BYTES + 1]), None);
    }
}
