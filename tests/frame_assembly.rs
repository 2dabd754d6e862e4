//! Frames are time slots, not arrival orders: samples of the eight-sensor turning rig delivered
//! out of order and late, by a seeded schedule on a simulated host clock (no sleeping), give
//! exactly the poses, bit for bit, of the same assembler fed the samples it accepted in time
//! order (what `magtrack track` does with a file), one frame per frame time; a sample that comes
//! after its slot closed is dropped and counted, never made a frame of its own.

use magtrack_core::{MagnetState, Rig};
use magtrack_sim::run::measure;
use magtrack_sim::ErrorModel;
use magtrack_tracker::frames::{Arrival, Frame, FrameAssembler, FramePolicy};
use magtrack_tracker::{Estimator, Tracker};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

const MS: u64 = 1_000_000;
/// 125 Hz.
const PERIOD: u64 = 8 * MS;

fn rig() -> Rig {
    magtrack::plugins::link();
    Rig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors-turning.toml"),
    )
    .unwrap()
}

/// A sample as a driver stamps it.
#[derive(Debug, Clone, Copy)]
struct Sample {
    sensor: usize,
    t_ns: u64,
    field: Vector3<f64>,
}

/// `frames` frames of every sensor along a circle with the axis tilting, each sensor stamping
/// its sample a few tens of microseconds after the frame's tick (its own clock read).
fn samples(rig: &Rig, frames: usize, rng: &mut ChaCha8Rng) -> Vec<Sample> {
    let errors = ErrorModel::from_rig(rig);
    let mut out = Vec::new();
    for k in 0..frames {
        let phase = k as f64 * 0.02;
        let magnet = MagnetState {
            position: Vector3::new(0.06 * phase.cos(), 0.06 * phase.sin(), 0.15),
            moment: Vector3::new(0.5 * phase.sin(), 0.3, 1.0).normalize() * rig.magnets[0].strength,
        };
        for (sensor, s) in rig.sensors.iter().enumerate() {
            let field = measure(
                &[(rig.magnets[0].model.as_ref(), magnet)],
                errors.background,
                &s.pose,
                &errors.sensors[sensor],
                &errors.noise[sensor],
                rng,
            );
            let t_ns = 1_000 * MS + k as u64 * PERIOD + 37_000 * sensor as u64;
            out.push(Sample {
                sensor,
                t_ns,
                field,
            });
        }
    }
    out
}

/// Solves every frame the assembler has closed; the poses as text (Debug prints each f64 as its
/// shortest round trip, so equal text is equal bits).
fn solve(assembler: &mut FrameAssembler, tracker: &mut Tracker, out: &mut Vec<(Frame, String)>) {
    while let Some(frame) = assembler.pop() {
        let poses = format!("{:?}", tracker.update(frame.t_ns, &frame.readings));
        out.push((frame, poses));
    }
}

#[test]
fn out_of_order_and_late_samples_give_the_poses_of_time_order() {
    let rig = rig();
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let samples = samples(&rig, 400, &mut rng);
    let policy = FramePolicy::Window {
        window: magtrack_core::units::Time::new(0.004),
    };
    let live = vec![true; rig.sensors.len()];
    // Each sensor's driver delivers in its own order with its own delay (0-12 ms, one in 40
    // samples 25-60 ms late, past the 20 ms budget): arrivals interleave across sensors.
    let mut arrivals: Vec<(u64, Sample)> = samples
        .iter()
        .map(|s| {
            let delay = if rng.random::<f64>() < 0.025 {
                rng.random_range(25 * MS..60 * MS)
            } else {
                rng.random_range(0..12 * MS)
            };
            (s.t_ns + delay, *s)
        })
        .collect();
    arrivals.sort_by_key(|(at, s)| (*at, s.sensor));
    // A driver delivers its own samples in order: a late one holds back the ones behind it.
    let mut last = vec![0u64; rig.sensors.len()];
    for (at, s) in arrivals.iter_mut() {
        *at = (*at).max(last[s.sensor]);
        last[s.sensor] = *at;
    }
    arrivals.sort_by_key(|(at, s)| (*at, s.t_ns, s.sensor));

    let mut live_assembler = FrameAssembler::new(policy, rig.sensors.len());
    let mut tracker = Tracker::new(&rig);
    let mut live_poses = Vec::new();
    let mut accepted = Vec::new();
    let mut late = 0;
    let mut clock = 0u64;
    for (at, s) in &arrivals {
        // The host clock ticks every millisecond between arrivals, as the tracker's wait does.
        while clock + MS < *at {
            clock += MS;
            live_assembler.tick(clock, &live);
            solve(&mut live_assembler, &mut tracker, &mut live_poses);
        }
        clock = *at;
        match live_assembler.push(s.sensor, s.t_ns, s.field, *at, &live) {
            Arrival::Accepted => accepted.push(*s),
            Arrival::Late => late += 1,
            Arrival::Duplicate => panic!("no sensor reports twice in a slot: {s:?}"),
        }
        live_assembler.tick(*at, &live);
        solve(&mut live_assembler, &mut tracker, &mut live_poses);
    }
    live_assembler.flush();
    solve(&mut live_assembler, &mut tracker, &mut live_poses);
    assert_eq!(live_assembler.dropped().late, late);
    assert!(late > 10, "the schedule has late samples: {late}");

    // One frame per frame time, in time order, each with the readings of its own slot.
    assert_eq!(live_poses.len(), 400);
    for (k, (frame, _)) in live_poses.iter().enumerate() {
        // The frame's time is its earliest sample's (sensor 0's, unless that one was late).
        let slot = 1_000 * MS + k as u64 * PERIOD;
        assert!(
            (slot..slot + MS).contains(&frame.t_ns),
            "frame {k} at {}",
            frame.t_ns
        );
        let first = frame.readings[0].sensor as u64;
        assert_eq!(frame.t_ns, slot + 37_000 * first, "frame {k}");
        assert!(frame.readings.windows(2).all(|w| w[0].sensor < w[1].sensor));
    }
    let partial = live_poses
        .iter()
        .filter(|(f, _)| f.readings.len() < rig.sensors.len())
        .count();
    assert!(
        partial > 0,
        "some frames were solved without their late samples"
    );

    // The accepted samples in time order through a fresh assembler and tracker, on their own
    // time as the clock (`track`): the same frames and the same poses, bit for bit.
    accepted.sort_by_key(|s| (s.t_ns, s.sensor));
    let mut offline = FrameAssembler::new(policy, rig.sensors.len());
    let mut tracker = Tracker::new(&rig);
    let mut offline_poses = Vec::new();
    for s in &accepted {
        assert_eq!(
            offline.push(s.sensor, s.t_ns, s.field, s.t_ns, &live),
            Arrival::Accepted
        );
        offline.tick(s.t_ns, &live);
        solve(&mut offline, &mut tracker, &mut offline_poses);
    }
    offline.flush();
    solve(&mut offline, &mut tracker, &mut offline_poses);
    assert_eq!(offline_poses.len(), live_poses.len());
    for (k, (a, b)) in live_poses.iter().zip(&offline_poses).enumerate() {
        assert_eq!(a.0, b.0, "frame {k}");
        assert_eq!(a.1, b.1, "poses of frame {k}");
    }
    let good = live_poses
        .iter()
        .filter(|(_, p)| p.contains("Converged"))
        .count();
    assert!(good >= 390, "{good} of 400 frames tracked");
}
