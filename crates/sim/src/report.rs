//! The simulate report: per distance bin (5 cm bins from 5 to over 25 cm, as in the seed study's
//! Figure 4) the number of poses, RMS error, the bound (the Cramér-Rao bound, or the resolution's
//! noise equivalent when the readings carry no random noise), the fraction under 5 mm and the
//! share refused. A refused pose (rejected, gated, a failed solve, no readings) is not a tracked
//! pose: the error columns are over the poses reported good, so that refusing a frame never
//! counts as tracking it.

use crate::run::PointResult;
use magtrack_core::NoiseModel;
use serde::ser::{SerializeMap, Serializer};
use serde::Serialize;

/// Lower edges of the distance bins, m; the last bin is open.
pub const BIN_EDGES: [f64; 6] = [0.0, 0.05, 0.10, 0.15, 0.20, 0.25];
/// The goal of the seed study, m.
pub const GOAL: f64 = 0.005;

/// What the bound column, sqrt(mean trace((J^T Sigma^-1 J)^-1)) with quantisation counted as
/// noise of variance q^2 / 12, is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Bound {
    /// The readings carry white noise: the column is the Cramér-Rao bound, the lowest RMS error
    /// any unbiased tracker can reach (exactly so for Gaussian noise, approximately when
    /// quantisation adds to it).
    CramerRao,
    /// No random noise: a reading is a deterministic function of the pose (quantised, or exact),
    /// and the column is only the error the resolution would cause were it random noise of the
    /// same variance. It is a scale, not a bound: a tracker may well fall below it (0 without
    /// resolution).
    ResolutionEquivalent,
}

impl Bound {
    /// The bound of a simulation whose sensors draw `noise`: Cramér-Rao when any draws white noise.
    pub fn for_noise(noise: &[NoiseModel]) -> Bound {
        if noise.iter().any(|n| n.white > 0.0) {
            Bound::CramerRao
        } else {
            Bound::ResolutionEquivalent
        }
    }

    /// Its key in JSON (value in m) and its name in CSV headers.
    pub fn key(self) -> &'static str {
        match self {
            Bound::CramerRao => "crlb",
            Bound::ResolutionEquivalent => "resolution_equivalent",
        }
    }

    /// The printed report's column header.
    pub fn column(self) -> &'static str {
        match self {
            Bound::CramerRao => "CRLB mm",
            Bound::ResolutionEquivalent => "res-equiv mm",
        }
    }

    /// Its name in a plot legend.
    pub fn legend(self) -> &'static str {
        match self {
            Bound::CramerRao => "Cramér-Rao bound",
            Bound::ResolutionEquivalent => "resolution as noise (q²/12)",
        }
    }
}

/// One distance bin. In JSON the bound is keyed by its kind ([`Bound::key`]).
#[derive(Debug, Clone)]
pub struct BinSummary {
    /// e.g. "5-10 cm", ">25 cm".
    pub label: String,
    /// m; `upper` is None for the open bin.
    pub lower: f64,
    /// Upper edge of the sensor-to-magnet distance, m (exclusive); None for the open last bin.
    pub upper: Option<f64>,
    /// Poses whose distance falls in the bin, good or refused.
    pub poses: usize,
    /// RMS of the position error over the poses reported good, m (NaN when there is none).
    pub rms_error: f64,
    /// sqrt(mean trace((J^T Sigma^-1 J)^-1)) over the same poses, m: what it is says `bound`.
    pub crlb: f64,
    /// Whether `crlb` is a Cramér-Rao bound or the resolution's noise equivalent.
    pub bound: Bound,
    /// Fraction of the poses reported good with error under 5 mm (NaN when there is none).
    pub under_goal: f64,
    /// Poses not reported good (refused by the gate or a filter, a failed solve, no readings).
    pub failed: usize,
    /// `failed` over `poses` (NaN for an empty bin).
    pub refused: f64,
    /// When the rig has calibration: the RMS error of a tracker without it on the same readings.
    pub rms_error_uncalibrated: Option<f64>,
    /// When the axis is estimated: the RMS angle error and its bound (RMS over the good poses),
    /// rad.
    pub rms_angle_error: Option<f64>,
    /// The RMS of the poses' angle bounds over the good poses, rad (None when the axis is fixed).
    pub angle_crlb: Option<f64>,
    /// When the strength is estimated: the RMS strength error and its bound, A m^2.
    pub rms_strength_error: Option<f64>,
    /// The RMS of the poses' strength bounds over the good poses, A m^2 (None when the strength
    /// is fixed).
    pub strength_crlb: Option<f64>,
}

impl Serialize for BinSummary {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(None)?;
        map.serialize_entry("label", &self.label)?;
        map.serialize_entry("lower", &self.lower)?;
        map.serialize_entry("upper", &self.upper)?;
        map.serialize_entry("poses", &self.poses)?;
        map.serialize_entry("rms_error", &self.rms_error)?;
        map.serialize_entry(self.bound.key(), &self.crlb)?;
        map.serialize_entry("under_goal", &self.under_goal)?;
        map.serialize_entry("failed", &self.failed)?;
        map.serialize_entry("refused", &self.refused)?;
        map.serialize_entry("rms_error_uncalibrated", &self.rms_error_uncalibrated)?;
        if self.angle_crlb.is_some() {
            map.serialize_entry("rms_angle_error", &self.rms_angle_error)?;
            map.serialize_entry("angle_crlb", &self.angle_crlb)?;
        }
        if self.strength_crlb.is_some() {
            map.serialize_entry("rms_strength_error", &self.rms_strength_error)?;
            map.serialize_entry("strength_crlb", &self.strength_crlb)?;
        }
        map.end()
    }
}

/// The simulate report of a set of points: one summary per distance bin and one over all.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// What every bin's bound column is.
    pub bound: Bound,
    /// The distance bins of [`BIN_EDGES`], nearest first; the closest (under 5 cm) only when it
    /// holds poses.
    pub bins: Vec<BinSummary>,
    /// Every point in one bin ("all"), whatever its distance.
    pub total: BinSummary,
    /// The magnet's true moment magnitude, A m^2 (the strength errors' scale).
    pub strength: f64,
}

impl Report {
    /// The report of points simulated with sensors drawing `noise` (the bound's kind follows).
    pub fn for_noise(points: &[PointResult], noise: &[NoiseModel]) -> Report {
        Report::new(points, Bound::for_noise(noise))
    }

    /// The report of readings with random noise: the bound column is a Cramér-Rao bound. For
    /// readings without it, use [`Report::for_noise`] or [`Report::new`].
    pub fn from_points(points: &[PointResult]) -> Report {
        Report::new(points, Bound::CramerRao)
    }

    /// The report of `points` binned by sensor-to-magnet distance, with `bound` saying what the
    /// bound column is.
    pub fn new(points: &[PointResult], bound: Bound) -> Report {
        let mut bins: Vec<BinSummary> = (0..BIN_EDGES.len())
            .map(|b| {
                let lower = BIN_EDGES[b];
                let upper = BIN_EDGES.get(b + 1).copied();
                let cm = |v: f64| format!("{}", (v * 100.0).round());
                let label = match upper {
                    Some(u) if lower == 0.0 => format!("<{} cm", cm(u)),
                    Some(u) => format!("{}-{} cm", cm(lower), cm(u)),
                    None => format!(">{} cm", cm(lower)),
                };
                summarise(
                    label,
                    lower,
                    upper,
                    bound,
                    points
                        .iter()
                        .filter(|p| p.distance >= lower && upper.is_none_or(|u| p.distance < u)),
                )
            })
            .collect();
        // The seed study's bins start at 5 cm; keep the closest bin only when it holds poses.
        if bins[0].poses == 0 {
            bins.remove(0);
        }
        let total = summarise("all".into(), 0.0, None, bound, points.iter());
        let strength = points.first().map_or(f64::NAN, |p| p.true_strength);
        Report {
            bound,
            bins,
            total,
            strength,
        }
    }
}

fn summarise<'a>(
    label: String,
    lower: f64,
    upper: Option<f64>,
    bound: Bound,
    points: impl Iterator<Item = &'a PointResult>,
) -> BinSummary {
    // Every sum but the uncalibrated tracker's is over the poses reported good.
    let (mut n, mut good, mut se, mut bound_squared, mut under) =
        (0usize, 0usize, 0.0, 0.0, 0usize);
    let mut uncalibrated: Option<f64> = None;
    // (sum of squared errors, sum of squared bounds), when estimated.
    let mut angle: Option<(f64, f64)> = None;
    let mut strength: Option<(f64, f64)> = None;
    for p in points {
        n += 1;
        if let Some(e) = p.uncalibrated_error {
            *uncalibrated.get_or_insert(0.0) += e * e;
        }
        // A state's columns exist when it is estimated, good poses or not.
        if p.angle_crlb.is_some() {
            angle.get_or_insert((0.0, 0.0));
        }
        if p.strength_crlb.is_some() {
            strength.get_or_insert((0.0, 0.0));
        }
        if !p.status().is_success() {
            continue;
        }
        good += 1;
        if let Some(b) = p.angle_crlb {
            let a = angle.get_or_insert((0.0, 0.0));
            a.0 += p.angle_error * p.angle_error;
            a.1 += b * b;
        }
        if let Some(b) = p.strength_crlb {
            let s = strength.get_or_insert((0.0, 0.0));
            s.0 += (p.pose.strength - p.true_strength).powi(2);
            s.1 += b * b;
        }
        se += p.error * p.error;
        bound_squared += p.crlb * p.crlb;
        under += (p.error < GOAL) as usize;
    }
    let over = |v: f64, count: usize| {
        if count > 0 {
            v / count as f64
        } else {
            f64::NAN
        }
    };
    let rms = |v: f64| over(v, good).sqrt();
    BinSummary {
        label,
        lower,
        upper,
        poses: n,
        rms_error: rms(se),
        crlb: rms(bound_squared),
        bound,
        under_goal: over(under as f64, good),
        failed: n - good,
        refused: over((n - good) as f64, n),
        rms_error_uncalibrated: uncalibrated.map(|se| over(se, n).sqrt()),
        rms_angle_error: angle.map(|(e, _)| rms(e)),
        angle_crlb: angle.map(|(_, b)| rms(b)),
        rms_strength_error: strength.map(|(e, _)| rms(e)),
        strength_crlb: strength.map(|(_, b)| rms(b)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_is_cramer_rao_only_when_some_sensor_draws_white_noise() {
        let quantised = NoiseModel::white(0.0, 3e-7);
        let noisy = NoiseModel::white(1e-7, 3e-7);
        let exact = NoiseModel::white(0.0, 0.0);
        assert_eq!(Bound::for_noise(&[quantised]), Bound::ResolutionEquivalent);
        assert_eq!(
            Bound::for_noise(&[exact, quantised]),
            Bound::ResolutionEquivalent
        );
        assert_eq!(Bound::for_noise(&[quantised, noisy]), Bound::CramerRao);
        let report = Report::for_noise(&[], &[quantised]);
        assert!(report
            .bins
            .iter()
            .all(|b| b.bound == Bound::ResolutionEquivalent));
        assert_eq!(report.total.bound, Bound::ResolutionEquivalent);
        assert_eq!(Bound::ResolutionEquivalent.column(), "res-equiv mm");
        assert_eq!(Bound::CramerRao.key(), "crlb");
    }

    /// A pose at `distance` (m) with position error `error` (m), reported `status`.
    fn point(distance: f64, error: f64, status: magtrack_core::Termination) -> PointResult {
        use nalgebra::Vector3;
        PointResult {
            trial: 0,
            index: 0,
            truth: Vector3::zeros(),
            true_axis: Vector3::z(),
            true_strength: 1.0,
            pose: magtrack_core::Pose::unsolved(0, 0, status),
            error,
            distance,
            crlb: error,
            uncalibrated_error: None,
            angle_error: 0.0,
            angle_crlb: None,
            strength_crlb: None,
        }
    }

    #[test]
    fn refused_poses_are_counted_apart_from_the_tracked_ones() {
        use magtrack_core::Termination::{ConvergedStep, NoReadings, Rejected};
        // The 5-10 cm bin wholly refused, with small errors; the 10-15 cm bin half refused.
        let mut points = vec![point(0.07, 0.4e-3, Rejected); 10];
        points.extend(vec![point(0.12, 1e-3, ConvergedStep); 5]);
        points.extend(vec![point(0.12, 0.1e-3, Rejected); 4]);
        points.push(point(0.12, f64::INFINITY, NoReadings));
        let report = Report::from_points(&points);
        let (near, next) = (&report.bins[0], &report.bins[1]);
        assert_eq!((near.label.as_str(), near.poses), ("5-10 cm", 10));
        assert!(near.rms_error.is_nan() && near.under_goal.is_nan() && near.crlb.is_nan());
        assert_eq!((near.failed, near.refused), (10, 1.0));
        // Over the good poses only: 1 mm RMS, all under 5 mm, half the bin refused.
        assert_eq!(next.poses, 10);
        assert!((next.rms_error - 1e-3).abs() < 1e-15, "{}", next.rms_error);
        assert!((next.crlb - 1e-3).abs() < 1e-15);
        assert_eq!((next.under_goal, next.failed, next.refused), (1.0, 5, 0.5));
        assert_eq!(report.total.poses, 20);
        assert_eq!((report.total.failed, report.total.refused), (15, 0.75));
        assert!((report.total.rms_error - 1e-3).abs() < 1e-15);
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["bins"][1]["refused"], 0.5);
    }
}
