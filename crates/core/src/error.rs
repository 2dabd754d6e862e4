//! Errors at the edges: what was wrong, where (file, key path or line) and with which value.

use std::fmt;
use std::path::PathBuf;

/// A bad value found while checking a config: the key path below the checked item and the value.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    /// The dotted key path of the bad value (`sensors[0].noise.white`), relative to the checked
    /// item until [`Invalid::within`] prefixes it; empty for the item itself.
    pub key: String,
    /// The bad value as the message shows it: as written, or in SI with its unit (`""`,
    /// `-3e-7 T`, `missing`).
    pub value: String,
    /// Why the value is bad, for a person (`must be positive`).
    pub message: String,
}

impl Invalid {
    /// A bad `value` at the key path `key`, and `message` saying why.
    pub fn new(
        key: impl Into<String>,
        value: impl fmt::Display,
        message: impl Into<String>,
    ) -> Self {
        Invalid {
            key: key.into(),
            value: value.to_string(),
            message: message.into(),
        }
    }

    /// Prefixes the key with the path of the item it was found in.
    pub fn within(mut self, prefix: &str) -> Self {
        self.key = if self.key.is_empty() {
            prefix.to_string()
        } else {
            format!("{prefix}.{}", self.key)
        };
        self
    }
}

/// Checks that a config value, when given, is positive and finite.
pub fn positive(key: &str, value: Option<f64>) -> Result<(), Invalid> {
    match value {
        Some(v) if !(v > 0.0 && v.is_finite()) => Err(Invalid::new(key, v, "must be positive")),
        _ => Ok(()),
    }
}

/// Every error a user can cause. All of them exit with status 2.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// A config file that does not parse or does not match the schema.
    #[error("{}: {message}", file.display())]
    Config {
        /// The config file, as its path was given.
        file: PathBuf,
        /// What is wrong, with the key path and line where known.
        message: String,
    },
    /// A config that parses but holds a bad value.
    #[error("{}: key `{}`: {} (value: {})", file.display(), invalid.key, invalid.message, invalid.value)]
    Value {
        /// The config file, as its path was given.
        file: PathBuf,
        /// The bad value, its key path from the top of the file.
        invalid: Invalid,
    },
    /// A data file (CSV) that cannot be used at all.
    #[error("{}: {message}", file.display())]
    Data {
        /// The data file, as its path was given.
        file: PathBuf,
        /// Why it cannot be used.
        message: String,
    },
    /// A file or folder that could not be read, written or created.
    #[error("{}: {source}", file.display())]
    Io {
        /// The file or folder, as its path was given.
        file: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

impl InputError {
    /// An [`InputError::Io`]: `source` happened on `file`.
    pub fn io(file: impl Into<PathBuf>, source: std::io::Error) -> Self {
        InputError::Io {
            file: file.into(),
            source,
        }
    }
}
