//! The bridge board's rules (`docs/hardware.md`, "The board's rules") as a pure core.
//!
//! [`BoardCore`] is what the firmware does between its UART and its coils, without the UART,
//! the timer or the ADC: the caller hands it decoded frames with the moment they arrived
//! within the current tick, and calls [`BoardCore::on_tick`] at every period with the tick's
//! ADC readings. It is the Rust mirror of the C firmware (both are checked against the same
//! specification) and the heart of the hardware-in-the-loop emulator, which integrates a
//! simulated actuator over each window with the coil edges the core reports it applied
//! ([`BoardCore::coils_at`], [`BoardCore::edges_in_window`]), so a late schedule's edges act at
//! its receipt exactly as they would on the board.
//!
//! The core reads no clock and allocates nothing; every input is accepted without panic.

use crate::protocol::{
    BoardMessage, CHARGING, EXHAUST, Faults, Hello, HelloAck, HostMessage, MAX_EDGES,
    PRESSURE_LIMIT_OFF, PROTOCOL_VERSION, RejectReason, Schedule, Status, UNCONFIGURED_PERIOD_US,
};

/// Who the board says it is in `HELLO_ACK`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FirmwareInfo {
    /// Firmware major version.
    pub major: u8,
    /// Firmware minor version.
    pub minor: u8,
    /// Resolution of the pressure readings.
    pub adc_bits: u8,
}

impl FirmwareInfo {
    /// The reference firmware 1.0 on the ATmega328P's own 10-bit ADC.
    pub const REFERENCE: FirmwareInfo = FirmwareInfo {
        major: 1,
        minor: 0,
        adc_bits: 10,
    };
}

/// The configuration an accepted `HELLO` puts in force.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BoardConfig {
    /// Periods without an accepted schedule after which both coils go off.
    pub watchdog_periods: u8,
    /// The control period.
    pub period_us: u16,
    /// Chamber ADC count above which both coils go off (0xFFFF: off).
    pub pressure_limit_counts: u16,
}

impl BoardConfig {
    /// What a `HELLO_ACK` reports in force before any `HELLO` was accepted: the protocol's
    /// defaults, the over-pressure rule off, and the unconfigured status period.
    pub const POWER_UP: BoardConfig = BoardConfig {
        watchdog_periods: 2,
        period_us: UNCONFIGURED_PERIOD_US,
        pressure_limit_counts: PRESSURE_LIMIT_OFF,
    };

    fn from_hello(hello: &Hello) -> BoardConfig {
        BoardConfig {
            watchdog_periods: hello.watchdog_periods,
            period_us: hello.period_us,
            pressure_limit_counts: hello.pressure_limit_counts,
        }
    }
}

/// One coil switching at `offset_us` into the current window.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CoilChange {
    /// From the window's start.
    pub offset_us: u32,
    /// [`CHARGING`] or [`EXHAUST`].
    pub valve: usize,
    /// The coil state from then on.
    pub on: bool,
}

/// Coil changes the core records per window. Each accepted schedule for the current window
/// adds at most one change per valve at its receipt plus its own edges; 64 hold more
/// replacement schedules than a 250000-baud link carries in the longest (20 ms) window.
pub const MAX_RECORDED_CHANGES: usize = 64;

/// The coils over the current window as the board applied (and, after the last frame, plans
/// to apply) them: the state at the window's start, then every change in time order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AppliedCoils<'a> {
    /// Coil states at the window's start (what the tick's `STATUS` reports).
    pub start: [bool; 2],
    /// Changes in non-decreasing `offset_us`; only real changes, never a coil set to the
    /// state it already has.
    pub changes: &'a [CoilChange],
    /// False when more than [`MAX_RECORDED_CHANGES`] changes happened in this window: the
    /// record then misses some before the last frame's receipt ([`BoardCore::coils_at`] stays
    /// exact from that receipt on, and the board's behaviour never depends on the record).
    pub complete: bool,
}

/// What the core has done, for diagnostics (the board reports only `bad_frames`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BoardCounters {
    /// `HELLO`s applied.
    pub hellos_accepted: u64,
    /// Schedules accepted, for the current or the next window.
    pub schedules_accepted: u64,
    /// Schedules for a window older than the current tick.
    pub schedules_late: u64,
    /// Schedules for a window beyond the next one.
    pub schedules_far: u64,
    /// Schedules for the current or next window with an edge at or beyond the period or a
    /// malformed field.
    pub schedules_invalid: u64,
    /// Schedules refused because the board was stopped or unconfigured.
    pub schedules_refused: u64,
    /// Frames the receiver rejected for their framing or a field ([`BoardCore::on_rejected`]),
    /// malformed schedules excepted (counted by their window's verdict).
    pub frames_rejected: u64,
    /// `STOP`s received.
    pub stops: u64,
}

/// Where a received schedule goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    /// Unconfigured or stopped: refused whatever its window.
    Refused,
    /// For a window before the current tick.
    Late,
    /// For a window after the next one.
    Far,
    /// For the current tick's window.
    Current,
    /// For the next tick's window.
    Next,
}

/// What the current window's coils follow after the last replan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Plan {
    /// Both coils off (stopped, unconfigured, watchdog, over-pressure, just configured).
    Off,
    /// The state they had (no schedule for this window, watchdog not yet due).
    Hold,
    /// The current window's schedule.
    Follow,
}

/// The board's rules: configuration, the tick, the two schedule slots, the watchdog, the
/// over-pressure cut, `STOP`, and the coil states they produce.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BoardCore {
    firmware: FirmwareInfo,
    /// `None` until a `HELLO` is accepted.
    config: Option<BoardConfig>,
    stopped: bool,
    /// The current tick; `None` before the first tick and after an accepted `HELLO` until its
    /// tick 0.
    tick: Option<u32>,
    current: Option<Schedule>,
    next: Option<Schedule>,
    last_window: Option<u32>,
    /// The latest window, at most the current tick, with an accepted schedule: the watchdog's
    /// input (a schedule for the next window feeds it only once that window has begun).
    fed_window: Option<u32>,
    watchdog: bool,
    over_pressure: bool,
    /// `LATE` and `RX_ERROR` seen since the last status.
    pending: Faults,
    bad_frames: u16,
    counters: BoardCounters,
    // The current window's coils: exact from `anchor_us` on (the anchor state, then the
    // current schedule's later edges when following it), recorded before it.
    window_start: [bool; 2],
    anchor_us: u32,
    anchor: [bool; 2],
    plan: Plan,
    record: [CoilChange; MAX_RECORDED_CHANGES],
    record_len: usize,
    record_complete: bool,
}

impl BoardCore {
    /// A board just powered up: unconfigured, both coils off.
    pub fn new(firmware: FirmwareInfo) -> BoardCore {
        BoardCore {
            firmware,
            config: None,
            stopped: false,
            tick: None,
            current: None,
            next: None,
            last_window: None,
            fed_window: None,
            watchdog: false,
            over_pressure: false,
            pending: Faults::NONE,
            bad_frames: 0,
            counters: BoardCounters::default(),
            window_start: [false; 2],
            anchor_us: 0,
            anchor: [false; 2],
            plan: Plan::Off,
            record: [CoilChange::default(); MAX_RECORDED_CHANGES],
            record_len: 0,
            record_complete: true,
        }
    }

    /// The configuration of the last accepted `HELLO`, `None` before one.
    pub fn config(&self) -> Option<BoardConfig> {
        self.config
    }

    /// The period at which the caller must call [`BoardCore::on_tick`]: the configured one,
    /// 5000 µs while unconfigured.
    pub fn period_us(&self) -> u32 {
        u32::from(self.config.map_or(UNCONFIGURED_PERIOD_US, |c| c.period_us))
    }

    /// The current tick: since power-up while unconfigured, since the last accepted `HELLO`
    /// after it; `None` before the first tick and between an accepted `HELLO` and its tick 0.
    pub fn tick(&self) -> Option<u32> {
        self.tick
    }

    /// The schedule in force for the current window, if one was accepted for it.
    pub fn current_schedule(&self) -> Option<&Schedule> {
        self.current.as_ref()
    }

    /// The schedule kept for the next window, if one was accepted for it.
    pub fn next_schedule(&self) -> Option<&Schedule> {
        self.next.as_ref()
    }

    /// Whether a `STOP` is in force.
    pub fn is_stopped(&self) -> bool {
        self.stopped
    }

    /// Window of the last accepted schedule.
    pub fn last_window(&self) -> Option<u32> {
        self.last_window
    }

    /// Frames rejected so far, as `STATUS` reports them (wraps).
    pub fn bad_frames(&self) -> u16 {
        self.bad_frames
    }

    /// Diagnostic counters.
    pub fn counters(&self) -> &BoardCounters {
        &self.counters
    }

    /// Both coils' states at `offset_us` into the current window, as applied so far and as
    /// planned after the last frame. Offsets past the period give the state at its end.
    pub fn coils_at(&self, offset_us: u32) -> [bool; 2] {
        if offset_us >= self.anchor_us {
            let mut state = self.anchor;
            if let (Plan::Follow, Some(s)) = (self.plan, &self.current) {
                for valve in [CHARGING, EXHAUST] {
                    for edge in s.edges[valve].as_slice() {
                        let at = u32::from(edge.offset_us);
                        if at > self.anchor_us && at <= offset_us {
                            state[valve] = edge.on;
                        }
                    }
                }
            }
            state
        } else {
            self.recorded_at(offset_us)
        }
    }

    /// The current window's coils: start state and every change, as applied and planned.
    pub fn edges_in_window(&self) -> AppliedCoils<'_> {
        AppliedCoils {
            start: self.window_start,
            changes: &self.record[..self.record_len],
            complete: self.record_complete,
        }
    }

    /// A frame the receiver rejected: counted in `bad_frames`, `RX_ERROR` in the next status.
    /// A well-framed but malformed `SCHEDULE` is judged on its window first, like one with an
    /// edge beyond the period, so a late one also reports `LATE`.
    pub fn on_rejected(&mut self, reason: &RejectReason) {
        if let RejectReason::Field {
            window: Some(window),
            ..
        } = reason
        {
            let slot = self.classify(*window);
            return self.refuse(slot);
        }
        self.counters.frames_rejected += 1;
        self.reject();
    }

    /// A valid frame from the host, received `at_us` into the current tick (clamped to the
    /// period, and to no earlier than a previous frame's receipt in the same tick). Returns the
    /// board's answer, if any (only a `HELLO` has one).
    ///
    /// An accepted `HELLO` starts tick 0 at its receipt, as the firmware restarts its timer:
    /// the caller calls [`BoardCore::on_tick`] at once (its `STATUS` is tick 0's) and then every
    /// [`BoardCore::period_us`] from there.
    pub fn on_frame(&mut self, message: &HostMessage, at_us: u32) -> Option<BoardMessage> {
        match message {
            HostMessage::Hello(hello) => Some(BoardMessage::HelloAck(self.on_hello(hello, at_us))),
            HostMessage::Schedule(schedule) => {
                self.on_schedule(schedule, at_us);
                None
            }
            HostMessage::Stop => {
                self.counters.stops += 1;
                self.stopped = true;
                self.replan(at_us, Plan::Off, None);
                self.current = None;
                self.next = None;
                None
            }
        }
    }

    /// The tick's `STATUS`, right after its ADC conversions: the tick advances, the next
    /// window's schedule becomes current, the watchdog and the over-pressure rule are applied,
    /// and the window's coils start. `LATE` and `RX_ERROR` report what happened since the last
    /// status and are cleared.
    pub fn on_tick(
        &mut self,
        chamber_counts: u16,
        supply_counts: u16,
        board_time_us: u32,
    ) -> Status {
        let mut faults = self.pending;
        self.pending = Faults::NONE;
        faults = faults.with(Faults::STOPPED, self.stopped);
        let t = self.tick.map_or(0, |t| t.wrapping_add(1));
        self.tick = Some(t);
        let Some(config) = self.config else {
            self.start_window([false; 2], Plan::Off);
            return Status {
                tick: t,
                board_time_us,
                chamber_counts,
                supply_counts,
                coils: [false; 2],
                faults: faults | Faults::UNCONFIGURED,
                last_window: None,
                bad_frames: self.bad_frames,
            };
        };
        let end = self.coils_at(u32::MAX);
        self.current = self.next.take().filter(|s| s.window == t);
        if self.current.is_some() {
            self.fed_window = Some(t);
        }
        // Fed when a schedule was accepted for one of the windows t - watchdog_periods + 1 ..= t.
        self.watchdog = self
            .fed_window
            .is_none_or(|w| t.wrapping_sub(w) >= u32::from(config.watchdog_periods));
        self.over_pressure = chamber_counts > config.pressure_limit_counts;
        if self.stopped || self.watchdog || self.over_pressure {
            self.start_window([false; 2], Plan::Off);
        } else if let Some(s) = &self.current {
            let start = s.coils_at(0);
            self.start_window(start, Plan::Follow);
        } else {
            self.start_window(end, Plan::Hold);
        }
        faults = faults
            .with(Faults::WATCHDOG, self.watchdog)
            .with(Faults::OVER_PRESSURE, self.over_pressure);
        Status {
            tick: t,
            board_time_us,
            chamber_counts,
            supply_counts,
            coils: self.window_start,
            faults,
            last_window: self.last_window,
            bad_frames: self.bad_frames,
        }
    }

    fn on_hello(&mut self, hello: &Hello, at_us: u32) -> HelloAck {
        let accepted = hello.check().is_ok();
        if accepted {
            self.counters.hellos_accepted += 1;
            // Close the coils within the old window's timeline, then restart the clock.
            self.replan(at_us, Plan::Off, None);
            self.config = Some(BoardConfig::from_hello(hello));
            self.stopped = false;
            self.tick = None;
            self.current = None;
            self.next = None;
            self.last_window = None;
            self.fed_window = None;
            self.watchdog = false;
            self.over_pressure = false;
        }
        let in_force = self.config.unwrap_or(BoardConfig::POWER_UP);
        HelloAck {
            accepted,
            protocol: PROTOCOL_VERSION,
            firmware_major: self.firmware.major,
            firmware_minor: self.firmware.minor,
            adc_bits: self.firmware.adc_bits,
            watchdog_periods: in_force.watchdog_periods,
            period_us: in_force.period_us,
            pressure_limit_counts: in_force.pressure_limit_counts,
        }
    }

    /// Where a schedule for `window` stands, checked in the firmware's order: refused
    /// (unconfigured or stopped), late, too far ahead, else for the current or next window.
    /// Windows compare modulo 2^32, a difference in the upper half being the past, so the
    /// rule holds across the tick's wrap (after 49 days at 1 kHz).
    fn classify(&self, window: u32) -> Slot {
        if self.config.is_none() || self.stopped {
            return Slot::Refused;
        }
        // Before tick 0 (between an accepted HELLO and its first tick) the tick is "-1".
        let ahead = match self.tick {
            Some(t) => window.wrapping_sub(t),
            None => window.wrapping_add(1),
        };
        match ahead {
            0 if self.tick.is_some() => Slot::Current,
            1 => Slot::Next,
            a if a >= 0x8000_0000 => Slot::Late,
            _ => Slot::Far,
        }
    }

    /// Counts a schedule that is not accepted, by why.
    fn refuse(&mut self, slot: Slot) {
        match slot {
            Slot::Refused => self.counters.schedules_refused += 1,
            Slot::Late => {
                self.counters.schedules_late += 1;
                self.pending.insert(Faults::LATE);
            }
            Slot::Far => self.counters.schedules_far += 1,
            Slot::Current | Slot::Next => self.counters.schedules_invalid += 1,
        }
        self.reject();
    }

    fn on_schedule(&mut self, schedule: &Schedule, at_us: u32) {
        let slot = self.classify(schedule.window);
        if !matches!(slot, Slot::Current | Slot::Next) {
            return self.refuse(slot);
        }
        if u32::from(schedule.max_offset_us()) >= self.period_us() {
            return self.refuse(slot);
        }
        self.counters.schedules_accepted += 1;
        self.last_window = Some(schedule.window);
        if slot == Slot::Next {
            self.next = Some(*schedule);
            return;
        }
        self.fed_window = Some(schedule.window);
        self.watchdog = false;
        if self.over_pressure {
            self.current = Some(*schedule);
        } else {
            self.replan(at_us, Plan::Follow, Some(*schedule));
        }
    }

    fn reject(&mut self) {
        self.bad_frames = self.bad_frames.wrapping_add(1);
        self.pending.insert(Faults::RX_ERROR);
    }

    /// The record's state at `offset_us`: the start, then every recorded change up to it.
    fn recorded_at(&self, offset_us: u32) -> [bool; 2] {
        let mut state = self.window_start;
        for c in self.record[..self.record_len]
            .iter()
            .take_while(|c| c.offset_us <= offset_us)
        {
            state[c.valve] = c.on;
        }
        state
    }

    fn record(&mut self, change: CoilChange) {
        if let Some(slot) = self.record.get_mut(self.record_len) {
            *slot = change;
            self.record_len += 1;
        } else {
            self.record_complete = false;
        }
    }

    fn start_window(&mut self, start: [bool; 2], plan: Plan) {
        self.window_start = start;
        self.record_len = 0;
        self.record_complete = true;
        self.anchor_us = 0;
        self.anchor = start;
        self.plan = plan;
        self.record_planned_edges();
    }

    /// From `at_us` on the coils follow `plan` (and `schedule` becomes the current one): the
    /// planned changes from then on are replaced.
    fn replan(&mut self, at_us: u32, plan: Plan, schedule: Option<Schedule>) {
        let at = at_us.max(self.anchor_us).min(self.period_us());
        // The state just before `at`, which the change at `at` (if any) is from.
        let before = if at > self.anchor_us {
            self.coils_at(at - 1)
        } else if at == 0 {
            self.window_start
        } else {
            self.recorded_at(at - 1)
        };
        if schedule.is_some() {
            self.current = schedule;
        }
        let state = match (plan, &self.current) {
            (Plan::Follow, Some(s)) => s.coils_at(at),
            (Plan::Off, _) => [false; 2],
            _ => self.coils_at(at),
        };
        let kept = self.record[..self.record_len]
            .iter()
            .take_while(|c| c.offset_us < at)
            .count();
        self.record_len = kept;
        for valve in [CHARGING, EXHAUST] {
            if state[valve] != before[valve] {
                self.record(CoilChange {
                    offset_us: at,
                    valve,
                    on: state[valve],
                });
            }
        }
        self.anchor_us = at;
        self.anchor = state;
        self.plan = plan;
        self.record_planned_edges();
    }

    /// Records the current schedule's edges after the anchor, both valves in time order.
    fn record_planned_edges(&mut self) {
        let (Plan::Follow, Some(s)) = (self.plan, self.current) else {
            return;
        };
        let mut planned = [CoilChange::default(); 2 * MAX_EDGES];
        let mut n = 0;
        for valve in [CHARGING, EXHAUST] {
            for edge in s.edges[valve].as_slice() {
                if u32::from(edge.offset_us) > self.anchor_us {
                    planned[n] = CoilChange {
                        offset_us: u32::from(edge.offset_us),
                        valve,
                        on: edge.on,
                    };
                    n += 1;
                }
            }
        }
        // Stable: a valve's edges at one offset keep their order.
        planned[..n].sort_by_key(|c| c.offset_us);
        let mut state = self.anchor;
        for i in 0..n {
            let change = planned[i];
            // Of one valve's edges at one offset only the last leaves a state.
            let superseded = planned[..n]
                .get(i + 1)
                .is_some_and(|c| c.offset_us == change.offset_us && c.valve == change.valve);
            if !superseded && state[change.valve] != change.on {
                state[change.valve] = change.on;
                self.record(change);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Edge, Edges, Encode};
    use proptest::prelude::*;

    fn schedule(
        window: u32,
        initial: [bool; 2],
        e0: &[(u16, bool)],
        e1: &[(u16, bool)],
    ) -> HostMessage {
        let edges = |e: &[(u16, bool)]| {
            let v: Vec<Edge> = e
                .iter()
                .map(|&(offset_us, on)| Edge { offset_us, on })
                .collect();
            Edges::new(&v).unwrap()
        };
        HostMessage::Schedule(Schedule {
            window,
            initial,
            edges: [edges(e0), edges(e1)],
        })
    }

    fn hello(watchdog_periods: u8, period_us: u16, limit: u16) -> HostMessage {
        HostMessage::Hello(Hello::new(watchdog_periods, period_us, limit))
    }

    /// A board configured with `watchdog_periods` at 5000 µs, at tick 0.
    fn configured(watchdog_periods: u8, limit: u16) -> BoardCore {
        let mut b = BoardCore::new(FirmwareInfo::REFERENCE);
        b.on_tick(0, 0, 0);
        let ack = b.on_frame(&hello(watchdog_periods, 5000, limit), 1234);
        assert!(matches!(
            ack,
            Some(BoardMessage::HelloAck(HelloAck { accepted: true, .. }))
        ));
        assert_eq!(b.tick(), None);
        b.on_tick(0, 0, 0);
        b
    }

    fn tick(b: &mut BoardCore) -> Status {
        b.on_tick(500, 900, 0)
    }

    #[test]
    fn unconfigured_board_sends_status_with_unconfigured_and_refuses_schedules() {
        let mut b = BoardCore::new(FirmwareInfo::REFERENCE);
        assert_eq!(b.period_us(), 5000);
        let s = b.on_tick(12, 34, 1234);
        assert_eq!(
            (s.tick, s.coils, s.faults, s.last_window),
            (0, [false; 2], Faults::UNCONFIGURED, None)
        );
        assert_eq!(
            (s.chamber_counts, s.supply_counts, s.board_time_us),
            (12, 34, 1234)
        );
        assert_eq!(b.on_frame(&schedule(0, [true, true], &[], &[]), 0), None);
        let s = b.on_tick(0, 0, 0);
        assert_eq!(s.faults, Faults::UNCONFIGURED | Faults::RX_ERROR);
        assert_eq!((s.bad_frames, s.coils), (1, [false; 2]));
        assert_eq!(
            b.on_tick(0, 0, 0).faults,
            Faults::UNCONFIGURED,
            "RX_ERROR reports one status"
        );
    }

    #[test]
    fn acks_encode_to_the_vectors() {
        let vector = |name: &str| {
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
                .collect::<Vec<u8>>()
        };
        let mut b = BoardCore::new(FirmwareInfo::REFERENCE);
        let refused = b.on_frame(&hello(0, 5000, 900), 0).unwrap();
        assert_eq!(
            refused.encode(7).as_bytes(),
            &vector("hello_ack_refused")[..]
        );
        let accepted = b.on_frame(&hello(2, 5000, 900), 0).unwrap();
        assert_eq!(
            accepted.encode(0).as_bytes(),
            &vector("hello_ack_accepted")[..]
        );
    }

    #[test]
    fn refused_hello_changes_nothing() {
        let bad = [
            HostMessage::Hello(Hello {
                protocol: 2,
                ..Hello::new(2, 5000, 900)
            }),
            hello(0, 5000, 900),
            hello(51, 5000, 900),
            hello(2, 999, 900),
            hello(2, 20001, 900),
        ];
        let mut b = configured(3, 900);
        b.on_frame(&schedule(1, [true, false], &[(100, false)], &[]), 10);
        tick(&mut b);
        b.on_frame(&schedule(2, [false, true], &[], &[]), 10);
        b.on_frame(&schedule(1, [true, true], &[], &[]), 20);
        let stopped = {
            let mut s = b.clone();
            s.on_frame(&HostMessage::Stop, 30);
            s
        };
        for core in [b, stopped, BoardCore::new(FirmwareInfo::REFERENCE)] {
            for h in &bad {
                let mut after = core.clone();
                let Some(BoardMessage::HelloAck(ack)) = after.on_frame(h, 40) else {
                    panic!("no ack")
                };
                assert!(!ack.accepted);
                let in_force = core.config().unwrap_or(BoardConfig::POWER_UP);
                assert_eq!(
                    (
                        ack.watchdog_periods,
                        ack.period_us,
                        ack.pressure_limit_counts
                    ),
                    (
                        in_force.watchdog_periods,
                        in_force.period_us,
                        in_force.pressure_limit_counts
                    )
                );
                assert_eq!(after, core, "{h:?}");
            }
        }
    }

    #[test]
    fn accepted_hello_closes_the_coils_and_restarts_the_tick() {
        let mut b = configured(2, 0xFFFF);
        b.on_frame(&schedule(1, [true, true], &[], &[]), 0);
        for _ in 0..5 {
            let t = b.tick().unwrap();
            b.on_frame(&schedule(t + 1, [true, true], &[], &[]), 0);
            tick(&mut b);
        }
        assert_eq!(b.coils_at(0), [true, true]);
        let Some(BoardMessage::HelloAck(ack)) = b.on_frame(&hello(4, 10000, 700), 2500) else {
            panic!()
        };
        assert!(ack.accepted);
        assert_eq!(
            (
                ack.watchdog_periods,
                ack.period_us,
                ack.pressure_limit_counts
            ),
            (4, 10000, 700)
        );
        assert_eq!(b.coils_at(2499), [true, true]);
        assert_eq!(
            b.coils_at(2500),
            [false, false],
            "closed at the HELLO's receipt"
        );
        assert_eq!(b.period_us(), 10000);
        let s = tick(&mut b);
        assert_eq!((s.tick, s.last_window, s.coils), (0, None, [false; 2]));
    }

    #[test]
    fn schedule_for_the_next_window_starts_at_the_next_tick() {
        let mut b = configured(2, 0xFFFF);
        b.on_frame(
            &schedule(
                1,
                [true, false],
                &[(1200, false)],
                &[(3000, true), (3000, true)],
            ),
            4000,
        );
        assert_eq!(b.coils_at(4999), [false, false], "kept until its window");
        let s = tick(&mut b);
        assert_eq!(
            (s.tick, s.coils, s.faults, s.last_window),
            (1, [true, false], Faults::NONE, Some(1))
        );
        assert_eq!(b.coils_at(1199), [true, false]);
        assert_eq!(b.coils_at(1200), [false, false]);
        assert_eq!(b.coils_at(3000), [false, true]);
        let applied = b.edges_in_window();
        assert_eq!(applied.start, [true, false]);
        assert_eq!(
            applied.changes,
            &[
                CoilChange {
                    offset_us: 1200,
                    valve: 0,
                    on: false
                },
                CoilChange {
                    offset_us: 3000,
                    valve: 1,
                    on: true
                }
            ]
        );
        assert!(applied.complete);
    }

    #[test]
    fn schedule_received_late_in_its_window_applies_due_edges_at_receipt() {
        let mut b = configured(2, 0xFFFF);
        b.on_frame(
            &schedule(
                0,
                [false, false],
                &[(1000, true), (3000, false)],
                &[(2000, true)],
            ),
            2000,
        );
        assert_eq!(
            b.coils_at(1999),
            [false, false],
            "before receipt: what the board had"
        );
        assert_eq!(
            b.coils_at(2000),
            [true, true],
            "edges at or before receipt act at receipt"
        );
        assert_eq!(b.coils_at(3000), [false, true]);
        // A replacement for the same window takes over from its own receipt.
        b.on_frame(&schedule(0, [false, true], &[], &[(4000, false)]), 2500);
        let c = |offset_us, valve, on| CoilChange {
            offset_us,
            valve,
            on,
        };
        assert_eq!(
            b.edges_in_window().changes,
            &[
                c(2000, 0, true),
                c(2000, 1, true),
                c(2500, 0, false),
                c(4000, 1, false)
            ]
        );
        assert_eq!(b.coils_at(2499), [true, true]);
        assert_eq!(b.coils_at(2500), [false, true]);
        // A receipt offset earlier than the last one is taken as the last one.
        b.on_frame(&schedule(0, [true, true], &[], &[]), 100);
        assert_eq!(b.coils_at(2499), [true, true]);
        assert_eq!(b.coils_at(2500), [true, true]);
        assert_eq!(b.coils_at(9999), [true, true]);
        assert_eq!(
            tick(&mut b).coils,
            [true, true],
            "the window's end state is held into the next"
        );
    }

    #[test]
    fn watchdog_closes_exactly_at_last_window_plus_watchdog_periods() {
        for w in [1u8, 2, 3, 50] {
            let mut b = BoardCore::new(FirmwareInfo::REFERENCE);
            b.on_frame(&hello(w, 5000, 0xFFFF), 0);
            b.on_frame(&schedule(0, [true, false], &[], &[]), 0);
            let mut s = tick(&mut b);
            let last = 5;
            while s.tick < last {
                b.on_frame(
                    &schedule(s.tick + 1, [true, false], &[], &[(100, true)]),
                    4000,
                );
                s = tick(&mut b);
                assert_eq!(
                    (s.faults, s.coils),
                    (Faults::NONE, [true, false]),
                    "w {w} tick {}",
                    s.tick
                );
            }
            for t in last + 1..last + u32::from(w) {
                let s = tick(&mut b);
                assert_eq!(s.tick, t);
                assert_eq!(
                    (s.faults, s.coils),
                    (Faults::NONE, [true, true]),
                    "w {w}: holds the last window's state"
                );
            }
            for t in last + u32::from(w)..last + u32::from(w) + 3 {
                let s = tick(&mut b);
                assert_eq!(s.tick, t);
                assert_eq!(
                    (s.faults, s.coils),
                    (Faults::WATCHDOG, [false, false]),
                    "w {w} tick {t}"
                );
                assert_eq!(b.coils_at(u32::MAX), [false, false]);
            }
        }
    }

    #[test]
    fn watchdog_is_set_at_tick_0_without_a_schedule_for_window_0() {
        let mut b = BoardCore::new(FirmwareInfo::REFERENCE);
        b.on_frame(&hello(2, 5000, 0xFFFF), 0);
        assert_eq!(tick(&mut b).faults, Faults::WATCHDOG);
    }

    #[test]
    fn schedule_for_the_current_window_clears_the_watchdog() {
        let mut b = configured(1, 0xFFFF);
        let s = tick(&mut b);
        assert_eq!((s.tick, s.faults), (1, Faults::WATCHDOG));
        b.on_frame(&schedule(1, [true, false], &[(4000, false)], &[]), 3000);
        assert_eq!(b.coils_at(2999), [false, false]);
        assert_eq!(b.coils_at(3000), [true, false]);
        assert_eq!(b.coils_at(4000), [false, false]);
        b.on_frame(&schedule(2, [false, true], &[], &[]), 4500);
        assert_eq!(tick(&mut b).faults, Faults::NONE);
    }

    #[test]
    fn late_far_and_malformed_schedules_are_rejected_and_do_not_feed_the_watchdog() {
        let mut b = configured(2, 0xFFFF);
        for t in 0..3 {
            b.on_frame(&schedule(t + 1, [true, false], &[], &[]), 100);
            tick(&mut b);
        }
        assert_eq!(b.tick(), Some(3));
        b.on_frame(&schedule(2, [true, true], &[], &[]), 100);
        b.on_frame(&schedule(5, [true, true], &[], &[]), 200);
        b.on_frame(&schedule(4, [true, true], &[(5000, false)], &[]), 300);
        assert_eq!(
            b.coils_at(u32::MAX),
            [true, false],
            "nothing rejected was applied"
        );
        let s = tick(&mut b);
        assert_eq!((s.tick, s.last_window, s.bad_frames), (4, Some(3), 3));
        assert_eq!(
            (s.faults, s.coils),
            (Faults::LATE | Faults::RX_ERROR, [true, false])
        );
        let s = tick(&mut b);
        assert_eq!(
            (s.tick, s.faults, s.coils),
            (5, Faults::WATCHDOG, [false, false])
        );
        let c = b.counters();
        assert_eq!(
            (
                c.schedules_late,
                c.schedules_far,
                c.schedules_invalid,
                c.schedules_accepted
            ),
            (1, 1, 1, 3)
        );
    }

    #[test]
    fn over_pressure_closes_both_coils_while_the_reading_is_above_the_limit() {
        let mut b = configured(2, 800);
        let mut ticks = Vec::new();
        for chamber in [800, 801, 1023, 800] {
            let t = b.tick().unwrap();
            b.on_frame(&schedule(t + 1, [true, true], &[], &[]), 100);
            let s = b.on_tick(chamber, 0, 0);
            ticks.push((s.faults, s.coils));
            // A schedule for the current window is accepted but not applied over the limit.
            b.on_frame(&schedule(s.tick, [true, true], &[], &[]), 200);
            assert_eq!(
                b.coils_at(u32::MAX),
                if chamber > 800 { [false; 2] } else { [true; 2] }
            );
        }
        let over = (Faults::OVER_PRESSURE, [false, false]);
        assert_eq!(
            ticks,
            vec![
                (Faults::NONE, [true, true]),
                over,
                over,
                (Faults::NONE, [true, true])
            ]
        );
        let mut off = configured(2, 0xFFFF);
        off.on_frame(&schedule(1, [true, true], &[], &[]), 100);
        assert_eq!(
            off.on_tick(0xFFFF, 0, 0).faults,
            Faults::NONE,
            "0xFFFF: no limit"
        );
    }

    #[test]
    fn stop_is_latched_until_the_next_accepted_hello() {
        let mut b = configured(2, 0xFFFF);
        b.on_frame(&schedule(1, [true, true], &[], &[]), 100);
        tick(&mut b);
        b.on_frame(&schedule(2, [true, true], &[], &[]), 100);
        b.on_frame(&HostMessage::Stop, 1000);
        assert_eq!(b.coils_at(999), [true, true]);
        assert_eq!(b.coils_at(1000), [false, false]);
        b.on_frame(&schedule(1, [true, true], &[], &[]), 2000);
        assert_eq!(
            b.coils_at(u32::MAX),
            [false, false],
            "refused while stopped"
        );
        let s = tick(&mut b);
        assert_eq!(
            (s.faults, s.coils, s.bad_frames),
            (Faults::STOPPED | Faults::RX_ERROR, [false; 2], 1)
        );
        b.on_frame(&hello(0, 5000, 0xFFFF), 0);
        assert!(
            tick(&mut b).faults.contains(Faults::STOPPED),
            "a refused HELLO keeps the stop"
        );
        b.on_frame(&hello(2, 5000, 0xFFFF), 0);
        b.on_frame(&schedule(0, [false, true], &[], &[]), 0);
        let s = tick(&mut b);
        assert_eq!(
            (s.tick, s.faults, s.coils),
            (0, Faults::NONE, [false, true])
        );
    }

    #[test]
    fn a_late_malformed_schedule_reports_late_like_the_firmware() {
        let mut b = configured(2, 0xFFFF);
        tick(&mut b);
        tick(&mut b);
        let malformed = |window| RejectReason::Field {
            seq: 0,
            error: crate::protocol::FieldError::InitialBits(4),
            window: Some(window),
        };
        b.on_rejected(&malformed(0));
        assert_eq!(
            tick(&mut b).faults,
            Faults::LATE | Faults::RX_ERROR | Faults::WATCHDOG
        );
        b.on_rejected(&malformed(4));
        let s = tick(&mut b);
        assert_eq!(
            (s.faults, s.bad_frames),
            (Faults::RX_ERROR | Faults::WATCHDOG, 2)
        );
        let c = b.counters();
        assert_eq!(
            (c.schedules_late, c.schedules_invalid, c.frames_rejected),
            (1, 1, 0)
        );
    }

    #[test]
    fn windows_compare_across_the_wrap_of_the_tick() {
        let mut b = configured(2, 0xFFFF);
        b.tick = Some(u32::MAX - 1);
        b.on_frame(&schedule(u32::MAX, [true, false], &[], &[]), 0);
        let s = tick(&mut b);
        assert_eq!(
            (s.tick, s.faults, s.coils),
            (u32::MAX, Faults::NONE, [true, false])
        );
        b.on_frame(&schedule(0, [false, true], &[], &[]), 0);
        b.on_frame(&schedule(u32::MAX - 1, [true, true], &[], &[]), 0);
        let s = tick(&mut b);
        assert_eq!(
            (s.tick, s.faults, s.coils),
            (0, Faults::LATE | Faults::RX_ERROR, [false, true])
        );
        b.on_frame(&schedule(2, [true, true], &[], &[]), 0);
        assert_eq!(b.counters().schedules_far, 1);
    }

    #[test]
    fn unconfigured_ticks_count_from_power_up() {
        let mut b = BoardCore::new(FirmwareInfo::REFERENCE);
        let ticks: Vec<u32> = (0..3).map(|_| tick(&mut b).tick).collect();
        assert_eq!(ticks, [0, 1, 2]);
        b.on_frame(&hello(2, 5000, 0xFFFF), 0);
        assert_eq!(tick(&mut b).tick, 0, "an accepted HELLO restarts the count");
    }

    #[test]
    fn after_an_over_pressure_window_a_window_without_schedule_holds_the_coils_closed() {
        // The window's state held into a window without a schedule is the state the coils
        // had, closed by the limit, not the state the schedule commanded (valves closed).
        let mut b = configured(2, 800);
        b.on_frame(&schedule(1, [true, true], &[], &[]), 100);
        let s = b.on_tick(900, 0, 0);
        assert_eq!((s.faults, s.coils), (Faults::OVER_PRESSURE, [false; 2]));
        let s = b.on_tick(100, 0, 0);
        assert_eq!((s.tick, s.faults, s.coils), (2, Faults::NONE, [false; 2]));
    }

    #[test]
    fn the_record_says_when_it_is_incomplete_and_the_coils_stay_exact() {
        let mut b = configured(2, 0xFFFF);
        // 40 replacements in one window, each switching both coils: 80 changes.
        for k in 0..40u32 {
            let on = k % 2 == 0;
            b.on_frame(&schedule(0, [on, on], &[], &[(4900, !on)]), 100 + 100 * k);
        }
        let applied = b.edges_in_window();
        assert!(!applied.complete);
        assert_eq!(applied.changes.len(), MAX_RECORDED_CHANGES);
        // The last replacement (k = 39, at 4000: both off, the exhaust on at 4900) is exact from
        // its receipt on, the window's end included.
        assert_eq!(b.coils_at(4000), [false, false]);
        assert_eq!(b.coils_at(4899), [false, false]);
        assert_eq!(b.coils_at(4900), [false, true]);
        assert_eq!(tick(&mut b).coils, [false, true]);
        assert!(
            b.edges_in_window().complete,
            "a new window starts a new record"
        );
    }

    #[test]
    fn bad_frames_set_rx_error_once_and_count_with_wrap() {
        let mut b = configured(2, 0xFFFF);
        for _ in 0..65537 {
            b.on_rejected(&RejectReason::Crc {
                computed: 0,
                received: 1,
            });
        }
        let s = tick(&mut b);
        assert_eq!(
            (s.bad_frames, s.faults.contains(Faults::RX_ERROR)),
            (1, true)
        );
        assert!(!tick(&mut b).faults.contains(Faults::RX_ERROR));
    }

    #[derive(Clone, Debug)]
    enum Event {
        Tick(u16),
        Frame(HostMessage, u32),
        Bad,
    }

    fn any_event() -> impl Strategy<Value = Event> {
        let edges =
            proptest::collection::vec((0u16..6000, any::<bool>()), 0..=4).prop_map(|mut v| {
                v.sort_by_key(|e| e.0);
                v
            });
        prop_oneof![
            3 => (0u16..1100).prop_map(Event::Tick),
            4 => (0u32..12, any::<[bool; 2]>(), edges.clone(), edges, 0u32..6000)
                .prop_map(|(w, initial, e0, e1, at)| Event::Frame(schedule(w, initial, &e0, &e1), at)),
            1 => (0u8..4, prop_oneof![Just(5000u16), Just(999)], 900u16..1100, 0u32..6000)
                .prop_map(|(w, p, l, at)| Event::Frame(hello(w, p, l), at)),
            1 => (0u32..6000).prop_map(|at| Event::Frame(HostMessage::Stop, at)),
            1 => Just(Event::Bad),
        ]
    }

    proptest! {
        #[test]
        fn coils_are_off_under_every_closing_fault_and_the_record_matches(events in proptest::collection::vec(any_event(), 0..200)) {
            let mut b = BoardCore::new(FirmwareInfo::REFERENCE);
            // Windows in the events are relative to the tick, so schedules are mostly on time.
            for event in events {
                match event {
                    Event::Tick(chamber) => {
                        let s = b.on_tick(chamber, 0, 0);
                        let closing = Faults::WATCHDOG | Faults::OVER_PRESSURE | Faults::STOPPED | Faults::UNCONFIGURED;
                        if s.faults.bits() & closing.bits() != 0 {
                            prop_assert_eq!(s.coils, [false, false], "{}", s.faults);
                        }
                        prop_assert_eq!(s.coils, b.edges_in_window().start);
                    }
                    Event::Frame(HostMessage::Schedule(mut s), at) => {
                        s.window = (b.tick().map_or(0, |t| t + 1) + s.window).saturating_sub(6);
                        b.on_frame(&HostMessage::Schedule(s), at);
                    }
                    Event::Frame(m, at) => { b.on_frame(&m, at); }
                    Event::Bad => b.on_rejected(&RejectReason::Length(49)),
                }
                let applied = b.edges_in_window();
                prop_assert!(applied.changes.windows(2).all(|c| c[0].offset_us <= c[1].offset_us));
                if applied.complete {
                    for offset_us in [0, 1, 999, 2500, 4999, 5000, 20000] {
                        let mut state = applied.start;
                        for c in applied.changes.iter().take_while(|c| c.offset_us <= offset_us) {
                            state[c.valve] = c.on;
                        }
                        prop_assert_eq!(state, b.coils_at(offset_us), "at {}", offset_us);
                    }
                }
                let mut state = applied.start;
                for c in applied.changes {
                    prop_assert_ne!(state[c.valve], c.on, "a change changes");
                    state[c.valve] = c.on;
                    if applied.complete {
                        let at = b.coils_at(c.offset_us);
                        prop_assert_eq!(at[c.valve], c.on);
                    }
                }
                prop_assert_eq!(state, b.coils_at(u32::MAX));
            }
        }
    }
}
