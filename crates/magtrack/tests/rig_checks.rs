//! Degenerate rigs are warned about when loaded, and impossible readings are dropped and
//! counted instead of tracked.

mod common;

use common::{configs, magtrack, text};
use std::path::Path;

/// The seed's two-sensor rig with `from` replaced by `to`, written as `dir/name`.
fn edited(dir: &Path, name: &str, edits: &[(&str, &str)]) -> String {
    let mut text = std::fs::read_to_string(configs().join("seed-two-sensors.toml")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{from:?} not in the config");
        text = text.replacen(from, to, 1);
    }
    std::fs::write(dir.join(name), text).unwrap();
    name.to_string()
}

fn warnings(dir: &Path, verb: &[&str], config: &str) -> Vec<String> {
    let mut args = verb.to_vec();
    args.extend(["--config", config]);
    let out = magtrack(&args, dir);
    assert!(out.status.success(), "{args:?}: {}", text(&out.stderr));
    text(&out.stderr)
        .lines()
        .filter(|l| l.contains("warning"))
        .map(String::from)
        .collect()
}

#[test]
fn the_rigs_in_the_tree_load_without_warnings() {
    let dir = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(configs()).unwrap() {
        let path = entry.unwrap().path();
        let config = path.to_str().unwrap();
        assert_eq!(
            warnings(dir.path(), &["rig"], config),
            Vec::<String>::new(),
            "{config}"
        );
    }
}

#[test]
fn coincident_sensors_and_a_sensor_in_the_tracked_volume_are_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let same = edited(
        d,
        "same.toml",
        &[(
            "\"2 cm\", \"0 cm\", \"0 cm\"",
            "\"-2 cm\", \"0 cm\", \"0.2 mm\"",
        )],
    );
    for verb in [&["rig"][..], &["simulate", "--out", "s"][..]] {
        let said = warnings(d, verb, &same);
        assert_eq!(said.len(), 1, "{verb:?}: {said:?}");
        assert!(
            said[0].contains("same.toml")
                && said[0].contains("sensors left and right are at the same position"),
            "{said:?}"
        );
    }
    let inside = edited(
        d,
        "inside.toml",
        &[(
            "\"2 cm\", \"0 cm\", \"0 cm\"",
            "\"2 cm\", \"0 cm\", \"10 cm\"",
        )],
    );
    let said = warnings(d, &["rig"], &inside);
    assert_eq!(said.len(), 1, "{said:?}");
    assert!(
        said[0].contains("sensor right at (20.0, 0.0, 100.0) mm is inside the tracked volume"),
        "{said:?}"
    );
}

/// One sensor under the workspace and a magnet lying flat: wherever the magnet is straight
/// above the sensor, the sensor sits in its equatorial plane, where the field's gradient along
/// one direction vanishes and the position is undetermined to first order.
#[test]
fn a_position_one_sensor_cannot_fix_is_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let flat = std::fs::read_to_string(configs().join("seed-one-sensor.toml"))
        .unwrap()
        .replacen("direction = [0, 0, 1]", "direction = [1, 0, 0]", 1);
    assert!(flat.contains("direction = [1, 0, 0]"));
    std::fs::write(d.join("flat.toml"), flat).unwrap();
    let said = warnings(d, &["rig"], "flat.toml");
    assert_eq!(said.len(), 1, "{said:?}");
    assert!(said[0].contains("position is undetermined at"), "{said:?}");
    // The same magnet standing up, as the seed study mounts it: determined everywhere.
    assert_eq!(
        warnings(
            d,
            &["rig"],
            configs().join("seed-one-sensor.toml").to_str().unwrap()
        ),
        Vec::<String>::new()
    );
}

/// A saturated or impossible reading is dropped before the solve and counted; a frame left
/// with no reading says so in its status instead of inventing a pose.
#[test]
fn readings_beyond_a_sensors_range_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ranged = edited(
        d,
        "ranged.toml",
        &[("id = \"left\"\n", "id = \"left\"\nrange = \"5.5 G\"\n")],
    );
    // Frame 1: both sensors, left reads 1 kT. Frame 2: left alone, 1 kT. Frame 3: left alone,
    // just below full scale on one axis. Fields in tesla.
    let samples = "t,sensor,bx,by,bz\n\
        0.000,left,1000,0,0\n0.000,right,1e-5,2e-5,6e-5\n\
        0.008,left,0,1000,0\n\
        0.016,left,1e-5,-5.49e-4,6e-5\n";
    std::fs::write(d.join("samples.csv"), samples).unwrap();
    let out = magtrack(
        &[
            "track",
            "--config",
            &ranged,
            "--samples",
            "samples.csv",
            "--out",
            "poses.csv",
        ],
        d,
    );
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains(
            "sensor left: 2 readings dropped as not finite or at or beyond its range (5.5000 G)"
        ),
        "{stderr}"
    );
    let poses = std::fs::read_to_string(d.join("poses.csv")).unwrap();
    let status: Vec<&str> = poses
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(16).unwrap()) // status
        .collect();
    assert_eq!(status.len(), 3, "{poses}");
    assert_eq!(status[1], "no_readings", "{poses}");
    assert_ne!(
        status[2], "no_readings",
        "a reading inside the range is tracked: {poses}"
    );

    // The range itself is checked.
    let bad = edited(
        d,
        "bad.toml",
        &[("id = \"left\"\n", "id = \"left\"\nrange = \"-1 G\"\n")],
    );
    let out = magtrack(&["rig", "--config", &bad], d);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    for needle in ["bad.toml", "sensors[0].range", "must be positive"] {
        assert!(stderr.contains(needle), "{needle:?} not in {stderr}");
    }
}

/// The simulator saturates a sensor at its range, as the part does. The seed path keeps the
/// magnet beyond the PhidgetSpatial's 5.5 G (about 7 cm on the axis), so take a 2 G part (about
/// 10 cm on the axis): the nearest bin's saturated frames are dropped and reported failed
/// (`no_readings`), and the far ones are tracked exactly as without a range.
#[test]
fn the_simulator_saturates_at_the_range_and_the_tracker_drops_those_frames() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let one = std::fs::read_to_string(configs().join("seed-one-sensor.toml")).unwrap();
    let ranged = one.replacen("\n[sensors.noise]", "range = \"2 G\"\n\n[sensors.noise]", 1);
    assert!(ranged.contains("range ="), "the seed config changed shape");
    std::fs::write(d.join("ranged.toml"), ranged).unwrap();
    std::fs::write(d.join("plain.toml"), one).unwrap();
    let bins = |config: &str, out: &str| -> Vec<serde_json::Value> {
        let run = magtrack(&["simulate", "--config", config, "--out", out], d);
        assert!(run.status.success(), "{}", text(&run.stderr));
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(d.join(out).join("summary.json")).unwrap(),
        )
        .unwrap();
        summary["bins"].as_array().unwrap().clone()
    };
    let (plain, ranged) = (bins("plain.toml", "plain"), bins("ranged.toml", "ranged"));
    let failed = |b: &serde_json::Value| b["failed"].as_u64().unwrap();
    assert_eq!(failed(&plain[0]), 0);
    assert!(failed(&ranged[0]) > 0, "5-10 cm: {}", ranged[0]);
    for (p, r) in plain.iter().zip(&ranged).skip(2) {
        assert_eq!(failed(r), 0, "{r}");
        assert_eq!(
            p["rms_error"], r["rms_error"],
            "far from the sensor nothing saturates"
        );
    }
}

/// Whether two resolved rigs are the same: the same keys and strings, numbers equal to 1e-12
/// relative (a default computed, such as the volume's centre, and the same value written in cm
/// round differently), `source` (the file's path) aside.
fn same_rig(a: &serde_json::Value, b: &serde_json::Value, at: &str) -> Result<(), String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if (x - y).abs() <= 1e-12 * x.abs().max(y.abs()) {
                Ok(())
            } else {
                Err(format!("{at}: {x} against {y}"))
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .try_for_each(|(i, (x, y))| same_rig(x, y, &format!("{at}[{i}]"))),
        (Value::Object(x), Value::Object(y)) => {
            let keys = |o: &serde_json::Map<String, Value>| {
                o.keys()
                    .filter(|k| !(at.is_empty() && *k == "source"))
                    .cloned()
                    .collect::<Vec<_>>()
            };
            if keys(x) != keys(y) {
                return Err(format!("{at}: keys {:?} against {:?}", keys(x), keys(y)));
            }
            keys(x)
                .iter()
                .try_for_each(|k| same_rig(&x[k], &y[k], &format!("{at}.{k}")))
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{at}: {a} against {b}")),
    }
}

/// The README's short rig example is `configs/seed-two-sensors.toml` with the keys it gives at
/// their defaults left out: both load and resolve to the same rig.
#[test]
fn the_readme_rig_example_is_the_seed_two_sensor_rig() {
    let readme = magtrack_fixtures::readme::text();
    let start = readme
        .find("## Rigs: a rig file")
        .expect("the README's rig section");
    let block = &readme[start..];
    let body = &block[block.find("```toml\n").unwrap() + 8..];
    let example = &body[..body.find("```").unwrap()];
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("example.toml"), example).unwrap();
    let resolved = |config: &str| -> serde_json::Value {
        let out = magtrack(&["rig", "--config", config], dir.path());
        assert!(out.status.success(), "{config}: {}", text(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let full = configs().join("seed-two-sensors.toml");
    let (short, full) = (resolved("example.toml"), resolved(full.to_str().unwrap()));
    assert_eq!(short["name"], "seed-two-sensors");
    if let Err(difference) = same_rig(&short, &full, "") {
        panic!("the README's example and configs/seed-two-sensors.toml differ at {difference}");
    }
}

/// More unknowns than readings, or an estimate without position, is refused when the rig loads.
#[test]
fn an_estimate_the_readings_cannot_determine_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let one = std::fs::read_to_string(configs().join("seed-one-sensor.toml")).unwrap();
    for (name, estimate, needle) in [
        (
            "six.toml",
            "[\"position\", \"direction\", \"strength\"]",
            "6 unknowns but 1 sensor(s) give 3 readings per frame",
        ),
        (
            "no-position.toml",
            "[\"direction\"]",
            "must contain \"position\"",
        ),
        ("twice.toml", "[\"position\", \"position\"]", "listed twice"),
    ] {
        let config = one.replacen(
            "estimate = [\"position\"]",
            &format!("estimate = {estimate}"),
            1,
        );
        assert_ne!(config, one, "the seed config changed shape");
        std::fs::write(d.join(name), config).unwrap();
        let out = magtrack(&["rig", "--config", name], d);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        for n in [name, "tracking.estimate", needle] {
            assert!(stderr.contains(n), "{name}: {n:?} not in {stderr}");
        }
    }
}

/// With more than the position estimated, the states the readings cannot tell apart are named:
/// two sensors on the x axis cannot separate the magnet's y from a tilt of its axis over the
/// plane between them; the eight-sensor cube determines all nine states everywhere.
#[test]
fn states_the_readings_cannot_tell_apart_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let with = |config: &str, estimate: &str, name: &str| {
        let text = std::fs::read_to_string(configs().join(config)).unwrap();
        let edited = text.replacen(
            "[tracking]\n",
            &format!("[tracking]\nestimate = [{estimate}]\n"),
            1,
        );
        assert_ne!(text, edited, "{config} changed shape");
        std::fs::write(d.join(name), edited).unwrap();
        warnings(d, &["rig"], name)
    };
    let said = with(
        "seed-two-sensors.toml",
        "\"position\", \"direction\"",
        "two.toml",
    );
    assert_eq!(said.len(), 1, "{said:?}");
    assert!(
        said[0].contains("the estimated states are not all determined")
            && said[0].contains("y and direction cannot be told apart"),
        "{said:?}"
    );
    let said = with(
        "cube-eight-sensors.toml",
        "\"position\", \"direction\", \"strength\", \"background\"",
        "eight.toml",
    );
    assert_eq!(said, Vec::<String>::new());
}
