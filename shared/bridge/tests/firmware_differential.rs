//! The Rust board core against the reference firmware's C, script by script.
//!
//! `firmware/bridge/test/board_script.c` links the firmware's `board.c` and `protocol.c` and
//! runs a line-based script from stdin (its header describes the format); [`Driver`] here runs
//! the same script through [`BoardCore`] and this crate's [`Receiver`] and prints the same
//! lines. Both transcripts must be identical, line by line: for hand-written scripts, one per
//! rule of `docs/hardware.md` (which also assert the lines the page implies), and for
//! [`RANDOM_SCRIPTS`] seeded random scripts of [`EVENTS_PER_SCRIPT`] events each: HELLOs with
//! valid and invalid fields, schedules for the current, next, late and far windows with random
//! edges (and malformed fields), STOPs, corrupt and split frames, ticks whose chamber reading
//! crosses the limit, and coil queries at random offsets.
//!
//! The C program is built with `make -C firmware/bridge build/board_script`; without `make` or
//! `gcc` the tests say so and pass without comparing.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::OnceLock;

use frsba_bridge::board::{BoardCore, FirmwareInfo};
use frsba_bridge::protocol::{
    BoardMessage, HostMessage, HostToBoard, Receiver, TYPE_HELLO, TYPE_SCHEDULE, TYPE_STOP, crc16,
};

/// Random scripts compared.
const RANDOM_SCRIPTS: u64 = 300;
/// Events (script lines) per random script, besides the ticks that follow accepted HELLOs and
/// the flushes before them.
const EVENTS_PER_SCRIPT: usize = 200;

// ---------------------------------------------------------------------------------------------
// The C side

fn firmware_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../firmware/bridge")
}

fn tool_present(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok()
}

/// The built `board_script`, or `None` when `make` or `gcc` is missing (built once: the tests
/// run in parallel).
fn board_script() -> Option<&'static PathBuf> {
    static BUILT: OnceLock<Option<PathBuf>> = OnceLock::new();
    BUILT
        .get_or_init(|| {
            for tool in ["make", "gcc"] {
                if !tool_present(tool) {
                    eprintln!(
                        "SKIPPED: `{tool}` is not installed, so the firmware's board_script cannot \
                         be built and the Rust core is not compared with the C firmware"
                    );
                    return None;
                }
            }
            let out = Command::new("make")
                .arg("-C")
                .arg(firmware_dir())
                .arg("build/board_script")
                .output()
                .expect("make runs");
            assert!(
                out.status.success(),
                "make -C firmware/bridge build/board_script failed:\n{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            Some(firmware_dir().join("build/board_script"))
        })
        .as_ref()
}

fn run_c(program: &PathBuf, script: &str) -> String {
    let mut child = Command::new(program)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("board_script starts");
    let mut stdin = child.stdin.take().unwrap();
    let input = script.to_owned();
    // Written from a thread so a large transcript cannot block the child on a full stdout.
    let writer = std::thread::spawn(move || stdin.write_all(input.as_bytes()));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert!(
        out.status.success(),
        "board_script failed ({}): {}\nscript:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        numbered(script)
    );
    String::from_utf8(out.stdout).unwrap()
}

// ---------------------------------------------------------------------------------------------
// The Rust side: the same script through BoardCore

fn num(s: &str) -> u64 {
    let v = match s.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => s.parse(),
    };
    v.unwrap_or_else(|_| panic!("bad number {s}"))
}

fn bits(coils: [bool; 2]) -> u8 {
    u8::from(coils[0]) | (u8::from(coils[1]) << 1)
}

/// A frame's bytes with any payload, as the host would send it.
fn raw_frame(ty: u8, seq: u16, payload: &[u8]) -> Vec<u8> {
    let mut f = vec![0xA5, 0x5A, payload.len() as u8, ty];
    f.extend_from_slice(&seq.to_le_bytes());
    f.extend_from_slice(payload);
    let crc = crc16(&f[2..]);
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

fn hello_payload(protocol: u8, wd: u8, period_us: u16, limit: u16) -> Vec<u8> {
    let mut p = vec![protocol, wd];
    p.extend_from_slice(&period_us.to_le_bytes());
    p.extend_from_slice(&limit.to_le_bytes());
    p
}

/// A SCHEDULE payload with raw fields; `slots` are the charging valve's 4 then the exhaust's.
fn schedule_payload(window: u32, initial: u8, n: [u8; 2], slots: &[(u16, u8)]) -> Vec<u8> {
    let mut p = window.to_le_bytes().to_vec();
    p.extend_from_slice(&[initial, n[0], n[1]]);
    for i in 0..8 {
        let (off, on) = slots.get(i).copied().unwrap_or((0, 0));
        p.extend_from_slice(&off.to_le_bytes());
        p.push(on);
    }
    p
}

/// Runs a script through [`BoardCore`], printing what `board_script` prints.
struct Driver {
    core: BoardCore,
    rx: Receiver<HostToBoard>,
    seq: u16,
    now: u32,
    await_tick0: bool,
    out: String,
}

impl Driver {
    fn new() -> Driver {
        Driver {
            core: BoardCore::new(FirmwareInfo::REFERENCE),
            rx: Receiver::new(),
            seq: 0,
            now: 0,
            await_tick0: false,
            out: String::new(),
        }
    }

    fn run(script: &str) -> String {
        let mut d = Driver::new();
        for (i, line) in script.lines().enumerate() {
            d.line(line)
                .unwrap_or_else(|e| panic!("script line {}: {e}", i + 1));
        }
        d.out
    }

    fn not_awaiting(&self) -> Result<(), String> {
        if self.await_tick0 {
            Err("an accepted HELLO must be followed by `tick`".into())
        } else {
            Ok(())
        }
    }

    fn send(&mut self, ty: u8, payload: &[u8]) -> Result<(), String> {
        let f = raw_frame(ty, self.seq, payload);
        self.seq = self.seq.wrapping_add(1);
        self.feed(&f)
    }

    fn feed(&mut self, bytes: &[u8]) -> Result<(), String> {
        self.not_awaiting()?;
        let at = self.now;
        let mut input = bytes;
        while let Some(event) = self.rx.poll(&mut input) {
            match event {
                Ok(frame) => {
                    self.not_awaiting()?;
                    let reply = self.core.on_frame(&frame.message, self.now);
                    if let Some(BoardMessage::HelloAck(a)) = reply {
                        writeln!(
                            self.out,
                            "ack accepted={} protocol={} firmware={}.{} adc_bits={} \
                             watchdog_periods={} period_us={} limit={}",
                            u8::from(a.accepted),
                            a.protocol,
                            a.firmware_major,
                            a.firmware_minor,
                            a.adc_bits,
                            a.watchdog_periods,
                            a.period_us,
                            a.pressure_limit_counts
                        )
                        .unwrap();
                        if a.accepted {
                            self.await_tick0 = true;
                        }
                    }
                    if matches!(frame.message, HostMessage::Hello(_)) && reply.is_none() {
                        return Err("a HELLO without an answer".into());
                    }
                }
                Err(reason) => self.core.on_rejected(&reason),
            }
        }
        writeln!(
            self.out,
            "rx at={at} coils={} bad_frames={}",
            bits(self.core.coils_at(at)),
            self.core.bad_frames()
        )
        .unwrap();
        Ok(())
    }

    fn line(&mut self, line: &str) -> Result<(), String> {
        let tok: Vec<&str> = line.split_whitespace().collect();
        let Some(&cmd) = tok.first() else {
            return Ok(());
        };
        if cmd.starts_with('#') {
            return Ok(());
        }
        let n = |i: usize| num(tok[i]);
        match cmd {
            "hello" => {
                let protocol = if tok.len() == 5 { n(4) as u8 } else { 1 };
                let p = hello_payload(protocol, n(1) as u8, n(2) as u16, n(3) as u16);
                self.send(TYPE_HELLO, &p)
            }
            "schedule" => {
                let slots: Vec<(u16, u8)> = tok[5..]
                    .iter()
                    .map(|s| {
                        let (off, on) = s.split_once(':').expect("<off>:<on>");
                        (num(off) as u16, num(on) as u8)
                    })
                    .collect();
                let p = schedule_payload(n(1) as u32, n(2) as u8, [n(3) as u8, n(4) as u8], &slots);
                self.send(TYPE_SCHEDULE, &p)
            }
            "stop" => self.send(TYPE_STOP, &[]),
            "frame" => {
                let hex: String = tok[1..].concat();
                let bytes: Vec<u8> = (0..hex.len())
                    .step_by(2)
                    .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
                    .collect();
                self.feed(&bytes)
            }
            "tick" => {
                let s = self.core.on_tick(n(1) as u16, n(2) as u16, n(3) as u32);
                self.now = 0;
                self.await_tick0 = false;
                let lw = s
                    .last_window
                    .map_or_else(|| "none".to_owned(), |w| w.to_string());
                writeln!(
                    self.out,
                    "status tick={} time_us={} chamber={} supply={} coils={} faults=0x{:02x} \
                     last_window={lw} bad_frames={}",
                    s.tick,
                    s.board_time_us,
                    s.chamber_counts,
                    s.supply_counts,
                    bits(s.coils),
                    s.faults.bits(),
                    s.bad_frames
                )
                .unwrap();
                Ok(())
            }
            "at" => {
                self.not_awaiting()?;
                let at = (n(1) as u32).min(self.core.period_us());
                self.now = self.now.max(at);
                writeln!(
                    self.out,
                    "at {} coils={}",
                    self.now,
                    bits(self.core.coils_at(self.now))
                )
                .unwrap();
                Ok(())
            }
            "coils" => {
                self.not_awaiting()?;
                writeln!(
                    self.out,
                    "coils at={} now={} end={}",
                    self.now,
                    bits(self.core.coils_at(self.now)),
                    bits(self.core.coils_at(u32::MAX))
                )
                .unwrap();
                Ok(())
            }
            "counters" => {
                let c = self.core.counters();
                let r = self.rx.counters();
                writeln!(
                    self.out,
                    "counters accepted={} late={} far={} malformed={} refused={} rx_frames={} \
                     rx_skipped={} rx_length={} rx_type={} rx_payload_length={} rx_crc={} \
                     rx_held={}",
                    c.schedules_accepted,
                    c.schedules_late,
                    c.schedules_far,
                    c.schedules_invalid,
                    c.schedules_refused,
                    r.frames + r.bad_field,
                    r.skipped_bytes,
                    r.bad_length,
                    r.bad_type,
                    r.bad_payload_length,
                    r.bad_crc,
                    self.rx.buffered()
                )
                .unwrap();
                Ok(())
            }
            other => Err(format!("unknown command {other}")),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Comparing

fn numbered(script: &str) -> String {
    script
        .lines()
        .enumerate()
        .map(|(i, l)| format!("{:4} {l}\n", i + 1))
        .collect()
}

/// Runs `script` through both; panics at the first line where they differ. Returns the
/// transcript, or `None` when the C side cannot be built.
fn compare(name: &str, script: &str) -> Option<String> {
    let program = board_script()?;
    let c = run_c(program, script);
    let rust = Driver::run(script);
    let (cl, rl): (Vec<&str>, Vec<&str>) = (c.lines().collect(), rust.lines().collect());
    for i in 0..cl.len().max(rl.len()) {
        let (a, b) = (cl.get(i).copied(), rl.get(i).copied());
        if a != b {
            let from = i.saturating_sub(8);
            let context: String = cl[from..i]
                .iter()
                .map(|l| format!("       {l}\n"))
                .collect();
            panic!(
                "{name}: transcripts differ at output line {}\n{context}  C:    {}\n  Rust: {}\n\
                 script:\n{}",
                i + 1,
                a.unwrap_or("<end>"),
                b.unwrap_or("<end>"),
                numbered(script)
            );
        }
    }
    Some(c)
}

/// Whether `line` matches `pattern`, in which `*` stands for any run of characters.
fn glob(pattern: &str, line: &str) -> bool {
    let pieces: Vec<&str> = pattern.split('*').collect();
    let (first, last) = (pieces[0], pieces[pieces.len() - 1]);
    if pieces.len() == 1 {
        return line == pattern;
    }
    let Some(mut rest) = line.strip_prefix(first) else {
        return false;
    };
    for piece in &pieces[1..pieces.len() - 1] {
        match rest.find(piece) {
            Some(at) => rest = &rest[at + piece.len()..],
            None => return false,
        }
    }
    rest.len() >= last.len() && rest.ends_with(last)
}

/// [`compare`], then every pattern of `expected` ([`glob`]) must match a line of the
/// transcript, in order.
fn check(name: &str, script: &str, expected: &[&str]) {
    let Some(transcript) = compare(name, script) else {
        return;
    };
    let mut lines = transcript.lines();
    for want in expected {
        assert!(
            lines.any(|l| glob(want, l)),
            "{name}: `{want}` not found (in order) in the transcript:\n{transcript}\nscript:\n{}",
            numbered(script)
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Hand-written scripts, one per rule of docs/hardware.md

#[test]
fn unconfigured_board_keeps_the_coils_off_and_refuses_schedules() {
    check(
        "unconfigured",
        "tick 1 2 5000\n\
         schedule 0 3 0 0\n\
         schedule 1 3 0 0\n\
         at 4000\n\
         tick 1 2 10000\n\
         stop\n\
         tick 1 2 15000\n\
         hello 0 5000 900\n\
         tick 1 2 20000\n\
         counters\n",
        &[
            "status tick=0 time_us=5000 chamber=1 supply=2 coils=0 faults=0x08 last_window=none \
             bad_frames=0",
            "rx at=0 coils=0 bad_frames=1",
            "rx at=0 coils=0 bad_frames=2",
            "at 4000 coils=0",
            "status tick=1 * coils=0 faults=0x28 last_window=none bad_frames=2",
            "status tick=2 * coils=0 faults=0x0c *",
            "ack accepted=0 protocol=1 firmware=1.0 adc_bits=10 watchdog_periods=2 \
             period_us=5000 limit=65535",
            "status tick=3 * faults=0x0c *",
            "counters accepted=0 late=0 far=0 malformed=0 refused=2 *",
        ],
    );
}

#[test]
fn hello_is_answered_and_an_accepted_one_restarts_tick_0_with_the_coils_closed() {
    check(
        "hello",
        "tick 0 0 0\n\
         hello 3 2500 800\n\
         tick 10 20 100\n\
         schedule 0 1 0 0\n\
         schedule 1 3 0 0\n\
         at 1000\n\
         hello 3 2500 800 2\n\
         hello 0 2500 800\n\
         hello 51 2500 800\n\
         hello 3 999 800\n\
         hello 3 20001 800\n\
         coils\n\
         tick 10 20 2600\n\
         at 10\n\
         hello 50 20000 65535\n\
         tick 10 20 5000\n\
         hello 1 1000 0\n\
         tick 0 0 6000\n\
         counters\n",
        &[
            "ack accepted=1 protocol=1 firmware=1.0 adc_bits=10 watchdog_periods=3 \
             period_us=2500 limit=800",
            "status tick=0 time_us=100 chamber=10 supply=20 coils=0 faults=0x01 \
             last_window=none bad_frames=0",
            "rx at=0 coils=1 bad_frames=0",
            // Refused, each for one field, with the configuration in force; nothing changes.
            "ack accepted=0 protocol=1 * watchdog_periods=3 period_us=2500 limit=800",
            "ack accepted=0 *",
            "ack accepted=0 *",
            "ack accepted=0 *",
            "ack accepted=0 * watchdog_periods=3 period_us=2500 limit=800",
            "rx at=1000 coils=1 bad_frames=0",
            "coils at=1000 now=1 end=1",
            "status tick=1 * coils=3 faults=0x00 last_window=1 bad_frames=0",
            "ack accepted=1 * watchdog_periods=50 period_us=20000 limit=65535",
            "rx at=10 coils=0 bad_frames=0",
            "status tick=0 time_us=5000 * coils=0 faults=0x01 last_window=none bad_frames=0",
            "ack accepted=1 * watchdog_periods=1 period_us=1000 limit=0",
            "status tick=0 * chamber=0 * faults=0x01 *",
            "counters accepted=2 late=0 far=0 malformed=0 refused=0 rx_frames=10 *",
        ],
    );
}

#[test]
fn the_watchdog_holds_the_last_window_then_closes_at_last_window_plus_watchdog_periods() {
    check(
        "watchdog",
        "hello 3 5000 65535\n\
         tick 0 0 0\n\
         schedule 0 1 0 1 0:0 0:0 0:0 0:0 4000:1\n\
         tick 0 0 5000\n\
         tick 0 0 10000\n\
         at 4999\n\
         tick 0 0 15000\n\
         schedule 3 1 0 0\n\
         tick 0 0 20000\n\
         hello 1 5000 65535\n\
         tick 0 0 25000\n\
         schedule 1 2 0 0\n\
         tick 0 0 30000\n\
         schedule 1 3 0 0\n\
         at 100\n\
         schedule 2 1 0 0\n\
         tick 0 0 35000\n\
         tick 0 0 40000\n",
        &[
            "rx at=0 coils=1 bad_frames=0",
            "status tick=1 * coils=3 faults=0x00 last_window=0 *",
            "status tick=2 * coils=3 faults=0x00 last_window=0 *",
            "at 4999 coils=3",
            "status tick=3 * coils=0 faults=0x01 last_window=0 *",
            // A schedule for the current window releases the coils at once.
            "rx at=0 coils=1 *",
            "status tick=4 * coils=1 faults=0x00 last_window=3 *",
            // watchdog_periods 1: a window without a schedule is closed from its start; a
            // next-window schedule does not release the coils before its window.
            "status tick=0 * coils=0 faults=0x01 *",
            "rx at=0 coils=0 *",
            "status tick=1 * coils=2 faults=0x00 last_window=1 *",
            "at 100 coils=3",
            "status tick=2 * coils=1 faults=0x00 last_window=2 *",
            "status tick=3 * coils=0 faults=0x01 last_window=2 *",
        ],
    );
}

#[test]
fn schedules_for_the_current_and_next_window_and_the_rejected_ones() {
    check(
        "schedules",
        "hello 2 5000 65535\n\
         tick 0 0 0\n\
         at 2000\n\
         schedule 0 0 2 1 1000:1 3000:0 0:0 0:0 2000:1\n\
         at 2999\n\
         at 3000\n\
         schedule 0 2 0 0\n\
         at 3500\n\
         schedule 1 1 1 0 0:0\n\
         coils\n\
         tick 0 0 5000\n\
         at 10\n\
         schedule 2 0 0 0\n\
         schedule 1 0 0 0\n\
         schedule 0 3 0 0\n\
         schedule 4294967295 3 0 0\n\
         schedule 3 3 0 0\n\
         schedule 2 3 0 1 0:0 0:0 0:0 0:0 5000:0\n\
         schedule 1 3 9 0\n\
         schedule 1 4 0 0\n\
         schedule 2 3 1 0 3000:1 0:0 1:0\n\
         schedule 2 3 2 0 3000:1 2000:1\n\
         schedule 2 3 1 0 3000:2\n\
         tick 0 0 10000\n\
         schedule 0 4 0 0\n\
         tick 0 0 15000\n\
         tick 0 0 20000\n\
         counters\n",
        &[
            // Current window at 2000: the initial state and every edge due, at once.
            "at 2000 coils=0",
            "rx at=2000 coils=3 bad_frames=0",
            "at 2999 coils=3",
            "at 3000 coils=2",
            // A second one for the same window replaces the first.
            "rx at=3000 coils=2 bad_frames=0",
            // The next window's is kept for its tick, its edge at 0 played at the start.
            "rx at=3500 coils=2 bad_frames=0",
            "coils at=3500 now=2 end=2",
            "status tick=1 * coils=0 faults=0x00 last_window=1 bad_frames=0",
            "rx at=10 coils=0 bad_frames=0",
            // last_window is the latest accepted, not the highest.
            "rx at=10 coils=0 bad_frames=0",
            // Late twice (one across the wrap), far, then six malformed ones.
            "rx at=10 coils=0 bad_frames=1",
            "rx at=10 coils=0 bad_frames=2",
            "rx at=10 coils=0 bad_frames=3",
            "rx at=10 coils=0 bad_frames=9",
            "status tick=2 * coils=0 faults=0x30 last_window=1 bad_frames=9",
            // A late malformed one reports LATE; nothing rejected fed the watchdog.
            "status tick=3 * coils=0 faults=0x30 last_window=1 bad_frames=10",
            "status tick=4 * coils=0 faults=0x01 last_window=1 bad_frames=10",
            "counters accepted=5 late=3 far=1 malformed=6 refused=0 *",
        ],
    );
}

#[test]
fn over_pressure_closes_both_coils_and_a_window_without_schedule_after_it_stays_closed() {
    check(
        "over-pressure",
        "hello 5 5000 900\n\
         tick 0 0 0\n\
         schedule 0 3 0 0\n\
         schedule 1 3 0 0\n\
         tick 900 0 5000\n\
         schedule 2 3 0 0\n\
         tick 901 0 10000\n\
         schedule 2 3 0 0\n\
         coils\n\
         tick 100 0 15000\n\
         at 4000\n\
         tick 100 0 20000\n\
         schedule 4 2 0 0\n\
         schedule 5 3 0 0\n\
         tick 1023 0 25000\n\
         tick 900 0 30000\n\
         hello 5 5000 65535\n\
         tick 65535 0 35000\n\
         schedule 0 3 0 0\n\
         tick 65535 0 40000\n",
        &[
            "rx at=0 coils=3 *",
            // At the limit is not above it.
            "status tick=1 * chamber=900 * coils=3 faults=0x00 *",
            "status tick=2 * chamber=901 * coils=0 faults=0x02 *",
            // A schedule accepted over the limit opens nothing.
            "rx at=0 coils=0 *",
            "coils at=0 now=0 end=0",
            // The known disagreement: below the limit, a window without a schedule holds the
            // state the coils had (closed), not the one the schedule asked for.
            "status tick=3 * chamber=100 * coils=0 faults=0x00 last_window=2 *",
            "at 4000 coils=0",
            "status tick=4 * coils=0 faults=0x00 *",
            "rx at=0 coils=2 *",
            "status tick=5 * chamber=1023 * coils=0 faults=0x02 last_window=5 *",
            "status tick=6 * chamber=900 * coils=0 faults=0x00 last_window=5 *",
            // 0xFFFF: no limit.
            "status tick=0 * chamber=65535 * coils=0 faults=0x01 *",
            "rx at=0 coils=3 *",
            "status tick=1 * chamber=65535 * coils=3 faults=0x00 *",
        ],
    );
}

#[test]
fn stop_closes_at_once_and_refuses_schedules_until_an_accepted_hello() {
    check(
        "stop",
        "hello 3 5000 65535\n\
         tick 0 0 0\n\
         schedule 0 3 0 0\n\
         schedule 1 3 0 0\n\
         at 1000\n\
         stop\n\
         at 1001\n\
         schedule 0 3 0 0\n\
         schedule 1 3 0 0\n\
         tick 0 0 5000\n\
         tick 0 0 10000\n\
         tick 0 0 15000\n\
         hello 3 5000 65535 2\n\
         tick 0 0 20000\n\
         hello 3 5000 65535\n\
         tick 0 0 25000\n\
         schedule 0 1 0 0\n\
         tick 0 0 30000\n\
         counters\n",
        &[
            "at 1000 coils=3",
            "rx at=1000 coils=0 bad_frames=0",
            "at 1001 coils=0",
            "rx at=1001 coils=0 bad_frames=1",
            "rx at=1001 coils=0 bad_frames=2",
            "status tick=1 * coils=0 faults=0x24 last_window=1 bad_frames=2",
            "status tick=2 * coils=0 faults=0x04 *",
            "status tick=3 * coils=0 faults=0x05 *",
            "ack accepted=0 *",
            "status tick=4 * coils=0 faults=0x05 *",
            "ack accepted=1 *",
            "status tick=0 * coils=0 faults=0x01 last_window=none *",
            "rx at=0 coils=1 *",
            "status tick=1 * coils=1 faults=0x00 last_window=0 *",
            "counters accepted=3 late=0 far=0 malformed=0 refused=2 *",
        ],
    );
}

#[test]
fn the_receiver_rejects_counts_and_resynchronizes_inside_rejected_frames() {
    let hex = Generator::hex;
    let stop = raw_frame(TYPE_STOP, 7, &[]);
    let open = raw_frame(TYPE_SCHEDULE, 8, &schedule_payload(1, 3, [0, 0], &[]));
    let mut bad_crc = open.clone();
    bad_crc[20] ^= 0x40;
    let mut long = raw_frame(TYPE_STOP, 9, &[]);
    long[2] = 49;
    let other_direction = raw_frame(0x82, 10, &[0; 20]);
    let wrong_len = raw_frame(TYPE_STOP, 11, &[0]);
    // A SCHEDULE header whose frame is cut short: the STOP after it is found inside it.
    let cut = &open[..12];
    let script = format!(
        "hello 2 5000 65535\n\
         tick 0 0 0\n\
         schedule 0 1 0 0\n\
         frame {}\n\
         frame {}\n\
         frame {}\n\
         frame {}\n\
         frame {}\n\
         counters\n\
         frame {}\n\
         coils\n\
         frame {}{}\n\
         frame {}\n\
         tick 0 0 5000\n\
         frame {}\n\
         tick 0 0 10000\n\
         counters\n",
        hex(&bad_crc),
        hex(&long),
        hex(&other_direction),
        hex(&wrong_len),
        hex(&open[..20]),
        hex(&open[20..]),
        hex(cut),
        hex(&stop),
        hex(&open[..30]),
        hex(&open[30..]),
    );
    check(
        "receiver",
        &script,
        &[
            "rx at=0 coils=1 bad_frames=0",
            "rx at=0 coils=1 bad_frames=1",
            "rx at=0 coils=1 bad_frames=2",
            "rx at=0 coils=1 bad_frames=3",
            "rx at=0 coils=1 bad_frames=4",
            // Half a frame is held, not rejected.
            "rx at=0 coils=1 bad_frames=4",
            "counters * rx_length=1 rx_type=1 rx_payload_length=1 rx_crc=1 rx_held=20",
            // Its second half completes it.
            "rx at=0 coils=1 bad_frames=4",
            "coils at=0 now=1 end=1",
            "rx at=0 coils=0 bad_frames=5",
            // A frame split across a tick still arrives; bad frames set RX_ERROR once.
            "status tick=1 * coils=0 faults=0x24 *",
            "rx at=0 coils=0 bad_frames=6",
            "status tick=2 * faults=0x25 last_window=1 bad_frames=6",
            "counters accepted=2 late=0 far=0 malformed=0 refused=1 *",
        ],
    );
}

// ---------------------------------------------------------------------------------------------
// Random scripts

/// SplitMix64: seeded, reproducible, no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `lo..=hi`.
    fn range(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo + 1)
    }

    /// True with probability `percent` / 100.
    fn chance(&mut self, percent: u64) -> bool {
        self.next() % 100 < percent
    }

    fn byte(&mut self) -> u8 {
        self.next() as u8
    }
}

/// What the generator knows of the board, from what it sent: enough to aim schedules at the
/// current and next windows, edges and queries inside the period, readings around the limit.
struct Generator {
    rng: Rng,
    period: u64,
    limit: u16,
    /// The window of the last STATUS.
    tick: u32,
    /// Offset into the window the queries have reached.
    now: u64,
    /// The receiver may hold part of a frame: flushed before a HELLO, which must arrive whole
    /// (an accepted one is followed by its tick at once, the script's one rule).
    pending: bool,
    /// The rest of a frame split over two lines.
    rest: Option<Vec<u8>>,
    seq: u16,
    script: String,
}

impl Generator {
    fn new(seed: u64) -> Generator {
        Generator {
            rng: Rng(seed ^ 0x5EED_B0A2_D000_0000),
            period: 5000,
            limit: 0xFFFF,
            tick: 0,
            now: 0,
            pending: false,
            rest: None,
            seq: 0x8000,
            script: String::new(),
        }
    }

    fn line(&mut self, l: &str) {
        self.script.push_str(l);
        self.script.push('\n');
    }

    fn window(&mut self) -> u32 {
        let t = self.tick;
        let r = &mut self.rng;
        match r.range(0, 99) {
            0..=39 => t,
            40..=69 => t.wrapping_add(1),
            70..=77 => t.wrapping_sub(r.range(1, 4) as u32),
            78..=85 => t.wrapping_add(r.range(2, 5) as u32),
            86..=90 => r.next() as u32,
            91..=94 => t
                .wrapping_add(0x8000_0000)
                .wrapping_sub(r.range(0, 1) as u32),
            95..=97 => u32::MAX - r.range(0, 2) as u32,
            _ => 0,
        }
    }

    fn offset(&mut self) -> u64 {
        let (p, now) = (self.period, self.now);
        let r = &mut self.rng;
        match r.range(0, 99) {
            0..=59 => r.range(0, p - 1),
            60..=79 => now.saturating_sub(20) + r.range(0, 40).min(p - 1 - now.min(p - 1)),
            80..=89 => 0,
            90..=94 => p - 1,
            95..=97 => p + r.range(0, 100),
            _ => u64::from(u16::MAX),
        }
    }

    /// A schedule's raw fields: (window, initial, n, slots).
    fn schedule_fields(&mut self) -> (u32, u8, [u8; 2], Vec<(u16, u8)>) {
        let window = self.window();
        let initial = if self.rng.chance(95) {
            self.rng.range(0, 3) as u8
        } else {
            self.rng.byte()
        };
        let mut n = [0u8; 2];
        let mut slots = vec![(0u16, 0u8); 8];
        for v in 0..2 {
            n[v] = if self.rng.chance(96) {
                self.rng.range(0, 4) as u8
            } else {
                self.rng.range(5, 255) as u8
            };
            let used = usize::from(n[v].min(4));
            let mut offs: Vec<u16> = (0..used).map(|_| self.offset() as u16).collect();
            if self.rng.chance(95) {
                offs.sort_unstable();
            }
            if used > 1 && self.rng.chance(10) {
                offs[1] = offs[0];
            }
            for (i, off) in offs.into_iter().enumerate() {
                let on = if self.rng.chance(97) {
                    self.rng.range(0, 1) as u8
                } else {
                    self.rng.range(2, 255) as u8
                };
                slots[v * 4 + i] = (off, on);
            }
            if used < 4 && self.rng.chance(3) {
                slots[v * 4 + used] = (self.rng.range(0, 3) as u16, self.rng.range(0, 1) as u8);
            }
        }
        while slots.last() == Some(&(0, 0)) {
            slots.pop();
        }
        (window, initial, n, slots)
    }

    fn schedule_frame(&mut self) -> Vec<u8> {
        if self.rng.chance(4) {
            self.seq = self.seq.wrapping_add(1);
            return raw_frame(TYPE_STOP, self.seq, &[]);
        }
        let (w, i, n, slots) = self.schedule_fields();
        self.seq = self.seq.wrapping_add(1);
        raw_frame(TYPE_SCHEDULE, self.seq, &schedule_payload(w, i, n, &slots))
    }

    fn hex(bytes: &[u8]) -> String {
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// A `frame` line: noise, corrupt frames, frames of the wrong shape, good frames together,
    /// or a frame split over two lines. Never a HELLO that could be accepted.
    fn frame_line(&mut self) {
        let mut bytes = Vec::new();
        let mut clean = false;
        if let Some(rest) = self.rest.take() {
            bytes = rest;
        } else {
            match self.rng.range(0, 7) {
                0 => {
                    for _ in 0..self.rng.range(1, 60) {
                        let b = match self.rng.range(0, 9) {
                            0 | 1 => 0xA5,
                            2 => 0x5A,
                            _ => self.rng.byte(),
                        };
                        bytes.push(b);
                    }
                }
                1 => {
                    bytes = self.schedule_frame();
                    let at = self.rng.range(0, bytes.len() as u64 - 1) as usize;
                    bytes[at] ^= self.rng.range(1, 255) as u8;
                }
                2 => {
                    let frame = self.schedule_frame();
                    let cut = self.rng.range(1, frame.len() as u64 - 1) as usize;
                    bytes = frame[..cut].to_vec();
                    self.rest = Some(frame[cut..].to_vec());
                }
                3 => {
                    // Well-framed but of the wrong shape: a LEN the type does not have, a
                    // type of the other direction or none, a LEN above 48.
                    self.seq = self.seq.wrapping_add(1);
                    let (ty, len) = match self.rng.range(0, 5) {
                        0 => (TYPE_SCHEDULE, self.rng.range(0, 48) as usize),
                        1 => (TYPE_STOP, self.rng.range(1, 6) as usize),
                        2 => (TYPE_HELLO, 31),
                        3 => (
                            0x81 + self.rng.range(0, 1) as u8,
                            10 + 10 * self.rng.range(0, 1) as usize,
                        ),
                        4 => (self.rng.byte(), self.rng.range(0, 48) as usize),
                        _ => (TYPE_SCHEDULE, 49 + self.rng.range(0, 200) as usize),
                    };
                    let payload: Vec<u8> = (0..len.min(48)).map(|_| self.rng.byte()).collect();
                    bytes = raw_frame(ty, self.seq, &payload);
                    bytes[2] = len as u8;
                }
                4 => {
                    // A truncated frame, then a whole one: found inside the rejected one.
                    let first = self.schedule_frame();
                    let cut = self.rng.range(3, first.len() as u64 - 1) as usize;
                    bytes = first[..cut].to_vec();
                    bytes.extend(self.schedule_frame());
                }
                5 => {
                    // A corrupt HELLO: refused by the receiver, never applied.
                    let p = hello_payload(1, 2, 5000, 0xFFFF);
                    bytes = raw_frame(TYPE_HELLO, self.seq, &p);
                    let at = self.rng.range(0, bytes.len() as u64 - 1) as usize;
                    bytes[at] ^= self.rng.range(1, 255) as u8;
                }
                _ => {
                    clean = !self.pending;
                    for _ in 0..self.rng.range(1, 3) {
                        bytes.extend(self.schedule_frame());
                    }
                }
            }
        }
        if self.rest.is_none() && !clean && self.rng.chance(50) {
            // Flushed: 39 zeros decide every candidate frame held (none is longer).
            bytes.extend([0u8; 39]);
            self.pending = false;
        } else if !clean {
            self.pending = true;
        }
        let line = format!("frame {}", Generator::hex(&bytes));
        self.line(&line);
    }

    fn hello(&mut self) {
        if self.pending || self.rest.is_some() {
            let rest = self.rest.take().unwrap_or_default();
            let line = format!("frame {}{}", Generator::hex(&rest), "00".repeat(39));
            self.line(&line);
            self.pending = false;
        }
        let r = &mut self.rng;
        let mut protocol = 1u8;
        let mut wd = if r.chance(70) {
            r.range(1, 4)
        } else {
            r.range(1, 50)
        } as u8;
        let mut period = match r.range(0, 5) {
            0 => 1000,
            1 => 20000,
            2 | 3 => 5000,
            _ => r.range(1000, 20000),
        } as u16;
        let limit = if r.chance(40) {
            0xFFFF
        } else {
            r.range(0, 1100) as u16
        };
        let valid = r.chance(70);
        if !valid {
            match r.range(0, 4) {
                0 => protocol = [0, 2, 255][r.range(0, 2) as usize],
                1 => {
                    wd = if r.chance(50) {
                        0
                    } else {
                        r.range(51, 255) as u8
                    }
                }
                2 => period = r.range(0, 999) as u16,
                3 => period = r.range(20001, 65535) as u16,
                _ => {
                    wd = 0;
                    period = 999;
                }
            }
        }
        let line = if protocol == 1 && r.chance(50) {
            format!("hello {wd} {period} {limit}")
        } else {
            format!("hello {wd} {period} {limit} {protocol}")
        };
        self.line(&line);
        if valid {
            self.period = u64::from(period);
            self.limit = limit;
            self.tick = u32::MAX; // the tick that follows is 0
            self.tick();
        }
    }

    fn tick(&mut self) {
        let (l, r) = (u64::from(self.limit), &mut self.rng);
        let chamber = if self.limit != 0xFFFF && r.chance(60) {
            (l + r.range(0, 6)).saturating_sub(3).min(0xFFFF)
        } else if r.chance(5) {
            0xFFFF
        } else {
            r.range(0, 1100)
        };
        let line = format!("tick {chamber} {} {}", r.range(0, 1023), r.next() as u32);
        self.line(&line);
        self.tick = self.tick.wrapping_add(1);
        self.now = 0;
    }

    fn event(&mut self) {
        match self.rng.range(0, 99) {
            0..=19 => self.tick(),
            20..=45 => {
                let (w, i, n, slots) = self.schedule_fields();
                let mut line = format!("schedule {w} {i} {} {}", n[0], n[1]);
                for (off, on) in slots {
                    write!(line, " {off}:{on}").unwrap();
                }
                self.line(&line);
            }
            46..=61 => {
                let at = if self.rng.chance(75) {
                    self.now + self.rng.range(0, self.period / 4)
                } else {
                    self.offset()
                };
                self.now = self.now.max(at.min(self.period));
                self.line(&format!("at {at}"));
            }
            62..=64 => self.line("coils"),
            65..=66 => self.line("counters"),
            67..=78 => self.frame_line(),
            79..=82 => self.hello(),
            83 => self.line("stop"),
            _ => {
                // A schedule for the next window, then its tick: the common case on a bench.
                let t = self.tick.wrapping_add(1);
                let e = self.rng.range(0, self.period - 1);
                let line = format!(
                    "schedule {t} {} 1 0 {e}:{}",
                    self.rng.range(0, 3),
                    self.rng.range(0, 1)
                );
                self.line(&line);
                self.tick();
            }
        }
    }
}

fn random_script(seed: u64) -> String {
    let mut g = Generator::new(seed);
    g.line(&format!("# random script, seed {seed}"));
    // Most scripts start configured; a few stay unconfigured for a while.
    if g.rng.chance(90) {
        g.tick();
        g.hello();
    }
    for _ in 0..EVENTS_PER_SCRIPT {
        g.event();
    }
    g.line("coils");
    g.line("counters");
    g.script
}

#[test]
fn random_scripts_give_the_same_transcript_on_the_firmware_and_the_core() {
    if board_script().is_none() {
        return;
    }
    let mut lines = 0;
    let mut kinds = std::collections::BTreeMap::<String, usize>::new();
    for seed in 0..RANDOM_SCRIPTS {
        let script = random_script(seed);
        let transcript = compare(&format!("random script {seed}"), &script).unwrap();
        lines += transcript.lines().count();
        for l in transcript.lines() {
            let kind = match l.split_whitespace().next().unwrap() {
                "status" if l.contains("faults=0x00") && !l.contains("coils=0") => "status open",
                "status" if l.contains("coils=0 ") => "status closed",
                "ack" if l.contains("accepted=1") => "ack accepted",
                k => k,
            };
            *kinds.entry(kind.to_owned()).or_default() += 1;
            if kind.starts_with("status") {
                let faults = l.split_whitespace().nth(6).unwrap();
                *kinds.entry(faults.to_owned()).or_default() += 1;
            }
        }
    }
    eprintln!(
        "{RANDOM_SCRIPTS} random scripts of {EVENTS_PER_SCRIPT} events: {lines} transcript lines \
         identical; {kinds:?}"
    );
    // The walk reaches the states it means to compare.
    for kind in [
        "status open",
        "status closed",
        "ack accepted",
        "ack",
        "at",
        "rx",
    ] {
        assert!(
            kinds.get(kind).copied().unwrap_or(0) > 300,
            "too few {kind}: {kinds:?}"
        );
    }
}

/// The format's example in the firmware's tree: its checked-in transcript is the C side's
/// (the Makefile's `test` checks that), and the core's too, with or without a C compiler.
#[test]
fn the_format_example_gives_its_checked_in_transcript() {
    let script = std::fs::read_to_string(firmware_dir().join("test/board_script_example.txt"))
        .expect("the example script");
    let expected =
        std::fs::read_to_string(firmware_dir().join("test/board_script_example.expected"))
            .expect("its transcript");
    assert_eq!(Driver::run(&script), expected);
    compare("board_script_example.txt", &script);
}
