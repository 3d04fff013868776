//! The supervisor behind `frsba up`: start the plan's processes in order, each once its
//! dependencies' conditions hold; forward their output line by line with a `[name] ` prefix;
//! restart them per `availability`; stop everything in reverse start order when the run ends,
//! on SIGINT/SIGTERM, or when starting fails; reap every child; then run the caller's hooks.
//!
//! One thread runs the loop below (it polls children with `waitpid(WNOHANG)` every
//! `poll_interval_ms` and wakes early on events); each child pipe has a reader thread, each
//! readiness probe a thread. Starting is sequential in plan order: process `i` is spawned when
//! the conditions of all its dependencies hold. While a process is awaited by a process not yet
//! started (for `process_started`, `process_healthy` or `process_log_ready`) and it exits, the
//! start fails at once, whatever its restart policy: a service that dies at start is reported,
//! not restarted in a loop.
//!
//! Stopping one process: its `shutdown.signal` goes to its process group (see [`crate::group`]),
//! then the supervisor waits up to `shutdown.timeout_seconds` for the group to be gone, then
//! sends SIGKILL and reaps what is left. A second SIGINT/SIGTERM while stopping skips the waits.

use std::fmt;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::compose::Condition;

/// The environment variable every started process gets: how many times it was restarted before
/// this start (`0` the first time).
pub const RESTARTS_ENV: &str = "FRSBA_RESTARTS";
use crate::group::{
    become_subreaper, group_exists, reap_group, signal_group, signal_name, spawn_in_group,
};
use crate::plan::{Plan, ProbeSpec, ProcessSpec, Program};
use crate::policy::{Action, Exit};

/// Where the children's prefixed lines and the supervisor's own messages go.
pub type LogSink = Arc<Mutex<Box<dyn Write + Send>>>;

/// A request to stop the run, shared with signal handlers (or with a test).
#[derive(Debug, Clone, Default)]
pub struct StopSignal {
    inner: Arc<StopInner>,
}

#[derive(Debug, Default)]
struct StopInner {
    requests: AtomicU32,
    signal: AtomicI32,
}

impl StopSignal {
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask the run to stop, as if `signal` had arrived. A second request while stopping makes
    /// the supervisor skip the remaining shutdown timeouts (SIGKILL at once).
    pub fn request(&self, signal: i32) {
        self.inner.signal.store(signal, Ordering::SeqCst);
        self.inner.requests.fetch_add(1, Ordering::SeqCst);
    }

    /// How many stop requests arrived.
    pub fn requests(&self) -> u32 {
        self.inner.requests.load(Ordering::SeqCst)
    }

    /// The signal of the last request, if any.
    pub fn signal(&self) -> Option<i32> {
        (self.requests() > 0).then(|| self.inner.signal.load(Ordering::SeqCst))
    }
}

/// Keeps SIGINT, SIGTERM and SIGHUP routed to a [`StopSignal`]; dropping it unregisters them.
pub struct SignalGuard {
    handle: signal_hook::iterator::Handle,
    thread: Option<JoinHandle<()>>,
}

impl fmt::Debug for SignalGuard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SignalGuard").finish_non_exhaustive()
    }
}

impl Drop for SignalGuard {
    fn drop(&mut self) {
        self.handle.close();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Route SIGINT, SIGTERM and SIGHUP to `stop` (through signal-hook's self-pipe and a thread,
/// so nothing runs inside a signal handler). Keep the guard alive for the whole run.
pub fn install_signal_handlers(stop: &StopSignal) -> std::io::Result<SignalGuard> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP])?;
    let handle = signals.handle();
    let stop = stop.clone();
    let thread = std::thread::Builder::new()
        .name("frsba-up-signals".into())
        .spawn(move || {
            for signal in signals.forever() {
                stop.request(signal);
            }
        })?;
    Ok(SignalGuard {
        handle,
        thread: Some(thread),
    })
}

/// Knobs of the supervisor that are not in the compose file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SupervisorOptions {
    /// How often children are polled when nothing else wakes the loop.
    pub poll_interval_ms: u64,
    /// How long a dependent waits for `process_log_ready` or `process_healthy` of a running
    /// dependency before the start fails.
    pub ready_timeout_s: u64,
    /// Prefix of the supervisor's own lines (`[frsba-up] ...`).
    pub own_name: String,
}

impl Default for SupervisorOptions {
    fn default() -> Self {
        Self {
            poll_interval_ms: 10,
            ready_timeout_s: 60,
            own_name: "frsba-up".into(),
        }
    }
}

/// How a run that got going ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunEnd {
    /// Every process ended and none is due to restart.
    AllEnded,
    /// A process with `exit_on_end` ended.
    ExitOnEnd { process: String, exit: Exit },
    /// A process with `restart: exit_on_failure` failed.
    ExitOnFailure { process: String, exit: Exit },
    /// A restart could not be spawned.
    RestartFailed { process: String, message: String },
    /// SIGINT/SIGTERM/SIGHUP (or a [`StopSignal`] request).
    Interrupted { signal: i32 },
}

/// What happened to one process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessReport {
    pub name: String,
    /// Times it was spawned.
    pub starts: u32,
    /// Of which restarts.
    pub restarts: u32,
    /// How its last run ended (None: never started).
    pub last_exit: Option<Exit>,
    /// Its last run was ended by the supervisor's shutdown.
    pub stopped: bool,
    /// Every pid it had (all reaped when the report is returned).
    pub pids: Vec<u32>,
    pub exit_on_end: bool,
}

/// The outcome of a run that got going.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunReport {
    pub end: RunEnd,
    /// In start order.
    pub processes: Vec<ProcessReport>,
    /// Names in the order they were stopped (reverse start order).
    pub stop_order: Vec<String>,
}

impl RunReport {
    /// Success: the run ended because an `exit_on_end` process ended with status 0 (or, when no
    /// process has `exit_on_end`, every process ended by itself with status 0), and nothing
    /// failed under `exit_on_failure` or was interrupted.
    pub fn success(&self) -> bool {
        match &self.end {
            RunEnd::ExitOnEnd { exit, .. } => exit.success(),
            RunEnd::AllEnded => self
                .processes
                .iter()
                .all(|p| p.last_exit.is_some_and(Exit::success) && !p.stopped),
            RunEnd::ExitOnFailure { .. }
            | RunEnd::RestartFailed { .. }
            | RunEnd::Interrupted { .. } => false,
        }
    }

    /// The process exit code for the run: 0 on success, 128 + signal when interrupted, else 1.
    pub fn exit_code(&self) -> i32 {
        match self.end {
            _ if self.success() => 0,
            RunEnd::Interrupted { signal } => 128 + signal,
            _ => 1,
        }
    }

    /// One line saying how the run ended and, on failure, which process failed how.
    pub fn summary(&self) -> String {
        match &self.end {
            RunEnd::ExitOnEnd { process, exit } if exit.success() => {
                format!("run complete: `{process}` ended with {exit} (exit_on_end)")
            }
            RunEnd::ExitOnEnd { process, exit } => {
                format!("run failed: `{process}` ended with {exit} (exit_on_end)")
            }
            RunEnd::ExitOnFailure { process, exit } => {
                format!("run failed: `{process}` ended with {exit} (restart: exit_on_failure)")
            }
            RunEnd::RestartFailed { process, message } => {
                format!("run failed: `{process}` could not be restarted: {message}")
            }
            RunEnd::Interrupted { signal } => {
                format!("run interrupted by {}", signal_name(*signal))
            }
            RunEnd::AllEnded => {
                let failed: Vec<String> = self
                    .processes
                    .iter()
                    .filter(|p| !p.last_exit.is_some_and(Exit::success) || p.stopped)
                    .map(|p| match p.last_exit {
                        Some(exit) => format!("`{}` ({exit})", p.name),
                        None => format!("`{}` (never ran)", p.name),
                    })
                    .collect();
                if failed.is_empty() {
                    "run complete: every process ended with exit status 0".to_string()
                } else {
                    format!("run failed: {}", failed.join(", "))
                }
            }
        }
    }
}

/// Why a run could not be started. Everything already started has been stopped and reaped
/// (and the hooks have run) when this is returned.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LaunchError {
    #[error("cannot start `{process}`: {cause}\n    command: {command}{}", stopped_note(.stopped))]
    Start {
        /// The process that failed.
        process: String,
        /// Its command line after substitution.
        command: String,
        /// What went wrong.
        cause: String,
        /// The processes that were stopped because of it, in stop order.
        stopped: Vec<String>,
    },
}

fn stopped_note(stopped: &[String]) -> String {
    if stopped.is_empty() {
        String::new()
    } else {
        format!("\n    stopped: {}", stopped.join(", "))
    }
}

/// Runs a [`Plan`]. See the module docs.
pub struct Supervisor {
    plan: Plan,
    options: SupervisorOptions,
    sink: LogSink,
    stop: StopSignal,
    hooks: Vec<Box<dyn FnOnce() + Send>>,
}

impl fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Supervisor")
            .field("plan", &self.plan)
            .field("options", &self.options)
            .field("hooks", &self.hooks.len())
            .finish_non_exhaustive()
    }
}

impl Supervisor {
    /// A supervisor that logs to stdout and stops only on [`StopSignal`] requests (install
    /// [`install_signal_handlers`] for Ctrl-C).
    pub fn new(plan: Plan) -> Self {
        Self {
            plan,
            options: SupervisorOptions::default(),
            sink: Arc::new(Mutex::new(Box::new(std::io::stdout()))),
            stop: StopSignal::new(),
            hooks: Vec::new(),
        }
    }

    #[must_use]
    pub fn with_options(mut self, options: SupervisorOptions) -> Self {
        self.options = options;
        self
    }

    /// Send log lines to `sink` instead of stdout.
    #[must_use]
    pub fn with_log_sink(mut self, sink: Box<dyn Write + Send>) -> Self {
        self.sink = Arc::new(Mutex::new(sink));
        self
    }

    /// Stop the run when `stop` is requested.
    #[must_use]
    pub fn with_stop_signal(mut self, stop: StopSignal) -> Self {
        self.stop = stop;
        self
    }

    /// Run `hook` after every child has been stopped and reaped, whatever the outcome (the
    /// place to remove shared memory). Hooks run in the order they were added.
    pub fn on_all_stopped(&mut self, hook: Box<dyn FnOnce() + Send>) {
        self.hooks.push(hook);
    }

    /// Start, supervise and stop the plan. Blocks until the run ends.
    ///
    /// Makes the calling process a child subreaper (Linux), process-wide and for good, so that
    /// grandchildren orphaned by a child's shell can be reaped: call it from the process that
    /// is the supervisor (`frsba up`), not from a process that manages other children itself.
    pub fn run(self) -> Result<RunReport, LaunchError> {
        let Supervisor {
            plan,
            options,
            sink,
            stop,
            hooks,
        } = self;
        let (events_tx, events_rx) = channel();
        let mut run = Run {
            procs: plan
                .processes()
                .iter()
                .map(|spec| Proc::new(spec.clone()))
                .collect(),
            options,
            sink,
            stop,
            events_tx,
            events_rx,
            readers: Vec::new(),
            readers_done: 0,
            probes: Vec::new(),
            starting: true,
        };
        if let Err(errno) = become_subreaper() {
            run.say(&format!(
                "cannot become a child subreaper ({errno}); orphaned grandchildren are left to init"
            ));
        }
        let result = run.start_and_supervise();
        if let Err(failure) = &result {
            run.say(&format!(
                "cannot start `{}`: {}",
                failure.process, failure.cause
            ));
        }
        let stop_order = run.stop_all();
        run.finish_threads();
        for hook in hooks {
            hook();
        }
        let processes = run.procs.iter().map(Proc::report).collect();
        match result {
            Ok(end) => Ok(RunReport {
                end,
                processes,
                stop_order,
            }),
            Err(failure) => Err(LaunchError::Start {
                process: failure.process,
                command: failure.command,
                cause: failure.cause,
                stopped: stop_order,
            }),
        }
    }
}

/// A start failure before it becomes a [`LaunchError`].
#[derive(Debug)]
struct StartFailure {
    process: String,
    command: String,
    cause: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    NotStarted,
    Running,
    Backoff { until: Instant },
    Done,
}

/// A process group we created and may still have to reap or kill.
#[derive(Debug, Clone, Copy)]
struct Group {
    pgid: i32,
    leader_reaped: bool,
}

#[derive(Debug)]
struct Proc {
    spec: ProcessSpec,
    state: State,
    starts: u32,
    restarts: u32,
    /// Latched over restarts: once seen, the condition holds.
    log_ready: bool,
    healthy: bool,
    /// The current run's probe gave up, with why.
    probe_failure: Option<String>,
    spawned_at: Option<Instant>,
    last_exit: Option<Exit>,
    stopped: bool,
    groups: Vec<Group>,
    pids: Vec<u32>,
    probe_cancel: Option<Arc<AtomicBool>>,
}

impl Proc {
    fn new(spec: ProcessSpec) -> Self {
        Self {
            spec,
            state: State::NotStarted,
            starts: 0,
            restarts: 0,
            log_ready: false,
            healthy: false,
            probe_failure: None,
            spawned_at: None,
            last_exit: None,
            stopped: false,
            groups: Vec::new(),
            pids: Vec::new(),
            probe_cancel: None,
        }
    }

    fn report(&self) -> ProcessReport {
        ProcessReport {
            name: self.spec.name.clone(),
            starts: self.starts,
            restarts: self.restarts,
            last_exit: self.last_exit,
            stopped: self.stopped,
            pids: self.pids.clone(),
            exit_on_end: self.spec.policy.exit_on_end,
        }
    }

    fn cancel_probe(&mut self) {
        if let Some(cancel) = self.probe_cancel.take() {
            cancel.store(true, Ordering::SeqCst);
        }
    }

    fn ready_text(&self) -> String {
        match &self.spec.ready_log_line {
            Some(line) => format!("a line containing {line:?}"),
            None => "a ready line".into(),
        }
    }
}

enum Event {
    LogReady {
        proc: usize,
    },
    Healthy {
        proc: usize,
        start: u32,
    },
    ProbeGaveUp {
        proc: usize,
        start: u32,
        why: String,
    },
    ReaderDone,
}

struct Run {
    procs: Vec<Proc>,
    options: SupervisorOptions,
    sink: LogSink,
    stop: StopSignal,
    events_tx: Sender<Event>,
    events_rx: Receiver<Event>,
    readers: Vec<JoinHandle<()>>,
    readers_done: usize,
    probes: Vec<JoinHandle<()>>,
    /// Not every process has been spawned yet.
    starting: bool,
}

/// How a dependency stands for its dependent.
enum DepState {
    Met,
    Waiting,
    Failed(StartFailure),
}

impl Run {
    fn poll(&self) -> Duration {
        Duration::from_millis(self.options.poll_interval_ms.max(1))
    }

    fn say(&self, message: &str) {
        let line = format!("[{}] {message}\n", self.options.own_name);
        if let Ok(mut sink) = self.sink.lock() {
            let _ = sink.write_all(line.as_bytes());
            let _ = sink.flush();
        }
    }

    fn start_and_supervise(&mut self) -> Result<RunEnd, StartFailure> {
        for i in 0..self.procs.len() {
            loop {
                if let Some(end) = self.pump()? {
                    return Ok(end);
                }
                match self.dependencies(i) {
                    DepState::Met => break,
                    DepState::Waiting => self.wait(),
                    DepState::Failed(failure) => return Err(failure),
                }
            }
            self.preflight(i)?;
            if let Err(cause) = self.spawn(i) {
                return Err(self.failure(i, cause));
            }
        }
        self.starting = false;
        loop {
            if let Some(end) = self.pump()? {
                return Ok(end);
            }
            if self.procs.iter().all(|p| p.state == State::Done) {
                return Ok(RunEnd::AllEnded);
            }
            self.wait();
        }
    }

    fn failure(&self, i: usize, cause: String) -> StartFailure {
        StartFailure {
            process: self.procs[i].spec.name.clone(),
            command: self.procs[i].spec.program.display(),
            cause,
        }
    }

    /// Block until an event arrives or a poll interval passes.
    fn wait(&mut self) {
        match self.events_rx.recv_timeout(self.poll()) {
            Ok(event) => self.handle(event),
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {}
        }
    }

    fn handle(&mut self, event: Event) {
        match event {
            Event::LogReady { proc } => self.procs[proc].log_ready = true,
            Event::Healthy { proc, start } => {
                if self.procs[proc].starts == start {
                    self.procs[proc].healthy = true;
                    let name = self.procs[proc].spec.name.clone();
                    self.say(&format!("`{name}` is healthy (readiness probe)"));
                }
            }
            Event::ProbeGaveUp { proc, start, why } => {
                if self.procs[proc].starts == start {
                    self.procs[proc].probe_failure = Some(why);
                }
            }
            Event::ReaderDone => self.readers_done += 1,
        }
    }

    /// Handle stop requests, events, exits and due restarts. `Some` ends the run.
    fn pump(&mut self) -> Result<Option<RunEnd>, StartFailure> {
        if let Some(signal) = self.stop.signal() {
            self.say(&format!("{} received: stopping", signal_name(signal)));
            return Ok(Some(RunEnd::Interrupted { signal }));
        }
        while let Ok(event) = self.events_rx.try_recv() {
            self.handle(event);
        }
        for i in 0..self.procs.len() {
            if self.procs[i].state != State::Running {
                continue;
            }
            let Some(exit) = self.reap_current(i) else {
                continue;
            };
            if let Some(end) = self.on_exit(i, exit)? {
                return Ok(Some(end));
            }
        }
        let now = Instant::now();
        for i in 0..self.procs.len() {
            let State::Backoff { until } = self.procs[i].state else {
                continue;
            };
            if now < until {
                continue;
            }
            self.procs[i].restarts += 1;
            if let Err(message) = self.spawn(i) {
                self.procs[i].state = State::Done;
                if self.starting {
                    return Err(self.failure(i, format!("restart failed: {message}")));
                }
                return Ok(Some(RunEnd::RestartFailed {
                    process: self.procs[i].spec.name.clone(),
                    message,
                }));
            }
        }
        Ok(None)
    }

    /// Reap process `i`'s groups; its current leader's exit if it ended.
    fn reap_current(&mut self, i: usize) -> Option<Exit> {
        let mut exit = None;
        for group in &mut self.procs[i].groups {
            if let Some(e) = reap_group(group.pgid, group.pgid, false) {
                group.leader_reaped = true;
                exit = Some(e);
            }
        }
        // Only the newest group's leader is the running process; older ones were reaped before.
        exit
    }

    fn on_exit(&mut self, i: usize, exit: Exit) -> Result<Option<RunEnd>, StartFailure> {
        let name = self.procs[i].spec.name.clone();
        self.procs[i].last_exit = Some(exit);
        self.procs[i].cancel_probe();
        if self.starting
            && let Some((dependent, condition)) = self.awaited_readiness(i)
        {
            let proc = &self.procs[i];
            let missing = match condition {
                Condition::ProcessLogReady => format!(" ({} not seen)", proc.ready_text()),
                _ => String::new(),
            };
            self.procs[i].state = State::Done;
            return Err(self.failure(
                    i,
                    format!(
                        "exited with {exit} before it was ready: `{dependent}` waits for {condition}{missing}"
                    ),
                ));
        }
        let action = self.procs[i]
            .spec
            .policy
            .decide(exit, self.procs[i].restarts);
        match action {
            Action::Restart { delay_s } => {
                let max = self.procs[i].spec.policy.max_restarts;
                let of = if max == 0 {
                    String::new()
                } else {
                    format!(" of {max}")
                };
                self.say(&format!(
                    "`{name}` ended with {exit}; restart {}{of} in {delay_s} s",
                    self.procs[i].restarts + 1
                ));
                self.procs[i].state = State::Backoff {
                    until: Instant::now() + Duration::from_secs(delay_s),
                };
                Ok(None)
            }
            Action::Stay => {
                self.say(&format!("`{name}` ended with {exit}"));
                self.procs[i].state = State::Done;
                Ok(None)
            }
            Action::EndRun { .. } => {
                self.say(&format!(
                    "`{name}` ended with {exit}; exit_on_end: ending the run"
                ));
                self.procs[i].state = State::Done;
                Ok(Some(RunEnd::ExitOnEnd {
                    process: name,
                    exit,
                }))
            }
            Action::FailRun => {
                self.say(&format!(
                    "`{name}` ended with {exit}; restart: exit_on_failure: ending the run"
                ));
                self.procs[i].state = State::Done;
                Ok(Some(RunEnd::ExitOnFailure {
                    process: name,
                    exit,
                }))
            }
        }
    }

    /// A process not yet started that waits for `i` to be started, healthy or log-ready,
    /// and whose condition does not hold yet.
    fn awaited_readiness(&self, i: usize) -> Option<(String, Condition)> {
        let dep = &self.procs[i];
        self.procs
            .iter()
            .filter(|p| p.state == State::NotStarted)
            .find_map(|p| {
                p.spec.depends_on.iter().find_map(|&(k, condition)| {
                    let unmet = k == i
                        && match condition {
                            Condition::ProcessStarted => dep.starts == 0,
                            Condition::ProcessHealthy => !dep.healthy,
                            Condition::ProcessLogReady => !dep.log_ready,
                            Condition::ProcessCompleted
                            | Condition::ProcessCompletedSuccessfully => false,
                        };
                    unmet.then(|| (p.spec.name.clone(), condition))
                })
            })
    }

    /// Whether process `i` may start now.
    fn dependencies(&self, i: usize) -> DepState {
        let dependent = &self.procs[i].spec.name;
        let timeout = Duration::from_secs(self.options.ready_timeout_s);
        for &(k, condition) in &self.procs[i].spec.depends_on {
            let dep = &self.procs[k];
            let fail = |cause: String| DepState::Failed(self.failure(k, cause));
            let timed_out = dep.state == State::Running
                && dep.spawned_at.is_some_and(|t| t.elapsed() >= timeout);
            match condition {
                Condition::ProcessStarted => {
                    if dep.starts == 0 {
                        return DepState::Waiting;
                    }
                }
                Condition::ProcessLogReady | Condition::ProcessHealthy => {
                    let ready = if condition == Condition::ProcessLogReady {
                        dep.log_ready
                    } else {
                        dep.healthy
                    };
                    if ready {
                        continue;
                    }
                    let what = if condition == Condition::ProcessLogReady {
                        dep.ready_text()
                    } else {
                        "its readiness probe to succeed".into()
                    };
                    if let Some(why) = &dep.probe_failure
                        && condition == Condition::ProcessHealthy
                    {
                        return fail(format!(
                            "never became healthy: {why}; `{dependent}` waits for {condition}"
                        ));
                    }
                    if let Some(exit) = dep.last_exit
                        && dep.state != State::Running
                    {
                        return fail(format!(
                            "exited with {exit} before it was ready: `{dependent}` waits for {condition}"
                        ));
                    }
                    if timed_out {
                        return fail(format!(
                            "not ready after {} s: `{dependent}` waits for {condition} ({what})",
                            self.options.ready_timeout_s
                        ));
                    }
                    return DepState::Waiting;
                }
                Condition::ProcessCompleted | Condition::ProcessCompletedSuccessfully => {
                    if dep.state != State::Done {
                        return DepState::Waiting;
                    }
                    if condition == Condition::ProcessCompletedSuccessfully {
                        match dep.last_exit {
                            Some(exit) if exit.success() => {}
                            Some(exit) => {
                                return fail(format!(
                                    "completed with {exit}, but `{dependent}` waits for {condition}"
                                ));
                            }
                            None => return DepState::Waiting,
                        }
                    }
                }
            }
        }
        DepState::Met
    }

    /// Checks before spawning process `i` for the first time.
    fn preflight(&self, i: usize) -> Result<(), StartFailure> {
        let spec = &self.procs[i].spec;
        if let Some(dir) = &spec.working_dir
            && !dir.is_dir()
        {
            return Err(self.failure(
                i,
                format!("working_dir `{}` is not a directory", dir.display()),
            ));
        }
        match spec.missing_program() {
            Some(cause) => Err(self.failure(i, cause)),
            None => Ok(()),
        }
    }

    /// Spawn process `i` with reader threads (and a probe thread if it needs one).
    fn spawn(&mut self, i: usize) -> Result<(), String> {
        let spec = &self.procs[i].spec;
        let mut command = match &spec.program {
            Program::Shell { command } => {
                let mut c = Command::new("sh");
                c.arg("-c").arg(Program::shell_script(command));
                c
            }
            Program::Exec { executable, args } => {
                let mut c = Command::new(executable);
                c.args(args);
                c
            }
        };
        if let Some(dir) = &spec.working_dir {
            command.current_dir(dir);
        }
        apply_environment(&mut command, &spec.environment);
        // How many times this process was restarted before this start: a service can tell a
        // restart from its first start (an injected fault is armed only in the first).
        command.env(RESTARTS_ENV, self.procs[i].restarts.to_string());
        command.stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut child = spawn_in_group(&mut command).map_err(|e| format!("spawn failed: {e}"))?;
        let pid = child.id();
        let stdout = child.stdout.take();
        let stderr = child.stderr.take();
        // Reaping goes through `waitpid(-pgid)`; the handle is not needed.
        drop(child);

        let name = spec.name.clone();
        let ready = spec.ready_log_line.clone();
        let readiness = spec.readiness.clone();
        let environment = spec.environment.clone();
        let proc = &mut self.procs[i];
        proc.starts += 1;
        proc.state = State::Running;
        proc.spawned_at = Some(Instant::now());
        proc.probe_failure = None;
        proc.stopped = false;
        proc.pids.push(pid);
        let pgid = i32::try_from(pid).map_err(|_| format!("pid {pid} out of range"))?;
        proc.groups.push(Group {
            pgid,
            leader_reaped: false,
        });
        let start = proc.starts;
        let needs_probe = !proc.healthy;
        let restart_note = if proc.restarts > 0 {
            format!(" (restart {})", proc.restarts)
        } else {
            String::new()
        };
        self.say(&format!("started `{name}` (pid {pid}){restart_note}"));

        for (pipe, stream) in [
            (stdout.map(|p| Box::new(p) as Box<dyn Read + Send>), "out"),
            (stderr.map(|p| Box::new(p) as Box<dyn Read + Send>), "err"),
        ] {
            let Some(pipe) = pipe else { continue };
            let reader = LineReader {
                prefix: format!("[{name}] "),
                ready: ready.clone(),
                proc: i,
                events: self.events_tx.clone(),
                sink: Arc::clone(&self.sink),
            };
            let handle = std::thread::Builder::new()
                .name(format!("log-{name}-{stream}"))
                .spawn(move || reader.run(pipe))
                .map_err(|e| format!("cannot start a log thread: {e}"))?;
            self.readers.push(handle);
        }

        if let (Some(probe), true) = (readiness, needs_probe) {
            let cancel = Arc::new(AtomicBool::new(false));
            self.procs[i].probe_cancel = Some(Arc::clone(&cancel));
            let prober = Prober {
                probe,
                environment,
                proc: i,
                start,
                events: self.events_tx.clone(),
                cancel,
                poll: self.poll(),
            };
            let handle = std::thread::Builder::new()
                .name(format!("probe-{name}"))
                .spawn(move || prober.run())
                .map_err(|e| format!("cannot start a probe thread: {e}"))?;
            self.probes.push(handle);
        }
        Ok(())
    }

    /// Stop every process in reverse start order; returns the names in stop order.
    fn stop_all(&mut self) -> Vec<String> {
        let requests_at_start = self.stop.requests();
        let mut stop_order = Vec::new();
        for i in (0..self.procs.len()).rev() {
            self.procs[i].cancel_probe();
            if matches!(self.procs[i].state, State::Backoff { .. }) {
                self.procs[i].state = State::Done;
            }
            if let Some(exit) = self.reap_current(i) {
                // It ended by itself after the loop last looked.
                self.procs[i].last_exit = Some(exit);
                self.procs[i].state = State::Done;
            }
            let live: Vec<usize> = (0..self.procs[i].groups.len())
                .filter(|&g| {
                    let group = self.procs[i].groups[g];
                    !group.leader_reaped || group_exists(group.pgid)
                })
                .collect();
            if live.is_empty() {
                continue;
            }
            let name = self.procs[i].spec.name.clone();
            let shutdown = self.procs[i].spec.shutdown;
            stop_order.push(name.clone());
            self.say(&format!(
                "stopping `{name}` ({}, SIGKILL after {} s)",
                signal_name(shutdown.signal),
                shutdown.timeout_s
            ));
            for &g in &live {
                signal_group(self.procs[i].groups[g].pgid, shutdown.signal);
            }
            let deadline = Instant::now() + Duration::from_secs(shutdown.timeout_s);
            loop {
                let mut all_gone = true;
                for &g in &live {
                    let group = &mut self.procs[i].groups[g];
                    if let Some(exit) = reap_group(group.pgid, group.pgid, false) {
                        group.leader_reaped = true;
                        self.procs[i].last_exit = Some(exit);
                        self.procs[i].stopped = true;
                    }
                    let group = self.procs[i].groups[g];
                    if !group.leader_reaped || group_exists(group.pgid) {
                        all_gone = false;
                    }
                }
                if all_gone {
                    break;
                }
                let hurried = self.stop.requests() > requests_at_start;
                if hurried || Instant::now() >= deadline {
                    let why = if hurried {
                        "second stop request".to_string()
                    } else {
                        format!("still running after {} s", shutdown.timeout_s)
                    };
                    self.say(&format!("`{name}`: {why}: SIGKILL"));
                    for &g in &live {
                        let pgid = self.procs[i].groups[g].pgid;
                        signal_group(pgid, 9);
                        if let Some(exit) = reap_group(pgid, pgid, true) {
                            self.procs[i].last_exit = Some(exit);
                            self.procs[i].stopped = true;
                        }
                        self.procs[i].groups[g].leader_reaped = true;
                    }
                    break;
                }
                std::thread::sleep(self.poll());
            }
            if self.procs[i].state == State::Running {
                self.procs[i].state = State::Done;
            }
            let exit = self.procs[i]
                .last_exit
                .map_or_else(|| "gone".to_string(), |e| e.to_string());
            self.say(&format!("stopped `{name}` ({exit})"));
        }
        stop_order
    }

    /// Join probe threads; wait (bounded) for the log readers to reach end of file.
    fn finish_threads(&mut self) {
        for probe in self.probes.drain(..) {
            let _ = probe.join();
        }
        let deadline = Instant::now() + Duration::from_secs(2);
        while self.readers_done < self.readers.len() && Instant::now() < deadline {
            if let Ok(event) = self.events_rx.recv_timeout(self.poll()) {
                self.handle(event);
            }
        }
        let readers = std::mem::take(&mut self.readers);
        let total = readers.len();
        if self.readers_done >= total {
            for reader in readers {
                let _ = reader.join();
            }
        } else {
            // A process that left its group still holds a pipe: leave its reader behind.
            self.say(&format!(
                "{} log pipe(s) still open after every process stopped; not waiting for them",
                total - self.readers_done
            ));
        }
    }
}

/// Copies one child pipe to the sink, line by line, prefixed; reports the ready line once.
struct LineReader {
    prefix: String,
    ready: Option<String>,
    proc: usize,
    events: Sender<Event>,
    sink: LogSink,
}

impl LineReader {
    fn run(self, pipe: Box<dyn Read + Send>) {
        let mut reader = BufReader::new(pipe);
        let mut line = Vec::with_capacity(256);
        let mut out = Vec::with_capacity(256);
        let mut ready_sent = false;
        loop {
            line.clear();
            match reader.read_until(b'\n', &mut line) {
                Ok(0) => break,
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(_) => break,
            }
            if line.last() == Some(&b'\n') {
                line.pop();
            }
            if line.last() == Some(&b'\r') {
                line.pop();
            }
            out.clear();
            out.extend_from_slice(self.prefix.as_bytes());
            out.extend_from_slice(&line);
            out.push(b'\n');
            if let Ok(mut sink) = self.sink.lock() {
                // One write per line keeps lines whole; a closed stdout is not an error here.
                let _ = sink.write_all(&out);
                let _ = sink.flush();
            }
            if !ready_sent
                && let Some(ready) = &self.ready
                && contains(&line, ready.as_bytes())
            {
                ready_sent = true;
                let _ = self.events.send(Event::LogReady { proc: self.proc });
            }
        }
        let _ = self.events.send(Event::ReaderDone);
    }
}

/// A process's environment changes ([`ProcessSpec::environment`]) on a command: set or removed.
fn apply_environment(
    command: &mut Command,
    environment: &std::collections::BTreeMap<String, Option<std::ffi::OsString>>,
) {
    for (key, value) in environment {
        match value {
            Some(value) => command.env(key, value),
            None => command.env_remove(key),
        };
    }
}

fn contains(haystack: &[u8], needle: &[u8]) -> bool {
    needle.is_empty() || haystack.windows(needle.len()).any(|w| w == needle)
}

/// Runs one process's readiness probe until it succeeds `success_threshold` times in a row,
/// fails `failure_threshold` times in a row, or is cancelled.
struct Prober {
    probe: ProbeSpec,
    environment: std::collections::BTreeMap<String, Option<std::ffi::OsString>>,
    proc: usize,
    start: u32,
    events: Sender<Event>,
    cancel: Arc<AtomicBool>,
    poll: Duration,
}

impl Prober {
    fn run(self) {
        if !self.sleep(Duration::from_secs(self.probe.initial_delay_s)) {
            return;
        }
        let mut successes = 0;
        let mut failures = 0;
        loop {
            match self.once() {
                None => return,
                Some(Ok(())) => {
                    failures = 0;
                    successes += 1;
                    if successes >= self.probe.success_threshold {
                        let _ = self.events.send(Event::Healthy {
                            proc: self.proc,
                            start: self.start,
                        });
                        return;
                    }
                }
                Some(Err(why)) => {
                    successes = 0;
                    failures += 1;
                    if failures >= self.probe.failure_threshold {
                        let _ = self.events.send(Event::ProbeGaveUp {
                            proc: self.proc,
                            start: self.start,
                            why: format!(
                                "readiness probe `{}` failed {failures} times in a row (last: {why})",
                                self.probe.command
                            ),
                        });
                        return;
                    }
                }
            }
            if !self.sleep(Duration::from_secs(self.probe.period_s)) {
                return;
            }
        }
    }

    /// Sleep unless cancelled; false if cancelled.
    fn sleep(&self, duration: Duration) -> bool {
        let deadline = Instant::now() + duration;
        loop {
            if self.cancel.load(Ordering::SeqCst) {
                return false;
            }
            let now = Instant::now();
            if now >= deadline {
                return true;
            }
            std::thread::sleep(self.poll.min(deadline - now));
        }
    }

    /// Run the probe command once: `None` if cancelled, else its verdict.
    fn once(&self) -> Option<Result<(), String>> {
        let mut command = Command::new("sh");
        command.arg("-c").arg(&self.probe.command);
        apply_environment(&mut command, &self.environment);
        if let Some(dir) = &self.probe.working_dir {
            command.current_dir(dir);
        }
        command.stdout(Stdio::null()).stderr(Stdio::null());
        let child = match spawn_in_group(&mut command) {
            Ok(child) => child,
            Err(e) => return Some(Err(format!("cannot run it: {e}"))),
        };
        let Ok(pgid) = i32::try_from(child.id()) else {
            return Some(Err("pid out of range".into()));
        };
        drop(child);
        let deadline = Instant::now() + Duration::from_secs(self.probe.timeout_s);
        let verdict = loop {
            if let Some(exit) = reap_group(pgid, pgid, false) {
                break Some(if exit.success() {
                    Ok(())
                } else {
                    Err(exit.to_string())
                });
            }
            if self.cancel.load(Ordering::SeqCst) {
                break None;
            }
            if Instant::now() >= deadline {
                break Some(Err(format!("timed out after {} s", self.probe.timeout_s)));
            }
            std::thread::sleep(self.poll);
        };
        // Leave nothing of the probe behind.
        signal_group(pgid, 9);
        reap_group(pgid, pgid, true);
        verdict
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(end: RunEnd, exits: &[(Option<Exit>, bool)]) -> RunReport {
        RunReport {
            end,
            processes: exits
                .iter()
                .enumerate()
                .map(|(i, &(last_exit, stopped))| ProcessReport {
                    name: format!("p{i}"),
                    starts: 1,
                    restarts: 0,
                    last_exit,
                    stopped,
                    pids: Vec::new(),
                    exit_on_end: false,
                })
                .collect(),
            stop_order: Vec::new(),
        }
    }

    #[test]
    fn exit_codes_of_runs() {
        let ok = Some(Exit::Code(0));
        let r = report(RunEnd::AllEnded, &[(ok, false), (ok, false)]);
        assert_eq!((r.success(), r.exit_code()), (true, 0));
        let r = report(
            RunEnd::AllEnded,
            &[(ok, false), (Some(Exit::Code(2)), false)],
        );
        assert_eq!(r.exit_code(), 1);
        assert_eq!(r.summary(), "run failed: `p1` (exit status 2)");
        let r = report(
            RunEnd::ExitOnEnd {
                process: "p0".into(),
                exit: Exit::Code(0),
            },
            &[(ok, false), (Some(Exit::Signal(15)), true)],
        );
        assert_eq!(r.exit_code(), 0);
        let r = report(
            RunEnd::ExitOnEnd {
                process: "p0".into(),
                exit: Exit::Code(4),
            },
            &[(Some(Exit::Code(4)), false)],
        );
        assert_eq!(r.exit_code(), 1);
        let r = report(RunEnd::Interrupted { signal: 2 }, &[(ok, true)]);
        assert_eq!(r.exit_code(), 130);
        assert_eq!(r.summary(), "run interrupted by SIGINT");
        let r = report(
            RunEnd::ExitOnFailure {
                process: "p0".into(),
                exit: Exit::Code(3),
            },
            &[(Some(Exit::Code(3)), false)],
        );
        assert_eq!(r.exit_code(), 1);
        assert_eq!(
            r.summary(),
            "run failed: `p0` ended with exit status 3 (restart: exit_on_failure)"
        );
    }

    #[test]
    fn stop_signal_counts_requests() {
        let stop = StopSignal::new();
        assert_eq!(stop.signal(), None);
        stop.request(15);
        stop.clone().request(2);
        assert_eq!(stop.requests(), 2);
        assert_eq!(stop.signal(), Some(2));
    }

    #[test]
    fn byte_search() {
        assert!(contains(b"service ready now", b"ready"));
        assert!(!contains(b"rea dy", b"ready"));
        assert!(contains(b"x", b""));
    }

    #[test]
    fn launch_error_message_names_process_cause_command_and_stopped() {
        let error = LaunchError::Start {
            process: "sensor".into(),
            command: "bin/frsba-sensor --config config".into(),
            cause: "executable `bin/frsba-sensor` does not exist".into(),
            stopped: vec!["plant-sim".into()],
        };
        assert_eq!(
            error.to_string(),
            "cannot start `sensor`: executable `bin/frsba-sensor` does not exist\n    command: bin/frsba-sensor --config config\n    stopped: plant-sim"
        );
    }
}
