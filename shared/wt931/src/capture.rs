//! A captured byte stream decoded frame by frame, for looking at a bench problem offline.
//!
//! Every decoded frame becomes a [`Row`] with its place in the stream (byte offset of its
//! start byte) and, when captured live, its arrival time; the parser's counters say what was
//! not a frame. Nothing is repaired or guessed: a frame with a bad sum is counted, not shown,
//! and the bytes after the last whole frame are reported as [`CaptureStats::pending_bytes`].

use std::fs::File;
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use frsba_sensor::wt931::{FRAME_LEN, Frame, Parser};
use serde::Serialize;

/// One decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// 0 for the first decoded frame, +1 per frame.
    pub index: u64,
    /// Offset of the frame's start byte (0x55) in the stream.
    pub byte_offset: u64,
    /// Arrival time since the capture began, ns; `None` for a stream read from a file.
    pub arrival_ns: Option<u64>,
    pub frame: Frame,
}

/// What the stream held besides the rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CaptureStats {
    /// Bytes decoded.
    pub bytes: u64,
    /// Frames decoded (the rows): `angles + angular_rates + accelerations`.
    pub frames: u64,
    pub angles: u64,
    pub angular_rates: u64,
    pub accelerations: u64,
    /// Frames with a good sum and a type the parser does not decode (time, magnetometer, …).
    pub ignored_frames: u64,
    /// Frames rejected for a bad sum.
    pub bad_frames: u64,
    /// Bytes dropped while looking for a start byte.
    pub skipped_bytes: u64,
    /// Bytes after the last whole frame (a frame cut off at the end of the capture).
    pub pending_bytes: u64,
}

/// The rows and the counters of a whole stream.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Capture {
    pub rows: Vec<Row>,
    pub stats: CaptureStats,
}

/// Errors of decoding a file or a port, and of writing the CSV; each names the file or port.
/// The OS's error is the [`std::error::Error::source`], not repeated in the message (a
/// caller printing the chain would print it twice).
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("{}: cannot read", path.display())]
    ReadFile { path: PathBuf, source: io::Error },
    #[error("{port}: cannot open at {baud} baud")]
    OpenPort {
        port: String,
        baud: u32,
        source: serialport::Error,
    },
    #[error("{port}: cannot read")]
    ReadPort { port: String, source: io::Error },
    #[error("{}: cannot write the CSV", path.display())]
    WriteCsv { path: PathBuf, source: csv::Error },
}

/// Decodes a stream fed in chunks of any size: the row offsets and the counters do not depend
/// on where the chunks were cut.
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    parser: Parser,
    bytes: u64,
    angles: u64,
    angular_rates: u64,
    accelerations: u64,
}

impl Decoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Decode `chunk`, which arrived at `arrival_ns` (if known), appending its rows to `rows`.
    pub fn push(&mut self, chunk: &[u8], arrival_ns: Option<u64>, rows: &mut Vec<Row>) {
        for &byte in chunk {
            self.bytes += 1;
            let Some(frame) = self.parser.push(byte) else {
                continue;
            };
            match frame {
                Frame::Angles(_) => self.angles += 1,
                Frame::AngularRate(_) => self.angular_rates += 1,
                Frame::Acceleration(_) => self.accelerations += 1,
            }
            rows.push(Row {
                index: self.angles + self.angular_rates + self.accelerations - 1,
                // The parser returns a frame on its last byte, and a frame's bytes are
                // consecutive in the stream.
                byte_offset: self.bytes - FRAME_LEN as u64,
                arrival_ns,
                frame,
            });
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> CaptureStats {
        let p = self.parser.stats();
        CaptureStats {
            bytes: self.bytes,
            frames: p.frames,
            angles: self.angles,
            angular_rates: self.angular_rates,
            accelerations: self.accelerations,
            ignored_frames: p.ignored_frames,
            bad_frames: p.bad_frames,
            skipped_bytes: p.skipped_bytes,
            // Every byte is skipped, in a whole frame (decoded or ignored), or still pending.
            pending_bytes: self.bytes
                - p.skipped_bytes
                - FRAME_LEN as u64 * (p.frames + p.ignored_frames),
        }
    }
}

/// Decode everything `reader` holds.
pub fn decode_reader(mut reader: impl Read) -> io::Result<Capture> {
    let mut decoder = Decoder::new();
    let mut rows = Vec::new();
    let mut buf = [0u8; 8192];
    loop {
        let n = match reader.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        decoder.push(&buf[..n], None, &mut rows);
    }
    Ok(Capture {
        rows,
        stats: decoder.stats(),
    })
}

/// Decode a captured stream file.
pub fn decode_file(path: &Path) -> Result<Capture, CaptureError> {
    let error = |source| CaptureError::ReadFile {
        path: path.to_path_buf(),
        source,
    };
    decode_reader(File::open(path).map_err(error)?).map_err(error)
}

/// Read `port` at `baud` (8N1) for `duration` and decode what arrived, each row stamped with
/// its arrival since the capture began.
pub fn capture_port(port: &str, baud: u32, duration: Duration) -> Result<Capture, CaptureError> {
    let mut serial = crate::port_builder(port, baud, Duration::from_millis(100))
        .open_native()
        .map_err(|source| CaptureError::OpenPort {
            port: port.to_string(),
            baud,
            source,
        })?;
    let start = Instant::now();
    let mut decoder = Decoder::new();
    let mut rows = Vec::new();
    let mut buf = [0u8; 1024];
    while start.elapsed() < duration {
        match serial.read(&mut buf) {
            Ok(n) => {
                let arrival_ns = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
                decoder.push(&buf[..n], Some(arrival_ns), &mut rows);
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
                ) => {}
            Err(source) => {
                return Err(CaptureError::ReadPort {
                    port: port.to_string(),
                    source,
                });
            }
        }
    }
    Ok(Capture {
        rows,
        stats: decoder.stats(),
    })
}

/// Frame type names in the CSV's `type` column.
pub fn type_name(frame: &Frame) -> &'static str {
    match frame {
        Frame::Angles(_) => "angles",
        Frame::AngularRate(_) => "angular_rate",
        Frame::Acceleration(_) => "acceleration",
    }
}

/// One CSV line: the raw words (exact), then the values in units, empty where the type has
/// none.
#[derive(Debug, Serialize)]
struct CsvRecord {
    index: u64,
    byte_offset: u64,
    arrival_ns: Option<u64>,
    #[serde(rename = "type")]
    kind: &'static str,
    raw0: i16,
    raw1: i16,
    raw2: i16,
    raw3: i16,
    roll_deg: Option<f64>,
    pitch_deg: Option<f64>,
    yaw_deg: Option<f64>,
    version: Option<i16>,
    rate_x_dps: Option<f64>,
    rate_y_dps: Option<f64>,
    rate_z_dps: Option<f64>,
    acc_x_g: Option<f64>,
    acc_y_g: Option<f64>,
    acc_z_g: Option<f64>,
    temperature_c: Option<f64>,
}

impl From<&Row> for CsvRecord {
    fn from(row: &Row) -> Self {
        let [raw0, raw1, raw2, raw3] = row.frame.words();
        let mut record = CsvRecord {
            index: row.index,
            byte_offset: row.byte_offset,
            arrival_ns: row.arrival_ns,
            kind: type_name(&row.frame),
            raw0,
            raw1,
            raw2,
            raw3,
            roll_deg: None,
            pitch_deg: None,
            yaw_deg: None,
            version: None,
            rate_x_dps: None,
            rate_y_dps: None,
            rate_z_dps: None,
            acc_x_g: None,
            acc_y_g: None,
            acc_z_g: None,
            temperature_c: None,
        };
        match row.frame {
            Frame::Angles(a) => {
                let [r, p, y] = a.deg();
                (record.roll_deg, record.pitch_deg, record.yaw_deg) = (Some(r), Some(p), Some(y));
                record.version = Some(a.version);
            }
            Frame::AngularRate(w) => {
                let [x, y, z] = w.dps();
                (record.rate_x_dps, record.rate_y_dps, record.rate_z_dps) =
                    (Some(x), Some(y), Some(z));
            }
            Frame::Acceleration(acc) => {
                let [x, y, z] = acc.g();
                (record.acc_x_g, record.acc_y_g, record.acc_z_g) = (Some(x), Some(y), Some(z));
                record.temperature_c = Some(f64::from(acc.temperature_raw) / 100.0);
            }
        }
        record
    }
}

/// Write `rows` as CSV with a header line (also for no rows).
pub fn write_csv(writer: impl Write, rows: &[Row]) -> csv::Result<()> {
    let mut csv = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(writer);
    csv.write_record(CSV_HEADER)?;
    for row in rows {
        csv.serialize(CsvRecord::from(row))?;
    }
    csv.flush()?;
    Ok(())
}

/// The CSV's columns, in order.
pub const CSV_HEADER: [&str; 19] = [
    "index",
    "byte_offset",
    "arrival_ns",
    "type",
    "raw0",
    "raw1",
    "raw2",
    "raw3",
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
    "version",
    "rate_x_dps",
    "rate_y_dps",
    "rate_z_dps",
    "acc_x_g",
    "acc_y_g",
    "acc_z_g",
    "temperature_c",
];

/// Write `rows` as CSV to the file `path`.
pub fn write_csv_file(path: &Path, rows: &[Row]) -> Result<(), CaptureError> {
    let error = |source| CaptureError::WriteCsv {
        path: path.to_path_buf(),
        source,
    };
    let file = File::create(path).map_err(|e| error(e.into()))?;
    write_csv(BufWriter::new(file), rows).map_err(error)
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_sensor::wt931::{Acceleration, Angles, AngularRate, HEADER, encode};
    use proptest::prelude::*;

    /// A generated stream and what a correct decoder must make of it.
    #[derive(Debug, Clone, Default)]
    struct Expected {
        bytes: Vec<u8>,
        /// (byte offset, frame) of every valid decodable frame.
        frames: Vec<(u64, Frame)>,
        bad: u64,
        ignored: u64,
        tail: u64,
    }

    impl Expected {
        fn frame(&mut self, frame: Frame) -> &mut Self {
            self.frames.push((self.bytes.len() as u64, frame));
            self.bytes.extend(frame.encode());
            self
        }

        /// Bytes that cannot start or hide a frame.
        fn noise(&mut self, noise: &[u8]) -> &mut Self {
            assert!(!noise.contains(&HEADER));
            self.bytes.extend(noise);
            self
        }

        /// A frame whose sum is wrong; it holds no other start byte, so the parser drops it
        /// whole and counts it once.
        fn bad(&mut self, frame: Frame) -> &mut Self {
            let mut bytes = frame.encode();
            bytes[10] = bytes[10].wrapping_add(1);
            assert!(!bytes[1..].contains(&HEADER), "{bytes:02X?}");
            self.bytes.extend(bytes);
            self.bad += 1;
            self
        }

        fn ignored(&mut self, frame_type: u8, data: [i16; 4]) -> &mut Self {
            self.bytes.extend(encode(frame_type, data));
            self.ignored += 1;
            self
        }

        /// The first `len` bytes of a frame, at the very end.
        fn truncated(&mut self, frame: Frame, len: usize) -> &mut Self {
            let bytes = frame.encode();
            assert!(!bytes[1..len].contains(&HEADER));
            self.bytes.extend(&bytes[..len]);
            self.tail = len as u64;
            self
        }

        fn check(&self, capture: &Capture) {
            let got: Vec<(u64, Frame)> = capture
                .rows
                .iter()
                .map(|r| (r.byte_offset, r.frame))
                .collect();
            assert_eq!(got, self.frames);
            let indexes: Vec<u64> = capture.rows.iter().map(|r| r.index).collect();
            assert_eq!(indexes, (0..self.frames.len() as u64).collect::<Vec<_>>());
            let s = capture.stats;
            assert_eq!(s.bytes, self.bytes.len() as u64);
            assert_eq!(s.frames, self.frames.len() as u64);
            assert_eq!(s.angles + s.angular_rates + s.accelerations, s.frames);
            assert_eq!(s.bad_frames, self.bad);
            assert_eq!(s.ignored_frames, self.ignored);
            assert_eq!(s.pending_bytes, self.tail);
        }
    }

    fn angles(raw: [i16; 3], version: i16) -> Frame {
        Frame::Angles(Angles { raw, version })
    }

    fn rate(raw: [i16; 3]) -> Frame {
        Frame::AngularRate(AngularRate { raw, extra_raw: 0 })
    }

    fn acc(raw: [i16; 3], temperature_raw: i16) -> Frame {
        Frame::Acceleration(Acceleration {
            raw,
            temperature_raw,
        })
    }

    fn bench_stream() -> Expected {
        let mut e = Expected::default();
        e.noise(&[0x00, 0xFF, 0x13, 0x37])
            .frame(angles([2048, -8192, 1], 0x1234))
            .frame(rate([100, -200, 300]))
            .frame(acc([0, 0, 2048], 2512))
            .bad(angles([1, 2, 3], 4))
            .noise(&[0xAA; 7])
            .ignored(0x54, [9, 9, 9, 9])
            .frame(angles([-1, 0, 1], 0x1234))
            .bad(acc([10, 20, 30], 2500))
            .frame(angles([i16::MIN, i16::MAX, 0], 0x1234))
            .truncated(angles([5, 6, 7], 8), 6);
        e
    }

    #[test]
    fn a_noisy_stream_decodes_every_valid_frame_and_counts_the_rest() {
        let e = bench_stream();
        e.check(&decode_reader(e.bytes.as_slice()).unwrap());
    }

    #[test]
    fn a_split_at_every_byte_boundary_changes_nothing() {
        let e = bench_stream();
        let whole = decode_reader(e.bytes.as_slice()).unwrap();
        for cut in 0..=e.bytes.len() {
            let mut decoder = Decoder::new();
            let mut rows = Vec::new();
            decoder.push(&e.bytes[..cut], None, &mut rows);
            decoder.push(&e.bytes[cut..], None, &mut rows);
            let split = Capture {
                rows,
                stats: decoder.stats(),
            };
            assert_eq!(split, whole, "cut at byte {cut}");
        }
    }

    #[test]
    fn one_byte_per_read_changes_nothing() {
        let e = bench_stream();
        let mut decoder = Decoder::new();
        let mut rows = Vec::new();
        for b in &e.bytes {
            decoder.push(std::slice::from_ref(b), None, &mut rows);
        }
        e.check(&Capture {
            rows,
            stats: decoder.stats(),
        });
    }

    #[test]
    fn the_csv_has_the_header_and_one_exact_line_per_frame() {
        let e = bench_stream();
        let capture = decode_reader(e.bytes.as_slice()).unwrap();
        let mut out = Vec::new();
        write_csv(&mut out, &capture.rows).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], CSV_HEADER.join(","));
        assert_eq!(lines.len(), 1 + e.frames.len());
        assert_eq!(
            lines[1],
            "0,4,,angles,2048,-8192,1,4660,11.25,-45.0,0.0054931640625,4660,,,,,,,"
        );
        assert_eq!(
            lines[2],
            "1,15,,angular_rate,100,-200,300,0,,,,,6.103515625,-12.20703125,18.310546875,,,,"
        );
        assert_eq!(
            lines[3],
            "2,26,,acceleration,0,0,2048,2512,,,,,,,,0.0,0.0,1.0,25.12"
        );
        let mut empty = Vec::new();
        write_csv(&mut empty, &[]).unwrap();
        assert_eq!(
            String::from_utf8(empty).unwrap().trim_end(),
            CSV_HEADER.join(",")
        );
    }

    #[test]
    fn a_missing_file_is_named() {
        let err = decode_file(Path::new("/nonexistent/frsba/capture.bin")).unwrap_err();
        assert_eq!(
            err.to_string(),
            "/nonexistent/frsba/capture.bin: cannot read"
        );
        let os = std::error::Error::source(&err).unwrap().to_string();
        assert!(os.contains("No such file"), "{os}");
    }

    /// One piece of a random stream.
    #[derive(Debug, Clone)]
    enum Piece {
        Frame(Frame),
        Noise(Vec<u8>),
        Bad(Frame, u8),
    }

    fn frame_strategy() -> impl Strategy<Value = Frame> {
        (0u8..3, any::<[i16; 4]>()).prop_map(|(t, [a, b, c, d])| match t {
            0 => acc([a, b, c], d),
            1 => rate([a, b, c]),
            _ => angles([a, b, c], d),
        })
    }

    fn piece_strategy() -> impl Strategy<Value = Piece> {
        prop_oneof![
            4 => frame_strategy().prop_map(Piece::Frame),
            1 => proptest::collection::vec(any::<u8>().prop_filter("no start byte", |b| *b != HEADER), 1..24)
                .prop_map(Piece::Noise),
            1 => (frame_strategy(), 1u8..=255).prop_map(|(f, d)| Piece::Bad(f, d)),
        ]
    }

    proptest! {
        /// Random frames, noise and bad sums, cut into random reads: exactly the valid frames
        /// at their offsets, every bad one counted once, no frame invented.
        #[test]
        fn random_streams_in_random_chunks_decode_exactly(
            pieces in proptest::collection::vec(piece_strategy(), 0..60),
            cuts in proptest::collection::vec(1usize..40, 0..200),
            tail in (frame_strategy(), 1usize..FRAME_LEN),
        ) {
            let mut e = Expected::default();
            for piece in &pieces {
                match piece {
                    Piece::Frame(f) => { e.frame(*f); }
                    Piece::Noise(n) => { e.noise(n); }
                    Piece::Bad(f, delta) => {
                        let mut bytes = f.encode();
                        bytes[10] = bytes[10].wrapping_add(*delta);
                        // A bad frame with a start byte inside would resynchronize there:
                        // what it then decodes depends on the bytes that follow, so such
                        // frames are left to the sensor crate's own tests.
                        if !bytes[1..].contains(&HEADER) {
                            e.bytes.extend(bytes);
                            e.bad += 1;
                        }
                    }
                }
            }
            let (frame, len) = tail;
            if !frame.encode()[1..len].contains(&HEADER) {
                e.truncated(frame, len);
            }
            // Valid frames may hold 0x55 in their data: they must still decode, since the
            // parser only looks for a start byte between frames.
            let mut decoder = Decoder::new();
            let mut rows = Vec::new();
            let mut rest = e.bytes.as_slice();
            for cut in cuts.iter().cycle().take(e.bytes.len()) {
                if rest.is_empty() { break; }
                let (chunk, after) = rest.split_at((*cut).min(rest.len()));
                decoder.push(chunk, None, &mut rows);
                rest = after;
            }
            decoder.push(rest, None, &mut rows);
            e.check(&Capture { rows, stats: decoder.stats() });
        }

        /// Any corruption, start bytes inside bad frames included (where the parser
        /// resynchronizes mid-frame): each row's frame is the very bytes at its offset, the
        /// rows are in stream order without overlap, and every byte is accounted for.
        #[test]
        fn rows_are_the_bytes_at_their_offsets_whatever_the_corruption(
            frames in proptest::collection::vec(frame_strategy(), 0..40),
            flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..30),
            inserts in proptest::collection::vec((any::<prop::sample::Index>(), prop_oneof![Just(HEADER), any::<u8>()]), 0..30),
            cut in 1usize..64,
        ) {
            let mut bytes: Vec<u8> = frames.iter().flat_map(|f| f.encode()).collect();
            for (at, value) in inserts {
                let at = at.index(bytes.len() + 1);
                bytes.insert(at, value);
            }
            if !bytes.is_empty() {
                for (at, value) in flips {
                    let at = at.index(bytes.len());
                    bytes[at] = value;
                }
            }
            let mut decoder = Decoder::new();
            let mut rows = Vec::new();
            for chunk in bytes.chunks(cut) {
                decoder.push(chunk, None, &mut rows);
            }
            let mut next_free = 0u64;
            for row in &rows {
                let at = row.byte_offset as usize;
                let encoded = row.frame.encode();
                prop_assert_eq!(&bytes[at..at + FRAME_LEN], encoded.as_slice());
                prop_assert!(row.byte_offset >= next_free, "{:?} overlaps", row);
                next_free = row.byte_offset + FRAME_LEN as u64;
            }
            let s = decoder.stats();
            prop_assert_eq!(s.frames, rows.len() as u64);
            prop_assert!(s.pending_bytes < FRAME_LEN as u64);
            prop_assert_eq!(
                s.bytes,
                s.skipped_bytes + FRAME_LEN as u64 * (s.frames + s.ignored_frames) + s.pending_bytes
            );
        }
    }
}
