//! The noise a calibration's residuals show: what a real array's readings scatter by, rather than
//! its datasheet's figure.
//!
//! Model: the residual of sensor i, axis a, row k has variance
//!
//! ```text
//! v_ika = w_ia^2 + rho^2 |B_ik|^2 (|B_ik| / B_0)^(2 (p - 1)),
//! ```
//!
//! w_ia the sensor's white noise per axis (with its quantisation and whatever else does not
//! depend on the magnet), rho a model error relative to the magnet's modelled field |B_ik| at the
//! sensor at the field B_0 (the readings' median), one for the whole array (the field model's
//! error near the magnet, small gain and placement errors no parameter took up), growing as the
//! field's power p: 1 for a gain error, 4/3 for a misplaced sensor (the field's gradient times
//! the offset, for a field falling as r^-3), 5/3 for a dipole standing in for a finite magnet.
//! p is chosen from a grid over 1-2.5 by the likelihood. For each p the variances are linear in
//! theta = (w_ia^2, rho^2), so
//! the maximum-likelihood estimate from the squared residuals z_ika (E z = v, Var z = 2 v^2 for
//! Gaussian residuals) is found by Fisher scoring: weighted least squares of z on the design with
//! weights 1 / v^2, repeated at the new v. The design has one column per (sensor, axis) and one
//! shared column, so the normal equations are an arrow and the shared coefficient is solved by
//! its Schur complement.
//!
//! The residuals of a least-squares fit are smaller than the errors by the parameters it fitted:
//! the squared residuals are scaled by n / (n - p) before the fit (n residuals, p parameters).
//! No white noise is learned below the sensor's stated one (its datasheet's): a datasheet is
//! optimistic, never pessimistic, and where the relative term explains a sensor's residuals the
//! likelihood would otherwise drive its white noise to zero and its far readings' weight to
//! infinity.

use crate::problem::RigProblem;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Below this a learned white noise is taken to be this (T), whatever the stated noise.
const WHITE_FLOOR: f64 = 1e-10;

/// Scoring iterations at most; the estimate moves by less than [`CONVERGED`] of itself long
/// before.
const ITERATIONS: usize = 50;

/// Scoring stops when no variance moved by more than this fraction of itself.
const CONVERGED: f64 = 1e-9;

/// A learned noise is settled when no sigma moved by more than this fraction in a round.
const SETTLED: f64 = 0.02;

/// The noise the residuals show, per sensor (rig order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedNoise {
    /// Per sensor: 1-sigma white noise per axis (sensor frame), T.
    pub white: Vec<[f64; 3]>,
    /// The model error relative to the magnet's field at the field `relative_at`, common to
    /// every sensor.
    pub relative: f64,
    /// The field at which `relative` holds, T: the median of the readings' modelled fields.
    pub relative_at: f64,
    /// How the model error grows with the field (see the module's note).
    pub relative_power: f64,
}

impl LearnedNoise {
    /// Per sensor, the one white sigma the tracker weighs a reading by: the RMS over its axes.
    pub fn sensor_sigma(&self, sensor: usize) -> f64 {
        let w = &self.white[sensor];
        ((w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) / 3.0).sqrt()
    }

    /// 1 / sigma_ik of every (row, sensor) reading, rows outermost, from the modelled fields of
    /// `residuals` ([`RigProblem::raw_residuals`]).
    pub fn row_weights(&self, residuals: &[(Vector3<f64>, Vector3<f64>)]) -> Vec<f64> {
        let n = self.white.len();
        residuals
            .iter()
            .enumerate()
            .map(|(j, (_, field))| {
                let white = self.sensor_sigma(j % n);
                let model = self.model_error(field.norm());
                1.0 / (white * white + model * model).sqrt()
            })
            .collect()
    }

    /// The model error's 1 sigma per axis at a modelled field of magnitude `field`, T.
    pub fn model_error(&self, field: f64) -> f64 {
        magtrack_core::sensor::model_error(
            self.relative,
            self.relative_at,
            self.relative_power,
            field,
        )
    }

    /// Whether every sigma is within `SETTLED` of `other`'s.
    pub fn settled(&self, other: &LearnedNoise) -> bool {
        let close = |a: f64, b: f64| (a - b).abs() <= SETTLED * a.abs().max(b.abs());
        let relative =
            close(self.relative, other.relative) || self.relative.max(other.relative) < 1e-6;
        relative
            && self.relative_power == other.relative_power
            && self
                .white
                .iter()
                .zip(&other.white)
                .all(|(a, b)| (0..3).all(|c| close(a[c], b[c])))
    }
}

/// The noise of `problem`'s readings from its residuals at full parameters `x`, a fit of
/// `parameters` parameters spread evenly, and of further fits that took degrees of freedom
/// unevenly (a row's uniform field, its pose refitted): `leverage` per reading (rows
/// outermost), the mean over its axes of the hat matrix's diagonal of those fits (a reading the
/// fit leans on keeps less of its error: E r^2 = (1 - h) sigma^2).
pub fn learn_with_leverage(
    problem: &RigProblem,
    x: &[f64],
    parameters: usize,
    leverage: Option<&[f64]>,
) -> LearnedNoise {
    learn_from(
        &samples(problem, x, parameters, leverage),
        &stated(problem),
        problem.num_sensors(),
    )
}

/// Per reading (rows outermost, every row whole): its squared residual per sensor axis, scaled
/// for the degrees of freedom the fits took from it, and its squared modelled field.
type Samples = Vec<([f64; 3], f64)>;

/// The [`Samples`] of `problem`'s readings at full parameters `x` (see [`learn_with_leverage`]).
fn samples(
    problem: &RigProblem,
    x: &[f64],
    parameters: usize,
    leverage: Option<&[f64]>,
) -> Samples {
    let n_sensors = problem.num_sensors();
    let residuals = problem.raw_residuals(x);
    let n = 3 * residuals.len();
    let spread = parameters as f64 / n.max(1) as f64;
    // The fit's degrees of freedom, spread evenly, and the further fits' where they fell; a
    // reading kept below a tenth of its error tells nothing and weighs as if it kept that tenth.
    let dof_factor = |j: usize| {
        let h = leverage.map_or(0.0, |l| l[j]);
        1.0 / (1.0 - spread - h).max(0.1)
    };
    residuals
        .iter()
        .enumerate()
        .map(|(j, (r, field))| {
            let r = problem.sensor_rotation(j % n_sensors).transpose() * r;
            (
                [0, 1, 2].map(|c| r[c] * r[c] * dof_factor(j)),
                field.norm_squared(),
            )
        })
        .collect()
}

/// Per sensor, its stated sigma (the floor of its learned white noise), T.
fn stated(problem: &RigProblem) -> Vec<f64> {
    (0..problem.num_sensors())
        .map(|i| problem.stated_sigma(i))
        .collect()
}

/// The noise that `samples` of `n_sensors` sensors show, each sensor's white noise no lower than
/// its `stated` sigma.
fn learn_from(samples: &[([f64; 3], f64)], stated: &[f64], n_sensors: usize) -> LearnedNoise {
    let mut fields: Vec<f64> = samples.iter().map(|(_, b2)| b2.sqrt()).collect();
    fields.sort_by(f64::total_cmp);
    let reference = fields
        .get(fields.len() / 2)
        .copied()
        .unwrap_or(0.0)
        .max(WHITE_FLOOR);
    let floor2: Vec<f64> = (0..3 * n_sensors)
        .map(|g| stated[g / 3].max(WHITE_FLOOR).powi(2))
        .collect();
    // The power by the likelihood, over a grid (the fit for each is a few milliseconds).
    (0..=POWERS)
        .map(|k| 1.0 + 1.5 * k as f64 / POWERS as f64)
        .map(|power| {
            // Per reading, (|B| / B_0)^(2 (p - 1)) |B|^2 / B_0^2, so that rho is relative at B_0.
            let design: Vec<f64> = samples
                .iter()
                .map(|(_, b2)| (b2.sqrt() / reference).powf(2.0 * power))
                .collect();
            let (white2, rho2, log_likelihood) = scoring(samples, &design, &floor2, n_sensors);
            let noise = LearnedNoise {
                white: (0..n_sensors)
                    .map(|i| [0, 1, 2].map(|c| white2[3 * i + c].sqrt()))
                    .collect(),
                relative: rho2.sqrt() / reference,
                relative_at: reference,
                relative_power: power,
            };
            (noise, log_likelihood)
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(noise, _)| noise)
        .expect("a grid of powers")
}

/// Steps of the power's grid over 1-2.5.
const POWERS: usize = 30;

/// Fisher scoring of the variances w_g^2 + rho^2 d_j (g the reading's sensor axis, d_j its
/// `design` value, rho^2 in units of B_0^2) from the squared residuals z: (w^2 per sensor axis,
/// rho^2, the Gaussian log-likelihood up to a constant).
fn scoring(
    samples: &[([f64; 3], f64)],
    design: &[f64],
    floor2: &[f64],
    n_sensors: usize,
) -> (Vec<f64>, f64, f64) {
    let groups = 3 * n_sensors;
    let mut white2 = vec![0.0; groups];
    for (j, (z, _)) in samples.iter().enumerate() {
        for c in 0..3 {
            white2[3 * (j % n_sensors) + c] += z[c];
        }
    }
    let rows = (samples.len() / n_sensors.max(1)).max(1) as f64;
    for (v, floor) in white2.iter_mut().zip(floor2) {
        *v = (*v / rows).max(*floor);
    }
    let mut rho2 = 0.0;
    let (mut a_gg, mut a_gr, mut b_g) = (vec![0.0; groups], vec![0.0; groups], vec![0.0; groups]);
    for _ in 0..ITERATIONS {
        a_gg.fill(0.0);
        a_gr.fill(0.0);
        b_g.fill(0.0);
        let (mut a_rr, mut b_r) = (0.0, 0.0);
        for (j, ((z, _), d)) in samples.iter().zip(design).enumerate() {
            for c in 0..3 {
                let g = 3 * (j % n_sensors) + c;
                let v = white2[g] + rho2 * d;
                let w = 1.0 / (v * v);
                a_gg[g] += w;
                a_gr[g] += w * d;
                b_g[g] += w * z[c];
                a_rr += w * d * d;
                b_r += w * d * z[c];
            }
        }
        let mut schur = a_rr;
        let mut rhs = b_r;
        for g in 0..groups {
            schur -= a_gr[g] * a_gr[g] / a_gg[g];
            rhs -= a_gr[g] * b_g[g] / a_gg[g];
        }
        let rho2_now = if schur > 0.0 {
            (rhs / schur).max(0.0)
        } else {
            0.0
        };
        let mut moved = (rho2_now - rho2).abs() / rho2_now.max(f64::MIN_POSITIVE);
        rho2 = rho2_now;
        for g in 0..groups {
            let now = ((b_g[g] - a_gr[g] * rho2) / a_gg[g]).max(floor2[g]);
            moved = moved.max((now - white2[g]).abs() / now);
            white2[g] = now;
        }
        if moved < CONVERGED {
            break;
        }
    }
    let mut log_likelihood = 0.0;
    for (j, ((z, _), d)) in samples.iter().zip(design).enumerate() {
        for c in 0..3 {
            let v = white2[3 * (j % n_sensors) + c] + rho2 * d;
            log_likelihood -= 0.5 * (v.ln() + z[c] / v);
        }
    }
    (white2, rho2, log_likelihood)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PegMeasurement;
    use magtrack_core::{FieldModel, Geometry, SensorPose};
    use magtrack_dipole::Dipole;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    /// Readings from four sensors at 2000 random points, each with white noise and a model
    /// error of `relative` at `at` growing as the field's power `power`.
    fn case(power: f64, relative: f64, at: f64) -> (Vec<PegMeasurement>, Geometry, [f64; 4]) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let sensors: Vec<SensorPose> = (0..4)
            .map(|i| SensorPose::at(Vector3::new(0.03 * i as f64, 0.0, 0.0)))
            .collect();
        let white = [0.2e-6, 0.4e-6, 0.2e-6, 0.8e-6];
        let model = Dipole::with_moment(0.3);
        let moment = Vector3::new(0.0, 0.0, 0.3);
        let rows = (0..2000)
            .map(|_| {
                let p = Vector3::new(
                    rng.random_range(-0.05..0.15),
                    rng.random_range(-0.1..0.1),
                    rng.random_range(0.04..0.2),
                );
                let state = magtrack_core::MagnetState {
                    position: p,
                    moment,
                };
                PegMeasurement {
                    t_ns: None,
                    magnet_position: p,
                    axis: None,
                    readings: sensors
                        .iter()
                        .zip(white)
                        .map(|(s, w)| {
                            let field = model.field(&state, &s.position);
                            let error = magtrack_core::sensor::model_error(
                                relative,
                                at,
                                power,
                                field.norm(),
                            );
                            let sigma = (w * w + error * error).sqrt();
                            field
                                + Vector3::from_fn(|_, _| {
                                    sigma * rng.sample::<f64, _>(StandardNormal)
                                })
                        })
                        .collect(),
                }
            })
            .collect();
        let nominal = Geometry {
            sensors,
            moment,
            magnet_offset: Vector3::zeros(),
            noise: vec![magtrack_core::NoiseModel::white(1e-7, 0.0); 4],
        };
        (rows, nominal, white)
    }

    /// The white noise, the model error at the median field and its power, from residuals of
    /// known variance: 2000 rows know each sigma to 1 / sqrt(2 * 2000) = 1.6 %; 8 % is 5 of
    /// those. The power's grid steps by 0.05.
    fn recovers(power: f64) {
        // 2 % of the field at 100 uT, more nearer (the nearest points see about 1 mT), far below
        // the white noise at the farthest (a few uT).
        let at = 100e-6;
        let (rows, nominal, white) = case(power, 0.02, at);
        let model = Dipole::with_moment(0.3);
        let problem = RigProblem::new(&model, &nominal, &[1e-7; 4], &rows);
        let x = crate::RigParams::nominal(0.3, 4).to_vec();
        let learned = learn_with_leverage(&problem, &x, 0, None);
        for (i, w) in white.iter().enumerate() {
            for c in 0..3 {
                let ratio = learned.white[i][c] / w;
                assert!((ratio - 1.0).abs() < 0.08, "sensor {i} axis {c}: {ratio}");
            }
        }
        assert!(
            (learned.relative_power - power).abs() <= 0.1,
            "power {} for {power}",
            learned.relative_power
        );
        let b0 = learned.relative_at;
        let truth = magtrack_core::sensor::model_error(0.02, at, power, b0);
        assert!(
            (learned.model_error(b0) / truth - 1.0).abs() < 0.08,
            "model error at {b0:e} T: {:e} against {truth:e}",
            learned.model_error(b0)
        );
    }

    #[test]
    fn a_model_error_in_proportion_to_the_field_is_recovered() {
        recovers(1.0);
    }

    #[test]
    fn a_model_error_growing_faster_than_the_field_is_recovered_with_its_power() {
        recovers(5.0 / 3.0);
    }
}
