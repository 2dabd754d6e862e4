//! The Kalman filters on simulated motion: consistency (NEES over Monte-Carlo runs inside its
//! 95 % chi-square band), accuracy against frame-by-frame least squares when the process noise
//! is right, and a jump of the magnet gated, re-acquired and tracked again.

use magtrack_core::{MagnetState, Rig, SensorReading, Termination};
use magtrack_ekf::EkfUpdate;
use magtrack_kalman::{KalmanConfig, KalmanFilter};
use magtrack_tracker::gate::chi_square_quantile;
use magtrack_tracker::{Estimator, Tracker};
use magtrack_ukf::UkfUpdate;
use nalgebra::{Matrix2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::path::Path;

/// The eight-sensor cube, position only, with white Gaussian noise and nothing else (the
/// filter's model of the readings is then exact).
fn cube() -> Rig {
    magtrack::plugins::link();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors.toml");
    let text = std::fs::read_to_string(&path).unwrap().replace(
        "noise = { white = \"1 mG\", resolution = \"3 mG\" }",
        "noise = { white = \"1 mG\", resolution = \"0 mG\" }",
    );
    assert!(!text.contains("resolution = \"3 mG\""));
    Rig::parse(&text, &path).unwrap()
}

/// The readings of `rig`'s sensors for the first magnet at `position` (nominal moment), with
/// each sensor's white noise.
fn frame(rig: &Rig, position: &Vector3<f64>, rng: &mut ChaCha8Rng) -> Vec<SensorReading> {
    let magnet = &rig.magnets[0];
    let state = MagnetState {
        position: *position,
        moment: magnet.direction * magnet.strength,
    };
    rig.sensors
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let field = s
                .pose
                .to_sensor(&magnet.model.field(&state, &s.pose.position));
            let noise = Vector3::from_fn(|_, _| {
                let e: f64 = StandardNormal.sample(rng);
                e * s.noise.white
            });
            SensorReading::new(k, field + noise)
        })
        .collect()
}

const RATE: f64 = 125.0;
/// The frames' spacing at [`RATE`], ns.
const PERIOD_NS: u64 = 8_000_000;

/// Acceleration density of the simulated motion and of the filter, m/s^1.5 (a run of 1.6 s then
/// stays inside the cube's workspace).
const Q: f64 = 0.02;

fn config(q: f64) -> KalmanConfig {
    let mut text = format!("motion = \"constant-velocity\"\ninitial_velocity = {Q}\n");
    text.push_str(&format!("[process_noise]\nposition = {q}\n"));
    toml::from_str(&text).unwrap()
}

fn ekf(rig: &Rig, config: &KalmanConfig) -> KalmanFilter {
    let tracker = Tracker::new(rig);
    let n = KalmanFilter::error_dim(tracker.layout(), config.motion);
    let m = 3 * rig.sensors.len();
    KalmanFilter::new(tracker, config, Box::new(EkfUpdate::new(n, m)))
}

fn ukf(rig: &Rig, config: &KalmanConfig) -> KalmanFilter {
    let tracker = Tracker::new(rig);
    let n = KalmanFilter::error_dim(tracker.layout(), config.motion);
    let m = 3 * rig.sensors.len();
    KalmanFilter::new(tracker, config, Box::new(UkfUpdate::new(n, m)))
}

/// One run of nearly-constant-velocity motion drawn from the filter's own model (per axis, the
/// exact discrete noise q^2 [dt^3/3 dt^2/2; dt^2/2 dt]); the initial velocity from N(0, Q^2).
fn path(frames: usize, rng: &mut ChaCha8Rng) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let dt = 1.0 / RATE;
    let cov = Matrix2::new(dt.powi(3) / 3.0, dt.powi(2) / 2.0, dt.powi(2) / 2.0, dt) * (Q * Q);
    let l = cov.cholesky().unwrap().l();
    let normal = |rng: &mut ChaCha8Rng| -> f64 { StandardNormal.sample(rng) };
    let mut p = Vector3::new(0.02, -0.01, 0.16);
    let mut v = Vector3::from_fn(|_, _| Q * normal(rng));
    let mut out = Vec::with_capacity(frames);
    for _ in 0..frames {
        out.push((p, v));
        for c in 0..3 {
            let w = l * nalgebra::Vector2::new(normal(rng), normal(rng));
            p[c] += v[c] * dt + w[0];
            v[c] += w[1];
        }
    }
    out
}

/// The 97.5 % point of the standard normal.
const Z_975: f64 = 1.959964;

/// The chi-square quantile with `dof` degrees of freedom at the normal quantile `z`, by Wilson and
/// Hilferty's cube-root approximation (relative error under 1e-4 at 300 degrees of freedom).
fn wilson_hilferty(dof: usize, z: f64) -> f64 {
    let k = dof as f64;
    k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3)
}

/// NEES of the position-velocity error state over R = 50 Monte-Carlo runs of 200 frames: the
/// average over the runs at each frame, R times which is chi-square with 6 R degrees of freedom
/// for a consistent filter, lies in its two-sided 95 % band [5.08, 7.00] at the frames; a
/// consistent filter's average leaves it at about 5 % of them, and the test allows 15 %
/// (the frames are correlated). Its mean over the frames lies within 10 % of 6.
#[test]
fn the_ekf_is_consistent_on_constant_velocity_motion() {
    let rig = cube();
    let (runs, frames) = (50usize, 200usize);
    let config = config(Q);
    let mut nees = vec![0.0; frames];
    for run in 0..runs {
        let mut rng = ChaCha8Rng::seed_from_u64(100 + run as u64);
        let mut filter = ekf(&rig, &config);
        for (k, (p, v)) in path(frames, &mut rng).iter().enumerate() {
            let readings = frame(&rig, p, &mut rng);
            let pose = filter.update(k as u64 * PERIOD_NS, &readings)[0];
            assert!(pose.status.is_success(), "run {run} frame {k}: {pose:?}");
            let e: Vec<f64> = (filter.centre(0) - p)
                .iter()
                .chain((filter.velocity(0) - v).iter())
                .copied()
                .collect();
            // The first frame is the frame-by-frame solve (no velocity yet): counted from the
            // first update on.
            if k == 0 {
                continue;
            }
            let covariance = nalgebra::DMatrix::from_row_slice(6, 6, filter.covariance());
            let e = nalgebra::DVector::from_vec(e);
            let inverse = covariance.try_inverse().unwrap();
            nees[k] += (e.transpose() * inverse * &e)[(0, 0)] / runs as f64;
        }
    }
    let dof = 6 * runs;
    let (low, high) = (
        wilson_hilferty(dof, -Z_975) / runs as f64,
        wilson_hilferty(dof, Z_975) / runs as f64,
    );
    assert!(
        (low - 5.08).abs() < 0.01 && (high - 7.00).abs() < 0.01,
        "{low} {high}"
    );
    let outside = nees[1..]
        .iter()
        .filter(|n| !(low..=high).contains(*n))
        .count() as f64
        / (frames - 1) as f64;
    let mean = nees[1..].iter().sum::<f64>() / (frames - 1) as f64;
    println!(
        "NEES: mean {mean:.3}, {:.1} % of frames outside [{low:.2}, {high:.2}]",
        100.0 * outside
    );
    assert!(outside <= 0.15, "{:.1} % outside the band", 100.0 * outside);
    // The frames' averages are correlated: the mean over frames has at most the spread of one
    // frame's average, sqrt(2 * 6 / R); four of it.
    assert!(
        (mean - 6.0).abs() < 4.0 * (12.0 / runs as f64).sqrt(),
        "mean NEES {mean}"
    );
    let quoted = format!(
        "averages {mean:.2}\nand lies in its 95 % band [5.08, 7.00] at {:.0} % of the frames",
        100.0 * (1.0 - outside)
    );
    assert!(
        magtrack_fixtures::readme::docs("estimators.md").contains(&quoted),
        "docs/estimators.md: {quoted}"
    );
}

/// On the same motion and readings, the EKF and UKF with the right process noise beat the
/// frame-by-frame solve's RMS position error (20 runs of 200 frames), and a filter told the
/// motion is 100 times stiffer than it is lags behind and does worse than the right one.
#[test]
fn with_the_right_process_noise_the_filters_beat_frame_by_frame() {
    let rig = cube();
    let (runs, frames) = (20usize, 200usize);
    let right = config(Q);
    let stiff = config(Q / 100.0);
    let mut se = [0.0f64; 4];
    for run in 0..runs {
        let mut rng = ChaCha8Rng::seed_from_u64(500 + run as u64);
        let mut estimators: Vec<Box<dyn Estimator>> = vec![
            Box::new(Tracker::new(&rig)),
            Box::new(ekf(&rig, &right)),
            Box::new(ukf(&rig, &right)),
            Box::new(ekf(&rig, &stiff)),
        ];
        for (k, (p, _)) in path(frames, &mut rng).iter().enumerate() {
            let readings = frame(&rig, p, &mut rng);
            for (estimator, se) in estimators.iter_mut().zip(se.iter_mut()) {
                let pose = estimator.update(k as u64 * PERIOD_NS, &readings)[0];
                *se += (pose.position - p).norm_squared();
            }
        }
    }
    let rms = se.map(|s| (s / (runs * frames) as f64).sqrt() * 1e3);
    println!(
        "RMS mm: frame-by-frame {:.4}, ekf {:.4}, ukf {:.4}, ekf too stiff {:.4}",
        rms[0], rms[1], rms[2], rms[3]
    );
    assert!(
        rms[1] < 0.8 * rms[0],
        "ekf {} vs frame-by-frame {}",
        rms[1],
        rms[0]
    );
    assert!(
        rms[2] < 0.8 * rms[0],
        "ukf {} vs frame-by-frame {}",
        rms[2],
        rms[0]
    );
    assert!(
        rms[3] > rms[1],
        "a filter too stiff for the motion did not do worse"
    );
    // docs/estimators.md quotes these figures as printed (the runs are seeded).
    let quoted = format!(
        "EKF and UKF reach {:.2} mm RMS where frame-by-frame LM has {:.2} mm, and a filter told 1/100 of the\nprocess noise does worse ({:.2} mm",
        rms[1], rms[0], rms[3]
    );
    assert!(
        (rms[1] - rms[2]).abs() < 0.005,
        "docs/estimators.md gives one figure for both"
    );
    assert!(
        magtrack_fixtures::readme::docs("estimators.md").contains(&quoted),
        "docs/estimators.md: {quoted}"
    );
}

/// The magnet held still at A for 100 frames, then lifted and put down 10 cm away: the jump's
/// frames are gated (their innovation is far beyond its gate): two report `gated`, the third
/// (`reacquire_after` = 3 in a row) re-acquires through the frame-by-frame tracker, and then the
/// filter tracks again: from N = 3 frames after the jump on, every pose is converged and B within
/// its own 1 - 1e-6 error ellipsoid about B.
#[test]
fn a_jump_is_gated_reacquired_and_tracked_again_within_three_frames() {
    let rig = cube();
    let config = config(Q);
    assert_eq!(config.reacquire_after, 3);
    let limit = chi_square_quantile(3, 1e-6);
    let (a, b) = (
        Vector3::new(0.0, -0.05, 0.15),
        Vector3::new(0.0, 0.05, 0.15),
    );
    for (name, mut filter) in [("ekf", ekf(&rig, &config)), ("ukf", ukf(&rig, &config))] {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for k in 0..200 {
            let truth = if k < 100 { a } else { b };
            let readings = frame(&rig, &truth, &mut rng);
            let pose = filter.update(k as u64 * PERIOD_NS, &readings)[0];
            match k {
                0..100 => assert!(pose.status.is_success(), "{name} {k}: {pose:?}"),
                100 | 101 => assert_eq!(pose.status, Termination::Gated, "{name} {k}"),
                _ => {
                    assert!(pose.status.is_success(), "{name} {k}: {pose:?}");
                    let e = pose.position - truth;
                    let c = pose.covariance.fixed_view::<3, 3>(0, 0).into_owned();
                    let distance = (e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)];
                    assert!(distance < limit, "{name} {k}: {distance} {pose:?}");
                    if k > 102 {
                        assert_eq!(pose.status, Termination::Filtered, "{name} {k}");
                    }
                }
            }
        }
        // Frames 100, 101 and 102: the third gated in a row is the one that re-acquires.
        assert_eq!(filter.gated(), 3, "{name}");
    }
}

/// A frame older than the filter's last (the clock stepped back, or a frame out of order) is
/// neither a step back in time nor, by an unsigned difference wrapping around, one of 584 years:
/// `predict` moves nothing for it, and `update` starts the filter again from it (the
/// frame-by-frame solve warm from the estimate), since the motion model cannot bridge it.
/// Fused as if it were now, a clock stepped back by a second made every later frame a
/// standstill and its poses `filtered` many sigma off.
#[test]
fn a_frame_older_than_the_last_restarts_the_filter_at_its_time() {
    let rig = cube();
    let config = config(Q);
    let start = 2_000_000_000;
    for (name, mut filter) in [("ekf", ekf(&rig, &config)), ("ukf", ukf(&rig, &config))] {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let path = path(200, &mut rng);
        let at = |k: usize| start + k as u64 * PERIOD_NS;
        for (k, (p, _)) in path[..100].iter().enumerate() {
            let pose = filter.update(at(k), &frame(&rig, p, &mut rng))[0];
            assert!(pose.status.is_success(), "{name} {k}: {pose:?}");
        }
        let latest = filter.predict(at(99))[0];
        let predicted = filter.predict(at(97))[0];
        assert_eq!(predicted.t_ns, at(97), "{name}");
        assert_eq!(
            predicted.position, latest.position,
            "{name}: moved for an older frame"
        );
        // The clock steps back by a second and the motion goes on: every pose within 5 sigma
        // (the position's NEES, 3 degrees of freedom, under 25).
        let mut statuses = Vec::new();
        for (k, (p, _)) in path.iter().enumerate().skip(100) {
            let pose = filter.update(at(k) - 1_000_000_000, &frame(&rig, p, &mut rng))[0];
            statuses.push(pose.status);
            assert!(pose.status.is_success(), "{name} {k}: {pose:?}");
            let n = KalmanFilter::error_dim(filter_layout(&rig), config.motion);
            let p3 = nalgebra::Matrix3::from_fn(|i, j| filter.covariance()[i * n + j]);
            let error = filter.centre(0) - p;
            let nees = error.dot(&(p3.try_inverse().unwrap() * error));
            assert!(nees < 25.0, "{name} {k}: NEES {nees}");
        }
        assert_ne!(statuses[0], Termination::Filtered, "{name}: started again");
        assert!(
            statuses[1..].iter().all(|s| *s == Termination::Filtered),
            "{name}: {statuses:?}"
        );
    }
}

fn filter_layout(rig: &Rig) -> magtrack_tracker::state::Layout {
    Tracker::new(rig).layout()
}

/// Every layout with both filters: the axis swinging 60 degrees (5-DOF), the full state (axis,
/// strength and background: 9-DOF) and two magnets tracked jointly (5-DOF each), on the
/// eight-sensor rigs in the tree, each simulated (3 trials x 3000 poses) and compared with
/// frame-by-frame tracking on the same readings: no frame is gated, the filters refuse no more
/// frames than frame-by-frame does (none with one magnet; with two, the probe's path passes
/// within the 1 cm keep-out of the reference magnet at about frame 1115, where both refuse, and
/// frame-by-frame refuses more as ambiguous, where continuity lets the filters go on), and the
/// filters' RMS error is below frame-by-frame's.
#[test]
fn every_layout_is_filtered_several_magnets_included() {
    magtrack::plugins::link();
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let turning = configs.join("cube-eight-sensors-turning.toml");
    let text = std::fs::read_to_string(&turning).unwrap();
    let five = "estimate = [\"position\", \"direction\"]";
    assert!(text.contains(five));
    let full = text.replacen(
        five,
        "estimate = [\"position\", \"direction\", \"strength\", \"background\"]",
        1,
    );
    let two = configs.join("cube-eight-sensors-two-magnets.toml");
    for (name, rig) in [
        ("5-DOF", Rig::load(&turning).unwrap()),
        ("9-DOF", Rig::parse(&full, &turning).unwrap()),
        ("two magnets", Rig::load(&two).unwrap()),
    ] {
        let mut rig = rig;
        rig.section_mut::<magtrack_sim::SimulationConfig>().trials = 3;
        let errors = magtrack_sim::ErrorModel::from_rig(&rig);
        let results =
            magtrack_sim::compare(&rig, &errors, &["frame-by-frame", "ekf", "ukf"], &|| {})
                .unwrap();
        let rms = |i: usize| results[i].report.total.rms_error;
        for (i, result) in results.iter().enumerate().skip(1) {
            let failed = result.report.total.failed;
            assert!(
                failed <= results[0].report.total.failed,
                "{name} {}: {failed} failed",
                result.estimator
            );
            if rig.magnets.len() == 1 {
                assert_eq!(failed, 0, "{name} {}", result.estimator);
            }
            assert_eq!(result.gated, 0.0, "{name} {}", result.estimator);
            let (filtered, frame_by_frame) = (rms(i), rms(0));
            assert!(
                filtered < frame_by_frame,
                "{name} {}: {filtered} vs {frame_by_frame}",
                result.estimator
            );
        }
    }
}
