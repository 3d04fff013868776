//! The valve-driver service: duties become 60 Hz PWM coil schedules through the driver's own
//! safety core, the same [`DriverStage`] the in-process rig runs (see [`run`]). Safety lives
//! here, not only in the controller: the watchdog, the pressure limits and the closed valves at
//! stop are this service's.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod bridge;

use frsba_pipeline::PipelineError;
use frsba_pipeline::chain::{
    Episodes, IDLE_WAIT, Ordered, Wakes, announce_ready, current_window, episode_error,
    episode_span, is_tracking, runs_something, wait_until,
};
use frsba_pipeline::convert::{coils_to_wire, header};
use frsba_pipeline::names::{PLANT_SIM, VALVE_DRIVER};
use frsba_stages::{ConfigSet, DriverStage};
use frsba_valve::Command;
use frsba_wire::fault::Injector;
use frsba_wire::{
    Bus, CoilSample, CommandSample, EpisodeSample, MeasurementSample, SourceId, topic,
};
use iceoryx2::service::Service;

/// The emergency stop (`frsba stop`, topic [`topic::STOP`]): once one came, every window the
/// driver cuts has both coils off, whatever the controller sends, until the driver restarts.
pub struct EmergencyStop<S: Service> {
    inbox: frsba_wire::Inbox<S, frsba_wire::StopSample>,
    stopped: bool,
}

impl<S: Service> EmergencyStop<S> {
    pub fn new(bus: &Bus<S>) -> Result<Self, PipelineError> {
        Ok(Self {
            inbox: bus.inbox(topic::STOP)?,
            stopped: false,
        })
    }

    /// Whether a stop is in force (one came now or before); the first one is logged.
    pub fn received(&mut self) -> Result<bool, PipelineError> {
        while let Some(s) = self.inbox.receive()? {
            if !self.stopped {
                tracing::warn!(
                    from_pid = s.header.source_pid,
                    "emergency stop ({}): both valves closed until the valve driver restarts",
                    s.reason()
                );
            }
            self.stopped = true;
        }
        Ok(self.stopped)
    }
}

impl<S: Service> std::fmt::Debug for EmergencyStop<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EmergencyStop")
            .field("stopped", &self.stopped)
            .finish()
    }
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

/// Lockstep: how long the driver waits for the measurement of a command's sample that the
/// command overtook. It is microseconds behind, unless the sensor was preempted mid-publish
/// (a busy machine: every lockstep process shares one CPU with whatever else runs there) —
/// a bound in milliseconds would let the numbers depend on the load; only a sensor gone
/// mid-publish is not waited for.
const MEASUREMENT_WAIT: std::time::Duration = std::time::Duration::from_millis(500);

/// `valve-driver`: duties → 60 Hz PWM coil schedules, through the driver's own safety core
/// (the [`DriverStage`] that `SimulatedRig::apply` runs). In real time it also wakes
/// at every period boundary: a period without a command steps the safety core with none, so
/// the watchdog closes both valves two periods after the last command even when the
/// controller is dead; a chamber reading older than the watchdog counts as none (a lost
/// sensor is a pressure fault: both valves closed). When it stops, it publishes a last
/// schedule with both coils off.
pub fn run<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
) -> Result<(), PipelineError> {
    if let frsba_rig::ValveBackend::Bridge {
        port,
        baud,
        watchdog_periods,
        hello_timeout_ms,
        pressure_limit_kpa,
    } = &configs.rig.valves
    {
        let rig = bridge::BridgeRig {
            port,
            baud: *baud,
            watchdog_periods: *watchdog_periods,
            hello_timeout_ms: *hello_timeout_ms,
            pressure_limit_kpa: *pressure_limit_kpa,
        };
        return bridge::run(bus, configs, faults, &rig);
    }
    let timing = &configs.study.timing;
    let period_ns = (1e9 / timing.sample_hz).round() as u64;
    let watchdog_ns = (configs.study.valve_safety.watchdog_s * 1e9).round() as u64;
    let episodes = Episodes::new(bus)?;
    let mut commands = Ordered::<S, CommandSample>::new(bus, topic::COMMAND)?;
    let mut measurements = Ordered::<S, MeasurementSample>::new(bus, topic::MEASUREMENT)?;
    let out = bus.outbox::<CoilSample>(topic::COILS, &[PLANT_SIM])?;
    let doorbell = bus.doorbell(VALVE_DRIVER)?;
    let mut stop_requests = EmergencyStop::new(bus)?;
    announce_ready();
    struct Run {
        span: tracing::Span,
        /// The safety state of the last window (a change out of Normal is logged).
        state: frsba_valve::SafetyState,
        episode: u64,
        tracking: bool,
        driver: DriverStage,
        chamber_kpa: f64,
        /// The sample of that reading (None before the first).
        chamber_k: Option<u64>,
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
        /// Commands not newer than the window already produced (repeats after a stall, a
        /// stale sequence): dropped before the safety core.
        stale: u64,
    }
    // What the driver refused of an episode's commands, logged when the episode ends (a new
    // one, or the driver stops): a warning when the safety core rejected any.
    let report_refusals = |r: &Run| {
        use frsba_valve::Reject;
        let s = r.driver.stats();
        let _e = r.span.enter();
        let (non_finite, out_of_range) = (
            s.rejected(Reject::NonFinite),
            s.rejected(Reject::DutyOutOfRange),
        );
        let (stale_sequence, too_old) = (
            s.rejected(Reject::StaleSequence),
            s.rejected(Reject::TooOld),
        );
        let others = s.rejected_total() - non_finite - out_of_range - stale_sequence - too_old;
        if s.rejected_total() > 0 {
            tracing::warn!(
                received = s.received,
                accepted = s.accepted,
                rejected = s.rejected_total(),
                non_finite,
                duty_out_of_range = out_of_range,
                stale_sequence,
                too_old,
                other = others,
                stale_dropped = r.stale,
                "commands refused by the safety core"
            );
        } else if r.stale > 0 {
            tracing::info!(
                received = s.received,
                accepted = s.accepted,
                stale_dropped = r.stale,
                "commands dropped as not newer than the window produced"
            );
        }
    };
    let start = |e: &EpisodeSample| -> Result<Option<Run>, PipelineError> {
        if !runs_something(e) {
            return Ok(None);
        }
        let driver = DriverStage::new(timing, &configs.study.valve_safety)
            .map_err(|x| episode_error(e, x))?;
        let realtime = e.is_realtime();
        // A driver that joins a running real-time episode (a restart) starts at the window the
        // clock is in, not at window 0.
        let first_k = if realtime {
            current_window(e, period_ns)
        } else {
            0
        };
        Ok(Some(Run {
            span: episode_span(e),
            state: frsba_valve::SafetyState::Watchdog,
            episode: e.header.episode,
            tracking: is_tracking(e),
            driver,
            chamber_kpa: f64::NAN,
            chamber_k: None,
            chamber_at_ns: 0,
            realtime,
            start_ns: e.start_ns,
            next_k: first_k,
            first_k,
            last_k: None,
            source: 1,
            stale: 0,
        }))
    };
    let stopped = std::cell::Cell::new(false);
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
        let w = if stopped.get() {
            r.driver.off(k)
        } else {
            r.driver.window(k, now_s, command, chamber_kpa)
        };
        if w.state != r.state {
            let _e = r.span.enter();
            match w.state {
                frsba_valve::SafetyState::Normal => {
                    tracing::debug!(k, "normal operation");
                }
                state if r.state == frsba_valve::SafetyState::Normal => {
                    tracing::warn!(k, ?state, "valves closed by the safety core");
                }
                state => tracing::debug!(k, ?state, "safety state"),
            }
            r.state = w.state;
        }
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
        if stop_requests.received()? {
            stopped.set(true);
        }
        let apply = |e: EpisodeSample,
                     run: &mut Option<Run>,
                     commands: &mut Ordered<S, CommandSample>,
                     measurements: &mut Ordered<S, MeasurementSample>|
         -> Result<(), PipelineError> {
            if let Some(r) = run.as_ref() {
                report_refusals(r);
            }
            *run = start(&e)?;
            let id = run.as_ref().map(|r| r.episode);
            commands.applied(id, None);
            measurements.applied(id, None);
            Ok(())
        };
        if let Some(e) = episodes.newest()? {
            apply(e, &mut run, &mut commands, &mut measurements)?;
        }
        while let Some(m) = measurements.next_sample()? {
            if let Some(e) = episodes.follow(run.as_ref().map(|r| r.episode), m.header.episode)? {
                apply(e, &mut run, &mut commands, &mut measurements)?;
            }
            match run.as_mut().filter(|r| r.episode == m.header.episode) {
                Some(r) => {
                    r.chamber_kpa = m.chamber_kpa;
                    r.chamber_k = Some(m.header.seq);
                    r.chamber_at_ns = frsba_wire::monotonic_ns();
                }
                None => measurements.hold(m),
            }
        }
        while let Some(c) = commands.next_sample()? {
            if let Some(e) = episodes.follow(run.as_ref().map(|r| r.episode), c.header.episode)? {
                apply(e, &mut run, &mut commands, &mut measurements)?;
                commands.push_ready(c);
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
                r.stale += 1;
                continue;
            }
            let k = c.header.seq;
            // Lockstep limits window k on measurement k, as the in-process rig does. It was
            // published before command k, but one publish reaches its subscribers one after
            // another: a controller that was awake can answer it before it is in this inbox
            // (then window 0 saw no pressure and closed, and a window near the pressure limit
            // judged the previous sample; 1 bench run in ~2500 under load differed from the
            // in-process one, tests/ident_pipeline.rs). It is a moment away: wait for it.
            if !r.realtime && r.chamber_k.is_none_or(|j| j < k) {
                let waited = std::time::Instant::now();
                'wait: while waited.elapsed() < MEASUREMENT_WAIT {
                    while let Some(m) = measurements.next_sample()? {
                        if m.header.episode != r.episode {
                            measurements.hold(m);
                            continue;
                        }
                        r.chamber_kpa = m.chamber_kpa;
                        r.chamber_k = Some(m.header.seq);
                        r.chamber_at_ns = frsba_wire::monotonic_ns();
                        if m.header.seq >= k {
                            break 'wait;
                        }
                    }
                    std::thread::yield_now();
                }
            }
            faults.at_sample(VALVE_DRIVER, r.episode, r.tracking, k);
            // Real time: a restarted controller (another `source_pid`) is a new source, whose
            // sequencing starts afresh. Lockstep keeps one source, as the in-process rig.
            if r.realtime && c.header.source_pid != 0 {
                r.source = c.header.source_pid;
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
        report_refusals(r);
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

    use core::time::Duration;

    use frsba_pipeline::convert::measurement_to_wire;
    use frsba_pipeline::testing::{
        WAIT, episode, first_answer, poll, repository_configs, test_bus, with_loop,
    };
    use frsba_wire::{CLOCK_REALTIME, EpisodeKind, OwnedDomain};

    /// The driver's neighbours on a test bus: the orchestrator's episodes, the sensor's
    /// measurements, the controller's commands, and plant-sim's coil inbox.
    struct Neighbours {
        _bus: frsba_wire::Bus<frsba_pipeline::testing::Local>,
        episodes: frsba_wire::Outbox<frsba_pipeline::testing::Local, EpisodeSample>,
        m_out: frsba_wire::Outbox<frsba_pipeline::testing::Local, MeasurementSample>,
        c_out: frsba_wire::Outbox<frsba_pipeline::testing::Local, CommandSample>,
        coils: frsba_wire::Inbox<frsba_pipeline::testing::Local, CoilSample>,
    }

    impl Neighbours {
        fn new(domain: &str) -> Self {
            let bus = test_bus(domain);
            Self {
                episodes: bus.outbox(topic::EPISODE, &[VALVE_DRIVER]).unwrap(),
                m_out: bus.outbox(topic::MEASUREMENT, &[VALVE_DRIVER]).unwrap(),
                c_out: bus.outbox(topic::COMMAND, &[VALVE_DRIVER]).unwrap(),
                coils: bus.inbox(topic::COILS).unwrap(),
                _bus: bus,
            }
        }
    }

    /// The driver's view of sample `k`: the chamber at `chamber_kpa`.
    fn measurement(k: u64, hz: f64, chamber_kpa: f64) -> MeasurementSample {
        let m = frsba_sensor::Measurement {
            time_s: k as f64 / hz,
            angle_deg: 20.0,
            rate_dps: 0.0,
            chamber_kpa,
            supply_kpa: 200.0,
        };
        measurement_to_wire(header(k, 1, hz, SourceId::Sensor), &m)
    }

    fn command(k: u64, hz: f64, duty: [f64; 2]) -> CommandSample {
        CommandSample {
            header: header(k, 1, hz, SourceId::Controller),
            measurement_seq: k,
            duty,
            mode: frsba_valve::MODE_CHARGE,
            ..CommandSample::default()
        }
    }

    /// How long valve `v` is energized in the window, s.
    fn on_time(c: &CoilSample, v: usize) -> f64 {
        let (mut on, mut t, mut total) = (c.initial_on[v] != 0, c.t_start_s, 0.0);
        for i in 0..c.n_edges[v] as usize {
            if on {
                total += c.edge_time_s[v][i] - t;
            }
            (on, t) = (c.edge_on[v][i] != 0, c.edge_time_s[v][i]);
        }
        if on {
            total += c.t_end_s - t;
        }
        total
    }

    /// Both valves closed for the whole window.
    fn closed(c: &CoilSample) -> bool {
        on_time(c, 0) == 0.0 && on_time(c, 1) == 0.0
    }

    /// In lockstep the loop turns each command into the coil schedule the in-process safety
    /// core cuts, bit for bit, with the chamber reading of the same sample; a command whose
    /// chamber is over the limit closes the charging valve; and a driver told to stop sends a
    /// last schedule with both coils off.
    #[test]
    fn the_loop_cuts_each_window_as_the_stage_does_and_closes_at_stop() {
        let configs = repository_configs();
        let timing = &configs.study.timing;
        let hz = timing.sample_hz;
        let domain = OwnedDomain::new("driver-loop");
        let Neighbours {
            _bus,
            episodes,
            m_out,
            c_out,
            coils,
        } = Neighbours::new(domain.name());
        let mut stage = DriverStage::new(timing, &configs.study.valve_safety).unwrap();
        let over = configs.study.valve_safety.pressure_limit_kpa + 5.0;
        let chamber = |k: u64| if k == 30 { over } else { 40.0 };
        let duty = |k: u64| [0.2 + 0.01 * k as f64, 0.0];
        let expected = |k: u64, stage: &mut DriverStage| {
            let c = Command {
                source_id: 1,
                seq: k,
                sample_time_s: k as f64 / hz,
                duty: duty(k),
                mode: frsba_valve::MODE_CHARGE,
            };
            let w = stage.window(k, k as f64 / hz, Some(&c), chamber(k));
            coils_to_wire(
                header(k, 1, hz, SourceId::ValveDriver),
                &w.schedule,
                w.duty,
                w.state.code(),
            )
        };
        let same = |got: &CoilSample, want: &CoilSample| {
            assert_eq!(got.header.seq, want.header.seq);
            assert_eq!(got.t_start_s.to_bits(), want.t_start_s.to_bits());
            assert_eq!(got.edge_time_s, want.edge_time_s);
            assert_eq!(got.edge_on, want.edge_on);
            assert_eq!(got.initial_on, want.initial_on);
            assert_eq!(got.n_edges, want.n_edges);
            assert_eq!(got.applied_duty, want.applied_duty);
            assert_eq!(got.safety_state, want.safety_state);
        };
        let ((), result) = with_loop(
            domain.name(),
            VALVE_DRIVER,
            |b| run(b, &configs, &mut Injector::new(None)),
            || {
                episodes
                    .send(episode(1, EpisodeKind::Tracking, 1000))
                    .unwrap();
                let first = first_answer(
                    &episodes,
                    || {
                        m_out.send(measurement(0, hz, chamber(0))).unwrap();
                        c_out.send(command(0, hz, duty(0))).unwrap();
                    },
                    || coils.receive().unwrap(),
                );
                same(&first, &expected(0, &mut stage));
                while coils.receive().unwrap().is_some() {}
                for k in 1..40 {
                    m_out.send(measurement(k, hz, chamber(k))).unwrap();
                    c_out.send(command(k, hz, duty(k))).unwrap();
                    let got = poll(WAIT, || coils.receive().unwrap()).unwrap();
                    let want = expected(k, &mut stage);
                    same(&got, &want);
                    if k == 30 {
                        assert_eq!(got.applied_duty[0], 0.0, "over-pressure charges");
                    }
                    // A repeated command produces nothing: the window is out already.
                    c_out.send(command(k, hz, duty(k))).unwrap();
                }
                std::thread::sleep(Duration::from_millis(100));
                assert!(coils.receive().unwrap().is_none(), "a repeat was answered");
            },
        );
        result.unwrap();
        let last = poll(WAIT, || coils.receive().unwrap()).expect("no closing schedule");
        assert_eq!(last.header.seq, 40);
        assert!(closed(&last), "{last:?}");
        assert_eq!(last.applied_duty, [0.0; 2]);
    }

    /// In real time, with the controller gone after its first command and the sensor alive, the
    /// driver closes both valves by itself two periods after that command's window (the
    /// watchdog lives here, not in the controller).
    #[test]
    fn in_real_time_the_watchdog_closes_both_valves_without_a_controller() {
        let configs = repository_configs();
        let hz = configs.study.timing.sample_hz;
        let domain = OwnedDomain::new("driver-watchdog");
        let Neighbours {
            _bus,
            episodes,
            m_out,
            c_out,
            coils,
        } = Neighbours::new(domain.name());
        let (windows, result) = with_loop(
            domain.name(),
            VALVE_DRIVER,
            |b| run(b, &configs, &mut Injector::new(None)),
            || {
                // Window 0 starts 300 ms from now, once the loop has surely subscribed.
                let mut e = episode(1, EpisodeKind::Tracking, 1000);
                e.clock = CLOCK_REALTIME;
                e.start_ns = frsba_wire::monotonic_ns() + 300_000_000;
                episodes.send(e).unwrap();
                poll(WAIT, || {
                    episodes.update_connections().unwrap();
                    m_out.update_connections().unwrap();
                    c_out.update_connections().unwrap();
                    (frsba_wire::monotonic_ns() > e.start_ns - 50_000_000).then_some(())
                });
                m_out.send(measurement(0, hz, 40.0)).unwrap();
                c_out.send(command(0, hz, [1.0, 0.0])).unwrap();
                // Collect windows 0..6 as the driver cuts them on its own clock; the sensor
                // stays alive (a stale chamber reading would close the valves as a fault).
                let mut windows = Vec::new();
                poll(WAIT, || {
                    m_out.send(measurement(0, hz, 40.0)).unwrap();
                    while let Some(c) = coils.receive().unwrap() {
                        windows.push(c);
                    }
                    (windows.last().is_some_and(|c| c.header.seq >= 6)).then_some(())
                })
                .expect("the driver stopped cutting windows");
                windows
            },
        );
        result.unwrap();
        assert_eq!(windows[0].header.seq, 0);
        for c in &windows {
            match c.header.seq {
                0 => assert!(c.applied_duty[0] > 0.0, "window 0 charges: {c:?}"),
                // Window 1 still holds the last command; from window 2 on: closed.
                k if k >= 2 => {
                    assert!(closed(c), "window {k} open: {c:?}");
                    assert_eq!(c.safety_state, 1, "window {k}: not the watchdog");
                }
                _ => {}
            }
        }
    }
}
