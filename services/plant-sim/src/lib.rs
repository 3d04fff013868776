//! The plant-sim service: the simulated hardware — truth model, valves with their delays,
//! sensor models — standing in for the rig, through the same [`PlantStage`] the in-process rig
//! runs. It is the chain's time master (see [`run`]).
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod emulator;

use std::time::Instant;

use frsba_pipeline::PipelineError;
use frsba_pipeline::chain::{
    Episodes, IDLE_WAIT, STALL_REPUBLISH, Wakes, announce_ready, episode_error, episode_span,
    is_tracking, runs_something, sleep_until,
};
use frsba_pipeline::convert::{coils_from_wire, header, raw_to_wire, truth_to_wire};
use frsba_pipeline::names::{PLANT_SIM, SENSOR};
use frsba_plant::{BoardWindow, SimulatedBoard};
use frsba_stages::{ConfigSet, PlantStage, plant_with_seed};
use frsba_wire::fault::Injector;
use frsba_wire::{Bus, CoilSample, EpisodeSample, RawSample, SourceId, TruthSample, topic};
use iceoryx2::service::Service;

/// `plant-sim`: the simulated hardware. Time master of the chain: in lockstep it advances when
/// the coils of the current window arrive; in real time at every 5 ms tick of CLOCK_MONOTONIC,
/// with whatever coil schedule arrived for the window (none: a deadline miss; the coils keep
/// their state until the simulated board's watchdog switches them off, [`SimulatedBoard`]).
pub fn run<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
) -> Result<(), PipelineError> {
    // A hardware-in-the-loop rig: the simulated actuator is presented as its devices on
    // pseudo-terminals, and plant-sim is no time master of the chain.
    if configs.rig.emulator.is_some() {
        return emulator::run(bus, configs, faults)
            .map_err(|e| PipelineError::device(e.device(), e));
    }
    let sample_hz = configs.study.timing.sample_hz;
    let period_ns = (1e9 / sample_hz).round() as u64;
    let episodes = Episodes::new(bus)?;
    let coils = bus.inbox::<CoilSample>(topic::COILS)?;
    let raw_out = bus.outbox::<RawSample>(topic::RAW, &[SENSOR])?;
    let truth_out = bus.outbox::<TruthSample>(topic::TRUTH, &[])?;
    let doorbell = bus.doorbell(PLANT_SIM)?;
    announce_ready();
    struct Run {
        span: tracing::Span,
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
        /// Real time: the valves' board — a missing window keeps the coils as they were until
        /// its watchdog switches them off.
        board: SimulatedBoard,
        /// Windows the board's watchdog switched off.
        watchdog: u32,
        /// Lockstep: sample k as published, and when: published again while the chain stalls.
        last: Option<(TruthSample, RawSample)>,
        published_at: Instant,
    }
    let start = |e: &EpisodeSample| -> Result<Run, PipelineError> {
        let plant = PlantStage::new(&plant_with_seed(&configs.plant, e.seed), &configs.sensors)
            .map_err(|x| episode_error(e, x))?;
        Ok(Run {
            span: episode_span(e),
            episode: e.header.episode,
            tracking: is_tracking(e),
            n: e.n_samples,
            k: 0,
            plant,
            realtime: e.is_realtime(),
            start_ns: e.start_ns,
            pending: std::collections::BTreeMap::new(),
            misses: 0,
            board: SimulatedBoard::new(configs.plant.valves.board_watchdog_periods),
            watchdog: 0,
            last: None,
            published_at: Instant::now(),
        })
    };
    let mut publish = |r: &mut Run| -> Result<(), PipelineError> {
        faults.at_sample(PLANT_SIM, r.episode, r.tracking, r.k);
        let truth = *r.plant.truth();
        let raw = r.plant.sample();
        let h = header(r.k, r.episode, sample_hz, SourceId::PlantSim);
        let mut t = truth_to_wire(h, &truth);
        t.deadline_misses = r.misses;
        let w = raw_to_wire(h, &raw);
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
            let came = r.pending.remove(&r.k).map(|c| coils_from_wire(&c));
            let (schedule, what) =
                r.board
                    .window(r.k as f64 / sample_hz, (r.k + 1) as f64 / sample_hz, came);
            match what {
                BoardWindow::Scheduled => {}
                BoardWindow::Held => r.misses += 1,
                BoardWindow::Watchdog => {
                    r.misses += 1;
                    r.watchdog += 1;
                }
            }
            let k = r.k;
            r.pending.retain(|&w, _| w > k);
            r.plant.advance(&schedule);
            r.k += 1;
            advanced = true;
            if r.k >= r.n {
                if r.misses > 0 {
                    let _e = r.span.enter();
                    tracing::warn!(
                        misses = r.misses,
                        watchdog = r.watchdog,
                        "real-time episode ended: {} of {} windows had no coil schedule in time; \
                         the board's watchdog switched the coils off in {} of them",
                        r.misses,
                        r.n,
                        r.watchdog
                    );
                }
                run = None;
            }
        }
        if advanced && let Some(r) = run.as_mut() {
            publish(r)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use frsba_pipeline::convert::coils_to_wire;
    use frsba_pipeline::testing::{
        WAIT, episode, first_answer, poll, repository_configs, test_bus, with_loop,
    };
    use frsba_valve::CoilSchedule;
    use frsba_wire::{EpisodeKind, OwnedDomain};

    use super::*;

    /// In lockstep the loop publishes sample k, waits for window k's coil schedule, integrates
    /// it and publishes k+1 — the same readings the in-process plant stage gives, bit for bit;
    /// a stalled chain gets its current sample again ([`STALL_REPUBLISH`]); after the
    /// episode's last sample it publishes nothing more.
    #[test]
    fn the_loop_advances_on_each_schedule_as_the_stage_does() {
        let configs = repository_configs();
        let hz = configs.study.timing.sample_hz;
        let domain = OwnedDomain::new("plant-loop");
        let bus = test_bus(domain.name());
        let episodes = bus
            .outbox::<EpisodeSample>(topic::EPISODE, &[PLANT_SIM])
            .unwrap();
        let coils = bus
            .outbox::<CoilSample>(topic::COILS, &[PLANT_SIM])
            .unwrap();
        let raw = bus.inbox::<RawSample>(topic::RAW).unwrap();
        let truth = bus.inbox::<TruthSample>(topic::TRUTH).unwrap();
        let mut plant =
            PlantStage::new(&plant_with_seed(&configs.plant, 1), &configs.sensors).unwrap();
        let n = 30;
        let window = |k: u64| {
            let (t0, t1) = (k as f64 / hz, (k + 1) as f64 / hz);
            // Charge for the first 20 windows, then exhaust.
            CoilSchedule::constant(t0, t1, [k < 20, k >= 20])
        };
        let ((), result) = with_loop(
            domain.name(),
            PLANT_SIM,
            |b| run(b, &configs, &mut Injector::new(None)),
            || {
                episodes.send(episode(1, EpisodeKind::Tracking, n)).unwrap();
                let first = first_answer(&episodes, || {}, || raw.receive().unwrap());
                assert_eq!(first.header.seq, 0);
                std::thread::sleep(core::time::Duration::from_millis(50));
                while raw.receive().unwrap().is_some() {}
                let mut k = 0;
                let mut got = first;
                loop {
                    let expected = raw_to_wire(got.header, &plant.sample());
                    assert_eq!(got, expected, "sample {k}");
                    // Truth k goes out just before raw k; repeats of it may wait before it.
                    let t = std::iter::from_fn(|| truth.receive().unwrap())
                        .last()
                        .unwrap();
                    assert_eq!(t.header.seq, k);
                    assert_eq!(
                        t.pressure_kpa.to_bits(),
                        plant.truth().pressure_kpa.to_bits()
                    );
                    if k + 1 == n {
                        break;
                    }
                    let w = window(k);
                    plant.advance(&w);
                    let h = header(k, 1, hz, SourceId::ValveDriver);
                    coils.send(coils_to_wire(h, &w, [0.0; 2], 0)).unwrap();
                    k += 1;
                    got = poll(WAIT, || raw.receive().unwrap()).unwrap();
                    assert_eq!(got.header.seq, k);
                }
                // Stalled: the same sample comes again after STALL_REPUBLISH.
                let mut again = poll(WAIT, || raw.receive().unwrap()).unwrap();
                assert_eq!(again.header.pub_seq, got.header.pub_seq + 1);
                again.header.pub_seq = got.header.pub_seq;
                assert_eq!(again, got, "a repeat is the same sample");
                // The last window's schedule ends the episode: nothing more comes.
                let w = window(k);
                let h = header(k, 1, hz, SourceId::ValveDriver);
                coils.send(coils_to_wire(h, &w, [0.0; 2], 0)).unwrap();
                std::thread::sleep(STALL_REPUBLISH + core::time::Duration::from_millis(200));
                assert!(raw.receive().unwrap().is_none());
            },
        );
        result.unwrap();
    }

    /// Real time, the valve driver gone after window 29 with the charging coil on: the
    /// simulated board keeps the coil on for `board_watchdog_periods − 1` windows and then
    /// switches it off, so the valve (closing delay 1.5 ms) is open at every sample up to
    /// `29 + periods` and closed from one sample later — whatever the machine's timing, since
    /// every schedule is there before its tick and a stall only drops published samples.
    #[test]
    fn a_missing_schedule_holds_the_coils_until_the_board_watchdog() {
        for periods in [2u32, 5] {
            let mut configs = repository_configs();
            configs.plant.valves.board_watchdog_periods = periods;
            let hz = configs.study.timing.sample_hz;
            let domain = OwnedDomain::new("plant-board");
            let bus = test_bus(domain.name());
            let episodes = bus
                .outbox::<EpisodeSample>(topic::EPISODE, &[PLANT_SIM])
                .unwrap();
            let coils = bus
                .outbox::<CoilSample>(topic::COILS, &[PLANT_SIM])
                .unwrap();
            let truth = bus.inbox::<TruthSample>(topic::TRUTH).unwrap();
            let n = 60;
            let last = 29;
            let ((), result) = with_loop(
                domain.name(),
                PLANT_SIM,
                |b| run(b, &configs, &mut Injector::new(None)),
                || {
                    // Idle (lockstep) first, until the loop is subscribed and answers.
                    episodes.send(episode(1, EpisodeKind::Tracking, 2)).unwrap();
                    first_answer(&episodes, || {}, || truth.receive().unwrap());
                    let mut e = episode(2, EpisodeKind::Tracking, n);
                    e.clock = frsba_wire::CLOCK_REALTIME;
                    e.start_ns = frsba_wire::monotonic_ns() + 200_000_000;
                    episodes.send(e).unwrap();
                    for k in 0..=last {
                        let (t0, t1) = (k as f64 / hz, (k + 1) as f64 / hz);
                        let w = CoilSchedule::constant(t0, t1, [true, false]);
                        let h = header(k, 2, hz, SourceId::ValveDriver);
                        coils.send(coils_to_wire(h, &w, [1.0, 0.0], 0)).unwrap();
                    }
                    let mut open = std::collections::BTreeMap::new();
                    let deadline = Instant::now() + WAIT;
                    while open.keys().next_back() != Some(&(n - 1)) && Instant::now() < deadline {
                        while let Some(t) = truth.receive().unwrap() {
                            if t.header.episode == 2 {
                                open.insert(t.header.seq, t.valve_open[0] != 0);
                            }
                        }
                        std::thread::sleep(core::time::Duration::from_millis(2));
                    }
                    let held = last + u64::from(periods);
                    for (&k, &is_open) in &open {
                        let want = (1..=held).contains(&k);
                        assert_eq!(is_open, want, "periods {periods}: sample {k}");
                    }
                    assert!(
                        open.contains_key(&(held + 1)) || open.contains_key(&(held + 2)),
                        "periods {periods}: no sample after the watchdog: {open:?}"
                    );
                },
            );
            result.unwrap();
        }
    }
}
