//! The gauge: which parameter combinations the peg-board data cannot determine, and how the
//! calibration fixes them.
//!
//! Two exact or near-exact symmetries of Eq. 7-8 hold for any data:
//!
//! * **Common translation.** r_ik = (p_i + e_i) - (p_mag_k + e_mag) depends on e_i - e_mag only,
//!   so adding one vector t to e_mag and to every e_i leaves every residual unchanged (3 null
//!   directions). Tracking depends on the same differences only, so any choice is exact for the
//!   tracker. Gauge: **e_mag = 0**, i.e. the sensor offsets are reported relative to the magnet's
//!   offset on its mount (e_i - e_mag).
//! * **Common scale.** Multiplying every s_i and m by k multiplies every residual by k: the cost
//!   becomes k^2 times the cost, so there is no information on k beyond the noise (and, without a
//!   gauge, the cost even falls towards the meaningless k -> 0). Tracking is invariant (readings
//!   and model scale together). Gauge, [`ScaleGauge::MeanScale`] by default: **the mean of the 3N
//!   per-axis scale factors is 1** and m is estimated. The sensors' own (manufacturer or ellipsoid)
//!   calibration against the known magnitude of the Earth field is then the absolute reference,
//!   which is better known than the magnet's remanence (vendors give Br to +-2 %, and it drifts by
//!   -0.12 %/degC). [`ScaleGauge::NominalStrength`] instead keeps m at the nominal value of the
//!   rig (from the field model's config) and reports absolute scales against it.
//!
//! Whitening: the residuals are divided by each sensor's sigma, Eq. 7 as written. The noise of a
//! corrected reading is s_ij sigma, so the chi-square is right when the scale factors are 1 on
//! average, which the mean-scale gauge makes true; with the nominal-strength gauge and a nominal m
//! 10 % off, every scale and the chi-square carry that error (20 % on the chi-square).
//!
//!
//! With a uniform field per row (`row_field`) a third: a field u added to every row's and taken
//! from every sensor's constant field (f_i -= (R_i diag(s_i))^-1 u) changes no residual. Gauge:
//! **the sum of the constant fields (sensor frames) is held**, the last sensor's following the
//! others; the solution is then moved so that the rows' mean field is zero
//! ([`crate::RigProblem::to_row_gauge`]), which puts the ambient field's mean into the f_i.
//!
//! Both are applied only where they matter: a stage that frees e_mag alone, or the scales alone,
//! is well posed and runs without constraint; when e_mag and the sensor offsets (or m and the
//! scales) are free together, the values are first moved into the gauge (an exact symmetry for the
//! translation, a rescaling for the scale) and the constraint is imposed by elimination.

use crate::params::{
    num_params, sensor_field, sensor_offset, sensor_scale, ParamGroup, MAGNET_OFFSET, PER_SENSOR,
    STRENGTH,
};
use serde::{Deserialize, Serialize};

/// How the common scale of m and the sensor scales is fixed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScaleGauge {
    /// The mean of all sensors' per-axis scale factors is 1; m is estimated.
    #[default]
    MeanScale,
    /// m is the rig's nominal strength; the scales are absolute against it.
    NominalStrength,
}

impl ScaleGauge {
    /// One line for reports.
    pub fn describe(self) -> &'static str {
        match self {
            ScaleGauge::MeanScale => "mean of all sensor scale factors = 1, m estimated",
            ScaleGauge::NominalStrength => "m = nominal strength, scale factors absolute",
        }
    }
}

/// How the common translation is fixed (one choice; named in the calibration file).
pub const TRANSLATION_GAUGE: &str = "magnet_offset_zero";

/// Rows whose magnet axes differ: the magnet's offset (in its own frame) and the sensors'
/// translation are told apart by the data, and no translation gauge is imposed.
pub const NO_TRANSLATION_GAUGE: &str = "none_axes_turn";

/// A column of the linear map from the solver's variables y to the full parameter vector,
/// x = base + A y: (full index, coefficient) pairs.
pub type Column = Vec<(usize, f64)>;

/// The columns freeing `groups`, in full-vector order. With a gauge, e_mag is held (at 0) when the
/// sensor offsets are free too, and the scale constraint is eliminated when m and the scales are
/// free together (mean scale: the last scale factor follows the others, each free scale column
/// carrying -1 on it; nominal strength: m is held).
///
/// `turning`: the rows' magnet axes differ, so that the magnet's offset (in its own frame) is no
/// longer one vector in the rig frame and the common translation is not a symmetry: no
/// translation gauge then. `BoardOffset` adds three columns, each moving every e_i alike (it
/// is not free together with `SensorOffset`, which already spans it).
pub fn free_columns(
    sensors: usize,
    groups: &[ParamGroup],
    gauge: Option<ScaleGauge>,
    turning: bool,
) -> Vec<Column> {
    let has = |g: ParamGroup| groups.contains(&g);
    let mut free = vec![false; num_params(sensors)];
    for g in groups {
        if matches!(g, ParamGroup::BoardOffset | ParamGroup::BoardHeight) {
            continue;
        }
        for i in g.indices(sensors) {
            free[i] = true;
        }
    }
    let board = has(ParamGroup::BoardOffset) && !has(ParamGroup::SensorOffset) && sensors > 0;
    let height = has(ParamGroup::BoardHeight)
        && !has(ParamGroup::BoardOffset)
        && !has(ParamGroup::SensorOffset)
        && sensors > 0;
    let mut dependent_scale = None;
    let mut dependent_field = None;
    if let Some(gauge) = gauge {
        if has(ParamGroup::RowField) && has(ParamGroup::SensorField) && sensors > 0 {
            let last = sensor_field(sensors - 1);
            free[last..last + 3].fill(false);
            dependent_field = Some(last);
        }
        let translation = has(ParamGroup::SensorOffset) || board || height;
        if has(ParamGroup::MagnetOffset) && translation && sensors > 0 && !turning {
            free[MAGNET_OFFSET..MAGNET_OFFSET + 3].fill(false);
        }
        if has(ParamGroup::Strength) && has(ParamGroup::Scale) && sensors > 0 {
            match gauge {
                ScaleGauge::MeanScale => {
                    let last = sensor_scale(sensors - 1) + 2;
                    free[last] = false;
                    dependent_scale = Some(last);
                }
                ScaleGauge::NominalStrength => free[STRENGTH] = false,
            }
        }
    }
    let within = |i: usize, range: std::ops::Range<usize>| {
        i >= sensor_offset(0) && range.contains(&((i - sensor_offset(0)) % PER_SENSOR))
    };
    let mut columns: Vec<Column> = free
        .iter()
        .enumerate()
        .filter(|(_, &f)| f)
        .map(|(i, _)| match (dependent_scale, dependent_field) {
            (Some(last), _) if within(i, 6..9) => vec![(i, 1.0), (last, -1.0)],
            (_, Some(last)) if within(i, 9..12) => {
                vec![
                    (i, 1.0),
                    (last + (i - sensor_offset(0)) % PER_SENSOR - 9, -1.0),
                ]
            }
            _ => vec![(i, 1.0)],
        })
        .collect();
    if board {
        for c in 0..3 {
            columns.push((0..sensors).map(|i| (sensor_offset(i) + c, 1.0)).collect());
        }
    }
    if height {
        columns.push((0..sensors).map(|i| (sensor_offset(i) + 2, 1.0)).collect());
    }
    columns
}

/// Moves a full parameter vector into the gauge: e_i -= e_mag, e_mag = 0 (exact: no residual
/// changes), then the scale: s and m divided by the mean scale, or multiplied by
/// nominal / m (every residual scales by the same factor).
///
/// With `turning` rows (see [`free_columns`]) the translation is left alone: it is no symmetry.
pub fn to_gauge(x: &mut [f64], gauge: ScaleGauge, nominal_strength: f64, turning: bool) {
    let sensors = (x.len() - crate::params::GLOBALS) / crate::params::PER_SENSOR;
    for c in (0..3).filter(|_| !turning) {
        let e_mag = x[MAGNET_OFFSET + c];
        for i in 0..sensors {
            x[sensor_offset(i) + c] -= e_mag;
        }
        x[MAGNET_OFFSET + c] = 0.0;
    }
    if sensors == 0 {
        return;
    }
    let factor = match gauge {
        ScaleGauge::MeanScale => {
            let sum: f64 = (0..sensors)
                .flat_map(|i| sensor_scale(i)..sensor_scale(i) + 3)
                .map(|j| x[j])
                .sum();
            (3 * sensors) as f64 / sum
        }
        ScaleGauge::NominalStrength => nominal_strength / x[STRENGTH],
    };
    // A negative factor (the scales' mean or m negative) is the exact symmetry s, m -> -s, -m.
    if !(factor.is_finite() && factor != 0.0) {
        return;
    }
    x[STRENGTH] *= factor;
    for i in 0..sensors {
        for scale in &mut x[sensor_scale(i)..sensor_scale(i) + 3] {
            *scale *= factor;
        }
    }
    if gauge == ScaleGauge::NominalStrength {
        x[STRENGTH] = nominal_strength;
    }
}
