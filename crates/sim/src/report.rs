//! The simulate report: per distance bin (5 cm bins from 5 to over 25 cm, as in the seed study's
//! Figure 4) the number of poses, RMS error, the bound (the Cramér-Rao bound, or the resolution's
//! noise equivalent when the readings carry no random noise) and the fraction under 5 mm.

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
    pub upper: Option<f64>,
    pub poses: usize,
    /// RMS of the position error, m (NaN for an empty bin).
    pub rms_error: f64,
    /// sqrt(mean trace((J^T Sigma^-1 J)^-1)) over the same poses, m: what it is says `bound`.
    pub crlb: f64,
    /// Whether `crlb` is a Cramér-Rao bound or the resolution's noise equivalent.
    pub bound: Bound,
    /// Fraction of poses with error under 5 mm.
    pub under_goal: f64,
    /// Poses whose solve did not converge.
    pub failed: usize,
    /// When the rig has calibration: the RMS error of a tracker without it on the same readings.
    pub rms_error_uncalibrated: Option<f64>,
    /// When the axis is estimated: the RMS angle error and its bound (RMS over the poses), rad.
    pub rms_angle_error: Option<f64>,
    pub angle_crlb: Option<f64>,
    /// When the strength is estimated: the RMS strength error and its bound, A m^2.
    pub rms_strength_error: Option<f64>,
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

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// What every bin's bound column is.
    pub bound: Bound,
    pub bins: Vec<BinSummary>,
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
    let (mut n, mut se, mut bound_squared, mut under, mut failed) =
        (0usize, 0.0, 0.0, 0usize, 0usize);
    // A frame with no reading left (all saturated) has no position: it counts as failed and
    // not under the goal, and stays out of the RMS rather than making it NaN.
    let mut located = 0usize;
    let mut uncalibrated: Option<f64> = None;
    // (sum of squared errors over the located poses, sum of squared bounds), when estimated.
    let mut angle: Option<(f64, f64)> = None;
    let mut strength: Option<(f64, f64)> = None;
    for p in points {
        n += 1;
        if let Some(b) = p.angle_crlb {
            let a = angle.get_or_insert((0.0, 0.0));
            if p.error.is_finite() {
                a.0 += p.angle_error * p.angle_error;
            }
            a.1 += b * b;
        }
        if let Some(b) = p.strength_crlb {
            let s = strength.get_or_insert((0.0, 0.0));
            if p.error.is_finite() {
                s.0 += (p.pose.strength - p.true_strength).powi(2);
            }
            s.1 += b * b;
        }
        if let Some(e) = p.uncalibrated_error {
            *uncalibrated.get_or_insert(0.0) += e * e;
        }
        if p.error.is_finite() {
            se += p.error * p.error;
            located += 1;
        }
        bound_squared += p.crlb * p.crlb;
        under += (p.error < GOAL) as usize;
        failed += (!p.status().is_success()) as usize;
    }
    let mean = |v: f64| if n > 0 { v / n as f64 } else { f64::NAN };
    BinSummary {
        label,
        lower,
        upper,
        poses: n,
        rms_error: if located > 0 {
            (se / located as f64).sqrt()
        } else {
            f64::NAN
        },
        crlb: mean(bound_squared).sqrt(),
        bound,
        under_goal: mean(under as f64),
        failed,
        rms_error_uncalibrated: uncalibrated.map(|se| mean(se).sqrt()),
        rms_angle_error: angle.map(|(e, _)| (e / located as f64).sqrt()),
        angle_crlb: angle.map(|(_, b)| mean(b).sqrt()),
        rms_strength_error: strength.map(|(e, _)| (e / located as f64).sqrt()),
        strength_crlb: strength.map(|(_, b)| mean(b).sqrt()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_is_cramer_rao_only_when_some_sensor_draws_white_noise() {
        let quantised = NoiseModel {
            white: 0.0,
            resolution: 3e-7,
        };
        let noisy = NoiseModel {
            white: 1e-7,
            resolution: 3e-7,
        };
        let exact = NoiseModel {
            white: 0.0,
            resolution: 0.0,
        };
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
}
