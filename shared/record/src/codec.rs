//! CDR (little-endian, with the encapsulation header) for the wire samples, through the `cdr`
//! crate and the samples' serde derives.

use serde::Serialize;
use serde::de::DeserializeOwned;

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
    use frsba_wire::{CoilSample, CommandSample, EpisodeSample, Header};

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

    #[test]
    fn a_short_message_is_an_error_not_a_guess() {
        let bytes = encode(&CommandSample::default()).unwrap();
        assert!(decode::<CommandSample>(&bytes[..bytes.len() - 9]).is_err());
    }
}
