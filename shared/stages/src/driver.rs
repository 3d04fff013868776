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
#[derive(Debug)]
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
