//! What every registered field model must do, checked on each one built from its catalog example
//! (so a new model is tested by registering): its Jacobian matches central differences, its field
//! is linear in the moment (the tracker's axis initialiser relies on it), it tends to the dipole
//! of the same moment far away, it is finite off the magnet, and the field and the Jacobian
//! allocate nothing.

use magtrack_core::{FieldJacobian, FieldModel, MagnetState};
use magtrack_dipole::dipole_field;
use magtrack_fixtures::alloc::{assert_no_allocation, CountingAllocator};
use magtrack_fixtures::registered;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn random_unit(rng: &mut impl Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::<f64>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        if v.norm() > 0.1 && v.norm() < 1.0 {
            return v.normalize();
        }
    }
}

/// Random magnets (centre within 10 cm, any axis, 0.5-1.5 times the model's moment) and a point
/// `distance` m away in a random direction.
fn random_pose(
    model: &dyn FieldModel,
    rng: &mut impl Rng,
    distance: f64,
) -> (MagnetState, Vector3<f64>) {
    let magnet = MagnetState {
        position: Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1)),
        moment: random_unit(rng) * model.moment() * rng.random_range(0.5..1.5),
    };
    let point = magnet.position + random_unit(rng) * distance;
    (magnet, point)
}

/// Central differences of relative step 1e-4 (in distance and in moment): truncation about 1e-8
/// of the Jacobian, and rounding too, even far out, where an exact model's field is good to only
/// about 1e-11 of itself (the faces' terms cancel) and the 1e-6 step of the core's
/// `central_difference_jacobian` would leave 1e-5.
fn differences(
    model: &dyn FieldModel,
    magnet: &MagnetState,
    point: &Vector3<f64>,
) -> FieldJacobian {
    let h_position = 1e-4 * (point - magnet.position).norm();
    let h_moment = 1e-4 * magnet.moment.norm();
    let mut jacobian = FieldJacobian {
        d_position: Matrix3::zeros(),
        d_moment: Matrix3::zeros(),
    };
    for j in 0..3 {
        let step = |dp: f64, dm: f64| {
            let mut moved = *magnet;
            moved.position[j] += dp;
            moved.moment[j] += dm;
            model.field(&moved, point)
        };
        let column = (step(h_position, 0.0) - step(-h_position, 0.0)) / (2.0 * h_position);
        jacobian.d_position.set_column(j, &column);
        let column = (step(0.0, h_moment) - step(0.0, -h_moment)) / (2.0 * h_moment);
        jacobian.d_moment.set_column(j, &column);
    }
    jacobian
}

fn models() -> Vec<(&'static str, Box<dyn FieldModel>)> {
    magtrack::plugins::link();
    let models = registered::field_models();
    // The kit can fail: the in-tree models are all there.
    for name in ["dipole", "cylinder", "ring"] {
        assert!(models.iter().any(|(n, _)| *n == name), "{name} missing");
    }
    models
}

#[test]
fn every_model_has_the_jacobian_of_its_field() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    for (name, model) in models() {
        let mut worst: f64 = 0.0;
        for _ in 0..300 {
            // 3-40 cm: outside every example magnet (each under 2 cm across).
            let distance = rng.random_range(0.03..0.4);
            let (magnet, point) = random_pose(model.as_ref(), &mut rng, distance);
            let (b, analytic) = model.field_and_jacobian(&magnet, &point);
            let numeric = differences(model.as_ref(), &magnet, &point);
            assert!(b.iter().all(|v| v.is_finite()), "{name}: {b} at {point}");
            let field = model.field(&magnet, &point);
            assert!((b - field).norm() <= 1e-14 * b.norm(), "{name}: two fields");
            for (a, n, block) in [
                (analytic.d_position, numeric.d_position, "d_position"),
                (analytic.d_moment, numeric.d_moment, "d_moment"),
            ] {
                let relative = (a - n).norm() / n.norm();
                worst = worst.max(relative);
                assert!(
                    relative <= 1e-5,
                    "{name}: {block} off by {relative:e} at {distance} m"
                );
            }
        }
        eprintln!("{name}: worst relative Jacobian difference {worst:e}");
    }
}

#[test]
fn every_field_is_linear_in_the_moment_and_a_dipole_far_away() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for (name, model) in models() {
        let mut farthest: f64 = 0.0;
        for _ in 0..100 {
            let distance = rng.random_range(0.03..0.4);
            let (magnet, point) = random_pose(model.as_ref(), &mut rng, distance);
            let b = model.field(&magnet, &point);
            let scale = rng.random_range(-3.0..3.0);
            let scaled = MagnetState {
                position: magnet.position,
                moment: magnet.moment * scale,
            };
            // To the exact models' rounding far out (about 1e-11 of the field at 40 cm).
            let gap = (model.field(&scaled, &point) - b * scale).norm();
            assert!(
                gap <= 1e-10 * (b * scale).norm(),
                "{name}: not linear ({gap:e})"
            );
            // 2-4 m, over 100 times the size of any example magnet: the dipole to 1e-4.
            let distance = rng.random_range(2.0..4.0);
            let (magnet, far) = random_pose(model.as_ref(), &mut rng, distance);
            let dipole = dipole_field(&magnet.moment, &(far - magnet.position));
            let relative = (model.field(&magnet, &far) - dipole).norm() / dipole.norm();
            farthest = farthest.max(relative);
            assert!(
                relative <= 1e-4,
                "{name}: {relative:e} from the dipole far away"
            );
        }
        eprintln!("{name}: worst relative difference from the dipole at 2-4 m {farthest:e}");
    }
}

#[test]
fn no_model_allocates_per_point() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
    for (name, model) in models() {
        let (magnet, point) = random_pose(model.as_ref(), &mut rng, 0.15);
        assert_no_allocation(&format!("{name} field"), || model.field(&magnet, &point));
        assert_no_allocation(&format!("{name} field and Jacobian"), || {
            model.field_and_jacobian(&magnet, &point)
        });
    }
}
