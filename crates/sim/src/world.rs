//! The simulated world a live simulated sensor draws its readings from, built once from the rig:
//! the simulated driver is opened with a small context carrying this, not with the rig.

use crate::config::{simulation, truth_model};
use crate::trajectory::{axis_at, lissajous};
use crate::ErrorModel;
use magtrack_core::{FieldModel, MagnetState, Rig, SensorPose};
use nalgebra::Vector3;
use std::sync::Arc;

// A simulating driver of a rig is opened on the rig's world, made here.
inventory::submit! {
    magtrack_core::sensor::SimulatedWorld {
        make: |rig, driver| {
            crate::simulated_errors(driver)
                .map(|_| Box::new(World::from_rig(rig)) as Box<dyn std::any::Any + Send + Sync>)
        },
    }
}

/// Where a sensor nominally sits, and the field that does not move at its true place.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldSensor {
    /// Nominal pose.
    pub pose: SensorPose,
    /// The background and the still magnets' field at the sensor's true place, T, rig frame.
    pub background: Vector3<f64>,
}

/// The rig's simulation as live simulated sensors need it: the first magnet moves along the
/// simulation's path, the others stay at their nominal poses (their field joins the background).
#[derive(Debug, Clone)]
pub struct World {
    /// The truth model of the moving magnet.
    pub model: Arc<dyn FieldModel>,
    /// The moving magnet's path (mount point, m), one point per time slot, repeated.
    pub path: Vec<Vector3<f64>>,
    /// Its axis (unit) at each point of the path: the nominal one turned by
    /// `[simulation.trajectory] swing`, as `simulate` turns it.
    pub axes: Vec<Vector3<f64>>,
    /// Every error source (per sensor and the magnet's).
    pub errors: ErrorModel,
    /// Per sensor, rig order.
    pub sensors: Vec<WorldSensor>,
    /// The moving magnet's strength, A m^2.
    pub strength: f64,
    /// Sample rate, Hz.
    pub rate: f64,
    /// The simulation's seed (each sensor draws from its own stream of it).
    pub seed: u64,
}

impl World {
    /// The world the rig's `[simulation]` describes.
    pub fn from_rig(rig: &Rig) -> World {
        let errors = ErrorModel::from_rig(rig);
        let sensors = rig
            .sensors
            .iter()
            .zip(&errors.sensors)
            .map(|(spec, e)| {
                let at = spec.pose.position + e.position_offset;
                let still = rig.magnets[1..]
                    .iter()
                    .map(|m| m.model.field(&m.state_at(m.position), &at))
                    .sum::<Vector3<f64>>();
                WorldSensor {
                    pose: spec.pose,
                    background: errors.background + still,
                }
            })
            .collect();
        let sim = simulation(rig);
        let nominal = rig.magnets[0].direction;
        World {
            model: Arc::clone(truth_model(rig)),
            path: lissajous(sim, &rig.tracking.volume),
            axes: (0..sim.trajectory.points)
                .map(|k| axis_at(sim, &nominal, k, 0.0))
                .collect(),
            errors,
            sensors,
            strength: rig.magnets[0].strength,
            rate: sim.rate.si,
            seed: sim.seed,
        }
    }

    /// The moving magnet's true pose at a time slot (slot k is the path's point k mod its
    /// length): the path's point and axis, through the magnet's setup errors.
    pub fn magnet_at(&self, slot: u64) -> MagnetState {
        let k = (slot % self.path.len() as u64) as usize;
        MagnetState {
            position: self.path[k] + self.errors.magnet_position,
            moment: self.errors.magnet_rotation * self.axes[k] * self.strength,
        }
    }
}
