//! Estimator `ukf`: the unscented Kalman filter on the error state. 2N + 1 sigma points
//! delta = 0, +-sqrt(N + kappa) L e_i (P = L L^T, kappa = 1, weights kappa / (N + kappa) and
//! 1 / (2 (N + kappa))) go through the whitened pose problem (the axis moved along its chart);
//! their mean and spread give the innovation covariance S = P_yy + I and the cross covariance
//! P_xy, then K = P_xy S^-1, delta = K nu, P+ = P - K P_xy^T (Julier & Uhlmann 1997; Simon 2006,
//! Sec. 14.3). The states the measurement does not see (velocities) are factored last, so the
//! sigma points along their columns move only them and share the prediction's residuals: they
//! are weighted, not evaluated. The gain is computed through S's Cholesky factor C: W = C^-1 P_xy^T, u = C^-1 nu,
//! delta = W^T u, P+ = P - W^T W, nu^T S^-1 nu = |u|^2 (forward substitution only).

#![warn(missing_docs)]

use magtrack_core::linalg::cholesky_in_place;
use magtrack_kalman::{Observation, Update};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

magtrack_kalman::filter_plugin!(Ukf, "ukf", UkfUpdate, "unscented Kalman filter: error-state sigma points through the pose problem, innovation gate, re-acquisition");

/// Solves C X = B in place for a lower-triangular C as [`cholesky_in_place`] leaves it (the
/// reciprocal of its diagonal on the diagonal); B is `m` x `columns`, row-major.
fn forward_substitute(c: &[f64], m: usize, b: &mut [f64], columns: usize) {
    for i in 0..m {
        let (done, rest) = b.split_at_mut(i * columns);
        let row = &mut rest[..columns];
        for k in 0..i {
            let cik = c[i * m + k];
            let bk = &done[k * columns..(k + 1) * columns];
            for (r, v) in row.iter_mut().zip(bk) {
                *r -= cik * v;
            }
        }
        let recip = c[i * m + i];
        for r in row.iter_mut() {
            *r *= recip;
        }
    }
}

/// The spread parameter kappa: the centre point's weight kappa / (N + kappa) stays positive.
const KAPPA: f64 = 1.0;

/// The UKF's update and its buffers (sized for N states and up to M residuals).
pub struct UkfUpdate {
    root: Vec<f64>,
    /// The error states, those the measurement sees first.
    order: Vec<usize>,
    point: Vec<f64>,
    /// Residuals of the 2N + 1 sigma points, one row each.
    y: Vec<f64>,
    mean: Vec<f64>,
    s: Vec<f64>,
    /// P_xy^T (M x N), then C^-1 P_xy^T.
    cross: Vec<f64>,
    row: Vec<f64>,
}

impl UkfUpdate {
    /// An update with buffers for `n` error states and up to `m` whitened residuals.
    pub fn new(n: usize, m: usize) -> UkfUpdate {
        UkfUpdate {
            root: vec![0.0; n * n],
            order: vec![0; n],
            point: vec![0.0; n],
            y: vec![0.0; (2 * n + 1) * m],
            mean: vec![0.0; m],
            s: vec![0.0; m * m],
            cross: vec![0.0; n * m],
            row: vec![0.0; m],
        }
    }
}

impl Update for UkfUpdate {
    fn update(
        &mut self,
        observation: &mut dyn Observation,
        prior: &[f64],
        delta: &mut [f64],
        posterior: &mut [f64],
    ) -> Option<f64> {
        let (n, m) = (observation.dim(), observation.residual_count());
        // The states the measurement sees first, then those it does not (velocities): a sigma
        // point along a column of L past the seen ones moves only unseen states, so its
        // residuals are the prediction's, exactly, and need no evaluation.
        let order = &mut self.order[..n];
        let mut at = 0;
        for pass in [true, false] {
            for i in (0..n).filter(|&i| observation.observes(i) == pass) {
                order[at] = i;
                at += 1;
            }
        }
        let seen = (0..n).filter(|&i| observation.observes(i)).count();
        // L with L L^T = P in that order (the factor keeps the reciprocal of its diagonal).
        let l = &mut self.root[..n * n];
        for a in 0..n {
            for b in 0..n {
                l[a * n + b] = prior[order[a] * n + order[b]];
            }
        }
        if !cholesky_in_place(l, n) {
            return None;
        }
        let lower = |l: &[f64], i: usize, j: usize| match i.cmp(&j) {
            std::cmp::Ordering::Greater => l[i * n + j],
            std::cmp::Ordering::Equal => 1.0 / l[i * n + i],
            std::cmp::Ordering::Less => 0.0,
        };
        let spread = (n as f64 + KAPPA).sqrt();
        let wi = 0.5 / (n as f64 + KAPPA);
        // The centre's weight, with the 2 (n - seen) points whose residuals are its own.
        let w0 = KAPPA / (n as f64 + KAPPA) + 2.0 * (n - seen) as f64 * wi;
        // Sigma point 0 is the prediction; 1 + 2c and 2 + 2c are +- column c of L.
        self.point[..n].fill(0.0);
        if !observation.residuals(&self.point[..n], &mut self.y[..m]) {
            return None;
        }
        for c in 0..seen {
            for (sign, slot) in [(1.0, 1 + 2 * c), (-1.0, 2 + 2 * c)] {
                for (j, &i) in order.iter().enumerate() {
                    self.point[i] = sign * spread * lower(l, j, c);
                }
                if !observation.residuals(&self.point[..n], &mut self.y[slot * m..(slot + 1) * m]) {
                    return None;
                }
            }
        }
        let y = &mut self.y[..(2 * seen + 1) * m];
        let mean = &mut self.mean[..m];
        for (k, value) in mean.iter_mut().enumerate() {
            *value = w0 * y[k] + wi * (1..=2 * seen).map(|s| y[s * m + k]).sum::<f64>();
        }
        for point in y.chunks_exact_mut(m) {
            for (v, mu) in point.iter_mut().zip(mean.iter()) {
                *v -= mu;
            }
        }
        // S = sum w (y - mean)(y - mean)^T + I, lower triangle, one sigma point at a time.
        let s = &mut self.s[..m * m];
        s.fill(0.0);
        for (p, point) in y.chunks_exact(m).enumerate() {
            let w = if p == 0 { w0 } else { wi };
            for a in 0..m {
                let wa = w * point[a];
                let row = &mut s[a * m..a * m + a + 1];
                for (value, yb) in row.iter_mut().zip(&point[..=a]) {
                    *value += wa * yb;
                }
            }
        }
        for a in 0..m {
            s[a * m + a] += 1.0;
        }
        // P_xy = sum w delta_s (y_s - mean)^T: the points are +- spread L e_i, so
        // P_xy = wi spread L D^T with D's row c = y_(+c) - y_(-c); stored transposed (M x N).
        let cross = &mut self.cross[..m * n];
        cross.fill(0.0);
        for c in 0..seen {
            let (plus, minus) = (
                &y[(1 + 2 * c) * m..(2 + 2 * c) * m],
                &y[(2 + 2 * c) * m..(3 + 2 * c) * m],
            );
            for (j, &i) in order.iter().enumerate().skip(c) {
                let lic = wi * spread * lower(l, j, c);
                for k in 0..m {
                    cross[k * n + i] += lic * (plus[k] - minus[k]);
                }
            }
        }
        // S = C C^T (C lower): with W = C^-1 P_xy^T and u = C^-1 nu, the gain's products are
        // K nu = W^T u, K P_xy^T = W^T W, and nu^T S^-1 nu = |u|^2 (nu = -mean).
        if !cholesky_in_place(s, m) {
            return None;
        }
        let u = &mut self.row[..m];
        for (r, v) in u.iter_mut().zip(mean.iter()) {
            *r = -v;
        }
        forward_substitute(s, m, u, 1);
        forward_substitute(s, m, cross, n);
        let chi = u.iter().map(|v| v * v).sum();
        delta[..n].fill(0.0);
        posterior[..n * n].copy_from_slice(&prior[..n * n]);
        for k in 0..m {
            let w = &cross[k * n..(k + 1) * n];
            for i in 0..n {
                delta[i] += w[i] * u[k];
                let wi = w[i];
                for j in 0..=i {
                    posterior[i * n + j] -= wi * w[j];
                }
            }
        }
        for i in 0..n {
            for j in 0..i {
                posterior[j * n + i] = posterior[i * n + j];
            }
        }
        Some(chi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_a_linear_gaussian_case_the_ukf_is_the_closed_form_kalman_filter() {
        let mut update = UkfUpdate::new(5, 3);
        let (mean, covariance, chi) =
            magtrack_kalman::linear::compare_with_closed_form(&mut update, 200);
        assert!(
            mean < 1e-9 && covariance < 1e-9 && chi < 1e-9,
            "{mean:e} {covariance:e} {chi:e}"
        );
    }
}
