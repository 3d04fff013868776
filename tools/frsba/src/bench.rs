//! `frsba bench`: closed-loop speed, lockstep over IPC, real time with and without the sinks, the bare hop.

use anyhow::{Context as _, Result, bail};
use frsba_orchestrator::runner::IpcRunner;
use frsba_pipeline::local;
use frsba_study::claims::ControllerKind;
use frsba_study::{ConfigSet, outputs, tuning};
use frsba_wire::Bus;
use iceoryx2::service::ipc;
use std::path::Path;
use std::time::Instant;

use crate::cli::*;
use crate::output::*;
use crate::run::*;

/// Lockstep over IPC against its floor: wall time per control period over (wake-ups per
/// period × bare hop p50), both measured here, pinned to the same CPU.
pub(crate) fn lockstep_bench(args: &BenchArgs) -> Result<()> {
    let configs = args.config.load()?;
    let study = &configs.study;
    let seed = study.comparison.first_seed;
    let (id, tuning) = identified(&configs, seed)?;
    let trajectory = configs
        .trajectories
        .get("T3")
        .context("trajectories.toml has no T3")?;
    let cpu = local::lockstep_cpu();
    let mut runner = IpcRunner::start(
        &local::own_bin_dir(),
        &args.config.dir(),
        args.config.plant.as_deref(),
        study.timing.sample_hz,
        Some(cpu),
    )?;
    let orchestrator = runner.orchestrator();
    let started = Instant::now();
    let run = orchestrator.track(
        ControllerKind::Arc,
        &id.model,
        tuning.gains_for(trajectory),
        trajectory,
        args.duration_s,
        seed,
        study.comparison.skip_s,
    )?;
    let wall_s = started.elapsed().as_secs_f64();
    drop(runner);
    let hops = hop_samples(20_000, Some(cpu))?;
    let hop_p50_us = hops[hops.len() / 2];
    let periods = run.log.len() as f64;
    let period_us = wall_s / periods * 1e6;
    // plant-sim → sensor → controller → valve-driver → plant-sim, plus the orchestrator's
    // wake-up on the command (on one CPU it is serialized with the chain).
    let wakeups_per_period = 5.0;
    let json = serde_json::json!({
        "created": outputs::timestamp(),
        "what": "lockstep over IPC: ARC on T3, plant-sim + sensor + controller + valve-driver + orchestrator, all pinned to one CPU",
        "cpu": cpu,
        "simulated_s": run.simulated_s,
        "wall_s": wall_s,
        "speedup": run.simulated_s / wall_s,
        "wall_per_period_us": period_us,
        "hop_p50_us": hop_p50_us,
        "wakeups_per_period": wakeups_per_period,
        "ratio_to_floor": period_us / (wakeups_per_period * hop_p50_us),
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    if let Some(path) = &args.write {
        write_json_file(path, &json)?;
    }
    Ok(())
}

/// Real time: the pipeline's missed periods and latency against a bare 200 Hz timer loop that
/// drives the same number of event hops per period, measured back to back.
/// The real-time benchmarks' run: T3 on a fresh, unpinned pipeline.
pub(crate) fn t3_pipeline<'a>(
    args: &BenchArgs,
    configs: &'a ConfigSet,
) -> Result<(IpcRunner, &'a frsba_signal::Trajectory)> {
    let trajectory = configs
        .trajectories
        .get("T3")
        .context("trajectories.toml has no T3")?;
    let runner = IpcRunner::start(
        &local::own_bin_dir(),
        &args.config.dir(),
        args.config.plant.as_deref(),
        configs.study.timing.sample_hz,
        None,
    )?;
    Ok((runner, trajectory))
}

pub(crate) fn realtime_bench(args: &BenchArgs) -> Result<()> {
    use frsba_orchestrator::orchestrator::Latency;
    let configs = args.config.load()?;
    let study = &configs.study;
    let seed = study.comparison.first_seed;
    let (id, tuning) = identified(&configs, seed)?;
    let (mut runner, trajectory) = t3_pipeline(args, &configs)?;
    let orchestrator = runner.orchestrator();
    let (run, stats) = orchestrator.track_realtime(
        ControllerKind::Arc,
        &id.model,
        tuning.gains_for(trajectory),
        trajectory,
        args.duration_s,
        seed,
        study.comparison.skip_s,
    )?;
    // Idle: the services wait on their doorbells; measure their CPU over 5 s.
    let pids: Vec<u32> = runner
        .services()
        .map(|services| {
            ["plant-sim", "sensor", "controller", "valve-driver"]
                .iter()
                .filter_map(|n| services.pid(n))
                .collect()
        })
        .unwrap_or_default();
    let cpu_ticks = |pids: &[u32]| -> u64 {
        pids.iter()
            .filter_map(|p| std::fs::read_to_string(format!("/proc/{p}/stat")).ok())
            .filter_map(|stat| {
                // Fields after the command name in parentheses: utime is the 12th, stime the 13th.
                let rest = stat.rsplit_once(')')?.1;
                let f: Vec<&str> = rest.split_whitespace().collect();
                Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
            })
            .sum()
    };
    let idle_s = 5.0;
    let before = cpu_ticks(&pids);
    std::thread::sleep(std::time::Duration::from_secs_f64(idle_s));
    let after = cpu_ticks(&pids);
    // Clock ticks are 1/100 s on Linux (USER_HZ).
    let idle_cpu_pct = (after - before) as f64 / 100.0 / idle_s * 100.0;
    drop(runner);
    // Baseline: 4 hops per period (2 round trips), as the chain plant → sensor → controller →
    // valve-driver → plant.
    let periods = run.log.len() as u64;
    let period_ns = (1e9 / study.timing.sample_hz).round() as u64;
    let owned_hop_domain = local::OwnedDomain::new("rtbase");
    let hop_domain = owned_hop_domain.name();
    let pong = Pong::start(
        std::process::Command::new(std::env::current_exe()?),
        hop_domain,
    )?;
    let hop_bus = Bus::<ipc::Service>::new(hop_domain, "bench-ping")?;
    let baseline = frsba_pipeline::hop::paced_chain(&hop_bus, periods, 2, period_ns);
    drop(hop_bus);
    drop(pong);
    let (base_latency, base_misses) = baseline?;
    let base = Latency::of(base_latency);
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let json = serde_json::json!({
        "created": outputs::timestamp(),
        "what": "real time, back to back: the pipeline (ARC on T3, four services, 200 Hz on CLOCK_MONOTONIC) vs a bare 200 Hz timer loop driving 4 event hops per period",
        "duration_s": args.duration_s,
        "periods": periods,
        "pipeline": {
            "deadline_misses": stats.deadline_misses,
            "missing_commands": stats.missing_commands,
            "latency_us": stats.latency_us,
            "L2_e_deg": run.indexes.l2_e_deg,
            "idle_cpu_pct_all_four_services": idle_cpu_pct,
        },
        "baseline": {
            "missed_periods": base_misses,
            "latency_us": base,
        },
        "ratio_misses": ratio(stats.deadline_misses as f64, base_misses as f64),
        "ratio_latency_p99": ratio(stats.latency_us.p99, base.p99),
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    if let Some(path) = &args.write {
        write_json_file(path, &json)?;
    }
    Ok(())
}

/// One real-time ARC run on T3 over a fresh pipeline, with the recorder and the viewer beside
/// it when `sinks` names their run directory; returns the stats and, with sinks, what the
/// recorder and the viewer lost.
pub(crate) fn realtime_run_with(
    args: &BenchArgs,
    configs: &ConfigSet,
    model: &frsba_control::ControllerModel,
    tuning: &tuning::RelayTuning,
    sinks: Option<&Path>,
) -> Result<(
    frsba_orchestrator::orchestrator::RealtimeStats,
    serde_json::Value,
)> {
    let study = &configs.study;
    let (mut runner, trajectory) = t3_pipeline(args, configs)?;
    if let Some(dir) = sinks {
        let d = dir.display().to_string();
        let stats = dir.join("viewer-stats.json").display().to_string();
        let services = runner
            .services_mut()
            .context("the runner started no services")?;
        services.add("recorder", &["--out", &d])?;
        services.add("viewer", &["--out", &d, "--stats", &stats])?;
    }
    let (_run, stats) = runner.orchestrator().track_realtime(
        ControllerKind::Arc,
        model,
        tuning.gains_for(trajectory),
        trajectory,
        args.duration_s,
        study.comparison.first_seed,
        study.comparison.skip_s,
    )?;
    let mut sink_report = serde_json::Value::Null;
    if let Some(dir) = sinks {
        if let Some(services) = runner.services_mut() {
            services.stop_one("viewer");
            services.stop_one("recorder");
        }
        let rec = frsba_record::Recording::open(&dir.join("recording.mcap"))?;
        let viewer: serde_json::Value = std::fs::read_to_string(dir.join("viewer-stats.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(serde_json::Value::Null);
        sink_report = serde_json::json!({
            "recorder_lost": rec.recorder_stats().and_then(|m| m.get("lost.total").cloned()),
            "recorded_messages": rec.message_count(),
            "viewer": viewer,
        });
    }
    Ok((stats, sink_report))
}

/// Real time without and with the recorder and the viewer, back to back: misses and latency.
/// The rounds alternate which goes first, so a drift of the machine's noise cancels; the totals
/// pool the misses of all rounds and take the median of the rounds' latency percentiles (a VM
/// stall makes one round's p99, not the sinks).
pub(crate) fn sinks_bench(args: &BenchArgs) -> Result<()> {
    let configs = args.config.load()?;
    let (id, tuning) = identified(&configs, configs.study.comparison.first_seed)?;
    let dir = std::env::temp_dir().join(format!("frsba-sinks-bench-{}", std::process::id()));
    let mut rounds = Vec::new();
    let (mut without_all, mut with_all) = (Vec::new(), Vec::new());
    for round in 0..args.rounds.max(1) {
        let run_dir = dir.join(format!("round{round}"));
        let _ = std::fs::remove_dir_all(&run_dir);
        let run = |sinks: bool| {
            realtime_run_with(
                args,
                &configs,
                &id.model,
                &tuning,
                sinks.then_some(&*run_dir),
            )
        };
        let ((without, _), (with, sinks)) = if round % 2 == 0 {
            let a = run(false)?;
            (a, run(true)?)
        } else {
            let b = run(true)?;
            (run(false)?, b)
        };
        eprintln!(
            "sinks bench round {round}: misses {} without, {} with; latency p50/p99 {:.0}/{:.0} µs without, {:.0}/{:.0} µs with",
            without.deadline_misses,
            with.deadline_misses,
            without.latency_us.p50,
            without.latency_us.p99,
            with.latency_us.p50,
            with.latency_us.p99
        );
        rounds.push(serde_json::json!({
            "first": if round % 2 == 0 { "without" } else { "with" },
            "without": {"deadline_misses": without.deadline_misses, "missing_commands": without.missing_commands, "latency_us": without.latency_us},
            "with_recorder_and_viewer": {"deadline_misses": with.deadline_misses, "missing_commands": with.missing_commands, "latency_us": with.latency_us, "sinks": sinks},
        }));
        without_all.push(without);
        with_all.push(with);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            (v[n / 2 - 1] + v[n / 2]) / 2.0
        }
    };
    let misses = |v: &[frsba_orchestrator::orchestrator::RealtimeStats]| {
        v.iter().map(|s| s.deadline_misses).sum::<u64>()
    };
    let pct = |v: &[frsba_orchestrator::orchestrator::RealtimeStats],
               f: fn(&frsba_orchestrator::orchestrator::Latency) -> f64| {
        median(v.iter().map(|s| f(&s.latency_us)).collect())
    };
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let (m0, m1) = (misses(&without_all), misses(&with_all));
    let (p99_0, p99_1) = (pct(&without_all, |l| l.p99), pct(&with_all, |l| l.p99));
    let (p50_0, p50_1) = (pct(&without_all, |l| l.p50), pct(&with_all, |l| l.p50));
    let json = serde_json::json!({
        "created": outputs::timestamp(),
        "what": "real time, back to back, alternating order: the pipeline (ARC on T3, 200 Hz on CLOCK_MONOTONIC) without and with the recorder and the viewer running (viewer saving .rrd)",
        "duration_s_per_run": args.duration_s,
        "rounds": rounds,
        "total": {
            "deadline_misses_without": m0,
            "deadline_misses_with": m1,
            "ratio_misses": ratio(m1 as f64, m0 as f64),
            "median_latency_p99_us_without": p99_0,
            "median_latency_p99_us_with": p99_1,
            "ratio_latency_p99": ratio(p99_1, p99_0),
            "median_latency_p50_us_without": p50_0,
            "median_latency_p50_us_with": p50_1,
            "ratio_latency_p50": ratio(p50_1, p50_0),
        },
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    if let Some(path) = &args.write {
        write_json_file(path, &json)?;
    }
    Ok(())
}

pub(crate) fn ipc_hop(rounds: usize, cpu: Option<usize>, write: Option<&Path>) -> Result<()> {
    let hops = hop_samples(rounds, cpu)?;
    let q = |p: f64| hops[((hops.len() - 1) as f64 * p).round() as usize];
    let json = serde_json::json!({
        "created": outputs::timestamp(),
        "what": "bare two-process iceoryx2 publish + doorbell notify -> wake-up hop (half a round trip), the ports the services use",
        "rounds": hops.len(),
        "pinned_cpu": cpu,
        "hop_us": {"p50": q(0.5), "p99": q(0.99), "p999": q(0.999), "max": q(1.0)},
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    if let Some(path) = write {
        write_json_file(path, &json)?;
    }
    Ok(())
}

/// Sorted one-way hop latencies (µs) against a pong child process.
pub(crate) fn hop_samples(rounds: usize, cpu: Option<usize>) -> Result<Vec<f64>> {
    let owned_domain = local::OwnedDomain::new("hop");
    let domain = owned_domain.name();
    let exe = std::env::current_exe()?;
    let cmd = match cpu {
        Some(c) => {
            let mut t = std::process::Command::new("taskset");
            t.arg("-c").arg(c.to_string()).arg(&exe);
            t
        }
        None => std::process::Command::new(&exe),
    };
    let _pong = Pong::start(cmd, domain)?;
    if let Some(c) = cpu {
        // Pin this process too (taskset on our own pid).
        let _ = std::process::Command::new("taskset")
            .args(["-p", "-c", &c.to_string(), &std::process::id().to_string()])
            .stdout(std::process::Stdio::null())
            .status();
    }
    let bus = Bus::<ipc::Service>::new(domain, "bench-ping")?;
    Ok(frsba_pipeline::hop::ping(&bus, rounds)?)
}

/// The `ipc-pong` child of a hop benchmark, started and ready; dropping it stops it (SIGTERM)
/// and reaps it, also when the benchmark fails half way.
pub(crate) struct Pong(pub(crate) std::process::Child);

impl Pong {
    /// Run `cmd` (this executable, or taskset in front of it) as `ipc-pong` in `domain`.
    pub(crate) fn start(mut cmd: std::process::Command, domain: &str) -> Result<Self> {
        let child = cmd
            .args(["ipc-pong", "--domain", domain])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .context("start the pong process")?;
        let mut pong = Self(child);
        let mut line = String::new();
        if let Some(out) = pong.0.stdout.as_mut() {
            std::io::BufRead::read_line(&mut std::io::BufReader::new(out), &mut line)
                .context("wait for the pong process to be ready")?;
        }
        Ok(pong)
    }
}

impl Drop for Pong {
    fn drop(&mut self) {
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let _ = self.0.wait();
    }
}

pub(crate) fn bench(args: &BenchArgs) -> Result<()> {
    if let Some(runs) = args.repeat_up {
        return crate::bench_repeat::run(args, runs);
    }
    if args.soak {
        return crate::bench_soak::run(args);
    }
    if args.long_run {
        return crate::bench_long::run(args);
    }
    if let Some(rounds) = args.ipc_hop {
        return ipc_hop(rounds.max(1), args.cpu, args.write.as_deref());
    }
    if args.transport == Transport::Ipc {
        return match args.clock {
            Clock::Lockstep => lockstep_bench(args),
            Clock::Realtime if args.sinks => sinks_bench(args),
            Clock::Realtime => realtime_bench(args),
        };
    }
    let configs = args.config.load()?;
    if !(args.duration_s.is_finite() && args.duration_s > 0.0) {
        bail!(
            "--duration-s {}: must be a positive number of seconds",
            args.duration_s
        );
    }
    let results = outputs::closed_loop_bench(&configs, args.duration_s)?;
    for r in &results.runs {
        println!(
            "bench: {:<4} on {}: {:.0} simulated s in {:.3} wall s = {:.0}x real time",
            r.controller, r.trajectory, r.simulated_s, r.wall_s, r.speedup
        );
    }
    if let Some(path) = &args.write {
        write_json_file(path, &results)?;
        println!("bench: wrote {}", path.display());
    }
    Ok(())
}

pub(crate) fn ipc_pong(domain: &str) -> Result<()> {
    let bus = Bus::<ipc::Service>::for_service(domain, "bench-pong")?;
    frsba_pipeline::hop::pong(&bus)?;
    Ok(())
}
