//! The block-arrow structure of the calibration's Jacobian, for the analysis at the solution.
//!
//! Every row (one sensor's reading at one pose) depends on the globals (m, H, e_mag) and on that
//! sensor's own 12 parameters only. So the Jacobian by the full parameters, rows grouped by
//! sensor, is J = blockdiag(Q_i) S with one thin QR per sensor, M_i = Q_i R_i (3K x 18), and S the
//! R_i stacked (18 rows each, placed at the globals' and the sensor's columns). In the solver's
//! coordinates (x = base + A y) J A = blockdiag(Q_i) (S A): S A has the singular values, right
//! singular vectors and column norms of J A, with 18 N rows instead of 3 K N.
//!
//! The Hessian is block-arrow as well, so its central differences need not move one parameter
//! at a time: one step of the same parameter of every sensor at once changes each sensor's own
//! gradient only through its own step (18 + 6 pairs of evaluations instead of 2 p).
//!
//! With row fields projected out (see [`crate::problem`]), the projected Jacobian is P J, P
//! constant: J^T P J = S^T S - U^T U, U one row per row and rig axis (the weighted sum of that
//! row's Jacobian rows), and the Hessian is J^T P J + sum (P r)_i d2r_i, whose second part is
//! block-arrow again: central differences of J(x)^T c with c = P r held at the solution.

use crate::gauge::Column;
use crate::params::{num_params, GLOBALS, PER_SENSOR};
use crate::problem::{full_index, RigProblem, LOCAL};
use nalgebra::DMatrix;

/// Relative move of the residuals (whitened units) by each difference step of the Hessian.
const HESSIAN_STEP: f64 = 1e-4;

/// The matrix A of the solver's columns (full parameters x columns).
pub(crate) fn column_map(columns: &[Column], n_full: usize) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(n_full, columns.len());
    for (c, column) in columns.iter().enumerate() {
        for &(i, coefficient) in column {
            a[(i, c)] = coefficient;
        }
    }
    a
}

/// One sensor's rows at a point: residuals and their local Jacobian (see
/// [`RigProblem::sensor_rows`]), buffers reused from sensor to sensor.
struct SensorRows {
    r: Vec<f64>,
    jac: Vec<f64>,
}

impl SensorRows {
    fn new(positions: usize) -> Self {
        SensorRows {
            r: vec![0.0; 3 * positions],
            jac: vec![0.0; 3 * positions * LOCAL],
        }
    }

    fn at(&mut self, problem: &RigProblem, x: &[f64], i: usize) -> bool {
        problem.sensor_rows(x, i, &mut self.r, &mut self.jac)
    }

    /// M_i^T r_i: sensor i's part of the gradient of half the cost, by its local columns.
    fn gradient(&self) -> [f64; LOCAL] {
        self.gradient_against(&self.r)
    }

    /// M_i^T c for residuals `c` held fixed.
    fn gradient_against(&self, c: &[f64]) -> [f64; LOCAL] {
        let mut g = [0.0; LOCAL];
        for (row, ri) in self.jac.chunks_exact(LOCAL).zip(c) {
            for (gj, jij) in g.iter_mut().zip(row) {
                *gj += jij * ri;
            }
        }
        g
    }
}

/// S: the stacked R factors of every sensor's rows at full parameters `x`, with the full
/// parameters as columns (`J^T J = S^T S`). None when a residual or derivative is not finite.
pub(crate) fn jacobian_factor(problem: &RigProblem, x: &[f64]) -> Option<DMatrix<f64>> {
    let s = unprojected_factor(problem, x)?;
    if !problem.row_fields() {
        return Some(s);
    }
    // A square root of J^T P J, by its eigenvectors in column-normalised coordinates (the
    // parameters' units differ by orders of magnitude).
    let normal = projected_normal(problem, x, &s)?;
    let norms: Vec<f64> = (0..normal.nrows())
        .map(|i| normal[(i, i)].max(0.0).sqrt())
        .collect();
    let scaled = DMatrix::from_fn(normal.nrows(), normal.ncols(), |a, b| {
        match norms[a] * norms[b] {
            d if d > 0.0 => normal[(a, b)] / d,
            _ => 0.0,
        }
    });
    let eigen = scaled.symmetric_eigen();
    let mut root = eigen.eigenvectors.transpose();
    for (k, &value) in eigen.eigenvalues.iter().enumerate() {
        root.row_mut(k).scale_mut(value.max(0.0).sqrt());
    }
    for (b, &norm) in norms.iter().enumerate() {
        root.column_mut(b).scale_mut(norm);
    }
    Some(root)
}

/// J^T P J = S^T S - U^T U at full parameters `x`, `s` the unprojected factor.
fn projected_normal(problem: &RigProblem, x: &[f64], s: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let u = row_field_rows(problem, x)?;
    Some(s.transpose() * s - u.transpose() * &u)
}

/// U: per row k and rig axis c, sum_i w_ik J_(k,i,c) / sqrt(sum_i w_ik^2) by the full
/// parameters (the Jacobian's part along that row's uniform field).
fn row_field_rows(problem: &RigProblem, x: &[f64]) -> Option<DMatrix<f64>> {
    let sensors = problem.num_sensors();
    let positions = problem.num_positions();
    let totals: Vec<f64> = (0..positions)
        .map(|k| {
            (0..sensors)
                .map(|i| problem.weight(k, i).powi(2))
                .sum::<f64>()
        })
        .collect();
    let mut u = DMatrix::zeros(3 * positions, num_params(sensors));
    let mut rows = SensorRows::new(positions);
    for i in 0..sensors {
        if !rows.at(problem, x, i) {
            return None;
        }
        for k in 0..positions {
            let w = problem.weight(k, i) / totals[k].sqrt();
            for c in 0..3 {
                let row = &rows.jac[(3 * k + c) * LOCAL..(3 * k + c + 1) * LOCAL];
                for (l, v) in row.iter().enumerate() {
                    u[(3 * k + c, full_index(l, i))] += w * v;
                }
            }
        }
    }
    Some(u)
}

/// Per sensor, its rows' residuals with each row's fitted uniform field taken out (P r, in
/// [`RigProblem::sensor_rows`]' order).
fn projected_residuals(problem: &RigProblem, x: &[f64]) -> Option<Vec<Vec<f64>>> {
    let sensors = problem.num_sensors();
    let positions = problem.num_positions();
    let mut rows = SensorRows::new(positions);
    let mut r = Vec::with_capacity(sensors);
    for i in 0..sensors {
        if !rows.at(problem, x, i) {
            return None;
        }
        r.push(rows.r.clone());
    }
    for k in 0..positions {
        let total: f64 = (0..sensors).map(|i| problem.weight(k, i).powi(2)).sum();
        for c in 0..3 {
            let mean = (0..sensors)
                .map(|i| problem.weight(k, i) * r[i][3 * k + c])
                .sum::<f64>()
                / total;
            for (i, ri) in r.iter_mut().enumerate() {
                ri[3 * k + c] -= problem.weight(k, i) * mean;
            }
        }
    }
    Some(r)
}

/// S of the residuals before any row field is taken out.
fn unprojected_factor(problem: &RigProblem, x: &[f64]) -> Option<DMatrix<f64>> {
    let sensors = problem.num_sensors();
    let positions = problem.num_positions();
    let rows_each = (3 * positions).min(LOCAL);
    let mut s = DMatrix::zeros(rows_each * sensors, num_params(sensors));
    let mut rows = SensorRows::new(positions);
    for i in 0..sensors {
        if !rows.at(problem, x, i) {
            return None;
        }
        let block = DMatrix::from_row_slice(3 * positions, LOCAL, &rows.jac);
        let r = block.qr().r();
        for a in 0..rows_each {
            for l in 0..LOCAL {
                s[(rows_each * i + a, full_index(l, i))] = r[(a, l)];
            }
        }
    }
    Some(s)
}

/// The Hessian of half the cost (H = J^T J + sum r_i d2r_i, central differences of the gradient
/// J^T r) in the solver's coordinates at full parameters `x`; `full_norms` are the norms of J's
/// columns by the full parameters, which size the steps, and `factor` is [`jacobian_factor`]'s
/// at `x` (with row fields, its J^T P J is the Hessian's first part). None when an evaluation
/// is not finite.
pub(crate) fn hessian(
    problem: &RigProblem,
    x: &[f64],
    columns: &[Column],
    full_norms: &[f64],
    factor: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let sensors = problem.num_sensors();
    let n_full = num_params(sensors);
    let mut used = vec![false; n_full];
    for &(i, _) in columns.iter().flatten() {
        used[i] = full_norms[i] > 0.0;
    }
    let mut h = DMatrix::zeros(n_full, n_full);
    let mut rows = SensorRows::new(problem.num_positions());
    let mut moved = x.to_vec();
    // With row fields, the differences are of J(x)^T c, c = P r held (the module's note).
    let held = match problem.row_fields() {
        true => Some(projected_residuals(problem, x)?),
        false => None,
    };
    // Each sensor's gradient at `moved` with `steps` (full index, step) applied, sign `sign`.
    let mut gradients = |steps: &[(usize, f64)], sign: f64| -> Option<Vec<[f64; LOCAL]>> {
        for &(j, step) in steps {
            moved[j] = x[j] + sign * step;
        }
        let out = (0..sensors)
            .map(|i| {
                rows.at(problem, &moved, i).then(|| match &held {
                    Some(c) => rows.gradient_against(&c[i]),
                    None => rows.gradient(),
                })
            })
            .collect();
        for &(j, _) in steps {
            moved[j] = x[j];
        }
        out
    };
    // A global moves every sensor's gradient.
    for j in (0..GLOBALS).filter(|&j| used[j]) {
        let step = HESSIAN_STEP / full_norms[j];
        let plus = gradients(&[(j, step)], 1.0)?;
        let minus = gradients(&[(j, step)], -1.0)?;
        for (i, (p, m)) in plus.iter().zip(&minus).enumerate() {
            for l in 0..LOCAL {
                h[(full_index(l, i), j)] += (p[l] - m[l]) / (2.0 * step);
            }
        }
    }
    // A sensor's own parameter moves its own gradient only: the same one of every sensor at once.
    for own in 0..PER_SENSOR {
        let steps: Vec<(usize, f64)> = (0..sensors)
            .map(|i| full_index(GLOBALS + own, i))
            .filter(|&j| used[j])
            .map(|j| (j, HESSIAN_STEP / full_norms[j]))
            .collect();
        if steps.is_empty() {
            continue;
        }
        let plus = gradients(&steps, 1.0)?;
        let minus = gradients(&steps, -1.0)?;
        for (i, (p, m)) in plus.iter().zip(&minus).enumerate() {
            let j = full_index(GLOBALS + own, i);
            if !used[j] {
                continue;
            }
            let step = HESSIAN_STEP / full_norms[j];
            for l in 0..LOCAL {
                h[(full_index(l, i), j)] = (p[l] - m[l]) / (2.0 * step);
            }
        }
    }
    // Only the columns stepped are differences; the symmetric half fills the rest.
    for a in 0..n_full {
        for b in 0..a {
            let (ab, ba) = (h[(a, b)], h[(b, a)]);
            let value = match (used[a], used[b]) {
                (true, true) => 0.5 * (ab + ba),
                (false, true) => ab,
                (true, false) => ba,
                (false, false) => 0.0,
            };
            h[(a, b)] = value;
            h[(b, a)] = value;
        }
    }
    if held.is_some() {
        h += factor.transpose() * factor;
    }
    let a = column_map(columns, n_full);
    Some(a.transpose() * h * a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gauge::{free_columns, ScaleGauge};
    use crate::noise::ReadingNoise;
    use crate::params::{ParamGroup, RigParams};
    use crate::PegMeasurement;
    use magtrack_core::{Geometry, Problem, SensorPose};
    use magtrack_dipole::Dipole;
    use nalgebra::{Rotation3, Vector3};

    /// Three sensors, a 4 x 4 grid at two heights with turning axes, readings off the model by a
    /// few percent (so that the Hessian's second-order term is not zero), a common background
    /// error (decorrelated rows), the mean-scale gauge (columns on two sensors) and the board's
    /// height (a column on every sensor): every way a column can cross the blocks.
    fn case() -> (Geometry, Vec<ReadingNoise>, Vec<PegMeasurement>) {
        let sensors: Vec<SensorPose> = (0..3)
            .map(|i| {
                let turn = Rotation3::from_euler_angles(0.1 * i as f64, 0.0, 0.7 * i as f64);
                SensorPose::new(
                    Vector3::new(0.03 * i as f64 - 0.03, 0.01, 0.0),
                    turn.into_inner(),
                )
            })
            .collect();
        let nominal = Geometry {
            sensors: sensors.clone(),
            moment: Vector3::new(0.0, 0.0, 0.2),
            magnet_offset: Vector3::zeros(),
            noise: vec![magtrack_core::NoiseModel::white(1e-7, 0.0); 3],
        };
        let model = Dipole::with_moment(0.2);
        let mut rows = Vec::new();
        for (k, (x, y, z)) in (0..32)
            .map(|k| ((k % 4) as f64, ((k / 4) % 4) as f64, (k / 16) as f64))
            .enumerate()
        {
            let position = Vector3::new(0.02 * x - 0.03, 0.02 * y - 0.03, 0.06 + 0.03 * z);
            let axis = Vector3::new(0.2 * (k % 3) as f64, -0.1, 1.0).normalize();
            let state = magtrack_core::MagnetState {
                position,
                moment: axis * 0.21,
            };
            let readings = sensors
                .iter()
                .map(|s| {
                    let field = magtrack_core::FieldModel::field(&model, &state, &s.position);
                    s.rotation.transpose() * field * (1.0 + 0.01 * (k % 5) as f64)
                })
                .collect();
            rows.push(PegMeasurement {
                t_ns: None,
                magnet_position: position,
                axis: Some(axis),
                readings,
            });
        }
        let noise = vec![
            ReadingNoise {
                position: 1e-7,
                background: 3e-8
            };
            3
        ];
        (nominal, noise, rows)
    }

    #[test]
    fn the_factor_and_hessian_match_the_dense_jacobians() {
        factor_and_hessian_match_the_dense_jacobians(false);
    }

    /// The dense Jacobian projects each row's field out itself (in `evaluate`); the structured
    /// analysis builds J^T P J from the unprojected blocks.
    #[test]
    fn with_row_fields_the_factor_and_hessian_match_the_dense_projected_jacobians() {
        factor_and_hessian_match_the_dense_jacobians(true);
    }

    fn factor_and_hessian_match_the_dense_jacobians(row_fields: bool) {
        let (nominal, noise, rows) = case();
        let model = Dipole::with_moment(0.2);
        let mut problem = RigProblem::with_noise(&model, &nominal, &noise, &rows);
        problem.set_row_fields(row_fields);
        let groups = [
            ParamGroup::Strength,
            ParamGroup::Direction,
            ParamGroup::MagnetOffset,
            ParamGroup::SensorRotation,
            ParamGroup::Scale,
            ParamGroup::SensorField,
            ParamGroup::BoardHeight,
        ];
        let columns = free_columns(3, &groups, Some(ScaleGauge::MeanScale), true);
        let mut x = RigParams::nominal(0.2, 3).to_vec();
        x[crate::params::sensor_offset(1) + 2] = 1e-3;
        problem.set_base(&x);
        problem.set_columns(columns.clone());
        let (m, p) = (problem.num_residuals(), problem.num_params());

        // The dense Jacobian: J^T J = (S A)^T (S A), and the same singular values.
        let mut r = vec![0.0; m];
        let mut jac = vec![0.0; m * p];
        assert!(problem.evaluate(&vec![0.0; p], &mut r, Some(&mut jac)));
        let dense = DMatrix::from_row_slice(m, p, &jac);
        let factor = jacobian_factor(&problem, &x).unwrap();
        let structured = &factor * column_map(&columns, x.len());
        let (sd, ss) = (dense.singular_values(), structured.singular_values());
        for (a, b) in sd.iter().zip(ss.iter()) {
            if row_fields {
                // J^T P J is formed, so its square root keeps the squares to rounding of the
                // largest; both still tell the null directions alike.
                assert!(
                    (a * a - b * b).abs() <= 1e-13 * sd[0] * sd[0],
                    "singular value {a} against {b}"
                );
                assert_eq!(*a < 1e-7 * sd[0], *b < 1e-7 * sd[0], "{a} against {b}");
            } else {
                // Both to rounding of the largest (relative 1e-16 per operation over ~1e3 terms).
                assert!(
                    (a - b).abs() <= 1e-12 * sd[0],
                    "singular value {a} against {b}"
                );
            }
        }

        // The Hessian against central differences of the dense gradient J^T r, one solver
        // column at a time (the two differ by the steps' truncation, relative ~1e-8).
        let norms: Vec<f64> = factor.column_iter().map(|c| c.norm()).collect();
        let h = hessian(&problem, &x, &columns, &norms, &factor).unwrap();
        let mut gradient = |y: &[f64]| {
            assert!(problem.evaluate(y, &mut r, Some(&mut jac)));
            DMatrix::from_row_slice(m, p, &jac).transpose()
                * nalgebra::DVector::from_column_slice(&r)
        };
        let largest = h.amax();
        for c in 0..p {
            let step = HESSIAN_STEP / dense.column(c).norm();
            let mut y = vec![0.0; p];
            y[c] = step;
            let plus = gradient(&y);
            y[c] = -step;
            let minus = gradient(&y);
            let column = (plus - minus) / (2.0 * step);
            for a in 0..p {
                let d = 0.5 * (column[a] + h[(a, c)]);
                assert!(
                    (column[a] - h[(a, c)]).abs() <= 1e-6 * largest + 1e-6 * d.abs(),
                    "H[{a}, {c}]: {} dense, {} structured",
                    column[a],
                    h[(a, c)]
                );
            }
        }
    }
}
