//! The calibrator `rig`: applies a calibration file to the geometry the tracker assumes and to
//! the readings.

use crate::report::{RigCalibration, SensorCalibration};
use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::sensor_entries::entry_of_each_sensor;
use magtrack_core::{Calibrator, Geometry, Invalid};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[[calibration]] type = "rig", file = "..."`: a calibration written by
/// [`crate::calibrate_rig`] ([`RigCalibration::write_file`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigCalibrationStage {
    /// The calibration file, relative to the rig file's folder.
    pub file: PathBuf,
    /// Whose noise the tracker weighs the readings by: the rig's sensors' (`rig`, default), or
    /// what the calibration learned from its residuals (`calibrated`).
    #[serde(default)]
    pub noise: NoiseSource,
    #[serde(skip)]
    prepared: Option<Prepared>,
}

/// Where the tracker's noise model comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseSource {
    /// Each sensor's `noise` in the rig file.
    #[default]
    Rig,
    /// The calibration's learned noise (`calibrate rig --learn-noise`).
    Calibrated,
}

#[derive(Debug, Clone)]
struct Prepared {
    path: PathBuf,
    calibration: RigCalibration,
    /// Rig sensor index -> index in the calibration's sensors.
    rig_to_calibration: Vec<usize>,
}

magtrack_core::register_plugin! {
    kind: PluginKind::Calibrator,
    name: "rig",
    summary: "joint peg-board rig calibration (seed Eq. 7-8): sensor offsets, rotations and per-axis scales, magnet moment and offset, from a calibration file",
    keys: &[
        KeyInfo { name: "file", kind: "path", default: "required", doc: "calibration TOML written by magtrack-rig-calibration, relative to the rig file" },
        KeyInfo { name: "noise", kind: "\"rig\" | \"calibrated\"", default: "rig", doc: "weigh readings by the rig's sensor noise, or by the white noise and relative model error the calibration learned from its residuals" },
    ],
    example: "",
}

impl RigCalibrationStage {
    /// A stage for `file` (resolved against the rig's folder by `prepare`).
    pub fn new(file: impl Into<PathBuf>) -> Self {
        RigCalibrationStage {
            file: file.into(),
            noise: NoiseSource::Rig,
            prepared: None,
        }
    }

    /// The loaded calibration, once prepared.
    pub fn calibration(&self) -> Option<&RigCalibration> {
        self.prepared.as_ref().map(|p| &p.calibration)
    }

    fn prepared(&self) -> &Prepared {
        self.prepared
            .as_ref()
            .expect("the rig calibration stage is used before `prepare` loaded its file")
    }

    fn sensor(&self, index: usize) -> &SensorCalibration {
        let p = self.prepared();
        &p.calibration.sensors[p.rig_to_calibration[index]]
    }
}

#[typetag::serde(name = "rig")]
impl Calibrator for RigCalibrationStage {
    /// The stage learns nothing from the stream: a copy is a fresh instance.
    fn instance(&self) -> Box<dyn Calibrator> {
        Box::new(self.clone())
    }

    fn prepare(&mut self, sensor_ids: &[String], base_dir: &Path) -> Result<(), Invalid> {
        let path = base_dir.join(&self.file);
        let calibration = RigCalibration::read_file(&path)
            .map_err(|e| Invalid::new("file", path.display(), e.to_string()))?;
        let rig_to_calibration = entry_of_each_sensor(
            sensor_ids,
            calibration.sensors.iter().map(|s| s.id.as_str()),
            |j, id| {
                Invalid::new(
                    "file",
                    format!("{id:?}"),
                    format!(
                        "sensor id {id:?} (sensors[{j}].id of {}) is not a sensor of this rig \
                         (rig sensors: {})",
                        path.display(),
                        sensor_ids.join(", ")
                    ),
                )
            },
            |id| {
                Invalid::new(
                    "file",
                    format!("{id:?}"),
                    format!(
                        "rig sensor {id:?} has no entry in {}: a rig calibration is one \
                         joint fit in one gauge and applies to all of the rig's sensors",
                        path.display()
                    ),
                )
            },
        )?;
        if let Some((s, sweep)) = calibration
            .sweeps
            .iter()
            .enumerate()
            .find(|(_, sweep)| sweep.fields.len() != calibration.sensors.len())
        {
            return Err(Invalid::new(
                "file",
                path.display(),
                format!(
                    "sweeps[{s}].fields has {} entries for {} sensors",
                    sweep.fields.len(),
                    calibration.sensors.len()
                ),
            ));
        }
        if self.noise == NoiseSource::Calibrated && calibration.learned_noise().is_none() {
            return Err(Invalid::new(
                "noise",
                "\"calibrated\"",
                format!(
                    "{} has no learned noise: calibrate with `magtrack calibrate rig                      --learn-noise`, or weigh by the rig's noise (noise = \"rig\")",
                    path.display()
                ),
            ));
        }
        self.prepared = Some(Prepared {
            path,
            calibration,
            rig_to_calibration,
        });
        Ok(())
    }

    /// Sensor position += e_i, rotation = R0 * Rcorr_i, moment = m H, magnet offset = e_mag
    /// (magnet frame); with `noise = "calibrated"`, the learned noise.
    fn adjust(&self, geometry: &mut Geometry) {
        let p = self.prepared();
        assert_eq!(
            geometry.sensors.len(),
            p.rig_to_calibration.len(),
            "the geometry has a different number of sensors than the rig the stage was prepared for"
        );
        for (i, pose) in geometry.sensors.iter_mut().enumerate() {
            let s = self.sensor(i);
            pose.position += Vector3::from(s.position_offset);
            pose.rotation *= s.rotation_matrix();
        }
        geometry.moment = p.calibration.moment();
        geometry.magnet_offset = Vector3::from(p.calibration.magnet_offset);
        if self.noise == NoiseSource::Calibrated {
            let learned = p
                .calibration
                .learned_noise()
                .expect("prepare checked that the file has learned noise");
            for (i, noise) in geometry.noise.iter_mut().enumerate() {
                *noise = learned[p.rig_to_calibration[i]];
            }
        }
    }

    /// reading <- diag(s_i) (reading - f_i): f_i the sweeps' mean, where the calibration has
    /// sweeps.
    fn correct(&self, sensor: usize, field: &mut Vector3<f64>) {
        let s = self.sensor(sensor);
        *field = (*field - Vector3::from(s.field)).component_mul(&Vector3::from(s.scale));
    }

    /// As [`correct`](Self::correct), with f_i the constant field of the sweep `t_ns` falls in
    /// (its mean plus the field of that sweep's ambient gradient at the sensor).
    fn correct_at(&self, sensor: usize, t_ns: u64, field: &mut Vector3<f64>) {
        let p = self.prepared();
        if let Some(sweep) = p.calibration.sweep_at(t_ns) {
            *field -= Vector3::from(sweep.fields[p.rig_to_calibration[sensor]]);
        }
        self.correct(sensor, field);
    }

    fn learned_after(&self) -> Option<&[String]> {
        self.prepared.as_ref()?.calibration.learned_after.as_deref()
    }

    /// Its rows are peg readings minus the background reading, unless it estimated each
    /// sensor's constant field from raw readings.
    fn learned_from_differences(&self) -> bool {
        !self
            .prepared
            .as_ref()
            .is_some_and(|p| p.calibration.from_raw_readings())
    }

    fn describe(&self) -> String {
        let Some(p) = &self.prepared else {
            return format!("rig calibration from {} (not loaded)", self.file.display());
        };
        let c = &p.calibration;
        let warnings = match c.warnings.len() {
            0 => String::new(),
            n => format!("; {n} warning(s) in the file"),
        };
        let sweeps = match c.sweeps.len() {
            0 => String::new(),
            n => format!("; the ambient gradient of its {n} sweeps, by each frame's time"),
        };
        format!(
            "rig calibration from {}: offsets, rotations and per-axis scales of {} sensor(s), \
             magnet moment {:.4} A m^2 along ({:.4}, {:.4}, {:.4}), magnet offset ({:.3}, {:.3}, \
             {:.3}) mm; gauge: {}{sweeps}{warnings}",
            p.path.display(),
            c.sensors.len(),
            c.strength,
            c.direction[0],
            c.direction[1],
            c.direction[2],
            c.magnet_offset[0] * 1e3,
            c.magnet_offset[1] * 1e3,
            c.magnet_offset[2] * 1e3,
            c.gauge_description()
        )
    }
}
