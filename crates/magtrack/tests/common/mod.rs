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
