//! Byte-level and token-level mutations.
//!
//! Byte-level ones are what damage does to a file on disk or a serial line: flipped bits, bytes
//! inserted or lost, blocks of zeros or 0xFF (a bad sector, an erased flash page), a file cut
//! short, two files spliced. Length fields get their own mutation, because a length is where a
//! reader decides how much to allocate: [`tamper_length`] writes the values that break readers
//! (0, all ones, just past the end, the top bit) at an offset the target knows to be one.
//! Text formats get [`token_mutation`]: whole lines and tokens moved, doubled, replaced by
//! values that stress a parser (deep nesting, huge numbers, NaN, stray quotes).

use crate::rng::Rng;

/// Values that break length checks, for a field of `width` bytes with `left` bytes after it.
fn interesting_length(rng: &mut Rng, width: usize, left: u64) -> u64 {
    let max = if width >= 8 {
        u64::MAX
    } else {
        (1u64 << (8 * width)) - 1
    };
    let v = match rng.below(9) {
        0 => 0,
        1 => max,
        2 => max >> 1,
        3 => (max >> 1) + 1,
        4 => left + 1,
        5 => left.saturating_add(rng.below(4096) as u64),
        6 => left.saturating_sub(rng.below(16) as u64),
        7 => 1 << rng.below(8 * width),
        _ => rng.next_u64(),
    };
    v & max
}

/// Overwrite the little-endian length field of `width` bytes at `at` (if it fits).
pub fn tamper_length(data: &mut [u8], at: usize, width: usize, rng: &mut Rng) {
    if at + width > data.len() || width > 8 {
        return;
    }
    let left = (data.len() - at - width) as u64;
    let v = interesting_length(rng, width, left).to_le_bytes();
    data[at..at + width].copy_from_slice(&v[..width]);
}

/// One random byte-level mutation of `data`, drawing splice material from `other`.
pub fn byte_mutation(data: &mut Vec<u8>, other: &[u8], rng: &mut Rng) {
    let n = data.len();
    match rng.below(11) {
        // A few flipped bits.
        0 | 1 => {
            for _ in 0..1 + rng.below(8) {
                if n > 0 {
                    let i = rng.below(n);
                    data[i] ^= 1 << rng.below(8);
                }
            }
        }
        // One byte set to a boundary value.
        2 => {
            if n > 0 {
                let i = rng.below(n);
                data[i] = *rng.pick(&[0x00, 0x01, 0x7F, 0x80, 0xFF, b'\n', b'"', b'\\']);
            }
        }
        // Bytes inserted.
        3 => {
            let at = rng.below(n + 1);
            let k = 1 + rng.below(16);
            let bytes: Vec<u8> = (0..k).map(|_| rng.byte()).collect();
            data.splice(at..at, bytes);
        }
        // Bytes lost.
        4 => {
            if n > 0 {
                let at = rng.below(n);
                let k = (1 + rng.below(64)).min(n - at);
                data.drain(at..at + k);
            }
        }
        // A block of zeros or of 0xFF, up to 4 KiB.
        5 | 6 => {
            if n > 0 {
                let at = rng.below(n);
                let k = (1 + rng.below(4096)).min(n - at);
                let fill = if rng.one_in(2) { 0x00 } else { 0xFF };
                data[at..at + k].fill(fill);
            }
        }
        // A length-like value anywhere.
        7 => {
            if n >= 8 {
                let width = *rng.pick(&[2usize, 4, 8]);
                let at = rng.below(n - width + 1);
                tamper_length(data, at, width, rng);
            }
        }
        // Cut short.
        8 => {
            let keep = rng.below(n + 1);
            data.truncate(keep);
        }
        // A stretch of another input spliced in (or over).
        9 => {
            if !other.is_empty() {
                let from = rng.below(other.len());
                let k = (1 + rng.below(1024)).min(other.len() - from);
                let at = rng.below(n + 1);
                let piece = other[from..from + k].to_vec();
                if rng.one_in(2) {
                    data.splice(at..at, piece);
                } else {
                    let end = (at + k).min(n);
                    data.splice(at..end, piece);
                }
            }
        }
        // A stretch of itself repeated.
        _ => {
            if n > 0 {
                let from = rng.below(n);
                let k = (1 + rng.below(256)).min(n - from);
                let piece = data[from..from + k].to_vec();
                let at = rng.below(n + 1);
                data.splice(at..at, piece);
            }
        }
    }
}

/// Tokens that stress text parsers: numbers at the edges of f64 and i64, special floats,
/// quoting, nesting, and the structure characters of TOML, YAML and CSV.
const TEXT_TOKENS: &[&str] = &[
    "0",
    "-0",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "NaN",
    "9223372036854775808",
    "-9223372036854775809",
    "0x7fffffff",
    "1_000",
    "\"",
    "'",
    "\"\"\"",
    "\\",
    "\\u{0}",
    "#",
    "=",
    ",",
    ":",
    "- ",
    "[",
    "]",
    "{",
    "}",
    "[[",
    "]]",
    "&a",
    "*a",
    "<<: *a",
    "!!str",
    "~",
    "null",
    "true",
    "false",
    "\t",
    "\r\n",
    "\n",
    " ",
    "${",
    "${X:-",
    "}",
    "\u{feff}",
    "é",
    "\u{0}",
    "2026-12-16T00:00:00Z",
];

/// One token-level mutation of UTF-8-ish text: lines doubled, dropped or swapped, a token
/// replaced or inserted, nesting deepened, a number's digits changed.
pub fn token_mutation(data: &mut Vec<u8>, other: &[u8], rng: &mut Rng) {
    let lines =
        |d: &[u8]| -> Vec<Vec<u8>> { d.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect() };
    let mut ls = lines(data);
    let n = ls.len();
    match rng.below(8) {
        0 => {
            let i = rng.below(n);
            let l = ls[i].clone();
            ls.insert(rng.below(n + 1), l);
        }
        1 => {
            if n > 1 {
                ls.remove(rng.below(n));
            }
        }
        2 => {
            let (i, j) = (rng.below(n), rng.below(n));
            ls.swap(i, j);
        }
        3 => {
            // A line from another input.
            let o = lines(other);
            if !o.is_empty() {
                let l = o[rng.below(o.len())].clone();
                ls.insert(rng.below(n + 1), l);
            }
        }
        4 => {
            // Deep nesting: a parser must refuse it, not overflow its stack.
            let depth = 1 + rng.below(20_000);
            let (open, close) = *rng.pick(&[("[", "]"), ("{", "}"), ("- ", ""), ("a.", "b")]);
            let i = rng.below(n);
            let mut l = ls[i].clone();
            let at = rng.below(l.len() + 1);
            let mut nest = open.repeat(depth).into_bytes();
            nest.extend(
                close
                    .repeat(if rng.one_in(2) { depth } else { 0 })
                    .as_bytes(),
            );
            l.splice(at..at, nest);
            ls[i] = l;
        }
        5 => {
            // Indentation changed (YAML structure).
            let i = rng.below(n);
            if rng.one_in(2) {
                let k = 1 + rng.below(4);
                ls[i].splice(0..0, std::iter::repeat_n(b' ', k));
            } else {
                let k = ls[i].iter().take_while(|&&b| b == b' ').count();
                ls[i].drain(..k.min(1 + rng.below(4)));
            }
        }
        _ => {
            // A token replaced or inserted at a token boundary of a random line.
            let i = rng.below(n);
            let l = &mut ls[i];
            let token = rng.pick(TEXT_TOKENS).as_bytes().to_vec();
            let bounds: Vec<usize> = (0..=l.len())
                .filter(|&k| {
                    k == 0
                        || k == l.len()
                        || !l[k - 1].is_ascii_alphanumeric()
                        || !l[k].is_ascii_alphanumeric()
                })
                .collect();
            let a = *rng.pick(&bounds);
            let b = if rng.one_in(2) {
                a
            } else {
                let later: Vec<usize> = bounds.iter().copied().filter(|&k| k >= a).collect();
                *rng.pick(&later)
            };
            l.splice(a..b, token);
        }
    }
    *data = ls.join(&b'\n');
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn mutations_change_inputs_and_never_index_out_of_bounds() {
        let mut rng = Rng::new(3);
        let seed = b"[timing]\nsample_hz = 200.0\ncarrier_hz = 60.0\n".to_vec();
        let mut changed = 0;
        for i in 0..20_000 {
            let mut d = if i % 50 == 0 {
                Vec::new()
            } else {
                seed.clone()
            };
            if i % 2 == 0 {
                byte_mutation(&mut d, &seed, &mut rng);
            } else {
                token_mutation(&mut d, &seed, &mut rng);
            }
            changed += usize::from(d != seed);
        }
        assert!(changed > 15_000, "{changed}");
    }

    #[test]
    fn a_tampered_length_is_one_of_the_values_that_break_readers() {
        let mut rng = Rng::new(1);
        let mut seen_max = false;
        for _ in 0..200 {
            let mut d = vec![0u8; 16];
            tamper_length(&mut d, 4, 4, &mut rng);
            seen_max |= d[4..8] == [0xFF; 4];
            assert_eq!(&d[..4], &[0; 4]);
            assert_eq!(&d[8..], &[0; 8]);
        }
        assert!(seen_max);
    }
}
