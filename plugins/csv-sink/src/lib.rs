//! Sinks `csv` and `stdout`: every pose in the poses CSV format of `magtrack track`
//! ([`Pose::CSV_COLUMNS`]), one row per magnet per frame, flushed as it is written so that a
//! reader following the file sees each pose at once. A tracker that `run` restarted appends to
//! the file its predecessor wrote.

#![warn(missing_docs)]

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::sink::{PoseSink, SinkConfig, Unready};
use magtrack_core::{Invalid, Pose, Rig};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::PathBuf;

/// Links this crate's plugins into a program that names nothing else of it. Never inlined, so
/// the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// `type = "csv"`: a file, created (or truncated) when tracking starts; a relative path is
/// relative to the working directory, like every output file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Csv {
    /// The file the poses are written to.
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
        CsvSink::open(Box::new(std::io::BufWriter::new(file)), rig, true)
    }

    /// Appends to what the tracker before wrote. Poses are flushed one by one, so a tracker
    /// killed mid-write leaves at most one partial line: it is cut off, so that the file stays
    /// a CSV whose every row is a whole pose. A file that is absent or empty starts afresh.
    fn reopen(&self, rig: &Rig) -> Result<Box<dyn PoseSink>, String> {
        let said = |e: std::io::Error| format!("{}: {e}", self.path.display());
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(&self.path)
            .map_err(said)?;
        let whole = whole_lines(&mut file).map_err(said)?;
        file.set_len(whole).map_err(said)?;
        CsvSink::open(Box::new(std::io::BufWriter::new(file)), rig, whole == 0)
    }
}

/// The length of `file` up to the end of its last whole line.
fn whole_lines(file: &mut std::fs::File) -> std::io::Result<u64> {
    use std::io::{Read, Seek, SeekFrom};
    let mut length = file.seek(SeekFrom::End(0))?;
    let mut block = [0u8; 4096];
    while length > 0 {
        let start = length.saturating_sub(block.len() as u64);
        let chunk = &mut block[..(length - start) as usize];
        file.seek(SeekFrom::Start(start))?;
        file.read_exact(chunk)?;
        if let Some(end) = chunk.iter().rposition(|&b| b == b'\n') {
            return Ok(start + end as u64 + 1);
        }
        length = start;
    }
    Ok(0)
}

#[typetag::serde(name = "stdout")]
impl SinkConfig for Stdout {
    fn open(&self, rig: &Rig) -> Result<Box<dyn PoseSink>, String> {
        CsvSink::open(Box::new(std::io::stdout()), rig, true)
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Sink,
    name: "csv",
    summary: "the poses CSV of `magtrack track` written to a file as the poses come (flushed per pose); a pose it cannot write is counted and fails the run",
    keys: &[KeyInfo { name: "path", kind: "path", default: "required", doc: "the file, created or truncated when tracking starts (appended to by a tracker that `run` restarted); relative to the working directory" }],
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
    /// A sink writing to `out`, which starts with the header when `header`.
    fn open(
        out: Box<dyn Write + Send>,
        rig: &Rig,
        header: bool,
    ) -> Result<Box<dyn PoseSink>, String> {
        let mut writer = csv::Writer::from_writer(out);
        if header {
            writer
                .write_record(Pose::CSV_COLUMNS)
                .map_err(|e| e.to_string())?;
        }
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

#[cfg(test)]
mod tests {
    use super::whole_lines;
    use std::io::Write;

    fn length_of_whole_lines(content: &[u8]) -> u64 {
        let mut file = tempfile::tempfile().unwrap();
        file.write_all(content).unwrap();
        whole_lines(&mut file).unwrap()
    }

    #[test]
    fn a_partial_last_line_is_cut_and_whole_lines_are_kept() {
        assert_eq!(length_of_whole_lines(b""), 0);
        assert_eq!(length_of_whole_lines(b"no newline yet"), 0);
        assert_eq!(length_of_whole_lines(b"t,x\n1,2\n"), 8);
        assert_eq!(length_of_whole_lines(b"t,x\n1,2\n3,"), 8);
        // A last line longer than one block read.
        let mut long = b"t,x\n".to_vec();
        long.extend(std::iter::repeat_n(b'9', 10_000));
        assert_eq!(length_of_whole_lines(&long), 4);
        long.push(b'\n');
        assert_eq!(length_of_whole_lines(&long), 10_005);
    }
}
