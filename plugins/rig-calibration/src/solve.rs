//! The schedule (the seed study's stages, then everything jointly), the checks of the input, the
//! identifiability analysis at the solution and the assembly of the result.

use crate::error::RigCalibrationError;
use crate::gauge::{free_columns, to_gauge, Column, ScaleGauge, TRANSLATION_GAUGE};
use crate::noise::ReadingNoise;
use crate::params::{
    param_names, sensor_offset, sensor_rotation, sensor_scale, vec3, DirectionFrame, RigParams,
    DIRECTION, MAGNET_OFFSET, PAPER_ORDER, STRENGTH,
};
use crate::problem::{exp_rotation, RigProblem};
use crate::report::{RigCalibration, SensorCalibration, StageCost};
use crate::PegMeasurement;
use magtrack_core::solver::sum_of_squares;
use magtrack_core::{FieldModel, Geometry, MagnetState, Problem, SolveReport, Solver, Workspace};
use magtrack_lm::LevenbergMarquardt;
use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

/// The range of the seed study's sensor (PhidgetSpatial 1044, HMC5883L class): +-5.5 G.
pub const SEED_SATURATION: f64 = 5.5e-4;

/// How the solution is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// The seed study's: one group at a time in the order m, s, e_mag, H, e_sensor, R_sensor,
    /// each from the values the previous stages found, then all parameters jointly.
    #[default]
    Staged,
    /// One joint solve from zero errors, unit scales and the nominal moment.
    Joint,
}

/// When a parameter counts as poorly determined.
#[derive(Debug, Clone, PartialEq)]
pub struct Thresholds {
    /// 1-sigma of a position offset, m.
    pub position: f64,
    /// 1-sigma of a rotation-vector component or direction coordinate, rad.
    pub angle: f64,
    /// 1-sigma of a scale factor.
    pub scale: f64,
    /// Relative 1-sigma of the strength.
    pub strength: f64,
    /// A singular value of the column-normalised Jacobian below this fraction of the largest
    /// marks a combination of parameters that changes no residual.
    pub null_space: f64,
    /// A direction along which the true curvature of the cost is below this fraction of the
    /// Gauss-Newton curvature J^T J is one the data does not determine (a symmetry that moves
    /// the residuals without changing the cost); see the identifiability analysis.
    pub flat: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            position: 1e-3,
            angle: 1f64.to_radians(),
            scale: 0.01,
            strength: 0.01,
            null_space: 1e-7,
            flat: 0.1,
        }
    }
}

/// Options of [`calibrate_rig_with`].
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationOptions {
    pub schedule: Schedule,
    pub scale_gauge: ScaleGauge,
    /// Impose the gauge (default). Off only for diagnostics: the identifiability analysis then
    /// names the gauge freedoms as undetermined.
    pub apply_gauge: bool,
    /// A reading with any axis at or beyond this magnitude (T) is saturated; None: no check.
    /// The readings are background-subtracted: for a conservative check give the sensor's range
    /// minus the background magnitude. Default: the seed sensor's +-5.5 G.
    pub saturation: Option<f64>,
    /// Iteration limit of each solve by the default solver ([`seed_solver`]); a solver given to
    /// [`calibrate_rig_with_solver`] keeps its own.
    pub max_iterations: u32,
    pub thresholds: Thresholds,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        CalibrationOptions {
            schedule: Schedule::Staged,
            scale_gauge: ScaleGauge::MeanScale,
            apply_gauge: true,
            saturation: Some(SEED_SATURATION),
            max_iterations: 200,
            thresholds: Thresholds::default(),
        }
    }
}

/// Calibrates a rig from peg-board measurements with the default options: the seed study's
/// staged schedule, then the joint solve, in the default gauge (e_mag = 0, mean scale = 1).
///
/// `nominal` gives the sensors' nominal poses and the nominal moment (direction and strength);
/// its `magnet_offset` is not used. `sensor_ids` and `sigma` (per-axis 1-sigma of the averaged
/// readings, T) are in rig order, like each measurement's readings.
pub fn calibrate_rig(
    model: &dyn FieldModel,
    nominal: &Geometry,
    sensor_ids: &[String],
    sigma: &[f64],
    measurements: &[PegMeasurement],
) -> Result<RigCalibration, RigCalibrationError> {
    calibrate_rig_with(
        model,
        nominal,
        sensor_ids,
        sigma,
        measurements,
        &CalibrationOptions::default(),
    )
}

/// [`calibrate_rig`] with explicit options.
pub fn calibrate_rig_with(
    model: &dyn FieldModel,
    nominal: &Geometry,
    sensor_ids: &[String],
    sigma: &[f64],
    measurements: &[PegMeasurement],
    options: &CalibrationOptions,
) -> Result<RigCalibration, RigCalibrationError> {
    let noise: Vec<ReadingNoise> = sigma
        .iter()
        .map(|&s| ReadingNoise::independent(s))
        .collect();
    calibrate_rig_with_noise(model, nominal, sensor_ids, &noise, measurements, options)
}

/// [`calibrate_rig_with`] for readings whose error has a part common to all positions of a
/// sensor (the subtracted background's): `noise` per sensor, rig order, e.g. from
/// [`ReadingNoise::averaged`]. The fit is then generalised least squares with that covariance,
/// and the chi-square and 1-sigma account for both parts.
pub fn calibrate_rig_with_noise(
    model: &dyn FieldModel,
    nominal: &Geometry,
    sensor_ids: &[String],
    noise: &[ReadingNoise],
    measurements: &[PegMeasurement],
    options: &CalibrationOptions,
) -> Result<RigCalibration, RigCalibrationError> {
    let solver = seed_solver(options.max_iterations);
    calibrate_rig_with_solver(
        model,
        nominal,
        sensor_ids,
        noise,
        measurements,
        options,
        &solver,
    )
}

/// The solver the calibration uses where the caller does not choose one: the seed study's
/// Levenberg-Marquardt (magtrack's, lambda0 = 0.01) with `max_iterations` per solve.
pub fn seed_solver(max_iterations: u32) -> LevenbergMarquardt {
    LevenbergMarquardt {
        lambda0: 0.01,
        max_iterations,
        ..LevenbergMarquardt::default()
    }
}

/// [`calibrate_rig_with_noise`] with any [`Solver`] for every stage and the joint solve (its own
/// iteration limit applies; `options.max_iterations` does not). A solver that stops short of a
/// minimum shows in [`RigCalibration::stages`] and in a warning about the joint solve.
pub fn calibrate_rig_with_solver(
    model: &dyn FieldModel,
    nominal: &Geometry,
    sensor_ids: &[String],
    noise: &[ReadingNoise],
    measurements: &[PegMeasurement],
    options: &CalibrationOptions,
    solver: &dyn Solver,
) -> Result<RigCalibration, RigCalibrationError> {
    let gauge = options.apply_gauge.then_some(options.scale_gauge);
    let mut warnings = check_input(model, nominal, sensor_ids, noise, measurements, options)?;
    let n = nominal.sensors.len();
    let nominal_strength = nominal.moment.norm();
    let mut problem = RigProblem::with_noise(model, nominal, noise, measurements);
    let mut ws = Workspace::default();
    let mut x = RigParams::nominal(nominal_strength, n).to_vec();

    let mut stages = vec![StageCost {
        stage: "initial".into(),
        cost: cost_at(&mut problem, &x),
        iterations: 0,
        termination: "-".into(),
    }];
    if options.schedule == Schedule::Staged {
        for group in PAPER_ORDER {
            let report = solve_stage(
                &mut problem,
                solver,
                &mut ws,
                &mut x,
                free_columns(n, &[group], None),
            );
            stages.push(stage_cost(group.name(), &report));
        }
    }
    if let Some(gauge) = gauge {
        to_gauge(&mut x, gauge, nominal_strength);
    }
    let columns = free_columns(n, &PAPER_ORDER, gauge);
    let mut report = solve_stage(&mut problem, solver, &mut ws, &mut x, columns.clone());
    stages.push(stage_cost("joint", &report));
    // R_i diag(s_i) is what the data determines: a half turn of a sensor about one axis is the
    // same as negating its other two scale factors. Prefer positive scales, then polish.
    if positive_scales(&mut x, n) {
        if let Some(gauge) = gauge {
            to_gauge(&mut x, gauge, nominal_strength);
        }
        report = solve_stage(&mut problem, solver, &mut ws, &mut x, columns.clone());
        stages.push(stage_cost("joint (positive scales)", &report));
    }
    if x[STRENGTH] < 0.0 {
        warnings.push(format!(
            "the magnet strength came out negative ({:.4} A m^2): the moment points against the \
             nominal direction; check which pole faces where on the mount",
            x[STRENGTH]
        ));
    }
    for (i, id) in sensor_ids.iter().enumerate() {
        let scale = vec3(&x, sensor_scale(i));
        if let Some(axis) = (0..3).find(|&a| scale[a] < 0.0) {
            warnings.push(format!(
                "sensor {} scale {} is negative ({:.4}): that axis reads inverted (a wiring error \
                 or a left-handed sensor frame); no rotation can absorb it",
                id,
                ["x", "y", "z"][axis],
                scale[axis]
            ));
        }
    }
    let workspace_covariance = report.has_covariance.then(|| ws.covariance().to_vec());

    // The Jacobian at the solution: rank, undetermined combinations, covariance.
    problem.set_base(&x);
    problem.set_columns(columns.clone());
    let (m, p) = (problem.num_residuals(), problem.num_params());
    let mut r = vec![0.0; m];
    let mut jac = vec![0.0; m * p];
    let evaluated = problem.evaluate(&vec![0.0; p], &mut r, Some(&mut jac));
    let cost = if evaluated {
        sum_of_squares(&r)
    } else {
        report.cost
    };
    let names = param_names(sensor_ids);
    let column_names: Vec<String> = columns.iter().map(|c| names[c[0].0].clone()).collect();
    let analysis = if evaluated {
        analyse(&mut problem, &jac, m, p, &options.thresholds)
    } else {
        Analysis::undetermined(p)
    };
    let covariance_y = match workspace_covariance {
        Some(c) if analysis.null.is_empty() && analysis.flat.is_empty() => {
            DMatrix::from_row_slice(p, p, &c)
        }
        _ => analysis.covariance.clone(),
    };
    let covariance = full_covariance(&columns, &covariance_y, &analysis.undetermined, x.len());

    if !report.termination.is_success() {
        warnings.push(format!(
            "the joint solve ended with {} after {} iterations{}",
            report.termination.as_str(),
            report.iterations,
            if analysis.null.is_empty() {
                ": the result may not be a minimum".to_string()
            } else {
                ": the Jacobian is singular there (see the undetermined parameters)".to_string()
            }
        ));
    }
    if !evaluated {
        warnings.push("the model is not finite at the solution".into());
    }
    for (col, norm) in analysis.column_norms.iter().enumerate() {
        if *norm == 0.0 {
            warnings.push(format!(
                "{} has no effect on the residuals: it is not determined",
                column_names[col]
            ));
        }
    }
    let describe = |vector: &[f64]| {
        let mut terms: Vec<(usize, f64)> = vector
            .iter()
            .enumerate()
            .filter(|(_, v)| v.abs() >= 0.1)
            .map(|(j, v)| (j, *v))
            .collect();
        terms.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
        terms
            .iter()
            .take(12)
            .map(|(j, v)| format!("{} ({v:+.2})", column_names[*j]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    for (ratio, vector) in &analysis.null {
        warnings.push(format!(
            "not determined by the data (no residual changes along it; relative singular value \
             {ratio:.1e}): the combination {}",
            describe(vector)
        ));
    }
    for (rho, vector) in &analysis.flat {
        let how = if *rho < 0.0 {
            format!("the cost still falls along it: curvature {rho:.2} of J^T J's")
        } else {
            format!("the cost is flat along it: curvature {rho:.2} of J^T J's")
        };
        warnings.push(format!(
            "not determined by the data ({how}): the combination {}",
            describe(vector)
        ));
    }
    let sigma_of = |i: usize| standard_deviation(covariance[(i, i)]);
    let poorly = poorly_determined(&x, &names, &sigma_of, &options.thresholds, nominal_strength);
    if !poorly.is_empty() {
        warnings.push(format!(
            "poorly determined (1-sigma above the thresholds): {}",
            poorly.join(", ")
        ));
    }
    let dof = m.saturating_sub(p);
    if dof > 0 && cost > dof as f64 + 5.0 * (2.0 * dof as f64).sqrt() {
        warnings.push(format!(
            "the fit is worse than the noise model: chi-square {cost:.1} for {dof} degrees of \
             freedom (reduced {:.2}); the field model or the stated sigma does not describe the \
             data, and the 1-sigma values (which assume they do) are optimistic",
            cost / dof as f64
        ));
    }

    let frame = *problem.direction_frame();
    Ok(assemble(Assembly {
        x: &x,
        noise,
        covariance: &covariance,
        frame: &frame,
        sensor_ids,
        schedule: options.schedule,
        gauge,
        nominal_strength,
        cost,
        dof,
        residuals: m,
        parameters: p,
        report: &report,
        warnings,
        stages,
    }))
}

fn stage_cost(stage: &str, report: &SolveReport) -> StageCost {
    StageCost {
        stage: stage.to_string(),
        cost: report.cost,
        iterations: report.iterations,
        termination: report.termination.as_str().to_string(),
    }
}

/// Turns pairs of negative scale factors of a sensor into a half turn of its rotation about the
/// third axis (R diag(s) is unchanged: Rot_c(pi) = diag with -1 on the other two axes). Returns
/// whether anything changed. A single negative factor (a reflection) stays.
fn positive_scales(x: &mut [f64], sensors: usize) -> bool {
    let mut changed = false;
    for i in 0..sensors {
        loop {
            let scale = vec3(x, sensor_scale(i));
            let negative: Vec<usize> = (0..3).filter(|&a| scale[a] < 0.0).collect();
            if negative.len() < 2 {
                break;
            }
            let (a, b) = (negative[0], negative[1]);
            let c = 3 - a - b;
            let half_turn = Rotation3::from_axis_angle(
                &nalgebra::Unit::new_unchecked(Vector3::ith(c, 1.0)),
                std::f64::consts::PI,
            );
            let w = vec3(x, sensor_rotation(i));
            let rotation = Rotation3::new(w) * half_turn;
            let w = rotation.scaled_axis();
            x[sensor_rotation(i)..sensor_rotation(i) + 3].copy_from_slice(w.as_slice());
            x[sensor_scale(i) + a] = -scale[a];
            x[sensor_scale(i) + b] = -scale[b];
            changed = true;
        }
    }
    changed
}

/// Chi-square at full parameters `x`.
fn cost_at(problem: &mut RigProblem, x: &[f64]) -> f64 {
    problem.set_base(x);
    problem.set_columns(Vec::new());
    let mut r = vec![0.0; problem.num_residuals()];
    if problem.evaluate(&[], &mut r, None) {
        sum_of_squares(&r)
    } else {
        f64::NAN
    }
}

/// Solves over `columns` from `x`, leaving the estimate in `x`.
fn solve_stage(
    problem: &mut RigProblem,
    solver: &dyn Solver,
    ws: &mut Workspace,
    x: &mut Vec<f64>,
    columns: Vec<Column>,
) -> SolveReport {
    problem.set_base(x);
    problem.set_columns(columns);
    let mut y = vec![0.0; problem.num_params()];
    let report = solver.solve(problem, &mut y, ws);
    *x = problem.full_params(&y);
    report
}

/// Input checks. Errors for what cannot give a calibration; warnings for what gives a partial one.
fn check_input(
    model: &dyn FieldModel,
    nominal: &Geometry,
    sensor_ids: &[String],
    noise: &[ReadingNoise],
    measurements: &[PegMeasurement],
    options: &CalibrationOptions,
) -> Result<Vec<String>, RigCalibrationError> {
    let n = nominal.sensors.len();
    if n == 0 {
        return Err(RigCalibrationError::NoSensors);
    }
    for (what, found) in [("sensor_ids", sensor_ids.len()), ("sigma", noise.len())] {
        if found != n {
            return Err(RigCalibrationError::Shape {
                what: what.into(),
                expected: n,
                found,
            });
        }
    }
    let mut ids = HashSet::new();
    for id in sensor_ids {
        if !ids.insert(id) {
            return Err(RigCalibrationError::DuplicateId(id.clone()));
        }
    }
    for (i, pose) in nominal.sensors.iter().enumerate() {
        if !(pose.position.iter().all(|v| v.is_finite())
            && pose.rotation.iter().all(|v| v.is_finite()))
        {
            return Err(RigCalibrationError::NominalPose {
                sensor: sensor_ids[i].clone(),
            });
        }
        if !(noise[i].position.is_finite() && noise[i].position > 0.0) {
            return Err(RigCalibrationError::Sigma {
                sensor: sensor_ids[i].clone(),
                sigma: noise[i].position,
            });
        }
        if !(noise[i].background.is_finite() && noise[i].background >= 0.0) {
            return Err(RigCalibrationError::BackgroundSigma {
                sensor: sensor_ids[i].clone(),
                sigma: noise[i].background,
            });
        }
    }
    let moment = nominal.moment;
    if !(moment.iter().all(|v| v.is_finite()) && moment.norm() > 0.0) {
        return Err(RigCalibrationError::NominalMoment([
            moment.x, moment.y, moment.z,
        ]));
    }
    if measurements.is_empty() {
        return Err(RigCalibrationError::NoMeasurements);
    }
    for (k, measurement) in measurements.iter().enumerate() {
        let p = measurement.magnet_position;
        if !p.iter().all(|v| v.is_finite()) {
            return Err(RigCalibrationError::MagnetPosition {
                position: k,
                value: [p.x, p.y, p.z],
            });
        }
        if measurement.readings.len() != n {
            return Err(RigCalibrationError::Shape {
                what: format!("readings of position {k}"),
                expected: n,
                found: measurement.readings.len(),
            });
        }
        for (i, b) in measurement.readings.iter().enumerate() {
            if !b.iter().all(|v| v.is_finite()) {
                return Err(RigCalibrationError::NonFinite {
                    position: k,
                    sensor: sensor_ids[i].clone(),
                    reading: [b.x, b.y, b.z],
                });
            }
            if let Some(limit) = options.saturation {
                if let Some(axis) = (0..3).find(|&a| b[a].abs() >= limit) {
                    return Err(RigCalibrationError::Saturated {
                        position: k,
                        sensor: sensor_ids[i].clone(),
                        axis,
                        value: b[axis],
                        limit,
                    });
                }
            }
            let state = MagnetState {
                position: p,
                moment,
            };
            let point = nominal.sensors[i].position;
            if (point - p).norm() == 0.0
                || !model.field(&state, &point).iter().all(|v| v.is_finite())
            {
                return Err(RigCalibrationError::ModelNotFinite {
                    position: k,
                    sensor: sensor_ids[i].clone(),
                });
            }
        }
    }
    let gauge = options.apply_gauge.then_some(options.scale_gauge);
    let parameters = free_columns(n, &PAPER_ORDER, gauge).len();
    let residuals = 3 * n * measurements.len();
    if residuals < parameters {
        return Err(RigCalibrationError::TooFewMeasurements {
            residuals,
            positions: measurements.len(),
            sensors: n,
            parameters,
        });
    }
    Ok(spread_warnings(measurements))
}

/// Warnings about where the magnet was put: one point, or one line (rotations of the whole rig
/// about that line then leave every residual unchanged).
fn spread_warnings(measurements: &[PegMeasurement]) -> Vec<String> {
    let k = measurements.len() as f64;
    let centre = measurements
        .iter()
        .map(|m| m.magnet_position)
        .sum::<Vector3<f64>>()
        / k;
    let scatter = measurements
        .iter()
        .map(|m| {
            let d = m.magnet_position - centre;
            d * d.transpose()
        })
        .sum::<Matrix3<f64>>()
        / k;
    let eigen = scatter.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let (first, second) = (eigen.eigenvalues[order[0]], eigen.eigenvalues[order[1]]);
    if first.is_nan() || first <= 0.0 {
        return vec![format!(
            "all {} magnet positions are the same point: the data cannot separate position, \
             rotation and scale errors",
            measurements.len()
        )];
    }
    if second <= 1e-10 * first {
        let d = eigen.eigenvectors.column(order[0]);
        return vec![format!(
            "all {} magnet positions lie on one line (through ({:.4}, {:.4}, {:.4}) m along \
             ({:.3}, {:.3}, {:.3})): a rotation of the sensors and the magnet direction about \
             that line changes no residual; spread the positions over a plane",
            measurements.len(),
            centre.x,
            centre.y,
            centre.z,
            d[0],
            d[1],
            d[2]
        )];
    }
    Vec::new()
}

/// The identifiability of the parameters at the solution.
#[derive(Debug, Clone)]
struct Analysis {
    column_norms: Vec<f64>,
    /// Null directions of J: (singular value / largest, direction in column-normalised
    /// coordinates).
    null: Vec<(f64, Vec<f64>)>,
    /// Directions along which the cost is flat although J is not: (true curvature / J^T J
    /// curvature, direction in column-normalised coordinates).
    flat: Vec<(f64, Vec<f64>)>,
    /// Per column: involved in a null or flat direction (or without any effect).
    undetermined: Vec<bool>,
    /// The Gauss-Newton covariance (J^T J)^+ over the determined directions, in the solver's
    /// coordinates.
    covariance: DMatrix<f64>,
}

impl Analysis {
    fn undetermined(p: usize) -> Self {
        Analysis {
            column_norms: vec![f64::NAN; p],
            null: Vec::new(),
            flat: Vec::new(),
            undetermined: vec![true; p],
            covariance: DMatrix::from_element(p, p, f64::NAN),
        }
    }
}

/// The gradient J^T r of half the cost at solver variables `y`.
fn gradient(problem: &mut RigProblem, y: &[f64], m: usize) -> Option<Vec<f64>> {
    let p = y.len();
    let mut r = vec![0.0; m];
    let mut jac = vec![0.0; m * p];
    if !problem.evaluate(y, &mut r, Some(&mut jac)) {
        return None;
    }
    let mut g = vec![0.0; p];
    for (row, ri) in jac.chunks_exact(p).zip(&r) {
        for (gj, jij) in g.iter_mut().zip(row) {
            *gj += jij * ri;
        }
    }
    Some(g)
}

/// Identifiability in two steps, both in column-normalised coordinates (each column of J scaled
/// to unit norm, so units do not matter):
///
/// 1. The SVD of J: singular values below `null_space` times the largest are directions that
///    change no residual (e.g. e_mag with every e_i).
/// 2. The full Hessian of the cost, H = J^T J + sum r_i d2r_i (central differences of the
///    gradient J^T r), against the Gauss-Newton curvature J^T J on the rest: the generalised
///    eigenvalues rho of (H, J^T J). A symmetry that moves the residuals without changing the
///    cost (a rotation of the whole rig about the line of collinear positions rotates every
///    residual) has J v = G r, not 0: J^T J sees a curvature of the size of the noise and gives a
///    finite, meaningless 1-sigma, while the true curvature cancels (rho ~ 0). rho below
///    `flat` marks such a direction; rho < 0 a direction along which the cost still falls.
///    For a determined direction at a fit to noise, rho is 1 to within the residual-to-signal
///    ratio.
fn analyse(
    problem: &mut RigProblem,
    jac: &[f64],
    m: usize,
    p: usize,
    thresholds: &Thresholds,
) -> Analysis {
    let mut j = DMatrix::from_row_slice(m, p, jac);
    let column_norms: Vec<f64> = (0..p).map(|c| j.column(c).norm()).collect();
    for (c, &norm) in column_norms.iter().enumerate() {
        if norm > 0.0 {
            j.column_mut(c).scale_mut(1.0 / norm);
        }
    }
    let mut undetermined: Vec<bool> = column_norms.iter().map(|&n| n == 0.0).collect();
    let svd = j.svd(false, true);
    let v_t = svd.v_t.expect("SVD computed with V");
    let largest = svd.singular_values.max();
    let mut null = Vec::new();
    // Basis of the determined subspace with B^T (J^T J) B = I: columns v_k / s_k.
    let mut basis_columns = Vec::new();
    for (k, &s) in svd.singular_values.iter().enumerate() {
        let v = v_t.row(k).transpose();
        if s > thresholds.null_space * largest {
            basis_columns.push(v / s);
        } else {
            null.push((s / largest, v.iter().copied().collect::<Vec<f64>>()));
        }
    }
    let basis = if basis_columns.is_empty() {
        DMatrix::zeros(p, 0)
    } else {
        DMatrix::from_columns(&basis_columns)
    };

    // The Hessian by central differences of the gradient, steps that move the residuals by
    // 1e-4 (whitened units) each.
    let mut flat = Vec::new();
    let mut directions = basis.clone();
    let hessian = (|| {
        let mut h = DMatrix::zeros(p, p);
        for c in 0..p {
            if column_norms[c] == 0.0 {
                continue;
            }
            let step = 1e-4 / column_norms[c];
            let mut y = vec![0.0; p];
            y[c] = step;
            let plus = gradient(problem, &y, m)?;
            y[c] = -step;
            let minus = gradient(problem, &y, m)?;
            for a in 0..p {
                h[(a, c)] = (plus[a] - minus[a]) / (2.0 * step);
            }
        }
        Some(h)
    })();
    if let Some(mut h) = hessian {
        h = (&h + h.transpose()) * 0.5;
        for a in 0..p {
            for b in 0..p {
                let scale = column_norms[a] * column_norms[b];
                h[(a, b)] = if scale > 0.0 { h[(a, b)] / scale } else { 0.0 };
            }
        }
        if basis.ncols() > 0 {
            let reduced = basis.transpose() * &h * &basis;
            let reduced = (&reduced + reduced.transpose()) * 0.5;
            let eigen = reduced.symmetric_eigen();
            directions = &basis * &eigen.eigenvectors;
            let mut keep = Vec::new();
            for (k, &rho) in eigen.eigenvalues.iter().enumerate() {
                let w = directions.column(k);
                if rho < thresholds.flat {
                    let unit = w.normalize();
                    flat.push((rho, unit.iter().copied().collect::<Vec<f64>>()));
                } else {
                    keep.push(w.into_owned());
                }
            }
            directions = if keep.is_empty() {
                DMatrix::zeros(p, 0)
            } else {
                DMatrix::from_columns(&keep)
            };
        }
    }
    for (_, v) in null.iter().chain(&flat) {
        for (c, flag) in undetermined.iter_mut().enumerate() {
            if v[c].abs() >= 0.1 {
                *flag = true;
            }
        }
    }
    // (J^T J)^+ over the kept directions: sum of w w^T (B^T J^T J B = I), unscaled.
    let mut covariance = &directions * directions.transpose();
    for a in 0..p {
        for b in 0..p {
            let scale = column_norms[a] * column_norms[b];
            covariance[(a, b)] = if scale > 0.0 {
                covariance[(a, b)] / scale
            } else {
                f64::NAN
            };
        }
    }
    Analysis {
        column_norms,
        null,
        flat,
        undetermined,
        covariance,
    }
}

/// Covariance of the full parameter vector, A C A^T; parameters that depend on an undetermined
/// column get infinite variance, parameters held by the gauge zero.
fn full_covariance(
    columns: &[Column],
    covariance_y: &DMatrix<f64>,
    undetermined: &[bool],
    n_full: usize,
) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(n_full, columns.len());
    for (c, column) in columns.iter().enumerate() {
        for &(i, coefficient) in column {
            a[(i, c)] = coefficient;
        }
    }
    let mut determined = covariance_y.clone();
    for (c, &flag) in undetermined.iter().enumerate() {
        if flag {
            determined.row_mut(c).fill(0.0);
            determined.column_mut(c).fill(0.0);
        }
    }
    let mut full = &a * determined * a.transpose();
    for (c, column) in columns.iter().enumerate() {
        if undetermined[c] {
            for &(i, _) in column {
                full[(i, i)] = f64::INFINITY;
            }
        }
    }
    full
}

/// Names and 1-sigma of the parameters above the thresholds.
// `!(s <= limit)`: a 1-sigma or a limit that is NaN counts as poorly determined too.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
fn poorly_determined(
    x: &[f64],
    names: &[String],
    sigma_of: &dyn Fn(usize) -> f64,
    thresholds: &Thresholds,
    nominal_strength: f64,
) -> Vec<String> {
    let sensors = (x.len() - crate::params::GLOBALS) / crate::params::PER_SENSOR;
    let mut out = Vec::new();
    let mut check = |i: usize, limit: f64, factor: f64, unit: &str| {
        let s = sigma_of(i);
        if !(s <= limit) {
            out.push(format!("{} (1-sigma {:.3} {unit})", names[i], s * factor));
        }
    };
    check(
        STRENGTH,
        thresholds.strength * x[STRENGTH].abs().max(nominal_strength * 1e-3),
        1.0,
        "A m^2",
    );
    for i in DIRECTION..DIRECTION + 2 {
        check(i, thresholds.angle, 180.0 / std::f64::consts::PI, "deg");
    }
    for i in MAGNET_OFFSET..MAGNET_OFFSET + 3 {
        check(i, thresholds.position, 1e3, "mm");
    }
    for s in 0..sensors {
        for c in 0..3 {
            check(sensor_offset(s) + c, thresholds.position, 1e3, "mm");
            check(
                sensor_rotation(s) + c,
                thresholds.angle,
                180.0 / std::f64::consts::PI,
                "deg",
            );
            check(sensor_scale(s) + c, thresholds.scale, 1.0, "");
        }
    }
    out
}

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

/// sqrt of a variance; a variance that is not a number means undetermined.
fn standard_deviation(variance: f64) -> f64 {
    if variance.is_nan() {
        f64::INFINITY
    } else {
        variance.max(0.0).sqrt()
    }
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
fn direction_rotation(frame: &DirectionFrame, direction: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::rotation_between(&frame.nominal, direction)
        .unwrap_or_else(Rotation3::identity)
        .into_inner()
}

struct Assembly<'a> {
    x: &'a [f64],
    noise: &'a [ReadingNoise],
    covariance: &'a DMatrix<f64>,
    frame: &'a DirectionFrame,
    sensor_ids: &'a [String],
    schedule: Schedule,
    gauge: Option<ScaleGauge>,
    nominal_strength: f64,
    cost: f64,
    dof: usize,
    residuals: usize,
    parameters: usize,
    report: &'a SolveReport,
    warnings: Vec<String>,
    stages: Vec<StageCost>,
}

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn assemble(a: Assembly) -> RigCalibration {
    let x = a.x;
    let cov = a.covariance;
    let sigma3 = |first: usize| [0, 1, 2].map(|c| standard_deviation(cov[(first + c, first + c)]));
    let ab = [x[DIRECTION], x[DIRECTION + 1]];
    let (direction, dh_a, dh_b) = a.frame.direction_and_derivatives(ab);
    let d_direction = DMatrix::from_fn(3, 2, |r, c| if c == 0 { dh_a[r] } else { dh_b[r] });
    let direction_indices = [DIRECTION, DIRECTION + 1];
    let frame = *a.frame;
    let magnet_euler =
        |p: &[f64]| euler_deg(&direction_rotation(&frame, &frame.direction([p[0], p[1]])));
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
            }
        })
        .collect();
    RigCalibration {
        schedule: a.schedule,
        gauge_applied: a.gauge.is_some(),
        translation_gauge: TRANSLATION_GAUGE.to_string(),
        scale_gauge: a.gauge.unwrap_or_default(),
        nominal_strength: a.nominal_strength,
        nominal_direction: arr(&frame.nominal),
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
    }
}
