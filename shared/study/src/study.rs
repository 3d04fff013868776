//! The paper's whole study over noise seeds: valve compensation and relay tuning once, then for
//! every seed the identification (Data 1, Data 2) and the twelve tracking runs C1/C2/C3 × T1–T4
//! with that seed's model. Seeds run on all cores; each seed's work is independent and the
//! results are put back in seed order, so the numbers do not depend on the thread count.

use frsba_control::ControllerModel;
use frsba_plant::PlantConfig;
use frsba_signal::{Indexes, Trajectory};
use serde::Serialize;

use frsba_stages::ControllerStage;

use crate::StudyError;
use crate::claims::{ClaimResult, ControllerKind, Triple, judge};
use crate::closed_loop::{TrackingRun, track};
use crate::config::ConfigSet;
use crate::identification::{Identification, ValveBench, identify_plant_with, valve_bench_of};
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
#[derive(Debug, Clone, Copy, Serialize)]
pub struct IndexStats {
    pub mean: Indexes,
    pub std: Indexes,
}

/// One row of Table IV.
#[derive(Debug, Clone, Serialize)]
pub struct TableRow {
    pub controller: ControllerKind,
    pub trajectory: String,
    pub simulated_s: f64,
    pub stats: IndexStats,
}

/// The study's whole result.
#[derive(Debug, Clone)]
pub struct StudyResult {
    pub bench: ValveBench,
    pub tuning: RelayTuning,
    pub seeds: Vec<SeedResult>,
    pub table_iv: Vec<TableRow>,
    pub claims: Vec<ClaimResult>,
    pub wall_s: f64,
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

fn run_seed(
    runner: &mut dyn Runner,
    configs: &ConfigSet,
    bench: &ValveBench,
    tuning: &RelayTuning,
    trajectories: &[Trajectory],
    seed: u64,
    keep_logs: bool,
    created: &str,
) -> Result<SeedResult, StudyError> {
    let mut identification = identify_plant_with(runner, configs, seed, bench, created)?;
    let mut runs = Vec::with_capacity(trajectories.len() * 3);
    for trajectory in trajectories {
        for kind in ControllerKind::ALL {
            let mut run = runner.track(
                kind,
                configs,
                seed,
                &identification.model,
                tuning,
                trajectory,
                trajectory.duration_s(),
            )?;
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
    let study = &configs.study;
    let first_seed = study.comparison.first_seed;
    let bench = valve_bench_of(configs)?;
    let tuning = make_runner(0)?.relay(configs, first_seed)?;
    let trajectories: Vec<Trajectory> = study
        .comparison
        .trajectories
        .iter()
        .filter_map(|name| configs.trajectories.get(name).cloned())
        .collect();

    let seed_list: Vec<u64> = (0..u64::from(seeds)).map(|i| first_seed + i).collect();
    let threads = std::thread::available_parallelism()
        .map_or(1, std::num::NonZeroUsize::get)
        .min(seed_list.len())
        .max(1);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let mut results: Vec<(usize, Result<SeedResult, StudyError>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (bench, tuning, trajectories, seed_list, done) =
                    (&bench, &tuning, &trajectories, &seed_list, &done);
                scope.spawn(move || {
                    let mut out = Vec::new();
                    let mut mine = seed_list.iter().enumerate().skip(t).step_by(threads);
                    let mut runner = match make_runner(t) {
                        Ok(r) => r,
                        Err(e) => {
                            if let Some((i, _)) = mine.next() {
                                out.push((i, Err(e)));
                            }
                            return out;
                        }
                    };
                    for (i, &seed) in mine {
                        let r = run_seed(
                            runner.as_mut(),
                            configs,
                            bench,
                            tuning,
                            trajectories,
                            seed,
                            i == 0,
                            created,
                        );
                        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        progress.seed_done(n, seed_list.len());
                        out.push((i, r));
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    });
    if let Some(pos) = results.iter().position(|(_, r)| r.is_err())
        && let (_, Err(e)) = results.swap_remove(pos)
    {
        return Err(e);
    }
    if results.len() != seed_list.len() {
        return Err(StudyError::WorkerPanicked);
    }
    results.sort_by_key(|(i, _)| *i);
    let seeds: Vec<SeedResult> = results
        .into_iter()
        .map(|(_, r)| r)
        .collect::<Result<_, _>>()?;

    let mut table_iv = Vec::new();
    let mut claims = Vec::new();
    for trajectory in &trajectories {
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
        tuning,
        seeds,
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

    #[test]
    fn stats_qess_is_none_when_any_run_lacks_it() {
        let a = indexes(1.0, Some(0.5));
        let b = indexes(3.0, None);
        assert_eq!(stats(&[&a, &b]).mean.l2_qess_deg, None);
    }
}
