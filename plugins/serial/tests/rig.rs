//! The driver as a rig uses it: `type = "serial"` in a rig file, checked by `Rig::parse`, listed in
//! the catalog, opened through `Sensor::open` with a port path relative to the rig file.

mod common;

use common::Pty;
use magtrack_core::catalog::{self, PluginKind};
use magtrack_core::{DriverEvent, OpenContext, Rig};
use std::time::{Duration, Instant};

fn link_plugins() {
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_lm::LevenbergMarquardt::default());
    let _ = std::hint::black_box(magtrack_serial::Serial::new("/dev/ttyACM0", "uT"));
}

fn rig_text(driver: &str) -> String {
    format!(
        r#"
        name = "serial-rig"
        [[magnets]]
        position = [0, 0, 0.2]
        model = {{ type = "dipole", moment = 1.04 }}
        [[sensors]]
        id = "board"
        position = [0, 0, 0]
        noise = {{ resolution = "3 mG" }}
        driver = {driver}
        "#
    )
}

#[test]
fn listed_in_the_catalog_with_its_keys() {
    link_plugins();
    assert!(catalog::names(PluginKind::Sensor).contains(&"serial"));
    let info = catalog::plugins()
        .into_iter()
        .find(|p| p.kind == PluginKind::Sensor && p.name == "serial")
        .unwrap();
    let keys: Vec<&str> = info.keys.iter().map(|k| k.name).collect();
    assert_eq!(
        keys,
        [
            "port",
            "baud",
            "fields",
            "separator",
            "unit",
            "time_unit",
            "range",
            "reconnect.initial",
            "reconnect.max"
        ]
    );
    let unit = info.keys.iter().find(|k| k.name == "unit").unwrap();
    assert_eq!(unit.default, "required");
}

#[test]
fn a_rig_checks_the_driver_and_names_the_key() {
    link_plugins();
    let source = std::path::Path::new("rig.toml");
    let rig = Rig::parse(
        &rig_text(
            r#"{ type = "serial", port = "/dev/ttyACM0", fields = "t,bx,by,bz", unit = "uT" }"#,
        ),
        source,
    )
    .unwrap();
    assert_eq!(rig.sensors[0].driver.typetag_name(), "serial");
    let serial = rig.sensors[0]
        .driver
        .downcast_ref::<magtrack_serial::Serial>();
    assert_eq!(
        serial.map(|s| s.port.as_path()),
        Some(std::path::Path::new("/dev/ttyACM0"))
    );

    let err = Rig::parse(
        &rig_text(
            r#"{ type = "serial", port = "/dev/ttyACM0", fields = "t,bx,by,bq", unit = "uT" }"#,
        ),
        source,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("key `sensors[0].driver.fields`"), "{err}");
    assert!(err.contains("unknown field \"bq\""), "{err}");

    let err = Rig::parse(
        &rig_text(r#"{ type = "serial", port = "/dev/ttyACM0" }"#),
        source,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("missing field `unit`"), "{err}");

    let err = Rig::parse(
        &rig_text(r#"{ type = "serial", port = "/dev/ttyACM0", unit = "cm" }"#),
        source,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("sensors[0].driver.unit"), "{err}");
    assert!(err.contains("is a length"), "{err}");

    let err = Rig::parse(
        &rig_text(r#"{ type = "serial", port = "/dev/ttyACM0", unit = "mG", parity = "none" }"#),
        source,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("unknown field `parity`"), "{err}");
}

#[test]
fn opened_through_the_rig_with_a_relative_port() {
    link_plugins();
    let mut pty = Pty::new();
    let dir = tempfile::tempdir().unwrap();
    std::os::unix::fs::symlink(&pty.path, dir.path().join("board-tty")).unwrap();
    let rig_file = dir.path().join("rig.toml");
    let text = rig_text(r#"{ type = "serial", port = "board-tty", unit = "G" }"#);
    let rig = Rig::parse(&text, &rig_file).unwrap();
    let mut source = rig.sensors[0]
        .driver
        .open(&OpenContext::of(&rig, 0))
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut events = vec![];
    while !events.iter().any(|e| matches!(e, DriverEvent::Reading(_))) {
        assert!(Instant::now() < deadline, "{events:?}");
        if let Some(event) = source.next_event(Duration::from_millis(50)).unwrap() {
            if let DriverEvent::Connected { description } = &event {
                assert!(description.contains("board-tty"), "{description}");
                pty.write(b"\n0.25 0.5 -1\n");
            }
            events.push(event);
        }
    }
    match &events[1] {
        DriverEvent::Reading(r) => {
            assert_eq!(r.field, nalgebra::Vector3::new(0.25e-4, 0.5e-4, -1e-4))
        }
        other => panic!("{other:?}"),
    }

    let missing = rig_text(r#"{ type = "serial", port = "no-such-tty", unit = "G" }"#);
    let rig = Rig::parse(&missing, &rig_file).unwrap();
    let err = rig.sensors[0]
        .driver
        .open(&OpenContext::of(&rig, 0))
        .err()
        .unwrap()
        .message;
    assert!(
        err.starts_with("sensor \"board\" (serial): cannot open"),
        "{err}"
    );
    assert!(
        err.contains("no-such-tty") && err.contains("no such port"),
        "{err}"
    );
}
