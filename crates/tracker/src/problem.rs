//! The position problem (Eq. 2-3): find the magnet position p minimising
//! sum_k |(R_k^T B(p_k - p) - b_k) / sigma_k|^2 over the sensors k that reported in this frame.

use crate::weighted_sensor::WeightedSensor;
use magtrack_core::{FieldModel, MagnetState, Problem, SensorReading};
use nalgebra::Vector3;

/// One frame's position problem. `readings` pairs a sensor index with its reading (T, sensor frame).
pub struct PositionProblem<'a> {
    pub model: &'a dyn FieldModel,
    /// Known moment vector, A m^2.
    pub moment: Vector3<f64>,
    pub sensors: &'a [WeightedSensor],
    pub readings: &'a [SensorReading],
}

impl PositionProblem<'_> {
    fn state(&self, x: &[f64]) -> MagnetState {
        MagnetState {
            position: Vector3::new(x[0], x[1], x[2]),
            moment: self.moment,
        }
    }
}

impl Problem for PositionProblem<'_> {
    fn num_params(&self) -> usize {
        3
    }

    fn num_residuals(&self) -> usize {
        3 * self.readings.len()
    }

    fn evaluate(&mut self, x: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) -> bool {
        let state = self.state(x);
        let mut jac = jac;
        for (
            k,
            SensorReading {
                sensor,
                field: reading,
            },
        ) in self.readings.iter().enumerate()
        {
            let s = &self.sensors[*sensor];
            let predicted = match jac.as_deref_mut() {
                Some(jac) => {
                    let (field, j) = self.model.field_and_jacobian(&state, s.position());
                    let block = s.rig_to_sensor() * j.d_position * s.weight;
                    let rows = &mut jac[9 * k..9 * k + 9];
                    for i in 0..3 {
                        for c in 0..3 {
                            rows[i * 3 + c] = block[(i, c)];
                        }
                    }
                    field
                }
                None => self.model.field(&state, s.position()),
            };
            let residual = (s.rig_to_sensor() * predicted - reading) * s.weight;
            if !residual.iter().all(|v| v.is_finite()) {
                return false;
            }
            r[3 * k..3 * k + 3].copy_from_slice(residual.as_slice());
        }
        true
    }
}
