//! What separates simulated truth from the nominal rig the tracker believes in.

use crate::config::simulation;
use magtrack_core::rig::Rig;
use magtrack_core::units::vector3;
use magtrack_core::{NoiseModel, Sensor, SensorErrors};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// A sensor driver that simulates its readings registers here how its options give the errors the
/// simulator injects (`inventory::submit!`): the simulator asks this registry, not the driver
/// trait, which stays free of simulation.
pub struct SimulatedDriver {
    /// The driver's errors, if `driver` is of the registering plugin's type (downcast it with
    /// [`dyn Sensor::downcast_ref`]); None otherwise.
    pub errors: fn(driver: &dyn Sensor) -> Option<SensorErrors>,
}

inventory::collect!(SimulatedDriver);

/// The errors the simulator injects for a sensor with this driver: a registered simulating
/// driver's, None for a hardware driver (whose errors are real).
pub fn simulated_errors(driver: &dyn Sensor) -> Option<SensorErrors> {
    inventory::iter::<SimulatedDriver>
        .into_iter()
        .find_map(|registered| (registered.errors)(driver))
}

/// Every error source of the seed study's simulator, per sensor and for the magnet.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorModel {
    /// Per sensor (rig order): the noise drawn into readings (and assumed by the tracker).
    pub noise: Vec<NoiseModel>,
    /// Per sensor: scale, bias and mount errors.
    pub sensors: Vec<SensorErrors>,
    /// True magnet position minus the mount point, m.
    pub magnet_position: Vector3<f64>,
    /// True magnet direction = this * nominal direction.
    pub magnet_rotation: Matrix3<f64>,
    /// Uniform background field, T, rig frame.
    pub background: Vector3<f64>,
}

impl ErrorModel {
    /// The errors a rig file configures.
    pub fn from_rig(rig: &Rig) -> Self {
        let [roll, pitch, yaw] = simulation(rig).magnet_rotation_error.map(|a| a.si);
        ErrorModel {
            noise: rig.sensors.iter().map(|s| s.noise).collect(),
            sensors: rig
                .sensors
                .iter()
                .map(|s| SensorErrors {
                    full_scale: s.range,
                    ..simulated_errors(s.driver.as_ref()).unwrap_or_default()
                })
                .collect(),
            magnet_position: vector3(&simulation(rig).magnet_position_error),
            magnet_rotation: Rotation3::from_euler_angles(roll, pitch, yaw).into_inner(),
            background: vector3(&simulation(rig).background_field),
        }
    }

    /// No error at all, for `sensors` sensors.
    pub fn none(sensors: usize) -> Self {
        ErrorModel {
            noise: vec![NoiseModel::white(0.0, 0.0); sensors],
            sensors: vec![SensorErrors::default(); sensors],
            magnet_position: Vector3::zeros(),
            magnet_rotation: Matrix3::identity(),
            background: Vector3::zeros(),
        }
    }
}
