//! The repeat benchmark's code path, small: `frsba bench --repeat-up 6` (3 runs beside a busy
//! core, alternating with 3 idle ones) with a short tracking run must see no run fail and leave
//! nothing behind — no file of any run's iceoryx2 domain in /dev/shm, no process running.
//!
//! Each `frsba up` makes its own domain (`frsba_up_<its pid>_<ns>`) and the benchmark gives each
//! its own run directory under a directory of its own pid. The benchmark runs in a process group
//! of its own, so the watchdog (and the guard, when the test fails) can kill it with every
//! `frsba up` it started; their services follow them (they ask for SIGTERM when their parent
//! dies).
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The benchmark process and its group: killed (SIGKILL to the group) and reaped when dropped,
/// also when the test fails.
struct Group(Child);

impl Drop for Group {
    fn drop(&mut self) {
        kill_group(self.0.id());
        let _ = self.0.wait();
    }
}

fn kill_group(pgid: u32) {
    let _ = Command::new("kill")
        .args(["-KILL", "--", &format!("-{pgid}")])
        .stderr(Stdio::null())
        .status();
}

/// Kills the benchmark's process group and aborts the test binary when the test runs longer
/// than `limit`, so a hang fails CI instead of stalling it. Disarmed on drop.
struct Watchdog(Arc<AtomicBool>);

impl Watchdog {
    fn new(limit: Duration, pgid: u32) -> Self {
        let armed = Arc::new(AtomicBool::new(true));
        let flag = Arc::clone(&armed);
        std::thread::spawn(move || {
            let start = Instant::now();
            while start.elapsed() < limit {
                if !flag.load(Ordering::Relaxed) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            if flag.load(Ordering::Relaxed) {
                eprintln!("watchdog: repeat-up exceeded {limit:?}; killing process group {pgid}");
                kill_group(pgid);
                std::process::abort();
            }
        });
        Self(armed)
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Relaxed);
    }
}

fn frsba_exe() -> PathBuf {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_frsba"));
    let dir = exe.parent().unwrap();
    assert!(
        dir.join("frsba-plant-sim").is_file() && dir.join("frsba-ident").is_file(),
        "service binaries missing in {}: run `cargo build --release --workspace` first",
        dir.display()
    );
    exe
}

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

#[test]
fn six_back_to_back_runs_half_beside_a_busy_core_all_succeed_and_leave_nothing_behind() {
    let json_path =
        std::env::temp_dir().join(format!("frsba-repeat-up-test-{}.json", std::process::id()));
    let _ = std::fs::remove_file(&json_path);
    let child = Command::new(frsba_exe())
        .args(["bench", "--repeat-up", "6", "--busy-share", "0.5"])
        .args(["--run-timeout-s", "120", "--write"])
        .arg(&json_path)
        .args(["--", "--config"])
        .arg(config_dir())
        .args(["--trajectory", "T1", "--duration-s", "3"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    let pgid = child.id();
    let mut bench = Group(child);
    let _watchdog = Watchdog::new(Duration::from_secs(900), pgid);
    let mut stderr = String::new();
    std::io::Read::read_to_string(bench.0.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    let status = bench.0.wait().unwrap();
    assert!(
        status.success(),
        "frsba bench --repeat-up failed:\n{stderr}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    std::fs::remove_file(&json_path).unwrap();
    assert_eq!(json["runs"], 6, "{stderr}");
    assert_eq!(json["busy"]["runs"], 3, "{stderr}");
    assert_eq!(json["idle"]["runs"], 3, "{stderr}");
    assert_eq!(
        json["failures"], 0,
        "runs failed: {}\n{stderr}",
        json["failure_messages"]
    );
    assert_eq!(json["left_behind"]["shm_files"], 0, "{stderr}");
    assert_eq!(json["left_behind"]["processes"], 0, "{stderr}");
    // Independently of the benchmark's own check: no file of any run's domain (named in its
    // record) or of any `frsba up` it started is in /dev/shm now.
    let runs = json["per_run"].as_array().unwrap();
    let domains: Vec<&str> = runs.iter().filter_map(|r| r["domain"].as_str()).collect();
    assert_eq!(domains.len(), 6, "a run named no domain: {runs:?}");
    let mut unique = domains.clone();
    unique.sort_unstable();
    unique.dedup();
    assert_eq!(unique.len(), 6, "two runs shared a domain: {domains:?}");
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| domains.iter().any(|d| n.starts_with(d)))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    // The benchmark removed its run directories (none failed).
    let dir = json["run_dirs"].as_str().unwrap();
    assert!(!Path::new(dir).exists(), "{dir} is still there");
}
