//! The simulated sensor in real time: readings at the rig's sample rate along its trajectory, with
//! the full error model, so the live pipeline runs with no hardware. Sample k of every sensor
//! belongs to the time slot k / rate since the Unix epoch, and the magnet's place on the path is a
//! function of that slot, so separate sensor processes agree on where the magnet is.

use magtrack_core::clock::host_ns;
use magtrack_core::{
    DriverError, DriverEvent, FieldModel, MagnetState, Reading, SampleSource, SensorPose,
};
use magtrack_sim::run::measure;
use magtrack_sim::{ErrorModel, World};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::time::Duration;

pub struct LiveSimulation {
    model: Arc<dyn FieldModel>,
    path: Vec<Vector3<f64>>,
    errors: ErrorModel,
    /// The background and the still magnets' field at this sensor, T, rig frame.
    background: Vector3<f64>,
    sensor: usize,
    pose: SensorPose,
    moment: Vector3<f64>,
    period_ns: u64,
    next_slot: u64,
    rng: ChaCha8Rng,
    announced: bool,
}

impl LiveSimulation {
    /// The sensor at `sensor` of `world`.
    pub fn new(world: &World, sensor: usize) -> Result<Self, DriverError> {
        let spec = world
            .sensors
            .get(sensor)
            .ok_or_else(|| DriverError::new(format!("no sensor at index {sensor}")))?;
        let period_ns = ((1e9 / world.rate).round() as u64).max(1);
        Ok(LiveSimulation {
            model: Arc::clone(&world.model),
            path: world.path.clone(),
            background: spec.background,
            errors: world.errors.clone(),
            sensor,
            pose: spec.pose,
            moment: world.moment,
            period_ns,
            next_slot: host_ns() / period_ns + 1,
            rng: ChaCha8Rng::seed_from_u64(world.seed.wrapping_add(1000 + sensor as u64)),
            announced: false,
        })
    }
}

/// Where the magnet is (mount point, m) at a time slot of the live simulation.
pub fn truth_at(path: &[Vector3<f64>], slot: u64) -> Vector3<f64> {
    path[(slot % path.len() as u64) as usize]
}

impl SampleSource for LiveSimulation {
    fn next_event(&mut self, timeout: Duration) -> Result<Option<DriverEvent>, DriverError> {
        if !self.announced {
            self.announced = true;
            return Ok(Some(DriverEvent::Connected {
                description: format!(
                    "simulated sensor {} at {} Hz",
                    self.sensor,
                    1e9 / self.period_ns as f64
                ),
            }));
        }
        let due = self.next_slot * self.period_ns;
        let now = host_ns();
        if due > now {
            let wait = Duration::from_nanos(due - now);
            if wait > timeout {
                std::thread::sleep(timeout);
                return Ok(None);
            }
            std::thread::sleep(wait);
        }
        let slot = self.next_slot;
        self.next_slot += 1;
        let magnet = MagnetState {
            position: truth_at(&self.path, slot) + self.errors.magnet_position,
            moment: self.errors.magnet_rotation * self.moment,
        };
        let field = measure(
            &[(self.model.as_ref(), magnet)],
            self.background,
            &self.pose,
            &self.errors.sensors[self.sensor],
            &self.errors.noise[self.sensor],
            &mut self.rng,
        );
        Ok(Some(DriverEvent::Reading(Reading {
            t_ns: slot * self.period_ns,
            field,
        })))
    }
}
