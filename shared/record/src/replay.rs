//! What a recording holds, in the run's terms: its episodes, an episode's samples by sequence
//! number, the configuration files it carries, and what the segments of a run directory cover
//! (the gaps a restarted recorder leaves). Rebuilding runs from a recording (reports,
//! identification) lives with the study, in `frsba-replay`.

use std::collections::BTreeMap;
use std::path::Path;

use frsba_wire::{CommandSample, EpisodeKind, EpisodeSample, MeasurementSample, TruthSample};

use crate::RecordError;
use crate::reader::Topics;

/// The episodes of a recording that ran something (not Idle), once each, in order.
pub fn episodes(topics: &Topics) -> Vec<EpisodeSample> {
    let mut seen = std::collections::BTreeSet::new();
    topics
        .episodes
        .iter()
        .filter(|e| !e.is(EpisodeKind::Idle) && e.n_samples > 0)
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

/// The configuration files the recorder attached (by name). A recording made before the
/// sensors' data sheet had its file lacks `sensors.toml`, and replaying it says so.
pub const CONFIG_FILES: [&str; 6] = [
    "plant.toml",
    "sensors.toml",
    "control.toml",
    "ident.toml",
    "trajectories.toml",
    "study.toml",
];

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
            if e.is_realtime() || e.is(EpisodeKind::Relay) {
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
