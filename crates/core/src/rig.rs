//! A rig: one TOML file naming the magnet and its field model, N sensors with their poses and
//! drivers, the solver, what is estimated, and the simulation set-up. `RigConfig` is the file as
//! written; [`Rig`] is the resolved, checked form everything else uses.

use crate::calibrator::Calibrator;
use crate::catalog::{self, PluginKind};
use crate::error::{InputError, Invalid};
use crate::field::{FieldModel, MagnetState};
use crate::sensor::{NoiseModel, Sensor};
use crate::sensor_pose::SensorPose;
use crate::solver::Solver;
use crate::units::{vector3, Angle, FluxDensity, Frequency, Length};
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// The rig file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    pub name: String,
    #[serde(default)]
    pub description: Option<String>,
    pub magnets: Vec<MagnetConfig>,
    pub sensors: Vec<SensorConfig>,
    /// Defaults to Levenberg-Marquardt with its default options.
    #[serde(default)]
    pub solver: Option<Box<dyn Solver>>,
    #[serde(default)]
    pub tracking: TrackingConfig,
    /// The estimator (`type = "frame-by-frame"`, the default, or a registered filter), kept as
    /// written: the tracker crate resolves it ([`parse_section`]).
    #[serde(default)]
    pub estimator: Option<toml::Table>,
    /// Calibration stages, applied in order.
    #[serde(default)]
    pub calibration: Vec<Box<dyn Calibrator>>,
    #[serde(default)]
    pub simulation: SimulationConfig,
    #[serde(default)]
    pub live: LiveConfig,
}

/// The live pipeline: how samples become frames, and where poses go.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveConfig {
    #[serde(default)]
    pub frames: FramePolicy,
    #[serde(default)]
    pub sinks: Vec<SinkConfig>,
    /// A sensor silent for this long is reported lost and frames go on without it.
    #[serde(default = "default_sensor_timeout")]
    pub sensor_timeout: crate::units::Time,
    /// How far the clocks of the hosts whose sensors meet in one frame may disagree (samples
    /// relayed from other hosts carry their host's time): a window frame takes a sample this much
    /// beyond its window. 0 (default) for sensors on one host.
    #[serde(default = "default_skew")]
    pub skew: crate::units::Time,
}

fn default_skew() -> crate::units::Time {
    crate::units::Time::new(0.0)
}

fn default_sensor_timeout() -> crate::units::Time {
    crate::units::Time::new(0.5)
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            frames: FramePolicy::default(),
            sinks: Vec::new(),
            sensor_timeout: default_sensor_timeout(),
            skew: default_skew(),
        }
    }
}

/// How the tracker assembles frames from the sample stream.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "policy", rename_all = "snake_case", deny_unknown_fields)]
pub enum FramePolicy {
    /// One sample of every live sensor within `window` of the frame's first sample; a frame is
    /// solved when complete, or with what it has once a later sample or the window has passed.
    Window { window: crate::units::Time },
    /// At a fixed `rate`, the latest sample of every live sensor.
    Latest { rate: Frequency },
}

impl Default for FramePolicy {
    fn default() -> Self {
        FramePolicy::Window {
            window: crate::units::Time::new(0.004),
        }
    }
}

/// Where poses go, besides the pose channel.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum SinkConfig {
    /// The poses CSV format of `magtrack track`.
    Csv { path: PathBuf },
    /// The same on standard output.
    Stdout,
    /// An OpenIGTLink server streaming TRANSFORM messages (3D Slicer, PLUS).
    Openigtlink {
        /// Address to listen on; "0.0.0.0" to serve other machines.
        #[serde(default = "default_igtl_host")]
        host: String,
        #[serde(default = "default_igtl_port")]
        port: u16,
        /// Transform name in Slicer; PLUS expects `<From>To<To>`.
        #[serde(default = "default_igtl_device")]
        device: String,
    },
}

fn default_igtl_host() -> String {
    "127.0.0.1".into()
}
fn default_igtl_port() -> u16 {
    18944
}
fn default_igtl_device() -> String {
    "MagnetToTracker".into()
}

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
    /// Nominal position (rig frame); the simulator's trajectory moves it, the tracker estimates it.
    #[serde(default)]
    pub position: [Length; 3],
    /// Direction of the moment (rig frame); normalised on load.
    #[serde(default = "z_axis")]
    pub direction: [f64; 3],
    pub model: Box<dyn FieldModel>,
}

fn z_axis() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    pub id: String,
    /// Position in the rig frame.
    pub position: [Length; 3],
    /// Roll, pitch, yaw of the sensor frame in the rig frame: R = Rz(yaw) Ry(pitch) Rx(roll) maps
    /// sensor-frame vectors to the rig frame.
    #[serde(default)]
    pub rotation: [Angle; 3],
    #[serde(default)]
    pub noise: NoiseConfig,
    /// Full scale: a reading with a component at or beyond it is saturated or corrupt, and is
    /// dropped (and counted) before tracking. The PhidgetSpatial Precision 3/3/3's is 5.5 G.
    #[serde(default)]
    pub range: Option<FluxDensity>,
    pub driver: Box<dyn Sensor>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// White noise, 1 sigma per axis.
    #[serde(default)]
    pub white: FluxDensity,
    /// Resolution: the quantisation step of the readings.
    #[serde(default)]
    pub resolution: FluxDensity,
}

/// The states a tracker can estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatedState {
    Position,
    /// The moment's direction (2 degrees of freedom: an axially symmetric magnet's axis).
    Direction,
    /// The moment's magnitude, A m^2.
    Strength,
    /// A uniform field in the rig frame, the same at every sensor, T.
    Background,
}

/// How a pose's sensor-to-magnet distance is measured for the report bins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DistanceMetric {
    /// Mean distance to all sensors (the seed study's two-sensor figure).
    #[default]
    Mean,
    /// Distance to the nearest sensor.
    Nearest,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingConfig {
    #[serde(default = "position_only")]
    pub estimate: Vec<EstimatedState>,
    /// Where the first solve starts, and where a failed solve restarts. Default: workspace centre.
    #[serde(default)]
    pub initial_guess: Option<[Length; 3]>,
    #[serde(default)]
    pub distance: DistanceMetric,
    /// When a solved pose counts as supported by the data; otherwise the tracker re-acquires.
    #[serde(default)]
    pub gate: GateConfig,
}

/// The tests a converged pose must pass to be reported as converged.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GateConfig {
    /// Chi-square test: a pose whose cost exceeds the (1 - p) quantile for its degrees of
    /// freedom is rejected. The chance of rejecting a right pose is p.
    #[serde(default = "default_gate_p")]
    pub p: f64,
    /// How far outside the workspace (`[simulation.workspace]`, the tracked volume) a pose may lie.
    #[serde(default = "default_workspace_margin")]
    pub workspace_margin: Length,
    /// How close to a sensor a pose may come (the part itself, where no reading is valid).
    #[serde(default = "default_keep_out")]
    pub keep_out: Length,
    /// Starts per axis of the workspace grid acquisition solves from (n^3 starts).
    #[serde(default = "default_acquisition_grid")]
    pub acquisition_grid: usize,
}

fn default_gate_p() -> f64 {
    1e-6
}

fn default_workspace_margin() -> Length {
    Length::new(0.02)
}

fn default_keep_out() -> Length {
    Length::new(0.01)
}

fn default_acquisition_grid() -> usize {
    3
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig {
            p: default_gate_p(),
            workspace_margin: default_workspace_margin(),
            keep_out: default_keep_out(),
            acquisition_grid: default_acquisition_grid(),
        }
    }
}

fn position_only() -> Vec<EstimatedState> {
    vec![EstimatedState::Position]
}

impl Default for TrackingConfig {
    fn default() -> Self {
        TrackingConfig {
            estimate: position_only(),
            initial_guess: None,
            distance: DistanceMetric::Mean,
            gate: GateConfig::default(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationConfig {
    /// Monte-Carlo trials of the whole trajectory (each with its own noise draw).
    #[serde(default = "default_trials")]
    pub trials: usize,
    /// Seed of the first trial; trial k uses seed + k.
    #[serde(default = "default_seed")]
    pub seed: u64,
    #[serde(default)]
    pub workspace: WorkspaceConfig,
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    /// True magnet position minus the nominal (mount) position (e_mag, Eq. 6).
    #[serde(default)]
    pub magnet_position_error: [Length; 3],
    /// Rotation of the true magnet direction away from the nominal one (roll, pitch, yaw).
    #[serde(default)]
    pub magnet_rotation_error: [Angle; 3],
    /// A uniform background field (the Earth's), rig frame, seen by every sensor.
    #[serde(default)]
    pub background_field: [FluxDensity; 3],
    /// Sample rate of the simulated sensors (frames are 1/rate apart).
    #[serde(default = "default_rate")]
    pub rate: Frequency,
    /// The field model the simulated readings of the first magnet come from, when it is not the
    /// one the tracker fits (the exact cylinder behind a dipole fit, say): `simulate` then
    /// shows the model's error beside the noise. Default: the magnet's own model.
    #[serde(default, deserialize_with = "shared_model")]
    pub truth_model: Option<std::sync::Arc<dyn FieldModel>>,
}

fn shared_model<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<std::sync::Arc<dyn FieldModel>>, D::Error> {
    Ok(Option::<Box<dyn FieldModel>>::deserialize(d)?.map(std::sync::Arc::from))
}

fn default_rate() -> Frequency {
    Frequency::new(125.0)
}

fn default_trials() -> usize {
    10
}
fn default_seed() -> u64 {
    1
}

impl Default for SimulationConfig {
    fn default() -> Self {
        SimulationConfig {
            trials: default_trials(),
            seed: default_seed(),
            workspace: WorkspaceConfig::default(),
            trajectory: TrajectoryConfig::default(),
            magnet_position_error: Default::default(),
            magnet_rotation_error: Default::default(),
            background_field: Default::default(),
            rate: default_rate(),
            truth_model: None,
        }
    }
}

/// An axis-aligned box in the rig frame.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceConfig {
    pub min: [Length; 3],
    pub max: [Length; 3],
}

impl Default for WorkspaceConfig {
    /// The seed study's 30 cm cube, above a sensor at the origin: 5 cm to 35 cm up.
    fn default() -> Self {
        WorkspaceConfig {
            min: [Length::new(-0.15), Length::new(-0.15), Length::new(0.05)],
            max: [Length::new(0.15), Length::new(0.15), Length::new(0.35)],
        }
    }
}

/// A continuous Lissajous path through the workspace:
/// p_i(t) = centre_i + half_size_i sin(2 pi cycles_i t + phase_i), t in [0, 1).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryConfig {
    #[serde(default = "default_points")]
    pub points: usize,
    #[serde(default = "default_cycles")]
    pub cycles: [f64; 3],
    #[serde(default = "default_phase")]
    pub phase: [Angle; 3],
    /// How far the magnet's axis swings from its nominal direction along the path: tilted by
    /// swing sin(2 pi 2 t), the tilt's azimuth turning 3 times (0: the axis stays nominal).
    #[serde(default)]
    pub swing: Angle,
}

fn default_points() -> usize {
    3000
}
fn default_cycles() -> [f64; 3] {
    [3.0, 5.0, 7.0]
}
fn default_phase() -> [Angle; 3] {
    [
        Angle::new(0.0),
        Angle::new(std::f64::consts::FRAC_PI_2),
        Angle::new(0.3),
    ]
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        TrajectoryConfig {
            points: default_points(),
            cycles: default_cycles(),
            phase: default_phase(),
            swing: Angle::new(0.0),
        }
    }
}

/// The resolved magnet.
#[derive(Debug)]
pub struct Magnet {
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
    pub id: String,
    pub pose: SensorPose,
    pub noise: NoiseModel,
    /// Full scale, T: readings with a component at or beyond it are dropped.
    pub range: Option<f64>,
    pub driver: Box<dyn Sensor>,
}

/// A checked rig in SI units.
#[derive(Debug)]
pub struct Rig {
    pub name: String,
    /// The file it came from (or a name for an embedded rig), used in messages.
    pub source: PathBuf,
    /// One or more (up to four), tracked jointly; the first is the one the simulator moves and
    /// rig calibration calibrates.
    pub magnets: Vec<Magnet>,
    pub sensors: Vec<SensorSpec>,
    pub solver: Box<dyn Solver>,
    pub tracking: TrackingConfig,
    /// The `[estimator]` section as written (None: frame-by-frame), resolved by the tracker crate.
    pub estimator: Option<toml::Table>,
    /// Calibration stages, prepared, in the order they apply.
    pub calibration: Vec<Box<dyn Calibrator>>,
    pub simulation: SimulationConfig,
    pub live: LiveConfig,
}

impl Rig {
    /// Loads and checks a rig file.
    pub fn load(path: &Path) -> Result<Rig, InputError> {
        let text = std::fs::read_to_string(path).map_err(|e| InputError::io(path, e))?;
        Rig::parse(&text, path)
    }

    /// Parses and checks rig text; `source` names it in messages.
    pub fn parse(text: &str, source: &Path) -> Result<Rig, InputError> {
        let config: RigConfig = parse_toml(text, source)?;
        Rig::resolve(config, source).map_err(|invalid| InputError::Value {
            file: source.to_path_buf(),
            invalid,
        })
    }

    fn resolve(config: RigConfig, source: &Path) -> Result<Rig, Invalid> {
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
        check_simulation(&config.simulation)?;
        check_gate(&config.tracking.gate)?;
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
            estimator: config.estimator,
            calibration,
            simulation: config.simulation,
            live: config.live,
        })
    }

    /// Index of the sensor with this id.
    pub fn sensor_index(&self, id: &str) -> Option<usize> {
        self.sensors.iter().position(|s| s.id == id)
    }

    /// Where magnet `m`'s first solve starts: for the first magnet the configured guess, else
    /// the workspace centre; for the others their nominal position.
    pub fn start(&self, m: usize) -> Vector3<f64> {
        match m {
            0 => self.initial_guess(),
            m => self.magnets[m].position,
        }
    }

    /// The field model the first magnet's simulated readings come from: the simulation's truth
    /// model, else the magnet's own.
    pub fn truth_model(&self) -> &std::sync::Arc<dyn FieldModel> {
        self.simulation
            .truth_model
            .as_ref()
            .unwrap_or(&self.magnets[0].model)
    }

    /// Where the first magnet's first solve starts: the configured guess, else the workspace
    /// centre.
    pub fn initial_guess(&self) -> Vector3<f64> {
        match &self.tracking.initial_guess {
            Some(guess) => vector3(guess),
            None => {
                let w = &self.simulation.workspace;
                (vector3(&w.min) + vector3(&w.max)) / 2.0
            }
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
        serde_json::json!({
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
                "distance": self.tracking.distance,
            },
            "estimator": self.estimator,
            "simulation": {
                "trials": self.simulation.trials,
                "seed": self.simulation.seed,
                "workspace": {
                    "min": vector3(&self.simulation.workspace.min).as_slice(),
                    "max": vector3(&self.simulation.workspace.max).as_slice(),
                },
                "trajectory": {
                    "points": self.simulation.trajectory.points,
                    "cycles": self.simulation.trajectory.cycles,
                    "phase": self.simulation.trajectory.phase.map(|a| a.si),
                },
                "magnet_position_error": vector3(&self.simulation.magnet_position_error).as_slice(),
                "magnet_rotation_error": self.simulation.magnet_rotation_error.map(|a| a.si),
                "background_field": vector3(&self.simulation.background_field).as_slice(),
                "rate": self.simulation.rate.si,
                "truth_model": self.simulation.truth_model.as_ref().map(|m| serde_json::json!({
                    "model": m.typetag_name(),
                    "moment": m.moment(),
                    "geometry": m.geometry(),
                })),
            },
        })
    }
}

/// The estimated states: each list with position, each state once, and no more unknowns than
/// readings.
fn check_estimate(
    estimate: &[EstimatedState],
    magnets: &[Magnet],
    sensors: usize,
) -> Result<(), Invalid> {
    check_state_list("tracking.estimate", estimate)?;
    let unknowns: usize = magnets
        .iter()
        .flat_map(|m| &m.estimate)
        .chain(
            estimate
                .iter()
                .filter(|s| **s == EstimatedState::Background),
        )
        .map(|s| match s {
            EstimatedState::Position => 3,
            EstimatedState::Direction => 2,
            EstimatedState::Strength => 1,
            EstimatedState::Background => 3,
        })
        .sum();
    if unknowns > 3 * sensors {
        let what = if magnets.len() == 1 {
            format!("{estimate:?}")
        } else {
            let lists: Vec<String> = magnets
                .iter()
                .map(|m| format!("{}: {:?}", m.id, m.estimate))
                .collect();
            lists.join(", ")
        };
        return Err(Invalid::new(
            "tracking.estimate",
            what,
            format!(
                "{unknowns} unknowns but {sensors} sensor(s) give {} readings per frame: add sensors or estimate fewer states",
                3 * sensors
            ),
        ));
    }
    Ok(())
}

/// One list of estimated states: position among them, each once.
fn check_state_list(key: &str, estimate: &[EstimatedState]) -> Result<(), Invalid> {
    let names = format!("{estimate:?}");
    if !estimate.contains(&EstimatedState::Position) {
        return Err(Invalid::new(key, names, "must contain \"position\""));
    }
    for (i, state) in estimate.iter().enumerate() {
        if estimate[..i].contains(state) {
            return Err(Invalid::new(
                key,
                names,
                format!("{state:?} is listed twice"),
            ));
        }
    }
    Ok(())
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

fn check_gate(gate: &GateConfig) -> Result<(), Invalid> {
    if !(gate.p > 0.0 && gate.p < 1.0) {
        return Err(Invalid::new(
            "tracking.gate.p",
            gate.p,
            "must be between 0 and 1",
        ));
    }
    for (key, value) in [
        ("workspace_margin", gate.workspace_margin.si),
        ("keep_out", gate.keep_out.si),
    ] {
        if !(value >= 0.0 && value.is_finite()) {
            return Err(Invalid::new(
                format!("tracking.gate.{key}"),
                format!("{value} m"),
                "must be zero or positive",
            ));
        }
    }
    if !(1..=10).contains(&gate.acquisition_grid) {
        return Err(Invalid::new(
            "tracking.gate.acquisition_grid",
            gate.acquisition_grid,
            "must be 1 to 10 (starts per axis)",
        ));
    }
    Ok(())
}

fn check_simulation(sim: &SimulationConfig) -> Result<(), Invalid> {
    if let Some(model) = &sim.truth_model {
        model
            .validate()
            .map_err(|e| e.within("simulation.truth_model"))?;
        let moment = model.moment();
        if !(moment.is_finite() && moment > 0.0) {
            return Err(Invalid::new(
                "simulation.truth_model",
                moment,
                "the model's moment must be positive and finite",
            ));
        }
    }
    if sim.trials == 0 {
        return Err(Invalid::new("simulation.trials", 0, "must be at least 1"));
    }
    if sim.trajectory.points < 2 {
        return Err(Invalid::new(
            "simulation.trajectory.points",
            sim.trajectory.points,
            "must be at least 2",
        ));
    }
    for axis in 0..3 {
        let (lo, hi) = (sim.workspace.min[axis].si, sim.workspace.max[axis].si);
        // A NaN bound fails too.
        if lo.is_nan() || hi.is_nan() || lo >= hi {
            return Err(Invalid::new(
                format!("simulation.workspace.max[{axis}]"),
                hi,
                format!("must be greater than workspace.min[{axis}] = {lo}"),
            ));
        }
    }
    if !(sim.rate.si.is_finite() && sim.rate.si > 0.0) {
        return Err(Invalid::new(
            "simulation.rate",
            format!("{} Hz", sim.rate.si),
            "must be positive",
        ));
    }
    if sim.trajectory.cycles.iter().any(|c| !c.is_finite()) {
        return Err(Invalid::new(
            "simulation.trajectory.cycles",
            format!("{:?}", sim.trajectory.cycles),
            "must be finite",
        ));
    }
    Ok(())
}

fn default_solver() -> Result<Box<dyn Solver>, String> {
    toml::from_str("type = \"levenberg-marquardt\"")
        .map_err(|e| format!("the default solver is not linked into this program: {e}"))
}

/// A stored calibration applies only after the stages it was learned after: a background
/// averaged from ellipsoid-corrected readings is wrong subtracted from raw ones, and the reverse.
fn check_stage_order(stages: &[Box<dyn Calibrator>]) -> Result<(), Invalid> {
    for (i, stage) in stages.iter().enumerate() {
        let Some(learned_after) = stage.learned_after() else {
            continue;
        };
        let here: Vec<&str> = stages[..i].iter().map(|s| s.typetag_name()).collect();
        if learned_after
            .iter()
            .map(String::as_str)
            .ne(here.iter().copied())
        {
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
