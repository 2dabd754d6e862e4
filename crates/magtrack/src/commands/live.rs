//! `magtrack sensor`, `tracker` and `run`: the live pipeline.

use crate::error::{CliError, InputError, Result};
use crate::ownership::{self, Role};
use magtrack_core::{Invalid, Rig};
use magtrack_ipc::{service_name, Node, SamplePayload, Topic};
use magtrack_live::recording::{Recording, RecordingWriter};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A flag set by Ctrl-C or SIGTERM.
fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)).map_err(|e| {
        CliError::runtime(format!("cannot install the Ctrl-C/SIGTERM handler: {e}"))
    })?;
    Ok(stop)
}

fn sensor_index(rig: &Rig, id: &str) -> Result<usize> {
    rig.sensor_index(id).ok_or_else(|| {
        let ids: Vec<&str> = rig.sensors.iter().map(|s| s.id.as_str()).collect();
        InputError::Value {
            file: rig.source.clone(),
            invalid: Invalid::new(
                "--id",
                id,
                format!("no such sensor; the rig has {}", ids.join(", ")),
            ),
        }
        .into()
    })
}

pub fn sensor(config: Option<&Path>, id: &str) -> Result<()> {
    let rig = crate::load_rig(config)?;
    let index = sensor_index(&rig, id)?;
    let _driver = ownership::take(&rig, Role::Sensor(id))?;
    let stop = stop_flag()?;
    let summary = magtrack_live::sensor_service::run(&rig, index, &stop)
        .map_err(|e| CliError::runtime(format!("sensor {id}: {e}")))?;
    magtrack_live::say!(
        "magtrack sensor {id}: published {} samples, {} disconnects, dropped {:?}",
        summary.published,
        summary.disconnects,
        summary.dropped
    );
    Ok(())
}

/// `magtrack tracker`; `resume`: started again by `run`, its sinks keep what they hold.
pub fn tracker(config: Option<&Path>, resume: bool) -> Result<()> {
    let rig = std::sync::Arc::new(crate::load_rig(config)?);
    crate::warn_about(&rig);
    let _tracker = ownership::take(&rig, Role::Tracker)?;
    let stop = stop_flag()?;
    let opening = match resume {
        true => magtrack_core::sink::Opening::Resumed,
        false => magtrack_core::sink::Opening::Fresh,
    };
    let run = magtrack_live::tracker_service::run(rig.clone(), &stop, opening, |_| {})
        .map_err(CliError::runtime)?;
    magtrack_live::say!("magtrack tracker: {}", run.summary.describe(&rig));
    lost_poses(run.poses_lost)
}

/// Fails the run when a sink lost poses: its record is not the one it claims to be.
fn lost_poses(lost: u64) -> Result<()> {
    match lost {
        0 => Ok(()),
        lost => Err(CliError::runtime(format!(
            "{lost} poses could not be written to the CSV sink (see the first error above)"
        ))),
    }
}

/// Sets `stop` after `seconds`, if given.
fn stop_after(stop: &Arc<AtomicBool>, seconds: Option<f64>) {
    if let Some(seconds) = seconds {
        let flag = Arc::clone(stop);
        std::thread::spawn(move || {
            let end = Instant::now() + Duration::from_secs_f64(seconds.max(0.0));
            while Instant::now() < end && !flag.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(20));
            }
            flag.store(true, Ordering::Relaxed);
        });
    }
}

/// The rig file's text, to embed in a recording.
fn rig_text(config: Option<&Path>) -> Result<String> {
    match config {
        Some(path) => std::fs::read_to_string(path).map_err(|e| InputError::io(path, e).into()),
        None => Ok(crate::DEFAULT_RIG.to_string()),
    }
}

/// Every half second: the latest pose, pose rate, and each sensor's sample rate and whether it is
/// silent. Listens on the rig's channels like any other subscriber.
pub fn monitor(config: Option<&Path>, seconds: Option<f64>) -> Result<()> {
    let rig = crate::load_rig(config)?;
    let stop = stop_flag()?;
    stop_after(&stop, seconds);
    let node = Node::new().map_err(CliError::runtime)?;
    let samples = node
        .subscriber::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
        .map_err(CliError::runtime)?;
    let poses = node
        .subscriber::<magtrack_ipc::PosePayload>(&service_name(&rig.name, Topic::Poses))
        .map_err(CliError::runtime)?;
    let n = rig.sensors.len();
    let (mut per_sensor, mut pose_count, mut latest) = (vec![0u64; n], 0u64, None);
    let mut window = Instant::now();
    println!("watching rig {} ({} sensors); Ctrl-C to stop", rig.name, n);
    while !stop.load(Ordering::Relaxed) {
        samples
            .wait_and_drain(Duration::from_millis(5), |s| {
                if let Some(c) = per_sensor.get_mut(s.sensor as usize) {
                    *c += 1;
                }
            })
            .map_err(CliError::runtime)?;
        poses
            .wait_and_drain(Duration::from_millis(5), |p| {
                pose_count += 1;
                latest = Some(p);
            })
            .map_err(CliError::runtime)?;
        let elapsed = window.elapsed().as_secs_f64();
        if elapsed >= 0.5 {
            let mut line = match latest {
                Some(p) => format!(
                    "pose ({:8.2}, {:8.2}, {:8.2}) mm  sigma {:6.2} mm  {:<22} {:6.1} poses/s",
                    p.position[0] * 1e3,
                    p.position[1] * 1e3,
                    p.position[2] * 1e3,
                    (p.covariance[0] + p.covariance[10] + p.covariance[20]).sqrt() * 1e3,
                    magtrack_core::Termination::from_code(p.status).map_or("?", |t| t.as_str()),
                    pose_count as f64 / elapsed
                ),
                None => "no pose yet".to_string(),
            };
            for (s, count) in rig.sensors.iter().zip(&per_sensor) {
                let rate = *count as f64 / elapsed;
                line.push_str(&format!(
                    "  {} {}",
                    s.id,
                    if rate > 0.0 {
                        format!("{rate:.0}/s")
                    } else {
                        "SILENT".into()
                    }
                ));
            }
            println!("{line}");
            per_sensor.fill(0);
            pose_count = 0;
            window = Instant::now();
        }
    }
    Ok(())
}

/// Records the rig's samples into `out`. Two recorders of one rig may run, into two files: `out`
/// is locked before it is truncated, so a second recorder of it (with `--force` too) is refused
/// and the first's recording kept.
pub fn record(config: Option<&Path>, out: &Path, seconds: Option<f64>, force: bool) -> Result<()> {
    crate::paths::refuse_output_over_input(Some(out), &[("--config", config)])?;
    let rig = crate::load_rig(config)?;
    let existed = out.exists();
    let _writing = ownership::take_file(out)?;
    crate::paths::refuse_replacing(out, force || !existed, "a file")?;
    let stop = stop_flag()?;
    stop_after(&stop, seconds);
    let mut writer =
        RecordingWriter::create(out, &rig_text(config)?).map_err(|e| InputError::io(out, e))?;
    let node = Node::new().map_err(CliError::runtime)?;
    let receiver = node
        .subscriber::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
        .map_err(CliError::runtime)?;
    magtrack_live::say!(
        "magtrack record: recording {} into {}",
        service_name(&rig.name, Topic::Samples),
        out.display()
    );
    let mut failure = None;
    while !stop.load(Ordering::Relaxed) && failure.is_none() {
        receiver
            .wait_and_drain(Duration::from_millis(20), |s| {
                if let Err(e) = writer.write(&s) {
                    failure.get_or_insert(e);
                }
            })
            .map_err(CliError::runtime)?;
    }
    if let Some(e) = failure {
        return Err(InputError::io(out, e).into());
    }
    let samples = writer.finish().map_err(|e| InputError::io(out, e))?;
    if samples == 0 {
        // An empty recording is no record of anything: removed, so a retry needs no --force.
        std::fs::remove_file(out).ok();
        return Err(CliError::runtime(format!(
            "no samples recorded: nothing was published on {} (are the rig's sensors running: `magtrack run` or `magtrack sensor`?); {} not written",
            service_name(&rig.name, Topic::Samples),
            out.display()
        )));
    }
    magtrack_live::say!("magtrack record: {samples} samples into {}", out.display());
    Ok(())
}

pub fn replay(path: &Path, fast: bool) -> Result<()> {
    let recording = Recording::read(path).map_err(|message| InputError::Data {
        file: path.to_path_buf(),
        message,
    })?;
    let rig = recorded_rig(&recording, path)?;
    // It publishes every sensor's samples: while it runs, it is every sensor's driver.
    let _drivers = ownership::take_sensors(&rig)?;
    let stop = stop_flag()?;
    let node = Node::new().map_err(CliError::runtime)?;
    let sender = node
        .publisher::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
        .map_err(CliError::runtime)?;
    magtrack_live::say!(
        "magtrack replay: publishing {} samples of rig {} on {}",
        recording.samples.len(),
        rig.name,
        service_name(&rig.name, Topic::Samples)
    );
    let (start, t0) = (
        Instant::now(),
        recording.samples.first().map_or(0, |s| s.t_ns),
    );
    let mut sent = 0u64;
    for s in &recording.samples {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if !fast {
            let due = start + Duration::from_nanos(s.t_ns.saturating_sub(t0));
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        sender.send(*s).map_err(CliError::runtime)?;
        sent += 1;
    }
    magtrack_live::say!(
        "magtrack replay: {sent} samples of rig {} in {:.2} s",
        rig.name,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The rig embedded in a recording (paths in it resolve against the recording's folder).
pub fn recorded_rig(recording: &Recording, path: &Path) -> Result<Rig> {
    crate::plugins::link();
    let rig = Rig::parse(&recording.rig_text, path)?;
    crate::geometry::check(&rig)?;
    Ok(rig)
}

/// Refuses to track a recording with a rig whose sensors are not the recorded ones: its samples
/// name their sensor by index in the embedded rig, so another list (swapped, renamed, more or
/// fewer) would put readings on the wrong sensors without a word.
pub fn check_recorded_sensors(recording: &Recording, path: &Path, rig: &Rig) -> Result<()> {
    let recorded: toml::Table = recording.rig_text.parse().map_err(|e| InputError::Data {
        file: path.to_path_buf(),
        message: format!("the embedded rig does not parse: {e}"),
    })?;
    let recorded: Vec<String> = recorded
        .get("sensors")
        .and_then(toml::Value::as_array)
        .into_iter()
        .flatten()
        .map(|s| {
            s.get("id")
                .and_then(toml::Value::as_str)
                .unwrap_or("?")
                .to_string()
        })
        .collect();
    let used: Vec<String> = rig.sensors.iter().map(|s| s.id.clone()).collect();
    if recorded == used {
        return Ok(());
    }
    Err(InputError::Value {
        file: rig.source.clone(),
        invalid: Invalid::new(
            "sensors",
            format!("[{}]", used.join(", ")),
            format!(
                "not the sensors {} was recorded with, [{}]: its samples name sensors by their index in that list",
                path.display(),
                recorded.join(", ")
            ),
        ),
    }
    .into())
}

/// Checks that no sensor of `rig` has a driver: `run` starts them all. A driver of a `run` just
/// killed is given a moment to stop (it has been sent SIGTERM, see [`die_with_parent`]).
fn check_sensors_free(rig: &Rig) -> Result<()> {
    let grace = Instant::now() + Duration::from_secs(2);
    for s in &rig.sensors {
        loop {
            match ownership::take(rig, Role::Sensor(&s.id)) {
                Ok(_) => break, // free: released at once, for its driver to take
                Err(CliError::Refused(_)) if Instant::now() < grace => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Err(e) => return Err(e),
            }
        }
    }
    Ok(())
}

/// Makes the child get SIGTERM when this process dies, however it dies (SIGKILL included), so
/// that no driver outlives its `run` and doubles the next run's. The kernel sends it when the
/// thread that spawned the child ends: `run` spawns from its main thread.
#[cfg(target_os = "linux")]
fn die_with_parent(command: &mut std::process::Command) {
    use std::os::unix::process::CommandExt;
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: between fork and exec the closure calls only prctl(2) and getppid(2), which are
    // async-signal-safe, and allocates nothing.
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // Had the parent died before the prctl, the child would be someone else's already
            // and no signal would come: it stops here instead.
            if libc::getppid() != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
}

#[cfg(not(target_os = "linux"))]
fn die_with_parent(_command: &mut std::process::Command) {}

/// Starts `magtrack sensor` for every sensor and `magtrack tracker` as child processes and keeps
/// them running (`super::supervise`); on Ctrl-C, SIGTERM or after `seconds`, stops them with
/// SIGTERM and says what was restarted. Refused (exit 2) when the rig has a tracker or any of its
/// sensors a driver. Fails when a process was given up on, or the tracker ended badly (a CSV
/// sink that lost poses).
pub fn run(config: Option<&Path>, seconds: Option<f64>) -> Result<()> {
    use super::supervise::{self, Supervised};
    type Process = supervise::Role;
    let rig = std::sync::Arc::new(crate::load_rig(config)?);
    crate::warn_about(&rig);
    // Free now: the tracker process takes it.
    drop(ownership::take(&rig, Role::Tracker)?);
    magtrack_live::sinks::preflight(&rig).map_err(|problem| match problem {
        magtrack_live::sinks::SinkProblem::Invalid(invalid) => InputError::Value {
            file: rig.source.clone(),
            invalid,
        }
        .into(),
        magtrack_live::sinks::SinkProblem::Unavailable(why) => CliError::runtime(why),
    })?;
    check_sensors_free(&rig)?;
    let stop = stop_flag()?;
    let exe = std::env::current_exe().map_err(CliError::runtime)?;
    let policy = magtrack_live::live(&rig).restart;
    // Every process is started from this thread, which lives as long as `run`: the kernel's
    // parent-death signal (`die_with_parent`) follows the thread that spawned the child.
    let mut start = |role: &Process, again: bool| {
        let mut command = supervise::command(&exe, config, role, again);
        die_with_parent(&mut command);
        command.spawn()
    };
    let mut processes = Vec::new();
    let roles = std::iter::once(Process::Tracker)
        .chain(rig.sensors.iter().map(|s| Process::Driver(s.id.clone())));
    for role in roles {
        let name = role.label().to_string();
        match Supervised::start(role, policy, &mut start) {
            Ok(process) => processes.push(process),
            Err(e) => {
                for process in &mut processes {
                    process.stop();
                }
                return Err(CliError::runtime(format!("cannot start {name}: {e}")));
            }
        }
    }
    stop_after(&stop, seconds);
    let stopping = || stop.load(Ordering::SeqCst);
    while !stopping() {
        for process in &mut processes {
            process.poll(&stopping, &mut start);
        }
        if processes
            .iter()
            .any(|p| p.role == Process::Tracker && p.given_up())
        {
            break;
        }
        std::thread::sleep(supervise::POLL);
    }
    // The tracker last, so that it sees its sensors stop and says its summary over all of them.
    let mut ended_badly = Vec::new();
    for process in processes.iter_mut().rev() {
        if let Some(how) = process.stop() {
            ended_badly.push(how);
        }
    }
    let restarted: Vec<String> = processes
        .iter()
        .filter(|p| p.restarts() > 0)
        .map(|p| format!("{} {}", p.role.label(), p.restarts()))
        .collect();
    magtrack_live::say!(
        "magtrack run: restarts: {}",
        if restarted.is_empty() {
            "none".to_string()
        } else {
            restarted.join(", ")
        }
    );
    let given_up: Vec<&str> = processes
        .iter()
        .filter(|p| p.given_up())
        .map(|p| p.role.label())
        .collect();
    if !given_up.is_empty() {
        return Err(CliError::runtime(format!(
            "given up on {} (ended while the rig ran, see above): the poses after that used fewer sensors or none",
            given_up.join(", ")
        )));
    }
    match ended_badly.is_empty() {
        true => Ok(()),
        false => Err(CliError::runtime(ended_badly.join("; "))),
    }
}
