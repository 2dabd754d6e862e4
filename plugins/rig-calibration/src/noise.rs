//! The noise of averaged, background-subtracted peg-board readings.
//!
//! A row of the peg board is, per sensor and axis, the mean of n_p quantised samples with the
//! magnet at a position minus the mean of n_b quantised samples with the magnet away. Its error
//! has two parts:
//!
//! * the position's own mean error, independent from position to position;
//! * the background mean's error, one value per sensor and axis, the same in every row of that
//!   sensor: a common error, not an independent one.
//!
//! Each mean's error is white noise sigma_w plus what quantisation with step q leaves after
//! averaging (see [`quantised_mean_variance`]): averaging shrinks white noise as 1 / n but not the
//! quantisation error of a constant field, which is deterministic unless the white noise dithers
//! it.
//!
//! Neglected: noise that is not white (drift between the background window and a position, 1/f
//! noise), correlation between the quantisation errors of different positions (each position's
//! field is taken to fall at an unrelated point of the quantisation step: true when the field
//! changes by more than q between positions), and the calibration's scale factors acting on the
//! noise (the weights are fixed at the sensor's units; scales within a few per cent of 1 change
//! each sigma by as much).

use magtrack_core::NoiseModel;

/// Per sensor: the 1-sigma, per axis, of its averaged, background-subtracted readings, in two
/// parts (T).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReadingNoise {
    /// The part of a row's error independent from position to position: the position's mean.
    pub position: f64,
    /// The part common to every row of the sensor: the subtracted background mean's error.
    pub background: f64,
}

impl ReadingNoise {
    /// Independent errors of `sigma` (T) per reading, nothing common: readings whose background
    /// is known exactly, or a sigma that already accounts for everything.
    pub fn independent(sigma: f64) -> Self {
        ReadingNoise {
            position: sigma,
            background: 0.0,
        }
    }

    /// The seed study's procedure: each row the mean of `position_samples` readings of a sensor
    /// with noise `noise`, minus the mean of `background_samples` readings taken with the magnet
    /// away (each at least 1).
    pub fn averaged(
        noise: &NoiseModel,
        position_samples: usize,
        background_samples: usize,
    ) -> Self {
        let sd = |n: usize| quantised_mean_variance(noise.white, noise.resolution, n).sqrt();
        ReadingNoise {
            position: sd(position_samples),
            background: sd(background_samples),
        }
    }

    /// The 1-sigma of one row alone (both parts): what an independent-error model would use.
    pub fn total(&self) -> f64 {
        self.position.hypot(self.background)
    }

    /// The whitening of `rows` rows of one sensor and axis, whose covariance is
    /// C = position^2 I + background^2 1 1^T: C^(-1/2) = (I - gamma 1 1^T / rows) / position with
    /// gamma = 1 - 1 / sqrt(1 + rows background^2 / position^2) (C has eigenvalue
    /// position^2 + rows background^2 along 1 and position^2 across it). Returns (1 / position,
    /// gamma): residuals are whitened by subtracting gamma times their mean over the rows and
    /// dividing by `position`.
    pub fn whitening(&self, rows: usize) -> (f64, f64) {
        let ratio = self.background / self.position;
        let gamma = 1.0 - 1.0 / (1.0 + rows as f64 * ratio * ratio).sqrt();
        (1.0 / self.position, gamma)
    }
}

/// The fraction G(r) of q^2 / 12 that the mean of quantised readings of a constant keeps however
/// many readings are averaged, r = sigma_w / q: the mean of the squared quantisation bias
/// E[Q(x + w)] - x over a uniformly distributed sub-step part of x.
///
/// The bias of a quantiser with Gaussian noise is the sawtooth's Fourier series damped by the
/// noise's characteristic function, sum_k (-1)^(k+1) q / (pi k) exp(-2 pi^2 k^2 r^2)
/// sin(2 pi k x / q), so its mean square is
///
/// ```text
/// G(r) = (6 / pi^2) sum_{k >= 1} exp(-4 pi^2 k^2 r^2) / k^2,
/// ```
///
/// 1 without noise (the rounding error of a constant is itself constant) and e^(-4 pi^2 r^2)
/// 6 / pi^2 for r >~ 0.3 (dithered: 0.008 at r = 1/3, 3e-5 at r = 1/2). For r < 0.1 Poisson
/// summation gives G = 1 - 12 r / sqrt(pi) + 12 r^2 to within terms of order exp(-1 / (4 r^2)),
/// which is used there since the series needs ~1 / r terms.
pub fn quantisation_floor(ratio: f64) -> f64 {
    let r = ratio.abs();
    if r < 0.1 {
        return 1.0 - 12.0 * r / std::f64::consts::PI.sqrt() + 12.0 * r * r;
    }
    let a = 4.0 * std::f64::consts::PI.powi(2) * r * r;
    // exp(-a k^2) < 1e-17 beyond k = 1 / r: a k^2 >= 4 pi^2 = 39.
    let terms = (1.0 / r).ceil() as usize + 1;
    let sum: f64 = (1..=terms)
        .map(|k| {
            let k = k as f64;
            (-a * k * k).exp() / (k * k)
        })
        .sum();
    6.0 / std::f64::consts::PI.powi(2) * sum
}

/// Variance (T^2) of the mean of `samples` readings of a constant field with white noise `white`
/// (1 sigma, T) quantised with step `resolution` (T), over a field whose sub-step part is
/// uniformly distributed:
///
/// ```text
/// sigma_w^2 / n + (q^2 / 12) (G + (1 - G) / n),   G = quantisation_floor(sigma_w / q).
/// ```
///
/// A single reading's error, white noise plus rounding, has variance sigma_w^2 + q^2 / 12 (the
/// rounding error of x + w is uniform and independent of w when x's sub-step part is); of that,
/// the bias part G q^2 / 12 is the same in every reading of the constant and survives averaging,
/// the rest is independent from reading to reading and falls as 1 / n.
pub fn quantised_mean_variance(white: f64, resolution: f64, samples: usize) -> f64 {
    let n = samples.max(1) as f64;
    let white_part = white * white / n;
    if resolution <= 0.0 {
        return white_part;
    }
    let g = quantisation_floor(white / resolution);
    white_part + resolution * resolution / 12.0 * (g + (1.0 - g) / n)
}
