//! What a researcher does with a recording afterwards: `frsba report` (the six indexes and the
//! figures of every tracking episode, computed as the live run computed them), `frsba export`
//! (one CSV per topic, the processes' log included) and `frsba identify --input REC.mcap` (the live identification repeated
//! on the recorded excitation records). All three read a recording cut short by a crash: every
//! complete chunk, with a warning saying where the data ends.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result, bail};
use frsba_record::Recording;
use frsba_record::replay;
use frsba_replay::RecordedRunner;
use frsba_study::identification::{identify_plant_with, valve_bench};
use frsba_study::report::{self, IdentifyJson, RunJson};
use frsba_study::{ConfigSet, outputs};
use frsba_wire::{EpisodeKind, WireSample, topic};
use serde::Serialize;

/// Open a recording (file or run directory) and print its truncation warning, if any.
pub fn open(path: &Path) -> Result<Recording> {
    let rec = Recording::open(path)?;
    if let Some(w) = rec.warning() {
        eprintln!("frsba: {w}");
    }
    Ok(rec)
}

/// One tracking episode in `frsba report --json`.
#[derive(Debug, Serialize)]
pub struct ReportRun {
    pub episode: u64,
    #[serde(flatten)]
    pub run: RunJson,
    /// Samples the episode was to run, and those the recording has no complete sample for.
    pub expected_samples: u64,
    pub missing_samples: u64,
}

#[derive(Debug, Serialize)]
pub struct ReportJson {
    pub recording: String,
    /// The truncation warning (None for a complete file).
    pub warning: Option<String>,
    pub messages: BTreeMap<String, usize>,
    pub runs: Vec<ReportRun>,
}

/// `frsba report REC [--json FILE] [--out DIR] [--config DIR]`.
pub fn report(
    input: &Path,
    json: Option<&Path>,
    out: Option<&Path>,
    config: Option<&Path>,
) -> Result<()> {
    let rec = open(input)?;
    let configs = frsba_replay::configs_of(&rec, config)?;
    let out = out.map_or_else(|| default_report_dir(input), Path::to_path_buf);
    let mut runs = Vec::new();
    for e in replay::episodes(&rec.topics)
        .iter()
        .filter(|e| e.is(EpisodeKind::Tracking))
    {
        let r = match frsba_replay::tracking_run(&rec.topics, e, &configs) {
            Ok(r) => r,
            // An episode whose samples are all in a lost part: say so, report the others.
            Err(err) => {
                eprintln!("frsba report: {err}");
                continue;
            }
        };
        println!("{}", report::run_text(r.kind, &r.run));
        if r.missing > 0 {
            println!(
                "  {} of {} samples are not in the recording",
                r.missing, r.expected
            );
        }
        let run_json = RunJson::new(r.kind, &r.run);
        let stem = format!(
            "episode-{}-{}-{}",
            runs.len() + 1,
            r.kind.name(),
            r.run.trajectory
        );
        report::create_dir(&out)?;
        outputs::draw_run(&out.join(format!("{stem}.png")), &r.run, &run_json)?;
        report::write_run_csv(&out.join(format!("{stem}.csv")), &r.run.log)?;
        runs.push(ReportRun {
            episode: e.header.episode,
            run: run_json,
            expected_samples: r.expected,
            missing_samples: r.missing,
        });
    }
    if runs.is_empty() {
        bail!(
            "{}: no tracking episode with a complete sample",
            input.display()
        );
    }
    println!("frsba report: figures and CSVs in {}", out.display());
    if let Some(path) = json {
        let j = ReportJson {
            recording: input.display().to_string(),
            warning: rec.warning(),
            messages: frsba_record::schema::CHANNELS
                .iter()
                .map(|t| (t.to_string(), rec.topics.count(t)))
                .collect(),
            runs,
        };
        crate::write_json_file(path, &j)?;
    }
    Ok(())
}

/// `<dir of the recording>/report/`.
fn default_report_dir(input: &Path) -> PathBuf {
    let base = if input.is_dir() {
        input.to_path_buf()
    } else {
        input.parent().map_or_else(PathBuf::new, Path::to_path_buf)
    };
    base.join("report")
}

/// Flatten a message into (column, value) pairs: nested fields joined with `.`, array
/// elements numbered (`duty.0`, `duty.1`), numbers in their shortest exact form.
fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    let key = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        serde_json::Value::Object(m) => {
            for (k, v) in m {
                flatten(&key(k), v, out);
            }
        }
        serde_json::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                flatten(&key(&i.to_string()), v, out);
            }
        }
        serde_json::Value::Null => out.push((prefix.to_string(), String::new())),
        serde_json::Value::String(s) => out.push((prefix.to_string(), s.clone())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

fn write_topic<T: WireSample + Default>(dir: &Path, name: &str, samples: &[T]) -> Result<PathBuf> {
    let path = dir.join(format!("{}.csv", name.replace('/', "_")));
    let mut w = csv::Writer::from_writer(
        frsba_config::private::create_file(&path)
            .with_context(|| format!("cannot create {}", path.display()))?,
    );
    let mut header_written = false;
    for s in samples {
        let mut cells = Vec::new();
        flatten("", &serde_json::to_value(s)?, &mut cells);
        if !header_written {
            w.write_record(cells.iter().map(|(k, _)| k.as_str()))?;
            header_written = true;
        }
        w.write_record(cells.iter().map(|(_, v)| v.as_str()))?;
    }
    if !header_written {
        // An empty topic still gets its columns.
        let mut cells = Vec::new();
        flatten("", &serde_json::to_value(T::default())?, &mut cells);
        w.write_record(cells.iter().map(|(k, _)| k.as_str()))?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

/// One line of `frsba_log.csv`: what the log channel holds (`rcl_interfaces/msg/Log` carries
/// no episode).
#[derive(Debug, Serialize)]
struct LogRow<'a> {
    /// CLOCK_REALTIME when it was logged, ns since the Unix epoch.
    wall_ns: u64,
    /// CLOCK_MONOTONIC when it was logged (the MCAP publish time), ns: the clock of every
    /// sample's `header.stamp_ns`.
    stamp_ns: u64,
    /// The publisher's count of lines (the MCAP sequence).
    pub_seq: u64,
    /// ROS 2 numbers: 10 debug, 20 info, 30 warn, 40 error.
    level: u8,
    process: &'a str,
    msg: &'a str,
}

fn write_logs(dir: &Path, lines: &[frsba_wire::LogSample]) -> Result<PathBuf> {
    let path = dir.join(format!("{}.csv", topic::LOG.replace('/', "_")));
    let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(
        frsba_config::private::create_file(&path)
            .with_context(|| format!("cannot create {}", path.display()))?,
    );
    // The columns also when there is no line.
    w.write_record(["wall_ns", "stamp_ns", "pub_seq", "level", "process", "msg"])?;
    for l in lines {
        w.serialize(LogRow {
            wall_ns: l.wall_ns,
            stamp_ns: l.header.stamp_ns,
            pub_seq: l.header.pub_seq,
            level: l.level,
            process: l.name(),
            msg: l.msg(),
        })?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

/// `frsba export REC --csv DIR`.
pub fn export(input: &Path, dir: &Path) -> Result<()> {
    let rec = open(input)?;
    report::create_dir(dir)?;
    let t = &rec.topics;
    let written = [
        (
            topic::EPISODE,
            write_topic(dir, topic::EPISODE, &t.episodes)?,
        ),
        (topic::RAW, write_topic(dir, topic::RAW, &t.raw)?),
        (topic::TRUTH, write_topic(dir, topic::TRUTH, &t.truth)?),
        (
            topic::MEASUREMENT,
            write_topic(dir, topic::MEASUREMENT, &t.measurements)?,
        ),
        (
            topic::COMMAND,
            write_topic(dir, topic::COMMAND, &t.commands)?,
        ),
        (topic::COILS, write_topic(dir, topic::COILS, &t.coils)?),
        (topic::FIT, write_topic(dir, topic::FIT, &t.fits)?),
        (topic::LOG, write_logs(dir, &t.logs)?),
    ];
    for (name, path) in written {
        println!("{name}: {} rows -> {}", t.count(name), path.display());
    }
    Ok(())
}

/// `frsba identify --input REC.mcap`: the pipeline's identification repeated on the recorded
/// records (the valve bench's runs, SRIVC on Data 1 and Data 2, the bounds, the model file).
pub fn identify(
    input: &Path,
    config: Option<&Path>,
    json: Option<&Path>,
    model: Option<&Path>,
) -> Result<()> {
    let rec = open(input)?;
    let configs: ConfigSet = frsba_replay::configs_of(&rec, config)?;
    let study = &configs.study;
    // The plant of the recorded excitations (its noise seed travels in the episode; the sensor
    // latencies the fit aligns come from the plant configuration).
    let seed = replay::episodes(&rec.topics)
        .iter()
        .find(|e| e.is(EpisodeKind::Excitation))
        .map(|e| e.seed)
        .with_context(|| format!("{}: no excitation episode recorded", input.display()))?;
    // The valve bench from its recorded runs (each replayed as the live job followed it), so
    // the model file is the live one — on real hardware too, where nothing could rerun it.
    let mut runner = RecordedRunner::new(&rec);
    let bench = valve_bench(&mut runner, &configs, seed)?;
    // Data 1 and Data 2 over the ranges their episodes carry (the live placement).
    let placement = frsba_replay::recorded_placement(&rec.topics, &configs);
    let id = identify_plant_with(
        &mut runner,
        &configs,
        seed,
        &bench,
        &placement,
        &outputs::timestamp(),
    )?;
    println!("{}: {}", input.display(), id.summary());
    for w in id.warnings() {
        eprintln!("frsba identify: warning: {w}");
    }
    let j = IdentifyJson::new(&id.estimate, study.timing.sample_time_s());
    crate::print_parameters(&j);
    if let Some(path) = json {
        crate::write_json_file(path, &j)?;
    }
    if let Some(path) = model {
        id.model_file
            .save(path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("model file: {}", path.display());
    }
    Ok(())
}
