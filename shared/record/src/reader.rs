//! Reading a recording back — also one cut short by a crash.
//!
//! A complete MCAP file ends with its summary, footer and magic. A segment whose recorder was
//! killed ends somewhere inside a record. The reader first walks the top-level record framing
//! (opcode, 64-bit length) to find where the last complete record ends, then decodes everything
//! up to there with the `mcap` crate's linear reader: every complete chunk yields all its
//! messages, the cut one yields none, and [`Recording::end`] says where the file ends.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use frsba_wire::{
    CoilSample, CommandSample, EpisodeSample, FitSample, MeasurementSample, RawSample, TruthSample,
    topic,
};
use mcap::read::{ChunkReader, LinearReader, Options};
use mcap::records::Record;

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
}

impl Topics {
    /// Messages of `name`.
    pub fn count(&self, name: &str) -> usize {
        match name {
            topic::EPISODE => self.episodes.len(),
            topic::RAW => self.raw.len(),
            topic::TRUTH => self.truth.len(),
            topic::MEASUREMENT => self.measurements.len(),
            topic::COMMAND => self.commands.len(),
            topic::COILS => self.coils.len(),
            topic::FIT => self.fits.len(),
            _ => 0,
        }
    }

    fn append(&mut self, other: Topics) {
        self.episodes.extend(other.episodes);
        self.raw.extend(other.raw);
        self.truth.extend(other.truth);
        self.measurements.extend(other.measurements);
        self.commands.extend(other.commands);
        self.coils.extend(other.coils);
        self.fits.extend(other.fits);
    }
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
}

impl Recording {
    /// The warning to print when the file is cut short (None when complete).
    pub fn warning(&self) -> Option<String> {
        match &self.end {
            End::Complete => None,
            End::Truncated {
                file_bytes,
                complete_bytes,
                reason,
            } => Some(format!(
                "warning: {} is truncated ({reason}): read the {} complete chunks in its first {complete_bytes} of {file_bytes} bytes; {} messages; the data ends at {}",
                self.path.display(),
                self.chunks,
                self.message_count(),
                self.last_sample_text()
            )),
        }
    }

    pub fn message_count(&self) -> usize {
        topic::ALL.iter().map(|t| self.topics.count(t)).sum()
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

/// Where the last complete top-level record ends (after the 8 magic bytes), and whether the
/// data-end record was among them.
fn complete_prefix(buf: &[u8]) -> (usize, bool, bool) {
    let mut at = mcap::MAGIC.len();
    let mut data_end = false;
    let mut footer = false;
    while at + 9 <= buf.len() {
        let op = buf[at];
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&buf[at + 1..at + 9]);
        let len = u64::from_le_bytes(len_bytes);
        let Some(end) = (at as u64 + 9).checked_add(len) else {
            break;
        };
        if end > buf.len() as u64 {
            break;
        }
        at = end as usize;
        data_end |= op == mcap::records::op::DATA_END;
        footer |= op == mcap::records::op::FOOTER;
        if footer {
            break;
        }
    }
    (at, data_end, footer)
}

fn decode_into(
    topics: &mut Topics,
    path: &Path,
    topic_name: &str,
    data: &[u8],
) -> Result<(), RecordError> {
    let err = |e: cdr::Error| RecordError::Read {
        path: path.to_path_buf(),
        message: format!("{topic_name}: cannot decode a message: {e}"),
    };
    use crate::codec::decode;
    match topic_name {
        topic::EPISODE => topics.episodes.push(decode(data).map_err(err)?),
        topic::RAW => topics.raw.push(decode(data).map_err(err)?),
        topic::TRUTH => topics.truth.push(decode(data).map_err(err)?),
        topic::MEASUREMENT => topics.measurements.push(decode(data).map_err(err)?),
        topic::COMMAND => topics.commands.push(decode(data).map_err(err)?),
        topic::COILS => topics.coils.push(decode(data).map_err(err)?),
        topic::FIT => topics.fits.push(decode(data).map_err(err)?),
        // Another writer's topic: not ours to interpret.
        _ => {}
    }
    Ok(())
}

/// Read one file.
pub fn read_file(path: &Path) -> Result<Recording, RecordError> {
    let buf = std::fs::read(path).map_err(|e| RecordError::Io {
        path: path.to_path_buf(),
        error: e,
    })?;
    if buf.len() < mcap::MAGIC.len() || &buf[..mcap::MAGIC.len()] != mcap::MAGIC {
        return Err(RecordError::Read {
            path: path.to_path_buf(),
            message: format!(
                "not an MCAP file ({} bytes, no MCAP magic at the start)",
                buf.len()
            ),
        });
    }
    let (complete, data_end, footer) = complete_prefix(&buf);
    let end = if footer && complete + mcap::MAGIC.len() <= buf.len() {
        End::Complete
    } else {
        End::Truncated {
            file_bytes: buf.len() as u64,
            complete_bytes: complete as u64,
            reason: if data_end {
                "the summary section is cut short; every message is there".into()
            } else if complete < buf.len() {
                format!("a record starting at byte {complete} is incomplete")
            } else {
                "it ends without the data-end record".into()
            },
        }
    };
    let mut rec = Recording {
        path: path.to_path_buf(),
        topics: Topics::default(),
        metadata: BTreeMap::new(),
        attachments: BTreeMap::new(),
        chunks: 0,
        end,
    };
    let mut channels: BTreeMap<u16, String> = BTreeMap::new();
    let read_err = |e: mcap::McapError| RecordError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let handle = |rec: &mut Recording,
                  channels: &mut BTreeMap<u16, String>,
                  record: Record<'_>|
     -> Result<(), RecordError> {
        match record {
            Record::Channel(c) => {
                channels.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                let Some(name) = channels.get(&header.channel_id) else {
                    return Err(RecordError::Read {
                        path: path.to_path_buf(),
                        message: format!(
                            "message on channel {} before its channel record",
                            header.channel_id
                        ),
                    });
                };
                decode_into(&mut rec.topics, path, name, &data)?;
            }
            Record::Metadata(m) => {
                rec.metadata.insert(m.name, m.metadata);
            }
            Record::Attachment { header, data, .. } => {
                rec.attachments.insert(header.name, data.into_owned());
            }
            _ => {}
        }
        Ok(())
    };
    let body = &buf[..complete];
    for record in
        LinearReader::new_with_options(body, Options::IgnoreEndMagic.into()).map_err(read_err)?
    {
        let record = match record {
            Ok(r) => r,
            // Past the complete prefix there is nothing more to read; the end says why.
            Err(_) if rec.end != End::Complete => break,
            Err(e) => return Err(read_err(e)),
        };
        if let Record::Chunk { header, data } = record {
            let mut inner = Vec::new();
            for r in ChunkReader::new(header, &data).map_err(read_err)? {
                inner.push(r.map_err(read_err)?);
            }
            for r in inner {
                handle(&mut rec, &mut channels, r)?;
            }
            rec.chunks += 1;
        } else {
            handle(&mut rec, &mut channels, record)?;
        }
    }
    Ok(rec)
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
}
