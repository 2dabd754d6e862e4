//! One driver per sensor and one tracker per rig: a process takes its role with an advisory lock
//! (flock(2)) on a file named after the iceoryx2 domain, the rig and the role, and holds it for its
//! life. Two drivers of one sensor would interleave two sequences on one channel, and two trackers
//! would write to one CSV sink; the second is refused with the holder's pid, which the holder
//! writes into the file. The kernel releases the lock when its holder dies, however it dies, so a
//! killed driver or tracker never blocks the next one.
//!
//! A replay publishes every sensor's samples of its rig, so it takes every sensor's role, as a
//! driver does its own. A file a process writes for its life (a recording) is locked itself:
//! two recorders of one rig are fine, two writers of one file are not.

use crate::error::{CliError, Result};
use magtrack_core::Rig;
use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// What a process is to its rig.
#[derive(Debug, Clone, Copy)]
pub enum Role<'a> {
    /// The driver of the sensor of this id.
    Sensor(&'a str),
    /// The rig's tracker.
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

/// An exclusive flock on `file` without waiting: false when another open file holds one.
fn lock(file: &File, path: &Path) -> Result<bool> {
    // SAFETY: flock(2) on a descriptor the caller owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(CliError::runtime(format!(
            "cannot lock {}: {e}",
            path.display()
        )))
    }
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
    if !lock(&file, &path)? {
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

/// Takes every sensor's role on `rig` (what a replay of its recording publishes), or refuses at
/// the first sensor that has a driver; none is kept then.
pub fn take_sensors(rig: &Rig) -> Result<Vec<Held>> {
    rig.sensors
        .iter()
        .map(|s| take(rig, Role::Sensor(&s.id)))
        .collect()
}

/// Takes the file at `path` for writing by this process alone, for its life: opened (created
/// when absent, never truncated here) and locked, or refused (exit 2) naming the pid that
/// writes it. Take it before truncating, so that a second writer never destroys the first's.
pub fn take_file(path: &Path) -> Result<Held> {
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| CliError::from(crate::error::InputError::io(path, e)))?;
    if !lock(&file, path)? {
        let holder =
            flock_holder(&file).map_or("another process".to_string(), |pid| format!("pid {pid}"));
        return Err(CliError::Refused(format!(
            "{} is being written by {holder}: two writers never share one file; choose another --out",
            path.display()
        )));
    }
    Ok(Held { _file: file })
}

/// The pid holding a flock on `file`, from /proc/locks (Linux; None elsewhere): its lines read
/// "1: FLOCK  ADVISORY  WRITE <pid> <major>:<minor>:<inode> 0 EOF", device numbers in hex.
fn flock_holder(file: &File) -> Option<u32> {
    use std::os::unix::fs::MetadataExt;
    let meta = file.metadata().ok()?;
    let dev = meta.dev() as libc::dev_t;
    let id = format!(
        "{:02x}:{:02x}:{}",
        libc::major(dev),
        libc::minor(dev),
        meta.ino()
    );
    std::fs::read_to_string("/proc/locks")
        .ok()?
        .lines()
        .find_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            match fields.as_slice() {
                [_, "FLOCK", _, _, pid, at, ..] if *at == id => pid.parse().ok(),
                _ => None,
            }
        })
}
