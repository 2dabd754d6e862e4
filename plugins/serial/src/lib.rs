//! A serial magnetometer: a board (a microcontroller with a magnetometer, say) that prints one
//! reading per line, `t,bx,by,bz` or `bx by bz`, on a serial port.
//!
//! ```toml
//! [[sensors]]
//! id = "board"
//! position = [0, 0, 0]
//! driver = { type = "serial", port = "/dev/ttyACM0", fields = "t,bx,by,bz", unit = "uT", range = "4900 uT" }
//! ```
//!
//! What the driver does with the stream (see [`Serial`] for every key):
//! - Lines end at LF, CR, CRLF or LFCR; a line may arrive in any number of reads.
//! - A line is split at `separator` into exactly as many fields as `fields` names; each is a
//!   number in `unit` (the field) or `time_unit` (the device time `t`), converted to tesla and
//!   nanoseconds.
//! - A line that cannot be used is dropped, reported as a `DriverEvent::Dropped` whose reason
//!   starts with its [`DropReason`] (`"not a number: line 12: by = \"x\": \"12,1,x,3\""`; lines
//!   are numbered from the start of the source), and counted by that reason in [`Stats::dropped`]
//!   (live through [`SerialSource::stats`]).
//! - The bytes before the first line end after each (re)connect are dropped as a partial line:
//!   the device may have been half-way through a line when the port opened, and a cut line can
//!   still parse (`12345,-200.1,33.2` cut to `45,-200.1,33.2`). A board that starts with a line
//!   end loses nothing. An unfinished line at a disconnect is dropped as a partial line too.
//! - Timestamps (`Reading::t_ns`): with a `t` column, the first timed line after a connect gets
//!   its arrival time on the host clock, Unix-epoch ns ([`magtrack_core::clock::host_ns`]) and later lines that
//!   time plus the device time elapsed since ([`magtrack_core::device_clock::DeviceClock`]: re-anchored when device time goes
//!   backwards, never decreasing, drift not corrected); without one, each line gets its arrival
//!   time (when the read that completed it returned).
//! - When the port goes away (hang-up, read error, end of file) the driver reports
//!   `DriverEvent::Disconnected`, then tries to reopen the same path after `reconnect.initial`,
//!   doubling the wait after each failure up to `reconnect.max`, and reports
//!   `DriverEvent::Connected` when it is back. A udev symlink (`/dev/serial/by-id/...`) is the
//!   path to give: it follows the board to whatever ttyACMn it gets after replugging.
//! - The first open happens in [`Sensor::open`] (a wrong path or a missing permission is an error
//!   there, with a hint); the port is opened exclusively (a second driver on it is refused).
//! - Reads block (with a [`READ_TIMEOUT`] to notice a dropped source); nothing polls in a loop.
//!   Dropping the source stops its thread and closes the port.

#![warn(missing_docs)]

mod format;
mod source;

pub use format::{
    stamp, DropReason, Field, LineFormat, LineSplitter, Parsed, Piece, Rejected, Separator,
    MAX_LINE,
};
pub use source::{SerialSource, Stats, StatsHandle, QUEUE_CAPACITY, READ_TIMEOUT};

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::units::{parse_quantity, Dimension, Time};
use magtrack_core::{DriverError, Invalid, OpenContext, SampleSource, Sensor};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// The `serial` sensor driver's options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Serial {
    /// The serial device, e.g. `/dev/ttyACM0` or `/dev/serial/by-id/usb-...`; a relative path is
    /// relative to the rig file's folder.
    pub port: PathBuf,
    /// Baud rate (ignored by USB CDC boards, which run at USB speed).
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// The columns of a line, in order, separated by commas or spaces: `bx`, `by`, `bz` once each,
    /// `t` (device time) at most once, `_` for a column to skip.
    #[serde(default = "default_fields")]
    pub fields: String,
    /// Between the columns of a line; default: commas when the line has one, else whitespace. A
    /// separator of only spaces or tabs means any run of whitespace.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub separator: Option<String>,
    /// The unit of the field columns, required: `mG`, `G`, `uT`, `nT`, `mT`, `T`; or the size of
    /// one count for a board that prints raw counts, e.g. `"0.15 uT"`.
    pub unit: String,
    /// The unit of the `t` column: `ms` (default), `us`, `ns`, `s`, or a tick, e.g. `"10 us"`.
    #[serde(default = "default_time_unit")]
    pub time_unit: String,
    /// Largest believable |component|: a reading with one beyond it is dropped as out of range
    /// (a saturated sensor, a unit mix-up). Default: no limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<magtrack_core::units::FluxDensity>,
    /// The wait before reopening a lost port.
    #[serde(default)]
    pub reconnect: Reconnect,
}

/// Exponential backoff between attempts to reopen a lost port.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reconnect {
    /// The first wait (default 100 ms); it doubles after each failed attempt...
    #[serde(default = "default_initial")]
    pub initial: Time,
    /// ...up to this (default 5 s).
    #[serde(default = "default_max")]
    pub max: Time,
}

impl Default for Reconnect {
    fn default() -> Self {
        Reconnect {
            initial: default_initial(),
            max: default_max(),
        }
    }
}

fn default_baud() -> u32 {
    115_200
}
fn default_fields() -> String {
    "bx,by,bz".into()
}
fn default_time_unit() -> String {
    "ms".into()
}
fn default_initial() -> Time {
    Time::new(0.1)
}
fn default_max() -> Time {
    Time::new(5.0)
}

magtrack_core::register_plugin! {
    kind: PluginKind::Sensor,
    name: "serial",
    summary: "line-oriented serial magnetometer (a board printing `t,bx,by,bz` or `bx by bz`): drops and counts bad lines, reconnects with backoff",
    keys: &[
        KeyInfo { name: "port", kind: "path", default: "required", doc: "serial device, e.g. /dev/ttyACM0 or /dev/serial/by-id/...; relative to the rig file" },
        KeyInfo { name: "baud", kind: "integer", default: "115200", doc: "baud rate" },
        KeyInfo { name: "fields", kind: "string", default: "\"bx,by,bz\"", doc: "columns in order: bx, by, bz once each, t (device time) optional, _ to skip a column" },
        KeyInfo { name: "separator", kind: "string", default: "comma or whitespace", doc: "between columns; only spaces/tabs means any run of whitespace" },
        KeyInfo { name: "unit", kind: "flux density unit", default: "required", doc: "unit of the field columns: mG, G, uT, nT, mT, T, or one count, e.g. \"0.15 uT\"" },
        KeyInfo { name: "time_unit", kind: "time unit", default: "\"ms\"", doc: "unit of the t column: ms, us, ns, s, or a tick, e.g. \"10 us\"" },
        KeyInfo { name: "range", kind: "flux density", default: "none", doc: "readings with a component beyond it are dropped as out of range" },
        KeyInfo { name: "reconnect.initial", kind: "time", default: "\"100 ms\"", doc: "first wait before reopening a lost port; doubles after each failure" },
        KeyInfo { name: "reconnect.max", kind: "time", default: "\"5 s\"", doc: "longest wait between reopen attempts" },
    ],
    example: "",
}

impl Serial {
    /// Options with every default, for `port` and `unit`.
    pub fn new(port: impl Into<PathBuf>, unit: impl Into<String>) -> Self {
        Serial {
            port: port.into(),
            baud: default_baud(),
            fields: default_fields(),
            separator: None,
            unit: unit.into(),
            time_unit: default_time_unit(),
            range: None,
            reconnect: Reconnect::default(),
        }
    }

    /// The checked line format these options describe; the error names the key and the value.
    pub fn line_format(&self) -> Result<LineFormat, Invalid> {
        let fields = parse_fields(&self.fields)?;
        let separator = match &self.separator {
            None => Separator::CommaOrWhitespace,
            Some(text) => parse_separator(text)?,
        };
        let tesla_per_unit = parse_unit(&self.unit, Dimension::FluxDensity)
            .map_err(|message| Invalid::new("unit", format!("{:?}", self.unit), message))?;
        let seconds_per_tick = parse_unit(&self.time_unit, Dimension::Time).map_err(|message| {
            Invalid::new("time_unit", format!("{:?}", self.time_unit), message)
        })?;
        let range = match self.range {
            None => None,
            Some(range) if range.si > 0.0 => Some(range.si),
            Some(range) => {
                return Err(Invalid::new(
                    "range",
                    format!("{:e} T", range.si),
                    "must be positive",
                ))
            }
        };
        Ok(LineFormat {
            fields,
            separator,
            tesla_per_unit,
            unit: self.unit.trim().to_string(),
            seconds_per_tick,
            range,
        })
    }

    fn check_port_options(&self) -> Result<(), Invalid> {
        if self.port.as_os_str().is_empty() {
            return Err(Invalid::new(
                "port",
                "\"\"",
                "the serial device path is required",
            ));
        }
        if self.port.to_str().is_none() {
            return Err(Invalid::new(
                "port",
                self.port.display(),
                "the path must be UTF-8",
            ));
        }
        if self.baud == 0 {
            return Err(Invalid::new("baud", 0, "must be positive"));
        }
        let (initial, max) = (self.reconnect.initial.si, self.reconnect.max.si);
        if !(initial > 0.0 && initial <= 3600.0) {
            return Err(Invalid::new(
                "reconnect.initial",
                format!("{initial} s"),
                "must be positive and at most an hour",
            ));
        }
        if !(max >= initial && max <= 3600.0) {
            return Err(Invalid::new(
                "reconnect.max",
                format!("{max} s"),
                format!("must be at least reconnect.initial ({initial} s) and at most an hour"),
            ));
        }
        Ok(())
    }

    /// Opens the port (relative paths against `base_dir`) and starts the reader thread: the
    /// concrete form of [`Sensor::open`], which also gives the [`StatsHandle`].
    pub fn start(&self, base_dir: &Path) -> Result<SerialSource, DriverError> {
        self.validate().map_err(|e| {
            DriverError::new(format!("{}: {} (value: {})", e.key, e.message, e.value))
        })?;
        let format = self.line_format().map_err(|e| {
            DriverError::new(format!("{}: {} (value: {})", e.key, e.message, e.value))
        })?;
        let settings = source::PortSettings {
            path: base_dir.join(&self.port),
            baud: self.baud,
            initial_backoff: Duration::from_secs_f64(self.reconnect.initial.si),
            max_backoff: Duration::from_secs_f64(self.reconnect.max.si),
        };
        SerialSource::start(settings, format)
    }
}

#[typetag::serde(name = "serial")]
impl Sensor for Serial {
    fn open(&self, cx: &OpenContext) -> Result<Box<dyn SampleSource>, DriverError> {
        let source = self
            .start(cx.base_dir)
            .map_err(|e| DriverError::new(format!("sensor {:?} (serial): {}", cx.id, e.message)))?;
        Ok(Box::new(source))
    }

    fn validate(&self) -> Result<(), Invalid> {
        self.check_port_options()?;
        self.line_format().map(|_| ())
    }
}

fn parse_fields(text: &str) -> Result<Vec<Field>, Invalid> {
    let value = || format!("{text:?}");
    let mut fields = Vec::new();
    for name in text
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|n| !n.is_empty())
    {
        let field = Field::from_name(name).ok_or_else(|| {
            Invalid::new(
                "fields",
                value(),
                format!("unknown field {name:?}; the fields are {}", Field::NAMES),
            )
        })?;
        if field != Field::Skip && fields.contains(&field) {
            return Err(Invalid::new(
                "fields",
                value(),
                format!("field {name:?} appears twice"),
            ));
        }
        fields.push(field);
    }
    for needed in [Field::Bx, Field::By, Field::Bz] {
        if !fields.contains(&needed) {
            return Err(Invalid::new(
                "fields",
                value(),
                format!(
                    "field {:?} is missing; bx, by and bz are required, t is optional",
                    needed.name()
                ),
            ));
        }
    }
    Ok(fields)
}

fn parse_separator(text: &str) -> Result<Separator, Invalid> {
    let invalid = |message: &str| Invalid::new("separator", format!("{text:?}"), message);
    if text.is_empty() {
        return Err(invalid(
            "must not be empty (leave it out for comma or whitespace)",
        ));
    }
    if text.contains(['\r', '\n']) {
        return Err(invalid("must not contain a line end"));
    }
    if text
        .chars()
        .any(|c| c.is_ascii_digit() || matches!(c, '.' | '+' | '-' | 'e' | 'E'))
    {
        return Err(invalid("would split numbers (digits, '.', '+', '-', 'e')"));
    }
    if text.chars().all(char::is_whitespace) {
        Ok(Separator::Whitespace)
    } else {
        Ok(Separator::Text(text.to_string()))
    }
}

/// A unit ("mG") or the size of one count ("0.15 uT") as the SI value of one, positive. A bare
/// number is refused: the unit is never assumed.
fn parse_unit(text: &str, dimension: Dimension) -> Result<f64, String> {
    let trimmed = text.trim();
    let expected = || {
        format!(
            "expected a {} unit: {}",
            dimension.name(),
            dimension.units()
        )
    };
    if trimmed.is_empty() || trimmed.parse::<f64>().is_ok() {
        return Err(format!(
            "a unit is required, not a bare number; {}",
            expected()
        ));
    }
    let starts_with_number = trimmed
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_digit() || matches!(c, '.' | '+' | '-'));
    let quantity = if starts_with_number {
        trimmed.to_string()
    } else {
        format!("1 {trimmed}")
    };
    let si = parse_quantity(&quantity, dimension).map_err(|e| match e {
        magtrack_core::units::UnitError::Malformed { .. } => expected(),
        other => other.to_string(),
    })?;
    if si <= 0.0 {
        return Err(format!("must be positive; {}", expected()));
    }
    Ok(si)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Serial {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn defaults() {
        let s = parse("port = \"/dev/ttyACM0\"\nunit = \"uT\"");
        assert_eq!(s, Serial::new("/dev/ttyACM0", "uT"));
        assert_eq!(s.baud, 115_200);
        assert_eq!(s.reconnect.initial.si, 0.1);
        assert_eq!(s.reconnect.max.si, 5.0);
        s.validate().unwrap();
        let f = s.line_format().unwrap();
        assert_eq!(f.fields, [Field::Bx, Field::By, Field::Bz]);
        assert_eq!(f.separator, Separator::CommaOrWhitespace);
        assert_eq!(f.tesla_per_unit, 1e-6);
        assert_eq!(f.seconds_per_tick, 1e-3);
        assert_eq!(f.range, None);
    }

    #[test]
    fn every_key() {
        let s = parse(
            r#"
            port = "dev/board"
            baud = 9600
            fields = "t bx _ by bz"
            separator = ";"
            unit = "0.15 uT"
            time_unit = "us"
            range = "30 G"
            reconnect = { initial = "20 ms", max = "1 s" }
            "#,
        );
        s.validate().unwrap();
        let f = s.line_format().unwrap();
        assert_eq!(
            f.fields,
            [Field::T, Field::Bx, Field::Skip, Field::By, Field::Bz]
        );
        assert_eq!(f.separator, Separator::Text(";".into()));
        assert!((f.tesla_per_unit - 0.15e-6).abs() < 1e-20);
        assert_eq!(f.seconds_per_tick, 1e-6);
        assert!((f.range.unwrap() - 3e-3).abs() < 1e-15);
        assert_eq!(s.reconnect.initial.si, 0.02);
        for (unit, si) in [
            ("mG", 1e-7),
            ("G", 1e-4),
            ("T", 1.0),
            ("nT", 1e-9),
            ("uT", 1e-6),
        ] {
            let f = Serial::new("p", unit).line_format().unwrap();
            assert_eq!(f.tesla_per_unit, si, "{unit}");
        }
        let mut s = Serial::new("p", "mG");
        s.separator = Some("  ".into());
        assert_eq!(s.line_format().unwrap().separator, Separator::Whitespace);
    }

    fn invalid(edit: impl FnOnce(&mut Serial)) -> Invalid {
        let mut s = Serial::new("/dev/ttyACM0", "mG");
        edit(&mut s);
        s.validate().unwrap_err()
    }

    #[test]
    fn validate_names_the_key_and_value() {
        let e = invalid(|s| s.fields = "t,bx,by,bq".into());
        assert_eq!(e.key, "fields");
        assert!(e.message.contains("unknown field \"bq\""), "{e:?}");
        let e = invalid(|s| s.fields = "bx,by,bx,bz".into());
        assert!(e.message.contains("\"bx\" appears twice"), "{e:?}");
        let e = invalid(|s| s.fields = "t,bx,by".into());
        assert!(e.message.contains("\"bz\" is missing"), "{e:?}");
        assert!(Serial {
            fields: "bx,by,bz".into(),
            ..Serial::new("p", "G")
        }
        .validate()
        .is_ok());
        let e = invalid(|s| s.unit = "cm".into());
        assert_eq!((e.key.as_str(), e.value.as_str()), ("unit", "\"cm\""));
        assert!(e.message.contains("is a length"), "{e:?}");
        let e = invalid(|s| s.unit = "furlong".into());
        assert!(e.message.contains("unknown unit"), "{e:?}");
        let e = invalid(|s| s.unit = "1e-7".into());
        assert!(e.message.contains("bare number"), "{e:?}");
        let e = invalid(|s| s.unit = "".into());
        assert_eq!(e.key, "unit");
        let e = invalid(|s| s.unit = "-1 mG".into());
        assert!(e.message.contains("positive"), "{e:?}");
        let e = invalid(|s| s.time_unit = "mG".into());
        assert_eq!(e.key, "time_unit");
        let e = invalid(|s| s.range = Some(magtrack_core::units::FluxDensity::new(-1.0)));
        assert_eq!(e.key, "range");
        let e = invalid(|s| s.baud = 0);
        assert_eq!(e.key, "baud");
        let e = invalid(|s| s.port = PathBuf::new());
        assert_eq!(e.key, "port");
        let e = invalid(|s| s.separator = Some(".".into()));
        assert_eq!(e.key, "separator");
        let e = invalid(|s| s.separator = Some(String::new()));
        assert_eq!(e.key, "separator");
        let e = invalid(|s| s.reconnect.initial = Time::new(0.0));
        assert_eq!(e.key, "reconnect.initial");
        let e = invalid(|s| s.reconnect.max = Time::new(0.05));
        assert_eq!(e.key, "reconnect.max");
    }

    #[test]
    fn schema_errors() {
        let err = |text: &str| toml::from_str::<Serial>(text).unwrap_err().to_string();
        assert!(err("port = \"p\"").contains("missing field `unit`"));
        assert!(err("port = \"p\"\nunit = \"mG\"\nbaudrate = 9600").contains("unknown field"));
        assert!(err("port = \"p\"\nunit = \"mG\"\nrange = \"3 cm\"").contains("is a length"));
        assert!(err(
            "port = \"p\"\nunit = \"mG\"\nreconnect = { initial = \"1 s\", maximum = \"2 s\" }"
        )
        .contains("unknown field"));
        assert!(
            err("port = \"p\"\nunit = \"mG\"\nreconnect = { initial = \"1 m\" }")
                .contains("is a length")
        );
    }
}
