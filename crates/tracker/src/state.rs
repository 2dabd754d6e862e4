//! The estimated states and how a solver sees them. The magnet's position is always estimated;
//! the direction of its moment (2 degrees of freedom, for an axially symmetric magnet), its
//! strength (A m^2) and a uniform background field in the rig frame (the Earth's, when the rig
//! moves or it is not re-captured; 3 degrees of freedom) may be. A direction is a unit vector: the solver steps in a chart, tangent
//! coordinates (a, b) about a reference direction u0, u = (u0 + a e1 + b e2) / |...|, which has
//! no singularity within 90 degrees of u0; the tracker re-centres the chart on each estimate.

use magtrack_core::rig::EstimatedState;
use magtrack_core::Invalid;
use nalgebra::{Matrix3x2, UnitQuaternion, Vector3};

/// The orientation reported for a magnet whose axis is `direction`: the rotation taking the
/// magnet's own z axis (its moment) to `direction` by the shortest arc. The roll about the axis
/// is not observable for an axially symmetric magnet; this convention fixes it (for an axis
/// pointing down, -z, the half turn about x).
pub fn axis_rotation(direction: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::z(), direction).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// Which states a solve estimates, and where they sit in its parameter vector: position at
/// 0..3, then the direction's tangent coordinates, then strength (relative to a scale), then the
/// background (in units of [`BACKGROUND_UNIT`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Layout {
    pub direction: bool,
    pub strength: bool,
    pub background: bool,
}

/// The background parameters' unit, T (0.1 G): keeps them of order one, like the others.
pub const BACKGROUND_UNIT: f64 = 1e-5;

impl Layout {
    /// Position only: the seed study's tracker.
    pub const POSITION: Layout = Layout {
        direction: false,
        strength: false,
        background: false,
    };

    /// The layout of a rig's `[tracking] estimate` list.
    pub fn of(estimate: &[EstimatedState]) -> Result<Layout, Invalid> {
        let has = |s: EstimatedState| estimate.contains(&s);
        if !has(EstimatedState::Position) {
            return Err(Invalid::new(
                "tracking.estimate",
                format!("{estimate:?}"),
                "must contain \"position\"",
            ));
        }
        Ok(Layout {
            direction: has(EstimatedState::Direction),
            strength: has(EstimatedState::Strength),
            background: has(EstimatedState::Background),
        })
    }

    /// Parameters of one solve.
    pub fn dim(&self) -> usize {
        3 + 2 * self.direction as usize + self.strength as usize + 3 * self.background as usize
    }

    /// Index of the first background component, if the background is estimated.
    pub fn background_index(&self) -> Option<usize> {
        self.background
            .then_some(3 + 2 * self.direction as usize + self.strength as usize)
    }

    /// Index of the first tangent coordinate, if the direction is estimated.
    pub fn direction_index(&self) -> Option<usize> {
        self.direction.then_some(3)
    }

    /// Index of the strength parameter, if estimated.
    pub fn strength_index(&self) -> Option<usize> {
        self.strength.then_some(3 + 2 * self.direction as usize)
    }
}

/// Tangent coordinates about a reference direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectionChart {
    /// The reference direction (unit).
    pub centre: Vector3<f64>,
    /// An orthonormal basis of the plane perpendicular to it.
    pub e1: Vector3<f64>,
    pub e2: Vector3<f64>,
}

impl DirectionChart {
    /// The chart centred on `direction` (normalised here).
    pub fn at(direction: &Vector3<f64>) -> DirectionChart {
        let u = direction.normalize();
        // Cross with the axis least aligned with u: a well-conditioned perpendicular.
        let axis = if u.x.abs() <= u.y.abs() && u.x.abs() <= u.z.abs() {
            Vector3::x()
        } else if u.y.abs() <= u.z.abs() {
            Vector3::y()
        } else {
            Vector3::z()
        };
        let e1 = u.cross(&axis).normalize();
        let e2 = u.cross(&e1);
        DirectionChart { centre: u, e1, e2 }
    }

    /// The unit direction at tangent coordinates (a, b).
    pub fn direction(&self, a: f64, b: f64) -> Vector3<f64> {
        (self.centre + self.e1 * a + self.e2 * b).normalize()
    }

    /// d direction / d (a, b) at (a, b): (I - u u^T) [e1 e2] / |w|, w = centre + a e1 + b e2.
    pub fn jacobian(&self, a: f64, b: f64) -> Matrix3x2<f64> {
        let w = self.centre + self.e1 * a + self.e2 * b;
        let norm = w.norm();
        let u = w / norm;
        let project = |e: &Vector3<f64>| (e - u * u.dot(e)) / norm;
        Matrix3x2::from_columns(&[project(&self.e1), project(&self.e2)])
    }

    /// The tangent coordinates of `direction` (in the chart's hemisphere): the inverse of
    /// [`direction`](Self::direction).
    pub fn coordinates(&self, direction: &Vector3<f64>) -> (f64, f64) {
        let w = direction / direction.dot(&self.centre);
        (w.dot(&self.e1), w.dot(&self.e2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn directions() -> Vec<Vector3<f64>> {
        vec![
            Vector3::z(),
            -Vector3::x(),
            Vector3::new(1.0, 2.0, -0.5),
            Vector3::new(1e-9, 1.0, 1e-9),
            Vector3::new(-0.3, -0.3, 0.9),
        ]
    }

    #[test]
    fn the_chart_is_orthonormal_and_its_centre_is_the_direction() {
        for d in directions() {
            let c = DirectionChart::at(&d);
            assert!((c.centre - d.normalize()).norm() < 1e-15);
            for (x, y, dot) in [
                (c.e1, c.e2, 0.0),
                (c.e1, c.centre, 0.0),
                (c.e2, c.centre, 0.0),
                (c.e1, c.e1, 1.0),
                (c.e2, c.e2, 1.0),
            ] {
                assert!((x.dot(&y) - dot).abs() < 1e-14, "{d}");
            }
            assert!((c.direction(0.0, 0.0) - c.centre).norm() < 1e-15);
        }
    }

    #[test]
    fn coordinates_invert_the_chart() {
        for d in directions() {
            let c = DirectionChart::at(&d);
            for (a, b) in [(0.0, 0.0), (0.3, -0.2), (-1.5, 0.7), (1e-8, 2e-8)] {
                let (ra, rb) = c.coordinates(&c.direction(a, b));
                assert!(
                    (ra - a).abs() < 1e-12 && (rb - b).abs() < 1e-12,
                    "{d}: ({a}, {b}) -> ({ra}, {rb})"
                );
            }
        }
    }

    #[test]
    fn the_chart_jacobian_matches_central_differences() {
        let h = 1e-6;
        for d in directions() {
            let c = DirectionChart::at(&d);
            for (a, b) in [(0.0, 0.0), (0.3, -0.2), (-0.9, 0.4)] {
                let j = c.jacobian(a, b);
                let da = (c.direction(a + h, b) - c.direction(a - h, b)) / (2.0 * h);
                let db = (c.direction(a, b + h) - c.direction(a, b - h)) / (2.0 * h);
                assert!((j.column(0) - da).norm() < 1e-9, "{d} at ({a}, {b})");
                assert!((j.column(1) - db).norm() < 1e-9, "{d} at ({a}, {b})");
            }
        }
    }

    #[test]
    fn the_reported_orientation_takes_z_to_the_axis() {
        for d in directions() {
            let u = d.normalize();
            let q = axis_rotation(&u);
            assert!((q * Vector3::z() - u).norm() < 1e-12, "{d}");
        }
        assert!((axis_rotation(&-Vector3::z()) * Vector3::z() + Vector3::z()).norm() < 1e-12);
        assert!(axis_rotation(&Vector3::z()).angle() < 1e-15);
    }

    #[test]
    fn layouts_name_their_parameters() {
        use EstimatedState::*;
        assert_eq!(Layout::of(&[Position]).unwrap(), Layout::POSITION);
        let full = Layout::of(&[Position, Direction, Strength]).unwrap();
        assert!(!full.background);
        assert_eq!(
            (full.dim(), full.direction_index(), full.strength_index()),
            (6, Some(3), Some(5))
        );
        let strength = Layout::of(&[Strength, Position]).unwrap();
        assert_eq!((strength.dim(), strength.strength_index()), (4, Some(3)));
        assert!(Layout::of(&[Direction])
            .unwrap_err()
            .message
            .contains("position"));
        let all = Layout::of(&[Position, Direction, Strength, Background]).unwrap();
        assert_eq!((all.dim(), all.background_index()), (9, Some(6)));
        let bg = Layout::of(&[Position, Background]).unwrap();
        assert_eq!(
            (bg.dim(), bg.background_index(), bg.strength_index()),
            (6, Some(3), None)
        );
    }
}
