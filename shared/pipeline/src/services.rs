//! The service loops. Each blocks on its doorbell (with a short timeout only to notice
//! termination), applies a new episode before any data, and processes its inbox in order.

use core::time::Duration;

use frsba_control::{ControlOutput, Controller, PidGains, PressureLoop, Reference, RelayTuner};
use frsba_plant::{Plant, SensorModel};
use frsba_sensor::{Acquisition, AcquisitionConfig, Measurement};
use frsba_signal::{Multisine, Trajectory};
use frsba_study::ConfigSet;
use frsba_study::claims::ControllerKind;
use frsba_study::closed_loop::{control_input, reference_from};
use frsba_study::study::{build_controller, plant_with_seed};
use frsba_valve::{Command, PwmGenerator, ValveSafety};
use frsba_wire::{
    Bus, CLOCK_REALTIME, CoilSample, CommandSample, ControllerCode, Delivery, EpisodeKind,
    EpisodeSample, Inbox, MeasurementSample, RawSample, SourceId, TruthSample, topic,
};
use iceoryx2::service::Service;

use crate::PipelineError;
use crate::convert::{
    coils_from_wire, coils_to_wire, command_to_wire, header, measurement_from_wire,
    measurement_to_wire, model_from_wire, raw_from_wire, raw_to_wire, truth_to_wire,
};
use crate::names::{CONTROLLER, ORCHESTRATOR, PLANT_SIM, SENSOR, VALVE_DRIVER};

/// How long a service sleeps on its doorbell before it checks for termination.
const IDLE_WAIT: Duration = Duration::from_millis(100);

/// Decides when a loop looks for a termination request: asking costs a syscall, so a busy
/// chain asks at most every [`Wakes::CHECK_EVERY`], an idle one on every timeout.
#[derive(Debug)]
struct Wakes {
    last_check: std::time::Instant,
}

impl Default for Wakes {
    fn default() -> Self {
        Self {
            last_check: std::time::Instant::now(),
        }
    }
}

impl Wakes {
    const CHECK_EVERY: Duration = Duration::from_millis(20);

    fn should_stop<S: Service>(&mut self, bus: &Bus<S>, rung: bool) -> bool {
        if rung && self.last_check.elapsed() < Self::CHECK_EVERY {
            return false;
        }
        self.last_check = std::time::Instant::now();
        bus.termination_requested()
    }
}

/// The newest episode in `inbox`, if any arrived. Its clock sets how this process's
/// publishers treat a full subscriber queue: lockstep waits (nothing is lost, the recorder
/// included), real time never waits.
fn newest_episode<S: Service>(
    inbox: &Inbox<S, EpisodeSample>,
) -> Result<Option<EpisodeSample>, PipelineError> {
    let e = inbox.latest()?;
    if let Some(e) = &e {
        frsba_wire::set_delivery(if e.clock == CLOCK_REALTIME {
            Delivery::Lossy
        } else {
            Delivery::Lossless
        });
    }
    Ok(e)
}

fn episode_error(e: &EpisodeSample, message: impl Into<String>) -> PipelineError {
    PipelineError::Episode {
        episode: e.header.episode,
        message: message.into(),
    }
}

/// Print the readiness line process-compose waits for.
fn announce_ready(name: &str) {
    frsba_wire::say_stdout!("ready");
    frsba_wire::say!("{name}: ports up, waiting for episodes");
}

/// `plant-sim`: the simulated hardware. Time master of the chain: in lockstep it advances when
/// the coils of the current window arrive; in real time at every 5 ms tick of CLOCK_MONOTONIC,
/// with whatever coil schedule arrived for the window (none: a deadline miss, both coils off).
pub fn plant_sim<S: Service>(bus: &Bus<S>, configs: &ConfigSet) -> Result<(), PipelineError> {
    let sample_hz = configs.study.timing.sample_hz;
    let period_ns = (1e9 / sample_hz).round() as u64;
    let episodes = bus.inbox::<EpisodeSample>(topic::EPISODE)?;
    let coils = bus.inbox::<CoilSample>(topic::COILS)?;
    let raw_out = bus.outbox::<RawSample>(topic::RAW, &[SENSOR])?;
    let truth_out = bus.outbox::<TruthSample>(topic::TRUTH, &[])?;
    let doorbell = bus.doorbell(PLANT_SIM)?;
    announce_ready(PLANT_SIM);
    struct Run {
        episode: u64,
        n: u64,
        k: u64,
        plant: Plant,
        sensors: SensorModel,
        realtime: bool,
        start_ns: u64,
        /// Real time: schedules received for windows ≥ k (early ones after a stall).
        pending: std::collections::BTreeMap<u64, CoilSample>,
        misses: u32,
    }
    let mut run: Option<Run> = None;
    let publish = |r: &mut Run| -> Result<(), PipelineError> {
        let truth = *r.plant.state();
        let raw = r.sensors.sample(&truth);
        let mut h = header(r.k, r.episode, sample_hz, SourceId::PlantSim);
        h.flags = r.misses;
        truth_out.send(truth_to_wire(h, &truth))?;
        raw_out.send(raw_to_wire(h, &raw))?;
        Ok(())
    };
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
        if let Some(e) = newest_episode(&episodes)? {
            run = None;
            if e.kind != EpisodeKind::Idle as u8 && e.n_samples > 0 {
                let plant_cfg = plant_with_seed(&configs.plant, e.seed);
                let plant = Plant::new(&plant_cfg).map_err(|x| episode_error(&e, x.to_string()))?;
                let sensors = SensorModel::new(&plant_cfg.sensors, &plant_cfg.noise)
                    .map_err(|x| episode_error(&e, x.to_string()))?;
                let realtime = e.clock == CLOCK_REALTIME;
                let mut r = Run {
                    episode: e.header.episode,
                    n: e.n_samples,
                    k: 0,
                    plant,
                    sensors,
                    realtime,
                    start_ns: e.start_ns,
                    pending: std::collections::BTreeMap::new(),
                    misses: 0,
                };
                if realtime {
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
/// counts), and at the window's very start once two windows passed without one — so the
/// watchdog closes both valves exactly two control periods after the last command's window.
fn fallback_due(start_ns: u64, k: u64, last_k: Option<u64>, period_ns: u64) -> u64 {
    let window_start = start_ns + k * period_ns;
    let silent = last_k.map_or(k >= 2, |last| k >= last + 2);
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
pub fn sensor<S: Service>(bus: &Bus<S>, configs: &ConfigSet) -> Result<(), PipelineError> {
    let sample_hz = configs.study.timing.sample_hz;
    let episodes = bus.inbox::<EpisodeSample>(topic::EPISODE)?;
    let raw_in = bus.inbox::<RawSample>(topic::RAW)?;
    let out = bus.outbox::<MeasurementSample>(topic::MEASUREMENT, &[CONTROLLER])?;
    let doorbell = bus.doorbell(SENSOR)?;
    let config = AcquisitionConfig {
        calibration: configs.plant.sensors.calibration(),
        rate: configs.study.acquisition,
    };
    announce_ready(SENSOR);
    let mut run: Option<(u64, Acquisition)> = None;
    let mut wakes = Wakes::default();
    while !wakes.should_stop(bus, doorbell.wait(IDLE_WAIT)?) {
        if let Some(e) = newest_episode(&episodes)? {
            let acquisition = Acquisition::new(&config, sample_hz)
                .map_err(|x| episode_error(&e, x.to_string()))?;
            run = Some((e.header.episode, acquisition));
        }
        while let Some(raw) = raw_in.receive()? {
            let Some((episode, acquisition)) = run.as_mut() else {
                continue;
            };
            if raw.header.episode != *episode {
                continue;
            }
            let m = acquisition.step(&raw_from_wire(&raw));
            out.send(measurement_to_wire(
                header(raw.header.seq, *episode, sample_hz, SourceId::Sensor),
                &m,
            ))?;
        }
    }
    Ok(())
}

/// The controller of an episode.
fn episode_controller(
    e: &EpisodeSample,
    configs: &ConfigSet,
    kind_override: Option<ControllerKind>,
) -> Result<(Box<dyn Controller + Send>, Trajectory), PipelineError> {
    let kind = match e.controller {
        _ if let Some(k) = kind_override => k,
        c if c == ControllerCode::Pid as u8 => ControllerKind::Pid,
        c if c == ControllerCode::Smc as u8 => ControllerKind::Smc,
        c if c == ControllerCode::Arc as u8 => ControllerKind::Arc,
        other => return Err(episode_error(e, format!("unknown controller code {other}"))),
    };
    let trajectory = configs
        .trajectories
        .get(e.trajectory_name())
        .cloned()
        .ok_or_else(|| episode_error(e, format!("unknown trajectory `{}`", e.trajectory_name())))?;
    let gains = PidGains {
        kp: e.pid_gains[0],
        ki: e.pid_gains[1],
        kd: e.pid_gains[2],
    };
    let controller = build_controller(kind, configs, &model_from_wire(&e.model), gains)?;
    Ok((controller, trajectory))
}

/// What the controller service runs in an episode.
enum Active {
    Track(Box<dyn Controller + Send>, Trajectory),
    Excite {
        pressure_loop: Box<PressureLoop>,
        signal: Box<Multisine>,
        precharge: u64,
    },
    Relay(Box<RelayTuner>),
}

fn episode_active(
    e: &EpisodeSample,
    configs: &ConfigSet,
    kind_override: Option<ControllerKind>,
) -> Result<Option<Active>, PipelineError> {
    let ts = configs.study.timing.sample_time_s();
    Ok(match e.kind {
        k if k == EpisodeKind::Tracking as u8 => {
            let (c, t) = episode_controller(e, configs, kind_override)?;
            Some(Active::Track(c, t))
        }
        k if k == EpisodeKind::Excitation as u8 => {
            let data = match e.signal {
                1 => &configs.study.data1,
                2 => &configs.study.data2,
                other => {
                    return Err(episode_error(
                        e,
                        format!("unknown excitation signal {other}"),
                    ));
                }
            };
            let signal =
                Multisine::design(&data.signal).map_err(|x| episode_error(e, x.to_string()))?;
            let pressure_loop = PressureLoop::new(
                configs.control.pressure_loop.clone(),
                model_from_wire(&e.model),
                ts,
            )
            .map_err(|x| episode_error(e, x.to_string()))?;
            Some(Active::Excite {
                pressure_loop: Box::new(pressure_loop),
                signal: Box::new(signal),
                precharge: e.precharge_samples,
            })
        }
        k if k == EpisodeKind::Relay as u8 => Some(Active::Relay(Box::new(RelayTuner::new(
            configs.control.relay.clone(),
        )))),
        _ => None,
    })
}

/// The controller's output and the reference it used for sample `k` (the same calls as the
/// in-process `track`, `excite` and `relay_tuning` loops).
fn control_step(
    active: &mut Active,
    configs: &ConfigSet,
    k: u64,
    m: &Measurement,
) -> (ControlOutput, Reference) {
    match active {
        Active::Track(ctrl, trajectory) => {
            let reference = reference_from(&trajectory.sample(m.time_s));
            (ctrl.step(&control_input(m, reference)), reference)
        }
        Active::Excite {
            pressure_loop,
            signal,
            precharge,
        } => {
            let (pvd, rate) = if k < *precharge {
                (signal.value(0.0), 0.0)
            } else {
                let t = (k - *precharge) as f64 / configs.study.timing.sample_hz;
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
        Active::Relay(tuner) => {
            let reference = Reference {
                angle_deg: configs.control.relay.setpoint_deg,
                ..Reference::default()
            };
            (tuner.step(&control_input(m, reference)), reference)
        }
    }
}

/// `controller`: ARC, SMC or PID tracking the episode's trajectory; the inner pressure loop in
/// excitation episodes; the relay tuner in relay episodes.
pub fn controller<S: Service>(bus: &Bus<S>, configs: &ConfigSet) -> Result<(), PipelineError> {
    controller_as(bus, configs, None)
}

/// [`controller`], tracking with `kind` whatever the episode names: a controller of another
/// kind swapped in mid-run (`frsba-controller --kind pid`) takes over the running episode.
pub fn controller_as<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    kind_override: Option<ControllerKind>,
) -> Result<(), PipelineError> {
    let sample_hz = configs.study.timing.sample_hz;
    let episodes = bus.inbox::<EpisodeSample>(topic::EPISODE)?;
    let measurements = bus.inbox::<MeasurementSample>(topic::MEASUREMENT)?;
    let out = bus.outbox::<CommandSample>(topic::COMMAND, &[VALVE_DRIVER, ORCHESTRATOR])?;
    let doorbell = bus.doorbell(CONTROLLER)?;
    announce_ready(CONTROLLER);
    let mut run: Option<(u64, Active)> = None;
    let mut wakes = Wakes::default();
    while !wakes.should_stop(bus, doorbell.wait(IDLE_WAIT)?) {
        if let Some(e) = newest_episode(&episodes)? {
            run = episode_active(&e, configs, kind_override)?.map(|a| (e.header.episode, a));
        }
        while let Some(ms) = measurements.receive()? {
            let Some((episode, active)) = run.as_mut() else {
                continue;
            };
            if ms.header.episode != *episode {
                continue;
            }
            let m = measurement_from_wire(&ms);
            let (output, reference) = control_step(active, configs, ms.header.seq, &m);
            let mut h = header(ms.header.seq, *episode, sample_hz, SourceId::Controller);
            // Which controller process wrote it: a restart is a new command source.
            h.flags = std::process::id();
            out.send(command_to_wire(h, ms.header.seq, &output, &reference))?;
        }
    }
    Ok(())
}

/// `valve-driver`: duties → 60 Hz PWM coil schedules, through the driver's own safety core
/// (the same calls, in the same order, as `SimulatedRig::apply`). In real time it also wakes
/// at every period boundary: a period without a command steps the safety core with none, so
/// the watchdog closes both valves two periods after the last command even when the
/// controller is dead.
pub fn valve_driver<S: Service>(bus: &Bus<S>, configs: &ConfigSet) -> Result<(), PipelineError> {
    let timing = &configs.study.timing;
    let period_ns = (1e9 / timing.sample_hz).round() as u64;
    let episodes = bus.inbox::<EpisodeSample>(topic::EPISODE)?;
    let commands = bus.inbox::<CommandSample>(topic::COMMAND)?;
    let measurements = bus.inbox::<MeasurementSample>(topic::MEASUREMENT)?;
    let out = bus.outbox::<CoilSample>(topic::COILS, &[PLANT_SIM])?;
    let doorbell = bus.doorbell(VALVE_DRIVER)?;
    announce_ready(VALVE_DRIVER);
    struct Run {
        episode: u64,
        pwm: PwmGenerator,
        safety: ValveSafety,
        chamber_kpa: f64,
        realtime: bool,
        start_ns: u64,
        /// The next window the driver has not produced yet.
        next_k: u64,
        /// The window of the last command (None before the first).
        last_k: Option<u64>,
        source: u32,
    }
    let mut run: Option<Run> = None;
    let mut wakes = Wakes::default();
    loop {
        let rung = match &run {
            Some(r) if r.realtime => wait_until(
                &doorbell,
                fallback_due(r.start_ns, r.next_k, r.last_k, period_ns),
            )?,
            _ => doorbell.wait(IDLE_WAIT)?,
        };
        if wakes.should_stop(bus, rung || run.as_ref().is_some_and(|r| r.realtime)) {
            break;
        }
        if let Some(e) = newest_episode(&episodes)? {
            let pwm = PwmGenerator::new(timing.carrier_hz, timing.sample_hz)
                .map_err(|x| episode_error(&e, x.to_string()))?;
            run = Some(Run {
                episode: e.header.episode,
                pwm,
                safety: ValveSafety::new(configs.study.valve_safety.clone()),
                chamber_kpa: f64::NAN,
                realtime: e.clock == CLOCK_REALTIME,
                start_ns: e.start_ns,
                next_k: 0,
                last_k: None,
                source: 1,
            });
        }
        let Some(r) = run.as_mut() else {
            while commands.receive()?.is_some() {}
            continue;
        };
        while let Some(m) = measurements.receive()? {
            if m.header.episode == r.episode {
                r.chamber_kpa = m.chamber_kpa;
            }
        }
        while let Some(c) = commands.receive()? {
            if c.header.episode != r.episode || c.header.seq < r.next_k {
                continue;
            }
            let k = c.header.seq;
            let now_s = if r.realtime {
                frsba_wire::monotonic_ns().saturating_sub(r.start_ns) as f64 * 1e-9
            } else {
                k as f64 / timing.sample_hz
            };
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
            let safe = r.safety.step(now_s, Some(&command), r.chamber_kpa);
            let schedule = r.pwm.window_cut(k, safe.duty, safe.cut);
            out.send(coils_to_wire(
                header(k, r.episode, timing.sample_hz, SourceId::ValveDriver),
                &schedule,
                safe.duty,
                safe.state.code(),
            ))?;
            r.next_k = k + 1;
            r.last_k = Some(k);
        }
        // Real time: a window without a command — the safety core decides alone.
        if r.realtime {
            let now = frsba_wire::monotonic_ns();
            while now >= fallback_due(r.start_ns, r.next_k, r.last_k, period_ns) {
                let k = r.next_k;
                let now_s = now.saturating_sub(r.start_ns) as f64 * 1e-9;
                let safe = r.safety.step(now_s, None, r.chamber_kpa);
                let schedule = r.pwm.window_cut(k, safe.duty, safe.cut);
                out.send(coils_to_wire(
                    header(k, r.episode, timing.sample_hz, SourceId::ValveDriver),
                    &schedule,
                    safe.duty,
                    safe.state.code(),
                ))?;
                r.next_k = k + 1;
            }
        }
    }
    Ok(())
}
