//! The background field (the Earth's, the room's): the seed study averages 10 s per sensor with
//! the magnet away and subtracts it from every later reading. The stage either learns it from the
//! start of each sensor's stream (`window`) or takes stored values (`file`, written by
//! `magtrack calibrate background`).

#![warn(missing_docs)]

use magtrack_core::average::WindowMean;
use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::sensor_entries::{not_in_the_rig, sensor_of_each_entry};
use magtrack_core::units::Time;
use magtrack_core::{data_file, Calibrator, InputError, Invalid};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// A stored background: one field per sensor id, tesla, sensor frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackgroundFile {
    /// The calibration stages (type names, in order) whose corrections the averaged readings had
    /// been through: the background is in their output's domain. Absent in files from before
    /// this was recorded; such a file is taken as it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned_after: Option<Vec<String>>,
    /// One entry per sensor (`[[sensors]]`), each id at most once.
    pub sensors: Vec<StoredBackground>,
}

/// One sensor's stored background: the mean of its readings over a window with the magnet away.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoredBackground {
    /// The sensor's id, as in the rig config.
    pub id: String,
    /// Mean field over the window, T, sensor frame.
    pub field: [f64; 3],
    /// Per-axis standard deviation of the samples, T.
    pub std: [f64; 3],
    /// Samples averaged.
    pub samples: usize,
    /// Window length, s.
    pub window: f64,
}

impl BackgroundFile {
    /// Reads a file and refuses a value that is not finite: subtracted from every reading, one
    /// NaN makes every frame NaN.
    pub fn read(path: &Path) -> Result<BackgroundFile, InputError> {
        let file: BackgroundFile = data_file::read_toml(path)?;
        let mut ids = std::collections::HashSet::new();
        for (k, s) in file.sensors.iter().enumerate() {
            // A second table for one sensor would silently replace the first.
            if !ids.insert(s.id.as_str()) {
                return Err(InputError::Data {
                    file: path.to_path_buf(),
                    message: format!("key `sensors[{k}].id`: sensor id {:?} appears twice", s.id),
                });
            }
            for (key, values) in [("field", &s.field), ("std", &s.std)] {
                if !values.iter().all(|v| v.is_finite()) {
                    return Err(InputError::Data {
                        file: path.to_path_buf(),
                        message: format!(
                            "key `sensors[{k}].{key}` (sensor {:?}): {values:?} is not finite",
                            s.id
                        ),
                    });
                }
            }
        }
        Ok(file)
    }

    /// Writes the file as TOML, with a header line saying what it holds.
    pub fn write(&self, path: &Path) -> Result<(), InputError> {
        data_file::write_toml(
            path,
            "Background field per sensor (T, sensor frame), written by magtrack calibrate background",
            self,
        )
    }
}

/// The `background` calibration stage.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Background {
    /// Learn the background from the first `window` of each sensor's stream (magnet away).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<Time>,
    /// Or take it from a file written by `magtrack calibrate background`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Per sensor (rig order): the background once known, and the running mean while learning.
    #[serde(skip)]
    state: Vec<SensorState>,
    #[serde(skip)]
    from_file: bool,
    /// What the stored file says it was learned after.
    #[serde(skip)]
    learned_after: Option<Vec<String>>,
    /// Rig sensors a stored file does not name: their readings pass uncorrected, which the
    /// stage's description says.
    #[serde(skip)]
    uncorrected: Vec<String>,
}

#[derive(Debug, Clone, Default)]
struct SensorState {
    value: Option<Vector3<f64>>,
    learning: WindowMean,
}

magtrack_core::register_plugin! {
    kind: PluginKind::Calibrator,
    name: "background",
    summary: "background field per sensor, averaged over a stationary window at the start of the stream or stored, then subtracted",
    keys: &[
        KeyInfo { name: "window", kind: "time", default: "none", doc: "learn from the first window of each sensor's samples (the seed study: 10 s, magnet away)" },
        KeyInfo { name: "file", kind: "path", default: "none", doc: "stored background from `magtrack calibrate background`" },
    ],
    example: "",
}

#[typetag::serde(name = "background")]
impl Calibrator for Background {
    fn instance(&self) -> Box<dyn Calibrator> {
        let mut fresh = self.clone();
        if !fresh.from_file {
            for s in &mut fresh.state {
                *s = SensorState::default();
            }
        }
        Box::new(fresh)
    }

    fn prepare(&mut self, sensor_ids: &[String], base_dir: &Path) -> Result<(), Invalid> {
        self.state = vec![SensorState::default(); sensor_ids.len()];
        match (&self.window, &self.file) {
            (Some(_), Some(_)) | (None, None) => {
                return Err(Invalid::new("window", "", "give either window or file"));
            }
            (Some(window), None) => {
                if window.si.is_nan() || window.si <= 0.0 {
                    return Err(Invalid::new(
                        "window",
                        format!("{} s", window.si),
                        "must be positive",
                    ));
                }
            }
            (None, Some(file)) => {
                let path = base_dir.join(file);
                let stored = BackgroundFile::read(&path)
                    .map_err(|e| Invalid::new("file", path.display(), e.to_string()))?;
                let indices = sensor_of_each_entry(
                    sensor_ids,
                    stored.sensors.iter().map(|entry| entry.id.as_str()),
                    |_, id| not_in_the_rig(&path, sensor_ids, id),
                )?;
                for (entry, index) in stored.sensors.iter().zip(indices) {
                    self.state[index].value = Some(Vector3::from(entry.field));
                }
                self.uncorrected = sensor_ids
                    .iter()
                    .zip(&self.state)
                    .filter(|(_, state)| state.value.is_none())
                    .map(|(id, _)| id.clone())
                    .collect();
                self.learned_after = stored.learned_after;
                self.from_file = true;
            }
        }
        Ok(())
    }

    fn observe(&mut self, sensor: usize, t_ns: u64, field: &Vector3<f64>) -> bool {
        let (Some(window), Some(state)) = (self.window, self.state.get_mut(sensor)) else {
            return false;
        };
        if state.value.is_some() {
            return false;
        }
        if state.learning.add_within(t_ns, field, window.si) {
            return true;
        }
        // The first sample past the window closes it; it is tracked like every later one.
        state.value = state.learning.mean();
        false
    }

    fn correct(&self, sensor: usize, field: &mut Vector3<f64>) {
        if let Some(value) = self.state.get(sensor).and_then(|s| s.value) {
            *field -= value;
        }
    }

    fn learned_after(&self) -> Option<&[String]> {
        self.learned_after.as_deref()
    }

    fn subtracts_a_constant(&self) -> bool {
        true
    }

    fn describe(&self) -> String {
        match (&self.window, &self.file) {
            (Some(w), _) => format!(
                "background averaged over the first {} s of each sensor, subtracted",
                w.si
            ),
            (_, Some(f)) if self.uncorrected.is_empty() => {
                format!("background from {}, subtracted", f.display())
            }
            (_, Some(f)) => format!(
                "background from {}, subtracted; not in the file, uncorrected: {}",
                f.display(),
                self.uncorrected.join(", ")
            ),
            _ => "background (unprepared)".into(),
        }
    }
}

impl Background {
    /// The background learned or loaded for each sensor (rig order), once known.
    pub fn values(&self) -> Vec<Option<Vector3<f64>>> {
        self.state.iter().map(|s| s.value).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids() -> Vec<String> {
        vec!["a".into(), "b".into()]
    }

    #[test]
    fn learns_the_window_then_subtracts_it() {
        let mut stage = Background {
            window: Some(Time::new(1.0)),
            file: None,
            ..Background::default()
        };
        stage.prepare(&ids(), Path::new(".")).unwrap();
        let mut stage = stage.instance();
        let earth = Vector3::new(2e-5, -1e-5, 4e-5);
        for k in 0..124 {
            let t_ns = k * 8_000_000;
            let wobble = Vector3::repeat(if k % 2 == 0 { 1e-7 } else { -1e-7 });
            assert!(
                stage.observe(0, t_ns, &(earth + wobble)),
                "sample {k} is inside the window"
            );
        }
        // Sensor b has not learned anything: nothing to subtract yet.
        let mut other = earth;
        stage.correct(1, &mut other);
        assert_eq!(other, earth);
        // At the window's end (1 s after the first sample): passed on, corrected.
        let reading = earth + Vector3::new(1e-6, 0.0, 0.0);
        assert!(!stage.observe(0, 1_000_000_000, &reading));
        let mut corrected = reading;
        stage.correct(0, &mut corrected);
        assert!((corrected - Vector3::new(1e-6, 0.0, 0.0)).norm() < 1e-12);
        // A fresh instance learns again.
        let again = stage.instance();
        let mut untouched = reading;
        again.correct(0, &mut untouched);
        assert_eq!(untouched, reading);
    }

    #[test]
    fn loads_a_stored_background_and_refuses_unknown_ids() {
        let dir = std::env::temp_dir().join(format!("magtrack-bg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = BackgroundFile {
            learned_after: None,
            sensors: vec![StoredBackground {
                id: "b".into(),
                field: [1e-5, 2e-5, 3e-5],
                std: [0.0; 3],
                samples: 10,
                window: 1.0,
            }],
        };
        file.write(&dir.join("bg.toml")).unwrap();
        let mut stage = Background {
            window: None,
            file: Some("bg.toml".into()),
            ..Background::default()
        };
        stage.prepare(&ids(), &dir).unwrap();
        let stage = stage.instance();
        let mut field = Vector3::new(1e-5, 2e-5, 3e-5);
        stage.correct(1, &mut field);
        assert_eq!(field, Vector3::zeros());

        let mut wrong = Background {
            window: None,
            file: Some("bg.toml".into()),
            ..Background::default()
        };
        let error = wrong.prepare(&["a".into()], &dir).unwrap_err();
        assert!(error.message.contains("\"b\""), "{error:?}");
        let mut neither = Background {
            window: None,
            file: None,
            ..Background::default()
        };
        assert!(neither.prepare(&ids(), &dir).is_err());
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_sensor_twice_in_a_stored_background_is_refused_and_one_missing_named() {
        let dir = std::env::temp_dir().join(format!("magtrack-bg-twice-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let entry = |id: &str| StoredBackground {
            id: id.into(),
            field: [1e-5, 2e-5, 3e-5],
            std: [0.0; 3],
            samples: 10,
            window: 1.0,
        };
        let stage = |file: &str| Background {
            window: None,
            file: Some(file.into()),
            ..Background::default()
        };
        BackgroundFile {
            learned_after: None,
            sensors: vec![entry("a"), entry("a")],
        }
        .write(&dir.join("twice.toml"))
        .unwrap();
        let error = stage("twice.toml")
            .prepare(&ids(), &dir)
            .unwrap_err()
            .message;
        for needle in ["twice.toml", "sensors[1].id", "\"a\"", "appears twice"] {
            assert!(error.contains(needle), "{needle:?} not in {error}");
        }

        BackgroundFile {
            learned_after: None,
            sensors: vec![entry("a")],
        }
        .write(&dir.join("one.toml"))
        .unwrap();
        let mut one = stage("one.toml");
        one.prepare(&ids(), &dir).unwrap();
        assert!(
            one.describe().ends_with("not in the file, uncorrected: b"),
            "{}",
            one.describe()
        );
        let mut field = Vector3::new(1e-5, 2e-5, 3e-5);
        one.instance().correct(1, &mut field);
        assert_eq!(
            field,
            Vector3::new(1e-5, 2e-5, 3e-5),
            "sensor b passes uncorrected"
        );
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_stored_background_that_is_not_finite_is_refused() {
        let dir = std::env::temp_dir().join(format!("magtrack-bg-nan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = BackgroundFile {
            learned_after: None,
            sensors: vec![StoredBackground {
                id: "b".into(),
                field: [1e-5, f64::NAN, 3e-5],
                std: [0.0; 3],
                samples: 10,
                window: 1.0,
            }],
        };
        file.write(&dir.join("bg.toml")).unwrap();
        let mut stage = Background {
            window: None,
            file: Some("bg.toml".into()),
            ..Background::default()
        };
        let error = stage.prepare(&ids(), &dir).unwrap_err().message;
        for needle in ["bg.toml", "sensors[0].field", "NaN"] {
            assert!(error.contains(needle), "{needle} in {error}");
        }
        std::fs::remove_dir_all(dir).ok();
    }
}
