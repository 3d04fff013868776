//! `frsba bench --repeat-up N`: the main job, `frsba up`, N times back to back, a share of
//! the runs beside a busy core, counting the runs that fail and why, timing each, and checking
//! after each run that nothing of it is left: no file of its iceoryx2 domain in /dev/shm, no
//! process of it still running.
//!
//! The busy core is a thread of this process that spins for the whole of a busy run (unpinned
//! unless `--busy-cpu` names a CPU). Busy and idle runs alternate (for a share s, run i is busy
//! when ⌊(i+1)·s⌋ > ⌊i·s⌋), so both halves see the same drift of the machine.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result, bail};
use frsba_study::outputs;

/// What one `frsba bench --repeat-up` does.
#[derive(Debug, Clone)]
pub struct RepeatSpec {
    /// Runs of `frsba up`.
    pub runs: usize,
    /// Share of the runs beside a busy core, in [0, 1].
    pub busy_share: f64,
    /// Pin the busy thread to this CPU (None: the scheduler places it).
    pub busy_cpu: Option<usize>,
    /// Extra arguments of every `frsba up` (after `--`).
    pub up_args: Vec<String>,
    /// A run still going after this long is stopped (SIGTERM, SIGKILL 10 s later) and failed.
    pub run_timeout: Duration,
    /// Where the run directories go (a failed run's stays, a successful one is removed).
    pub dir: PathBuf,
}

/// One `frsba up` of the benchmark.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunRecord {
    pub index: usize,
    pub busy: bool,
    pub ok: bool,
    /// Exit code of `frsba up` (None: ended by a signal).
    pub exit_code: Option<i32>,
    pub wall_s: f64,
    pub timed_out: bool,
    /// The run's iceoryx2 domain, from its launcher.log (None if it never got that far).
    pub domain: Option<String>,
    /// Why it failed: the last error line of ident or the launcher, numbers replaced by N.
    pub failure: Option<String>,
    /// That line as it was.
    pub failure_line: Option<String>,
    /// Files of the run's domain found in /dev/shm after it ended (then removed).
    pub shm_files_left: Vec<String>,
    /// Processes of the run (pids from its launcher.log) still running after it ended (then
    /// killed).
    pub processes_left: Vec<u32>,
    /// The run directory, kept when the run failed.
    pub kept_dir: Option<String>,
}

/// Wall-time and failure figures of a set of runs.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Split {
    pub runs: usize,
    pub failures: usize,
    pub wall_s_p50: f64,
    pub wall_s_max: f64,
}

impl Split {
    fn of<'a>(runs: impl Iterator<Item = &'a RunRecord>) -> Self {
        let runs: Vec<&RunRecord> = runs.collect();
        let mut walls: Vec<f64> = runs.iter().map(|r| r.wall_s).collect();
        walls.sort_by(f64::total_cmp);
        let q = |p: f64| {
            if walls.is_empty() {
                0.0
            } else {
                walls[((walls.len() - 1) as f64 * p).round() as usize]
            }
        };
        Self {
            runs: runs.len(),
            failures: runs.iter().filter(|r| !r.ok).count(),
            wall_s_p50: q(0.5),
            wall_s_max: q(1.0),
        }
    }
}

/// Run i of n is busy when ⌊(i+1)·s⌋ > ⌊i·s⌋: the busy runs spread evenly over the sequence
/// (alternating for s = 0.5), and their count is ⌊n·s⌋.
pub fn is_busy(i: usize, share: f64) -> bool {
    ((i + 1) as f64 * share).floor() > (i as f64 * share).floor()
}

/// A thread that keeps one core busy until dropped.
#[derive(Debug)]
struct Spinner {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Spinner {
    fn start(cpu: Option<usize>) -> Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let (tx, rx) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("busy-core".into())
            .spawn(move || {
                let pinned = cpu.map_or(Ok(()), frsba_pipeline::pin_to_cpu);
                let failed = pinned.is_err();
                let _ = tx.send(pinned);
                if failed {
                    return;
                }
                let mut x = 0u64;
                while !flag.load(Ordering::Relaxed) {
                    for _ in 0..10_000 {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                }
            })
            .context("start the busy-core thread")?;
        let spinner = Self {
            stop,
            thread: Some(thread),
        };
        match rx.recv() {
            Ok(Ok(())) => Ok(spinner),
            Ok(Err(e)) => Err(anyhow::Error::new(e).context("busy core")),
            Err(_) => bail!("busy core: the thread ended before it started spinning"),
        }
    }
}

impl Drop for Spinner {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A running `frsba up`; dropping it stops it (SIGTERM, then SIGKILL after 10 s) and reaps it,
/// also when the benchmark fails half way.
#[derive(Debug)]
struct UpChild(Child);

impl UpChild {
    /// Wait for the run to end; after `timeout` stop it. Returns (status, timed out).
    fn wait(&mut self, timeout: Duration) -> Result<(std::process::ExitStatus, bool)> {
        let started = Instant::now();
        loop {
            if let Some(status) = self.0.try_wait().context("wait for frsba up")? {
                return Ok((status, false));
            }
            if started.elapsed() > timeout {
                return Ok((stop(&mut self.0)?, true));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// SIGTERM (frsba up then stops its processes in order), SIGKILL after 10 s; reaped.
fn stop(child: &mut Child) -> Result<std::process::ExitStatus> {
    if let Some(status) = child.try_wait().context("wait for frsba up")? {
        return Ok(status);
    }
    signal(child.id(), "TERM");
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        if let Some(status) = child.try_wait().context("wait for frsba up")? {
            return Ok(status);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    child.wait().context("reap frsba up")
}

impl Drop for UpChild {
    fn drop(&mut self) {
        let _ = stop(&mut self.0);
    }
}

fn signal(pid: u32, sig: &str) {
    let _ = Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(pid.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
}

/// The iceoryx2 domain of a run, from its launcher log (the viewer names it).
pub fn run_domain(log: &str) -> Option<&str> {
    log.split("topics in domain `")
        .nth(1)
        .and_then(|rest| rest.split('`').next())
}

/// The pids the launcher started (`started `name` (pid N)`).
pub fn run_pids(log: &str) -> Vec<u32> {
    log.lines()
        .filter(|l| l.contains("started `"))
        .filter_map(|l| l.split("(pid ").nth(1))
        .filter_map(|rest| rest.split(')').next()?.parse().ok())
        .collect()
}

/// Why a run failed: the last line of ident or of the launcher that says `error`; else the
/// launcher's `run failed` summary; else the last line of its stderr.
pub fn failure_line(log: &str, stderr: &str) -> Option<String> {
    let is_error = |l: &&str| l.contains("error");
    let from_ident = log
        .lines()
        .filter(|l| l.starts_with("[ident]"))
        .rfind(is_error);
    from_ident
        .or_else(|| stderr.lines().rfind(is_error))
        .or_else(|| log.lines().rfind(is_error))
        .or_else(|| {
            stderr
                .lines()
                .chain(log.lines())
                .rfind(|l| l.contains("run failed"))
        })
        .or_else(|| stderr.lines().rfind(|l| !l.trim().is_empty()))
        .map(|l| l.trim().to_string())
}

/// A failure line with every number (sample, pid, seconds) replaced by N, so the same failure
/// counts once whatever its numbers.
pub fn failure_kind(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut in_number = false;
    for c in line.chars() {
        if c.is_ascii_digit() || (in_number && c == '.') {
            if !in_number {
                out.push('N');
                in_number = true;
            }
        } else {
            in_number = false;
            out.push(c);
        }
    }
    out
}

/// A process that still runs (not gone, not a zombie) and is one of ours (`frsba` in its
/// command line; a reused pid is someone else's).
fn still_running(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    let state = stat
        .rsplit_once(')')
        .and_then(|(_, rest)| rest.trim_start().chars().next());
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    state.is_some_and(|s| s != 'Z') && String::from_utf8_lossy(&cmdline).contains("frsba")
}

/// One `frsba up` into `dir`, its outcome and what it left behind (removed afterwards, so the
/// next run starts clean).
fn one_run(spec: &RepeatSpec, index: usize, busy: bool) -> Result<RunRecord> {
    let dir = spec.dir.join(format!("run-{index:04}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
    let stderr_path = dir.join("stderr.txt");
    let stderr_file = std::fs::File::create(&stderr_path)
        .with_context(|| format!("create {}", stderr_path.display()))?;
    let exe = std::env::current_exe().context("the frsba executable")?;
    let spinner = if busy {
        Some(Spinner::start(spec.busy_cpu)?)
    } else {
        None
    };
    let started = Instant::now();
    let child = Command::new(&exe)
        .arg("up")
        .arg("--out")
        .arg(&dir)
        .args(&spec.up_args)
        .stdin(Stdio::null())
        // The launcher writes every line to launcher.log too.
        .stdout(Stdio::null())
        .stderr(stderr_file)
        .spawn()
        .with_context(|| format!("start {} up", exe.display()))?;
    // `frsba up` names its domain after its pid (`frsba_up_<pid>_…`).
    let up_pid = child.id();
    let mut child = UpChild(child);
    let (status, timed_out) = child.wait(spec.run_timeout)?;
    let wall_s = started.elapsed().as_secs_f64();
    drop(child);
    drop(spinner);
    let log = std::fs::read_to_string(dir.join("launcher.log")).unwrap_or_default();
    let stderr = std::fs::read_to_string(&stderr_path).unwrap_or_default();
    let domain = run_domain(&log).map(str::to_string);
    // Also when the log names no domain: the files of this launcher's domains begin with
    // its pid.
    let mut shm_files_left = match &domain {
        Some(d) => frsba_pipeline::local::domain_files(d),
        None => Vec::new(),
    };
    let pid_prefix = format!("frsba_up_{up_pid}_");
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.filter_map(Result::ok) {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(&pid_prefix) && !shm_files_left.contains(&name) {
                shm_files_left.push(name);
            }
        }
    }
    for f in &shm_files_left {
        let _ = std::fs::remove_file(Path::new("/dev/shm").join(f));
    }
    let processes_left: Vec<u32> = run_pids(&log)
        .into_iter()
        .filter(|&p| still_running(p))
        .collect();
    for &p in &processes_left {
        signal(p, "KILL");
    }
    let ok = status.success() && !timed_out;
    let failure_line = if ok {
        None
    } else if timed_out {
        Some(format!(
            "timed out after {:.0} s ({})",
            spec.run_timeout.as_secs_f64(),
            failure_line(&log, &stderr).unwrap_or_else(|| "no error line".into())
        ))
    } else {
        Some(failure_line(&log, &stderr).unwrap_or_else(|| format!("frsba up: {status}")))
    };
    let kept_dir = if ok {
        let _ = std::fs::remove_dir_all(&dir);
        None
    } else {
        Some(dir.display().to_string())
    };
    Ok(RunRecord {
        index,
        busy,
        ok,
        exit_code: status.code(),
        wall_s,
        timed_out,
        domain,
        failure: failure_line.as_deref().map(failure_kind),
        failure_line,
        shm_files_left,
        processes_left,
        kept_dir,
    })
}

/// The commit the benchmark ran on, and whether the working tree differed from it.
fn commit() -> serde_json::Value {
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    serde_json::json!({
        "head": git(&["rev-parse", "HEAD"]),
        "working_tree_modified": git(&["status", "--porcelain", "--untracked-files=no"]).map(|s| !s.is_empty()),
    })
}

fn loadavg() -> Option<String> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.trim().to_string())
}

/// The whole benchmark: every run, then the JSON summary.
pub fn repeat_up(spec: &RepeatSpec) -> Result<serde_json::Value> {
    if spec.runs == 0 {
        bail!("--repeat-up 0: at least one run");
    }
    if !(0.0..=1.0).contains(&spec.busy_share) {
        bail!("--busy-share {}: must be in [0, 1]", spec.busy_share);
    }
    if spec.up_args.iter().any(|a| a == "--out" || a == "--json") {
        bail!("--repeat-up gives every run its own --out; do not pass --out or --json to it");
    }
    std::fs::create_dir_all(&spec.dir).with_context(|| format!("create {}", spec.dir.display()))?;
    let created = outputs::timestamp();
    // The tree the runs' binaries were built from is today's, not the one at the end.
    let commit_before = commit();
    let load_before = loadavg();
    let started = Instant::now();
    let mut records = Vec::with_capacity(spec.runs);
    for i in 0..spec.runs {
        let busy = is_busy(i, spec.busy_share);
        let r = one_run(spec, i, busy)?;
        eprintln!(
            "repeat-up {}/{} ({}): {} in {:.1} s{}{}{}",
            i + 1,
            spec.runs,
            if busy { "busy" } else { "idle" },
            if r.ok { "ok" } else { "FAILED" },
            r.wall_s,
            r.failure_line
                .as_deref()
                .map(|l| format!(": {l}"))
                .unwrap_or_default(),
            if r.shm_files_left.is_empty() {
                String::new()
            } else {
                format!("; left in /dev/shm: {:?}", r.shm_files_left)
            },
            if r.processes_left.is_empty() {
                String::new()
            } else {
                format!("; still running: {:?}", r.processes_left)
            },
        );
        records.push(r);
    }
    let mut by_kind: BTreeMap<String, (usize, usize, usize, Vec<usize>, String)> = BTreeMap::new();
    for r in records.iter().filter(|r| !r.ok) {
        let kind = r.failure.clone().unwrap_or_default();
        let e = by_kind.entry(kind).or_insert_with(|| {
            (
                0,
                0,
                0,
                Vec::new(),
                r.failure_line.clone().unwrap_or_default(),
            )
        });
        e.0 += 1;
        if r.busy {
            e.1 += 1;
        } else {
            e.2 += 1;
        }
        e.3.push(r.index);
    }
    let mut messages: Vec<serde_json::Value> = by_kind
        .into_iter()
        .map(|(kind, (count, busy, idle, runs, example))| {
            serde_json::json!({
                "message": kind, "count": count, "busy": busy, "idle": idle,
                "runs": runs, "example": example,
            })
        })
        .collect();
    messages.sort_by_key(|m| std::cmp::Reverse(m["count"].as_u64().unwrap_or(0)));
    let all = Split::of(records.iter());
    let failures = all.failures;
    let clock = if spec
        .up_args
        .windows(2)
        .any(|w| w[0] == "--clock" && w[1] == "realtime")
        || spec.up_args.iter().any(|a| a == "--clock=realtime")
    {
        "realtime"
    } else {
        "lockstep"
    };
    let shm_files: usize = records.iter().map(|r| r.shm_files_left.len()).sum();
    let processes: usize = records.iter().map(|r| r.processes_left.len()).sum();
    Ok(serde_json::json!({
        "created": created,
        "what": "frsba up, back to back; busy runs beside a thread of the benchmark spinning on one core",
        "commit": commit_before,
        "up_args": spec.up_args,
        "clock": clock,
        "busy_core": {
            "share": spec.busy_share,
            "how": match spec.busy_cpu {
                Some(c) => format!("a spinning thread of the benchmark process, pinned to CPU {c}, nice 0"),
                None => "a spinning thread of the benchmark process, unpinned, nice 0".to_string(),
            },
            "order": "busy and idle runs alternate (run i busy when floor((i+1)*share) > floor(i*share))",
        },
        "cpus": std::thread::available_parallelism().map_or(0, std::num::NonZeroUsize::get),
        "loadavg_before": load_before,
        "loadavg_after": loadavg(),
        "total_wall_s": started.elapsed().as_secs_f64(),
        "runs": records.len(),
        "failures": failures,
        "failure_rate": failures as f64 / records.len() as f64,
        "failure_messages": messages,
        "busy": Split::of(records.iter().filter(|r| r.busy)),
        "idle": Split::of(records.iter().filter(|r| !r.busy)),
        "wall_s_p50": all.wall_s_p50,
        "wall_s_max": all.wall_s_max,
        "left_behind": {
            "shm_files": shm_files,
            "processes": processes,
            "runs_with_leftovers": records.iter().filter(|r| !r.shm_files_left.is_empty() || !r.processes_left.is_empty()).count(),
        },
        "run_dirs": spec.dir.display().to_string(),
        "per_run": records,
    }))
}

/// `frsba bench --repeat-up N [--busy-share S] [--busy-cpu C] [--clock realtime] [--write FILE]
/// [-- UP_ARGS]`: the benchmark, its JSON printed and written.
pub fn run(args: &super::BenchArgs, runs: usize) -> Result<()> {
    let mut up_args = args.up_args.clone();
    let has_clock = up_args
        .iter()
        .any(|a| a == "--clock" || a.starts_with("--clock="));
    if args.clock == super::Clock::Realtime && !has_clock {
        up_args.extend(["--clock".to_string(), "realtime".to_string()]);
    }
    if !(args.run_timeout_s.is_finite() && args.run_timeout_s > 0.0) {
        bail!(
            "--run-timeout-s {}: must be a positive number of seconds",
            args.run_timeout_s
        );
    }
    let spec = RepeatSpec {
        runs,
        busy_share: args.busy_share,
        busy_cpu: args.busy_cpu,
        up_args,
        run_timeout: Duration::from_secs_f64(args.run_timeout_s),
        dir: std::env::temp_dir().join(format!("frsba-repeat-up-{}", std::process::id())),
    };
    let json = repeat_up(&spec)?;
    // Only failed runs keep their directory; with none, nothing is left.
    if json["failures"].as_u64() == Some(0) {
        let _ = std::fs::remove_dir_all(&spec.dir);
    }
    eprintln!(
        "repeat-up: {} of {} runs failed (busy {}, idle {}); wall s p50 {:.1} max {:.1}; left behind: {} /dev/shm files, {} processes",
        json["failures"],
        json["runs"],
        json["busy"]["failures"],
        json["idle"]["failures"],
        json["wall_s_p50"].as_f64().unwrap_or(f64::NAN),
        json["wall_s_max"].as_f64().unwrap_or(f64::NAN),
        json["left_behind"]["shm_files"],
        json["left_behind"]["processes"],
    );
    println!("{}", serde_json::to_string_pretty(&json)?);
    if let Some(path) = &args.write {
        super::write_json_file(path, &json)?;
        eprintln!("repeat-up: wrote {}", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_the_runs_are_busy_and_they_alternate() {
        let busy: Vec<bool> = (0..6).map(|i| is_busy(i, 0.5)).collect();
        assert_eq!(busy, [false, true, false, true, false, true]);
        assert_eq!((0..200).filter(|&i| is_busy(i, 0.25)).count(), 50);
        assert!((0..10).all(|i| !is_busy(i, 0.0)));
        assert!((0..10).all(|i| is_busy(i, 1.0)));
    }

    #[test]
    fn failures_count_once_whatever_their_numbers() {
        let a =
            "[ident] ident: error: episode 3: command 15690 arrived before its truth/measurement";
        let b = "[ident] ident: error: episode 12: command 7 arrived before its truth/measurement";
        assert_eq!(failure_kind(a), failure_kind(b));
        assert_eq!(
            failure_kind("no command for sample 1 within 10s: is every service running?"),
            "no command for sample N within Ns: is every service running?"
        );
    }

    #[test]
    fn the_last_error_line_of_ident_is_the_failure() {
        let log = "[frsba up] started `ident` (pid 42)\n\
                   [ident] ident: error: episode 2: no command for sample 1 within 10s\n\
                   [frsba up] run failed: `ident` ended with exit status 1 (exit_on_end)\n\
                   [viewer] viewer: subscribed to 7 topics in domain `frsba_up_17_000000001`, recording to x\n";
        assert_eq!(
            failure_line(log, "frsba up: run directory x\n").as_deref(),
            Some("[ident] ident: error: episode 2: no command for sample 1 within 10s")
        );
        assert_eq!(run_pids(log), [42]);
        assert_eq!(run_domain(log), Some("frsba_up_17_000000001"));
        // Without an error line, the launcher's summary.
        assert_eq!(
            failure_line(
                "[frsba up] run failed: `sensor` (exit status 2)\n",
                "frsba up: run directory x\n"
            )
            .as_deref(),
            Some("[frsba up] run failed: `sensor` (exit status 2)")
        );
    }
}
