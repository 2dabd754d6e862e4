//! Cost of one field evaluation, in one group (`field`): the point dipole's, the exact cylinder's
//! and the ring's field and field + analytic Jacobian, called directly and through the
//! `&dyn FieldModel` the tracker uses, against the central-difference Jacobian every model without
//! an analytic one falls back to; and, in the same run, the same cylinder computed by `magba`
//! (another Rust library of exact fields, checked first to agree).
//!
//! The magnet sits where the solver benches put it (`magtrack_fixtures::cube`: (0.03, -0.02,
//! 0.15) m with a 1.04 A m^2 moment along z), and the field is taken at a sensor at the origin,
//! about 15.4 cm away.

use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion};
use magtrack_core::field::central_difference_jacobian;
use magtrack_core::{FieldModel, MagnetState};
use magtrack_cylinder::Cylinder;
use magtrack_dipole::{dipole_field, dipole_field_and_jacobian, Dipole};
use magtrack_fixtures::cube::{moment, truth, MOMENT};
use magtrack_ring::Ring;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use std::hint::black_box;

/// The seed magnet, 3/4 in x 1/8 in, m.
const DIAMETER: f64 = 0.01905;
const HEIGHT: f64 = 0.003175;

fn dipole(group: &mut BenchmarkGroup<WallTime>) {
    let state = MagnetState {
        position: truth(),
        moment: moment(),
    };
    let point = Vector3::zeros();
    let r = point - state.position;
    let model = Dipole::with_moment(MOMENT);
    let dyn_model: &dyn FieldModel = &model;

    group.bench_function("dipole/field", |b| {
        b.iter(|| dipole_field(black_box(&state.moment), black_box(&r)))
    });
    group.bench_function("dipole/field_and_jacobian", |b| {
        b.iter(|| dipole_field_and_jacobian(black_box(&state.moment), black_box(&r)))
    });
    group.bench_function("dipole/dyn_field", |b| {
        b.iter(|| black_box(dyn_model).field(black_box(&state), black_box(&point)))
    });
    group.bench_function("dipole/dyn_field_and_jacobian", |b| {
        b.iter(|| black_box(dyn_model).field_and_jacobian(black_box(&state), black_box(&point)))
    });
    // What `FieldModel::field_and_jacobian` costs for a model that only provides `field`.
    group.bench_function("dipole/central_difference_jacobian", |b| {
        b.iter(|| {
            central_difference_jacobian(black_box(&model), black_box(&state), black_box(&point))
        })
    });
}

/// The seed magnet (19.05 mm x 3.175 mm) as an exact cylinder, same pose and point as the dipole.
fn cylinder(group: &mut BenchmarkGroup<WallTime>) {
    let state = MagnetState {
        position: truth(),
        moment: moment(),
    };
    let point = Vector3::zeros();
    let model = Cylinder::with_moment(MOMENT, DIAMETER, HEIGHT);
    let dyn_model: &dyn FieldModel = &model;

    group.bench_function("cylinder/field", |b| {
        b.iter(|| model.cylinder_field(black_box(&state), black_box(&point)))
    });
    group.bench_function("cylinder/field_and_jacobian", |b| {
        b.iter(|| model.cylinder_field_and_jacobian(black_box(&state), black_box(&point)))
    });
    group.bench_function("cylinder/dyn_field", |b| {
        b.iter(|| black_box(dyn_model).field(black_box(&state), black_box(&point)))
    });
    group.bench_function("cylinder/dyn_field_and_jacobian", |b| {
        b.iter(|| black_box(dyn_model).field_and_jacobian(black_box(&state), black_box(&point)))
    });
    // Near the magnet (2 cm, off the axis), where the elliptic integrals take more steps.
    let near = state.position + Vector3::new(0.012, 0.0, 0.015);
    group.bench_function("cylinder/near_field", |b| {
        b.iter(|| model.cylinder_field(black_box(&state), black_box(&near)))
    });
    group.bench_function("cylinder/near_field_and_jacobian", |b| {
        b.iter(|| model.cylinder_field_and_jacobian(black_box(&state), black_box(&near)))
    });

    // magba's axially magnetised cylinder: the magnet's pose in the world, its polarization
    // J = mu0 m / V along its own z (here the world's), the point in the world frame.
    let volume = std::f64::consts::PI * DIAMETER * DIAMETER / 4.0 * HEIGHT;
    let polarization = Vector3::new(0.0, 0.0, magtrack_core::field::MU0 * MOMENT / volume);
    let position = Point3::from(state.position);
    let magba = |at: &Vector3<f64>| {
        magba::fields::cylinder_B(
            Point3::from(*at),
            position,
            UnitQuaternion::identity(),
            polarization,
            DIAMETER,
            HEIGHT,
        )
    };
    for at in [point, near] {
        let (ours, theirs) = (model.cylinder_field(&state, &at), magba(&at));
        let gap = (ours - theirs).norm() / ours.norm();
        assert!(gap < 1e-9, "magba and magtrack differ by {gap:e} at {at:?}");
    }
    group.bench_function("magba_cylinder/field", |b| {
        b.iter(|| magba(black_box(&point)))
    });
    group.bench_function("magba_cylinder/near_field", |b| {
        b.iter(|| magba(black_box(&near)))
    });
}

/// A ring (10 mm x 5 mm bore x 3 mm) of the same moment, same pose and point: two cylinders.
fn ring(group: &mut BenchmarkGroup<WallTime>) {
    let state = MagnetState {
        position: truth(),
        moment: moment(),
    };
    let point = Vector3::zeros();
    let model = Ring::with_moment(MOMENT, 0.01, 0.005, 0.003);

    group.bench_function("ring/field", |b| {
        b.iter(|| model.ring_field(black_box(&state), black_box(&point)))
    });
    group.bench_function("ring/field_and_jacobian", |b| {
        b.iter(|| model.ring_field_and_jacobian(black_box(&state), black_box(&point)))
    });
}

fn field(c: &mut Criterion) {
    let mut group = c.benchmark_group("field");
    dipole(&mut group);
    cylinder(&mut group);
    ring(&mut group);
    group.finish();
}

criterion_group!(benches, field);
criterion_main!(benches);
