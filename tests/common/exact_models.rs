//! What the exact models' comparisons with magpylib share: random poses with points 2-40 cm away,
//! the hard points each test names around a magnet at the origin (axis along z, and tilted), one
//! request to the reference script for every case, and the check of every point.

use magtrack_core::{FieldModel, MagnetState, MU0};
use magtrack_fixtures::random::random_unit;
use nalgebra::Vector3;
use rand::Rng;

/// `at(rho, phi, z)`: the point in `magnet`'s own frame, `rho` across its axis at angle `phi`
/// (from a fixed direction across it), `z` along it.
pub fn in_magnet_frame(magnet: &MagnetState) -> impl Fn(f64, f64, f64) -> Vector3<f64> {
    let u = magnet.moment.normalize();
    let across = u.cross(&Vector3::new(0.3, -0.5, 0.8)).normalize();
    let other = u.cross(&across);
    let centre = magnet.position;
    move |rho, phi, z| centre + (across * phi.cos() + other * phi.sin()) * rho + u * z
}

/// Relative (radial, axial) offsets around a rim: all four quadrants close to it, and farther.
pub const AROUND_A_RIM: [(f64, f64); 6] = [
    (1e-6, 1e-6),
    (-1e-6, 1e-6),
    (1e-6, -1e-6),
    (-1e-4, -1e-4),
    (1e-3, 0.0),
    (0.0, 1e-3),
];

/// One magnet of one model and the points its field is compared at.
pub struct Case<'m> {
    pub model: &'m dyn FieldModel,
    /// The model's dimensions as the reference script reads them (SI).
    pub shape: serde_json::Value,
    /// The model's volume, m^3: the polarisation is J = mu0 m / V.
    pub volume: f64,
    pub magnet: MagnetState,
    pub points: Vec<Vector3<f64>>,
    pub label: &'static str,
}

/// The cases of one model: 20 random poses (centre within 10 cm, axis anywhere, moment 0.5-1.5
/// times the model's) with 10 points each 2-40 cm from the centre; and the `hard` points of a
/// magnet at the origin with its axis along z and along a random direction.
pub fn cases<'m>(
    model: &'m dyn FieldModel,
    shape: serde_json::Value,
    volume: f64,
    rng: &mut impl Rng,
    hard: impl Fn(&MagnetState) -> Vec<Vector3<f64>>,
) -> Vec<Case<'m>> {
    let mut cases = Vec::new();
    let case = |magnet, points, label| Case {
        model,
        shape: shape.clone(),
        volume,
        magnet,
        points,
        label,
    };
    for _ in 0..20 {
        let magnet = MagnetState {
            position: Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1)),
            moment: random_unit(rng) * model.moment() * rng.random_range(0.5..1.5),
        };
        let points = (0..10)
            .map(|_| magnet.position + random_unit(rng) * rng.random_range(0.02..0.4))
            .collect();
        cases.push(case(magnet, points, "random"));
    }
    for axis in [Vector3::z(), random_unit(rng)] {
        let magnet = MagnetState {
            position: Vector3::zeros(),
            moment: axis * model.moment(),
        };
        let points = hard(&magnet);
        cases.push(case(magnet, points, "hard"));
    }
    cases
}

/// Headroom over the measured worst differences docs/field-models.md and docs/plugins.md give.
/// The differences are the rounding of two float implementations (thousands of ulps through
/// cancelling terms near the magnet); another platform's libm or numpy rounds some terms
/// differently and moves the worst, measured at the 1e-12 to 1e-10 level, within its leading
/// digit, not by an order: a factor 2 passes those and still fails a model wrong by one part in 1e11 where the page says 1.4e-12.
pub const HEADROOM: f64 = 2.0;

/// Asks `tests/reference/<script>` for the field of every case and checks each point to the
/// relative `limits` of its kind (the pages' measured worst for the random and the hard
/// points, times [`HEADROOM`]). Returns the worst relative difference of each kind.
pub fn compare_with_magpylib(
    script: &str,
    cases: &[Case],
    limits: [(&'static str, f64); 2],
) -> [(&'static str, f64); 2] {
    let request = serde_json::json!({
        "cases": cases.iter().map(|c| {
            let mut case = c.shape.clone();
            // The polarisation along the moment: what the model carries.
            case["polarization"] = (c.magnet.moment * (MU0 / c.volume)).as_slice().into();
            case["position"] = c.magnet.position.as_slice().into();
            case["points"] = c.points.iter().map(|p| p.as_slice().to_vec()).collect::<Vec<_>>().into();
            case
        }).collect::<Vec<_>>(),
    });
    let answer = super::magpylib(script, &request);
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
            let (_, limit) = limits.iter().find(|l| l.0 == case.label).unwrap();
            let tolerance = limit * HEADROOM;
            assert!(
                relative <= tolerance,
                "{} at {point} ({}): ours {ours:e} vs magpylib {theirs:e} ({relative:e}, allowed {tolerance:e})",
                case.shape,
                case.label
            );
        }
    }
    eprintln!("{count} points; worst relative difference: {worst:?} (docs: {limits:?})");
    worst
}
