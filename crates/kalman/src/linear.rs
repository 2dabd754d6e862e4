//! A linear-Gaussian case, states observed directly, run through the engine with any [`Update`]
//! beside the closed-form Kalman filter (covariance form, nalgebra): what the filter plugins
//! test their update against.

use crate::gaussian::{symmetrise, Observation, ProcessModel, Update};
use nalgebra::{DMatrix, DVector};

/// z = H x + v, v ~ N(0, R), whitened with R = L L^T: r(delta) = L^-1 (H (x + delta) - z).
pub struct LinearObservation {
    /// H: which combination of the states each measurement sees (rows: measurements).
    pub h: DMatrix<f64>,
    /// z: the measurement.
    pub z: DVector<f64>,
    /// The predicted mean the correction `delta` is applied to.
    pub x: DVector<f64>,
    /// L^-1, R = L L^T.
    pub whiten: DMatrix<f64>,
}

impl Observation for LinearObservation {
    fn dim(&self) -> usize {
        self.h.ncols()
    }
    fn residual_count(&self) -> usize {
        self.h.nrows()
    }
    fn residuals(&mut self, delta: &[f64], r: &mut [f64]) -> bool {
        let at = &self.x + DVector::from_column_slice(delta);
        let residual = &self.whiten * (&self.h * at - &self.z);
        r[..residual.len()].copy_from_slice(residual.as_slice());
        true
    }
    fn observes(&self, i: usize) -> bool {
        self.h.column(i).iter().any(|v| *v != 0.0)
    }
    fn jacobian(&mut self, r: &mut [f64], h: &mut [f64]) -> bool {
        let zero = vec![0.0; self.dim()];
        self.residuals(&zero, r);
        let j = &self.whiten * &self.h;
        for row in 0..j.nrows() {
            for col in 0..j.ncols() {
                h[row * j.ncols() + col] = j[(row, col)];
            }
        }
        true
    }
}

/// A small deterministic generator (SplitMix64) for the case's noise.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Approximately normal (sum of 12 uniforms): the case needs noise, not exact normality.
    fn normal(&mut self) -> f64 {
        (0..12).map(|_| self.uniform()).sum::<f64>() - 6.0
    }
}

/// Runs `steps` frames of the case (two positions with velocities under constant-velocity
/// motion, one random walk; each observed directly, with correlated noise) through the engine
/// with `update` and through the closed-form filter; returns the largest difference of the
/// means and of the covariances over all steps, and the chi-squares' largest difference.
pub fn compare_with_closed_form(update: &mut dyn Update, steps: usize) -> (f64, f64, f64) {
    let n = 5;
    let (q_acc, q_walk, dt) = (0.7f64, 0.2f64, 0.05);
    let process = ProcessModel {
        velocities: vec![(0, 1, q_acc * q_acc), (2, 3, q_acc * q_acc)],
        walks: vec![(4, q_walk * q_walk)],
    };
    // The closed form's F and Q, written out.
    let mut f = DMatrix::<f64>::identity(n, n);
    f[(0, 1)] = dt;
    f[(2, 3)] = dt;
    let mut q = DMatrix::<f64>::zeros(n, n);
    for (i, j) in [(0, 1), (2, 3)] {
        let a = q_acc * q_acc;
        q[(i, i)] = a * dt.powi(3) / 3.0;
        q[(i, j)] = a * dt.powi(2) / 2.0;
        q[(j, i)] = a * dt.powi(2) / 2.0;
        q[(j, j)] = a * dt;
    }
    q[(4, 4)] = q_walk * q_walk * dt;
    let h = DMatrix::from_row_slice(
        3,
        n,
        &[1., 0., 0., 0., 0., 0., 0., 1., 0., 0., 0., 0., 0., 0., 1.],
    );
    let r = DMatrix::from_row_slice(
        3,
        3,
        &[0.04, 0.01, 0.0, 0.01, 0.09, -0.02, 0.0, -0.02, 0.25],
    );
    let l = r.clone().cholesky().expect("R is SPD").l();
    let whiten = l.clone().try_inverse().expect("L is invertible");

    let mut noise = Noise(11);
    let mut truth = DVector::from_column_slice(&[0.1, 0.5, -0.2, -0.3, 1.0]);
    let (mut x_kf, mut p_kf) = (DVector::zeros(n), DMatrix::identity(n, n));
    let mut x = vec![0.0; n];
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        p[i * n + i] = 1.0;
    }
    let (mut delta, mut posterior) = (vec![0.0; n], vec![0.0; n * n]);
    let (mut mean_diff, mut cov_diff, mut chi_diff) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..steps {
        // Truth moves, then is measured.
        truth = &f * truth;
        truth[1] += q_acc * dt.sqrt() * noise.normal();
        truth[3] += q_acc * dt.sqrt() * noise.normal();
        truth[4] += q_walk * dt.sqrt() * noise.normal();
        let v = &l * DVector::from_fn(3, |_, _| noise.normal());
        let z = &h * &truth + v;

        // Closed form.
        x_kf = &f * x_kf;
        p_kf = &f * p_kf * f.transpose() + &q;
        let s = &h * &p_kf * h.transpose() + &r;
        let s_inv = s.clone().try_inverse().expect("S is invertible");
        let k = &p_kf * h.transpose() * &s_inv;
        let innovation = &z - &h * &x_kf;
        let chi_kf = (innovation.transpose() * &s_inv * &innovation)[(0, 0)];
        x_kf += &k * &innovation;
        p_kf = (DMatrix::identity(n, n) - &k * &h) * p_kf;

        // The engine.
        process.predict_mean(&mut x, dt);
        process.predict(&mut p, n, dt);
        let mut observation = LinearObservation {
            h: h.clone(),
            z,
            x: DVector::from_column_slice(&x),
            whiten: whiten.clone(),
        };
        let chi = update
            .update(&mut observation, &p, &mut delta, &mut posterior)
            .expect("the update succeeds");
        for i in 0..n {
            x[i] += delta[i];
        }
        p.copy_from_slice(&posterior);
        symmetrise(&mut p, n);

        chi_diff = chi_diff.max((chi - chi_kf).abs());
        for i in 0..n {
            mean_diff = mean_diff.max((x[i] - x_kf[i]).abs());
            for j in 0..n {
                cov_diff = cov_diff.max((p[i * n + j] - p_kf[(i, j)]).abs());
            }
        }
    }
    (mean_diff, cov_diff, chi_diff)
}
