//! The soft PWM's decisions as a pure core: which window is current, which next, and what
//! the coils show at an instant. No thread, no clock: [`super::SoftPwm`] runs one behind its
//! mutex, and the tests below step it at exact nanoseconds.

use frsba_valve::{CoilSchedule, MAX_EDGES_PER_VALVE};

use super::{MAX_WATCHDOG_PERIODS, SoftPwmError};

/// Why a window was not accepted. A rejected window does not feed the watchdog.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejected {
    #[error("no episode started (begin_episode gives its start)")]
    NoEpisode,
    #[error("window [{t_start_s}, {t_end_s}) s: {reason}")]
    Malformed {
        t_start_s: f64,
        t_end_s: f64,
        reason: &'static str,
    },
    #[error("window [{t_start_s}, {t_end_s}) s is over: it ended {late_ns} ns ago")]
    Late {
        t_start_s: f64,
        t_end_s: f64,
        late_ns: u64,
    },
    #[error(
        "window starting at {t_start_s} s begins before the queued one's end at {queued_end_s} s"
    )]
    OutOfOrder { t_start_s: f64, queued_end_s: f64 },
    #[error("window starting at {t_start_s} s: the current and the next window are both queued")]
    Full { t_start_s: f64 },
}

/// A window as the thread executes it: every instant in `CLOCK_MONOTONIC` ns.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    start_ns: u64,
    end_ns: u64,
    initial_on: [bool; 2],
    /// `(instant_ns, on)`; only the first `n_edges[v]` are meaningful.
    edges: [[(u64, bool); MAX_EDGES_PER_VALVE]; 2],
    n_edges: [usize; 2],
}

/// `episode_start_ns + time_s · 1e9`, rounded to the ns (`time_s` ≥ 0 and finite, checked).
pub(super) fn instant_ns(episode_start_ns: u64, time_s: f64) -> u64 {
    episode_start_ns.saturating_add((time_s * 1e9).round() as u64)
}

impl Window {
    fn from_schedule(episode_start_ns: u64, s: &CoilSchedule) -> Result<Self, Rejected> {
        let malformed = |reason| Rejected::Malformed {
            t_start_s: s.t_start_s,
            t_end_s: s.t_end_s,
            reason,
        };
        if !(s.t_start_s.is_finite() && s.t_end_s.is_finite() && s.t_start_s >= 0.0) {
            return Err(malformed("times must be finite and ≥ 0"));
        }
        let start_ns = instant_ns(episode_start_ns, s.t_start_s);
        let end_ns = instant_ns(episode_start_ns, s.t_end_s);
        if end_ns <= start_ns {
            return Err(malformed("the window must end after it starts"));
        }
        let mut w = Self {
            start_ns,
            end_ns,
            initial_on: s.initial_on,
            edges: [[(0, false); MAX_EDGES_PER_VALVE]; 2],
            n_edges: [0; 2],
        };
        for v in 0..2 {
            let n = usize::from(s.n_edges[v]);
            if n > MAX_EDGES_PER_VALVE {
                return Err(malformed("more edges than the schedule holds"));
            }
            let mut previous = start_ns;
            for (i, e) in s.edges[v][..n].iter().enumerate() {
                if !(e.time_s.is_finite() && s.t_start_s <= e.time_s && e.time_s < s.t_end_s) {
                    return Err(malformed("an edge lies outside the window"));
                }
                let at = instant_ns(episode_start_ns, e.time_s);
                if at < previous {
                    return Err(malformed("edges must be in time order"));
                }
                previous = at;
                w.edges[v][i] = (at, e.on);
            }
            w.n_edges[v] = n;
        }
        Ok(w)
    }

    fn edges(&self, v: usize) -> &[(u64, bool)] {
        &self.edges[v][..self.n_edges[v]]
    }

    fn period_ns(&self) -> u64 {
        self.end_ns - self.start_ns
    }

    /// Coil states at `now_ns` inside the window (right-continuous: an edge at `now_ns` counts).
    fn on_at(&self, now_ns: u64) -> [bool; 2] {
        let mut on = self.initial_on;
        for v in 0..2 {
            for &(at, edge_on) in self.edges(v) {
                if at > now_ns {
                    break;
                }
                on[v] = edge_on;
            }
        }
        on
    }

    fn final_on(&self) -> [bool; 2] {
        [0, 1].map(|v| self.edges(v).last().map_or(self.initial_on[v], |e| e.1))
    }

    /// The first edge strictly after `now_ns`, of either valve.
    fn next_edge_after(&self, now_ns: u64) -> Option<u64> {
        (0..2)
            .filter_map(|v| self.edges(v).iter().map(|e| e.0).find(|&at| at > now_ns))
            .min()
    }
}

/// What the lines should show now, and when that may next change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// Coil states (`true` = energized), index 0 charging, 1 exhaust.
    pub active: [bool; 2],
    /// The next instant at which `active` may change (an edge, a window's end or start, the
    /// watchdog), ns; `None`: not before another window is handed over.
    pub next_event_ns: Option<u64>,
    /// Both off because the last window is older than `watchdog_periods` periods.
    pub watchdog: bool,
}

/// Counters of a soft PWM. Edge timing is filled in by the [`SoftPwm`](super::SoftPwm) thread
/// (the core has no clock): the error of an edge is the instant the thread wrote it minus its
/// due instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SoftPwmStats {
    /// Windows accepted.
    pub accepted: u64,
    /// Windows rejected (any [`Rejected`]).
    pub rejected: u64,
    /// Times the watchdog switched both coils off.
    pub watchdog_trips: u64,
    /// Line writes made on reaching a due instant.
    pub timed_writes: u64,
    /// Sum of those writes' lateness, ns (mean = `late_ns_total / timed_writes`).
    pub late_ns_total: u64,
    /// The largest lateness, ns.
    pub late_ns_max: u64,
}

/// The soft PWM's decisions, without threads or clocks: which window is current, which next,
/// and what the coils show at an instant. [`SoftPwm`](super::SoftPwm) runs one behind a mutex;
/// tests step it at exact instants.
///
/// Rules, the bridge board's (docs/hardware.md) in time instead of ticks:
/// - a window is accepted if it is well formed, not over (`end > now`), starts at or after the
///   end of the queued ones, and the queue holds at most the current and the next window;
/// - a queued window becomes current at its start; inside it the coils follow its initial
///   state and edges;
/// - after the current window's end, the coils hold its final state until
///   `start + watchdog_periods · period`, then both go off (`watchdog`) until a window starts;
/// - before the episode's first window starts, and after [`all_off`](Self::all_off), both off.
#[derive(Debug, Clone)]
pub struct SoftPwmCore {
    watchdog_periods: u8,
    episode_start_ns: Option<u64>,
    current: Option<Window>,
    next: Option<Window>,
    watchdog: bool,
    stats: SoftPwmStats,
}

impl SoftPwmCore {
    /// A core with the board's watchdog of `watchdog_periods` (1..=50) periods.
    pub fn new(watchdog_periods: u8) -> Result<Self, SoftPwmError> {
        if !(1..=MAX_WATCHDOG_PERIODS).contains(&watchdog_periods) {
            return Err(SoftPwmError::WatchdogPeriods(watchdog_periods));
        }
        Ok(Self {
            watchdog_periods,
            episode_start_ns: None,
            current: None,
            next: None,
            watchdog: false,
            stats: SoftPwmStats::default(),
        })
    }

    /// Start an episode at `start_ns` (`CLOCK_MONOTONIC`): schedule times count from here.
    /// Forgets every queued window, so both coils are off until the episode's first window.
    pub fn begin_episode(&mut self, start_ns: u64) {
        self.episode_start_ns = Some(start_ns);
        self.all_off();
    }

    /// Both coils off from now on: every queued window is dropped. The episode goes on; the
    /// next accepted window switches the coils again.
    pub fn all_off(&mut self) {
        self.current = None;
        self.next = None;
        self.watchdog = false;
    }

    /// Hand over the schedule of one window at `now_ns`.
    pub fn submit(&mut self, now_ns: u64, schedule: &CoilSchedule) -> Result<(), Rejected> {
        let result = self.accept(now_ns, schedule);
        match result {
            Ok(()) => self.stats.accepted += 1,
            Err(_) => self.stats.rejected += 1,
        }
        result
    }

    fn accept(&mut self, now_ns: u64, schedule: &CoilSchedule) -> Result<(), Rejected> {
        let start_ns = self.episode_start_ns.ok_or(Rejected::NoEpisode)?;
        let w = Window::from_schedule(start_ns, schedule)?;
        if w.end_ns <= now_ns {
            return Err(Rejected::Late {
                t_start_s: schedule.t_start_s,
                t_end_s: schedule.t_end_s,
                late_ns: now_ns - w.end_ns,
            });
        }
        self.promote(now_ns);
        let queued_end_s = |q: &Window| (q.end_ns.saturating_sub(start_ns)) as f64 * 1e-9;
        match (&self.current, &self.next) {
            (None, _) => self.current = Some(w),
            (Some(c), None) => {
                if w.start_ns < c.end_ns {
                    return Err(Rejected::OutOfOrder {
                        t_start_s: schedule.t_start_s,
                        queued_end_s: queued_end_s(c),
                    });
                }
                self.next = Some(w);
            }
            (Some(_), Some(_)) => {
                return Err(Rejected::Full {
                    t_start_s: schedule.t_start_s,
                });
            }
        }
        self.promote(now_ns);
        Ok(())
    }

    /// The next window becomes current once it has started.
    fn promote(&mut self, now_ns: u64) {
        if let Some(n) = self.next
            && n.start_ns <= now_ns
        {
            self.current = Some(n);
            self.next = None;
        }
    }

    /// What the coils show at `now_ns` (instants must not go backwards between calls).
    pub fn step(&mut self, now_ns: u64) -> Step {
        self.promote(now_ns);
        let next_start = self.next.map(|n| n.start_ns);
        let (active, next_event_ns, watchdog) = match &self.current {
            None => ([false; 2], None, false),
            Some(c) if now_ns < c.start_ns => ([false; 2], Some(c.start_ns), false),
            Some(c) if now_ns < c.end_ns => {
                let next = c
                    .next_edge_after(now_ns)
                    .map_or(c.end_ns, |e| e.min(c.end_ns));
                (c.on_at(now_ns), Some(next), false)
            }
            Some(c) => {
                let deadline = c
                    .start_ns
                    .saturating_add(u64::from(self.watchdog_periods) * c.period_ns());
                if now_ns < deadline {
                    let next = next_start.map_or(deadline, |s| s.min(deadline));
                    (c.final_on(), Some(next), false)
                } else {
                    ([false; 2], next_start, true)
                }
            }
        };
        if watchdog && !self.watchdog {
            self.stats.watchdog_trips += 1;
        }
        self.watchdog = watchdog;
        Step {
            active,
            next_event_ns,
            watchdog,
        }
    }

    /// The counters so far (edge timing is zero here: it is the thread's).
    pub fn stats(&self) -> SoftPwmStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_valve::{CoilEdge, PwmGenerator};

    const MS: u64 = 1_000_000;
    const PERIOD_NS: u64 = 5 * MS;

    fn generator() -> PwmGenerator {
        PwmGenerator::new(60.0, 200.0).unwrap()
    }

    /// A core in an episode starting at `start`.
    fn core(watchdog_periods: u8, start: u64) -> SoftPwmCore {
        let mut c = SoftPwmCore::new(watchdog_periods).unwrap();
        c.begin_episode(start);
        c
    }

    /// Coil state of `s` at `start + offset` by the schedule's own definition (seconds).
    fn reference_on(s: &CoilSchedule, offset_ns: u64) -> [bool; 2] {
        let t = offset_ns as f64 * 1e-9;
        [s.coil_on_at(0, t), s.coil_on_at(1, t)]
    }

    #[test]
    fn follows_the_generators_schedules_edge_by_edge() {
        let start = 1_000 * MS;
        let mut c = core(2, start);
        let mut pwm = generator();
        let duty = |k: u64| {
            [
                0.1 + 0.8 * ((k % 7) as f64 / 7.0),
                1.0 - (k % 5) as f64 / 4.0,
            ]
        };
        let schedules: Vec<CoilSchedule> = (0..60).map(|k| pwm.window(k, duty(k))).collect();
        c.submit(start - MS, &schedules[0]).unwrap();
        let mut events = 0;
        for (k, s) in schedules.iter().enumerate() {
            let w_start = start + k as u64 * PERIOD_NS;
            if k + 1 < schedules.len() {
                c.submit(w_start, &schedules[k + 1]).unwrap();
            }
            // Every 50 µs, away from edges by more than the rounding: the reference agrees.
            let edges: Vec<u64> = (0..2)
                .flat_map(|v| s.valve_edges(v).iter().map(|e| instant_ns(start, e.time_s)))
                .collect();
            for off in (0..PERIOD_NS).step_by(50_000) {
                let now = w_start + off;
                if edges.iter().any(|&e| now.abs_diff(e) < 1_000) {
                    continue;
                }
                let step = c.step(now);
                assert_eq!(
                    step.active,
                    reference_on(s, now - start),
                    "k {k} at +{off} ns"
                );
                assert!(!step.watchdog);
            }
            // At each edge instant exactly, the edge has happened; 1 ns before, not yet.
            for v in 0..2 {
                for e in s.valve_edges(v) {
                    let at = instant_ns(start, e.time_s);
                    if at > w_start {
                        let before = c.step(at - 1);
                        assert_eq!(before.next_event_ns.map(|n| n <= at), Some(true));
                    }
                    assert_eq!(c.step(at).active[v], e.on, "k {k} valve {v} edge {e:?}");
                    events += 1;
                }
            }
        }
        assert!(events > 50, "{events} edges only");
        assert_eq!(c.stats().accepted, 60);
        assert_eq!(c.stats().rejected, 0);
    }

    /// Walking from event to event visits exactly the schedule's edge instants and window ends.
    #[test]
    fn next_event_is_the_next_edge_or_window_boundary() {
        let start = 10 * MS;
        let mut c = core(2, start);
        let mut pwm = generator();
        let s0 = pwm.window(0, [0.5, 0.25]);
        let s1 = pwm.window(1, [0.5, 0.25]);
        c.submit(0, &s0).unwrap();
        c.submit(0, &s1).unwrap();
        let mut expected: Vec<u64> = [&s0, &s1]
            .iter()
            .flat_map(|s| {
                (0..2).flat_map(move |v| {
                    s.valve_edges(v)
                        .iter()
                        .map(move |e| instant_ns(start, e.time_s))
                })
            })
            .chain([start, start + PERIOD_NS, start + 2 * PERIOD_NS])
            .collect();
        expected.sort_unstable();
        expected.dedup();
        let mut visited = vec![];
        let mut now = 0;
        while let Some(next) = c.step(now).next_event_ns {
            assert!(next > now);
            visited.push(next);
            now = next;
            if now >= start + 2 * PERIOD_NS {
                break;
            }
        }
        assert_eq!(visited, expected);
    }

    #[test]
    fn watchdog_holds_the_last_window_then_switches_off() {
        for wp in [1u8, 2, 5] {
            let start = 100 * MS;
            let mut c = core(wp, start);
            let on = CoilSchedule::constant(0.0, 0.005, [true, false]);
            c.submit(start, &on).unwrap();
            let deadline = start + u64::from(wp) * PERIOD_NS;
            assert_eq!(c.step(start).active, [true, false]);
            let held = c.step(deadline - 1);
            assert_eq!(held.active, [true, false], "wp {wp}");
            assert_eq!(held.next_event_ns, Some(deadline));
            let off = c.step(deadline);
            assert_eq!(off.active, [false, false], "wp {wp}");
            assert!(off.watchdog);
            assert_eq!(off.next_event_ns, None);
            c.step(deadline + 10 * MS);
            assert_eq!(c.stats().watchdog_trips, 1, "one trip, not one per step");
            // A window fed later switches again and clears the watchdog.
            let later = CoilSchedule::constant(0.1, 0.105, [false, true]);
            c.submit(start + 100 * MS, &later).unwrap();
            let step = c.step(start + 100 * MS);
            assert_eq!(step.active, [false, true]);
            assert!(!step.watchdog);
        }
    }

    #[test]
    fn a_missing_window_holds_and_the_next_one_starts_from_its_initial_state() {
        let start = 0;
        let mut c = core(2, start);
        let mut w0 = CoilSchedule::constant(0.0, 0.005, [false, false]);
        w0.push_edge(
            0,
            CoilEdge {
                time_s: 0.001,
                on: true,
            },
        );
        let w2 = CoilSchedule::constant(0.010, 0.015, [false, true]);
        c.submit(0, &w0).unwrap();
        c.submit(0, &w2).unwrap();
        assert_eq!(c.step(3 * MS).active, [true, false]);
        // Window 1 never came: hold window 0's final state; window 2 starts on time.
        let hold = c.step(7 * MS);
        assert_eq!(hold.active, [true, false]);
        assert_eq!(hold.next_event_ns, Some(10 * MS));
        assert_eq!(c.step(10 * MS).active, [false, true]);
    }

    #[test]
    fn a_window_in_the_future_waits_with_both_off() {
        let start = 50 * MS;
        let mut c = core(2, start);
        assert_eq!(c.step(0).next_event_ns, None);
        c.submit(0, &CoilSchedule::constant(0.0, 0.005, [true, true]))
            .unwrap();
        let before = c.step(start - 1);
        assert_eq!(before.active, [false, false]);
        assert!(!before.watchdog);
        assert_eq!(before.next_event_ns, Some(start));
        assert_eq!(c.step(start).active, [true, true]);
    }

    #[test]
    fn rejections() {
        let mut c = SoftPwmCore::new(2).unwrap();
        let w =
            |k: u64| CoilSchedule::constant(k as f64 * 0.005, (k + 1) as f64 * 0.005, [true; 2]);
        assert_eq!(c.submit(0, &w(0)), Err(Rejected::NoEpisode));
        c.begin_episode(0);
        // Over: window 0 ended at 5 ms.
        assert!(matches!(
            c.submit(6 * MS, &w(0)),
            Err(Rejected::Late { late_ns, .. }) if late_ns == MS
        ));
        c.submit(6 * MS, &w(1)).unwrap();
        assert!(matches!(
            c.submit(6 * MS, &w(1)),
            Err(Rejected::OutOfOrder { .. })
        ));
        c.submit(6 * MS, &w(2)).unwrap();
        assert!(matches!(
            c.submit(6 * MS, &w(3)),
            Err(Rejected::Full { .. })
        ));
        // Once window 2 has started, window 3 is the next one.
        c.submit(10 * MS, &w(3)).unwrap();

        let malformed = |what: &str, f: fn(&mut CoilSchedule)| {
            let mut s = w(10);
            f(&mut s);
            let result = core(2, 0).submit(0, &s);
            assert!(
                matches!(result, Err(Rejected::Malformed { .. })),
                "{what}: {result:?}"
            );
        };
        malformed("NaN start", |s| s.t_start_s = f64::NAN);
        malformed("negative start", |s| s.t_start_s = -0.001);
        malformed("empty", |s| s.t_end_s = s.t_start_s);
        malformed("edge count", |s| s.n_edges[1] = 9);
        malformed("edge at the end", |s| {
            s.push_edge(
                0,
                CoilEdge {
                    time_s: s.t_end_s,
                    on: false,
                },
            );
        });
        malformed("edge order", |s| {
            s.push_edge(
                0,
                CoilEdge {
                    time_s: 0.052,
                    on: false,
                },
            );
            s.push_edge(
                0,
                CoilEdge {
                    time_s: 0.051,
                    on: true,
                },
            );
        });
        assert_eq!(c.stats().accepted, 3);
        assert_eq!(c.stats().rejected, 4);
    }

    #[test]
    fn all_off_and_a_new_episode_drop_the_queue() {
        let mut c = core(2, 0);
        c.submit(0, &CoilSchedule::constant(0.0, 0.005, [true; 2]))
            .unwrap();
        c.submit(0, &CoilSchedule::constant(0.005, 0.010, [true; 2]))
            .unwrap();
        assert_eq!(c.step(MS).active, [true; 2]);
        c.all_off();
        let step = c.step(MS + 1);
        assert_eq!(step.active, [false; 2]);
        assert_eq!(step.next_event_ns, None);
        assert!(!step.watchdog, "all_off is not a watchdog trip");
        // The episode goes on: a later window switches again.
        c.submit(MS, &CoilSchedule::constant(0.005, 0.010, [false, true]))
            .unwrap();
        assert_eq!(c.step(6 * MS).active, [false, true]);
        // A new episode: times count from its start; the old windows are gone.
        c.begin_episode(100 * MS);
        assert_eq!(c.step(7 * MS).active, [false; 2]);
        c.submit(7 * MS, &CoilSchedule::constant(0.0, 0.005, [true, false]))
            .unwrap();
        assert_eq!(c.step(100 * MS).active, [true, false]);
        assert!(SoftPwmCore::new(0).is_err());
        assert!(SoftPwmCore::new(51).is_err());
    }
}
