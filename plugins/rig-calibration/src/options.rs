//! The options of a calibration: the schedule, the gauge, the saturation check, the iteration
//! limit and the thresholds of the identifiability warnings.

use crate::gauge::ScaleGauge;
use crate::params::{ParamGroup, PAPER_ORDER};
use serde::{Deserialize, Serialize};

/// The range of the seed study's sensor (PhidgetSpatial 1044, HMC5883L class): +-5.5 G.
pub const SEED_SATURATION: f64 = 5.5e-4;

/// How the solution is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// The seed study's: one group at a time in the order m, s, e_mag, H, e_sensor, R_sensor,
    /// each from the values the previous stages found, then all parameters jointly.
    #[default]
    Staged,
    /// One joint solve from zero errors, unit scales and the nominal moment.
    Joint,
}

/// When a parameter counts as poorly determined.
#[derive(Debug, Clone, PartialEq)]
pub struct Thresholds {
    /// 1-sigma of a position offset, m.
    pub position: f64,
    /// 1-sigma of a rotation-vector component or direction coordinate, rad.
    pub angle: f64,
    /// 1-sigma of a scale factor.
    pub scale: f64,
    /// Relative 1-sigma of the strength.
    pub strength: f64,
    /// A singular value of the column-normalised Jacobian below this fraction of the largest
    /// marks a combination of parameters that changes no residual.
    pub null_space: f64,
    /// A direction along which the true curvature of the cost is below this fraction of the
    /// Gauss-Newton curvature J^T J is one the data does not determine (a symmetry that moves
    /// the residuals without changing the cost); see the identifiability analysis.
    pub flat: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            position: 1e-3,
            angle: 1f64.to_radians(),
            scale: 0.01,
            strength: 0.01,
            null_space: 1e-7,
            flat: 0.1,
        }
    }
}

/// Options of [`calibrate_rig_with`](crate::calibrate_rig_with).
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationOptions {
    /// How the solution is reached (default: the seed study's stages).
    pub schedule: Schedule,
    /// How the common factor of the strength and the scales is fixed (default: mean scale 1).
    pub scale_gauge: ScaleGauge,
    /// Impose the gauge (default). Off only for diagnostics: the identifiability analysis then
    /// names the gauge freedoms as undetermined.
    pub apply_gauge: bool,
    /// A reading with any axis at or beyond this magnitude (T) is saturated; None: no check.
    /// The readings are background-subtracted: for a conservative check give the sensor's range
    /// minus the background magnitude. Default: the seed sensor's +-5.5 G.
    pub saturation: Option<f64>,
    /// Iteration limit of each solve by the default solver ([`seed_solver`](crate::seed_solver)); a solver given to
    /// [`calibrate_rig_with_solver`](crate::calibrate_rig_with_solver) keeps its own.
    pub max_iterations: u32,
    /// When a parameter is warned about as poorly determined.
    pub thresholds: Thresholds,
    /// The parameter groups estimated (default: the seed study's six, [`PAPER_ORDER`]); the
    /// others stay at their nominal values (no error, unit scale, no constant field).
    pub groups: Vec<ParamGroup>,
    /// Learn each sensor's noise from the residuals (white per axis, and a model error relative
    /// to the magnet's field common to all sensors) and solve again weighted by it, until the
    /// noise settles: for real arrays, whose datasheet noise is optimistic and whose field model
    /// is wrong near the magnet.
    pub learn_noise: bool,
    /// When each sweep of the recording after the first begins, ns on the rows' clock
    /// ([`PegMeasurement::t_ns`](crate::PegMeasurement::t_ns), increasing): times at which the
    /// setup changed (a holder re-mounted, the room rearranged), so that the ambient field's
    /// gradient over the board may differ from one sweep to the next. With any, each sweep's
    /// gradient about the sweeps' mean is fitted to its rows' residuals ([`crate::sweeps`]) and
    /// a rig calibrated so corrects each frame by the gradient of the sweep its time falls in.
    /// Default: none, one sweep.
    pub sweeps: Vec<u64>,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        CalibrationOptions {
            schedule: Schedule::Staged,
            scale_gauge: ScaleGauge::MeanScale,
            apply_gauge: true,
            saturation: Some(SEED_SATURATION),
            max_iterations: 200,
            thresholds: Thresholds::default(),
            groups: PAPER_ORDER.to_vec(),
            learn_noise: false,
            sweeps: Vec::new(),
        }
    }
}
