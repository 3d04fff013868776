//! The hardware-in-the-loop emulator end to end: the built `frsba-plant-sim` on a copy of
//! `config/rigs/hil.toml` whose ports are in a temporary directory, in its own iceoryx2
//! domain, read and driven through the hosts' real serial code — `frsba-bridge`'s
//! `BridgeLink` on the board's link and `frsba-wt931`'s `Wt931Source` on the inclinometer's.
//!
//! Timing is asserted loosely (the machine may be loaded): statuses must come with consecutive
//! ticks and at least 80 % as many as the wall clock allows; the board's rules are asserted
//! exactly on the ticks the statuses report, which do not depend on timing.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use frsba_bridge::protocol::PRESSURE_LIMIT_OFF;
use frsba_bridge::{BridgeLink, Edges, Faults, Hello, NativePort, Schedule, Status};
use frsba_rig::{AngleBackend, Axis, RigConfig, ValveBackend};
use frsba_wire::OwnedDomain;
use frsba_wt931::{ArrivalClock, Wt931Source};

/// A test taking longer than this is hung: the emulator is killed and the test binary aborts.
const TEST_LIMIT: Duration = Duration::from_secs(60);
/// How long a status or the `ready` line may take before the test gives up.
const WAIT: Duration = Duration::from_secs(5);
const PERIOD_US: u16 = 5000;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `target/release/frsba-plant-sim`, next to the test executable's `deps/`.
fn binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let bin = exe
        .parent()
        .and_then(Path::parent)
        .unwrap()
        .join("frsba-plant-sim");
    assert!(
        bin.is_file(),
        "{} missing: run `cargo build --release -p service-plant-sim --bins` first",
        bin.display()
    );
    bin
}

/// A running emulator: killed and reaped when dropped (also when the test fails), its
/// temporary directory and domain removed after it.
struct Emulator {
    child: Child,
    dir: PathBuf,
    angle: PathBuf,
    bridge: PathBuf,
    stderr: Arc<Mutex<String>>,
    armed: Arc<AtomicBool>,
    _domain: OwnedDomain,
}

impl Emulator {
    fn start(tag: &str) -> Emulator {
        let domain = OwnedDomain::new(tag);
        let dir = std::env::temp_dir().join(domain.name());
        std::fs::create_dir_all(&dir).unwrap();
        // What `frsba up` does: the rig's relative ports resolved into the run directory.
        let rig = RigConfig::load(&repo().join("config/rigs/hil.toml"))
            .unwrap()
            .resolved(&dir);
        let (AngleBackend::Wt931 { port: angle, .. }, ValveBackend::Bridge { port: bridge, .. }) =
            (&rig.angle, &rig.valves)
        else {
            panic!("hil.toml is no longer a WT931 and bridge rig");
        };
        let (angle, bridge) = (angle.clone(), bridge.clone());
        let rig_file = dir.join("rig.toml");
        std::fs::write(&rig_file, rig.to_toml()).unwrap();
        let mut child = Command::new(binary())
            .env("FRSBA_CONFIG", repo().join("config"))
            .env("FRSBA_RIG", &rig_file)
            .env("FRSBA_DOMAIN", domain.name())
            .env_remove("FRSBA_FAULT")
            .env_remove("FRSBA_CPU")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let armed = Arc::new(AtomicBool::new(true));
        watchdog(tag, child.id(), armed.clone());
        let stderr = Arc::new(Mutex::new(String::new()));
        let mut err = child.stderr.take().unwrap();
        let collected = stderr.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = err.read(&mut buf) {
                if n == 0 {
                    break;
                }
                collected
                    .lock()
                    .unwrap()
                    .push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        });
        let (ready_tx, ready_rx) = mpsc::channel();
        let out = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if line.trim() == "ready" {
                    let _ = ready_tx.send(());
                }
            }
        });
        let emulator = Emulator {
            child,
            dir,
            angle,
            bridge,
            stderr,
            armed,
            _domain: domain,
        };
        assert!(
            ready_rx.recv_timeout(Duration::from_secs(20)).is_ok(),
            "no `ready` from the emulator; its stderr:\n{}",
            emulator.stderr()
        );
        emulator
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    /// SIGTERM, then: exits 0 within 2 s, its links are gone, and its exit summary (the
    /// `emulator stopped` line) is returned.
    fn stop(&mut self) -> String {
        let killed = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let asked = Instant::now();
        let exit = loop {
            if let Some(exit) = self.child.try_wait().unwrap() {
                break exit;
            }
            assert!(
                asked.elapsed() < Duration::from_secs(2),
                "still running 2 s after SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        assert!(exit.success(), "{exit}; stderr:\n{}", self.stderr());
        for link in [&self.angle, &self.bridge] {
            assert!(
                std::fs::symlink_metadata(link).is_err(),
                "{} left behind",
                link.display()
            );
        }
        // The stderr reader may still hold the pipe's last bytes.
        let deadline = Instant::now() + WAIT;
        loop {
            let stderr = self.stderr();
            if let Some(line) = stderr.lines().find(|l| l.contains("emulator stopped")) {
                eprintln!("{line}");
                return line.to_string();
            }
            assert!(Instant::now() < deadline, "no exit summary:\n{stderr}");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn bridge_link(&self) -> BridgeLink<NativePort> {
        BridgeLink::open(self.bridge.to_str().unwrap(), 250_000).unwrap()
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.armed.store(false, Ordering::Relaxed);
        if std::thread::panicking() {
            eprintln!("emulator stderr:\n{}", self.stderr());
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Kills `pid` and aborts the test binary once the test ran for [`TEST_LIMIT`], unless
/// disarmed: a hung emulator or host read fails the run instead of hanging it.
fn watchdog(tag: &str, pid: u32, armed: Arc<AtomicBool>) {
    let tag = tag.to_string();
    std::thread::spawn(move || {
        let start = Instant::now();
        while start.elapsed() < TEST_LIMIT {
            if !armed.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        if armed.load(Ordering::Relaxed) {
            eprintln!("watchdog: test {tag} exceeded {TEST_LIMIT:?}; killing {pid}");
            let _ = Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status();
            std::process::abort();
        }
    });
}

fn status(link: &mut BridgeLink<NativePort>) -> Status {
    link.poll_status(WAIT)
        .unwrap()
        .expect("a status every period")
}

/// HELLO at 5 ms with the rig's watchdog of 2 periods; the board's answer checked.
fn hello(link: &mut BridgeLink<NativePort>) {
    let ack = link
        .hello(Hello::new(2, PERIOD_US, PRESSURE_LIMIT_OFF), WAIT)
        .unwrap();
    assert_eq!(
        (ack.adc_bits, ack.period_us, ack.watchdog_periods),
        (14, PERIOD_US, 2),
        "hil.toml's adc_bits, the HELLO's period and watchdog"
    );
}

/// What the host saw while it charged: every status, and the wall time it took.
struct Charged {
    statuses: Vec<Status>,
    elapsed: Duration,
}

/// From the HELLO on, answers each status with a schedule for its own window (the charging
/// valve open, the exhaust closed) until tick `ticks`.
fn charge(link: &mut BridgeLink<NativePort>, ticks: u32) -> Charged {
    hello(link);
    let started = Instant::now();
    let mut statuses = Vec::new();
    loop {
        let s = status(link);
        assert!(
            !s.faults.contains(Faults::UNCONFIGURED),
            "after the HELLO: {s:?}"
        );
        statuses.push(s);
        if s.tick >= ticks {
            break;
        }
        link.send_schedule(&Schedule {
            window: s.tick,
            initial: [true, false],
            edges: [Edges::NONE, Edges::NONE],
        })
        .unwrap();
    }
    Charged {
        statuses,
        elapsed: started.elapsed(),
    }
}

/// Ticks one after the other from 0, and at least 80 % of what the wall clock allows.
fn assert_consecutive(statuses: &[Status], elapsed: Duration) {
    let gaps: Vec<(u32, u32)> = statuses
        .windows(2)
        .filter(|w| w[1].tick != w[0].tick + 1)
        .map(|w| (w[0].tick, w[1].tick))
        .collect();
    assert!(gaps.is_empty(), "ticks not consecutive: {gaps:?}");
    assert_eq!(statuses[0].tick, 0, "tick 0 follows the HELLO");
    let expected = elapsed.as_micros() as f64 / f64::from(PERIOD_US);
    assert!(
        statuses.len() as f64 >= 0.8 * expected,
        "{} statuses in {elapsed:?} (expected about {expected:.0})",
        statuses.len()
    );
}

/// The board's link: statuses every period with consecutive ticks, the chamber filling while
/// the host keeps the charging valve open, and the board's watchdog closing both valves from
/// `last_window + 2` once the host stops sending schedules.
#[test]
fn the_emulated_board_ticks_charges_and_closes_on_its_watchdog() {
    let mut emulator = Emulator::start("emu-board");
    let mut link = emulator.bridge_link();
    let first = status(&mut link);
    assert!(
        first.faults.contains(Faults::UNCONFIGURED),
        "an unconfigured board says so: {first:?}"
    );
    assert_eq!(first.coils, [false, false]);

    let charged = charge(&mut link, 300);
    let statuses = &charged.statuses;
    assert_consecutive(statuses, charged.elapsed);
    let chamber = |s: &Status| i64::from(s.chamber_counts);
    let (start, end) = (chamber(&statuses[0]), chamber(statuses.last().unwrap()));
    assert!(
        end > start + 1000,
        "the chamber fills while charging: {start} → {end} counts"
    );
    eprintln!(
        "{} statuses in {:?}; chamber {start} → {end} counts",
        statuses.len(),
        charged.elapsed
    );
    // Every accepted schedule charges, so a window starts charging unless the watchdog closed
    // it (a host's schedule late by two periods, the machine being busy), whatever the timing.
    for s in &statuses[1..] {
        let want = if s.faults.contains(Faults::WATCHDOG) {
            [false, false]
        } else {
            [true, false]
        };
        assert_eq!(s.coils, want, "tick {}: {}", s.tick, s.faults);
    }
    assert!(
        statuses.iter().any(|s| s.coils == [true, false]),
        "the charging coil was on"
    );

    // Silence: the board holds the last window's coils for one period, then closes both.
    let mut quiet = Vec::new();
    while quiet.len() < 20 {
        quiet.push(status(&mut link));
    }
    let last_window = quiet
        .last()
        .unwrap()
        .last_window
        .expect("schedules accepted");
    assert!(
        last_window + 2 <= quiet.last().unwrap().tick,
        "{last_window}"
    );
    let mut all: Vec<Status> = statuses.clone();
    all.extend(&quiet);
    assert_consecutive(&all, charged.elapsed);
    for s in all.iter().filter(|s| s.tick > last_window) {
        let watchdog = s.tick >= last_window + 2;
        assert_eq!(
            s.faults.contains(Faults::WATCHDOG),
            watchdog,
            "tick {} after last window {last_window}: {}",
            s.tick,
            s.faults
        );
        if watchdog {
            assert_eq!(s.coils, [false, false], "tick {}", s.tick);
        }
    }
    assert!(
        all.iter().any(|s| s.tick == last_window + 2),
        "the host saw the watchdog's tick"
    );
    let c = link.counters();
    assert_eq!(
        (c.seq_gaps, link.receiver_counters().bad_frames()),
        (0, 0),
        "no board frame lost or garbled"
    );
    drop(link);
    let summary = emulator.stop();
    assert!(summary.contains("host_frames_rejected=0"), "{summary}");
}

/// The inclinometer's link: fresh angle readings at about hil.toml's 200 Hz, and the bending
/// angle rising while the host charges the chamber through the board.
#[test]
fn the_emulated_wt931_streams_the_rising_angle_at_its_rate() {
    let mut emulator = Emulator::start("emu-wt931");
    let base = Instant::now();
    let source = Wt931Source::open(
        emulator.angle.to_str().unwrap(),
        115_200,
        Axis::Pitch,
        ArrivalClock::since(base),
    )
    .unwrap();
    let mut link = emulator.bridge_link();
    // The unconfigured board holds the valves closed: the actuator rests.
    let deadline = Instant::now() + WAIT;
    while source.latest().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    let before = source.latest().expect("angle frames arrive");
    let rest_deg = f64::from(before.counts) * 180.0 / 32768.0;
    assert!(rest_deg.abs() < 2.0, "at rest: {rest_deg}°");

    // Charge for 1.5 s, sampling the reading every 10 ms like a consumer would.
    let stop = AtomicBool::new(false);
    let sampler = std::thread::scope(|scope| {
        let sampler = scope.spawn(|| {
            let (mut fresh, mut total) = (0u32, 0u32);
            while !stop.load(Ordering::Relaxed) {
                total += 1;
                if source.latest_fresh(source.now_ns(), 20_000_000).is_ok() {
                    fresh += 1;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            (fresh, total)
        });
        let first = source.latest().unwrap();
        let charged = charge(&mut link, 300);
        let last = source.latest().unwrap();
        stop.store(true, Ordering::Relaxed);
        (first, last, charged, sampler.join().unwrap())
    });
    let (first, last, charged, (fresh, total)) = sampler;
    let frames = last.seq - first.seq;
    let rate_hz = frames as f64 / charged.elapsed.as_secs_f64();
    assert!(
        (160.0..=240.0).contains(&rate_hz),
        "{frames} angle frames in {:?}: {rate_hz:.0} Hz, hil.toml says 200",
        charged.elapsed
    );
    assert!(
        fresh * 10 >= total * 8,
        "a reading at most 20 ms old at {fresh} of {total} looks"
    );
    let risen_deg = f64::from(last.counts - first.counts) * 180.0 / 32768.0;
    eprintln!("{rate_hz:.1} Hz, fresh at {fresh} of {total} looks, angle +{risen_deg:.2}°");
    assert!(
        risen_deg > 5.0,
        "the angle rises while charging: {:.2}° → {:.2}°",
        f64::from(first.counts) * 180.0 / 32768.0,
        f64::from(last.counts) * 180.0 / 32768.0
    );
    let c = source.counters();
    assert_eq!(
        (c.bad_frames, c.other_frames),
        (0, 0),
        "angle frames only, none garbled"
    );
    drop((source, link));
    emulator.stop();
}

/// SIGTERM: the emulator exits 0 within 2 s and removes its links. Before that, a host that
/// closes its port and opens it again finds the board still there, and one that opens it at
/// another speed than the rig's is warned about.
#[test]
fn sigterm_ends_the_emulator_cleanly_and_removes_its_links() {
    let mut emulator = Emulator::start("emu-term");
    for link in [&emulator.angle, &emulator.bridge] {
        let target = std::fs::read_link(link).unwrap();
        assert!(
            target.starts_with("/dev/pts"),
            "{} → {}",
            link.display(),
            target.display()
        );
    }
    for _ in 0..2 {
        let mut link = emulator.bridge_link();
        hello(&mut link);
        assert_eq!(status(&mut link).tick, 0);
        drop(link);
        // No host on the line for a while: the board goes on sending into the terminal.
        std::thread::sleep(Duration::from_millis(100));
    }
    // A host at another speed than the rig's would hear noise from the real board: said.
    let wrong = BridgeLink::open(emulator.bridge.to_str().unwrap(), 115_200).unwrap();
    let deadline = Instant::now() + WAIT;
    while !emulator.stderr().contains("the host set 115200 baud") {
        assert!(Instant::now() < deadline, "{}", emulator.stderr());
        std::thread::sleep(Duration::from_millis(10));
    }
    drop(wrong);
    let summary = emulator.stop();
    assert!(summary.contains("hellos=2"), "{summary}");
}
