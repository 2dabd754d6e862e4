//! The Cramér-Rao bound map of `magtrack design`: the 8-sensor cube's 30 cm workspace on a
//! 30 x 30 x 30 grid (1 cm cells, 27 000 points), in parallel over the points (rayon, every
//! core), position only, and position + direction (5 DOF) with the worst case over the nominal
//! direction and 6 directions on the Fibonacci sphere (the CLI's default is 26: the 5-DOF map's
//! time grows linearly with the count). And one step of `magtrack design --optimize`'s search:
//! one layout of 8 sensors on the box mount scored (the CLI's defaults: 1000 points of the 1 cm
//! grid, worst of the nominal direction and 12 more); a climb's sweep is at most two such scores
//! per parameter (32 for 8 sensors on the box).

use criterion::{criterion_group, criterion_main, Criterion};
use magtrack_core::rig::EstimatedState;
use magtrack_core::Rig;
use magtrack_design::optimize::{positions, Mount, Objective, Space};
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

fn optimizer_step(c: &mut Criterion) {
    let rig = cube(true);
    let objective = Objective::new(
        &rig,
        &MapOptions {
            spacing: 0.01,
            directions: 12,
        },
        1000,
        1,
        0.005,
    )
    .unwrap();
    let space = Space::of_rig(&rig, 0.05);
    let layout = positions(Mount::Box, &space, &Mount::Box.regular(8));
    let mut group = c.benchmark_group("design_optimize");
    group.sample_size(10);
    group.bench_function("score_box8_1000_points_13_directions", |b| {
        b.iter(|| objective.score(black_box(&layout)))
    });
    group.finish();
}

criterion_group!(benches, bound_map, optimizer_step);
criterion_main!(benches);
