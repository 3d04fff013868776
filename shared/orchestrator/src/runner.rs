//! The study's [`Runner`] over IPC: every valve-bench run, staircase, excitation, relay and
//! tracking run of `frsba study --transport ipc` and of `frsba up`'s identification goes
//! through the four services of one pipeline.

use std::path::{Path, PathBuf};

use frsba_control::{BenchRunConfig, ControllerModel};
use frsba_signal::{Multisine, Trajectory};
use frsba_stages::ControllerKind;
use frsba_study::closed_loop::TrackingRun;
use frsba_study::config::ExcitationConfig;
use frsba_study::identification::{BenchRecord, Excitation, PRECHARGE_S};
use frsba_study::reach::{Staircase, StaticMap};
use frsba_study::runner::Runner;
use frsba_study::tuning::RelayTuning;
use frsba_study::{ConfigSet, StudyError};
use frsba_wire::Bus;
use iceoryx2::service::ipc;

use crate::OrchestratorError;
use crate::orchestrator::Orchestrator;
use frsba_pipeline::local::{LocalPipeline, OwnedDomain};

/// The orchestrator of a pipeline — one it started itself (one domain, one CPU), or one that
/// runs already (`frsba up`, where the `ident` service drives it).
#[derive(Debug)]
pub struct IpcRunner {
    orchestrator: Orchestrator<ipc::Service>,
    /// Tracking runs in real time (the identification's episodes: see
    /// [`Orchestrator::set_identification_realtime`]).
    realtime: bool,
    _bus: Option<Bus<ipc::Service>>,
    _services: Option<LocalPipeline>,
    /// The domain of the services this runner started: the last field, so it is dropped (and
    /// its files removed) after the bus and the services.
    _domain: Option<OwnedDomain>,
}

impl IpcRunner {
    /// Start the services from `bin_dir` with `config_dir` (and `plant`), pinned with the
    /// calling thread to `cpu`.
    pub fn start(
        bin_dir: &Path,
        config_dir: &Path,
        plant: Option<&Path>,
        sample_hz: f64,
        cpu: Option<usize>,
    ) -> Result<Self, OrchestratorError> {
        if let Some(c) = cpu {
            frsba_pipeline::pin_to_cpu(c)?;
        }
        let domain = OwnedDomain::new("study");
        let services = LocalPipeline::spawn(bin_dir, config_dir, plant, domain.name(), cpu)?;
        let bus = Bus::<ipc::Service>::new(domain.name(), "orchestrator")?;
        let orchestrator = Orchestrator::new(&bus, sample_hz)?;
        Ok(Self {
            orchestrator,
            realtime: false,
            _bus: Some(bus),
            _services: Some(services),
            _domain: Some(domain),
        })
    }

    /// The orchestrator, for runs the study's `Runner` does not cover (real time, benchmarks).
    pub fn orchestrator(&mut self) -> &mut Orchestrator<ipc::Service> {
        &mut self.orchestrator
    }

    /// The services this runner started (None when attached to running ones).
    pub fn services(&self) -> Option<&LocalPipeline> {
        self._services.as_ref()
    }

    /// The services this runner started, to add sinks or inject faults.
    pub fn services_mut(&mut self) -> Option<&mut LocalPipeline> {
        self._services.as_mut()
    }

    /// Drive services that already run in `bus`'s domain with `configs` (theirs). On a rig of
    /// real or emulated hardware (`configs.rig`) the identification's episodes run in real
    /// time, paced by the rig's clock, as everything there does; on the simulated rig in
    /// lockstep.
    pub fn attach(bus: &Bus<ipc::Service>, configs: &ConfigSet) -> Result<Self, OrchestratorError> {
        let mut orchestrator = Orchestrator::new(bus, configs.study.timing.sample_hz)?;
        orchestrator.set_identification_realtime(!configs.rig.is_simulated());
        Ok(Self {
            orchestrator,
            realtime: false,
            _bus: None,
            _services: None,
            _domain: None,
        })
    }
}

/// Arguments to start one [`IpcRunner`] per study worker thread.
#[derive(Debug, Clone)]
pub struct IpcRunnerSpec {
    pub bin_dir: PathBuf,
    pub config_dir: PathBuf,
    pub plant: Option<PathBuf>,
    pub sample_hz: f64,
    /// Tracking runs paced at 200 Hz on the monotonic clock.
    pub realtime: bool,
}

impl IpcRunnerSpec {
    /// Worker `t` gets its own pipeline on CPU `t` (modulo the CPUs there are).
    pub fn start(&self, t: usize) -> Result<Box<dyn Runner>, StudyError> {
        let cpus = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
        // Lockstep pipelines are pinned, one per CPU; real time leaves placement to the scheduler.
        let cpu = (!self.realtime).then_some(t % cpus);
        let mut runner = IpcRunner::start(
            &self.bin_dir,
            &self.config_dir,
            self.plant.as_deref(),
            self.sample_hz,
            cpu,
        )?;
        runner.realtime = self.realtime;
        Ok(Box::new(runner))
    }
}

impl IpcRunner {
    /// One tracking run in real time (`Orchestrator::track_realtime`).
    pub fn track_realtime(
        &mut self,
        kind: ControllerKind,
        model: &ControllerModel,
        pid_gains: frsba_control::PidGains,
        trajectory: &Trajectory,
        duration_s: f64,
        seed: u64,
        skip_s: f64,
    ) -> Result<(TrackingRun, crate::orchestrator::RealtimeStats), OrchestratorError> {
        self.orchestrator
            .track_realtime(kind, model, pid_gains, trajectory, duration_s, seed, skip_s)
    }
}

/// Which of study.toml's excitations `data` is: 1 (Data 1), 2 (Data 2), or None. The
/// multi-sine's `min`/`max` are not compared: the study places them
/// (`frsba_study::placement`), and the episode carries them.
pub fn excitation_selector(configs: &ConfigSet, data: &ExcitationConfig) -> Option<u8> {
    let is = |d: &ExcitationConfig| {
        let mut placed = d.signal.clone();
        (placed.min, placed.max) = (data.signal.min, data.signal.max);
        placed == data.signal && d.duration_s == data.duration_s
    };
    if is(&configs.study.data1) {
        Some(1)
    } else if is(&configs.study.data2) {
        Some(2)
    } else {
        None
    }
}

impl Runner for IpcRunner {
    /// The services simulate the plant they were started with; only the noise seed travels in
    /// the episode.
    fn excite(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        data: &ExcitationConfig,
    ) -> Result<Excitation, StudyError> {
        let Some(selector) = excitation_selector(configs, data) else {
            return Err(OrchestratorError::ExcitationNotInStudy.into());
        };
        let signal = Multisine::design(&data.signal)?;
        let range = [data.signal.min, data.signal.max];
        let log =
            self.orchestrator
                .excite(model, selector, range, PRECHARGE_S, data.duration_s, seed)?;
        Ok(Excitation { signal, log })
    }

    /// A staircase episode (`Orchestrator::static_map`).
    fn static_map(
        &mut self,
        _: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        staircase: &Staircase,
    ) -> Result<StaticMap, StudyError> {
        Ok(self.orchestrator.static_map(model, staircase, seed)?)
    }

    fn relay(&mut self, configs: &ConfigSet, seed: u64) -> Result<RelayTuning, StudyError> {
        let (result, log) = self.orchestrator.relay(&configs.control.relay, seed)?;
        Ok(RelayTuning::from_result(result, configs, log))
    }

    /// A bench episode (`Orchestrator::bench_run`).
    fn bench_run(
        &mut self,
        _: &ConfigSet,
        seed: u64,
        run: &BenchRunConfig,
    ) -> Result<BenchRecord, StudyError> {
        Ok(self.orchestrator.bench_run(run, seed)?)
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
        if self.realtime {
            return self
                .track_realtime(
                    kind,
                    model,
                    tuning.gains_for(trajectory),
                    trajectory,
                    duration_s,
                    seed,
                    configs.study.comparison.skip_s,
                )
                .map(|(run, _)| run)
                .map_err(StudyError::from);
        }
        Ok(self.orchestrator.track(
            kind,
            model,
            tuning.gains_for(trajectory),
            trajectory,
            duration_s,
            seed,
            configs.study.comparison.skip_s,
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_study::placement::with_range;

    /// A placed Data 1 or Data 2 (its min/max moved by the study) is still that record; another
    /// signal or duration is none of study.toml's.
    #[test]
    fn a_placed_excitation_is_still_its_record_and_another_signal_is_none() {
        let c = frsba_pipeline::testing::repository_configs();
        let (d1, d2) = (&c.study.data1, &c.study.data2);
        assert_eq!(excitation_selector(&c, d1), Some(1));
        assert_eq!(
            excitation_selector(&c, &with_range(d1, [15.1, 110.0])),
            Some(1)
        );
        assert_eq!(
            excitation_selector(&c, &with_range(d2, [3.0, 40.0])),
            Some(2)
        );
        let mut other = with_range(d1, [15.1, 110.0]);
        other.signal.seed += 1;
        assert_eq!(excitation_selector(&c, &other), None);
        let mut longer = d2.clone();
        longer.duration_s += 1.0;
        assert_eq!(excitation_selector(&c, &longer), None);
    }
}
