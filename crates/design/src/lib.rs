//! Rig design: where a rig can track its magnet to a target, by the Cramér-Rao bound.
//!
//! [`map`] evaluates the bound of the rig's estimated states (its [`Layout`]) over a 3-D grid of
//! the rig's tracked volume (`[tracking.volume]`), with the sensor geometry and noise weights the
//! tracker uses. The first magnet is mapped (its model and strength; the other magnets of a
//! multi-magnet rig are not in the map's problem). Where the magnet's direction is estimated its
//! axis is unknown in advance, so each point's bound is the worst over all directions: the worst
//! of the nominal direction and directions spread evenly over the sphere ([`fibonacci_sphere`]),
//! refined by a local climb from it ([`worst`]); where it is not, the nominal direction. [`Summary`]
//! says how much of the tracked volume meets a target.

#![warn(missing_docs)]

use magtrack_core::{FieldModel, Invalid, MagnetState, Rig};
use magtrack_tracker::pose_problem::joint_crlb;
use magtrack_tracker::state::Layout;
use magtrack_tracker::WeightedSensor;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::Serialize;

pub mod optimize;
pub mod validate;
pub mod worst;

/// The most grid points one map evaluates (a 1 mm grid of a 30 cm cube is 27 million).
pub const MAX_POINTS: usize = 2_000_000;

/// How a map is taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapOptions {
    /// Grid spacing, m: the tracked volume is cut into cells of (at most) this size, one point at the
    /// centre of each.
    pub spacing: f64,
    /// Directions spread over the sphere the worst case is taken over, when the direction is
    /// estimated (with the nominal direction: one more in all).
    pub directions: usize,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            spacing: 0.01,
            directions: 26,
        }
    }
}

/// The bound at one grid point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PointBound {
    /// m, rig frame.
    pub position: [f64; 3],
    /// sqrt(trace) of the position block, m; infinite where the bound is singular.
    pub sigma_position: f64,
    /// sqrt(trace) of the direction block (tangent coordinates), rad, when the direction is
    /// estimated; infinite where singular.
    pub sigma_direction: Option<f64>,
}

impl PointBound {
    /// Whether the bound exists here (the states are determined).
    pub fn determined(&self) -> bool {
        self.sigma_position.is_finite()
    }
}

/// The bound over the tracked volume grid.
#[derive(Debug, Clone)]
pub struct BoundMap {
    /// The layout mapped: the first magnet's states and the background if estimated.
    pub layout: Layout,
    /// Points per axis.
    pub counts: [usize; 3],
    /// The grid's step per axis, m (the tracked volume's extent over the count: at most the spacing).
    pub steps: [f64; 3],
    /// Directions sampled before the worst case is refined, the nominal one among them (1: the
    /// nominal alone).
    pub directions: usize,
    /// x fastest, then y, then z.
    pub points: Vec<PointBound>,
}

/// A grid: points per axis, the step per axis (m), the points (x fastest).
pub type Grid = ([usize; 3], [f64; 3], Vec<Vector3<f64>>);

/// The cell centres of an axis-aligned box cut into cells of at most `spacing`: per axis the
/// count ceil(extent / spacing), at least 1. A bad spacing is refused under the key `grid`, a
/// box with max below min under `tracking.volume`, more than `MAX_POINTS` points under `grid`.
pub fn grid(min: &Vector3<f64>, max: &Vector3<f64>, spacing: f64) -> Result<Grid, Invalid> {
    if !(spacing > 0.0 && spacing.is_finite()) {
        return Err(Invalid::new(
            "grid",
            format!("{spacing} m"),
            "must be positive and finite",
        ));
    }
    let mut counts = [0; 3];
    let mut steps = [0.0; 3];
    for c in 0..3 {
        let extent = max[c] - min[c];
        if !(extent >= 0.0 && extent.is_finite()) {
            return Err(Invalid::new(
                "tracking.volume",
                format!("min {} m, max {} m on axis {c}", min[c], max[c]),
                "max must not be below min",
            ));
        }
        let n = ((extent / spacing) * (1.0 - 1e-12)).ceil().max(1.0);
        if n > MAX_POINTS as f64 {
            return Err(too_many(spacing));
        }
        counts[c] = n as usize;
        steps[c] = extent / n;
    }
    let total = counts.iter().try_fold(1usize, |a, &n| a.checked_mul(n));
    if total.is_none_or(|t| t > MAX_POINTS) {
        return Err(too_many(spacing));
    }
    let mut points = Vec::with_capacity(total.unwrap_or(0));
    for k in 0..counts[2] {
        for j in 0..counts[1] {
            for i in 0..counts[0] {
                points.push(Vector3::new(
                    min.x + (i as f64 + 0.5) * steps[0],
                    min.y + (j as f64 + 0.5) * steps[1],
                    min.z + (k as f64 + 0.5) * steps[2],
                ));
            }
        }
    }
    Ok((counts, steps, points))
}

fn too_many(spacing: f64) -> Invalid {
    Invalid::new(
        "grid",
        format!("{spacing} m"),
        format!("more than {MAX_POINTS} grid points in the tracked volume; use a coarser grid"),
    )
}

/// `n` unit vectors spread evenly over the sphere (the Fibonacci, golden-angle, lattice).
pub fn fibonacci_sphere(n: usize) -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * i as f64;
            Vector3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// Calibration residuals a calibrated rig keeps, 1 sigma, the same for every sensor: what is
/// left of each sensor's mount offset, mount rotation and per-axis scale after calibration.
///
/// They are folded into each sensor's noise at each point, for each magnet direction: the
/// reading's error from them is, to first order, G dp (G = dB/ds, the field's gradient at the
/// sensor, dp the mount offset), -\[dθ\]x B (the mount rotation) and diag(B) dk (the scale), of
/// covariance sp^2 G G^T + sr^2 (|B|^2 I - B B^T) + ss^2 diag(B_i^2) in the sensor frame. Adding
/// a covariance J_n P J_n^T to the noise is, by the Woodbury identity, exactly the Schur
/// complement of nuisance parameters n with prior covariance P (here the 7 per sensor) in one
/// frame's Fisher information, without growing the problem. The tracker weighs each sensor by one
/// sigma, so the fold takes the largest eigenvalue of that covariance (a bound no tighter than
/// the exact one). The residuals are constant on a rig, not white: the map is then the spread of
/// the error over calibrated rigs, not over frames of one rig.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Residuals {
    /// m.
    pub mount_position: f64,
    /// rad.
    pub mount_rotation: f64,
    /// Relative (0.002: 0.2 %).
    pub scale: f64,
}

impl Residuals {
    /// Whether all three residuals are zero (a perfectly calibrated rig: the noise is left as
    /// it is).
    pub fn is_zero(&self) -> bool {
        self.mount_position == 0.0 && self.mount_rotation == 0.0 && self.scale == 0.0
    }

    /// The largest eigenvalue of the residuals' covariance (T^2) for a sensor reading `field`
    /// (T) with field gradient `gradient` (dB/ds, T/m), both in the sensor frame.
    pub fn variance(&self, field: &Vector3<f64>, gradient: &Matrix3<f64>) -> f64 {
        let (sp, sr, ss) = (self.mount_position, self.mount_rotation, self.scale);
        let c = gradient * gradient.transpose() * (sp * sp)
            + (Matrix3::identity() * field.norm_squared() - field * field.transpose()) * (sr * sr)
            + Matrix3::from_diagonal(&field.component_mul(field)) * (ss * ss);
        c.symmetric_eigenvalues().max().max(0.0)
    }

    /// `sensors` with their weights lowered by the residuals' variance for a magnet `state` of
    /// `model`.
    pub fn apply(
        &self,
        model: &dyn FieldModel,
        state: &MagnetState,
        sensors: &[WeightedSensor],
    ) -> Vec<WeightedSensor> {
        sensors
            .iter()
            .map(|s| {
                let (b, j) = model.field_and_jacobian(state, s.position());
                // The field depends on sensor minus magnet: dB/ds = -dB/dp.
                let field = s.to_sensor(&b);
                let gradient = -(s.rig_to_sensor() * j.d_position);
                let sigma2 = 1.0 / (s.weight * s.weight) + self.variance(&field, &gradient);
                s.with_weight(1.0 / sigma2.sqrt())
            })
            .collect()
    }
}

/// The position and direction sigmas of the bound at `point` for one magnet of `model`, moment
/// magnitude `strength` (A m^2) along the unit `axis`, estimating `layout` (one magnet), with the
/// calibration `residuals` folded into the sensors' noise: sqrt(trace) of each block (the
/// direction's 0 when it is not estimated); both infinite where singular.
pub fn sigmas_at(
    model: &dyn FieldModel,
    layout: Layout,
    strength: f64,
    axis: &Vector3<f64>,
    point: &Vector3<f64>,
    sensors: &[WeightedSensor],
    residuals: &Residuals,
) -> (f64, f64) {
    let state = MagnetState {
        position: *point,
        moment: axis * strength,
    };
    let inflated;
    let used = if residuals.is_zero() {
        sensors
    } else {
        inflated = residuals.apply(model, &state, sensors);
        &inflated[..]
    };
    match joint_crlb(&[(model, state)], layout, used) {
        Some(c) => {
            let p = (c[(0, 0)] + c[(1, 1)] + c[(2, 2)]).sqrt();
            let d = layout
                .direction_index(0)
                .map_or(0.0, |i| (c[(i, i)] + c[(i + 1, i + 1)]).sqrt());
            // A negative diagonal is a numerically singular matrix inverted.
            if p.is_nan() || d.is_nan() {
                (f64::INFINITY, f64::INFINITY)
            } else {
                (p, d)
            }
        }
        None => (f64::INFINITY, f64::INFINITY),
    }
}

/// The bound at `point` (see [`sigmas_at`]), the worst over `directions` (unit vectors) and no
/// more: each sigma is its own worst over them (the position's and the direction's may come from
/// different axes). Singular for any direction: infinite. [`worst_bound_at`] refines it.
pub fn bound_at(
    model: &dyn FieldModel,
    layout: Layout,
    strength: f64,
    directions: &[Vector3<f64>],
    point: &Vector3<f64>,
    sensors: &[WeightedSensor],
    residuals: &Residuals,
) -> PointBound {
    let mut worst = (0.0f64, 0.0f64);
    for u in directions {
        let (p, d) = sigmas_at(model, layout, strength, u, point, sensors, residuals);
        worst = (worst.0.max(p), worst.1.max(d));
    }
    PointBound {
        position: [point.x, point.y, point.z],
        sigma_position: worst.0,
        sigma_direction: layout.direction_index(0).map(|_| worst.1),
    }
}

/// Which sigmas [`worst_bound_at`] climbs to their worst axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refine {
    /// The position's only (what a placement score reads).
    Position,
    /// The position's and the direction's, each from its own worst sample.
    Both,
}

/// The bound at `point` the worst over every axis, when `layout` estimates the direction: the
/// worst over `directions` (the nominal axis and points spread over the sphere), then climbed
/// from the worst sample to the maximum near it ([`worst::climb`]), for the sigmas `refine`
/// names. Where the direction is not estimated, the bound at `directions` (the nominal axis).
#[allow(clippy::too_many_arguments)]
pub fn worst_bound_at(
    model: &dyn FieldModel,
    layout: Layout,
    strength: f64,
    directions: &[Vector3<f64>],
    point: &Vector3<f64>,
    sensors: &[WeightedSensor],
    residuals: &Residuals,
    refine: Refine,
) -> PointBound {
    let sigmas =
        |u: &Vector3<f64>| sigmas_at(model, layout, strength, u, point, sensors, residuals);
    let sampled: Vec<(f64, f64)> = directions.iter().map(sigmas).collect();
    let sample_worst = |pick: fn(&(f64, f64)) -> f64| sampled.iter().map(pick).fold(0.0, f64::max);
    let (mut sigma_position, mut sigma_direction) = (sample_worst(|s| s.0), sample_worst(|s| s.1));
    if layout.magnet(0).direction && directions.len() > 1 {
        // The nominal axis is one of the sample; the rest are spread over the sphere.
        let step = worst::first_step(directions.len() - 1);
        let climbed = |pick: fn(&(f64, f64)) -> f64| {
            let values: Vec<f64> = sampled.iter().map(pick).collect();
            worst::starts(directions, &values)
                .map(|(u, v)| worst::climb(|u| pick(&sigmas(u)), u, v, step).1)
                .fold(0.0, f64::max)
        };
        sigma_position = climbed(|s| s.0);
        if refine == Refine::Both {
            sigma_direction = climbed(|s| s.1);
        }
    }
    PointBound {
        position: [point.x, point.y, point.z],
        sigma_position,
        sigma_direction: layout.direction_index(0).map(|_| sigma_direction),
    }
}

/// The layout the map bounds: the rig's first magnet's states, and the background if the rig
/// estimates it.
pub fn mapped_layout(rig: &Rig) -> Result<Layout, Invalid> {
    let layout = Layout::of_rig(rig)?;
    Ok(Layout::single(layout.magnet(0), layout.background))
}

/// The directions a map's worst case is over: the first magnet's nominal one, and `n` on the
/// Fibonacci sphere when `layout` estimates the direction.
pub(crate) fn directions_for(
    rig: &Rig,
    layout: Layout,
    n: usize,
) -> Result<Vec<Vector3<f64>>, Invalid> {
    let nominal = rig.magnets[0].direction;
    if !layout.magnet(0).direction {
        return Ok(vec![nominal]);
    }
    if n == 0 {
        return Err(Invalid::new(
            "directions",
            0,
            "must be at least 1 when the direction is estimated",
        ));
    }
    let mut all = vec![nominal];
    all.extend(fibonacci_sphere(n));
    Ok(all)
}

/// The bound over the rig's tracked volume grid, with the sensor geometry and weights `sensors` (what
/// `Tracker::new(rig).sensors()` returns), in parallel over the points.
pub fn map_with(
    rig: &Rig,
    sensors: &[WeightedSensor],
    options: &MapOptions,
) -> Result<BoundMap, Invalid> {
    map_with_residuals(rig, sensors, options, &Residuals::default())
}

/// [`map_with`], with calibration `residuals` folded into the sensors' noise at every point.
pub fn map_with_residuals(
    rig: &Rig,
    sensors: &[WeightedSensor],
    options: &MapOptions,
    residuals: &Residuals,
) -> Result<BoundMap, Invalid> {
    let layout = mapped_layout(rig)?;
    let magnet = &rig.magnets[0];
    let directions = directions_for(rig, layout, options.directions)?;
    let (min, max) = (rig.tracking.volume.lo(), rig.tracking.volume.hi());
    let (counts, steps, points) = grid(&min, &max, options.spacing)?;
    let model = magnet.model.as_ref();
    let points = points
        .par_iter()
        .map(|p| {
            worst_bound_at(
                model,
                layout,
                magnet.strength,
                &directions,
                p,
                sensors,
                residuals,
                Refine::Both,
            )
        })
        .collect();
    Ok(BoundMap {
        layout,
        counts,
        steps,
        directions: directions.len(),
        points,
    })
}

/// The bound over the rig's tracked volume grid, with the tracker's sensor geometry and weights.
pub fn map(rig: &Rig, options: &MapOptions) -> Result<BoundMap, Invalid> {
    let tracker = magtrack_tracker::Tracker::new(rig);
    map_with(rig, tracker.sensors(), options)
}

/// Percentiles of a sigma over the grid (nearest rank; infinite where singular), m or rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// The median.
    pub p50: f64,
    /// The 90th percentile.
    pub p90: f64,
    /// The 99th percentile.
    pub p99: f64,
    /// The largest value.
    pub max: f64,
}

impl Percentiles {
    /// Of `values` (NaN counted as infinite); all NaN when empty.
    pub fn of(values: impl Iterator<Item = f64>) -> Percentiles {
        let mut v: Vec<f64> = values
            .map(|x| if x.is_nan() { f64::INFINITY } else { x })
            .collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if v.is_empty() {
                return f64::NAN;
            }
            let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
            v[rank - 1]
        };
        Percentiles {
            p50: at(0.5),
            p90: at(0.9),
            p99: at(0.99),
            max: at(1.0),
        }
    }
}

/// How much of the tracked volume meets the targets.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The position target, m.
    pub target: f64,
    /// Share of the grid points (each the centre of an equal cell: the volume share) with
    /// sigma_position <= target.
    pub covered_fraction: f64,
    /// The angle target, rad, when the direction is estimated.
    pub angle_target: Option<f64>,
    /// Share with sigma_direction <= angle_target, when the direction is estimated.
    pub angle_covered_fraction: Option<f64>,
    /// Grid points evaluated.
    pub points: usize,
    /// Grid points per axis (as [`BoundMap::counts`]).
    pub counts: [usize; 3],
    /// The grid's step per axis, m (as [`BoundMap::steps`]).
    pub steps: [f64; 3],
    /// Directions sampled per point before the worst case is refined (as
    /// [`BoundMap::directions`]).
    pub directions: usize,
    /// Whether the magnet's direction is among the mapped states.
    pub direction_estimated: bool,
    /// Points where the bound is singular (not covered).
    pub singular: usize,
    /// Of sigma_position, m.
    pub sigma_position: Percentiles,
    /// Of sigma_direction, rad, when the direction is estimated.
    pub sigma_direction: Option<Percentiles>,
    /// The points of largest sigma_position, worst first.
    pub worst: Vec<PointBound>,
}

impl BoundMap {
    /// Whether the direction is among the mapped states.
    pub fn direction_estimated(&self) -> bool {
        self.layout.magnet(0).direction
    }

    /// Share of the points with sigma_position <= `target` (m).
    pub fn covered_fraction(&self, target: f64) -> f64 {
        fraction(self.points.iter().map(|p| p.sigma_position), target)
    }

    /// Share of the points with sigma_direction <= `target` (rad); None when not estimated.
    pub fn angle_covered_fraction(&self, target: f64) -> Option<f64> {
        self.direction_estimated().then(|| {
            fraction(
                self.points
                    .iter()
                    .map(|p| p.sigma_direction.unwrap_or(f64::INFINITY)),
                target,
            )
        })
    }

    /// The summary against `target` (m) and `angle_target` (rad, used when the direction is
    /// estimated), with the `worst` points of largest sigma_position.
    pub fn summary(&self, target: f64, angle_target: f64, worst: usize) -> Summary {
        let direction = self.direction_estimated();
        let mut sorted: Vec<PointBound> = self.points.clone();
        sorted.sort_by(|a, b| {
            let key = |p: &PointBound| {
                if p.sigma_position.is_nan() {
                    f64::INFINITY
                } else {
                    p.sigma_position
                }
            };
            key(b).total_cmp(&key(a))
        });
        sorted.truncate(worst);
        Summary {
            target,
            covered_fraction: self.covered_fraction(target),
            angle_target: direction.then_some(angle_target),
            angle_covered_fraction: self.angle_covered_fraction(angle_target),
            points: self.points.len(),
            counts: self.counts,
            steps: self.steps,
            directions: self.directions,
            direction_estimated: direction,
            singular: self.points.iter().filter(|p| !p.determined()).count(),
            sigma_position: Percentiles::of(self.points.iter().map(|p| p.sigma_position)),
            sigma_direction: direction.then(|| {
                Percentiles::of(
                    self.points
                        .iter()
                        .map(|p| p.sigma_direction.unwrap_or(f64::INFINITY)),
                )
            }),
            worst: sorted,
        }
    }
}

/// Share of `values` at or below `target` (NaN and infinity never are).
fn fraction(values: impl Iterator<Item = f64>, target: f64) -> f64 {
    let (mut n, mut covered) = (0usize, 0usize);
    for v in values {
        n += 1;
        if v <= target {
            covered += 1;
        }
    }
    if n == 0 {
        0.0
    } else {
        covered as f64 / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_puts_one_point_at_the_centre_of_each_cell() {
        let (counts, steps, points) = grid(
            &Vector3::new(-0.15, -0.15, 0.05),
            &Vector3::new(0.15, 0.15, 0.35),
            0.01,
        )
        .unwrap();
        assert_eq!(counts, [30, 30, 30]);
        assert!(steps.iter().all(|s| (s - 0.01).abs() < 1e-12));
        assert_eq!(points.len(), 27_000);
        assert!((points[0] - Vector3::new(-0.145, -0.145, 0.055)).norm() < 1e-12);
        assert!((points[26_999] - Vector3::new(0.145, 0.145, 0.345)).norm() < 1e-12);
        // A spacing that does not divide the extent: cells no larger than it.
        let (counts, steps, _) =
            grid(&Vector3::zeros(), &Vector3::new(0.1, 0.0, 0.25), 0.04).unwrap();
        assert_eq!(counts, [3, 1, 7]);
        assert!(steps[0] <= 0.04 && steps[2] <= 0.04);
        assert!(grid(&Vector3::zeros(), &Vector3::repeat(1.0), 0.0).is_err());
        assert!(grid(&Vector3::zeros(), &Vector3::repeat(1.0), 1e-4).is_err());
        assert!(grid(&Vector3::repeat(1.0), &Vector3::zeros(), 0.1).is_err());
    }

    #[test]
    fn the_fibonacci_directions_are_unit_and_balanced() {
        for n in [1, 2, 26, 100] {
            let d = fibonacci_sphere(n);
            assert_eq!(d.len(), n);
            assert!(d.iter().all(|u| (u.norm() - 1.0).abs() < 1e-12));
            let mean: Vector3<f64> = d.iter().sum::<Vector3<f64>>() / n as f64;
            assert!(mean.norm() < 2.0 / n as f64, "{n}: {mean}");
        }
        // Spread: no two of 26 closer than 25 degrees.
        let d = fibonacci_sphere(26);
        for (i, a) in d.iter().enumerate() {
            for b in &d[i + 1..] {
                assert!(a.angle(b) > 25f64.to_radians(), "{a} {b}");
            }
        }
    }

    #[test]
    fn percentiles_and_fractions_count_singular_points_as_not_covered() {
        let values = [
            1.0,
            2.0,
            f64::INFINITY,
            f64::NAN,
            3.0,
            4.0,
            5.0,
            6.0,
            7.0,
            8.0,
        ];
        let p = Percentiles::of(values.iter().copied());
        assert_eq!(p.p50, 5.0);
        assert_eq!(p.p90, f64::INFINITY);
        assert_eq!(p.max, f64::INFINITY);
        assert_eq!(fraction(values.iter().copied(), 4.0), 0.4);
        assert_eq!(fraction(values.iter().copied(), f64::MAX), 0.8);
    }
}
