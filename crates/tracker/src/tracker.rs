//! The tracker: one joint solve of every magnet per frame, warm-started from the last good pose
//! as in the seed study. A pose is reported converged only when the gate says the data support
//! it (chi-square, tracked volume, keep-out); otherwise the tracker acquires afresh from a grid over
//! the tracked volume, one magnet at a time, and if nothing there passes either, the poses are
//! reported `rejected`. A solve that failed outright does not carry its estimate forward: the
//! next one starts from the initial guesses. The rig's calibration stages correct each reading
//! and refine the geometry the tracker assumes.

use crate::estimator::Estimator;
use crate::gate::{Gate, Verdict};
use crate::holder;
use crate::pose_problem::{KeptTerm, LentTerms, PoseProblem};
use crate::state::{
    transport_covariance, DirectionChart, Layout, BACKGROUND_UNIT, MAX_MAGNETS, MAX_PARAMETERS,
};
use crate::weighted_sensor::{weight_of, WeightedSensor, SIGMA_FLOOR};
use magtrack_core::rig::Rig;
use magtrack_core::tracking::GateConfig;
use magtrack_core::{
    Calibrator, Geometry, NoiseModel, Pose, SensorReading, SolverInstance, StateCovariance,
    Termination,
};
use nalgebra::{Matrix3, Vector3};
use outliers::Outliers;

pub mod outliers;

/// One magnet as the tracker holds it between frames (the last estimate, or fixed values).
#[derive(Debug, Clone, Copy, PartialEq)]
struct MagnetNow {
    /// Magnet centre, m, rig frame.
    position: Vector3<f64>,
    direction: Vector3<f64>,
    strength: f64,
}

const NO_MAGNET: MagnetNow = MagnetNow {
    position: Vector3::new(0.0, 0.0, 0.0),
    direction: Vector3::new(0.0, 0.0, 1.0),
    strength: 0.0,
};

/// Chi-square difference below which two supported solutions fit the data equally well (a
/// likelihood ratio under e^0.5).
const COST_TIE: f64 = 1.0;

/// How far a magnet may move between frames before its warm-started solve counts as a jump
/// (with several magnets: then the frame is searched for other configurations), m. At 125 Hz,
/// 2.5 m/s.
const JUMP: f64 = 0.02;

/// How much worse, in chi-square, another supported configuration may fit and still make a
/// frame ambiguous: a likelihood ratio of 1000.
const AMBIGUITY_COST: f64 = 13.8;

/// One solve's outcome, kept while acquisition compares them.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    magnets: [MagnetNow; MAX_MAGNETS],
    background: Vector3<f64>,
    cost: f64,
    iterations: u32,
    termination: Termination,
    has_covariance: bool,
}

/// Magnet `m`'s block of a covariance of a layout's parameters (`covariance`, n x n row-major,
/// parameter units: m, chart coordinates, strength in units of `strength_scale`, background in
/// [`BACKGROUND_UNIT`]), in [`Pose::STATES`] order and units. The direction's coordinates are
/// those of the chart centred on the estimate (`DirectionChart::at(direction)`): small angles
/// along its tangent vectors e1, e2. States not estimated are NaN.
pub fn pose_covariance(
    layout: Layout,
    strength_scale: f64,
    m: usize,
    covariance: &[f64],
) -> StateCovariance {
    let mut out = StateCovariance::from_element(f64::NAN);
    // (row of the pose's covariance, parameter index, scale to SI)
    let mut map = [(0usize, 0usize, 0.0f64); 9];
    let mut len = 0;
    let mut add = |row: usize, at: usize, scale: f64| {
        map[len] = (row, at, scale);
        len += 1;
    };
    let p = layout.position_index(m);
    for c in 0..3 {
        add(c, p + c, 1.0);
    }
    if let Some(d) = layout.direction_index(m) {
        add(3, d, 1.0);
        add(4, d + 1, 1.0);
    }
    if let Some(s) = layout.strength_index(m) {
        add(5, s, strength_scale);
    }
    if let Some(b) = layout.background_index() {
        for c in 0..3 {
            add(6 + c, b + c, BACKGROUND_UNIT);
        }
    }
    let n = layout.dim();
    for &(i, a, sa) in &map[..len] {
        for &(j, b, sb) in &map[..len] {
            out[(i, j)] = covariance[a * n + b] * sa * sb;
        }
    }
    out
}

/// Whether magnet `m`'s solved moment, with its axis and strength both estimated, is reported the
/// other way round: a negative strength along u is the positive one along -u.
fn flips(layout: Layout, m: usize, strength: f64) -> bool {
    let states = layout.magnet(m);
    states.direction && states.strength && strength < 0.0
}

/// One gated, warm-started solve per frame (the module's doc says how). It owns what it needs
/// of the rig it was built from, so it outlives it.
pub struct Tracker {
    /// The tracked volume's longest edge, m: a position sigma beyond it locates nothing.
    volume_size: f64,
    gate_config: GateConfig,
    stages: Vec<Box<dyn Calibrator>>,
    sensors: Vec<WeightedSensor>,
    layout: Layout,
    /// Per magnet: its model, the chart of the solve in progress, the scale of its strength.
    terms: Vec<KeptTerm>,
    /// Per magnet: the moment the tracker assumes (after calibration), A m^2.
    moments: Vec<Vector3<f64>>,
    /// Per magnet: where its first solve starts, and where a failed solve restarts.
    starts: Vec<Vector3<f64>>,
    /// Per magnet: the last estimate (or fixed values).
    now: [MagnetNow; MAX_MAGNETS],
    /// The background now (rig frame, T): the last estimate, or zero when not estimated (a
    /// background stage subtracts it instead).
    background: Vector3<f64>,
    /// Parameters of one solve (reused).
    x: [f64; MAX_PARAMETERS],
    /// The supported solutions of the frame in progress (capacity fixed when built).
    supported: Vec<Candidate>,
    /// Covariance of the best candidate so far (n x n, row-major).
    best_covariance: Vec<f64>,
    /// The first magnet's centre minus its tracked point (from rig calibration), m, in the
    /// magnet's frame ([`crate::holder`]).
    magnet_offset: Vector3<f64>,
    /// Per sensor (rig order): the noise its readings are weighed by (after calibration).
    noise: Vec<NoiseModel>,
    corrected: Vec<SensorReading>,
    /// Per sensor (rig order): full scale, T, if the rig gives one.
    ranges: Vec<Option<f64>>,
    /// Per sensor: readings dropped before the solve (not finite, or at or beyond full scale).
    dropped: Vec<u64>,
    /// The rig's solver, sized for the layout and every sensor reporting.
    solver: Box<dyn SolverInstance>,
    gate: Gate,
    /// The last frame's poses, one per magnet.
    poses: Vec<Pose>,
    /// Frames acquisition ran on, and those it recovered.
    acquisitions: u64,
    recovered: u64,
    /// Outliers dropped: counts, the frame's, buffers.
    outliers: Outliers,
}

impl Tracker {
    /// A tracker on the rig's nominal geometry and noise model, with its calibration stages.
    pub fn new(rig: &Rig) -> Self {
        let stages = rig.calibration.iter().map(|c| c.instance()).collect();
        Tracker::build(rig, stages)
    }

    /// A tracker that ignores the rig's calibration (for before/after comparisons).
    pub fn uncalibrated(rig: &Rig) -> Self {
        Tracker::build(rig, Vec::new())
    }

    fn build(rig: &Rig, stages: Vec<Box<dyn Calibrator>>) -> Self {
        let mut geometry = Geometry::of_rig(rig);
        for stage in &stages {
            stage.adjust(&mut geometry);
        }
        let sensors = geometry
            .sensors
            .iter()
            .zip(&geometry.noise)
            .map(|(pose, noise)| WeightedSensor::with_noise(*pose, noise))
            .collect::<Vec<_>>();
        // The rig checked its lists when it loaded; position alone if it could not say more.
        let layout = Layout::of_rig(rig).unwrap_or(Layout::POSITION);
        let count = layout.count();
        // Rig calibration refines the first magnet (the one on the peg board).
        let moments: Vec<Vector3<f64>> = rig.magnets[..count]
            .iter()
            .enumerate()
            .map(|(m, magnet)| match m {
                0 => geometry.moment,
                _ => magnet.direction * magnet.strength,
            })
            .collect();
        let terms = rig.magnets[..count]
            .iter()
            .zip(&moments)
            .map(|(magnet, moment)| KeptTerm {
                model: magnet.model.clone(),
                chart: DirectionChart::at(moment),
                strength: moment.norm(),
            })
            .collect();
        let starts: Vec<Vector3<f64>> = (0..count).map(|m| rig.start(m)).collect();
        let n = layout.dim();
        let outliers = Outliers::new(rig, n, sensors.len(), count);
        let mut tracker = Tracker {
            volume_size: (rig.tracking.volume.hi() - rig.tracking.volume.lo()).amax(),
            gate_config: rig.tracking.gate,
            stages,
            solver: rig.solver.instance(n, 3 * sensors.len()),
            corrected: Vec::with_capacity(sensors.len()),
            ranges: rig.sensors.iter().map(|s| s.range).collect(),
            dropped: vec![0; sensors.len()],
            sensors,
            layout,
            terms,
            moments,
            starts,
            now: [NO_MAGNET; MAX_MAGNETS],
            background: Vector3::zeros(),
            x: [0.0; MAX_PARAMETERS],
            best_covariance: vec![f64::NAN; n * n],
            // Every start of a search: per magnet, 8 axes, 2 placements of the others.
            supported: Vec::with_capacity(
                1 + count * 16 * rig.tracking.gate.acquisition_grid.pow(3),
            ),
            magnet_offset: geometry.magnet_offset,
            noise: geometry.noise.clone(),
            gate: Gate::of_rig(rig, n),
            poses: (0..count)
                .map(|m| Pose::unsolved(0, m, Termination::NoReadings))
                .collect(),
            acquisitions: 0,
            recovered: 0,
            outliers,
        };
        tracker.restart();
        tracker
    }

    /// Every magnet back at its start, with its nominal moment; no background.
    fn restart(&mut self) {
        for m in 0..self.layout.count() {
            self.now[m] = MagnetNow {
                position: self.starts[m],
                direction: self.moments[m].normalize(),
                strength: self.moments[m].norm(),
            };
        }
        self.background = Vector3::zeros();
    }

    /// Weights the sensors by other noise models (rig order) than the rig's.
    pub fn with_noise(mut self, noise: &[NoiseModel]) -> Self {
        for (sensor, n) in self.sensors.iter_mut().zip(noise) {
            sensor.weight = weight_of(n);
        }
        for (mine, n) in self.noise.iter_mut().zip(noise) {
            *mine = *n;
        }
        self
    }

    /// The sensors as the solve sees them: calibrated geometry and weights.
    pub fn sensors(&self) -> &[WeightedSensor] {
        &self.sensors
    }

    /// The first magnet's moment vector the tracker assumes (after calibration), A m^2.
    pub fn moment(&self) -> Vector3<f64> {
        self.moments[0]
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

    /// Where the first magnet's next solve starts.
    pub fn guess(&self) -> Vector3<f64> {
        self.now[0].position
    }

    /// Starts the first magnet's next solve from `guess`.
    pub fn set_guess(&mut self, guess: Vector3<f64>) {
        self.now[0].position = guess;
    }

    /// The states the tracker estimates.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// The last frame's poses, one per magnet in rig order.
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// Offers a raw sample to the stages that learn from the stream (a background window), each
    /// seeing it as the stages before it correct it. Returns true when one consumed it: it then
    /// belongs to no frame.
    pub fn observe(&mut self, sensor: usize, t_ns: u64, raw: &Vector3<f64>) -> bool {
        let mut field = *raw;
        for stage in &mut self.stages {
            if stage.observe(sensor, t_ns, &field) {
                return true;
            }
            stage.correct_at(sensor, t_ns, &mut field);
        }
        false
    }

    /// Solves one frame of raw readings (sensor index, field in that sensor's frame, T) and
    /// returns the first magnet's pose ([`poses`](Self::poses) has every magnet's). Each reading
    /// is corrected by the calibration stages first. A reading that is not finite, or has a
    /// component at or beyond its sensor's range (saturated), is dropped and counted; a frame
    /// left with none is not solved and says so (`no_readings`), as is one with fewer readings than
    /// the states have unknowns (`underdetermined`).
    pub fn track(&mut self, t_ns: u64, readings: &[SensorReading]) -> Pose {
        self.update(t_ns, readings)[0]
    }

    fn correct(&mut self, t_ns: u64, readings: &[SensorReading]) {
        self.corrected.clear();
        for &SensorReading { sensor, mut field } in readings {
            let finite = field.iter().all(|v| v.is_finite());
            let in_range = !magtrack_core::rig::saturated(self.ranges[sensor], &field);
            if !(finite && in_range) {
                self.dropped[sensor] += 1;
                continue;
            }
            for stage in &self.stages {
                stage.correct_at(sensor, t_ns, &mut field);
            }
            // A model error relative to the magnet's field weighs this reading by that field,
            // measured: the corrected reading less the background held from the last frame.
            let noise = &self.noise[sensor];
            if noise.relative > 0.0 {
                let s = &mut self.sensors[sensor];
                let magnet = (field - s.to_sensor(&self.background)).norm();
                s.weight = 1.0 / noise.sigma_at(magnet).max(SIGMA_FLOOR);
            }
            self.corrected.push(SensorReading { sensor, field });
        }
    }

    fn solve_frame(&mut self, t_ns: u64) {
        let count = self.layout.count();
        let now = self.now;
        let warm = self.solve_from(&now);
        let mut best = (self.verdict(&warm) == Verdict::Supported).then_some(warm);
        if best.is_some() {
            self.keep_covariance();
        }
        // With several magnets, a warm solve that jumped has lost the continuity that tells
        // configurations apart (two magnets can fit the readings in more than one way): search
        // as well, and refuse the frame if the data support configurations that differ.
        let jumped = count > 1
            && best.is_some_and(|b| {
                (0..count).any(|m| (b.magnets[m].position - now[m].position).norm() > JUMP)
            });
        let acquired = best.is_none() || jumped;
        self.supported.clear();
        if let Some(b) = best {
            self.supported.push(b);
        }
        if acquired {
            // The warm start failed, landed where the data do not support it, or jumped:
            // search the tracked volume for one magnet at a time (the others where they were), and
            // keep the supported solution that fits best.
            self.acquisitions += 1;
            'search: for m in 0..count {
                // With the axis estimated: at each start first the axis that fits the readings
                // best there (the field is linear in the moment), then, if none of those is
                // supported, every start along the magnet's last axis and along each of the six
                // axis directions (a solve turns the axis by less than 90 degrees from where it
                // starts). With the axis fixed, along it.
                let turns = if self.layout.magnet(m).direction {
                    8
                } else {
                    1
                };
                let found_before = self.supported.len();
                for turn in 0..turns {
                    let direction = match (self.layout.magnet(m).direction, turn) {
                        (true, 0) => None,
                        (false, _) | (true, 1) => Some(self.now[m].direction),
                        (true, t) => Some(Vector3::ith(
                            (t - 2) / 2,
                            if t % 2 == 0 { 1.0 } else { -1.0 },
                        )),
                    };
                    // The other magnets where they were, and (if they have moved from there)
                    // where they start: a wrong estimate of one must not hide the other's pose.
                    let mut others = [now, now];
                    for (o, start) in self.starts.iter().enumerate() {
                        others[1][o] = MagnetNow {
                            position: *start,
                            direction: self.moments[o].normalize(),
                            strength: self.moments[o].norm(),
                        };
                    }
                    let variants = if count > 1
                        && (0..count)
                            .any(|o| o != m && (now[o].position - self.starts[o]).norm() > JUMP)
                    {
                        2
                    } else {
                        1
                    };
                    for base in &others[..variants] {
                        for k in 0..self.gate.starts().len() {
                            let mut start = *base;
                            start[m].position = self.gate.starts()[k];
                            start[m].direction = match direction {
                                Some(d) => d,
                                None => {
                                    self.fitted_axis(m, &start).unwrap_or(self.now[m].direction)
                                }
                            };
                            let candidate = self.solve_from(&start);
                            if self.verdict(&candidate) != Verdict::Supported {
                                continue;
                            }
                            if self.supported.len() < self.supported.capacity() {
                                self.supported.push(candidate);
                            }
                            if best.is_none_or(|b| self.prefers(&candidate, &b)) {
                                best = Some(candidate);
                                self.keep_covariance();
                            }
                        }
                    }
                    // With several magnets the search goes on to every magnet's grid, for the
                    // configurations that differ; each magnet's stops at the first axis that
                    // gives a supported solution.
                    if best.is_some() && count == 1 {
                        break 'search;
                    }
                    if self.supported.len() > found_before {
                        break;
                    }
                }
            }
        }
        if let Some(b) = best.as_mut() {
            self.relabel(b);
        }
        if best.is_some_and(|b| count > 1 && self.ambiguous(&b)) {
            best = None;
        }
        // A position the data locate no better than the tracked volume's size is not a pose
        // (sensors metres away from it, readings that barely depend on where the magnet is).
        if best.is_some() && self.unlocated() {
            best = None;
        }
        if acquired {
            self.recovered += best.is_some() as u64;
        }
        let dof = (3 * self.corrected.len()).saturating_sub(self.layout.dim()) as u32;
        let (chosen, status) = match best {
            // Supported, but with nothing left to test the fit on though the rig's full frame
            // has: not a good pose.
            Some(c) if dof == 0 && self.full_frame_testable() => (c, Termination::Untested),
            Some(c) => (c, c.termination),
            // Nothing the data support: say so, with the warm solve's numbers for inspection.
            None => {
                self.best_covariance.fill(f64::NAN);
                let status = if warm.termination.is_success() {
                    Termination::Rejected
                } else {
                    warm.termination
                };
                (warm, status)
            }
        };
        // A converged solve is where the next frame starts, even one the gate refused (a
        // misfit, or at the tracked volume's edge): the gate checks the next frame's result again.
        // A solve that failed outright starts the next frame afresh.
        if chosen.termination.is_success() {
            self.now = chosen.magnets;
            self.background = chosen.background;
        } else {
            self.restart();
        }
        for m in 0..count {
            let magnet = chosen.magnets[m];
            let offset = if m == 0 {
                self.magnet_offset
            } else {
                Vector3::zeros()
            };
            let covariance = self.state_covariance(m, chosen.has_covariance);
            self.poses[m] = Pose {
                t_ns,
                magnet: m,
                position: holder::point(&magnet.position, &magnet.direction, &offset),
                direction: magnet.direction,
                strength: magnet.strength,
                background: chosen.background,
                covariance: holder::transport(&covariance, &magnet.direction, &offset),
                cost: chosen.cost,
                dof,
                sensors: self.corrected.len() as u32,
                outliers: self.outliers.dropped_now(),
                iterations: chosen.iterations,
                status,
                acquired,
            };
        }
    }

    /// Identical magnets can trade places and fit the data exactly as well: the data then cannot
    /// say which is which, and only continuity can. For each pair of magnets, if the pose with
    /// the two exchanged moves the magnets less from their last poses, it is solved for, and
    /// taken when it fits as well (for magnets that differ, it does not).
    fn relabel(&mut self, best: &mut Candidate) {
        let count = self.layout.count();
        for m in 0..count {
            for n in m + 1..count {
                let mut swapped = *best;
                swapped.magnets.swap(m, n);
                if !self.prefers_moving_less(&swapped, best) {
                    continue;
                }
                let candidate = self.solve_from(&swapped.magnets);
                if self.verdict(&candidate) == Verdict::Supported
                    && (candidate.cost - best.cost).abs() <= COST_TIE
                {
                    *best = candidate;
                    self.keep_covariance();
                }
            }
        }
    }

    /// Whether the kept covariance puts some magnet's position sigma (the root of its trace)
    /// beyond the tracked volume's longest edge. Unknown (no covariance) is not beyond.
    fn unlocated(&self) -> bool {
        let n = self.layout.dim();
        let size = self.volume_size;
        (0..self.layout.count()).any(|m| {
            let p = self.layout.position_index(m);
            let variance: f64 = (0..3)
                .map(|i| self.best_covariance[(p + i) * n + p + i])
                .sum();
            variance.sqrt() > size
        })
    }

    /// Whether another supported solution of this frame fits almost as well (within
    /// [`AMBIGUITY_COST`]) with the magnets elsewhere: some magnet of `best` has none of the
    /// other solution's magnets within 5 sigma (or 1 mm) of it. Magnets that trade places are
    /// the same configuration.
    fn ambiguous(&self, best: &Candidate) -> bool {
        let count = self.layout.count();
        let n = self.layout.dim();
        let tolerance = |m: usize| {
            let p = self.layout.position_index(m);
            let variance: f64 = (0..3)
                .map(|i| self.best_covariance[(p + i) * n + p + i])
                .sum();
            (5.0 * variance.sqrt()).max(1e-3)
        };
        self.supported.iter().any(|c| {
            c.cost <= best.cost + AMBIGUITY_COST
                && (0..count).any(|m| {
                    let limit = tolerance(m);
                    // NaN (no covariance) compares false: not matched, so ambiguous.
                    !(0..count)
                        .any(|o| (c.magnets[o].position - best.magnets[m].position).norm() <= limit)
                })
        })
    }

    /// Whether `a` moves the magnets less than `b` from their last poses.
    fn prefers_moving_less(&self, a: &Candidate, b: &Candidate) -> bool {
        let moved = |c: &Candidate| -> f64 {
            (0..self.layout.count())
                .map(|m| (c.magnets[m].position - self.now[m].position).norm())
                .sum()
        };
        moved(a) < moved(b)
    }

    /// One joint solve of the current frame from the magnets at `start`.
    fn solve_from(&mut self, start: &[MagnetNow; MAX_MAGNETS]) -> Candidate {
        let count = self.layout.count();
        for (term, magnet) in self.terms.iter_mut().zip(start) {
            term.chart = DirectionChart::at(&magnet.direction);
        }
        let terms = LentTerms::of(&self.terms);
        let mut problem = PoseProblem {
            layout: self.layout,
            magnets: &terms,
            background: Vector3::zeros(),
            sensors: &self.sensors,
            readings: &self.corrected,
        };
        let x = &mut self.x[..self.layout.dim()];
        for (m, magnet) in start.iter().enumerate().take(count) {
            problem.set_magnet(m, &magnet.position, magnet.strength, x);
        }
        problem.set_background(&self.background, x);
        let report = self.solver.solve(&mut problem, x);
        let finite = x.iter().all(|v| v.is_finite());
        let mut magnets = [NO_MAGNET; MAX_MAGNETS];
        for (m, magnet) in magnets.iter_mut().enumerate().take(count) {
            let state = problem.state(x, m);
            let (direction, strength) = (problem.direction(x, m), problem.strength_at(x, m));
            // (u, s) and (-u, -s) are one moment: reported with the strength positive.
            let sign = if flips(self.layout, m, strength) {
                -1.0
            } else {
                1.0
            };
            *magnet = MagnetNow {
                position: state.position,
                direction: direction * sign,
                strength: strength * sign,
            };
        }
        Candidate {
            magnets,
            background: problem.background_at(x),
            cost: report.cost,
            iterations: report.iterations,
            termination: if finite {
                report.termination
            } else {
                Termination::NumericalFailure
            },
            has_covariance: report.has_covariance,
        }
    }

    /// Whether candidate `a` is a better pose than `b`: the lower cost, unless the data cannot
    /// tell them apart (costs within [`COST_TIE`]), as for identical magnets that trade places;
    /// then the one that moves the magnets least from their last poses.
    fn prefers(&self, a: &Candidate, b: &Candidate) -> bool {
        if (a.cost - b.cost).abs() > COST_TIE {
            return a.cost < b.cost;
        }
        self.prefers_moving_less(a, b)
    }

    /// The axis that best fits the frame's readings for magnet `m` at `magnets[m].position`, the
    /// other magnets and the background as they are: the field is linear in the moment (exactly
    /// for a dipole, to first order for any model), B_k = G_k m, so the moment is one 3 x 3
    /// weighted least-squares solve. None when it is not determined there.
    fn fitted_axis(&self, m: usize, magnets: &[MagnetNow; MAX_MAGNETS]) -> Option<Vector3<f64>> {
        let model = self.terms[m].model.as_ref();
        let at = magtrack_core::MagnetState {
            position: magnets[m].position,
            moment: magnets[m].direction * magnets[m].strength,
        };
        let (mut normal, mut rhs) = (Matrix3::zeros(), Vector3::zeros());
        for SensorReading {
            sensor,
            field: reading,
        } in &self.corrected
        {
            let s = &self.sensors[*sensor];
            let mut rest = self.background;
            for (o, other) in magnets.iter().enumerate().take(self.layout.count()) {
                if o != m {
                    let state = magtrack_core::MagnetState {
                        position: other.position,
                        moment: other.direction * other.strength,
                    };
                    rest += self.terms[o].model.field(&state, s.position());
                }
            }
            let (_, j) = model.field_and_jacobian(&at, s.position());
            let g = s.rig_to_sensor() * j.d_moment * s.weight;
            let r = (reading - s.to_sensor(&rest)) * s.weight;
            normal += g.transpose() * g;
            rhs += g.transpose() * r;
        }
        let moment = normal.cholesky()?.solve(&rhs);
        let norm = moment.norm();
        (norm.is_finite() && norm > 0.0).then(|| moment / norm)
    }

    /// Keeps the last solve's covariance as the best candidate's, carried from the chart the
    /// solve started in into the one centred on its estimate (as reported: the strength made
    /// positive), so that the axis's sigmas are angles about the reported axis.
    fn keep_covariance(&mut self) {
        let n = self.layout.dim();
        let Some(covariance) = self.solver.covariance() else {
            self.best_covariance.fill(f64::NAN);
            return;
        };
        self.best_covariance.copy_from_slice(&covariance[..n * n]);
        for m in 0..self.layout.count() {
            let Some(d) = self.layout.direction_index(m) else {
                continue;
            };
            let s = self.layout.strength_index(m);
            let flip = s.is_some_and(|s| flips(self.layout, m, self.x[s]));
            let (_, g) = self.terms[m].chart.recentre(self.x[d], self.x[d + 1], flip);
            transport_covariance(&mut self.best_covariance, n, d, &g, s.filter(|_| flip));
        }
    }

    /// Magnet `m`'s block of the kept covariance, in [`Pose::STATES`] order and units.
    fn state_covariance(&self, m: usize, has_covariance: bool) -> StateCovariance {
        if !has_covariance {
            return StateCovariance::from_element(f64::NAN);
        }
        pose_covariance(
            self.layout,
            self.terms[m].strength,
            m,
            &self.best_covariance,
        )
    }

    /// Whether a solve converged to poses the data support: the joint cost (`cost`, the
    /// candidate's or another to test the rest alone) passes the chi-square test, and every
    /// magnet is in the tracked volume, away from the sensors and from the other magnets.
    fn gate_verdict(&self, c: &Candidate, cost: f64) -> Verdict {
        if !c.termination.is_success() {
            return Verdict::Misfit;
        }
        let count = self.layout.count();
        let readings = self.corrected.len();
        for m in 0..count {
            let others = (0..count)
                .filter(move |&o| o != m)
                .map(|o| c.magnets[o].position);
            let verdict = self.gate.check(
                &c.magnets[m].position,
                cost,
                readings,
                self.sensors.iter().map(|s| *s.position()).chain(others),
            );
            if verdict != Verdict::Supported {
                return verdict;
            }
        }
        Verdict::Supported
    }

    /// Frames whose first solve the gate refused, so that acquisition ran, and of those the
    /// ones it recovered.
    pub fn acquisitions(&self) -> (u64, u64) {
        (self.acquisitions, self.recovered)
    }

    /// The gate poses pass (chi-square, tracked volume, keep-out).
    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// Per magnet: its model, chart and strength scale as the solves use them.
    pub fn terms(&self) -> &[KeptTerm] {
        &self.terms
    }

    /// The rig's gate settings (chi-square p, sensors that may be dropped, ...).
    pub fn gate_config(&self) -> &GateConfig {
        &self.gate_config
    }

    /// The first magnet's centre minus its tracked point (from rig calibration), m, magnet
    /// frame: reported positions are the centre minus this turned with the axis
    /// ([`crate::holder`]).
    pub fn magnet_offset(&self) -> Vector3<f64> {
        self.magnet_offset
    }

    /// Corrects one frame of raw readings taken at `t_ns` (dropping and counting those not
    /// finite or saturated) into [`corrected`](Self::corrected), for an estimator that solves
    /// them its own way.
    pub fn correct_frame(&mut self, t_ns: u64, readings: &[SensorReading]) {
        self.correct(t_ns, readings);
    }

    /// The last frame's readings as corrected by the calibration stages (the dropped left out).
    pub fn corrected(&self) -> &[SensorReading] {
        &self.corrected
    }

    /// Solves the frame [`correct_frame`](Self::correct_frame) prepared (warm, gated, acquiring
    /// when the gate refuses, dropping a faulty sensor's reading: [`outliers`]), as
    /// [`Estimator::update`] does.
    pub fn solve_corrected(&mut self, t_ns: u64) -> &[Pose] {
        self.outliers.new_frame();
        if self.corrected.is_empty() {
            self.unsolved(t_ns, Termination::NoReadings);
        } else if 3 * self.corrected.len() < self.layout.dim() {
            self.unsolved(t_ns, Termination::Underdetermined);
        } else {
            self.solve_dropping_outliers(t_ns);
        }
        &self.poses
    }

    /// Whether a frame of every sensor of the rig leaves the chi-square test degrees of freedom
    /// (else no frame can be tested, and a pose that passes the rest of the gate is good).
    pub fn full_frame_testable(&self) -> bool {
        3 * self.sensors.len() > self.layout.dim()
    }

    /// The covariance of the last frame's poses: every parameter of the layout (n x n,
    /// row-major, in the units of [`pose_covariance`]); NaN when there is none.
    pub fn covariance(&self) -> &[f64] {
        &self.best_covariance
    }

    /// Where the next solve starts: magnet `m` at `position` (its centre, m) with this axis and
    /// strength (A m^2); an estimator that tracks between solves keeps the tracker's warm start
    /// on its own estimate.
    pub fn hold(
        &mut self,
        m: usize,
        position: Vector3<f64>,
        direction: Vector3<f64>,
        strength: f64,
    ) {
        self.now[m] = MagnetNow {
            position,
            direction,
            strength,
        };
    }

    /// Where the next solve starts the background (rig frame, T).
    pub fn hold_background(&mut self, background: Vector3<f64>) {
        self.background = background;
    }

    /// A frame not solved (no readings, or too few to determine the states): the poses say why.
    fn unsolved(&mut self, t_ns: u64, status: Termination) {
        let sensors = self.corrected.len() as u32;
        for (m, pose) in self.poses.iter_mut().enumerate() {
            *pose = Pose::unsolved(t_ns, m, status);
            pose.sensors = sensors;
            // The states held between frames, though none was solved.
            pose.direction = self.now[m].direction;
            pose.strength = self.now[m].strength;
            pose.background = self.background;
        }
    }
}

impl Estimator for Tracker {
    fn update(&mut self, t_ns: u64, readings: &[SensorReading]) -> &[Pose] {
        self.correct(t_ns, readings);
        self.solve_corrected(t_ns)
    }

    fn predict(&mut self, t_ns: u64) -> &[Pose] {
        // No motion model: the last poses are the best guess at any later time.
        let _ = t_ns;
        &self.poses
    }

    fn reset(&mut self) {
        self.restart();
    }

    fn observe(&mut self, sensor: usize, t_ns: u64, raw: &Vector3<f64>) -> bool {
        Tracker::observe(self, sensor, t_ns, raw)
    }

    fn dropped(&self) -> &[u64] {
        Tracker::dropped(self)
    }

    fn acquisitions(&self) -> (u64, u64) {
        Tracker::acquisitions(self)
    }

    fn outliers(&self) -> &[u64] {
        Tracker::outliers(self)
    }

    fn frame_outliers(&self) -> &[usize] {
        Tracker::frame_outliers(self)
    }

    fn strength(&self) -> f64 {
        self.moment().norm()
    }
}
