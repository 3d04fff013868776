//! The controller service: ARC, SMC or PID tracking the episode's trajectory, the inner
//! pressure loop of the excitation and staircase episodes, the relay tuner of the relay
//! episodes, one run of the valve bench in a bench episode — the same
//! [`ControllerStage`] the in-process study runs, one command per measurement, in order.
#![cfg_attr(test, allow(clippy::unwrap_used))]

use frsba_control::PidGains;
use frsba_pipeline::PipelineError;
use frsba_pipeline::chain::{answer_each, episode_error, is_tracking};
use frsba_pipeline::convert::{
    bench_from_wire, command_to_wire, header, measurement_from_wire, model_from_wire,
};
use frsba_pipeline::names::{CONTROLLER, ORCHESTRATOR, VALVE_DRIVER};
use frsba_stages::{ConfigSet, ControllerKind, ControllerStage, StageError, StaircaseLevels};
use frsba_wire::fault::Injector;
use frsba_wire::{
    Bus, ControllerCode, EpisodeKind, EpisodeSample, MeasurementSample, SourceId, topic,
};
use iceoryx2::service::Service;

/// The controller's own command line, beside the common service arguments.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ControllerArgs {
    /// Track with this controller instead of the episode's: a controller of another kind swapped
    /// in mid-run (`frsba-controller --kind pid`) takes over the running episode.
    #[arg(long, value_enum)]
    pub kind: Option<frsba_pipeline::args::Controller>,
    /// Which episodes to answer: every one, or only the identification's (excitation, relay),
    /// leaving tracking to a controller of another program (`frsba up --controller
    /// python:MODULE` runs one beside a Python controller that tracks).
    #[arg(long, value_enum, env = "FRSBA_CONTROLLER_EPISODES", default_value_t)]
    pub episodes: Served,
}

/// The episodes a controller answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Served {
    /// Tracking, excitation and relay.
    #[default]
    All,
    /// Excitation and relay only: a tracking episode is idle here.
    Identification,
}

/// The controller loop: `frsba/measurement` in, `frsba/command` out (rung to the valve driver
/// and the orchestrator), until the bus is asked to stop.
pub fn run<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
    args: &ControllerArgs,
) -> Result<(), PipelineError> {
    let sample_hz = configs.study.timing.sample_hz;
    let kind_override = args.kind.map(ControllerKind::from);
    answer_each(
        bus,
        CONTROLLER,
        (topic::MEASUREMENT, topic::COMMAND),
        &[VALVE_DRIVER, ORCHESTRATOR],
        faults,
        |e| {
            if args.episodes == Served::Identification && is_tracking(e) {
                tracing::info!(
                    episode = e.header.episode,
                    "tracking episode left to the tracking controller (--episodes identification)"
                );
                return Ok(None);
            }
            episode_stage(e, configs, kind_override)
        },
        |stage, episode, k, ms: &MeasurementSample| {
            let (output, reference) = stage.step(k, &measurement_from_wire(ms));
            let h = header(k, episode, sample_hz, SourceId::Controller);
            Ok(command_to_wire(h, k, &output, &reference))
        },
    )
}

/// The controller stage of an episode (None: an idle one). `kind_override` tracks with another
/// controller than the episode names (a controller swapped in mid-run).
fn episode_stage(
    e: &EpisodeSample,
    configs: &ConfigSet,
    kind_override: Option<ControllerKind>,
) -> Result<Option<ControllerStage>, PipelineError> {
    let model = model_from_wire(&e.model);
    let kind = e.episode_kind().map_err(|x| episode_error(e, x))?;
    let stage = match kind {
        EpisodeKind::Tracking => {
            let kind = match kind_override {
                Some(k) => k,
                None => match e.controller_code().map_err(|x| episode_error(e, x))? {
                    ControllerCode::Pid => ControllerKind::Pid,
                    ControllerCode::Smc => ControllerKind::Smc,
                    ControllerCode::Arc => ControllerKind::Arc,
                },
            };
            let gains = PidGains {
                kp: e.pid_gains[0],
                ki: e.pid_gains[1],
                kd: e.pid_gains[2],
            };
            ControllerStage::track(kind, configs, &model, gains, e.trajectory_name())
        }
        EpisodeKind::Excitation => {
            // [0, 0]: an episode that names no range runs study.toml's.
            let range = (e.signal_range_kpa != [0.0; 2]).then_some(e.signal_range_kpa);
            ControllerStage::excite(configs, &model, e.signal, range, e.precharge_samples)
        }
        EpisodeKind::Relay => Ok(ControllerStage::relay(configs)),
        EpisodeKind::Bench => frsba_control::BenchRun::new(bench_from_wire(e))
            .map(|run| ControllerStage::bench(run, configs))
            .map_err(StageError::from),
        EpisodeKind::Staircase => ControllerStage::staircase(
            configs,
            &model,
            StaircaseLevels {
                step_kpa: e.staircase_step_kpa,
                levels: e.staircase_levels,
                hold_samples: e.staircase_hold_samples,
            },
        ),
        EpisodeKind::Idle => return Ok(None),
    };
    stage.map(Some).map_err(|x| episode_error(e, x))
}

#[cfg(test)]
mod tests {
    use frsba_pipeline::convert::measurement_to_wire;
    use frsba_pipeline::testing::{
        Local, WAIT, episode, first_answer, poll, repository_configs, test_bus, with_loop,
    };
    use frsba_wire::{CommandSample, Inbox, Outbox, OwnedDomain};

    use super::*;

    /// A measurement of sample `k` of episode 1: a slow bend at 40 kPa.
    fn measurement(k: u64, hz: f64) -> MeasurementSample {
        let t = k as f64 / hz;
        let m = frsba_sensor::Measurement {
            time_s: t,
            angle_deg: 10.0 + 5.0 * t,
            rate_dps: 5.0,
            chamber_kpa: 40.0,
            supply_kpa: 200.0,
        };
        measurement_to_wire(header(k, 1, hz, SourceId::Sensor), &m)
    }

    /// The test's side of the controller loop: episodes and measurements out (rung to the
    /// controller), commands in.
    fn ports(
        bus: &Bus<Local>,
    ) -> (
        Outbox<Local, EpisodeSample>,
        Outbox<Local, MeasurementSample>,
        Inbox<Local, CommandSample>,
    ) {
        (
            bus.outbox(topic::EPISODE, &[CONTROLLER]).unwrap(),
            bus.outbox(topic::MEASUREMENT, &[CONTROLLER]).unwrap(),
            bus.inbox(topic::COMMAND).unwrap(),
        )
    }

    /// Over the bus the loop sends, for each measurement, the command the in-process stage
    /// computes; a controller started with `--kind pid` tracks with PID whatever the episode
    /// names (here ARC), with the episode's gains; a repeated measurement gets the same
    /// command again.
    #[test]
    fn the_loop_commands_as_the_stage_does_with_the_kind_it_was_given() {
        let configs = repository_configs();
        let hz = configs.study.timing.sample_hz;
        let domain = OwnedDomain::new("controller-loop");
        let bus = test_bus(domain.name());
        let (episodes, m_out, commands) = ports(&bus);
        let gains = [1.5, 0.8, 0.01];
        let mut e = episode(1, EpisodeKind::Tracking, 1000);
        e.set_controller(ControllerCode::Arc);
        e.pid_gains = gains;
        e.trajectory[..2].copy_from_slice(b"T1");
        let pid = PidGains {
            kp: gains[0],
            ki: gains[1],
            kd: gains[2],
        };
        let mut stage = ControllerStage::track(
            ControllerKind::Pid,
            &configs,
            &model_from_wire(&e.model),
            pid,
            "T1",
        )
        .unwrap();
        let args = ControllerArgs {
            kind: Some(frsba_pipeline::args::Controller::Pid),
            ..ControllerArgs::default()
        };
        let ((), result) = with_loop(
            domain.name(),
            CONTROLLER,
            |b| run(b, &configs, &mut Injector::new(None), &args),
            || {
                episodes.send(e).unwrap();
                let first = measurement(0, hz);
                let c0 = first_answer(
                    &episodes,
                    || m_out.send(first).unwrap(),
                    || commands.receive().unwrap(),
                );
                let check = |c: &CommandSample, k: u64, stage: &mut ControllerStage| {
                    let (out, reference) =
                        stage.step(k, &measurement_from_wire(&measurement(k, hz)));
                    let expected = command_to_wire(c.header, k, &out, &reference);
                    assert_eq!(c.measurement_seq, k);
                    assert_eq!(c.duty, expected.duty, "sample {k}");
                    assert_eq!(c.reference, expected.reference, "sample {k}");
                    assert_eq!(c.mode, expected.mode, "sample {k}");
                    assert_eq!(
                        c.desired_pressure_kpa.to_bits(),
                        expected.desired_pressure_kpa.to_bits()
                    );
                    expected
                };
                check(&c0, 0, &mut stage);
                while commands.receive().unwrap().is_some() {}
                for k in 1..50 {
                    m_out.send(measurement(k, hz)).unwrap();
                    let c = poll(WAIT, || commands.receive().unwrap()).unwrap();
                    let expected = check(&c, k, &mut stage);
                    // The process that wrote it is the command's source.
                    assert_eq!(c.header.source_pid, std::process::id());
                    m_out.send(measurement(k, hz)).unwrap();
                    let again = poll(WAIT, || commands.receive().unwrap()).unwrap();
                    assert_eq!(again.duty, expected.duty, "repeat of {k}");
                }
            },
        );
        result.unwrap();
    }

    /// A controller that serves identification only answers a relay episode and leaves a
    /// tracking episode unanswered (a Python controller beside it tracks).
    #[test]
    fn an_identification_controller_answers_the_relay_and_not_the_tracking() {
        let configs = repository_configs();
        let hz = configs.study.timing.sample_hz;
        let domain = OwnedDomain::new("controller-identification");
        let bus = test_bus(domain.name());
        let (episodes, m_out, commands) = ports(&bus);
        let args = ControllerArgs {
            episodes: Served::Identification,
            ..ControllerArgs::default()
        };
        let ((), result) = with_loop(
            domain.name(),
            CONTROLLER,
            |b| run(b, &configs, &mut Injector::new(None), &args),
            || {
                // The relay (episode 1) is answered: the loop is up and serving.
                episodes.send(episode(1, EpisodeKind::Relay, 100)).unwrap();
                let c = first_answer(
                    &episodes,
                    || m_out.send(measurement(0, hz)).unwrap(),
                    || commands.receive().unwrap(),
                );
                assert_eq!(c.header.episode, 1);
                while commands.receive().unwrap().is_some() {}
                // Tracking (episode 2): its measurements get no command.
                let mut e = episode(2, EpisodeKind::Tracking, 100);
                e.set_controller(ControllerCode::Pid);
                e.trajectory[..2].copy_from_slice(b"T3");
                episodes.send(e).unwrap();
                for k in 0..20 {
                    let mut m = measurement(k, hz);
                    m.header.episode = 2;
                    m_out.send(m).unwrap();
                }
                let got = poll(std::time::Duration::from_millis(300), || {
                    commands.receive().unwrap()
                });
                assert!(got.is_none(), "a tracking command: {got:?}");
            },
        );
        result.unwrap();
    }
}
