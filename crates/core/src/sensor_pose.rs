//! Where a sensor sits in the rig and how it is turned: the one sensor-pose type, from the rig
//! file through calibration to the solve.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// A sensor's pose in the rig frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorPose {
    /// m, rig frame.
    pub position: Vector3<f64>,
    /// Sensor frame to rig frame.
    pub rotation: Matrix3<f64>,
}

impl SensorPose {
    /// A sensor at `position` (m, rig frame) whose sensor-to-rig rotation is `rotation`.
    pub fn new(position: Vector3<f64>, rotation: Matrix3<f64>) -> SensorPose {
        SensorPose { position, rotation }
    }

    /// A sensor aligned with the rig at `position`.
    pub fn at(position: Vector3<f64>) -> SensorPose {
        SensorPose::new(position, Matrix3::identity())
    }

    /// A sensor at `position` turned by roll, pitch and yaw (rad; about x, then y, then z of the
    /// rig, as the rig file gives them).
    pub fn from_euler(position: Vector3<f64>, roll: f64, pitch: f64, yaw: f64) -> SensorPose {
        SensorPose::new(
            position,
            Rotation3::from_euler_angles(roll, pitch, yaw).into_inner(),
        )
    }

    /// A vector in the sensor's frame, in the rig's.
    #[inline]
    pub fn to_rig(&self, v_sensor: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * v_sensor
    }

    /// A vector in the rig's frame, in the sensor's.
    #[inline]
    pub fn to_sensor(&self, v_rig: &Vector3<f64>) -> Vector3<f64> {
        self.rig_to_sensor() * v_rig
    }

    /// The rotation from the rig frame to the sensor frame (the transpose of [`rotation`]).
    ///
    /// [`rotation`]: SensorPose::rotation
    #[inline]
    pub fn rig_to_sensor(&self) -> Matrix3<f64> {
        self.rotation.transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn to_sensor_undoes_to_rig() {
        let pose = SensorPose::from_euler(Vector3::new(0.1, 0.0, 0.2), 0.3, -0.2, 1.1);
        let v = Vector3::new(1.0, -2.0, 0.5);
        assert!((pose.to_sensor(&pose.to_rig(&v)) - v).norm() < 1e-15);
        assert!((pose.rig_to_sensor() * pose.rotation - Matrix3::identity()).norm() < 1e-15);
    }

    #[test]
    fn a_yaw_of_90_degrees_turns_the_sensors_x_onto_the_rigs_y() {
        let pose = SensorPose::from_euler(Vector3::zeros(), 0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let y = pose.to_rig(&Vector3::x());
        assert!((y - Vector3::y()).norm() < 1e-15);
    }
}
