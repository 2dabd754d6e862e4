//! The filter's innovation gate refuses a frame with one faulty sensor as it refuses a jump of
//! the magnet. Before gating it, the filter asks, as the frame-by-frame tracker does, whether one
//! sensor explains the misfit: the leave-one-out statistic of the update, D_k, the fall of the
//! innovation's chi-square nu^T S^-1 nu when sensor k is left out (S^-1 = I - H A^-1 H^T,
//! A = P^-1 + H^T H, at the prediction; chi-square with 3 degrees of freedom when every sensor is
//! good). The largest, if it exceeds the chi-square(3) quantile at gate_p / n, is dropped and
//! the update run again on the rest, gated again; at most `tracking.gate.max_dropped_sensors`
//! times, and never below the readings that leave the tracker's chi-square test a degree of
//! freedom. But first the frame is fitted without the prior (one Gauss-Newton step of the pose
//! problem from the prediction): if some state fits every reading (that chi-square passes the
//! tracker's test), the prediction is what is off (the magnet jumped, or the filter lags), not a
//! sensor, and the frame is gated as before. Frames the gate passes are not tested further (the
//! tracker does that on the frames it solves: the first, and re-acquisitions).

use super::{KalmanFilter, PoseObservation};
use magtrack_core::linalg::spd_inverse;
use magtrack_core::{SensorReading, Termination};
use magtrack_tracker::gate::chi_square_quantile;
use magtrack_tracker::pose_problem::{LentTerms, PoseProblem};
use magtrack_tracker::tracker::outliers::LeaveOneOut;
use nalgebra::Vector3;

/// What the filter keeps for dropping outliers: the counts, the frame's drops, and buffers.
pub(super) struct Outliers {
    max: usize,
    /// Indexed by readings: the chi-square(3) quantile at gate_p / readings.
    thresholds: Vec<f64>,
    /// Indexed by readings: the tracker's chi-square limit (3 per reading minus the unknowns).
    fits: Vec<f64>,
    /// Per sensor: frames that dropped it (the filter's own and the tracker's acquisitions').
    counts: Vec<u64>,
    /// The sensors the last frame dropped.
    frame: Vec<usize>,
    /// The readings kept.
    kept: Vec<SensorReading>,
    /// P^-1, and scratch for it.
    information: Vec<f64>,
    scratch: Vec<f64>,
    r: Vec<f64>,
    h: Vec<f64>,
    drops: Vec<f64>,
    statistics: LeaveOneOut,
}

impl Outliers {
    /// For a rig of `sensors` sensors, an error state of `n` over `unknowns` parameters of the
    /// pose problem, a gate at `p`.
    pub(super) fn new(
        gate: &magtrack_core::tracking::GateConfig,
        n: usize,
        unknowns: usize,
        sensors: usize,
        p: f64,
    ) -> Outliers {
        Outliers {
            fits: (0..=sensors)
                .map(|readings| {
                    chi_square_quantile((3 * readings).saturating_sub(unknowns), gate.p)
                })
                .collect(),
            max: gate.max_dropped(sensors),
            thresholds: (0..=sensors)
                .map(|readings| chi_square_quantile(3, p / readings.max(1) as f64))
                .collect(),
            counts: vec![0; sensors],
            frame: Vec::with_capacity(sensors),
            kept: Vec::with_capacity(sensors),
            information: vec![0.0; n * n],
            scratch: vec![0.0; n * n],
            r: vec![0.0; 3 * sensors],
            h: vec![0.0; 3 * sensors * n],
            drops: vec![0.0; sensors],
            statistics: LeaveOneOut::new(n, 3 * sensors),
        }
    }

    pub(super) fn counts(&self) -> &[u64] {
        &self.counts
    }

    pub(super) fn frame(&self) -> &[usize] {
        &self.frame
    }

    pub(super) fn new_frame(&mut self) {
        self.frame.clear();
    }

    /// The tracker dropped `sensors` from the frame it solved for the filter.
    pub(super) fn tracker_dropped(&mut self, sensors: &[usize]) {
        self.frame.clear();
        self.frame.extend_from_slice(sensors);
        for &s in sensors {
            self.counts[s] += 1;
        }
    }
}

impl KalmanFilter {
    /// After the innovation gate refused the frame (the prediction made, the tracker's corrected
    /// readings in place): drops outliers as the module says. True when an update without them
    /// passed the gate; it is then committed and the poses written.
    pub(super) fn drop_outliers(&mut self, t_ns: u64) -> bool {
        let o = &mut self.outliers;
        if o.max == 0 {
            return false;
        }
        let n = self.map.param_of.len();
        let dim = self.layout.dim();
        if !spd_inverse(&self.p, n, &mut o.scratch, &mut o.information) {
            return false;
        }
        o.kept.clear();
        o.kept.extend_from_slice(self.tracker.corrected());
        while o.frame.len() < o.max && 3 * (o.kept.len() - 1) > dim {
            let readings = o.kept.len();
            let m = 3 * readings;
            let terms = LentTerms::of(&self.terms);
            let mut observation = PoseObservation {
                problem: PoseProblem {
                    layout: self.layout,
                    magnets: &terms,
                    background: Vector3::zeros(),
                    sensors: self.tracker.sensors(),
                    readings: &o.kept,
                },
                x: &self.params,
                trial: &mut self.trial,
                jac: &mut self.param_jac,
                param_of: &self.map.param_of,
            };
            use crate::gaussian::Observation;
            if !observation.jacobian(&mut o.r[..m], &mut o.h[..m * n]) {
                break;
            }
            let drops = &mut o.drops[..readings];
            // Some state fits every reading: the prediction is off, not a sensor.
            let k = self.layout.dim();
            let fitted = o
                .statistics
                .drops(&self.param_jac[..m * k], &o.r[..m], k, None, drops);
            if fitted.is_none_or(|chi| chi <= o.fits[readings]) {
                break;
            }
            if o.statistics
                .drops(&o.h[..m * n], &o.r[..m], n, Some(&o.information), drops)
                .is_none()
            {
                break;
            }
            let worst = drops
                .iter()
                .enumerate()
                .filter(|(_, d)| !d.is_nan())
                .max_by(|a, b| a.1.total_cmp(b.1));
            let Some((k, &d)) = worst else { break };
            if !(d > o.thresholds[readings]) {
                break;
            }
            let dropped = o.kept.remove(k);
            o.frame.push(dropped.sensor);
            let terms = LentTerms::of(&self.terms);
            let mut observation = PoseObservation {
                problem: PoseProblem {
                    layout: self.layout,
                    magnets: &terms,
                    background: Vector3::zeros(),
                    sensors: self.tracker.sensors(),
                    readings: &o.kept,
                },
                x: &self.params,
                trial: &mut self.trial,
                jac: &mut self.param_jac,
                param_of: &self.map.param_of,
            };
            let chi = self.update.update(
                &mut observation,
                &self.p,
                &mut self.delta,
                &mut self.posterior,
            );
            if chi.is_some_and(|chi| chi <= self.limits[o.kept.len()]) {
                let kept = o.kept.len();
                for &s in &o.frame {
                    o.counts[s] += 1;
                }
                self.commit();
                self.gated_run = 0;
                let status = if self.in_workspace(kept) {
                    Termination::Filtered
                } else {
                    Termination::Rejected
                };
                self.write_poses(t_ns, status, chi.unwrap_or(f64::NAN), kept);
                return true;
            }
        }
        self.outliers.frame.clear();
        false
    }
}
