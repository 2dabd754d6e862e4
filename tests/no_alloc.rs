//! The hot path allocates nothing: after one warm-up call, the dipole field and Jacobian, the
//! position problem's residuals and Jacobian, a full Levenberg-Marquardt or Gauss-Newton solve
//! through a reused `SolverInstance`, and a whole tracker frame (warm, or by
//! acquisition, for every layout of estimated states, with a faulty sensor dropped or not) make
//! zero heap allocations.
//!
//! The counting global allocator of `magtrack_fixtures::alloc` wraps `System` and counts per
//! thread, so the test harness's other threads (other tests, output capture) cannot disturb a
//! measurement. Positive controls check that an allocation is in fact seen, so the tests cannot
//! pass vacuously. The set-up is the solver benches' cube rig (`magtrack_fixtures::cube`).

use magtrack_core::{FieldModel, MagnetState, Problem, SensorReading, Solver};
use magtrack_dipole::{dipole_field, dipole_field_and_jacobian, Dipole};
use magtrack_fixtures::alloc::{
    allocations, allocations_on_all_threads, allocations_on_this_thread, assert_no_allocation,
    CountingAllocator,
};
use magtrack_fixtures::cube::{exact_frame, moment, readings, sensors, warm_start, MOMENT, TRUTH};
use magtrack_gauss_newton::GaussNewton;
use magtrack_lm::LevenbergMarquardt;
use magtrack_tracker::pose_problem::{MagnetTerm, PoseProblem};
use nalgebra::Vector3;
use std::hint::black_box;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn positive_control_counts_a_vec_allocation() {
    let (count, v) = allocations(|| black_box(Vec::<f64>::with_capacity(black_box(16))));
    assert!(count >= 1, "a Vec allocation was not counted");
    drop(v);
    let (count, _) = allocations(|| {
        let mut v = black_box(vec![0.0_f64; 2]);
        v.extend_from_slice(black_box(&[1.0; 64]));
        black_box(v.len())
    });
    assert!(count >= 2, "alloc + realloc counted {count}");
    // A measurement holds only its closure's allocations, not those just before or after it.
    let outside = black_box(vec![1u8; 32]);
    let (count, _) = allocations(|| black_box(1 + black_box(2)));
    assert_eq!(count, 0, "an allocation outside the closure was counted");
    drop(black_box(vec![2u8; 32]));
    drop(outside);
    // The thread's running count and the all-threads total saw them.
    assert!(allocations_on_this_thread() >= 5);
    assert!(allocations_on_all_threads() >= allocations_on_this_thread());
}

/// The counter also sees allocations made inside the library: an instance sized for one sensor
/// has to grow for eight.
#[test]
fn positive_control_counts_a_solver_instance_growing() {
    let model = Dipole::with_moment(MOMENT);
    let sensors = sensors(8);
    let readings = readings(&sensors);
    let magnet = [MagnetTerm::at_moment(&model, &moment())];
    let mut problem = PoseProblem::position(&magnet, &sensors, &readings);
    let mut x = warm_start();
    let mut instance = LevenbergMarquardt::default().instance(3, 3);
    let (count, _) = allocations(|| instance.solve(&mut problem, &mut x));
    assert!(count >= 1, "growing a solver instance was not counted");
}

#[test]
fn dipole_field_and_jacobian_do_not_allocate() {
    let m = moment();
    let r = Vector3::zeros() - Vector3::from(TRUTH);
    assert_no_allocation("dipole_field", || {
        dipole_field(black_box(&m), black_box(&r))
    });
    assert_no_allocation("dipole_field_and_jacobian", || {
        dipole_field_and_jacobian(black_box(&m), black_box(&r))
    });
    let model = Dipole::with_moment(MOMENT);
    let model: &dyn FieldModel = &model;
    let state = MagnetState {
        position: Vector3::from(TRUTH),
        moment: m,
    };
    let point = Vector3::zeros();
    assert_no_allocation("dyn FieldModel::field", || {
        black_box(model).field(black_box(&state), black_box(&point))
    });
    assert_no_allocation("dyn FieldModel::field_and_jacobian", || {
        black_box(model).field_and_jacobian(black_box(&state), black_box(&point))
    });
}

#[test]
fn position_problem_residuals_and_jacobian_do_not_allocate() {
    let model = Dipole::with_moment(MOMENT);
    for count in [1, 8] {
        let sensors = sensors(count);
        let readings = readings(&sensors);
        let magnet = [MagnetTerm::at_moment(&model, &moment())];
        let mut problem = PoseProblem::position(&magnet, &sensors, &readings);
        let m = problem.num_residuals();
        let mut r = vec![0.0; m];
        let mut jac = vec![0.0; 3 * m];
        let ok = assert_no_allocation(&format!("residuals, {count} sensors"), || {
            problem.evaluate(black_box(&warm_start()), &mut r, None)
        });
        assert!(ok);
        assert!(r.iter().any(|v| *v != 0.0));
        let ok = assert_no_allocation(&format!("residuals and jacobian, {count} sensors"), || {
            problem.evaluate(black_box(&warm_start()), &mut r, Some(&mut jac))
        });
        assert!(ok);
        assert!(jac.iter().all(|v| v.is_finite()) && jac.iter().any(|v| *v != 0.0));
    }
}

fn assert_solve_does_not_allocate(name: &str, solver: &dyn Solver) {
    let model = Dipole::with_moment(MOMENT);
    for count in [1, 8] {
        let sensors = sensors(count);
        let readings = readings(&sensors);
        let magnet = [MagnetTerm::at_moment(&model, &moment())];
        let mut problem = PoseProblem::position(&magnet, &sensors, &readings);
        let mut instance = solver.instance(problem.num_params(), problem.num_residuals());
        let mut x = warm_start();
        let report = assert_no_allocation(&format!("{name} solve, {count} sensors"), || {
            x = warm_start();
            instance.solve(&mut problem, black_box(&mut x))
        });
        // The measured solve did real work and converged (to within the perturbation's effect).
        assert!(
            report.termination.is_success(),
            "{name}, {count}: {report:?}"
        );
        assert!(report.iterations >= 1 && report.has_covariance);
        let error = (Vector3::from(x) - Vector3::from(TRUTH)).norm();
        assert!(
            error < 1e-3,
            "{name}, {count} sensors: {error} m from the truth"
        );
    }
}

#[test]
fn levenberg_marquardt_solve_does_not_allocate() {
    assert_solve_does_not_allocate("levenberg-marquardt", &LevenbergMarquardt::default());
}

#[test]
fn gauss_newton_solve_does_not_allocate() {
    assert_solve_does_not_allocate("gauss-newton", &GaussNewton::default());
}

/// The eight-sensor cube estimating position; position and axis; and every state with the
/// background: each rig with the magnet's true position and its exact frame there.
fn cube_layouts() -> Vec<(
    &'static str,
    magtrack_core::Rig,
    Vector3<f64>,
    Vec<SensorReading>,
)> {
    magtrack::plugins::link();
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let truth = Vector3::new(0.03, -0.02, 0.17);
    [
        "\"position\"",
        "\"position\", \"direction\"",
        "\"position\", \"direction\", \"strength\", \"background\"",
    ]
    .into_iter()
    .map(|estimate| {
        let rig = magtrack_core::Rig::parse(
            &text.replacen(
                "[tracking]\n",
                &format!("[tracking]\nestimate = [{estimate}]\n"),
                1,
            ),
            &path,
        )
        .unwrap();
        let magnet = MagnetState {
            position: truth,
            moment: rig.magnets[0].direction * rig.magnets[0].strength,
        };
        let frame = exact_frame(&rig, &magnet);
        (estimate, rig, truth, frame)
    })
    .collect()
}

/// A frame through the tracker, as live tracking and `simulate` run it: readings corrected,
/// the warm-started pose problem solved, the gate, and, when the warm start is refused, the
/// search of the workspace; for every layout of estimated states on the eight-sensor cube.
#[test]
fn a_tracker_frame_does_not_allocate_warm_or_by_acquisition() {
    for (estimate, rig, truth, frame) in cube_layouts() {
        let mut tracker = magtrack_tracker::Tracker::new(&rig);
        tracker.set_guess(truth);
        assert!(tracker.track(0, &frame).status.is_success());
        let pose = assert_no_allocation(&format!("warm frame, {estimate}"), || {
            tracker.set_guess(truth + Vector3::new(1e-3, -1e-3, 1e-3));
            tracker.track(0, black_box(&frame))
        });
        assert!(pose.status.is_success() && !pose.acquired, "{pose:?}");
        let pose = assert_no_allocation(&format!("acquisition, {estimate}"), || {
            tracker.set_guess(Vector3::new(0.0, 0.0, -0.3));
            tracker.track(0, black_box(&frame))
        });
        assert!(pose.status.is_success() && pose.acquired, "{pose:?}");
    }
}

/// A frame with one sensor's reading 50 uT off: the full frame refused, every sensor's drop
/// tried, the frame solved again without the faulty one, and the gate; warm, and when the warm
/// start is far off (the full frame searched first), for every layout on the eight-sensor cube.
#[test]
fn a_tracker_frame_that_drops_a_faulty_sensor_does_not_allocate() {
    for (estimate, rig, truth, mut frame) in cube_layouts() {
        frame[3].field.x += 50e-6;
        let mut tracker = magtrack_tracker::Tracker::new(&rig);
        tracker.set_guess(truth);
        assert!(tracker.track(0, &frame).status.is_success());
        assert_eq!(tracker.frame_outliers(), &[3]);
        let pose =
            assert_no_allocation(&format!("warm frame dropping a sensor, {estimate}"), || {
                tracker.set_guess(truth + Vector3::new(1e-3, -1e-3, 1e-3));
                tracker.track(0, black_box(&frame))
            });
        assert!(pose.status.is_success() && pose.outliers == 1, "{pose:?}");
        let pose = assert_no_allocation(
            &format!("acquisition dropping a sensor, {estimate}"),
            || {
                tracker.set_guess(Vector3::new(0.0, 0.0, -0.3));
                tracker.track(0, black_box(&frame))
            },
        );
        assert!(pose.status.is_success() && pose.outliers == 1, "{pose:?}");
        assert_eq!(tracker.frame_outliers(), &[3]);
    }
}

/// The same for two magnets tracked jointly: the joint solve, and the full search with the
/// ambiguity check when the probe jumps.
#[test]
fn a_two_magnet_frame_does_not_allocate_warm_or_by_acquisition() {
    magtrack::plugins::link();
    let rig = magtrack_core::Rig::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs/cube-eight-sensors-two-magnets.toml"),
    )
    .unwrap();
    let probe = Vector3::new(-0.03, -0.02, 0.2);
    let truth: Vec<MagnetState> = vec![
        MagnetState {
            position: probe,
            moment: rig.magnets[0].direction * rig.magnets[0].strength,
        },
        rig.magnets[1].state_at(rig.magnets[1].position),
    ];
    let frame: Vec<SensorReading> = rig
        .sensors
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let field: Vector3<f64> = rig
                .magnets
                .iter()
                .zip(&truth)
                .map(|(m, t)| m.model.field(t, &s.pose.position))
                .sum();
            SensorReading::new(k, s.pose.to_sensor(&field))
        })
        .collect();
    let mut tracker = magtrack_tracker::Tracker::new(&rig);
    tracker.set_guess(probe);
    assert!(tracker.track(0, &frame).status.is_success());
    let pose = assert_no_allocation("two magnets, warm frame", || {
        tracker.set_guess(probe + Vector3::new(1e-3, -1e-3, 1e-3));
        tracker.track(0, black_box(&frame))
    });
    assert!(pose.status.is_success() && !pose.acquired, "{pose:?}");
    let pose = assert_no_allocation("two magnets, acquisition", || {
        tracker.set_guess(Vector3::new(0.1, -0.1, 0.3));
        tracker.track(0, black_box(&frame))
    });
    assert!(pose.status.is_success() && pose.acquired, "{pose:?}");
}

/// A Kalman filter's frame (readings corrected, prediction, the EKF's or UKF's update, the
/// innovation gate, the axis's chart re-centred, the poses written) allocates nothing either,
/// for every layout on the eight-sensor cube.
#[test]
fn a_kalman_filter_frame_does_not_allocate() {
    for (estimate, rig, truth, frame) in cube_layouts() {
        for name in ["ekf", "ukf"] {
            let mut tracker = magtrack_tracker::Tracker::new(&rig);
            tracker.set_guess(truth);
            let mut filter = magtrack_tracker::build_estimator(&rig, Some(name), tracker).unwrap();
            assert!(filter.update(0, &frame)[0].status.is_success());
            let mut t_ns = 0;
            let pose = assert_no_allocation(&format!("{name} frame, {estimate}"), || {
                t_ns += 8_000_000;
                filter.update(t_ns, black_box(&frame))[0]
            });
            assert_eq!(
                pose.status,
                magtrack_core::Termination::Filtered,
                "{pose:?}"
            );
        }
    }
}

/// A Kalman filter's frame with one sensor 50 uT off: the innovation refused, the leave-one-out
/// statistics of the update, the update again without the sensor: no allocation either.
#[test]
fn a_kalman_filter_frame_that_drops_a_faulty_sensor_does_not_allocate() {
    for (estimate, rig, truth, frame) in cube_layouts() {
        let mut faulty = frame.clone();
        faulty[3].field.x += 50e-6;
        for name in ["ekf", "ukf"] {
            let mut tracker = magtrack_tracker::Tracker::new(&rig);
            tracker.set_guess(truth);
            let mut filter = magtrack_tracker::build_estimator(&rig, Some(name), tracker).unwrap();
            assert!(filter.update(0, &frame)[0].status.is_success());
            assert_eq!(filter.update(8_000_000, &faulty)[0].outliers, 1);
            let mut t_ns = 8_000_000;
            let pose = assert_no_allocation(
                &format!("{name} frame dropping a sensor, {estimate}"),
                || {
                    t_ns += 8_000_000;
                    filter.update(t_ns, black_box(&faulty))[0]
                },
            );
            assert_eq!(
                (pose.status, pose.outliers),
                (magtrack_core::Termination::Filtered, 1),
                "{pose:?}"
            );
        }
    }
}
