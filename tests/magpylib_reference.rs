//! The dipole model against magpylib, an independent implementation (PyPI). `.ci/run` installs it
//! in a virtual environment and points MAGTRACK_PYTHON at that interpreter; without an interpreter
//! with magpylib the test fails and says to run `bash tests/setup.sh`.

mod common;

use magtrack_core::{FieldModel, MagnetState};
use magtrack_dipole::{dipole_field, Dipole};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

#[test]
fn dipole_field_matches_magpylib() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut dipoles = Vec::new();
    for _ in 0..100 {
        let moment = Vector3::<f64>::from_fn(|_, _| rng.random_range(-2.0..2.0));
        let position = Vector3::<f64>::from_fn(|_, _| rng.random_range(-0.2..0.2));
        let direction = Vector3::<f64>::from_fn(|_, _| rng.random_range(-1.0..1.0)).normalize();
        let point = position + direction * rng.random_range(0.02..0.5);
        dipoles.push((moment, position, point));
    }
    // The seed magnet: N52, 3/4 in diameter x 1/8 in, along its axis and off it, far field.
    let (br, diameter, height) = (1.45, 0.01905, 0.003175);
    let cylinder_points: Vec<Vector3<f64>> = [0.10, 0.20, 0.30]
        .iter()
        .flat_map(|&d| {
            [
                Vector3::new(0.0, 0.0, d),
                Vector3::new(d, 0.0, 0.0),
                Vector3::new(d, d, d) / 3f64.sqrt(),
            ]
        })
        .collect();
    let request = serde_json::json!({
        "dipoles": dipoles.iter().map(|(m, p, x)| serde_json::json!({
            "moment": m.as_slice(), "position": p.as_slice(), "point": x.as_slice(),
        })).collect::<Vec<_>>(),
        "cylinder": {
            "polarization": br, "diameter": diameter, "height": height,
            "points": cylinder_points.iter().map(|p| p.as_slice().to_vec()).collect::<Vec<_>>(),
        },
    });
    let answer = common::magpylib("magpylib_field.py", &request);
    let vector = |v: &serde_json::Value| Vector3::from_fn(|i, _| v[i].as_f64().unwrap());

    for ((m, p, x), reference) in dipoles.iter().zip(answer["dipole_b"].as_array().unwrap()) {
        let ours = dipole_field(m, &(x - p));
        let theirs = vector(reference);
        assert!(
            (ours - theirs).norm() <= 1e-9 * theirs.norm(),
            "{ours} vs magpylib {theirs}"
        );
    }

    // Far from it, the cylinder is a dipole of moment Br V / mu0: our dipole from the same
    // remanence and size approaches magpylib's exact cylinder as 1/d^2 (about 1.3 % at 10 cm on
    // the axis, 0.3 % at 20 cm).
    let model = Dipole {
        moment: None,
        remanence: Some(magtrack_core::units::FluxDensity::new(br)),
        volume: None,
        diameter: Some(magtrack_core::units::Length::new(diameter)),
        height: Some(magtrack_core::units::Length::new(height)),
    };
    let magnet = MagnetState {
        position: Vector3::zeros(),
        moment: Vector3::new(0.0, 0.0, model.moment()),
    };
    for (point, reference) in cylinder_points
        .iter()
        .zip(answer["cylinder_b"].as_array().unwrap())
    {
        let ours = model.field(&magnet, point);
        let exact = vector(reference);
        let relative = (ours - exact).norm() / exact.norm();
        let d = point.norm();
        let limit = 2e-2 * (0.1 / d).powi(2) * 1.1;
        eprintln!(
            "cylinder vs dipole at {:.2} m: {relative:.2e} (limit {limit:.1e})",
            d
        );
        assert!(
            relative < limit,
            "at {point}: dipole {ours} vs cylinder {exact} ({relative:e})"
        );
    }
}
