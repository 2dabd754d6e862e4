//! Calibrators: stages between raw readings and the tracker. A calibration can correct readings
//! (hard and soft iron, background, per-axis scale), learn from the stream (a background window),
//! and refine the geometry the tracker assumes (sensor poses, magnet moment and offset). A rig
//! lists them under `[[calibration]]`; they apply in that order.

use crate::error::Invalid;
use crate::sensor::NoiseModel;
use crate::sensor_pose::SensorPose;
use nalgebra::Vector3;
use std::fmt::Debug;
use std::path::Path;

/// The rig geometry the tracker assumes, which rig calibration refines (its magnet is the rig's
/// first: the one on the peg board).
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    /// The sensors' poses as the tracker assumes them, rig order.
    pub sensors: Vec<SensorPose>,
    /// Magnet moment vector (direction times strength), A m^2, rig frame.
    pub moment: Vector3<f64>,
    /// Magnet centre minus the tracked point (the magnet's mount point), m, in the magnet's own
    /// frame: the minimal rotation taking +z to the magnet's axis (the frame OpenIGTLink's
    /// transform reports), so that the offset turns with the magnet as a holder's does.
    pub magnet_offset: Vector3<f64>,
    /// The sensors' noise as the tracker weighs it, rig order (the rig's, or what a calibration
    /// learned from its residuals).
    pub noise: Vec<NoiseModel>,
}

impl Geometry {
    /// The nominal geometry of a rig.
    pub fn of_rig(rig: &crate::Rig) -> Geometry {
        Geometry {
            sensors: rig.sensors.iter().map(|s| s.pose).collect(),
            moment: rig.magnets[0].direction * rig.magnets[0].strength,
            magnet_offset: Vector3::zeros(),
            noise: rig.sensors.iter().map(|s| s.noise).collect(),
        }
    }
}

/// A calibration plugin (`[[calibration]]` in a rig).
#[typetag::serde(tag = "type")]
pub trait Calibrator: Debug + Send + Sync {
    /// A copy ready for a new sample stream: prepared, with anything learned from a stream cleared.
    /// Each tracker (each simulated trial, each live run) works on its own instance.
    fn instance(&self) -> Box<dyn Calibrator>;

    /// Resolves the stage against the rig once, before use: loads files named relative to
    /// `base_dir` (the rig file's folder) and maps sensor ids (`sensor_ids`, rig order) to indices.
    fn prepare(&mut self, sensor_ids: &[String], base_dir: &Path) -> Result<(), Invalid> {
        let _ = (sensor_ids, base_dir);
        Ok(())
    }

    /// Refines the geometry the tracker assumes.
    fn adjust(&self, geometry: &mut Geometry) {
        let _ = geometry;
    }

    /// Offers a sample to a stage that learns from the stream (a background window). `field` is
    /// the reading as the stages before this one leave it (their corrections applied), the same
    /// domain [`correct`](Self::correct) later works in; `t_ns` its time (ns, host clock epoch).
    /// Returns true when the stage consumed it: it is then not tracked.
    fn observe(&mut self, sensor: usize, t_ns: u64, field: &Vector3<f64>) -> bool {
        let _ = (sensor, t_ns, field);
        false
    }

    /// For a stage loaded from a stored calibration: the type names of the stages that preceded
    /// it when it was learned, in order, if the file says. The rig refuses the stage unless the
    /// stages before it are the same, since a correction learned in one domain is wrong in another.
    fn learned_after(&self) -> Option<&[String]> {
        None
    }

    /// Whether the stage only subtracts a constant per sensor (a background, stored or learned
    /// from a window): data that are differences of readings are the same with it or without it.
    fn subtracts_a_constant(&self) -> bool {
        false
    }

    /// Whether a stored stage was learned from differences of readings (the rig calibration's
    /// background-subtracted rows): a stage before it that only subtracts a constant changed
    /// nothing it saw, so the stage order is checked without those.
    fn learned_from_differences(&self) -> bool {
        false
    }

    /// Corrects one reading (T, sensor frame) of the sensor at index `sensor`, in place.
    fn correct(&self, sensor: usize, field: &mut Vector3<f64>) {
        let _ = (sensor, field);
    }

    /// Corrects one reading taken at `t_ns` (ns, the samples' clock), in place: what the
    /// tracker calls. A stage whose correction depends on when the reading was taken (a rig
    /// calibration that learned the ambient field of each sweep of its recording) overrides it;
    /// the default is [`correct`](Self::correct).
    fn correct_at(&self, sensor: usize, t_ns: u64, field: &mut Vector3<f64>) {
        let _ = t_ns;
        self.correct(sensor, field);
    }

    /// What this stage applies, for the line `track` and `simulate` print.
    fn describe(&self) -> String;
}
