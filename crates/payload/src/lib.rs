//! The messages that cross process boundaries, defined once: plain `#[repr(C)]` data with explicit
//! type names, so a publisher and a subscriber built separately agree on them. SI units.

#![warn(missing_docs)]

use iceoryx2::prelude::ZeroCopySend;

pub mod sample_codec;

/// One magnetometer reading from a sensor driver.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("magtrack::Sample")]
#[repr(C)]
pub struct SamplePayload {
    /// Sensor index in rig order.
    pub sensor: u32,
    /// Unused, written as 0: fills the 4 bytes before `sequence` so the struct has no padding
    /// (48 bytes, every one a field's).
    pub reserved: u32,
    /// Per-sensor sequence number, from 0 when the driver starts; a gap means lost samples.
    pub sequence: u64,
    /// Time of the reading, ns (device time where the device has one).
    pub t_ns: u64,
    /// Flux density, T, sensor frame.
    pub field: [f64; 3],
}

/// One magnet's tracked pose in one frame (a frame of several magnets sends one each).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("magtrack::Pose")]
#[repr(C)]
pub struct PosePayload {
    /// Time of the frame, ns.
    pub t_ns: u64,
    /// Pose sequence number from the tracker's start.
    pub sequence: u64,
    /// The magnet's index in the rig.
    pub magnet: u32,
    /// Degrees of freedom of the frame's chi-square: readings minus unknowns.
    pub dof: u32,
    /// Tracked point, m, rig frame.
    pub position: [f64; 3],
    /// The magnet's axis as a unit quaternion (w, x, y, z): the rotation taking its z to the axis by
    /// the shortest arc (identity while the axis is +z, as when it is not estimated).
    pub orientation: [f64; 4],
    /// Moment magnitude, A m^2 (the configured one while strength is not estimated).
    pub strength: f64,
    /// The uniform background, T, rig frame (zero when not estimated).
    pub background: [f64; 3],
    /// Covariance of the magnet's state and the background, row-major 9 x 9 in the order x, y,
    /// z (m), the axis's two small angles (rad), strength (A m^2), background x, y, z (T); NaN
    /// for states not estimated, or when singular.
    pub covariance: [f64; 81],
    /// Chi-square of the fit.
    pub cost: f64,
    /// Solver iterations of the solve the pose came from.
    pub iterations: u32,
    /// The pose's status: `magtrack_core::Termination::code` (0-3 and 9, a filter's update, the successes; a number no
    /// termination has is to be read as a failure).
    pub status: u32,
    /// Bit k set when sensor k (k < 64) contributed to this frame.
    pub sensors: u64,
}
