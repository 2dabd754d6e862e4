//! The live pipeline: sensor services publish every driver's readings on the rig's sample channel;
//! the tracker service assembles frames, applies calibration, solves, and publishes poses on the
//! pose channel and to the configured sinks. Processes meet through iceoryx2 shared memory.

pub mod frames;
pub mod recording;
pub mod say;
pub mod sensor_service;
pub mod sinks;
pub mod tracker_service;

use std::time::Instant;

/// Monotonic nanoseconds since the first call in this process.
pub fn monotonic_ns() -> u64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    START.get_or_init(Instant::now).elapsed().as_nanos() as u64
}
