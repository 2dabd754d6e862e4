//! Why a calibration could not be made (a file that cannot be read or written is a
//! `magtrack_core::InputError`).

/// Input that cannot give a calibration. Poorly determined parameters are not
/// errors: they are named in [`crate::RigCalibration::warnings`].
#[derive(Debug, thiserror::Error)]
pub enum RigCalibrationError {
    #[error("no peg-board measurements")]
    NoMeasurements,
    #[error("the rig has no sensors")]
    NoSensors,
    #[error("{what}: expected {expected} values (one per sensor), got {found}")]
    Shape {
        what: String,
        expected: usize,
        found: usize,
    },
    #[error("duplicate sensor id {0:?}")]
    DuplicateId(String),
    #[error("sensor {sensor:?}: sigma {sigma:e} T must be positive and finite")]
    Sigma { sensor: String, sigma: f64 },
    #[error("sensor {sensor:?}: background sigma {sigma:e} T must be non-negative and finite")]
    BackgroundSigma { sensor: String, sigma: f64 },
    #[error("the nominal magnet moment {0:?} A m^2 must be non-zero and finite")]
    NominalMoment([f64; 3]),
    #[error("sensor {sensor:?}: the nominal pose is not finite")]
    NominalPose { sensor: String },
    #[error("position {position}: magnet position {value:?} m is not finite")]
    MagnetPosition { position: usize, value: [f64; 3] },
    #[error("position {position}: magnet axis {value:?} is not a finite unit vector (norm within 0.1 % of 1)")]
    MagnetAxis { position: usize, value: [f64; 3] },
    #[error("position {position}, sensor {sensor:?}: reading {reading:?} T is not finite")]
    NonFinite {
        position: usize,
        sensor: String,
        reading: [f64; 3],
    },
    #[error(
        "position {position}, sensor {sensor:?}: reading axis {axis} = {value:e} T is at or beyond \
         the saturation limit {limit:e} T (move the magnet away or drop the position)"
    )]
    Saturated {
        position: usize,
        sensor: String,
        axis: usize,
        value: f64,
        limit: f64,
    },
    #[error(
        "position {position}, sensor {sensor:?}: the model field is not finite at the nominal pose \
         (magnet at the sensor?)"
    )]
    ModelNotFinite { position: usize, sensor: String },
    #[error(
        "too few measurements: {residuals} residuals ({positions} positions x {sensors} sensors x 3) \
         for {parameters} parameters; the joint calibration needs at least as many residuals as \
         parameters (and positions spread over a plane or a volume)"
    )]
    TooFewMeasurements {
        residuals: usize,
        positions: usize,
        sensors: usize,
        parameters: usize,
    },
}
