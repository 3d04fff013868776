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
use frsba_sensor::{Measurement, RawReadings};
use frsba_stages::{ConfigSet, SensorStage};
use frsba_wire::fault::Injector;
use frsba_wire::{Bus, RawSample, SourceId, topic};
use frsba_wt931::source::{ArrivalClock, Reading, Stale, Wt931Source};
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

impl Episode {
    fn new(stage: SensorStage) -> Self {
        Self {
            stage,
            last_counts: None,
            last_seq: 0,
            stale: 0,
        }
    }

    /// One sample: the board's readings `raw` completed with the WT931's angle (`fresh`: its
    /// newest reading, or why none is fresh), and the measurement. A stale angle gives NaN
    /// angle and rate, while the raw sample carries the last fresh counts on and the rate
    /// filter steps on them, so the samples after the device comes back are not poisoned.
    /// Returns the episode's first stale reason once, for the warning.
    fn answer(
        &mut self,
        mut raw: RawReadings,
        fresh: Result<Reading, Stale>,
    ) -> (RawReadings, Measurement, Option<Stale>) {
        let mut first_stale = None;
        let stale = match fresh {
            Ok(reading) => {
                self.last_counts = Some(reading.counts);
                self.last_seq = reading.seq;
                false
            }
            Err(why) => {
                if self.stale == 0 {
                    first_stale = Some(why);
                }
                self.stale += 1;
                true
            }
        };
        raw.angle_counts = self.last_counts.unwrap_or(0);
        let mut m = self.stage.step(&raw);
        if stale || self.last_counts.is_none() {
            m.angle_deg = f64::NAN;
            m.rate_dps = f64::NAN;
        }
        (raw, m, first_stale)
    }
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
        |e| Ok(super::stage_for(e, configs)?.map(Episode::new)),
        |ep, episode, k, board: &RawSample| {
            wait_for_a_new_reading(&wt931, ep.last_seq);
            let fresh = wt931.latest_fresh(frsba_wire::monotonic_ns(), max_age_ns);
            let (raw, m, first_stale) = ep.answer(raw_from_wire(board), fresh);
            if let Some(why) = first_stale {
                warn_stale(&port, k, &why);
            }
            let h = header(k, episode, sample_hz, SourceId::Sensor);
            raw_out.send(raw_to_wire(h, &raw))?;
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

#[cfg(test)]
mod tests {
    use frsba_pipeline::testing::repository_configs;

    use super::*;

    fn stage() -> SensorStage {
        let c = repository_configs();
        SensorStage::new(&c.sensors, &c.study.acquisition, c.study.timing.sample_hz).unwrap()
    }

    fn board(k: u64) -> RawReadings {
        RawReadings {
            time_s: k as f64 / 200.0,
            angle_counts: 0,
            chamber_pressure_counts: 1200 + k as u16,
            supply_pressure_counts: 3000,
        }
    }

    fn reading(counts: i16, seq: u64) -> Result<Reading, Stale> {
        Ok(Reading {
            counts,
            arrival_ns: seq * 5_000_000,
            seq,
        })
    }

    /// Fresh angles are the stage's measurements of the completed raw samples, bit for bit; a
    /// stale stretch has no angle and no rate (NaN: the valve driver refuses the controller's
    /// output and closes the valves), is warned about once, and carries the last fresh counts
    /// on, so that after the device comes back the measurements are those of a stage that saw
    /// the held counts — the rate filter not poisoned by a jump from 0.
    #[test]
    fn a_stale_angle_has_no_angle_and_the_filter_goes_on_from_the_last_fresh_one() {
        let mut ep = Episode::new(stage());
        let mut twin = stage();
        let counts = |k: u64| 2000 + 40 * k as i16;
        let too_old = Stale::TooOld {
            age_ns: 30_000_000,
            max_age_ns: 20_000_000,
        };
        let mut warned = 0;
        for k in 0..60u64 {
            let device_down = (20..30).contains(&k);
            let fresh = if device_down {
                Err(too_old)
            } else {
                reading(counts(k), k + 1)
            };
            let (raw, m, first_stale) = ep.answer(board(k), fresh);
            warned += usize::from(first_stale.is_some());
            let held = if device_down { counts(19) } else { counts(k) };
            assert_eq!(raw.angle_counts, held, "sample {k}");
            let expected = twin.step(&RawReadings {
                angle_counts: held,
                ..board(k)
            });
            assert_eq!(m.chamber_kpa, expected.chamber_kpa, "sample {k}");
            if device_down {
                assert!(
                    m.angle_deg.is_nan() && m.rate_dps.is_nan(),
                    "sample {k}: {m:?}"
                );
                assert_eq!(first_stale.is_some(), k == 20, "sample {k}");
            } else {
                assert_eq!(m, expected, "sample {k}");
            }
        }
        assert_eq!((warned, ep.stale), (1, 10));
        assert_eq!(ep.last_seq, 60);
    }

    /// Before the first angle frame there is no angle: NaN, counts 0 on the raw sample, and
    /// the first fresh reading gives the measurement at once.
    #[test]
    fn no_angle_before_the_first_frame() {
        let mut ep = Episode::new(stage());
        let (raw, m, first) = ep.answer(board(0), Err(Stale::NoReading));
        assert_eq!(raw.angle_counts, 0);
        assert!(m.angle_deg.is_nan() && m.rate_dps.is_nan());
        assert_eq!(first, Some(Stale::NoReading));
        let (raw, m, first) = ep.answer(board(1), reading(1820, 1));
        assert_eq!((raw.angle_counts, first), (1820, None));
        assert!(m.angle_deg.is_finite() && m.rate_dps.is_finite(), "{m:?}");
        assert!(
            (m.angle_deg - 1820.0 / 32768.0 * 180.0).abs() < 5.0,
            "{m:?}"
        );
    }
}
