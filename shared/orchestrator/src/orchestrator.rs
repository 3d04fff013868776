//! The orchestrator side of an episode: publish it, collect Truth/Measurement/Command of every
//! sample, and assemble the same log rows and indexes as the in-process `track`.

use core::time::Duration;
use std::collections::BTreeMap;
use std::time::Instant;

use frsba_control::{
    BenchRunConfig, ControllerModel, PidGains, Reference, RelayConfig, RelayResult, RelayTuner,
};
use frsba_signal::{IndexAccumulator, IndexSample, Trajectory};
use frsba_stages::ControllerKind;
use frsba_study::closed_loop::{LogRow, TrackingRun, control_input, sample_count};
use frsba_study::identification::{BenchFollower, BenchRecord, bench_run_samples};
use frsba_study::reach::{Staircase, StaircaseCollector, StaticMap};
use frsba_wire::{
    Bus, CLOCK_REALTIME, CoilSample, CommandSample, ControllerCode, Doorbell, EpisodeKind,
    EpisodeSample, Inbox, MeasurementSample, Outbox, SourceId, TruthSample, topic,
};
use iceoryx2::service::Service;

use crate::OrchestratorError;
use frsba_pipeline::convert::{
    bench_to_wire, coils_from_wire, header, measurement_from_wire, model_to_wire,
};
use frsba_pipeline::names::{
    ALL_SERVICES, CONTROLLER, ORCHESTRATOR, PLANT_SIM, SENSOR, VALVE_DRIVER,
};

/// No sample for this long means a service is gone (and was not restarted in time).
pub const STALL_TIMEOUT: Duration = Duration::from_secs(10);

/// A stall this long makes the orchestrator look for dead processes in the domain and remove
/// what they left. Longer than a restart takes: a restarted process cleans up after its
/// predecessor itself, and until then a lossless publisher waiting at the dead one's full
/// queue is what holds a lockstep chain for a restarting sink (so its recording loses only
/// what was in that queue).
pub const DEAD_NODE_CHECK_AFTER: Duration = Duration::from_secs(5);

/// How often an identification episode (excitation, relay, bench run, staircase) is started
/// again from its first sample after a process of the chain was replaced in its middle, or (in
/// real time) a sample of it did not arrive whole: its record must be one continuous
/// experiment, so it is not resumed.
pub const MAX_EPISODE_RETRIES: u32 = 3;

/// Real time: sample 0 of an episode is this far after its publication, so every service has
/// applied the episode by then.
pub const REALTIME_LEAD: Duration = Duration::from_millis(100);

/// A process of the chain replaced during an episode (restarted, or swapped): a new publisher
/// appeared on the topic it writes. Tracking goes on from that sample.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Restart {
    /// The process whose topic got a new publisher.
    pub process: &'static str,
    pub episode: u64,
    /// What the episode ran (`tracking T3`, `Data 1`, `relay`).
    pub what: String,
    /// The first sample the new process wrote.
    pub at_sample: u64,
    /// Wall time from the last sample before it to that first sample, ms.
    pub resumed_after_ms: f64,
}

/// What arrived of the running episode, but its commands: truth and measurement by sample,
/// the publisher of each topic, and the new publishers not reported yet.
#[derive(Debug, Default)]
struct Arrived {
    truth: BTreeMap<u64, TruthSample>,
    meas: BTreeMap<u64, MeasurementSample>,
    origins: Origins,
    changes: Vec<(&'static str, u64)>,
}

/// The publisher of each chain topic in the running episode.
#[derive(Debug, Default)]
struct Origins {
    ids: BTreeMap<&'static str, u128>,
}

impl Origins {
    /// A sample of `process`'s topic from publisher `id`: true when the publisher changed.
    fn changed(&mut self, process: &'static str, id: u128) -> bool {
        self.ids.insert(process, id).is_some_and(|old| old != id)
    }
}

/// What a real-time run measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RealtimeStats {
    /// Windows the plant had no coil schedule for when their period ended.
    pub deadline_misses: u64,
    /// Samples without a command (a dead or late controller).
    pub missing_commands: u64,
    /// Raw sample published by plant-sim → coil schedule published by valve-driver, µs.
    pub latency_us: Latency,
    pub wall_s: f64,
    /// Per window: what the valve driver published (first schedule of each window).
    #[serde(skip)]
    pub coils: Vec<CoilSummary>,
    /// Samples that got a command, with the command's publish time (CLOCK_MONOTONIC, ns).
    #[serde(skip)]
    pub commands: Vec<(u64, u64)>,
}

/// One window's coil schedule as the plant got it.
#[derive(Debug, Clone, Copy)]
pub struct CoilSummary {
    pub k: u64,
    /// 0 normal, 1 watchdog, 2 over-pressure, 3 fault.
    pub safety_state: u8,
    /// Either coil energized for some time of the window. A coil the safety core cuts at the
    /// window's start (on when the window begins, off at its first instant) is off.
    pub any_on: bool,
    pub stamp_ns: u64,
}

impl CoilSummary {
    pub fn of(c: &CoilSample) -> Self {
        let schedule = coils_from_wire(c);
        Self {
            k: c.header.seq,
            safety_state: c.safety_state,
            any_on: (0..2).any(|v| schedule.on_time_s(v) > 0.0),
            stamp_ns: c.header.stamp_ns,
        }
    }
}

/// Percentiles of a latency distribution, µs.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Latency {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl Latency {
    pub fn of(mut samples_us: Vec<f64>) -> Self {
        if samples_us.is_empty() {
            return Self::default();
        }
        samples_us.sort_by(f64::total_cmp);
        let q = |p: f64| samples_us[((samples_us.len() - 1) as f64 * p).round() as usize];
        Self {
            p50: q(0.5),
            p99: q(0.99),
            p999: q(0.999),
            max: q(1.0),
        }
    }
}

/// Called with (what runs, simulated seconds done, simulated seconds in all, wall seconds since
/// the episode started) while an episode runs, at most every [`PROGRESS_EVERY_S`] and at its end.
pub struct ProgressFn(pub Box<ProgressCallback>);

/// What a [`ProgressFn`] holds.
pub type ProgressCallback = dyn FnMut(&str, f64, f64, f64) + Send;

impl core::fmt::Debug for ProgressFn {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("ProgressFn")
    }
}

/// Wall seconds between two progress reports.
pub const PROGRESS_EVERY_S: f64 = 0.5;

fn episode_label(e: &EpisodeSample) -> String {
    match e.episode_kind() {
        Ok(EpisodeKind::Excitation) => format!("Data {}", e.signal),
        Ok(EpisodeKind::Relay) => "relay".to_string(),
        Ok(EpisodeKind::Bench) => format!(
            "bench run ({} valve from {} kPa, duty {})",
            if e.bench_valve == 0 {
                "charging"
            } else {
                "exhaust"
            },
            e.bench_start_kpa,
            e.bench_duty
        ),
        Ok(EpisodeKind::Staircase) => "staircase".to_string(),
        _ => format!("tracking {}", e.trajectory_name()),
    }
}

/// Publishes episodes and collects what the pipeline produced.
#[derive(Debug)]
pub struct Orchestrator<S: Service> {
    progress: Option<ProgressFn>,
    /// Lockstep: coil schedules of the running episode seen so far (highest k + 1).
    coils_done: u64,
    episodes: Outbox<S, EpisodeSample>,
    truth: Inbox<S, TruthSample>,
    measurements: Inbox<S, MeasurementSample>,
    commands: Inbox<S, CommandSample>,
    coils: Inbox<S, CoilSample>,
    doorbell: Doorbell<S>,
    /// The domain's iceoryx2 configuration (for dead-node detection).
    config: iceoryx2::config::Config,
    next_episode: u64,
    sample_hz: f64,
    /// Processes replaced during episodes, in order (taken by [`Orchestrator::take_restarts`]).
    restarts: Vec<Restart>,
    /// Fault injection of the orchestrator's process (`ident --fault`).
    fault: frsba_wire::fault::Injector,
    /// Identification episodes (excitation, relay, bench runs, staircase) paced by the rig's
    /// clock in real time instead of lockstep: a rig of real hardware has no other.
    identification_realtime: bool,
}

/// An identification episode is no continuous record: run it again from its start.
#[derive(Debug)]
enum Interrupted {
    /// A process of the chain was replaced in its middle.
    Replaced(Restart),
    /// Real time: sample `at_sample` never arrived whole — its `missing` (measurement or
    /// command) was skipped by the rig (a late tick) or lost at a full queue, while a later
    /// one arrived.
    Gap {
        episode: u64,
        what: String,
        at_sample: u64,
        missing: &'static str,
    },
}

fn code(kind: ControllerKind) -> ControllerCode {
    match kind {
        ControllerKind::Pid => ControllerCode::Pid,
        ControllerKind::Smc => ControllerCode::Smc,
        ControllerKind::Arc => ControllerCode::Arc,
    }
}

impl<S: Service> Orchestrator<S> {
    pub fn new(bus: &Bus<S>, sample_hz: f64) -> Result<Self, OrchestratorError> {
        Ok(Self {
            progress: None,
            coils_done: 0,
            episodes: bus.outbox(topic::EPISODE, &ALL_SERVICES)?,
            truth: bus.inbox(topic::TRUTH)?,
            measurements: bus.inbox(topic::MEASUREMENT)?,
            commands: bus.inbox(topic::COMMAND)?,
            coils: bus.inbox(topic::COILS)?,
            doorbell: bus.doorbell(ORCHESTRATOR)?,
            config: bus.node().config().clone(),
            // Episode ids unique across orchestrators of one domain.
            next_episode: u64::from(std::process::id()) << 32,
            sample_hz,
            restarts: Vec::new(),
            fault: frsba_wire::fault::Injector::default(),
            identification_realtime: false,
        })
    }

    /// Run the identification episodes (excitation, relay, bench runs, staircase) in real time,
    /// paced by the rig's clock (true), or in lockstep (false, the default; a simulated rig
    /// gives the in-process numbers there). A rig of real hardware runs in real time only.
    pub fn set_identification_realtime(&mut self, realtime: bool) {
        self.identification_realtime = realtime;
    }

    /// Whether the identification episodes run in real time.
    pub fn identification_realtime(&self) -> bool {
        self.identification_realtime
    }

    /// Break this process on purpose at a sample of the tracking run (docs/faults.md).
    pub fn set_fault(&mut self, fault: frsba_wire::fault::Injector) {
        self.fault = fault;
    }

    /// The processes replaced since the last call.
    pub fn take_restarts(&mut self) -> Vec<Restart> {
        std::mem::take(&mut self.restarts)
    }

    /// Report progress through `f` from now on (None: quiet).
    pub fn set_progress(&mut self, f: Option<ProgressFn>) {
        self.progress = f;
    }

    fn report(
        &mut self,
        throttle: &mut frsba_study::progress::Throttle,
        started: Instant,
        label: &str,
        done: u64,
        n: u64,
    ) {
        let elapsed_s = started.elapsed().as_secs_f64();
        if let Some(p) = self.progress.as_mut()
            && throttle.due(elapsed_s, done >= n)
        {
            (p.0)(
                label,
                done as f64 / self.sample_hz,
                n as f64 / self.sample_hz,
                elapsed_s,
            );
        }
    }

    /// Take what arrived on the truth, measurement and coil topics of `episode` (samples from
    /// `from` on; earlier ones are repeats of samples already used). A new publisher on one of
    /// them is a replaced process: noted in `changes`.
    fn drain(&mut self, episode: u64, from: u64, a: &mut Arrived) -> Result<(), OrchestratorError> {
        while let Some((id, t)) = self.truth.receive_with_origin()? {
            if t.header.episode == episode && t.header.seq >= from {
                if a.origins.changed(PLANT_SIM, id) {
                    a.changes.push((PLANT_SIM, t.header.seq));
                }
                a.truth.insert(t.header.seq, t);
            }
        }
        while let Some((id, m)) = self.measurements.receive_with_origin()? {
            if m.header.episode == episode && m.header.seq >= from {
                if a.origins.changed(SENSOR, id) {
                    a.changes.push((SENSOR, m.header.seq));
                }
                a.meas.insert(m.header.seq, m);
            }
        }
        // Lockstep does not use the coil schedules here, but a lossless publisher waits for a
        // full queue, so it is drained; how far they got is kept (see `run_episode`).
        while let Some((id, c)) = self.coils.receive_with_origin()? {
            if c.header.episode == episode {
                if a.origins.changed(VALVE_DRIVER, id) {
                    a.changes.push((VALVE_DRIVER, c.header.seq));
                }
                self.coils_done = self.coils_done.max(c.header.seq + 1);
            }
        }
        Ok(())
    }

    fn next_episode(&mut self, kind: EpisodeKind, seed: u64, n: usize) -> EpisodeSample {
        self.next_episode += 1;
        EpisodeSample {
            header: header(0, self.next_episode, self.sample_hz, SourceId::Orchestrator),
            seed,
            n_samples: n as u64,
            kind: kind.into(),
            ..EpisodeSample::default()
        }
    }

    /// Publish `e` and hand every completed sample (k, truth, measurement, command) to `on_row`
    /// in order, until `n` samples or `on_row` returns false; then stop the episode. A process
    /// of the chain replaced in the middle (a new publisher on its topic) is noted in
    /// [`Orchestrator::take_restarts`]; a tracking episode goes on from that sample, an
    /// identification episode is [`Interrupted`] (its record must be continuous).
    fn run_episode(
        &mut self,
        e: EpisodeSample,
        n: usize,
        mut on_row: impl FnMut(u64, Option<&TruthSample>, &MeasurementSample, &CommandSample) -> bool,
    ) -> Result<Result<(), Interrupted>, OrchestratorError> {
        let episode = e.header.episode;
        let tracking = e.is(EpisodeKind::Tracking);
        self.coils_done = 0;
        // Drop anything left from earlier episodes.
        while self.truth.receive()?.is_some() {}
        while self.measurements.receive()?.is_some() {}
        while self.commands.receive()?.is_some() {}
        while self.coils.receive()?.is_some() {}
        frsba_wire::set_delivery(frsba_wire::Delivery::Lossless);
        self.episodes.send(e)?;
        let mut a = Arrived::default();
        let mut cmds = BTreeMap::new();
        let mut done = 0u64;
        let mut last_progress = Instant::now();
        let mut last_dead_check = Instant::now();
        let label = episode_label(&e);
        let started = Instant::now();
        let mut throttle = frsba_study::progress::Throttle::new(PROGRESS_EVERY_S);
        let outcome = 'episode: loop {
            if done >= n as u64 {
                break Ok(());
            }
            // Rung by commands only: while one waits for its measurement or truth (still on
            // its way), look again soon.
            let wait = if cmds.is_empty() { 100 } else { 1 };
            self.doorbell.wait(Duration::from_millis(wait))?;
            // A service that (re)started since the last turn gets the episode from the topic's
            // history now, and joins it at the current sample.
            self.episodes.update_connections()?;
            self.drain(episode, done, &mut a)?;
            while let Some((id, c)) = self.commands.receive_with_origin()? {
                // Samples before `done` are repeats: the chain repeats its answers while it
                // resumes after a stall.
                if c.header.episode == episode && c.header.seq >= done {
                    if a.origins.changed(CONTROLLER, id) {
                        a.changes.push((CONTROLLER, c.header.seq));
                    }
                    cmds.insert(c.header.seq, c);
                }
            }
            // Rows in sample order, each once its truth, measurement and command are all here.
            // They arrive in any order: one publish reaches its subscribers one after another
            // (and waits at a full queue on the way), so Command(k) can be here before the
            // Measurement(k) it answers.
            while let Some(c) = cmds.remove(&done) {
                let k = done;
                if !(a.truth.contains_key(&k) && a.meas.contains_key(&k)) {
                    self.drain(episode, done, &mut a)?;
                }
                let (Some(&t), Some(&m)) = (a.truth.get(&k), a.meas.get(&k)) else {
                    cmds.insert(k, c);
                    break;
                };
                a.truth.remove(&k);
                a.meas.remove(&k);
                let stalled_ms = last_progress.elapsed().as_secs_f64() * 1e3;
                for (process, at_sample) in a.changes.drain(..) {
                    let restart = Restart {
                        process,
                        episode,
                        what: label.clone(),
                        at_sample,
                        resumed_after_ms: stalled_ms,
                    };
                    tracing::warn!(
                        episode,
                        "{label}: a new {process} took over at sample {at_sample}, {stalled_ms:.0} ms after the last sample"
                    );
                    if !tracking {
                        break 'episode Err(Interrupted::Replaced(restart));
                    }
                    self.restarts.push(restart);
                }
                if tracking {
                    self.fault.at_sample("ident", episode, true, k);
                }
                done += 1;
                last_progress = Instant::now();
                let go_on = on_row(k, Some(&t), &m, &c);
                self.report(&mut throttle, started, &label, done, n as u64);
                if !go_on || done >= n as u64 {
                    break 'episode Ok(());
                }
            }
            // A stall: a process of the domain may have died. iceoryx2's dead-node detection
            // names it, and removing what it left stops lossless publishers from waiting for
            // its queues (a dead sink); a restart then takes its place.
            if last_progress.elapsed() > DEAD_NODE_CHECK_AFTER
                && last_dead_check.elapsed() > DEAD_NODE_CHECK_AFTER
            {
                last_dead_check = Instant::now();
                for name in frsba_wire::bus::remove_dead_nodes::<S>(&self.config) {
                    tracing::warn!(
                        episode,
                        "{label}: process `{name}` died at sample {done}; its iceoryx2 resources were removed"
                    );
                }
            }
            if last_progress.elapsed() > STALL_TIMEOUT {
                let stage = if !a.truth.contains_key(&done) {
                    if self.coils_done < done {
                        format!(
                            "valve-driver published no coil schedule for window {}",
                            done - 1
                        )
                    } else {
                        format!("plant-sim published no sample {done}")
                    }
                } else if !a.meas.contains_key(&done) {
                    format!("sensor published no measurement for sample {done}")
                } else if cmds.keys().next().is_some_and(|&k| k > done) {
                    format!(
                        "command {} arrived, but none for sample {done}: samples were lost",
                        cmds.keys().next().copied().unwrap_or_default()
                    )
                } else {
                    format!("controller published no command for sample {done}")
                };
                return Err(OrchestratorError::Episode {
                    episode,
                    message: format!(
                        "{label}: {stage} within {STALL_TIMEOUT:?}: is every service running?"
                    ),
                });
            }
        };
        // The valve driver's schedule for the last sample comes after its command. Wait for
        // it before stopping the chain, or the driver may apply Idle first and drop that
        // command: the episode's every topic then holds the same samples 0..done.
        let waited = Instant::now();
        while outcome.is_ok() && self.coils_done < done && waited.elapsed() < Duration::from_secs(2)
        {
            self.drain(episode, done, &mut a)?;
            std::thread::yield_now();
        }
        // Stop the chain where this episode ended (a relay ends before its sample budget).
        let idle = self.next_episode(EpisodeKind::Idle, 0, 0);
        self.episodes.send(idle)?;
        Ok(outcome)
    }

    /// Run an identification episode, again from its start (under a new id) when a restart
    /// broke it, at most [`MAX_EPISODE_RETRIES`] times.
    fn retried<T>(
        &mut self,
        mut attempt: impl FnMut(&mut Self) -> Result<Result<T, Interrupted>, OrchestratorError>,
    ) -> Result<T, OrchestratorError> {
        let mut tries = 0;
        loop {
            let interrupted = match attempt(self)? {
                Ok(v) => return Ok(v),
                Err(i) => i,
            };
            let (episode, what, why) = match &interrupted {
                Interrupted::Replaced(r) => (
                    r.episode,
                    r.what.clone(),
                    format!("{} was replaced at sample {}", r.process, r.at_sample),
                ),
                Interrupted::Gap {
                    episode,
                    what,
                    at_sample,
                    missing,
                } => (
                    *episode,
                    what.clone(),
                    format!("the {missing} of sample {at_sample} never came (real time)"),
                ),
            };
            if tries == MAX_EPISODE_RETRIES {
                return Err(OrchestratorError::Episode {
                    episode,
                    message: format!(
                        "{what}: interrupted in each of {} tries, the last: {why}",
                        tries + 1
                    ),
                });
            }
            tries += 1;
            tracing::warn!(
                episode,
                "{what} is run again from its start (try {tries} of {MAX_EPISODE_RETRIES}): {why}"
            );
            if let Interrupted::Replaced(r) = interrupted {
                self.restarts.push(r);
            }
        }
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
    ) -> Result<TrackingRun, OrchestratorError> {
        let n = sample_count(duration_s, self.sample_hz);
        let mut e = self.next_episode(EpisodeKind::Tracking, seed, n);
        e.model = model_to_wire(model);
        e.pid_gains = [pid_gains.kp, pid_gains.ki, pid_gains.kd];
        e.set_controller(code(kind));
        e.set_trajectory_name(trajectory.name());
        let episode = e.header.episode;
        let mut log = Vec::with_capacity(n);
        let mut indexes = IndexAccumulator::new(skip_s);
        self.run_episode(e, n, |_, t, m, c| {
            let (sample, row) = tracking_sample(trajectory, t, m, c);
            indexes.push(&sample);
            log.push(row);
            true
        })?
        .map_err(|_| OrchestratorError::Episode {
            episode,
            message: "tracking was interrupted".into(),
        })?;
        Ok(TrackingRun {
            controller: kind.label().to_string(),
            trajectory: trajectory.name().to_string(),
            simulated_s: n as f64 / self.sample_hz,
            indexes: indexes.finish(),
            log,
        })
    }

    /// The pressure loop tracking Data `signal` (1 or 2) over `range_kpa` (the multi-sine's
    /// min and max, kPa): the same rows as `frsba_study::closed_loop::excite` (precharge not
    /// logged, time from the record start).
    pub fn excite(
        &mut self,
        model: &ControllerModel,
        signal: u8,
        range_kpa: [f64; 2],
        precharge_s: f64,
        duration_s: f64,
        seed: u64,
    ) -> Result<Vec<LogRow>, OrchestratorError> {
        let n_pre = sample_count(precharge_s, self.sample_hz);
        let n = sample_count(duration_s, self.sample_hz);
        let sample_hz = self.sample_hz;
        self.retried(|me| {
            let mut e = me.next_episode(EpisodeKind::Excitation, seed, n_pre + n);
            e.model = model_to_wire(model);
            e.signal = signal;
            e.signal_range_kpa = range_kpa;
            e.precharge_samples = n_pre as u64;
            let mut log = Vec::with_capacity(n);
            Ok(me
                .identification_episode(e, n_pre + n, |k, t, m, c| {
                    log.extend(excitation_row(k, n_pre as u64, sample_hz, t, m, c));
                    true
                })?
                .map(|()| log))
        })
    }

    /// The relay experiment: runs until a replica of the tuner, fed the same measurements,
    /// has its result (the service's tuner, on the same inputs, produced the same commands).
    pub fn relay(
        &mut self,
        relay: &RelayConfig,
        seed: u64,
    ) -> Result<(RelayResult, Vec<LogRow>), OrchestratorError> {
        let n = sample_count(relay.timeout_s, self.sample_hz) + 1;
        self.retried(|me| {
            let e = me.next_episode(EpisodeKind::Relay, seed, n);
            let episode = e.header.episode;
            let mut replica = RelayTuner::new(relay.clone());
            let reference = Reference {
                angle_deg: relay.setpoint_deg,
                ..Reference::default()
            };
            let mut log = Vec::new();
            let mut outcome = None;
            let run = me.identification_episode(e, n, |_, t, m, c| {
                replica.step(&control_input(&measurement_from_wire(m), reference));
                log.push(row(m.time_s, relay.setpoint_deg, t, m, c));
                if let Some(r) = replica.result() {
                    outcome = Some(r);
                    return false;
                }
                !replica.timed_out()
            })?;
            if let Err(interrupted) = run {
                return Ok(Err(interrupted));
            }
            let result = outcome.ok_or_else(|| OrchestratorError::Episode {
                episode,
                message: format!(
                    "relay: no sustained oscillation within relay.timeout_s = {} s",
                    relay.timeout_s
                ),
            })?;
            Ok(Ok((result, log)))
        })
    }
}

impl<S: Service> Orchestrator<S> {
    /// One run of the valve bench (`frsba_control::BenchRun`) as a bench episode: the
    /// controller service runs it on the measured chamber pressure; a [`BenchFollower`] here,
    /// stepped on the same samples, says when it is over and keeps the measurements — so the
    /// record is the in-process `frsba_study::identification::bench_run_on`'s.
    pub fn bench_run(
        &mut self,
        run: &BenchRunConfig,
        seed: u64,
    ) -> Result<BenchRecord, OrchestratorError> {
        let n = bench_run_samples(run) as usize;
        let sample_hz = self.sample_hz;
        self.retried(|me| {
            let mut e = me.next_episode(EpisodeKind::Bench, seed, n);
            bench_to_wire(&mut e, run);
            let (episode, label) = (e.header.episode, episode_label(&e));
            let mut follower =
                BenchFollower::new(run, sample_hz).map_err(|x| OrchestratorError::Episode {
                    episode,
                    message: format!("{label}: {x}"),
                })?;
            let mut record = None;
            let mut disagree = None;
            let outcome = me.identification_episode(e, n, |k, _, m, c| {
                let out = follower.push(k, &measurement_from_wire(m));
                // The service's run, on the same samples, commanded the same.
                if out.duty.map(f64::to_bits) != c.duty.map(f64::to_bits) {
                    disagree = Some((k, out.duty, c.duty));
                    return false;
                }
                record = follower.record();
                record.is_none()
            })?;
            if let Err(interrupted) = outcome {
                return Ok(Err(interrupted));
            }
            if let Some((k, ours, theirs)) = disagree {
                return Err(OrchestratorError::Episode {
                    episode,
                    message: format!(
                        "{label}: at sample {k} the controller commanded duty {theirs:?}, its \
                         replica here {ours:?}: they saw different samples"
                    ),
                });
            }
            match record {
                Some(r) => Ok(Ok(r.map_err(Box::new)?)),
                None => Err(OrchestratorError::Episode {
                    episode,
                    message: format!("{label}: not over after its {n} samples"),
                }),
            }
        })
    }

    /// The reachability staircase as a staircase episode: the controller service's pressure
    /// loop on `model` holds each level; a [`StaircaseCollector`] measures the map from the
    /// samples and ends the episode when it is done (a level not reached, an angle past the
    /// trajectories', or the last level) — the in-process `measure_static_map`'s map.
    pub fn static_map(
        &mut self,
        model: &ControllerModel,
        staircase: &Staircase,
        seed: u64,
    ) -> Result<StaticMap, OrchestratorError> {
        let sample_hz = self.sample_hz;
        self.retried(|me| {
            let mut collector = StaircaseCollector::new(staircase, sample_hz);
            let levels = collector.levels();
            let n = levels.n_samples() as usize;
            let mut e = me.next_episode(EpisodeKind::Staircase, seed, n);
            e.model = model_to_wire(model);
            e.staircase_step_kpa = levels.step_kpa;
            e.staircase_levels = levels.levels;
            e.staircase_hold_samples = levels.hold_samples;
            let mut failed = None;
            let outcome = me.identification_episode(e, n, |_, _, m, _| {
                collector
                    .push(&measurement_from_wire(m))
                    .unwrap_or_else(|x| {
                        failed = Some(x);
                        false
                    })
            })?;
            if let Err(interrupted) = outcome {
                return Ok(Err(interrupted));
            }
            if let Some(x) = failed {
                return Err(Box::new(x).into());
            }
            Ok(Ok(collector.finish()))
        })
    }

    /// An identification episode in lockstep ([`Orchestrator::run_episode`]) or, when
    /// [`Orchestrator::set_identification_realtime`], paced by the rig's clock
    /// ([`Orchestrator::run_episode_realtime`]).
    fn identification_episode(
        &mut self,
        e: EpisodeSample,
        n: usize,
        on_row: impl FnMut(u64, Option<&TruthSample>, &MeasurementSample, &CommandSample) -> bool,
    ) -> Result<Result<(), Interrupted>, OrchestratorError> {
        if self.identification_realtime {
            self.run_episode_realtime(e, n, on_row)
        } else {
            self.run_episode(e, n, on_row)
        }
    }

    /// An identification episode in real time: `e` paced by the rig's clock (plant-sim's 5 ms
    /// ticks of CLOCK_MONOTONIC, or a bridge board's), delivered lossy; every sample (k, truth
    /// if the rig has any, measurement, command) handed to `on_row` in order, until `n` samples
    /// or `on_row` returns false. The record must be continuous: a sample the rig skipped (a
    /// late tick) or a queue lost — a later one arrived on the same topic — makes it
    /// [`Interrupted::Gap`], and so does a replaced process ([`Interrupted::Replaced`]).
    fn run_episode_realtime(
        &mut self,
        mut e: EpisodeSample,
        n: usize,
        mut on_row: impl FnMut(u64, Option<&TruthSample>, &MeasurementSample, &CommandSample) -> bool,
    ) -> Result<Result<(), Interrupted>, OrchestratorError> {
        let episode = e.header.episode;
        e.clock = CLOCK_REALTIME;
        e.start_ns = frsba_wire::monotonic_ns() + REALTIME_LEAD.as_nanos() as u64;
        self.coils_done = 0;
        while self.truth.receive()?.is_some() {}
        while self.measurements.receive()?.is_some() {}
        while self.commands.receive()?.is_some() {}
        while self.coils.receive()?.is_some() {}
        frsba_wire::set_delivery(frsba_wire::Delivery::Lossy);
        self.episodes.send(e)?;
        let label = episode_label(&e);
        let mut a = Arrived::default();
        let mut cmds: BTreeMap<u64, CommandSample> = BTreeMap::new();
        let mut done = 0u64;
        let started = Instant::now();
        // The first sample is due after the lead.
        let mut last_progress = Instant::now() + REALTIME_LEAD;
        let mut throttle = frsba_study::progress::Throttle::new(PROGRESS_EVERY_S);
        let outcome = 'episode: loop {
            if done >= n as u64 {
                break Ok(());
            }
            // Rung by every command.
            self.doorbell.wait(Duration::from_millis(20))?;
            self.episodes.update_connections()?;
            self.drain(episode, done, &mut a)?;
            while let Some((id, c)) = self.commands.receive_with_origin()? {
                if c.header.episode == episode && c.header.seq >= done {
                    if a.origins.changed(CONTROLLER, id) {
                        a.changes.push((CONTROLLER, c.header.seq));
                    }
                    cmds.insert(c.header.seq, c);
                }
            }
            if let Some(&(process, at_sample)) = a.changes.first() {
                let resumed_after_ms = last_progress.elapsed().as_secs_f64() * 1e3;
                tracing::warn!(
                    episode,
                    "{label}: a new {process} took over at sample {at_sample}, {resumed_after_ms:.0} ms after the last sample"
                );
                break Err(Interrupted::Replaced(Restart {
                    process,
                    episode,
                    what: label.clone(),
                    at_sample,
                    resumed_after_ms,
                }));
            }
            loop {
                let k = done;
                if a.meas.contains_key(&k) && cmds.contains_key(&k) {
                    // Truth (on a simulated rig) was published before the measurement it was
                    // measured from: in the inbox by now if it is not here yet.
                    if !a.truth.contains_key(&k) {
                        self.drain(episode, done, &mut a)?;
                    }
                    let (Some(m), Some(c)) = (a.meas.remove(&k), cmds.remove(&k)) else {
                        break;
                    };
                    let t = a.truth.remove(&k);
                    done += 1;
                    last_progress = Instant::now();
                    let go_on = on_row(k, t.as_ref(), &m, &c);
                    self.report(&mut throttle, started, &label, done, n as u64);
                    if !go_on || done >= n as u64 {
                        break 'episode Ok(());
                    }
                    continue;
                }
                // Each topic arrives in order from its one publisher: a later sample here and
                // none for k means k's never comes.
                let later = |keys: Option<&u64>| keys.is_some_and(|&j| j > k);
                let missing = if !a.meas.contains_key(&k) && later(a.meas.keys().next_back()) {
                    Some("measurement")
                } else if !cmds.contains_key(&k) && later(cmds.keys().next_back()) {
                    Some("command")
                } else {
                    None
                };
                if let Some(missing) = missing {
                    tracing::warn!(episode, "{label}: the {missing} of sample {k} never came");
                    break 'episode Err(Interrupted::Gap {
                        episode,
                        what: label.clone(),
                        at_sample: k,
                        missing,
                    });
                }
                break;
            }
            if last_progress.elapsed() > STALL_TIMEOUT {
                let stage = if a.meas.contains_key(&done) {
                    "no command"
                } else {
                    "no measurement"
                };
                return Err(OrchestratorError::Episode {
                    episode,
                    message: format!(
                        "{label} (real time): {stage} for sample {done} within {STALL_TIMEOUT:?}: \
                         is every service running?"
                    ),
                });
            }
        };
        let idle = self.next_episode(EpisodeKind::Idle, 0, 0);
        self.episodes.send(idle)?;
        // Between episodes nothing is paced: a burst this process publishes next (ident's fit
        // records) waits for the sinks instead of losing what their queues cannot hold (23,197
        // of the fit's samples were lost after a real-time identification on the HIL rig).
        frsba_wire::set_delivery(frsba_wire::Delivery::Lossless);
        Ok(outcome)
    }
}

impl<S: Service> Orchestrator<S> {
    /// One tracking run in real time: the rig's clock ticks at 200 Hz (plant-sim's on
    /// CLOCK_MONOTONIC, or a bridge board's); rows are the samples that got a command (a
    /// missing one is counted, not invented). Truth is optional: a rig of real hardware (or an
    /// emulated one) publishes none; latency is then measured from the measurement's publish.
    pub fn track_realtime(
        &mut self,
        kind: ControllerKind,
        model: &ControllerModel,
        pid_gains: PidGains,
        trajectory: &Trajectory,
        duration_s: f64,
        seed: u64,
        skip_s: f64,
    ) -> Result<(TrackingRun, RealtimeStats), OrchestratorError> {
        let n = sample_count(duration_s, self.sample_hz);
        let mut e = self.next_episode(EpisodeKind::Tracking, seed, n);
        e.model = model_to_wire(model);
        e.pid_gains = [pid_gains.kp, pid_gains.ki, pid_gains.kd];
        e.set_controller(code(kind));
        e.set_trajectory_name(trajectory.name());
        e.clock = CLOCK_REALTIME;
        // Sample 0 a little ahead, so every service has reset for the episode.
        e.start_ns = frsba_wire::monotonic_ns() + REALTIME_LEAD.as_nanos() as u64;
        let episode = e.header.episode;
        while self.truth.receive()?.is_some() {}
        while self.measurements.receive()?.is_some() {}
        while self.commands.receive()?.is_some() {}
        while self.coils.receive()?.is_some() {}
        frsba_wire::set_delivery(frsba_wire::Delivery::Lossy);
        self.episodes.send(e)?;
        let started = Instant::now();
        let mut truth = BTreeMap::new();
        let mut meas = BTreeMap::new();
        let mut cmds = BTreeMap::new();
        let mut coil_log: BTreeMap<u64, CoilSummary> = BTreeMap::new();
        let mut misses = 0u64;
        let mut origins = Origins::default();
        let mut last_sample = Instant::now();
        let what = episode_label(&e);
        let mut note = |me: &mut Self, process: &'static str, id: u128, k: u64, last: Instant| {
            if origins.changed(process, id) {
                let resumed_after_ms = last.elapsed().as_secs_f64() * 1e3;
                tracing::warn!(
                    episode,
                    "{what}: a new {process} took over at sample {k}, {resumed_after_ms:.0} ms after the last sample"
                );
                me.restarts.push(Restart {
                    process,
                    episode,
                    what: what.clone(),
                    at_sample: k,
                    resumed_after_ms,
                });
            }
        };
        let limit = Duration::from_secs_f64(duration_s + 2.0);
        let label = episode_label(&e);
        let mut throttle = frsba_study::progress::Throttle::new(PROGRESS_EVERY_S);
        // The newest sample seen: truth on the simulated rig, the measurement on hardware.
        let newest = |truth: &BTreeMap<u64, TruthSample>,
                      meas: &BTreeMap<u64, MeasurementSample>| {
            let t = truth.keys().next_back().map_or(0, |k| k + 1);
            let m = meas.keys().next_back().map_or(0, |k| k + 1);
            t.max(m)
        };
        while started.elapsed() < limit {
            let done = newest(&truth, &meas);
            self.report(&mut throttle, started, &label, done, n as u64);
            self.doorbell.wait(Duration::from_millis(20))?;
            // A service that restarted mid-run learns the episode from the topic's history.
            self.episodes.update_connections()?;
            while let Some((id, t)) = self.truth.receive_with_origin()? {
                if t.header.episode == episode {
                    note(self, PLANT_SIM, id, t.header.seq, last_sample);
                    misses = misses.max(u64::from(t.deadline_misses));
                    truth.insert(t.header.seq, t);
                    self.fault.at_sample("ident", episode, true, t.header.seq);
                    last_sample = Instant::now();
                }
            }
            while let Some((id, m)) = self.measurements.receive_with_origin()? {
                if m.header.episode == episode {
                    note(self, SENSOR, id, m.header.seq, last_sample);
                    meas.insert(m.header.seq, m);
                }
            }
            while let Some((id, c)) = self.commands.receive_with_origin()? {
                if c.header.episode == episode {
                    note(self, CONTROLLER, id, c.header.seq, last_sample);
                    cmds.insert(c.header.seq, c);
                }
            }
            while let Some((id, c)) = self.coils.receive_with_origin()? {
                if c.header.episode == episode {
                    note(self, VALVE_DRIVER, id, c.header.seq, last_sample);
                    coil_log
                        .entry(c.header.seq)
                        .or_insert_with(|| CoilSummary::of(&c));
                }
            }
            let last = n as u64 - 1;
            if (truth.contains_key(&last) || meas.contains_key(&last))
                && coil_log.contains_key(&last)
            {
                break;
            }
        }
        let done = newest(&truth, &meas);
        self.report(&mut throttle, started, &label, done.max(n as u64), n as u64);
        let wall_s = started.elapsed().as_secs_f64() - 0.1;
        let idle = self.next_episode(EpisodeKind::Idle, 0, 0);
        self.episodes.send(idle)?;
        let mut log = Vec::with_capacity(n);
        let mut indexes = IndexAccumulator::new(skip_s);
        let mut latencies = Vec::with_capacity(n);
        let mut missing = 0u64;
        for k in 0..n as u64 {
            let Some(m) = meas.get(&k) else {
                missing += 1;
                continue;
            };
            let t = truth.get(&k);
            let from_ns = t.map_or(m.header.stamp_ns, |t| t.header.stamp_ns);
            if let Some(stamp) = coil_log.get(&k).map(|c| c.stamp_ns) {
                latencies.push(stamp.saturating_sub(from_ns) as f64 / 1e3);
            }
            let Some(c) = cmds.get(&k) else {
                missing += 1;
                continue;
            };
            let (sample, row) = tracking_sample(trajectory, t, m, c);
            indexes.push(&sample);
            log.push(row);
        }
        if log.is_empty() {
            return Err(OrchestratorError::Episode {
                episode,
                message: "real-time run produced no sample: is every service running?".into(),
            });
        }
        let run = TrackingRun {
            controller: kind.label().to_string(),
            trajectory: trajectory.name().to_string(),
            simulated_s: n as f64 / self.sample_hz,
            indexes: indexes.finish(),
            log,
        };
        let stats = RealtimeStats {
            deadline_misses: misses,
            missing_commands: missing,
            latency_us: Latency::of(latencies),
            wall_s,
            coils: coil_log.into_values().collect(),
            commands: cmds
                .values()
                .map(|c| (c.header.seq, c.header.stamp_ns))
                .collect(),
        };
        Ok((run, stats))
    }
}

/// What sample k of a tracking episode adds to the indexes and the log — one function for the
/// live run and for the run rebuilt from its recording (`frsba report`), so both agree exactly.
pub fn tracking_sample(
    trajectory: &Trajectory,
    t: Option<&TruthSample>,
    m: &MeasurementSample,
    c: &CommandSample,
) -> (IndexSample, LogRow) {
    (
        IndexSample {
            time_s: m.time_s,
            error_deg: m.angle_deg - c.reference[0],
            duty: c.duty,
            quasi_steady: trajectory.is_quasi_steady(m.time_s),
        },
        row(m.time_s, c.reference[0], t, m, c),
    )
}

/// What sample k of an excitation episode adds to its record (None during the precharge).
pub fn excitation_row(
    k: u64,
    precharge_samples: u64,
    sample_hz: f64,
    t: Option<&TruthSample>,
    m: &MeasurementSample,
    c: &CommandSample,
) -> Option<LogRow> {
    (k >= precharge_samples).then(|| row((k - precharge_samples) as f64 / sample_hz, 0.0, t, m, c))
}

/// A log row as the in-process loops write it; the truth columns empty without a truth sample
/// (a rig of real hardware has none).
pub fn row(
    time_s: f64,
    reference_deg: f64,
    t: Option<&TruthSample>,
    m: &MeasurementSample,
    c: &CommandSample,
) -> LogRow {
    LogRow {
        time_s,
        reference_deg,
        angle_deg: m.angle_deg,
        angle_true_deg: t.map(|t| t.angle_deg),
        rate_dps: m.rate_dps,
        pressure_kpa: m.chamber_kpa,
        pressure_true_kpa: t.map(|t| t.pressure_kpa),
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
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_pipeline::convert::coils_to_wire;
    use frsba_valve::PwmGenerator;

    /// One publish reaches its subscribers one after another, and waits at a full queue on the
    /// way: the orchestrator can get Command(k) before the Truth(k) and Measurement(k) it
    /// answers. A chain that publishes every command first (and its samples 2 ms later) still
    /// yields every row, in order. (The orchestrator took topics in arrival order and failed
    /// with "command k arrived before its truth/measurement", 12 runs of 60 of `frsba up` on a
    /// loaded machine.)
    #[test]
    fn rows_are_joined_whatever_order_their_topics_arrive_in() {
        type S = iceoryx2::service::ipc_threadsafe::Service;
        let domain = frsba_wire::OwnedDomain::new("orchjoin");
        let name = domain.name().to_string();
        let configs = frsba_study::ConfigSet::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config"),
            None,
        )
        .unwrap();
        let trajectory = configs.trajectories.get("T1").unwrap().clone();
        let bus = Bus::<S>::new(&name, "orchestrator").unwrap();
        let mut orchestrator = Orchestrator::new(&bus, 200.0).unwrap();
        let chain_domain = name.clone();
        let chain = std::thread::spawn(move || {
            let bus = Bus::<S>::new(&chain_domain, "chain").unwrap();
            let episodes = bus.inbox::<EpisodeSample>(topic::EPISODE).unwrap();
            let truth = bus.outbox::<TruthSample>(topic::TRUTH, &[]).unwrap();
            let meas = bus
                .outbox::<MeasurementSample>(topic::MEASUREMENT, &[])
                .unwrap();
            let cmds = bus
                .outbox::<CommandSample>(topic::COMMAND, &[ORCHESTRATOR])
                .unwrap();
            let coils = bus.outbox::<CoilSample>(topic::COILS, &[]).unwrap();
            let deadline = Instant::now() + Duration::from_secs(20);
            let e = loop {
                assert!(Instant::now() < deadline, "no episode");
                match episodes.receive().unwrap() {
                    Some(e) if e.is(EpisodeKind::Tracking) => break e,
                    _ => std::thread::sleep(Duration::from_millis(1)),
                }
            };
            for k in 0..e.n_samples {
                let h = |source| header(k, e.header.episode, 200.0, source);
                cmds.send(CommandSample {
                    header: h(SourceId::Controller),
                    measurement_seq: k,
                    ..CommandSample::default()
                })
                .unwrap();
                std::thread::sleep(Duration::from_millis(2));
                truth
                    .send(TruthSample {
                        header: h(SourceId::PlantSim),
                        time_s: k as f64 / 200.0,
                        ..TruthSample::default()
                    })
                    .unwrap();
                meas.send(MeasurementSample {
                    header: h(SourceId::Sensor),
                    time_s: k as f64 / 200.0,
                    ..MeasurementSample::default()
                })
                .unwrap();
                coils
                    .send(CoilSample {
                        header: h(SourceId::ValveDriver),
                        ..CoilSample::default()
                    })
                    .unwrap();
            }
        });
        let model = frsba_pipeline::convert::model_from_wire(&frsba_wire::ModelWire::default());
        let gains = PidGains {
            kp: 1.0,
            ki: 0.0,
            kd: 0.0,
        };
        let run = orchestrator
            .track(ControllerKind::Pid, &model, gains, &trajectory, 1.0, 1, 0.0)
            .unwrap();
        chain.join().unwrap();
        assert_eq!(run.log.len(), 200);
        for (k, row) in run.log.iter().enumerate() {
            assert_eq!(row.time_s, k as f64 / 200.0);
        }
        assert!(orchestrator.take_restarts().is_empty());
    }

    /// A coil latched on when the watchdog cuts it at the window's start is off in that window
    /// (it was counted as on, which put the real-time kill test's closure one window late
    /// whenever a pulse was in progress at the cut).
    #[test]
    fn a_coil_cut_at_the_window_start_counts_as_off() {
        let mut pwm = PwmGenerator::new(60.0, 200.0).unwrap();
        // Duty 0.9 on the charging valve until a window ends with its coil on.
        let mut k = 0;
        while !pwm.window(k, [0.9, 0.0]).final_on(0) {
            k += 1;
        }
        let held = pwm.window(k + 1, [0.9, 0.0]);
        assert!(held.final_on(0));
        let summary = |k, s| {
            CoilSummary::of(&coils_to_wire(
                header(k, 1, 200.0, SourceId::ValveDriver),
                s,
                [0.0; 2],
                1,
            ))
        };
        assert!(summary(k + 1, &held).any_on);
        let cut = pwm.window_cut(k + 2, [0.0; 2], [true; 2]);
        assert!(cut.initial_on[0], "the coil enters the window on");
        assert!(!summary(k + 2, &cut).any_on);
        let after = pwm.window_cut(k + 3, [0.0; 2], [true; 2]);
        assert!(!summary(k + 3, &after).any_on);
    }
}
