//! Running a tracker (or the echo baseline) on a thread, and what that thread tells the bench
//! thread.

use crate::capture::StderrCapture;
use crate::machine::current_tid;
use crate::T0;
use magtrack_core::Rig;
use magtrack_fixtures::alloc::allocations_on_this_thread;
use magtrack_ipc::{service_name, Node, PosePayload, SamplePayload, Topic};
use magtrack_live::{monotonic_ns, tracker_service};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

/// What the server thread tells the bench thread: its id, and per frame when `on_pose` ran.
pub(crate) struct Shared {
    pub(crate) stop: AtomicBool,
    pub(crate) tid: AtomicU64,
    /// Allocations on the tracker thread, as of its last `on_pose`.
    pub(crate) allocations: AtomicU64,
    /// Poses the tracker produced.
    pub(crate) poses: AtomicU64,
    /// monotonic_ns at `on_pose`, by frame index (0: not yet).
    pub(crate) done_ns: Vec<AtomicU64>,
    pub(crate) spacing: u64,
}

impl Shared {
    pub(crate) fn new(frames: usize, spacing: u64) -> Arc<Shared> {
        Arc::new(Shared {
            stop: AtomicBool::new(false),
            tid: AtomicU64::new(0),
            allocations: AtomicU64::new(0),
            poses: AtomicU64::new(0),
            done_ns: (0..frames).map(|_| AtomicU64::new(0)).collect(),
            spacing,
        })
    }

    pub(crate) fn frame_of(&self, t_ns: u64) -> Option<usize> {
        let f = (t_ns.checked_sub(T0)? / self.spacing) as usize;
        (f < self.done_ns.len()).then_some(f)
    }
}

pub(crate) enum Server {
    Tracker,
    /// Answers every sample with a pose of the same t_ns: the IPC round trip alone.
    Echo,
}

pub(crate) struct ServerReport {
    pub(crate) summary: Option<magtrack_session::Summary>,
    pub(crate) stderr_lines: usize,
    pub(crate) stderr_gaps: usize,
    pub(crate) stderr_other: String,
}

pub(crate) fn spawn_server(
    kind: Server,
    rig: Arc<Rig>,
    shared: Arc<Shared>,
) -> std::thread::JoinHandle<ServerReport> {
    let (ready_tx, ready_rx) = mpsc::channel();
    let handle = std::thread::Builder::new()
        .name("tracker".into())
        .spawn(move || {
            shared
                .tid
                .store(current_tid().unwrap_or(0), Ordering::SeqCst);
            ready_tx.send(()).unwrap();
            match kind {
                Server::Tracker => {
                    let capture = StderrCapture::start(&rig.name);
                    let on_pose = |pose: &magtrack_core::Pose| {
                        shared
                            .allocations
                            .store(allocations_on_this_thread(), Ordering::Relaxed);
                        shared.poses.fetch_add(1, Ordering::Relaxed);
                        if let Some(f) = shared.frame_of(pose.t_ns) {
                            shared.done_ns[f].store(monotonic_ns(), Ordering::Release);
                        }
                    };
                    let result = tracker_service::run(
                        rig.clone(),
                        &shared.stop,
                        magtrack_core::sink::Opening::Fresh,
                        on_pose,
                    );
                    let (stderr_lines, stderr_gaps, stderr_other) = capture.finish();
                    ServerReport {
                        summary: Some(result.expect("tracker service").summary),
                        stderr_lines,
                        stderr_gaps,
                        stderr_other,
                    }
                }
                Server::Echo => {
                    let node = Node::new().unwrap();
                    let samples = node
                        .subscriber::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
                        .unwrap()
                        .with_spin(magtrack_live::live(&rig).spin());
                    let poses = node
                        .publisher::<PosePayload>(&service_name(&rig.name, Topic::Poses))
                        .unwrap();
                    let mut sequence = 0;
                    while !shared.stop.load(Ordering::Relaxed) {
                        samples
                            .wait_and_drain(Duration::from_millis(10), |s| {
                                let pose = PosePayload {
                                    t_ns: s.t_ns,
                                    sequence,
                                    magnet: 0,
                                    dof: 0,
                                    position: [0.0; 3],
                                    orientation: [1.0, 0.0, 0.0, 0.0],
                                    strength: 0.0,
                                    background: [0.0; 3],
                                    covariance: [0.0; 81],
                                    cost: 0.0,
                                    iterations: 0,
                                    status: 0,
                                    sensors: 1,
                                };
                                sequence += 1;
                                // Stamped on receipt: the split is then hop by hop.
                                if let Some(f) = shared.frame_of(s.t_ns) {
                                    shared.done_ns[f].store(monotonic_ns(), Ordering::Release);
                                }
                                poses.send(pose).unwrap();
                            })
                            .unwrap();
                    }
                    ServerReport {
                        summary: None,
                        stderr_lines: 0,
                        stderr_gaps: 0,
                        stderr_other: String::new(),
                    }
                }
            }
        })
        .expect("spawn the tracker thread");
    ready_rx.recv().unwrap();
    handle
}
