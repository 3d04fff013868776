//! The paper's whole study over noise seeds: valve compensation, the reachability check and
//! relay tuning once (the [`Prelude`]), then for every seed the identification (Data 1, Data 2)
//! and the twelve tracking runs C1/C2/C3 × T1–T4 with that seed's model. Seeds run on all cores;
//! each seed's work is independent and the results are put back in seed order, so the numbers
//! do not depend on the thread count.
//!
//! A seed that fails — its identification gives no valid model, a run cannot be built — is a
//! result, not the end of the study: it is recorded as a [`SeedFailure`] (seed, stage, error),
//! counted, and the tables and claims are judged on the seeds that succeeded. Only a failure of
//! the machinery (a pipeline process, a file) stops the study. A trajectory the actuator cannot
//! reach ([`crate::reach`]) is left out of the runs and the claims, and the result says so.

use frsba_control::ControllerModel;
use frsba_plant::PlantConfig;
use frsba_signal::{Indexes, Trajectory};
use serde::Serialize;

use frsba_stages::ControllerStage;

use crate::StudyError;
use crate::claims::{ClaimResult, ControllerKind, Triple, judge};
use crate::closed_loop::{TrackingRun, track};
use crate::config::ConfigSet;
use crate::identification::{Identification, ValveBench, identify_plant_with, valve_bench};
use crate::placement::Placement;
use crate::reach::ReachReport;
use crate::rig::SimulatedRig;
use crate::runner::{InProcess, Runner, RunnerFactory};
use crate::tuning::RelayTuning;

pub use frsba_stages::{build_controller, plant_with_seed};

fn triple(i: &[Indexes]) -> Triple<'_> {
    Triple {
        pid: &i[0],
        smc: &i[1],
        arc: &i[2],
    }
}

/// One tracking run on a fresh rig.
pub fn tracking_run(
    kind: ControllerKind,
    configs: &ConfigSet,
    plant: &PlantConfig,
    model: &ControllerModel,
    tuning: &RelayTuning,
    trajectory: &Trajectory,
    duration_s: f64,
) -> Result<TrackingRun, StudyError> {
    let study = &configs.study;
    let controller = build_controller(kind, configs, model, tuning.gains_for(trajectory))?;
    let mut controller = ControllerStage::tracking(controller, trajectory.clone(), configs);
    let mut rig = SimulatedRig::of(plant, configs)?;
    Ok(track(
        &mut rig,
        &mut controller,
        trajectory,
        duration_s,
        study.comparison.skip_s,
        study.timing.sample_hz,
    ))
}

/// Everything one seed produced.
#[derive(Debug, Clone)]
pub struct SeedResult {
    pub seed: u64,
    pub identification: Identification,
    /// Runs in trajectory order, then controller order (PID, SMC, ARC).
    pub runs: Vec<(ControllerKind, TrackingRun)>,
}

impl SeedResult {
    pub fn run(&self, kind: ControllerKind, trajectory: &str) -> Option<&TrackingRun> {
        self.runs
            .iter()
            .find(|(k, r)| *k == kind && r.trajectory.eq_ignore_ascii_case(trajectory))
            .map(|(_, r)| r)
    }
}

/// Mean and standard deviation of each index over the seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IndexStats {
    pub mean: Indexes,
    pub std: Indexes,
}

/// One row of Table IV.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableRow {
    pub controller: ControllerKind,
    pub trajectory: String,
    pub simulated_s: f64,
    pub stats: IndexStats,
}

/// A seed the study went on without.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeedFailure {
    pub seed: u64,
    /// Where it failed: `identification (model file)`, `tracking T3 with ARC`, …
    pub stage: String,
    /// The error with its causes, outermost first, joined by `: `.
    pub error: String,
}

impl std::fmt::Display for SeedFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "seed {} failed at {}: {}",
            self.seed, self.stage, self.error
        )
    }
}

/// `e` and its chain of sources, `: `-joined (how a seed's error is kept for the report).
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut source = e.source();
    while let Some(cause) = source {
        let text = cause.to_string();
        // A transparent wrapper repeats its source's message.
        if !s.ends_with(&text) {
            s.push_str(": ");
            s.push_str(&text);
        }
        source = cause.source();
    }
    s
}

/// The study's whole result.
#[derive(Debug, Clone)]
pub struct StudyResult {
    pub bench: ValveBench,
    /// What the actuator can reach, measured before the runs; unreachable trajectories are not
    /// in `seeds[..].runs`, `table_iv` or `claims`.
    pub reach: ReachReport,
    /// Where Data 1 and Data 2 lay in pressure, and where that came from.
    pub placement: Placement,
    pub tuning: RelayTuning,
    /// The seeds that succeeded, in seed order.
    pub seeds: Vec<SeedResult>,
    /// The seeds that failed, in seed order (the tables and claims do not use them).
    pub failures: Vec<SeedFailure>,
    pub table_iv: Vec<TableRow>,
    pub claims: Vec<ClaimResult>,
    pub wall_s: f64,
}

impl StudyResult {
    /// Seeds asked for: those that succeeded and those that failed.
    pub fn seeds_run(&self) -> usize {
        self.seeds.len() + self.failures.len()
    }
}

/// A statistic over the seeds of one scalar index (mean or standard deviation).
type Statistic<'a> = &'a dyn Fn(&dyn Fn(&Indexes) -> f64) -> f64;

fn stats(items: &[&Indexes]) -> IndexStats {
    let n = items.len().max(1) as f64;
    let mean_of = |f: &dyn Fn(&Indexes) -> f64| items.iter().map(|i| f(i)).sum::<f64>() / n;
    let std_of = |f: &dyn Fn(&Indexes) -> f64| {
        let m = mean_of(f);
        (items.iter().map(|i| (f(i) - m).powi(2)).sum::<f64>() / n).sqrt()
    };
    let opt = |f: fn(&Indexes) -> Option<f64>, g: Statistic| {
        if items.iter().all(|i| f(i).is_some()) && !items.is_empty() {
            Some(g(&|i: &Indexes| f(i).unwrap_or(f64::NAN)))
        } else {
            None
        }
    };
    let build = |g: Statistic| Indexes {
        l2_e_deg: g(&|i| i.l2_e_deg),
        e_max_deg: g(&|i| i.e_max_deg),
        l2_u_pct: [g(&|i| i.l2_u_pct[0]), g(&|i| i.l2_u_pct[1])],
        c_u: [g(&|i| i.c_u[0]), g(&|i| i.c_u[1])],
        l2_qess_deg: opt(|i| i.l2_qess_deg, g),
        qess_max_deg: opt(|i| i.qess_max_deg, g),
        samples: items.first().map_or(0, |i| i.samples),
        qess_samples: items.first().map_or(0, |i| i.qess_samples),
    };
    IndexStats {
        mean: build(&|f| mean_of(f)),
        std: build(&|f| std_of(f)),
    }
}

/// Progress of a long study, reported by the caller (a TTY progress line, or nothing).
pub trait Progress: Sync {
    fn seed_done(&self, done: usize, total: usize);
}

/// No progress output.
#[derive(Debug)]
pub struct Quiet;

impl Progress for Quiet {
    fn seed_done(&self, _done: usize, _total: usize) {}
}

/// Where a seed failed and why; the stage names what the seed was doing.
type StageError = (String, Box<StudyError>);

fn run_seed(
    runner: &mut dyn Runner,
    configs: &ConfigSet,
    bench: &ValveBench,
    placement: &Placement,
    tuning: &RelayTuning,
    trajectories: &[Trajectory],
    seed: u64,
    keep_logs: bool,
    created: &str,
) -> Result<SeedResult, StageError> {
    let mut identification = identify_plant_with(runner, configs, seed, bench, placement, created)
        .map_err(|e| {
            let stage = match &e {
                StudyError::Ident { stage, .. } => format!("identification ({stage})"),
                _ => "identification".to_string(),
            };
            (stage, Box::new(e))
        })?;
    let mut runs = Vec::with_capacity(trajectories.len() * 3);
    for trajectory in trajectories {
        for kind in ControllerKind::ALL {
            let mut run = runner
                .track(
                    kind,
                    configs,
                    seed,
                    &identification.model,
                    tuning,
                    trajectory,
                    trajectory.duration_s(),
                )
                .map_err(|e| {
                    let stage = format!("tracking {} with {}", trajectory.name(), kind.label());
                    (stage, Box::new(e))
                })?;
            if !keep_logs {
                run.log = Vec::new();
            }
            runs.push((kind, run));
        }
    }
    if !keep_logs {
        identification.data1.log = Vec::new();
        identification.data2.log = Vec::new();
        identification.simulated_data1 = Vec::new();
        identification.simulated_data2 = Vec::new();
    }
    Ok(SeedResult {
        seed,
        identification,
        runs,
    })
}

/// A failure of the machinery rather than of the seed's experiment: it would fail every
/// seed after it, so it ends the study.
fn is_machinery(e: &StudyError) -> bool {
    matches!(
        e,
        StudyError::Pipeline(_)
            | StudyError::Recording(_)
            | StudyError::Io { .. }
            | StudyError::WorkerPanicked
    )
}

/// What the study measures once, before the seeds: the valve compensation, what the actuator
/// can reach, and the relay-tuned PID gains.
#[derive(Debug, Clone)]
pub struct Prelude {
    pub bench: ValveBench,
    pub reach: ReachReport,
    /// Where Data 1 and Data 2 lie in pressure (from `reach`'s map, or study.toml's).
    pub placement: Placement,
    pub tuning: RelayTuning,
}

/// The comparison's trajectories (study.toml `comparison.trajectories`), in order.
pub fn comparison_trajectories(configs: &ConfigSet) -> Vec<Trajectory> {
    configs
        .study
        .comparison
        .trajectories
        .iter()
        .filter_map(|name| configs.trajectories.get(name).cloned())
        .collect()
}

impl Prelude {
    /// The valve bench, the reachability staircase, the excitation's placement from its map,
    /// and the relay experiment, through `runner` on seed `first_seed`.
    pub fn measure(configs: &ConfigSet, runner: &mut dyn Runner) -> Result<Self, StudyError> {
        let seed = configs.study.comparison.first_seed;
        let bench = valve_bench(runner, configs, seed)?;
        let (reach, placement) = crate::placement::measure(runner, configs, seed, &bench)?;
        let tuning = runner.relay(configs, seed)?;
        Ok(Self {
            bench,
            reach,
            placement,
            tuning,
        })
    }
}

/// Run the study over `seeds` noise seeds (the first one keeps its logs for CSVs and figures).
pub fn run_study(
    configs: &ConfigSet,
    seeds: u32,
    created: &str,
    progress: &dyn Progress,
) -> Result<StudyResult, StudyError> {
    run_study_with(configs, seeds, created, progress, &|_| {
        Ok(Box::new(InProcess::new(configs.plant.clone())))
    })
}

/// [`run_study`] with every experiment going through a runner made by `make_runner` (one per
/// worker thread).
pub fn run_study_with(
    configs: &ConfigSet,
    seeds: u32,
    created: &str,
    progress: &dyn Progress,
    make_runner: &RunnerFactory,
) -> Result<StudyResult, StudyError> {
    let started = std::time::Instant::now();
    let prelude = Prelude::measure(configs, make_runner(0)?.as_mut())?;
    let mut result = run_seeds(
        configs,
        prelude,
        seeds,
        default_threads(),
        created,
        progress,
        make_runner,
    )?;
    result.wall_s = started.elapsed().as_secs_f64();
    Ok(result)
}

/// The machine's cores (1 when unknown).
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

/// The seeds of the study after its [`Prelude`]: `seeds` noise seeds from `first_seed` on up to
/// `threads` worker threads (results in seed order whatever the count), on the trajectories the
/// prelude found reachable. Failed seeds are recorded and left out (module docs).
pub fn run_seeds(
    configs: &ConfigSet,
    prelude: Prelude,
    seeds: u32,
    threads: usize,
    created: &str,
    progress: &dyn Progress,
    make_runner: &RunnerFactory,
) -> Result<StudyResult, StudyError> {
    let started = std::time::Instant::now();
    let Prelude {
        bench,
        reach,
        placement,
        tuning,
    } = prelude;
    let first_seed = configs.study.comparison.first_seed;
    let trajectories: Vec<Trajectory> = comparison_trajectories(configs)
        .into_iter()
        .filter(|t| reach.reachable(t.name()))
        .collect();

    let seed_list: Vec<u64> = (0..u64::from(seeds)).map(|i| first_seed + i).collect();
    let threads = threads.min(seed_list.len()).max(1);
    let done = std::sync::atomic::AtomicUsize::new(0);
    type Outcome = (usize, Result<SeedResult, StageError>);
    let results: Vec<Result<Vec<Outcome>, StudyError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (bench, placement, tuning, trajectories, seed_list, done) = (
                    &bench,
                    &placement,
                    &tuning,
                    &trajectories,
                    &seed_list,
                    &done,
                );
                scope.spawn(move || -> Result<Vec<Outcome>, StudyError> {
                    let mut out = Vec::new();
                    let mut runner = make_runner(t)?;
                    for (i, &seed) in seed_list.iter().enumerate().skip(t).step_by(threads) {
                        let r = run_seed(
                            runner.as_mut(),
                            configs,
                            bench,
                            placement,
                            tuning,
                            trajectories,
                            seed,
                            i == 0,
                            created,
                        );
                        let r = match r {
                            Err((_, e)) if is_machinery(&e) => return Err(*e),
                            other => other,
                        };
                        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        progress.seed_done(n, seed_list.len());
                        out.push((i, r));
                    }
                    Ok(out)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or(Err(StudyError::WorkerPanicked)))
            .collect()
    });
    let mut outcomes = Vec::with_capacity(seed_list.len());
    for r in results {
        outcomes.extend(r?);
    }
    if outcomes.len() != seed_list.len() {
        return Err(StudyError::WorkerPanicked);
    }
    outcomes.sort_by_key(|(i, _)| *i);
    let mut seeds = Vec::new();
    let mut failures = Vec::new();
    for (i, r) in outcomes {
        match r {
            Ok(s) => seeds.push(s),
            Err((stage, e)) => failures.push(SeedFailure {
                seed: seed_list[i],
                stage,
                error: error_chain(e.as_ref()),
            }),
        }
    }

    let mut table_iv = Vec::new();
    let mut claims = Vec::new();
    // No seed succeeded: nothing to average, no claim to judge.
    for trajectory in trajectories.iter().filter(|_| !seeds.is_empty()) {
        let name = trajectory.name();
        let mut means = Vec::new();
        for kind in ControllerKind::ALL {
            let items: Vec<&Indexes> = seeds
                .iter()
                .filter_map(|s| s.run(kind, name))
                .map(|r| &r.indexes)
                .collect();
            let simulated_s = seeds
                .first()
                .and_then(|s| s.run(kind, name))
                .map_or(0.0, |r| r.simulated_s);
            let row = TableRow {
                controller: kind,
                trajectory: name.to_string(),
                simulated_s,
                stats: stats(&items),
            };
            means.push(row.stats.mean);
            table_iv.push(row);
        }
        let per_seed: Vec<[Indexes; 3]> = seeds
            .iter()
            .filter_map(|s| {
                Some([
                    s.run(ControllerKind::Pid, name)?.indexes,
                    s.run(ControllerKind::Smc, name)?.indexes,
                    s.run(ControllerKind::Arc, name)?.indexes,
                ])
            })
            .collect();
        let per_seed_triples: Vec<Triple> = per_seed.iter().map(|i| triple(i)).collect();
        claims.extend(judge(
            name,
            trajectory.kind() == "steps",
            &triple(&means),
            &per_seed_triples,
        ));
    }
    Ok(StudyResult {
        bench,
        reach,
        placement,
        tuning,
        seeds,
        failures,
        table_iv,
        claims,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn indexes(l2: f64, qess: Option<f64>) -> Indexes {
        Indexes {
            l2_e_deg: l2,
            e_max_deg: 2.0 * l2,
            l2_u_pct: [10.0, 20.0],
            c_u: [0.1, 0.2],
            l2_qess_deg: qess,
            qess_max_deg: qess,
            samples: 100,
            qess_samples: 10,
        }
    }

    #[test]
    fn stats_are_mean_and_population_std() {
        let a = indexes(1.0, Some(0.5));
        let b = indexes(3.0, Some(1.5));
        let s = stats(&[&a, &b]);
        assert_eq!(s.mean.l2_e_deg, 2.0);
        assert_eq!(s.std.l2_e_deg, 1.0);
        assert_eq!(s.mean.e_max_deg, 4.0);
        assert_eq!(s.mean.l2_qess_deg, Some(1.0));
        assert_eq!(s.std.qess_max_deg, Some(0.5));
        assert_eq!(s.mean.l2_u_pct, [10.0, 20.0]);
    }

    fn configs() -> ConfigSet {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        ConfigSet::load(&dir, None).unwrap()
    }

    /// The in-process runner, but the Data 1 record of the seeds in `broken` holds a NaN (a
    /// sensor dropout): their identification fails on its own, as a real one would.
    struct Dropout {
        inner: InProcess,
        broken: Vec<u64>,
        pipeline_dies: bool,
    }

    impl Runner for Dropout {
        fn excite(
            &mut self,
            configs: &ConfigSet,
            seed: u64,
            model: &frsba_control::ControllerModel,
            data: &crate::config::ExcitationConfig,
        ) -> Result<crate::identification::Excitation, StudyError> {
            if self.pipeline_dies && self.broken.contains(&seed) {
                return Err(StudyError::Pipeline("plant-sim exited".into()));
            }
            let mut e = self.inner.excite(configs, seed, model, data)?;
            if self.broken.contains(&seed) {
                e.log[100].pressure_kpa = f64::NAN;
            }
            Ok(e)
        }

        fn static_map(
            &mut self,
            configs: &ConfigSet,
            seed: u64,
            model: &frsba_control::ControllerModel,
            staircase: &crate::reach::Staircase,
        ) -> Result<crate::reach::StaticMap, StudyError> {
            self.inner.static_map(configs, seed, model, staircase)
        }

        fn relay(&mut self, configs: &ConfigSet, seed: u64) -> Result<RelayTuning, StudyError> {
            self.inner.relay(configs, seed)
        }

        fn bench_run(
            &mut self,
            configs: &ConfigSet,
            seed: u64,
            run: &frsba_control::BenchRunConfig,
        ) -> Result<crate::identification::BenchRecord, StudyError> {
            self.inner.bench_run(configs, seed, run)
        }

        fn track(
            &mut self,
            kind: ControllerKind,
            configs: &ConfigSet,
            seed: u64,
            model: &frsba_control::ControllerModel,
            tuning: &RelayTuning,
            trajectory: &Trajectory,
            duration_s: f64,
        ) -> Result<TrackingRun, StudyError> {
            self.inner
                .track(kind, configs, seed, model, tuning, trajectory, duration_s)
        }
    }

    fn study_with_dropouts(
        c: &ConfigSet,
        seeds: u32,
        broken: &[u64],
        pipeline_dies: bool,
    ) -> Result<StudyResult, StudyError> {
        let factory = |_: usize| -> Result<Box<dyn Runner>, StudyError> {
            Ok(Box::new(Dropout {
                inner: InProcess::new(c.plant.clone()),
                broken: broken.to_vec(),
                pipeline_dies,
            }))
        };
        run_study_with(c, seeds, "test", &Quiet, &factory)
    }

    /// A seed whose identification fails is reported (seed, stage, error) and counted; the
    /// study goes on, and the tables and claims are those of the other seeds.
    #[test]
    fn a_seed_that_fails_identification_is_reported_and_the_study_goes_on() {
        let c = configs();
        let first = c.study.comparison.first_seed;
        let r = study_with_dropouts(&c, 3, &[first + 1], false).unwrap();
        assert_eq!(r.seeds_run(), 3);
        let ok: Vec<u64> = r.seeds.iter().map(|s| s.seed).collect();
        assert_eq!(ok, [first, first + 2]);
        assert_eq!(r.failures.len(), 1);
        let f = &r.failures[0];
        assert_eq!(f.seed, first + 1);
        assert_eq!(f.stage, "identification (Data 1)");
        assert!(f.error.contains("is not finite"), "{}", f.error);
        // Judged on the two seeds that succeeded: the same as a study of exactly those.
        assert_eq!(
            r.claims.len(),
            2 * 9 + 2 * 5,
            "T1, T2 steps: 9 claims; T3, T4: 5"
        );
        let json = crate::report::StudyJson::new(&r).unwrap();
        assert_eq!((json.seeds, json.seeds_failed), (2, 1));
        let v = serde_json::to_value(&json).unwrap();
        assert_eq!(v["failures"][0]["seed"], first + 1);
        assert_eq!(v["failures"][0]["stage"], "identification (Data 1)");
        let text = crate::report::claims_text(&r);
        assert!(text.contains("the 2 of 3 seeds that succeeded"), "{text}");
        let text = crate::report::failures_text(&r);
        assert!(text.contains(&format!("seed {} failed at identification", first + 1)));
        // Every seed failing is a result too: no table, no claim, every failure listed.
        let r = study_with_dropouts(&c, 2, &[first, first + 1], false).unwrap();
        assert!(r.seeds.is_empty() && r.table_iv.is_empty() && r.claims.is_empty());
        assert_eq!(r.failures.len(), 2);
        // A failure of the machinery ends the study.
        let err = study_with_dropouts(&c, 2, &[first + 1], true).unwrap_err();
        assert!(err.to_string().contains("plant-sim exited"), "{err}");
    }

    /// A stiff, weak actuator (a0/b0 = 2.6 kPa/deg): T2's 65° needs ≈ 160 kPa, above the valve
    /// driver's 150 kPa, T3's 55° ≈ 130 kPa. The study says so before running, skips T2 and
    /// judges the claims on the trajectories it ran.
    #[test]
    fn an_unreachable_trajectory_is_named_skipped_and_not_judged() {
        let mut c = configs();
        c.plant.actuator.a0 = 520.0;
        c.plant.actuator.b0 = 200.0;
        let r = run_study(&c, 1, "test", &Quiet).unwrap();
        let t2 = r
            .reach
            .trajectories
            .iter()
            .find(|t| t.trajectory == "T2")
            .unwrap();
        assert!(!t2.is_reachable(), "{t2:?}");
        assert!(t2.max_pressure_kpa > 150.0, "{t2:?}");
        assert!(r.reach.reachable("T3"), "{:?}", r.reach.trajectories);
        let ran: Vec<&str> = r.seeds[0]
            .runs
            .iter()
            .map(|(_, x)| x.trajectory.as_str())
            .collect();
        assert!(!ran.contains(&"T2") && ran.contains(&"T3"), "{ran:?}");
        assert!(r.claims.iter().all(|x| x.trajectory != "T2"));
        assert!(r.table_iv.iter().all(|x| x.trajectory != "T2"));
        let text = crate::report::reach_text(&r.reach);
        assert!(
            text.contains("T2 needs 65.0°") && text.contains("skipped"),
            "{text}"
        );
        let text = crate::report::claims_text(&r);
        assert!(text.contains("not judged on T2: unreachable"), "{text}");
    }

    #[test]
    fn error_chains_keep_every_cause_once() {
        let e = StudyError::Ident {
            stage: "model file",
            source: frsba_ident::IdentError::ModelInvalid(frsba_config::Invalid::new(
                "gamma.gamma2.min",
                -0.17,
                "must be a finite number > 0",
            )),
        };
        let chain = error_chain(&e);
        assert!(
            chain.starts_with("identification (model file): model file: "),
            "{chain}"
        );
        assert!(chain.contains("gamma.gamma2.min"), "{chain}");
    }

    #[test]
    fn stats_qess_is_none_when_any_run_lacks_it() {
        let a = indexes(1.0, Some(0.5));
        let b = indexes(3.0, None);
        assert_eq!(stats(&[&a, &b]).mean.l2_qess_deg, None);
    }
}
