//! One run of the valve bench (docs/model.md §2.5) as a lab runs it, on the measured chamber
//! pressure only and with no model of the plant:
//!
//! 1. **reach**: a model-free on/off rule brings the chamber to the run's start pressure —
//!    the charging valve fully open while the reading is below it (or the exhaust fully open
//!    while above), both closed once it is reached;
//! 2. **hold**: both valves closed for `hold_samples`, then until the next sample on which a
//!    carrier edge falls (every `period_samples`), so the run's pattern starts on an edge;
//! 3. **run**: the valve under test at the fixed `duty`, the other closed, for whole blocks of
//!    `period_samples` (three carrier periods at 200/60 Hz); the run ends on the first block
//!    boundary, at least two blocks in, where the reading has moved `span_kpa` from its start,
//!    or after `max_blocks` blocks. The samples from the run's first to its last
//!    ([`BenchRun::record`]) are what `frsba_ident::run_rate` estimates κ·v(u) from.
//!
//! A pure step core like the relay tuner: the measured pressure and the sample index in, duties
//! and mode out.

use frsba_config::{Invalid, Validate, in_range, positive};

use crate::{ControlError, ControlOutput, Mode};

/// One run's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchRunConfig {
    /// The valve under test: 0 charging, 1 exhaust.
    pub valve: usize,
    /// Chamber pressure the run starts from, kPa gauge.
    pub start_kpa: f64,
    /// The fixed duty of the run, 0..=1.
    pub duty: f64,
    /// Samples both valves stay closed once the start pressure is reached.
    pub hold_samples: u64,
    /// Samples between two samples on a carrier edge (10 at 200 Hz and 60 Hz).
    pub period_samples: u64,
    /// The run ends once the reading has moved this far from its start, kPa.
    pub span_kpa: f64,
    /// ... or after this many blocks of `period_samples` (at least 2).
    pub max_blocks: u64,
    /// The reach phase gives up after this many samples (the run then ends without a record).
    pub reach_timeout_samples: u64,
}

impl Validate for BenchRunConfig {
    fn validate(&self) -> Result<(), Invalid> {
        if self.valve > 1 {
            return Err(Invalid::new(
                "valve",
                self.valve,
                "must be 0 (charging) or 1 (exhaust)",
            ));
        }
        in_range("start_kpa", self.start_kpa, 0.0, 1000.0)?;
        in_range("duty", self.duty, 0.0, 1.0)?;
        if self.period_samples == 0 {
            return Err(Invalid::new("period_samples", 0, "must be at least 1"));
        }
        positive("span_kpa", self.span_kpa)?;
        if self.max_blocks < 2 {
            return Err(Invalid::new(
                "max_blocks",
                self.max_blocks,
                "must be at least 2 (a block of phases and one to compare it with)",
            ));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Bringing the chamber to the start pressure; `charging` once decided.
    Reach { charging: Option<bool> },
    /// Both closed until `until`, then until a sample on a carrier edge.
    Hold { until: u64 },
    /// The valve at `duty` since sample `start` (reading `start_kpa` there).
    Run { start: u64, start_kpa: f64 },
    /// Finished: the record's first and last sample, if the run happened.
    Done { record: Option<(u64, u64)> },
}

/// One run of the bench (module docs).
#[derive(Debug, Clone)]
pub struct BenchRun {
    cfg: BenchRunConfig,
    phase: Phase,
    first_k: Option<u64>,
}

impl BenchRun {
    pub fn new(cfg: BenchRunConfig) -> Result<Self, ControlError> {
        cfg.validate().map_err(ControlError::Config)?;
        Ok(Self {
            cfg,
            phase: Phase::Reach { charging: None },
            first_k: None,
        })
    }

    pub fn config(&self) -> &BenchRunConfig {
        &self.cfg
    }

    /// The run is over (with or without a record).
    pub fn is_done(&self) -> bool {
        matches!(self.phase, Phase::Done { .. })
    }

    /// The first and last sample of the fixed-duty run (inclusive), once it is over; `None`
    /// while it runs, or if the start pressure was never reached.
    pub fn record(&self) -> Option<(u64, u64)> {
        match self.phase {
            Phase::Done { record } => record,
            _ => None,
        }
    }

    /// True when the reach phase gave up.
    pub fn timed_out(&self) -> bool {
        matches!(self.phase, Phase::Done { record: None })
    }

    fn output(&self, mode: Mode, duty: f64, chamber_kpa: f64) -> ControlOutput {
        let mut out = ControlOutput {
            mode,
            desired_pressure_kpa: self.cfg.start_kpa,
            s2: chamber_kpa - self.cfg.start_kpa,
            ..ControlOutput::HOLD
        };
        if let Some(v) = mode.valve_index() {
            out.duty[v] = duty;
        }
        out
    }

    fn hold(&self, chamber_kpa: f64) -> ControlOutput {
        self.output(Mode::Hold, 0.0, chamber_kpa)
    }

    /// One sample: its index `k` and the measured chamber pressure. A non-finite reading holds
    /// both valves closed (and a run under way goes on: its estimate checks the record).
    pub fn step(&mut self, k: u64, chamber_kpa: f64) -> ControlOutput {
        let first = *self.first_k.get_or_insert(k);
        let cfg = self.cfg;
        let finite = chamber_kpa.is_finite();
        match self.phase {
            Phase::Reach { charging } => {
                if k.saturating_sub(first) >= cfg.reach_timeout_samples {
                    self.phase = Phase::Done { record: None };
                    return self.hold(chamber_kpa);
                }
                if !finite {
                    return self.hold(chamber_kpa);
                }
                let charging = charging.unwrap_or(chamber_kpa < cfg.start_kpa);
                let reached = if charging {
                    chamber_kpa >= cfg.start_kpa
                } else {
                    chamber_kpa <= cfg.start_kpa
                };
                if reached {
                    self.phase = Phase::Hold {
                        until: k + cfg.hold_samples,
                    };
                    return self.step(k, chamber_kpa);
                }
                self.phase = Phase::Reach {
                    charging: Some(charging),
                };
                if charging {
                    self.output(Mode::Charge, 1.0, chamber_kpa)
                } else {
                    self.output(Mode::Exhaust, 1.0, chamber_kpa)
                }
            }
            Phase::Hold { until } => {
                if k >= until && k.is_multiple_of(cfg.period_samples) && finite {
                    self.phase = Phase::Run {
                        start: k,
                        start_kpa: chamber_kpa,
                    };
                    return self.step(k, chamber_kpa);
                }
                self.hold(chamber_kpa)
            }
            Phase::Run { start, start_kpa } => {
                let elapsed = k - start;
                let p = cfg.period_samples;
                let on_boundary = elapsed >= 2 * p && elapsed.is_multiple_of(p);
                let moved = finite && (chamber_kpa - start_kpa).abs() >= cfg.span_kpa;
                if on_boundary && (moved || elapsed >= cfg.max_blocks * p) {
                    self.phase = Phase::Done {
                        record: Some((start, k)),
                    };
                    return self.hold(chamber_kpa);
                }
                let mode = if cfg.valve == 0 {
                    Mode::Charge
                } else {
                    Mode::Exhaust
                };
                self.output(mode, cfg.duty, chamber_kpa)
            }
            Phase::Done { .. } => self.hold(chamber_kpa),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(valve: usize, duty: f64) -> BenchRunConfig {
        BenchRunConfig {
            valve,
            start_kpa: 30.0,
            duty,
            hold_samples: 5,
            period_samples: 10,
            span_kpa: 4.0,
            max_blocks: 6,
            reach_timeout_samples: 200,
        }
    }

    /// A chamber that moves by `rate` kPa per sample per unit of duty of the active valve.
    fn drive(run: &mut BenchRun, mut p: f64, rate: f64) -> Vec<(u64, f64, ControlOutput)> {
        let mut log = Vec::new();
        for k in 0..400 {
            let out = run.step(k, p);
            log.push((k, p, out));
            if run.is_done() {
                break;
            }
            p += rate * (out.duty[0] - out.duty[1]);
        }
        log
    }

    #[test]
    fn reaches_holds_aligns_and_runs_whole_blocks() {
        let mut run = BenchRun::new(cfg(0, 0.5)).unwrap();
        let log = drive(&mut run, 0.0, 2.0);
        // Charging at duty 1 until 30 kPa (15 samples), closed from there.
        assert!(
            log[..15]
                .iter()
                .all(|(_, _, o)| o.mode == Mode::Charge && o.duty == [1.0, 0.0])
        );
        assert_eq!(log[15].2.mode, Mode::Hold);
        let (start, end) = run.record().unwrap();
        // Held 5 samples (to 20), then the run starts on the next edge sample: 20.
        assert_eq!(start, 20);
        assert!(log[16..20].iter().all(|(_, _, o)| o.mode == Mode::Hold));
        assert_eq!(log[20].2.duty, [0.5, 0.0]);
        // 1 kPa per sample: 4 kPa after 4 samples, but at least two blocks: sample 40.
        assert_eq!(end, 40);
        assert_eq!((end - start) % 10, 0);
        assert_eq!(log.last().unwrap().2.mode, Mode::Hold);
        assert!(!run.timed_out());
    }

    #[test]
    fn exhausts_down_to_the_start_and_stops_after_max_blocks_without_flow() {
        let mut run = BenchRun::new(cfg(1, 0.0)).unwrap();
        let log = drive(&mut run, 50.0, 3.0);
        assert_eq!(log[0].2.mode, Mode::Exhaust);
        assert_eq!(log[0].2.duty, [0.0, 1.0]);
        let (start, end) = run.record().unwrap();
        // Duty 0 moves nothing: the run lasts max_blocks = 6 blocks.
        assert_eq!(end - start, 60);
        assert_eq!(start % 10, 0);
    }

    #[test]
    fn a_start_never_reached_times_out_closed() {
        let mut run = BenchRun::new(cfg(0, 1.0)).unwrap();
        let log = drive(&mut run, 0.0, 0.0);
        assert!(run.timed_out() && run.record().is_none());
        assert_eq!(log.len(), 201);
        assert_eq!(log.last().unwrap().2.duty, [0.0, 0.0]);
        // A non-finite reading closes both valves.
        let mut run = BenchRun::new(cfg(0, 1.0)).unwrap();
        assert_eq!(run.step(0, f64::NAN).duty, [0.0, 0.0]);
    }

    #[test]
    fn settings_are_validated_by_field() {
        let bad = |edit: &dyn Fn(&mut BenchRunConfig), field: &str| {
            let mut c = cfg(0, 0.5);
            edit(&mut c);
            let Err(ControlError::Config(e)) = BenchRun::new(c) else {
                panic!("{field} accepted")
            };
            assert_eq!(e.field, field);
        };
        bad(&|c| c.valve = 2, "valve");
        bad(&|c| c.duty = 1.5, "duty");
        bad(&|c| c.max_blocks = 1, "max_blocks");
        bad(&|c| c.period_samples = 0, "period_samples");
        bad(&|c| c.span_kpa = 0.0, "span_kpa");
    }
}
