//! End-to-end latency of the live pipeline over iceoryx2: from the publish of a frame's last sample
//! on the rig's sample channel to the arrival of that frame's pose on the rig's pose channel.
//!
//! `cargo bench --bench latency` (own harness, about 30 s; `-- --quick` for a 10 s smoke run;
//! `MAGTRACK_LATENCY_CSV=prefix` also writes per-frame times to `<prefix>-<n>s-<kind>.csv`). The
//! tracker is `magtrack_live::tracker_service::run` on a thread of this process, on a rig built
//! from TOML text (dipole magnet of 1.04 A m^2, window frames of 0.5 ms); this thread publishes
//! noise-free readings of the magnet along a short path (the rig's own field model at the true
//! pose) and subscribes to the pose channel. Host monotonic clock throughout; poses are matched to
//! frames by `t_ns`.
//!
//! Phases, each on a fresh rig name (so fresh channels) and a fresh tracker:
//! - latency at 1 kHz (a frame every 1 ms; all samples of a frame share `t_ns`), 1 sensor and 8
//!   (corners of a 40 cm cube, as `configs/cube-eight-sensors.toml`): warm-up, then 5000 frames;
//!   p50 / p99 / max. Also split at the tracker's `on_pose` callback (after the pose was sent) into
//!   "publish to tracker done" and "tracker done to received", and a baseline: the same 1 kHz
//!   round trip through an echo thread that answers each sample with a pose and solves nothing.
//!   "late" counts frames this thread itself published more than 1 ms behind schedule.
//! - the platform's floor: how late a plain 900 us sleep wakes on this machine.
//! - sustained: 8-sensor frames published as fast as this thread can for 3 s; poses received per
//!   second, how many came with all 8 sensors, what was lost by sequence number, and the tracker
//!   thread's CPU share (near 100 %: the tracker is the limit; well below: the publisher is).
//! - CPU: 8 sensors at 125 Hz for 5 s; the tracker thread's CPU time from
//!   `/proc/self/task/<tid>/schedstat` (ns on CPU), as percent of one core, and its sleeps
//!   (voluntary context switches) per frame.
//! - allocations: a counting global allocator; the tracker thread's count is read in its
//!   `on_pose` callback, so allocations per frame (and per sample) on the hot path are reported,
//!   and so are the allocations inside `Sender::send` on the publishing thread (a driver's path).
//!
//! The machine's load is reported: the 1-minute load average before and after, and, from
//! /proc/stat, the CPU time other processes and the hypervisor (steal) took during the run.
//!
//! The tracker's stderr (sensor joined, samples missing by sequence) goes to a temporary file
//! while a tracker runs; the bench reports how many lines it wrote.

use magtrack_core::Rig;
use magtrack_fixtures::alloc::{allocations_on_this_thread, CountingAllocator};
use magtrack_fixtures::cube;
use magtrack_ipc::{service_name, Node, PosePayload, SamplePayload, Topic};
use magtrack_live::{monotonic_ns, tracker_service};
use nalgebra::Vector3;
use std::io::{BufRead, Write};
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

// ---------------------------------------------------------------------------------------------
// Allocation counting (`magtrack_fixtures::alloc`): every thread counts its own allocations; the
// tracker thread publishes its count from the `on_pose` callback.

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

// ---------------------------------------------------------------------------------------------
// The tracker's stderr to a file while it runs (its gap reports would flood the table).

extern "C" {
    fn dup(fd: i32) -> i32;
    fn dup2(old: i32, new: i32) -> i32;
}

static SAVED_STDERR: AtomicI32 = AtomicI32::new(-1);

fn restore_stderr() {
    let saved = SAVED_STDERR.swap(-1, Ordering::SeqCst);
    if saved >= 0 {
        // SAFETY: dup2 of a descriptor this process duplicated from its own stderr.
        unsafe {
            dup2(saved, 2);
        }
    }
}

struct StderrCapture {
    file: std::fs::File,
    path: std::path::PathBuf,
}

impl StderrCapture {
    fn start(tag: &str) -> StderrCapture {
        use std::os::fd::AsRawFd;
        let path = std::env::temp_dir().join(format!(
            "magtrack-latency-{}-{tag}.stderr",
            std::process::id()
        ));
        let file = std::fs::File::create(&path).expect("temporary stderr file");
        let _ = std::io::stderr().flush();
        // SAFETY: plain descriptor duplication on this process's own descriptors.
        unsafe {
            let saved = dup(2);
            assert!(saved >= 0, "dup(2) failed");
            SAVED_STDERR.store(saved, Ordering::SeqCst);
            dup2(file.as_raw_fd(), 2);
        }
        StderrCapture { file, path }
    }

    /// Restores stderr; returns (lines, lines reporting missing samples, first line).
    fn finish(self) -> (usize, usize, String) {
        let _ = std::io::stderr().flush();
        restore_stderr();
        drop(self.file);
        let text = std::fs::File::open(&self.path).expect("reopen stderr file");
        let lines: Vec<String> = std::io::BufReader::new(text)
            .lines()
            .map_while(Result::ok)
            .collect();
        let _ = std::fs::remove_file(&self.path);
        let gaps = lines.iter().filter(|l| l.contains("missing")).count();
        let other = lines
            .iter()
            .find(|l| !l.contains("joined") && !l.contains("missing"))
            .cloned()
            .unwrap_or_default();
        (lines.len(), gaps, other)
    }
}

// ---------------------------------------------------------------------------------------------
// Machine load and thread CPU.

/// (busy, steal, total) jiffies of all CPUs, from /proc/stat; busy excludes steal (time the
/// hypervisor ran something else while a vCPU wanted to run).
fn cpu_jiffies() -> (u64, u64, u64) {
    let text = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let line = text.lines().next().unwrap_or("");
    let v: Vec<u64> = line
        .split_whitespace()
        .skip(1)
        .filter_map(|x| x.parse().ok())
        .collect();
    if v.len() < 8 {
        return (0, 0, 0);
    }
    let total: u64 = v.iter().take(8).sum();
    let idle = v[3] + v[4];
    let steal = v[7];
    (total - idle - steal, steal, total)
}

/// utime + stime of this process, jiffies.
fn self_jiffies() -> u64 {
    let text = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name in parentheses; utime and stime are fields 14 and 15.
    let rest = text.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    // Fields from 3 (state) on; utime and stime are fields 14 and 15.
    let v: Vec<&str> = rest.split_whitespace().collect();
    let field = |n: usize| {
        v.get(n - 3)
            .and_then(|x| x.parse::<u64>().ok())
            .unwrap_or(0)
    };
    field(14) + field(15)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(String::from))
        .unwrap_or_else(|| "?".into())
}

/// The calling thread's id (from /proc/thread-self).
fn current_tid() -> Option<u64> {
    let link = std::fs::read_link("/proc/thread-self").ok()?;
    link.file_name()?.to_str()?.parse().ok()
}

/// Voluntary context switches (sleeps) of thread `tid` of this process.
fn thread_sleeps(tid: u64) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/self/task/{tid}/status")).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))?
        .trim()
        .parse()
        .ok()
}

/// Nanoseconds on CPU of thread `tid` of this process.
fn thread_cpu_ns(tid: u64) -> Option<u64> {
    if let Ok(s) = std::fs::read_to_string(format!("/proc/self/task/{tid}/schedstat")) {
        return s.split_whitespace().next()?.parse().ok();
    }
    // Without schedstat: utime + stime in clock ticks (assumed 100 Hz).
    let s = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).ok()?;
    let v: Vec<&str> = s.rsplit_once(')')?.1.split_whitespace().collect();
    let field = |n: usize| v.get(n - 3)?.parse::<u64>().ok();
    Some((field(14)? + field(15)?) * 10_000_000)
}

// ---------------------------------------------------------------------------------------------
// Rigs and readings.

/// The cube rig's sensor positions (`magtrack_fixtures::cube`), m.
fn sensor_positions(count: usize) -> Vec<[f64; 3]> {
    cube::positions(count).into_iter().map(Into::into).collect()
}

/// Centre of the path: 15 cm above the single sensor, the cube's centre for eight.
fn path_centre(count: usize) -> Vector3<f64> {
    if count == 1 {
        cube::truth()
    } else {
        Vector3::new(0.0, 0.0, cube::EDGE / 2.0)
    }
}

/// Path points per cycle (one cycle per second at 1 kHz).
const PATH_POINTS: usize = 1000;

/// A short closed path: a 2 cm circle with a 1 cm vertical wobble (125 um per 1 kHz frame).
fn path(count: usize) -> Vec<Vector3<f64>> {
    let c = path_centre(count);
    (0..PATH_POINTS)
        .map(|k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / PATH_POINTS as f64;
            c + Vector3::new(0.02 * a.cos(), 0.02 * a.sin(), 0.01 * (2.0 * a).sin())
        })
        .collect()
}

fn unique_rig_name(tag: &str) -> String {
    static RUN: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    format!(
        "latency-bench-{tag}-{}-{}-{nanos}",
        std::process::id(),
        RUN.fetch_add(1, Ordering::Relaxed)
    )
}

fn rig(tag: &str, count: usize) -> Rig {
    let start = path(count)[0];
    let mut text = format!(
        "name = \"{}\"\n\n[[magnets]]\nposition = [{}, {}, {}]\ndirection = [0, 0, 1]\n\
         [magnets.model]\ntype = \"dipole\"\nmoment = \"{} A m^2\"\n",
        unique_rig_name(tag),
        start.x,
        start.y,
        start.z,
        cube::MOMENT
    );
    for (k, p) in sensor_positions(count).iter().enumerate() {
        text.push_str(&format!(
            "\n[[sensors]]\nid = \"s{k}\"\nposition = [{}, {}, {}]\n\
             noise = {{ white = \"1 mG\", resolution = \"3 mG\" }}\n\
             driver = {{ type = \"simulated\" }}\n",
            p[0], p[1], p[2]
        ));
    }
    text.push_str(&format!(
        "\n[solver]\ntype = \"levenberg-marquardt\"\n\n[tracking]\ninitial_guess = [{}, {}, {}]\n\
         \n[live]\n# samples of one frame share t_ns exactly; frames are 1 ms apart at the fastest\n\
         frames = {{ policy = \"window\", window = \"0.5 ms\" }}\n",
        start.x, start.y, start.z
    ));
    magtrack::plugins::link();
    Rig::parse(&text, "latency-bench.toml".as_ref()).expect("bench rig parses")
}

/// Noise-free readings (sensor frame) of every sensor at every path point.
fn readings(rig: &Rig, path: &[Vector3<f64>]) -> Vec<Vec<[f64; 3]>> {
    path.iter()
        .map(|p| {
            let state = rig.magnet.state_at(*p);
            rig.sensors
                .iter()
                .map(|s| {
                    let b = rig.magnet.model.field(&state, &s.position);
                    (s.rotation.transpose() * b).into()
                })
                .collect()
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// Running a tracker (or the echo baseline) on a thread.

/// Frame times: device time of frame `f` is `T0 + f * spacing`.
const T0: u64 = 1_000_000_000;

/// What the server thread tells the bench thread: its id, and per frame when `on_pose` ran.
struct Shared {
    stop: AtomicBool,
    tid: AtomicU64,
    /// Allocations on the tracker thread, as of its last `on_pose`.
    allocations: AtomicU64,
    /// Poses the tracker produced.
    poses: AtomicU64,
    /// monotonic_ns at `on_pose`, by frame index (0: not yet).
    done_ns: Vec<AtomicU64>,
    spacing: u64,
}

impl Shared {
    fn new(frames: usize, spacing: u64) -> Arc<Shared> {
        Arc::new(Shared {
            stop: AtomicBool::new(false),
            tid: AtomicU64::new(0),
            allocations: AtomicU64::new(0),
            poses: AtomicU64::new(0),
            done_ns: (0..frames).map(|_| AtomicU64::new(0)).collect(),
            spacing,
        })
    }

    fn frame_of(&self, t_ns: u64) -> Option<usize> {
        let f = (t_ns.checked_sub(T0)? / self.spacing) as usize;
        (f < self.done_ns.len()).then_some(f)
    }
}

enum Server {
    Tracker,
    /// Answers every sample with a pose of the same t_ns: the IPC round trip alone.
    Echo,
}

struct ServerReport {
    summary: Option<tracker_service::TrackerSummary>,
    stderr_lines: usize,
    stderr_gaps: usize,
    stderr_other: String,
}

fn spawn_server(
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
                    let on_pose = |_: &magtrack_core::Pose, t_ns: u64| {
                        shared
                            .allocations
                            .store(allocations_on_this_thread(), Ordering::Relaxed);
                        shared.poses.fetch_add(1, Ordering::Relaxed);
                        if let Some(f) = shared.frame_of(t_ns) {
                            shared.done_ns[f].store(monotonic_ns(), Ordering::Release);
                        }
                    };
                    let result = tracker_service::run(&rig, &shared.stop, on_pose);
                    let (stderr_lines, stderr_gaps, stderr_other) = capture.finish();
                    ServerReport {
                        summary: Some(result.expect("tracker service")),
                        stderr_lines,
                        stderr_gaps,
                        stderr_other,
                    }
                }
                Server::Echo => {
                    let node = Node::new().unwrap();
                    let samples = node
                        .subscriber::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
                        .unwrap();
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
                                    position: [0.0; 3],
                                    orientation: [1.0, 0.0, 0.0, 0.0],
                                    strength: 0.0,
                                    covariance: [0.0; 9],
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

/// The bench thread's side of a rig's channels.
struct Client {
    _node: Node,
    samples: magtrack_ipc::Sender<SamplePayload>,
    poses: magtrack_ipc::Receiver<PosePayload>,
    readings: Vec<Vec<[f64; 3]>>,
    path: Vec<Vector3<f64>>,
    sensors: usize,
    next_frame: usize,
    /// monotonic_ns just before the send of each frame's last sample, by frame index.
    published_ns: Vec<u64>,
    spacing: u64,
    /// Frames `paced` published more than a period late.
    late_frames: usize,
    /// Heap allocations inside `Sender::send` on this thread, and sends.
    send_allocations: u64,
    sends: u64,
}

/// The shortest wait that is a wait (see [`Client::receive`]).
const MIN_WAIT: Duration = Duration::from_micros(1);

/// What the bench keeps of one received pose.
#[derive(Clone, Copy)]
struct Arrival {
    frame: usize,
    arrived_ns: u64,
    sequence: u64,
    sensors: u64,
    position: [f64; 3],
}

impl Client {
    fn new(rig: &Rig, path: Vec<Vector3<f64>>, capacity: usize, spacing: u64) -> Client {
        let node = Node::new().unwrap();
        let samples = node
            .publisher::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
            .unwrap();
        let poses = node
            .subscriber::<PosePayload>(&service_name(&rig.name, Topic::Poses))
            .unwrap();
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
    fn publish_frame(&mut self) -> usize {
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
    fn receive(&self, timeout: Duration, out: &mut Vec<Arrival>) -> usize {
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
    fn connect(&mut self, period: Duration, out: &mut Vec<Arrival>) {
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
    fn paced(&mut self, frames: usize, period: Duration, out: &mut Vec<Arrival>) -> (usize, usize) {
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

    fn truth(&self, frame: usize) -> Vector3<f64> {
        self.path[frame % PATH_POINTS]
    }
}

// ---------------------------------------------------------------------------------------------
// Phases.

fn percentile(sorted: &[u64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1] as f64 / 1e3
}

struct Latency {
    /// Heap allocations per `Sender::send` of a sample on the bench thread (a driver's hot path).
    allocations_per_send: f64,
    /// Frames published more than 1 ms late (the bench thread itself was held up).
    late: usize,
    label: String,
    frames: usize,
    missing: usize,
    partial: usize,
    /// us
    p50: f64,
    p99: f64,
    max: f64,
    to_done_p50: f64,
    to_done_p99: f64,
    from_done_p50: f64,
    from_done_p99: f64,
    max_error_um: f64,
    tracker_cpu_percent: f64,
    allocations_per_frame: f64,
    sensors: usize,
    stderr_lines: usize,
    stderr_other: String,
    received_before_done: usize,
}

const WARM_UP_FRAMES: usize = 500;

fn latency_phase(label: &str, count: usize, server: Server, frames: usize) -> Latency {
    let echo = !matches!(server, Server::Tracker);
    let rig = Arc::new(rig(&format!("{count}s"), count));
    let period = Duration::from_millis(1);
    let spacing = 1_000_000;
    let capacity = frames + WARM_UP_FRAMES + 20_000;
    let shared = Shared::new(capacity, spacing);
    let handle = spawn_server(server, Arc::clone(&rig), Arc::clone(&shared));
    let tid = shared.tid.load(Ordering::SeqCst);
    let mut client = Client::new(&rig, path(count), capacity, spacing);
    let mut out = Vec::with_capacity(capacity * 2);
    client.connect(period, &mut out);
    client.paced(WARM_UP_FRAMES, period, &mut out);
    out.clear();
    let allocations_before = shared.allocations.load(Ordering::Relaxed);
    let poses_before = shared.poses.load(Ordering::Relaxed);
    let cpu_before = thread_cpu_ns(tid);
    let wall_before = Instant::now();
    let late_before = client.late_frames;
    let (send_allocations_before, sends_before) = (client.send_allocations, client.sends);
    let (first, end) = client.paced(frames, period, &mut out);
    let late = client.late_frames - late_before;
    let send_allocations = client.send_allocations - send_allocations_before;
    let sends = client.sends - sends_before;
    let wall = wall_before.elapsed();
    let cpu_after = thread_cpu_ns(tid);
    let allocations = shared.allocations.load(Ordering::Relaxed) - allocations_before;
    let poses = shared.poses.load(Ordering::Relaxed) - poses_before;
    shared.stop.store(true, Ordering::Relaxed);
    let report = handle.join().expect("tracker thread");

    let full_mask = (1u64 << count) - 1;
    let mut latencies = Vec::new();
    let mut to_done = Vec::new();
    let mut from_done = Vec::new();
    let mut seen = vec![false; end];
    let mut partial = 0;
    let mut received_before_done = 0;
    let mut max_error = 0.0f64;
    // MAGTRACK_LATENCY_CSV=prefix: per-frame times (ns) to `<prefix>-<sensors>s-<kind>.csv`.
    let mut dump = std::env::var_os("MAGTRACK_LATENCY_CSV").map(|prefix| {
        let path = format!(
            "{}-{count}s-{}.csv",
            prefix.to_string_lossy(),
            if echo { "echo" } else { "tracker" }
        );
        let mut f = std::io::BufWriter::new(std::fs::File::create(path).expect("CSV dump"));
        let _ = writeln!(f, "frame,published_ns,done_ns,arrived_ns");
        f
    });
    for a in &out {
        if a.frame < first || a.frame >= end || seen[a.frame] {
            continue;
        }
        seen[a.frame] = true;
        let published = client.published_ns[a.frame];
        latencies.push(a.arrived_ns - published);
        let done = shared.done_ns[a.frame].load(Ordering::Acquire);
        if done >= published && done <= a.arrived_ns {
            to_done.push(done - published);
            from_done.push(a.arrived_ns - done);
        } else {
            // The bench thread had the pose before the tracker thread got back from sending it
            // to its `on_pose` (it was preempted, typically by the woken bench thread).
            received_before_done += 1;
        }
        if let Some(csv) = dump.as_mut() {
            let _ = writeln!(csv, "{},{},{},{}", a.frame, published, done, a.arrived_ns);
        }
        if !echo {
            if a.sensors != full_mask {
                partial += 1;
            }
            let p = Vector3::from(a.position);
            max_error = max_error.max((p - client.truth(a.frame)).norm());
        }
    }
    for v in [&mut latencies, &mut to_done, &mut from_done] {
        v.sort_unstable();
    }
    let cpu_percent = match (cpu_before, cpu_after) {
        (Some(a), Some(b)) => (b - a) as f64 / wall.as_nanos() as f64 * 100.0,
        _ => f64::NAN,
    };
    Latency {
        allocations_per_send: send_allocations as f64 / sends.max(1) as f64,
        late,
        label: label.into(),
        frames: end - first,
        missing: (end - first) - latencies.len(),
        partial,
        p50: percentile(&latencies, 0.5),
        p99: percentile(&latencies, 0.99),
        max: latencies.last().map_or(f64::NAN, |v| *v as f64 / 1e3),
        to_done_p50: percentile(&to_done, 0.5),
        to_done_p99: percentile(&to_done, 0.99),
        from_done_p50: percentile(&from_done, 0.5),
        from_done_p99: percentile(&from_done, 0.99),
        max_error_um: if echo { f64::NAN } else { max_error * 1e6 },
        tracker_cpu_percent: cpu_percent,
        allocations_per_frame: if echo || poses == 0 {
            f64::NAN
        } else {
            allocations as f64 / poses as f64
        },
        sensors: count,
        stderr_lines: report.stderr_lines,
        stderr_other: report.stderr_other,
        received_before_done,
    }
}

struct Sustained {
    tracker_cpu_percent: f64,
    /// Times the publisher's pose drain found nothing and slept.
    stalls: usize,
    seconds: f64,
    published: usize,
    poses: usize,
    complete: usize,
    frames_posed: usize,
    samples_lost_by_sequence: u64,
    pose_sequence_gaps: u64,
    stderr_lines: usize,
    stderr_gaps: usize,
    stderr_other: String,
}

fn sustained_phase(seconds: f64) -> Sustained {
    let count = 8;
    let rig = Arc::new(rig("sustained", count));
    let spacing = 1_000_000;
    // Generous: the publisher may reach a few hundred thousand frames per second.
    let capacity = 4_000_000;
    let shared = Shared::new(1, spacing); // on_pose times unused here
    let handle = spawn_server(Server::Tracker, Arc::clone(&rig), Arc::clone(&shared));
    let mut client = Client::new(&rig, path(count), capacity, spacing);
    let mut out = Vec::with_capacity(1 << 20);
    client.connect(Duration::from_millis(1), &mut out);
    client.paced(200, Duration::from_millis(1), &mut out);
    out.clear();
    let first = client.next_frame;
    let tid = shared.tid.load(Ordering::SeqCst);
    let cpu_before = thread_cpu_ns(tid);
    let started = Instant::now();
    let end_at = started + Duration::from_secs_f64(seconds);
    let started_ns = monotonic_ns();
    let mut f = 0usize;
    let mut stalls = 0;
    while Instant::now() < end_at && client.next_frame + 1 < capacity {
        client.publish_frame();
        f += 1;
        // Poses are nearly always waiting; when none is, this wait is a scheduler tick.
        if f & 15 == 0 && client.receive(MIN_WAIT, &mut out) == 0 {
            stalls += 1;
        }
    }
    let end_ns = monotonic_ns();
    let cpu_after = thread_cpu_ns(tid);
    let published = client.next_frame - first;
    // Let the backlog come through (at most a buffer of samples), then stop.
    let settle = Instant::now() + Duration::from_millis(300);
    while Instant::now() < settle {
        client.receive(Duration::from_millis(20), &mut out);
    }
    shared.stop.store(true, Ordering::Relaxed);
    let report = handle.join().expect("tracker thread");
    let summary = report.summary.expect("tracker summary");

    let in_window: Vec<&Arrival> = out
        .iter()
        .filter(|a| a.frame >= first && a.arrived_ns >= started_ns && a.arrived_ns <= end_ns)
        .collect();
    let full_mask = (1u64 << count) - 1;
    let mut seen = std::collections::HashSet::new();
    let mut pose_gaps = 0;
    let mut last_sequence: Option<u64> = None;
    for a in &out {
        if let Some(last) = last_sequence {
            pose_gaps += a.sequence.saturating_sub(last + 1);
        }
        last_sequence = Some(a.sequence);
        if a.frame >= first {
            seen.insert(a.frame);
        }
    }
    Sustained {
        tracker_cpu_percent: match (cpu_before, cpu_after) {
            (Some(a), Some(b)) => (b - a) as f64 / (end_ns - started_ns) as f64 * 100.0,
            _ => f64::NAN,
        },
        stalls,
        seconds: (end_ns - started_ns) as f64 / 1e9,
        published,
        poses: in_window.len(),
        complete: in_window.iter().filter(|a| a.sensors == full_mask).count(),
        frames_posed: seen.len(),
        samples_lost_by_sequence: summary.gaps.iter().sum::<u64>(),
        pose_sequence_gaps: pose_gaps,
        stderr_lines: report.stderr_lines,
        stderr_gaps: report.stderr_gaps,
        stderr_other: report.stderr_other,
    }
}

struct Cpu {
    /// The tracker thread's voluntary context switches per frame (each a sleep and a wake-up).
    sleeps_per_frame: f64,
    rate: f64,
    seconds: f64,
    percent: f64,
    us_per_frame: f64,
    p50: f64,
    p99: f64,
    frames: usize,
    missing: usize,
}

fn cpu_phase(rate: f64, seconds: f64) -> Cpu {
    let count = 8;
    let rig = Arc::new(rig("cpu", count));
    let period = Duration::from_secs_f64(1.0 / rate);
    let spacing = period.as_nanos() as u64;
    let frames = (rate * seconds).round() as usize;
    let capacity = frames + 2000;
    let shared = Shared::new(capacity, spacing);
    let handle = spawn_server(Server::Tracker, Arc::clone(&rig), Arc::clone(&shared));
    let tid = shared.tid.load(Ordering::SeqCst);
    let mut client = Client::new(&rig, path(count), capacity, spacing);
    let mut out = Vec::with_capacity(capacity);
    client.connect(period, &mut out);
    client.paced((rate * 0.5) as usize, period, &mut out);
    out.clear();
    let cpu_before = thread_cpu_ns(tid);
    let sleeps_before = thread_sleeps(tid);
    let wall_before = Instant::now();
    let (first, end) = client.paced(frames, period, &mut out);
    let wall = wall_before.elapsed();
    let cpu_after = thread_cpu_ns(tid);
    let sleeps_after = thread_sleeps(tid);
    shared.stop.store(true, Ordering::Relaxed);
    handle.join().expect("tracker thread");
    let mut latencies: Vec<u64> = out
        .iter()
        .filter(|a| a.frame >= first && a.frame < end)
        .map(|a| a.arrived_ns - client.published_ns[a.frame])
        .collect();
    latencies.sort_unstable();
    let cpu_ns = match (cpu_before, cpu_after) {
        (Some(a), Some(b)) => (b - a) as f64,
        _ => f64::NAN,
    };
    Cpu {
        sleeps_per_frame: match (sleeps_before, sleeps_after) {
            (Some(a), Some(b)) => (b - a) as f64 / (end - first) as f64,
            _ => f64::NAN,
        },
        rate,
        seconds: wall.as_secs_f64(),
        percent: cpu_ns / wall.as_nanos() as f64 * 100.0,
        us_per_frame: cpu_ns / 1e3 / (end - first) as f64,
        p50: percentile(&latencies, 0.5),
        p99: percentile(&latencies, 0.99),
        frames: end - first,
        missing: (end - first) - latencies.len(),
    }
}

/// The platform's own wake-up jitter: how late a 900 us sleep wakes, p50 / p99 / max in us.
fn sleep_jitter(count: usize) -> (f64, f64, f64) {
    let mut late: Vec<u64> = (0..count)
        .map(|_| {
            let t = Instant::now();
            std::thread::sleep(Duration::from_micros(900));
            (t.elapsed().as_nanos() as u64).saturating_sub(900_000)
        })
        .collect();
    late.sort_unstable();
    (
        percentile(&late, 0.5),
        percentile(&late, 0.99),
        *late.last().unwrap() as f64 / 1e3,
    )
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument is ignored: the bench is one table.
    let quick = std::env::args().any(|a| a == "--quick");
    let frames = if quick { 1000 } else { 5000 };
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let _ = monotonic_ns();
    // A panic while a tracker's stderr is redirected must still be seen.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        restore_stderr();
        default_hook(info);
    }));

    let load_before = load_average();
    let (busy0, steal0, total0) = cpu_jiffies();
    let self0 = self_jiffies();
    let run_started = Instant::now();

    println!("magtrack latency: sample publish -> pose received over iceoryx2 (tracker_service::run on a thread)");
    println!(
        "{cores} cores, load average (1 min) {load_before} before; window frames (0.5 ms), LM, dipole 1.04 A m^2, noise-free path"
    );
    let rows = vec![
        latency_phase("1 sensor @ 1 kHz", 1, Server::Tracker, frames),
        latency_phase("8 sensors @ 1 kHz", 8, Server::Tracker, frames),
        latency_phase("ipc echo, no solve @ 1 kHz", 1, Server::Echo, frames / 2),
    ];

    let jitter = sleep_jitter(if quick { 500 } else { 2000 });
    let sustained = sustained_phase(if quick { 1.0 } else { 3.0 });
    let cpu = cpu_phase(125.0, if quick { 2.0 } else { 5.0 });

    let (busy1, steal1, total1) = cpu_jiffies();
    let self1 = self_jiffies();
    let wall = run_started.elapsed().as_secs_f64();
    let load_after = load_average();

    println!();
    println!(
        "{:<28} {:>6} {:>5} {:>8} {:>8} {:>8}   {:>17} {:>17} {:>8} {:>7} {:>7}",
        "latency",
        "frames",
        "lost",
        "p50 us",
        "p99 us",
        "max us",
        "pub->done p50/99",
        "done->recv p50/99",
        "err um",
        "cpu %",
        "alloc/f"
    );
    for r in &rows {
        println!(
            "{:<28} {:>6} {:>5} {:>5} {:>8.1} {:>8.1} {:>8.1}   {:>8.1}/{:<8.1} {:>8.1}/{:<8.1} {:>8.3} {:>7.1} {:>7.2}",
            r.label,
            r.frames,
            r.missing,
            r.late,
            r.p50,
            r.p99,
            r.max,
            r.to_done_p50,
            r.to_done_p99,
            r.from_done_p50,
            r.from_done_p99,
            r.max_error_um,
            r.tracker_cpu_percent,
            r.allocations_per_frame,
        );
    }
    println!(
        "{:<28} {:>6} {:>5} {:>5} {:>8.1} {:>8.1} {:>8.1}   (how late a 900 us sleep wakes: the platform's floor)",
        "platform: sleep 900 us", if quick { 500 } else { 2000 }, "", "", jitter.0, jitter.1, jitter.2
    );
    println!(
        "  pub->done: last sample published to the tracker's on_pose (it has sent the pose) or to the \
         echo thread's receipt of the sample; done->recv: from there to the pose's receipt here; late: frames \
         this thread published more than 1 ms behind schedule (it was not running)"
    );
    for r in &rows {
        if r.partial > 0 {
            println!("  {}: {} poses without all sensors", r.label, r.partial);
        }
        if r.received_before_done > 0 {
            println!(
                "  {}: {} poses arrived before the server thread's stamp (not in the split)",
                r.label, r.received_before_done
            );
        }
    }
    for r in rows.iter().filter(|r| r.max_error_um.is_finite()) {
        println!(
            "  {}: {:.2} allocations per frame on the tracker thread ({:.2} per sample); {:.2} per sample \
             send on the publishing thread; tracker stderr {} lines",
            r.label,
            r.allocations_per_frame,
            r.allocations_per_frame / r.sensors as f64,
            r.allocations_per_send,
            r.stderr_lines
        );
        if !r.stderr_other.is_empty() {
            println!("    tracker said: {}", r.stderr_other);
        }
    }
    println!();
    let s = &sustained;
    println!(
        "sustained, 8 sensors, publisher flat out for {:.1} s: published {:.0} frames/s, poses received {:.0}/s \
         ({:.0}/s with all 8 sensors); tracker thread at {:.0} % of a core",
        s.seconds,
        s.published as f64 / s.seconds,
        s.poses as f64 / s.seconds,
        s.complete as f64 / s.seconds,
        s.tracker_cpu_percent,
    );
    println!(
        "  of {} frames published: {} got a pose, {} lost; tracker counted {} samples missing by sequence \
         (= {:.0} frames); pose channel gaps {}; publisher stalls {}; tracker stderr {} lines ({} gap reports)",
        s.published,
        s.frames_posed,
        s.published - s.frames_posed.min(s.published),
        s.samples_lost_by_sequence,
        s.samples_lost_by_sequence as f64 / 8.0,
        s.pose_sequence_gaps,
        s.stalls,
        s.stderr_lines,
        s.stderr_gaps,
    );
    if !s.stderr_other.is_empty() {
        println!("    tracker said: {}", s.stderr_other);
    }
    println!(
        "cpu, 8 sensors @ {:.0} Hz for {:.1} s: tracker thread {:.2} % of one core ({:.1} us and {:.1} sleeps \
         per frame); latency p50 {:.1} us, p99 {:.1} us; {} of {} frames without pose",
        cpu.rate,
        cpu.seconds,
        cpu.percent,
        cpu.us_per_frame,
        cpu.sleeps_per_frame,
        cpu.p50,
        cpu.p99,
        cpu.missing,
        cpu.frames
    );
    let worst_p99 = rows
        .iter()
        .filter(|r| r.max_error_um.is_finite())
        .map(|r| r.p99)
        .fold(0.0, f64::max);
    println!(
        "target p99 <= 50 us at 1 kHz: {} (worst p99 {:.1} us)",
        if worst_p99 <= 50.0 { "met" } else { "NOT met" },
        worst_p99
    );
    let (busy, total) = (busy1 - busy0, (total1 - total0).max(1));
    let others = busy.saturating_sub(self1 - self0);
    println!(
        "machine: load average {load_before} before, {load_after} after; during the {:.0} s run other processes \
         used {:.2} of {cores} cores, this process {:.2}, hypervisor steal {:.2}",
        wall,
        others as f64 / total as f64 * cores as f64,
        (self1 - self0) as f64 / total as f64 * cores as f64,
        (steal1 - steal0) as f64 / total as f64 * cores as f64,
    );
}
