//! The controller stage: what the controller runs in an episode — ARC, SMC or PID tracking a
//! trajectory, the inner pressure loop tracking a multi-sine (identification), the relay
//! tuner, or one run of the valve bench — stepped on measurements.

use frsba_control::{
    Arc, BenchRun, ControlOutput, Controller, ControllerModel, Pid, PidGains, PressureLoop,
    Reference, RelayTuner,
};
use frsba_sensor::Measurement;
use frsba_signal::{Multisine, Trajectory};

use crate::config::ConfigSet;
use crate::io::{control_input, reference_from};
use crate::{ControllerKind, StageError};

/// A controller of the comparison; `pid_gains` are used by the PID only.
pub fn build_controller(
    kind: ControllerKind,
    configs: &ConfigSet,
    model: &ControllerModel,
    pid_gains: PidGains,
) -> Result<Box<dyn Controller + Send>, StageError> {
    let ts = configs.study.timing.sample_time_s();
    Ok(match kind {
        ControllerKind::Pid => Box::new(Pid::new(configs.control.pid.with_gains(pid_gains), ts)?),
        ControllerKind::Smc => Box::new(Arc::smc(configs.control.smc.clone(), model.clone(), ts)?),
        ControllerKind::Arc => Box::new(Arc::new(configs.control.arc.clone(), model.clone(), ts)?),
    })
}

enum Task {
    Track(Box<dyn Controller + Send>, Trajectory),
    Excite {
        pressure_loop: Box<PressureLoop>,
        signal: Box<Multisine>,
        precharge: u64,
    },
    Relay(Box<RelayTuner>),
    Bench(Box<BenchRun>),
    Staircase {
        pressure_loop: Box<PressureLoop>,
        levels: StaircaseLevels,
    },
}

/// The levels of the reachability staircase: level i is `i · step_kpa` (i = 0 … levels − 1),
/// each held for `hold_samples`; the last one is held from then on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaircaseLevels {
    pub step_kpa: f64,
    pub levels: u64,
    pub hold_samples: u64,
}

impl StaircaseLevels {
    /// The desired pressure at sample `k`, kPa.
    pub fn level_kpa(&self, k: u64) -> f64 {
        let i = (k / self.hold_samples.max(1)).min(self.levels.saturating_sub(1));
        i as f64 * self.step_kpa
    }

    /// Samples the whole staircase takes.
    pub fn n_samples(&self) -> u64 {
        self.levels * self.hold_samples
    }

    fn validate(&self) -> Result<(), StageError> {
        let bad = |field: &'static str, value: String, reason: &'static str| {
            Err(StageError::Staircase {
                field,
                value,
                reason,
            })
        };
        if !(self.step_kpa.is_finite() && self.step_kpa >= 0.0) {
            return bad(
                "step_kpa",
                self.step_kpa.to_string(),
                "must be a finite pressure ≥ 0",
            );
        }
        if self.levels == 0 {
            return bad("levels", "0".into(), "must be at least 1");
        }
        if self.hold_samples == 0 {
            return bad("hold_samples", "0".into(), "must be at least 1");
        }
        Ok(())
    }
}

/// One episode's controller.
pub struct ControllerStage {
    task: Task,
    sample_hz: f64,
    relay_setpoint_deg: f64,
}

impl std::fmt::Debug for ControllerStage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let task = match &self.task {
            Task::Track(c, t) => format!("track {} with {}", t.name(), c.name()),
            Task::Excite { precharge, .. } => format!("excite (precharge {precharge})"),
            Task::Relay(_) => "relay".to_string(),
            Task::Bench(b) => format!("valve bench run {:?}", b.config()),
            Task::Staircase { levels, .. } => format!("staircase {levels:?}"),
        };
        f.debug_struct("ControllerStage")
            .field("task", &task)
            .finish()
    }
}

impl ControllerStage {
    fn with(task: Task, configs: &ConfigSet) -> Self {
        Self {
            task,
            sample_hz: configs.study.timing.sample_hz,
            relay_setpoint_deg: configs.control.relay.setpoint_deg,
        }
    }

    /// `kind` tracking the trajectory named `trajectory` with the identified `model`.
    pub fn track(
        kind: ControllerKind,
        configs: &ConfigSet,
        model: &ControllerModel,
        pid_gains: PidGains,
        trajectory: &str,
    ) -> Result<Self, StageError> {
        let t = configs
            .trajectories
            .get(trajectory)
            .cloned()
            .ok_or_else(|| StageError::UnknownTrajectory(trajectory.to_string()))?;
        let c = build_controller(kind, configs, model, pid_gains)?;
        Ok(Self::tracking(c, t, configs))
    }

    /// `controller` tracking `trajectory`.
    pub fn tracking(
        controller: Box<dyn Controller + Send>,
        trajectory: Trajectory,
        configs: &ConfigSet,
    ) -> Self {
        Self::with(Task::Track(controller, trajectory), configs)
    }

    /// The inner pressure loop tracking record `record`'s multi-sine (1: Data 1, 2: Data 2)
    /// over `range_kpa` (where the study placed it; `None`: study.toml's `min`/`max`), holding
    /// its initial value for the first `precharge` samples.
    pub fn excite(
        configs: &ConfigSet,
        model: &ControllerModel,
        record: u8,
        range_kpa: Option<[f64; 2]>,
        precharge: u64,
    ) -> Result<Self, StageError> {
        let data = match record {
            1 => &configs.study.data1,
            2 => &configs.study.data2,
            other => return Err(StageError::UnknownRecord(other)),
        };
        let mut spec = data.signal.clone();
        if let Some([min, max]) = range_kpa {
            (spec.min, spec.max) = (min, max);
        }
        let signal = Multisine::design(&spec)?;
        let ts = configs.study.timing.sample_time_s();
        let pressure_loop =
            PressureLoop::new(configs.control.pressure_loop.clone(), model.clone(), ts)?;
        Ok(Self::exciting(pressure_loop, signal, precharge, configs))
    }

    /// `pressure_loop` tracking `signal` as the desired pressure, holding its initial value for
    /// the first `precharge` samples (sample `precharge` is the record's t = 0).
    pub fn exciting(
        pressure_loop: PressureLoop,
        signal: Multisine,
        precharge: u64,
        configs: &ConfigSet,
    ) -> Self {
        Self::with(
            Task::Excite {
                pressure_loop: Box::new(pressure_loop),
                signal: Box::new(signal),
                precharge,
            },
            configs,
        )
    }

    /// The tracking controller's name (`ARC`, …), or what else the stage runs.
    pub fn name(&self) -> &str {
        match &self.task {
            Task::Track(c, _) => c.name(),
            Task::Excite { .. } => "pressure loop",
            Task::Relay(_) => "relay",
            Task::Bench(_) => "valve bench",
            Task::Staircase { .. } => "staircase",
        }
    }

    /// The reachability staircase: the inner pressure loop on `model` holding each of
    /// `levels` in turn (the desired pressure's rate 0).
    pub fn staircase(
        configs: &ConfigSet,
        model: &ControllerModel,
        levels: StaircaseLevels,
    ) -> Result<Self, StageError> {
        levels.validate()?;
        let ts = configs.study.timing.sample_time_s();
        let pressure_loop =
            PressureLoop::new(configs.control.pressure_loop.clone(), model.clone(), ts)?;
        Ok(Self::with(
            Task::Staircase {
                pressure_loop: Box::new(pressure_loop),
                levels,
            },
            configs,
        ))
    }

    /// One run of the valve bench.
    pub fn bench(run: BenchRun, configs: &ConfigSet) -> Self {
        Self::with(Task::Bench(Box::new(run)), configs)
    }

    /// The valve bench's run, in a bench episode (its record once it is over).
    pub fn bench_run(&self) -> Option<&BenchRun> {
        match &self.task {
            Task::Bench(b) => Some(b),
            _ => None,
        }
    }

    /// The relay tuner, in a relay episode (its result once it has one).
    pub fn relay_tuner(&self) -> Option<&RelayTuner> {
        match &self.task {
            Task::Relay(t) => Some(t),
            _ => None,
        }
    }

    /// The relay tuner around the configured setpoint.
    pub fn relay(configs: &ConfigSet) -> Self {
        Self::with(
            Task::Relay(Box::new(RelayTuner::new(configs.control.relay.clone()))),
            configs,
        )
    }

    /// Step 3 of a period: the output for sample `k` and the reference it used (the same
    /// calls as the in-process `track`, `excite` and relay-tuning loops).
    pub fn step(&mut self, k: u64, m: &Measurement) -> (ControlOutput, Reference) {
        match &mut self.task {
            Task::Track(ctrl, trajectory) => {
                let reference = reference_from(&trajectory.sample(m.time_s));
                (ctrl.step(&control_input(m, reference)), reference)
            }
            Task::Excite {
                pressure_loop,
                signal,
                precharge,
            } => {
                let (pvd, rate) = if k < *precharge {
                    (signal.value(0.0), 0.0)
                } else {
                    let t = (k - *precharge) as f64 / self.sample_hz;
                    let [pvd, rate, _, _] = signal.derivatives(t);
                    (pvd, rate)
                };
                let reference = Reference {
                    angle_deg: pvd,
                    rate_dps: rate,
                    ..Reference::default()
                };
                (
                    pressure_loop.step(m.chamber_kpa, m.supply_kpa, pvd, rate),
                    reference,
                )
            }
            Task::Relay(tuner) => {
                let reference = Reference {
                    angle_deg: self.relay_setpoint_deg,
                    ..Reference::default()
                };
                (tuner.step(&control_input(m, reference)), reference)
            }
            Task::Bench(run) => {
                // The reference is the run's start pressure (kPa), as for the pressure loop.
                let reference = Reference {
                    angle_deg: run.config().start_kpa,
                    ..Reference::default()
                };
                (run.step(k, m.chamber_kpa), reference)
            }
            Task::Staircase {
                pressure_loop,
                levels,
            } => {
                let level = levels.level_kpa(k);
                let reference = Reference {
                    angle_deg: level,
                    ..Reference::default()
                };
                (
                    pressure_loop.step(m.chamber_kpa, m.supply_kpa, level, 0.0),
                    reference,
                )
            }
        }
    }
}
