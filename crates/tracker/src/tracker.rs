//! The tracker: one solve per frame, warm-started from the last good pose as in the seed study.
//! A pose is reported converged only when the gate says the data support it (chi-square,
//! workspace, keep-out); otherwise the tracker acquires afresh from a grid over the workspace,
//! and if nothing there passes either, the pose is reported `rejected`. A solve that failed
//! outright does not carry its estimate forward: the next one starts from the initial guess. The rig's calibration
//! stages correct each reading and refine the geometry the tracker assumes.

use crate::gate::{Gate, Verdict};
use crate::pose_problem::PoseProblem;
use crate::problem::{SensorGeometry, SIGMA_FLOOR};
use crate::state::{DirectionChart, Layout};
use magtrack_core::rig::Rig;
use magtrack_core::{Calibrator, Geometry, NoiseModel, Pose, Termination, Workspace};
use nalgebra::{Matrix3, Vector3};

pub struct Tracker<'r> {
    rig: &'r Rig,
    stages: Vec<Box<dyn Calibrator>>,
    sensors: Vec<SensorGeometry>,
    /// Moment vector the tracker assumes (after calibration), A m^2: the fixed direction and
    /// strength, and the scale of the strength parameter.
    moment: Vector3<f64>,
    /// The states estimated besides position.
    layout: Layout,
    /// The moment's direction and strength now: fixed, or the last estimate.
    direction: Vector3<f64>,
    strength: f64,
    /// The background now (rig frame, T): the last estimate, or zero when not estimated (a
    /// background stage subtracts it instead).
    background: Vector3<f64>,
    /// Parameters of one solve (reused; at most 9).
    x: [f64; 9],
    /// Magnet centre minus the tracked point, m.
    magnet_offset: Vector3<f64>,
    corrected: Vec<(usize, Vector3<f64>)>,
    /// Per sensor (rig order): full scale, T, if the rig gives one.
    ranges: Vec<Option<f64>>,
    /// Per sensor: readings dropped before the solve (not finite, or at or beyond full scale).
    dropped: Vec<u64>,
    workspace: Workspace,
    initial_guess: Vector3<f64>,
    guess: Vector3<f64>,
    gate: Gate,
    /// Frames acquisition ran on, and those it recovered.
    acquisitions: u64,
    recovered: u64,
}

impl<'r> Tracker<'r> {
    /// A tracker on the rig's nominal geometry and noise model, with its calibration stages.
    pub fn new(rig: &'r Rig) -> Self {
        let stages = rig.calibration.iter().map(|c| c.instance()).collect();
        Tracker::build(rig, stages)
    }

    /// A tracker that ignores the rig's calibration (for before/after comparisons).
    pub fn uncalibrated(rig: &'r Rig) -> Self {
        Tracker::build(rig, Vec::new())
    }

    fn build(rig: &'r Rig, stages: Vec<Box<dyn Calibrator>>) -> Self {
        let mut geometry = Geometry::of_rig(rig);
        for stage in &stages {
            stage.adjust(&mut geometry);
        }
        let sensors = geometry
            .sensors
            .iter()
            .zip(&rig.sensors)
            .map(|(pose, spec)| SensorGeometry {
                position: pose.position,
                rig_to_sensor: pose.rotation.transpose(),
                weight: 1.0 / spec.noise.sigma().max(SIGMA_FLOOR),
            })
            .collect::<Vec<_>>();
        let initial_guess = rig.initial_guess();
        // The rig checked the list when it loaded; position alone if it could not say more.
        let layout = Layout::of(&rig.tracking.estimate).unwrap_or(Layout::POSITION);
        Tracker {
            rig,
            stages,
            workspace: Workspace::new(layout.dim(), 3 * sensors.len()),
            corrected: Vec::with_capacity(sensors.len()),
            ranges: rig.sensors.iter().map(|s| s.range).collect(),
            dropped: vec![0; sensors.len()],
            sensors,
            moment: geometry.moment,
            layout,
            direction: geometry.moment.normalize(),
            strength: geometry.moment.norm(),
            background: Vector3::zeros(),
            x: [0.0; 9],
            magnet_offset: geometry.magnet_offset,
            initial_guess,
            guess: initial_guess,
            gate: Gate::of_rig(rig, layout.dim()),
            acquisitions: 0,
            recovered: 0,
        }
    }

    /// Weights the sensors by other noise models (rig order) than the rig's.
    pub fn with_noise(mut self, noise: &[NoiseModel]) -> Self {
        for (sensor, n) in self.sensors.iter_mut().zip(noise) {
            sensor.weight = 1.0 / n.sigma().max(SIGMA_FLOOR);
        }
        self
    }

    pub fn sensors(&self) -> &[SensorGeometry] {
        &self.sensors
    }

    /// The moment vector the tracker assumes (after calibration), A m^2.
    pub fn moment(&self) -> Vector3<f64> {
        self.moment
    }

    /// The calibration stages in use, in order.
    pub fn stages(&self) -> &[Box<dyn Calibrator>] {
        &self.stages
    }

    /// Per sensor (rig order): readings dropped so far as not finite or at or beyond the
    /// sensor's range (saturated).
    pub fn dropped(&self) -> &[u64] {
        &self.dropped
    }

    /// Where the next solve starts.
    pub fn guess(&self) -> Vector3<f64> {
        self.guess
    }

    /// Starts the next solve from `guess`.
    pub fn set_guess(&mut self, guess: Vector3<f64>) {
        self.guess = guess;
    }

    /// Offers a raw sample to the stages that learn from the stream (a background window), each
    /// seeing it as the stages before it correct it. Returns true when one consumed it: it then
    /// belongs to no frame.
    pub fn observe(&mut self, sensor: usize, t: f64, raw: &Vector3<f64>) -> bool {
        let mut field = *raw;
        for stage in &mut self.stages {
            if stage.observe(sensor, t, &field) {
                return true;
            }
            stage.correct(sensor, &mut field);
        }
        false
    }

    /// Solves one frame of raw readings (sensor index, field in that sensor's frame, T): each is
    /// corrected by the calibration stages first. A reading that is not finite, or has a
    /// component at or beyond its sensor's range (saturated), is dropped and counted; a frame
    /// left with none is not solved and says so (`no_readings`).
    pub fn track(&mut self, t: f64, readings: &[(usize, Vector3<f64>)]) -> Pose {
        self.corrected.clear();
        for &(sensor, mut field) in readings {
            let finite = field.iter().all(|v| v.is_finite());
            let in_range = self.ranges[sensor].is_none_or(|range| field.amax() < range);
            if !(finite && in_range) {
                self.dropped[sensor] += 1;
                continue;
            }
            for stage in &self.stages {
                stage.correct(sensor, &mut field);
            }
            self.corrected.push((sensor, field));
        }
        if self.corrected.is_empty() {
            return Pose {
                t,
                position: Vector3::from_element(f64::NAN),
                covariance: Matrix3::from_element(f64::NAN),
                direction: self.direction,
                strength: self.strength,
                background: self.background,
                sigma_direction: f64::NAN,
                sigma_strength: f64::NAN,
                sigma_background: Vector3::from_element(f64::NAN),
                cost: f64::NAN,
                iterations: 0,
                status: Termination::NoReadings,
                acquired: false,
            };
        }
        let warm = self.solve_from(self.guess, self.direction);
        let readings = self.corrected.len();
        let verdict = self.verdict(&warm, readings);
        let (best, acquired) = if verdict == Verdict::Supported {
            (Some(warm), false)
        } else {
            // The warm start failed or landed where the data do not support it: search the
            // workspace, and keep the supported solution that fits best.
            self.acquisitions += 1;
            let mut best: Option<Candidate> = None;
            // Every start along the last axis first. With the axis estimated and none of those
            // supported, every start again along each of the six axis directions: a solve turns
            // the axis by less than 90 degrees from where it starts.
            let turns = if self.layout.direction { 7 } else { 1 };
            for turn in 0..turns {
                let direction = match turn {
                    0 => self.direction,
                    t => {
                        let sign = if t % 2 == 0 { -1.0 } else { 1.0 };
                        Vector3::ith((t - 1) / 2, sign)
                    }
                };
                for k in 0..self.gate.starts().len() {
                    let candidate = self.solve_from(self.gate.starts()[k], direction);
                    if self.verdict(&candidate, readings) == Verdict::Supported
                        && best.is_none_or(|b| candidate.cost < b.cost)
                    {
                        best = Some(candidate);
                    }
                }
                if best.is_some() {
                    break;
                }
            }
            self.recovered += best.is_some() as u64;
            (best, true)
        };
        let (chosen, status) = match best {
            Some(c) => (c, c.termination),
            // Nothing the data support: say so, with the warm solve's numbers for inspection.
            None if warm.termination.is_success() => (warm, Termination::Rejected),
            None => (warm, warm.termination),
        };
        // A converged solve is where the next frame starts, even one the gate refused (a
        // misfit, or at the workspace's edge): the gate checks the next frame's result again.
        // A solve that failed outright starts the next frame afresh.
        if chosen.termination.is_success() {
            self.guess = chosen.magnet;
            self.direction = chosen.direction;
            self.strength = chosen.strength;
            self.background = chosen.background;
        } else {
            self.guess = self.initial_guess;
            self.direction = self.nominal_direction();
            self.strength = self.moment.norm();
            self.background = Vector3::zeros();
        }
        Pose {
            t,
            position: chosen.magnet - self.magnet_offset,
            covariance: chosen.covariance,
            direction: chosen.direction,
            strength: chosen.strength,
            background: chosen.background,
            sigma_direction: chosen.sigma_direction,
            sigma_strength: chosen.sigma_strength,
            sigma_background: chosen.sigma_background,
            cost: chosen.cost,
            iterations: chosen.iterations,
            status,
            acquired,
        }
    }

    fn nominal_direction(&self) -> Vector3<f64> {
        self.moment.normalize()
    }

    /// The states the tracker estimates besides position.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// One solve of the current frame from a magnet at `start` with its moment along
    /// `direction` and of the current strength.
    fn solve_from(&mut self, start: Vector3<f64>, direction: Vector3<f64>) -> Candidate {
        let layout = self.layout;
        let mut problem = PoseProblem {
            model: self.rig.magnet.model.as_ref(),
            layout,
            chart: DirectionChart::at(&direction),
            strength: self.moment.norm(),
            background: Vector3::zeros(),
            sensors: &self.sensors,
            readings: &self.corrected,
        };
        let n = layout.dim();
        let x = &mut self.x[..n];
        problem.parameters(&start, self.strength, &self.background, x);
        let report = self.rig.solver.solve(&mut problem, x, &mut self.workspace);
        let magnet = Vector3::new(x[0], x[1], x[2]);
        let (direction, strength) = (problem.direction(x), problem.strength_at(x));
        let background = problem.background_at(x);
        let finite = x.iter().all(|v| v.is_finite());
        let c = self.workspace.covariance();
        let covariance = if report.has_covariance {
            Matrix3::from_fn(|i, j| c[i * n + j])
        } else {
            Matrix3::from_element(f64::NAN)
        };
        // At the estimate the chart's coordinates are small angles along e1, e2 (exactly so
        // at its centre), so the direction's 1-sigma angle is the root of the block's trace.
        let block = |i: usize, k: usize| {
            if report.has_covariance {
                (0..k).map(|d| c[(i + d) * n + i + d]).sum::<f64>().sqrt()
            } else {
                f64::NAN
            }
        };
        Candidate {
            magnet,
            covariance,
            direction,
            strength,
            sigma_direction: layout.direction_index().map_or(f64::NAN, |i| block(i, 2)),
            sigma_strength: layout
                .strength_index()
                .map_or(f64::NAN, |i| block(i, 1) * self.moment.norm()),
            background,
            sigma_background: layout
                .background_index()
                .map_or(Vector3::from_element(f64::NAN), |i| {
                    Vector3::from_fn(|c, _| block(i + c, 1) * crate::state::BACKGROUND_UNIT)
                }),
            cost: report.cost,
            iterations: report.iterations,
            termination: if finite {
                report.termination
            } else {
                Termination::NumericalFailure
            },
        }
    }

    /// Whether a solve converged to a pose the data support.
    fn verdict(&self, c: &Candidate, readings: usize) -> Verdict {
        if !c.termination.is_success() {
            return Verdict::Misfit;
        }
        self.gate.check(
            &c.magnet,
            c.cost,
            readings,
            self.sensors.iter().map(|s| s.position),
        )
    }

    /// Frames whose first solve the gate refused, so that acquisition ran, and of those the
    /// ones it recovered.
    pub fn acquisitions(&self) -> (u64, u64) {
        (self.acquisitions, self.recovered)
    }

    /// The gate poses pass (chi-square, workspace, keep-out).
    pub fn gate(&self) -> &Gate {
        &self.gate
    }
}

/// One solve's outcome, kept while acquisition compares them.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    magnet: Vector3<f64>,
    /// Position block of the solve's covariance, m^2.
    covariance: Matrix3<f64>,
    direction: Vector3<f64>,
    strength: f64,
    /// 1-sigma of the direction (rad) and strength (A m^2); NaN when not estimated.
    sigma_direction: f64,
    sigma_strength: f64,
    /// The background, T, and its 1-sigma per axis (NaN when not estimated).
    background: Vector3<f64>,
    sigma_background: Vector3<f64>,
    cost: f64,
    iterations: u32,
    termination: Termination,
}
