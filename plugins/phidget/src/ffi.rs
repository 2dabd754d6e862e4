//! The subset of the phidget22 C API this driver calls, loaded at run time.
//!
//! Signatures and constants were checked against libphidget22's own headers: `phidget22.h` as
//! installed (it defines `CCONV` as nothing outside Windows and `__stdcall` with MSVC/Borland,
//! hence `extern "system"` here: C on every 64-bit target and on Linux, stdcall on 32-bit
//! Windows), `src/class/magnetometer.gen.h`, `src/phidget.gen.h`, `src/types.gen.h` (the
//! `PhidgetReturnCode` and `Phidget_ErrorEventCode` enums) and `src/constants.gen.h`
//! (`PHIDGET_SERIALNUMBER_ANY`), libphidget22 1.10.20220530 and a 2022 `phidget22.h`. The
//! vendor's phidget22 1.26.20260821 wheel (PyPI; it ships the library, no header) is the one
//! `tests/real_library.rs` loads: every symbol resolves there, and the code tables below are
//! compared with its `Phidget22/ErrorCode.py` and `ErrorEventCode.py`.
//!
//! C enums are passed as 32-bit integers (GCC gives an enum without negative values the type
//! `unsigned int`; either way the value travels in a 32-bit register), so return codes are `u32`.

use libloading::Library;
use std::ffi::{c_char, c_int, c_void, CStr};
use std::sync::{Mutex, OnceLock};

/// `PhidgetHandle` and `PhidgetMagnetometerHandle`: opaque pointers to the same channel object
/// (the library casts one to the other).
pub type Handle = *mut c_void;

/// `PhidgetReturnCode`.
pub type ReturnCode = u32;

/// `typedef void (CCONV *Phidget_OnAttachCallback)(PhidgetHandle ch, void *ctx)`; the detach
/// callback has the same type.
pub type AttachCallback = unsafe extern "system" fn(Handle, *mut c_void);

/// `typedef void (CCONV *Phidget_OnErrorCallback)(PhidgetHandle ch, void *ctx,
/// Phidget_ErrorEventCode code, const char *description)`.
pub type ErrorCallback = unsafe extern "system" fn(Handle, *mut c_void, u32, *const c_char);

/// `typedef void (CCONV *PhidgetMagnetometer_OnMagneticFieldChangeCallback)(
/// PhidgetMagnetometerHandle ch, void *ctx, const double magneticField[3], double timestamp)`:
/// field in gauss, timestamp in milliseconds.
pub type FieldCallback = unsafe extern "system" fn(Handle, *mut c_void, *const f64, f64);

/// `EPHIDGET_OK`.
pub const EPHIDGET_OK: ReturnCode = 0x0;
/// `EPHIDGET_TIMEOUT`: what `Phidget_openWaitForAttachment` returns when nothing attached.
pub const EPHIDGET_TIMEOUT: ReturnCode = 0x3;
/// `PHIDGET_SERIALNUMBER_ANY`.
pub const SERIAL_NUMBER_ANY: i32 = -1;
/// `EEPHIDGET_OK`: the error event that says an earlier error condition has cleared.
pub const EEPHIDGET_OK: u32 = 0x1000;
/// `PUNK_DBL`: the library's "unknown value" double.
pub const PUNK_DBL: f64 = 1e300;

/// Names of the return codes (`PhidgetReturnCode`, types.gen.h; all of phidget22 1.26's) for
/// messages.
pub fn return_code_name(code: ReturnCode) -> &'static str {
    match code {
        0x00 => "EPHIDGET_OK",
        0x01 => "EPHIDGET_PERM",
        0x02 => "EPHIDGET_NOENT",
        0x03 => "EPHIDGET_TIMEOUT",
        0x04 => "EPHIDGET_INTERRUPTED",
        0x05 => "EPHIDGET_IO",
        0x06 => "EPHIDGET_NOMEMORY",
        0x07 => "EPHIDGET_ACCESS",
        0x08 => "EPHIDGET_FAULT",
        0x09 => "EPHIDGET_BUSY",
        0x0a => "EPHIDGET_EXIST",
        0x0b => "EPHIDGET_NOTDIR",
        0x0c => "EPHIDGET_ISDIR",
        0x0d => "EPHIDGET_INVALID",
        0x0e => "EPHIDGET_NFILE",
        0x0f => "EPHIDGET_MFILE",
        0x10 => "EPHIDGET_NOSPC",
        0x11 => "EPHIDGET_FBIG",
        0x12 => "EPHIDGET_ROFS",
        0x13 => "EPHIDGET_RO",
        0x14 => "EPHIDGET_UNSUPPORTED",
        0x15 => "EPHIDGET_INVALIDARG",
        0x16 => "EPHIDGET_AGAIN",
        0x1a => "EPHIDGET_NOTEMPTY",
        0x1b => "EPHIDGET_DUPLICATE",
        0x1c => "EPHIDGET_UNEXPECTED",
        0x1f => "EPHIDGET_EOF",
        0x23 => "EPHIDGET_CONNREF",
        0x25 => "EPHIDGET_BADPASSWORD",
        0x28 => "EPHIDGET_NODEV",
        0x29 => "EPHIDGET_PIPE",
        0x2c => "EPHIDGET_RESOLV",
        0x2d => "EPHIDGET_NETUNAVAIL",
        0x2e => "EPHIDGET_CONNRESET",
        0x30 => "EPHIDGET_HOSTUNREACH",
        0x32 => "EPHIDGET_WRONGDEVICE",
        0x33 => "EPHIDGET_UNKNOWNVAL",
        0x34 => "EPHIDGET_NOTATTACHED",
        0x35 => "EPHIDGET_INVALIDPACKET",
        0x36 => "EPHIDGET_2BIG",
        0x37 => "EPHIDGET_BADVERSION",
        0x38 => "EPHIDGET_CLOSED",
        0x39 => "EPHIDGET_NOTCONFIGURED",
        0x3a => "EPHIDGET_KEEPALIVE",
        0x3b => "EPHIDGET_FAILSAFE",
        0x3c => "EPHIDGET_UNKNOWNVALHIGH",
        0x3d => "EPHIDGET_UNKNOWNVALLOW",
        0x3e => "EPHIDGET_BADPOWER",
        0x3f => "EPHIDGET_POWERCYCLE",
        0x40 => "EPHIDGET_HALLSENSOR",
        0x41 => "EPHIDGET_BADCURRENT",
        0x42 => "EPHIDGET_BADCONNECTION",
        0x43 => "EPHIDGET_NACK",
        0x44 => "EPHIDGET_REJECTED",
        _ => "PhidgetReturnCode",
    }
}

/// Names of the error event codes (`Phidget_ErrorEventCode`, types.gen.h; all of phidget22
/// 1.26's) for messages.
pub fn error_event_name(code: u32) -> &'static str {
    match code {
        0x0001 => "EEPHIDGET_BADVERSION",
        0x0002 => "EEPHIDGET_BUSY",
        0x0003 => "EEPHIDGET_NETWORK",
        0x0004 => "EEPHIDGET_DISPATCH",
        0x0005 => "EEPHIDGET_FAILURE",
        0x1000 => "EEPHIDGET_OK",
        0x1002 => "EEPHIDGET_OVERRUN",
        0x1003 => "EEPHIDGET_PACKETLOST",
        0x1004 => "EEPHIDGET_WRAP",
        0x1005 => "EEPHIDGET_OVERTEMP",
        0x1006 => "EEPHIDGET_OVERCURRENT",
        0x1007 => "EEPHIDGET_OUTOFRANGE",
        0x1008 => "EEPHIDGET_BADPOWER",
        0x1009 => "EEPHIDGET_SATURATION",
        0x100b => "EEPHIDGET_OVERVOLTAGE",
        0x100c => "EEPHIDGET_FAILSAFE",
        0x100d => "EEPHIDGET_VOLTAGEERROR",
        0x100e => "EEPHIDGET_ENERGYDUMP",
        0x100f => "EEPHIDGET_MOTORSTALL",
        0x1010 => "EEPHIDGET_INVALIDSTATE",
        0x1011 => "EEPHIDGET_BADCONNECTION",
        0x1012 => "EEPHIDGET_OUTOFRANGEHIGH",
        0x1013 => "EEPHIDGET_OUTOFRANGELOW",
        0x1014 => "EEPHIDGET_FAULT",
        0x1015 => "EEPHIDGET_ESTOP",
        0x1016 => "EEPHIDGET_BADCURRENT",
        _ => "error event",
    }
}

/// The functions this driver calls, copied out of the loaded library (which is never unloaded:
/// it runs threads of its own).
#[derive(Clone, Copy)]
pub struct Api {
    /// `PhidgetMagnetometer_create(PhidgetMagnetometerHandle *ch)`
    pub magnetometer_create: unsafe extern "system" fn(*mut Handle) -> ReturnCode,
    /// `PhidgetMagnetometer_delete(PhidgetMagnetometerHandle *ch)`
    pub magnetometer_delete: unsafe extern "system" fn(*mut Handle) -> ReturnCode,
    /// `Phidget_setDeviceSerialNumber(PhidgetHandle ch, int32_t deviceSerialNumber)`
    pub set_device_serial_number: unsafe extern "system" fn(Handle, i32) -> ReturnCode,
    /// `Phidget_getDeviceSerialNumber(PhidgetHandle ch, int32_t *deviceSerialNumber)`
    pub get_device_serial_number: unsafe extern "system" fn(Handle, *mut i32) -> ReturnCode,
    /// `Phidget_setChannel(PhidgetHandle ch, int channel)`
    pub set_channel: unsafe extern "system" fn(Handle, c_int) -> ReturnCode,
    /// `Phidget_setHubPort(PhidgetHandle ch, int hubPort)`
    pub set_hub_port: unsafe extern "system" fn(Handle, c_int) -> ReturnCode,
    /// `Phidget_setOnAttachHandler(PhidgetHandle ch, Phidget_OnAttachCallback fptr, void *ctx)`
    pub set_on_attach_handler:
        unsafe extern "system" fn(Handle, Option<AttachCallback>, *mut c_void) -> ReturnCode,
    /// `Phidget_setOnDetachHandler(PhidgetHandle ch, Phidget_OnDetachCallback fptr, void *ctx)`
    pub set_on_detach_handler:
        unsafe extern "system" fn(Handle, Option<AttachCallback>, *mut c_void) -> ReturnCode,
    /// `Phidget_setOnErrorHandler(PhidgetHandle ch, Phidget_OnErrorCallback fptr, void *ctx)`
    pub set_on_error_handler:
        unsafe extern "system" fn(Handle, Option<ErrorCallback>, *mut c_void) -> ReturnCode,
    /// `PhidgetMagnetometer_setOnMagneticFieldChangeHandler(PhidgetMagnetometerHandle ch,
    /// PhidgetMagnetometer_OnMagneticFieldChangeCallback fptr, void *ctx)`
    pub set_on_magnetic_field_change_handler:
        unsafe extern "system" fn(Handle, Option<FieldCallback>, *mut c_void) -> ReturnCode,
    /// `Phidget_openWaitForAttachment(PhidgetHandle ch, uint32_t timeout)`, timeout in ms.
    pub open_wait_for_attachment: unsafe extern "system" fn(Handle, u32) -> ReturnCode,
    /// `Phidget_close(PhidgetHandle ch)`
    pub close: unsafe extern "system" fn(Handle) -> ReturnCode,
    /// `PhidgetMagnetometer_getMinDataInterval(PhidgetMagnetometerHandle ch, uint32_t *)`, ms.
    pub get_min_data_interval: unsafe extern "system" fn(Handle, *mut u32) -> ReturnCode,
    /// `PhidgetMagnetometer_getMaxDataInterval(PhidgetMagnetometerHandle ch, uint32_t *)`, ms.
    pub get_max_data_interval: unsafe extern "system" fn(Handle, *mut u32) -> ReturnCode,
    /// `PhidgetMagnetometer_setDataInterval(PhidgetMagnetometerHandle ch, uint32_t)`, ms.
    pub set_data_interval: unsafe extern "system" fn(Handle, u32) -> ReturnCode,
    /// `PhidgetMagnetometer_resetCorrectionParameters(PhidgetMagnetometerHandle ch)`
    pub reset_correction_parameters: unsafe extern "system" fn(Handle) -> ReturnCode,
    /// `Phidget_getErrorDescription(PhidgetReturnCode errorCode, const char **errorString)`
    pub get_error_description:
        unsafe extern "system" fn(ReturnCode, *mut *const c_char) -> ReturnCode,
    /// `Phidget_getLibraryVersion(const char **libraryVersion)`
    pub get_library_version: unsafe extern "system" fn(*mut *const c_char) -> ReturnCode,
}

impl Api {
    /// The library's description of a return code, with the code's name and value.
    pub fn describe(&self, code: ReturnCode) -> String {
        let mut text: *const c_char = std::ptr::null();
        // SAFETY: the library writes a pointer to a static string (or nothing) into `text`.
        let status = unsafe { (self.get_error_description)(code, &mut text) };
        let description = if status == EPHIDGET_OK && !text.is_null() {
            // SAFETY: a NUL-terminated string owned by the library, valid for its lifetime.
            unsafe { CStr::from_ptr(text) }
                .to_string_lossy()
                .trim()
                .to_string()
        } else {
            String::from("no description")
        };
        format!("{description} ({} 0x{code:02x})", return_code_name(code))
    }

    /// The library's own version text (`Phidget_getLibraryVersion`), or why there is none.
    pub fn library_version(&self) -> String {
        let mut text: *const c_char = std::ptr::null();
        // SAFETY: the library writes a pointer to a static string into `text`.
        let status = unsafe { (self.get_library_version)(&mut text) };
        if status == EPHIDGET_OK && !text.is_null() {
            // SAFETY: a NUL-terminated string owned by the library, valid for its lifetime.
            unsafe { CStr::from_ptr(text) }
                .to_string_lossy()
                .trim()
                .to_string()
        } else {
            format!("unknown version ({})", self.describe(status))
        }
    }
}

/// A library that was loaded, by the name or path it was loaded from.
struct Loaded {
    name: String,
    api: Api,
}

/// Libraries loaded so far. They stay loaded: libphidget22 starts threads that would run in
/// unmapped code after an unload, and a second load of the same file returns the same copy anyway.
fn loaded() -> &'static Mutex<Vec<Loaded>> {
    static LOADED: OnceLock<Mutex<Vec<Loaded>>> = OnceLock::new();
    LOADED.get_or_init(|| Mutex::new(Vec::new()))
}

/// Why a library could not be used.
#[derive(Debug)]
pub enum LoadError {
    /// The loader could not open it (absent, wrong architecture...): the loader's message.
    Open(String),
    /// It opened but lacks a function this driver needs: not a (recent enough) phidget22.
    Symbol {
        /// The C function's name.
        symbol: &'static str,
        /// The loader's message.
        message: String,
    },
}

/// The library that `name`'s loading needed and the dynamic loader could not find, read from the
/// loader's message; None when the file itself was not found or the failure was another.
///
/// glibc's `dlopen` says `<file>: cannot open shared object file: <reason>` of the first file it
/// could not open: `name` itself (as given) when that is missing, the dependency's soname
/// (`libusb-1.0.so.0` for libphidget22) when the library was found but needs what is absent.
pub fn missing_dependency<'m>(name: &str, loader_message: &'m str) -> Option<&'m str> {
    let (file, _) = loader_message.split_once(": cannot open shared object file")?;
    let file = file.trim();
    (!file.is_empty() && file != name).then_some(file)
}

/// Loads `name` (a file name the dynamic loader searches for, or a path) and resolves every
/// function, or says why not.
pub fn load(name: &str) -> Result<Api, LoadError> {
    let mut cache = loaded().lock().unwrap_or_else(|e| e.into_inner());
    if let Some(hit) = cache.iter().find(|l| l.name == name) {
        return Ok(hit.api);
    }
    // SAFETY: loading runs the library's initialisers; libphidget22's are what its own
    // programs run. The library is leaked on purpose (see `loaded`).
    let library = unsafe { Library::new(name) }.map_err(|e| LoadError::Open(e.to_string()))?;
    let library: &'static Library = Box::leak(Box::new(library));
    let api = resolve(library)?;
    cache.push(Loaded {
        name: name.to_string(),
        api,
    });
    Ok(api)
}

fn resolve(library: &'static Library) -> Result<Api, LoadError> {
    macro_rules! get {
        ($name:literal) => {{
            // SAFETY: the type is the C prototype from the headers named in the module doc;
            // the library outlives every copy (it is never unloaded).
            match unsafe { library.get(concat!($name, "\0").as_bytes()) } {
                Ok(symbol) => *symbol,
                Err(e) => {
                    return Err(LoadError::Symbol {
                        symbol: $name,
                        message: e.to_string(),
                    })
                }
            }
        }};
    }
    Ok(Api {
        magnetometer_create: get!("PhidgetMagnetometer_create"),
        magnetometer_delete: get!("PhidgetMagnetometer_delete"),
        set_device_serial_number: get!("Phidget_setDeviceSerialNumber"),
        get_device_serial_number: get!("Phidget_getDeviceSerialNumber"),
        set_channel: get!("Phidget_setChannel"),
        set_hub_port: get!("Phidget_setHubPort"),
        set_on_attach_handler: get!("Phidget_setOnAttachHandler"),
        set_on_detach_handler: get!("Phidget_setOnDetachHandler"),
        set_on_error_handler: get!("Phidget_setOnErrorHandler"),
        set_on_magnetic_field_change_handler: get!(
            "PhidgetMagnetometer_setOnMagneticFieldChangeHandler"
        ),
        open_wait_for_attachment: get!("Phidget_openWaitForAttachment"),
        close: get!("Phidget_close"),
        get_min_data_interval: get!("PhidgetMagnetometer_getMinDataInterval"),
        get_max_data_interval: get!("PhidgetMagnetometer_getMaxDataInterval"),
        set_data_interval: get!("PhidgetMagnetometer_setDataInterval"),
        reset_correction_parameters: get!("PhidgetMagnetometer_resetCorrectionParameters"),
        get_error_description: get!("Phidget_getErrorDescription"),
        get_library_version: get!("Phidget_getLibraryVersion"),
    })
}
