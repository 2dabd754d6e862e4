//! The TOML files a calibration command writes and a calibration stage reads back: one way to
//! read them (file, key path and line in every error, as for the rig file) and one to write them
//! (a commented header saying what the file is, then the values).

use crate::error::InputError;
use crate::rig::parse_toml;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::Path;

/// Reads and deserialises a TOML data file. The schema's own checks are the caller's.
pub fn read_toml<T: DeserializeOwned>(path: &Path) -> Result<T, InputError> {
    let text = std::fs::read_to_string(path).map_err(|e| InputError::io(path, e))?;
    parse_toml(&text, path)
}

/// Writes `value` as TOML after `header`, each of whose lines becomes a `#` comment.
pub fn write_toml<T: Serialize>(path: &Path, header: &str, value: &T) -> Result<(), InputError> {
    let body = toml::to_string(value).map_err(|e| InputError::Data {
        file: path.to_path_buf(),
        message: format!("cannot be written as TOML: {e}"),
    })?;
    let mut text = String::new();
    for line in header.lines() {
        text.push_str(if line.is_empty() { "#" } else { "# " });
        text.push_str(line);
        text.push('\n');
    }
    if !header.is_empty() {
        text.push('\n');
    }
    text.push_str(&body);
    std::fs::write(path, text).map_err(|e| InputError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Entry {
        id: String,
        field: [f64; 3],
    }

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        sensors: Vec<Entry>,
    }

    fn dir() -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("magtrack-data-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn what_is_written_reads_back_with_its_header_as_comments() {
        let path = dir().join("round-trip.toml");
        let file = File {
            sensors: vec![Entry {
                id: "s0".into(),
                field: [1e-5, -2.5e-6, 0.0],
            }],
        };
        write_toml(&path, "what this is\n\nunits: T", &file).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.starts_with("# what this is\n#\n# units: T\n\n"),
            "{text}"
        );
        assert_eq!(read_toml::<File>(&path).unwrap(), file);
    }

    #[test]
    fn a_bad_key_is_named_with_its_file_and_line() {
        let path = dir().join("bad-key.toml");
        std::fs::write(&path, "[[sensors]]\nid = \"s0\"\nfeild = [0.0, 0.0, 0.0]\n").unwrap();
        let message = read_toml::<File>(&path).unwrap_err().to_string();
        assert!(message.contains("bad-key.toml"), "{message}");
        assert!(message.contains("sensors[0]"), "{message}");
        assert!(message.contains("line 3"), "{message}");
        assert!(message.contains("feild"), "{message}");
    }

    #[test]
    fn a_missing_file_is_named() {
        let path = dir().join("absent.toml");
        let message = read_toml::<File>(&path).unwrap_err().to_string();
        assert!(message.contains("absent.toml"), "{message}");
    }
}
