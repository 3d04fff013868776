//! The valve-driver stage: every command through the driver's own safety core, then the PWM
//! cut of the window. Safety lives here, not in the controller: a window without a command, a
//! stale or malformed one, or a chamber reading that is missing or too high closes the valves
//! whatever the controller does.

use frsba_valve::{
    CoilSchedule, Command, PwmGenerator, SafetyConfig, SafetyState, SafetyStats, ValveSafety,
};

use crate::StageError;
use crate::config::TimingConfig;

/// What the driver made of one window.
#[derive(Debug, Clone)]
pub struct Window {
    pub schedule: CoilSchedule,
    /// The duties applied (after the safety core).
    pub duty: [f64; 2],
    pub state: SafetyState,
}

/// Safety core + 60 Hz PWM.
#[derive(Debug, Clone)]
pub struct DriverStage {
    pwm: PwmGenerator,
    safety: ValveSafety,
}

impl DriverStage {
    pub fn new(timing: &TimingConfig, safety: &SafetyConfig) -> Result<Self, StageError> {
        Ok(Self {
            pwm: PwmGenerator::new(timing.carrier_hz, timing.sample_hz)?,
            safety: ValveSafety::new(safety.clone()),
        })
    }

    /// Step 4 of a period: window `k` at the driver's time `now_s`, with the window's command
    /// (None: none came) and the chamber reading (NaN: none, or too old).
    pub fn window(
        &mut self,
        k: u64,
        now_s: f64,
        command: Option<&Command>,
        chamber_kpa: f64,
    ) -> Window {
        let safe = self.safety.step(now_s, command, chamber_kpa);
        Window {
            schedule: self.pwm.window_cut(k, safe.duty, safe.cut),
            duty: safe.duty,
            state: safe.state,
        }
    }

    /// Window `k` as [`DriverStage::window`] would cut it at `now_s` (the window's start, for
    /// what a board plays from then) if its command never came, without changing the stage: the last command held (for the safety core's one
    /// period), or both valves closed. What a board plays from window `k`'s start until the
    /// command for it arrives (`frsba-bridge`'s schedule for the next window).
    pub fn unanswered(&self, k: u64, now_s: f64, chamber_kpa: f64) -> Window {
        self.clone().window(k, now_s, None, chamber_kpa)
    }

    /// Window `k` with both coils off, whatever came before: a driver that stops never leaves
    /// a valve energized behind it.
    pub fn off(&mut self, k: u64) -> Window {
        Window {
            schedule: self.pwm.window_cut(k, [0.0; 2], [true; 2]),
            duty: [0.0; 2],
            state: SafetyState::Fault,
        }
    }

    /// What the safety core did so far (rejections, watchdog trips).
    pub fn stats(&self) -> &SafetyStats {
        self.safety.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stage() -> DriverStage {
        let timing = TimingConfig {
            sample_hz: 200.0,
            carrier_hz: 60.0,
        };
        DriverStage::new(&timing, &SafetyConfig::default()).unwrap()
    }

    /// Sample 0's command: charge at 60 %.
    fn charging() -> Command {
        Command {
            source_id: 1,
            seq: 0,
            sample_time_s: 0.0,
            duty: [0.6, 0.0],
            mode: 1,
        }
    }

    fn open_time(w: &Window, valve: usize) -> f64 {
        w.schedule.on_time_s(valve)
    }

    #[test]
    fn no_command_for_two_periods_closes_both_valves() {
        let mut d = stage();
        let c = charging();
        let first = d.window(0, 0.0, Some(&c), 40.0);
        assert!(first.duty[0] > 0.0);
        // Held for one period, closed at the start of the second.
        let held = d.window(1, 0.005, None, 40.0);
        assert_eq!(held.duty, first.duty);
        let closed = d.window(2, 0.010, None, 40.0);
        assert_eq!(closed.duty, [0.0; 2]);
        assert_eq!(open_time(&closed, 0), 0.0);
    }

    /// The unanswered window is the one the stage cuts when no command comes, and asking
    /// for it changes nothing: the window cut after it is the same as without it.
    #[test]
    fn an_unanswered_window_is_the_held_one_and_changes_nothing() {
        let mut d = stage();
        let mut e = stage();
        let c = charging();
        d.window(0, 0.0, Some(&c), 40.0);
        e.window(0, 0.0, Some(&c), 40.0);
        // Window 1 from its start, without its command: the charging pulse goes on.
        let ahead = d.unanswered(1, 0.005, 40.0);
        let held = e.clone().window(1, 0.005, None, 40.0);
        assert_eq!(ahead.schedule, held.schedule);
        assert_eq!(ahead.duty, [0.6, 0.0]);
        assert!(
            ahead.schedule.on_time_s(0) > 0.0,
            "the charging pulse goes on"
        );
        // Its command then cuts window 1 as on a stage never asked.
        let mut c1 = c;
        c1.seq = 1;
        c1.sample_time_s = 0.005;
        c1.duty = [0.2, 0.0];
        let a = d.window(1, 0.006, Some(&c1), 40.0);
        let b = e.window(1, 0.006, Some(&c1), 40.0);
        assert_eq!(a.schedule, b.schedule);
        assert_eq!(a.duty, [0.2, 0.0]);
        // Window 3 after a window without command: past the safety core's hold, closed.
        d.window(2, 0.010, None, 40.0);
        let closed = d.unanswered(3, 0.015, 40.0);
        assert_eq!(closed.duty, [0.0; 2]);
        assert_eq!(open_time(&closed, 0) + open_time(&closed, 1), 0.0);
    }

    #[test]
    fn a_missing_chamber_reading_and_a_stop_close_both_valves() {
        let mut d = stage();
        let c = charging();
        assert_eq!(d.window(0, 0.0, Some(&c), f64::NAN).duty, [0.0; 2]);
        let off = d.off(1);
        assert_eq!(off.duty, [0.0; 2]);
        assert_eq!(open_time(&off, 0) + open_time(&off, 1), 0.0);
    }
}
