//! The estimator seam: what turns frames of readings into poses, keeping what it needs between
//! frames (the last good pose to warm-start from, acquisition, gating, or a filter's state and
//! covariance). [`Tracker`](crate::Tracker), one gated solve per frame, is the first
//! implementation; a Kalman filter fits the same shape (predict to the frame's time, update from
//! its readings). Solvers stay stateless underneath.

use magtrack_core::Pose;
use nalgebra::Vector3;

pub trait Estimator {
    /// Takes one frame at time `t` (s): readings as (sensor index in rig order, field in that
    /// sensor's frame, T). Returns every magnet's pose, in rig order, each with its status (a
    /// frame that cannot be solved says so: no readings, rejected, a failed solve).
    fn update(&mut self, t: f64, readings: &[(usize, Vector3<f64>)]) -> &[Pose];

    /// The poses expected at time `t` from the frames so far, before any reading of `t` is used:
    /// what a filter predicts, or the last poses for an estimator without a motion model.
    fn predict(&self, t: f64) -> &[Pose];

    /// Forgets what was kept between frames: the next frame starts from the initial guesses.
    fn reset(&mut self);
}
