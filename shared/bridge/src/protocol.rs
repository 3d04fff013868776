//! Bridge protocol v1, byte for byte as `docs/hardware.md` writes it: the constants, the CRC,
//! the typed messages, their encoding into a fixed buffer and a streaming receiver.
//!
//! Everything here is pure and allocation-free: the board core, the host link and the
//! hardware-in-the-loop emulator all frame and parse through this one module, so the host
//! side and the Rust mirror of the firmware cannot drift apart on the wire. The receiver
//! never panics and never acts on a rejected frame; a frame it rejects for its framing is
//! re-scanned from its second byte, because a real frame may begin inside a corrupt one.

use std::fmt;
use std::marker::PhantomData;

/// First sync byte of every frame.
pub const SYNC0: u8 = 0xA5;
/// Second sync byte of every frame.
pub const SYNC1: u8 = 0x5A;
/// Sync (2), `LEN`, `TYPE`, `SEQ` (2).
pub const HEADER_LEN: usize = 6;
/// The CRC trailer.
pub const CRC_LEN: usize = 2;
/// Largest `LEN` a receiver accepts.
pub const MAX_PAYLOAD_LEN: usize = 48;
/// Largest frame on the wire: header, 48 bytes of payload, CRC.
pub const MAX_FRAME_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;
/// The protocol version this crate speaks (`HELLO` and `HELLO_ACK` carry it).
pub const PROTOCOL_VERSION: u8 = 1;

/// Host → board: configure and (re)start the board's clock.
pub const TYPE_HELLO: u8 = 0x01;
/// Host → board: one control window's coil edges.
pub const TYPE_SCHEDULE: u8 = 0x02;
/// Host → board: emergency stop.
pub const TYPE_STOP: u8 = 0x03;
/// Board → host: the answer to a `HELLO`.
pub const TYPE_HELLO_ACK: u8 = 0x81;
/// Board → host: one sample and the board's state, once per tick.
pub const TYPE_STATUS: u8 = 0x82;

/// Payload length of `HELLO`.
pub const HELLO_LEN: usize = 6;
/// Payload length of `SCHEDULE`.
pub const SCHEDULE_LEN: usize = 31;
/// Payload length of `STOP`.
pub const STOP_LEN: usize = 0;
/// Payload length of `HELLO_ACK`.
pub const HELLO_ACK_LEN: usize = 10;
/// Payload length of `STATUS`.
pub const STATUS_LEN: usize = 20;

/// Edge slots per valve in a `SCHEDULE`.
pub const MAX_EDGES: usize = 4;
/// Index of the charging valve in every `[bool; 2]` and `[Edges; 2]` (bit 0 on the wire).
pub const CHARGING: usize = 0;
/// Index of the exhaust valve (bit 1 on the wire).
pub const EXHAUST: usize = 1;

/// Accepted range of `HELLO.watchdog_periods`.
pub const WATCHDOG_PERIODS_RANGE: std::ops::RangeInclusive<u8> = 1..=50;
/// Accepted range of `HELLO.period_us`.
pub const PERIOD_US_RANGE: std::ops::RangeInclusive<u16> = 1000..=20000;
/// `pressure_limit_counts` that switches the over-pressure rule off.
pub const PRESSURE_LIMIT_OFF: u16 = 0xFFFF;
/// `STATUS.last_window` before any accepted schedule.
pub const LAST_WINDOW_NONE: u32 = 0xFFFF_FFFF;
/// `STATUS` period of a board no `HELLO` has configured yet.
pub const UNCONFIGURED_PERIOD_US: u16 = 5000;

// ---------------------------------------------------------------------------------------------
// CRC-16/CCITT-FALSE

const CRC_TABLE: [u16; 256] = crc_table();

const fn crc_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

/// CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF, not reflected, no final xor).
pub fn crc16(bytes: &[u8]) -> u16 {
    bytes.iter().fold(0xFFFF, |crc: u16, &b| {
        (crc << 8) ^ CRC_TABLE[usize::from((crc >> 8) as u8 ^ b)]
    })
}

// ---------------------------------------------------------------------------------------------
// Faults

/// The `STATUS.faults` bits: a set of the six named conditions.
///
/// A newtype over the wire byte rather than six booleans so a status round-trips exactly and a
/// test can compare whole sets; bits the protocol does not define are refused at decoding.
#[derive(Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct Faults(u8);

impl Faults {
    /// Both valves closed for lack of schedules.
    pub const WATCHDOG: Faults = Faults(1 << 0);
    /// Both valves closed: the chamber reading is above the limit.
    pub const OVER_PRESSURE: Faults = Faults(1 << 1);
    /// A `STOP` is in force.
    pub const STOPPED: Faults = Faults(1 << 2);
    /// No `HELLO` accepted since power-up: valves closed.
    pub const UNCONFIGURED: Faults = Faults(1 << 3);
    /// A schedule was rejected as late since the last status.
    pub const LATE: Faults = Faults(1 << 4);
    /// A frame was rejected since the last status.
    pub const RX_ERROR: Faults = Faults(1 << 5);
    /// No fault.
    pub const NONE: Faults = Faults(0);
    /// Every bit protocol v1 defines.
    pub const ALL: Faults = Faults(0x3F);

    const NAMES: [(Faults, &'static str); 6] = [
        (Faults::WATCHDOG, "WATCHDOG"),
        (Faults::OVER_PRESSURE, "OVER_PRESSURE"),
        (Faults::STOPPED, "STOPPED"),
        (Faults::UNCONFIGURED, "UNCONFIGURED"),
        (Faults::LATE, "LATE"),
        (Faults::RX_ERROR, "RX_ERROR"),
    ];

    /// The set from its wire byte; `None` when a bit protocol v1 does not define is set.
    pub const fn from_bits(bits: u8) -> Option<Faults> {
        if bits & !Faults::ALL.0 == 0 {
            Some(Faults(bits))
        } else {
            None
        }
    }

    /// The wire byte.
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// Whether every fault of `other` is in `self`.
    pub const fn contains(self, other: Faults) -> bool {
        self.0 & other.0 == other.0
    }

    /// Whether no fault is set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Adds the faults of `other`.
    pub fn insert(&mut self, other: Faults) {
        self.0 |= other.0;
    }

    /// Removes the faults of `other`.
    pub fn remove(&mut self, other: Faults) {
        self.0 &= !other.0;
    }

    /// `self` with `other`'s faults added or removed.
    pub const fn with(self, other: Faults, set: bool) -> Faults {
        if set {
            Faults(self.0 | other.0)
        } else {
            Faults(self.0 & !other.0)
        }
    }
}

impl std::ops::BitOr for Faults {
    type Output = Faults;
    fn bitor(self, rhs: Faults) -> Faults {
        Faults(self.0 | rhs.0)
    }
}

impl std::ops::BitOrAssign for Faults {
    fn bitor_assign(&mut self, rhs: Faults) {
        self.0 |= rhs.0;
    }
}

/// The set names joined by `|`, in bit order, or `none`.
impl fmt::Display for Faults {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return f.write_str("none");
        }
        let mut first = true;
        for (fault, name) in Faults::NAMES {
            if self.contains(fault) {
                if !first {
                    f.write_str("|")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        Ok(())
    }
}

impl fmt::Debug for Faults {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Faults({self})")
    }
}

// ---------------------------------------------------------------------------------------------
// Messages

/// `HELLO`: the host's configuration. Decoding keeps any field value, because the board must
/// answer an out-of-range `HELLO` with a refusal rather than drop it; [`Hello::check`] says
/// whether a board accepts it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Hello {
    /// Protocol version the host speaks.
    pub protocol: u8,
    /// Periods without a valid schedule after which both valves close.
    pub watchdog_periods: u8,
    /// The control period.
    pub period_us: u16,
    /// Chamber ADC count above which both valves close ([`PRESSURE_LIMIT_OFF`]: off).
    pub pressure_limit_counts: u16,
}

/// Why a board refuses a `HELLO`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum HelloError {
    /// Another protocol version.
    #[error("protocol version {0}, the board speaks {PROTOCOL_VERSION}")]
    Protocol(u8),
    /// `watchdog_periods` outside 1..=50.
    #[error("watchdog_periods {0} outside 1..=50")]
    WatchdogPeriods(u8),
    /// `period_us` outside 1000..=20000.
    #[error("period_us {0} outside 1000..=20000")]
    PeriodUs(u16),
}

impl Hello {
    /// A `HELLO` in this crate's protocol version.
    pub const fn new(watchdog_periods: u8, period_us: u16, pressure_limit_counts: u16) -> Hello {
        Hello {
            protocol: PROTOCOL_VERSION,
            watchdog_periods,
            period_us,
            pressure_limit_counts,
        }
    }

    /// The board's acceptance test: the version it speaks and every field in its range.
    pub fn check(&self) -> Result<(), HelloError> {
        if self.protocol != PROTOCOL_VERSION {
            Err(HelloError::Protocol(self.protocol))
        } else if !WATCHDOG_PERIODS_RANGE.contains(&self.watchdog_periods) {
            Err(HelloError::WatchdogPeriods(self.watchdog_periods))
        } else if !PERIOD_US_RANGE.contains(&self.period_us) {
            Err(HelloError::PeriodUs(self.period_us))
        } else {
            Ok(())
        }
    }
}

/// `HELLO_ACK`: whether the board applied the `HELLO`, who it is, and the configuration in
/// force afterwards (the old one when it refused).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HelloAck {
    /// Whether the `HELLO` was applied.
    pub accepted: bool,
    /// Protocol version the board speaks.
    pub protocol: u8,
    /// Firmware major version.
    pub firmware_major: u8,
    /// Firmware minor version.
    pub firmware_minor: u8,
    /// Resolution of the pressure readings.
    pub adc_bits: u8,
    /// `watchdog_periods` in force.
    pub watchdog_periods: u8,
    /// `period_us` in force.
    pub period_us: u16,
    /// `pressure_limit_counts` in force.
    pub pressure_limit_counts: u16,
}

/// One coil edge: the coil switches to `on` at `offset_us` from the window's start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Edge {
    /// From the window's start; the board checks it is below its `period_us`.
    pub offset_us: u16,
    /// The coil state from this edge on.
    pub on: bool,
}

/// Why a list of edges cannot be a valve's part of a `SCHEDULE`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EdgesError {
    /// More than [`MAX_EDGES`].
    #[error("{0} edges, at most 4")]
    TooMany(usize),
    /// An edge before its predecessor.
    #[error("edge {slot} is earlier than edge {}", slot - 1)]
    Unordered {
        /// Index of the edge that goes back in time.
        slot: usize,
    },
}

/// One valve's edges in a window: at most four, in non-decreasing `offset_us`.
///
/// The fields are private so every value holds the protocol's rules; unused slots stay zero,
/// which is what the wire requires of them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Edges {
    len: u8,
    slots: [Edge; MAX_EDGES],
}

impl Edges {
    /// No edge: the valve keeps its `initial` state for the whole window.
    pub const NONE: Edges = Edges {
        len: 0,
        slots: [Edge {
            offset_us: 0,
            on: false,
        }; MAX_EDGES],
    };

    /// The edges, checked: at most four, in non-decreasing order.
    pub fn new(edges: &[Edge]) -> Result<Edges, EdgesError> {
        if edges.len() > MAX_EDGES {
            return Err(EdgesError::TooMany(edges.len()));
        }
        if let Some(slot) = (1..edges.len()).find(|&i| edges[i].offset_us < edges[i - 1].offset_us)
        {
            return Err(EdgesError::Unordered { slot });
        }
        let mut slots = [Edge::default(); MAX_EDGES];
        slots[..edges.len()].copy_from_slice(edges);
        Ok(Edges {
            len: edges.len() as u8,
            slots,
        })
    }

    /// The edges in time order.
    pub fn as_slice(&self) -> &[Edge] {
        &self.slots[..usize::from(self.len)]
    }

    /// Number of edges.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether there is no edge.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The coil state at `offset_us` for a window entered in `initial`: every edge at or
    /// before `offset_us` applied in order.
    pub fn state_at(&self, initial: bool, offset_us: u32) -> bool {
        self.as_slice()
            .iter()
            .take_while(|e| u32::from(e.offset_us) <= offset_us)
            .last()
            .map_or(initial, |e| e.on)
    }
}

/// `SCHEDULE`: each valve's coil state entering one control window and its edges within it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    /// The board tick at which the window starts.
    pub window: u32,
    /// Coil states entering the window, by [`CHARGING`] and [`EXHAUST`].
    pub initial: [bool; 2],
    /// Each valve's edges, by [`CHARGING`] and [`EXHAUST`].
    pub edges: [Edges; 2],
}

impl Schedule {
    /// Both coils' states at `offset_us` into the window.
    pub fn coils_at(&self, offset_us: u32) -> [bool; 2] {
        [
            self.edges[CHARGING].state_at(self.initial[CHARGING], offset_us),
            self.edges[EXHAUST].state_at(self.initial[EXHAUST], offset_us),
        ]
    }

    /// The latest edge offset of either valve (0 without edges): the board accepts the
    /// schedule only if it is below its `period_us`.
    pub fn max_offset_us(&self) -> u16 {
        self.edges
            .iter()
            .flat_map(|e| e.as_slice())
            .map(|e| e.offset_us)
            .max()
            .unwrap_or(0)
    }
}

/// `STATUS`: one sample of the pressure sensors and the board's state at one tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Status {
    /// Periods since the last accepted `HELLO` (the sample's index).
    pub tick: u32,
    /// The board's microsecond clock at the conversion (wraps).
    pub board_time_us: u32,
    /// ADC counts of the chamber pressure sensor.
    pub chamber_counts: u16,
    /// ADC counts of the supply pressure sensor.
    pub supply_counts: u16,
    /// Coil states at the tick, by [`CHARGING`] and [`EXHAUST`].
    pub coils: [bool; 2],
    /// The faults in force or seen since the last status.
    pub faults: Faults,
    /// Window of the last accepted schedule. The wire spells `None` as 0xFFFFFFFF, so
    /// `Some(0xFFFFFFFF)` reads back as `None`.
    pub last_window: Option<u32>,
    /// Frames the board rejected so far (wraps).
    pub bad_frames: u16,
}

/// A message the host sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HostMessage {
    /// Configure and (re)start the board's clock.
    Hello(Hello),
    /// One window's coil edges.
    Schedule(Schedule),
    /// Emergency stop.
    Stop,
}

/// A message the board sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoardMessage {
    /// The answer to a `HELLO`.
    HelloAck(HelloAck),
    /// One tick's sample and state.
    Status(Status),
}

/// A decoded frame: the sender's sequence number and the message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame<M> {
    /// The sender's running frame count.
    pub seq: u16,
    /// The payload, typed.
    pub message: M,
}

// ---------------------------------------------------------------------------------------------
// Encoding

/// One encoded frame in a fixed buffer, so sending needs no allocation.
#[derive(Clone, Copy)]
pub struct EncodedFrame {
    bytes: [u8; MAX_FRAME_LEN],
    len: u8,
}

impl EncodedFrame {
    /// The frame's bytes, sync to CRC.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    fn new(ty: u8, seq: u16, payload: &[u8]) -> EncodedFrame {
        // Callers pass the fixed payload of a known type (at most 31 bytes).
        let len = payload.len().min(MAX_PAYLOAD_LEN);
        let mut bytes = [0u8; MAX_FRAME_LEN];
        bytes[0] = SYNC0;
        bytes[1] = SYNC1;
        bytes[2] = len as u8;
        bytes[3] = ty;
        bytes[4..6].copy_from_slice(&seq.to_le_bytes());
        bytes[HEADER_LEN..HEADER_LEN + len].copy_from_slice(&payload[..len]);
        let crc = crc16(&bytes[2..HEADER_LEN + len]);
        bytes[HEADER_LEN + len..HEADER_LEN + len + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
        EncodedFrame {
            bytes,
            len: (HEADER_LEN + len + CRC_LEN) as u8,
        }
    }
}

impl fmt::Debug for EncodedFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("EncodedFrame(")?;
        for b in self.as_bytes() {
            write!(f, "{b:02x}")?;
        }
        f.write_str(")")
    }
}

/// A message that can be framed.
pub trait Encode {
    /// The frame carrying `self` with sequence number `seq`.
    fn encode(&self, seq: u16) -> EncodedFrame;
}

fn coil_bits(coils: [bool; 2]) -> u8 {
    u8::from(coils[CHARGING]) | (u8::from(coils[EXHAUST]) << 1)
}

fn coils_from_bits(bits: u8) -> [bool; 2] {
    [bits & 1 != 0, bits & 2 != 0]
}

impl Encode for HostMessage {
    fn encode(&self, seq: u16) -> EncodedFrame {
        match self {
            HostMessage::Hello(h) => {
                let mut p = [0u8; HELLO_LEN];
                p[0] = h.protocol;
                p[1] = h.watchdog_periods;
                p[2..4].copy_from_slice(&h.period_us.to_le_bytes());
                p[4..6].copy_from_slice(&h.pressure_limit_counts.to_le_bytes());
                EncodedFrame::new(TYPE_HELLO, seq, &p)
            }
            HostMessage::Schedule(s) => {
                let mut p = [0u8; SCHEDULE_LEN];
                p[0..4].copy_from_slice(&s.window.to_le_bytes());
                p[4] = coil_bits(s.initial);
                p[5] = s.edges[CHARGING].len;
                p[6] = s.edges[EXHAUST].len;
                for (valve, edges) in s.edges.iter().enumerate() {
                    for (slot, edge) in edges.slots.iter().enumerate() {
                        let at = 7 + valve * 3 * MAX_EDGES + slot * 3;
                        p[at..at + 2].copy_from_slice(&edge.offset_us.to_le_bytes());
                        p[at + 2] = u8::from(edge.on);
                    }
                }
                EncodedFrame::new(TYPE_SCHEDULE, seq, &p)
            }
            HostMessage::Stop => EncodedFrame::new(TYPE_STOP, seq, &[]),
        }
    }
}

impl Encode for BoardMessage {
    fn encode(&self, seq: u16) -> EncodedFrame {
        match self {
            BoardMessage::HelloAck(a) => {
                let mut p = [0u8; HELLO_ACK_LEN];
                p[0] = u8::from(a.accepted);
                p[1] = a.protocol;
                p[2] = a.firmware_major;
                p[3] = a.firmware_minor;
                p[4] = a.adc_bits;
                p[5] = a.watchdog_periods;
                p[6..8].copy_from_slice(&a.period_us.to_le_bytes());
                p[8..10].copy_from_slice(&a.pressure_limit_counts.to_le_bytes());
                EncodedFrame::new(TYPE_HELLO_ACK, seq, &p)
            }
            BoardMessage::Status(s) => {
                let mut p = [0u8; STATUS_LEN];
                p[0..4].copy_from_slice(&s.tick.to_le_bytes());
                p[4..8].copy_from_slice(&s.board_time_us.to_le_bytes());
                p[8..10].copy_from_slice(&s.chamber_counts.to_le_bytes());
                p[10..12].copy_from_slice(&s.supply_counts.to_le_bytes());
                p[12] = coil_bits(s.coils);
                p[13] = s.faults.bits();
                p[14..18].copy_from_slice(&s.last_window.unwrap_or(LAST_WINDOW_NONE).to_le_bytes());
                p[18..20].copy_from_slice(&s.bad_frames.to_le_bytes());
                EncodedFrame::new(TYPE_STATUS, seq, &p)
            }
        }
    }
}

/// Numbers the frames one side sends: the `SEQ` field is the sender's running frame count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Transmitter {
    next_seq: u16,
}

impl Transmitter {
    /// A sender whose first frame has `SEQ` 0.
    pub const fn new() -> Transmitter {
        Transmitter { next_seq: 0 }
    }

    /// `message` framed with the next sequence number.
    pub fn frame<M: Encode>(&mut self, message: &M) -> EncodedFrame {
        let frame = message.encode(self.next_seq);
        self.next_seq = self.next_seq.wrapping_add(1);
        frame
    }

    /// The sequence number the next frame will carry.
    pub const fn next_seq(&self) -> u16 {
        self.next_seq
    }
}

/// Counts the frames the other side sent and this side never received, from jumps in `SEQ`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SeqTracker {
    last: Option<u16>,
    /// Jumps of more than one between consecutive received frames.
    pub gaps: u64,
    /// Frames missing in those jumps (a repeated or reordered `SEQ` counts as a gap of
    /// almost 65536: the counter only says something was wrong, not what).
    pub lost: u64,
}

impl SeqTracker {
    /// A tracker that has seen no frame.
    pub const fn new() -> SeqTracker {
        SeqTracker {
            last: None,
            gaps: 0,
            lost: 0,
        }
    }

    /// Takes the `SEQ` of the next received frame; returns how many frames were lost before it.
    pub fn observe(&mut self, seq: u16) -> u16 {
        let missing = match self.last {
            Some(last) => seq.wrapping_sub(last).wrapping_sub(1),
            None => 0,
        };
        if missing != 0 {
            self.gaps += 1;
            self.lost += u64::from(missing);
        }
        self.last = Some(seq);
        missing
    }

    /// Forgets the last `SEQ` (the other side restarted).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

// ---------------------------------------------------------------------------------------------
// Decoding

/// A payload field outside what the protocol allows, in a frame whose CRC was right.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FieldError {
    /// `SCHEDULE.initial` with bits other than 0 and 1.
    #[error("initial 0x{0:02x} has bits beyond the two valves")]
    InitialBits(u8),
    /// `SCHEDULE.n0` or `n1` above 4.
    #[error("valve {valve}: {count} edges, at most 4")]
    EdgeCount {
        /// The valve index.
        valve: usize,
        /// The count on the wire.
        count: u8,
    },
    /// An edge's `on` other than 0 or 1.
    #[error("valve {valve} edge {slot}: on = {value}, not 0 or 1")]
    EdgeOn {
        /// The valve index.
        valve: usize,
        /// The edge slot.
        slot: usize,
        /// The byte on the wire.
        value: u8,
    },
    /// An edge earlier than its predecessor.
    #[error("valve {valve} edge {slot} is earlier than the edge before it")]
    EdgeOrder {
        /// The valve index.
        valve: usize,
        /// The edge slot.
        slot: usize,
    },
    /// An unused edge slot that is not zero.
    #[error("valve {valve} edge slot {slot} is unused but not zero")]
    UnusedSlot {
        /// The valve index.
        valve: usize,
        /// The edge slot.
        slot: usize,
    },
    /// `HELLO_ACK.accepted` other than 0 or 1.
    #[error("accepted = {0}, not 0 or 1")]
    Accepted(u8),
    /// `STATUS.coils` with bits other than 0 and 1.
    #[error("coils 0x{0:02x} has bits beyond the two valves")]
    CoilBits(u8),
    /// `STATUS.faults` with a bit protocol v1 does not define.
    #[error("faults 0x{0:02x} has bits protocol v1 does not define")]
    FaultBits(u8),
}

/// Why a receiver rejected a frame. The first four are framing errors, after which the
/// receiver slides one byte; a [`RejectReason::Field`] frame had a good CRC and is consumed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RejectReason {
    /// `LEN` above 48.
    #[error("LEN {0} above 48")]
    Length(u8),
    /// A `TYPE` this direction does not carry.
    #[error("unknown TYPE 0x{0:02x} for this direction")]
    Type(u8),
    /// `LEN` not the payload length of `TYPE`.
    #[error("TYPE 0x{ty:02x} with LEN {len}, expected {expected}")]
    PayloadLength {
        /// The frame's type.
        ty: u8,
        /// `LEN` on the wire.
        len: u8,
        /// The type's payload length.
        expected: u8,
    },
    /// The CRC on the wire is not the CRC of the frame.
    #[error("CRC 0x{received:04x}, computed 0x{computed:04x}")]
    Crc {
        /// CRC of the received bytes.
        computed: u16,
        /// CRC on the wire.
        received: u16,
    },
    /// A well-framed payload with a field out of its range.
    #[error("SEQ {seq}: {error}")]
    Field {
        /// The frame's sequence number.
        seq: u16,
        /// The field.
        error: FieldError,
        /// A malformed `SCHEDULE`'s window: the board checks a schedule's window before its
        /// fields, so a late malformed schedule still reports `LATE` (as the firmware does).
        window: Option<u32>,
    },
}

impl RejectReason {
    /// The reason's name in `firmware/bridge/test/vectors.txt`.
    pub fn name(&self) -> &'static str {
        match self {
            RejectReason::Length(_) => "length",
            RejectReason::Type(_) => "type",
            RejectReason::PayloadLength { .. } => "payload_length",
            RejectReason::Crc { .. } => "crc",
            RejectReason::Field { .. } => "field",
        }
    }
}

/// One direction of the link: which types it carries and how their payloads decode.
pub trait Direction {
    /// The messages of this direction.
    type Message;
    /// The payload length of `ty`, or `None` when this direction does not carry it.
    fn payload_len(ty: u8) -> Option<usize>;
    /// The message of a well-framed payload of type `ty` (`payload.len()` is its length).
    fn decode(ty: u8, payload: &[u8]) -> Result<Self::Message, FieldError>;
}

/// Host → board: what the board receives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HostToBoard;

/// Board → host: what the host receives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BoardToHost;

fn u16_at(p: &[u8], at: usize) -> u16 {
    let mut b = [0u8; 2];
    if let Some(s) = p.get(at..at + 2) {
        b.copy_from_slice(s);
    }
    u16::from_le_bytes(b)
}

fn u32_at(p: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    if let Some(s) = p.get(at..at + 4) {
        b.copy_from_slice(s);
    }
    u32::from_le_bytes(b)
}

fn byte_at(p: &[u8], at: usize) -> u8 {
    p.get(at).copied().unwrap_or(0)
}

fn decode_edges(p: &[u8], valve: usize, count: u8) -> Result<Edges, FieldError> {
    if usize::from(count) > MAX_EDGES {
        return Err(FieldError::EdgeCount { valve, count });
    }
    let mut slots = [Edge::default(); MAX_EDGES];
    for (slot, edge) in slots.iter_mut().enumerate() {
        let at = 7 + valve * 3 * MAX_EDGES + slot * 3;
        let offset_us = u16_at(p, at);
        let on = byte_at(p, at + 2);
        if slot >= usize::from(count) {
            if offset_us != 0 || on != 0 {
                return Err(FieldError::UnusedSlot { valve, slot });
            }
            continue;
        }
        if on > 1 {
            return Err(FieldError::EdgeOn {
                valve,
                slot,
                value: on,
            });
        }
        *edge = Edge {
            offset_us,
            on: on == 1,
        };
    }
    Edges::new(&slots[..usize::from(count)]).map_err(|e| match e {
        EdgesError::Unordered { slot } => FieldError::EdgeOrder { valve, slot },
        EdgesError::TooMany(_) => FieldError::EdgeCount { valve, count },
    })
}

impl Direction for HostToBoard {
    type Message = HostMessage;

    fn payload_len(ty: u8) -> Option<usize> {
        match ty {
            TYPE_HELLO => Some(HELLO_LEN),
            TYPE_SCHEDULE => Some(SCHEDULE_LEN),
            TYPE_STOP => Some(STOP_LEN),
            _ => None,
        }
    }

    fn decode(ty: u8, p: &[u8]) -> Result<HostMessage, FieldError> {
        Ok(match ty {
            TYPE_HELLO => HostMessage::Hello(Hello {
                protocol: byte_at(p, 0),
                watchdog_periods: byte_at(p, 1),
                period_us: u16_at(p, 2),
                pressure_limit_counts: u16_at(p, 4),
            }),
            TYPE_SCHEDULE => {
                let initial = byte_at(p, 4);
                if initial & !3 != 0 {
                    return Err(FieldError::InitialBits(initial));
                }
                HostMessage::Schedule(Schedule {
                    window: u32_at(p, 0),
                    initial: coils_from_bits(initial),
                    edges: [
                        decode_edges(p, CHARGING, byte_at(p, 5))?,
                        decode_edges(p, EXHAUST, byte_at(p, 6))?,
                    ],
                })
            }
            // `payload_len` admits only the three types, so this is `STOP`.
            _ => HostMessage::Stop,
        })
    }
}

impl Direction for BoardToHost {
    type Message = BoardMessage;

    fn payload_len(ty: u8) -> Option<usize> {
        match ty {
            TYPE_HELLO_ACK => Some(HELLO_ACK_LEN),
            TYPE_STATUS => Some(STATUS_LEN),
            _ => None,
        }
    }

    fn decode(ty: u8, p: &[u8]) -> Result<BoardMessage, FieldError> {
        if ty == TYPE_HELLO_ACK {
            let accepted = byte_at(p, 0);
            if accepted > 1 {
                return Err(FieldError::Accepted(accepted));
            }
            return Ok(BoardMessage::HelloAck(HelloAck {
                accepted: accepted == 1,
                protocol: byte_at(p, 1),
                firmware_major: byte_at(p, 2),
                firmware_minor: byte_at(p, 3),
                adc_bits: byte_at(p, 4),
                watchdog_periods: byte_at(p, 5),
                period_us: u16_at(p, 6),
                pressure_limit_counts: u16_at(p, 8),
            }));
        }
        let coils = byte_at(p, 12);
        if coils & !3 != 0 {
            return Err(FieldError::CoilBits(coils));
        }
        let faults = byte_at(p, 13);
        let last_window = u32_at(p, 14);
        Ok(BoardMessage::Status(Status {
            tick: u32_at(p, 0),
            board_time_us: u32_at(p, 4),
            chamber_counts: u16_at(p, 8),
            supply_counts: u16_at(p, 10),
            coils: coils_from_bits(coils),
            faults: Faults::from_bits(faults).ok_or(FieldError::FaultBits(faults))?,
            last_window: (last_window != LAST_WINDOW_NONE).then_some(last_window),
            bad_frames: u16_at(p, 18),
        }))
    }
}

/// What [`Receiver::poll`] returns: a decoded frame or why one was rejected.
pub type Event<M> = Result<Frame<M>, RejectReason>;

/// What a receiver has seen. Invariant: `bytes_read == frame_bytes + skipped_bytes +`
/// [`Receiver::buffered`], and every rejected frame is counted under exactly one reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReceiverCounters {
    /// Bytes taken from the input.
    pub bytes_read: u64,
    /// Frames decoded and returned.
    pub frames: u64,
    /// Bytes of frames whose CRC was right (decoded or rejected for a field).
    pub frame_bytes: u64,
    /// Bytes dropped while looking for a frame: noise and the first byte of every frame
    /// rejected for its framing.
    pub skipped_bytes: u64,
    /// Rejected: `LEN` above 48.
    pub bad_length: u64,
    /// Rejected: unknown `TYPE` for the direction.
    pub bad_type: u64,
    /// Rejected: wrong payload length for the type.
    pub bad_payload_length: u64,
    /// Rejected: bad CRC.
    pub bad_crc: u64,
    /// Rejected: a field out of its range.
    pub bad_field: u64,
}

impl ReceiverCounters {
    /// All rejected frames.
    pub fn bad_frames(&self) -> u64 {
        self.bad_length + self.bad_type + self.bad_payload_length + self.bad_crc + self.bad_field
    }
}

/// What examining the candidate frame after one more byte says.
enum Step {
    More,
    NotSync,
    Reject(RejectReason),
    Complete(usize),
}

/// A streaming receiver for one direction: bytes in, frames and rejections out.
///
/// It holds at most one frame's worth of bytes: the candidate frame being read and, after a
/// rejection, the candidate's remaining bytes still to be re-scanned (a real frame may start
/// inside a rejected one, and may even end inside it, so one input byte can complete more
/// than one frame: [`Receiver::poll`] returns them one by one).
#[derive(Clone)]
pub struct Receiver<D: Direction> {
    buf: [u8; MAX_FRAME_LEN],
    /// Bytes held in `buf`.
    held: usize,
    /// The first `candidate` held bytes are the frame being examined; the rest await re-scan.
    candidate: usize,
    counters: ReceiverCounters,
    direction: PhantomData<D>,
}

impl<D: Direction> fmt::Debug for Receiver<D> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Receiver")
            .field("held", &self.held)
            .field("candidate", &self.candidate)
            .field("counters", &self.counters)
            .finish()
    }
}

impl<D: Direction> Default for Receiver<D> {
    fn default() -> Self {
        Receiver::new()
    }
}

impl<D: Direction> Receiver<D> {
    /// A receiver waiting for a sync byte.
    pub const fn new() -> Receiver<D> {
        Receiver {
            buf: [0; MAX_FRAME_LEN],
            held: 0,
            candidate: 0,
            counters: ReceiverCounters {
                bytes_read: 0,
                frames: 0,
                frame_bytes: 0,
                skipped_bytes: 0,
                bad_length: 0,
                bad_type: 0,
                bad_payload_length: 0,
                bad_crc: 0,
                bad_field: 0,
            },
            direction: PhantomData,
        }
    }

    /// The counters so far.
    pub fn counters(&self) -> &ReceiverCounters {
        &self.counters
    }

    /// Bytes read but not yet part of a decided frame (a partial frame, or bytes to re-scan).
    pub fn buffered(&self) -> usize {
        self.held
    }

    /// The next frame or rejection, reading from `input` as far as needed and advancing it
    /// past what was read. `None` means `input` is exhausted and nothing is left to re-scan;
    /// call again after every `Some` (and with an empty input) to get everything.
    pub fn poll(&mut self, input: &mut &[u8]) -> Option<Event<D::Message>> {
        loop {
            if self.candidate == self.held {
                let (&byte, rest) = input.split_first()?;
                *input = rest;
                self.counters.bytes_read += 1;
                // `held < MAX_FRAME_LEN` here: a candidate is decided at the latest at its
                // declared length, which is at most MAX_FRAME_LEN.
                if let Some(slot) = self.buf.get_mut(self.held) {
                    *slot = byte;
                    self.held += 1;
                } else {
                    self.skip(self.held);
                    continue;
                }
            }
            self.candidate += 1;
            match self.examine() {
                Step::More => {}
                Step::NotSync => self.skip(1),
                Step::Reject(reason) => {
                    match reason {
                        RejectReason::Length(_) => self.counters.bad_length += 1,
                        RejectReason::Type(_) => self.counters.bad_type += 1,
                        RejectReason::PayloadLength { .. } => self.counters.bad_payload_length += 1,
                        RejectReason::Crc { .. } => self.counters.bad_crc += 1,
                        RejectReason::Field { .. } => self.counters.bad_field += 1,
                    }
                    self.skip(1);
                    return Some(Err(reason));
                }
                Step::Complete(len) => {
                    let ty = self.buf[3];
                    let seq = u16::from_le_bytes([self.buf[4], self.buf[5]]);
                    let decoded = D::decode(ty, &self.buf[HEADER_LEN..len - CRC_LEN]);
                    self.counters.frame_bytes += len as u64;
                    self.consume(len);
                    return Some(match decoded {
                        Ok(message) => {
                            self.counters.frames += 1;
                            Ok(Frame { seq, message })
                        }
                        Err(error) => {
                            self.counters.bad_field += 1;
                            let window =
                                (ty == TYPE_SCHEDULE).then(|| u32_at(&self.buf[HEADER_LEN..], 0));
                            Err(RejectReason::Field { seq, error, window })
                        }
                    });
                }
            }
        }
    }

    /// Every frame and rejection in `bytes`, handed to `each` in order (a convenience over
    /// [`Receiver::poll`] for callers that consume everything at once).
    pub fn feed(&mut self, mut bytes: &[u8], mut each: impl FnMut(Event<D::Message>)) {
        while let Some(event) = self.poll(&mut bytes) {
            each(event);
        }
    }

    fn examine(&self) -> Step {
        let b = &self.buf[..self.candidate];
        match b.len() {
            1 => {
                return if b[0] == SYNC0 {
                    Step::More
                } else {
                    Step::NotSync
                };
            }
            2 => {
                return if b[1] == SYNC1 {
                    Step::More
                } else {
                    Step::NotSync
                };
            }
            3 if usize::from(b[2]) > MAX_PAYLOAD_LEN => {
                return Step::Reject(RejectReason::Length(b[2]));
            }
            4 => {
                return match D::payload_len(b[3]) {
                    None => Step::Reject(RejectReason::Type(b[3])),
                    Some(expected) if expected != usize::from(b[2]) => {
                        Step::Reject(RejectReason::PayloadLength {
                            ty: b[3],
                            len: b[2],
                            expected: expected as u8,
                        })
                    }
                    Some(_) => Step::More,
                };
            }
            _ => {}
        }
        let len = b
            .get(2)
            .map_or(0, |&l| HEADER_LEN + usize::from(l) + CRC_LEN);
        if b.len() < len {
            return Step::More;
        }
        let body = len - CRC_LEN;
        let computed = crc16(&b[2..body]);
        let received = u16::from_le_bytes([b[body], b[body + 1]]);
        if computed == received {
            Step::Complete(len)
        } else {
            Step::Reject(RejectReason::Crc { computed, received })
        }
    }

    /// Drops the first `n` held bytes as skipped and re-scans the rest from their start.
    fn skip(&mut self, n: usize) {
        self.counters.skipped_bytes += n as u64;
        self.consume(n);
    }

    fn consume(&mut self, n: usize) {
        let n = n.min(self.held);
        self.buf.copy_within(n..self.held, 0);
        self.held -= n;
        self.candidate = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const VECTORS: &str = include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../firmware/bridge/test/vectors.txt"
    ));

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    /// The vectors of one kind: (name, bytes, the rest of the line).
    fn vectors(kind: &str) -> Vec<(&'static str, Vec<u8>, &'static str)> {
        let found: Vec<_> = VECTORS
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .filter_map(|l| {
                let mut parts = l.splitn(4, ' ');
                (parts.next()? == kind).then(|| {
                    let name = parts.next().unwrap();
                    let bytes = hex(parts.next().unwrap());
                    (name, bytes, parts.next().unwrap_or(""))
                })
            })
            .collect();
        assert!(!found.is_empty(), "no {kind} vectors");
        found
    }

    fn edges_text(edges: &Edges) -> String {
        if edges.is_empty() {
            return "-".to_owned();
        }
        let all: Vec<String> = edges
            .as_slice()
            .iter()
            .map(|e| format!("{}:{}", e.offset_us, u8::from(e.on)))
            .collect();
        all.join(",")
    }

    /// A decoded frame written the way vectors.txt writes its fields.
    fn host_text(f: &Frame<HostMessage>) -> String {
        match &f.message {
            HostMessage::Hello(h) => format!(
                "type=1 seq={} protocol={} watchdog_periods={} period_us={} pressure_limit_counts={}",
                f.seq, h.protocol, h.watchdog_periods, h.period_us, h.pressure_limit_counts
            ),
            HostMessage::Schedule(s) => format!(
                "type=2 seq={} window={} initial={} n0={} n1={} edges0={} edges1={}",
                f.seq,
                s.window,
                coil_bits(s.initial),
                s.edges[0].len(),
                s.edges[1].len(),
                edges_text(&s.edges[0]),
                edges_text(&s.edges[1])
            ),
            HostMessage::Stop => format!("type=3 seq={}", f.seq),
        }
    }

    fn board_text(f: &Frame<BoardMessage>) -> String {
        match &f.message {
            BoardMessage::HelloAck(a) => format!(
                "type=129 seq={} accepted={} protocol={} firmware_major={} firmware_minor={} adc_bits={} \
                 watchdog_periods={} period_us={} pressure_limit_counts={}",
                f.seq,
                u8::from(a.accepted),
                a.protocol,
                a.firmware_major,
                a.firmware_minor,
                a.adc_bits,
                a.watchdog_periods,
                a.period_us,
                a.pressure_limit_counts
            ),
            BoardMessage::Status(s) => format!(
                "type=130 seq={} tick={} board_time_us={} chamber_counts={} supply_counts={} coils={} faults={} \
                 last_window={} bad_frames={}",
                f.seq,
                s.tick,
                s.board_time_us,
                s.chamber_counts,
                s.supply_counts,
                coil_bits(s.coils),
                s.faults.bits(),
                s.last_window.unwrap_or(LAST_WINDOW_NONE),
                s.bad_frames
            ),
        }
    }

    fn decode_all<D: Direction>(bytes: &[u8]) -> (Vec<Event<D::Message>>, Receiver<D>) {
        let mut rx = Receiver::<D>::new();
        let mut events = Vec::new();
        rx.feed(bytes, |e| events.push(e));
        (events, rx)
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
        assert_eq!(crc16(&[]), 0xFFFF);
    }

    #[test]
    fn frame_vectors_decode_to_their_fields_and_reencode_to_their_bytes() {
        for (name, bytes, fields) in vectors("frame") {
            let text = if bytes[3] & 0x80 == 0 {
                let (events, rx) = decode_all::<HostToBoard>(&bytes);
                assert_eq!(events.len(), 1, "{name}");
                let frame = events[0].as_ref().unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!(
                    frame.message.encode(frame.seq).as_bytes(),
                    &bytes[..],
                    "{name} re-encoded"
                );
                assert_eq!(rx.counters().frames, 1);
                host_text(frame)
            } else {
                let (events, _) = decode_all::<BoardToHost>(&bytes);
                assert_eq!(events.len(), 1, "{name}");
                let frame = events[0].as_ref().unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!(
                    frame.message.encode(frame.seq).as_bytes(),
                    &bytes[..],
                    "{name} re-encoded"
                );
                board_text(frame)
            };
            assert_eq!(text, fields, "{name}");
        }
    }

    #[test]
    fn frames_of_one_direction_are_rejected_by_the_other() {
        for (name, bytes, _) in vectors("frame") {
            let ty = bytes[3];
            let reason = if ty & 0x80 == 0 {
                decode_all::<BoardToHost>(&bytes).0[0].unwrap_err()
            } else {
                decode_all::<HostToBoard>(&bytes).0[0].unwrap_err()
            };
            assert_eq!(reason, RejectReason::Type(ty), "{name}");
        }
    }

    #[test]
    fn bad_vectors_are_rejected_with_their_reason() {
        for (name, bytes, rest) in vectors("bad") {
            let reason = rest.strip_prefix("reason=").unwrap();
            // Every bad vector is rejected the same way in both directions except one whose
            // type belongs to the host's direction: decode it as the board would.
            let check = |rejected: Vec<RejectReason>, counters: ReceiverCounters| {
                assert!(!rejected.is_empty(), "{name}: not rejected");
                assert_eq!(rejected[0].name(), reason, "{name}: {}", rejected[0]);
                assert_eq!(counters.frames, 0, "{name}: acted on");
            };
            let (events, rx) = decode_all::<HostToBoard>(&bytes);
            check(
                events.into_iter().map(|e| e.unwrap_err()).collect(),
                *rx.counters(),
            );
            if bytes[3] & 0x80 != 0 || HostToBoard::payload_len(bytes[3]).is_none() {
                let (events, rx) = decode_all::<BoardToHost>(&bytes);
                check(
                    events.into_iter().map(|e| e.unwrap_err()).collect(),
                    *rx.counters(),
                );
            }
        }
    }

    #[test]
    fn stream_vectors_yield_exactly_their_status_ticks() {
        for (name, bytes, rest) in vectors("stream") {
            let want: Vec<u32> = rest
                .strip_prefix("frames=")
                .unwrap()
                .split(',')
                .map(|t| t.parse().unwrap())
                .collect();
            let (events, rx) = decode_all::<BoardToHost>(&bytes);
            let ticks: Vec<u32> = events
                .iter()
                .filter_map(|e| match e {
                    Ok(Frame {
                        message: BoardMessage::Status(s),
                        ..
                    }) => Some(s.tick),
                    Ok(other) => panic!("{name}: unexpected {other:?}"),
                    Err(_) => None,
                })
                .collect();
            assert_eq!(ticks, want, "{name}");
            let c = rx.counters();
            assert_eq!(c.bytes_read, bytes.len() as u64);
            assert_eq!(
                c.bytes_read,
                c.frame_bytes + c.skipped_bytes + rx.buffered() as u64,
                "{name}"
            );
        }
    }

    #[test]
    fn stream_vectors_decode_the_same_one_byte_at_a_time() {
        for (name, bytes, _) in vectors("stream") {
            let (whole, _) = decode_all::<BoardToHost>(&bytes);
            let mut rx = Receiver::<BoardToHost>::new();
            let mut events = Vec::new();
            for b in &bytes {
                rx.feed(std::slice::from_ref(b), |e| events.push(e));
            }
            assert_eq!(events, whole, "{name}");
        }
    }

    #[test]
    fn noisy_stream_counts_noise_and_rejections() {
        let (_, bytes, _) = vectors("stream")
            .into_iter()
            .find(|v| v.0 == "status_with_noise")
            .unwrap();
        let (_, rx) = decode_all::<BoardToHost>(&bytes);
        let c = rx.counters();
        assert_eq!(c.frames, 2);
        assert_eq!(c.bad_crc, 1, "{c:?}");
        assert_eq!(c.bad_frames(), 1);
        // The dangling sync byte waits for its second.
        assert_eq!(rx.buffered(), 1);
    }

    #[test]
    fn a_frame_ending_inside_a_rejected_one_is_found_with_the_one_after_it() {
        // A header claiming a SCHEDULE (39 bytes) is followed by two STOPs and a bad CRC:
        // both STOPs lie inside the rejected candidate, so one byte completes two frames.
        let mut bytes = vec![SYNC0, SYNC1, SCHEDULE_LEN as u8, TYPE_SCHEDULE, 0, 0];
        bytes.extend_from_slice(HostMessage::Stop.encode(1).as_bytes());
        bytes.extend_from_slice(HostMessage::Stop.encode(2).as_bytes());
        bytes.resize(HEADER_LEN + SCHEDULE_LEN + CRC_LEN, 0);
        let (events, rx) = decode_all::<HostToBoard>(&bytes);
        assert!(
            matches!(events[0], Err(RejectReason::Crc { .. })),
            "{events:?}"
        );
        assert_eq!(
            events[1],
            Ok(Frame {
                seq: 1,
                message: HostMessage::Stop
            })
        );
        assert_eq!(
            events[2],
            Ok(Frame {
                seq: 2,
                message: HostMessage::Stop
            })
        );
        assert_eq!(events.len(), 3);
        let c = rx.counters();
        assert_eq!(
            c.bytes_read,
            c.frame_bytes + c.skipped_bytes + rx.buffered() as u64
        );
    }

    fn schedule_bytes(patch: impl FnOnce(&mut [u8])) -> Vec<u8> {
        let s = Schedule {
            window: 7,
            initial: [true, false],
            edges: [
                Edges::new(&[
                    Edge {
                        offset_us: 10,
                        on: false,
                    },
                    Edge {
                        offset_us: 20,
                        on: true,
                    },
                ])
                .unwrap(),
                Edges::NONE,
            ],
        };
        let mut payload = HostMessage::Schedule(s).encode(0).as_bytes()
            [HEADER_LEN..HEADER_LEN + SCHEDULE_LEN]
            .to_vec();
        patch(&mut payload);
        EncodedFrame::new(TYPE_SCHEDULE, 0, &payload)
            .as_bytes()
            .to_vec()
    }

    #[test]
    fn malformed_schedules_are_rejected_by_field() {
        type Patch = fn(&mut [u8]);
        let cases: [(Patch, FieldError); 5] = [
            (|p| p[4] = 4, FieldError::InitialBits(4)),
            (|p| p[5] = 5, FieldError::EdgeCount { valve: 0, count: 5 }),
            (
                |p| p[9] = 2,
                FieldError::EdgeOn {
                    valve: 0,
                    slot: 0,
                    value: 2,
                },
            ),
            (|p| p[10] = 9, FieldError::EdgeOrder { valve: 0, slot: 1 }),
            (|p| p[19] = 1, FieldError::UnusedSlot { valve: 1, slot: 0 }),
        ];
        let (events, _) = decode_all::<HostToBoard>(&schedule_bytes(|_| {}));
        assert!(events[0].is_ok(), "the unpatched schedule is valid");
        for (patch, error) in cases {
            let (events, rx) = decode_all::<HostToBoard>(&schedule_bytes(patch));
            assert_eq!(
                events,
                vec![Err(RejectReason::Field {
                    seq: 0,
                    error,
                    window: Some(7)
                })]
            );
            assert_eq!(rx.counters().bad_field, 1);
            assert_eq!(rx.buffered(), 0, "a well-framed frame is consumed");
        }
    }

    #[test]
    fn status_fields_out_of_range_are_rejected() {
        let status = |coils: u8, faults: u8| {
            let mut p = [0u8; STATUS_LEN];
            p[12] = coils;
            p[13] = faults;
            EncodedFrame::new(TYPE_STATUS, 0, &p).as_bytes().to_vec()
        };
        assert!(decode_all::<BoardToHost>(&status(3, 0x3F)).0[0].is_ok());
        assert_eq!(
            decode_all::<BoardToHost>(&status(4, 0)).0[0],
            Err(RejectReason::Field {
                seq: 0,
                error: FieldError::CoilBits(4),
                window: None
            })
        );
        assert_eq!(
            decode_all::<BoardToHost>(&status(0, 0x40)).0[0],
            Err(RejectReason::Field {
                seq: 0,
                error: FieldError::FaultBits(0x40),
                window: None
            })
        );
        let mut ack = [0u8; HELLO_ACK_LEN];
        ack[0] = 2;
        let ack = EncodedFrame::new(TYPE_HELLO_ACK, 0, &ack);
        assert_eq!(
            decode_all::<BoardToHost>(ack.as_bytes()).0[0],
            Err(RejectReason::Field {
                seq: 0,
                error: FieldError::Accepted(2),
                window: None
            })
        );
    }

    #[test]
    fn edges_are_checked_and_state_follows_them() {
        assert_eq!(
            Edges::new(&[Edge::default(); 5]),
            Err(EdgesError::TooMany(5))
        );
        let unordered = [
            Edge {
                offset_us: 5,
                on: true,
            },
            Edge {
                offset_us: 4,
                on: false,
            },
        ];
        assert_eq!(
            Edges::new(&unordered),
            Err(EdgesError::Unordered { slot: 1 })
        );
        let e = Edges::new(&[
            Edge {
                offset_us: 100,
                on: true,
            },
            Edge {
                offset_us: 100,
                on: false,
            },
            Edge {
                offset_us: 300,
                on: true,
            },
        ])
        .unwrap();
        assert!(!e.state_at(false, 99));
        assert!(
            !e.state_at(false, 100),
            "edges at the same offset apply in order"
        );
        assert!(e.state_at(false, 300));
        assert!(e.state_at(true, 0));
    }

    #[test]
    fn faults_display_their_names() {
        assert_eq!(Faults::NONE.to_string(), "none");
        assert_eq!(
            Faults::from_bits(49).unwrap().to_string(),
            "WATCHDOG|LATE|RX_ERROR"
        );
        assert_eq!(
            Faults::ALL.to_string(),
            "WATCHDOG|OVER_PRESSURE|STOPPED|UNCONFIGURED|LATE|RX_ERROR"
        );
        assert_eq!(Faults::from_bits(0x80), None);
        let mut f = Faults::WATCHDOG | Faults::STOPPED;
        assert!(f.contains(Faults::STOPPED) && !f.contains(Faults::LATE));
        f.remove(Faults::WATCHDOG);
        assert_eq!(f, Faults::STOPPED);
    }

    #[test]
    fn seq_tracker_counts_gaps_across_the_wrap() {
        let mut t = SeqTracker::new();
        for seq in [65534, 65535, 0, 1, 4, 5] {
            t.observe(seq);
        }
        assert_eq!((t.gaps, t.lost), (1, 2));
        let mut tx = Transmitter::new();
        assert_eq!(tx.frame(&HostMessage::Stop).as_bytes()[4], 0);
        assert_eq!(tx.frame(&HostMessage::Stop).as_bytes()[4], 1);
    }

    fn any_edges() -> impl Strategy<Value = Edges> {
        proptest::collection::vec((any::<u16>(), any::<bool>()), 0..=MAX_EDGES).prop_map(|mut v| {
            v.sort_by_key(|e| e.0);
            let edges: Vec<Edge> = v
                .into_iter()
                .map(|(offset_us, on)| Edge { offset_us, on })
                .collect();
            Edges::new(&edges).unwrap()
        })
    }

    fn any_host_message() -> impl Strategy<Value = HostMessage> {
        prop_oneof![
            (any::<u8>(), any::<u8>(), any::<u16>(), any::<u16>()).prop_map(
                |(protocol, watchdog_periods, period_us, pressure_limit_counts)| {
                    HostMessage::Hello(Hello {
                        protocol,
                        watchdog_periods,
                        period_us,
                        pressure_limit_counts,
                    })
                }
            ),
            (any::<u32>(), any::<[bool; 2]>(), any_edges(), any_edges()).prop_map(
                |(window, initial, e0, e1)| HostMessage::Schedule(Schedule {
                    window,
                    initial,
                    edges: [e0, e1]
                })
            ),
            Just(HostMessage::Stop),
        ]
    }

    fn any_board_message() -> impl Strategy<Value = BoardMessage> {
        prop_oneof![
            (any::<bool>(), any::<[u8; 5]>(), any::<u16>(), any::<u16>()).prop_map(
                |(accepted, b, period_us, pressure_limit_counts)| {
                    BoardMessage::HelloAck(HelloAck {
                        accepted,
                        protocol: b[0],
                        firmware_major: b[1],
                        firmware_minor: b[2],
                        adc_bits: b[3],
                        watchdog_periods: b[4],
                        period_us,
                        pressure_limit_counts,
                    })
                }
            ),
            (
                any::<[u32; 2]>(),
                any::<[u16; 2]>(),
                any::<[bool; 2]>(),
                0u8..=0x3F,
                proptest::option::of(0..LAST_WINDOW_NONE),
                any::<u16>()
            )
                .prop_map(|(t, c, coils, faults, last_window, bad_frames)| {
                    BoardMessage::Status(Status {
                        tick: t[0],
                        board_time_us: t[1],
                        chamber_counts: c[0],
                        supply_counts: c[1],
                        coils,
                        faults: Faults::from_bits(faults).unwrap(),
                        last_window,
                        bad_frames,
                    })
                }),
        ]
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic_and_keep_the_counters_true(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            for_both(&bytes);
        }

        #[test]
        fn arbitrary_sync_heavy_bytes_never_panic(bytes in proptest::collection::vec(prop_oneof![Just(SYNC0), Just(SYNC1), 0u8..=60, any::<u8>()], 0..600)) {
            for_both(&bytes);
        }

        #[test]
        fn host_messages_round_trip(message in any_host_message(), seq in any::<u16>()) {
            let (events, _) = decode_all::<HostToBoard>(message.encode(seq).as_bytes());
            prop_assert_eq!(events, vec![Ok(Frame { seq, message })]);
        }

        #[test]
        fn board_messages_round_trip(message in any_board_message(), seq in any::<u16>()) {
            let (events, _) = decode_all::<BoardToHost>(message.encode(seq).as_bytes());
            prop_assert_eq!(events, vec![Ok(Frame { seq, message })]);
        }

        #[test]
        fn a_frame_in_noise_is_found(
            before in proptest::collection::vec(prop_oneof![Just(SYNC0), Just(SYNC1), any::<u8>()], 0..120),
            after in proptest::collection::vec(any::<u8>(), 0..60),
            message in any_host_message(),
            seq in any::<u16>(),
        ) {
            let mut bytes = before;
            bytes.extend_from_slice(message.encode(seq).as_bytes());
            bytes.extend_from_slice(&after);
            let (events, _) = decode_all::<HostToBoard>(&bytes);
            // Noise can only add frames (with a CRC that happens to match), never hide this one.
            prop_assert!(events.contains(&Ok(Frame { seq, message })), "{:?}", events);
        }
    }

    fn for_both(bytes: &[u8]) {
        fn one<D: Direction>(bytes: &[u8]) {
            let mut rx = Receiver::<D>::new();
            let mut ok = 0u64;
            let mut bad = 0u64;
            rx.feed(bytes, |e| if e.is_ok() { ok += 1 } else { bad += 1 });
            let c = rx.counters();
            assert_eq!(c.bytes_read, bytes.len() as u64);
            assert_eq!(
                c.bytes_read,
                c.frame_bytes + c.skipped_bytes + rx.buffered() as u64
            );
            assert_eq!((c.frames, c.bad_frames()), (ok, bad));
            assert!(rx.buffered() < MAX_FRAME_LEN);
        }
        one::<HostToBoard>(bytes);
        one::<BoardToHost>(bytes);
    }
}
