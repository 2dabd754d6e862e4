//! The tracker against the truth: exact data is tracked exactly, noisy data as well as the
//! Cramér-Rao bound allows, and the two solvers agree where they should.

mod common;

use magtrack_core::{SensorErrors, SensorReading, Solver};
use magtrack_fixtures::kit::solver::sigmas_apart;
use magtrack_sim::run::measure;
use magtrack_sim::{simulate, ErrorModel};
use magtrack_tracker::pose_problem::{MagnetTerm, PoseProblem};
use magtrack_tracker::{position_crlb, Tracker};
use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;

#[test]
fn noise_free_data_is_tracked_to_better_than_a_micrometre() {
    for config in [
        "seed-one-sensor.toml",
        "seed-two-sensors.toml",
        "cube-eight-sensors.toml",
    ] {
        let mut rig =
            magtrack_core::Rig::load(&common::root().join("configs").join(config)).unwrap();
        rig.section_mut::<magtrack_sim::SimulationConfig>().trials = 1;
        rig.section_mut::<magtrack_sim::SimulationConfig>()
            .trajectory
            .points = 1500;
        let errors = ErrorModel::none(rig.sensors.len());
        let points = simulate(&rig, &errors, &|| {}).unwrap();
        let worst = points.iter().map(|p| p.error).fold(0.0, f64::max);
        assert!(worst < 1e-6, "{config}: worst error {worst} m");
        assert!(points.iter().all(|p| p.status().is_success()), "{config}");
    }
}

/// Monte-Carlo trials per case of the efficiency test.
const TRIALS: usize = 4000;
/// The efficiency test's tolerance, in standard deviations of the RMS estimate.
const SIGMAS: f64 = 4.0;

/// The relative standard deviation of the RMS of `trials` errors of an efficient estimator, whose
/// errors are Gaussian with covariance `bound` (the CRLB).
///
/// With eigenvalues l_j of the bound, one squared error |e|^2 = sum_j l_j z_j^2 (z_j independent
/// standard normals) has mean sum l_j = trace and variance 2 sum l_j^2. The mean of N of them has
/// relative standard deviation sqrt(2 sum l_j^2 / N) / sum l_j, and its square root, the RMS,
/// half of that: sqrt(sum l_j^2 / (2 N)) / sum l_j. That lies between 1/sqrt(6 N) (isotropic
/// bound) and 1/sqrt(2 N) (one dominant direction): for N = 4000, 0.65 % to 1.1 %.
fn rms_relative_sd(bound: &nalgebra::Matrix3<f64>, trials: usize) -> f64 {
    let l = bound.symmetric_eigenvalues();
    (l.norm_squared() / (2.0 * trials as f64)).sqrt() / l.sum()
}

/// Whether an RMS error is the bound's to within `SIGMAS` standard deviations of its estimate.
fn consistent_with_bound(rms: f64, crlb: f64, sd: f64) -> bool {
    (rms / crlb - 1.0).abs() < SIGMAS * sd
}

/// Monte Carlo at a well-conditioned pose (12.6 cm from the sensor, 3 mG white noise: the
/// problem is close to linear, so the bias of the fit is negligible and an efficient estimator's
/// RMS error is the CRLB): LM and GN reach the bound, within 4 standard deviations of the RMS
/// estimate over 4000 trials (`rms_relative_sd`). A tracker 5 % off the bound fails the same check
/// (negative control below).
#[test]
fn noisy_rms_error_matches_the_cramer_rao_bound_within_its_statistical_band() {
    for (solver, sensors) in [
        ("levenberg-marquardt", 1),
        ("gauss-newton", 1),
        ("levenberg-marquardt", 2),
    ] {
        let mut text = common::one_sensor("3 mG", "0 mG", &format!("type = \"{solver}\""));
        if sensors == 2 {
            text.push_str(
                "[[sensors]]\nid = \"t\"\nposition = [0.04, 0, 0]\nnoise = { white = \"3 mG\" }\ndriver = { type = \"simulated\" }\n",
            );
        }
        let rig = common::rig(&text);
        let truth = Vector3::new(0.03, -0.02, 0.12);
        let state = rig.magnets[0].state_at(truth);
        let geometry = Tracker::uncalibrated(&rig).sensors().to_vec();
        let bound = position_crlb(rig.magnets[0].model.as_ref(), &state, &geometry).unwrap();
        let mut tracker = Tracker::new(&rig);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
        let noise = rig.sensors[0].noise;
        let mut sum_squared = 0.0;
        let mut readings = vec![SensorReading::new(0, Vector3::zeros()); rig.sensors.len()];
        for _ in 0..TRIALS {
            for (k, sensor) in rig.sensors.iter().enumerate() {
                let b = measure(
                    &[(rig.magnets[0].model.as_ref(), state)],
                    Vector3::zeros(),
                    &sensor.pose,
                    &SensorErrors::default(),
                    &noise,
                    &mut rng,
                );
                readings[k] = SensorReading::new(k, b);
            }
            tracker.set_guess(truth + Vector3::new(2e-3, -1e-3, 1e-3));
            let pose = tracker.track(0, &readings);
            assert!(pose.status.is_success(), "{:?}", pose.status);
            sum_squared += (pose.position - truth).norm_squared();
        }
        let rms = (sum_squared / TRIALS as f64).sqrt();
        let crlb = bound.trace().sqrt();
        let sd = rms_relative_sd(&bound, TRIALS);
        let ratio = rms / crlb;
        eprintln!(
            "{solver}, {sensors} sensors: RMS {rms:e} m, CRLB {crlb:e} m, ratio {ratio:.4}, \
             sd {sd:.4}, tolerance {:.4}",
            SIGMAS * sd
        );
        assert!(
            consistent_with_bound(rms, crlb, sd),
            "{solver}, {sensors} sensors: RMS {rms:e} m vs CRLB {crlb:e} m (ratio {ratio}, \
             allowed 1 +- {})",
            SIGMAS * sd
        );
        // Negative control: an estimator 5 % worse, or 5 % better (impossible for an unbiased
        // one, so a sign of a wrong bound), on the same draws is rejected.
        for factor in [1.05, 0.95] {
            assert!(
                !consistent_with_bound(factor * rms, crlb, sd),
                "{solver}, {sensors} sensors: the check accepts an RMS {factor} x the measured one"
            );
        }
    }
}

/// Plumbing, not accuracy: the solver's reported covariance and `position_crlb` both compute
/// (J^T Sigma^-1 J)^-1 from the same Jacobian, so at the truth they must agree to rounding. This
/// checks that the solver's covariance reaches the pose through the whitening with the rig's
/// noise (white and resolution), not that the tracker attains the bound: that is
/// `noisy_rms_error_matches_the_cramer_rao_bound_within_its_statistical_band`.
#[test]
fn pose_covariance_is_the_inverse_fisher_matrix_the_bound_computes() {
    let rig = common::rig(&common::one_sensor(
        "1 mG",
        "3 mG",
        "type = \"levenberg-marquardt\"",
    ));
    let truth = Vector3::new(0.05, 0.02, 0.15);
    let state = rig.magnets[0].state_at(truth);
    let geometry = Tracker::uncalibrated(&rig).sensors().to_vec();
    let reading = rig.magnets[0]
        .model
        .field(&state, &rig.sensors[0].pose.position);
    let mut tracker = Tracker::new(&rig);
    tracker.set_guess(truth + Vector3::repeat(1e-3));
    let pose = tracker.track(0, &[SensorReading::new(0, reading)]);
    let bound = position_crlb(rig.magnets[0].model.as_ref(), &state, &geometry).unwrap();
    assert!((pose.position_covariance() - bound).norm() < 1e-6 * bound.norm());
}

fn solve_with(
    solver: &dyn Solver,
    rig: &magtrack_core::Rig,
    readings: &[SensorReading],
    start: Vector3<f64>,
) -> (Vector3<f64>, magtrack_core::SolveReport) {
    let (x, report, _) = solve_with_covariance(solver, rig, readings, start);
    (x, report)
}

/// [`solve_with`], and the solve's covariance of the position.
fn solve_with_covariance(
    solver: &dyn Solver,
    rig: &magtrack_core::Rig,
    readings: &[SensorReading],
    start: Vector3<f64>,
) -> (Vector3<f64>, magtrack_core::SolveReport, Matrix3<f64>) {
    let geometry = Tracker::uncalibrated(rig).sensors().to_vec();
    let magnet = [MagnetTerm::at_moment(
        rig.magnets[0].model.as_ref(),
        &(rig.magnets[0].direction * rig.magnets[0].strength),
    )];
    let mut problem = PoseProblem::position(&magnet, &geometry, readings);
    let mut x = [start.x, start.y, start.z];
    let mut instance = solver.instance(3, 3 * readings.len());
    let report = instance.solve(&mut problem, &mut x);
    let covariance = instance
        .covariance()
        .map_or(Matrix3::from_element(f64::NAN), Matrix3::from_row_slice);
    (Vector3::from(x), report, covariance)
}

fn two_sensor_rig() -> magtrack_core::Rig {
    magtrack_core::Rig::load(&common::root().join("configs/seed-two-sensors.toml")).unwrap()
}

fn exact_readings(rig: &magtrack_core::Rig, truth: Vector3<f64>) -> Vec<SensorReading> {
    let state = rig.magnets[0].state_at(truth);
    rig.sensors
        .iter()
        .enumerate()
        .map(|(k, s)| {
            SensorReading::new(
                k,
                s.pose
                    .to_sensor(&rig.magnets[0].model.field(&state, &s.pose.position)),
            )
        })
        .collect()
}

#[test]
fn lm_and_gauss_newton_agree_on_well_conditioned_problems() {
    let rig = two_sensor_rig();
    let lm = magtrack_lm::LevenbergMarquardt::default();
    let gn = magtrack_gauss_newton::GaussNewton::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    use rand::Rng;
    for _ in 0..200 {
        let truth = Vector3::new(
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
            rng.random_range(0.06..0.2),
        );
        // Readings off the model by ~1 mG so the minimum is not a zero residual.
        let mut readings = exact_readings(&rig, truth);
        for SensorReading { field: b, .. } in &mut readings {
            *b += Vector3::from_fn(|_, _| rng.random_range(-1e-7..1e-7));
        }
        let start = truth + Vector3::new(2e-3, -2e-3, 1e-3);
        let (x_lm, r_lm, covariance) = solve_with_covariance(&lm, &rig, &readings, start);
        let (x_gn, r_gn) = solve_with(&gn, &rig, &readings, start);
        assert!(r_lm.termination.is_success() && r_gn.termination.is_success());
        // Each stops with less than chi_square_tol of chi-square left to gain, within
        // sqrt(chi_square_tol) sigma of the minimum: the two within twice that of each other, and
        // their chi-squares within chi_square_tol.
        let tolerance = lm.chi_square_tol;
        // (The covariance is symmetric: its column-major slice is its row-major one.)
        let apart = sigmas_apart(covariance.as_slice(), x_lm.as_slice(), x_gn.as_slice());
        assert!(
            apart <= 2.0 * tolerance.sqrt(),
            "{x_lm} vs {x_gn}: {apart:e} sigma"
        );
        assert!(
            (r_lm.cost - r_gn.cost).abs() <= tolerance,
            "{r_lm:?} vs {r_gn:?}"
        );
    }
}

#[test]
fn lm_converges_where_gauss_newton_diverges_from_a_poor_start() {
    let rig = two_sensor_rig();
    let truth = Vector3::new(0.0, 0.0, 0.15);
    let readings = exact_readings(&rig, truth);
    let start = Vector3::new(0.12, 0.1, 0.02);
    let (x_gn, r_gn) = solve_with(
        &magtrack_gauss_newton::GaussNewton::default(),
        &rig,
        &readings,
        start,
    );
    let (x_lm, r_lm) = solve_with(
        &magtrack_lm::LevenbergMarquardt::default(),
        &rig,
        &readings,
        start,
    );
    eprintln!("Gauss-Newton: {r_gn:?} at {x_gn:?}; LM: {r_lm:?} at {x_lm:?}");
    assert!(
        (x_gn - truth).norm() > 1e-2,
        "Gauss-Newton found the truth: {x_gn}"
    );
    assert!(
        !r_gn.termination.is_success(),
        "Gauss-Newton away from the truth must not report success: {r_gn:?} at {x_gn}"
    );
    assert!(r_lm.termination.is_success(), "{r_lm:?}");
    assert!((x_lm - truth).norm() < 1e-6, "LM ended at {x_lm}");
}

#[test]
fn a_failed_solve_is_acquired_afresh_and_what_no_pose_explains_is_refused() {
    // Gauss-Newton from the poor start above fails on finite, exact readings; the tracker then
    // searches the workspace and finds the pose.
    let mut rig = two_sensor_rig();
    rig.solver = Box::new(magtrack_gauss_newton::GaussNewton::default());
    let mut tracker = Tracker::new(&rig);
    tracker.set_guess(Vector3::new(0.12, 0.1, 0.02));
    let truth = Vector3::new(0.0, 0.0, 0.15);
    let pose = tracker.track(0, &exact_readings(&rig, truth));
    assert!(pose.status.is_success(), "{:?}", pose.status);
    assert!(pose.acquired);
    assert!((pose.position - truth).norm() < 1e-6, "{}", pose.position);
    assert_eq!(tracker.acquisitions(), (1, 1));
    // The next frame starts from there, and needs no search.
    let truth = Vector3::new(0.01, 0.0, 0.16);
    let pose = tracker.track(1_000_000_000, &exact_readings(&rig, truth));
    assert!(pose.status.is_success() && !pose.acquired, "{pose:?}");
    assert!((pose.position - truth).norm() < 1e-6);
    // 500 G on both sensors: only a magnet within about 2 cm of them, outside the tracked volume and
    // its margin, could make that. Refused, never converged.
    let strong = [
        SensorReading::new(0, Vector3::new(0.0, 0.0, 0.05)),
        SensorReading::new(1, Vector3::new(0.0, 0.0, 0.05)),
    ];
    let pose = tracker.track(2_000_000_000, &strong);
    assert!(!pose.status.is_success(), "{pose:?}");
    assert_eq!(tracker.acquisitions(), (2, 1));
    // Readings that are not numbers are not solved, and say so.
    let bad = [
        SensorReading::new(0, Vector3::repeat(f64::NAN)),
        SensorReading::new(1, Vector3::repeat(f64::NAN)),
    ];
    assert_eq!(
        tracker.track(3_000_000_000, &bad).status.as_str(),
        "no_readings"
    );
}
