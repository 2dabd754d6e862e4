//! A sensor as a solve sees it: its pose and how much to trust it. Not a second pose type: the
//! pose is the core's [`SensorPose`]; the rig-to-sensor matrix is cached beside it because every
//! residual and Jacobian row of every evaluation multiplies by it.

use magtrack_core::{NoiseModel, SensorPose};
use nalgebra::{Matrix3, Vector3};

/// Lowest sigma used for weighting, T: a rig with no noise at all still gets finite weights.
pub const SIGMA_FLOOR: f64 = 1e-12;

/// How far from the identity R^T R may be for R to count as a rotation (rounding in a rotation
/// built from angles is about 1e-16).
const ORTHONORMAL: f64 = 1e-12;

/// One sensor of a problem: its pose, and the weight 1 / sigma of its readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeightedSensor {
    pose: SensorPose,
    /// `pose.rig_to_sensor()`, kept so that evaluations do not transpose.
    rig_to_sensor: Matrix3<f64>,
    /// Whether the pose's rotation is orthonormal (to 1e-12), as a rotation is: then the
    /// normal equations can be formed in the rig frame, where the readings alone need turning.
    orthonormal: bool,
    /// 1 / sigma, 1/T.
    pub weight: f64,
}

impl WeightedSensor {
    /// A sensor at `pose` whose readings weigh `weight` (1 / sigma, 1/T).
    pub fn new(pose: SensorPose, weight: f64) -> WeightedSensor {
        let gram = pose.rotation.transpose() * pose.rotation;
        WeightedSensor {
            pose,
            rig_to_sensor: pose.rig_to_sensor(),
            orthonormal: (gram - Matrix3::identity()).amax() <= ORTHONORMAL,
            weight,
        }
    }

    /// A sensor at `pose` weighted by its noise model's sigma (floored at [`SIGMA_FLOOR`]).
    pub fn with_noise(pose: SensorPose, noise: &NoiseModel) -> WeightedSensor {
        WeightedSensor::new(pose, weight_of(noise))
    }

    /// The rig's sensors at their nominal poses, weighted by the rig's noise.
    pub fn of_rig(rig: &magtrack_core::Rig) -> Vec<WeightedSensor> {
        rig.sensors
            .iter()
            .map(|s| WeightedSensor::with_noise(s.pose, &s.noise))
            .collect()
    }

    /// The same sensor with its readings weighing `weight`.
    pub fn with_weight(self, weight: f64) -> WeightedSensor {
        WeightedSensor { weight, ..self }
    }

    /// Where it is and how it is turned.
    pub fn pose(&self) -> &SensorPose {
        &self.pose
    }

    /// m, rig frame.
    #[inline]
    pub fn position(&self) -> &Vector3<f64> {
        &self.pose.position
    }

    /// Rig frame to sensor frame.
    #[inline]
    pub fn rig_to_sensor(&self) -> &Matrix3<f64> {
        &self.rig_to_sensor
    }

    /// The whitened residual (R^T B - b) / sigma of a reading `b` (T, sensor frame) against the
    /// field `B` predicted at the sensor (T, rig frame); None when it is not finite.
    #[inline]
    pub fn residual(
        &self,
        predicted: &Vector3<f64>,
        reading: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        let residual = (self.rig_to_sensor * predicted - reading) * self.weight;
        residual.iter().all(|v| v.is_finite()).then_some(residual)
    }

    /// Whether turning from the rig's frame to the sensor's keeps lengths (a rotation does; a
    /// matrix a user gave as one may not).
    #[inline]
    pub fn orthonormal(&self) -> bool {
        self.orthonormal
    }

    /// A sensor-frame vector (a reading) in the rig's frame.
    #[inline]
    pub fn to_rig(&self, v_sensor: &Vector3<f64>) -> Vector3<f64> {
        self.pose.rotation * v_sensor
    }

    /// A rig-frame vector in the sensor's frame.
    #[inline]
    pub fn to_sensor(&self, v_rig: &Vector3<f64>) -> Vector3<f64> {
        self.rig_to_sensor * v_rig
    }
}

/// The weight 1 / sigma of readings of this noise, 1/T.
pub fn weight_of(noise: &NoiseModel) -> f64 {
    1.0 / noise.sigma().max(SIGMA_FLOOR)
}
