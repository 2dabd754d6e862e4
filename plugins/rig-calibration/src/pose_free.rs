//! The noise a tracker sees: the calibration rows' residuals with each row's pose fitted again.
//!
//! A row's recorded pose has an error of its own (an optical tracker's, a tool calibration's, a
//! peg's play). Held at the recorded pose, the calibration's residuals show that error as noise,
//! growing with the field's gradient; a tracker fits the pose and never sees it. So the noise a
//! rig tracks with is learned from the rows re-fitted one by one, the calibration held: the
//! magnet's point, and its axis when the rows record one (five parameters a row, or three), the
//! squared residuals scaled for them as for the calibration's own (see [`crate::residual_noise`]).
//! How far the fitted poses moved from the recorded ones, beyond what their own sigmas allow, is
//! what the recorded poses are worth: per axis, the moved^2 of row k has mean t + s_k (t the
//! recorded error's variance, s_k the fit's) and variance 2 (t + s_k)^2, so t is estimated by
//! least squares weighted by 1 / (t + s_k)^2, iterated: the rows the data pin best count most.
//! When the calibration fitted a uniform field per row, each row's fit frees it too, as a
//! tracker estimating its background does.

use crate::noise::ReadingNoise;
use crate::params::RigParams;
use crate::problem::exp_rotation;
use crate::problem::RigProblem;
use crate::residual_noise::{learn_with_leverage, LearnedNoise};
use crate::PegMeasurement;
use magtrack_core::{FieldModel, Geometry, MagnetState, Problem, Solver};
use magtrack_lm::LevenbergMarquardt;
use magtrack_tracker::state::{axis_rotation, DirectionChart};
use nalgebra::{Matrix3, Vector3};

/// Central-difference steps: m for the point, rad for the axis (the model's error in the
/// derivative is then ~1e-12 of it, far below the readings' noise).
const POINT_STEP: f64 = 1e-7;
const AXIS_STEP: f64 = 1e-6;

/// The unit of a row's uniform field in the fit's variables, T (so that its steps and the
/// point's are of a size).
const FIELD_UNIT: f64 = 1e-6;

/// The noise learned with every row's pose fitted, and how far the fits moved the poses.
#[derive(Debug, Clone)]
pub struct PoseFittedNoise {
    /// The noise of the residuals at the fitted poses.
    pub noise: LearnedNoise,
    /// RMS over the rows of (fitted - recorded) point per rig axis, m.
    pub point_moved: [f64; 3],
    /// RMS over the rows of the fitted point's own 1-sigma per rig axis (what the row's noise
    /// alone would move it by), m.
    pub point_sigma: [f64; 3],
    /// RMS over the rows of the angle between the fitted and recorded axis, rad (0 for rows
    /// without an axis: theirs is not fitted).
    pub axis_turned: f64,
    /// RMS over the rows of the fitted axis's own 1-sigma angle, rad.
    pub axis_sigma: f64,
    /// The recorded points' error, 1-sigma per rig axis, m, and the axes' (the angle's RMS,
    /// both tangent directions), rad: see the module's note.
    pub recorded_point_error: [f64; 3],
    /// The recorded axes' error: the angle's RMS over both tangent directions, rad.
    pub recorded_axis_error: f64,
    /// Rows whose fit did not converge (left at the recorded pose).
    pub failed: usize,
}

/// Rounds of fitting the rows and learning their noise: the fits are weighed by the noise the
/// last round learned (the first by the calibration's), so that the fits' own sigmas, which the
/// recorded error is told from, are those of the noise they show.
const ROUNDS: usize = 4;

/// Re-fits each row of `measurements` at full calibration parameters `x` (first weighed as
/// `problem`, the calibration's, weighs them), and learns the noise of the residuals there;
/// `parameters` is the number the calibration fitted.
pub fn learn_pose_fitted(
    model: &dyn FieldModel,
    nominal: &Geometry,
    noise: &[ReadingNoise],
    problem: &RigProblem,
    measurements: &[PegMeasurement],
    x: &[f64],
    parameters: usize,
) -> PoseFittedNoise {
    let n_sensors = nominal.sensors.len();
    let mut weights: Vec<f64> = (0..measurements.len())
        .flat_map(|k| (0..n_sensors).map(move |i| (k, i)))
        .map(|(k, i)| problem.weight(k, i))
        .collect();
    let held = Held::new(model, nominal, problem, x);
    let mut last: Option<PoseFittedNoise> = None;
    for _ in 0..ROUNDS {
        let (rows, fitted) = fit_rows(
            &held,
            model,
            nominal,
            noise,
            measurements,
            problem.ambient(),
            x,
            &weights,
            parameters,
        );
        let settled = last
            .as_ref()
            .is_some_and(|l| l.noise.settled(&fitted.noise));
        let mut refitted = RigProblem::with_noise(model, nominal, noise, &rows);
        refitted.set_ambient(problem.ambient().to_vec());
        weights = fitted.noise.row_weights(&refitted.raw_residuals(x));
        last = Some(fitted);
        if settled {
            break;
        }
    }
    last.expect("at least one round")
}

/// One round: every row fitted with `weights` (1 / sigma per row and sensor, rows outermost),
/// the `ambient` the calibration holds as known (per row and sensor, rig frame; empty: none)
/// taken out, the fitted rows and what they show.
#[allow(clippy::too_many_arguments)]
fn fit_rows(
    held: &Held,
    model: &dyn FieldModel,
    nominal: &Geometry,
    noise: &[ReadingNoise],
    measurements: &[PegMeasurement],
    ambient: &[Vector3<f64>],
    x: &[f64],
    weights: &[f64],
    parameters: usize,
) -> (Vec<PegMeasurement>, PoseFittedNoise) {
    let solver = LevenbergMarquardt::default();
    let n_sensors = nominal.sensors.len();
    let mut rows = Vec::with_capacity(measurements.len());
    // Per row: (moved^2, the fit's variance) per rig axis, then the axis angle's.
    let mut spread: Vec<[(f64, f64); 4]> = Vec::with_capacity(measurements.len());
    let mut failed = 0;
    // Per row and sensor: the mean over its axes of the row fit's hat matrix diagonal.
    let mut leverage = Vec::with_capacity(weights.len());
    for (k, row) in measurements.iter().enumerate() {
        let mut fit = RowPose {
            held,
            row,
            // Less the ambient the calibration holds as known (each sweep's gradient).
            corrected: held
                .corrected(&row.readings)
                .iter()
                .enumerate()
                .map(|(i, b)| match ambient.is_empty() {
                    true => *b,
                    false => b - ambient[k * n_sensors + i],
                })
                .collect(),
            chart: row.axis.map(|a| DirectionChart::at(&a)),
            weights: weights[k * n_sensors..(k + 1) * n_sensors].to_vec(),
        };
        let per_row = fit.num_params();
        let mut y = vec![0.0; per_row];
        let mut instance = solver.instance(per_row, fit.num_residuals());
        let report = instance.solve(&mut fit, &mut y);
        let covariance = instance.covariance().map(<[f64]>::to_vec);
        let fitted = match covariance {
            Some(c) if report.termination.is_success() => {
                let fitted = fit.at(&y);
                let moved = fitted.magnet_position - row.magnet_position;
                let mut row_spread = [(0.0, 0.0); 4];
                for a in 0..3 {
                    row_spread[a] = (moved[a] * moved[a], c[a * per_row + a]);
                }
                if let (Some(a), Some(b)) = (row.axis, fitted.axis) {
                    // The chart's (a, b) are angles to first order at its centre.
                    row_spread[3] = (a.angle(&b).powi(2), c[3 * per_row + 3] + c[4 * per_row + 4]);
                }
                spread.push(row_spread);
                leverage.extend(fit.leverage(&y, &c));
                fitted
            }
            _ => {
                failed += 1;
                leverage.extend(std::iter::repeat_n(0.0, n_sensors));
                row.clone()
            }
        };
        rows.push(fitted);
    }
    let count = spread.len().max(1) as f64;
    let rms = |c: usize, second: bool| {
        (spread
            .iter()
            .map(|s| if second { s[c].1 } else { s[c].0 })
            .sum::<f64>()
            / count)
            .sqrt()
    };
    let excess = |c: usize, components: f64| {
        let rows: Vec<(f64, f64)> = spread.iter().map(|s| s[c]).collect();
        (excess_variance(&rows) / components).sqrt()
    };
    let refitted = RigProblem::with_noise(model, nominal, noise, &rows);
    let fitted = PoseFittedNoise {
        noise: learn_with_leverage(&refitted, x, parameters, Some(&leverage)),
        point_moved: [0, 1, 2].map(|c| rms(c, false)),
        point_sigma: [0, 1, 2].map(|c| rms(c, true)),
        recorded_point_error: [0, 1, 2].map(|c| excess(c, 1.0)),
        axis_turned: rms(3, false),
        axis_sigma: rms(3, true),
        recorded_axis_error: excess(3, 2.0) * 2f64.sqrt(),
        failed,
    };
    (rows, fitted)
}

/// The variance T that rows' squared moves d_k carry beyond their fits' own s_k (d_k has mean
/// T + s_k and a variance proportional to (T + s_k)^2): weighted least squares, iterated; 0 when
/// the rows moved no more than their sigmas.
fn excess_variance(rows: &[(f64, f64)]) -> f64 {
    let mean = |w: &dyn Fn(f64) -> f64| {
        let (num, den) = rows.iter().fold((0.0, 0.0), |(n, d), &(moved, own)| {
            let w = w(own);
            (n + w * (moved - own), d + w)
        });
        if den > 0.0 {
            (num / den).max(0.0)
        } else {
            0.0
        }
    };
    let mut t = mean(&|_| 1.0);
    for _ in 0..20 {
        let t_now = t;
        t = mean(&|own| 1.0 / (t_now + own).powi(2).max(f64::MIN_POSITIVE));
    }
    t
}

/// The calibration held while a row's pose is fitted: what each sensor's corrected reading and
/// modelled field depend on, taken from the parameters once.
struct Held<'a> {
    model: &'a dyn FieldModel,
    /// Per sensor: its calibrated position, m, rig frame.
    positions: Vec<Vector3<f64>>,
    /// Per sensor: R_i diag(s_i) and f_i, a reading b corrected to R_i diag(s_i) (b - f_i).
    corrections: Vec<(Matrix3<f64>, Vector3<f64>)>,
    /// Whether each row's uniform field is fitted with its pose.
    row_fields: bool,
    /// The moment m H and the magnet's offset e_mag, both in the magnet's frame.
    moment: Vector3<f64>,
    offset: Vector3<f64>,
    /// The magnet's frame of rows that record no axis.
    nominal_frame: Matrix3<f64>,
}

impl<'a> Held<'a> {
    fn new(
        model: &'a dyn FieldModel,
        nominal: &Geometry,
        problem: &RigProblem,
        x: &[f64],
    ) -> Held<'a> {
        let p = RigParams::from_slice(x);
        let h = problem
            .direction_frame()
            .direction(p.direction[0], p.direction[1]);
        Held {
            model,
            positions: nominal
                .sensors
                .iter()
                .zip(&p.sensors)
                .map(|(s, sp)| s.position + sp.offset)
                .collect(),
            corrections: nominal
                .sensors
                .iter()
                .zip(&p.sensors)
                .map(|(s, sp)| {
                    let rotation = s.rotation * exp_rotation(&sp.rotation);
                    (rotation * Matrix3::from_diagonal(&sp.scale), sp.field)
                })
                .collect(),
            moment: h * p.strength,
            offset: p.magnet_offset,
            nominal_frame: problem.nominal_frame(),
            row_fields: problem.row_fields(),
        }
    }

    /// A row's readings corrected, rig frame.
    fn corrected(&self, readings: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        readings
            .iter()
            .zip(&self.corrections)
            .map(|(b, (m, f))| m * (b - f))
            .collect()
    }
}

/// One row's pose as the unknown, the calibration held: y = (point shift, m; axis tangent
/// coordinates at the recorded axis, when there is one).
struct RowPose<'a> {
    held: &'a Held<'a>,
    row: &'a PegMeasurement,
    /// The row's readings corrected by the held calibration, rig frame.
    corrected: Vec<Vector3<f64>>,
    chart: Option<DirectionChart>,
    /// Per sensor: 1 / sigma of this row's reading.
    weights: Vec<f64>,
}

impl RowPose<'_> {
    /// The row at pose y, its fitted uniform field (if any) taken out of its readings.
    fn at(&self, y: &[f64]) -> PegMeasurement {
        let field = self.field(y);
        PegMeasurement {
            t_ns: self.row.t_ns,
            magnet_position: self.row.magnet_position + Vector3::new(y[0], y[1], y[2]),
            axis: self.chart.map(|c| c.direction(y[3], y[4])),
            readings: self
                .row
                .readings
                .iter()
                .zip(&self.held.corrections)
                .map(|(b, (m, _))| match m.try_inverse() {
                    Some(inverse) => b - inverse * field,
                    None => *b,
                })
                .collect(),
        }
    }

    /// The row's uniform field at y, T, rig frame (zero when it is not fitted).
    fn field(&self, y: &[f64]) -> Vector3<f64> {
        match self.held.row_fields {
            true => {
                let first = if self.chart.is_some() { 5 } else { 3 };
                Vector3::new(y[first], y[first + 1], y[first + 2]) * FIELD_UNIT
            }
            false => Vector3::zeros(),
        }
    }

    /// The weighed residuals of the row at pose y (as [`RigProblem::raw_residuals`] has them).
    fn residuals(&self, y: &[f64], r: &mut [f64]) {
        let held = self.held;
        let frame = match &self.chart {
            Some(c) => axis_rotation(&c.direction(y[3], y[4]))
                .to_rotation_matrix()
                .into_inner(),
            None => held.nominal_frame,
        };
        let state = MagnetState {
            position: self.row.magnet_position
                + Vector3::new(y[0], y[1], y[2])
                + frame * held.offset,
            moment: frame * held.moment,
        };
        let uniform = self.field(y);
        for (i, (position, corrected)) in held.positions.iter().zip(&self.corrected).enumerate() {
            let modelled = held.model.field(&state, position) + uniform;
            let residual = (corrected - modelled) * self.weights[i];
            r[3 * i..3 * i + 3].copy_from_slice(residual.as_slice());
        }
    }
}

impl RowPose<'_> {
    /// Per sensor, the mean over its three residuals of the hat matrix's diagonal
    /// J (J^T J)^-1 J^T at pose y, `covariance` = (J^T J)^-1 (n x n, row-major).
    fn leverage(&mut self, y: &[f64], covariance: &[f64]) -> Vec<f64> {
        let (n, m) = (self.num_params(), self.num_residuals());
        let (mut r, mut jac) = (vec![0.0; m], vec![0.0; m * n]);
        self.evaluate(y, &mut r, Some(&mut jac));
        (0..m / 3)
            .map(|i| {
                (3 * i..3 * i + 3)
                    .map(|row| {
                        let j = &jac[row * n..(row + 1) * n];
                        (0..n)
                            .map(|a| {
                                (0..n)
                                    .map(|b| j[a] * covariance[a * n + b] * j[b])
                                    .sum::<f64>()
                            })
                            .sum::<f64>()
                    })
                    .sum::<f64>()
                    / 3.0
            })
            .collect()
    }
}

impl Problem for RowPose<'_> {
    fn num_params(&self) -> usize {
        let pose = if self.chart.is_some() { 5 } else { 3 };
        pose + if self.held.row_fields { 3 } else { 0 }
    }

    fn num_residuals(&self) -> usize {
        3 * self.corrected.len()
    }

    fn evaluate(&mut self, y: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) -> bool {
        self.residuals(y, r);
        if let Some(jac) = jac {
            let (n, m) = (self.num_params(), self.num_residuals());
            let (mut plus, mut minus) = (vec![0.0; m], vec![0.0; m]);
            let mut step = y.to_vec();
            for j in 0..n {
                // The field's columns are linear: any step is exact; the axis step serves.
                let h = if j < 3 { POINT_STEP } else { AXIS_STEP };
                step[j] = y[j] + h;
                self.residuals(&step, &mut plus);
                step[j] = y[j] - h;
                self.residuals(&step, &mut minus);
                step[j] = y[j];
                for i in 0..m {
                    jac[i * n + j] = (plus[i] - minus[i]) / (2.0 * h);
                }
            }
        }
        r.iter().all(|v| v.is_finite())
    }
}
