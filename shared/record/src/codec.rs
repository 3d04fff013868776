//! CDR (little-endian, with the encapsulation header) for the wire samples, through the `cdr`
//! crate and the samples' serde derives; the log line ([`LogSample`]) as ROS 2's
//! `rcl_interfaces/msg/Log` ([`encode_log_into`], [`decode_log`]).

use frsba_wire::{
    CoilSample, CommandSample, EpisodeSample, FitSample, Header, LogSample, MeasurementSample,
    RawSample, TruthSample, WireSample,
};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// How a sample becomes its channel's message: the data topics are their wire struct as it is
/// (serde), the log line is the standard ROS 2 message ([`encode_log_into`]).
pub trait Recordable: WireSample {
    /// Write the message into `buf` (cleared first).
    fn encode_message(&self, buf: &mut Vec<u8>) -> Result<(), cdr::Error> {
        encode_into(self, buf)
    }
}

impl Recordable for EpisodeSample {}
impl Recordable for RawSample {}
impl Recordable for TruthSample {}
impl Recordable for MeasurementSample {}
impl Recordable for CommandSample {}
impl Recordable for CoilSample {}
impl Recordable for FitSample {}

impl Recordable for LogSample {
    fn encode_message(&self, buf: &mut Vec<u8>) -> Result<(), cdr::Error> {
        encode_log_into(self, buf)
    }
}

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
struct RosTime {
    sec: i32,
    nanosec: u32,
}

/// `rcl_interfaces/msg/Log` as written (borrowing the text).
#[derive(Serialize)]
struct RosLogRef<'a> {
    stamp: RosTime,
    level: u8,
    name: &'a str,
    msg: &'a str,
    file: &'a str,
    function: &'a str,
    line: u32,
}

/// `rcl_interfaces/msg/Log` as read.
#[derive(Deserialize)]
struct RosLog {
    stamp: RosTime,
    level: u8,
    name: String,
    msg: String,
    // Empty from frsba; read so that the message is checked whole.
    _file: String,
    _function: String,
    _line: u32,
}

/// `ns` since the epoch as a ROS time (seconds saturate at `i32::MAX`, in 2038).
fn ros_time(ns: u64) -> RosTime {
    RosTime {
        sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
        nanosec: (ns % 1_000_000_000) as u32,
    }
}

/// A log line as `rcl_interfaces/msg/Log` into `buf` (cleared first): `stamp` = `wall_ns`,
/// `level`, `name` = the process, `msg` = the text; `file` and `function` empty, `line` 0.
/// The header has no place in that message: `stamp_ns` and `pub_seq` go into the MCAP
/// message's publish time and sequence (as for every channel), the episode and the line's own
/// count are not recorded.
pub fn encode_log_into(line: &LogSample, buf: &mut Vec<u8>) -> Result<(), cdr::Error> {
    encode_into(
        &RosLogRef {
            stamp: ros_time(line.wall_ns),
            level: line.level,
            name: line.name(),
            msg: line.msg(),
            file: "",
            function: "",
            line: 0,
        },
        buf,
    )
}

/// A log line back from its `rcl_interfaces/msg/Log` message and the MCAP message's
/// `publish_time` (the header's `stamp_ns`) and `sequence` (its `pub_seq`); the episode and
/// `seq` it does not carry are 0.
pub fn decode_log(bytes: &[u8], publish_time: u64, sequence: u32) -> Result<LogSample, cdr::Error> {
    let m: RosLog = decode(bytes)?;
    let wall_ns = u64::try_from(m.stamp.sec).unwrap_or(0) * 1_000_000_000
        + u64::from(m.stamp.nanosec.min(999_999_999));
    let mut line = LogSample {
        header: Header {
            stamp_ns: publish_time,
            pub_seq: u64::from(sequence),
            ..Header::default()
        },
        wall_ns,
        level: m.level,
        ..LogSample::default()
    };
    line.set_name(&m.name);
    line.set_msg(&m.msg);
    Ok(line)
}

/// The bytes of one message.
pub fn encode<T: Serialize>(value: &T) -> Result<Vec<u8>, cdr::Error> {
    cdr::serialize::<_, _, cdr::CdrLe>(value, cdr::Infinite)
}

/// Write one message into `buf` (cleared first), reusing its allocation.
pub fn encode_into<T: Serialize>(value: &T, buf: &mut Vec<u8>) -> Result<(), cdr::Error> {
    buf.clear();
    cdr::serialize_into::<_, _, _, cdr::CdrLe>(buf, value, cdr::Infinite)
}

/// A message back.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, cdr::Error> {
    cdr::deserialize(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_survive_the_round_trip_bit_for_bit() {
        let mut c = CommandSample {
            header: Header {
                seq: 7,
                sample_time_ns: 35_000_000,
                episode: 3,
                source_id: 3,
                source_pid: 99,
                stamp_ns: 123_456_789,
                pub_seq: 6,
            },
            measurement_seq: 7,
            duty: [0.25, f64::MIN_POSITIVE],
            desired_pressure_kpa: 41.123_456_789_012_34,
            gamma_hat: [1.0, -2.5, 3e-300, 4.0, 5.0],
            reference: [10.0, 1.0, -0.1, 0.01],
            mode: 2,
            ..CommandSample::default()
        };
        c.s1 = -0.0;
        let back: CommandSample = decode(&encode(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        assert!(back.s1.is_sign_negative());

        let mut coils = CoilSample::default();
        coils.edge_time_s[1][7] = 0.0123;
        coils.edge_on[1][7] = 1;
        coils.n_edges = [0, 8];
        let back: CoilSample = decode(&encode(&coils).unwrap()).unwrap();
        assert_eq!(back, coils);

        let mut e = EpisodeSample::default();
        e.set_trajectory_name("T3");
        e.model.gamma_max = [9.0; 5];
        let back: EpisodeSample = decode(&encode(&e).unwrap()).unwrap();
        assert_eq!(back.trajectory_name(), "T3");
        assert_eq!(back, e);
    }

    #[test]
    fn the_encoding_is_little_endian_cdr_with_its_header() {
        let bytes = encode(&Header {
            seq: 1,
            ..Header::default()
        })
        .unwrap();
        // Encapsulation CDR_LE, options 0; then seq = 1 as u64 LE.
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(&bytes[4..12], &1u64.to_le_bytes());
        let mut buf = vec![9; 3];
        encode_into(&Header::default(), &mut buf).unwrap();
        assert_eq!(buf.len(), bytes.len());
    }

    fn log_line() -> LogSample {
        let mut line = LogSample {
            header: Header {
                seq: 4,
                episode: 3,
                stamp_ns: 987_654_321,
                pub_seq: 11,
                ..Header::default()
            },
            wall_ns: 1_760_000_000_123_456_789,
            level: frsba_wire::log_level::WARN,
            ..LogSample::default()
        };
        line.set_name("controller");
        line.set_msg("restarted: resuming at sample 100 k=100 — µ");
        line
    }

    #[test]
    fn a_log_line_survives_the_round_trip_as_rcl_interfaces_log() {
        let line = log_line();
        let mut buf = Vec::new();
        line.encode_message(&mut buf).unwrap();
        let back = decode_log(&buf, line.header.stamp_ns, line.header.pub_seq as u32).unwrap();
        assert_eq!(back.wall_ns, line.wall_ns);
        assert_eq!(back.level, 30);
        assert_eq!(back.name(), "controller");
        assert_eq!(back.msg(), line.msg());
        assert_eq!(back.header.stamp_ns, line.header.stamp_ns);
        assert_eq!(back.header.pub_seq, 11);
        // Not in the ROS message: the episode and the line's count.
        assert_eq!((back.header.episode, back.header.seq), (0, 0));
        // The bytes are the ROS 2 message: stamp (int32 sec, uint32 nanosec), level, then
        // CDR strings (uint32 length with the NUL, the bytes, the NUL), two empty strings and
        // the line number, each aligned to its size from the payload's start.
        let body = &buf[4..];
        assert_eq!(&body[..4], &1_760_000_000i32.to_le_bytes());
        assert_eq!(&body[4..8], &123_456_789u32.to_le_bytes());
        assert_eq!(body[8], 30);
        assert_eq!(&body[12..16], &11u32.to_le_bytes());
        assert_eq!(&body[16..27], b"controller\0");
        let msg_len = line.msg().len() + 1;
        let at = 28 + 4 + msg_len;
        assert_eq!(&body[28..32], &(msg_len as u32).to_le_bytes());
        let at = at.div_ceil(4) * 4;
        // file "", function "" (length 1: the NUL), line 0.
        assert_eq!(&body[at..at + 5], &[1, 0, 0, 0, 0]);
        let at = (at + 5).div_ceil(4) * 4;
        assert_eq!(&body[at..at + 5], &[1, 0, 0, 0, 0]);
        let at = (at + 5).div_ceil(4) * 4;
        assert_eq!(&body[at..], &0u32.to_le_bytes());
        // Cut short: an error.
        assert!(decode_log(&buf[..buf.len() - 5], 0, 0).is_err());
    }

    #[test]
    fn a_log_stamp_out_of_the_ros_range_saturates() {
        assert_eq!(ros_time(u64::MAX).sec, i32::MAX);
        assert_eq!(ros_time(1_500_000_000).nanosec, 500_000_000);
    }

    #[test]
    fn a_short_message_is_an_error_not_a_guess() {
        let bytes = encode(&CommandSample::default()).unwrap();
        assert!(decode::<CommandSample>(&bytes[..bytes.len() - 9]).is_err());
    }
}
