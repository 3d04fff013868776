//! The transport seam of the study: every experiment (excitation, relay, tracking) goes through
//! a [`Runner`]. [`InProcess`] calls the cores directly through the [`SimulatedRig`]; the
//! pipeline crate implements the same trait over iceoryx2, so `frsba study --transport ipc`
//! runs exactly this study's logic with every sample crossing processes.
//!
//! [`SimulatedRig`]: crate::rig::SimulatedRig

use frsba_control::ControllerModel;
use frsba_plant::PlantConfig;
use frsba_signal::Trajectory;

use crate::StudyError;
use crate::claims::ControllerKind;
use crate::closed_loop::TrackingRun;
use crate::config::{ConfigSet, ExcitationConfig};
use crate::identification::{Excitation, excitation_run};
use crate::study::tracking_run;
use crate::tuning::{RelayTuning, relay_tuning};

/// Runs one experiment on the plant `plant` (the configured plant with its noise seed).
pub trait Runner {
    /// The inner pressure loop tracking `data`'s multi-sine (Data 1 or Data 2).
    fn excite(
        &mut self,
        configs: &ConfigSet,
        plant: &PlantConfig,
        model: &ControllerModel,
        data: &ExcitationConfig,
    ) -> Result<Excitation, StudyError>;

    /// The relay experiment and the PID gains it gives.
    fn relay(
        &mut self,
        configs: &ConfigSet,
        plant: &PlantConfig,
    ) -> Result<RelayTuning, StudyError>;

    /// One controller tracking one trajectory.
    fn track(
        &mut self,
        kind: ControllerKind,
        configs: &ConfigSet,
        plant: &PlantConfig,
        model: &ControllerModel,
        tuning: &RelayTuning,
        trajectory: &Trajectory,
        duration_s: f64,
    ) -> Result<TrackingRun, StudyError>;
}

/// The cores called in one process.
#[derive(Debug, Default, Clone, Copy)]
pub struct InProcess;

impl Runner for InProcess {
    fn excite(
        &mut self,
        configs: &ConfigSet,
        plant: &PlantConfig,
        model: &ControllerModel,
        data: &ExcitationConfig,
    ) -> Result<Excitation, StudyError> {
        excitation_run(configs, plant, model, data)
    }

    fn relay(
        &mut self,
        configs: &ConfigSet,
        plant: &PlantConfig,
    ) -> Result<RelayTuning, StudyError> {
        relay_tuning(configs, plant)
    }

    fn track(
        &mut self,
        kind: ControllerKind,
        configs: &ConfigSet,
        plant: &PlantConfig,
        model: &ControllerModel,
        tuning: &RelayTuning,
        trajectory: &Trajectory,
        duration_s: f64,
    ) -> Result<TrackingRun, StudyError> {
        tracking_run(kind, configs, plant, model, tuning, trajectory, duration_s)
    }
}

/// Makes one runner per worker thread (an IPC runner owns a pipeline).
pub type RunnerFactory<'a> = dyn Fn(usize) -> Result<Box<dyn Runner>, StudyError> + Sync + 'a;
