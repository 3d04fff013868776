//! Fault injection: a service told `--fault FAULT` breaks itself on purpose at a chosen point,
//! so every row of the fault matrix (`docs/faults.md`) is a repeatable test — in lockstep too,
//! where a whole tracking run takes a tenth of a second and no outside timer could hit it.
//!
//! A fault fires at most once per process, at the first sample ≥ K it handles, and only in a
//! process that handled a sample before K in that tracking episode: a process restarted after
//! the fault joins the running episode at a later sample (or, in lockstep, at the very sample
//! the fault stopped), so it never fires again, and the test sees the restart resume the run.

use core::fmt;
use core::str::FromStr;
use std::time::Duration;

/// How long `stop@K` keeps the process stopped.
pub const STOP_FOR: Duration = Duration::from_secs(2);

/// What a process does to itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// Exit with [`FAULT_EXIT_CODE`] before the ports exist (before `ready`).
    ExitAtStart,
    /// Exit with [`FAULT_EXIT_CODE`] when sample `k` of the tracking episode arrives.
    ExitAt(u64),
    /// SIGKILL itself when sample `k` of the tracking episode arrives.
    KillAt(u64),
    /// SIGSTOP itself for [`STOP_FOR`] when sample `k` of the tracking episode arrives (a
    /// helper process sends the SIGCONT).
    StopAt(u64),
}

/// What `frsba up`'s supervisor tells each process it starts: how many times it was
/// restarted before (`frsba_launch::supervisor::RESTARTS_ENV`, the same name).
pub const RESTARTS_ENV: &str = "FRSBA_RESTARTS";

/// Exit code of an injected exit (distinct from a service's own error exit, 1).
pub const FAULT_EXIT_CODE: u8 = 3;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "--fault {value}: expected exit-at-start, exit@K, kill@K or stop@K (K: a sample of the tracking episode)"
)]
pub struct FaultParseError {
    value: String,
}

impl FromStr for Fault {
    type Err = FaultParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || FaultParseError {
            value: s.to_string(),
        };
        if s == "exit-at-start" {
            return Ok(Self::ExitAtStart);
        }
        let (what, k) = s.split_once('@').ok_or_else(bad)?;
        let k: u64 = k.parse().map_err(|_| bad())?;
        match what {
            "exit" => Ok(Self::ExitAt(k)),
            "kill" => Ok(Self::KillAt(k)),
            "stop" => Ok(Self::StopAt(k)),
            _ => Err(bad()),
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ExitAtStart => f.write_str("exit-at-start"),
            Self::ExitAt(k) => write!(f, "exit@{k}"),
            Self::KillAt(k) => write!(f, "kill@{k}"),
            Self::StopAt(k) => write!(f, "stop@{k}"),
        }
    }
}

/// The fault of one process, armed until it fired.
#[derive(Debug, Clone, Default)]
pub struct Injector {
    fault: Option<Fault>,
    /// The tracking episode this process is in and the first sample it handled there.
    first_seen: Option<(u64, u64)>,
    fired: bool,
    /// Sinks: the tracking episodes seen on the episode topic.
    tracking: std::collections::BTreeSet<u64>,
}

impl Injector {
    pub fn new(fault: Option<Fault>) -> Self {
        Self {
            fault,
            ..Self::default()
        }
    }

    /// The fault of a process's first start; none in a restart, which the launcher tells by
    /// [`RESTARTS_ENV`] (a restarted sink gets the history of the run, samples before the
    /// fault's, and would otherwise fire it again).
    pub fn for_this_start(fault: Option<Fault>) -> Self {
        let restarted = std::env::var(RESTARTS_ENV).is_ok_and(|n| n.trim() != "0");
        Self::new(fault.filter(|_| !restarted))
    }

    /// Before the ports exist: an `exit-at-start` fault ends the process here.
    pub fn at_start(&self, service: &str) {
        if self.fault == Some(Fault::ExitAtStart) {
            tracing::warn!(service, "injected fault exit-at-start");
            crate::logging::flush();
            std::process::exit(i32::from(FAULT_EXIT_CODE));
        }
    }

    /// The process handles sample `k` of `episode` (`tracking`: a tracking episode). Fires the
    /// fault at its sample (or the first one after it) when this process handled an earlier
    /// sample of the episode.
    pub fn at_sample(&mut self, service: &str, episode: u64, tracking: bool, k: u64) {
        let Some(fault) = self.fault.filter(|_| !self.fired) else {
            return;
        };
        if !tracking {
            return;
        }
        if self.first_seen.is_none_or(|(e, _)| e != episode) {
            self.first_seen = Some((episode, k));
        }
        let due = match fault {
            Fault::ExitAtStart => return,
            Fault::ExitAt(at) | Fault::KillAt(at) | Fault::StopAt(at) => at,
        };
        if k < due || self.first_seen.is_some_and(|(_, first)| first >= due) {
            return;
        }
        self.fired = true;
        tracing::warn!(service, episode, k, "injected fault {fault}");
        // The process ends abruptly now: the line first reaches the recording.
        crate::logging::flush();
        match fault {
            Fault::ExitAt(_) => std::process::exit(i32::from(FAULT_EXIT_CODE)),
            Fault::KillAt(_) => signal_self(rustix::process::Signal::KILL),
            Fault::StopAt(_) => {
                // Nobody can wake a stopped process from inside; a shell does it from outside.
                let pid = std::process::id();
                let cont = std::process::Command::new("sh")
                    .arg("-c")
                    .arg(format!(
                        "sleep {}; kill -CONT {pid}",
                        STOP_FOR.as_secs_f64()
                    ))
                    .stdin(std::process::Stdio::null())
                    .stdout(std::process::Stdio::null())
                    .stderr(std::process::Stdio::null())
                    .spawn();
                match cont {
                    Ok(_) => signal_self(rustix::process::Signal::STOP),
                    Err(e) => tracing::error!(service, "cannot inject stop: {e}"),
                }
            }
            Fault::ExitAtStart => {}
        }
    }
}

impl Injector {
    /// Sinks, which see every topic: note an episode as it arrives…
    pub fn note_episode(&mut self, e: &crate::EpisodeSample) {
        if self.fault.is_some() && e.is(crate::EpisodeKind::Tracking) {
            self.tracking.insert(e.header.episode);
        }
    }

    /// …and fire at measurement `k` of a tracking episode (see [`Injector::at_sample`]).
    pub fn at_measurement(&mut self, service: &str, episode: u64, k: u64) {
        let tracking = self.tracking.contains(&episode);
        self.at_sample(service, episode, tracking, k);
    }
}

fn signal_self(signal: rustix::process::Signal) {
    let _ = rustix::process::kill_process(rustix::process::getpid(), signal);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_parse_and_print_back() {
        for text in ["exit-at-start", "exit@600", "kill@0", "stop@12"] {
            let f: Fault = text.parse().unwrap();
            assert_eq!(f.to_string(), text);
        }
        for bad in [
            "",
            "kill",
            "kill@",
            "kill@x",
            "boom@3",
            "exit-at-start@1",
            "kill@-1",
        ] {
            let e = bad.parse::<Fault>().unwrap_err();
            assert!(e.to_string().contains(&format!("--fault {bad}:")), "{e}");
        }
    }

    #[test]
    fn a_fault_fires_only_in_a_process_that_was_there_before_its_sample() {
        // A process that joins at sample 7 or later (a restart) never fires a fault due at 7.
        let mut late = Injector::new(Some(Fault::ExitAt(7)));
        for k in 7..10 {
            late.at_sample("t", 1, true, k);
        }
        assert!(!late.fired);
        // Samples of other episodes and of non-tracking episodes do not count.
        let mut other = Injector::new(Some(Fault::ExitAt(7)));
        for k in 0..10 {
            other.at_sample("t", 1, false, k);
        }
        other.at_sample("t", 2, true, 0);
        for k in 7..9 {
            other.at_sample("t", 3, true, k);
        }
        assert!(!other.fired);
        assert_eq!(other.first_seen, Some((3, 7)));
    }
}
