//! The `[estimator]` section of the rig file, owned here and kept as written: which estimator
//! turns frames into poses is resolved when one is built ([`estimator_config`](crate::estimator_config)),
//! so that `--estimator NAME` can swap the type and keep the keys that are its. The rig's own
//! estimator is resolved when the rig is checked, so that a bad section is refused on load.

use crate::estimator_config;
use magtrack_core::rig::Rig;
use magtrack_core::section::RigSection;
use magtrack_core::{InputError, Invalid};
use serde::Deserialize;

/// `[estimator]` as written; absent: frame-by-frame.
#[derive(Debug, Default, Deserialize)]
#[serde(transparent)]
pub struct EstimatorSection {
    pub table: Option<toml::Table>,
}

impl RigSection for EstimatorSection {
    const KEY: &'static str = "estimator";

    fn check(&self, rig: &Rig) -> Result<(), Invalid> {
        estimator_config(rig, None)
            .map(drop)
            .map_err(|error| self.invalid(error))
    }

    /// The estimator resolved: its type and every key, defaults filled in, SI.
    fn to_json(&self, rig: &Rig) -> serde_json::Value {
        match estimator_config(rig, None) {
            Ok(mut config) => {
                config.resolve_defaults(rig);
                serde_json::to_value(&*config).unwrap_or(serde_json::Value::Null)
            }
            // Not reached for a checked rig.
            Err(_) => serde_json::to_value(&self.table).unwrap_or(serde_json::Value::Null),
        }
    }
}

impl EstimatorSection {
    /// A resolution error as a check's: the key path out of the message ("key `estimator.type`:
    /// ..."; a filter's keys say "at `process_noise.position`: ..." inside), the value as written.
    fn invalid(&self, error: InputError) -> Invalid {
        let message = match error {
            InputError::Value { invalid, .. } => return invalid,
            other => other.to_string(),
        };
        let message = message
            .split_once("key `")
            .map_or(message.as_str(), |(_, rest)| rest);
        let (mut key, mut rest) = message.split_once("`: ").unwrap_or(("estimator", message));
        if let Some((inner, after)) = rest.strip_prefix("at `").and_then(|r| r.split_once("`: ")) {
            (key, rest) = (inner, after);
        }
        let key = key.strip_prefix("estimator.").unwrap_or(key);
        let key = if key == "estimator" { "" } else { key };
        Invalid::new(key, self.written(key), rest).within("estimator")
    }

    /// The value at `key` (dotted, within the section) as written, or "" when absent.
    fn written(&self, key: &str) -> String {
        let mut value = self.table.clone().map(toml::Value::Table);
        for part in key.split('.').filter(|p| !p.is_empty()) {
            value = value.and_then(|v| v.get(part).cloned());
        }
        match value {
            Some(toml::Value::String(s)) => s,
            Some(toml::Value::Table(_)) | None => String::new(),
            Some(other) => other.to_string(),
        }
    }
}

magtrack_core::register_section!(EstimatorSection);
