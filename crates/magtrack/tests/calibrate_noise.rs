//! `magtrack calibrate noise` end to end: a recording at rest with known noise and step in, the
//! noise file out within the estimators' statistical bounds, the rig's `noise` stage weighing
//! the tracker by it, and bad recordings refused with exit status 2.

mod common;

use common::{configs, expect_input_error, magtrack, ok, text};
use magtrack_noise::NoiseFile;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::fmt::Write;
use std::path::Path;

/// The truth of the recording: per-sample white noise (T) of the two sensors, one step.
const WHITE: [f64; 2] = [2e-7, 1.5e-7];
const STEP: f64 = 1e-7;
const SAMPLES: usize = 4000;
/// Standard deviations a statistic may stray (6e-5 per check; the seed is fixed).
const Z: f64 = 4.0;

/// `left` and `right` at rest for `n` samples at 125 Hz: an offset, white noise, the step.
fn rest_csv(n: usize, sensors: &[&str]) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut csv = String::from("t,sensor,bx,by,bz\n");
    let offset = [[1.5e-5, -4e-6, -5.26e-5], [1.4e-5, -3e-6, -5.3e-5]];
    for k in 0..n {
        let t = magtrack_core::time::format_seconds(k as u64 * 8_000_000);
        for (i, id) in sensors.iter().enumerate() {
            let noise = Normal::new(0.0, WHITE[i]).unwrap();
            let b: Vec<String> = offset[i]
                .iter()
                .map(|o| format!("{:e}", STEP * ((o + noise.sample(&mut rng)) / STEP).round()))
                .collect();
            writeln!(csv, "{t},{id},{}", b.join(",")).unwrap();
        }
    }
    csv
}

fn setup(dir: &Path, csv: &str) {
    std::fs::copy(
        configs().join("seed-two-sensors.toml"),
        dir.join("rig.toml"),
    )
    .unwrap();
    std::fs::write(dir.join("rest.csv"), csv).unwrap();
}

const MEASURE: [&str; 8] = [
    "calibrate",
    "noise",
    "--config",
    "rig.toml",
    "--samples",
    "rest.csv",
    "--out",
    "noise.toml",
];

#[test]
fn measures_white_noise_and_step_within_their_statistical_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d, &rest_csv(SAMPLES, &["left", "right"]));
    let stdout = ok(&MEASURE, d);
    for needle in [
        "left: 4000 samples every 8.000 ms",
        "right:",
        "overlapping Allan deviation",
        "type = \"noise\"",
    ] {
        assert!(stdout.contains(needle), "{needle} in {stdout}");
    }
    let file = NoiseFile::read(&d.join("noise.toml")).unwrap();
    assert_eq!(file.sensors.len(), 2);
    // Per-sample sigma from first differences: relative sd sqrt(3 / (4 N)); the white noise
    // with q^2 / 12 out carries it times measured^2 / white^2.
    let relative_sd = (3.0 / (4.0 * SAMPLES as f64)).sqrt();
    for (sensor, white) in file.sensors.iter().zip(WHITE) {
        assert_eq!(sensor.interval, 0.008);
        assert_eq!(sensor.gaps, 0);
        let inflation = 1.0 + STEP * STEP / (12.0 * white * white);
        for k in 0..3 {
            assert!(
                (sensor.resolution[k] - STEP).abs() < 1e-9 * STEP,
                "{sensor:?}"
            );
            assert!(
                (sensor.white[k] / white - 1.0).abs() <= Z * relative_sd * inflation,
                "{} axis {k}: white {:e} against {white:e}",
                sensor.id,
                sensor.white[k]
            );
            assert_eq!(sensor.density[k], sensor.white[k] * 0.008f64.sqrt());
        }
        // Octaves from 1 sample to a quarter of the record: 1 .. 512.
        assert_eq!(sensor.allan.len(), 10);
        assert_eq!(sensor.allan[0].deviation, sensor.measured);
    }
}

/// The sigma_x column of each row of a poses CSV with its position, keyed by time.
fn sigmas(path: &Path) -> Vec<(String, [f64; 3], f64)> {
    let mut reader = csv::Reader::from_path(path).unwrap();
    let headers = reader.headers().unwrap().clone();
    let column = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let (t, x, y, z, s, status) = (
        column("t"),
        column("x"),
        column("y"),
        column("z"),
        column("sigma_x"),
        column("status"),
    );
    reader
        .records()
        .map(|r| r.unwrap())
        .filter(|r| r[status].starts_with("converged"))
        .map(|r| {
            let p = [x, y, z].map(|c| r[c].parse::<f64>().unwrap());
            (r[t].to_string(), p, r[s].parse().unwrap())
        })
        .collect()
}

#[test]
fn the_noise_stage_weighs_the_tracker_by_the_measured_noise() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d, &rest_csv(SAMPLES, &["left", "right"]));
    ok(&MEASURE, d);
    let rig = std::fs::read_to_string(d.join("rig.toml")).unwrap();
    std::fs::write(
        d.join("measured.toml"),
        format!("{rig}\n[[calibration]]\ntype = \"noise\"\nfile = \"noise.toml\"\n"),
    )
    .unwrap();
    ok(
        &[
            "simulate",
            "--config",
            "rig.toml",
            "--trials",
            "1",
            "--write-samples",
            "track.csv",
        ],
        d,
    );
    ok(
        &[
            "track",
            "--config",
            "rig.toml",
            "--samples",
            "track.csv",
            "--out",
            "rig.csv",
        ],
        d,
    );
    let out = magtrack(
        &[
            "track",
            "--config",
            "measured.toml",
            "--samples",
            "track.csv",
            "--out",
            "measured.csv",
        ],
        d,
    );
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("calibration: sensor noise measured at rest from noise.toml"),
        "{stderr}"
    );

    // The rig's sensors: white 0, step 3 mG, sigma 3 / sqrt(12) mG each. Measured: each its own
    // sigma, so a pose's sigma scales by between the smallest and the largest ratio.
    let file = NoiseFile::read(&d.join("noise.toml")).unwrap();
    let rig_sigma = 3e-7 / 12f64.sqrt();
    let ratios: Vec<f64> = file
        .sensors
        .iter()
        .map(|s| {
            s.noise_model(&magtrack_core::NoiseModel::white(0.0, 0.0))
                .sigma()
                / rig_sigma
        })
        .collect();
    let (low, high) = (ratios[0].min(ratios[1]), ratios[0].max(ratios[1]));
    assert!(
        low > 1.5,
        "the measured noise differs from the rig's: {ratios:?}"
    );
    let before = sigmas(&d.join("rig.csv"));
    let after = sigmas(&d.join("measured.csv"));
    let mut compared = 0;
    for (t, p, sigma) in &before {
        let Some((_, q, measured)) = after.iter().find(|(u, _, _)| u == t) else {
            continue;
        };
        // The same pose to 0.1 mm: the same Jacobian, so only the weights differ.
        if (0..3).any(|k| (p[k] - q[k]).abs() > 1e-4) {
            continue;
        }
        let ratio = measured / sigma;
        assert!(
            ratio >= low * 0.99 && ratio <= high * 1.01,
            "t = {t}: sigma_x {sigma:e} -> {measured:e}, ratio {ratio} outside [{low}, {high}]"
        );
        compared += 1;
    }
    assert!(compared > 100, "only {compared} poses compared");
}

#[test]
fn too_few_samples_a_missing_sensor_and_bad_values_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d, &rest_csv(500, &["left", "right"]));
    expect_input_error(
        &MEASURE,
        d,
        &["rest.csv", "\"left\" has 500 samples", "at least 1000"],
    );

    std::fs::write(d.join("rest.csv"), rest_csv(1200, &["left"])).unwrap();
    expect_input_error(&MEASURE, d, &["rest.csv", "no samples of sensor right"]);

    let mut csv = rest_csv(1200, &["left", "right"]);
    csv.push_str("9.6,left,NaN,0,0\n");
    std::fs::write(d.join("rest.csv"), &csv).unwrap();
    // The header is line 1: the appended row is line 2 + 2 * 1200.
    expect_input_error(&MEASURE, d, &["rest.csv", "bx is not finite", "line 2402"]);

    let mut csv = rest_csv(1200, &["left", "right"]);
    csv.push_str("1,left,1e-5,0,0\n");
    std::fs::write(d.join("rest.csv"), &csv).unwrap();
    expect_input_error(&MEASURE, d, &["rest.csv", "t is not after", "line 2402"]);
    assert!(
        !d.join("noise.toml").exists(),
        "no file from a refused recording"
    );
}

#[test]
fn a_rig_whose_noise_file_lacks_a_sensor_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d, &rest_csv(SAMPLES, &["left", "right"]));
    ok(&MEASURE, d);
    let mut file = NoiseFile::read(&d.join("noise.toml")).unwrap();
    file.sensors.retain(|s| s.id == "left");
    file.write(&d.join("noise.toml")).unwrap();
    let rig = std::fs::read_to_string(d.join("rig.toml")).unwrap();
    std::fs::write(
        d.join("measured.toml"),
        format!("{rig}\n[[calibration]]\ntype = \"noise\"\nfile = \"noise.toml\"\n"),
    )
    .unwrap();
    let out = magtrack(&["rig", "--config", "measured.toml"], d);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    for needle in ["noise.toml", "\"right\"", "calibrate noise"] {
        assert!(stderr.contains(needle), "{needle} in {stderr}");
    }
}

/// docs/calibration.md's figure: the simulated cube rig's first 10 s (magnet away: 1 mG white noise
/// under a 3 mG step) through `calibrate noise`. The step is found exactly; the per-sample
/// sigma agrees with the readings' plain standard deviation (an independent estimator: at rest
/// there is no drift to inflate it), and the lines the page quotes are the ones printed.
#[test]
fn the_documented_simulated_recording_at_rest() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = configs().join("cube-eight-sensors.toml");
    let config = config.to_str().unwrap();
    ok(
        &[
            "simulate",
            "--config",
            config,
            "--trials",
            "1",
            "--write-samples",
            "rec.csv",
        ],
        d,
    );
    let stdout = ok(
        &[
            "calibrate",
            "noise",
            "--config",
            config,
            "--samples",
            "rec.csv",
            "--window",
            "10 s",
            "--out",
            "noise.toml",
        ],
        d,
    );
    let file = NoiseFile::read(&d.join("noise.toml")).unwrap();
    assert_eq!(file.sensors.len(), 8);
    // The first 10 s of each sensor, read back independently.
    let mut reader = csv::Reader::from_path(d.join("rec.csv")).unwrap();
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    let n: f64 = 1250.0;
    // Both estimators of one sigma: first differences (sd sqrt(3 / (4 N))) and the plain
    // standard deviation (sd 1 / sqrt(2 N)); their difference is within the sum of the two.
    let bound = Z * ((3.0 / (4.0 * n)).sqrt() + (1.0 / (2.0 * n)).sqrt());
    for sensor in &file.sensors {
        assert_eq!(sensor.samples, 1250);
        for k in 0..3 {
            assert!(
                (sensor.resolution[k] - 3e-7).abs() < 1e-9 * 3e-7,
                "{sensor:?}"
            );
            let values: Vec<f64> = rows
                .iter()
                .filter(|r| r[1] == *sensor.id && r[0].parse::<f64>().unwrap() < 10.0)
                .map(|r| r[2 + k].parse().unwrap())
                .collect();
            assert_eq!(values.len(), 1250);
            let mean = values.iter().sum::<f64>() / n;
            let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            assert!(
                (sensor.measured[k] / sd - 1.0).abs() <= bound,
                "{} axis {k}: {:e} against the standard deviation {sd:e}",
                sensor.id,
                sensor.measured[k]
            );
        }
        // The model's sigma is the largest axis's measured one: white and step from it.
        let sigma = sensor
            .noise_model(&magtrack_core::NoiseModel::white(0.0, 0.0))
            .sigma();
        let largest = sensor.measured.iter().copied().fold(0.0, f64::max);
        assert!(
            sigma >= largest * (1.0 - 1e-12),
            "{sigma:e} below {largest:e}"
        );
    }
    let page = magtrack_fixtures::readme::docs("calibration.md");
    let start = page
        .find("bottom1: 1250 samples every 8.000 ms")
        .expect("docs/calibration.md quotes the output");
    let quoted = &page[start..page[start..].find("```").unwrap() + start];
    for line in quoted.lines().filter(|l| !l.trim().is_empty()) {
        assert!(
            stdout.contains(line),
            "docs/calibration.md's line {line:?} is not in the output:\n{stdout}"
        );
    }
}
