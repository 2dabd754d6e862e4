//! How the magnet's axis is reported: with the strength estimated, (u, s) and (-u, -s) give the
//! same field, so a solve that ends with a negative strength is reported along -u with it
//! positive (by the tracker and both filters), and the axis's covariance is that of the chart
//! centred on the reported axis, not on where the solve started, so that its sigma agrees with
//! the spread of the estimates.

use magtrack_core::{MagnetState, Rig};
use magtrack_fixtures::rigs::{self, exact_readings, measured_readings};
use magtrack_sim::ErrorModel;
use magtrack_tracker::state::{axis_rotation, DirectionChart};
use magtrack_tracker::{build_estimator, Estimator, Tracker};
use nalgebra::{Matrix2, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The turning cube (eight sensors, position and axis) with `estimate`, white noise only, and
/// `extra` appended.
fn rig(estimate: &str, extra: &str) -> Rig {
    magtrack::plugins::link();
    let estimate = format!("estimate = {estimate}");
    rigs::config(
        "cube-eight-sensors-turning.toml",
        &[
            ("resolution = \"3 mG\"", "resolution = \"0 mG\""),
            ("estimate = [\"position\", \"direction\"]", &estimate),
        ],
        extra,
    )
}

/// A unit axis `degrees` from +z, the rig's nominal axis (where the first solve starts).
fn tilted(degrees: f64) -> Vector3<f64> {
    let a = degrees.to_radians();
    Vector3::new(a.sin() * 0.8, a.sin() * 0.6, a.cos())
}

#[test]
fn an_axis_far_from_the_start_is_reported_with_the_strength_positive() {
    let estimate = "[\"position\", \"direction\", \"strength\"]";
    for estimator in [
        "",
        "[estimator]\ntype = \"ekf\"",
        "[estimator]\ntype = \"ukf\"",
    ] {
        let rig = rig(estimate, estimator);
        let strength = rig.magnets[0].strength;
        for degrees in [120.0, 180.0] {
            let axis = tilted(degrees);
            let magnet = MagnetState {
                position: Vector3::new(0.04, -0.03, 0.18),
                moment: axis * strength,
            };
            let mut e = build_estimator(&rig, None, Tracker::new(&rig)).unwrap();
            for k in 0..5u64 {
                let pose = e.update(k * 8_000_000, &exact_readings(&rig, &magnet))[0];
                let name = format!("{estimator:?} at {degrees} deg, frame {k}");
                assert!(pose.status.is_success(), "{name}: {pose:?}");
                // Exact readings: within 1.4 mrad and 1 % (a filter moves from its prior by steps).
                assert!(pose.direction.dot(&axis) > 1.0 - 1e-6, "{name}: {pose:?}");
                assert!(
                    (pose.strength / strength - 1.0).abs() < 1e-2,
                    "{name}: {pose:?}"
                );
                // What OpenIGTLink sends: the magnet's z axis taken to the axis.
                assert!((axis_rotation(&pose.direction) * Vector3::z() - axis).norm() < 2e-3);
            }
            // The probe put down the other way up: the filters refuse the jump, then
            // re-acquire; every estimator ends on the new axis with the strength positive.
            let turned = MagnetState {
                moment: -magnet.moment,
                ..magnet
            };
            let mut last = None;
            for k in 5..20u64 {
                last = Some(e.update(k * 8_000_000, &exact_readings(&rig, &turned))[0]);
            }
            let pose = last.unwrap();
            assert!(pose.status.is_success(), "{estimator:?}: {pose:?}");
            assert!(
                pose.direction.dot(&-axis) > 1.0 - 1e-6,
                "{estimator:?}: {pose:?}"
            );
            assert!(pose.strength > 0.0, "{estimator:?}: {pose:?}");
        }
    }
}

/// The angle error in the chart centred on the reported axis, and its covariance block.
fn angle_error(pose: &magtrack_core::Pose, truth: &Vector3<f64>) -> (Vector2<f64>, Matrix2<f64>) {
    let chart = DirectionChart::at(&pose.direction);
    let (a, b) = chart.coordinates(truth);
    let c = pose.covariance.fixed_view::<2, 2>(3, 3).into_owned();
    (-Vector2::new(a, b), c)
}

/// After acquisitions whose solves start 30, 45 and 55 degrees from the axis, the reported
/// covariance of the axis describes the spread of the estimates: the mean of the normalised
/// squared error (2 degrees of freedom) is 2 within four standard errors of the mean (2 / sqrt n
/// for a chi-square of 2). Taken in the chart where the solve started, the covariance was 1.25,
/// 1.75 and 2.5 times too large there, a mean of 1.6, 1.1 and 0.8.
#[test]
fn the_reported_angle_sigma_agrees_with_the_spread_after_acquisitions_from_far() {
    let rig = rig("[\"position\", \"direction\"]", "");
    let errors = ErrorModel::from_rig(&rig);
    let strength = rig.magnets[0].strength;
    let truth = tilted(20.0);
    let magnet = MagnetState {
        position: Vector3::new(0.02, 0.05, 0.16),
        moment: truth * strength,
    };
    let n = 1000;
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut means: Vec<String> = Vec::new();
    for start_degrees in [30.0, 45.0, 55.0] {
        // Turned away from the truth about an axis perpendicular to it.
        let away = nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(truth.cross(&Vector3::x())),
            f64::to_radians(start_degrees),
        ) * truth;
        let (mut nees, mut angle_sq, mut sigma_sq) = (0.0, 0.0, 0.0);
        for trial in 0..n {
            let readings = measured_readings(&rig, &magnet, &errors, &mut rng);
            let mut tracker = Tracker::new(&rig);
            tracker.hold(0, magnet.position + Vector3::repeat(0.003), away, strength);
            let pose = tracker.update(trial, &readings)[0];
            assert!(pose.status.is_success(), "{pose:?}");
            let (e, c) = angle_error(&pose, &truth);
            nees += e.dot(&(c.try_inverse().unwrap() * e));
            angle_sq += e.norm_squared();
            sigma_sq += pose.sigma_direction().powi(2);
        }
        let mean = nees / n as f64;
        let band = 4.0 * 2.0 / (n as f64).sqrt();
        eprintln!(
            "start {start_degrees} deg away: mean NEES {mean:.3} (2 +- {band:.3}), RMS angle {:.4} deg, reported sigma {:.4} deg",
            (angle_sq / n as f64).sqrt().to_degrees(),
            (sigma_sq / n as f64).sqrt().to_degrees()
        );
        assert!(
            (mean - 2.0).abs() < band,
            "start {start_degrees} deg: {mean}"
        );
        means.push(format!("{mean:.2}"));
    }
    // docs/tracking.md quotes them as printed (the trials are seeded).
    let quoted = format!("mean NEES is {} against 2 +- 0.25", means.join(", "));
    assert!(
        magtrack_fixtures::readme::docs("tracking.md").contains(&quoted),
        "docs/tracking.md: {quoted}"
    );
}
