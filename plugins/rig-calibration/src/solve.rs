//! The schedule (the seed study's stages, then everything jointly), run step by step: check the
//! input, solve, analyse the solution, assemble the result.

use crate::assemble::{assemble, Assembly};
use crate::checks::check_input;
use crate::error::RigCalibrationError;
use crate::gauge::{free_columns, to_gauge, Column, ScaleGauge};
use crate::identifiability::{
    analyse, full_covariance, poorly_determined, standard_deviation, Analysis,
};
use crate::noise::ReadingNoise;
use crate::options::{CalibrationOptions, Schedule, Thresholds};
use crate::params::{
    param_names, sensor_rotation, sensor_scale, vec3, ParamGroup, RigParams, STRENGTH,
};
use crate::problem::RigProblem;
use crate::report::{RigCalibration, StageCost};
use crate::PegMeasurement;
use magtrack_core::solver_kit::sum_of_squares;
use magtrack_core::{FieldModel, Geometry, Problem, SolveReport, Solver, SolverInstance};
use magtrack_lm::LevenbergMarquardt;
use nalgebra::{DMatrix, Rotation3, Vector3};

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
    let mut warnings = check_input(model, nominal, sensor_ids, noise, measurements, options)?;
    let gauge = options.apply_gauge.then_some(options.scale_gauge);
    let nominal_strength = nominal.moment.norm();
    let mut problem = RigProblem::with_noise(model, nominal, noise, measurements);
    problem.set_row_fields(options.groups.contains(&ParamGroup::RowField));
    let turning = crate::problem::turning(measurements);
    let mut solution = run_schedule(
        &mut problem,
        solver,
        options,
        gauge,
        nominal_strength,
        nominal.sensors.len(),
        turning,
    );
    let mut sweeps = Vec::new();
    let mut learned = None;
    if options.learn_noise {
        // Weigh the rows by the noise their residuals show, solve again from there, and repeat
        // until the learned noise settles (a few rounds: the weights move the solution little).
        for round in 0..MAX_NOISE_ROUNDS {
            // The sweeps' gradients follow each solve (the next one holds them).
            sweep_step(
                &mut problem,
                &solution.x,
                measurements,
                &options.sweeps,
                &mut sweeps,
            );
            // The sweeps' gradients are fitted parameters too.
            let parameters = solution.columns.len() + 5 * sweeps.len();
            let noise = crate::residual_noise::learn_with_leverage(
                &problem,
                &solution.x,
                parameters,
                Some(&problem.row_field_leverage()),
            );
            problem.set_row_weights(noise.row_weights(&problem.raw_residuals(&solution.x)));
            let settled = learned
                .as_ref()
                .is_some_and(|before: &crate::LearnedNoise| before.settled(&noise));
            learned = Some(noise);
            if settled {
                break;
            }
            solve_again(
                &mut problem,
                solver,
                &mut solution,
                &format!("joint (learned noise, round {})", round + 1),
            );
        }
    }
    // The gradients settle with the rest (the noise rounds moved both, or nothing fitted them).
    fit_sweeps(
        &mut problem,
        solver,
        &mut solution,
        measurements,
        &options.sweeps,
        &mut sweeps,
    );
    problem.to_row_gauge(&mut solution.x);
    let row_fields = problem.row_field_values(&solution.x);
    // What tracking will see: each row's pose fitted again, the calibration held.
    let pose_fitted = learned.as_ref().map(|_| {
        crate::pose_free::learn_pose_fitted(
            model,
            nominal,
            noise,
            &problem,
            measurements,
            &solution.x,
            solution.columns.len() + 5 * sweeps.len(),
        )
    });
    warnings.extend(sign_warnings(&solution.x, sensor_ids));
    let fit = analyse_fit(&mut problem, &solution, &options.thresholds);

    let names = param_names(sensor_ids);
    let column_names: Vec<String> = solution
        .columns
        .iter()
        .map(|c| names[c[0].0].clone())
        .collect();
    warnings.extend(identifiability_warnings(
        &solution.report,
        &fit,
        &column_names,
    ));
    warnings.extend(poorly_determined_warning(
        &solution.x,
        &names,
        &fit.covariance,
        &options.thresholds,
        nominal_strength,
    ));
    let parameters = fit.parameters + 5 * sweeps.len();
    let dof = fit.residuals.saturating_sub(parameters);
    warnings.extend(misfit_warning(fit.cost, dof));

    let sweeps = crate::sweeps::report(&problem, &solution.x, &options.sweeps, &sweeps);
    let frame = *problem.direction_frame();
    let mut calibration = assemble(Assembly {
        x: &solution.x,
        noise,
        covariance: &fit.covariance,
        frame: &frame,
        nominal_frame: problem.nominal_frame(),
        groups: &options.groups,
        turning,
        learned: learned.as_ref().zip(pose_fitted.as_ref()),
        sensor_ids,
        schedule: options.schedule,
        gauge,
        nominal_strength,
        cost: fit.cost,
        dof,
        residuals: fit.residuals,
        parameters,
        report: &solution.report,
        warnings,
        stages: solution.stages,
        row_fields: problem.row_fields().then_some(row_fields.as_slice()),
    });
    calibration.sweeps = sweeps;
    Ok(calibration)
}

/// Where the schedule ended.
struct Solution {
    /// The full parameter vector, in the gauge when one is imposed.
    x: Vec<f64>,
    /// The final joint solve's report.
    report: SolveReport,
    /// The columns of the joint solve (free parameters after the gauge).
    columns: Vec<Column>,
    /// Cost after each stage, from the initial one to the final joint solve.
    stages: Vec<StageCost>,
    /// The solver's covariance of the joint solve's variables, row-major, when it gives one.
    solver_covariance: Option<Vec<f64>>,
    /// Residuals of the problem.
    residuals: usize,
}

/// Rounds of learning the noise from the residuals and solving again.
const MAX_NOISE_ROUNDS: usize = 6;

/// Re-solves at most while the sweeps' gradients settle.
const MAX_SWEEP_ROUNDS: usize = 8;

/// The sweeps' gradients have settled when no coefficient moved by more than this many of its
/// sigmas.
const SWEEPS_SETTLED: f64 = 0.05;

/// With sweeps (`breaks`), each sweep's gradient fitted to what the residuals at `x` leave,
/// added to `sweeps` and held as known by the problem. Returns how far the gradients moved: the
/// largest step over its sigma (0 without sweeps).
fn sweep_step(
    problem: &mut RigProblem,
    x: &[f64],
    measurements: &[PegMeasurement],
    breaks: &[u64],
    sweeps: &mut Vec<crate::sweeps::Fitted>,
) -> f64 {
    if breaks.is_empty() {
        return 0.0;
    }
    let step = crate::sweeps::fit(problem, x, measurements, breaks);
    if sweeps.is_empty() {
        sweeps.clone_from(&step);
    } else {
        for (total, step) in sweeps.iter_mut().zip(&step) {
            for j in 0..5 {
                total.coefficients[j] += step.coefficients[j];
            }
            total.sigma = step.sigma;
        }
    }
    problem.set_ambient(crate::sweeps::ambient(
        problem,
        x,
        measurements,
        breaks,
        sweeps,
    ));
    step.iter()
        .flat_map(|s| s.coefficients.iter().zip(&s.sigma))
        .map(|(c, e)| (c / e).abs())
        .fold(0.0, f64::max)
}

/// With sweeps (`breaks`), alternates until their gradients settle: a [`sweep_step`], then the
/// rest solved again from `solution`.
fn fit_sweeps(
    problem: &mut RigProblem,
    solver: &dyn Solver,
    solution: &mut Solution,
    measurements: &[PegMeasurement],
    breaks: &[u64],
    sweeps: &mut Vec<crate::sweeps::Fitted>,
) {
    if breaks.is_empty() {
        return;
    }
    for round in 0..MAX_SWEEP_ROUNDS {
        let moved = sweep_step(problem, &solution.x, measurements, breaks, sweeps);
        if moved < SWEEPS_SETTLED {
            break;
        }
        solve_again(
            problem,
            solver,
            solution,
            &format!("joint (sweeps, round {})", round + 1),
        );
    }
}

/// The joint solve again from `solution`, recorded as stage `stage`.
fn solve_again(
    problem: &mut RigProblem,
    solver: &dyn Solver,
    solution: &mut Solution,
    stage: &str,
) {
    let mut instance = solver_instance(solver, solution);
    let report = solve_stage(
        problem,
        instance.as_mut(),
        &mut solution.x,
        solution.columns.clone(),
    );
    solution.solver_covariance = instance.covariance().map(<[f64]>::to_vec);
    solution.stages.push(stage_cost(stage, &report));
    solution.report = report;
}

/// A fresh instance of `solver` sized for the joint solve.
fn solver_instance(solver: &dyn Solver, solution: &Solution) -> Box<dyn SolverInstance> {
    let rows = solution.residuals;
    solver.instance(solution.columns.len(), rows)
}

/// Runs the schedule from the nominal rig: the chosen groups one at a time (if staged, in the
/// order of [`ParamGroup::ALL`]), then the joint solve in the gauge, then, if a half turn of a
/// sensor turns pairs of negative scales positive, the joint solve again from there.
fn run_schedule(
    problem: &mut RigProblem,
    solver: &dyn Solver,
    options: &CalibrationOptions,
    gauge: Option<ScaleGauge>,
    nominal_strength: f64,
    n: usize,
    turning: bool,
) -> Solution {
    let schedule = options.schedule;
    let groups = &options.groups;
    let mut x = RigParams::nominal(nominal_strength, n).to_vec();
    let columns = free_columns(n, groups, gauge, turning);
    // Sized for the joint solve, the largest of the schedule.
    let mut solver = solver.instance(columns.len(), problem.num_residuals());

    let mut stages = vec![StageCost {
        stage: "initial".into(),
        cost: cost_at(problem, &x),
        iterations: 0,
        termination: "-".into(),
    }];
    if schedule == Schedule::Staged {
        for group in ParamGroup::ALL
            .into_iter()
            .filter(|&g| groups.contains(&g) && g != ParamGroup::RowField)
        {
            let report = solve_stage(
                problem,
                solver.as_mut(),
                &mut x,
                free_columns(n, &[group], None, turning),
            );
            stages.push(stage_cost(group.name(), &report));
        }
    }
    if let Some(gauge) = gauge {
        to_gauge(&mut x, gauge, nominal_strength, turning);
    }
    let mut report = solve_stage(problem, solver.as_mut(), &mut x, columns.clone());
    stages.push(stage_cost("joint", &report));
    // R_i diag(s_i) is what the data determines: a half turn of a sensor about one axis is the
    // same as negating its other two scale factors. Prefer positive scales, then polish.
    if positive_scales(&mut x, n) {
        if let Some(gauge) = gauge {
            to_gauge(&mut x, gauge, nominal_strength, turning);
        }
        report = solve_stage(problem, solver.as_mut(), &mut x, columns.clone());
        stages.push(stage_cost("joint (positive scales)", &report));
    }
    let solver_covariance = solver.covariance().map(<[f64]>::to_vec);
    Solution {
        x,
        report,
        columns,
        stages,
        solver_covariance,
        residuals: problem.num_residuals(),
    }
}

/// Warnings about signs no rotation absorbs: a negative strength, a single negative scale.
fn sign_warnings(x: &[f64], sensor_ids: &[String]) -> Vec<String> {
    let mut warnings = Vec::new();
    if x[STRENGTH] < 0.0 {
        warnings.push(format!(
            "the magnet strength came out negative ({:.4} A m^2): the moment points against the \
             nominal direction; check which pole faces where on the mount",
            x[STRENGTH]
        ));
    }
    for (i, id) in sensor_ids.iter().enumerate() {
        let scale = vec3(x, sensor_scale(i));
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
    warnings
}

/// The fit at the solution.
struct Fit {
    residuals: usize,
    /// Parameters estimated in the joint solve.
    parameters: usize,
    /// Chi-square (the solver's final cost if the model is not finite at the solution).
    cost: f64,
    /// Whether the model was finite at the solution.
    evaluated: bool,
    analysis: Analysis,
    /// Covariance of the full parameter vector.
    covariance: DMatrix<f64>,
}

/// The Jacobian at the solution: rank, undetermined combinations, covariance.
fn analyse_fit(problem: &mut RigProblem, solution: &Solution, thresholds: &Thresholds) -> Fit {
    problem.set_base(&solution.x);
    problem.set_columns(solution.columns.clone());
    let (m, p) = (problem.num_residuals(), problem.num_params());
    let mut r = vec![0.0; m];
    let analysis = problem
        .evaluate(&vec![0.0; p], &mut r, None)
        .then(|| analyse(problem, thresholds))
        .flatten();
    let evaluated = analysis.is_some();
    let cost = if evaluated {
        sum_of_squares(&r)
    } else {
        solution.report.cost
    };
    let analysis = analysis.unwrap_or_else(|| Analysis::undetermined(p));
    let covariance_y = match &solution.solver_covariance {
        Some(c) if analysis.null.is_empty() && analysis.flat.is_empty() => {
            DMatrix::from_row_slice(p, p, c)
        }
        _ => analysis.covariance.clone(),
    };
    let covariance = full_covariance(
        &solution.columns,
        &covariance_y,
        &analysis.undetermined,
        solution.x.len(),
    );
    // Each row's fitted field took three degrees of freedom.
    let row_parameters = if problem.row_fields() {
        3 * problem.num_positions()
    } else {
        0
    };
    Fit {
        residuals: m,
        parameters: p + row_parameters,
        cost,
        evaluated,
        analysis,
        covariance,
    }
}

/// Warnings about the joint solve's end and what the data does not determine: columns without
/// effect, null directions of the Jacobian, flat directions of the cost.
fn identifiability_warnings(
    report: &SolveReport,
    fit: &Fit,
    column_names: &[String],
) -> Vec<String> {
    let analysis = &fit.analysis;
    let mut warnings = Vec::new();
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
    if !fit.evaluated {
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
    for (ratio, vector) in &analysis.null {
        warnings.push(format!(
            "not determined by the data (no residual changes along it; relative singular value \
             {ratio:.1e}): the combination {}",
            describe_combination(vector, column_names)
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
            describe_combination(vector, column_names)
        ));
    }
    warnings
}

/// A direction in the solver's variables by its largest terms (at most 12, each at least 0.1).
fn describe_combination(vector: &[f64], column_names: &[String]) -> String {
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
}

/// The warning naming the parameters whose 1-sigma is above the thresholds, if any.
fn poorly_determined_warning(
    x: &[f64],
    names: &[String],
    covariance: &DMatrix<f64>,
    thresholds: &Thresholds,
    nominal_strength: f64,
) -> Option<String> {
    let sigma_of = |i: usize| standard_deviation(covariance[(i, i)]);
    let poorly = poorly_determined(x, names, &sigma_of, thresholds, nominal_strength);
    (!poorly.is_empty()).then(|| {
        format!(
            "poorly determined (1-sigma above the thresholds): {}",
            poorly.join(", ")
        )
    })
}

/// The warning for a chi-square more than five standard deviations above its `dof`.
fn misfit_warning(cost: f64, dof: usize) -> Option<String> {
    (dof > 0 && cost > dof as f64 + 5.0 * (2.0 * dof as f64).sqrt()).then(|| {
        format!(
            "the fit is worse than the noise model: chi-square {cost:.1} for {dof} degrees of \
             freedom (reduced {:.2}); the field model or the stated sigma does not describe the \
             data, and the 1-sigma values (which assume they do) are optimistic",
            cost / dof as f64
        )
    })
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
    solver: &mut dyn SolverInstance,
    x: &mut Vec<f64>,
    columns: Vec<Column>,
) -> SolveReport {
    problem.set_base(x);
    problem.set_columns(columns);
    let mut y = vec![0.0; problem.num_params()];
    let report = solver.solve(problem, &mut y);
    *x = problem.full_params(&y);
    report
}
