//! Wit-Motion WT931 serial protocol (SPEC §9), for the real-hardware backend.
//!
//! The device streams 11-byte frames `0x55, TYPE, D0..D7, SUM`, where the data are four
//! little-endian i16 and SUM is the low byte of the sum of the first ten bytes. A UART
//! stream can start mid-frame or lose bytes, so [`Parser`] is a byte-at-a-time state machine:
//! it waits for 0x55, collects 11 bytes, checks the sum, and on a bad sum resynchronizes on
//! the next 0x55 *inside* the rejected bytes (a real frame may start there). It never
//! allocates and never panics, whatever it is fed (a property test checks this).

use serde::{Deserialize, Serialize};

use crate::readings::ANGLE_DEG_PER_COUNT;

/// Frame length, bytes.
pub const FRAME_LEN: usize = 11;
/// Start byte of every frame.
pub const HEADER: u8 = 0x55;
/// TYPE of an acceleration frame.
pub const TYPE_ACCELERATION: u8 = 0x51;
/// TYPE of an angular-rate frame.
pub const TYPE_ANGULAR_RATE: u8 = 0x52;
/// TYPE of an angle frame.
pub const TYPE_ANGLES: u8 = 0x53;

/// Acceleration: `raw / 32768 · 16` g per axis; the fourth word is the temperature
/// (`raw / 100` °C).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Acceleration {
    pub raw: [i16; 3],
    pub temperature_raw: i16,
}

impl Acceleration {
    /// Acceleration per axis, g.
    pub fn g(&self) -> [f64; 3] {
        self.raw.map(|r| f64::from(r) / 32768.0 * 16.0)
    }
}

/// Angular rate: `raw / 32768 · 2000` deg/s per axis; the fourth word is device-specific
/// (temperature or supply voltage, by firmware).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AngularRate {
    pub raw: [i16; 3],
    pub extra_raw: i16,
}

impl AngularRate {
    /// Angular rate per axis, deg/s.
    pub fn dps(&self) -> [f64; 3] {
        self.raw.map(|r| f64::from(r) / 32768.0 * 2000.0)
    }
}

/// Angles roll, pitch, yaw: `raw / 32768 · 180` deg; the fourth word is the firmware
/// version.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Angles {
    pub raw: [i16; 3],
    pub version: i16,
}

impl Angles {
    /// Roll, pitch, yaw, deg.
    pub fn deg(&self) -> [f64; 3] {
        self.raw.map(|r| f64::from(r) * ANGLE_DEG_PER_COUNT)
    }

    /// Raw counts of one axis: what goes into [`crate::RawReadings::angle_counts`].
    pub fn counts(&self, axis: Axis) -> i16 {
        self.raw[axis as usize]
    }
}

/// Which inclinometer axis is the bending angle (hardware config).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    Roll = 0,
    Pitch = 1,
    Yaw = 2,
}

/// A decoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    Acceleration(Acceleration),
    AngularRate(AngularRate),
    Angles(Angles),
}

impl Frame {
    /// The frame's TYPE byte.
    pub fn type_code(&self) -> u8 {
        match self {
            Frame::Acceleration(_) => TYPE_ACCELERATION,
            Frame::AngularRate(_) => TYPE_ANGULAR_RATE,
            Frame::Angles(_) => TYPE_ANGLES,
        }
    }

    /// The four data words as they travel (the fourth is temperature, extra or version).
    pub fn words(&self) -> [i16; 4] {
        match *self {
            Frame::Acceleration(a) => [a.raw[0], a.raw[1], a.raw[2], a.temperature_raw],
            Frame::AngularRate(r) => [r.raw[0], r.raw[1], r.raw[2], r.extra_raw],
            Frame::Angles(a) => [a.raw[0], a.raw[1], a.raw[2], a.version],
        }
    }

    /// The 11 bytes the device sends for this frame: what an emulated device writes, so a
    /// test compares decoded frames with the very values it generated.
    pub fn encode(&self) -> [u8; FRAME_LEN] {
        encode(self.type_code(), self.words())
    }
}

/// What the parser has seen so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ParserStats {
    /// Frames with a good checksum and a decoded type.
    pub frames: u64,
    /// Frames rejected for a bad checksum.
    pub bad_frames: u64,
    /// Frames with a good checksum but a type this parser does not decode (0x50, 0x54, …).
    pub ignored_frames: u64,
    /// Bytes dropped while looking for a start byte.
    pub skipped_bytes: u64,
}

/// Streaming WT931 frame parser.
#[derive(Debug, Clone, Default)]
pub struct Parser {
    buf: [u8; FRAME_LEN],
    len: usize,
    stats: ParserStats,
}

/// Low byte of the sum of the first ten bytes.
pub fn checksum(bytes: &[u8]) -> u8 {
    bytes
        .iter()
        .take(FRAME_LEN - 1)
        .fold(0u8, |acc, &b| acc.wrapping_add(b))
}

/// Build a valid frame (for tests and for a simulated serial stream).
pub fn encode(frame_type: u8, data: [i16; 4]) -> [u8; FRAME_LEN] {
    let mut out = [0u8; FRAME_LEN];
    out[0] = HEADER;
    out[1] = frame_type;
    for (i, word) in data.iter().enumerate() {
        let [lo, hi] = word.to_le_bytes();
        out[2 + 2 * i] = lo;
        out[3 + 2 * i] = hi;
    }
    out[FRAME_LEN - 1] = checksum(&out);
    out
}

impl Parser {
    pub fn new() -> Self {
        Self::default()
    }

    /// Counters of good, bad and ignored frames and skipped bytes.
    pub fn stats(&self) -> ParserStats {
        self.stats
    }

    /// Feed one byte; returns a frame when this byte completes a valid one.
    pub fn push(&mut self, byte: u8) -> Option<Frame> {
        if self.len == 0 && byte != HEADER {
            self.stats.skipped_bytes += 1;
            return None;
        }
        self.buf[self.len] = byte;
        self.len += 1;
        if self.len < FRAME_LEN {
            return None;
        }
        if checksum(&self.buf) != self.buf[FRAME_LEN - 1] {
            self.stats.bad_frames += 1;
            self.resync();
            return None;
        }
        self.len = 0;
        let d = |i: usize| i16::from_le_bytes([self.buf[2 + 2 * i], self.buf[3 + 2 * i]]);
        let raw = [d(0), d(1), d(2)];
        let frame = match self.buf[1] {
            TYPE_ACCELERATION => Frame::Acceleration(Acceleration {
                raw,
                temperature_raw: d(3),
            }),
            TYPE_ANGULAR_RATE => Frame::AngularRate(AngularRate {
                raw,
                extra_raw: d(3),
            }),
            TYPE_ANGLES => Frame::Angles(Angles { raw, version: d(3) }),
            _ => {
                self.stats.ignored_frames += 1;
                return None;
            }
        };
        self.stats.frames += 1;
        Some(frame)
    }

    /// After a bad checksum: keep the bytes from the next start byte after the rejected
    /// one (it may begin a real frame), drop the rest.
    fn resync(&mut self) {
        let next = self.buf[1..].iter().position(|&b| b == HEADER);
        match next {
            Some(p) => {
                let start = p + 1;
                self.stats.skipped_bytes += start as u64;
                self.buf.copy_within(start.., 0);
                self.len = FRAME_LEN - start;
            }
            None => {
                self.stats.skipped_bytes += FRAME_LEN as u64;
                self.len = 0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn feed(parser: &mut Parser, bytes: &[u8]) -> Vec<Frame> {
        bytes.iter().filter_map(|&b| parser.push(b)).collect()
    }

    #[test]
    fn decodes_a_hand_built_angle_frame() {
        // Roll 0x0800 = 2048 counts = 11.25°, pitch 0xE000 = −8192 = −45°, yaw 1, version 0x1234.
        let mut bytes = [
            0x55, 0x53, 0x00, 0x08, 0x00, 0xE0, 0x01, 0x00, 0x34, 0x12, 0x00,
        ];
        let sum: u32 = bytes[..10].iter().map(|&b| u32::from(b)).sum();
        bytes[10] = (sum & 0xFF) as u8;
        // 0x55+0x53+0x08+0xE0+0x01+0x34+0x12 = 0x1D7 → 0xD7.
        assert_eq!(bytes[10], 0xD7);
        assert_eq!(encode(0x53, [2048, -8192, 1, 0x1234]), bytes);
        let mut p = Parser::new();
        let frames = feed(&mut p, &bytes);
        assert_eq!(
            frames,
            vec![Frame::Angles(Angles {
                raw: [2048, -8192, 1],
                version: 0x1234
            })]
        );
        let Frame::Angles(a) = frames[0] else {
            unreachable!()
        };
        assert_eq!(a.deg(), [11.25, -45.0, 180.0 / 32768.0]);
        assert_eq!(a.counts(Axis::Pitch), -8192);
        assert_eq!(p.stats().frames, 1);
    }

    #[test]
    fn a_frame_encodes_to_what_the_parser_decodes() {
        let frames = [
            Frame::Acceleration(Acceleration {
                raw: [1, -2, 3],
                temperature_raw: 2512,
            }),
            Frame::AngularRate(AngularRate {
                raw: [i16::MIN, 0, i16::MAX],
                extra_raw: -1,
            }),
            Frame::Angles(Angles {
                raw: [2048, -8192, 1],
                version: 0x1234,
            }),
        ];
        let mut p = Parser::new();
        for frame in frames {
            assert_eq!(frame.encode(), encode(frame.type_code(), frame.words()));
            assert_eq!(feed(&mut p, &frame.encode()), vec![frame]);
        }
        assert_eq!(frames[2].encode()[10], 0xD7);
    }

    #[test]
    fn decodes_acceleration_and_rate_scales() {
        let mut p = Parser::new();
        let mut stream = Vec::new();
        stream.extend(encode(0x51, [2048, -2048, 16384, 2500]));
        stream.extend(encode(0x52, [16384, 0, -32768, 0]));
        let frames = feed(&mut p, &stream);
        let Frame::Acceleration(acc) = frames[0] else {
            panic!("{frames:?}")
        };
        // 2048/32768·16 = 1 g; 16384 → 8 g; temperature 25.00 °C.
        assert_eq!(acc.g(), [1.0, -1.0, 8.0]);
        assert_eq!(acc.temperature_raw, 2500);
        let Frame::AngularRate(rate) = frames[1] else {
            panic!("{frames:?}")
        };
        assert_eq!(rate.dps(), [1000.0, 0.0, -2000.0]);
    }

    #[test]
    fn corrupted_byte_is_counted_and_the_next_frame_recovered() {
        let good = encode(0x53, [100, 200, 300, 1]);
        let mut bad = good;
        bad[4] ^= 0x10;
        let mut p = Parser::new();
        let mut stream = Vec::new();
        stream.extend(bad);
        stream.extend(good);
        let frames = feed(&mut p, &stream);
        assert_eq!(frames.len(), 1);
        assert_eq!(p.stats().bad_frames, 1);
        assert_eq!(p.stats().frames, 1);
    }

    #[test]
    fn truncated_frame_then_a_real_one_resyncs_inside_the_rejected_bytes() {
        // The first frame lost its last 4 bytes: the real frame's header lands inside the
        // 11 bytes collected, the checksum fails, and the parser restarts from that header.
        let first = encode(0x53, [1, 2, 3, 4]);
        let second = encode(0x53, [-5, 6, -7, 8]);
        let mut stream = first[..7].to_vec();
        stream.extend(second);
        let mut p = Parser::new();
        let frames = feed(&mut p, &stream);
        assert_eq!(
            frames,
            vec![Frame::Angles(Angles {
                raw: [-5, 6, -7],
                version: 8
            })]
        );
        assert_eq!(p.stats().bad_frames, 1);
    }

    #[test]
    fn garbage_between_frames_and_unknown_types() {
        let mut stream = vec![0x00, 0xFF, 0x12];
        stream.extend(encode(0x51, [1, 1, 1, 1]));
        stream.extend([0xAA, 0x55, 0x01]); // a stray header among the garbage
        stream.extend(encode(0x54, [9, 9, 9, 9])); // magnetometer: valid, ignored
        stream.extend([0x13, 0x37]);
        stream.extend(encode(0x53, [7, 8, 9, 10]));
        stream.extend(encode(0x50, [0, 0, 0, 0])); // time: ignored
        stream.extend(encode(0x52, [3, 2, 1, 0]));
        let mut p = Parser::new();
        let frames = feed(&mut p, &stream);
        assert_eq!(frames.len(), 3, "{frames:?}");
        assert!(matches!(frames[0], Frame::Acceleration(_)));
        assert!(matches!(frames[1], Frame::Angles(a) if a.raw == [7, 8, 9]));
        assert!(matches!(frames[2], Frame::AngularRate(_)));
        let stats = p.stats();
        assert_eq!(stats.frames, 3);
        assert_eq!(stats.ignored_frames, 2);
        assert!(stats.bad_frames >= 1);
        assert!(stats.skipped_bytes >= 5);
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
            let mut p = Parser::new();
            let mut n = 0u64;
            for b in bytes {
                if p.push(b).is_some() {
                    n += 1;
                }
            }
            prop_assert_eq!(p.stats().frames, n);
        }

        #[test]
        fn frames_survive_header_free_garbage(
            frames in proptest::collection::vec(
                (prop_oneof![Just(0x51u8), Just(0x52u8), Just(0x53u8)], any::<[i16; 4]>()), 1..40),
            gaps in proptest::collection::vec(
                proptest::collection::vec(any::<u8>().prop_filter("no header", |b| *b != HEADER), 0..20), 40),
        ) {
            let mut stream = Vec::new();
            for (i, (t, data)) in frames.iter().enumerate() {
                stream.extend(&gaps[i]);
                stream.extend(encode(*t, *data));
            }
            let mut p = Parser::new();
            let decoded: Vec<(u8, [i16; 4])> = stream
                .iter()
                .filter_map(|&b| p.push(b))
                .map(|f| match f {
                    Frame::Acceleration(a) => (0x51, [a.raw[0], a.raw[1], a.raw[2], a.temperature_raw]),
                    Frame::AngularRate(r) => (0x52, [r.raw[0], r.raw[1], r.raw[2], r.extra_raw]),
                    Frame::Angles(a) => (0x53, [a.raw[0], a.raw[1], a.raw[2], a.version]),
                })
                .collect();
            prop_assert_eq!(decoded, frames);
            prop_assert_eq!(p.stats().bad_frames, 0);
        }
    }
}
