//! The filter's Gaussian on row-major slices, allocation-free: the prediction under a
//! [`ProcessModel`], and the seam a measurement update fills ([`Update`] over an
//! [`Observation`]). Measurements are whitened (residuals divided by their sigma), so the
//! measurement noise is the identity.

/// A measurement of the error state delta about the prior mean: whitened residuals
/// r(delta) = (h(x (+) delta) - z) / sigma, with (+) the retraction (plain addition, except on
/// the sphere, where the chart's tangent coordinates move the axis).
pub trait Observation {
    /// The error state's dimension N.
    fn dim(&self) -> usize;
    /// The number of residuals M.
    fn residual_count(&self) -> usize;
    /// Residuals at `delta` into `r`; false when not finite or outside the model's domain.
    fn residuals(&mut self, delta: &[f64], r: &mut [f64]) -> bool;
    /// Residuals at delta = 0 into `r` and their Jacobian dr/d delta (M x N, row-major) into `h`.
    fn jacobian(&mut self, r: &mut [f64], h: &mut [f64]) -> bool;
    /// Whether the residuals depend on error state `i` at all (a velocity does not: only the
    /// prediction moves it). False lets an update skip work that cannot change its result.
    fn observes(&self, i: usize) -> bool {
        let _ = i;
        true
    }
}

/// One measurement update: what a filter plugin supplies.
pub trait Update: Send {
    /// From the prior covariance `prior` (N x N) and `observation` about the prior mean, writes
    /// the correction of the error state into `delta` and the posterior covariance into
    /// `posterior`, and returns the innovation's chi-square nu^T S^-1 nu (M degrees of
    /// freedom); None when it failed numerically. Allocates nothing.
    fn update(
        &mut self,
        observation: &mut dyn Observation,
        prior: &[f64],
        delta: &mut [f64],
        posterior: &mut [f64],
    ) -> Option<f64>;
}

/// How the error state's covariance grows between frames: F P F^T + Q, with F the identity but
/// dt at (position, velocity) pairs.
#[derive(Debug, Clone, Default)]
pub struct ProcessModel {
    /// (position index, velocity index, acceleration density^2): one per axis with a velocity.
    pub velocities: Vec<(usize, usize, f64)>,
    /// (index, random-walk density^2): every other state.
    pub walks: Vec<(usize, f64)>,
}

impl ProcessModel {
    /// P <- F P F^T + Q for a step of `dt` s (P is N x N, row-major).
    ///
    /// Nearly constant velocity (Bar-Shalom, Li & Kirubarajan 2001, Eq. 6.2.2-12): per axis
    /// F = [1 dt; 0 1], Q = q^2 [dt^3/3 dt^2/2; dt^2/2 dt]; a random walk: Q = q^2 dt.
    pub fn predict(&self, p: &mut [f64], n: usize, dt: f64) {
        for &(i, j, _) in &self.velocities {
            // Rows, then columns: position += dt velocity.
            for c in 0..n {
                p[i * n + c] += dt * p[j * n + c];
            }
            for r in 0..n {
                p[r * n + i] += dt * p[r * n + j];
            }
        }
        for &(i, j, q) in &self.velocities {
            p[i * n + i] += q * dt * dt * dt / 3.0;
            p[i * n + j] += q * dt * dt / 2.0;
            p[j * n + i] += q * dt * dt / 2.0;
            p[j * n + j] += q * dt;
        }
        for &(i, q) in &self.walks {
            p[i * n + i] += q * dt;
        }
    }

    /// The mean's step: x <- F x.
    pub fn predict_mean(&self, x: &mut [f64], dt: f64) {
        for &(i, j, _) in &self.velocities {
            x[i] += dt * x[j];
        }
    }
}

/// Makes a square matrix exactly symmetric (the mean of it and its transpose).
pub fn symmetrise(p: &mut [f64], n: usize) {
    for i in 0..n {
        for j in 0..i {
            let mean = 0.5 * (p[i * n + j] + p[j * n + i]);
            p[i * n + j] = mean;
            p[j * n + i] = mean;
        }
    }
}
