//! The WT931 serial frame parser (`frsba_sensor::wt931::Parser`): bytes from a UART, which can
//! start mid-frame, lose bytes or flip bits.
//!
//! Oracle beyond "no panic": every byte is accounted for — skipped, part of a decoded or
//! ignored frame, or still pending (fewer than one frame) — and the frames returned are the
//! frames counted; a clean stream of encoded frames decodes to exactly those frames.

use frsba_sensor::wt931::{
    FRAME_LEN, Frame, HEADER, Parser, TYPE_ACCELERATION, TYPE_ANGLES, TYPE_ANGULAR_RATE, encode,
};

use crate::harness::Target;
use crate::rng::Rng;

pub const TARGET: Target = Target {
    name: "wt931",
    seeds,
    run,
    mutate: Some(mutate),
    text: false,
    max_bytes: 1 << 14,
};

fn frame(rng: &mut Rng) -> [u8; FRAME_LEN] {
    let t = *rng.pick(&[
        TYPE_ACCELERATION,
        TYPE_ANGULAR_RATE,
        TYPE_ANGLES,
        0x50,
        0x54,
    ]);
    let w = |rng: &mut Rng| rng.next_u64() as i16;
    encode(t, [w(rng), w(rng), w(rng), w(rng)])
}

fn seeds() -> Vec<Vec<u8>> {
    let mut rng = Rng::new(931);
    let clean: Vec<u8> = (0..64).flat_map(|_| frame(&mut rng)).collect();
    // A stream that starts mid-frame, and one full of start bytes.
    let mid = clean[5..].to_vec();
    let headers: Vec<u8> = (0..40)
        .flat_map(|i| {
            if i % 3 == 0 {
                frame(&mut rng).to_vec()
            } else {
                vec![HEADER; 7]
            }
        })
        .collect();
    vec![clean, mid, headers]
}

/// Structure-aware: a valid frame spliced in, a checksum broken, a start byte inserted.
fn mutate(data: &mut Vec<u8>, _other: &[u8], rng: &mut Rng) {
    let at = rng.below(data.len() + 1);
    match rng.below(3) {
        0 => {
            let f = frame(rng);
            data.splice(at..at, f);
        }
        1 => {
            if let Some(i) = data.iter().skip(at).position(|&b| b == HEADER) {
                let sum = at + i + FRAME_LEN - 1;
                if sum < data.len() {
                    data[sum] = data[sum].wrapping_add(1 + rng.below(255) as u8);
                }
            }
        }
        _ => data.insert(at, HEADER),
    }
}

fn run(input: &[u8]) -> Result<String, String> {
    let mut p = Parser::new();
    let mut frames = 0u64;
    let mut kinds = [false; 3];
    for &b in input {
        if let Some(f) = p.push(b) {
            frames += 1;
            kinds[match f {
                Frame::Acceleration(_) => 0,
                Frame::AngularRate(_) => 1,
                Frame::Angles(_) => 2,
            }] = true;
        }
    }
    let s = p.stats();
    if s.frames != frames {
        return Err(format!("returned {frames} frames, counted {}", s.frames));
    }
    let accounted = s.skipped_bytes + FRAME_LEN as u64 * (s.frames + s.ignored_frames);
    let n = input.len() as u64;
    if accounted > n || accounted + (FRAME_LEN as u64 - 1) < n {
        return Err(format!(
            "{n} bytes in, {accounted} accounted for (skipped {}, {} frames, {} ignored, {} bad)",
            s.skipped_bytes, s.frames, s.ignored_frames, s.bad_frames
        ));
    }
    Ok(format!(
        "kinds {kinds:?} bad {} ignored {} skipped {}",
        s.bad_frames.min(3),
        s.ignored_frames.min(3),
        s.skipped_bytes.min(3)
    ))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn a_clean_stream_decodes_every_frame_and_the_oracle_accepts_it() {
        let mut rng = Rng::new(5);
        let frames: Vec<[u8; FRAME_LEN]> = (0..50)
            .map(|_| encode(TYPE_ANGLES, [rng.next_u64() as i16, 1, 2, 3]))
            .collect();
        let mut p = Parser::new();
        let got = frames.iter().flatten().filter_map(|&b| p.push(b)).count();
        assert_eq!(got, 50);
        let bytes: Vec<u8> = frames.concat();
        assert!(run(&bytes).is_ok());
        assert!(run(&bytes[3..]).is_ok());
    }
}
