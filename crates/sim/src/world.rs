//! The simulated world a live simulated sensor draws its readings from, built once from the rig:
//! the simulated driver is opened with a small context carrying this, not with the rig.

use crate::config::{simulation, truth_model};
use crate::trajectory::lissajous;
use crate::ErrorModel;
use magtrack_core::{FieldModel, Rig, SensorPose};
use nalgebra::Vector3;
use std::sync::Arc;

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
    /// Every error source (per sensor and the magnet's).
    pub errors: ErrorModel,
    /// Per sensor, rig order.
    pub sensors: Vec<WorldSensor>,
    /// The moving magnet's nominal moment (direction times strength).
    pub moment: Vector3<f64>,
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
        World {
            model: Arc::clone(truth_model(rig)),
            path: lissajous(simulation(rig), &rig.tracking.volume),
            errors,
            sensors,
            moment: rig.magnets[0].direction * rig.magnets[0].strength,
            rate: simulation(rig).rate.si,
            seed: simulation(rig).seed,
        }
    }
}
