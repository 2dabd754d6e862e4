//! Sensor placement: where N sensors go on a mounting so that the bound map covers the most of
//! the tracked volume.
//!
//! Every [`Mount`] is a surface (or line) around the tracked volume box grown by a clearance, and each
//! sensor's place on it is one or two numbers in [0, 1] ([`Mount::place`]). The search climbs
//! [`Objective::score`], the covered fraction on a sample of the grid plus a small term in the mean log
//! bound (smooth where the fraction is flat), from the best of a regular layout and a few random
//! ones (a fixed seed), by a pattern search: each parameter in turn stepped up and down, the step
//! halved when no step improves. The figure to quote is then the full grid's ([`crate::map_with`]).
//!
//! Orientations are not searched: the sensors are three-axis with the same noise on each axis,
//! so turning one rotates its residuals and leaves its Fisher information, and the bound,
//! unchanged. The written rig has them unrotated. (With a scale residual, whose variance is per
//! sensor axis, the bound does depend on the turn; the search still leaves sensors unrotated.)

use crate::{directions_for, grid, mapped_layout, worst_bound_at, MapOptions, Refine, Residuals};
use magtrack_core::{FieldModel, Invalid, Rig, SensorPose};
use magtrack_tracker::state::Layout;
use magtrack_tracker::WeightedSensor;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::Arc;

/// Where sensors may go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mount {
    /// The plane under the tracked volume (one-sided, as an ultrasound bed needs): the bottom face of
    /// the grown box.
    Plane,
    /// A horizontal ring around the tracked volume's vertical axis, its radius the tracked volume's
    /// footprint's circumscribed radius plus the clearance; each sensor at its own angle and at
    /// its own height within the tracked volume's height.
    Ring,
    /// The twelve edges of the grown box.
    Frame,
    /// The six faces of the grown box.
    Box,
}

impl Mount {
    /// Every mount, in the order their names are listed.
    pub const ALL: [Mount; 4] = [Mount::Plane, Mount::Ring, Mount::Frame, Mount::Box];

    /// The mount's name as a command line gives it (plane, ring, frame, box).
    pub fn name(self) -> &'static str {
        match self {
            Mount::Plane => "plane",
            Mount::Ring => "ring",
            Mount::Frame => "frame",
            Mount::Box => "box",
        }
    }

    /// The mount named `name` (plane, ring, frame, box).
    pub fn from_name(name: &str) -> Option<Mount> {
        Mount::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Parameters per sensor.
    pub fn parameters(self) -> usize {
        match self {
            Mount::Frame => 1,
            _ => 2,
        }
    }

    /// Whether parameter `k` of a sensor wraps around (an angle, a walk along the edges).
    fn periodic(self, k: usize) -> bool {
        match self {
            Mount::Plane => false,
            Mount::Ring | Mount::Box => k == 0,
            Mount::Frame => true,
        }
    }

    /// The place of one sensor with parameters `p` (each in [0, 1]) on the mount around `space`.
    pub fn place(self, space: &Space, p: &[f64]) -> Vector3<f64> {
        let (lo, hi) = (space.grown_min(), space.grown_max());
        let centre = (space.min + space.max) / 2.0;
        match self {
            Mount::Plane => Vector3::new(
                lo.x + p[0] * (hi.x - lo.x),
                lo.y + p[1] * (hi.y - lo.y),
                lo.z,
            ),
            Mount::Ring => {
                let half = (space.max - space.min) / 2.0;
                let radius = half.x.hypot(half.y) + space.clearance;
                let angle = std::f64::consts::TAU * p[0];
                Vector3::new(
                    centre.x + radius * angle.cos(),
                    centre.y + radius * angle.sin(),
                    space.min.z + p[1] * (space.max.z - space.min.z),
                )
            }
            Mount::Frame => {
                // Twelve edges: four along x, four along y, four along z; p walks them in turn.
                let t = (p[0].rem_euclid(1.0) * 12.0).min(12.0 - 1e-12);
                let edge = t.floor() as usize;
                let s = t - edge as f64;
                let axis = edge / 4;
                let corner = edge % 4;
                let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
                let mut v = Vector3::zeros();
                v[axis] = lo[axis] + s * (hi[axis] - lo[axis]);
                v[a] = if corner & 1 == 0 { lo[a] } else { hi[a] };
                v[b] = if corner & 2 == 0 { lo[b] } else { hi[b] };
                v
            }
            Mount::Box => {
                // A direction from the centre (azimuth, cos of the polar angle), out to the face.
                let z = 1.0 - 2.0 * p[1];
                let r = (1.0 - z * z).max(0.0).sqrt();
                let phi = std::f64::consts::TAU * p[0];
                let d = Vector3::new(r * phi.cos(), r * phi.sin(), z);
                let half = (hi - lo) / 2.0;
                let reach = (0..3)
                    .filter(|&i| d[i].abs() > 1e-12)
                    .map(|i| half[i] / d[i].abs())
                    .fold(f64::INFINITY, f64::min);
                centre + d * reach
            }
        }
    }

    /// The regular starting layout of `n` sensors: a near-square grid on the plane, even angles
    /// at mid-height on the ring, even steps along the frame's edges, Fibonacci-sphere
    /// directions on the box.
    pub fn regular(self, n: usize) -> Vec<f64> {
        let mut p = Vec::with_capacity(n * self.parameters());
        match self {
            Mount::Plane => {
                let cols = (n as f64).sqrt().ceil().max(1.0) as usize;
                let rows = n.div_ceil(cols);
                for k in 0..n {
                    let (i, j) = (k % cols, k / cols);
                    // The last row's sensors spread over its width.
                    let in_row = if j + 1 == rows { n - j * cols } else { cols };
                    p.push((i as f64 + 0.5) / in_row as f64);
                    p.push((j as f64 + 0.5) / rows as f64);
                }
            }
            Mount::Ring => {
                for k in 0..n {
                    p.push(k as f64 / n as f64);
                    p.push(0.5);
                }
            }
            Mount::Frame => {
                for k in 0..n {
                    // Off the corners: a half step in.
                    p.push((k as f64 + 0.5) / n as f64);
                }
            }
            Mount::Box => {
                for d in crate::fibonacci_sphere(n) {
                    let u = d.y.atan2(d.x) / std::f64::consts::TAU;
                    p.push(u.rem_euclid(1.0));
                    p.push((1.0 - d.z) / 2.0);
                }
            }
        }
        p
    }
}

/// The tracked volume box and how far the mount keeps from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Space {
    /// The tracked volume's lowest corner, m, rig frame.
    pub min: Vector3<f64>,
    /// The tracked volume's highest corner, m, rig frame.
    pub max: Vector3<f64>,
    /// m, the mount's distance from the tracked volume box.
    pub clearance: f64,
}

impl Space {
    /// The rig's tracked volume (`[tracking.volume]`), with the mount `clearance` m from it.
    pub fn of_rig(rig: &Rig, clearance: f64) -> Space {
        Space {
            min: rig.tracking.volume.lo(),
            max: rig.tracking.volume.hi(),
            clearance,
        }
    }

    fn grown_min(&self) -> Vector3<f64> {
        self.min.add_scalar(-self.clearance)
    }

    fn grown_max(&self) -> Vector3<f64> {
        self.max.add_scalar(self.clearance)
    }
}

/// What the search scores a layout with: the bound at a sample of the grid's points, the worst
/// over a few directions, against a target.
pub struct Objective {
    model: Arc<dyn FieldModel>,
    layout: Layout,
    strength: f64,
    directions: Vec<Vector3<f64>>,
    points: Vec<Vector3<f64>>,
    /// m.
    pub target: f64,
    /// 1 / sigma of the sensors placed, 1/T (the rig's first sensor's).
    pub weight: f64,
    /// Calibration residuals folded into the sensors' noise (none by default).
    pub residuals: Residuals,
}

/// A layout's score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score {
    /// Share of the grid points with sigma_position <= target.
    pub covered: f64,
    /// What the search maximises: `covered`, plus less than one point's share (0.5 / n of n
    /// points) times how far the mean of ln(sigma / target) (clamped to +-ln 1000) lies below its
    /// clamp. One more covered point therefore outweighs any change of the mean log term, which
    /// only orders layouts that cover the same points' count, and lets the score climb where no
    /// point crosses the target.
    pub value: f64,
}

impl Score {
    /// The score of a layout whose points have position sigmas `sigmas` (m; infinite where
    /// singular) against `target` (m).
    pub fn of(sigmas: impl Iterator<Item = f64>, target: f64) -> Score {
        // ln(sigma / target) is taken within +-ln 1000, a singular point at the clamp.
        let clamp = 1000f64.ln();
        let (mut n, mut covered, mut log_sum) = (0usize, 0usize, 0.0);
        for s in sigmas {
            n += 1;
            covered += usize::from(s <= target);
            log_sum += if s.is_finite() {
                (s / target).ln().clamp(-clamp, clamp)
            } else {
                clamp
            };
        }
        let n = n.max(1) as f64;
        let mean_log = log_sum / n;
        let covered = covered as f64 / n;
        Score {
            covered,
            value: covered + 0.5 / n * (clamp - mean_log) / (2.0 * clamp),
        }
    }
}

impl Objective {
    /// On `sample` points drawn (with `seed`, without repeats) from the rig's tracked volume grid of
    /// `options` (all of them when it has no more), the worst over `options.directions`; the
    /// rig's magnet, states and first sensor's noise; against `target` (m). A sample of the
    /// full grid estimates the full grid's covered fraction without bias, where a coarser grid
    /// of cell centres misses the tracked volume's rim, where the bound is worst.
    pub fn new(
        rig: &Rig,
        options: &MapOptions,
        sample: usize,
        seed: u64,
        target: f64,
    ) -> Result<Objective, Invalid> {
        let layout = mapped_layout(rig)?;
        let space = Space::of_rig(rig, 0.0);
        let (_, _, mut points) = grid(&space.min, &space.max, options.spacing)?;
        if sample < points.len() {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // A partial Fisher-Yates shuffle: the first `sample` are a uniform draw.
            for i in 0..sample {
                let j = rng.random_range(i..points.len());
                points.swap(i, j);
            }
            points.truncate(sample);
        }
        let tracker = magtrack_tracker::Tracker::new(rig);
        let weight = tracker
            .sensors()
            .first()
            .map(|s| s.weight)
            .ok_or_else(|| Invalid::new("sensors", 0, "the rig has no sensor to copy"))?;
        Ok(Objective {
            model: rig.magnets[0].model.clone(),
            layout,
            strength: rig.magnets[0].strength,
            directions: directions_for(rig, layout, options.directions)?,
            points,
            target,
            weight,
            residuals: Residuals::default(),
        })
    }

    /// Unrotated sensors of the objective's weight at `positions`.
    pub fn sensors(&self, positions: &[Vector3<f64>]) -> Vec<WeightedSensor> {
        positions
            .iter()
            .map(|p| WeightedSensor::new(SensorPose::at(*p), self.weight))
            .collect()
    }

    /// Points on the grid.
    pub fn points(&self) -> usize {
        self.points.len()
    }

    /// The score of sensors at `positions`: each point's bound the worst over every axis when
    /// the direction is estimated (the sample of directions, refined).
    pub fn score(&self, positions: &[Vector3<f64>]) -> Score {
        let sensors = self.sensors(positions);
        let model = self.model.as_ref();
        let sigmas: Vec<f64> = self
            .points
            .par_iter()
            .map(|p| {
                worst_bound_at(
                    model,
                    self.layout,
                    self.strength,
                    &self.directions,
                    p,
                    &sensors,
                    &self.residuals,
                    Refine::Position,
                )
                .sigma_position
            })
            .collect();
        Score::of(sigmas.into_iter(), self.target)
    }
}

/// How the search runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchOptions {
    /// The mount the sensors are placed on (default the box).
    pub mount: Mount,
    /// m.
    pub clearance: f64,
    /// Random layouts tried beside the regular one before the climbs.
    pub restarts: usize,
    /// Climbs: from the regular layout and from the best `climbs - 1` random ones.
    pub climbs: usize,
    /// The most scores the climb takes (the restarts' among them).
    pub evaluations: usize,
    /// The smallest step (in the unit parameters) the climb halves down to.
    pub min_step: f64,
    /// Seed of the random layouts and of each climb's order of parameters (climb k takes
    /// `seed + k`).
    pub seed: u64,
}

impl Default for SearchOptions {
    fn default() -> Self {
        SearchOptions {
            mount: Mount::Box,
            clearance: 0.05,
            restarts: 32,
            climbs: 4,
            evaluations: 4000,
            min_step: 1.0 / 512.0,
            seed: 1,
        }
    }
}

/// A layout: the unit parameters, the places they give and their score.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Each sensor's place on the mount, [`Mount::parameters`] numbers in [0, 1] per sensor,
    /// sensor after sensor.
    pub parameters: Vec<f64>,
    /// The sensors' positions the parameters give, m, rig frame.
    pub positions: Vec<Vector3<f64>>,
    /// The layout's score against the objective.
    pub score: Score,
}

/// What the search found.
#[derive(Debug, Clone, PartialEq)]
pub struct Found {
    /// The regular layout the search compares against.
    pub regular: Candidate,
    /// The best-scored layout found (the regular one when nothing beat it).
    pub best: Candidate,
    /// Scores spent in all: the regular layout, the random ones and the climbs.
    pub evaluations: usize,
}

/// What the search tells a watcher after each score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Sensors being placed.
    pub sensors: usize,
    /// Scores spent so far.
    pub evaluations: usize,
    /// The search's budget of scores.
    pub budget: usize,
    /// The best score so far.
    pub best: Score,
    /// The current climb's step, in the unit parameters.
    pub step: f64,
}

/// One climb of the pattern search: the best layout so far, the step, the scores spent.
pub struct Search<'a> {
    objective: &'a Objective,
    space: Space,
    options: SearchOptions,
    n: usize,
    /// The best layout of this climb so far.
    pub best: Candidate,
    /// The step, in the unit parameters, each parameter is moved by (0.25 at the start, halved
    /// after a sweep that improved nothing).
    pub step: f64,
    /// Scores this climb has spent, its start's among them.
    pub evaluations: usize,
    rng: ChaCha8Rng,
}

impl<'a> Search<'a> {
    fn candidate(&mut self, parameters: Vec<f64>) -> Candidate {
        let positions = positions(self.options.mount, &self.space, &parameters);
        let score = self.objective.score(&positions);
        self.evaluations += 1;
        Candidate {
            parameters,
            positions,
            score,
        }
    }

    /// Starts from `parameters`.
    pub fn from(
        objective: &'a Objective,
        space: Space,
        options: SearchOptions,
        parameters: Vec<f64>,
    ) -> Search<'a> {
        let n = parameters.len() / options.mount.parameters();
        let mut search = Search {
            objective,
            space,
            options,
            n,
            best: Candidate {
                parameters: Vec::new(),
                positions: Vec::new(),
                score: Score {
                    covered: 0.0,
                    value: f64::NEG_INFINITY,
                },
            },
            step: 0.25,
            evaluations: 0,
            rng: ChaCha8Rng::seed_from_u64(options.seed),
        };
        search.best = search.candidate(parameters);
        search
    }

    /// One sweep: every parameter in a random order stepped up, then down, by the step, each
    /// improvement kept; the step halved when none improved. Returns whether anything improved.
    pub fn step(&mut self, progress: &mut dyn FnMut(&Progress)) -> bool {
        let mount = self.options.mount;
        let per = mount.parameters();
        let mut order: Vec<usize> = (0..self.best.parameters.len()).collect();
        for i in (1..order.len()).rev() {
            let j = self.rng.random_range(0..=i);
            order.swap(i, j);
        }
        let mut improved = false;
        for k in order {
            if self.evaluations >= self.options.evaluations {
                break;
            }
            for sign in [1.0, -1.0] {
                let mut p = self.best.parameters.clone();
                let v = p[k] + sign * self.step;
                p[k] = if mount.periodic(k % per) {
                    v.rem_euclid(1.0)
                } else {
                    v.clamp(0.0, 1.0)
                };
                if p[k] == self.best.parameters[k] {
                    continue;
                }
                let c = self.candidate(p);
                progress(&Progress {
                    sensors: self.n,
                    evaluations: self.evaluations,
                    budget: self.options.evaluations,
                    best: self.best.score,
                    step: self.step,
                });
                if c.score.value > self.best.score.value {
                    self.best = c;
                    improved = true;
                    break;
                }
            }
        }
        if !improved {
            self.step /= 2.0;
        }
        improved
    }

    /// Whether the climb is over (the step under the smallest, or the budget spent).
    pub fn done(&self) -> bool {
        self.step < self.options.min_step || self.evaluations >= self.options.evaluations
    }
}

/// The places of all sensors for unit `parameters`.
pub fn positions(mount: Mount, space: &Space, parameters: &[f64]) -> Vec<Vector3<f64>> {
    parameters
        .chunks(mount.parameters())
        .map(|p| mount.place(space, p))
        .collect()
}

/// The best layout of `n` sensors the search finds on `options.mount` around the rig's tracked volume,
/// scored by `objective`: the regular layout and `restarts` random ones scored, then a climb
/// from the regular one and from each of the best `climbs - 1` random ones, the evaluation
/// budget shared among the climbs; `progress` is told after every score.
pub fn search(
    objective: &Objective,
    space: Space,
    n: usize,
    options: &SearchOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Found {
    let mount = options.mount;
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let first = Search::from(objective, space, *options, mount.regular(n));
    let regular = first.best.clone();
    let mut evaluations = first.evaluations;
    let mut starts: Vec<Candidate> = (0..options.restarts)
        .map(|_| {
            let p: Vec<f64> = (0..n * mount.parameters())
                .map(|_| rng.random::<f64>())
                .collect();
            let positions = positions(mount, &space, &p);
            let score = objective.score(&positions);
            evaluations += 1;
            Candidate {
                parameters: p,
                positions,
                score,
            }
        })
        .collect();
    starts.sort_by(|a, b| b.score.value.total_cmp(&a.score.value));
    starts.truncate(options.climbs.saturating_sub(1));
    let climbs = 1 + starts.len();
    let budget = options.evaluations.saturating_sub(evaluations) / climbs;
    let mut best = regular.clone();
    for (k, start) in std::iter::once(regular.clone()).chain(starts).enumerate() {
        let mut climb = Search::from(
            objective,
            space,
            SearchOptions {
                evaluations: budget.max(1),
                seed: options.seed.wrapping_add(k as u64),
                ..*options
            },
            start.parameters,
        );
        let done = evaluations;
        while !climb.done() {
            climb.step(&mut |p| {
                progress(&Progress {
                    evaluations: done + p.evaluations,
                    budget: options.evaluations,
                    best: if p.best.value > best.score.value {
                        p.best
                    } else {
                        best.score
                    },
                    ..*p
                })
            });
        }
        evaluations += climb.evaluations;
        if climb.best.score.value > best.score.value {
            best = climb.best;
        }
    }
    Found {
        regular,
        best,
        evaluations,
    }
}

/// Positions rounded to `quantum` (m), as a rig file writes them.
pub fn rounded(positions: &[Vector3<f64>], quantum: f64) -> Vec<Vector3<f64>> {
    positions
        .iter()
        .map(|p| p.map(|v| (v / quantum).round() * quantum + 0.0))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn space() -> Space {
        Space {
            min: Vector3::new(-0.15, -0.15, 0.05),
            max: Vector3::new(0.15, 0.15, 0.35),
            clearance: 0.05,
        }
    }

    #[test]
    fn every_mount_places_sensors_on_its_surface_outside_the_workspace() {
        let s = space();
        let (lo, hi) = (s.grown_min(), s.grown_max());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for mount in Mount::ALL {
            assert_eq!(Mount::from_name(mount.name()), Some(mount));
            for _ in 0..500 {
                let p: Vec<f64> = (0..mount.parameters()).map(|_| rng.random()).collect();
                let v = mount.place(&s, &p);
                // At least the clearance from the tracked volume box.
                let out =
                    Vector3::from_fn(|i, _| (s.min[i] - v[i]).max(v[i] - s.max[i]).max(0.0)).norm();
                assert!(out >= s.clearance - 1e-9, "{mount:?} {v}");
                let on_face = |i: usize| (v[i] - lo[i]).abs() < 1e-9 || (v[i] - hi[i]).abs() < 1e-9;
                let inside_box = (0..3).all(|i| v[i] >= lo[i] - 1e-9 && v[i] <= hi[i] + 1e-9);
                match mount {
                    Mount::Plane => assert!((v.z - lo.z).abs() < 1e-12 && inside_box),
                    Mount::Ring => {
                        let r = v.x.hypot(v.y);
                        assert!((r - (0.15f64.hypot(0.15) + 0.05)).abs() < 1e-9);
                        assert!(v.z >= s.min.z && v.z <= s.max.z);
                    }
                    Mount::Frame => {
                        assert!(inside_box);
                        assert!((0..3).filter(|&i| on_face(i)).count() >= 2, "{v}");
                    }
                    Mount::Box => {
                        assert!(inside_box);
                        assert!((0..3).any(on_face), "{v}");
                    }
                }
            }
            // The regular layout has the count asked for, parameters in [0, 1].
            for n in [1, 4, 7] {
                let p = mount.regular(n);
                assert_eq!(p.len(), n * mount.parameters());
                assert!(p.iter().all(|x| (0.0..=1.0).contains(x)));
            }
        }
        // The frame's walk reaches all eight corners' edges: its regular 12 sit mid-edge.
        let centre = (s.min + s.max) / 2.0;
        let mids = positions(Mount::Frame, &s, &Mount::Frame.regular(12));
        for v in &mids {
            let d = v - centre;
            assert_eq!((0..3).filter(|&i| d[i].abs() < 1e-9).count(), 1, "{v}");
        }
    }

    #[test]
    fn one_covered_point_outweighs_any_change_of_the_mean_log_bound() {
        let target = 2e-3;
        // 1000 points: every sigma 10 % lower against one more point covered, all others up to
        // 1000 times worse.
        let base: Vec<f64> = (0..1000).map(|k| 2.5e-3 + 1e-6 * k as f64).collect();
        let lower = Score::of(base.iter().map(|s| 0.9 * s), target);
        let mut one_more = base.iter().map(|s| s * 1000.0).collect::<Vec<_>>();
        one_more[0] = target;
        let one_more = Score::of(one_more.into_iter(), target);
        assert_eq!((lower.covered, one_more.covered), (0.0, 0.001));
        assert!(one_more.value > lower.value, "{one_more:?} vs {lower:?}");
        // With the same points covered, lower sigmas score higher: the score still climbs.
        let same = Score::of(base.iter().copied(), target);
        assert!(lower.value > same.value && same.covered == lower.covered);
        // A singular point is at the clamp, as bad as a point 1000 times the target.
        let singular = Score::of([f64::INFINITY, 1.0].into_iter(), target);
        let far = Score::of([2.0, 1.0].into_iter(), target);
        assert_eq!(singular, far);
    }
}
