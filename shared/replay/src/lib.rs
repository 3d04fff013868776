//! The runs of a recording, rebuilt from its samples with the same functions the live
//! orchestrator uses (`frsba_orchestrator::orchestrator::{tracking_sample, excitation_row}`), so
//! a report from the recording equals the live run's numbers exactly; and the configuration a
//! recording was made with, from its attachments.
#![cfg_attr(test, allow(clippy::unwrap_used))]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use frsba_control::{BenchRunConfig, ControllerModel};
use frsba_pipeline::convert::{bench_from_wire, measurement_from_wire};
use frsba_record::reader::{Recording, Topics};
use frsba_record::replay::{CONFIG_FILES, episodes, samples_of};
use frsba_signal::{IndexAccumulator, Multisine, Trajectory};
use frsba_stages::{ConfigSet, ControllerKind};
use frsba_study::StudyError;
use frsba_study::closed_loop::{LogRow, TrackingRun};
use frsba_study::config::ExcitationConfig;
use frsba_study::identification::{BenchFollower, BenchRecord, Excitation};
use frsba_study::placement::{Placement, PlacementSource};
use frsba_study::reach::{Staircase, StaticMap};
use frsba_study::runner::Runner;
use frsba_study::tuning::RelayTuning;
use frsba_wire::{ControllerCode, EpisodeKind, EpisodeSample, MeasurementSample};

/// Why a run could not be rebuilt from a recording, or its configuration not recovered.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("episode {episode}: trajectory `{name}` is not in the configuration")]
    UnknownTrajectory { episode: u64, name: String },
    #[error("episode {episode}: unknown controller code {code}")]
    UnknownController { episode: u64, code: u8 },
    #[error("episode {episode}: no complete sample in the recording")]
    NoCompleteSample { episode: u64 },
    #[error("a recording holds study.toml's data1 or data2 only")]
    ExcitationNotInStudy,
    #[error("{}: no complete Data {record} excitation record", path.display())]
    NoExcitation { path: PathBuf, record: u8 },
    #[error("a recorded identification does not rerun the relay experiment")]
    NoRelay,
    #[error(
        "{}: no complete bench run of valve {valve} from {start_kpa} kPa at duty {duty} \
         (seed {seed}) recorded; a recording made with --model, or before the bench ran as \
         episodes, has none",
        path.display()
    )]
    NoBenchRun {
        path: PathBuf,
        valve: usize,
        start_kpa: f64,
        duty: f64,
        seed: u64,
    },
    #[error(
        "a recording holds no reachability staircase (it runs in process); the excitation's \
         placement travels in the recorded episodes"
    )]
    NoStaticMap,
    #[error("a recording cannot run a new tracking experiment")]
    NoTracking,
    #[error(
        "{}: the recording has no attached {} (pass --config DIR)",
        path.display(),
        missing.join(", ")
    )]
    MissingAttachments {
        path: PathBuf,
        missing: Vec<&'static str>,
    },
    /// The attached files could not be unpacked into a scratch directory.
    #[error("{}: cannot unpack the attached configuration", path.display())]
    Unpack {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the configuration attached to {}", recording.display())]
    AttachedConfig {
        recording: PathBuf,
        #[source]
        source: frsba_config::ConfigError,
    },
    /// The configuration given instead of the attached one.
    #[error(transparent)]
    Config(#[from] frsba_config::ConfigError),
}

/// A recorded run fails the study's `Runner` with the replay's error.
impl From<ReplayError> for StudyError {
    fn from(e: ReplayError) -> Self {
        Self::Recording(Box::new(e))
    }
}

/// The controller an episode names.
pub fn controller_kind(e: &EpisodeSample) -> Option<ControllerKind> {
    match e.controller_code().ok()? {
        ControllerCode::Pid => Some(ControllerKind::Pid),
        ControllerCode::Smc => Some(ControllerKind::Smc),
        ControllerCode::Arc => Some(ControllerKind::Arc),
    }
}

/// A tracking episode rebuilt.
#[derive(Debug, Clone)]
pub struct ReplayedRun {
    pub episode: EpisodeSample,
    pub kind: ControllerKind,
    pub run: TrackingRun,
    /// Samples the episode was to run.
    pub expected: u64,
    /// Samples k < expected the recording has no complete (measurement, command) for.
    pub missing: u64,
}

/// Rebuild tracking episode `e`: every sample k < n with a measurement and a command, in order
/// — the rows and indexes the live run computed; the truth columns where the recording has
/// truth (a simulated rig), empty where not (real hardware).
pub fn tracking_run(
    topics: &Topics,
    e: &EpisodeSample,
    configs: &ConfigSet,
) -> Result<ReplayedRun, ReplayError> {
    let name = e.trajectory_name();
    let trajectory: &Trajectory =
        configs
            .trajectories
            .get(name)
            .ok_or_else(|| ReplayError::UnknownTrajectory {
                episode: e.header.episode,
                name: name.to_string(),
            })?;
    let kind = controller_kind(e).ok_or(ReplayError::UnknownController {
        episode: e.header.episode,
        code: e.controller,
    })?;
    let s = samples_of(topics, e.header.episode);
    let mut indexes = IndexAccumulator::new(configs.study.comparison.skip_s);
    // The samples the file holds, not the count its episode claims: a damaged episode record
    // may claim 2^63 of them.
    // Truth only fills the log's truth columns: a recording of real hardware has none.
    let mut log = Vec::with_capacity(s.measurements.len());
    for (&k, m) in s.measurements.range(..e.n_samples) {
        let Some(c) = s.commands.get(&k) else {
            continue;
        };
        let t = s.truth.get(&k);
        let (sample, row) = frsba_orchestrator::orchestrator::tracking_sample(trajectory, t, m, c);
        indexes.push(&sample);
        log.push(row);
    }
    let missing = e.n_samples.saturating_sub(log.len() as u64);
    if log.is_empty() {
        return Err(ReplayError::NoCompleteSample {
            episode: e.header.episode,
        });
    }
    Ok(ReplayedRun {
        episode: *e,
        kind,
        run: TrackingRun {
            controller: kind.label().to_string(),
            trajectory: name.to_string(),
            simulated_s: e.n_samples as f64 / configs.study.timing.sample_hz,
            indexes: indexes.finish(),
            log,
        },
        expected: e.n_samples,
        missing,
    })
}

/// The record of excitation episode `e` (precharge dropped, time from the record's start).
/// None when a sample of it is missing: an identification needs the whole record.
pub fn excitation_log(topics: &Topics, e: &EpisodeSample, sample_hz: f64) -> Option<Vec<LogRow>> {
    let s = samples_of(topics, e.header.episode);
    // Every sample must be there; a damaged episode record may claim more than the file holds.
    if (s.measurements.len() as u64) < e.n_samples {
        return None;
    }
    let mut log = Vec::with_capacity(s.measurements.len());
    for k in 0..e.n_samples {
        let (m, c) = (s.measurements.get(&k)?, s.commands.get(&k)?);
        log.extend(frsba_orchestrator::orchestrator::excitation_row(
            k,
            e.precharge_samples,
            sample_hz,
            s.truth.get(&k),
            m,
            c,
        ));
    }
    Some(log)
}

/// Where the recorded Data 1 and Data 2 lay in pressure: the range each one's last excitation
/// episode carries (source [`PlacementSource::Recorded`]); study.toml's for a record whose
/// episode names none (an episode of `[0, 0]`, or none recorded), and
/// [`PlacementSource::Fixed`] when neither names one.
pub fn recorded_placement(topics: &Topics, configs: &ConfigSet) -> Placement {
    let mut placement = Placement::fixed(configs);
    let all = episodes(topics);
    for (record, range) in [(1, &mut placement.data1_kpa), (2, &mut placement.data2_kpa)] {
        let recorded = all
            .iter()
            .rev()
            .find(|e| e.is(EpisodeKind::Excitation) && e.signal == record)
            .map(|e| e.signal_range_kpa)
            .filter(|r| *r != [0.0; 2]);
        if let Some(r) = recorded {
            *range = r;
            placement.source = PlacementSource::Recorded;
        }
    }
    placement
}

/// A [`Runner`] that answers the identification's excitations from a recording: with it,
/// `identify_plant_with` repeats the live identification on the recorded records.
#[derive(Debug)]
pub struct RecordedRunner<'a> {
    topics: &'a Topics,
    source: PathBuf,
    /// The bench episodes with their measurements by sample, in recording order (gathered in
    /// one pass on the first bench run asked for).
    benches: Option<Vec<(EpisodeSample, BTreeMap<u64, MeasurementSample>)>>,
}

impl<'a> RecordedRunner<'a> {
    pub fn new(recording: &'a Recording) -> Self {
        Self {
            topics: &recording.topics,
            source: recording.path.clone(),
            benches: None,
        }
    }

    fn benches(&mut self) -> &[(EpisodeSample, BTreeMap<u64, MeasurementSample>)] {
        let topics = self.topics;
        self.benches.get_or_insert_with(|| {
            let benches: Vec<EpisodeSample> = episodes(topics)
                .into_iter()
                .filter(|e| e.is(EpisodeKind::Bench))
                .collect();
            let mut by_id: BTreeMap<u64, BTreeMap<u64, MeasurementSample>> = benches
                .iter()
                .map(|e| (e.header.episode, BTreeMap::new()))
                .collect();
            for m in &topics.measurements {
                if let Some(samples) = by_id.get_mut(&m.header.episode) {
                    samples.insert(m.header.seq, *m);
                }
            }
            benches
                .into_iter()
                .map(|e| {
                    let samples = by_id.remove(&e.header.episode).unwrap_or_default();
                    (e, samples)
                })
                .collect()
        })
    }
}

/// Bench episode `e` replayed from its recorded measurements as the orchestrator followed it
/// live (a [`BenchFollower`] on each sample in order): the live run's record. None when a
/// sample before the run's end is missing (a cut copy, an interrupted attempt).
pub fn bench_record(
    e: &EpisodeSample,
    measurements: &BTreeMap<u64, MeasurementSample>,
    sample_hz: f64,
) -> Result<Option<BenchRecord>, StudyError> {
    let mut follower = BenchFollower::new(&bench_from_wire(e), sample_hz)?;
    for k in 0..e.n_samples {
        let Some(m) = measurements.get(&k) else {
            return Ok(None);
        };
        follower.push(k, &measurement_from_wire(m));
        if let Some(record) = follower.record() {
            return record.map(Some);
        }
    }
    Ok(None)
}

impl Runner for RecordedRunner<'_> {
    fn excite(
        &mut self,
        configs: &ConfigSet,
        _seed: u64,
        _model: &ControllerModel,
        data: &ExcitationConfig,
    ) -> Result<Excitation, StudyError> {
        let selector = frsba_orchestrator::runner::excitation_selector(configs, data)
            .ok_or(ReplayError::ExcitationNotInStudy)?;
        // The last complete record of that signal (an episode re-sent under a new id leaves an
        // empty first attempt).
        let log = episodes(self.topics)
            .iter()
            .rev()
            .filter(|e| e.is(EpisodeKind::Excitation) && e.signal == selector)
            .find_map(|e| excitation_log(self.topics, e, configs.study.timing.sample_hz))
            .ok_or_else(|| ReplayError::NoExcitation {
                path: self.source.clone(),
                record: selector,
            })?;
        Ok(Excitation {
            signal: Multisine::design(&data.signal)?,
            log,
        })
    }

    fn static_map(
        &mut self,
        _: &ConfigSet,
        _: u64,
        _: &ControllerModel,
        _: &Staircase,
    ) -> Result<StaticMap, StudyError> {
        Err(ReplayError::NoStaticMap.into())
    }

    fn relay(&mut self, _: &ConfigSet, _: u64) -> Result<RelayTuning, StudyError> {
        Err(ReplayError::NoRelay.into())
    }

    /// The recorded bench episode of `run` on `seed` (the last complete one: an episode re-sent
    /// under a new id leaves an incomplete first attempt), replayed by [`bench_record`].
    fn bench_run(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        run: &BenchRunConfig,
    ) -> Result<BenchRecord, StudyError> {
        let sample_hz = configs.study.timing.sample_hz;
        for (e, measurements) in self
            .benches()
            .iter()
            .rev()
            .filter(|(e, _)| e.seed == seed && bench_from_wire(e) == *run)
        {
            if let Some(record) = bench_record(e, measurements, sample_hz)? {
                return Ok(record);
            }
        }
        Err(ReplayError::NoBenchRun {
            path: self.source.clone(),
            valve: run.valve,
            start_kpa: run.start_kpa,
            duty: run.duty,
            seed,
        }
        .into())
    }

    fn track(
        &mut self,
        _: ControllerKind,
        _: &ConfigSet,
        _: u64,
        _: &ControllerModel,
        _: &RelayTuning,
        _: &Trajectory,
        _: f64,
    ) -> Result<TrackingRun, StudyError> {
        Err(ReplayError::NoTracking.into())
    }
}

/// The configuration a recording was made with (its attachments), or the files of
/// `override_dir` when given.
pub fn configs_of(
    recording: &Recording,
    override_dir: Option<&Path>,
) -> Result<ConfigSet, ReplayError> {
    if let Some(dir) = override_dir {
        return Ok(ConfigSet::load(dir, None)?);
    }
    let missing: Vec<&'static str> = CONFIG_FILES
        .iter()
        .filter(|n| !recording.attachments.contains_key(**n))
        .copied()
        .collect();
    if !missing.is_empty() {
        return Err(ReplayError::MissingAttachments {
            path: recording.path.clone(),
            missing,
        });
    }
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let dir = std::env::temp_dir().join(format!("frsba-config-{}-{nanos}", std::process::id()));
    let result = (|| {
        let unpack = |path: PathBuf| move |source| ReplayError::Unpack { path, source };
        frsba_config::private::create_dir_all(&dir).map_err(unpack(dir.clone()))?;
        for name in CONFIG_FILES {
            let path = dir.join(name);
            frsba_config::private::write(&path, &recording.attachments[name])
                .map_err(unpack(path.clone()))?;
        }
        let mut configs =
            ConfigSet::load(&dir, None).map_err(|source| ReplayError::AttachedConfig {
                recording: recording.path.clone(),
                source,
            })?;
        // Name the file by where it came from, not by the scratch directory.
        configs.plant_path = PathBuf::from(format!("{}#plant.toml", recording.path.display()));
        Ok(configs)
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

#[cfg(test)]
mod tests {
    use frsba_wire::{CommandSample, Header, MeasurementSample, TruthSample};

    use super::*;

    fn configs() -> ConfigSet {
        let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config"));
        ConfigSet::load(dir, None).unwrap()
    }

    /// A tracking episode of `n` samples on T1 with ARC, its measurements and commands, and
    /// (when `truth`) the truth of every sample.
    fn recorded(n: u64, truth: bool) -> (Topics, EpisodeSample) {
        let mut e = EpisodeSample {
            header: Header {
                episode: 7,
                ..Header::default()
            },
            n_samples: n,
            kind: EpisodeKind::Tracking.into(),
            controller: ControllerCode::Arc.into(),
            ..EpisodeSample::default()
        };
        e.set_trajectory_name("T1");
        let mut topics = Topics {
            episodes: vec![e],
            ..Topics::default()
        };
        for k in 0..n {
            let header = Header {
                seq: k,
                episode: 7,
                ..Header::default()
            };
            let time_s = k as f64 / 200.0;
            topics.measurements.push(MeasurementSample {
                header,
                time_s,
                angle_deg: 10.0 + (k as f64 * 0.1).sin(),
                ..MeasurementSample::default()
            });
            topics.commands.push(CommandSample {
                header,
                reference: [10.0, 0.0, 0.0, 0.0],
                duty: [0.2, 0.0],
                ..CommandSample::default()
            });
            if truth {
                topics.truth.push(TruthSample {
                    header,
                    angle_deg: 10.5,
                    pressure_kpa: 40.0,
                    ..TruthSample::default()
                });
            }
        }
        (topics, e)
    }

    /// A recording without truth (real hardware) gives the same run, indexes and all, as one
    /// with it; only the log's truth columns are empty.
    #[test]
    fn a_recording_without_truth_gives_the_same_run() {
        let configs = configs();
        let (with, e) = recorded(400, true);
        let (without, _) = recorded(400, false);
        let a = tracking_run(&with, &e, &configs).unwrap();
        let b = tracking_run(&without, &e, &configs).unwrap();
        assert_eq!((a.missing, b.missing), (0, 0));
        assert_eq!(
            format!("{:?}", a.run.indexes),
            format!("{:?}", b.run.indexes)
        );
        assert_eq!(a.run.log.len(), 400);
        assert_eq!(b.run.log.len(), 400);
        assert!(a.run.log.iter().all(|r| r.angle_true_deg == Some(10.5)));
        assert!(b.run.log.iter().all(|r| r.angle_true_deg.is_none()));
        assert!(b.run.log.iter().all(|r| r.pressure_true_kpa.is_none()));
        for (x, y) in a.run.log.iter().zip(&b.run.log) {
            assert_eq!(x.angle_deg.to_bits(), y.angle_deg.to_bits());
        }
    }

    /// An excitation record without truth is whole; one sample without a measurement is not.
    #[test]
    fn an_excitation_record_needs_measurements_and_commands_not_truth() {
        let (mut topics, mut e) = recorded(100, false);
        e.kind = EpisodeKind::Excitation.into();
        e.precharge_samples = 20;
        topics.episodes[0] = e;
        let log = excitation_log(&topics, &e, 200.0).unwrap();
        assert_eq!(log.len(), 80);
        assert!(log.iter().all(|r| r.angle_true_deg.is_none()));
        topics.measurements.remove(50);
        assert!(excitation_log(&topics, &e, 200.0).is_none());
    }

    /// A bench run recorded as an episode, replayed from its measurements, gives the record
    /// of the same run in process to the last bit; a sample missing before its end gives none.
    #[test]
    fn a_recorded_bench_run_replays_to_the_in_process_record() {
        use frsba_control::BenchRun;
        use frsba_pipeline::convert::{bench_to_wire, measurement_to_wire};
        use frsba_stages::ControllerStage;
        use frsba_study::identification::{bench_run_config, bench_run_on};
        use frsba_study::rig::SimulatedRig;

        let configs = configs();
        let run = bench_run_config(&configs, 0, 50.0, 0.4).unwrap();
        let expected = bench_run_on(&configs, &configs.plant, &run).unwrap();
        // The same run on the same rig, its measurements as the recorder has them.
        let mut rig = SimulatedRig::of(&configs.plant, &configs).unwrap();
        let mut stage = ControllerStage::bench(BenchRun::new(run).unwrap(), &configs);
        let mut measurements = BTreeMap::new();
        for k in 0..frsba_study::identification::bench_run_samples(&run) {
            let m = rig.period(&mut stage).measurement;
            let header = Header {
                seq: k,
                episode: 9,
                ..Header::default()
            };
            measurements.insert(k, measurement_to_wire(header, &m));
            if stage.bench_run().unwrap().is_done() {
                break;
            }
        }
        let mut e = EpisodeSample {
            n_samples: frsba_study::identification::bench_run_samples(&run),
            kind: EpisodeKind::Bench.into(),
            ..EpisodeSample::default()
        };
        bench_to_wire(&mut e, &run);
        let record = bench_record(&e, &measurements, 200.0).unwrap().unwrap();
        assert!(record.chamber_kpa.len() > 10);
        assert_eq!(record, expected);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&record.chamber_kpa), bits(&expected.chamber_kpa));
        assert_eq!(bits(&record.supply_kpa), bits(&expected.supply_kpa));

        let middle = measurements.len() as u64 / 2;
        measurements.remove(&middle);
        assert!(bench_record(&e, &measurements, 200.0).unwrap().is_none());
    }
}
