//! The calibration file: one `[[sensors]]` table per sensor with its correction (`id`, `bias`,
//! `matrix`) and, when the file was written by this crate, the fit's diagnostics. The diagnostics
//! are optional, so that a correction from another tool (a vendor's, or MATLAB's `magcal` as
//! `matrix = A^T`) needs only the three keys.

use crate::fit::EllipsoidFit;
use magtrack_core::{data_file, InputError};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::Path;

/// A calibration file as written: one table per sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// The `[[sensors]]` tables, one per calibrated sensor.
    pub sensors: Vec<StoredCalibration>,
}

/// One sensor's calibration in a file. All values SI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoredCalibration {
    /// The sensor's id, as in the rig config.
    pub id: String,
    /// b, T, sensor frame.
    pub bias: [f64; 3],
    /// A, by rows: the corrected reading is `matrix (raw - bias)`.
    pub matrix: [[f64; 3]; 3],
    /// F, T.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected_magnitude: Option<f64>,
    /// RMS of `|raw| - F`, T.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_before: Option<f64>,
    /// RMS of `|A (raw - b)| - F`, T.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_after: Option<f64>,
    /// See [`EllipsoidFit::condition`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub condition: Option<f64>,
    /// Number of samples fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<usize>,
    /// What was weak about the fit (empty when nothing was, or the file does not say).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl StoredCalibration {
    /// The table for sensor `id` calibrated by `fit`, with all its diagnostics.
    pub fn of(id: &str, fit: &EllipsoidFit) -> StoredCalibration {
        StoredCalibration {
            id: id.to_string(),
            bias: fit.bias.into(),
            matrix: [0, 1, 2].map(|i| [0, 1, 2].map(|j| fit.matrix[(i, j)])),
            expected_magnitude: Some(fit.expected_magnitude),
            residual_before: Some(fit.residual_before),
            residual_after: Some(fit.residual_after),
            condition: Some(fit.condition),
            samples: Some(fit.samples),
            warnings: fit.warnings.clone(),
        }
    }

    /// The correction: bias b (T) and matrix A of `v = A (raw - b)`.
    pub fn correction(&self) -> (Vector3<f64>, Matrix3<f64>) {
        (
            Vector3::from(self.bias),
            Matrix3::from_fn(|i, j| self.matrix[i][j]),
        )
    }

    /// Checks the values of table `index`; the message names the key path, the value and the id.
    fn check(&self, index: usize) -> Result<(), String> {
        let id = &self.id;
        let key = |name: &str| format!("key `sensors[{index}].{name}` (sensor {id:?})");
        if id.trim().is_empty() {
            return Err(format!("key `sensors[{index}].id`: the id is empty"));
        }
        if let Some(axis) = self.bias.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "{}: {} is not finite",
                key(&format!("bias[{axis}]")),
                self.bias[axis]
            ));
        }
        if self.matrix.iter().flatten().any(|v| !v.is_finite()) {
            return Err(format!(
                "{}: {:?} is not finite",
                key("matrix"),
                self.matrix
            ));
        }
        let singular = self.correction().1.singular_values();
        // (The entries are finite, so are the singular values.)
        if singular.min() <= 1e-9 * singular.max() {
            return Err(format!("{}: {:?} is singular", key("matrix"), self.matrix));
        }
        if let Some(f) = self.expected_magnitude {
            if !(f.is_finite() && f > 0.0) {
                return Err(format!(
                    "{}: {f} must be positive and finite (T)",
                    key("expected_magnitude")
                ));
            }
        }
        for (name, value) in [
            ("residual_before", self.residual_before),
            ("residual_after", self.residual_after),
            ("condition", self.condition),
        ] {
            if let Some(value) = value {
                if !(value.is_finite() && value >= 0.0) {
                    return Err(format!(
                        "{}: {value} must be finite and not negative",
                        key(name)
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Writes the calibrations of several sensors (id, fit) to a TOML file.
pub fn write_file(path: &Path, fits: &[(String, EllipsoidFit)]) -> Result<(), InputError> {
    let file = CalibrationFile {
        sensors: fits
            .iter()
            .map(|(id, fit)| StoredCalibration::of(id, fit))
            .collect(),
    };
    data_file::write_toml(
        path,
        "Hard- and soft-iron calibration per sensor: corrected = matrix (raw - bias), all values \
         SI (T).\nWritten by magtrack-ellipsoid (ellipsoid fit after Li & Griffiths 2004, refined \
         to the geometric fit).",
        &file,
    )
}

/// Reads a calibration file: its tables, in file order. Refuses unknown keys, duplicate ids and
/// values a correction cannot use (non-finite, a singular matrix); the message names the file,
/// the key path and the value.
pub fn read_file(path: &Path) -> Result<Vec<StoredCalibration>, InputError> {
    let format = |message: String| InputError::Data {
        file: path.to_path_buf(),
        message,
    };
    let file: CalibrationFile = data_file::read_toml(path)?;
    if file.sensors.is_empty() {
        return Err(format(
            "the file calibrates no sensor ([[sensors]] is empty)".into(),
        ));
    }
    let mut ids = HashSet::new();
    for (index, stored) in file.sensors.iter().enumerate() {
        stored.check(index).map_err(format)?;
        if !ids.insert(stored.id.as_str()) {
            return Err(format(format!(
                "key `sensors[{index}].id`: sensor id {:?} appears twice",
                stored.id
            )));
        }
    }
    Ok(file.sensors)
}
