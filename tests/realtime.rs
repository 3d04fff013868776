//! Real time over IPC: the controller is SIGKILLed mid-run; the valve driver closes both valves
//! within two control periods of its last command, a restarted controller picks up the episode
//! from the current sample and tracking resumes; afterwards no iceoryx2 resources are left.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::time::Duration;

use frsba_orchestrator::orchestrator::{Orchestrator, RealtimeStats};
use frsba_pipeline::names::{ALL_SERVICES, SINKS};
use frsba_study::claims::ControllerKind;
use frsba_study::closed_loop::TrackingRun;
use frsba_system_tests::{
    LocalPipeline, OwnedDomain, Watchdog, bin_dir, config_dir, domain_is_clean, identified,
};
use frsba_wire::Bus;
use iceoryx2::service::ipc;

/// Start the services of a new domain under a watchdog and, on its own thread, an ARC run on T3
/// in real time for `duration_s` with the plant of `seed`.
fn start_realtime_run(
    tag: &str,
    seed: u64,
    duration_s: f64,
    sinks: &[(&str, Vec<String>)],
) -> (
    OwnedDomain,
    LocalPipeline,
    Watchdog,
    std::thread::JoinHandle<(TrackingRun, RealtimeStats)>,
) {
    let (configs, id, tuning) = identified(seed);
    let model = id.model;
    let study = configs.study.clone();
    let trajectory = configs.trajectories.get("T3").unwrap().clone();
    let domain = OwnedDomain::new(tag);
    let mut services =
        LocalPipeline::spawn(&bin_dir(), &config_dir(), None, domain.name(), None).unwrap();
    for (name, args) in sinks {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        services.add(name, &args).unwrap();
    }
    let pids = ALL_SERVICES
        .iter()
        .chain(&SINKS)
        .filter_map(|n| services.pid(n))
        .collect();
    let watchdog = Watchdog::new(tag, Duration::from_secs(120), pids);
    let orchestrator_domain = domain.name().to_string();
    let gains = tuning.gains_for(&trajectory);
    let run = std::thread::spawn(move || {
        let bus = Bus::<ipc::Service>::new(&orchestrator_domain, "orchestrator").unwrap();
        let mut orchestrator = Orchestrator::new(&bus, study.timing.sample_hz).unwrap();
        orchestrator
            .track_realtime(
                ControllerKind::Arc,
                &model,
                gains,
                &trajectory,
                duration_s,
                seed,
                study.comparison.skip_s,
            )
            .unwrap()
    });
    (domain, services, watchdog, run)
}

/// The real-time tests pace themselves at 200 Hz; run one at a time so they do not load each
/// other's CPUs.
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn killed_controller_closes_the_valves_and_a_restarted_one_resumes() {
    let _one_at_a_time = REALTIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let (domain, mut services, _watchdog, run) = start_realtime_run("kill", 1, 8.0, &[]);
    // The episode starts 0.1 s after it is published; kill at ≈ 3 s, restart at ≈ 4 s.
    std::thread::sleep(Duration::from_millis(3100));
    services.kill("controller");
    std::thread::sleep(Duration::from_millis(1000));
    services.respawn("controller").unwrap();
    let (_run, stats) = run.join().unwrap();

    // The gap: the last command before it and the first after it.
    let ks: Vec<u64> = stats.commands.iter().map(|&(k, _)| k).collect();
    // The longest gap is the outage (a VM stall makes short ones: after it plant-sim publishes
    // only the newest sample).
    let gap = ks
        .windows(2)
        .max_by_key(|w| w[1] - w[0])
        .expect("a gap in the commands");
    let (k_last, k_resume) = (gap[0], gap[1]);
    assert!(
        k_resume > k_last + 100,
        "the controller was away ≈ 1 s: {k_last} → {k_resume}"
    );
    let last_stamp = stats
        .commands
        .iter()
        .find(|&&(k, _)| k == k_last)
        .unwrap()
        .1;
    let closed = stats
        .coils
        .iter()
        .find(|c| c.k > k_last && !c.any_on && c.safety_state == 1)
        .expect("the watchdog closed both valves");
    eprintln!(
        "last command in window {k_last}; watchdog closed both valves from window {} ({:.1} ms after the last command was published); commands again from window {k_resume}; {} deadline misses",
        closed.k,
        (closed.stamp_ns - last_stamp) as f64 / 1e6,
        stats.deadline_misses
    );
    // The windows from the last command to the closure, as the driver published them (to
    // tell, when the closure comes late, whether a window was missing or still open).
    for c in stats
        .coils
        .iter()
        .filter(|c| c.k >= k_last && c.k <= closed.k)
    {
        eprintln!(
            "  window {}: any on {}, safety state {}, published {:.2} ms after the last command",
            c.k,
            c.any_on,
            c.safety_state,
            (c.stamp_ns as f64 - last_stamp as f64) / 1e6
        );
    }
    // The watchdog closes from window k_last + 2, as the pure core's tests pin exactly
    // (`frsba-valve`'s `watchdog_closes_two_periods_after_the_last_command_and_never_earlier`).
    // (A pulse in progress at that window's start is cut there: zero on-time, so off.)
    assert!(
        closed.k <= k_last + 2,
        "closed in window {} after the last command in {k_last}",
        closed.k
    );
    assert!(closed.stamp_ns > last_stamp);
    // Every window of the outage after the closure stays closed.
    for c in stats
        .coils
        .iter()
        .filter(|c| c.k >= closed.k && c.k < k_resume)
    {
        assert!(
            !c.any_on,
            "window {} open while the controller was dead",
            c.k
        );
    }
    // Tracking resumed: commands again until the end of the episode.
    assert!(
        *ks.last().unwrap() >= 1590,
        "last command {}",
        ks.last().unwrap()
    );
    drop(services);
    assert!(
        domain_is_clean(domain.name()),
        "iceoryx2 resources of {} left in /dev/shm",
        domain.name()
    );
}

/// A controller of another kind swapped in mid-run (ARC stopped, PID started) takes over the
/// running episode from the current sample while sensor, valve driver and plant keep running.
#[test]
fn arc_can_be_swapped_for_pid_mid_run() {
    let _one_at_a_time = REALTIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let (domain, mut services, _watchdog, run) = start_realtime_run("swap", 2, 6.0, &[]);
    std::thread::sleep(Duration::from_millis(2600));
    services.swap("controller", &["--kind", "pid"]).unwrap();
    let (run, stats) = run.join().unwrap();
    // ARC's rows carry its parameter estimates; PID's carry none.
    let arc_rows = run.log.iter().filter(|r| r.gamma1 > 0.0).count();
    let pid_rows: Vec<_> = run.log.iter().filter(|r| r.gamma1 == 0.0).collect();
    assert!(arc_rows > 300, "ARC controlled first ({arc_rows} rows)");
    assert!(
        pid_rows.len() > 300,
        "PID took over ({} rows)",
        pid_rows.len()
    );
    assert!(
        run.log
            .iter()
            .skip_while(|r| r.gamma1 > 0.0)
            .all(|r| r.gamma1 == 0.0),
        "no ARC after the swap"
    );
    assert!(pid_rows.last().unwrap().time_s > 5.5, "PID ran to the end");
    let tail_error: f64 = pid_rows
        .iter()
        .rev()
        .take(200)
        .map(|r| (r.angle_deg - r.reference_deg).abs())
        .fold(0.0, f64::max);
    assert!(
        tail_error < 10.0,
        "PID tracks after the swap (max error {tail_error:.2}°)"
    );
    eprintln!(
        "swap: {arc_rows} ARC rows, {} PID rows, {} without command, {} deadline misses",
        pid_rows.len(),
        stats.missing_commands,
        stats.deadline_misses
    );
    drop(services);
    assert!(domain_is_clean(domain.name()));
}

#[test]
fn a_killed_recorder_restarts_into_a_new_segment_and_the_history_fills_the_gap() {
    let _one_at_a_time = REALTIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let out = std::env::temp_dir().join(format!("frsba-test-recgap-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let recorder = vec!["--out".to_string(), out.display().to_string()];
    let (_domain, mut services, _watchdog, run) =
        start_realtime_run("recgap", 3, 6.0, &[("recorder", recorder)]);
    // Kill at ≈ 2 s, restart at ≈ 3 s of the 6 s run.
    std::thread::sleep(Duration::from_millis(2100));
    services.kill("recorder");
    std::thread::sleep(Duration::from_millis(1000));
    services.respawn("recorder").unwrap();
    let (run, _stats) = run.join().unwrap();
    services.stop_one("recorder");

    let coverage = frsba_record::replay::coverage(&out).unwrap();
    assert_eq!(coverage.segments.len(), 2, "{coverage:?}");
    let (first, second) = (&coverage.segments[0], &coverage.segments[1]);
    assert_eq!(first.file, "recording.mcap");
    assert_eq!(second.file, "recording.1.mcap");
    // SIGKILL: no summary, and no counts of its own; the flushed chunks are all readable.
    assert!(first.truncated && first.lost.is_none(), "{first:?}");
    assert!(!second.truncated && second.lost == Some(0), "{second:?}");
    assert_eq!(coverage.warnings.len(), 1);
    // The first segment holds the run up to the kill (flushed at most 200 ms before it); the
    // second begins with the publishers' history (`bus::HISTORY`, ≈ 20 s at 200 Hz), which
    // reaches back past the kill: the 1 s outage and the unflushed part are recovered, no gap.
    let episode = first.first.unwrap().0;
    let gaps: Vec<_> = coverage
        .gaps
        .iter()
        .filter(|g| g.episode == episode)
        .collect();
    assert!(gaps.is_empty(), "{:?}", coverage.gaps);
    let (last_before, first_after) = (first.last.unwrap(), second.first.unwrap());
    assert!(last_before.1 > 200, "{first:?}");
    assert!(
        first_after.0 < episode || first_after.1 <= last_before.1 + 1,
        "the history does not reach back to the kill: {first:?} then {second:?}"
    );
    // Both segments together, repeats dropped, hold every sample of the live run once.
    let rec = frsba_record::Recording::open(&out).unwrap();
    let held: Vec<u64> = rec
        .topics
        .measurements
        .iter()
        .filter(|m| m.header.episode == episode)
        .map(|m| m.header.seq)
        .collect();
    let mut unique = held.clone();
    unique.dedup();
    assert_eq!(unique, held, "a sample recorded twice");
    assert!(held.len() >= run.log.len(), "held {}", held.len());
    let _ = std::fs::remove_dir_all(&out);
}
