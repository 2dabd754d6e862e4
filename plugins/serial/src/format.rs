//! The line protocol, with no port: splitting a byte stream into lines, parsing one line into a
//! field in tesla (and a device time), and turning device times into nanosecond timestamps. The
//! reader thread in [`crate::source`] drives these; they are public so recorded output of a board
//! can be parsed the same way.

use magtrack_core::device_clock::DeviceClock;
use nalgebra::Vector3;
use std::fmt;

/// Why a line was dropped. [`DropReason::as_str`] is the key of the drop counts and the start of
/// every [`magtrack_core::DriverEvent::Dropped`] reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum DropReason {
    /// Nothing but whitespace between two line ends.
    EmptyLine,
    /// Bytes that are not UTF-8 (a wrong baud rate looks like this).
    NotText,
    /// More than [`MAX_LINE`] bytes without a line end; the rest up to the next line end is skipped.
    LineTooLong,
    /// A line cut by a connect (the first bytes after opening the port) or a disconnect.
    PartialLine,
    /// Not as many fields as `fields` names.
    WrongFieldCount,
    /// A field that does not parse as a number.
    NotANumber,
    /// NaN or infinity.
    NotFinite,
    /// A component beyond `range`.
    OutOfRange,
}

impl DropReason {
    /// Every reason, in the order the drop counts list them.
    pub const ALL: [DropReason; 8] = [
        DropReason::EmptyLine,
        DropReason::NotText,
        DropReason::LineTooLong,
        DropReason::PartialLine,
        DropReason::WrongFieldCount,
        DropReason::NotANumber,
        DropReason::NotFinite,
        DropReason::OutOfRange,
    ];

    /// The reason's name: the key of its drop count and the start of its message.
    pub fn as_str(self) -> &'static str {
        match self {
            DropReason::EmptyLine => "empty line",
            DropReason::NotText => "not UTF-8 text",
            DropReason::LineTooLong => "line too long",
            DropReason::PartialLine => "partial line",
            DropReason::WrongFieldCount => "wrong field count",
            DropReason::NotANumber => "not a number",
            DropReason::NotFinite => "not finite",
            DropReason::OutOfRange => "out of range",
        }
    }
}

impl fmt::Display for DropReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A dropped line: the reason and a detail for the message (which field, the value, the line).
#[derive(Debug, Clone, PartialEq)]
pub struct Rejected {
    /// Why the line was dropped.
    pub reason: DropReason,
    /// What was wrong, for a person: the field, its value, the line quoted.
    pub detail: String,
}

impl Rejected {
    fn new(reason: DropReason, detail: impl Into<String>) -> Self {
        Rejected {
            reason,
            detail: detail.into(),
        }
    }
}

/// One column of a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// Device time, in `time_unit`.
    T,
    /// The field's x component, in `unit`, sensor frame.
    Bx,
    /// The field's y component, in `unit`, sensor frame.
    By,
    /// The field's z component, in `unit`, sensor frame.
    Bz,
    /// A column that is read past (`_`): a temperature, a counter.
    Skip,
}

impl Field {
    /// The names `fields` accepts, for messages.
    pub const NAMES: &'static str = "t, bx, by, bz, _ (a column to skip)";

    /// The column `name` stands for in `fields` (`t`, `bx`, `by`, `bz`, `_`).
    pub fn from_name(name: &str) -> Option<Field> {
        match name {
            "t" => Some(Field::T),
            "bx" => Some(Field::Bx),
            "by" => Some(Field::By),
            "bz" => Some(Field::Bz),
            "_" => Some(Field::Skip),
            _ => None,
        }
    }

    /// The column's name in `fields`.
    pub fn name(self) -> &'static str {
        match self {
            Field::T => "t",
            Field::Bx => "bx",
            Field::By => "by",
            Field::Bz => "bz",
            Field::Skip => "_",
        }
    }
}

/// How the fields of a line are separated.
#[derive(Debug, Clone, PartialEq)]
pub enum Separator {
    /// Commas when the line has one (spaces around them allowed), else runs of whitespace.
    CommaOrWhitespace,
    /// Runs of whitespace (a separator of only spaces or tabs).
    Whitespace,
    /// This exact text; whitespace around each field is ignored.
    Text(String),
}

impl Separator {
    fn split<'a>(&self, line: &'a str) -> Vec<&'a str> {
        match self {
            Separator::CommaOrWhitespace if line.contains(',') => {
                line.split(',').map(str::trim).collect()
            }
            Separator::CommaOrWhitespace | Separator::Whitespace => {
                line.split_whitespace().collect()
            }
            Separator::Text(text) => line.split(text.as_str()).map(str::trim).collect(),
        }
    }
}

/// The longest line kept, in bytes; longer ones are dropped as [`DropReason::LineTooLong`].
pub const MAX_LINE: usize = 1024;

/// A parsed line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Parsed {
    /// The `t` column as written, in the device's `time_unit`, when `fields` has one.
    pub device_time: Option<f64>,
    /// Flux density, T, sensor frame.
    pub field: Vector3<f64>,
}

/// A resolved line format: the columns, the separator and the units.
#[derive(Debug, Clone, PartialEq)]
pub struct LineFormat {
    /// The columns of a line, in order.
    pub fields: Vec<Field>,
    /// How the columns are separated.
    pub separator: Separator,
    /// Tesla per unit of the field columns (1e-7 for "mG").
    pub tesla_per_unit: f64,
    /// How the unit was written, for messages.
    pub unit: String,
    /// Seconds per unit of the `t` column (1e-3 for "ms").
    pub seconds_per_tick: f64,
    /// Largest accepted |component|, T.
    pub range: Option<f64>,
}

impl LineFormat {
    /// Parses one line (without its line end).
    pub fn parse(&self, line: &str) -> Result<Parsed, Rejected> {
        let line = line.trim();
        if line.is_empty() {
            return Err(Rejected::new(DropReason::EmptyLine, ""));
        }
        let parts = self.separator.split(line);
        if parts.len() != self.fields.len() {
            return Err(Rejected::new(
                DropReason::WrongFieldCount,
                format!(
                    "{} fields, expected {} ({}): {}",
                    parts.len(),
                    self.fields.len(),
                    self.field_names(),
                    quote(line)
                ),
            ));
        }
        let mut device_time = None;
        let mut raw = [0.0; 3];
        for (&field, part) in self.fields.iter().zip(&parts) {
            let slot = match field {
                Field::Skip => continue,
                Field::T => None,
                Field::Bx => Some(0),
                Field::By => Some(1),
                Field::Bz => Some(2),
            };
            let value: f64 = part.parse().map_err(|_| {
                Rejected::new(
                    DropReason::NotANumber,
                    format!("{} = {}: {}", field.name(), quote(part), quote(line)),
                )
            })?;
            if !value.is_finite() {
                return Err(Rejected::new(
                    DropReason::NotFinite,
                    format!("{} = {}: {}", field.name(), quote(part), quote(line)),
                ));
            }
            match slot {
                Some(axis) => raw[axis] = value,
                None => device_time = Some(value),
            }
        }
        let field = Vector3::from(raw) * self.tesla_per_unit;
        if let Some(range) = self.range {
            for (axis, name) in ["bx", "by", "bz"].iter().enumerate() {
                // The rig's rule (at the range is saturated), per axis to name the one.
                if magtrack_core::rig::saturated(Some(range), &Vector3::new(field[axis], 0.0, 0.0))
                {
                    return Err(Rejected::new(
                        DropReason::OutOfRange,
                        format!(
                            "{name} = {} {} is beyond the range {} {}: {}",
                            raw[axis],
                            self.unit,
                            tidy(range / self.tesla_per_unit),
                            self.unit,
                            quote(line)
                        ),
                    ));
                }
            }
        }
        Ok(Parsed { device_time, field })
    }

    /// The field names in order, as "t,bx,by,bz".
    pub fn field_names(&self) -> String {
        let names: Vec<&str> = self.fields.iter().map(|f| f.name()).collect();
        names.join(",")
    }

    /// Whether a line has a device time column (`t`).
    pub fn has_time(&self) -> bool {
        self.fields.contains(&Field::T)
    }
}

/// A number for a message, without the last-digit noise of a unit conversion.
fn tidy(value: f64) -> f64 {
    if !(value.is_finite() && value != 0.0) {
        return value;
    }
    let scale = 10f64.powi(9 - value.abs().log10().ceil() as i32);
    if scale.is_finite() && scale > 0.0 {
        (value * scale).round() / scale
    } else {
        value
    }
}

/// A line for a message: quoted, escaped, at most 80 characters.
pub(crate) fn quote(text: &str) -> String {
    const MAX: usize = 80;
    if text.chars().count() <= MAX {
        format!("{text:?}")
    } else {
        let head: String = text.chars().take(MAX).collect();
        format!("{head:?}...")
    }
}

/// What [`LineSplitter::push`] hands out.
#[derive(Debug, PartialEq)]
pub enum Piece<'a> {
    /// A complete line, without its line end.
    Line(&'a [u8]),
    /// The start of a line longer than [`MAX_LINE`]; the rest of it is skipped.
    TooLong(&'a [u8]),
    /// The bytes before the first line end after a connect: possibly the tail of a line.
    Partial(&'a [u8]),
}

/// Splits a byte stream into lines at LF, CR, CRLF or LFCR, across reads.
///
/// A CR directly followed by an LF (or an LF by a CR) is one line end; any other line end right
/// after a line end ends an empty line. A device that mixes lone CRs and lone LFs can therefore
/// have a blank line read as part of the previous line end.
#[derive(Debug)]
pub struct LineSplitter {
    buf: Vec<u8>,
    /// The line end byte just seen, whose CR/LF partner is swallowed.
    last_end: Option<u8>,
    /// Skipping the rest of a line that was too long.
    skipping: bool,
    /// The next line end ends the bytes that came right after a connect.
    resync: bool,
}

impl Default for LineSplitter {
    fn default() -> Self {
        LineSplitter::new()
    }
}

impl LineSplitter {
    /// A splitter as after a connect: the bytes before the first line end come out as
    /// [`Piece::Partial`].
    pub fn new() -> Self {
        LineSplitter {
            buf: Vec::with_capacity(MAX_LINE),
            last_end: None,
            skipping: false,
            resync: true,
        }
    }

    /// Starts over after a (re)connect: the bytes up to the first line end may be the tail of a
    /// line the device was sending while the port opened, so they are handed out as
    /// [`Piece::Partial`] (nothing when they are empty).
    pub fn connected(&mut self) {
        self.buf.clear();
        self.last_end = None;
        self.skipping = false;
        self.resync = true;
    }

    /// At a disconnect: the unfinished line, if any (not counting one already reported as too
    /// long).
    pub fn disconnected(&mut self) -> Option<Vec<u8>> {
        let rest = std::mem::take(&mut self.buf);
        let skipping = std::mem::replace(&mut self.skipping, false);
        self.last_end = None;
        (!rest.is_empty() && !skipping).then_some(rest)
    }

    /// Feeds bytes; `emit` gets every piece they complete.
    pub fn push(&mut self, data: &[u8], mut emit: impl FnMut(Piece<'_>)) {
        for &byte in data {
            if byte == b'\n' || byte == b'\r' {
                if let Some(previous) = self.last_end.take() {
                    if previous != byte {
                        continue; // the other half of CRLF or LFCR
                    }
                }
                self.last_end = Some(byte);
                if self.skipping {
                    self.skipping = false;
                } else if self.resync {
                    self.resync = false;
                    if !self.buf.is_empty() {
                        emit(Piece::Partial(&self.buf));
                    }
                } else {
                    emit(Piece::Line(&self.buf));
                }
                self.buf.clear();
            } else {
                self.last_end = None;
                if self.skipping {
                    continue;
                }
                if self.buf.len() >= MAX_LINE {
                    self.skipping = true;
                    self.resync = false;
                    emit(Piece::TooLong(&self.buf));
                    self.buf.clear();
                    continue;
                }
                self.buf.push(byte);
            }
        }
    }
}

/// The stamp of a line that arrived at host time `arrival_ns` carrying `device_time` ticks of
/// `seconds_per_tick` (or none: then the arrival time itself), on the driver's device clock.
pub fn stamp(
    clock: &mut DeviceClock,
    device_time: Option<f64>,
    seconds_per_tick: f64,
    arrival_ns: u64,
) -> u64 {
    match device_time {
        None => clock.stamp_arrival(arrival_ns),
        Some(ticks) => clock.stamp(ticks, arrival_ns, |elapsed| {
            (elapsed * seconds_per_tick * 1e9).round() as u64
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn format(fields: &[Field], unit: f64) -> LineFormat {
        LineFormat {
            fields: fields.to_vec(),
            separator: Separator::CommaOrWhitespace,
            tesla_per_unit: unit,
            unit: "u".into(),
            seconds_per_tick: 1e-3,
            range: None,
        }
    }

    const TXYZ: [Field; 4] = [Field::T, Field::Bx, Field::By, Field::Bz];
    const XYZ: [Field; 3] = [Field::Bx, Field::By, Field::Bz];

    #[test]
    fn parses_both_formats_and_separators() {
        let f = format(&TXYZ, 1e-7);
        let p = f.parse("12, 1.5,-2e1 ,3").unwrap();
        assert_eq!(p.device_time, Some(12.0));
        assert_eq!(p.field, Vector3::new(1.5, -2e1, 3.0) * 1e-7);
        let f = format(&XYZ, 1e-6);
        let p = f.parse("  1\t-2   3.25 ").unwrap();
        assert_eq!(p.device_time, None);
        assert_eq!(p.field, Vector3::new(1.0, -2.0, 3.25) * 1e-6);
        let mut f = format(&[Field::Bz, Field::Skip, Field::Bx, Field::By], 1.0);
        f.separator = Separator::Text(";".into());
        let p = f.parse("3; 99 ;1;2").unwrap();
        assert_eq!(p.field, Vector3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn rejects_with_reasons() {
        let mut f = format(&TXYZ, 1e-7);
        f.range = Some(1e-4);
        let reason = |line: &str| f.parse(line).unwrap_err().reason;
        assert_eq!(reason(""), DropReason::EmptyLine);
        assert_eq!(reason("  \t "), DropReason::EmptyLine);
        assert_eq!(reason("1,2,3"), DropReason::WrongFieldCount);
        assert_eq!(reason("1,2,3,4,5"), DropReason::WrongFieldCount);
        assert_eq!(reason("1,,3,4"), DropReason::NotANumber);
        assert_eq!(reason("1,2,x,4"), DropReason::NotANumber);
        assert_eq!(reason("1,2,3 mG,4"), DropReason::NotANumber);
        assert_eq!(reason("1,NaN,3,4"), DropReason::NotFinite);
        assert_eq!(reason("1,2,-inf,4"), DropReason::NotFinite);
        assert_eq!(reason("inf,2,3,4"), DropReason::NotFinite);
        assert_eq!(reason("1,2,3,1000.5"), DropReason::OutOfRange);
        assert!(f.parse("1,2,3,-1000").is_ok());
        let detail = f.parse("1,2,x,4").unwrap_err().detail;
        assert!(detail.contains("by = \"x\""), "{detail}");
        let detail = f.parse("1,2,3,1000.5").unwrap_err().detail;
        assert!(detail.contains("bz = 1000.5 u"), "{detail}");
    }

    #[test]
    fn a_reading_at_the_range_is_out_of_range_as_the_tracker_says() {
        let mut f = format(&TXYZ, 1.0);
        f.range = Some(4.0);
        assert_eq!(
            f.parse("1,2,3,4").unwrap_err().reason,
            DropReason::OutOfRange
        );
        assert!(f.parse("1,2,3,3.999").is_ok());
    }

    fn split(splitter: &mut LineSplitter, data: &[u8]) -> Vec<String> {
        let mut out = vec![];
        splitter.push(data, |piece| {
            out.push(match piece {
                Piece::Line(l) => format!("L:{}", String::from_utf8_lossy(l)),
                Piece::TooLong(l) => format!("T:{}", l.len()),
                Piece::Partial(l) => format!("P:{}", String::from_utf8_lossy(l)),
            })
        });
        out
    }

    #[test]
    fn splits_at_every_line_end_across_reads() {
        let mut s = LineSplitter::new();
        assert_eq!(
            split(&mut s, b"ail\na\r\nb\rc\n\rd"),
            ["P:ail", "L:a", "L:b", "L:c"]
        );
        assert_eq!(split(&mut s, b"e\r"), ["L:de"]);
        // The LF completes the CR that ended the last read; then a line and an empty line.
        assert_eq!(split(&mut s, b"\nf\n\n"), ["L:f", "L:"]);
        assert_eq!(split(&mut s, b"x\r\r"), ["L:x", "L:"]);
        assert_eq!(split(&mut s, b"g"), Vec::<String>::new());
        assert_eq!(s.disconnected(), Some(b"g".to_vec()));
        s.connected();
        assert_eq!(split(&mut s, b"\nh\n"), ["L:h"]);
        let long = vec![b'1'; MAX_LINE + 10];
        assert_eq!(split(&mut s, &long), [format!("T:{MAX_LINE}")]);
        assert_eq!(split(&mut s, b"22\nok\n"), ["L:ok"]);
    }

    #[test]
    fn device_clock_anchors_and_never_goes_back() {
        let mut c = DeviceClock::new();
        assert_eq!(
            stamp(&mut c, Some(100.0), 1e-3, 5_000_000_000),
            5_000_000_000
        );
        assert_eq!(
            stamp(&mut c, Some(110.0), 1e-3, 5_900_000_000),
            5_010_000_000
        );
        assert_eq!(
            stamp(&mut c, Some(110.5), 1e-3, 5_000_000_001),
            5_010_500_000
        );
        // Backwards: re-anchored at arrival, but never before the last stamp.
        assert_eq!(stamp(&mut c, Some(3.0), 1e-3, 5_000_000_000), 5_010_500_000);
        assert_eq!(stamp(&mut c, Some(4.0), 1e-3, 0), 5_011_500_000);
        c.reset();
        assert_eq!(stamp(&mut c, Some(1e6), 1e-6, 7_000_000_000), 7_000_000_000);
        assert_eq!(stamp(&mut c, None, 1e-6, 7_500_000_000), 7_500_000_000);
    }
}
