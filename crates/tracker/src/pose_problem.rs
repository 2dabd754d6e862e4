//! The pose problem: find the states in a [`Layout`] (position, and optionally the moment's
//! direction and strength, and a uniform background g) minimising
//! sum_k |(R_k^T (B(p_k - p, m) + g) - b_k) / sigma_k|^2 over the sensors k that reported. The moment is m = s u, u = chart(a, b): the model's d_position and
//! d_moment Jacobians chain through the direction chart analytically. The Cramér-Rao bound of
//! any layout comes from this same Jacobian.

use crate::problem::SensorGeometry;
use crate::state::{DirectionChart, Layout, BACKGROUND_UNIT};
use magtrack_core::{FieldModel, MagnetState, Problem};
use nalgebra::{DMatrix, Vector3};

/// One frame's problem for the states in `layout`. States not estimated are held at `chart`'s
/// centre (direction) and `strength`.
pub struct PoseProblem<'a> {
    pub model: &'a dyn FieldModel,
    pub layout: Layout,
    /// The direction's chart: its centre is the fixed direction, or the reference the tangent
    /// coordinates are measured from.
    pub chart: DirectionChart,
    /// The fixed strength, or the scale of the strength parameter (parameter 1 = this), A m^2.
    pub strength: f64,
    /// The fixed background (rig frame, T), when it is not estimated.
    pub background: Vector3<f64>,
    pub sensors: &'a [SensorGeometry],
    pub readings: &'a [(usize, Vector3<f64>)],
}

impl PoseProblem<'_> {
    /// The magnet at parameters `x`.
    pub fn state(&self, x: &[f64]) -> MagnetState {
        let (a, b) = self.tangent(x);
        MagnetState {
            position: Vector3::new(x[0], x[1], x[2]),
            moment: self.chart.direction(a, b) * self.strength_at(x),
        }
    }

    /// The moment's unit direction at `x`.
    pub fn direction(&self, x: &[f64]) -> Vector3<f64> {
        let (a, b) = self.tangent(x);
        self.chart.direction(a, b)
    }

    /// The moment's magnitude at `x`, A m^2.
    pub fn strength_at(&self, x: &[f64]) -> f64 {
        self.layout
            .strength_index()
            .map_or(self.strength, |i| x[i] * self.strength)
    }

    /// The background at `x`, T, rig frame.
    pub fn background_at(&self, x: &[f64]) -> Vector3<f64> {
        self.layout.background_index().map_or(self.background, |i| {
            Vector3::new(x[i], x[i + 1], x[i + 2]) * BACKGROUND_UNIT
        })
    }

    fn tangent(&self, x: &[f64]) -> (f64, f64) {
        self.layout
            .direction_index()
            .map_or((0.0, 0.0), |i| (x[i], x[i + 1]))
    }

    /// The parameters of a magnet at `position` with moment along the chart's centre and of
    /// strength `strength` (A m^2), in `background` (T): the start of a solve.
    pub fn parameters(
        &self,
        position: &Vector3<f64>,
        strength: f64,
        background: &Vector3<f64>,
        x: &mut [f64],
    ) {
        x[..3].copy_from_slice(position.as_slice());
        if let Some(i) = self.layout.direction_index() {
            x[i] = 0.0;
            x[i + 1] = 0.0;
        }
        if let Some(i) = self.layout.strength_index() {
            x[i] = strength / self.strength;
        }
        if let Some(i) = self.layout.background_index() {
            for c in 0..3 {
                x[i + c] = background[c] / BACKGROUND_UNIT;
            }
        }
    }
}

impl Problem for PoseProblem<'_> {
    fn num_params(&self) -> usize {
        self.layout.dim()
    }

    fn num_residuals(&self) -> usize {
        3 * self.readings.len()
    }

    fn evaluate(&mut self, x: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) -> bool {
        let n = self.layout.dim();
        let state = self.state(x);
        let (a, b) = self.tangent(x);
        let strength = self.strength_at(x);
        let direction = state.moment / strength;
        let d_direction = self.layout.direction.then(|| self.chart.jacobian(a, b));
        let background = self.background_at(x);
        let mut jac = jac;
        for (k, (sensor, reading)) in self.readings.iter().enumerate() {
            let s = &self.sensors[*sensor];
            let predicted = match jac.as_deref_mut() {
                Some(jac) => {
                    let (field, j) = self.model.field_and_jacobian(&state, &s.position);
                    let rows = &mut jac[3 * n * k..3 * n * (k + 1)];
                    let to_sensor = s.rig_to_sensor * s.weight;
                    let position = to_sensor * j.d_position;
                    let moment = to_sensor * j.d_moment;
                    for i in 0..3 {
                        let row = &mut rows[i * n..(i + 1) * n];
                        for c in 0..3 {
                            row[c] = position[(i, c)];
                        }
                        if let (Some(d), Some(at)) = (&d_direction, self.layout.direction_index()) {
                            let du = moment * d * strength;
                            row[at] = du[(i, 0)];
                            row[at + 1] = du[(i, 1)];
                        }
                        if let Some(at) = self.layout.strength_index() {
                            row[at] = (moment * direction)[i] * self.strength;
                        }
                        if let Some(at) = self.layout.background_index() {
                            for c in 0..3 {
                                row[at + c] = to_sensor[(i, c)] * BACKGROUND_UNIT;
                            }
                        }
                    }
                    field
                }
                None => self.model.field(&state, &s.position),
            };
            let residual = (s.rig_to_sensor * (predicted + background) - reading) * s.weight;
            if !residual.iter().all(|v| v.is_finite()) {
                return false;
            }
            r[3 * k..3 * k + 3].copy_from_slice(residual.as_slice());
        }
        true
    }
}

/// The Cramér-Rao bound of a layout's parameters for a magnet at `state` seen by `sensors`
/// (every sensor reporting): the inverse of J^T J, J the whitened Jacobian of this problem at the
/// truth, in parameter units (position m, tangent coordinates rad at the chart's centre,
/// strength in units of `state`'s strength, background in units of [`BACKGROUND_UNIT`]). None
/// when singular: some state is not determined. (The background's value does not enter.)
pub fn crlb(
    model: &dyn FieldModel,
    layout: Layout,
    state: &MagnetState,
    sensors: &[SensorGeometry],
) -> Option<DMatrix<f64>> {
    if layout == Layout::POSITION {
        // The same Fisher matrix, without the general problem's buffers (simulate asks once
        // per pose).
        return crate::crlb::position_crlb(model, state, sensors)
            .map(|c| DMatrix::from_fn(3, 3, |i, j| c[(i, j)]));
    }
    fisher(model, layout, state, sensors)?
        .try_inverse()
        .filter(|c| c.iter().all(|v| v.is_finite()))
}

/// The Fisher information J^T J of a layout's parameters at `state`, every sensor reporting
/// (units as in [`crlb`]). None if the model cannot be evaluated there.
pub fn fisher(
    model: &dyn FieldModel,
    layout: Layout,
    state: &MagnetState,
    sensors: &[SensorGeometry],
) -> Option<DMatrix<f64>> {
    let strength = state.moment.norm();
    let readings: Vec<(usize, Vector3<f64>)> =
        (0..sensors.len()).map(|k| (k, Vector3::zeros())).collect();
    let mut problem = PoseProblem {
        model,
        layout,
        chart: DirectionChart::at(&state.moment),
        strength,
        background: Vector3::zeros(),
        sensors,
        readings: &readings,
    };
    let n = layout.dim();
    let mut x = vec![0.0; n];
    problem.parameters(&state.position, strength, &Vector3::zeros(), &mut x);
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
    use magtrack_core::field::central_difference_jacobian;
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

    fn sensors() -> Vec<SensorGeometry> {
        [
            (-0.1, 0.0, 0.0),
            (0.1, 0.02, 0.0),
            (0.0, 0.12, 0.01),
            (0.03, -0.1, -0.02),
        ]
        .iter()
        .enumerate()
        .map(|(k, &(x, y, z))| SensorGeometry {
            position: Vector3::new(x, y, z),
            rig_to_sensor: nalgebra::Rotation3::from_euler_angles(
                0.1 * k as f64,
                -0.2,
                0.3 * k as f64,
            )
            .into_inner(),
            weight: 1e7,
        })
        .collect()
    }

    fn layouts() -> Vec<Layout> {
        let mut all = Vec::new();
        for bits in 0..8 {
            all.push(Layout {
                direction: bits & 1 != 0,
                strength: bits & 2 != 0,
                background: bits & 4 != 0,
            });
        }
        all
    }

    #[test]
    fn the_jacobian_of_every_layout_matches_central_differences() {
        let sensors = sensors();
        let readings: Vec<_> = (0..sensors.len())
            .map(|k| (k, Vector3::new(1e-6, -2e-6, 3e-6)))
            .collect();
        for layout in layouts() {
            let mut problem = PoseProblem {
                model: &TestDipole,
                layout,
                chart: DirectionChart::at(&Vector3::new(0.2, -0.3, 1.0)),
                strength: 1.2,
                background: Vector3::new(1e-5, 2e-5, -4e-5),
                sensors: &sensors,
                readings: &readings,
            };
            let n = layout.dim();
            let mut x = vec![0.0; n];
            problem.parameters(
                &Vector3::new(0.02, -0.01, 0.15),
                1.1,
                &Vector3::new(2e-5, -1e-5, 3e-5),
                &mut x,
            );
            if let Some(i) = layout.direction_index() {
                x[i] = 0.3;
                x[i + 1] = -0.2;
            }
            let m = 3 * sensors.len();
            let (mut r, mut jac) = (vec![0.0; m], vec![0.0; m * n]);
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
        }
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
            Layout {
                direction: true,
                strength: true,
                background: true,
            },
            &state,
            &sensors,
        )
        .unwrap();
        for i in 0..3 {
            assert!(more[(i, i)] >= full[(i, i)] * (1.0 - 1e-12));
        }
    }
}
