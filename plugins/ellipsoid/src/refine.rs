//! Geometric refinement of a calibration: the maximum-likelihood fit that the algebraic ellipsoid
//! fit ([`crate::fit`]) approximates.
//!
//! The algebraic fit minimises the quadric's value at the readings, which depends on the
//! normalisation chosen and, on readings covering only part of the sphere, is biased (towards a
//! sphere, for the k = 4 constraint) by more than the noise explains. The geometric fit minimises
//! the readings' distances from the ellipsoid `|A (raw - b)| = F`, to first order
//!
//! ```text
//! min over (b, A) of  sum_i ((|A (raw_i - b)| - F) / |A^T u_i|)^2,   u_i = A (raw_i - b) / |A (raw_i - b)|,
//! ```
//!
//! `A^T u_i` being the gradient of `|A (raw - b)|` with respect to the reading. For white noise of
//! one variance on every axis of the reading this is the maximum-likelihood estimate. It is solved
//! by Levenberg-Marquardt from the algebraic fit, which is close enough for a few iterations.
//!
//! **Why the division.** The undivided sum of `(|A (raw_i - b)| - F)^2` measures the noise in the
//! corrected frame, `A n_i`, whose size grows with A: that objective can lower its noise share by
//! shrinking A along a weakly determined combination, a bias of order `sigma^2 / (F^2 lambda)`,
//! `lambda` the weakest eigenvalue of the normal matrix behind [`crate::EllipsoidFit::condition`].
//! On full coverage that is negligible; on a cap it exceeds the statistical error (measured, 60
//! degree cap, 1 mG noise, 5000 samples, 20 seeds: RMS error 2.6e-2 undivided, 3.9e-3 divided,
//! 1.4e-2 for the algebraic fit, linearised standard error 3.1e-3).
//!
//! **Gauge.** `|A d|` depends on `A^T A` only: of A's 9 entries, 3 (a rotation) are not
//! determined by the data and must be fixed. A is kept symmetric (6 parameters), the convention of
//! the algebraic fit (the symmetric positive-definite root): the refinement starts where the
//! algebraic fit ends and returns a matrix that means the same, with no conversion. Squaring is
//! one-to-one on symmetric positive-definite matrices, so each `A^T A` has one such A. (An
//! upper-triangular A, a Cholesky factor, would serve as well but would need turning back into
//! the symmetric root.)
//!
//! The 9 parameters are `[b / F, A_xx, A_yy, A_zz, A_yz, A_xz, A_xy]`, the order of
//! [`crate::fit::PARAMETERS`], and the readings are taken in units of F: parameters and residuals
//! are dimensionless and of order 1, so that the damping treats every parameter alike.

use nalgebra::{Matrix3, SMatrix, SymmetricEigen, Vector3};

pub(crate) type Vector9 = SMatrix<f64, 9, 1>;
type Matrix9 = SMatrix<f64, 9, 9>;

/// Iteration limit. From the algebraic fit, 3 to 10 iterations converge.
const MAX_ITERATIONS: usize = 100;
/// Converged when an accepted step lowers the cost by less than this share.
const COST_TOLERANCE: f64 = 1e-14;
/// Converged when a step is smaller than this share of the parameters.
const STEP_TOLERANCE: f64 = 1e-12;
/// Damping beyond which no step lowers the cost at machine precision: at the minimum.
const MAX_LAMBDA: f64 = 1e16;

/// The result of [`refine`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Refined {
    /// b, T.
    pub bias: Vector3<f64>,
    /// A, symmetric positive definite.
    pub matrix: Matrix3<f64>,
    pub iterations: usize,
    /// False when the iteration limit came first (the result is still no worse than the start).
    pub converged: bool,
}

/// Parameters of the calibration `(bias, matrix)` (matrix symmetric) for a field magnitude `f`.
pub(crate) fn pack(bias: &Vector3<f64>, matrix: &Matrix3<f64>, f: f64) -> Vector9 {
    let m = (matrix + matrix.transpose()) * 0.5;
    Vector9::from_column_slice(&[
        bias.x / f,
        bias.y / f,
        bias.z / f,
        m[(0, 0)],
        m[(1, 1)],
        m[(2, 2)],
        m[(1, 2)],
        m[(0, 2)],
        m[(0, 1)],
    ])
}

/// Bias in units of F and symmetric matrix of the parameters `p`.
fn unpack(p: &Vector9) -> (Vector3<f64>, Matrix3<f64>) {
    let bias = Vector3::new(p[0], p[1], p[2]);
    let matrix = Matrix3::new(p[3], p[8], p[7], p[8], p[4], p[6], p[7], p[6], p[5]);
    (bias, matrix)
}

/// The residual `r = (|A d| - 1) / w` of one reading `x` (in units of F), `d = x - beta`, and its
/// gradient with respect to `p`. With `u = A d / |A d|`, `s = A u` (A symmetric) and `w = |s|`, a
/// parameter moving A by `dA` and `v = A d` by `dv = dA d - A dbeta` moves `|A d|` by `u . dv`, `u`
/// by `du = (dv - u (u . dv)) / |A d|`, `w` by `s . (dA u + A du) / w`, and r by
/// `(d|A d| - r dw) / w`.
pub(crate) fn residual(p: &Vector9, x: &Vector3<f64>) -> (f64, Vector9) {
    let (beta, a) = unpack(p);
    let d = x - beta;
    let v = a * d;
    let length = v.norm();
    let u = v / length;
    let s = a * u;
    let w = s.norm();
    let r = (length - 1.0) / w;
    // Each parameter's derivatives of A and of v = A d.
    let partial = |k: usize| match k {
        0..=2 => (Matrix3::zeros(), -a.column(k).into_owned()),
        _ => {
            let (i, j) = [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)][k - 3];
            let mut da = Matrix3::zeros();
            da[(i, j)] = 1.0;
            da[(j, i)] = 1.0;
            (da, da * d)
        }
    };
    let gradient = Vector9::from_fn(|k, _| {
        let (da, dv) = partial(k);
        let dlength = u.dot(&dv);
        let du = (dv - u * dlength) / length;
        let dw = s.dot(&(da * u + a * du)) / w;
        (dlength - r * dw) / w
    });
    (r, gradient)
}

/// Sum of squared residuals over readings in units of F.
fn cost(p: &Vector9, x: &[Vector3<f64>]) -> f64 {
    x.iter().map(|x| residual(p, x).0.powi(2)).sum()
}

/// Refines the calibration `(bias, matrix)` of `samples` (T) for the field magnitude `f` (T) by
/// Levenberg-Marquardt with Marquardt's scaling (damping relative to each parameter's
/// curvature). Only steps that lower the cost are taken: the result is never worse than the
/// start.
pub(crate) fn refine(
    samples: &[Vector3<f64>],
    f: f64,
    bias: &Vector3<f64>,
    matrix: &Matrix3<f64>,
) -> Refined {
    let x: Vec<Vector3<f64>> = samples.iter().map(|s| s / f).collect();
    let mut p = pack(bias, matrix, f);
    let mut current = cost(&p, &x);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    // Noise-free data: the start is exact to rounding, nothing to refine.
    let mut converged = !(current.is_finite() && current > 1e-28 * x.len() as f64);
    'iterate: while !converged && iterations < MAX_ITERATIONS {
        iterations += 1;
        let (mut normal, mut gradient) = (Matrix9::zeros(), Vector9::zeros());
        for x in &x {
            let (r, g) = residual(&p, x);
            normal += g * g.transpose();
            gradient += g * r;
        }
        loop {
            let mut damped = normal;
            for k in 0..9 {
                damped[(k, k)] *= 1.0 + lambda;
            }
            let step = damped.cholesky().map(|c| -c.solve(&gradient));
            if let Some(step) = step {
                let trial = p + step;
                let trial_cost = cost(&trial, &x);
                if trial_cost < current {
                    converged = current - trial_cost <= COST_TOLERANCE * current
                        || step.norm() <= STEP_TOLERANCE * p.norm();
                    p = trial;
                    current = trial_cost;
                    lambda = (lambda * 0.1).max(1e-12);
                    continue 'iterate;
                }
            }
            lambda *= 10.0;
            if lambda > MAX_LAMBDA {
                converged = true;
                break 'iterate;
            }
        }
    }
    let (beta, a) = unpack(&p);
    Refined {
        bias: beta * f,
        matrix: positive_root(&a),
        iterations,
        converged,
    }
}

/// The symmetric positive-definite matrix with the same square as the symmetric `a` (the same
/// magnitudes `|a d|`): `a` itself unless the refinement crossed to a negative eigenvalue.
fn positive_root(a: &Matrix3<f64>) -> Matrix3<f64> {
    let eigen = SymmetricEigen::new(*a);
    if eigen.eigenvalues.min() > 0.0 {
        return *a;
    }
    eigen.eigenvectors
        * Matrix3::from_diagonal(&eigen.eigenvalues.map(f64::abs))
        * eigen.eigenvectors.transpose()
}
