//! Rig TOML deserialised with messages that name the file, the key path, the line and, for an
//! unknown plugin, the registered names of its kind and the nearest one.

use crate::catalog::{self, PluginKind};
use crate::error::InputError;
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

/// Deserialises one section of a rig file kept as written (`[estimator]`), reporting the file,
/// the key path within `section` and, for an unknown plugin, the registered names of that kind.
pub fn parse_section<T: serde::de::DeserializeOwned>(
    section: &str,
    table: &toml::Table,
    source: &Path,
) -> Result<T, InputError> {
    serde_path_to_error::deserialize(toml::Value::Table(table.clone())).map_err(|error| {
        let path = match error.path().to_string().as_str() {
            "." | "" => section.to_string(),
            inner => format!("{section}.{inner}"),
        };
        let inner = error.into_inner();
        let mut message = format!("key `{path}`: {}", inner.message().trim());
        if let Some(hint) = plugin_hint(&path, inner.message()) {
            message.push_str(&hint);
        }
        InputError::Config {
            file: source.to_path_buf(),
            message,
        }
    })
}

/// For an unknown `type = "..."`, lists the registered plugins of the kind the key path points to.
fn plugin_hint(path: &str, message: &str) -> Option<String> {
    let wanted = message
        .strip_prefix("unknown variant `")?
        .split('`')
        .next()?;
    let kind = if path.contains("model") {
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
