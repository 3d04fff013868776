//! The viewer's loop: subscribe to every topic, poll, map, send; stop on SIGINT/SIGTERM after
//! draining what is left, finish the recording and report what was received and lost.
//!
//! The viewer is a sink: it owns no doorbell and no publisher rings it, so nothing on the
//! control path ever waits to notify it. It polls every [`POLL_EVERY`]; a poll that finds an
//! inbox more than a quarter full polls again at once instead of sleeping. Whether a full queue
//! makes a publisher wait is the publisher's decision (`frsba_wire::Delivery`): lockstep waits,
//! so the viewer gets every sample; real time drops the new sample, and the viewer counts it
//! from the jump in `pub_seq`.
//!
//! Besides the data topics it reads the processes' log (`frsba/log`, their warnings and
//! errors), polled last, so a line comes after the samples published before it.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use frsba_wire::fault::Injector;
use frsba_wire::{
    Bus, BusError, CoilSample, CommandSample, EpisodeSample, FitSample, Inbox, LogSample,
    MeasurementSample, RawSample, TruthSample,
};
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::Service;

use crate::mapping::{Incoming, Mapper, Topic, TopicStats};
use crate::sink::{Outputs, RerunSink, SinkError};

/// Sleep between polls when nothing is piling up.
pub const POLL_EVERY: Duration = Duration::from_millis(10);
/// Send what was gathered at least this often (a live viewer stays current)…
pub const FLUSH_EVERY: Duration = Duration::from_millis(200);
/// …or once this many rows wait (bounded memory, chunks of a good size).
pub const FLUSH_ROWS: usize = 200_000;
/// A poll that took this many samples from one inbox polls again without sleeping.
const BUSY: usize = frsba_wire::bus::SUBSCRIBER_BUFFER / 4;

#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Sink(#[from] SinkError),
    #[error("stats file {}: cannot encode the statistics", path.display())]
    StatsJson {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("stats file {}: cannot write it", path.display())]
    Stats {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// What the viewer is asked to do.
#[derive(Debug, Clone)]
pub struct ViewerConfig {
    pub outputs: Outputs,
    /// Recording name shown in the viewer.
    pub recording_name: String,
    /// Where to write the stats JSON at exit.
    pub stats: Option<PathBuf>,
}

/// What the viewer did (printed at exit, written to `--stats`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct ViewerStats {
    /// Per topic: received, lost (pub_seq jumps), before_first, publishers, backwards, ignored.
    pub topics: std::collections::BTreeMap<&'static str, TopicStats>,
    /// Rows logged per entity path.
    pub entities: std::collections::BTreeMap<String, u64>,
    pub subtrees: Vec<crate::mapping::Subtree>,
    pub samples: u64,
    pub rows: u64,
    /// Wall time from ready to the end of the recording, s.
    pub wall_s: f64,
    /// Time spent taking samples, mapping and handing them to Rerun (the rest is sleeping;
    /// Rerun encodes and writes in its own threads), s.
    pub busy_s: f64,
    /// Finishing the recording at exit (last layout, file end, live viewer flush), s.
    pub close_s: f64,
    /// samples / busy_s: what the viewer can keep up with.
    pub samples_per_busy_s: f64,
    pub rows_per_busy_s: f64,
    /// The output file's size, when saving.
    pub rrd_bytes: Option<u64>,
}

/// One topic's subscriber, whatever its sample type.
trait Poll {
    /// Move every waiting sample into `mapper`; returns how many.
    fn poll(&self, mapper: &mut Mapper, faults: &mut Injector) -> Result<usize, BusError>;
}

struct Typed<S: Service, T: core::fmt::Debug + Copy + ZeroCopySend + 'static> {
    inbox: Inbox<S, T>,
    wrap: fn(T) -> Incoming,
}

impl<S: Service, T: core::fmt::Debug + Copy + ZeroCopySend + 'static> Poll for Typed<S, T> {
    fn poll(&self, mapper: &mut Mapper, faults: &mut Injector) -> Result<usize, BusError> {
        let mut n = 0;
        while let Some((publisher, sample)) = self.inbox.receive_with_origin()? {
            let msg = (self.wrap)(sample);
            match &msg {
                Incoming::Episode(e) => faults.note_episode(e),
                Incoming::Measurement(m) => {
                    faults.at_measurement("viewer", m.header.episode, m.header.seq);
                }
                _ => {}
            }
            mapper.push(publisher, msg);
            n += 1;
        }
        Ok(n)
    }
}

/// The log topic's subscriber.
struct Log<S: Service> {
    inbox: Inbox<S, LogSample>,
}

impl<S: Service> Poll for Log<S> {
    fn poll(&self, mapper: &mut Mapper, _: &mut Injector) -> Result<usize, BusError> {
        let mut n = 0;
        while let Some((publisher, line)) = self.inbox.receive_with_origin()? {
            mapper.push_log(publisher, &line);
            n += 1;
        }
        Ok(n)
    }
}

fn subscribe<S: Service + 'static, T: core::fmt::Debug + Copy + ZeroCopySend + 'static>(
    bus: &Bus<S>,
    topic: Topic,
    wrap: fn(T) -> Incoming,
) -> Result<Box<dyn Poll>, BusError> {
    Ok(Box::new(Typed {
        inbox: bus.sink_inbox::<T>(topic.name())?,
        wrap,
    }))
}

/// The inboxes of every topic, in `frsba_wire::topic::ALL` order (the episode first, so a poll
/// learns an episode before the data that follows it), then the log (last: a line is read after
/// the measurements published before it, which place it in its episode).
fn subscribe_all<S: Service + 'static>(bus: &Bus<S>) -> Result<Vec<Box<dyn Poll>>, BusError> {
    let mut inboxes = Topic::ALL
        .iter()
        .map(|&t| match t {
            Topic::Episode => subscribe::<S, EpisodeSample>(bus, t, Incoming::Episode),
            Topic::Raw => subscribe::<S, RawSample>(bus, t, Incoming::Raw),
            Topic::Truth => subscribe::<S, TruthSample>(bus, t, Incoming::Truth),
            Topic::Measurement => subscribe::<S, MeasurementSample>(bus, t, Incoming::Measurement),
            Topic::Command => subscribe::<S, CommandSample>(bus, t, Incoming::Command),
            Topic::Coils => subscribe::<S, CoilSample>(bus, t, Incoming::Coils),
            Topic::Fit => subscribe::<S, FitSample>(bus, t, Incoming::Fit),
        })
        .collect::<Result<Vec<_>, _>>()?;
    inboxes.push(Box::new(Log {
        inbox: bus.sink_inbox::<LogSample>(frsba_wire::topic::LOG)?,
    }));
    debug_assert!(
        Topic::ALL
            .iter()
            .zip(frsba_wire::topic::ALL)
            .all(|(t, name)| t.name() == name)
    );
    Ok(inboxes)
}

/// Poll every inbox once; returns (samples, whether one inbox was busy).
fn poll_all(
    inboxes: &[Box<dyn Poll>],
    mapper: &mut Mapper,
    faults: &mut Injector,
) -> Result<(usize, bool), BusError> {
    let mut total = 0;
    let mut busy = false;
    for inbox in inboxes {
        let n = inbox.poll(mapper, faults)?;
        busy |= n >= BUSY;
        total += n;
    }
    Ok((total, busy))
}

/// Run the viewer until SIGINT/SIGTERM. Prints `ready` on stdout once subscribed.
pub fn run<S: Service + 'static>(
    bus: &Bus<S>,
    config: &ViewerConfig,
    mut faults: Injector,
) -> Result<ViewerStats, ViewerError> {
    let inboxes = subscribe_all(bus)?;
    // Subscribed: now what a dead predecessor left may go (`Bus::for_sink`).
    bus.remove_dead_nodes();
    let mut sink = RerunSink::open(&config.outputs, &config.recording_name)?;
    frsba_wire::say_stdout!("ready");
    tracing::info!(
        "subscribed to {} topics in domain `{}`, recording to {}",
        inboxes.len(),
        bus.domain(),
        config.outputs.describe()
    );
    let started = Instant::now();
    let mut busy_time = Duration::ZERO;
    let mut mapper = Mapper::new();
    let mut samples = 0u64;
    let mut last_flush = Instant::now();
    loop {
        let stop = bus.termination_requested();
        let t0 = Instant::now();
        let (n, busy) = poll_all(&inboxes, &mut mapper, &mut faults)?;
        samples += n as u64;
        let flush = mapper.buffered_rows() >= FLUSH_ROWS
            || (last_flush.elapsed() >= FLUSH_EVERY && mapper.buffered_rows() > 0);
        if flush {
            sink.write(mapper.drain())?;
            last_flush = Instant::now();
        }
        if n > 0 || flush {
            busy_time += t0.elapsed();
        }
        if stop {
            break;
        }
        if !busy {
            std::thread::sleep(POLL_EVERY);
        }
    }
    // Drain what is left (publishers may still be finishing a burst), then end the recording.
    let t0 = Instant::now();
    loop {
        let (n, _) = poll_all(&inboxes, &mut mapper, &mut faults)?;
        samples += n as u64;
        if n == 0 {
            break;
        }
    }
    sink.write(mapper.finish())?;
    let rows = sink.rows_sent();
    busy_time += t0.elapsed();
    let t_close = Instant::now();
    match sink.close(&mapper.summary_markdown()) {
        // The file is complete: a live viewer that went away is worth a warning, not a failure.
        Err(e @ SinkError::Flush(_)) if config.outputs.save.is_some() => {
            tracing::warn!("{e}; the .rrd file is complete");
        }
        other => other?,
    }
    let close_s = t_close.elapsed().as_secs_f64();
    let busy_s = busy_time.as_secs_f64();
    let rate = |x: u64| if busy_s > 0.0 { x as f64 / busy_s } else { 0.0 };
    let stats = ViewerStats {
        topics: mapper.topic_stats(),
        entities: mapper.entity_rows(),
        subtrees: mapper.subtrees().to_vec(),
        samples,
        rows,
        wall_s: started.elapsed().as_secs_f64(),
        busy_s,
        close_s,
        samples_per_busy_s: rate(samples),
        rows_per_busy_s: rate(rows),
        rrd_bytes: config
            .outputs
            .save
            .as_ref()
            .and_then(|p| std::fs::metadata(p).ok())
            .map(|m| m.len()),
    };
    report(&stats);
    if let Some(path) = &config.stats {
        let json =
            serde_json::to_string_pretty(&stats).map_err(|source| ViewerError::StatsJson {
                path: path.clone(),
                source,
            })?;
        frsba_config::private::write(path, json + "\n").map_err(|source| ViewerError::Stats {
            path: path.clone(),
            source,
        })?;
    }
    Ok(stats)
}

/// The exit report (stderr, through tracing).
fn report(stats: &ViewerStats) {
    for (topic, t) in &stats.topics {
        tracing::info!(
            "{topic:<12} received {:>9}  lost {:>6}  (before first {}, publishers {}, ignored {})",
            t.count.received,
            t.count.lost,
            t.count.before_first,
            t.count.publishers,
            t.ignored
        );
    }
    tracing::info!(
        "{} samples → {} rows in {} subtrees; busy {:.3} s of {:.3} s, closing {:.3} s ({:.0} samples/s, {:.0} rows/s while busy){}",
        stats.samples,
        stats.rows,
        stats.subtrees.len(),
        stats.busy_s,
        stats.wall_s,
        stats.close_s,
        stats.samples_per_busy_s,
        stats.rows_per_busy_s,
        stats
            .rrd_bytes
            .map(|b| format!("; .rrd {b} bytes"))
            .unwrap_or_default()
    );
}
