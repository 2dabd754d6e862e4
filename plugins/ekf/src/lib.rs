//! Estimator `ekf`: the extended Kalman filter. The measurement is linearised at the prediction
//! (the pose problem's whitened Jacobian, chained into the error state) and the update is taken
//! in information form, which inverts N x N matrices rather than the M x M innovation covariance
//! (M = 3 per sensor exceeds N for every layout a rig can determine):
//! P+ = (P^-1 + H^T H)^-1, delta = P+ H^T nu, and by the matrix inversion lemma
//! nu^T S^-1 nu = nu^T nu - (H^T nu)^T delta, S = H P H^T + I (Simon 2006, Sec. 6.2).

#![warn(missing_docs)]

use magtrack_core::linalg::{cholesky_in_place, cholesky_inverse};
use magtrack_kalman::{Observation, Update};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

magtrack_kalman::filter_plugin!(Ekf, "ekf", EkfUpdate, "extended Kalman filter: error state on the sphere, update linearised at the prediction, innovation gate, re-acquisition");

/// The EKF's update and its buffers (sized for N states and up to M residuals).
pub struct EkfUpdate {
    r: Vec<f64>,
    h: Vec<f64>,
    information: Vec<f64>,
    prior_inverse: Vec<f64>,
    gradient: Vec<f64>,
}

impl EkfUpdate {
    /// An update with buffers for `n` error states and up to `m` whitened residuals.
    pub fn new(n: usize, m: usize) -> EkfUpdate {
        EkfUpdate {
            r: vec![0.0; m],
            h: vec![0.0; m * n],
            information: vec![0.0; n * n],
            prior_inverse: vec![0.0; n * n],
            gradient: vec![0.0; n],
        }
    }
}

impl Update for EkfUpdate {
    fn update(
        &mut self,
        observation: &mut dyn Observation,
        prior: &[f64],
        delta: &mut [f64],
        posterior: &mut [f64],
    ) -> Option<f64> {
        let (n, m) = (observation.dim(), observation.residual_count());
        let (r, h) = (&mut self.r[..m], &mut self.h[..m * n]);
        if !observation.jacobian(r, h) {
            return None;
        }
        // P^-1.
        let a = &mut self.information[..n * n];
        a.copy_from_slice(&prior[..n * n]);
        if !cholesky_in_place(a, n) {
            return None;
        }
        cholesky_inverse(a, n, &mut self.prior_inverse[..n * n]);
        // P^-1 + H^T H, and H^T nu (nu = -r: the residual is prediction minus reading).
        let g = &mut self.gradient[..n];
        g.fill(0.0);
        a.copy_from_slice(&self.prior_inverse[..n * n]);
        // One residual row at a time: contiguous, the lower triangle only.
        for (row, rk) in h.chunks_exact(n).zip(r.iter()) {
            for i in 0..n {
                let hi = row[i];
                g[i] -= hi * rk;
                let lower = &mut a[i * n..i * n + i + 1];
                for (value, hj) in lower.iter_mut().zip(&row[..=i]) {
                    *value += hi * hj;
                }
            }
        }
        for i in 0..n {
            for j in 0..i {
                a[j * n + i] = a[i * n + j];
            }
        }
        if !cholesky_in_place(a, n) {
            return None;
        }
        cholesky_inverse(a, n, &mut posterior[..n * n]);
        for i in 0..n {
            delta[i] = (0..n).map(|j| posterior[i * n + j] * g[j]).sum();
        }
        let nu_nu: f64 = r.iter().map(|v| v * v).sum();
        let explained: f64 = g.iter().zip(delta.iter()).map(|(g, d)| g * d).sum();
        Some(nu_nu - explained)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_a_linear_gaussian_case_the_ekf_is_the_closed_form_kalman_filter() {
        let mut update = EkfUpdate::new(5, 3);
        let (mean, covariance, chi) =
            magtrack_kalman::linear::compare_with_closed_form(&mut update, 200);
        assert!(
            mean < 1e-9 && covariance < 1e-9 && chi < 1e-9,
            "{mean:e} {covariance:e} {chi:e}"
        );
    }
}
