//! The recorder and the tools on its files, end to end: `frsba up` (lockstep) records every
//! sample of every topic; an independent reader (Python `mcap` + `mcap-ros2-support`) lists the
//! channels with their schemas and decodes the fields; `frsba report` on the recording gives the
//! live run's indexes exactly; a copy cut at an arbitrary byte still reports and exports; a
//! process's warning is in the log channel (ROS 2 `rcl_interfaces/msg/Log`) and the viewer's
//! text log.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use frsba_pipeline::names::{ALL_SERVICES, SINKS};
use frsba_record::replay;
use frsba_record::schema::CHANNELS;
use frsba_record::{End, Recording};
use frsba_system_tests::{KillOnDrop, Watchdog, bin_dir, config_dir, pyenv_bin, up_model};
use frsba_wire::{EpisodeKind, WireSample, topic};

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("frsba-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The Python of the virtualenv `tools/setup` makes (it has the `mcap` reader).
fn python() -> PathBuf {
    pyenv_bin("python")
}

/// `frsba <args>` under a watchdog; returns (success, stdout, stderr).
fn frsba(tag: &str, args: &[&str]) -> (bool, String, String) {
    let child = Command::new(bin_dir().join("frsba"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let _watchdog = Watchdog::new(tag, Duration::from_secs(240), vec![child.id()]);
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The main job, lockstep, ARC on T1 for `duration_s`, into a fresh run directory.
fn up(tag: &str, duration_s: f64) -> PathBuf {
    up_with(tag, duration_s, &[])
}

/// [`up`] with more arguments (`--fault …`).
fn up_with(tag: &str, duration_s: f64, more: &[&str]) -> PathBuf {
    let out = scratch(tag);
    let d = duration_s.to_string();
    let config = config_dir();
    let mut args = vec![
        "up",
        "--config",
        config.to_str().unwrap(),
        "--trajectory",
        "T1",
        "--duration-s",
        &d,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(more);
    let (ok, stdout, stderr) = frsba(tag, &args);
    assert!(ok, "frsba up failed:\n{stdout}\n{stderr}");
    assert!(
        !stdout.contains("s simulated ("),
        "progress lines in a pipe:\n{stdout}"
    );
    // The run's iceoryx2 domain (the viewer names it) leaves nothing in /dev/shm, iceoryx2's
    // management file of the domain included.
    let log = std::fs::read_to_string(out.join("launcher.log")).unwrap();
    let left = frsba_pipeline::local::domain_files(run_domain(&log));
    assert!(left.is_empty(), "frsba up left in /dev/shm: {left:?}");
    out
}

/// The iceoryx2 domain of a run, from its launcher log (the viewer names it).
fn run_domain(log: &str) -> &str {
    log.split("topics in domain `")
        .nth(1)
        .and_then(|rest| rest.split('`').next())
        .unwrap_or_else(|| panic!("no domain in launcher.log:\n{log}"))
}

/// The samples of each episode by sequence number. A lockstep stage that has not answered for
/// 500 ms gets its input again (plant-sim re-publishes, the stages repeat their answers: how
/// the chain resumes after a restart), which on a loaded machine can happen at an episode's
/// first sample, while the stages set up: such a repeat (same sample, same content) is
/// recorded too and counted once here.
fn seqs<T: WireSample + PartialEq>(samples: &[T]) -> BTreeMap<u64, Vec<u64>> {
    let mut out: BTreeMap<u64, Vec<u64>> = BTreeMap::new();
    let mut last: BTreeMap<u64, T> = BTreeMap::new();
    for s in samples {
        let episode = s.header().episode;
        let repeat = last.get(&episode).is_some_and(|l| {
            let (mut a, mut b) = (*l, *s);
            for h in [a.header_mut(), b.header_mut()] {
                h.pub_seq = 0;
            }
            a == b
        });
        if !repeat {
            out.entry(episode).or_default().push(s.header().seq);
        }
        last.insert(episode, *s);
    }
    out
}

/// Every sample of every episode on each of the five chain topics of `rec`, once and in order,
/// every fit sample of the excitations, and no publication lost; its episodes are those of
/// `frsba up` with a `tracking_s` tracking run, after the whole identification when
/// `identified` (else after the relay only: `--model`).
fn assert_every_sample_of_every_episode(rec: &Recording, tracking_s: f64, identified: bool) {
    let t = &rec.topics;
    let episodes = replay::episodes(t);
    let kinds: Vec<u8> = episodes.iter().map(|e| e.kind).collect();
    let configs = frsba_replay::configs_of(rec, None).unwrap();
    let mut expected = Vec::new();
    if identified {
        // The valve bench: each valve from each start pressure at each duty of the grid.
        let bench = &configs.study.valve_bench;
        let bench_runs =
            2 * bench.conditions_kpa.len() * ((1.0 / bench.duty_step).round() as usize + 1);
        expected = vec![EpisodeKind::Bench; bench_runs];
        expected.extend([
            EpisodeKind::Staircase,
            EpisodeKind::Excitation,
            EpisodeKind::Excitation,
        ]);
    }
    expected.extend([EpisodeKind::Relay, EpisodeKind::Tracking]);
    let expected: Vec<u8> = expected.into_iter().map(u8::from).collect();
    assert!(
        kinds == expected,
        "expected {} episodes (bench runs, the staircase, Data 1, Data 2 when identified; the \
         relay, the tracking run); recorded {} of kinds {:?}",
        expected.len(),
        kinds.len(),
        kinds.iter().collect::<std::collections::BTreeSet<_>>()
    );
    let per_topic = [
        (topic::RAW, seqs(&t.raw)),
        (topic::TRUTH, seqs(&t.truth)),
        (topic::MEASUREMENT, seqs(&t.measurements)),
        (topic::COMMAND, seqs(&t.commands)),
        (topic::COILS, seqs(&t.coils)),
    ];
    let mut fit_expected = 0;
    let lag = frsba_study::identification::output_lag(&configs.sensors) as u64;
    for e in &episodes {
        let id = e.header.episode;
        for (name, by_episode) in &per_topic {
            let s = by_episode.get(&id).map_or(&[][..], Vec::as_slice);
            let n = if e.is(EpisodeKind::Relay) {
                // The relay ends when the tuner has its result: a prefix of its budget.
                assert!(s.len() > 100 && (s.len() as u64) < e.n_samples, "{name}");
                s.len() as u64
            } else if e.is(EpisodeKind::Bench) || e.is(EpisodeKind::Staircase) {
                // A bench run ends once its pressure moved far enough, the staircase once its
                // map is measured: a prefix of the episode's budget.
                assert!(!s.is_empty() && (s.len() as u64) <= e.n_samples, "{name}");
                s.len() as u64
            } else {
                e.n_samples
            };
            assert!(
                s.iter().copied().eq(0..n),
                "episode {id} ({}), {name}: not every sample 0..{n} once, in order",
                e.kind
            );
        }
        if e.is(EpisodeKind::Tracking) {
            assert_eq!(
                e.n_samples as f64,
                tracking_s * configs.study.timing.sample_hz,
                "the tracking run's samples"
            );
        }
        if e.is(EpisodeKind::Excitation) {
            fit_expected += e.n_samples - e.precharge_samples - lag;
        }
    }
    assert_eq!(t.fits.len() as u64, fit_expected, "every fit sample");
    assert_contiguous_pub_seq(topic::RAW, &t.raw);
    assert_contiguous_pub_seq(topic::TRUTH, &t.truth);
    assert_contiguous_pub_seq(topic::MEASUREMENT, &t.measurements);
    assert_contiguous_pub_seq(topic::COMMAND, &t.commands);
    assert_contiguous_pub_seq(topic::COILS, &t.coils);
    assert_contiguous_pub_seq(topic::FIT, &t.fits);
}

fn assert_contiguous_pub_seq<T: WireSample>(name: &str, samples: &[T]) {
    for (i, s) in samples.iter().enumerate() {
        assert_eq!(
            s.header().pub_seq,
            i as u64,
            "{name}: message {i} has pub_seq {}: samples were lost",
            s.header().pub_seq
        );
    }
}

/// The same recording without its truth channel — what real hardware records — still gives
/// `frsba report` the live indexes exactly, exports, and `frsba identify --input` identifies
/// from it the model the live run identified (the fit sees only measured signals).
fn no_truth_reports_exports_and_identifies_as_with_it(
    out: &Path,
    path: &Path,
    run: &serde_json::Value,
    truth_messages: usize,
) {
    let blind = out.join("no-truth.mcap");
    let strip = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("py/strip_topic.py"))
        .args([path, &blind])
        .arg(topic::TRUTH)
        .output()
        .unwrap();
    assert!(
        strip.status.success(),
        "{}",
        String::from_utf8_lossy(&strip.stderr)
    );
    let dropped: u64 = String::from_utf8_lossy(&strip.stdout)
        .trim()
        .parse()
        .unwrap();
    assert_eq!(dropped, truth_messages as u64, "truth messages dropped");
    let rec = Recording::open(&blind).unwrap();
    assert!(rec.topics.truth.is_empty());
    let json = out.join("no-truth-report.json");
    let (ok, stdout, stderr) = frsba(
        "reccut-no-truth-report",
        &[
            "report",
            blind.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ],
    );
    assert!(ok, "{stdout}\n{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["runs"][0]["indexes"], run["indexes"]);
    assert_eq!(report["runs"][0]["missing_samples"], 0);
    let csv_dir = out.join("no-truth-export");
    let (ok, stdout, stderr) = frsba(
        "reccut-no-truth-export",
        &[
            "export",
            blind.to_str().unwrap(),
            "--csv",
            csv_dir.to_str().unwrap(),
        ],
    );
    assert!(ok, "{stdout}\n{stderr}");
    let rows = |name: &str| {
        let file = csv_dir.join(format!("{}.csv", name.replace('/', "_")));
        std::fs::read_to_string(&file).unwrap().lines().count() - 1
    };
    assert_eq!(rows(topic::TRUTH), 0, "truth rows out of nothing");
    assert_eq!(rows(topic::MEASUREMENT), rec.topics.measurements.len());
    let identify = |rec: &Path, tag: &str| {
        let (ok, stdout, stderr) = frsba(tag, &["identify", "--input", rec.to_str().unwrap()]);
        assert!(ok, "{stdout}\n{stderr}");
        // The numbers, after the line's `PATH: `.
        stdout
            .split_once(": ")
            .map(|(_, numbers)| numbers.to_string())
            .unwrap()
    };
    assert_eq!(
        identify(&blind, "reccut-no-truth-identify"),
        identify(path, "reccut-identify"),
        "the identification from the recording without truth differs"
    );
    // From the recorded bench runs, staircase placement and excitations alone, the live run's
    // model file, to the last bit (what a hardware recording is identified from).
    let again = out.join("again.toml");
    let (ok, stdout, stderr) = frsba(
        "reccut-identify-model",
        &[
            "identify",
            "--input",
            blind.to_str().unwrap(),
            "--model",
            again.to_str().unwrap(),
        ],
    );
    assert!(ok, "{stdout}\n{stderr}");
    let live = frsba_ident::ModelFile::load(&out.join("model.toml")).unwrap();
    let mut replayed = frsba_ident::ModelFile::load(&again).unwrap();
    replayed.meta.created.clone_from(&live.meta.created);
    replayed.meta.source.clone_from(&live.meta.source);
    assert_eq!(replayed, live, "the model identified from the recording");
}

#[test]
fn a_120_s_lockstep_recording_holds_every_sample_and_reports_the_live_indexes() {
    let out = up_with("rec120", 120.0, &["--model", up_model().to_str().unwrap()]);
    let path = out.join("recording.mcap");
    let rec = Recording::open(&path).unwrap();
    assert_eq!(rec.end, End::Complete);
    assert_eq!(rec.recorder_stats().unwrap()["lost.total"], "0");
    let t = &rec.topics;

    // Every sample of the relay and the tracking run on each of the five chain topics.
    assert_every_sample_of_every_episode(&rec, 120.0, false);

    // The run reports its recording: one segment, nothing lost, no gap.
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["recording"]["gaps"], serde_json::json!([]));
    assert_eq!(run["recording"]["segments"][0]["lost"], 0);

    // `frsba report` on the recording: the live run's indexes, exactly.
    let report = out.join("report.json");
    let (ok, stdout, stderr) = frsba(
        "rec120-report",
        &[
            "report",
            path.to_str().unwrap(),
            "--json",
            report.to_str().unwrap(),
        ],
    );
    assert!(ok, "{stdout}\n{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(report["runs"][0]["indexes"], run["indexes"]);
    assert_eq!(report["runs"][0]["missing_samples"], 0);
    assert!(
        out.join("report").read_dir().unwrap().count() >= 2,
        "PNG and CSV"
    );

    // An independent reader: channels, schemas, counts, and the decoded fields.
    let py = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("py/read_mcap.py"))
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let schemas = BTreeMap::from([
        (topic::EPISODE, "frsba_msgs/msg/EpisodeSample"),
        (topic::RAW, "frsba_msgs/msg/RawSample"),
        (topic::TRUTH, "frsba_msgs/msg/TruthSample"),
        (topic::MEASUREMENT, "frsba_msgs/msg/MeasurementSample"),
        (topic::COMMAND, "frsba_msgs/msg/CommandSample"),
        (topic::COILS, "frsba_msgs/msg/CoilSample"),
        (topic::FIT, "frsba_msgs/msg/FitSample"),
        (topic::LOG, "rcl_interfaces/msg/Log"),
    ]);
    for (name, schema) in schemas {
        let c = &v["channels"][name];
        assert_eq!(c["schema"], schema, "{name}");
        assert_eq!(c["schema_encoding"], "ros2msg");
        assert_eq!(c["message_encoding"], "cdr");
        assert_eq!(c["count"], t.count(name) as u64, "{name}");
        // A channel without messages (a run without warnings) is not among the decoded ones.
        assert_eq!(
            v["decoded"][name].as_u64().unwrap_or(0),
            t.count(name) as u64,
            "{name}"
        );
    }
    let first_cmd = &v["first"][topic::COMMAND];
    let c = t.commands[0];
    assert_eq!(first_cmd["header"]["seq"], c.header.seq);
    assert_eq!(first_cmd["header"]["episode"], c.header.episode);
    assert_eq!(first_cmd["duty"][0].as_f64().unwrap(), c.duty[0]);
    assert_eq!(
        first_cmd["desired_pressure_kpa"].as_f64().unwrap(),
        c.desired_pressure_kpa
    );
    assert_eq!(first_cmd["gamma_hat"][4].as_f64().unwrap(), c.gamma_hat[4]);
    let last = &v["last"][topic::MEASUREMENT];
    let m = t.measurements.last().unwrap();
    assert_eq!(last["angle_deg"].as_f64().unwrap(), m.angle_deg);
    assert_eq!(last["header"]["sample_time_ns"], m.header.sample_time_ns);
    let coils = &v["last"][topic::COILS];
    let k = t.coils.last().unwrap();
    assert_eq!(
        coils["edge_time_s"][8].as_f64().unwrap(),
        k.edge_time_s[1][0]
    );
    assert_eq!(
        coils["applied_duty"][1].as_f64().unwrap(),
        k.applied_duty[1]
    );
    let e = &v["last"][topic::EPISODE];
    assert_eq!(
        e["model"]["gamma_max"][0].as_f64().unwrap(),
        t.episodes.last().unwrap().model.gamma_max[0]
    );

    // Rerun's own MCAP import (its ROS 2 reflection decoder, same version as the viewer) turns
    // every message into a row.
    let rerun = python().with_file_name("rerun");
    let rrd = out.join("imported.rrd");
    let convert = Command::new(&rerun)
        .env("RERUN_ANALYTICS", "0")
        .args([
            "mcap",
            "convert",
            "-d",
            "ros2_reflection",
            "--disable-raw-fallback",
        ])
        .arg(&path)
        .arg("-o")
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(
        convert.status.success(),
        "{}",
        String::from_utf8_lossy(&convert.stderr)
    );
    let stats = Command::new(&rerun)
        .env("RERUN_ANALYTICS", "0")
        .args(["rrd", "stats"])
        .arg(&rrd)
        .output()
        .unwrap();
    // Numbers are printed with (narrow, no-break) spaces between the thousands.
    let text: String = String::from_utf8_lossy(&stats.stdout)
        .chars()
        .filter(|c| *c == '\n' || !c.is_whitespace())
        .collect();
    // Every message of every channel, the log's included (an entity per channel that has
    // messages: a run without warnings has no log entity).
    let total = rec.message_count();
    let entities = CHANNELS.iter().filter(|n| t.count(n) > 0).count();
    assert!(
        text.contains(&format!("num_rows={total}\n"))
            && text.contains(&format!("num_entity_paths={entities}\n")),
        "rerun's import of the recording: {text}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_copy_cut_at_any_byte_still_reports_and_exports_with_a_warning() {
    let out = up("reccut", 20.0);
    let path = out.join("recording.mcap");
    let full = Recording::open(&path).unwrap();
    assert_eq!(full.end, End::Complete);
    assert_eq!(full.recorder_stats().unwrap()["lost.total"], "0");
    // The whole identification is in it: every bench run, the staircase, Data 1 and Data 2.
    assert_every_sample_of_every_episode(&full, 20.0, true);
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    no_truth_reports_exports_and_identifies_as_with_it(&out, &path, &run, full.topics.truth.len());
    let bytes = std::fs::read(&path).unwrap();
    // The tracking episode is the file's last part (after the identification's bench runs,
    // staircase, excitations and relay): its share of the messages is about its share of the
    // bytes.
    let tracking_id = replay::episodes(&full.topics)
        .iter()
        .find(|e| e.is(EpisodeKind::Tracking))
        .unwrap()
        .header
        .episode;
    let tracking_messages = replay::samples_of(&full.topics, tracking_id).commands.len() * 5;
    let tail =
        (bytes.len() as u128 * tracking_messages as u128 / full.message_count() as u128) as usize;
    assert!(
        tail > 100_000,
        "the tracking run's part of the file: {tail} bytes"
    );
    // Cuts inside the tracking episode, one in the summary, and one an odd number of bytes in.
    for (i, cut) in [
        bytes.len() - 1,
        bytes.len() - 40_000,
        bytes.len() - tail * 7 / 10 + 13,
        bytes.len() - tail * 3 / 10 + 7,
    ]
    .into_iter()
    .enumerate()
    {
        let cut_path = out.join(format!("cut{i}.mcap"));
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        let rec = Recording::open(&cut_path).unwrap();
        assert!(matches!(rec.end, End::Truncated { .. }), "cut at {cut}");
        // What it holds is a prefix of the whole recording, topic by topic.
        assert_eq!(
            rec.topics.measurements[..],
            full.topics.measurements[..rec.topics.measurements.len()]
        );
        assert_eq!(
            rec.topics.commands[..],
            full.topics.commands[..rec.topics.commands.len()]
        );

        let json = out.join(format!("cut{i}.json"));
        let (ok, stdout, stderr) = frsba(
            "reccut-report",
            &[
                "report",
                cut_path.to_str().unwrap(),
                "--json",
                json.to_str().unwrap(),
                "--out",
                out.join(format!("cut{i}-report")).to_str().unwrap(),
            ],
        );
        assert!(ok, "report of a copy cut at {cut}:\n{stdout}\n{stderr}");
        assert!(
            stderr.contains("is truncated") && stderr.contains("the data ends at"),
            "no warning: {stderr}"
        );
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let tracking = replay::episodes(&rec.topics)
            .into_iter()
            .find(|e| e.is(EpisodeKind::Tracking))
            .unwrap();
        // The recorder drains topic by topic, so a cut leaves them at slightly different
        // samples: a sample is complete with its measurement and command (truth, which real
        // hardware has none of, only fills the truth columns).
        let s = replay::samples_of(&rec.topics, tracking.header.episode);
        let complete = s
            .commands
            .keys()
            .filter(|k| s.measurements.contains_key(k))
            .count() as u64;
        assert!(
            complete > 0,
            "cut at {cut}: the tracking run is in the copy"
        );
        assert_eq!(
            report["runs"][0]["missing_samples"],
            tracking.n_samples - complete
        );
        assert!(report["warning"].as_str().unwrap().contains("truncated"));

        // The excitations come before the cut: the identification from the copy works too.
        let (ok, stdout, stderr) = frsba(
            "reccut-identify",
            &["identify", "--input", cut_path.to_str().unwrap()],
        );
        assert!(ok, "identify on a copy cut at {cut}:\n{stdout}\n{stderr}");
        assert!(stderr.contains("is truncated"), "no warning: {stderr}");
        assert!(stdout.contains("fit Data 1 validation"), "{stdout}");

        let csv_dir = out.join(format!("cut{i}-csv"));
        let (ok, stdout, stderr) = frsba(
            "reccut-export",
            &[
                "export",
                cut_path.to_str().unwrap(),
                "--csv",
                csv_dir.to_str().unwrap(),
            ],
        );
        assert!(ok, "export of a copy cut at {cut}:\n{stdout}\n{stderr}");
        assert!(stderr.contains("is truncated"), "no warning: {stderr}");
        for name in CHANNELS {
            let file = csv_dir.join(format!("{}.csv", name.replace('/', "_")));
            let rows = std::fs::read_to_string(&file).unwrap().lines().count() - 1;
            assert_eq!(rows, rec.topics.count(name), "{}", file.display());
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// The recorder, as a process, writes a warning published on `frsba/log` into its log channel,
/// and Python's ROS 2 decoder reads it back from the schema alone (`rcl_interfaces/msg/Log`).
/// The test publishes the line itself, as `frsba_wire::logging`'s thread does for a process,
/// so this holds whatever the services log.
#[test]
fn a_warning_on_the_bus_is_in_the_log_channel_for_python() {
    use std::io::BufRead as _;
    let out = scratch("reclog-bus");
    let domain = frsba_pipeline::local::OwnedDomain::new("reclog_bus");
    let bus =
        frsba_wire::Bus::<iceoryx2::service::ipc::Service>::new(domain.name(), "test").unwrap();
    let logs = bus
        .outbox::<frsba_wire::LogSample>(topic::LOG, &[])
        .unwrap();
    let mut recorder = Command::new(bin_dir().join("frsba-recorder"))
        .args(["--config", config_dir().to_str().unwrap()])
        .args(["--domain", domain.name()])
        .args(["--out", out.to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = recorder.stdout.take().unwrap();
    let recorder = KillOnDrop(recorder);
    let _watchdog = Watchdog::new("reclog-bus", Duration::from_secs(60), vec![recorder.0.id()]);
    let mut line = String::new();
    std::io::BufReader::new(stdout)
        .read_line(&mut line)
        .unwrap();
    assert_eq!(line.trim(), "ready");
    let mut warning = frsba_wire::LogSample {
        header: frsba_wire::Header {
            episode: 3,
            stamp_ns: frsba_wire::monotonic_ns(),
            ..frsba_wire::Header::default()
        },
        wall_ns: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64,
        level: frsba_wire::log_level::WARN,
        ..frsba_wire::LogSample::default()
    };
    warning.set_name("controller");
    warning.set_msg("chamber reading stale k=12 — 3 samples");
    logs.send(warning).unwrap();
    let mut error = warning;
    error.level = frsba_wire::log_level::ERROR;
    error.set_msg("valve driver gone");
    logs.send(error).unwrap();
    // Past one flush, then SIGTERM: the recorder drains, finishes the file and exits.
    std::thread::sleep(frsba_record::writer::FLUSH_EVERY * 2);
    let mut recorder = recorder;
    let term = Command::new("kill")
        .args(["-TERM", &recorder.0.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    assert!(recorder.0.wait().unwrap().success());
    drop(logs);
    drop(bus);

    let path = out.join("recording.mcap");
    let rec = Recording::open(&path).unwrap();
    assert_eq!(rec.end, End::Complete);
    assert_eq!(rec.recorder_stats().unwrap()["received.frsba/log"], "2");
    let v = python_log_channel(&path);
    let lines = v["lines"].as_array().unwrap();
    assert_eq!(lines.len(), 2, "{lines:?}");
    for (l, sent) in lines.iter().zip([&warning, &error]) {
        assert_eq!(l["level"], u64::from(sent.level));
        assert_eq!(l["name"], "controller");
        assert_eq!(l["msg"], sent.msg());
        assert_eq!(l["stamp_ns"], sent.wall_ns);
        assert_eq!(l["publish_time"], sent.header.stamp_ns);
        assert_eq!(
            (&l["file"], &l["function"], &l["line"]),
            (&"".into(), &"".into(), &0.into())
        );
    }
    assert_eq!(
        (&lines[0]["sequence"], &lines[1]["sequence"]),
        (&0.into(), &1.into())
    );
    std::fs::remove_dir_all(&out).unwrap();
}

/// A restarted controller makes `ident` (its orchestrator) warn; the warning goes through the
/// bus into the recording's log channel, where Python's ROS 2 decoder reads it from the schema
/// alone (`rcl_interfaces/msg/Log`: level 30, the process's name, the text) and Rerun's MCAP
/// import takes it too; and into the viewer's text log (`…/log/ident`).
#[test]
fn a_restart_warning_is_in_the_log_channel_and_the_viewer() {
    let model = up_model().to_str().unwrap();
    let out = up_with(
        "reclog",
        3.0,
        &["--model", model, "--fault", "controller=kill@100"],
    );
    let path = out.join("recording.mcap");
    let rec = Recording::open(&out).unwrap();
    assert_eq!(rec.end, End::Complete);
    let logs = &rec.topics.logs;
    let is_restart = |level: u64, name: &str, msg: &str| {
        level == 30 && name == "ident" && msg.contains("controller")
    };
    let warning = logs
        .iter()
        .find(|l| is_restart(u64::from(l.level), l.name(), l.msg()))
        .unwrap_or_else(|| {
            let all: Vec<_> = logs.iter().map(|l| (l.level, l.name(), l.msg())).collect();
            panic!("no restart warning of ident in the log channel: {all:?}")
        });

    // Python's reader, from the schema alone.
    let v = python_log_channel(&path);
    let lines = v["lines"].as_array().unwrap();
    assert_eq!(lines.len(), logs.len(), "{lines:?}");
    let found = lines
        .iter()
        .find(|l| {
            is_restart(
                l["level"].as_u64().unwrap(),
                l["name"].as_str().unwrap(),
                l["msg"].as_str().unwrap(),
            )
        })
        .unwrap_or_else(|| panic!("Python finds no restart warning of ident: {lines:?}"));
    assert_eq!(found["msg"], warning.msg());
    assert_eq!(found["stamp_ns"], warning.wall_ns);
    assert_eq!(found["publish_time"], warning.header.stamp_ns);
    assert_eq!(found["sequence"], warning.header.pub_seq);
    assert_eq!(found["file"], "");
    assert_eq!(found["function"], "");
    assert_eq!(found["line"], 0);
    eprintln!("log channel: {lines:?}");

    // Rerun's MCAP import decodes the log channel too: a row per message of the file.
    let rrd = out.join("imported.rrd");
    let rerun = python().with_file_name("rerun");
    let convert = Command::new(&rerun)
        .env("RERUN_ANALYTICS", "0")
        .args(["mcap", "convert", "-d", "ros2_reflection"])
        .arg("--disable-raw-fallback")
        .arg(&path)
        .arg("-o")
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(
        convert.status.success(),
        "{}",
        String::from_utf8_lossy(&convert.stderr)
    );
    let print = frsba_system_tests::rerun(&["rrd", "print"], &rrd);
    assert!(print.contains(" - /frsba/log - "), "{print}");

    // The viewer shows it as a text log of ident (in its episode's subtree or under log/).
    let print = frsba_system_tests::rerun(&["rrd", "print"], &out.join("viewer.rrd"));
    assert!(
        print
            .lines()
            .any(|l| l.contains("/log/ident - ") && l.contains("TextLog:text")),
        "no text log of ident in the viewer's recording:\n{print}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The state letter of process `pid` in /proc (None when it is gone; `Z` for a zombie, which
/// has ended and only waits for whoever adopted it to reap it).
fn proc_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "pid (comm) S ...": the state follows the last ')'.
    stat.rsplit_once(')')
        .and_then(|(_, rest)| rest.trim_start().chars().next())
}

/// A launcher killed with SIGKILL cannot stop its processes; they notice its death
/// (PR_SET_PDEATHSIG) and stop on their clean path: each ends, the recorder finishes its
/// MCAP file, the viewer its .rrd, and no node of the run is left in /dev/shm.
#[test]
fn a_killed_launcher_takes_its_processes_down_cleanly() {
    let out = scratch("orphans");
    let launcher = Command::new(bin_dir().join("frsba"))
        .args([
            "up",
            "--config",
            config_dir().to_str().unwrap(),
            "--model",
            up_model().to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration-s",
            "60",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let launcher_pid = launcher.id();
    let mut launcher = KillOnDrop(launcher);
    let _watchdog = Watchdog::new("orphans", Duration::from_secs(120), vec![launcher_pid]);
    // Wait until the tracking run has started (the relay is done).
    let log_path = out.join("launcher.log");
    let started = std::time::Instant::now();
    let log = loop {
        let log = std::fs::read_to_string(&log_path).unwrap_or_default();
        if log.contains("ident: relay Ku") {
            break log;
        }
        assert!(
            started.elapsed() < Duration::from_secs(90),
            "no tracking run in time:\n{log}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let pids: Vec<u32> = log
        .lines()
        .filter_map(|l| l.split("(pid ").nth(1))
        .filter_map(|rest| rest.trim_end_matches(')').parse().ok())
        .collect();
    assert_eq!(
        pids.len(),
        7,
        "the seven processes of process-compose.yaml:\n{log}"
    );
    let domain = run_domain(&log).to_string();
    let _orphan_watchdog =
        Watchdog::new("orphans (services)", Duration::from_secs(120), pids.clone());
    std::thread::sleep(Duration::from_secs(1));
    launcher.0.kill().unwrap();
    launcher.0.wait().unwrap();

    let killed = std::time::Instant::now();
    let alive = |pids: &[u32]| -> Vec<u32> {
        pids.iter()
            .copied()
            .filter(|&p| proc_state(p).is_some_and(|s| s != 'Z'))
            .collect()
    };
    while !alive(&pids).is_empty() && killed.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(
        alive(&pids),
        Vec::<u32>::new(),
        "still running 30 s after the launcher died"
    );
    eprintln!(
        "all 7 processes ended {:.2} s after the launcher was killed",
        killed.elapsed().as_secs_f64()
    );
    let rec = Recording::open(&out.join("recording.mcap")).unwrap();
    assert_eq!(
        rec.end,
        End::Complete,
        "the recorder did not finish its file"
    );
    assert!(
        frsba_system_tests::rrd_finished(&out.join("viewer.rrd")),
        "the viewer did not finish its file"
    );
    let left = frsba_pipeline::local::domain_leftovers(&domain);
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    // The launcher's domain outlived it: remove the management file it would have removed.
    frsba_pipeline::local::remove_domain(&domain);
    std::fs::remove_dir_all(&out).unwrap();
}

/// A service whose stdout and stderr are gone (the launcher that read them died) still stops
/// cleanly on SIGTERM: its last lines must not panic it (exit status 101) before it has
/// finished.
#[test]
fn services_whose_output_is_gone_still_stop_cleanly() {
    let out = scratch("no-output");
    for service in ALL_SERVICES.iter().chain(&SINKS) {
        let domain = frsba_pipeline::local::OwnedDomain::new("no_output");
        let mut cmd = Command::new(bin_dir().join(format!("frsba-{service}")));
        cmd.args(["--config", config_dir().to_str().unwrap()])
            .args(["--domain", domain.name()]);
        if SINKS.contains(service) {
            cmd.args(["--out", out.join(service).to_str().unwrap()]);
        }
        let child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut child = KillOnDrop(child);
        let _watchdog = Watchdog::new(service, Duration::from_secs(60), vec![child.0.id()]);
        let mut line = String::new();
        let stdout = child.0.stdout.take().unwrap();
        std::io::BufRead::read_line(&mut std::io::BufReader::new(stdout), &mut line).unwrap();
        assert_eq!(line.trim(), "ready", "{service}");
        // Both pipes closed: every later write of the service fails (EPIPE).
        drop(child.0.stderr.take());
        let term = Command::new("kill")
            .args(["-TERM", &child.0.id().to_string()])
            .status()
            .unwrap();
        assert!(term.success());
        let status = child.0.wait().unwrap();
        assert!(status.success(), "{service}: {status}");
    }
    if matches!(std::fs::exists(&out), Ok(true)) {
        std::fs::remove_dir_all(&out).unwrap();
    }
}

/// The log channel of `path` as Python's `mcap` reader with its ROS 2 decoder sees it
/// (`py/read_log.py`), after checking the channel's standard schema and encodings.
fn python_log_channel(path: &Path) -> serde_json::Value {
    let py = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("py/read_log.py"))
        .arg(path)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(v["channel"]["schema"], "rcl_interfaces/msg/Log");
    assert_eq!(v["channel"]["schema_encoding"], "ros2msg");
    assert_eq!(v["channel"]["message_encoding"], "cdr");
    v
}
