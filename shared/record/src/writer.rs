//! Writing one recording segment: an MCAP file, chunked and zstd-compressed, with one channel
//! per topic (the data topics and the processes' log, [`schema::CHANNELS`]), the run's
//! configuration files as attachments, and the recorder's own counts as metadata at the end.
//!
//! Crash safety comes from chunking: [`SegmentWriter::flush`] closes the open chunk and hands it
//! to the OS, so a recorder killed at any moment leaves a file whose complete chunks all decode
//! (the reader stops at the first incomplete record and says where). The recorder flushes at
//! least every [`FLUSH_EVERY`] and every [`FLUSH_MESSAGES`] messages, so a killed recorder loses
//! at most one flush — and its successor gets even that back from the publishers' history.
//!
//! A segment holds at most [`SEGMENT_CHUNKS`] chunks: the MCAP writer keeps an index entry per
//! chunk in memory until the file's summary is written, so an unbounded segment would grow the
//! recorder's memory for as long as the run lasts. The recorder then finishes the segment and
//! starts the next one (`recording.1.mcap`, …), as a restarted recorder does; readers merge them.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Duration;

use mcap::records::MessageHeader;

use crate::RecordError;
use crate::codec::Recordable;
use crate::schema;

/// The longest a message waits in memory before it is in the file.
pub const FLUSH_EVERY: Duration = Duration::from_millis(200);

/// The most messages that wait in memory before they are in the file (in lockstep the chain
/// can publish tens of thousands a second; this bounds what a killed recorder held).
pub const FLUSH_MESSAGES: usize = 1024;

/// Chunks per segment: at one flush per [`FLUSH_EVERY`], about 7 min of a real-time run; the
/// writer's in-memory chunk index stays below about 1 MB.
pub const SEGMENT_CHUNKS: u64 = 2048;

/// Chunks close at this uncompressed size even between flushes.
pub const CHUNK_BYTES: u64 = 1 << 20;

/// The metadata record the recorder writes when it finishes a segment.
pub const STATS_METADATA: &str = "frsba.recorder";
/// The metadata record written first: what the segment is.
pub const RUN_METADATA: &str = "frsba.run";

/// File name of segment `index` of a run: `recording.mcap`, then `recording.1.mcap`, …
pub fn segment_name(index: usize) -> String {
    if index == 0 {
        "recording.mcap".to_string()
    } else {
        format!("recording.{index}.mcap")
    }
}

/// The first segment index in `dir` that does not exist yet (a restarted recorder starts a new
/// segment instead of overwriting the one its predecessor left).
pub fn next_segment(dir: &Path) -> usize {
    (0..)
        .find(|&i| !dir.join(segment_name(i)).exists())
        .unwrap_or(0)
}

/// What a segment records about itself.
#[derive(Debug, Clone)]
pub struct SegmentInfo {
    pub segment: usize,
    pub domain: String,
    /// Configuration files to attach (name in the recording, contents).
    pub attachments: Vec<(String, Vec<u8>)>,
}

/// One open segment.
pub struct SegmentWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    /// Channel id of each topic.
    channels: BTreeMap<&'static str, u16>,
    buf: Vec<u8>,
    messages: u64,
    /// Flushes so far: the chunks of the file.
    flushes: u64,
}

fn mcap_error(path: &Path) -> impl Fn(mcap::McapError) -> RecordError + '_ {
    move |source| RecordError::Mcap {
        path: path.to_path_buf(),
        source,
    }
}

impl std::fmt::Debug for SegmentWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SegmentWriter")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}

impl SegmentWriter {
    /// Create `path` with a channel for every topic of [`schema::CHANNELS`].
    pub fn create(path: &Path, info: &SegmentInfo) -> Result<Self, RecordError> {
        let file = frsba_config::private::create_file(path).map_err(|e| RecordError::Io {
            path: path.to_path_buf(),
            error: e,
        })?;
        let err = mcap_error(path);
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("frsba-record {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .chunk_size(Some(CHUNK_BYTES))
            .create(BufWriter::new(file))
            .map_err(&err)?;
        let mut channels = BTreeMap::new();
        for topic in schema::CHANNELS {
            let s = schema::for_topic(topic).ok_or_else(|| RecordError::Write {
                path: path.to_path_buf(),
                message: format!("no schema for topic {topic}"),
            })?;
            let schema_id = writer
                .add_schema(&s.name, "ros2msg", s.text.as_bytes())
                .map_err(&err)?;
            let id = writer
                .add_channel(schema_id, topic, "cdr", &BTreeMap::new())
                .map_err(&err)?;
            channels.insert(topic, id);
        }
        let run = BTreeMap::from([
            ("segment".to_string(), info.segment.to_string()),
            ("domain".to_string(), info.domain.clone()),
            ("writer".to_string(), "frsba-recorder".to_string()),
        ]);
        writer
            .write_metadata(&mcap::records::Metadata {
                name: RUN_METADATA.to_string(),
                metadata: run,
            })
            .map_err(&err)?;
        for (name, data) in &info.attachments {
            writer
                .attach(&mcap::Attachment {
                    log_time: 0,
                    create_time: 0,
                    name: name.clone(),
                    media_type: "application/toml".to_string(),
                    data: std::borrow::Cow::Borrowed(data),
                })
                .map_err(&err)?;
        }
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            channels,
            buf: Vec::with_capacity(512),
            messages: 0,
            flushes: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Append `sample` of `topic`, received at `log_time_ns` (CLOCK_MONOTONIC). The MCAP
    /// sequence is the publisher's `pub_seq`, the publish time its stamp; the sample's own `seq`
    /// and sample time stay in the message (a log line's message is ROS 2's, which has no
    /// place for them: [`crate::codec::encode_log_into`]).
    pub fn write<T: Recordable>(
        &mut self,
        topic: &str,
        sample: &T,
        log_time_ns: u64,
    ) -> Result<(), RecordError> {
        let Some(&channel_id) = self.channels.get(topic) else {
            return Err(RecordError::Write {
                path: self.path.clone(),
                message: format!("no channel for topic {topic}"),
            });
        };
        sample
            .encode_message(&mut self.buf)
            .map_err(|source| RecordError::Encode {
                path: self.path.clone(),
                topic: topic.to_string(),
                source,
            })?;
        let h = sample.header();
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: h.pub_seq as u32,
                    log_time: log_time_ns,
                    publish_time: h.stamp_ns,
                },
                &self.buf,
            )
            .map_err(mcap_error(&self.path))?;
        self.messages += 1;
        Ok(())
    }

    /// Close the open chunk and hand everything to the OS.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.flushes += 1;
        self.writer.flush().map_err(mcap_error(&self.path))
    }

    /// Whether the segment holds its [`SEGMENT_CHUNKS`] (every flush closes a chunk; the
    /// recorder's flushes come long before [`CHUNK_BYTES`] would close one).
    pub fn is_full(&self) -> bool {
        self.flushes >= SEGMENT_CHUNKS
    }

    /// Write the recorder's counts and the summary section, and close the file.
    pub fn finish(mut self, stats: BTreeMap<String, String>) -> Result<PathBuf, RecordError> {
        let err = mcap_error(&self.path);
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: STATS_METADATA.to_string(),
                metadata: stats,
            })
            .map_err(&err)?;
        self.writer.finish().map_err(&err)?;
        let path = self.path.clone();
        let file = self.writer.into_inner();
        file.into_inner()
            .map_err(|e| RecordError::Io {
                path: path.clone(),
                error: e.into_error(),
            })?
            .sync_all()
            .map_err(|e| RecordError::Io {
                path: path.clone(),
                error: e,
            })?;
        Ok(path)
    }
}
