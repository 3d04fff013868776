//! Acquisition on a bridge-board rig: the angle from a WT931 on a serial port, the pressures
//! from the board.
//!
//! The board's clock is the chain's time master there: the valve driver receives the board's
//! STATUS of each tick and hands its ADC counts on as sample k (`frsba/board/raw`, a
//! `RawSample` whose angle is 0). This loop answers each one: it takes the newest WT931 angle
//! (read on its own thread, stamped at arrival), publishes the complete raw sample
//! (`frsba/plant/raw`, what the recorder keeps) and the measurement. An angle older than the
//! rig's `max_age_ms` is stale: the measurement's angle and rate are NaN — the controller's
//! output is then refused by the valve driver's safety core, which closes both valves — while
//! the rate filter goes on from the last good reading, so it is not poisoned for the samples
//! after the device comes back.

use frsba_pipeline::PipelineError;
use frsba_pipeline::chain::answer_each;
use frsba_pipeline::convert::{header, measurement_to_wire, raw_from_wire, raw_to_wire};
use frsba_pipeline::names::{CONTROLLER, SENSOR};
use frsba_stages::{ConfigSet, SensorStage};
use frsba_wire::fault::Injector;
use frsba_wire::{Bus, RawSample, SourceId, topic};
use frsba_wt931::source::{ArrivalClock, Stale, Wt931Source};
use iceoryx2::service::Service;

/// The stage of an episode and what it saw of the WT931.
struct Episode {
    stage: SensorStage,
    /// The last fresh angle counts.
    last_counts: Option<i16>,
    /// The WT931's number of the reading used last.
    last_seq: u64,
    /// Samples whose angle was stale.
    stale: u64,
}

/// The WT931 rig's sensor loop (`frsba/board/raw` in; `frsba/plant/raw` and
/// `frsba/sensor/measurement` out), until the bus is asked to stop.
pub fn run<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
    wt931: &Wt931,
) -> Result<(), PipelineError> {
    let Wt931 {
        port,
        baud,
        axis,
        max_age_ms,
    } = wt931;
    let port = port.to_string_lossy().into_owned();
    let wt931 = Wt931Source::open(
        &port,
        *baud,
        *axis,
        ArrivalClock::new(frsba_wire::monotonic_ns),
    )
    .map_err(|e| PipelineError::device(format!("WT931 on {port}"), e))?;
    tracing::info!(port, baud, ?axis, "WT931 open");
    let max_age_ns = (max_age_ms * 1e6).round() as u64;
    let sample_hz = configs.study.timing.sample_hz;
    let raw_out = bus.outbox::<RawSample>(topic::RAW, &[])?;
    let result = answer_each(
        bus,
        SENSOR,
        (topic::BOARD_RAW, topic::MEASUREMENT),
        &[CONTROLLER],
        faults,
        |e| {
            Ok(super::stage_for(e, configs)?.map(|stage| Episode {
                stage,
                last_counts: None,
                last_seq: 0,
                stale: 0,
            }))
        },
        |ep, episode, k, board: &RawSample| {
            let mut raw = raw_from_wire(board);
            wait_for_a_new_reading(&wt931, ep.last_seq);
            let fresh = wt931.latest_fresh(frsba_wire::monotonic_ns(), max_age_ns);
            let stale = match fresh {
                Ok(reading) => {
                    ep.last_counts = Some(reading.counts);
                    ep.last_seq = reading.seq;
                    false
                }
                Err(why) => {
                    if ep.stale == 0 {
                        warn_stale(&port, k, &why);
                    }
                    ep.stale += 1;
                    true
                }
            };
            raw.angle_counts = ep.last_counts.unwrap_or(0);
            let h = header(k, episode, sample_hz, SourceId::Sensor);
            raw_out.send(raw_to_wire(h, &raw))?;
            let mut m = ep.stage.step(&raw);
            if stale || ep.last_counts.is_none() {
                m.angle_deg = f64::NAN;
                m.rate_dps = f64::NAN;
            }
            Ok(measurement_to_wire(h, &m))
        },
    );
    let c = wt931.counters();
    tracing::info!(
        port,
        frames = c.frames,
        angle_frames = c.angle_frames,
        bad_frames = c.bad_frames,
        skipped_bytes = c.skipped_bytes,
        read_errors = c.read_errors,
        "WT931 closed"
    );
    result
}

/// How long a sample waits for a WT931 reading newer than the one the previous sample used.
/// The WT931 and the board run on their own clocks; at equal rates a new reading is due about
/// when the board's sample is, and which of the two threads runs first is the scheduler's
/// choice: without the wait, 7.5 % of the HIL rig's samples took the previous reading (489 of
/// 6000 angles repeated, 37 on the simulated rig), and ARC's L2[e] rose by a fifth.
const NEW_READING_WAIT: std::time::Duration = std::time::Duration::from_millis(1);

fn wait_for_a_new_reading(wt931: &Wt931Source, last_seq: u64) {
    let until = std::time::Instant::now() + NEW_READING_WAIT;
    while wt931.latest().is_some_and(|r| r.seq == last_seq) && std::time::Instant::now() < until {
        std::thread::sleep(std::time::Duration::from_micros(50));
    }
}

fn warn_stale(port: &str, k: u64, why: &Stale) {
    tracing::warn!(
        port,
        k,
        "WT931 angle stale ({why}): the measurement has no angle, the valve driver closes the valves"
    );
}

/// The rig's WT931: its port, line speed, axis and the age of a stale reading.
#[derive(Debug, Clone)]
pub struct Wt931 {
    pub port: std::path::PathBuf,
    pub baud: u32,
    pub axis: frsba_rig::Axis,
    pub max_age_ms: f64,
}
