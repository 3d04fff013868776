//! The orchestrator side of an episode: publish it, collect Truth/Measurement/Command of every
//! sample, and assemble the same log rows and indexes as the in-process `track`.

use core::time::Duration;
use std::collections::BTreeMap;
use std::time::Instant;

use frsba_control::{ControllerModel, PidGains};
use frsba_signal::{IndexAccumulator, IndexSample, Trajectory};
use frsba_study::claims::ControllerKind;
use frsba_study::closed_loop::{LogRow, TrackingRun, sample_count};
use frsba_wire::{
    Bus, CommandSample, ControllerCode, Doorbell, EpisodeKind, EpisodeSample, Inbox,
    MeasurementSample, Outbox, SourceId, TruthSample, topic,
};
use iceoryx2::service::Service;

use crate::PipelineError;
use crate::convert::{header, model_to_wire};
use crate::names::{ALL_SERVICES, ORCHESTRATOR};

/// No sample for this long means a service is gone.
pub const STALL_TIMEOUT: Duration = Duration::from_secs(10);

/// Publishes episodes and collects what the pipeline produced.
#[derive(Debug)]
pub struct Orchestrator<S: Service> {
    episodes: Outbox<S, EpisodeSample>,
    truth: Inbox<S, TruthSample>,
    measurements: Inbox<S, MeasurementSample>,
    commands: Inbox<S, CommandSample>,
    doorbell: Doorbell<S>,
    next_episode: u64,
    sample_hz: f64,
}

fn code(kind: ControllerKind) -> ControllerCode {
    match kind {
        ControllerKind::Pid => ControllerCode::Pid,
        ControllerKind::Smc => ControllerCode::Smc,
        ControllerKind::Arc => ControllerCode::Arc,
    }
}

impl<S: Service> Orchestrator<S> {
    pub fn new(bus: &Bus<S>, sample_hz: f64) -> Result<Self, PipelineError> {
        Ok(Self {
            episodes: bus.outbox(topic::EPISODE, &ALL_SERVICES)?,
            truth: bus.inbox(topic::TRUTH)?,
            measurements: bus.inbox(topic::MEASUREMENT)?,
            commands: bus.inbox(topic::COMMAND)?,
            doorbell: bus.doorbell(ORCHESTRATOR)?,
            // Episode ids unique across orchestrators of one domain.
            next_episode: u64::from(std::process::id()) << 32,
            sample_hz,
        })
    }

    fn drain(
        &self,
        episode: u64,
        truth: &mut BTreeMap<u64, TruthSample>,
        meas: &mut BTreeMap<u64, MeasurementSample>,
    ) -> Result<(), PipelineError> {
        while let Some(t) = self.truth.receive()? {
            if t.header.episode == episode {
                truth.insert(t.header.seq, t);
            }
        }
        while let Some(m) = self.measurements.receive()? {
            if m.header.episode == episode {
                meas.insert(m.header.seq, m);
            }
        }
        Ok(())
    }

    /// One tracking run, in lockstep: the same numbers as `frsba_study::study::tracking_run`.
    pub fn track(
        &mut self,
        kind: ControllerKind,
        model: &ControllerModel,
        pid_gains: PidGains,
        trajectory: &Trajectory,
        duration_s: f64,
        seed: u64,
        skip_s: f64,
    ) -> Result<TrackingRun, PipelineError> {
        self.next_episode += 1;
        let episode = self.next_episode;
        let n = sample_count(duration_s, self.sample_hz);
        let mut e = EpisodeSample {
            header: header(0, episode, self.sample_hz, SourceId::Orchestrator),
            seed,
            n_samples: n as u64,
            model: model_to_wire(model),
            pid_gains: [pid_gains.kp, pid_gains.ki, pid_gains.kd],
            kind: EpisodeKind::Tracking as u8,
            controller: code(kind) as u8,
            ..EpisodeSample::default()
        };
        e.set_trajectory_name(trajectory.name());
        // Drop anything left from earlier episodes.
        while self.truth.receive()?.is_some() {}
        while self.measurements.receive()?.is_some() {}
        while self.commands.receive()?.is_some() {}
        self.episodes.send(e)?;

        let mut truth = BTreeMap::new();
        let mut meas = BTreeMap::new();
        let mut log = Vec::with_capacity(n);
        let mut indexes = IndexAccumulator::new(skip_s);
        let mut last_progress = Instant::now();
        let stalled = |what: &str, k: usize| PipelineError::Episode {
            episode,
            message: format!(
                "no {what} for sample {k} within {STALL_TIMEOUT:?}: is every service running?"
            ),
        };
        while log.len() < n {
            self.doorbell.wait(Duration::from_millis(100))?;
            self.drain(episode, &mut truth, &mut meas)?;
            while let Some(c) = self.commands.receive()? {
                if c.header.episode != episode {
                    continue;
                }
                let k = c.header.seq;
                if k != log.len() as u64 {
                    return Err(PipelineError::Episode {
                        episode,
                        message: format!(
                            "command {k} arrived, expected {}: samples were lost",
                            log.len()
                        ),
                    });
                }
                // Truth(k) and Measurement(k) were published before Command(k); a sample that
                // arrived after the drain above is picked up now.
                if !(truth.contains_key(&k) && meas.contains_key(&k)) {
                    self.drain(episode, &mut truth, &mut meas)?;
                }
                let (Some(t), Some(m)) = (truth.remove(&k), meas.remove(&k)) else {
                    return Err(PipelineError::Episode {
                        episode,
                        message: format!("command {k} arrived before its truth/measurement"),
                    });
                };
                indexes.push(&IndexSample {
                    time_s: m.time_s,
                    error_deg: m.angle_deg - c.reference[0],
                    duty: c.duty,
                    quasi_steady: trajectory.is_quasi_steady(m.time_s),
                });
                log.push(LogRow {
                    time_s: m.time_s,
                    reference_deg: c.reference[0],
                    angle_deg: m.angle_deg,
                    angle_true_deg: t.angle_deg,
                    rate_dps: m.rate_dps,
                    pressure_kpa: m.chamber_kpa,
                    pressure_true_kpa: t.pressure_kpa,
                    supply_kpa: m.supply_kpa,
                    desired_pressure_kpa: c.desired_pressure_kpa,
                    duty_charge: c.duty[0],
                    duty_exhaust: c.duty[1],
                    mode: c.mode,
                    gamma1: c.gamma_hat[0],
                    gamma2: c.gamma_hat[1],
                    gamma3: c.gamma_hat[2],
                    gamma4: c.gamma_hat[3],
                    gamma5: c.gamma_hat[4],
                });
                last_progress = Instant::now();
            }
            if last_progress.elapsed() > STALL_TIMEOUT {
                return Err(stalled("command", log.len()));
            }
        }
        Ok(TrackingRun {
            controller: kind.label().to_string(),
            trajectory: trajectory.name().to_string(),
            simulated_s: n as f64 / self.sample_hz,
            indexes: indexes.finish(),
            log,
        })
    }
}
