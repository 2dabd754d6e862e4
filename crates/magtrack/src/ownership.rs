//! One driver per sensor and one tracker per rig: a process takes its role with an advisory lock
//! (flock(2)) on a file named after the iceoryx2 domain, the rig and the role, and holds it for its
//! life. Two drivers of one sensor would interleave two sequences on one channel, and two trackers
//! would write to one CSV sink; the second is refused with the holder's pid, which the holder
//! writes into the file. The kernel releases the lock when its holder dies, however it dies, so a
//! killed driver or tracker never blocks the next one.

use crate::error::{CliError, Result};
use magtrack_core::Rig;
use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::PathBuf;

/// What a process is to its rig.
#[derive(Debug, Clone, Copy)]
pub enum Role<'a> {
    /// The driver of the sensor of this id.
    Sensor(&'a str),
    Tracker,
}

/// A role taken: held until dropped or the process ends. The lock belongs to the open file, and
/// Rust opens files close-on-exec, so child processes never inherit it.
#[derive(Debug)]
pub struct Held {
    _file: File,
}

/// Letters, digits, `-` and `_` kept, anything else `_`: as the rig's service names are made, so
/// rigs that share channels share locks.
fn safe(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// `/tmp/magtrack.<domain>.<rig>.sensor.<id>.lock` or `/tmp/magtrack.<domain>.<rig>.tracker.lock`
/// (the domain empty when it is iceoryx2's default). `/tmp` whatever the environment says
/// (`TMPDIR`, `XDG_RUNTIME_DIR`): the scope of iceoryx2's own files, so every process that meets
/// on the rig's channels meets on its locks. Names hold no `.`, so no two roles share a file.
fn path(rig: &Rig, role: Role) -> PathBuf {
    let domain = std::env::var(magtrack_ipc::DOMAIN_VAR).unwrap_or_default();
    let leaf = match role {
        Role::Sensor(id) => format!("sensor.{}", safe(id)),
        Role::Tracker => "tracker".to_string(),
    };
    PathBuf::from(format!(
        "/tmp/magtrack.{}.{}.{leaf}.lock",
        safe(&domain),
        safe(&rig.name)
    ))
}

/// Takes `role` on `rig` for this process, or refuses (exit 2) naming the rig, the role and the
/// pid that holds it.
pub fn take(rig: &Rig, role: Role) -> Result<Held> {
    let path = path(rig, role);
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(|e| CliError::runtime(format!("cannot open {}: {e}", path.display())))?;
    // SAFETY: flock(2) on a descriptor this function owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
            return Err(CliError::runtime(format!(
                "cannot lock {}: {e}",
                path.display()
            )));
        }
        let mut text = String::new();
        file.read_to_string(&mut text).ok();
        // Empty only in the instant between the holder's lock and its write.
        let holder = match text.trim().parse::<u32>() {
            Ok(pid) => format!("pid {pid}"),
            Err(_) => "another process".to_string(),
        };
        let what = match role {
            Role::Sensor(id) => format!(
                "sensor {id} of rig {} already has a driver ({holder}): one driver per sensor",
                rig.name
            ),
            Role::Tracker => format!(
                "rig {} already has a tracker ({holder}): one tracker per rig, so that two never write one sink",
                rig.name
            ),
        };
        return Err(CliError::Refused(format!(
            "{what}; stop it first (lock {})",
            path.display()
        )));
    }
    let written = file
        .set_len(0)
        .and_then(|()| file.rewind())
        .and_then(|()| writeln!(file, "{}", std::process::id()));
    written.map_err(|e| CliError::runtime(format!("cannot write {}: {e}", path.display())))?;
    Ok(Held { _file: file })
}
