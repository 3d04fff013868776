//! `frsba wt931` end to end: a captured stream generated here (noise, frames cut by the
//! decoder's reads, bad sums, a type not decoded, a truncated tail) decodes to a CSV holding
//! exactly the valid frames, with the counters printed to match; bad input is named.
//!
//! The frames are encoded here from the protocol's text (0x55, TYPE, four little-endian i16,
//! the low byte of the sum of the first ten bytes), not with the library under test.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::path::PathBuf;
use std::process::{Command, Output};

fn frsba(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_frsba"))
        .args(args)
        .output()
        .expect("run frsba")
}

struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("frsba-wt931-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn encode(frame_type: u8, words: [i16; 4]) -> [u8; 11] {
    let mut out = [0u8; 11];
    out[0] = 0x55;
    out[1] = frame_type;
    for (i, w) in words.iter().enumerate() {
        out[2 + 2 * i..4 + 2 * i].copy_from_slice(&w.to_le_bytes());
    }
    out[10] = out[..10].iter().fold(0u8, |s, b| s.wrapping_add(*b));
    out
}

/// A small deterministic generator (the test needs variety, not quality).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }

    fn word(&mut self) -> i16 {
        self.next() as u16 as i16
    }
}

/// The stream and what must come out of it.
struct Generated {
    bytes: Vec<u8>,
    /// (byte offset, type name, words) of every valid frame of a decoded type.
    frames: Vec<(usize, &'static str, [i16; 4])>,
    bad: u64,
    ignored: u64,
    noise: u64,
    tail: u64,
}

fn generate() -> Generated {
    let mut rng = Lcg(20_261_217);
    let mut g = Generated {
        bytes: Vec::new(),
        frames: Vec::new(),
        bad: 0,
        ignored: 0,
        noise: 0,
        tail: 0,
    };
    // Over 8 KiB, so frames straddle the decoder's read boundaries.
    while g.bytes.len() < 30_000 {
        let words = [rng.word(), rng.word(), rng.word(), rng.word()];
        let (code, name) = match rng.next() % 3 {
            0 => (0x51, "acceleration"),
            1 => (0x52, "angular_rate"),
            _ => (0x53, "angles"),
        };
        let frame = encode(code, words);
        match rng.next() % 10 {
            // Noise without a start byte: it cannot start a frame, so each byte is skipped.
            0 => {
                for _ in 0..1 + rng.next() % 9 {
                    let b = loop {
                        let b = rng.next() as u8;
                        if b != 0x55 {
                            break b;
                        }
                    };
                    g.bytes.push(b);
                    g.noise += 1;
                }
            }
            // A bad sum, on a frame with no other start byte (the parser drops it whole).
            1 if !frame[1..].contains(&0x55) && frame[10] != 0x54 => {
                let mut bad = frame;
                bad[10] = bad[10].wrapping_add(1);
                g.bytes.extend(bad);
                g.bad += 1;
            }
            // A magnetometer frame: a good sum, a type the parser does not decode.
            2 => {
                g.bytes.extend(encode(0x54, words));
                g.ignored += 1;
            }
            _ => {
                g.frames.push((g.bytes.len(), name, words));
                g.bytes.extend(frame);
            }
        }
    }
    // The capture ends inside a frame.
    g.bytes.extend(&encode(0x53, [1, 2, 3, 4])[..7]);
    g.tail = 7;
    g
}

fn line_value<'a>(stdout: &'a str, key: &str) -> &'a str {
    let line = stdout
        .lines()
        .find(|l| l.starts_with(&format!("{key}: ")))
        .unwrap_or_else(|| panic!("no `{key}:` line in {stdout}"));
    &line[key.len() + 2..]
}

#[test]
fn decode_writes_every_valid_frame_exactly_and_prints_matching_counters() {
    let dir = TempDir::new("decode");
    let g = generate();
    assert!(
        g.bad > 10 && g.ignored > 10 && g.noise > 10,
        "a stream with every case"
    );
    let input = dir.path("capture.bin");
    std::fs::write(&input, &g.bytes).unwrap();
    let csv = dir.path("frames.csv");
    let out = frsba(&[
        "wt931",
        "decode",
        input.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), g.frames.len());
    for (i, (row, (offset, name, words))) in rows.iter().zip(&g.frames).enumerate() {
        assert_eq!(row[col("index")], i.to_string());
        assert_eq!(row[col("byte_offset")], offset.to_string(), "row {i}");
        assert_eq!(row[col("arrival_ns")], "", "a file has no arrival times");
        assert_eq!(row[col("type")], *name, "row {i}");
        for (k, w) in words.iter().enumerate() {
            assert_eq!(row[col(&format!("raw{k}"))], w.to_string(), "row {i}");
        }
        let value = |c: &str| row[col(c)].parse::<f64>().unwrap();
        match *name {
            "angles" => {
                assert_eq!(value("roll_deg"), f64::from(words[0]) / 32768.0 * 180.0);
                assert_eq!(value("yaw_deg"), f64::from(words[2]) / 32768.0 * 180.0);
                assert_eq!(row[col("version")], words[3].to_string());
                assert_eq!(row[col("acc_x_g")], "");
            }
            "angular_rate" => {
                assert_eq!(value("rate_y_dps"), f64::from(words[1]) / 32768.0 * 2000.0);
                assert_eq!(row[col("roll_deg")], "");
            }
            _ => {
                assert_eq!(value("acc_z_g"), f64::from(words[2]) / 32768.0 * 16.0);
                assert_eq!(value("temperature_c"), f64::from(words[3]) / 100.0);
            }
        }
    }

    let count = |name: &str| g.frames.iter().filter(|f| f.1 == name).count();
    assert_eq!(line_value(&stdout, "bytes"), g.bytes.len().to_string());
    assert_eq!(
        line_value(&stdout, "frames"),
        format!(
            "{} (angles {}, angular_rate {}, acceleration {})",
            g.frames.len(),
            count("angles"),
            count("angular_rate"),
            count("acceleration")
        )
    );
    assert!(line_value(&stdout, "ignored_frames").starts_with(&format!("{} ", g.ignored)));
    assert_eq!(line_value(&stdout, "bad_frames"), g.bad.to_string());
    // Noise bytes and the bad frames' 11 bytes each.
    assert_eq!(
        line_value(&stdout, "skipped_bytes"),
        (g.noise + 11 * g.bad).to_string()
    );
    assert!(line_value(&stdout, "pending_bytes").starts_with(&format!("{} ", g.tail)));
    assert_eq!(
        line_value(&stdout, "csv"),
        format!("{} rows -> {}", g.frames.len(), csv.display())
    );
}

fn assert_fails_naming(out: &Output, parts: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure, stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for part in parts {
        assert!(stderr.contains(part), "stderr lacks `{part}`: {stderr}");
    }
}

#[test]
fn a_missing_capture_is_named_and_no_csv_is_written() {
    let dir = TempDir::new("missing");
    let input = dir.path("no-such-capture.bin");
    let csv = dir.path("out.csv");
    let out = frsba(&[
        "wt931",
        "decode",
        input.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert_fails_naming(&out, &[input.to_str().unwrap(), "cannot read"]);
    assert!(!csv.exists());
}

#[test]
fn port_options_on_a_file_and_values_the_device_lacks_are_named() {
    let dir = TempDir::new("options");
    let input = dir.path("capture.bin");
    std::fs::write(&input, encode(0x53, [0; 4])).unwrap();
    let csv = dir.path("out.csv");
    let out = frsba(&[
        "wt931",
        "decode",
        input.to_str().unwrap(),
        "--baud",
        "9600",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert_fails_naming(&out, &[input.to_str().unwrap(), "--baud 9600"]);

    let out = frsba(&[
        "wt931",
        "setup",
        "/dev/frsba-no-such-port",
        "--rate-hz",
        "300",
        "--baud",
        "115200",
    ]);
    assert_fails_naming(&out, &["--rate-hz", "300", "200"]);

    let out = frsba(&[
        "wt931",
        "setup",
        "/dev/frsba-no-such-port",
        "--rate-hz",
        "200",
        "--baud",
        "115200",
        "--current-baud",
        "9600",
    ]);
    assert_fails_naming(&out, &["/dev/frsba-no-such-port", "9600"]);
}
