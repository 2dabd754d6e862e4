//! The checks of the input: errors for what cannot give a calibration, warnings for where the
//! magnet was put.

use crate::error::RigCalibrationError;
use crate::gauge::free_columns;
use crate::noise::ReadingNoise;
use crate::options::CalibrationOptions;
use crate::PegMeasurement;
use magtrack_core::{FieldModel, Geometry, MagnetState};
use nalgebra::{Matrix3, Vector3};
use std::collections::HashSet;

/// Input checks. Errors for what cannot give a calibration; warnings for what gives a partial one.
pub(crate) fn check_input(
    model: &dyn FieldModel,
    nominal: &Geometry,
    sensor_ids: &[String],
    noise: &[ReadingNoise],
    measurements: &[PegMeasurement],
    options: &CalibrationOptions,
) -> Result<Vec<String>, RigCalibrationError> {
    let n = nominal.sensors.len();
    if n == 0 {
        return Err(RigCalibrationError::NoSensors);
    }
    for (what, found) in [("sensor_ids", sensor_ids.len()), ("sigma", noise.len())] {
        if found != n {
            return Err(RigCalibrationError::Shape {
                what: what.into(),
                expected: n,
                found,
            });
        }
    }
    let mut ids = HashSet::new();
    for id in sensor_ids {
        if !ids.insert(id) {
            return Err(RigCalibrationError::DuplicateId(id.clone()));
        }
    }
    for (i, pose) in nominal.sensors.iter().enumerate() {
        if !(pose.position.iter().all(|v| v.is_finite())
            && pose.rotation.iter().all(|v| v.is_finite()))
        {
            return Err(RigCalibrationError::NominalPose {
                sensor: sensor_ids[i].clone(),
            });
        }
        if !(noise[i].position.is_finite() && noise[i].position > 0.0) {
            return Err(RigCalibrationError::Sigma {
                sensor: sensor_ids[i].clone(),
                sigma: noise[i].position,
            });
        }
        if !(noise[i].background.is_finite() && noise[i].background >= 0.0) {
            return Err(RigCalibrationError::BackgroundSigma {
                sensor: sensor_ids[i].clone(),
                sigma: noise[i].background,
            });
        }
    }
    let moment = nominal.moment;
    if !(moment.iter().all(|v| v.is_finite()) && moment.norm() > 0.0) {
        return Err(RigCalibrationError::NominalMoment([
            moment.x, moment.y, moment.z,
        ]));
    }
    if measurements.is_empty() {
        return Err(RigCalibrationError::NoMeasurements);
    }
    crate::sweeps::check(measurements, &options.sweeps)?;
    for (k, measurement) in measurements.iter().enumerate() {
        let p = measurement.magnet_position;
        if !p.iter().all(|v| v.is_finite()) {
            return Err(RigCalibrationError::MagnetPosition {
                position: k,
                value: [p.x, p.y, p.z],
            });
        }
        if let Some(a) = measurement.axis {
            if !(a.iter().all(|v| v.is_finite()) && (a.norm() - 1.0).abs() <= 1e-3) {
                return Err(RigCalibrationError::MagnetAxis {
                    position: k,
                    value: [a.x, a.y, a.z],
                });
            }
        }
        if measurement.readings.len() != n {
            return Err(RigCalibrationError::Shape {
                what: format!("readings of position {k}"),
                expected: n,
                found: measurement.readings.len(),
            });
        }
        for (i, b) in measurement.readings.iter().enumerate() {
            if !b.iter().all(|v| v.is_finite()) {
                return Err(RigCalibrationError::NonFinite {
                    position: k,
                    sensor: sensor_ids[i].clone(),
                    reading: [b.x, b.y, b.z],
                });
            }
            if let Some(limit) = options.saturation {
                if let Some(axis) = (0..3).find(|&a| b[a].abs() >= limit) {
                    return Err(RigCalibrationError::Saturated {
                        position: k,
                        sensor: sensor_ids[i].clone(),
                        axis,
                        value: b[axis],
                        limit,
                    });
                }
            }
            // The row's own axis where it records one: the moment the fit will evaluate.
            let state = MagnetState {
                position: p,
                moment: measurement.axis.map_or(moment, |a| a * moment.norm()),
            };
            let point = nominal.sensors[i].position;
            if (point - p).norm() == 0.0
                || !model.field(&state, &point).iter().all(|v| v.is_finite())
            {
                return Err(RigCalibrationError::ModelNotFinite {
                    position: k,
                    sensor: sensor_ids[i].clone(),
                });
            }
        }
    }
    let gauge = options.apply_gauge.then_some(options.scale_gauge);
    let turning = crate::problem::turning(measurements);
    let parameters = free_columns(n, &options.groups, gauge, turning).len();
    let residuals = 3 * n * measurements.len();
    if residuals < parameters {
        return Err(RigCalibrationError::TooFewMeasurements {
            residuals,
            positions: measurements.len(),
            sensors: n,
            parameters,
        });
    }
    Ok(spread_warnings(measurements))
}

/// Warnings about where the magnet was put: one point, or one line (rotations of the whole rig
/// about that line then leave every residual unchanged).
fn spread_warnings(measurements: &[PegMeasurement]) -> Vec<String> {
    let k = measurements.len() as f64;
    let centre = measurements
        .iter()
        .map(|m| m.magnet_position)
        .sum::<Vector3<f64>>()
        / k;
    let scatter = measurements
        .iter()
        .map(|m| {
            let d = m.magnet_position - centre;
            d * d.transpose()
        })
        .sum::<Matrix3<f64>>()
        / k;
    let eigen = scatter.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let (first, second) = (eigen.eigenvalues[order[0]], eigen.eigenvalues[order[1]]);
    if first.is_nan() || first <= 0.0 {
        return vec![format!(
            "all {} magnet positions are the same point: the data cannot separate position, \
             rotation and scale errors",
            measurements.len()
        )];
    }
    if second <= 1e-10 * first {
        let d = eigen.eigenvectors.column(order[0]);
        return vec![format!(
            "all {} magnet positions lie on one line (through ({:.4}, {:.4}, {:.4}) m along \
             ({:.3}, {:.3}, {:.3})): a rotation of the sensors and the magnet direction about \
             that line changes no residual; spread the positions over a plane",
            measurements.len(),
            centre.x,
            centre.y,
            centre.z,
            d[0],
            d[1],
            d[2]
        )];
    }
    Vec::new()
}
