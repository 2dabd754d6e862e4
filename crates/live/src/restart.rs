//! `[live] restart`: how `run` restarts a driver or tracker process that ends while the rig runs.
//! Exponential backoff: the first restart after `initial`, each one after it in a row twice as
//! long, never longer than `max`; after `attempts` restarts in a row the process is given up on.
//! A process that has run for `max` since it was last started has recovered: the next time it
//! ends counts as the first again, so a driver that fails once a day is never given up on.

use magtrack_core::error::Invalid;
use magtrack_core::units::Time;
use serde::Deserialize;
use std::time::{Duration, Instant};

/// The restart policy (`restart = { initial = "200 ms", max = "10 s", attempts = 5 }`).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Restart {
    /// The wait before the first restart in a row.
    #[serde(default = "default_initial")]
    pub initial: Time,
    /// The longest wait, and how long a process must run to count as recovered.
    #[serde(default = "default_max")]
    pub max: Time,
    /// Restarts in a row before the process is given up on (0: never restarted).
    #[serde(default = "default_attempts")]
    pub attempts: u32,
}

fn default_initial() -> Time {
    Time::new(0.2)
}

fn default_max() -> Time {
    Time::new(10.0)
}

fn default_attempts() -> u32 {
    5
}

impl Default for Restart {
    fn default() -> Self {
        Restart {
            initial: default_initial(),
            max: default_max(),
            attempts: default_attempts(),
        }
    }
}

impl Restart {
    /// Checks the times (an error names the key under `live.restart`).
    pub fn check(&self) -> Result<(), Invalid> {
        for (key, value) in [
            ("live.restart.initial", self.initial.si),
            ("live.restart.max", self.max.si),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(Invalid::new(key, format!("{value} s"), "must be positive"));
            }
        }
        if self.max.si < self.initial.si {
            return Err(Invalid::new(
                "live.restart.max",
                format!("{} s", self.max.si),
                format!(
                    "must be at least live.restart.initial ({} s)",
                    self.initial.si
                ),
            ));
        }
        Ok(())
    }

    fn max(&self) -> Duration {
        Duration::from_secs_f64(self.max.si)
    }
}

/// What to do about a process that just ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Start it again after this wait; the restart's number in the current row (1, 2, ...).
    Restart {
        /// The wait before starting it.
        after: Duration,
        /// This restart's number in the current row (1, 2, ...).
        in_a_row: u32,
    },
    /// It ended `in_a_row` times in a row (restarted every time but the last): no more.
    GiveUp {
        /// Times it ended in a row.
        in_a_row: u32,
    },
}

/// One supervised process's restart state.
#[derive(Debug, Clone)]
pub struct Backoff {
    policy: Restart,
    started: Instant,
    in_a_row: u32,
    /// Restarts over the whole run.
    pub restarts: u32,
}

impl Backoff {
    /// A process started at `now`.
    pub fn new(policy: Restart, now: Instant) -> Backoff {
        Backoff {
            policy,
            started: now,
            in_a_row: 0,
            restarts: 0,
        }
    }

    /// The process ended at `now`: restart it after a wait, or give up.
    pub fn ended(&mut self, now: Instant) -> Verdict {
        if now.duration_since(self.started) >= self.policy.max() {
            self.in_a_row = 0;
        }
        if self.in_a_row >= self.policy.attempts {
            return Verdict::GiveUp {
                in_a_row: self.in_a_row,
            };
        }
        let doubling = 2f64.powi(self.in_a_row.min(60) as i32);
        let after = (self.policy.initial.si * doubling).min(self.policy.max.si);
        self.in_a_row += 1;
        Verdict::Restart {
            after: Duration::from_secs_f64(after),
            in_a_row: self.in_a_row,
        }
    }

    /// Restarts in a row allowed.
    pub fn attempts(&self) -> u32 {
        self.policy.attempts
    }

    /// The process was started again at `now`.
    pub fn restarted(&mut self, now: Instant) {
        self.started = now;
        self.restarts += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(initial: f64, max: f64, attempts: u32) -> Restart {
        Restart {
            initial: Time::new(initial),
            max: Time::new(max),
            attempts,
        }
    }

    #[test]
    fn waits_double_up_to_the_max_then_the_process_is_given_up() {
        let t0 = Instant::now();
        let mut backoff = Backoff::new(policy(0.2, 1.0, 4), t0);
        let mut waits = Vec::new();
        let mut now = t0;
        loop {
            now += Duration::from_millis(10); // each start dies at once
            match backoff.ended(now) {
                Verdict::Restart { after, in_a_row } => {
                    assert_eq!(in_a_row as usize, waits.len() + 1);
                    waits.push(after.as_secs_f64());
                    now += after;
                    backoff.restarted(now);
                }
                Verdict::GiveUp { in_a_row } => {
                    assert_eq!(in_a_row, 4);
                    break;
                }
            }
        }
        assert_eq!(waits, [0.2, 0.4, 0.8, 1.0]);
        assert_eq!(backoff.restarts, 4);
    }

    #[test]
    fn a_process_that_ran_for_the_max_has_recovered() {
        let t0 = Instant::now();
        let mut backoff = Backoff::new(policy(0.2, 1.0, 2), t0);
        let mut now = t0;
        for _ in 0..10 {
            now += Duration::from_secs(1); // runs for max each time
            assert_eq!(
                backoff.ended(now),
                Verdict::Restart {
                    after: Duration::from_millis(200),
                    in_a_row: 1
                }
            );
            now += Duration::from_millis(200);
            backoff.restarted(now);
        }
        assert_eq!(backoff.restarts, 10);
    }

    #[test]
    fn no_attempts_means_never_restarted() {
        let t0 = Instant::now();
        let mut backoff = Backoff::new(policy(0.2, 1.0, 0), t0);
        assert_eq!(
            backoff.ended(t0 + Duration::from_secs(5)),
            Verdict::GiveUp { in_a_row: 0 }
        );
    }

    #[test]
    fn bad_times_are_refused_by_key() {
        let e = policy(0.0, 1.0, 1).check().unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.value.as_str()),
            ("live.restart.initial", "0 s")
        );
        let e = policy(2.0, 1.0, 1).check().unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.value.as_str()),
            ("live.restart.max", "1 s")
        );
        policy(0.2, 10.0, 5).check().unwrap();
    }
}
