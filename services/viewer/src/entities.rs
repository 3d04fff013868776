//! What the viewer plots: the topics it reads, a sample as it comes in, and the signals of an
//! episode's subtree with their entity paths, units and styles.

use frsba_wire::{
    CoilSample, CommandSample, EpisodeSample, FitSample, Header, MeasurementSample, RawSample,
    TruthSample,
};

/// Where the processes' warnings and errors go (topic `frsba/log`, a Rerun text log):
/// `<ep>/log/<process>` for a line of an episode the viewer shows, else `log/<process>`.
pub const LOG_ROOT: &str = "log";
/// The log topic's name in the stats file and the summary (it is not one of [`Topic::ALL`],
/// the data topics).
pub const LOG_SHORT: &str = "log";

/// The topics, in `frsba_wire::topic::ALL` order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    Episode,
    Raw,
    Truth,
    Measurement,
    Command,
    Coils,
    Fit,
}

impl Topic {
    pub const ALL: [Topic; 7] = [
        Topic::Episode,
        Topic::Raw,
        Topic::Truth,
        Topic::Measurement,
        Topic::Command,
        Topic::Coils,
        Topic::Fit,
    ];

    /// The iceoryx2 service name.
    pub fn name(self) -> &'static str {
        use frsba_wire::topic;
        match self {
            Topic::Episode => topic::EPISODE,
            Topic::Raw => topic::RAW,
            Topic::Truth => topic::TRUTH,
            Topic::Measurement => topic::MEASUREMENT,
            Topic::Command => topic::COMMAND,
            Topic::Coils => topic::COILS,
            Topic::Fit => topic::FIT,
        }
    }

    /// The last part of the name, used in entity paths and the stats file.
    pub fn short(self) -> &'static str {
        match self {
            Topic::Episode => "episode",
            Topic::Raw => "raw",
            Topic::Truth => "truth",
            Topic::Measurement => "measurement",
            Topic::Command => "command",
            Topic::Coils => "coils",
            Topic::Fit => "fit",
        }
    }

    pub(crate) fn index(self) -> usize {
        self as usize
    }
}

/// One received sample of any topic.
#[derive(Debug, Clone, Copy)]
pub enum Incoming {
    Episode(EpisodeSample),
    Raw(RawSample),
    Truth(TruthSample),
    Measurement(MeasurementSample),
    Command(CommandSample),
    Coils(CoilSample),
    Fit(FitSample),
}

impl Incoming {
    pub fn topic(&self) -> Topic {
        match self {
            Incoming::Episode(_) => Topic::Episode,
            Incoming::Raw(_) => Topic::Raw,
            Incoming::Truth(_) => Topic::Truth,
            Incoming::Measurement(_) => Topic::Measurement,
            Incoming::Command(_) => Topic::Command,
            Incoming::Coils(_) => Topic::Coils,
            Incoming::Fit(_) => Topic::Fit,
        }
    }

    pub fn header(&self) -> &Header {
        match self {
            Incoming::Episode(s) => &s.header,
            Incoming::Raw(s) => &s.header,
            Incoming::Truth(s) => &s.header,
            Incoming::Measurement(s) => &s.header,
            Incoming::Command(s) => &s.header,
            Incoming::Coils(s) => &s.header,
            Incoming::Fit(s) => &s.header,
        }
    }
}

/// One plotted quantity of a subtree (its path below the subtree, its legend, its colour).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Signal {
    AngleMeasured,
    AngleReference,
    AngleTrue,
    Error,
    PressureChamber,
    PressureDesired,
    PressureSupply,
    PressureTrue,
    DutyU1,
    DutyU2,
    DutyU1Applied,
    DutyU2Applied,
    Mode,
    SafetyState,
    /// γ̂ᵢ, i = 0..5 (shown as γ̂1..γ̂5).
    GammaEstimate(usize),
    GammaMin(usize),
    GammaMax(usize),
    /// Cumulative samples of the topic lost in this subtree.
    Lost(Topic),
    FitAngleMeasured,
    FitAngleModel,
    FitPressure,
    FitPct,
}

pub(crate) const N_SLOTS: usize = 14 + 3 * 5 + 7 + 4;

impl Signal {
    pub(crate) fn slot(self) -> usize {
        match self {
            Signal::AngleMeasured => 0,
            Signal::AngleReference => 1,
            Signal::AngleTrue => 2,
            Signal::Error => 3,
            Signal::PressureChamber => 4,
            Signal::PressureDesired => 5,
            Signal::PressureSupply => 6,
            Signal::PressureTrue => 7,
            Signal::DutyU1 => 8,
            Signal::DutyU2 => 9,
            Signal::DutyU1Applied => 10,
            Signal::DutyU2Applied => 11,
            Signal::Mode => 12,
            Signal::SafetyState => 13,
            Signal::GammaEstimate(i) => 14 + i.min(4),
            Signal::GammaMin(i) => 19 + i.min(4),
            Signal::GammaMax(i) => 24 + i.min(4),
            Signal::Lost(t) => 29 + t.index(),
            Signal::FitAngleMeasured => 36,
            Signal::FitAngleModel => 37,
            Signal::FitPressure => 38,
            Signal::FitPct => 39,
        }
    }

    /// Path below the subtree.
    pub fn rel_path(self) -> String {
        match self {
            Signal::AngleMeasured | Signal::FitAngleMeasured => "angle/measured".into(),
            Signal::AngleReference => "angle/reference".into(),
            Signal::AngleTrue => "angle/true".into(),
            Signal::Error => "error".into(),
            Signal::PressureChamber => "pressure/chamber".into(),
            Signal::PressureDesired => "pressure/desired".into(),
            Signal::PressureSupply => "pressure/supply".into(),
            Signal::PressureTrue => "pressure/true".into(),
            Signal::DutyU1 => "duty/u1".into(),
            Signal::DutyU2 => "duty/u2".into(),
            Signal::DutyU1Applied => "duty/u1_applied".into(),
            Signal::DutyU2Applied => "duty/u2_applied".into(),
            Signal::Mode => "mode".into(),
            Signal::SafetyState => "valve/safety_state".into(),
            Signal::GammaEstimate(i) => format!("gamma/g{}/estimate", i + 1),
            Signal::GammaMin(i) => format!("gamma/g{}/min", i + 1),
            Signal::GammaMax(i) => format!("gamma/g{}/max", i + 1),
            Signal::Lost(t) => format!("lost/{}", t.short()),
            Signal::FitAngleModel => "angle/model".into(),
            Signal::FitPressure => "pressure/input".into(),
            Signal::FitPct => "fit_pct".into(),
        }
    }

    /// Legend of the series, with its unit.
    pub fn label(self) -> String {
        match self {
            Signal::AngleMeasured | Signal::FitAngleMeasured => "θ measured (deg)".into(),
            Signal::AngleReference => "θd reference (deg)".into(),
            Signal::AngleTrue => "θ true (deg)".into(),
            Signal::Error => "e = θ − θd (deg)".into(),
            Signal::PressureChamber => "p chamber (kPa)".into(),
            Signal::PressureDesired => "pd desired (kPa)".into(),
            Signal::PressureSupply => "ps supply (kPa)".into(),
            Signal::PressureTrue => "p true (kPa)".into(),
            Signal::DutyU1 => "u1 charge, commanded".into(),
            Signal::DutyU2 => "u2 exhaust, commanded".into(),
            Signal::DutyU1Applied => "u1 charge, applied".into(),
            Signal::DutyU2Applied => "u2 exhaust, applied".into(),
            Signal::Mode => "mode (1 charge, 2 exhaust, 3 hold)".into(),
            Signal::SafetyState => "safety (0 ok, 1 watchdog, 2 over-pressure, 3 fault)".into(),
            Signal::GammaEstimate(i) => format!("γ̂{}", i + 1),
            Signal::GammaMin(i) => format!("γ{} min", i + 1),
            Signal::GammaMax(i) => format!("γ{} max", i + 1),
            Signal::Lost(t) => format!("lost {} samples", t.short()),
            Signal::FitAngleModel => "θ model, simulated (deg)".into(),
            Signal::FitPressure => "p input (kPa)".into(),
            Signal::FitPct => "fit (%)".into(),
        }
    }

    /// Series colour (RGB).
    pub fn color(self) -> [u8; 3] {
        const BLUE: [u8; 3] = [31, 119, 180];
        const ORANGE: [u8; 3] = [255, 127, 14];
        const GREEN: [u8; 3] = [44, 160, 44];
        const RED: [u8; 3] = [214, 39, 40];
        const GREY: [u8; 3] = [127, 127, 127];
        const PURPLE: [u8; 3] = [148, 103, 189];
        match self {
            Signal::AngleMeasured | Signal::FitAngleMeasured | Signal::PressureChamber => BLUE,
            Signal::AngleReference | Signal::PressureDesired | Signal::FitAngleModel => ORANGE,
            Signal::AngleTrue | Signal::PressureTrue => GREY,
            Signal::Error | Signal::SafetyState | Signal::Lost(_) => RED,
            Signal::PressureSupply => GREEN,
            Signal::DutyU1 => BLUE,
            Signal::DutyU2 => RED,
            Signal::DutyU1Applied => [120, 170, 230],
            Signal::DutyU2Applied => [240, 130, 130],
            Signal::Mode | Signal::FitPct => PURPLE,
            Signal::GammaEstimate(_) => BLUE,
            Signal::GammaMin(_) | Signal::GammaMax(_) => GREY,
            Signal::FitPressure => GREEN,
        }
    }
}
