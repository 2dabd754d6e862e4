//! Why a calibration could not be made (a file that cannot be read or written is a
//! `magtrack_core::InputError`).

/// Input that cannot give a calibration. Poorly determined parameters are not
/// errors: they are named in [`crate::RigCalibration::warnings`].
#[derive(Debug, thiserror::Error)]
pub enum RigCalibrationError {
    /// No measurement rows were given.
    #[error("no peg-board measurements")]
    NoMeasurements,
    /// The nominal geometry has no sensor.
    #[error("the rig has no sensors")]
    NoSensors,
    /// A per-sensor input has not one value per sensor.
    #[error("{what}: expected {expected} values (one per sensor), got {found}")]
    Shape {
        /// Which input (`sensor_ids`, `sigma`, the readings of a position).
        what: String,
        /// Values expected: the number of sensors.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// Two sensors have the same id.
    #[error("duplicate sensor id {0:?}")]
    DuplicateId(String),
    /// A sensor's noise independent between positions is not positive and finite.
    #[error("sensor {sensor:?}: sigma {sigma:e} T must be positive and finite")]
    Sigma {
        /// The sensor's id.
        sensor: String,
        /// The sigma given, T.
        sigma: f64,
    },
    /// A sensor's background noise (common to all its positions) is negative or not finite.
    #[error("sensor {sensor:?}: background sigma {sigma:e} T must be non-negative and finite")]
    BackgroundSigma {
        /// The sensor's id.
        sensor: String,
        /// The sigma given, T.
        sigma: f64,
    },
    /// The nominal moment (A m^2, rig frame) is zero or not finite.
    #[error("the nominal magnet moment {0:?} A m^2 must be non-zero and finite")]
    NominalMoment([f64; 3]),
    /// A sensor's nominal position or rotation is not finite.
    #[error("sensor {sensor:?}: the nominal pose is not finite")]
    NominalPose {
        /// The sensor's id.
        sensor: String,
    },
    /// A row's magnet position is not finite.
    #[error("position {position}: magnet position {value:?} m is not finite")]
    MagnetPosition {
        /// The row's index, from 0.
        position: usize,
        /// The position given, m, rig frame.
        value: [f64; 3],
    },
    /// A row's recorded magnet axis is not a finite unit vector.
    #[error("position {position}: magnet axis {value:?} is not a finite unit vector (norm within 0.1 % of 1)")]
    MagnetAxis {
        /// The row's index, from 0.
        position: usize,
        /// The axis given, rig frame.
        value: [f64; 3],
    },
    /// A reading is not finite.
    #[error("position {position}, sensor {sensor:?}: reading {reading:?} T is not finite")]
    NonFinite {
        /// The row's index, from 0.
        position: usize,
        /// The sensor's id.
        sensor: String,
        /// The reading, T, sensor frame.
        reading: [f64; 3],
    },
    /// A reading has an axis at or beyond [`CalibrationOptions::saturation`].
    ///
    /// [`CalibrationOptions::saturation`]: crate::CalibrationOptions::saturation
    #[error(
        "position {position}, sensor {sensor:?}: reading axis {axis} = {value:e} T is at or beyond \
         the saturation limit {limit:e} T (move the magnet away or drop the position)"
    )]
    Saturated {
        /// The row's index, from 0.
        position: usize,
        /// The sensor's id.
        sensor: String,
        /// The axis: 0 x, 1 y, 2 z of the sensor frame.
        axis: usize,
        /// What the axis reads, T.
        value: f64,
        /// The saturation limit, T.
        limit: f64,
    },
    /// The field model gives no finite field at a sensor's nominal position for a row's magnet
    /// position (or the two coincide).
    #[error(
        "position {position}, sensor {sensor:?}: the model field is not finite at the nominal pose \
         (magnet at the sensor?)"
    )]
    ModelNotFinite {
        /// The row's index, from 0.
        position: usize,
        /// The sensor's id.
        sensor: String,
    },
    /// Fewer residuals than parameters to estimate.
    #[error(
        "too few measurements: {residuals} residuals ({positions} positions x {sensors} sensors x 3) \
         for {parameters} parameters; the joint calibration needs at least as many residuals as \
         parameters (and positions spread over a plane or a volume)"
    )]
    TooFewMeasurements {
        /// Residuals the rows give: 3 per position and sensor.
        residuals: usize,
        /// Rows given.
        positions: usize,
        /// Sensors in the rig.
        sensors: usize,
        /// Parameters to estimate (after the gauge).
        parameters: usize,
    },
    /// The sweeps cannot be told apart.
    #[error("sweeps: {why}")]
    Sweeps {
        /// What is wrong: a row without a time, times not increasing, a sweep with too few rows.
        why: String,
    },
}
