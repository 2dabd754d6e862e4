//! `magtrack evaluate`: poses against ground truth. A synthetic case whose every figure is known,
//! the whole chain (samples of the cube rig with Gaussian noise, `track`, `evaluate`) held to
//! the statistics of the noise, and bad inputs refused with file, line and column.

mod common;

use common::{configs, expect_input_error, json_file, magtrack, ok, text};
use magtrack_core::time::format_seconds;
use magtrack_core::{Pose, Termination};
use nalgebra::Vector3;
use serde_json::Value;
use std::path::Path;

/// A pose at `t_ns` at `position` with `sigma` per axis (m), axis `direction`, `status`.
fn pose(t_ns: u64, position: Vector3<f64>, sigma: f64, status: Termination) -> Pose {
    let mut pose = Pose::unsolved(t_ns, 0, status);
    pose.position = position;
    pose.direction = Vector3::z();
    pose.strength = 1.04;
    pose.background = Vector3::zeros();
    for i in 0..3 {
        pose.covariance[(i, i)] = sigma * sigma;
    }
    pose.cost = 2.0;
    pose.dof = 1;
    pose.sensors = 2;
    pose
}

fn write_poses(path: &Path, poses: &[Pose]) {
    let mut w = csv::Writer::from_path(path).unwrap();
    w.write_record(Pose::CSV_COLUMNS).unwrap();
    for p in poses {
        w.write_record(p.csv_record("magnet")).unwrap();
    }
    w.flush().unwrap();
}

fn ms(k: u64) -> u64 {
    k * 1_000_000
}

/// The truth of the synthetic case (seed-two-sensors: its sensors at z = 0, so the height is z),
/// and poses off it by known amounts.
fn synthetic(dir: &Path) {
    let truth = "t,x,y,z,hx,hy,hz\n\
                 0,0,0,0.07,0,0,1\n\
                 0.008,0,0,0.07,0,0,1\n\
                 0.016,0,0,0.07,0,0,1\n\
                 0.024,0,0,0.07,0,0,1\n\
                 0.032,0,0,0.1,0,0,1\n\
                 0.04,0,0,0.1,0,0,1\n\
                 0.048,0,0,0.1,0,0,1\n\
                 0.056,0,0,0.03,0,0,1\n";
    std::fs::write(dir.join("truth.csv"), truth).unwrap();
    let at = |z: f64, d: [f64; 3]| Vector3::new(d[0], d[1], z + d[2]);
    use Termination::{ConvergedCost, ConvergedStep, Diverged, Rejected};
    let mut poses = vec![
        // 60 to 90 mm: 1 mm in x and 2 mm in y with 1 mm sigmas; a rejected pose 50 mm off;
        // t = 24 ms has no pose.
        pose(ms(0), at(0.07, [1e-3, 0.0, 0.0]), 1e-3, ConvergedStep),
        pose(ms(8), at(0.07, [0.0, 2e-3, 0.0]), 1e-3, ConvergedCost),
        pose(ms(16), at(0.07, [0.05, 0.0, 0.0]), 1e-3, Rejected),
        // 90 to 120 mm: 10 mm off in z with a 0.01 mm sigma (wrong but converged); 1 mm off
        // with 0.5 mm and the axis 1 degree off; a diverged solve.
        pose(ms(32), at(0.1, [0.0, 0.0, 10e-3]), 1e-5, ConvergedStep),
        pose(ms(40), at(0.1, [0.0, 0.0, -1e-3]), 0.5e-3, ConvergedStep),
        Pose::unsolved(ms(48), 0, Diverged),
        // Below 60 mm: exact.
        pose(ms(56), at(0.03, [0.0; 3]), 1e-3, ConvergedStep),
        // No truth at 1 s.
        pose(ms(1000), at(0.1, [0.0; 3]), 1e-3, ConvergedStep),
    ];
    poses[1].cost = 3.0;
    let tilt = 1f64.to_radians();
    poses[4].direction = Vector3::new(tilt.sin(), 0.0, tilt.cos());
    write_poses(&dir.join("poses.csv"), &poses);
}

fn close(value: &Value, expected: f64, what: &str) {
    let v = value
        .as_f64()
        .unwrap_or_else(|| panic!("{what}: {value} is not a number"));
    assert!(
        (v - expected).abs() <= 1e-9 * expected.abs().max(1e-6),
        "{what}: {v} vs {expected}"
    );
}

/// The cells of the table row whose label is `label`, after the label.
fn row(stdout: &str, label: &str) -> Vec<String> {
    let line = stdout
        .lines()
        .find(|l| l.starts_with(&format!("{label} ")))
        .unwrap_or_else(|| panic!("no row {label:?} in\n{stdout}"));
    line[label.len()..]
        .split_whitespace()
        .map(str::to_string)
        .collect()
}

#[test]
fn known_offsets_give_known_figures() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synthetic(d);
    let two = configs().join("seed-two-sensors.toml");
    let two = two.to_str().unwrap();
    let stdout = ok(
        &[
            "evaluate",
            "--config",
            two,
            "--poses",
            "poses.csv",
            "--truth",
            "truth.csv",
            "--bins",
            "60mm,90mm,120 mm",
            "--out",
            "eval",
        ],
        d,
    );
    // What was assumed is said.
    for said in [
        "truth z minus the sensors' mean z (0 mm",
        "edges 60, 90, 120 mm (--bins)",
        "truth sigma assumed 0 mm per axis",
        "over 5 times its 3-D sigma",
        "over 3 mm",
        "8 truth frames, 7 with a pose; 1 pose at no truth frame's time ignored (converged)",
    ] {
        assert!(stdout.contains(said), "{said:?} not in\n{stdout}");
    }
    // frames conv rej fail miss RMS x y z sigma axis hon-x hon-y hon-z chi2 wrong
    assert_eq!(
        row(&stdout, "60 to 90 mm"),
        [
            "4", "50.0%", "25.0%", "0.0%", "25.0%", "1.581", "0.707", "1.414", "0.000", "1.732",
            "0.000", "0.707", "1.414", "0.000", "2.500", "0"
        ],
        "{stdout}"
    );
    assert_eq!(
        row(&stdout, "90 to 120 mm"),
        [
            "3", "66.7%", "0.0%", "33.3%", "0.0%", "7.106", "0.000", "0.000", "7.106", "0.612",
            "0.707", "0.000", "0.000", "707.108", "2.000", "1"
        ],
        "{stdout}"
    );
    assert_eq!(row(&stdout, "<60 mm")[..2], ["1", "100.0%"]);
    assert!(
        !stdout.contains(">=120 mm"),
        "an empty open bin is left out"
    );
    assert_eq!(
        row(&stdout, "all")[..6],
        ["8", "62.5%", "12.5%", "12.5%", "12.5%", "4.604"]
    );
    assert!(!stdout.contains("NaN"), "{stdout}");

    let summary = json_file(&d.join("eval/summary.json"));
    let bins = summary["bins"].as_array().unwrap();
    let labels: Vec<&str> = bins.iter().map(|b| b["label"].as_str().unwrap()).collect();
    assert_eq!(labels, ["<60 mm", "60 to 90 mm", "90 to 120 mm"]);
    let (near, far, all) = (&bins[1], &bins[2], &summary["all"]);
    close(&near["rms_error"], (5e-6f64 / 2.0).sqrt(), "RMS 60-90");
    close(
        &near["rms_error_axes"][1],
        (4e-6f64 / 2.0).sqrt(),
        "RMS y 60-90",
    );
    close(&near["honesty"][0], 0.5f64.sqrt(), "honesty x 60-90");
    close(&near["honesty"][1], 2f64.sqrt(), "honesty y 60-90");
    close(&near["median_reduced_chi_square"], 2.5, "chi2 60-90");
    assert_eq!(near["missing"], 1);
    assert_eq!(near["rejected"], 1);
    // The rejected pose 50 mm off is in no error: 10 mm and 1 mm in z over two frames.
    close(&far["rms_error"], (101e-6f64 / 2.0).sqrt(), "RMS 90-120");
    close(
        &far["honesty"][2],
        ((1e6f64 + 4.0) / 2.0).sqrt(),
        "honesty z 90-120",
    );
    close(&far["rms_axis_error_deg"], 0.5f64.sqrt(), "axis 90-120");
    assert_eq!(
        (far["wrong"].as_u64(), far["failed"].as_u64()),
        (Some(1), Some(1))
    );
    close(&all["rms_error"], (106e-6f64 / 5.0).sqrt(), "RMS all");
    assert_eq!(all["converged"], 5);
    assert_eq!(summary["unmatched_poses"], 1);
    assert_eq!(summary["options"]["truth_sigma_m"], 0.0);
    close(&summary["options"]["edges_m"][2], 0.12, "edge");
    assert!(summary["assumptions"].as_array().unwrap().len() >= 4);
    for plot in ["error.svg", "error.png"] {
        let bytes = std::fs::read(d.join("eval").join(plot)).unwrap();
        assert!(bytes.len() > 1000, "{plot}");
    }

    // A truth sigma of 1 mm: 1 mm / sqrt(1 + 1) mm in x, and 2 mm in y.
    let stdout = ok(
        &[
            "evaluate",
            "--config",
            two,
            "--poses",
            "poses.csv",
            "--truth",
            "truth.csv",
            "--bins=60mm,90mm,120mm",
            "--truth-sigma",
            "1mm",
        ],
        d,
    );
    assert!(stdout.contains("truth sigma assumed 1 mm"), "{stdout}");
    let near = row(&stdout, "60 to 90 mm");
    assert_eq!(near[11..13], ["0.500", "1.000"], "{stdout}");
    // Distance bins: the nearest sensor is 2 cm off the axis, so 70 mm high is 72.8 mm away.
    let stdout = ok(
        &[
            "evaluate",
            "--config",
            two,
            "--poses",
            "poses.csv",
            "--truth",
            "truth.csv",
            "--bin",
            "distance",
        ],
        d,
    );
    assert!(stdout.contains("distance from the truth position to the nearest sensor"));
    assert_eq!(row(&stdout, "60 to 90 mm")[0], "4", "{stdout}");
    assert_eq!(row(&stdout, "90 to 120 mm")[0], "3", "{stdout}");
    assert_eq!(row(&stdout, "30 to 60 mm")[0], "1", "{stdout}");
}

/// Standard normal deviates from a fixed seed (splitmix64, Box-Muller): the test's noise.
struct Normal(u64);

impl Normal {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn next(&mut self) -> f64 {
        let (u, v) = (1.0 - self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

#[test]
fn tracking_noisy_cube_samples_reports_honest_sigmas() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = configs().join("cube-eight-sensors.toml");
    let rig = magtrack::load_rig(Some(&config)).unwrap();
    // A Lissajous path through the tracked volume, frames 8 ms apart; every reading the exact
    // field plus white Gaussian noise of the sigma the tracker assumes (no quantisation).
    let n = 600u64;
    let mut noise = Normal(7);
    let mut heights = Vec::new();
    let (mut samples, mut truth) = (
        String::from("t,sensor,bx,by,bz\n"),
        String::from("t,x,y,z,hx,hy,hz\n"),
    );
    for k in 0..n {
        let s = k as f64 / n as f64 * std::f64::consts::TAU;
        let p = Vector3::new(
            0.1 * (3.0 * s).sin(),
            0.1 * (5.0 * s + 1.5).sin(),
            0.2 + 0.12 * (7.0 * s + 0.3).sin(),
        );
        let t = format_seconds(ms(8 * k));
        heights.push(p.z - 0.2);
        truth.push_str(&format!("{t},{},{},{},0,0,1\n", p.x, p.y, p.z));
        let frame = magtrack_fixtures::cube::exact_frame(&rig, &rig.magnets[0].state_at(p));
        for reading in frame {
            let sensor = &rig.sensors[reading.sensor];
            let sigma = sensor.noise.sigma();
            let b = reading.field.map(|v| v + sigma * noise.next());
            samples.push_str(&format!(
                "{t},{},{:e},{:e},{:e}\n",
                sensor.id, b.x, b.y, b.z
            ));
        }
    }
    std::fs::write(d.join("samples.csv"), samples).unwrap();
    std::fs::write(d.join("truth.csv"), truth).unwrap();
    let config = config.to_str().unwrap();
    ok(
        &[
            "track",
            "--config",
            config,
            "--samples",
            "samples.csv",
            "--out",
            "poses.csv",
        ],
        d,
    );
    let stdout = ok(
        &[
            "evaluate",
            "--config",
            config,
            "--poses",
            "poses.csv",
            "--truth",
            "truth.csv",
            "--out",
            "eval",
        ],
        d,
    );
    // docs/evaluate.md quotes this table as printed (the noise is seeded).
    let table: Vec<&str> = stdout
        .lines()
        .skip_while(|l| !l.starts_with("height mm"))
        .take_while(|l| !l.starts_with("wrote"))
        .collect();
    let section = magtrack_fixtures::readme::docs("evaluate.md");
    let start = section
        .find("\nheight mm")
        .expect("the table in docs/evaluate.md")
        + 1;
    let quoted: Vec<&str> = section[start..]
        .lines()
        .take_while(|l| !l.starts_with("```"))
        .collect();
    assert_eq!(
        quoted, table,
        "docs/evaluate.md's table, against what evaluate printed:\n{stdout}"
    );
    let summary = json_file(&d.join("eval/summary.json"));
    let all = &summary["all"];
    assert_eq!(all["frames"], n);
    assert_eq!(all["missing"], 0);
    let converged = all["converged"].as_u64().unwrap();
    assert!(converged as f64 >= 0.99 * n as f64, "{stdout}");
    // With honest sigmas, error / sigma per axis is a standard normal: the RMS of n of them is
    // 1 within 1/sqrt(2n) (1 sigma); three of those allowed.
    let tolerance = 3.0 / (2.0 * converged as f64).sqrt();
    for axis in 0..3 {
        let honesty = all["honesty"][axis].as_f64().unwrap();
        assert!(
            (honesty - 1.0).abs() < tolerance,
            "axis {axis}: honesty {honesty} (tolerance {tolerance})\n{stdout}"
        );
    }
    let (rms, sigma) = (
        all["rms_error"].as_f64().unwrap(),
        all["rms_sigma"].as_f64().unwrap(),
    );
    assert!(
        (rms / sigma - 1.0).abs() < tolerance,
        "RMS {rms} m against the reported {sigma} m\n{stdout}"
    );
    // cost / dof of chi-square with 21 degrees of freedom: median near 1 - 2 / (9 * 21).
    let chi2 = all["median_reduced_chi_square"].as_f64().unwrap();
    assert!((chi2 - 0.968).abs() < 0.1, "{chi2}");
    assert_eq!(all["wrong"], 0, "{stdout}");
    // Position only is estimated: the axis is the rig's, and the truth's.
    close(&all["rms_axis_error_deg"], 0.0, "axis");
    // Default bins: every 30 mm over the heights about the sensors' mean z (200 mm).
    close(&summary["sensors_mean_z_m"], 0.2, "mean z");
    let edges: Vec<f64> = summary["options"]["edges_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_f64().unwrap())
        .collect();
    assert!(
        edges.windows(2).all(|w| (w[1] - w[0] - 0.03).abs() < 1e-9),
        "{edges:?}"
    );
    let (low, high) = (
        heights.iter().copied().fold(f64::INFINITY, f64::min),
        heights.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    assert!(
        edges[0] <= low && low < edges[0] + 0.03,
        "{edges:?} from {low}"
    );
    let last = edges[edges.len() - 1];
    assert!(last - 0.03 <= high && high < last, "{edges:?} to {high}");
    let frames: u64 = summary["bins"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["frames"].as_u64().unwrap())
        .sum();
    assert_eq!(frames, n, "every frame in one bin");
}

#[test]
fn bad_inputs_name_the_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synthetic(d);
    let two = configs().join("seed-two-sensors.toml");
    let two = two.to_str().unwrap();
    let run = |poses: &str, truth: &str, needles: &[&str]| {
        expect_input_error(
            &[
                "evaluate", "--config", two, "--poses", poses, "--truth", truth,
            ],
            d,
            needles,
        )
    };
    std::fs::write(d.join("no-z.csv"), "t,x,y\n0,0,0\n").unwrap();
    run("poses.csv", "no-z.csv", &["no-z.csv", "missing column z"]);
    std::fs::write(
        d.join("magnets.csv"),
        "t,x,y,z,magnet\n0,0,0,0.07,magnet\n0.008,0,0,0.07,nobody\n",
    )
    .unwrap();
    run(
        "poses.csv",
        "magnets.csv",
        &["magnets.csv", "unknown magnet id \"nobody\"", "line 3"],
    );
    std::fs::write(d.join("inf.csv"), "t,x,y,z\n0,0,0,0.07\n0.008,inf,0,0.07\n").unwrap();
    run(
        "poses.csv",
        "inf.csv",
        &["inf.csv", "x is not finite", "line 3", "nothing evaluated"],
    );
    std::fs::write(d.join("twice.csv"), "t,x,y,z\n0,0,0,0.07\n0.000,0,0,0.08\n").unwrap();
    run(
        "poses.csv",
        "twice.csv",
        &["twice.csv", "a second row", "line 3"],
    );
    std::fs::write(d.join("axis.csv"), "t,x,y,z,hx,hy\n0,0,0,0.07,0,0\n").unwrap();
    run("poses.csv", "axis.csv", &["axis.csv", "hx,hy,hz"]);
    std::fs::write(d.join("long.csv"), "t,x,y,z,hx,hy,hz\n0,0,0,0.07,0,0,2\n").unwrap();
    run(
        "poses.csv",
        "long.csv",
        &["long.csv", "not a unit axis", "line 2"],
    );

    // Poses: a converged pose must have its position; a status must be one the tracker writes.
    let poses = std::fs::read_to_string(d.join("poses.csv")).unwrap();
    let mut lines: Vec<String> = poses.lines().map(String::from).collect();
    lines[2] = lines[2].replacen(",0.002,", ",NaN,", 1);
    std::fs::write(d.join("nan-poses.csv"), lines.join("\n") + "\n").unwrap();
    run(
        "nan-poses.csv",
        "truth.csv",
        &["nan-poses.csv", "y is not finite", "line 3"],
    );
    let status = poses.replacen("converged_step", "fine", 1);
    std::fs::write(d.join("status.csv"), status).unwrap();
    run(
        "status.csv",
        "truth.csv",
        &["status.csv", "status \"fine\"", "line 2"],
    );
    let header = poses.replacen(",status,", ",state,", 1);
    std::fs::write(d.join("header.csv"), header).unwrap();
    run(
        "header.csv",
        "truth.csv",
        &["header.csv", "missing column status"],
    );

    // Flags: edges that do not increase, a length without its kind.
    expect_input_error(
        &[
            "evaluate",
            "--config",
            two,
            "--poses",
            "poses.csv",
            "--truth",
            "truth.csv",
            "--bins",
            "90mm,60mm",
        ],
        d,
        &["--bins", "must increase"],
    );
    expect_input_error(
        &[
            "evaluate",
            "--config",
            two,
            "--poses",
            "poses.csv",
            "--truth",
            "truth.csv",
            "--truth-sigma",
            "1 s",
        ],
        d,
        &["--truth-sigma", "length"],
    );
    // A rig of two magnets needs the truth to say which.
    let two_magnets = configs().join("cube-eight-sensors-two-magnets.toml");
    let out = magtrack(
        &[
            "evaluate",
            "--config",
            two_magnets.to_str().unwrap(),
            "--poses",
            "poses.csv",
            "--truth",
            "truth.csv",
        ],
        d,
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("truth.csv") && stderr.contains("missing column magnet"),
        "{stderr}"
    );
}
