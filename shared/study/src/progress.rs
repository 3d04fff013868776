//! Progress lines for long work (the study, real-time runs): simulated time done, the share of
//! the whole and the time left at the rate so far. Only the text is made here; whether it is
//! shown (on a terminal, never in pipes or CI) is the caller's decision.

/// `"{what}: 48.0 of 120.0 s simulated (40 %), ETA 3 s"`.
pub fn line(what: &str, done_s: f64, total_s: f64, elapsed_s: f64) -> String {
    let share = if total_s > 0.0 {
        (done_s / total_s).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let eta = if done_s > 0.0 {
        format!("{:.0} s", elapsed_s / done_s * (total_s - done_s).max(0.0))
    } else {
        "?".to_string()
    };
    format!(
        "{what}: {done_s:.1} of {total_s:.1} s simulated ({:.0} %), ETA {eta}",
        100.0 * share
    )
}

/// Reports every `every_s` of wall time from the start (wall time 0; the first report comes
/// after one period, when the rate says something), and once more at the end.
#[derive(Debug, Clone)]
pub struct Throttle {
    every_s: f64,
    last_s: f64,
}

impl Throttle {
    pub fn new(every_s: f64) -> Self {
        Self {
            every_s,
            last_s: 0.0,
        }
    }

    /// Whether to report now, at wall time `now_s`; `last` forces the final report.
    pub fn due(&mut self, now_s: f64, last: bool) -> bool {
        let due = last || now_s - self.last_s >= self.every_s;
        if due {
            self.last_s = now_s;
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_says_done_total_share_and_time_left() {
        assert_eq!(
            line("run", 48.0, 120.0, 2.0),
            "run: 48.0 of 120.0 s simulated (40 %), ETA 3 s"
        );
        assert_eq!(
            line("run", 0.0, 10.0, 0.0),
            "run: 0.0 of 10.0 s simulated (0 %), ETA ?"
        );
        assert!(line("x", 12.0, 10.0, 1.0).contains("(100 %), ETA 0 s"));
    }

    #[test]
    fn the_throttle_reports_every_period_and_at_the_end() {
        let mut t = Throttle::new(0.5);
        assert!(!t.due(0.0, false));
        assert!(!t.due(0.4, false));
        assert!(t.due(0.6, false));
        assert!(!t.due(0.7, false));
        assert!(t.due(0.8, true));
    }
}
