//! The identifiability analysis at the solution (the Jacobian's SVD and the Hessian), the
//! covariance of the parameters, and which of them are poorly determined.

use crate::block_arrow::{column_map, hessian, jacobian_factor};
use crate::gauge::Column;
use crate::options::Thresholds;
use crate::params::{
    sensor_offset, sensor_rotation, sensor_scale, DIRECTION, MAGNET_OFFSET, STRENGTH,
};
use crate::problem::RigProblem;
use nalgebra::DMatrix;

/// The identifiability of the parameters at the solution.
#[derive(Debug, Clone)]
pub(crate) struct Analysis {
    pub(crate) column_norms: Vec<f64>,
    /// Null directions of J: (singular value / largest, direction in column-normalised
    /// coordinates).
    pub(crate) null: Vec<(f64, Vec<f64>)>,
    /// Directions along which the cost is flat although J is not: (true curvature / J^T J
    /// curvature, direction in column-normalised coordinates).
    pub(crate) flat: Vec<(f64, Vec<f64>)>,
    /// Per column: involved in a null or flat direction (or without any effect).
    pub(crate) undetermined: Vec<bool>,
    /// The Gauss-Newton covariance (J^T J)^+ over the determined directions, in the solver's
    /// coordinates.
    pub(crate) covariance: DMatrix<f64>,
}

impl Analysis {
    pub(crate) fn undetermined(p: usize) -> Self {
        Analysis {
            column_norms: vec![f64::NAN; p],
            null: Vec::new(),
            flat: Vec::new(),
            undetermined: vec![true; p],
            covariance: DMatrix::from_element(p, p, f64::NAN),
        }
    }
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
pub(crate) fn analyse(problem: &RigProblem, thresholds: &Thresholds) -> Option<Analysis> {
    // At y = 0, through the structure: J A = Q (S A), S with 18 rows per sensor (see
    // [`crate::block_arrow`]), so the SVD is of S A, not of the 3 K N rows of J A.
    let x = problem.base().to_vec();
    let columns = problem.columns();
    let p = columns.len();
    let factor = jacobian_factor(problem, &x)?;
    let full_norms: Vec<f64> = factor.column_iter().map(|c| c.norm()).collect();
    let mut j = &factor * column_map(columns, x.len());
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
    // 1e-4 (whitened units) each (per full parameter; see [`crate::block_arrow::hessian`]).
    let mut flat = Vec::new();
    let mut directions = basis.clone();
    let hessian = hessian(problem, &x, columns, &full_norms, &factor);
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
    Some(Analysis {
        column_norms,
        null,
        flat,
        undetermined,
        covariance,
    })
}

/// Covariance of the full parameter vector, A C A^T; parameters that depend on an undetermined
/// column get infinite variance, parameters held by the gauge zero.
pub(crate) fn full_covariance(
    columns: &[Column],
    covariance_y: &DMatrix<f64>,
    undetermined: &[bool],
    n_full: usize,
) -> DMatrix<f64> {
    let a = column_map(columns, n_full);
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
pub(crate) fn poorly_determined(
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

/// sqrt of a variance; a variance that is not a number means undetermined.
pub(crate) fn standard_deviation(variance: f64) -> f64 {
    if variance.is_nan() {
        f64::INFINITY
    } else {
        variance.max(0.0).sqrt()
    }
}
