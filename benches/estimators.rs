//! One frame through each estimator on the eight-sensor cube, 5-DOF (position and axis), the
//! magnet at (0.03, -0.02, 0.17) m with its axis tilted 40 degrees, readings exact: the
//! frame-by-frame tracker's warm-started LM solve (gate included) beside one EKF and one UKF
//! update under constant velocity (error state 8: position, velocity, 2 tangent coordinates),
//! each the whole `Estimator::update` (readings corrected, prediction, update, innovation gate,
//! chart re-centred, poses written), 8 ms apart.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use magtrack_core::{MagnetState, Rig};
use magtrack_fixtures::cube::exact_frame;
use magtrack_tracker::{build_estimator, Tracker};
use nalgebra::Vector3;
use std::hint::black_box;
use std::path::Path;

fn cube() -> Rig {
    magtrack::plugins::link();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors.toml");
    let text = std::fs::read_to_string(&path).unwrap().replacen(
        "[tracking]\n",
        "[tracking]\nestimate = [\"position\", \"direction\"]\n",
        1,
    );
    Rig::parse(&text, &path).unwrap()
}

fn estimators(c: &mut Criterion) {
    let rig = cube();
    let truth = Vector3::new(0.03, -0.02, 0.17);
    let tilt = 40f64.to_radians();
    let magnet = MagnetState {
        position: truth,
        moment: Vector3::new(tilt.sin(), 0.0, tilt.cos()) * rig.magnets[0].strength,
    };
    let readings = exact_frame(&rig, &magnet);
    let mut group = c.benchmark_group("estimators");
    let mut tracker = Tracker::new(&rig);
    tracker.set_guess(truth);
    assert!(tracker.track(0, &readings).status.is_success());
    group.bench_function(BenchmarkId::new("frame-by-frame", "5-DOF"), |b| {
        b.iter(|| {
            tracker.set_guess(truth + Vector3::new(1e-3, -1e-3, 1e-3));
            black_box(tracker.track(0, black_box(&readings)))
        })
    });
    for name in ["ekf", "ukf"] {
        let mut tracker = Tracker::new(&rig);
        tracker.set_guess(truth);
        let mut filter = build_estimator(&rig, Some(name), tracker).unwrap();
        // Frames 8 ms apart (125 Hz), ns.
        let mut t_ns = 0;
        for _ in 0..10 {
            assert!(filter.update(t_ns, &readings)[0].status.is_success());
            t_ns += 8_000_000;
        }
        group.bench_function(BenchmarkId::new(name, "5-DOF"), |b| {
            b.iter(|| {
                t_ns += 8_000_000;
                black_box(filter.update(t_ns, black_box(&readings))[0])
            })
        });
        assert_eq!(
            filter.update(t_ns + 8_000_000, &readings)[0].status,
            magtrack_core::Termination::Filtered
        );
    }
    group.finish();
}

criterion_group!(benches, estimators);
criterion_main!(benches);
