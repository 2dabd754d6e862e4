//! `magtrack tracker`: samples in from the rig's sample channel, poses out to the pose channel and
//! the sinks. Reports sensors that go silent (frames go on with the others) and rejoin, sequence
//! gaps, and driver restarts.

use crate::monotonic_ns;
use magtrack_core::sink::Opening;
use magtrack_core::{InputError, Pose, Rig};
use magtrack_ipc::{service_name, Node, PosePayload, SamplePayload, Topic};
use magtrack_session::{Assembly, Expected, Frame, Sample, Session, Summary};
use nalgebra::Vector3;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The session a live tracker (or a replayed recording) runs: frames assembled as the rig's
/// `[live]` section says, sensors expected once they have reported.
pub fn session(rig: Arc<Rig>) -> Result<Session, InputError> {
    let live = crate::live(&rig);
    let assembly = Assembly {
        policy: live.frames,
        skew: live.skew.si,
        latency: live.latency.si,
        expected: Expected::Joined {
            timeout: live.sensor_timeout.si,
        },
    };
    Session::new(rig, assembly)
}

/// A sample off the channel, as a session takes it.
pub fn sample_of(s: &SamplePayload) -> Sample {
    Sample {
        sensor: s.sensor as usize,
        sequence: Some(s.sequence),
        t_ns: s.t_ns,
        field: Vector3::from(s.field),
    }
}

/// Says what the session's last call noticed, each line starting with `label`.
pub fn say_events(label: &str, session: &Session) {
    for event in session.events().iter().filter(|e| e.worth_saying()) {
        crate::say!("{label}: {}", event.describe(session.rig()));
    }
}

/// What a tracker run did.
#[derive(Debug, Clone)]
pub struct Run {
    /// The session's counts, with `seconds` set to the run's wall time (s).
    pub summary: Summary,
    /// Poses the sinks could not deliver (a CSV sink on a full disk): a run that lost some did
    /// not keep the record it claims to.
    pub poses_lost: u64,
}

/// Runs until `stop` is set, its sinks opened as `opening` says; `on_pose` sees every pose (the
/// monitor, tests).
pub fn run(
    rig: Arc<Rig>,
    stop: &AtomicBool,
    opening: Opening,
    mut on_pose: impl FnMut(&Pose),
) -> Result<Run, String> {
    const LABEL: &str = "magtrack tracker";
    let node = Node::new().map_err(|e| e.to_string())?;
    let receiver = node
        .subscriber::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
        .map_err(|e| e.to_string())?
        .with_spin(crate::live(&rig).spin());
    let poses = node
        .publisher::<PosePayload>(&service_name(&rig.name, Topic::Poses))
        .map_err(|e| e.to_string())?;
    let mut sinks = crate::sinks::open(&rig, opening)?;
    for sink in &sinks {
        if let Some(opened) = sink.opened() {
            crate::say!("{LABEL}: {opened}");
        }
    }
    for stage in &rig.calibration {
        crate::say!("magtrack tracker: calibration: {}", stage.describe());
    }
    let mut session = session(rig.clone()).map_err(|e| e.to_string())?;
    // Said once subscribed and publishing, so that whoever starts the sensors or a replay next
    // (a user, a script, a test) can wait for this line instead of guessing a delay.
    crate::say!(
        "magtrack tracker: listening on {}, poses on {}",
        service_name(&rig.name, Topic::Samples),
        service_name(&rig.name, Topic::Poses)
    );
    let started = Instant::now();
    let mut sequence = 0u64;
    let mut out = |pose: &Pose, frame: &Frame| {
        if let Err(e) = poses.send(to_payload(pose, frame, sequence)) {
            crate::say!("magtrack tracker: pose channel: {e}");
        }
        sequence += 1;
        for sink in sinks.iter_mut() {
            if let Err(e) = sink.send(pose) {
                crate::say!("magtrack tracker: sink: {e}");
            }
        }
        on_pose(pose);
    };
    let mut ready = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        ready.clear();
        receiver
            .wait_and_drain(Duration::from_millis(10), |s| ready.push(s))
            .map_err(|e| e.to_string())?;
        let now = monotonic_ns();
        for s in &ready {
            session.push(&sample_of(s), now, &mut out);
            say_events(LABEL, &session);
        }
        session.tick(now, &mut out);
        say_events(LABEL, &session);
    }
    let mut summary = session.summary().clone();
    summary.seconds = started.elapsed().as_secs_f64();
    Ok(Run {
        summary,
        poses_lost: sinks.iter().map(|s| s.lost()).sum(),
    })
}

fn to_payload(pose: &Pose, frame: &Frame, sequence: u64) -> PosePayload {
    let mut covariance = [0.0; 81];
    for i in 0..9 {
        for j in 0..9 {
            covariance[i * 9 + j] = pose.covariance[(i, j)];
        }
    }
    PosePayload {
        t_ns: pose.t_ns,
        sequence,
        magnet: pose.magnet as u32,
        dof: pose.dof,
        position: pose.position.into(),
        background: pose.background.into(),
        orientation: {
            let q = pose.orientation();
            [q.w, q.i, q.j, q.k]
        },
        strength: pose.strength,
        covariance,
        cost: pose.cost,
        iterations: pose.iterations,
        status: pose.status.code(),
        sensors: frame.readings.iter().fold(0u64, |bits, r| {
            bits | 1u64.checked_shl(r.sensor as u32).unwrap_or(0)
        }),
    }
}
