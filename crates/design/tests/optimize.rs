//! The sensor-placement search: on a fixed seed it improves the covered fraction over its regular
//! starting layout, on its sample of the grid and on the whole grid with more directions,
//! and the same seed gives the same rig.

mod common;

use common::rig;
use magtrack_design::optimize::{search, Mount, Objective, SearchOptions, Space};
use magtrack_design::{map_with, MapOptions};

fn settings(mount: Mount) -> SearchOptions {
    SearchOptions {
        mount,
        clearance: 0.05,
        restarts: 8,
        climbs: 2,
        // Each score climbs every point's worst axis: kept small so that the test stays quick.
        evaluations: 400,
        min_step: 1.0 / 256.0,
        seed: 7,
    }
}

#[test]
fn the_search_improves_on_its_regular_layout_and_repeats_on_a_fixed_seed() {
    let rig = rig("cube-eight-sensors-turning.toml");
    let scored = MapOptions {
        spacing: 0.02,
        directions: 8,
    };
    let full = MapOptions {
        spacing: 0.02,
        directions: 12,
    };
    let target = 0.005;
    let objective = Objective::new(&rig, &scored, 300, 1, target).unwrap();
    assert_eq!(objective.points(), 300);
    let space = Space::of_rig(&rig, 0.05);
    for (mount, n) in [(Mount::Ring, 4), (Mount::Box, 4)] {
        let options = settings(mount);
        let found = search(&objective, space, n, &options, &mut |_| {});
        assert!(found.evaluations <= options.evaluations + 1, "{mount:?}");
        assert_eq!(found.best.positions.len(), n);
        let (start, best) = (found.regular.score, found.best.score);
        assert!(
            best.covered > start.covered && best.value > start.value,
            "{mount:?}: {start:?} -> {best:?}"
        );
        // Better where it was not scored too: the whole grid, twice the directions.
        let covered = |positions| {
            map_with(&rig, &objective.sensors(positions), &full)
                .unwrap()
                .covered_fraction(target)
        };
        let (a, b) = (
            covered(&found.regular.positions),
            covered(&found.best.positions),
        );
        assert!(b > a, "{mount:?}: the whole grid's share {a} -> {b}");
    }
    // The same seed, the same layout, to the bit; another seed, another climb.
    let options = SearchOptions {
        evaluations: 120,
        ..settings(Mount::Ring)
    };
    let found = search(&objective, space, 4, &options, &mut |_| {});
    let again = search(&objective, space, 4, &options, &mut |_| {});
    assert_eq!(again, found);
    let other = search(
        &objective,
        space,
        4,
        &SearchOptions { seed: 8, ..options },
        &mut |_| {},
    );
    assert_ne!(other.best.positions, found.best.positions);
}

#[test]
fn progress_is_told_of_every_scored_layout_of_the_climb() {
    let rig = rig("cube-eight-sensors-turning.toml");
    let objective = Objective::new(
        &rig,
        &MapOptions {
            spacing: 0.05,
            directions: 3,
        },
        50,
        1,
        0.005,
    )
    .unwrap();
    let space = Space::of_rig(&rig, 0.05);
    let options = settings(Mount::Frame);
    let mut seen = Vec::new();
    let found = search(&objective, space, 3, &options, &mut |p| {
        seen.push((p.evaluations, p.best.value))
    });
    assert!(!seen.is_empty());
    assert!(seen.windows(2).all(|w| w[1].0 > w[0].0), "counts rise");
    assert!(seen.last().unwrap().0 <= found.evaluations);
    // The best told never falls, and the last is the one found.
    assert!(seen.windows(2).all(|w| w[1].1 >= w[0].1));
    assert!(seen.last().unwrap().1 <= found.best.score.value);
}
