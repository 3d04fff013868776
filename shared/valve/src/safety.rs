//! The valve driver's own safety core: which duties may reach the valves.
//!
//! Project rule: *bad input never leaves a valve open, and the safety limits live in the valve
//! driver, not only in the controller.* The controller may crash, hang, be swapped mid-run,
//! publish late or publish garbage; the chamber sensor may fail. [`ValveSafety`] sits between
//! the newest command and the PWM generator and is the last place where that can be caught.
//!
//! # How it is called
//!
//! Once per control period, `step(now_s, command, chamber_kpa)`, with the time the step runs
//! (`now_s`, same clock and time base as the commands' `sample_time_s`), the newest command
//! received since the previous step (or `None`), and the newest chamber pressure (gauge, kPa).
//! The output duties and cut flags go to [`PwmGenerator::window_cut`](crate::PwmGenerator::window_cut).
//! The core reads no clock and allocates nothing, so it runs the same in a unit test, in
//! lockstep simulation (`now_s` = simulated time) and in real time (`now_s` = monotonic time).
//!
//! # Rules, by priority
//!
//! 1. **Fault** — the step's own clock is bad (`now_s` non-finite or earlier than a previous
//!    step), or the chamber pressure is non-finite or below absolute vacuum
//!    ([`MIN_PLAUSIBLE_CHAMBER_KPA`]): both valves closed.
//! 2. **OverPressure** — entered when the chamber rises above `pressure_limit_kpa`, left only
//!    when it falls below `pressure_release_kpa` (hysteresis, so sensor noise at the limit
//!    does not chatter the valves): charging valve closed; exhaust fully open if
//!    `exhaust_on_overpressure`, else it keeps the commanded exhaust duty. A bad pressure
//!    reading leaves this latch as it was.
//! 3. **Watchdog** — no live command: none accepted yet, or the last accepted one is
//!    `watchdog_s` old or older (measured from its `sample_time_s`, not from its arrival, so a
//!    late command cannot extend its own life), or the sequencing was reset: both closed until
//!    a fresh valid command arrives. The expired command is forgotten, it never comes back.
//! 4. **Normal** — the live command's duties pass through. When no fresh command arrived in
//!    this step (lost or rejected), the last accepted one is *held* until the watchdog expires:
//!    with a 5 ms period and a 10 ms watchdog that is at most one extra period, and the valves
//!    are closed two periods after the last command's sample time.
//!
//! A command is **rejected** (counted by [`Reject`] reason and then treated as absent) when it
//! is non-finite, has a duty outside `[0, 1]` beyond [`DUTY_TOLERANCE`], drives both valves at
//! once, has a mode other than 1/2/3 or one that contradicts its duties (mode 1: exhaust 0;
//! mode 2: charge 0; mode 3: both 0), repeats or goes back in sequence, lies in the future, or
//! is older than `max_command_age_s` ("a late sample never yields a stale command"). Commands
//! are checked in that order; the first failing rule names the reason. Every command handed
//! to `step` is either accepted or rejected: `received == accepted + rejected_total()`.
//!
//! # Time comparisons
//!
//! Sample times travel as integer nanoseconds and the driver's tick is `k / sample_hz`, so the
//! same instant may differ by an ulp between the two. Every time comparison therefore allows
//! [`TIME_TOLERANCE_S`] (1 ns): a command exactly one period old is accepted, the watchdog
//! trips when the age reaches `watchdog_s` (not one ulp later), and never before.
//!
//! # Controller swap
//!
//! A new controller restarts its sequence at 0, which the sequence rule would reject. Two ways
//! out, both meant for the service:
//! - give [`Command::source_id`] something that differs between controller instances (a
//!   process or instance id, the episode number): a command from a new source restarts the
//!   sequencing by itself (counted in [`SafetyStats::source_changes`]);
//! - or call [`ValveSafety::reset_sequence`] when the service learns of the swap (the old
//!   controller's dead-node notification, a new publisher, a new episode). It also forgets the
//!   held command, so both valves are closed (state `Watchdog`) until the new controller's
//!   first valid command: a safe state in between.
//!
//! A service must feed one controller at a time: two live sources alternating would each
//! restart the sequencing (a steadily rising `source_changes` shows it). At the start of a new
//! run whose clock restarts, call [`ValveSafety::reset`]; without it the first step of the
//! new run is a clock fault (the driver closes the valves and re-bases its clock).

use frsba_config::{Invalid, Validate, non_negative, positive};
use frsba_physics::{PA_PA, SP};
use serde::{Deserialize, Serialize};

use crate::{CHARGE, EXHAUST};

/// Mode 1: the charging valve is driven, the exhaust is closed.
pub const MODE_CHARGE: u8 = 1;
/// Mode 2: the exhaust valve is driven, the charging valve is closed.
pub const MODE_EXHAUST: u8 = 2;
/// Mode 3: both valves closed.
pub const MODE_HOLD: u8 = 3;

/// Tolerance of every time comparison, s (1 ns: the resolution of wire timestamps).
pub const TIME_TOLERANCE_S: f64 = 1e-9;

/// A duty within this distance outside `[0, 1]` is clamped, not rejected; a duty with
/// `|d| <= DUTY_TOLERANCE` counts as 0 (floating-point dust from the controller's arithmetic).
pub const DUTY_TOLERANCE: f64 = 1e-9;

/// Lowest believable chamber gauge pressure, kPa: absolute vacuum. A reading below it comes
/// from a broken sensor or a broken calibration.
pub const MIN_PLAUSIBLE_CHAMBER_KPA: f64 = -PA_PA / SP;

/// Limits of the safety core (TOML table, e.g. `[safety]` of the valve driver's config).
///
/// Missing fields take their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Chamber gauge pressure above which charging stops, kPa (SPEC §3: 150).
    pub pressure_limit_kpa: f64,
    /// Chamber gauge pressure below which normal operation resumes, kPa (< the limit).
    pub pressure_release_kpa: f64,
    /// Oldest command accepted, measured from its sample time, s (one control period).
    pub max_command_age_s: f64,
    /// Age of the last accepted command at which both valves close, s (two control periods).
    pub watchdog_s: f64,
    /// Open the exhaust fully while over-pressure (else it keeps the commanded exhaust duty).
    pub exhaust_on_overpressure: bool,
}

impl Default for SafetyConfig {
    /// 150 / 140 kPa, 5 ms command age, 10 ms watchdog, vent on over-pressure.
    fn default() -> Self {
        Self {
            pressure_limit_kpa: 150.0,
            pressure_release_kpa: 140.0,
            max_command_age_s: 0.005,
            watchdog_s: 0.010,
            exhaust_on_overpressure: true,
        }
    }
}

/// Longest watchdog accepted, s. At the default plant a fully open charging valve takes the
/// chamber from 0 to 150 kPa in about 0.4 s; a watchdog must be well inside that.
pub const MAX_WATCHDOG_S: f64 = 0.1;

impl Validate for SafetyConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("pressure_limit_kpa", self.pressure_limit_kpa)?;
        positive("pressure_release_kpa", self.pressure_release_kpa)?;
        if self.pressure_release_kpa >= self.pressure_limit_kpa {
            return Err(Invalid::new(
                "pressure_release_kpa",
                self.pressure_release_kpa,
                format!(
                    "must be below pressure_limit_kpa = {} (the hysteresis band)",
                    self.pressure_limit_kpa
                ),
            ));
        }
        non_negative("max_command_age_s", self.max_command_age_s)?;
        positive("watchdog_s", self.watchdog_s)?;
        if self.watchdog_s <= self.max_command_age_s {
            return Err(Invalid::new(
                "watchdog_s",
                self.watchdog_s,
                format!(
                    "must be longer than max_command_age_s = {} (else an accepted late \
                     command expires at once)",
                    self.max_command_age_s
                ),
            ));
        }
        if self.watchdog_s > MAX_WATCHDOG_S {
            return Err(Invalid::new(
                "watchdog_s",
                self.watchdog_s,
                format!(
                    "must be at most {MAX_WATCHDOG_S} s (the chamber reaches the pressure \
                     limit in about 0.4 s at full charging duty)"
                ),
            ));
        }
        Ok(())
    }
}

/// A controller command as the valve driver receives it (the service maps the wire type).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Who sent it; a change restarts the sequencing (see the module docs).
    pub source_id: u32,
    /// Sequence number, strictly increasing per source.
    pub seq: u64,
    /// Time of the measurement the command answers, s (same clock as `now_s`).
    pub sample_time_s: f64,
    /// Duty per valve in `[0, 1]`: `[charging, exhaust]`.
    pub duty: [f64; 2],
    /// [`MODE_CHARGE`], [`MODE_EXHAUST`] or [`MODE_HOLD`].
    pub mode: u8,
}

/// What the safety core let through, in priority order of the rules.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SafetyState {
    /// The live command's duties pass through.
    Normal = 0,
    /// No live command: both valves closed.
    Watchdog = 1,
    /// Chamber above the limit (until below the release level): charging valve closed.
    OverPressure = 2,
    /// Bad chamber reading or bad clock: both valves closed.
    Fault = 3,
}

impl SafetyState {
    /// The wire code (`CoilSample::safety_state`: 0 normal, 1 watchdog, 2 over-pressure,
    /// 3 fault).
    pub fn code(self) -> u8 {
        self as u8
    }
}

/// Why a command was not accepted.
#[repr(u8)]
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, thiserror::Error,
)]
pub enum Reject {
    #[error("the driver's clock was bad in this step; the command could not be judged")]
    ClockFault = 0,
    #[error("sample time or a duty is not a finite number")]
    NonFinite = 1,
    #[error("a duty lies outside [0, 1]")]
    DutyOutOfRange = 2,
    #[error("both valves commanded open at once")]
    BothValvesOpen = 3,
    #[error("mode is not 1 (charge), 2 (exhaust) or 3 (hold)")]
    UnknownMode = 4,
    #[error("mode contradicts the duties")]
    ModeMismatch = 5,
    #[error("sequence number not newer than the last accepted one")]
    StaleSequence = 6,
    #[error("sample time lies in the future")]
    FromFuture = 7,
    #[error("command older than max_command_age_s")]
    TooOld = 8,
}

impl Reject {
    /// Number of reasons.
    pub const COUNT: usize = 9;
    /// Every reason, in the order of the checks (and of [`SafetyStats::rejected`]).
    pub const ALL: [Reject; Reject::COUNT] = [
        Reject::ClockFault,
        Reject::NonFinite,
        Reject::DutyOutOfRange,
        Reject::BothValvesOpen,
        Reject::UnknownMode,
        Reject::ModeMismatch,
        Reject::StaleSequence,
        Reject::FromFuture,
        Reject::TooOld,
    ];

    /// Position in [`SafetyStats::rejected`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Counters since [`ValveSafety::new`] or [`ValveSafety::reset`], for the service to report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SafetyStats {
    /// Steps run.
    pub steps: u64,
    /// Commands handed to `step`.
    pub received: u64,
    /// Commands accepted.
    pub accepted: u64,
    /// Rejected commands per reason, indexed by [`Reject::index`].
    pub rejected: [u64; Reject::COUNT],
    /// Live commands that expired (not counted: the start, and `reset_sequence`).
    pub watchdog_trips: u64,
    /// Steps in which no fresh command was accepted and the previous one was held.
    pub held_steps: u64,
    /// Entries into over-pressure.
    pub overpressure_trips: u64,
    /// Steps with a non-finite or implausible chamber pressure.
    pub pressure_fault_steps: u64,
    /// Steps with a non-finite `now_s` or one earlier than a previous step.
    pub clock_fault_steps: u64,
    /// Accepted commands whose source differed from the previous accepted one.
    pub source_changes: u64,
}

impl SafetyStats {
    /// Rejections for `reason`.
    pub fn rejected(&self, reason: Reject) -> u64 {
        self.rejected[reason.index()]
    }

    /// All rejections.
    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }
}

/// What the valves may do in this control window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeOutput {
    /// Duty per valve, `[charging, exhaust]`, each in `[0, 1]`, never both > 0.
    pub duty: [f64; 2],
    /// Valves whose closing is imposed by safety: end their pulse now, at the window start
    /// (pass to [`PwmGenerator::window_cut`](crate::PwmGenerator::window_cut)). Both in
    /// `Watchdog` and `Fault`, the charging valve in `OverPressure`, none in `Normal`.
    pub cut: [bool; 2],
    /// Which rule decided.
    pub state: SafetyState,
    /// The command of this step was accepted.
    pub accepted: bool,
    /// Why the command of this step was rejected, if it was.
    pub rejected: Option<Reject>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Live {
    sample_time_s: f64,
    duty: [f64; 2],
}

/// The safety core. See the module docs for the rules.
#[derive(Debug, Clone)]
pub struct ValveSafety {
    cfg: SafetyConfig,
    /// Last accepted `(source_id, seq)`; `None` = any sequence number is accepted next.
    last_seq: Option<(u32, u64)>,
    /// The accepted command currently in force.
    live: Option<Live>,
    /// Latest `now_s` seen (the clock must not go back).
    clock_s: Option<f64>,
    over_pressure: bool,
    state: SafetyState,
    stats: SafetyStats,
}

impl ValveSafety {
    /// A core with both valves closed and no command yet. `cfg` should have passed
    /// [`Validate`]; with an unvalidated config the output invariants still hold.
    pub fn new(cfg: SafetyConfig) -> Self {
        Self {
            cfg,
            last_seq: None,
            live: None,
            clock_s: None,
            over_pressure: false,
            state: SafetyState::Watchdog,
            stats: SafetyStats::default(),
        }
    }

    /// The limits in use.
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// State decided by the last step (`Watchdog` before the first).
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// Counters since `new` or `reset`.
    pub fn stats(&self) -> &SafetyStats {
        &self.stats
    }

    /// Back to the state of `new` (counters cleared): for a new run whose clock restarts.
    pub fn reset(&mut self) {
        *self = Self::new(self.cfg.clone());
    }

    /// Forget the sequencing and the command in force, for a controller swap: the next valid
    /// command is accepted whatever its sequence number, and until it arrives both valves are
    /// closed (state `Watchdog`; not counted as a watchdog trip).
    pub fn reset_sequence(&mut self) {
        self.last_seq = None;
        self.live = None;
    }

    /// One control period: see the module docs for the rules.
    pub fn step(&mut self, now_s: f64, command: Option<&Command>, chamber_kpa: f64) -> SafeOutput {
        self.stats.steps += 1;

        // The step's own clock: finite and not earlier than before. A jump back drops the
        // command in force (its age cannot be judged) and re-bases the clock on `now_s`.
        let clock_ok = now_s.is_finite()
            && self
                .clock_s
                .is_none_or(|last| now_s >= last - TIME_TOLERANCE_S);
        if clock_ok {
            self.clock_s = Some(self.clock_s.map_or(now_s, |last| last.max(now_s)));
        } else {
            self.stats.clock_fault_steps += 1;
            self.live = None;
            if now_s.is_finite() {
                self.clock_s = Some(now_s);
            }
        }

        // Chamber pressure and the over-pressure latch (a bad reading leaves it as it was).
        let pressure_ok = chamber_kpa.is_finite() && chamber_kpa >= MIN_PLAUSIBLE_CHAMBER_KPA;
        if pressure_ok {
            if !self.over_pressure && chamber_kpa > self.cfg.pressure_limit_kpa {
                self.over_pressure = true;
                self.stats.overpressure_trips += 1;
            } else if self.over_pressure && chamber_kpa < self.cfg.pressure_release_kpa {
                self.over_pressure = false;
            }
        } else {
            self.stats.pressure_fault_steps += 1;
        }

        // The command.
        let mut accepted = false;
        let mut rejected = None;
        if let Some(c) = command {
            self.stats.received += 1;
            match self.check(now_s, clock_ok, c) {
                Ok(duty) => {
                    if self.last_seq.is_some_and(|(src, _)| src != c.source_id) {
                        self.stats.source_changes += 1;
                    }
                    self.last_seq = Some((c.source_id, c.seq));
                    self.live = Some(Live {
                        sample_time_s: c.sample_time_s,
                        duty,
                    });
                    self.stats.accepted += 1;
                    accepted = true;
                }
                Err(reason) => {
                    self.stats.rejected[reason.index()] += 1;
                    rejected = Some(reason);
                }
            }
        }

        // The watchdog, on the sample time of the command in force.
        if clock_ok && let Some(live) = self.live {
            if now_s - live.sample_time_s >= self.cfg.watchdog_s - TIME_TOLERANCE_S {
                self.live = None;
                self.stats.watchdog_trips += 1;
            } else if !accepted {
                self.stats.held_steps += 1;
            }
        }

        // The output, by priority.
        let (duty, cut, state) = if !clock_ok || !pressure_ok {
            ([0.0; 2], [true; 2], SafetyState::Fault)
        } else if self.over_pressure {
            let exhaust = if self.cfg.exhaust_on_overpressure {
                1.0
            } else {
                self.live.map_or(0.0, |l| l.duty[EXHAUST])
            };
            let mut duty = [0.0; 2];
            duty[EXHAUST] = exhaust;
            let mut cut = [false; 2];
            cut[CHARGE] = true;
            (duty, cut, SafetyState::OverPressure)
        } else if let Some(live) = self.live {
            (live.duty, [false; 2], SafetyState::Normal)
        } else {
            ([0.0; 2], [true; 2], SafetyState::Watchdog)
        };
        self.state = state;
        SafeOutput {
            duty,
            cut,
            state,
            accepted,
            rejected,
        }
    }

    /// Validate `c` against every rule; on success the duties to apply (dust snapped to 0,
    /// tolerance overshoot clamped to 1).
    fn check(&self, now_s: f64, clock_ok: bool, c: &Command) -> Result<[f64; 2], Reject> {
        if !clock_ok {
            return Err(Reject::ClockFault);
        }
        if !(c.sample_time_s.is_finite() && c.duty.iter().all(|d| d.is_finite())) {
            return Err(Reject::NonFinite);
        }
        let mut duty = [0.0; 2];
        for (out, &d) in duty.iter_mut().zip(&c.duty) {
            if !(-DUTY_TOLERANCE..=1.0 + DUTY_TOLERANCE).contains(&d) {
                return Err(Reject::DutyOutOfRange);
            }
            *out = if d.abs() <= DUTY_TOLERANCE {
                0.0
            } else {
                d.min(1.0)
            };
        }
        let open = [duty[CHARGE] > 0.0, duty[EXHAUST] > 0.0];
        if open[CHARGE] && open[EXHAUST] {
            return Err(Reject::BothValvesOpen);
        }
        let consistent = match c.mode {
            MODE_CHARGE => !open[EXHAUST],
            MODE_EXHAUST => !open[CHARGE],
            MODE_HOLD => !open[CHARGE] && !open[EXHAUST],
            _ => return Err(Reject::UnknownMode),
        };
        if !consistent {
            return Err(Reject::ModeMismatch);
        }
        if let Some((src, seq)) = self.last_seq
            && src == c.source_id
            && c.seq <= seq
        {
            return Err(Reject::StaleSequence);
        }
        let age_s = now_s - c.sample_time_s;
        if age_s < -TIME_TOLERANCE_S {
            return Err(Reject::FromFuture);
        }
        if age_s > self.cfg.max_command_age_s + TIME_TOLERANCE_S {
            return Err(Reject::TooOld);
        }
        Ok(duty)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{PwmGenerator, sanitize_duty};
    use proptest::prelude::*;
    use std::path::Path;

    const PERIOD_S: f64 = 0.005;
    const SAMPLE_HZ: f64 = 200.0;

    /// Start of control sample `k`, the way the driver's tick computes it.
    fn t(k: u64) -> f64 {
        k as f64 / SAMPLE_HZ
    }

    fn cmd(seq: u64, sample_time_s: f64, duty: [f64; 2], mode: u8) -> Command {
        Command {
            source_id: 7,
            seq,
            sample_time_s,
            duty,
            mode,
        }
    }

    fn charge(seq: u64, sample_time_s: f64, d: f64) -> Command {
        cmd(seq, sample_time_s, [d, 0.0], MODE_CHARGE)
    }

    fn safety() -> ValveSafety {
        ValveSafety::new(SafetyConfig::default())
    }

    // ---- configuration ----

    #[test]
    fn default_config_is_valid_and_as_specified() {
        let cfg = SafetyConfig::default();
        cfg.validate().unwrap();
        assert_eq!(cfg.pressure_limit_kpa, 150.0);
        assert_eq!(cfg.pressure_release_kpa, 140.0);
        assert_eq!(cfg.max_command_age_s, 0.005);
        assert_eq!(cfg.watchdog_s, 0.010);
        assert!(cfg.exhaust_on_overpressure);
    }

    #[test]
    fn config_parses_from_toml_and_rejects_unknown_fields() {
        #[derive(Debug, Deserialize)]
        #[serde(deny_unknown_fields)]
        struct File {
            safety: SafetyConfig,
        }
        impl Validate for File {
            fn validate(&self) -> Result<(), Invalid> {
                self.safety.validate().map_err(|e| e.within("safety"))
            }
        }
        let text = "[safety]\npressure_limit_kpa = 120.0\npressure_release_kpa = 110.0\n\
                    exhaust_on_overpressure = false\n";
        let f: File = frsba_config::from_str(text, Path::new("valve.toml")).unwrap();
        assert_eq!(f.safety.pressure_limit_kpa, 120.0);
        assert_eq!(f.safety.pressure_release_kpa, 110.0);
        assert!(!f.safety.exhaust_on_overpressure);
        assert_eq!(f.safety.watchdog_s, 0.010, "missing fields take defaults");

        let typo = "[safety]\nwatchdog_ms = 10\n";
        let err = frsba_config::from_str::<File>(typo, Path::new("valve.toml")).unwrap_err();
        assert!(err.to_string().contains("watchdog_ms"), "{err}");

        let bad = "[safety]\npressure_release_kpa = 150.0\n";
        let err = frsba_config::from_str::<File>(bad, Path::new("valve.toml")).unwrap_err();
        assert_eq!(
            err.to_string(),
            "valve.toml: field `safety.pressure_release_kpa` = 150: must be below \
             pressure_limit_kpa = 150 (the hysteresis band)"
        );
    }

    #[test]
    fn config_validation_names_each_bad_field() {
        let field_of = |cfg: SafetyConfig| cfg.validate().unwrap_err().field;
        let base = SafetyConfig::default();
        assert_eq!(
            field_of(SafetyConfig {
                pressure_limit_kpa: f64::NAN,
                ..base.clone()
            }),
            "pressure_limit_kpa"
        );
        assert_eq!(
            field_of(SafetyConfig {
                pressure_release_kpa: 0.0,
                ..base.clone()
            }),
            "pressure_release_kpa"
        );
        assert_eq!(
            field_of(SafetyConfig {
                pressure_release_kpa: 151.0,
                ..base.clone()
            }),
            "pressure_release_kpa"
        );
        assert_eq!(
            field_of(SafetyConfig {
                max_command_age_s: -0.001,
                ..base.clone()
            }),
            "max_command_age_s"
        );
        assert_eq!(
            field_of(SafetyConfig {
                watchdog_s: 0.005,
                ..base.clone()
            }),
            "watchdog_s"
        );
        assert_eq!(
            field_of(SafetyConfig {
                watchdog_s: 0.2,
                ..base.clone()
            }),
            "watchdog_s"
        );
        // Lockstep may demand age 0 exactly.
        SafetyConfig {
            max_command_age_s: 0.0,
            ..base
        }
        .validate()
        .unwrap();
    }

    // ---- normal operation ----

    #[test]
    fn starts_closed_then_passes_a_valid_command_through() {
        let mut s = safety();
        assert_eq!(s.state(), SafetyState::Watchdog);
        let out = s.step(t(0), None, 0.0);
        assert_eq!(out.duty, [0.0, 0.0]);
        assert_eq!(out.state, SafetyState::Watchdog);
        assert_eq!(s.stats().watchdog_trips, 0, "the start is not a trip");

        let out = s.step(t(1), Some(&charge(1, t(1), 0.42)), 20.0);
        assert_eq!(out.duty, [0.42, 0.0]);
        assert_eq!(out.cut, [false, false]);
        assert_eq!(out.state, SafetyState::Normal);
        assert!(out.accepted);
        assert_eq!(out.rejected, None);

        let out = s.step(t(2), Some(&cmd(2, t(2), [0.0, 0.7], MODE_EXHAUST)), 20.0);
        assert_eq!(out.duty, [0.0, 0.7]);
        let out = s.step(t(3), Some(&cmd(3, t(3), [0.0, 0.0], MODE_HOLD)), 20.0);
        assert_eq!(out.duty, [0.0, 0.0]);
        assert_eq!(out.state, SafetyState::Normal);
        // Mode 1 with duty 0 (minimum-pulse rule) is consistent.
        let out = s.step(t(4), Some(&charge(4, t(4), 0.0)), 20.0);
        assert!(out.accepted);
        assert_eq!(s.stats().accepted, 4);
        assert_eq!(s.stats().steps, 5);
    }

    #[test]
    fn duty_dust_is_snapped_and_tiny_overshoot_clamped() {
        let mut s = safety();
        let out = s.step(t(0), Some(&charge(0, t(0), 1.0 + 5e-10)), 0.0);
        assert!(out.accepted);
        assert_eq!(out.duty, [1.0, 0.0]);
        // Exhaust dust of 1e-12 in mode 1 is not "both open".
        let out = s.step(t(1), Some(&cmd(1, t(1), [0.5, 1e-12], MODE_CHARGE)), 0.0);
        assert!(out.accepted);
        assert_eq!(out.duty, [0.5, 0.0]);
        let out = s.step(t(2), Some(&cmd(2, t(2), [-5e-10, 0.3], MODE_EXHAUST)), 0.0);
        assert!(out.accepted);
        assert_eq!(out.duty, [0.0, 0.3]);
    }

    // ---- rejections ----

    #[test]
    fn every_rejection_reason_is_detected_and_counted() {
        let cases: [(Command, Reject); 10] = [
            (charge(5, f64::NAN, 0.5), Reject::NonFinite),
            (charge(5, t(10), f64::INFINITY), Reject::NonFinite),
            (charge(5, t(10), 1.01), Reject::DutyOutOfRange),
            (
                cmd(5, t(10), [0.0, -0.01], MODE_HOLD),
                Reject::DutyOutOfRange,
            ),
            (
                cmd(5, t(10), [0.2, 0.3], MODE_CHARGE),
                Reject::BothValvesOpen,
            ),
            (cmd(5, t(10), [0.2, 0.0], 0), Reject::UnknownMode),
            (
                cmd(5, t(10), [0.2, 0.0], MODE_EXHAUST),
                Reject::ModeMismatch,
            ),
            (cmd(5, t(10), [0.2, 0.0], MODE_HOLD), Reject::ModeMismatch),
            (charge(5, t(11), 0.5), Reject::FromFuture),
            (charge(5, t(8), 0.5), Reject::TooOld),
        ];
        for (c, reason) in cases {
            let mut s = safety();
            let first = s.step(t(9), Some(&charge(4, t(9), 0.3)), 0.0);
            assert!(first.accepted);
            let out = s.step(t(10), Some(&c), 0.0);
            assert_eq!(out.rejected, Some(reason), "{c:?}");
            assert!(!out.accepted);
            // Treated as absent: the previous command is held.
            assert_eq!(out.duty, [0.3, 0.0], "{c:?}");
            assert_eq!(out.state, SafetyState::Normal);
            assert_eq!(s.stats().rejected(reason), 1);
            assert_eq!(s.stats().rejected_total(), 1);
            assert_eq!(s.stats().held_steps, 1);
        }
    }

    #[test]
    fn sequence_must_increase_per_source() {
        let mut s = safety();
        assert!(s.step(t(0), Some(&charge(10, t(0), 0.2)), 0.0).accepted);
        let out = s.step(t(1), Some(&charge(10, t(1), 0.9)), 0.0);
        assert_eq!(out.rejected, Some(Reject::StaleSequence));
        assert_eq!(out.duty, [0.2, 0.0]);
        let out = s.step(t(1), Some(&charge(9, t(1), 0.9)), 0.0);
        assert_eq!(out.rejected, Some(Reject::StaleSequence));
        // Gaps are fine.
        assert!(s.step(t(2), Some(&charge(25, t(2), 0.9)), 0.0).accepted);
        assert_eq!(s.stats().rejected(Reject::StaleSequence), 2);
    }

    #[test]
    fn a_command_exactly_one_period_old_is_accepted_and_older_rejected() {
        for k in [0u64, 1, 7, 199, 12_345, 3_600 * 200 + 17] {
            let mut s = safety();
            // The driver's tick is (k+1)/200; the sample time comes as integer nanoseconds
            // (5 ms = 5_000_000 ns per sample), the way the wire carries it.
            let sample_time_s = (k * 5_000_000) as f64 * 1e-9;
            let now_s = t(k + 1);
            let out = s.step(now_s, Some(&charge(k, sample_time_s, 0.5)), 0.0);
            assert!(out.accepted, "k = {k}: {:?}", out.rejected);
            assert_eq!(out.duty, [0.5, 0.0]);
            // One microsecond older than a period: rejected.
            let out = s.step(now_s, Some(&charge(k + 1, sample_time_s - 1e-6, 0.5)), 0.0);
            assert_eq!(out.rejected, Some(Reject::TooOld), "k = {k}");
            // Two periods old: rejected.
            let out = s.step(t(k + 2), Some(&charge(k + 2, t(k), 0.5)), 0.0);
            assert_eq!(out.rejected, Some(Reject::TooOld), "k = {k}");
        }
        // With sample time == now (lockstep) and max age 0 the command is accepted.
        let mut s = ValveSafety::new(SafetyConfig {
            max_command_age_s: 0.0,
            ..SafetyConfig::default()
        });
        assert!(s.step(t(3), Some(&charge(3, t(3), 0.5)), 0.0).accepted);
        assert_eq!(
            s.step(t(4), Some(&charge(4, t(3), 0.5)), 0.0).rejected,
            Some(Reject::TooOld)
        );
    }

    // ---- watchdog ----

    #[test]
    fn watchdog_closes_two_periods_after_the_last_command_and_never_earlier() {
        for k in [0u64, 3, 999, 720_017] {
            let mut s = safety();
            let out = s.step(t(k), Some(&charge(k, t(k), 0.8)), 50.0);
            assert_eq!(out.state, SafetyState::Normal);
            // One period later, nothing new: held.
            let out = s.step(t(k + 1), None, 50.0);
            assert_eq!(out.state, SafetyState::Normal, "k = {k}");
            assert_eq!(out.duty, [0.8, 0.0]);
            // Just before watchdog_s (a step off the tick): still held.
            let out = s.step(t(k) + 0.0099, None, 50.0);
            assert_eq!(out.state, SafetyState::Normal, "k = {k}");
            // Two periods = watchdog_s exactly: closed, and the pulse is cut.
            let out = s.step(t(k + 2), None, 50.0);
            assert_eq!(out.state, SafetyState::Watchdog, "k = {k}");
            assert_eq!(out.duty, [0.0, 0.0]);
            assert_eq!(out.cut, [true, true]);
            assert_eq!(s.stats().watchdog_trips, 1);
            // Stays closed, one trip only.
            for j in 3..10 {
                let out = s.step(t(k + j), None, 50.0);
                assert_eq!(out.state, SafetyState::Watchdog);
                assert_eq!(out.duty, [0.0, 0.0]);
            }
            assert_eq!(s.stats().watchdog_trips, 1);
            assert_eq!(s.stats().held_steps, 2);
            // A fresh valid command brings it back.
            let out = s.step(t(k + 10), Some(&charge(k + 10, t(k + 10), 0.3)), 50.0);
            assert_eq!(out.state, SafetyState::Normal);
            assert_eq!(out.duty, [0.3, 0.0]);
        }
    }

    #[test]
    fn watchdog_counts_from_the_sample_time_not_the_arrival() {
        let mut s = safety();
        // Accepted one period late: it has only one period of life left.
        assert!(s.step(t(5), Some(&charge(4, t(4), 0.6)), 0.0).accepted);
        let out = s.step(t(6), None, 0.0);
        assert_eq!(out.state, SafetyState::Watchdog);
        // Rejected commands do not feed the watchdog.
        let mut s = safety();
        assert!(s.step(t(0), Some(&charge(0, t(0), 0.6)), 0.0).accepted);
        assert!(!s.step(t(1), Some(&charge(1, t(1), 2.0)), 0.0).accepted);
        let out = s.step(t(2), Some(&charge(2, t(2), f64::NAN)), 0.0);
        assert_eq!(out.state, SafetyState::Watchdog);
        assert_eq!(out.duty, [0.0, 0.0]);
    }

    #[test]
    fn an_expired_command_never_comes_back() {
        let mut s = safety();
        s.step(t(0), Some(&charge(0, t(0), 0.6)), 0.0);
        s.step(t(2), None, 0.0);
        // A late duplicate cannot revive it, and a stale newer one is still too old.
        let out = s.step(t(3), Some(&charge(0, t(0), 0.6)), 0.0);
        assert_eq!(out.rejected, Some(Reject::StaleSequence));
        let out = s.step(t(3), Some(&charge(1, t(1), 0.6)), 0.0);
        assert_eq!(out.rejected, Some(Reject::TooOld));
        assert_eq!(out.state, SafetyState::Watchdog);
    }

    // ---- pressure ----

    #[test]
    fn overpressure_has_hysteresis_and_vents() {
        let mut s = safety();
        let mut seq = 0;
        let mut run = |s: &mut ValveSafety, k: u64, kpa: f64| {
            seq += 1;
            s.step(t(k), Some(&charge(seq, t(k), 0.7)), kpa)
        };
        assert_eq!(
            run(&mut s, 0, 150.0).state,
            SafetyState::Normal,
            "at the limit"
        );
        let out = run(&mut s, 1, 150.01);
        assert_eq!(out.state, SafetyState::OverPressure);
        assert_eq!(out.duty, [0.0, 1.0]);
        assert_eq!(out.cut, [true, false]);
        assert!(
            out.accepted,
            "the command is still accepted (the controller is alive)"
        );
        // Between release and limit: stays over-pressure.
        for (k, kpa) in [(2, 145.0), (3, 140.5), (4, 140.0)] {
            let out = run(&mut s, k, kpa);
            assert_eq!(out.state, SafetyState::OverPressure, "{kpa} kPa");
            assert_eq!(out.duty, [0.0, 1.0]);
        }
        let out = run(&mut s, 5, 139.99);
        assert_eq!(out.state, SafetyState::Normal);
        assert_eq!(out.duty, [0.7, 0.0]);
        // Back up to 145: below the limit, normal.
        assert_eq!(run(&mut s, 6, 145.0).state, SafetyState::Normal);
        assert_eq!(s.stats().overpressure_trips, 1);
        // Over-pressure wins over the watchdog, and vents with no controller.
        let out = s.step(t(20), None, 160.0);
        assert_eq!(out.state, SafetyState::OverPressure);
        assert_eq!(out.duty, [0.0, 1.0]);
        assert_eq!(s.stats().overpressure_trips, 2);
    }

    #[test]
    fn overpressure_without_venting_keeps_the_commanded_exhaust() {
        let mut s = ValveSafety::new(SafetyConfig {
            exhaust_on_overpressure: false,
            ..SafetyConfig::default()
        });
        let out = s.step(t(0), Some(&charge(0, t(0), 0.7)), 155.0);
        assert_eq!(out.state, SafetyState::OverPressure);
        assert_eq!(out.duty, [0.0, 0.0]);
        let out = s.step(t(1), Some(&cmd(1, t(1), [0.0, 0.4], MODE_EXHAUST)), 155.0);
        assert_eq!(out.duty, [0.0, 0.4]);
        assert_eq!(out.cut, [true, false]);
        // Watchdog under over-pressure: exhaust closed too.
        let out = s.step(t(3), None, 155.0);
        assert_eq!(out.state, SafetyState::OverPressure);
        assert_eq!(out.duty, [0.0, 0.0]);
    }

    #[test]
    fn bad_pressure_reading_closes_both_valves() {
        for bad in [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            MIN_PLAUSIBLE_CHAMBER_KPA - 0.1,
        ] {
            let mut s = safety();
            // Even while over-pressure with venting configured.
            let out = s.step(t(0), Some(&cmd(0, t(0), [0.0, 0.5], MODE_EXHAUST)), 200.0);
            assert_eq!(out.state, SafetyState::OverPressure);
            let out = s.step(t(1), Some(&cmd(1, t(1), [0.0, 0.5], MODE_EXHAUST)), bad);
            assert_eq!(out.state, SafetyState::Fault, "{bad}");
            assert_eq!(out.duty, [0.0, 0.0]);
            assert_eq!(out.cut, [true, true]);
            assert!(
                out.accepted,
                "the controller is fine; only the reading is bad"
            );
            assert_eq!(s.stats().pressure_fault_steps, 1);
            // The bad reading did not clear the latch: 145 kPa is still over-pressure.
            let out = s.step(t(2), Some(&cmd(2, t(2), [0.0, 0.5], MODE_EXHAUST)), 145.0);
            assert_eq!(out.state, SafetyState::OverPressure);
            let out = s.step(t(3), Some(&cmd(3, t(3), [0.0, 0.5], MODE_EXHAUST)), 100.0);
            assert_eq!(out.state, SafetyState::Normal);
            assert_eq!(out.duty, [0.0, 0.5]);
        }
        // Slightly negative gauge readings (sensor noise) are fine.
        let mut s = safety();
        let out = s.step(t(0), Some(&charge(0, t(0), 0.5)), -0.4);
        assert_eq!(out.state, SafetyState::Normal);
    }

    // ---- clock ----

    #[test]
    fn bad_clock_is_a_fault_and_drops_the_command_in_force() {
        let mut s = safety();
        s.step(t(100), Some(&charge(100, t(100), 0.5)), 0.0);
        let out = s.step(f64::NAN, Some(&charge(101, t(101), 0.5)), 0.0);
        assert_eq!(out.state, SafetyState::Fault);
        assert_eq!(out.rejected, Some(Reject::ClockFault));
        assert_eq!(out.duty, [0.0, 0.0]);
        // The held command is gone: the next step without a command is closed.
        let out = s.step(t(101), None, 0.0);
        assert_eq!(out.state, SafetyState::Watchdog);
        // Time going back (a restarted run without reset): one fault step, then re-based.
        let out = s.step(t(0), Some(&charge(102, t(0), 0.5)), 0.0);
        assert_eq!(out.state, SafetyState::Fault);
        assert_eq!(out.rejected, Some(Reject::ClockFault));
        let out = s.step(t(1), Some(&charge(103, t(1), 0.5)), 0.0);
        assert_eq!(out.state, SafetyState::Normal);
        assert_eq!(s.stats().clock_fault_steps, 2);
        // Jitter within the tolerance is not going back.
        let out = s.step(t(1) - 0.5e-9, Some(&charge(104, t(1) - 0.5e-9, 0.5)), 0.0);
        assert_eq!(out.state, SafetyState::Normal);
        // reset() starts over: counters cleared, clock forgotten.
        s.reset();
        assert_eq!(*s.stats(), SafetyStats::default());
        let out = s.step(t(0), Some(&charge(0, t(0), 0.5)), 0.0);
        assert_eq!(out.state, SafetyState::Normal);
    }

    // ---- controller swap ----

    #[test]
    fn a_new_source_restarts_the_sequence() {
        let mut s = safety();
        for k in 0..50 {
            assert!(s.step(t(k), Some(&charge(k, t(k), 0.4)), 0.0).accepted);
        }
        // Controller A dies; the driver closes two periods after its last command.
        assert_eq!(s.step(t(50), None, 0.0).state, SafetyState::Normal);
        assert_eq!(s.step(t(51), None, 0.0).state, SafetyState::Watchdog);
        // Controller B (another source id) starts at seq 0.
        let b = Command {
            source_id: 8,
            ..cmd(0, t(52), [0.0, 0.2], MODE_EXHAUST)
        };
        let out = s.step(t(52), Some(&b), 0.0);
        assert!(out.accepted);
        assert_eq!(out.duty, [0.0, 0.2]);
        assert_eq!(s.stats().source_changes, 1);
        // ... and from now on B's own sequence counts: a repeat is stale, A's old numbers
        // are accepted again only as a new source change.
        let b_again = Command {
            sample_time_s: t(53),
            ..b
        };
        assert_eq!(
            s.step(t(53), Some(&b_again), 0.0).rejected,
            Some(Reject::StaleSequence)
        );
    }

    #[test]
    fn reset_sequence_accepts_a_restart_and_closes_in_between() {
        let mut s = safety();
        for k in 0..20 {
            s.step(t(k), Some(&charge(k + 1000, t(k), 0.4)), 0.0);
        }
        // Same source id, restarted sequence: rejected without the reset.
        let restart = charge(0, t(20), 0.1);
        assert_eq!(
            s.clone().step(t(20), Some(&restart), 0.0).rejected,
            Some(Reject::StaleSequence)
        );
        s.reset_sequence();
        // In between: both closed at once, not a watchdog trip.
        let out = s.step(t(20), None, 0.0);
        assert_eq!(out.state, SafetyState::Watchdog);
        assert_eq!(out.duty, [0.0, 0.0]);
        assert_eq!(out.cut, [true, true]);
        assert_eq!(s.stats().watchdog_trips, 0);
        let out = s.step(t(21), Some(&charge(0, t(21), 0.1)), 0.0);
        assert!(out.accepted);
        assert_eq!(out.duty, [0.1, 0.0]);
        assert_eq!(s.stats().source_changes, 0);
    }

    // ---- with the PWM generator ----

    #[test]
    fn killed_controller_leaves_both_coils_off_within_two_periods() {
        // The controller commands 0.9 charging every period and dies after sample 29. The
        // 60 Hz pulse latched last would run 15 ms; the cut ends it at the watchdog.
        let mut s = safety();
        let mut pwm = PwmGenerator::new(60.0, SAMPLE_HZ).unwrap();
        let last_k = 29u64;
        let mut schedules = Vec::new();
        for k in 0..60u64 {
            let c = (k <= last_k).then(|| charge(k, t(k), 0.9));
            let out = s.step(t(k), c.as_ref(), 50.0);
            schedules.push(pwm.window_cut(k, out.duty, out.cut));
        }
        // Carrier edge 9 at 150 ms lies in window 30 (after the last command): the held duty
        // re-latches there, so without the cut the coil would be on until 165 ms.
        let deadline_s = t(last_k) + 2.0 * PERIOD_S;
        let mut was_on_after_last = false;
        for s in &schedules {
            for i in 0..50 {
                let time_s = s.t_start_s + (s.t_end_s - s.t_start_s) * (i as f64 + 0.5) / 50.0;
                let on = [s.coil_on_at(CHARGE, time_s), s.coil_on_at(EXHAUST, time_s)];
                if time_s >= deadline_s {
                    assert_eq!(on, [false, false], "t = {time_s}");
                } else if time_s > t(last_k + 1) && on[CHARGE] {
                    was_on_after_last = true;
                }
            }
        }
        assert!(
            was_on_after_last,
            "the test must exercise a pulse in flight"
        );
        assert_eq!(s.stats().watchdog_trips, 1);
    }

    // ---- properties ----

    /// An independent statement of the content rules (not sequence, not watchdog).
    fn content_ok(c: &Command, now_s: f64, cfg: &SafetyConfig) -> bool {
        let finite = c.sample_time_s.is_finite() && c.duty.iter().all(|d| d.is_finite());
        if !finite || !now_s.is_finite() {
            return false;
        }
        let in_range = c.duty.iter().all(|&d| (-1e-9..=1.0 + 1e-9).contains(&d));
        let open = c.duty.map(|d| d > 1e-9);
        let mode_ok = match c.mode {
            1 => !open[1],
            2 => !open[0],
            3 => !open[0] && !open[1],
            _ => false,
        };
        let age = now_s - c.sample_time_s;
        in_range && mode_ok && (-1e-9..=cfg.max_command_age_s + 1e-9).contains(&age)
    }

    #[derive(Debug, Clone)]
    enum Op {
        /// Advance the clock by `dt_s` and step; the command's sample time is `now - age_s`.
        Step {
            dt_s: f64,
            command: Option<(Command, f64)>,
            chamber_kpa: f64,
        },
        ResetSequence,
    }

    fn arb_f64_or_bad(range: std::ops::Range<f64>) -> impl Strategy<Value = f64> {
        prop_oneof![
            8 => range,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
        ]
    }

    fn arb_duty() -> impl Strategy<Value = f64> {
        prop_oneof![
            3 => Just(0.0),
            4 => 0.0f64..=1.0,
            1 => Just(1.0),
            1 => -0.5f64..1.5,
            1 => Just(1e-12),
            1 => Just(f64::NAN),
        ]
    }

    fn arb_command() -> impl Strategy<Value = (Command, f64)> {
        // The sample time is given as an age relative to the step's now.
        (
            0u32..3,
            0u64..40,
            prop_oneof![
                4 => 0.0f64..0.006,
                1 => -0.002f64..0.03,
                1 => Just(0.005),
                1 => Just(f64::NAN),
            ],
            [arb_duty(), arb_duty()],
            0u8..5,
        )
            .prop_map(|(source_id, seq, age_s, duty, mode)| {
                (
                    Command {
                        source_id,
                        seq,
                        sample_time_s: 0.0,
                        duty,
                        mode,
                    },
                    age_s,
                )
            })
    }

    fn arb_op() -> impl Strategy<Value = Op> {
        prop_oneof![
            30 => (
                prop_oneof![
                    8 => Just(PERIOD_S),
                    2 => 0.0f64..0.02,
                    1 => Just(f64::NAN),
                    1 => -0.02f64..0.0,
                ],
                proptest::option::weighted(0.7, arb_command()),
                arb_f64_or_bad(-120.0..200.0),
            )
                .prop_map(|(dt_s, command, chamber_kpa)| Op::Step {
                    dt_s,
                    command,
                    chamber_kpa,
                }),
            1 => Just(Op::ResetSequence),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn outputs_are_always_safe(
            ops in proptest::collection::vec(arb_op(), 1..200),
            exhaust_on_overpressure in any::<bool>(),
        ) {
            let cfg = SafetyConfig { exhaust_on_overpressure, ..SafetyConfig::default() };
            let mut s = ValveSafety::new(cfg.clone());
            let mut clock_s = 1.0;
            let mut last_accepted_time_s: Option<f64> = None;
            for op in ops {
                let (dt_s, command, chamber_kpa) = match op {
                    Op::ResetSequence => {
                        s.reset_sequence();
                        continue;
                    }
                    Op::Step { dt_s, command, chamber_kpa } => (dt_s, command, chamber_kpa),
                };
                let now_s = if dt_s.is_finite() {
                    clock_s += dt_s;
                    clock_s
                } else {
                    f64::NAN
                };
                let command = command.map(|(c, age_s)| Command {
                    sample_time_s: now_s - age_s,
                    ..c
                });
                let out = s.step(now_s, command.as_ref(), chamber_kpa);

                // Duties in [0, 1], finite, never both open.
                for d in out.duty {
                    prop_assert!(d.is_finite() && (0.0..=1.0).contains(&d), "{:?}", out);
                }
                prop_assert!(!(out.duty[0] > 0.0 && out.duty[1] > 0.0), "{:?}", out);
                prop_assert!(out.accepted != out.rejected.is_some() || command.is_none());
                prop_assert!(command.is_some() || (!out.accepted && out.rejected.is_none()));

                if let Some(c) = &command {
                    if out.accepted {
                        prop_assert!(content_ok(c, now_s, &cfg), "accepted {:?} at {}", c, now_s);
                        last_accepted_time_s = Some(c.sample_time_s);
                        if out.state == SafetyState::Normal {
                            prop_assert_eq!(out.duty, c.duty.map(|d| {
                                if d.abs() <= DUTY_TOLERANCE { 0.0 } else { sanitize_duty(d) }
                            }));
                        }
                    } else if content_ok(c, now_s, &cfg) {
                        // A content-valid command may only fail on sequencing or the clock.
                        prop_assert!(matches!(
                            out.rejected,
                            Some(Reject::StaleSequence) | Some(Reject::ClockFault)
                        ), "{:?} rejected {:?}", c, out.rejected);
                    }
                }

                // Stale (or never) accepted command: closed, except the configured vent.
                let stale = match last_accepted_time_s {
                    None => true,
                    Some(t_a) => now_s.is_finite() && now_s - t_a > cfg.watchdog_s,
                };
                if stale {
                    prop_assert_eq!(out.duty[0], 0.0);
                    if out.state == SafetyState::OverPressure && exhaust_on_overpressure {
                        prop_assert_eq!(out.duty[1], 1.0);
                    } else {
                        prop_assert_eq!(out.duty[1], 0.0, "{:?}", out);
                    }
                    prop_assert!(out.state != SafetyState::Normal);
                }
                // Bad readings and bad clocks close everything.
                if !now_s.is_finite() || !chamber_kpa.is_finite() {
                    prop_assert_eq!(out.state, SafetyState::Fault);
                    prop_assert_eq!(out.duty, [0.0, 0.0]);
                }
                // Above the limit the charging valve is closed.
                if chamber_kpa.is_finite() && chamber_kpa > cfg.pressure_limit_kpa {
                    prop_assert_eq!(out.duty[0], 0.0);
                    prop_assert!(out.state != SafetyState::Normal);
                }
                // Cuts match the state.
                let expected_cut = match out.state {
                    SafetyState::Normal => [false, false],
                    SafetyState::OverPressure => [true, false],
                    SafetyState::Watchdog | SafetyState::Fault => [true, true],
                };
                prop_assert_eq!(out.cut, expected_cut);
                // Every command is accounted for.
                let st = s.stats();
                prop_assert_eq!(st.received, st.accepted + st.rejected_total());
            }
        }
    }
}
