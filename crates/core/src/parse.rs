//! Rig TOML deserialised with messages that name the file, the key path, the line and, for an
//! unknown plugin, the registered names of its kind and the nearest one.

use crate::catalog::{self, PluginKind};
use crate::error::{InputError, Invalid};
use std::path::Path;

/// Deserialises TOML text, reporting the key path and, for an unknown plugin, the registered names
/// of that kind and the nearest one.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    source: &Path,
) -> Result<T, InputError> {
    let deserializer = toml::Deserializer::new(text);
    serde_path_to_error::deserialize(deserializer).map_err(|error| {
        let path = error.path().to_string();
        let inner = error.into_inner();
        let mut message = inner.message().trim().to_string();
        if let Some(span) = inner.span() {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            message = format!("line {line}: {message}");
        }
        if path != "." && !path.is_empty() {
            message = format!("key `{path}`: {message}");
        }
        if let Some(hint) = plugin_hint(&path, inner.message()) {
            message.push_str(&hint);
        }
        InputError::Config {
            file: source.to_path_buf(),
            message,
        }
    })
}

/// Deserialises one section of a rig file kept as written (`[estimator]`). An error is a bad
/// value at its full key path within `section` (`estimator.process_noise.position`), quoting the
/// value as written and, for an unknown plugin, listing the registered names of that kind.
///
/// The table is handed over with its `type` first: a plugin's table is tagged by `type`, and
/// typetag reads the keys after a leading tag straight from the map, but buffers them otherwise,
/// which would lose the key path of every error inside.
pub fn parse_section<T: serde::de::DeserializeOwned>(
    section: &str,
    table: &toml::Table,
    source: &Path,
) -> Result<T, InputError> {
    let mut entries: Vec<(String, toml::Value)> = table.clone().into_iter().collect();
    entries.sort_by_key(|(key, _)| key != "type");
    let deserializer =
        serde::de::value::MapDeserializer::<_, toml::de::Error>::new(entries.into_iter());
    serde_path_to_error::deserialize(deserializer).map_err(|error| {
        let inner_path = match error.path().to_string().as_str() {
            "." => String::new(),
            inner => inner.to_string(),
        };
        let path = match inner_path.as_str() {
            "" => section.to_string(),
            inner => format!("{section}.{inner}"),
        };
        let inner = error.into_inner();
        // A plugin's own error reaches here as text (typetag erases it), with toml's "in `key`"
        // line after it: the key is in the path already.
        let text = inner.message();
        let text = text
            .split_once("\nin `")
            .map_or(text, |(message, _)| message);
        let mut message = text.trim().to_string();
        if let Some(hint) = plugin_hint(&path, text) {
            message.push_str(&hint);
        }
        InputError::Value {
            file: source.to_path_buf(),
            invalid: Invalid::new(
                path,
                written(table, &inner_path).unwrap_or_default(),
                message,
            ),
        }
    })
}

/// The value at the key path `key` within `table` (`process_noise.position`, `points[2]`) as
/// the file writes it: a string without its quotes, anything else as TOML. None when absent.
pub fn written(table: &toml::Table, key: &str) -> Option<String> {
    let mut value = toml::Value::Table(table.clone());
    for part in key.split('.').filter(|p| !p.is_empty()) {
        let mut pieces = part.split('[');
        let name = pieces.next().unwrap_or_default();
        if !name.is_empty() {
            value = value.get(name)?.clone();
        }
        for index in pieces {
            let index: usize = index.strip_suffix(']')?.parse().ok()?;
            value = value.get(index)?.clone();
        }
    }
    Some(match value {
        toml::Value::String(s) => s,
        other => other.to_string(),
    })
}

/// For an unknown `type = "..."`, lists the registered plugins of the kind the key path points to:
/// the path ends at the tag, or at the plugin's table when its tag was not its first key. An
/// unknown variant of any other key (`estimator.motion`) is no plugin's.
fn plugin_hint(path: &str, message: &str) -> Option<String> {
    let last = path.rsplit('.').next().unwrap_or(path);
    let last = last.split('[').next().unwrap_or(last);
    if !matches!(
        last,
        "type" | "model" | "driver" | "solver" | "calibration" | "estimator" | "sinks"
    ) {
        return None;
    }
    let wanted = message
        .strip_prefix("unknown variant `")?
        .split('`')
        .next()?;
    let kind = if path.contains("sinks") {
        PluginKind::Sink
    } else if path.contains("model") {
        PluginKind::FieldModel
    } else if path.contains("driver") {
        PluginKind::Sensor
    } else if path.contains("solver") {
        PluginKind::Solver
    } else if path.contains("calibrat") {
        PluginKind::Calibrator
    } else if path.contains("estimator") {
        PluginKind::Estimator
    } else {
        return None;
    };
    let names = catalog::names(kind);
    let mut hint = format!("; registered {} plugins: {}", kind.name(), names.join(", "));
    if let Some(nearest) = catalog::nearest(kind, wanted) {
        hint.push_str(&format!("; did you mean `{nearest}`?"));
    }
    Some(hint)
}
