//! A simulated magnetometer. The simulator draws its readings from the true field through the seed
//! study's sensor error model (Eq. 4: per-axis scale, bias, noise, resolution) and its setup errors
//! (Eq. 6: position and rotation of the sensor on its mount). White noise and resolution come from
//! the sensor's `noise` table, which the tracker also uses; these keys are what the tracker does
//! not know.

#![warn(missing_docs)]

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::units::{vector3, Angle, FluxDensity, Length};
use magtrack_core::{DriverError, Invalid, OpenContext, SampleSource, Sensor, SensorErrors};
use magtrack_sim::{SimulatedDriver, World};
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

pub mod live;

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// The `simulated` sensor driver: the errors the simulator gives this sensor's readings. Every
/// key defaults to an ideal sensor.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Simulated {
    /// Per-axis gain (Eq. 4); 1 is ideal.
    #[serde(default = "unit_scale")]
    pub scale: [f64; 3],
    /// Symmetric cross-axis gains (xy, xz, yz): non-orthogonality of the axes.
    #[serde(default)]
    pub non_orthogonality: [f64; 3],
    /// Per-axis bias, sensor frame.
    #[serde(default)]
    pub bias: [FluxDensity; 3],
    /// True minus nominal position, rig frame.
    #[serde(default)]
    pub position_error: [Length; 3],
    /// Rotation of the true sensor frame against the nominal one (roll, pitch, yaw).
    #[serde(default)]
    pub rotation_error: [Angle; 3],
}

fn unit_scale() -> [f64; 3] {
    [1.0; 3]
}

impl Default for Simulated {
    fn default() -> Self {
        Simulated {
            scale: unit_scale(),
            non_orthogonality: [0.0; 3],
            bias: Default::default(),
            position_error: Default::default(),
            rotation_error: Default::default(),
        }
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Sensor,
    name: "simulated",
    summary: "simulated magnetometer: scale, non-orthogonality, bias (Eq. 4) and mount errors (Eq. 6) on top of the sensor's noise and resolution",
    keys: &[
        KeyInfo { name: "scale", kind: "3 numbers", default: "[1, 1, 1]", doc: "per-axis gain" },
        KeyInfo { name: "non_orthogonality", kind: "3 numbers", default: "[0, 0, 0]", doc: "symmetric cross-axis gains xy, xz, yz" },
        KeyInfo { name: "bias", kind: "3 flux densities", default: "0", doc: "per-axis bias, sensor frame" },
        KeyInfo { name: "position_error", kind: "3 lengths", default: "0", doc: "true minus nominal sensor position, rig frame" },
        KeyInfo { name: "rotation_error", kind: "3 angles", default: "0", doc: "roll, pitch, yaw of the true sensor frame against the nominal one" },
    ],
    example: "",
}

impl Simulated {
    /// The errors the simulator injects for this sensor (the rig's `range` is added by the
    /// simulator's error model).
    pub fn errors(&self) -> SensorErrors {
        let [roll, pitch, yaw] = self.rotation_error.map(|a| a.si);
        SensorErrors {
            scale: Vector3::from(self.scale),
            cross: Vector3::from(self.non_orthogonality),
            bias: vector3(&self.bias),
            position_offset: vector3(&self.position_error),
            rotation_offset: Rotation3::from_euler_angles(roll, pitch, yaw).into_inner(),
            full_scale: None,
        }
    }
}

fn simulated_errors(driver: &dyn Sensor) -> Option<SensorErrors> {
    driver.downcast_ref::<Simulated>().map(Simulated::errors)
}

inventory::submit! {
    SimulatedDriver { errors: simulated_errors }
}

#[typetag::serde(name = "simulated")]
impl Sensor for Simulated {
    /// Draws from the simulated world in `cx.world` (the sim crate's [`World`]), which the caller
    /// builds from the rig.
    fn open(&self, cx: &OpenContext) -> Result<Box<dyn SampleSource>, DriverError> {
        let world = cx
            .world
            .and_then(|w| w.downcast_ref::<World>())
            .ok_or_else(|| {
                DriverError::new(format!(
                    "sensor {:?} (simulated): opened without a simulated world; open it through \
                     the live pipeline (`magtrack sensor`), which builds one from the rig",
                    cx.id
                ))
            })?;
        Ok(Box::new(live::LiveSimulation::new(world, cx.index)?))
    }

    fn validate(&self) -> Result<(), Invalid> {
        for (axis, &s) in self.scale.iter().enumerate() {
            if !(s.is_finite() && s > 0.0) {
                return Err(Invalid::new(
                    format!("scale[{axis}]"),
                    s,
                    "must be positive and finite",
                ));
            }
        }
        if let Some(c) = self
            .non_orthogonality
            .iter()
            .find(|c| !c.is_finite() || c.abs() >= 0.5)
        {
            return Err(Invalid::new(
                "non_orthogonality",
                c,
                "must be finite and below 0.5",
            ));
        }
        Ok(())
    }
}
