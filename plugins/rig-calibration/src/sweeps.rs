//! The ambient field's gradient per sweep of a recording. A recording made in sweeps (the
//! magnet's holder re-mounted at a new tilt, the room rearranged between them) sees a different
//! ambient field in each: its uniform part changes from row to row anyway (`row_field`), but its
//! gradient over the board changes from sweep to sweep, and far from the magnet a gradient of a
//! few nT/cm is a field pattern the pose fit takes for a shifted magnet. A constant field per
//! sensor holds the sweeps' mean; each sweep's gradient about it is fitted here, by weighted
//! least squares, to the residuals of that sweep's rows (the rows' uniform fields projected out
//! of both), the rest of the calibration held; the calibration then holds the gradients' field
//! as known and solves the rest again, and the two alternate until the gradients settle.
//!
//! The field of a gradient G (symmetric and traceless: the ambient field is curl- and
//! divergence-free) at sensor i is G (p_i - p_0), p_0 the sensors' centroid; its five
//! coefficients are dBx/dx, dBy/dy, dBx/dy (= dBy/dx), dBx/dz (= dBz/dx), dBy/dz (= dBz/dy),
//! T/m, and dBz/dz = -dBx/dx - dBy/dy.

use crate::error::RigCalibrationError;
use crate::problem::RigProblem;
use crate::PegMeasurement;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

/// One sweep's gradient, and what it adds to each sensor's constant field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// When it begins, ns on the rows' clock (0 for the first, which also takes every frame
    /// before it; the last takes every frame after it).
    pub from_ns: u64,
    /// The rows it has.
    pub rows: usize,
    /// The ambient field's gradient about the sweeps' mean, T/m, rig frame: dBx/dx, dBy/dy,
    /// dBx/dy, dBx/dz, dBy/dz.
    pub gradient: [f64; 5],
    /// Their 1-sigma, T/m.
    pub gradient_sigma: [f64; 5],
    /// Per sensor, the file's order: what the gradient adds to the sensor's constant field in
    /// this sweep, T, sensor frame (the raw readings' domain, before the scale).
    pub fields: Vec<[f64; 3]>,
}

/// The sweep of the time `t_ns` among sweeps beginning at `breaks` (after the first): how many
/// of them have begun.
pub fn index_at(breaks: &[u64], t_ns: u64) -> usize {
    breaks.partition_point(|&b| b <= t_ns)
}

/// The fewest rows a sweep is fitted from.
const MIN_ROWS: usize = 3;

/// Errors for sweeps that cannot be fitted: times not increasing, a row without a time, a sweep
/// with fewer than [`MIN_ROWS`] rows.
pub(crate) fn check(
    measurements: &[PegMeasurement],
    breaks: &[u64],
) -> Result<(), RigCalibrationError> {
    if breaks.is_empty() {
        return Ok(());
    }
    let why = |why: String| Err(RigCalibrationError::Sweeps { why });
    if let Some(w) = breaks.windows(2).find(|w| w[1] <= w[0]) {
        return why(format!(
            "the sweeps' start times must increase: {} s is not after {} s",
            w[1] as f64 * 1e-9,
            w[0] as f64 * 1e-9
        ));
    }
    let mut rows = vec![0usize; breaks.len() + 1];
    for (k, m) in measurements.iter().enumerate() {
        let Some(t) = m.t_ns else {
            return why(format!(
                "row {k} has no time (a `t` column): rows are assigned to sweeps by when they \
                 were recorded"
            ));
        };
        rows[index_at(breaks, t)] += 1;
    }
    if let Some(s) = rows.iter().position(|&n| n < MIN_ROWS) {
        return why(format!(
            "sweep {} ({}) has {} rows; each needs at least {MIN_ROWS}",
            s + 1,
            span(breaks, s),
            rows[s]
        ));
    }
    Ok(())
}

/// Sweep `s`'s span in words.
fn span(breaks: &[u64], s: usize) -> String {
    let at = |t: u64| format!("{} s", t as f64 * 1e-9);
    match (s.checked_sub(1).map(|p| breaks[p]), breaks.get(s)) {
        (None, Some(&end)) => format!("before {}", at(end)),
        (Some(begin), Some(&end)) => format!("from {} to {}", at(begin), at(end)),
        (Some(begin), None) => format!("from {}", at(begin)),
        (None, None) => "every row".into(),
    }
}

/// The symmetric traceless gradients of the five coefficients.
fn basis() -> [Matrix3<f64>; 5] {
    let sym = |a: usize, b: usize| {
        let mut m = Matrix3::zeros();
        m[(a, b)] = 1.0;
        m[(b, a)] = 1.0;
        m
    };
    let mut xx = Matrix3::zeros();
    xx[(0, 0)] = 1.0;
    xx[(2, 2)] = -1.0;
    let mut yy = Matrix3::zeros();
    yy[(1, 1)] = 1.0;
    yy[(2, 2)] = -1.0;
    [xx, yy, sym(0, 1), sym(0, 2), sym(1, 2)]
}

/// The gradient of coefficients `c`.
pub fn gradient(c: &[f64; 5]) -> Matrix3<f64> {
    basis()
        .iter()
        .zip(c)
        .fold(Matrix3::zeros(), |g, (b, c)| g + b * *c)
}

/// One sweep's gradient as fitted: its coefficients (T/m), their 1-sigma, its rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Fitted {
    pub coefficients: [f64; 5],
    pub sigma: [f64; 5],
    pub rows: usize,
}

/// The sensors' calibrated positions at full parameters `x`, and their centroid.
fn positions(problem: &RigProblem, x: &[f64]) -> (Vec<Vector3<f64>>, Vector3<f64>) {
    let n = problem.num_sensors();
    let p: Vec<_> = (0..n).map(|i| problem.calibrated_sensor(x, i).0).collect();
    let centroid = p.iter().sum::<Vector3<f64>>() / n.max(1) as f64;
    (p, centroid)
}

/// Each sweep's gradient fitted to what its rows' residuals at full parameters `x` leave (the
/// ambient the problem already holds taken out): increments to it. Empty when `breaks` is.
pub(crate) fn fit(
    problem: &RigProblem,
    x: &[f64],
    measurements: &[PegMeasurement],
    breaks: &[u64],
) -> Vec<Fitted> {
    if breaks.is_empty() {
        return Vec::new();
    }
    let n = problem.num_sensors();
    let (positions, _) = positions(problem, x);
    let residuals = problem.raw_residuals(x);
    let basis = basis();
    let count = breaks.len() + 1;
    let mut normal = vec![SMatrix::<f64, 5, 5>::zeros(); count];
    let mut rhs = vec![SVector::<f64, 5>::zeros(); count];
    let mut rows = vec![0usize; count];
    for (k, m) in measurements.iter().enumerate() {
        let s = index_at(breaks, m.t_ns.expect("check_input saw every row's time"));
        rows[s] += 1;
        // The row's uniform field is fitted with the weights 1 / sigma^2: a gradient's field
        // less its weighted mean over the row is what is left of it in the residuals.
        let w2: Vec<f64> = (0..n).map(|i| problem.weight(k, i).powi(2)).collect();
        let mean = match problem.row_fields() {
            true => {
                let total: f64 = w2.iter().sum();
                positions
                    .iter()
                    .zip(&w2)
                    .map(|(p, w)| p * *w)
                    .sum::<Vector3<f64>>()
                    / total
            }
            false => positions.iter().sum::<Vector3<f64>>() / n as f64,
        };
        for i in 0..n {
            let d = positions[i] - mean;
            let columns: [Vector3<f64>; 5] = std::array::from_fn(|j| basis[j] * d);
            let r = residuals[k * n + i].0;
            for a in 0..5 {
                rhs[s][a] += w2[i] * columns[a].dot(&r);
                for b in 0..5 {
                    normal[s][(a, b)] += w2[i] * columns[a].dot(&columns[b]);
                }
            }
        }
    }
    (0..count)
        .map(|s| {
            let covariance = normal[s]
                .try_inverse()
                .unwrap_or_else(|| SMatrix::from_element(f64::NAN));
            let c = covariance * rhs[s];
            Fitted {
                coefficients: std::array::from_fn(|j| c[j]),
                sigma: std::array::from_fn(|j| covariance[(j, j)].sqrt()),
                rows: rows[s],
            }
        })
        .collect()
}

/// The ambient field of the sweeps' gradients `sweeps` at every (row, sensor) reading, T, rig
/// frame, rows outermost: what the problem holds as known while the rest is solved.
pub(crate) fn ambient(
    problem: &RigProblem,
    x: &[f64],
    measurements: &[PegMeasurement],
    breaks: &[u64],
    sweeps: &[Fitted],
) -> Vec<Vector3<f64>> {
    let (positions, centroid) = positions(problem, x);
    let gradients: Vec<Matrix3<f64>> = sweeps.iter().map(|s| gradient(&s.coefficients)).collect();
    measurements
        .iter()
        .flat_map(|m| {
            let g = gradients[index_at(breaks, m.t_ns.expect("check_input saw every row's time"))];
            positions.iter().map(move |p| g * (p - centroid))
        })
        .collect()
}

/// The sweeps as the file keeps them: each one's gradient and what it adds to each sensor's
/// constant field (sensor frame, before the scale), at full parameters `x`.
pub(crate) fn report(
    problem: &RigProblem,
    x: &[f64],
    breaks: &[u64],
    sweeps: &[Fitted],
) -> Vec<Sweep> {
    let (_, centroid) = positions(problem, x);
    sweeps
        .iter()
        .enumerate()
        .map(|(s, fitted)| {
            let g = gradient(&fitted.coefficients);
            Sweep {
                from_ns: s.checked_sub(1).map_or(0, |p| breaks[p]),
                rows: fitted.rows,
                gradient: fitted.coefficients,
                gradient_sigma: fitted.sigma,
                fields: (0..problem.num_sensors())
                    .map(|i| {
                        let (position, rotation, scale) = problem.calibrated_sensor(x, i);
                        let f = (rotation.transpose() * (g * (position - centroid)))
                            .component_div(&scale);
                        [f.x, f.y, f.z]
                    })
                    .collect(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_time_is_in_the_sweep_that_last_began() {
        let breaks = [10, 20];
        assert_eq!(index_at(&breaks, 0), 0);
        assert_eq!(index_at(&breaks, 9), 0);
        assert_eq!(index_at(&breaks, 10), 1);
        assert_eq!(index_at(&breaks, 19), 1);
        assert_eq!(index_at(&breaks, 20), 2);
        assert_eq!(index_at(&breaks, u64::MAX), 2);
        assert_eq!(index_at(&[], 5), 0);
    }

    #[test]
    fn the_basis_is_curl_and_divergence_free() {
        for b in basis() {
            assert_eq!(b.trace(), 0.0);
            assert_eq!(b, b.transpose());
        }
        let g = gradient(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(g[(0, 0)], 1.0);
        assert_eq!(g[(1, 1)], 2.0);
        assert_eq!(g[(2, 2)], -3.0);
        assert_eq!((g[(0, 1)], g[(0, 2)], g[(1, 2)]), (3.0, 4.0, 5.0));
    }
}
