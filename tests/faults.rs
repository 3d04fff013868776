//! The fault matrix (docs/faults.md), one test per row: every process of `frsba up` × SIGKILL,
//! SIGSTOP for 2 s, an exit with an error at start, an exit mid-run — in lockstep and in real
//! time. Each fault is injected by the process itself (`frsba up --fault PROCESS=FAULT`) at a
//! chosen sample of the tracking run, so the lockstep rows (a tracking run takes a tenth of a
//! second there) hit the run where they mean to.
//!
//! What each row checks is the wanted behaviour of docs/faults.md: the chain's stages are
//! restarted and tracking resumes from the current sample (with the valves closed within two
//! control periods in real time), the sinks are restarted and the gap is reported, plant-sim
//! and ident end the run with a message naming them, a finished recording and the valves
//! closed. Measured figures are printed (`--nocapture`) for the table in docs/faults.md.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{OnceLock, RwLock};
use std::time::Duration;

use frsba_orchestrator::orchestrator::CoilSummary;
use frsba_record::{End, Recording};
use frsba_system_tests::{Watchdog, bin_dir, config_dir, up_model};
use frsba_wire::EpisodeKind;

/// Real-time rows run alone (their timing is what they check); lockstep rows share the machine.
static MACHINE: RwLock<()> = RwLock::new(());

/// The sample of the tracking run the faults fire at.
const AT_LOCKSTEP: u64 = 600;
const AT_REALTIME: u64 = 400;
/// Tracking durations: 3000 samples in lockstep, 1200 in real time.
const DURATION_LOCKSTEP_S: &str = "15";
const DURATION_REALTIME_S: &str = "6";
/// A sink runs behind a lockstep chain by up to its queue (4096 samples): its rows track for
/// 12000 samples, so the sink meets the fault while tracking still runs.
const DURATION_LOCKSTEP_SINK_S: &str = "60";
/// 200 Hz.
const PERIOD_MS: f64 = 5.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Clock {
    Lockstep,
    Realtime,
}

/// What one `frsba up` left.
struct Outcome {
    code: Option<i32>,
    text: String,
    out: PathBuf,
}

impl Outcome {
    fn json(&self) -> serde_json::Value {
        let text = std::fs::read_to_string(self.out.join("run.json"))
            .unwrap_or_else(|e| panic!("no run.json ({e}):\n{}", self.text));
        serde_json::from_str(&text).unwrap()
    }

    fn l2e(&self) -> f64 {
        self.json()["indexes"]["L2_e"].as_f64().unwrap()
    }

    /// Every segment of the recording, in order.
    fn segments(&self) -> Vec<Recording> {
        frsba_record::reader::segments_in(&self.out)
            .iter()
            .map(|p| frsba_record::reader::read_file(p).unwrap())
            .collect()
    }

    /// The tracking episode's samples, from every segment.
    fn tracking(&self) -> Tracking {
        let mut t = Tracking::default();
        for rec in self.segments() {
            let Some(e) = frsba_record::replay::episodes(&rec.topics)
                .into_iter()
                .find(|e| e.is(EpisodeKind::Tracking))
            else {
                continue;
            };
            let id = e.header.episode;
            let topics = &rec.topics;
            t.commands.extend(
                topics
                    .commands
                    .iter()
                    .filter(|c| c.header.episode == id)
                    .map(|c| c.header.seq),
            );
            t.coils.extend(
                topics
                    .coils
                    .iter()
                    .filter(|c| c.header.episode == id)
                    .map(CoilSummary::of)
                    .map(|c| (c.k, c.any_on, c.safety_state)),
            );
            t.valves.extend(
                topics
                    .truth
                    .iter()
                    .filter(|s| s.header.episode == id)
                    .map(|s| (s.header.seq, s.valve_open != [0, 0])),
            );
        }
        t.commands.sort_unstable();
        t.commands.dedup();
        t.coils.sort_unstable();
        t.coils.dedup_by_key(|c| c.0);
        t.valves.sort_unstable();
        t.valves.dedup_by_key(|v| v.0);
        t
    }

    fn restarts(&self) -> Vec<serde_json::Value> {
        self.json()["restarts"]
            .as_array()
            .cloned()
            .unwrap_or_default()
    }
}

#[derive(Debug, Default)]
struct Tracking {
    /// Samples that got a command.
    commands: Vec<u64>,
    /// Per window: whether the driver's schedule energized a coil, and its safety state.
    coils: Vec<(u64, bool, u8)>,
    /// Per sample: whether a valve was open at the plant.
    valves: Vec<(u64, bool)>,
}

/// The longest run of missing samples in `seqs` (sorted): (last before it, first after it).
fn longest_gap(seqs: &[u64]) -> (u64, u64) {
    seqs.windows(2)
        .map(|w| (w[0], w[1]))
        .max_by_key(|(a, b)| b - a)
        .unwrap()
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("frsba-fault-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `frsba up` (ARC on T1) with `fault` injected, under a watchdog.
fn up(tag: &str, clock: Clock, lockstep_s: &str, fault: Option<&str>) -> Outcome {
    let out = scratch(tag);
    let mut args = vec![
        "up".to_string(),
        "--config".into(),
        config_dir().display().to_string(),
        "--trajectory".into(),
        "T1".into(),
        // The faults hit the tracking run: one identification serves every row.
        "--model".into(),
        up_model().display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    match clock {
        Clock::Lockstep => args.extend(["--duration-s".into(), lockstep_s.into()]),
        Clock::Realtime => args.extend([
            "--duration-s".into(),
            DURATION_REALTIME_S.into(),
            "--clock".into(),
            "realtime".into(),
        ]),
    }
    if let Some(f) = fault {
        args.extend(["--fault".into(), f.to_string()]);
    }
    let child = Command::new(bin_dir().join("frsba"))
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let _watchdog = Watchdog::new(tag, Duration::from_secs(180), vec![child.id()]);
    let o = child.wait_with_output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let outcome = Outcome {
        code: o.status.code(),
        text,
        out,
    };
    // Whatever happened, the run's domain leaves nothing in /dev/shm.
    let domain = outcome
        .text
        .split("topics in domain `")
        .nth(1)
        .and_then(|r| r.split('`').next())
        .map(str::to_string);
    if let Some(d) = domain {
        let left = frsba_pipeline::local::domain_files(&d);
        assert!(left.is_empty(), "{tag}: left in /dev/shm: {left:?}");
    }
    outcome
}

/// The unbroken lockstep run of `duration_s` the lockstep rows are compared with
/// (deterministic).
fn reference_l2e(duration_s: &str) -> f64 {
    static REF: OnceLock<std::sync::Mutex<std::collections::BTreeMap<String, f64>>> =
        OnceLock::new();
    let map = REF.get_or_init(Default::default);
    let mut map = map.lock().unwrap_or_else(|e| e.into_inner());
    *map.entry(duration_s.to_string()).or_insert_with(|| {
        let o = up(
            &format!("reference-{duration_s}"),
            Clock::Lockstep,
            duration_s,
            None,
        );
        assert_eq!(o.code, Some(0), "{}", o.text);
        o.l2e()
    })
}

fn complete(o: &Outcome, what: &str) {
    assert_eq!(
        o.code,
        Some(0),
        "{what}: the run must complete:\n{}",
        o.text
    );
}

fn failed_naming(o: &Outcome, process: &str, what: &str) {
    assert!(
        o.code.is_some_and(|c| c != 0),
        "{what}: the run must fail: {:?}\n{}",
        o.code,
        o.text
    );
    assert!(
        o.text.contains(&format!("`{process}`")),
        "{what}: no message names `{process}`:\n{}",
        o.text
    );
}

/// The valves are closed at the end: the last schedule the driver published energizes no
/// coil, and the recording is finished.
fn finished_with_valves_closed(o: &Outcome, what: &str) {
    let segments = o.segments();
    let first = segments
        .first()
        .unwrap_or_else(|| panic!("{what}: no recording"));
    assert_eq!(
        first.end,
        End::Complete,
        "{what}: recording.mcap not finished"
    );
    let last = segments
        .iter()
        .rev()
        .find_map(|r| r.topics.coils.last().copied())
        .unwrap_or_else(|| panic!("{what}: no coil schedule recorded"));
    assert!(
        !CoilSummary::of(&last).any_on && last.applied_duty == [0.0; 2],
        "{what}: the last schedule energizes a coil: {last:?}"
    );
}

/// A restart of `process` recorded in the run JSON at `at` (lockstep: exactly the fault's
/// sample; real time: after it). Returns the wall time it took, ms.
fn restarted(o: &Outcome, process: &str, at: u64, clock: Clock, what: &str) -> f64 {
    let r = o.restarts();
    let hit = r
        .iter()
        .find(|r| r["process"] == process && r["what"].as_str().unwrap().starts_with("tracking"))
        .unwrap_or_else(|| {
            panic!(
                "{what}: no restart of {process} in run.json: {r:?}\n{}",
                o.text
            )
        });
    let sample = hit["at_sample"].as_u64().unwrap();
    match clock {
        Clock::Lockstep => assert_eq!(sample, at, "{what}: resumed at another sample"),
        Clock::Realtime => assert!(sample > at, "{what}: resumed at {sample} ≤ {at}"),
    }
    hit["resumed_after_ms"].as_f64().unwrap()
}

/// Real time: the driver's schedules energize no coil from two periods after the last command
/// before the outage until the first command after it. Returns (closure ms after the last
/// command's window, outage ms).
fn closed_while_commands_are_missing(o: &Outcome, what: &str) -> (f64, f64) {
    let t = o.tracking();
    let (last, next) = longest_gap(&t.commands);
    assert!(next - last > 10, "{what}: no outage in the commands");
    let closed_from = t
        .coils
        .iter()
        .find(|(k, on, _)| *k > last && !on)
        .map(|(k, _, _)| *k)
        .unwrap_or_else(|| panic!("{what}: no closed window after command {last}"));
    assert!(
        closed_from <= last + 2,
        "{what}: valves closed at window {closed_from}, more than two periods after command {last}"
    );
    let open_during: Vec<u64> = t
        .coils
        .iter()
        .filter(|(k, on, _)| *k >= last + 2 && *k < next && *on)
        .map(|(k, _, _)| *k)
        .collect();
    assert!(
        open_during.is_empty(),
        "{what}: coils energized without commands at {open_during:?}"
    );
    assert!(
        t.coils.iter().any(|c| c.0 > next && c.2 == 0 && c.1),
        "{what}: the valves were never driven again"
    );
    (
        (closed_from - last) as f64 * PERIOD_MS,
        (next - last) as f64 * PERIOD_MS,
    )
}

/// Real time, a controller or sensor stopped (SIGSTOP): its backlog comes late, and the driver
/// rejects it as stale, so the commands have no gap — the driver's safe windows (watchdog, or
/// pressure fault while the sensor is silent) show the outage. Every one of them energizes no coil, and normal windows follow. Returns the
/// outage, ms.
fn closed_while_the_watchdog_holds(o: &Outcome, what: &str) -> f64 {
    // Watchdog (1), or fault (3): a chamber reading as old as the watchdog is no reading.
    const NORMAL: u8 = 0;
    let t = o.tracking();
    let mut longest = (0usize, 0usize);
    let mut i = 0;
    while i < t.coils.len() {
        let j = (i..t.coils.len())
            .find(|&j| t.coils[j].2 == NORMAL)
            .unwrap_or(t.coils.len());
        if j - i > longest.1 - longest.0 {
            longest = (i, j);
        }
        i = j + 1;
    }
    let run = &t.coils[longest.0..longest.1];
    assert!(
        run.len() > 10,
        "{what}: no watchdog outage ({} windows)",
        run.len()
    );
    let open: Vec<u64> = run.iter().filter(|c| c.1).map(|c| c.0).collect();
    assert!(
        open.is_empty(),
        "{what}: coils energized under the watchdog at {open:?}"
    );
    assert!(
        t.coils[longest.1..].iter().any(|c| c.2 == NORMAL && c.1),
        "{what}: the valves were never driven again"
    );
    run.len() as f64 * PERIOD_MS
}

/// Real time, valve driver gone: at the plant, the simulated board keeps the coils as the
/// driver's last schedule left them for one period and its watchdog switches them off at the
/// start of the second (plant.toml `board_watchdog_periods = 2`); the valves close one closing
/// delay (1.5 ms) later, so no valve is open at a sample from three periods after the driver's
/// last window until its next one. Returns (closure ms, outage ms).
fn plant_closed_while_schedules_are_missing(o: &Outcome, what: &str) -> (f64, f64) {
    let t = o.tracking();
    let windows: Vec<u64> = t.coils.iter().map(|c| c.0).collect();
    let (last, next) = longest_gap(&windows);
    assert!(next - last > 10, "{what}: no outage in the schedules");
    let closed_from = t
        .valves
        .iter()
        .find(|(k, open)| *k > last && !open)
        .map(|(k, _)| *k)
        .unwrap_or_else(|| panic!("{what}: no closed sample after window {last}"));
    // After a stall the plant publishes only its newest sample, so a sample may be missing:
    // the rule is on the ones there are (none open from two periods on, below).
    assert!(
        closed_from <= last + 3
            || t.valves
                .iter()
                .all(|(k, _)| *k <= last || *k >= closed_from),
        "{what}: valves closed at sample {closed_from}, later than the board's watchdog after window {last}"
    );
    let open: Vec<u64> = t
        .valves
        .iter()
        .filter(|(k, open)| *k >= last + 3 && *k <= next && *open)
        .map(|(k, _)| *k)
        .collect();
    assert!(
        open.is_empty(),
        "{what}: valves open without a driver at {open:?}"
    );
    assert!(
        t.coils.iter().any(|c| c.0 > next && c.2 == 0 && c.1),
        "{what}: the valves were never driven again"
    );
    (
        (closed_from - last) as f64 * PERIOD_MS,
        (next - last) as f64 * PERIOD_MS,
    )
}

/// The recording's gaps, as `frsba up` added them to run.json.
fn gap_samples(o: &Outcome) -> u64 {
    o.json()["recording"]["gaps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["samples"].as_u64().unwrap())
        .sum()
}

fn at(clock: Clock) -> u64 {
    match clock {
        Clock::Lockstep => AT_LOCKSTEP,
        Clock::Realtime => AT_REALTIME,
    }
}

/// One row: `process` × `fault` × `clock`.
fn row(process: &str, fault: &str, clock: Clock) {
    let _machine = match clock {
        Clock::Lockstep => (
            None,
            Some(MACHINE.read().unwrap_or_else(|e| e.into_inner())),
        ),
        Clock::Realtime => (
            Some(MACHINE.write().unwrap_or_else(|e| e.into_inner())),
            None,
        ),
    };
    let k = at(clock);
    let spec = match fault {
        "exit-at-start" => format!("{process}=exit-at-start"),
        f => format!("{process}={f}@{k}"),
    };
    let what = format!("{spec} ({clock:?})");
    let tag = format!("{process}-{fault}-{clock:?}").to_lowercase();
    let sink = process == "recorder" || process == "viewer";
    let lockstep_s = if sink {
        DURATION_LOCKSTEP_SINK_S
    } else {
        DURATION_LOCKSTEP_S
    };
    let o = up(&tag, clock, lockstep_s, Some(&spec));
    let lockstep = clock == Clock::Lockstep;
    let chain_stage = matches!(process, "sensor" | "controller" | "valve-driver");
    match fault {
        // A process that cannot start ends the run before any episode: nothing was driven.
        "exit-at-start" => {
            failed_naming(&o, process, &what);
            assert!(
                !o.out.join("run.json").exists(),
                "{what}: an experiment ran"
            );
            println!("ROW {what}: exit code {:?}, no experiment ran", o.code);
        }
        "kill" | "exit" if process == "plant-sim" || process == "ident" => {
            failed_naming(&o, process, &what);
            finished_with_valves_closed(&o, &what);
            println!(
                "ROW {what}: exit code {:?}, recording finished, valves closed",
                o.code
            );
        }
        "kill" | "exit" if chain_stage => {
            complete(&o, &what);
            let resumed_ms = restarted(&o, process, k, clock, &what);
            if lockstep {
                println!(
                    "ROW {what}: resumed at sample {k} after {resumed_ms:.0} ms, L2[e] {:.4} (unbroken {:.4})",
                    o.l2e(),
                    reference_l2e(lockstep_s)
                );
            } else if process == "valve-driver" {
                let (closed, outage) = plant_closed_while_schedules_are_missing(&o, &what);
                println!(
                    "ROW {what}: valves closed {closed} ms after the driver's last window, outage {outage} ms, L2[e] {:.4}",
                    o.l2e()
                );
            } else {
                let (closed, outage) = closed_while_commands_are_missing(&o, &what);
                println!(
                    "ROW {what}: valves closed {closed} ms after the last command, outage {outage} ms, L2[e] {:.4}",
                    o.l2e()
                );
            }
        }
        "kill" | "exit" if sink => {
            complete(&o, &what);
            assert!(
                o.text.contains(&format!("`{process}` ended with")),
                "{what}: no restart:\n{}",
                o.text
            );
            if process == "recorder" {
                assert!(
                    o.out.join("recording.1.mcap").is_file(),
                    "{what}: no new segment"
                );
                // One flush: what the killed recorder held unwritten. In lockstep at most
                // FLUSH_MESSAGES messages, in real time at most FLUSH_EVERY of samples; the
                // successor gets the rest from the publishers' history. In lockstep the history
                // lacks SINK_HEADROOM of the dead recorder's full queue, and the sample a
                // publisher was waiting to give it.
                let flush = match clock {
                    Clock::Lockstep => {
                        (frsba_record::writer::FLUSH_MESSAGES + frsba_wire::bus::SINK_HEADROOM)
                            as u64
                    }
                    Clock::Realtime => {
                        (frsba_record::writer::FLUSH_EVERY.as_secs_f64() * 1e3 / PERIOD_MS) as u64
                    }
                };
                let gap = gap_samples(&o);
                assert!(
                    gap <= flush + 1,
                    "{what}: a gap of {gap} samples is more than one flush ({flush})"
                );
                println!("ROW {what}: restarted, gap {gap} samples reported (one flush: {flush})");
            } else {
                assert!(o.out.join("viewer.1.rrd").is_file(), "{what}: no new .rrd");
                assert!(
                    o.out.join("viewer.rrd").is_file(),
                    "{what}: first .rrd lost"
                );
                println!("ROW {what}: restarted into viewer.1.rrd");
            }
            if lockstep {
                assert_eq!(
                    o.l2e(),
                    reference_l2e(lockstep_s),
                    "{what}: tracking affected"
                );
            }
        }
        "stop" => {
            complete(&o, &what);
            assert!(
                o.restarts().is_empty(),
                "{what}: a restart: {:?}",
                o.restarts()
            );
            if lockstep {
                // The chain waits for the stopped process and goes on: nothing changes.
                assert_eq!(
                    o.l2e(),
                    reference_l2e(lockstep_s),
                    "{what}: numbers changed"
                );
                println!("ROW {what}: paused 2 s, numbers unchanged");
            } else if chain_stage && process != "valve-driver" {
                let outage = closed_while_the_watchdog_holds(&o, &what);
                println!("ROW {what}: valves held closed by the driver's watchdog for {outage} ms");
            } else if process == "valve-driver" {
                let (closed, outage) = plant_closed_while_schedules_are_missing(&o, &what);
                println!(
                    "ROW {what}: valves closed {closed} ms after the driver's last window, outage {outage} ms"
                );
            } else if process == "plant-sim" {
                // The time master stood still; the driver, still ticking, had no command and
                // no fresh pressure: its windows were all safe.
                let outage = closed_while_the_watchdog_holds(&o, &what);
                println!(
                    "ROW {what}: the driver's windows safe for {outage} ms while the plant stood still"
                );
            } else {
                println!("ROW {what}: run completed");
            }
            if sink {
                assert_eq!(gap_samples(&o), 0, "{what}: a sink lost samples");
            }
        }
        other => panic!("no such fault {other}"),
    }
    let _ = std::fs::remove_dir_all(&o.out);
}

macro_rules! rows {
    ($($name:ident: $process:literal, $fault:literal, $clock:ident;)*) => {$(
        #[test]
        fn $name() {
            row($process, $fault, Clock::$clock);
        }
    )*};
}

rows! {
    plant_sim_kill_lockstep: "plant-sim", "kill", Lockstep;
    plant_sim_stop_lockstep: "plant-sim", "stop", Lockstep;
    plant_sim_exit_at_start_lockstep: "plant-sim", "exit-at-start", Lockstep;
    plant_sim_exit_lockstep: "plant-sim", "exit", Lockstep;
    plant_sim_kill_realtime: "plant-sim", "kill", Realtime;
    plant_sim_stop_realtime: "plant-sim", "stop", Realtime;
    plant_sim_exit_at_start_realtime: "plant-sim", "exit-at-start", Realtime;
    plant_sim_exit_realtime: "plant-sim", "exit", Realtime;

    sensor_kill_lockstep: "sensor", "kill", Lockstep;
    sensor_stop_lockstep: "sensor", "stop", Lockstep;
    sensor_exit_at_start_lockstep: "sensor", "exit-at-start", Lockstep;
    sensor_exit_lockstep: "sensor", "exit", Lockstep;
    sensor_kill_realtime: "sensor", "kill", Realtime;
    sensor_stop_realtime: "sensor", "stop", Realtime;
    sensor_exit_at_start_realtime: "sensor", "exit-at-start", Realtime;
    sensor_exit_realtime: "sensor", "exit", Realtime;

    controller_kill_lockstep: "controller", "kill", Lockstep;
    controller_stop_lockstep: "controller", "stop", Lockstep;
    controller_exit_at_start_lockstep: "controller", "exit-at-start", Lockstep;
    controller_exit_lockstep: "controller", "exit", Lockstep;
    controller_kill_realtime: "controller", "kill", Realtime;
    controller_stop_realtime: "controller", "stop", Realtime;
    controller_exit_at_start_realtime: "controller", "exit-at-start", Realtime;
    controller_exit_realtime: "controller", "exit", Realtime;

    valve_driver_kill_lockstep: "valve-driver", "kill", Lockstep;
    valve_driver_stop_lockstep: "valve-driver", "stop", Lockstep;
    valve_driver_exit_at_start_lockstep: "valve-driver", "exit-at-start", Lockstep;
    valve_driver_exit_lockstep: "valve-driver", "exit", Lockstep;
    valve_driver_kill_realtime: "valve-driver", "kill", Realtime;
    valve_driver_stop_realtime: "valve-driver", "stop", Realtime;
    valve_driver_exit_at_start_realtime: "valve-driver", "exit-at-start", Realtime;
    valve_driver_exit_realtime: "valve-driver", "exit", Realtime;

    recorder_kill_lockstep: "recorder", "kill", Lockstep;
    recorder_stop_lockstep: "recorder", "stop", Lockstep;
    recorder_exit_at_start_lockstep: "recorder", "exit-at-start", Lockstep;
    recorder_exit_lockstep: "recorder", "exit", Lockstep;
    recorder_kill_realtime: "recorder", "kill", Realtime;
    recorder_stop_realtime: "recorder", "stop", Realtime;
    recorder_exit_at_start_realtime: "recorder", "exit-at-start", Realtime;
    recorder_exit_realtime: "recorder", "exit", Realtime;

    viewer_kill_lockstep: "viewer", "kill", Lockstep;
    viewer_stop_lockstep: "viewer", "stop", Lockstep;
    viewer_exit_at_start_lockstep: "viewer", "exit-at-start", Lockstep;
    viewer_exit_lockstep: "viewer", "exit", Lockstep;
    viewer_kill_realtime: "viewer", "kill", Realtime;
    viewer_stop_realtime: "viewer", "stop", Realtime;
    viewer_exit_at_start_realtime: "viewer", "exit-at-start", Realtime;
    viewer_exit_realtime: "viewer", "exit", Realtime;

    ident_kill_lockstep: "ident", "kill", Lockstep;
    ident_stop_lockstep: "ident", "stop", Lockstep;
    ident_exit_at_start_lockstep: "ident", "exit-at-start", Lockstep;
    ident_exit_lockstep: "ident", "exit", Lockstep;
    ident_kill_realtime: "ident", "kill", Realtime;
    ident_stop_realtime: "ident", "stop", Realtime;
    ident_exit_at_start_realtime: "ident", "exit-at-start", Realtime;
    ident_exit_realtime: "ident", "exit", Realtime;
}

#[test]
fn the_matrix_covers_every_process_of_the_pipeline_file() {
    let loaded =
        frsba_launch::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../process-compose.yaml"))
            .unwrap();
    let names: Vec<String> = loaded
        .plan(&Default::default())
        .unwrap()
        .names()
        .iter()
        .map(|s| s.to_string())
        .collect();
    let source = include_str!("faults.rs");
    for n in names {
        for fault in ["kill", "stop", "exit_at_start", "exit"] {
            for clock in ["lockstep", "realtime"] {
                let test = format!("{}_{fault}_{clock}:", n.replace('-', "_"));
                assert!(source.contains(&test), "no row {test}");
            }
        }
    }
}

/// A restarted process must not fire its fault again (a restarted sink replays the history,
/// samples before the fault's): the injector reads the launcher's restart count by this name.
#[test]
fn the_injector_reads_the_restart_count_the_launcher_sets() {
    assert_eq!(
        frsba_launch::supervisor::RESTARTS_ENV,
        frsba_wire::fault::RESTARTS_ENV
    );
}
