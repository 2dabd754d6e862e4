//! Field models: the magnetic flux density a magnet produces at a point, and its derivatives.

use nalgebra::{Matrix3, Vector3};
use std::fmt::Debug;

/// Permeability of free space, T m / A (CODATA 2018: 1.25663706212e-6).
pub const MU0: f64 = 1.256_637_062_12e-6;

/// The state of one magnet in the rig frame: where it is and its moment vector.
///
/// The moment vector carries both orientation (its direction) and strength (its norm, A m^2), so a
/// model's derivative with respect to it serves every estimated state (orientation, strength).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagnetState {
    /// Magnet centre, m.
    pub position: Vector3<f64>,
    /// Magnetic moment, A m^2.
    pub moment: Vector3<f64>,
}

/// Derivatives of the field (T) with respect to the magnet's states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldJacobian {
    /// dB_i / dp_j, p = magnet position: T / m.
    pub d_position: Matrix3<f64>,
    /// dB_i / dm_j, m = moment vector: T / (A m^2).
    pub d_moment: Matrix3<f64>,
}

/// A model of the field of one magnet. Plugins implement it; a custom model only has to provide
/// [`FieldModel::field`] and [`FieldModel::moment`]: the Jacobian falls back to central differences.
///
/// A point dipole written as a plugin would write it (a rig then names it
/// `model = { type = "point", moment = 0.5 }`; a plugin crate also registers its catalog entry
/// with [`register_plugin!`](crate::register_plugin)), checked on its axis against the closed
/// form 2 mu0 m / (4 pi r^3) and falling off as r^-4 there:
///
/// ```
/// use magtrack_core::{FieldModel, MagnetState, MU0};
/// use nalgebra::Vector3;
/// use serde::{Deserialize, Serialize};
///
/// #[derive(Debug, Serialize, Deserialize)]
/// struct Point {
///     moment: f64,
/// }
///
/// #[typetag::serde(name = "point")]
/// impl FieldModel for Point {
///     fn moment(&self) -> f64 {
///         self.moment
///     }
///
///     fn field(&self, magnet: &MagnetState, point: &Vector3<f64>) -> Vector3<f64> {
///         let r = point - magnet.position;
///         let d = r.norm();
///         MU0 / (4.0 * std::f64::consts::PI)
///             * (3.0 * r * r.dot(&magnet.moment) / d.powi(5) - magnet.moment / d.powi(3))
///     }
/// }
///
/// let model: Box<dyn FieldModel> = serde_json::from_str(r#"{"type": "point", "moment": 0.5}"#).unwrap();
/// let magnet = MagnetState { position: Vector3::zeros(), moment: Vector3::z() * model.moment() };
/// let on_axis = Vector3::new(0.0, 0.0, 0.1);
/// let b = model.field(&magnet, &on_axis);
/// let closed_form = 2.0 * MU0 * 0.5 / (4.0 * std::f64::consts::PI * 0.1f64.powi(3));
/// assert!((b.z - closed_form).abs() < 1e-12 * closed_form);
/// // The default Jacobian (central differences) by the magnet's position: on the axis, a magnet
/// // moved towards the point by dz raises Bz by 3 Bz dz / z.
/// let (_, jacobian) = model.field_and_jacobian(&magnet, &on_axis);
/// let expected = 3.0 * b.z / on_axis.z;
/// assert!((jacobian.d_position[(2, 2)] - expected).abs() < 1e-6 * expected);
/// ```
#[typetag::serde(tag = "type")]
pub trait FieldModel: Debug + Send + Sync {
    /// Moment magnitude from the model's own parameters (e.g. remanence and volume), A m^2.
    fn moment(&self) -> f64;

    /// Geometry for models that have one, reported by `magtrack rig` (SI units).
    fn geometry(&self) -> Option<serde_json::Value> {
        None
    }

    /// Checks the model's parameters; the error names the key and the bad value.
    fn validate(&self) -> Result<(), crate::error::Invalid> {
        Ok(())
    }

    /// Flux density (T, rig frame) at `point` (m, rig frame).
    fn field(&self, magnet: &MagnetState, point: &Vector3<f64>) -> Vector3<f64>;

    /// Field and its Jacobian. The default takes central differences of [`FieldModel::field`].
    fn field_and_jacobian(
        &self,
        magnet: &MagnetState,
        point: &Vector3<f64>,
    ) -> (Vector3<f64>, FieldJacobian) {
        central_difference_jacobian(self, magnet, point)
    }
}

/// Central differences of a model's field: the default Jacobian, and the reference every analytic
/// Jacobian is tested against. Steps scale with the distance and the moment so they stay relative.
pub fn central_difference_jacobian<M: FieldModel + ?Sized>(
    model: &M,
    magnet: &MagnetState,
    point: &Vector3<f64>,
) -> (Vector3<f64>, FieldJacobian) {
    let field = model.field(magnet, point);
    let distance = (point - magnet.position).norm().max(1e-6);
    let h_position = 1e-6 * distance;
    let h_moment = 1e-6 * magnet.moment.norm().max(1e-12);
    let mut d_position = Matrix3::zeros();
    let mut d_moment = Matrix3::zeros();
    for j in 0..3 {
        let mut plus = *magnet;
        let mut minus = *magnet;
        plus.position[j] += h_position;
        minus.position[j] -= h_position;
        let column = (model.field(&plus, point) - model.field(&minus, point)) / (2.0 * h_position);
        d_position.set_column(j, &column);

        let mut plus = *magnet;
        let mut minus = *magnet;
        plus.moment[j] += h_moment;
        minus.moment[j] -= h_moment;
        let column = (model.field(&plus, point) - model.field(&minus, point)) / (2.0 * h_moment);
        d_moment.set_column(j, &column);
    }
    (
        field,
        FieldJacobian {
            d_position,
            d_moment,
        },
    )
}
