//! The service loops. Each blocks on its doorbell (with a short timeout only to notice
//! termination), applies a new episode before any data, and processes its inbox in order.
//!
//! Three rules make the chain robust to start-up order, restarts and stalls:
//! - **No sample of a newer episode is dropped.** A sample whose episode the service has not
//!   applied yet was published after that episode (the orchestrator publishes an episode
//!   before anything produces its samples), so the episode is in the inbox by then: the
//!   service looks there before it decides the sample is stale ([`Episodes::follow`]).
//! - **Every stage is idempotent.** A stage that receives again the input it answered last
//!   (same episode, same sample) sends the same answer again without stepping its core. In
//!   lockstep, plant-sim re-publishes its current sample while the chain is stalled
//!   ([`STALL_REPUBLISH`]), so a stage that was restarted in the middle of a period gets that
//!   period's input, and the ones before it repeat their answers: the chain resumes from the
//!   sample it stopped at.
//! - **A process that joins a running episode starts from its current sample** (the episode
//!   topic keeps its last sample, delivered to late subscribers).

use core::time::Duration;
use std::time::Instant;

use frsba_control::PidGains;
use frsba_stages::{
    ConfigSet, ControllerKind, ControllerStage, DriverStage, PlantStage, SensorStage,
    plant_with_seed,
};
use frsba_valve::Command;
use frsba_wire::{
    Bus, CLOCK_REALTIME, CoilSample, CommandSample, ControllerCode, Delivery, EpisodeKind,
    EpisodeSample, Inbox, MeasurementSample, RawSample, SourceId, TruthSample, WireSample, topic,
};
use iceoryx2::service::Service;

use crate::PipelineError;
use crate::convert::{
    coils_from_wire, coils_to_wire, command_to_wire, header, measurement_from_wire,
    measurement_to_wire, model_from_wire, raw_from_wire, raw_to_wire, truth_to_wire,
};
use crate::names::{CONTROLLER, ORCHESTRATOR, PLANT_SIM, SENSOR, VALVE_DRIVER};
use frsba_wire::fault::Injector;

/// How long a service sleeps on its doorbell before it checks for termination.
const IDLE_WAIT: Duration = Duration::from_millis(100);

/// Lockstep: plant-sim publishes its current sample again when no coil schedule came back for
/// this long. A healthy chain answers in tens of µs; only a stage that died (and is being
/// restarted), was stopped, or starves behind a full sink queue takes this long, and the
/// repeat is harmless then: every stage answers a repeated input with its same output.
pub const STALL_REPUBLISH: Duration = Duration::from_millis(500);

/// Decides when a loop looks for a termination request: asking costs a syscall, so a busy
/// chain asks at most every [`Wakes::CHECK_EVERY`], an idle one on every timeout.
#[derive(Debug)]
struct Wakes {
    last_check: Instant,
}

impl Default for Wakes {
    fn default() -> Self {
        Self {
            last_check: Instant::now(),
        }
    }
}

impl Wakes {
    const CHECK_EVERY: Duration = Duration::from_millis(20);

    fn should_stop<S: Service>(&mut self, bus: &Bus<S>, rung: bool) -> bool {
        if rung && self.last_check.elapsed() < Self::CHECK_EVERY {
            return false;
        }
        self.last_check = Instant::now();
        bus.termination_requested()
    }
}

/// The episode inbox of a service.
struct Episodes<S: Service> {
    inbox: Inbox<S, EpisodeSample>,
}

impl<S: Service> Episodes<S> {
    fn new(bus: &Bus<S>) -> Result<Self, PipelineError> {
        Ok(Self {
            inbox: bus.inbox(topic::EPISODE)?,
        })
    }

    /// The newest episode that arrived, if any. Its clock sets how this process's publishers
    /// treat a full subscriber queue: lockstep waits (nothing is lost, the recorder included),
    /// real time never waits.
    fn newest(&self) -> Result<Option<EpisodeSample>, PipelineError> {
        let e = self.inbox.latest()?;
        if let Some(e) = &e {
            frsba_wire::set_delivery(if e.clock == CLOCK_REALTIME {
                Delivery::Lossy
            } else {
                Delivery::Lossless
            });
        }
        Ok(e)
    }

    /// A sample of episode `sample_episode` arrived while the service runs `current`: if it is
    /// not the current one, the episode it belongs to may be waiting in the inbox (it was
    /// published before the sample). Returns the newest waiting episode, if any, for the
    /// caller to apply before it judges the sample.
    fn follow(
        &self,
        current: Option<u64>,
        sample_episode: u64,
    ) -> Result<Option<EpisodeSample>, PipelineError> {
        if current == Some(sample_episode) {
            return Ok(None);
        }
        self.newest()
    }
}

/// An inbox whose samples are handled in episode order. One publish reaches its subscribers
/// one after another (and waits at a full queue on the way), so a fast stage's output can
/// overtake the episode sample on its way to a slower subscriber: a sample of an episode the
/// service has not applied yet is held, and handled first once its episode is applied.
struct Ordered<S: Service, T: WireSample> {
    inbox: Inbox<S, T>,
    /// Samples of an episode not applied yet (bounded: [`Ordered::MAX_HELD`]).
    early: std::collections::VecDeque<T>,
    /// Samples to handle before the inbox: held ones whose episode came, then the one that
    /// revealed it.
    ready: std::collections::VecDeque<T>,
}

impl<S: Service, T: WireSample> Ordered<S, T> {
    /// More than any overtaking holds (one sample in lockstep, a few periods in real time).
    const MAX_HELD: usize = 64;

    fn new(bus: &Bus<S>, topic: &str) -> Result<Self, PipelineError> {
        Ok(Self {
            inbox: bus.inbox(topic)?,
            early: std::collections::VecDeque::new(),
            ready: std::collections::VecDeque::new(),
        })
    }

    /// The next sample to handle.
    fn next(&mut self) -> Result<Option<T>, PipelineError> {
        if let Some(s) = self.ready.pop_front() {
            return Ok(Some(s));
        }
        Ok(self.inbox.receive()?)
    }

    /// `s` belongs to an episode not applied (yet).
    fn hold(&mut self, s: T) {
        if self.early.len() == Self::MAX_HELD {
            self.early.pop_front();
        }
        self.early.push_back(s);
    }

    /// Episode `id` (None: none) was applied: its held samples come next, then `revealing`
    /// (the sample that made the service look for it); samples of other episodes are dropped.
    fn applied(&mut self, id: Option<u64>, revealing: Option<T>) {
        let held = std::mem::take(&mut self.early);
        self.ready
            .extend(held.into_iter().filter(|s| Some(s.header().episode) == id));
        self.ready.extend(revealing);
    }
}

fn is_tracking(e: &EpisodeSample) -> bool {
    e.episode_kind() == Ok(EpisodeKind::Tracking)
}

/// An episode a stage has work in: not idle, with samples (an unknown kind is an error of the
/// controller, which must know what to run; the other stages serve its samples).
fn runs_something(e: &EpisodeSample) -> bool {
    e.episode_kind() != Ok(EpisodeKind::Idle) && e.n_samples > 0
}

fn episode_error(e: &EpisodeSample, message: impl Into<String>) -> PipelineError {
    PipelineError::Episode {
        episode: e.header.episode,
        message: message.into(),
    }
}

/// The sample a real-time episode is at now (the window CLOCK_MONOTONIC is in).
fn current_window(e: &EpisodeSample, period_ns: u64) -> u64 {
    frsba_wire::monotonic_ns().saturating_sub(e.start_ns) / period_ns
}

/// Print the readiness line process-compose waits for.
fn announce_ready(name: &str) {
    frsba_wire::say_stdout!("ready");
    frsba_wire::say!("{name}: ports up, waiting for episodes");
}

/// `plant-sim`: the simulated hardware. Time master of the chain: in lockstep it advances when
/// the coils of the current window arrive; in real time at every 5 ms tick of CLOCK_MONOTONIC,
/// with whatever coil schedule arrived for the window (none: a deadline miss, both coils off).
pub fn plant_sim<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
) -> Result<(), PipelineError> {
    let sample_hz = configs.study.timing.sample_hz;
    let period_ns = (1e9 / sample_hz).round() as u64;
    let episodes = Episodes::new(bus)?;
    let coils = bus.inbox::<CoilSample>(topic::COILS)?;
    let raw_out = bus.outbox::<RawSample>(topic::RAW, &[SENSOR])?;
    let truth_out = bus.outbox::<TruthSample>(topic::TRUTH, &[])?;
    let doorbell = bus.doorbell(PLANT_SIM)?;
    announce_ready(PLANT_SIM);
    struct Run {
        episode: u64,
        tracking: bool,
        n: u64,
        k: u64,
        plant: PlantStage,
        realtime: bool,
        start_ns: u64,
        /// Real time: schedules received for windows ≥ k (early ones after a stall).
        pending: std::collections::BTreeMap<u64, CoilSample>,
        misses: u32,
        /// Lockstep: sample k as published, and when: published again while the chain stalls.
        last: Option<(TruthSample, RawSample)>,
        published_at: Instant,
    }
    let start = |e: &EpisodeSample| -> Result<Run, PipelineError> {
        let plant = PlantStage::new(&plant_with_seed(&configs.plant, e.seed))
            .map_err(|x| episode_error(e, x.to_string()))?;
        Ok(Run {
            episode: e.header.episode,
            tracking: is_tracking(e),
            n: e.n_samples,
            k: 0,
            plant,
            realtime: e.clock == CLOCK_REALTIME,
            start_ns: e.start_ns,
            pending: std::collections::BTreeMap::new(),
            misses: 0,
            last: None,
            published_at: Instant::now(),
        })
    };
    let mut publish = |r: &mut Run| -> Result<(), PipelineError> {
        faults.at_sample(PLANT_SIM, r.episode, r.tracking, r.k);
        let truth = *r.plant.truth();
        let raw = r.plant.sample();
        let mut h = header(r.k, r.episode, sample_hz, SourceId::PlantSim);
        h.flags = r.misses;
        let (t, w) = (truth_to_wire(h, &truth), raw_to_wire(h, &raw));
        truth_out.send(t)?;
        raw_out.send(w)?;
        r.last = Some((t, w));
        r.published_at = Instant::now();
        Ok(())
    };
    let mut run: Option<Run> = None;
    let mut wakes = Wakes::default();
    loop {
        // Real time: sleep to the next tick on CLOCK_MONOTONIC (the doorbell's timed wait is
        // not precise enough to pace 200 Hz; coil schedules wait in the inbox until the tick).
        let rung = match &run {
            Some(r) if r.realtime => {
                sleep_until(r.start_ns + (r.k + 1) * period_ns);
                true
            }
            _ => doorbell.wait(IDLE_WAIT)?,
        };
        if wakes.should_stop(bus, rung || run.as_ref().is_some_and(|r| r.realtime)) {
            break;
        }
        if let Some(e) = episodes.newest()? {
            run = None;
            if runs_something(&e) {
                let mut r = start(&e)?;
                if r.realtime {
                    sleep_until(r.start_ns);
                }
                publish(&mut r)?;
                run = Some(r);
            }
        }
        while let Some(c) = coils.receive()? {
            let Some(r) = run.as_mut() else { continue };
            if r.realtime {
                if c.header.episode == r.episode && c.header.seq >= r.k {
                    r.pending.insert(c.header.seq, c);
                }
                continue;
            }
            if c.header.episode != r.episode || c.header.seq != r.k {
                continue;
            }
            r.plant.advance(&coils_from_wire(&c));
            r.k += 1;
            if r.k < r.n {
                publish(r)?;
            } else {
                run = None;
            }
        }
        // Lockstep: no schedule came back for a while — a stage is being restarted, stopped,
        // or starved. Publish the same sample again: a restarted stage gets its input, the
        // others answer with what they answered before.
        if let Some(r) = run.as_mut().filter(|r| !r.realtime)
            && r.published_at.elapsed() >= STALL_REPUBLISH
            && let Some((t, w)) = r.last
        {
            truth_out.send(t)?;
            raw_out.send(w)?;
            r.published_at = Instant::now();
        }
        // Real time: every tick that passed (several after a stall) integrates its window with
        // what arrived for it; only the newest sample is published — samples of windows that
        // are already over would only yield stale commands.
        let mut advanced = false;
        while let Some(r) = run.as_mut().filter(|r| r.realtime) {
            let tick = r.start_ns + (r.k + 1) * period_ns;
            if frsba_wire::monotonic_ns() < tick {
                break;
            }
            let schedule = match r.pending.remove(&r.k) {
                Some(c) => coils_from_wire(&c),
                None => {
                    r.misses += 1;
                    let t0 = r.k as f64 / sample_hz;
                    frsba_valve::CoilSchedule::constant(
                        t0,
                        (r.k + 1) as f64 / sample_hz,
                        [false; 2],
                    )
                }
            };
            let k = r.k;
            r.pending.retain(|&w, _| w > k);
            r.plant.advance(&schedule);
            r.k += 1;
            advanced = true;
            if r.k >= r.n {
                run = None;
            }
        }
        if advanced && let Some(r) = run.as_mut() {
            publish(r)?;
        }
    }
    Ok(())
}

/// When the valve driver gives up waiting for the command of window `k` (real time): half a
/// period into the window while the previous window had a command (a late command still
/// counts), or while it is one of the driver's first two windows (`first_k`: 0, or the window
/// a restarted driver joined at), and at the window's very start once two windows passed
/// without one — so the
/// watchdog closes both valves exactly two control periods after the last command's window.
fn fallback_due(start_ns: u64, k: u64, first_k: u64, last_k: Option<u64>, period_ns: u64) -> u64 {
    let window_start = start_ns + k * period_ns;
    // Before any command, the driver's first two windows (of the episode, or since it joined a
    // running one) wait for it as for a late one.
    let silent = last_k.map_or(k >= first_k + 2, |last| k >= last + 2);
    if silent {
        window_start
    } else {
        window_start + period_ns / 2
    }
}

/// Block on the doorbell until `due_ns`; the last 1.5 ms are slept on CLOCK_MONOTONIC, since
/// the doorbell's timed wait is not precise to the millisecond. Returns whether it was rung.
fn wait_until<S: Service>(
    doorbell: &frsba_wire::Doorbell<S>,
    due_ns: u64,
) -> Result<bool, PipelineError> {
    let now = frsba_wire::monotonic_ns();
    let margin = 1_500_000;
    if due_ns > now + margin {
        return Ok(doorbell.wait(Duration::from_nanos(due_ns - now - margin / 3 * 2))?);
    }
    sleep_until(due_ns);
    Ok(false)
}

/// Sleep (interruptibly, in slices) until CLOCK_MONOTONIC reaches `t_ns`.
fn sleep_until(t_ns: u64) {
    loop {
        let now = frsba_wire::monotonic_ns();
        if now >= t_ns {
            return;
        }
        std::thread::sleep(Duration::from_nanos((t_ns - now).min(50_000_000)));
    }
}

/// `sensor`: acquisition (calibration and the angular-rate estimate).
pub fn sensor<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
) -> Result<(), PipelineError> {
    let sample_hz = configs.study.timing.sample_hz;
    let episodes = Episodes::new(bus)?;
    let mut raw_in = Ordered::<S, RawSample>::new(bus, topic::RAW)?;
    let out = bus.outbox::<MeasurementSample>(topic::MEASUREMENT, &[CONTROLLER])?;
    let doorbell = bus.doorbell(SENSOR)?;
    announce_ready(SENSOR);
    struct Run {
        episode: u64,
        tracking: bool,
        acquisition: SensorStage,
        /// The last measurement sent: sent again for a repeated raw sample.
        last: Option<MeasurementSample>,
    }
    let start = |e: &EpisodeSample| -> Result<Option<Run>, PipelineError> {
        if !runs_something(e) {
            return Ok(None);
        }
        let acquisition = SensorStage::new(&configs.plant, &configs.study.acquisition, sample_hz)
            .map_err(|x| episode_error(e, x.to_string()))?;
        Ok(Some(Run {
            episode: e.header.episode,
            tracking: is_tracking(e),
            acquisition,
            last: None,
        }))
    };
    let mut run: Option<Run> = None;
    let mut wakes = Wakes::default();
    while !wakes.should_stop(bus, doorbell.wait(IDLE_WAIT)?) {
        if let Some(e) = episodes.newest()? {
            run = start(&e)?;
            raw_in.applied(run.as_ref().map(|r| r.episode), None);
        }
        while let Some(raw) = raw_in.next()? {
            if let Some(e) = episodes.follow(run.as_ref().map(|r| r.episode), raw.header.episode)? {
                run = start(&e)?;
                raw_in.applied(run.as_ref().map(|r| r.episode), Some(raw));
                continue;
            }
            let Some(r) = run.as_mut().filter(|r| r.episode == raw.header.episode) else {
                raw_in.hold(raw);
                continue;
            };
            let k = raw.header.seq;
            if let Some(last) = r.last.filter(|m| m.header.seq >= k) {
                if last.header.seq == k {
                    out.send(last)?;
                }
                continue;
            }
            faults.at_sample(SENSOR, r.episode, r.tracking, k);
            let m = r.acquisition.step(&raw_from_wire(&raw));
            let sample = measurement_to_wire(header(k, r.episode, sample_hz, SourceId::Sensor), &m);
            out.send(sample)?;
            r.last = Some(sample);
        }
    }
    Ok(())
}

/// The controller stage of an episode (None: an idle one). `kind_override` tracks with another
/// controller than the episode names (a controller swapped in mid-run).
fn episode_stage(
    e: &EpisodeSample,
    configs: &ConfigSet,
    kind_override: Option<ControllerKind>,
) -> Result<Option<ControllerStage>, PipelineError> {
    let model = model_from_wire(&e.model);
    let kind = e
        .episode_kind()
        .map_err(|x| episode_error(e, x.to_string()))?;
    let stage = match kind {
        EpisodeKind::Tracking => {
            let kind = match kind_override {
                Some(k) => k,
                None => match e
                    .controller_code()
                    .map_err(|x| episode_error(e, x.to_string()))?
                {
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
            ControllerStage::excite(configs, &model, e.signal, e.precharge_samples)
        }
        EpisodeKind::Relay => Ok(ControllerStage::relay(configs)),
        EpisodeKind::Idle => return Ok(None),
    };
    stage.map(Some).map_err(|x| episode_error(e, x.to_string()))
}

/// `controller`: ARC, SMC or PID tracking the episode's trajectory; the inner pressure loop in
/// excitation episodes; the relay tuner in relay episodes.
pub fn controller<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
) -> Result<(), PipelineError> {
    controller_as(bus, configs, faults, None)
}

/// [`controller`], tracking with `kind` whatever the episode names: a controller of another
/// kind swapped in mid-run (`frsba-controller --kind pid`) takes over the running episode.
pub fn controller_as<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
    kind_override: Option<ControllerKind>,
) -> Result<(), PipelineError> {
    let sample_hz = configs.study.timing.sample_hz;
    let episodes = Episodes::new(bus)?;
    let mut measurements = Ordered::<S, MeasurementSample>::new(bus, topic::MEASUREMENT)?;
    let out = bus.outbox::<CommandSample>(topic::COMMAND, &[VALVE_DRIVER, ORCHESTRATOR])?;
    let doorbell = bus.doorbell(CONTROLLER)?;
    announce_ready(CONTROLLER);
    struct Run {
        episode: u64,
        tracking: bool,
        stage: ControllerStage,
        /// The last command sent: sent again for a repeated measurement.
        last: Option<CommandSample>,
    }
    let start = |e: &EpisodeSample| -> Result<Option<Run>, PipelineError> {
        Ok(episode_stage(e, configs, kind_override)?.map(|stage| Run {
            episode: e.header.episode,
            tracking: is_tracking(e),
            stage,
            last: None,
        }))
    };
    let mut run: Option<Run> = None;
    let mut wakes = Wakes::default();
    while !wakes.should_stop(bus, doorbell.wait(IDLE_WAIT)?) {
        if let Some(e) = episodes.newest()? {
            run = start(&e)?;
            measurements.applied(run.as_ref().map(|r| r.episode), None);
        }
        while let Some(ms) = measurements.next()? {
            if let Some(e) = episodes.follow(run.as_ref().map(|r| r.episode), ms.header.episode)? {
                run = start(&e)?;
                measurements.applied(run.as_ref().map(|r| r.episode), Some(ms));
                continue;
            }
            let Some(r) = run.as_mut().filter(|r| r.episode == ms.header.episode) else {
                measurements.hold(ms);
                continue;
            };
            let k = ms.header.seq;
            if let Some(last) = r.last.filter(|c| c.measurement_seq >= k) {
                if last.measurement_seq == k {
                    out.send(last)?;
                }
                continue;
            }
            faults.at_sample(CONTROLLER, r.episode, r.tracking, k);
            let m = measurement_from_wire(&ms);
            let (output, reference) = r.stage.step(k, &m);
            let mut h = header(k, r.episode, sample_hz, SourceId::Controller);
            // Which controller process wrote it: a restart is a new command source.
            h.flags = std::process::id();
            let command = command_to_wire(h, k, &output, &reference);
            out.send(command)?;
            r.last = Some(command);
        }
    }
    Ok(())
}

/// `valve-driver`: duties → 60 Hz PWM coil schedules, through the driver's own safety core
/// (the [`DriverStage`] that `SimulatedRig::apply` runs). In real time it also wakes
/// at every period boundary: a period without a command steps the safety core with none, so
/// the watchdog closes both valves two periods after the last command even when the
/// controller is dead; a chamber reading older than the watchdog counts as none (a lost
/// sensor is a pressure fault: both valves closed). When it stops, it publishes a last
/// schedule with both coils off.
pub fn valve_driver<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
) -> Result<(), PipelineError> {
    let timing = &configs.study.timing;
    let period_ns = (1e9 / timing.sample_hz).round() as u64;
    let watchdog_ns = (configs.study.valve_safety.watchdog_s * 1e9).round() as u64;
    let episodes = Episodes::new(bus)?;
    let mut commands = Ordered::<S, CommandSample>::new(bus, topic::COMMAND)?;
    let mut measurements = Ordered::<S, MeasurementSample>::new(bus, topic::MEASUREMENT)?;
    let out = bus.outbox::<CoilSample>(topic::COILS, &[PLANT_SIM])?;
    let doorbell = bus.doorbell(VALVE_DRIVER)?;
    announce_ready(VALVE_DRIVER);
    struct Run {
        episode: u64,
        tracking: bool,
        driver: DriverStage,
        chamber_kpa: f64,
        /// Real time: when the chamber reading arrived (CLOCK_MONOTONIC, ns).
        chamber_at_ns: u64,
        realtime: bool,
        start_ns: u64,
        /// The next window the driver has not produced yet.
        next_k: u64,
        /// The first window it produced (0, or where a restarted driver joined).
        first_k: u64,
        /// The window of the last command (None before the first).
        last_k: Option<u64>,
        source: u32,
    }
    let start = |e: &EpisodeSample| -> Result<Option<Run>, PipelineError> {
        if !runs_something(e) {
            return Ok(None);
        }
        let driver = DriverStage::new(timing, &configs.study.valve_safety)
            .map_err(|x| episode_error(e, x.to_string()))?;
        let realtime = e.clock == CLOCK_REALTIME;
        // A driver that joins a running real-time episode (a restart) starts at the window the
        // clock is in, not at window 0.
        let first_k = if realtime {
            current_window(e, period_ns)
        } else {
            0
        };
        Ok(Some(Run {
            episode: e.header.episode,
            tracking: is_tracking(e),
            driver,
            chamber_kpa: f64::NAN,
            chamber_at_ns: 0,
            realtime,
            start_ns: e.start_ns,
            next_k: first_k,
            first_k,
            last_k: None,
            source: 1,
        }))
    };
    let publish = |r: &mut Run, k: u64, command: Option<&Command>| -> Result<(), PipelineError> {
        let now = frsba_wire::monotonic_ns();
        let now_s = if r.realtime {
            now.saturating_sub(r.start_ns) as f64 * 1e-9
        } else {
            k as f64 / timing.sample_hz
        };
        let chamber_kpa = if r.realtime && now.saturating_sub(r.chamber_at_ns) >= watchdog_ns {
            f64::NAN
        } else {
            r.chamber_kpa
        };
        let w = r.driver.window(k, now_s, command, chamber_kpa);
        out.send(coils_to_wire(
            header(k, r.episode, timing.sample_hz, SourceId::ValveDriver),
            &w.schedule,
            w.duty,
            w.state.code(),
        ))?;
        r.next_k = k + 1;
        Ok(())
    };
    let mut run: Option<Run> = None;
    let mut wakes = Wakes::default();
    loop {
        let rung = match &run {
            Some(r) if r.realtime => wait_until(
                &doorbell,
                fallback_due(r.start_ns, r.next_k, r.first_k, r.last_k, period_ns),
            )?,
            _ => doorbell.wait(IDLE_WAIT)?,
        };
        if wakes.should_stop(bus, rung || run.as_ref().is_some_and(|r| r.realtime)) {
            break;
        }
        let apply = |e: EpisodeSample,
                     run: &mut Option<Run>,
                     commands: &mut Ordered<S, CommandSample>,
                     measurements: &mut Ordered<S, MeasurementSample>|
         -> Result<(), PipelineError> {
            *run = start(&e)?;
            let id = run.as_ref().map(|r| r.episode);
            commands.applied(id, None);
            measurements.applied(id, None);
            Ok(())
        };
        if let Some(e) = episodes.newest()? {
            apply(e, &mut run, &mut commands, &mut measurements)?;
        }
        while let Some(m) = measurements.next()? {
            if let Some(e) = episodes.follow(run.as_ref().map(|r| r.episode), m.header.episode)? {
                apply(e, &mut run, &mut commands, &mut measurements)?;
            }
            match run.as_mut().filter(|r| r.episode == m.header.episode) {
                Some(r) => {
                    r.chamber_kpa = m.chamber_kpa;
                    r.chamber_at_ns = frsba_wire::monotonic_ns();
                }
                None => measurements.hold(m),
            }
        }
        while let Some(c) = commands.next()? {
            if let Some(e) = episodes.follow(run.as_ref().map(|r| r.episode), c.header.episode)? {
                apply(e, &mut run, &mut commands, &mut measurements)?;
                commands.ready.push_back(c);
                continue;
            }
            let Some(r) = run.as_mut().filter(|r| r.episode == c.header.episode) else {
                commands.hold(c);
                continue;
            };
            // Real time, after a stall of the driver itself (stopped, starved): the windows
            // already over are not produced — their schedules, and the commands for them,
            // would reach the plant too late. It goes on from the window the clock is in.
            if r.realtime {
                let current = frsba_wire::monotonic_ns().saturating_sub(r.start_ns) / period_ns;
                if current > r.next_k + 1 {
                    r.next_k = current;
                }
            }
            // A repeated command (the chain repeats its answers while it resumes), one for a
            // window already produced, or one for a window already over.
            if c.header.seq < r.next_k {
                continue;
            }
            let k = c.header.seq;
            faults.at_sample(VALVE_DRIVER, r.episode, r.tracking, k);
            // Real time: a restarted controller (another pid in `flags`) is a new source, whose
            // sequencing starts afresh. Lockstep keeps one source, as the in-process rig.
            if r.realtime && c.header.flags != 0 {
                r.source = c.header.flags;
            }
            let command = Command {
                source_id: r.source,
                seq: k,
                sample_time_s: k as f64 / timing.sample_hz,
                duty: c.duty,
                mode: c.mode,
            };
            publish(r, k, Some(&command))?;
            r.last_k = Some(k);
        }
        // Real time: a window without a command — the safety core decides alone.
        if let Some(r) = run.as_mut().filter(|r| r.realtime) {
            let now = frsba_wire::monotonic_ns();
            while now >= fallback_due(r.start_ns, r.next_k, r.first_k, r.last_k, period_ns) {
                let k = r.next_k;
                publish(r, k, None)?;
            }
        }
    }
    // Stopping: the next window with both coils off, whatever came before (a driver that is
    // told to stop never leaves a valve energized behind it).
    if let Some(r) = run.as_mut() {
        let k = r.next_k;
        let w = r.driver.off(k);
        out.send(coils_to_wire(
            header(k, r.episode, timing.sample_hz, SourceId::ValveDriver),
            &w.schedule,
            w.duty,
            w.state.code(),
        ))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sample that overtook its episode (published after it, received before it) is held
    /// and handled once the episode is applied, before what came after it; samples of other
    /// episodes are dropped then. (Services dropped it as "another episode's", and the chain
    /// stalled.)
    #[test]
    fn a_sample_that_overtook_its_episode_is_held_for_it() {
        type S = iceoryx2::service::ipc_threadsafe::Service;
        let domain = frsba_wire::OwnedDomain::new("ordered");
        let bus = Bus::<S>::new(domain.name(), "stage").unwrap();
        let mut raw = Ordered::<S, RawSample>::new(&bus, topic::RAW).unwrap();
        let out = bus.outbox::<RawSample>(topic::RAW, &[]).unwrap();
        let sample = |episode, k| RawSample {
            header: header(k, episode, 200.0, SourceId::PlantSim),
            ..RawSample::default()
        };
        // Episode 7 is not applied yet: its sample 0 and a stale one of episode 6 arrive.
        out.send(sample(7, 0)).unwrap();
        out.send(sample(6, 99)).unwrap();
        for _ in 0..2 {
            let s = raw.next().unwrap().unwrap();
            raw.hold(s);
        }
        assert!(raw.next().unwrap().is_none());
        // Episode 7 applied, revealed by its sample 1: 0 comes first, then 1; 6's is gone.
        raw.applied(Some(7), Some(sample(7, 1)));
        let order: Vec<(u64, u64)> = std::iter::from_fn(|| raw.next().unwrap())
            .map(|s| (s.header.episode, s.header.seq))
            .collect();
        assert_eq!(order, [(7, 0), (7, 1)]);
    }

    #[test]
    fn a_driver_waits_for_its_first_command_and_closes_two_windows_after_the_last() {
        // The first two windows wait half a period for the first command, also those of a
        // driver that joined a running episode at window 7 (it dropped every command when its
        // fallback came at the window start: a restarted driver never drove a valve again).
        assert_eq!(fallback_due(1_000, 0, 0, None, 100), 1_050);
        assert_eq!(fallback_due(1_000, 7, 7, None, 100), 1_750);
        assert_eq!(fallback_due(1_000, 8, 7, None, 100), 1_850);
        // Still no command: closed at the window start.
        assert_eq!(fallback_due(1_000, 9, 7, None, 100), 1_900);
        // One window after a command: half a period of grace for a late one.
        assert_eq!(fallback_due(1_000, 8, 0, Some(7), 100), 1_850);
        // Two windows after: the watchdog's moment, at the window start.
        assert_eq!(fallback_due(1_000, 9, 0, Some(7), 100), 1_900);
    }
}
