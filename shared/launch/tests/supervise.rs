//! The supervisor on small real processes (`sh -c`): order, readiness, restarts, shutdown,
//! reaping, start failures and exit codes. Each test has its own directory (`${DIR}`) and a
//! watchdog; the processes record what happened in files there.
//!
//! In the YAML below `$$$$` is the shell's `$$` (process-compose's `$$` escape, twice).
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::{Run, TempDir, alive, assert_all_gone, wait_for_lines};
use frsba_launch::{Exit, LaunchError, RunEnd, StopSignal, SupervisorOptions};

fn lines_with(log: &str, prefix: &str) -> Vec<String> {
    log.lines()
        .filter(|l| l.starts_with(prefix))
        .map(str::to_string)
        .collect()
}

#[test]
fn starts_in_dependency_order_after_ready_lines_and_stops_in_reverse() {
    let dir = TempDir::new("order");
    // zeta <- mid <- alpha: the start order is the dependency order, not the name order.
    let yaml = r#"
processes:
  zeta:
    command: "echo $$$$ > ${DIR}/zeta.pid; trap 'echo stop-zeta >> ${DIR}/events; exit 0' TERM; sleep 0.3; echo zeta-ready >> ${DIR}/events; echo 'zeta is ready'; while true; do sleep 0.05; done"
    ready_log_line: "is ready"
  mid:
    command: "echo $$$$ > ${DIR}/mid.pid; trap 'echo stop-mid >> ${DIR}/events; exit 0' TERM; echo start-mid >> ${DIR}/events; echo mid-out; echo mid-err >&2; sleep 0.2; echo 'mid ready'; while true; do sleep 0.05; done"
    ready_log_line: "mid ready"
    depends_on:
      zeta:
        condition: process_log_ready
  alpha:
    command: "echo start-alpha >> ${DIR}/events; sleep 0.2; exit 0"
    depends_on:
      mid:
        condition: process_log_ready
    availability:
      exit_on_end: true
"#;
    let out = Run::default().go(&dir, yaml);
    let report = out.result.unwrap();
    assert_eq!(
        dir.lines("events"),
        [
            "zeta-ready",
            "start-mid",
            "start-alpha",
            "stop-mid",
            "stop-zeta"
        ],
        "{}",
        out.log
    );
    assert_eq!(
        report.end,
        RunEnd::ExitOnEnd {
            process: "alpha".into(),
            exit: Exit::Code(0)
        }
    );
    assert_eq!(report.exit_code(), 0, "{}", report.summary());
    assert_eq!(report.stop_order, ["mid", "zeta"]);
    let names: Vec<&str> = report.processes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["zeta", "mid", "alpha"]);
    // Every line of a child, stdout and stderr alike, carries its name.
    assert!(out.log.contains("\n[zeta] zeta is ready\n"), "{}", out.log);
    assert!(out.log.contains("\n[mid] mid-out\n"), "{}", out.log);
    assert!(out.log.contains("\n[mid] mid-err\n"), "{}", out.log);
    assert!(out.hook_ran && out.hook_saw_all_gone);
    let pids: Vec<u32> = report
        .processes
        .iter()
        .flat_map(|p| p.pids.clone())
        .collect();
    assert_eq!(pids.len(), 3);
    assert_all_gone(&dir, &pids);
}

#[test]
fn process_healthy_waits_for_the_exec_probe() {
    let dir = TempDir::new("healthy");
    let yaml = r#"
processes:
  slow:
    command: "echo $$$$ > ${DIR}/slow.pid; sleep 1; touch ${DIR}/flag; while true; do sleep 0.05; done"
    readiness_probe:
      exec:
        command: "test -e ${DIR}/flag"
      period_seconds: 1
      failure_threshold: 10
  after:
    command: "test -e ${DIR}/flag && echo flag-was-there >> ${DIR}/events"
    depends_on:
      slow:
        condition: process_healthy
    availability:
      restart: exit_on_failure
      exit_on_end: true
"#;
    let out = Run::default().go(&dir, yaml);
    let report = out.result.unwrap();
    assert_eq!(dir.lines("events"), ["flag-was-there"], "{}", out.log);
    assert_eq!(report.exit_code(), 0, "{}", report.summary());
    assert!(out.log.contains("`slow` is healthy"), "{}", out.log);
    assert!(out.elapsed >= Duration::from_secs(1));
    assert_all_gone(&dir, &[]);
}

#[test]
fn a_probe_that_keeps_failing_fails_the_start() {
    let dir = TempDir::new("probe-fails");
    let yaml = r#"
processes:
  sick:
    command: "echo $$$$ > ${DIR}/sick.pid; while true; do sleep 0.05; done"
    readiness_probe:
      exec:
        command: "exit 3"
      period_seconds: 1
      failure_threshold: 2
  needs-it:
    command: "echo never >> ${DIR}/events"
    depends_on:
      sick:
        condition: process_healthy
"#;
    let out = Run::default().go(&dir, yaml);
    let LaunchError::Start {
        process,
        cause,
        stopped,
        ..
    } = out.result.unwrap_err();
    assert_eq!(process, "sick");
    assert!(cause.contains("never became healthy"), "{cause}");
    assert!(
        cause.contains("failed 2 times in a row (last: exit status 3)"),
        "{cause}"
    );
    assert!(
        cause.contains("`needs-it` waits for process_healthy"),
        "{cause}"
    );
    assert_eq!(stopped, ["sick"]);
    assert!(dir.read("events").is_empty());
    assert_all_gone(&dir, &[]);
}

#[test]
fn on_failure_restarts_until_max_restarts_with_backoff() {
    let dir = TempDir::new("restart");
    let yaml = r#"
processes:
  flaky:
    command: "echo run >> ${DIR}/runs; exit 3"
    availability:
      restart: on_failure
      backoff_seconds: 1
      max_restarts: 2
"#;
    let out = Run::default().go(&dir, yaml);
    let report = out.result.unwrap();
    assert_eq!(dir.lines("runs").len(), 3, "{}", out.log);
    let flaky = &report.processes[0];
    assert_eq!((flaky.starts, flaky.restarts), (3, 2));
    assert_eq!(flaky.last_exit, Some(Exit::Code(3)));
    assert_eq!(report.end, RunEnd::AllEnded);
    assert_eq!(report.exit_code(), 1);
    assert_eq!(report.summary(), "run failed: `flaky` (exit status 3)");
    // Two backoffs of 1 s.
    assert!(out.elapsed >= Duration::from_secs(2), "{:?}", out.elapsed);
    assert!(out.log.contains("restart 1 of 2 in 1 s"), "{}", out.log);
    assert!(out.log.contains("restart 2 of 2 in 1 s"), "{}", out.log);
    assert_all_gone(&dir, &flaky.pids);
}

#[test]
fn on_failure_stops_restarting_after_a_success() {
    let dir = TempDir::new("restart-ok");
    let yaml = r#"
processes:
  second-time-lucky:
    command: "echo run >> ${DIR}/runs; if [ -e ${DIR}/once ]; then exit 0; fi; touch ${DIR}/once; exit 1"
    availability:
      restart: on_failure
      backoff_seconds: 0
  always:
    command: "echo run >> ${DIR}/always"
    availability:
      restart: always
      backoff_seconds: 0
      max_restarts: 3
"#;
    let out = Run::default().go(&dir, yaml);
    let report = out.result.unwrap();
    assert_eq!(dir.lines("runs").len(), 2, "{}", out.log);
    assert_eq!(dir.lines("always").len(), 4, "{}", out.log);
    assert_eq!(report.end, RunEnd::AllEnded);
    assert_eq!(report.exit_code(), 0, "{}", report.summary());
    assert_eq!(
        report.summary(),
        "run complete: every process ended with exit status 0"
    );
}

#[test]
fn a_stop_request_stops_everything_in_reverse_start_order() {
    let dir = TempDir::new("reverse");
    let yaml = r#"
processes:
  c0:
    command: "echo $$$$ > ${DIR}/c0.pid; trap 'echo stop-c0 >> ${DIR}/events; exit 0' TERM; echo up >> ${DIR}/up; while true; do sleep 0.05; done"
  b1:
    command: "echo $$$$ > ${DIR}/b1.pid; trap 'echo stop-b1 >> ${DIR}/events; exit 0' TERM; echo up >> ${DIR}/up; while true; do sleep 0.05; done"
    depends_on:
      c0:
        condition: process_started
  a2:
    command: "echo $$$$ > ${DIR}/a2.pid; trap 'echo stop-a2 >> ${DIR}/events; exit 0' TERM; echo up >> ${DIR}/up; while true; do sleep 0.05; done"
    depends_on:
      b1:
        condition: process_started
"#;
    let stop = StopSignal::new();
    let trigger = stop.clone();
    let up = dir.file("up");
    let waiter = std::thread::spawn(move || {
        wait_for_lines(&up, 3, Duration::from_secs(20));
        trigger.request(15);
    });
    let out = Run {
        stop,
        ..Run::default()
    }
    .go(&dir, yaml);
    waiter.join().unwrap();
    let report = out.result.unwrap();
    assert_eq!(
        dir.lines("events"),
        ["stop-a2", "stop-b1", "stop-c0"],
        "{}",
        out.log
    );
    assert_eq!(report.stop_order, ["a2", "b1", "c0"]);
    assert_eq!(report.end, RunEnd::Interrupted { signal: 15 });
    assert_eq!(report.exit_code(), 143);
    assert!(report.processes.iter().all(|p| p.stopped));
    assert_all_gone(&dir, &[]);
}

#[test]
fn a_process_ignoring_sigterm_is_killed_after_its_timeout() {
    let dir = TempDir::new("sigkill");
    let yaml = r#"
processes:
  stubborn:
    command: "echo $$$$ > ${DIR}/stubborn.pid; trap '' TERM; echo up >> ${DIR}/up; while true; do sleep 0.05; done"
    shutdown:
      signal: 15
      timeout_seconds: 1
"#;
    let stop = StopSignal::new();
    let trigger = stop.clone();
    let up = dir.file("up");
    let waiter = std::thread::spawn(move || {
        wait_for_lines(&up, 1, Duration::from_secs(20));
        trigger.request(2);
    });
    let out = Run {
        stop,
        ..Run::default()
    }
    .go(&dir, yaml);
    waiter.join().unwrap();
    let report = out.result.unwrap();
    assert_eq!(report.end, RunEnd::Interrupted { signal: 2 });
    assert_eq!(report.exit_code(), 130);
    assert_eq!(report.processes[0].last_exit, Some(Exit::Signal(9)));
    assert!(
        out.log
            .contains("`stubborn`: still running after 1 s: SIGKILL"),
        "{}",
        out.log
    );
    assert!(out.elapsed >= Duration::from_secs(1));
    assert_all_gone(&dir, &report.processes[0].pids);
}

#[test]
fn a_second_stop_request_skips_the_shutdown_timeout() {
    let dir = TempDir::new("hurry");
    let yaml = r#"
processes:
  stubborn:
    command: "echo $$$$ > ${DIR}/stubborn.pid; trap '' TERM; echo up >> ${DIR}/up; while true; do sleep 0.05; done"
    shutdown:
      timeout_seconds: 600
"#;
    let stop = StopSignal::new();
    let trigger = stop.clone();
    let up = dir.file("up");
    let waiter = std::thread::spawn(move || {
        wait_for_lines(&up, 1, Duration::from_secs(20));
        trigger.request(2);
        std::thread::sleep(Duration::from_millis(300));
        trigger.request(2);
    });
    let out = Run {
        stop,
        ..Run::default()
    }
    .go(&dir, yaml);
    waiter.join().unwrap();
    let report = out.result.unwrap();
    assert!(
        out.log.contains("`stubborn`: second stop request: SIGKILL"),
        "{}",
        out.log
    );
    assert_eq!(report.processes[0].last_exit, Some(Exit::Signal(9)));
    assert_all_gone(&dir, &report.processes[0].pids);
}

#[test]
fn grandchildren_and_orphans_are_reaped() {
    let dir = TempDir::new("reap");
    // `parent` waits on a background sleep; `leaver` exits and leaves its sleep behind.
    let yaml = r#"
processes:
  parent:
    command: "sleep 30 & echo $! > ${DIR}/gc1.pid; echo $$$$ > ${DIR}/parent.pid; wait"
  leaver:
    command: "sleep 30 & echo $! > ${DIR}/gc2.pid; exit 0"
  ender:
    command: "sleep 0.3"
    depends_on:
      parent:
        condition: process_started
      leaver:
        condition: process_completed_successfully
    availability:
      exit_on_end: true
"#;
    let out = Run::default().go(&dir, yaml);
    let report = out.result.unwrap();
    assert_eq!(report.exit_code(), 0, "{}\n{}", report.summary(), out.log);
    assert_eq!(dir.pids().len(), 3, "{}", out.log);
    // Start order leaver, parent, ender; both leftovers are stopped, in reverse.
    assert_eq!(report.stop_order, ["parent", "leaver"]);
    let pids: Vec<u32> = report
        .processes
        .iter()
        .flat_map(|p| p.pids.clone())
        .collect();
    assert!(
        out.hook_saw_all_gone,
        "the hook ran before everything was reaped"
    );
    // The sleeps die of SIGTERM; as the supervisor reaps them (subreaper), their groups are
    // seen to be gone and no SIGKILL is needed.
    assert!(!out.log.contains("s: SIGKILL"), "{}", out.log);
    assert_all_gone(&dir, &pids);
}

#[test]
fn a_missing_binary_is_named_and_what_started_is_stopped() {
    let dir = TempDir::new("missing");
    let yaml = r#"
processes:
  base:
    command: "echo $$$$ > ${DIR}/base.pid; echo ready; while true; do sleep 0.05; done"
    ready_log_line: ready
  broken:
    command: "${DIR}/bin/frsba-nothing --config x"
    depends_on:
      base:
        condition: process_log_ready
"#;
    let out = Run::default().go(&dir, yaml);
    let error = out.result.unwrap_err();
    let bin = format!("{}/bin/frsba-nothing", dir.path.display());
    let LaunchError::Start {
        process,
        command,
        cause,
        stopped,
    } = &error;
    assert_eq!(process, "broken");
    assert_eq!(command, &format!("{bin} --config x"));
    assert_eq!(cause, &format!("executable `{bin}` does not exist"));
    assert_eq!(stopped, &["base"]);
    assert!(
        error
            .to_string()
            .starts_with("cannot start `broken`: executable")
    );
    assert!(out.hook_ran && out.hook_saw_all_gone);
    assert_all_gone(&dir, &[]);
}

#[test]
fn a_missing_executable_without_shell_is_named() {
    let dir = TempDir::new("missing-exec");
    let yaml = r#"
processes:
  lonely:
    executable: no-such-frsba-program
    args: ["--a"]
"#;
    let out = Run::default().go(&dir, yaml);
    let LaunchError::Start {
        process,
        cause,
        stopped,
        command,
    } = out.result.unwrap_err();
    assert_eq!(process, "lonely");
    assert_eq!(command, "no-such-frsba-program --a");
    assert_eq!(
        cause,
        "executable `no-such-frsba-program` not found in PATH"
    );
    assert!(stopped.is_empty());
}

#[test]
fn a_service_that_exits_at_start_fails_the_start() {
    let dir = TempDir::new("exits");
    let yaml = r#"
processes:
  base:
    command: "echo $$$$ > ${DIR}/base.pid; echo up; while true; do sleep 0.05; done"
    ready_log_line: up
  dies:
    command: "echo starting; exit 1"
    ready_log_line: ready
    depends_on:
      base:
        # After base wrote its pid: stopped at once otherwise, it may never write it (CI).
        condition: process_log_ready
    availability:
      restart: on_failure
  needs:
    command: "echo never >> ${DIR}/events"
    depends_on:
      dies:
        condition: process_log_ready
"#;
    let out = Run::default().go(&dir, yaml);
    let LaunchError::Start {
        process,
        cause,
        stopped,
        command,
    } = out.result.unwrap_err();
    assert_eq!(process, "dies");
    assert_eq!(command, "echo starting; exit 1");
    assert_eq!(
        cause,
        "exited with exit status 1 before it was ready: `needs` waits for process_log_ready (a line containing \"ready\" not seen)"
    );
    assert_eq!(stopped, ["base"]);
    assert!(out.log.contains("[dies] starting"), "{}", out.log);
    assert!(
        !out.log.contains("restart 1"),
        "a start failure must not be retried"
    );
    assert!(dir.read("events").is_empty());
    assert_all_gone(&dir, &[]);
}

#[test]
fn a_readiness_timeout_fails_the_start() {
    let dir = TempDir::new("timeout");
    let yaml = r#"
processes:
  mute:
    command: "echo $$$$ > ${DIR}/mute.pid; while true; do sleep 0.05; done"
    ready_log_line: ready
  waiter:
    command: "echo never >> ${DIR}/events"
    depends_on:
      mute:
        condition: process_log_ready
"#;
    let out = Run {
        options: SupervisorOptions {
            ready_timeout_s: 1,
            ..SupervisorOptions::default()
        },
        ..Run::default()
    }
    .go(&dir, yaml);
    let LaunchError::Start {
        process,
        cause,
        stopped,
        ..
    } = out.result.unwrap_err();
    assert_eq!(process, "mute");
    assert_eq!(
        cause,
        "not ready after 1 s: `waiter` waits for process_log_ready (a line containing \"ready\")"
    );
    assert_eq!(stopped, ["mute"]);
    assert!(out.elapsed >= Duration::from_secs(1));
    assert!(dir.read("events").is_empty());
    assert_all_gone(&dir, &[]);
}

#[test]
fn a_completed_successfully_dependency_that_fails_fails_the_start() {
    let dir = TempDir::new("completed");
    let yaml = r#"
processes:
  migrate:
    command: "exit 5"
  app:
    command: "echo never >> ${DIR}/events"
    depends_on:
      migrate:
        condition: process_completed_successfully
"#;
    let out = Run::default().go(&dir, yaml);
    let LaunchError::Start { process, cause, .. } = out.result.unwrap_err();
    assert_eq!(process, "migrate");
    assert_eq!(
        cause,
        "completed with exit status 5, but `app` waits for process_completed_successfully"
    );
    assert!(dir.read("events").is_empty());
}

#[test]
fn exit_on_failure_ends_the_run_with_failure() {
    let dir = TempDir::new("exit-on-failure");
    let yaml = r#"
processes:
  steady:
    command: "echo $$$$ > ${DIR}/steady.pid; while true; do sleep 0.05; done"
  crasher:
    command: "sleep 0.3; exit 4"
    availability:
      restart: exit_on_failure
"#;
    let out = Run::default().go(&dir, yaml);
    let report = out.result.unwrap();
    assert_eq!(
        report.end,
        RunEnd::ExitOnFailure {
            process: "crasher".into(),
            exit: Exit::Code(4)
        }
    );
    assert_eq!(report.exit_code(), 1);
    assert_eq!(
        report.summary(),
        "run failed: `crasher` ended with exit status 4 (restart: exit_on_failure)"
    );
    assert_eq!(report.stop_order, ["steady"]);
    assert_all_gone(&dir, &[]);
}

#[test]
fn the_exit_on_end_process_decides_the_exit_code() {
    let dir = TempDir::new("exit-on-end");
    let yaml = r#"
processes:
  helper:
    command: "echo $$$$ > ${DIR}/helper.pid; while true; do sleep 0.05; done"
  ident:
    command: "sleep 0.2; exit 2"
    depends_on:
      helper:
        condition: process_started
    availability:
      exit_on_end: true
"#;
    let out = Run::default().go(&dir, yaml);
    let report = out.result.unwrap();
    assert_eq!(
        report.end,
        RunEnd::ExitOnEnd {
            process: "ident".into(),
            exit: Exit::Code(2)
        }
    );
    assert_eq!(report.exit_code(), 1);
    assert_eq!(
        report.summary(),
        "run failed: `ident` ended with exit status 2 (exit_on_end)"
    );
    assert!(report.processes[0].stopped);
    assert_all_gone(&dir, &[]);
}

#[test]
fn log_lines_stay_whole_and_prefixed() {
    let dir = TempDir::new("lines");
    let yaml = r#"
processes:
  chatty:
    command: "i=0; while [ $i -lt 300 ]; do echo out-$i-xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx; echo err-$i-yyyyyyyyyyyyyyyyyyyyyyyy >&2; i=$((i+1)); done"
  tail:
    command: "printf 'no newline at the end'"
"#;
    let out = Run::default().go(&dir, yaml);
    assert_eq!(out.result.unwrap().exit_code(), 0);
    let chatty = lines_with(&out.log, "[chatty] ");
    assert_eq!(chatty.len(), 600, "{}", out.log);
    let mut outs = 0;
    let mut errs = 0;
    for line in &chatty {
        let body = &line["[chatty] ".len()..];
        let (kind, rest) = body.split_once('-').unwrap();
        let (n, tail) = rest.split_once('-').unwrap();
        n.parse::<u32>().unwrap();
        match kind {
            "out" => {
                assert_eq!(tail, "x".repeat(32), "{line}");
                outs += 1;
            }
            "err" => {
                assert_eq!(tail, "y".repeat(24), "{line}");
                errs += 1;
            }
            _ => panic!("mangled line {line:?}"),
        }
    }
    assert_eq!((outs, errs), (300, 300));
    // Nothing else in the log carries a child's prefix in the middle of a line.
    for line in out.log.lines() {
        assert!(line.rfind("[chatty] ").is_none_or(|i| i == 0), "{line:?}");
    }
    assert!(
        out.log.contains("\n[tail] no newline at the end\n"),
        "{}",
        out.log
    );
}

#[test]
fn environment_working_dir_and_disabled() {
    let dir = TempDir::new("env");
    std::fs::create_dir_all(dir.file("wd")).unwrap();
    let yaml = r#"
environment:
  - "SHARED=from-file"
processes:
  show:
    command: "echo $SHARED $OWN $(pwd) >> ${DIR}/events"
    working_dir: "${DIR}/wd"
    environment:
      - "OWN=own-${DIR}"
  off:
    command: "echo never >> ${DIR}/events"
    disabled: true
"#;
    let out = Run::default().go(&dir, yaml);
    let report = out.result.unwrap();
    assert_eq!(report.processes.len(), 1);
    let wd = std::fs::canonicalize(dir.file("wd")).unwrap();
    assert_eq!(
        dir.lines("events"),
        [format!(
            "from-file own-{} {}",
            dir.path.display(),
            wd.display()
        )]
    );
}

#[test]
fn a_missing_working_dir_is_named() {
    let dir = TempDir::new("no-wd");
    let yaml = r#"
processes:
  lost:
    command: "true"
    working_dir: "${DIR}/nowhere"
"#;
    let out = Run::default().go(&dir, yaml);
    let LaunchError::Start { process, cause, .. } = out.result.unwrap_err();
    assert_eq!(process, "lost");
    assert_eq!(
        cause,
        format!(
            "working_dir `{}/nowhere` is not a directory",
            dir.path.display()
        )
    );
}

#[test]
fn a_stop_request_while_starting_stops_what_started() {
    let dir = TempDir::new("stop-starting");
    let yaml = r#"
processes:
  never-ready:
    command: "echo $$$$ > ${DIR}/nr.pid; echo up >> ${DIR}/up; while true; do sleep 0.05; done"
    ready_log_line: ready
  waiting:
    command: "echo never >> ${DIR}/events"
    depends_on:
      never-ready:
        condition: process_log_ready
"#;
    let stop = StopSignal::new();
    let trigger = stop.clone();
    let up = dir.file("up");
    let waiter = std::thread::spawn(move || {
        wait_for_lines(&up, 1, Duration::from_secs(20));
        trigger.request(15);
    });
    let out = Run {
        stop,
        ..Run::default()
    }
    .go(&dir, yaml);
    waiter.join().unwrap();
    let report = out.result.unwrap();
    assert_eq!(report.end, RunEnd::Interrupted { signal: 15 });
    assert_eq!(report.stop_order, ["never-ready"]);
    assert_eq!(report.processes[1].starts, 0);
    assert!(dir.read("events").is_empty());
    for pid in dir.pids() {
        assert!(!alive(pid));
    }
}

#[test]
fn a_bad_file_on_disk_is_reported_with_file_line_and_key() {
    let dir = TempDir::new("bad-file");
    let path = dir.file("process-compose.yaml");
    std::fs::write(
        &path,
        "version: \"0.5\"\nprocesses:\n  a:\n    command: x\n    depends_on:\n      b:\n        conditon: process_started\n  b:\n    command: y\n",
    )
    .unwrap();
    let message = frsba_launch::load(&path).unwrap_err().to_string();
    assert_eq!(
        message,
        format!(
            "{}:7:9: unknown key `processes.a.depends_on.b.conditon` (not in process-compose's schema); did you mean `condition`?",
            path.display()
        )
    );
}

#[test]
fn a_lone_command_is_the_process_itself_so_its_own_exit_is_reported() {
    use std::os::unix::fs::PermissionsExt;
    let dir = TempDir::new("exec");
    let script = dir.file("svc.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\necho $$ > {0}/svc.pid\ntrap 'exit 7' TERM\necho up >> {0}/up\nwhile true; do sleep 0.05; done\n",
            dir.path.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    let yaml = r#"
processes:
  svc:
    command: "${DIR}/svc.sh --some arg"
"#;
    let stop = StopSignal::new();
    let trigger = stop.clone();
    let up = dir.file("up");
    let waiter = std::thread::spawn(move || {
        wait_for_lines(&up, 1, Duration::from_secs(20));
        trigger.request(15);
    });
    let out = Run {
        stop,
        ..Run::default()
    }
    .go(&dir, yaml);
    waiter.join().unwrap();
    let report = out.result.unwrap();
    let svc = &report.processes[0];
    // The pid we spawned is the script's own (`exec`), and its trap's status is what we see.
    assert_eq!(dir.pids(), [svc.pids[0] as i32]);
    assert_eq!(svc.last_exit, Some(Exit::Code(7)), "{}", out.log);
    assert_all_gone(&dir, &svc.pids);
}
