//! The valve driver on a bridge-board rig (docs/hardware.md): the same safety core and PWM cut
//! ([`DriverStage`]), with the board as the valves and as the chain's clock.
//!
//! The board samples both pressure sensors at every tick of its own period and sends a STATUS;
//! this loop hands the counts on to the sensor service as sample k (`frsba/board/raw`: k is the
//! tick minus the episode's first tick), waits for the controller's command k, cuts window k
//! through the safety core and sends it to the board as the schedule of that tick — edges
//! already due when it arrives are applied at once by the board, the others at their time —
//! with window k+1 as the safety core cuts it if its command does not come, which the board
//! plays from tick k+1 until command k+1's schedule replaces it from its receipt. A
//! window whose command has not come when the next tick's STATUS arrives is over: the safety
//! core decides it alone (held one period, then both valves closed) and nothing is sent for it,
//! so the board, holding the last schedule's state, closes both valves at the same moment by
//! its own watchdog. Between episodes it sends schedules with both coils off every tick, and on
//! stop a STOP. The board's watchdog closes both valves within `watchdog_periods` periods of a
//! killed or frozen driver, whatever this process does.

use std::path::Path;
use std::time::Duration;

use frsba_bridge::link::{BridgeLink, NativePort};
use frsba_bridge::protocol::{Edge, Edges, Faults, Hello, PROTOCOL_VERSION, Schedule, Status};
use frsba_pipeline::PipelineError;
use frsba_pipeline::chain::{
    Episodes, Ordered, Wakes, announce_ready, episode_error, episode_span, is_tracking,
    runs_something,
};
use frsba_pipeline::convert::{coils_to_wire, header};
use frsba_pipeline::names::{SENSOR, VALVE_DRIVER};
use frsba_stages::{ConfigSet, DriverStage};
use frsba_valve::{CoilSchedule, Command, SafetyState};
use frsba_wire::fault::Injector;
use frsba_wire::{Bus, CoilSample, CommandSample, EpisodeSample, RawSample, SourceId, topic};
use iceoryx2::service::Service;

/// The rig's bridge board.
#[derive(Debug, Clone)]
pub struct BridgeRig<'a> {
    pub port: &'a Path,
    pub baud: u32,
    pub watchdog_periods: u8,
    pub hello_timeout_ms: u64,
    pub pressure_limit_kpa: f64,
}

/// The reader thread's read timeout: how often it looks at its stop flag.
const READER_TIMEOUT: Duration = Duration::from_millis(20);

/// Ticks without a STATUS after which the board is taken for lost (an error: the process
/// ends, and with it the schedules; the board closes the valves by its watchdog).
const BOARD_SILENT_TICKS: u32 = 40;

/// One episode on the board.
struct Run {
    span: tracing::Span,
    episode: u64,
    tracking: bool,
    n: u64,
    start_ns: u64,
    driver: DriverStage,
    /// The board tick of sample 0 (None until the first STATUS at or after `start_ns`).
    first_tick: Option<u32>,
    /// The episode was applied before its start: sample 0 is the first STATUS at or after
    /// it, however late that came (a driver that joins a running episode counts from the
    /// clock instead).
    from_start: bool,
    /// The next window not produced yet.
    next_k: u64,
    /// The newest sample handed on, and when its STATUS arrived (CLOCK_MONOTONIC, ns).
    current: Option<(u64, u64)>,
    /// Chamber pressure of the newest STATUS, kPa.
    chamber_kpa: f64,
    source: u32,
    state: SafetyState,
    /// Send each window's schedule with the next window's as this driver cuts it if that
    /// window's command does not come ([`DriverStage::unanswered`]).
    ahead: bool,
}

/// The bridge rig's valve-driver loop, until the bus is asked to stop.
pub fn run<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
    rig: &BridgeRig<'_>,
) -> Result<(), PipelineError> {
    let timing = &configs.study.timing;
    let sample_hz = timing.sample_hz;
    let port = rig.port.to_string_lossy().into_owned();
    let device = |e| PipelineError::device(format!("bridge board on {port}"), e);
    let chamber_scale = configs.sensors.chamber_pressure.scale();
    let mut link = BridgeLink::open(&port, rig.baud).map_err(device)?;
    // Each window's schedule goes with the next one's as the driver cuts it if no command
    // comes for it (the last duty held one period, or closed): the board plays that from the
    // next tick until the window's own schedule replaces it from its receipt, so a carrier edge
    // at a window's start is not postponed to the command's arrival (0.1-0.5 ms into the
    // window; a third of the 60 Hz edges fall there). The board counts a window with a
    // schedule in force as fed, so the schedule sent ahead feeds one window more: the board is
    // asked for one period less, and the valves still close `watchdog_periods` windows after
    // the last schedule (a rig of one period sends nothing ahead).
    let ahead = rig.watchdog_periods >= 2;
    let hello = Hello {
        protocol: PROTOCOL_VERSION,
        watchdog_periods: rig.watchdog_periods - u8::from(ahead),
        period_us: (1e6 / sample_hz).round() as u16,
        pressure_limit_counts: chamber_scale.counts_from_kpa(rig.pressure_limit_kpa),
    };
    let ack = link
        .hello(hello, Duration::from_millis(rig.hello_timeout_ms))
        .map_err(device)?;
    for (name, bits) in [
        ("chamber_pressure", configs.sensors.chamber_pressure.bits),
        ("supply_pressure", configs.sensors.supply_pressure.bits),
    ] {
        if u32::from(ack.adc_bits) != bits {
            return Err(PipelineError::device(
                format!("bridge board on {port}"),
                AdcMismatch {
                    board_bits: ack.adc_bits,
                    field: name,
                    sheet_bits: bits,
                },
            ));
        }
    }
    tracing::info!(
        port,
        firmware = format!("{}.{}", ack.firmware_major, ack.firmware_minor),
        adc_bits = ack.adc_bits,
        watchdog_periods = ack.watchdog_periods,
        schedules_ahead = ahead,
        "bridge board ready"
    );
    // The board's frames are read on a thread of their own, which rings this loop's doorbell
    // per STATUS: the loop then wakes for a STATUS as promptly as for a command (a timed wait
    // on the doorbell sleeps for milliseconds, measured 6.7-12 ms for 250 us asked).
    let reader = {
        use serialport::SerialPort as _;
        let open_error = |e| {
            device(frsba_bridge::link::LinkError::Open {
                port: port.clone(),
                baud: rig.baud,
                source: e,
            })
        };
        let mut clone = link.port_mut().try_clone_native().map_err(open_error)?;
        clone.set_timeout(READER_TIMEOUT).map_err(open_error)?;
        BoardReader::start::<S>(BridgeLink::new(clone, port.clone()), bus.domain())
    };
    let episodes = Episodes::new(bus)?;
    let mut commands = Ordered::<S, CommandSample>::new(bus, topic::COMMAND)?;
    let board_out = bus.outbox::<RawSample>(topic::BOARD_RAW, &[SENSOR])?;
    let coils_out = bus.outbox::<CoilSample>(topic::COILS, &[])?;
    let doorbell = bus.doorbell(VALVE_DRIVER)?;
    let mut stop_requests = super::EmergencyStop::new(bus)?;
    let mut stop_sent = false;
    announce_ready();
    let start = |e: &EpisodeSample| -> Result<Option<Run>, PipelineError> {
        if !runs_something(e) {
            return Ok(None);
        }
        if !e.is_realtime() {
            tracing::error!(
                episode = e.header.episode,
                "a lockstep episode on a bridge rig: real hardware runs in real time only; \
                 the valves stay closed"
            );
            return Ok(None);
        }
        Ok(Some(Run {
            span: episode_span(e),
            episode: e.header.episode,
            tracking: is_tracking(e),
            n: e.n_samples,
            start_ns: e.start_ns,
            driver: DriverStage::new(timing, &configs.study.valve_safety)
                .map_err(|x| episode_error(e, x))?,
            first_tick: None,
            from_start: frsba_wire::monotonic_ns() < e.start_ns,
            next_k: 0,
            current: None,
            chamber_kpa: f64::NAN,
            source: 1,
            state: SafetyState::Watchdog,
            ahead,
        }))
    };
    let mut run: Option<Run> = None;
    let mut wakes = Wakes::default();
    let mut seen = Faults::NONE;
    let mut silent_since = frsba_wire::monotonic_ns();
    let period_ns = (1e9 / sample_hz).round() as u64;
    let result = (|| -> Result<(), PipelineError> {
        loop {
            let rung = doorbell.wait(frsba_pipeline::chain::IDLE_WAIT)?;
            if wakes.should_stop(bus, rung) {
                return Ok(());
            }
            if stop_requests.received()? && !stop_sent {
                link.stop().map_err(device)?;
                stop_sent = true;
            }
            if let Some(e) = episodes.newest()? {
                run = start(&e)?;
                commands.applied(run.as_ref().map(|r| r.episode), None);
            }
            while let Some(received) = reader.next() {
                let (status, now) = received.map_err(device)?;
                silent_since = now;
                seen = log_faults(&port, seen, &status);
                on_status(
                    &mut link,
                    &mut run,
                    stop_sent,
                    &status,
                    now,
                    sample_hz,
                    &chamber_scale,
                    &board_out,
                    &coils_out,
                )
                .map_err(|e| match e {
                    Step::Link(e) => device(e),
                    Step::Bus(e) => e,
                })?;
            }
            let silent = frsba_wire::monotonic_ns().saturating_sub(silent_since);
            if silent > u64::from(BOARD_SILENT_TICKS) * period_ns {
                return Err(PipelineError::device(
                    format!("bridge board on {port}"),
                    BoardSilent {
                        ms: silent / 1_000_000,
                    },
                ));
            }
            while let Some(c) = commands.next_sample()? {
                if let Some(e) =
                    episodes.follow(run.as_ref().map(|r| r.episode), c.header.episode)?
                {
                    run = start(&e)?;
                    commands.applied(run.as_ref().map(|r| r.episode), None);
                    commands.push_ready(c);
                    continue;
                }
                let Some(r) = run.as_mut().filter(|r| r.episode == c.header.episode) else {
                    commands.hold(c);
                    continue;
                };
                let k = c.header.seq;
                // Only the command of the window the board is in: an older one is over.
                let Some((current, arrived_ns)) = r.current.filter(|(cur, _)| *cur == k) else {
                    continue;
                };
                if k < r.next_k {
                    continue;
                }
                faults.at_sample(VALVE_DRIVER, r.episode, r.tracking, k);
                if c.header.source_pid != 0 {
                    r.source = c.header.source_pid;
                }
                let command = Command {
                    source_id: r.source,
                    seq: k,
                    sample_time_s: k as f64 / sample_hz,
                    duty: c.duty,
                    mode: c.mode,
                };
                let now_s = current as f64 / sample_hz
                    + frsba_wire::monotonic_ns().saturating_sub(arrived_ns) as f64 * 1e-9;
                let tick = r.first_tick.unwrap_or(0).wrapping_add(k as u32);
                produce(
                    r,
                    k,
                    now_s,
                    Some(&command),
                    Some(tick),
                    stop_sent,
                    &mut link,
                    &coils_out,
                    sample_hz,
                )
                .map_err(|e| match e {
                    Step::Link(e) => device(e),
                    Step::Bus(e) => e,
                })?;
            }
        }
    })();
    // Stopping, or failing: a STOP closes both valves now and until the next HELLO (the board's
    // watchdog would close them two periods later anyway).
    if let Err(e) = link.stop() {
        tracing::warn!("could not send STOP to the bridge board on {port}: {e}");
    }
    let c = reader.stop();
    tracing::info!(
        port,
        statuses = c.statuses,
        seq_gaps = c.seq_gaps,
        frames_lost = c.frames_lost,
        "bridge board closed"
    );
    result
}

/// The thread that reads the board's frames: each STATUS with its arrival time
/// (CLOCK_MONOTONIC, ns) into a channel, and a ring of the valve driver's doorbell.
struct BoardReader {
    statuses: std::sync::mpsc::Receiver<Result<(Status, u64), frsba_bridge::link::LinkError>>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<frsba_bridge::link::LinkCounters>>,
}

impl BoardReader {
    fn start<S: Service>(mut link: BridgeLink<NativePort>, domain: &str) -> Self {
        use std::sync::atomic::Ordering;
        let (tx, statuses) = std::sync::mpsc::channel();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = stop.clone();
        let domain = domain.to_string();
        let thread = std::thread::Builder::new()
            .name("bridge-reader".into())
            .spawn(move || {
                // Its own node: a bus is not shared between threads. It leaves dead nodes
                // alone (the process's main bus cleans them).
                let ringer =
                    frsba_wire::Bus::<S>::leaving_dead_nodes(&domain, "valve-driver-board")
                        .and_then(|b| b.ringer(VALVE_DRIVER).map(|r| (b, r)));
                let (_bus, ringer) = match ringer {
                    Ok(r) => r,
                    Err(e) => {
                        tracing::error!("bridge reader: cannot ring the valve driver: {e}");
                        return link.counters();
                    }
                };
                while !flag.load(Ordering::Relaxed) {
                    let got = link.poll_status(READER_TIMEOUT);
                    let now = frsba_wire::monotonic_ns();
                    let failed = got.is_err();
                    match got {
                        Ok(None) => continue,
                        Ok(Some(status)) => {
                            if tx.send(Ok((status, now))).is_err() {
                                break;
                            }
                        }
                        Err(e) => {
                            let _ = tx.send(Err(e));
                        }
                    }
                    if let Err(e) = ringer.ring() {
                        tracing::warn!("bridge reader: {e}");
                    }
                    if failed {
                        break;
                    }
                }
                link.counters()
            })
            .ok();
        Self {
            statuses,
            stop,
            thread,
        }
    }

    /// The next STATUS read (or the reader's error), without waiting.
    fn next(&self) -> Option<Result<(Status, u64), frsba_bridge::link::LinkError>> {
        self.statuses.try_recv().ok()
    }

    /// Stop the thread; what it counted of the board's frames.
    fn stop(mut self) -> frsba_bridge::link::LinkCounters {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

/// A step's failure: the board's link or the bus.
enum Step {
    Link(frsba_bridge::link::LinkError),
    Bus(PipelineError),
}

impl From<frsba_bridge::link::LinkError> for Step {
    fn from(e: frsba_bridge::link::LinkError) -> Self {
        Self::Link(e)
    }
}

impl From<frsba_wire::BusError> for Step {
    fn from(e: frsba_wire::BusError) -> Self {
        Self::Bus(e.into())
    }
}

/// A new tick of the board: the sample handed on, the window before it finished.
#[allow(clippy::too_many_arguments)]
fn on_status<S: Service>(
    link: &mut BridgeLink<NativePort>,
    run: &mut Option<Run>,
    stopped: bool,
    status: &Status,
    now_ns: u64,
    sample_hz: f64,
    chamber: &frsba_sensor::PressureScale,
    board_out: &frsba_wire::Outbox<S, RawSample>,
    coils_out: &frsba_wire::Outbox<S, CoilSample>,
) -> Result<(), Step> {
    let Some(r) = run.as_mut() else {
        if !stopped {
            send_off(link, status.tick)?;
        }
        return Ok(());
    };
    let first = match r.first_tick {
        Some(t) => t,
        None if now_ns >= r.start_ns => {
            // Sample 0 is the first tick at or after the episode's start; a driver that joins a
            // running episode (a restart, whose HELLO set the board's tick to 0) counts the
            // samples since the start from the clock, so k goes on where the episode is.
            // (A first tick read more than a period late — a busy host — made sample 1 the
            // first, and an identification episode, which must start at sample 0, had to be
            // run again: 1 bench run in 5 beside other real-time tests.)
            let period_ns = 1e9 / sample_hz;
            let k0 = if r.from_start {
                0
            } else {
                ((now_ns - r.start_ns) as f64 / period_ns).floor() as u32
            };
            let t = status.tick.wrapping_sub(k0);
            r.first_tick = Some(t);
            r.next_k = u64::from(k0);
            t
        }
        None => {
            if !stopped {
                send_off(link, status.tick)?;
            }
            return Ok(());
        }
    };
    let k = u64::from(status.tick.wrapping_sub(first));
    r.chamber_kpa = chamber.kpa_from_counts(status.chamber_counts);
    // Windows that ended without their command: the safety core alone, nothing sent.
    let missed = r.next_k < k.min(r.n);
    while r.next_k < k.min(r.n) {
        let w = r.next_k;
        produce(
            r,
            w,
            (w + 1) as f64 / sample_hz,
            None,
            None,
            stopped,
            link,
            coils_out,
            sample_hz,
        )?;
    }
    if k >= r.n {
        // The episode is over: coils off until the next one.
        if !stopped {
            send_off(link, status.tick)?;
        }
        *run = None;
        return Ok(());
    }
    if missed && r.ahead && !stopped {
        // Nothing was sent ahead for this window (the last one had no command): it gets what
        // the safety core cuts without its command now, until that command replaces it.
        link.send_schedule(&unanswered(r, k, status.tick, sample_hz))?;
    }
    let h = header(k, r.episode, sample_hz, SourceId::ValveDriver);
    board_out.send(RawSample {
        header: h,
        time_s: k as f64 / sample_hz,
        angle_counts: 0,
        chamber_pressure_counts: status.chamber_counts,
        supply_pressure_counts: status.supply_counts,
        _pad: 0,
    })?;
    r.current = Some((k, now_ns));
    Ok(())
}

/// Window `k` through the safety core at the driver's time `now_s`; sent to the board as the
/// schedule of board tick `tick` (None: the window is over, only recorded).
#[allow(clippy::too_many_arguments)]
fn produce<S: Service>(
    r: &mut Run,
    k: u64,
    now_s: f64,
    command: Option<&Command>,
    tick: Option<u32>,
    stopped: bool,
    link: &mut BridgeLink<NativePort>,
    coils_out: &frsba_wire::Outbox<S, CoilSample>,
    sample_hz: f64,
) -> Result<(), Step> {
    // After an emergency stop the board refuses schedules until the next HELLO; the windows
    // are still cut (off) and recorded.
    let w = if stopped {
        r.driver.off(k)
    } else {
        r.driver.window(k, now_s, command, r.chamber_kpa)
    };
    if w.state != r.state {
        let _e = r.span.enter();
        if r.state == SafetyState::Normal {
            tracing::warn!(k, state = ?w.state, "valves closed by the safety core");
        }
        r.state = w.state;
    }
    if let Some(tick) = tick.filter(|_| !stopped) {
        link.send_schedule(&to_board(tick, &w.schedule))?;
        if r.ahead {
            link.send_schedule(&unanswered(r, k + 1, tick.wrapping_add(1), sample_hz))?;
        }
    }
    coils_out.send(coils_to_wire(
        header(k, r.episode, sample_hz, SourceId::ValveDriver),
        &w.schedule,
        w.duty,
        w.state.code(),
    ))?;
    r.next_k = k + 1;
    Ok(())
}

/// Window `k` as the safety core cuts it from its start without its command
/// ([`DriverStage::unanswered`]), as the schedule of board window `tick`; both coils off past
/// the episode's end.
fn unanswered(r: &Run, k: u64, tick: u32, sample_hz: f64) -> Schedule {
    if k < r.n {
        let w = r.driver.unanswered(k, k as f64 / sample_hz, r.chamber_kpa);
        to_board(tick, &w.schedule)
    } else {
        off(tick)
    }
}

/// Both coils off in board window `tick` and in the next: between episodes the board, asked
/// for one period less ([`run`]), is fed at every tick.
fn send_off(
    link: &mut BridgeLink<NativePort>,
    tick: u32,
) -> Result<(), frsba_bridge::link::LinkError> {
    link.send_schedule(&off(tick))?;
    link.send_schedule(&off(tick.wrapping_add(1)))
}

/// Both coils off in board window `tick`.
fn off(tick: u32) -> Schedule {
    Schedule {
        window: tick,
        initial: [false; 2],
        edges: [Edges::NONE; 2],
    }
}

/// The window's coil schedule as the board's: edges in µs from the window's start. The PWM cut
/// of one 5 ms window at 60 Hz has at most two edges per valve; a schedule with more than the
/// protocol's four keeps the first three and ends in the last edge's state, so the coil's state
/// at the window's end is the driver's.
fn to_board(tick: u32, s: &CoilSchedule) -> Schedule {
    let period_us = ((s.t_end_s - s.t_start_s) * 1e6).round().max(1.0);
    let edges = [0, 1].map(|v| {
        let all: Vec<Edge> = s
            .valve_edges(v)
            .iter()
            .map(|e| Edge {
                offset_us: ((e.time_s - s.t_start_s) * 1e6)
                    .round()
                    .clamp(0.0, period_us - 1.0) as u16,
                on: e.on,
            })
            .collect();
        let kept: Vec<Edge> = if all.len() > frsba_bridge::protocol::MAX_EDGES {
            let mut k = all[..frsba_bridge::protocol::MAX_EDGES - 1].to_vec();
            k.push(all[all.len() - 1]);
            k
        } else {
            all
        };
        Edges::new(&kept).unwrap_or(Edges::NONE)
    });
    Schedule {
        window: tick,
        initial: s.initial_on,
        edges,
    }
}

/// Log the board's fault flags as they appear (and once they are gone).
fn log_faults(port: &str, seen: Faults, status: &Status) -> Faults {
    let sticky = Faults::WATCHDOG | Faults::OVER_PRESSURE | Faults::STOPPED | Faults::UNCONFIGURED;
    let now = status.faults;
    let events = Faults::LATE | Faults::RX_ERROR;
    let new_events = Faults::from_bits(now.bits() & events.bits()).unwrap_or(Faults::NONE);
    if new_events != Faults::NONE {
        tracing::warn!(port, tick = status.tick, faults = %new_events, "bridge board");
    }
    let held = Faults::from_bits(now.bits() & sticky.bits()).unwrap_or(Faults::NONE);
    if held != seen {
        if held == Faults::NONE {
            tracing::info!(port, tick = status.tick, "bridge board: no fault");
        } else {
            tracing::warn!(port, tick = status.tick, faults = %held, "bridge board: valves closed");
        }
    }
    held
}

/// No STATUS for [`BOARD_SILENT_TICKS`] periods.
#[derive(Debug, thiserror::Error)]
#[error(
    "no STATUS for {ms} ms: the board is unplugged, reset or hung (its watchdog has closed the valves)"
)]
struct BoardSilent {
    ms: u64,
}

/// The board's ADC is not the pressure sensors' of the data sheet.
#[derive(Debug, thiserror::Error)]
#[error(
    "its ADC has {board_bits} bits, sensors.toml {field}.bits = {sheet_bits}: set the data sheet \
     to the board's ADC"
)]
struct AdcMismatch {
    board_bits: u8,
    field: &'static str,
    sheet_bits: u32,
}
