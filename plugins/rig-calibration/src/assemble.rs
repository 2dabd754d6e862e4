//! The assembly of the result: the parameters in the reported form (rotation matrices, Euler
//! angles, the direction), each with its 1-sigma propagated from the covariance.

use crate::gauge::{ScaleGauge, NO_TRANSLATION_GAUGE, TRANSLATION_GAUGE};
use crate::identifiability::standard_deviation;
use crate::noise::ReadingNoise;
use crate::options::Schedule;
use crate::params::{
    sensor_field, sensor_offset, sensor_rotation, sensor_scale, vec3, DirectionChart, ParamGroup,
    DIRECTION, MAGNET_OFFSET, STRENGTH,
};
use crate::pose_free::PoseFittedNoise;
use crate::problem::exp_rotation;
use crate::report::{PoseFit, RigCalibration, RowFields, SensorCalibration, StageCost};
use crate::residual_noise::LearnedNoise;
use magtrack_core::SolveReport;
use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};

/// Square roots of the diagonal of D C D^T for a block of the covariance (`indices`), where
/// D (rows x indices) is the derivative of the reported quantities; infinite when the block is.
fn propagate(d: &DMatrix<f64>, covariance: &DMatrix<f64>, indices: &[usize]) -> [f64; 3] {
    let block = DMatrix::from_fn(indices.len(), indices.len(), |a, b| {
        covariance[(indices[a], indices[b])]
    });
    if !block.iter().all(|v| v.is_finite()) {
        return [f64::INFINITY; 3];
    }
    let c = d * block * d.transpose();
    [0, 1, 2].map(|k| standard_deviation(c[(k, k)]))
}

/// Central differences of a 3-vector function of `n` parameters.
fn numeric_derivative(f: &dyn Fn(&[f64]) -> Vector3<f64>, at: &[f64]) -> DMatrix<f64> {
    let h = 1e-7;
    let mut d = DMatrix::zeros(3, at.len());
    for j in 0..at.len() {
        let (mut plus, mut minus) = (at.to_vec(), at.to_vec());
        plus[j] += h;
        minus[j] -= h;
        d.column_mut(j)
            .copy_from(&((f(&plus) - f(&minus)) / (2.0 * h)));
    }
    d
}

fn euler_deg(rotation: &Matrix3<f64>) -> Vector3<f64> {
    let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(*rotation).euler_angles();
    Vector3::new(roll, pitch, yaw) * (180.0 / std::f64::consts::PI)
}

/// The smallest rotation taking the nominal direction to `direction`.
fn direction_rotation(frame: &DirectionChart, direction: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::rotation_between(&frame.centre, direction)
        .unwrap_or_else(Rotation3::identity)
        .into_inner()
}

pub(crate) struct Assembly<'a> {
    pub(crate) x: &'a [f64],
    pub(crate) noise: &'a [ReadingNoise],
    pub(crate) covariance: &'a DMatrix<f64>,
    pub(crate) frame: &'a DirectionChart,
    /// The magnet's frame of rows without a recorded axis (magnet to rig).
    pub(crate) nominal_frame: Matrix3<f64>,
    pub(crate) groups: &'a [ParamGroup],
    /// The rows' axes differ: no translation gauge.
    pub(crate) turning: bool,
    /// The noise at the recorded poses (the rows weighed by it) and with the poses fitted.
    pub(crate) learned: Option<(&'a LearnedNoise, &'a PoseFittedNoise)>,
    pub(crate) sensor_ids: &'a [String],
    pub(crate) schedule: Schedule,
    pub(crate) gauge: Option<ScaleGauge>,
    pub(crate) nominal_strength: f64,
    pub(crate) cost: f64,
    pub(crate) dof: usize,
    pub(crate) residuals: usize,
    pub(crate) parameters: usize,
    pub(crate) report: &'a SolveReport,
    pub(crate) warnings: Vec<String>,
    pub(crate) stages: Vec<StageCost>,
    /// Per row, its fitted uniform field (T, rig frame) when the rows' fields were estimated.
    pub(crate) row_fields: Option<&'a [Vector3<f64>]>,
}

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

pub(crate) fn assemble(a: Assembly) -> RigCalibration {
    let x = a.x;
    let cov = a.covariance;
    let sigma3 = |first: usize| [0, 1, 2].map(|c| standard_deviation(cov[(first + c, first + c)]));
    let ab = [x[DIRECTION], x[DIRECTION + 1]];
    // H in the rig frame for rows without an axis; with per-row axes, the moment's small tilt
    // from the recorded axis, seen from the nominal axis.
    let f0 = a.nominal_frame;
    let direction = f0 * a.frame.direction(ab[0], ab[1]);
    let dh = f0 * a.frame.jacobian(ab[0], ab[1]);
    let d_direction = DMatrix::from_fn(3, 2, |r, c| dh[(r, c)]);
    let direction_indices = [DIRECTION, DIRECTION + 1];
    let frame = DirectionChart::at(&(f0 * a.frame.centre));
    let chart = *a.frame;
    let magnet_euler = |p: &[f64]| {
        euler_deg(&direction_rotation(
            &frame,
            &(f0 * chart.direction(p[0], p[1])),
        ))
    };
    let d_magnet_euler = numeric_derivative(&magnet_euler, &ab);
    let sensors = a
        .sensor_ids
        .iter()
        .enumerate()
        .map(|(i, id)| {
            let w = vec3(x, sensor_rotation(i));
            let rotation = exp_rotation(&w);
            let rotation_indices: Vec<usize> = (0..3).map(|c| sensor_rotation(i) + c).collect();
            let euler = |p: &[f64]| euler_deg(&exp_rotation(&Vector3::new(p[0], p[1], p[2])));
            let d_euler = numeric_derivative(&euler, w.as_slice());
            SensorCalibration {
                id: id.clone(),
                position_offset: arr(&vec3(x, sensor_offset(i))),
                position_offset_sigma: sigma3(sensor_offset(i)),
                rotation: [0, 1, 2].map(|r| [0, 1, 2].map(|c| rotation[(r, c)])),
                rotation_vector: arr(&w),
                rotation_vector_sigma: sigma3(sensor_rotation(i)),
                euler_deg: arr(&euler_deg(&rotation)),
                euler_deg_sigma: propagate(&d_euler, cov, &rotation_indices),
                scale: arr(&vec3(x, sensor_scale(i))),
                scale_sigma: sigma3(sensor_scale(i)),
                reading_sigma: a.noise[i].position,
                background_sigma: a.noise[i].background,
                field: arr(&vec3(x, sensor_field(i))),
                field_sigma: sigma3(sensor_field(i)),
                learned_white: a.learned.map(|(recorded, _)| recorded.white[i]),
                fitted_white: a.learned.map(|(_, fitted)| fitted.noise.white[i]),
            }
        })
        .collect();
    RigCalibration {
        schedule: a.schedule,
        gauge_applied: a.gauge.is_some(),
        translation_gauge: if a.turning {
            NO_TRANSLATION_GAUGE
        } else {
            TRANSLATION_GAUGE
        }
        .to_string(),
        scale_gauge: a.gauge.unwrap_or_default(),
        nominal_strength: a.nominal_strength,
        nominal_direction: arr(&frame.centre),
        strength: x[STRENGTH],
        strength_sigma: standard_deviation(cov[(STRENGTH, STRENGTH)]),
        direction: arr(&direction),
        direction_sigma: propagate(&d_direction, cov, &direction_indices),
        direction_euler_deg: arr(&magnet_euler(&ab)),
        direction_euler_deg_sigma: propagate(&d_magnet_euler, cov, &direction_indices),
        magnet_offset: arr(&vec3(x, MAGNET_OFFSET)),
        magnet_offset_sigma: sigma3(MAGNET_OFFSET),
        cost: a.cost,
        dof: a.dof,
        residuals: a.residuals,
        parameters: a.parameters,
        termination: a.report.termination.as_str().to_string(),
        converged: a.report.termination.is_success(),
        warnings: a.warnings,
        sensors,
        stages: a.stages,
        learned_after: None,
        estimated: a.groups.iter().map(|g| g.key().to_string()).collect(),
        learned_relative: a.learned.map(|(recorded, _)| recorded.relative),
        learned_relative_at: a.learned.map(|(recorded, _)| recorded.relative_at),
        learned_relative_power: a.learned.map(|(recorded, _)| recorded.relative_power),
        pose_fit: a.learned.map(|(_, fitted)| PoseFit {
            point_moved: fitted.point_moved,
            point_sigma: fitted.point_sigma,
            recorded_point_error: fitted.recorded_point_error,
            axis_turned: fitted.axis_turned,
            axis_sigma: fitted.axis_sigma,
            recorded_axis_error: fitted.recorded_axis_error,
            failed: fitted.failed,
            fitted_relative: fitted.noise.relative,
            fitted_relative_power: fitted.noise.relative_power,
            fitted_relative_at: fitted.noise.relative_at,
        }),
        row_field: a.row_fields.map(RowFields::of),
        sweeps: Vec::new(),
    }
}
