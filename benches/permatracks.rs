//! The worked example on the real 41-sensor permatracks board (`examples/permatracks-41/`), as
//! `docs/calibration.md` runs it: `calibrate rig` with that page's groups, `--learn-noise` and the
//! recording's sweeps (250
//! parameters, 19 926 residuals), then `track` of the 162 evaluated frames on the calibrated rig.
//! The rows are split by the example's own `prepare.py` into a temporary folder first.

use criterion::{criterion_group, criterion_main, Criterion};
use magtrack::cli::{CalibrateCommand, Cli, Command};
use std::path::{Path, PathBuf};
use std::process;

/// `docs/calibration.md`'s `magtrack calibrate rig` of the board.
fn calibrate(root: &Path, work: &Path) -> Cli {
    Cli {
        command: Command::Calibrate {
            what: CalibrateCommand::Rig {
                config: Some(root.join("configs/permatracks-41.toml")),
                measurements: work.join("calibration.csv"),
                averaged: 1,
                background_averaged: None,
                solver: None,
                estimate:
                    "sensor_field,strength,magnet_offset,board_height,direction,scale,row_field"
                        .split(',')
                        .map(String::from)
                        .collect(),
                sweeps: vec!["216 s".into(), "432 s".into()],
                learn_noise: true,
                out: work.join("calibration.toml"),
            },
        },
    }
}

/// `docs/calibration.md`'s `magtrack track` of the evaluated frames on the calibrated rig.
fn track(work: &Path) -> Cli {
    Cli {
        command: Command::Track {
            config: Some(work.join("calibrated.toml")),
            samples: work.join("samples.csv"),
            out: Some(work.join("poses.csv")),
        },
    }
}

fn permatracks(c: &mut Criterion) {
    magtrack::plugins::link();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let work = tempfile::tempdir().unwrap();
    let status = process::Command::new("python3")
        .arg(root.join("examples/permatracks-41/prepare.py"))
        .arg(work.path())
        .stdout(process::Stdio::null())
        .status()
        .expect("python3 runs examples/permatracks-41/prepare.py");
    assert!(status.success(), "prepare.py failed: {status}");
    let work = work.path();

    let mut group = c.benchmark_group("permatracks_41");
    group.sample_size(10);
    group.bench_function("calibrate_rig_learn_noise", |b| {
        b.iter(|| magtrack::commands::run(calibrate(&root, work)).unwrap())
    });
    // `track` reads the calibration the last run wrote.
    group.bench_function("track_162_frames", |b| {
        b.iter(|| magtrack::commands::run(track(work)).unwrap())
    });
    group.finish();
}

criterion_group!(benches, permatracks);
criterion_main!(benches);
