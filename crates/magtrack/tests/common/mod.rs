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
