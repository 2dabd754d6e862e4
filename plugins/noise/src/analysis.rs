//! One sensor's noise from a recording at rest: per axis, the per-sample sigma, the quantisation
//! step, the white noise left when the step's share is taken out, the Allan deviation and the
//! bias instability.

use crate::allan_deviation::{minimum, overlapping_allan_deviation, AllanPoint};
use crate::file::{AllanRow, SensorNoise};
use crate::quantisation::{quantisation_step, Step};

/// Fewest samples per sensor: with K samples the per-sample sigma from first differences has a
/// relative standard deviation of sqrt(3 / (4 K)), 2.7 % at 1000 (8 s at the Phidget's 125 Hz).
pub const MIN_SAMPLES: usize = 1000;

/// An interval this many times the median is a gap in the recording (a dropped sample).
const GAP_FACTOR: f64 = 1.5;

/// One axis's noise.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisNoise {
    /// Per-sample sigma of the readings, T: the Allan deviation at one sample interval, i.e.
    /// first differences over sqrt(2), so that a slow drift does not inflate it.
    pub measured: f64,
    /// The quantisation step the readings show, if any.
    pub step: Step,
    /// White noise, T per sample: `measured` with the step's q^2 / 12 taken out, as the noise
    /// model adds it back (0 when the readings dither less than uniform quantisation would).
    pub white: f64,
    /// The overlapping Allan deviation at octave averaging times, shortest first.
    pub allan: Vec<AllanPoint>,
    /// The Allan deviation's minimum.
    pub bias_instability: AllanPoint,
}

/// The noise of one axis's readings, equally spaced by `interval` s (at least 4 readings).
pub fn analyse_axis(readings: &[f64], interval: f64) -> AxisNoise {
    let allan = overlapping_allan_deviation(readings, interval);
    let measured = allan[0].deviation;
    let step = quantisation_step(readings);
    let q = step.size();
    let white = (measured * measured - q * q / 12.0).max(0.0).sqrt();
    let bias_instability = minimum(&allan).expect("at least one averaging time");
    AxisNoise {
        measured,
        step,
        white,
        allan,
        bias_instability,
    }
}

/// One sensor's recording at rest: its samples' times (ns, increasing) and readings (T,
/// sensor frame, raw). Refused below [`MIN_SAMPLES`], when the times are not one a reading and
/// increasing, or when an axis never changes.
pub fn analyse_sensor(
    id: &str,
    t_ns: &[u64],
    readings: &[[f64; 3]],
) -> Result<SensorNoise, String> {
    if t_ns.len() != readings.len() {
        return Err(format!(
            "sensor {id:?} has {} times for {} readings: one time a reading is needed",
            t_ns.len(),
            readings.len()
        ));
    }
    if let Some(k) = t_ns.windows(2).position(|w| w[1] <= w[0]) {
        return Err(format!(
            "sensor {id:?}: sample {} at {} ns is not after the one before it ({} ns); the \
             Allan deviation needs the recording in time order",
            k + 1,
            t_ns[k + 1],
            t_ns[k]
        ));
    }
    if readings.len() < MIN_SAMPLES {
        return Err(format!(
            "sensor {id:?} has {} samples; at least {MIN_SAMPLES} are needed (record longer at rest)",
            readings.len()
        ));
    }
    let mut intervals: Vec<u64> = t_ns.windows(2).map(|w| w[1] - w[0]).collect();
    intervals.sort_unstable();
    let median = intervals[intervals.len() / 2];
    let interval = median as f64 * 1e-9;
    let gaps = intervals
        .iter()
        .filter(|&&dt| dt as f64 > GAP_FACTOR * median as f64)
        .count();
    let axes: Vec<AxisNoise> = (0..3)
        .map(|axis| {
            let values: Vec<f64> = readings.iter().map(|b| b[axis]).collect();
            analyse_axis(&values, interval)
        })
        .collect();
    if let Some(axis) = axes.iter().position(|a| a.step == Step::Constant) {
        return Err(format!(
            "sensor {id:?} reads one value on axis {} in all {} samples: its noise is below its step, \
             which the data cannot show (give the sensor's noise in the rig from its datasheet)",
            ["x", "y", "z"][axis],
            readings.len()
        ));
    }
    let per_axis = |f: &dyn Fn(&AxisNoise) -> f64| [f(&axes[0]), f(&axes[1]), f(&axes[2])];
    let allan = axes[0]
        .allan
        .iter()
        .enumerate()
        .map(|(k, point)| AllanRow {
            tau: point.tau,
            averaged: point.averaged,
            deviation: per_axis(&|a| a.allan[k].deviation),
        })
        .collect();
    Ok(SensorNoise {
        id: id.to_string(),
        samples: readings.len(),
        interval,
        gaps,
        measured: per_axis(&|a| a.measured),
        white: per_axis(&|a| a.white),
        density: per_axis(&|a| a.white * interval.sqrt()),
        resolution: per_axis(&|a| a.step.size()),
        bias_instability: per_axis(&|a| a.bias_instability.deviation),
        bias_instability_tau: per_axis(&|a| a.bias_instability.tau),
        allan,
    })
}
