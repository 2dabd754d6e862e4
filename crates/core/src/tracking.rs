//! The `[tracking]` section, the core's: what is estimated, where solves start, how report bins
//! measure distance, the tracked volume (`[tracking.volume]`: where the gate accepts poses,
//! acquisition searches, and a simulation moves the magnet) and the gate, with their checks.

use crate::error::Invalid;
use crate::rig::Magnet;
use crate::units::{vector3, Length};
use nalgebra::Vector3;
use serde::Deserialize;

/// The states a tracker can estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatedState {
    /// The magnet's position, m, rig frame (3 degrees of freedom); every list holds it.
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

/// The `[tracking]` section as written, checked when the rig resolves.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingConfig {
    /// The states estimated, position among them, each once: each magnet's (without the
    /// background) unless its own `estimate` replaces it, and the one place the shared background
    /// is listed. Default: position only.
    #[serde(default = "position_only")]
    pub estimate: Vec<EstimatedState>,
    /// Where the first solve starts, and where a failed solve restarts. Default: the tracked
    /// volume's centre.
    #[serde(default)]
    pub initial_guess: Option<[Length; 3]>,
    /// The tracked volume: where the gate accepts poses, acquisition searches, and a simulated
    /// magnet moves.
    #[serde(default)]
    pub volume: TrackedVolume,
    /// How report bins measure a pose's distance to the sensors. Default: the mean.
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
    /// How far outside the tracked volume (`[tracking.volume]`) a pose may lie.
    #[serde(default = "default_volume_margin")]
    pub volume_margin: Length,
    /// How close to a sensor a pose may come (the part itself, where no reading is valid).
    #[serde(default = "default_keep_out")]
    pub keep_out: Length,
    /// Starts per axis of the grid over the tracked volume that acquisition solves from (n^3
    /// starts).
    #[serde(default = "default_acquisition_grid")]
    pub acquisition_grid: usize,
    /// Most sensors one frame may drop as outliers when it fails the chi-square test (a stuck,
    /// saturated or mis-scaled sensor); 0 never drops. Default: a quarter of the rig's sensors,
    /// rounded down ([`GateConfig::max_dropped`]).
    #[serde(default)]
    pub max_dropped_sensors: Option<usize>,
}

fn default_gate_p() -> f64 {
    1e-6
}

fn default_volume_margin() -> Length {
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
            volume_margin: default_volume_margin(),
            keep_out: default_keep_out(),
            acquisition_grid: default_acquisition_grid(),
            max_dropped_sensors: None,
        }
    }
}

impl GateConfig {
    /// Most sensors a frame of a rig of `sensors` sensors may drop as outliers: the key's value,
    /// or a quarter of them (rounded down: none below four sensors).
    pub fn max_dropped(&self, sensors: usize) -> usize {
        self.max_dropped_sensors.unwrap_or(sensors / 4)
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
            volume: TrackedVolume::default(),
            distance: DistanceMetric::Mean,
            gate: GateConfig::default(),
        }
    }
}

/// An axis-aligned box in the rig frame: the volume the magnets are tracked in.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackedVolume {
    /// The lower corner (x, y, z), rig frame; below `max` on every axis.
    pub min: [Length; 3],
    /// The upper corner (x, y, z), rig frame.
    pub max: [Length; 3],
}

impl Default for TrackedVolume {
    /// The seed study's 30 cm cube, above a sensor at the origin: 5 cm to 35 cm up.
    fn default() -> Self {
        TrackedVolume {
            min: [Length::new(-0.15), Length::new(-0.15), Length::new(0.05)],
            max: [Length::new(0.15), Length::new(0.15), Length::new(0.35)],
        }
    }
}

impl TrackedVolume {
    /// The lower corner, m.
    pub fn lo(&self) -> Vector3<f64> {
        vector3(&self.min)
    }

    /// The upper corner, m.
    pub fn hi(&self) -> Vector3<f64> {
        vector3(&self.max)
    }

    /// The centre, m: where the first magnet's first solve starts when the rig gives no initial
    /// guess.
    pub fn centre(&self) -> Vector3<f64> {
        (self.lo() + self.hi()) / 2.0
    }
}

/// The estimated states: each list with position, each state once, and no more unknowns than
/// readings.
pub(crate) fn check_estimate(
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
pub(crate) fn check_state_list(key: &str, estimate: &[EstimatedState]) -> Result<(), Invalid> {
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

pub(crate) fn check_gate(gate: &GateConfig, sensors: usize) -> Result<(), Invalid> {
    if !(gate.p > 0.0 && gate.p < 1.0) {
        return Err(Invalid::new(
            "tracking.gate.p",
            gate.p,
            "must be between 0 and 1",
        ));
    }
    for (key, value) in [
        ("volume_margin", gate.volume_margin.si),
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
    if let Some(max) = gate.max_dropped_sensors {
        if max >= sensors.max(1) {
            return Err(Invalid::new(
                "tracking.gate.max_dropped_sensors",
                max,
                format!("must be less than the rig's {sensors} sensor(s) (0: never drop one)"),
            ));
        }
    }
    Ok(())
}

pub(crate) fn check_volume(volume: &TrackedVolume) -> Result<(), Invalid> {
    for axis in 0..3 {
        let (lo, hi) = (volume.min[axis].si, volume.max[axis].si);
        // A NaN bound fails too.
        if lo.is_nan() || hi.is_nan() || lo >= hi {
            return Err(Invalid::new(
                format!("tracking.volume.max[{axis}]"),
                hi,
                format!("must be greater than tracking.volume.min[{axis}] = {lo}"),
            ));
        }
    }
    Ok(())
}
