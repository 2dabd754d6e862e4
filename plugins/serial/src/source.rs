//! The running driver: a reader thread that owns the port, splits and parses lines, and sends
//! events down a bounded channel to the [`SerialSource`] the caller polls.

use crate::format::{quote, stamp, DropReason, LineFormat, LineSplitter, Piece};
use magtrack_core::clock::host_ns;
use magtrack_core::device_clock::DeviceClock;
use magtrack_core::{DriverError, DriverEvent, DropCounts, Reading, SampleSource};
use serialport::{ClearBuffer, SerialPort, TTYPort};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// How long one blocking read waits before the thread checks whether it should stop. It bounds
/// how long dropping a [`SerialSource`] takes; it does not delay data, which a read returns as
/// soon as it arrives.
pub const READ_TIMEOUT: Duration = Duration::from_millis(100);

/// Events queued for a consumer that is behind; beyond that they are counted in
/// [`Stats::lost_events`] and not queued.
pub const QUEUE_CAPACITY: usize = 65_536;

/// What a serial driver has seen since it was opened.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    /// Lines seen, good and dropped (not counting the partial ones cut by a connect or a
    /// disconnect).
    pub lines: u64,
    /// Good readings sent.
    pub readings: u64,
    /// Dropped input by reason ([`DropReason::as_str`]).
    pub dropped: DropCounts,
    /// Successful opens of the port, the first one included.
    pub connects: u64,
    /// Losses of the port (hang-up, read error, end of file).
    pub disconnects: u64,
    /// Attempts to reopen the port that failed.
    pub failed_reconnects: u64,
    /// Events that could not be queued because the consumer was [`QUEUE_CAPACITY`] events
    /// behind (they are still counted in the fields above).
    pub lost_events: u64,
}

impl Stats {
    /// All dropped input, whatever the reason.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.values().sum()
    }

    /// Dropped input of one reason.
    pub fn dropped(&self, reason: DropReason) -> u64 {
        self.dropped.get(reason.as_str()).copied().unwrap_or(0)
    }
}

/// A handle on the live [`Stats`] of a running driver, shared with its reader thread. The counts
/// are updated before the matching event is queued, so they already include every event the
/// consumer has received.
#[derive(Debug, Clone, Default)]
pub struct StatsHandle(Arc<Mutex<Stats>>);

impl StatsHandle {
    /// A copy of the counts now.
    pub fn snapshot(&self) -> Stats {
        self.lock().clone()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Stats> {
        self.0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn update(&self, change: impl FnOnce(&mut Stats)) {
        change(&mut self.lock());
    }
}

/// What the reader thread needs to (re)open the port.
#[derive(Debug, Clone)]
pub(crate) struct PortSettings {
    pub path: PathBuf,
    pub baud: u32,
    pub initial_backoff: Duration,
    pub max_backoff: Duration,
}

/// An open port. Closing it first lifts its exclusive lock (TIOCEXCL is a flag of the tty, which
/// would outlive this descriptor while anything else holds the tty open).
struct OpenPort(TTYPort);

impl Drop for OpenPort {
    fn drop(&mut self) {
        let _ = self.0.set_exclusive(false); // fails on a hung-up tty: nothing to lift then
    }
}

impl PortSettings {
    fn open(&self) -> Result<OpenPort, String> {
        let name = self
            .path
            .to_str()
            .ok_or_else(|| format!("{}: the path is not UTF-8", self.path.display()))?;
        let port = serialport::new(name, self.baud)
            .timeout(READ_TIMEOUT)
            .open_native()
            .map_err(|e| describe_open_error(&self.path, &e))?;
        // Bytes the device sent before we were listening carry no usable arrival time.
        port.clear(ClearBuffer::Input).map_err(|e| {
            format!(
                "{}: cannot clear the input buffer: {e}",
                self.path.display()
            )
        })?;
        Ok(OpenPort(port))
    }

    fn description(&self) -> String {
        format!("serial port {} at {} baud", self.path.display(), self.baud)
    }
}

fn describe_open_error(path: &Path, error: &serialport::Error) -> String {
    use serialport::ErrorKind as K;
    use std::io::ErrorKind as Io;
    let hint = match error.kind() {
        K::Io(Io::NotFound) => {
            "no such port: check the path (`ls /dev/serial/by-id/` lists USB serial devices) \
             and that the board is plugged in"
        }
        K::Io(Io::PermissionDenied) => {
            "permission denied: add the user to the group owning the port \
             (`sudo usermod -aG dialout $USER`, then log in again)"
        }
        K::NoDevice => "the port is in use by another program (or another magtrack sensor)",
        _ => "check that the path is a serial device",
    };
    format!("cannot open {}: {error}; {hint}", path.display())
}

/// A running serial driver. Dropping it stops the reader thread and closes the port (within
/// [`READ_TIMEOUT`]).
pub struct SerialSource {
    events: Receiver<DriverEvent>,
    stats: StatsHandle,
    stop: Option<SyncSender<()>>,
    thread: Option<JoinHandle<()>>,
    port: PathBuf,
}

impl SerialSource {
    /// Opens the port once, here (so a wrong path or missing permission is an error now, not a
    /// stream of reconnect attempts), then hands it to the reader thread. The first event is
    /// `Connected`.
    pub(crate) fn start(settings: PortSettings, format: LineFormat) -> Result<Self, DriverError> {
        let port = settings.open().map_err(DriverError::new)?;
        let (event_tx, events) = mpsc::sync_channel(QUEUE_CAPACITY);
        let (stop, stop_rx) = mpsc::sync_channel(1);
        let stats = StatsHandle::default();
        let path = settings.path.clone();
        let reader = Reader {
            settings,
            format,
            events: event_tx,
            stop: stop_rx,
            stats: stats.clone(),
            splitter: LineSplitter::new(),
            clock: DeviceClock::new(),
            line_number: 0,
        };
        let thread = std::thread::Builder::new()
            .name(format!("serial {}", path.display()))
            .spawn(move || reader.run(port))
            .map_err(|e| DriverError::new(format!("cannot start the reader thread: {e}")))?;
        Ok(SerialSource {
            events,
            stats,
            stop: Some(stop),
            thread: Some(thread),
            port: path,
        })
    }

    /// The live counts, shareable (clone it) and readable after the source is gone.
    pub fn stats(&self) -> StatsHandle {
        self.stats.clone()
    }

    /// Dropped input so far, by reason.
    pub fn drop_counts(&self) -> DropCounts {
        self.stats.snapshot().dropped
    }

    /// The port path as configured (after resolving it against the rig's folder).
    pub fn port(&self) -> &Path {
        &self.port
    }
}

impl SampleSource for SerialSource {
    fn next_event(&mut self, timeout: Duration) -> Result<Option<DriverEvent>, DriverError> {
        match self.events.recv_timeout(timeout) {
            Ok(event) => Ok(Some(event)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(DriverError::new(format!(
                "the reader thread of serial port {} stopped unexpectedly",
                self.port.display()
            ))),
        }
    }
}

impl Drop for SerialSource {
    fn drop(&mut self) {
        drop(self.stop.take()); // wakes a backoff wait at once; a read within READ_TIMEOUT
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

struct Reader {
    settings: PortSettings,
    format: LineFormat,
    events: SyncSender<DriverEvent>,
    stop: Receiver<()>,
    stats: StatsHandle,
    splitter: LineSplitter,
    clock: DeviceClock,
    /// Lines since open, for messages.
    line_number: u64,
}

/// Whether the reader goes on.
enum Flow {
    Continue,
    Stop,
}

impl Reader {
    fn run(mut self, first: OpenPort) {
        let mut port = Some(first);
        let mut backoff = self.settings.initial_backoff;
        loop {
            let current = match port.take() {
                Some(current) => current,
                None => {
                    match self.stop.recv_timeout(backoff) {
                        Err(RecvTimeoutError::Timeout) => {}
                        _ => return,
                    }
                    match self.settings.open() {
                        Ok(current) => {
                            backoff = self.settings.initial_backoff;
                            current
                        }
                        Err(_) => {
                            self.stats.update(|s| s.failed_reconnects += 1);
                            backoff = (backoff * 2).min(self.settings.max_backoff);
                            continue;
                        }
                    }
                }
            };
            self.stats.update(|s| s.connects += 1);
            let description = self.settings.description();
            if let Flow::Stop = self.send(DriverEvent::Connected { description }) {
                return;
            }
            match self.read_until_lost(current) {
                Flow::Stop => return,
                Flow::Continue => {}
            }
        }
    }

    /// Reads lines until the port is lost (Continue) or the source is dropped (Stop).
    fn read_until_lost(&mut self, mut port: OpenPort) -> Flow {
        self.splitter.connected();
        self.clock.reset();
        let mut buf = [0u8; 4096];
        loop {
            match self.stop.try_recv() {
                Err(TryRecvError::Empty) => {}
                _ => return Flow::Stop,
            }
            let lost = match port.0.read(&mut buf) {
                Ok(0) => "end of file".to_string(),
                Ok(n) => {
                    let arrival = host_ns();
                    if let Flow::Stop = self.take(&buf[..n], arrival) {
                        return Flow::Stop;
                    }
                    continue;
                }
                Err(e)
                    if e.kind() == std::io::ErrorKind::TimedOut
                        || e.kind() == std::io::ErrorKind::Interrupted =>
                {
                    continue
                }
                Err(e) => e.to_string(),
            };
            drop(port);
            if let Some(rest) = self.splitter.disconnected() {
                let text = String::from_utf8_lossy(&rest).into_owned();
                let detail = format!("cut by the disconnect: {}", quote(&text));
                if let Flow::Stop = self.reject(DropReason::PartialLine, None, &detail) {
                    return Flow::Stop;
                }
            }
            self.stats.update(|s| s.disconnects += 1);
            let reason = format!("{}: {lost}", self.settings.path.display());
            return self.send(DriverEvent::Disconnected { reason });
        }
    }

    /// Handles the bytes of one read.
    fn take(&mut self, data: &[u8], arrival: u64) -> Flow {
        let mut events = Vec::new();
        let mut counts: Vec<DropReason> = Vec::new();
        let mut lines = 0u64;
        let mut readings = 0u64;
        let format = &self.format;
        let clock = &mut self.clock;
        let line_number = &mut self.line_number;
        self.splitter.push(data, |piece| {
            let rejected = match piece {
                Piece::Partial(bytes) => Some((
                    DropReason::PartialLine,
                    None,
                    format!(
                        "the first bytes after connecting: {}",
                        quote(&String::from_utf8_lossy(bytes))
                    ),
                )),
                Piece::TooLong(bytes) => Some((
                    DropReason::LineTooLong,
                    {
                        *line_number += 1;
                        lines += 1;
                        Some(*line_number)
                    },
                    format!(
                        "no line end in {} bytes: {}",
                        bytes.len(),
                        quote(&String::from_utf8_lossy(bytes))
                    ),
                )),
                Piece::Line(bytes) => {
                    *line_number += 1;
                    lines += 1;
                    match std::str::from_utf8(bytes) {
                        Err(_) => Some((
                            DropReason::NotText,
                            Some(*line_number),
                            quote(&String::from_utf8_lossy(bytes)),
                        )),
                        Ok(text) => match format.parse(text) {
                            Ok(parsed) => {
                                let t_ns = stamp(
                                    clock,
                                    parsed.device_time,
                                    format.seconds_per_tick,
                                    arrival,
                                );
                                readings += 1;
                                events.push(DriverEvent::Reading(Reading {
                                    t_ns,
                                    field: parsed.field,
                                }));
                                None
                            }
                            Err(rejected) => {
                                Some((rejected.reason, Some(*line_number), rejected.detail))
                            }
                        },
                    }
                }
            };
            if let Some((reason, line, detail)) = rejected {
                counts.push(reason);
                events.push(dropped(reason, line, &detail));
            }
        });
        self.stats.update(|s| {
            s.lines += lines;
            s.readings += readings;
            for reason in counts {
                *s.dropped.entry(reason.as_str().to_string()).or_default() += 1;
            }
        });
        for event in events {
            if let Flow::Stop = self.send(event) {
                return Flow::Stop;
            }
        }
        Flow::Continue
    }

    fn reject(&mut self, reason: DropReason, line: Option<u64>, detail: &str) -> Flow {
        self.stats
            .update(|s| *s.dropped.entry(reason.as_str().to_string()).or_default() += 1);
        self.send(dropped(reason, line, detail))
    }

    fn send(&self, event: DriverEvent) -> Flow {
        match self.events.try_send(event) {
            Ok(()) => Flow::Continue,
            Err(TrySendError::Full(_)) => {
                self.stats.update(|s| s.lost_events += 1);
                Flow::Continue
            }
            Err(TrySendError::Disconnected(_)) => Flow::Stop,
        }
    }
}

/// The `Dropped` event: "<reason>: line <n>: <detail>" (no line number for partial lines).
fn dropped(reason: DropReason, line: Option<u64>, detail: &str) -> DriverEvent {
    let reason = match (line, detail.is_empty()) {
        (Some(n), true) => format!("{reason}: line {n}"),
        (Some(n), false) => format!("{reason}: line {n}: {detail}"),
        (None, _) => format!("{reason}: {detail}"),
    };
    DriverEvent::Dropped { reason }
}
