//! What the serial tests share: a pseudo-terminal pair, the slave side standing in for the board's
//! port (opened by its path as /dev/ttyACM0 would be), the master side the board's end.
#![allow(dead_code)] // each test file uses its own part

use std::fs::File;
use std::io::Write;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::PathBuf;

/// A pty pair in raw mode.
pub struct Pty {
    /// The board's end: what the test writes, the driver reads.
    pub master: File,
    /// Held open so that the port stays up until the test drops it.
    pub slave: OwnedFd,
    /// The slave side's path, which the driver opens.
    pub path: PathBuf,
}

impl Pty {
    pub fn new() -> Pty {
        let (mut master, mut slave) = (-1, -1);
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: valid out-pointers; no termios or window size.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                name.as_mut_ptr(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
        // SAFETY: openpty returned two open descriptors we now own.
        let (master, slave) = unsafe { (File::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        // Raw from the start, so bytes are never cooked (CR to LF) before the driver opens it.
        // SAFETY: termios is plain data, filled by tcgetattr before use.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            assert_eq!(libc::tcgetattr(slave.as_raw_fd(), &mut t), 0);
            libc::cfmakeraw(&mut t);
            assert_eq!(libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t), 0);
        }
        // SAFETY: openpty wrote a NUL-terminated name.
        let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) };
        let path = PathBuf::from(path.to_str().unwrap());
        Pty {
            master,
            slave,
            path,
        }
    }

    /// Writes as the board would.
    pub fn write(&mut self, bytes: &[u8]) {
        self.master.write_all(bytes).unwrap();
    }
}
