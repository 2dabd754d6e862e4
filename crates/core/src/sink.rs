//! Sinks: where a live tracker's poses go besides its pose channel (a CSV file, standard output,
//! an OpenIGTLink server). A sink is a plugin: its options are a [`SinkConfig`] in the rig's
//! `[live] sinks` list, registered under its `type` name and in the catalog; opened when tracking
//! starts, it is a [`PoseSink`] the tracker hands every pose to.

use crate::error::Invalid;
use crate::rig::Rig;
use crate::sample::Pose;
use std::fmt::Debug;

/// A sink's options, as the rig file gives them.
#[typetag::serde(tag = "type")]
pub trait SinkConfig: Debug + Send + Sync {
    /// Checks the options against the rig when it loads (an error names the key within the
    /// sink's table and the bad value).
    fn validate(&self, rig: &Rig) -> Result<(), Invalid> {
        let _ = rig;
        Ok(())
    }

    /// Whether it can open now (a file's folder exists, a port is free), without creating or
    /// keeping anything: checked before a run starts its sensors, so that a sink that cannot
    /// open is said first.
    fn preflight(&self) -> Result<(), Unready> {
        Ok(())
    }

    /// Opens it for the rig's magnets. The error says why, for a person.
    fn open(&self, rig: &Rig) -> Result<Box<dyn PoseSink>, String>;

    /// Opens it again for a tracker that `run` restarted: a sink that keeps a record (a file)
    /// keeps what the tracker before wrote and goes on after it, instead of starting afresh.
    /// Others open as they always do.
    fn reopen(&self, rig: &Rig) -> Result<Box<dyn PoseSink>, String> {
        self.open(rig)
    }
}

/// How a tracker opens its sinks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Opening {
    /// A tracker starting: every sink as new (a file created or truncated).
    Fresh,
    /// A tracker restarted within a run ([`SinkConfig::reopen`]): records kept and continued.
    Resumed,
}

/// An open sink. A program's own needs only [`send`](Self::send); a rig's `[live] sinks` list
/// names one through its [`SinkConfig`] (`crates/embed/examples/custom_sink.rs` is a whole
/// plugin). One that keeps the converged poses' positions, in mm:
///
/// ```
/// use magtrack_core::sink::PoseSink;
/// use magtrack_core::{Pose, Termination};
///
/// #[derive(Default)]
/// struct Millimetres(Vec<[f64; 3]>);
///
/// impl PoseSink for Millimetres {
///     fn send(&mut self, pose: &Pose) -> Result<(), String> {
///         if pose.status.is_success() {
///             let p = pose.position * 1e3;
///             self.0.push([p.x, p.y, p.z]);
///         }
///         Ok(())
///     }
/// }
///
/// let mut sink = Millimetres::default();
/// let mut pose = Pose::unsolved(0, 0, Termination::ConvergedCost);
/// pose.position = nalgebra::Vector3::new(0.01, 0.0, 0.2);
/// sink.send(&pose).unwrap();
/// sink.send(&Pose::unsolved(8_000_000, 0, Termination::Rejected)).unwrap();
/// assert_eq!(sink.0, vec![[10.0, 0.0, 200.0]]);
/// assert_eq!(sink.lost(), 0);
/// ```
pub trait PoseSink: Send {
    /// What it serves, said once when it opens (an OpenIGTLink server's address, which a port
    /// of 0 leaves to the system), or nothing to say.
    fn opened(&self) -> Option<String> {
        None
    }

    /// Hands a pose on, stamped with its frame's time (`pose.t_ns`). An error is said by the
    /// tracker, which goes on: a sink should say a lasting failure once, not once per pose.
    fn send(&mut self, pose: &Pose) -> Result<(), String>;

    /// Poses it could not deliver so far (a file sink on a full disk): a run that lost some
    /// fails when it ends, since its record is not what it claims to be.
    fn lost(&self) -> u64 {
        0
    }
}

/// Why a sink cannot open now.
#[derive(Debug, Clone, PartialEq)]
pub enum Unready {
    /// A value of the rig file that cannot work (a CSV path that is a folder): the key within
    /// the sink's table, the value, why.
    Invalid(Invalid),
    /// Something outside the file stands in the way (a port another program holds): why.
    Unavailable(String),
}
