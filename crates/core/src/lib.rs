//! magtrack core: the plugin traits (field models, sensors, solvers, calibrators), the types that
//! flow between them (samples, poses), units, the core of the rig file (magnets, sensors, solver,
//! tracking, calibration) with the registry other crates' sections join, and the plugin catalog.
//! It knows no simulation, live pipeline or sink: those crates own their sections.

pub mod average;
pub mod calibrator;
pub mod catalog;
pub mod clock;
pub mod data_file;
pub mod error;
pub mod field;
pub mod linalg;
pub mod parse;
pub mod rig;
pub mod sample;
pub mod section;
pub mod sensor;
pub mod solver;
pub mod strength;
pub mod time;
pub mod tracking;
pub mod units;

pub use calibrator::{Calibrator, Geometry, SensorPose};
pub use catalog::{KeyInfo, PluginInfo, PluginKind};
pub use error::{InputError, Invalid};
pub use field::{FieldJacobian, FieldModel, MagnetState, MU0};
pub use rig::Rig;
pub use sample::{Pose, StateCovariance};
pub use section::RigSection;
pub use sensor::{
    DriverError, DriverEvent, DropCounts, NoiseModel, OpenContext, Reading, SampleSource, Sensor,
    SensorErrors, SensorReading,
};
pub use solver::{Problem, SolveReport, Solver, Termination, Workspace};

// Re-exported so plugins register with the same versions the core collects.
pub use inventory;
pub use nalgebra;
pub use typetag;
