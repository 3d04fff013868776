//! The recorder service: subscribes to every topic, writes every sample it gets into the run's
//! current segment, and counts what it did not get.
//!
//! Every topic is every data topic ([`topic::ALL`]) and the processes' log ([`topic::LOG`]:
//! their warnings and errors, written as ROS 2 `rcl_interfaces/msg/Log` on channel
//! `frsba/log`). The log is counted like the data: each process's log publisher numbers its
//! lines (`pub_seq`), so a line a full queue lost shows as a gap of `frsba/log`.
//!
//! It is a sink: no doorbell, nobody waits on it for a wake-up; it polls its inboxes every
//! [`POLL`] and drains them. Whether it can lose samples is the publishers' decision
//! ([`frsba_wire::Delivery`]): in lockstep they wait for a full queue, so nothing is lost and the
//! chain slows to the recorder's pace if it must; in real time they never wait, and a full queue
//! loses the sample, which [`Gaps`] counts from the jump in the publisher's `pub_seq`.
//!
//! A recorder that is killed leaves its segment truncated (every flushed chunk readable); a new
//! one starts the next segment ([`frsba_record::writer::next_segment`]) with the publishers' history
//! ([`frsba_wire::bus::HISTORY`]): what its predecessor received but had not flushed, and what
//! was published while no recorder ran, unless that was more than the history holds. The
//! repeats of samples the predecessor had written are dropped by the reader.
#![cfg_attr(test, allow(clippy::unwrap_used))]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use frsba_wire::fault::Injector;
use frsba_wire::loss::LossCounter;
use frsba_wire::{
    Bus, CoilSample, CommandSample, EpisodeSample, FitSample, Inbox, LogSample, MeasurementSample,
    RawSample, TruthSample, topic,
};
use iceoryx2::service::Service;

use frsba_record::RecordError;
use frsba_record::codec::Recordable;
use frsba_record::writer::{
    FLUSH_EVERY, FLUSH_MESSAGES, SegmentInfo, SegmentWriter, next_segment, segment_name,
};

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

    /// Received and lost per topic so far: where a segment starts counting.
    pub fn mark(&self) -> GapMark {
        GapMark(
            self.counters
                .iter()
                .map(|(t, c)| (t.clone(), (c.count().received, c.count().lost)))
                .collect(),
        )
    }

    /// As metadata, counted since `since` (the segment's start): `received.<topic>`,
    /// `lost.<topic>`, `lost.total`; `publishers.<topic>` counts every publisher this recorder
    /// saw.
    pub fn to_metadata(&self, since: &GapMark) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        let mut total = 0;
        for (t, c) in &self.counters {
            let n = c.count();
            let (r0, l0) = since.0.get(t).copied().unwrap_or((0, 0));
            m.insert(format!("received.{t}"), (n.received - r0).to_string());
            m.insert(format!("lost.{t}"), (n.lost - l0).to_string());
            m.insert(format!("publishers.{t}"), n.publishers.to_string());
            total += n.lost - l0;
        }
        m.insert("lost.total".into(), total.to_string());
        m
    }
}

/// [`Gaps::mark`]: the counts at a segment's start.
#[derive(Debug, Clone, Default)]
pub struct GapMark(BTreeMap<String, (u64, u64)>);

/// Where and what to record.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// The run directory; segments are `recording.mcap`, `recording.1.mcap`, …
    pub out_dir: PathBuf,
    /// Configuration files to attach: (name, path).
    pub attach: Vec<(String, PathBuf)>,
    /// Fault injection (`--fault`, docs/faults.md).
    pub fault: frsba_wire::fault::Injector,
}

struct Inboxes<S: Service> {
    episodes: Inbox<S, EpisodeSample>,
    raw: Inbox<S, RawSample>,
    truth: Inbox<S, TruthSample>,
    measurements: Inbox<S, MeasurementSample>,
    commands: Inbox<S, CommandSample>,
    coils: Inbox<S, CoilSample>,
    fits: Inbox<S, FitSample>,
    logs: Inbox<S, LogSample>,
}

/// Write at most `budget` samples of `inbox` (fewer if it empties).
fn drain<S: Service, T: Recordable>(
    inbox: &Inbox<S, T>,
    name: &str,
    writer: &mut SegmentWriter,
    gaps: &mut Gaps,
    budget: usize,
    mut each: impl FnMut(&T),
) -> Result<usize, RecordError> {
    let mut n = 0;
    while n < budget {
        let Some((origin, sample)) = inbox.receive_with_origin()? else {
            break;
        };
        each(&sample);
        gaps.observe(name, origin, sample.header().pub_seq);
        writer.write(name, &sample, frsba_wire::monotonic_ns())?;
        n += 1;
    }
    Ok(n)
}

impl<S: Service> Inboxes<S> {
    /// Sink subscriptions: a restarted recorder gets what was published before it connected
    /// (the publishers' history, [`frsba_wire::bus::HISTORY`]).
    fn new(bus: &Bus<S>) -> Result<Self, RecordError> {
        Ok(Self {
            episodes: bus.sink_inbox(topic::EPISODE)?,
            raw: bus.sink_inbox(topic::RAW)?,
            truth: bus.sink_inbox(topic::TRUTH)?,
            measurements: bus.sink_inbox(topic::MEASUREMENT)?,
            commands: bus.sink_inbox(topic::COMMAND)?,
            coils: bus.sink_inbox(topic::COILS)?,
            fits: bus.sink_inbox(topic::FIT)?,
            logs: bus.sink_inbox(topic::LOG)?,
        })
    }

    /// Write at most `budget` samples, inbox by inbox in chain order; returns how many.
    fn drain(
        &self,
        w: &mut SegmentWriter,
        gaps: &mut Gaps,
        faults: &mut Injector,
        budget: usize,
    ) -> Result<usize, RecordError> {
        let mut n = drain(&self.episodes, topic::EPISODE, w, gaps, budget, |e| {
            faults.note_episode(e)
        })?;
        n += drain(&self.raw, topic::RAW, w, gaps, budget - n, |_| {})?;
        n += drain(&self.truth, topic::TRUTH, w, gaps, budget - n, |_| {})?;
        n += drain(
            &self.measurements,
            topic::MEASUREMENT,
            w,
            gaps,
            budget - n,
            |m| faults.at_measurement("recorder", m.header.episode, m.header.seq),
        )?;
        n += drain(&self.commands, topic::COMMAND, w, gaps, budget - n, |_| {})?;
        n += drain(&self.coils, topic::COILS, w, gaps, budget - n, |_| {})?;
        n += drain(&self.fits, topic::FIT, w, gaps, budget - n, |_| {})?;
        n += drain(&self.logs, topic::LOG, w, gaps, budget - n, |_| {})?;
        Ok(n)
    }
}

/// What a finished recorder wrote.
#[derive(Debug, Clone)]
pub struct RecorderReport {
    /// The segments it wrote, in order (more than one when a segment filled up).
    pub paths: Vec<PathBuf>,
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

/// The open segment and where its counts start.
struct Open {
    writer: SegmentWriter,
    since: GapMark,
}

/// Start the next segment of `dir` (the first index not taken), flushed at once so that even
/// an empty one reads.
fn open_segment(dir: &Path, info: &mut SegmentInfo, gaps: &Gaps) -> Result<Open, RecordError> {
    info.segment = next_segment(dir);
    let mut writer = SegmentWriter::create(&dir.join(segment_name(info.segment)), info)?;
    writer.flush()?;
    Ok(Open {
        writer,
        since: gaps.mark(),
    })
}

/// Record until SIGINT/SIGTERM; then drain, finish the segment and return what it holds.
/// `on_ready` runs once every subscription exists (the service prints its `ready` line).
///
/// At most [`FLUSH_MESSAGES`] messages, or [`FLUSH_EVERY`] of them, wait in memory; a full
/// segment ([`SegmentWriter::is_full`]) is finished and the next one started.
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
    let mut info = SegmentInfo {
        segment: 0,
        domain: bus.domain().to_string(),
        attachments: read_attachments(&options.attach)?,
    };
    let mut gaps = Gaps::default();
    // The file first, so the first read follows the subscriptions at once (a successor's
    // queues start with the history).
    let mut open = open_segment(dir, &mut info, &gaps)?;
    let inboxes = Inboxes::new(bus)?;
    // Subscribed: now what a dead predecessor left may go ([`Bus::for_sink`]).
    bus.remove_dead_nodes();
    let mut paths = Vec::new();
    let mut messages = 0;
    let mut faults = options.fault.clone();
    on_ready(open.writer.path());
    let mut last_flush = Instant::now();
    let mut unflushed = 0usize;
    loop {
        let n = inboxes.drain(
            &mut open.writer,
            &mut gaps,
            &mut faults,
            FLUSH_MESSAGES - unflushed,
        )?;
        unflushed += n;
        let due = last_flush.elapsed() >= FLUSH_EVERY;
        if due || unflushed >= FLUSH_MESSAGES {
            if unflushed > 0 {
                open.writer.flush()?;
                unflushed = 0;
            }
            last_flush = Instant::now();
            if open.writer.is_full() {
                let next = open_segment(dir, &mut info, &gaps)?;
                let full = std::mem::replace(&mut open, next);
                messages += full.writer.messages();
                paths.push(full.writer.finish(gaps.to_metadata(&full.since))?);
            }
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
    while inboxes.drain(&mut open.writer, &mut gaps, &mut faults, FLUSH_MESSAGES)? > 0 {}
    messages += open.writer.messages();
    paths.push(open.writer.finish(gaps.to_metadata(&open.since))?);
    Ok(RecorderReport {
        paths,
        messages,
        gaps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    type Local = iceoryx2::service::local::Service;

    /// The loop on iceoryx2's local transport: a process's warning and error on `frsba/log`,
    /// beside a measurement, are in the segment as `rcl_interfaces/msg/Log` and counted.
    #[test]
    fn log_lines_are_recorded_in_their_channel_and_counted() {
        let domain = frsba_wire::domain::OwnedDomain::new("recorder_log");
        let dir = std::env::temp_dir().join(format!("frsba-recorder-log-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let options = RecorderOptions {
            out_dir: dir.clone(),
            attach: Vec::new(),
            fault: Injector::default(),
        };
        let test_bus = Bus::<Local>::new(domain.name(), "test").unwrap();
        let logs = test_bus.outbox::<LogSample>(topic::LOG, &[]).unwrap();
        let measurements = test_bus
            .outbox::<MeasurementSample>(topic::MEASUREMENT, &[])
            .unwrap();
        let report = std::thread::scope(|scope| {
            let (ready_tx, ready) = std::sync::mpsc::channel();
            let recorder = scope.spawn(|| {
                let bus = Bus::<Local>::new(domain.name(), "recorder").unwrap();
                let stop = bus.stop_handle();
                record(&bus, &options, move |_| {
                    let _ = ready_tx.send(stop);
                })
            });
            let stop = ready.recv().unwrap();
            for (level, text) in [
                (frsba_wire::log_level::WARN, "chamber reading stale k=12"),
                (frsba_wire::log_level::ERROR, "valve driver gone"),
            ] {
                let mut line = LogSample {
                    header: frsba_wire::Header {
                        episode: 2,
                        stamp_ns: frsba_wire::monotonic_ns(),
                        ..frsba_wire::Header::default()
                    },
                    wall_ns: 1_760_000_000_000_000_000,
                    level,
                    ..LogSample::default()
                };
                line.set_name("sensor");
                line.set_msg(text);
                logs.send(line).unwrap();
            }
            measurements.send(MeasurementSample::default()).unwrap();
            std::thread::sleep(FLUSH_EVERY + POLL * 5);
            stop.stop();
            recorder.join().unwrap()
        })
        .unwrap();
        assert_eq!(report.gaps.received(topic::LOG), 2);
        assert_eq!(report.gaps.lost(topic::LOG), 0);
        assert_eq!(report.messages, 3);
        let rec = frsba_record::Recording::open(&dir).unwrap();
        let got: Vec<(u8, &str, &str)> = rec
            .topics
            .logs
            .iter()
            .map(|l| (l.level, l.name(), l.msg()))
            .collect();
        assert_eq!(
            got,
            [
                (30, "sensor", "chamber reading stale k=12"),
                (40, "sensor", "valve driver gone")
            ]
        );
        assert_eq!(rec.topics.logs[1].header.pub_seq, 1);
        assert_eq!(rec.topics.measurements.len(), 1);
        assert_eq!(rec.recorder_stats().unwrap()["received.frsba/log"], "2");
        let _ = std::fs::remove_dir_all(&dir);
    }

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
        let m = g.to_metadata(&GapMark::default());
        assert_eq!(m["lost.a"], "3");
        assert_eq!(m["received.a"], "8");
        assert_eq!(m["publishers.a"], "2");
        assert_eq!(m["lost.total"], "3");
        // A new segment counts from its start; the publishers' counts go on.
        let mark = g.mark();
        for s in [17, 19] {
            g.observe("a", 1, s);
        }
        let m = g.to_metadata(&mark);
        assert_eq!(m["received.a"], "2");
        assert_eq!(m["lost.a"], "1");
        assert_eq!(m["lost.b"], "0");
        assert_eq!(m["lost.total"], "1");
    }
}
