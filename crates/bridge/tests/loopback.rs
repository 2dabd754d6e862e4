//! Two iceoryx2 domains on one machine (separate file prefixes, `MAGTRACK_IPC_DOMAIN`) joined by
//! two `magtrack-bridge` processes over Zenoh on loopback TCP: the drivers, recorder and replay
//! in domain A, trackers in both, real processes throughout.
//!
//! Every step waits for an event (a line a process prints, a CSV reaching a size, a process
//! exiting), never for a fixed delay: PATIENCE bounds each wait only so that a hang fails.

use magtrack_fixtures::net::free_port;
use magtrack_fixtures::process::{complete_text, wait_for_items, Watched};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const PATIENCE: Duration = Duration::from_secs(60);

fn bridge_exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_magtrack-bridge"))
}

/// The `magtrack` binary beside the bridge's. This package does not depend on it (so that the
/// CLI never pulls Zenoh in): a workspace build (`cargo test --workspace`, CI) has made it; alone
/// (`cargo test -p magtrack-bridge`) it is built here when missing. Not rebuilt when present: a
/// build of `-p magtrack` alone resolves features apart from the workspace's, and would rebuild
/// a good part of it in CI. After changing magtrack, build it before testing this package alone.
fn magtrack_exe() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let exe = bridge_exe().with_file_name("magtrack");
            if exe.exists() {
                return exe;
            }
            let mut cargo = Command::new(std::env::var("CARGO").unwrap_or("cargo".into()));
            cargo
                .args(["build", "-q", "-p", "magtrack", "--bin", "magtrack"])
                .current_dir(env!("CARGO_MANIFEST_DIR"));
            if !cfg!(debug_assertions) {
                cargo.arg("--release");
            }
            let status = cargo.status().expect("cargo runs");
            assert!(status.success(), "building magtrack failed");
            exe
        })
        .clone()
}

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

/// A two-sensor rig of its own name (its own channels and keys), noise-free so the truth is exact.
fn rig(dir: &Path, name: &str, live: &str) -> PathBuf {
    let text = std::fs::read_to_string(configs().join("seed-two-sensors.toml"))
        .unwrap()
        .replace("name = \"seed-two-sensors\"", &format!("name = \"{name}\""))
        .replace(
            "noise = { white = \"0 mG\", resolution = \"3 mG\" }",
            "noise = { white = \"0 mG\", resolution = \"0 mG\" }",
        );
    let path = dir.join(format!("{name}-{}.toml", live.len()));
    std::fs::write(&path, format!("{text}\n[live]\n{live}\n")).unwrap();
    path
}

/// Domains of this test run only.
fn domain(test: &str, side: &str) -> String {
    format!("bt{}{test}{side}", std::process::id())
}

/// The test's processes, each in its iceoryx2 domain, standard error watched.
struct Process;

impl Process {
    fn start(exe: &Path, args: &[&str], dir: &Path, domain: &str) -> Watched {
        let mut command = Command::new(exe);
        command
            .args(args)
            .current_dir(dir)
            .env("MAGTRACK_IPC_DOMAIN", domain)
            .stdout(Stdio::null());
        let name = format!(
            "{} {} ({domain})",
            exe.file_name().unwrap().to_string_lossy(),
            args.first().unwrap_or(&"")
        );
        Watched::spawn(command, name, PATIENCE)
    }

    fn magtrack(args: &[&str], dir: &Path, domain: &str) -> Watched {
        Process::start(&magtrack_exe(), args, dir, domain)
    }

    fn bridge(config: &Path, link: &[&str], dir: &Path, domain: &str) -> Watched {
        let mut args = vec!["--config", config.to_str().unwrap(), "--clock-every", "1"];
        args.extend_from_slice(link);
        Process::start(&bridge_exe(), &args, dir, domain)
    }
}

/// The lines of a CSV sink so far, header included, a partly written last line left out.
fn lines_in(path: &Path) -> Vec<String> {
    complete_text(path).lines().map(str::to_string).collect()
}

fn wait_for_lines(path: &Path, count: usize) -> Vec<String> {
    wait_for_items(path, count, PATIENCE, lines_in)
}

/// A number in the bridge's closing summary, by the words that follow it.
fn counted(log: &str, words: &str) -> u64 {
    let line = log
        .lines()
        .rev()
        .find(|l| l.contains(" in ") && l.contains("duplicates dropped"))
        .unwrap_or_else(|| panic!("no summary in:\n{log}"));
    let at = line
        .find(words)
        .unwrap_or_else(|| panic!("{words:?} not in {line}"));
    line[..at]
        .trim_end()
        .rsplit(|c: char| !c.is_ascii_digit())
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

fn samples_missing(tracker_log: &str, sensor: &str) -> u64 {
    let line = tracker_log
        .lines()
        .find(|l| l.trim_start().starts_with(&format!("{sensor}: ")) && l.contains("missing by"))
        .unwrap_or_else(|| panic!("no summary of {sensor} in:\n{tracker_log}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn a_replay_in_domain_a_is_tracked_in_domain_b_bit_identical_to_domain_a() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (a, b) = (domain("id", "a"), domain("id", "b"));
    let name = format!("bridge-identical-{}", std::process::id());
    // A slot waits for both sensors however late one is. The latency budget and the sensor
    // timeout run on the host clock live and on the samples' own clock offline; a recorder or
    // replay that falls behind on a busy machine stretches or squeezes the one and not the
    // other, so with the defaults a frame could close with one sensor in one run and two in
    // the other.
    let patient = "latency = \"5 s\"\nsensor_timeout = \"5 s\"";
    let config = rig(d, &name, patient);
    let c = config.to_str().unwrap();

    // A recording in domain A, from the simulated drivers in real time.
    let left = Process::magtrack(&["sensor", "--config", c, "--id", "left"], d, &a);
    let right = Process::magtrack(&["sensor", "--config", c, "--id", "right"], d, &a);
    left.wait_for("connected");
    right.wait_for("connected");
    let recorder = Process::magtrack(
        &[
            "record",
            "--config",
            c,
            "--out",
            "run.mtrec",
            "--seconds",
            "2",
        ],
        d,
        &a,
    );
    let (_, log) = recorder.wait_exit();
    left.terminate();
    right.terminate();
    assert!(log.contains("samples into run.mtrec"), "{log}");

    // The bridges: both ways for both topics (their defaults), so that a loop would show.
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let bridge_b = Process::bridge(&config, &["--listen", &endpoint], d, &b);
    bridge_b.wait_for("receiving samples and poses");
    let bridge_a = Process::bridge(&config, &["--connect", &endpoint], d, &a);
    bridge_a.wait_for_all(&["link to bridge", "up"]);
    bridge_b.wait_for_all(&["link to bridge", "up"]);

    // One tracker in each domain, the same rig and sink.
    let with_sink = |file: &str| {
        rig(
            d,
            &name,
            &format!("{patient}\nsinks = [{{ type = \"csv\", path = \"{file}\" }}]"),
        )
    };
    let local_config = with_sink("local.csv");
    let remote_config = with_sink("remote-.csv");
    let local = Process::magtrack(
        &["tracker", "--config", local_config.to_str().unwrap()],
        d,
        &a,
    );
    let remote = Process::magtrack(
        &["tracker", "--config", remote_config.to_str().unwrap()],
        d,
        &b,
    );
    local.wait_for("listening on");
    remote.wait_for("listening on");

    let replay = Process::magtrack(&["replay", "run.mtrec"], d, &a);
    let (_, replay_log) = replay.wait_exit();
    assert!(replay_log.contains("replay"), "{replay_log}");

    // The offline run of the same recording: what one domain gives (the live tests show a
    // tracker in one domain gives it too, less the last frame it keeps open).
    let offline = Command::new(magtrack_exe())
        .args(["track", "--samples", "run.mtrec", "--out", "offline.csv"])
        .current_dir(d)
        .output()
        .unwrap();
    assert!(
        offline.status.success(),
        "{}",
        String::from_utf8_lossy(&offline.stderr)
    );
    let offline = lines_in(&d.join("offline.csv"));
    assert!(offline.len() > 150, "{} poses offline", offline.len());
    let local_lines = wait_for_lines(&d.join("local.csv"), offline.len() - 1);
    let remote_lines = wait_for_lines(&d.join("remote-.csv"), offline.len() - 1);
    let (_, local_log) = local.terminate();
    let (_, remote_log) = remote.terminate();
    let (_, log_a) = bridge_a.terminate();
    let (_, log_b) = bridge_b.terminate();

    assert_eq!(
        remote_lines.len(),
        local_lines.len(),
        "tracker B:\n{remote_log}\ntracker A:\n{local_log}"
    );
    for (i, (r, l)) in remote_lines.iter().zip(&local_lines).enumerate() {
        assert_eq!(r, l, "pose {i}: domain B vs domain A");
        assert_eq!(r, &offline[i], "pose {i}: domain B vs offline");
    }
    // One pose per frame time across the two bridges (the rig has one magnet): no frame split
    // into several by the order samples arrived in (before frames were time slots, 2303 poses
    // came out for 959 frame times this way).
    let mut times: Vec<&str> = remote_lines
        .iter()
        .skip(1)
        .map(|line| line.split(',').next().unwrap())
        .collect();
    let poses = times.len();
    times.sort_unstable();
    times.dedup();
    assert_eq!(times.len(), poses, "poses in domain B sharing a frame time");
    // Every sample crossed once, none came back, nothing was lost.
    let samples: u64 = log
        .lines()
        .find_map(|l| l.split_once(" samples into run.mtrec"))
        .and_then(|(head, _)| head.rsplit(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("{log}"));
    assert_eq!(counted(&log_a, "samples and"), samples, "{log_a}");
    assert_eq!(
        counted(&log_b, "samples and"),
        0,
        "B sent no samples back: {log_b}"
    );
    assert_eq!(counted(&log_a, "missing by sequence"), 0, "{log_a}");
    assert_eq!(counted(&log_b, "missing by sequence"), 0, "{log_b}");
    assert_eq!(counted(&log_b, "duplicates dropped"), 0, "{log_b}");
    assert!(
        log_a.contains("clock: bridge"),
        "the clock offset is reported: {log_a}"
    );
    assert_eq!(samples_missing(&remote_log, "left"), 0, "{remote_log}");
}

#[test]
fn a_bridge_killed_mid_stream_is_reported_and_recovers_without_duplicates() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (a, b) = (domain("kill", "a"), domain("kill", "b"));
    let name = format!("bridge-restart-{}", std::process::id());
    let config = rig(
        d,
        &name,
        "sensor_timeout = \"0.3 s\"\nsinks = [{ type = \"csv\", path = \"poses.csv\" }]",
    );
    let c = config.to_str().unwrap();
    let csv = d.join("poses.csv");

    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let bridge_b = Process::bridge(
        &config,
        &[
            "--listen",
            &endpoint,
            "--send",
            "poses",
            "--receive",
            "samples",
        ],
        d,
        &b,
    );
    bridge_b.wait_for("receiving samples");
    let tracker = Process::magtrack(&["tracker", "--config", c], d, &b);
    tracker.wait_for("listening on");
    let left = Process::magtrack(&["sensor", "--config", c, "--id", "left"], d, &a);
    let right = Process::magtrack(&["sensor", "--config", c, "--id", "right"], d, &a);
    let a_link = [
        "--connect",
        endpoint.as_str(),
        "--send",
        "samples",
        "--receive",
        "poses",
    ];
    let bridge_a = Process::bridge(&config, &a_link, d, &a);
    tracker.wait_for("sensor left joined");
    tracker.wait_for("sensor right joined");
    let before = wait_for_lines(&csv, 100).len();

    bridge_a.kill();
    bridge_b.wait_for_all(&["link to bridge", "lost"]);
    tracker.wait_for("sensor left lost");
    tracker.wait_for("sensor right lost");
    let during = lines_in(&csv).len();
    assert!(during >= before);

    let bridge_a = Process::bridge(&config, &a_link, d, &a);
    tracker.wait_for("sensor left rejoined");
    tracker.wait_for("sensor right rejoined");
    bridge_b.wait_for_all(&["sensor 0 from bridge", "missing (sequence"]);
    bridge_b.wait_for_all(&["sensor 1 from bridge", "missing (sequence"]);
    wait_for_lines(&csv, during + 100);

    // Now the listening end dies and comes back on its port: bridge A, still running, connects
    // again by itself (Zenoh retries its `connect` endpoint).
    let (_, log_b) = bridge_b.terminate();
    let b_link = [
        "--listen",
        endpoint.as_str(),
        "--send",
        "poses",
        "--receive",
        "samples",
    ];
    let bridge_b2 = Process::bridge(&config, &b_link, d, &b);
    bridge_b2.wait_for_all(&["link to bridge", "up"]);
    let resumed = lines_in(&csv).len();
    wait_for_lines(&csv, resumed + 100);

    let (_, log_a) = bridge_a.terminate();
    let (_, tracker_log) = tracker.terminate();
    left.terminate();
    right.terminate();
    let (_, log_b2) = bridge_b2.terminate();
    assert!(log_a.matches("link to bridge").count() >= 3, "{log_a}");
    assert_eq!(counted(&log_b2, "duplicates dropped"), 0, "{log_b2}");

    // The gap is the sensors' own sequence numbers, seen the same by bridge and tracker; the
    // drivers kept running, so nothing reads as a restart (which a repeated or older sequence
    // number would).
    let missing = counted(&log_b, "missing by sequence");
    assert!(missing > 0, "{log_b}");
    // The tracker's first gap of each sensor is the one bridge B saw (the second outage, with
    // bridge B itself restarted, only the tracker can count).
    for sensor in ["left", "right"] {
        let first = |log: &str, what: &str| -> String {
            let line = log
                .lines()
                .find(|l| l.contains(what) && l.contains("missing (sequence"))
                .unwrap_or_else(|| panic!("no gap of {what} in:\n{log}"));
            line[line.find("(sequence").unwrap()..]
                .split(')')
                .next()
                .unwrap()
                .to_string()
        };
        let index = if sensor == "left" {
            "sensor 0 "
        } else {
            "sensor 1 "
        };
        assert_eq!(
            first(&tracker_log, &format!("sensor {sensor}:")),
            first(&log_b, index),
            "tracker:\n{tracker_log}\nbridge B:\n{log_b}"
        );
    }
    assert!(
        samples_missing(&tracker_log, "left") + samples_missing(&tracker_log, "right") > missing,
        "two outages: {tracker_log}"
    );
    assert!(!tracker_log.contains("driver restarted"), "{tracker_log}");
    assert_eq!(counted(&log_b, "duplicates dropped"), 0, "{log_b}");
    assert!(counted(&log_a, "samples and") > 0, "{log_a}");
    // Poses resumed after the outage, in sample time.
    let last: f64 = lines_in(&csv)
        .last()
        .and_then(|l| l.split(',').next().map(str::to_string))
        .unwrap()
        .parse()
        .unwrap();
    let at_outage: f64 = lines_in(&csv)[during - 1]
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(last > at_outage, "{last} after {at_outage}");
}
