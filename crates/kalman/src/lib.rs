//! The Kalman engine both filter plugins share: the error state of any [`Layout`] (each magnet's
//! position, its velocity under the constant-velocity model, its axis as 2 tangent coordinates
//! of a chart re-centred after every update, its strength; the background), the motion models
//! and process noise per state group, the chi-square innovation gate, and initialisation and
//! re-acquisition through the frame-by-frame [`Tracker`](magtrack_tracker::Tracker). A plugin
//! supplies only its measurement [`Update`] (linearised for the EKF, sigma points for the UKF).
//!
//! [`Layout`]: magtrack_tracker::state::Layout

#![warn(missing_docs)]

pub mod config;
pub mod filter;
pub mod gaussian;
pub mod linear;
pub mod plugin;

pub use config::{Initialise, KalmanConfig, MotionModel, ProcessNoise, KEYS};
pub use filter::KalmanFilter;
pub use gaussian::{Observation, ProcessModel, Update};
