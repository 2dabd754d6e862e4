//! `magtrack design` as a user meets it: the bound map's files on a coarse grid, and bad options
//! refused with exit status 2, naming the option and its value.

mod common;

use common::{configs, json_file, magtrack, ok, text};
use std::path::{Path, PathBuf};

/// Runs `magtrack design --config configs/CONFIG --out DIR/NAME ARGS` and asserts it succeeds:
/// its standard output and the output folder.
fn design(dir: &Path, config: &str, name: &str, args: &[&str]) -> (String, PathBuf) {
    let config = configs().join(config);
    let out = dir.join(name);
    let mut all = vec![
        "design",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    all.extend_from_slice(args);
    (ok(&all, dir), out)
}

#[test]
fn design_writes_the_summary_and_the_grid() {
    let dir = tempfile::tempdir().unwrap();
    for (config, direction) in [
        ("seed-one-sensor.toml", false),
        ("cube-eight-sensors-turning.toml", true),
    ] {
        let (stdout, out) = design(
            dir.path(),
            config,
            config.trim_end_matches(".toml"),
            &["--grid", "5 cm", "--directions", "6", "--target", "5 mm"],
        );
        assert!(stdout.contains("6 x 6 x 6 = 216 points"), "{stdout}");
        assert!(stdout.contains("of the workspace"), "{stdout}");
        assert_eq!(stdout.contains("direction sigma"), direction, "{stdout}");

        let summary = json_file(&out.join("summary.json"));
        let s = &summary["summary"];
        assert_eq!(s["points"], 216);
        assert_eq!(s["target"], 0.005);
        let covered = s["covered_fraction"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&covered));
        assert_eq!(s["angle_covered_fraction"].is_f64(), direction);
        assert_eq!(s["directions"], if direction { 7 } else { 1 });
        let p = &s["sigma_position"];
        let (p50, max) = (p["p50"].as_f64().unwrap(), p["max"].as_f64().unwrap());
        assert!(0.0 < p50 && p50 <= max);

        for plot in ["slice.svg", "slice.png"] {
            let bytes = std::fs::read(out.join(plot)).unwrap();
            assert!(bytes.len() > 1000, "{plot}: {} bytes", bytes.len());
        }
        let svg = std::fs::read_to_string(out.join("slice.svg")).unwrap();
        // One cell per grid point of the middle layer (layer 3 of 6: the 6 x 6 cells at z = 22.5 cm).
        assert!(svg.contains("at z = 22.5 cm"), "{svg}");
        assert!(svg.matches("<rect").count() >= 36);
        // The colour bar, labelled in mm against the target, and one marker per sensor.
        for label in ["0 mm", "5.0 mm (target)", "&gt;= 10.0 mm", "singular"] {
            assert!(svg.contains(label), "{config}: no {label:?} in slice.svg");
        }
        let sensors = if direction { 8 } else { 1 };
        assert_eq!(svg.matches("<polygon").count(), sensors, "{config}");
        let mut grid = csv::Reader::from_path(out.join("grid.csv")).unwrap();
        let header: Vec<String> = grid.headers().unwrap().iter().map(String::from).collect();
        let mut expected = vec!["x", "y", "z", "sigma_position"];
        if direction {
            expected.push("sigma_direction");
        }
        assert_eq!(header, expected);
        let rows: Vec<Vec<f64>> = grid
            .records()
            .map(|r| r.unwrap().iter().map(|v| v.parse().unwrap()).collect())
            .collect();
        assert_eq!(rows.len(), 216);
        // The covered fraction in the summary is the grid's share at or under the target.
        let under = rows.iter().filter(|r| r[3] <= 0.005).count();
        assert!((covered - under as f64 / 216.0).abs() < 1e-12);
        // The first cell's centre: 2.5 cm in from the workspace's min corner.
        assert!((rows[0][0] + 0.125).abs() < 1e-9 && (rows[0][2] - 0.075).abs() < 1e-9);
        assert_eq!(max, rows.iter().map(|r| r[3]).fold(0.0, f64::max));
    }
}

#[test]
fn design_refuses_bad_options_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let config = configs().join("seed-one-sensor.toml");
    let config = config.to_str().unwrap();
    let cases: &[(&[&str], &[&str])] = &[
        (&["--grid", "1 deg"], &["--grid", "1 deg", "length"]),
        (&["--grid", "0 cm"], &["--grid", "0 cm", "positive"]),
        (&["--grid", "0.1 mm"], &["--grid", "coarser grid"]),
        (&["--target=-5 mm"], &["--target", "-5 mm", "positive"]),
        (&["--target", "5 furlongs"], &["--target", "furlongs"]),
        (
            &["--angle-target", "2 mm"],
            &["--angle-target", "2 mm", "angle"],
        ),
        (&["--directions", "0"], &["--directions", "at least 1"]),
        (
            &["--mount-position-sigma", "1 deg"],
            &["--mount-position-sigma", "1 deg", "length"],
        ),
        (
            &["--mount-rotation-sigma=-1 deg"],
            &["--mount-rotation-sigma", "negative"],
        ),
        (&["--scale-sigma=-0.1"], &["--scale-sigma", "-0.1"]),
        (
            &["--optimize", "--sensors", "4"],
            &["--mount", "plane|ring|frame|box"],
        ),
        (
            &["--optimize", "--sensors", "4", "--mount", "dome"],
            &["--mount", "dome", "plane, ring, frame, box"],
        ),
        (
            &["--optimize", "--sensors", "none", "--mount", "box"],
            &["--sensors", "none", "auto"],
        ),
        (
            &["--optimize", "--sensors", "0", "--mount", "box"],
            &["--sensors", "0", "at least 1"],
        ),
        (
            &[
                "--optimize",
                "--sensors",
                "2",
                "--mount",
                "box",
                "--clearance=-1 cm",
            ],
            &["--clearance", "-1 cm", "negative"],
        ),
    ];
    for (extra, needles) in cases {
        let out = dir.path().join("out");
        let mut args = vec!["design", "--config", config, "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let run = magtrack(&args, dir.path());
        let stderr = text(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        for needle in *needles {
            assert!(
                stderr.contains(needle),
                "{args:?}: expected {needle:?} in {stderr}"
            );
        }
        assert!(!out.join("summary.json").exists(), "{args:?}");
    }
}

/// The quick search settings of the tests: a coarse grid, few directions, points and layouts.
const QUICK: &[&str] = &[
    "--grid",
    "5 cm",
    "--directions",
    "6",
    "--search-points",
    "60",
    "--search-directions",
    "4",
    "--restarts",
    "4",
    "--climbs",
    "2",
    "--evaluations",
    "80",
];

#[test]
fn design_optimize_writes_a_rig_that_loads_and_simulates() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec!["--optimize", "--sensors", "4", "--mount", "frame"];
    args.extend_from_slice(QUICK);
    let (stdout, out) = design(
        dir.path(),
        "cube-eight-sensors-turning.toml",
        "frame",
        &args,
    );
    assert!(
        stdout.contains("4 sensors: the search's points"),
        "{stdout}"
    );
    let rig = std::fs::read_to_string(out.join("rig.toml")).unwrap();
    assert!(
        rig.starts_with("# Found by `magtrack design --optimize --config"),
        "{rig}"
    );
    let comment: Vec<&str> = rig
        .lines()
        .take_while(|l| l.starts_with("# "))
        .map(|l| &l[2..])
        .collect();
    let comment = comment.join(" ");
    assert!(comment.contains("--sensors 4 --mount frame"), "{comment}");
    assert!(comment.contains("--seed 1`"), "{comment}");
    assert_eq!(rig.matches("[[sensors]]").count(), 4, "{rig}");
    // The summary is the written rig's map.
    let summary = json_file(&out.join("summary.json"));
    assert_eq!(summary["rig"], "cube-eight-sensors-turning-frame-4");
    assert_eq!(summary["optimize"]["sensors"], 4);
    assert_eq!(summary["summary"]["points"], 216);
    let positions = summary["optimize"]["positions"].as_array().unwrap();
    assert_eq!(positions.len(), 4);
    // On the frame: each sensor on two faces of the box 5 cm out of the workspace.
    for p in positions {
        let p: Vec<f64> = p
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let on = [(0, -0.2, 0.2), (1, -0.2, 0.2), (2, 0.0, 0.4)]
            .iter()
            .filter(|(i, lo, hi)| (p[*i] - lo).abs() < 1e-6 || (p[*i] - hi).abs() < 1e-6)
            .count();
        assert!(on >= 2, "{p:?}");
    }
    let path = out.join("rig.toml");
    let path = path.to_str().unwrap();
    let shown = magtrack(&["rig", "--config", path], dir.path());
    assert!(shown.status.success(), "{}", text(&shown.stderr));
    let json: serde_json::Value = serde_json::from_slice(&shown.stdout).unwrap();
    assert_eq!(json["sensors"].as_array().unwrap().len(), 4);
    let sim_out = dir.path().join("sim");
    let sim = magtrack(
        &[
            "simulate",
            "--config",
            path,
            "--trials",
            "2",
            "--out",
            sim_out.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert!(
        sim.status.success(),
        "{}{}",
        text(&sim.stdout),
        text(&sim.stderr)
    );
    assert!(sim_out.join("summary.json").exists());
}

#[test]
fn design_optimize_auto_stops_at_the_fewest_sensors_that_cover_the_workspace() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec![
        "--optimize",
        "--sensors",
        "auto",
        "--mount",
        "box",
        "--target",
        "2 cm",
    ];
    args.extend_from_slice(QUICK);
    let (stdout, out) = design(dir.path(), "cube-eight-sensors-turning.toml", "auto", &args);
    let summary = json_file(&out.join("summary.json"));
    let n = summary["optimize"]["sensors"].as_u64().unwrap() as usize;
    assert_eq!(summary["summary"]["covered_fraction"], 1.0, "{stdout}");
    // Every count below it was tried and fell short; one sensor cannot fix five states.
    assert!(n >= 2, "{stdout}");
    let full_grid = |k: usize| -> f64 {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(&format!("{k} sensors: ")))
            .unwrap_or_else(|| panic!("no line for {k} sensors in {stdout}"));
        let last = line.rsplit("-> ").next().unwrap();
        last.trim_end_matches(" %").parse().unwrap()
    };
    for k in 1..n {
        assert!(full_grid(k) < 100.0, "{k}: {stdout}");
    }
    assert_eq!(full_grid(n), 100.0, "{stdout}");
    assert!(
        !stdout.contains(&format!("\n{} sensors: ", n + 1)),
        "{stdout}"
    );
}

#[test]
fn design_validate_reports_the_tracker_against_the_bound() {
    let dir = tempfile::tempdir().unwrap();
    for (config, departs) in [
        ("cube-eight-sensors.toml", false),
        ("seed-one-sensor.toml", true),
    ] {
        let (stdout, out) = design(
            dir.path(),
            config,
            config,
            &[
                "--validate",
                "--grid",
                "3 cm",
                "--points",
                "5",
                "--trials",
                "300",
            ],
        );
        assert!(
            stdout.contains("validation: 5 points with a bound under 5.00 mm"),
            "{stdout}"
        );
        let validation = json_file(&out.join("validation.json"));
        let points = validation["points"].as_array().unwrap();
        assert_eq!(points.len(), 5);
        let departing = points.iter().filter(|p| p["departs"] == true).count();
        assert_eq!(departing > 0, departs, "{stdout}");
        if departs {
            assert!(
                stdout.contains("quantisation coarser than the noise"),
                "{stdout}"
            );
        }
    }
}

#[test]
fn design_folds_calibration_residuals_into_the_map() {
    let dir = tempfile::tempdir().unwrap();
    let covered = |extra: &[&str], name: &str| -> (f64, serde_json::Value) {
        let mut args = vec!["--grid", "3 cm", "--target", "2 mm"];
        args.extend_from_slice(extra);
        let (_, out) = design(dir.path(), "cube-eight-sensors.toml", name, &args);
        let summary = json_file(&out.join("summary.json"));
        (
            summary["summary"]["covered_fraction"].as_f64().unwrap(),
            summary["calibration_residuals"].clone(),
        )
    };
    let (plain, none) = covered(&[], "plain");
    assert_eq!(none["mount_position"], 0.0);
    let (calibrated, residuals) = covered(
        &[
            "--mount-position-sigma",
            "1 mm",
            "--mount-rotation-sigma",
            "0.5 deg",
            "--scale-sigma",
            "0.005",
        ],
        "residuals",
    );
    assert!((residuals["mount_position"].as_f64().unwrap() - 1e-3).abs() < 1e-12);
    assert!((residuals["scale"].as_f64().unwrap() - 0.005).abs() < 1e-12);
    assert!(calibrated < plain, "{calibrated} vs {plain}");
}
