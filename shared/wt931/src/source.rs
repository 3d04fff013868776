//! Acquisition: a thread reads the port, parses, and keeps the latest angle reading.
//!
//! The control loop runs at its own period and must never wait on the UART, so the reading is
//! handed over through a single-writer sequence lock ([`LatestCell`]): the reader thread is the
//! only writer, a reader of [`Wt931Source::latest`] never blocks it and never sees half of one
//! reading and half of the next. Each reading carries its arrival time on the caller's clock
//! ([`ArrivalClock`]), so the consumer decides how old is too old ([`Wt931Source::latest_fresh`])
//! with the same clock it runs on: a device that stops streaming, a cable pulled out, a port
//! that errors all show up as a reading that ages, whatever the cause.

use std::fmt;
use std::io::{self, Read};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering, fence};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use frsba_sensor::wt931::{Axis, Frame, Parser};
use serialport::SerialPort as _;

/// Read timeout on the port: how long the reader thread waits for a byte before it looks at the
/// stop flag again, so dropping the source takes at most about this long.
pub const READ_TIMEOUT: Duration = Duration::from_millis(50);

/// Pause after a read error before the next read, so a port that fails at once on every read
/// (a USB adapter unplugged) does not spin a core.
pub const ERROR_BACKOFF: Duration = Duration::from_millis(10);

/// Where arrival times come from: nanoseconds on a monotonic clock the consumer shares.
///
/// The sensor service passes CLOCK_MONOTONIC (the clock of its sample headers); tests and tools
/// use [`ArrivalClock::since`], an [`Instant`] base.
#[derive(Clone)]
pub struct ArrivalClock(Arc<dyn Fn() -> u64 + Send + Sync>);

impl ArrivalClock {
    /// A clock from a function returning monotonic nanoseconds.
    pub fn new(now_ns: impl Fn() -> u64 + Send + Sync + 'static) -> Self {
        Self(Arc::new(now_ns))
    }

    /// Nanoseconds since `base`.
    pub fn since(base: Instant) -> Self {
        Self::new(move || u64::try_from(base.elapsed().as_nanos()).unwrap_or(u64::MAX))
    }

    /// Now, ns.
    pub fn now_ns(&self) -> u64 {
        (self.0)()
    }
}

impl fmt::Debug for ArrivalClock {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ArrivalClock(now_ns = {})", self.now_ns())
    }
}

/// One angle frame's chosen axis, as it arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reading {
    /// Raw counts of the configured axis (`180/32768` deg each, before calibration).
    pub counts: i16,
    /// When the read that completed the frame returned, on the source's [`ArrivalClock`], ns.
    /// Frames completed by the same read share it: at most one read late (a byte is 87 µs at
    /// 115200 baud, and a read returns as soon as bytes are there).
    pub arrival_ns: u64,
    /// 1 for the first angle frame, +1 per angle frame: a consumer sees how many it missed.
    pub seq: u64,
}

/// Why [`Wt931Source::latest_fresh`] has no reading to give.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Stale {
    #[error("no angle frame has arrived yet")]
    NoReading,
    #[error("the latest angle frame is {age_ns} ns old (limit {max_age_ns} ns)")]
    TooOld { age_ns: u64, max_age_ns: u64 },
}

/// What the reader thread has seen. Each counter is read on its own (they are not one
/// snapshot), and each only grows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Bytes read from the port.
    pub bytes: u64,
    /// Frames with a good checksum, of any type: `angle_frames + other_frames`.
    pub frames: u64,
    /// Angle frames (each one a [`Reading`]).
    pub angle_frames: u64,
    /// Frames with a good checksum that are not angles (acceleration, rate, or a type the
    /// parser does not decode): the device streams more than it needs to.
    pub other_frames: u64,
    /// Frames rejected for a bad checksum.
    pub bad_frames: u64,
    /// Bytes dropped while looking for a start byte.
    pub skipped_bytes: u64,
    /// Reads that failed with an error other than a timeout.
    pub read_errors: u64,
}

/// Errors of [`Wt931Source`] construction.
/// The OS's error is the [`std::error::Error::source`], not repeated in the message (a
/// caller printing the chain would print it twice).
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("{port}: cannot open at {baud} baud")]
    Open {
        port: String,
        baud: u32,
        source: serialport::Error,
    },
    #[error("{name}: cannot start the reader thread")]
    Spawn { name: String, source: io::Error },
}

/// The WT931's latest angle reading, kept up to date by a reader thread.
#[derive(Debug)]
pub struct Wt931Source {
    name: String,
    clock: ArrivalClock,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Wt931Source {
    /// Open `port` at `baud` (8N1) and read `axis` of every angle frame.
    ///
    /// Bytes the OS buffered before the open are discarded: stamped on arrival at the reader,
    /// they would pass for a fresh reading.
    pub fn open(
        port: &str,
        baud: u32,
        axis: Axis,
        clock: ArrivalClock,
    ) -> Result<Self, SourceError> {
        let error = |source| SourceError::Open {
            port: port.to_string(),
            baud,
            source,
        };
        let serial = crate::port_builder(port, baud, READ_TIMEOUT)
            .open_native()
            .map_err(error)?;
        serial
            .clear(serialport::ClearBuffer::Input)
            .map_err(error)?;
        Self::from_reader(port, serial, axis, clock)
    }

    /// Read any byte stream (a pty, a file, an in-memory capture). `name` names it in errors.
    /// The stream's reads must return now and then (data, a timeout error, or the end): the
    /// stop flag is looked at between reads, so a read that blocks forever blocks the drop.
    /// At the end of the stream (a read of 0 bytes) the thread stops; [`Self::ended`] says so.
    pub fn from_reader<R: Read + Send + 'static>(
        name: &str,
        reader: R,
        axis: Axis,
        clock: ArrivalClock,
    ) -> Result<Self, SourceError> {
        let shared = Arc::new(Shared::default());
        let thread = std::thread::Builder::new()
            .name("wt931-reader".into())
            .spawn({
                let shared = shared.clone();
                let clock = clock.clone();
                move || read_loop(reader, axis, &clock, &shared)
            })
            .map_err(|source| SourceError::Spawn {
                name: name.to_string(),
                source,
            })?;
        Ok(Self {
            name: name.to_string(),
            clock,
            shared,
            thread: Some(thread),
        })
    }

    /// The port or stream name given at construction.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Now on the clock readings are stamped with, ns.
    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    /// The latest reading, however old; `None` before the first angle frame.
    pub fn latest(&self) -> Option<Reading> {
        self.shared.latest.load()
    }

    /// The latest reading if it arrived at most `max_age_ns` before `now_ns` (both on the
    /// source's clock). A reading stamped after `now_ns` (a `now_ns` taken just before it
    /// arrived) has age 0.
    pub fn latest_fresh(&self, now_ns: u64, max_age_ns: u64) -> Result<Reading, Stale> {
        let reading = self.latest().ok_or(Stale::NoReading)?;
        let age_ns = now_ns.saturating_sub(reading.arrival_ns);
        if age_ns > max_age_ns {
            return Err(Stale::TooOld { age_ns, max_age_ns });
        }
        Ok(reading)
    }

    /// The counters so far.
    pub fn counters(&self) -> Counters {
        let c = &self.shared.counters;
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        Counters {
            bytes: get(&c.bytes),
            frames: get(&c.frames),
            angle_frames: get(&c.angle_frames),
            other_frames: get(&c.other_frames),
            bad_frames: get(&c.bad_frames),
            skipped_bytes: get(&c.skipped_bytes),
            read_errors: get(&c.read_errors),
        }
    }

    /// The last read error (counted in [`Counters::read_errors`]), as the OS told it.
    pub fn last_read_error(&self) -> Option<String> {
        self.shared
            .last_error
            .lock()
            .map(|e| e.clone())
            .unwrap_or_else(|poisoned| poisoned.into_inner().clone())
    }

    /// Whether the stream ended (a read returned 0 bytes) and the reader thread stopped.
    pub fn ended(&self) -> bool {
        self.shared.ended.load(Ordering::Acquire)
    }
}

impl Drop for Wt931Source {
    /// Stop the reader thread and wait for it: the port is closed when the source is gone.
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(thread) = self.thread.take() {
            // A panic of the reader thread is a bug already reported on stderr by the panic
            // hook; a drop has nobody to hand it to.
            let _ = thread.join();
        }
    }
}

#[derive(Debug, Default)]
struct Shared {
    latest: LatestCell,
    counters: AtomicCounters,
    last_error: Mutex<Option<String>>,
    stop: AtomicBool,
    ended: AtomicBool,
}

#[derive(Debug, Default)]
struct AtomicCounters {
    bytes: AtomicU64,
    frames: AtomicU64,
    angle_frames: AtomicU64,
    other_frames: AtomicU64,
    bad_frames: AtomicU64,
    skipped_bytes: AtomicU64,
    read_errors: AtomicU64,
}

fn read_loop<R: Read>(mut reader: R, axis: Axis, clock: &ArrivalClock, shared: &Shared) {
    let mut parser = Parser::new();
    let mut buf = [0u8; 256];
    let mut bytes = 0u64;
    let mut angle_frames = 0u64;
    let mut decoded_other = 0u64;
    let mut read_errors = 0u64;
    let c = &shared.counters;
    while !shared.stop.load(Ordering::Acquire) {
        match reader.read(&mut buf) {
            Ok(0) => {
                shared.ended.store(true, Ordering::Release);
                return;
            }
            Ok(n) => {
                let arrival_ns = clock.now_ns();
                bytes += n as u64;
                for &byte in &buf[..n] {
                    match parser.push(byte) {
                        Some(Frame::Angles(angles)) => {
                            angle_frames += 1;
                            shared.latest.store(Reading {
                                counts: angles.counts(axis),
                                arrival_ns,
                                seq: angle_frames,
                            });
                        }
                        Some(_) => decoded_other += 1,
                        None => {}
                    }
                }
                let stats = parser.stats();
                let other = decoded_other + stats.ignored_frames;
                c.bytes.store(bytes, Ordering::Relaxed);
                c.frames.store(angle_frames + other, Ordering::Relaxed);
                c.angle_frames.store(angle_frames, Ordering::Relaxed);
                c.other_frames.store(other, Ordering::Relaxed);
                c.bad_frames.store(stats.bad_frames, Ordering::Relaxed);
                c.skipped_bytes
                    .store(stats.skipped_bytes, Ordering::Relaxed);
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut
                        | io::ErrorKind::WouldBlock
                        | io::ErrorKind::Interrupted
                ) => {}
            Err(e) => {
                read_errors += 1;
                c.read_errors.store(read_errors, Ordering::Relaxed);
                let mut last = shared
                    .last_error
                    .lock()
                    .unwrap_or_else(|poisoned| poisoned.into_inner());
                *last = Some(e.to_string());
                drop(last);
                std::thread::sleep(ERROR_BACKOFF);
            }
        }
    }
}

/// The latest [`Reading`] behind a sequence lock with one writer (the reader thread).
///
/// The writer makes `version` odd, writes the fields, makes it even again; a reader copies the
/// fields between two reads of an equal, even `version`, and retries otherwise. The reader
/// never blocks the writer (a mutex would let a preempted control loop hold up the UART), and
/// a retry is rare: the writer stores at most once per frame, every few milliseconds.
#[derive(Debug, Default)]
struct LatestCell {
    version: AtomicU64,
    counts: AtomicU64,
    arrival_ns: AtomicU64,
    /// 0: nothing stored yet.
    seq: AtomicU64,
}

impl LatestCell {
    /// Only one thread may store.
    fn store(&self, reading: Reading) {
        let v = self.version.load(Ordering::Relaxed);
        self.version.store(v.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        // `counts` travels as its 16 bits.
        self.counts
            .store(u64::from(reading.counts as u16), Ordering::Relaxed);
        self.arrival_ns.store(reading.arrival_ns, Ordering::Relaxed);
        self.seq.store(reading.seq, Ordering::Relaxed);
        self.version.store(v.wrapping_add(2), Ordering::Release);
    }

    fn load(&self) -> Option<Reading> {
        loop {
            let before = self.version.load(Ordering::Acquire);
            if before % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let counts = self.counts.load(Ordering::Relaxed) as u16 as i16;
            let arrival_ns = self.arrival_ns.load(Ordering::Relaxed);
            let seq = self.seq.load(Ordering::Relaxed);
            fence(Ordering::Acquire);
            if self.version.load(Ordering::Relaxed) == before {
                return (seq != 0).then_some(Reading {
                    counts,
                    arrival_ns,
                    seq,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_sensor::wt931::{Acceleration, Angles, encode};
    use std::io::Cursor;

    fn angles(roll: i16, pitch: i16, yaw: i16) -> Frame {
        Frame::Angles(Angles {
            raw: [roll, pitch, yaw],
            version: 0x2107,
        })
    }

    /// Wait until `done` holds; a watchdog, not a timing assertion: the limit is far above
    /// any plausible delay and only keeps a broken test from hanging.
    fn eventually(what: &str, mut done: impl FnMut() -> bool) {
        let deadline = Instant::now() + Duration::from_secs(20);
        while !done() {
            assert!(Instant::now() < deadline, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    #[test]
    fn an_in_memory_stream_gives_the_last_angle_frame_and_exact_counters() {
        let mut stream = vec![0x00, 0x13];
        stream.extend(angles(1, 2, 3).encode());
        stream.extend(
            Frame::Acceleration(Acceleration {
                raw: [0, 0, 2048],
                temperature_raw: 2500,
            })
            .encode(),
        );
        let mut bad = angles(9, 9, 9).encode();
        bad[10] ^= 1;
        stream.extend(bad);
        stream.extend(encode(0x54, [0; 4])); // magnetometer: good sum, not decoded
        stream.extend(angles(-100, 200, -300).encode());
        let len = stream.len() as u64;
        let source = Wt931Source::from_reader(
            "memory",
            Cursor::new(stream),
            Axis::Pitch,
            ArrivalClock::new(|| 42),
        )
        .unwrap();
        eventually("the end of the stream", || source.ended());
        assert_eq!(
            source.latest(),
            Some(Reading {
                counts: 200,
                arrival_ns: 42,
                seq: 2
            })
        );
        assert_eq!(
            source.counters(),
            Counters {
                bytes: len,
                frames: 4,
                angle_frames: 2,
                other_frames: 2,
                bad_frames: 1,
                skipped_bytes: 2 + 11,
                read_errors: 0,
            }
        );
        assert_eq!(source.latest_fresh(42 + 5, 5).unwrap().seq, 2);
        assert_eq!(
            source.latest_fresh(42 + 6, 5),
            Err(Stale::TooOld {
                age_ns: 6,
                max_age_ns: 5
            })
        );
        // A `now` taken just before the frame arrived: age 0, not an underflow.
        assert!(source.latest_fresh(0, 0).is_ok());
    }

    #[test]
    fn no_angle_frame_is_no_reading() {
        let source = Wt931Source::from_reader(
            "memory",
            Cursor::new(vec![0x55; 5]),
            Axis::Roll,
            ArrivalClock::new(|| 0),
        )
        .unwrap();
        eventually("the end of the stream", || source.ended());
        assert_eq!(source.latest(), None);
        assert_eq!(source.latest_fresh(0, u64::MAX), Err(Stale::NoReading));
    }

    /// A reader that fails twice, then delivers a frame, then ends.
    struct Flaky {
        calls: usize,
    }

    impl Read for Flaky {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            self.calls += 1;
            match self.calls {
                1 => Err(io::Error::new(io::ErrorKind::TimedOut, "quiet line")),
                2 | 3 => Err(io::Error::other("input/output error")),
                4 => {
                    let frame = angles(7, 8, 9).encode();
                    buf[..frame.len()].copy_from_slice(&frame);
                    Ok(frame.len())
                }
                _ => Ok(0),
            }
        }
    }

    #[test]
    fn read_errors_are_counted_and_kept_timeouts_are_not_and_reading_goes_on() {
        let source = Wt931Source::from_reader(
            "flaky",
            Flaky { calls: 0 },
            Axis::Yaw,
            ArrivalClock::new(|| 1),
        )
        .unwrap();
        eventually("the end of the stream", || source.ended());
        assert_eq!(source.counters().read_errors, 2);
        assert_eq!(
            source.last_read_error().as_deref(),
            Some("input/output error")
        );
        assert_eq!(source.latest().map(|r| r.counts), Some(9));
    }

    #[test]
    fn a_port_that_does_not_exist_is_named_with_the_os_error() {
        let err = Wt931Source::open(
            "/dev/frsba-no-such-port",
            115_200,
            Axis::Roll,
            ArrivalClock::since(Instant::now()),
        )
        .unwrap_err();
        assert_eq!(
            err.to_string(),
            "/dev/frsba-no-such-port: cannot open at 115200 baud"
        );
        let os = std::error::Error::source(&err).unwrap().to_string();
        assert!(os.to_lowercase().contains("no such file"), "{os}");
    }

    #[test]
    fn the_sequence_lock_never_mixes_two_readings() {
        // Every stored reading has counts == seq's low bits and arrival == 3·seq: a torn read
        // would break one of the two equalities.
        let cell = Arc::new(LatestCell::default());
        let writer = std::thread::spawn({
            let cell = cell.clone();
            move || {
                for seq in 1..=200_000u64 {
                    cell.store(Reading {
                        counts: seq as u16 as i16,
                        arrival_ns: 3 * seq,
                        seq,
                    });
                }
            }
        });
        let mut last = 0;
        while last < 200_000 {
            if let Some(r) = cell.load() {
                assert_eq!(r.counts, r.seq as u16 as i16, "{r:?}");
                assert_eq!(r.arrival_ns, 3 * r.seq, "{r:?}");
                assert!(r.seq >= last, "went back from {last} to {r:?}");
                last = r.seq;
            }
        }
        writer.join().unwrap();
    }
}
