//! Shared set-up for the cross-crate tests.
#![allow(dead_code)]

pub mod exact_models;

use magtrack_core::Rig;
use std::path::{Path, PathBuf};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// A rig from TOML text (plugins linked first).
pub fn rig(text: &str) -> Rig {
    magtrack::plugins::link();
    Rig::parse(text, Path::new("<test>")).unwrap_or_else(|e| panic!("{e}"))
}

/// One sensor at the origin, seed magnet along z, `noise` white noise, `solver` table.
pub fn one_sensor(noise: &str, resolution: &str, solver: &str) -> String {
    format!(
        r#"
name = "test"
[[magnets]]
position = [0, 0, 0.1]
model = {{ type = "dipole", moment = "1.04 A m^2" }}
[[sensors]]
id = "s"
position = [0, 0, 0]
noise = {{ white = "{noise}", resolution = "{resolution}" }}
driver = {{ type = "simulated" }}
[solver]
{solver}
"#
    )
}

/// A Python that imports magpylib: `$MAGTRACK_PYTHON`, the project's `.venv` (what
/// `tests/setup.sh` makes), or `python3`.
fn python_with_magpylib() -> Option<String> {
    let candidates = std::env::var("MAGTRACK_PYTHON").into_iter().chain([
        root()
            .join(".venv/bin/python")
            .to_string_lossy()
            .into_owned(),
        "python3".into(),
    ]);
    candidates.into_iter().find(|python| {
        std::process::Command::new(python)
            .args(["-c", "import magpylib"])
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// Runs the reference script `tests/reference/<script>` under magpylib with `request` (JSON) on
/// its stdin and returns its JSON answer. Without a Python that has magpylib the test fails,
/// saying how to install it: a comparison skipped in silence would pass without comparing.
pub fn magpylib(script: &str, request: &serde_json::Value) -> serde_json::Value {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let python = python_with_magpylib().unwrap_or_else(|| {
        panic!(
            "no Python with magpylib, the reference this test compares against: run \
             `bash tests/setup.sh` (it makes .venv), or set MAGTRACK_PYTHON to a Python that has it"
        )
    });
    let mut child = Command::new(&python)
        .arg(root().join("tests/reference").join(script))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(request.to_string().as_bytes())
        .unwrap();
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "{script} failed");
    let answer: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    eprintln!("magpylib {}", answer["version"]);
    answer
}
