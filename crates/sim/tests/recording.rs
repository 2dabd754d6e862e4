//! The first trial's raw readings, recorded (`simulate --write-samples`): the poses are those of a
//! run that records nothing, and the recorded readings are the ones the trial tracked, magnet away
//! first: a fresh tracker fed them gives the trial's poses to the bit.

use magtrack_core::{Rig, SensorReading};
use magtrack_sim::run::LEAD_IN_SECONDS;
use magtrack_sim::{simulate, simulate_recording_first, simulation, ErrorModel, PointResult};
use magtrack_tracker::{estimator_config, Tracker};
use std::path::Path;

/// Two sensors under the seed magnet, 1 mG white noise, the Earth's field; `extra` appended.
fn rig(extra: &str) -> Rig {
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_lm::LevenbergMarquardt::default());
    magtrack_simulated::link();
    magtrack_background::link();
    let sensor = |id: &str, x: f64| {
        format!(
            "[[sensors]]\nid = \"{id}\"\nposition = [{x}, 0, 0]\n\
             noise = {{ white = \"1 mG\", resolution = \"3 mG\" }}\ndriver = {{ type = \"simulated\" }}\n"
        )
    };
    let text = format!(
        "name = \"recorded\"\n[[magnets]]\nposition = [0, 0, 0.2]\n\
         model = {{ type = \"dipole\", moment = 1.04 }}\n{}{}\
         [simulation]\ntrials = 3\nbackground_field = [\"15 uT\", \"-4 uT\", \"-52.6 uT\"]\n\
         [simulation.trajectory]\npoints = 400\n{extra}",
        sensor("a", -0.02),
        sensor("b", 0.02),
    );
    Rig::parse(&text, Path::new("recorded.toml")).unwrap_or_else(|e| panic!("{e}"))
}

fn bits(points: &[PointResult]) -> Vec<[u64; 3]> {
    points
        .iter()
        .map(|p| p.pose.position.map(f64::to_bits).into())
        .collect()
}

/// Tracks `samples` (time, sensor, field) frame by frame as the simulator does: the first
/// `away` frames offered to the stages that learn from the stream, the rest solved.
fn track(
    rig: &Rig,
    samples: &[(u64, usize, nalgebra::Vector3<f64>)],
    away: usize,
) -> Vec<[u64; 3]> {
    let errors = ErrorModel::from_rig(rig);
    let config = estimator_config(rig, None).unwrap();
    let mut tracker = config.build(Tracker::new(rig).with_noise(&errors.noise));
    let n = rig.sensors.len();
    let mut poses = Vec::new();
    for (k, frame) in samples.chunks(n).enumerate() {
        if k < away {
            for (t_ns, sensor, field) in frame {
                tracker.observe(*sensor, *t_ns, field);
            }
            continue;
        }
        let readings: Vec<SensorReading> = frame
            .iter()
            .map(|(_, sensor, field)| SensorReading::new(*sensor, *field))
            .collect();
        let pose = tracker.update(frame[0].0, &readings)[0];
        poses.push(pose.position.map(f64::to_bits).into());
    }
    poses
}

#[test]
fn a_rig_that_learns_nothing_gets_ten_seconds_away_and_the_trials_own_readings() {
    let rig = rig("");
    let errors = ErrorModel::from_rig(&rig);
    let (points, samples) = simulate_recording_first(&rig, &errors, &|| {}).unwrap();
    assert_eq!(
        bits(&points),
        bits(&simulate(&rig, &errors, &|| {}).unwrap())
    );
    let rate = simulation(&rig).rate.si;
    let away = (LEAD_IN_SECONDS * rate) as usize;
    assert_eq!(samples.len(), 2 * (away + 400));
    // Frames 1/rate apart from 0, every sensor in each, in rig order.
    for (i, (t_ns, sensor, _)) in samples.iter().enumerate() {
        assert_eq!(*t_ns, magtrack_sim::frame_time_ns((i / 2) as u64, rate));
        assert_eq!(*sensor, i % 2);
    }
    // Magnet away: the Earth's field alone (548 mG), within the noise and the rounding.
    for (_, _, field) in &samples[..2 * away] {
        assert!((field.norm() - 548.4e-7).abs() < 10e-7, "{field:?}");
    }
    let trial: Vec<PointResult> = points.iter().filter(|p| p.trial == 0).copied().collect();
    assert_eq!(track(&rig, &samples[2 * away..], 0), bits(&trial));
}

#[test]
fn a_rig_with_a_background_window_records_what_the_window_learned_from() {
    let rig = rig("[[calibration]]\ntype = \"background\"\nwindow = \"2 s\"\n");
    let errors = ErrorModel::from_rig(&rig);
    let (points, samples) = simulate_recording_first(&rig, &errors, &|| {}).unwrap();
    assert_eq!(
        bits(&points),
        bits(&simulate(&rig, &errors, &|| {}).unwrap())
    );
    let away = samples.len() / 2 - 400;
    // The window's 2 s at 125 Hz, and the frame that closed it.
    assert!((250..=252).contains(&away), "{away} frames away");
    let trial: Vec<PointResult> = points.iter().filter(|p| p.trial == 0).copied().collect();
    assert_eq!(track(&rig, &samples, away), bits(&trial));
}
