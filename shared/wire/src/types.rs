//! Message types. Field units are in the names; duties are fractions 0..=1.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Common header of every sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::Header")]
#[repr(C)]
pub struct Header {
    /// Control-sample index k within the episode (the sequence number).
    pub seq: u64,
    /// k · Ts in nanoseconds.
    pub sample_time_ns: u64,
    /// Episode the sample belongs to (0 = none).
    pub episode: u64,
    /// Which process wrote it ([`SourceId`] as u32).
    pub source_id: u32,
    /// Process id of the publisher ([`crate::Outbox::send`] sets it): a restarted process is a
    /// new source (the valve driver restarts its command sequencing for it).
    pub source_pid: u32,
    /// CLOCK_MONOTONIC when the sample was published, ns (shared by every process of the
    /// machine; for latency measurement only, never for computation).
    pub stamp_ns: u64,
    /// Running count of the samples its publisher sent on this topic (0, 1, 2, …; set by
    /// [`crate::Outbox::send`]). A subscriber that sees a jump lost samples: that is how the
    /// recorder and the viewer count what they missed, whatever the sample's `seq` does.
    pub pub_seq: u64,
}

/// Writers of samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum SourceId {
    PlantSim = 1,
    Sensor = 2,
    Controller = 3,
    ValveDriver = 4,
    Ident = 5,
    Orchestrator = 6,
}

/// Raw sensor readings (device counts), as the hardware delivers them.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::RawSample")]
#[repr(C)]
pub struct RawSample {
    pub header: Header,
    pub time_s: f64,
    /// WT931 angle counts: deg = counts / 32768 · 180.
    pub angle_counts: i16,
    pub chamber_pressure_counts: u16,
    pub supply_pressure_counts: u16,
    #[serde(skip)]
    pub _pad: u16,
}

/// The simulator's true state (never used for control).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::TruthSample")]
#[repr(C)]
pub struct TruthSample {
    pub header: Header,
    pub time_s: f64,
    pub angle_deg: f64,
    pub rate_dps: f64,
    pub pressure_kpa: f64,
    pub supply_kpa: f64,
    pub mass_flow_kg_s: [f64; 2],
    pub valve_open: [u8; 2],
    #[serde(skip)]
    pub _pad: [u8; 2],
    /// Real time: windows of the episode so far whose coil schedule had not come when their
    /// period ended (deadline misses); 0 in lockstep.
    pub deadline_misses: u32,
}

/// Calibrated measurement with the angular-rate estimate.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::MeasurementSample")]
#[repr(C)]
pub struct MeasurementSample {
    pub header: Header,
    pub time_s: f64,
    pub angle_deg: f64,
    pub rate_dps: f64,
    pub chamber_kpa: f64,
    pub supply_kpa: f64,
}

/// The controller's command for window k and what it computed on the way.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::CommandSample")]
#[repr(C)]
pub struct CommandSample {
    pub header: Header,
    /// Sequence number of the measurement the command answers.
    pub measurement_seq: u64,
    pub duty: [f64; 2],
    pub desired_pressure_kpa: f64,
    pub s1: f64,
    pub s2: f64,
    pub gamma_hat: [f64; 5],
    /// θd, θ̇d, θ̈d, θd⁽³⁾ (deg, deg/s, deg/s², deg/s³); the desired pressure in pressure mode.
    pub reference: [f64; 4],
    /// 1 charge, 2 exhaust, 3 hold.
    pub mode: u8,
    #[serde(skip)]
    pub _pad: [u8; 7],
}

/// Edges per valve a coil schedule can hold (as `frsba_valve::MAX_EDGES_PER_VALVE`).
pub const MAX_EDGES: usize = 8;

/// The coil schedule applied in window k, and the driver's safety state.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::CoilSample")]
#[repr(C)]
pub struct CoilSample {
    pub header: Header,
    pub t_start_s: f64,
    pub t_end_s: f64,
    pub edge_time_s: [[f64; MAX_EDGES]; 2],
    pub edge_on: [[u8; MAX_EDGES]; 2],
    pub initial_on: [u8; 2],
    pub n_edges: [u8; 2],
    #[serde(skip)]
    pub _pad: [u8; 4],
    /// Duties after the safety limits.
    pub applied_duty: [f64; 2],
    /// 0 normal, 1 watchdog, 2 over-pressure, 3 fault.
    pub safety_state: u8,
    #[serde(skip)]
    pub _pad2: [u8; 7],
}

/// One sample of an identification record with the identified model's simulated output
/// (`ident` publishes every record once the fit is done: what the viewer plots as Fig. 3).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::FitSample")]
#[repr(C)]
pub struct FitSample {
    pub header: Header,
    /// Time from the record's start, s.
    pub time_s: f64,
    /// Measured chamber pressure (the model's input), kPa.
    pub pressure_kpa: f64,
    /// Measured bending angle, deg.
    pub angle_deg: f64,
    /// The nominal model's simulated angle, deg.
    pub model_angle_deg: f64,
    /// The record's fit (NRMSE fit, %): Data 1's validation part, or Data 2.
    pub fit_pct: f64,
    /// 1 = Data 1, 2 = Data 2.
    pub record: u8,
    #[serde(skip)]
    pub _pad: [u8; 7],
}

/// Bytes of [`LogSample::msg`]: a longer message is cut at a character boundary.
pub const LOG_MSG_BYTES: usize = 440;
/// Bytes of [`LogSample::name`].
pub const LOG_NAME_BYTES: usize = 32;

/// A warning or an error a process logged (through `tracing`): what the recorder writes as its
/// log channel (ROS 2 `rcl_interfaces/msg/Log`) and the viewer shows as a text log, so a run's
/// story is read beside its data. Text fields are UTF-8, NUL-padded.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::LogSample")]
#[repr(C)]
pub struct LogSample {
    /// `seq`: the process's count of log lines sent; `episode`: the episode it was running (0:
    /// none or unknown); `source_id`: 0 (the process is `name`).
    pub header: Header,
    /// CLOCK_REALTIME when it was logged, ns since the Unix epoch.
    pub wall_ns: u64,
    /// Severity as ROS 2 numbers it: 10 debug, 20 info, 30 warn, 40 error.
    pub level: u8,
    #[serde(skip)]
    pub _pad: [u8; 7],
    /// The process (`sensor`, `ident`, …).
    #[serde(with = "nul_text")]
    pub name: [u8; LOG_NAME_BYTES],
    /// The message with its fields (`text key=value …`).
    #[serde(with = "nul_text")]
    pub msg: [u8; LOG_MSG_BYTES],
}

impl Default for LogSample {
    fn default() -> Self {
        Self {
            header: Header::default(),
            wall_ns: 0,
            level: 0,
            _pad: [0; 7],
            name: [0; LOG_NAME_BYTES],
            msg: [0; LOG_MSG_BYTES],
        }
    }
}

/// `LogSample::level` values (ROS 2's `rcl_interfaces/msg/Log` constants).
pub mod log_level {
    pub const DEBUG: u8 = 10;
    pub const INFO: u8 = 20;
    pub const WARN: u8 = 30;
    pub const ERROR: u8 = 40;
}

impl LogSample {
    /// The process name.
    pub fn name(&self) -> &str {
        nul_text::as_str(&self.name)
    }

    /// The message.
    pub fn msg(&self) -> &str {
        nul_text::as_str(&self.msg)
    }

    /// Set the process name (cut to [`LOG_NAME_BYTES`] at a character boundary).
    pub fn set_name(&mut self, name: &str) {
        nul_text::fill(&mut self.name, name);
    }

    /// Set the message (cut to [`LOG_MSG_BYTES`] at a character boundary).
    pub fn set_msg(&mut self, msg: &str) {
        nul_text::fill(&mut self.msg, msg);
    }
}

/// NUL-padded UTF-8 in a fixed byte array; serialized as a string.
pub mod nul_text {
    use serde::{Deserialize as _, Deserializer, Serializer};

    /// The text before the first NUL (a cut that is not UTF-8 yields what is).
    pub fn as_str(bytes: &[u8]) -> &str {
        let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
        match core::str::from_utf8(&bytes[..end]) {
            Ok(s) => s,
            Err(e) => core::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default(),
        }
    }

    /// `text` into `bytes`, NUL-padded, cut at a character boundary.
    pub fn fill(bytes: &mut [u8], text: &str) {
        let mut end = text.len().min(bytes.len());
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        bytes.fill(0);
        bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
    }

    pub fn serialize<S: Serializer, const N: usize>(
        bytes: &[u8; N],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        s.serialize_str(as_str(bytes))
    }

    pub fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<[u8; N], D::Error> {
        let text = String::deserialize(d)?;
        let mut bytes = [0; N];
        fill(&mut bytes, &text);
        Ok(bytes)
    }
}

/// What an episode runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum EpisodeKind {
    /// Stop whatever runs; services hold a safe state.
    Idle = 0,
    /// A controller tracks a trajectory.
    Tracking = 1,
    /// The inner pressure loop tracks an identification multi-sine (Data 1 or Data 2).
    Excitation = 2,
    /// Relay auto-tuning of the PID.
    Relay = 3,
    /// One run of the valve bench (`frsba_control::BenchRun`): the chamber brought to the run's
    /// start pressure on the measured pressure, held, then one valve at a fixed duty.
    Bench = 4,
    /// The reachability staircase: the inner pressure loop holding each level in turn.
    Staircase = 5,
}

/// Which controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ControllerCode {
    Pid = 1,
    Smc = 2,
    Arc = 3,
}

/// A code on the wire that names no variant of its enum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} code {code}")]
pub struct UnknownCode {
    pub what: &'static str,
    pub code: u8,
}

impl TryFrom<u8> for EpisodeKind {
    type Error = UnknownCode;
    fn try_from(code: u8) -> Result<Self, UnknownCode> {
        [
            Self::Idle,
            Self::Tracking,
            Self::Excitation,
            Self::Relay,
            Self::Bench,
            Self::Staircase,
        ]
        .into_iter()
        .find(|k| *k as u8 == code)
        .ok_or(UnknownCode {
            what: "episode kind",
            code,
        })
    }
}

impl TryFrom<u8> for ControllerCode {
    type Error = UnknownCode;
    fn try_from(code: u8) -> Result<Self, UnknownCode> {
        [Self::Pid, Self::Smc, Self::Arc]
            .into_iter()
            .find(|c| *c as u8 == code)
            .ok_or(UnknownCode {
                what: "controller",
                code,
            })
    }
}

impl From<EpisodeKind> for u8 {
    fn from(k: EpisodeKind) -> u8 {
        k as u8
    }
}

impl From<ControllerCode> for u8 {
    fn from(c: ControllerCode) -> u8 {
        c as u8
    }
}

/// The controller's plant model, inline (as `frsba_control::ControllerModel`).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::ModelWire")]
#[repr(C)]
pub struct ModelWire {
    pub gamma_nominal: [f64; 5],
    pub gamma_min: [f64; 5],
    pub gamma_max: [f64; 5],
    pub offset_deg: f64,
    pub udz: f64,
    pub u_min: f64,
    pub u_sat: f64,
    /// κ̂ = R·T·Cf·Av/(Sp·V) of the charging valve, kPa·m²/kg.
    pub charge_kappa_kpa_m2_kg: f64,
    /// κ̂ of the exhaust valve, kPa·m²/kg.
    pub exhaust_kappa_kpa_m2_kg: f64,
    pub temperature_k: f64,
}

/// An episode: every service resets and runs it from sample 0.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::EpisodeSample")]
#[repr(C)]
pub struct EpisodeSample {
    pub header: Header,
    /// Sensor-noise seed of the simulated plant.
    pub seed: u64,
    /// Control samples to run.
    pub n_samples: u64,
    pub model: ModelWire,
    /// PID gains (% duty, deg, s) when the controller is PID.
    pub pid_gains: [f64; 3],
    /// Trajectory name, NUL-padded ASCII.
    pub trajectory: [u8; 16],
    /// [`EpisodeKind`] as u8.
    pub kind: u8,
    /// [`ControllerCode`] as u8.
    pub controller: u8,
    /// Excitation: 1 = Data 1, 2 = Data 2 (the multi-sines of `study.toml`).
    pub signal: u8,
    /// Bench: the valve under test, 0 charging, 1 exhaust.
    pub bench_valve: u8,
    #[serde(skip)]
    pub _pad: [u8; 4],
    /// Excitation: samples the loop holds the signal's initial value before the record.
    pub precharge_samples: u64,
    /// 0 = lockstep (simulated time), 1 = real time (200 Hz paced by CLOCK_MONOTONIC).
    pub clock: u8,
    #[serde(skip)]
    pub _pad2: [u8; 7],
    /// Real time: CLOCK_MONOTONIC of sample 0, ns.
    pub start_ns: u64,
    /// Excitation: `[min, max]` of the multi-sine, kPa gauge (where the study placed it);
    /// `[0, 0]`: study.toml's `min`/`max` of the record.
    pub signal_range_kpa: [f64; 2],
    /// Bench: the chamber pressure the run starts from, kPa gauge.
    pub bench_start_kpa: f64,
    /// Bench: the fixed duty of the run, 0..=1.
    pub bench_duty: f64,
    /// Bench: the run ends once the reading has moved this far from its start, kPa.
    pub bench_span_kpa: f64,
    /// Bench: samples both valves stay closed once the start pressure is reached.
    pub bench_hold_samples: u64,
    /// Bench: samples between two samples on a carrier edge.
    pub bench_period_samples: u64,
    /// Bench: the run ends after at most this many blocks of `bench_period_samples`.
    pub bench_max_blocks: u64,
    /// Bench: the reach phase gives up after this many samples.
    pub bench_reach_timeout_samples: u64,
    /// Staircase: pressure between two levels, kPa (level i is i · step).
    pub staircase_step_kpa: f64,
    /// Staircase: number of levels (0, step, …, (levels − 1) · step).
    pub staircase_levels: u64,
    /// Staircase: samples each level is held.
    pub staircase_hold_samples: u64,
}

/// `EpisodeSample::clock` values.
pub const CLOCK_LOCKSTEP: u8 = 0;
pub const CLOCK_REALTIME: u8 = 1;

/// CLOCK_MONOTONIC now, ns.
pub fn monotonic_ns() -> u64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)
        .map(|t| t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
        .unwrap_or(0)
}

impl EpisodeSample {
    /// What the episode runs.
    /// Set the episode's kind (its code on the wire).
    pub fn set_kind(&mut self, kind: EpisodeKind) {
        self.kind = kind.into();
    }

    /// Set the tracking controller (its code on the wire).
    pub fn set_controller(&mut self, code: ControllerCode) {
        self.controller = code.into();
    }

    /// True for an episode of this kind (false for an unknown code).
    pub fn is(&self, kind: EpisodeKind) -> bool {
        self.episode_kind() == Ok(kind)
    }

    /// Paced by CLOCK_MONOTONIC ([`CLOCK_REALTIME`]) rather than lockstep.
    pub fn is_realtime(&self) -> bool {
        self.clock == CLOCK_REALTIME
    }

    pub fn episode_kind(&self) -> Result<EpisodeKind, UnknownCode> {
        EpisodeKind::try_from(self.kind)
    }

    /// The controller a tracking episode names.
    pub fn controller_code(&self) -> Result<ControllerCode, UnknownCode> {
        ControllerCode::try_from(self.controller)
    }

    /// The trajectory name as text.
    pub fn trajectory_name(&self) -> &str {
        let end = self.trajectory.iter().position(|&b| b == 0).unwrap_or(16);
        core::str::from_utf8(&self.trajectory[..end]).unwrap_or("")
    }

    /// Store a trajectory name (at most 16 bytes; longer names are cut).
    pub fn set_trajectory_name(&mut self, name: &str) {
        self.trajectory = [0; 16];
        for (slot, b) in self.trajectory.iter_mut().zip(name.bytes()) {
            *slot = b;
        }
    }
}

/// An emergency stop (`frsba stop`): every valve driver that gets it closes both valves at
/// once and keeps them closed, whatever the controller sends, until it is restarted; on a
/// bridge rig it also sends the board a STOP. `header.source_pid` is the requester's.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("frsba::StopSample")]
#[repr(C)]
pub struct StopSample {
    pub header: Header,
    /// Why, UTF-8, NUL-padded (for the driver's log line).
    #[serde(with = "nul_text")]
    pub reason: [u8; 64],
}

impl Default for StopSample {
    fn default() -> Self {
        Self {
            header: Header::default(),
            reason: [0; 64],
        }
    }
}

impl StopSample {
    /// A stop request saying `reason` (cut at 64 bytes, on a character boundary).
    pub fn new(reason: &str) -> Self {
        let mut s = Self::default();
        nul_text::fill(&mut s.reason, reason);
        s
    }

    /// The reason as text.
    pub fn reason(&self) -> &str {
        nul_text::as_str(&self.reason)
    }
}

const _: () = {
    assert!(core::mem::size_of::<Header>() == 48);
    assert!(core::mem::size_of::<StopSample>() == 112);
    assert!(core::mem::size_of::<RawSample>() == 64);
    assert!(core::mem::size_of::<TruthSample>() == 112);
    assert!(core::mem::size_of::<MeasurementSample>() == 88);
    assert!(core::mem::size_of::<CommandSample>() == 176);
    assert!(core::mem::size_of::<CoilSample>() == 240);
    assert!(core::mem::size_of::<ModelWire>() == 176);
    assert!(core::mem::size_of::<EpisodeSample>() == 408);
    assert!(core::mem::size_of::<FitSample>() == 96);
    assert!(core::mem::size_of::<LogSample>() == 536);
};

/// A message of a topic: every one starts with a [`Header`].
pub trait WireSample:
    core::fmt::Debug + Copy + ZeroCopySend + Serialize + for<'de> Deserialize<'de> + 'static
{
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! wire_sample {
    ($($t:ty),*) => {$(
        impl WireSample for $t {
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
        }
    )*};
}

wire_sample!(
    RawSample,
    TruthSample,
    MeasurementSample,
    CommandSample,
    CoilSample,
    EpisodeSample,
    FitSample,
    LogSample,
    StopSample
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_converts_back_and_an_unknown_one_is_named() {
        for k in [
            EpisodeKind::Idle,
            EpisodeKind::Tracking,
            EpisodeKind::Excitation,
            EpisodeKind::Relay,
            EpisodeKind::Bench,
            EpisodeKind::Staircase,
        ] {
            assert_eq!(EpisodeKind::try_from(k as u8), Ok(k));
        }
        for c in [
            ControllerCode::Pid,
            ControllerCode::Smc,
            ControllerCode::Arc,
        ] {
            assert_eq!(ControllerCode::try_from(c as u8), Ok(c));
        }
        let e = EpisodeKind::try_from(9).unwrap_err();
        assert_eq!(e.to_string(), "unknown episode kind code 9");
        assert_eq!(
            ControllerCode::try_from(0).unwrap_err().to_string(),
            "unknown controller code 0"
        );
    }
}

#[cfg(test)]
mod log_tests {
    use super::*;

    #[test]
    fn log_text_is_cut_at_a_character_boundary_and_reads_back() {
        let mut s = LogSample::default();
        s.set_name("valve-driver");
        assert_eq!(s.name(), "valve-driver");
        // 'é' is two bytes: a cut in its middle keeps the whole characters before it.
        let long = "é".repeat(LOG_MSG_BYTES);
        s.set_msg(&long);
        assert_eq!(s.msg().len(), LOG_MSG_BYTES);
        assert!(s.msg().chars().all(|c| c == 'é'));
        s.set_msg("short");
        assert_eq!(s.msg(), "short");
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"msg\":\"short\""), "{json}");
        let back: LogSample = serde_json::from_str(&json).unwrap();
        assert_eq!(back, s);
    }
}
