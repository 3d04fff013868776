//! Shared support of the cross-process tests: the repository's config, a unique iceoryx2 domain
//! per test (so tests run in parallel without seeing each other's samples), the service binaries,
//! and a watchdog that kills everything a test started if the test hangs.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use frsba_pipeline::local::{LocalPipeline, OwnedDomain, unique_domain};

/// The repository's configuration and, for the plant of `seed`, the identification (its
/// `model` is the controllers') and the relay tuning (computed in process: the cross-process
/// tests start from them).
pub fn identified(
    seed: u64,
) -> (
    frsba_study::ConfigSet,
    frsba_study::identification::Identification,
    frsba_study::tuning::RelayTuning,
) {
    use frsba_study::identification::{identify_plant, valve_bench_of};
    use frsba_study::study::plant_with_seed;
    let configs = frsba_study::ConfigSet::load(&config_dir(), None).expect("config/");
    let plant = plant_with_seed(&configs.plant, seed);
    let bench = valve_bench_of(&configs).expect("valve bench");
    let id = identify_plant(&configs, &plant, &bench, "test").expect("identification");
    let tuning = frsba_study::tuning::relay_tuning(&configs, &plant).expect("relay tuning");
    (configs, id, tuning)
}

/// The model file `frsba up` identifies on the repository's configuration (the first seed of
/// the comparison), identified once per test binary in process — the identification over the
/// services gives it to the last bit (`ident_pipeline.rs`, `lockstep.rs`) and takes about 40 s
/// in lockstep, the valve bench's 1010 runs included. For tests whose subject is the tracking
/// run: they pass `--model` instead of identifying each time.
pub fn up_model() -> &'static Path {
    static MODEL: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    MODEL.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("frsba-test-model-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("model directory");
        let first_seed = frsba_study::ConfigSet::load(&config_dir(), None)
            .expect("config/")
            .study
            .comparison
            .first_seed;
        let (_, id, _) = identified(first_seed);
        let path = dir.join("model.toml");
        id.model_file.save(&path).expect("model.toml");
        path
    })
}

/// `config/` of the repository.
pub fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

/// Where `cargo build --release` put the service binaries (`tools/test` builds them first).
pub fn bin_dir() -> PathBuf {
    // The test executable lives in target/<profile>/deps.
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf();
    assert!(
        dir.join("frsba-plant-sim").is_file(),
        "service binaries missing in {}: run `cargo build --release --workspace` first",
        dir.display()
    );
    dir
}

/// Kills the given processes and aborts the test binary when a test runs longer than its
/// limit, so a deadlock fails CI instead of hanging it. Disarmed on drop.
#[derive(Debug)]
pub struct Watchdog {
    armed: Arc<AtomicBool>,
}

impl Watchdog {
    pub fn new(name: &str, limit: Duration, pids: Vec<u32>) -> Self {
        let armed = Arc::new(AtomicBool::new(true));
        let flag = armed.clone();
        let name = name.to_string();
        std::thread::spawn(move || {
            let start = Instant::now();
            while start.elapsed() < limit {
                if !flag.load(Ordering::Relaxed) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            if flag.load(Ordering::Relaxed) {
                eprintln!("watchdog: test `{name}` exceeded {limit:?}; killing {pids:?}");
                for pid in &pids {
                    let _ = std::process::Command::new("kill")
                        .arg("-KILL")
                        .arg(pid.to_string())
                        .status();
                }
                std::process::abort();
            }
        });
        Self { armed }
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.armed.store(false, Ordering::Relaxed);
    }
}

/// True when no iceoryx2 node or service of `domain` is left in /dev/shm (iceoryx2's own
/// management file of the domain goes with its [`OwnedDomain`]).
pub fn domain_is_clean(domain: &str) -> bool {
    frsba_pipeline::local::domain_leftovers(domain).is_empty()
}

/// `bin/<name>` of the virtualenv `tools/setup` makes under `target/` (or `$FRSBA_PYENV`): the
/// tests' independent readers, Python's `mcap` package and the `rerun` CLI of rerun-sdk 0.36.3.
pub fn pyenv_bin(name: &str) -> PathBuf {
    let venv = std::env::var_os("FRSBA_PYENV").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/pyenv"),
        PathBuf::from,
    );
    let bin = venv.join("bin").join(name);
    assert!(
        bin.is_file(),
        "{} not found: run tools/setup (it installs mcap and rerun-sdk 0.36.3 into \
         target/pyenv), or point FRSBA_PYENV at a venv that has them",
        bin.display()
    );
    bin
}

/// `rerun <args> <rrd>` with the venv's CLI; its output (stdout and stderr). Panics, with the
/// output, when it fails.
/// Whether the viewer finished `rrd`: Rerun's CLI loads it (the viewer writes no footer, whose
/// manifest would grow its memory with the run) and it ends with the summary the viewer logs at
/// its close (`service_viewer::sink::SUMMARY`, by value: this crate does not link Rerun; a file
/// the viewer did not finish verifies too, as a stream cut at a message boundary).
pub fn rrd_finished(rrd: &Path) -> bool {
    rerun(&["rrd", "verify", "--check-footers", "false"], rrd);
    rerun(&["rrd", "print"], rrd).contains(" - /viewer/summary - ")
}

pub fn rerun(args: &[&str], rrd: &Path) -> String {
    let out = std::process::Command::new(pyenv_bin("rerun"))
        .args(args)
        .arg(rrd)
        .env("RERUN_ANALYTICS", "0")
        .output()
        .expect("run the rerun CLI");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "rerun {args:?} {} failed ({}):\n{text}",
        rrd.display(),
        out.status
    );
    text
}

/// A child process that is killed (SIGKILL) and reaped when dropped, also when the test fails.
#[derive(Debug)]
pub struct KillOnDrop(pub std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
