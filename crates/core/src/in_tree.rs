//! What the crates of this workspace register, by name and package, for a program that links
//! only some of them (a tracking program without the simulator). A rig file may hold sections
//! and drivers such a program does not need: one that a crate of the workspace owns is passed
//! over with a note naming that crate, while a name no crate here knows stays an error.
//! `crates/magtrack/tests/in_tree.rs` (the CLI links every crate) holds these lists to the
//! registries.

use crate::catalog::{self, PluginKind};
use crate::error::Invalid;
use crate::sensor::{DriverError, OpenContext, SampleSource, Sensor};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// The rig's top-level sections the workspace's crates register (`register_section!`), and
/// the package of each.
pub const SECTIONS: &[(&str, &str)] = &[
    ("estimator", "magtrack-tracker"),
    ("live", "magtrack-live"),
    ("simulation", "magtrack-sim"),
];

/// The sensor drivers the workspace's plugins register, and the package of each.
pub const DRIVERS: &[(&str, &str)] = &[
    ("phidget", "magtrack-phidget"),
    ("serial", "magtrack-serial"),
    ("simulated", "magtrack-simulated"),
];

/// The package of the workspace that registers section `key`, if one does.
pub fn section_package(key: &str) -> Option<&'static str> {
    SECTIONS.iter().find(|(k, _)| *k == key).map(|(_, p)| *p)
}

/// The package of the workspace that registers driver `name`, if one does.
pub fn driver_package(name: &str) -> Option<&'static str> {
    DRIVERS.iter().find(|(n, _)| *n == name).map(|(_, p)| *p)
}

/// What stands in for a driver whose crate the program did not link: the rig still loads (its
/// sensors' samples can be tracked), but the driver cannot be opened.
#[derive(Debug, Serialize, Deserialize)]
pub struct UnlinkedDriver {
    /// The driver's own type name.
    pub unlinked: String,
    /// Its options, as written (not checked: no crate here knows them).
    #[serde(flatten)]
    pub options: toml::Table,
}

/// The type name [`UnlinkedDriver`] is registered under.
pub const UNLINKED_DRIVER: &str = "unlinked-driver";

#[typetag::serde(name = "unlinked-driver")]
impl Sensor for UnlinkedDriver {
    fn open(&self, cx: &OpenContext) -> Result<Box<dyn SampleSource>, DriverError> {
        let _ = cx;
        Err(DriverError::new(unlinked_driver_message(&self.unlinked)))
    }

    fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
}

fn unlinked_driver_message(name: &str) -> String {
    format!(
        "the `{name}` driver belongs to {}, which this program does not link (add it as a dependency and call its `link()`)",
        driver_package(name).unwrap_or("another crate")
    )
}

/// The rig text with every driver that belongs to a crate of the workspace the program did not
/// link replaced by an [`UnlinkedDriver`], and a note for each. Unchanged (and borrowed) when
/// there is none; the rest of the text is kept as it was written, so errors still point at
/// their lines.
pub fn stand_in_for_unlinked_drivers<'t>(
    text: &'t str,
    table: &toml::Table,
    notes: &mut Vec<String>,
) -> Cow<'t, str> {
    let linked = catalog::names(PluginKind::Sensor);
    let unlinked: Vec<(usize, String, String)> = table
        .get("sensors")
        .and_then(toml::Value::as_array)
        .into_iter()
        .flatten()
        .enumerate()
        .filter_map(|(i, sensor)| {
            let name = sensor.get("driver")?.get("type")?.as_str()?;
            let id = sensor
                .get("id")
                .and_then(toml::Value::as_str)
                .unwrap_or("?");
            (!linked.contains(&name) && driver_package(name).is_some())
                .then(|| (i, id.to_string(), name.to_string()))
        })
        .collect();
    if unlinked.is_empty() {
        return Cow::Borrowed(text);
    }
    let Ok(mut doc) = text.parse::<toml_edit::DocumentMut>() else {
        return Cow::Borrowed(text);
    };
    let Some(sensors) = doc
        .get_mut("sensors")
        .and_then(toml_edit::Item::as_array_of_tables_mut)
    else {
        return Cow::Borrowed(text);
    };
    for (i, id, name) in &unlinked {
        let Some(driver) = sensors
            .get_mut(*i)
            .and_then(|s| s.get_mut("driver"))
            .and_then(toml_edit::Item::as_table_like_mut)
        else {
            continue;
        };
        driver.insert("type", toml_edit::value(UNLINKED_DRIVER));
        driver.insert("unlinked", toml_edit::value(name.as_str()));
        notes.push(format!(
            "sensor {id}: driver passed over: {}; its samples can still be tracked",
            unlinked_driver_message(name)
        ));
    }
    Cow::Owned(doc.to_string())
}
