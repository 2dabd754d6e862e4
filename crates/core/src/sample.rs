//! Poses out: what the tracker reports of each magnet each frame.

use crate::solver::Termination;
use nalgebra::{Matrix3, SMatrix, UnitQuaternion, Vector3};

/// The orientation reported for a magnet whose axis is `direction`: the rotation taking the
/// magnet's own z axis (its moment) to `direction` by the shortest arc. The roll about the axis
/// is not observable for an axially symmetric magnet; this convention fixes it (for an axis
/// pointing down, -z, the half turn about x).
pub fn axis_rotation(direction: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::z(), direction).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// The covariance of one magnet's estimated state and the shared background, in
/// [`Pose::STATES`] order: position (m), the direction's two small angles about the estimate
/// (rad), strength (A m^2), background (T). Rows and columns of states not estimated are NaN.
pub type StateCovariance = SMatrix<f64, 9, 9>;

/// One magnet's tracked pose in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// The frame's time: ns on the host clock's epoch, as its samples carry it.
    pub t_ns: u64,
    /// The magnet's index in the rig (`rig.magnets`).
    pub magnet: usize,
    /// Magnet position, m, rig frame: of its tracked point (the mount point, when rig
    /// calibration found an offset).
    pub position: Vector3<f64>,
    /// The moment's unit direction, rig frame: estimated, or the one the tracker holds fixed.
    pub direction: Vector3<f64>,
    /// The moment's magnitude, A m^2: estimated, or fixed.
    pub strength: f64,
    /// The uniform background field, T, rig frame: estimated, or zero when not (a calibration
    /// stage subtracts it instead).
    pub background: Vector3<f64>,
    /// From the solver's (J^T J)^-1 (NaN when singular, and for states not estimated).
    pub covariance: StateCovariance,
    /// Final chi-square of the frame's joint solve (sum of whitened squared residuals).
    pub cost: f64,
    /// Its degrees of freedom: readings minus unknowns (0: the chi-square test is impossible).
    pub dof: u32,
    /// How many sensors' readings the frame's solve used (fewer than the rig has when some
    /// did not report in time or were dropped).
    pub sensors: u32,
    /// How many sensors the frame dropped as outliers: refused with their readings, the frame
    /// passed the gate without them (not counted in `sensors`).
    pub outliers: u32,
    /// The solver iterations of the solve the pose came from.
    pub iterations: u32,
    /// How the frame ended: the solve's termination, or the gate's or filter's verdict on it
    /// (`rejected`, `gated`, ...).
    pub status: Termination,
    /// Whether the pose came from acquisition (a search of the workspace) rather than the solve
    /// from the last pose.
    pub acquired: bool,
}

impl Pose {
    /// The magnet's orientation: its own z axis (the moment) turned onto `direction`
    /// ([`axis_rotation`]: the shortest arc, so the unobservable roll is fixed by convention).
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        axis_rotation(&self.direction)
    }

    /// The estimated states in [`StateCovariance`] order.
    pub const STATES: [&'static str; 9] = ["x", "y", "z", "a", "b", "moment", "bgx", "bgy", "bgz"];

    /// A frame with no pose to report (nothing to solve): NaN where there is no estimate.
    pub fn unsolved(t_ns: u64, magnet: usize, status: Termination) -> Pose {
        Pose {
            t_ns,
            magnet,
            position: Vector3::from_element(f64::NAN),
            direction: Vector3::from_element(f64::NAN),
            strength: f64::NAN,
            background: Vector3::from_element(f64::NAN),
            covariance: StateCovariance::from_element(f64::NAN),
            cost: f64::NAN,
            dof: 0,
            sensors: 0,
            outliers: 0,
            iterations: 0,
            status,
            acquired: false,
        }
    }

    /// The position block of the covariance, m^2.
    pub fn position_covariance(&self) -> Matrix3<f64> {
        self.covariance.fixed_view::<3, 3>(0, 0).into_owned()
    }

    /// 1-sigma per axis, m.
    pub fn sigma(&self) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.covariance[(i, i)].sqrt())
    }

    /// 1-sigma angle of the direction, rad (NaN when not estimated): the root of the trace of
    /// its block (the two small angles are along orthogonal tangent vectors).
    pub fn sigma_direction(&self) -> f64 {
        (self.covariance[(3, 3)] + self.covariance[(4, 4)]).sqrt()
    }

    /// 1-sigma of the strength, A m^2 (NaN when not estimated).
    pub fn sigma_strength(&self) -> f64 {
        self.covariance[(5, 5)].sqrt()
    }

    /// 1-sigma of the background per axis, T (NaN when not estimated).
    pub fn sigma_background(&self) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.covariance[(6 + i, 6 + i)].sqrt())
    }
}

impl Pose {
    /// The columns of the poses CSV (`magtrack track`, the live CSV sink): a public interface.
    /// One row per magnet per frame; `t` in decimal seconds, every nanosecond digit kept.
    pub const CSV_COLUMNS: [&'static str; 26] = [
        "t",
        "magnet",
        "x",
        "y",
        "z",
        "hx",
        "hy",
        "hz",
        "moment",
        "bgx",
        "bgy",
        "bgz",
        "cost",
        "dof",
        "sensors",
        "iterations",
        "status",
        "sigma_x",
        "sigma_y",
        "sigma_z",
        "sigma_direction",
        "sigma_moment",
        "sigma_bgx",
        "sigma_bgy",
        "sigma_bgz",
        "outliers",
    ];

    /// The numeric columns of [`Pose::CSV_COLUMNS`] (all but `t`, `magnet` and `status`), in
    /// their order: what a program reads in place of the CSV (the Python package's arrays).
    pub fn numeric_columns() -> impl Iterator<Item = &'static str> {
        Pose::CSV_COLUMNS
            .into_iter()
            .filter(|c| !matches!(*c, "t" | "magnet" | "status"))
    }

    /// This pose's values in [`Pose::numeric_columns`] order: what [`Pose::csv_record`] writes,
    /// NaN where it writes nothing.
    pub fn numeric_record(&self) -> [f64; 23] {
        let (s, bg) = (self.sigma(), self.sigma_background());
        [
            self.position.x,
            self.position.y,
            self.position.z,
            self.direction.x,
            self.direction.y,
            self.direction.z,
            self.strength,
            self.background.x,
            self.background.y,
            self.background.z,
            self.cost,
            self.dof as f64,
            self.sensors as f64,
            self.iterations as f64,
            s.x,
            s.y,
            s.z,
            self.sigma_direction(),
            self.sigma_strength(),
            bg.x,
            bg.y,
            bg.z,
            self.outliers as f64,
        ]
    }

    /// This pose as a record in [`Pose::CSV_COLUMNS`] order, the magnet named `magnet`; a sigma
    /// of a state not estimated is empty.
    pub fn csv_record(&self, magnet: &str) -> [String; 26] {
        // Rust's `{:?}` of an f64 is its shortest decimal that reads back to the same bits
        // (`0.1`, `0.0`), with an exponent only at the extremes (`1e-7`), not 300 zeros.
        let value = |v: f64| format!("{v:?}");
        let sigma = |v: f64| {
            if v.is_nan() {
                String::new()
            } else {
                format!("{v:?}")
            }
        };
        let (s, bg) = (self.sigma(), self.sigma_background());
        [
            crate::time::format_seconds(self.t_ns),
            magnet.to_string(),
            value(self.position.x),
            value(self.position.y),
            value(self.position.z),
            value(self.direction.x),
            value(self.direction.y),
            value(self.direction.z),
            value(self.strength),
            value(self.background.x),
            value(self.background.y),
            value(self.background.z),
            value(self.cost),
            self.dof.to_string(),
            self.sensors.to_string(),
            self.iterations.to_string(),
            self.status.as_str().to_string(),
            value(s.x),
            value(s.y),
            value(s.z),
            sigma(self.sigma_direction()),
            sigma(self.sigma_strength()),
            sigma(bg.x),
            sigma(bg.y),
            sigma(bg.z),
            self.outliers.to_string(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_numeric_record_is_what_the_csv_record_writes() {
        let mut pose = Pose::unsolved(1_500_000_000, 0, Termination::ConvergedCost);
        pose.position = Vector3::new(0.01, -0.02, 0.2);
        pose.direction = Vector3::new(0.0, 0.6, 0.8);
        pose.strength = 0.27;
        pose.background = Vector3::new(1e-7, 0.0, -2e-7);
        pose.cost = 3.5;
        (pose.dof, pose.sensors, pose.iterations, pose.outliers) = (7, 4, 5, 1);
        for i in 0..9 {
            pose.covariance[(i, i)] = if i == 5 {
                f64::NAN
            } else {
                1e-6 * (i + 1) as f64
            };
        }
        let record = pose.csv_record("magnet");
        let numeric: Vec<&str> = Pose::CSV_COLUMNS
            .iter()
            .zip(&record)
            .filter(|(column, _)| !["t", "magnet", "status"].contains(column))
            .map(|(_, text)| text.as_str())
            .collect();
        let columns: Vec<&str> = Pose::numeric_columns().collect();
        assert_eq!(columns.len(), pose.numeric_record().len());
        for ((column, text), value) in columns.iter().zip(numeric).zip(pose.numeric_record()) {
            let read = if text.is_empty() {
                f64::NAN
            } else {
                text.parse().unwrap()
            };
            assert!(
                read.to_bits() == value.to_bits() || (read.is_nan() && value.is_nan()),
                "{column}: the CSV writes {text:?}, the record holds {value:?}"
            );
        }
    }
}
