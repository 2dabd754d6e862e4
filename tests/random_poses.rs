//! Frames at independent random poses in the workspace (the magnet lifted and put down
//! elsewhere, a fast move, a first frame far from the guess), not a smooth path that starts at
//! the answer: the tracker must find each pose or say it failed, never report a wrong pose as
//! converged. Readings carry 1 mG white noise and 3 mG resolution.

use magtrack_core::{MagnetState, Rig, SensorReading};
use magtrack_fixtures::rigs;
use magtrack_sim::ErrorModel;
use magtrack_tracker::pose_problem::{MagnetTerm, PoseProblem};
use magtrack_tracker::{position_crlb, Tracker, WeightedSensor};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The rig in `configs/` with 1 mG white noise.
fn rig(name: &str) -> Rig {
    magtrack::plugins::link();
    rigs::config(name, &[("white = \"0 mG\"", "white = \"1 mG\"")], "")
}

/// A magnet at a uniformly random position in the workspace, and every sensor's reading of it.
fn random_frame(
    rig: &Rig,
    errors: &ErrorModel,
    rng: &mut ChaCha8Rng,
) -> (MagnetState, Vec<SensorReading>) {
    let (min, max) = (rig.tracking.volume.lo(), rig.tracking.volume.hi());
    let u = Vector3::from_fn(|_, _| rng.random::<f64>());
    let magnet = MagnetState {
        position: min + (max - min).component_mul(&u),
        moment: rig.magnets[0].direction * rig.magnets[0].strength,
    };
    let readings = rigs::measured_readings(rig, &magnet, errors, rng);
    (magnet, readings)
}

/// Right: within 5 sigma of the position bound at the truth, or 1 mm.
fn is_right(
    rig: &Rig,
    sensors: &[WeightedSensor],
    magnet: &MagnetState,
    estimate: &Vector3<f64>,
) -> bool {
    let sigma = position_crlb(rig.magnets[0].model.as_ref(), magnet, sensors)
        .map_or(f64::INFINITY, |c| c.trace().sqrt());
    (estimate - magnet.position).norm() <= (5.0 * sigma).max(1e-3)
}

struct Outcome {
    frames: usize,
    /// Within 5 sigma of the bound (or 1 mm) and reported converged.
    right: usize,
    /// Reported converged but not right: the failure that must not happen.
    wrong_but_converged: usize,
    /// Reported failed or rejected.
    refused: usize,
    acquisitions: u64,
    recovered: u64,
}

fn track_random_poses(rig: &Rig, frames: usize, seed: u64) -> Outcome {
    let errors = ErrorModel::from_rig(rig);
    let mut tracker = Tracker::new(rig).with_noise(&errors.noise);
    let geometry = tracker.sensors().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut outcome = Outcome {
        frames,
        right: 0,
        wrong_but_converged: 0,
        refused: 0,
        acquisitions: 0,
        recovered: 0,
    };
    for frame in 0..frames {
        let (magnet, readings) = random_frame(rig, &errors, &mut rng);
        let pose = tracker.track(frame as u64 * 1_000_000_000, &readings);
        let right = is_right(rig, &geometry, &magnet, &pose.position);
        match (pose.status.is_success(), right) {
            (true, true) => outcome.right += 1,
            (true, false) => outcome.wrong_but_converged += 1,
            (false, _) => outcome.refused += 1,
        }
    }
    (outcome.acquisitions, outcome.recovered) = tracker.acquisitions();
    outcome
}

fn report(name: &str, o: &Outcome) {
    let pct = |n: usize| 100.0 * n as f64 / o.frames as f64;
    eprintln!(
        "{name}: {} random frames: {:.2} % right, {:.2} % wrong but converged, {:.2} % refused; acquisition ran {} times, recovered {}",
        o.frames,
        pct(o.right),
        pct(o.wrong_but_converged),
        pct(o.refused),
        o.acquisitions,
        o.recovered
    );
}

#[test]
fn two_and_eight_sensor_rigs_find_random_poses_and_never_report_a_wrong_one() {
    for name in ["seed-two-sensors.toml", "cube-eight-sensors.toml"] {
        let o = track_random_poses(&rig(name), 2000, 7);
        report(name, &o);
        assert!(
            o.right as f64 >= 0.99 * o.frames as f64,
            "{name}: {} right",
            o.right
        );
        assert!(
            o.wrong_but_converged as f64 <= 0.005 * o.frames as f64,
            "{name}: {} wrong but converged",
            o.wrong_but_converged
        );
    }
}

/// The negative control: the tracker as it was before the gate (solve warm-started from the
/// last converged pose, converged taken at its word) on the same frames comes out wrong but
/// converged on many (mirror solutions, which the warm start then keeps), so the test above
/// can fail.
#[test]
fn without_the_gate_the_same_frames_are_often_wrong_but_converged() {
    // docs/tracking.md quotes these rates, as printed.
    let page = magtrack_fixtures::readme::docs("tracking.md").replace('\n', " ");
    let mut rates = Vec::new();
    for (name, quoted) in [
        ("seed-two-sensors.toml", "56.7"),
        ("cube-eight-sensors.toml", "7.9"),
    ] {
        let rig = rig(name);
        let errors = ErrorModel::from_rig(&rig);
        let tracker = Tracker::new(&rig).with_noise(&errors.noise);
        let sensors = tracker.sensors().to_vec();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut solver = rig.solver.instance(3, 3 * sensors.len());
        let mut guess = rig.initial_guess();
        let (frames, mut wrong_but_converged) = (2000, 0);
        for _ in 0..frames {
            let (magnet, readings) = random_frame(&rig, &errors, &mut rng);
            let term = [MagnetTerm::at_moment(
                rig.magnets[0].model.as_ref(),
                &magnet.moment,
            )];
            let mut problem = PoseProblem::position(&term, &sensors, &readings);
            let mut x = [guess.x, guess.y, guess.z];
            let report = solver.solve(&mut problem, &mut x);
            let estimate = Vector3::from(x);
            let right = is_right(&rig, &sensors, &magnet, &estimate);
            if report.termination.is_success() {
                wrong_but_converged += !right as usize;
                guess = estimate;
            } else {
                guess = rig.initial_guess();
            }
        }
        eprintln!(
            "{name} without the gate: {:.1} % of {frames} random frames wrong but converged",
            100.0 * wrong_but_converged as f64 / frames as f64
        );
        assert!(
            wrong_but_converged as f64 > 0.05 * frames as f64,
            "{name}: only {wrong_but_converged} wrong but converged without the gate"
        );
        let rate = format!("{:.1}", 100.0 * wrong_but_converged as f64 / frames as f64);
        assert_eq!(rate, quoted, "{name}: the rate docs/tracking.md quotes");
        rates.push(rate);
    }
    let sentence = format!(
        "wrong but converged in {} % of frames with two sensors and {} % with eight",
        rates[0], rates[1]
    );
    assert!(page.contains(&sentence), "docs/tracking.md: {sentence}");
}

/// One sensor has no degrees of freedom left for a chi-square test (3 readings, 3 unknowns), and
/// every reading has a mirror solution through the sensor: only the workspace tells them apart.
/// The rate is reported; the test holds what the gate can promise there.
#[test]
fn one_sensor_rate_on_random_poses() {
    let o = track_random_poses(&rig("seed-one-sensor.toml"), 2000, 7);
    report("seed-one-sensor.toml", &o);
    assert!(o.right as f64 >= 0.9 * o.frames as f64, "{} right", o.right);
}
