//! `frsba wt931`: set a WT931 up on its port, and decode what it sends (a captured stream or
//! the port itself) into a CSV with the parser's counters, for the bench before and while the
//! sensor service reads it.

use anyhow::{Context as _, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use frsba_wt931::capture::{self, CaptureStats};
use frsba_wt931::setup::{self, Baud, Content, Hex, Rate};
use std::os::unix::fs::FileTypeExt as _;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Args)]
pub(crate) struct Wt931Args {
    #[command(subcommand)]
    pub(crate) command: Wt931Command,
}

#[derive(Debug, Subcommand)]
pub(crate) enum Wt931Command {
    /// Set what the device returns, how often and at what baud, save it, then measure its
    /// stream at the new baud (the device acknowledges nothing: the stream is the check).
    Setup(SetupArgs),
    /// Decode a captured stream (a file of the bytes the device sent) or a serial port for
    /// --duration-s into a CSV, one row per frame, and print the parser's counters.
    Decode(DecodeArgs),
}

#[derive(Debug, Args)]
pub(crate) struct SetupArgs {
    /// The serial port, e.g. /dev/ttyUSB0.
    pub(crate) port: String,
    /// Return rate: 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 125 or 200 Hz.
    #[arg(long, value_name = "HZ", value_parser = parse_rate)]
    pub(crate) rate_hz: Rate,
    /// Baud to set: 4800, 9600, 19200, 38400, 57600, 115200 or 230400.
    #[arg(long, value_name = "B", value_parser = parse_baud)]
    pub(crate) baud: Baud,
    /// Baud the device listens at now (default: --baud, when only the rate or content change).
    #[arg(long, value_name = "B", value_parser = parse_baud)]
    pub(crate) current_baud: Option<Baud>,
    /// angle: angle frames only (what the sensor service reads); all: angles, angular rates
    /// and accelerations.
    #[arg(long, value_enum, default_value = "angle")]
    pub(crate) output: Output,
    /// Seconds the stream is measured after the setup.
    #[arg(long, value_name = "S", default_value_t = 2.0, value_parser = parse_seconds)]
    pub(crate) measure_s: f64,
}

/// What the device returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Output {
    Angle,
    All,
}

impl From<Output> for Content {
    fn from(output: Output) -> Self {
        match output {
            Output::Angle => Content::Angle,
            Output::All => Content::All,
        }
    }
}

#[derive(Debug, Args)]
pub(crate) struct DecodeArgs {
    /// A captured stream (a file, read whole), or a serial port (a character device, read for
    /// --duration-s at --baud).
    pub(crate) input: PathBuf,
    /// Serial port only: its baud.
    #[arg(long, value_name = "B")]
    pub(crate) baud: Option<u32>,
    /// Serial port only: how long to read it.
    #[arg(long, value_name = "S", value_parser = parse_seconds)]
    pub(crate) duration_s: Option<f64>,
    /// The CSV to write: a header line, then one line per decoded frame.
    #[arg(long, value_name = "OUT")]
    pub(crate) csv: PathBuf,
}

fn parse_rate(text: &str) -> Result<Rate, String> {
    let hz: f64 = text
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    Rate::from_hz(hz).ok_or_else(|| {
        let rates: Vec<String> = Rate::ALL.iter().map(|r| r.hz().to_string()).collect();
        format!(
            "the WT931 has no rate of {hz} Hz; it has {} Hz",
            rates.join(", ")
        )
    })
}

fn parse_baud(text: &str) -> Result<Baud, String> {
    let bps: u32 = text
        .parse()
        .map_err(|_| format!("`{text}` is not a baud"))?;
    Baud::from_bps(bps).ok_or_else(|| {
        let bauds: Vec<String> = Baud::ALL.iter().map(|b| b.bps().to_string()).collect();
        format!("the WT931 has no baud {bps}; it has {}", bauds.join(", "))
    })
}

fn parse_seconds(text: &str) -> Result<f64, String> {
    let s: f64 = text
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    if !(s.is_finite() && s > 0.0 && s <= 86_400.0) {
        return Err(format!("{s} s: give a duration above 0 and at most a day"));
    }
    Ok(s)
}

/// `frsba wt931 …`.
pub(crate) fn wt931(args: &Wt931Args) -> Result<()> {
    match &args.command {
        Wt931Command::Setup(a) => setup(a),
        Wt931Command::Decode(a) => decode(a),
    }
}

fn setup(a: &SetupArgs) -> Result<()> {
    let current = a.current_baud.unwrap_or(a.baud);
    let content = Content::from(a.output);
    let report = setup::apply(
        &a.port,
        current.bps(),
        a.rate_hz,
        a.baud,
        content,
        Duration::from_secs_f64(a.measure_s),
    )?;
    for (command, baud) in &report.commands {
        println!("sent {} at {baud} baud", Hex(*command));
    }
    let measured = report
        .angle_hz
        .map_or_else(|| "no rate".to_string(), |hz| format!("{hz:.1} Hz"));
    println!(
        "measured {:.1} s at {}: {} angle frames ({measured}), {} rate or acceleration frames, \
         {} bad frames",
        report.measured_for.as_secs_f64(),
        report.baud,
        report.angle_frames,
        report.rate_or_acceleration_frames,
        report.bad_frames,
    );
    report.check()?;
    println!(
        "{}: {} at {}, {}: verified",
        a.port, content, a.rate_hz, a.baud
    );
    Ok(())
}

fn decode(a: &DecodeArgs) -> Result<()> {
    let input = a.input.display();
    let kind = std::fs::metadata(&a.input)
        .with_context(|| format!("{input}: cannot read"))?
        .file_type();
    let capture = if kind.is_char_device() {
        let (Some(baud), Some(duration_s)) = (a.baud, a.duration_s) else {
            bail!("{input}: a serial port: give --baud and --duration-s to read it");
        };
        let Some(port) = a.input.to_str() else {
            bail!("{input}: a port name must be UTF-8");
        };
        capture::capture_port(port, baud, Duration::from_secs_f64(duration_s))?
    } else {
        if let Some(baud) = a.baud {
            bail!("{input}: a file, read whole: --baud {baud} is for a serial port");
        }
        if let Some(s) = a.duration_s {
            bail!("{input}: a file, read whole: --duration-s {s} is for a serial port");
        }
        capture::decode_file(&a.input)?
    };
    capture::write_csv_file(&a.csv, &capture.rows)?;
    print!("{}", counters(&capture.stats));
    println!("csv: {} rows -> {}", capture.rows.len(), a.csv.display());
    Ok(())
}

/// The counters, one `name: value` per line (scripts and the tests read them).
fn counters(s: &CaptureStats) -> String {
    format!(
        "bytes: {}\n\
         frames: {} (angles {}, angular_rate {}, acceleration {})\n\
         ignored_frames: {} (good sum, a type not decoded)\n\
         bad_frames: {}\n\
         skipped_bytes: {}\n\
         pending_bytes: {} (a frame cut off at the end)\n",
        s.bytes,
        s.frames,
        s.angles,
        s.angular_rates,
        s.accelerations,
        s.ignored_frames,
        s.bad_frames,
        s.skipped_bytes,
        s.pending_bytes,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_and_bauds_are_parsed_to_the_devices_own_and_others_refused_with_the_choices() {
        assert_eq!(parse_rate("200"), Ok(Rate::Hz200));
        assert_eq!(parse_rate("0.2"), Ok(Rate::Hz0_2));
        let err = parse_rate("300").unwrap_err();
        assert!(err.contains("300 Hz") && err.contains("125, 200"), "{err}");
        assert!(parse_rate("fast").unwrap_err().contains("`fast`"));
        assert_eq!(parse_baud("115200"), Ok(Baud::B115200));
        let err = parse_baud("115201").unwrap_err();
        assert!(err.contains("115201") && err.contains("9600"), "{err}");
        assert!(parse_seconds("0").is_err());
        assert!(parse_seconds("NaN").is_err());
        assert_eq!(parse_seconds("1.5"), Ok(1.5));
    }
}
