//! The recorder service: subscribes to every topic, writes every sample it gets into the run's
//! current segment, and counts what it did not get.
//!
//! It is a sink: no doorbell, nobody waits on it for a wake-up; it polls its inboxes every
//! [`POLL`] and drains them. Whether it can lose samples is the publishers' decision
//! ([`frsba_wire::Delivery`]): in lockstep they wait for a full queue, so nothing is lost and the
//! chain slows to the recorder's pace if it must; in real time they never wait, and a full queue
//! loses the sample, which [`Gaps`] counts from the jump in the publisher's `pub_seq`.
//!
//! A recorder that is killed leaves its segment truncated (every flushed chunk readable); a new
//! one starts the next segment ([`crate::writer::next_segment`]), and learns the episode in
//! progress from the episode topic's history.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use frsba_pipeline::fault::Injector;
use frsba_wire::loss::LossCounter;
use frsba_wire::{
    Bus, CoilSample, CommandSample, EpisodeSample, FitSample, Inbox, MeasurementSample, RawSample,
    TruthSample, WireSample, topic,
};
use iceoryx2::service::Service;

use crate::RecordError;
use crate::writer::{FLUSH_EVERY, SegmentInfo, SegmentWriter, next_segment, segment_name};

/// How long the recorder sleeps when every inbox is empty.
pub const POLL: Duration = Duration::from_millis(10);

/// Samples received and lost per topic, from the publishers' running counts
/// ([`frsba_wire::loss::LossCounter`] per topic, as the viewer counts).
#[derive(Debug, Clone, Default)]
pub struct Gaps {
    counters: BTreeMap<String, LossCounter>,
}

impl Gaps {
    /// Count one sample of `topic` from publisher `origin` with running count `pub_seq`. The
    /// first sample of a publisher starts its count (a subscriber that joins late has not lost
    /// what came before it joined).
    pub fn observe(&mut self, topic: &str, origin: u128, pub_seq: u64) {
        if let Some(c) = self.counters.get_mut(topic) {
            c.observe(origin, pub_seq);
        } else {
            let mut c = LossCounter::default();
            c.observe(origin, pub_seq);
            self.counters.insert(topic.to_string(), c);
        }
    }

    pub fn received(&self, topic: &str) -> u64 {
        self.counters.get(topic).map_or(0, |c| c.count().received)
    }

    pub fn lost(&self, topic: &str) -> u64 {
        self.counters.get(topic).map_or(0, |c| c.count().lost)
    }

    pub fn total_lost(&self) -> u64 {
        self.counters.values().map(|c| c.count().lost).sum()
    }

    /// As metadata: `received.<topic>`, `lost.<topic>`, `publishers.<topic>`.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        for (t, c) in &self.counters {
            let n = c.count();
            m.insert(format!("received.{t}"), n.received.to_string());
            m.insert(format!("lost.{t}"), n.lost.to_string());
            m.insert(format!("publishers.{t}"), n.publishers.to_string());
        }
        m.insert("lost.total".into(), self.total_lost().to_string());
        m
    }
}

/// Where and what to record.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// The run directory; segments are `recording.mcap`, `recording.1.mcap`, …
    pub out_dir: PathBuf,
    /// Configuration files to attach: (name, path).
    pub attach: Vec<(String, PathBuf)>,
    /// Fault injection (`--fault`, docs/faults.md).
    pub fault: frsba_pipeline::fault::Injector,
}

struct Inboxes<S: Service> {
    episodes: Inbox<S, EpisodeSample>,
    raw: Inbox<S, RawSample>,
    truth: Inbox<S, TruthSample>,
    measurements: Inbox<S, MeasurementSample>,
    commands: Inbox<S, CommandSample>,
    coils: Inbox<S, CoilSample>,
    fits: Inbox<S, FitSample>,
}

fn drain<S: Service, T: WireSample>(
    inbox: &Inbox<S, T>,
    name: &str,
    writer: &mut SegmentWriter,
    gaps: &mut Gaps,
    mut each: impl FnMut(&T),
) -> Result<usize, RecordError> {
    let mut n = 0;
    while let Some((origin, sample)) = inbox.receive_with_origin()? {
        each(&sample);
        gaps.observe(name, origin, sample.header().pub_seq);
        writer.write(name, &sample, frsba_wire::monotonic_ns())?;
        n += 1;
    }
    Ok(n)
}

impl<S: Service> Inboxes<S> {
    fn new(bus: &Bus<S>) -> Result<Self, RecordError> {
        Ok(Self {
            episodes: bus.inbox(topic::EPISODE)?,
            raw: bus.inbox(topic::RAW)?,
            truth: bus.inbox(topic::TRUTH)?,
            measurements: bus.inbox(topic::MEASUREMENT)?,
            commands: bus.inbox(topic::COMMAND)?,
            coils: bus.inbox(topic::COILS)?,
            fits: bus.inbox(topic::FIT)?,
        })
    }

    /// Drain every inbox in chain order; returns the samples written.
    fn drain(
        &self,
        w: &mut SegmentWriter,
        gaps: &mut Gaps,
        faults: &mut Injector,
    ) -> Result<usize, RecordError> {
        Ok(drain(&self.episodes, topic::EPISODE, w, gaps, |e| {
            faults.note_episode(e)
        })? + drain(&self.raw, topic::RAW, w, gaps, |_| {})?
            + drain(&self.truth, topic::TRUTH, w, gaps, |_| {})?
            + drain(&self.measurements, topic::MEASUREMENT, w, gaps, |m| {
                faults.at_measurement("recorder", m.header.episode, m.header.seq)
            })?
            + drain(&self.commands, topic::COMMAND, w, gaps, |_| {})?
            + drain(&self.coils, topic::COILS, w, gaps, |_| {})?
            + drain(&self.fits, topic::FIT, w, gaps, |_| {})?)
    }
}

/// What a finished recorder wrote.
#[derive(Debug, Clone)]
pub struct RecorderReport {
    pub path: PathBuf,
    pub messages: u64,
    pub gaps: Gaps,
}

fn read_attachments(list: &[(String, PathBuf)]) -> Result<Vec<(String, Vec<u8>)>, RecordError> {
    list.iter()
        .map(|(name, path)| {
            std::fs::read(path)
                .map(|data| (name.clone(), data))
                .map_err(|error| RecordError::Io {
                    path: path.clone(),
                    error,
                })
        })
        .collect()
}

/// Record until SIGINT/SIGTERM; then drain, finish the segment and return what it holds.
/// `on_ready` runs once every subscription exists (the service prints its `ready` line).
pub fn record<S: Service>(
    bus: &Bus<S>,
    options: &RecorderOptions,
    on_ready: impl FnOnce(&Path),
) -> Result<RecorderReport, RecordError> {
    let dir = &options.out_dir;
    frsba_config::private::create_dir_all(dir).map_err(|error| RecordError::Io {
        path: dir.clone(),
        error,
    })?;
    let segment = next_segment(dir);
    let path = dir.join(segment_name(segment));
    let info = SegmentInfo {
        segment,
        domain: bus.domain().to_string(),
        attachments: read_attachments(&options.attach)?,
    };
    let inboxes = Inboxes::new(bus)?;
    let mut writer = SegmentWriter::create(&path, &info)?;
    writer.flush()?;
    let mut gaps = Gaps::default();
    let mut faults = options.fault.clone();
    on_ready(&path);
    let mut last_flush = Instant::now();
    let mut unflushed = 0usize;
    loop {
        let n = inboxes.drain(&mut writer, &mut gaps, &mut faults)?;
        unflushed += n;
        let due = last_flush.elapsed() >= FLUSH_EVERY;
        if due {
            if unflushed > 0 {
                writer.flush()?;
                unflushed = 0;
            }
            last_flush = Instant::now();
        }
        // Asking costs a syscall: when idle, or once per flush period when busy.
        if (n == 0 || due) && bus.termination_requested() {
            break;
        }
        if n == 0 {
            std::thread::sleep(POLL);
        }
    }
    // What arrived before the stop request is written too.
    inboxes.drain(&mut writer, &mut gaps, &mut faults)?;
    let messages = writer.messages();
    let path = writer.finish(gaps.to_metadata())?;
    Ok(RecorderReport {
        path,
        messages,
        gaps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_jumps_per_publisher_and_not_a_late_start() {
        let mut g = Gaps::default();
        // Joined late: the first sample seen is pub_seq 10.
        for s in [10, 11, 12, 15, 16] {
            g.observe("a", 1, s);
        }
        // A second publisher (a restarted controller) starts from 0.
        for s in [0, 1, 3] {
            g.observe("a", 2, s);
        }
        g.observe("b", 1, 0);
        assert_eq!(g.received("a"), 8);
        assert_eq!(g.lost("a"), 2 + 1);
        assert_eq!(g.lost("b"), 0);
        assert_eq!(g.total_lost(), 3);
        let m = g.to_metadata();
        assert_eq!(m["lost.a"], "3");
        assert_eq!(m["received.a"], "8");
        assert_eq!(m["publishers.a"], "2");
        assert_eq!(m["lost.total"], "3");
    }
}
