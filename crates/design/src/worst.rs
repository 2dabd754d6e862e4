//! The worst axis at a point, refined. Where the magnet's axis is estimated, a point's bound is
//! the worst over all axes; the worst of a finite sample of them understates it (on the
//! eight-sensor cube, against 1500 axes, 27 understate it by up to 7 % and 13 by up to 28 %),
//! and a placement search scored on the sample can exploit the axes it misses. The bound is
//! smooth in the axis, so a local climb on the sphere from the sample's worst finds the maximum
//! near it.

use magtrack_tracker::state::DirectionChart;
use nalgebra::Vector3;

/// The most evaluations one climb takes (it stops earlier when its step is small).
const MAX_EVALUATIONS: usize = 256;

/// How much the climb halves its first step before it stops: 1/64 of half the sample's spacing
/// is about 0.3 degrees for 27 axes, where the bound, flat at its maximum, changes by ~1e-5.
const HALVINGS: u32 = 6;

/// How many of the sample's worst axes a climb starts from: the bound can have more than one
/// local maximum over the sphere, and the sample's worst need not sit under the highest.
pub const STARTS: usize = 2;

/// The sample's `STARTS` worst axes (of `directions`, whose values are `values`), worst first,
/// with their values.
pub fn starts<'a>(
    directions: &'a [Vector3<f64>],
    values: &'a [f64],
) -> impl Iterator<Item = (Vector3<f64>, f64)> + 'a {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
    order.truncate(STARTS);
    order.into_iter().map(|k| (directions[k], values[k]))
}

/// The first step, rad, for a climb from the worst of `n` axes spread over the sphere: half the
/// mean spacing sqrt(4 pi / n) between them, so the climb can reach any axis between the sample's.
pub fn first_step(n: usize) -> f64 {
    0.5 * (4.0 * std::f64::consts::PI / n.max(1) as f64).sqrt()
}

/// The largest `f` near `start` (where it is `value`): a pattern search on the sphere, stepping
/// the axis by `step` (rad) along the four tangent directions of its chart, moving to the best
/// that improves, halving the step when none does. Returns the axis and its value. `f` is never
/// NaN (a singular bound is infinite); an infinite `value` is the worst already.
pub fn climb(
    f: impl Fn(&Vector3<f64>) -> f64,
    start: Vector3<f64>,
    value: f64,
    step: f64,
) -> (Vector3<f64>, f64) {
    let (mut best, mut worst) = (start.normalize(), value);
    if !worst.is_finite() {
        return (best, worst);
    }
    let mut step = step;
    let smallest = step / 2f64.powi(HALVINGS as i32);
    let mut evaluations = 0;
    while step >= smallest && evaluations + 4 <= MAX_EVALUATIONS {
        let chart = DirectionChart::at(&best);
        let t = step.tan();
        let mut moved = None;
        for (a, b) in [(t, 0.0), (-t, 0.0), (0.0, t), (0.0, -t)] {
            let u = chart.direction(a, b);
            let v = f(&u);
            evaluations += 1;
            if v > moved.map_or(worst, |(_, m)| m) {
                moved = Some((u, v));
            }
        }
        match moved {
            Some((u, v)) => {
                (best, worst) = (u, v);
                // A singular axis (infinite) is the worst there is.
                if !worst.is_finite() {
                    break;
                }
            }
            None => step /= 2.0,
        }
    }
    (best, worst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_climb_finds_a_smooth_maximum_between_the_samples() {
        // A smooth bump over the sphere, largest at a direction no sample holds.
        let peak = Vector3::new(0.3, -0.5, 0.8).normalize();
        let f = |u: &Vector3<f64>| 2.0 + u.dot(&peak).powi(2);
        let samples = crate::fibonacci_sphere(13);
        let (start, value) = samples
            .iter()
            .map(|u| (*u, f(u)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        assert!(value < 2.99, "a sample sits on the peak: {value}");
        let (axis, worst) = climb(f, start, value, first_step(13));
        assert!(worst > 3.0 - 1e-4, "{worst}");
        assert!(axis.dot(&peak).abs() > 1.0 - 1e-4, "{axis}");
        // An infinite start stays where it is.
        assert_eq!(climb(f, start, f64::INFINITY, 0.1).1, f64::INFINITY);
    }
}
