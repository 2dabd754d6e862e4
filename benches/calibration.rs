//! Rig calibration (seed Eq. 7-8, staged then joint): a 10 x 10 peg-board grid seen by the seed
//! study's two sensors 4 cm apart, with Table-1-sized errors injected and 1 mG noise.

use criterion::{criterion_group, criterion_main, Criterion};
use magtrack_core::{Geometry, Rig};
use magtrack_rig_calibration::{calibrate_rig, PegMeasurement};
use magtrack_sim::calibration_data::pegboard;
use magtrack_sim::ErrorModel;
use std::hint::black_box;
use std::path::Path;

fn rig() -> Rig {
    magtrack::plugins::link();
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/seed-two-sensors.toml"))
        .unwrap()
        .replace("white = \"0 mG\"", "white = \"1 mG\"")
        .replacen(
            "driver = { type = \"simulated\" }",
            "driver = { type = \"simulated\", scale = [1, 1, 1.02], position_error = [\"-0.47 mm\", \"-0.08 mm\", \"0.56 mm\"], rotation_error = [\"-0.08 deg\", \"0.33 deg\", \"-0.07 deg\"] }",
            1,
        );
    Rig::parse(&text, Path::new("bench.toml")).unwrap()
}

fn rig_calibration(c: &mut Criterion) {
    let rig = rig();
    let errors = ErrorModel::from_rig(&rig);
    let pegs: Vec<PegMeasurement> = pegboard(&rig, &errors, 10, 1, 10.0, 4.0, 7)
        .into_iter()
        .map(|p| PegMeasurement {
            t_ns: None,
            axis: None,
            magnet_position: p.magnet_position,
            readings: p.fields,
        })
        .collect();
    let ids: Vec<String> = rig.sensors.iter().map(|s| s.id.clone()).collect();
    let sigma: Vec<f64> = rig
        .sensors
        .iter()
        .map(|s| s.noise.sigma() / 500f64.sqrt())
        .collect();
    let nominal = Geometry::of_rig(&rig);
    let mut group = c.benchmark_group("rig_calibration");
    group.sample_size(20);
    group.bench_function("grid_10x10_two_sensors", |b| {
        b.iter(|| {
            calibrate_rig(
                rig.magnets[0].model.as_ref(),
                black_box(&nominal),
                &ids,
                &sigma,
                black_box(&pegs),
            )
            .unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, rig_calibration);
criterion_main!(benches);
