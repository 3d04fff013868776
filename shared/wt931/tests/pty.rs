//! The source and the setup against an emulated WT931 on a pseudo-terminal pair: the code
//! under test opens the slave side by its path, as it opens a real port, and the emulated
//! device reads and writes the master side.
//!
//! Nothing here asserts a maximum time: waits are "eventually" loops with a watchdog far above
//! any plausible delay, and the rate the setup measures is checked with the library's own
//! tolerance against a device paced by deadlines (a late write is caught up, not lost).
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::io::{ErrorKind, Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use frsba_sensor::wt931::{Angles, Axis, Frame};
use frsba_wt931::setup::{self, Baud, Content, Rate, SAVE_AT_NEW_BAUD, VerifyError};
use frsba_wt931::{ArrivalClock, Stale, Wt931Source};
use serialport::{SerialPort, TTYPort};

fn eventually(what: &str, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !done() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The angle frame number `k` (1-based) of the emulated device: pitch = k, so a reading tells
/// which frame it came from.
fn frame(k: u64) -> Frame {
    Frame::Angles(Angles {
        raw: [-7, k as i16, 1000],
        version: 0x2107,
    })
}

/// Write angle frames at `rate_hz` on `master` until `stop`, paced by deadlines; returns the
/// master (kept open: closing it would hang up the slave) and the number of frames written.
fn stream(mut master: TTYPort, rate_hz: f64, stop: Arc<AtomicBool>) -> JoinHandle<(TTYPort, u64)> {
    std::thread::Builder::new()
        .name("emulated-wt931".into())
        .spawn(move || {
            let period = Duration::from_secs_f64(1.0 / rate_hz);
            let mut next = Instant::now();
            let mut written = 0;
            while !stop.load(Ordering::Acquire) {
                written += 1;
                master.write_all(&frame(written).encode()).unwrap();
                next += period;
                if let Some(wait) = next.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
            (master, written)
        })
        .unwrap()
}

#[test]
fn the_source_reads_a_200_hz_device_and_goes_stale_when_it_stops() {
    let (master, slave) = TTYPort::pair().unwrap();
    let path = slave.name().unwrap();
    let source = Wt931Source::open(
        &path,
        115_200,
        Axis::Pitch,
        ArrivalClock::since(Instant::now()),
    )
    .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let device = stream(master, 200.0, stop.clone());

    let max_age_ns = 50_000_000;
    eventually("100 readings", || {
        source.latest().is_some_and(|r| r.seq >= 100)
    });
    let fresh = source.latest_fresh(source.now_ns(), max_age_ns);
    // The device writes every 5 ms: the latest reading is far younger than 50 ms, unless this
    // thread was descheduled right here, which a second look rules out.
    let fresh = fresh.or_else(|_| source.latest_fresh(source.now_ns(), max_age_ns));
    let reading = fresh.unwrap();
    assert_eq!(i64::from(reading.counts), reading.seq as i64, "{reading:?}");

    stop.store(true, Ordering::Release);
    let (_master, written) = device.join().unwrap();
    eventually("the last frame", || {
        source.latest().is_some_and(|r| r.seq == written)
    });
    let last = source.latest().unwrap();
    assert_eq!(i64::from(last.counts), written as i64);
    let c = source.counters();
    assert_eq!(c.angle_frames, written);
    assert_eq!(c.frames, written);
    assert_eq!(c.bytes, 11 * written);
    assert_eq!((c.bad_frames, c.skipped_bytes, c.other_frames), (0, 0, 0));
    assert_eq!(c.read_errors, 0, "{:?}", source.last_read_error());

    // No frame arrives any more: the reading ages past the limit and is reported stale with
    // its age, while `latest` still holds it.
    eventually("the reading to go stale", || {
        source.latest_fresh(source.now_ns(), max_age_ns).is_err()
    });
    match source.latest_fresh(source.now_ns(), max_age_ns) {
        Err(Stale::TooOld {
            age_ns,
            max_age_ns: limit,
        }) => {
            assert!(age_ns > max_age_ns, "{age_ns}");
            assert_eq!(limit, max_age_ns);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(source.latest(), Some(last));
    drop(source);
    drop(slave);
}

/// An emulated device for the setup: records every byte the host writes until it has
/// `expect_len` of them, then streams angle frames at `then_stream_hz` (or stays silent)
/// until `stop`.
fn device_for_setup(
    mut master: TTYPort,
    expect_len: usize,
    then_stream_hz: Option<f64>,
    stop: Arc<AtomicBool>,
) -> JoinHandle<Vec<u8>> {
    std::thread::Builder::new()
        .name("emulated-wt931".into())
        .spawn(move || {
            let mut received = Vec::new();
            let mut buf = [0u8; 64];
            while received.len() < expect_len && !stop.load(Ordering::Acquire) {
                match master.read(&mut buf) {
                    Ok(n) => received.extend(&buf[..n]),
                    Err(e) if e.kind() == ErrorKind::TimedOut => {}
                    Err(e) => panic!("emulated device: {e}"),
                }
            }
            match then_stream_hz {
                Some(hz) => drop(stream(master, hz, stop).join().unwrap()),
                // Silent, but the master stays open: closing it would hang up the host's side.
                None => eventually("the end of the test", || stop.load(Ordering::Acquire)),
            }
            received
        })
        .unwrap()
}

fn expected_bytes(rate: Rate, baud: Baud, content: Content) -> Vec<u8> {
    let mut all = setup::setup_sequence(rate, baud, content);
    all.extend(SAVE_AT_NEW_BAUD);
    all.concat()
}

#[test]
fn the_setup_writes_exactly_the_commands_and_measures_the_rate_it_asked_for() {
    let (master, slave) = TTYPort::pair().unwrap();
    let path = slave.name().unwrap();
    let expected = expected_bytes(Rate::Hz200, Baud::B115200, Content::Angle);
    let stop = Arc::new(AtomicBool::new(false));
    let device = device_for_setup(master, expected.len(), Some(200.0), stop.clone());

    let report = setup::apply(
        &path,
        9600,
        Rate::Hz200,
        Baud::B115200,
        Content::Angle,
        Duration::from_secs(1),
    )
    .unwrap();
    stop.store(true, Ordering::Release);
    let received = device.join().unwrap();

    assert_eq!(received, expected, "{received:02X?}");
    let bauds: Vec<u32> = report.commands.iter().map(|(_, baud)| *baud).collect();
    assert_eq!(bauds, [[9600; 8].as_slice(), &[115_200; 2]].concat());
    let sent: Vec<u8> = report.commands.iter().flat_map(|(c, _)| *c).collect();
    assert_eq!(sent, expected);
    assert!(report.angle_frames > 100, "{report:?}");
    assert_eq!(report.bad_frames, 0, "{report:?}");
    report.check().unwrap();
    drop(slave);
}

#[test]
fn a_device_that_stays_silent_after_the_setup_fails_the_check() {
    let (master, slave) = TTYPort::pair().unwrap();
    let path = slave.name().unwrap();
    let expected = expected_bytes(Rate::Hz100, Baud::B115200, Content::All);
    let stop = Arc::new(AtomicBool::new(false));
    let device = device_for_setup(master, expected.len(), None, stop.clone());
    let report = setup::apply(
        &path,
        115_200,
        Rate::Hz100,
        Baud::B115200,
        Content::All,
        Duration::from_millis(300),
    )
    .unwrap();
    stop.store(true, Ordering::Release);
    assert_eq!(device.join().unwrap(), expected);
    assert_eq!(report.angle_frames, 0);
    let err = report.check().unwrap_err();
    assert!(matches!(err, VerifyError::NoAngleFrames { .. }), "{err}");
    assert!(
        err.to_string()
            .starts_with(&format!("{path}: no angle frame")),
        "{err}"
    );
    drop(slave);
}

#[test]
fn the_setup_names_a_missing_port_and_refuses_a_line_too_slow_before_writing() {
    let err = setup::apply(
        "/dev/frsba-no-such-port",
        9600,
        Rate::Hz10,
        Baud::B115200,
        Content::Angle,
        Duration::from_secs(1),
    )
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "/dev/frsba-no-such-port: cannot open at 9600 baud"
    );
    assert!(std::error::Error::source(&err).is_some());
    let err = setup::apply(
        "/dev/frsba-no-such-port",
        9600,
        Rate::Hz200,
        Baud::B9600,
        Content::All,
        Duration::from_secs(1),
    )
    .unwrap_err();
    assert!(
        matches!(err, setup::SetupError::LineTooSlow { .. }),
        "{err}"
    );
}
