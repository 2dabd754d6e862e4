//! Sensors: the drivers that produce magnetometer samples, and the noise model the tracker trusts.

use nalgebra::{Matrix3, Vector3};
use std::any::Any;
use std::fmt::Debug;
use std::path::Path;

/// The errors a simulated sensor adds to the truth (seed study Eq. 4-6). Hardware drivers have none:
/// their errors are real. The simulator reads them from the simulated driver's options (the sim
/// crate's `simulated_errors`), not through the [`Sensor`] trait.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorErrors {
    /// Per-axis gain s in B_sensor = s B_true + b + e (Eq. 4); 1 is ideal.
    pub scale: Vector3<f64>,
    /// Symmetric cross-axis gains (xy, xz, yz): the non-orthogonality an ellipsoid fit removes.
    pub cross: Vector3<f64>,
    /// Bias b, T, sensor frame.
    pub bias: Vector3<f64>,
    /// True position minus nominal position, m, rig frame (e_sensor, Eq. 6).
    pub position_offset: Vector3<f64>,
    /// True sensor-to-rig rotation = nominal rotation * this (R_sensor error).
    pub rotation_offset: Matrix3<f64>,
    /// Full scale, T: a component beyond it reads as the limit (saturation), as real parts do.
    /// The rig's `range` of the sensor.
    pub full_scale: Option<f64>,
}

impl Default for SensorErrors {
    fn default() -> Self {
        SensorErrors {
            scale: Vector3::repeat(1.0),
            cross: Vector3::zeros(),
            bias: Vector3::zeros(),
            position_offset: Vector3::zeros(),
            rotation_offset: Matrix3::identity(),
            full_scale: None,
        }
    }
}

impl SensorErrors {
    /// The gain matrix: per-axis scale on the diagonal, cross-axis gains off it (symmetric).
    pub fn distortion(&self) -> Matrix3<f64> {
        let (s, c) = (self.scale, self.cross);
        Matrix3::new(s.x, c.x, c.y, c.x, s.y, c.z, c.y, c.z, s.z)
    }
}

/// One live reading from a driver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Nanoseconds since the Unix epoch, the one clock all drivers stamp with (frames are
    /// assembled across sensors by it): the device's timestamp anchored to the host's wall clock
    /// where the device has one, else the host's wall clock at arrival.
    pub t_ns: u64,
    /// Flux density, T, in the sensor's own frame.
    pub field: Vector3<f64>,
}

/// One sensor's reading in a frame, from frame assembly to the tracker: the sensor's index in the
/// rig and its field, T, in the sensor's own frame (corrected stage by stage before the solve).
/// The time is the frame's, not each reading's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorReading {
    /// The sensor's index in the rig (`rig.sensors`).
    pub sensor: usize,
    /// Flux density, T, sensor frame.
    pub field: Vector3<f64>,
}

impl SensorReading {
    /// Sensor `sensor`'s (its index in the rig) reading `field`, T, sensor frame.
    pub fn new(sensor: usize, field: Vector3<f64>) -> Self {
        SensorReading { sensor, field }
    }
}

/// What a running driver reports.
#[derive(Debug, Clone, PartialEq)]
pub enum DriverEvent {
    /// A reading of the sensor.
    Reading(Reading),
    /// Input that could not be used, with its reason (garbage line, wrong unit, out of range...).
    Dropped {
        /// Why, for a person; a sensor's [`DropCounts`] count its drops by this text.
        reason: String,
    },
    /// The device went away; the driver keeps trying to reconnect.
    Disconnected {
        /// Why, for a person (detached, port gone, ...).
        reason: String,
    },
    /// The device is back.
    Connected {
        /// Which device, and how it is reached, for a person.
        description: String,
    },
}

/// Counts of what a driver dropped, by reason.
pub type DropCounts = std::collections::BTreeMap<String, u64>;

/// Why a driver cannot run at all (as opposed to a recoverable disconnect, which it reports as a
/// [`DriverEvent`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct DriverError {
    /// What is wrong and how to fix it, for a person.
    pub message: String,
}

impl DriverError {
    /// An error saying `message`.
    pub fn new(message: impl Into<String>) -> Self {
        DriverError {
            message: message.into(),
        }
    }
}

/// A running driver: a stream of events.
pub trait SampleSource: Send {
    /// Waits up to `timeout` for the next event; `Ok(None)` when none came in time.
    fn next_event(
        &mut self,
        timeout: std::time::Duration,
    ) -> Result<Option<DriverEvent>, DriverError>;
}

/// What a driver is opened with: which sensor it serves and where its relative paths start. Not
/// the rig: a driver knows its own options and this, nothing of the other sensors or sections.
#[derive(Clone, Copy)]
pub struct OpenContext<'a> {
    /// The sensor's id in the rig (for messages).
    pub id: &'a str,
    /// The sensor's index in the rig (the `sensor` of its readings).
    pub index: usize,
    /// Where relative paths in the driver's options resolve: the rig file's folder.
    pub base_dir: &'a Path,
    /// The simulated world, for a driver that draws its readings from a simulation instead of a
    /// device (the simulated driver takes the sim crate's `World`; the core does not know its
    /// type). None where the caller runs no simulation; hardware drivers ignore it.
    pub world: Option<&'a (dyn Any + Send + Sync)>,
}

impl<'a> OpenContext<'a> {
    /// The context of the sensor at `index` of `rig`, with no simulated world.
    pub fn of(rig: &'a crate::Rig, index: usize) -> Self {
        OpenContext {
            id: rig.sensors.get(index).map_or("?", |s| s.id.as_str()),
            index,
            base_dir: rig.source.parent().unwrap_or(Path::new(".")),
            world: None,
        }
    }
}

impl Debug for OpenContext<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenContext")
            .field("id", &self.id)
            .field("index", &self.index)
            .field("base_dir", &self.base_dir)
            .field("world", &self.world.is_some())
            .finish()
    }
}

/// How a crate that simulates makes the world a simulating driver draws from
/// (`inventory::submit!`): whoever opens drivers asks this registry, so it need not link the
/// simulator to run a real driver, and links nothing more to run a simulated one.
pub struct SimulatedWorld {
    /// The world for `driver` of `rig`, if `driver` simulates; None for a hardware driver.
    pub make: fn(rig: &crate::Rig, driver: &dyn Sensor) -> Option<Box<dyn Any + Send + Sync>>,
}

inventory::collect!(SimulatedWorld);

/// The simulated world for `driver` of `rig` (for [`OpenContext::world`]), from the crate that
/// registered one for it; None for a hardware driver, or when no simulator is linked.
pub fn simulated_world(
    rig: &crate::Rig,
    driver: &dyn Sensor,
) -> Option<Box<dyn Any + Send + Sync>> {
    inventory::iter::<SimulatedWorld>
        .into_iter()
        .find_map(|registered| (registered.make)(rig, driver))
}

/// Any `'static` type as [`Any`], so a [`Sensor`] behind `dyn` can be downcast to its options
/// ([`dyn Sensor::downcast_ref`]). Implemented for every type; plugins write nothing.
pub trait AsAny {
    /// Itself as [`Any`].
    fn as_any(&self) -> &dyn Any;
}

impl<T: Any> AsAny for T {
    fn as_any(&self) -> &dyn Any {
        self
    }
}

/// A sensor driver plugin (`[sensors.driver]` in a rig).
#[typetag::serde(tag = "type")]
pub trait Sensor: AsAny + Debug + Send + Sync {
    /// Starts the driver for the sensor `cx` names (relative paths resolve against
    /// `cx.base_dir`). An error says what is missing and how to fix it.
    fn open(&self, cx: &OpenContext) -> Result<Box<dyn SampleSource>, DriverError>;

    /// Checks the options; the error names the key and the bad value.
    fn validate(&self) -> Result<(), crate::error::Invalid> {
        Ok(())
    }
}

impl dyn Sensor + '_ {
    /// The driver's options as the plugin's own type, if it is one (for a crate that knows the
    /// plugin, such as the simulator reading the simulated driver's errors).
    pub fn downcast_ref<T: Sensor + Any>(&self) -> Option<&T> {
        self.as_any().downcast_ref()
    }
}

/// A model error of `relative` of the field at field `at` (T), growing as the field's power
/// `power`: relative |b| (|b| / at)^(power - 1), T.
pub fn model_error(relative: f64, at: f64, power: f64, field: f64) -> f64 {
    match power == 1.0 {
        true => relative * field,
        false => relative * field * (field / at).powf(power - 1.0),
    }
}

/// What the tracker assumes about a sensor's measurement noise.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct NoiseModel {
    /// White noise, 1 sigma per axis, T.
    pub white: f64,
    /// Quantisation step (resolution), T.
    pub resolution: f64,
    /// Model error, a fraction of the magnet's field at the sensor (0 for none), at the field
    /// `relative_at`; it grows as the field's power `relative_power` (1: in proportion).
    pub relative: f64,
    /// The field magnitude at which `relative` holds, T (unused when `relative_power` is 1).
    pub relative_at: f64,
    /// How the model error grows with the field |b|: relative |b| (|b| / relative_at)^(power - 1).
    /// 1 for a gain-like error; a dipole's error for a finite magnet or a sensor's misplacement
    /// grow faster (5/3 and 4/3 for a field falling as r^-3).
    pub relative_power: f64,
}

impl NoiseModel {
    /// White noise and resolution alone, no model error.
    pub const fn white(white: f64, resolution: f64) -> Self {
        NoiseModel {
            white,
            resolution,
            relative: 0.0,
            relative_at: 1.0,
            relative_power: 1.0,
        }
    }

    /// The model error's 1 sigma per axis at a magnet field of magnitude `field` (T).
    pub fn model_error(&self, field: f64) -> f64 {
        model_error(self.relative, self.relative_at, self.relative_power, field)
    }

    /// Per-axis sigma without the magnet: white noise plus quantisation treated as uniform noise
    /// of variance q^2 / 12.
    pub fn sigma(&self) -> f64 {
        (self.white * self.white + self.resolution * self.resolution / 12.0).sqrt()
    }

    /// Per-axis sigma of a reading whose magnet field has magnitude `field` (T): [`sigma`](Self::sigma)
    /// and the model error ([`model_error`](Self::model_error)) in quadrature.
    pub fn sigma_at(&self, field: f64) -> f64 {
        let model = self.model_error(field);
        (self.white * self.white + self.resolution * self.resolution / 12.0 + model * model).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_model_error_grows_as_the_fields_power_from_where_it_is_stated() {
        let noise = NoiseModel {
            relative: 0.01,
            relative_at: 10e-6,
            relative_power: 2.0,
            ..NoiseModel::white(3e-7, 0.0)
        };
        // 1 % at 10 uT; at 20 uT 1 % of 20 uT times (20 / 10)^1.
        assert!((noise.model_error(10e-6) - 1e-7).abs() < 1e-20);
        assert!((noise.model_error(20e-6) - 4e-7).abs() < 1e-20);
        assert!((noise.sigma_at(20e-6) - 5e-7).abs() < 1e-20);
        // In proportion, wherever it is stated.
        let proportional = NoiseModel {
            relative: 0.01,
            ..NoiseModel::white(0.0, 0.0)
        };
        assert!((proportional.model_error(20e-6) - 2e-7).abs() < 1e-20);
    }
}
