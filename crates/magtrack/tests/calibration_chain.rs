//! Calibration stages compose in order: each learns from the readings as the stages before it
//! leave them, and a stored calibration is used only after the stages it was learned after.

mod common;

use common::{calibrate_rig, configs, json_file, magtrack, ok, text, INJECTED_DRIVER};
use std::path::Path;

fn total(dir: &Path, out: &str) -> serde_json::Value {
    json_file(&dir.join(out).join("summary.json"))["total"].clone()
}

/// The seed's two-sensor rig with 1 mG white noise (so the bound is a Cramér-Rao bound), 3
/// trials: 9000 poses hold an RMS to about 1 %, ample for a 1.2x test, and the uncalibrated
/// tracker beside the calibrated one, refused on every frame, searches the workspace each time.
fn noisy_two_sensors() -> String {
    let text = std::fs::read_to_string(configs().join("seed-two-sensors.toml"))
        .unwrap()
        .replace("white = \"0 mG\"", "white = \"1 mG\"")
        .replacen("trials = 10", "trials = 3", 1);
    assert!(text.contains("trials = 3"));
    text
}

/// Hard iron (20 mG bias), soft iron (1-2 % scale, cross-axis gains), mount errors, and the
/// Earth's field (0.50 G, rig frame) on every reading. The whole chain, ellipsoid then
/// background (a window at the start of each stream, as the seed study captures it) then rig,
/// must bring tracking to within 1.2x of the bound of the same rig without any of these errors.
#[test]
fn ellipsoid_background_and_rig_stages_reach_the_error_free_bound() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let clean = noisy_two_sensors();
    std::fs::write(d.join("clean.toml"), &clean).unwrap();
    let injected = clean
        .replace("driver = { type = \"simulated\" }", INJECTED_DRIVER)
        .replace(
            "[simulation]\n",
            "[simulation]\nbackground_field = [\"0.15 G\", \"-0.05 G\", \"-0.475 G\"]\n",
        );
    assert!(injected.contains("background_field") && injected.contains("non_orthogonality"));
    std::fs::write(d.join("injected.toml"), &injected).unwrap();
    let magnitude = (0.15f64.powi(2) + 0.05f64.powi(2) + 0.475f64.powi(2)).sqrt();

    ok(&["simulate", "--config", "clean.toml", "--out", "clean"], d);
    ok(
        &[
            "simulate",
            "--config",
            "injected.toml",
            "--out",
            "raw",
            "--emit-calibration-data",
            "data",
        ],
        d,
    );
    ok(
        &[
            "calibrate",
            "sensor",
            "--samples",
            "data/rotation.csv",
            "--field-magnitude",
            &format!("{magnitude} G"),
            "--out",
            "sensor.toml",
        ],
        d,
    );
    let ellipsoid = "\n[[calibration]]\ntype = \"ellipsoid\"\nfile = \"sensor.toml\"\n";
    let background = "\n[[calibration]]\ntype = \"background\"\nwindow = \"10 s\"\n";
    std::fs::write(
        d.join("with-sensor.toml"),
        format!("{injected}{ellipsoid}{background}"),
    )
    .unwrap();
    calibrate_rig(d, "with-sensor.toml", "rig.toml");
    let rig = "\n[[calibration]]\ntype = \"rig\"\nfile = \"rig.toml\"\n";
    std::fs::write(
        d.join("calibrated.toml"),
        format!("{injected}{ellipsoid}{background}{rig}"),
    )
    .unwrap();
    ok(
        &["simulate", "--config", "calibrated.toml", "--out", "after"],
        d,
    );
    // The rig calibration was learned after the ellipsoid and the background: without them
    // before it, it is refused.
    std::fs::write(d.join("rig-only.toml"), format!("{injected}{rig}")).unwrap();
    let out = magtrack(&["rig", "--config", "rig-only.toml"], d);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("learned after the stages [ellipsoid, background] but here follows []"),
        "{stderr}"
    );

    let bound = total(d, "clean")["crlb"].as_f64().unwrap();
    let after = total(d, "after");
    let (rms, uncalibrated) = (
        after["rms_error"].as_f64().unwrap(),
        after["rms_error_uncalibrated"].as_f64().unwrap(),
    );
    eprintln!(
        "error-free bound {bound:e} m, calibrated {rms:e} m, uncalibrated {uncalibrated:e} m"
    );
    assert!(
        rms < 1.2 * bound,
        "calibrated RMS {rms} m vs the error-free rig's bound {bound} m"
    );
    assert!(
        uncalibrated > 10.0 * rms,
        "the injected errors matter: uncalibrated {uncalibrated} m"
    );
}

/// An ellipsoid correction written by hand: bias b, matrix A (corrected = A (raw - b)).
const ELLIPSOID: &str = r#"
[[sensors]]
id = "left"
bias = [2e-6, -1e-6, 5e-7]
matrix = [[0.98, 0.01, 0.0], [0.0, 1.02, -0.01], [0.0, 0.0, 1.01]]
expected_magnitude = 5e-5
residual_before = 0.0
residual_after = 0.0
condition = 1.0
samples = 1000

[[sensors]]
id = "right"
bias = [0.0, 0.0, 0.0]
matrix = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
expected_magnitude = 5e-5
residual_before = 0.0
residual_after = 0.0
condition = 1.0
samples = 1000
"#;

/// `calibrate background` averages what the stages before it produce, says so in its file, and a
/// rig that lists the stored background elsewhere in the chain is refused.
#[test]
fn a_stored_background_is_learned_and_used_after_the_same_stages() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("sensor.toml"), ELLIPSOID).unwrap();
    let base = noisy_two_sensors();
    let ellipsoid = "\n[[calibration]]\ntype = \"ellipsoid\"\nfile = \"sensor.toml\"\n";
    let stored = "\n[[calibration]]\ntype = \"background\"\nfile = \"bg.toml\"\n";
    std::fs::write(d.join("sensor-only.toml"), format!("{base}{ellipsoid}")).unwrap();

    // Raw samples of a constant field F (corrected domain) on the left sensor: raw = A^-1 F + b.
    let a = nalgebra::Matrix3::new(0.98, 0.01, 0.0, 0.0, 1.02, -0.01, 0.0, 0.0, 1.01);
    let b = nalgebra::Vector3::new(2e-6, -1e-6, 5e-7);
    let f = nalgebra::Vector3::new(1.5e-5, -0.4e-5, -4.8e-5);
    let raw = a.try_inverse().unwrap() * f + b;
    let mut csv = String::from("t,sensor,bx,by,bz\n");
    for i in 0..200 {
        let t = i as f64 * 0.008;
        csv += &format!("{t},left,{:e},{:e},{:e}\n", raw.x, raw.y, raw.z);
        csv += &format!("{t},right,{:e},{:e},{:e}\n", f.x, f.y, f.z);
    }
    std::fs::write(d.join("still.csv"), csv).unwrap();
    let said = ok(
        &[
            "calibrate",
            "background",
            "--config",
            "sensor-only.toml",
            "--samples",
            "still.csv",
            "--out",
            "bg.toml",
        ],
        d,
    );
    assert!(said.contains("applying calibration"), "{said}");
    let file: toml::Value =
        toml::from_str(&std::fs::read_to_string(d.join("bg.toml")).unwrap()).unwrap();
    assert_eq!(
        file["learned_after"].as_array().unwrap(),
        &vec![toml::Value::from("ellipsoid")]
    );
    let left: Vec<f64> = file["sensors"][0]["field"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    for (got, want) in left.iter().zip(f.iter()) {
        assert!(
            (got - want).abs() < 1e-12,
            "left background {left:?}: not the corrected field {f:?}"
        );
    }

    // The same stages before it: accepted.
    std::fs::write(d.join("right.toml"), format!("{base}{ellipsoid}{stored}")).unwrap();
    ok(&["rig", "--config", "right.toml"], d);
    // The ellipsoid, fitted to raw readings, comes first or not at all.
    std::fs::write(
        d.join("late.toml"),
        format!("{base}\n[[calibration]]\ntype = \"background\"\nwindow = \"1 s\"\n{ellipsoid}"),
    )
    .unwrap();
    let out = magtrack(&["rig", "--config", "late.toml"], d);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("calibration[1]")
            && stderr.contains("learned after the stages [] but here follows [background]"),
        "{stderr}"
    );
    // Before the ellipsoid, or without it: refused, naming the stage and both orders.
    for (name, stages) in [
        ("before.toml", format!("{stored}{ellipsoid}")),
        ("alone.toml", stored.to_string()),
    ] {
        std::fs::write(d.join(name), format!("{base}{stages}")).unwrap();
        let out = magtrack(&["rig", "--config", name], d);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        for needle in [
            name,
            "calibration[0]",
            "learned after the stages [ellipsoid]",
        ] {
            assert!(stderr.contains(needle), "{needle:?} not in: {stderr}");
        }
    }
}

/// docs/calibration.md's three stages with the rig calibrated after the sensor calibration alone:
/// its rows are background-subtracted differences, so a background stage before it (a window here)
/// changes nothing it saw and the order is accepted; the other stages still must match.
#[test]
fn a_rig_calibration_follows_a_background_it_was_not_learned_after() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // An identity correction: the simulated sensors have no errors to calibrate.
    let identity = ELLIPSOID.replace(
        "[[0.98, 0.01, 0.0], [0.0, 1.02, -0.01], [0.0, 0.0, 1.01]]",
        "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
    );
    std::fs::write(d.join("sensor.toml"), identity).unwrap();
    let base = noisy_two_sensors().replacen("trials = 3", "trials = 1", 1);
    std::fs::write(d.join("base.toml"), &base).unwrap();
    ok(
        &[
            "simulate",
            "--config",
            "base.toml",
            "--out",
            "sim",
            "--emit-calibration-data",
            "data",
        ],
        d,
    );
    let ellipsoid = "\n[[calibration]]\ntype = \"ellipsoid\"\nfile = \"sensor.toml\"\n";
    let background = "\n[[calibration]]\ntype = \"background\"\nwindow = \"1 s\"\n";
    let rig = "\n[[calibration]]\ntype = \"rig\"\nfile = \"rig.toml\"\n";
    std::fs::write(d.join("sensor-only.toml"), format!("{base}{ellipsoid}")).unwrap();
    calibrate_rig(d, "sensor-only.toml", "rig.toml");

    std::fs::write(
        d.join("three.toml"),
        format!("{base}{ellipsoid}{background}{rig}"),
    )
    .unwrap();
    ok(&["rig", "--config", "three.toml"], d);
    std::fs::write(d.join("two.toml"), format!("{base}{ellipsoid}{rig}")).unwrap();
    ok(&["rig", "--config", "two.toml"], d);
    // The background is no stand-in for the ellipsoid the rig file was learned after.
    std::fs::write(d.join("no-sensor.toml"), format!("{base}{background}{rig}")).unwrap();
    let out = magtrack(&["rig", "--config", "no-sensor.toml"], d);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("calibration[1]")
            && stderr.contains("learned after the stages [ellipsoid] but here follows []"),
        "{stderr}"
    );
}
