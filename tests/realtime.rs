//! Real time over IPC: the controller is SIGKILLed mid-run; the valve driver closes both valves
//! within two control periods of its last command, a restarted controller picks up the episode
//! from the current sample and tracking resumes; afterwards no iceoryx2 resources are left.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::time::Duration;

use frsba_pipeline::orchestrator::Orchestrator;
use frsba_study::ConfigSet;
use frsba_study::claims::ControllerKind;
use frsba_study::identification::{identify_plant, valve_bench};
use frsba_study::study::plant_with_seed;
use frsba_study::tuning::relay_tuning;
use frsba_system_tests::{
    LocalPipeline, Watchdog, bin_dir, config_dir, domain_is_clean, unique_domain,
};
use frsba_wire::Bus;
use iceoryx2::service::ipc;

#[test]
fn killed_controller_closes_the_valves_and_a_restarted_one_resumes() {
    let configs = ConfigSet::load(&config_dir(), None).unwrap();
    let study = configs.study.clone();
    let plant = plant_with_seed(&configs.plant, 1);
    let bench = valve_bench(
        &configs.plant,
        &study.timing,
        &study.valve_bench,
        &configs.ident.valve_fit,
    )
    .unwrap();
    let id = identify_plant(&configs, &plant, &bench, "test").unwrap();
    let tuning = relay_tuning(&configs, &plant).unwrap();
    let trajectory = configs.trajectories.get("T3").unwrap().clone();

    let domain = unique_domain("kill");
    let mut services =
        LocalPipeline::spawn(&bin_dir(), &config_dir(), None, &domain, None).unwrap();
    let pids = ["plant-sim", "sensor", "controller", "valve-driver"]
        .iter()
        .filter_map(|n| services.pid(n))
        .collect();
    let _watchdog = Watchdog::new("kill", Duration::from_secs(120), pids);

    let orchestrator_domain = domain.clone();
    let model = id.model.clone();
    let gains = tuning.gains_for(&trajectory);
    let run = std::thread::spawn(move || {
        let bus = Bus::<ipc::Service>::new(&orchestrator_domain, "orchestrator").unwrap();
        let mut orchestrator = Orchestrator::new(&bus, study.timing.sample_hz).unwrap();
        orchestrator
            .track_realtime(
                ControllerKind::Arc,
                &model,
                gains,
                &trajectory,
                8.0,
                1,
                study.comparison.skip_s,
            )
            .unwrap()
    });
    // The episode starts 0.1 s after it is published; kill at ≈ 3 s, restart at ≈ 4 s.
    std::thread::sleep(Duration::from_millis(3100));
    services.kill("controller");
    std::thread::sleep(Duration::from_millis(1000));
    services.respawn("controller").unwrap();
    let (_run, stats) = run.join().unwrap();

    // The gap: the last command before it and the first after it.
    let ks: Vec<u64> = stats.commands.iter().map(|&(k, _)| k).collect();
    let gap = ks
        .windows(2)
        .find(|w| w[1] > w[0] + 1)
        .expect("a gap in the commands");
    let (k_last, k_resume) = (gap[0], gap[1]);
    assert!(
        k_resume > k_last + 100,
        "the controller was away ≈ 1 s: {k_last} → {k_resume}"
    );
    let last_stamp = stats
        .commands
        .iter()
        .find(|&&(k, _)| k == k_last)
        .unwrap()
        .1;
    let closed = stats
        .coils
        .iter()
        .find(|c| c.k > k_last && !c.any_on && c.safety_state == 1)
        .expect("the watchdog closed both valves");
    eprintln!(
        "last command in window {k_last}; watchdog closed both valves from window {} ({:.1} ms after the last command was published); commands again from window {k_resume}; {} deadline misses",
        closed.k,
        (closed.stamp_ns - last_stamp) as f64 / 1e6,
        stats.deadline_misses
    );
    assert!(
        closed.k <= k_last + 2,
        "closed in window {} after the last command in {k_last}",
        closed.k
    );
    let period_ns = 5_000_000;
    // The closing schedule is the one for window k_last + 2, which starts 10 ms after the last
    // command's window.
    assert!(closed.k * period_ns <= (k_last + 2) * period_ns);
    assert!(closed.stamp_ns > last_stamp);
    // Every window of the outage after the closure stays closed.
    for c in stats
        .coils
        .iter()
        .filter(|c| c.k >= closed.k && c.k < k_resume)
    {
        assert!(
            !c.any_on,
            "window {} open while the controller was dead",
            c.k
        );
    }
    // Tracking resumed: commands again until the end of the episode.
    assert!(
        *ks.last().unwrap() >= 1590,
        "last command {}",
        ks.last().unwrap()
    );
    drop(services);
    assert!(
        domain_is_clean(&domain),
        "iceoryx2 resources of {domain} left in /dev/shm"
    );
}
