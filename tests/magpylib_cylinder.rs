//! The exact cylinder model against magpylib's `Cylinder` (an independent implementation, PyPI;
//! `tests/setup.sh` installs it). Without an interpreter with magpylib the test fails
//! and says to run `bash tests/setup.sh`.

mod common;

use common::exact_models::{cases, compare_with_magpylib, in_magnet_frame, AROUND_A_RIM};
use magtrack_core::MagnetState;
use magtrack_cylinder::Cylinder;
use nalgebra::Vector3;
use rand::SeedableRng;

/// Points in the cylinder's own frame (rho along a unit vector across the axis, z along it).
fn hard_points(magnet: &MagnetState, radius: f64, half: f64) -> Vec<Vector3<f64>> {
    let at = in_magnet_frame(magnet);
    let mut points = Vec::new();
    for (i, phi) in [0.0, 1.0, 2.5, 4.0].into_iter().enumerate() {
        // On the axis, inside and out, and at the centre.
        for z in [0.0, 0.5, -0.999, 1.001, -1.5, 4.0, 30.0] {
            points.push(at(0.0, phi, z * half));
        }
        // Face planes, inside the face and beyond the rim.
        for rho in [0.0, 0.3, 0.9, 0.999_999, 1.000_001, 1.5, 5.0] {
            for side in [1.0, -1.0] {
                points.push(at(rho * radius, phi, side * half));
            }
        }
        // Near the rim, all four quadrants around it.
        for (dr, dz) in AROUND_A_RIM {
            points.push(at(radius * (1.0 + dr), phi, half * (1.0 + dz)));
        }
        // Just outside (and just inside) the mantle and the faces.
        for z in [-0.9, 0.0, 0.6] {
            points.push(at(radius * (1.0 + 1e-9), phi, z * half));
            points.push(at(radius * (1.0 - 1e-9), phi, z * half));
        }
        for rho in [0.2, 0.95] {
            points.push(at(rho * radius, phi, half * (1.0 + 1e-9)));
            points.push(at(rho * radius, phi, -half * (1.0 + 1e-9)));
        }
        // Inside, off the axis.
        points.push(at(0.5 * radius, phi, 0.2 * (i as f64) * half));
    }
    points
}

#[test]
fn cylinder_field_matches_magpylib() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    // The seed magnet (N52, 3/4 in x 1/8 in), a cube-like one, a long rod.
    let models = [
        (1.45, 0.01905, 0.003175),
        (1.3, 0.01, 0.01),
        (1.2, 0.004, 0.03),
    ]
    .map(|(br, diameter, height)| Cylinder::with_remanence(br, diameter, height));
    let mut all = Vec::new();
    for model in &models {
        let (diameter, height) = (model.diameter.si, model.height.si);
        let shape = serde_json::json!({ "diameter": diameter, "height": height });
        all.extend(cases(model, shape, model.volume(), &mut rng, |magnet| {
            hard_points(magnet, diameter / 2.0, height / 2.0)
        }));
    }
    // docs/field-models.md's measured worst: 1.4e-12 at random points, 2.0e-10 at hard ones.
    compare_with_magpylib(
        "magpylib_axial.py",
        &all,
        [("random", 1.4e-12), ("hard", 2.0e-10)],
    );
}
