//! No pose is reported good from a frame that cannot determine it or cannot test it: fewer
//! readings than unknowns are not solved (`underdetermined`); a frame that leaves the chi-square
//! test no degree of freedom, on a rig whose full frame has some, is `untested`; on a rig of one
//! sensor, where no frame can be tested, the tracked volume and keep-out alone decide.

use magtrack_core::{MagnetState, Rig, SensorReading, Termination};
use magtrack_tracker::{build_estimator, Estimator, Tracker};
use nalgebra::Vector3;
use std::path::Path;

fn rig(name: &str) -> Rig {
    magtrack::plugins::link();
    Rig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs")
            .join(name),
    )
    .unwrap()
}

/// Exact readings of the rig's magnet at `position` with axis `direction`, of `sensors`.
fn readings(
    rig: &Rig,
    position: Vector3<f64>,
    direction: Vector3<f64>,
    sensors: &[usize],
) -> Vec<SensorReading> {
    let magnet = MagnetState {
        position,
        moment: direction.normalize() * rig.magnets[0].strength,
    };
    sensors
        .iter()
        .map(|&k| {
            let pose = &rig.sensors[k].pose;
            let b = rig.magnets[0].model.field(&magnet, &pose.position);
            SensorReading::new(k, pose.to_sensor(&b))
        })
        .collect()
}

#[test]
fn a_frame_of_fewer_readings_than_unknowns_is_underdetermined() {
    // Position and axis: five unknowns.
    let rig = rig("cube-eight-sensors-turning.toml");
    let at = Vector3::new(0.03, -0.02, 0.15);
    let mut tracker = Tracker::new(&rig);
    let pose = tracker.update(0, &readings(&rig, at, Vector3::z(), &[3]))[0];
    assert_eq!(pose.status, Termination::Underdetermined);
    assert_eq!((pose.sensors, pose.iterations), (1, 0));
    assert!(pose.position.x.is_nan(), "no position: {pose:?}");
    // Two sensors, six readings: solved, one degree of freedom left for the test.
    let pose = tracker.update(1, &readings(&rig, at, Vector3::z(), &[0, 5]))[0];
    assert_eq!((pose.sensors, pose.dof), (2, 1));
    assert_ne!(pose.status, Termination::Underdetermined);
}

#[test]
fn a_frame_with_no_degree_of_freedom_is_untested_unless_the_rig_has_none() {
    // Position only on eight sensors: one sensor's frame fits exactly, and nothing tests it.
    let rig = rig("cube-eight-sensors.toml");
    let at = Vector3::new(0.03, -0.02, 0.15);
    let direction = rig.magnets[0].direction;
    let mut tracker = Tracker::new(&rig);
    tracker.set_guess(at + Vector3::repeat(0.002));
    let pose = tracker.update(0, &readings(&rig, at, direction, &[2]))[0];
    assert_eq!(
        (pose.status, pose.dof, pose.sensors),
        (Termination::Untested, 0, 1)
    );
    assert!(!pose.status.is_success());
    assert!(
        (pose.position - at).norm() < 1e-6,
        "the fit is kept for inspection: {pose:?}"
    );
    // The full frame is tested and passes.
    let all: Vec<usize> = (0..8).collect();
    let pose = tracker.update(1, &readings(&rig, at, direction, &all))[0];
    assert!(pose.status.is_success(), "{pose:?}");
    // The seed rig: one sensor, no frame can ever be tested: converged inside the volume is good.
    let seed = rig_seed();
    let at = Vector3::new(0.0, 0.0, 0.12);
    let mut tracker = Tracker::new(&seed);
    tracker.set_guess(at + Vector3::repeat(0.002));
    let pose = tracker.update(0, &readings(&seed, at, seed.magnets[0].direction, &[0]))[0];
    assert!(pose.status.is_success() && pose.dof == 0, "{pose:?}");
}

fn rig_seed() -> Rig {
    rig("seed-one-sensor.toml")
}

/// A Kalman filter re-acquires through the tracker: it does not start from a frame the tracker
/// could not determine or test.
#[test]
fn filters_start_only_from_frames_that_determine_and_test_the_pose() {
    let base = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors-turning.toml"),
    )
    .unwrap();
    for filter in ["ekf", "ukf"] {
        let text = format!("{base}\n[estimator]\ntype = \"{filter}\"\n");
        magtrack::plugins::link();
        let rig = Rig::parse(&text, Path::new("turning.toml")).unwrap();
        let mut estimator = build_estimator(&rig, None, Tracker::new(&rig)).unwrap();
        let at = Vector3::new(0.03, -0.02, 0.15);
        let axis = Vector3::new(0.2, 0.1, 1.0);
        let pose = estimator.update(0, &readings(&rig, at, axis, &[4]))[0];
        assert_eq!(pose.status, Termination::Underdetermined, "{filter}");
        let all: Vec<usize> = (0..8).collect();
        let pose = estimator.update(8_000_000, &readings(&rig, at, axis, &all))[0];
        assert!(pose.status.is_success(), "{filter}: {pose:?}");
        assert!((pose.position - at).norm() < 1e-4, "{filter}: {pose:?}");
    }
}

/// Sensors placed metres away (metres written for centimetres): exact readings fit, converge,
/// and pass the chi-square test, but the data locate the magnet no better than kilometres; such
/// a pose is not reported good.
#[test]
fn a_pose_located_no_better_than_the_tracked_volume_is_rejected() {
    magtrack::plugins::link();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let far = text
        .replace("\"20 cm\"", "\"20 m\"")
        .replace("\"-20 cm\"", "\"-20 m\"");
    assert_ne!(far, text);
    let near = Rig::parse(&text, &path).unwrap();
    let far = Rig::parse(&far, &path).unwrap();
    let at = Vector3::new(0.03, -0.02, 0.15);
    let all: Vec<usize> = (0..8).collect();
    for (rig, good) in [(&near, true), (&far, false)] {
        let mut tracker = Tracker::new(rig);
        tracker.set_guess(at + Vector3::repeat(0.002));
        let pose = tracker.update(0, &readings(rig, at, rig.magnets[0].direction, &all))[0];
        assert_eq!(pose.status.is_success(), good, "{pose:?}");
        if !good {
            assert_eq!(pose.status, Termination::Rejected, "{pose:?}");
        }
    }
}
