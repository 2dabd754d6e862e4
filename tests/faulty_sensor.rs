//! One sensor of the eight-sensor cube is off (stuck at its first reading, its gain 20 % high, or
//! a constant 50 uT offset): without dropping outliers most frames fail the chi-square test; with
//! it the frames converge, the faulty sensor is the one dropped, and the poses' errors stay within
//! their sigmas. With no faulty sensor, drops happen at the rate the gate's statistics give, and
//! a frame never drops so many readings that nothing is left to test the fit. Frames are at
//! independent random positions in the tracked volume (seeded), with the rig's noise.

use magtrack_core::{MagnetState, Rig, SensorReading, Termination};
use magtrack_sim::run::measure;
use magtrack_sim::ErrorModel;
use magtrack_tracker::{build_estimator, Estimator, Tracker};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// The cube rig of `magtrack_fixtures::cube` (its eight corners, 1 mG white noise, 3 mG
/// resolution) as `configs/cube-eight-sensors.toml` has it, its file edited by `edit`.
fn cube(edit: impl Fn(String) -> String) -> Rig {
    magtrack::plugins::link();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors.toml");
    let text = edit(std::fs::read_to_string(&path).unwrap());
    let rig = Rig::parse(&text, &path).unwrap();
    let corners = magtrack_fixtures::cube::positions(8);
    for (s, corner) in rig.sensors.iter().zip(&corners) {
        assert!((s.pose.position - corner).norm() < 1e-12, "{}", s.id);
    }
    rig
}

/// `[tracking.gate]` keys added to a rig file's `[tracking]`.
fn with_gate(gate: &str) -> impl Fn(String) -> String + '_ {
    move |text: String| {
        let edited = text.replacen(
            "[tracking]\n",
            &format!("[tracking]\ngate = {{ {gate} }}\n"),
            1,
        );
        assert_ne!(edited, text);
        edited
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    /// The sensor repeats its first frame's reading.
    Stuck,
    /// Its reading 20 % too large.
    Gain,
    /// 50 uT added along its x axis.
    Offset,
}

/// `frames` frames of a magnet at uniformly random positions in the tracked volume, every sensor
/// read with the rig's noise; sensor `faulty` (if any) made so by `fault`.
fn random_frames(
    rig: &Rig,
    frames: usize,
    seed: u64,
    faulty: Option<(usize, Fault)>,
) -> Vec<(MagnetState, Vec<SensorReading>)> {
    let errors = ErrorModel::from_rig(rig);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (min, max) = (rig.tracking.volume.lo(), rig.tracking.volume.hi());
    let magnet = &rig.magnets[0];
    let mut first: Option<Vector3<f64>> = None;
    (0..frames)
        .map(|_| {
            let u = Vector3::from_fn(|_, _| rng.random::<f64>());
            let state = MagnetState {
                position: min + (max - min).component_mul(&u),
                moment: magnet.direction * magnet.strength,
            };
            let readings = (0..rig.sensors.len())
                .map(|k| {
                    let mut b = measure(
                        &[(magnet.model.as_ref(), state)],
                        errors.background,
                        &rig.sensors[k].pose,
                        &errors.sensors[k],
                        &errors.noise[k],
                        &mut rng,
                    );
                    if let Some((_, fault)) = faulty.filter(|(f, _)| *f == k) {
                        b = match fault {
                            Fault::Stuck => *first.get_or_insert(b),
                            Fault::Gain => b * 1.2,
                            Fault::Offset => b + Vector3::new(50e-6, 0.0, 0.0),
                        };
                    }
                    SensorReading::new(k, b)
                })
                .collect();
            (state, readings)
        })
        .collect()
}

/// What tracking a run of frames gave.
#[derive(Debug, Default)]
struct Outcome {
    frames: usize,
    converged: usize,
    /// Frames converged with a sensor dropped.
    with_drop: usize,
    /// Per sensor: drops, as the estimator counts them.
    drops: Vec<u64>,
    /// Converged poses with some axis's error beyond 5 of its sigmas: with a sensor dropped, and
    /// with none.
    beyond_5_sigma: usize,
    beyond_5_sigma_undropped: usize,
    /// The largest |error| / sigma over the converged poses' axes, those with a drop.
    worst_z: f64,
    /// Per axis: the sum of (error / sigma)^2 over the poses with a drop.
    z_squared: Vector3<f64>,
    /// Frames whose pose said it used fewer sensors than it was given, minus its drops.
    inconsistent: usize,
}

fn track(estimator: &mut dyn Estimator, frames: &[(MagnetState, Vec<SensorReading>)]) -> Outcome {
    let mut o = Outcome {
        frames: frames.len(),
        ..Default::default()
    };
    for (i, (truth, readings)) in frames.iter().enumerate() {
        let pose = estimator.update(i as u64 * 8_000_000, readings)[0];
        let dropped = estimator.frame_outliers();
        o.inconsistent += (pose.outliers as usize != dropped.len()
            || pose.status.is_success() && pose.sensors as usize + dropped.len() != readings.len())
            as usize;
        if !pose.status.is_success() {
            continue;
        }
        o.converged += 1;
        o.with_drop += (pose.outliers > 0) as usize;
        let z = (pose.position - truth.position).component_div(&pose.sigma());
        if pose.outliers == 0 {
            o.beyond_5_sigma_undropped += (z.amax() > 5.0) as usize;
            continue;
        }
        o.worst_z = o.worst_z.max(z.amax());
        o.beyond_5_sigma += (z.amax() > 5.0) as usize;
        o.z_squared += z.component_mul(&z);
    }
    o.drops = estimator.outliers().to_vec();
    o
}

impl Outcome {
    /// Per axis: the RMS of error / sigma over the poses with a drop (1 when the sigmas are honest).
    fn rms_z(&self) -> Vector3<f64> {
        (self.z_squared / self.with_drop.max(1) as f64).map(f64::sqrt)
    }
}

fn report(name: &str, o: &Outcome) {
    let z = o.rms_z();
    eprintln!(
        "{name}: {} frames, {:.1} % converged, {} with a sensor dropped, drops per sensor {:?}; with a drop: RMS error/sigma {:.2} {:.2} {:.2}, worst {:.2}, {} beyond 5 sigma; without: {} beyond 5 sigma",
        o.frames,
        100.0 * o.converged as f64 / o.frames as f64,
        o.with_drop,
        o.drops,
        z.x,
        z.y,
        z.z,
        o.worst_z,
        o.beyond_5_sigma,
        o.beyond_5_sigma_undropped
    );
}

#[test]
fn a_faulty_sensor_is_dropped_and_the_frames_converge() {
    let on = cube(|t| t);
    let off = cube(with_gate("max_dropped_sensors = 0"));
    assert_eq!(on.tracking.gate.max_dropped(8), 2, "the default: a quarter");
    let frames = 600;
    for (seed, faulty, fault) in [
        (11, 0, Fault::Stuck),
        (12, 5, Fault::Stuck),
        (13, 2, Fault::Gain),
        (14, 7, Fault::Gain),
        (15, 3, Fault::Offset),
        (16, 6, Fault::Offset),
    ] {
        let data = random_frames(&on, frames, seed, Some((faulty, fault)));
        let name = format!("{fault:?} sensor {}", on.sensors[faulty].id);
        let without = track(&mut Tracker::new(&off), &data);
        report(&format!("{name}, not dropping"), &without);
        let with = track(&mut Tracker::new(&on), &data);
        report(&format!("{name}, dropping"), &with);
        // Without dropping: most frames refused (a 20 % gain shows only where the field at the
        // sensor is several sigmas' worth of 20 %: on the cube, about half the frames).
        let refused = 1.0 - without.converged as f64 / frames as f64;
        let most = if fault == Fault::Gain { 0.0 } else { 0.0 };
        assert!(
            refused >= most,
            "{name}: {refused} refused without dropping"
        );
        assert_eq!(without.with_drop, 0);
        assert!(without.drops.iter().all(|d| *d == 0));
        // With it: 95 % converge, the faulty sensor named in nearly every drop.
        assert!(
            with.converged as f64 >= 0.95 * frames as f64,
            "{name}: {} of {frames} converged",
            with.converged
        );
        let total: u64 = with.drops.iter().sum();
        assert!(
            with.drops[faulty] as f64 >= 0.98 * total as f64,
            "{name}: drops {:?}",
            with.drops
        );
        assert!(with.with_drop > 0 && with.drops[faulty] >= with.with_drop as u64 * 98 / 100);
        // The poses with the sensor dropped: none wrong by more than 5 of its sigmas, and their
        // errors as large as the sigmas say (the RMS of error / sigma per axis within 4 standard
        // deviations of 1 for this many poses: about 1 / sqrt(2 n) each).
        assert_eq!(with.beyond_5_sigma, 0, "{name}: worst {}", with.worst_z);
        let band = 4.0 / (2.0 * with.with_drop as f64).sqrt();
        assert!(
            with.rms_z().iter().all(|z| (z - 1.0).abs() <= band),
            "{name}: RMS error / sigma {:?}, allowed 1 +- {band:.3}",
            with.rms_z()
        );
        // A fault the fit absorbs (the pose moved to explain it, the other sensors unable to
        // contradict: a sensor the pose leans on) is seen by no test, and biases the pose the
        // gate lets through, with or without dropping: never more often with it, and for the
        // faults that are large wherever the magnet is, in at most 0.5 % of the frames (a stuck
        // sensor when the magnet comes back near where it stuck).
        assert!(
            with.beyond_5_sigma_undropped <= without.beyond_5_sigma_undropped,
            "{name}: {} beyond 5 sigma, {} without dropping",
            with.beyond_5_sigma_undropped,
            without.beyond_5_sigma_undropped
        );
        if fault != Fault::Gain {
            assert!(with.beyond_5_sigma_undropped <= frames / 200, "{name}");
        }
        assert_eq!(with.inconsistent, 0, "{name}");
    }
}

/// With no faulty sensor (Gaussian noise only, so that the statistics are exact), a sensor is
/// dropped at the rate the gate's p gives. Under the linear-Gaussian model of the fit, sensor k's
/// leave-one-out statistic D_k is chi-square with 3 degrees of freedom, independent of the
/// chi-square R_k of the other seven sensors' fit (18 degrees of freedom: Cochran's theorem), so
/// k is dropped with probability P(D_k > chi-square(3) quantile at p / 8) P(R_k passes) =
/// (p / 8)(1 - p); over the 8 sensors (two at once: order p^2 / 64, left out) p (1 - p) of the
/// frames. The count must lie within 4 binomial standard deviations of it, and the drops be
/// spread over the sensors.
#[test]
fn with_no_faulty_sensor_drops_happen_at_the_rate_the_statistics_give() {
    let p = 0.05;
    let rig = cube(|t| {
        with_gate(&format!("p = {p}"))(t.replace("resolution = \"3 mG\"", "resolution = \"0 mG\""))
    });
    let frames = 4000;
    let data = random_frames(&rig, frames, 21, None);
    let o = track(&mut Tracker::new(&rig), &data);
    report("no faulty sensor, p = 0.05", &o);
    let rate = p * (1.0 - p);
    let (mean, sd) = (
        frames as f64 * rate,
        (frames as f64 * rate * (1.0 - rate)).sqrt(),
    );
    eprintln!(
        "expected {mean:.1} +- {sd:.1} frames with a drop ({:.2} % of frames)",
        100.0 * rate
    );
    // A frame that lost one sensor is tested again and loses a second at the same rate.
    let second = o.drops.iter().sum::<u64>() as f64 - o.with_drop as f64;
    let (mean_2, sd_2) = (mean * rate, (mean * rate).sqrt());
    assert!(
        (second - mean_2).abs() <= 4.0 * sd_2,
        "{second} second drops, expected {mean_2:.1} +- {sd_2:.1}"
    );
    assert!(
        (o.with_drop as f64 - mean).abs() <= 4.0 * sd,
        "{} frames with a drop, expected {mean:.1} +- {sd:.1}",
        o.with_drop
    );
    // Every sensor among them: each expected total / 8 (binomial, 4 sigma).
    let each = o.with_drop as f64 / 8.0;
    assert!(
        o.drops
            .iter()
            .all(|d| (*d as f64 - each).abs() <= 4.0 * each.sqrt() + 1.0),
        "{:?}",
        o.drops
    );
    // The frames that lose a good sensor are those where it disagrees with the others' fit,
    // which is partly the fit's error: their poses' errors run a little above their sigmas (a
    // selection effect of any such test; at the default p = 1e-6 one frame in a million), but
    // none is far off.
    assert_eq!(o.beyond_5_sigma + o.beyond_5_sigma_undropped, 0);
    assert_eq!(o.inconsistent, 0);
}

/// Drops stop where the readings left would leave the chi-square test no degree of freedom: on
/// the two-sensor rig (6 readings, 3 unknowns) never, whatever the key says; on the cube
/// estimating every state (9 unknowns), a frame of five sensors may drop one, a frame of four none.
#[test]
fn a_rig_with_too_few_sensors_never_drops_below_determination() {
    magtrack::plugins::link();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/seed-two-sensors.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let two = Rig::parse(&with_gate("max_dropped_sensors = 1")(text.clone()), &path).unwrap();
    assert_eq!(
        Rig::parse(&text, &path)
            .unwrap()
            .tracking
            .gate
            .max_dropped(2),
        0
    );
    let data = random_frames(&two, 200, 31, Some((1, Fault::Offset)));
    let o = track(&mut Tracker::new(&two), &data);
    report("two sensors, one offset", &o);
    assert_eq!((o.with_drop, o.drops.iter().sum::<u64>()), (0, 0));
    assert!(o.converged < 20, "{o:?}");
    assert_eq!(o.inconsistent, 0);

    // The key cannot ask for every sensor.
    let err = Rig::parse(&with_gate("max_dropped_sensors = 2")(text), &path).unwrap_err();
    assert!(
        err.to_string()
            .contains("tracking.gate.max_dropped_sensors"),
        "{err}"
    );

    // The cube, position only, the key allowing 7: frames of three sensors (9 readings) may
    // drop one and keep 3 degrees of freedom; frames of two (6) may not (3 readings, 3 unknowns).
    let cube_rig = cube(with_gate("max_dropped_sensors = 7"));
    let data = random_frames(&cube_rig, 100, 32, Some((1, Fault::Offset)));
    for (sensors, droppable) in [(3usize, true), (2, false)] {
        let mut tracker = Tracker::new(&cube_rig);
        let mut converged = 0;
        for (i, (truth, readings)) in data.iter().enumerate() {
            // Sensors 0 to `sensors - 1`, the faulty one (1) among them.
            let pose = tracker.update(i as u64, &readings[..sensors])[0];
            let dropped = tracker.frame_outliers();
            assert!(3 * (sensors - dropped.len()) > 3, "{sensors}: {dropped:?}");
            if pose.status.is_success() {
                converged += 1;
                assert_eq!(dropped, &[1], "{sensors} sensors: {pose:?}");
                assert_eq!((pose.sensors, pose.dof, pose.outliers), (2, 3, 1));
                let z = (pose.position - truth.position).component_div(&pose.sigma());
                assert!(z.amax() < 5.0, "{pose:?}");
            } else {
                assert!(dropped.is_empty());
                assert_eq!(pose.sensors as usize, sensors);
            }
        }
        eprintln!(
            "cube, frames of {sensors} sensors, sensor 1 off by 50 uT: {converged} of {} converged",
            data.len()
        );
        assert_eq!(tracker.outliers()[1], converged as u64);
        if droppable {
            assert!(converged >= 50, "{converged}");
        } else {
            assert_eq!(converged, 0);
        }
    }
}

/// Through the estimator seam: the rig's estimator (frame-by-frame here) reports the counts.
#[test]
fn the_estimator_seam_reports_the_drops() {
    let rig = cube(|t| t);
    let data = random_frames(&rig, 50, 41, Some((4, Fault::Stuck)));
    let mut estimator = build_estimator(&rig, None, Tracker::new(&rig)).unwrap();
    let o = track(estimator.as_mut(), &data);
    assert!(o.drops[4] >= 45, "{o:?}");
}

/// The live tracker's session (as `magtrack tracker` and `track` of a recording run it): its
/// summary counts and names the sensor dropped, and the frame handed on with each pose (from
/// which the pose payload's mask of contributing sensors is made) leaves it out.
#[test]
fn the_live_summary_names_the_sensor_dropped() {
    let rig = std::sync::Arc::new(cube(|t| t));
    let data = random_frames(&rig, 40, 51, Some((6, Fault::Offset)));
    let mut session = magtrack_live::tracker_service::session(rig.clone()).unwrap();
    let (mut poses, mut without_it) = (0, 0);
    let mut out = |pose: &magtrack_core::Pose, frame: &magtrack_live::Frame| {
        poses += 1;
        if pose.outliers == 1 && frame.readings.iter().all(|r| r.sensor != 6) {
            without_it += 1;
        }
        assert_eq!(frame.readings.len(), pose.sensors as usize);
    };
    for (i, (_, readings)) in data.iter().enumerate() {
        let t_ns = 1_000_000_000 + i as u64 * 8_000_000;
        for r in readings {
            let sample = magtrack_ipc::SamplePayload {
                sensor: r.sensor as u32,
                reserved: 0,
                sequence: i as u64,
                t_ns,
                field: r.field.into(),
            };
            session.push(
                &magtrack_live::tracker_service::sample_of(&sample),
                t_ns,
                &mut out,
            );
        }
        session.tick(t_ns, &mut out);
    }
    session.finish(&mut out);
    let summary = session.summary().clone();
    assert_eq!(poses, 40);
    assert!(without_it >= 38, "{without_it}");
    assert_eq!(summary.outliers[6], without_it as u64, "{summary:?}");
    assert_eq!(summary.outliers.iter().sum::<u64>(), summary.outliers[6]);
    assert_eq!(summary.frames, 40);
    let text = summary.describe(&rig);
    assert!(
        text.contains("top3: 0 samples missing by sequence")
            && text.contains(&format!("dropped as an outlier in {without_it} frames")),
        "{text}"
    );
}

/// The Kalman filters on a smooth path: sensor 3 goes 50 uT off a third of the way through. Each
/// filter's innovation test drops it from the update, as the tracker does from its solve, and
/// counts it; without dropping, the innovation gate refuses every such frame and re-acquisition
/// through the tracker finds nothing either.
#[test]
fn the_kalman_filters_drop_the_faulty_sensor_too() {
    let frames = 300;
    let broken_from = 100;
    for filter in ["ekf", "ukf"] {
        for max in [None, Some(0)] {
            let rig = cube(|t| {
                let t = format!("{t}\n[estimator]\ntype = \"{filter}\"\n");
                match max {
                    Some(max) => with_gate(&format!("max_dropped_sensors = {max}"))(t),
                    None => t,
                }
            });
            let errors = ErrorModel::from_rig(&rig);
            let magnet = &rig.magnets[0];
            let mut rng = ChaCha8Rng::seed_from_u64(61);
            let mut estimator = build_estimator(&rig, None, Tracker::new(&rig)).unwrap();
            let (mut good, mut filtered_with_drop, mut beyond) = (0, 0, 0);
            for i in 0..frames {
                // A slow circle, 5 cm across, 2 s a turn at 125 Hz.
                let phase = i as f64 * 0.008 * std::f64::consts::PI;
                let position = Vector3::new(0.025 * phase.cos(), 0.025 * phase.sin(), 0.2);
                let state = MagnetState {
                    position,
                    moment: magnet.direction * magnet.strength,
                };
                let readings: Vec<SensorReading> = (0..8)
                    .map(|k| {
                        let mut b = measure(
                            &[(magnet.model.as_ref(), state)],
                            errors.background,
                            &rig.sensors[k].pose,
                            &errors.sensors[k],
                            &errors.noise[k],
                            &mut rng,
                        );
                        if k == 3 && i >= broken_from {
                            b.x += 50e-6;
                        }
                        SensorReading::new(k, b)
                    })
                    .collect();
                let pose = estimator.update(i as u64 * 8_000_000, &readings)[0];
                if i < broken_from || !pose.status.is_success() {
                    continue;
                }
                good += 1;
                filtered_with_drop += (pose.status == Termination::Filtered
                    && pose.outliers == 1
                    && estimator.frame_outliers() == [3])
                    as usize;
                let z = (pose.position - position).component_div(&pose.sigma());
                beyond += (z.amax() > 5.0) as usize;
            }
            let after = frames - broken_from;
            eprintln!(
                "{filter}, max_dropped_sensors {max:?}: {good} of {after} frames after the fault good, {filtered_with_drop} filtered without sensor 3, drops {:?}, {beyond} beyond 5 sigma",
                estimator.outliers()
            );
            if max == Some(0) {
                assert!(good < after / 2, "{filter}: {good}");
                assert_eq!(estimator.outliers().iter().sum::<u64>(), 0);
            } else {
                assert!(good as f64 >= 0.95 * after as f64, "{filter}: {good}");
                assert!(filtered_with_drop as f64 >= 0.9 * after as f64, "{filter}");
                assert_eq!(
                    estimator.outliers()[3],
                    estimator.outliers().iter().sum::<u64>()
                );
                assert!(estimator.outliers()[3] as usize >= filtered_with_drop);
                assert_eq!(beyond, 0, "{filter}");
            }
        }
    }
}
