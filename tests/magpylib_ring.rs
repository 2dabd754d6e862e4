//! The ring model against magpylib's `CylinderSegment` over the full annulus (an independent
//! implementation, PyPI; `tests/setup.sh` installs it; for a full annulus magpylib 6.3 itself
//! takes the difference of its two `Cylinder`s, so this checks our cylinder and the scaling).
//! Without an interpreter with magpylib the test fails and says to run `bash tests/setup.sh`.

mod common;

use common::exact_models::{cases, compare_with_magpylib, in_magnet_frame, AROUND_A_RIM};
use magtrack_core::MagnetState;
use magtrack_ring::Ring;
use nalgebra::Vector3;
use rand::SeedableRng;

/// Points in the ring's own frame (rho along a unit vector across the axis, z along it), around
/// both rims and mantles, in the hole and in the material.
fn hard_points(magnet: &MagnetState, outer: f64, inner: f64, half: f64) -> Vec<Vector3<f64>> {
    let at = in_magnet_frame(magnet);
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
            for (dr, dz) in AROUND_A_RIM {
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
    let models = [
        (1.3, 0.01, 0.005, 0.003),
        (1.2, 0.02, 0.018, 0.002),
        (1.45, 0.01, 0.002, 0.02),
    ]
    .map(|(br, outer, inner, height)| Ring::with_remanence(br, outer, inner, height));
    let mut all = Vec::new();
    for model in &models {
        let (outer, inner, height) = (
            model.outer_diameter.si,
            model.inner_diameter.si,
            model.height.si,
        );
        let shape = serde_json::json!({
            "outer_diameter": outer,
            "inner_diameter": inner,
            "height": height,
        });
        all.extend(cases(model, shape, model.volume(), &mut rng, |magnet| {
            hard_points(magnet, outer / 2.0, inner / 2.0, height / 2.0)
        }));
    }
    // docs/plugins.md's measured worst: 2.0e-11 at random points, 1.7e-10 at hard ones.
    compare_with_magpylib(
        "magpylib_axial.py",
        &all,
        [("random", 2.0e-11), ("hard", 1.7e-10)],
    );
}
