//! The OpenIGTLink wire format for one TRANSFORM message: a 58-byte header and a 48-byte body,
//! every number big-endian.
//!
//! | bytes | field | here |
//! |---|---|---|
//! | 0..2 | version `u16` | 1 |
//! | 2..14 | type `char[12]`, NUL-padded | `TRANSFORM` |
//! | 14..34 | device name `char[20]`, NUL-padded | e.g. `MagnetToTracker` |
//! | 34..42 | timestamp `u64`: seconds since 1970 (high 32 bits), binary fraction (low 32) | |
//! | 42..50 | body size `u64` | 48 |
//! | 50..58 | CRC-64/ECMA-182 of the body `u64` | |
//! | 58..106 | body: 12 `f32` R11 R21 R31 R12 R22 R32 R13 R23 R33 TX TY TZ | rotation column by column, translation in mm |

use crc::{Crc, CRC_64_ECMA_182};
use std::fmt;
use std::time::{SystemTime, UNIX_EPOCH};

/// Bytes in an OpenIGTLink header.
pub const HEADER_LEN: usize = 58;
/// Bytes in a TRANSFORM body (12 `f32`).
pub const TRANSFORM_BODY_LEN: usize = 48;
/// Bytes in one whole TRANSFORM message, header and body.
pub const TRANSFORM_MESSAGE_LEN: usize = HEADER_LEN + TRANSFORM_BODY_LEN;
/// The header version sent (version 1: no extended header, understood by every receiver).
pub const HEADER_VERSION: u16 = 1;
/// Bytes in the header's device-name field.
pub const DEVICE_NAME_LEN: usize = 20;
/// The OpenIGTLink message type of a pose.
pub const TRANSFORM_TYPE: &str = "TRANSFORM";
/// The OpenIGTLink default port (3D Slicer's and PLUS's default).
pub const DEFAULT_PORT: u16 = 18944;
/// The default device name: PLUS's `<From>To<To>` convention for the magnet in the tracker frame.
pub const DEFAULT_DEVICE_NAME: &str = "MagnetToTracker";
/// The rotation to send when orientation is not estimated.
pub const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// One encoded TRANSFORM message.
pub type TransformMessage = [u8; TRANSFORM_MESSAGE_LEN];

/// CRC-64/ECMA-182 as OpenIGTLink defines it (`igtl_util.c`): polynomial 0x42F0E1EBA9EA3693,
/// MSB first, initial value 0, no reflection, no final xor; check value ("123456789")
/// 0x6C40DF5F0B497347.
const CRC64: Crc<u64> = Crc::<u64>::new(&CRC_64_ECMA_182);

/// The OpenIGTLink CRC-64 of `data`.
pub fn crc64(data: &[u8]) -> u64 {
    CRC64.checksum(data)
}

/// Why a device name does not fit the header.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DeviceNameError {
    /// The name is empty.
    #[error("OpenIGTLink device name is empty")]
    Empty,
    /// The name is longer than the header's 20 bytes.
    #[error("OpenIGTLink device name {name:?} is {len} bytes; the header holds at most 20")]
    TooLong {
        /// The name given.
        name: String,
        /// Its length in bytes.
        len: usize,
    },
    /// The name has a byte outside printable ASCII (0x20..=0x7E).
    #[error("OpenIGTLink device name {name:?} must be printable ASCII")]
    NotAscii {
        /// The name given.
        name: String,
    },
}

/// A checked device name: 1 to 20 bytes of printable ASCII, stored NUL-padded as sent.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct DeviceName {
    padded: [u8; DEVICE_NAME_LEN],
    len: u8,
}

impl DeviceName {
    /// Checks `name` against the header field (1 to 20 bytes, printable ASCII).
    pub fn new(name: &str) -> Result<Self, DeviceNameError> {
        if name.is_empty() {
            return Err(DeviceNameError::Empty);
        }
        if !name.bytes().all(|b| (0x20..=0x7e).contains(&b)) {
            return Err(DeviceNameError::NotAscii { name: name.into() });
        }
        if name.len() > DEVICE_NAME_LEN {
            return Err(DeviceNameError::TooLong {
                name: name.into(),
                len: name.len(),
            });
        }
        let mut padded = [0u8; DEVICE_NAME_LEN];
        padded[..name.len()].copy_from_slice(name.as_bytes());
        Ok(Self {
            padded,
            len: name.len() as u8,
        })
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Checked ASCII on construction.
        std::str::from_utf8(&self.padded[..self.len as usize]).unwrap_or_default()
    }

    /// The header field: the name, NUL-padded to 20 bytes (no terminator at exactly 20).
    pub fn padded(&self) -> &[u8; DEVICE_NAME_LEN] {
        &self.padded
    }
}

impl Default for DeviceName {
    fn default() -> Self {
        Self::new(DEFAULT_DEVICE_NAME).expect("the default device name fits")
    }
}

impl fmt::Display for DeviceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Debug for DeviceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "DeviceName({:?})", self.as_str())
    }
}

impl std::str::FromStr for DeviceName {
    type Err = DeviceNameError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

/// Nanoseconds since 1970-01-01 UTC to the OpenIGTLink 32.32 fixed-point timestamp: whole
/// seconds in the high 32 bits (modulo 2^32, which wraps in 2106), the fraction of a second in
/// units of 2^-32 s, rounded down, in the low 32 bits.
pub fn igtl_timestamp(timestamp_ns: u64) -> u64 {
    let seconds = (timestamp_ns / 1_000_000_000) as u32;
    let nanos = timestamp_ns % 1_000_000_000;
    let fraction = (nanos << 32) / 1_000_000_000; // < 2^32 since nanos < 10^9
    (u64::from(seconds) << 32) | fraction
}

/// The inverse of [`igtl_timestamp`] to the nearest nanosecond (within the first 2^32 s).
pub fn igtl_timestamp_to_ns(timestamp: u64) -> u64 {
    let seconds = timestamp >> 32;
    let fraction = timestamp & 0xffff_ffff;
    seconds * 1_000_000_000 + ((fraction * 1_000_000_000 + (1 << 31)) >> 32)
}

/// `time` as nanoseconds since 1970 (0 before 1970).
pub fn unix_time_ns(time: SystemTime) -> u64 {
    time.duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The TRANSFORM body: `rotation` (row-major, `rotation[i][j]` = R(i+1)(j+1)) column by column,
/// then `position_m` converted to millimetres, each as a big-endian `f32`. Values are not checked
/// (a non-finite or non-orthogonal input is sent as given).
pub fn transform_body(position_m: [f64; 3], rotation: [[f64; 3]; 3]) -> [u8; TRANSFORM_BODY_LEN] {
    let mut body = [0u8; TRANSFORM_BODY_LEN];
    let mut values = [0f32; 12];
    for column in 0..3 {
        for row in 0..3 {
            values[3 * column + row] = rotation[row][column] as f32;
        }
    }
    for (i, p) in position_m.iter().enumerate() {
        values[9 + i] = (p * 1000.0) as f32;
    }
    for (chunk, v) in body.chunks_exact_mut(4).zip(values) {
        chunk.copy_from_slice(&v.to_be_bytes());
    }
    body
}

/// One whole TRANSFORM message (header version 1, body size 48, CRC-64 of the body).
pub fn encode_transform(
    device_name: &DeviceName,
    position_m: [f64; 3],
    rotation: [[f64; 3]; 3],
    timestamp_ns: u64,
) -> TransformMessage {
    let body = transform_body(position_m, rotation);
    let mut message = [0u8; TRANSFORM_MESSAGE_LEN];
    message[0..2].copy_from_slice(&HEADER_VERSION.to_be_bytes());
    message[2..2 + TRANSFORM_TYPE.len()].copy_from_slice(TRANSFORM_TYPE.as_bytes());
    message[14..34].copy_from_slice(device_name.padded());
    message[34..42].copy_from_slice(&igtl_timestamp(timestamp_ns).to_be_bytes());
    message[42..50].copy_from_slice(&(TRANSFORM_BODY_LEN as u64).to_be_bytes());
    message[50..58].copy_from_slice(&crc64(&body).to_be_bytes());
    message[HEADER_LEN..].copy_from_slice(&body);
    message
}

/// A parsed OpenIGTLink header (any message type).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// Header version.
    pub version: u16,
    /// Message type, NULs stripped.
    pub type_name: String,
    /// Device name, NULs stripped.
    pub device_name: String,
    /// 32.32 fixed-point timestamp (see [`igtl_timestamp_to_ns`]).
    pub timestamp: u64,
    /// Bytes of body that follow.
    pub body_size: u64,
    /// CRC-64 of the body as sent.
    pub crc: u64,
}

impl Header {
    /// Parses the 58 header bytes.
    pub fn parse(bytes: &[u8; HEADER_LEN]) -> Self {
        let text = |b: &[u8]| {
            let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
            String::from_utf8_lossy(&b[..end]).into_owned()
        };
        let u64_at = |i: usize| u64::from_be_bytes(bytes[i..i + 8].try_into().unwrap());
        Self {
            version: u16::from_be_bytes([bytes[0], bytes[1]]),
            type_name: text(&bytes[2..14]),
            device_name: text(&bytes[14..34]),
            timestamp: u64_at(34),
            body_size: u64_at(42),
            crc: u64_at(50),
        }
    }
}

/// A decoded TRANSFORM body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransformBody {
    /// Row-major rotation, `rotation[i][j]` = R(i+1)(j+1).
    pub rotation: [[f32; 3]; 3],
    /// Translation in millimetres.
    pub translation_mm: [f32; 3],
}

impl TransformBody {
    /// Decodes the 48 body bytes.
    pub fn parse(bytes: &[u8; TRANSFORM_BODY_LEN]) -> Self {
        let v = |i: usize| f32::from_be_bytes(bytes[4 * i..4 * i + 4].try_into().unwrap());
        let mut rotation = [[0f32; 3]; 3];
        for (column, c) in (0..3).map(|c| (c, 3 * c)) {
            for (row, r) in rotation.iter_mut().enumerate() {
                r[column] = v(c + row);
            }
        }
        Self {
            rotation,
            translation_mm: [v(9), v(10), v(11)],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CRC-64/ECMA-182 bit by bit, straight from the definition (independent of the `crc` crate).
    fn bitwise_crc64_ecma_182(data: &[u8]) -> u64 {
        const POLY: u64 = 0x42F0_E1EB_A9EA_3693;
        let mut crc = 0u64;
        for &byte in data {
            crc ^= u64::from(byte) << 56;
            for _ in 0..8 {
                crc = if crc & (1 << 63) != 0 {
                    (crc << 1) ^ POLY
                } else {
                    crc << 1
                };
            }
        }
        crc
    }

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    #[test]
    fn crc_matches_the_check_value_and_the_bitwise_definition() {
        assert_eq!(crc64(b"123456789"), 0x6C40_DF5F_0B49_7347);
        assert_eq!(bitwise_crc64_ecma_182(b"123456789"), 0x6C40_DF5F_0B49_7347);
        assert_eq!(crc64(b""), 0);
        let mut data = Vec::new();
        let mut x = 0x1234_5678_9abc_def0u64;
        for len in 0..300 {
            assert_eq!(crc64(&data), bitwise_crc64_ecma_182(&data), "length {len}");
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            data.push(x as u8);
        }
    }

    #[test]
    fn message_matches_a_hand_computed_one() {
        // Rotation entries 1..9 row-major (not a rotation: the layout is what is checked), position
        // (10, -20, 300) mm, 1 700 000 000.5 s since 1970.
        let rotation = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]];
        let position_m = [0.010, -0.020, 0.300];
        let name = DeviceName::new("MagnetToTracker").unwrap();
        let message = encode_transform(&name, position_m, rotation, 1_700_000_000_500_000_000);
        let body = hex(
            "3f800000 40800000 40e00000 40000000 40a00000 41000000 40400000 40c00000 41100000 \
             41200000 c1a00000 43960000",
        );
        // The CRC below was computed with crcmod's CRC-64 as pyigtl defines it, over that body.
        let expected_crc = 0x8f7a_424c_b08b_20adu64;
        let header = hex("0001 \
             5452414e53464f524d000000 \
             4d61676e6574546f547261636b65720000000000 \
             6553f100 80000000 \
             0000000000000030 \
             8f7a424cb08b20ad");
        assert_eq!(header.len(), HEADER_LEN);
        assert_eq!(body.len(), TRANSFORM_BODY_LEN);
        assert_eq!(&message[..HEADER_LEN], &header[..]);
        assert_eq!(&message[HEADER_LEN..], &body[..]);
        assert_eq!(bitwise_crc64_ecma_182(&body), expected_crc);
        assert_eq!(crc64(&message[HEADER_LEN..]), expected_crc);

        let parsed = Header::parse(message[..HEADER_LEN].try_into().unwrap());
        assert_eq!(
            parsed,
            Header {
                version: 1,
                type_name: "TRANSFORM".into(),
                device_name: "MagnetToTracker".into(),
                timestamp: 0x6553_f100_8000_0000,
                body_size: 48,
                crc: expected_crc,
            }
        );
        let decoded = TransformBody::parse(message[HEADER_LEN..].try_into().unwrap());
        assert_eq!(
            decoded.rotation,
            [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]
        );
        assert_eq!(decoded.translation_mm, [10.0, -20.0, 300.0]);
    }

    #[test]
    fn rotation_goes_column_by_column() {
        // 90 degrees about z: x -> y. R21 = 1 must come second, R12 = -1 fourth.
        let rz = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let body = transform_body([0.0; 3], rz);
        let v: Vec<f32> = body
            .chunks_exact(4)
            .map(|c| f32::from_be_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(
            v,
            [0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        );
    }

    #[test]
    fn timestamp_is_32_32_fixed_point() {
        assert_eq!(igtl_timestamp(0), 0);
        assert_eq!(
            igtl_timestamp(1_700_000_000_250_000_000),
            0x6553_f100_4000_0000
        );
        assert_eq!(igtl_timestamp(1), 4); // 2^32 / 10^9 = 4.29, rounded down
        assert_eq!(igtl_timestamp(999_999_999), 0xffff_fffb);
        assert_eq!(igtl_timestamp(3_000_000_000), 3 << 32);
        for ns in [
            0,
            1,
            999_999_999,
            1_700_000_000_123_456_789,
            4_000_000_000_999_999_999,
        ] {
            assert_eq!(igtl_timestamp_to_ns(igtl_timestamp(ns)), ns);
        }
    }

    #[test]
    fn device_names_are_checked() {
        assert_eq!(DeviceName::default().as_str(), "MagnetToTracker");
        let twenty = "ABCDEFGHIJKLMNOPQRST";
        let name = DeviceName::new(twenty).unwrap();
        assert_eq!(name.padded(), twenty.as_bytes());
        assert_eq!(name.to_string(), twenty);
        assert_eq!(
            DeviceName::new("ABCDEFGHIJKLMNOPQRSTU"),
            Err(DeviceNameError::TooLong {
                name: "ABCDEFGHIJKLMNOPQRSTU".into(),
                len: 21
            })
        );
        assert_eq!(DeviceName::new(""), Err(DeviceNameError::Empty));
        assert!(matches!(
            DeviceName::new("Magnet\0"),
            Err(DeviceNameError::NotAscii { .. })
        ));
        assert!(matches!(
            DeviceName::new("Magnét"),
            Err(DeviceNameError::NotAscii { .. })
        ));
        let short = DeviceName::new("Tip").unwrap();
        assert_eq!(&short.padded()[..4], b"Tip\0");
    }
}
