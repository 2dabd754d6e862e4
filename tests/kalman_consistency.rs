//! Consistency of both filters on the full state: position, the axis on its re-centred chart,
//! strength and background, each moving as the filter's own process model says (random walks of
//! the configured densities), read by the eight-sensor turning cube with white noise. The
//! normalised estimation error squared (NEES, 9 degrees of freedom) of independent runs at a
//! frame is, for a consistent filter, a mean of chi-square(9) draws: 9 within a band of four
//! standard errors, 4 sqrt(2 * 9 / R) for R runs. Frames of one run are correlated, so each
//! checked frame is a separate test over independent runs. A filter whose first pose was acquired
//! passes the same test as one started at the truth.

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

/// The rig, its magnet's nominal axis (where every solve starts the axis) `direction`.
fn rig(direction: [f64; 3]) -> Rig {
    magtrack::plugins::link();
    let direction = format!("direction = {direction:?}");
    magtrack_fixtures::rigs::config(
        "cube-eight-sensors-turning.toml",
        &[
            ("direction = [0, 0, 1]", direction.as_str()),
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

/// Where a run starts: the truth's first axis, the rig's nominal axis (the first solve's), and the
/// first solve's position (None: the rig's initial guess).
struct Start {
    truth_axis: Vector3<f64>,
    nominal_axis: [f64; 3],
    guess: Option<Vector3<f64>>,
}

/// The start of the full-state test: the axis 20 degrees from the nominal one, the rig's guess.
const DEFAULT_AXIS: [f64; 3] = [0.3, -0.2, 1.0];

/// Mean NEES over `runs` independent runs at each of the `checked` frames, of filter
/// `filter_name` started at `start`; and in how many runs that first solve was refused and the
/// pose acquired over the tracked volume.
fn mean_nees(
    filter_name: &str,
    runs: usize,
    checked: &[usize],
    start: &Start,
) -> (Vec<f64>, usize) {
    let rig = rig(start.nominal_axis);
    let config = config();
    let scale = rig.magnets[0].strength;
    let frames = checked.iter().max().unwrap() + 1;
    let mut sums = vec![0.0; checked.len()];
    let mut acquired = 0;
    for run in 0..runs {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + run as u64);
        let mut truth = Truth {
            position: Vector3::new(0.03, -0.02, 0.15),
            direction: start.truth_axis.normalize(),
            strength: scale,
            background: Vector3::new(2e-5, -1e-5, 4e-5),
        };
        let mut tracker = Tracker::new(&rig);
        if let Some(guess) = start.guess {
            tracker.set_guess(guess);
        }
        let n = KalmanFilter::error_dim(tracker.layout(), config.motion);
        let m = 3 * rig.sensors.len();
        let update: Box<dyn magtrack_kalman::Update> = match filter_name {
            "ekf" => Box::new(magtrack_ekf::EkfUpdate::new(n, m)),
            _ => Box::new(magtrack_ukf::UkfUpdate::new(n, m)),
        };
        let mut filter = KalmanFilter::new(tracker, &config, update);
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
            if k == 0 {
                acquired += (filter.acquisitions().0 > 0) as usize;
            } else {
                assert_eq!(pose.status, Termination::Filtered);
            }
            if let Some(i) = checked.iter().position(|&c| c == k) {
                sums[i] += nees(&filter, &pose, &truth, scale);
            }
        }
    }
    (sums.iter().map(|s| s / runs as f64).collect(), acquired)
}

/// Four standard errors of a mean of `runs` chi-square(9) draws.
fn band(runs: usize) -> f64 {
    4.0 * (2.0 * 9.0 / runs as f64).sqrt()
}

#[test]
fn both_filters_are_consistent_on_the_full_state() {
    let (runs, checked) = (300usize, [5usize, 20, 39]);
    for filter_name in ["ekf", "ukf"] {
        let start = Start {
            truth_axis: Vector3::from(DEFAULT_AXIS),
            nominal_axis: [0.0, 0.0, 1.0],
            guess: None,
        };
        let (means, _) = mean_nees(filter_name, runs, &checked, &start);
        for (frame, mean) in checked.iter().zip(&means) {
            eprintln!(
                "{filter_name}: frame {frame}: mean NEES {mean:.3} (9 +- {:.3})",
                band(runs)
            );
            assert!(
                (mean - 9.0).abs() < band(runs),
                "{filter_name} frame {frame}: mean NEES {mean}"
            );
        }
    }
}

/// A filter whose first pose was acquired (the warm-started solve from a far guess refused, the
/// tracked volume searched, the axis started 50 degrees from the truth's) starts from that pose's
/// covariance transported into the chart at its estimate: it passes the same NEES test as one
/// whose first solve started at the true position and axis. (In the chart where the solve started,
/// 45 degrees away, the axis sigma was 1.75 times too large: issue 19, item 4.)
#[test]
fn a_filter_started_from_an_acquired_pose_is_as_consistent_as_one_started_at_the_truth() {
    let (runs, checked) = (300usize, [0usize, 1, 5, 20]);
    let axis = Vector3::new(50f64.to_radians().sin(), 0.0, 50f64.to_radians().cos());
    let truth = Vector3::new(0.03, -0.02, 0.15);
    let at_truth = Start {
        truth_axis: axis,
        nominal_axis: [axis.x, axis.y, axis.z],
        guess: Some(truth),
    };
    // Metres outside the tracked volume, where the field's gradient is too small for the solve to
    // come back from: the first pose can only be acquired.
    let acquired_start = Start {
        truth_axis: axis,
        nominal_axis: [0.0, 0.0, 1.0],
        guess: Some(Vector3::new(3.0, 3.0, 3.0)),
    };
    for filter_name in ["ekf", "ukf"] {
        let (from_truth, none) = mean_nees(filter_name, runs, &checked, &at_truth);
        let (from_far, acquired) = mean_nees(filter_name, runs, &checked, &acquired_start);
        eprintln!("{filter_name}: acquired in {acquired} of {runs} runs from the far guess, {none} from the truth");
        assert_eq!(
            none, 0,
            "{filter_name}: a solve started at the truth was refused"
        );
        assert_eq!(
            acquired, runs,
            "{filter_name}: the far guess did not need acquisition"
        );
        for (i, frame) in checked.iter().enumerate() {
            eprintln!(
                "{filter_name}: frame {frame}: mean NEES from the truth {:.3}, acquired {:.3} (9 +- {:.3})",
                from_truth[i], from_far[i], band(runs)
            );
            for (start, mean) in [("truth", from_truth[i]), ("acquired pose", from_far[i])] {
                assert!(
                    (mean - 9.0).abs() < band(runs),
                    "{filter_name} started from the {start}: frame {frame}: mean NEES {mean}"
                );
            }
        }
    }
}
