//! A loaded rig calibrated from measurement rows: what `magtrack calibrate rig` and the Python
//! package's `calibrate_rig` both do between reading the rows and writing the file.

use crate::{
    calibrate_rig_with_solver, CalibrationOptions, ParamGroup, PegMeasurement, ReadingNoise,
    RigCalibration,
};
use magtrack_core::{Geometry, InputError, Invalid, Rig, Solver};
use nalgebra::Vector3;
use std::path::Path;

/// How each row was taken: the mean of `averaged` samples of every sensor, less (unless the
/// calibration estimates each sensor's constant field, the rows then being raw readings) the
/// mean of `background_averaged` samples with the magnet away.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dwell {
    /// Samples of every sensor averaged into one row.
    pub averaged: usize,
    /// Samples of every sensor averaged, with the magnet away, into the background subtracted.
    pub background_averaged: usize,
}

impl Dwell {
    /// The seed study's: 4 s per position and 10 s of background at 125 Hz.
    pub const SEED: Dwell = Dwell {
        averaged: 500,
        background_averaged: 1250,
    };
}

/// Calibrates `rig` (its first magnet's model, its nominal geometry, its sensors' noise) from
/// `rows` (`measurements` names them in messages), after passing the rows, in place, through the
/// rig's own calibration stages (a sensor calibration learned before), as the tracker will pass
/// its readings. The result records those stages in `learned_after`. Errors: a rig that already has
/// a rig calibration, a dwell of 0 samples, a fit that cannot start (named by `measurements`).
pub fn calibrate_loaded_rig(
    rig: &Rig,
    rows: &mut [PegMeasurement],
    measurements: &Path,
    dwell: Dwell,
    options: &CalibrationOptions,
    solver: &dyn Solver,
) -> Result<RigCalibration, InputError> {
    for (key, count) in [
        ("averaged", dwell.averaged),
        ("background-averaged", dwell.background_averaged),
    ] {
        if count == 0 {
            return Err(InputError::Value {
                file: format!("--{key}").into(),
                invalid: Invalid::new(key, 0, "must be at least 1"),
            });
        }
    }
    if let Some(i) = rig
        .calibration
        .iter()
        .position(|c| c.typetag_name() == "rig")
    {
        return Err(InputError::Value {
            file: rig.source.clone(),
            invalid: Invalid::new(
                format!("calibration[{i}]"),
                "type = \"rig\"",
                "the rig to calibrate already has a rig calibration; remove it to calibrate afresh",
            ),
        });
    }
    let raw = options.groups.contains(&ParamGroup::SensorField);
    // Differences (reading minus background reading) pass the earlier stages (sensor
    // calibration) as differences of their corrections: for A (raw - b) that is A d. Raw readings
    // pass them as they are.
    for stage in &rig.calibration {
        for row in rows.iter_mut() {
            for (k, d) in row.readings.iter_mut().enumerate() {
                let (mut corrected, mut zero) = (*d, Vector3::zeros());
                stage.correct(k, &mut corrected);
                if !raw {
                    stage.correct(k, &mut zero);
                }
                *d = corrected - zero;
            }
        }
    }
    let ids: Vec<String> = rig.sensors.iter().map(|s| s.id.clone()).collect();
    // The background's error is common to all rows of a sensor.
    let noise: Vec<ReadingNoise> = rig
        .sensors
        .iter()
        .map(|s| {
            let mut noise =
                ReadingNoise::averaged(&s.noise, dwell.averaged, dwell.background_averaged);
            if raw {
                // No background was subtracted: nothing is common to a sensor's rows.
                noise.background = 0.0;
            }
            noise.position = noise
                .position
                .max(magtrack_tracker::weighted_sensor::SIGMA_FLOOR);
            noise
        })
        .collect();
    let mut calibration = calibrate_rig_with_solver(
        rig.magnets[0].model.as_ref(),
        &Geometry::of_rig(rig),
        &ids,
        &noise,
        rows,
        options,
        solver,
    )
    .map_err(|e| InputError::Data {
        file: measurements.to_path_buf(),
        message: e.to_string(),
    })?;
    calibration.learned_after = Some(
        rig.calibration
            .iter()
            .map(|c| c.typetag_name().to_string())
            .collect(),
    );
    Ok(calibration)
}
