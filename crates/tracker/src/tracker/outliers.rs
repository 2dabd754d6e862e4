//! A sensor that is off (stuck, saturated, its gain or offset wrong) makes every frame fail the
//! chi-square test, or worse, drags the pose the test lets through. After each frame's solve the
//! tracker asks whether one sensor's reading disagrees with the others' fit; if one does (or no
//! pose passed the gate), it tries the frame without each sensor in turn, drops the one whose
//! leaving out gives a supported pose that fits best, re-solves warm from it, and asks again: at
//! most `tracking.gate.max_dropped_sensors` times a frame, and never below the readings that leave
//! the chi-square test a degree of freedom (the rule of `underdetermined` and `untested`). Drops
//! are counted per sensor.
//!
//! The statistic: for sensor k, D_k = e_k^T (I - H_kk)^-1 e_k, H = J (J^T J)^-1 J^T the hat
//! matrix of the whitened Jacobian and e_k the sensor's whitened residual: the fall of the
//! chi-square when k is left out (exactly, for a linear model). Not its share |e_k|^2 of the
//! chi-square: a sensor the fit leans on (the magnet near it) pulls the pose to its own reading,
//! its residual shrinks by about I - H_kk and the others' grow, so the largest share can name a
//! good sensor beside the bad one. Under the mean-shift model (one reading off by an unknown
//! vector) the largest D_k marks the maximum-likelihood outlier, and with none each D_k is
//! chi-square with 3 degrees of freedom (Baarda's data snooping, the w-test for a 3-vector). So
//! a drop must lower the chi-square by more than the chi-square(3) quantile at p / n (the gate's
//! p shared over the frame's n sensors, Bonferroni), and its pose must pass the gate: with every
//! sensor good, a frame loses one with probability p (1 - p), the rate the gate already refuses
//! right poses at; a misfit no single sensor explains (a wrong model, a pose in the wrong basin)
//! drops none. The test runs on frames the gate passed too: the chi-square over every reading has
//! 3 n - k degrees of freedom to spread a bias over and lets through faults that the 3-degree test
//! of the sensor itself sees. The linearised D_k ranks the sensors, but each drop is tried
//! exactly (a sensor far off drags the fit of a few sensors to where its linearisation misleads).
//! When two sensors' drops both give supported poses, fit within a likelihood ratio of 1000 of
//! each other, and put the magnet more than 5 sigmas apart, the data cannot say which sensor is
//! off: the frame is refused.

use super::{Candidate, Tracker};
use crate::gate::{chi_square_quantile, Verdict};
use crate::pose_problem::{LentTerms, PoseProblem};
use crate::state::{DirectionChart, MAX_MAGNETS};
use magtrack_core::linalg::{cholesky_in_place, cholesky_solve, dim, normal_equations};
use magtrack_core::{Pose, Problem, SensorReading, StateCovariance, Termination};
use nalgebra::{Matrix3, Vector3};

/// The smallest eigenvalue of I - H_kk for which sensor k can be checked by the others: below
/// it, the fit reproduces the sensor's reading whatever it is (the others cannot predict it),
/// and its residual says nothing.
const LEVERAGE_FLOOR: f64 = 1e-3;

/// The leave-one-out statistics of one fit, in buffers sized once.
#[derive(Debug, Clone)]
pub struct LeaveOneOut {
    /// A = J^T J plus any prior information (n x n), then its Cholesky factor.
    a: Vec<f64>,
    /// J^T r, then A^-1 J^T r (the step to the fit's minimum).
    g: Vec<f64>,
    /// One reading's three rows of J through L^-1, A = L L^T (3 x n).
    t: Vec<f64>,
    /// The residuals at the minimum (m).
    e: Vec<f64>,
}

impl LeaveOneOut {
    /// For fits of up to `n` parameters and `m` residuals (3 per reading).
    pub fn new(n: usize, m: usize) -> LeaveOneOut {
        LeaveOneOut {
            a: vec![0.0; n * n],
            g: vec![0.0; n],
            t: vec![0.0; 3 * n],
            e: vec![0.0; m],
        }
    }

    /// Per reading (block of three whitened residuals) into `drops`: how much the chi-square
    /// falls when it is left out, D_k = e_k^T (I - H_kk)^-1 e_k, with H = J A^-1 J^T,
    /// A = J^T J + `prior` and e = r - J A^-1 J^T r the residuals at the linearised minimum; NaN
    /// for a reading the others cannot check (I - H_kk nearly singular). `jac` is the m x n
    /// row-major Jacobian of the residuals `r` (m = 3 per reading). `prior` is the information
    /// the estimate has besides these readings (n x n): None for a least-squares fit (A = J^T J,
    /// e = r at its minimum), a Kalman filter's P^-1 (then D_k is the fall of the innovation's
    /// chi-square nu^T S^-1 nu, S^-1 = I - J A^-1 J^T). Exact for a linear model; for a nonlinear
    /// one, to first order. Returns the chi-square r^T e (the minimum's, or with a prior the
    /// innovation's); None when A is singular.
    pub fn drops(
        &mut self,
        jac: &[f64],
        r: &[f64],
        n: usize,
        prior: Option<&[f64]>,
        drops: &mut [f64],
    ) -> Option<f64> {
        // One body, specialised for the common parameter counts (a Kalman filter's 8 among them).
        match n {
            3 => self.drops_n::<3>(jac, r, n, prior, drops),
            5 => self.drops_n::<5>(jac, r, n, prior, drops),
            6 => self.drops_n::<6>(jac, r, n, prior, drops),
            8 => self.drops_n::<8>(jac, r, n, prior, drops),
            9 => self.drops_n::<9>(jac, r, n, prior, drops),
            _ => self.drops_n::<0>(jac, r, n, prior, drops),
        }
    }

    #[inline(always)]
    fn drops_n<const N: usize>(
        &mut self,
        jac: &[f64],
        r: &[f64],
        n: usize,
        prior: Option<&[f64]>,
        drops: &mut [f64],
    ) -> Option<f64> {
        let n = dim::<N>(n);
        let m = r.len();
        let jac = &jac[..m * n];
        normal_equations(jac, r, n, &mut self.a, &mut self.g);
        if let Some(prior) = prior {
            for (a, p) in self.a[..n * n].iter_mut().zip(prior) {
                *a += p;
            }
        }
        if !cholesky_in_place(&mut self.a, n) {
            return None;
        }
        // The step A^-1 J^T r, and the residuals e = r - J A^-1 J^T r.
        cholesky_solve(&self.a, n, &mut self.g);
        let (l, step) = (&self.a[..n * n], &self.g[..n]);
        for (row, (e, &ri)) in self.e[..m].iter_mut().zip(r).enumerate() {
            let j = &jac[row * n..(row + 1) * n];
            *e = ri - (0..n).map(|c| j[c] * step[c]).sum::<f64>();
        }
        for (k, drop) in drops.iter_mut().enumerate().take(m / 3) {
            let rows = &jac[3 * k * n..3 * (k + 1) * n];
            // H_kk = J_k A^-1 J_k^T = V^T V with L V = J_k^T (forward substitution; the factor's
            // diagonal holds 1 / L_ii). V is n x 3, stored by columns in `t`.
            let t = &mut self.t[..3 * n];
            for i in 0..3 {
                for c in 0..n {
                    let mut s = rows[i * n + c];
                    for q in 0..c {
                        s -= l[c * n + q] * t[i * n + q];
                    }
                    t[i * n + c] = s * l[c * n + c];
                }
            }
            let hat = |i: usize, j: usize| (0..n).map(|c| t[i * n + c] * t[j * n + c]).sum::<f64>();
            let rest = Matrix3::new(
                1.0 - hat(0, 0),
                -hat(0, 1),
                -hat(0, 2),
                -hat(0, 1),
                1.0 - hat(1, 1),
                -hat(1, 2),
                -hat(0, 2),
                -hat(1, 2),
                1.0 - hat(2, 2),
            );
            let e = Vector3::new(self.e[3 * k], self.e[3 * k + 1], self.e[3 * k + 2]);
            *drop = quadratic_beyond_floor(&rest, &e).unwrap_or(f64::NAN);
        }
        Some(r.iter().zip(&self.e[..m]).map(|(a, b)| a * b).sum())
    }
}

/// e^T M^-1 e for a symmetric 3 x 3 M whose smallest eigenvalue is at least [`LEVERAGE_FLOOR`];
/// None otherwise. That eigenvalue is at least the floor exactly when M - floor I is positive
/// definite, which Sylvester's test (its leading minors positive) decides; the quadratic form
/// then comes from M's adjugate, with one division. (The eigenvalues of M = I - H_kk lie in
/// [0, 1], so the floor also keeps the division well conditioned.)
fn quadratic_beyond_floor(m: &Matrix3<f64>, e: &Vector3<f64>) -> Option<f64> {
    let (m00, m01, m02, m11, m12, m22) = (m.m11, m.m12, m.m13, m.m22, m.m23, m.m33);
    let (s00, s11, s22) = (
        m00 - LEVERAGE_FLOOR,
        m11 - LEVERAGE_FLOOR,
        m22 - LEVERAGE_FLOOR,
    );
    let minor = s00 * s11 - m01 * m01;
    let shifted = s00 * (s11 * s22 - m12 * m12) - m01 * (m01 * s22 - m12 * m02)
        + m02 * (m01 * m12 - s11 * m02);
    // NaN fails with the non-positive.
    if !(s00 > 0.0 && minor > 0.0 && shifted > 0.0) {
        return None;
    }
    let a00 = m11 * m22 - m12 * m12;
    let a01 = m02 * m12 - m01 * m22;
    let a02 = m01 * m12 - m02 * m11;
    let a11 = m00 * m22 - m02 * m02;
    let a12 = m01 * m02 - m00 * m12;
    let a22 = m00 * m11 - m01 * m01;
    let det = m00 * a00 + m01 * a01 + m02 * a02;
    let (e0, e1, e2) = (e[0], e[1], e[2]);
    let form = e0 * e0 * a00
        + e1 * e1 * a11
        + e2 * e2 * a22
        + 2.0 * (e0 * e1 * a01 + e0 * e2 * a02 + e1 * e2 * a12);
    Some(form / det)
}

/// What the tracker keeps for dropping outliers: the counts, the frame's drops, and buffers.
pub(super) struct Outliers {
    /// Most sensors one frame may drop (0: never).
    max: usize,
    /// Indexed by the readings in the frame: the chi-square(3) quantile at p / readings that the
    /// largest leave-one-out statistic must exceed.
    thresholds: Vec<f64>,
    /// Per sensor (rig order): frames that passed the gate only once it was dropped.
    counts: Vec<u64>,
    /// The sensors the frame in progress has dropped, in order.
    frame: Vec<usize>,
    /// The lowest-cost solve of the frame in progress that converged inside the tracked volume
    /// and failed the chi-square test alone: where an outlier is looked for.
    misfit: Option<Candidate>,
    /// The lowest-cost solve that converged but lies outside the tracked volume or at a sensor:
    /// where an outlier is looked for when there is no misfit (a sensor far off can drag the fit
    /// of few sensors out of the volume, or to itself).
    stray: Option<Candidate>,
    /// The full frame's readings and poses, put back when dropping found no supported pose.
    full: Vec<SensorReading>,
    full_poses: Vec<Pose>,
    full_covariance: Vec<f64>,
    /// The readings worth dropping at the solve being diagnosed (index, D; NaN: unchecked).
    ranked: Vec<(usize, f64)>,
    /// The drops tried that counted: their solves and position covariances.
    trials: Vec<(Candidate, [Matrix3<f64>; MAX_MAGNETS])>,
    /// Per reading: its leave-one-out statistic.
    drops: Vec<f64>,
    /// Residuals and Jacobian at the solve being diagnosed.
    r: Vec<f64>,
    jac: Vec<f64>,
    statistics: LeaveOneOut,
}

impl Outliers {
    /// For a rig of `sensors` sensors, solves of `n` parameters and `magnets` poses.
    pub(super) fn new(
        rig: &magtrack_core::Rig,
        n: usize,
        sensors: usize,
        magnets: usize,
    ) -> Outliers {
        let p = rig.tracking.gate.p;
        // Two or more magnets can fit one frame's readings in more than one way, and a dropped
        // sensor can be the one that tells them apart: by default they drop none.
        let max = match (magnets, rig.tracking.gate.max_dropped_sensors) {
            (2.., None) => 0,
            _ => rig.tracking.gate.max_dropped(sensors),
        };
        Outliers {
            max,
            thresholds: (0..=sensors)
                .map(|readings| chi_square_quantile(3, p / readings.max(1) as f64))
                .collect(),
            counts: vec![0; sensors],
            frame: Vec::with_capacity(sensors),
            misfit: None,
            stray: None,
            full: Vec::with_capacity(sensors),
            full_poses: (0..magnets)
                .map(|m| Pose::unsolved(0, m, Termination::NoReadings))
                .collect(),
            full_covariance: vec![f64::NAN; n * n],
            ranked: Vec::with_capacity(sensors),
            trials: Vec::with_capacity(sensors),
            drops: vec![0.0; sensors],
            r: vec![0.0; 3 * sensors],
            jac: vec![0.0; 3 * sensors * n],
            statistics: LeaveOneOut::new(n, 3 * sensors),
        }
    }

    /// A new frame: nothing dropped yet.
    pub(super) fn new_frame(&mut self) {
        self.frame.clear();
        self.misfit = None;
        self.stray = None;
    }

    /// How many sensors the frame in progress has dropped.
    pub(super) fn dropped_now(&self) -> u32 {
        self.frame.len() as u32
    }

    /// Keeps `c`, a converged solve the gate refused (by the chi-square test alone when
    /// `misfit`), if it fits best of its kind in the frame so far.
    fn note(&mut self, c: &Candidate, misfit: bool) {
        let slot = if misfit {
            &mut self.misfit
        } else {
            &mut self.stray
        };
        if self.max > 0 && slot.is_none_or(|m| c.cost < m.cost) {
            *slot = Some(*c);
        }
    }

    /// Where to look for the frame's outlier: its best misfit, else its best stray solve; both
    /// forgotten (the next solve of the frame finds its own).
    fn take(&mut self) -> Option<Candidate> {
        let (misfit, stray) = (self.misfit.take(), self.stray.take());
        misfit.or(stray)
    }
}

impl Tracker {
    /// Per sensor (rig order): frames that dropped its reading as an outlier.
    pub fn outliers(&self) -> &[u64] {
        &self.outliers.counts
    }

    /// The sensors (rig indices) the last frame dropped as outliers, in the order dropped; empty
    /// when it dropped none (or dropping found no pose either, and the full frame was reported).
    pub fn frame_outliers(&self) -> &[usize] {
        &self.outliers.frame
    }

    /// Solves the corrected frame, then drops outliers one at a time as the module says. When
    /// dropping finds no supported pose, the full frame's result is what is reported and kept;
    /// when two sensors' drops both give supported poses that disagree, the data cannot say
    /// which sensor is off, and the frame is refused. Acquisition is counted once per frame.
    pub(super) fn solve_dropping_outliers(&mut self, t_ns: u64) {
        let (acquisitions, recovered) = (self.acquisitions, self.recovered);
        let (last, last_background) = (self.now, self.background);
        self.solve_frame(t_ns);
        // Refused though some pose passed the gate (ambiguous, or unlocated): every reading fits,
        // no sensor is off, and fewer would only leave more ways to fit them.
        let full_supported = self.poses[0].status.is_success();
        if self.outliers.max == 0 || !full_supported && !self.supported.is_empty() {
            return;
        }
        let mut start = if full_supported {
            Some(self.chosen())
        } else {
            self.outliers.take()
        };
        if start.is_none() {
            return;
        }
        self.outliers.full.clear();
        self.outliers.full.extend_from_slice(&self.corrected);
        self.outliers.full_poses.copy_from_slice(&self.poses);
        self.outliers
            .full_covariance
            .copy_from_slice(&self.best_covariance);
        let (now, background) = (self.now, self.background);
        let dim = self.layout.dim();
        let mut ambiguous = false;
        while let Some(c) = start.take() {
            if self.outliers.frame.len() >= self.outliers.max
                || 3 * (self.corrected.len() - 1) <= dim
            {
                break;
            }
            // A supported pose is looked into only when some reading stands out; a refused one
            // always.
            let flagged = self.rank_readings(&c);
            let supported_now = self.poses[0].status.is_success();
            if supported_now && !flagged {
                break;
            }
            let (choice, two_ways) = self.try_drops(&c);
            if two_ways {
                ambiguous = true;
                break;
            }
            // The drop that gave a supported pose, solved again from it (the frame's usual solve:
            // gate, covariance, poses); else, for a refused frame (two sensors off, or one that
            // drags the fit away from where the others' would start), the most significant one,
            // from `c`, searching the tracked volume if need be.
            let (k, from) = match choice {
                Some((k, trial)) => (k, trial),
                None if supported_now => break,
                None => match self.outliers.ranked.iter().find(|(_, d)| !d.is_nan()) {
                    Some(&(k, _)) => (k, c),
                    None => break,
                },
            };
            let dropped = self.corrected.remove(k);
            self.outliers.frame.push(dropped.sensor);
            // Several magnets fit a frame in more than one way: solved from where they were,
            // as any frame is (a jump then searches, and refuses an ambiguous frame).
            (self.now, self.background) = if self.layout.count() > 1 {
                (last, last_background)
            } else {
                (from.magnets, from.background)
            };
            self.outliers.take();
            self.solve_frame(t_ns);
            start = if self.poses[0].status.is_success() {
                Some(self.chosen())
            } else {
                self.outliers.take()
            };
        }
        let supported = self.poses[0].status.is_success() && !ambiguous;
        if supported {
            for &sensor in &self.outliers.frame {
                self.outliers.counts[sensor] += 1;
            }
        } else {
            self.corrected.clear();
            self.corrected.extend_from_slice(&self.outliers.full);
            self.poses.copy_from_slice(&self.outliers.full_poses);
            self.best_covariance
                .copy_from_slice(&self.outliers.full_covariance);
            (self.now, self.background) = (now, background);
            self.outliers.frame.clear();
            if ambiguous && full_supported {
                self.best_covariance.fill(f64::NAN);
                for pose in &mut self.poses {
                    pose.status = Termination::Rejected;
                    pose.covariance = StateCovariance::from_element(f64::NAN);
                }
            }
        }
        let final_supported = self.poses[0].status.is_success();
        let searched = self.acquisitions > acquisitions;
        self.acquisitions = acquisitions + searched as u64;
        self.recovered = recovered + (searched && final_supported) as u64;
    }

    /// The solve the frame's poses came from, as a candidate (the tracker holds it as where the
    /// next solve starts).
    fn chosen(&self) -> Candidate {
        let pose = &self.poses[0];
        Candidate {
            magnets: self.now,
            background: self.background,
            cost: pose.cost,
            iterations: pose.iterations,
            termination: pose.status,
            has_covariance: true,
        }
    }

    /// Ranks the corrected readings at `c` into `ranked` (reading index, D): those whose
    /// leave-one-out statistic exceeds the threshold for the frame's readings, largest first,
    /// then those the others cannot check (D NaN). False when there is none of either.
    fn rank_readings(&mut self, c: &Candidate) -> bool {
        let n = self.layout.dim();
        let count = self.layout.count();
        self.outliers.ranked.clear();
        for (term, magnet) in self.terms.iter_mut().zip(&c.magnets) {
            term.chart = DirectionChart::at(&magnet.direction);
        }
        let terms = LentTerms::of(&self.terms);
        let mut problem = PoseProblem {
            layout: self.layout,
            magnets: &terms,
            background: Vector3::zeros(),
            sensors: &self.sensors,
            readings: &self.corrected,
        };
        let mut x = [0.0; crate::state::MAX_PARAMETERS];
        let x = &mut x[..n];
        for (m, magnet) in c.magnets.iter().enumerate().take(count) {
            problem.set_magnet(m, &magnet.position, magnet.strength, x);
        }
        problem.set_background(&c.background, x);
        let m = problem.num_residuals();
        let readings = m / 3;
        let o = &mut self.outliers;
        let (r, jac) = (&mut o.r[..m], &mut o.jac[..m * n]);
        if !problem.evaluate(x, r, Some(jac)) {
            return false;
        }
        let drops = &mut o.drops[..readings];
        if o.statistics.drops(jac, r, n, None, drops).is_none() {
            return false;
        }
        let threshold = o.thresholds[readings];
        o.ranked.extend(
            drops
                .iter()
                .enumerate()
                .filter(|(_, d)| **d > threshold)
                .map(|(k, d)| (k, *d)),
        );
        o.ranked.sort_unstable_by(|a, b| b.1.total_cmp(&a.1));
        o.ranked.extend(
            drops
                .iter()
                .enumerate()
                .filter(|(_, d)| d.is_nan())
                .map(|(k, d)| (k, *d)),
        );
        !o.ranked.is_empty()
    }

    /// Each reading's hypothesis tried exactly (the linearised statistic only ranks them, and a
    /// fault that drags the fit misleads it): the frame without it, solved from `c`. A drop
    /// counts when its pose passes the gate and the chi-square fell by more than the threshold.
    /// Returns the one that fits best, and whether another that counts fits almost as well
    /// (within [`AMBIGUITY_COST`](super::AMBIGUITY_COST): the same likelihood ratio of 1000
    /// that makes a frame of several magnets ambiguous) with a magnet more than 5 sigmas away
    /// along some direction (d^T (C_a + C_b)^-1 d > 25, d their difference, C their position
    /// covariances): then which sensor is off is not known.
    fn try_drops(&mut self, c: &Candidate) -> (Option<(usize, Candidate)>, bool) {
        let threshold = self.outliers.thresholds[self.corrected.len()];
        let count = self.layout.count();
        let n = self.layout.dim();
        let mut best: Option<(usize, Candidate, [Matrix3<f64>; MAX_MAGNETS])> = None;
        let mut two_ways = false;
        // Each one that counts, its cost and covariance, to compare with the best at the end.
        self.outliers.trials.clear();
        for k in 0..self.corrected.len() {
            let last = self.corrected.len() - 1;
            let reading = self.corrected.swap_remove(k);
            let trial = self.solve_from(&c.magnets);
            let counts = trial.termination.is_success()
                && c.cost - trial.cost > threshold
                && self.gate_verdict(&trial, trial.cost) == Verdict::Supported;
            let mut covariance = [Matrix3::from_element(f64::NAN); MAX_MAGNETS];
            if let (true, Some(cov)) = (counts, self.solver.covariance()) {
                for (m, block) in covariance.iter_mut().enumerate().take(count) {
                    let p = self.layout.position_index(m);
                    *block = Matrix3::from_fn(|i, j| cov[(p + i) * n + p + j]);
                }
            }
            self.corrected.push(reading);
            self.corrected.swap(k, last);
            if !counts {
                continue;
            }
            if self.outliers.trials.len() < self.outliers.trials.capacity() {
                self.outliers.trials.push((trial, covariance));
            }
            if best.as_ref().is_none_or(|(_, b, _)| trial.cost < b.cost) {
                best = Some((k, trial, covariance));
            }
        }
        if let Some((_, b, b_covariance)) = &best {
            two_ways = self
                .outliers
                .trials
                .iter()
                .any(|(other, other_covariance)| {
                    other.cost <= b.cost + super::AMBIGUITY_COST
                        && (0..count).any(|m| {
                            let d = b.magnets[m].position - other.magnets[m].position;
                            let apart = (b_covariance[m] + other_covariance[m])
                                .cholesky()
                                .map(|f| d.dot(&f.solve(&d)));
                            // No covariance: not known to agree.
                            apart.is_none_or(|a| !(a <= 25.0))
                        })
                });
        }
        (best.map(|(k, c, _)| (k, c)), two_ways)
    }

    /// The gate's verdict on `c`; a converged solve it refuses is kept as where an outlier may
    /// be found.
    pub(super) fn verdict(&mut self, c: &Candidate) -> Verdict {
        let verdict = self.gate_verdict(c, c.cost);
        if verdict != Verdict::Supported && c.termination.is_success() {
            let misfit =
                verdict == Verdict::Misfit && self.gate_verdict(c, 0.0) == Verdict::Supported;
            self.outliers.note(c, misfit);
        }
        verdict
    }
}

#[cfg(test)]
mod tests {
    use super::LeaveOneOut;
    use nalgebra::{DMatrix, DVector};

    /// Numbers in [-1, 1) from a fixed linear congruential sequence.
    fn numbers(count: usize, seed: u64) -> Vec<f64> {
        let mut state = seed;
        (0..count)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }

    /// The least-squares chi-square min |r - J x|^2 + x^T P x of the rows kept.
    fn chi_square(jac: &DMatrix<f64>, r: &DVector<f64>, prior: &DMatrix<f64>) -> f64 {
        let a = jac.transpose() * jac + prior;
        let x = a.cholesky().unwrap().solve(&(jac.transpose() * r));
        (r - jac * &x).norm_squared() + x.dot(&(prior * &x))
    }

    /// The floor decides on the smallest eigenvalue, and the form is e^T M^-1 e.
    #[test]
    fn the_quadratic_form_is_refused_below_the_floor_and_exact_above_it() {
        use super::{quadratic_beyond_floor, LEVERAGE_FLOOR};
        use nalgebra::{Matrix3, Rotation3, Vector3};
        let turn = Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
        let e = Vector3::new(0.4, -1.2, 0.7);
        for smallest in [
            2.0 * LEVERAGE_FLOOR,
            0.5 * LEVERAGE_FLOOR,
            0.0,
            -0.1,
            f64::NAN,
        ] {
            let m =
                turn * Matrix3::from_diagonal(&Vector3::new(0.9, 0.3, smallest)) * turn.transpose();
            let form = quadratic_beyond_floor(&m, &e);
            if smallest >= LEVERAGE_FLOOR {
                let exact = e.dot(&(m.try_inverse().unwrap() * e));
                assert!(
                    (form.unwrap() - exact).abs() < 1e-9 * exact,
                    "{form:?} vs {exact}"
                );
            } else {
                assert_eq!(form, None, "smallest eigenvalue {smallest}");
            }
        }
    }

    /// For a linear model the statistic is exact: each reading's D_k is the fall of the
    /// chi-square when its three rows are left out, with and without prior information, for
    /// every specialised size and one that is not.
    #[test]
    fn each_drop_is_the_fall_of_the_chi_square_without_that_reading() {
        for (n, readings) in [(3, 5), (5, 8), (6, 4), (8, 6), (9, 7), (4, 3)] {
            let m = 3 * readings;
            let jac = numbers(m * n, n as u64);
            let r = numbers(m, 100 + n as u64);
            let b = DMatrix::from_row_slice(n, n, &numbers(n * n, 200 + n as u64));
            let information = &b * b.transpose() * 0.5;
            for prior in [None, Some(&information)] {
                let flat: Option<Vec<f64>> = prior.map(|p| p.transpose().iter().copied().collect());
                let mut statistics = LeaveOneOut::new(n, m);
                let mut drops = vec![0.0; readings];
                statistics
                    .drops(&jac, &r, n, flat.as_deref(), &mut drops)
                    .unwrap();
                let zero = DMatrix::zeros(n, n);
                let prior = prior.unwrap_or(&zero);
                let all = chi_square(
                    &DMatrix::from_row_slice(m, n, &jac),
                    &DVector::from_column_slice(&r),
                    prior,
                );
                for (k, drop) in drops.iter().enumerate() {
                    let keep: Vec<usize> = (0..m).filter(|row| row / 3 != k).collect();
                    let rest = chi_square(
                        &DMatrix::from_fn(m - 3, n, |i, c| jac[keep[i] * n + c]),
                        &DVector::from_fn(m - 3, |i, _| r[keep[i]]),
                        prior,
                    );
                    let fall = all - rest;
                    assert!(
                        (drop - fall).abs() <= 1e-9 * all,
                        "n {n}, reading {k}, prior {}: {drop} vs {fall}",
                        flat.is_some()
                    );
                }
            }
        }
    }
}
