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
//!   Then with a spin (`[live] spin`) in the tracker (or the echo) and in this thread's pose
//!   subscriber: 50 us (shorter than the gap between frames: it ends before the next sample
//!   comes) and 1 ms (the whole gap: the tracker never sleeps): what polling before each sleep
//!   saves of the wake-up, and what it costs in the tracker's CPU (`cpu %` of one core at 1 kHz:
//!   ten times it is the microseconds of CPU per frame).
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

mod capture;
mod client;
mod machine;
mod phases;
mod rig;
mod server;

use capture::restore_stderr;
use machine::{cpu_jiffies, load_average, self_jiffies};
use magtrack_fixtures::alloc::CountingAllocator;
use magtrack_live::monotonic_ns;
use phases::{cpu_phase, latency_phase, sleep_jitter, sustained_phase};
use server::Server;
use std::time::Instant;

// Allocation counting (`magtrack_fixtures::alloc`): every thread counts its own allocations; the
// tracker thread publishes its count from the `on_pose` callback.
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Frame times: device time of frame `f` is `T0 + f * spacing`.
pub(crate) const T0: u64 = 1_000_000_000;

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
        latency_phase("1 sensor @ 1 kHz", 1, Server::Tracker, frames, 0),
        latency_phase("8 sensors @ 1 kHz", 8, Server::Tracker, frames, 0),
        latency_phase("ipc echo, no solve @ 1 kHz", 1, Server::Echo, frames / 2, 0),
        latency_phase("1 sensor, spin 50 us", 1, Server::Tracker, frames, 50),
        latency_phase("8 sensors, spin 50 us", 8, Server::Tracker, frames, 50),
        latency_phase("1 sensor, spin 1 ms", 1, Server::Tracker, frames, 1000),
        latency_phase("8 sensors, spin 1 ms", 8, Server::Tracker, frames, 1000),
        latency_phase("ipc echo, spin 1 ms", 1, Server::Echo, frames / 2, 1000),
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
