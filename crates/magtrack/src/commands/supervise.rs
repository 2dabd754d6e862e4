//! `run`'s supervision of the processes it starts, every driver and the tracker: one that ends
//! while the rig runs is said at once and started again after a backoff (`[live] restart`), the
//! tracker with its sinks resumed (a CSV sink appends to what was written); one that keeps ending
//! is given up on. A driver started again begins its sequence numbers anew, which the tracker
//! recognises as a restart.

use magtrack_live::restart::{Backoff, Restart, Verdict};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// A process `run` keeps running.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Role {
    /// The driver of the sensor of this id (`magtrack sensor --id`).
    Driver(String),
    Tracker,
}

impl Role {
    fn name(&self) -> String {
        match self {
            Role::Driver(id) => format!("the driver of {id}"),
            Role::Tracker => "the tracker".to_string(),
        }
    }

    /// What its loss means for the rig.
    fn loss(&self) -> String {
        match self {
            Role::Driver(id) => {
                format!("sensor {id} is lost, the tracker goes on with the others")
            }
            Role::Tracker => "no poses without it: the run stops".to_string(),
        }
    }

    /// Its short name in the summary.
    pub fn label(&self) -> &str {
        match self {
            Role::Driver(id) => id,
            Role::Tracker => "tracker",
        }
    }
}

enum State {
    Running(Child),
    /// Ended; started again at this time.
    Waiting(Instant),
    GivenUp,
}

/// One supervised process.
pub struct Supervised {
    pub role: Role,
    state: State,
    backoff: Backoff,
}

/// How a process ended, for a person.
fn how(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit status {code}"),
        (None, Some(signal)) => format!("signal {signal}"),
        _ => status.to_string(),
    }
}

impl Supervised {
    /// `role`'s process, started by `start` (its first start: sinks fresh).
    pub fn start(
        role: Role,
        policy: Restart,
        start: &mut impl FnMut(&Role, bool) -> std::io::Result<Child>,
    ) -> std::io::Result<Supervised> {
        let child = start(&role, false)?;
        Ok(Supervised {
            role,
            state: State::Running(child),
            backoff: Backoff::new(policy, Instant::now()),
        })
    }

    /// Notices an end and restarts when its wait is over. `stopping` is read after an end is
    /// seen, so that an end that is part of the stop (Ctrl-C reaches every process of the
    /// terminal's group) is not taken for a failure.
    pub fn poll(
        &mut self,
        stopping: &dyn Fn() -> bool,
        start: &mut impl FnMut(&Role, bool) -> std::io::Result<Child>,
    ) {
        let now = Instant::now();
        match &mut self.state {
            State::Running(child) => {
                let status = match child.try_wait() {
                    Ok(Some(status)) => status,
                    Ok(None) => return,
                    Err(e) => {
                        magtrack_live::say!("magtrack run: {}: {e}", self.role.name());
                        return;
                    }
                };
                if stopping() {
                    return;
                }
                let (name, how) = (self.role.name(), how(status));
                match self.backoff.ended(now) {
                    Verdict::Restart { after, in_a_row } => {
                        magtrack_live::say!(
                            "magtrack run: {name} ended ({how}) while the rig ran; starting it again in {:.1} s (restart {in_a_row} in a row, at most {})",
                            after.as_secs_f64(),
                            self.backoff.attempts()
                        );
                        self.state = State::Waiting(now + after);
                    }
                    Verdict::GiveUp { in_a_row } => {
                        let times = match in_a_row {
                            0 => "and is not restarted (live.restart.attempts = 0)".to_string(),
                            n => format!("after {n} restart{} in a row", plural(n)),
                        };
                        magtrack_live::say!(
                            "magtrack run: {name} ended ({how}) while the rig ran, {times}: given up; {}",
                            self.role.loss()
                        );
                        self.state = State::GivenUp;
                    }
                }
            }
            State::Waiting(at) if now >= *at => match start(&self.role, true) {
                Ok(child) => {
                    magtrack_live::say!(
                        "magtrack run: started {} again (pid {})",
                        self.role.name(),
                        child.id()
                    );
                    self.backoff.restarted(now);
                    self.state = State::Running(child);
                }
                Err(e) => {
                    magtrack_live::say!(
                        "magtrack run: cannot start {} again: {e}",
                        self.role.name()
                    );
                    // Counted as an end of its own: the backoff grows, and gives up in time.
                    match self.backoff.ended(now) {
                        Verdict::Restart { after, .. } => self.state = State::Waiting(now + after),
                        Verdict::GiveUp { .. } => self.state = State::GivenUp,
                    }
                }
            },
            _ => {}
        }
    }

    pub fn given_up(&self) -> bool {
        matches!(self.state, State::GivenUp)
    }

    /// Restarts over the run.
    pub fn restarts(&self) -> u32 {
        self.backoff.restarts
    }

    /// Stops it (SIGTERM) and waits for it: how it ended, if it was running and did not end
    /// well.
    pub fn stop(&mut self) -> Option<String> {
        let State::Running(child) = &mut self.state else {
            return None;
        };
        // One that already ended (and was reaped by `poll` as the stop began) is not signalled:
        // its pid may be another process's by now. One that has not is a child until waited
        // for, so its pid is still its own.
        if !matches!(child.try_wait(), Ok(Some(_))) {
            // SAFETY: kill(2) on a child this process started and has not reaped.
            unsafe {
                libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
            }
        }
        match child.wait() {
            Ok(status) if status.success() => None,
            Ok(status) => Some(format!("{} ended with {}", self.role.name(), how(status))),
            Err(e) => Some(format!("{}: {e}", self.role.name())),
        }
    }
}

fn plural(n: u32) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}

/// How long `run`'s loop waits between looks at its processes: a restart is at most this late,
/// and a stop at most this slow to begin.
pub const POLL: Duration = Duration::from_millis(20);

/// `magtrack sensor --id ID` or `magtrack tracker` (with `--resume` when started again), on
/// `config` when given.
pub fn command(
    exe: &std::path::Path,
    config: Option<&std::path::Path>,
    role: &Role,
    again: bool,
) -> Command {
    let mut command = Command::new(exe);
    match role {
        Role::Driver(id) => {
            command.arg("sensor").arg("--id").arg(id);
        }
        Role::Tracker => {
            command.arg("tracker");
            if again {
                command.arg("--resume");
            }
        }
    }
    if let Some(config) = config {
        command.arg("--config").arg(config);
    }
    command
}
