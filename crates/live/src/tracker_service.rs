//! `magtrack tracker`: samples in from the rig's sample channel, poses out to the pose channel and
//! the sinks. Reports sensors that go silent (frames go on with the others) and rejoin, sequence
//! gaps, and driver restarts.

use crate::monotonic_ns;
use crate::sinks::Sink;
use magtrack_core::{InputError, Pose, Rig};
use magtrack_ipc::{service_name, Node, PosePayload, SamplePayload, Topic};
use magtrack_tracker::frames::{Arrival, Frame, FrameAssembler};
use magtrack_tracker::{build_estimator, Estimator, Tracker};
use nalgebra::Vector3;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What a tracker run did.
#[derive(Debug, Default, Clone)]
pub struct TrackerSummary {
    pub samples: u64,
    /// Samples a calibration stage took (a background window).
    pub calibration_samples: u64,
    pub frames: u64,
    pub failed: u64,
    /// Frames whose warm-started solve the gate refused, so that the workspace was searched,
    /// and of those the ones recovered.
    pub acquisitions: u64,
    pub recovered: u64,
    /// Frames a filter's innovation gate refused (0 frame-by-frame).
    pub gated: u64,
    /// Per sensor: samples missing by sequence number.
    pub gaps: Vec<u64>,
    /// Per sensor: times it went silent.
    pub lost: Vec<u64>,
    /// Per sensor: readings dropped before the solve (not finite, or at or beyond its range).
    pub dropped: Vec<u64>,
    /// Per sensor: frames that dropped its reading as an outlier (it disagreed with the others;
    /// the frame solved without it).
    pub outliers: Vec<u64>,
    /// Per sensor: samples that arrived after their frame had been solved (later than the
    /// latency budget), dropped.
    pub late: Vec<u64>,
    /// Per sensor: samples for a frame that already had one of that sensor, dropped.
    pub duplicate: Vec<u64>,
    /// Frames solved with fewer sensors than the rig has.
    pub partial: u64,
    pub seconds: f64,
}

impl TrackerSummary {
    pub fn describe(&self, rig: &Rig) -> String {
        let rate = |n: u64| n as f64 / self.seconds.max(1e-9);
        let mut text = format!(
            "{} samples ({:.1}/s), {} frames ({:.1}/s; {} without every sensor), {} failed or rejected, {} gated, acquisition on {} frames ({} recovered), {} calibration samples, {:.1} s",
            self.samples,
            rate(self.samples),
            self.frames,
            rate(self.frames),
            self.partial,
            self.failed,
            self.gated,
            self.acquisitions,
            self.recovered,
            self.calibration_samples,
            self.seconds
        );
        for (k, s) in rig.sensors.iter().enumerate() {
            text.push_str(&format!(
                "\n  {}: {} samples missing by sequence, lost {} times, {} readings dropped as out of range or not finite, {} samples later than their frame and {} duplicates dropped, dropped as an outlier in {} frames",
                s.id, self.gaps[k], self.lost[k], self.dropped[k], self.late[k], self.duplicate[k], self.outliers[k]
            ));
        }
        text
    }
}

struct Health {
    last_seen: Option<u64>,
    live: bool,
    last_sequence: Option<u64>,
}

/// Samples to poses, the same live and offline: sequence checks, sensor health, calibration
/// stages that learn from the stream, frame assembly and the solve. `now_ns` is the clock sensor
/// silence is measured on: the host's monotonic clock live, the recorded time offline.
pub struct Pipeline<'r> {
    rig: &'r Rig,
    tracker: Box<dyn Estimator + 'r>,
    frames: FrameAssembler,
    health: Vec<Health>,
    live: Vec<bool>,
    timeout_ns: u64,
    summary: TrackerSummary,
    /// Per sensor: sequence gaps seen, to thin out their reports.
    gap_reports: Vec<u64>,
    /// What its messages start with: the command running it.
    label: &'static str,
    /// The last frame's poses (capacity: one per magnet).
    poses: Vec<Pose>,
}

impl<'r> Pipeline<'r> {
    /// The pipeline of the rig's estimator (`[estimator]`; an error when it does not resolve).
    pub fn new(rig: &'r Rig) -> Result<Self, InputError> {
        let n = rig.sensors.len();
        Ok(Pipeline {
            rig,
            tracker: build_estimator(rig, None, Tracker::new(rig))?,
            frames: FrameAssembler::new(crate::live(rig).frames, n)
                .with_skew(crate::live(rig).skew.si)
                .with_latency(crate::live(rig).latency.si),
            health: (0..n)
                .map(|_| Health {
                    last_seen: None,
                    live: false,
                    last_sequence: None,
                })
                .collect(),
            live: vec![false; n],
            timeout_ns: (crate::live(rig).sensor_timeout.si * 1e9) as u64,
            gap_reports: vec![0; n],
            label: "magtrack tracker",
            poses: Vec::with_capacity(rig.magnets.len()),
            summary: TrackerSummary {
                gaps: vec![0; n],
                lost: vec![0; n],
                dropped: vec![0; n],
                outliers: vec![0; n],
                late: vec![0; n],
                duplicate: vec![0; n],
                ..Default::default()
            },
        })
    }

    /// Starts its messages with `label` (the command running it) instead of "magtrack tracker".
    pub fn with_label(mut self, label: &'static str) -> Self {
        self.label = label;
        self
    }

    pub fn summary(&self) -> &TrackerSummary {
        &self.summary
    }

    /// The moment magnitude the tracker assumes, A m^2.
    pub fn strength(&self) -> f64 {
        self.tracker.strength()
    }

    /// One sample in; `out` gets every pose it completes with its frame.
    pub fn on_sample(
        &mut self,
        s: &SamplePayload,
        now_ns: u64,
        out: &mut impl FnMut(&Pose, &Frame),
    ) {
        let n = self.rig.sensors.len();
        let k = s.sensor as usize;
        if k >= n {
            crate::say!(
                "{}: sample from unknown sensor index {k}, dropped",
                self.label
            );
            return;
        }
        let id = &self.rig.sensors[k].id;
        self.summary.samples += 1;
        let h = &mut self.health[k];
        match h.last_sequence {
            Some(last) if s.sequence == last + 1 => {}
            Some(last) if s.sequence > last + 1 => {
                let missing = s.sequence - last - 1;
                self.summary.gaps[k] += missing;
                self.gap_reports[k] += 1;
                // The first gap of a sensor and every hundredth after it: visible, not a flood
                // when the tracker is behind.
                if self.gap_reports[k] % 100 == 1 {
                    crate::say!(
                        "{}: sensor {id}: {missing} samples missing (sequence {} after {last}); {} gaps, {} samples so far",
                        self.label, s.sequence, self.gap_reports[k], self.summary.gaps[k]
                    );
                }
            }
            Some(_) => crate::say!(
                "{}: sensor {id}: driver restarted (sequence {})",
                self.label,
                s.sequence
            ),
            None => {}
        }
        h.last_sequence = Some(s.sequence);
        if !h.live {
            crate::say!(
                "{}: sensor {id} {}",
                self.label,
                if h.last_seen.is_some() {
                    "rejoined"
                } else {
                    "joined"
                }
            );
            h.live = true;
        }
        h.last_seen = Some(now_ns);
        self.live[k] = true;
        let field = Vector3::from(s.field);
        if self.tracker.observe(k, s.t_ns, &field) {
            self.summary.calibration_samples += 1;
            return;
        }
        match self.frames.push(k, s.t_ns, field, now_ns, &self.live) {
            Arrival::Accepted => {}
            Arrival::Late => self.summary.late[k] += 1,
            Arrival::Duplicate => self.summary.duplicate[k] += 1,
        }
        self.solve_ready(out);
    }

    /// Time passes: sensors silent past the timeout are declared lost (frames no longer wait for
    /// them), slots past their latency budget are solved, and the latest policy emits its frames.
    pub fn on_tick(&mut self, now_ns: u64, out: &mut impl FnMut(&Pose, &Frame)) {
        for k in 0..self.health.len() {
            let h = &mut self.health[k];
            if h.live
                && h.last_seen
                    .is_some_and(|t| now_ns.saturating_sub(t) > self.timeout_ns)
            {
                h.live = false;
                self.live[k] = false;
                self.summary.lost[k] += 1;
                let others = self.live.iter().filter(|l| **l).count();
                crate::say!(
                    "{}: sensor {} lost (no samples for {:.2} s); {}",
                    self.label,
                    self.rig.sensors[k].id,
                    crate::live(self.rig).sensor_timeout.si,
                    if others > 0 {
                        format!("tracking on with {others} sensor(s)")
                    } else {
                        "no sensor left: no poses until one returns".into()
                    }
                );
                self.frames.forget(k);
            }
        }
        self.frames.tick(now_ns, &self.live);
        self.solve_ready(out);
    }

    /// The frames still being filled, solved as they are (end of a recording).
    pub fn finish(&mut self, out: &mut impl FnMut(&Pose, &Frame)) {
        self.frames.flush();
        self.solve_ready(out);
    }

    fn solve_ready(&mut self, out: &mut impl FnMut(&Pose, &Frame)) {
        while let Some(frame) = self.frames.pop() {
            self.solve(frame, out);
        }
    }

    fn solve(&mut self, mut frame: Frame, out: &mut impl FnMut(&Pose, &Frame)) {
        let poses = self.tracker.update(frame.t_ns, &frame.readings);
        self.poses.clear();
        self.poses.extend_from_slice(poses);
        // One joint solve: every magnet's pose carries the frame's status.
        self.summary.frames += 1;
        self.summary.partial += (frame.readings.len() < self.rig.sensors.len()) as u64;
        self.summary.failed += (!self.poses[0].status.is_success()) as u64;
        // The frame as solved: without the readings dropped as outliers (the pose payload's
        // mask of the sensors that contributed).
        let outliers = self.tracker.frame_outliers();
        if !outliers.is_empty() {
            frame.readings.retain(|r| !outliers.contains(&r.sensor));
        }
        for pose in &self.poses {
            out(pose, &frame);
        }
        self.summary.dropped.copy_from_slice(self.tracker.dropped());
        self.summary
            .outliers
            .copy_from_slice(self.tracker.outliers());
        (self.summary.acquisitions, self.summary.recovered) = self.tracker.acquisitions();
        self.summary.gated = self.tracker.gated();
        self.frames.recycle(frame);
    }
}

/// Runs until `stop` is set; `on_pose` sees every pose (the monitor, tests).
pub fn run(
    rig: &Rig,
    stop: &AtomicBool,
    mut on_pose: impl FnMut(&Pose),
) -> Result<TrackerSummary, String> {
    let node = Node::new().map_err(|e| e.to_string())?;
    let receiver = node
        .subscriber::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
        .map_err(|e| e.to_string())?;
    let poses = node
        .publisher::<PosePayload>(&service_name(&rig.name, Topic::Poses))
        .map_err(|e| e.to_string())?;
    let mut sinks = crate::live(rig)
        .sinks
        .iter()
        .map(|config| Sink::open(config, rig))
        .collect::<Result<Vec<_>, _>>()?;
    for stage in &rig.calibration {
        crate::say!("magtrack tracker: calibration: {}", stage.describe());
    }
    let mut pipeline = Pipeline::new(rig).map_err(|e| e.to_string())?;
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
            pipeline.on_sample(s, now, &mut out);
        }
        pipeline.on_tick(now, &mut out);
    }
    let mut summary = pipeline.summary().clone();
    summary.seconds = started.elapsed().as_secs_f64();
    Ok(summary)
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
            let q = magtrack_tracker::state::axis_rotation(&pose.direction);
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
