//! Real hardware without hardware: the rig files, the real serial code of the sensor service
//! (WT931) and of the valve driver (bridge board) against the devices plant-sim emulates on
//! pseudo-terminals (`config/rigs/hil.toml`), in real time, and the emergency stop.
//!
//! - The HIL rig tracks T3 with ARC for 30 s with indexes within those of five noise seeds of
//!   the simulated rig with the same model file, up to [`HIL_MARGIN`] for a busy machine's
//!   timing ([`HIL_BELOW`] under the best). Measured (11 runs on an idle machine, 2 beside a
//!   busy core): L2[e] 0.4250-0.4408 in ten, 0.4541 in one whose measurement-to-command p99
//!   was 2.1 ms, 0.4334 and 0.4472 beside the busy core, against the seeds' 0.4272-0.4441; eM
//!   1.035-1.363 against 1.166-1.389. Before the valve driver sent each window's schedule
//!   ahead (the board played a window's first 0.1-0.5 ms, where a third of the 60 Hz edges
//!   fall, on the last window's schedule until the command arrived) L2[e] was 0.490-0.506.
//!   Its recording has no truth and `frsba report` on it gives the live indexes exactly.
//! - The valve driver killed, and frozen, mid-run over the HIL rig: the emulated board's own
//!   watchdog switches both coils off within its two periods, measured at the board.
//! - `frsba stop` closes the valves of a running rig and they stay closed.
//!
//! The real-time tests run one at a time (their timing is what they check).
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;
use std::time::Duration;

use frsba_record::Recording;
use frsba_system_tests::{Watchdog, bin_dir, config_dir, up_model};

/// How far above the simulated rig's worst seed the HIL rig's L2[e] and eM may lie: the
/// real-time chain's jitter on a loaded machine, which the lockstep simulated rig does not have
/// (module doc). One more independent run falls outside five runs' range with probability 1/3
/// even on an identical rig, the more so for eM, a maximum.
const HIL_MARGIN: f64 = 1.1;

/// How far below the simulated rig's best seed they may lie (measured: eM 1.035 against the
/// seeds' 1.166): a HIL run much better than every seed would not be running the real chain.
const HIL_BELOW: f64 = 1.25;

/// One real-time run at a time.
static MACHINE: Mutex<()> = Mutex::new(());

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("frsba-test-hw-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// `frsba ARGS` under a watchdog of `limit`; its output, stdout and stderr together.
fn frsba(tag: &str, args: &[&str], limit: Duration) -> (Output, String) {
    let child = Command::new(bin_dir().join("frsba"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let _watchdog = Watchdog::new(tag, limit, vec![child.id()]);
    let o = child.wait_with_output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o, text)
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn hil_rig() -> PathBuf {
    config_dir().join("rigs/hil.toml")
}

/// A model file identified on the simulated rig, for the runs that do not identify (a
/// hardware rig controls with a model identified before).
fn model_file() -> &'static Path {
    up_model()
}

/// `frsba up` on `rig` (None: the simulated one) with the model file, real time, ARC on T3.
fn up_realtime(
    tag: &str,
    rig: Option<&Path>,
    duration_s: &str,
    more: &[&str],
) -> (PathBuf, Output, String) {
    let out = scratch(tag);
    let mut args = vec![
        "up",
        "--config",
        config_dir().to_str().unwrap().to_owned().leak(),
        "--model",
        model_file().to_str().unwrap(),
        "--clock",
        "realtime",
        "--duration-s",
        duration_s,
        "--out",
        out.to_str().unwrap().to_owned().leak(),
    ];
    if let Some(rig) = rig {
        args.extend(["--rig", rig.to_str().unwrap().to_owned().leak()]);
    }
    args.extend(more);
    let (o, text) = frsba(tag, &args, Duration::from_secs(180));
    (out, o, text)
}

#[test]
fn the_hil_rig_runs_the_serial_code_and_tracks_within_the_simulated_rigs_spread() {
    let model = model_file();
    // The simulated rig with the same model, five noise seeds (lockstep, in process: the same
    // numbers as the pipeline's, test lockstep.rs).
    let mut l2 = Vec::new();
    let mut em = Vec::new();
    for seed in 1..=5 {
        let j = scratch(&format!("sim-{seed}")).with_extension("json");
        let (o, text) = frsba(
            "sim",
            &[
                "run",
                "--config",
                config_dir().to_str().unwrap(),
                "--model",
                model.to_str().unwrap(),
                "--trajectory",
                "T3",
                "--duration-s",
                "30",
                "--seed",
                &seed.to_string(),
                "--json",
                j.to_str().unwrap(),
            ],
            Duration::from_secs(120),
        );
        assert!(o.status.success(), "{text}");
        let v = json(&j);
        l2.push(v["indexes"]["L2_e"].as_f64().unwrap());
        em.push(v["indexes"]["eM"].as_f64().unwrap());
        let _ = std::fs::remove_file(&j);
    }
    let _machine = MACHINE.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o, text) = up_realtime("hil", Some(&hil_rig()), "30", &[]);
    assert!(o.status.success(), "{text}");
    let run = json(&out.join("run.json"));
    let hil_l2 = run["indexes"]["L2_e"].as_f64().unwrap();
    let hil_em = run["indexes"]["eM"].as_f64().unwrap();
    let spread = |v: &[f64]| {
        (
            v.iter().copied().fold(f64::INFINITY, f64::min),
            v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        )
    };
    let (l2_lo, l2_hi) = spread(&l2);
    let (em_lo, em_hi) = spread(&em);
    println!(
        "HIL T3 ARC 30 s: L2[e] {hil_l2:.4} (simulated rig, 5 seeds: {l2_lo:.4}..{l2_hi:.4}), \
         eM {hil_em:.4} ({em_lo:.4}..{em_hi:.4}); samples {}, latency {}",
        run["indexes"]["samples"], run["latency_us"]
    );
    assert!(
        (l2_lo / HIL_BELOW..=l2_hi * HIL_MARGIN).contains(&hil_l2),
        "HIL L2[e] {hil_l2} too far from the simulated rig's {l2:?}\n{text}"
    );
    assert!(
        (em_lo / HIL_BELOW..=em_hi * HIL_MARGIN).contains(&hil_em),
        "HIL eM {hil_em} too far from the simulated rig's {em:?}\n{text}"
    );
    // The serial code ran: the WT931 and the board were opened through their links.
    assert!(text.contains("WT931 open"), "{text}");
    assert!(text.contains("bridge board ready"), "{text}");
    // What the hardware recorded: no truth; the report equals the live run.
    let rec = Recording::open(&out.join("recording.mcap")).unwrap();
    assert!(rec.topics.truth.is_empty(), "a hardware rig recorded truth");
    assert!(!rec.topics.raw.is_empty() && !rec.topics.coils.is_empty());
    let report = out.join("report.json");
    let (o, text) = frsba(
        "hil-report",
        &[
            "report",
            out.join("recording.mcap").to_str().unwrap(),
            "--json",
            report.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{text}");
    assert_eq!(json(&report)["runs"][0]["indexes"], run["indexes"]);
    let _ = std::fs::remove_dir_all(&out);
}

/// `frsba stop` mid-run on the simulated rig: from the driver's first stopped window on, every
/// window has both coils off and no valve is open at the plant one closing delay later; the run
/// still completes (the controller keeps commanding, the driver keeps refusing).
#[test]
fn frsba_stop_closes_the_valves_of_a_running_rig_until_the_driver_restarts() {
    let _machine = MACHINE.lock().unwrap_or_else(|e| e.into_inner());
    let out = scratch("stop");
    let out_arg = out.to_str().unwrap().to_owned();
    let up = std::thread::spawn(move || {
        frsba(
            "stop-up",
            &[
                "up",
                "--config",
                config_dir().to_str().unwrap(),
                "--model",
                model_file().to_str().unwrap(),
                "--clock",
                "realtime",
                "--duration-s",
                "8",
                "--out",
                &out_arg,
            ],
            Duration::from_secs(120),
        )
    });
    // Wait for the tracking run: the driver's coil schedules carry it.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while !out.join("domain").is_file() && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_secs(4));
    let (o, text) = frsba(
        "stop",
        &["stop", out.to_str().unwrap(), "--reason", "test"],
        Duration::from_secs(30),
    );
    let (up_out, up_text) = up.join().unwrap();
    assert!(o.status.success(), "{text}\n{up_text}");
    assert!(up_out.status.success(), "{up_text}");
    assert!(text.contains("windows are closed"), "{text}");
    assert!(up_text.contains("emergency stop (test)"), "{up_text}");
    let rec = Recording::open(&out.join("recording.mcap")).unwrap();
    let t = &rec.topics;
    let tracking = frsba_record::replay::episodes(t)
        .into_iter()
        .rfind(|e| e.is(frsba_wire::EpisodeKind::Tracking))
        .unwrap()
        .header
        .episode;
    // The first closed window `frsba stop` saw: "(episode E, window K)".
    let first_stopped: u64 = text
        .split("window ")
        .nth(1)
        .and_then(|rest| rest.split(')').next())
        .and_then(|k| k.trim().parse().ok())
        .unwrap_or_else(|| panic!("no window in `frsba stop`'s answer: {text}"));
    assert!(
        t.coils.iter().any(|c| c.header.episode == tracking
            && c.header.seq < first_stopped
            && c.safety_state == 0),
        "the valves were never driven before the stop"
    );
    let after: Vec<_> = t
        .coils
        .iter()
        .filter(|c| c.header.episode == tracking && c.header.seq >= first_stopped)
        .collect();
    assert!(after.len() > 100, "the run ended at the stop");
    // Every stopped window switches no coil on; one that enters with a coil on (a pulse cut
    // short by the stop) switches it off at its very start.
    let drives_a_coil = |c: &frsba_wire::CoilSample| {
        (0..2).any(|v| {
            let n = usize::from(c.n_edges[v]);
            c.edge_on[v][..n].contains(&1)
                || (c.initial_on[v] != 0 && (n == 0 || c.edge_time_s[v][0] > c.t_start_s))
        })
    };
    let driving: Vec<u64> = after
        .iter()
        .filter(|c| c.safety_state != 3 || drives_a_coil(c))
        .map(|c| c.header.seq)
        .collect();
    assert!(
        driving.is_empty(),
        "windows after the stop drove a coil: {driving:?}"
    );
    let open_after: Vec<u64> = t
        .truth
        .iter()
        .filter(|s| s.header.episode == tracking && s.header.seq > first_stopped + 1)
        .filter(|s| s.valve_open != [0; 2])
        .map(|s| s.header.seq)
        .collect();
    assert!(
        open_after.is_empty(),
        "valves open after the stop at {open_after:?}"
    );
    println!(
        "stop: first stopped window {first_stopped}, {} windows closed after it",
        after.len()
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The valve driver killed (SIGKILL) and frozen (SIGSTOP for 2 s) mid-run over the HIL rig: the
/// emulated board's own watchdog switches both coils off at the second tick after the one in
/// which the last accepted schedule arrived (the rig's `watchdog_periods` = 2), at most 10 ms
/// after that schedule's receipt, measured at the board; the run goes on with the restarted
/// (or resumed) driver.
#[test]
fn the_boards_watchdog_closes_the_valves_of_a_killed_or_frozen_driver() {
    let _machine = MACHINE.lock().unwrap_or_else(|e| e.into_inner());
    for fault in ["kill@600", "stop@600"] {
        let spec = format!("valve-driver={fault}");
        let tag = format!("wd-{}", fault.replace('@', "-"));
        let (out, o, text) = up_realtime(&tag, Some(&hil_rig()), "8", &["--fault", &spec]);
        assert!(o.status.success(), "{spec}:\n{text}");
        let onsets: Vec<&str> = text
            .lines()
            .filter(|l| l.contains("emulated board: watchdog, both coils off"))
            .collect();
        assert!(
            !onsets.is_empty(),
            "{spec}: the board's watchdog never fired:\n{text}"
        );
        // Within the rig's 2 periods of the last schedule's receipt (sooner when the driver's
        // STOP on its way out already emptied the board's plan).
        for line in &onsets {
            let field = |name: &str| -> f64 {
                line.split(&format!("{name}="))
                    .nth(1)
                    .and_then(|rest| rest.split_whitespace().next())
                    .and_then(|v| v.parse().ok())
                    .unwrap_or_else(|| panic!("{spec}: no {name} in {line}"))
            };
            assert!(line.contains("coils=[false, false]"), "{spec}: {line}");
            assert!(
                (1.0..=2.0).contains(&field("periods")) && field("closed_after_ms") <= 10.0,
                "{spec}: closed later than 2 periods after the last schedule: {line}"
            );
        }
        assert!(
            onsets.iter().any(|l| l.contains("periods=2")),
            "{spec}: no onset 2 periods after the driver's last schedule:\n{text}"
        );
        let run = json(&out.join("run.json"));
        println!(
            "{spec} over HIL: {} watchdog onset(s) at the board, each within 2 ticks and 10 ms of \
             the last schedule's receipt; run completed, L2[e] {:.4}",
            onsets.len(),
            run["indexes"]["L2_e"].as_f64().unwrap()
        );
        let _ = std::fs::remove_dir_all(&out);
    }
}
