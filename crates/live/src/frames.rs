//! Frame assembly: which samples are solved together.

use crate::config::FramePolicy;
use magtrack_core::SensorReading;
use nalgebra::Vector3;

/// A frame: its time and one reading per contributing sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub t_ns: u64,
    pub readings: Vec<SensorReading>,
}

/// Collects samples into frames by the configured policy. Which sensors are live (expected in a
/// frame) is the caller's knowledge, passed to every call.
#[derive(Debug)]
pub struct FrameAssembler {
    policy: FramePolicy,
    /// Window policy: the frame being filled (start time, readings); latest policy: the newest
    /// reading of each sensor.
    pending: Vec<Option<(u64, Vector3<f64>)>>,
    start: Option<u64>,
    /// Latest policy: when the next frame is due, ns (host clock).
    next_due: u64,
    /// A returned frame's buffer, reused so assembling a frame allocates nothing.
    spare: Vec<SensorReading>,
    /// Window policy: how far beyond the window a sample still joins the frame, ns (`[live] skew`).
    skew_ns: u64,
}

impl FrameAssembler {
    pub fn new(policy: FramePolicy, sensors: usize) -> Self {
        FrameAssembler {
            policy,
            pending: vec![None; sensors],
            start: None,
            next_due: 0,
            spare: Vec::with_capacity(sensors),
            skew_ns: 0,
        }
    }

    /// Tolerates clocks that disagree by up to `skew` s between the hosts of the sensors (the
    /// window policy's window widened by it; the latest policy does not look at sample times).
    pub fn with_skew(mut self, skew: f64) -> Self {
        self.skew_ns = (skew.max(0.0) * 1e9) as u64;
        self
    }

    /// Adds a sample; returns the frames it completes (the window policy closes the pending frame
    /// when every live sensor has reported or when a sample falls past its window).
    pub fn push(
        &mut self,
        sensor: usize,
        t_ns: u64,
        field: Vector3<f64>,
        live: &[bool],
    ) -> Option<Frame> {
        match self.policy {
            FramePolicy::Latest { .. } => {
                self.pending[sensor] = Some((t_ns, field));
                None
            }
            FramePolicy::Window { window } => {
                let window_ns = (window.si * 1e9) as u64 + self.skew_ns;
                let mut done = None;
                if let Some(start) = self.start {
                    let outside = t_ns > start + window_ns || t_ns + window_ns < start;
                    if outside || self.pending[sensor].is_some() {
                        done = self.take();
                    }
                }
                self.start.get_or_insert(t_ns);
                self.pending[sensor] = Some((t_ns, field));
                let complete = self
                    .pending
                    .iter()
                    .zip(live)
                    .all(|(p, &is_live)| p.is_some() || !is_live);
                if complete && done.is_none() {
                    return self.take();
                }
                done
            }
        }
    }

    /// Called regularly with the host clock: the latest policy emits a frame when one is due.
    pub fn poll(&mut self, now_ns: u64) -> Option<Frame> {
        match self.policy {
            FramePolicy::Latest { rate } => {
                let period = (1e9 / rate.si) as u64;
                if now_ns < self.next_due {
                    return None;
                }
                let t_ns = self.pending.iter().flatten().map(|(t, _)| *t).max()?;
                self.next_due = now_ns + period;
                let mut readings = std::mem::take(&mut self.spare);
                readings.extend(
                    self.pending
                        .iter()
                        .enumerate()
                        .filter_map(|(k, p)| p.map(|(_, b)| SensorReading::new(k, b))),
                );
                Some(Frame { t_ns, readings })
            }
            FramePolicy::Window { .. } => None,
        }
    }

    /// Closes the pending window frame, if any (e.g. when a sensor was declared lost).
    pub fn flush(&mut self) -> Option<Frame> {
        match self.policy {
            FramePolicy::Window { .. } => self.take(),
            FramePolicy::Latest { .. } => None,
        }
    }

    /// Forgets a sensor's latest reading (it was declared lost).
    pub fn forget(&mut self, sensor: usize) {
        if matches!(self.policy, FramePolicy::Latest { .. }) {
            self.pending[sensor] = None;
        }
    }

    /// Hands a solved frame's buffer back for the next frame.
    pub fn recycle(&mut self, frame: Frame) {
        let mut readings = frame.readings;
        readings.clear();
        self.spare = readings;
    }

    fn take(&mut self) -> Option<Frame> {
        let start = self.start.take()?;
        let mut readings = std::mem::take(&mut self.spare);
        let filled = self.pending.iter_mut().enumerate();
        readings
            .extend(filled.filter_map(|(k, p)| p.take().map(|(_, b)| SensorReading::new(k, b))));
        if readings.is_empty() {
            self.spare = readings;
            return None;
        }
        Some(Frame {
            t_ns: start,
            readings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use magtrack_core::units::{Frequency, Time};

    fn b(v: f64) -> Vector3<f64> {
        Vector3::repeat(v)
    }

    fn r(sensor: usize, v: f64) -> SensorReading {
        SensorReading::new(sensor, b(v))
    }

    #[test]
    fn window_frames_close_when_complete_or_passed() {
        let mut a = FrameAssembler::new(
            FramePolicy::Window {
                window: Time::new(0.004),
            },
            2,
        );
        let live = [true, true];
        assert!(a.push(0, 1_000_000, b(1.0), &live).is_none());
        let frame = a.push(1, 1_001_000, b(2.0), &live).unwrap();
        assert_eq!(frame.t_ns, 1_000_000);
        assert_eq!(frame.readings, vec![r(0, 1.0), r(1, 2.0)]);
        // Sensor 1 is late: the next sample of sensor 0 past the window closes the frame alone.
        assert!(a.push(0, 9_000_000, b(3.0), &live).is_none());
        let frame = a.push(0, 20_000_000, b(4.0), &live).unwrap();
        assert_eq!(frame.readings, vec![r(0, 3.0)]);
        // A lost sensor is not waited for.
        let frame = a.push(1, 20_001_000, b(5.0), &[true, true]).unwrap();
        assert_eq!(frame.readings.len(), 2);
        let frame = a.push(0, 30_000_000, b(6.0), &[true, false]).unwrap();
        assert_eq!(frame.readings, vec![r(0, 6.0)]);
    }

    #[test]
    fn a_skew_lets_a_late_clock_join_the_frame() {
        let window = FramePolicy::Window {
            window: Time::new(0.004),
        };
        let live = [true, true];
        // Sensor 1's host runs 6 ms behind: without the skew its samples are frames of their own.
        let mut strict = FrameAssembler::new(window, 2);
        assert!(strict.push(0, 10_000_000, b(1.0), &live).is_none());
        let alone = strict.push(1, 4_000_000, b(2.0), &live).unwrap();
        assert_eq!(alone.readings, vec![r(0, 1.0)]);
        let mut tolerant = FrameAssembler::new(window, 2).with_skew(0.003);
        assert!(tolerant.push(0, 10_000_000, b(1.0), &live).is_none());
        let joint = tolerant.push(1, 4_000_000, b(2.0), &live).unwrap();
        assert_eq!(joint.readings, vec![r(0, 1.0), r(1, 2.0)]);
    }

    #[test]
    fn latest_frames_come_at_the_rate() {
        let mut a = FrameAssembler::new(
            FramePolicy::Latest {
                rate: Frequency::new(100.0),
            },
            2,
        );
        assert!(a.poll(0).is_none(), "nothing received yet");
        a.push(0, 5, b(1.0), &[true, true]);
        a.push(1, 6, b(2.0), &[true, true]);
        let frame = a.poll(1).unwrap();
        assert_eq!(frame.readings.len(), 2);
        assert_eq!(frame.t_ns, 6);
        assert!(a.poll(2).is_none(), "next one is due 10 ms later");
        a.forget(1);
        let frame = a.poll(10_000_002).unwrap();
        assert_eq!(frame.readings, vec![r(0, 1.0)]);
    }
}
