//! The Cramér-Rao bound: for unbiased estimates from readings with Gaussian noise of covariance
//! Sigma, cov(p) >= (J^T Sigma^-1 J)^-1 (the inverse Fisher information), J = dB/dp at the truth.

use crate::weighted_sensor::WeightedSensor;
use magtrack_core::{FieldModel, MagnetState};
use nalgebra::Matrix3;

/// Position CRLB (m^2) for a magnet at `state` seen by `sensors`; None when the Fisher information
/// is singular (the position is not determined).
pub fn position_crlb(
    model: &dyn FieldModel,
    state: &MagnetState,
    sensors: &[WeightedSensor],
) -> Option<Matrix3<f64>> {
    position_fisher(model, state, sensors)
        .cholesky()
        .map(|c| c.inverse())
}

/// The Fisher information of the magnet's position, J^T Sigma^-1 J (1/m^2), J = dB/dp at
/// `state`, each sensor's rows whitened by its weight.
pub fn position_fisher(
    model: &dyn FieldModel,
    state: &MagnetState,
    sensors: &[WeightedSensor],
) -> Matrix3<f64> {
    let mut fisher = Matrix3::zeros();
    for s in sensors {
        let (_, j) = model.field_and_jacobian(state, s.position());
        let jw = s.rig_to_sensor() * j.d_position * s.weight;
        fisher += jw.transpose() * jw;
    }
    fisher
}
