//! The bound map against what is known without it: the one-sensor dipole bound on the sensor's
//! axis in closed form (from the dipole's Jacobian by hand), the 5-DOF bound against the Fisher
//! information of a finite-difference Jacobian, the worst over axes against a dense sample of
//! 1500 axes, and one sensor covering less of the 30 cm cube than eight.

mod common;

use common::rig;
use magtrack_core::rig::EstimatedState;
use magtrack_design::{
    bound_at, fibonacci_sphere, map, mapped_layout, sigmas_at, worst_bound_at, MapOptions, Refine,
    Residuals,
};
use magtrack_tracker::Tracker;
use nalgebra::Vector3;

/// The most the refined worst may understate the dense worst: measured 0.03 % at worst (the
/// climb stops at a step of about 0.3 degrees, where the bound, flat at its maximum, has fallen
/// by ~1e-4), allowed three times that.
const REFINED_GAP: f64 = 1e-3;

fn coarse() -> MapOptions {
    MapOptions {
        spacing: 0.05,
        directions: 12,
    }
}

/// The position bound of one sensor (per-axis noise sigma `sigma`, T) under a dipole of moment
/// `m` (A m^2) pointing along the line to it, at distance `r` (m). With k = mu0 / 4 pi, the
/// dipole's field gradient on its axis is dB/dr = 3 k m / r^4 diag(1, 1, -2) (the axis last), so
/// the Fisher information is (3 k m / r^4 / sigma)^2 diag(1, 1, 4) and
/// sqrt(trace CRLB) = sqrt(1 + 1 + 1/4) sigma r^4 / (3 k m) = 2 pi sigma r^4 / (mu0 m).
fn on_axis_bound(sigma: f64, m: f64, r: f64) -> f64 {
    2.0 * std::f64::consts::PI * sigma * r.powi(4) / (magtrack_core::MU0 * m)
}

#[test]
fn one_sensor_on_its_axis_is_the_closed_form_dipole_bound_and_the_summary_counts_it() {
    let mut rig = rig("seed-one-sensor.toml");
    // The resolution counted as noise of variance q^2 / 12.
    let sigma = rig.sensors[0].noise.resolution / 12f64.sqrt();
    let m = rig.magnets[0].strength;
    // A column along the sensor's axis, one cell wide: its 30 cell centres are on the axis at
    // z = 5.5, 6.5, ... 34.5 cm.
    rig.tracking.volume.min[0] = magtrack_core::units::Length::new(-0.005);
    rig.tracking.volume.max[0] = magtrack_core::units::Length::new(0.005);
    rig.tracking.volume.min[1] = magtrack_core::units::Length::new(-0.005);
    rig.tracking.volume.max[1] = magtrack_core::units::Length::new(0.005);
    let map = map(
        &rig,
        &MapOptions {
            spacing: 0.01,
            directions: 1,
        },
    )
    .unwrap();
    assert_eq!(map.counts, [1, 1, 30]);
    let expected: Vec<f64> = (0..30)
        .map(|k| on_axis_bound(sigma, m, 0.055 + 0.01 * k as f64))
        .collect();
    for (p, e) in map.points.iter().zip(&expected) {
        assert!(p.position[0].abs() < 1e-12 && p.position[1].abs() < 1e-12);
        assert!(
            (p.sigma_position - e).abs() <= 1e-9 * e,
            "at z = {} m: map {} m, closed form {e} m",
            p.position[2],
            p.sigma_position
        );
    }
    // The bound grows with z, so the covered share, the percentiles and the worst points are
    // the closed form's, counted here by hand: z_k covered when its bound is at most the target.
    let target = 1e-3;
    let covered = expected.iter().filter(|e| **e <= target).count();
    assert!(
        covered > 5 && covered < 25,
        "{covered}: a target inside the column"
    );
    assert_eq!(map.covered_fraction(target), covered as f64 / 30.0);
    let summary = map.summary(target, 0.0, 3);
    // Nearest rank: the 15th, 27th, 30th of 30.
    let (p50, p90, max) = (expected[14], expected[26], expected[29]);
    for (got, want) in [
        (summary.sigma_position.p50, p50),
        (summary.sigma_position.p90, p90),
        (summary.sigma_position.max, max),
    ] {
        assert!((got - want).abs() <= 1e-9 * want, "{got} vs {want}");
    }
    let worst: Vec<f64> = summary.worst.iter().map(|p| p.position[2]).collect();
    assert!(
        (worst[0] - 0.345).abs() < 1e-12 && (worst[2] - 0.325).abs() < 1e-12,
        "{worst:?}"
    );
}

/// The bound of position and axis (tangent coordinates of the chart at `axis`), by hand: the
/// Jacobian of every sensor's reading by central differences of the field (the position moved,
/// the moment turned in the chart), whitened by each sensor's weight, J^T J inverted.
fn finite_difference_bound(
    rig: &magtrack_core::Rig,
    sensors: &[magtrack_tracker::WeightedSensor],
    at: &Vector3<f64>,
    axis: &Vector3<f64>,
) -> (f64, f64) {
    use magtrack_core::MagnetState;
    use nalgebra::DMatrix;
    let magnet = &rig.magnets[0];
    let chart = magtrack_tracker::state::DirectionChart::at(axis);
    let readings = |x: &[f64; 5]| -> Vec<f64> {
        let state = MagnetState {
            position: Vector3::new(x[0], x[1], x[2]),
            moment: chart.direction(x[3], x[4]) * magnet.strength,
        };
        sensors
            .iter()
            .flat_map(|s| {
                let b = s.to_sensor(&magnet.model.field(&state, s.position())) * s.weight;
                [b.x, b.y, b.z]
            })
            .collect()
    };
    let x0 = [at.x, at.y, at.z, 0.0, 0.0];
    let mut j = DMatrix::zeros(3 * sensors.len(), 5);
    for c in 0..5 {
        let h = 1e-6;
        let (mut up, mut down) = (x0, x0);
        up[c] += h;
        down[c] -= h;
        let (a, b) = (readings(&up), readings(&down));
        for r in 0..a.len() {
            j[(r, c)] = (a[r] - b[r]) / (2.0 * h);
        }
    }
    let c = (j.transpose() * j).try_inverse().unwrap();
    (
        (c[(0, 0)] + c[(1, 1)] + c[(2, 2)]).sqrt(),
        (c[(3, 3)] + c[(4, 4)]).sqrt(),
    )
}

/// Points of the turning cube's tracked volume: its eight corners (where the worst axis matters
/// most) and a few inside.
fn test_points(rig: &magtrack_core::Rig) -> Vec<Vector3<f64>> {
    let (lo, hi) = (rig.tracking.volume.lo(), rig.tracking.volume.hi());
    let mut points: Vec<Vector3<f64>> = (0..8)
        .map(|k| Vector3::from_fn(|i, _| if k >> i & 1 == 0 { lo[i] } else { hi[i] }))
        .collect();
    points.push((lo + hi) / 2.0);
    points.push(lo + (hi - lo).component_mul(&Vector3::new(0.2, 0.7, 0.4)));
    points.push(lo + (hi - lo).component_mul(&Vector3::new(0.9, 0.1, 0.6)));
    points
}

#[test]
fn the_5_dof_bound_is_the_finite_difference_fisher_bound() {
    let rig = rig("cube-eight-sensors-turning.toml");
    let layout = mapped_layout(&rig).unwrap();
    assert!(layout.magnet(0).direction);
    let tracker = Tracker::new(&rig);
    let magnet = &rig.magnets[0];
    for at in test_points(&rig) {
        for axis in [magnet.direction, Vector3::new(0.6, -0.3, 0.5).normalize()] {
            let (p, d) = sigmas_at(
                magnet.model.as_ref(),
                layout,
                magnet.strength,
                &axis,
                &at,
                tracker.sensors(),
                &Residuals::default(),
            );
            let (fp, fd) = finite_difference_bound(&rig, tracker.sensors(), &at, &axis);
            // Central differences of step 1e-6 err by ~1e-12 relative (h^2 times the third
            // derivative over the first, r ~ 0.1 m): 1e-6 leaves room for rounding.
            assert!(
                (p - fp).abs() <= 1e-6 * fp,
                "at {at}, axis {axis}: {p} vs {fp}"
            );
            assert!(
                (d - fd).abs() <= 1e-6 * fd,
                "at {at}, axis {axis}: {d} vs {fd}"
            );
        }
    }
}

/// The map's worst over axes (27 sampled, then refined) against a dense check: the worst of
/// 1500 Fibonacci axes, itself refined. The sample alone understates the worst; refined, the
/// map is the dense worst to within the gap printed.
#[test]
fn the_refined_worst_axis_meets_a_dense_check() {
    let rig = rig("cube-eight-sensors-turning.toml");
    let layout = mapped_layout(&rig).unwrap();
    let tracker = Tracker::new(&rig);
    let magnet = &rig.magnets[0];
    let model = magnet.model.as_ref();
    let with = |n: usize| {
        let mut d = vec![magnet.direction];
        d.extend(fibonacci_sphere(n));
        d
    };
    let (dense, sample_27, sample_13) = (with(1500), with(26), with(12));
    let none = Residuals::default();
    let sampled = |at: &Vector3<f64>, directions: &[Vector3<f64>]| {
        bound_at(
            model,
            layout,
            magnet.strength,
            directions,
            at,
            tracker.sensors(),
            &none,
        )
    };
    let refined = |at: &Vector3<f64>, directions: &[Vector3<f64>]| {
        let sensors = tracker.sensors();
        worst_bound_at(
            model,
            layout,
            magnet.strength,
            directions,
            at,
            sensors,
            &none,
            Refine::Both,
        )
    };
    let (mut sampled_gap, mut refined_gap) = ([0.0f64; 2], [0.0f64; 2]);
    for at in test_points(&rig) {
        let truth = refined(&at, &dense);
        for (k, sample) in [&sample_27, &sample_13].into_iter().enumerate() {
            let (raw, climbed) = (sampled(&at, sample), refined(&at, sample));
            let gap = |b: &magtrack_design::PointBound| {
                let p = 1.0 - b.sigma_position / truth.sigma_position;
                let d = 1.0 - b.sigma_direction.unwrap() / truth.sigma_direction.unwrap();
                p.max(d)
            };
            sampled_gap[k] = sampled_gap[k].max(gap(&raw));
            refined_gap[k] = refined_gap[k].max(gap(&climbed));
        }
    }
    eprintln!(
        "worst understatement against 1500 axes, refined: 27 axes {:.2} % sampled, {:.3} % refined; 13 axes {:.2} % sampled, {:.3} % refined",
        100.0 * sampled_gap[0], 100.0 * refined_gap[0], 100.0 * sampled_gap[1], 100.0 * refined_gap[1]
    );
    // The sample alone misses the worst by percents; the refinement closes it to a fraction of
    // a percent (a local maximum other than the dense one would show here).
    assert!(sampled_gap[1] > 0.05, "{sampled_gap:?}");
    assert!(
        refined_gap.iter().all(|g| *g < REFINED_GAP),
        "{refined_gap:?}"
    );
}

#[test]
fn one_sensor_cannot_reach_5_mm_in_the_cube_and_eight_reach_more() {
    let options = MapOptions {
        spacing: 0.03,
        directions: 1,
    };
    let one = map(&rig("seed-one-sensor.toml"), &options).unwrap();
    let eight = map(&rig("cube-eight-sensors.toml"), &options).unwrap();
    let (a, b) = (one.covered_fraction(0.005), eight.covered_fraction(0.005));
    assert!(a < 1.0, "one sensor covers {a}");
    assert!(b > a, "eight cover {b}, one {a}");
    // With its direction estimated too, the eight-sensor cube covers no more than with it known.
    let mut turning = rig("cube-eight-sensors.toml");
    turning.magnets[0].estimate.push(EstimatedState::Direction);
    let five = map(
        &turning,
        &MapOptions {
            spacing: 0.03,
            directions: 12,
        },
    )
    .unwrap();
    assert!(five.covered_fraction(0.005) <= b);
}

#[test]
fn calibration_residuals_have_their_closed_forms_and_only_widen_the_bound() {
    use magtrack_design::map_with_residuals;
    use nalgebra::Matrix3;
    // The residuals' variance alone: a rotation's is sr^2 |B|^2 (|B|^2 I - B B^T has eigenvalues
    // |B|^2, |B|^2, 0), a scale's ss^2 max B_i^2, an offset's sp^2 times G's largest singular
    // value squared.
    let b = Vector3::new(3e-6, -4e-6, 1e-6);
    let g = Matrix3::new(1e-4, 2e-5, 0.0, 2e-5, -3e-4, 1e-5, 0.0, 1e-5, 2e-4);
    let only = |p: f64, r: f64, s: f64| Residuals {
        mount_position: p,
        mount_rotation: r,
        scale: s,
    };
    let rel = |a: f64, e: f64| (a - e).abs() <= 1e-9 * e;
    assert!(rel(
        only(0.0, 0.01, 0.0).variance(&b, &g),
        1e-4 * b.norm_squared()
    ));
    assert!(rel(only(0.0, 0.0, 0.002).variance(&b, &g), 4e-6 * 16e-12));
    let s = g.singular_values().max();
    assert!(rel(only(5e-4, 0.0, 0.0).variance(&b, &g), 25e-8 * s * s));
    assert_eq!(Residuals::default().variance(&b, &g), 0.0);

    let rig = rig("cube-eight-sensors.toml");
    let tracker = Tracker::new(&rig);
    let sensors = tracker.sensors();
    let magnet = &rig.magnets[0];
    let model = magnet.model.as_ref();
    let layout = mapped_layout(&rig).unwrap();
    let residuals = Residuals {
        mount_position: 5e-4,
        mount_rotation: 0.2f64.to_radians(),
        scale: 0.002,
    };
    // At one point, by hand: each sensor's gradient by central differences of the field in the
    // sensor's position, its variance added to the noise, the closed-form position bound.
    let at = Vector3::new(0.03, -0.05, 0.12);
    let state = magnet.state_at(at);
    let weighted: Vec<_> = sensors
        .iter()
        .map(|s| {
            let h = 1e-6;
            let mut grad = Matrix3::zeros();
            for j in 0..3 {
                let mut d = Vector3::zeros();
                d[j] = h;
                let column = (model.field(&state, &(s.position() + d))
                    - model.field(&state, &(s.position() - d)))
                    / (2.0 * h);
                grad.set_column(j, &s.to_sensor(&column));
            }
            let field = s.to_sensor(&model.field(&state, s.position()));
            let variance = 1.0 / (s.weight * s.weight) + residuals.variance(&field, &grad);
            s.with_weight(1.0 / variance.sqrt())
        })
        .collect();
    let by_hand = magtrack_tracker::position_crlb(model, &state, &weighted)
        .unwrap()
        .trace()
        .sqrt();
    let folded = bound_at(
        model,
        layout,
        magnet.strength,
        &[magnet.direction],
        &at,
        sensors,
        &residuals,
    );
    assert!(
        (folded.sigma_position - by_hand).abs() <= 1e-6 * by_hand,
        "{} vs {by_hand}",
        folded.sigma_position
    );
    // Over the map: none is the plain map; some only widen it, more widen it more.
    let plain = map(&rig, &coarse()).unwrap();
    let some = map_with_residuals(&rig, sensors, &coarse(), &residuals).unwrap();
    let more = map_with_residuals(
        &rig,
        sensors,
        &coarse(),
        &Residuals {
            mount_position: 2e-3,
            ..residuals
        },
    )
    .unwrap();
    let mut wider = 0;
    for ((p, s), m) in plain.points.iter().zip(&some.points).zip(&more.points) {
        assert!(s.sigma_position >= p.sigma_position && m.sigma_position >= s.sigma_position);
        if s.sigma_position > 1.05 * p.sigma_position {
            wider += 1;
        }
    }
    assert!(wider > plain.points.len() / 2, "{wider}");
    assert!(more.covered_fraction(0.002) < plain.covered_fraction(0.002));
}

/// Turning a three-axis sensor of equal noise on its axes leaves the bound as it is, with mount
/// offset and rotation residuals too (their covariances turn with it, eigenvalues unchanged); a
/// scale residual, diag(B_i^2) in the sensor's own axes, is the one that sees the turn.
#[test]
fn only_a_scale_residual_makes_the_bound_depend_on_how_sensors_are_turned() {
    use magtrack_core::SensorPose;
    use nalgebra::Rotation3;
    let rig = rig("cube-eight-sensors-turning.toml");
    let layout = mapped_layout(&rig).unwrap();
    let tracker = Tracker::new(&rig);
    let magnet = &rig.magnets[0];
    let turned: Vec<_> = tracker
        .sensors()
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let turn = Rotation3::from_euler_angles(0.3 + 0.2 * k as f64, -0.7, 1.1 * k as f64);
            let pose = SensorPose::new(*s.position(), s.pose().rotation * turn.matrix());
            magtrack_tracker::WeightedSensor::new(pose, s.weight)
        })
        .collect();
    let at = Vector3::new(0.04, -0.06, 0.12);
    let sigma = |sensors: &[magtrack_tracker::WeightedSensor], residuals: &Residuals| {
        let axis = Vector3::new(0.3, 0.1, 1.0).normalize();
        sigmas_at(
            magnet.model.as_ref(),
            layout,
            magnet.strength,
            &axis,
            &at,
            sensors,
            residuals,
        )
        .0
    };
    let isotropic = [
        Residuals::default(),
        Residuals {
            mount_position: 5e-4,
            ..Default::default()
        },
        Residuals {
            mount_rotation: 0.2f64.to_radians(),
            ..Default::default()
        },
    ];
    for residuals in isotropic {
        let (a, b) = (
            sigma(tracker.sensors(), &residuals),
            sigma(&turned, &residuals),
        );
        assert!(
            (a - b).abs() <= 1e-9 * a,
            "{residuals:?}: {a} vs turned {b}"
        );
    }
    let scale = Residuals {
        scale: 0.01,
        ..Default::default()
    };
    let (a, b) = (sigma(tracker.sensors(), &scale), sigma(&turned, &scale));
    eprintln!("with a 1 % scale residual: {a:e} m unturned, {b:e} m turned");
    assert!((a - b).abs() > 1e-3 * a, "{a} vs turned {b}");
}
