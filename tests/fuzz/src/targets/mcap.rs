//! The recording reader behind `frsba report`, `frsba export` and `frsba identify --input`
//! (`frsba_record::reader::read_bytes`, the body of `Recording::open`), and what the tools do
//! first with what it returns: the episodes, and the configuration rebuilt from the attachments.
//!
//! Seeds are made at run time by our own writer (`SegmentWriter`: zstd chunks, as every
//! recording on disk), and two re-framings of the same file, so mutations also reach the
//! records *inside* chunks: one with uncompressed chunks and no CRC (a flipped bit in a
//! message is then not caught by the chunk CRC), and one whose chunks are zstd frames of raw
//! blocks without a CRC (zstd decodes any change to it, as it did for the reported bit flips).
//! The structure-aware mutator walks the record framing and tampers with what a reader
//! trusts: record lengths (top level and inside uncompressed chunks), a chunk's sizes and CRC,
//! string lengths, whole records dropped, doubled or swapped, a cut at a record boundary.
//!
//! Oracle: an error names the file; a partial read (truncated or damaged) comes with a warning
//! that names the file; a clean read has none; each damaged part names the file and its byte.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use frsba_record::reader::read_bytes;
use frsba_record::replay;
use frsba_record::writer::{SegmentInfo, SegmentWriter};
use frsba_record::{End, Recording};
use frsba_wire::{
    CoilSample, CommandSample, ControllerCode, EpisodeKind, EpisodeSample, FitSample, Header,
    MeasurementSample, RawSample, TruthSample, topic,
};
use mcap::records::op;

use crate::harness::{Target, normalize};
use crate::mutate::tamper_length;
use crate::rng::Rng;
use crate::targets::config::{FILES, shipped_dir};

pub const TARGET: Target = Target {
    name: "mcap",
    seeds,
    run,
    mutate: Some(mutate),
    text: false,
    max_bytes: 1 << 20,
};

const NAME: &str = "fuzz/recording.mcap";

/// `configs_of` results by a hash of the five attachments.
static CONFIGS: Mutex<BTreeMap<u64, Result<(), String>>> = Mutex::new(BTreeMap::new());

fn fnv64(data: &[u8]) -> u64 {
    data.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn header(k: u64, episode: u64) -> Header {
    Header {
        seq: k,
        sample_time_ns: k * 5_000_000,
        episode,
        pub_seq: k,
        stamp_ns: 1_000 + k,
        ..Header::default()
    }
}

/// A short recording by our writer: the five shipped configuration files attached, one
/// tracking episode of `samples` samples on every topic, a fit record, chunks flushed every
/// `flush_every` samples.
pub fn recording(dir: &Path, samples: u64, flush_every: u64) -> Result<Vec<u8>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let path = dir.join("recording.mcap");
    let attachments = FILES
        .iter()
        .map(|f| {
            std::fs::read(shipped_dir().join(f))
                .map(|b| (f.to_string(), b))
                .map_err(|e| format!("{f}: {e}"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let info = SegmentInfo {
        segment: 0,
        domain: "fuzz".into(),
        attachments,
    };
    let e = |e: frsba_record::RecordError| e.to_string();
    let mut w = SegmentWriter::create(&path, &info).map_err(e)?;
    let mut episode = EpisodeSample {
        header: header(0, 1),
        n_samples: samples,
        kind: u8::from(EpisodeKind::Tracking),
        controller: u8::from(ControllerCode::Arc),
        ..EpisodeSample::default()
    };
    episode.set_trajectory_name("T1");
    w.write(topic::EPISODE, &episode, 0).map_err(e)?;
    for k in 0..samples {
        let t = k as f64 * 0.005;
        let raw = RawSample {
            header: header(k, 1),
            ..RawSample::default()
        };
        let truth = TruthSample {
            header: header(k, 1),
            angle_deg: (t * 2.0).sin() * 30.0,
            pressure_kpa: 40.0 + t,
            ..TruthSample::default()
        };
        let m = MeasurementSample {
            header: header(k, 1),
            time_s: t,
            angle_deg: (t * 2.0).sin() * 30.0 + 0.01,
            chamber_kpa: 40.0 + t,
            ..MeasurementSample::default()
        };
        let c = CommandSample {
            header: header(k, 1),
            measurement_seq: k,
            duty: [0.3, 0.1],
            reference: [(t * 2.0).sin() * 30.0, 0.0, 0.0, 0.0],
            mode: 1,
            ..CommandSample::default()
        };
        let coils = CoilSample {
            header: header(k, 1),
            ..CoilSample::default()
        };
        w.write(topic::RAW, &raw, k).map_err(e)?;
        w.write(topic::TRUTH, &truth, k).map_err(e)?;
        w.write(topic::MEASUREMENT, &m, k).map_err(e)?;
        w.write(topic::COMMAND, &c, k).map_err(e)?;
        w.write(topic::COILS, &coils, k).map_err(e)?;
        if (k + 1) % flush_every == 0 {
            w.flush().map_err(e)?;
        }
    }
    let fit = FitSample {
        header: header(0, 2),
        ..FitSample::default()
    };
    w.write(topic::FIT, &fit, samples).map_err(e)?;
    w.finish([("lost.total".to_string(), "0".to_string())].into())
        .map_err(e)?;
    let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let _ = std::fs::remove_dir_all(dir);
    Ok(bytes)
}

/// CRC-32 (IEEE 802.3, reflected), as MCAP's chunk CRC.
pub fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// A zstd frame of raw (stored) blocks holding `data`: single segment, 4-byte content size,
/// no checksum — any change to the blocks still decodes.
pub fn raw_zstd_frame(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0x28, 0xB5, 0x2F, 0xFD, 0xA0];
    out.extend((data.len() as u32).to_le_bytes());
    let blocks: Vec<&[u8]> = if data.is_empty() {
        vec![&[]]
    } else {
        data.chunks(128 << 10).collect()
    };
    for (i, block) in blocks.iter().enumerate() {
        let last = u32::from(i + 1 == blocks.len());
        let head = ((block.len() as u32) << 3) | last;
        out.extend(&head.to_le_bytes()[..3]);
        out.extend(*block);
    }
    out
}

/// The top-level records of a (mostly) well-formed file: (offset, opcode, body range).
fn records(buf: &[u8]) -> Vec<(usize, u8, std::ops::Range<usize>)> {
    let mut out = Vec::new();
    let mut at = mcap::MAGIC.len();
    while at + 9 <= buf.len() {
        let mut len = [0u8; 8];
        len.copy_from_slice(&buf[at + 1..at + 9]);
        let len = u64::from_le_bytes(len);
        let Some(end) = (at as u64 + 9).checked_add(len) else {
            break;
        };
        if end > buf.len() as u64 {
            break;
        }
        out.push((at, buf[at], at + 9..end as usize));
        at = end as usize;
    }
    out
}

/// The uncompressed records of a well-formed chunk record (header included), via `mcap`.
fn chunk_content(record: &[u8]) -> Option<Vec<u8>> {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_record_length_limit(64 << 20),
    );
    let mut src = record;
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(src.len());
                reader.insert(n).copy_from_slice(&src[..n]);
                reader.notify_read(n);
                src = &src[n..];
            }
            LinearReadEvent::Record { opcode, data } => {
                out.push(opcode);
                out.extend((data.len() as u64).to_le_bytes());
                out.extend(data);
            }
        }
    }
    Some(out)
}

/// The same file with every chunk re-framed: uncompressed (`zstd` false) or as raw zstd
/// blocks, with its CRC (`crc`) or 0 (not checked).
pub fn reframed(buf: &[u8], zstd: bool, crc: bool) -> Option<Vec<u8>> {
    let mut out = buf[..mcap::MAGIC.len()].to_vec();
    let recs = records(buf);
    let end = recs.last().map_or(out.len(), |r| r.2.end);
    for (at, opcode, body) in recs {
        if opcode != op::CHUNK {
            out.extend(&buf[at..body.end]);
            continue;
        }
        let content = chunk_content(&buf[at..body.end])?;
        let data = if zstd {
            raw_zstd_frame(&content)
        } else {
            content.clone()
        };
        let compression: &[u8] = if zstd { b"zstd" } else { b"" };
        let mut b = buf[body.start..body.start + 16].to_vec();
        b.extend((content.len() as u64).to_le_bytes());
        b.extend((if crc { crc32(&content) } else { 0 }).to_le_bytes());
        b.extend((compression.len() as u32).to_le_bytes());
        b.extend(compression);
        b.extend((data.len() as u64).to_le_bytes());
        b.extend(&data);
        out.push(op::CHUNK);
        out.extend((b.len() as u64).to_le_bytes());
        out.extend(b);
    }
    out.extend(&buf[end..]);
    Some(out)
}

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("frsba-fuzz-{name}-{}", std::process::id()))
}

fn seeds() -> Vec<Vec<u8>> {
    let Ok(file) = recording(&scratch("seed"), 120, 30) else {
        return Vec::new();
    };
    let mut out = vec![file.clone()];
    out.extend(reframed(&file, false, false));
    out.extend(reframed(&file, true, false));
    out.extend(reframed(&file, false, true));
    out
}

/// Offsets of length fields a reader trusts: (offset, width).
fn length_fields(buf: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for (at, opcode, body) in records(buf) {
        out.push((at + 1, 8));
        let b = body.start;
        match opcode {
            op::CHUNK if body.len() >= 40 => {
                out.extend([(b + 16, 8), (b + 24, 4), (b + 28, 4)]);
                let clen = u32::from_le_bytes([buf[b + 28], buf[b + 29], buf[b + 30], buf[b + 31]]);
                let csize_at = b + 32 + clen as usize;
                if csize_at + 8 <= body.end {
                    out.push((csize_at, 8));
                    // Inside an uncompressed chunk: its records' lengths and first fields.
                    if clen == 0 {
                        let inner = &buf[csize_at + 8..body.end];
                        for (i, _, ib) in records(&[mcap::MAGIC, inner].concat()) {
                            let shift = csize_at + 8 - mcap::MAGIC.len();
                            out.push((i + shift + 1, 8));
                            out.push((ib.start + shift + 4, 4));
                            out.push((ib.start + shift, 4));
                        }
                    }
                }
            }
            op::CHANNEL => out.push((b + 4, 4)),
            op::METADATA => out.push((b, 4)),
            op::ATTACHMENT => out.extend([(b + 16, 4)]),
            _ => {}
        }
    }
    out.retain(|&(at, w)| at + w <= buf.len());
    out
}

fn mutate(data: &mut Vec<u8>, _other: &[u8], rng: &mut Rng) {
    let recs = records(data);
    match rng.below(4) {
        0 | 1 => {
            let fields = length_fields(data);
            if !fields.is_empty() {
                let (at, width) = *rng.pick(&fields);
                tamper_length(data, at, width, rng);
            }
        }
        2 if !recs.is_empty() => {
            // A whole record dropped, doubled, moved, or blanked.
            let (at, _, body) = rng.pick(&recs).clone();
            let whole = data[at..body.end].to_vec();
            match rng.below(4) {
                0 => {
                    data.drain(at..body.end);
                }
                1 => {
                    data.splice(at..at, whole);
                }
                2 => {
                    let (to, _, _) = *rng.pick(&recs);
                    data.drain(at..body.end);
                    let to = to.min(data.len());
                    data.splice(to..to, whole);
                }
                _ => data[body].fill(if rng.one_in(2) { 0 } else { 0xFF }),
            }
        }
        _ if !recs.is_empty() => {
            // Cut at a record boundary, or just after it.
            let (at, _, _) = *rng.pick(&recs);
            data.truncate(at + rng.below(10));
        }
        _ => {}
    }
}

fn run(input: &[u8]) -> Result<String, String> {
    let path = Path::new(NAME);
    let rec = match read_bytes(input, path) {
        Ok(rec) => rec,
        Err(e) => {
            let shown = e.to_string();
            if !shown.contains(NAME) {
                return Err(format!("the error does not name the file: {shown}"));
            }
            return Ok(format!("err {}", normalize(&shown.replace(NAME, ""))));
        }
    };
    check(&rec)?;
    let mut sig = BTreeSet::new();
    sig.insert(format!(
        "{} chunks {}",
        match &rec.end {
            End::Complete => "complete".to_string(),
            End::Truncated { reason, .. } => normalize(reason),
        },
        rec.chunks.min(6)
    ));
    for d in &rec.damage {
        // The kind of damage: its first clause, numbers blanked.
        sig.insert(normalize(d.message.split(": ").next().unwrap_or("")));
    }
    let episodes = replay::episodes(&rec.topics);
    sig.insert(format!("episodes {}", episodes.len().min(3)));
    if replay::CONFIG_FILES
        .iter()
        .all(|f| rec.attachments.contains_key(*f))
    {
        // Rebuilding the configuration designs the multi-sines (≈ 100 ms): done once per
        // distinct set of attachments (most mutations leave them alone; the TOML parsers have
        // their own target).
        let key = replay::CONFIG_FILES
            .iter()
            .fold(0u64, |h, f| h.rotate_left(7) ^ fnv64(&rec.attachments[*f]));
        let cached = CONFIGS.lock().ok().and_then(|c| c.get(&key).cloned());
        let result = cached.unwrap_or_else(|| {
            // The whole chain, as the CLI prints it (`{:#}`).
            let r = frsba_replay::configs_of(&rec, None).map(drop).map_err(|e| {
                let mut text = e.to_string();
                let mut source = std::error::Error::source(&e);
                while let Some(s) = source {
                    text = format!("{text}: {s}");
                    source = s.source();
                }
                text
            });
            if let Ok(mut c) = CONFIGS.lock()
                && c.len() < 4096
            {
                c.insert(key, r.clone());
            }
            r
        });
        match result {
            Ok(()) => {
                sig.insert("configs ok".into());
            }
            Err(e) => {
                if !e.contains(NAME) {
                    return Err(format!(
                        "the configuration error does not name the file: {e}"
                    ));
                }
                sig.insert(format!(
                    "configs {}",
                    normalize(e.rsplit(": ").next().unwrap_or(""))
                ));
            }
        }
    }
    Ok(sig.into_iter().collect::<Vec<_>>().join("; "))
}

/// The reader's contract on a file it could open.
pub fn check(rec: &Recording) -> Result<(), String> {
    let partial = rec.end != End::Complete || !rec.damage.is_empty();
    match (partial, rec.warning()) {
        (false, Some(w)) => return Err(format!("a clean read warns: {w}")),
        (true, None) => return Err("a partial read without a warning".into()),
        (true, Some(w)) if !w.contains(NAME) => {
            return Err(format!("the warning does not name the file: {w}"));
        }
        _ => {}
    }
    if let Some(d) = rec.damage.iter().find(|d| !d.to_string().contains(NAME)) {
        return Err(format!("a damaged part without the file's name: {d}"));
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn every_seed_reads_whole_and_the_reframed_ones_hold_the_same_messages() {
        let seeds = seeds();
        assert_eq!(seeds.len(), 4);
        let counts: Vec<_> = seeds
            .iter()
            .map(|s| {
                let rec = read_bytes(s, Path::new(NAME)).unwrap();
                assert_eq!(rec.end, End::Complete);
                assert!(rec.damage.is_empty(), "{:?}", rec.damage);
                (rec.message_count(), rec.chunks, rec.attachments.len())
            })
            .collect();
        assert_eq!(counts[0].0, 120 * 5 + 2);
        assert!(counts.iter().all(|c| *c == counts[0]), "{counts:?}");
        assert!(run(&seeds[0]).unwrap().contains("configs ok"));
    }

    #[test]
    fn the_crc_is_the_ieee_one() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }
}
