//! [`Session`]: samples in, poses out, the same offline and live.

use crate::{Assembly, Event, Expected, Summary};
use magtrack_core::{InputError, Pose, Rig};
use magtrack_tracker::frames::{Arrival, Frame, FrameAssembler};
use magtrack_tracker::{build_estimator, Estimator, Tracker};
use nalgebra::Vector3;
use std::ops::Deref;
use std::sync::Arc;

/// One sample of one sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The sensor's index in the rig.
    pub sensor: usize,
    /// The driver's sequence number, when it numbers its samples (gaps and restarts are then
    /// counted); None for a file that has none.
    pub sequence: Option<u64>,
    /// When it was taken, ns (the clock the frames are keyed by).
    pub t_ns: u64,
    /// The raw reading, T, in the sensor's frame.
    pub field: Vector3<f64>,
}

/// What became of a pushed sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intake {
    /// It joined a frame.
    Accepted,
    /// A calibration stage that learns from the stream took it (a background window): it
    /// belongs to no frame.
    Calibration,
    /// Its frame was already solved (it came later than the latency budget): dropped.
    Late,
    /// Its frame already had a reading of this sensor: dropped.
    Duplicate,
    /// No sensor of the rig has its index: dropped.
    UnknownSensor,
}

#[derive(Debug, Clone, Copy)]
struct Health {
    last_seen: Option<u64>,
    live: bool,
    last_sequence: Option<u64>,
    /// Sequence gaps seen.
    gaps: u64,
}

/// Samples to poses: sensor health (joined, lost, sequence gaps), the calibration stages that
/// learn from the stream, frame assembly ([`FrameAssembler`]) and the rig's estimator. Every
/// call is given the time now (`now_ns`: the host's monotonic clock live, the samples' own time
/// offline); sensor silence and the latency budget are measured on it. Poses go to `out` with
/// the frame they were solved from (without the readings dropped as outliers) as each frame
/// closes; [`events`](Self::events) holds what the last call noticed besides.
///
/// It holds its rig as an [`Arc`], so that it can live in a long-lived struct or move to a
/// thread; a caller that outlives it anyway (the simulator's trials, run in a scope) may lend
/// it as `&Rig`.
pub struct Session<R: Deref<Target = Rig> = Arc<Rig>> {
    rig: R,
    estimator: Box<dyn Estimator>,
    frames: FrameAssembler,
    expected: Expected,
    timeout_ns: u64,
    health: Vec<Health>,
    /// Per sensor: whether frames wait for it.
    live: Vec<bool>,
    summary: Summary,
    events: Vec<Event>,
    /// The last frame's poses (capacity: one per magnet).
    poses: Vec<Pose>,
}

impl<R: Deref<Target = Rig>> Session<R> {
    /// A session of the rig's own estimator (`[estimator]`; an error names the key when it does
    /// not resolve).
    pub fn new(rig: R, assembly: Assembly) -> Result<Session<R>, InputError> {
        let estimator = build_estimator(&rig, None, Tracker::new(&rig))?;
        Ok(Session::with_estimator(rig, assembly, estimator))
    }

    /// A session of `estimator` (built for `rig`).
    pub fn with_estimator(rig: R, assembly: Assembly, estimator: Box<dyn Estimator>) -> Session<R> {
        let n = rig.sensors.len();
        let (live, timeout_ns) = match assembly.expected {
            Expected::Every => (vec![true; n], u64::MAX),
            Expected::Joined { timeout } => (vec![false; n], (timeout * 1e9) as u64),
        };
        Session {
            frames: FrameAssembler::new(assembly.policy, n)
                .with_skew(assembly.skew)
                .with_latency(assembly.latency),
            expected: assembly.expected,
            timeout_ns,
            health: vec![
                Health {
                    last_seen: None,
                    live: false,
                    last_sequence: None,
                    gaps: 0,
                };
                n
            ],
            live,
            summary: Summary::new(n),
            events: Vec::with_capacity(2 * n + 2),
            poses: Vec::with_capacity(rig.magnets.len()),
            estimator,
            rig,
        }
    }

    /// The rig tracked.
    pub fn rig(&self) -> &R {
        &self.rig
    }

    /// The estimator, for what it says of itself (the moment it assumes, its counts).
    pub fn estimator(&self) -> &dyn Estimator {
        self.estimator.as_ref()
    }

    /// The counts so far (`seconds` is the caller's to set).
    pub fn summary(&self) -> &Summary {
        &self.summary
    }

    /// What the last call to [`push`](Self::push), [`tick`](Self::tick) or
    /// [`finish`](Self::finish) noticed besides poses, in order.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// One sample in; `out` gets every pose of the frames it completes.
    pub fn push(
        &mut self,
        sample: &Sample,
        now_ns: u64,
        out: &mut impl FnMut(&Pose, &Frame),
    ) -> Intake {
        self.events.clear();
        let k = sample.sensor;
        if k >= self.rig.sensors.len() {
            self.events.push(Event::UnknownSensor { index: k });
            return Intake::UnknownSensor;
        }
        self.summary.samples += 1;
        self.check_health(k, sample.sequence, now_ns);
        if self.estimator.observe(k, sample.t_ns, &sample.field) {
            self.summary.calibration_samples += 1;
            return Intake::Calibration;
        }
        let intake = match self
            .frames
            .push(k, sample.t_ns, sample.field, now_ns, &self.live)
        {
            Arrival::Accepted => Intake::Accepted,
            Arrival::Late => {
                self.summary.late[k] += 1;
                Intake::Late
            }
            Arrival::Duplicate => {
                self.summary.duplicate[k] += 1;
                Intake::Duplicate
            }
        };
        self.solve_ready(out);
        intake
    }

    /// A sample taken with the magnet away (a background capture before tracking starts),
    /// offered only to the calibration stages that learn from the stream: it joins no frame,
    /// whether a stage takes it or not. Returns whether one took it (while any does, the
    /// capture is not done).
    pub fn learn(&mut self, sample: &Sample) -> bool {
        self.events.clear();
        if sample.sensor >= self.rig.sensors.len() {
            self.events.push(Event::UnknownSensor {
                index: sample.sensor,
            });
            return false;
        }
        self.summary.samples += 1;
        let taken = self
            .estimator
            .observe(sample.sensor, sample.t_ns, &sample.field);
        self.summary.calibration_samples += taken as u64;
        taken
    }

    /// Time passes: sensors silent past the timeout are lost (frames no longer wait for them),
    /// frames past their latency budget are solved, and the latest policy emits its frames.
    pub fn tick(&mut self, now_ns: u64, out: &mut impl FnMut(&Pose, &Frame)) {
        self.events.clear();
        if let Expected::Joined { timeout } = self.expected {
            for k in 0..self.health.len() {
                let h = &mut self.health[k];
                let silent = h
                    .last_seen
                    .is_some_and(|t| now_ns.saturating_sub(t) > self.timeout_ns);
                if h.live && silent {
                    h.live = false;
                    self.live[k] = false;
                    self.summary.lost[k] += 1;
                    self.events.push(Event::Lost {
                        sensor: k,
                        timeout,
                        live: self.live.iter().filter(|l| **l).count(),
                    });
                    self.frames.forget(k);
                }
            }
        }
        self.frames.tick(now_ns, &self.live);
        self.solve_ready(out);
    }

    /// The frames still being filled, solved as they are (the end of a file or a recording).
    pub fn finish(&mut self, out: &mut impl FnMut(&Pose, &Frame)) {
        self.events.clear();
        self.frames.flush();
        self.solve_ready(out);
    }

    /// Sequence gaps and restarts, joining and rejoining.
    fn check_health(&mut self, k: usize, sequence: Option<u64>, now_ns: u64) {
        let h = &mut self.health[k];
        if let Some(sequence) = sequence {
            match h.last_sequence {
                Some(last) if sequence == last + 1 => {}
                Some(last) if sequence > last + 1 => {
                    let missing = sequence - last - 1;
                    self.summary.gaps[k] += missing;
                    h.gaps += 1;
                    self.events.push(Event::Gap {
                        sensor: k,
                        missing,
                        after: last,
                        sequence,
                        gap: h.gaps,
                        total: self.summary.gaps[k],
                    });
                }
                Some(_) => self.events.push(Event::Restarted {
                    sensor: k,
                    sequence,
                }),
                None => {}
            }
            h.last_sequence = Some(sequence);
        }
        if !h.live {
            self.events.push(if h.last_seen.is_some() {
                Event::Rejoined { sensor: k }
            } else {
                Event::Joined { sensor: k }
            });
            h.live = true;
        }
        h.last_seen = Some(now_ns);
        self.live[k] = true;
    }

    fn solve_ready(&mut self, out: &mut impl FnMut(&Pose, &Frame)) {
        while let Some(frame) = self.frames.pop() {
            self.solve(frame, out);
        }
    }

    fn solve(&mut self, mut frame: Frame, out: &mut impl FnMut(&Pose, &Frame)) {
        let poses = self.estimator.update(frame.t_ns, &frame.readings);
        self.poses.clear();
        self.poses.extend_from_slice(poses);
        // One joint solve: every magnet's pose carries the frame's status.
        self.summary.frames += 1;
        self.summary.partial += (frame.readings.len() < self.rig.sensors.len()) as u64;
        self.summary.failed += (!self.poses[0].status.is_success()) as u64;
        // The frame as solved: without the readings dropped as outliers (the sensors that
        // contributed).
        let outliers = self.estimator.frame_outliers();
        if !outliers.is_empty() {
            frame.readings.retain(|r| !outliers.contains(&r.sensor));
        }
        for pose in &self.poses {
            out(pose, &frame);
        }
        self.summary
            .dropped
            .copy_from_slice(self.estimator.dropped());
        self.summary
            .outliers
            .copy_from_slice(self.estimator.outliers());
        (self.summary.acquisitions, self.summary.recovered) = self.estimator.acquisitions();
        self.summary.gated = self.estimator.gated();
        self.frames.recycle(frame);
    }
}
