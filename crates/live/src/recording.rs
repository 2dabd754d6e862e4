//! Recordings: the sample stream, lossless, with the rig it came from. Layout: the 8 bytes
//! `MTREC01\n`, the rig file's text as a little-endian u64 length and UTF-8 bytes, then one
//! 48-byte record per sample: sensor u32, reserved u32, sequence u64, t_ns u64, bx by bz f64, all
//! little-endian (the f64 bits as they were: nothing is rounded).

use magtrack_ipc::SamplePayload;
use magtrack_payload::sample_codec::{decode_sample, encode_sample, SAMPLE_BYTES};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

/// The header's first 8 bytes, naming this version of the layout.
pub const MAGIC: &[u8; 8] = b"MTREC01\n";
/// What every version of the header starts with: a file that starts so is a recording, of this
/// version or not, never a CSV.
const FAMILY: &[u8; 5] = b"MTREC";
const RECORD: usize = SAMPLE_BYTES;
/// The longest rig text a recording holds, bytes: a longer length field is a corrupt file, not a
/// rig (a rig file is a few kB).
pub const MAX_RIG_TEXT: usize = 16 << 20;

/// Whether `path` starts like a recording (of any version: [`Recording::read`] says which).
pub fn is_recording(path: &Path) -> bool {
    let mut head = [0u8; 5];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|_| &head == FAMILY)
}

/// Writes a recording: the header on [`RecordingWriter::create`], then one record per sample.
pub struct RecordingWriter {
    out: BufWriter<std::fs::File>,
    /// Samples written so far.
    pub samples: u64,
}

impl RecordingWriter {
    /// Creates (or truncates) the recording at `path` and writes its header with `rig_text`.
    /// Refuses, before touching `path`, a rig text longer than a reader takes.
    pub fn create(path: &Path, rig_text: &str) -> std::io::Result<Self> {
        if rig_text.len() > MAX_RIG_TEXT {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "the rig text is {} bytes, over the {MAX_RIG_TEXT} a recording holds",
                    rig_text.len()
                ),
            ));
        }
        let mut out = BufWriter::new(std::fs::File::create(path)?);
        out.write_all(MAGIC)?;
        out.write_all(&(rig_text.len() as u64).to_le_bytes())?;
        out.write_all(rig_text.as_bytes())?;
        Ok(RecordingWriter { out, samples: 0 })
    }

    /// Appends `s` as one 48-byte record (buffered: on disk by [`RecordingWriter::finish`]).
    pub fn write(&mut self, s: &SamplePayload) -> std::io::Result<()> {
        self.samples += 1;
        self.out.write_all(&encode_sample(s))
    }

    /// Flushes the file; returns the number of samples written.
    pub fn finish(mut self) -> std::io::Result<u64> {
        self.out.flush()?;
        Ok(self.samples)
    }
}

/// A recording read back.
pub struct Recording {
    /// The text of the rig file the samples were recorded with.
    pub rig_text: String,
    /// The samples in the order they were written (a last record cut short is left out).
    pub samples: Vec<SamplePayload>,
}

impl Recording {
    /// Reads the recording at `path`. The error says what is wrong with it, not which file: the
    /// caller's error names the file (once).
    pub fn read(path: &Path) -> Result<Recording, String> {
        let fail = |what: &str| what.to_owned();
        let mut input =
            BufReader::new(std::fs::File::open(path).map_err(|e| fail(&e.to_string()))?);
        let mut head = [0u8; 16];
        input
            .read_exact(&mut head)
            .map_err(|_| fail("too short to be a recording"))?;
        if &head[..8] != MAGIC {
            let seen: String = head[..8].escape_ascii().to_string();
            return Err(fail(&format!(
                "not a recording this magtrack reads: header {seen:?}, expected \"MTREC01\\n\" (another version, or a damaged file)"
            )));
        }
        let length = u64::from_le_bytes(head[8..16].try_into().unwrap());
        if length > MAX_RIG_TEXT as u64 {
            return Err(fail(&format!(
                "the embedded rig's length is {length} bytes, over the {MAX_RIG_TEXT} a recording holds (a damaged file)"
            )));
        }
        let mut text = vec![0u8; length as usize];
        input
            .read_exact(&mut text)
            .map_err(|_| fail("the embedded rig is cut short"))?;
        let rig_text =
            String::from_utf8(text).map_err(|_| fail("the embedded rig is not UTF-8"))?;
        let mut rest = Vec::new();
        input
            .read_to_end(&mut rest)
            .map_err(|e| fail(&e.to_string()))?;
        if rest.len() % RECORD != 0 {
            crate::say!(
                "magtrack: {}: the last record is cut short ({} bytes); ignored",
                path.display(),
                rest.len() % RECORD
            );
        }
        let samples = rest
            .chunks_exact(RECORD)
            .map(|r| decode_sample(r).expect("a chunk of RECORD bytes is one sample"))
            .collect();
        Ok(Recording { rig_text, samples })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_bit_for_bit() {
        let path = std::env::temp_dir().join(format!("magtrack-rec-{}.mtrec", std::process::id()));
        let samples = [
            SamplePayload {
                sensor: 1,
                reserved: 0,
                sequence: 7,
                t_ns: 1_797_000_000_123_456_789,
                field: [1e-5 / 3.0, -f64::MIN_POSITIVE, 0.1 + 0.2],
            },
            SamplePayload {
                sensor: 0,
                reserved: 0,
                sequence: 8,
                t_ns: 5,
                field: [0.0, -0.0, 1.0],
            },
        ];
        let mut w = RecordingWriter::create(&path, "name = \"x\"\n").unwrap();
        for s in &samples {
            w.write(s).unwrap();
        }
        assert_eq!(w.finish().unwrap(), 2);
        assert!(is_recording(&path));
        let back = Recording::read(&path).unwrap();
        assert_eq!(back.rig_text, "name = \"x\"\n");
        assert_eq!(back.samples.len(), 2);
        for (a, b) in back.samples.iter().zip(&samples) {
            assert_eq!(a.field.map(f64::to_bits), b.field.map(f64::to_bits));
            assert_eq!(
                (a.sensor, a.sequence, a.t_ns),
                (b.sensor, b.sequence, b.t_ns)
            );
        }
        std::fs::remove_file(path).ok();
    }

    fn temp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("magtrack-rec-{name}-{}.mtrec", std::process::id()))
    }

    #[test]
    fn a_rig_text_over_the_cap_is_refused_before_the_file_is_made() {
        let path = temp("long");
        let text = "#".repeat(MAX_RIG_TEXT + 1);
        let error = RecordingWriter::create(&path, &text).err().unwrap();
        assert!(error.to_string().contains("over the"), "{error}");
        assert!(!path.exists());
    }

    #[test]
    fn a_length_over_the_cap_or_another_version_is_refused() {
        let path = temp("bad");
        let mut bytes = MAGIC.to_vec();
        bytes.extend((MAX_RIG_TEXT as u64 + 1).to_le_bytes());
        bytes.extend([0u8; 96]);
        std::fs::write(&path, &bytes).unwrap();
        let error = Recording::read(&path).err().unwrap();
        assert!(error.contains("16777217 bytes"), "{error}");

        bytes[..8].copy_from_slice(b"MTREC02\n");
        std::fs::write(&path, &bytes).unwrap();
        assert!(
            is_recording(&path),
            "a recording of another version is no CSV"
        );
        let error = Recording::read(&path).err().unwrap();
        assert!(
            error.contains("MTREC02") && error.contains("expected"),
            "{error}"
        );
        std::fs::remove_file(path).ok();
    }
}
