//! Joint rig calibration on a peg board (seed study, "Sensor Calibration", Eq. 7-8), and the
//! calibrator `rig` that applies its result.
//!
//! The magnet is put, in a fixed orientation, at known peg positions p_mag_k; every sensor's
//! averaged, background-subtracted reading b_ik is recorded. One least-squares fit over all of
//! them finds what the nominal rig gets wrong:
//!
//! ```text
//! E_ik = R_i diag(s_i) b_ik - B(m H, r_ik),   r_ik = (p_i + e_i) - (p_mag_k + e_mag),
//! R_i = R0_i Rcorr_i,
//! ```
//!
//! in the rig (peg) frame, whitened by each sensor's noise ([`noise`]: the part independent
//! between positions and the subtracted background's, common to all of a sensor's positions):
//! the moment strength m and direction H, the magnet's offset on its mount e_mag, and per sensor
//! its position offset e_i, rotation correction Rcorr_i and per-axis scale s_i. B is any
//! [`magtrack_core::FieldModel`].
//!
//! * [`RigProblem`]: the whitened problem with its analytic Jacobian (a
//!   [`magtrack_core::Problem`]).
//! * [`calibrate_rig`]: the seed study's schedule (one group at a time in the order m, s, e_mag,
//!   H, e_sensor, R_sensor, then all jointly), solved with Levenberg-Marquardt (lambda0 = 0.01);
//!   [`calibrate_rig_with`] also offers the single joint solve from zero errors, and
//!   [`calibrate_rig_with_noise`] takes each sensor's noise as a [`ReadingNoise`] (the
//!   background's error common to all its positions; quantisation that averaging does not
//!   remove), and [`calibrate_rig_with_solver`] solves with any registered
//!   [`magtrack_core::Solver`] instead of the default [`seed_solver`].
//! * The gauge ([`gauge`]): e_mag and a common translation of the sensors are one unknown, and so
//!   are a common factor on m and all scales. The result fixes e_mag = 0 (sensor offsets relative
//!   to the magnet's) and, by default, the mean scale factor = 1. Other undetermined or poorly
//!   determined parameters are found from the singular values of the Jacobian at the solution and
//!   from their 1-sigma, and named in [`RigCalibration::warnings`].
//! * [`RigCalibration`]: every value with its 1-sigma, written to and read from TOML, with a
//!   Table-1-style report ([`RigCalibration::table`]).
//! * [`RigCalibrationStage`]: `[[calibration]] type = "rig", file = "..."` in a rig.
//!
//! Scope and limits. The model is Eq. 7 as written: per-axis scale, no bias (the background
//! subtraction removes it with the background) and no cross-axis gains (non-orthogonality is left
//! to the sensor's own ellipsoid calibration). A field model that is wrong near the magnet (the
//! point dipole at 8 cm from a 19 mm cylinder) biases the result; it shows as a chi-square far
//! above the degrees of freedom, which is reported. The direction chart covers errors below
//! 90 deg from the nominal direction (a moment pointing the other way comes out as a negative
//! strength, with a warning). Only R_i diag(s_i) is determined: a half turn of a sensor about one
//! axis equals negating its other two scales, and the calibration reports the branch with
//! positive scales (a single negative scale, an inverted axis, is kept and warned about).

#![warn(missing_docs)]

mod assemble;
mod block_arrow;
mod checks;
mod error;
pub mod gauge;
mod identifiability;
pub mod noise;
mod of_rig;
mod options;
pub mod params;
mod plugin;
mod pose_free;
mod problem;
mod report;
mod residual_noise;
mod solve;
pub mod sweeps;

pub use error::RigCalibrationError;
pub use gauge::ScaleGauge;
pub use noise::ReadingNoise;
pub use of_rig::{calibrate_loaded_rig, Dwell};
pub use options::{CalibrationOptions, Schedule, Thresholds, SEED_SATURATION};
pub use params::{DirectionChart, ParamGroup, RigParams, SensorParams, PAPER_ORDER};
pub use plugin::{NoiseSource, RigCalibrationStage};
pub use pose_free::PoseFittedNoise;
pub use problem::{exp_rotation, right_jacobian, RigProblem};
pub use report::{PoseFit, RigCalibration, RowFields, SensorCalibration, StageCost};
pub use residual_noise::LearnedNoise;
pub use solve::{
    calibrate_rig, calibrate_rig_with, calibrate_rig_with_noise, calibrate_rig_with_solver,
    seed_solver,
};
pub use sweeps::Sweep;

use nalgebra::Vector3;

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// The readings with the magnet at one known pose (a peg, a robot's or an optical tracker's).
#[derive(Debug, Clone, PartialEq)]
pub struct PegMeasurement {
    /// Where the magnet's mount (its holder's tracked point) is, m, rig (peg) frame.
    pub magnet_position: Vector3<f64>,
    /// The magnet's axis as recorded with this row (unit, rig frame), or None: the rig's
    /// direction, the same in every row (a peg board).
    pub axis: Option<Vector3<f64>>,
    /// When the row was recorded, ns, on the clock of the samples a rig calibrated from it
    /// tracks (a recording's `t`), or None. Needed to tell the sweeps of a recording apart
    /// ([`CalibrationOptions::sweeps`]).
    pub t_ns: Option<u64>,
    /// Per sensor, rig order: the reading in the sensor's frame, T, averaged over the dwell and,
    /// unless the calibration estimates each sensor's constant field, with the background
    /// (measured without the magnet) subtracted.
    pub readings: Vec<Vector3<f64>>,
}
