//! The fuzz loop, and the parent that keeps it honest.
//!
//! A crash is a panic, an abort, or a hang; a *violation* is an answer that breaks the parser's
//! contract without crashing (an error that does not name the file, a partial read without a
//! warning). Panics and violations are caught in process (`catch_unwind`). An abort cannot be:
//! an allocation failure or a stack overflow ends the process. So every target runs in a
//! **child process** — the test binary re-executed with `--exact <target>` — under an address
//! space limit (`ulimit -v`, [`memory_limit_mb`]), so a forged length makes the allocation fail
//! (and the child abort) instead of taking the machine's memory. Before each input the child
//! writes it to a scratch file (one `pwrite`); when the child dies by a signal, or overruns its
//! time, the parent copies the scratch file into `crashes/<target>/` as the crash case.
//!
//! Mutation without coverage instrumentation (stable Rust has no `-C instrument-coverage`
//! feedback at run time): the *coverage proxy* is the set of distinct outcome signatures each
//! target returns — which error, which kind of damage, which parts parsed — with numbers
//! blanked. An input with a new signature joins the corpus, so the search climbs into new
//! behaviour; the count of signatures is the figure reported.
//!
//! Every input under `corpus/<target>/` and `crashes/<target>/` is replayed (also in a child)
//! before fuzzing, so a crash once found is a regression case forever.

use std::collections::{BTreeSet, HashSet};
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::FileExt;
use std::os::unix::process::ExitStatusExt;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use crate::mutate::{byte_mutation, token_mutation};
use crate::rng::Rng;

/// Run one input: `Ok(signature)` (the coverage proxy), or `Err(violation)`.
pub type RunFn = fn(&[u8]) -> Result<String, String>;
/// A structure-aware mutation; `other` is another corpus entry to splice from.
pub type MutateFn = fn(&mut Vec<u8>, &[u8], &mut Rng);

/// One parser under test.
#[derive(Debug)]
pub struct Target {
    /// Also the name of its test function and of its corpus and crash directories.
    pub name: &'static str,
    /// Seed inputs made at run time (e.g. a recording written by our writer), beside the files
    /// of `corpus/<name>/`.
    pub seeds: fn() -> Vec<Vec<u8>>,
    pub run: RunFn,
    pub mutate: Option<MutateFn>,
    /// Text input: token mutations apply.
    pub text: bool,
    /// Inputs are cut to this length.
    pub max_bytes: usize,
}

/// Seconds per target (`FRSBA_FUZZ_SECONDS`, default 4).
pub fn seconds() -> f64 {
    env_number("FRSBA_FUZZ_SECONDS").unwrap_or(4.0)
}

/// The child's address space limit in MiB (`FRSBA_FUZZ_MEMORY_MB`, default 2048).
pub fn memory_limit_mb() -> u64 {
    env_number("FRSBA_FUZZ_MEMORY_MB").map_or(2048, |v| v as u64)
}

fn env_number(name: &str) -> Option<f64> {
    std::env::var(name).ok()?.trim().parse().ok()
}

/// `tests/fuzz/`.
fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn corpus_dir(target: &str) -> PathBuf {
    crate_dir().join("corpus").join(target)
}

pub fn crashes_dir(target: &str) -> PathBuf {
    crate_dir().join("crashes").join(target)
}

/// The files of a directory, sorted (none if it does not exist).
fn files_in(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && p.file_name().is_none_or(|n| n != ".gitkeep"))
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

/// FNV-1a, 64 bits: names a crash file by its contents.
fn fnv64(data: &[u8]) -> u64 {
    data.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Digits blanked, so two messages that differ only in offsets and values are one signature.
pub fn normalize(text: &str) -> String {
    let mut out = String::with_capacity(text.len().min(160));
    let mut last_digit = false;
    for c in text.chars().take(160) {
        if c.is_ascii_digit() {
            if !last_digit {
                out.push('#');
            }
            last_digit = true;
        } else {
            out.push(c);
            last_digit = false;
        }
    }
    out
}

/// Store a crash input; returns its path.
fn save_crash(target: &str, kind: &str, input: &[u8]) -> PathBuf {
    let dir = crashes_dir(target);
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join(format!("{kind}-{:016x}.bin", fnv64(input)));
    let _ = std::fs::write(&path, input);
    path
}

/// What one target's fuzzing found and did.
#[derive(Debug, Default)]
pub struct Report {
    pub target: String,
    pub seed: u64,
    pub seconds: f64,
    pub execs: u64,
    pub corpus: usize,
    pub signatures: usize,
    pub replayed: usize,
    /// Peak resident memory of a child, KiB.
    pub max_rss_kib: u64,
    /// "kind file: message" per crash.
    pub crashes: Vec<String>,
}

impl Report {
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "target": self.target,
            "seed": self.seed,
            "seconds": self.seconds,
            "execs": self.execs,
            "execs_per_s": if self.seconds > 0.0 { self.execs as f64 / self.seconds } else { 0.0 },
            "corpus": self.corpus,
            "signatures": self.signatures,
            "replayed": self.replayed,
            "max_rss_kib": self.max_rss_kib,
            "crashes": self.crashes,
        })
    }
}

const LINE: &str = "FRSBA-FUZZ";

/// The test body of a target: in the child, fuzz or replay; in the parent, run the children
/// and fail with the crash files if there are any.
///
/// `tmp` is where the figures (`fuzz-<target>.json`) and the scratch file go: the test passes
/// `env!("CARGO_TARGET_TMPDIR")`.
pub fn run_test(target: &Target, tmp: &Path) {
    if let Ok(name) = std::env::var("FRSBA_FUZZ_CHILD") {
        if name == target.name {
            child(target);
        }
        return;
    }
    let report = parent(target, tmp);
    let json = report.to_json();
    println!("{LINE} result {json}");
    let out = tmp.join(format!("fuzz-{}.json", target.name));
    let _ = std::fs::write(&out, format!("{json:#}\n"));
    assert!(
        report.crashes.is_empty(),
        "fuzz target `{}`: {} crash(es), inputs kept in {}:\n  {}",
        target.name,
        report.crashes.len(),
        crashes_dir(target.name).display(),
        report.crashes.join("\n  ")
    );
}

/// What a child printed and how it ended.
struct ChildRun {
    lines: Vec<String>,
    /// None: exited normally with this code; Some: killed (signal or our timeout).
    died: Option<String>,
}

fn spawn_child(target: &Target, mode: &str, seconds: f64, seed: u64, scratch: &Path) -> ChildRun {
    let exe = std::env::current_exe().unwrap_or_default();
    let mut child = match Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v {} && exec \"$0\" \"$@\"",
            memory_limit_mb() * 1024
        ))
        .arg(&exe)
        .args(["--exact", target.name, "--nocapture", "--test-threads=1"])
        .env("FRSBA_FUZZ_CHILD", target.name)
        .env("FRSBA_FUZZ_MODE", mode)
        .env("FRSBA_FUZZ_SECONDS", format!("{seconds}"))
        .env("FRSBA_FUZZ_SEED", seed.to_string())
        .env("FRSBA_FUZZ_SCRATCH", scratch)
        // The tools parse on their main thread (8 MiB of stack); libtest's threads get 2 MiB.
        .env("RUST_MIN_STACK", (8u64 << 20).to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
    {
        Ok(c) => c,
        Err(e) => {
            return ChildRun {
                lines: Vec::new(),
                died: Some(format!("cannot start {}: {e}", exe.display())),
            };
        }
    };
    let stdout = child.stdout.take();
    let reader = std::thread::spawn(move || {
        stdout.map_or_else(Vec::new, |s| {
            BufReader::new(s)
                .lines()
                .map_while(Result::ok)
                .filter_map(|l| l.find(LINE).map(|i| l[i..].to_string()))
                .collect::<Vec<_>>()
        })
    });
    // Time to make the seeds and replay the corpus, beyond the fuzzing time.
    let deadline = Instant::now() + Duration::from_secs_f64(seconds + 30.0 + seconds / 10.0);
    let died = loop {
        match child.try_wait() {
            Ok(Some(status)) => {
                break match (status.code(), status.signal()) {
                    (Some(0), _) => None,
                    (_, Some(sig)) => Some(format!("killed by signal {sig}")),
                    (Some(code), None) => Some(format!("exited with status {code}")),
                    (None, None) => Some("ended without a status".into()),
                };
            }
            Ok(None) if Instant::now() > deadline => {
                let _ = child.kill();
                let _ = child.wait();
                break Some("hang: the child overran its time and was killed".into());
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => break Some(format!("cannot wait for the child: {e}")),
        }
    };
    ChildRun {
        lines: reader.join().unwrap_or_default(),
        died,
    }
}

/// The input the child was running when it died: `[len: u64 LE][bytes]` in the scratch file.
fn scratch_input(scratch: &Path) -> Option<Vec<u8>> {
    let bytes = std::fs::read(scratch).ok()?;
    let len = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?) as usize;
    bytes.get(8..8 + len).map(<[u8]>::to_vec)
}

fn parent(target: &Target, tmp: &Path) -> Report {
    let seconds = seconds();
    let base_seed = env_number("FRSBA_FUZZ_SEED").map_or_else(
        || {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64)
        },
        |s| s as u64,
    );
    let _ = std::fs::create_dir_all(tmp);
    let scratch = tmp.join(format!(
        "fuzz-{}-{}.scratch",
        target.name,
        std::process::id()
    ));
    let mut report = Report {
        target: target.name.to_string(),
        seed: base_seed,
        ..Report::default()
    };
    let absorb = |report: &mut Report, run: &ChildRun, mode: &str| {
        let mut last_at = None;
        for l in &run.lines {
            let rest = &l[LINE.len()..].trim_start();
            if let Some(c) = rest.strip_prefix("crash ") {
                report.crashes.push(c.to_string());
            } else if let Some(p) = rest.strip_prefix("at ") {
                last_at = Some(p.to_string());
            } else if let Some(j) = rest.strip_prefix("stats ")
                && let Ok(v) = serde_json::from_str::<serde_json::Value>(j)
            {
                let n = |k: &str| v.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
                report.execs += n("execs");
                report.replayed += n("replayed") as usize;
                report.corpus = report.corpus.max(n("corpus") as usize);
                report.signatures = report.signatures.max(n("signatures") as usize);
                report.max_rss_kib = report.max_rss_kib.max(n("max_rss_kib"));
                report.seconds += v
                    .get("seconds")
                    .and_then(serde_json::Value::as_f64)
                    .unwrap_or(0.0);
            }
        }
        if let Some(why) = &run.died {
            if why.starts_with("exited") {
                // A panic that escaped the harness's own code (the target's are caught):
                // a bug of the harness, not an input to keep.
                report
                    .crashes
                    .push(format!("harness: the {mode} child {why}"));
                return;
            }
            let kind = if why.starts_with("hang") {
                "hang"
            } else {
                "abort"
            };
            match (mode, last_at) {
                ("replay", Some(file)) => report.crashes.push(format!("{kind} {file}: {why}")),
                _ => match scratch_input(&scratch) {
                    Some(input) => {
                        let path = save_crash(target.name, kind, &input);
                        report
                            .crashes
                            .push(format!("{kind} {}: {why}", path.display()));
                    }
                    None => report
                        .crashes
                        .push(format!("{kind} (input unknown): {why}")),
                },
            }
        }
    };
    let run = spawn_child(target, "replay", 0.0, base_seed, &scratch);
    absorb(&mut report, &run, "replay");
    let started = Instant::now();
    for round in 0..5u64 {
        let left = seconds - started.elapsed().as_secs_f64();
        if left < 0.2 {
            break;
        }
        let run = spawn_child(
            target,
            "fuzz",
            left,
            base_seed.wrapping_add(round),
            &scratch,
        );
        absorb(&mut report, &run, "fuzz");
        if run.died.is_none() {
            break;
        }
    }
    let _ = std::fs::remove_file(&scratch);
    report
}

static LAST_PANIC: Mutex<String> = Mutex::new(String::new());

/// Peak resident set of this process, KiB (`VmHWM`).
fn max_rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

/// One input through the target, with the input in the scratch file first.
struct Runner<'a> {
    target: &'a Target,
    scratch: Option<File>,
    /// Crash kinds and messages already reported (one file per distinct crash).
    seen: HashSet<String>,
}

impl Runner<'_> {
    fn run(&mut self, input: &[u8]) -> Result<String, (String, String)> {
        if let Some(f) = &self.scratch {
            let mut framed = (input.len() as u64).to_le_bytes().to_vec();
            framed.extend_from_slice(input);
            let _ = f.write_all_at(&framed, 0);
        }
        match catch_unwind(AssertUnwindSafe(|| (self.target.run)(input))) {
            Ok(Ok(signature)) => Ok(signature),
            Ok(Err(violation)) => Err(("violation".into(), violation)),
            Err(_) => {
                let message = LAST_PANIC.lock().map(|m| m.clone()).unwrap_or_default();
                Err(("panic".into(), message))
            }
        }
    }

    /// Report a crash once per distinct (kind, message); `known` is its file if it has one.
    fn report(&mut self, kind: &str, message: &str, input: &[u8], known: Option<&Path>) {
        if !self.seen.insert(format!("{kind} {}", normalize(message))) && known.is_none() {
            return;
        }
        let path = known.map_or_else(
            || save_crash(self.target.name, kind, input),
            Path::to_path_buf,
        );
        let one_line = message.replace('\n', " | ");
        println!("{LINE} crash {kind} {}: {one_line}", path.display());
    }
}

fn child(target: &Target) {
    std::panic::set_hook(Box::new(|info| {
        if let Ok(mut m) = LAST_PANIC.lock() {
            *m = info.to_string();
        }
    }));
    let mode = std::env::var("FRSBA_FUZZ_MODE").unwrap_or_default();
    let scratch = std::env::var("FRSBA_FUZZ_SCRATCH")
        .ok()
        .and_then(|p| File::create(p).ok());
    let mut runner = Runner {
        target,
        scratch,
        seen: HashSet::new(),
    };
    let started = Instant::now();
    let files: Vec<PathBuf> = files_in(&corpus_dir(target.name))
        .into_iter()
        .chain(files_in(&crashes_dir(target.name)))
        .collect();
    if mode == "replay" {
        for path in &files {
            println!("{LINE} at {}", path.display());
            let _ = std::io::stdout().flush();
            let input = std::fs::read(path).unwrap_or_default();
            if let Err((kind, message)) = runner.run(&input) {
                runner.report(&kind, &message, &input, Some(path));
            }
        }
        let stats = serde_json::json!({ "replayed": files.len(), "max_rss_kib": max_rss_kib() });
        println!("{LINE} stats {stats}");
        return;
    }
    let seconds = seconds();
    let mut rng = Rng::new(env_number("FRSBA_FUZZ_SEED").map_or(1, |s| s as u64));
    let mut corpus: Vec<Vec<u8>> = (target.seeds)();
    corpus.extend(files.iter().filter_map(|p| std::fs::read(p).ok()));
    let seeds = corpus.len();
    let mut signatures = BTreeSet::new();
    for input in corpus.clone() {
        match runner.run(&input) {
            Ok(sig) => {
                signatures.insert(sig);
            }
            Err((kind, message)) => runner.report(&kind, &message, &input, None),
        }
    }
    if corpus.is_empty() {
        corpus.push(Vec::new());
    }
    let fuzz_start = Instant::now();
    let deadline = fuzz_start + Duration::from_secs_f64(seconds);
    let mut execs = 0u64;
    while Instant::now() < deadline {
        let mut input = rng.pick(&corpus).clone();
        let other = rng.pick(&corpus).clone();
        for _ in 0..1 + rng.below(4) {
            match (target.mutate, rng.below(3)) {
                (Some(m), 0) => m(&mut input, &other, &mut rng),
                (_, 1) if target.text => token_mutation(&mut input, &other, &mut rng),
                _ => byte_mutation(&mut input, &other, &mut rng),
            }
        }
        input.truncate(target.max_bytes);
        execs += 1;
        match runner.run(&input) {
            Ok(sig) => {
                if signatures.insert(sig) {
                    if corpus.len() < 4096 {
                        corpus.push(input);
                    } else {
                        let i = seeds + rng.below(corpus.len() - seeds);
                        corpus[i] = input;
                    }
                }
            }
            Err((kind, message)) => runner.report(&kind, &message, &input, None),
        }
    }
    let stats = serde_json::json!({
        "execs": execs,
        "seconds": fuzz_start.elapsed().as_secs_f64(),
        "setup_seconds": (fuzz_start - started).as_secs_f64(),
        "corpus": corpus.len(),
        "signatures": signatures.len(),
        "max_rss_kib": max_rss_kib(),
    });
    println!("{LINE} stats {stats}");
}
