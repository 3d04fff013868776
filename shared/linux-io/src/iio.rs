//! Pressure sensors on an ADC through the kernel's IIO sysfs interface.
//!
//! An IIO ADC (an ADS1115 under `ti-ads1015`, an MCP3208 under `mcp320x`, the SoC's own ADC)
//! shows each channel as files under `/sys/bus/iio/devices/iio:deviceN/`:
//! `in_voltageK_raw` (the conversion, read on demand), `in_voltageK_scale` or the shared
//! `in_voltage_scale` (mV per count), and optionally `in_voltageK_offset` or
//! `in_voltage_offset` (counts added before scaling). The IIO ABI defines the voltage as
//! `(raw + offset) · scale` mV; a pressure sensor with an analog output then maps mV to kPa
//! with its own gain and offset (its data sheet, or a two-point calibration).
//!
//! Scale and offset are read once at [`IioChannel::open`]: the drivers frsba meets fix them
//! for a channel's configured range, and reading three files per sample would triple the
//! sysfs traffic on the control path. A driver whose scale changes at run time (a user
//! writing `in_voltage_scale`) needs the channel reopened.
//!
//! The raw file is kept open and re-read with `pread` at offset 0 into a fixed buffer, which
//! is how sysfs attributes are meant to be polled (the kernel produces a fresh value for every
//! read from offset 0) and allocates nothing per sample.

use std::fs::File;
use std::io;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// Why an IIO channel could not be opened or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum IioError {
    #[error("cannot read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{}: found {text:?}, expected {expected}", path.display())]
    Parse {
        path: PathBuf,
        text: String,
        expected: &'static str,
    },
    #[error(
        "no scale for channel {channel}: neither {} nor {} exists",
        per_channel.display(),
        shared.display()
    )]
    NoScale {
        channel: u32,
        per_channel: PathBuf,
        shared: PathBuf,
    },
    #[error("gain_kpa_per_mv = {0}: must be finite and not 0")]
    Gain(f64),
    #[error("offset_kpa = {0}: must be finite")]
    OffsetKpa(f64),
}

/// The longest text a raw reading may have (a u32 in decimal plus a newline, with room).
const RAW_BUF_LEN: usize = 32;

/// One ADC channel of an IIO device, calibrated to kPa.
#[derive(Debug)]
pub struct IioChannel {
    raw_path: PathBuf,
    raw: File,
    scale_mv_per_count: f64,
    offset_counts: f64,
    gain_kpa_per_mv: f64,
    offset_kpa: f64,
}

impl IioChannel {
    /// Open channel `channel` of the IIO device at `device_dir`
    /// (`/sys/bus/iio/devices/iio:deviceN`), with the sensor's `gain_kpa_per_mv` and
    /// `offset_kpa` (the pressure at 0 mV).
    ///
    /// Reads the scale (`in_voltageK_scale`, else `in_voltage_scale`) and the offset
    /// (`in_voltageK_offset`, else `in_voltage_offset`, else 0) once, and opens
    /// `in_voltageK_raw` for the samples.
    pub fn open(
        device_dir: impl AsRef<Path>,
        channel: u32,
        gain_kpa_per_mv: f64,
        offset_kpa: f64,
    ) -> Result<Self, IioError> {
        if !gain_kpa_per_mv.is_finite() || gain_kpa_per_mv == 0.0 {
            return Err(IioError::Gain(gain_kpa_per_mv));
        }
        if !offset_kpa.is_finite() {
            return Err(IioError::OffsetKpa(offset_kpa));
        }
        let dir = device_dir.as_ref();
        let per_channel = dir.join(format!("in_voltage{channel}_scale"));
        let shared = dir.join("in_voltage_scale");
        let scale_mv_per_count = match read_optional(&per_channel)? {
            Some(text) => parse_scale(&per_channel, &text)?,
            None => match read_optional(&shared)? {
                Some(text) => parse_scale(&shared, &text)?,
                None => {
                    return Err(IioError::NoScale {
                        channel,
                        per_channel,
                        shared,
                    });
                }
            },
        };
        let offset_counts = {
            let per_channel = dir.join(format!("in_voltage{channel}_offset"));
            let shared = dir.join("in_voltage_offset");
            match read_optional(&per_channel)? {
                Some(text) => parse_offset(&per_channel, &text)?,
                None => match read_optional(&shared)? {
                    Some(text) => parse_offset(&shared, &text)?,
                    None => 0.0,
                },
            }
        };
        let raw_path = dir.join(format!("in_voltage{channel}_raw"));
        let raw = File::open(&raw_path).map_err(|source| IioError::Read {
            path: raw_path.clone(),
            source,
        })?;
        Ok(Self {
            raw_path,
            raw,
            scale_mv_per_count,
            offset_counts,
            gain_kpa_per_mv,
            offset_kpa,
        })
    }

    /// The raw file read on every sample.
    pub fn raw_path(&self) -> &Path {
        &self.raw_path
    }

    /// The channel's scale, mV per count, as read at open.
    pub fn scale_mv_per_count(&self) -> f64 {
        self.scale_mv_per_count
    }

    /// The channel's offset, counts, as read at open (0 when the driver has none).
    pub fn offset_counts(&self) -> f64 {
        self.offset_counts
    }

    /// One conversion: the current content of `in_voltageK_raw`.
    pub fn read_raw(&mut self) -> Result<u32, IioError> {
        let mut buf = [0u8; RAW_BUF_LEN];
        let n = self
            .raw
            .read_at(&mut buf, 0)
            .map_err(|source| IioError::Read {
                path: self.raw_path.clone(),
                source,
            })?;
        let parse_error = |text: &[u8]| IioError::Parse {
            path: self.raw_path.clone(),
            text: String::from_utf8_lossy(text).into_owned(),
            expected: "an unsigned integer",
        };
        // A full buffer means the text may go on: not a count this crate understands.
        if n == buf.len() {
            return Err(parse_error(&buf[..n]));
        }
        let text = std::str::from_utf8(&buf[..n]).map_err(|_| parse_error(&buf[..n]))?;
        text.trim().parse().map_err(|_| parse_error(&buf[..n]))
    }

    /// Pressure from a raw reading: `((raw + offset) · scale_mV) · gain + offset_kpa`.
    pub fn kpa_from_raw(&self, raw: u32) -> f64 {
        let millivolts = (f64::from(raw) + self.offset_counts) * self.scale_mv_per_count;
        millivolts * self.gain_kpa_per_mv + self.offset_kpa
    }

    /// One conversion, in kPa.
    pub fn read_kpa(&mut self) -> Result<f64, IioError> {
        let raw = self.read_raw()?;
        Ok(self.kpa_from_raw(raw))
    }
}

/// `pressure_kpa` as the unsigned counts of a linear `bits`-bit ADC spanning `range_kpa`
/// (count 0 = `range_kpa[0]`, `2^bits − 1` = `range_kpa[1]`): rounded to the nearest count
/// and saturated to the scale; NaN gives 0. `bits` is clamped to 1..=16.
///
/// Why: the sensor service hands pressures on as the raw counts of the sensor data sheet
/// (`sensors.toml`, `frsba_sensor::PressureScale`), whatever ADC measured them, so the
/// acquisition core after it is the same for the simulated sensors, the bridge board's ADC
/// and an IIO ADC of another resolution. This re-quantizes the IIO reading onto that scale.
pub fn counts_for(pressure_kpa: f64, bits: u32, range_kpa: [f64; 2]) -> u16 {
    let full = (1u32 << bits.clamp(1, 16)) - 1;
    let kpa_per_count = (range_kpa[1] - range_kpa[0]) / f64::from(full);
    let counts = ((pressure_kpa - range_kpa[0]) / kpa_per_count).round();
    if counts.is_nan() {
        0
    } else {
        // In range after the clamp, so the cast is exact.
        counts.clamp(0.0, f64::from(full)) as u16
    }
}

/// The content of `path`, or `None` when the file does not exist.
fn read_optional(path: &Path) -> Result<Option<String>, IioError> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(text)),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(IioError::Read {
            path: path.to_path_buf(),
            source,
        }),
    }
}

fn parse_scale(path: &Path, text: &str) -> Result<f64, IioError> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(IioError::Parse {
            path: path.to_path_buf(),
            text: text.to_owned(),
            expected: "a finite number > 0 (mV per count)",
        }),
    }
}

fn parse_offset(path: &Path, text: &str) -> Result<f64, IioError> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(IioError::Parse {
            path: path.to_path_buf(),
            text: text.to_owned(),
            expected: "a finite number (counts)",
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::TempTree;

    /// A device dir with `files` (name, content).
    fn device(name: &str, files: &[(&str, &str)]) -> TempTree {
        let tree = TempTree::new(&format!("iio-{name}"));
        for (file, content) in files {
            tree.write(file, content);
        }
        tree
    }

    #[test]
    fn per_channel_scale_wins_over_the_shared_one() {
        let t = device(
            "per-channel",
            &[
                ("in_voltage1_raw", "1000\n"),
                ("in_voltage1_scale", "0.125\n"),
                ("in_voltage_scale", "0.5\n"),
            ],
        );
        let mut ch = IioChannel::open(t.path(), 1, 2.0, -100.0).unwrap();
        assert_eq!(ch.scale_mv_per_count(), 0.125);
        assert_eq!(ch.offset_counts(), 0.0);
        assert_eq!(ch.read_raw().unwrap(), 1000);
        // (1000 + 0) · 0.125 mV = 125 mV; · 2 kPa/mV − 100 kPa = 150 kPa.
        assert_eq!(ch.read_kpa().unwrap(), 150.0);
    }

    #[test]
    fn shared_scale_and_per_channel_offset() {
        let t = device(
            "shared",
            &[
                ("in_voltage0_raw", "2048\n"),
                ("in_voltage_scale", "0.805664062\n"),
                ("in_voltage0_offset", "-48\n"),
            ],
        );
        let mut ch = IioChannel::open(t.path(), 0, 0.22, -100.0).unwrap();
        assert_eq!(ch.offset_counts(), -48.0);
        let expected = (2048.0 - 48.0) * 0.805664062 * 0.22 - 100.0;
        assert_eq!(ch.read_kpa().unwrap(), expected);
    }

    #[test]
    fn shared_offset_applies_without_a_per_channel_one() {
        let t = device(
            "shared-offset",
            &[
                ("in_voltage2_raw", "10"),
                ("in_voltage_scale", "1"),
                ("in_voltage_offset", "5"),
            ],
        );
        let ch = IioChannel::open(t.path(), 2, 1.0, 0.0).unwrap();
        assert_eq!(ch.offset_counts(), 5.0);
        assert_eq!(ch.kpa_from_raw(10), 15.0);
    }

    #[test]
    fn every_read_sees_the_current_conversion() {
        let t = device(
            "reread",
            &[("in_voltage0_raw", "1\n"), ("in_voltage_scale", "1\n")],
        );
        let mut ch = IioChannel::open(t.path(), 0, 1.0, 0.0).unwrap();
        assert_eq!(ch.read_raw().unwrap(), 1);
        // Longer, then shorter: a stale tail would show as a wrong number.
        t.write("in_voltage0_raw", "65535\n");
        assert_eq!(ch.read_raw().unwrap(), 65535);
        t.write("in_voltage0_raw", "7\n");
        assert_eq!(ch.read_raw().unwrap(), 7);
    }

    #[test]
    fn malformed_raw_names_the_file_and_the_text() {
        let t = device(
            "bad-raw",
            &[("in_voltage0_raw", "-12\n"), ("in_voltage_scale", "1\n")],
        );
        let mut ch = IioChannel::open(t.path(), 0, 1.0, 0.0).unwrap();
        let msg = ch.read_raw().unwrap_err().to_string();
        assert!(msg.contains("in_voltage0_raw"), "{msg}");
        assert!(msg.contains("\"-12\\n\""), "{msg}");
        t.write("in_voltage0_raw", &"9".repeat(40));
        let msg = ch.read_raw().unwrap_err().to_string();
        assert!(msg.contains("an unsigned integer"), "{msg}");
        t.write("in_voltage0_raw", "");
        assert!(ch.read_raw().is_err());
    }

    #[test]
    fn malformed_scale_and_offset_name_the_file_and_the_text() {
        for (file, text) in [
            ("in_voltage0_scale", "zero\n"),
            ("in_voltage0_scale", "0\n"),
            ("in_voltage0_scale", "-0.5\n"),
            ("in_voltage0_offset", "nan\n"),
        ] {
            let t = device(
                "bad-scale",
                &[
                    ("in_voltage0_raw", "1\n"),
                    ("in_voltage0_scale", "1\n"),
                    (file, text),
                ],
            );
            let msg = IioChannel::open(t.path(), 0, 1.0, 0.0)
                .unwrap_err()
                .to_string();
            assert!(msg.contains(file), "{msg}");
            assert!(msg.contains(&format!("{text:?}")), "{msg}");
        }
    }

    #[test]
    fn missing_files_are_named() {
        let t = device("missing", &[("in_voltage0_raw", "1\n")]);
        let msg = IioChannel::open(t.path(), 0, 1.0, 0.0)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("in_voltage0_scale"), "{msg}");
        assert!(msg.contains("in_voltage_scale"), "{msg}");

        let t = device("missing-raw", &[("in_voltage_scale", "1\n")]);
        let err = IioChannel::open(t.path(), 3, 1.0, 0.0).unwrap_err();
        assert!(
            matches!(&err, IioError::Read { source, .. } if source.kind() == io::ErrorKind::NotFound)
        );
        assert!(err.to_string().contains("in_voltage3_raw"), "{err}");
    }

    #[test]
    fn bad_calibration_is_refused() {
        let t = device(
            "bad-cal",
            &[("in_voltage0_raw", "1\n"), ("in_voltage_scale", "1\n")],
        );
        assert!(matches!(
            IioChannel::open(t.path(), 0, 0.0, 0.0),
            Err(IioError::Gain(_))
        ));
        assert!(matches!(
            IioChannel::open(t.path(), 0, 1.0, f64::INFINITY),
            Err(IioError::OffsetKpa(_))
        ));
    }

    #[test]
    fn counts_for_spans_the_scale_and_saturates() {
        let range = [-100.0, 1000.0];
        assert_eq!(counts_for(-100.0, 14, range), 0);
        assert_eq!(counts_for(1000.0, 14, range), 16383);
        assert_eq!(counts_for(-500.0, 14, range), 0);
        assert_eq!(counts_for(5000.0, 14, range), 16383);
        assert_eq!(counts_for(f64::NAN, 14, range), 0);
        assert_eq!(counts_for(f64::INFINITY, 12, range), 4095);
        // Half a count rounds to the nearest: 0.4 counts → 0, 0.6 → 1.
        let step = 1100.0 / 16383.0;
        assert_eq!(counts_for(-100.0 + 0.4 * step, 14, range), 0);
        assert_eq!(counts_for(-100.0 + 0.6 * step, 14, range), 1);
        assert_eq!(counts_for(0.0, 16, [0.0, 65535.0]), 0);
        assert_eq!(counts_for(65535.0, 16, [0.0, 65535.0]), 65535);
    }

    #[test]
    fn counts_for_is_the_data_sheets_law() {
        for (bits, range_kpa) in [
            (14, [-100.0, 1000.0]),
            (12, [0.0, 409.5]),
            (10, [0.0, 600.0]),
        ] {
            let scale = frsba_sensor::PressureScale { bits, range_kpa };
            for i in -50..=1250 {
                let kpa = f64::from(i) * 0.937;
                assert_eq!(
                    counts_for(kpa, bits, range_kpa),
                    scale.counts_from_kpa(kpa),
                    "{kpa} kPa, {bits} bits over {range_kpa:?}"
                );
            }
        }
    }
}
