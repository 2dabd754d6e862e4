//! The phidget driver against the vendor's own libphidget22, with no device attached: the library
//! of the phidget22 wheel that `tests/setup.sh` installs into the repository's `.venv` (the
//! version pinned in tests/reference/requirements.txt; it needs libusb-1.0, which `.ci/run`
//! installs). The wheel ships no C header: the codes expected are those of its own
//! `Phidget22/ErrorCode.py` and `ErrorEventCode.py`, read from the same install.
//!
//! Each test loads the library through the driver's own loader (`ffi::load`, or a rig's
//! `library` key), makes every call the driver makes that a library can answer without a device,
//! and checks each return code. Opening waits on the library's own attach timeout (200 ms), under
//! a bound of its own so that a library that never returns fails the test instead of hanging it.
//! The stand-in library (tests/stand_in.rs) covers what needs a device.
#![cfg(all(target_os = "linux", target_arch = "x86_64"))]

use magtrack_core::{DriverError, OpenContext, Rig, SampleSource};
use magtrack_phidget::ffi::{self, Api, Handle};
use std::collections::BTreeMap;
use std::ffi::{c_char, c_void};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The pinned wheel (tests/reference/requirements.txt).
const VERSION: &str = "1.26.20260821";
const ATTACH_TIMEOUT_MS: u32 = 200;
/// How long a call that should return after `ATTACH_TIMEOUT_MS` may take before the test calls it
/// hung.
const HANG: Duration = Duration::from_secs(30);

/// The installed `Phidget22` package in the repository's `.venv`.
fn package() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let root = root.canonicalize().unwrap_or(root);
    let lib = root.join(".venv/lib");
    let setup = "run `bash tests/setup.sh` at the repository's root: it installs the phidget22 \
                 wheel, which holds libphidget22, into .venv";
    let entries = std::fs::read_dir(&lib).unwrap_or_else(|e| {
        panic!(
            "no Python virtual environment at {}: {e}; {setup}",
            lib.display()
        )
    });
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.path().join("site-packages/Phidget22"))
        .filter(|p| p.join("ErrorCode.py").is_file())
        .collect();
    found.sort();
    match found.pop() {
        Some(p) => p,
        None => panic!(
            "the phidget22 wheel is not installed in {}/python*/site-packages; {setup}",
            lib.display()
        ),
    }
}

/// The wheel's libphidget22 (`Phidget22/.libs/libphidget22*.so*`).
fn library() -> String {
    let libs = package().join(".libs");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&libs)
        .unwrap_or_else(|e| panic!("{}: {e}; run `bash tests/setup.sh`", libs.display()))
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libphidget22") && n.contains(".so"))
        })
        .collect();
    found.sort();
    assert_eq!(
        found.len(),
        1,
        "expected one libphidget22 in {}, found {found:?}; run `bash tests/setup.sh`",
        libs.display()
    );
    found[0].to_string_lossy().into_owned()
}

/// `NAME = value` of the enum class in one of the package's generated files.
fn vendor_codes(file: &str) -> BTreeMap<String, u32> {
    let path = package().join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    let codes: BTreeMap<String, u32> = text
        .lines()
        .filter_map(|line| {
            let (name, value) = line.strip_prefix("    ")?.split_once(" = ")?;
            let name = name.trim();
            (name.starts_with("EPHIDGET_") || name.starts_with("EEPHIDGET_"))
                .then(|| (name.to_string(), value.trim().parse().ok()))
        })
        .map(|(name, value)| {
            (
                name.clone(),
                value.unwrap_or_else(|| panic!("{}: {name} is not a number", path.display())),
            )
        })
        .collect();
    assert!(codes.len() > 20, "{}: found only {codes:?}", path.display());
    codes
}

fn code(name: &str) -> u32 {
    *vendor_codes("ErrorCode.py")
        .get(name)
        .unwrap_or_else(|| panic!("the vendor's ErrorCode.py has no {name}"))
}

/// The driver's loader on the wheel's library; a failure says what the loader said.
fn load() -> Api {
    let path = library();
    match ffi::load(&path) {
        Ok(api) => api,
        Err(ffi::LoadError::Open(why)) => match ffi::missing_dependency(&path, &why) {
            Some(dep) => panic!(
                "{path} needs {dep}, which is not installed ({why}); on Debian: apt-get install \
                 libusb-1.0-0 (.ci/run does)"
            ),
            None => panic!("{path} did not load: {why}"),
        },
        Err(e) => panic!("{path} is not the phidget22 the driver expects: {e:?}"),
    }
}

/// Runs `f` on its own thread and waits for it at most `HANG`.
fn bounded<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (send, receive) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = send.send(f());
    });
    receive
        .recv_timeout(HANG)
        .unwrap_or_else(|e| panic!("{what} did not return within {HANG:?}: {e}"))
}

static CALLBACKS: AtomicU64 = AtomicU64::new(0);

unsafe extern "system" fn on_attach(_ch: Handle, _ctx: *mut c_void) {
    CALLBACKS.fetch_add(1, Ordering::Relaxed);
}

unsafe extern "system" fn on_error(_ch: Handle, _ctx: *mut c_void, _code: u32, _d: *const c_char) {
    CALLBACKS.fetch_add(1, Ordering::Relaxed);
}

unsafe extern "system" fn on_field(_ch: Handle, _ctx: *mut c_void, _f: *const f64, _t: f64) {
    CALLBACKS.fetch_add(1, Ordering::Relaxed);
}

/// A handle that may cross to the thread that opens it.
struct Channel(Handle);
// SAFETY: libphidget22's calls lock the channel; one thread uses it at a time here.
unsafe impl Send for Channel {}

#[test]
fn every_call_the_driver_makes_without_a_device_returns_the_vendors_code() {
    let api = load();
    let (ok, timeout, not_attached) = (
        code("EPHIDGET_OK"),
        code("EPHIDGET_TIMEOUT"),
        code("EPHIDGET_NOTATTACHED"),
    );
    let version = api.library_version();
    eprintln!("library version: {version}");
    // "Phidget22 - Version 1.26 - Built ...": the pinned wheel's library.
    let short = VERSION.rsplit_once('.').unwrap().0;
    assert!(version.contains(&format!("Version {short}")), "{version}");

    let mut h: Handle = std::ptr::null_mut();
    // SAFETY: every call is made with the prototype of ffi::Api on a live handle (or, for
    // create, a place for one), as the driver makes it.
    unsafe {
        assert_eq!((api.magnetometer_create)(&mut h), ok);
        assert!(!h.is_null());
        assert_eq!((api.set_device_serial_number)(h, 424242), ok);
        let mut serial = 0;
        assert_eq!((api.get_device_serial_number)(h, &mut serial), ok);
        assert_eq!(serial, 424242, "the serial number set is the one read back");
        assert_eq!((api.set_channel)(h, 0), ok);
        assert_eq!((api.set_hub_port)(h, 2), ok);
        let ctx = 7usize as *mut c_void;
        assert_eq!((api.set_on_attach_handler)(h, Some(on_attach), ctx), ok);
        assert_eq!((api.set_on_detach_handler)(h, Some(on_attach), ctx), ok);
        assert_eq!((api.set_on_error_handler)(h, Some(on_error), ctx), ok);
        assert_eq!(
            (api.set_on_magnetic_field_change_handler)(h, Some(on_field), ctx),
            ok
        );
        // What needs an attached device says so before open.
        let mut ms = 0u32;
        assert_eq!((api.get_min_data_interval)(h, &mut ms), not_attached);
        assert_eq!((api.get_max_data_interval)(h, &mut ms), not_attached);
        assert_eq!((api.set_data_interval)(h, 8), not_attached);
        assert_eq!((api.reset_correction_parameters)(h), not_attached);
    }

    let channel = Channel(h);
    let (status, waited) = bounded("Phidget_openWaitForAttachment", move || {
        let channel = channel;
        let started = Instant::now();
        // SAFETY: as above.
        let status = unsafe { (api.open_wait_for_attachment)(channel.0, ATTACH_TIMEOUT_MS) };
        (status, started.elapsed())
    });
    eprintln!(
        "Phidget_openWaitForAttachment({ATTACH_TIMEOUT_MS} ms): {} after {waited:?}",
        api.describe(status)
    );
    assert_eq!(status, timeout, "{}", api.describe(status));
    assert!(
        waited >= Duration::from_millis(ATTACH_TIMEOUT_MS as u64 - 1),
        "returned after {waited:?}, before its timeout"
    );
    // Phidget_getErrorDescription answers with the library's own words.
    let described = api.describe(timeout);
    assert_eq!(described, "Timed Out (EPHIDGET_TIMEOUT 0x03)");

    // SAFETY: as above.
    unsafe {
        // Open, not attached: still no device values.
        let mut ms = 0u32;
        assert_eq!((api.get_min_data_interval)(h, &mut ms), not_attached);
        assert_eq!((api.close)(h), ok);
        assert_eq!((api.magnetometer_delete)(&mut h), ok);
        assert!(h.is_null(), "delete clears the handle");
    }
    assert_eq!(CALLBACKS.load(Ordering::Relaxed), 0, "no device, no event");
}

fn open(rig: Rig) -> Result<Box<dyn SampleSource>, DriverError> {
    bounded("opening the phidget sensor", move || {
        rig.sensors[0].driver.open(&OpenContext::of(&rig, 0))
    })
}

#[test]
fn the_driver_opening_with_no_device_attached_says_so_after_the_timeout() {
    // Keeps the field-model and solver plugins a rig needs in this binary.
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_lm::LevenbergMarquardt::default());
    let path = library();
    let text = format!(
        r#"
        name = "real-phidget22"
        [[magnets]]
        model = {{ type = "dipole", moment = 1.0 }}
        [[sensors]]
        id = "mag"
        position = [0, 0, 0]
        driver = {{ type = "phidget", library = {path:?}, serial_number = 1234, hub_port = 2, attach_timeout = "{ATTACH_TIMEOUT_MS} ms" }}
        "#
    );
    let rig = Rig::parse(&text, Path::new("real-phidget22.toml")).unwrap_or_else(|e| panic!("{e}"));
    let started = Instant::now();
    let message = match open(rig) {
        Ok(_) => panic!("opened a phidget sensor with no device attached"),
        Err(e) => e.message,
    };
    eprintln!("after {:?}: {message}", started.elapsed());
    assert!(started.elapsed() >= Duration::from_millis(ATTACH_TIMEOUT_MS as u64 - 1));
    let short = VERSION.rsplit_once('.').unwrap().0;
    for part in [
        "sensor `mag`",
        "serial number 1234, channel 0, hub port 2",
        &format!("attached within {ATTACH_TIMEOUT_MS} ms"),
        "EPHIDGET_TIMEOUT 0x03",
        &format!("Version {short}"),
        &path,
        "attach_timeout",
    ] {
        assert!(message.contains(part), "{part:?} missing from: {message}");
    }
}

#[test]
fn the_driver_names_every_code_as_the_vendor_does() {
    let returns = vendor_codes("ErrorCode.py");
    let events = vendor_codes("ErrorEventCode.py");
    for (name, &value) in &returns {
        assert_eq!(ffi::return_code_name(value), name, "return code {value:#x}");
    }
    for (name, &value) in &events {
        assert_eq!(ffi::error_event_name(value), name, "error event {value:#x}");
    }
    // And no name the vendor does not have.
    for value in 0..0x2000 {
        let name = ffi::return_code_name(value);
        assert!(
            name == "PhidgetReturnCode" || returns.get(name) == Some(&value),
            "{value:#x}: {name}"
        );
        let name = ffi::error_event_name(value);
        assert!(
            name == "error event" || events.get(name) == Some(&value),
            "{value:#x}: {name}"
        );
    }
    assert_eq!(ffi::EPHIDGET_OK, returns["EPHIDGET_OK"]);
    assert_eq!(ffi::EPHIDGET_TIMEOUT, returns["EPHIDGET_TIMEOUT"]);
    assert_eq!(ffi::EEPHIDGET_OK, events["EEPHIDGET_OK"]);
    // PHIDGET_SERIALNUMBER_ANY: `ANY_SERIAL_NUMBER = -1` in the package's Phidget.py.
    let phidget = std::fs::read_to_string(package().join("Phidget.py")).unwrap();
    assert!(
        phidget
            .lines()
            .any(|l| l.trim() == format!("ANY_SERIAL_NUMBER = {}", ffi::SERIAL_NUMBER_ANY)),
        "Phidget.py has no ANY_SERIAL_NUMBER = {}",
        ffi::SERIAL_NUMBER_ANY
    );
}
