//! Calibration datasets from the simulated truth, so the whole calibration flow runs without
//! hardware: rotation data for the sensor (ellipsoid) calibration, and peg-board data for the rig
//! calibration, averaged per position and background-subtracted as the seed study does.

use crate::config::{simulation, truth_model};
use crate::errors::ErrorModel;
use crate::run::{frame_time_ns, measure};
use magtrack_core::average::WindowMean;
use magtrack_core::rig::Rig;
use magtrack_core::{FieldModel, MagnetState, SensorPose};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The Earth's field used when the rig sets no background: 0.55 G, mostly downward (T, rig frame).
pub const DEFAULT_EARTH_FIELD: [f64; 3] = [1.5e-5, -0.4e-5, -5.26e-5];

/// One raw sample: time (ns), sensor index, field (T, sensor frame).
pub type RawSample = (u64, usize, Vector3<f64>);

/// The background the rotation data is taken in: the rig's, else [`DEFAULT_EARTH_FIELD`].
pub fn calibration_background(errors: &ErrorModel) -> Vector3<f64> {
    if errors.background.norm() > 0.0 {
        errors.background
    } else {
        Vector3::from(DEFAULT_EARTH_FIELD)
    }
}

/// Each sensor turned through `samples` uniformly random orientations in the uniform background,
/// magnet away, through its error model (scale, cross-axis gains, bias, noise, resolution).
pub fn rotation_samples(
    rig: &Rig,
    errors: &ErrorModel,
    samples: usize,
    seed: u64,
) -> Vec<RawSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let background = calibration_background(errors);
    let rate = simulation(rig).rate.si;
    let mut out = Vec::with_capacity(samples * rig.sensors.len());
    for (k, sensor) in rig.sensors.iter().enumerate() {
        for i in 0..samples {
            // A uniform random rotation (normalised Gaussian quaternion) of the sensor in hand.
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                rng.sample::<f64, _>(rand_distr::StandardNormal),
                rng.sample(rand_distr::StandardNormal),
                rng.sample(rand_distr::StandardNormal),
                rng.sample(rand_distr::StandardNormal),
            ));
            let in_hand =
                SensorPose::new(sensor.pose.position, q.to_rotation_matrix().into_inner());
            let field = measure(
                &[],
                background,
                &in_hand,
                &errors.sensors[k],
                &errors.noise[k],
                &mut rng,
            );
            out.push((frame_time_ns(i as u64, rate), k, field));
        }
    }
    out
}

/// One peg-board position: the nominal magnet position and, per sensor (rig order), the averaged,
/// background-subtracted reading (T, sensor frame), with how many samples went into each mean.
///
/// No per-row standard error is given: the spread of quantised samples over the square root of
/// their count is not the error of their mean (the rounding error of a constant field does not
/// average away unless white noise dithers it), and the background mean's error is the same in
/// every row of a sensor. The rig calibration's noise model
/// (`magtrack_rig_calibration::ReadingNoise::averaged`) works from the sensor's noise and these
/// counts.
#[derive(Debug, Clone, PartialEq)]
pub struct PegReading {
    /// The peg's nominal magnet position, m (the true one adds the magnet position error).
    pub magnet_position: Vector3<f64>,
    /// Per sensor (rig order): the mean reading minus the mean background, T, sensor frame.
    pub fields: Vec<Vector3<f64>>,
    /// Samples averaged with the magnet at this position (per sensor and axis).
    pub position_samples: usize,
    /// Samples averaged into the subtracted background (the same background for every row).
    pub background_samples: usize,
}

/// The seed study's peg-board procedure: the background averaged over `background_seconds` with
/// the magnet away, then the magnet at each grid position for `seconds_per_position`, averaged and
/// background-subtracted. The grid is `n x n` over the workspace's x-y extent, in `layers` planes
/// 5 cm apart from 3 cm above the workspace floor (at the floor itself a 1 A m^2 magnet saturates a
/// +-5.5 G sensor 5 cm away).
pub fn pegboard(
    rig: &Rig,
    errors: &ErrorModel,
    n: usize,
    layers: usize,
    background_seconds: f64,
    seconds_per_position: f64,
    seed: u64,
) -> Vec<PegReading> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let rate = simulation(rig).rate.si;
    let sensors = rig.sensors.len();
    // The first magnet goes on the pegs.
    let model = truth_model(rig).as_ref();
    let reading = |magnet: Option<&MagnetState>, k: usize, rng: &mut ChaCha8Rng| {
        let s = &rig.sensors[k];
        let magnets: &[(&dyn FieldModel, MagnetState)] = match magnet {
            Some(m) => &[(model, *m)],
            None => &[],
        };
        measure(
            magnets,
            errors.background,
            &s.pose,
            &errors.sensors[k],
            &errors.noise[k],
            rng,
        )
    };
    let samples = |seconds: f64| ((seconds * rate).round() as usize).max(1);
    let (background_samples, position_samples) =
        (samples(background_seconds), samples(seconds_per_position));
    let average = |magnet: Option<&MagnetState>, count: usize, rng: &mut ChaCha8Rng| {
        (0..sensors)
            .map(|k| {
                let mut mean = WindowMean::default();
                for _ in 0..count {
                    mean.add(&reading(magnet, k, rng));
                }
                mean.mean().unwrap_or_default()
            })
            .collect::<Vec<_>>()
    };
    let background = average(None, background_samples, &mut rng);
    let (lo, hi) = (rig.tracking.volume.lo(), rig.tracking.volume.hi());
    let moment = errors.magnet_rotation * rig.magnets[0].direction * rig.magnets[0].strength;
    let mut out = Vec::with_capacity(n * n * layers);
    for layer in 0..layers {
        for iy in 0..n {
            for ix in 0..n {
                let along = |i: usize, a: f64, b: f64| {
                    if n > 1 {
                        a + (b - a) * i as f64 / (n - 1) as f64
                    } else {
                        (a + b) / 2.0
                    }
                };
                let nominal = Vector3::new(
                    along(ix, lo.x, hi.x),
                    along(iy, lo.y, hi.y),
                    lo.z + 0.03 + 0.05 * layer as f64,
                );
                let magnet = MagnetState {
                    position: nominal + errors.magnet_position,
                    moment,
                };
                let measured = average(Some(&magnet), position_samples, &mut rng);
                out.push(PegReading {
                    magnet_position: nominal,
                    fields: measured
                        .iter()
                        .zip(&background)
                        .map(|(m, b)| m - b)
                        .collect(),
                    position_samples,
                    background_samples,
                });
            }
        }
    }
    out
}
