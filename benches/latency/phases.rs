//! The phases: latency at 1 kHz (tracker or echo), sustained throughput, CPU at 125 Hz, and the
//! platform's sleep jitter. Each phase on a fresh rig name (so fresh channels) and a fresh server.

use crate::client::{Arrival, Client, MIN_WAIT};
use crate::machine::{thread_cpu_ns, thread_sleeps};
use crate::rig::{path, rig};
use crate::server::{spawn_server, Server, Shared};
use magtrack_live::monotonic_ns;
use nalgebra::Vector3;
use std::io::Write;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

fn percentile(sorted: &[u64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1] as f64 / 1e3
}

pub(crate) struct Latency {
    /// Heap allocations per `Sender::send` of a sample on the bench thread (a driver's hot path).
    pub(crate) allocations_per_send: f64,
    /// Frames published more than 1 ms late (the bench thread itself was held up).
    pub(crate) late: usize,
    pub(crate) label: String,
    pub(crate) frames: usize,
    pub(crate) missing: usize,
    pub(crate) partial: usize,
    /// us
    pub(crate) p50: f64,
    pub(crate) p99: f64,
    pub(crate) max: f64,
    pub(crate) to_done_p50: f64,
    pub(crate) to_done_p99: f64,
    pub(crate) from_done_p50: f64,
    pub(crate) from_done_p99: f64,
    pub(crate) max_error_um: f64,
    pub(crate) tracker_cpu_percent: f64,
    pub(crate) allocations_per_frame: f64,
    pub(crate) sensors: usize,
    pub(crate) stderr_lines: usize,
    pub(crate) stderr_other: String,
    pub(crate) received_before_done: usize,
}

const WARM_UP_FRAMES: usize = 500;

/// Latency at 1 kHz with `count` sensors, the tracker (or the echo) and the bench's pose
/// subscriber spinning `spin_us` before each sleep.
pub(crate) fn latency_phase(
    label: &str,
    count: usize,
    server: Server,
    frames: usize,
    spin_us: u64,
) -> Latency {
    let echo = !matches!(server, Server::Tracker);
    let rig = Arc::new(rig(&format!("{count}s"), count, spin_us));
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

pub(crate) struct Sustained {
    pub(crate) tracker_cpu_percent: f64,
    /// Times the publisher's pose drain found nothing and slept.
    pub(crate) stalls: usize,
    pub(crate) seconds: f64,
    pub(crate) published: usize,
    pub(crate) poses: usize,
    pub(crate) complete: usize,
    pub(crate) frames_posed: usize,
    pub(crate) samples_lost_by_sequence: u64,
    pub(crate) pose_sequence_gaps: u64,
    pub(crate) stderr_lines: usize,
    pub(crate) stderr_gaps: usize,
    pub(crate) stderr_other: String,
}

pub(crate) fn sustained_phase(seconds: f64) -> Sustained {
    let count = 8;
    let rig = Arc::new(rig("sustained", count, 0));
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

pub(crate) struct Cpu {
    /// The tracker thread's voluntary context switches per frame (each a sleep and a wake-up).
    pub(crate) sleeps_per_frame: f64,
    pub(crate) rate: f64,
    pub(crate) seconds: f64,
    pub(crate) percent: f64,
    pub(crate) us_per_frame: f64,
    pub(crate) p50: f64,
    pub(crate) p99: f64,
    pub(crate) frames: usize,
    pub(crate) missing: usize,
}

pub(crate) fn cpu_phase(rate: f64, seconds: f64) -> Cpu {
    let count = 8;
    let rig = Arc::new(rig("cpu", count, 0));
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
pub(crate) fn sleep_jitter(count: usize) -> (f64, f64, f64) {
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
