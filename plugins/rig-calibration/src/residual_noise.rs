//! The noise a calibration's residuals show: what a real array's readings scatter by, rather than
//! its datasheet's figure.
//!
//! Model: the residual of sensor i, axis a, row k has variance
//!
//! ```text
//! v_ika = w_ia^2 + rho^2 |B_ik|^2,
//! ```
//!
//! w_ia the sensor's white noise per axis (with its quantisation and whatever else does not
//! depend on the magnet), rho a model error relative to the magnet's modelled field |B_ik| at the
//! sensor, one for the whole array (the field model's error near the magnet, small gain and
//! placement errors no parameter took up). The variances are linear in theta = (w_ia^2, rho^2), so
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

/// Scoring iterations; the estimate moves by less than 1e-6 of itself long before.
const ITERATIONS: usize = 50;

/// A learned noise is settled when no sigma moved by more than this fraction in a round.
const SETTLED: f64 = 0.02;

/// The noise the residuals show, per sensor (rig order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedNoise {
    /// Per sensor: 1-sigma white noise per axis (sensor frame), T.
    pub white: Vec<[f64; 3]>,
    /// The model error relative to the magnet's field, common to every sensor.
    pub relative: f64,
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
                let model = self.relative * field.norm();
                1.0 / (white * white + model * model).sqrt()
            })
            .collect()
    }

    /// Whether every sigma is within [`SETTLED`] of `other`'s.
    pub fn settled(&self, other: &LearnedNoise) -> bool {
        let close = |a: f64, b: f64| (a - b).abs() <= SETTLED * a.abs().max(b.abs());
        let relative =
            close(self.relative, other.relative) || self.relative.max(other.relative) < 1e-6;
        relative
            && self
                .white
                .iter()
                .zip(&other.white)
                .all(|(a, b)| (0..3).all(|c| close(a[c], b[c])))
    }
}

/// The noise of `problem`'s readings from its residuals at full parameters `x`, a fit of
/// `parameters` parameters spread evenly, and of further fits that took degrees of freedom
/// unevenly (a row's uniform field, its pose refitted): `leverage` per reading (rows outermost), the mean over its axes of the hat matrix's diagonal of those
/// fits (a reading the fit leans on keeps less of its error: E r^2 = (1 - h) sigma^2).
pub fn learn_with_leverage(
    problem: &RigProblem,
    x: &[f64],
    parameters: usize,
    leverage: Option<&[f64]>,
) -> LearnedNoise {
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
    // Per reading: the squared residual per sensor axis and the squared modelled field.
    let samples: Vec<([f64; 3], f64)> = residuals
        .iter()
        .enumerate()
        .map(|(j, (r, field))| {
            let r = problem.sensor_rotation(j % n_sensors).transpose() * r;
            (
                [0, 1, 2].map(|c| r[c] * r[c] * dof_factor(j)),
                field.norm_squared(),
            )
        })
        .collect();
    let groups = 3 * n_sensors;
    let mut white2 = vec![0.0; groups];
    for (j, (z, _)) in samples.iter().enumerate() {
        for c in 0..3 {
            white2[3 * (j % n_sensors) + c] += z[c];
        }
    }
    let rows = (samples.len() / n_sensors.max(1)).max(1) as f64;
    let floor2: Vec<f64> = (0..groups)
        .map(|g| problem.stated_sigma(g / 3).max(WHITE_FLOOR).powi(2))
        .collect();
    for (v, floor) in white2.iter_mut().zip(&floor2) {
        *v = (*v / rows).max(*floor);
    }
    let mut rho2 = 0.0;
    let (mut a_gg, mut a_gr, mut b_g) = (vec![0.0; groups], vec![0.0; groups], vec![0.0; groups]);
    for _ in 0..ITERATIONS {
        a_gg.fill(0.0);
        a_gr.fill(0.0);
        b_g.fill(0.0);
        let (mut a_rr, mut b_r) = (0.0, 0.0);
        for (j, (z, b2)) in samples.iter().enumerate() {
            for c in 0..3 {
                let g = 3 * (j % n_sensors) + c;
                let v = white2[g] + rho2 * b2;
                let w = 1.0 / (v * v);
                a_gg[g] += w;
                a_gr[g] += w * b2;
                b_g[g] += w * z[c];
                a_rr += w * b2 * b2;
                b_r += w * b2 * z[c];
            }
        }
        let mut schur = a_rr;
        let mut rhs = b_r;
        for g in 0..groups {
            schur -= a_gr[g] * a_gr[g] / a_gg[g];
            rhs -= a_gr[g] * b_g[g] / a_gg[g];
        }
        rho2 = if schur > 0.0 {
            (rhs / schur).max(0.0)
        } else {
            0.0
        };
        for g in 0..groups {
            white2[g] = ((b_g[g] - a_gr[g] * rho2) / a_gg[g]).max(floor2[g]);
        }
    }
    LearnedNoise {
        white: (0..n_sensors)
            .map(|i| [0, 1, 2].map(|c| white2[3 * i + c].sqrt()))
            .collect(),
        relative: rho2.sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PegMeasurement;
    use magtrack_core::{FieldModel, Geometry, SensorPose};
    use magtrack_dipole::Dipole;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    #[test]
    fn the_white_and_relative_noise_are_recovered_from_residuals_of_known_variance() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let sensors: Vec<SensorPose> = (0..4)
            .map(|i| SensorPose::at(Vector3::new(0.03 * i as f64, 0.0, 0.0)))
            .collect();
        let white = [0.2e-6, 0.4e-6, 0.2e-6, 0.8e-6];
        let relative = 0.02;
        let model = Dipole::with_moment(0.3);
        let moment = Vector3::new(0.0, 0.0, 0.3);
        let positions: Vec<Vector3<f64>> = (0..2000)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-0.05..0.15),
                    rng.random_range(-0.1..0.1),
                    rng.random_range(0.04..0.2),
                )
            })
            .collect();
        let rows: Vec<PegMeasurement> = positions
            .iter()
            .map(|p| PegMeasurement {
                magnet_position: *p,
                axis: None,
                readings: sensors
                    .iter()
                    .zip(white)
                    .map(|(s, w)| {
                        let field = model.field(
                            &magtrack_core::MagnetState {
                                position: *p,
                                moment,
                            },
                            &s.position,
                        );
                        let sigma = (w * w + (relative * field.norm()).powi(2)).sqrt();
                        field
                            + Vector3::from_fn(|_, _| sigma * rng.sample::<f64, _>(StandardNormal))
                    })
                    .collect(),
            })
            .collect();
        let nominal = Geometry {
            sensors: sensors.clone(),
            moment,
            magnet_offset: Vector3::zeros(),
            noise: vec![magtrack_core::NoiseModel::white(1e-7, 0.0); 4],
        };
        let problem = RigProblem::new(&model, &nominal, &[1e-7; 4], &rows);
        let x = crate::RigParams::nominal(0.3, 4).to_vec();
        let learned = learn_with_leverage(&problem, &x, 0, None);
        // 2000 rows: each sigma is known to about 1 / sqrt(2 * 2000) = 1.6 %; 5 % is 3 of those.
        for (i, w) in white.iter().enumerate() {
            for c in 0..3 {
                let ratio = learned.white[i][c] / w;
                assert!((ratio - 1.0).abs() < 0.08, "sensor {i} axis {c}: {ratio}");
            }
        }
        assert!(
            (learned.relative / relative - 1.0).abs() < 0.08,
            "{}",
            learned.relative
        );
    }
}
