//! The host clock: nanoseconds since the Unix epoch (`CLOCK_REALTIME`). Every driver stamps its
//! readings with it, so frames are assembled across sensors and processes on one time base, and
//! OpenIGTLink carries wall-clock time. A device's own timestamps are put on it by
//! [`crate::device_clock::DeviceClock`].

use std::time::{SystemTime, UNIX_EPOCH};

/// Now, in nanoseconds since the Unix epoch (0 if the clock is set before 1970).
pub fn host_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_host_clock_is_unix_time_in_nanoseconds() {
        let a = super::host_ns();
        let seconds = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs();
        let b = super::host_ns();
        assert!(a <= b);
        // 2020 or later, and the same second as the standard library's (within one).
        assert!(a > 1_577_836_800_000_000_000);
        assert!((b / 1_000_000_000).abs_diff(seconds) <= 1);
    }
}
