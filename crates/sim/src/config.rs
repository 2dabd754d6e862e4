//! The `[simulation]` section of the rig file, owned here: trials, seed, the trajectory through the
//! tracked volume, the setup errors and background the simulated truth carries, the sample rate
//! and the truth model. The core knows it only as a registered section.

use magtrack_core::error::Invalid;
use magtrack_core::rig::Rig;
use magtrack_core::section::{MovedKey, RigSection};
use magtrack_core::units::{vector3, Angle, FluxDensity, Frequency, Length};
use magtrack_core::FieldModel;
use serde::Deserialize;

/// `[simulation]`: how `simulate`, the calibration datasets and the simulated sensors draw truth.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationConfig {
    /// Monte-Carlo trials of the whole trajectory (each with its own noise draw).
    #[serde(default = "default_trials")]
    pub trials: usize,
    /// Seed of the first trial; trial k uses seed + k.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The path the magnet follows through the tracked volume in every trial.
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
            trajectory: TrajectoryConfig::default(),
            magnet_position_error: Default::default(),
            magnet_rotation_error: Default::default(),
            background_field: Default::default(),
            rate: default_rate(),
            truth_model: None,
        }
    }
}

/// A continuous Lissajous path through the tracked volume (`[tracking.volume]`):
/// p_i(t) = centre_i + half_size_i sin(2 pi cycles_i t + phase_i), t in [0, 1).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Samples of the path per trial, t = k / points: one frame each, 1/rate apart.
    #[serde(default = "default_points")]
    pub points: usize,
    /// Full periods of each axis (x, y, z) over the path.
    #[serde(default = "default_cycles")]
    pub cycles: [f64; 3],
    /// Phase of each axis (x, y, z) at t = 0, rad.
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

impl RigSection for SimulationConfig {
    const KEY: &'static str = "simulation";
    const MOVED: &'static [MovedKey] = &[MovedKey {
        from: "simulation.workspace",
        to: "tracking.volume",
    }];

    fn check(&self, _rig: &Rig) -> Result<(), Invalid> {
        if let Some(model) = &self.truth_model {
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
        if self.trials == 0 {
            return Err(Invalid::new("simulation.trials", 0, "must be at least 1"));
        }
        if self.trajectory.points < 2 {
            return Err(Invalid::new(
                "simulation.trajectory.points",
                self.trajectory.points,
                "must be at least 2",
            ));
        }
        if !(self.rate.si.is_finite() && self.rate.si > 0.0) {
            return Err(Invalid::new(
                "simulation.rate",
                format!("{} Hz", self.rate.si),
                "must be positive",
            ));
        }
        if self.trajectory.cycles.iter().any(|c| !c.is_finite()) {
            return Err(Invalid::new(
                "simulation.trajectory.cycles",
                format!("{:?}", self.trajectory.cycles),
                "must be finite",
            ));
        }
        Ok(())
    }

    fn to_json(&self, _rig: &Rig) -> serde_json::Value {
        serde_json::json!({
            "trials": self.trials,
            "seed": self.seed,
            "trajectory": {
                "points": self.trajectory.points,
                "cycles": self.trajectory.cycles,
                "phase": self.trajectory.phase.map(|a| a.si),
            },
            "magnet_position_error": vector3(&self.magnet_position_error).as_slice(),
            "magnet_rotation_error": self.magnet_rotation_error.map(|a| a.si),
            "background_field": vector3(&self.background_field).as_slice(),
            "rate": self.rate.si,
            "truth_model": self.truth_model.as_ref().map(|m| serde_json::json!({
                "model": m.typetag_name(),
                "moment": m.moment(),
                "geometry": m.geometry(),
            })),
        })
    }
}

magtrack_core::register_section!(SimulationConfig);

/// The rig's `[simulation]` section.
pub fn simulation(rig: &Rig) -> &SimulationConfig {
    rig.section::<SimulationConfig>()
}

/// The field model the first magnet's simulated readings come from: the simulation's truth
/// model, else the magnet's own.
pub fn truth_model(rig: &Rig) -> &std::sync::Arc<dyn FieldModel> {
    simulation(rig)
        .truth_model
        .as_ref()
        .unwrap_or(&rig.magnets[0].model)
}
