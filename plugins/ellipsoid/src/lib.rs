//! Hard- and soft-iron calibration of each magnetometer (the seed study's first calibration step):
//! rotate the sensor through many orientations away from the magnet, fit an ellipsoid to its
//! readings ([`fit::fit_ellipsoid`]: Li & Griffiths' algebraic fit refined to the geometric,
//! maximum-likelihood one), store the result ([`write_file`]) and let the `ellipsoid` calibration
//! stage apply `v = A (raw - b)` to every later reading. [`wmm::wmm_magnitude`] gives the expected
//! field magnitude F from the World Magnetic Model.
//!
//! A rig uses a stored calibration with
//!
//! ```toml
//! [[calibration]]
//! type = "ellipsoid"
//! file = "cal.toml"      # relative to the rig file's folder
//! ```
//!
//! The file holds one `[[sensors]]` table per calibrated sensor:
//!
//! ```toml
//! [[sensors]]
//! id = "left"                          # a sensor id of the rig
//! bias = [1.2e-6, -3.0e-7, 4.0e-7]     # b, T, sensor frame
//! matrix = [[1.01, 0.002, 0.0], [0.002, 0.98, 0.001], [0.0, 0.001, 1.0]]   # A, rows
//! # The fit's diagnostics, all optional (a correction from another tool needs only the above):
//! expected_magnitude = 5.5e-5          # F, T
//! residual_before = 2.1e-6             # RMS of |raw| - F, T
//! residual_after = 1.0e-7              # RMS of |A (raw - b)| - F, T
//! condition = 2.6                      # see EllipsoidFit::condition
//! samples = 500
//! warnings = []                        # what was weak about the fit
//! ```
//!
//! `matrix` acts on column vectors. A MATLAB `magcal` result, which uses row vectors
//! (`C = (D - b) A`), goes in as `matrix = A^T`.
//!
//! Sensors of the rig that the file does not name are left uncorrected (the stage says so in its
//! description); a sensor id in the file that the rig does not have is an error.

#![warn(missing_docs)]

pub mod file;
pub mod fit;
mod refine;
pub mod wmm;

pub use file::{read_file, write_file, CalibrationFile, StoredCalibration};
pub use fit::{
    check_finite, check_saturation, fit_ellipsoid, fit_ellipsoid_algebraic, fit_ellipsoid_with,
    EllipsoidFit, FitError, FitOptions,
};
pub use wmm::wmm_magnitude;

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::sensor_entries::sensor_of_each_entry;
use magtrack_core::{Calibrator, Invalid};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// The `ellipsoid` calibration stage: applies a stored hard- and soft-iron calibration.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ellipsoid {
    /// The calibration file, relative to the rig file's folder.
    pub file: PathBuf,
    /// Per rig sensor (rig order): bias and matrix, when the file calibrates it.
    #[serde(skip)]
    corrections: Vec<Option<(Vector3<f64>, Matrix3<f64>)>>,
    /// Rig ids the file calibrates, and those it leaves uncorrected.
    #[serde(skip)]
    calibrated: Vec<String>,
    #[serde(skip)]
    uncorrected: Vec<String>,
    #[serde(skip)]
    prepared: bool,
}

impl Ellipsoid {
    /// A stage for `file` (prepare it before use).
    pub fn new(file: impl Into<PathBuf>) -> Ellipsoid {
        Ellipsoid {
            file: file.into(),
            corrections: Vec::new(),
            calibrated: Vec::new(),
            uncorrected: Vec::new(),
            prepared: false,
        }
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Calibrator,
    name: "ellipsoid",
    summary: "hard- and soft-iron correction per sensor, A (raw - b), from an ellipsoid fit of rotation data (Li & Griffiths 2004) stored in a file",
    keys: &[
        KeyInfo { name: "file", kind: "path", default: "required", doc: "calibration file ([[sensors]] with id, bias, matrix, ...), relative to the rig file; rig sensors it does not name stay uncorrected" },
    ],
    example: "",
}

#[typetag::serde(name = "ellipsoid")]
impl Calibrator for Ellipsoid {
    fn instance(&self) -> Box<dyn Calibrator> {
        // Nothing is learned from the stream: a copy is a fresh instance.
        Box::new(self.clone())
    }

    fn prepare(&mut self, sensor_ids: &[String], base_dir: &Path) -> Result<(), Invalid> {
        let path = base_dir.join(&self.file);
        let stored =
            read_file(&path).map_err(|e| Invalid::new("file", path.display(), e.to_string()))?;
        let mut corrections = vec![None; sensor_ids.len()];
        let indices = sensor_of_each_entry(
            sensor_ids,
            stored.iter().map(|table| table.id.as_str()),
            |_, id| {
                Invalid::new(
                    "file",
                    path.display(),
                    format!(
                        "sensor id {id:?} in the calibration file is not in the rig (rig sensors: {})",
                        sensor_ids.join(", ")
                    ),
                )
            },
        )?;
        for (table, index) in stored.iter().zip(indices) {
            corrections[index] = Some(table.correction());
        }
        let (calibrated, uncorrected): (Vec<_>, Vec<_>) = sensor_ids
            .iter()
            .zip(&corrections)
            .partition(|(_, c)| c.is_some());
        self.calibrated = calibrated.into_iter().map(|(id, _)| id.clone()).collect();
        self.uncorrected = uncorrected.into_iter().map(|(id, _)| id.clone()).collect();
        self.corrections = corrections;
        self.prepared = true;
        Ok(())
    }

    fn correct(&self, sensor: usize, field: &mut Vector3<f64>) {
        if let Some(Some((bias, matrix))) = self.corrections.get(sensor) {
            *field = matrix * (*field - bias);
        }
    }

    /// A hard- and soft-iron correction, ours or a vendor's, is fitted to raw readings: it
    /// applies first, before any other stage.
    fn learned_after(&self) -> Option<&[String]> {
        Some(&[])
    }

    fn describe(&self) -> String {
        if !self.prepared {
            return format!(
                "ellipsoid (hard/soft iron) from {} (unprepared)",
                self.file.display()
            );
        }
        let mut text = format!(
            "ellipsoid (hard/soft iron) from {} for sensor{} {}",
            self.file.display(),
            if self.calibrated.len() == 1 { "" } else { "s" },
            self.calibrated.join(", ")
        );
        if !self.uncorrected.is_empty() {
            text.push_str(&format!(
                "; not in the file, uncorrected: {}",
                self.uncorrected.join(", ")
            ));
        }
        text
    }
}

#[cfg(test)]
mod tests;
