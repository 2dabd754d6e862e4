//! Hard- and soft-iron calibration of a 3-axis magnetometer from rotation data.
//!
//! Rotated through many orientations in a constant field of magnitude F, an ideal sensor's readings
//! lie on a sphere of radius F about the origin. Hard iron (and the sensor's offsets) moves the
//! centre to a bias `b`; soft iron, per-axis gains and non-orthogonal axes turn the sphere into an
//! ellipsoid, `raw = T B + b` with `T` an invertible 3 x 3 matrix. The ellipsoid-specific least
//! squares of Li & Griffiths (2004) fits
//!
//! ```text
//! a x^2 + b y^2 + c z^2 + 2f yz + 2g xz + 2h xy + 2p x + 2q y + 2r z + d = 0,
//! ```
//!
//! that is `x^T M x + 2 n^T x + d = 0`, to the readings, subject to `4J - I^2 = 1` (the `k = 4`
//! constraint, `I = a + b + c`, `J = ab + bc + ca - f^2 - g^2 - h^2`), which makes the solution an
//! ellipsoid. The calibration follows: bias `b = -M^-1 n` and
//! `A = F / sqrt(n^T M^-1 n - d) * sqrtm(M)`, so that `v = A (raw - b)` has `|v| = F`.
//!
//! That algebraic fit is then refined to the geometric (maximum-likelihood) one, which minimises
//! the readings' distances from the ellipsoid (the `refine` module); on full coverage the two agree
//! to the noise, on partial coverage the refinement removes the algebraic fit's bias (a 60 degree
//! cap, 1 mG noise, 5000 samples: RMS error 1.2e-2 algebraic, 3.1e-3 refined, the linearised
//! standard error). [`fit_ellipsoid_algebraic`] returns the algebraic fit alone.
//!
//! **Only `A^T A` is observable.** A rotation `Q` of the corrected vectors leaves every magnitude,
//! and so every reading's place on the ellipsoid, unchanged: the data determine `A` only up to
//! `Q A`. This module returns the symmetric positive-definite root, the usual convention. For a distortion `T` that is itself symmetric it is
//! exactly `T^-1`; for a general `T` (gains plus non-orthogonal axes) it is the symmetric factor of
//! `T^-1`'s polar decomposition, `A = sqrtm(T^-T T^-1)`, and the corrected vectors are the true
//! ones rotated by a fixed `Q`. The sensor's orientation on its mount (which the tracker assumes)
//! must then be calibrated separately, against known field directions.
//!
//! The `k = 4` constraint holds for every ellipsoid whose shortest axis is at least half the
//! longest (Li & Griffiths); a flatter one (two long axes, one short) violates it and the `k = 4`
//! fit misses it. The unconstrained algebraic fit (the design matrix's smallest singular vector)
//! is therefore computed too and replaces the `k = 4` fit, with a warning, when it is an
//! ellipsoid with a clearly smaller residual. Every fit is guarded: too few samples,
//! non-finite or saturated readings, an axis that does not vary, readings on one plane or on a
//! small cap of the sphere, a quadric that is not an ellipsoid, all give a [`FitError`] naming what
//! is wrong; weak coverage gives a warning naming the poorly determined parameters.

use crate::refine::refine;
use nalgebra::{DMatrix, Matrix3, Matrix6, SMatrix, SymmetricEigen, Vector3, Vector6};

type Matrix9 = SMatrix<f64, 9, 9>;
type Vector9 = SMatrix<f64, 9, 1>;

/// The fewest samples [`fit_ellipsoid`] accepts: the ellipsoid has 9 parameters, and one sample
/// more leaves a residual to judge the fit by.
pub const MIN_SAMPLES: usize = 10;

/// Below this many samples the fit gives a warning.
pub const RECOMMENDED_SAMPLES: usize = 100;

/// The calibration's 9 parameters as perturbations of a solution `(b, A)`, in the order of the
/// normal matrix behind [`EllipsoidFit::condition`]: `v' = (I + S) A (raw - b - A^-1 F e)`, with
/// `e` a bias error in units of F and `S` a symmetric relative gain error, both in the corrected
/// frame. `S` and `e` are what the uncertainties in the messages refer to: "gain x" 0.01 is a 1 %
/// gain error, "bias x" 0.01 a bias error of 1 % of F.
pub const PARAMETERS: [&str; 9] = [
    "bias x",
    "bias y",
    "bias z",
    "gain x",
    "gain y",
    "gain z",
    "cross-axis yz",
    "cross-axis xz",
    "cross-axis xy",
];

/// Li & Griffiths' k: the constraint k J - I^2 = 1 makes the quadric an ellipsoid; k = 4 admits
/// every ellipsoid whose shortest axis is at least half its longest.
const K: f64 = 4.0;

/// Axis names for messages.
const AXES: [char; 3] = ['x', 'y', 'z'];

/// A weakest eigenvalue of the normalised normal matrix below this share of the largest means the
/// data determine no unique calibration (readings on a plane, a line, a conic), whatever the noise.
const DEGENERATE_CONDITION: f64 = 1e10;
/// A condition number above this gets a warning naming the weakly determined parameters. Readings
/// spread evenly over every orientation give 2.5, a hemisphere about 300, a cap of 75 degrees
/// half-angle about 2000.
const WEAK_CONDITION: f64 = 1e3;
/// Along the weakest direction, a linearised standard error at or above this ([`PARAMETERS`]:
/// relative gain, bias in units of F) refuses the fit: the noise leaves it undetermined. The
/// linearisation is that of the geometric (maximum-likelihood) fit, which the fit returns and
/// whose actual error stays within it (tuning_table_for_partial_coverage, 1 mG noise, 500
/// samples, 10 seeds: at most 1.1x on a hemisphere and on 75 and 60 degree caps, 0.9x at 50
/// degrees). The algebraic fit alone does worse on partial coverage (1.4x at 60 degrees, 2.1x at
/// 50), and the limits, chosen for it, are kept low.
const UNDETERMINED_STD: f64 = 0.02;
/// Above this standard error the fit gets a warning.
const WEAK_STD: f64 = 0.003;
/// The unconstrained algebraic fit replaces the k = 4 fit when its residual is below this share
/// of the k = 4 fit's (an ellipsoid flatter than the constraint allows).
const PLAIN_FIT_GAIN: f64 = 0.8;
/// The second-smallest singular value of the normalised design matrix below this share of the
/// largest: the readings satisfy more than one quadric equation (a plane, a line, a conic).
const DESIGN_RANK_TOLERANCE: f64 = 1e-9;
/// An axis whose range is below this share of the largest axis range "does not vary".
const CONSTANT_AXIS_TOLERANCE: f64 = 1e-9;
/// Principal spreads below this share of the largest: the readings lie on one plane.
const PLANE_TOLERANCE: f64 = 1e-6;
/// A corrected-magnitude RMS residual above this share of F gets a warning.
const LARGE_RESIDUAL: f64 = 0.02;

/// Why a fit was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer samples than the fit needs.
    #[error(
        "{found} samples: the ellipsoid has 9 parameters, the fit needs at least {needed} samples \
         (a few hundred spread over all orientations are recommended)"
    )]
    TooFewSamples {
        /// Samples given.
        found: usize,
        /// The fewest the fit accepts ([`MIN_SAMPLES`]).
        needed: usize,
    },
    /// The expected field magnitude F is not positive and finite.
    #[error("expected magnitude {value:e} T: it must be positive and finite (tesla)")]
    BadMagnitude {
        /// The magnitude given, T.
        value: f64,
    },
    /// The saturation limit ([`FitOptions::saturation`]) is not positive and finite.
    #[error("saturation limit {value:e} T: it must be positive and finite (tesla)")]
    BadSaturationLimit {
        /// The limit given, T.
        value: f64,
    },
    /// A sample has an axis that is NaN or infinite.
    #[error("sample {index} is not finite: [{}, {}, {}]", value[0], value[1], value[2])]
    NotFinite {
        /// The sample's index.
        index: usize,
        /// The sample, T, sensor frame.
        value: [f64; 3],
    },
    /// A sample has an axis at or beyond the sensor's range limit.
    #[error(
        "sample {index}: axis {axis} reads {value:e} T, at or beyond the range limit \
         {limit:e} T; a saturated reading is not on the ellipsoid (remove it, or move away from \
         the magnet or iron that saturates the sensor)"
    )]
    Saturated {
        /// The sample's index.
        index: usize,
        /// The axis, `x`, `y` or `z`.
        axis: char,
        /// What the axis reads, T.
        value: f64,
        /// The range limit, T.
        limit: f64,
    },
    /// An axis's readings span almost nothing against the widest axis's span.
    #[error(
        "axis {axis} does not vary (its samples lie within {span:e} T of {low:e} T, against a \
         span of {widest:e} T on the widest axis): the sensor is stuck or was not rotated; rotate \
         it so that every axis sees the field in both directions"
    )]
    AxisConstant {
        /// The axis, `x`, `y` or `z`.
        axis: char,
        /// Its lowest reading, T.
        low: f64,
        /// Its highest reading less its lowest, T.
        span: f64,
        /// The widest axis's span, T.
        widest: f64,
    },
    /// The samples lie on one plane: the sensor was turned about one axis only.
    #[error(
        "the samples lie on one plane (normal [{:.3}, {:.3}, {:.3}] in the sensor frame, spread \
         across it {spread:e} of the spread along it): rotating about one axis leaves the \
         ellipsoid undetermined; rotate the sensor about all three axes",
        normal[0], normal[1], normal[2]
    )]
    OnePlane {
        /// The plane's unit normal, sensor frame.
        normal: [f64; 3],
        /// The readings' standard deviation along the normal over their largest principal one.
        spread: f64,
    },
    /// The samples satisfy more than one quadric, or leave a combination of the calibration's
    /// parameters undetermined by the data or the noise.
    #[error(
        "the samples do not determine the calibration: {detail}; rotate the sensor through more \
         orientations (ideally all of them)"
    )]
    Degenerate {
        /// What is undetermined, for a person.
        detail: String,
    },
    /// The fitted quadric is not an ellipsoid (its M is not positive definite).
    #[error("the fitted quadric is not an ellipsoid: {detail}")]
    NotEllipsoid {
        /// Why, with the numbers.
        detail: String,
    },
    /// The fitted ellipsoid has no real points (`n^T M^-1 n - d` is not positive).
    #[error("the fitted ellipsoid has no real square root: {detail}")]
    NotReal {
        /// Why, with the numbers.
        detail: String,
    },
}

/// Options of [`fit_ellipsoid_with`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FitOptions {
    /// The sensor's range limit, T: a reading with any axis at or beyond +-limit is refused (a
    /// saturated reading is not on the ellipsoid). `None`: no check.
    pub saturation: Option<f64>,
}

/// A hard- and soft-iron calibration: `v = matrix (raw - bias)` has magnitude
/// `expected_magnitude` for every orientation.
#[derive(Debug, Clone, PartialEq)]
pub struct EllipsoidFit {
    /// Hard-iron offset, T, sensor frame.
    pub bias: Vector3<f64>,
    /// Soft-iron correction, dimensionless: the symmetric positive-definite root of `A^T A` (only
    /// that product is observable; see the module documentation).
    pub matrix: Matrix3<f64>,
    /// F, T: the field magnitude the corrected readings have.
    pub expected_magnitude: f64,
    /// RMS of `|raw| - F` over the samples, T.
    pub residual_before: f64,
    /// RMS of `|matrix (raw - bias)| - F` over the samples, T.
    pub residual_after: f64,
    /// Condition number (largest over smallest eigenvalue) of the normal matrix `J^T J` of the
    /// calibration's 9 parameters ([`PARAMETERS`]: a bias error in units of F and a symmetric
    /// relative gain error, both in the corrected frame), `J` the Jacobian of the corrected
    /// magnitudes `|A (raw - b)|` at the solution. It measures how well the orientations covered
    /// determine the calibration, whatever the distortion: 2.5 for readings spread evenly over all
    /// orientations, about 300 for a hemisphere, growing without bound as the coverage shrinks to
    /// a cap or a plane. (Not the condition of M, which is the squared axis ratio.)
    pub condition: f64,
    /// Number of samples fitted.
    pub samples: usize,
    /// What is weak about the fit (few samples, weakly determined parameters, a large residual).
    pub warnings: Vec<String>,
}

impl EllipsoidFit {
    /// The corrected reading `matrix (raw - bias)`, T.
    pub fn correct(&self, raw: &Vector3<f64>) -> Vector3<f64> {
        self.matrix * (raw - self.bias)
    }
}

/// Fits an ellipsoid to `samples` (T, sensor frame) taken in a constant field of magnitude
/// `expected_magnitude` (T) and returns the calibration mapping them onto that sphere.
pub fn fit_ellipsoid(
    samples: &[Vector3<f64>],
    expected_magnitude: f64,
) -> Result<EllipsoidFit, FitError> {
    fit_ellipsoid_with(samples, expected_magnitude, &FitOptions::default())
}

/// [`fit_ellipsoid`] with options (a saturation limit).
pub fn fit_ellipsoid_with(
    samples: &[Vector3<f64>],
    expected_magnitude: f64,
    options: &FitOptions,
) -> Result<EllipsoidFit, FitError> {
    fit_with_diagnostics(samples, expected_magnitude, options, Method::Geometric)
        .map(|(fit, _)| fit)
}

/// The algebraic fit alone, without the geometric refinement [`fit_ellipsoid_with`] ends with:
/// for comparison, or to reproduce a calibration made before the refinement existed. Same checks
/// and warnings.
pub fn fit_ellipsoid_algebraic(
    samples: &[Vector3<f64>],
    expected_magnitude: f64,
    options: &FitOptions,
) -> Result<EllipsoidFit, FitError> {
    fit_with_diagnostics(samples, expected_magnitude, options, Method::Algebraic)
        .map(|(fit, _)| fit)
}

/// Which estimate a fit returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Method {
    /// Li & Griffiths' fit (or the unconstrained one for a flat ellipsoid).
    Algebraic,
    /// The algebraic fit refined to the maximum-likelihood one (the `refine` module).
    Geometric,
}

/// Refuses a sample that is not finite, naming its index.
pub fn check_finite(samples: &[Vector3<f64>]) -> Result<(), FitError> {
    match samples
        .iter()
        .position(|s| s.iter().any(|v| !v.is_finite()))
    {
        Some(index) => Err(FitError::NotFinite {
            index,
            value: samples[index].into(),
        }),
        None => Ok(()),
    }
}

/// Refuses a sample with any axis at or beyond +-`limit` (T), naming its index and axis.
pub fn check_saturation(samples: &[Vector3<f64>], limit: f64) -> Result<(), FitError> {
    if !(limit.is_finite() && limit > 0.0) {
        return Err(FitError::BadSaturationLimit { value: limit });
    }
    for (index, s) in samples.iter().enumerate() {
        if let Some(axis) = (0..3).find(|&k| s[k].abs() >= limit) {
            return Err(FitError::Saturated {
                index,
                axis: AXES[axis],
                value: s[axis],
                limit,
            });
        }
    }
    Ok(())
}

/// What the checks measured, for tests and tuning.
#[derive(Debug, Clone)]
#[allow(dead_code)]
pub(crate) struct Diagnostics {
    /// Singular values of the normalised design matrix over the largest, descending.
    pub design: Vec<f64>,
    /// Linearised standard error along the weakest direction of the normal matrix.
    pub weakest_std: f64,
    /// The algebraic fit the refinement started from (bias, matrix).
    pub algebraic: (Vector3<f64>, Matrix3<f64>),
    /// Iterations of the refinement (0 without it).
    pub iterations: usize,
}

pub(crate) fn fit_with_diagnostics(
    samples: &[Vector3<f64>],
    expected_magnitude: f64,
    options: &FitOptions,
    method: Method,
) -> Result<(EllipsoidFit, Diagnostics), FitError> {
    let f = expected_magnitude;
    if !(f.is_finite() && f > 0.0) {
        return Err(FitError::BadMagnitude { value: f });
    }
    if samples.len() < MIN_SAMPLES {
        return Err(FitError::TooFewSamples {
            found: samples.len(),
            needed: MIN_SAMPLES,
        });
    }
    check_finite(samples)?;
    if let Some(limit) = options.saturation {
        check_saturation(samples, limit)?;
    }
    check_axes_vary(samples)?;
    let (spread, normal_of_plane) = principal_spread(samples);
    if spread[2] <= PLANE_TOLERANCE * spread[0] {
        return Err(FitError::OnePlane {
            normal: normal_of_plane.into(),
            spread: spread[2] / spread[0],
        });
    }

    // Centre and scale the readings so that the design matrix is well scaled (raw values in tesla
    // are ~5e-5, their squares ~2.5e-9).
    let n = samples.len();
    let centre = samples.iter().sum::<Vector3<f64>>() / n as f64;
    let scale = (samples
        .iter()
        .map(|s| (s - centre).norm_squared())
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let unit: Vec<Vector3<f64>> = samples.iter().map(|s| (s - centre) / scale).collect();

    // Design rows with the linear columns first: [2x, 2y, 2z, 1, x^2, y^2, z^2, 2yz, 2xz, 2xy].
    // Its R factor holds everything the fit needs, without squaring the condition number.
    let design = DMatrix::from_fn(n, 10, |i, j| {
        let u = &unit[i];
        match j {
            0..=2 => 2.0 * u[j],
            3 => 1.0,
            4..=6 => u[j - 4] * u[j - 4],
            7 => 2.0 * u.y * u.z,
            8 => 2.0 * u.x * u.z,
            _ => 2.0 * u.x * u.y,
        }
    });
    let r = design.qr().r();
    let svd = r.clone().svd(false, true);
    let mut singular: Vec<f64> = svd.singular_values.iter().copied().collect();
    singular.sort_by(|a, b| b.total_cmp(a));
    let near_plane = spread[2] < 0.05 * spread[0];
    let plane_hint = || {
        if near_plane {
            format!(
                " (the readings lie close to one plane, normal [{:.3}, {:.3}, {:.3}], spread \
                 across it {:.1e} of the spread along it)",
                normal_of_plane.x,
                normal_of_plane.y,
                normal_of_plane.z,
                spread[2] / spread[0]
            )
        } else {
            String::new()
        }
    };
    if singular[8] <= DESIGN_RANK_TOLERANCE * singular[0] {
        return Err(FitError::Degenerate {
            detail: format!(
                "the readings satisfy more than one quadric equation (they lie on a plane, a \
                 conic or a line; second-smallest singular value of the design {:.1e} of the \
                 largest){}",
                singular[8] / singular[0],
                plane_hint()
            ),
        });
    }

    let residual = |m: &Matrix3<f64>, b: &Vector3<f64>| {
        (samples
            .iter()
            .map(|s| ((m * (s - b)).norm() - f).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt()
    };
    // Back to raw units: u = (x - centre) / scale.
    let to_raw = |(bias_unit, matrix_unit): (Vector3<f64>, Matrix3<f64>)| {
        let bias = centre + bias_unit * scale;
        let matrix = matrix_unit * (f / scale);
        let rms = residual(&matrix, &bias);
        (bias, matrix, rms)
    };
    // Li & Griffiths' k = 4 fit, and the unconstrained algebraic fit (the design's smallest
    // singular vector) for ellipsoids flatter than the k = 4 constraint allows (axes differing by
    // more than a factor 2, two long and one short), which the k = 4 fit cannot represent.
    let constrained = li_griffiths(&r)
        .and_then(|q| calibration_of(&q))
        .map(to_raw);
    let plain = svd.v_t.as_ref().and_then(|v_t| {
        let smallest = (0..svd.singular_values.len())
            .min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]))?;
        let w = v_t.row(smallest);
        let quadric = [w[4], w[5], w[6], w[7], w[8], w[9], w[0], w[1], w[2], w[3]];
        calibration_of(&quadric).ok().map(to_raw)
    });
    let mut warnings = Vec::new();
    let (bias, matrix, residual_after) = match (constrained, plain) {
        // (Not on rounding-level residuals: on noise-free data both fits are exact.)
        (Ok(k4), Some(plain)) if plain.2 < PLAIN_FIT_GAIN * k4.2 && k4.2 > 1e-9 * f => {
            warnings.push(format!(
                "the ellipsoid is flatter than the k = 4 constraint of Li & Griffiths allows: used \
                 the unconstrained algebraic fit (RMS residual {:.2e} T against {:.2e} T)",
                plain.2, k4.2
            ));
            plain
        }
        (Ok(k4), _) => k4,
        (Err(_), Some(plain)) => {
            warnings.push(
                "the k = 4 fit of Li & Griffiths gave no ellipsoid: used the unconstrained \
                 algebraic fit"
                    .to_string(),
            );
            plain
        }
        (Err(FitError::Degenerate { detail }), None) => {
            return Err(FitError::Degenerate {
                detail: format!("{detail}{}", plane_hint()),
            })
        }
        (Err(error), None) if near_plane => {
            return Err(FitError::Degenerate {
                detail: format!("{error}{}", plane_hint()),
            })
        }
        (Err(error), None) => return Err(error),
    };
    let algebraic = (bias, matrix);
    let (bias, matrix, residual_after, iterations) = match method {
        Method::Algebraic => (bias, matrix, residual_after, 0),
        Method::Geometric => {
            let refined = refine(samples, f, &bias, &matrix);
            if !refined.converged {
                warnings.push(format!(
                    "the geometric refinement of the fit did not converge in {} iterations (its \
                     last estimate, no worse than the algebraic fit, is used)",
                    refined.iterations
                ));
            }
            let rms = residual(&refined.matrix, &refined.bias);
            (refined.bias, refined.matrix, rms, refined.iterations)
        }
    };
    let residual_before = residual(&Matrix3::identity(), &Vector3::zeros());

    // Coverage: the normal matrix of the 9 calibration parameters at the solution.
    let normal = normal_matrix(samples, &bias, &matrix, f);
    let eigen = SymmetricEigen::new(normal);
    let mut order: Vec<usize> = (0..9).collect();
    order.sort_by(|&a, &b| eigen.eigenvalues[a].total_cmp(&eigen.eigenvalues[b]));
    let largest = eigen.eigenvalues[order[8]];
    let smallest = eigen.eigenvalues[order[0]].max(0.0);
    let condition = if smallest > 0.0 {
        largest / smallest
    } else {
        f64::INFINITY
    };
    // Linearised standard error of the parameters along each eigenvector, from the residual with
    // 9 degrees of freedom removed.
    let sigma = residual_after * (n as f64 / (n - 9) as f64).sqrt();
    let std_along = |value: f64| sigma / (f * (n as f64 * value.max(f64::MIN_POSITIVE)).sqrt());
    let weakest_std = std_along(smallest);

    let weak_directions = |keep: &dyn Fn(f64) -> bool| -> Vec<String> {
        order
            .iter()
            .filter(|&&k| keep(eigen.eigenvalues[k]))
            .map(|&k| describe_direction(&eigen.eigenvectors.column(k).into_owned()))
            .collect()
    };
    if condition >= DEGENERATE_CONDITION {
        let names = weak_directions(&|value| value * DEGENERATE_CONDITION <= largest);
        return Err(FitError::Degenerate {
            detail: format!(
                "condition number {condition:.1e}; undetermined: {}{}",
                names.join("; "),
                plane_hint()
            ),
        });
    }
    if weakest_std >= UNDETERMINED_STD {
        let names = weak_directions(&|value| std_along(value) >= UNDETERMINED_STD);
        let scatter = if residual_after > LARGE_RESIDUAL * f {
            format!(
                " (the corrected magnitudes scatter by {:.1} % of F: is a magnet or iron \
                 disturbing the readings?)",
                100.0 * residual_after / f
            )
        } else {
            String::new()
        };
        return Err(FitError::Degenerate {
            detail: format!(
                "with a residual of {residual_after:.2e} T the weakest combination is uncertain \
                 to {:.1} % (1 sigma, linearised; condition number {condition:.0}); \
                 undetermined: {}{}{scatter}",
                100.0 * weakest_std,
                names.join("; "),
                plane_hint()
            ),
        });
    }

    if n < RECOMMENDED_SAMPLES {
        warnings.push(format!(
            "only {n} samples; {RECOMMENDED_SAMPLES} or more spread over all orientations are \
             recommended"
        ));
    }
    if condition > WEAK_CONDITION || weakest_std > WEAK_STD {
        let names = weak_directions(&|value| {
            value * WEAK_CONDITION < largest || std_along(value) > WEAK_STD
        });
        let algebraic_note = match method {
            Method::Algebraic => ", and more for the algebraic fit",
            Method::Geometric => "",
        };
        warnings.push(format!(
            "weak coverage of orientations (condition number {condition:.0}, 2.5 is ideal; the \
             weakest combination uncertain to {:.2} %, 1 sigma, linearised{algebraic_note}): \
             poorly determined: {}",
            100.0 * weakest_std,
            names.join("; ")
        ));
    }
    if residual_after > LARGE_RESIDUAL * f {
        warnings.push(format!(
            "the corrected magnitudes scatter by {:.1} % of F (RMS {residual_after:.2e} T): the \
             readings are not on one ellipsoid (noise, a moving magnet or iron nearby, or a \
             field that changed during the rotation)",
            100.0 * residual_after / f
        ));
    }
    let gains = SymmetricEigen::new(matrix).eigenvalues;
    let ratio = gains.max() / gains.min();
    if ratio > 2.0 {
        warnings.push(format!(
            "the sensor's gains differ by a factor {ratio:.2}, which is unusual: check its range \
             setting and for iron fixed next to it"
        ));
    }

    let fit = EllipsoidFit {
        bias,
        matrix,
        expected_magnitude: f,
        residual_before,
        residual_after,
        condition,
        samples: n,
        warnings,
    };
    let diagnostics = Diagnostics {
        design: singular.iter().map(|s| s / singular[0]).collect(),
        weakest_std,
        algebraic,
        iterations,
    };
    Ok((fit, diagnostics))
}

/// Refuses an axis whose readings do not vary.
fn check_axes_vary(samples: &[Vector3<f64>]) -> Result<(), FitError> {
    let bounds = |k: usize| {
        samples
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                (lo.min(s[k]), hi.max(s[k]))
            })
    };
    let bounds = [bounds(0), bounds(1), bounds(2)];
    let span = |k: usize| bounds[k].1 - bounds[k].0;
    let widest = (0..3).map(span).fold(0.0, f64::max);
    match (0..3).find(|&k| span(k) <= CONSTANT_AXIS_TOLERANCE * widest) {
        Some(axis) => Err(FitError::AxisConstant {
            axis: AXES[axis],
            low: bounds[axis].0,
            span: span(axis),
            widest,
        }),
        None => Ok(()),
    }
}

/// Principal standard deviations of the readings (descending) and the direction of the smallest.
fn principal_spread(samples: &[Vector3<f64>]) -> ([f64; 3], Vector3<f64>) {
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<Vector3<f64>>() / n;
    let covariance = samples
        .iter()
        .map(|s| (s - mean) * (s - mean).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    let eigen = SymmetricEigen::new(covariance);
    let mut order = [0, 1, 2];
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let spread = order.map(|k| eigen.eigenvalues[k].max(0.0).sqrt());
    let normal = eigen.eigenvectors.column(order[2]).into_owned();
    (spread, normal)
}

/// The quadric `[a, b, c, f, g, h, p, q, r, d]` (design order [x^2, y^2, z^2, 2yz, 2xz, 2xy, 2x,
/// 2y, 2z, 1]) of Li & Griffiths' ellipsoid-specific fit, from the R factor of the design matrix
/// with the linear columns first.
fn li_griffiths(r: &DMatrix<f64>) -> Result<[f64; 10], FitError> {
    // D = Q R with R = [[Ra, Rb], [0, Rc]] (linear block 4, quadratic block 6). With S = D^T D
    // split 6/4 (S11 quadratic, S22 linear), S11 - S12 S22^-1 S21 = Rc^T Rc and
    // S22^-1 S21 = Ra^-1 Rb.
    let ra = r.view((0, 0), (4, 4)).into_owned();
    let rb = r.view((0, 4), (4, 6)).into_owned();
    let rc: Matrix6<f64> = r.fixed_view::<6, 6>(4, 4).into_owned();
    let schur = rc.transpose() * rc;

    // The constraint k J - I^2 as the quadratic form v1^T C1 v1. v1 = [a b c f g h] holds the
    // coefficients of the design columns [x^2 y^2 z^2 2yz 2xz 2xy], which are the paper's own (its
    // quadric has 2f yz, 2g xz, 2h xy), so I = a + b + c and J = ab + bc + ca - f^2 - g^2 - h^2
    // (the sum of M's principal 2 x 2 minors) give k J - I^2 = -(a^2 + b^2 + c^2)
    // + (k - 2)(ab + bc + ca) - k (f^2 + g^2 + h^2): -1 and k/2 - 1 in the diagonal block, -k on the
    // cross terms' diagonal. (With columns yz, xz, xy the coefficients would be 2f, 2g, 2h and
    // that entry -k/4.) I and J are invariants of M, so the fit turns with the sensor frame.
    let mut c1 = Matrix6::zeros();
    for i in 0..3 {
        for j in 0..3 {
            c1[(i, j)] = if i == j { -1.0 } else { K / 2.0 - 1.0 };
        }
        c1[(i + 3, i + 3)] = -K;
    }
    let c1_inv = c1
        .try_inverse()
        .expect("the k = 4 constraint matrix is invertible");

    // The generalised eigenproblem (S11 - S12 S22^-1 S21) v1 = lambda C1 v1 has exactly one
    // non-negative eigenvalue (C1 has one positive eigenvalue and the Schur complement is positive
    // semi-definite); it is the largest eigenvalue of C1^-1 Rc^T Rc, which has the eigenvalues of
    // the symmetric Rc C1^-1 Rc^T. Its eigenvector is the null vector of the symmetric
    // S11 - S12 S22^-1 S21 - lambda C1; taking it that way stays exact on noise-free data, where
    // lambda is 0 and the Schur complement singular.
    let pencil = rc * c1_inv * rc.transpose();
    let pencil = (pencil + pencil.transpose()) * 0.5;
    let lambda = SymmetricEigen::new(pencil).eigenvalues.max();
    let shifted = schur - c1 * lambda;
    let shifted = (shifted + shifted.transpose()) * 0.5;
    let eigen = SymmetricEigen::new(shifted);
    let nearest = (0..6)
        .min_by(|&a, &b| {
            eigen.eigenvalues[a]
                .abs()
                .total_cmp(&eigen.eigenvalues[b].abs())
        })
        .unwrap_or(0);
    let mut v1: Vector6<f64> = eigen.eigenvectors.column(nearest).into_owned();
    if v1[0] + v1[1] + v1[2] < 0.0 {
        v1 = -v1;
    }
    let constraint = (v1.transpose() * c1 * v1)[0];
    if !(constraint.is_finite() && constraint > 0.0) {
        return Err(FitError::NotEllipsoid {
            detail: format!(
                "4J - I^2 = {constraint:.2e} is not positive (no ellipsoid-type solution of the \
                 k = 4 problem)"
            ),
        });
    }
    let rhs = -(rb * v1);
    let v2 = ra
        .solve_upper_triangular(&rhs)
        .ok_or_else(|| FitError::Degenerate {
            detail: "the linear terms are not determined (the readings lie on one plane)".into(),
        })?;
    let mut quadric = [0.0; 10];
    quadric[..6].copy_from_slice(v1.as_slice());
    quadric[6..].copy_from_slice(v2.as_slice());
    Ok(quadric)
}

/// Bias and correction (for a unit sphere) of the quadric `x^T M x + 2 n^T x + d = 0`.
fn calibration_of(q: &[f64; 10]) -> Result<(Vector3<f64>, Matrix3<f64>), FitError> {
    // The quadric's overall sign is arbitrary: take the one with a positive trace of M.
    let sign = if q[0] + q[1] + q[2] < 0.0 { -1.0 } else { 1.0 };
    let [a, b, c, f, g, h, p, qq, r, d] = q.map(|v| v * sign);
    let m = Matrix3::new(a, h, g, h, b, f, g, f, c);
    let n = Vector3::new(p, qq, r);
    let eigen = SymmetricEigen::new(m);
    let (lo, hi) = (eigen.eigenvalues.min(), eigen.eigenvalues.max());
    if !(lo.is_finite() && lo > 1e-12 * hi.abs()) {
        return Err(FitError::NotEllipsoid {
            detail: format!(
                "M (and so M^-1) is not positive definite: eigenvalues {:.3e}, {:.3e}, {:.3e}",
                eigen.eigenvalues[0], eigen.eigenvalues[1], eigen.eigenvalues[2]
            ),
        });
    }
    let m_inv = eigen.eigenvectors
        * Matrix3::from_diagonal(&eigen.eigenvalues.map(|v| 1.0 / v))
        * eigen.eigenvectors.transpose();
    let bias = -(m_inv * n);
    let kappa = n.dot(&(m_inv * n)) - d;
    if !(kappa.is_finite() && kappa > 0.0) {
        return Err(FitError::NotReal {
            detail: format!(
                "n^T M^-1 n - d = {kappa:.3e} is not positive (the quadric has no real points)"
            ),
        });
    }
    let root = eigen.eigenvectors
        * Matrix3::from_diagonal(&eigen.eigenvalues.map(f64::sqrt))
        * eigen.eigenvectors.transpose();
    let root = (root + root.transpose()) * 0.5;
    Ok((bias, root / kappa.sqrt()))
}

/// `J^T J / (n F^2)` for the residuals `|v'| - F` of the perturbed calibration
/// `v' = (I + S) A (raw - b - A^-1 F e)` and the parameters ([`PARAMETERS`]) `e` and the six
/// entries of the symmetric `S`, at `S = 0, e = 0`. With `v = A (raw - b) = |v| u`:
/// `dr/de = -F u`, `dr/dS_kk = |v| u_k^2`, `dr/dS_kl = 2 |v| u_k u_l`. It depends only on the
/// corrected directions `u`, not on the distortion.
fn normal_matrix(
    samples: &[Vector3<f64>],
    bias: &Vector3<f64>,
    matrix: &Matrix3<f64>,
    f: f64,
) -> Matrix9 {
    let mut normal = Matrix9::zeros();
    for s in samples {
        let v = matrix * (s - bias);
        let length = v.norm();
        let u = v / length;
        let g = length / f;
        let row = Vector9::from_column_slice(&[
            -u.x,
            -u.y,
            -u.z,
            g * u.x * u.x,
            g * u.y * u.y,
            g * u.z * u.z,
            2.0 * g * u.y * u.z,
            2.0 * g * u.x * u.z,
            2.0 * g * u.x * u.y,
        ]);
        normal += row * row.transpose();
    }
    normal / samples.len() as f64
}

/// A combination of parameters by its main terms, e.g. "0.71 bias z - 0.70 gain A_zz".
fn describe_direction(v: &Vector9) -> String {
    let mut terms: Vec<(usize, f64)> = v.iter().copied().enumerate().collect();
    terms.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
    let sign = if terms[0].1 < 0.0 { -1.0 } else { 1.0 };
    let mut text = String::new();
    for (k, (index, value)) in terms
        .iter()
        .filter(|(_, value)| value.abs() >= 0.3)
        .enumerate()
    {
        let value = value * sign;
        if k > 0 {
            text.push_str(if value < 0.0 { " - " } else { " + " });
        } else if value < 0.0 {
            text.push('-');
        }
        text.push_str(&format!("{:.2} {}", value.abs(), PARAMETERS[*index]));
    }
    text
}
