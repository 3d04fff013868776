//! The identification protocol of the paper on the rig (SPEC §4–5), from what its sensors
//! measure and what the data sheets say — never from the plant's configuration:
//!
//! 1. valve bench: for each valve, start pressure and duty of a grid, a fixed-duty run through
//!    the runner ([`Runner::bench_run`]); from the measured chamber and supply pressure, κ·v(u)
//!    per run, κ = R·T·Cf·Av/(Sp·V) per valve with its interval, v(u) → kv, udz, u_min, u_sat
//!    with their spread over the conditions (paper Fig. 4);
//! 2. Data 1 and Data 2: placed over the pressures the trajectories need
//!    ([`crate::placement`], from the reachability staircase's measured static map), the inner
//!    pressure loop (built on the bench's valve model) tracks a
//!    crest-factor-minimized multi-sine; measured Pv and θ are logged;
//! 3. SRIVC (+ output-error refinement) on Data 1's first 60 s, validation on its second 60 s
//!    and on Data 2, window estimates for the bounds Ωγ;
//! 4. the model file and the controller's [`ControllerModel`].

use frsba_control::{BenchRun, BenchRunConfig, ControlOutput, ControllerModel, PressureLoop};
use frsba_ident::{
    DataRanges, FlowRun, Identified, KappaEstimate, ModelFile, NamedFit, ParamBounds,
    PneumaticEntry, RunRate, Valve, ValveCompensation, ValveCurve, combine_conditions,
    combine_kappa, condition_curve, fit_valve_curve_with, identify, identify_windows, run_rate,
};
use frsba_plant::PlantConfig;
use frsba_sensor::{Measurement, SensorSheet};
use frsba_signal::Multisine;
use frsba_stages::ControllerStage;

use crate::StudyError;
use crate::closed_loop::{LogRow, excite, sample_count};
use crate::config::{ConfigSet, ExcitationConfig};
use crate::placement::{Placement, PlacementSource};
use crate::rig::SimulatedRig;
use crate::runner::{InProcess, Runner};

/// One pressure condition of one valve on the bench.
#[derive(Debug, Clone)]
pub struct BenchCurve {
    /// 0 = charging valve, 1 = exhaust valve.
    pub valve: usize,
    /// The runs' start pressure (study.toml `valve_bench.conditions_kpa`), kPa.
    pub chamber_kpa: f64,
    /// (commanded duty u, virtual duty v = κ·v(u)/κ) of every run, from measured pressure.
    pub points: Vec<(f64, f64)>,
    /// Every run's estimate, in duty order.
    pub rates: Vec<(f64, RunRate)>,
    /// The full-open run: κ of this condition.
    pub full_open: RunRate,
    pub fit: ValveCurve,
}

/// κ of both valves (docs/model.md §2.5): what the pressure alone identifies of Cf·Av and V.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PneumaticBench {
    pub charge: KappaEstimate,
    pub exhaust: KappaEstimate,
    /// The temperature φ was evaluated at (study.toml `prior.temperature_k`); whoever uses κ
    /// evaluates φ at the same.
    pub temperature_k: f64,
}

/// The valve-compensation experiment's result.
#[derive(Debug, Clone)]
pub struct ValveBench {
    pub curves: Vec<BenchCurve>,
    /// kv, udz, u_min, u_sat: mean and spread over every valve and condition.
    pub compensation: ValveCompensation,
    /// κ of each valve with its interval.
    pub pneumatic: PneumaticBench,
}

fn ident_error(stage: &'static str) -> impl Fn(frsba_ident::IdentError) -> StudyError {
    move |source| StudyError::Ident { stage, source }
}

/// What one bench run measured: the chamber and supply readings from the run's first sample
/// (on a carrier edge, the duty's first) to its last.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BenchRecord {
    pub chamber_kpa: Vec<f64>,
    pub supply_kpa: Vec<f64>,
}

/// The settings of the bench run of `valve` from `start_kpa` at `duty` (study.toml
/// `[valve_bench]`, `[timing]`).
pub fn bench_run_config(
    configs: &ConfigSet,
    valve: usize,
    start_kpa: f64,
    duty: f64,
) -> Result<BenchRunConfig, StudyError> {
    let study = &configs.study;
    let bench = &study.valve_bench;
    let hz = study.timing.sample_hz;
    let (period_samples, block_periods) =
        study
            .timing
            .edge_alignment()
            .ok_or(StudyError::BenchAlignment {
                sample_hz: hz,
                carrier_hz: study.timing.carrier_hz,
            })?;
    Ok(BenchRunConfig {
        valve,
        start_kpa,
        duty,
        hold_samples: sample_count(bench.hold_s, hz) as u64,
        period_samples,
        span_kpa: bench.span_kpa,
        max_blocks: u64::from(bench.measure_periods) / block_periods,
        reach_timeout_samples: sample_count(bench.reach_timeout_s, hz) as u64,
    })
}

/// A bench run's record collected sample by sample from the measurements of its samples 0,
/// 1, … — what the in-process run ([`bench_run_on`]) and the orchestrator (the bench episode
/// over the pipeline) both use, so both give the same record.
#[derive(Debug, Clone, Default)]
pub struct BenchCollector {
    chamber: Vec<f64>,
    supply: Vec<f64>,
}

impl BenchCollector {
    /// The measurement of the run's next sample.
    pub fn push(&mut self, m: &Measurement) {
        self.chamber.push(m.chamber_kpa);
        self.supply.push(m.supply_kpa);
    }

    /// Samples collected so far.
    pub fn len(&self) -> usize {
        self.chamber.len()
    }

    pub fn is_empty(&self) -> bool {
        self.chamber.is_empty()
    }

    /// Once `run` (stepped on the same samples) is over: its record, or why it has none (the
    /// start pressure not reached within its timeout). None while it runs.
    pub fn record(
        &self,
        run: &BenchRun,
        sample_hz: f64,
    ) -> Option<Result<BenchRecord, StudyError>> {
        if !run.is_done() {
            return None;
        }
        let cfg = run.config();
        let Some((first, last)) = run.record() else {
            return Some(Err(StudyError::BenchReach {
                valve: cfg.valve,
                start_kpa: cfg.start_kpa,
                timeout_s: cfg.reach_timeout_samples as f64 / sample_hz,
            }));
        };
        let span = first as usize..=last as usize;
        Some(
            match (self.chamber.get(span.clone()), self.supply.get(span)) {
                (Some(chamber), Some(supply)) => Ok(BenchRecord {
                    chamber_kpa: chamber.to_vec(),
                    supply_kpa: supply.to_vec(),
                }),
                _ => Err(StudyError::BenchShort {
                    last,
                    samples: self.chamber.len(),
                }),
            },
        )
    }
}

/// A bench run followed from outside the process that runs it: a replica of the run, stepped
/// on the same measured chamber pressure, says what the run commands and when it is over, and a
/// [`BenchCollector`] keeps its record. The orchestrator follows a bench episode with it live,
/// `frsba identify --input` a recorded one; both give the record [`bench_run_on`] gives.
#[derive(Debug, Clone)]
pub struct BenchFollower {
    replica: BenchRun,
    collector: BenchCollector,
    sample_hz: f64,
}

impl BenchFollower {
    pub fn new(run: &BenchRunConfig, sample_hz: f64) -> Result<Self, StudyError> {
        Ok(Self {
            replica: BenchRun::new(*run)?,
            collector: BenchCollector::default(),
            sample_hz,
        })
    }

    /// The measurement of the run's sample `k` (0, 1, … in order): what the run commands at it.
    pub fn push(&mut self, k: u64, m: &Measurement) -> ControlOutput {
        let out = self.replica.step(k, m.chamber_kpa);
        self.collector.push(m);
        out
    }

    /// The run's record once it is over (see [`BenchCollector::record`]); None while it runs.
    pub fn record(&self) -> Option<Result<BenchRecord, StudyError>> {
        self.collector.record(&self.replica, self.sample_hz)
    }
}

/// The most samples a bench run can take: the reach timeout, the hold and the wait for a
/// carrier edge, and every block of the run (the length of its episode).
pub fn bench_run_samples(run: &BenchRunConfig) -> u64 {
    run.reach_timeout_samples
        + run.hold_samples
        + run.period_samples
        + run.max_blocks * run.period_samples
        + 1
}

/// One bench run on a fresh in-process rig of `plant` (what [`InProcess`] runs).
pub fn bench_run_on(
    configs: &ConfigSet,
    plant: &PlantConfig,
    run: &BenchRunConfig,
) -> Result<BenchRecord, StudyError> {
    let mut rig = SimulatedRig::of(plant, configs)?;
    let mut stage = ControllerStage::bench(BenchRun::new(*run)?, configs);
    let mut collector = BenchCollector::default();
    loop {
        collector.push(&rig.period(&mut stage).measurement);
        let Some(bench) = stage.bench_run() else {
            return Err(StudyError::BenchNoRun);
        };
        if let Some(record) = collector.record(bench, configs.study.timing.sample_hz) {
            return record;
        }
    }
}

/// The noise seed of run `index` of a bench on `seed`: every run draws fresh sensor noise, as
/// on a bench that runs on (`seed`·2²⁰ + index + 1).
pub fn bench_seed(seed: u64, index: usize) -> u64 {
    seed.wrapping_mul(1 << 20).wrapping_add(index as u64 + 1)
}

/// [`valve_bench`] in process on the configured plant (`configs.plant`) with the first seed of
/// the comparison.
pub fn valve_bench_of(configs: &ConfigSet) -> Result<ValveBench, StudyError> {
    valve_bench(
        &mut InProcess::new(configs.plant.clone()),
        configs,
        configs.study.comparison.first_seed,
    )
}

/// The valve bench through `runner` (SPEC §2.4, §5; docs/model.md §2.5): for both valves, every
/// condition and every duty of the grid a run, from its measured pressures κ·v(u); per
/// condition v(u) = κ·v(u)/κ and Eq. 8's fit; κ per valve over the conditions.
pub fn valve_bench(
    runner: &mut dyn Runner,
    configs: &ConfigSet,
    seed: u64,
) -> Result<ValveBench, StudyError> {
    let study = &configs.study;
    let bench = &study.valve_bench;
    let ts = study.timing.sample_time_s();
    let temperature_k = study.prior.temperature_k;
    let grid = (1.0 / bench.duty_step).round() as usize;
    let mut curves = Vec::new();
    let mut index = 0;
    for valve in 0..2 {
        let which = Valve::from_index(valve).ok_or(StudyError::BenchNoRun)?;
        for &chamber_kpa in &bench.conditions_kpa {
            let mut rates = Vec::with_capacity(grid + 1);
            for i in 0..=grid {
                let u = (i as f64 * bench.duty_step).min(1.0);
                let run = bench_run_config(configs, valve, chamber_kpa, u)?;
                let record = runner.bench_run(configs, bench_seed(seed, index), &run)?;
                index += 1;
                let rate = run_rate(
                    &FlowRun {
                        valve: which,
                        chamber_kpa: &record.chamber_kpa,
                        supply_kpa: &record.supply_kpa,
                    },
                    ts,
                    run.period_samples as usize,
                    temperature_k,
                )
                .map_err(ident_error("valve bench"))?;
                rates.push((u, rate));
            }
            let curve = condition_curve(&rates).map_err(ident_error("valve bench"))?;
            let fit = fit_valve_curve_with(&curve.points, &configs.ident.valve_fit)
                .map_err(ident_error("valve bench"))?;
            curves.push(BenchCurve {
                valve,
                chamber_kpa,
                points: curve.points,
                rates,
                full_open: curve.full_open,
                fit,
            });
        }
    }
    let fits: Vec<ValveCurve> = curves.iter().map(|c| c.fit).collect();
    let compensation = combine_conditions(&fits).map_err(ident_error("valve bench"))?;
    let sigmas = configs.ident.pneumatic.interval_sigmas;
    let kappa = |valve: usize| {
        let runs: Vec<RunRate> = curves
            .iter()
            .filter(|c| c.valve == valve)
            .map(|c| c.full_open)
            .collect();
        combine_kappa(&runs, sigmas).map_err(ident_error("valve bench"))
    };
    let pneumatic = PneumaticBench {
        charge: kappa(0)?,
        exhaust: kappa(1)?,
        temperature_k,
    };
    Ok(ValveBench {
        curves,
        compensation,
        pneumatic,
    })
}

/// The bench's κ of both valves as the model file's `[pneumatic]`.
pub fn pneumatic_entry(bench: &ValveBench) -> PneumaticEntry {
    let p = &bench.pneumatic;
    PneumaticEntry {
        temperature_k: p.temperature_k,
        charge_kappa_kpa_m2_kg: (&p.charge).into(),
        exhaust_kappa_kpa_m2_kg: (&p.exhaust).into(),
    }
}

/// The model the pressure loop uses before anything else is identified: the valve bench's
/// (docs/model.md §2.2). γ4 = kv·κ/κ̂ with kv's mean and bounds times κ's relative interval,
/// γ5 = γ4·udz with udz's spread, κ̂ of each valve, the minimum pulse. The loop reads nothing
/// else (its regressor is zero on γ1..γ3), so γ1..γ3 are 0: not known yet, and an ARC cannot
/// be built on this model (its validation wants γ3min > 0).
pub fn prior_model(bench: &ValveBench) -> ControllerModel {
    let valve = &bench.compensation;
    let pneumatic = pneumatic_entry(bench);
    let [low, high] = pneumatic.relative_bounds();
    let udz = valve.udz.mean.max(0.0);
    let gamma4 = [low * valve.kv.min, valve.kv.mean, high * valve.kv.max];
    let udz_range = [valve.udz.min.max(0.0), udz, valve.udz.max.max(udz)];
    let u_min = valve.u_min.max.max(udz);
    ControllerModel {
        gamma_nominal: [0.0, 0.0, 0.0, gamma4[1], gamma4[1] * udz_range[1]],
        gamma_min: [0.0, 0.0, 0.0, gamma4[0], gamma4[0] * udz_range[0]],
        gamma_max: [0.0, 0.0, 0.0, gamma4[2], gamma4[2] * udz_range[2]],
        offset_deg: 0.0,
        udz,
        u_min,
        u_sat: valve.u_sat.mean.max(u_min),
        charge_kappa_kpa_m2_kg: pneumatic.charge_kappa_kpa_m2_kg.nominal,
        exhaust_kappa_kpa_m2_kg: pneumatic.exhaust_kappa_kpa_m2_kg.nominal,
        temperature_k: pneumatic.temperature_k,
    }
}

/// The controller's model from a model file: nominal γ, Ωγ, the offset, the valve
/// compensation and the valves' gains κ̂. The minimum pulse is the largest u_min seen on the
/// bench, so a pulse the controller commands opens the valve under every condition.
pub fn controller_model(file: &ModelFile) -> ControllerModel {
    let valve = &file.valve;
    let pneumatic = &file.pneumatic;
    let u_min = valve.u_min.max.max(valve.udz.nominal);
    ControllerModel {
        gamma_nominal: file.gamma_nominal(),
        gamma_min: file.gamma_min(),
        gamma_max: file.gamma_max(),
        offset_deg: file.transfer_function.offset_deg.value,
        udz: valve.udz.nominal,
        u_min,
        u_sat: valve.u_sat.nominal.max(u_min),
        charge_kappa_kpa_m2_kg: pneumatic.charge_kappa_kpa_m2_kg.nominal,
        exhaust_kappa_kpa_m2_kg: pneumatic.exhaust_kappa_kpa_m2_kg.nominal,
        temperature_k: pneumatic.temperature_k,
    }
}

/// One excitation data set: the designed signal and the logged run.
#[derive(Debug, Clone)]
pub struct Excitation {
    pub signal: Multisine,
    pub log: Vec<LogRow>,
}

impl Excitation {
    pub fn pressure_kpa(&self) -> Vec<f64> {
        self.log.iter().map(|r| r.pressure_kpa).collect()
    }

    pub fn angle_deg(&self) -> Vec<f64> {
        self.log.iter().map(|r| r.angle_deg).collect()
    }

    /// RMS of the pressure-tracking error, kPa.
    pub fn tracking_rms_kpa(&self) -> f64 {
        let n = self.log.len().max(1) as f64;
        (self
            .log
            .iter()
            .map(|r| (r.pressure_kpa - r.desired_pressure_kpa).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    }
}

/// Seconds the pressure loop holds the multi-sine's initial value before the record starts, so
/// the record does not begin with the charge from atmosphere.
pub const PRECHARGE_S: f64 = 2.0;

/// Run the inner pressure loop on a fresh rig tracking `data`'s multi-sine.
pub fn excitation_run(
    configs: &ConfigSet,
    plant: &PlantConfig,
    model: &ControllerModel,
    data: &ExcitationConfig,
) -> Result<Excitation, StudyError> {
    let timing = &configs.study.timing;
    let signal = Multisine::design(&data.signal)?;
    let mut rig = SimulatedRig::of(plant, configs)?;
    let pressure_loop = PressureLoop::new(
        configs.control.pressure_loop.clone(),
        model.clone(),
        timing.sample_time_s(),
    )?;
    let log = excite(
        &mut rig,
        pressure_loop,
        signal.clone(),
        PRECHARGE_S,
        data.duration_s,
        configs,
    );
    Ok(Excitation { signal, log })
}

/// Everything the identification produced.
#[derive(Debug, Clone)]
pub struct Identification {
    /// The pressure range of Data 1 and Data 2 and where it came from.
    pub placement: Placement,
    pub data1: Excitation,
    pub data2: Excitation,
    /// The estimate on Data 1's first `estimation_s`.
    pub estimate: Identified,
    pub fit_data1_validation_pct: f64,
    pub fit_data2_pct: f64,
    /// The nominal model's simulated output over all of Data 1 and Data 2 (for Fig. 3).
    pub simulated_data1: Vec<f64>,
    pub simulated_data2: Vec<f64>,
    /// Window estimates that widened Ωγ (failed windows are counted, not used).
    pub windows: Vec<Identified>,
    pub failed_windows: usize,
    pub model_file: ModelFile,
    pub model: ControllerModel,
}

impl Identification {
    /// What the identification changed to keep Ωγ physical, with the settings that led there
    /// (recorded in the model file's `meta.warnings`; callers print them).
    pub fn warnings(&self) -> &[String] {
        &self.model_file.meta.warnings
    }

    /// One line: the nominal parameters and the two fits (what ident and `frsba identify
    /// --input REC` print).
    pub fn summary(&self) -> String {
        let e = &self.estimate;
        format!(
            "a0 {:.2} a1 {:.3} b0 {:.2} d {:.3}; fit Data 1 validation {:.2} %, Data 2 {:.2} %",
            e.a0.value,
            e.a1.value,
            e.b0.value,
            e.offset.value,
            self.fit_data1_validation_pct,
            self.fit_data2_pct
        )
    }
}

/// Samples the angle reading lags the pressure reading, from the sensors' data sheet.
pub fn output_lag(sensors: &SensorSheet) -> usize {
    sensors.angle_lag_samples()
}

/// Pair `u[k]` with `y[k + lag]`: the output sensor's extra latency removed.
pub fn aligned(mut u: Vec<f64>, mut y: Vec<f64>, lag: usize) -> (Vec<f64>, Vec<f64>) {
    let n = u.len().min(y.len()).saturating_sub(lag);
    u.truncate(n);
    y.drain(..lag.min(y.len()));
    y.truncate(n);
    (u, y)
}

/// Window estimates fitting worse than this are not used for the bounds.
pub const MIN_WINDOW_FIT_PCT: f64 = 50.0;

fn plausible(id: &Identified) -> bool {
    let m = &id.model;
    m.is_stable() && m.b0 > 0.0 && id.fit_pct >= MIN_WINDOW_FIT_PCT
}

/// The settings that set the width of the estimate's intervals, as a model-file warning names
/// them when an interval end is left out of Ωγ: the multiplier k of ±kσ, and what σ grows with
/// (a shorter estimation record, a longer lag window, a weaker or slower excitation).
fn interval_settings(configs: &ConfigSet, placement: &Placement) -> String {
    let (srivc, study) = (&configs.ident.srivc, &configs.study);
    let signal = &study.data1.signal;
    let [min, max] = placement.data1_kpa;
    let range = match placement.source {
        PlacementSource::Fixed => {
            format!("study.toml data1.signal min = {min} kPa, max = {max} kPa")
        }
        source => format!(
            "Data 1 over {min:.1}–{max:.1} kPa ({}, study.toml excitation_placement)",
            source.label()
        ),
    };
    format!(
        "the interval is ±k·σ with ident.toml srivc.interval_sigmas = k = {}; σ grows as the \
         estimation record shortens or excites less: study.toml estimation_s = {} s less \
         ident.toml srivc.discard_s = {} s, srivc.nw_lag_s = {} s, {range}, data1.signal \
         f0_hz = {}",
        srivc.interval_sigmas, study.estimation_s, srivc.discard_s, srivc.nw_lag_s, signal.f0_hz
    )
}

/// Identify `plant` in process (a [`crate::runner::InProcess`] runner of it, on its noise
/// seed): the staircase and the excitation's placement ([`crate::placement::measure`]), Data
/// 1/Data 2 with the pressure loop, SRIVC, the model file.
pub fn identify_plant(
    configs: &ConfigSet,
    plant: &PlantConfig,
    bench: &ValveBench,
    created: &str,
) -> Result<Identification, StudyError> {
    let mut runner = crate::runner::InProcess::new(plant.clone());
    let seed = plant.noise.seed;
    let (_, placement) = crate::placement::measure(&mut runner, configs, seed, bench)?;
    identify_plant_with(&mut runner, configs, seed, bench, &placement, created)
}

/// Identify the plant of `runner` (the hardware; `seed` is the noise seed of the simulated
/// sensors): Data 1/Data 2 with the pressure loop over `placement`'s ranges, SRIVC, the model
/// file.
pub fn identify_plant_with(
    runner: &mut dyn crate::runner::Runner,
    configs: &ConfigSet,
    seed: u64,
    bench: &ValveBench,
    placement: &Placement,
    created: &str,
) -> Result<Identification, StudyError> {
    let study = &configs.study;
    let ts = study.timing.sample_time_s();
    let opts = &configs.ident.srivc;
    let prior = prior_model(bench);
    let data1 = runner.excite(configs, seed, &prior, &placement.data1(configs))?;
    let data2 = runner.excite(configs, seed, &prior, &placement.data2(configs))?;
    // The inclinometer reports the angle `latency` samples late relative to the pressure
    // sensor (a known property of the sensors, in their data sheet): align the records so the
    // model is identified between simultaneous pressure and angle.
    let latency = output_lag(&configs.sensors);
    let (u1, y1) = aligned(data1.pressure_kpa(), data1.angle_deg(), latency);
    let (u2, y2) = aligned(data2.pressure_kpa(), data2.angle_deg(), latency);
    let n_est = sample_count(study.estimation_s, study.timing.sample_hz).min(u1.len());
    let estimate = identify(&u1[..n_est], &y1[..n_est], ts, opts).map_err(ident_error("Data 1"))?;
    let model = estimate.model;
    let simulated_data1 = estimate.simulate(&u1, ts);
    let simulated_data2 = estimate.simulate(&u2, ts);
    let fit = |y: &[f64], yhat: &[f64]| {
        frsba_ident::fit_pct(y, yhat).map_err(ident_error("validation fit"))
    };
    let fit_data1_validation_pct = fit(&y1[n_est..], &simulated_data1[n_est..])?;
    let fit_data2_pct = fit(&y2, &simulated_data2)?;

    // Segments of Data 1 and the whole of Data 2 (the other band). A short window of the
    // [0, 0.5] Hz band barely separates a0 from b0 (it is far below ωn), so Data 2 is not split.
    // An estimate that is not a plausible actuator (a parameter ≤ 0, or a fit below
    // MIN_WINDOW_FIT_PCT) is counted as failed and not used.
    let mut windows = Vec::new();
    let mut failed_windows = 0;
    for result in identify_windows(&u1, &y1, ts, study.prior.bound_windows, opts)
        .into_iter()
        .chain(std::iter::once(identify(&u2, &y2, ts, opts)))
    {
        match result {
            Ok(w) if plausible(&w) => windows.push(w),
            _ => failed_windows += 1,
        }
    }
    // SPEC §5: Ωγ is the union of the estimate's ±3σ interval (added by the model file, which
    // leaves out an end at or below zero) and the point estimates of the segments (their own
    // intervals are wide on short windows and would admit γ ≤ 0).
    let mut bounds = ParamBounds::point(&model);
    for w in &windows {
        bounds.include_model(&w.model);
    }
    let ranges = DataRanges::from_records(&u1, &y1)
        .ok_or(StudyError::NonFiniteSample { record: "Data 1" })?;
    let model_file = ModelFile::from_identification(
        created,
        &format!(
            "simulated plant {} (noise seed {}): Data 1 {} s [0, {}] Hz {:.1}–{:.1} kPa, Data 2 \
             {} s [0, {}] Hz {:.1}–{:.1} kPa ({})",
            configs.plant_path.display(),
            seed,
            study.data1.duration_s,
            study.data1.signal.band_hz[1],
            placement.data1_kpa[0],
            placement.data1_kpa[1],
            study.data2.duration_s,
            study.data2.signal.band_hz[1],
            placement.data2_kpa[0],
            placement.data2_kpa[1],
            placement.source.label(),
        ),
        &estimate,
        &bounds,
        &[
            NamedFit {
                name: "data1_validation".into(),
                pct: fit_data1_validation_pct,
            },
            NamedFit {
                name: "data2".into(),
                pct: fit_data2_pct,
            },
        ],
        &ranges,
        &bench.compensation,
        &pneumatic_entry(bench),
        &interval_settings(configs, placement),
    )
    .map_err(ident_error("model file"))?;
    let model = controller_model(&model_file);
    Ok(Identification {
        placement: placement.clone(),
        data1,
        data2,
        estimate,
        fit_data1_validation_pct,
        fit_data2_pct,
        simulated_data1,
        simulated_data2,
        windows,
        failed_windows,
        model_file,
        model,
    })
}
