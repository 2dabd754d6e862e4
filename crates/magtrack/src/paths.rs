//! Outputs that would destroy inputs: a file given both as an input and as `--out` is truncated
//! before it is read, so every verb that writes a file refuses that first (compared as the same
//! file on disk, so links and `./` spellings count), and a recording is replaced only when told.

use crate::error::InputError;
use magtrack_core::Invalid;
use std::path::Path;

/// Whether `a` and `b` name one existing file.
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (std::fs::metadata(a), std::fs::metadata(b)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Refuses `--out out` when it is one of `inputs` (flag, path), naming both.
pub fn refuse_output_over_input(
    out: Option<&Path>,
    inputs: &[(&str, Option<&Path>)],
) -> Result<(), InputError> {
    let Some(out) = out else { return Ok(()) };
    for (flag, input) in inputs {
        if let Some(input) = input.filter(|input| same_file(input, out)) {
            return Err(InputError::Value {
                file: out.to_path_buf(),
                invalid: Invalid::new(
                    "--out",
                    out.display(),
                    format!(
                        "is the input {flag} {}: writing it would destroy it before it is read; choose another output",
                        input.display()
                    ),
                ),
            });
        }
    }
    Ok(())
}

/// Refuses to replace an existing file unless `force`.
pub fn refuse_replacing(out: &Path, force: bool, what: &str) -> Result<(), InputError> {
    if force || !out.exists() {
        return Ok(());
    }
    Err(InputError::Value {
        file: out.to_path_buf(),
        invalid: Invalid::new(
            "--out",
            out.display(),
            format!("{what} already exists; pass --force to replace it"),
        ),
    })
}
