//! The Cramér-Rao bound map of `magtrack design`: the 8-sensor cube's 30 cm workspace on a
//! 30 x 30 x 30 grid (1 cm cells, 27 000 points), in parallel over the points (rayon, every
//! core), position only, and position + direction (5 DOF) with the worst case over the nominal
//! direction and 6 directions on the Fibonacci sphere (the CLI's default is 26: the 5-DOF map's
//! time grows linearly with the count).

use criterion::{criterion_group, criterion_main, Criterion};
use magtrack_core::rig::EstimatedState;
use magtrack_core::Rig;
use magtrack_design::{map, MapOptions};
use std::hint::black_box;
use std::path::Path;

/// Directions of the 5-DOF bench (besides the nominal one).
const DIRECTIONS: usize = 6;

fn cube(direction: bool) -> Rig {
    magtrack::plugins::link();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cube-eight-sensors.toml");
    let mut rig = Rig::load(&path).unwrap();
    if direction {
        rig.magnets[0].estimate.push(EstimatedState::Direction);
    }
    rig
}

fn bound_map(c: &mut Criterion) {
    let options = MapOptions {
        spacing: 0.01,
        directions: DIRECTIONS,
    };
    let mut group = c.benchmark_group("design_map");
    group.sample_size(10);
    for (name, direction) in [
        ("cube8_30x30x30_position", false),
        ("cube8_30x30x30_5dof_7_directions", true),
    ] {
        let rig = cube(direction);
        let points = map(&rig, &options).unwrap().points.len();
        assert_eq!(points, 27_000);
        group.bench_function(name, |b| b.iter(|| map(black_box(&rig), &options).unwrap()));
    }
    group.finish();
}

criterion_group!(benches, bound_map);
criterion_main!(benches);
