//! Cost of one field evaluation: the point dipole's, the exact cylinder's and the ring's field and
//! field + analytic Jacobian, called directly and through the `&dyn FieldModel` the tracker uses,
//! against the central-difference Jacobian every model without an analytic one falls back to.
//!
//! The magnet sits where the solver benches put it (`magtrack_fixtures::cube`: (0.03, -0.02,
//! 0.15) m with a 1.04 A m^2 moment along z), and the field is taken at a sensor at the origin,
//! about 15.4 cm away.

use criterion::{criterion_group, criterion_main, Criterion};
use magtrack_core::field::central_difference_jacobian;
use magtrack_core::{FieldModel, MagnetState};
use magtrack_cylinder::Cylinder;
use magtrack_dipole::{dipole_field, dipole_field_and_jacobian, Dipole};
use magtrack_fixtures::cube::{moment, truth, MOMENT};
use magtrack_ring::Ring;
use nalgebra::Vector3;
use std::hint::black_box;

fn dipole(c: &mut Criterion) {
    let state = MagnetState {
        position: truth(),
        moment: moment(),
    };
    let point = Vector3::zeros();
    let r = point - state.position;
    let model = Dipole::with_moment(MOMENT);
    let dyn_model: &dyn FieldModel = &model;

    let mut group = c.benchmark_group("dipole");
    group.bench_function("field", |b| {
        b.iter(|| dipole_field(black_box(&state.moment), black_box(&r)))
    });
    group.bench_function("field_and_jacobian", |b| {
        b.iter(|| dipole_field_and_jacobian(black_box(&state.moment), black_box(&r)))
    });
    group.bench_function("dyn_field", |b| {
        b.iter(|| black_box(dyn_model).field(black_box(&state), black_box(&point)))
    });
    group.bench_function("dyn_field_and_jacobian", |b| {
        b.iter(|| black_box(dyn_model).field_and_jacobian(black_box(&state), black_box(&point)))
    });
    // What `FieldModel::field_and_jacobian` costs for a model that only provides `field`.
    group.bench_function("central_difference_jacobian", |b| {
        b.iter(|| {
            central_difference_jacobian(black_box(&model), black_box(&state), black_box(&point))
        })
    });
    group.finish();
}

/// The seed magnet (19.05 mm x 3.175 mm) as an exact cylinder, same pose and point as the dipole.
fn cylinder(c: &mut Criterion) {
    let state = MagnetState {
        position: truth(),
        moment: moment(),
    };
    let point = Vector3::zeros();
    let model = Cylinder::with_moment(MOMENT, 0.01905, 0.003175);
    let dyn_model: &dyn FieldModel = &model;

    let mut group = c.benchmark_group("cylinder");
    group.bench_function("field", |b| {
        b.iter(|| model.cylinder_field(black_box(&state), black_box(&point)))
    });
    group.bench_function("field_and_jacobian", |b| {
        b.iter(|| model.cylinder_field_and_jacobian(black_box(&state), black_box(&point)))
    });
    group.bench_function("dyn_field", |b| {
        b.iter(|| black_box(dyn_model).field(black_box(&state), black_box(&point)))
    });
    group.bench_function("dyn_field_and_jacobian", |b| {
        b.iter(|| black_box(dyn_model).field_and_jacobian(black_box(&state), black_box(&point)))
    });
    // Near the magnet (2 cm, off the axis), where the elliptic integrals take more steps.
    let near = state.position + Vector3::new(0.012, 0.0, 0.015);
    group.bench_function("near_field", |b| {
        b.iter(|| model.cylinder_field(black_box(&state), black_box(&near)))
    });
    group.bench_function("near_field_and_jacobian", |b| {
        b.iter(|| model.cylinder_field_and_jacobian(black_box(&state), black_box(&near)))
    });
    group.finish();
}

/// A ring (10 mm x 5 mm bore x 3 mm) of the same moment, same pose and point: two cylinders.
fn ring(c: &mut Criterion) {
    let state = MagnetState {
        position: truth(),
        moment: moment(),
    };
    let point = Vector3::zeros();
    let model = Ring::with_moment(MOMENT, 0.01, 0.005, 0.003);

    let mut group = c.benchmark_group("ring");
    group.bench_function("field", |b| {
        b.iter(|| model.ring_field(black_box(&state), black_box(&point)))
    });
    group.bench_function("field_and_jacobian", |b| {
        b.iter(|| model.ring_field_and_jacobian(black_box(&state), black_box(&point)))
    });
    group.finish();
}

criterion_group!(benches, dipole, cylinder, ring);
criterion_main!(benches);
