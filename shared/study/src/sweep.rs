//! `frsba sweep`: the whole study on a family of actuators drawn around the configured plant.
//!
//! Plant `i` is [`frsba_plant::draw_plant`] of the sweep's seed (uniform, independent draws
//! over a [`FamilyRange`]; `docs/sweep.md`). For each plant, in this order:
//!
//! 1. the valve bench and the reachability staircase ([`crate::reach`]): a plant that cannot
//!    reach a trajectory is reported as **unreachable** with what it would need, and not run;
//! 2. relay tuning, then the study's seeds (identification, C1/C2/C3 × T1–T4) — a seed whose
//!    identification fails is counted and left out; a plant none of whose seeds succeeded
//!    **failed identification**;
//! 3. the rest **completed**: each claim judged on the plant's means over its seeds.
//!
//! The report gives the share of completed plants on which each claim holds (unreachable and
//! failed plants are left out of the shares and listed), each plant's identification fits, and
//! the worst plants: the most required claims failed, then the largest "worst ratio" — over
//! the required claims, the largest ratio of an index that should be the smaller one to the
//! index it should beat (ARC/SMC, SMC/PID; ARC over the better of SMC and PID for the
//! steady-state claims), so > 1 fails by that factor.
//!
//! Plants run in parallel, one per worker thread, each study's seeds on that thread; results
//! are kept in plant order, so every number is the same whatever the thread count.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

pub use frsba_plant::{DrawnPlant, FamilyRange};

use frsba_plant::{PlantConfig, draw_plant};
use frsba_signal::Indexes;
use serde::Serialize;

use crate::StudyError;
use crate::claims::{ClaimResult, ControllerKind, Triple};
use crate::config::ConfigSet;
use crate::identification::valve_bench_of;
use crate::placement::Placement;
use crate::reach::{ReachReport, reach_through};
use crate::runner::{InProcess, Runner};
use crate::study::{
    Prelude, Quiet, SeedFailure, StudyResult, TableRow, comparison_trajectories, error_chain,
    run_seeds,
};

/// What `frsba sweep` runs.
#[derive(Debug, Clone, Serialize)]
pub struct SweepOptions {
    /// Plants drawn.
    pub plants: u64,
    /// Seed of the family (plant `i` is stream `i` of it).
    pub seed: u64,
    /// Noise seeds of each plant's study (from study.toml's `first_seed`).
    pub seeds: u32,
    /// Worker threads (plants in parallel); the numbers do not depend on it.
    #[serde(skip)]
    pub threads: usize,
    pub range: FamilyRange,
}

/// A drawn plant's parameters, in the units of `plant.toml` (for reports).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlantParams {
    pub a0: f64,
    pub a1: f64,
    pub b0: f64,
    pub volume_ml: f64,
    pub charge_cf_av_m2: f64,
    pub exhaust_cf_av_m2: f64,
    pub t_open_s: f64,
    pub t_close_s: f64,
    pub supply_kpa: f64,
    pub stiffening_cs: f64,
    pub hysteresis_theta_h_deg: f64,
    pub viscoelastic_beta: f64,
    pub inclinometer_noise_deg: f64,
    pub pressure_noise_kpa: f64,
}

impl PlantParams {
    pub fn of(c: &PlantConfig) -> Self {
        let a = &c.actuator;
        Self {
            a0: a.a0,
            a1: a.a1,
            b0: a.b0,
            volume_ml: c.chamber.volume_ml,
            charge_cf_av_m2: c.valves.charge_cf_av_m2,
            exhaust_cf_av_m2: c.valves.exhaust_cf_av_m2,
            t_open_s: c.valves.t_open_s,
            t_close_s: c.valves.t_close_s,
            supply_kpa: c.supply.pressure_kpa,
            stiffening_cs: a.stiffening.cs,
            hysteresis_theta_h_deg: a.hysteresis.theta_h_deg,
            viscoelastic_beta: a.viscoelastic.beta,
            inclinometer_noise_deg: c.sensors.inclinometer.noise_deg,
            pressure_noise_kpa: c.sensors.chamber_pressure.noise_kpa,
        }
    }

    /// One line: the parameters that set the dynamics, the valves and the supply.
    pub fn line(&self) -> String {
        format!(
            "a0 {:.0} a1 {:.1} b0 {:.0} (a0/b0 {:.2} kPa/deg) V0 {:.0} mL Cf·Av {:.2}/{:.2}e-7 m² \
             t_open {:.1} ms t_close {:.1} ms supply {:.0} kPa cs {:.2} θh {:.2}° β {:.3} \
             noise {:.3}° {:.2} kPa",
            self.a0,
            self.a1,
            self.b0,
            self.a0 / self.b0,
            self.volume_ml,
            self.charge_cf_av_m2 * 1e7,
            self.exhaust_cf_av_m2 * 1e7,
            self.t_open_s * 1e3,
            self.t_close_s * 1e3,
            self.supply_kpa,
            self.stiffening_cs,
            self.hysteresis_theta_h_deg,
            self.viscoelastic_beta,
            self.inclinometer_noise_deg,
            self.pressure_noise_kpa
        )
    }
}

/// Mean and lowest value over a plant's seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanMin {
    pub mean: f64,
    pub min: f64,
}

impl MeanMin {
    fn of(values: impl Iterator<Item = f64> + Clone) -> Self {
        let n = values.clone().count().max(1) as f64;
        Self {
            mean: values.clone().sum::<f64>() / n,
            min: values.fold(f64::INFINITY, f64::min),
        }
    }
}

/// A plant's identification over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantFits {
    /// NRMSE fit on Data 1's held-out second half, %.
    pub data1_validation_pct: MeanMin,
    /// NRMSE fit on Data 2, %.
    pub data2_pct: MeanMin,
    /// Mean estimate [a0, a1, b0] over the seeds.
    pub estimate_mean: [f64; 3],
    /// Seeds whose Ωγ was clipped to physical bounds (model file warnings).
    pub seeds_with_warnings: usize,
}

/// How far one required claim is from holding.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClaimRatio {
    pub claim: String,
    pub trajectory: String,
    /// The largest ratio of an index that should be smaller to the one it should beat; > 1:
    /// the claim fails by that factor.
    pub ratio: f64,
}

/// A parameter near an end of its range (a hint at why a plant is hard).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EdgeParameter {
    pub name: String,
    /// 0 at the range's low end, 1 at its high end.
    pub position: f64,
}

/// A plant the whole study ran on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompletedPlant {
    pub reach: ReachReport,
    pub seeds_ok: usize,
    pub seed_failures: Vec<SeedFailure>,
    pub fits: PlantFits,
    /// Each claim on each trajectory, judged on this plant's means.
    pub claims: Vec<ClaimResult>,
    /// Table IV of this plant (means and standard deviations over its seeds).
    pub table_iv: Vec<TableRow>,
    pub required_claims: usize,
    pub required_failed: usize,
    /// Every required claim with its ratio, the worst first.
    pub ratios: Vec<ClaimRatio>,
    pub relay_ku_pct_per_deg: f64,
    pub relay_tu_s: f64,
    pub valve_kv: f64,
    pub valve_udz: f64,
}

impl CompletedPlant {
    /// The worst ratio over the required claims (NaN when there is none).
    pub fn worst_ratio(&self) -> f64 {
        self.ratios.first().map_or(f64::NAN, |r| r.ratio)
    }
}

/// What became of one plant.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum PlantOutcome {
    Completed(Box<CompletedPlant>),
    /// A trajectory needs a pressure the rig cannot hold: not run.
    Unreachable {
        reach: ReachReport,
    },
    /// The plant could not be studied: the stage and the error; for an identification that
    /// failed on every seed, each seed's failure.
    Failed {
        stage: String,
        error: String,
        seed_failures: Vec<SeedFailure>,
    },
}

/// One plant of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantResult {
    /// 1-based, as in the file name.
    pub number: u64,
    /// `plant-07.toml`: its file in `--out DIR`.
    pub file: String,
    pub params: PlantParams,
    pub drawn: DrawnPlant,
    pub outcome: PlantOutcome,
}

impl PlantResult {
    pub fn name(&self) -> &str {
        self.file.trim_end_matches(".toml")
    }

    pub fn completed(&self) -> Option<&CompletedPlant> {
        match &self.outcome {
            PlantOutcome::Completed(c) => Some(c),
            _ => None,
        }
    }

    /// Parameters in the lowest or highest tenth of their range.
    pub fn edge_parameters(&self) -> Vec<EdgeParameter> {
        self.drawn
            .position
            .named()
            .iter()
            .filter(|(_, p)| !(EDGE..=1.0 - EDGE).contains(p))
            .map(|&(name, position)| EdgeParameter {
                name: name.to_string(),
                position,
            })
            .collect()
    }
}

/// "Near an edge": within this share of the range of one of its ends.
const EDGE: f64 = 0.1;

/// How many plants the report calls the worst.
pub const WORST_PLANTS: usize = 5;

/// The share of plants on which one claim holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClaimShare {
    pub claim: String,
    pub trajectory: String,
    pub required: bool,
    pub plants_judged: usize,
    pub plants_holding: usize,
    pub share: f64,
}

/// The sweep's whole result (`frsba sweep --json`).
#[derive(Debug, Clone, Serialize)]
pub struct SweepReport {
    /// When the sweep ran (the caller's timestamp, as in the model files).
    pub created: String,
    pub options: SweepOptions,
    pub plants_completed: usize,
    pub plants_unreachable: usize,
    pub plants_failed: usize,
    /// Over the completed plants.
    pub claim_shares: Vec<ClaimShare>,
    /// Completed plants on which every required claim holds.
    pub plants_all_required_hold: usize,
    /// Numbers of the worst completed plants, the worst first.
    pub worst: Vec<u64>,
    pub plants: Vec<PlantResult>,
    pub wall_s: f64,
}

/// Progress of a sweep (a terminal line, or nothing).
pub trait SweepProgress: Sync {
    fn plant_done(&self, done: usize, total: usize);
}

impl SweepProgress for Quiet {
    fn plant_done(&self, _done: usize, _total: usize) {}
}

/// `plant-07.toml` for plant number 7 of `count` (at least two digits).
pub fn plant_file_name(number: u64, count: u64) -> String {
    let width = count.to_string().len().max(2);
    format!("plant-{number:0width$}.toml")
}

/// Draw the family of `options` around `base` (plant numbers 1..=plants).
pub fn draw(base: &PlantConfig, options: &SweepOptions) -> Result<Vec<DrawnPlant>, StudyError> {
    (0..options.plants)
        .map(|i| Ok(draw_plant(base, &options.range, options.seed, i)?))
        .collect()
}

/// The TOML of a drawn plant, with a header saying where it came from.
pub fn plant_toml(
    drawn: &DrawnPlant,
    options: &SweepOptions,
    base: &Path,
) -> Result<String, toml::ser::Error> {
    let body = toml::to_string(&drawn.config)?;
    Ok(format!(
        "# Plant {} of `frsba sweep --plants {} --seed {}`: drawn from {} over the range of\n\
         # docs/sweep.md (stream {} of the seed). Rerun it with\n\
         #   frsba study --plant {}\n\n{body}",
        drawn.index + 1,
        options.plants,
        options.seed,
        base.display(),
        drawn.index,
        plant_file_name(drawn.index + 1, options.plants),
    ))
}

/// Write every plant's TOML into `dir` (created if missing).
pub fn write_plant_files(
    dir: &Path,
    plants: &[DrawnPlant],
    options: &SweepOptions,
    base: &Path,
) -> Result<Vec<PathBuf>, StudyError> {
    crate::report::create_dir(dir)?;
    plants
        .iter()
        .map(|p| {
            let path = dir.join(plant_file_name(p.index + 1, options.plants));
            let io = |source| StudyError::Io {
                path: path.clone(),
                source,
            };
            let text = plant_toml(p, options, base).map_err(|e| io(std::io::Error::other(e)))?;
            frsba_config::private::write(&path, text).map_err(io)?;
            Ok(path)
        })
        .collect()
}

/// How far a claim is from holding on one triple of indexes (module docs).
pub type RatioOf = fn(&Triple) -> f64;

/// The required claims' ratios, by claim text (module docs). A claim that holds has every
/// ratio < 1.
pub const REQUIRED_RATIOS: [(&str, RatioOf); 4] = [
    ("ARC < SMC < PID in L2[e]", |t| {
        (t.arc.l2_e_deg / t.smc.l2_e_deg).max(t.smc.l2_e_deg / t.pid.l2_e_deg)
    }),
    ("ARC < SMC < PID in eM", |t| {
        (t.arc.e_max_deg / t.smc.e_max_deg).max(t.smc.e_max_deg / t.pid.e_max_deg)
    }),
    ("ARC best in L2[qess]", |t| ratio_best(t, |i| i.l2_qess_deg)),
    ("ARC best in qessM", |t| ratio_best(t, |i| i.qess_max_deg)),
];

fn ratio_best(t: &Triple, f: fn(&Indexes) -> Option<f64>) -> f64 {
    let v = |i: &Indexes| f(i).unwrap_or(f64::NAN);
    v(t.arc) / v(t.smc).min(v(t.pid))
}

fn means_of<'a>(table: &'a [TableRow], trajectory: &str) -> Option<Triple<'a>> {
    let find = |kind: ControllerKind| {
        table
            .iter()
            .find(|r| r.controller == kind && r.trajectory == trajectory)
            .map(|r| &r.stats.mean)
    };
    Some(Triple {
        pid: find(ControllerKind::Pid)?,
        smc: find(ControllerKind::Smc)?,
        arc: find(ControllerKind::Arc)?,
    })
}

/// Every required claim of `r` with its ratio, the worst first.
fn ratios(r: &StudyResult) -> Vec<ClaimRatio> {
    let mut out = Vec::new();
    for c in r.claims.iter().filter(|c| c.required) {
        let Some(t) = means_of(&r.table_iv, &c.trajectory) else {
            continue;
        };
        if let Some((_, f)) = REQUIRED_RATIOS
            .iter()
            .find(|(text, _)| c.claim == format!("{text} on {}", c.trajectory))
        {
            out.push(ClaimRatio {
                claim: c.claim.clone(),
                trajectory: c.trajectory.clone(),
                ratio: f(&t),
            });
        }
    }
    out.sort_by(|a, b| b.ratio.total_cmp(&a.ratio));
    out
}

/// What a plant's study result says, kept for the report (the seeds and their logs are not).
fn completed(r: &StudyResult) -> CompletedPlant {
    let ids = || r.seeds.iter().map(|s| &s.identification);
    let estimate_mean = [0, 1, 2].map(|j| {
        ids()
            .map(|i| {
                [
                    i.estimate.a0.value,
                    i.estimate.a1.value,
                    i.estimate.b0.value,
                ][j]
            })
            .sum::<f64>()
            / r.seeds.len().max(1) as f64
    });
    CompletedPlant {
        reach: r.reach.clone(),
        seeds_ok: r.seeds.len(),
        seed_failures: r.failures.clone(),
        fits: PlantFits {
            data1_validation_pct: MeanMin::of(ids().map(|i| i.fit_data1_validation_pct)),
            data2_pct: MeanMin::of(ids().map(|i| i.fit_data2_pct)),
            estimate_mean,
            seeds_with_warnings: ids().filter(|i| !i.warnings().is_empty()).count(),
        },
        claims: r.claims.clone(),
        table_iv: r.table_iv.clone(),
        required_claims: r.claims.iter().filter(|c| c.required).count(),
        required_failed: r.claims.iter().filter(|c| c.required && !c.holds).count(),
        ratios: ratios(r),
        relay_ku_pct_per_deg: r.tuning.result.ku,
        relay_tu_s: r.tuning.result.tu_s,
        valve_kv: r.bench.compensation.kv.mean,
        valve_udz: r.bench.compensation.udz.mean,
    }
}

fn failed(stage: &str, e: &StudyError) -> PlantOutcome {
    PlantOutcome::Failed {
        stage: stage.to_string(),
        error: error_chain(e),
        seed_failures: Vec::new(),
    }
}

/// The study on one plant (module docs, steps 1–3), every seed on this thread.
pub fn study_plant(
    configs: &ConfigSet,
    seeds: u32,
    created: &str,
) -> Result<PlantOutcome, StudyError> {
    let bench = match valve_bench_of(configs) {
        Ok(b) => b,
        Err(e) => return Ok(failed("valve bench", &e)),
    };
    let seed = configs.study.comparison.first_seed;
    let mut runner = InProcess::new(configs.plant.clone());
    let trajectories = comparison_trajectories(configs);
    let reach = match reach_through(&mut runner, configs, seed, &bench, &trajectories) {
        Ok(r) => r,
        Err(e) => return Ok(failed("reachability staircase", &e)),
    };
    if !reach.all_reachable() {
        return Ok(PlantOutcome::Unreachable { reach });
    }
    let placement = match Placement::for_study(configs, &reach) {
        Ok(p) => p,
        Err(e) => return Ok(failed("excitation placement", &e)),
    };
    let tuning = match runner.relay(configs, seed) {
        Ok(t) => t,
        Err(e) => return Ok(failed("relay tuning", &e)),
    };
    let prelude = Prelude {
        bench,
        reach,
        placement,
        tuning,
    };
    let in_process = |_: usize| -> Result<Box<dyn Runner>, StudyError> {
        Ok(Box::new(InProcess::new(configs.plant.clone())))
    };
    let result = run_seeds(configs, prelude, seeds, 1, created, &Quiet, &in_process)?;
    if result.seeds.is_empty() {
        let first = result.failures.first();
        return Ok(PlantOutcome::Failed {
            stage: first.map_or_else(|| "study".to_string(), |f| f.stage.clone()),
            error: format!(
                "every one of the {} seeds failed; the first: {}",
                result.failures.len(),
                first.map_or("", |f| f.error.as_str())
            ),
            seed_failures: result.failures,
        });
    }
    Ok(PlantOutcome::Completed(Box::new(completed(&result))))
}

/// Draw the family and run the study on every plant (module docs). `base` is the configured
/// set; each plant replaces its plant (and names `plant_dir/<file>` as the plant's path when
/// given). `created` is the caller's timestamp for the model files.
pub fn run_sweep(
    base: &ConfigSet,
    options: &SweepOptions,
    plant_dir: Option<&Path>,
    created: &str,
    progress: &dyn SweepProgress,
) -> Result<SweepReport, StudyError> {
    let started = std::time::Instant::now();
    let drawn = draw(&base.plant, options)?;
    let total = drawn.len();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let threads = options.threads.clamp(1, total.max(1));
    let run_one = |p: &DrawnPlant| -> Result<PlantResult, StudyError> {
        let file = plant_file_name(p.index + 1, options.plants);
        let mut configs = base.clone();
        configs.plant = p.config.clone();
        configs.plant_path = plant_dir.map_or_else(
            || PathBuf::from(format!("sweep seed {} {file}", options.seed)),
            |d| d.join(&file),
        );
        let outcome = study_plant(&configs, options.seeds, created)?;
        Ok(PlantResult {
            number: p.index + 1,
            file,
            params: PlantParams::of(&p.config),
            drawn: p.clone(),
            outcome,
        })
    };
    let per_thread: Vec<Result<Vec<PlantResult>, StudyError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                let (drawn, next, done, run_one) = (&drawn, &next, &done, &run_one);
                scope.spawn(move || {
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(p) = drawn.get(i) else {
                            return Ok(out);
                        };
                        out.push(run_one(p)?);
                        progress.plant_done(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or(Err(StudyError::WorkerPanicked)))
            .collect()
    });
    let mut plants = Vec::with_capacity(total);
    for r in per_thread {
        plants.extend(r?);
    }
    plants.sort_by_key(|p| p.number);
    Ok(summarize(
        created,
        options.clone(),
        plants,
        started.elapsed().as_secs_f64(),
    ))
}

/// The shares, counts and worst plants of `plants` (pure).
pub fn summarize(
    created: &str,
    options: SweepOptions,
    plants: Vec<PlantResult>,
    wall_s: f64,
) -> SweepReport {
    let completed: Vec<(&PlantResult, &CompletedPlant)> = plants
        .iter()
        .filter_map(|p| Some((p, p.completed()?)))
        .collect();
    let mut claim_shares: Vec<ClaimShare> = Vec::new();
    for (_, c) in &completed {
        for claim in &c.claims {
            let i = match claim_shares.iter().position(|s| s.claim == claim.claim) {
                Some(i) => i,
                None => {
                    claim_shares.push(ClaimShare {
                        claim: claim.claim.clone(),
                        trajectory: claim.trajectory.clone(),
                        required: claim.required,
                        plants_judged: 0,
                        plants_holding: 0,
                        share: 0.0,
                    });
                    claim_shares.len() - 1
                }
            };
            claim_shares[i].plants_judged += 1;
            claim_shares[i].plants_holding += usize::from(claim.holds);
        }
    }
    for s in &mut claim_shares {
        s.share = s.plants_holding as f64 / s.plants_judged.max(1) as f64;
    }
    let mut ranked = completed.clone();
    ranked.sort_by(|(pa, a), (pb, b)| {
        b.required_failed
            .cmp(&a.required_failed)
            .then(b.worst_ratio().total_cmp(&a.worst_ratio()))
            .then(pa.number.cmp(&pb.number))
    });
    let worst: Vec<u64> = ranked
        .iter()
        .filter(|(_, c)| c.required_failed > 0)
        .take(WORST_PLANTS)
        .map(|(p, _)| p.number)
        .collect();
    let plants_completed = completed.len();
    let plants_all_required_hold = completed
        .iter()
        .filter(|(_, c)| c.required_failed == 0)
        .count();
    let count = |f: fn(&PlantOutcome) -> bool| plants.iter().filter(|p| f(&p.outcome)).count();
    let plants_unreachable = count(|o| matches!(o, PlantOutcome::Unreachable { .. }));
    let plants_failed = count(|o| matches!(o, PlantOutcome::Failed { .. }));
    SweepReport {
        created: created.to_string(),
        options,
        plants_completed,
        plants_unreachable,
        plants_failed,
        claim_shares,
        plants_all_required_hold,
        worst,
        plants,
        wall_s,
    }
}

/// The report as text (what `frsba sweep` prints).
pub fn sweep_text(r: &SweepReport) -> String {
    let mut s = String::new();
    let o = &r.options;
    let _ = writeln!(
        s,
        "SWEEP  {} plants (family seed {}), {} noise seeds each, range of docs/sweep.md",
        o.plants, o.seed, o.seeds
    );
    let _ = writeln!(
        s,
        "  completed {}, unreachable {} and failed {} (both left out of the shares)",
        r.plants_completed, r.plants_unreachable, r.plants_failed
    );
    let _ = writeln!(
        s,
        "\nCLAIMS  share of the {} completed plants on which each holds (judged on each plant's \
         means over its seeds)",
        r.plants_completed
    );
    for c in &r.claim_shares {
        let _ = writeln!(
            s,
            "  {:>5.1} %  {:>2}/{:<2}  {}{}",
            100.0 * c.share,
            c.plants_holding,
            c.plants_judged,
            c.claim,
            if c.required { "" } else { "  (reported)" }
        );
    }
    let _ = writeln!(
        s,
        "  every required claim holds on {} of {} completed plants",
        r.plants_all_required_hold, r.plants_completed
    );
    let _ = writeln!(
        s,
        "\nFITS  per plant, mean (min) over its seeds: Data 1 held-out half, Data 2; required \
         claims failed; worst ratio"
    );
    for p in &r.plants {
        let line = match &p.outcome {
            PlantOutcome::Completed(c) => format!(
                "{:>6.2} ({:>6.2}) %  {:>6.2} ({:>6.2}) %   {:>2}/{} failed   worst {:.3}{}",
                c.fits.data1_validation_pct.mean,
                c.fits.data1_validation_pct.min,
                c.fits.data2_pct.mean,
                c.fits.data2_pct.min,
                c.required_failed,
                c.required_claims,
                c.worst_ratio(),
                if c.seed_failures.is_empty() {
                    String::new()
                } else {
                    format!(
                        "   {} of {} seeds failed",
                        c.seed_failures.len(),
                        c.seeds_ok + c.seed_failures.len()
                    )
                }
            ),
            PlantOutcome::Unreachable { .. } => "unreachable (not run)".to_string(),
            PlantOutcome::Failed { stage, .. } => format!("failed at {stage}"),
        };
        let _ = writeln!(s, "  {}  {line}", p.name());
    }
    let _ = writeln!(
        s,
        "\nWORST PLANTS  most required claims failed, then the worst ratio (> 1: fails by that \
         factor)"
    );
    if r.worst.is_empty() {
        let _ = writeln!(
            s,
            "  none: every required claim holds on every completed plant"
        );
    }
    for n in &r.worst {
        let Some(p) = r.plants.iter().find(|p| p.number == *n) else {
            continue;
        };
        let Some(c) = p.completed() else { continue };
        let _ = writeln!(
            s,
            "  {}: {} of {} required claims fail; {}",
            p.name(),
            c.required_failed,
            c.required_claims,
            p.params.line()
        );
        let failing: Vec<String> = c
            .ratios
            .iter()
            .filter(|x| x.ratio >= 1.0 || x.ratio.is_nan())
            .take(4)
            .map(|x| format!("{} ({:.3})", x.claim, x.ratio))
            .collect();
        let _ = writeln!(s, "    fails: {}", failing.join("; "));
        let est = &c.fits.estimate_mean;
        let _ = writeln!(
            s,
            "    identification: fits {:.1} / {:.1} % (Data 1 held-out / Data 2), estimate a0 \
             {:.0} a1 {:.1} b0 {:.0} against the truth {:.0} / {:.1} / {:.0}; Ωγ clipped in {} \
             of {} seeds; valve kv {:.3} udz {:.3}; relay Ku {:.2} %/deg Tu {:.3} s",
            c.fits.data1_validation_pct.mean,
            c.fits.data2_pct.mean,
            est[0],
            est[1],
            est[2],
            p.params.a0,
            p.params.a1,
            p.params.b0,
            c.fits.seeds_with_warnings,
            c.seeds_ok,
            c.valve_kv,
            c.valve_udz,
            c.relay_ku_pct_per_deg,
            c.relay_tu_s
        );
        let headroom = c
            .reach
            .trajectories
            .iter()
            .map(|t| t.ceiling_kpa - t.max_pressure_kpa)
            .fold(f64::INFINITY, f64::min);
        let edges: Vec<String> = p
            .edge_parameters()
            .iter()
            .map(|e| {
                format!(
                    "{} {}",
                    e.name,
                    if e.position < 0.5 { "low" } else { "high" }
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "    least pressure headroom {headroom:.1} kPa; near the range's edge: {}",
            if edges.is_empty() {
                "none".to_string()
            } else {
                edges.join(", ")
            }
        );
    }
    let unreachable: Vec<&PlantResult> = r
        .plants
        .iter()
        .filter(|p| matches!(p.outcome, PlantOutcome::Unreachable { .. }))
        .collect();
    let _ = writeln!(
        s,
        "\nUNREACHABLE  {} plants: a trajectory needs more than the rig can hold (not run)",
        unreachable.len()
    );
    for p in unreachable {
        let PlantOutcome::Unreachable { reach } = &p.outcome else {
            continue;
        };
        let _ = writeln!(s, "  {}: {}", p.name(), p.params.line());
        for t in reach.unreachable() {
            let _ = writeln!(s, "    {}", t.message());
        }
    }
    let failed: Vec<&PlantResult> = r
        .plants
        .iter()
        .filter(|p| matches!(p.outcome, PlantOutcome::Failed { .. }))
        .collect();
    let _ = writeln!(s, "\nFAILED  {} plants", failed.len());
    for p in failed {
        let PlantOutcome::Failed { stage, error, .. } = &p.outcome else {
            continue;
        };
        let _ = writeln!(s, "  {}: at {stage}: {error}", p.name());
        let _ = writeln!(s, "    {}", p.params.line());
    }
    let partial: usize = r
        .plants
        .iter()
        .filter_map(PlantResult::completed)
        .map(|c| c.seed_failures.len())
        .sum();
    if partial > 0 {
        let _ = writeln!(
            s,
            "  and {partial} failed seeds on completed plants (listed per plant in the JSON)"
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::claims::{CLAIMS, judge};

    fn required_claim_texts() -> Vec<&'static str> {
        CLAIMS
            .iter()
            .filter(|c| c.required)
            .map(|c| c.text)
            .collect()
    }

    fn configs() -> ConfigSet {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        ConfigSet::load(&dir, None).unwrap()
    }

    fn options(plants: u64, threads: usize) -> SweepOptions {
        SweepOptions {
            plants,
            seed: 1,
            seeds: 2,
            threads,
            range: FamilyRange::default(),
        }
    }

    fn indexes(l2: f64, em: f64, qess: f64) -> Indexes {
        Indexes {
            l2_e_deg: l2,
            e_max_deg: em,
            l2_u_pct: [10.0, 10.0],
            c_u: [0.1, 0.1],
            l2_qess_deg: Some(qess),
            qess_max_deg: Some(2.0 * qess),
            samples: 100,
            qess_samples: 10,
        }
    }

    #[test]
    fn the_ratios_name_the_required_claims_and_agree_with_them() {
        let names: Vec<&str> = REQUIRED_RATIOS.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, required_claim_texts());
        // ARC 0.5, SMC 1, PID 2: every ratio 0.5, every claim holds.
        let (pid, smc, arc) = (
            indexes(2.0, 4.0, 2.0),
            indexes(1.0, 2.0, 1.0),
            indexes(0.5, 1.0, 0.5),
        );
        let t = Triple {
            pid: &pid,
            smc: &smc,
            arc: &arc,
        };
        for (_, f) in REQUIRED_RATIOS {
            assert_eq!(f(&t), 0.5);
        }
        // SMC worse than PID by 1.5 in L2[e]: that ratio is 1.5 and the claim fails.
        let bad_smc = indexes(3.0, 2.0, 1.0);
        let t = Triple {
            pid: &pid,
            smc: &bad_smc,
            arc: &arc,
        };
        assert_eq!(REQUIRED_RATIOS[0].1(&t), 1.5);
        let judged = judge("T1", true, &t, &[]);
        for (text, f) in REQUIRED_RATIOS {
            let c = judged
                .iter()
                .find(|c| c.claim == format!("{text} on T1"))
                .unwrap();
            assert_eq!(c.holds, f(&t) < 1.0, "{text}");
        }
    }

    #[test]
    fn plant_files_are_named_by_number_and_load_back_as_drawn() {
        assert_eq!(plant_file_name(7, 50), "plant-07.toml");
        assert_eq!(plant_file_name(7, 120), "plant-007.toml");
        let c = configs();
        let o = options(3, 1);
        let drawn = draw(&c.plant, &o).unwrap();
        let dir = std::env::temp_dir().join(format!("frsba-sweep-{}", std::process::id()));
        let paths = write_plant_files(&dir, &drawn, &o, Path::new("config/plant.toml")).unwrap();
        for (p, path) in drawn.iter().zip(&paths) {
            let back = PlantConfig::load(path).unwrap();
            assert_eq!(back, p.config, "{}", path.display());
            let text = std::fs::read_to_string(path).unwrap();
            assert!(text.contains("frsba study --plant plant-0"), "{text}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The whole sweep on three plants, 2 seeds each: every plant is accounted for once, in
    /// plant order, the shares count the completed ones, and one thread gives the numbers two
    /// give.
    #[test]
    fn a_small_sweep_accounts_for_every_plant_whatever_the_thread_count() {
        let c = configs();
        let one = run_sweep(&c, &options(3, 1), None, "test", &Quiet).unwrap();
        let two = run_sweep(&c, &options(3, 2), None, "test", &Quiet).unwrap();
        assert_eq!(one.plants, two.plants);
        assert_eq!(one.claim_shares, two.claim_shares);
        let numbers: Vec<u64> = one.plants.iter().map(|p| p.number).collect();
        assert_eq!(numbers, [1, 2, 3]);
        assert_eq!(
            one.plants_completed + one.plants_unreachable + one.plants_failed,
            3
        );
        for s in &one.claim_shares {
            assert_eq!(s.plants_judged, one.plants_completed, "{}", s.claim);
            assert!((0.0..=1.0).contains(&s.share));
        }
        for p in &one.plants {
            match &p.outcome {
                PlantOutcome::Completed(c) => {
                    assert_eq!(c.seeds_ok + c.seed_failures.len(), 2);
                    assert_eq!(c.required_claims, 12);
                    assert_eq!(c.ratios.len(), 12);
                    let failed = c.claims.iter().filter(|x| x.required && !x.holds).count();
                    assert_eq!(c.required_failed, failed);
                    assert!(c.fits.data1_validation_pct.min <= c.fits.data1_validation_pct.mean);
                }
                PlantOutcome::Unreachable { reach } => assert!(!reach.all_reachable()),
                PlantOutcome::Failed { stage, error, .. } => {
                    assert!(!stage.is_empty() && !error.is_empty());
                }
            }
        }
        let text = sweep_text(&one);
        for p in &one.plants {
            assert!(text.contains(p.name()), "{} missing", p.name());
        }
        let v = serde_json::to_value(&one).unwrap();
        assert_eq!(v["plants"].as_array().unwrap().len(), 3);
        assert!(v["plants"][0]["outcome"]["status"].is_string());
    }

    #[test]
    fn summarize_ranks_by_claims_failed_then_worst_ratio_and_leaves_out_the_rest() {
        let c = configs();
        let drawn = draw(&c.plant, &options(4, 1)).unwrap();
        let claim = |text: &str, holds: bool| ClaimResult {
            claim: format!("{text} on T1"),
            trajectory: "T1".into(),
            required: true,
            holds,
            share_of_runs: 0.0,
        };
        let reach = ReachReport {
            map: crate::reach::StaticMap {
                points: Vec::new(),
                supply_kpa: 250.0,
                unreached_level_kpa: None,
            },
            pressure_limit_kpa: 150.0,
            trajectories: Vec::new(),
        };
        let plant = |n: usize, failed: usize, worst: f64| {
            let claims = vec![claim("A", failed < 1), claim("B", failed < 2)];
            PlantResult {
                number: n as u64 + 1,
                file: plant_file_name(n as u64 + 1, 4),
                params: PlantParams::of(&drawn[n].config),
                drawn: drawn[n].clone(),
                outcome: PlantOutcome::Completed(Box::new(CompletedPlant {
                    reach: reach.clone(),
                    seeds_ok: 2,
                    seed_failures: Vec::new(),
                    fits: PlantFits {
                        data1_validation_pct: MeanMin {
                            mean: 90.0,
                            min: 89.0,
                        },
                        data2_pct: MeanMin {
                            mean: 90.0,
                            min: 89.0,
                        },
                        estimate_mean: [400.0, 28.0, 360.0],
                        seeds_with_warnings: 0,
                    },
                    required_claims: claims.len(),
                    required_failed: failed,
                    claims,
                    table_iv: Vec::new(),
                    ratios: vec![ClaimRatio {
                        claim: "A on T1".into(),
                        trajectory: "T1".into(),
                        ratio: worst,
                    }],
                    relay_ku_pct_per_deg: 13.0,
                    relay_tu_s: 0.4,
                    valve_kv: 1.0,
                    valve_udz: 0.09,
                })),
            }
        };
        let mut unreachable = plant(3, 0, 0.5);
        unreachable.outcome = PlantOutcome::Unreachable {
            reach: reach.clone(),
        };
        let plants = vec![
            plant(0, 1, 1.2),
            plant(1, 1, 1.8),
            plant(2, 0, 0.7),
            unreachable,
        ];
        let r = summarize("test", options(4, 1), plants, 0.0);
        assert_eq!((r.plants_completed, r.plants_unreachable), (3, 1));
        assert_eq!(r.worst, [2, 1], "same count failed: the larger ratio first");
        assert_eq!(r.plants_all_required_hold, 1);
        let a = r
            .claim_shares
            .iter()
            .find(|s| s.claim == "A on T1")
            .unwrap();
        assert_eq!((a.plants_holding, a.plants_judged), (1, 3));
        let b = r
            .claim_shares
            .iter()
            .find(|s| s.claim == "B on T1")
            .unwrap();
        assert_eq!((b.plants_holding, b.plants_judged), (3, 3));
    }
}
