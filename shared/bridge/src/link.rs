//! The host's side of the bridge: frames out, statuses in, over a serial port or anything
//! that reads and writes bytes.
//!
//! [`BridgeLink`] is generic over `Read + Write` so the same code runs on the board's real
//! port ([`BridgeLink::open`]), on a pseudo-terminal whose other end is the HIL emulator, and
//! on an in-memory script in unit tests. Reads are expected to return within a short time
//! (a serial port's read timeout, [`READ_TIMEOUT`] for ports this module opens) so the
//! `timeout` of [`BridgeLink::hello`] and [`BridgeLink::poll_status`] holds. Every error names
//! the port and what was expected, so a bench with two serial devices says which one failed.

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use crate::protocol::{
    BoardMessage, BoardToHost, Frame, Hello, HelloAck, HelloError, HostMessage, PROTOCOL_VERSION,
    Receiver, ReceiverCounters, Schedule, SeqTracker, Status, Transmitter,
};

/// The protocol's default line speed (exact on a 16 MHz AVR with U2X).
pub const DEFAULT_BAUD: u32 = 250_000;

/// The read timeout of ports [`BridgeLink::open`] opens: short against a 5 ms period, so a
/// poll's deadline is kept to about this much.
pub const READ_TIMEOUT: Duration = Duration::from_millis(2);

/// The serial port type `serialport` opens natively on this platform.
#[cfg(unix)]
pub type NativePort = serialport::TTYPort;
/// The serial port type `serialport` opens natively on this platform.
#[cfg(windows)]
pub type NativePort = serialport::COMPort;

/// What can go wrong on the link. Each names the port.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The port could not be opened.
    #[error("cannot open the bridge port {port} at {baud} baud (8N1, no flow control)")]
    Open {
        /// The port's path.
        port: String,
        /// The requested line speed.
        baud: u32,
        /// Why.
        #[source]
        source: serialport::Error,
    },
    /// Reading, writing or flushing failed.
    #[error("bridge port {port}: {operation} failed")]
    Io {
        /// The port's name.
        port: String,
        /// `read`, `write` or `flush`.
        operation: &'static str,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The port reported end of file: the device or the other end of the pipe is gone.
    #[error("bridge port {port} closed (end of file) while waiting for {expected}")]
    Closed {
        /// The port's name.
        port: String,
        /// What the host was waiting for.
        expected: &'static str,
    },
    /// The host was asked to send a `HELLO` no board would accept.
    #[error("not sending HELLO to the bridge on {port}: {error}")]
    InvalidHello {
        /// The port's name.
        port: String,
        /// The field out of range.
        #[source]
        error: HelloError,
    },
    /// No `HELLO_ACK` arrived in time.
    #[error(
        "no HELLO_ACK from the bridge on {port} within {timeout_ms} ms ({bytes} bytes read, {frames} valid frames, \
         {rejected} rejected): expected a bridge board speaking protocol v{PROTOCOL_VERSION} at this baud rate"
    )]
    NoAnswer {
        /// The port's name.
        port: String,
        /// How long the host waited.
        timeout_ms: u128,
        /// Bytes read while waiting.
        bytes: u64,
        /// Valid board frames read while waiting (statuses: the board is alive but did not answer).
        frames: u64,
        /// Frames rejected while waiting (many: another device, baud rate or protocol).
        rejected: u64,
    },
    /// The board speaks another protocol version.
    #[error(
        "the bridge on {port} speaks protocol version {board}, this host speaks {PROTOCOL_VERSION}"
    )]
    Version {
        /// The port's name.
        port: String,
        /// The version in its `HELLO_ACK`.
        board: u8,
    },
    /// The board refused the `HELLO`.
    #[error(
        "the bridge on {port} refused HELLO (watchdog_periods {}, period_us {}, pressure_limit_counts {}); \
         firmware {}.{} keeps watchdog_periods {}, period_us {}, pressure_limit_counts {}",
        requested.watchdog_periods, requested.period_us, requested.pressure_limit_counts,
        ack.firmware_major, ack.firmware_minor, ack.watchdog_periods, ack.period_us, ack.pressure_limit_counts
    )]
    Refused {
        /// The port's name.
        port: String,
        /// What the host asked for.
        requested: Hello,
        /// The board's answer.
        ack: HelloAck,
    },
    /// The board accepted the `HELLO` but reports another configuration in force.
    #[error(
        "the bridge on {port} accepted HELLO (watchdog_periods {}, period_us {}, pressure_limit_counts {}) but \
         reports watchdog_periods {}, period_us {}, pressure_limit_counts {} in force",
        requested.watchdog_periods, requested.period_us, requested.pressure_limit_counts,
        ack.watchdog_periods, ack.period_us, ack.pressure_limit_counts
    )]
    Mismatch {
        /// The port's name.
        port: String,
        /// What the host asked for.
        requested: Hello,
        /// The board's answer.
        ack: HelloAck,
    },
}

/// What the link has done, beside its receiver's counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Frames written.
    pub frames_sent: u64,
    /// `STATUS` frames received.
    pub statuses: u64,
    /// `HELLO_ACK` frames received when none was awaited (dropped).
    pub unexpected_acks: u64,
    /// Jumps in the board's `SEQ`.
    pub seq_gaps: u64,
    /// Board frames missing in those jumps.
    pub frames_lost: u64,
}

/// The host's end of the bridge protocol over `P`.
#[derive(Debug)]
pub struct BridgeLink<P> {
    port: P,
    port_name: String,
    tx: Transmitter,
    rx: Receiver<BoardToHost>,
    seq: SeqTracker,
    counters: LinkCounters,
    buf: [u8; 256],
    /// `buf[pos..len]` is read but not yet given to the receiver.
    pos: usize,
    len: usize,
}

impl BridgeLink<NativePort> {
    /// Opens the board's serial port at `baud`, 8N1 without flow control, and drops whatever
    /// the port had buffered before (a previous session's statuses).
    pub fn open(path: &str, baud: u32) -> Result<BridgeLink<NativePort>, LinkError> {
        use serialport::SerialPort as _;
        let open_error = |source| LinkError::Open {
            port: path.to_owned(),
            baud,
            source,
        };
        let port = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(READ_TIMEOUT)
            .open_native()
            .map_err(open_error)?;
        port.clear(serialport::ClearBuffer::Input)
            .map_err(open_error)?;
        Ok(BridgeLink::new(port, path))
    }
}

impl<P: Read + Write> BridgeLink<P> {
    /// The link over `port`, named `port_name` in errors. The first frame sent has `SEQ` 0.
    pub fn new(port: P, port_name: impl Into<String>) -> BridgeLink<P> {
        BridgeLink {
            port,
            port_name: port_name.into(),
            tx: Transmitter::new(),
            rx: Receiver::new(),
            seq: SeqTracker::new(),
            counters: LinkCounters::default(),
            buf: [0; 256],
            pos: 0,
            len: 0,
        }
    }

    /// The port's name, as errors give it.
    pub fn port_name(&self) -> &str {
        &self.port_name
    }

    /// The link's counters.
    pub fn counters(&self) -> LinkCounters {
        LinkCounters {
            seq_gaps: self.seq.gaps,
            frames_lost: self.seq.lost,
            ..self.counters
        }
    }

    /// The receiver's counters: what the host rejected, by reason, and skipped bytes.
    pub fn receiver_counters(&self) -> &ReceiverCounters {
        self.rx.counters()
    }

    /// The port, for its own settings.
    pub fn port_mut(&mut self) -> &mut P {
        &mut self.port
    }

    /// Configures the board and waits up to `timeout` for its acceptance. Statuses that
    /// arrive before the answer are from the previous configuration and are dropped.
    ///
    /// A refused `HELLO`, another protocol version, a configuration in force other than the
    /// one asked for, or silence are errors: in each case the board keeps its valves closed
    /// and the host must not start sending schedules.
    pub fn hello(&mut self, hello: Hello, timeout: Duration) -> Result<HelloAck, LinkError> {
        hello.check().map_err(|error| LinkError::InvalidHello {
            port: self.port_name.clone(),
            error,
        })?;
        let start = *self.rx.counters();
        self.send(&HostMessage::Hello(hello))?;
        let deadline = Instant::now() + timeout;
        loop {
            let Some(frame) = self.next_frame(deadline, "HELLO_ACK")? else {
                let now = *self.rx.counters();
                return Err(LinkError::NoAnswer {
                    port: self.port_name.clone(),
                    timeout_ms: timeout.as_millis(),
                    bytes: now.bytes_read - start.bytes_read,
                    frames: now.frames - start.frames,
                    rejected: now.bad_frames() - start.bad_frames(),
                });
            };
            let BoardMessage::HelloAck(ack) = frame.message else {
                continue;
            };
            let port = self.port_name.clone();
            return if ack.protocol != PROTOCOL_VERSION {
                Err(LinkError::Version {
                    port,
                    board: ack.protocol,
                })
            } else if !ack.accepted {
                Err(LinkError::Refused {
                    port,
                    requested: hello,
                    ack,
                })
            } else if (
                ack.watchdog_periods,
                ack.period_us,
                ack.pressure_limit_counts,
            ) != (
                hello.watchdog_periods,
                hello.period_us,
                hello.pressure_limit_counts,
            ) {
                Err(LinkError::Mismatch {
                    port,
                    requested: hello,
                    ack,
                })
            } else {
                Ok(ack)
            };
        }
    }

    /// Sends one window's schedule.
    pub fn send_schedule(&mut self, schedule: &Schedule) -> Result<(), LinkError> {
        self.send(&HostMessage::Schedule(*schedule))
    }

    /// Sends `STOP`: the board closes both valves and refuses schedules until the next `HELLO`.
    pub fn stop(&mut self) -> Result<(), LinkError> {
        self.send(&HostMessage::Stop)
    }

    /// The next `STATUS`, waiting up to `timeout`; `None` if none arrived in time. Frames the
    /// host rejects are counted and skipped; so are `HELLO_ACK`s nobody waits for.
    pub fn poll_status(&mut self, timeout: Duration) -> Result<Option<Status>, LinkError> {
        let deadline = Instant::now() + timeout;
        while let Some(frame) = self.next_frame(deadline, "STATUS")? {
            match frame.message {
                BoardMessage::Status(status) => return Ok(Some(status)),
                BoardMessage::HelloAck(_) => self.counters.unexpected_acks += 1,
            }
        }
        Ok(None)
    }

    fn send(&mut self, message: &HostMessage) -> Result<(), LinkError> {
        let frame = self.tx.frame(message);
        self.port
            .write_all(frame.as_bytes())
            .map_err(|e| self.io_error("write", e))?;
        self.port.flush().map_err(|e| self.io_error("flush", e))?;
        self.counters.frames_sent += 1;
        Ok(())
    }

    fn io_error(&self, operation: &'static str, source: io::Error) -> LinkError {
        LinkError::Io {
            port: self.port_name.clone(),
            operation,
            source,
        }
    }

    /// The next valid board frame, reading until `deadline`. Bytes already read are always
    /// decoded first, and the port is read at least once, so a zero timeout returns what has
    /// arrived (on a port whose own timeout is zero, without waiting).
    fn next_frame(
        &mut self,
        deadline: Instant,
        expected: &'static str,
    ) -> Result<Option<Frame<BoardMessage>>, LinkError> {
        let mut read = false;
        loop {
            let mut input = &self.buf[self.pos..self.len];
            while let Some(event) = self.rx.poll(&mut input) {
                if let Ok(frame) = event {
                    self.pos = self.len - input.len();
                    self.seq.observe(frame.seq);
                    if matches!(frame.message, BoardMessage::Status(_)) {
                        self.counters.statuses += 1;
                    }
                    return Ok(Some(frame));
                }
            }
            self.pos = 0;
            self.len = 0;
            if read && Instant::now() >= deadline {
                return Ok(None);
            }
            read = true;
            match self.port.read(&mut self.buf) {
                Ok(0) => {
                    return Err(LinkError::Closed {
                        port: self.port_name.clone(),
                        expected,
                    });
                }
                Ok(n) => self.len = n.min(self.buf.len()),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut
                            | io::ErrorKind::WouldBlock
                            | io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(self.io_error("read", e)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::{BoardCore, FirmwareInfo};
    use crate::protocol::{
        Edge, Edges, Encode, Faults, HostToBoard, MAX_FRAME_LEN, PRESSURE_LIMIT_OFF,
    };

    /// A port that answers from a script and times out when it runs dry, like a serial port.
    struct Scripted {
        input: Vec<u8>,
        pos: usize,
        written: Vec<u8>,
        eof: bool,
        /// Most bytes one read returns.
        chunk: usize,
    }

    impl Scripted {
        fn new(input: Vec<u8>) -> Scripted {
            Scripted {
                input,
                pos: 0,
                written: Vec::new(),
                eof: false,
                chunk: 7,
            }
        }
    }

    impl Read for Scripted {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            // A few bytes at a time, so frames are split across reads.
            let n = (self.input.len() - self.pos).min(buf.len()).min(self.chunk);
            if n == 0 {
                return if self.eof {
                    Ok(0)
                } else {
                    Err(io::ErrorKind::TimedOut.into())
                };
            }
            buf[..n].copy_from_slice(&self.input[self.pos..self.pos + n]);
            self.pos += n;
            Ok(n)
        }
    }

    impl Write for Scripted {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            self.written.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    fn vector(name: &str) -> Vec<u8> {
        let text = include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../firmware/bridge/test/vectors.txt"
        ));
        let line = text
            .lines()
            .find(|l| l.split(' ').nth(1) == Some(name))
            .unwrap();
        let hex = line.split(' ').nth(2).unwrap();
        (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
            .collect()
    }

    fn ack(accepted: bool, protocol: u8, hello: Hello, seq: u16) -> Vec<u8> {
        BoardMessage::HelloAck(HelloAck {
            accepted,
            protocol,
            firmware_major: 1,
            firmware_minor: 0,
            adc_bits: 10,
            watchdog_periods: hello.watchdog_periods,
            period_us: hello.period_us,
            pressure_limit_counts: hello.pressure_limit_counts,
        })
        .encode(seq)
        .as_bytes()
        .to_vec()
    }

    fn status(tick: u32, seq: u16) -> Vec<u8> {
        BoardMessage::Status(Status {
            tick,
            board_time_us: tick * 5000,
            chamber_counts: 100,
            supply_counts: 700,
            coils: [false, false],
            faults: Faults::NONE,
            last_window: None,
            bad_frames: 0,
        })
        .encode(seq)
        .as_bytes()
        .to_vec()
    }

    const SHORT: Duration = Duration::from_millis(30);

    #[test]
    fn hello_then_schedule_write_the_vectors_bytes() {
        let hello = Hello::new(2, 5000, 900);
        let mut script = status(0, 0);
        script.extend(vector("hello_ack_accepted"));
        let mut link = BridgeLink::new(Scripted::new(script), "script");
        let ack = link.hello(hello, SHORT).unwrap();
        assert_eq!((ack.firmware_major, ack.adc_bits), (1, 10));
        let charge = Edges::new(&[Edge {
            offset_us: 1200,
            on: true,
        }])
        .unwrap();
        link.send_schedule(&Schedule {
            window: 0,
            initial: [false, false],
            edges: [charge, Edges::NONE],
        })
        .unwrap();
        let mut want = vector("hello_default");
        want.extend(vector("schedule_charge_on"));
        assert_eq!(link.port.written, want);
        assert_eq!(link.counters().frames_sent, 2);
    }

    #[test]
    fn hello_errors_name_the_port_and_what_was_expected() {
        let hello = Hello::new(2, 5000, PRESSURE_LIMIT_OFF);
        let refused = BridgeLink::new(
            Scripted::new(ack(false, 1, Hello::new(2, 5000, 900), 0)),
            "/dev/ttyBRIDGE",
        )
        .hello(hello, SHORT);
        let e = refused.unwrap_err();
        assert!(matches!(e, LinkError::Refused { .. }), "{e}");
        assert!(
            e.to_string().contains("/dev/ttyBRIDGE refused HELLO"),
            "{e}"
        );

        let e = BridgeLink::new(Scripted::new(ack(false, 2, hello, 0)), "/dev/ttyBRIDGE")
            .hello(hello, SHORT)
            .unwrap_err();
        assert!(matches!(e, LinkError::Version { board: 2, .. }), "{e}");
        assert!(e.to_string().contains("speaks protocol version 2"), "{e}");

        let e = BridgeLink::new(
            Scripted::new(ack(true, 1, Hello::new(3, 5000, 900), 0)),
            "p",
        )
        .hello(hello, SHORT)
        .unwrap_err();
        assert!(matches!(e, LinkError::Mismatch { .. }), "{e}");

        // Another device at another speed: bytes, but no valid frame.
        let noise: Vec<u8> = (0..400u32)
            .map(|i| (i * 37 % 251) as u8 | 0x80)
            .chain([0xA5, 0x5A, 60, 0])
            .collect();
        let e = BridgeLink::new(Scripted::new(noise), "/dev/ttyWT931")
            .hello(hello, SHORT)
            .unwrap_err();
        let LinkError::NoAnswer {
            ref port,
            bytes,
            frames,
            rejected,
            ..
        } = e
        else {
            panic!("{e}")
        };
        assert_eq!(
            (port.as_str(), bytes, frames, rejected),
            ("/dev/ttyWT931", 404, 0, 1)
        );
        assert!(
            e.to_string()
                .starts_with("no HELLO_ACK from the bridge on /dev/ttyWT931 within 30 ms"),
            "{e}"
        );

        let mut closed = Scripted::new(Vec::new());
        closed.eof = true;
        let e = BridgeLink::new(closed, "pipe")
            .hello(hello, SHORT)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "bridge port pipe closed (end of file) while waiting for HELLO_ACK"
        );

        let mut link = BridgeLink::new(Scripted::new(Vec::new()), "p");
        let e = link.hello(Hello::new(0, 5000, 900), SHORT).unwrap_err();
        assert!(matches!(e, LinkError::InvalidHello { .. }), "{e}");
        assert!(link.port.written.is_empty(), "an invalid HELLO is not sent");
    }

    #[test]
    fn poll_status_counts_rejected_frames_and_seq_gaps() {
        let mut script = status(0, 10);
        let mut corrupt = status(1, 11);
        corrupt[10] ^= 1;
        script.extend(corrupt);
        script.extend(ack(true, 1, Hello::new(2, 5000, 900), 12));
        script.extend(status(2, 13));
        let mut link = BridgeLink::new(Scripted::new(script), "p");
        assert_eq!(link.poll_status(SHORT).unwrap().map(|s| s.tick), Some(0));
        assert_eq!(link.poll_status(SHORT).unwrap().map(|s| s.tick), Some(2));
        assert_eq!(link.poll_status(SHORT).unwrap(), None);
        let c = link.counters();
        assert_eq!(
            (c.statuses, c.unexpected_acks, c.seq_gaps, c.frames_lost),
            (2, 1, 1, 1)
        );
        assert_eq!(link.receiver_counters().bad_crc, 1);
    }

    #[test]
    fn a_zero_timeout_returns_what_has_arrived() {
        let mut script = status(0, 0);
        script.extend(status(1, 1));
        let mut port = Scripted::new(script);
        port.chunk = 1000;
        let mut link = BridgeLink::new(port, "p");
        // The first call reads; the bytes after the first frame stay in the link's buffer.
        assert_eq!(link.poll_status(SHORT).unwrap().map(|s| s.tick), Some(0));
        link.port.pos = link.port.input.len();
        assert_eq!(
            link.poll_status(Duration::ZERO).unwrap().map(|s| s.tick),
            Some(1)
        );
    }

    /// The board's side of the pty test: `BoardCore` behind a receiver, ticking in real time,
    /// until told to end or for 30 s at most (a guard against a test that hangs). Returns
    /// every status it sent.
    #[cfg(unix)]
    fn run_board(
        mut port: serialport::TTYPort,
        end: &std::sync::atomic::AtomicBool,
    ) -> Vec<Status> {
        use std::sync::atomic::Ordering;
        let started = Instant::now();
        let mut core = BoardCore::new(FirmwareInfo::REFERENCE);
        let mut rx = Receiver::<HostToBoard>::new();
        let mut tx = Transmitter::new();
        let mut sent = Vec::new();
        let mut tick_start = Instant::now();
        let mut buf = [0u8; MAX_FRAME_LEN];
        let mut write = |port: &mut serialport::TTYPort, message: &BoardMessage| {
            port.write_all(tx.frame(message).as_bytes()).unwrap();
        };
        while !end.load(Ordering::Relaxed) && started.elapsed() < Duration::from_secs(30) {
            let now = Instant::now();
            let period = Duration::from_micros(u64::from(core.period_us()));
            if now >= tick_start + period || sent.is_empty() {
                if !sent.is_empty() {
                    tick_start += period;
                }
                let status = core.on_tick(512, 700, started.elapsed().as_micros() as u32);
                write(&mut port, &BoardMessage::Status(status));
                sent.push(status);
                continue;
            }
            let n = match port.read(&mut buf) {
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::TimedOut => 0,
                Err(e) => panic!("board read: {e}"),
            };
            let mut input = &buf[..n];
            while let Some(event) = rx.poll(&mut input) {
                match event {
                    Ok(frame) => {
                        let at_us =
                            tick_start.elapsed().as_micros().min(u128::from(u32::MAX)) as u32;
                        let reply = core.on_frame(&frame.message, at_us);
                        if let Some(reply) = reply {
                            write(&mut port, &reply);
                        }
                        if let Some(BoardMessage::HelloAck(HelloAck { accepted: true, .. })) = reply
                        {
                            // Tick 0 starts at the HELLO.
                            tick_start = Instant::now();
                            let status =
                                core.on_tick(512, 700, started.elapsed().as_micros() as u32);
                            write(&mut port, &BoardMessage::Status(status));
                            sent.push(status);
                        }
                    }
                    Err(reason) => core.on_rejected(&reason),
                }
            }
        }
        sent
    }

    #[cfg(unix)]
    #[test]
    fn host_link_against_the_board_core_over_a_pty() {
        use serialport::SerialPort as _;
        use std::sync::atomic::{AtomicBool, Ordering};
        let (mut board_end, mut host_end) = serialport::TTYPort::pair().unwrap();
        board_end.set_timeout(READ_TIMEOUT).unwrap();
        host_end.set_timeout(READ_TIMEOUT).unwrap();
        let name = host_end.name().unwrap_or_default();
        let end = std::sync::Arc::new(AtomicBool::new(false));
        let board = {
            let end = end.clone();
            std::thread::Builder::new()
                .name("board".into())
                .spawn(move || run_board(board_end, &end))
                .unwrap()
        };
        let mut link = BridgeLink::new(host_end, name);
        let wait = Duration::from_secs(5);

        let first = link
            .poll_status(wait)
            .unwrap()
            .expect("the unconfigured board sends statuses");
        assert!(
            first.faults.contains(Faults::UNCONFIGURED),
            "{}",
            first.faults
        );

        // 20 ms periods leave time for a shared machine to answer each status in its window.
        let hello = Hello::new(2, 20000, PRESSURE_LIMIT_OFF);
        let ack = link.hello(hello, wait).unwrap();
        assert_eq!((ack.period_us, ack.watchdog_periods), (20000, 2));

        let charging = Schedule {
            window: 0,
            initial: [true, false],
            edges: [Edges::NONE, Edges::NONE],
        };
        let mut statuses = Vec::new();
        while let Some(s) = link.poll_status(wait).unwrap() {
            statuses.push(s);
            if s.faults.contains(Faults::UNCONFIGURED) {
                continue;
            }
            if s.tick < 10 {
                link.send_schedule(&Schedule {
                    window: s.tick + 1,
                    ..charging
                })
                .unwrap();
            } else if s.faults.contains(Faults::WATCHDOG) && s.tick > 12 {
                break;
            }
        }
        link.stop().unwrap();
        let stopped = loop {
            let s = link
                .poll_status(wait)
                .unwrap()
                .expect("statuses go on after STOP");
            if s.faults.contains(Faults::STOPPED) {
                break s;
            }
        };
        assert_eq!(stopped.coils, [false, false]);
        end.store(true, Ordering::Relaxed);
        let sent = board.join().unwrap();

        // The board's last accepted window, as it reports it once the host went quiet.
        let configured: Vec<Status> = statuses
            .into_iter()
            .filter(|s| !s.faults.contains(Faults::UNCONFIGURED))
            .collect();
        let last = configured.last().unwrap();
        let last_window = last.last_window.expect("some schedules were accepted");
        assert!((1..=10).contains(&last_window), "{last_window}");
        for s in configured.iter().filter(|s| s.tick > last_window) {
            let want_watchdog = s.tick >= last_window + 2;
            assert_eq!(
                s.faults.contains(Faults::WATCHDOG),
                want_watchdog,
                "tick {}: {}",
                s.tick,
                s.faults
            );
            assert_eq!(
                s.coils,
                if want_watchdog {
                    [false, false]
                } else {
                    [true, false]
                },
                "tick {}",
                s.tick
            );
        }
        assert!(
            configured.iter().any(|s| s.tick == last_window + 2),
            "the host saw the watchdog tick"
        );
        // What the host received is what the board sent, in order, none lost or rejected.
        let sent_configured: Vec<Status> = sent
            .iter()
            .copied()
            .filter(|s| !s.faults.contains(Faults::UNCONFIGURED))
            .collect();
        assert_eq!(&sent_configured[..configured.len()], &configured[..]);
        let c = link.counters();
        assert_eq!(
            (
                c.seq_gaps,
                c.frames_lost,
                link.receiver_counters().bad_frames()
            ),
            (0, 0, 0)
        );
        assert_eq!(
            sent.last().map(|s| s.faults.contains(Faults::STOPPED)),
            Some(true)
        );
    }
}
