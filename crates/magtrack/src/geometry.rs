//! The rig's scale, checked when the CLI loads a rig: a place beyond a kilometre is no bench rig
//! (it overflows the field's powers of distance and the plots' ranges), so it is refused; sensors
//! far from the tracked volume against its size are most likely lengths in the wrong unit (a
//! bare number is metres), so they are warned about.

use crate::error::InputError;
use magtrack_core::{Invalid, Rig};
use nalgebra::Vector3;

/// The farthest from the rig's origin any place of a rig may be, m.
pub const MAX_DISTANCE: f64 = 1000.0;

/// How many times the tracked volume's size a sensor may be from it before a warning.
const FAR: f64 = 10.0;

/// Every place of the rig (key path, position), m.
fn places(rig: &Rig) -> Vec<(String, Vector3<f64>)> {
    let mut places: Vec<(String, Vector3<f64>)> = rig
        .sensors
        .iter()
        .enumerate()
        .map(|(k, s)| (format!("sensors[{k}].position"), s.pose.position))
        .collect();
    places.extend(
        rig.magnets
            .iter()
            .enumerate()
            .map(|(m, magnet)| (format!("magnets[{m}].position"), magnet.position)),
    );
    let volume = &rig.tracking.volume;
    places.push(("tracking.volume.min".into(), volume.lo()));
    places.push(("tracking.volume.max".into(), volume.hi()));
    if let Some(guess) = &rig.tracking.initial_guess {
        places.push((
            "tracking.initial_guess".into(),
            Vector3::new(guess[0].si, guess[1].si, guess[2].si),
        ));
    }
    places
}

/// Refuses a place that is not finite or beyond [`MAX_DISTANCE`].
pub fn check(rig: &Rig) -> Result<(), InputError> {
    for (key, p) in places(rig) {
        if !p.iter().all(|v| v.is_finite() && v.abs() <= MAX_DISTANCE) {
            return Err(InputError::Value {
                file: rig.source.clone(),
                invalid: Invalid::new(
                    key,
                    format!("[{:?}, {:?}, {:?}] m", p.x, p.y, p.z),
                    format!("must be within {MAX_DISTANCE} m of the rig's origin (a bare number is metres)"),
                ),
            });
        }
    }
    Ok(())
}

/// Sensors more than `FAR` times the tracked volume's size away from it.
pub fn warnings(rig: &Rig) -> Vec<String> {
    let volume = &rig.tracking.volume;
    let (lo, hi) = (volume.lo(), volume.hi());
    let size = (hi - lo).norm();
    rig.sensors
        .iter()
        .filter_map(|s| {
            let p = s.pose.position;
            // Distance from the box: per axis, how far outside its range the sensor lies.
            let outside = Vector3::from_fn(|i, _| (lo[i] - p[i]).max(p[i] - hi[i]).max(0.0));
            let distance = outside.norm();
            (distance > FAR * size).then(|| {
                format!(
                    "sensor {} at ({:?}, {:?}, {:?}) m is {distance:.3} m from the tracked volume, {:.0} times its size ({size:.3} m): metres where millimetres or centimetres were meant? (a bare number is metres)",
                    s.id, p.x, p.y, p.z, distance / size
                )
            })
        })
        .collect()
}
