//! The seed study's Figure 4 set: one error source at a time, everything else zero.

use crate::errors::ErrorModel;
use magtrack_core::rig::Rig;
use nalgebra::{Rotation3, Vector3};

/// One case of the sweep.
#[derive(Debug, Clone)]
pub struct SweepCase {
    /// What it injects and how much, e.g. "bias 5 mG".
    pub name: String,
    /// The error model of the case: that one source set, every other zero.
    pub errors: ErrorModel,
}

const MILLIGAUSS: f64 = 1e-7;

/// Figure 4's error sources, one at a time, at magnitudes of the seed study's set-up: 3 mG
/// resolution (the PhidgetSpatial's), 3 mG white noise, a 2 % scale error on one axis, 5 mG bias,
/// 1 mm sensor and magnet position errors and 1 degree sensor and magnet rotation errors.
pub fn default_sweep(rig: &Rig) -> Vec<SweepCase> {
    let n = rig.sensors.len();
    let case = |name: &str, edit: &dyn Fn(&mut ErrorModel)| {
        let mut errors = ErrorModel::none(n);
        edit(&mut errors);
        SweepCase {
            name: name.to_string(),
            errors,
        }
    };
    let one_degree_about_x = Rotation3::from_euler_angles(1f64.to_radians(), 0.0, 0.0).into_inner();
    vec![
        case("resolution 3 mG", &|e| {
            e.noise
                .iter_mut()
                .for_each(|noise| noise.resolution = 3.0 * MILLIGAUSS)
        }),
        case("white noise 3 mG", &|e| {
            e.noise
                .iter_mut()
                .for_each(|noise| noise.white = 3.0 * MILLIGAUSS)
        }),
        case("scale 2 % (y axis)", &|e| {
            e.sensors
                .iter_mut()
                .for_each(|s| s.scale = Vector3::new(1.0, 1.02, 1.0))
        }),
        case("bias 5 mG", &|e| {
            e.sensors
                .iter_mut()
                .for_each(|s| s.bias = Vector3::repeat(5.0 * MILLIGAUSS))
        }),
        case("sensor position 1 mm (x)", &|e| {
            e.sensors
                .iter_mut()
                .for_each(|s| s.position_offset = Vector3::new(1e-3, 0.0, 0.0))
        }),
        case("sensor rotation 1 deg (x)", &|e| {
            e.sensors
                .iter_mut()
                .for_each(|s| s.rotation_offset = one_degree_about_x)
        }),
        case("magnet position 1 mm (x)", &|e| {
            e.magnet_position = Vector3::new(1e-3, 0.0, 0.0)
        }),
        case("magnet rotation 1 deg (x)", &|e| {
            e.magnet_rotation = one_degree_about_x
        }),
    ]
}
