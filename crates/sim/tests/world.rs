//! The live simulated world moves the magnet as `simulate` does: the same path and the same
//! axis over time, swing and all (on the turning cube, 60 degrees).

use magtrack_core::Rig;
use magtrack_sim::trajectory::{axis_at, lissajous};
use magtrack_sim::{simulation, World};
use std::path::Path;

fn turning_cube() -> Rig {
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_lm::LevenbergMarquardt::default());
    magtrack_simulated::link();
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/cube-eight-sensors-turning.toml");
    Rig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn the_live_world_turns_the_axis_as_the_simulated_trajectory_does() {
    let rig = turning_cube();
    let sim = simulation(&rig);
    let swing = sim.trajectory.swing.si;
    assert!((swing - 60f64.to_radians()).abs() < 1e-12, "swing {swing}");
    let world = World::from_rig(&rig);
    let nominal = rig.magnets[0].direction;
    let path = lissajous(sim, &rig.tracking.volume);
    let n = sim.trajectory.points;
    let mut widest: f64 = 0.0;
    // Two laps of the path: slot k is point k mod n.
    for slot in 0..2 * n as u64 {
        let k = slot as usize % n;
        let magnet = world.magnet_at(slot);
        let axis = magnet.moment.normalize();
        let expected = axis_at(sim, &nominal, k, 0.0);
        assert!(
            (axis - expected).norm() < 1e-12,
            "slot {slot}: live axis {axis} vs simulate's {expected}"
        );
        assert!((magnet.moment.norm() - rig.magnets[0].strength).abs() < 1e-12);
        assert_eq!(magnet.position, path[k], "slot {slot}");
        widest = widest.max(axis.angle(&nominal));
    }
    // The axis leaves the vertical by the whole swing (to the path's sampling), not by a degree.
    assert!(
        (widest - swing).abs() < 0.01 * swing,
        "widest tilt {:.2} deg for a swing of {:.2} deg",
        widest.to_degrees(),
        swing.to_degrees()
    );
}
