//! The pose problem: find the states in a [`Layout`] (each magnet's position, and optionally the
//! direction and strength of its moment, and a uniform background g) minimising
//! sum_k |(R_k^T (sum_j B_j(p_k - p_j, m_j) + g) - b_k) / sigma_k|^2 over the sensors k that
//! reported. Each moment is m = s u, u = chart(a, b): the models' d_position and d_moment
//! Jacobians chain through the direction chart analytically. The Cramér-Rao bound of any layout
//! comes from this same Jacobian.

use crate::state::{DirectionChart, Layout, BACKGROUND_UNIT, MAX_MAGNETS, MAX_PARAMETERS};
use crate::weighted_sensor::WeightedSensor;
use magtrack_core::linalg::dim;
use magtrack_core::{FieldModel, MagnetState, Problem, SensorReading};
use nalgebra::{DMatrix, Matrix3x2, Vector3};
use std::sync::Arc;

/// One magnet of a pose problem: its field model, and what its states not estimated are held at.
#[derive(Clone, Copy)]
pub struct MagnetTerm<'a> {
    /// Its field model.
    pub model: &'a dyn FieldModel,
    /// The direction's chart: its centre is the fixed direction, or the reference the tangent
    /// coordinates are measured from.
    pub chart: DirectionChart,
    /// The fixed strength, or the scale of the strength parameter (parameter 1 = this), A m^2.
    pub strength: f64,
}

impl<'a> MagnetTerm<'a> {
    /// A magnet whose moment (A m^2, rig frame) is held at `moment` unless the layout
    /// estimates its direction or strength (then the chart and scale start from it).
    pub fn at_moment(model: &'a dyn FieldModel, moment: &Vector3<f64>) -> MagnetTerm<'a> {
        MagnetTerm {
            model,
            chart: DirectionChart::at(moment),
            strength: moment.norm(),
        }
    }
}

/// A [`MagnetTerm`] that holds its model rather than borrowing it: what an estimator keeps from
/// frame to frame, owning everything it needs so that it can live as long as its user wants.
#[derive(Clone)]
pub struct KeptTerm {
    /// Its field model.
    pub model: Arc<dyn FieldModel>,
    /// As [`MagnetTerm::chart`].
    pub chart: DirectionChart,
    /// As [`MagnetTerm::strength`].
    pub strength: f64,
}

impl KeptTerm {
    /// The term as one problem borrows it.
    pub fn term(&self) -> MagnetTerm<'_> {
        MagnetTerm {
            model: self.model.as_ref(),
            chart: self.chart,
            strength: self.strength,
        }
    }
}

/// Up to [`MAX_MAGNETS`] kept terms lent to one problem, on the stack (a solve allocates
/// nothing).
pub struct LentTerms<'a> {
    terms: [MagnetTerm<'a>; MAX_MAGNETS],
    count: usize,
}

impl<'a> LentTerms<'a> {
    /// `kept` lent (at least one, at most [`MAX_MAGNETS`]).
    pub fn of(kept: &'a [KeptTerm]) -> LentTerms<'a> {
        assert!(
            (1..=MAX_MAGNETS).contains(&kept.len()),
            "{} magnets: a problem has 1 to {MAX_MAGNETS}",
            kept.len()
        );
        let mut terms = [kept[0].term(); MAX_MAGNETS];
        for (slot, term) in terms.iter_mut().zip(kept) {
            *slot = term.term();
        }
        LentTerms {
            terms,
            count: kept.len(),
        }
    }
}

impl<'a> std::ops::Deref for LentTerms<'a> {
    type Target = [MagnetTerm<'a>];
    fn deref(&self) -> &Self::Target {
        &self.terms[..self.count]
    }
}

/// One frame's problem for the states in `layout`, one [`MagnetTerm`] per magnet.
pub struct PoseProblem<'a> {
    /// The states solved for.
    pub layout: Layout,
    /// One term per magnet, in layout order.
    pub magnets: &'a [MagnetTerm<'a>],
    /// The fixed background (rig frame, T), when it is not estimated.
    pub background: Vector3<f64>,
    /// The rig's sensors, each with its weight.
    pub sensors: &'a [WeightedSensor],
    /// The frame's readings (a subset of the sensors, by index).
    pub readings: &'a [SensorReading],
}

impl<'a> PoseProblem<'a> {
    /// The seed study's problem: one magnet of known moment, its position alone estimated (the
    /// parameters are x, y, z, m), no background.
    pub fn position(
        magnet: &'a [MagnetTerm<'a>; 1],
        sensors: &'a [WeightedSensor],
        readings: &'a [SensorReading],
    ) -> PoseProblem<'a> {
        PoseProblem {
            layout: Layout::POSITION,
            magnets: magnet,
            background: Vector3::zeros(),
            sensors,
            readings,
        }
    }

    /// Magnet `m` at parameters `x`.
    pub fn state(&self, x: &[f64], m: usize) -> MagnetState {
        let at = self.layout.position_index(m);
        MagnetState {
            position: Vector3::new(x[at], x[at + 1], x[at + 2]),
            moment: self.direction(x, m) * self.strength_at(x, m),
        }
    }

    /// Magnet `m`'s unit direction at `x`.
    pub fn direction(&self, x: &[f64], m: usize) -> Vector3<f64> {
        let (a, b) = self.tangent(x, m);
        self.magnets[m].chart.direction(a, b)
    }

    /// Magnet `m`'s moment magnitude at `x`, A m^2.
    pub fn strength_at(&self, x: &[f64], m: usize) -> f64 {
        let scale = self.magnets[m].strength;
        self.layout
            .strength_index(m)
            .map_or(scale, |i| x[i] * scale)
    }

    /// The background at `x`, T, rig frame.
    pub fn background_at(&self, x: &[f64]) -> Vector3<f64> {
        self.layout.background_index().map_or(self.background, |i| {
            Vector3::new(x[i], x[i + 1], x[i + 2]) * BACKGROUND_UNIT
        })
    }

    fn tangent(&self, x: &[f64], m: usize) -> (f64, f64) {
        self.layout
            .direction_index(m)
            .map_or((0.0, 0.0), |i| (x[i], x[i + 1]))
    }

    /// Sets magnet `m`'s parameters in `x` to a magnet at `position` with its moment along its
    /// chart's centre and of strength `strength` (A m^2): the start of a solve.
    pub fn set_magnet(&self, m: usize, position: &Vector3<f64>, strength: f64, x: &mut [f64]) {
        let at = self.layout.position_index(m);
        x[at..at + 3].copy_from_slice(position.as_slice());
        if let Some(i) = self.layout.direction_index(m) {
            x[i] = 0.0;
            x[i + 1] = 0.0;
        }
        if let Some(i) = self.layout.strength_index(m) {
            x[i] = strength / self.magnets[m].strength;
        }
    }

    /// Sets the background parameters in `x` (if estimated) to `background`, T.
    pub fn set_background(&self, background: &Vector3<f64>, x: &mut [f64]) {
        if let Some(i) = self.layout.background_index() {
            for c in 0..3 {
                x[i + c] = background[c] / BACKGROUND_UNIT;
            }
        }
    }
}

/// What the Jacobian needs of one magnet at the current parameters, and where its columns are.
#[derive(Clone, Copy)]
struct MagnetAt {
    state: MagnetState,
    /// d moment / d (a, b), the direction's tangent coordinates, A m^2.
    d_direction: Matrix3x2<f64>,
    /// d moment / d strength parameter, A m^2.
    d_strength: Vector3<f64>,
    position_column: usize,
    direction_column: Option<usize>,
    strength_column: Option<usize>,
}

impl Problem for PoseProblem<'_> {
    fn num_params(&self) -> usize {
        self.layout.dim()
    }

    /// Every residual is divided by its sensor's sigma: the cost is the frame's chi-square.
    fn whitened(&self) -> bool {
        true
    }

    fn num_residuals(&self) -> usize {
        3 * self.readings.len()
    }

    fn evaluate(&mut self, x: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) -> bool {
        // One body, specialised by the compiler for the common parameter counts (the Jacobian's
        // row stride then known, its writes unrolled).
        match self.layout.dim() {
            3 => self.evaluate_n::<3, 3>(x, r, jac),
            5 => self.evaluate_n::<5, 5>(x, r, jac),
            6 => self.evaluate_n::<6, 6>(x, r, jac),
            9 => self.evaluate_n::<9, 9>(x, r, jac),
            10 => self.evaluate_n::<10, 10>(x, r, jac),
            _ => self.evaluate_n::<0, MAX_PARAMETERS>(x, r, jac),
        }
    }

    fn linearise(
        &mut self,
        x: &[f64],
        _r: &mut [f64],
        _jac: &mut [f64],
        normal: &mut [f64],
        gradient: &mut [f64],
    ) -> Option<f64> {
        match self.layout.dim() {
            3 => self.linearise_n::<3, 3>(x, normal, gradient),
            5 => self.linearise_n::<5, 5>(x, normal, gradient),
            6 => self.linearise_n::<6, 6>(x, normal, gradient),
            9 => self.linearise_n::<9, 9>(x, normal, gradient),
            // Two magnets of 5 DOF.
            10 => self.linearise_n::<10, 10>(x, normal, gradient),
            _ => self.linearise_n::<0, MAX_PARAMETERS>(x, normal, gradient),
        }
    }
}

/// One reading's derivatives: the predicted field's (rig frame) by each parameter, a column of
/// three per parameter (n of the `W` used). By columns, so that a block of a model's Jacobian is
/// copied whole and each column is read as one vector.
type Columns<const W: usize> = [[f64; 3]; W];

impl PoseProblem<'_> {
    /// What the Jacobian needs of each magnet at `x`.
    #[inline(always)]
    fn magnets_at(&self, x: &[f64]) -> [MagnetAt; MAX_MAGNETS] {
        let mut at = [MagnetAt {
            state: MagnetState {
                position: Vector3::zeros(),
                moment: Vector3::zeros(),
            },
            d_direction: Matrix3x2::zeros(),
            d_strength: Vector3::zeros(),
            position_column: 0,
            direction_column: None,
            strength_column: None,
        }; MAX_MAGNETS];
        for (m, slot) in at.iter_mut().enumerate().take(self.layout.count()) {
            let (a, b) = self.tangent(x, m);
            let p = self.layout.position_index(m);
            let direction = self.magnets[m].chart.direction(a, b);
            let strength = self.strength_at(x, m);
            *slot = MagnetAt {
                state: MagnetState {
                    position: Vector3::new(x[p], x[p + 1], x[p + 2]),
                    moment: direction * strength,
                },
                d_direction: if self.layout.magnet(m).direction {
                    self.magnets[m].chart.jacobian(a, b) * strength
                } else {
                    Matrix3x2::zeros()
                },
                d_strength: direction * self.magnets[m].strength,
                position_column: p,
                direction_column: self.layout.direction_index(m),
                strength_column: self.layout.strength_index(m),
            };
        }
        at
    }

    /// For each reading k in turn: `each(k, sensor, predicted, reading, columns)` with the field
    /// predicted at the sensor (rig frame, T), the reading (sensor frame) and, when `derivatives`,
    /// the prediction's derivatives (n of the `W` columns). Stops at the first `each` that
    /// returns false, and returns whether none did.
    #[inline(always)]
    fn each_reading<const N: usize, const W: usize>(
        &self,
        x: &[f64],
        derivatives: bool,
        mut each: impl FnMut(usize, &WeightedSensor, &Vector3<f64>, &Vector3<f64>, &Columns<W>) -> bool,
    ) -> bool {
        let count = self.layout.count();
        let at = self.magnets_at(x);
        let background = self.background_at(x);
        let mut columns = [[0.0; 3]; W];
        // The background's columns are the same for every reading.
        if let (true, Some(b)) = (derivatives, self.layout.background_index()) {
            for i in 0..3 {
                columns[b + i][i] = BACKGROUND_UNIT;
            }
        }
        for (k, SensorReading { sensor, field }) in self.readings.iter().enumerate() {
            let s = &self.sensors[*sensor];
            let mut predicted = background;
            for (m, magnet) in at.iter().enumerate().take(count) {
                let model = self.magnets[m].model;
                if !derivatives {
                    predicted += model.field(&magnet.state, s.position());
                    continue;
                }
                let (field, j) = model.field_and_jacobian(&magnet.state, s.position());
                predicted += field;
                let p = magnet.position_column;
                for c in 0..3 {
                    columns[p + c] = j.d_position.fixed_columns::<1>(c).into();
                }
                if let Some(d) = magnet.direction_column {
                    let du = j.d_moment * magnet.d_direction;
                    columns[d] = du.fixed_columns::<1>(0).into();
                    columns[d + 1] = du.fixed_columns::<1>(1).into();
                }
                if let Some(d) = magnet.strength_column {
                    columns[d] = (j.d_moment * magnet.d_strength).into();
                }
            }
            if !each(k, s, &predicted, field, &columns) {
                return false;
            }
        }
        true
    }

    #[inline(always)]
    fn evaluate_n<const N: usize, const W: usize>(
        &self,
        x: &[f64],
        r: &mut [f64],
        mut jac: Option<&mut [f64]>,
    ) -> bool {
        let n = dim::<N>(self.layout.dim());
        let derivatives = jac.is_some();
        self.each_reading::<N, W>(x, derivatives, |k, s, predicted, reading, columns| {
            let Some(residual) = s.residual(predicted, reading) else {
                return false;
            };
            r[3 * k..3 * k + 3].copy_from_slice(residual.as_slice());
            if let Some(jac) = jac.as_deref_mut() {
                // The columns turned into the sensor's frame and weighted, as the residual is.
                let to_sensor = s.rig_to_sensor() * s.weight;
                let out = &mut jac[3 * n * k..3 * n * (k + 1)];
                for (c, column) in columns.iter().enumerate().take(n) {
                    let turned = to_sensor * Vector3::from(*column);
                    for i in 0..3 {
                        out[i * n + c] = turned[i];
                    }
                }
            }
            true
        })
    }

    /// The normal equations without the Jacobian: for a sensor turned by a rotation Q, its rows
    /// w Q D and residual w (Q B - b) give w^2 D^T D, w^2 D^T (B - Q^T b) and w^2 |B - Q^T b|^2,
    /// so only the reading is turned, into the rig's frame. A sensor whose matrix is not a
    /// rotation has its columns turned, as [`Problem::evaluate`] does. Summed in `W` x `W`
    /// locals (registers, for the specialised sizes), then written out.
    #[inline(always)]
    fn linearise_n<const N: usize, const W: usize>(
        &self,
        x: &[f64],
        normal: &mut [f64],
        gradient: &mut [f64],
    ) -> Option<f64> {
        let n = dim::<N>(self.layout.dim());
        let (mut a, mut g, mut cost) = ([[0.0; W]; W], [0.0; W], 0.0);
        let mut turned = [[0.0; 3]; W];
        self.each_reading::<N, W>(x, true, |_, s, predicted, reading, columns| {
            // Columns and residual, and the weight their products take: unweighted in the rig
            // frame, w^2; turned and weighted, 1.
            let (columns, e, w2) = if s.orthonormal() {
                (columns, predicted - s.to_rig(reading), s.weight * s.weight)
            } else {
                let to_sensor = s.rig_to_sensor() * s.weight;
                for (out, column) in turned.iter_mut().zip(columns).take(n) {
                    *out = (to_sensor * Vector3::from(*column)).into();
                }
                let residual = (s.rig_to_sensor() * predicted - reading) * s.weight;
                (&turned, residual, 1.0)
            };
            let we = [e[0] * w2, e[1] * w2, e[2] * w2];
            cost += we[0] * e[0] + we[1] * e[1] + we[2] * e[2];
            for i in 0..n {
                let [d0, d1, d2] = columns[i];
                g[i] += d0 * we[0] + d1 * we[1] + d2 * we[2];
                for k in i..n {
                    let [c0, c1, c2] = columns[k];
                    a[i][k] += w2 * (d0 * c0 + d1 * c1 + d2 * c2);
                }
            }
            true
        });
        for i in 0..n {
            gradient[i] = g[i];
            for k in i..n {
                normal[i * n + k] = a[i][k];
                normal[k * n + i] = a[i][k];
            }
        }
        cost.is_finite().then_some(cost)
    }
}

/// The Cramér-Rao bound of a layout's parameters for one magnet at `state` seen by `sensors`
/// (every sensor reporting): the inverse of J^T J, J the whitened Jacobian of this problem at the
/// truth, in parameter units (position m, tangent coordinates rad at the chart's centre,
/// strength in units of `state`'s strength, background in units of [`BACKGROUND_UNIT`]). None
/// when singular: some state is not determined. (The background's value does not enter.)
pub fn crlb(
    model: &dyn FieldModel,
    layout: Layout,
    state: &MagnetState,
    sensors: &[WeightedSensor],
) -> Option<DMatrix<f64>> {
    if layout == Layout::POSITION {
        // The same Fisher matrix, without the general problem's buffers (simulate asks once
        // per pose).
        return crate::crlb::position_crlb(model, state, sensors)
            .map(|c| DMatrix::from_fn(3, 3, |i, j| c[(i, j)]));
    }
    joint_crlb(&[(model, *state)], layout, sensors)
}

/// The Cramér-Rao bound of several magnets estimated jointly (`magnets`: each one's model and
/// true state, in layout order), as [`crlb`].
pub fn joint_crlb(
    magnets: &[(&dyn FieldModel, MagnetState)],
    layout: Layout,
    sensors: &[WeightedSensor],
) -> Option<DMatrix<f64>> {
    fisher(magnets, layout, sensors)?
        .try_inverse()
        .filter(|c| c.iter().all(|v| v.is_finite()))
}

/// The bound of `layout` with the first of `scene`'s magnets (model and state, layout order) at
/// `first` and the others where `scene` has them, as [`crlb`] or [`joint_crlb`].
pub fn scene_crlb(
    scene: &[(&dyn FieldModel, MagnetState)],
    layout: Layout,
    first: MagnetState,
    sensors: &[WeightedSensor],
) -> Option<DMatrix<f64>> {
    match scene.len() {
        1 => crlb(scene[0].0, layout, &first, sensors),
        _ => {
            let mut truth = scene.to_vec();
            truth[0].1 = first;
            joint_crlb(&truth, layout, sensors)
        }
    }
}

/// The first magnet's sigmas from a bound `c` of `layout`: the position's (root of its block's
/// trace, m), and the angle's (rad) and the strength's (A m^2, `strength` the one the bound was
/// evaluated at) when they are estimated; infinite where there is no bound (undetermined).
pub fn first_magnet_sigmas(
    layout: Layout,
    c: Option<&DMatrix<f64>>,
    strength: f64,
) -> (f64, Option<f64>, Option<f64>) {
    let Some(c) = c else {
        return (
            f64::INFINITY,
            layout.magnet(0).direction.then_some(f64::INFINITY),
            layout.magnet(0).strength.then_some(f64::INFINITY),
        );
    };
    let angle = layout
        .direction_index(0)
        .map(|i| (c[(i, i)] + c[(i + 1, i + 1)]).sqrt());
    // The strength parameter is in units of the strength it is evaluated at.
    let strength = layout
        .strength_index(0)
        .map(|i| c[(i, i)].sqrt() * strength);
    ((c[(0, 0)] + c[(1, 1)] + c[(2, 2)]).sqrt(), angle, strength)
}

/// The Fisher information J^T J of a layout's parameters with `magnets` (model and true state,
/// in layout order), every sensor reporting (units as in [`crlb`]). None if a model cannot be
/// evaluated there.
pub fn fisher(
    magnets: &[(&dyn FieldModel, MagnetState)],
    layout: Layout,
    sensors: &[WeightedSensor],
) -> Option<DMatrix<f64>> {
    let readings: Vec<SensorReading> = (0..sensors.len())
        .map(|k| SensorReading::new(k, Vector3::zeros()))
        .collect();
    let terms: Vec<MagnetTerm> = magnets
        .iter()
        .map(|(model, state)| MagnetTerm {
            model: *model,
            chart: DirectionChart::at(&state.moment),
            strength: state.moment.norm(),
        })
        .collect();
    let mut problem = PoseProblem {
        layout,
        magnets: &terms,
        background: Vector3::zeros(),
        sensors,
        readings: &readings,
    };
    let n = layout.dim();
    let mut x = vec![0.0; n];
    for (m, (_, state)) in magnets.iter().enumerate() {
        problem.set_magnet(m, &state.position, state.moment.norm(), &mut x);
    }
    let mut r = vec![0.0; 3 * sensors.len()];
    let mut jac = vec![0.0; 3 * sensors.len() * n];
    if !problem.evaluate(&x, &mut r, Some(&mut jac)) {
        return None;
    }
    let j = DMatrix::from_row_slice(3 * sensors.len(), n, &jac);
    Some(j.transpose() * j)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::MagnetStates;
    use magtrack_core::field::central_difference_jacobian;
    use magtrack_core::SensorPose;
    use nalgebra::Matrix3;

    /// A point dipole written out here (Eq. 1), so the problem is tested without a plugin.
    #[derive(Debug, serde::Serialize, serde::Deserialize)]
    struct TestDipole;

    #[typetag::serde(name = "test-dipole")]
    impl FieldModel for TestDipole {
        fn moment(&self) -> f64 {
            1.0
        }
        fn field(&self, magnet: &MagnetState, point: &Vector3<f64>) -> Vector3<f64> {
            let r = point - magnet.position;
            let d = r.norm();
            let u = r / d;
            (u * (3.0 * magnet.moment.dot(&u)) - magnet.moment) * (1e-7 / d.powi(3))
        }
        fn field_and_jacobian(
            &self,
            magnet: &MagnetState,
            point: &Vector3<f64>,
        ) -> (Vector3<f64>, magtrack_core::FieldJacobian) {
            central_difference_jacobian(self, magnet, point)
        }
    }

    fn sensors() -> Vec<WeightedSensor> {
        [
            (-0.1, 0.0, 0.0),
            (0.1, 0.02, 0.0),
            (0.0, 0.12, 0.01),
            (0.03, -0.1, -0.02),
        ]
        .iter()
        .enumerate()
        .map(|(k, &(x, y, z))| {
            // Turned so that the problem's rig-to-sensor matrices are these rotations.
            let rig_to_sensor =
                nalgebra::Rotation3::from_euler_angles(0.1 * k as f64, -0.2, 0.3 * k as f64);
            let pose = SensorPose::new(Vector3::new(x, y, z), rig_to_sensor.inverse().into_inner());
            WeightedSensor::new(pose, 1e7)
        })
        .collect()
    }

    fn layouts() -> Vec<Layout> {
        let mut all = Vec::new();
        for bits in 0..8 {
            let states = MagnetStates {
                direction: bits & 1 != 0,
                strength: bits & 2 != 0,
            };
            all.push(Layout::single(states, bits & 4 != 0));
        }
        // Two magnets, one turning and one of unknown strength, in a background; and two
        // estimating everything.
        let axis = MagnetStates {
            direction: true,
            strength: false,
        };
        let strength = MagnetStates {
            direction: false,
            strength: true,
        };
        all.push(Layout::new(&[axis, strength], true).unwrap());
        let both = MagnetStates {
            direction: true,
            strength: true,
        };
        all.push(Layout::new(&[both, both], false).unwrap());
        all
    }

    /// For every layout of `layouts()`: the problem of `sensors` and `readings` with one or two
    /// magnets (a tilted axis each), and parameters at a point off the chart's centre with a
    /// background, to `check`.
    fn at_every_layout(
        sensors: &[WeightedSensor],
        readings: &[SensorReading],
        mut check: impl FnMut(Layout, &mut PoseProblem, &[f64]),
    ) {
        let magnets = [
            (
                Vector3::new(0.02, -0.01, 0.15),
                Vector3::new(0.2, -0.3, 1.0),
            ),
            (Vector3::new(-0.04, 0.03, 0.11), Vector3::new(1.0, 0.1, 0.2)),
        ];
        for layout in layouts() {
            let terms: Vec<MagnetTerm> = magnets[..layout.count()]
                .iter()
                .map(|(_, axis)| MagnetTerm {
                    model: &TestDipole,
                    chart: DirectionChart::at(axis),
                    strength: 1.2,
                })
                .collect();
            let mut problem = PoseProblem {
                layout,
                magnets: &terms,
                background: Vector3::new(1e-5, 2e-5, -4e-5),
                sensors,
                readings,
            };
            let mut x = vec![0.0; layout.dim()];
            for (m, (position, _)) in magnets[..layout.count()].iter().enumerate() {
                problem.set_magnet(m, position, 1.1, &mut x);
                if let Some(i) = layout.direction_index(m) {
                    x[i] = 0.3;
                    x[i + 1] = -0.2;
                }
            }
            problem.set_background(&Vector3::new(2e-5, -1e-5, 3e-5), &mut x);
            check(layout, &mut problem, &x);
        }
    }

    #[test]
    fn the_jacobian_of_every_layout_matches_central_differences() {
        let sensors = sensors();
        let readings: Vec<_> = (0..sensors.len())
            .map(|k| SensorReading::new(k, Vector3::new(1e-6, -2e-6, 3e-6)))
            .collect();
        at_every_layout(&sensors, &readings, |layout, problem, x| {
            let n = layout.dim();
            let x = x.to_vec();
            let m = 3 * sensors.len();
            let (mut r, mut jac) = (vec![0.0; m], vec![f64::NAN; m * n]);
            assert!(problem.evaluate(&x, &mut r, Some(&mut jac)));
            for c in 0..n {
                let h = 1e-7;
                let (mut plus, mut minus) = (x.clone(), x.clone());
                plus[c] += h;
                minus[c] -= h;
                let (mut rp, mut rm) = (vec![0.0; m], vec![0.0; m]);
                problem.evaluate(&plus, &mut rp, None);
                problem.evaluate(&minus, &mut rm, None);
                for row in 0..m {
                    let numeric = (rp[row] - rm[row]) / (2.0 * h);
                    let analytic = jac[row * n + c];
                    let scale = numeric.abs().max(1.0);
                    assert!(
                        (numeric - analytic).abs() < 1e-5 * scale,
                        "{layout:?}, residual {row}, parameter {c}: {analytic} vs {numeric}"
                    );
                }
            }
        });
    }

    #[test]
    fn the_normal_equations_formed_without_the_jacobian_are_those_of_the_jacobian() {
        // The turned sensors of `sensors()`, and one whose matrix is no rotation (a gain of 2 %
        // folded in), which must take the general path.
        let mut sensors = sensors();
        let skewed = SensorPose::new(
            Vector3::new(0.05, 0.05, -0.03),
            nalgebra::Rotation3::from_euler_angles(0.4, 0.1, -0.7).into_inner() * 1.02,
        );
        sensors.push(WeightedSensor::new(skewed, 2e6));
        assert!(!sensors[4].orthonormal() && sensors[..4].iter().all(|s| s.orthonormal()));
        let readings: Vec<_> = (0..sensors.len())
            .map(|k| SensorReading::new(k, Vector3::new(1e-6, -2e-6 * k as f64, 3e-6)))
            .collect();
        at_every_layout(&sensors, &readings, |layout, problem, x| {
            let (n, m) = (layout.dim(), problem.num_residuals());
            let (mut r, mut jac) = (vec![0.0; m], vec![0.0; m * n]);
            assert!(problem.evaluate(&x, &mut r, Some(&mut jac)));
            let (mut normal, mut gradient) = (vec![0.0; n * n], vec![0.0; n]);
            magtrack_core::linalg::normal_equations(&jac, &r, n, &mut normal, &mut gradient);
            let cost: f64 = r.iter().map(|v| v * v).sum();
            let (mut fast_normal, mut fast_gradient) = (vec![f64::NAN; n * n], vec![f64::NAN; n]);
            let fast_cost = problem
                .linearise(&x, &mut [], &mut [], &mut fast_normal, &mut fast_gradient)
                .unwrap();
            assert!((fast_cost - cost).abs() <= 1e-12 * cost, "{layout:?}");
            // Each entry against the scale of its row and column (entries of J^T J can cancel to
            // nearly zero).
            for i in 0..n {
                let scale = gradient[i].abs().max((normal[i * n + i] * cost).sqrt());
                assert!(
                    (fast_gradient[i] - gradient[i]).abs() <= 1e-12 * scale,
                    "{layout:?} gradient {i}: {} vs {}",
                    fast_gradient[i],
                    gradient[i]
                );
                for k in 0..n {
                    let scale = (normal[i * n + i] * normal[k * n + k]).sqrt();
                    assert!(
                        (fast_normal[i * n + k] - normal[i * n + k]).abs() <= 1e-12 * scale,
                        "{layout:?} normal ({i}, {k}): {} vs {}",
                        fast_normal[i * n + k],
                        normal[i * n + k]
                    );
                }
            }
        });
    }

    #[test]
    fn two_magnets_predict_the_sum_of_their_fields() {
        let sensors = sensors();
        let (a, b) = (
            MagnetState {
                position: Vector3::new(0.02, -0.01, 0.15),
                moment: Vector3::new(0.0, 0.3, 1.0),
            },
            MagnetState {
                position: Vector3::new(-0.05, 0.04, 0.12),
                moment: Vector3::new(0.8, 0.0, -0.2),
            },
        );
        let background = Vector3::new(1e-5, -3e-5, 2e-5);
        let readings: Vec<_> = sensors
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let field = TestDipole.field(&a, s.position())
                    + TestDipole.field(&b, s.position())
                    + background;
                SensorReading::new(k, s.to_sensor(&field))
            })
            .collect();
        let terms: Vec<MagnetTerm> = [a, b]
            .iter()
            .map(|t| MagnetTerm {
                model: &TestDipole,
                chart: DirectionChart::at(&t.moment),
                strength: t.moment.norm(),
            })
            .collect();
        let layout = Layout::new(&[MagnetStates::default(); 2], false).unwrap();
        let mut problem = PoseProblem {
            layout,
            magnets: &terms,
            background,
            sensors: &sensors,
            readings: &readings,
        };
        let mut x = vec![0.0; layout.dim()];
        problem.set_magnet(0, &a.position, a.moment.norm(), &mut x);
        problem.set_magnet(1, &b.position, b.moment.norm(), &mut x);
        let mut r = vec![1.0; 3 * sensors.len()];
        assert!(problem.evaluate(&x, &mut r, None));
        assert!(r.iter().all(|v| v.abs() < 1e-9), "{r:?}");
        // Without the second magnet the same readings do not fit.
        let one = Layout::POSITION;
        let mut alone = PoseProblem {
            layout: one,
            magnets: &terms[..1],
            background,
            sensors: &sensors,
            readings: &readings,
        };
        assert!(alone.evaluate(&x[..3], &mut r, None));
        assert!(r.iter().any(|v| v.abs() > 1.0));
    }

    #[test]
    fn the_position_block_of_the_bound_is_the_position_bound_when_only_position_is_estimated() {
        let sensors = sensors();
        let state = MagnetState {
            position: Vector3::new(0.01, 0.02, 0.12),
            moment: Vector3::new(0.1, 0.0, 1.0),
        };
        let full = crlb(&TestDipole, Layout::POSITION, &state, &sensors).unwrap();
        let position = crate::crlb::position_crlb(&TestDipole, &state, &sensors).unwrap();
        let full3 = Matrix3::from_fn(|i, j| full[(i, j)]);
        assert!((full3 - position).norm() < 1e-9 * position.norm());
        // Estimating more states can only widen the position's bound.
        let more = crlb(
            &TestDipole,
            Layout::single(
                MagnetStates {
                    direction: true,
                    strength: true,
                },
                true,
            ),
            &state,
            &sensors,
        )
        .unwrap();
        for i in 0..3 {
            assert!(more[(i, i)] >= full[(i, i)] * (1.0 - 1e-12));
        }
    }
}
