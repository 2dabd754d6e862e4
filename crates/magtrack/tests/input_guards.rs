//! Bad input that used to lose data, panic, hang or pass as good: each is refused with the file,
//! the key or flag and the value named, exit status 2, and nothing already on disk is touched.

mod common;

use common::{configs, edited, expect_input_error, magtrack, text};
use magtrack_live::recording::RecordingWriter;
use std::path::Path;

/// A samples CSV of the two-sensor rig: `frames` frames of both sensors, 8 ms apart.
fn samples_csv(path: &Path, frames: usize) {
    let mut text = String::from("t,sensor,bx,by,bz\n");
    for k in 0..frames {
        for id in ["left", "right"] {
            text.push_str(&format!("{},{id},1e-6,2e-6,-3e-5\n", k as f64 * 0.008));
        }
    }
    std::fs::write(path, text).unwrap();
}

/// A recording of the two-sensor rig's exact readings of a still magnet, `frames` frames 8 ms
/// apart, with `rig_text` embedded.
fn recording(path: &Path, rig_text: &str, frames: u64) {
    magtrack::plugins::link();
    let rig = magtrack_core::Rig::parse(rig_text, path).unwrap();
    let magnet = &rig.magnets[0];
    let truth = magtrack_core::MagnetState {
        position: nalgebra::Vector3::new(0.01, -0.02, 0.15),
        moment: magnet.direction * magnet.strength,
    };
    let mut writer = RecordingWriter::create(path, rig_text).unwrap();
    for k in 0..frames {
        for (index, sensor) in rig.sensors.iter().enumerate() {
            let field = sensor
                .pose
                .to_sensor(&magnet.model.field(&truth, &sensor.pose.position));
            writer
                .write(&magtrack_payload::SamplePayload {
                    sensor: index as u32,
                    reserved: 0,
                    sequence: k,
                    t_ns: 1_797_000_000_000_000_000 + k * 8_000_000,
                    field: field.into(),
                })
                .unwrap();
        }
    }
    writer.finish().unwrap();
}

fn two_sensors() -> String {
    std::fs::read_to_string(configs().join("seed-two-sensors.toml")).unwrap()
}

#[test]
fn an_output_that_is_an_input_is_refused_and_the_input_kept() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    samples_csv(&d.join("s.csv"), 200);
    let before = std::fs::read(d.join("s.csv")).unwrap();
    let two = configs().join("seed-two-sensors.toml");
    let two = two.to_str().unwrap();
    for args in [
        vec![
            "track",
            "--config",
            two,
            "--samples",
            "s.csv",
            "--out",
            "s.csv",
        ],
        // Another spelling of the same file.
        vec![
            "track",
            "--config",
            two,
            "--samples",
            "s.csv",
            "--out",
            "./s.csv",
        ],
        vec![
            "calibrate",
            "sensor",
            "--samples",
            "s.csv",
            "--field-magnitude",
            "0.5 G",
            "--out",
            "s.csv",
        ],
        vec![
            "calibrate",
            "background",
            "--config",
            two,
            "--samples",
            "s.csv",
            "--out",
            "s.csv",
        ],
        vec!["field", "--points", "s.csv", "--out", "s.csv"],
    ] {
        expect_input_error(&args, d, &["--out", "s.csv", "is the input --"]);
        assert_eq!(std::fs::read(d.join("s.csv")).unwrap(), before, "{args:?}");
    }

    recording(&d.join("r.mtrec"), &two_sensors(), 10);
    let recorded = std::fs::read(d.join("r.mtrec")).unwrap();
    expect_input_error(
        &["track", "--samples", "r.mtrec", "--out", "r.mtrec"],
        d,
        &["r.mtrec", "is the input --samples"],
    );
    // A recording is replaced only when told to.
    expect_input_error(
        &[
            "record",
            "--config",
            two,
            "--out",
            "r.mtrec",
            "--seconds",
            "1",
        ],
        d,
        &["r.mtrec", "already exists", "--force"],
    );
    assert_eq!(std::fs::read(d.join("r.mtrec")).unwrap(), recorded);
}

#[test]
fn durations_are_finite_positive_and_at_most_a_year() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for args in [
        ["run", "--seconds", "inf"],
        ["run", "--seconds", "1e300"],
        ["monitor", "--seconds", "1e30"],
        ["run", "--seconds=-1", ""],
        ["monitor", "--seconds", "NaN"],
    ] {
        let args: Vec<&str> = args.into_iter().filter(|a| !a.is_empty()).collect();
        let value = args[1..]
            .iter()
            .map(|a| a.trim_start_matches("--seconds="))
            .find(|a| !a.starts_with("--"))
            .unwrap();
        let out = magtrack(&args, d);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(
            stderr.contains("--seconds") && stderr.contains(value),
            "{args:?}: {stderr}"
        );
    }
    expect_input_error(
        &[
            "calibrate",
            "background",
            "--samples",
            "absent.csv",
            "--window=-1s",
            "--out",
            "bg.toml",
        ],
        d,
        &["window", "\"-1s\"", "must be positive"],
    );
}

#[test]
fn simulate_refuses_more_trials_than_memory_holds() {
    let dir = tempfile::tempdir().unwrap();
    expect_input_error(
        &["simulate", "--trials", "4000000000", "--out", "o"],
        dir.path(),
        &["--trials", "4000000000", "at most 5000000 poses"],
    );
    assert!(!dir.path().join("o").exists(), "refused before any output");
}

#[test]
fn absurd_geometry_is_refused_and_metres_for_millimetres_warned() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let far = edited(
        d,
        "far.toml",
        "position = [\"-2 cm\", \"0 cm\", \"0 cm\"]",
        "position = [1e300, 0, 0]",
    );
    expect_input_error(
        &["simulate", "--config", &far, "--trials", "1", "--out", "o"],
        d,
        &["far.toml", "sensors[0].position", "1e300", "1000 m"],
    );
    let volume = edited(
        d,
        "volume.toml",
        "max = [\"15 cm\", \"15 cm\", \"35 cm\"]",
        "max = [\"15 cm\", \"15 cm\", 1e300]",
    );
    expect_input_error(
        &["rig", "--config", &volume],
        d,
        &["volume.toml", "tracking.volume.max", "1e300"],
    );

    // Sensors at +-20 m: millimetres written as metres.
    let metres = two_sensors()
        .replace("[\"-2 cm\", \"0 cm\", \"0 cm\"]", "[-20, 0, 0]")
        .replace("[\"2 cm\", \"0 cm\", \"0 cm\"]", "[20, 0, 0]");
    std::fs::write(d.join("metres.toml"), metres).unwrap();
    let out = magtrack(&["rig", "--config", "metres.toml"], d);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    for id in ["sensor left", "sensor right"] {
        assert!(
            stderr
                .lines()
                .any(|l| l.contains("warning") && l.contains(id) && l.contains("metres")),
            "{id}: {stderr}"
        );
    }
    // The tree's rigs are not warned about.
    let out = magtrack(
        &[
            "rig",
            "--config",
            configs().join("seed-two-sensors.toml").to_str().unwrap(),
        ],
        d,
    );
    assert!(
        !text(&out.stderr).contains("metres"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn a_zero_sensor_timeout_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("timeout.toml"),
        two_sensors() + "\n[live]\nsensor_timeout = \"0 s\"\n",
    )
    .unwrap();
    expect_input_error(
        &["rig", "--config", "timeout.toml"],
        d,
        &["timeout.toml", "live.sensor_timeout", "0 s", "positive"],
    );
}

#[test]
fn a_restart_policy_that_cannot_work_is_refused_by_key() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (restart, needles) in [
        (
            "{ initial = \"0 s\" }",
            &["live.restart.initial", "0 s", "positive"][..],
        ),
        (
            "{ initial = \"2 s\", max = \"1 s\" }",
            &["live.restart.max", "1 s", "at least live.restart.initial"],
        ),
        ("{ attempt = 3 }", &["attempt", "attempts"]),
    ] {
        std::fs::write(
            d.join("restart.toml"),
            two_sensors() + &format!("\n[live]\nrestart = {restart}\n"),
        )
        .unwrap();
        let mut needles = needles.to_vec();
        needles.push("restart.toml");
        expect_input_error(&["rig", "--config", "restart.toml"], d, &needles);
    }
}

#[test]
fn design_refuses_an_absurd_calibration_residual() {
    let dir = tempfile::tempdir().unwrap();
    expect_input_error(
        &["design", "--mount-position-sigma", "1e300m", "--out", "o"],
        dir.path(),
        &["--mount-position-sigma", "1e300m", "at most 1 m"],
    );
}

#[test]
fn recordings_that_cannot_be_read_or_belong_to_another_rig_are_refused() {
    use magtrack_live::recording::{MAGIC, MAX_RIG_TEXT};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A length field over the cap: refused, not read as samples.
    let mut bytes = MAGIC.to_vec();
    bytes.extend((MAX_RIG_TEXT as u64 + 1).to_le_bytes());
    bytes.extend(vec![0u8; 48 * 100]);
    std::fs::write(d.join("long.mtrec"), &bytes).unwrap();
    for verb in [
        vec!["track", "--samples", "long.mtrec"],
        vec!["replay", "long.mtrec"],
    ] {
        expect_input_error(&verb, d, &["long.mtrec", "16777217 bytes", "over the"]);
    }
    // Another version's header: a recording, not a CSV.
    bytes[..8].copy_from_slice(b"MTREC02\n");
    std::fs::write(d.join("v2.mtrec"), &bytes).unwrap();
    expect_input_error(
        &["track", "--samples", "v2.mtrec"],
        d,
        &["v2.mtrec", "MTREC02", "expected"],
    );

    // Tracked with a rig whose sensors are not the recorded ones.
    recording(&d.join("r.mtrec"), &two_sensors(), 10);
    let renamed = edited(d, "renamed.toml", "id = \"left\"", "id = \"links\"");
    expect_input_error(
        &["track", "--config", &renamed, "--samples", "r.mtrec"],
        d,
        &[
            "renamed.toml",
            "sensors",
            "[links, right]",
            "[left, right]",
            "r.mtrec",
        ],
    );
}

#[test]
fn a_recording_is_summarised_on_its_recorded_time_with_shortest_decimals() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    recording(&d.join("r.mtrec"), &two_sensors(), 40);
    let out = magtrack(&["track", "--samples", "r.mtrec", "--out", "poses.csv"], d);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // 80 samples over 39 x 8 ms = 0.312 s.
    assert!(
        stderr.contains("80 samples (256.4/s)") && stderr.contains(", 0.3 s"),
        "{stderr}"
    );
    // The command's own name on the shared pipeline's lines.
    assert!(
        stderr.contains("magtrack track: sensor") && !stderr.contains("magtrack tracker:"),
        "{stderr}"
    );
    let mut reader = csv::Reader::from_path(d.join("poses.csv")).unwrap();
    let header = reader.headers().unwrap().clone();
    let mut rows = 0;
    for row in reader.records() {
        let row = row.unwrap();
        for (column, value) in header.iter().zip(&row) {
            if column == "magnet" || column == "status" {
                continue;
            }
            // Plain decimals; an exponent only for magnitudes below 1e-4 (small sigmas, a cost of exact data).
            let number = value.parse::<f64>();
            assert!(
                value.is_empty()
                    || number
                        .as_ref()
                        .is_ok_and(|v| !value.contains('e') || v.abs() < 1e-4),
                "column {column}: {value:?} in {row:?}"
            );
        }
        rows += 1;
    }
    assert!(rows >= 39, "{rows} poses");
}

/// Readings of one sensor turned through many orientations in a uniform field of `tesla`.
fn rotation_csv(path: &Path, tesla: f64) {
    let mut text = String::from("t,sensor,bx,by,bz\n");
    let n = 300;
    for k in 0..n {
        // A Fibonacci sphere: directions spread evenly.
        let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
        let phi = k as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let r = (1.0 - z * z).sqrt();
        let b = [r * phi.cos(), r * phi.sin(), z].map(|v| v * tesla);
        text.push_str(&format!(
            "{},s,{},{},{}\n",
            k as f64 * 0.01,
            b[0],
            b[1],
            b[2]
        ));
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn a_field_magnitude_in_the_wrong_unit_is_refused_with_what_was_meant() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    rotation_csv(&d.join("rotation.csv"), 55e-6);
    let calibrate = |magnitude: &str, force: bool| {
        let mut args = vec![
            "calibrate",
            "sensor",
            "--samples",
            "rotation.csv",
            "--field-magnitude",
            magnitude,
            "--out",
            "sensor.toml",
        ];
        if force {
            args.push("--force");
        }
        args.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let args = calibrate("0.55", false);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    expect_input_error(
        &args,
        d,
        &[
            "--field-magnitude",
            "\"0.55\"",
            "20 to 70 uT",
            "did you mean \"0.55 G\"?",
        ],
    );
    // Forced, the fit's gains of about 1e4 give it away.
    let args = calibrate("0.55", true);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    expect_input_error(&args, d, &["rotation.csv", "sensor \"s\"", "far from 1"]);
    assert!(!d.join("sensor.toml").exists(), "nothing written");
    let args = calibrate("0.55 G", false);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = magtrack(&args, d);
    assert!(out.status.success(), "{}", text(&out.stderr));
}
