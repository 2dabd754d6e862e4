//! Consistency of both filters on the full state: position, the axis on its re-centred chart,
//! strength and background, each moving as the filter's own process model says (random walks of
//! the configured densities), read by the eight-sensor turning cube with white noise. The
//! normalised estimation error squared (NEES, 9 degrees of freedom) of independent runs at a
//! frame is, for a consistent filter, a mean of chi-square(9) draws: 9 within a band of four
//! standard errors, 4 sqrt(2 * 9 / R) for R runs. Frames of one run are correlated, so each
//! checked frame is a separate test over independent runs.

use magtrack_core::{MagnetState, Rig, SensorReading, Termination};
use magtrack_kalman::{KalmanConfig, KalmanFilter};
use magtrack_tracker::state::{DirectionChart, BACKGROUND_UNIT};
use magtrack_tracker::{Estimator, Tracker};
use nalgebra::{DMatrix, DVector, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const PERIOD_NS: u64 = 8_000_000;
const DT: f64 = 0.008;
/// Process noise densities, SI per s^0.5: position, axis (rad), strength, background.
const Q_POSITION: f64 = 0.01;
const Q_DIRECTION: f64 = 0.05;
const Q_STRENGTH: f64 = 0.01;
const Q_BACKGROUND: f64 = 2e-7;

fn rig() -> Rig {
    magtrack::plugins::link();
    magtrack_fixtures::rigs::config(
        "cube-eight-sensors-turning.toml",
        &[
            ("resolution = \"3 mG\"", "resolution = \"0 mG\""),
            (
                "estimate = [\"position\", \"direction\"]",
                "estimate = [\"position\", \"direction\", \"strength\", \"background\"]",
            ),
        ],
        "",
    )
}

fn config() -> KalmanConfig {
    toml::from_str(&format!(
        "motion = \"constant-position\"\n[process_noise]\nposition = {Q_POSITION}\ndirection = {Q_DIRECTION}\nstrength = {Q_STRENGTH}\nbackground = {Q_BACKGROUND}\n"
    ))
    .unwrap()
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// The true state, moved by one frame of the process model.
#[derive(Clone, Copy)]
struct Truth {
    position: Vector3<f64>,
    direction: Vector3<f64>,
    strength: f64,
    background: Vector3<f64>,
}

impl Truth {
    fn step(&mut self, rng: &mut ChaCha8Rng) {
        let walk = |q: f64, rng: &mut ChaCha8Rng| q * DT.sqrt() * normal(rng);
        self.position += Vector3::from_fn(|_, _| walk(Q_POSITION, rng));
        let chart = DirectionChart::at(&self.direction);
        let (a, b) = (walk(Q_DIRECTION, rng), walk(Q_DIRECTION, rng));
        self.direction = chart.direction(a, b);
        self.strength += walk(Q_STRENGTH, rng);
        self.background += Vector3::from_fn(|_, _| walk(Q_BACKGROUND, rng));
    }

    fn frame(&self, rig: &Rig, rng: &mut ChaCha8Rng) -> Vec<SensorReading> {
        let magnet = MagnetState {
            position: self.position,
            moment: self.direction * self.strength,
        };
        rig.sensors
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let b = rig.magnets[0].model.field(&magnet, &s.pose.position) + self.background;
                let noise = Vector3::from_fn(|_, _| normal(rng) * s.noise.white);
                SensorReading::new(k, s.pose.to_sensor(&b) + noise)
            })
            .collect()
    }
}

/// The error state's error (position, the axis's tangent coordinates in the chart at the
/// estimate, strength and background in the filter's units) and its NEES.
fn nees(filter: &KalmanFilter, pose: &magtrack_core::Pose, truth: &Truth, scale: f64) -> f64 {
    let chart = DirectionChart::at(&pose.direction);
    let (a, b) = chart.coordinates(&truth.direction);
    let mut e = vec![0.0; 9];
    let position = filter.centre(0) - truth.position;
    e[..3].copy_from_slice(position.as_slice());
    e[3] = -a;
    e[4] = -b;
    e[5] = (pose.strength - truth.strength) / scale;
    for c in 0..3 {
        e[6 + c] = (pose.background[c] - truth.background[c]) / BACKGROUND_UNIT;
    }
    let p = DMatrix::from_row_slice(9, 9, filter.covariance());
    let e = DVector::from_vec(e);
    (e.transpose() * p.try_inverse().unwrap() * &e)[(0, 0)]
}

#[test]
fn both_filters_are_consistent_on_the_full_state() {
    let rig = rig();
    let config = config();
    let scale = rig.magnets[0].strength;
    let (runs, frames, checked) = (300usize, 40usize, [5usize, 20, 39]);
    for filter_name in ["ekf", "ukf"] {
        let mut sums = vec![0.0; checked.len()];
        for run in 0..runs {
            let mut rng = ChaCha8Rng::seed_from_u64(1000 + run as u64);
            let tracker = Tracker::new(&rig);
            let n = KalmanFilter::error_dim(tracker.layout(), config.motion);
            let m = 3 * rig.sensors.len();
            let update: Box<dyn magtrack_kalman::Update> = match filter_name {
                "ekf" => Box::new(magtrack_ekf::EkfUpdate::new(n, m)),
                _ => Box::new(magtrack_ukf::UkfUpdate::new(n, m)),
            };
            let mut filter = KalmanFilter::new(tracker, &config, update);
            let mut truth = Truth {
                position: Vector3::new(0.03, -0.02, 0.15),
                direction: Vector3::new(0.3, -0.2, 1.0).normalize(),
                strength: scale,
                background: Vector3::new(2e-5, -1e-5, 4e-5),
            };
            for k in 0..frames {
                if k > 0 {
                    truth.step(&mut rng);
                }
                let readings = truth.frame(&rig, &mut rng);
                let pose = filter.update(k as u64 * PERIOD_NS, &readings)[0];
                assert!(
                    pose.status.is_success(),
                    "{filter_name} run {run} frame {k}: {pose:?}"
                );
                if k > 0 {
                    assert_eq!(pose.status, Termination::Filtered);
                }
                if let Some(i) = checked.iter().position(|&c| c == k) {
                    sums[i] += nees(&filter, &pose, &truth, scale);
                }
            }
        }
        let band = 4.0 * (2.0 * 9.0 / runs as f64).sqrt();
        for (frame, sum) in checked.iter().zip(&sums) {
            let mean = sum / runs as f64;
            eprintln!("{filter_name}: frame {frame}: mean NEES {mean:.3} (9 +- {band:.3})");
            assert!(
                (mean - 9.0).abs() < band,
                "{filter_name} frame {frame}: mean NEES {mean}"
            );
        }
    }
}
