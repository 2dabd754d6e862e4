//! The rig's sinks (`[live] sinks`, plugins of the `sink` kind): checked before a run starts its
//! sensors, opened when the tracker starts.

use magtrack_core::sink::{Opening, PoseSink, Unready};
use magtrack_core::{Invalid, Rig};

/// Why a run cannot start its sinks.
#[derive(Debug, Clone, PartialEq)]
pub enum SinkProblem {
    /// A value of the rig file (the key within `live.sinks[i]`): a bad input.
    Invalid(Invalid),
    /// Something outside the file (a port in use): a runtime failure.
    Unavailable(String),
}

/// Whether every sink can open now, without creating or keeping anything: `run` checks it
/// before it starts a driver, so that a sink that cannot open is said first.
pub fn preflight(rig: &Rig) -> Result<(), SinkProblem> {
    for (i, sink) in crate::live(rig).sinks.iter().enumerate() {
        sink.preflight().map_err(|unready| match unready {
            Unready::Invalid(invalid) => {
                SinkProblem::Invalid(invalid.within(&format!("live.sinks[{i}]")))
            }
            Unready::Unavailable(why) => SinkProblem::Unavailable(why),
        })?;
    }
    Ok(())
}

/// Every sink of the rig, opened (fresh, or resumed after a restart), in the order the file
/// lists them.
pub fn open(rig: &Rig, opening: Opening) -> Result<Vec<Box<dyn PoseSink>>, String> {
    crate::live(rig)
        .sinks
        .iter()
        .map(|config| match opening {
            Opening::Fresh => config.open(rig),
            Opening::Resumed => config.reopen(rig),
        })
        .collect()
}
