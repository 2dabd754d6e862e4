//! Reading the CSV inputs: columns by name, every bad row counted with its line and reason, good
//! rows kept. A file that lacks a required column is refused as a whole.

use crate::error::InputError;
use std::collections::BTreeMap;
use std::path::Path;

/// Rows that could not be used, by reason, with the first few line numbers of each.
#[derive(Debug, Default)]
pub struct BadRows {
    /// Per reason, how many rows and the line numbers of the first five.
    pub by_reason: BTreeMap<String, (usize, Vec<u64>)>,
}

impl BadRows {
    /// Counts the row at `line` under `reason`.
    pub fn add(&mut self, reason: impl Into<String>, line: u64) {
        let entry = self.by_reason.entry(reason.into()).or_default();
        entry.0 += 1;
        if entry.1.len() < 5 {
            entry.1.push(line);
        }
    }

    /// The bad rows over every reason.
    pub fn total(&self) -> usize {
        self.by_reason.values().map(|(n, _)| n).sum()
    }

    /// One line per reason, e.g. "3 rows: bx is not finite (lines 4, 9, 12)".
    pub fn describe(&self, file: &Path) -> Vec<String> {
        self.by_reason
            .iter()
            .map(|(reason, (n, lines))| {
                let lines: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
                let more = if *n > lines.len() { ", ..." } else { "" };
                format!(
                    "{}: {n} bad row{}: {reason} (line{} {}{more})",
                    file.display(),
                    if *n == 1 { "" } else { "s" },
                    if *n == 1 { "" } else { "s" },
                    lines.join(", ")
                )
            })
            .collect()
    }
}

/// A CSV file opened with its required columns (and any optional ones it has) located.
pub struct Table {
    reader: csv::Reader<std::fs::File>,
    /// Per wanted column, its index in the file; None for an optional column the file lacks.
    columns: Vec<Option<usize>>,
    /// The header's number of fields: a row with more is damaged (two rows run together, a
    /// stray separator), not one whose extra fields may be ignored.
    width: usize,
}

impl Table {
    /// Opens `path` and finds `required` columns by header name (trimmed, case-sensitive).
    pub fn open(path: &Path, required: &[&str]) -> Result<Table, InputError> {
        Ok(Table::open_optional(path, required, &[])?.0)
    }

    /// As [`Table::open`], and after the required columns those of `optional` the header has:
    /// which it has is returned, and a row's field of one it lacks is empty.
    pub fn open_optional(
        path: &Path,
        required: &[&str],
        optional: &[&str],
    ) -> Result<(Table, Vec<bool>), InputError> {
        let file = std::fs::File::open(path).map_err(|e| InputError::io(path, e))?;
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .flexible(true)
            .from_reader(file);
        let headers = reader.headers().map_err(|e| InputError::Data {
            file: path.to_path_buf(),
            message: format!("cannot read the header line: {e}"),
        })?;
        let names: Vec<&str> = headers.iter().collect();
        let width = names.len();
        let find = |wanted: &str| names.iter().position(|n| *n == wanted);
        let mut columns = Vec::new();
        let mut missing = Vec::new();
        for wanted in required {
            match find(wanted) {
                Some(i) => columns.push(Some(i)),
                None => missing.push(*wanted),
            }
        }
        if !missing.is_empty() {
            return Err(InputError::Data {
                file: path.to_path_buf(),
                message: format!(
                    "missing column{} {} (header: {}; required: {})",
                    if missing.len() == 1 { "" } else { "s" },
                    missing.join(", "),
                    names.join(","),
                    required.join(",")
                ),
            });
        }
        let found: Vec<bool> = optional.iter().map(|o| find(o).is_some()).collect();
        columns.extend(optional.iter().map(|o| find(o)));
        Ok((
            Table {
                reader,
                columns,
                width,
            },
            found,
        ))
    }

    /// Calls `row` with (line number, the required fields in order) for every record. Rows it
    /// refuses (with a reason) and records that cannot be read as CSV are counted in the result.
    pub fn for_each(&mut self, mut row: impl FnMut(u64, &[&str]) -> Result<(), String>) -> BadRows {
        let mut bad = BadRows::default();
        let mut record = csv::StringRecord::new();
        loop {
            match self.reader.read_record(&mut record) {
                Ok(false) => break,
                Ok(true) => {
                    let line = record.position().map_or(0, |p| p.line());
                    if record.len() > self.width {
                        bad.add(
                            format!(
                                "{} fields where the header has {}",
                                record.len(),
                                self.width
                            ),
                            line,
                        );
                        continue;
                    }
                    let fields: Vec<&str> = self
                        .columns
                        .iter()
                        .map(|&c| c.and_then(|c| record.get(c)).unwrap_or(""))
                        .collect();
                    if let Err(reason) = row(line, &fields) {
                        bad.add(reason, line);
                    }
                }
                Err(e) => {
                    let line = e.position().map_or(0, |p| p.line());
                    bad.add(format!("unreadable CSV record ({e})"), line);
                    if !matches!(e.kind(), csv::ErrorKind::Utf8 { .. }) {
                        break;
                    }
                }
            }
        }
        bad
    }
}

/// Parses a finite number, or says why not, naming the column.
pub fn finite(column: &str, text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("{column} is not finite")),
        Err(_) if text.is_empty() => Err(format!("{column} is empty")),
        Err(_) => Err(format!("{column} is not a number")),
    }
}

/// A time column in decimal seconds (the CSV formats' `t`) to ns on the host clock's epoch,
/// exactly ([`magtrack_core::time::parse_seconds`]).
pub fn seconds_ns(column: &str, text: &str) -> Result<u64, String> {
    if text.is_empty() {
        return Err(format!("{column} is empty"));
    }
    magtrack_core::time::parse_seconds(text).map_err(|e| format!("{column}: {e}"))
}
