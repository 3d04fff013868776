//! The sensor service: acquisition. Raw counts from the hardware become a calibrated
//! measurement — angle, its rate estimate, chamber and supply pressure — through the same
//! [`SensorStage`] the in-process rig runs, one answer per raw sample, in order.
//!
//! On the simulated rig the raw counts come from plant-sim (`frsba/plant/raw`, [`run`]). On a
//! bridge-board rig ([`hardware`]) the angle comes from a WT931 on a serial port and the
//! pressures with the board's STATUS frames, which the valve driver hands on
//! (`frsba/board/raw`); the sensor then publishes the complete raw sample itself.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod hardware;

use frsba_pipeline::PipelineError;
use frsba_pipeline::chain::{answer_each, episode_error, runs_something};
use frsba_pipeline::convert::{header, measurement_to_wire, raw_from_wire};
use frsba_pipeline::names::{CONTROLLER, SENSOR};
use frsba_rig::AngleBackend;
use frsba_stages::{ConfigSet, SensorStage};
use frsba_wire::fault::Injector;
use frsba_wire::{Bus, EpisodeSample, RawSample, SourceId, topic};
use iceoryx2::service::Service;

/// The sensor loop of the rig: `frsba/raw` in, `frsba/measurement` out (rung to the
/// controller), until the bus is asked to stop; on a WT931 rig, [`hardware::run`].
pub fn run<S: Service>(
    bus: &Bus<S>,
    configs: &ConfigSet,
    faults: &mut Injector,
) -> Result<(), PipelineError> {
    if let AngleBackend::Wt931 {
        port,
        baud,
        axis,
        max_age_ms,
    } = &configs.rig.angle
    {
        let wt931 = hardware::Wt931 {
            port: port.clone(),
            baud: *baud,
            axis: *axis,
            max_age_ms: *max_age_ms,
        };
        return hardware::run(bus, configs, faults, &wt931);
    }
    let sample_hz = configs.study.timing.sample_hz;
    answer_each(
        bus,
        SENSOR,
        (topic::RAW, topic::MEASUREMENT),
        &[CONTROLLER],
        faults,
        |e| stage_for(e, configs),
        |stage, episode, k, raw: &RawSample| {
            let m = stage.step(&raw_from_wire(raw));
            Ok(measurement_to_wire(
                header(k, episode, sample_hz, SourceId::Sensor),
                &m,
            ))
        },
    )
}

/// The acquisition stage of an episode (None: the episode runs nothing).
fn stage_for(e: &EpisodeSample, configs: &ConfigSet) -> Result<Option<SensorStage>, PipelineError> {
    if !runs_something(e) {
        return Ok(None);
    }
    SensorStage::new(
        &configs.sensors,
        &configs.study.acquisition,
        configs.study.timing.sample_hz,
    )
    .map(Some)
    .map_err(|x| episode_error(e, x))
}

#[cfg(test)]
mod tests {
    use core::time::Duration;

    use frsba_pipeline::convert::{measurement_from_wire, raw_from_wire, raw_to_wire};
    use frsba_pipeline::testing::{
        WAIT, episode, first_answer, poll, repository_configs, test_bus, with_loop,
    };
    use frsba_stages::{PlantStage, plant_with_seed};
    use frsba_wire::{EpisodeKind, EpisodeSample, MeasurementSample, OwnedDomain};

    use super::*;

    /// The loop answers every raw sample with the measurement the in-process stage computes,
    /// bit for bit; a repeated raw sample gets the same answer again without stepping the
    /// filters; a sample of an episode not published yet is held, not answered.
    #[test]
    fn the_loop_answers_each_raw_sample_as_the_stage_does() {
        let configs = repository_configs();
        let domain = OwnedDomain::new("sensor-loop");
        let bus = test_bus(domain.name());
        let episodes = bus
            .outbox::<EpisodeSample>(topic::EPISODE, &[SENSOR])
            .unwrap();
        let raw_out = bus.outbox::<RawSample>(topic::RAW, &[SENSOR]).unwrap();
        let measurements = bus.inbox::<MeasurementSample>(topic::MEASUREMENT).unwrap();
        let hz = configs.study.timing.sample_hz;
        let mut plant =
            PlantStage::new(&plant_with_seed(&configs.plant, 1), &configs.sensors).unwrap();
        let mut stage = SensorStage::new(&configs.sensors, &configs.study.acquisition, hz).unwrap();
        let raw = |k: u64, plant: &mut PlantStage| {
            raw_to_wire(header(k, 1, hz, SourceId::PlantSim), &plant.sample())
        };
        let ((), result) = with_loop(
            domain.name(),
            SENSOR,
            |b| run(b, &configs, &mut Injector::new(None)),
            || {
                episodes
                    .send(episode(1, EpisodeKind::Tracking, 100))
                    .unwrap();
                let first = raw(0, &mut plant);
                let m0 = first_answer(
                    &episodes,
                    || raw_out.send(first).unwrap(),
                    || measurements.receive().unwrap(),
                );
                let expected = stage.step(&raw_from_wire(&first));
                assert_eq!(measurement_from_wire(&m0), expected);
                while measurements.receive().unwrap().is_some() {}
                for k in 1..20 {
                    let r = raw(k, &mut plant);
                    raw_out.send(r).unwrap();
                    let m = poll(WAIT, || measurements.receive().unwrap()).unwrap();
                    assert_eq!((m.header.episode, m.header.seq), (1, k));
                    let expected = stage.step(&raw_from_wire(&r));
                    assert_eq!(measurement_from_wire(&m), expected, "sample {k}");
                    // The same sample again: the same answer, the filters not stepped.
                    raw_out.send(r).unwrap();
                    let again = poll(WAIT, || measurements.receive().unwrap()).unwrap();
                    assert_eq!(measurement_from_wire(&again), expected, "repeat of {k}");
                }
                // Episode 2 is not published: its sample is held, nothing is answered.
                let mut early = raw(20, &mut plant);
                early.header.episode = 2;
                raw_out.send(early).unwrap();
                std::thread::sleep(Duration::from_millis(200));
                assert!(measurements.receive().unwrap().is_none());
            },
        );
        result.unwrap();
    }
}
