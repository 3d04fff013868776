//! The viewer (Rerun sink) beside a lockstep pipeline: its .rrd passes `rerun rrd verify` of the
//! PyPI `rerun-sdk` of the same version as the Rust SDK (without a footer: the viewer writes
//! none, whose manifest would grow its memory with the run), and `rerun rrd print` finds every
//! documented entity path with one row per sample of the run — nothing lost, nothing doubled —
//! and the processes' warnings as text logs where they belong.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use frsba_orchestrator::orchestrator::Orchestrator;
use frsba_pipeline::convert::header;
use frsba_study::claims::ControllerKind;
use frsba_study::identification::Identification;
use frsba_system_tests::{
    LocalPipeline, OwnedDomain, Watchdog, bin_dir, config_dir, domain_is_clean, rerun,
    unique_domain,
};
use frsba_wire::{Bus, EpisodeKind, EpisodeSample, FitSample, LogSample, Outbox, SourceId, topic};
use iceoryx2::service::ipc;

/// Whether the viewer finished the file: the summary it logs at the close is in it (a file it
/// did not finish verifies too, as a stream cut at a message boundary).
fn finished(print: &str) -> bool {
    // `service_viewer::sink::SUMMARY`, by value: this crate does not link Rerun.
    print.contains(" - /viewer/summary - ")
}

/// Rows of scalar data per entity path, summed over the chunks `rerun rrd print` lists
/// (`Chunk(…) with N rows (…) - /path - data columns: […Scalars:scalars…]`).
fn scalar_rows(print: &str) -> BTreeMap<String, u64> {
    rows_of(print, "Scalars:scalars")
}

/// Rows of text log per entity path (`…TextLog:text…`).
fn text_log_rows(print: &str) -> BTreeMap<String, u64> {
    rows_of(print, "TextLog:text")
}

fn rows_of(print: &str, component: &str) -> BTreeMap<String, u64> {
    let mut rows = BTreeMap::new();
    for line in print.lines() {
        let Some(rest) = line.trim().strip_prefix("Chunk(") else {
            continue;
        };
        if !line.contains(component) {
            continue;
        }
        let n: u64 = rest
            .split(" with ")
            .nth(1)
            .and_then(|s| s.split(' ').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("cannot read the row count of `{line}`"));
        let path = line
            .split(" - ")
            .nth(1)
            .unwrap_or_else(|| panic!("cannot read the entity of `{line}`"))
            .trim_start_matches('/')
            .to_string();
        *rows.entry(path).or_insert(0) += n;
    }
    rows
}

/// What `ident` publishes once the fit is done: every sample of both records with the model's
/// simulated angle and the record's fit (the viewer's Fig. 3).
fn publish_fit(
    out: &Outbox<ipc::Service, FitSample>,
    id: &Identification,
    sample_hz: f64,
) -> [usize; 2] {
    let records = [
        (
            1u8,
            &id.data1.log,
            &id.simulated_data1,
            id.fit_data1_validation_pct,
        ),
        (2u8, &id.data2.log, &id.simulated_data2, id.fit_data2_pct),
    ];
    let mut counts = [0; 2];
    for (record, log, simulated, fit_pct) in records {
        for (k, (row, model)) in log.iter().zip(simulated.iter()).enumerate() {
            out.send(FitSample {
                header: header(k as u64, 0, sample_hz, SourceId::Ident),
                time_s: row.time_s,
                pressure_kpa: row.pressure_kpa,
                angle_deg: row.angle_deg,
                model_angle_deg: *model,
                fit_pct,
                record,
                ..FitSample::default()
            })
            .unwrap();
            counts[usize::from(record) - 1] += 1;
        }
    }
    counts
}

/// Every entity path of a tracking episode (README.md) with one row per control sample.
const PER_SAMPLE: [&str; 19] = [
    "angle/measured",
    "angle/reference",
    "angle/true",
    "error",
    "pressure/chamber",
    "pressure/desired",
    "pressure/supply",
    "pressure/true",
    "duty/u1",
    "duty/u2",
    "duty/u1_applied",
    "duty/u2_applied",
    "mode",
    "valve/safety_state",
    "gamma/g1/estimate",
    "gamma/g2/estimate",
    "gamma/g3/estimate",
    "gamma/g4/estimate",
    "gamma/g5/estimate",
];

/// Every entity path of an identification record with one row per sample.
const PER_FIT_SAMPLE: [&str; 4] = ["angle/measured", "angle/model", "pressure/input", "fit_pct"];

#[test]
fn viewer_rrd_holds_every_documented_entity_with_one_row_per_sample() {
    let seed = 3;
    let (configs, id, tuning) = frsba_system_tests::identified(seed);
    let study = &configs.study;
    let trajectory = configs.trajectories.get("T1").unwrap();
    let duration_s = 15.0;

    let dir = std::env::temp_dir().join(format!("frsba-viewer-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("viewer.rrd");
    let stats_path = dir.join("viewer-stats.json");
    let owned = OwnedDomain::new("viewer");
    let domain = owned.name();
    // A process's log publisher, as `frsba_wire::logging`'s thread has one (made first: the
    // topic takes a few publishers only).
    let log_bus = Bus::<ipc::Service>::new(domain, "tester").unwrap();
    let log_out = log_bus.outbox::<LogSample>(topic::LOG, &[]).unwrap();
    let (n, fit_counts, wall_without, wall_with) = {
        let mut pipeline =
            LocalPipeline::spawn(&bin_dir(), &config_dir(), None, domain, None).unwrap();
        let chain: Vec<u32> = ["plant-sim", "sensor", "controller", "valve-driver"]
            .iter()
            .filter_map(|n| pipeline.pid(n))
            .collect();
        let _chain_watchdog = Watchdog::new("viewer (chain)", Duration::from_secs(300), chain);
        let bus = Bus::<ipc::Service>::new(domain, "orchestrator").unwrap();
        let mut orchestrator = Orchestrator::new(&bus, study.timing.sample_hz).unwrap();
        // Which episode the viewer watches (the last tracking one), for its log line.
        let episodes = bus.sink_inbox::<EpisodeSample>(topic::EPISODE).unwrap();
        let track = |o: &mut Orchestrator<ipc::Service>| {
            let started = Instant::now();
            let run = o
                .track(
                    ControllerKind::Arc,
                    &id.model,
                    tuning.gains_for(trajectory),
                    trajectory,
                    duration_s,
                    seed,
                    study.comparison.skip_s,
                )
                .unwrap();
            (run, started.elapsed())
        };
        // The same episode without and then with the viewer: the viewer must not change a
        // number, and the wall times show what it costs the lockstep chain.
        let (alone, wall_without) = track(&mut orchestrator);
        pipeline
            .add(
                "viewer",
                &[
                    "--save",
                    rrd.to_str().unwrap(),
                    "--stats",
                    stats_path.to_str().unwrap(),
                ],
            )
            .unwrap();
        let _viewer_watchdog = Watchdog::new(
            "viewer",
            Duration::from_secs(300),
            pipeline.pid("viewer").into_iter().collect(),
        );
        // The FIT publisher exists before its burst: iceoryx2 discards what a new publisher
        // sends into a full queue whose subscriber has not yet connected to it (the viewer
        // connects at its next poll), lossless or not.
        let fit_out = bus.outbox::<FitSample>(topic::FIT, &[]).unwrap();
        let (watched, wall_with) = track(&mut orchestrator);
        assert_eq!(alone.indexes, watched.indexes);
        let mut watched_episode = None;
        while let Some(e) = episodes.receive().unwrap() {
            if e.is(EpisodeKind::Tracking) {
                watched_episode = Some(e.header.episode);
            }
        }
        // Two warnings: one of no episode (→ `log/tester`), one of the watched episode, after
        // its last sample (→ its subtree, at that sample).
        for (episode, text) in [
            (0, "a warning of no episode"),
            (watched_episode.unwrap(), "a warning of the tracking run"),
        ] {
            let mut line = LogSample {
                header: frsba_wire::Header {
                    episode,
                    stamp_ns: frsba_wire::monotonic_ns(),
                    ..frsba_wire::Header::default()
                },
                wall_ns: 1_760_000_000_000_000_000,
                level: frsba_wire::log_level::WARN,
                ..LogSample::default()
            };
            line.set_name("tester");
            line.set_msg(text);
            log_out.send(line).unwrap();
        }
        let fit_counts = publish_fit(&fit_out, &id, study.timing.sample_hz);
        // SIGTERM: the viewer drains its inboxes, finishes the .rrd and exits.
        pipeline.stop_one("viewer");
        drop(fit_out);
        drop(episodes);
        drop(log_out);
        drop(log_bus);
        (
            watched.log.len() as u64,
            fit_counts,
            wall_without,
            wall_with,
        )
    };
    assert!(
        domain_is_clean(domain),
        "iceoryx2 resources of {domain} left in /dev/shm"
    );
    eprintln!(
        "lockstep {duration_s} s of T1/ARC: {:.3} s wall without the viewer, {:.3} s with it",
        wall_without.as_secs_f64(),
        wall_with.as_secs_f64()
    );

    // The Rerun CLI of the same version loads the file.
    let verify = rerun(&["rrd", "verify", "--check-footers", "false"], &rrd);
    eprintln!("{}", verify.trim());
    let print = rerun(&["rrd", "print"], &rrd);
    assert!(
        finished(&print),
        "the .rrd was not finished (no summary):\n{print}"
    );
    assert!(
        print.contains("Blueprint"),
        "no blueprint store in the .rrd:\n{print}"
    );
    let rows = scalar_rows(&print);
    let viewer: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats_path).unwrap()).unwrap();

    // The viewer joined after the first run: a sink subscribes with the publishers' history
    // (`bus::HISTORY`, more than the first run's n samples), so it shows both runs, the
    // first as `T1_ARC_seed3`, the one it watched as `T1_ARC_seed3_run2`. The orchestrator
    // stops the chain only once the last coil schedule is out, so COILS has n samples per run
    // like every other topic.
    assert!(
        n as usize <= frsba_wire::bus::HISTORY,
        "the first run is longer than the history"
    );
    let runs = 2;
    let coils = viewer["topics"]["coils"]["received"].as_u64().unwrap();
    assert_eq!(coils, runs * n, "coils");
    let mut expected: BTreeMap<String, u64> = BTreeMap::new();
    for base in ["tracking/T1_ARC_seed3", "tracking/T1_ARC_seed3_run2"] {
        for rel in PER_SAMPLE {
            expected.insert(format!("{base}/{rel}"), n);
        }
        for i in 1..=5 {
            // The bounds: at the first and at the last command.
            expected.insert(format!("{base}/gamma/g{i}/min"), 2);
            expected.insert(format!("{base}/gamma/g{i}/max"), 2);
        }
    }
    for (record, count) in [(1, fit_counts[0]), (2, fit_counts[1])] {
        for rel in PER_FIT_SAMPLE {
            expected.insert(format!("ident/data{record}/{rel}"), count as u64);
        }
    }
    // Exactly these entities: no loss series (nothing was lost), no other subtree.
    assert_eq!(rows, expected, "scalar rows per entity in the .rrd");
    // The warnings as text logs, each where it belongs (the services may log their own too).
    let texts = text_log_rows(&print);
    for path in ["log/tester", "tracking/T1_ARC_seed3_run2/log/tester"] {
        assert_eq!(
            texts.get(path),
            Some(&1),
            "text log rows of {path}: {texts:?}"
        );
        assert_eq!(viewer["entities"][path], 1, "{path}");
    }
    assert!(viewer["topics"]["log"]["received"].as_u64().unwrap() >= 2);
    assert_eq!(viewer["topics"]["log"]["lost"], 0);

    // The viewer's own account agrees, and it lost nothing.
    for topic in ["raw", "truth", "measurement", "command"] {
        assert_eq!(viewer["topics"][topic]["received"], runs * n, "{topic}");
    }
    assert_eq!(
        viewer["topics"]["fit"]["received"],
        (fit_counts[0] + fit_counts[1]) as u64
    );
    for topic in [
        "raw",
        "truth",
        "measurement",
        "command",
        "coils",
        "fit",
        "episode",
    ] {
        assert_eq!(viewer["topics"][topic]["lost"], 0, "{topic}");
    }
    // Each run's tracking episode and the idle one after it.
    assert!(viewer["topics"]["episode"]["received"].as_u64().unwrap() >= 2 * runs);
    for (path, count) in &expected {
        assert_eq!(viewer["entities"][path], *count, "{path}");
    }
    eprintln!(
        "viewer: {} samples, {} rows, .rrd {} bytes, {:.0} samples/s while busy",
        viewer["samples"], viewer["rows"], viewer["rrd_bytes"], viewer["samples_per_busy_s"]
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Started and stopped with nothing to record, the viewer still leaves a valid, finished .rrd
/// (in `--out DIR` as `viewer.rrd`), and it refuses to start without an output.
#[test]
fn an_idle_viewer_finishes_a_valid_file_and_needs_an_output() {
    let dir = std::env::temp_dir().join(format!("frsba-viewer-idle-{}", std::process::id()));
    let owned = OwnedDomain::new("viewer_idle");
    let domain = owned.name();
    {
        let mut pipeline =
            LocalPipeline::spawn(&bin_dir(), &config_dir(), None, domain, None).unwrap();
        let _watchdog = Watchdog::new("viewer-idle", Duration::from_secs(120), Vec::new());
        pipeline
            .add("viewer", &["--out", dir.to_str().unwrap()])
            .unwrap();
        pipeline.stop_one("viewer");
    }
    let rrd = dir.join("viewer.rrd");
    assert!(frsba_system_tests::rrd_finished(&rrd), "not finished");
    let print = rerun(&["rrd", "print"], &rrd);
    assert!(print.contains("Blueprint"), "no blueprint:\n{print}");
    assert!(scalar_rows(&print).is_empty());
    std::fs::remove_dir_all(&dir).unwrap();

    let out = Command::new(bin_dir().join("frsba-viewer"))
        .args(["--domain", &unique_domain("viewer_noout")])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no output"), "{stderr}");
}

/// A viewer started by hand (not through [`LocalPipeline`], which pins every child to the
/// chain's CPU): SIGTERM and reap on drop.
struct HandStarted(std::process::Child);

impl Drop for HandStarted {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .arg("-TERM")
            .arg(self.0.id().to_string())
            .status();
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_viewer_by_hand(domain: &str, cpu: usize, rrd: &Path) -> HandStarted {
    use std::io::{BufRead, BufReader};
    let mut child = Command::new(bin_dir().join("frsba-viewer"))
        .args(["--domain", domain, "--cpu", &cpu.to_string(), "--save"])
        .arg(rrd)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let guard = HandStarted(child);
    let ready = BufReader::new(stdout)
        .lines()
        .map_while(Result::ok)
        .any(|l| l.trim() == "ready");
    assert!(ready, "the viewer ended before it was ready");
    guard
}

/// What the viewer costs a lockstep chain pinned to one CPU (as `frsba run --cpu` runs it):
/// no viewer, the viewer on the chain's CPU (what `LocalPipeline::add` does), the viewer on
/// another CPU. Prints wall times; asserts only that the runs agree.
#[test]
#[ignore = "measurement: cargo test --release -p frsba-system-tests --test viewer -- --ignored --nocapture"]
fn viewer_cost_on_a_pinned_lockstep_chain() {
    let (configs, id, tuning) = frsba_system_tests::identified(3);
    let model = id.model;
    let study = &configs.study;
    let trajectory = configs.trajectories.get("T1").unwrap();
    let duration_s = 60.0;
    let chain_cpu = frsba_pipeline::local::lockstep_cpu();
    let other_cpu = if chain_cpu == 0 { 1 } else { 0 };
    let dir = std::env::temp_dir().join(format!("frsba-viewer-cost-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut walls: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    let mut indexes = Vec::new();
    for round in 0..3 {
        for placement in ["none", "same cpu", "other cpu"] {
            let owned = OwnedDomain::new("viewer_cost");
            let domain = owned.name();
            let rrd = dir.join(format!("{round}-{}.rrd", placement.replace(' ', "_")));
            let mut pipeline =
                LocalPipeline::spawn(&bin_dir(), &config_dir(), None, domain, Some(chain_cpu))
                    .unwrap();
            let _watchdog = Watchdog::new("viewer-cost", Duration::from_secs(300), Vec::new());
            let _by_hand = match placement {
                "same cpu" => {
                    pipeline
                        .add("viewer", &["--save", rrd.to_str().unwrap()])
                        .unwrap();
                    None
                }
                "other cpu" => Some(start_viewer_by_hand(domain, other_cpu, &rrd)),
                _ => None,
            };
            frsba_pipeline::pin_to_cpu(chain_cpu).unwrap();
            let bus = Bus::<ipc::Service>::new(domain, "orchestrator").unwrap();
            let mut orchestrator = Orchestrator::new(&bus, study.timing.sample_hz).unwrap();
            let started = Instant::now();
            let run = orchestrator
                .track(
                    ControllerKind::Arc,
                    &model,
                    tuning.gains_for(trajectory),
                    trajectory,
                    duration_s,
                    3,
                    study.comparison.skip_s,
                )
                .unwrap();
            walls
                .entry(placement)
                .or_default()
                .push(started.elapsed().as_secs_f64());
            indexes.push(run.indexes);
        }
    }
    assert!(indexes.windows(2).all(|w| w[0] == w[1]));
    let periods = duration_s * study.timing.sample_hz;
    for (placement, w) in &mut walls {
        w.sort_by(f64::total_cmp);
        eprintln!(
            "viewer {placement:<9}: {duration_s} s of T1/ARC on cpu {chain_cpu}: wall {:?} s \
             (median {:.3} s = {:.0} periods/s)",
            w,
            w[1],
            periods / w[1]
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
