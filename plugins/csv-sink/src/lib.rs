//! Sinks `csv` and `stdout`: every pose in the poses CSV format of `magtrack track`
//! ([`Pose::CSV_COLUMNS`]), one row per magnet per frame, flushed as it is written so that a
//! reader following the file sees each pose at once.

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::sink::{PoseSink, SinkConfig, Unready};
use magtrack_core::{Invalid, Pose, Rig};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::PathBuf;

/// Links this crate's plugins into a program that names nothing else of it.
pub fn link() {}

/// `type = "csv"`: a file, created (or truncated) when tracking starts; a relative path is
/// relative to the working directory, like every output file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Csv {
    pub path: PathBuf,
}

/// `type = "stdout"`: the same on standard output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stdout {}

#[typetag::serde(name = "csv")]
impl SinkConfig for Csv {
    fn preflight(&self) -> Result<(), Unready> {
        let path = &self.path;
        if path.is_dir() {
            return Err(Unready::Invalid(Invalid::new(
                "path",
                path.display(),
                "is a folder: a CSV sink writes a file",
            )));
        }
        let folder = path.parent().filter(|f| !f.as_os_str().is_empty());
        if let Some(folder) = folder.filter(|f| !f.is_dir()) {
            return Err(Unready::Invalid(Invalid::new(
                "path",
                path.display(),
                format!("its folder {} does not exist", folder.display()),
            )));
        }
        Ok(())
    }

    fn open(&self, rig: &Rig) -> Result<Box<dyn PoseSink>, String> {
        let file = std::fs::File::create(&self.path)
            .map_err(|e| format!("{}: {e}", self.path.display()))?;
        CsvSink::open(Box::new(std::io::BufWriter::new(file)), rig)
    }
}

#[typetag::serde(name = "stdout")]
impl SinkConfig for Stdout {
    fn open(&self, rig: &Rig) -> Result<Box<dyn PoseSink>, String> {
        CsvSink::open(Box::new(std::io::stdout()), rig)
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Sink,
    name: "csv",
    summary: "the poses CSV of `magtrack track` written to a file as the poses come (flushed per pose); a pose it cannot write is counted and fails the run",
    keys: &[KeyInfo { name: "path", kind: "path", default: "required", doc: "the file, created or truncated when tracking starts; relative to the working directory" }],
    example: "path = \"poses.csv\"",
}

magtrack_core::register_plugin! {
    kind: PluginKind::Sink,
    name: "stdout",
    summary: "the poses CSV of `magtrack track` on standard output",
    keys: &[],
    example: "",
}

/// An open CSV sink.
struct CsvSink {
    /// Boxed: the writer with its buffer is several hundred bytes.
    writer: Box<csv::Writer<Box<dyn Write + Send>>>,
    /// The magnets' ids, rig order: the `magnet` column.
    ids: Vec<String>,
    lost: u64,
}

impl CsvSink {
    fn open(out: Box<dyn Write + Send>, rig: &Rig) -> Result<Box<dyn PoseSink>, String> {
        let mut writer = csv::Writer::from_writer(out);
        writer
            .write_record(Pose::CSV_COLUMNS)
            .map_err(|e| e.to_string())?;
        Ok(Box::new(CsvSink {
            writer: Box::new(writer),
            ids: rig.magnets.iter().map(|m| m.id.clone()).collect(),
            lost: 0,
        }))
    }
}

impl PoseSink for CsvSink {
    fn send(&mut self, pose: &Pose) -> Result<(), String> {
        let written = self
            .writer
            .write_record(pose.csv_record(&self.ids[pose.magnet]))
            .map_err(|e| e.to_string())
            .and_then(|()| self.writer.flush().map_err(|e| e.to_string()));
        match written {
            Ok(()) => Ok(()),
            Err(e) => {
                self.lost += 1;
                // Said once: one line per pose would bury everything else on stderr.
                match self.lost {
                    1 => Err(format!(
                        "CSV: {e}; this and every later pose it cannot write are lost (counted in the summary)"
                    )),
                    _ => Ok(()),
                }
            }
        }
    }

    fn lost(&self) -> u64 {
        self.lost
    }
}
