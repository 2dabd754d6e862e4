//! The ring model against magpylib's `CylinderSegment` over the full annulus (an independent
//! implementation, PyPI; `tests/setup.sh` installs it; for a full annulus magpylib 6.3 itself
//! takes the difference of its two `Cylinder`s, so this checks our cylinder and the scaling).
//! Where no interpreter with magpylib is found the test says so and passes only outside CI
//! (CI=true makes it fail), as tests/magpylib_reference.rs does.

mod common;

use magtrack_core::{FieldModel, MagnetState, MU0};
use magtrack_ring::Ring;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

fn random_unit(rng: &mut impl Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::<f64>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        if v.norm() > 0.1 && v.norm() < 1.0 {
            return v.normalize();
        }
    }
}

struct Case {
    model: Ring,
    magnet: MagnetState,
    points: Vec<Vector3<f64>>,
    label: &'static str,
}

/// Points in the ring's own frame (rho along a unit vector across the axis, z along it), around
/// both rims and mantles, in the hole and in the material.
fn hard_points(magnet: &MagnetState, outer: f64, inner: f64, half: f64) -> Vec<Vector3<f64>> {
    let u = magnet.moment.normalize();
    let across = u.cross(&Vector3::new(0.3, -0.5, 0.8)).normalize();
    let other = u.cross(&across);
    let at = |rho: f64, phi: f64, z: f64| {
        magnet.position + (across * phi.cos() + other * phi.sin()) * rho + u * z
    };
    let mut points = Vec::new();
    for (i, phi) in [0.0, 1.0, 2.5, 4.0].into_iter().enumerate() {
        // On the axis (through the hole) and at the centre.
        for z in [0.0, 0.5, -0.999, 1.001, -1.5, 4.0, 30.0] {
            points.push(at(0.0, phi, z * half));
        }
        // Face planes: in the hole, on the annulus, beyond the outer rim.
        for rho in [0.0, 0.5, 0.999_999, 1.000_001] {
            for side in [1.0, -1.0] {
                points.push(at(rho * inner, phi, side * half));
            }
        }
        for rho in [
            0.5 * (inner + outer),
            0.999_999 * outer,
            1.000_001 * outer,
            1.5 * outer,
            5.0 * outer,
        ] {
            for side in [1.0, -1.0] {
                points.push(at(rho, phi, side * half));
            }
        }
        // Near both rims, all four quadrants around them.
        for radius in [inner, outer] {
            for (dr, dz) in [
                (1e-6, 1e-6),
                (-1e-6, 1e-6),
                (1e-6, -1e-6),
                (-1e-4, -1e-4),
                (1e-3, 0.0),
                (0.0, 1e-3),
            ] {
                points.push(at(radius * (1.0 + dr), phi, half * (1.0 + dz)));
            }
        }
        // Just either side of both mantles and of the faces.
        for radius in [inner, outer] {
            for z in [-0.9, 0.0, 0.6] {
                points.push(at(radius * (1.0 + 1e-9), phi, z * half));
                points.push(at(radius * (1.0 - 1e-9), phi, z * half));
            }
        }
        for rho in [
            inner + 0.2 * (outer - inner),
            inner + 0.95 * (outer - inner),
            0.3 * inner,
        ] {
            points.push(at(rho, phi, half * (1.0 + 1e-9)));
            points.push(at(rho, phi, -half * (1.0 + 1e-9)));
        }
        // Inside the hole off the axis, and in the material.
        points.push(at(0.5 * inner, phi, 0.2 * (i as f64) * half));
        points.push(at(0.5 * (inner + outer), phi, 0.2 * (i as f64) * half));
    }
    points
}

#[test]
fn ring_field_matches_magpylib() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    // A common ring, a thin-walled one, a tube with a narrow bore.
    let shapes = [
        (1.3, 0.01, 0.005, 0.003),
        (1.2, 0.02, 0.018, 0.002),
        (1.45, 0.01, 0.002, 0.02),
    ];
    let mut cases = Vec::new();
    for (br, outer, inner, height) in shapes {
        let model = Ring::with_remanence(br, outer, inner, height);
        // Random poses, points 2-40 cm from the centre.
        for _ in 0..20 {
            let magnet = MagnetState {
                position: Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1)),
                moment: random_unit(&mut rng) * model.moment() * rng.random_range(0.5..1.5),
            };
            let points = (0..10)
                .map(|_| magnet.position + random_unit(&mut rng) * rng.random_range(0.02..0.4))
                .collect();
            cases.push(Case {
                model: model.clone(),
                magnet,
                points,
                label: "random",
            });
        }
        // Hard points around a magnet at the origin, axis along z and tilted.
        for axis in [Vector3::z(), random_unit(&mut rng)] {
            let magnet = MagnetState {
                position: Vector3::zeros(),
                moment: axis * model.moment(),
            };
            let points = hard_points(&magnet, outer / 2.0, inner / 2.0, height / 2.0);
            cases.push(Case {
                model: model.clone(),
                magnet,
                points,
                label: "hard",
            });
        }
    }
    let request = serde_json::json!({
        "cases": cases.iter().map(|c| serde_json::json!({
            // Polarisation J = mu0 m / V (the ring's volume) along the moment: what our model
            // carries.
            "polarization": (c.magnet.moment * (MU0 / c.model.volume())).as_slice(),
            "outer_diameter": c.model.outer_diameter.si,
            "inner_diameter": c.model.inner_diameter.si,
            "height": c.model.height.si,
            "position": c.magnet.position.as_slice(),
            "points": c.points.iter().map(|p| p.as_slice().to_vec()).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    let Some(answer) = common::magpylib("magpylib_ring.py", &request) else {
        return;
    };
    let vector = |v: &serde_json::Value| Vector3::from_fn(|i, _| v[i].as_f64().unwrap());

    let mut worst = [("random", 0.0f64), ("hard", 0.0f64)];
    let mut count = 0;
    for (case, reference) in cases.iter().zip(answer["b"].as_array().unwrap()) {
        for (point, theirs) in case.points.iter().zip(reference.as_array().unwrap()) {
            let theirs = vector(theirs);
            let ours = case.model.field(&case.magnet, point);
            let relative = (ours - theirs).norm() / theirs.norm();
            let slot = worst.iter_mut().find(|w| w.0 == case.label).unwrap();
            slot.1 = slot.1.max(relative);
            count += 1;
            assert!(
                relative <= 1e-8,
                "{} / {} x {} at {point} ({}): ours {ours:e} vs magpylib {theirs:e} ({relative:e})",
                case.model.outer_diameter.si,
                case.model.inner_diameter.si,
                case.model.height.si,
                case.label
            );
        }
    }
    eprintln!("{count} points; worst relative difference: {worst:?}");
}
