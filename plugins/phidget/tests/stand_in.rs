//! The phidget driver against a stand-in for libphidget22 (tests/stand_in/phidget22_stand_in.c,
//! built here with the system C compiler): the same C ABI, a simulated device on its own thread.
//! Each test loads its own copy of the stand-in, so the tests run in parallel without sharing the
//! stand-in's state. Every wait is bounded.

use libloading::Library;
use magtrack_core::{DriverError, DriverEvent, OpenContext, Reading, Rig, SampleSource};
use magtrack_phidget::{Phidget, UNKNOWN_VALUE};
use std::ffi::{c_char, c_int, CString};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const SERIAL: i32 = 424242;
const EVENT_TIMEOUT: Duration = Duration::from_secs(30);

/// Keeps the field-model and solver plugins a rig needs linked into this test binary.
fn link_plugins() {
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_lm::LevenbergMarquardt::default());
}

/// Builds the shared library `out` from the C file `source` with the system C compiler; `extra`
/// goes last on the command line (libraries to link).
fn compile(source: &Path, out: &Path, extra: &[&str]) {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_string());
    let result = Command::new(&cc)
        .args([
            "-shared", "-fPIC", "-O2", "-pthread", "-Wall", "-Wextra", "-Werror", "-o",
        ])
        .arg(out)
        .arg(source)
        .args(extra)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the C compiler `{cc}`: {e}"));
    assert!(
        result.status.success(),
        "building {} failed:\n{}",
        out.display(),
        String::from_utf8_lossy(&result.stderr)
    );
}

fn stand_in_source() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/stand_in/phidget22_stand_in.c")
}

/// Builds the stand-in once per test run and keeps the library's bytes (the build folder goes).
fn built() -> &'static [u8] {
    static BUILT: OnceLock<Vec<u8>> = OnceLock::new();
    BUILT.get_or_init(|| {
        let dir = tempfile::Builder::new()
            .prefix("phidget22-stand-in-")
            .tempdir_in(env!("CARGO_TARGET_TMPDIR"))
            .unwrap();
        let out = dir.path().join("libphidget22_stand_in.so");
        compile(&stand_in_source(), &out, &[]);
        std::fs::read(&out).unwrap()
    })
}

type Script = unsafe extern "C" fn(i32, c_int, u32, u32, c_int, c_int, c_int, c_int, c_int);
type Get = unsafe extern "C" fn(*const c_char) -> i64;

/// What the simulated device does.
#[derive(Clone, Copy)]
struct Device {
    serial: i32,
    present: bool,
    min_interval_ms: u32,
    max_interval_ms: u32,
    /// Readings before the saturation error, after it, and after the re-attach.
    n: [i32; 3],
    /// One reading of PUNK_DBL after the saturation error.
    saturate: bool,
    /// One more field callback 50 ms after Phidget_close, as a misbehaving library would.
    fire_after_close: bool,
}

impl Default for Device {
    fn default() -> Self {
        Device {
            serial: SERIAL,
            present: true,
            min_interval_ms: 4,
            max_interval_ms: 1000,
            n: [3, 3, 3],
            saturate: true,
            fire_after_close: false,
        }
    }
}

/// One test's copy of the stand-in.
struct StandIn {
    dir: tempfile::TempDir,
    path: PathBuf,
    library: &'static Library,
    get: Get,
}

impl StandIn {
    fn new(device: Device) -> StandIn {
        Self::at("libphidget22.so.0", device)
    }

    /// A copy at `relative` inside a fresh folder.
    fn at(relative: &str, device: Device) -> StandIn {
        let dir = tempfile::Builder::new()
            .prefix("phidget-test-")
            .tempdir_in(env!("CARGO_TARGET_TMPDIR"))
            .unwrap();
        let path = dir.path().join(relative);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, built()).unwrap();
        // The same file the driver will load: dlopen hands both the same copy. Never unloaded,
        // like the driver's.
        let library: &'static Library =
            Box::leak(Box::new(unsafe { Library::new(&path) }.unwrap()));
        let script: Script = unsafe { *library.get::<Script>(b"StandIn_script\0").unwrap() };
        let get: Get = unsafe { *library.get::<Get>(b"StandIn_get\0").unwrap() };
        let [n1, n2, n3] = device.n;
        unsafe {
            script(
                device.serial,
                device.present as c_int,
                device.min_interval_ms,
                device.max_interval_ms,
                n1,
                n2,
                n3,
                device.saturate as c_int,
                device.fire_after_close as c_int,
            )
        };
        StandIn {
            dir,
            path,
            library,
            get,
        }
    }

    /// `n` readings back to back after the first ones.
    fn burst(&self, n: c_int) {
        let burst: unsafe extern "C" fn(c_int) =
            unsafe { *self.library.get(b"StandIn_burst\0").unwrap() };
        unsafe { burst(n) }
    }

    fn get(&self, name: &str) -> i64 {
        let name = CString::new(name).unwrap();
        let value = unsafe { (self.get)(name.as_ptr()) };
        assert_ne!(value, -999, "the stand-in has no counter {name:?}");
        value
    }

    /// A rig with one phidget sensor; `driver` holds the extra keys of its driver table.
    fn rig(&self, driver: &str) -> Rig {
        self.rig_with_library(&format!("{:?}", self.path.to_str().unwrap()), driver)
    }

    fn rig_with_library(&self, library: &str, driver: &str) -> Rig {
        link_plugins();
        let sep = if driver.is_empty() { "" } else { ", " };
        // A bounded wait unless the test gives its own.
        let timeout = if driver.contains("attach_timeout") {
            ""
        } else {
            ", attach_timeout = \"2 s\""
        };
        let text = format!(
            r#"
            name = "phidget-test"
            [[magnets]]
            position = [0, 0, 0.2]
            model = {{ type = "dipole", moment = 1.0 }}
            [[sensors]]
            id = "mag"
            position = [0, 0, 0]
            driver = {{ type = "phidget", library = {library}{timeout}{sep}{driver} }}
            "#
        );
        Rig::parse(&text, &self.dir.path().join("rig.toml")).unwrap_or_else(|e| panic!("{e}"))
    }
}

fn open(rig: &Rig) -> Result<Box<dyn SampleSource>, DriverError> {
    rig.sensors[0].driver.open(&OpenContext::of(rig, 0))
}

fn next(source: &mut dyn SampleSource) -> DriverEvent {
    source
        .next_event(EVENT_TIMEOUT)
        .expect("the driver failed")
        .expect("no event within the timeout")
}

fn reading(event: DriverEvent) -> Reading {
    match event {
        DriverEvent::Reading(r) => r,
        other => panic!("expected a reading, got {other:?}"),
    }
}

/// Reading k of the stand-in: gauss in, tesla out.
fn expect_field(r: &Reading, k: u64) {
    let kf = k as f64;
    let gauss = [0.125 + 0.001 * kf, -0.25 + 0.002 * kf, 0.5 - 0.0005 * kf];
    for (axis, g) in gauss.iter().enumerate() {
        let tesla = g * 1e-4;
        assert!(
            (r.field[axis] - tesla).abs() <= 1e-19,
            "reading {k} axis {axis}: {} T, expected {tesla} T",
            r.field[axis]
        );
    }
}

/// Readings `(k, reading)` of one attach, the device `interval_ms` apart: their stamps keep the
/// device's spacing exactly (the stand-in's clock steps one interval per reading).
fn expect_device_spacing(readings: &[(u64, Reading)], interval_ms: u64) {
    let (k0, first) = readings[0];
    for (k, r) in readings {
        assert_eq!(
            r.t_ns - first.t_ns,
            (k - k0) * interval_ms * 1_000_000,
            "reading {k} against reading {k0}"
        );
    }
}

fn error_message(result: Result<Box<dyn SampleSource>, DriverError>) -> String {
    match result {
        Ok(_) => panic!("open succeeded, expected an error"),
        Err(e) => {
            eprintln!("{}", e.message);
            e.message
        }
    }
}

#[test]
fn readings_in_tesla_on_the_device_clock_events_in_order_and_clean_shutdown() {
    let stand_in = StandIn::new(Device::default());
    let rig = stand_in.rig(&format!("serial_number = {SERIAL}"));
    let started = Instant::now();
    let opened_ns = magtrack_core::clock::host_ns();
    let mut source = open(&rig).unwrap();

    match next(&mut *source) {
        DriverEvent::Connected { description } => {
            assert!(description.contains("424242"), "{description}");
            // Phidget_getLibraryVersion's text and where the library came from.
            let library = format!(
                "phidget22 stand-in (magtrack tests) from `{}`",
                stand_in.path.display()
            );
            assert!(description.contains(&library), "{description}");
        }
        other => panic!("expected Connected first, got {other:?}"),
    }
    let mut first_attach = Vec::new();
    for k in 0..3 {
        first_attach.push((k, reading(next(&mut *source))));
    }
    let received_ns = magtrack_core::clock::host_ns();
    match next(&mut *source) {
        DriverEvent::Dropped { reason } => {
            assert!(reason.contains("Magnetic field saturated"), "{reason}");
            assert!(reason.contains("EEPHIDGET_SATURATION"), "{reason}");
        }
        other => panic!("expected the error event, got {other:?}"),
    }
    // Reading 3 carries PUNK_DBL; the "cleared" error event is not a drop.
    assert_eq!(
        next(&mut *source),
        DriverEvent::Dropped {
            reason: UNKNOWN_VALUE.to_string()
        }
    );
    for k in 4..7 {
        first_attach.push((k, reading(next(&mut *source))));
    }
    match next(&mut *source) {
        DriverEvent::Disconnected { reason } => {
            assert!(reason.contains("424242"), "{reason}");
            assert!(reason.contains("re-attaches"), "{reason}");
        }
        other => panic!("expected Disconnected, got {other:?}"),
    }
    assert!(matches!(next(&mut *source), DriverEvent::Connected { .. }));
    let mut second_attach = Vec::new();
    for k in 7..10 {
        second_attach.push((k, reading(next(&mut *source))));
    }
    let done_ns = magtrack_core::clock::host_ns();

    for (k, r) in first_attach.iter().chain(&second_attach) {
        expect_field(r, *k);
    }
    // On the host's wall clock, anchored at the first reading's arrival...
    let t0 = first_attach[0].1.t_ns;
    assert!(
        opened_ns <= t0 && t0 <= received_ns,
        "{opened_ns} {t0} {received_ns}"
    );
    // ...with the device's spacing, the dropped reading 3 included.
    expect_device_spacing(&first_attach, 8);
    // The device clock restarted with the re-attach: anchored anew, later than before.
    let t7 = second_attach[0].1.t_ns;
    assert!(first_attach[5].1.t_ns < t7 && t7 <= done_ns);
    expect_device_spacing(&second_attach, 8);
    // Ten readings 8 ms apart (and a pause) took real time: the stand-in ran at the interval set.
    assert!(started.elapsed() >= Duration::from_millis(70));
    assert_eq!(source.next_event(Duration::from_millis(300)).unwrap(), None);

    assert_eq!(stand_in.get("serial_number"), SERIAL as i64);
    assert_eq!(stand_in.get("channel"), 0);
    assert_eq!(stand_in.get("hub_port"), -1, "no hub port was set");
    assert_eq!(stand_in.get("data_interval"), 8);
    // Once after open, once after the re-attach (the device came back with its default).
    assert_eq!(stand_in.get("data_interval_calls"), 2);
    assert_eq!(stand_in.get("reset_correction_calls"), 0);
    assert_eq!(stand_in.get("open_timeout"), 2000);
    assert_eq!(stand_in.get("handlers_set"), 4);
    assert_eq!(stand_in.get("field_callbacks"), 10);
    assert_eq!(stand_in.get("closes"), 0);

    drop(source);
    assert_eq!(stand_in.get("closes"), 1);
    assert_eq!(stand_in.get("deletes"), 1);
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(stand_in.get("callbacks_after_close"), 0);
    assert_eq!(stand_in.get("field_callbacks"), 10);
}

#[test]
fn serial_channel_hub_port_interval_and_reset_pass_through() {
    let stand_in = StandIn::new(Device {
        serial: 777,
        n: [2, 0, 0],
        saturate: false,
        ..Device::default()
    });
    let rig = stand_in.rig(
        "serial_number = 777, channel = 0, hub_port = 2, data_interval = \"16 ms\", \
         reset_correction = true, attach_timeout = \"1500 ms\"",
    );
    let mut source = open(&rig).unwrap();
    assert!(matches!(next(&mut *source), DriverEvent::Connected { .. }));
    let first = reading(next(&mut *source));
    let second = reading(next(&mut *source));
    expect_field(&first, 0);
    expect_field(&second, 1);
    assert_eq!(second.t_ns - first.t_ns, 16_000_000);
    assert_eq!(stand_in.get("serial_number"), 777);
    assert_eq!(stand_in.get("channel"), 0);
    assert_eq!(stand_in.get("hub_port"), 2);
    assert_eq!(stand_in.get("data_interval"), 16);
    assert_eq!(stand_in.get("reset_correction_calls"), 1);
    assert_eq!(stand_in.get("open_timeout"), 1500);
    // After a re-attach both settings are made again.
    assert!(matches!(next(&mut *source), DriverEvent::Dropped { .. }));
    assert!(matches!(
        next(&mut *source),
        DriverEvent::Disconnected { .. }
    ));
    assert!(matches!(next(&mut *source), DriverEvent::Connected { .. }));
    assert_eq!(stand_in.get("data_interval_calls"), 2);
    assert_eq!(stand_in.get("reset_correction_calls"), 2);
    drop(source);
    assert_eq!(stand_in.get("closes"), 1);
    assert_eq!(stand_in.get("deletes"), 1);
}

#[test]
fn any_device_by_default_and_its_serial_number_is_reported() {
    let stand_in = StandIn::new(Device {
        n: [0, 0, 0],
        ..Device::default()
    });
    let rig = stand_in.rig("");
    let mut source = open(&rig).unwrap();
    match next(&mut *source) {
        DriverEvent::Connected { description } => {
            assert!(
                description.contains("serial number 424242"),
                "{description}"
            )
        }
        other => panic!("expected Connected, got {other:?}"),
    }
    assert_eq!(
        stand_in.get("serial_number"),
        -1,
        "PHIDGET_SERIALNUMBER_ANY"
    );
    assert_eq!(stand_in.get("channel"), 0);
    assert_eq!(stand_in.get("data_interval"), 8, "the default, 125 Hz");
}

#[test]
fn no_matching_device_times_out_with_the_selection_and_cleans_up() {
    let stand_in = StandIn::new(Device::default());
    let rig = stand_in.rig("serial_number = 1234, attach_timeout = \"100 ms\"");
    let started = Instant::now();
    let message = error_message(open(&rig));
    assert!(started.elapsed() < Duration::from_secs(2));
    for part in [
        "sensor `mag`",
        "serial number 1234",
        "channel 0",
        "within 100 ms",
        "Timed Out",
        "EPHIDGET_TIMEOUT",
        "phidget22 stand-in (magtrack tests)",
        "attach_timeout",
    ] {
        assert!(message.contains(part), "{part:?} missing from: {message}");
    }
    assert_eq!(stand_in.get("open_timeout"), 100);
    assert_eq!(stand_in.get("closes"), 1);
    assert_eq!(stand_in.get("deletes"), 1);
}

#[test]
fn data_interval_is_checked_against_the_device_minimum() {
    let stand_in = StandIn::new(Device {
        min_interval_ms: 10,
        ..Device::default()
    });
    let rig = stand_in.rig("");
    let message = error_message(open(&rig));
    for part in ["data_interval 8 ms", "10 to 1000 ms", "getMinDataInterval"] {
        assert!(message.contains(part), "{part:?} missing from: {message}");
    }
    assert_eq!(stand_in.get("data_interval_calls"), 0);
    assert_eq!(stand_in.get("closes"), 1);
    assert_eq!(stand_in.get("deletes"), 1);
}

#[test]
fn a_callback_after_close_reaches_nothing() {
    let stand_in = StandIn::new(Device {
        n: [1, 0, 0],
        saturate: false,
        fire_after_close: true,
        ..Device::default()
    });
    let rig = stand_in.rig("");
    let mut source = open(&rig).unwrap();
    assert!(matches!(next(&mut *source), DriverEvent::Connected { .. }));
    reading(next(&mut *source));
    let before = magtrack_phidget::late_callbacks_ignored();
    drop(source);
    let deadline = Instant::now() + Duration::from_secs(30);
    while stand_in.get("late_callbacks_fired") == 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(stand_in.get("late_callbacks_fired"), 1);
    // The late callback ran after the channel was deleted and its state forgotten: ignored.
    let wait = Instant::now() + Duration::from_secs(30);
    while magtrack_phidget::late_callbacks_ignored() == before && Instant::now() < wait {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(magtrack_phidget::late_callbacks_ignored() > before);
}

#[test]
fn a_consumer_that_falls_behind_loses_readings_where_they_were_lost_but_no_state_events() {
    // One reading at the set interval, then the burst: 904 more than the queue holds.
    let stand_in = StandIn::new(Device {
        n: [1, 0, 1],
        saturate: false,
        ..Device::default()
    });
    let burst = magtrack_phidget::QUEUE_CAPACITY as i64 + 903;
    stand_in.burst(burst as c_int);
    let rig = stand_in.rig("");
    let mut source = open(&rig).unwrap();
    // Nobody reads while the burst, the error, the detach and the re-attach come in.
    let deadline = Instant::now() + Duration::from_secs(30);
    while stand_in.get("field_callbacks") < 1 + burst + 1 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(stand_in.get("field_callbacks"), 1 + burst + 1);

    let mut events = Vec::new();
    while let Some(event) = source.next_event(Duration::from_millis(300)).unwrap() {
        events.push(event);
    }
    let capacity = magtrack_phidget::QUEUE_CAPACITY;
    // Connected, the readings the queue held, the losses, the error, detach, attach, and the
    // reading after the re-attach, lost too: nobody had read the queue yet.
    assert_eq!(events.len(), 1 + capacity + 904 + 3 + 1);
    assert!(matches!(events[0], DriverEvent::Connected { .. }));
    for (k, event) in events[1..=capacity].iter().enumerate() {
        expect_field(&reading(event.clone()), k as u64);
    }
    let held: Vec<(u64, Reading)> = events[1..=capacity]
        .iter()
        .enumerate()
        .map(|(k, e)| (k as u64, reading(e.clone())))
        .collect();
    expect_device_spacing(&held, 8);
    let overflow = DriverEvent::Dropped {
        reason: magtrack_phidget::QUEUE_OVERFLOW.to_string(),
    };
    assert!(events[capacity + 1..capacity + 1 + 904]
        .iter()
        .all(|e| *e == overflow));
    let rest = &events[capacity + 1 + 904..];
    assert!(matches!(&rest[0], DriverEvent::Dropped { reason } if reason.contains("SATURATION")));
    assert!(matches!(rest[1], DriverEvent::Disconnected { .. }));
    assert!(matches!(rest[2], DriverEvent::Connected { .. }));
    assert_eq!(rest[3], overflow, "a loss is reported where it happened");
}

#[test]
fn relative_library_path_resolves_against_the_rig_file() {
    let stand_in = StandIn::at(
        "vendor/lib/libphidget22.so.0",
        Device {
            n: [0, 0, 0],
            ..Device::default()
        },
    );
    let rig = stand_in.rig_with_library("\"vendor/lib/libphidget22.so.0\"", "");
    let mut source = open(&rig).unwrap();
    assert!(matches!(next(&mut *source), DriverEvent::Connected { .. }));
}

#[test]
fn a_missing_library_says_what_is_missing_and_how_to_install_it() {
    let stand_in = StandIn::new(Device::default());
    let rig = stand_in.rig_with_library("\"/nonexistent/phidgets/libphidget22.so.0\"", "");
    let message = error_message(open(&rig));
    for part in [
        "sensor `mag`",
        "phidget22 C library",
        "/nonexistent/phidgets/libphidget22.so.0",
        "No such file",
        "apt-get install libphidget22",
        "`library` key",
    ] {
        assert!(message.contains(part), "{part:?} missing from: {message}");
    }

    // The default names: libphidget22 is not installed on this machine (if it is, the error, if
    // any, is about the device instead).
    link_plugins();
    let text = r#"
        name = "default-library"
        [[magnets]]
        model = { type = "dipole", moment = 1.0 }
        [[sensors]]
        id = "mag"
        position = [0, 0, 0]
        driver = { type = "phidget", attach_timeout = "100 ms" }
    "#;
    let rig = Rig::parse(text, Path::new("default.toml")).unwrap();
    if let Err(e) = open(&rig) {
        eprintln!("{}", e.message);
        if e.message.contains("could not be loaded") {
            for part in [
                "`libphidget22.so.0`",
                "`libphidget22.so`",
                "phidgets.com",
                "apt-get install libphidget22",
                "`library` key",
            ] {
                assert!(
                    e.message.contains(part),
                    "{part:?} missing from: {}",
                    e.message
                );
            }
        } else {
            eprintln!("a phidget22 library is installed here: {}", e.message);
        }
    }
}

#[test]
fn a_library_whose_dependency_is_missing_names_the_dependency() {
    // The stand-in linked against a library that is then removed, as libphidget22 is against
    // libusb-1.0 where that is not installed: the dynamic loader finds the file but not what it
    // needs.
    let stand_in = StandIn::new(Device::default());
    let dir = stand_in.dir.path();
    let empty = dir.join("gone.c");
    std::fs::write(&empty, "int magtrack_gone;\n").unwrap();
    let gone = dir.join("libmagtrack_gone.so");
    compile(&empty, &gone, &[]);
    let library = dir.join("needs-gone/libphidget22.so.0");
    std::fs::create_dir_all(library.parent().unwrap()).unwrap();
    let search = format!("-L{}", dir.display());
    compile(
        &stand_in_source(),
        &library,
        &["-Wl,--no-as-needed", &search, "-lmagtrack_gone"],
    );
    std::fs::remove_file(&gone).unwrap();
    let rig = stand_in.rig_with_library(&format!("{:?}", library.to_str().unwrap()), "");
    let message = error_message(open(&rig));
    for part in [
        "sensor `mag`",
        library.to_str().unwrap(),
        "was found but cannot be loaded",
        "needs `libmagtrack_gone.so`",
        "cannot open shared object file",
        "provides `libmagtrack_gone.so`",
    ] {
        assert!(message.contains(part), "{part:?} missing from: {message}");
    }
}

#[test]
fn a_library_that_is_not_phidget22_is_named_as_such() {
    let stand_in = StandIn::new(Device::default());
    let rig = stand_in.rig_with_library("\"libm.so.6\"", "");
    let message = error_message(open(&rig));
    assert!(
        message.contains("not a usable phidget22 library"),
        "{message}"
    );
    assert!(message.contains("PhidgetMagnetometer_create"), "{message}");
}

#[test]
fn config_defaults_unknown_keys_and_bad_values() {
    let defaults: Phidget = toml::from_str("").unwrap();
    assert_eq!(defaults.serial_number, None);
    assert_eq!(defaults.channel, 0);
    assert_eq!(defaults.hub_port, None);
    assert!((defaults.data_interval.si - 0.008).abs() < 1e-15);
    assert!(!defaults.reset_correction);
    assert_eq!(defaults.library, None);
    assert!((defaults.attach_timeout.si - 5.0).abs() < 1e-15);

    let unknown = toml::from_str::<Phidget>("sample_rate = 125").unwrap_err();
    assert!(unknown.to_string().contains("sample_rate"), "{unknown}");
    let wrong_unit = toml::from_str::<Phidget>("data_interval = \"8 mm\"").unwrap_err();
    assert!(wrong_unit.to_string().contains("time"), "{wrong_unit}");

    let stand_in = StandIn::new(Device::default());
    link_plugins();
    for (keys, key) in [
        ("data_interval = \"8.5 ms\"", "data_interval"),
        ("data_interval = 0", "data_interval"),
        ("serial_number = -3", "serial_number"),
        ("channel = -1", "channel"),
        ("hub_port = -2", "hub_port"),
        ("attach_timeout = 0", "attach_timeout"),
    ] {
        let text = format!(
            r#"
            name = "bad"
            [[magnets]]
            model = {{ type = "dipole", moment = 1.0 }}
            [[sensors]]
            id = "mag"
            position = [0, 0, 0]
            driver = {{ type = "phidget", {keys} }}
            "#
        );
        let error = Rig::parse(&text, &stand_in.dir.path().join("bad.toml"))
            .err()
            .unwrap_or_else(|| panic!("{keys} was accepted"))
            .to_string();
        assert!(error.contains(key), "{keys}: {error}");
    }

    let info = magtrack_core::catalog::plugins()
        .into_iter()
        .find(|p| p.name == "phidget")
        .expect("the phidget driver is in the catalog");
    assert_eq!(info.kind, magtrack_core::PluginKind::Sensor);
    let keys: Vec<&str> = info.keys.iter().map(|k| k.name).collect();
    assert_eq!(
        keys,
        [
            "serial_number",
            "channel",
            "hub_port",
            "data_interval",
            "reset_correction",
            "library",
            "attach_timeout"
        ]
    );
}
