//! The worked example on a real board (examples/permatracks-41): calibrate from half of the
//! shared rows, track the other half, and hold docs/calibration.md's table of the errors against
//! the optical truth.
//!
//! The split is the example's own (`prepare.py`: grid column xi even calibrates, odd is
//! evaluated), so that no evaluated row was seen by the calibration. The metrics are computed
//! here from the poses and truth CSVs, independently of `magtrack evaluate`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_magtrack")
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The assumed error of the optical truth, m, per axis: an NDI Polaris-class tracker (about
/// 0.25 mm RMS) and the tool calibration of the holder.
const TRUTH_SIGMA: f64 = 0.3e-3;

fn run(command: &mut Command) -> String {
    let out = command.output().expect("the command starts");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{command:?} failed:\n{text}");
    text
}

fn read_csv(path: &Path) -> Vec<BTreeMap<String, String>> {
    let mut reader = csv::Reader::from_path(path).unwrap();
    let headers: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
    reader
        .records()
        .map(|r| {
            let r = r.unwrap();
            headers
                .iter()
                .cloned()
                .zip(r.iter().map(String::from))
                .collect()
        })
        .collect()
}

fn value(row: &BTreeMap<String, String>, key: &str) -> f64 {
    row[key].parse().unwrap()
}

/// One height's figures.
#[derive(Debug, Default)]
struct Bin {
    frames: usize,
    converged: usize,
    squared_position: Vec<f64>,
    squared_axis_deg: Vec<f64>,
    normalised: [Vec<f64>; 3],
    reduced_chi_square: Vec<f64>,
    wrong: usize,
}

impl Bin {
    fn rms(values: &[f64]) -> f64 {
        (values.iter().sum::<f64>() / values.len() as f64).sqrt()
    }

    fn row(&self, height_cm: i64) -> String {
        let mut chi = self.reduced_chi_square.clone();
        chi.sort_by(f64::total_cmp);
        let median = chi[chi.len() / 2];
        let honesty = self
            .normalised
            .each_ref()
            .map(|v| format!("{:.2}", Self::rms(v)));
        format!(
            "| {height_cm} cm | {} | {:.1} % | {:.2} mm | {:.2} deg | {} | {:.2} | {} |",
            self.frames,
            100.0 * self.converged as f64 / self.frames as f64,
            1e3 * Self::rms(&self.squared_position),
            Self::rms(&self.squared_axis_deg),
            honesty.join(" / "),
            median,
            self.wrong
        )
    }
}

/// The example prepared and calibrated once for every test here: the folder, and what
/// `calibrate rig` printed.
fn calibrated() -> &'static (tempfile::TempDir, String) {
    static CALIBRATED: std::sync::OnceLock<(tempfile::TempDir, String)> =
        std::sync::OnceLock::new();
    CALIBRATED.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let work = dir.path();
        let example = root().join("examples/permatracks-41");
        run(Command::new("python3")
            .arg(example.join("prepare.py"))
            .arg(work));
        let calibration = run(Command::new(exe())
            .current_dir(work)
            .args(["calibrate", "rig", "--config"])
            .arg(root().join("configs/permatracks-41.toml"))
            .args(["--measurements", "calibration.csv", "--averaged", "1"])
            .args(["--estimate", ESTIMATE, "--learn-noise", "--sweeps", SWEEPS])
            .args(["--out", "calibration.toml"]));
        (dir, calibration)
    })
}

/// `magtrack track` of `samples` into `poses` in the calibrated example's folder: what it printed.
fn track(work: &Path, samples: &str, poses: &str) -> String {
    run(Command::new(exe())
        .current_dir(work)
        .args(["track", "--config", "calibrated.toml", "--samples", samples])
        .args(["--out", poses]))
}

/// The figures per height of the poses in `poses` against the truth.
fn bins(work: &Path, poses: &str) -> BTreeMap<i64, Bin> {
    let poses: BTreeMap<String, BTreeMap<String, String>> = read_csv(&work.join(poses))
        .into_iter()
        .map(|p| (p["t"].clone(), p))
        .collect();
    let mut bins: BTreeMap<i64, Bin> = BTreeMap::new();
    for truth in read_csv(&work.join("truth.csv")) {
        // Heights on the 30 mm grid: 61, 91, ... mm above the sensors' nominal plane.
        let height_cm = (value(&truth, "z") * 100.0 / 3.0).round() as i64 * 3;
        let bin = bins.entry(height_cm).or_default();
        bin.frames += 1;
        let Some(pose) = poses.get(&truth["t"]) else {
            continue;
        };
        if !pose["status"].starts_with("converged") {
            continue;
        }
        bin.converged += 1;
        let error: Vec<f64> = ["x", "y", "z"]
            .iter()
            .map(|c| value(pose, c) - value(&truth, c))
            .collect();
        let sigma: Vec<f64> = ["sigma_x", "sigma_y", "sigma_z"]
            .iter()
            .map(|c| value(pose, c))
            .collect();
        let squared: f64 = error.iter().map(|e| e * e).sum();
        bin.squared_position.push(squared);
        let cos: f64 = ["hx", "hy", "hz"]
            .iter()
            .map(|c| value(pose, c) * value(&truth, c))
            .sum();
        bin.squared_axis_deg
            .push(cos.clamp(-1.0, 1.0).acos().to_degrees().powi(2));
        for c in 0..3 {
            bin.normalised[c].push((error[c] / sigma[c].hypot(TRUTH_SIGMA)).powi(2));
        }
        bin.reduced_chi_square
            .push(value(pose, "cost") / value(pose, "dof"));
        let sigma_3d = sigma
            .iter()
            .map(|s| s * s + TRUTH_SIGMA * TRUTH_SIGMA)
            .sum::<f64>()
            .sqrt();
        if squared.sqrt() > 5.0 * sigma_3d && squared.sqrt() > 3e-3 {
            bin.wrong += 1;
        }
    }
    bins
}

#[test]
fn the_board_calibrated_on_half_its_rows_tracks_the_other_half_as_documented() {
    let (dir, calibration) = calibrated();
    let work = dir.path();
    assert!(
        calibration.contains("warnings: none"),
        "the calibration warns:\n{calibration}"
    );
    // The rows' poses fitted again, as docs/calibration.md quotes them.
    for quoted in [
        "uniform field per row about its mean (rig frame): RMS x/y/z 170.2/133.7/88.9 nT",
        "noise learned at the recorded poses (the rows weighed by it; the file's learned noise): \
         model error 0.472 % of the magnet's field at 8.34 uT, growing as the field's power 1.60",
        "points moved RMS x/y/z 1.374/1.346/0.431 mm against their own sigmas 1.336/1.331/0.323 mm",
        "axes turned 1.639 deg RMS against 1.562 deg",
        "noise at the fitted poses (the recorded poses' error left out): model error 0.304 % of \
         the magnet's field at 8.34 uT, growing as the field's power 1.65",
        "ambient gradient per sweep about their mean",
    ] {
        assert!(calibration.contains(quoted), "{quoted}\n{calibration}");
    }
    track(work, "samples.csv", "poses.csv");
    let bins = bins(work, "poses.csv");
    let page = magtrack_fixtures::readme::docs("calibration.md");
    let table: String = bins.iter().map(|(h, b)| b.row(*h) + "\n").collect();
    for (height, bin) in &bins {
        let row = bin.row(*height);
        assert!(
            page.contains(&row),
            "docs/calibration.md's real-board table lacks the row\n{row}\nmeasured:\n{table}"
        );
        if *height <= 15 {
            // The targets from 6 cm up: every frame converged, none wrong.
            assert!(bin.converged as f64 >= 0.95 * bin.frames as f64, "{row}");
            assert_eq!(bin.wrong, 0, "{row}");
        }
    }
    // `magtrack evaluate`, with bins centred on the grid's heights, reports the same figures.
    run(Command::new(exe())
        .current_dir(work)
        .args([
            "evaluate",
            "--config",
            "calibrated.toml",
            "--poses",
            "poses.csv",
        ])
        .args([
            "--truth",
            "truth.csv",
            "--truth-sigma",
            "0.3mm",
            "--out",
            "eval",
        ])
        .args(["--bins", "45mm,75mm,105mm,135mm,165mm,195mm,225mm"]));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(work.join("eval/summary.json")).unwrap())
            .unwrap();
    let reported = summary["bins"].as_array().unwrap();
    assert_eq!(reported.len(), bins.len());
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-12);
    for (bin, (height, mine)) in reported.iter().zip(&bins) {
        assert_eq!(
            bin["frames"].as_u64().unwrap() as usize,
            mine.frames,
            "{height} cm"
        );
        assert_eq!(
            bin["wrong"].as_u64().unwrap() as usize,
            mine.wrong,
            "{height} cm"
        );
        assert!(close(
            bin["rms_error"].as_f64().unwrap(),
            Bin::rms(&mine.squared_position)
        ));
        assert!(close(
            bin["rms_axis_error_deg"].as_f64().unwrap(),
            Bin::rms(&mine.squared_axis_deg)
        ));
        for c in 0..3 {
            assert!(close(
                bin["honesty"][c].as_f64().unwrap(),
                Bin::rms(&mine.normalised[c])
            ));
        }
    }
    // The RMS position error per height against the independent pipeline's x 1.2.
    for (height, limit_mm) in RMS_LIMITS_MM {
        let rms = 1e3 * Bin::rms(&bins[&height].squared_position);
        assert!(
            rms <= limit_mm,
            "{height} cm: {rms:.2} mm against {limit_mm} mm\n{table}"
        );
    }
}

/// The RMS position error limits per height, mm: the independent pipeline's x 1.2.
const RMS_LIMITS_MM: [(i64, f64); 4] = [(6, 1.1), (9, 1.3), (12, 1.8), (15, 3.6)];

/// `samples.csv` with sensor `id`'s readings made faulty by `fault` (the reading, the sensor's
/// first reading), written as `name`.
fn faulty_samples(
    work: &Path,
    id: &str,
    name: &str,
    fault: impl Fn([f64; 3], [f64; 3]) -> [f64; 3],
) {
    let text = std::fs::read_to_string(work.join("samples.csv")).unwrap();
    let mut first = None;
    let mut out = String::new();
    for (n, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        if n == 0 || fields[1] != id {
            out += line;
        } else {
            let b: [f64; 3] = [2, 3, 4].map(|c| fields[c].parse().unwrap());
            let first = *first.get_or_insert(b);
            let f = fault(b, first);
            out += &format!("{},{},{:e},{:e},{:e}", fields[0], id, f[0], f[1], f[2]);
        }
        out.push('\n');
    }
    std::fs::write(work.join(name), out).unwrap();
}

#[test]
fn one_faulty_sensor_in_the_evaluated_rows_is_dropped_named_and_costs_no_target() {
    let (dir, _) = calibrated();
    let work = dir.path();
    // A sensor near the board's middle, which every pose leans on: an MMC5983MA stuck at its
    // first reading, and a LIS3MDL whose raw reading (its constant field included) reads 20 %
    // high.
    let faults: [(&str, &str, fn([f64; 3], [f64; 3]) -> [f64; 3]); 2] = [
        ("s12", "stuck", |_, first| first),
        ("s31", "gain", |b, _| b.map(|v| 1.2 * v)),
    ];
    for (id, fault, apply) in faults {
        let samples = format!("samples-{fault}.csv");
        let poses = format!("poses-{fault}.csv");
        faulty_samples(work, id, &samples, apply);
        let printed = track(work, &samples, &poses);
        let bins = bins(work, &poses);
        let table: String = bins.iter().map(|(h, b)| b.row(*h) + "\n").collect();
        println!("{id} {fault}:\n{table}{printed}");
        for (height, limit_mm) in RMS_LIMITS_MM {
            let bin = &bins[&height];
            let row = bin.row(height);
            assert!(
                bin.converged as f64 >= 0.95 * bin.frames as f64,
                "{id} {fault}: {row}"
            );
            assert_eq!(bin.wrong, 0, "{id} {fault}: {row}");
            let rms = 1e3 * Bin::rms(&bin.squared_position);
            assert!(rms <= limit_mm, "{id} {fault}: {row}");
        }
        // Named, and for most of the frames: track's summary line for the sensor.
        let named = printed
            .lines()
            .find(|l| l.contains(&format!("sensor {id}: dropped as an outlier in ")))
            .unwrap_or_else(|| panic!("{id} {fault} not named:\n{printed}"));
        let dropped: usize = named
            .split("outlier in ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap();
        let frames: usize = bins.values().map(|b| b.frames).sum();
        assert!(
            dropped as f64 >= 0.9 * frames as f64,
            "{id} {fault}: {named}"
        );
    }
}

/// The parameter groups docs/calibration.md's example estimates.
const ESTIMATE: &str = "sensor_field,strength,magnet_offset,board_height,direction,scale,row_field";
/// When the recording's second and third sweeps (tilts) begin (prepare.py's `SWEEPS`).
const SWEEPS: &str = "216 s,432 s";

/// `prepare.py --held-out FILE` (how the half kept out of the repository is judged: FILE's rows
/// tracked, the shared rows not in it calibrating) given the shared rows of odd grid columns
/// writes exactly the default split's files, and refuses a FILE that leaves nothing to calibrate.
#[test]
fn the_held_out_mode_of_prepare_is_the_default_split_when_given_its_evaluated_rows() {
    let dir = tempfile::tempdir().unwrap();
    let example = root().join("examples/permatracks-41");
    let shared = example.join("poses-half.csv");
    let mut reader = csv::Reader::from_path(&shared).unwrap();
    let headers = reader.headers().unwrap().clone();
    let x = headers.iter().position(|h| h == "mag_x0").unwrap();
    let odd = dir.path().join("odd-columns.csv");
    let mut writer = csv::Writer::from_path(&odd).unwrap();
    writer.write_record(&headers).unwrap();
    let mut written = 0;
    for record in reader.records() {
        let record = record.unwrap();
        // The grid's column: x about 3 + 30 xi mm (DATA.md).
        let xi = ((record[x].parse::<f64>().unwrap() * 1e3 - 3.0) / 30.0).round() as i64;
        if xi % 2 == 1 {
            writer.write_record(&record).unwrap();
            written += 1;
        }
    }
    writer.flush().unwrap();
    assert_eq!(written, 162);
    let default = dir.path().join("default");
    let held_out = dir.path().join("held-out");
    run(Command::new("python3")
        .arg(example.join("prepare.py"))
        .arg(&default));
    run(Command::new("python3")
        .arg(example.join("prepare.py"))
        .arg(&held_out)
        .arg("--held-out")
        .arg(&odd));
    for file in [
        "calibration.csv",
        "samples.csv",
        "truth.csv",
        "calibrated.toml",
    ] {
        let a = std::fs::read(default.join(file)).unwrap();
        let b = std::fs::read(held_out.join(file)).unwrap();
        assert!(
            a == b,
            "{file} differs between the default split and --held-out"
        );
    }
    let refused = Command::new("python3")
        .arg(example.join("prepare.py"))
        .arg(dir.path().join("none"))
        .arg("--held-out")
        .arg(&shared)
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(message.contains("none is left to calibrate"), "{message}");
}

/// `--sweeps` that cannot be applied is refused before any solve (exit 2, the flag and the bad
/// value or row named): rows without a `t`, times that do not increase, a sweep with too few
/// rows, a value that is not a time.
#[test]
fn sweeps_that_cannot_be_told_apart_are_refused_by_name() {
    let (dir, _) = calibrated();
    let work = dir.path();
    // The example's rows without their `t` column.
    let text = std::fs::read_to_string(work.join("calibration.csv")).unwrap();
    let untimed: String = text
        .lines()
        .map(|line| line.split_once(',').unwrap().1.to_string() + "\n")
        .collect();
    let scratch = tempfile::tempdir().unwrap();
    std::fs::write(scratch.path().join("untimed.csv"), untimed).unwrap();
    std::fs::copy(
        work.join("calibration.csv"),
        scratch.path().join("calibration.csv"),
    )
    .unwrap();
    for (measurements, sweeps, expected) in [
        ("untimed.csv", "216 s,432 s", "row 0 has no time"),
        ("calibration.csv", "432 s,216 s", "216 s is not after 432 s"),
        (
            "calibration.csv",
            "216 s,640 s",
            "sweep 3 (from 640 s) has 1 rows",
        ),
        ("calibration.csv", "216 s,soon", "--sweeps"),
    ] {
        let out = Command::new(exe())
            .current_dir(scratch.path())
            .args(["calibrate", "rig", "--config"])
            .arg(root().join("configs/permatracks-41.toml"))
            .args(["--measurements", measurements, "--averaged", "1"])
            .args(["--estimate", ESTIMATE, "--sweeps", sweeps])
            .args(["--out", "refused.toml"])
            .output()
            .unwrap();
        let message = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{sweeps}: {message}");
        assert!(message.contains(expected), "{sweeps}: {message}");
        assert!(!scratch.path().join("refused.toml").exists());
    }
}
