//! PID auto-tuning by the relay experiment (Åström–Hägglund), then the paper's refinement: for
//! the point-to-point trajectories larger Kp and Ki, for the tracking ones the base gains with a
//! stronger integral (SPEC §7.6; the scales are config, `[pid.refinement.*]`).

use frsba_control::{PidGains, RelayResult, refine, ziegler_nichols};
use frsba_plant::PlantConfig;
use frsba_signal::Trajectory;
use frsba_stages::ControllerStage;

use crate::StudyError;
use crate::closed_loop::LogRow;
use crate::config::ConfigSet;
use crate::rig::SimulatedRig;

/// The relay experiment's result and the gains derived from it.
#[derive(Debug, Clone)]
pub struct RelayTuning {
    pub result: RelayResult,
    /// Ziegler–Nichols PID gains from Ku, Tu.
    pub ziegler_nichols: PidGains,
    /// Refined for point-to-point trajectories (T1, T2).
    pub steps: PidGains,
    /// Refined for tracking trajectories (T3, T4).
    pub tracking: PidGains,
    /// The experiment, for the record.
    pub log: Vec<LogRow>,
}

impl RelayTuning {
    /// The gains for a trajectory: point-to-point ones get the `steps` refinement.
    pub fn gains_for(&self, trajectory: &Trajectory) -> PidGains {
        if trajectory.kind() == "steps" {
            self.steps
        } else {
            self.tracking
        }
    }
}

/// Run the relay on a fresh rig until the tuner has its result (or its timeout).
pub fn relay_tuning(configs: &ConfigSet, plant: &PlantConfig) -> Result<RelayTuning, StudyError> {
    let relay = &configs.control.relay;
    let mut rig = SimulatedRig::of(plant, configs)?;
    let mut stage = ControllerStage::relay(configs);
    let mut log = Vec::new();
    let result = loop {
        let p = rig.period(&mut stage);
        log.push(LogRow::of(&p, relay.setpoint_deg));
        let Some(tuner) = stage.relay_tuner() else {
            return Err(StudyError::RelayNoTuner);
        };
        if let Some(result) = tuner.result() {
            break result;
        }
        if tuner.timed_out() {
            return Err(StudyError::RelayTimeout {
                timeout_s: relay.timeout_s,
                cycles: tuner.cycles_completed(),
            });
        }
    };
    Ok(RelayTuning::from_result(result, configs, log))
}

impl RelayTuning {
    /// The gains that follow from a relay result: Ziegler–Nichols, then the refinement.
    pub fn from_result(result: RelayResult, configs: &ConfigSet, log: Vec<LogRow>) -> Self {
        let zn = ziegler_nichols(&result);
        let refinement = &configs.control.pid.refinement;
        Self {
            result,
            ziegler_nichols: zn,
            steps: refine(zn, &refinement.steps),
            tracking: refine(zn, &refinement.tracking),
            log,
        }
    }
}
