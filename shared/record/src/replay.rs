//! The runs of a recording, rebuilt from its samples with the same functions the live
//! orchestrator uses (`frsba_pipeline::orchestrator::{tracking_sample, excitation_row}`), so a
//! report from the recording equals the live run's numbers exactly.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use frsba_control::ControllerModel;
use frsba_plant::PlantConfig;
use frsba_signal::{IndexAccumulator, Multisine, Trajectory};
use frsba_study::claims::ControllerKind;
use frsba_study::closed_loop::{LogRow, TrackingRun};
use frsba_study::config::ExcitationConfig;
use frsba_study::identification::Excitation;
use frsba_study::runner::Runner;
use frsba_study::tuning::RelayTuning;
use frsba_study::{ConfigSet, StudyError};
use frsba_wire::{
    CommandSample, ControllerCode, EpisodeKind, EpisodeSample, MeasurementSample, TruthSample,
};

use crate::RecordError;
use crate::reader::{Recording, Topics};

/// The episodes of a recording that ran something (not Idle), once each, in order.
pub fn episodes(topics: &Topics) -> Vec<EpisodeSample> {
    let mut seen = std::collections::BTreeSet::new();
    topics
        .episodes
        .iter()
        .filter(|e| e.kind != EpisodeKind::Idle as u8 && e.n_samples > 0)
        .filter(|e| seen.insert(e.header.episode))
        .copied()
        .collect()
}

/// An episode's samples by sequence number (a later sample of the same k replaces an earlier
/// one, as in the live orchestrator).
#[derive(Debug, Default)]
pub struct EpisodeSamples {
    pub truth: BTreeMap<u64, TruthSample>,
    pub measurements: BTreeMap<u64, MeasurementSample>,
    pub commands: BTreeMap<u64, CommandSample>,
}

pub fn samples_of(topics: &Topics, episode: u64) -> EpisodeSamples {
    let mut s = EpisodeSamples::default();
    for t in topics.truth.iter().filter(|t| t.header.episode == episode) {
        s.truth.insert(t.header.seq, *t);
    }
    for m in topics
        .measurements
        .iter()
        .filter(|m| m.header.episode == episode)
    {
        s.measurements.insert(m.header.seq, *m);
    }
    for c in topics
        .commands
        .iter()
        .filter(|c| c.header.episode == episode)
    {
        s.commands.insert(c.header.seq, *c);
    }
    s
}

/// The controller an episode names.
pub fn controller_kind(e: &EpisodeSample) -> Option<ControllerKind> {
    match e.controller {
        c if c == ControllerCode::Pid as u8 => Some(ControllerKind::Pid),
        c if c == ControllerCode::Smc as u8 => Some(ControllerKind::Smc),
        c if c == ControllerCode::Arc as u8 => Some(ControllerKind::Arc),
        _ => None,
    }
}

/// A tracking episode rebuilt.
#[derive(Debug, Clone)]
pub struct ReplayedRun {
    pub episode: EpisodeSample,
    pub kind: ControllerKind,
    pub run: TrackingRun,
    /// Samples the episode was to run.
    pub expected: u64,
    /// Samples k < expected the recording has no complete (truth, measurement, command) for.
    pub missing: u64,
}

/// Rebuild tracking episode `e`: every sample k < n with truth, measurement and command, in
/// order — the rows and indexes the live run computed.
pub fn tracking_run(
    topics: &Topics,
    e: &EpisodeSample,
    configs: &ConfigSet,
) -> Result<ReplayedRun, StudyError> {
    let name = e.trajectory_name();
    let trajectory: &Trajectory = configs.trajectories.get(name).ok_or_else(|| {
        StudyError::Other(format!(
            "episode {}: trajectory `{name}` is not in the configuration",
            e.header.episode
        ))
    })?;
    let kind = controller_kind(e).ok_or_else(|| {
        StudyError::Other(format!(
            "episode {}: unknown controller code {}",
            e.header.episode, e.controller
        ))
    })?;
    let s = samples_of(topics, e.header.episode);
    let mut indexes = IndexAccumulator::new(configs.study.comparison.skip_s);
    // The samples the file holds, not the count its episode claims: a damaged episode record
    // may claim 2^63 of them.
    let mut log = Vec::with_capacity(s.truth.len());
    for (&k, t) in s.truth.range(..e.n_samples) {
        let (Some(m), Some(c)) = (s.measurements.get(&k), s.commands.get(&k)) else {
            continue;
        };
        let (sample, row) = frsba_pipeline::orchestrator::tracking_sample(trajectory, t, m, c);
        indexes.push(&sample);
        log.push(row);
    }
    let missing = e.n_samples.saturating_sub(log.len() as u64);
    if log.is_empty() {
        return Err(StudyError::Other(format!(
            "episode {}: no complete sample in the recording",
            e.header.episode
        )));
    }
    Ok(ReplayedRun {
        episode: *e,
        kind,
        run: TrackingRun {
            controller: kind.label().to_string(),
            trajectory: name.to_string(),
            simulated_s: e.n_samples as f64 / configs.study.timing.sample_hz,
            indexes: indexes.finish(),
            log,
        },
        expected: e.n_samples,
        missing,
    })
}

/// The record of excitation episode `e` (precharge dropped, time from the record's start).
/// None when a sample of it is missing: an identification needs the whole record.
pub fn excitation_log(topics: &Topics, e: &EpisodeSample, sample_hz: f64) -> Option<Vec<LogRow>> {
    let s = samples_of(topics, e.header.episode);
    // Every sample must be there; a damaged episode record may claim more than the file holds.
    if (s.truth.len() as u64) < e.n_samples {
        return None;
    }
    let mut log = Vec::with_capacity(s.truth.len());
    for k in 0..e.n_samples {
        let (t, m, c) = (
            s.truth.get(&k)?,
            s.measurements.get(&k)?,
            s.commands.get(&k)?,
        );
        log.extend(frsba_pipeline::orchestrator::excitation_row(
            k,
            e.precharge_samples,
            sample_hz,
            t,
            m,
            c,
        ));
    }
    Some(log)
}

/// A [`Runner`] that answers the identification's excitations from a recording: with it,
/// `identify_plant_with` repeats the live identification on the recorded records.
#[derive(Debug)]
pub struct RecordedRunner<'a> {
    topics: &'a Topics,
    source: PathBuf,
}

impl<'a> RecordedRunner<'a> {
    pub fn new(recording: &'a Recording) -> Self {
        Self {
            topics: &recording.topics,
            source: recording.path.clone(),
        }
    }
}

impl Runner for RecordedRunner<'_> {
    fn excite(
        &mut self,
        configs: &ConfigSet,
        _plant: &PlantConfig,
        _model: &ControllerModel,
        data: &ExcitationConfig,
    ) -> Result<Excitation, StudyError> {
        let selector =
            frsba_pipeline::runner::excitation_selector(configs, data).ok_or_else(|| {
                StudyError::Other("a recording holds study.toml's data1 or data2 only".into())
            })?;
        // The last complete record of that signal (an episode re-sent under a new id leaves an
        // empty first attempt).
        let log = episodes(self.topics)
            .iter()
            .rev()
            .filter(|e| e.kind == EpisodeKind::Excitation as u8 && e.signal == selector)
            .find_map(|e| excitation_log(self.topics, e, configs.study.timing.sample_hz))
            .ok_or_else(|| {
                StudyError::Other(format!(
                    "{}: no complete Data {selector} excitation record",
                    self.source.display()
                ))
            })?;
        Ok(Excitation {
            signal: Multisine::design(&data.signal)?,
            log,
        })
    }

    fn relay(&mut self, _: &ConfigSet, _: &PlantConfig) -> Result<RelayTuning, StudyError> {
        Err(StudyError::Other(
            "a recorded identification does not rerun the relay experiment".into(),
        ))
    }

    fn track(
        &mut self,
        _: ControllerKind,
        _: &ConfigSet,
        _: &PlantConfig,
        _: &ControllerModel,
        _: &RelayTuning,
        _: &Trajectory,
        _: f64,
    ) -> Result<TrackingRun, StudyError> {
        Err(StudyError::Other(
            "a recording cannot run a new tracking experiment".into(),
        ))
    }
}

/// The configuration files the recorder attached (by name).
pub const CONFIG_FILES: [&str; 5] = [
    "plant.toml",
    "control.toml",
    "ident.toml",
    "trajectories.toml",
    "study.toml",
];

/// The configuration a recording was made with (its attachments), or the files of
/// `override_dir` when given.
pub fn configs_of(recording: &Recording, override_dir: Option<&Path>) -> Result<ConfigSet, String> {
    if let Some(dir) = override_dir {
        return ConfigSet::load(dir, None).map_err(|e| e.to_string());
    }
    let missing: Vec<&str> = CONFIG_FILES
        .iter()
        .filter(|n| !recording.attachments.contains_key(**n))
        .copied()
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "{}: the recording has no attached {} (pass --config DIR)",
            recording.path.display(),
            missing.join(", ")
        ));
    }
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let dir = std::env::temp_dir().join(format!("frsba-config-{}-{nanos}", std::process::id()));
    let result = (|| {
        frsba_config::private::create_dir_all(&dir)
            .map_err(|e| format!("{}: {e}", dir.display()))?;
        for name in CONFIG_FILES {
            frsba_config::private::write(&dir.join(name), &recording.attachments[name])
                .map_err(|e| format!("{}: {e}", dir.join(name).display()))?;
        }
        let mut configs = ConfigSet::load(&dir, None).map_err(|e| {
            format!(
                "the configuration attached to {}: {e}",
                recording.path.display()
            )
        })?;
        // Name the file by where it came from, not by the scratch directory.
        configs.plant_path = PathBuf::from(format!("{}#plant.toml", recording.path.display()));
        Ok(configs)
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

/// What one segment holds, in the run's terms.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SegmentCoverage {
    pub file: String,
    pub messages: usize,
    pub truncated: bool,
    /// First and last measurement: (episode, sample).
    pub first: Option<(u64, u64)>,
    pub last: Option<(u64, u64)>,
    /// Samples the recorder counted as lost (from its metadata; None if it did not finish).
    pub lost: Option<u64>,
}

/// Measurements published but in no segment: a jump in the sensor's `pub_seq` between two
/// recorded ones (the samples a dead recorder missed before its successor started, or a full
/// queue in real time). Samples the plant never published (after a real-time stall it publishes
/// only the newest) are not gaps: `pub_seq` counts what was sent.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Gap {
    /// The episode of the first measurement after the gap.
    pub episode: u64,
    /// The samples between the two recorded measurements (within `episode`).
    pub from_seq: u64,
    pub to_seq: u64,
    /// Measurements lost (from `pub_seq`).
    pub samples: u64,
}

/// What the segments of a run directory cover.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Coverage {
    pub segments: Vec<SegmentCoverage>,
    pub gaps: Vec<Gap>,
    /// Warnings from truncated segments.
    pub warnings: Vec<String>,
}

/// Read every segment of run directory `dir`, in order, and find the measurements published
/// but recorded in none ([`Gap`]).
pub fn coverage(dir: &Path) -> Result<Coverage, RecordError> {
    let mut segments = Vec::new();
    let mut warnings = Vec::new();
    let mut gaps = Vec::new();
    let mut previous: Option<MeasurementSample> = None;
    let mut known: BTreeMap<u64, EpisodeSample> = BTreeMap::new();
    for path in crate::reader::segments_in(dir) {
        let rec = crate::reader::read_file(&path)?;
        for e in episodes(&rec.topics) {
            known.insert(e.header.episode, e);
        }
        if let Some(w) = rec.warning() {
            warnings.push(w);
        }
        for m in &rec.topics.measurements {
            if let Some(p) = previous
                && m.header.pub_seq > p.header.pub_seq + 1
            {
                let same = p.header.episode == m.header.episode;
                gaps.push(Gap {
                    episode: m.header.episode,
                    from_seq: if same { p.header.seq + 1 } else { 0 },
                    to_seq: m.header.seq.saturating_sub(1),
                    samples: m.header.pub_seq - p.header.pub_seq - 1,
                });
            }
            // A jump backwards is a new sensor process (its count starts again): no gap.
            previous = Some(*m);
        }
        let key = |m: &MeasurementSample| (m.header.episode, m.header.seq);
        segments.push(SegmentCoverage {
            file: path
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
            messages: rec.message_count(),
            truncated: rec.end != crate::End::Complete,
            first: rec.topics.measurements.first().map(key),
            last: rec.topics.measurements.last().map(key),
            lost: rec
                .recorder_stats()
                .and_then(|m| m.get("lost.total"))
                .and_then(|v| v.parse().ok()),
        });
    }
    // The end: a lockstep episode runs all its samples (a relay may stop early), so the last
    // recorded episode, and every episode after it, lost what its recorded measurements do not
    // reach — a recorder that died near the end, whose successor came too late to record it.
    // (Earlier episodes' losses show as jumps of `pub_seq` above.) Episode ids grow within a
    // run (one orchestrator).
    if let Some(p) = previous {
        for e in known.range(p.header.episode..).map(|(_, e)| e) {
            if e.clock == frsba_wire::CLOCK_REALTIME || e.kind == EpisodeKind::Relay as u8 {
                continue;
            }
            let from = if e.header.episode == p.header.episode {
                p.header.seq + 1
            } else {
                0
            };
            if from < e.n_samples {
                gaps.push(Gap {
                    episode: e.header.episode,
                    from_seq: from,
                    to_seq: e.n_samples - 1,
                    samples: e.n_samples - from,
                });
            }
        }
    }
    Ok(Coverage {
        segments,
        gaps,
        warnings,
    })
}
