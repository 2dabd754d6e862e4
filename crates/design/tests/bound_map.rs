//! The bound map on the rigs in `configs/`: it is the closed-form position bound where only the
//! position is estimated, the worst over directions is no better than the nominal direction, the
//! covered share grows with the target, and one sensor covers less of the 30 cm cube than eight.

mod common;

use common::rig;
use magtrack_core::rig::EstimatedState;
use magtrack_design::{bound_at, fibonacci_sphere, map, mapped_layout, MapOptions, Residuals};
use magtrack_tracker::Tracker;
use nalgebra::Vector3;

fn coarse() -> MapOptions {
    MapOptions {
        spacing: 0.05,
        directions: 12,
    }
}

#[test]
fn a_position_only_map_is_the_closed_form_position_bound() {
    for name in ["seed-one-sensor.toml", "cube-eight-sensors.toml"] {
        let rig = rig(name);
        let map = map(&rig, &coarse()).unwrap();
        assert!(!map.direction_estimated());
        assert_eq!(map.directions, 1);
        assert_eq!(map.points.len(), 6 * 6 * 6);
        let tracker = Tracker::new(&rig);
        let magnet = &rig.magnets[0];
        for p in &map.points {
            let at = Vector3::from(p.position);
            let bound = magtrack_tracker::position_crlb(
                magnet.model.as_ref(),
                &magnet.state_at(at),
                tracker.sensors(),
            )
            .expect("the position is determined in the workspace");
            let sigma = bound.trace().sqrt();
            assert!(
                (p.sigma_position - sigma).abs() <= 1e-9 * sigma,
                "{name} at {at}: map {} vs closed form {sigma}",
                p.sigma_position
            );
            assert_eq!(p.sigma_direction, None);
        }
    }
}

#[test]
fn the_worst_over_directions_is_no_better_than_the_nominal_direction() {
    let rig = rig("cube-eight-sensors-turning.toml");
    let layout = mapped_layout(&rig).unwrap();
    assert!(layout.magnet(0).direction);
    let tracker = Tracker::new(&rig);
    let magnet = &rig.magnets[0];
    let model = magnet.model.as_ref();
    let mut directions = vec![magnet.direction];
    directions.extend(fibonacci_sphere(26));
    let map = map(&rig, &coarse()).unwrap();
    assert!(map.direction_estimated());
    assert_eq!(map.directions, 13);
    let mut strictly_worse = 0;
    for p in &map.points {
        let at = Vector3::from(p.position);
        let nominal = bound_at(
            model,
            layout,
            magnet.strength,
            &[magnet.direction],
            &at,
            tracker.sensors(),
            &Residuals::default(),
        );
        let worst = bound_at(
            model,
            layout,
            magnet.strength,
            &directions,
            &at,
            tracker.sensors(),
            &Residuals::default(),
        );
        assert!(nominal.determined(), "{at}");
        assert!(worst.sigma_position >= nominal.sigma_position, "{at}");
        assert!(
            worst.sigma_direction.unwrap() >= nominal.sigma_direction.unwrap(),
            "{at}"
        );
        if worst.sigma_position > 1.01 * nominal.sigma_position {
            strictly_worse += 1;
        }
        // And the map itself (12 directions) is the worst of its own set: at least as bad as
        // any one of them.
        let one = bound_at(
            model,
            layout,
            magnet.strength,
            &fibonacci_sphere(12)[..1],
            &at,
            tracker.sensors(),
            &Residuals::default(),
        );
        assert!(p.sigma_position >= one.sigma_position);
        // Estimating the direction can only widen the position bound.
        let position_only =
            magtrack_tracker::position_crlb(model, &magnet.state_at(at), tracker.sensors())
                .unwrap()
                .trace()
                .sqrt();
        assert!(nominal.sigma_position >= position_only * (1.0 - 1e-9));
    }
    // The nominal axis is not the worst everywhere: the worst case is a real maximum.
    assert!(strictly_worse > map.points.len() / 2, "{strictly_worse}");
    let summary = map.summary(0.005, 2f64.to_radians(), 5);
    assert!(summary.angle_covered_fraction.is_some());
    assert!(summary.sigma_direction.is_some());
}

#[test]
fn the_covered_fraction_grows_with_the_target() {
    let rig = rig("cube-eight-sensors-turning.toml");
    let map = map(&rig, &coarse()).unwrap();
    let mut last = 0.0;
    let mut last_angle = 0.0;
    for k in 0..60 {
        let target = 1e-4 * 1.2f64.powi(k);
        let covered = map.covered_fraction(target);
        let angle = map.angle_covered_fraction(target).unwrap();
        assert!(covered >= last && angle >= last_angle, "{target}");
        (last, last_angle) = (covered, angle);
    }
    assert_eq!(map.covered_fraction(1e-6), 0.0);
    assert_eq!(last, 1.0);
    let summary = map.summary(0.005, 0.03, 4);
    assert_eq!(summary.worst.len(), 4);
    assert!(summary
        .worst
        .windows(2)
        .all(|w| w[0].sigma_position >= w[1].sigma_position));
    assert_eq!(summary.worst[0].sigma_position, summary.sigma_position.max);
    let p = summary.sigma_position;
    assert!(p.p50 <= p.p90 && p.p90 <= p.p99 && p.p99 <= p.max);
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
    let zero = map_with_residuals(&rig, sensors, &coarse(), &Residuals::default()).unwrap();
    assert_eq!(zero.points, plain.points);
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
