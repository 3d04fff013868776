//! Electromechanical valve delay (SPEC §2.4) and the event loop that walks a coil schedule.
//!
//! A coil switched on at t0 opens the valve at t0 + t_open only if the coil is still on then
//! (a shorter pulse never opens it); a coil switched off at t1 while the valve is open closes
//! it at t1 + t_close unless the coil comes on again before that (then it stays open). From
//! these two delays the averaged valve characteristic of the paper's Eq. 8 emerges: v = 0
//! below u_min = t_open/T, v = u − (t_open − t_close)/T up to u_sat = 1 − t_close/T, then 1.
//!
//! Simultaneous events: a valve transition due at t is applied before a coil edge at the same
//! t ("before that" is strict), so a pulse of exactly t_open opens the valve.

use frsba_valve::CoilSchedule;

/// One valve: its coil, its position, and at most one pending transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValveDelay {
    t_open_s: f64,
    t_close_s: f64,
    coil_on: bool,
    open: bool,
    /// When the valve will toggle (open → closed or closed → open), s.
    pending_s: Option<f64>,
}

impl ValveDelay {
    /// A closed valve with its coil off.
    pub fn new(t_open_s: f64, t_close_s: f64) -> Self {
        Self {
            t_open_s,
            t_close_s,
            coil_on: false,
            open: false,
            pending_s: None,
        }
    }

    /// Is the valve physically open?
    #[inline]
    pub fn is_open(&self) -> bool {
        self.open
    }

    /// The coil command currently applied.
    #[inline]
    pub fn coil_on(&self) -> bool {
        self.coil_on
    }

    /// Time of the pending transition, if any, s.
    #[inline]
    pub fn pending_s(&self) -> Option<f64> {
        self.pending_s
    }

    /// Apply a coil command at `t_s`.
    #[inline]
    pub fn set_coil(&mut self, on: bool, t_s: f64) {
        if on == self.coil_on {
            return;
        }
        self.coil_on = on;
        self.pending_s = match (on, self.open) {
            // Closed and energized: opens after the delay.
            (true, false) => Some(t_s + self.t_open_s),
            // Open (maybe closing) and energized again: stays open.
            (true, true) => None,
            // Open and released: closes after the delay.
            (false, true) => Some(t_s + self.t_close_s),
            // Closed (maybe opening) and released before opening: never opens.
            (false, false) => None,
        };
    }

    /// Apply the pending transition if it is due at or before `t_s`.
    #[inline]
    pub fn fire_due(&mut self, t_s: f64) {
        if self.pending_s.is_some_and(|p| p <= t_s) {
            self.open = !self.open;
            self.pending_s = None;
        }
    }
}

/// Both valves and the walk over a schedule's events.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ValvePair {
    pub(crate) valves: [ValveDelay; 2],
}

impl ValvePair {
    pub(crate) fn new(t_open_s: f64, t_close_s: f64) -> Self {
        let v = ValveDelay::new(t_open_s, t_close_s);
        Self { valves: [v, v] }
    }

    pub(crate) fn open(&self) -> [bool; 2] {
        [self.valves[0].is_open(), self.valves[1].is_open()]
    }

    /// Walk from `*time_s` to `schedule.t_end_s`, calling `segment(t_a, t_b, open)` for every
    /// interval over which both valve positions are constant (possibly of zero length), and
    /// leave `*time_s = t_end_s`.
    ///
    /// Pending transitions from earlier windows are honoured; a gap before `t_start_s` is
    /// walked with the coils unchanged; `initial_on` differing from the coil state is taken
    /// as an edge at `t_start_s`. Events at `t_end_s` belong to the next window. Edges before
    /// `*time_s` (an overlapping window) act at `*time_s`; a window that does not end after
    /// `*time_s` is ignored (time never runs backwards).
    #[inline]
    pub(crate) fn walk(
        &mut self,
        time_s: &mut f64,
        schedule: &CoilSchedule,
        mut segment: impl FnMut(f64, f64, [bool; 2]),
    ) {
        if schedule.t_end_s.is_nan() || schedule.t_end_s <= *time_s {
            return;
        }
        if *time_s < schedule.t_start_s {
            self.walk_until(time_s, schedule.t_start_s, None, &mut segment);
        }
        for v in 0..2 {
            self.valves[v].set_coil(schedule.initial_on[v], *time_s);
        }
        self.walk_until(time_s, schedule.t_end_s, Some(schedule), &mut segment);
    }

    #[inline]
    fn walk_until(
        &mut self,
        time_s: &mut f64,
        t_target_s: f64,
        schedule: Option<&CoilSchedule>,
        segment: &mut impl FnMut(f64, f64, [bool; 2]),
    ) {
        let mut next_edge = [0usize; 2];
        loop {
            let now = *time_s;
            let mut t_next = t_target_s;
            for v in 0..2 {
                if let Some(p) = self.valves[v].pending_s() {
                    t_next = t_next.min(p.max(now));
                }
                if let Some(edge) = schedule.and_then(|s| s.valve_edges(v).get(next_edge[v])) {
                    t_next = t_next.min(edge.time_s.max(now));
                }
            }
            segment(now, t_next, self.open());
            *time_s = t_next;
            if t_next >= t_target_s {
                return;
            }
            for v in 0..2 {
                self.valves[v].fire_due(t_next);
            }
            if let Some(s) = schedule {
                for v in 0..2 {
                    let edges = s.valve_edges(v);
                    while let Some(edge) = edges.get(next_edge[v]) {
                        if edge.time_s.max(now) > t_next {
                            break;
                        }
                        self.valves[v].set_coil(edge.on, t_next);
                        next_edge[v] += 1;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_valve::CoilEdge;

    #[test]
    fn short_pulse_never_opens() {
        let mut v = ValveDelay::new(0.003, 0.0015);
        v.set_coil(true, 0.0);
        assert_eq!(v.pending_s(), Some(0.003));
        v.fire_due(0.002);
        assert!(!v.is_open());
        v.set_coil(false, 0.0025);
        assert_eq!(v.pending_s(), None);
        v.fire_due(1.0);
        assert!(!v.is_open());
    }

    #[test]
    fn reenergizing_while_closing_keeps_it_open() {
        let mut v = ValveDelay::new(0.003, 0.0015);
        v.set_coil(true, 0.0);
        v.fire_due(0.003);
        assert!(v.is_open());
        v.set_coil(false, 0.010);
        assert_eq!(v.pending_s(), Some(0.0115));
        v.set_coil(true, 0.011);
        assert_eq!(v.pending_s(), None);
        v.fire_due(1.0);
        assert!(v.is_open());
        v.set_coil(false, 0.02);
        v.fire_due(0.02 + 0.0015);
        assert!(!v.is_open());
    }

    #[test]
    fn walk_splits_at_edges_and_transitions_across_windows() {
        let mut pair = ValvePair::new(0.003, 0.0015);
        let mut time = 0.0;
        // Window [0, 5 ms): charging coil on at 1 ms → opens at 4 ms.
        let mut s = CoilSchedule::constant(0.0, 0.005, [false; 2]);
        s.push_edge(
            0,
            CoilEdge {
                time_s: 0.001,
                on: true,
            },
        );
        let mut segs = Vec::new();
        pair.walk(&mut time, &s, |a, b, o| segs.push((a, b, o)));
        assert_eq!(time, 0.005);
        assert_eq!(
            segs,
            vec![
                (0.0, 0.001, [false, false]),
                (0.001, 0.001 + 0.003, [false, false]),
                (0.001 + 0.003, 0.005, [true, false]),
            ]
        );
        // Window [5, 10 ms): coil off at 6 ms → closes at 7.5 ms (a pending event inside).
        let mut s = CoilSchedule::constant(0.005, 0.010, [true, false]);
        s.push_edge(
            0,
            CoilEdge {
                time_s: 0.006,
                on: false,
            },
        );
        segs.clear();
        pair.walk(&mut time, &s, |a, b, o| segs.push((a, b, o)));
        assert_eq!(
            segs,
            vec![
                (0.005, 0.006, [true, false]),
                (0.006, 0.006 + 0.0015, [true, false]),
                (0.006 + 0.0015, 0.010, [false, false]),
            ]
        );
    }

    #[test]
    fn pending_transition_at_window_end_belongs_to_the_next_window() {
        // Binary-exact times: t_open = 1/256 s, window 1/128 s, edge at 1/256 s.
        let (t_open, t_end) = (1.0 / 256.0, 1.0 / 128.0);
        let mut pair = ValvePair::new(t_open, 0.0015);
        let mut time = 0.0;
        let mut s = CoilSchedule::constant(0.0, t_end, [false; 2]);
        s.push_edge(
            1,
            CoilEdge {
                time_s: t_open,
                on: true,
            },
        );
        pair.walk(&mut time, &s, |_, _, _| {});
        // Opens at exactly t_end: still closed at the end of this window.
        assert!(!pair.valves[1].is_open());
        assert_eq!(pair.valves[1].pending_s(), Some(t_end));
        let mut segs = Vec::new();
        let s = CoilSchedule::constant(t_end, 2.0 * t_end, [false, true]);
        pair.walk(&mut time, &s, |a, b, o| segs.push((a, b, o)));
        assert_eq!(
            segs,
            vec![
                (t_end, t_end, [false, false]),
                (t_end, 2.0 * t_end, [false, true])
            ]
        );
    }

    #[test]
    fn initial_on_mismatch_is_an_edge_at_window_start_and_gaps_are_walked() {
        let mut pair = ValvePair::new(0.003, 0.0015);
        let mut time = 0.0;
        // First window starts at 1 s with the coil already on: opens at 1.003 s.
        let s = CoilSchedule::constant(1.0, 1.005, [true, false]);
        let mut segs = Vec::new();
        pair.walk(&mut time, &s, |a, b, o| segs.push((a, b, o)));
        assert_eq!(
            segs,
            vec![
                (0.0, 1.0, [false, false]),
                (1.0, 1.0 + 0.003, [false, false]),
                (1.0 + 0.003, 1.005, [true, false]),
            ]
        );
        // A stale window (ending before now) changes nothing.
        let before = pair;
        let mut stale = CoilSchedule::constant(0.5, 0.505, [false, true]);
        stale.push_edge(
            0,
            CoilEdge {
                time_s: 0.502,
                on: false,
            },
        );
        segs.clear();
        pair.walk(&mut time, &stale, |a, b, o| segs.push((a, b, o)));
        assert!(segs.is_empty());
        assert_eq!(time, 1.005);
        assert_eq!(pair, before);
    }
}
