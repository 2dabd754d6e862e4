//! magtrack core: the plugin traits (field models, sensors, solvers and their instances,
//! calibrators), the types that flow between them (samples, poses, the sensor pose), units, the
//! core of the rig file (magnets, sensors, solver, tracking, calibration) with the registry other
//! crates' sections join, the plugin catalog, and the pieces solvers are built from (`linalg`,
//! `solver_kit`). It knows no plugin, engine or application: the simulation, live pipeline and
//! sinks own their sections.

#![warn(missing_docs)]

pub mod average;
pub mod calibrator;
pub mod catalog;
pub mod clock;
pub mod data_file;
pub mod device_clock;
pub mod error;
pub mod field;
pub mod in_tree;
pub mod linalg;
pub mod parse;
pub mod rig;
pub mod sample;
pub mod section;
pub mod sensor;
pub mod sensor_entries;
pub mod sensor_pose;
pub mod sink;
pub mod solver;
pub mod solver_kit;
pub mod strength;
pub mod time;
pub mod tracking;
pub mod units;

pub use calibrator::{Calibrator, Geometry};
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
pub use sensor_pose::SensorPose;
pub use solver::{Problem, SolveReport, Solver, SolverInstance, Termination};

// Re-exported so plugins register with the same versions the core collects.
pub use inventory;
pub use nalgebra;
pub use typetag;
