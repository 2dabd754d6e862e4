//! The estimator seam: what turns frames of readings into poses, keeping what it needs between
//! frames (the last good pose to warm-start from, acquisition, gating, or a filter's state and
//! covariance). [`Tracker`], one gated solve per frame, is the first implementation
//! (`type = "frame-by-frame"`, the default); Kalman filters are plugins of the `estimator` kind
//! ([`EstimatorConfig`]) built on a [`Tracker`], which keeps doing their acquisition and the
//! correction of readings. Solvers stay stateless underneath.

use crate::Tracker;
use magtrack_core::catalog::PluginKind;
use magtrack_core::parse::written;
use magtrack_core::rig::parse_section;
use magtrack_core::{InputError, Invalid, Pose, Rig, SensorReading};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::fmt::Debug;

/// What turns frames of readings into poses, keeping what it needs between frames (the module
/// says more). `Send`, so that a session holding one can move to the thread that tracks.
pub trait Estimator: Send {
    /// Takes one frame at time `t_ns` (ns on the host clock's epoch, carried into the poses
    /// unchanged): readings as (sensor index in rig order, field in that sensor's frame, T).
    /// Returns every magnet's pose, in rig order, each with its status (a frame that cannot be
    /// solved says so: no readings, rejected, a failed solve, gated).
    fn update(&mut self, t_ns: u64, readings: &[SensorReading]) -> &[Pose];

    /// The poses expected at time `t_ns` from the frames so far, before any reading of it is
    /// used: what a filter predicts, or the last poses for an estimator without a motion model.
    /// The estimator's state does not change.
    fn predict(&mut self, t_ns: u64) -> &[Pose];

    /// Forgets what was kept between frames: the next frame starts from the initial guesses.
    fn reset(&mut self);

    /// Offers a raw sample to the calibration stages that learn from the stream (a background
    /// window), taken at `t_ns`. Returns true when one consumed it: it then belongs to no frame.
    fn observe(&mut self, sensor: usize, t_ns: u64, raw: &Vector3<f64>) -> bool;

    /// Per sensor (rig order): readings dropped so far (not finite, or saturated).
    fn dropped(&self) -> &[u64];

    /// Frames acquisition ran on, and those it recovered.
    fn acquisitions(&self) -> (u64, u64);

    /// Per sensor (rig order): frames that dropped its reading as an outlier (the frame refused
    /// with it, accepted without it).
    fn outliers(&self) -> &[u64];

    /// The sensors (rig indices) the last frame dropped as outliers, in the order dropped.
    fn frame_outliers(&self) -> &[usize];

    /// Frames a filter's innovation gate refused (0 for frame-by-frame tracking).
    fn gated(&self) -> u64 {
        0
    }

    /// The first magnet's moment magnitude assumed (after calibration), A m^2.
    fn strength(&self) -> f64;
}

/// An `[estimator]` section: builds its estimator on a frame-by-frame [`Tracker`] of the rig (the
/// tracker holds the calibrated geometry, corrects and drops readings, and acquires).
#[typetag::serde(tag = "type")]
pub trait EstimatorConfig: Debug + Send + Sync {
    /// Checks the values against the rig (an error names the key within `[estimator]`).
    fn validate(&self, rig: &Rig) -> Result<(), Invalid> {
        let _ = rig;
        Ok(())
    }

    /// Fills in the defaults that depend on the rig or on other keys (a filter's gate from
    /// `tracking.gate.p`), so that `magtrack rig` prints every value the estimator runs with.
    fn resolve_defaults(&mut self, rig: &Rig) {
        let _ = rig;
    }

    /// The estimator, on `tracker`.
    fn build(&self, tracker: Tracker) -> Box<dyn Estimator>;
}

/// `type = "frame-by-frame"`: one gated, warm-started solve per frame (the [`Tracker`]).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameByFrame {}

#[typetag::serde(name = "frame-by-frame")]
impl EstimatorConfig for FrameByFrame {
    fn build(&self, tracker: Tracker) -> Box<dyn Estimator> {
        Box::new(tracker)
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Estimator,
    name: "frame-by-frame",
    summary: "one gated least-squares solve per frame, warm-started from the last pose; acquisition over the tracked volume when the gate refuses it",
    keys: &[],
    example: "",
}

/// The rig's estimator config: its `[estimator]` section, with `type` replaced by `name` when
/// given (`--estimator NAME`: the section's other keys are kept when they are that type's, as
/// for two filters; otherwise `name`'s defaults). No section: frame-by-frame. Errors name the
/// file, the key within `[estimator]` and, for an unknown type, the registered estimators.
pub fn estimator_config(
    rig: &Rig,
    name: Option<&str>,
) -> Result<Box<dyn EstimatorConfig>, InputError> {
    let mut table = rig
        .section::<crate::EstimatorSection>()
        .table
        .clone()
        .unwrap_or_default();
    // A `type` that is not a name is left for the parse to refuse at its key.
    let own = match table.get("type") {
        Some(written) => written.as_str().unwrap_or_default().to_string(),
        None => {
            table.insert("type".into(), "frame-by-frame".into());
            "frame-by-frame".to_string()
        }
    };
    let parse = |table: &toml::Table| -> Result<Box<dyn EstimatorConfig>, InputError> {
        let config: Box<dyn EstimatorConfig> = parse_section("estimator", table, &rig.source)?;
        config.validate(rig).map_err(|mut invalid| {
            // The value as the file writes it ("10 cm/s"), not as the check saw it in SI.
            if let Some(written) = written(table, &invalid.key) {
                invalid.value = written;
            }
            InputError::Value {
                file: rig.source.clone(),
                invalid: invalid.within("estimator"),
            }
        })?;
        Ok(config)
    };
    let own_config = parse(&table)?;
    match name {
        None => Ok(own_config),
        Some(name) if name == own => Ok(own_config),
        Some(name) => {
            let mut with_keys = table.clone();
            with_keys.insert("type".into(), name.into());
            let mut alone = toml::Table::new();
            alone.insert("type".into(), name.into());
            // The rig's keys belong to its own type: another takes them only if they are its too.
            parse(&with_keys).or_else(|_| parse(&alone))
        }
    }
}

/// The estimator the rig names (or `name`), on `tracker`.
pub fn build_estimator(
    rig: &Rig,
    name: Option<&str>,
    tracker: Tracker,
) -> Result<Box<dyn Estimator>, InputError> {
    Ok(estimator_config(rig, name)?.build(tracker))
}
