//! Sensor noise from the data, not the datasheet: `magtrack calibrate noise` measures each
//! sensor's white noise, quantisation step and Allan deviation from a recording at rest
//! ([`analysis`]), writes them to a file ([`mod@file`]), and the `noise` stage sets each sensor's
//! white noise and resolution from it, so that the tracker's weights, gate and bound use them.

#![warn(missing_docs)]

pub mod allan_deviation;
pub mod analysis;
pub mod file;
pub mod quantisation;

pub use analysis::{analyse_sensor, MIN_SAMPLES};
pub use file::{AllanRow, NoiseFile, SensorNoise};

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::sensor_entries::{entry_of_each_sensor, not_in_the_rig};
use magtrack_core::{Calibrator, Geometry, Invalid};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// The `noise` calibration stage: each sensor's measured white noise and step, applied to the
/// noise model the tracker weighs its readings by. It corrects no reading.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseStage {
    /// The file `magtrack calibrate noise` wrote, relative to the rig file's folder.
    pub file: PathBuf,
    /// Per sensor (rig order): the measured noise, once prepared.
    #[serde(skip)]
    measured: Vec<SensorNoise>,
}

magtrack_core::register_plugin! {
    kind: PluginKind::Calibrator,
    name: "noise",
    summary: "each sensor's white noise and quantisation step as measured at rest (`magtrack calibrate noise`), replacing the rig's for the tracker's weights, gate and bound",
    keys: &[
        KeyInfo { name: "file", kind: "path", default: "required", doc: "noise file from `magtrack calibrate noise`; every sensor of the rig must be in it" },
    ],
    example: "",
}

#[typetag::serde(name = "noise")]
impl Calibrator for NoiseStage {
    fn instance(&self) -> Box<dyn Calibrator> {
        Box::new(self.clone())
    }

    fn prepare(&mut self, sensor_ids: &[String], base_dir: &Path) -> Result<(), Invalid> {
        let path = base_dir.join(&self.file);
        let stored = NoiseFile::read(&path)
            .map_err(|e| Invalid::new("file", path.display(), e.to_string()))?;
        let entries = entry_of_each_sensor(
            sensor_ids,
            stored.sensors.iter().map(|s| s.id.as_str()),
            |_, id| not_in_the_rig(&path, sensor_ids, id),
            |id| {
                Invalid::new(
                    "file",
                    path.display(),
                    format!(
                        "has no noise for sensor {id:?}: record every sensor at rest and run \
                         `magtrack calibrate noise` again"
                    ),
                )
            },
        )?;
        self.measured = entries.iter().map(|&k| stored.sensors[k].clone()).collect();
        Ok(())
    }

    fn adjust(&self, geometry: &mut Geometry) {
        for (noise, measured) in geometry.noise.iter_mut().zip(&self.measured) {
            *noise = measured.noise_model(&*noise);
        }
    }

    fn describe(&self) -> String {
        format!(
            "sensor noise measured at rest from {} (white and step, largest axis)",
            self.file.display()
        )
    }
}

impl NoiseStage {
    /// The stage reading `file` (relative to the rig file's folder), to be prepared.
    pub fn new(file: impl Into<PathBuf>) -> NoiseStage {
        NoiseStage {
            file: file.into(),
            measured: Vec::new(),
        }
    }
}
