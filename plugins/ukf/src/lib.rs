//! Estimator `ukf`: the unscented Kalman filter on the error state. 2N + 1 sigma points
//! delta = 0, +-sqrt(N + kappa) L e_i (P = L L^T, kappa = 1, weights kappa / (N + kappa) and
//! 1 / (2 (N + kappa))) go through the whitened pose problem (the axis moved along its chart);
//! their mean and spread give the innovation covariance S = P_yy + I and the cross covariance
//! P_xy, then K = P_xy S^-1, delta = K nu, P+ = P - K P_xy^T (Julier & Uhlmann 1997; Simon 2006,
//! Sec. 14.3).

use magtrack_core::catalog::{PluginInfo, PluginKind};
use magtrack_core::linalg::{cholesky_in_place, cholesky_solve};
use magtrack_core::{Invalid, Rig};
use magtrack_kalman::{KalmanConfig, KalmanFilter, Observation, Update};
use magtrack_tracker::{Estimator, EstimatorConfig, Tracker};
use serde::{Deserialize, Serialize};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// `[estimator] type = "ukf"`: the engine's keys ([`KalmanConfig`]).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Ukf(pub KalmanConfig);

#[typetag::serde(name = "ukf")]
impl EstimatorConfig for Ukf {
    fn validate(&self, rig: &Rig) -> Result<(), Invalid> {
        self.0.validate(rig)
    }

    fn build<'r>(&self, tracker: Tracker<'r>) -> Box<dyn Estimator + 'r> {
        let n = KalmanFilter::error_dim(tracker.layout(), self.0.motion);
        let m = 3 * tracker.sensors().len();
        Box::new(KalmanFilter::new(
            tracker,
            &self.0,
            Box::new(UkfUpdate::new(n, m)),
        ))
    }
}

inventory::submit! {
    PluginInfo {
        kind: PluginKind::Estimator,
        name: "ukf",
        summary: "unscented Kalman filter: error-state sigma points through the pose problem, innovation gate, re-acquisition",
        keys: magtrack_kalman::KEYS,
    }
}

/// The spread parameter kappa: the centre point's weight kappa / (N + kappa) stays positive.
const KAPPA: f64 = 1.0;

/// The UKF's update and its buffers (sized for N states and up to M residuals).
pub struct UkfUpdate {
    root: Vec<f64>,
    point: Vec<f64>,
    /// Residuals of the 2N + 1 sigma points, one row each.
    y: Vec<f64>,
    mean: Vec<f64>,
    s: Vec<f64>,
    /// P_xy (N x M).
    cross: Vec<f64>,
    row: Vec<f64>,
    gain: Vec<f64>,
}

impl UkfUpdate {
    pub fn new(n: usize, m: usize) -> UkfUpdate {
        UkfUpdate {
            root: vec![0.0; n * n],
            point: vec![0.0; n],
            y: vec![0.0; (2 * n + 1) * m],
            mean: vec![0.0; m],
            s: vec![0.0; m * m],
            cross: vec![0.0; n * m],
            row: vec![0.0; m],
            gain: vec![0.0; m],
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
        // L with L L^T = P (the factor keeps the reciprocal of its diagonal).
        let l = &mut self.root[..n * n];
        l.copy_from_slice(&prior[..n * n]);
        if !cholesky_in_place(l, n) {
            return None;
        }
        let lower = |l: &[f64], i: usize, j: usize| match i.cmp(&j) {
            std::cmp::Ordering::Greater => l[i * n + j],
            std::cmp::Ordering::Equal => 1.0 / l[i * n + i],
            std::cmp::Ordering::Less => 0.0,
        };
        let spread = (n as f64 + KAPPA).sqrt();
        let (w0, wi) = (KAPPA / (n as f64 + KAPPA), 0.5 / (n as f64 + KAPPA));
        // Sigma point 0 is the prediction; 1 + 2i and 2 + 2i are +- column i.
        self.point[..n].fill(0.0);
        if !observation.residuals(&self.point[..n], &mut self.y[..m]) {
            return None;
        }
        for i in 0..n {
            for (sign, slot) in [(1.0, 1 + 2 * i), (-1.0, 2 + 2 * i)] {
                for (j, p) in self.point[..n].iter_mut().enumerate() {
                    *p = sign * spread * lower(l, j, i);
                }
                if !observation.residuals(&self.point[..n], &mut self.y[slot * m..(slot + 1) * m]) {
                    return None;
                }
            }
        }
        let y = &mut self.y[..(2 * n + 1) * m];
        let mean = &mut self.mean[..m];
        for (k, value) in mean.iter_mut().enumerate() {
            *value = w0 * y[k] + wi * (1..=2 * n).map(|s| y[s * m + k]).sum::<f64>();
        }
        for s in 0..=2 * n {
            for k in 0..m {
                y[s * m + k] -= mean[k];
            }
        }
        // S = sum w (y - mean)(y - mean)^T + I.
        let s = &mut self.s[..m * m];
        for a in 0..m {
            for b in 0..=a {
                let spread_ab = w0 * y[a] * y[b]
                    + wi * (1..=2 * n)
                        .map(|p| y[p * m + a] * y[p * m + b])
                        .sum::<f64>();
                s[a * m + b] = spread_ab + if a == b { 1.0 } else { 0.0 };
                s[b * m + a] = s[a * m + b];
            }
        }
        // P_xy = sum w delta_s (y_s - mean)^T: the points are +- spread L e_i.
        let cross = &mut self.cross[..n * m];
        for i in 0..n {
            for k in 0..m {
                cross[i * m + k] = wi
                    * spread
                    * (0..n)
                        .map(|c| lower(l, i, c) * (y[(1 + 2 * c) * m + k] - y[(2 + 2 * c) * m + k]))
                        .sum::<f64>();
            }
        }
        if !cholesky_in_place(s, m) {
            return None;
        }
        // nu = -mean; chi-square nu^T S^-1 nu.
        let row = &mut self.row[..m];
        for (r, v) in row.iter_mut().zip(mean.iter()) {
            *r = -v;
        }
        cholesky_solve(s, m, row);
        let chi: f64 = row.iter().zip(mean.iter()).map(|(a, b)| -a * b).sum();
        // delta = P_xy S^-1 nu, and P+ = P - K P_xy^T with K's row i = S^-1 P_xy's row i (S is
        // symmetric).
        for i in 0..n {
            delta[i] = (0..m).map(|k| cross[i * m + k] * row[k]).sum();
        }
        posterior[..n * n].copy_from_slice(&prior[..n * n]);
        let gain = &mut self.gain[..m];
        for i in 0..n {
            gain.copy_from_slice(&cross[i * m..(i + 1) * m]);
            cholesky_solve(s, m, gain);
            for j in 0..n {
                posterior[i * n + j] -= (0..m).map(|k| gain[k] * cross[j * m + k]).sum::<f64>();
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
