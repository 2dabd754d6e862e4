//! The filter on the estimator seam: error-state Kalman filtering of any layout, with the
//! measurement update supplied by a plugin. The mean is kept as the pose problem's parameters
//! with every axis's tangent coordinates at zero (its chart centred on the estimate) plus the
//! velocities; the error state is position (3), velocity (3, constant velocity only), the axis's
//! tangent coordinates (2), strength (1) per magnet, then the background (3). After each update
//! the axis moves along the chart by its 2-D correction and the chart is re-centred on it, the
//! covariance carried into the new chart by that map's Jacobian (the reset step of the
//! error-state filter, Solà 2017, Sec. 6.3): the state never holds a raw unit vector.

use crate::config::{KalmanConfig, MotionModel};
use crate::gaussian::{symmetrise, Observation, ProcessModel, Update};
use magtrack_core::time::secs_since;
use magtrack_core::{Pose, Problem, SensorReading, Termination};
use magtrack_tracker::gate::{chi_square_quantile, Verdict};
use magtrack_tracker::pose_problem::{KeptTerm, LentTerms, PoseProblem};
use magtrack_tracker::state::{
    transport_covariance, DirectionChart, Layout, BACKGROUND_UNIT, MAX_MAGNETS,
};
use magtrack_tracker::tracker::pose_covariance;
use magtrack_tracker::{Estimator, Tracker};
use nalgebra::Vector3;

mod outliers;

/// Where each magnet's states sit in the error state.
#[derive(Debug, Clone, Default)]
struct StateMap {
    /// Per error state: the pose problem's parameter it corrects (None: a velocity).
    param_of: Vec<Option<usize>>,
    position: [usize; MAX_MAGNETS],
    velocity: [Option<usize>; MAX_MAGNETS],
    direction: [Option<usize>; MAX_MAGNETS],
}

/// The error-state Kalman filter of the tracker's layout as an [`Estimator`]: predicts under the
/// configured motion model, gates each frame on its innovation's chi-square (retrying without an
/// outlying sensor), updates with the plugin's [`Update`], and re-acquires through the
/// frame-by-frame [`Tracker`] after `reacquire_after` gated frames in a row.
pub struct KalmanFilter {
    tracker: Tracker,
    update: Box<dyn Update>,
    config: KalmanConfig,
    layout: Layout,
    /// Per magnet: model, chart centred on the estimated axis, strength scale.
    terms: Vec<KeptTerm>,
    map: StateMap,
    process: ProcessModel,
    /// The mean: the pose problem's parameters (tangent coordinates zero) and the velocities.
    params: Vec<f64>,
    velocity: [Vector3<f64>; MAX_MAGNETS],
    /// Error-state covariance, N x N row-major.
    p: Vec<f64>,
    delta: Vec<f64>,
    posterior: Vec<f64>,
    /// Scratch: parameters of a trial point, the parameters' Jacobian, a parameter covariance.
    trial: Vec<f64>,
    param_jac: Vec<f64>,
    param_cov: Vec<f64>,
    /// The time of the mean, ns: the latest frame's (an older frame does not move it back).
    t_ns: u64,
    initialised: bool,
    /// Indexed by the number of readings: the innovation gate's chi-square limit.
    limits: Vec<f64>,
    gated_run: u32,
    gated: u64,
    poses: Vec<Pose>,
    predicted: Vec<Pose>,
    /// Sensors dropped as outliers: counts, the frame's, buffers.
    outliers: outliers::Outliers,
}

/// The pose problem of one frame seen as a measurement of the error state.
struct PoseObservation<'a> {
    problem: PoseProblem<'a>,
    x: &'a [f64],
    trial: &'a mut [f64],
    jac: &'a mut [f64],
    param_of: &'a [Option<usize>],
}

impl Observation for PoseObservation<'_> {
    fn dim(&self) -> usize {
        self.param_of.len()
    }
    fn residual_count(&self) -> usize {
        3 * self.problem.readings.len()
    }
    fn residuals(&mut self, delta: &[f64], r: &mut [f64]) -> bool {
        let k = self.x.len();
        self.trial[..k].copy_from_slice(self.x);
        for (d, p) in delta.iter().zip(self.param_of) {
            if let Some(j) = p {
                self.trial[*j] += d;
            }
        }
        let m = self.residual_count();
        self.problem.evaluate(&self.trial[..k], &mut r[..m], None)
    }
    fn observes(&self, i: usize) -> bool {
        self.param_of[i].is_some()
    }
    fn jacobian(&mut self, r: &mut [f64], h: &mut [f64]) -> bool {
        let (k, n, m) = (self.x.len(), self.dim(), self.residual_count());
        if !self
            .problem
            .evaluate(self.x, &mut r[..m], Some(&mut self.jac[..m * k]))
        {
            return false;
        }
        for row in 0..m {
            for (i, p) in self.param_of.iter().enumerate() {
                h[row * n + i] = p.map_or(0.0, |j| self.jac[row * k + j]);
            }
        }
        true
    }
}

impl KalmanFilter {
    /// What a filter plugin's `build` is: the filter of `config` on `tracker`, with the update
    /// `update` makes for its sizes (error states, residuals: 3 per sensor).
    pub fn boxed(
        tracker: Tracker,
        config: &KalmanConfig,
        update: impl FnOnce(usize, usize) -> Box<dyn Update>,
    ) -> Box<dyn magtrack_tracker::Estimator> {
        let n = Self::error_dim(tracker.layout(), config.motion);
        let m = 3 * tracker.sensors().len();
        Box::new(Self::new(tracker, config, update(n, m)))
    }

    /// A filter of the rig's layout on `tracker`, updating with `update` (sized by
    /// [`error_dim`](Self::error_dim) and 3 residuals per sensor).
    pub fn new(tracker: Tracker, config: &KalmanConfig, update: Box<dyn Update>) -> Self {
        let gate = *tracker.gate_config();
        let sensors = tracker.sensors().len();
        let layout = tracker.layout();
        let terms = tracker.terms().to_vec();
        let cv = config.motion == MotionModel::ConstantVelocity;
        let noise = &config.process_noise;
        let q_position = noise.position(config.motion).powi(2);
        let mut map = StateMap::default();
        let mut process = ProcessModel::default();
        for (m, term) in terms.iter().enumerate() {
            let at = map.param_of.len();
            map.position[m] = at;
            map.param_of
                .extend((0..3).map(|c| Some(layout.position_index(m) + c)));
            if cv {
                map.velocity[m] = Some(at + 3);
                map.param_of.extend([None; 3]);
                process
                    .velocities
                    .extend((0..3).map(|c| (at + c, at + 3 + c, q_position)));
            } else {
                process.walks.extend((0..3).map(|c| (at + c, q_position)));
            }
            if let Some(d) = layout.direction_index(m) {
                let i = map.param_of.len();
                map.direction[m] = Some(i);
                map.param_of.extend([Some(d), Some(d + 1)]);
                let q = noise.direction.si.powi(2);
                process.walks.extend([(i, q), (i + 1, q)]);
            }
            if let Some(s) = layout.strength_index(m) {
                process.walks.push((
                    map.param_of.len(),
                    (noise.strength.si / term.strength).powi(2),
                ));
                map.param_of.push(Some(s));
            }
        }
        if let Some(b) = layout.background_index() {
            let q = (noise.background.si / BACKGROUND_UNIT).powi(2);
            for c in 0..3 {
                process.walks.push((map.param_of.len(), q));
                map.param_of.push(Some(b + c));
            }
        }
        let (n, k, m) = (map.param_of.len(), layout.dim(), 3 * sensors);
        let gate_p = config.gate_p.unwrap_or(gate.p);
        let outliers = outliers::Outliers::new(&gate, n, k, sensors, gate_p);
        KalmanFilter {
            update,
            config: config.clone(),
            layout,
            terms,
            process,
            params: vec![0.0; k],
            velocity: [Vector3::zeros(); MAX_MAGNETS],
            p: vec![0.0; n * n],
            delta: vec![0.0; n],
            posterior: vec![0.0; n * n],
            trial: vec![0.0; k],
            param_jac: vec![0.0; m * k],
            param_cov: vec![0.0; k * k],
            t_ns: 0,
            initialised: false,
            limits: (0..=sensors)
                .map(|r| chi_square_quantile(3 * r, gate_p))
                .collect(),
            gated_run: 0,
            gated: 0,
            poses: tracker.poses().to_vec(),
            predicted: tracker.poses().to_vec(),
            outliers,
            map,
            tracker,
        }
    }

    /// The error state's dimension for `layout` under `motion`.
    pub fn error_dim(layout: Layout, motion: MotionModel) -> usize {
        layout.dim() + 3 * layout.count() * (motion == MotionModel::ConstantVelocity) as usize
    }

    /// Whether the filter has a state (else the next frame acquires).
    pub fn initialised(&self) -> bool {
        self.initialised
    }

    /// The error-state covariance (N x N, row-major): position m, velocity m/s, tangent rad,
    /// strength in units of the magnet's nominal strength, background in [`BACKGROUND_UNIT`].
    pub fn covariance(&self) -> &[f64] {
        &self.p
    }

    /// Magnet `m`'s velocity estimate, m/s (zero under constant position).
    pub fn velocity(&self, m: usize) -> Vector3<f64> {
        self.velocity[m]
    }

    /// Magnet `m`'s centre as estimated, m (the reported position plus the calibrated offset
    /// for the first magnet).
    pub fn centre(&self, m: usize) -> Vector3<f64> {
        self.position(m)
    }

    fn n(&self) -> usize {
        self.map.param_of.len()
    }

    /// Starts the filter from the tracker's poses of this frame, when they are supported and
    /// have a covariance.
    fn start_from_tracker(&mut self, t_ns: u64) {
        let poses = self.tracker.poses();
        let covariance = self.tracker.covariance();
        self.initialised =
            poses.iter().all(|p| p.status.is_success()) && covariance.iter().all(|c| c.is_finite());
        if !self.initialised {
            return;
        }
        let offset = self.tracker.magnet_offset();
        for (m, pose) in poses.iter().enumerate() {
            let at = self.layout.position_index(m);
            let offset = if m == 0 { offset } else { Vector3::zeros() };
            let centre = magtrack_tracker::holder::centre(&pose.position, &pose.direction, &offset);
            self.params[at..at + 3].copy_from_slice(centre.as_slice());
            self.terms[m].chart = DirectionChart::at(&pose.direction);
            if let Some(d) = self.layout.direction_index(m) {
                self.params[d] = 0.0;
                self.params[d + 1] = 0.0;
            }
            if let Some(s) = self.layout.strength_index(m) {
                self.params[s] = pose.strength / self.terms[m].strength;
            }
            self.velocity[m] = Vector3::zeros();
        }
        if let Some(b) = self.layout.background_index() {
            for c in 0..3 {
                self.params[b + c] = poses[0].background[c] / BACKGROUND_UNIT;
            }
        }
        let (n, k) = (self.n(), self.layout.dim());
        self.p.fill(0.0);
        for (i, a) in self.map.param_of.iter().enumerate() {
            match a {
                Some(a) => {
                    for (j, b) in self.map.param_of.iter().enumerate() {
                        if let Some(b) = b {
                            self.p[i * n + j] = covariance[a * k + b];
                        }
                    }
                }
                None => self.p[i * n + i] = self.config.initial_velocity.si.powi(2),
            }
        }
        self.t_ns = t_ns;
        self.gated_run = 0;
    }

    /// The frame-by-frame tracker's solve of the corrected frame (warm from the filter's
    /// estimate, acquiring when its gate refuses), and the filter started from it.
    fn acquire(&mut self, t_ns: u64) {
        self.tracker.solve_corrected(t_ns);
        self.poses.copy_from_slice(self.tracker.poses());
        self.outliers.tracker_dropped(self.tracker.frame_outliers());
        self.start_from_tracker(t_ns);
    }

    /// Seconds from the mean's time to `t_ns`; zero for a frame older than the mean, which is
    /// then updated without predicting backwards.
    fn step_to(&self, t_ns: u64) -> f64 {
        secs_since(t_ns, self.t_ns).max(0.0)
    }

    /// Moves the mean and covariance to time `t_ns` (not back in time).
    fn predict_to(&mut self, t_ns: u64) {
        let dt = self.step_to(t_ns);
        for m in 0..self.layout.count() {
            let at = self.layout.position_index(m);
            for c in 0..3 {
                self.params[at + c] += dt * self.velocity[m][c];
            }
        }
        let n = self.n();
        self.process.predict(&mut self.p, n, dt);
        self.t_ns = self.t_ns.max(t_ns);
    }

    /// Adds the correction to the mean, then moves each axis along its chart and re-centres the
    /// chart there, carrying the covariance into the new chart.
    fn commit(&mut self) {
        let n = self.n();
        for (i, p) in self.map.param_of.iter().enumerate() {
            if let Some(j) = p {
                self.params[*j] += self.delta[i];
            }
        }
        for m in 0..self.layout.count() {
            if let Some(v) = self.map.velocity[m] {
                for c in 0..3 {
                    self.velocity[m][c] += self.delta[v + c];
                }
            }
        }
        self.p.copy_from_slice(&self.posterior);
        for m in 0..self.layout.count() {
            let (Some(d), Some(f)) = (self.layout.direction_index(m), self.map.direction[m]) else {
                continue;
            };
            // A strength gone negative is the positive one along the opposite axis: reported
            // so, as the tracker does.
            let strength = self.layout.strength_index(m);
            let flip = strength.is_some_and(|s| self.params[s] < 0.0);
            let (a, b) = (self.params[d], self.params[d + 1]);
            let (new, g) = self.terms[m].chart.recentre(a, b, flip);
            let negate = strength
                .filter(|_| flip)
                .and_then(|s| self.map.param_of.iter().position(|p| *p == Some(s)));
            transport_covariance(&mut self.p, n, f, &g, negate);
            if let Some(s) = strength.filter(|_| flip) {
                self.params[s] = -self.params[s];
            }
            self.terms[m].chart = new;
            self.params[d] = 0.0;
            self.params[d + 1] = 0.0;
        }
        symmetrise(&mut self.p, n);
    }

    fn position(&self, m: usize) -> Vector3<f64> {
        let at = self.layout.position_index(m);
        Vector3::new(self.params[at], self.params[at + 1], self.params[at + 2])
    }

    fn strength(&self, m: usize) -> f64 {
        let scale = self.terms[m].strength;
        self.layout
            .strength_index(m)
            .map_or(scale, |s| self.params[s] * scale)
    }

    fn background(&self) -> Vector3<f64> {
        self.layout
            .background_index()
            .map_or(Vector3::zeros(), |b| {
                Vector3::new(self.params[b], self.params[b + 1], self.params[b + 2])
                    * BACKGROUND_UNIT
            })
    }

    /// Every magnet's pose from the mean and covariance, with `status`; the tracker's warm start
    /// kept on the estimate.
    fn write_poses(&mut self, t_ns: u64, status: Termination, cost: f64, readings: usize) {
        let (n, k) = (self.n(), self.layout.dim());
        for (i, a) in self.map.param_of.iter().enumerate() {
            let Some(a) = a else { continue };
            for (j, b) in self.map.param_of.iter().enumerate() {
                if let Some(b) = b {
                    self.param_cov[a * k + b] = self.p[i * n + j];
                }
            }
        }
        let offset = self.tracker.magnet_offset();
        let background = self.background();
        for m in 0..self.layout.count() {
            let (position, direction, strength) = (
                self.position(m),
                self.terms[m].chart.centre,
                self.strength(m),
            );
            self.tracker.hold(m, position, direction, strength);
            self.poses[m] = Pose {
                t_ns,
                magnet: m,
                position: magtrack_tracker::holder::point(
                    &position,
                    &direction,
                    &if m == 0 { offset } else { Vector3::zeros() },
                ),
                direction,
                strength,
                background,
                covariance: magtrack_tracker::holder::transport(
                    &pose_covariance(self.layout, self.terms[m].strength, m, &self.param_cov),
                    &direction,
                    &if m == 0 { offset } else { Vector3::zeros() },
                ),
                cost,
                dof: 3 * readings as u32,
                sensors: readings as u32,
                outliers: self.outliers.frame().len() as u32,
                iterations: 1,
                status,
                acquired: false,
            };
        }
        self.tracker.hold_background(background);
    }

    /// Whether every magnet's estimate lies in the workspace, away from the sensors and the
    /// other magnets (the tracker's gate without its chi-square, which the innovation's replaces).
    fn in_workspace(&self, readings: usize) -> bool {
        let count = self.layout.count();
        (0..count).all(|m| {
            let others = (0..count)
                .filter(move |&o| o != m)
                .map(|o| self.position(o));
            self.tracker.gate().check(
                &self.position(m),
                0.0,
                readings,
                self.tracker
                    .sensors()
                    .iter()
                    .map(|s| *s.position())
                    .chain(others),
            ) == Verdict::Supported
        })
    }
}

impl Estimator for KalmanFilter {
    fn update(&mut self, t_ns: u64, readings: &[SensorReading]) -> &[Pose] {
        self.tracker.correct_frame(t_ns, readings);
        self.outliers.new_frame();
        // A frame older than the mean (the clock stepped back, or frames out of order) cannot
        // be reached by the motion model: updating without predicting fuses it as if it were
        // now, and frames after a clock step would all be fused at a standstill. Start again
        // from it, through the frame-by-frame solve warm from the estimate.
        if !self.initialised || t_ns < self.t_ns {
            self.acquire(t_ns);
            return &self.poses;
        }
        let count = self.tracker.corrected().len();
        self.predict_to(t_ns);
        if count == 0 {
            self.write_poses(t_ns, Termination::NoReadings, f64::NAN, 0);
            return &self.poses;
        }
        let terms = LentTerms::of(&self.terms);
        let mut observation = PoseObservation {
            problem: PoseProblem {
                layout: self.layout,
                magnets: &terms,
                background: Vector3::zeros(),
                sensors: self.tracker.sensors(),
                readings: self.tracker.corrected(),
            },
            x: &self.params,
            trial: &mut self.trial,
            jac: &mut self.param_jac,
            param_of: &self.map.param_of,
        };
        let chi_square = self.update.update(
            &mut observation,
            &self.p,
            &mut self.delta,
            &mut self.posterior,
        );
        match chi_square {
            Some(chi) if chi <= self.limits[count] => {
                self.commit();
                self.gated_run = 0;
                let status = if self.in_workspace(count) {
                    Termination::Filtered
                } else {
                    Termination::Rejected
                };
                self.write_poses(t_ns, status, chi, count);
            }
            // One sensor off: the update without it, if it passes.
            _ if self.drop_outliers(t_ns) => {}
            _ => {
                self.gated += 1;
                self.gated_run += 1;
                if self.gated_run >= self.config.reacquire_after {
                    self.acquire(t_ns);
                } else {
                    self.write_poses(
                        t_ns,
                        Termination::Gated,
                        chi_square.unwrap_or(f64::NAN),
                        count,
                    );
                }
            }
        }
        &self.poses
    }

    fn predict(&mut self, t_ns: u64) -> &[Pose] {
        self.predicted.copy_from_slice(&self.poses);
        let dt = self.step_to(t_ns);
        for (m, pose) in self.predicted.iter_mut().enumerate() {
            pose.t_ns = t_ns;
            if self.initialised {
                pose.position += self.velocity[m] * dt;
            }
        }
        &self.predicted
    }

    fn reset(&mut self) {
        self.tracker.reset();
        self.initialised = false;
        self.gated_run = 0;
    }

    fn observe(&mut self, sensor: usize, t_ns: u64, raw: &Vector3<f64>) -> bool {
        self.tracker.observe(sensor, t_ns, raw)
    }

    fn dropped(&self) -> &[u64] {
        self.tracker.dropped()
    }

    fn acquisitions(&self) -> (u64, u64) {
        self.tracker.acquisitions()
    }

    fn outliers(&self) -> &[u64] {
        self.outliers.counts()
    }

    fn frame_outliers(&self) -> &[usize] {
        self.outliers.frame()
    }

    fn gated(&self) -> u64 {
        self.gated
    }

    fn strength(&self) -> f64 {
        self.tracker.moment().norm()
    }
}
