//! Checks of a rig's geometry when it is loaded: layouts that raise no error but make poses
//! meaningless or weak. They warn; the rig still loads, since a user may mean it.

use crate::crlb::position_fisher;
use crate::pose_problem::fisher;
use crate::state::{Layout, MagnetStates};
use crate::weighted_sensor::WeightedSensor;
use magtrack_core::rig::{EstimatedState, Rig};
use magtrack_core::MagnetState;
use nalgebra::{DMatrix, SymmetricEigen, Vector3};

/// Sensors closer than this are at the same place: the second adds no geometry.
const SAME_PLACE: f64 = 1e-3;
/// Points per axis of the grid over the tracked volume the information is checked on.
const GRID: usize = 7;
/// Smallest to largest eigenvalue of the Fisher information below which a direction of the
/// position counts as undetermined (the bound along it is 1e5 times the best one).
const WEAK: f64 = 1e-10;

/// One line per problem found, in words a user can act on; empty for a sound rig.
pub fn rig_warnings(rig: &Rig) -> Vec<String> {
    let mut warnings = Vec::new();
    let mm =
        |v: &Vector3<f64>| format!("({:.1}, {:.1}, {:.1}) mm", v.x * 1e3, v.y * 1e3, v.z * 1e3);
    for (i, a) in rig.sensors.iter().enumerate() {
        for b in &rig.sensors[i + 1..] {
            let apart = (a.pose.position - b.pose.position).norm();
            if apart < SAME_PLACE {
                warnings.push(format!(
                    "sensors {} and {} are at the same position {} ({:.3} mm apart): together they add no geometry",
                    a.id,
                    b.id,
                    mm(&a.pose.position),
                    apart * 1e3
                ));
            }
        }
    }
    let (min, max) = (rig.tracking.volume.lo(), rig.tracking.volume.hi());
    let inside = |p: &Vector3<f64>| (0..3).all(|i| p[i] >= min[i] && p[i] <= max[i]);
    for s in &rig.sensors {
        if inside(&s.pose.position) {
            warnings.push(format!(
                "sensor {} at {} is inside the tracked volume {} to {}: the magnet can reach it, where the field model and the sensor's range fail",
                s.id,
                mm(&s.pose.position),
                mm(&min),
                mm(&max)
            ));
        }
    }
    // Each magnet on its own over the grid (the others elsewhere add only their own unknowns).
    for m in 0..rig.magnets.len() {
        let named = |warning: String| match rig.magnets.len() {
            1 => warning,
            _ => format!("magnet {}: {warning}", rig.magnets[m].id),
        };
        if let Some(warning) = undetermined_position(rig, m, &min, &max) {
            warnings.push(named(warning));
        }
        if let Some(warning) = undetermined_states(rig, m, &min, &max) {
            warnings.push(named(warning));
        }
    }
    warnings
}

/// With more than the position estimated: whether somewhere on the grid the readings cannot
/// tell the estimated states apart, naming them. The states' units differ (m, rad, A m^2, T),
/// so the test is on the Fisher matrix scaled to unit diagonal: its smallest eigenvalue is the
/// share of a state's information that no combination of the others lacks.
fn undetermined_states(
    rig: &Rig,
    m: usize,
    min: &Vector3<f64>,
    max: &Vector3<f64>,
) -> Option<String> {
    let magnet = &rig.magnets[m];
    let states = MagnetStates::of(&magnet.estimate);
    let layout = Layout::single(
        states,
        rig.tracking.estimate.contains(&EstimatedState::Background),
    );
    if layout == Layout::POSITION {
        return None;
    }
    let mut names = vec!["x", "y", "z"];
    if states.direction {
        names.extend(["direction", "direction"]);
    }
    if states.strength {
        names.push("strength");
    }
    if layout.background {
        names.extend(["background x", "background y", "background z"]);
    }
    let sensors = WeightedSensor::of_rig(rig);
    let moment = magnet.direction * magnet.strength;
    // Points found weak, and the weakest: (information ratio, point, its eigenvector).
    type Weakest = Option<(f64, Vector3<f64>, Vec<f64>)>;
    let (mut weak, mut worst): (usize, Weakest) = (0, None);
    let step = |i: usize| i as f64 / (GRID - 1) as f64;
    for ix in 0..GRID {
        for iy in 0..GRID {
            for iz in 0..GRID {
                let p =
                    min + (max - min).component_mul(&Vector3::new(step(ix), step(iy), step(iz)));
                let state = MagnetState {
                    position: p,
                    moment,
                };
                let Some(f) = fisher(&[(magnet.model.as_ref(), state)], layout, &sensors) else {
                    continue;
                };
                let d = f.diagonal().map(|v| 1.0 / v.max(f64::MIN_POSITIVE).sqrt());
                let scaled = DMatrix::from_fn(f.nrows(), f.ncols(), |i, j| f[(i, j)] * d[i] * d[j]);
                let eigen = SymmetricEigen::new(scaled);
                let (k, smallest) = eigen.eigenvalues.argmin();
                if smallest.is_nan() || smallest < WEAK {
                    weak += 1;
                    if worst.as_ref().is_none_or(|(s, _, _)| smallest < *s) {
                        let v = eigen.eigenvectors.column(k).iter().copied().collect();
                        worst = Some((smallest, p, v));
                    }
                }
            }
        }
    }
    let (smallest, p, v) = worst?;
    let mut involved: Vec<&str> = Vec::new();
    for (name, c) in names.iter().zip(&v) {
        if c.abs() > 0.3 && !involved.contains(name) {
            involved.push(name);
        }
    }
    Some(format!(
        "the estimated states are not all determined at {weak} of {} grid points of the tracked volume: worst at ({:.1}, {:.1}, {:.1}) mm, where {} cannot be told apart (information ratio {smallest:.1e}); estimate fewer states or add sensors",
        GRID * GRID * GRID,
        p.x * 1e3,
        p.y * 1e3,
        p.z * 1e3,
        involved.join(" and ")
    ))
}

/// Whether somewhere on a grid over the tracked volume the readings leave a direction of the
/// magnet's position undetermined (the Fisher information is singular there), and where it is worst.
fn undetermined_position(
    rig: &Rig,
    m: usize,
    min: &Vector3<f64>,
    max: &Vector3<f64>,
) -> Option<String> {
    let sensors = WeightedSensor::of_rig(rig);
    let moment = rig.magnets[m].direction * rig.magnets[m].strength;
    let model = rig.magnets[m].model.as_ref();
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
                let eigen = SymmetricEigen::new(position_fisher(model, &state, &sensors));
                let (k, smallest) = eigen.eigenvalues.argmin();
                let largest = eigen.eigenvalues.max();
                let ratio = if largest > 0.0 {
                    smallest / largest
                } else {
                    0.0
                };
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
        "the magnet's position is undetermined at {weak} of {} grid points of the tracked volume: worst at ({:.1}, {:.1}, {:.1}) mm, along ({:.2}, {:.2}, {:.2}) (information ratio {ratio:.1e}); add or move sensors",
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
    let unknowns = Layout::of_rig(rig).unwrap_or(Layout::POSITION).dim();
    if readings <= unknowns {
        notes.push(format!(
            "{readings} readings per frame for {unknowns} unknowns leave no degrees of freedom: the chi-square test of a pose is impossible, and a wrong pose (the mirror image through the sensor) is refused only by the tracked volume (with its {} m margin) and the keep-out radius",
            rig.tracking.gate.volume_margin.si
        ));
    }
    notes
}
