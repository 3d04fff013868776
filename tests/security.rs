//! The security basics of a run (docs/security.md), end to end: what `frsba up` and the other
//! commands write is the user's alone (directories 0700, files 0600, the run's iceoryx2 files in
//! /dev/shm and /tmp/iceoryx2 without group or other bits, sampled while it runs), no process of
//! a run listens on a network port, and nothing is left outside the run directory: $HOME, the
//! temporary directory and the working directory stay empty, iceoryx2 keeps nothing of the
//! domain. The test's own umask is the usual 022, so the modes are frsba's doing.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::collections::{BTreeMap, BTreeSet};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use frsba_system_tests::{KillOnDrop, Watchdog, bin_dir, config_dir, up_model};

/// iceoryx2 0.10's root directory (`config.global.root-path`, unchanged by frsba).
const ICEORYX2_ROOT: &str = "/tmp/iceoryx2";

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("frsba-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn mode(path: &Path) -> u32 {
    std::fs::symlink_metadata(path)
        .map(|m| m.permissions().mode() & 0o777)
        .unwrap_or(0)
}

/// Every entry under `dir` (not `dir` itself) with its mode; entries that vanish while being
/// listed are skipped.
fn tree(dir: &Path) -> BTreeMap<PathBuf, u32> {
    let mut out = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for entry in entries.filter_map(Result::ok) {
        let path = entry.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        out.insert(path.clone(), meta.permissions().mode() & 0o777);
        if meta.is_dir() {
            out.extend(tree(&path));
        }
    }
    out
}

fn assert_run_dir_modes(dir: &Path) {
    assert_eq!(mode(dir), 0o700, "{}", dir.display());
    let entries = tree(dir);
    assert!(!entries.is_empty(), "{} is empty", dir.display());
    for (path, m) in &entries {
        let want = if path.is_dir() { 0o700 } else { 0o600 };
        assert_eq!(*m, want, "{} has mode {m:o}", path.display());
    }
}

/// Socket inodes of /proc/net/{tcp,tcp6,udp,udp6} (IPv4 and IPv6) whose line `keep` accepts,
/// given the file's protocol and the line's columns.
fn inet_inodes(keep: impl Fn(&str, &[&str]) -> bool) -> BTreeSet<u64> {
    let mut out = BTreeSet::new();
    for proto in ["tcp", "tcp6", "udp", "udp6"] {
        let Ok(text) = std::fs::read_to_string(format!("/proc/net/{proto}")) else {
            continue;
        };
        for line in text.lines().skip(1) {
            let cols: Vec<&str> = line.split_whitespace().collect();
            if cols.len() > 9 && keep(proto, &cols) {
                out.extend(cols[9].parse::<u64>().ok().filter(|&i| i != 0));
            }
        }
    }
    out
}

/// The sockets that accept connections from the network: TCP in LISTEN (state 0A) and every
/// UDP socket (bound).
fn network_listener_inodes() -> BTreeSet<u64> {
    inet_inodes(|proto, cols| proto.starts_with("udp") || cols[3] == "0A")
}

/// Every TCP and UDP socket, whatever its state.
fn inet_socket_inodes() -> BTreeSet<u64> {
    inet_inodes(|_, _| true)
}

/// Inodes of the sockets process `pid` holds (its /proc/<pid>/fd links `socket:[N]`).
fn socket_inodes(pid: u32) -> BTreeSet<u64> {
    let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) else {
        return BTreeSet::new();
    };
    fds.filter_map(Result::ok)
        .filter_map(|fd| std::fs::read_link(fd.path()).ok())
        .filter_map(|link| {
            link.to_str()?
                .strip_prefix("socket:[")?
                .strip_suffix(']')?
                .parse()
                .ok()
        })
        .collect()
}

/// What under iceoryx2's root belongs to `domain`: its files (named with the domain prefix) and
/// the node directories that hold them.
fn iceoryx2_entries_of(domain: &str) -> BTreeMap<PathBuf, u32> {
    let mut out = BTreeMap::new();
    for (path, m) in tree(Path::new(ICEORYX2_ROOT)) {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with(domain) {
            let nodes = nodes_dir();
            if let Some(parent) = path
                .parent()
                .filter(|p| p.parent() == Some(nodes.as_path()))
            {
                out.insert(parent.to_path_buf(), mode(parent));
            }
            out.insert(path, m);
        }
    }
    out
}

fn nodes_dir() -> PathBuf {
    Path::new(ICEORYX2_ROOT).join("nodes")
}

fn names(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .map(|e| {
            e.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// `frsba up` in real time with $HOME, TMPDIR and the working directory of its own, sampled
/// while it tracks: the run's files are the user's alone, no process listens on the network;
/// afterwards nothing of the run is left outside its directory.
#[test]
fn a_run_is_private_opens_no_port_and_writes_only_its_run_directory() {
    let root = scratch("security");
    let (home, tmp, cwd) = (root.join("home"), root.join("tmp"), root.join("cwd"));
    for d in [&home, &tmp, &cwd] {
        std::fs::create_dir(d).unwrap();
    }
    // The look at /proc finds a listener when there is one: this test's own.
    let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let mine = socket_inodes(std::process::id());
    assert!(
        mine.intersection(&network_listener_inodes())
            .next()
            .is_some(),
        "the probe listener {probe:?} was not found in /proc"
    );
    drop(probe);
    let out = root.join("run");
    let model = up_model();
    let tmp_before = names(Path::new("/tmp"));
    let launcher = Command::new(bin_dir().join("frsba"))
        .args(["up", "--config", config_dir().to_str().unwrap()])
        .args(["--model", model.to_str().unwrap()])
        .args(["--clock", "realtime", "--duration-s", "4"])
        .args(["--out", out.to_str().unwrap()])
        .env("HOME", &home)
        .env("TMPDIR", &tmp)
        .env_remove("XDG_CONFIG_HOME")
        .env_remove("XDG_CACHE_HOME")
        .env_remove("XDG_DATA_HOME")
        .current_dir(&cwd)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let launcher_pid = launcher.id();
    let mut launcher = KillOnDrop(launcher);
    let _watchdog = Watchdog::new("security", Duration::from_secs(180), vec![launcher_pid]);

    // Live: wait for the tracking run (identification and relay done), then sample.
    let log_path = out.join("launcher.log");
    let started = Instant::now();
    let log = loop {
        let log = std::fs::read_to_string(&log_path).unwrap_or_default();
        if log.contains("ident: relay Ku") {
            break log;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no tracking run in time:\n{log}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let domain = log
        .split("topics in domain `")
        .nth(1)
        .and_then(|rest| rest.split('`').next())
        .unwrap_or_else(|| panic!("no domain in launcher.log:\n{log}"))
        .to_string();
    let mut pids: Vec<u32> = log
        .lines()
        .filter_map(|l| l.split("(pid ").nth(1))
        .filter_map(|rest| rest.trim_end_matches(')').parse().ok())
        .collect();
    assert_eq!(
        pids.len(),
        7,
        "the processes of process-compose.yaml:\n{log}"
    );
    pids.push(launcher_pid);
    let (mut shm_seen, mut sockets_seen, mut samples) = (BTreeSet::new(), 0, 0);
    while samples < 8 && launcher.0.try_wait().unwrap().is_none() {
        let shm = frsba_pipeline::local::domain_files(&domain);
        for name in &shm {
            let m = mode(&Path::new("/dev/shm").join(name));
            // A file removed between the listing and the look reads as 0.
            assert_eq!(m & 0o077, 0, "/dev/shm/{name} has mode {m:o}");
        }
        shm_seen.extend(shm);
        // iceoryx2 0.10 re-applies 0750 to every directory it makes (past the umask): the
        // group may list the names of a node's files but read none of them.
        for (path, m) in iceoryx2_entries_of(&domain) {
            let allowed = if path.is_dir() { 0o750 } else { 0o600 };
            assert_eq!(m & !allowed, 0, "{} has mode {m:o}", path.display());
        }
        let (listeners, inet) = (network_listener_inodes(), inet_socket_inodes());
        for &pid in &pids {
            let held = socket_inodes(pid);
            sockets_seen += held.len();
            let open: Vec<_> = held.intersection(&listeners).collect();
            assert!(
                open.is_empty(),
                "pid {pid} listens on the network: {open:?}"
            );
            // Nor does it talk to the network at all (no Rerun connection, no analytics): its
            // sockets are iceoryx2's Unix datagram sockets and the launcher's pipes.
            let any: Vec<_> = held.intersection(&inet).collect();
            assert!(any.is_empty(), "pid {pid} holds TCP/UDP sockets: {any:?}");
        }
        samples += 1;
        std::thread::sleep(Duration::from_millis(250));
    }
    assert!(
        samples >= 4,
        "the run ended before it was sampled ({samples} samples)"
    );
    assert!(shm_seen.len() > 20, "few /dev/shm files seen: {shm_seen:?}");
    assert!(
        sockets_seen > 0,
        "no socket seen: the look at /proc found nothing"
    );
    let status = launcher.0.wait().unwrap();
    let log = std::fs::read_to_string(&log_path).unwrap();
    assert!(status.success(), "frsba up failed ({status}):\n{log}");

    // Afterwards: the run directory is private and complete…
    assert_run_dir_modes(&out);
    let files = names(&out);
    for name in [
        "recording.mcap",
        "viewer.rrd",
        "run.json",
        "run.csv",
        "run.png",
        "model.toml",
        "launcher.log",
    ] {
        assert!(
            files.contains(name),
            "no {name} in the run directory: {files:?}"
        );
    }
    // …and nothing is left elsewhere.
    for (what, dir) in [
        ("$HOME", &home),
        ("TMPDIR", &tmp),
        ("the working directory", &cwd),
    ] {
        assert!(
            tree(dir).is_empty(),
            "the run wrote into {what}: {:?}",
            tree(dir)
        );
    }
    let left = frsba_pipeline::local::domain_files(&domain);
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    let left = iceoryx2_entries_of(&domain);
    assert!(left.is_empty(), "left under {ICEORYX2_ROOT}: {left:?}");
    let new_in_tmp: Vec<String> = names(Path::new("/tmp"))
        .difference(&tmp_before)
        .filter(|n| n.contains(&domain) || n.starts_with("frsba-config") || n.contains("rerun"))
        .cloned()
        .collect();
    assert!(new_in_tmp.is_empty(), "new in /tmp: {new_in_tmp:?}");
    std::fs::remove_dir_all(&root).unwrap();
}

/// `frsba study`, `run`, `report` and `export` write owner-only directories and files too,
/// and `report` (which unpacks the recording's configuration into the temporary directory)
/// leaves the temporary directory as it found it.
#[test]
fn every_command_writes_owner_only_files_and_cleans_its_temporary_files() {
    let root = scratch("security-commands");
    let tmp = root.join("tmp");
    std::fs::create_dir(&tmp).unwrap();
    let frsba = |args: &[&str]| {
        let out = Command::new(bin_dir().join("frsba"))
            .args(args)
            .env("TMPDIR", &tmp)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "frsba {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let config = config_dir();
    let config = config.to_str().unwrap();
    let dir = |name: &str| root.join(name).to_str().unwrap().to_string();
    frsba(&[
        "study",
        "--seeds",
        "1",
        "--config",
        config,
        "--out",
        &dir("study"),
    ]);
    assert_run_dir_modes(&root.join("study"));
    frsba(&[
        "run",
        "--config",
        config,
        "--controller",
        "arc",
        "--trajectory",
        "T1",
        "--duration-s",
        "2",
        "--out",
        &dir("run"),
    ]);
    assert_run_dir_modes(&root.join("run"));
    // A recording to read back: a short lockstep main job.
    frsba(&[
        "up",
        "--config",
        config,
        "--model",
        up_model().to_str().unwrap(),
        "--trajectory",
        "T1",
        "--duration-s",
        "1",
        "--out",
        &dir("up"),
    ]);
    assert_run_dir_modes(&root.join("up"));
    let rec = root.join("up").join("recording.mcap");
    let json = root.join("report").join("report.json");
    frsba(&[
        "report",
        rec.to_str().unwrap(),
        "--out",
        &dir("report"),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_run_dir_modes(&root.join("report"));
    frsba(&["export", rec.to_str().unwrap(), "--csv", &dir("csv")]);
    assert_run_dir_modes(&root.join("csv"));
    assert!(tree(&tmp).is_empty(), "left in TMPDIR: {:?}", tree(&tmp));
    std::fs::remove_dir_all(&root).unwrap();
}
