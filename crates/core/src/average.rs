//! Averaging over a time window: the background window, and the per-position averaging of
//! calibration data (the seed study: 4 s at 125 Hz per peg-board position).

use crate::time::secs_since;
use nalgebra::Vector3;

/// Running mean and spread of readings within a window that starts at the first reading.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WindowMean {
    /// The first reading's time, ns.
    start_ns: Option<u64>,
    count: usize,
    sum: Vector3<f64>,
    sum_squares: Vector3<f64>,
}

impl WindowMean {
    /// Adds `field` at time `t_ns` (ns) if it falls within `window` seconds of the first reading
    /// (or before it); returns whether it was added.
    pub fn add_within(&mut self, t_ns: u64, field: &Vector3<f64>, window: f64) -> bool {
        let start_ns = *self.start_ns.get_or_insert(t_ns);
        if secs_since(t_ns, start_ns) >= window {
            return false;
        }
        self.add(field);
        true
    }

    /// Adds one reading regardless of time.
    pub fn add(&mut self, field: &Vector3<f64>) {
        self.count += 1;
        self.sum += field;
        self.sum_squares += field.component_mul(field);
    }

    /// How many readings were added.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The mean, once anything was added.
    pub fn mean(&self) -> Option<Vector3<f64>> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }

    /// Per-axis sample standard deviation (0 with fewer than two readings).
    pub fn std(&self) -> Vector3<f64> {
        if self.count < 2 {
            return Vector3::zeros();
        }
        let n = self.count as f64;
        let mean = self.sum / n;
        ((self.sum_squares - mean.component_mul(&mean) * n) / (n - 1.0)).map(|v| v.max(0.0).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_spread_over_a_window() {
        let mut w = WindowMean::default();
        let second = 1_000_000_000;
        for (k, v) in [1.0, 3.0, 5.0, 7.0].iter().enumerate() {
            assert!(w.add_within(10 * second + k as u64 * second, &Vector3::repeat(*v), 4.0));
        }
        assert!(!w.add_within(14 * second, &Vector3::repeat(100.0), 4.0));
        // A reading older than the first is within the window, not 584 years after it.
        assert!(w.add_within(9 * second, &Vector3::repeat(4.0), 4.0));
        assert_eq!(w.count(), 5);
        assert_eq!(w.mean().unwrap(), Vector3::repeat(4.0));
        let expected = (20.0f64 / 4.0).sqrt();
        assert!((w.std().x - expected).abs() < 1e-12);
    }
}
