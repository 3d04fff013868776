//! The WT931's configuration: what it streams, how often, at what baud.
//!
//! Every command is five bytes, `FF AA REG LO HI`: write the 16-bit value `HI:LO` into
//! register `REG`. Writes need the key register unlocked first (`FF AA 69 88 B5`, the value
//! 0xB588 into register 0x69) and last until power-off unless saved (`FF AA 00 00 00`).
//!
//! Register numbers and value codes are those of Wit-Motion's standard-protocol SDK
//! (`REG.h` and `wit_c_sdk.c` of github.com/WITMOTION/WitStandardProtocol_JY901, shared by
//! their serial devices; its `RRATE_125HZ` is marked "only WT931"): RSW 0x02 (return
//! content, one bit per frame type), RRATE 0x03, BAUD 0x04, SAVE 0x00, KEY 0x69. The delays
//! are that SDK's (10 ms after an unlock, 500 ms after a baud change), with margin for a USB
//! adapter's latency, and a pause after a save for the device's flash write, which the SDK
//! does not state.
//!
//! A baud change takes effect at once, so [`setup_sequence`] saves the content and rate at the
//! old baud, changes the baud last, and [`apply`] saves again at the new one
//! ([`SAVE_AT_NEW_BAUD`]): whichever baud the device listens on after the change, the
//! settings persist. [`apply`] then measures what the device sends, because a WT931 answers
//! nothing to a command: the stream itself is the only acknowledgement.

use std::fmt;
use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use frsba_sensor::wt931::{FRAME_LEN, Frame, Parser};
use serialport::SerialPort;

/// Register SAVE: 0 saves the registers to flash (0xFF would restart the device instead).
pub const REG_SAVE: u8 = 0x00;
/// Register RSW: which frame types the device returns, one bit per type.
pub const REG_RSW: u8 = 0x02;
/// Register RRATE: the return rate, a [`Rate`] code.
pub const REG_RRATE: u8 = 0x03;
/// Register BAUD: the serial baud, a [`Baud`] code.
pub const REG_BAUD: u8 = 0x04;
/// Register KEY: 0xB588 unlocks register writes.
pub const REG_KEY: u8 = 0x69;

/// RSW bit of the acceleration frame (0x51).
pub const RSW_ACCELERATION: u16 = 0x0002;
/// RSW bit of the angular-rate frame (0x52).
pub const RSW_ANGULAR_RATE: u16 = 0x0004;
/// RSW bit of the angle frame (0x53).
pub const RSW_ANGLES: u16 = 0x0008;

/// Unlock register writes.
pub const UNLOCK: [u8; 5] = write_register(REG_KEY, 0xB588);
/// Save the registers to flash.
pub const SAVE: [u8; 5] = write_register(REG_SAVE, 0x0000);
/// What [`apply`] sends at the new baud, after [`setup_sequence`]: the baud change is saved
/// by a device that listens at the new baud.
pub const SAVE_AT_NEW_BAUD: [[u8; 5]; 2] = [UNLOCK, SAVE];

/// Pause after an unlock before the next command (SDK: 10 ms).
pub const UNLOCK_DELAY: Duration = Duration::from_millis(20);
/// Pause after a register write.
pub const WRITE_DELAY: Duration = Duration::from_millis(20);
/// Pause after a save: the device writes its flash.
pub const SAVE_DELAY: Duration = Duration::from_millis(200);
/// Pause after a baud change before talking at the new baud (SDK: 500 ms).
pub const BAUD_DELAY: Duration = Duration::from_millis(500);

/// The command writing `value` into `register`.
pub const fn write_register(register: u8, value: u16) -> [u8; 5] {
    let [lo, hi] = value.to_le_bytes();
    [0xFF, 0xAA, register, lo, hi]
}

/// The pause the device needs after `command`.
pub fn delay_after(command: &[u8; 5]) -> Duration {
    match (command[2], *command) {
        (_, UNLOCK) => UNLOCK_DELAY,
        (_, SAVE) => SAVE_DELAY,
        (REG_BAUD, _) => BAUD_DELAY,
        _ => WRITE_DELAY,
    }
}

/// The WT931's return rates and their RRATE codes.
///
/// The codes 0x01–0x0B are the SDK's; 125 Hz is marked there as WT931-only. The WT931 data
/// sheet also lists faster rates (up to 1000 Hz), but no code for them was found in
/// Wit-Motion's published sources, so they are left out rather than guessed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rate {
    Hz0_2 = 0x01,
    Hz0_5 = 0x02,
    Hz1 = 0x03,
    Hz2 = 0x04,
    Hz5 = 0x05,
    Hz10 = 0x06,
    Hz20 = 0x07,
    Hz50 = 0x08,
    Hz100 = 0x09,
    Hz125 = 0x0A,
    Hz200 = 0x0B,
}

impl Rate {
    /// Every rate, slowest first.
    pub const ALL: [Rate; 11] = [
        Rate::Hz0_2,
        Rate::Hz0_5,
        Rate::Hz1,
        Rate::Hz2,
        Rate::Hz5,
        Rate::Hz10,
        Rate::Hz20,
        Rate::Hz50,
        Rate::Hz100,
        Rate::Hz125,
        Rate::Hz200,
    ];

    /// The RRATE code.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Frames of each type per second.
    pub fn hz(self) -> f64 {
        match self {
            Rate::Hz0_2 => 0.2,
            Rate::Hz0_5 => 0.5,
            Rate::Hz1 => 1.0,
            Rate::Hz2 => 2.0,
            Rate::Hz5 => 5.0,
            Rate::Hz10 => 10.0,
            Rate::Hz20 => 20.0,
            Rate::Hz50 => 50.0,
            Rate::Hz100 => 100.0,
            Rate::Hz125 => 125.0,
            Rate::Hz200 => 200.0,
        }
    }

    /// The rate of exactly `hz`, if the device has it.
    pub fn from_hz(hz: f64) -> Option<Rate> {
        Rate::ALL.into_iter().find(|r| r.hz() == hz)
    }
}

impl fmt::Display for Rate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} Hz", self.hz())
    }
}

/// The WT931's serial bauds and their BAUD codes.
///
/// The SDK also has 460800 (8) and 921600 (9), but its own `WitSetUartBaud` refuses anything
/// above 230400, so those are left out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baud {
    B4800 = 0x01,
    B9600 = 0x02,
    B19200 = 0x03,
    B38400 = 0x04,
    B57600 = 0x05,
    B115200 = 0x06,
    B230400 = 0x07,
}

impl Baud {
    /// Every baud, slowest first.
    pub const ALL: [Baud; 7] = [
        Baud::B4800,
        Baud::B9600,
        Baud::B19200,
        Baud::B38400,
        Baud::B57600,
        Baud::B115200,
        Baud::B230400,
    ];

    /// The BAUD code.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Bits per second.
    pub fn bps(self) -> u32 {
        match self {
            Baud::B4800 => 4800,
            Baud::B9600 => 9600,
            Baud::B19200 => 19_200,
            Baud::B38400 => 38_400,
            Baud::B57600 => 57_600,
            Baud::B115200 => 115_200,
            Baud::B230400 => 230_400,
        }
    }

    /// The baud of exactly `bps`, if the device has it.
    pub fn from_bps(bps: u32) -> Option<Baud> {
        Baud::ALL.into_iter().find(|b| b.bps() == bps)
    }
}

impl fmt::Display for Baud {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} baud", self.bps())
    }
}

/// What the device returns (RSW).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Content {
    /// Angle frames only: the bending angle is all the controller reads, and one frame type
    /// leaves the line idle most of the time (the smallest latency per frame).
    Angle,
    /// Angles, angular rates and accelerations (for bench diagnosis).
    All,
}

impl Content {
    /// The RSW value.
    pub fn rsw(self) -> u16 {
        match self {
            Content::Angle => RSW_ANGLES,
            Content::All => RSW_ANGLES | RSW_ANGULAR_RATE | RSW_ACCELERATION,
        }
    }

    /// Frames per period.
    pub fn frame_types(self) -> u32 {
        self.rsw().count_ones()
    }
}

impl fmt::Display for Content {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Content::Angle => "angles only",
            Content::All => "angles, rates and accelerations",
        })
    }
}

/// The commands, in order, that set `content`, `rate` and then `baud`, each write unlocked
/// first, content and rate saved before the baud change (sent at the device's current baud;
/// [`SAVE_AT_NEW_BAUD`] follows at the new one).
pub fn setup_sequence(rate: Rate, baud: Baud, content: Content) -> Vec<[u8; 5]> {
    vec![
        UNLOCK,
        write_register(REG_RSW, content.rsw()),
        UNLOCK,
        write_register(REG_RRATE, u16::from(rate.code())),
        UNLOCK,
        SAVE,
        UNLOCK,
        write_register(REG_BAUD, u16::from(baud.code())),
    ]
}

/// Share of the line a stream may take: above it, frames queue in the device and arrive late
/// (and a real UART's clock error leaves no margin).
pub const MAX_LINE_SHARE: f64 = 0.8;

/// Bytes per second of `content` at `rate`, over the line's 10 bits per byte (8N1).
pub fn line_share(rate: Rate, baud: Baud, content: Content) -> f64 {
    let bytes_per_s = rate.hz() * f64::from(content.frame_types()) * FRAME_LEN as f64;
    bytes_per_s * 10.0 / f64::from(baud.bps())
}

/// A measured rate within this share of the asked one passes [`SetupReport::check`]: the
/// device's own clock and a short measurement window both move it a little.
pub const RATE_TOLERANCE: f64 = 0.15;

/// What the device sent after the setup, measured at the new baud.
#[derive(Debug, Clone, PartialEq)]
pub struct SetupReport {
    pub port: String,
    /// Every command written, in order, with the baud it was written at.
    pub commands: Vec<([u8; 5], u32)>,
    pub rate: Rate,
    pub baud: Baud,
    pub content: Content,
    /// How long the stream was measured.
    pub measured_for: Duration,
    pub angle_frames: u64,
    /// Acceleration and rate frames (the content asked for may exclude them).
    pub rate_or_acceleration_frames: u64,
    pub bad_frames: u64,
    /// Angle frames per second between the first and the last one; `None` below two frames.
    pub angle_hz: Option<f64>,
}

/// Why the device's stream does not match the setup.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VerifyError {
    #[error(
        "{port}: no angle frame in {measured_s:.1} s at {baud}: the device did not take the \
         setup, or listens at another baud"
    )]
    NoAngleFrames {
        port: String,
        baud: Baud,
        measured_s: f64,
    },
    #[error("{port}: angle frames at {measured_hz:.1} Hz, asked {asked}")]
    RateOff {
        port: String,
        measured_hz: f64,
        asked: Rate,
    },
    #[error(
        "{port}: {frames} acceleration or rate frames with the content set to angles only: \
         the content register was not taken"
    )]
    UnwantedFrames { port: String, frames: u64 },
}

impl SetupReport {
    /// Whether the device streams angles at about the asked rate and, for
    /// [`Content::Angle`], nothing else.
    pub fn check(&self) -> Result<(), VerifyError> {
        let measured_s = self.measured_for.as_secs_f64();
        let Some(measured_hz) = self.angle_hz else {
            return Err(VerifyError::NoAngleFrames {
                port: self.port.clone(),
                baud: self.baud,
                measured_s,
            });
        };
        let asked_hz = self.rate.hz();
        if (measured_hz - asked_hz).abs() > RATE_TOLERANCE * asked_hz {
            return Err(VerifyError::RateOff {
                port: self.port.clone(),
                measured_hz,
                asked: self.rate,
            });
        }
        if self.content == Content::Angle && self.rate_or_acceleration_frames > 0 {
            return Err(VerifyError::UnwantedFrames {
                port: self.port.clone(),
                frames: self.rate_or_acceleration_frames,
            });
        }
        Ok(())
    }
}

/// Why [`apply`] could not set the device up.
/// The OS's error is the [`std::error::Error::source`], not repeated in the message (a
/// caller printing the chain would print it twice).
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error(
        "{content} at {rate} need {share_percent:.0} % of {baud} (at most {max_percent:.0} %): \
         choose a higher baud, a lower rate, or angles only"
    )]
    LineTooSlow {
        rate: Rate,
        baud: Baud,
        content: Content,
        share_percent: f64,
        max_percent: f64,
    },
    #[error("{port}: cannot open at {baud} baud")]
    Open {
        port: String,
        baud: u32,
        source: serialport::Error,
    },
    #[error("{port}: cannot write {command} at {baud} baud")]
    Write {
        port: String,
        baud: u32,
        command: Hex,
        source: io::Error,
    },
    #[error("{port}: cannot read at {baud} baud")]
    Read {
        port: String,
        baud: u32,
        source: io::Error,
    },
    #[error("a measurement of {measure_s} s cannot tell a rate: give more than 0 s")]
    NoMeasurement { measure_s: f64 },
}

/// A command in hex, `FF AA 03 0B 00`, for messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hex(pub [u8; 5]);

impl fmt::Display for Hex {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, b) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// Refuse a setup whose stream would not fit the line.
pub fn check_line(rate: Rate, baud: Baud, content: Content) -> Result<(), SetupError> {
    let share = line_share(rate, baud, content);
    if share > MAX_LINE_SHARE {
        return Err(SetupError::LineTooSlow {
            rate,
            baud,
            content,
            share_percent: 100.0 * share,
            max_percent: 100.0 * MAX_LINE_SHARE,
        });
    }
    Ok(())
}

/// Read timeout while measuring and writing: short, so the measurement window ends on time.
const IO_TIMEOUT: Duration = Duration::from_millis(100);

/// Set the device on `port`, listening at `current_baud`, to return `content` at `rate` at
/// `baud`, then reopen at `baud` and measure its stream for `measure_for`.
///
/// The result is the measurement: [`SetupReport::check`] says whether the device took the
/// setup. An error here is one of the port (cannot open, write or read) or a setup that cannot
/// work ([`check_line`]).
pub fn apply(
    port: &str,
    current_baud: u32,
    rate: Rate,
    baud: Baud,
    content: Content,
    measure_for: Duration,
) -> Result<SetupReport, SetupError> {
    check_line(rate, baud, content)?;
    if measure_for.is_zero() {
        return Err(SetupError::NoMeasurement {
            measure_s: measure_for.as_secs_f64(),
        });
    }
    let mut commands = Vec::new();
    {
        let mut serial = open(port, current_baud)?;
        for command in setup_sequence(rate, baud, content) {
            send(&mut serial, port, current_baud, command)?;
            commands.push((command, current_baud));
        }
    }
    let new_baud = baud.bps();
    let mut serial = open(port, new_baud)?;
    // Whatever arrived before the change (frames at the old baud read as garbage at the new).
    serial
        .clear(serialport::ClearBuffer::Input)
        .map_err(|source| SetupError::Read {
            port: port.to_string(),
            baud: new_baud,
            source: source.into(),
        })?;
    for command in SAVE_AT_NEW_BAUD {
        send(&mut serial, port, new_baud, command)?;
        commands.push((command, new_baud));
    }
    // The device streamed through the pauses: frames queued meanwhile would arrive in one
    // burst and count as a faster rate.
    serial
        .clear(serialport::ClearBuffer::Input)
        .map_err(|source| SetupError::Read {
            port: port.to_string(),
            baud: new_baud,
            source: source.into(),
        })?;
    let measured = measure(&mut serial, measure_for).map_err(|source| SetupError::Read {
        port: port.to_string(),
        baud: new_baud,
        source,
    })?;
    Ok(SetupReport {
        port: port.to_string(),
        commands,
        rate,
        baud,
        content,
        measured_for: measure_for,
        angle_frames: measured.angle_frames,
        rate_or_acceleration_frames: measured.other_frames,
        bad_frames: measured.bad_frames,
        angle_hz: measured.angle_hz(),
    })
}

fn open(port: &str, baud: u32) -> Result<serialport::TTYPort, SetupError> {
    crate::port_builder(port, baud, IO_TIMEOUT)
        .open_native()
        .map_err(|source| SetupError::Open {
            port: port.to_string(),
            baud,
            source,
        })
}

fn send(
    serial: &mut impl Write,
    port: &str,
    baud: u32,
    command: [u8; 5],
) -> Result<(), SetupError> {
    serial
        .write_all(&command)
        .and_then(|()| serial.flush())
        .map_err(|source| SetupError::Write {
            port: port.to_string(),
            baud,
            command: Hex(command),
            source,
        })?;
    std::thread::sleep(delay_after(&command));
    Ok(())
}

/// Angle frames and their arrival span over one measurement window.
#[derive(Debug, Default)]
struct Measured {
    angle_frames: u64,
    other_frames: u64,
    bad_frames: u64,
    first_angle: Option<Instant>,
    last_angle: Option<Instant>,
}

impl Measured {
    fn angle_hz(&self) -> Option<f64> {
        let span = self.last_angle?.duration_since(self.first_angle?);
        (self.angle_frames >= 2 && !span.is_zero())
            .then(|| (self.angle_frames - 1) as f64 / span.as_secs_f64())
    }
}

fn measure(serial: &mut impl Read, window: Duration) -> io::Result<Measured> {
    let mut parser = Parser::new();
    let mut m = Measured::default();
    let mut buf = [0u8; 256];
    let end = Instant::now() + window;
    while Instant::now() < end {
        let n = match serial.read(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(e) => return Err(e),
        };
        let now = Instant::now();
        for &b in &buf[..n] {
            match parser.push(b) {
                Some(Frame::Angles(_)) => {
                    m.angle_frames += 1;
                    m.first_angle.get_or_insert(now);
                    m.last_angle = Some(now);
                }
                Some(_) => m.other_frames += 1,
                None => {}
            }
        }
    }
    m.bad_frames = parser.stats().bad_frames;
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_are_the_protocol_bytes() {
        assert_eq!(UNLOCK, [0xFF, 0xAA, 0x69, 0x88, 0xB5]);
        assert_eq!(SAVE, [0xFF, 0xAA, 0x00, 0x00, 0x00]);
        assert_eq!(
            setup_sequence(Rate::Hz200, Baud::B115200, Content::Angle),
            vec![
                UNLOCK,
                [0xFF, 0xAA, 0x02, 0x08, 0x00],
                UNLOCK,
                [0xFF, 0xAA, 0x03, 0x0B, 0x00],
                UNLOCK,
                SAVE,
                UNLOCK,
                [0xFF, 0xAA, 0x04, 0x06, 0x00],
            ]
        );
        let all = setup_sequence(Rate::Hz10, Baud::B9600, Content::All);
        assert_eq!(all[1], [0xFF, 0xAA, 0x02, 0x0E, 0x00]);
        assert_eq!(all[3], [0xFF, 0xAA, 0x03, 0x06, 0x00]);
        assert_eq!(all[7], [0xFF, 0xAA, 0x04, 0x02, 0x00]);
    }

    #[test]
    fn rates_and_bauds_round_trip_and_reject_what_the_device_lacks() {
        for rate in Rate::ALL {
            assert_eq!(Rate::from_hz(rate.hz()), Some(rate));
        }
        for baud in Baud::ALL {
            assert_eq!(Baud::from_bps(baud.bps()), Some(baud));
        }
        assert_eq!(Rate::from_hz(300.0), None);
        assert_eq!(Rate::from_hz(199.9), None);
        assert_eq!(Baud::from_bps(115_201), None);
        // Codes are consecutive from 1 in both tables.
        let codes: Vec<u8> = Rate::ALL.iter().map(|r| r.code()).collect();
        assert_eq!(codes, (1..=11).collect::<Vec<u8>>());
        let codes: Vec<u8> = Baud::ALL.iter().map(|b| b.code()).collect();
        assert_eq!(codes, (1..=7).collect::<Vec<u8>>());
    }

    #[test]
    fn delays_follow_the_command() {
        assert_eq!(delay_after(&UNLOCK), UNLOCK_DELAY);
        assert_eq!(delay_after(&SAVE), SAVE_DELAY);
        assert_eq!(delay_after(&write_register(REG_BAUD, 6)), BAUD_DELAY);
        assert_eq!(delay_after(&write_register(REG_RRATE, 11)), WRITE_DELAY);
    }

    #[test]
    fn a_stream_that_does_not_fit_the_line_is_refused() {
        // 200 Hz × 3 frames × 11 bytes × 10 bits = 66 000 bit/s: 57 % of 115200, 6.9× 9600.
        assert!(check_line(Rate::Hz200, Baud::B115200, Content::All).is_ok());
        assert!(
            (line_share(Rate::Hz200, Baud::B115200, Content::All) - 66_000.0 / 115_200.0).abs()
                < 1e-12
        );
        let err = check_line(Rate::Hz200, Baud::B9600, Content::Angle).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("200 Hz") && text.contains("9600 baud") && text.contains("229 %"),
            "{text}"
        );
        assert!(check_line(Rate::Hz50, Baud::B9600, Content::Angle).is_ok());
    }

    fn report(angle_hz: Option<f64>, other: u64, content: Content) -> SetupReport {
        SetupReport {
            port: "/dev/ttyUSB0".into(),
            commands: Vec::new(),
            rate: Rate::Hz200,
            baud: Baud::B115200,
            content,
            measured_for: Duration::from_secs(2),
            angle_frames: 400,
            rate_or_acceleration_frames: other,
            bad_frames: 0,
            angle_hz,
        }
    }

    #[test]
    fn the_check_passes_the_asked_rate_and_names_what_is_off() {
        assert!(report(Some(198.0), 0, Content::Angle).check().is_ok());
        assert!(report(Some(201.0), 400, Content::All).check().is_ok());
        let off = report(Some(100.0), 0, Content::Angle).check().unwrap_err();
        assert_eq!(
            off.to_string(),
            "/dev/ttyUSB0: angle frames at 100.0 Hz, asked 200 Hz"
        );
        let none = report(None, 0, Content::Angle).check().unwrap_err();
        assert!(matches!(none, VerifyError::NoAngleFrames { .. }), "{none}");
        let extra = report(Some(200.0), 5, Content::Angle).check().unwrap_err();
        assert!(
            matches!(extra, VerifyError::UnwantedFrames { frames: 5, .. }),
            "{extra}"
        );
    }

    #[test]
    fn hex_prints_like_the_data_sheet() {
        assert_eq!(Hex(UNLOCK).to_string(), "FF AA 69 88 B5");
    }
}
