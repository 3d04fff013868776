//! `frsba run` and `frsba identify`: one closed-loop run, an identification.

use anyhow::{Context as _, Result, bail};
use frsba_orchestrator::runner::IpcRunner;
use frsba_pipeline::local;
use frsba_study::claims::ControllerKind;
use frsba_study::report::{self, IdentifyJson, RunJson};
use frsba_study::study::{plant_with_seed, tracking_run};
use frsba_study::{ConfigSet, identification, outputs, tuning};
use std::io::IsTerminal as _;
use std::time::Instant;

use crate::cli::*;
use crate::output::*;
use crate::study::*;

/// The run JSON: the shape scripts depend on, plus what the transport measured.
#[derive(Debug, serde::Serialize)]
pub(crate) struct RunOutput {
    #[serde(flatten)]
    pub(crate) run: RunJson,
    /// Windows the plant had no valve command for when their period ended (0 in lockstep).
    pub(crate) deadline_misses: u64,
    /// Sensor sample published → valve command published, µs (real time only).
    pub(crate) latency_us: Option<frsba_orchestrator::orchestrator::Latency>,
    /// Wall time of the tracking run, s.
    pub(crate) wall_s: f64,
}

pub(crate) fn run(args: &RunArgs) -> Result<()> {
    let configs = args.config.load()?;
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d > 0.0 && d <= 86_400.0)
    {
        bail!("--duration-s {d}: must be a number of seconds in (0, 86400]");
    }
    let kind = ControllerKind::from(args.controller);
    let Some(trajectory) = configs.trajectories.get(&args.trajectory) else {
        bail!(
            "--trajectory {}: no such trajectory (known: {})",
            args.trajectory,
            configs.trajectories.names().collect::<Vec<_>>().join(", ")
        );
    };
    let seed = args.seed.unwrap_or(configs.study.comparison.first_seed);
    let plant = plant_with_seed(&configs.plant, seed);
    let study = &configs.study;
    let bench = identification::valve_bench_of(&configs)?;
    let model_file = match &args.model {
        Some(path) => frsba_ident::ModelFile::load(path)?,
        None => {
            let id =
                identification::identify_plant(&configs, &plant, &bench, &outputs::timestamp())?;
            for w in id.warnings() {
                eprintln!("frsba run: warning: {w}");
            }
            id.model_file
        }
    };
    let model = identification::controller_model(&model_file);
    let tuning = tuning::relay_tuning(&configs, &plant)?;
    let duration_s = args.duration_s.unwrap_or_else(|| trajectory.duration_s());
    if args.clock == Clock::Realtime && args.transport == Transport::InProcess {
        bail!("--clock realtime needs --transport ipc (in-process runs are lockstep)");
    }
    let started = Instant::now();
    let (run, deadline_misses, latency_us, wall_s) = match args.transport {
        Transport::InProcess => {
            let run = tracking_run(
                kind, &configs, &plant, &model, &tuning, trajectory, duration_s,
            )?;
            (run, 0, None, started.elapsed().as_secs_f64())
        }
        Transport::Ipc => {
            // Lockstep is sequential: every process on one CPU, this one included. Real time
            // leaves placement to the scheduler (measured: pinning did not help there).
            let cpu = (args.clock == Clock::Lockstep).then(local::lockstep_cpu);
            let mut runner = IpcRunner::start(
                &local::own_bin_dir(),
                &args.config.dir(),
                args.config.plant.as_deref(),
                study.timing.sample_hz,
                cpu,
            )?;
            let orchestrator = runner.orchestrator();
            if std::io::stderr().is_terminal() {
                orchestrator.set_progress(Some(tty_progress()));
            }
            let gains = tuning.gains_for(trajectory);
            let skip = study.comparison.skip_s;
            match args.clock {
                Clock::Lockstep => {
                    let t0 = Instant::now();
                    let run = orchestrator
                        .track(kind, &model, gains, trajectory, duration_s, seed, skip)?;
                    (run, 0, None, t0.elapsed().as_secs_f64())
                }
                Clock::Realtime => {
                    let (run, stats) = orchestrator
                        .track_realtime(kind, &model, gains, trajectory, duration_s, seed, skip)?;
                    println!(
                        "realtime: {} deadline misses, {} samples without command, latency µs p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1}",
                        stats.deadline_misses,
                        stats.missing_commands,
                        stats.latency_us.p50,
                        stats.latency_us.p99,
                        stats.latency_us.p999,
                        stats.latency_us.max
                    );
                    (
                        run,
                        stats.deadline_misses,
                        Some(stats.latency_us),
                        stats.wall_s,
                    )
                }
            }
        }
    };
    println!("{}", report::run_text(kind, &run));
    let json = RunJson::new(kind, &run);
    if let Some(dir) = &args.out {
        outputs::write_run(dir, &run, &json, &model_file)?;
    }
    if let Some(path) = &args.json {
        let output = RunOutput {
            run: json,
            deadline_misses,
            latency_us,
            wall_s,
        };
        write_json_file(path, &output)?;
    }
    Ok(())
}

pub(crate) fn identify(args: &IdentifyArgs) -> Result<()> {
    if frsba_record::reader::is_recording(&args.input) {
        return crate::recordings::identify(
            &args.input,
            args.config.as_deref(),
            args.json.as_deref(),
            args.model.as_deref(),
        );
    }
    if args.model.is_some() {
        bail!("--model: only for a recording (a CSV bench log has one record, no model file)");
    }
    let dir = args.config.clone().unwrap_or_else(default_config_dir);
    let ident: frsba_study::config::IdentConfig = frsba_config::load(&dir.join("ident.toml"))?;
    let log = frsba_study::bench_log::BenchLog::read(&args.input)?;
    let id = frsba_ident::identify(
        &log.pressure_kpa,
        &log.angle_deg,
        log.sample_time_s,
        &ident.srivc,
    )
    .with_context(|| format!("{}: identification failed", args.input.display()))?;
    let json = IdentifyJson::new(&id, log.sample_time_s);
    println!(
        "{}: {} samples at {:.6} s",
        args.input.display(),
        log.time_s.len(),
        log.sample_time_s
    );
    print_parameters(&json);
    println!("  fit {:.2} %", json.fit_pct);
    if let Some(path) = &args.json {
        write_json_file(path, &json)?;
    }
    Ok(())
}

/// The plant of `seed` identified and relay-tuned in process (the benchmarks time only what
/// comes after).
pub(crate) fn identified(
    configs: &ConfigSet,
    seed: u64,
) -> Result<(identification::Identification, tuning::RelayTuning)> {
    let plant = plant_with_seed(&configs.plant, seed);
    let bench = identification::valve_bench_of(configs)?;
    let id = identification::identify_plant(configs, &plant, &bench, &outputs::timestamp())?;
    let tuning = tuning::relay_tuning(configs, &plant)?;
    Ok((id, tuning))
}

/// The identified parameters with their 99.7 % intervals, one per line.
pub(crate) fn print_parameters(json: &IdentifyJson) {
    for (name, p) in [
        ("a0", &json.a0),
        ("a1", &json.a1),
        ("b0", &json.b0),
        ("d", &json.offset_deg),
    ] {
        println!(
            "  {name:<3} {:>12.4}   99.7 % [{:>12.4}, {:>12.4}]",
            p.value, p.ci_low, p.ci_high
        );
    }
}
