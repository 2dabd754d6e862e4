//! A device's own timestamps put on the host clock ([`crate::clock::host_ns`]), for every driver
//! whose device stamps its readings (the serial boards' `t` column, the Phidget's milliseconds).

/// Turns device times into nanoseconds on the host clock (Unix epoch).
///
/// The first timed reading after a (re)connect anchors the device clock: it gets its host arrival
/// time, and every later reading that time plus the device time elapsed since the anchor, so the
/// device's own spacing is kept exactly. A device time that goes backwards (the device restarted,
/// its counter wrapped) re-anchors at that reading's arrival. Stamps never decrease, across
/// reconnects too. The device clock's drift against the host is not corrected.
#[derive(Debug, Clone, Default)]
pub struct DeviceClock {
    /// (device time, host ns) of the anchor.
    anchor: Option<(f64, u64)>,
    previous: Option<f64>,
    last_ns: u64,
}

impl DeviceClock {
    /// A clock not yet anchored, that has stamped nothing.
    pub fn new() -> Self {
        DeviceClock::default()
    }

    /// Forgets the anchor (the device may have restarted); stamps still never decrease.
    pub fn reset(&mut self) {
        self.anchor = None;
        self.previous = None;
    }

    /// The stamp of a reading without a device time that arrived at `arrival_ns`: its arrival,
    /// never before the last stamp. The anchor is kept.
    pub fn stamp_arrival(&mut self, arrival_ns: u64) -> u64 {
        self.last_ns = self.last_ns.max(arrival_ns);
        self.last_ns
    }

    /// The stamp of a reading carrying `device_time` (in the device's unit) that arrived at
    /// `arrival_ns`; `elapsed_ns` turns the device time elapsed since the anchor (never negative)
    /// into ns, rounded as the device's unit wants.
    pub fn stamp(
        &mut self,
        device_time: f64,
        arrival_ns: u64,
        elapsed_ns: impl FnOnce(f64) -> u64,
    ) -> u64 {
        let backwards = self.previous.is_some_and(|p| device_time < p);
        self.previous = Some(device_time);
        let t = match self.anchor {
            Some((t0, host0)) if !backwards => host0.saturating_add(elapsed_ns(device_time - t0)),
            _ => {
                let host0 = arrival_ns.max(self.last_ns);
                self.anchor = Some((device_time, host0));
                host0
            }
        };
        self.last_ns = self.last_ns.max(t);
        self.last_ns
    }
}

#[cfg(test)]
mod tests {
    use super::DeviceClock;

    /// Device times in whole ticks of 1 ms.
    fn ms(elapsed: f64) -> u64 {
        (elapsed * 1e6).round() as u64
    }

    #[test]
    fn anchors_at_the_first_arrival_keeps_the_device_spacing_and_never_goes_back() {
        let mut clock = DeviceClock::new();
        let host0 = 1_700_000_000_000_000_000;
        assert_eq!(clock.stamp(10.0, host0, ms), host0);
        // Arrival jitter does not move a stamp: 2.5 ms of device time is 2.5 ms.
        assert_eq!(clock.stamp(12.5, host0 + 9_000_000, ms), host0 + 2_500_000);
        // A reading without device time: its arrival, but never before the last stamp.
        assert_eq!(clock.stamp_arrival(host0 + 1), host0 + 2_500_000);
        assert_eq!(clock.stamp_arrival(host0 + 9_000_000), host0 + 9_000_000);
        // Still anchored: the next device time is measured from the anchor.
        assert_eq!(clock.stamp(20.0, host0, ms), host0 + 10_000_000);
        // Backwards: re-anchored at its arrival, here earlier than the last stamp, so at that.
        assert_eq!(clock.stamp(1.0, host0 + 5_000_000, ms), host0 + 10_000_000);
        assert_eq!(clock.stamp(4.0, 0, ms), host0 + 13_000_000);
        // After a reset: anchored anew at arrival.
        clock.reset();
        assert_eq!(clock.stamp(1e6, host0 + 50_000_000, ms), host0 + 50_000_000);
        assert_eq!(clock.stamp(1e6 + 1.0, 0, ms), host0 + 51_000_000);
    }
}
