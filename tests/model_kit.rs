//! The field-model kit (`magtrack_fixtures::kit::field_model`) on every registered field model,
//! each built from its catalog example, so a new model is tested by registering.

use magtrack_core::{FieldJacobian, FieldModel, MagnetState};
use magtrack_dipole::Dipole;
use magtrack_fixtures::alloc::CountingAllocator;
use magtrack_fixtures::kit::field_model;
use magtrack_fixtures::registered;
use nalgebra::Vector3;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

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
    for (name, model) in models() {
        let worst = field_model::jacobian_matches_differences(name, model.as_ref());
        eprintln!("{name}: worst relative Jacobian difference {worst:e}");
    }
}

#[test]
fn every_field_is_linear_in_the_moment_and_a_dipole_far_away() {
    for (name, model) in models() {
        let farthest =
            field_model::linear_in_the_moment_and_a_dipole_far_away(name, model.as_ref());
        eprintln!("{name}: worst relative difference from the dipole at 2-4 m {farthest:e}");
    }
}

#[test]
fn no_model_allocates_per_point() {
    for (name, model) in models() {
        field_model::allocates_nothing_per_point(name, model.as_ref());
    }
}

/// The dipole with its position Jacobian 1 % too large: what the kit must refuse.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct SkewedDipole(Dipole);

#[typetag::serde(name = "skewed-dipole")]
impl FieldModel for SkewedDipole {
    fn moment(&self) -> f64 {
        self.0.moment()
    }

    fn field(&self, magnet: &MagnetState, point: &Vector3<f64>) -> Vector3<f64> {
        self.0.field(magnet, point)
    }

    fn field_and_jacobian(
        &self,
        magnet: &MagnetState,
        point: &Vector3<f64>,
    ) -> (Vector3<f64>, FieldJacobian) {
        let (b, mut jacobian) = self.0.field_and_jacobian(magnet, point);
        jacobian.d_position *= 1.01;
        (b, jacobian)
    }
}

#[test]
fn the_kit_refuses_a_wrong_jacobian() {
    let skewed = SkewedDipole(Dipole::with_moment(1.0));
    let refused = std::panic::catch_unwind(|| {
        field_model::jacobian_matches_differences("skewed-dipole", &skewed)
    });
    assert!(refused.is_err(), "a 1 % Jacobian error passed the kit");
}
