//! The live verbs' failures said at once and counted, not buried or passed off as success: a
//! recording of nothing, an OpenIGTLink port already taken, a CSV sink on a full disk, a second
//! driver of a sensor or tracker of a rig, a replay of a rig that has drivers, two recorders of
//! one file. Every step waits for an event (a line, a pose, a file's size, an exit), never for a
//! fixed delay.

use magtrack_fixtures::process::{wait_for_items, Watched};
use magtrack_live::recording::{Recording, RecordingWriter};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const PATIENCE: Duration = Duration::from_secs(60);

/// The two-sensor rig, named for this test and process (its channels are its own), with `live`.
fn rig(dir: &Path, name: &str, live: &str) -> PathBuf {
    let name = format!("{name}-{}", std::process::id());
    let live = format!("[live]\n{live}\n");
    magtrack_fixtures::rigs::renamed_copy(dir, "seed-two-sensors.toml", &name, &[], &live)
}

fn start(args: &[&str], dir: &Path) -> Watched {
    let mut command = Command::new(env!("CARGO_BIN_EXE_magtrack"));
    command.args(args).current_dir(dir).stdout(Stdio::null());
    Watched::spawn(command, format!("magtrack {}", args[0]), PATIENCE)
}

#[test]
fn a_recording_of_nothing_fails_and_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(d, "guard-silent", "");
    let recorder = start(
        &[
            "record",
            "--config",
            config.to_str().unwrap(),
            "--out",
            "r.mtrec",
            "--seconds",
            "0.5",
        ],
        d,
    );
    let (code, log) = recorder.exit_code();
    assert_eq!(code, Some(1), "{log}");
    assert!(
        log.contains("no samples recorded") && log.contains("not written"),
        "{log}"
    );
    assert!(!d.join("r.mtrec").exists());
}

#[test]
fn a_taken_openigtlink_port_is_said_before_any_sensor_starts() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let config = rig(
        d,
        "guard-port",
        &format!("sinks = [{{ type = \"openigtlink\", port = {port} }}]"),
    );
    let run = start(
        &[
            "run",
            "--config",
            config.to_str().unwrap(),
            "--seconds",
            "30",
        ],
        d,
    );
    let (code, log) = run.exit_code();
    assert_eq!(code, Some(1), "{log}");
    assert!(
        log.contains(&format!("port {port} in use (another magtrack run?)")),
        "{log}"
    );
    assert!(!log.contains("magtrack sensor"), "no driver started: {log}");
}

#[test]
fn a_csv_sink_on_a_full_disk_is_reported_once_counted_and_fails_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(
        d,
        "guard-full",
        "sinks = [{ type = \"csv\", path = \"/dev/full\" }]",
    );
    magtrack::plugins::link();
    let rig = magtrack_core::Rig::load(&config).unwrap();
    let frames = 30u64;
    let t0 = write_recording(&config, &d.join("r.mtrec"), frames);

    let tracker = start(&["tracker", "--config", config.to_str().unwrap()], d);
    tracker.wait_for("listening on");
    let node = magtrack_ipc::Node::new().unwrap();
    let channel = node
        .subscriber::<magtrack_payload::PosePayload>(&magtrack_ipc::service_name(
            &rig.name,
            magtrack_ipc::Topic::Poses,
        ))
        .unwrap();
    let replay = Command::new(env!("CARGO_BIN_EXE_magtrack"))
        .args(["replay", "r.mtrec"])
        .current_dir(d)
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    // The last complete frame's pose on the channel: every pose before it went to the sink too.
    let last = t0 + (frames - 2) * 8_000_000;
    let deadline = Instant::now() + PATIENCE;
    let mut seen = 0;
    while seen < last {
        assert!(
            Instant::now() < deadline,
            "no pose at {last}: {}",
            tracker.log()
        );
        channel
            .wait_and_drain(Duration::from_millis(100), |p| seen = seen.max(p.t_ns))
            .unwrap();
    }
    // SAFETY: kill(2) on our own child, not yet reaped.
    unsafe {
        libc::kill(tracker.child.id() as libc::pid_t, libc::SIGTERM);
    }
    let (code, log) = tracker.exit_code();
    assert_eq!(code, Some(1), "{log}");
    let errors = log.lines().filter(|l| l.contains("sink:")).count();
    assert_eq!(errors, 1, "one error line, not one per pose:\n{log}");
    assert!(
        log.contains("poses could not be written to the CSV sink"),
        "{log}"
    );
}

/// A second driver of a sensor that has one, and a `run` of its rig, are refused (exit 2) with
/// the rig, the sensor and the pid holding it; the rig's other sensor is free, and once the
/// first driver is killed (SIGKILL: no clean exit, the kernel drops its lock) a new one starts.
#[test]
fn a_second_driver_of_a_sensor_is_refused_until_the_first_is_gone() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(d, "guard-driver", "");
    let c = config.to_str().unwrap();
    let name = format!("guard-driver-{}", std::process::id());
    let left = ["sensor", "--config", c, "--id", "left"];
    let first = start(&left, d);
    first.wait_for("connected");
    let held = format!(
        "sensor left of rig {name} already has a driver (pid {})",
        first.child.id()
    );
    let (code, log) = start(&left, d).exit_code();
    assert_eq!(code, Some(2), "{log}");
    assert!(log.contains(&held), "{log}");
    let (code, log) = start(&["run", "--config", c, "--seconds", "30"], d).exit_code();
    assert_eq!(code, Some(2), "{log}");
    assert!(log.contains(&held), "{log}");
    assert!(!log.contains("magtrack sensor"), "no driver started: {log}");
    let right = start(&["sensor", "--config", c, "--id", "right"], d);
    right.wait_for("connected");
    first.kill();
    let again = start(&left, d);
    again.wait_for("connected");
    again.terminate();
    right.terminate();
}

/// A second tracker on a rig that has one, or a `run` of it, is refused (exit 2) with the rig
/// and the pid holding it, so that two trackers never write one CSV sink; once the first is
/// killed (SIGKILL) a new one starts.
#[test]
fn a_second_tracker_on_a_rig_is_refused_until_the_first_is_gone() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(
        d,
        "guard-tracker",
        "sinks = [{ type = \"csv\", path = \"poses.csv\" }]",
    );
    let c = config.to_str().unwrap();
    let name = format!("guard-tracker-{}", std::process::id());
    let first = start(&["tracker", "--config", c], d);
    first.wait_for("listening on");
    let held = format!(
        "rig {name} already has a tracker (pid {})",
        first.child.id()
    );
    let (code, log) = start(&["tracker", "--config", c], d).exit_code();
    assert_eq!(code, Some(2), "{log}");
    assert!(log.contains(&held), "{log}");
    let (code, log) = start(&["run", "--config", c, "--seconds", "30"], d).exit_code();
    assert_eq!(code, Some(2), "{log}");
    assert!(log.contains(&held), "{log}");
    assert!(!log.contains("magtrack sensor"), "no driver started: {log}");
    first.kill();
    let again = start(&["tracker", "--config", c], d);
    again.wait_for("listening on");
    again.terminate();
}

/// A recording of `frames` noise-free frames of the rig at `config`, at 125 Hz, into `out`; the
/// first frame's time (ns).
fn write_recording(config: &Path, out: &Path, frames: u64) -> u64 {
    magtrack::plugins::link();
    let rig = magtrack_core::Rig::load(config).unwrap();
    let mut recording =
        RecordingWriter::create(out, &std::fs::read_to_string(config).unwrap()).unwrap();
    let magnet = &rig.magnets[0];
    let truth = magtrack_core::MagnetState {
        position: nalgebra::Vector3::new(0.01, -0.02, 0.15),
        moment: magnet.direction * magnet.strength,
    };
    let t0 = 1_797_000_000_000_000_000u64;
    for k in 0..frames {
        for (index, sensor) in rig.sensors.iter().enumerate() {
            let field = sensor
                .pose
                .to_sensor(&magnet.model.field(&truth, &sensor.pose.position));
            recording
                .write(&magtrack_payload::SamplePayload {
                    sensor: index as u32,
                    reserved: 0,
                    sequence: k,
                    t_ns: t0 + k * 8_000_000,
                    field: field.into(),
                })
                .unwrap();
        }
    }
    recording.finish().unwrap();
    t0
}

/// A replay publishes every sensor's samples of its rig, so it owns every sensor as a driver
/// does its own: it is refused while one of them has a driver, and while it runs a driver, a
/// `run` or a second replay of the rig is refused (exit 2) naming the replay's pid.
#[test]
fn a_replay_owns_every_sensor_of_its_rig() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(d, "guard-replay", "");
    let c = config.to_str().unwrap();
    let name = format!("guard-replay-{}", std::process::id());
    // A minute at recorded speed: it runs until it is stopped below.
    write_recording(&config, &d.join("r.mtrec"), 7500);
    let left = start(&["sensor", "--config", c, "--id", "left"], d);
    left.wait_for("connected");
    let (code, log) = start(&["replay", "r.mtrec"], d).exit_code();
    assert_eq!(code, Some(2), "{log}");
    assert!(
        log.contains(&format!(
            "sensor left of rig {name} already has a driver (pid {})",
            left.child.id()
        )),
        "{log}"
    );
    assert!(!log.contains("publishing"), "{log}");
    left.kill();

    let replay = start(&["replay", "r.mtrec"], d);
    replay.wait_for("magtrack replay: publishing 15000 samples");
    let held = format!(
        "of rig {name} already has a driver (pid {})",
        replay.child.id()
    );
    for args in [
        &["sensor", "--config", c, "--id", "right"][..],
        &["run", "--config", c, "--seconds", "30"],
        &["replay", "r.mtrec"],
    ] {
        let (code, log) = start(args, d).exit_code();
        assert_eq!(code, Some(2), "{args:?}: {log}");
        assert!(log.contains(&held), "{args:?}: {log}");
    }
    let (_, log) = replay.terminate();
    assert!(log.contains("magtrack replay: "), "{log}");
}

/// Two recorders of one rig may run into two files, never into one: a second recorder of a file
/// being written is refused (exit 2), with `--force` too, naming the writer's pid, and the
/// first's recording is kept whole.
#[test]
fn two_recorders_of_one_rig_write_two_files_never_one() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(d, "guard-record", "");
    let c = config.to_str().unwrap();
    let rig_text = std::fs::read_to_string(&config).unwrap();
    let drivers: Vec<Watched> = ["left", "right"]
        .iter()
        .map(|id| start(&["sensor", "--config", c, "--id", id], d))
        .collect();
    for driver in &drivers {
        driver.wait_for("connected");
    }
    let first = start(&["record", "--config", c, "--out", "a.mtrec"], d);
    first.wait_for("recording");
    let writing = format!("a.mtrec is being written by pid {}", first.child.id());
    for force in [&[][..], &["--force"]] {
        let mut args = vec!["record", "--config", c, "--out", "a.mtrec"];
        args.extend_from_slice(force);
        let (code, log) = start(&args, d).exit_code();
        assert_eq!(code, Some(2), "{args:?}: {log}");
        assert!(log.contains(&writing), "{args:?}: {log}");
    }
    let other = start(&["record", "--config", c, "--out", "b.mtrec"], d);
    other.wait_for("recording");
    // Samples on disk in both (a buffer written out past the header) before they are stopped.
    for file in ["a.mtrec", "b.mtrec"] {
        wait_for_items(&d.join(file), rig_text.len() + 100, PATIENCE, |p| {
            std::fs::read(p).unwrap_or_default()
        });
    }
    for (recorder, file) in [(first, "a.mtrec"), (other, "b.mtrec")] {
        let (_, log) = recorder.terminate();
        let recording = Recording::read(&d.join(file)).unwrap();
        assert_eq!(recording.rig_text, rig_text);
        assert!(
            log.contains(&format!(
                "magtrack record: {} samples into {file}",
                recording.samples.len()
            )),
            "{log}"
        );
    }
    for driver in drivers {
        driver.terminate();
    }
}

/// The pid of the child of `run` (of its main thread, which starts them all) whose arguments
/// hold `args` in a row: `["--id", "left"]` for a driver, `["tracker"]` for the tracker.
fn child_pid(run: u32, args: &[&str]) -> u32 {
    let children = std::fs::read_to_string(format!("/proc/{run}/task/{run}/children")).unwrap();
    children
        .split_whitespace()
        .map(|pid| pid.parse::<u32>().unwrap())
        .find(|pid| {
            let line = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let line: Vec<&[u8]> = line.split(|&b| b == 0).collect();
            line.windows(args.len())
                .any(|w| w.iter().zip(args).all(|(a, b)| *a == b.as_bytes()))
        })
        .unwrap_or_else(|| panic!("no child {args:?} among {children}"))
}

fn sigkill(pid: u32) {
    // SAFETY: kill(2) on a child of the run this test started, found by its pid, still running.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGKILL);
    }
}

/// With restarts off (`attempts = 0`) a driver that dies is said at once, its sensor is lost,
/// and the run fails when it ends: it ran on fewer sensors than it started with.
#[test]
fn a_driver_that_dies_while_the_rig_runs_is_said_at_once_and_fails_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(
        d,
        "guard-dying-driver",
        "sensor_timeout = \"0.5 s\"\nrestart = { attempts = 0 }",
    );
    let c = config.to_str().unwrap();
    let run = start(&["run", "--config", c, "--seconds", "120"], d);
    run.wait_for("sensor left joined");
    run.wait_for("sensor right joined");
    sigkill(child_pid(run.child.id(), &["--id", "left"]));
    // Said while the rig runs, not only when it stops.
    run.wait_for("the driver of left ended (signal 9) while the rig ran, and is not restarted");
    run.wait_for("sensor left lost");
    // SAFETY: kill(2) on our own child, not yet reaped.
    unsafe {
        libc::kill(run.child.id() as libc::pid_t, libc::SIGTERM);
    }
    let (code, log) = run.exit_code();
    assert_eq!(code, Some(1), "{log}");
    assert!(
        log.contains("given up on left (ended while the rig ran"),
        "{log}"
    );
    assert!(!log.contains("right ("), "{log}");
}

/// `run` keeps its processes running: a driver killed (SIGKILL) is started again and its sensor
/// rejoins, the tracker killed is started again and poses resume, into the same CSV sink, which
/// keeps every pose written before (one header, whole rows, times in order); the run ends well
/// and counts both restarts.
#[test]
fn run_starts_a_killed_driver_and_a_killed_tracker_again_and_keeps_every_pose() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(
        d,
        "guard-restart",
        "sensor_timeout = \"0.5 s\"\nrestart = { initial = \"50 ms\", max = \"10 s\", attempts = 3 }\nsinks = [{ type = \"csv\", path = \"poses.csv\" }]",
    );
    let c = config.to_str().unwrap();
    let poses = d.join("poses.csv");
    let rows = |path: &Path| -> Vec<String> {
        magtrack_fixtures::process::complete_text(path)
            .lines()
            .skip(1)
            .map(String::from)
            .collect()
    };
    let run = start(&["run", "--config", c, "--seconds", "300"], d);
    run.wait_for("sensor left joined");
    run.wait_for("sensor right joined");
    wait_for_items(&poses, 50, PATIENCE, rows);

    sigkill(child_pid(run.child.id(), &["--id", "left"]));
    run.wait_for(
        "the driver of left ended (signal 9) while the rig ran; starting it again in 0.1 s",
    );
    run.wait_for("started the driver of left again");
    run.wait_for("sensor left: driver restarted");

    let before = rows(&poses);
    sigkill(child_pid(run.child.id(), &["tracker"]));
    run.wait_for("the tracker ended (signal 9) while the rig ran; starting it again");
    run.wait_for("started the tracker again");
    // The new tracker's poses, after every one the killed tracker wrote.
    let after = wait_for_items(&poses, before.len() + 100, PATIENCE, rows);
    // SAFETY: kill(2) on our own child, not yet reaped.
    unsafe {
        libc::kill(run.child.id() as libc::pid_t, libc::SIGTERM);
    }
    let (code, log) = run.exit_code();
    assert_eq!(code, Some(0), "{log}");
    let summary = log
        .lines()
        .find(|l| l.contains("magtrack run: restarts:"))
        .unwrap_or_else(|| panic!("no restarts line in {log}"));
    assert!(
        summary.contains("left 1") && summary.contains("tracker 1") && !summary.contains("right"),
        "{summary}"
    );
    assert_eq!(
        &after[..before.len()],
        &before[..],
        "a pose written before the restart changed"
    );
    let text = std::fs::read_to_string(&poses).unwrap();
    assert!(text.ends_with('\n'), "a partial last row");
    let header = text.lines().next().unwrap();
    assert!(header.starts_with("t,magnet,"), "{header}");
    assert_eq!(
        text.lines().filter(|l| *l == header).count(),
        1,
        "two headers"
    );
    let columns = header.split(',').count();
    let status = header.split(',').position(|c| c == "status").unwrap();
    let mut last = 0.0;
    let mut converged_after = 0;
    for (i, row) in text.lines().skip(1).enumerate() {
        let fields: Vec<&str> = row.split(',').collect();
        assert_eq!(fields.len(), columns, "row {i}: {row}");
        let t: f64 = fields[0].parse().unwrap();
        assert!(t > last, "row {i}: time {t} after {last}");
        last = t;
        if i >= before.len() && fields[status].starts_with("converged") {
            converged_after += 1;
        }
    }
    assert!(
        converged_after >= 50,
        "{converged_after} converged after the restart\n{log}"
    );
}

#[test]
fn a_csv_sink_that_cannot_be_a_file_is_said_before_any_driver_starts() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir(d.join("poses")).unwrap();
    for (path, said) in [
        ("poses", "is a folder: a CSV sink writes a file"),
        ("absent/poses.csv", "its folder absent does not exist"),
    ] {
        let live = format!("sinks = [{{ type = \"csv\", path = \"{path}\" }}]");
        let config = rig(d, "guard-sink-path", &live);
        let c = config.to_str().unwrap();
        let (code, log) = start(&["run", "--config", c, "--seconds", "30"], d).exit_code();
        assert_eq!(code, Some(2), "{log}");
        for needle in ["live.sinks[0].path", path, said] {
            assert!(log.contains(needle), "{needle:?} not in {log}");
        }
        assert!(!log.contains("magtrack sensor"), "no driver started: {log}");
    }
}

#[test]
fn ctrl_c_to_the_whole_process_group_is_a_stop_not_a_driver_death() {
    use std::os::unix::process::CommandExt;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(d, "guard-group-stop", "sensor_timeout = \"0.5 s\"");
    let mut command = Command::new(env!("CARGO_BIN_EXE_magtrack"));
    command
        .args([
            "run",
            "--config",
            config.to_str().unwrap(),
            "--seconds",
            "120",
        ])
        .current_dir(d)
        .stdout(Stdio::null())
        // Its own group, as a terminal's foreground job: Ctrl-C reaches run and every driver.
        .process_group(0);
    let run = Watched::spawn(command, "magtrack run", PATIENCE);
    run.wait_for("sensor left joined");
    run.wait_for("sensor right joined");
    // SAFETY: kill(2) on the process group of our own child, not yet reaped.
    unsafe {
        libc::kill(-(run.child.id() as libc::pid_t), libc::SIGINT);
    }
    let (code, log) = run.exit_code();
    assert_eq!(code, Some(0), "{log}");
    assert!(!log.contains("while the rig ran"), "{log}");
}
