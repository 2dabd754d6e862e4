//! Samples in, poses out.

use crate::solver::Termination;
use nalgebra::{Matrix3, Vector3};

/// One magnetometer reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Seconds.
    pub t: f64,
    /// Sensor index in rig order.
    pub sensor: usize,
    /// Flux density, T, in the sensor's own frame.
    pub field: Vector3<f64>,
}

/// One tracked pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Seconds: the frame's time.
    pub t: f64,
    /// Magnet position, m, rig frame.
    pub position: Vector3<f64>,
    /// Position covariance from the solver, m^2 (NaN when singular).
    pub covariance: Matrix3<f64>,
    /// The moment's unit direction, rig frame: estimated, or the one the tracker holds fixed.
    pub direction: Vector3<f64>,
    /// The moment's magnitude, A m^2: estimated, or fixed.
    pub strength: f64,
    /// The uniform background field, T, rig frame: estimated, or zero when not (a calibration
    /// stage subtracts it instead).
    pub background: Vector3<f64>,
    /// 1-sigma angle of the direction, rad, and of the strength, A m^2 (NaN when not estimated).
    pub sigma_direction: f64,
    pub sigma_strength: f64,
    /// 1-sigma of the background per axis, T (NaN when not estimated).
    pub sigma_background: Vector3<f64>,
    /// Final chi-square (sum of whitened squared residuals).
    pub cost: f64,
    pub iterations: u32,
    pub status: Termination,
    /// Whether the pose came from acquisition (a search of the workspace) rather than the solve
    /// from the last pose.
    pub acquired: bool,
}

impl Pose {
    /// 1-sigma per axis, m.
    pub fn sigma(&self) -> Vector3<f64> {
        Vector3::new(
            self.covariance[(0, 0)].sqrt(),
            self.covariance[(1, 1)].sqrt(),
            self.covariance[(2, 2)].sqrt(),
        )
    }
}

impl Pose {
    /// The columns of the poses CSV (`magtrack track`, the live CSV sink): a public interface.
    pub const CSV_COLUMNS: [&'static str; 22] = [
        "t",
        "x",
        "y",
        "z",
        "cost",
        "iterations",
        "status",
        "sigma_x",
        "sigma_y",
        "sigma_z",
        "hx",
        "hy",
        "hz",
        "moment",
        "sigma_direction",
        "sigma_moment",
        "bgx",
        "bgy",
        "bgz",
        "sigma_bgx",
        "sigma_bgy",
        "sigma_bgz",
    ];

    /// This pose as a record in [`Pose::CSV_COLUMNS`] order; a sigma of a state not estimated
    /// is empty.
    pub fn csv_record(&self) -> [String; 22] {
        let s = self.sigma();
        let sigma = |v: f64| {
            if v.is_nan() {
                String::new()
            } else {
                format!("{v:e}")
            }
        };
        [
            format!("{}", self.t),
            format!("{:e}", self.position.x),
            format!("{:e}", self.position.y),
            format!("{:e}", self.position.z),
            format!("{:e}", self.cost),
            self.iterations.to_string(),
            self.status.as_str().to_string(),
            format!("{:e}", s.x),
            format!("{:e}", s.y),
            format!("{:e}", s.z),
            format!("{:e}", self.direction.x),
            format!("{:e}", self.direction.y),
            format!("{:e}", self.direction.z),
            format!("{:e}", self.strength),
            sigma(self.sigma_direction),
            sigma(self.sigma_strength),
            format!("{:e}", self.background.x),
            format!("{:e}", self.background.y),
            format!("{:e}", self.background.z),
            sigma(self.sigma_background.x),
            sigma(self.sigma_background.y),
            sigma(self.sigma_background.z),
        ]
    }
}
