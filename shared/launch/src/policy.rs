//! What happens when a process ends: the `availability` section as a pure decision.
//!
//! Kept apart from the supervisor so that the rules (which exits count as failures, when the
//! restart budget is spent, which ending ends the whole run) are plain functions with tests,
//! and the supervisor only carries the decision out.

use std::fmt;

use serde::{Deserialize, Serialize};

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Exit {
    /// It exited with this status.
    Code(i32),
    /// It was killed by this signal.
    Signal(i32),
}

impl Exit {
    /// Success is exit status 0; death by a signal is a failure.
    pub fn success(self) -> bool {
        self == Exit::Code(0)
    }
}

impl fmt::Display for Exit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Exit::Code(code) => {
                write!(f, "exit status {code}")?;
                match code {
                    126 => write!(f, " (command not executable)"),
                    127 => write!(f, " (command not found)"),
                    _ => Ok(()),
                }
            }
            Exit::Signal(signal) => {
                let name = nix::sys::signal::Signal::try_from(signal)
                    .map_or("unknown signal", |s| s.as_str());
                write!(f, "killed by signal {signal} ({name})")
            }
        }
    }
}

/// `availability.restart`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Restart {
    /// Restart whatever the exit.
    Always,
    /// Restart after a failing exit.
    OnFailure,
    /// Never restart; a failing exit ends the whole run with failure.
    ExitOnFailure,
    /// Never restart.
    #[default]
    No,
}

/// `availability` as the supervisor uses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RestartPolicy {
    pub restart: Restart,
    /// Wait before a restart.
    pub backoff_s: u64,
    /// Restarts allowed in one run; 0 means no limit (as in process-compose).
    pub max_restarts: u32,
    /// When this process is done (and will not be restarted), the run ends.
    pub exit_on_end: bool,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self {
            restart: Restart::No,
            backoff_s: 1,
            max_restarts: 0,
            exit_on_end: false,
        }
    }
}

/// What to do after a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Start it again after this many seconds.
    Restart { delay_s: u64 },
    /// Leave it ended; the run goes on.
    Stay,
    /// It is done and it has `exit_on_end`: end the run; `success` is its exit's success.
    EndRun { success: bool },
    /// It failed under `exit_on_failure`: end the run with failure.
    FailRun,
}

impl RestartPolicy {
    /// Decide after `exit`, given how often this process was restarted already.
    pub fn decide(&self, exit: Exit, restarts_so_far: u32) -> Action {
        let wants_restart = match self.restart {
            Restart::Always => true,
            Restart::OnFailure => !exit.success(),
            Restart::ExitOnFailure | Restart::No => false,
        };
        let budget_left = self.max_restarts == 0 || restarts_so_far < self.max_restarts;
        if wants_restart && budget_left {
            return Action::Restart {
                delay_s: self.backoff_s,
            };
        }
        if self.restart == Restart::ExitOnFailure && !exit.success() {
            return Action::FailRun;
        }
        if self.exit_on_end {
            return Action::EndRun {
                success: exit.success(),
            };
        }
        Action::Stay
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(restart: Restart, max_restarts: u32, exit_on_end: bool) -> RestartPolicy {
        RestartPolicy {
            restart,
            backoff_s: 2,
            max_restarts,
            exit_on_end,
        }
    }

    const OK: Exit = Exit::Code(0);
    const FAIL: Exit = Exit::Code(3);
    const KILLED: Exit = Exit::Signal(9);

    #[test]
    fn on_failure_restarts_failures_until_the_budget_is_spent() {
        let p = policy(Restart::OnFailure, 2, false);
        assert_eq!(p.decide(FAIL, 0), Action::Restart { delay_s: 2 });
        assert_eq!(p.decide(KILLED, 1), Action::Restart { delay_s: 2 });
        assert_eq!(p.decide(FAIL, 2), Action::Stay);
        assert_eq!(p.decide(OK, 0), Action::Stay);
    }

    #[test]
    fn zero_max_restarts_means_unlimited() {
        let p = policy(Restart::Always, 0, false);
        assert_eq!(p.decide(OK, 1_000_000), Action::Restart { delay_s: 2 });
        assert_eq!(p.decide(FAIL, 7), Action::Restart { delay_s: 2 });
    }

    #[test]
    fn exit_on_failure_fails_the_run_only_on_failure() {
        let p = policy(Restart::ExitOnFailure, 0, false);
        assert_eq!(p.decide(FAIL, 0), Action::FailRun);
        assert_eq!(p.decide(KILLED, 0), Action::FailRun);
        assert_eq!(p.decide(OK, 0), Action::Stay);
        let p = policy(Restart::ExitOnFailure, 0, true);
        assert_eq!(p.decide(OK, 0), Action::EndRun { success: true });
        assert_eq!(p.decide(FAIL, 0), Action::FailRun);
    }

    #[test]
    fn exit_on_end_ends_the_run_once_no_restart_is_due() {
        let p = policy(Restart::OnFailure, 1, true);
        assert_eq!(p.decide(FAIL, 0), Action::Restart { delay_s: 2 });
        assert_eq!(p.decide(FAIL, 1), Action::EndRun { success: false });
        assert_eq!(p.decide(OK, 0), Action::EndRun { success: true });
        let p = policy(Restart::No, 0, true);
        assert_eq!(p.decide(KILLED, 0), Action::EndRun { success: false });
    }

    #[test]
    fn no_never_restarts() {
        let p = policy(Restart::No, 5, false);
        assert_eq!(p.decide(FAIL, 0), Action::Stay);
        assert_eq!(p.decide(OK, 0), Action::Stay);
    }

    #[test]
    fn exits_display_their_cause() {
        assert_eq!(Exit::Code(1).to_string(), "exit status 1");
        assert_eq!(
            Exit::Code(127).to_string(),
            "exit status 127 (command not found)"
        );
        assert_eq!(Exit::Signal(9).to_string(), "killed by signal 9 (SIGKILL)");
        assert!(Exit::Code(0).success());
        assert!(!Exit::Signal(15).success());
    }
}
