//! The live pipeline: sensor services publish every driver's readings on the rig's sample channel;
//! the tracker service assembles frames (the tracker crate's `FrameAssembler`, on the host clock), applies calibration, solves, and publishes poses on the
//! pose channel and to the configured sinks. Processes meet through iceoryx2 shared memory. It owns
//! the rig's `[live]` section ([`LiveConfig`]: frame policy, timeouts, skew, sinks). It does not
//! link the simulator: a simulated driver's world comes from the core's registry
//! (`magtrack_core::sensor::simulated_world`), filled by the sim crate when a program links it.

#![warn(missing_docs)]

pub mod config;
pub mod recording;
pub mod restart;
pub mod say;
pub mod sensor_service;
pub mod sinks;
pub mod tracker_service;

pub use config::{live, LiveConfig};
pub use magtrack_tracker::frames::{Frame, FramePolicy};

use std::time::Instant;

/// Monotonic nanoseconds since the first call in this process.
pub fn monotonic_ns() -> u64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    START.get_or_init(Instant::now).elapsed().as_nanos() as u64
}
