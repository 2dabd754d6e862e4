//! Tracking the magnet's direction and strength with its position, on the eight-sensor cube:
//! the Monte-Carlo errors of position and angle reach the Cramér-Rao bound of the same layout,
//! with the axis tilted far from its nominal direction, and random poses with random axes are
//! found and never reported wrong.

use magtrack_core::{MagnetState, Rig, SensorReading};
use magtrack_fixtures::rigs;
use magtrack_tracker::pose_problem::crlb;
use magtrack_tracker::state::{Layout, MagnetStates};
use magtrack_tracker::Tracker;
use nalgebra::{DMatrix, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// The eight-sensor cube with white noise only (so the readings' errors are Gaussian, and the
/// bound is attainable), estimating `estimate`.
fn cube(estimate: &str) -> Rig {
    magtrack::plugins::link();
    let estimate = format!("[tracking]\nestimate = [{estimate}]\n");
    let edits = [
        (
            "noise = { white = \"1 mG\", resolution = \"3 mG\" }",
            "noise = { white = \"1 mG\", resolution = \"0 mG\" }",
        ),
        ("[tracking]\n", estimate.as_str()),
    ];
    let text = rigs::config_text("cube-eight-sensors.toml", &edits);
    assert!(text.contains("estimate = [") && !text.contains("3 mG\" }"));
    rigs::config("cube-eight-sensors.toml", &edits, "")
}

/// Every sensor's reading of the magnet: white noise, no background, no sensor errors.
fn readings(rig: &Rig, magnet: &MagnetState, rng: &mut ChaCha8Rng) -> Vec<SensorReading> {
    rigs::measured_readings(
        rig,
        magnet,
        &rigs::nominal_errors(rig, Vector3::zeros()),
        rng,
    )
}

const TRIALS: usize = 4000;

/// The standard deviation of the RMS of independent errors e_i ~ N(0, C_i), relative to the
/// RMS, from each C_i's (trace, trace of its square): the mean square has mean sum tr C_i / n and
/// variance 2 sum tr(C_i^2) / n^2, and the RMS, to first order, half the mean square's relative
/// deviation: sqrt(2 sum tr(C_i^2)) / (2 sum tr C_i). (For n equal 3-D isotropic C: 1 / sqrt(6 n).)
fn pooled_rms_relative_sd(blocks: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (trace, square) = blocks.fold((0.0, 0.0), |(t, s), (a, b)| (t + a, s + b));
    (2.0 * square).sqrt() / (2.0 * trace)
}

/// A covariance block's (trace, trace of its square).
fn traces(c: &DMatrix<f64>) -> (f64, f64) {
    (c.trace(), (c * c).trace())
}

/// [`pooled_rms_relative_sd`] of `TRIALS` errors of one covariance `c`.
fn rms_relative_sd(c: &DMatrix<f64>) -> f64 {
    pooled_rms_relative_sd(std::iter::repeat_n(traces(c), TRIALS))
}

#[test]
fn position_and_angle_errors_reach_the_bound_of_their_layout() {
    // Axis tilted 40 degrees from the nominal +z, magnet off-centre in the cube.
    let truth = Vector3::new(0.03, -0.02, 0.17);
    let axis = Vector3::new(40f64.to_radians().sin(), 0.0, 40f64.to_radians().cos());
    for (estimate, layout) in [
        (
            "\"position\", \"direction\"",
            Layout::single(
                MagnetStates {
                    direction: true,
                    strength: false,
                },
                false,
            ),
        ),
        (
            "\"position\", \"direction\", \"strength\"",
            Layout::single(
                MagnetStates {
                    direction: true,
                    strength: true,
                },
                false,
            ),
        ),
    ] {
        let rig = cube(estimate);
        let mut tracker = Tracker::new(&rig);
        assert_eq!(tracker.layout(), layout);
        let magnet = MagnetState {
            position: truth,
            moment: axis * rig.magnets[0].strength,
        };
        let sensors = tracker.sensors().to_vec();
        let bound = crlb(rig.magnets[0].model.as_ref(), layout, &magnet, &sensors).unwrap();
        let position_bound = bound.view((0, 0), (3, 3)).into_owned();
        let direction_bound = bound.view((3, 3), (2, 2)).into_owned();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut position_sq, mut angle_sq, mut strength_sq) = (0.0, 0.0, 0.0);
        for _ in 0..TRIALS {
            let frame = readings(&rig, &magnet, &mut rng);
            tracker.set_guess(truth + Vector3::new(2e-3, -1e-3, 1e-3));
            let pose = tracker.track(0, &frame);
            assert!(pose.status.is_success() && !pose.acquired, "{pose:?}");
            position_sq += (pose.position - truth).norm_squared();
            angle_sq += pose.direction.angle(&axis).powi(2);
            strength_sq += (pose.strength / rig.magnets[0].strength - 1.0).powi(2);
        }
        let n = TRIALS as f64;
        for (what, rms, crlb, sd) in [
            (
                "position",
                (position_sq / n).sqrt(),
                position_bound.trace().sqrt(),
                rms_relative_sd(&position_bound),
            ),
            (
                "angle",
                (angle_sq / n).sqrt(),
                direction_bound.trace().sqrt(),
                rms_relative_sd(&direction_bound),
            ),
        ] {
            let ratio = rms / crlb;
            eprintln!("{estimate}: {what} RMS {rms:e}, bound {crlb:e}, ratio {ratio:.4}, allowed 1 +- {:.4}", 4.0 * sd);
            assert!(
                (ratio - 1.0).abs() < 4.0 * sd,
                "{estimate}: {what} RMS {rms:e} vs bound {crlb:e}"
            );
            // The check would refuse an estimator 5 % off.
            assert!(0.05 > 4.0 * sd);
        }
        if let Some(i) = layout.strength_index(0) {
            let rms = (strength_sq / n).sqrt();
            let crlb = bound[(i, i)].sqrt();
            let sd = 1.0 / (2.0 * n).sqrt();
            eprintln!("{estimate}: relative strength RMS {rms:e}, bound {crlb:e}");
            assert!(
                (rms / crlb - 1.0).abs() < 4.0 * sd,
                "strength RMS {rms:e} vs bound {crlb:e}"
            );
        }
    }
}

/// Poses and axes drawn at random for every frame: each is found (within 5 sigma of its bound,
/// or 1 mm and 1 degree) or refused, never reported converged when wrong.
#[test]
fn random_poses_with_random_axes_are_found_or_refused() {
    let rig = cube("\"position\", \"direction\"");
    let mut tracker = Tracker::new(&rig);
    let sensors = tracker.sensors().to_vec();
    let (min, max) = (rig.tracking.volume.lo(), rig.tracking.volume.hi());
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (frames, mut right, mut wrong_but_converged) = (1000, 0, 0);
    for frame in 0..frames {
        let position =
            min + (max - min).component_mul(&Vector3::from_fn(|_, _| rng.random::<f64>()));
        let axis = Vector3::from_fn(|_, _| rng.random::<f64>() - 0.5).normalize();
        let magnet = MagnetState {
            position,
            moment: axis * rig.magnets[0].strength,
        };
        let pose = tracker.track(
            frame as u64 * 1_000_000_000,
            &readings(&rig, &magnet, &mut rng),
        );
        let bound = crlb(
            rig.magnets[0].model.as_ref(),
            tracker.layout(),
            &magnet,
            &sensors,
        )
        .unwrap();
        let sigma_position = (bound[(0, 0)] + bound[(1, 1)] + bound[(2, 2)]).sqrt();
        let sigma_angle = (bound[(3, 3)] + bound[(4, 4)]).sqrt();
        let found = (pose.position - position).norm() <= (5.0 * sigma_position).max(1e-3)
            && pose.direction.angle(&axis) <= (5.0 * sigma_angle).max(1f64.to_radians());
        match (pose.status.is_success(), found) {
            (true, true) => right += 1,
            (true, false) => wrong_but_converged += 1,
            (false, _) => {}
        }
    }
    let (acquisitions, recovered) = tracker.acquisitions();
    eprintln!("{frames} random poses and axes: {right} right, {wrong_but_converged} wrong but converged; acquisition {acquisitions}, recovered {recovered}");
    assert!(right as f64 >= 0.99 * frames as f64, "{right} right");
    assert!(
        wrong_but_converged as f64 <= 0.005 * frames as f64,
        "{wrong_but_converged} wrong"
    );
}

/// A rig that turns in the Earth's field sees a uniform background of 0.5 G turn in its own
/// frame: estimated with the pose in every frame, it costs the position only what the bound of
/// the larger layout says, and the tracker reaches that bound.
#[test]
fn a_turning_uniform_background_is_estimated_with_the_pose() {
    let rig = cube("\"position\", \"direction\", \"background\"");
    let mut tracker = Tracker::new(&rig);
    let layout = tracker.layout();
    assert!(layout.background && layout.magnet(0).direction);
    let truth = Vector3::new(0.03, -0.02, 0.17);
    let magnet = MagnetState {
        position: truth,
        moment: Vector3::new(0.3, -0.2, 1.0).normalize() * rig.magnets[0].strength,
    };
    let sensors = tracker.sensors().to_vec();
    let bound = crlb(rig.magnets[0].model.as_ref(), layout, &magnet, &sensors).unwrap();
    let position_bound = bound.view((0, 0), (3, 3)).into_owned();
    let without = crlb(
        rig.magnets[0].model.as_ref(),
        Layout::single(
            MagnetStates {
                direction: true,
                strength: false,
            },
            false,
        ),
        &magnet,
        &sensors,
    )
    .unwrap();
    let i = layout.background_index().unwrap();
    let unit = magtrack_tracker::state::BACKGROUND_UNIT;
    let background_block = bound.view((i, i), (3, 3)) * (unit * unit);
    let background_bound = background_block.trace().sqrt();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut position_sq, mut background_sq) = (0.0, 0.0);
    for _ in 0..TRIALS {
        let earth = Vector3::from_fn(|_, _| rng.random::<f64>() - 0.5).normalize() * 0.5e-4;
        let frame =
            rigs::measured_readings(&rig, &magnet, &rigs::nominal_errors(&rig, earth), &mut rng);
        tracker.set_guess(truth + Vector3::new(2e-3, -1e-3, 1e-3));
        let pose = tracker.track(0, &frame);
        assert!(pose.status.is_success(), "{pose:?}");
        position_sq += (pose.position - truth).norm_squared();
        background_sq += (pose.background - earth).norm_squared();
    }
    let n = TRIALS as f64;
    let rms = (position_sq / n).sqrt();
    let crlb_position = position_bound.trace().sqrt();
    let sd = rms_relative_sd(&position_bound);
    let cost = crlb_position / (without[(0, 0)] + without[(1, 1)] + without[(2, 2)]).sqrt();
    let background_rms = (background_sq / n).sqrt();
    // The bound does not depend on the background's value: one covariance for every frame.
    let background_sd = rms_relative_sd(&background_block);
    eprintln!(
        "background estimated: position RMS {rms:e} m, bound {crlb_position:e} m ({:.4}, allowed 1 +- {:.4}); the bound is {cost:.3}x the one with the field subtracted; background RMS {background_rms:e} T, bound {background_bound:e} T ({:.4}, allowed 1 +- {:.4})",
        rms / crlb_position,
        4.0 * sd,
        background_rms / background_bound,
        4.0 * background_sd
    );
    assert!((rms / crlb_position - 1.0).abs() < 4.0 * sd);
    assert!((background_rms / background_bound - 1.0).abs() < 4.0 * background_sd);
}

/// `simulate` on the cube whose magnet turns (configs/cube-eight-sensors-turning.toml, the axis
/// swinging 60 degrees along the path, 30000 poses): position and angle RMS errors within 4
/// standard deviations of their bounds, the deviation pooled over each pose's own bound (they
/// are a hundred times apart from the sensors to the far corners).
#[test]
fn a_turning_magnet_is_tracked_at_the_bound_along_the_path() {
    magtrack::plugins::link();
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors-turning.toml");
    let rig = Rig::load(&path).unwrap();
    assert!(
        magtrack_sim::simulation(&rig).trajectory.swing.si > 1.0,
        "a large swing"
    );
    let errors = magtrack_sim::ErrorModel::from_rig(&rig);
    let points = magtrack_sim::simulate(&rig, &errors, &|| {}).unwrap();
    assert!(points.iter().all(|p| p.status().is_success()));
    let rms = |f: &dyn Fn(&magtrack_sim::PointResult) -> f64| {
        (points.iter().map(|p| f(p).powi(2)).sum::<f64>() / points.len() as f64).sqrt()
    };
    let (position, position_bound) = (rms(&|p| p.error), rms(&|p| p.crlb));
    let (angle, angle_bound) = (rms(&|p| p.angle_error), rms(&|p| p.angle_crlb.unwrap()));
    // Each pose's bound as simulate takes it (the noise it draws, quantisation as q^2 / 12).
    let sensors = Tracker::uncalibrated(&rig)
        .with_noise(&errors.noise)
        .sensors()
        .to_vec();
    let layout = Layout::of_rig(&rig).unwrap();
    let blocks: Vec<(DMatrix<f64>, DMatrix<f64>)> = points
        .iter()
        .map(|p| {
            let magnet = MagnetState {
                position: p.truth,
                moment: p.true_axis * p.true_strength,
            };
            let c = crlb(rig.magnets[0].model.as_ref(), layout, &magnet, &sensors).unwrap();
            (
                c.view((0, 0), (3, 3)).into_owned(),
                c.view((3, 3), (2, 2)).into_owned(),
            )
        })
        .collect();
    let spread = blocks.iter().map(|(c, _)| c.trace().sqrt());
    let (smallest, largest) = spread.fold((f64::INFINITY, 0f64), |(a, b), v| (a.min(v), b.max(v)));
    let position_sd = pooled_rms_relative_sd(blocks.iter().map(|(c, _)| traces(c)));
    let angle_sd = pooled_rms_relative_sd(blocks.iter().map(|(_, c)| traces(c)));
    eprintln!(
        "turning: position {position:e} m, bound {position_bound:e} m ({:.4}, allowed 1 +- {:.4}); angle {:.3} deg, bound {:.3} deg ({:.4}, allowed 1 +- {:.4}); pose bounds {:.3} to {:.3} mm",
        position / position_bound,
        4.0 * position_sd,
        angle.to_degrees(),
        angle_bound.to_degrees(),
        angle / angle_bound,
        4.0 * angle_sd,
        smallest * 1e3,
        largest * 1e3
    );
    assert!((position / position_bound - 1.0).abs() < 4.0 * position_sd);
    assert!((angle / angle_bound - 1.0).abs() < 4.0 * angle_sd);
}
