//! What the command-line tests share: running the binary, the configs folder, its output as text.
#![allow(dead_code)] // each test file uses its own part

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `magtrack args` in `dir` to its end.
pub fn magtrack(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_magtrack"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("magtrack runs")
}

/// The rigs in the tree.
pub fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Runs `magtrack args` in `dir`, asserts it succeeds, and returns its standard output.
pub fn ok(args: &[&str], dir: &Path) -> String {
    let out = magtrack(args, dir);
    assert!(out.status.success(), "{args:?}: {}", text(&out.stderr));
    text(&out.stdout)
}

/// A JSON file a run wrote.
pub fn json_file(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The simulated driver with sensor errors injected: scale, non-orthogonality, hard iron and
/// mount errors, as the calibration tests recover them.
pub const INJECTED_DRIVER: &str = "driver = { type = \"simulated\", scale = [1.01, 0.99, 1.02], non_orthogonality = [0.01, -0.005, 0.008], bias = [\"20 mG\", \"-10 mG\", \"5 mG\"], position_error = [\"-0.47 mm\", \"-0.08 mm\", \"0.56 mm\"], rotation_error = [\"-0.08 deg\", \"0.33 deg\", \"-0.07 deg\"] }";

/// `magtrack calibrate rig --config CONFIG --measurements data/pegboard.csv --out OUT` in `dir`
/// (the peg-board data `simulate --emit-calibration-data data` writes): its standard output.
pub fn calibrate_rig(dir: &Path, config: &str, out: &str) -> String {
    ok(
        &[
            "calibrate",
            "rig",
            "--config",
            config,
            "--measurements",
            "data/pegboard.csv",
            "--out",
            out,
        ],
        dir,
    )
}

/// Runs magtrack on a config and expects exit 2 with every `needle` in the message.
pub fn expect_input_error(args: &[&str], dir: &Path, needles: &[&str]) {
    let out = magtrack(args, dir);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "args {args:?}: stderr {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for needle in needles {
        assert!(stderr.contains(needle), "expected {needle:?} in: {stderr}");
    }
}

/// The two-sensor config with one substitution applied, written into `dir`.
pub fn edited(dir: &Path, name: &str, from: &str, to: &str) -> String {
    let original = std::fs::read_to_string(configs().join("seed-two-sensors.toml")).unwrap();
    assert!(original.contains(from), "{from:?} not in the config");
    let path = dir.join(name);
    std::fs::write(&path, original.replacen(from, to, 1)).unwrap();
    path.to_string_lossy().into_owned()
}
