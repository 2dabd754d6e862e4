//! The front door for a program that embeds magtrack: one dependency, one call.
//!
//! [`load_rig`] links the default plugins (the `dipole`, `cylinder` and `ring` field models, the
//! `levenberg-marquardt` and `gauss-newton` solvers, the `ekf` and `ukf` estimators, the
//! `ellipsoid`, `background`, `noise` and `rig` calibration stages, the `serial` and `phidget`
//! drivers) and loads a rig file; a [`Session`] of it takes samples and gives poses. What a rig
//! file holds for crates this one does not link (the simulator's `[simulation]` and `simulated`
//! driver, the live pipeline's `[live]`) is passed over, each with a note in
//! [`Rig::notes`](magtrack_core::Rig::notes); a key no crate of magtrack knows is still an error.
//!
//! ```
//! use magtrack_embed::{Assembly, Frame, Pose, Sample, Session};
//!
//! let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/seed-two-sensors.toml");
//! let rig = magtrack_embed::load_rig(config.as_ref())?;
//! let mut session = Session::new(rig.clone(), Assembly::same_time())?;
//! let at = magtrack_embed::MagnetState {
//!     position: [0.01, 0.0, 0.2].into(),
//!     moment: rig.magnets[0].direction * rig.magnets[0].strength,
//! };
//! let mut poses = Vec::new();
//! for (k, sensor) in rig.sensors.iter().enumerate() {
//!     let field = sensor.pose.to_sensor(&rig.magnets[0].model.field(&at, &sensor.pose.position));
//!     let sample = Sample { sensor: k, sequence: None, t_ns: 0, field };
//!     session.push(&sample, 0, &mut |pose: &Pose, _: &Frame| poses.push(*pose));
//! }
//! assert!((poses[0].position - at.position).norm() < 1e-6);
//! # Ok::<(), magtrack_embed::InputError>(())
//! ```

#![warn(missing_docs)]

pub use magtrack_core::{
    FieldModel, InputError, MagnetState, Pose, Rig, SensorReading, Termination,
};
pub use magtrack_session::{
    Assembly, Event, Expected, Frame, FramePolicy, Intake, Sample, Session, Summary,
};
pub use magtrack_tracker::{build_estimator, Estimator, EstimatorConfig, Tracker};

/// The crates behind the front door, for what it does not re-export.
pub mod crates {
    pub use magtrack_core as core;
    pub use magtrack_session as session;
    pub use magtrack_tracker as tracker;
}

use std::path::Path;
use std::sync::Arc;

/// Links the default plugins into the program (each registers itself when linked; a program
/// that names none of a crate's items would drop it). Idempotent.
pub fn link() {
    magtrack_dipole::link();
    magtrack_cylinder::link();
    magtrack_ring::link();
    magtrack_lm::link();
    magtrack_gauss_newton::link();
    magtrack_ekf::link();
    magtrack_ukf::link();
    magtrack_background::link();
    magtrack_ellipsoid::link();
    magtrack_noise::link();
    magtrack_rig_calibration::link();
    magtrack_serial::link();
    magtrack_phidget::link();
}

/// The rig file at `path`, loaded and checked with the default plugins linked, ready to share
/// between a session and whoever else reads it.
pub fn load_rig(path: &Path) -> Result<Arc<Rig>, InputError> {
    link();
    Ok(Arc::new(Rig::load(path)?))
}

/// Rig text (`source` names it in messages), parsed and checked with the default plugins
/// linked. A section that an in-tree crate owns but this program does not link (`[simulation]`)
/// is passed over with a note; a key that no crate knows is an error that names it.
///
/// ```
/// use std::path::Path;
///
/// let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/seed-two-sensors.toml");
/// let text = std::fs::read_to_string(path).unwrap();
/// let rig = magtrack_embed::parse_rig(&text, Path::new(path)).unwrap();
/// assert_eq!(rig.sensors.len(), 2);
/// assert!(rig.notes.iter().any(|n| n.contains("[simulation]")));
///
/// let misspelt = text.replace("[tracking]\n", "[tracking]\nestimat = [\"position\"]\n");
/// let error = magtrack_embed::parse_rig(&misspelt, Path::new("misspelt.toml")).unwrap_err();
/// assert!(error.to_string().contains("estimat"), "{error}");
/// ```
pub fn parse_rig(text: &str, source: &Path) -> Result<Arc<Rig>, InputError> {
    link();
    Ok(Arc::new(Rig::parse(text, source)?))
}
