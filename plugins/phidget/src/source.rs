//! The running driver: one open phidget22 magnetometer channel and the events its callbacks
//! forward.
//!
//! The callbacks run on the library's threads. What they may touch follows from libphidget22's
//! source (1.10): an event is fired by its `FIRECH` macro as `if (ch->fn) ch->fn(ch, ch->fnCtx,
//! ...)`, reading the handler and its context without the channel lock, and `Phidget_close`
//! (through `channelClose`, `stopDispatch`, `clearPhidgetDispatch`) empties the channel's
//! dispatch queue; nothing found there waits for an event already being delivered. So a callback
//! may start after `Phidget_close` has returned, and setting a handler to NULL while one may fire
//! can make the library call NULL. Hence:
//!
//! - the handlers stay set until the channel is deleted; they are plain functions of this crate,
//!   valid for the life of the process;
//! - the context pointer the library holds is not the address of anything: it is a token (a
//!   number never reused, carried in the pointer's bits) naming the channel's state in a
//!   registry. A callback looks the token up, clones the `Arc` and does its work. Drop closes and
//!   deletes the channel, then removes the token, so a late callback finds nothing and returns
//!   (it is counted, see [`late_callbacks_ignored`]); the state is freed when the last in-flight
//!   callback lets go of it. No callback, however late, can reach freed memory;
//! - the callbacks never call back into the library (no use of a handle that is being deleted)
//!   and never block for long: they copy the data into a queue (readings bounded by
//!   [`QUEUE_CAPACITY`], the rest never dropped); everything else (serial number query, unit
//!   conversion, messages) happens on the consumer's thread;
//! - each callback body runs under `catch_unwind`: nothing unwinds into C.

use crate::ffi::{self, Api, Handle};
use magtrack_core::clock::host_ns;
use magtrack_core::device_clock::DeviceClock;
use magtrack_core::{DriverError, DriverEvent, Reading, SampleSource};
use nalgebra::Vector3;
use std::collections::HashMap;
use std::ffi::{c_char, c_void, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// Tesla per gauss.
pub const TESLA_PER_GAUSS: f64 = 1e-4;

/// Readings buffered between the library's thread and the consumer: 32 s at 125 Hz. Past that,
/// readings are dropped and reported where they were lost, one `Dropped` [`QUEUE_OVERFLOW`] each;
/// attach, detach and error events are always kept.
pub const QUEUE_CAPACITY: usize = 4096;

/// The `Dropped` reason for readings lost because the consumer fell behind.
pub const QUEUE_OVERFLOW: &str = "queue overflow: the consumer fell behind the device";

/// The `Dropped` reason for a field callback that carried no usable value.
pub const UNKNOWN_VALUE: &str =
    "unknown field value from phidget22 (not finite or PUNK_DBL, as after a saturation)";

/// Flux density in tesla from the library's gauss.
pub fn gauss_to_tesla(gauss: [f64; 3]) -> Vector3<f64> {
    Vector3::from(gauss) * TESLA_PER_GAUSS
}

/// A device time span (milliseconds, a double) in whole nanoseconds; None when it is negative or
/// not finite.
pub fn timestamp_ms_to_ns(ms: f64) -> Option<u64> {
    let ns = (ms * 1e6).round();
    (ns.is_finite() && ns >= 0.0 && ns < u64::MAX as f64).then_some(ns as u64)
}

/// The stamp, on the host's wall clock (the clock every driver's `Reading::t_ns` is on), of a
/// reading with device time `device_ms` that arrived (in the callback) at `arrival_ns`; None when
/// the device time is not a time (negative, not finite), the clock then unchanged. The first
/// reading after an attach anchors the clock.
fn stamp_ms(clock: &mut DeviceClock, device_ms: f64, arrival_ns: u64) -> Option<u64> {
    timestamp_ms_to_ns(device_ms)?;
    Some(clock.stamp(device_ms, arrival_ns, |elapsed| {
        timestamp_ms_to_ns(elapsed).unwrap_or(0)
    }))
}

/// What a callback saw, copied out of the library's memory.
enum Raw {
    Attached,
    Detached,
    Error {
        code: u32,
        description: String,
    },
    Field {
        gauss: [f64; 3],
        timestamp_ms: f64,
        /// Host time the callback ran, ns since the Unix epoch.
        arrival_ns: u64,
    },
    /// This many readings were lost here.
    Lost(u64),
}

/// What the callbacks of one channel share.
struct Shared {
    /// Unbounded, so `send` never blocks the library's thread; readings are bounded by `queued`.
    sender: Sender<Raw>,
    /// Readings in the queue.
    queued: AtomicUsize,
    /// Readings lost to a full queue since the last event that was queued.
    lost: AtomicU64,
}

impl Shared {
    fn send(&self, raw: Raw) {
        // A send fails only when the consumer is gone: nothing to do then.
        let _ = self.sender.send(raw);
    }

    fn push(&self, raw: Raw) {
        if matches!(raw, Raw::Field { .. }) {
            if self.queued.load(Ordering::Acquire) >= QUEUE_CAPACITY {
                self.lost.fetch_add(1, Ordering::AcqRel);
                return;
            }
            self.queued.fetch_add(1, Ordering::AcqRel);
        }
        // The losses go into the stream where they happened, before the next event.
        let lost = self.lost.swap(0, Ordering::AcqRel);
        if lost > 0 {
            self.send(Raw::Lost(lost));
        }
        self.send(raw);
    }
}

fn registry() -> &'static Mutex<HashMap<usize, Arc<Shared>>> {
    static REGISTRY: OnceLock<Mutex<HashMap<usize, Arc<Shared>>>> = OnceLock::new();
    REGISTRY.get_or_init(|| Mutex::new(HashMap::new()))
}

/// Tokens are never reused, so a late callback cannot reach a later channel's state.
static NEXT_TOKEN: AtomicUsize = AtomicUsize::new(1);
static LATE_CALLBACKS: AtomicU64 = AtomicU64::new(0);

/// How many callbacks arrived, in this process, for a channel that had already been closed and
/// deleted (and were ignored). libphidget22 can deliver one that was in flight during
/// `Phidget_close`; this counts them.
pub fn late_callbacks_ignored() -> u64 {
    LATE_CALLBACKS.load(Ordering::Relaxed)
}

/// The context handed to the library: a token in a pointer's bits, never dereferenced.
#[derive(Clone, Copy)]
struct Token(usize);

impl Token {
    fn context(self) -> *mut c_void {
        self.0 as *mut c_void
    }

    fn of(ctx: *mut c_void) -> usize {
        ctx as usize
    }
}

/// Runs `f` with the channel's shared state if the channel is still registered. Never unwinds.
fn with_shared(ctx: *mut c_void, f: impl FnOnce(&Shared)) {
    let _ = catch_unwind(AssertUnwindSafe(|| {
        let token = Token::of(ctx);
        let shared = registry()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&token)
            .cloned();
        match shared {
            Some(shared) => f(&shared),
            None => {
                LATE_CALLBACKS.fetch_add(1, Ordering::Relaxed);
            }
        }
    }));
}

unsafe extern "system" fn on_attach(_ch: Handle, ctx: *mut c_void) {
    with_shared(ctx, |s| s.push(Raw::Attached))
}

unsafe extern "system" fn on_detach(_ch: Handle, ctx: *mut c_void) {
    with_shared(ctx, |s| s.push(Raw::Detached))
}

unsafe extern "system" fn on_error(
    _ch: Handle,
    ctx: *mut c_void,
    code: u32,
    description: *const c_char,
) {
    with_shared(ctx, |s| {
        let description = if description.is_null() {
            String::new()
        } else {
            // SAFETY: NUL-terminated, valid during the call (Phidget_OnErrorCallback).
            unsafe { CStr::from_ptr(description) }
                .to_string_lossy()
                .trim()
                .to_string()
        };
        s.push(Raw::Error { code, description });
    })
}

unsafe extern "system" fn on_field(_ch: Handle, ctx: *mut c_void, field: *const f64, ts: f64) {
    with_shared(ctx, |s| {
        let gauss = if field.is_null() {
            [f64::NAN; 3]
        } else {
            // SAFETY: `const double magneticField[3]`, valid during the call.
            unsafe { [*field, *field.add(1), *field.add(2)] }
        };
        s.push(Raw::Field {
            gauss,
            timestamp_ms: ts,
            arrival_ns: host_ns(),
        });
    })
}

/// What the source knows about the channel it opened, for messages.
#[derive(Debug, Clone)]
pub(crate) struct Selection {
    pub sensor_id: String,
    /// The library's version and where it was loaded from.
    pub library: String,
    pub serial_number: Option<i32>,
    pub channel: i32,
    pub hub_port: Option<i32>,
}

impl Selection {
    pub fn describe(&self) -> String {
        let serial = match self.serial_number {
            Some(n) => format!("serial number {n}"),
            None => "any serial number".to_string(),
        };
        let port = match self.hub_port {
            Some(p) => format!(", hub port {p}"),
            None => String::new(),
        };
        format!("{serial}, channel {}{port}", self.channel)
    }
}

/// One open channel. Dropping it closes and deletes the channel, then forgets its token.
pub struct PhidgetSource {
    api: Api,
    handle: Handle,
    token: Token,
    events: Receiver<Raw>,
    shared: Arc<Shared>,
    selection: Selection,
    /// The serial number last seen attached, for the detach message.
    serial: Option<i32>,
    /// Overflow drops taken from `Shared::lost`, still to be reported.
    pending_drops: u64,
    /// What `open` set, re-applied after every re-attach.
    settings: Settings,
    /// Attach events converted so far.
    attaches: u64,
    clock: DeviceClock,
}

/// The channel settings the driver makes.
#[derive(Debug, Clone, Copy, Default)]
struct Settings {
    data_interval_ms: u32,
    reset_correction: bool,
}

// SAFETY: the handle is only used through libphidget22's API, which is thread-safe (every call
// locks the channel); the source is used by one thread at a time (`&mut self`).
unsafe impl Send for PhidgetSource {}

impl PhidgetSource {
    /// Creates the channel, registers the callbacks and selects the device. Nothing is open yet.
    pub(crate) fn create(api: Api, selection: Selection) -> Result<PhidgetSource, DriverError> {
        let (sender, events) = mpsc::channel();
        let shared = Arc::new(Shared {
            sender,
            queued: AtomicUsize::new(0),
            lost: AtomicU64::new(0),
        });
        let token = Token(NEXT_TOKEN.fetch_add(1, Ordering::Relaxed));
        let mut handle: Handle = std::ptr::null_mut();
        // SAFETY: C prototype from magnetometer.gen.h; writes the new handle.
        let code = unsafe { (api.magnetometer_create)(&mut handle) };
        if code != ffi::EPHIDGET_OK || handle.is_null() {
            return Err(DriverError::new(format!(
                "sensor `{}`: PhidgetMagnetometer_create failed: {}",
                selection.sensor_id,
                api.describe(code)
            )));
        }
        registry()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(token.0, shared.clone());
        // From here on, Drop cleans up whatever fails.
        let source = PhidgetSource {
            api,
            handle,
            token,
            events,
            shared,
            selection,
            serial: None,
            pending_drops: 0,
            settings: Settings::default(),
            attaches: 0,
            clock: DeviceClock::default(),
        };
        let ctx = source.token.context();
        let h = source.handle;
        let sel = &source.selection;
        // SAFETY: prototypes from phidget.gen.h / magnetometer.gen.h; `h` is a live channel.
        unsafe {
            source.check(
                (api.set_device_serial_number)(
                    h,
                    sel.serial_number.unwrap_or(ffi::SERIAL_NUMBER_ANY),
                ),
                "Phidget_setDeviceSerialNumber",
            )?;
            source.check((api.set_channel)(h, sel.channel), "Phidget_setChannel")?;
            if let Some(port) = sel.hub_port {
                source.check((api.set_hub_port)(h, port), "Phidget_setHubPort")?;
            }
            source.check(
                (api.set_on_attach_handler)(h, Some(on_attach), ctx),
                "Phidget_setOnAttachHandler",
            )?;
            source.check(
                (api.set_on_detach_handler)(h, Some(on_detach), ctx),
                "Phidget_setOnDetachHandler",
            )?;
            source.check(
                (api.set_on_error_handler)(h, Some(on_error), ctx),
                "Phidget_setOnErrorHandler",
            )?;
            source.check(
                (api.set_on_magnetic_field_change_handler)(h, Some(on_field), ctx),
                "PhidgetMagnetometer_setOnMagneticFieldChangeHandler",
            )?;
        }
        Ok(source)
    }

    /// `Phidget_openWaitForAttachment`, then the data interval (checked against the device's
    /// limits) and the optional correction reset.
    pub(crate) fn open(
        &mut self,
        attach_timeout_ms: u32,
        data_interval_ms: u32,
        reset_correction: bool,
    ) -> Result<(), DriverError> {
        let (api, h) = (self.api, self.handle);
        // SAFETY: prototypes from phidget.gen.h / magnetometer.gen.h; `h` is a live channel.
        unsafe {
            let code = (api.open_wait_for_attachment)(h, attach_timeout_ms);
            if code == ffi::EPHIDGET_TIMEOUT {
                return Err(DriverError::new(format!(
                    "sensor `{}`: no PhidgetSpatial magnetometer ({}) attached within {} ms: {} \
                     (phidget22: {}). Check that it is plugged in, that no other program (the \
                     Phidget Control Panel, another magtrack) has it open, that `serial_number`, \
                     `channel` and `hub_port` match the device, and that this user may open the \
                     USB device (on Linux: udev rules, see the vendor's Linux instructions); a \
                     longer `attach_timeout` helps with network Phidgets",
                    self.selection.sensor_id,
                    self.selection.describe(),
                    attach_timeout_ms,
                    api.describe(code),
                    self.selection.library
                )));
            }
            self.check(code, "Phidget_openWaitForAttachment")?;

            let (mut min, mut max) = (0u32, 0u32);
            self.check(
                (api.get_min_data_interval)(h, &mut min),
                "PhidgetMagnetometer_getMinDataInterval",
            )?;
            self.check(
                (api.get_max_data_interval)(h, &mut max),
                "PhidgetMagnetometer_getMaxDataInterval",
            )?;
            if data_interval_ms < min || data_interval_ms > max {
                return Err(DriverError::new(format!(
                    "sensor `{}`: data_interval {data_interval_ms} ms is outside what this device \
                     supports ({min} to {max} ms, from PhidgetMagnetometer_getMinDataInterval / \
                     getMaxDataInterval); the seed study's 125 Hz is \"8 ms\"",
                    self.selection.sensor_id
                )));
            }
        }
        self.settings = Settings {
            data_interval_ms,
            reset_correction,
        };
        self.apply_settings()
    }

    /// Sets the data interval and, if asked, resets the device's correction parameters.
    ///
    /// Done after the first attach and again after every re-attach: a re-attached device may
    /// come back with its defaults (a USB re-plug restarts it).
    fn apply_settings(&self) -> Result<(), DriverError> {
        let (api, h, settings) = (self.api, self.handle, self.settings);
        // SAFETY: prototypes from magnetometer.gen.h; `h` is a live channel.
        unsafe {
            self.check(
                (api.set_data_interval)(h, settings.data_interval_ms),
                "PhidgetMagnetometer_setDataInterval",
            )?;
            if settings.reset_correction {
                self.check(
                    (api.reset_correction_parameters)(h),
                    "PhidgetMagnetometer_resetCorrectionParameters",
                )?;
            }
        }
        Ok(())
    }

    fn check(&self, code: ffi::ReturnCode, call: &str) -> Result<(), DriverError> {
        if code == ffi::EPHIDGET_OK {
            return Ok(());
        }
        Err(DriverError::new(format!(
            "sensor `{}` ({}): {call} failed: {}",
            self.selection.sensor_id,
            self.selection.describe(),
            self.api.describe(code)
        )))
    }

    /// Turns what a callback saw into a driver event; None for events that are not one.
    fn convert(&mut self, raw: Raw) -> Option<DriverEvent> {
        Some(match raw {
            Raw::Lost(n) => {
                self.pending_drops += n;
                return None;
            }
            Raw::Field {
                gauss,
                timestamp_ms,
                arrival_ns,
            } => {
                self.shared.queued.fetch_sub(1, Ordering::AcqRel);
                if gauss
                    .iter()
                    .any(|g| !g.is_finite() || g.abs() >= ffi::PUNK_DBL * 0.5)
                {
                    return Some(DriverEvent::Dropped {
                        reason: UNKNOWN_VALUE.to_string(),
                    });
                }
                match stamp_ms(&mut self.clock, timestamp_ms, arrival_ns) {
                    Some(t_ns) => DriverEvent::Reading(Reading {
                        t_ns,
                        field: gauss_to_tesla(gauss),
                    }),
                    None => DriverEvent::Dropped {
                        reason: "invalid device timestamp (negative or not finite)".to_string(),
                    },
                }
            }
            Raw::Attached => {
                self.clock.reset();
                let mut serial = 0i32;
                // SAFETY: prototype from phidget.gen.h; the handle is live while `self` is.
                let code = unsafe { (self.api.get_device_serial_number)(self.handle, &mut serial) };
                if code == ffi::EPHIDGET_OK && serial > 0 {
                    self.serial = Some(serial);
                }
                let who = match self.serial.or(self.selection.serial_number) {
                    Some(n) => format!("serial number {n}"),
                    None => "serial number unknown".to_string(),
                };
                // The first attach is open's, which applies the settings itself.
                self.attaches += 1;
                let note = if self.attaches > 1 {
                    match self.apply_settings() {
                        Ok(()) => String::new(),
                        Err(e) => format!("; re-applying the settings failed: {}", e.message),
                    }
                } else {
                    String::new()
                };
                DriverEvent::Connected {
                    description: format!(
                        "PhidgetSpatial magnetometer attached ({who}, channel {}) via \
                         phidget22 ({}){note}",
                        self.selection.channel, self.selection.library
                    ),
                }
            }
            Raw::Detached => DriverEvent::Disconnected {
                reason: format!(
                    "PhidgetSpatial magnetometer detached ({}); phidget22 re-attaches it when it \
                     comes back",
                    match self.serial.or(self.selection.serial_number) {
                        Some(n) => format!("serial number {n}"),
                        None => "serial number unknown".to_string(),
                    }
                ),
            },
            // "Error cleared": the end of an earlier condition, not a lost sample.
            Raw::Error { code, .. } if code == ffi::EEPHIDGET_OK => return None,
            Raw::Error { code, description } => DriverEvent::Dropped {
                reason: format!(
                    "phidget22 error event {} (0x{code:04x}): {}",
                    ffi::error_event_name(code),
                    if description.is_empty() {
                        "no description"
                    } else {
                        &description
                    }
                ),
            },
        })
    }
}

impl SampleSource for PhidgetSource {
    fn next_event(&mut self, timeout: Duration) -> Result<Option<DriverEvent>, DriverError> {
        let deadline = Instant::now() + timeout;
        loop {
            if self.pending_drops > 0 {
                self.pending_drops -= 1;
                return Ok(Some(DriverEvent::Dropped {
                    reason: QUEUE_OVERFLOW.to_string(),
                }));
            }
            let raw = match self.events.try_recv() {
                Ok(raw) => raw,
                Err(TryRecvError::Empty) => {
                    // Losses after the last queued event, with nothing queued after them.
                    let lost = self.shared.lost.swap(0, Ordering::AcqRel);
                    if lost > 0 {
                        self.pending_drops += lost;
                        continue;
                    }
                    let remaining = deadline.saturating_duration_since(Instant::now());
                    match self.events.recv_timeout(remaining) {
                        Ok(raw) => raw,
                        Err(RecvTimeoutError::Timeout) => return Ok(None),
                        Err(RecvTimeoutError::Disconnected) => return Err(self.closed()),
                    }
                }
                Err(TryRecvError::Disconnected) => return Err(self.closed()),
            };
            if let Some(event) = self.convert(raw) {
                return Ok(Some(event));
            }
        }
    }
}

impl PhidgetSource {
    fn closed(&self) -> DriverError {
        DriverError::new(format!(
            "sensor `{}`: the phidget22 event queue closed",
            self.selection.sensor_id
        ))
    }
}

impl Drop for PhidgetSource {
    fn drop(&mut self) {
        // SAFETY: prototypes from phidget.gen.h / magnetometer.gen.h. Closing a channel that was
        // never opened is allowed (the library checks its open flag); delete sets the handle to
        // NULL. The callbacks stay set (see the module doc).
        unsafe {
            (self.api.close)(self.handle);
            (self.api.magnetometer_delete)(&mut self.handle);
        }
        // From now on a callback finds no state; the state itself is freed when the last
        // callback still running lets go of it.
        registry()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(&self.token.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_clock_keeps_the_device_spacing_and_never_goes_back() {
        let mut clock = DeviceClock::default();
        let host0 = 1_700_000_000_000_000_000;
        // Anchored at the first arrival; later arrivals (with USB jitter) do not matter.
        assert_eq!(stamp_ms(&mut clock, 8.25, host0), Some(host0));
        assert_eq!(
            stamp_ms(&mut clock, 16.25, host0 + 9_000_000),
            Some(host0 + 8_000_000)
        );
        assert_eq!(
            stamp_ms(&mut clock, 24.25, host0 + 15_000_000),
            Some(host0 + 16_000_000)
        );
        // Not a time: no stamp, the clock is unchanged.
        assert_eq!(stamp_ms(&mut clock, f64::NAN, host0), None);
        assert_eq!(stamp_ms(&mut clock, -1.0, host0), None);
        // Backwards (the device restarted): re-anchored at arrival, never before the last stamp.
        assert_eq!(
            stamp_ms(&mut clock, 0.5, host0 + 10_000_000),
            Some(host0 + 16_000_000)
        );
        assert_eq!(
            stamp_ms(&mut clock, 8.5, host0 + 30_000_000),
            Some(host0 + 24_000_000)
        );
        // After an attach: anchored anew at arrival.
        clock.reset();
        assert_eq!(
            stamp_ms(&mut clock, 100.0, host0 + 90_000_000),
            Some(host0 + 90_000_000)
        );
        assert_eq!(
            stamp_ms(&mut clock, 108.0, host0 + 91_000_000),
            Some(host0 + 98_000_000)
        );
    }
}
