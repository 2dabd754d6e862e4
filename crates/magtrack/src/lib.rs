#![warn(missing_docs)]
//! The `magtrack` command line, as a library so tests and examples drive the same code.

pub mod cli;
pub mod commands;
pub mod csv_io;
pub mod duration;
pub mod error;
pub mod evaluation;
pub mod geometry;
pub mod output;
pub mod ownership;
pub mod paths;
pub mod plot;
pub mod plugins;

use magtrack_core::Rig;
use std::path::{Path, PathBuf};

/// The embedded default rig: the seed study's one-sensor simulation.
pub const DEFAULT_RIG: &str = include_str!("../../../configs/seed-one-sensor.toml");

/// Loads `--config`, or the embedded default when none is given (its `[estimator]` checked by
/// the tracker crate's section, as for any library user).
pub fn load_rig(config: Option<&Path>) -> Result<Rig, magtrack_core::InputError> {
    plugins::link();
    let rig = match config {
        Some(path) => Rig::load(path),
        None => Rig::parse(
            DEFAULT_RIG,
            &PathBuf::from("<embedded seed-one-sensor.toml>"),
        ),
    }?;
    geometry::check(&rig)?;
    Ok(rig)
}

/// Prints the rig's geometry warnings (coincident sensors, a sensor inside the tracked volume, a
/// position the readings cannot determine) on stderr: the commands that track or simulate say
/// them once when they load a rig.
pub fn warn_about(rig: &Rig) {
    for warning in magtrack_tracker::rig_warnings(rig)
        .into_iter()
        .chain(geometry::warnings(rig))
    {
        eprintln!("magtrack: warning: {}: {warning}", rig.source.display());
    }
    for note in magtrack_tracker::rig_notes(rig) {
        eprintln!("magtrack: note: {}: {note}", rig.source.display());
    }
}
