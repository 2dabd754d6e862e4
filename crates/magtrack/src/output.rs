//! Where results go: a fresh folder per run, named in the output.

use crate::error::{CliError, InputError};
use std::path::{Path, PathBuf};

/// `requested`, created if needed; else the first free `./magtrack-<what>-<rig>-NNN`.
pub fn output_dir(requested: Option<&Path>, what: &str, rig: &str) -> Result<PathBuf, CliError> {
    let dir = match requested {
        Some(dir) => dir.to_path_buf(),
        None => {
            let safe: String = rig
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect();
            (1..10_000)
                .map(|n| PathBuf::from(format!("magtrack-{what}-{safe}-{n:03}")))
                .find(|p| !p.exists())
                .ok_or_else(|| CliError::runtime("no free output folder name; pass --out"))?
        }
    };
    std::fs::create_dir_all(&dir).map_err(|e| InputError::io(&dir, e))?;
    Ok(dir)
}

/// A CSV writer on a file, or on stdout when no path is given; a failed write (a full disk, a
/// closed pipe) names where it was going.
pub fn csv_writer(path: Option<&Path>) -> Result<csv::Writer<Box<dyn std::io::Write>>, CliError> {
    let sink: Box<dyn std::io::Write> = match path {
        Some(p) => Box::new(Named {
            name: p.display().to_string(),
            inner: std::fs::File::create(p).map_err(|e| InputError::io(p, e))?,
        }),
        None => Box::new(Named {
            name: "standard output".into(),
            inner: std::io::stdout().lock(),
        }),
    };
    Ok(csv::Writer::from_writer(sink))
}

/// Writes to `inner`, each error naming `name`.
struct Named<W> {
    name: String,
    inner: W,
}

impl<W> Named<W> {
    fn named(&self, e: std::io::Error) -> std::io::Error {
        std::io::Error::new(e.kind(), format!("writing {}: {e}", self.name))
    }
}

impl<W: std::io::Write> std::io::Write for Named<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf).map_err(|e| self.named(e))
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush().map_err(|e| self.named(e))
    }
}
