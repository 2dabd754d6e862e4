//! The bench thread's side of a rig's channels: it publishes frames of readings, paced or flat
//! out, and receives the poses.

use crate::rig::{readings, PATH_POINTS};
use crate::T0;
use magtrack_core::Rig;
use magtrack_fixtures::alloc::allocations_on_this_thread;
use magtrack_ipc::{service_name, Node, PosePayload, SamplePayload, Topic};
use magtrack_live::monotonic_ns;
use nalgebra::Vector3;
use std::time::{Duration, Instant};

/// The bench thread's side of a rig's channels.
pub(crate) struct Client {
    pub(crate) _node: Node,
    pub(crate) samples: magtrack_ipc::Sender<SamplePayload>,
    pub(crate) poses: magtrack_ipc::Receiver<PosePayload>,
    pub(crate) readings: Vec<Vec<[f64; 3]>>,
    pub(crate) path: Vec<Vector3<f64>>,
    pub(crate) sensors: usize,
    pub(crate) next_frame: usize,
    /// monotonic_ns just before the send of each frame's last sample, by frame index.
    pub(crate) published_ns: Vec<u64>,
    pub(crate) spacing: u64,
    /// Frames `paced` published more than a period late.
    pub(crate) late_frames: usize,
    /// Heap allocations inside `Sender::send` on this thread, and sends.
    pub(crate) send_allocations: u64,
    pub(crate) sends: u64,
}

/// The shortest wait that is a wait (see [`Client::receive`]).
pub(crate) const MIN_WAIT: Duration = Duration::from_micros(1);

/// What the bench keeps of one received pose.
#[derive(Clone, Copy)]
pub(crate) struct Arrival {
    pub(crate) frame: usize,
    pub(crate) arrived_ns: u64,
    pub(crate) sequence: u64,
    pub(crate) sensors: u64,
    pub(crate) position: [f64; 3],
}

impl Client {
    pub(crate) fn new(rig: &Rig, path: Vec<Vector3<f64>>, capacity: usize, spacing: u64) -> Client {
        let node = Node::new().unwrap();
        let samples = node
            .publisher::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
            .unwrap();
        let poses = node
            .subscriber::<PosePayload>(&service_name(&rig.name, Topic::Poses))
            .unwrap()
            .with_spin(magtrack_live::live(rig).spin());
        Client {
            _node: node,
            samples,
            poses,
            readings: readings(rig, &path),
            path,
            sensors: rig.sensors.len(),
            next_frame: 0,
            published_ns: vec![0; capacity],
            spacing,
            late_frames: 0,
            send_allocations: 0,
            sends: 0,
        }
    }

    /// Publishes the next frame (every sensor's sample, one t_ns); returns its index.
    pub(crate) fn publish_frame(&mut self) -> usize {
        let f = self.next_frame;
        self.next_frame += 1;
        let t_ns = T0 + f as u64 * self.spacing;
        let fields = &self.readings[f % PATH_POINTS];
        for (k, field) in fields.iter().enumerate() {
            let sample = SamplePayload {
                sensor: k as u32,
                reserved: 0,
                sequence: f as u64,
                t_ns,
                field: *field,
            };
            if k + 1 == self.sensors {
                self.published_ns[f] = monotonic_ns();
            }
            let before = allocations_on_this_thread();
            self.samples.send(sample).expect("send a sample");
            self.send_allocations += allocations_on_this_thread() - before;
            self.sends += 1;
        }
        f
    }

    /// Waits up to `timeout` for poses; returns how many came. `timeout` must be at least 1 us:
    /// iceoryx2 0.10's socket-based wait truncates it to whole microseconds and takes 0 as "no
    /// timeout" (it then sleeps until the next notification, however long); and the kernel rounds
    /// it up to whole scheduler ticks (4 ms with HZ=250).
    pub(crate) fn receive(&self, timeout: Duration, out: &mut Vec<Arrival>) -> usize {
        assert!(
            timeout >= MIN_WAIT,
            "a wait shorter than 1 us would block without limit"
        );
        let spacing = self.spacing;
        self.poses
            .wait_and_drain(timeout, |pose| {
                let arrived_ns = monotonic_ns();
                let frame = ((pose.t_ns - T0) / spacing) as usize;
                out.push(Arrival {
                    frame,
                    arrived_ns,
                    sequence: pose.sequence,
                    sensors: pose.sensors,
                    position: pose.position,
                });
            })
            .expect("receive poses")
    }

    /// Publishes frames at `period` until a pose comes back (the tracker is subscribed).
    pub(crate) fn connect(&mut self, period: Duration, out: &mut Vec<Arrival>) {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            self.publish_frame();
            if self.receive(period, out) > 0 {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "no pose within 10 s: the tracker did not come up"
            );
        }
    }

    /// Publishes `frames` frames paced at `period`, waiting for each pose before the next tick.
    pub(crate) fn paced(
        &mut self,
        frames: usize,
        period: Duration,
        out: &mut Vec<Arrival>,
    ) -> (usize, usize) {
        let first = self.next_frame;
        let mut tick = Instant::now();
        for _ in 0..frames {
            // More than a period behind schedule: this thread was not running (a stall of the
            // whole machine, or of its vCPU), whatever the tracker did.
            if Instant::now() > tick + period {
                self.late_frames += 1;
            }
            let f = self.publish_frame();
            tick += period;
            loop {
                let now = Instant::now();
                if now + MIN_WAIT >= tick {
                    break;
                }
                let before = out.len();
                self.receive(tick - now, out);
                if out[before..].iter().any(|a| a.frame == f) {
                    break;
                }
            }
            let now = Instant::now();
            if now < tick {
                std::thread::sleep(tick - now);
            }
        }
        // The last pose.
        self.receive(period * 20, out);
        (first, self.next_frame)
    }

    pub(crate) fn truth(&self, frame: usize) -> Vector3<f64> {
        self.path[frame % PATH_POINTS]
    }
}
