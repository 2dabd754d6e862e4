//! The simulated sensor in real time: readings at the rig's sample rate along its trajectory, with
//! the full error model, so the live pipeline runs with no hardware. Sample k of every sensor
//! belongs to the time slot k / rate since the Unix epoch, and the magnet's place on the path is a
//! function of that slot, so separate sensor processes agree on where the magnet is.

use magtrack_core::clock::host_ns;
use magtrack_core::{DriverError, DriverEvent, Reading, SampleSource, SensorPose};
use magtrack_sim::run::measure;
use magtrack_sim::World;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Duration;

/// One simulated sensor's live sample source: a reading per time slot of the rig's rate, drawn
/// when its slot has come.
pub struct LiveSimulation {
    /// The moving magnet's path, axes, truth model and the error sources.
    world: World,
    /// The background and the still magnets' field at this sensor, T, rig frame.
    background: Vector3<f64>,
    sensor: usize,
    pose: SensorPose,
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
            world: world.clone(),
            background: spec.background,
            sensor,
            pose: spec.pose,
            period_ns,
            next_slot: host_ns() / period_ns + 1,
            rng: ChaCha8Rng::seed_from_u64(world.seed.wrapping_add(1000 + sensor as u64)),
            announced: false,
        })
    }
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
        // The pose `simulate` gives the magnet at this point of the path, axis swing and all.
        let magnet = self.world.magnet_at(slot);
        let errors = &self.world.errors;
        let field = measure(
            &[(self.world.model.as_ref(), magnet)],
            self.background,
            &self.pose,
            &errors.sensors[self.sensor],
            &errors.noise[self.sensor],
            &mut self.rng,
        );
        Ok(Some(DriverEvent::Reading(Reading {
            t_ns: slot * self.period_ns,
            field,
        })))
    }
}
