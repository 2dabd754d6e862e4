//! One simulation: Monte-Carlo trials of the whole trajectory, each tracked by the rig's estimator
//! (or any other on the same readings) through a [`Session`], as `track` and the live tracker
//! track.

use crate::calibration_data::RawSample;
use crate::config::{simulation, truth_model, SimulationConfig};
use crate::errors::ErrorModel;
use crate::trajectory::lissajous_at;
use magtrack_core::rig::{Rig, TrackedVolume};
use magtrack_core::{
    FieldModel, InputError, MagnetState, NoiseModel, Pose, SensorErrors, SensorPose, SensorReading,
    Termination,
};
use magtrack_session::{Assembly, Sample, Session};
use magtrack_tracker::pose_problem::{first_magnet_sigmas, scene_crlb};
use magtrack_tracker::state::Layout;
use magtrack_tracker::{estimator_config, EstimatorConfig, Tracker, WeightedSensor};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// The time of frame `k` at `rate` (Hz), ns from the start: round(k 1e9 / rate), one rounding
/// per frame, so that no error accumulates along a run.
pub fn frame_time_ns(k: u64, rate: f64) -> u64 {
    (k as f64 * 1e9 / rate).round() as u64
}

/// One tracked pose of one trial, next to its truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointResult {
    /// The Monte-Carlo trial it belongs to (its seed is the rig's seed + trial).
    pub trial: u32,
    /// Its sample along the trial's path, 0-based (the path's points are tracked in order).
    pub index: u32,
    /// The mount point the magnet is meant to be at (the trajectory), m.
    pub truth: Vector3<f64>,
    /// The magnet's true axis (unit) and moment magnitude (A m^2).
    pub true_axis: Vector3<f64>,
    /// The magnet's true moment magnitude, A m^2.
    pub true_strength: f64,
    /// The first magnet's pose as tracked (position, axis, strength, background, covariance,
    /// cost, status...).
    pub pose: Pose,
    /// |estimate - truth|, m.
    pub error: f64,
    /// Sensor-to-magnet distance by the rig's metric, m.
    pub distance: f64,
    /// sqrt(trace((J^T Sigma^-1 J)^-1)) at this pose over the readings the tracker used (those
    /// dropped as saturated or not finite add nothing), quantisation counted as noise of
    /// variance q^2 / 12, m (inf if undetermined): the Cramér-Rao bound when the readings carry
    /// white noise, the resolution's noise equivalent when they do not (see
    /// [`crate::report::Bound`]).
    pub crlb: f64,
    /// When the rig has calibration stages: the error of a tracker without them, on the same
    /// readings, m.
    pub uncalibrated_error: Option<f64>,
    /// The angle between the estimated (or fixed) axis and the true one, rad.
    pub angle_error: f64,
    /// The bound of that angle, rad, when the axis is estimated.
    pub angle_crlb: Option<f64>,
    /// The bound of the strength, A m^2, when it is estimated.
    pub strength_crlb: Option<f64>,
}

impl PointResult {
    /// How the tracker ended on this frame (the pose's status): success or why it was refused.
    pub fn status(&self) -> Termination {
        self.pose.status
    }
}

/// The random stream a trial draws its path from (its noise comes from stream 0).
const PATH_STREAM: u64 = 1;

/// The generator of trial `trial`: seeded with seed + trial, so a trial is reproducible and does
/// not depend on how many trials run.
fn trial_rng(sim: &SimulationConfig, trial: u32, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(sim.seed.wrapping_add(trial as u64));
    rng.set_stream(stream);
    rng
}

/// Where trial `trial` samples the path: an offset of a fraction of one step, uniform in [0, 1),
/// drawn from the trial's seed.
pub fn trial_offset(sim: &SimulationConfig, trial: u32) -> f64 {
    trial_rng(sim, trial, PATH_STREAM).random()
}

/// The poses trial `trial` tracks: the configured Lissajous path sampled at the trial's own
/// offset. Without it every trial would track the same poses, and with resolution but no white
/// noise (readings a function of the pose alone) would repeat one trial exactly.
pub fn trial_path(sim: &SimulationConfig, volume: &TrackedVolume, trial: u32) -> Vec<Vector3<f64>> {
    lissajous_at(sim, volume, trial_offset(sim, trial))
}

/// The magnet's axis along trial `trial`'s path (the nominal one unless the path swings it).
pub fn trial_axes(sim: &SimulationConfig, nominal: &Vector3<f64>, trial: u32) -> Vec<Vector3<f64>> {
    let offset = trial_offset(sim, trial);
    (0..sim.trajectory.points)
        .map(|k| crate::trajectory::axis_at(sim, nominal, k, offset))
        .collect()
}

/// Simulates `rig` with `errors`, tracked by the rig's estimator (`[estimator]`; an error when
/// that section does not resolve): see [`simulate_with`].
pub fn simulate(
    rig: &Rig,
    errors: &ErrorModel,
    on_trial_done: &(dyn Fn() + Sync),
) -> Result<Vec<PointResult>, InputError> {
    let estimator = estimator_config(rig, None)?;
    Ok(simulate_with(
        rig,
        errors,
        estimator.as_ref(),
        on_trial_done,
    ))
}

/// Simulates `rig` with `errors`, tracked by `estimator`: every trial runs the full trajectory on
/// its own poses ([`trial_path`]) with its own noise draw (seed = rig seed + trial), so two
/// estimators see the same readings. `on_trial_done` is called once per finished trial.
pub fn simulate_with(
    rig: &Rig,
    errors: &ErrorModel,
    estimator: &dyn EstimatorConfig,
    on_trial_done: &(dyn Fn() + Sync),
) -> Vec<PointResult> {
    simulate_trials(rig, errors, estimator, on_trial_done, false).0
}

/// The random stream of the magnet-away lead-in recorded for a rig that learns nothing from the
/// stream (its trials have none), apart from the trial's own noise.
const LEAD_IN_STREAM: u64 = 2;

/// How long the magnet is away at the start of a recorded trial whose rig learns nothing from
/// the stream: the seed study's background window, `calibrate background`'s default `--window`.
pub const LEAD_IN_SECONDS: f64 = 10.0;

/// As [`simulate`], and the first trial's raw readings as a session records them (time from 0 at
/// the rig's rate, sensor index, field in the sensor frame, through every error source), in the
/// order the tracker got them: first the magnet away, then the trajectory. The magnet-away part
/// is the one the trial's stages learn from (a background window) when the rig has such stages,
/// else [`LEAD_IN_SECONDS`] of its own, drawn from a stream of its own so that the poses are
/// those of [`simulate`], to the bit; the trajectory's times then follow it.
pub fn simulate_recording_first(
    rig: &Rig,
    errors: &ErrorModel,
    on_trial_done: &(dyn Fn() + Sync),
) -> Result<(Vec<PointResult>, Vec<RawSample>), InputError> {
    let estimator = estimator_config(rig, None)?;
    Ok(simulate_trials(
        rig,
        errors,
        estimator.as_ref(),
        on_trial_done,
        true,
    ))
}

/// The trials, and when `record_first`, the first trial's raw readings
/// ([`simulate_recording_first`]).
fn simulate_trials(
    rig: &Rig,
    errors: &ErrorModel,
    estimator: &dyn EstimatorConfig,
    on_trial_done: &(dyn Fn() + Sync),
    record_first: bool,
) -> (Vec<PointResult>, Vec<RawSample>) {
    // The bound for the nominal rig and the noise the simulation draws.
    let geometry = Tracker::uncalibrated(rig)
        .with_noise(&errors.noise)
        .sensors()
        .to_vec();
    // The trajectory moves the first magnet; any others stay at their nominal poses.
    let moving = &rig.magnets[0];
    let nominal_moment = moving.direction * moving.strength;
    let mut scene: Vec<(&dyn FieldModel, MagnetState)> = rig
        .magnets
        .iter()
        .map(|m| (m.model.as_ref(), m.state_at(m.position)))
        .collect();
    // The bound is the tracker's model's; the readings come from the truth model.
    let tracked_scene = scene.clone();
    scene[0].0 = truth_model(rig).as_ref();
    // The first magnet's block of the bound for every state the rig estimates.
    let layout = Layout::of_rig(rig).unwrap_or(Layout::POSITION);
    // (position, angle, strength) bounds over the sensors `used`: no angle's when the axis is
    // not estimated.
    let bound = |p: &Vector3<f64>, axis: &Vector3<f64>, used: &[WeightedSensor]| {
        let first = MagnetState {
            position: *p,
            moment: axis * moving.strength,
        };
        let c = scene_crlb(&tracked_scene, layout, first, used);
        first_magnet_sigmas(layout, c.as_ref(), moving.strength)
    };

    let calibrated = !rig.calibration.is_empty();
    let trials: Vec<(Vec<PointResult>, Vec<RawSample>)> = (0..simulation(rig).trials as u32)
        .into_par_iter()
        .map(|trial| {
            let mut recorded: Option<Vec<RawSample>> = (record_first && trial == 0).then(Vec::new);
            let path = trial_path(simulation(rig), &rig.tracking.volume, trial);
            let axes = trial_axes(simulation(rig), &moving.direction, trial);
            let mut rng = trial_rng(simulation(rig), trial, 0);
            // Each frame's readings share a time and every sensor reports: a frame closes
            // with its last reading.
            let mut session = Session::with_estimator(
                rig,
                Assembly::same_time(),
                estimator.build(Tracker::new(rig).with_noise(&errors.noise)),
            );
            let mut before =
                calibrated.then(|| Tracker::uncalibrated(rig).with_noise(&errors.noise));
            let rate = simulation(rig).rate.si;
            let mut readings = vec![SensorReading::new(0, Vector3::zeros()); rig.sensors.len()];
            let mut pose = None;
            let mut truth = scene.clone();
            // Which sensors' readings a frame used: those the estimator did not count dropped.
            let mut dropped = session.estimator().dropped().to_vec();
            let mut used = Vec::with_capacity(geometry.len());
            let sample =
                |magnets: &[(&dyn FieldModel, MagnetState)], k: usize, rng: &mut ChaCha8Rng| {
                    let sensor = &rig.sensors[k];
                    measure(
                        magnets,
                        errors.background,
                        &sensor.pose,
                        &errors.sensors[k],
                        &errors.noise[k],
                        rng,
                    )
                };
            // Magnet away: feed the stages that learn from the stream (a background window) until
            // none wants more, at most a minute of samples.
            let mut first_frame = 0u64;
            if calibrated {
                for _ in 0..(60.0 * rate) as usize {
                    let mut wanted = false;
                    let t_ns = frame_time_ns(first_frame, rate);
                    for k in 0..rig.sensors.len() {
                        let field = sample(&[], k, &mut rng);
                        if let Some(recorded) = recorded.as_mut() {
                            recorded.push((t_ns, k, field));
                        }
                        wanted |= session.learn(&Sample {
                            sensor: k,
                            sequence: None,
                            t_ns,
                            field,
                        });
                    }
                    first_frame += 1;
                    if !wanted {
                        break;
                    }
                }
            }
            // A recording starts with the magnet away, also when nothing here learns from it.
            let mut recorded_first = first_frame;
            if let (Some(recorded), false) = (recorded.as_mut(), calibrated) {
                let mut lead_in = trial_rng(simulation(rig), trial, LEAD_IN_STREAM);
                recorded_first = (LEAD_IN_SECONDS * rate).round() as u64;
                for frame in 0..recorded_first {
                    for k in 0..rig.sensors.len() {
                        let field = sample(&[], k, &mut lead_in);
                        recorded.push((frame_time_ns(frame, rate), k, field));
                    }
                }
            }
            let results = path
                .iter()
                .enumerate()
                .map(|(index, point)| {
                    let axis = axes[index];
                    truth[0].1 = MagnetState {
                        position: point + errors.magnet_position,
                        moment: errors.magnet_rotation * axis * nominal_moment.norm(),
                    };
                    for (k, reading) in readings.iter_mut().enumerate() {
                        *reading = SensorReading::new(k, sample(&truth, k, &mut rng));
                    }
                    let t_ns = frame_time_ns(first_frame + index as u64, rate);
                    if let Some(recorded) = recorded.as_mut() {
                        let t_ns = frame_time_ns(recorded_first + index as u64, rate);
                        recorded.extend(readings.iter().map(|r| (t_ns, r.sensor, r.field)));
                    }
                    for reading in &readings {
                        let sample = Sample {
                            sensor: reading.sensor,
                            sequence: None,
                            t_ns,
                            field: reading.field,
                        };
                        session.push(&sample, t_ns, &mut |p: &Pose, _: &_| {
                            // The first magnet's (the trajectory moves it), of this frame.
                            if p.t_ns == t_ns && p.magnet == 0 {
                                pose.get_or_insert(*p);
                            }
                        });
                    }
                    // None only when a stage still learning took the frame's readings (a
                    // background window longer than the minute of capture): not tracked.
                    let pose = pose
                        .take()
                        .unwrap_or_else(|| Pose::unsolved(t_ns, 0, Termination::NoReadings));
                    used.clear();
                    for (k, now) in session.estimator().dropped().iter().enumerate() {
                        if *now == dropped[k] {
                            used.push(geometry[k]);
                        }
                        dropped[k] = *now;
                    }
                    let (position_bound, angle_bound, strength_bound) = bound(point, &axis, &used);
                    let uncalibrated_error = before
                        .as_mut()
                        .map(|b| (b.track(t_ns, &readings).position - point).norm());
                    PointResult {
                        trial,
                        index: index as u32,
                        truth: *point,
                        true_axis: axis,
                        true_strength: nominal_moment.norm(),
                        pose,
                        error: (pose.position - point).norm(),
                        distance: rig.distance(point),
                        crlb: position_bound,
                        angle_error: pose.direction.angle(&axis),
                        angle_crlb: angle_bound,
                        strength_crlb: strength_bound,
                        uncalibrated_error,
                    }
                })
                .collect();
            on_trial_done();
            (results, recorded.unwrap_or_default())
        })
        .collect();
    let mut first = Vec::new();
    let mut points = Vec::with_capacity(trials.iter().map(|t| t.0.len()).sum());
    for (results, recorded) in trials {
        points.extend(results);
        if first.is_empty() {
            first = recorded;
        }
    }
    (points, first)
}

/// One reading of a sensor nominally at `pose`, through
/// its mount errors (Eq. 6) and error model (Eq. 4): S B + b + e (S: per-axis scale and cross-axis
/// gains), then quantised to the resolution.
/// B is the background plus the fields of `magnets` (each with its model; none: background only).
pub fn measure(
    magnets: &[(&dyn FieldModel, MagnetState)],
    background: Vector3<f64>,
    pose: &SensorPose,
    errors: &SensorErrors,
    noise: &NoiseModel,
    rng: &mut ChaCha8Rng,
) -> Vector3<f64> {
    let truly = SensorPose::new(
        pose.position + errors.position_offset,
        pose.rotation * errors.rotation_offset,
    );
    let field_rig = magnets.iter().fold(background, |b, (model, m)| {
        b + model.field(m, &truly.position)
    });
    let field_sensor = errors.distortion() * truly.to_sensor(&field_rig);
    Vector3::from_fn(|i, _| {
        let e: f64 = StandardNormal.sample(rng);
        let value = field_sensor[i] + errors.bias[i] + noise.white * e;
        let value = match errors.full_scale {
            Some(limit) => value.clamp(-limit, limit),
            None => value,
        };
        if noise.resolution > 0.0 {
            (value / noise.resolution).round() * noise.resolution
        } else {
            value
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(p: &Vector3<f64>) -> [u64; 3] {
        [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]
    }

    #[test]
    fn frame_times_are_rounded_once_per_frame() {
        assert!((0..1_000_000u64).all(|k| frame_time_ns(k, 125.0) == k * 8_000_000));
        let at_300: Vec<u64> = (0..4).map(|k| frame_time_ns(k, 300.0)).collect();
        assert_eq!(at_300, [0, 3_333_333, 6_666_667, 10_000_000]);
        assert_eq!(frame_time_ns(3_000_000, 300.0), 10_000_000_000_000);
    }

    #[test]
    fn every_trial_has_its_own_poses_on_the_configured_path() {
        let sim = SimulationConfig::default();
        let volume = TrackedVolume::default();
        let trials = 10;
        let mut seen = std::collections::HashSet::new();
        for trial in 0..trials {
            let path = trial_path(&sim, &volume, trial);
            assert_eq!(path.len(), sim.trajectory.points);
            seen.extend(path.iter().map(key));
        }
        assert_eq!(
            seen.len(),
            trials as usize * sim.trajectory.points,
            "poses repeated across trials"
        );
    }

    #[test]
    fn trial_paths_are_the_configured_path_at_reproducible_offsets() {
        let sim = SimulationConfig::default();
        let volume = TrackedVolume::default();
        for trial in 0..10 {
            let offset = trial_offset(&sim, trial);
            assert!((0.0..1.0).contains(&offset), "offset {offset}");
            assert_eq!(
                trial_path(&sim, &volume, trial),
                lissajous_at(&sim, &volume, offset)
            );
            assert_eq!(
                trial_path(&sim, &volume, trial),
                trial_path(&sim, &volume, trial)
            );
        }
        let mut other = sim.clone();
        other.seed += 100;
        assert_ne!(trial_offset(&sim, 3), trial_offset(&other, 3));
        // The offset is in steps: a whole step is the next grid point.
        let grid = lissajous_at(&sim, &volume, 0.0);
        let shifted = lissajous_at(&sim, &volume, 1.0);
        for k in 0..grid.len() - 1 {
            assert!((shifted[k] - grid[k + 1]).norm() < 1e-12, "pose {k}");
        }
    }
}
