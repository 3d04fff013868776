//! The hardware-in-the-loop emulator: plant-sim on a rig with `[emulator]`
//! (`config/rigs/hil.toml`) presents the simulated actuator as the bench's two serial devices,
//! a WT931 inclinometer and the bridge board (docs/hardware.md), on pseudo-terminals linked at
//! the rig's `angle.port` and `valves.port`. The sensor service and the valve driver then run
//! their real serial code (`frsba-wt931`, `frsba-bridge`'s `BridgeLink`) end to end, in real
//! time, against a plant whose truth is known.
//!
//! Hardware knows no episodes, so neither does the emulator: one plant lives as long as the
//! process (plant.toml's own noise seed), as a bench is not reset between runs. The board's
//! rules are not re-implemented here: [`Bench`] hands every host frame to `frsba-bridge`'s
//! [`BoardCore`] (the Rust mirror of the firmware) with its receipt time within the tick, and at
//! every tick integrates the plant over the window that just ended with the coil changes the
//! core says it applied ([`BoardCore::edges_in_window`]) — so a late schedule acts from its
//! receipt, the watchdog closes the valves when the host goes quiet, and the valves' own delays
//! are the plant's.
//!
//! [`Bench`] is pure (times come in as CLOCK_MONOTONIC nanoseconds, bytes go out through a
//! callback), so its rules are unit-tested without a clock or a terminal; [`run`] is the thin
//! real-time loop around it: the pseudo-terminals, the board's clock, the stop request.

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use frsba_bridge::protocol::{HostToBoard, Transmitter};
use frsba_bridge::{BoardCore, BoardMessage, Faults, FirmwareInfo, HelloAck, Receiver};
use frsba_pipeline::chain::announce_ready;
use frsba_pipeline::names::PLANT_SIM;
use frsba_rig::{AngleBackend, Axis, ValveBackend};
use frsba_sensor::wt931::{Angles, Frame};
use frsba_stages::{ConfigSet, PlantStage, StageError};
use frsba_valve::{CoilEdge, CoilSchedule, MAX_EDGES_PER_VALVE};
use frsba_wire::Bus;
use frsba_wire::fault::Injector;
use iceoryx2::service::Service;
use serialport::{SerialPort as _, TTYPort};

/// The emulated board's firmware version (`HELLO_ACK`); its ADC bits come from the rig.
pub const FIRMWARE_MAJOR: u8 = 1;
/// See [`FIRMWARE_MAJOR`].
pub const FIRMWARE_MINOR: u8 = 0;

/// The fourth word of the emulated WT931's angle frames: the firmware version a real device
/// reports there (any value; the host ignores it).
pub const WT931_VERSION: i16 = 0x0125;

/// Longest single wait for host bytes: the loop looks at its clock, the WT931's schedule and
/// the stop request at least this often, whatever the next tick is.
pub const MAX_WAIT: Duration = Duration::from_millis(1);

/// The last stretch before an event that the loop spins through (reading the host without
/// waiting) instead of sleeping in `ppoll`, whose wake-up comes 50–150 µs late: so a tick is
/// handled within a few µs of its instant unless the process is preempted. Costs about
/// `SPIN / period` of a core (3 % at 5 ms).
pub const SPIN: Duration = Duration::from_micros(150);

/// How often the stop request (SIGINT/SIGTERM) is looked at.
pub const STOP_CHECK: Duration = Duration::from_millis(5);

/// Which emulated device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Device {
    /// The inclinometer on the rig's `angle.port`.
    Wt931,
    /// The valve-and-pressure bridge board on the rig's `valves.port`.
    Bridge,
}

impl Device {
    /// The device's name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Device::Wt931 => "emulated WT931",
            Device::Bridge => "emulated bridge board",
        }
    }
}

/// Why the emulator cannot run. The device and its port are not in the message:
/// [`EmulatorError::device`] names them, once, where the error is wrapped.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// The rig does not name what the emulator presents (validation prevents this).
    #[error("the rig has no [emulator] with a wt931 angle and bridge valves")]
    Rig,
    /// The plant or its sensors cannot be built from plant.toml and sensors.toml.
    #[error("the simulated actuator")]
    Plant(#[source] StageError),
    /// No pseudo-terminal could be opened.
    #[error("cannot open a pseudo-terminal")]
    Pty {
        device: Device,
        port: PathBuf,
        #[source]
        source: serialport::Error,
    },
    /// The port's path exists and is not a symbolic link: it is not the emulator's to replace.
    #[error("the path exists and is not a symbolic link: not replacing it")]
    Occupied { device: Device, port: PathBuf },
    /// The port's link could not be made.
    #[error("cannot link the port to the pseudo-terminal {}", target.display())]
    Link {
        device: Device,
        port: PathBuf,
        target: PathBuf,
        #[source]
        source: io::Error,
    },
    /// Reading or writing the pseudo-terminal's master failed.
    #[error("{operation} on the pseudo-terminal failed")]
    Io {
        device: Device,
        port: PathBuf,
        operation: &'static str,
        #[source]
        source: io::Error,
    },
}

impl EmulatorError {
    /// What failed: one of the devices on its port, or the emulator as a whole.
    pub fn device(&self) -> String {
        match self {
            EmulatorError::Rig | EmulatorError::Plant(_) => "hardware-in-the-loop emulator".into(),
            EmulatorError::Pty { device, port, .. }
            | EmulatorError::Occupied { device, port }
            | EmulatorError::Link { device, port, .. }
            | EmulatorError::Io { device, port, .. } => {
                format!("{} on {}", device.name(), port.display())
            }
        }
    }
}

/// What the emulator has done: logged at exit, and what its tests look at.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BenchCounters {
    /// Board ticks (one `STATUS` each).
    pub ticks: u64,
    /// Ticks handled more than one period after they were due.
    pub late_ticks: u64,
    /// The latest a tick was handled after it was due, ns.
    pub worst_late_ns: u64,
    /// Ticks by how late they were handled: at most [`LATENESS_BOUNDS_US`]`[i]` µs, the last
    /// bucket above the last bound.
    pub lateness: [u64; LATENESS_BOUNDS_US.len() + 1],
    /// Ticks whose `STATUS` reports `WATCHDOG`.
    pub watchdog_ticks: u64,
    /// Accepted `HELLO`s (each restarts the board's tick).
    pub hellos_accepted: u64,
    /// WT931 angle frames written.
    pub angle_frames: u64,
    /// WT931 frames due during a stall and never sent (the newest one is, with the latest angle).
    pub angle_frames_skipped: u64,
    /// Windows whose applied coil changes did not fit a coil schedule's
    /// [`MAX_EDGES_PER_VALVE`] per valve: the extra ones were merged into the last edge.
    pub windows_merged: u64,
    /// Windows in which the board core recorded only part of its coil changes (more than
    /// `frsba_bridge::board::MAX_RECORDED_CHANGES` replacement edges).
    pub windows_incomplete: u64,
}

/// The upper bounds of [`BenchCounters::lateness`]'s buckets, µs.
pub const LATENESS_BOUNDS_US: [u64; 7] = [50, 100, 200, 500, 1000, 2000, 5000];

impl BenchCounters {
    /// The lateness buckets as text, `≤50 µs: n, …, >5000 µs: n` (for the exit log).
    pub fn lateness_text(&self) -> String {
        let mut text = String::new();
        for (i, n) in self.lateness.iter().enumerate() {
            if !text.is_empty() {
                text.push_str(", ");
            }
            match LATENESS_BOUNDS_US.get(i) {
                Some(bound) => text.push_str(&format!("≤{bound} µs: {n}")),
                None => text.push_str(&format!(
                    ">{} µs: {n}",
                    LATENESS_BOUNDS_US[LATENESS_BOUNDS_US.len() - 1]
                )),
            }
        }
        text
    }
}

/// Where a frame goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Port {
    /// The WT931's line.
    Wt931,
    /// The bridge board's line.
    Bridge,
}

/// The emulated bench: the plant with its sensors, the bridge board's rules, the board's clock
/// and the WT931's output schedule. Pure: every time is an argument (CLOCK_MONOTONIC ns in the
/// emulator, anything in tests), every byte for the host goes to the `out` callback.
///
/// Time axes: the board powered up at `t0_ns`, which is the plant's time 0 and the board's
/// microsecond clock's 0 (`STATUS.board_time_us`). The board's tick counts from an epoch — the
/// power-up, then the receipt of each accepted `HELLO` — and tick `n` is due at
/// `epoch + n · period`, an integer, never accumulated: the plant's windows end exactly where
/// the next begins.
#[derive(Debug)]
pub struct Bench {
    plant: PlantStage,
    board: BoardCore,
    rx: Receiver<HostToBoard>,
    tx: Transmitter,
    axis: Axis,
    t0_ns: u64,
    epoch_ns: u64,
    /// The current window's index since the epoch; `None` before its tick 0.
    window: Option<u64>,
    /// When the current window began (its tick), `None` before the first tick.
    window_start_ns: Option<u64>,
    wt931: Wt931Clock,
    /// The angle of the latest sample, what the WT931 sends between ticks.
    angle_counts: i16,
    counters: BenchCounters,
    /// Whether the last STATUS had WATCHDOG set (its onsets are logged: the board's closing,
    /// measured where it happens).
    in_watchdog: bool,
    /// The board tick in which the last accepted schedule arrived, and when (ns): where a
    /// watchdog onset is measured from.
    last_schedule: Option<(u32, u64)>,
}

/// The WT931's own output schedule: frame `m` at `epoch + m / hz`, unless its rate is the
/// board's, when it sends one frame per tick right before the `STATUS` (a bench whose
/// inclinometer is set to the control rate: the freshest angle at every sample).
#[derive(Clone, Copy, Debug)]
struct Wt931Clock {
    hz: f64,
    per_tick: bool,
    epoch_ns: u64,
    m: u64,
}

impl Wt931Clock {
    fn due_ns(&self, m: u64) -> u64 {
        // From integers each time (an exact division for integral rates), never accumulated.
        self.epoch_ns + (m as f64 * 1e9 / self.hz).round() as u64
    }

    /// Whether `hz` is the rate of ticks `period_us` apart.
    fn is_tick_rate(hz: f64, period_us: u32) -> bool {
        (hz * f64::from(period_us) / 1e6 - 1.0).abs() < 1e-9
    }
}

impl Bench {
    /// A bench powered up at `t0_ns`: the plant at rest, the board unconfigured (ticking at
    /// its 5000 µs), the WT931 streaming `axis` at `wt931_hz`. Its first tick is due at once.
    pub fn new(
        plant: PlantStage,
        firmware: FirmwareInfo,
        axis: Axis,
        wt931_hz: f64,
        t0_ns: u64,
    ) -> Bench {
        let board = BoardCore::new(firmware);
        let per_tick = Wt931Clock::is_tick_rate(wt931_hz, board.period_us());
        Bench {
            plant,
            board,
            rx: Receiver::new(),
            tx: Transmitter::new(),
            axis,
            t0_ns,
            epoch_ns: t0_ns,
            window: None,
            window_start_ns: None,
            in_watchdog: true,
            last_schedule: None,
            wt931: Wt931Clock {
                hz: wt931_hz,
                per_tick,
                epoch_ns: t0_ns,
                m: 0,
            },
            angle_counts: 0,
            counters: BenchCounters::default(),
        }
    }

    /// The board's rules, for their own counters and state.
    pub fn board(&self) -> &BoardCore {
        &self.board
    }

    /// The bench's counters.
    pub fn counters(&self) -> &BenchCounters {
        &self.counters
    }

    /// The host side's frames as the board's receiver counted them (accepted and rejected).
    pub fn receiver_counters(&self) -> &frsba_bridge::protocol::ReceiverCounters {
        self.rx.counters()
    }

    /// The plant, for its truth.
    pub fn plant(&self) -> &PlantStage {
        &self.plant
    }

    /// Accepted `HELLO`s so far: the board's configurations, which the fault injector takes
    /// for episodes (its ticks for their samples).
    pub fn configurations(&self) -> u64 {
        self.counters.hellos_accepted
    }

    fn period_ns(&self) -> u64 {
        u64::from(self.board.period_us()) * 1000
    }

    /// When the next tick is due.
    pub fn next_tick_ns(&self) -> u64 {
        let n = self.window.map_or(0, |w| w + 1);
        self.epoch_ns + n * self.period_ns()
    }

    /// When the WT931's next frame of its own schedule is due; `None` while it sends one per
    /// tick.
    pub fn next_wt931_ns(&self) -> Option<u64> {
        (!self.wt931.per_tick).then(|| self.wt931.due_ns(self.wt931.m))
    }

    /// The board's microsecond clock at `at_ns` (wraps like the firmware's `micros()`).
    fn board_time_us(&self, at_ns: u64) -> u32 {
        ((at_ns.saturating_sub(self.t0_ns)) / 1000) as u32
    }

    /// The plant's time at `at_ns`, s (from integer nanoseconds: equal instants, equal times).
    fn plant_time_s(&self, at_ns: u64) -> f64 {
        at_ns.saturating_sub(self.t0_ns) as f64 / 1e9
    }

    /// The tick due at [`Bench::next_tick_ns`], handled at `now_ns`: the plant integrates the
    /// window that ends there with the coils the board applied in it, the sensors sample, the
    /// WT931 sends its frame if it follows the ticks, and the board sends the tick's `STATUS`.
    /// Returns how late the tick was handled, ns.
    pub fn tick<E>(
        &mut self,
        now_ns: u64,
        out: &mut impl FnMut(Port, &[u8]) -> Result<(), E>,
    ) -> Result<u64, E> {
        let at_ns = self.next_tick_ns();
        let late_ns = now_ns.saturating_sub(at_ns);
        self.counters.worst_late_ns = self.counters.worst_late_ns.max(late_ns);
        let bucket = LATENESS_BOUNDS_US
            .iter()
            .position(|&b| late_ns <= b * 1000)
            .unwrap_or(LATENESS_BOUNDS_US.len());
        self.counters.lateness[bucket] += 1;
        if late_ns > self.period_ns() {
            self.counters.late_ticks += 1;
        }
        self.finish_window(at_ns);
        let raw = self.plant.sample();
        self.angle_counts = raw.angle_counts;
        if self.wt931.per_tick {
            self.send_angle(out)?;
        }
        let status = self.board.on_tick(
            raw.chamber_pressure_counts,
            raw.supply_pressure_counts,
            self.board_time_us(at_ns),
        );
        self.counters.ticks += 1;
        let watchdog = status.faults.contains(Faults::WATCHDOG);
        if watchdog {
            self.counters.watchdog_ticks += 1;
            if !self.in_watchdog
                && let Some((rx_tick, rx_ns)) = self.last_schedule
            {
                // The onset, where the fault tests measure it: ticks since the one in which the
                // last accepted schedule arrived — the host's silence, whatever window that
                // schedule was for (the rig's `watchdog_periods`) — and the time since.
                let periods = status.tick.wrapping_sub(rx_tick);
                tracing::warn!(
                    tick = status.tick,
                    last_window = ?status.last_window,
                    periods,
                    closed_after_ms = at_ns.saturating_sub(rx_ns) as f64 / 1e6,
                    coils = ?status.coils,
                    "emulated board: watchdog, both coils off"
                );
            }
        }
        self.in_watchdog = watchdog;
        out(
            Port::Bridge,
            self.tx.frame(&BoardMessage::Status(status)).as_bytes(),
        )?;
        self.window = Some(self.window.map_or(0, |w| w + 1));
        self.window_start_ns = Some(at_ns);
        // The board's period may have changed (a HELLO): the WT931 follows the ticks only at
        // their rate, else its own clock, restarted here.
        let per_tick = Wt931Clock::is_tick_rate(self.wt931.hz, self.board.period_us());
        if self.wt931.per_tick && !per_tick {
            self.wt931.epoch_ns = at_ns;
            self.wt931.m = 1;
        }
        self.wt931.per_tick = per_tick;
        Ok(late_ns)
    }

    /// The WT931's frame of its own schedule, due at [`Bench::next_wt931_ns`], at `now_ns`:
    /// the latest sampled angle. Frames that fell due during a stall are not sent one after
    /// another (they would all carry the same angle); the newest is.
    pub fn wt931_frame<E>(
        &mut self,
        now_ns: u64,
        out: &mut impl FnMut(Port, &[u8]) -> Result<(), E>,
    ) -> Result<(), E> {
        if self.wt931.per_tick {
            return Ok(());
        }
        let mut m = self.wt931.m;
        while self.wt931.due_ns(m + 1) <= now_ns {
            m += 1;
        }
        self.counters.angle_frames_skipped += m - self.wt931.m;
        self.wt931.m = m + 1;
        self.send_angle(out)
    }

    fn send_angle<E>(
        &mut self,
        out: &mut impl FnMut(Port, &[u8]) -> Result<(), E>,
    ) -> Result<(), E> {
        let mut raw = [0i16; 3];
        raw[self.axis as usize] = self.angle_counts;
        let frame = Frame::Angles(Angles {
            raw,
            version: WT931_VERSION,
        });
        self.counters.angle_frames += 1;
        out(Port::Wt931, &frame.encode())
    }

    /// Bytes the host sent to the board, read at `now_ns`: every frame goes to the board core
    /// with its receipt's offset into the current tick (so a schedule for the current window
    /// acts from there), every rejected one is counted by it, and its answers go out. An
    /// accepted `HELLO` restarts the tick at its receipt: tick 0 follows at once.
    pub fn receive<E>(
        &mut self,
        mut bytes: &[u8],
        now_ns: u64,
        out: &mut impl FnMut(Port, &[u8]) -> Result<(), E>,
    ) -> Result<(), E> {
        while let Some(event) = self.rx.poll(&mut bytes) {
            let frame = match event {
                Ok(frame) => frame,
                Err(reason) => {
                    self.board.on_rejected(&reason);
                    continue;
                }
            };
            let start_ns = self.window_start_ns.unwrap_or(self.t0_ns);
            let at_us = (now_ns.saturating_sub(start_ns) / 1000)
                .min(u64::from(self.board.period_us())) as u32;
            let accepted = self.board.counters().schedules_accepted;
            let reply = self.board.on_frame(&frame.message, at_us);
            if self.board.counters().schedules_accepted > accepted
                && let Some(tick) = self.board.tick()
            {
                self.last_schedule = Some((tick, now_ns));
            }
            if let Some(reply) = reply {
                out(Port::Bridge, self.tx.frame(&reply).as_bytes())?;
            }
            if let Some(BoardMessage::HelloAck(HelloAck { accepted: true, .. })) = reply {
                self.counters.hellos_accepted += 1;
                self.last_schedule = None;
                self.epoch_ns = start_ns + u64::from(at_us) * 1000;
                self.window = None;
                self.tick(now_ns, out)?;
            }
        }
        Ok(())
    }

    /// Integrates the plant from the current window's start to `end_ns` with the coil changes
    /// the board applied in it (offsets from the window's start, on the plant's time axis).
    /// Changes at or after `end_ns` belong to the next window, whose start state has them.
    fn finish_window(&mut self, end_ns: u64) {
        let Some(start_ns) = self.window_start_ns else {
            return;
        };
        if end_ns <= start_ns {
            return;
        }
        let applied = self.board.edges_in_window();
        if !applied.complete {
            self.counters.windows_incomplete += 1;
        }
        let mut schedule = CoilSchedule::constant(
            self.plant_time_s(start_ns),
            self.plant_time_s(end_ns),
            applied.start,
        );
        let mut merged = false;
        for valve in 0..2 {
            let changes = applied
                .changes
                .iter()
                .filter(|c| c.valve == valve)
                .map(|c| (start_ns + u64::from(c.offset_us) * 1000, c.on))
                .filter(|&(at_ns, _)| at_ns < end_ns);
            let n = changes.clone().count();
            for (i, (at_ns, on)) in changes.enumerate() {
                // More than a schedule holds: the first ones, then the window's last change,
                // so the coil ends the window as the board left it (the pulses in between
                // are lost, and counted).
                if n > MAX_EDGES_PER_VALVE && i >= MAX_EDGES_PER_VALVE - 1 && i + 1 < n {
                    merged = true;
                    continue;
                }
                schedule.push_edge(
                    valve,
                    CoilEdge {
                        time_s: self.plant_time_s(at_ns),
                        on,
                    },
                );
            }
        }
        if merged {
            self.counters.windows_merged += 1;
        }
        self.plant.advance(&schedule);
    }
}

/// A pseudo-terminal presented at a port's path: the master the emulator reads and writes, the
/// slave it keeps open itself (so a host closing and reopening its end never leaves the master
/// without a slave, which reads EIO), and the link to the slave.
struct Pty {
    device: Device,
    port: PathBuf,
    master: TTYPort,
    slave: TTYPort,
    _link: PtyLink,
    /// The line speed the rig gives the device.
    baud: u32,
    /// The line speed last seen set on the terminal (by the host that opened it).
    seen_baud: Option<u32>,
    /// Frames dropped because the host did not read them (the terminal's buffer was full):
    /// like a UART, the device sends whether someone listens or not.
    dropped: u64,
}

impl Pty {
    fn open(device: Device, port: &Path, baud: u32) -> Result<Pty, EmulatorError> {
        let (master, slave) = TTYPort::pair().map_err(|source| EmulatorError::Pty {
            device,
            port: port.to_path_buf(),
            source,
        })?;
        let target = PathBuf::from(slave.name().unwrap_or_default());
        let link = PtyLink::create(device, port, &target)?;
        tracing::info!(
            "{} on {} (pseudo-terminal {})",
            device.name(),
            port.display(),
            target.display()
        );
        // The terminal's own initial speed is no host's choice: only a change is looked at.
        let seen_baud = slave.baud_rate().ok();
        Ok(Pty {
            device,
            port: port.to_path_buf(),
            master,
            slave,
            _link: link,
            baud,
            seen_baud,
            dropped: 0,
        })
    }

    /// Warns when a host sets the line to another speed than the rig's: a pseudo-terminal
    /// carries the bytes at any speed, the real device would be heard as noise.
    fn check_baud(&mut self) {
        let Ok(baud) = self.slave.baud_rate() else {
            return;
        };
        if self.seen_baud == Some(baud) {
            return;
        }
        self.seen_baud = Some(baud);
        if baud != self.baud {
            tracing::warn!(
                "{} on {}: the host set {baud} baud, the rig says {}; the real device would \
                 not be understood",
                self.device.name(),
                self.port.display(),
                self.baud
            );
        }
    }

    /// Writes one frame without waiting: a full buffer (no host reading) drops it, as a UART
    /// sends whether anyone listens; a frame cut off by the buffer filling up is noise to the
    /// host's receiver, like an overrun on a real line.
    fn write(&mut self, bytes: &[u8]) -> Result<(), EmulatorError> {
        self.master
            .set_timeout(Duration::ZERO)
            .map_err(|e| self.io_error("setting the timeout", e.into()))?;
        match self.master.write_all(bytes) {
            Ok(()) => Ok(()),
            Err(e) if would_wait(&e) => {
                self.dropped += 1;
                Ok(())
            }
            Err(e) => Err(self.io_error("write", e)),
        }
    }

    /// Reads what the host sent, waiting up to `timeout`; 0 bytes if nothing came.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, EmulatorError> {
        self.master
            .set_timeout(timeout)
            .map_err(|e| self.io_error("setting the timeout", e.into()))?;
        match self.master.read(buf) {
            Ok(n) => Ok(n),
            Err(e) if would_wait(&e) => Ok(0),
            Err(e) => Err(self.io_error("read", e)),
        }
    }

    fn io_error(&self, operation: &'static str, source: io::Error) -> EmulatorError {
        EmulatorError::Io {
            device: self.device,
            port: self.port.clone(),
            operation,
            source,
        }
    }
}

fn would_wait(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
    )
}

/// The symbolic link at a port's path to a pseudo-terminal, removed when dropped if it still
/// points there (a successor's link is left alone).
struct PtyLink {
    link: PathBuf,
    target: PathBuf,
}

impl PtyLink {
    /// Links `link` to `target`, making its directory; a stale link (a previous emulator's) is
    /// replaced, anything else at the path is refused.
    fn create(device: Device, link: &Path, target: &Path) -> Result<PtyLink, EmulatorError> {
        let error = |source| EmulatorError::Link {
            device,
            port: link.to_path_buf(),
            target: target.to_path_buf(),
            source,
        };
        if let Some(dir) = link.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(error)?;
        }
        match std::fs::symlink_metadata(link) {
            Ok(m) if m.file_type().is_symlink() => std::fs::remove_file(link).map_err(error)?,
            Ok(_) => {
                return Err(EmulatorError::Occupied {
                    device,
                    port: link.to_path_buf(),
                });
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(error(e)),
        }
        std::os::unix::fs::symlink(target, link).map_err(error)?;
        Ok(PtyLink {
            link: link.to_path_buf(),
            target: target.to_path_buf(),
        })
    }
}

impl Drop for PtyLink {
    fn drop(&mut self) {
        if std::fs::read_link(&self.link).is_ok_and(|t| t == self.target)
            && let Err(e) = std::fs::remove_file(&self.link)
        {
            tracing::warn!("cannot remove the link {}: {e}", self.link.display());
        }
    }
}

/// The emulator's loop, until SIGINT/SIGTERM: the board's ticks on CLOCK_MONOTONIC, the
/// WT931's frames, and the host's frames read as they come (the wait for them ends at the next
/// event, and at least every [`MAX_WAIT`]).
///
/// The fault injector sees the board's configurations as episodes and its ticks as samples,
/// so `FRSBA_FAULT` can make the emulated hardware die at a tick.
pub fn run<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
) -> Result<(), EmulatorError> {
    let rig = &configs.rig;
    let (
        Some(emulator),
        AngleBackend::Wt931 {
            port: angle_port,
            baud: angle_baud,
            axis,
            ..
        },
        ValveBackend::Bridge {
            port: valves_port,
            baud: valves_baud,
            ..
        },
    ) = (&rig.emulator, &rig.angle, &rig.valves)
    else {
        return Err(EmulatorError::Rig);
    };
    let plant = PlantStage::new(&configs.plant, &configs.sensors).map_err(EmulatorError::Plant)?;
    let mut lines = Lines {
        wt931: Pty::open(Device::Wt931, angle_port, *angle_baud)?,
        bridge: Pty::open(Device::Bridge, valves_port, *valves_baud)?,
    };
    announce_ready();
    let firmware = FirmwareInfo {
        major: FIRMWARE_MAJOR,
        minor: FIRMWARE_MINOR,
        adc_bits: emulator.adc_bits,
    };
    let t0_ns = frsba_wire::monotonic_ns();
    let mut bench = Bench::new(plant, firmware, *axis, emulator.wt931_output_hz, t0_ns);
    let mut buf = [0u8; 512];
    let mut ignored = [0u8; 64];
    let mut host_bytes_to_wt931 = 0u64;
    let stop_check_ns = STOP_CHECK.as_nanos() as u64;
    let mut next_stop_check = t0_ns;
    let mut late = LateTicks::default();
    loop {
        late.ticks_due(&mut bench, &mut lines, faults)?;
        let now = frsba_wire::monotonic_ns();
        if now >= next_stop_check {
            if bus.termination_requested() {
                break;
            }
            next_stop_check = now + stop_check_ns;
            lines.wt931.check_baud();
            lines.bridge.check_baud();
        }
        if bench
            .next_wt931_ns()
            .is_some_and(|due| due <= frsba_wire::monotonic_ns())
        {
            bench.wt931_frame(frsba_wire::monotonic_ns(), &mut lines.out())?;
        }
        // The WT931 ignores what the host sends it (the setup tool's commands): the emulated
        // device always streams angles at its configured rate. Drained, so a writer never
        // blocks on a full buffer.
        host_bytes_to_wt931 += lines.wt931.read(&mut ignored, Duration::ZERO)? as u64;
        let next = [
            Some(bench.next_tick_ns()),
            bench.next_wt931_ns(),
            Some(next_stop_check),
        ]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(now);
        let left = Duration::from_nanos(next.saturating_sub(frsba_wire::monotonic_ns()));
        let wait = if left <= SPIN {
            Duration::ZERO
        } else {
            (left - SPIN).min(MAX_WAIT)
        };
        let n = lines.bridge.read(&mut buf, wait)?;
        if n > 0 {
            // A tick that fell due while waiting is the board's before these bytes are.
            late.ticks_due(&mut bench, &mut lines, faults)?;
            bench.receive(&buf[..n], frsba_wire::monotonic_ns(), &mut lines.out())?;
        }
    }
    let c = bench.counters();
    let board = bench.board().counters();
    let rx = bench.receiver_counters();
    tracing::info!(
        ticks = c.ticks,
        late_ticks = c.late_ticks,
        worst_late_us = c.worst_late_ns / 1000,
        lateness = %c.lateness_text(),
        hellos = c.hellos_accepted,
        host_frames_accepted = rx.frames,
        host_frames_rejected = rx.bad_frames(),
        schedules_accepted = board.schedules_accepted,
        schedules_late = board.schedules_late,
        watchdog_ticks = c.watchdog_ticks,
        angle_frames = c.angle_frames,
        angle_frames_skipped = c.angle_frames_skipped,
        windows_merged = c.windows_merged,
        windows_incomplete = c.windows_incomplete,
        dropped_wt931 = lines.wt931.dropped,
        dropped_bridge = lines.bridge.dropped,
        host_bytes_to_wt931,
        "emulator stopped"
    );
    Ok(())
}

/// The two emulated lines.
struct Lines {
    wt931: Pty,
    bridge: Pty,
}

impl Lines {
    /// Where [`Bench`] sends its bytes.
    fn out(&mut self) -> impl FnMut(Port, &[u8]) -> Result<(), EmulatorError> + '_ {
        |port, bytes| match port {
            Port::Wt931 => self.wt931.write(bytes),
            Port::Bridge => self.bridge.write(bytes),
        }
    }
}

/// The ticks that are due, handled in turn, with one warning per stall.
#[derive(Default)]
struct LateTicks {
    /// The last tick handled was late by more than a period.
    in_stall: bool,
}

impl LateTicks {
    /// Every tick due by now (several after a stall: the board's ticks are consecutive, only
    /// late), each followed by the fault injector's look at it.
    fn ticks_due(
        &mut self,
        bench: &mut Bench,
        lines: &mut Lines,
        faults: &mut Injector,
    ) -> Result<(), EmulatorError> {
        while bench.next_tick_ns() <= frsba_wire::monotonic_ns() {
            let late_ns = bench.tick(frsba_wire::monotonic_ns(), &mut lines.out())?;
            let period_ns = u64::from(bench.board().period_us()) * 1000;
            let late = late_ns > period_ns;
            if late && !self.in_stall {
                tracing::warn!(
                    tick = bench.board().tick(),
                    late_us = late_ns / 1000,
                    "emulated board tick late by more than one period"
                );
            }
            self.in_stall = late;
            if bench.board().config().is_some()
                && let Some(tick) = bench.board().tick()
            {
                faults.at_sample(PLANT_SIM, bench.configurations(), true, u64::from(tick));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::convert::Infallible;

    use frsba_bridge::protocol::{BoardToHost, HostMessage, PRESSURE_LIMIT_OFF};
    use frsba_bridge::{Edges, Hello, Schedule, Status};
    use frsba_pipeline::testing::repository_configs;
    use frsba_sensor::wt931::Parser;

    use super::*;

    const T0: u64 = 1_000_000_000;
    const MS: u64 = 1_000_000;

    fn plant() -> PlantStage {
        let c = repository_configs();
        PlantStage::new(&c.plant, &c.sensors).unwrap()
    }

    fn bench(wt931_hz: f64) -> Bench {
        let firmware = FirmwareInfo {
            major: FIRMWARE_MAJOR,
            minor: FIRMWARE_MINOR,
            adc_bits: 14,
        };
        Bench::new(plant(), firmware, Axis::Pitch, wt931_hz, T0)
    }

    /// What the bench wrote on each line.
    #[derive(Default)]
    struct Wire {
        bridge: Vec<u8>,
        wt931: Vec<u8>,
    }

    impl Wire {
        fn out(&mut self) -> impl FnMut(Port, &[u8]) -> Result<(), Infallible> + '_ {
            |port, bytes| {
                match port {
                    Port::Bridge => self.bridge.extend_from_slice(bytes),
                    Port::Wt931 => self.wt931.extend_from_slice(bytes),
                }
                Ok(())
            }
        }

        fn board_messages(&self) -> Vec<BoardMessage> {
            let mut rx = Receiver::<BoardToHost>::new();
            let mut messages = Vec::new();
            rx.feed(&self.bridge, |e| messages.push(e.unwrap().message));
            messages
        }

        fn statuses(&self) -> Vec<Status> {
            self.board_messages()
                .into_iter()
                .filter_map(|m| match m {
                    BoardMessage::Status(s) => Some(s),
                    BoardMessage::HelloAck(_) => None,
                })
                .collect()
        }

        fn angles(&self) -> Vec<Angles> {
            let mut parser = Parser::new();
            self.wt931
                .iter()
                .filter_map(|&b| match parser.push(b) {
                    Some(Frame::Angles(a)) => Some(a),
                    other => {
                        assert!(other.is_none(), "angle frames only: {other:?}");
                        None
                    }
                })
                .collect()
        }
    }

    fn host(messages: &[HostMessage]) -> Vec<u8> {
        let mut tx = Transmitter::new();
        messages
            .iter()
            .flat_map(|m| tx.frame(m).as_bytes().to_vec())
            .collect()
    }

    fn hello(period_us: u16) -> HostMessage {
        HostMessage::Hello(Hello::new(2, period_us, PRESSURE_LIMIT_OFF))
    }

    /// The board ticks at power-up, every 5000 µs until a HELLO; an accepted HELLO is answered
    /// and starts tick 0 at its receipt, with the new period from there; the WT931 sends one
    /// frame per tick while its rate is the ticks', and keeps its own clock once it is not.
    #[test]
    fn ticks_follow_the_board_clock_and_a_hello_restarts_them_at_its_receipt() {
        let mut b = bench(200.0);
        let mut wire = Wire::default();
        assert_eq!(b.next_tick_ns(), T0);
        assert_eq!(b.tick(T0, &mut wire.out()), Ok(0));
        assert_eq!(b.next_tick_ns(), T0 + 5 * MS);
        assert_eq!(b.tick(T0 + 5 * MS + 80_000, &mut wire.out()), Ok(80_000));
        assert_eq!(b.next_wt931_ns(), None, "200 Hz: one frame per 5 ms tick");
        b.receive(&host(&[hello(10_000)]), T0 + 7_300_000, &mut wire.out())
            .unwrap();
        let messages = wire.board_messages();
        let BoardMessage::HelloAck(ack) = messages[2] else {
            panic!("{messages:?}")
        };
        assert!(ack.accepted);
        assert_eq!((ack.adc_bits, ack.period_us), (14, 10_000));
        let statuses = wire.statuses();
        let ticks: Vec<(u32, u32)> = statuses.iter().map(|s| (s.tick, s.board_time_us)).collect();
        assert_eq!(ticks, [(0, 0), (1, 5000), (0, 7300)]);
        assert!(statuses[1].faults.contains(Faults::UNCONFIGURED));
        assert!(!statuses[2].faults.contains(Faults::UNCONFIGURED));
        assert_eq!(
            b.plant().truth().time_s,
            0.0073,
            "the plant is at the receipt"
        );
        assert_eq!(b.next_tick_ns(), T0 + 17_300_000);
        assert_eq!(
            b.next_wt931_ns(),
            Some(T0 + 12_300_000),
            "200 Hz at 10 ms ticks: its own clock, from the HELLO's tick"
        );
        assert_eq!(wire.angles().len(), 3);
        let c = b.counters();
        assert_eq!(
            (c.ticks, c.hellos_accepted, c.late_ticks, c.worst_late_ns),
            (3, 1, 0, 80_000)
        );
        assert_eq!(c.lateness[..2], [2, 1]);
    }

    /// A schedule for the current window acts from its receipt: the plant is integrated exactly
    /// as one advanced by hand with the coil switching on there, and the next status carries
    /// what that plant's sensors read.
    #[test]
    fn a_schedule_acts_on_the_plant_from_its_receipt() {
        let mut b = bench(200.0);
        let mut wire = Wire::default();
        b.tick(T0, &mut wire.out()).unwrap();
        b.receive(&host(&[hello(5000)]), T0 + MS, &mut wire.out())
            .unwrap();
        let charging = HostMessage::Schedule(Schedule {
            window: 0,
            initial: [true, false],
            edges: [Edges::NONE, Edges::NONE],
        });
        b.receive(&host(&[charging]), T0 + 3 * MS, &mut wire.out())
            .unwrap();
        b.tick(T0 + 6 * MS, &mut wire.out()).unwrap();

        let mut reference = plant();
        reference.sample();
        reference.advance(&CoilSchedule::constant(0.0, 0.001, [false; 2]));
        reference.sample();
        let mut window = CoilSchedule::constant(0.001, 0.006, [false; 2]);
        window.push_edge(
            0,
            CoilEdge {
                time_s: 0.003,
                on: true,
            },
        );
        reference.advance(&window);
        let raw = reference.sample();
        assert_eq!(b.plant().truth(), reference.truth());
        let last = *wire.statuses().last().unwrap();
        assert_eq!(
            (last.tick, last.chamber_counts, last.supply_counts),
            (1, raw.chamber_pressure_counts, raw.supply_pressure_counts)
        );
        assert_eq!(
            (last.coils, last.faults),
            ([true, false], Faults::NONE),
            "tick 1 holds window 0's coils"
        );
        let angles = wire.angles();
        assert_eq!(
            angles.last().unwrap().raw,
            [0, raw.angle_counts, 0],
            "the pitch axis carries the angle"
        );
        assert_eq!(angles.last().unwrap().version, WT931_VERSION);
    }

    /// At its own rate the WT931 sends at its instants with the latest sampled angle; frames a
    /// stall made due are not sent as a burst, the newest one is.
    #[test]
    fn the_wt931_keeps_its_own_rate_and_skips_what_a_stall_made_due() {
        let mut b = bench(100.0);
        let mut wire = Wire::default();
        b.tick(T0, &mut wire.out()).unwrap();
        assert_eq!(b.next_wt931_ns(), Some(T0));
        b.wt931_frame(T0, &mut wire.out()).unwrap();
        assert_eq!(b.next_wt931_ns(), Some(T0 + 10 * MS));
        b.wt931_frame(T0 + 35 * MS, &mut wire.out()).unwrap();
        assert_eq!(b.next_wt931_ns(), Some(T0 + 40 * MS));
        assert_eq!(wire.angles().len(), 2);
        let c = b.counters();
        assert_eq!((c.angle_frames, c.angle_frames_skipped), (2, 2));
    }

    /// More coil changes in one window than a coil schedule holds (replacement schedules, one
    /// after another): the window is integrated with the first ones and the last, so the coil
    /// ends it as the board left it, and the merge is counted.
    #[test]
    fn more_changes_than_a_schedule_holds_are_merged_into_the_last() {
        let mut b = bench(200.0);
        let mut wire = Wire::default();
        b.tick(T0, &mut wire.out()).unwrap();
        b.receive(&host(&[hello(5000)]), T0, &mut wire.out())
            .unwrap();
        for k in 0..11u64 {
            let s = HostMessage::Schedule(Schedule {
                window: 0,
                initial: [k % 2 == 0, false],
                edges: [Edges::NONE, Edges::NONE],
            });
            b.receive(&host(&[s]), T0 + 100_000 + k * 400_000, &mut wire.out())
                .unwrap();
        }
        assert_eq!(b.board().edges_in_window().changes.len(), 11);
        b.tick(T0 + 5 * MS, &mut wire.out()).unwrap();
        assert_eq!(b.counters().windows_merged, 1);
        assert_eq!(wire.statuses().last().unwrap().coils, [true, false]);
        assert_eq!(b.plant().truth().time_s, 0.005);
    }
}
