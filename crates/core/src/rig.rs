//! A rig: one TOML file naming the magnets and their field models, N sensors with their poses and
//! drivers, the solver, what is estimated over which tracked volume, and the calibration stages.
//! `RigConfig` is the core of the file as written; [`Rig`] is the resolved, checked form
//! everything else uses. Other top-level sections (`[simulation]`, `[live]`) belong to the crates
//! that use them and reach the rig through the [`crate::section`] registry: the core
//! knows their keys only as registered.

use crate::calibrator::Calibrator;
use crate::catalog;
use crate::error::{InputError, Invalid};
use crate::field::{FieldModel, MagnetState};
use crate::section::{self, MovedKey, RigSection, SectionInfo, Sections};
use crate::sensor::{NoiseModel, Sensor};
use crate::sensor_pose::SensorPose;
use crate::solver::Solver;
use crate::units::{vector3, Angle, FluxDensity, Length, Ratio};
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

pub use crate::parse::{parse_section, parse_toml};
use crate::tracking::{check_estimate, check_gate, check_state_list, check_volume};
pub use crate::tracking::{
    DistanceMetric, EstimatedState, GateConfig, TrackedVolume, TrackingConfig,
};

/// The top-level keys the core reads; every other one belongs to a registered section.
pub const CORE_KEYS: &[&str] = &[
    "name",
    "description",
    "magnets",
    "sensors",
    "solver",
    "tracking",
    "calibration",
];

/// Core keys that moved.
const MOVED_KEYS: &[MovedKey] = &[MovedKey {
    from: "tracking.gate.workspace_margin",
    to: "tracking.gate.volume_margin",
}];

/// The core of the rig file as written. Its top level takes unknown keys (the registered
/// sections' ones, which [`Rig::parse`] checks); every table below it refuses them.
#[derive(Debug, Deserialize)]
pub struct RigConfig {
    /// The rig's name; must not be blank.
    pub name: String,
    /// Free text describing the rig.
    #[serde(default)]
    pub description: Option<String>,
    /// The `[[magnets]]`: 1 to [`MAX_MAGNETS`], tracked jointly.
    pub magnets: Vec<MagnetConfig>,
    /// The `[[sensors]]`: at least one, their ids unique.
    pub sensors: Vec<SensorConfig>,
    /// Defaults to Levenberg-Marquardt with its default options.
    #[serde(default)]
    pub solver: Option<Box<dyn Solver>>,
    /// The `[tracking]` section (its defaults when absent).
    #[serde(default)]
    pub tracking: TrackingConfig,
    /// Calibration stages, applied in order.
    #[serde(default)]
    pub calibration: Vec<Box<dyn Calibrator>>,
}

/// One `[[magnets]]` entry as written; resolved into a [`Magnet`].
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagnetConfig {
    /// Names the magnet in poses and messages: default `magnet`, then `magnet2`, `magnet3`...
    #[serde(default)]
    pub id: Option<String>,
    /// The states estimated for this magnet; default: `tracking.estimate` without the background
    /// (shared by every magnet, so listed there only).
    #[serde(default)]
    pub estimate: Option<Vec<EstimatedState>>,
    /// Nominal position (rig frame); a simulation moves it, the tracker estimates it.
    #[serde(default)]
    pub position: [Length; 3],
    /// Direction of the moment (rig frame); normalised on load.
    #[serde(default = "z_axis")]
    pub direction: [f64; 3],
    /// The field model (`type` names a registered plugin); its moment is the magnet's strength.
    pub model: Box<dyn FieldModel>,
}

fn z_axis() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

/// One `[[sensors]]` entry as written; resolved into a [`SensorSpec`].
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    /// Names the sensor in messages and calibration files; unique in the rig, not blank.
    pub id: String,
    /// Position in the rig frame.
    pub position: [Length; 3],
    /// Roll, pitch, yaw of the sensor frame in the rig frame: R = Rz(yaw) Ry(pitch) Rx(roll) maps
    /// sensor-frame vectors to the rig frame.
    #[serde(default)]
    pub rotation: [Angle; 3],
    /// What the tracker assumes of its noise; default none (all zero).
    #[serde(default)]
    pub noise: NoiseConfig,
    /// Full scale: a reading with a component at or beyond it is saturated or corrupt, and is
    /// dropped (and counted) before tracking. The PhidgetSpatial Precision 3/3/3's is 5.5 G.
    #[serde(default)]
    pub range: Option<FluxDensity>,
    /// The driver that reads it (`type` names a registered sensor plugin).
    pub driver: Box<dyn Sensor>,
}

/// A sensor's `noise` table as written; resolved into a [`NoiseModel`].
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// White noise, 1 sigma per axis.
    #[serde(default)]
    pub white: FluxDensity,
    /// Resolution: the quantisation step of the readings.
    #[serde(default)]
    pub resolution: FluxDensity,
    /// Model error as a fraction of the magnet's field at the sensor ("0.5 %"): what no white
    /// noise describes near the magnet (the field model's error, a sensor's gain and placement
    /// errors), added in quadrature.
    #[serde(default)]
    pub relative: Ratio,
    /// The field at which `relative` holds (needed when `relative_power` is not 1).
    #[serde(default)]
    pub relative_at: Option<FluxDensity>,
    /// How the model error grows with the magnet's field |b|: relative |b| (|b| /
    /// relative_at)^(relative_power - 1); default 1, in proportion.
    #[serde(default)]
    pub relative_power: Option<f64>,
}

/// The resolved magnet.
#[derive(Debug)]
pub struct Magnet {
    /// Names the magnet in poses and messages, unique in the rig.
    pub id: String,
    /// What is estimated of this magnet (position among them; background never: it is shared).
    pub estimate: Vec<EstimatedState>,
    /// Shared so that live drivers (the simulated sensor) can hold it on their own threads.
    pub model: std::sync::Arc<dyn FieldModel>,
    /// Nominal position, m.
    pub position: Vector3<f64>,
    /// Unit direction of the moment.
    pub direction: Vector3<f64>,
    /// Moment magnitude, A m^2.
    pub strength: f64,
}

impl Magnet {
    /// The magnet state at `position` with the nominal moment vector.
    pub fn state_at(&self, position: Vector3<f64>) -> MagnetState {
        MagnetState {
            position,
            moment: self.direction * self.strength,
        }
    }
}

/// The resolved sensor.
#[derive(Debug)]
pub struct SensorSpec {
    /// The sensor's id, unique in the rig.
    pub id: String,
    /// Its nominal pose in the rig frame, as the rig file gives it.
    pub pose: SensorPose,
    /// What the tracker assumes of its noise, SI: its residuals are whitened by it.
    pub noise: NoiseModel,
    /// Full scale, T: readings with a component at or beyond it are dropped.
    pub range: Option<f64>,
    /// The driver that reads it.
    pub driver: Box<dyn Sensor>,
}

impl SensorSpec {
    /// Whether `field` (T, sensor frame) is beyond what the sensor reads ([`saturated`]).
    pub fn saturated(&self, field: &Vector3<f64>) -> bool {
        saturated(self.range, field)
    }
}

/// The one rule for a reading out of range, for drivers and the tracker alike: a component at or
/// beyond full scale (`range`, T) is saturated, since a part that clips reads exactly its range.
pub fn saturated(range: Option<f64>, field: &Vector3<f64>) -> bool {
    range.is_some_and(|range| field.amax() >= range)
}

/// A checked rig in SI units.
#[derive(Debug)]
pub struct Rig {
    /// The rig's name, not blank; default output folders (`magtrack-<what>-<name>-NNN`) carry it.
    pub name: String,
    /// The file it came from (or a name for an embedded rig), used in messages.
    pub source: PathBuf,
    /// One or more (up to four), tracked jointly; the first is the one the simulator moves and
    /// rig calibration calibrates.
    pub magnets: Vec<Magnet>,
    /// The sensors, at least one; a reading's sensor index points into this list.
    pub sensors: Vec<SensorSpec>,
    /// The solver, its options checked: the file's, else Levenberg-Marquardt with its defaults.
    pub solver: Box<dyn Solver>,
    /// The `[tracking]` section, checked against the magnets and sensors.
    pub tracking: TrackingConfig,
    /// Calibration stages, prepared, in the order they apply.
    pub calibration: Vec<Box<dyn Calibrator>>,
    /// The registered sections (`[simulation]`, `[live]`, ...), each read by its owner through
    /// [`Rig::section`].
    pub sections: Sections,
    /// What the file holds that this program passed over: sections and drivers of the
    /// workspace's crates it does not link ([`crate::in_tree`]).
    pub notes: Vec<String>,
}

impl Rig {
    /// Loads and checks a rig file.
    pub fn load(path: &Path) -> Result<Rig, InputError> {
        let text = std::fs::read_to_string(path).map_err(|e| InputError::io(path, e))?;
        Rig::parse(&text, path)
    }

    /// Parses and checks rig text; `source` names it in messages.
    pub fn parse(text: &str, source: &Path) -> Result<Rig, InputError> {
        let table: toml::Table = parse_toml(text, source)?;
        let registered = section::registered();
        let mut notes = Vec::new();
        check_keys(&table, &registered, source, &mut notes)?;
        let text = &*crate::in_tree::stand_in_for_unlinked_drivers(text, &table, &mut notes);
        let config: RigConfig = parse_toml(text, source)?;
        let sections = registered
            .iter()
            .map(|info| (info.parse)(text, source))
            .collect::<Result<Vec<_>, _>>()?;
        let invalid = |invalid| InputError::Value {
            file: source.to_path_buf(),
            invalid,
        };
        let mut rig = Rig::resolve(config, Sections::new(sections), source).map_err(invalid)?;
        for section in rig.sections.iter() {
            section.check(&rig).map_err(invalid)?;
        }
        rig.notes = notes;
        Ok(rig)
    }

    /// The registered section `S`, as parsed (its default when the file has none).
    ///
    /// # Panics
    /// When `S` is not registered (`register_section!`), a program error rather than bad input.
    pub fn section<S: RigSection>(&self) -> &S {
        self.sections
            .get::<S>()
            .unwrap_or_else(|| panic!("[{}] is not a registered rig section", S::KEY))
    }

    /// The registered section `S`, to change (a command-line override).
    ///
    /// # Panics
    /// As [`Rig::section`].
    pub fn section_mut<S: RigSection>(&mut self) -> &mut S {
        self.sections
            .get_mut::<S>()
            .unwrap_or_else(|| panic!("[{}] is not a registered rig section", S::KEY))
    }

    fn resolve(config: RigConfig, sections: Sections, source: &Path) -> Result<Rig, Invalid> {
        if config.name.trim().is_empty() {
            return Err(Invalid::new("name", "\"\"", "the rig needs a name"));
        }
        let magnets = resolve_magnets(config.magnets, &config.tracking.estimate)?;

        if config.sensors.is_empty() {
            return Err(Invalid::new(
                "sensors",
                "[]",
                "a rig needs at least one sensor",
            ));
        }
        let mut ids = HashSet::new();
        let mut sensors = Vec::with_capacity(config.sensors.len());
        for (i, sensor) in config.sensors.into_iter().enumerate() {
            let key = |k: &str| format!("sensors[{i}].{k}");
            if sensor.id.trim().is_empty() {
                return Err(Invalid::new(key("id"), "\"\"", "a sensor needs an id"));
            }
            if !ids.insert(sensor.id.clone()) {
                return Err(Invalid::new(
                    key("id"),
                    format!("{:?}", sensor.id),
                    "duplicate sensor id",
                ));
            }
            for (name, value) in [
                ("noise.white", sensor.noise.white.si),
                ("noise.resolution", sensor.noise.resolution.si),
            ] {
                if value < 0.0 {
                    return Err(Invalid::new(
                        key(name),
                        format!("{value:e} T"),
                        "must not be negative",
                    ));
                }
            }
            let relative = sensor.noise.relative.si;
            if !(0.0..1.0).contains(&relative) {
                return Err(Invalid::new(
                    key("noise.relative"),
                    format!("{} %", relative * 100.0),
                    "a model error is a fraction of the magnet's field: at least 0 and below 100 %",
                ));
            }
            let relative_power = sensor.noise.relative_power.unwrap_or(1.0);
            if !(1.0..=3.0).contains(&relative_power) {
                return Err(Invalid::new(
                    key("noise.relative_power"),
                    format!("{relative_power}"),
                    "a model error grows with the field's power 1 (in proportion) to 3",
                ));
            }
            let relative_at = match (sensor.noise.relative_at, relative_power == 1.0) {
                (Some(at), _) if !(at.si > 0.0 && at.si.is_finite()) => {
                    return Err(Invalid::new(
                        key("noise.relative_at"),
                        format!("{:e} T", at.si),
                        "must be positive and finite",
                    ));
                }
                (Some(at), _) => at.si,
                (None, true) => 1.0,
                (None, false) => {
                    return Err(Invalid::new(
                        key("noise.relative_at"),
                        "missing".to_string(),
                        "a relative_power other than 1 needs the field at which `relative` holds \
                         (relative_at = \"10 uT\")",
                    ));
                }
            };
            if let Some(range) = sensor.range {
                if !(range.si > 0.0 && range.si.is_finite()) {
                    return Err(Invalid::new(
                        key("range"),
                        format!("{:e} T", range.si),
                        "must be positive and finite",
                    ));
                }
            }
            sensor
                .driver
                .validate()
                .map_err(|e| e.within(&key("driver")))?;
            let [roll, pitch, yaw] = sensor.rotation.map(|a| a.si);
            sensors.push(SensorSpec {
                id: sensor.id,
                pose: SensorPose::from_euler(vector3(&sensor.position), roll, pitch, yaw),
                noise: NoiseModel {
                    white: sensor.noise.white.si,
                    resolution: sensor.noise.resolution.si,
                    relative,
                    relative_at,
                    relative_power,
                },
                range: sensor.range.map(|r| r.si),
                driver: sensor.driver,
            });
        }

        let solver = match config.solver {
            Some(solver) => solver,
            None => {
                default_solver().map_err(|message| Invalid::new("solver", "(default)", message))?
            }
        };
        solver.validate().map_err(|e| e.within("solver"))?;
        check_volume(&config.tracking.volume)?;
        check_gate(&config.tracking.gate, sensors.len())?;
        check_estimate(&config.tracking.estimate, &magnets, sensors.len())?;
        let ids: Vec<String> = sensors.iter().map(|s| s.id.clone()).collect();
        let base_dir = source.parent().unwrap_or(Path::new("."));
        let mut calibration = config.calibration;
        for (i, stage) in calibration.iter_mut().enumerate() {
            stage
                .prepare(&ids, base_dir)
                .map_err(|e| e.within(&format!("calibration[{i}]")))?;
        }
        check_stage_order(&calibration)?;

        Ok(Rig {
            name: config.name,
            source: source.to_path_buf(),
            magnets,
            sensors,
            solver,
            tracking: config.tracking,
            calibration,
            sections,
            notes: Vec::new(),
        })
    }

    /// Index of the sensor with this id.
    pub fn sensor_index(&self, id: &str) -> Option<usize> {
        self.sensors.iter().position(|s| s.id == id)
    }

    /// Where magnet `m`'s first solve starts: for the first magnet the configured guess, else
    /// the tracked volume's centre; for the others their nominal position.
    pub fn start(&self, m: usize) -> Vector3<f64> {
        match m {
            0 => self.initial_guess(),
            m => self.magnets[m].position,
        }
    }

    /// Where the first magnet's first solve starts: the configured guess, else the tracked
    /// volume's centre.
    pub fn initial_guess(&self) -> Vector3<f64> {
        match &self.tracking.initial_guess {
            Some(guess) => vector3(guess),
            None => self.tracking.volume.centre(),
        }
    }

    /// The distance used to bin a magnet position in reports.
    pub fn distance(&self, position: &Vector3<f64>) -> f64 {
        let distances = self
            .sensors
            .iter()
            .map(|s| (s.pose.position - position).norm());
        match self.tracking.distance {
            DistanceMetric::Mean => distances.sum::<f64>() / self.sensors.len() as f64,
            DistanceMetric::Nearest => distances.fold(f64::INFINITY, f64::min),
        }
    }

    /// The resolved rig as JSON, SI units: what `magtrack rig` prints.
    pub fn to_json(&self) -> serde_json::Value {
        let row_major = |r: &Matrix3<f64>| -> Vec<f64> {
            (0..3)
                .flat_map(|i| (0..3).map(move |j| r[(i, j)]))
                .collect()
        };
        let mut json = serde_json::json!({
            "name": self.name,
            "source": self.source.display().to_string(),
            "magnets": self.magnets.iter().map(|m| serde_json::json!({
                "id": m.id,
                "model": m.model.typetag_name(),
                "position": m.position.as_slice(),
                "moment": (m.direction * m.strength).as_slice(),
                "geometry": m.model.geometry(),
                "estimate": m.estimate,
            })).collect::<Vec<_>>(),
            "sensors": self.sensors.iter().map(|s| serde_json::json!({
                "id": s.id,
                "driver": s.driver.typetag_name(),
                "position": s.pose.position.as_slice(),
                "rotation": row_major(&s.pose.rotation),
                "noise": {
                    "white": s.noise.white,
                    "resolution": s.noise.resolution,
                    "sigma": s.noise.sigma(),
                },
                "range": s.range,
            })).collect::<Vec<_>>(),
            "solver": serde_json::to_value(&self.solver).unwrap_or(serde_json::Value::Null),
            "calibration": self.calibration.iter().map(|c| serde_json::json!({
                "type": c.typetag_name(),
                "applies": c.describe(),
            })).collect::<Vec<_>>(),
            "tracking": {
                "estimate": self.tracking.estimate,
                "initial_guess": self.initial_guess().as_slice(),
                "volume": {
                    "min": self.tracking.volume.lo().as_slice(),
                    "max": self.tracking.volume.hi().as_slice(),
                },
                "distance": self.tracking.distance,
                "gate": {
                    "p": self.tracking.gate.p,
                    "volume_margin": self.tracking.gate.volume_margin.si,
                    "keep_out": self.tracking.gate.keep_out.si,
                    "acquisition_grid": self.tracking.gate.acquisition_grid,
                    "max_dropped_sensors": self.tracking.gate.max_dropped(self.sensors.len()),
                },
            },
        });
        for section in self.sections.iter() {
            json[section.key()] = section.to_json(self);
        }
        json
    }
}

/// The most magnets a rig tracks jointly.
pub const MAX_MAGNETS: usize = 4;

/// Each magnet checked and resolved: ids unique, moment finite and positive, its own estimate
/// list (or the tracking one without the background).
fn resolve_magnets(
    configs: Vec<MagnetConfig>,
    tracking_estimate: &[EstimatedState],
) -> Result<Vec<Magnet>, Invalid> {
    if configs.is_empty() || configs.len() > MAX_MAGNETS {
        return Err(Invalid::new(
            "magnets",
            format!("{} magnets", configs.len()),
            format!("a rig tracks 1 to {MAX_MAGNETS} magnets"),
        ));
    }
    let mut magnets: Vec<Magnet> = Vec::with_capacity(configs.len());
    for (i, magnet) in configs.into_iter().enumerate() {
        let key = |k: &str| format!("magnets[{i}].{k}");
        let id = match magnet.id {
            Some(id) if id.trim().is_empty() => {
                return Err(Invalid::new(
                    key("id"),
                    "\"\"",
                    "a magnet's id must not be empty",
                ))
            }
            Some(id) => id,
            None if i == 0 => "magnet".to_string(),
            None => format!("magnet{}", i + 1),
        };
        if magnets.iter().any(|m| m.id == id) {
            return Err(Invalid::new(
                key("id"),
                format!("{id:?}"),
                "duplicate magnet id",
            ));
        }
        magnet
            .model
            .validate()
            .map_err(|e| e.within(&key("model")))?;
        let direction = Vector3::from(magnet.direction);
        let norm = direction.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(Invalid::new(
                key("direction"),
                format!("{:?}", magnet.direction),
                "the direction must be a non-zero finite vector",
            ));
        }
        let strength = magnet.model.moment();
        if !(strength.is_finite() && strength > 0.0) {
            return Err(Invalid::new(
                key("model"),
                strength,
                "the model's moment must be positive and finite",
            ));
        }
        let estimate = match magnet.estimate {
            Some(list) => {
                check_state_list(&key("estimate"), &list)?;
                if list.contains(&EstimatedState::Background) {
                    return Err(Invalid::new(
                        key("estimate"),
                        format!("{list:?}"),
                        "the background is shared by every magnet: list it in tracking.estimate",
                    ));
                }
                list
            }
            None => tracking_estimate
                .iter()
                .copied()
                .filter(|s| *s != EstimatedState::Background)
                .collect(),
        };
        magnets.push(Magnet {
            id,
            estimate,
            model: std::sync::Arc::from(magnet.model),
            position: vector3(&magnet.position),
            direction: direction / norm,
            strength,
        });
    }
    Ok(magnets)
}

/// Every top-level key a core key or a registered section's, and no key that moved: else an
/// error naming the file, the key and the known keys (or where the key went).
fn check_keys(
    table: &toml::Table,
    registered: &[&SectionInfo],
    source: &Path,
    notes: &mut Vec<String>,
) -> Result<(), InputError> {
    let refuse = |message: String| InputError::Config {
        file: source.to_path_buf(),
        message,
    };
    let moved = MOVED_KEYS
        .iter()
        .chain(registered.iter().flat_map(|s| s.moved));
    for key in moved {
        if section::holds(table, key.from) {
            return Err(refuse(format!(
                "key `{}` has moved to `{}`",
                key.from, key.to
            )));
        }
    }
    let known: Vec<&str> = CORE_KEYS
        .iter()
        .copied()
        .chain(registered.iter().map(|s| s.key))
        .collect();
    for key in table.keys() {
        if known.contains(&key.as_str()) {
            continue;
        }
        if let Some(package) = crate::in_tree::section_package(key) {
            notes.push(format!(
                "[{key}] passed over: it belongs to {package}, which this program does not link"
            ));
            continue;
        }
        let mut message = format!(
            "key `{key}`: unknown top-level key; known keys: {}",
            known.join(", ")
        );
        if let Some(nearest) = catalog::nearest_name(known.iter().copied(), key) {
            message.push_str(&format!("; did you mean `{nearest}`?"));
        }
        return Err(refuse(message));
    }
    Ok(())
}

fn default_solver() -> Result<Box<dyn Solver>, String> {
    toml::from_str("type = \"levenberg-marquardt\"")
        .map_err(|e| format!("the default solver is not linked into this program: {e}"))
}

/// A stored calibration applies only after the stages it was learned after: a background
/// averaged from ellipsoid-corrected readings is wrong subtracted from raw ones, and the reverse.
/// A stage learned from differences (the rig calibration) is blind to a background before it,
/// listed then or not: those are left out of both orders.
fn check_stage_order(stages: &[Box<dyn Calibrator>]) -> Result<(), Invalid> {
    for (i, stage) in stages.iter().enumerate() {
        let Some(learned_after) = stage.learned_after() else {
            continue;
        };
        let blind =
            |s: &&Box<dyn Calibrator>| stage.learned_from_differences() && s.subtracts_a_constant();
        let skipped: Vec<&str> = stages[..i]
            .iter()
            .filter(blind)
            .map(|s| s.typetag_name())
            .collect();
        let here: Vec<&str> = stages[..i]
            .iter()
            .filter(|s| !blind(s))
            .map(|s| s.typetag_name())
            .collect();
        let learned_after: Vec<&str> = learned_after
            .iter()
            .map(String::as_str)
            .filter(|name| !skipped.contains(name))
            .collect();
        if learned_after != here {
            return Err(Invalid::new(
                format!("calibration[{i}]"),
                format!("type = \"{}\"", stage.typetag_name()),
                format!(
                    "its file was learned after the stages [{}] but here follows [{}]; list the same stages before it, or learn it again with this rig",
                    learned_after.join(", "),
                    here.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod saturation {
    use super::saturated;
    use nalgebra::Vector3;

    #[test]
    fn a_component_at_the_range_is_saturated() {
        let range = Some(8e-4);
        assert!(saturated(range, &Vector3::new(0.0, -8e-4, 0.0)));
        assert!(saturated(range, &Vector3::new(9e-4, 0.0, 0.0)));
        assert!(!saturated(range, &Vector3::new(7.999e-4, -7.999e-4, 0.0)));
        assert!(!saturated(None, &Vector3::new(1.0, 0.0, 0.0)));
    }
}
