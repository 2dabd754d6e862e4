//! A session against the estimator it wraps, and the events and counts of a stream that
//! misbehaves: sensors late, silent, restarted, out of order, unknown.

use magtrack_core::{MagnetState, Pose, Rig, SensorReading};
use magtrack_session::{Assembly, Event, Expected, FramePolicy, Intake, Sample, Session};
use magtrack_tracker::{Estimator, Tracker};
use nalgebra::Vector3;
use std::cell::Cell;
use std::path::Path;
use std::sync::Arc;

const RIG: &str = r#"
name = "session-test"

[[magnets]]
position = ["0 cm", "0 cm", "12 cm"]
direction = [0, 0, 1]
model = { type = "dipole", moment = "0.5 A m^2" }

[[sensors]]
id = "a"
position = ["-3 cm", "0 cm", "0 cm"]
noise = { white = "1 mG" }
driver = { type = "serial", port = "/dev/ttyACM0", unit = "uT" }

[[sensors]]
id = "b"
position = ["3 cm", "0 cm", "0 cm"]
noise = { white = "1 mG" }
driver = { type = "serial", port = "/dev/ttyACM0", unit = "uT" }

[[sensors]]
id = "c"
position = ["0 cm", "4 cm", "0 cm"]
noise = { white = "1 mG" }
driver = { type = "serial", port = "/dev/ttyACM0", unit = "uT" }

[tracking]
initial_guess = ["0 cm", "0 cm", "12 cm"]
"#;

const MS: u64 = 1_000_000;

fn rig() -> Arc<Rig> {
    magtrack_dipole::link();
    magtrack_lm::link();
    magtrack_serial::link();
    Arc::new(Rig::parse(RIG, Path::new("session-test.toml")).unwrap_or_else(|e| panic!("{e}")))
}

/// Every sensor's exact reading (sensor frame) of the magnet at `position`.
fn readings(rig: &Rig, position: Vector3<f64>) -> Vec<SensorReading> {
    let state = MagnetState {
        position,
        moment: Vector3::new(0.0, 0.0, 0.5),
    };
    rig.sensors
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let b = rig.magnets[0].model.field(&state, &s.pose.position);
            SensorReading::new(k, s.pose.to_sensor(&b))
        })
        .collect()
}

fn path(i: usize) -> Vector3<f64> {
    let t = i as f64 * 0.1;
    Vector3::new(
        0.03 * t.sin(),
        0.02 * (1.3 * t).cos(),
        0.12 + 0.01 * t.sin(),
    )
}

fn sample(sensor: usize, sequence: u64, t_ns: u64, field: Vector3<f64>) -> Sample {
    Sample {
        sensor,
        sequence: Some(sequence),
        t_ns,
        field,
    }
}

/// The frames a file gives, its samples in any order within a frame: the same poses, to the
/// bit, as the estimator given each frame whole.
#[test]
fn a_session_gives_the_poses_its_estimator_gives_frame_by_frame() {
    let rig = rig();
    let mut direct = Tracker::new(&rig);
    let mut expected = Vec::new();
    for i in 0..30 {
        let t_ns = 1_000 * MS + i as u64 * 8 * MS;
        expected.push(direct.update(t_ns, &readings(&rig, path(i)))[0]);
    }
    let mut session = Session::new(rig.clone(), Assembly::same_time()).unwrap();
    let mut got: Vec<Pose> = Vec::new();
    let mut out = |pose: &Pose, frame: &magtrack_session::Frame| {
        assert_eq!(frame.readings.len(), 3);
        got.push(*pose);
    };
    for i in 0..30 {
        let t_ns = 1_000 * MS + i as u64 * 8 * MS;
        let mut frame = readings(&rig, path(i));
        // Arrival order is not sensor order.
        frame.rotate_left(i % 3);
        for r in &frame {
            let s = Sample {
                sensor: r.sensor,
                sequence: None,
                t_ns,
                field: r.field,
            };
            assert_eq!(session.push(&s, t_ns, &mut out), Intake::Accepted);
            session.tick(t_ns, &mut out);
        }
    }
    session.finish(&mut out);
    assert_eq!(got.len(), 30);
    for (i, (g, e)) in got.iter().zip(&expected).enumerate() {
        // To the bit (Debug prints every f64 exactly; NaN, a state not estimated, is no
        // equal of itself).
        assert_eq!(format!("{g:?}"), format!("{e:?}"), "pose {i}");
        assert!(g.status.is_success(), "pose {i}: {:?}", g.status);
    }
    let summary = session.summary();
    assert_eq!(
        (summary.samples, summary.frames, summary.partial),
        (90, 30, 0)
    );
}

/// Every sensor expected: a frame without one waits the latency budget, then closes without it.
/// Joined sensors only: before a sensor has ever reported, frames do not wait for it.
#[test]
fn a_frame_waits_for_the_sensors_it_expects_and_no_longer_than_its_budget() {
    let rig = rig();
    let field = readings(&rig, path(0));
    let mut every = Session::new(rig.clone(), Assembly::same_time()).unwrap();
    let poses = Cell::new(0);
    let mut count = |_: &Pose, _: &magtrack_session::Frame| poses.set(poses.get() + 1);
    every.push(
        &sample(0, 0, 100 * MS, field[0].field),
        100 * MS,
        &mut count,
    );
    every.push(
        &sample(1, 0, 100 * MS, field[1].field),
        100 * MS,
        &mut count,
    );
    every.tick(110 * MS, &mut count);
    assert_eq!(poses.get(), 0, "closed before its 20 ms budget");
    every.tick(121 * MS, &mut count);
    assert_eq!(poses.get(), 1, "not closed after its budget");
    assert_eq!(every.summary().partial, 1);
    // Sensor c's sample for that frame is now late, and is counted so.
    let late = every.push(
        &sample(2, 0, 100 * MS, field[2].field),
        122 * MS,
        &mut count,
    );
    assert_eq!(late, Intake::Late);
    assert_eq!(every.summary().late, vec![0, 0, 1]);

    let joined = Assembly {
        expected: Expected::Joined { timeout: 0.5 },
        ..Assembly::same_time()
    };
    let mut live = Session::new(rig.clone(), joined).unwrap();
    let poses = Cell::new(0);
    let mut count = |_: &Pose, _: &magtrack_session::Frame| poses.set(poses.get() + 1);
    live.push(
        &sample(0, 0, 100 * MS, field[0].field),
        100 * MS,
        &mut count,
    );
    assert_eq!(poses.get(), 1, "waited for sensors that never reported");
}

/// What a live stream does to a session: each event once, in order, with the counts.
#[test]
fn a_stream_that_misbehaves_is_told_event_by_event() {
    let rig = rig();
    let assembly = Assembly {
        policy: FramePolicy::Window {
            window: magtrack_core::units::Time::new(0.004),
        },
        skew: 0.0,
        latency: 0.02,
        expected: Expected::Joined { timeout: 0.1 },
    };
    let mut session = Session::new(rig.clone(), assembly).unwrap();
    let poses = Cell::new(0);
    let mut out = |_: &Pose, _: &magtrack_session::Frame| poses.set(poses.get() + 1);
    let b = readings(&rig, path(0));
    let t = |i: u64| 1_000 * MS + i * 8 * MS;

    session.push(&sample(0, 0, t(0), b[0].field), t(0), &mut out);
    assert_eq!(session.events(), &[Event::Joined { sensor: 0 }]);
    session.push(&sample(1, 0, t(0), b[1].field), t(0), &mut out);
    session.push(&sample(2, 0, t(0), b[2].field), t(0), &mut out);
    assert_eq!(session.events(), &[Event::Joined { sensor: 2 }]);
    assert_eq!(poses.get(), 1);

    // Sensor a skips three samples.
    session.push(&sample(0, 4, t(4), b[0].field), t(4), &mut out);
    assert_eq!(
        session.events(),
        &[Event::Gap {
            sensor: 0,
            missing: 3,
            after: 0,
            sequence: 4,
            gap: 1,
            total: 3
        }]
    );
    session.push(&sample(1, 1, t(4), b[1].field), t(4), &mut out);
    session.push(&sample(2, 1, t(4), b[2].field), t(4), &mut out);
    assert_eq!(poses.get(), 2);

    // Sensor c goes silent: lost once its timeout has passed, and frames go on without it.
    for i in 5..20 {
        session.push(&sample(0, i, t(i), b[0].field), t(i), &mut out);
        session.push(&sample(1, i - 3, t(i), b[1].field), t(i), &mut out);
        session.tick(t(i), &mut out);
        if t(i) - t(4) > 100 * MS {
            assert_eq!(
                session.events(),
                &[Event::Lost {
                    sensor: 2,
                    timeout: 0.1,
                    live: 2
                }]
            );
            break;
        }
        assert!(session.events().is_empty(), "{:?}", session.events());
    }
    assert_eq!(session.summary().lost, vec![0, 0, 1]);
    let before = poses.get();
    session.push(&sample(0, 100, t(30), b[0].field), t(30), &mut out);
    session.push(&sample(1, 100, t(30), b[1].field), t(30), &mut out);
    assert_eq!(
        poses.get(),
        before + 1,
        "a frame waited for the lost sensor"
    );

    // It returns with its driver restarted.
    session.push(&sample(2, 0, t(31), b[2].field), t(31), &mut out);
    assert_eq!(
        session.events(),
        &[
            Event::Restarted {
                sensor: 2,
                sequence: 0
            },
            Event::Rejoined { sensor: 2 }
        ]
    );
    assert_eq!(
        session.events()[1].describe(&rig),
        "sensor c rejoined",
        "named by its id"
    );

    // A sample of a sensor the rig does not have, and one for a frame that has that sensor.
    let unknown = session.push(&sample(7, 0, t(32), b[0].field), t(32), &mut out);
    assert_eq!(unknown, Intake::UnknownSensor);
    assert_eq!(session.events(), &[Event::UnknownSensor { index: 7 }]);
    session.push(&sample(0, 101, t(33), b[0].field), t(33), &mut out);
    let twice = session.push(&sample(0, 102, t(33), b[0].field), t(33), &mut out);
    assert_eq!(twice, Intake::Duplicate);
    assert_eq!(session.summary().duplicate, vec![1, 0, 0]);
    // Lost at frame 17 (13 x 8 ms past c's last sample): a had sent 17, b 14, both then 100.
    assert_eq!(
        session.summary().gaps,
        vec![3 + (100 - 17 - 1), 100 - 14 - 1, 0]
    );
}

/// A session owns what it needs: it outlives the scope its rig was loaded in, and moves to
/// another thread.
#[test]
fn a_session_owns_its_rig_and_moves_between_threads() {
    let session = {
        let rig = rig();
        Session::new(rig, Assembly::same_time()).unwrap()
    };
    let handle = std::thread::spawn(move || {
        let mut session = session;
        let rig = session.rig().clone();
        let mut poses = Vec::new();
        for r in readings(&rig, path(3)) {
            let s = Sample {
                sensor: r.sensor,
                sequence: None,
                t_ns: 5 * MS,
                field: r.field,
            };
            session.push(&s, 5 * MS, &mut |p: &Pose, _: &magtrack_session::Frame| {
                poses.push(*p)
            });
        }
        poses
    });
    let poses = handle.join().unwrap();
    assert_eq!(poses.len(), 1);
    assert!(
        (poses[0].position - path(3)).norm() < 1e-6,
        "{:?}",
        poses[0]
    );
}
