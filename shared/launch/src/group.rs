//! Process groups: every child is the leader of its own group, and everything the supervisor
//! does to a child (signal, wait, reap) it does to the child's group.
//!
//! Why groups: a `command` runs under `sh -c`, and the shell may fork (pipes, `&&`, traps).
//! Signalling only the shell would leave its children running; signalling the group reaches
//! all of them. Own groups also mean that a Ctrl-C in the terminal, which the kernel sends to
//! the terminal's foreground group, reaches only the supervisor, which then stops the children
//! once each, in reverse start order, instead of every process getting SIGINT at the same time.
//!
//! Reaping: the supervisor makes itself a child subreaper (Linux `PR_SET_CHILD_SUBREAPER`), so a
//! grandchild orphaned by its shell is re-parented to the supervisor rather than to init, and
//! `waitpid(-pgid)` collects it. That is what lets "no process left, no zombie" be checked.

use std::io;
use std::process::{Child, Command, Stdio};

use nix::errno::Errno;
use nix::sys::signal::{Signal, killpg};
use nix::sys::wait::{WaitPidFlag, WaitStatus, waitpid};
use nix::unistd::Pid;

use crate::policy::Exit;

/// Make this process a child subreaper so orphaned grandchildren can be reaped. Process-wide
/// and permanent; harmless for a supervisor.
pub(crate) fn become_subreaper() -> Result<(), Errno> {
    nix::sys::prctl::set_child_subreaper(true)
}

/// Spawn `command` as the leader of a new process group, stdin from /dev/null. The caller
/// takes the pipes it configured; the `Child` handle is dropped without waiting (reaping is
/// done by [`reap_group`]).
pub(crate) fn spawn_in_group(command: &mut Command) -> io::Result<Child> {
    use std::os::unix::process::CommandExt;
    command.stdin(Stdio::null()).process_group(0).spawn()
}

/// Send `signal` to every process of group `pgid`. False if the group no longer exists.
pub(crate) fn signal_group(pgid: i32, signal: i32) -> bool {
    let Ok(signal) = Signal::try_from(signal) else {
        return false;
    };
    !matches!(killpg(Pid::from_raw(pgid), signal), Err(Errno::ESRCH))
}

/// Whether any process (a zombie included) is left in group `pgid`.
pub(crate) fn group_exists(pgid: i32) -> bool {
    !matches!(killpg(Pid::from_raw(pgid), None), Err(Errno::ESRCH))
}

/// Reap the members of group `pgid` that are our children and have ended; with `block`, wait
/// until none of our children is left in the group. Returns the leader's exit if it was reaped
/// in this call.
pub(crate) fn reap_group(pgid: i32, leader: i32, block: bool) -> Option<Exit> {
    let flags = if block {
        None
    } else {
        Some(WaitPidFlag::WNOHANG)
    };
    let mut leader_exit = None;
    loop {
        match waitpid(Pid::from_raw(-pgid), flags) {
            Ok(WaitStatus::Exited(pid, code)) => {
                if pid.as_raw() == leader {
                    leader_exit = Some(Exit::Code(code));
                }
            }
            Ok(WaitStatus::Signaled(pid, signal, _)) => {
                if pid.as_raw() == leader {
                    leader_exit = Some(Exit::Signal(signal as i32));
                }
            }
            Ok(WaitStatus::StillAlive) => break,
            // Stop/continue reports are not requested; keep collecting.
            Ok(_) => {}
            Err(Errno::EINTR) => {}
            Err(_) => break, // ECHILD: none of our children is left in the group.
        }
    }
    leader_exit
}

/// The signal's name for messages, e.g. `SIGTERM`.
pub(crate) fn signal_name(signal: i32) -> &'static str {
    Signal::try_from(signal).map_or("unknown signal", Signal::as_str)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_group_is_signalled_and_reaped_whole() {
        become_subreaper().unwrap();
        // The shell forks a sleep (not exec'd, since a command follows), then waits.
        let mut command = Command::new("sh");
        command.args(["-c", "sleep 30; echo never"]);
        command.stdout(Stdio::null());
        let child = spawn_in_group(&mut command).unwrap();
        let pgid = child.id() as i32;
        drop(child);
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(group_exists(pgid));
        assert_eq!(reap_group(pgid, pgid, false), None);
        assert!(signal_group(pgid, 15));
        let exit = reap_group(pgid, pgid, true);
        assert_eq!(exit, Some(Exit::Signal(15)));
        assert!(!group_exists(pgid), "sleep must be gone with its shell");
        assert!(!signal_group(pgid, 15));
    }

    #[test]
    fn exit_codes_are_read() {
        let mut command = Command::new("sh");
        command.args(["-c", "exit 7"]);
        let child = spawn_in_group(&mut command).unwrap();
        let pgid = child.id() as i32;
        drop(child);
        assert_eq!(reap_group(pgid, pgid, true), Some(Exit::Code(7)));
    }

    #[test]
    fn signal_names() {
        assert_eq!(signal_name(15), "SIGTERM");
        assert_eq!(signal_name(2), "SIGINT");
        assert_eq!(signal_name(0), "unknown signal");
    }
}
