//! A lockstep run over IPC — plant-sim, sensor, controller and valve-driver as separate
//! processes — gives exactly the in-process numbers, for every controller and trajectory.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::time::Duration;

use frsba_orchestrator::orchestrator::Orchestrator;
use frsba_study::ConfigSet;
use frsba_study::claims::ControllerKind;
use frsba_study::identification::{identify_plant, valve_bench_of};
use frsba_study::study::{plant_with_seed, tracking_run};
use frsba_study::tuning::relay_tuning;
use frsba_system_tests::{
    LocalPipeline, OwnedDomain, Watchdog, bin_dir, config_dir, domain_is_clean, unique_domain,
};
use frsba_wire::Bus;
use iceoryx2::service::ipc;

#[test]
fn ipc_lockstep_equals_in_process_for_every_controller_and_trajectory() {
    let configs = ConfigSet::load(&config_dir(), None).unwrap();
    let study = &configs.study;
    let seed = 3;
    let plant = plant_with_seed(&configs.plant, seed);
    let bench = valve_bench_of(&configs).unwrap();
    let id = identify_plant(&configs, &plant, &bench, "test").unwrap();
    let tuning = relay_tuning(&configs, &plant).unwrap();

    let owned = OwnedDomain::new("lockstep");
    let domain = owned.name();
    {
        let services = LocalPipeline::spawn(&bin_dir(), &config_dir(), None, domain, None).unwrap();
        let pids = ["plant-sim", "sensor", "controller", "valve-driver"]
            .iter()
            .filter_map(|n| services.pid(n))
            .collect();
        let _watchdog = Watchdog::new("lockstep", Duration::from_secs(300), pids);
        let bus = Bus::<ipc::Service>::new(domain, "orchestrator").unwrap();
        let mut orchestrator = Orchestrator::new(&bus, study.timing.sample_hz).unwrap();
        for name in &study.comparison.trajectories {
            let trajectory = configs.trajectories.get(name).unwrap();
            for kind in ControllerKind::ALL {
                let gains = tuning.gains_for(trajectory);
                let duration = trajectory.duration_s();
                let local = tracking_run(
                    kind, &configs, &plant, &id.model, &tuning, trajectory, duration,
                )
                .unwrap();
                let remote = orchestrator
                    .track(
                        kind,
                        &id.model,
                        gains,
                        trajectory,
                        duration,
                        seed,
                        study.comparison.skip_s,
                    )
                    .unwrap();
                assert_eq!(local.indexes, remote.indexes, "{} on {name}", kind.name());
                assert_eq!(local.log.len(), remote.log.len());
                for (a, b) in local.log.iter().zip(&remote.log) {
                    assert_eq!(
                        a.angle_deg.to_bits(),
                        b.angle_deg.to_bits(),
                        "{} {name} t={}",
                        kind.name(),
                        a.time_s
                    );
                    assert_eq!(
                        a.angle_true_deg.map(f64::to_bits),
                        b.angle_true_deg.map(f64::to_bits)
                    );
                    assert!(a.angle_true_deg.is_some(), "a simulated run has truth");
                    assert_eq!(a.duty_charge.to_bits(), b.duty_charge.to_bits());
                    assert_eq!(a.duty_exhaust.to_bits(), b.duty_exhaust.to_bits());
                    assert_eq!(a.gamma1.to_bits(), b.gamma1.to_bits());
                }
            }
        }
    }
    // Every service stopped on SIGTERM and released its ports.
    assert!(
        domain_is_clean(domain),
        "iceoryx2 resources of {domain} left in /dev/shm"
    );
}

#[test]
fn a_missing_service_binary_is_named() {
    let empty = std::env::temp_dir().join(format!("frsba-no-bins-{}", std::process::id()));
    std::fs::create_dir_all(&empty).unwrap();
    let err = LocalPipeline::spawn(&empty, &config_dir(), None, &unique_domain("missing"), None)
        .unwrap_err();
    assert!(err.to_string().contains("frsba-plant-sim"), "{err}");
    std::fs::remove_dir_all(&empty).unwrap();
}

/// The whole study (identification excitations, relay tuning, the twelve runs) over IPC gives
/// the in-process result to the last bit.
#[test]
fn study_over_ipc_equals_in_process() {
    use frsba_orchestrator::runner::IpcRunnerSpec;
    use frsba_study::report::StudyJson;
    use frsba_study::study::{Quiet, run_study, run_study_with};

    let configs = ConfigSet::load(&config_dir(), None).unwrap();
    let _watchdog = Watchdog::new("study-ipc", Duration::from_secs(300), Vec::new());
    let local = run_study(&configs, 2, "test", &Quiet).unwrap();
    let spec = IpcRunnerSpec {
        bin_dir: bin_dir(),
        config_dir: config_dir(),
        plant: None,
        sample_hz: configs.study.timing.sample_hz,
        realtime: false,
    };
    let remote = run_study_with(&configs, 2, "test", &Quiet, &|t| spec.start(t)).unwrap();
    let mut a = serde_json::to_value(StudyJson::new(&local).unwrap()).unwrap();
    let mut b = serde_json::to_value(StudyJson::new(&remote).unwrap()).unwrap();
    a.as_object_mut().unwrap().remove("wall_s");
    b.as_object_mut().unwrap().remove("wall_s");
    assert_eq!(a, b);
    assert!(!local.seeds[0].identification.data1.log.is_empty());
    for (x, y) in local.seeds[0]
        .identification
        .data1
        .log
        .iter()
        .zip(&remote.seeds[0].identification.data1.log)
    {
        assert_eq!(x.pressure_kpa.to_bits(), y.pressure_kpa.to_bits());
        assert_eq!(x.angle_deg.to_bits(), y.angle_deg.to_bits());
    }
}
