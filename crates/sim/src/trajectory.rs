//! The continuous path the magnet follows through the tracked volume.

use crate::config::SimulationConfig;
use magtrack_core::rig::TrackedVolume;
use nalgebra::Vector3;

/// Points of the Lissajous path p_i(t) = c_i + h_i sin(2 pi cycles_i t + phase_i), t = k / points.
pub fn lissajous(sim: &SimulationConfig, volume: &TrackedVolume) -> Vec<Vector3<f64>> {
    lissajous_at(sim, volume, 0.0)
}

/// The same path sampled at t = (k + offset) / points: `offset` (in steps, [0, 1) keeps t in
/// [0, 1)) moves every sample along the path by that fraction of one step. Monte-Carlo trials use
/// their own offset so that no two trials see the same poses.
pub fn lissajous_at(
    sim: &SimulationConfig,
    volume: &TrackedVolume,
    offset: f64,
) -> Vec<Vector3<f64>> {
    let (lo, hi) = (volume.lo(), volume.hi());
    let centre = volume.centre();
    let half = (hi - lo) / 2.0;
    let n = sim.trajectory.points;
    (0..n)
        .map(|k| {
            let t = (k as f64 + offset) / n as f64;
            Vector3::from_fn(|i, _| {
                let angle = std::f64::consts::TAU * sim.trajectory.cycles[i] * t
                    + sim.trajectory.phase[i].si;
                centre[i] + half[i] * angle.sin()
            })
        })
        .collect()
}

/// The magnet's axis at the path's sample k of n (with the trial's `offset`): the nominal
/// direction tilted by swing sin(2 pi 2 t) towards an azimuth 2 pi 3 t about it.
pub fn axis_at(
    sim: &SimulationConfig,
    nominal: &Vector3<f64>,
    k: usize,
    offset: f64,
) -> Vector3<f64> {
    let swing = sim.trajectory.swing.si;
    if swing == 0.0 {
        return nominal.normalize();
    }
    let t = (k as f64 + offset) / sim.trajectory.points as f64;
    let tilt = swing * (std::f64::consts::TAU * 2.0 * t).sin();
    let azimuth = std::f64::consts::TAU * 3.0 * t;
    let chart = magtrack_tracker::state::DirectionChart::at(nominal);
    chart.centre * tilt.cos() + (chart.e1 * azimuth.cos() + chart.e2 * azimuth.sin()) * tilt.sin()
}
