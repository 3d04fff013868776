//! The transport seam of the study: every experiment (valve bench, reachability staircase,
//! excitation, relay, tracking) goes through
//! a [`Runner`]. [`InProcess`] calls the cores directly through the [`SimulatedRig`]; the
//! pipeline crate implements the same trait over iceoryx2, so `frsba study --transport ipc`
//! runs exactly this study's logic with every sample crossing processes.
//!
//! A runner *is* the hardware: it owns the plant it runs the experiments on (the simulated
//! plant's configuration for [`InProcess`], the services' own for the pipeline, a real bench
//! for hardware), and the study hands it only what a lab chooses — the experiment, the
//! controller and its model, and the noise seed of the simulated sensors (which hardware
//! ignores). Identification and control therefore never see the plant's configuration.
//!
//! [`SimulatedRig`]: crate::rig::SimulatedRig

use frsba_control::{BenchRunConfig, ControllerModel};
use frsba_plant::PlantConfig;
use frsba_signal::Trajectory;
use frsba_stages::plant_with_seed;

use crate::StudyError;
use crate::claims::ControllerKind;
use crate::closed_loop::TrackingRun;
use crate::config::{ConfigSet, ExcitationConfig};
use crate::identification::{BenchRecord, Excitation, bench_run_on, excitation_run};
use crate::reach::{Staircase, StaticMap, measure_static_map};
use crate::study::tracking_run;
use crate::tuning::{RelayTuning, relay_tuning};

/// Runs one experiment on the runner's own plant; `seed` is the noise seed of the simulated
/// sensors for that experiment (a real bench ignores it).
pub trait Runner {
    /// The inner pressure loop tracking `data`'s multi-sine (Data 1 or Data 2).
    fn excite(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        data: &ExcitationConfig,
    ) -> Result<Excitation, StudyError>;

    /// The reachability staircase ([`crate::reach::Staircase`]): the inner pressure loop on
    /// `model` holding each level in turn; the measured static map pressure → angle.
    fn static_map(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        staircase: &Staircase,
    ) -> Result<StaticMap, StudyError>;

    /// The relay experiment and the PID gains it gives.
    fn relay(&mut self, configs: &ConfigSet, seed: u64) -> Result<RelayTuning, StudyError>;

    /// One run of the valve bench ([`frsba_control::BenchRun`]): the chamber brought to the
    /// run's start pressure and held, then one valve at a fixed duty; the measured record of
    /// the fixed-duty part.
    fn bench_run(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        run: &BenchRunConfig,
    ) -> Result<BenchRecord, StudyError>;

    /// One controller tracking one trajectory.
    fn track(
        &mut self,
        kind: ControllerKind,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        tuning: &RelayTuning,
        trajectory: &Trajectory,
        duration_s: f64,
    ) -> Result<TrackingRun, StudyError>;
}

/// The cores called in one process, on a [`SimulatedRig`] of the plant it owns.
///
/// [`SimulatedRig`]: crate::rig::SimulatedRig
#[derive(Debug, Clone)]
pub struct InProcess {
    plant: PlantConfig,
}

impl InProcess {
    /// A runner simulating `plant` (its noise seed is replaced by each experiment's).
    pub fn new(plant: PlantConfig) -> Self {
        Self { plant }
    }

    /// The plant this runner simulates.
    pub fn plant(&self) -> &PlantConfig {
        &self.plant
    }

    /// The plant with the sensor-noise seed of one experiment.
    fn seeded(&self, seed: u64) -> PlantConfig {
        plant_with_seed(&self.plant, seed)
    }
}

impl Runner for InProcess {
    fn excite(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        data: &ExcitationConfig,
    ) -> Result<Excitation, StudyError> {
        excitation_run(configs, &self.seeded(seed), model, data)
    }

    fn static_map(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        staircase: &Staircase,
    ) -> Result<StaticMap, StudyError> {
        measure_static_map(configs, &self.seeded(seed), model, staircase)
    }

    fn relay(&mut self, configs: &ConfigSet, seed: u64) -> Result<RelayTuning, StudyError> {
        relay_tuning(configs, &self.seeded(seed))
    }

    fn bench_run(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        run: &BenchRunConfig,
    ) -> Result<BenchRecord, StudyError> {
        bench_run_on(configs, &self.seeded(seed), run)
    }

    fn track(
        &mut self,
        kind: ControllerKind,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        tuning: &RelayTuning,
        trajectory: &Trajectory,
        duration_s: f64,
    ) -> Result<TrackingRun, StudyError> {
        let plant = self.seeded(seed);
        tracking_run(kind, configs, &plant, model, tuning, trajectory, duration_s)
    }
}

/// Makes one runner per worker thread (an IPC runner owns a pipeline).
pub type RunnerFactory<'a> = dyn Fn(usize) -> Result<Box<dyn Runner>, StudyError> + Sync + 'a;
