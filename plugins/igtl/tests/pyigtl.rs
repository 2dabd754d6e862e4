//! Interoperability with pyigtl (PyPI, an independent OpenIGTLink implementation): its client
//! connects to the server, and the matrices it decodes must be the poses sent. The interpreter is
//! MAGTRACK_PYTHON or the workspace's .venv (tests/setup.sh installs pyigtl there); without one
//! that has pyigtl the test says SKIPPED and passes, except under CI (CI set), where it fails.

use magtrack_igtl::TransformServer;
use std::io::{BufRead, BufReader, Read};
use std::net::{Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python_with_pyigtl() -> Option<String> {
    let candidates = std::env::var("MAGTRACK_PYTHON")
        .into_iter()
        .chain([workspace_root()
            .join(".venv/bin/python")
            .to_string_lossy()
            .into_owned()]);
    for python in candidates {
        let ok = Command::new(&python)
            .args(["-c", "import pyigtl"])
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return Some(python);
        }
    }
    None
}

/// Kills the child if the test fails before it exits.
struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// What the client wrote on stderr so far (for a failure message), without waiting for more
/// than it has: only called once it exited or is about to be killed.
fn stderr_of(child: &mut KillOnDrop) -> String {
    if child.0.try_wait().ok().flatten().is_none() {
        let _ = child.0.kill();
    }
    let mut stderr = String::new();
    if let Some(mut pipe) = child.0.stderr.take() {
        let _ = pipe.read_to_string(&mut stderr);
    }
    stderr
}

/// The client's exit status, once it exits by itself (bounded by PATIENCE).
fn wait_with_patience(child: &mut KillOnDrop) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.0.try_wait().unwrap() {
            return status;
        }
        assert!(
            start.elapsed() < PATIENCE,
            "pyigtl client did not exit after its last message: {}",
            stderr_of(child)
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Rotation about the unit axis `u` by `angle` (Rodrigues), row-major.
fn rotation(u: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let n = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let [x, y, z] = u.map(|c| c / n);
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

const BASE_S: u64 = 1_700_000_000;
const STEP_NS: u64 = 1_000_000; // message i has timestamp BASE_S + i ms

/// The pose message `i` carries: each of the four in turn.
fn pose_of(i: u64) -> usize {
    (i % 4) as usize
}

/// Generous bound for any one step on a slow, busy machine; reaching it is a failure.
const PATIENCE: Duration = Duration::from_secs(60);

#[test]
fn pyigtl_receives_the_poses_sent() {
    let Some(python) = python_with_pyigtl() else {
        let message = "no Python with pyigtl (set MAGTRACK_PYTHON or run tests/setup.sh)";
        assert!(std::env::var("CI").is_err(), "{message}");
        eprintln!("SKIPPED: {message}");
        return;
    };
    let device = "MagnetToTracker";
    let server = TransformServer::bind(SocketAddr::from((Ipv4Addr::LOCALHOST, 0)), device).unwrap();
    // Distinct poses: a rotation with nine different entries (a transposed matrix would show),
    // the identity, and two more; positions in metres with millimetre values exact in f32.
    let poses: [([f64; 3], [[f64; 3]; 3]); 4] = [
        ([0.0125, -0.25, 0.3], rotation([1.0, 2.0, 3.0], 0.7)),
        ([-0.1, 0.05, 0.2], magtrack_igtl::IDENTITY),
        (
            [0.0, 0.0, 0.0],
            rotation([0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2),
        ),
        ([0.150, 0.150, 0.350], rotation([-1.0, 0.5, 0.25], -2.0)),
    ];
    let count: u64 = 20;
    let child = Command::new(&python)
        .arg(workspace_root().join("tests/reference/igtl_client.py"))
        .args(["--host", "127.0.0.1", "--port"])
        .arg(server.local_addr().port().to_string())
        .args([
            "--device",
            device,
            "--count",
            &count.to_string(),
            "--timeout",
            &PATIENCE.as_secs().to_string(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = KillOnDrop(child);
    let stdout = BufReader::new(child.0.stdout.take().unwrap());
    let (line_tx, lines_rx) = mpsc::channel();
    let reader = std::thread::spawn(move || {
        for line in stdout.lines() {
            if line_tx.send(line.unwrap()).is_err() {
                break;
            }
        }
    });

    // Lockstep: a message is sent only once the client is connected, and the next only once the
    // client has printed the last. pyigtl keeps the latest message per device, so nothing it
    // decodes is skipped or merged, and once the last line is in no traffic is left: the
    // client's stop(), which waits for its socket read to time out, then returns at once.
    let start = Instant::now();
    while server.stats().clients == 0 {
        assert!(
            start.elapsed() < PATIENCE,
            "pyigtl client never connected: {}",
            stderr_of(&mut child)
        );
        if let Some(status) = child.0.try_wait().unwrap() {
            panic!(
                "pyigtl client exited early: {status}\n{}",
                stderr_of(&mut child)
            );
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut lines = Vec::new();
    for i in 0..count {
        let (position, rotation) = poses[pose_of(i)];
        server.send(position, rotation, BASE_S * 1_000_000_000 + i * STEP_NS);
        match lines_rx.recv_timeout(PATIENCE) {
            Ok(line) => lines.push(line),
            Err(e) => panic!(
                "no line from pyigtl for message {i} ({e}): {}",
                stderr_of(&mut child)
            ),
        }
    }
    let status = wait_with_patience(&mut child);
    reader.join().unwrap();
    assert!(
        status.success(),
        "pyigtl client failed: {status}\n{}",
        stderr_of(&mut child)
    );
    assert!(
        lines_rx.try_recv().is_err(),
        "pyigtl printed more lines than messages sent"
    );

    let mut seen = [false; 4];
    for (i, line) in lines.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["device_name"], device);
        assert_eq!(v["message_type"], "TRANSFORM");
        assert_eq!(v["header_version"], 1);
        // Which pose: from the timestamp, which pyigtl decodes as seconds since 1970.
        let t = v["timestamp"].as_f64().unwrap() - BASE_S as f64;
        let index = (t * 1e9 / STEP_NS as f64).round();
        assert_eq!(index, i as f64, "line {i} is not message {i}: {line}");
        assert!(
            (t - index * STEP_NS as f64 * 1e-9).abs() < 1e-6,
            "timestamp {t} is not pose {index}'s"
        );
        let (position, rotation) = poses[pose_of(index as u64)];
        seen[pose_of(index as u64)] = true;
        let m: Vec<Vec<f64>> = serde_json::from_value(v["matrix"].clone()).unwrap();
        assert_eq!(m.len(), 4);
        for row in 0..3 {
            for col in 0..3 {
                assert!(
                    (m[row][col] - rotation[row][col]).abs() < 1e-6,
                    "R{}{}: {} != {} in {line}",
                    row + 1,
                    col + 1,
                    m[row][col],
                    rotation[row][col]
                );
            }
            let mm = position[row] * 1000.0;
            assert!(
                (m[row][3] - mm).abs() < 1e-4,
                "T{row}: {} mm != {mm} mm in {line}",
                m[row][3]
            );
        }
        assert_eq!(m[3], [0.0, 0.0, 0.0, 1.0]);
    }
    assert_eq!(seen, [true; 4]);
    eprintln!(
        "pyigtl decoded all {count} messages sent; {:?}",
        server.stats()
    );
}
