//! Helpers for the supervision tests: a unique temp dir per test, a captured log, a watchdog.
#![allow(clippy::unwrap_used, dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use frsba_launch::{
    LaunchError, RunReport, StopSignal, Supervisor, SupervisorOptions, Vars, from_str,
};
use nix::errno::Errno;
use nix::sys::signal::{Signal, kill, killpg};
use nix::unistd::Pid;

/// A directory of its own for one test, removed on drop.
#[derive(Debug)]
pub struct TempDir {
    pub path: PathBuf,
}

impl TempDir {
    pub fn new(test: &str) -> Self {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let path =
            std::env::temp_dir().join(format!("frsba-launch-{test}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).unwrap();
        Self { path }
    }

    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    pub fn read(&self, name: &str) -> String {
        std::fs::read_to_string(self.file(name)).unwrap_or_default()
    }

    pub fn lines(&self, name: &str) -> Vec<String> {
        self.read(name).lines().map(str::to_string).collect()
    }

    /// Pids the test's processes wrote into `*.pid` files.
    pub fn pids(&self) -> Vec<i32> {
        pids_in(&self.path)
    }
}

/// Pids written into `*.pid` files in `dir`.
pub fn pids_in(dir: &Path) -> Vec<i32> {
    let mut pids = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return pids;
    };
    for entry in entries.flatten() {
        if entry.path().extension().is_some_and(|e| e == "pid") {
            let text = std::fs::read_to_string(entry.path()).unwrap_or_default();
            pids.extend(
                text.split_whitespace()
                    .filter_map(|w| w.parse::<i32>().ok()),
            );
        }
    }
    pids
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// A log sink the test can read.
#[derive(Debug, Clone, Default)]
pub struct SharedLog(pub Arc<Mutex<Vec<u8>>>);

impl Write for SharedLog {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl SharedLog {
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap()).into_owned()
    }
}

/// Fails a test that runs too long: first it asks the supervisor to stop (twice, so SIGKILL
/// at once); if the run still has not returned 10 s later, it kills the process groups whose
/// pids the test's processes wrote into `*.pid` files and aborts the test binary.
#[derive(Debug)]
pub struct Watchdog {
    fired: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
}

impl Watchdog {
    pub fn start(limit: Duration, stop: StopSignal, dir: PathBuf) -> Self {
        let fired = Arc::new(AtomicBool::new(false));
        let done = Arc::new(AtomicBool::new(false));
        let (f, d) = (Arc::clone(&fired), Arc::clone(&done));
        std::thread::spawn(move || {
            let deadline = Instant::now() + limit;
            while Instant::now() < deadline {
                if d.load(Ordering::SeqCst) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            f.store(true, Ordering::SeqCst);
            eprintln!("watchdog: test ran longer than {limit:?}; stopping the run");
            stop.request(15);
            stop.request(15);
            let grace = Instant::now() + Duration::from_secs(10);
            while Instant::now() < grace {
                if d.load(Ordering::SeqCst) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            eprintln!("watchdog: the run did not return; killing its processes and aborting");
            for pid in pids_in(&dir) {
                let _ = killpg(Pid::from_raw(pid), Signal::SIGKILL);
                let _ = kill(Pid::from_raw(pid), Signal::SIGKILL);
            }
            std::process::abort();
        });
        Self { fired, done }
    }

    /// Disarm; panics (fails the test) if the watchdog had fired.
    pub fn finish(self) {
        self.done.store(true, Ordering::SeqCst);
        assert!(
            !self.fired.load(Ordering::SeqCst),
            "watchdog fired: the run took too long"
        );
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.done.store(true, Ordering::SeqCst);
    }
}

/// The outcome of one supervised run.
#[derive(Debug)]
pub struct Outcome {
    pub result: Result<RunReport, LaunchError>,
    pub log: String,
    pub elapsed: Duration,
    /// Whether the on_all_stopped hook ran, and whether every pid in `*.pid` files was gone then.
    pub hook_ran: bool,
    pub hook_saw_all_gone: bool,
}

pub struct Run {
    pub options: SupervisorOptions,
    pub stop: StopSignal,
    pub limit: Duration,
}

impl Default for Run {
    fn default() -> Self {
        Self {
            options: SupervisorOptions::default(),
            stop: StopSignal::new(),
            limit: Duration::from_secs(30),
        }
    }
}

impl Run {
    /// Supervise `yaml` (with `${DIR}` = the test's directory) under a watchdog.
    pub fn go(self, dir: &TempDir, yaml: &str) -> Outcome {
        let path = dir.file("process-compose.yaml");
        std::fs::write(&path, yaml).unwrap();
        let loaded = from_str(yaml, &path).unwrap_or_else(|e| panic!("{e}"));
        let vars = Vars::from([("DIR".to_string(), dir.path.display().to_string())]);
        let plan = loaded.plan(&vars).unwrap_or_else(|e| panic!("{e}"));
        let log = SharedLog::default();
        let watchdog = Watchdog::start(self.limit, self.stop.clone(), dir.path.clone());
        let mut supervisor = Supervisor::new(plan)
            .with_options(self.options)
            .with_log_sink(Box::new(log.clone()))
            .with_stop_signal(self.stop);
        let hook_ran = Arc::new(AtomicBool::new(false));
        let hook_saw_all_gone = Arc::new(AtomicBool::new(false));
        {
            let (ran, gone) = (Arc::clone(&hook_ran), Arc::clone(&hook_saw_all_gone));
            let probe_dir = dir.path.clone();
            supervisor.on_all_stopped(Box::new(move || {
                gone.store(
                    pids_in(&probe_dir).iter().all(|&p| !alive(p)),
                    Ordering::SeqCst,
                );
                ran.store(true, Ordering::SeqCst);
            }));
        }
        let started = Instant::now();
        let result = supervisor.run();
        let elapsed = started.elapsed();
        watchdog.finish();
        Outcome {
            result,
            log: log.text(),
            elapsed,
            hook_ran: hook_ran.load(Ordering::SeqCst),
            hook_saw_all_gone: hook_saw_all_gone.load(Ordering::SeqCst),
        }
    }
}

/// Whether a process with this pid exists (a zombie counts: it was not reaped).
pub fn alive(pid: i32) -> bool {
    !matches!(kill(Pid::from_raw(pid), None), Err(Errno::ESRCH))
}

/// Assert that no pid of the report or of the `*.pid` files exists any more.
pub fn assert_all_gone(dir: &TempDir, report_pids: &[u32]) {
    let mut pids: Vec<i32> = report_pids.iter().map(|&p| p as i32).collect();
    pids.extend(dir.pids());
    assert!(!pids.is_empty(), "the test recorded no pid");
    for pid in pids {
        assert!(!alive(pid), "pid {pid} is still there after the run");
    }
}

/// Wait until `path` has at least `lines` lines (or panic after `limit`).
pub fn wait_for_lines(path: &Path, lines: usize, limit: Duration) {
    let deadline = Instant::now() + limit;
    loop {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        if text.lines().count() >= lines {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "{} has {} lines, waited for {lines}",
            path.display(),
            text.lines().count()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}
