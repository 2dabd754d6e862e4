//! The simulated driver as a rig uses it: its errors reach the simulator through the sim crate's
//! registry, and it opens with a small context carrying the simulated world, not the rig.

use magtrack_core::{DriverEvent, OpenContext, Rig};
use magtrack_sim::{simulated_errors, World};
use std::time::Duration;

fn link_plugins() {
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_lm::LevenbergMarquardt::default());
    magtrack_simulated::link();
}

fn rig() -> Rig {
    link_plugins();
    let text = r#"
        name = "simulated-rig"
        [[magnets]]
        position = [0, 0, 0.2]
        model = { type = "dipole", moment = 1.04 }
        [[sensors]]
        id = "a"
        position = [0, 0, 0]
        range = "8 G"
        noise = { resolution = "3 mG" }
        driver = { type = "simulated", scale = [1.01, 1, 1], bias = ["1 uT", "0 T", "0 T"] }
        [simulation]
        rate = "1000 Hz"
    "#;
    Rig::parse(text, std::path::Path::new("rig.toml")).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn the_simulator_reads_the_errors_from_the_driver_options() {
    let rig = rig();
    let errors = simulated_errors(rig.sensors[0].driver.as_ref()).unwrap();
    assert_eq!(errors.scale, nalgebra::Vector3::new(1.01, 1.0, 1.0));
    assert_eq!(errors.bias, nalgebra::Vector3::new(1e-6, 0.0, 0.0));
    // The range comes from the rig, through the error model.
    let model = magtrack_sim::ErrorModel::from_rig(&rig);
    assert_eq!(model.sensors[0].full_scale, Some(8e-4));
    assert_eq!(model.sensors[0].scale, errors.scale);
}

#[test]
fn opens_on_the_world_and_says_when_there_is_none() {
    let rig = rig();
    let driver = rig.sensors[0].driver.as_ref();
    let err = driver
        .open(&OpenContext::of(&rig, 0))
        .err()
        .unwrap()
        .message;
    assert!(
        err.contains("\"a\"") && err.contains("simulated world"),
        "{err}"
    );

    let world = World::from_rig(&rig);
    let cx = OpenContext {
        world: Some(&world),
        ..OpenContext::of(&rig, 0)
    };
    let mut source = driver.open(&cx).unwrap();
    let mut readings = 0;
    while readings < 3 {
        match source.next_event(Duration::from_millis(100)).unwrap() {
            Some(DriverEvent::Reading(r)) => {
                assert!(r.field.norm() > 1e-6 && r.t_ns % 1_000_000 == 0, "{r:?}");
                readings += 1;
            }
            Some(DriverEvent::Connected { description }) => {
                assert!(description.contains("1000 Hz"), "{description}")
            }
            other => panic!("{other:?}"),
        }
    }
}

/// The driver reads the field of the magnet where the world puts it at each time slot, its axis
/// turned by the trajectory's swing: exact readings (no noise, no resolution) are that field.
#[test]
fn readings_follow_the_swinging_axis_of_the_world() {
    link_plugins();
    let text = r#"
        name = "swinging"
        [[magnets]]
        position = [0, 0, 0.2]
        model = { type = "dipole", moment = 1.04 }
        [[sensors]]
        id = "a"
        position = [0.1, 0, 0]
        noise = { white = "0 mG", resolution = "0 mG" }
        driver = { type = "simulated" }
        [simulation]
        rate = "1000 Hz"
        [simulation.trajectory]
        points = 20
        swing = "60 deg"
    "#;
    let rig = Rig::parse(text, std::path::Path::new("rig.toml")).unwrap();
    let world = World::from_rig(&rig);
    let cx = OpenContext {
        world: Some(&world),
        ..OpenContext::of(&rig, 0)
    };
    let mut source = rig.sensors[0].driver.open(&cx).unwrap();
    let (model, pose) = (rig.magnets[0].model.as_ref(), rig.sensors[0].pose);
    let (mut readings, mut turned) = (0, 0);
    while readings < 40 {
        if let Some(DriverEvent::Reading(r)) =
            source.next_event(Duration::from_millis(100)).unwrap()
        {
            let slot = r.t_ns / 1_000_000;
            let magnet = world.magnet_at(slot);
            let expected = pose.to_sensor(&model.field(&magnet, &pose.position));
            assert!(
                (r.field - expected).norm() <= 1e-12 * expected.norm(),
                "slot {slot}: {} vs {expected}",
                r.field
            );
            let upright = magtrack_core::MagnetState {
                moment: nalgebra::Vector3::z() * magnet.moment.norm(),
                ..magnet
            };
            let still = pose.to_sensor(&model.field(&upright, &pose.position));
            turned += usize::from((r.field - still).norm() > 0.1 * still.norm());
            readings += 1;
        }
    }
    // Two laps of the 20-point path: most readings see the axis well away from vertical.
    assert!(
        turned > 20,
        "{turned} of {readings} readings saw a turned axis"
    );
}
