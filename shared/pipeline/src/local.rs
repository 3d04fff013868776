//! Start the four lockstep services as child processes of the caller (what `frsba run
//! --transport ipc` and the cross-process tests use), wait until each reports `ready`, and stop
//! and reap them all when dropped — also when the caller fails.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::names::{ALL_SERVICES, SINKS};

pub use frsba_wire::domain::{
    OwnedDomain, domain_files, domain_leftovers, remove_domain, remove_domain_leftovers,
    unique_domain,
};

/// A service name of the pipeline (chain or sink) as the `'static` str the children keep.
fn known(name: &str) -> Option<&'static str> {
    ALL_SERVICES
        .iter()
        .chain(SINKS.iter())
        .find(|n| **n == name)
        .copied()
}

/// How long a service may take to report `ready`.
pub const READY_TIMEOUT: Duration = Duration::from_secs(20);

#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("service binary {} not found (build with `cargo build --release`)", path.display())]
    MissingBinary { path: PathBuf },
    #[error("{name}: cannot start {}", path.display())]
    Spawn {
        name: String,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{name}: exited before it was ready ({status})")]
    ExitedAtStart { name: String, status: String },
    #[error("{name}: not ready within {READY_TIMEOUT:?}")]
    NotReady { name: String },
}

/// The CPU a lockstep pipeline runs on: the last one (the first is where the OS tends to put
/// interrupts and other work).
pub fn lockstep_cpu() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get) - 1
}

/// The directory of the running executable (where cargo puts the service binaries too).
pub fn own_bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("target/release"))
}

/// The running services of one domain; dropping it stops and reaps them.
#[derive(Debug)]
pub struct LocalPipeline {
    domain: String,
    children: Vec<(String, Child)>,
    bin_dir: PathBuf,
    config_dir: PathBuf,
    plant: Option<PathBuf>,
    cpu: Option<usize>,
    /// The extra arguments each service was last started with (a respawn repeats them).
    extra: std::collections::BTreeMap<String, Vec<String>>,
}

impl LocalPipeline {
    /// Start every lockstep service from `bin_dir` in `domain`, in chain order.
    pub fn spawn(
        bin_dir: &Path,
        config_dir: &Path,
        plant: Option<&Path>,
        domain: &str,
        cpu: Option<usize>,
    ) -> Result<Self, LaunchError> {
        let mut pipeline = Self {
            domain: domain.to_string(),
            children: Vec::new(),
            bin_dir: bin_dir.to_path_buf(),
            config_dir: config_dir.to_path_buf(),
            plant: plant.map(Path::to_path_buf),
            cpu,
            extra: std::collections::BTreeMap::new(),
        };
        for name in ALL_SERVICES {
            pipeline.start(name)?;
        }
        Ok(pipeline)
    }

    /// Start one service and wait until it is ready.
    fn start(&mut self, name: &'static str) -> Result<(), LaunchError> {
        self.start_with(name, &[])
    }

    /// Start one service with extra arguments and wait until it is ready.
    fn start_with(&mut self, name: &'static str, extra: &[&str]) -> Result<(), LaunchError> {
        self.extra.insert(
            name.to_string(),
            extra.iter().map(|s| (*s).to_string()).collect(),
        );
        let (bin_dir, config_dir, plant, domain, cpu) = (
            self.bin_dir.clone(),
            self.config_dir.clone(),
            self.plant.clone(),
            self.domain.clone(),
            self.cpu,
        );
        let pipeline = self;
        {
            let path = bin_dir.join(format!("frsba-{name}"));
            if !path.is_file() {
                return Err(LaunchError::MissingBinary { path });
            }
            let mut cmd = Command::new(&path);
            cmd.arg("--config")
                .arg(config_dir)
                .arg("--domain")
                .arg(domain);
            if let Some(p) = plant {
                cmd.arg("--plant").arg(p);
            }
            // Sinks are not in the chain: they stay off its CPU (on one CPU the chain's
            // wake-ups would wait for them).
            if let Some(c) = cpu.filter(|_| !SINKS.contains(&name)) {
                cmd.arg("--cpu").arg(c.to_string());
            }
            cmd.args(extra);
            let mut child = cmd
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit())
                .stdin(Stdio::null())
                .spawn()
                .map_err(|source| LaunchError::Spawn {
                    name: name.to_string(),
                    path: path.clone(),
                    source,
                })?;
            let stdout = child.stdout.take();
            pipeline.children.push((name.to_string(), child));
            let (tx, rx) = mpsc::channel();
            if let Some(out) = stdout {
                std::thread::Builder::new()
                    .name(format!("{name}-stdout"))
                    .spawn(move || {
                        for line in BufReader::new(out).lines().map_while(Result::ok) {
                            if line.trim() == "ready" {
                                let _ = tx.send(());
                            } else {
                                println!("[{name}] {line}");
                            }
                        }
                    })
                    .map_err(|source| LaunchError::Spawn {
                        name: name.to_string(),
                        path: path.clone(),
                        source,
                    })?;
            }
            pipeline.wait_ready(name, &rx)?;
        }
        Ok(())
    }

    /// SIGKILL one service (fault injection) and reap it.
    pub fn kill(&mut self, name: &str) {
        if let Some(i) = self.children.iter().position(|(n, _)| n == name) {
            let (_, mut child) = self.children.remove(i);
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// Start a sink (`recorder`, `viewer`) beside the chain, with its own arguments, and wait
    /// until it is ready (its subscriptions exist, so it sees the next episode from sample 0).
    pub fn add(&mut self, name: &str, extra: &[&str]) -> Result<(), LaunchError> {
        let Some(name) = known(name) else {
            return Err(LaunchError::MissingBinary {
                path: self.bin_dir.join(format!("frsba-{name}")),
            });
        };
        self.start_with(name, extra)
    }

    /// SIGTERM one service (as a launcher's shutdown does: a sink finishes its file) and reap
    /// it; SIGKILL after 5 s.
    pub fn stop_one(&mut self, name: &str) {
        if let Some(i) = self.children.iter().position(|(n, _)| n == name) {
            let (_, mut child) = self.children.remove(i);
            terminate(&mut child);
        }
    }

    /// Start a service again (after [`LocalPipeline::kill`], or to swap in a new instance), with
    /// the arguments it had.
    pub fn respawn(&mut self, name: &str) -> Result<(), LaunchError> {
        let Some(name) = known(name) else {
            return Err(LaunchError::MissingBinary {
                path: self.bin_dir.join(format!("frsba-{name}")),
            });
        };
        self.kill(name);
        let extra = self.extra.get(name).cloned().unwrap_or_default();
        let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
        self.start_with(name, &extra)
    }

    /// Stop a service and start a new instance of it with extra arguments (e.g. the controller
    /// with `--kind pid`: a swap mid-run).
    pub fn swap(&mut self, name: &str, extra: &[&str]) -> Result<(), LaunchError> {
        let Some(name) = known(name) else {
            return Err(LaunchError::MissingBinary {
                path: self.bin_dir.join(format!("frsba-{name}")),
            });
        };
        if let Some(i) = self.children.iter().position(|(n, _)| n == name) {
            let (_, mut child) = self.children.remove(i);
            terminate(&mut child);
        }
        self.start_with(name, extra)
    }

    fn wait_ready(&mut self, name: &str, rx: &mpsc::Receiver<()>) -> Result<(), LaunchError> {
        let started = Instant::now();
        loop {
            if rx.recv_timeout(Duration::from_millis(50)).is_ok() {
                return Ok(());
            }
            if let Some((_, child)) = self.children.iter_mut().find(|(n, _)| n == name)
                && let Ok(Some(status)) = child.try_wait()
            {
                return Err(LaunchError::ExitedAtStart {
                    name: name.to_string(),
                    status: status.to_string(),
                });
            }
            if started.elapsed() > READY_TIMEOUT {
                return Err(LaunchError::NotReady {
                    name: name.to_string(),
                });
            }
        }
    }

    pub fn domain(&self) -> &str {
        &self.domain
    }

    /// Process id of a service (for fault-injection tests).
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.children
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c.id())
    }

    /// Stop every service in reverse start order (SIGTERM, then SIGKILL after 5 s) and reap it.
    pub fn stop(&mut self) {
        while let Some((_, mut child)) = self.children.pop() {
            terminate(&mut child);
        }
    }
}

fn terminate(child: &mut Child) {
    if let Ok(Some(_)) = child.try_wait() {
        return;
    }
    // SIGTERM: the services leave their loops and drop their iceoryx2 ports cleanly.
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
}

impl Drop for LocalPipeline {
    fn drop(&mut self) {
        self.stop();
    }
}
