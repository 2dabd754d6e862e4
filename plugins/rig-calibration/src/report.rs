//! The calibration result: what the tracker applies, each value with its 1-sigma, the fit's
//! quality and the warnings; a TOML file and a Table-1-style text report.

use crate::gauge::ScaleGauge;
use crate::options::Schedule;
use magtrack_core::{data_file, InputError};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// One sensor's calibration. 1-sigma values are `inf` for parameters the data does not determine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorCalibration {
    /// The sensor's id, as in the rig config.
    pub id: String,
    /// e_i: true minus nominal position, m, rig frame (relative to the magnet offset: see the
    /// translation gauge).
    pub position_offset: [f64; 3],
    /// 1-sigma of `position_offset`, m.
    pub position_offset_sigma: [f64; 3],
    /// The rotation correction Rcorr_i, rows: the true sensor-to-rig rotation is R0_i * Rcorr_i.
    pub rotation: [[f64; 3]; 3],
    /// Rcorr_i as a rotation vector (axis times angle), rad, and its 1-sigma.
    pub rotation_vector: [f64; 3],
    /// 1-sigma of `rotation_vector`, rad.
    pub rotation_vector_sigma: [f64; 3],
    /// Roll, pitch, yaw of Rcorr_i (Rcorr = Rz(yaw) Ry(pitch) Rx(roll)), degrees.
    pub euler_deg: [f64; 3],
    /// 1-sigma of `euler_deg`, degrees.
    pub euler_deg_sigma: [f64; 3],
    /// s_i: per-axis factors applied to the readings (the inverse of the sensor's gains).
    pub scale: [f64; 3],
    /// 1-sigma of `scale`.
    pub scale_sigma: [f64; 3],
    /// The noise the fit assumed, per axis, T: the part of each reading's error independent
    /// between positions, and the part common to all of them (the subtracted background's).
    #[serde(default)]
    pub reading_sigma: f64,
    /// The part common to all of the sensor's positions (the subtracted background's), per
    /// axis, T.
    #[serde(default)]
    pub background_sigma: f64,
    /// f_i: the constant field subtracted from the readings before the scale (hard iron and the
    /// local background), T, sensor frame; zero unless `sensor_field` was estimated.
    #[serde(default)]
    pub field: [f64; 3],
    /// 1-sigma of `field`, T.
    #[serde(default)]
    pub field_sigma: [f64; 3],
    /// The white noise per axis (sensor frame, T) the residuals showed, when the calibration
    /// learned the noise: at the rows' recorded poses, the noise the rows were weighed by and
    /// the rig's with `noise = "calibrated"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned_white: Option<[f64; 3]>,
    /// The same with every row's pose fitted again (see [`PoseFit`]): the recorded poses' own
    /// error no longer counted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fitted_white: Option<[f64; 3]>,
}

/// The calibration rows' poses fitted again one by one, the calibration held (`--learn-noise`):
/// what the recorded poses are worth, and the noise learned either way.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseFit {
    /// RMS over the rows of the fitted minus the recorded point, per rig axis, m.
    pub point_moved: [f64; 3],
    /// RMS over the rows of the fitted point's own 1-sigma, per rig axis, m.
    pub point_sigma: [f64; 3],
    /// The recorded points' error this implies, sqrt(moved^2 - sigma^2) per rig axis (0 where the
    /// fits moved less than their sigmas), m.
    pub recorded_point_error: [f64; 3],
    /// RMS over the rows of the angle between the fitted and the recorded axis, rad (0 when the
    /// rows record no axis).
    pub axis_turned: f64,
    /// RMS over the rows of the fitted axis's own 1-sigma angle, rad.
    pub axis_sigma: f64,
    /// The recorded axes' error this implies, sqrt(turned^2 - sigma^2), rad.
    pub recorded_axis_error: f64,
    /// Rows whose fit did not converge, left at their recorded pose.
    pub failed: usize,
    /// The model error relative to the magnet's field with the poses fitted (`learned_relative`
    /// is at the recorded ones).
    pub fitted_relative: f64,
    /// Its power of the field (at the recorded poses' `learned_relative_at`); absent in older
    /// files: 1.
    #[serde(default = "one")]
    pub fitted_relative_power: f64,
    /// The field at which `fitted_relative` holds, T; absent in older files (then unused).
    #[serde(default = "one")]
    pub fitted_relative_at: f64,
}

fn one() -> f64 {
    1.0
}

/// Cost after one stage of the schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageCost {
    /// "initial", a group symbol of Eq. 7 (m, s, e_mag, H, e_sensor, R_sensor) or "joint".
    pub stage: String,
    /// Chi-square after the stage.
    pub cost: f64,
    /// Solver iterations the stage took.
    pub iterations: u32,
    /// The solver's termination ("-" for the initial cost).
    pub termination: String,
}

/// A joint rig calibration (seed study Eq. 7-8), in the gauge it names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigCalibration {
    /// How the solution was reached.
    pub schedule: Schedule,
    /// Whether the gauge below was imposed (false only for diagnostic solves).
    pub gauge_applied: bool,
    /// "magnet_offset_zero": e_mag is 0 and the sensor offsets are relative to it.
    pub translation_gauge: String,
    /// How the common scale of m and the sensor scales is fixed.
    pub scale_gauge: ScaleGauge,
    /// The rig's nominal moment strength, A m^2, and unit direction (rig frame).
    pub nominal_strength: f64,
    /// The rig's nominal unit moment direction, rig frame.
    pub nominal_direction: [f64; 3],
    /// m, A m^2.
    pub strength: f64,
    /// 1-sigma of `strength`, A m^2.
    pub strength_sigma: f64,
    /// H, unit vector, rig frame.
    pub direction: [f64; 3],
    /// 1-sigma of each component of `direction`.
    pub direction_sigma: [f64; 3],
    /// Roll, pitch, yaw of the smallest rotation taking the nominal direction to `direction`, deg.
    pub direction_euler_deg: [f64; 3],
    /// 1-sigma of `direction_euler_deg`, deg.
    pub direction_euler_deg_sigma: [f64; 3],
    /// e_mag, magnet centre minus its mount point, m, in the magnet's frame (the minimal rotation
    /// taking +z to its axis; 0 in the translation gauge).
    pub magnet_offset: [f64; 3],
    /// 1-sigma of `magnet_offset`, m.
    pub magnet_offset_sigma: [f64; 3],
    /// Final chi-square (sum of squared whitened residuals).
    pub cost: f64,
    /// Residuals minus estimated parameters.
    pub dof: usize,
    /// Whitened residuals in the final solve.
    pub residuals: usize,
    /// Parameters estimated in the final solve (after the gauge).
    pub parameters: usize,
    /// The final solve's termination.
    pub termination: String,
    /// Whether the final solve converged.
    pub converged: bool,
    /// Poorly determined parameters, misfit, collinear positions, failed solves. Empty for a
    /// clean calibration.
    pub warnings: Vec<String>,
    /// Each sensor's calibration, rig order.
    pub sensors: Vec<SensorCalibration>,
    /// Cost after each stage, in order, ending with the joint solve.
    pub stages: Vec<StageCost>,
    /// The calibration stages (type names, in order) the peg-board readings had been through:
    /// the per-axis scales correct readings in their output's domain. Set by whoever applied
    /// them (`magtrack calibrate rig`); absent in older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned_after: Option<Vec<String>>,
    /// The parameter groups estimated (`--estimate` names); absent in older files: the seed
    /// study's six.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub estimated: Vec<String>,
    /// The model error relative to the magnet's field the residuals showed, when the calibration
    /// learned the noise (with each sensor's `learned_white`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned_relative: Option<f64>,
    /// The field at which `learned_relative` holds, T, and how the model error grows with the
    /// field (the magnet's field's power: 1 in proportion); absent in older files: 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned_relative_at: Option<f64>,
    /// The power of the magnet's field the model error grows with (1: in proportion); absent in
    /// older files: 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned_relative_power: Option<f64>,
    /// The rows' poses fitted again, when the noise was learned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose_fit: Option<PoseFit>,
    /// The uniform field fitted per row, when `row_field` was estimated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub row_field: Option<RowFields>,
    /// The ambient field's gradient in each sweep of the recording, when the rows were told
    /// apart by sweep ([`crate::CalibrationOptions::sweeps`]); empty: one sweep.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sweeps: Vec<crate::Sweep>,
}

/// The uniform fields the rows showed (`row_field`): the ambient field's change from row to row
/// about its mean, which the sensors' constant fields hold. A tracker of this rig estimates its
/// `background` to follow it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowFields {
    /// RMS over the rows, per rig axis, T.
    pub rms: [f64; 3],
    /// The largest magnitude, T.
    pub largest: f64,
}

impl RowFields {
    /// From the fields of every row (T, rig frame).
    pub fn of(fields: &[Vector3<f64>]) -> Self {
        let count = fields.len().max(1) as f64;
        RowFields {
            rms: [0, 1, 2]
                .map(|c| (fields.iter().map(|g| g[c] * g[c]).sum::<f64>() / count).sqrt()),
            largest: fields.iter().map(|g| g.norm()).fold(0.0, f64::max),
        }
    }
}

impl SensorCalibration {
    /// Rcorr as a matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        )
    }
}

impl RigCalibration {
    /// The sweep a reading taken at `t_ns` belongs to, if the calibration has sweeps.
    pub fn sweep_at(&self, t_ns: u64) -> Option<&crate::Sweep> {
        let s = self.sweeps.partition_point(|s| s.from_ns <= t_ns);
        self.sweeps.get(s.saturating_sub(1))
    }

    /// The calibrated moment vector m H, A m^2.
    pub fn moment(&self) -> Vector3<f64> {
        Vector3::from(self.direction) * self.strength
    }

    /// Whether the rows were raw readings, each sensor's constant field estimated (rather than
    /// differences from a background reading).
    pub fn from_raw_readings(&self) -> bool {
        self.estimated.iter().any(|g| g == "sensor_field")
    }

    /// The noise each sensor's readings showed (id order of `sensors`), when it was learned: the
    /// white sigma (RMS over the axes) and the relative model error.
    pub fn learned_noise(&self) -> Option<Vec<magtrack_core::NoiseModel>> {
        let relative = self.learned_relative?;
        let relative_at = self.learned_relative_at.unwrap_or(1.0);
        let relative_power = self.learned_relative_power.unwrap_or(1.0);
        self.sensors
            .iter()
            .map(|s| {
                let w = s.learned_white?;
                let white = ((w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) / 3.0).sqrt();
                Some(magtrack_core::NoiseModel {
                    white,
                    resolution: 0.0,
                    relative,
                    relative_at,
                    relative_power,
                })
            })
            .collect()
    }

    /// The calibration of the sensor with this id.
    pub fn sensor(&self, id: &str) -> Option<&SensorCalibration> {
        self.sensors.iter().find(|s| s.id == id)
    }

    /// Chi-square per degree of freedom (NaN without degrees of freedom).
    pub fn reduced_chi_square(&self) -> f64 {
        if self.dof == 0 {
            f64::NAN
        } else {
            self.cost / self.dof as f64
        }
    }

    /// The gauge in words.
    pub fn gauge_description(&self) -> String {
        if !self.gauge_applied {
            return "none (diagnostic solve: offsets and scales only determined up to the gauge \
                    freedoms)"
                .to_string();
        }
        if self.translation_gauge == crate::gauge::NO_TRANSLATION_GAUGE {
            return format!(
                "no translation gauge (the rows' axes turn the magnet's offset, which the data \
                 then tell apart from the sensors' translation); {}",
                self.scale_gauge.describe()
            );
        }
        format!(
            "magnet offset e_mag = 0 (sensor offsets relative to the magnet's offset on its \
             mount); {}",
            self.scale_gauge.describe()
        )
    }

    /// The calibration as TOML.
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    /// Writes the calibration file: the table as a comment, then the TOML.
    pub fn write_file(&self, path: &Path) -> Result<(), InputError> {
        let header = format!(
            "magtrack rig calibration (seed study Eq. 7-8), written by magtrack-rig-calibration.\n\
             SI units: m, rad, A m^2; *_deg in degrees. Each value's 1-sigma is in *_sigma.\n\n{}",
            self.table()
        );
        data_file::write_toml(path, &header, self)
    }

    /// Reads and checks a calibration file.
    pub fn read_file(path: &Path) -> Result<Self, InputError> {
        let calibration: RigCalibration = data_file::read_toml(path)?;
        calibration.check().map_err(|message| InputError::Data {
            file: path.to_path_buf(),
            message,
        })?;
        Ok(calibration)
    }

    /// What a loaded file must satisfy to be applied: finite values, a unit direction, proper
    /// rotations, positive scales, unique ids.
    fn check(&self) -> Result<(), String> {
        // A solve that stopped short is no calibration: its values and sigmas mean nothing.
        if !self.converged {
            return Err(format!(
                "`converged` = false: the calibration's solve did not converge (termination {:?}), so it cannot be applied; calibrate again",
                self.termination
            ));
        }
        let finite = |key: &str, values: &[f64]| {
            if values.iter().all(|v| v.is_finite()) {
                Ok(())
            } else {
                Err(format!("`{key}` = {values:?} is not finite"))
            }
        };
        if !(self.strength.is_finite() && self.strength > 0.0) {
            return Err(format!(
                "`strength` = {} must be positive and finite",
                self.strength
            ));
        }
        finite("direction", &self.direction)?;
        let norm = Vector3::from(self.direction).norm();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(format!(
                "`direction` = {:?} is not a unit vector (norm {norm})",
                self.direction
            ));
        }
        finite("magnet_offset", &self.magnet_offset)?;
        let mut ids = std::collections::HashSet::new();
        for (j, s) in self.sensors.iter().enumerate() {
            if !ids.insert(s.id.as_str()) {
                return Err(format!("sensors[{j}].id: duplicate sensor id {:?}", s.id));
            }
            finite(&format!("sensors[{j}].position_offset"), &s.position_offset)?;
            finite(&format!("sensors[{j}].field"), &s.field)?;
            if let Some(w) = s.learned_white {
                if !w.iter().all(|v| v.is_finite() && *v > 0.0) {
                    return Err(format!(
                        "sensors[{j}].learned_white = {w:?} must be positive and finite"
                    ));
                }
            }
            let r = s.rotation_matrix();
            if !r.iter().all(|v| v.is_finite())
                || (r.transpose() * r - Matrix3::identity()).amax() > 1e-6
                || (r.determinant() - 1.0).abs() > 1e-6
            {
                return Err(format!(
                    "sensors[{j}].rotation is not a proper rotation matrix: {:?}",
                    s.rotation
                ));
            }
            if !s.scale.iter().all(|v| v.is_finite() && *v > 0.0) {
                return Err(format!(
                    "sensors[{j}].scale = {:?} must be positive and finite",
                    s.scale
                ));
            }
        }
        Ok(())
    }

    /// A report in the layout of the seed study's Table 1: position errors (mm), Euler angles
    /// (deg) and scale factors, for the magnet and each sensor, each value +- 1-sigma; then the
    /// strength and direction, the fit, the stages and the warnings.
    pub fn table(&self) -> String {
        let pm = |values: &[f64; 3], sigmas: &[f64; 3], factor: f64, decimals: usize| {
            (0..3)
                .map(|i| {
                    format!(
                        "{:.*} ± {}",
                        decimals,
                        values[i] * factor,
                        sigma_text(sigmas[i] * factor, decimals)
                    )
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut rows: Vec<[String; 4]> = vec![[
            String::new(),
            "position error x, y, z [mm]".into(),
            "Euler angles roll, pitch, yaw [deg]".into(),
            "scale factor x, y, z".into(),
        ]];
        let magnet_position =
            if self.gauge_applied && self.translation_gauge != crate::gauge::NO_TRANSLATION_GAUGE {
                "0, 0, 0 (gauge)".to_string()
            } else {
                pm(&self.magnet_offset, &self.magnet_offset_sigma, 1e3, 3)
            };
        rows.push([
            "magnet".into(),
            magnet_position,
            pm(
                &self.direction_euler_deg,
                &self.direction_euler_deg_sigma,
                1.0,
                3,
            ),
            "N/A".into(),
        ]);
        for s in &self.sensors {
            rows.push([
                format!("sensor {}", s.id),
                pm(&s.position_offset, &s.position_offset_sigma, 1e3, 3),
                pm(&s.euler_deg, &s.euler_deg_sigma, 1.0, 3),
                pm(&s.scale, &s.scale_sigma, 1.0, 4),
            ]);
        }
        let widths: Vec<usize> = (0..4)
            .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
            .collect();
        let mut out = String::new();
        let _ = writeln!(
            out,
            "Rig calibration, {} schedule (seed study Eq. 7-8, Table 1 layout)",
            match self.schedule {
                Schedule::Staged => "staged",
                Schedule::Joint => "joint-from-zero",
            }
        );
        let _ = writeln!(out, "gauge: {}", self.gauge_description());
        for row in &rows {
            let cells: Vec<String> = row
                .iter()
                .zip(&widths)
                .map(|(cell, &w)| format!("{cell:<w$}"))
                .collect();
            let _ = writeln!(out, "{}", cells.join("   ").trim_end());
        }
        let d = &self.direction;
        let _ = writeln!(
            out,
            "magnet strength m = {:.5} ± {} A m^2 (nominal {:.5}); direction ({:.5}, {:.5}, {:.5})",
            self.strength,
            sigma_text(self.strength_sigma, 5),
            self.nominal_strength,
            d[0],
            d[1],
            d[2]
        );
        let noise: Vec<String> = self
            .sensors
            .iter()
            .map(|s| {
                format!(
                    "{} {:.4} mG per position + {:.4} mG common (background)",
                    s.id,
                    s.reading_sigma * 1e7,
                    s.background_sigma * 1e7
                )
            })
            .collect();
        let _ = writeln!(out, "noise (1 sigma per axis): {}", noise.join("; "));
        if self.from_raw_readings() {
            let fields: Vec<String> = self
                .sensors
                .iter()
                .map(|s| {
                    format!(
                        "{} ({:.3}, {:.3}, {:.3}) ± {:.3} uT",
                        s.id,
                        s.field[0] * 1e6,
                        s.field[1] * 1e6,
                        s.field[2] * 1e6,
                        s.field_sigma.iter().cloned().fold(0.0, f64::max) * 1e6
                    )
                })
                .collect();
            let _ = writeln!(
                out,
                "constant field per sensor (sensor frame): {}",
                fields.join("; ")
            );
        }
        if let Some(row) = &self.row_field {
            let _ = writeln!(
                out,
                "uniform field per row about its mean (rig frame): RMS x/y/z {:.1}/{:.1}/{:.1} nT, \
                 largest {:.1} nT; track with `background` estimated to follow it",
                row.rms[0] * 1e9,
                row.rms[1] * 1e9,
                row.rms[2] * 1e9,
                row.largest * 1e9
            );
        }
        if !self.sweeps.is_empty() {
            // nT/cm: 1e-7 T/m.
            let sweeps: Vec<String> = self
                .sweeps
                .iter()
                .enumerate()
                .map(|(s, sweep)| {
                    let values: Vec<String> = sweep
                        .gradient
                        .iter()
                        .zip(&sweep.gradient_sigma)
                        .map(|(g, e)| format!("{:.2} ± {:.2}", g * 1e7, e * 1e7))
                        .collect();
                    format!(
                        "sweep {} from t = {} s ({} rows): {}",
                        s + 1,
                        sweep.from_ns as f64 * 1e-9,
                        sweep.rows,
                        values.join(", ")
                    )
                })
                .collect();
            let _ = writeln!(
                out,
                "ambient gradient per sweep about their mean (rig frame, nT/cm; dBx/dx, dBy/dy,                  dBx/dy, dBx/dz, dBy/dz): {}",
                sweeps.join("; ")
            );
        }
        let white = |w: Option<[f64; 3]>, id: &str| {
            w.map(|w| {
                format!(
                    "{id} {:.3}/{:.3}/{:.3} uT",
                    w[0] * 1e6,
                    w[1] * 1e6,
                    w[2] * 1e6
                )
            })
        };
        let model = |relative: f64, at: f64, power: f64| {
            format!(
                "model error {:.3} % of the magnet's field at {:.2} uT, growing as the field's power {:.2}",
                relative * 100.0,
                at * 1e6,
                power
            )
        };
        if let (Some(relative), Some(fit)) = (self.learned_relative, &self.pose_fit) {
            let recorded: Vec<String> = self
                .sensors
                .iter()
                .filter_map(|s| white(s.learned_white, &s.id))
                .collect();
            let _ = writeln!(
                out,
                "noise learned at the recorded poses (the rows weighed by it; the file's learned noise): {}; white x/y/z: {}",
                model(
                    relative,
                    self.learned_relative_at.unwrap_or(1.0),
                    self.learned_relative_power.unwrap_or(1.0)
                ),
                recorded.join("; ")
            );
            let mm =
                |v: [f64; 3]| format!("{:.3}/{:.3}/{:.3} mm", v[0] * 1e3, v[1] * 1e3, v[2] * 1e3);
            let _ = writeln!(
                out,
                "rows' poses fitted again (the calibration held): points moved RMS x/y/z {} against their own sigmas {}, so the recorded points are off by {} (1 sigma, weighted to the rows fitted best); axes turned {:.3} deg RMS against {:.3} deg, so the recorded axes are off by {:.3} deg; {} fits failed",
                mm(fit.point_moved),
                mm(fit.point_sigma),
                mm(fit.recorded_point_error),
                fit.axis_turned.to_degrees(),
                fit.axis_sigma.to_degrees(),
                fit.recorded_axis_error.to_degrees(),
                fit.failed
            );
            let fitted: Vec<String> = self
                .sensors
                .iter()
                .filter_map(|s| white(s.fitted_white, &s.id))
                .collect();
            let _ = writeln!(
                out,
                "noise at the fitted poses (the recorded poses' error left out): {}; white x/y/z: {}",
                model(fit.fitted_relative, fit.fitted_relative_at, fit.fitted_relative_power),
                fitted.join("; ")
            );
        }
        let _ = writeln!(
            out,
            "chi-square {:.2} for {} degrees of freedom (reduced {:.3}); {} residuals, {} \
             parameters; final solve: {}",
            self.cost,
            self.dof,
            self.reduced_chi_square(),
            self.residuals,
            self.parameters,
            self.termination
        );
        let stages: Vec<String> = self
            .stages
            .iter()
            .map(|s| format!("{} {:.4e}", s.stage, s.cost))
            .collect();
        let _ = writeln!(out, "cost by stage: {}", stages.join(", "));
        if self.warnings.is_empty() {
            let _ = writeln!(out, "warnings: none");
        } else {
            let _ = writeln!(out, "warnings:");
            for w in &self.warnings {
                let _ = writeln!(out, "  - {w}");
            }
        }
        out
    }
}

fn sigma_text(sigma: f64, decimals: usize) -> String {
    if sigma.is_finite() {
        format!("{sigma:.decimals$}")
    } else {
        "inf".to_string()
    }
}
