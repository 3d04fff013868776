//! The simulated valve-driver board: what the coils do in a window for which no coil schedule
//! came.
//!
//! A real coil keeps its state while nobody refreshes it: a valve driver that is killed with a
//! coil energized leaves the valve open. Only the device side can close it then — on the
//! reference bench the bridge board's watchdog (docs/hardware.md) — so the simulator models
//! exactly that and no more: a missing window keeps the coils as the last schedule left them,
//! and after [`SimulatedBoard::new`]'s `watchdog_periods` windows without a schedule both
//! coils go off. The rule is the board's: at window `t`, if no schedule came for any of the
//! windows `t − watchdog_periods + 1 ..= t`, both coils are off.

use frsba_valve::CoilSchedule;

/// The longest watchdog a board accepts, control periods (the bridge protocol's limit).
pub const MAX_WATCHDOG_PERIODS: u32 = 50;

/// What the board did with one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BoardWindow {
    /// The driver's schedule, as it came.
    Scheduled,
    /// No schedule: the coils kept the state the last one left them in.
    Held,
    /// No schedule for `watchdog_periods` windows: both coils off.
    Watchdog,
}

/// The board between the valve driver's coil schedules and the valves.
#[derive(Debug, Clone)]
pub struct SimulatedBoard {
    watchdog_periods: u32,
    /// Coil states at the end of the last window integrated.
    coils: [bool; 2],
    /// Windows in a row without a schedule.
    missing: u32,
}

impl SimulatedBoard {
    /// A board at power-up: both coils off. `watchdog_periods` is clamped to
    /// 1..=[`MAX_WATCHDOG_PERIODS`] (the configuration validates it).
    pub fn new(watchdog_periods: u32) -> Self {
        Self {
            watchdog_periods: watchdog_periods.clamp(1, MAX_WATCHDOG_PERIODS),
            coils: [false; 2],
            missing: 0,
        }
    }

    /// The schedule the coils follow over `[t_start_s, t_end_s)`: the driver's `schedule`
    /// if one came, else the held or switched-off coils.
    pub fn window(
        &mut self,
        t_start_s: f64,
        t_end_s: f64,
        schedule: Option<CoilSchedule>,
    ) -> (CoilSchedule, BoardWindow) {
        let (schedule, what) = match schedule {
            Some(s) => {
                self.missing = 0;
                (s, BoardWindow::Scheduled)
            }
            None => {
                self.missing = self.missing.saturating_add(1);
                if self.missing >= self.watchdog_periods {
                    self.coils = [false; 2];
                    (
                        CoilSchedule::constant(t_start_s, t_end_s, [false; 2]),
                        BoardWindow::Watchdog,
                    )
                } else {
                    (
                        CoilSchedule::constant(t_start_s, t_end_s, self.coils),
                        BoardWindow::Held,
                    )
                }
            }
        };
        self.coils = [schedule.final_on(0), schedule.final_on(1)];
        (schedule, what)
    }
}

#[cfg(test)]
mod tests {
    use frsba_valve::CoilEdge;

    use super::*;

    const TS: f64 = 0.005;

    /// Window `k` in which the charging coil switches on half-way.
    fn charging(k: u64) -> CoilSchedule {
        let t0 = k as f64 * TS;
        let mut s = CoilSchedule::constant(t0, t0 + TS, [false; 2]);
        assert!(s.push_edge(
            0,
            CoilEdge {
                time_s: t0 + TS / 2.0,
                on: true
            }
        ));
        s
    }

    fn run(
        board: &mut SimulatedBoard,
        k: u64,
        s: Option<CoilSchedule>,
    ) -> ([bool; 2], BoardWindow) {
        let t0 = k as f64 * TS;
        let (s, what) = board.window(t0, t0 + TS, s);
        (s.initial_on, what)
    }

    #[test]
    fn a_missing_window_holds_the_coils_until_the_watchdog_switches_them_off() {
        for periods in [1, 2, 5] {
            let mut b = SimulatedBoard::new(periods);
            assert_eq!(run(&mut b, 0, Some(charging(0))).1, BoardWindow::Scheduled);
            // Windows 1 .. periods-1 keep the charging coil on; window `periods` is off.
            for k in 1..u64::from(periods) {
                assert_eq!(
                    run(&mut b, k, None),
                    ([true, false], BoardWindow::Held),
                    "{periods}: {k}"
                );
            }
            let k = u64::from(periods);
            assert_eq!(
                run(&mut b, k, None),
                ([false; 2], BoardWindow::Watchdog),
                "{periods}"
            );
            assert_eq!(
                run(&mut b, k + 1, None),
                ([false; 2], BoardWindow::Watchdog)
            );
            // A schedule again: followed at once, and the count starts over.
            assert_eq!(
                run(&mut b, k + 2, Some(charging(k + 2))).1,
                BoardWindow::Scheduled
            );
            if periods > 1 {
                assert_eq!(run(&mut b, k + 3, None), ([true, false], BoardWindow::Held));
            }
        }
    }

    #[test]
    fn a_board_starts_with_both_coils_off_and_holds_what_the_last_schedule_left() {
        let mut b = SimulatedBoard::new(3);
        assert_eq!(run(&mut b, 0, None), ([false; 2], BoardWindow::Held));
        // A window that ends with the charging coil off leaves it off.
        let mut s = charging(1);
        assert!(s.push_edge(
            0,
            CoilEdge {
                time_s: 1.9 * TS,
                on: false
            }
        ));
        run(&mut b, 1, Some(s));
        assert_eq!(run(&mut b, 2, None), ([false; 2], BoardWindow::Held));
        assert_eq!(SimulatedBoard::new(0).watchdog_periods, 1);
    }
}
