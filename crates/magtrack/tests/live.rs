//! The live pipeline across real processes: drivers and tracker over iceoryx2 shared memory, poses
//! to an OpenIGTLink client written by others (pyigtl), and the faults a rig meets in use.
//!
//! Every step waits for an event (a line a process prints, a file reaching a size, a process
//! exiting), never for a fixed delay: PATIENCE bounds each wait only so that a hang fails.

use magtrack_fixtures::process::{complete_text, wait_for_items, Watched};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// How long any one event may take on a slow, busy machine before the test fails.
const PATIENCE: Duration = Duration::from_secs(60);

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_magtrack")
}

/// A two-sensor rig named `name` and this test process's id (its channels are its own, also
/// when another run of the suite shares the machine), noise-free so the truth is exact.
fn rig(dir: &Path, name: &str, live: &str) -> PathBuf {
    let name = format!("{name}-{}", std::process::id());
    magtrack_fixtures::rigs::renamed_copy(
        dir,
        "seed-two-sensors.toml",
        &name,
        &[(
            "noise = { white = \"0 mG\", resolution = \"3 mG\" }",
            "noise = { white = \"0 mG\", resolution = \"0 mG\" }",
        )],
        &format!("[live]\n{live}\n"),
    )
}

fn python_with(module: &str) -> Option<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    std::env::var("MAGTRACK_PYTHON")
        .into_iter()
        .chain([root.join(".venv/bin/python").to_string_lossy().into_owned()])
        .find(|p| {
            Command::new(p)
                .args(["-c", &format!("import {module}")])
                .output()
                .is_ok_and(|o| o.status.success())
        })
}

/// `magtrack args` in `dir`, its standard output piped, its standard error watched.
fn start(args: &[&str], dir: &Path) -> Watched {
    let mut command = Command::new(exe());
    command.args(args).current_dir(dir).stdout(Stdio::piped());
    let name = format!("magtrack {}", args[..args.len().min(3)].join(" "));
    Watched::spawn(command, name, PATIENCE)
}

/// The `status` column of the poses CSV.
const STATUS: usize = 16;
/// The `dof` and `sensors` columns.
const DOF: usize = 13;
const SENSORS: usize = 14;

/// The poses in a CSV sink so far (header excluded; a partly written last line ignored).
fn poses_in(path: &Path) -> Vec<csv::StringRecord> {
    csv::Reader::from_reader(complete_text(path).as_bytes())
        .records()
        .filter_map(Result::ok)
        .collect()
}

/// Waits until the CSV sink at `path` holds at least `count` poses; returns them.
fn wait_for_poses(path: &Path, count: usize) -> Vec<csv::StringRecord> {
    wait_for_items(path, count, PATIENCE, poses_in)
}

/// The port in the tracker's "OpenIGTLink server on HOST:PORT ..." line.
fn igtl_port(line: &str) -> u16 {
    line.split("server on ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|addr| addr.rsplit(':').next())
        .and_then(|port| port.parse::<u16>().ok())
        .unwrap_or_else(|| panic!("no port in {line:?}"))
}

/// `magtrack replay` of `recording` at recorded speed, to its end.
fn replay(dir: &Path, recording: &str) {
    let replay = Command::new(exe())
        .args(["replay", recording])
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
}

/// The truth of the simulated drivers at a frame time: the rig's path at that time slot.
fn truth(rig_path: &Path, t_ns: f64) -> [f64; 3] {
    magtrack::plugins::link();
    let rig = magtrack_core::Rig::load(rig_path).unwrap();
    let simulation = magtrack_sim::simulation(&rig);
    let path = magtrack_sim::trajectory::lissajous(simulation, &rig.tracking.volume);
    let slot = (t_ns * simulation.rate.si / 1e9).round() as u64;
    let p = path[(slot % path.len() as u64) as usize];
    [p.x, p.y, p.z]
}

/// Eight driver processes start one after another and their samples reach the tracker in no
/// particular order, on a busy machine: every frame time still gets exactly one pose, from the
/// first frame on, and no pose of a frame that cannot determine the pose, or leaves nothing to
/// test its fit on, is reported good. The tracker spins 200 us before each sleep (`[live] spin`):
/// that changes when a sample is taken, never which poses come out.
#[test]
fn run_on_eight_sensors_gives_one_pose_per_frame_time() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let name = format!("eight-{}", std::process::id());
    let config = magtrack_fixtures::rigs::renamed_copy(
        d,
        "cube-eight-sensors-turning.toml",
        &name,
        &[],
        "[live]\nspin = \"200 us\"\nsinks = [{ type = \"csv\", path = \"poses.csv\" }]\n",
    );
    let run = start(&["run", "--config", config.to_str().unwrap()], d);
    let poses = wait_for_poses(&d.join("poses.csv"), 400);
    let (_, stderr) = run.terminate();
    let mut times: Vec<&str> = poses.iter().map(|p| &p[0]).collect();
    let count = times.len();
    times.sort_unstable();
    times.dedup();
    assert_eq!(times.len(), count, "a frame time with two poses\n{stderr}");
    for pose in &poses {
        let (dof, sensors): (u32, u32) =
            (pose[DOF].parse().unwrap(), pose[SENSORS].parse().unwrap());
        if pose[STATUS].starts_with("converged") {
            assert!(
                dof > 0 && sensors >= 2,
                "a good pose from {sensors} sensors: {pose:?}"
            );
        }
        if sensors == 1 {
            assert_eq!(&pose[STATUS], "underdetermined", "{pose:?}");
        }
    }
    let good = poses
        .iter()
        .filter(|p| p[STATUS].starts_with("converged"))
        .count();
    assert!(good * 10 >= count * 9, "{good} of {count} good\n{stderr}");
}

#[test]
fn run_streams_poses_to_pyigtl() {
    let Some(python) = python_with("pyigtl") else {
        assert!(
            std::env::var("CI").is_err(),
            "no Python with pyigtl (tests/setup.sh installs it)"
        );
        eprintln!("SKIPPED: no Python with pyigtl");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // Port 0: the system picks a free port and the tracker says which.
    let config = rig(
        dir.path(),
        "e2e-igtl",
        "sinks = [{ type = \"openigtlink\", port = 0 }]",
    );
    let run = start(&["run", "--config", config.to_str().unwrap()], dir.path());
    let line = run.wait_for("OpenIGTLink server on");
    let port = igtl_port(&line);
    let client = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/reference/igtl_client.py");
    let out = Command::new(&python)
        .arg(&client)
        .args(["--port", &port.to_string(), "--count", "10", "--timeout"])
        .arg(PATIENCE.as_secs().to_string())
        .output()
        .unwrap();
    let (_, stderr) = run.terminate();
    let lines: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(String::from)
        .collect();
    assert!(
        out.status.success() && lines.len() == 10,
        "pyigtl got {} messages ({}): {}\nmagtrack said:\n{stderr}",
        lines.len(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    for line in &lines {
        let message: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(message["device_name"], "MagnetToTracker");
        let m = &message["matrix"];
        let position_mm = [0, 1, 2].map(|i| m[i][3].as_f64().unwrap());
        let t_ns = message["timestamp"].as_f64().unwrap() * 1e9;
        let expected = truth(&config, t_ns);
        for i in 0..3 {
            assert!(
                (position_mm[i] - expected[i] * 1e3).abs() < 0.01,
                "received {position_mm:?} mm, truth {expected:?} m at t = {t_ns} ns"
            );
            assert_eq!(
                m[i][i].as_f64().unwrap(),
                1.0,
                "identity rotation while orientation is not estimated"
            );
        }
    }
    assert!(stderr.contains("frames"), "a summary on stop: {stderr}");
}

/// A frame's timestamp, odd nanoseconds of a 2026 wall clock, goes from the samples to the pose
/// (the CSV sink, which writes it), the pose channel and the OpenIGTLink header unchanged: a
/// recording of exact readings at such times is replayed into a tracker with both sinks while
/// this process listens on the channel and as an OpenIGTLink client.
#[test]
fn frame_timestamps_reach_the_pose_channel_and_openigtlink_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(
        d,
        "e2e-time",
        "sinks = [{ type = \"openigtlink\", port = 0 }, { type = \"csv\", path = \"poses.csv\" }]",
    );
    magtrack::plugins::link();
    let rig = magtrack_core::Rig::load(&config).unwrap();
    // Frames 8.000001 ms apart from an odd start: no time here is a round number of anything.
    let frames: Vec<u64> = (0..40)
        .map(|k| 1_797_000_000_123_456_789 + k * 8_000_001)
        .collect();
    let magnet = &rig.magnets[0];
    let truth = magtrack_core::MagnetState {
        position: nalgebra::Vector3::new(0.01, -0.02, 0.15),
        moment: magnet.direction * magnet.strength,
    };
    let mut recording = magtrack_live::recording::RecordingWriter::create(
        &d.join("times.mtrec"),
        &std::fs::read_to_string(&config).unwrap(),
    )
    .unwrap();
    for (k, &t_ns) in frames.iter().enumerate() {
        for (index, sensor) in rig.sensors.iter().enumerate() {
            let field = sensor
                .pose
                .to_sensor(&magnet.model.field(&truth, &sensor.pose.position));
            recording
                .write(&magtrack_payload::SamplePayload {
                    sensor: index as u32,
                    reserved: 0,
                    sequence: k as u64,
                    t_ns,
                    field: field.into(),
                })
                .unwrap();
        }
    }
    recording.finish().unwrap();

    let tracker = start(&["tracker", "--config", config.to_str().unwrap()], d);
    let line = tracker.wait_for("OpenIGTLink server on");
    tracker.wait_for("listening on");
    let port = igtl_port(&line);
    let node = magtrack_ipc::Node::new().unwrap();
    let channel = node
        .subscriber::<magtrack_payload::PosePayload>(&magtrack_ipc::service_name(
            &rig.name,
            magtrack_ipc::Topic::Poses,
        ))
        .unwrap();
    let mut client = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    client.set_read_timeout(Some(PATIENCE)).unwrap();

    replay(d, "times.mtrec");
    // Every frame is complete (both sensors at one time) and gives a pose; the first may give
    // two, when a sensor's first sample comes after the frame was solved without it.
    let mut on_channel = Vec::new();
    let last = frames[frames.len() - 1];
    let deadline = Instant::now() + PATIENCE;
    while on_channel.last() != Some(&last) && Instant::now() < deadline {
        channel
            .wait_and_drain(PATIENCE, |p| on_channel.push(p.t_ns))
            .unwrap();
    }
    on_channel.dedup();
    assert_eq!(on_channel, frames, "the pose channel's t_ns");
    // The client may have joined after the first poses; from then on it sees each frame's time
    // as the 32.32 fixed point of its nanoseconds, up to the last frame's.
    let mut in_headers = Vec::new();
    let last_header = magtrack_igtl::igtl_timestamp(last);
    while in_headers.last() != Some(&last_header) {
        let mut message = [0u8; magtrack_igtl::HEADER_LEN + magtrack_igtl::TRANSFORM_BODY_LEN];
        client
            .read_exact(&mut message)
            .unwrap_or_else(|e| panic!("after {} messages: {e}", in_headers.len()));
        let header =
            magtrack_igtl::Header::parse(message[..magtrack_igtl::HEADER_LEN].try_into().unwrap());
        in_headers.push(header.timestamp);
    }
    let (_, log) = tracker.terminate();
    in_headers.dedup();
    assert!(
        in_headers.len() >= 10,
        "{} messages\n{log}",
        in_headers.len()
    );
    let joined = &frames[frames.len() - in_headers.len()..];
    let sent: Vec<u64> = joined
        .iter()
        .map(|&t| magtrack_igtl::igtl_timestamp(t))
        .collect();
    assert_eq!(
        in_headers, sent,
        "the OpenIGTLink headers' timestamps\n{log}"
    );
    let back: Vec<u64> = in_headers
        .iter()
        .map(|&h| magtrack_igtl::igtl_timestamp_to_ns(h))
        .collect();
    assert_eq!(back, joined, "to ns and back");
    // The CSV sink writes the pose's t_ns as decimal seconds, which read back to the bit.
    let mut in_csv: Vec<u64> = poses_in(&d.join("poses.csv"))
        .iter()
        .map(|p| magtrack_core::time::parse_seconds(&p[0]).unwrap())
        .collect();
    in_csv.dedup();
    assert_eq!(in_csv, frames, "the poses CSV's t\n{log}");
}

#[test]
fn a_killed_sensor_is_reported_the_others_carry_on_and_it_rejoins() {
    let dir = tempfile::tempdir().unwrap();
    let config = rig(
        dir.path(),
        "e2e-faults",
        "sensor_timeout = \"0.3 s\"\nsinks = [{ type = \"csv\", path = \"poses.csv\" }]",
    );
    let csv_path = dir.path().join("poses.csv");
    let c = config.to_str().unwrap();
    let tracker = start(&["tracker", "--config", c], dir.path());
    tracker.wait_for("listening on");
    let left = start(&["sensor", "--config", c, "--id", "left"], dir.path());
    let mut right = start(&["sensor", "--config", c, "--id", "right"], dir.path());
    tracker.wait_for("sensor left joined");
    tracker.wait_for("sensor right joined");
    let before = wait_for_poses(&csv_path, 100).len();
    right.child.kill().unwrap(); // SIGKILL: no goodbye
    right.child.wait().unwrap();
    drop(right);
    tracker.wait_for("sensor right lost");
    let lost = wait_for_poses(&csv_path, before + 100).len();
    let right = start(&["sensor", "--config", c, "--id", "right"], dir.path());
    tracker.wait_for("sensor right rejoined");
    wait_for_poses(&csv_path, lost + 100);
    let (_, tracker_log) = tracker.terminate();
    left.terminate();
    right.terminate();

    assert!(
        tracker_log.contains("tracking on with 1 sensor"),
        "{tracker_log}"
    );
    assert!(
        tracker_log.contains("driver restarted"),
        "the restarted driver's sequence starts over: {tracker_log}"
    );
    // Poses throughout, the outage included: in sample time, no pause longer than the
    // sensor timeout and a frame or two.
    let poses = poses_in(&csv_path);
    let times: Vec<f64> = poses.iter().map(|p| p[0].parse().unwrap()).collect();
    let longest_gap = times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    assert!(longest_gap < 0.5, "poses stopped for {longest_gap} s");
    // Two sensors, position only: the frames of both are tested and good; those of the one
    // left during the outage fit exactly, leave nothing to test, and are not reported good.
    let (both, alone): (Vec<_>, Vec<_>) = poses.iter().partition(|p| &p[SENSORS] == "2");
    let converged = both
        .iter()
        .filter(|p| p[STATUS].starts_with("converged"))
        .count();
    assert!(
        converged as f64 > 0.98 * both.len() as f64,
        "{converged} of {} converged",
        both.len()
    );
    assert!(alone.len() > 50, "{} poses of the outage", alone.len());
    for pose in alone {
        assert!(
            ["untested", "rejected"].contains(&&pose[STATUS]),
            "{pose:?}"
        );
    }
}

#[test]
fn a_restarted_tracker_picks_up_the_running_sensors() {
    let dir = tempfile::tempdir().unwrap();
    let config = rig(
        dir.path(),
        "e2e-restart",
        "sinks = [{ type = \"csv\", path = \"first.csv\" }]",
    );
    let c = config.to_str().unwrap();
    let left = start(&["sensor", "--config", c, "--id", "left"], dir.path());
    let right = start(&["sensor", "--config", c, "--id", "right"], dir.path());
    left.wait_for("connected");
    right.wait_for("connected");
    let first = start(&["tracker", "--config", c], dir.path());
    first.wait_for("sensor left joined");
    first.wait_for("sensor right joined");
    wait_for_poses(&dir.path().join("first.csv"), 50);
    first.terminate();
    let second_config = rig(
        dir.path(),
        "e2e-restart",
        "sinks = [{ type = \"csv\", path = \"second.csv\" }]",
    );
    let second = start(
        &["tracker", "--config", second_config.to_str().unwrap()],
        dir.path(),
    );
    second.wait_for("sensor left joined");
    second.wait_for("sensor right joined");
    let poses = wait_for_poses(&dir.path().join("second.csv"), 50);
    second.terminate();
    left.terminate();
    right.terminate();
    // Until both sensors have been heard, a frame has one sensor's readings: not tested, not
    // good. From then on every frame has both.
    let first_full = poses.iter().position(|p| &p[SENSORS] == "2").unwrap();
    assert!(poses[..first_full].iter().all(|p| &p[STATUS] == "untested"));
    let full = &poses[first_full..];
    let converged = full.iter().filter(|p| p[STATUS].starts_with("converged"));
    assert!(
        converged.count() as f64 > 0.98 * full.len() as f64,
        "{full:?}"
    );
}

#[test]
fn a_recording_replays_into_bit_identical_poses() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = rig(d, "e2e-record", "");
    let c = config.to_str().unwrap();
    let left = start(&["sensor", "--config", c, "--id", "left"], d);
    let right = start(&["sensor", "--config", c, "--id", "right"], d);
    left.wait_for("connected");
    right.wait_for("connected");
    let recorder = start(
        &[
            "record",
            "--config",
            c,
            "--out",
            "run.mtrec",
            "--seconds",
            "2.5",
        ],
        d,
    );
    let (_, log) = recorder.wait_exit();
    left.terminate();
    right.terminate();
    assert!(log.contains("samples into run.mtrec"), "{log}");

    // Offline, twice: the same poses to the bit.
    let track = |out: &str| {
        let o = Command::new(exe())
            .args(["track", "--samples", "run.mtrec", "--out", out])
            .current_dir(d)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(d.join(out)).unwrap()
    };
    let offline = track("a.csv");
    assert_eq!(offline, track("b.csv"));
    let offline: Vec<&str> = offline.lines().collect();
    assert!(
        offline.len() > 150,
        "{} poses from the recording",
        offline.len()
    );

    // Live: a tracker on the same rig, fed by a replay at recorded speed, computes the same poses.
    let with_sink = rig(
        d,
        "e2e-record",
        "sinks = [{ type = \"csv\", path = \"live.csv\" }]",
    );
    let tracker = start(&["tracker", "--config", with_sink.to_str().unwrap()], d);
    tracker.wait_for("listening on");
    replay(d, "run.mtrec");
    // The offline run also solves the last, partly filled frame at the end of the file; the live
    // tracker keeps it open, waiting for more.
    wait_for_poses(&d.join("live.csv"), offline.len() - 2);
    tracker.terminate();
    let live = std::fs::read_to_string(d.join("live.csv")).unwrap();
    let live: Vec<&str> = live.lines().collect();
    assert!(
        live.len() + 1 >= offline.len() && live.len() <= offline.len(),
        "{} live vs {} offline",
        live.len(),
        offline.len()
    );
    for (i, (a, b)) in live.iter().zip(&offline).enumerate() {
        assert_eq!(a, b, "pose {i} differs");
    }
}

#[test]
fn monitor_shows_poses_rates_and_silent_sensors() {
    let dir = tempfile::tempdir().unwrap();
    let config = rig(dir.path(), "e2e-monitor", "");
    let c = config.to_str().unwrap();
    let run = start(&["run", "--config", c], dir.path());
    run.wait_for("sensor left joined");
    run.wait_for("sensor right joined");
    let out = Command::new(exe())
        .args(["monitor", "--config", c, "--seconds", "1.6"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    run.terminate();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let last = text.lines().last().unwrap_or_default();
    assert!(
        last.contains("poses/s")
            && last.contains("left")
            && last.contains("right")
            && last.contains("converged"),
        "{text}"
    );
    assert!(!last.contains("SILENT"), "{text}");
}

/// The pids of the live processes running `magtrack sensor` on the rig file `config` (a zombie's
/// command line is empty: it runs nothing).
fn drivers_of(config: &Path) -> Vec<i32> {
    let config = config.as_os_str().as_encoded_bytes();
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|entry| {
            let entry = entry.ok()?;
            let pid: i32 = entry.file_name().to_str()?.parse().ok()?;
            let cmdline = std::fs::read(entry.path().join("cmdline")).ok()?;
            let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
            let driver = args.get(1) == Some(&b"sensor".as_slice()) && args.contains(&config);
            driver.then_some(pid)
        })
        .collect()
}

/// `run` killed with SIGKILL (no chance to stop anything) takes its drivers with it: none is
/// left to double the next run's.
#[test]
fn drivers_die_with_a_killed_run() {
    let dir = tempfile::tempdir().unwrap();
    let config = rig(dir.path(), "e2e-orphans", "");
    let run = start(&["run", "--config", config.to_str().unwrap()], dir.path());
    run.wait_for("sensor left joined");
    run.wait_for("sensor right joined");
    assert_eq!(drivers_of(&config).len(), 2, "{}", run.log());
    run.kill();
    let deadline = Instant::now() + PATIENCE;
    let mut left = drivers_of(&config);
    while !left.is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
        left = drivers_of(&config);
    }
    for &pid in &left {
        // SAFETY: kill(2) on the orphans of the run this test started, so that none outlives it.
        unsafe {
            libc::kill(pid, libc::SIGKILL);
        }
    }
    assert!(left.is_empty(), "drivers {left:?} outlived their run");
}
