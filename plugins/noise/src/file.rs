//! The noise file `magtrack calibrate noise` writes and the `noise` stage reads: per sensor and
//! axis what the recording at rest showed, SI (T, s).

use magtrack_core::sensor::NoiseModel;
use magtrack_core::{data_file, InputError};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A noise file: one `[[sensors]]` table per sensor recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseFile {
    /// The sensors' noise, one table each.
    pub sensors: Vec<SensorNoise>,
}

/// One sensor's noise; every `[f64; 3]` is per axis (x, y, z of the sensor frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNoise {
    /// The sensor's id, as in the rig config.
    pub id: String,
    /// Samples in the recording.
    pub samples: usize,
    /// Median sample interval, s.
    pub interval: f64,
    /// Intervals over 1.5 times the median (dropped samples).
    pub gaps: usize,
    /// Per-sample sigma of the readings (Allan deviation at one interval), T.
    pub measured: [f64; 3],
    /// White noise per sample with the quantisation's q^2 / 12 taken out, T.
    pub white: [f64; 3],
    /// White noise density, T / sqrt(Hz): white times sqrt(interval) (IEEE 952's N, with
    /// sigma_A(tau) = N / sqrt(tau)).
    pub density: [f64; 3],
    /// Quantisation step, T; 0 where the readings are on no lattice.
    pub resolution: [f64; 3],
    /// The Allan deviation's minimum, T, and its averaging time, s.
    pub bias_instability: [f64; 3],
    /// The averaging time at which the Allan deviation is least, s.
    pub bias_instability_tau: [f64; 3],
    /// The overlapping Allan deviation over octave averaging times.
    pub allan: Vec<AllanRow>,
}

/// The Allan deviation of all three axes at one averaging time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AllanRow {
    /// Averaging time, s.
    pub tau: f64,
    /// Samples averaged.
    pub averaged: usize,
    /// Allan deviation per axis, T.
    pub deviation: [f64; 3],
}

impl SensorNoise {
    /// The noise model the tracker weighs this sensor by: one white noise and one step for all
    /// three axes (the model has one of each), the largest axis's, so that no axis is weighed
    /// as better than it measured; the model error kept from the rig's `noise`.
    pub fn noise_model(&self, rig: &NoiseModel) -> NoiseModel {
        let largest = |v: &[f64; 3]| v.iter().copied().fold(0.0, f64::max);
        NoiseModel {
            white: largest(&self.white),
            resolution: largest(&self.resolution),
            ..*rig
        }
    }
}

impl NoiseFile {
    /// Reads a file and refuses what would give the tracker a wrong or infinite weight: a value
    /// that is not finite or is negative, or a sensor whose noise is zero on every count.
    pub fn read(path: &Path) -> Result<NoiseFile, InputError> {
        let file: NoiseFile = data_file::read_toml(path)?;
        let refuse = |message: String| InputError::Data {
            file: path.to_path_buf(),
            message,
        };
        for (k, s) in file.sensors.iter().enumerate() {
            for (key, values) in [
                ("white", &s.white),
                ("resolution", &s.resolution),
                ("measured", &s.measured),
            ] {
                if !values.iter().all(|v| v.is_finite() && *v >= 0.0) {
                    return Err(refuse(format!(
                        "key `sensors[{k}].{key}` (sensor {:?}): {values:?} must be finite and not negative",
                        s.id
                    )));
                }
            }
            if s.noise_model(&NoiseModel::white(0.0, 0.0)).sigma() <= 0.0 {
                return Err(refuse(format!(
                    "key `sensors[{k}]` (sensor {:?}): white and resolution are zero on every axis: \
                     a reading without noise would get an infinite weight",
                    s.id
                )));
            }
        }
        Ok(file)
    }

    /// Writes the file as TOML, with a header saying what it holds and how a rig takes it.
    pub fn write(&self, path: &Path) -> Result<(), InputError> {
        data_file::write_toml(
            path,
            "Sensor noise per sensor and axis (T, s), measured at rest, written by magtrack calibrate noise.\n\
             A rig takes it with [[calibration]] type = \"noise\", file = \"<this file>\".",
            self,
        )
    }
}
