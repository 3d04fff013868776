//! Valve driver core: 60 Hz PWM generation and the driver's own safety limits.
//!
//! Two parts, both pure (time comes in, nothing is read from a clock, nothing allocates per
//! step): [`safety::ValveSafety`] decides, once per control period, which duties may reach the
//! valves (command watchdog, stale and malformed commands, chamber pressure limit), and
//! [`PwmGenerator`] turns those duties into coil on/off instants. A valve driver service runs
//! `safety.step(..)` and then `pwm.window_cut(k, out.duty, out.cut)`.
//!
//! The controller runs at 200 Hz and commands a duty per valve; the valves are switched by a
//! 60 Hz carrier. The two clocks are not commensurate within one sample, so a control window
//! `[t_k, t_k+1)` holds either no carrier edge or one (in general up to a few), and a pulse
//! latched in one window usually ends in a later one. [`PwmGenerator`] turns the duty of each
//! window into a [`CoilSchedule`]: the exact coil on/off instants inside that window. The
//! plant simulator integrates between those instants and a hardware driver would program a
//! timer from them, so both see the same waveform.
//!
//! **Time convention.** Control sample `k` starts at `k as f64 / sample_hz` and carrier edge
//! `n` at `n as f64 / carrier_hz`. Both are IEEE divisions of exact integers, which are
//! correctly rounded, so two formulas for the same rational instant give the same `f64`:
//! instants are never accumulated, and equal instants compare equal. A pulse latched at edge
//! `n` with duty `d` falls at `(n as f64 + d) / carrier_hz`.

#![cfg_attr(test, allow(clippy::unwrap_used))]

use serde::{Deserialize, Serialize};

pub mod safety;

pub use safety::{
    Command, MODE_CHARGE, MODE_EXHAUST, MODE_HOLD, Reject, SafeOutput, SafetyConfig, SafetyState,
    SafetyStats, ValveSafety,
};

/// Index of the charging valve (supply → chamber) in every `[_; 2]`.
pub const CHARGE: usize = 0;
/// Index of the exhaust valve (chamber → atmosphere) in every `[_; 2]`.
pub const EXHAUST: usize = 1;

/// Capacity of the edge list of one valve in one [`CoilSchedule`].
///
/// A window holds at most one falling edge left over from the previous window plus two edges
/// (rise and fall, or a single switch) per carrier edge inside it; [`PwmGenerator::new`]
/// rejects rate pairs whose windows could hold more than fits here.
pub const MAX_EDGES_PER_VALVE: usize = 8;

/// One switching instant of a valve coil.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CoilEdge {
    /// When the coil switches, s.
    pub time_s: f64,
    /// The coil command from this instant on (`true` = energized).
    pub on: bool,
}

/// The coil commands of both valves over one control window `[t_start_s, t_end_s)`.
///
/// Fixed size and `Copy` so it can travel as an IPC message. `initial_on` is the coil state
/// entering the window (the state left by the previous window); every switch inside the
/// window, including one exactly at `t_start_s`, is listed in `edges`, in time order. Index
/// [`CHARGE`] = charging valve, [`EXHAUST`] = exhaust valve.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CoilSchedule {
    /// Start of the window, s (inclusive).
    pub t_start_s: f64,
    /// End of the window, s (exclusive).
    pub t_end_s: f64,
    /// Coil state of each valve entering the window.
    pub initial_on: [bool; 2],
    /// Edge storage; only the first `n_edges[v]` entries of `edges[v]` are meaningful.
    pub edges: [[CoilEdge; MAX_EDGES_PER_VALVE]; 2],
    /// Number of valid edges per valve.
    pub n_edges: [u8; 2],
}

impl CoilSchedule {
    /// A window in which both coils hold `on` throughout.
    pub fn constant(t_start_s: f64, t_end_s: f64, on: [bool; 2]) -> Self {
        Self {
            t_start_s,
            t_end_s,
            initial_on: on,
            edges: [[CoilEdge::default(); MAX_EDGES_PER_VALVE]; 2],
            n_edges: [0; 2],
        }
    }

    /// The edges of `valve` (0 = charging, 1 = exhaust) in time order.
    ///
    /// An index other than 0 or 1, or a corrupt count, yields an empty or clipped slice.
    pub fn valve_edges(&self, valve: usize) -> &[CoilEdge] {
        match self.edges.get(valve) {
            Some(list) => {
                let n = usize::from(self.n_edges[valve]).min(MAX_EDGES_PER_VALVE);
                &list[..n]
            }
            None => &[],
        }
    }

    /// Append an edge; returns `false` (and drops it) when the list is full.
    pub fn push_edge(&mut self, valve: usize, edge: CoilEdge) -> bool {
        let n = usize::from(self.n_edges[valve]);
        if n >= MAX_EDGES_PER_VALVE {
            return false;
        }
        self.edges[valve][n] = edge;
        self.n_edges[valve] += 1;
        true
    }

    /// Coil state of `valve` at the end of the window (after its last edge).
    pub fn final_on(&self, valve: usize) -> bool {
        self.valve_edges(valve)
            .last()
            .map_or(self.initial_on[valve], |e| e.on)
    }

    /// Coil command of `valve` at time `t_s` inside the window (right-continuous).
    pub fn coil_on_at(&self, valve: usize, t_s: f64) -> bool {
        let mut on = self.initial_on[valve];
        for e in self.valve_edges(valve) {
            if e.time_s <= t_s {
                on = e.on;
            } else {
                break;
            }
        }
        on
    }

    /// Total time the coil of `valve` is energized inside the window, s.
    pub fn on_time_s(&self, valve: usize) -> f64 {
        let mut on = self.initial_on[valve];
        let mut since = self.t_start_s;
        let mut total = 0.0;
        for e in self.valve_edges(valve) {
            if on {
                total += e.time_s - since;
            }
            on = e.on;
            since = e.time_s;
        }
        if on {
            total += self.t_end_s - since;
        }
        total
    }
}

/// Why a PWM generator cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PwmError {
    #[error("carrier_hz = {0}: must be a finite number > 0")]
    CarrierHz(f64),
    #[error("sample_hz = {0}: must be a finite number > 0")]
    SampleHz(f64),
    #[error(
        "carrier_hz = {carrier_hz} with sample_hz = {sample_hz}: a window could hold more than \
         {MAX_EDGES_PER_VALVE} edges per valve (carrier_hz must be < 3 * sample_hz)"
    )]
    TooManyEdges { carrier_hz: f64, sample_hz: f64 },
}

/// Clamp a commanded duty to `[0, 1]`; anything non-finite (NaN, ±∞) means 0 (valve closed).
#[inline]
pub fn sanitize_duty(duty: f64) -> f64 {
    if duty.is_finite() {
        duty.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Channel {
    /// Coil state after the last emitted edge.
    on: bool,
    /// Falling edge of the current pulse when it lies beyond the last emitted window.
    fall_s: Option<f64>,
}

/// Carrier-synchronous PWM for the two valves.
///
/// `window(k, duty)` latches `duty` at every carrier edge `n` with `t_k <= n/carrier_hz <
/// t_k+1`: the coil goes on at the edge and off `duty / carrier_hz` later (duty 0: no pulse;
/// duty 1: on for the whole period, so consecutive full pulses merge and the coil simply
/// stays on). A pulse outliving its window finishes in the next ones. Windows must be asked
/// for in increasing `k` (gaps are allowed: a pulse ending inside a gap just ends); asking for
/// a `k` not larger than the previous one restarts the generator with both coils off.
#[derive(Debug, Clone)]
pub struct PwmGenerator {
    carrier_hz: f64,
    sample_hz: f64,
    last_k: Option<u64>,
    channels: [Channel; 2],
}

impl PwmGenerator {
    /// A generator for a carrier at `carrier_hz` (60 Hz in the paper) and control windows at
    /// `sample_hz` (200 Hz). Both coils start off.
    pub fn new(carrier_hz: f64, sample_hz: f64) -> Result<Self, PwmError> {
        if !(carrier_hz.is_finite() && carrier_hz > 0.0) {
            return Err(PwmError::CarrierHz(carrier_hz));
        }
        if !(sample_hz.is_finite() && sample_hz > 0.0) {
            return Err(PwmError::SampleHz(sample_hz));
        }
        // A half-open window of length 1/sample_hz holds at most floor(carrier/sample) + 1
        // carrier edges; each adds at most 2 edges, plus one fall left from before.
        let max_carrier_edges = (carrier_hz / sample_hz).floor() + 1.0;
        if 1.0 + 2.0 * max_carrier_edges > MAX_EDGES_PER_VALVE as f64 {
            return Err(PwmError::TooManyEdges {
                carrier_hz,
                sample_hz,
            });
        }
        Ok(Self {
            carrier_hz,
            sample_hz,
            last_k: None,
            channels: [Channel::default(); 2],
        })
    }

    /// Carrier frequency, Hz.
    pub fn carrier_hz(&self) -> f64 {
        self.carrier_hz
    }

    /// Control sample rate, Hz.
    pub fn sample_hz(&self) -> f64 {
        self.sample_hz
    }

    /// Start of control window `k`, s.
    #[inline]
    pub fn sample_time_s(&self, k: u64) -> f64 {
        k as f64 / self.sample_hz
    }

    /// Time of carrier edge `n`, s.
    #[inline]
    pub fn carrier_edge_s(&self, n: u64) -> f64 {
        n as f64 / self.carrier_hz
    }

    /// Forget all pulses: both coils off, the next window may have any `k`.
    pub fn reset(&mut self) {
        self.last_k = None;
        self.channels = [Channel::default(); 2];
    }

    /// Index of the first carrier edge at or after `t_s`.
    fn first_carrier_edge_at_or_after(&self, t_s: f64) -> u64 {
        let estimate = (t_s * self.carrier_hz).floor();
        let mut n = if estimate > 0.0 { estimate as u64 } else { 0 };
        while self.carrier_edge_s(n) < t_s {
            n += 1;
        }
        while n > 0 && self.carrier_edge_s(n - 1) >= t_s {
            n -= 1;
        }
        n
    }

    /// The coil schedule of control window `k` with the duties `duty` (index 0 = charging,
    /// 1 = exhaust). Duties are clamped to `[0, 1]`; a non-finite duty means 0.
    pub fn window(&mut self, k: u64, duty: [f64; 2]) -> CoilSchedule {
        self.window_cut(k, duty, [false; 2])
    }

    /// Like [`window`](Self::window), but every valve with `cut[v] == true` is switched off
    /// at the start of the window, whatever pulse it is in, and stays off for the whole window
    /// (its duty is ignored).
    ///
    /// Why: a duty of 0 only takes effect at the next carrier edge, and a pulse latched just
    /// before can last up to one carrier period (16.7 ms at 60 Hz). When the safety core
    /// imposes a closed valve (watchdog, fault, over-pressure: [`SafeOutput::cut`]) the coil
    /// must drop now, not when the pulse would have ended.
    pub fn window_cut(&mut self, k: u64, duty: [f64; 2], cut: [bool; 2]) -> CoilSchedule {
        if self.last_k.is_some_and(|last| k <= last) {
            self.channels = [Channel::default(); 2];
        }
        self.last_k = Some(k);
        let t_start_s = self.sample_time_s(k);
        let t_end_s = self.sample_time_s(k + 1);
        let mut schedule = CoilSchedule::constant(t_start_s, t_end_s, [false; 2]);
        let n_first = self.first_carrier_edge_at_or_after(t_start_s);

        for v in 0..2 {
            let mut ch = self.channels[v];
            // A pulse that ended before this window (e.g. inside a skipped gap) is over.
            if let Some(fall) = ch.fall_s
                && fall < t_start_s
            {
                ch.on = false;
                ch.fall_s = None;
            }
            schedule.initial_on[v] = ch.on;
            let d = if cut[v] {
                if ch.on {
                    schedule.push_edge(
                        v,
                        CoilEdge {
                            time_s: t_start_s,
                            on: false,
                        },
                    );
                    ch.on = false;
                }
                ch.fall_s = None;
                0.0
            } else {
                sanitize_duty(duty[v])
            };

            let mut n = n_first;
            loop {
                let edge_s = self.carrier_edge_s(n);
                if edge_s >= t_end_s {
                    break;
                }
                if let Some(fall) = ch.fall_s {
                    if fall < edge_s {
                        schedule.push_edge(
                            v,
                            CoilEdge {
                                time_s: fall,
                                on: false,
                            },
                        );
                        ch.on = false;
                    }
                    // A fall exactly at the edge (duty rounding to 1) merges with the next
                    // period: the coil is treated as still on at the edge.
                    ch.fall_s = None;
                }
                if d <= 0.0 {
                    if ch.on {
                        schedule.push_edge(
                            v,
                            CoilEdge {
                                time_s: edge_s,
                                on: false,
                            },
                        );
                        ch.on = false;
                    }
                } else {
                    if !ch.on {
                        schedule.push_edge(
                            v,
                            CoilEdge {
                                time_s: edge_s,
                                on: true,
                            },
                        );
                        ch.on = true;
                    }
                    if d < 1.0 {
                        ch.fall_s = Some((n as f64 + d) / self.carrier_hz);
                    }
                }
                n += 1;
            }
            if let Some(fall) = ch.fall_s
                && fall < t_end_s
            {
                schedule.push_edge(
                    v,
                    CoilEdge {
                        time_s: fall,
                        on: false,
                    },
                );
                ch.on = false;
                ch.fall_s = None;
            }
            self.channels[v] = ch;
        }
        schedule
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const CARRIER_HZ: f64 = 60.0;
    const SAMPLE_HZ: f64 = 200.0;

    /// Coil state at `t` from a chain of schedules.
    fn chained_on_at(schedules: &[CoilSchedule], valve: usize, t: f64) -> bool {
        let s = schedules
            .iter()
            .find(|s| s.t_start_s <= t && t < s.t_end_s)
            .unwrap();
        s.coil_on_at(valve, t)
    }

    /// Independent definition of the waveform: the coil is on at `t` iff the duty latched at
    /// the last carrier edge `n <= t` is 1, or `t` lies within `d/f` of that edge.
    fn direct_on_at(duty_of_sample: impl Fn(u64) -> f64, t: f64) -> bool {
        // Carrier edge n at n/60 lies in control sample floor(200 n / 60) (exact integers).
        let n = (t * CARRIER_HZ).floor() as u64;
        let k = (n * 200) / 60;
        let d = sanitize_duty(duty_of_sample(k));
        if d >= 1.0 {
            return true;
        }
        t < (n as f64 + d) / CARRIER_HZ
    }

    #[test]
    fn rejects_bad_rates() {
        assert_eq!(
            PwmGenerator::new(0.0, 200.0).unwrap_err(),
            PwmError::CarrierHz(0.0)
        );
        assert!(PwmGenerator::new(f64::NAN, 200.0).is_err());
        assert_eq!(
            PwmGenerator::new(60.0, -1.0).unwrap_err(),
            PwmError::SampleHz(-1.0)
        );
        assert!(matches!(
            PwmGenerator::new(600.0, 200.0).unwrap_err(),
            PwmError::TooManyEdges { .. }
        ));
        assert!(PwmGenerator::new(60.0, 200.0).is_ok());
        assert!(PwmGenerator::new(60.0, 40.0).is_ok());
    }

    #[test]
    fn edges_land_where_computed_by_hand() {
        let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        // Window 0 = [0, 5 ms) holds carrier edge 0 at t = 0. Charging duty 0.24 → on at 0,
        // off at 0.24/60 = 4 ms (same window). Exhaust duty 0.66 → off at 11 ms (window 2).
        let w0 = pwm.window(0, [0.24, 0.66]);
        assert_eq!(w0.t_start_s, 0.0);
        assert_eq!(w0.t_end_s, 0.005);
        assert_eq!(w0.initial_on, [false, false]);
        assert_eq!(
            w0.valve_edges(0),
            &[
                CoilEdge {
                    time_s: 0.0,
                    on: true
                },
                CoilEdge {
                    time_s: 0.24 / 60.0,
                    on: false
                }
            ]
        );
        assert!((w0.valve_edges(0)[1].time_s - 0.004).abs() < 1e-15);
        assert_eq!(
            w0.valve_edges(1),
            &[CoilEdge {
                time_s: 0.0,
                on: true
            }]
        );
        // Window 1 = [5, 10 ms): no carrier edge, no switch; the exhaust coil is still on.
        let w1 = pwm.window(1, [0.9, 0.9]);
        assert_eq!(w1.initial_on, [false, true]);
        assert!(w1.valve_edges(0).is_empty());
        assert!(w1.valve_edges(1).is_empty());
        // Window 2 = [10, 15 ms): the exhaust pulse ends at 0.66/60 = 11 ms.
        let w2 = pwm.window(2, [0.9, 0.9]);
        assert_eq!(
            w2.valve_edges(1),
            &[CoilEdge {
                time_s: 0.66 / 60.0,
                on: false
            }]
        );
        assert!((w2.valve_edges(1)[0].time_s - 0.011).abs() < 1e-15);
        assert!(w2.valve_edges(0).is_empty());
        // Window 3 = [15, 20 ms) holds carrier edge 1 at 16.667 ms: duty 0.25 → on at 1/60,
        // off at 1.25/60 = 20.833 ms (in window 4). Duty 0.9 of window 1 and 2 was never
        // latched: no carrier edge fell in those windows.
        let w3 = pwm.window(3, [0.25, 0.0]);
        assert_eq!(
            w3.valve_edges(0),
            &[CoilEdge {
                time_s: 1.0 / 60.0,
                on: true
            }]
        );
        assert!(w3.valve_edges(1).is_empty());
        let w4 = pwm.window(4, [0.5, 0.5]);
        assert_eq!(
            w4.valve_edges(0),
            &[CoilEdge {
                time_s: 1.25 / 60.0,
                on: false
            }]
        );
        assert!((w4.valve_edges(0)[0].time_s - 0.020_833_333_333_333_33).abs() < 1e-15);
        assert!(w4.valve_edges(1).is_empty());
        // Window 6 = [30, 35 ms) holds carrier edge 2 at 33.333 ms (window 5 is skipped on
        // purpose: nothing was pending). Charging 0.2 → off at 2.2/60 = 36.667 ms (window 7);
        // exhaust 0.05 → off at 2.05/60 = 34.167 ms (same window).
        let w6 = pwm.window(6, [0.2, 0.05]);
        assert_eq!(
            w6.valve_edges(0),
            &[CoilEdge {
                time_s: 2.0 / 60.0,
                on: true
            }]
        );
        assert_eq!(
            w6.valve_edges(1),
            &[
                CoilEdge {
                    time_s: 2.0 / 60.0,
                    on: true
                },
                CoilEdge {
                    time_s: 2.05 / 60.0,
                    on: false
                }
            ]
        );
        assert!((w6.valve_edges(1)[1].time_s - 0.034_166_666_666_666_67).abs() < 1e-15);
        let w7 = pwm.window(7, [0.0, 0.0]);
        assert_eq!(w7.initial_on, [true, false]);
        assert_eq!(
            w7.valve_edges(0),
            &[CoilEdge {
                time_s: 2.2 / 60.0,
                on: false
            }]
        );
        assert!((w7.valve_edges(0)[0].time_s - 0.036_666_666_666_666_67).abs() < 1e-15);
    }

    #[test]
    fn duty_one_yields_no_edges_and_stays_on() {
        let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        let first = pwm.window(0, [1.0, 0.0]);
        assert_eq!(
            first.valve_edges(0),
            &[CoilEdge {
                time_s: 0.0,
                on: true
            }]
        );
        for k in 1..400 {
            let s = pwm.window(k, [1.0, 0.0]);
            assert!(
                s.valve_edges(0).is_empty(),
                "window {k}: {:?}",
                s.valve_edges(0)
            );
            assert!(s.valve_edges(1).is_empty());
            assert_eq!(s.initial_on, [true, false]);
            assert_eq!(s.on_time_s(0), s.t_end_s - s.t_start_s);
        }
    }

    #[test]
    fn duty_zero_after_duty_one_switches_off_at_the_carrier_edge() {
        let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        for k in 0..3 {
            pwm.window(k, [1.0, 1.0]);
        }
        // Window 3 holds edge 1 (16.667 ms).
        let s = pwm.window(3, [0.0, f64::NAN]);
        assert_eq!(s.initial_on, [true, true]);
        for v in 0..2 {
            assert_eq!(
                s.valve_edges(v),
                &[CoilEdge {
                    time_s: 1.0 / 60.0,
                    on: false
                }]
            );
        }
    }

    #[test]
    fn duties_are_clamped_and_non_finite_is_zero() {
        assert_eq!(sanitize_duty(-0.5), 0.0);
        assert_eq!(sanitize_duty(1.5), 1.0);
        assert_eq!(sanitize_duty(f64::NAN), 0.0);
        assert_eq!(sanitize_duty(f64::INFINITY), 0.0);
        assert_eq!(sanitize_duty(0.42), 0.42);
        let mut a = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        let mut b = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        for k in 0..50 {
            assert_eq!(a.window(k, [7.0, -3.0]), b.window(k, [1.0, 0.0]));
        }
    }

    #[test]
    fn average_on_fraction_equals_duty() {
        // 6000 windows = 30 s = exactly 1800 carrier periods.
        for &d in &[0.0, 0.05, 0.18, 0.333, 0.5, 0.77, 0.91, 0.999, 1.0] {
            let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
            let mut on = [0.0; 2];
            for k in 0..6000 {
                let s = pwm.window(k, [d, 1.0 - d]);
                on[0] += s.on_time_s(0);
                on[1] += s.on_time_s(1);
            }
            assert!(
                (on[0] / 30.0 - d).abs() < 1e-12,
                "duty {d}: {}",
                on[0] / 30.0
            );
            assert!((on[1] / 30.0 - (1.0 - d)).abs() < 1e-12);
        }
    }

    #[test]
    fn chained_windows_match_one_long_computation() {
        // Duty changes every 5 samples (25 ms), so windows of 40 Hz latch the same duties as
        // windows of 200 Hz: the edge lists must concatenate to the same bits.
        let duty = |k: u64| -> f64 { ((k / 5) as f64 * 0.37).sin().abs() * 1.2 - 0.1 };
        let mut fine = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        let mut coarse = PwmGenerator::new(CARRIER_HZ, 40.0).unwrap();
        let mut fine_edges = Vec::new();
        let mut coarse_edges = Vec::new();
        let mut fine_windows = Vec::new();
        for k in 0..2000 {
            let s = fine.window(k, [duty(k), duty(k + 5)]);
            for v in 0..2 {
                fine_edges.extend(
                    s.valve_edges(v)
                        .iter()
                        .map(|e| (v, e.time_s.to_bits(), e.on)),
                );
            }
            fine_windows.push(s);
        }
        for j in 0..400 {
            let s = coarse.window(j, [duty(5 * j), duty(5 * j + 5)]);
            for v in 0..2 {
                coarse_edges.extend(
                    s.valve_edges(v)
                        .iter()
                        .map(|e| (v, e.time_s.to_bits(), e.on)),
                );
            }
        }
        fine_edges.sort();
        coarse_edges.sort();
        assert!(fine_edges.len() > 500);
        assert_eq!(fine_edges.len(), coarse_edges.len());
        for (a, b) in fine_edges.iter().zip(&coarse_edges) {
            assert_eq!(a, b);
        }

        // And both equal the direct definition of the waveform, probed on a fine grid.
        for i in 0..100_000u64 {
            let t = (i as f64 + 0.5) / 10_000.0;
            for (v, shift) in [(0usize, 0u64), (1, 5)] {
                let expected = direct_on_at(|k| duty(k + shift), t);
                assert_eq!(
                    chained_on_at(&fine_windows, v, t),
                    expected,
                    "valve {v} t {t}"
                );
            }
        }
    }

    #[test]
    fn final_state_carries_into_next_window() {
        let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        let mut prev = pwm.window(0, [0.5, 0.2]);
        for k in 1..1000 {
            let d = [(k % 7) as f64 / 6.0, (k % 11) as f64 / 10.0];
            let s = pwm.window(k, d);
            assert_eq!(s.t_start_s, prev.t_end_s);
            assert_eq!(s.initial_on, [prev.final_on(0), prev.final_on(1)]);
            for v in 0..2 {
                let e = s.valve_edges(v);
                for pair in e.windows(2) {
                    assert!(pair[0].time_s <= pair[1].time_s);
                    assert_ne!(pair[0].on, pair[1].on);
                }
                if let Some(first) = e.first() {
                    assert_ne!(first.on, s.initial_on[v]);
                    assert!(first.time_s >= s.t_start_s && first.time_s < s.t_end_s);
                }
            }
            prev = s;
        }
    }

    #[test]
    fn going_back_in_k_restarts_with_coils_off() {
        let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        pwm.window(0, [1.0, 1.0]);
        pwm.window(1, [1.0, 1.0]);
        let again = pwm.window(1, [0.0, 0.0]);
        assert_eq!(again.initial_on, [false, false]);
        let mut fresh = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        assert_eq!(again, fresh.window(1, [0.0, 0.0]));
    }

    #[test]
    fn cut_ends_a_pulse_at_the_window_start() {
        let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        // Edge 0 at t = 0 latches 0.9 on the charging valve: the pulse would last until
        // 0.9/60 = 15 ms, i.e. into window 3. Exhaust 0.5 would end at 8.33 ms.
        pwm.window(0, [0.9, 0.5]);
        let w1 = pwm.window_cut(1, [0.9, 0.5], [true, false]);
        assert_eq!(w1.initial_on, [true, true]);
        assert_eq!(
            w1.valve_edges(CHARGE),
            &[CoilEdge {
                time_s: 0.005,
                on: false
            }]
        );
        assert_eq!(w1.on_time_s(CHARGE), 0.0);
        // The other valve is untouched: its pulse ends where it was latched to.
        assert_eq!(
            w1.valve_edges(EXHAUST),
            &[CoilEdge {
                time_s: 0.5 / 60.0,
                on: false
            }]
        );
        // Without the cut the charging coil would still be on through window 2.
        let mut plain = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        plain.window(0, [0.9, 0.5]);
        assert!(plain.window(1, [0.0, 0.0]).valve_edges(CHARGE).is_empty());
        assert!(plain.window(2, [0.0, 0.0]).final_on(CHARGE));
        // After the cut nothing is pending: window 2 has no edge, window 3 latches edge 1
        // (16.667 ms) again as usual.
        let w2 = pwm.window(2, [0.0, 0.0]);
        assert_eq!(w2.initial_on, [false, false]);
        assert!(w2.valve_edges(CHARGE).is_empty());
        let w3 = pwm.window(3, [0.3, 0.0]);
        assert_eq!(
            w3.valve_edges(CHARGE),
            &[CoilEdge {
                time_s: 1.0 / 60.0,
                on: true
            }]
        );
    }

    #[test]
    fn cut_overrides_duty_one_and_a_carrier_edge_in_the_window() {
        let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        for k in 0..3 {
            pwm.window(k, [1.0, 0.0]);
        }
        // Window 3 = [15, 20 ms) holds carrier edge 1; the cut wins over duty 1.
        let w3 = pwm.window_cut(3, [1.0, 1.0], [true, true]);
        assert_eq!(w3.initial_on, [true, false]);
        assert_eq!(
            w3.valve_edges(CHARGE),
            &[CoilEdge {
                time_s: 0.015,
                on: false
            }]
        );
        assert!(w3.valve_edges(EXHAUST).is_empty());
        assert_eq!(w3.on_time_s(CHARGE) + w3.on_time_s(EXHAUST), 0.0);
        // A cut of coils that are already off emits nothing.
        let w4 = pwm.window_cut(4, [0.5, 0.5], [true, true]);
        assert_eq!(w4.initial_on, [false, false]);
        assert_eq!(w4.n_edges, [0, 0]);
    }

    proptest! {
        #[test]
        fn on_time_over_whole_periods_matches_latched_duties(
            duties in proptest::collection::vec(-0.2f64..1.2, 60..240),
        ) {
            // Sum of the latched duties over the carrier edges equals the total on-time · f,
            // provided the run ends with the coils off long enough (pad with zero duty).
            let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
            let mut on = 0.0;
            let mut expected = 0.0;
            let n_samples = duties.len() as u64 + 10;
            for k in 0..n_samples {
                let d = duties.get(k as usize).copied().unwrap_or(0.0);
                let s = pwm.window(k, [d, 0.0]);
                on += s.on_time_s(0);
                let edges_in_window = (0..).map(|n: u64| n as f64 / CARRIER_HZ)
                    .skip_while(|&t| t < s.t_start_s)
                    .take_while(|&t| t < s.t_end_s)
                    .count();
                expected += edges_in_window as f64 * sanitize_duty(d) / CARRIER_HZ;
            }
            prop_assert!((on - expected).abs() < 1e-9, "{} vs {}", on, expected);
        }
    }
}

/// The source text of the safety core, for the generator of the Python mirrors
/// (`tools/wire-mirrors`): its command modes, safety states and rejection reasons.
#[doc(hidden)]
pub mod source_text {
    pub const SAFETY: &str = include_str!("safety.rs");
}
