//! The simulation engine: the seed study's simulator. Truth comes from the rig's field model with
//! every error source injected (resolution, noise, scale, bias, sensor and magnet setup errors); the
//! tracker solves on the nominal rig; results are binned by sensor-to-magnet distance next to the
//! Cramér-Rao bound. It owns the rig's `[simulation]` section ([`SimulationConfig`]); the magnet
//! moves through the tracking section's volume. It must not know the live pipeline or sinks.

#![warn(missing_docs)]

pub mod calibration_data;
pub mod compare;
pub mod config;
pub mod errors;
pub mod report;
pub mod run;
pub mod sweep;
pub mod trajectory;
pub mod world;

pub use compare::{compare, Comparison};
pub use config::{simulation, truth_model, SimulationConfig, TrajectoryConfig};
pub use errors::{simulated_errors, ErrorModel, SimulatedDriver};
pub use report::{BinSummary, Report};
pub use run::{frame_time_ns, simulate, simulate_recording_first, simulate_with, PointResult};
pub use sweep::{default_sweep, SweepCase};
pub use world::World;
