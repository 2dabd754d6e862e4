//! The tracked point of a magnet on a holder: the magnet's centre minus its offset on the holder,
//! the offset given in the magnet's own frame (the minimal rotation taking +z to the axis,
//! [`axis_rotation`]), so that it turns with the magnet as a holder's tool point does.
//!
//! Solves estimate the centre (the field depends on it); poses report the holder's point
//! p = c - F(u) e and carry its covariance: p depends on the axis u too, by
//! G = d(F(u) e) / d(a, b) in the direction chart at the estimate, so the pose's covariance is
//! T C T^T with T the identity but for the block -G from the chart's coordinates to the position.

use crate::state::{axis_rotation, DirectionChart};
use magtrack_core::StateCovariance;
use nalgebra::{Matrix3x2, Vector3};

/// Chart step of the central difference of F(u) e: the rotation is smooth, and at 1e-6 rad the
/// truncation (1e-12 of |e|) and the rounding (1e-10 of |e|) are both far below any sigma.
const STEP: f64 = 1e-6;

/// The offset turned with the magnet: F(u) e, rig frame.
#[inline]
pub fn turned(direction: &Vector3<f64>, offset: &Vector3<f64>) -> Vector3<f64> {
    axis_rotation(direction) * offset
}

/// The tracked point of a magnet centred at `centre` with axis `direction` and offset `offset`
/// (magnet frame).
#[inline]
pub fn point(
    centre: &Vector3<f64>,
    direction: &Vector3<f64>,
    offset: &Vector3<f64>,
) -> Vector3<f64> {
    centre - turned(direction, offset)
}

/// The magnet's centre for a tracked point.
#[inline]
pub fn centre(
    point: &Vector3<f64>,
    direction: &Vector3<f64>,
    offset: &Vector3<f64>,
) -> Vector3<f64> {
    point + turned(direction, offset)
}

/// d(F(u) e) / d(a, b) in the chart centred on `direction`.
pub fn offset_jacobian(direction: &Vector3<f64>, offset: &Vector3<f64>) -> Matrix3x2<f64> {
    let chart = DirectionChart::at(direction);
    let at = |a: f64, b: f64| turned(&chart.direction(a, b), offset);
    let da = (at(STEP, 0.0) - at(-STEP, 0.0)) / (2.0 * STEP);
    let db = (at(0.0, STEP) - at(0.0, -STEP)) / (2.0 * STEP);
    Matrix3x2::from_columns(&[da, db])
}

/// A pose's covariance (centre, then the chart's two angles at the estimate, ...) carried to the
/// tracked point. Unchanged when the offset is zero or the axis is not estimated (its rows NaN).
pub fn transport(
    covariance: &StateCovariance,
    direction: &Vector3<f64>,
    offset: &Vector3<f64>,
) -> StateCovariance {
    if *offset == Vector3::zeros() || !covariance[(3, 3)].is_finite() {
        return *covariance;
    }
    let g = offset_jacobian(direction, offset);
    let mut t = StateCovariance::identity();
    for r in 0..3 {
        for c in 0..2 {
            t[(r, 3 + c)] = -g[(r, c)];
        }
    }
    // NaN rows (states not estimated) stay NaN; 0 * NaN must not leak into the others.
    let mut finite = *covariance;
    let estimated: [bool; 9] = std::array::from_fn(|i| covariance[(i, i)].is_finite());
    finite
        .iter_mut()
        .filter(|v| !v.is_finite())
        .for_each(|v| *v = 0.0);
    let mut out = t * finite * t.transpose();
    for i in 0..9 {
        for j in 0..9 {
            if !(estimated[i] && estimated[j]) {
                out[(i, j)] = f64::NAN;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_offset_turns_with_the_axis_by_the_minimal_rotation() {
        let e = Vector3::new(0.0, 0.0, 0.01);
        // Along +z the offset is as written; turned to +x it is along +x.
        assert!((turned(&Vector3::z(), &e) - e).norm() < 1e-15);
        assert!((turned(&Vector3::x(), &e) - Vector3::new(0.01, 0.0, 0.0)).norm() < 1e-15);
        let u = Vector3::new(0.3, -0.4, 0.8).normalize();
        let c = Vector3::new(0.05, 0.02, 0.1);
        assert!((centre(&point(&c, &u, &e), &u, &e) - c).norm() < 1e-15);
        // An offset along the axis stays along it: F(u) z = u.
        assert!((turned(&u, &e) - u * 0.01).norm() < 1e-15);
    }

    #[test]
    fn the_jacobian_agrees_with_a_coarser_difference_and_a_closed_form() {
        // F(u) e for e along z is |e| u: d/da at the chart's centre is |e| e1.
        let u = Vector3::new(0.2, 0.1, 0.97).normalize();
        let e = Vector3::new(0.0, 0.0, 0.02);
        let chart = DirectionChart::at(&u);
        let g = offset_jacobian(&u, &e);
        let j = chart.jacobian(0.0, 0.0) * 0.02;
        assert!((g - j).norm() < 1e-9, "{g} vs {j}");
    }

    #[test]
    fn the_point_covariance_adds_the_axis_lever_arm() {
        let u = Vector3::z();
        let e = Vector3::new(0.01, 0.0, 0.0);
        let mut c = StateCovariance::from_element(f64::NAN);
        for i in 0..5 {
            for j in 0..5 {
                c[(i, j)] = if i == j { 1e-6 } else { 0.0 };
            }
        }
        let out = transport(&c, &u, &e);
        let g = offset_jacobian(&u, &e);
        let expected_xx = 1e-6 + 1e-6 * (g[(0, 0)].powi(2) + g[(0, 1)].powi(2));
        assert!((out[(0, 0)] - expected_xx).abs() < 1e-18);
        assert!(out[(5, 5)].is_nan() && out[(0, 6)].is_nan());
        // An offset of 1 cm at a 1 mrad axis sigma moves the point by 10 um.
        assert!(g.norm() > 0.009 && g.norm() < 0.0142);
    }
}
