//! `run`'s watch on its driver processes: a driver that exits while the rig runs is said at once
//! (its sensor is lost from then on, and the tracker goes on with the others), and the run then
//! fails, so that a rig that ran on fewer sensors than it started with never ends as a success.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// The drivers that exited before `run` stopped them, with how they ended.
#[derive(Clone)]
pub struct DriverWatch {
    /// `run`'s stop flag: once it is set (Ctrl-C reaches the drivers too, from the terminal's
    /// process group), a driver's end is part of the stop.
    stop: Arc<AtomicBool>,
    stopping: Arc<AtomicBool>,
    died: Arc<Mutex<Vec<String>>>,
}

impl DriverWatch {
    pub fn new(stop: &Arc<AtomicBool>) -> Self {
        DriverWatch {
            stop: Arc::clone(stop),
            stopping: Arc::default(),
            died: Arc::default(),
        }
    }

    /// Elsewhere than on Linux a driver's end is said only when `run` stops.
    #[cfg(not(target_os = "linux"))]
    pub fn watch(&self, _id: &str, _pid: u32) {}

    /// Watches the child `pid`, the driver of sensor `id`, from a thread of its own. It waits with
    /// `WNOWAIT`, so the child stays unreaped (its pid not reused) until `run` waits for it.
    #[cfg(target_os = "linux")]
    pub fn watch(&self, id: &str, pid: u32) {
        let (id, watch) = (id.to_owned(), self.clone());
        std::thread::spawn(move || {
            // SAFETY: waitid(2) on a child of this process, into a zeroed siginfo_t it owns.
            let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
            let waited = unsafe {
                libc::waitid(
                    libc::P_PID,
                    pid as libc::id_t,
                    &mut info,
                    libc::WEXITED | libc::WNOWAIT,
                )
            };
            let stopped =
                watch.stop.load(Ordering::SeqCst) || watch.stopping.load(Ordering::SeqCst);
            if waited != 0 || stopped {
                return;
            }
            // SAFETY: waitid filled `info` for an exited child: si_status is its field to read.
            let status = unsafe { info.si_status() };
            let how = match info.si_code {
                libc::CLD_EXITED => format!("exit status {status}"),
                _ => format!("signal {status}"),
            };
            magtrack_live::say!(
                "magtrack run: the driver of {id} ended ({how}) while the rig ran: sensor {id} is lost, the tracker goes on with the others"
            );
            watch.died.lock().unwrap().push(format!("{id} ({how})"));
        });
    }

    /// From now on the drivers are being stopped: their ends are not deaths.
    pub fn stopping(&self) {
        self.stopping.store(true, Ordering::SeqCst);
    }

    /// The drivers that ended on their own, as "id (how)".
    pub fn died(&self) -> Vec<String> {
        self.died.lock().unwrap().clone()
    }
}
