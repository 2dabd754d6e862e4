//! Checks of a rig's geometry when it is loaded: layouts that raise no error but make poses
//! meaningless or weak. They warn; the rig still loads, since a user may mean it.

use crate::problem::{SensorGeometry, SIGMA_FLOOR};
use magtrack_core::rig::Rig;
use magtrack_core::units::vector3;
use magtrack_core::MagnetState;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Sensors closer than this are at the same place: the second adds no geometry.
const SAME_PLACE: f64 = 1e-3;
/// Points per axis of the workspace grid the information is checked on.
const GRID: usize = 7;
/// Smallest to largest eigenvalue of the Fisher information below which a direction of the
/// position counts as undetermined (the bound along it is 1e5 times the best one).
const WEAK: f64 = 1e-10;

/// One line per problem found, in words a user can act on; empty for a sound rig.
pub fn rig_warnings(rig: &Rig) -> Vec<String> {
    let mut warnings = Vec::new();
    let mm = |v: &Vector3<f64>| format!("({:.1}, {:.1}, {:.1}) mm", v.x * 1e3, v.y * 1e3, v.z * 1e3);
    for (i, a) in rig.sensors.iter().enumerate() {
        for b in &rig.sensors[i + 1..] {
            let apart = (a.position - b.position).norm();
            if apart < SAME_PLACE {
                warnings.push(format!(
                    "sensors {} and {} are at the same position {} ({:.3} mm apart): together they add no geometry",
                    a.id,
                    b.id,
                    mm(&a.position),
                    apart * 1e3
                ));
            }
        }
    }
    let (min, max) = (
        vector3(&rig.simulation.workspace.min),
        vector3(&rig.simulation.workspace.max),
    );
    let inside = |p: &Vector3<f64>| (0..3).all(|i| p[i] >= min[i] && p[i] <= max[i]);
    for s in &rig.sensors {
        if inside(&s.position) {
            warnings.push(format!(
                "sensor {} at {} is inside the workspace {} to {}: the magnet can reach it, where the field model and the sensor's range fail",
                s.id,
                mm(&s.position),
                mm(&min),
                mm(&max)
            ));
        }
    }
    if let Some(warning) = undetermined_position(rig, &min, &max) {
        warnings.push(warning);
    }
    warnings
}

/// Whether somewhere on a grid over the workspace the readings leave a direction of the magnet's
/// position undetermined (the Fisher information is singular there), and where it is worst.
fn undetermined_position(rig: &Rig, min: &Vector3<f64>, max: &Vector3<f64>) -> Option<String> {
    let sensors: Vec<SensorGeometry> = rig
        .sensors
        .iter()
        .map(|s| SensorGeometry {
            position: s.position,
            rig_to_sensor: s.rotation.transpose(),
            weight: 1.0 / s.noise.sigma().max(SIGMA_FLOOR),
        })
        .collect();
    let moment = rig.magnet.direction * rig.magnet.strength;
    let model = rig.magnet.model.as_ref();
    // Points found weak, and the weakest: (information ratio, point, undetermined direction).
    let mut weak = 0;
    let mut worst: Option<(f64, Vector3<f64>, Vector3<f64>)> = None;
    let step = |i: usize| i as f64 / (GRID - 1) as f64;
    for ix in 0..GRID {
        for iy in 0..GRID {
            for iz in 0..GRID {
                let t = Vector3::new(step(ix), step(iy), step(iz));
                let p = min + (max - min).component_mul(&t);
                let state = MagnetState {
                    position: p,
                    moment,
                };
                let mut fisher = Matrix3::zeros();
                for s in &sensors {
                    let (_, j) = model.field_and_jacobian(&state, &s.position);
                    let jw = s.rig_to_sensor * j.d_position * s.weight;
                    fisher += jw.transpose() * jw;
                }
                let eigen = SymmetricEigen::new(fisher);
                let (k, smallest) = eigen.eigenvalues.argmin();
                let largest = eigen.eigenvalues.max();
                let ratio = if largest > 0.0 { smallest / largest } else { 0.0 };
                if ratio.is_nan() || ratio < WEAK {
                    weak += 1;
                    if worst.is_none_or(|(r, _, _)| ratio < r) {
                        worst = Some((ratio, p, eigen.eigenvectors.column(k).into_owned()));
                    }
                }
            }
        }
    }
    let (ratio, p, direction) = worst?;
    Some(format!(
        "the magnet's position is undetermined at {weak} of {} workspace grid points: worst at ({:.1}, {:.1}, {:.1}) mm, along ({:.2}, {:.2}, {:.2}) (information ratio {ratio:.1e}); add or move sensors",
        GRID * GRID * GRID,
        p.x * 1e3,
        p.y * 1e3,
        p.z * 1e3,
        direction.x,
        direction.y,
        direction.z
    ))
}

/// What a user should know of how the rig is tracked, though nothing is wrong with it.
pub fn rig_notes(rig: &Rig) -> Vec<String> {
    let mut notes = Vec::new();
    let readings = 3 * rig.sensors.len();
    let unknowns = crate::state::Layout::of(&rig.tracking.estimate)
        .unwrap_or(crate::state::Layout::POSITION)
        .dim();
    if readings <= unknowns {
        notes.push(format!(
            "{readings} readings per frame for {unknowns} unknowns leave no degrees of freedom: the chi-square test of a pose is impossible, and a wrong pose (the mirror image through the sensor) is refused only by the workspace (with its {} m margin) and the keep-out radius",
            rig.tracking.gate.workspace_margin.si
        ));
    }
    notes
}

