//! The identification's sensor-only experiments — the valve bench's fixed-duty runs and the
//! reachability staircase — as episodes of the pipeline, every sample crossing the four
//! services:
//!
//! - in lockstep they give exactly the in-process records, bit for bit (every one of the
//!   bench's 1010 runs, the static map), and so the same valve compensation and κ;
//! - on the HIL rig (`config/rigs/hil.toml`: the real serial code against the emulated WT931
//!   and bridge board) they run in real time, paced by the board's ticks, as do a relay and a
//!   (shortened) excitation: every record continuous, its numbers near the simulated plant's.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::path::Path;
use std::time::{Duration, Instant};

use frsba_control::{BenchRunConfig, ControllerModel};
use frsba_orchestrator::runner::IpcRunner;
use frsba_study::claims::ControllerKind;
use frsba_study::closed_loop::TrackingRun;
use frsba_study::config::ExcitationConfig;
use frsba_study::identification::{
    BenchRecord, Excitation, bench_run_config, prior_model, valve_bench,
};
use frsba_study::reach::{Staircase, StaticMap};
use frsba_study::runner::{InProcess, Runner};
use frsba_study::tuning::RelayTuning;
use frsba_study::{ConfigSet, StudyError};
use frsba_system_tests::{
    LocalPipeline, OwnedDomain, Watchdog, bin_dir, config_dir, domain_is_clean,
};
use frsba_wire::Bus;
use iceoryx2::service::ipc;

/// How far the HIL rig's bench-run gain κ·v may lie from the simulated plant's in process,
/// relative (measured 0.0–14 % beside other real-time tests at load 4–7: the board applies a
/// late schedule late, or not at all).
const GAIN_TOLERANCE: f64 = 0.25;
/// How far a level's mean pressure (kPa) and angle (deg) on the HIL rig may lie from the
/// simulated plant's.
const STAIRCASE_KPA: f64 = 3.0;
const STAIRCASE_DEG: f64 = 3.0;
/// How far the HIL relay's Ku and Tu may lie from the simulated plant's, relative.
const RELAY_TOLERANCE: f64 = 0.25;
/// The pressure loop's tracking error over the shortened Data 2 on the HIL rig, RMS kPa.
const EXCITATION_RMS_KPA: f64 = 5.0;

/// One test at a time: the lockstep one fills a CPU, the real-time one is paced by the clock.
static MACHINE: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A runner that keeps every bench record and static map it returns.
struct Kept<R> {
    inner: R,
    bench: Vec<BenchRecord>,
    maps: Vec<StaticMap>,
}

impl<R> Kept<R> {
    fn new(inner: R) -> Self {
        Self {
            inner,
            bench: Vec::new(),
            maps: Vec::new(),
        }
    }
}

impl<R: Runner> Runner for Kept<R> {
    fn excite(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        data: &ExcitationConfig,
    ) -> Result<Excitation, StudyError> {
        self.inner.excite(configs, seed, model, data)
    }

    fn static_map(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        staircase: &Staircase,
    ) -> Result<StaticMap, StudyError> {
        let map = self.inner.static_map(configs, seed, model, staircase)?;
        self.maps.push(map.clone());
        Ok(map)
    }

    fn relay(&mut self, configs: &ConfigSet, seed: u64) -> Result<RelayTuning, StudyError> {
        self.inner.relay(configs, seed)
    }

    fn bench_run(
        &mut self,
        configs: &ConfigSet,
        seed: u64,
        run: &BenchRunConfig,
    ) -> Result<BenchRecord, StudyError> {
        let record = self.inner.bench_run(configs, seed, run)?;
        self.bench.push(record.clone());
        Ok(record)
    }

    fn track(
        &mut self,
        kind: ControllerKind,
        configs: &ConfigSet,
        seed: u64,
        model: &ControllerModel,
        tuning: &RelayTuning,
        trajectory: &frsba_signal::Trajectory,
        duration_s: f64,
    ) -> Result<TrackingRun, StudyError> {
        self.inner
            .track(kind, configs, seed, model, tuning, trajectory, duration_s)
    }
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn same_map(a: &StaticMap, b: &StaticMap) {
    assert_eq!(a.points.len(), b.points.len());
    for (p, q) in a.points.iter().zip(&b.points) {
        assert_eq!(p.pressure_kpa.to_bits(), q.pressure_kpa.to_bits());
        assert_eq!(p.angle_deg.to_bits(), q.angle_deg.to_bits());
    }
    assert_eq!(a.supply_kpa.to_bits(), b.supply_kpa.to_bits());
    assert_eq!(
        a.unreached_level_kpa.map(f64::to_bits),
        b.unreached_level_kpa.map(f64::to_bits)
    );
}

#[test]
fn the_valve_bench_and_the_staircase_over_ipc_equal_in_process_bit_for_bit() {
    let _one = MACHINE
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let configs = ConfigSet::load(&config_dir(), None).unwrap();
    let seed = 3;
    let mut local = Kept::new(InProcess::new(configs.plant.clone()));
    let bench_local = valve_bench(&mut local, &configs, seed).unwrap();
    let (_, placement_local) =
        frsba_study::placement::measure(&mut local, &configs, seed, &bench_local).unwrap();

    let started = Instant::now();
    let runner = IpcRunner::start(
        &bin_dir(),
        &config_dir(),
        None,
        configs.study.timing.sample_hz,
        Some(frsba_pipeline::local::lockstep_cpu()),
    )
    .unwrap();
    let domain = runner.services().unwrap().domain().to_string();
    let pids = ["plant-sim", "sensor", "controller", "valve-driver"]
        .iter()
        .filter_map(|n| runner.services().and_then(|s| s.pid(n)))
        .collect();
    let _watchdog = Watchdog::new("ident-lockstep", Duration::from_secs(600), pids);
    let mut remote = Kept::new(runner);
    let bench_remote = valve_bench(&mut remote, &configs, seed).unwrap();
    let bench_s = started.elapsed().as_secs_f64();
    let (_, placement_remote) =
        frsba_study::placement::measure(&mut remote, &configs, seed, &bench_remote).unwrap();
    // A run that cannot reach its start pressure fails the same way on both.
    let mut unreachable = bench_run_config(&configs, 0, 30.0, 1.0).unwrap();
    unreachable.reach_timeout_samples = 3;
    let e_local = local.bench_run(&configs, seed, &unreachable).unwrap_err();
    let e_remote = remote.bench_run(&configs, seed, &unreachable).unwrap_err();
    assert!(
        matches!(e_remote, StudyError::BenchReach { .. }),
        "{e_remote}"
    );
    assert_eq!(e_local.to_string(), e_remote.to_string());
    println!(
        "valve bench over IPC: {} runs, {bench_s:.1} s wall (services started included); staircase {:.1} s",
        remote.bench.len(),
        started.elapsed().as_secs_f64() - bench_s
    );

    assert_eq!(
        local.bench.len(),
        1010,
        "2 valves × 5 conditions × 101 duties"
    );
    assert_eq!(local.bench.len(), remote.bench.len());
    for (i, (a, b)) in local.bench.iter().zip(&remote.bench).enumerate() {
        assert_eq!(bits(&a.chamber_kpa), bits(&b.chamber_kpa), "bench run {i}");
        assert_eq!(bits(&a.supply_kpa), bits(&b.supply_kpa), "bench run {i}");
    }
    let (c, d) = (&bench_local.compensation, &bench_remote.compensation);
    for (name, x, y) in [
        ("kv", c.kv, d.kv),
        ("udz", c.udz, d.udz),
        ("u_min", c.u_min, d.u_min),
        ("u_sat", c.u_sat, d.u_sat),
    ] {
        assert_eq!(x.mean.to_bits(), y.mean.to_bits(), "{name}");
        assert_eq!(x.min.to_bits(), y.min.to_bits(), "{name}");
        assert_eq!(x.max.to_bits(), y.max.to_bits(), "{name}");
    }
    let (p, q) = (&bench_local.pneumatic, &bench_remote.pneumatic);
    assert_eq!(p, q);
    assert_eq!(p.charge.nominal.to_bits(), q.charge.nominal.to_bits());
    assert_eq!(p.exhaust.nominal.to_bits(), q.exhaust.nominal.to_bits());
    println!(
        "both: kv {:.4} udz {:.4} u_min {:.4} u_sat {:.4} kappa charge {:.4} exhaust {:.4}",
        c.kv.mean, c.udz.mean, c.u_min.mean, c.u_sat.mean, p.charge.nominal, p.exhaust.nominal
    );

    assert_eq!(local.maps.len(), 1);
    assert_eq!(remote.maps.len(), 1);
    same_map(&local.maps[0], &remote.maps[0]);
    assert!(local.maps[0].points.len() > 2);
    assert_eq!(
        format!("{placement_local:?}"),
        format!("{placement_remote:?}")
    );
    drop(remote);
    assert!(
        domain_is_clean(&domain),
        "iceoryx2 resources of {domain} left in /dev/shm"
    );
}

/// The HIL rig's services in `domain` (plant-sim's emulator, sensor and valve driver on the
/// emulated devices, the controller), its rig file resolved into `dir` as `frsba up` does; and
/// the configuration set they run with.
fn hil_pipeline(dir: &Path, domain: &str) -> (LocalPipeline, ConfigSet) {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let rig = ConfigSet::load(&config_dir(), None)
        .unwrap()
        .with_rig(&config_dir().join("rigs/hil.toml"))
        .unwrap()
        .rig
        .resolved(dir);
    let path = dir.join("rig.toml");
    std::fs::write(&path, rig.to_toml()).unwrap();
    let configs = ConfigSet::load(&config_dir(), None)
        .unwrap()
        .with_rig(&path)
        .unwrap();
    let mut services = LocalPipeline::spawn(&bin_dir(), &config_dir(), None, domain, None).unwrap();
    // In chain order: the emulator makes the pseudo-terminals the other two open.
    for name in ["plant-sim", "sensor", "valve-driver"] {
        services
            .swap(name, &["--rig", path.to_str().unwrap()])
            .unwrap();
    }
    (services, configs)
}

fn run_rate_of(configs: &ConfigSet, run: &BenchRunConfig, r: &BenchRecord) -> frsba_ident::RunRate {
    frsba_ident::run_rate(
        &frsba_ident::FlowRun {
            valve: frsba_ident::Valve::from_index(run.valve).unwrap(),
            chamber_kpa: &r.chamber_kpa,
            supply_kpa: &r.supply_kpa,
        },
        configs.study.timing.sample_time_s(),
        run.period_samples as usize,
        configs.study.prior.temperature_k,
    )
    .unwrap()
}

#[test]
fn on_the_hil_rig_bench_runs_a_staircase_a_relay_and_an_excitation_run_in_real_time() {
    let _one = MACHINE
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let dir = std::env::temp_dir().join(format!("frsba-test-ident-hil-{}", std::process::id()));
    let owned = OwnedDomain::new("ident-hil");
    let domain = owned.name().to_string();
    let (services, hil) = hil_pipeline(&dir, &domain);
    let pids = ["plant-sim", "sensor", "controller", "valve-driver"]
        .iter()
        .filter_map(|n| services.pid(n))
        .collect();
    let _watchdog = Watchdog::new("ident-hil", Duration::from_secs(400), pids);
    let bus = Bus::<ipc::Service>::new(&domain, "orchestrator").unwrap();
    let mut runner = IpcRunner::attach(&bus, &hil).unwrap();
    assert!(
        runner.orchestrator().identification_realtime(),
        "a hardware rig identifies in real time"
    );
    // The simulated plant in process: what the HIL rig's numbers are compared with (the same
    // plant model behind the emulated devices; their quantization, the board's timing and the
    // bench's state between runs differ).
    let sim = ConfigSet::load(&config_dir(), None).unwrap();
    let seed = 1;
    let mut local = InProcess::new(sim.plant.clone());
    let sim_bench = frsba_study::identification::valve_bench_of(&sim).unwrap();
    let hz = sim.study.timing.sample_hz;

    for (valve, start_kpa, duty) in [
        (0, 30.0, 1.0),
        (0, 30.0, 0.6),
        (1, 70.0, 1.0),
        (1, 70.0, 0.6),
    ] {
        let run = bench_run_config(&sim, valve, start_kpa, duty).unwrap();
        let t = Instant::now();
        let on_hil = runner.bench_run(&hil, seed, &run).unwrap();
        let wall_s = t.elapsed().as_secs_f64();
        let in_process = local.bench_run(&sim, seed, &run).unwrap();
        let (a, b) = (
            run_rate_of(&hil, &run, &on_hil),
            run_rate_of(&sim, &run, &in_process),
        );
        println!(
            "bench valve {valve} from {start_kpa} kPa at duty {duty}: {wall_s:.2} s wall, \
             record {} samples (in process {}), κ·v {:.4} ± {:.4} (in process {:.4} ± {:.4})",
            on_hil.chamber_kpa.len(),
            in_process.chamber_kpa.len(),
            a.gain_kpa_m2_kg,
            a.std_err_kpa_m2_kg,
            b.gain_kpa_m2_kg,
            b.std_err_kpa_m2_kg
        );
        // Whole blocks, at least two, at most max_blocks.
        let len = on_hil.chamber_kpa.len() as u64 - 1;
        assert!(len >= 2 * run.period_samples && len <= run.max_blocks * run.period_samples);
        assert_eq!(len % run.period_samples, 0);
        let rel = (a.gain_kpa_m2_kg - b.gain_kpa_m2_kg).abs() / b.gain_kpa_m2_kg.abs();
        assert!(rel < GAIN_TOLERANCE, "κ·v off by {:.1} %", rel * 100.0);
    }

    let staircase = Staircase::for_study(&sim);
    let model = prior_model(&sim_bench);
    let t = Instant::now();
    let map = runner.static_map(&hil, seed, &model, &staircase).unwrap();
    let wall_s = t.elapsed().as_secs_f64();
    let sim_map = local.static_map(&sim, seed, &model, &staircase).unwrap();
    println!("staircase: {wall_s:.1} s wall, {} levels", map.points.len());
    assert!(map.points.len() >= 3, "{map:?}");
    for (p, q) in map.points.iter().zip(&sim_map.points) {
        println!(
            "  {:6.2} kPa {:6.2}° (in process {:6.2} kPa {:6.2}°)",
            p.pressure_kpa, p.angle_deg, q.pressure_kpa, q.angle_deg
        );
    }
    // Levels are reached, and the angle at each within a few degrees of the simulated plant's
    // (the HIL rig does not reset between episodes, as a bench does not).
    for (p, q) in map.points.iter().zip(&sim_map.points) {
        assert!(
            (p.pressure_kpa - q.pressure_kpa).abs() < STAIRCASE_KPA,
            "{p:?} vs {q:?}"
        );
        assert!(
            (p.angle_deg - q.angle_deg).abs() < STAIRCASE_DEG,
            "{p:?} vs {q:?}"
        );
    }

    let t = Instant::now();
    let relay = runner.relay(&hil, seed).unwrap();
    let relay_s = t.elapsed().as_secs_f64();
    let sim_relay = local.relay(&sim, seed).unwrap();
    println!(
        "relay: {relay_s:.1} s wall, {} rows: Ku {:.3} %/deg Tu {:.4} s (in process Ku {:.3} Tu {:.4})",
        relay.log.len(),
        relay.result.ku,
        relay.result.tu_s,
        sim_relay.result.ku,
        sim_relay.result.tu_s
    );
    assert!((relay.result.tu_s / sim_relay.result.tu_s - 1.0).abs() < RELAY_TOLERANCE);
    assert!((relay.result.ku / sim_relay.result.ku - 1.0).abs() < RELAY_TOLERANCE);

    // Data 2 cut to 10 s over the placed range (the identification's own placement).
    let placement = frsba_study::placement::Placement::for_study(
        &sim,
        &frsba_study::reach::reach_through(
            &mut local,
            &sim,
            seed,
            &sim_bench,
            &frsba_study::study::comparison_trajectories(&sim),
        )
        .unwrap(),
    )
    .unwrap();
    let mut data = placement.data2(&sim);
    data.duration_s = 10.0;
    let range = [data.signal.min, data.signal.max];
    let t = Instant::now();
    let log = runner
        .orchestrator()
        .excite(
            &model,
            2,
            range,
            frsba_study::identification::PRECHARGE_S,
            data.duration_s,
            seed,
        )
        .unwrap();
    let excite_s = t.elapsed().as_secs_f64();
    assert_eq!(log.len(), (data.duration_s * hz) as usize);
    for (k, row) in log.iter().enumerate() {
        assert_eq!(
            row.time_s,
            k as f64 / hz,
            "one row per sample, none missing"
        );
        assert!(row.angle_true_deg.is_none(), "no truth on a hardware rig");
    }
    let error_kpa = (log
        .iter()
        .map(|r| (r.pressure_kpa - r.desired_pressure_kpa).powi(2))
        .sum::<f64>()
        / log.len() as f64)
        .sqrt();
    println!("Data 2 (10 s): {excite_s:.1} s wall, pressure tracking RMS {error_kpa:.2} kPa");
    assert!(error_kpa < EXCITATION_RMS_KPA);
    assert!(runner.orchestrator().take_restarts().is_empty());

    drop(runner);
    drop(bus);
    drop(services);
    drop(owned);
    assert!(
        domain_is_clean(&domain),
        "iceoryx2 resources of {domain} left in /dev/shm"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
