//! One frame through the tracker on the eight-sensor cube, for each layout of estimated states:
//! the warm-started solve (the frame after a good one, gate included), and acquisition (the
//! warm start refused, the tracked volume searched: 27 starts, times 7 axis directions when the axis
//! is estimated). Readings are exact, the magnet at (0.03, -0.02, 0.17) m with its axis tilted
//! 40 degrees.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use magtrack_core::{MagnetState, Rig};
use magtrack_fixtures::cube::exact_frame;
use magtrack_tracker::Tracker;
use nalgebra::Vector3;
use std::hint::black_box;
use std::path::Path;

fn cube(estimate: &str) -> Rig {
    magtrack::plugins::link();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors.toml");
    let text = std::fs::read_to_string(&path).unwrap().replacen(
        "[tracking]\n",
        &format!("[tracking]\nestimate = [{estimate}]\n"),
        1,
    );
    Rig::parse(&text, &path).unwrap()
}

fn tracking(c: &mut Criterion) {
    let truth = Vector3::new(0.03, -0.02, 0.17);
    let mut group = c.benchmark_group("tracking");
    for (layout, estimate) in [
        ("3-DOF", "\"position\""),
        ("5-DOF", "\"position\", \"direction\""),
        ("6-DOF", "\"position\", \"direction\", \"strength\""),
        (
            "9-DOF",
            "\"position\", \"direction\", \"strength\", \"background\"",
        ),
    ] {
        let rig = cube(estimate);
        let tilt = if estimate.contains("direction") {
            40f64.to_radians()
        } else {
            0.0
        };
        let magnet = MagnetState {
            position: truth,
            moment: Vector3::new(tilt.sin(), 0.0, tilt.cos()) * rig.magnets[0].strength,
        };
        let readings = exact_frame(&rig, &magnet);
        let mut tracker = Tracker::new(&rig);
        // Settle on the pose once, so the warm case starts next to it.
        tracker.set_guess(truth);
        assert!(tracker.track(0, &readings).status.is_success());
        group.bench_function(BenchmarkId::new("warm", layout), |b| {
            b.iter(|| {
                tracker.set_guess(truth + Vector3::new(1e-3, -1e-3, 1e-3));
                black_box(tracker.track(0, black_box(&readings)))
            })
        });
        // A start below the sensors: the solve lands outside the tracked volume, the gate refuses
        // it and the tracker searches, along the last axis (here the true one) first.
        group.bench_function(BenchmarkId::new("acquisition", layout), |b| {
            b.iter(|| {
                tracker.set_guess(Vector3::new(0.0, 0.0, -0.3));
                let pose = tracker.track(0, black_box(&readings));
                assert!(pose.acquired && pose.status.is_success());
                black_box(pose)
            })
        });
        if estimate.contains("direction") {
            // The worst case: a first frame with the axis 120 degrees from the one the tracker
            // starts from, so that the search along it fails and runs along the six axes.
            let flipped = MagnetState {
                position: truth,
                moment: Vector3::new(120f64.to_radians().sin(), 0.0, 120f64.to_radians().cos())
                    * rig.magnets[0].strength,
            };
            let readings = exact_frame(&rig, &flipped);
            group.bench_function(BenchmarkId::new("acquisition_axis_unknown", layout), |b| {
                b.iter_batched(
                    || Tracker::new(&rig),
                    |mut fresh| {
                        fresh.set_guess(Vector3::new(0.0, 0.0, -0.3));
                        let pose = fresh.track(0, black_box(&readings));
                        assert!(pose.acquired && pose.status.is_success());
                        black_box(pose)
                    },
                    criterion::BatchSize::SmallInput,
                )
            });
        }
    }
    group.finish();
}

criterion_group!(benches, tracking);
criterion_main!(benches);
