//! The parameters of the rig calibration (seed study Eq. 7-8) and their layout in the solver's
//! parameter vector.
//!
//! Full layout, `6 + 12 N` values for N sensors:
//!
//! | index | parameter | unit |
//! |---|---|---|
//! | 0 | m, moment strength | A m^2 |
//! | 1, 2 | (a, b): direction H = normalise(H0 + a u + b v), u, v perpendicular to H0 | 1 |
//! | 3..6 | e_mag, magnet centre minus its mount point | m, the magnet's frame |
//! | 6 + 12 i + 0..3 | e_i, sensor i true minus nominal position | m, rig frame |
//! | 6 + 12 i + 3..6 | w_i, rotation vector of the correction: R_i = R0_i Exp(w_i) | rad |
//! | 6 + 12 i + 6..9 | s_i, per-axis scale applied to the reading | 1 |
//! | 6 + 12 i + 9..12 | f_i, constant field in the reading (hard iron and background) | T, sensor frame |
//!
//! The magnet's frame is the minimal rotation taking +z to the magnet's axis (a row's recorded
//! axis, or the rig's direction): an offset there turns with the magnet, as a holder's does.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Index of the moment strength m.
pub const STRENGTH: usize = 0;
/// First of the two direction coordinates (a, b).
pub const DIRECTION: usize = 1;
/// First of the three magnet offset components.
pub const MAGNET_OFFSET: usize = 3;
/// Parameters shared by all sensors (m, a, b, e_mag).
pub const GLOBALS: usize = 6;
/// Parameters per sensor (e_i, w_i, s_i, f_i).
pub const PER_SENSOR: usize = 12;

/// Length of the full parameter vector for `sensors` sensors.
pub const fn num_params(sensors: usize) -> usize {
    GLOBALS + PER_SENSOR * sensors
}

/// First index of sensor `i`'s position offset e_i.
pub const fn sensor_offset(i: usize) -> usize {
    GLOBALS + PER_SENSOR * i
}

/// First index of sensor `i`'s rotation vector w_i.
pub const fn sensor_rotation(i: usize) -> usize {
    GLOBALS + PER_SENSOR * i + 3
}

/// First index of sensor `i`'s scale s_i.
pub const fn sensor_scale(i: usize) -> usize {
    GLOBALS + PER_SENSOR * i + 6
}

/// First index of sensor `i`'s constant field f_i.
pub const fn sensor_field(i: usize) -> usize {
    GLOBALS + PER_SENSOR * i + 9
}

/// A group of parameters that a stage of the schedule frees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParamGroup {
    /// m, the moment strength.
    Strength,
    /// s_i of every sensor.
    Scale,
    /// e_mag.
    MagnetOffset,
    /// H (two coordinates).
    Direction,
    /// e_i of every sensor.
    SensorOffset,
    /// R_i (rotation vector w_i) of every sensor.
    SensorRotation,
    /// f_i of every sensor: a constant field per sensor (hard iron plus the local background),
    /// for readings not background-subtracted.
    SensorField,
    /// One translation common to every sensor (the board's): three columns each moving every
    /// e_i alike.
    BoardOffset,
    /// The chips' common height above the board: one column moving every e_i's z alike (what a
    /// board's drawing leaves out; its x and y trade off with the magnet's offset along an axis
    /// the tilts turn about).
    BoardHeight,
    /// A uniform field per row, rig frame: the ambient field's change between rows (the Earth's
    /// field drifting, a distant part of the holder), which a constant field per sensor cannot
    /// hold and a tracker estimating its `background` takes out frame by frame. Not in the
    /// parameter vector: each row's three are fitted in closed form and projected out (see
    /// `crate::problem`), their degrees of freedom counted.
    RowField,
}

/// The seed study's order: magnet strength, sensor scaling, magnet position error, magnet
/// orientation, sensor position error, sensor orientation.
pub const PAPER_ORDER: [ParamGroup; 6] = [
    ParamGroup::Strength,
    ParamGroup::Scale,
    ParamGroup::MagnetOffset,
    ParamGroup::Direction,
    ParamGroup::SensorOffset,
    ParamGroup::SensorRotation,
];

impl ParamGroup {
    /// The symbol of the seed study's Eq. 7.
    pub fn name(self) -> &'static str {
        match self {
            ParamGroup::Strength => "m",
            ParamGroup::Scale => "s",
            ParamGroup::MagnetOffset => "e_mag",
            ParamGroup::Direction => "H",
            ParamGroup::SensorOffset => "e_sensor",
            ParamGroup::SensorRotation => "R_sensor",
            ParamGroup::SensorField => "f_sensor",
            ParamGroup::BoardOffset => "e_board",
            ParamGroup::BoardHeight => "z_board",
            ParamGroup::RowField => "f_row",
        }
    }

    /// The name `--estimate` takes.
    pub fn key(self) -> &'static str {
        match self {
            ParamGroup::Strength => "strength",
            ParamGroup::Scale => "scale",
            ParamGroup::MagnetOffset => "magnet_offset",
            ParamGroup::Direction => "direction",
            ParamGroup::SensorOffset => "sensor_offset",
            ParamGroup::SensorRotation => "sensor_rotation",
            ParamGroup::SensorField => "sensor_field",
            ParamGroup::BoardOffset => "board_offset",
            ParamGroup::BoardHeight => "board_height",
            ParamGroup::RowField => "row_field",
        }
    }

    /// Every group, in the order a staged schedule frees them: the constant fields first (they
    /// dwarf everything else in raw readings), then the seed study's order, the board's offset
    /// before the sensors' own; the rows' fields are no stage (they are projected out of every
    /// stage's residuals).
    pub const ALL: [ParamGroup; 10] = [
        ParamGroup::SensorField,
        ParamGroup::Strength,
        ParamGroup::Scale,
        ParamGroup::MagnetOffset,
        ParamGroup::Direction,
        ParamGroup::BoardHeight,
        ParamGroup::BoardOffset,
        ParamGroup::SensorOffset,
        ParamGroup::SensorRotation,
        ParamGroup::RowField,
    ];

    /// The group `--estimate` names `key`, or an error listing the known ones.
    pub fn parse(key: &str) -> Result<ParamGroup, String> {
        ParamGroup::ALL
            .into_iter()
            .find(|g| g.key() == key.trim())
            .ok_or_else(|| {
                format!(
                    "unknown parameter group {key:?}; the groups are: {}",
                    ParamGroup::ALL.map(|g| g.key()).join(", ")
                )
            })
    }

    /// Indices of the group's parameters in the full vector.
    pub fn indices(self, sensors: usize) -> Vec<usize> {
        let per_sensor = |first: fn(usize) -> usize| -> Vec<usize> {
            (0..sensors).flat_map(|i| first(i)..first(i) + 3).collect()
        };
        match self {
            ParamGroup::Strength => vec![STRENGTH],
            ParamGroup::Direction => vec![DIRECTION, DIRECTION + 1],
            ParamGroup::MagnetOffset => (MAGNET_OFFSET..MAGNET_OFFSET + 3).collect(),
            ParamGroup::SensorOffset => per_sensor(sensor_offset),
            ParamGroup::SensorRotation => per_sensor(sensor_rotation),
            ParamGroup::Scale => per_sensor(sensor_scale),
            ParamGroup::SensorField => per_sensor(sensor_field),
            // The e_i it moves together (its columns are built by the gauge's `free_columns`).
            ParamGroup::BoardOffset => per_sensor(sensor_offset),
            ParamGroup::BoardHeight => (0..sensors).map(|i| sensor_offset(i) + 2).collect(),
            ParamGroup::RowField => Vec::new(),
        }
    }
}

/// Readable names of the full parameter vector, for warnings ("sensor left rotation z").
pub fn param_names(sensor_ids: &[String]) -> Vec<String> {
    let axes = ["x", "y", "z"];
    let mut names = vec![
        "magnet strength m".to_string(),
        "magnet direction a".to_string(),
        "magnet direction b".to_string(),
    ];
    names.extend(axes.iter().map(|a| format!("magnet offset {a}")));
    for id in sensor_ids {
        for what in ["offset", "rotation", "scale", "field"] {
            names.extend(axes.iter().map(|a| format!("sensor {id} {what} {a}")));
        }
    }
    names
}

/// The chart of the magnet direction around its nominal value: the tracker's, one implementation
/// for both (no pole within 90 degrees of the nominal direction, so small direction errors are
/// always well parameterised).
pub use magtrack_tracker::state::DirectionChart;

/// One sensor's calibration parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorParams {
    /// e_i, true minus nominal position, m, rig frame.
    pub offset: Vector3<f64>,
    /// w_i, rotation vector (axis times angle, rad) of the correction Rcorr_i: the true sensor to
    /// rig rotation is R0_i Exp(w_i).
    pub rotation: Vector3<f64>,
    /// s_i, per-axis factor applied to the sensor's readings (1 is ideal; the inverse of the
    /// sensor's gain).
    pub scale: Vector3<f64>,
    /// f_i, the constant field subtracted from the readings before the scale, T, sensor frame.
    pub field: Vector3<f64>,
}

/// Every calibration parameter, in physical form.
#[derive(Debug, Clone, PartialEq)]
pub struct RigParams {
    /// m, A m^2.
    pub strength: f64,
    /// (a, b) in the [`DirectionChart`] of the nominal direction.
    pub direction: [f64; 2],
    /// e_mag, magnet centre minus its mount point, m, the magnet's frame.
    pub magnet_offset: Vector3<f64>,
    /// Rig order.
    pub sensors: Vec<SensorParams>,
}

impl RigParams {
    /// Zero errors, unit scale, nominal direction and the given strength: where every schedule
    /// starts.
    pub fn nominal(strength: f64, sensors: usize) -> Self {
        RigParams {
            strength,
            direction: [0.0; 2],
            magnet_offset: Vector3::zeros(),
            sensors: vec![
                SensorParams {
                    offset: Vector3::zeros(),
                    rotation: Vector3::zeros(),
                    scale: Vector3::repeat(1.0),
                    field: Vector3::zeros(),
                };
                sensors
            ],
        }
    }

    /// The full parameter vector (layout in the module docs).
    pub fn to_vec(&self) -> Vec<f64> {
        let mut x = vec![0.0; num_params(self.sensors.len())];
        x[STRENGTH] = self.strength;
        x[DIRECTION..DIRECTION + 2].copy_from_slice(&self.direction);
        x[MAGNET_OFFSET..MAGNET_OFFSET + 3].copy_from_slice(self.magnet_offset.as_slice());
        for (i, s) in self.sensors.iter().enumerate() {
            x[sensor_offset(i)..sensor_offset(i) + 3].copy_from_slice(s.offset.as_slice());
            x[sensor_rotation(i)..sensor_rotation(i) + 3].copy_from_slice(s.rotation.as_slice());
            x[sensor_scale(i)..sensor_scale(i) + 3].copy_from_slice(s.scale.as_slice());
            x[sensor_field(i)..sensor_field(i) + 3].copy_from_slice(s.field.as_slice());
        }
        x
    }

    /// From a full parameter vector; its length fixes the number of sensors.
    // `usize::is_multiple_of` needs Rust 1.87; the workspace's rust-version is 1.85.
    #[allow(clippy::manual_is_multiple_of)]
    pub fn from_slice(x: &[f64]) -> Self {
        assert!(
            x.len() >= GLOBALS && (x.len() - GLOBALS) % PER_SENSOR == 0,
            "a rig parameter vector has 6 + 12 N values, not {}",
            x.len()
        );
        let sensors = (x.len() - GLOBALS) / PER_SENSOR;
        RigParams {
            strength: x[STRENGTH],
            direction: [x[DIRECTION], x[DIRECTION + 1]],
            magnet_offset: vec3(x, MAGNET_OFFSET),
            sensors: (0..sensors)
                .map(|i| SensorParams {
                    offset: vec3(x, sensor_offset(i)),
                    rotation: vec3(x, sensor_rotation(i)),
                    scale: vec3(x, sensor_scale(i)),
                    field: vec3(x, sensor_field(i)),
                })
                .collect(),
        }
    }
}

/// Three consecutive values as a vector.
#[inline]
pub(crate) fn vec3(x: &[f64], first: usize) -> Vector3<f64> {
    Vector3::new(x[first], x[first + 1], x[first + 2])
}
