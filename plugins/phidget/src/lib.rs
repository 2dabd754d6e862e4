//! Sensor driver `phidget`: the PhidgetSpatial Precision 3/3/3 (1044, and the VINT MOT0109/MOT0110)
//! magnetometer through the vendor's phidget22 C library.
//!
//! The library is loaded when a rig opens the sensor (libloading), not linked: magtrack builds and
//! runs where libphidget22 is absent, and says what is missing only when a phidget sensor is
//! opened. One `PhidgetMagnetometer` channel is created per sensor; its field events (gauss, with
//! the device's timestamp in ms) become [`Reading`](magtrack_core::Reading)s in tesla, stamped in
//! ns on the host's wall clock with the device's own spacing (the first reading after each attach
//! anchors the device clock to its arrival time); attach and detach become `Connected` /
//! `Disconnected` (the channel stays open, so the library re-attaches the device by itself, and
//! the driver sets its data interval again); error events become `Dropped` with the library's
//! description. See `source.rs` for what the callbacks may do and why.
//!
//! ```toml
//! driver = { type = "phidget", serial_number = 424242, data_interval = "8 ms" }
//! ```

#![warn(missing_docs)]

/// The raw phidget22 calls and the loader, public so that tests can make each call against the
/// real library and check its return code.
pub mod ffi;
mod source;

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::units::Time;
use magtrack_core::{DriverError, Invalid, OpenContext, SampleSource, Sensor};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use source::{
    gauss_to_tesla, late_callbacks_ignored, timestamp_ms_to_ns, PhidgetSource, QUEUE_CAPACITY,
    QUEUE_OVERFLOW, TESLA_PER_GAUSS, UNKNOWN_VALUE,
};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// The names tried, in order, when no `library` is given: the file names the dynamic loader
/// searches its path for.
#[cfg(target_os = "linux")]
pub const DEFAULT_LIBRARY_NAMES: &[&str] = &["libphidget22.so.0", "libphidget22.so"];
/// The names tried, in order, when no `library` is given: the framework's library where the
/// vendor's installer puts it, then a file name the dynamic loader searches its path for.
#[cfg(target_os = "macos")]
pub const DEFAULT_LIBRARY_NAMES: &[&str] = &[
    "/Library/Frameworks/Phidget22.framework/Phidget22",
    "libphidget22.dylib",
];
/// The name tried when no `library` is given: the file name the dynamic loader searches for.
#[cfg(windows)]
pub const DEFAULT_LIBRARY_NAMES: &[&str] = &["phidget22.dll"];
/// The names tried, in order, when no `library` is given: the file names the dynamic loader
/// searches its path for.
#[cfg(not(any(target_os = "linux", target_os = "macos", windows)))]
pub const DEFAULT_LIBRARY_NAMES: &[&str] = &["libphidget22.so.0", "libphidget22.so"];

/// The `[sensors.driver]` table of a PhidgetSpatial magnetometer.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Phidget {
    /// The device's serial number; none: the first matching device.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serial_number: Option<i32>,
    /// The magnetometer channel of the device (the 1044 has one: 0).
    #[serde(default)]
    pub channel: i32,
    /// The VINT hub port, for a magnetometer on a hub (MOT0109/MOT0110); none: any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hub_port: Option<i32>,
    /// Time between readings, a whole number of milliseconds; checked against the device.
    #[serde(default = "default_data_interval")]
    pub data_interval: Time,
    /// Calls `PhidgetMagnetometer_resetCorrectionParameters` after attaching: the readings are
    /// then uncorrected by the device (not saved to it).
    #[serde(default)]
    pub reset_correction: bool,
    /// The phidget22 library: a file name the loader searches for, or a path (relative paths
    /// resolve against the rig file's folder); none: [`DEFAULT_LIBRARY_NAMES`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub library: Option<String>,
    /// How long `open` waits for the device to attach.
    #[serde(default = "default_attach_timeout")]
    pub attach_timeout: Time,
}

fn default_data_interval() -> Time {
    Time::new(0.008)
}

fn default_attach_timeout() -> Time {
    Time::new(5.0)
}

impl Default for Phidget {
    fn default() -> Self {
        Phidget {
            serial_number: None,
            channel: 0,
            hub_port: None,
            data_interval: default_data_interval(),
            reset_correction: false,
            library: None,
            attach_timeout: default_attach_timeout(),
        }
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Sensor,
    name: "phidget",
    summary: "PhidgetSpatial Precision 3/3/3 (1044) magnetometer through the vendor's phidget22 library, loaded at run time",
    keys: &[
        KeyInfo { name: "serial_number", kind: "integer", default: "any device", doc: "the device's serial number" },
        KeyInfo { name: "channel", kind: "integer", default: "0", doc: "magnetometer channel of the device" },
        KeyInfo { name: "hub_port", kind: "integer", default: "any", doc: "VINT hub port (MOT0109/MOT0110 on a hub)" },
        KeyInfo { name: "data_interval", kind: "time", default: "8 ms", doc: "time between readings, whole ms, within the device's limits (8 ms = 125 Hz)" },
        KeyInfo { name: "reset_correction", kind: "bool", default: "false", doc: "reset the device's own correction parameters after attaching" },
        KeyInfo { name: "library", kind: "path", default: "libphidget22.so.0, libphidget22.so", doc: "the phidget22 library, searched for or a path (relative to the rig file)" },
        KeyInfo { name: "attach_timeout", kind: "time", default: "5 s", doc: "how long opening waits for the device" },
    ],
    example: "",
}

/// Whole milliseconds of a time, if it is one.
fn whole_ms(t: &Time) -> Option<u32> {
    let ms = t.si * 1e3;
    let rounded = ms.round();
    ((ms - rounded).abs() <= 1e-6 && rounded >= 1.0 && rounded <= u32::MAX as f64)
        .then_some(rounded as u32)
}

impl Phidget {
    /// The library names to try; a relative path resolves against `base_dir` (the rig file's folder).
    fn library_candidates(&self, base_dir: &Path) -> Vec<String> {
        match &self.library {
            None => DEFAULT_LIBRARY_NAMES
                .iter()
                .map(|s| s.to_string())
                .collect(),
            Some(name) => {
                let path = Path::new(name);
                // A bare file name goes to the loader's search; a relative path is the rig's.
                if path.is_relative() && path.components().count() > 1 {
                    vec![base_dir.join(path).to_string_lossy().into_owned()]
                } else {
                    vec![name.clone()]
                }
            }
        }
    }

    fn missing_library(&self, sensor_id: &str, tried: &[(String, String)]) -> DriverError {
        let attempts: Vec<String> = tried
            .iter()
            .map(|(name, why)| format!("`{name}` ({why})"))
            .collect();
        let install = "install libphidget22 from Phidgets (phidgets.com): on Debian or Ubuntu, \
                       add the vendor's apt repository as \
                       https://www.phidgets.com/docs/OS_-_Linux describes and `apt-get install \
                       libphidget22`, or build libphidget22 from the vendor's source release";
        let how = match &self.library {
            Some(given) => format!(
                "{install}; then correct the `library` key of this sensor's driver (now \
                 {given:?}): it must be libphidget22 itself, a file name the loader finds \
                 (\"libphidget22.so.0\") or a path (relative paths are the rig file's), or \
                 leave it out to search the loader's path"
            ),
            None => format!(
                "{install}; if it is installed where the loader does not look, give its path \
                 with the `library` key of this sensor's driver, e.g. driver = {{ type = \
                 \"phidget\", library = \"/opt/phidgets/lib/libphidget22.so.0\" }}"
            ),
        };
        DriverError::new(format!(
            "sensor `{sensor_id}`: the phidget driver needs the vendor's phidget22 C library, \
             which could not be loaded: tried {}. To fix: {how}",
            attempts.join(", ")
        ))
    }
}

/// The message for a phidget22 library that was found but needs a library the loader could not
/// find (`loader_message` is the loader's own words).
fn dependency_missing(
    sensor_id: &str,
    library: &str,
    dependency: &str,
    loader_message: &str,
) -> String {
    // libphidget22 talks to USB devices through libusb-1.0 (its only dependency beyond libc).
    let fix = if dependency.starts_with("libusb-1.0") {
        "install libusb-1.0: on Debian or Ubuntu `apt-get install libusb-1.0-0`, on Fedora \
         `dnf install libusb1`"
            .to_string()
    } else {
        format!(
            "install the package that provides `{dependency}` (on Debian `apt-file search \
             {dependency}` names it)"
        )
    };
    format!(
        "sensor `{sensor_id}`: the phidget22 library `{library}` was found but cannot be loaded: \
         it needs `{dependency}`, which the dynamic loader could not find ({loader_message}). To \
         fix: {fix}"
    )
}

#[typetag::serde(name = "phidget")]
impl Sensor for Phidget {
    fn validate(&self) -> Result<(), Invalid> {
        if let Some(n) = self.serial_number {
            if n <= 0 {
                return Err(Invalid::new(
                    "serial_number",
                    n,
                    "must be a device's serial number (positive); leave it out for any device",
                ));
            }
        }
        if self.channel < 0 {
            return Err(Invalid::new("channel", self.channel, "must be 0 or more"));
        }
        if let Some(p) = self.hub_port {
            if p < 0 {
                return Err(Invalid::new("hub_port", p, "must be 0 or more"));
            }
        }
        if whole_ms(&self.data_interval).is_none() {
            return Err(Invalid::new(
                "data_interval",
                format!("{} s", self.data_interval.si),
                "must be a whole number of milliseconds, at least 1 ms (phidget22 takes ms)",
            ));
        }
        let timeout_ms = self.attach_timeout.si * 1e3;
        if !(timeout_ms >= 1.0 && timeout_ms <= u32::MAX as f64) {
            return Err(Invalid::new(
                "attach_timeout",
                format!("{} s", self.attach_timeout.si),
                "must be at least 1 ms (0 would wait forever)",
            ));
        }
        if self.library.as_deref().is_some_and(|l| l.trim().is_empty()) {
            return Err(Invalid::new(
                "library",
                "\"\"",
                "must name the library or be left out",
            ));
        }
        Ok(())
    }

    fn open(&self, cx: &OpenContext) -> Result<Box<dyn SampleSource>, DriverError> {
        self.validate().map_err(|e| {
            DriverError::new(format!("{}: {} (value: {})", e.key, e.message, e.value))
        })?;
        let sensor_id = cx.id.to_string();
        let mut tried = Vec::new();
        let mut api = None;
        for name in self.library_candidates(cx.base_dir) {
            match ffi::load(&name) {
                Ok(found) => {
                    api = Some((name, found));
                    break;
                }
                Err(ffi::LoadError::Open(why)) => {
                    // Found, but something it needs is not: that, not the search, is the fault.
                    if let Some(dependency) = ffi::missing_dependency(&name, &why) {
                        return Err(DriverError::new(dependency_missing(
                            &sensor_id, &name, dependency, &why,
                        )));
                    }
                    tried.push((name, why))
                }
                Err(ffi::LoadError::Symbol { symbol, message }) => {
                    return Err(DriverError::new(format!(
                        "sensor `{sensor_id}`: `{name}` loaded but is not a usable phidget22 \
                         library: it has no `{symbol}` ({message}). Point the `library` key at \
                         libphidget22 from phidgets.com (a 2019 or later release)"
                    )))
                }
            }
        }
        let (library, api) = api.ok_or_else(|| self.missing_library(&sensor_id, &tried))?;
        let selection = source::Selection {
            library: format!("{} from `{library}`", api.library_version()),
            sensor_id,
            serial_number: self.serial_number,
            channel: self.channel,
            hub_port: self.hub_port,
        };
        let mut source = PhidgetSource::create(api, selection)?;
        let timeout_ms = (self.attach_timeout.si * 1e3).round() as u32;
        let interval_ms = whole_ms(&self.data_interval).unwrap_or(8);
        source.open(timeout_ms, interval_ms, self.reset_correction)?;
        Ok(Box::new(source))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_convert_exactly() {
        let b = gauss_to_tesla([1.0, -0.5, 5.5]);
        assert_eq!(b, nalgebra::Vector3::new(1e-4, -0.5e-4, 5.5e-4));
        assert_eq!(timestamp_ms_to_ns(0.0), Some(0));
        assert_eq!(timestamp_ms_to_ns(8.25), Some(8_250_000));
        assert_eq!(timestamp_ms_to_ns(123_456_789.5), Some(123_456_789_500_000));
        assert_eq!(timestamp_ms_to_ns(-1.0), None);
        assert_eq!(timestamp_ms_to_ns(f64::NAN), None);
        assert_eq!(timestamp_ms_to_ns(f64::INFINITY), None);
    }

    #[test]
    fn whole_milliseconds_only() {
        assert_eq!(whole_ms(&Time::new(0.008)), Some(8));
        assert_eq!(whole_ms(&Time::new(1.0)), Some(1000));
        assert_eq!(whole_ms(&Time::new(0.0085)), None);
        assert_eq!(whole_ms(&Time::new(0.0)), None);
        assert_eq!(whole_ms(&Time::new(-0.008)), None);
    }

    #[test]
    fn a_missing_libusb_is_named_with_its_package() {
        // dlopen's words when libphidget22 from the phidget22 wheel is loaded where libusb-1.0
        // is not installed (seen on Debian 12, glibc 2.36, before `apt-get install libusb-1.0-0`).
        let path = "/repo/.venv/lib/python3.11/site-packages/Phidget22/.libs/libphidget22.so";
        let loader = "libusb-1.0.so.0: cannot open shared object file: No such file or directory";
        let dependency = ffi::missing_dependency(path, loader);
        assert_eq!(dependency, Some("libusb-1.0.so.0"));
        let message = dependency_missing("mag", path, "libusb-1.0.so.0", loader);
        for part in [
            "sensor `mag`",
            path,
            "was found but cannot be loaded",
            "needs `libusb-1.0.so.0`",
            loader,
            "apt-get install libusb-1.0-0",
        ] {
            assert!(message.contains(part), "{part:?} missing from: {message}");
        }
        // The library itself missing is not a missing dependency, by path or by name.
        let absent = format!("{path}: cannot open shared object file: No such file or directory");
        assert_eq!(ffi::missing_dependency(path, &absent), None);
        let by_name =
            "libphidget22.so.0: cannot open shared object file: No such file or directory";
        assert_eq!(ffi::missing_dependency("libphidget22.so.0", by_name), None);
        // Another failure (wrong architecture) names no dependency.
        let elf = format!("{path}: wrong ELF class: ELFCLASS32");
        assert_eq!(ffi::missing_dependency(path, &elf), None);
        // Another dependency: named, with no libusb advice.
        let other = dependency_missing("mag", path, "libfoo.so.1", "libfoo.so.1: cannot open");
        assert!(other.contains("provides `libfoo.so.1`"), "{other}");
        assert!(!other.contains("libusb"), "{other}");
    }

    #[test]
    fn names_of_codes() {
        assert_eq!(ffi::return_code_name(0x3), "EPHIDGET_TIMEOUT");
        assert_eq!(ffi::error_event_name(0x1009), "EEPHIDGET_SATURATION");
    }
}
