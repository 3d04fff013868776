//! A real SIGTERM to the supervisor's process stops the run (its own test binary, since the
//! signal goes to the whole test process).
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::{Run, TempDir, assert_all_gone, wait_for_lines};
use frsba_launch::{RunEnd, StopSignal, install_signal_handlers};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

#[test]
fn sigterm_to_the_supervisor_stops_the_children_in_reverse_order() {
    let dir = TempDir::new("sigterm");
    let yaml = r#"
processes:
  first:
    command: "echo $$$$ > ${DIR}/first.pid; trap 'echo stop-first >> ${DIR}/events; exit 0' TERM; echo up >> ${DIR}/up; while true; do sleep 0.05; done"
  second:
    command: "echo $$$$ > ${DIR}/second.pid; trap 'echo stop-second >> ${DIR}/events; exit 0' TERM; echo up >> ${DIR}/up; while true; do sleep 0.05; done"
    depends_on:
      first:
        condition: process_started
"#;
    let stop = StopSignal::new();
    let guard = install_signal_handlers(&stop).unwrap();
    let up = dir.file("up");
    let sender = std::thread::spawn(move || {
        wait_for_lines(&up, 2, Duration::from_secs(20));
        // The children are in their own process groups: this reaches only the test process.
        kill(Pid::this(), Signal::SIGTERM).unwrap();
    });
    let out = Run {
        stop,
        ..Run::default()
    }
    .go(&dir, yaml);
    sender.join().unwrap();
    drop(guard);
    let report = out.result.unwrap();
    assert_eq!(report.end, RunEnd::Interrupted { signal: 15 });
    assert_eq!(report.exit_code(), 143);
    assert_eq!(
        dir.lines("events"),
        ["stop-second", "stop-first"],
        "{}",
        out.log
    );
    assert!(
        out.log.contains("[frsba-up] SIGTERM received: stopping"),
        "{}",
        out.log
    );
    assert_all_gone(&dir, &[]);
}
