//! Reading a recording back — also one cut short by a crash, or damaged on disk.
//!
//! A complete MCAP file ends with its summary, footer and magic. A segment whose recorder was
//! killed ends somewhere inside a record. The reader first walks the top-level record framing
//! (opcode, 64-bit length) to find where the last complete record ends, then decodes every
//! record up to there: every complete chunk yields all its messages, the cut one yields none,
//! and [`Recording::end`] says where the file ends.
//!
//! A damaged file (flipped bits, a block of zeros) must not take the tools down, and must not
//! cost more than the damaged part. Every length in it is untrusted: the `mcap` crate allocates
//! what a length field claims, so each record is checked against the bytes it really holds
//! before the crate parses it (module `frame`), and a chunk is decompressed with a record
//! length limit no larger than its checked uncompressed size. A record that fails is skipped
//! and noted in [`Recording::damage`] with its byte offset; a chunk is read whole or skipped
//! whole (its CRC is checked); where the framing itself breaks, the walk goes on at the next
//! record that checks out. [`Recording::warning`] says all of it, naming the file.

mod frame;

use std::collections::BTreeMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use frsba_wire::{
    CoilSample, CommandSample, EpisodeSample, FitSample, LogSample, MeasurementSample, RawSample,
    TruthSample, topic,
};
use mcap::records::{MessageHeader, Record, op};
use mcap::sans_io::LinearReadEvent;

use frame::RECORD_HEAD_BYTES;
pub use frame::{MAX_CHUNK_UNCOMPRESSED_BYTES, ZSTD_MAX_RATIO};

use crate::RecordError;
use crate::writer::{RUN_METADATA, STATS_METADATA};

/// How the file ends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum End {
    /// Data section, summary and footer are all there.
    Complete,
    /// The file stops early: `complete_bytes` of `file_bytes` hold complete records.
    Truncated {
        file_bytes: u64,
        complete_bytes: u64,
        /// What is missing, in words.
        reason: String,
    },
}

/// The messages of one topic, in file order.
#[derive(Debug, Clone, Default)]
pub struct Topics {
    pub episodes: Vec<EpisodeSample>,
    pub raw: Vec<RawSample>,
    pub truth: Vec<TruthSample>,
    pub measurements: Vec<MeasurementSample>,
    pub commands: Vec<CommandSample>,
    pub coils: Vec<CoilSample>,
    pub fits: Vec<FitSample>,
    /// The processes' warnings and errors (channel [`topic::LOG`], `rcl_interfaces/msg/Log`),
    /// in file order. What that message carries: `wall_ns`, `level`, `name`, `msg`; the header
    /// holds `stamp_ns` and `pub_seq` from the MCAP message (publish time, sequence); its
    /// `episode` and `seq` are 0 (not recorded: [`crate::codec::encode_log_into`]).
    pub logs: Vec<LogSample>,
}

impl Topics {
    /// Messages of `name` (a data topic or [`topic::LOG`]).
    pub fn count(&self, name: &str) -> usize {
        match name {
            topic::EPISODE => self.episodes.len(),
            topic::RAW => self.raw.len(),
            topic::TRUTH => self.truth.len(),
            topic::MEASUREMENT => self.measurements.len(),
            topic::COMMAND => self.commands.len(),
            topic::COILS => self.coils.len(),
            topic::FIT => self.fits.len(),
            topic::LOG => self.logs.len(),
            _ => 0,
        }
    }

    /// Append the next chunk's samples of the same file (one recorder writes each publication
    /// once).
    fn extend(&mut self, other: Topics) {
        self.episodes.extend(other.episodes);
        self.raw.extend(other.raw);
        self.truth.extend(other.truth);
        self.measurements.extend(other.measurements);
        self.commands.extend(other.commands);
        self.coils.extend(other.coils);
        self.fits.extend(other.fits);
        self.logs.extend(other.logs);
    }

    /// Append the next segment's samples, without the ones this already holds: a restarted
    /// recorder begins with the publishers' history ([`frsba_wire::bus::HISTORY`]), which
    /// repeats what its predecessor had already written.
    fn append(&mut self, other: Topics) {
        extend_new(&mut self.episodes, other.episodes);
        extend_new(&mut self.raw, other.raw);
        extend_new(&mut self.truth, other.truth);
        extend_new(&mut self.measurements, other.measurements);
        extend_new(&mut self.commands, other.commands);
        extend_new(&mut self.coils, other.coils);
        extend_new(&mut self.fits, other.fits);
        extend_new(&mut self.logs, other.logs);
    }
}

/// One publication: who sent it, when, and its place in its publisher's count and its episode.
fn publication(h: &frsba_wire::Header) -> (u32, u64, u64, u64, u64) {
    (h.source_id, h.stamp_ns, h.pub_seq, h.episode, h.seq)
}

/// `mine.extend(next)` without the publications `mine` already holds. A repeat can only be of
/// the last [`frsba_wire::bus::HISTORY`] samples a publisher sent before the new segment's
/// recorder connected, so only the tail of `mine` is compared (twice that, for a topic with a
/// second publisher, such as a restarted controller).
fn extend_new<T: frsba_wire::WireSample>(mine: &mut Vec<T>, next: Vec<T>) {
    let tail = mine.len().saturating_sub(2 * frsba_wire::bus::HISTORY);
    let held: std::collections::HashSet<_> = mine[tail..]
        .iter()
        .map(|s| publication(s.header()))
        .collect();
    mine.extend(
        next.into_iter()
            .filter(|s| !held.contains(&publication(s.header()))),
    );
}

/// One recording file, decoded.
#[derive(Debug, Clone)]
pub struct Recording {
    pub path: PathBuf,
    pub topics: Topics,
    /// Metadata records by name (`frsba.run`, and `frsba.recorder` once the recorder finished).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments by name (the run's configuration files).
    pub attachments: BTreeMap<String, Vec<u8>>,
    /// Complete chunks read.
    pub chunks: usize,
    pub end: End,
    /// The parts of the file that could not be read (the first [`MAX_DAMAGE_LISTED`]).
    pub damage: Vec<Damage>,
    /// Further damaged parts, counted but not listed.
    pub damage_omitted: usize,
}

/// A part of a recording that could not be read: where and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    pub file: PathBuf,
    /// Offset in the file of the record (or the stretch of bytes) that was skipped.
    pub offset: u64,
    pub message: String,
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} at byte {}: {}",
            self.file.display(),
            self.offset,
            self.message
        )
    }
}

impl Recording {
    /// The warning to print when the file is cut short or damaged (None when it read whole).
    pub fn warning(&self) -> Option<String> {
        let mut lines = Vec::new();
        if let End::Truncated {
            file_bytes,
            complete_bytes,
            reason,
        } = &self.end
        {
            lines.push(format!(
                "warning: {} is truncated ({reason}): read the {} complete chunks in its first {complete_bytes} of {file_bytes} bytes; {} messages; the data ends at {}",
                self.path.display(),
                self.chunks,
                self.message_count(),
                self.last_sample_text()
            ));
        }
        if !self.damage.is_empty() {
            let parts = self.damage.len() + self.damage_omitted;
            lines.push(format!(
                "warning: {} is damaged: {parts} unreadable part{} skipped; read {} chunks, {} messages; the data ends at {}",
                self.path.display(),
                if parts == 1 { "" } else { "s" },
                self.chunks,
                self.message_count(),
                self.last_sample_text()
            ));
            lines.extend(self.damage.iter().map(|d| format!("  {d}")));
            if self.damage_omitted > 0 {
                lines.push(format!("  … and {} more", self.damage_omitted));
            }
        }
        (!lines.is_empty()).then(|| lines.join("\n"))
    }

    /// Messages of every channel, the log's included.
    pub fn message_count(&self) -> usize {
        crate::schema::CHANNELS
            .iter()
            .map(|t| self.topics.count(t))
            .sum()
    }

    /// Where the data ends, in the run's own terms (episode, sample).
    fn last_sample_text(&self) -> String {
        match self.topics.measurements.last() {
            Some(m) => format!(
                "episode {} sample {} (t = {:.3} s)",
                m.header.episode, m.header.seq, m.time_s
            ),
            None => "its start (no measurement)".to_string(),
        }
    }

    /// The recorder's own counts (`frsba.recorder`), if it finished the segment.
    pub fn recorder_stats(&self) -> Option<&BTreeMap<String, String>> {
        self.metadata.get(STATS_METADATA)
    }

    /// Segment index from `frsba.run`.
    pub fn segment(&self) -> Option<usize> {
        self.metadata
            .get(RUN_METADATA)
            .and_then(|m| m.get("segment"))
            .and_then(|s| s.parse().ok())
    }

    /// Open `path`: a recording file, or a run directory (all its segments in order, merged).
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        if path.is_dir() {
            let segments = segments_in(path);
            let Some(first) = segments.first() else {
                return Err(RecordError::Read {
                    path: path.to_path_buf(),
                    message: "no recording.mcap in this directory".into(),
                });
            };
            let mut all = read_file(first)?;
            for p in &segments[1..] {
                let next = read_file(p)?;
                all.topics.append(next.topics);
                all.chunks += next.chunks;
                all.damage.extend(next.damage);
                all.damage_omitted += next.damage_omitted;
                if all.end == End::Complete {
                    all.end = next.end;
                }
            }
            all.path = path.to_path_buf();
            return Ok(all);
        }
        read_file(path)
    }
}

/// Whether `path` is a recording: a run directory, or a file that starts with MCAP's magic.
pub fn is_recording(path: &Path) -> bool {
    if path.is_dir() {
        return true;
    }
    let mut magic = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut magic))
        .is_ok_and(|()| magic == mcap::MAGIC)
}

/// The segment files of a run directory, in segment order.
pub fn segments_in(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut i = 0;
    // Segments are numbered without holes by the recorder; stop at the first missing one, but
    // look a little further in case one was deleted by hand.
    let mut misses = 0;
    while misses < 4 {
        let p = dir.join(crate::writer::segment_name(i));
        if p.is_file() {
            found.push(p);
            misses = 0;
        } else {
            misses += 1;
        }
        i += 1;
    }
    found
}

/// At most this many damaged parts are listed one by one; the rest are counted.
const MAX_DAMAGE_LISTED: usize = 20;

/// The damaged parts of a file found so far, capped at [`MAX_DAMAGE_LISTED`].
struct DamageLog<'a> {
    path: &'a Path,
    listed: Vec<Damage>,
    omitted: usize,
}

impl DamageLog<'_> {
    fn note(&mut self, offset: usize, message: String) {
        if self.listed.len() < MAX_DAMAGE_LISTED {
            self.listed.push(Damage {
                file: self.path.to_path_buf(),
                offset: offset as u64,
                message,
            });
        } else {
            self.omitted += 1;
        }
    }
}

/// The top-level records of a file, as far as their framing holds.
struct Walk {
    /// Opcode, offset of the record, and the range of its body.
    records: Vec<(u8, usize, Range<usize>)>,
    /// Where the walk stopped: the end of the footer, or the first record that could not be
    /// framed and after which nothing readable follows.
    complete: usize,
    data_end: bool,
    footer: bool,
}

/// Walk the top-level framing (opcode, 64-bit length) from after the magic. A record that
/// cannot be framed (a length past the end of the file) or does not hold what its kind holds
/// ([`frame::check`]: a length that grew but still fits would swallow the records after it)
/// ends the walk, unless a trustworthy record follows somewhere after it ([`frame::resync`]):
/// then the stretch in between is noted as damaged and the walk goes on there.
fn walk(buf: &[u8], damage: &mut DamageLog<'_>) -> Walk {
    let mut w = Walk {
        records: Vec::new(),
        complete: mcap::MAGIC.len(),
        data_end: false,
        footer: false,
    };
    let mut at = mcap::MAGIC.len();
    while at < buf.len() {
        let why = match frame::framed(buf, at) {
            Some((op, body)) => {
                let b = &buf[body.clone()];
                let shape = frame::check(op, b);
                // A chunk whose opcode byte was damaged is still a chunk (its data starts with
                // zstd's magic, and its CRC guards what is read from it).
                let op = if shape.is_err() && op != op::CHUNK && frame::is_zstd_chunk(b) {
                    damage.note(
                        at,
                        format!("a record with opcode 0x{op:02x} holds a chunk: the opcode is damaged, read as a chunk"),
                    );
                    op::CHUNK
                } else {
                    op
                };
                match shape {
                    Err(e) if op != op::CHUNK || frame::chunk_header(b).is_err() => {
                        format!("record 0x{op:02x} of {} bytes is not one: {e}", body.len())
                    }
                    _ => {
                        w.records.push((op, at, body.clone()));
                        at = body.end;
                        w.data_end |= op == op::DATA_END;
                        if op == op::FOOTER {
                            w.footer = true;
                            break;
                        }
                        continue;
                    }
                }
            }
            None if at + RECORD_HEAD_BYTES > buf.len() => "the record header is cut short".into(),
            None => {
                let mut len = [0u8; 8];
                len.copy_from_slice(&buf[at + 1..at + RECORD_HEAD_BYTES]);
                format!(
                    "record 0x{:02x} claims {} bytes, {} are left in the file",
                    buf[at],
                    u64::from_le_bytes(len),
                    buf.len() - at - RECORD_HEAD_BYTES
                )
            }
        };
        match frame::resync(buf, at + 1) {
            Some(next) => {
                damage.note(
                    at,
                    format!(
                        "{why}: skipped {} bytes to the next readable record at byte {next}",
                        next - at
                    ),
                );
                at = next;
            }
            None => break,
        }
    }
    w.complete = at;
    w
}

/// What a run of records adds to the recording; a chunk's is kept only when the whole chunk
/// reads (its CRC last), so a damaged chunk adds nothing half-read.
#[derive(Default)]
struct Batch {
    topics: Topics,
    channels: BTreeMap<u16, String>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    attachments: Vec<(String, Vec<u8>)>,
    /// Messages on a channel no readable record defines: (count, offset of the first).
    unknown_channel: BTreeMap<u16, (u64, usize)>,
    /// Messages that do not decode, per topic: (count, offset of the first, its error).
    undecodable: BTreeMap<String, (u64, usize, String)>,
}

/// Everything decoded so far, and what the file's summary says about channels.
struct Decoder<'a> {
    rec: Recording,
    damage: DamageLog<'a>,
    channels: BTreeMap<u16, String>,
    /// Channels from top-level channel records anywhere in the file (the summary repeats them),
    /// for messages whose own channel record was in a damaged chunk.
    fallback: BTreeMap<u16, String>,
    unknown_channel: BTreeMap<u16, (u64, usize)>,
    undecodable: BTreeMap<String, (u64, usize, String)>,
}

impl Decoder<'_> {
    fn topic_of(&self, batch: &Batch, id: u16) -> Option<String> {
        batch
            .channels
            .get(&id)
            .or_else(|| self.channels.get(&id))
            .or_else(|| self.fallback.get(&id))
            .cloned()
    }

    /// Decode one channel, message, metadata or attachment record into `batch` (others are
    /// skipped). `at` is the record's offset, for the messages.
    fn record(&self, batch: &mut Batch, op: u8, body: &[u8], at: usize) -> Result<(), String> {
        if !matches!(
            op,
            op::CHANNEL | op::MESSAGE | op::METADATA | op::ATTACHMENT
        ) {
            return Ok(());
        }
        frame::check(op, body)?;
        match mcap::parse_record(op, body).map_err(|e| e.to_string())? {
            Record::Channel(c) => {
                // Against the definitions read so far, not the summary's (which may be the
                // damaged one).
                let known = batch
                    .channels
                    .get(&c.id)
                    .or_else(|| self.channels.get(&c.id));
                if known.is_some_and(|t| *t != c.topic) {
                    return Err(format!(
                        "channel {} is `{}` here but `{}` before",
                        c.id,
                        c.topic,
                        known.map_or("", String::as_str)
                    ));
                }
                batch.channels.insert(c.id, c.topic);
            }
            Record::Message { header, data } => match self.topic_of(batch, header.channel_id) {
                Some(name) => {
                    if let Err(e) = decode_into(&mut batch.topics, &name, &header, &data) {
                        let entry = batch.undecodable.entry(name).or_insert((0, at, e));
                        entry.0 += 1;
                    }
                }
                None => {
                    batch
                        .unknown_channel
                        .entry(header.channel_id)
                        .or_insert((0, at))
                        .0 += 1;
                }
            },
            Record::Metadata(m) => batch.metadata.push((m.name, m.metadata)),
            Record::Attachment { header, data, .. } => {
                batch.attachments.push((header.name, data.into_owned()));
            }
            _ => {}
        }
        Ok(())
    }

    fn commit(&mut self, batch: Batch) {
        // Within a file no publication repeats: comparing each chunk with the tail before it
        // (as segments are, [`Topics::append`]) cost 10 s on a 67 MB file of 1155 chunks.
        self.rec.topics.extend(batch.topics);
        self.channels.extend(batch.channels);
        self.rec.metadata.extend(batch.metadata);
        self.rec.attachments.extend(batch.attachments);
        for (id, (n, at)) in batch.unknown_channel {
            let e = self.unknown_channel.entry(id).or_insert((0, at));
            e.0 += n;
        }
        for (topic, (n, at, error)) in batch.undecodable {
            let e = self.undecodable.entry(topic).or_insert((0, at, error));
            e.0 += n;
        }
    }

    /// The records of the chunk at `at` (`record` is the whole record, header included), all
    /// or none. The chunk's header is checked first ([`frame::chunk_header`]), so the `mcap`
    /// reader that decompresses it is given a record length limit no larger than the chunk can
    /// be: no record inside can make it allocate more.
    fn chunk(&self, record: &[u8], at: usize) -> Result<Batch, String> {
        let frame = frame::chunk_header(&record[RECORD_HEAD_BYTES..])?;
        let limit = frame.uncompressed_bytes.max(record.len() as u64);
        let mut reader = mcap::sans_io::LinearReader::new_with_options(
            mcap::sans_io::LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_skip_end_magic(true)
                .with_emit_chunks(false)
                .with_validate_chunk_crcs(true)
                .with_record_length_limit(usize::try_from(limit).unwrap_or(usize::MAX)),
        );
        let mut batch = Batch::default();
        let mut src = record;
        let mut inner = 0u64;
        while let Some(event) = reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(src.len());
                    reader.insert(n).copy_from_slice(&src[..n]);
                    reader.notify_read(n);
                    src = &src[n..];
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    let here = |e: String| {
                        format!("record 0x{opcode:02x} at byte {inner} of its data: {e}")
                    };
                    if opcode == 0 {
                        return Err(here("opcode 0x00 is not an MCAP record".into()));
                    }
                    self.record(&mut batch, opcode, data, at).map_err(here)?;
                    inner += (RECORD_HEAD_BYTES + data.len()) as u64;
                }
                Err(e) => return Err(format!("after byte {inner} of its data: {e}")),
            }
        }
        Ok(batch)
    }
}

/// Read one file.
pub fn read_file(path: &Path) -> Result<Recording, RecordError> {
    let buf = std::fs::read(path).map_err(|e| RecordError::Io {
        path: path.to_path_buf(),
        error: e,
    })?;
    read_bytes(&buf, path)
}

/// Read a recording held in memory; `path` names it in errors and warnings.
///
/// Never fails on the contents once the MCAP magic is there: a record that cannot be read is
/// noted in [`Recording::damage`] (file, byte offset, what is wrong) and skipped, a damaged
/// chunk is skipped whole, and where the framing breaks the reader goes on at the next record
/// it can trust; a file that stops early is [`End::Truncated`].
pub fn read_bytes(buf: &[u8], path: &Path) -> Result<Recording, RecordError> {
    if buf.len() < mcap::MAGIC.len() || &buf[..mcap::MAGIC.len()] != mcap::MAGIC {
        return Err(RecordError::Read {
            path: path.to_path_buf(),
            message: format!(
                "not an MCAP file ({} bytes, no MCAP magic at the start)",
                buf.len()
            ),
        });
    }
    let mut damage = DamageLog {
        path,
        listed: Vec::new(),
        omitted: 0,
    };
    let w = walk(buf, &mut damage);
    let end = if w.footer && w.complete + mcap::MAGIC.len() <= buf.len() {
        if &buf[w.complete..w.complete + mcap::MAGIC.len()] != mcap::MAGIC {
            damage.note(w.complete, "the closing MCAP magic is damaged".into());
        }
        End::Complete
    } else {
        End::Truncated {
            file_bytes: buf.len() as u64,
            complete_bytes: w.complete as u64,
            reason: if w.data_end {
                "the summary section is cut short; every message is there".into()
            } else if w.complete < buf.len() {
                format!("a record starting at byte {} is incomplete", w.complete)
            } else {
                "it ends without the data-end record".into()
            },
        }
    };
    // Top-level channel records (the summary's): a fallback for messages whose channel record
    // was lost with a damaged chunk.
    let mut fallback = BTreeMap::new();
    for (op, _, body) in w.records.iter().filter(|r| r.0 == op::CHANNEL) {
        if frame::check(*op, &buf[body.clone()]).is_ok()
            && let Ok(Record::Channel(c)) = mcap::parse_record(*op, &buf[body.clone()])
        {
            fallback.entry(c.id).or_insert(c.topic);
        }
    }
    let mut d = Decoder {
        rec: Recording {
            path: path.to_path_buf(),
            topics: Topics::default(),
            metadata: BTreeMap::new(),
            attachments: BTreeMap::new(),
            chunks: 0,
            end,
            damage: Vec::new(),
            damage_omitted: 0,
        },
        damage,
        channels: BTreeMap::new(),
        fallback,
        unknown_channel: BTreeMap::new(),
        undecodable: BTreeMap::new(),
    };
    for (op, at, body) in &w.records {
        if *op == op::CHUNK {
            match d.chunk(&buf[*at..body.end], *at) {
                Ok(batch) => {
                    d.commit(batch);
                    d.rec.chunks += 1;
                }
                Err(e) => d
                    .damage
                    .note(*at, format!("chunk skipped, its messages lost: {e}")),
            }
            continue;
        }
        let mut batch = Batch::default();
        match d.record(&mut batch, *op, &buf[body.clone()], *at) {
            Ok(()) => d.commit(batch),
            Err(e) => d
                .damage
                .note(*at, format!("record 0x{op:02x} skipped: {e}")),
        }
    }
    for (id, (n, at)) in std::mem::take(&mut d.unknown_channel) {
        d.damage.note(
            at,
            format!("{n} messages on channel {id}, which no readable channel record defines, skipped (the first here)"),
        );
    }
    for (topic, (n, at, e)) in std::mem::take(&mut d.undecodable) {
        d.damage.note(
            at,
            format!(
                "{n} messages of {topic} do not decode, skipped (the first in the record here: {e})"
            ),
        );
    }
    let mut rec = d.rec;
    rec.damage = d.damage.listed;
    rec.damage_omitted = d.damage.omitted;
    Ok(rec)
}

/// Decode one message of `topic_name` into `topics` (another writer's topic is skipped).
fn decode_into(
    topics: &mut Topics,
    topic_name: &str,
    header: &MessageHeader,
    data: &[u8],
) -> Result<(), String> {
    use crate::codec::decode;
    let err = |e: cdr::Error| e.to_string();
    match topic_name {
        topic::EPISODE => topics.episodes.push(decode(data).map_err(err)?),
        topic::RAW => topics.raw.push(decode(data).map_err(err)?),
        topic::TRUTH => topics.truth.push(decode(data).map_err(err)?),
        topic::MEASUREMENT => topics.measurements.push(decode(data).map_err(err)?),
        topic::COMMAND => topics.commands.push(decode(data).map_err(err)?),
        topic::COILS => topics.coils.push(decode(data).map_err(err)?),
        topic::FIT => topics.fits.push(decode(data).map_err(err)?),
        topic::LOG => topics.logs.push(
            crate::codec::decode_log(data, header.publish_time, header.sequence).map_err(err)?,
        ),
        // Another writer's topic: not ours to interpret.
        _ => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::{SegmentInfo, SegmentWriter};
    use frsba_wire::Header;

    fn sample(k: u64) -> MeasurementSample {
        MeasurementSample {
            header: Header {
                seq: k,
                sample_time_ns: k * 5_000_000,
                episode: 9,
                pub_seq: k,
                ..Header::default()
            },
            time_s: k as f64 * 0.005,
            angle_deg: (k as f64 * 0.01).sin() * 30.0,
            chamber_kpa: 40.0 + k as f64 * 1e-3,
            ..MeasurementSample::default()
        }
    }

    /// 3000 measurements in chunks of 500 (a flush after every 500).
    fn write_file(dir: &Path) -> (PathBuf, Vec<MeasurementSample>) {
        std::fs::create_dir_all(dir).unwrap();
        let path = dir.join("recording.mcap");
        let info = SegmentInfo {
            segment: 0,
            domain: "test".into(),
            attachments: vec![("study.toml".into(), b"x = 1\n".to_vec())],
        };
        let mut w = SegmentWriter::create(&path, &info).unwrap();
        w.flush().unwrap();
        let all: Vec<_> = (0..3000).map(sample).collect();
        for (i, m) in all.iter().enumerate() {
            w.write(topic::MEASUREMENT, m, i as u64).unwrap();
            if (i + 1) % 500 == 0 {
                w.flush().unwrap();
            }
        }
        w.finish(BTreeMap::from([(
            "lost.total".to_string(),
            "0".to_string(),
        )]))
        .unwrap();
        (path, all)
    }

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("frsba-record-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_complete_file_reads_back_every_message_attachment_and_metadata() {
        let dir = scratch("complete");
        let (path, all) = write_file(&dir);
        let rec = Recording::open(&path).unwrap();
        assert_eq!(rec.end, End::Complete);
        assert!(rec.warning().is_none());
        assert_eq!(rec.topics.measurements, all);
        // The first chunk holds the schemas and channels.
        assert_eq!(rec.chunks, 7);
        assert_eq!(rec.attachments["study.toml"], b"x = 1\n");
        assert_eq!(rec.recorder_stats().unwrap()["lost.total"], "0");
        assert_eq!(rec.segment(), Some(0));
        // The directory form reads the same.
        let by_dir = Recording::open(&dir).unwrap();
        assert_eq!(by_dir.topics.measurements.len(), 3000);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// One segment of `samples` at `dir/recording.{index}.mcap`, left unfinished (as a killed
    /// recorder leaves it) when `finish` is false.
    fn write_segment(dir: &Path, index: usize, samples: &[MeasurementSample], finish: bool) {
        let info = SegmentInfo {
            segment: index,
            domain: "test".into(),
            attachments: vec![],
        };
        let path = dir.join(crate::writer::segment_name(index));
        let mut w = SegmentWriter::create(&path, &info).unwrap();
        for (i, m) in samples.iter().enumerate() {
            w.write(topic::MEASUREMENT, m, i as u64).unwrap();
        }
        w.flush().unwrap();
        if finish {
            w.finish(BTreeMap::new()).unwrap();
        }
    }

    #[test]
    fn a_segment_that_begins_with_history_already_written_is_merged_without_repeats() {
        let dir = scratch("history");
        std::fs::create_dir_all(&dir).unwrap();
        let all: Vec<_> = (0..5000).map(sample).collect();
        // The dead recorder wrote 0..3000; its successor got the history 1904..5000 (4096).
        write_segment(&dir, 0, &all[..3000], false);
        write_segment(&dir, 1, &all[5000 - 4096..], true);
        let rec = Recording::open(&dir).unwrap();
        assert_eq!(rec.topics.measurements, all);
        // A sample published again (the lockstep resume) is another publication: kept.
        let mut again = all[4999];
        again.header.pub_seq = 5000;
        write_segment(&dir, 2, &[all[4999], again], true);
        let rec = Recording::open(&dir).unwrap();
        assert_eq!(rec.topics.measurements.len(), 5001);
        assert_eq!(rec.topics.measurements[5000], again);
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn log_line(i: u64) -> LogSample {
        let mut line = LogSample {
            header: Header {
                seq: i,
                episode: 5,
                stamp_ns: 1_000_000 + i,
                pub_seq: i,
                ..Header::default()
            },
            wall_ns: 1_760_000_000_000_000_000 + i * 1_000,
            level: if i == 2 {
                frsba_wire::log_level::ERROR
            } else {
                frsba_wire::log_level::WARN
            },
            ..LogSample::default()
        };
        line.set_name("sensor");
        line.set_msg(&format!("line {i}"));
        line
    }

    /// A segment of measurements with a log line after every fourth.
    fn write_with_logs(dir: &Path, index: usize, lines: &[LogSample]) {
        let info = SegmentInfo {
            segment: index,
            domain: "test".into(),
            attachments: vec![],
        };
        let path = dir.join(crate::writer::segment_name(index));
        let mut w = SegmentWriter::create(&path, &info).unwrap();
        for (i, line) in lines.iter().enumerate() {
            for k in 0..4 {
                let m = sample((4 * i + k) as u64);
                w.write(topic::MEASUREMENT, &m, 0).unwrap();
            }
            w.write(topic::LOG, line, 0).unwrap();
        }
        w.flush().unwrap();
        w.finish(BTreeMap::new()).unwrap();
    }

    #[test]
    fn the_log_channel_reads_back_beside_the_data_and_merges_without_repeats() {
        let dir = scratch("log");
        std::fs::create_dir_all(&dir).unwrap();
        let lines: Vec<_> = (0..4).map(log_line).collect();
        write_with_logs(&dir, 0, &lines[..3]);
        let rec = Recording::open(&dir.join("recording.mcap")).unwrap();
        assert_eq!(rec.end, End::Complete);
        assert!(rec.damage.is_empty(), "{:?}", rec.damage);
        assert_eq!(rec.topics.measurements.len(), 12);
        assert_eq!(rec.topics.count(topic::LOG), 3);
        assert_eq!(rec.message_count(), 15);
        for (got, want) in rec.topics.logs.iter().zip(&lines) {
            assert_eq!(got.name(), "sensor");
            assert_eq!(got.msg(), want.msg());
            assert_eq!(got.level, want.level);
            assert_eq!(got.wall_ns, want.wall_ns);
            assert_eq!(got.header.stamp_ns, want.header.stamp_ns);
            assert_eq!(got.header.pub_seq, want.header.pub_seq);
            // Not in rcl_interfaces/msg/Log.
            assert_eq!((got.header.episode, got.header.seq), (0, 0));
        }
        assert_eq!(rec.topics.logs[2].level, 40);
        // A successor's segment begins with the history: lines 1 and 2 again, then line 3.
        write_with_logs(&dir, 1, &lines[1..]);
        let rec = Recording::open(&dir).unwrap();
        let msgs: Vec<&str> = rec.topics.logs.iter().map(LogSample::msg).collect();
        assert_eq!(msgs, ["line 0", "line 1", "line 2", "line 3"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_file_cut_at_any_byte_yields_every_complete_chunk_and_says_so() {
        let dir = scratch("cut");
        let (path, all) = write_file(&dir);
        let bytes = std::fs::read(&path).unwrap();
        let cut_path = dir.join("cut.mcap");
        let mut last = 0;
        let mut cuts: Vec<usize> = (8..bytes.len()).step_by(331).collect();
        cuts.push(bytes.len() - 1);
        for cut in cuts {
            std::fs::write(&cut_path, &bytes[..cut]).unwrap();
            let rec = Recording::open(&cut_path).unwrap();
            let n = rec.topics.measurements.len();
            assert_eq!(n % 500, 0, "cut at {cut}: {n} messages is not whole chunks");
            assert!(
                rec.chunks.saturating_sub(1) == n / 500 || n == 0,
                "cut at {cut}"
            );
            assert!(
                n >= last,
                "cut at {cut}: fewer messages than an earlier cut"
            );
            assert_eq!(rec.topics.measurements[..], all[..n], "cut at {cut}");
            let w = rec.warning().unwrap();
            assert!(
                w.contains("truncated") && w.contains(&format!("of {cut} bytes")),
                "{w}"
            );
            last = n;
        }
        // Cut inside the summary: every message is there.
        assert_eq!(last, 3000);
        // Not an MCAP file at all.
        std::fs::write(&cut_path, b"hello").unwrap();
        let e = Recording::open(&cut_path).unwrap_err().to_string();
        assert!(
            e.contains("cut.mcap") && e.contains("not an MCAP file"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The top-level records of a well-formed file: (offset, opcode, end).
    fn top_level(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
        let mut out = Vec::new();
        let mut at = 8;
        while let Some((op, body)) = frame::framed(bytes, at) {
            out.push((at, op, body.end));
            at = body.end;
        }
        out
    }

    /// A zstd frame of one raw block: what zstd decodes whatever the block holds.
    fn raw_zstd(data: &[u8]) -> Vec<u8> {
        let mut out = vec![0x28, 0xB5, 0x2F, 0xFD, 0xA0];
        out.extend((data.len() as u32).to_le_bytes());
        out.extend(&(((data.len() as u32) << 3) | 1).to_le_bytes()[..3]);
        out.extend(data);
        out
    }

    /// A zstd chunk whose one record claims `len` bytes: what the reported bit flips made of a
    /// chunk (zstd decodes damaged data into garbage lengths; the CRC is checked only at the
    /// chunk's end).
    fn chunk_claiming(len: u64) -> Vec<u8> {
        let mut content = vec![mcap::records::op::MESSAGE];
        content.extend(len.to_le_bytes());
        content.extend([7u8; 30]);
        let data = raw_zstd(&content);
        let mut body = vec![0u8; 16];
        body.extend((content.len() as u64).to_le_bytes());
        body.extend(0u32.to_le_bytes());
        body.extend(4u32.to_le_bytes());
        body.extend(b"zstd");
        body.extend((data.len() as u64).to_le_bytes());
        body.extend(data);
        let mut record = vec![mcap::records::op::CHUNK];
        record.extend((body.len() as u64).to_le_bytes());
        record.extend(body);
        record
    }

    /// The measurements read are `all` minus whole chunks, in order.
    fn assert_in_order(got: &[MeasurementSample], all: &[MeasurementSample], what: &str) {
        let mut i = 0;
        for m in got {
            while i < all.len() && all[i] != *m {
                i += 1;
            }
            assert!(i < all.len(), "{what}: a message that was never written");
            i += 1;
        }
    }

    #[test]
    fn a_chunk_whose_record_claims_a_huge_length_is_skipped_and_the_rest_is_read() {
        let dir = scratch("huge");
        let (path, all) = write_file(&dir);
        let bytes = std::fs::read(&path).unwrap();
        // After the second chunk (the first data chunk).
        let chunks: Vec<_> = top_level(&bytes)
            .into_iter()
            .filter(|r| r.1 == mcap::records::op::CHUNK)
            .collect();
        let at = chunks[1].2;
        // 2^62: `capacity overflow` in the mcap crate's buffer; 2^40: an allocation of 1 TiB
        // that aborts the process. Both came from trusting the length.
        for len in [1u64 << 62, 1 << 40, u64::MAX] {
            let mut damaged = bytes[..at].to_vec();
            damaged.extend(chunk_claiming(len));
            damaged.extend(&bytes[at..]);
            let bad = dir.join("huge.mcap");
            std::fs::write(&bad, &damaged).unwrap();
            let rec = Recording::open(&bad).unwrap();
            assert_eq!(rec.topics.measurements, all, "len {len}");
            assert_eq!(rec.end, End::Complete);
            assert_eq!(rec.damage.len(), 1, "{:?}", rec.damage);
            assert_eq!(rec.damage[0].offset, at as u64);
            let w = rec.warning().unwrap();
            assert!(
                w.contains("huge.mcap is damaged")
                    && w.contains(&format!("at byte {at}"))
                    && w.contains("chunk skipped"),
                "{w}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn four_kib_of_zeros_anywhere_cost_at_most_the_chunks_they_touch() {
        let dir = scratch("zeros");
        let (path, all) = write_file(&dir);
        let bytes = std::fs::read(&path).unwrap();
        let bad = dir.join("zeros.mcap");
        for at in (8..bytes.len()).step_by(997) {
            let mut damaged = bytes.clone();
            let end = (at + 4096).min(damaged.len());
            damaged[at..end].fill(0);
            std::fs::write(&bad, &damaged).unwrap();
            let rec = Recording::open(&bad).unwrap();
            let n = rec.topics.measurements.len();
            assert_in_order(&rec.topics.measurements, &all, &format!("zeros at {at}"));
            // 4 KiB reach into two chunks of 500 at most.
            assert!(n >= 2000, "zeros at {at}: {n} messages");
            if n < 3000 {
                let w = rec.warning().unwrap();
                assert!(w.contains("zeros.mcap"), "{w}");
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_flipped_bit_anywhere_costs_at_most_the_chunk_it_is_in() {
        let dir = scratch("flips");
        let (path, all) = write_file(&dir);
        let bytes = std::fs::read(&path).unwrap();
        let bad = dir.join("flip.mcap");
        // Every 61st byte past the magic (a prime: every record kind and field offset gets
        // hit), a different bit each time.
        for (i, at) in (8..bytes.len()).step_by(61).enumerate() {
            let mut damaged = bytes.clone();
            damaged[at] ^= 1 << (i % 8);
            let rec = read_bytes(&damaged, &bad).unwrap();
            let n = rec.topics.measurements.len();
            assert_in_order(&rec.topics.measurements, &all, &format!("flip at {at}"));
            assert!(n >= 2500, "flip at {at}: {n} messages: {:?}", rec.warning());
            if n < 3000 {
                let w = rec.warning();
                assert!(
                    w.as_ref().is_some_and(|w| w.contains("flip.mcap")),
                    "flip at {at}: {n} messages, {} chunks, {:?}",
                    rec.chunks,
                    w
                );
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_chunk_lost_with_the_channels_still_decodes_the_rest_through_the_summary() {
        let dir = scratch("channels");
        let (path, all) = write_file(&dir);
        let mut bytes = std::fs::read(&path).unwrap();
        let first = top_level(&bytes)
            .into_iter()
            .find(|r| r.1 == mcap::records::op::CHUNK)
            .unwrap();
        // The chunk that holds the schemas and channels: its data blanked.
        bytes[first.0 + 60..first.2].fill(0xFF);
        let rec = read_bytes(&bytes, &path).unwrap();
        assert_eq!(rec.topics.measurements, all);
        assert_eq!(rec.damage.len(), 1, "{:?}", rec.damage);
        assert_eq!(rec.damage[0].offset, first.0 as u64);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
