//! A calibration file's per-sensor entries matched to the rig's sensors by id, for every stage
//! that reads one (`Calibrator::prepare` gets the rig's ids): an entry naming no rig sensor is
//! refused, and where the stage needs all of them, a rig sensor without an entry too. Each stage
//! words its own errors (it knows its file), through the closures, or takes [`not_in_the_rig`].

use crate::error::Invalid;
use std::path::Path;

/// The plain error of an entry of the file at `path` whose `id` is none of `sensor_ids`.
pub fn not_in_the_rig(path: &Path, sensor_ids: &[String], id: &str) -> Invalid {
    Invalid::new(
        "file",
        path.display(),
        format!(
            "sensor id {id:?} is not in the rig ({})",
            sensor_ids.join(", ")
        ),
    )
}

/// The rig index of each entry (file order). `unknown(k, id)` is the error for the first entry,
/// `k`-th in the file, whose `id` is none of `sensor_ids`.
pub fn sensor_of_each_entry<'a, E>(
    sensor_ids: &[String],
    entry_ids: impl IntoIterator<Item = &'a str>,
    unknown: impl FnOnce(usize, &str) -> E,
) -> Result<Vec<usize>, E> {
    let mut indices = Vec::new();
    for (k, id) in entry_ids.into_iter().enumerate() {
        match sensor_ids.iter().position(|s| s == id) {
            Some(index) => indices.push(index),
            None => return Err(unknown(k, id)),
        }
    }
    Ok(indices)
}

/// The entry of each rig sensor (rig order; the first of that id in the file), when every entry
/// names a rig sensor (else `unknown(k, id)` for the first that does not) and every rig sensor
/// has one (else `missing(id)` for the first rig sensor without).
pub fn entry_of_each_sensor<'a, E>(
    sensor_ids: &[String],
    entry_ids: impl IntoIterator<Item = &'a str>,
    unknown: impl FnOnce(usize, &str) -> E,
    missing: impl FnOnce(&str) -> E,
) -> Result<Vec<usize>, E> {
    let entry_ids: Vec<&str> = entry_ids.into_iter().collect();
    sensor_of_each_entry(sensor_ids, entry_ids.iter().copied(), unknown)?;
    let mut entries = Vec::with_capacity(sensor_ids.len());
    for id in sensor_ids {
        match entry_ids.iter().position(|e| e == id) {
            Some(k) => entries.push(k),
            None => return Err(missing(id)),
        }
    }
    Ok(entries)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> Vec<String> {
        ["a", "b", "c"].map(String::from).to_vec()
    }

    #[test]
    fn entries_go_to_their_sensors_and_the_first_stranger_is_named() {
        let named = |k: usize, id: &str| format!("{k}:{id}");
        assert_eq!(
            sensor_of_each_entry(&rig(), ["c", "a"], named),
            Ok(vec![2, 0])
        );
        assert_eq!(
            sensor_of_each_entry(&rig(), ["c", "x", "y"], named),
            Err("1:x".into())
        );
    }

    #[test]
    fn every_sensor_gets_its_first_entry_or_the_first_without_one_is_named() {
        let named = |k: usize, id: &str| format!("{k}:{id}");
        let missing = |id: &str| format!("missing {id}");
        let entries =
            |ids: &[&str]| entry_of_each_sensor(&rig(), ids.iter().copied(), named, missing);
        assert_eq!(entries(&["c", "a", "b", "a"]), Ok(vec![1, 2, 0]));
        assert_eq!(entries(&["c", "b"]), Err("missing a".into()));
        // A stranger is named before a missing sensor.
        assert_eq!(entries(&["c", "z"]), Err("1:z".into()));
    }
}
