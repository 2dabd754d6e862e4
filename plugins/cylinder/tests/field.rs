//! The cylinder against closed forms, the dipole far away, itself across planes, and its Jacobian
//! against central differences.

use magtrack_core::field::central_difference_jacobian;
use magtrack_core::{FieldModel, MagnetState, MU0};
use magtrack_cylinder::Cylinder;
use magtrack_fixtures::random::{near_or_far, random_unit};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};

/// Geometries (diameter, height): the seed magnet (flat), h = D, a long rod, h = sqrt(3) R.
const SHAPES: [(f64, f64); 4] = [
    (0.01905, 0.003175),
    (0.01, 0.01),
    (0.004, 0.03),
    (0.01, 0.005 * 1.732_050_807_568_877_2),
];

#[test]
fn on_axis_matches_the_closed_form() {
    let br = 1.45;
    for (d, h) in SHAPES {
        let model = Cylinder::with_remanence(br, d, h);
        let radius = d / 2.0;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let u = random_unit(&mut rng);
            let magnet = MagnetState {
                position: Vector3::new(0.01, -0.02, 0.03),
                moment: u * model.moment(),
            };
            // Inside and outside, both sides.
            for z in [
                0.0,
                0.3 * h,
                -0.49 * h,
                0.5001 * h,
                -0.7 * h,
                2.0 * h,
                -0.05,
                0.3,
            ] {
                let b = model.field(&magnet, &(magnet.position + u * z));
                let f = |s: f64| s / (s * s + radius * radius).sqrt();
                let expected = br / 2.0 * (f(z + h / 2.0) - f(z - h / 2.0));
                let along = b.dot(&u);
                assert!(
                    (along - expected).abs() <= 1e-10 * expected.abs(),
                    "{d} x {h} at z {z}: {along:e} vs {expected:e}"
                );
                assert!((b - u * along).norm() <= 1e-10 * expected.abs());
            }
        }
    }
}

#[test]
fn far_field_is_the_dipole() {
    // The dipole's error is the octupole: relative (h^2 - 3 R^2) / (2 d^2) on the axis (a
    // Legendre P4 pattern off it, at most 2.5 times that), so 1e-4 at 20 diameters holds only where
    // h^2 - 3 R^2 is small; for the others the error is checked against that bound.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    for (d, h) in SHAPES {
        let model = Cylinder::with_moment(1.04, d, h);
        let r2 = (d / 2.0) * (d / 2.0);
        let octupole = (h * h - 3.0 * r2).abs() / 2.0;
        for _ in 0..500 {
            let magnet = MagnetState {
                position: Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1)),
                moment: random_unit(&mut rng) * rng.random_range(0.1..2.0),
            };
            let distance = d * rng.random_range(20.0..200.0);
            let point = magnet.position + random_unit(&mut rng) * distance;
            let ours = model.field(&magnet, &point);
            let dipole = magtrack_dipole::dipole_field(&magnet.moment, &(point - magnet.position));
            let relative = (ours - dipole).norm() / dipole.norm();
            // Plus the rounding of the closed form far away: its two ends' terms cancel to the
            // field, losing (distance / R)^2 (about 1e-10 relative at 130 diameters).
            let bound = 2.5 * octupole / (distance * distance)
                + 0.5 * (d / distance).powi(4)
                + 5e-14 * (distance / d).powi(2);
            assert!(
                relative <= bound,
                "{d} x {h} at {distance}: {relative:e} > {bound:e}"
            );
            if octupole < 1e-3 * r2 {
                assert!(relative < 1e-4, "{relative:e}");
            }
        }
    }
}

#[test]
fn continuous_across_the_axis_and_the_face_planes_outside() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for (d, h) in SHAPES {
        let model = Cylinder::with_moment(1.0, d, h);
        let (radius, eps) = (d / 2.0, 1e-9 * d);
        let magnet = MagnetState {
            position: Vector3::zeros(),
            moment: Vector3::new(0.0, 0.0, 1.0),
        };
        for _ in 0..200 {
            // Across the axis (inside and outside the magnet).
            let z = rng.random_range(-3.0 * h..3.0 * h);
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let dir = Vector3::new(phi.cos(), phi.sin(), 0.0);
            let (a, b) = (
                model.field(&magnet, &(Vector3::new(0.0, 0.0, z) + dir * eps)),
                model.field(&magnet, &(Vector3::new(0.0, 0.0, z) - dir * eps)),
            );
            assert!(
                (a - b).norm() <= 1e-7 * a.norm(),
                "axis at z {z}: {a} vs {b}"
            );
            // Across a face plane outside the magnet (rho > R).
            let rho = radius * rng.random_range(1.001..5.0);
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let on = dir * rho + Vector3::new(0.0, 0.0, side * h / 2.0);
            let (a, b) = (
                model.field(&magnet, &(on + Vector3::new(0.0, 0.0, eps))),
                model.field(&magnet, &(on - Vector3::new(0.0, 0.0, eps))),
            );
            assert!(
                (a - b).norm() <= 1e-6 * a.norm(),
                "face at rho {rho}: {a} vs {b}"
            );
            // Across the mantle's plane outside the magnet (|z| > h/2).
            let z = side * h * rng.random_range(0.501..3.0);
            let on = dir * radius + Vector3::new(0.0, 0.0, z);
            let (a, b) = (
                model.field(&magnet, &(on + dir * eps)),
                model.field(&magnet, &(on - dir * eps)),
            );
            let mid = model.field(&magnet, &on);
            assert!(
                (a - b).norm() <= 1e-6 * a.norm(),
                "mantle at z {z}: {a} vs {b}"
            );
            assert!(
                (a - mid).norm() <= 1e-6 * a.norm(),
                "mantle at z {z}: {a} vs {mid}"
            );
        }
        // On the mantle itself B_z jumps by J; the value there is the mean of the two sides.
        let j = MU0 * 1.0 / model.volume();
        let on = Vector3::new(radius, 0.0, 0.1 * h);
        let (inside, outside, mid) = (
            model.field(&magnet, &(on - Vector3::new(eps, 0.0, 0.0))),
            model.field(&magnet, &(on + Vector3::new(eps, 0.0, 0.0))),
            model.field(&magnet, &on),
        );
        assert!(((inside.z - outside.z) - j).abs() < 1e-5 * j);
        assert!((mid.z - (inside.z + outside.z) / 2.0).abs() < 1e-5 * j);
        // The rim returns zero (singular there).
        let rim = Vector3::new(radius, 0.0, h / 2.0);
        assert_eq!(model.field(&magnet, &rim), Vector3::zeros());
        assert_eq!(model.field_and_jacobian(&magnet, &rim).0, Vector3::zeros());
    }
}

#[test]
fn analytic_jacobian_matches_central_differences() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut worst: f64 = 0.0;
    for (d, h) in SHAPES {
        let model = Cylinder::with_moment(1.0, d, h);
        for i in 0..400 {
            // Near (inside too, from 0.1 R) and far (to 40 cm); every tenth point on the axis.
            let (magnet, point, distance) = near_or_far(&mut rng, i, d);
            let (b, analytic) = model.field_and_jacobian(&magnet, &point);
            let (b_fd, numeric) = central_difference_jacobian(&model, &magnet, &point);
            assert!((b - b_fd).norm() <= 1e-14 * b.norm());
            // The reference's own error: the field's rounding over the relative step 1e-6, about
            // 1e-10 |B| / distance absolute (it matters where the gradient nearly vanishes, at the
            // centre of a long rod) and 1e-16 (distance / R)^2 relative far away (where the two
            // ends' terms cancel).
            let far = 3e-9 * (2.0 * distance / d).powi(2);
            let (ep, em) = (
                (analytic.d_position - numeric.d_position).norm()
                    / (numeric.d_position.norm() * (1e-6 + far) + 1e-9 * b.norm() / distance),
                (analytic.d_moment - numeric.d_moment).norm()
                    / (numeric.d_moment.norm() * (1e-6 + far)
                        + 1e-9 * b.norm() / magnet.moment.norm()),
            );
            worst = worst.max(ep).max(em);
            assert!(
                ep < 1.0 && em < 1.0,
                "{d} x {h} at {distance}: {ep:e} {em:e} of the limit"
            );
            // dB/dr is symmetric and trace-free off the surface.
            let g = -analytic.d_position;
            assert!((g - g.transpose()).norm() < 1e-10 * g.norm());
            assert!(g.trace().abs() < 1e-10 * g.norm());
        }
    }
    eprintln!("worst difference to central differences: {worst:.2} of the limit");
}

#[test]
fn moment_jacobian_formula_reproduces_the_dipole() {
    // dB/dm = [B u^T + (G [r]_x - [B]_x) [u]_x] / |m| holds for any rotation-covariant field: for
    // the dipole (linear in m) it must give the dipole's own dB/dm.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let cross = |v: &Vector3<f64>| Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0);
    for _ in 0..100 {
        let m = random_unit(&mut rng) * rng.random_range(0.1..2.0);
        let r = random_unit(&mut rng) * rng.random_range(0.02..0.5);
        let (b, jac) = magtrack_dipole::dipole_field_and_jacobian(&m, &r);
        let u = m.normalize();
        let g = -jac.d_position;
        let formula = (b * u.transpose() + (g * cross(&r) - cross(&b)) * cross(&u)) / m.norm();
        assert!((formula - jac.d_moment).norm() < 1e-12 * jac.d_moment.norm());
    }
}

#[test]
fn config_and_validation() {
    let model: Box<dyn FieldModel> =
        toml::from_str("type = \"cylinder\"\nremanence = \"1.45 T\"\ndiameter = \"19.05 mm\"\nheight = \"3.175 mm\"")
            .unwrap();
    model.validate().unwrap();
    assert!((model.moment() - 1.04).abs() < 0.01, "{}", model.moment());
    assert_eq!(model.geometry().unwrap()["shape"], "cylinder");
    let both: Box<dyn FieldModel> = toml::from_str(
        "type = \"cylinder\"\nmoment = 1.0\nremanence = \"1.4 T\"\ndiameter = \"1 cm\"\nheight = \"1 cm\"",
    )
    .unwrap();
    assert_eq!(both.validate().unwrap_err().key, "moment");
    let neither: Box<dyn FieldModel> =
        toml::from_str("type = \"cylinder\"\ndiameter = \"1 cm\"\nheight = \"1 cm\"").unwrap();
    assert_eq!(neither.validate().unwrap_err().key, "moment");
    assert!(toml::from_str::<Box<dyn FieldModel>>(
        "type = \"cylinder\"\nmoment = 1.0\ndiameter = \"1 cm\""
    )
    .is_err());
}
