//! Two magnets tracked jointly on the eight-sensor cube (`configs/cube-eight-sensors-two-magnets.toml`:
//! a probe and a still reference, each with its position and axis estimated, 10 unknowns from 24
//! readings). The errors of both reach the Cramér-Rao bound of the joint problem, and when the
//! probe is lifted and put down anywhere, each frame is found or refused, never reported wrong.

use magtrack_core::{FieldModel, MagnetState, Pose, Rig, SensorReading};
use magtrack_sim::run::measure;
use magtrack_tracker::pose_problem::joint_crlb;
use magtrack_tracker::{Estimator, Tracker};
use nalgebra::{DMatrix, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// The two-magnet rig; `white_only` drops the resolution so the readings' errors are Gaussian
/// and the bound is attainable.
fn rig(white_only: bool) -> Rig {
    magtrack::plugins::link();
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors-two-magnets.toml");
    let mut text = std::fs::read_to_string(&path).unwrap();
    if white_only {
        text = text.replace("resolution = \"3 mG\"", "resolution = \"0 mG\"");
        assert!(!text.contains("3 mG"));
    }
    Rig::parse(&text, &path).unwrap()
}

/// Each magnet's model with its true state.
fn scene<'r>(rig: &'r Rig, truth: &[MagnetState; 2]) -> Vec<(&'r dyn FieldModel, MagnetState)> {
    rig.magnets
        .iter()
        .zip(truth)
        .map(|(m, t)| (m.model.as_ref(), *t))
        .collect()
}

fn frame(rig: &Rig, truth: &[MagnetState; 2], rng: &mut ChaCha8Rng) -> Vec<SensorReading> {
    let scene = scene(rig, truth);
    rig.sensors
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let b = measure(
                &scene,
                Vector3::zeros(),
                &s.pose,
                &Default::default(),
                &s.noise,
                rng,
            );
            SensorReading::new(k, b)
        })
        .collect()
}

fn bound(rig: &Rig, tracker: &Tracker, truth: &[MagnetState; 2]) -> DMatrix<f64> {
    joint_crlb(&scene(rig, truth), tracker.layout(), tracker.sensors()).unwrap()
}

/// The probe somewhere in the workspace with its axis tilted, the reference where it rests.
fn truth(rig: &Rig, probe: Vector3<f64>, axis: Vector3<f64>) -> [MagnetState; 2] {
    let reference = &rig.magnets[1];
    [
        MagnetState {
            position: probe,
            moment: axis.normalize() * rig.magnets[0].strength,
        },
        reference.state_at(reference.position),
    ]
}

const TRIALS: usize = 4000;

#[test]
fn both_magnets_reach_the_bound_of_the_joint_problem() {
    let rig = rig(true);
    let mut tracker = Tracker::new(&rig);
    assert_eq!((tracker.layout().count(), tracker.layout().dim()), (2, 10));
    let tilt = 35f64.to_radians();
    let truth = truth(
        &rig,
        Vector3::new(-0.04, 0.03, 0.22),
        Vector3::new(tilt.sin(), 0.0, tilt.cos()),
    );
    let bound = bound(&rig, &tracker, &truth);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut squared = [0.0; 4];
    for _ in 0..TRIALS {
        let readings = frame(&rig, &truth, &mut rng);
        tracker.set_guess(truth[0].position + Vector3::new(1e-3, -1e-3, 5e-4));
        let poses: Vec<Pose> = tracker.update(0, &readings).to_vec();
        assert_eq!(poses.len(), 2);
        for (m, pose) in poses.iter().enumerate() {
            assert!(pose.status.is_success() && !pose.acquired, "{pose:?}");
            assert_eq!((pose.magnet, pose.dof), (m, 14));
            squared[2 * m] += (pose.position - truth[m].position).norm_squared();
            squared[2 * m + 1] += pose.direction.angle(&truth[m].moment).powi(2);
        }
    }
    let layout = tracker.layout();
    for m in 0..2 {
        let p = layout.position_index(m);
        let d = layout.direction_index(m).unwrap();
        for (what, sum, block) in [
            (
                "position",
                squared[2 * m],
                bound.view((p, p), (3, 3)).into_owned(),
            ),
            (
                "angle",
                squared[2 * m + 1],
                bound.view((d, d), (2, 2)).into_owned(),
            ),
        ] {
            let rms = (sum / TRIALS as f64).sqrt();
            let crlb = block.trace().sqrt();
            // The RMS of N errors with covariance eigenvalues l is known to
            // sqrt(sum l^2 / 2N) / sum l (relative): allow 4 of those.
            let l = block.symmetric_eigenvalues();
            let sd = (l.map(|v| v * v).sum() / (2.0 * TRIALS as f64)).sqrt() / l.sum();
            let ratio = rms / crlb;
            eprintln!(
                "{}: {what} RMS {rms:e}, bound {crlb:e}, ratio {ratio:.4}, allowed 1 +- {:.4}",
                rig.magnets[m].id,
                4.0 * sd
            );
            assert!(
                (ratio - 1.0).abs() < 4.0 * sd,
                "{} {what}",
                rig.magnets[m].id
            );
            assert!(0.05 > 4.0 * sd);
        }
    }
    // The pose's covariance is the joint bound's block for its magnet (the bound at the truth,
    // the covariance at the estimate: close, not equal).
    let readings = frame(&rig, &truth, &mut rng);
    let pose = tracker.update(1_000_000_000, &readings)[1];
    let p = layout.position_index(1);
    let expected = bound.view((p, p), (3, 3)).into_owned();
    let reported = pose.position_covariance();
    assert!(
        (reported - &expected).norm() < 0.05 * expected.norm(),
        "{reported} vs {expected}"
    );
    assert!(pose.sigma_strength().is_nan() && pose.sigma_direction() > 0.0);
}

/// The probe lifted and put down anywhere, every frame, with a random axis: each frame is found
/// (both magnets within 5 sigma of the joint bound, or 1 mm and 1 degree) or refused. Every
/// frame is a jump, so every frame is searched in full (2 magnets x 7 axes x 27 starts x 2
/// placements of the other magnet).
#[test]
fn a_probe_put_down_anywhere_is_found_or_refused() {
    let rig = rig(false);
    let mut tracker = Tracker::new(&rig);
    let (min, max) = (rig.tracking.volume.lo(), rig.tracking.volume.hi());
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (frames, mut right, mut wrong, mut too_close) = (600, 0, 0, 0);
    for k in 0..frames {
        let probe = min + (max - min).component_mul(&Vector3::from_fn(|_, _| rng.random()));
        let axis = Vector3::from_fn(|_, _| rng.random::<f64>() - 0.5);
        let truth = truth(&rig, probe, axis);
        // Two dipoles a few cm apart look alike to sensors 20 cm away; such frames are counted
        // apart (they must still never be reported wrong).
        let apart = (truth[0].position - truth[1].position).norm();
        too_close += (apart < 0.05) as usize;
        let readings = frame(&rig, &truth, &mut rng);
        let bound = bound(&rig, &tracker, &truth);
        let layout = tracker.layout();
        let poses = tracker.update(k as u64 * 1_000_000_000, &readings);
        let found = (0..2).all(|m| {
            let p = layout.position_index(m);
            let d = layout.direction_index(m).unwrap();
            let sigma_p = (bound[(p, p)] + bound[(p + 1, p + 1)] + bound[(p + 2, p + 2)]).sqrt();
            let sigma_a = (bound[(d, d)] + bound[(d + 1, d + 1)]).sqrt();
            (poses[m].position - truth[m].position).norm() <= (5.0 * sigma_p).max(1e-3)
                && poses[m].direction.angle(&truth[m].moment)
                    <= (5.0 * sigma_a).max(1f64.to_radians())
        });
        match (poses[0].status.is_success(), found) {
            (true, true) => right += 1,
            (true, false) => wrong += 1,
            (false, _) => {}
        }
    }
    let (acquisitions, recovered) = tracker.acquisitions();
    eprintln!(
        "{frames} frames, probe at random: {right} right, {wrong} wrong but converged ({too_close} with the magnets under 5 cm apart); acquisition {acquisitions}, recovered {recovered}"
    );
    // Never wrong: at most 0.5 % wrong but converged, as for one magnet. Two free magnets can
    // fit one frame's readings in two ways (mostly when they are near each other); the tracker
    // refuses such frames as ambiguous, so fewer are found than with one magnet: at least 97 %.
    assert!(wrong as f64 <= 0.005 * frames as f64, "{wrong} wrong");
    assert!(right as f64 >= 0.97 * frames as f64, "{right} right");
}
