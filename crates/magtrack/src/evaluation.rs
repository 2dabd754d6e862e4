//! Tracked poses against ground truth (`magtrack evaluate`): the frames of a truth file (an
//! optical tracker, a robot, a peg board) matched with the poses the tracker reported for them,
//! binned by height above the sensors or by distance to the nearest one, and per bin how often the
//! tracker converged, how far off it was, and whether the sigmas it reported were honest.
//!
//! Pure functions over parsed rows, SI units throughout (m, rad); the command
//! (`commands/evaluate.rs`) reads the files and prints.

use magtrack_core::Termination;
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::HashMap;

/// One truth row: where the magnet was at `t_ns`.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// The frame's time, ns.
    pub t_ns: u64,
    /// The magnet's index in the rig.
    pub magnet: usize,
    /// m, rig frame.
    pub position: Vector3<f64>,
    /// The unit axis, when the truth has one.
    pub axis: Option<Vector3<f64>>,
}

/// One row of the poses CSV, as far as the evaluation reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracked {
    /// The frame's time, ns.
    pub t_ns: u64,
    /// The magnet's index in the rig.
    pub magnet: usize,
    /// m, rig frame (NaN for a frame not solved).
    pub position: Vector3<f64>,
    /// The reported unit axis (NaN for a frame not solved).
    pub direction: Vector3<f64>,
    /// The frame's status, as the poses CSV gives it ([`Class::of`] sorts it).
    pub status: Termination,
    /// 1-sigma per axis, m; NaN where the covariance gave none.
    pub sigma: Vector3<f64>,
    /// The frame's chi-square and its degrees of freedom.
    pub cost: f64,
    /// The chi-square's degrees of freedom (0: none left to test it).
    pub dof: u32,
}

/// What a frame's status says of its pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// Reported good: `converged_*` or `filtered` ([`Termination::is_success`]).
    Converged,
    /// Solved, but refused by a gate: `rejected` (chi-square, tracked volume, keep-out, the
    /// position sigma), `gated` (a filter's innovation test), `untested` (no degree of freedom
    /// left for the chi-square test).
    Rejected,
    /// Any other failure: the solver's (`max_iterations`, `diverged`, `numerical_failure`), or no
    /// solve (`no_readings`, `underdetermined`).
    Failed,
}

impl Class {
    /// The class of a frame whose status is `status`.
    pub fn of(status: Termination) -> Class {
        match status {
            s if s.is_success() => Class::Converged,
            Termination::Rejected | Termination::Gated | Termination::Untested => Class::Rejected,
            _ => Class::Failed,
        }
    }

    /// The statuses of each class, for the report's statement of them.
    pub fn statuses(self) -> Vec<&'static str> {
        Termination::ALL
            .iter()
            .filter(|t| Class::of(**t) == self)
            .map(|t| t.as_str())
            .collect()
    }
}

/// What the frames are binned by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BinBy {
    /// The truth's z minus the mean z of the rig's sensors.
    Height,
    /// The distance from the truth position to the nearest sensor.
    Distance,
}

impl BinBy {
    /// The coordinate of a truth position, m, given the sensors' positions.
    pub fn coordinate(self, position: &Vector3<f64>, sensors: &[Vector3<f64>]) -> f64 {
        match self {
            BinBy::Height => position.z - mean_z(sensors),
            BinBy::Distance => sensors
                .iter()
                .map(|s| (position - s).norm())
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// The report's first column.
    pub fn column(self) -> &'static str {
        match self {
            BinBy::Height => "height mm",
            BinBy::Distance => "distance mm",
        }
    }

    /// What the coordinate is, for the report and the plot.
    pub fn describe(self) -> &'static str {
        match self {
            BinBy::Height => "height above the sensors: truth z minus the sensors' mean z",
            BinBy::Distance => "distance from the truth position to the nearest sensor",
        }
    }
}

/// The mean z of the sensors, m (0 without any).
pub fn mean_z(sensors: &[Vector3<f64>]) -> f64 {
    if sensors.is_empty() {
        return 0.0;
    }
    sensors.iter().map(|s| s.z).sum::<f64>() / sensors.len() as f64
}

/// The default bins' width, m.
pub const DEFAULT_STEP: f64 = 0.03;
/// The most bins the default edges make: wider data take wider bins (multiples of
/// [`DEFAULT_STEP`]).
pub const MAX_DEFAULT_BINS: usize = 20;

/// Edges every [`DEFAULT_STEP`] (or a multiple of it, for at most [`MAX_DEFAULT_BINS`] bins)
/// from below the least value to above the largest, each a multiple of the step, so that every
/// value lies inside a bin. None when no value is finite.
pub fn default_edges(values: &[f64]) -> Option<Vec<f64>> {
    let finite = values.iter().copied().filter(|v| v.is_finite());
    let (lo, hi) = finite.fold(None, |range: Option<(f64, f64)>, v| {
        Some(range.map_or((v, v), |(lo, hi)| (lo.min(v), hi.max(v))))
    })?;
    let mut step = DEFAULT_STEP;
    let bins = |step: f64| ((hi / step).floor() + 1.0 - (lo / step).floor()).max(1.0);
    if bins(step) > MAX_DEFAULT_BINS as f64 {
        step *= (bins(step) / MAX_DEFAULT_BINS as f64).ceil();
    }
    let (first, last) = ((lo / step).floor() as i64, (hi / step).floor() as i64 + 1);
    // Each edge a whole number of micrometres, so that labels read as the multiples they are.
    Some(
        (first..=last)
            .map(|k| (k as f64 * step * 1e6).round() / 1e6)
            .collect(),
    )
}

/// Edges given by the user: at least two, finite, strictly increasing.
pub fn check_edges(edges: &[f64]) -> Result<(), String> {
    if edges.len() < 2 {
        return Err("needs at least two edges (one bin)".into());
    }
    if let Some(bad) = edges.iter().find(|e| !e.is_finite()) {
        return Err(format!("edge {bad} is not finite"));
    }
    if let Some(w) = edges.windows(2).find(|w| w[1] <= w[0]) {
        return Err(format!(
            "edges must increase: {} mm then {} mm",
            millimetres(w[0]),
            millimetres(w[1])
        ));
    }
    Ok(())
}

/// A length in mm as a label prints it: the shortest decimal, to the nanometre.
pub fn millimetres(metres: f64) -> String {
    let mm = (metres * 1e9).round() / 1e6 + 0.0;
    format!("{mm}")
}

/// How the evaluation is done.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Options {
    /// What the frames are binned by.
    pub bin_by: BinBy,
    /// Bin edges, m; None for [`default_edges`] of the truth.
    pub edges: Option<Vec<f64>>,
    /// The truth's own 1-sigma per axis, m, added in quadrature to the reported sigmas.
    pub truth_sigma: f64,
    /// A converged pose is wrong when its 3-D error is beyond this many of its 3-D sigma...
    pub wrong_sigmas: f64,
    /// ... and beyond this distance, m.
    pub wrong_distance: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            bin_by: BinBy::Height,
            edges: None,
            truth_sigma: 0.0,
            wrong_sigmas: 5.0,
            wrong_distance: 3e-3,
        }
    }
}

/// The figures of one bin (or of all frames). Every error is over the converged frames; a figure
/// with no frame to take it over is None (`null` in JSON, "-" in the table).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BinStats {
    /// e.g. "60 to 90 mm", "<60 mm", ">=150 mm", "all".
    pub label: String,
    /// The bin's edges, m (None: open on that side).
    pub lower: Option<f64>,
    /// The bin's upper edge, m (None: open above).
    pub upper: Option<f64>,
    /// Truth frames in the bin, with a pose or not.
    pub frames: usize,
    /// Frames whose pose converged ([`Class::Converged`]).
    pub converged: usize,
    /// Frames whose pose a gate refused ([`Class::Rejected`]).
    pub rejected: usize,
    /// Frames whose solve failed or did not run ([`Class::Failed`]).
    pub failed: usize,
    /// Truth frames with no pose at their time.
    pub missing: usize,
    /// The counts over `frames`.
    pub converged_share: Option<f64>,
    /// `rejected` over `frames`.
    pub rejected_share: Option<f64>,
    /// `failed` over `frames`.
    pub failed_share: Option<f64>,
    /// `missing` over `frames`.
    pub missing_share: Option<f64>,
    /// RMS of the 3-D position error, m, and per axis x, y, z.
    pub rms_error: Option<f64>,
    /// RMS of the position error along x, y and z, m.
    pub rms_error_axes: [Option<f64>; 3],
    /// RMS of the reported 3-D sigma (the root of the sum of the three variances), m, over the
    /// converged frames that have it: what the tracker said its error was.
    pub rms_sigma: Option<f64>,
    /// RMS angle between the truth's axis and the reported one, degrees, over the converged
    /// frames whose truth has an axis; and how many those are.
    pub rms_axis_error_deg: Option<f64>,
    /// The converged frames whose truth has an axis and whose reported axis is finite.
    pub axis_frames: usize,
    /// Per axis, RMS of error / sqrt(sigma^2 + truth sigma^2) (1 when the sigmas are honest),
    /// over the converged frames with that sigma; and how many those are.
    pub honesty: [Option<f64>; 3],
    /// Per axis, the converged frames with a finite, positive variance on it.
    pub honesty_frames: [usize; 3],
    /// Median of cost / dof over the converged frames with dof > 0; and how many those are.
    pub median_reduced_chi_square: Option<f64>,
    /// The converged frames with dof > 0 and a finite cost.
    pub chi_square_frames: usize,
    /// Converged frames whose 3-D error is beyond both thresholds of [`Options`], of those with
    /// all three sigmas (`wrong_tested`); and their share of them.
    pub wrong: usize,
    /// Converged frames with all three sigmas reported, so tested for `wrong`.
    pub wrong_tested: usize,
    /// `wrong` over `wrong_tested`.
    pub wrong_share: Option<f64>,
}

/// The whole evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// The edges used, m.
    pub edges: Vec<f64>,
    /// The bins between the edges, then those outside them when they hold frames.
    pub bins: Vec<BinStats>,
    /// The figures over every truth frame, whatever its bin.
    pub all: BinStats,
    /// Truth rows, and those with a pose at their time and magnet.
    pub truth_frames: usize,
    /// Truth rows with a pose at their time and magnet.
    pub matched: usize,
    /// Poses at no truth row's time and magnet: not evaluated; and how many of them converged.
    pub unmatched_poses: usize,
    /// The unmatched poses that converged.
    pub unmatched_converged: usize,
}

/// A truth frame with the pose reported at its time, if any.
struct Matched<'a> {
    truth: &'a Truth,
    pose: Option<&'a Tracked>,
}

/// Evaluates `poses` against `truth` (each keyed by time and magnet, unique within its file) on
/// a rig whose sensors are at `sensors`.
pub fn evaluate(
    truth: &[Truth],
    poses: &[Tracked],
    sensors: &[Vector3<f64>],
    options: &Options,
) -> Evaluation {
    let by_key: HashMap<(u64, usize), &Tracked> =
        poses.iter().map(|p| ((p.t_ns, p.magnet), p)).collect();
    let matched: Vec<(f64, Matched)> = truth
        .iter()
        .map(|t| {
            (
                options.bin_by.coordinate(&t.position, sensors),
                Matched {
                    truth: t,
                    pose: by_key.get(&(t.t_ns, t.magnet)).copied(),
                },
            )
        })
        .collect();
    let truth_keys: std::collections::HashSet<(u64, usize)> =
        truth.iter().map(|t| (t.t_ns, t.magnet)).collect();
    let unmatched: Vec<&Tracked> = poses
        .iter()
        .filter(|p| !truth_keys.contains(&(p.t_ns, p.magnet)))
        .collect();
    let edges = options.edges.clone().unwrap_or_else(|| {
        default_edges(&matched.iter().map(|(c, _)| *c).collect::<Vec<_>>())
            .unwrap_or_else(|| vec![0.0, DEFAULT_STEP])
    });
    let in_range = |lo: Option<f64>, hi: Option<f64>| {
        move |c: f64| lo.is_none_or(|lo| c >= lo) && hi.is_none_or(|hi| c < hi)
    };
    let of = |keep: &dyn Fn(f64) -> bool| {
        matched
            .iter()
            .filter(|(c, _)| keep(*c))
            .map(|(_, m)| m)
            .collect::<Vec<_>>()
    };
    let mut bins: Vec<BinStats> = edges
        .windows(2)
        .map(|w| {
            let frames = of(&in_range(Some(w[0]), Some(w[1])));
            let label = format!("{} to {} mm", millimetres(w[0]), millimetres(w[1]));
            summarise(label, Some(w[0]), Some(w[1]), &frames, options)
        })
        .collect();
    let (first, last) = (edges[0], edges[edges.len() - 1]);
    let below = of(&in_range(None, Some(first)));
    if !below.is_empty() {
        let label = format!("<{} mm", millimetres(first));
        bins.insert(0, summarise(label, None, Some(first), &below, options));
    }
    let above = of(&in_range(Some(last), None));
    if !above.is_empty() {
        let label = format!(">={} mm", millimetres(last));
        bins.push(summarise(label, Some(last), None, &above, options));
    }
    let every: Vec<&Matched> = matched.iter().map(|(_, m)| m).collect();
    let all = summarise("all".into(), None, None, &every, options);
    Evaluation {
        edges,
        bins,
        truth_frames: truth.len(),
        matched: every.iter().filter(|m| m.pose.is_some()).count(),
        unmatched_poses: unmatched.len(),
        unmatched_converged: unmatched
            .iter()
            .filter(|p| Class::of(p.status) == Class::Converged)
            .count(),
        all,
    }
}

/// The angle between two axes, rad (atan2 of the cross and dot products: accurate near 0 and pi).
pub fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// The median of `values` (the mean of the middle two for an even count); None when empty.
pub fn median(mut values: Vec<f64>) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    })
}

/// Root mean square of a sum of squares over `count` terms; None for none.
fn rms(sum_of_squares: f64, count: usize) -> Option<f64> {
    (count > 0).then(|| (sum_of_squares / count as f64).sqrt())
}

fn share(count: usize, of: usize) -> Option<f64> {
    (of > 0).then(|| count as f64 / of as f64)
}

fn summarise(
    label: String,
    lower: Option<f64>,
    upper: Option<f64>,
    frames: &[&Matched],
    options: &Options,
) -> BinStats {
    let truth_variance = options.truth_sigma * options.truth_sigma;
    let (mut converged, mut rejected, mut failed, mut missing) = (0, 0, 0, 0);
    let (mut error, mut axes) = (0.0, [0.0; 3]);
    let (mut sigma, mut sigma_frames) = (0.0, 0usize);
    let (mut angle, mut axis_frames) = (0.0, 0usize);
    let (mut honesty, mut honesty_frames) = ([0.0; 3], [0usize; 3]);
    let mut reduced = Vec::new();
    let (mut wrong, mut wrong_tested) = (0usize, 0usize);
    for m in frames {
        let Some(pose) = m.pose else {
            missing += 1;
            continue;
        };
        match Class::of(pose.status) {
            Class::Converged => converged += 1,
            Class::Rejected => {
                rejected += 1;
                continue;
            }
            Class::Failed => {
                failed += 1;
                continue;
            }
        }
        let e = pose.position - m.truth.position;
        error += e.norm_squared();
        for i in 0..3 {
            axes[i] += e[i] * e[i];
            let variance = pose.sigma[i] * pose.sigma[i] + truth_variance;
            if variance.is_finite() && variance > 0.0 {
                honesty[i] += e[i] * e[i] / variance;
                honesty_frames[i] += 1;
            }
        }
        let reported = pose.sigma.norm_squared();
        if reported.is_finite() {
            sigma += reported;
            sigma_frames += 1;
            wrong_tested += 1;
            let sigma_3d = (reported + 3.0 * truth_variance).sqrt();
            let distance = e.norm();
            if distance > options.wrong_sigmas * sigma_3d && distance > options.wrong_distance {
                wrong += 1;
            }
        }
        if let Some(axis) = m.truth.axis {
            if pose.direction.iter().all(|v| v.is_finite()) {
                angle += angle_between(&axis, &pose.direction).powi(2);
                axis_frames += 1;
            }
        }
        if pose.dof > 0 && pose.cost.is_finite() {
            reduced.push(pose.cost / f64::from(pose.dof));
        }
    }
    let n = frames.len();
    BinStats {
        label,
        lower,
        upper,
        frames: n,
        converged,
        rejected,
        failed,
        missing,
        converged_share: share(converged, n),
        rejected_share: share(rejected, n),
        failed_share: share(failed, n),
        missing_share: share(missing, n),
        rms_error: rms(error, converged),
        rms_error_axes: axes.map(|a| rms(a, converged)),
        rms_sigma: rms(sigma, sigma_frames),
        rms_axis_error_deg: rms(angle, axis_frames).map(f64::to_degrees),
        axis_frames,
        honesty: [0, 1, 2].map(|i| rms(honesty[i], honesty_frames[i])),
        honesty_frames,
        chi_square_frames: reduced.len(),
        median_reduced_chi_square: median(reduced),
        wrong,
        wrong_tested,
        wrong_share: share(wrong, wrong_tested),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(t: u64, z: f64) -> Truth {
        Truth {
            t_ns: t,
            magnet: 0,
            position: Vector3::new(0.0, 0.0, z),
            axis: Some(Vector3::z()),
        }
    }

    fn pose(t: u64, at: Vector3<f64>, sigma: f64, status: Termination) -> Tracked {
        Tracked {
            t_ns: t,
            magnet: 0,
            position: at,
            direction: Vector3::z(),
            status,
            sigma: Vector3::from_element(sigma),
            cost: 3.0,
            dof: 3,
        }
    }

    #[test]
    fn default_edges_are_multiples_of_the_step_around_every_value() {
        let edges = default_edges(&[0.031, 0.089, -0.002]).unwrap();
        assert_eq!(edges, vec![-0.03, 0.0, 0.03, 0.06, 0.09]);
        // A value on an edge lies in the bin above it, inside the last edge.
        assert_eq!(default_edges(&[0.06]).unwrap(), vec![0.06, 0.09]);
        // Wide data: wider bins, at most the limit.
        let wide = default_edges(&[0.0, 3.0]).unwrap();
        assert!(wide.len() - 1 <= MAX_DEFAULT_BINS, "{wide:?}");
        let steps = (wide[1] - wide[0]) / DEFAULT_STEP;
        assert!(
            steps > 1.5 && (steps - steps.round()).abs() < 1e-9,
            "{wide:?}"
        );
        assert_eq!(default_edges(&[f64::NAN]), None);
    }

    #[test]
    fn edges_must_be_two_or_more_and_increase() {
        assert!(check_edges(&[0.06]).is_err());
        assert!(check_edges(&[0.06, 0.06]).is_err());
        assert!(check_edges(&[0.06, f64::NAN]).is_err());
        assert!(check_edges(&[0.06, 0.09]).is_ok());
        assert_eq!(millimetres(0.06), "60");
        assert_eq!(millimetres(-0.0), "0");
        assert_eq!(millimetres(0.0003), "0.3");
    }

    #[test]
    fn the_coordinates_are_height_above_the_mean_sensor_and_nearest_distance() {
        let sensors = [Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.3, 0.0, 0.1)];
        let p = Vector3::new(0.0, 0.04, 0.08);
        assert!((BinBy::Height.coordinate(&p, &sensors) - 0.03).abs() < 1e-15);
        assert!((BinBy::Distance.coordinate(&p, &sensors) - 0.08944271909999159).abs() < 1e-15);
    }

    #[test]
    fn statuses_fall_into_three_classes() {
        assert_eq!(Class::of(Termination::Filtered), Class::Converged);
        assert_eq!(Class::of(Termination::Gated), Class::Rejected);
        assert_eq!(Class::of(Termination::Untested), Class::Rejected);
        assert_eq!(Class::of(Termination::NoReadings), Class::Failed);
        let every: usize = [Class::Converged, Class::Rejected, Class::Failed]
            .iter()
            .map(|c| c.statuses().len())
            .sum();
        assert_eq!(every, Termination::ALL.len());
    }

    #[test]
    fn known_offsets_give_known_figures() {
        use Termination::{ConvergedStep, Rejected};
        let truths: Vec<Truth> = (0..5).map(|k| truth(k, 0.045)).collect();
        let z = Vector3::new(0.0, 0.0, 0.045);
        let poses = vec![
            // 1 mm in x, sigma 1 mm: honesty 1 in x, 0 in y and z.
            pose(0, z + Vector3::new(1e-3, 0.0, 0.0), 1e-3, ConvergedStep),
            // 1 mm in y, sigma 0.5 mm.
            pose(1, z + Vector3::new(0.0, 1e-3, 0.0), 0.5e-3, ConvergedStep),
            // 10 mm off in z with a tiny sigma: wrong but converged.
            pose(2, z + Vector3::new(0.0, 0.0, 10e-3), 1e-6, ConvergedStep),
            // Rejected, far off: out of every error.
            pose(3, z + Vector3::new(0.5, 0.0, 0.0), 1e-3, Rejected),
            // t = 4 has no pose; t = 9 has no truth.
            pose(9, z, 1e-3, ConvergedStep),
        ];
        let options = Options {
            edges: Some(vec![0.0, 0.03, 0.06]),
            ..Options::default()
        };
        let e = evaluate(&truths, &poses, &[Vector3::zeros()], &options);
        assert_eq!((e.truth_frames, e.matched), (5, 4));
        assert_eq!((e.unmatched_poses, e.unmatched_converged), (1, 1));
        assert_eq!(e.bins.len(), 2);
        assert_eq!(e.bins[0].frames, 0);
        assert_eq!(e.bins[0].rms_error, None);
        let b = &e.bins[1];
        assert_eq!(b.label, "30 to 60 mm");
        assert_eq!(
            (b.frames, b.converged, b.rejected, b.failed, b.missing),
            (5, 3, 1, 0, 1)
        );
        assert_eq!(b.converged_share, Some(0.6));
        let close = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-12 * b.abs().max(1e-3);
        assert!(
            close(b.rms_error, (102e-6f64 / 3.0).sqrt()),
            "{:?}",
            b.rms_error
        );
        assert!(close(b.rms_error_axes[0], (1e-6f64 / 3.0).sqrt()));
        assert!(close(b.rms_error_axes[2], (100e-6f64 / 3.0).sqrt()));
        // x: 1 mm / 1 mm, then zeros; y: 1 mm / 0.5 mm = 2, then zeros.
        assert!(close(b.honesty[0], (1.0f64 / 3.0).sqrt()));
        assert!(close(b.honesty[1], (4.0f64 / 3.0).sqrt()));
        assert!(
            close(b.honesty[2], (1e8f64 / 3.0).sqrt()),
            "{:?}",
            b.honesty
        );
        assert_eq!((b.wrong, b.wrong_tested), (1, 3));
        assert_eq!(b.median_reduced_chi_square, Some(1.0));
        assert_eq!((b.rms_axis_error_deg, b.axis_frames), (Some(0.0), 3));
        assert_eq!(e.all.frames, 5);
        assert_eq!(e.all.wrong, 1);
    }

    #[test]
    fn frames_outside_the_edges_have_open_bins() {
        let truths = vec![truth(0, -0.01), truth(1, 0.01), truth(2, 0.2)];
        let options = Options {
            edges: Some(vec![0.0, 0.03]),
            ..Options::default()
        };
        let e = evaluate(&truths, &[], &[Vector3::zeros()], &options);
        let labels: Vec<&str> = e.bins.iter().map(|b| b.label.as_str()).collect();
        assert_eq!(labels, ["<0 mm", "0 to 30 mm", ">=30 mm"]);
        assert!(e
            .bins
            .iter()
            .all(|b| b.missing == 1 && b.missing_share == Some(1.0)));
        assert_eq!(e.all.rms_error, None);
    }

    #[test]
    fn the_truth_sigma_adds_to_the_reported_one() {
        let truths = vec![truth(0, 0.0)];
        let poses = vec![pose(
            0,
            Vector3::new(0.0, 0.0, 5e-3),
            3e-3,
            Termination::ConvergedCost,
        )];
        let options = Options {
            truth_sigma: 4e-3,
            ..Options::default()
        };
        let e = evaluate(&truths, &poses, &[Vector3::zeros()], &options);
        assert!((e.all.honesty[2].unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(e.all.wrong, 0);
        assert_eq!(median(vec![3.0, 1.0, 2.0, 10.0]), Some(2.5));
        assert!(
            (angle_between(&Vector3::x(), &Vector3::y()) - std::f64::consts::FRAC_PI_2).abs()
                < 1e-15
        );
    }
}
