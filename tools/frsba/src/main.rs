//! `frsba`: the paper's study, single closed-loop runs, identification from a bench log, and the
//! closed-loop benchmark. Arguments are parsed once into typed commands; every failure ends in
//! one clear message and a non-zero exit code.
#![cfg_attr(test, allow(clippy::unwrap_used))]

mod bench_repeat;
mod bench_soak;
mod recordings;

use std::io::IsTerminal as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context as _, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use frsba_pipeline::local;
use frsba_pipeline::runner::IpcRunner;
use frsba_study::claims::ControllerKind;
use frsba_study::report::{self, IdentifyJson, RunJson, StudyJson};
use frsba_study::study::{Progress, plant_with_seed, run_study, run_study_with, tracking_run};
use frsba_study::{ConfigSet, identification, outputs, tuning};
use frsba_wire::Bus;
use iceoryx2::service::ipc;

#[derive(Debug, Parser)]
#[command(
    name = "frsba",
    version,
    about = "Fiber-reinforced soft bending actuator control with on/off valves (Chen et al., RA-L 2020)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The paper's whole study on the simulated plant: valve compensation, Data 1/Data 2
    /// identification, relay tuning, C1/C2/C3 × T1–T4 over noise seeds; Tables I, III, IV and
    /// the claims.
    Study(StudyArgs),
    /// One closed-loop run of one controller on one trajectory.
    Run(RunArgs),
    /// Identify θ = b0/(s² + a1 s + a0)·Pv + d from a bench log (CSV with the columns
    /// time_s,pressure_kpa,angle_deg, uniformly sampled), or repeat the pipeline's whole
    /// identification on a recording's Data 1 and Data 2 (REC.mcap or a run directory).
    Identify(IdentifyArgs),
    /// The six indexes and the figures of every tracking episode of a recording (REC.mcap or a
    /// run directory), computed as the live run computed them.
    Report(ReportArgs),
    /// One CSV per topic of a recording.
    Export(ExportArgs),
    /// The main job on the pipeline: start the services of process-compose.yaml, identify the
    /// plant through them, track a trajectory (default T3 with ARC), print the indexes.
    Up(UpArgs),
    /// In-process closed-loop speed: simulated seconds per wall second on one core; with
    /// --ipc-hop, the bare two-process iceoryx2 publish + notify hop.
    Bench(BenchArgs),
    /// The echo side of `frsba bench --ipc-hop` (started by it).
    #[command(hide = true)]
    IpcPong {
        #[arg(long)]
        domain: String,
    },
}

#[derive(Debug, Args)]
struct ConfigArgs {
    /// Directory holding plant.toml, control.toml, ident.toml, trajectories.toml, study.toml.
    #[arg(long, value_name = "DIR")]
    config: Option<PathBuf>,
    /// Plant file replacing <config>/plant.toml.
    #[arg(long, value_name = "FILE")]
    plant: Option<PathBuf>,
}

impl ConfigArgs {
    fn dir(&self) -> PathBuf {
        self.config.clone().unwrap_or_else(default_config_dir)
    }

    fn load(&self) -> Result<ConfigSet> {
        Ok(ConfigSet::load(&self.dir(), self.plant.as_deref())?)
    }
}

/// How time advances in a run over IPC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Clock {
    /// Simulated time: the plant simulator advances when the chain has completed the period.
    Lockstep,
    /// 200 Hz paced by CLOCK_MONOTONIC; a late command is a deadline miss.
    Realtime,
}

/// The run JSON: the shape scripts depend on, plus what the transport measured.
#[derive(Debug, serde::Serialize)]
struct RunOutput {
    #[serde(flatten)]
    run: RunJson,
    /// Windows the plant had no valve command for when their period ended (0 in lockstep).
    deadline_misses: u64,
    /// Sensor sample published → valve command published, µs (real time only).
    latency_us: Option<frsba_pipeline::orchestrator::Latency>,
    /// Wall time of the tracking run, s.
    wall_s: f64,
}

/// Where the samples of a run travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Transport {
    /// One process: the pure cores called in order (`SimulatedRig`).
    InProcess,
    /// Separate processes (plant-sim, sensor, controller, valve-driver) over iceoryx2, in
    /// lockstep: the plant simulator is the time master and every period completes the chain.
    Ipc,
}

/// `./config` when it exists, else the repository's `config/` (so the binary works from any
/// directory of a checkout).
fn default_config_dir() -> PathBuf {
    let here = PathBuf::from("config");
    if here.join("study.toml").is_file() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

#[derive(Debug, Args)]
struct StudyArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Directory for the CSVs, figures and the model file.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write the study JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Number of sensor-noise seeds (default: study.toml's comparison.seeds).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1000))]
    seeds: Option<u32>,
    /// in-process, or ipc: every experiment through the services over iceoryx2 (one pipeline
    /// per worker thread; in lockstep each on its own CPU).
    #[arg(long, value_enum, default_value = "in-process")]
    transport: Transport,
    /// lockstep, or realtime: the tracking runs paced at 200 Hz (ipc only; identification and
    /// relay tuning stay in lockstep; 20 seeds take ≈ 35 min).
    #[arg(long, value_enum, default_value = "lockstep")]
    clock: Clock,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ControllerArg {
    Arc,
    Smc,
    Pid,
}

impl From<ControllerArg> for ControllerKind {
    fn from(c: ControllerArg) -> Self {
        match c {
            ControllerArg::Arc => ControllerKind::Arc,
            ControllerArg::Smc => ControllerKind::Smc,
            ControllerArg::Pid => ControllerKind::Pid,
        }
    }
}

#[derive(Debug, Args)]
struct RunArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Controller: arc (C3), smc (C2) or pid (C1, relay-tuned first).
    #[arg(long, value_enum, default_value = "arc")]
    controller: ControllerArg,
    /// Trajectory name from trajectories.toml (T1, T2, T3, T4).
    #[arg(long, default_value = "T3")]
    trajectory: String,
    /// Simulated duration, s (default: the trajectory's own).
    #[arg(long, value_name = "S")]
    duration_s: Option<f64>,
    /// Model file to control with; without it the plant is identified first.
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// Sensor-noise seed (default: study.toml's comparison.first_seed).
    #[arg(long)]
    seed: Option<u64>,
    /// in-process, or ipc: the services as separate processes over iceoryx2.
    #[arg(long, value_enum, default_value = "in-process")]
    transport: Transport,
    /// lockstep (simulated time) or realtime (200 Hz paced; ipc only).
    #[arg(long, value_enum, default_value = "lockstep")]
    clock: Clock,
    /// Directory for run.csv, run.json and the model file used.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write the run JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct UpArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// The process-compose file to supervise.
    #[arg(long, value_name = "FILE")]
    compose: Option<PathBuf>,
    /// Controller of the tracking run: arc (C3), smc (C2) or pid (C1, relay-tuned first).
    #[arg(long, value_enum, default_value = "arc")]
    controller: ControllerArg,
    /// Trajectory of the tracking run.
    #[arg(long, default_value = "T3")]
    trajectory: String,
    /// Tracking duration, s (default: the trajectory's own).
    #[arg(long, value_name = "S")]
    duration_s: Option<f64>,
    /// Sensor-noise seed of the simulated plant.
    #[arg(long)]
    seed: Option<u64>,
    /// Run directory: recording.mcap, viewer.rrd, run.json, run.csv, run.png, model.toml and
    /// launcher.log (default: runs/<UTC timestamp>/).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write the run JSON here (default: <out>/run.json).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Clock of the tracking run (identification always runs in lockstep).
    #[arg(long, value_enum, default_value = "lockstep")]
    clock: Clock,
    /// Also show the run in a Rerun viewer the viewer service spawns (viewer.rrd is written
    /// either way).
    #[arg(long)]
    spawn_viewer: bool,
    /// Also stream the run to a running Rerun viewer (default URL: Rerun's local proxy).
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = "rerun+http://127.0.0.1:9876/proxy")]
    connect_viewer: Option<String>,
    /// Break one process on purpose (the fault tests, docs/faults.md): PROCESS=FAULT with FAULT
    /// exit-at-start, or exit@K, kill@K, stop@K at sample K of the tracking run. Only that
    /// process's first start gets it in effect: a restart joins the run after sample K.
    #[arg(long, value_name = "PROCESS=FAULT")]
    fault: Vec<String>,
}

#[derive(Debug, Args)]
struct IdentifyArgs {
    /// Bench log (CSV with a header row and the columns time_s,pressure_kpa,angle_deg), or a
    /// recording (an MCAP file or a run directory) of an excitation run.
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// Configuration directory (default for a CSV: config/; for a recording: the files it
    /// holds).
    #[arg(long, value_name = "DIR")]
    config: Option<PathBuf>,
    /// Write the identification JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Recording only: write the model file (as `frsba up` writes model.toml) here.
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct ReportArgs {
    /// The recording: an MCAP file, or a run directory (all its segments).
    input: PathBuf,
    /// Write the indexes as JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Directory for the figures and CSVs (default: report/ beside the recording).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Use this configuration instead of the one the recording holds.
    #[arg(long, value_name = "DIR")]
    config: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct ExportArgs {
    /// The recording: an MCAP file, or a run directory (all its segments).
    input: PathBuf,
    /// Directory for the CSVs (one per topic, named after it).
    #[arg(long, value_name = "DIR")]
    csv: PathBuf,
}

#[derive(Debug, Args)]
struct BenchArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Simulated seconds per controller.
    #[arg(long, value_name = "S", default_value_t = 300.0)]
    duration_s: f64,
    /// Write the results (JSON) here, e.g. benchmarks/closed-loop.json.
    #[arg(long, value_name = "FILE")]
    write: Option<PathBuf>,
    /// Measure the bare two-process publish + doorbell hop instead (this many round trips).
    #[arg(long, value_name = "ROUNDS")]
    ipc_hop: Option<usize>,
    /// With --ipc-hop: pin both processes to this CPU.
    #[arg(long, value_name = "CPU")]
    cpu: Option<usize>,
    /// ipc: the lockstep pipeline's speed (ARC on T3 over the four services) and, measured
    /// right after on the same CPU, the bare hop that bounds it.
    #[arg(long, value_enum, default_value = "in-process")]
    transport: Transport,
    /// With --transport ipc: realtime runs the pipeline for --duration-s at 200 Hz and, back to
    /// back, a bare 200 Hz timer loop driving the same number of event hops.
    #[arg(long, value_enum, default_value = "lockstep")]
    clock: Clock,
    /// With --transport ipc --clock realtime: instead of the bare-loop baseline, the same run
    /// without and with the recorder and the viewer running, back to back (twice each,
    /// alternating).
    #[arg(long)]
    sinks: bool,
    /// With --sinks: pairs of runs.
    #[arg(long, default_value_t = 4)]
    rounds: usize,
    /// `frsba up` this many times back to back (default 200), a share of the runs beside a busy
    /// core: failures and their messages, wall time per run, what each run left behind.
    #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = "200")]
    repeat_up: Option<usize>,
    /// With --repeat-up: share of the runs beside a core kept busy by a spinning thread.
    #[arg(long, value_name = "SHARE", default_value_t = 0.5)]
    busy_share: f64,
    /// With --repeat-up: pin the spinning thread to this CPU (default: unpinned).
    #[arg(long, value_name = "CPU")]
    busy_cpu: Option<usize>,
    /// With --repeat-up: a run still going after this long is stopped and counted as failed.
    #[arg(long, value_name = "S", default_value_t = 600.0)]
    run_timeout_s: f64,
    /// A real-time soak for --duration-s: one pipeline with the recorder and the viewer,
    /// tracking episodes back to back, its processes' RSS, descriptors, CPU and /dev/shm
    /// sampled, beside the bare 200 Hz hop loop.
    #[arg(long)]
    soak: bool,
    /// With --soak: seconds between two samples of the processes.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    sample_every_s: f64,
    /// With --soak: seconds per tracking episode (T1..T4 in turn).
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    episode_s: f64,
    /// With --repeat-up: arguments for every `frsba up`, after `--` (e.g. `-- --duration-s 5`).
    #[arg(last = true, value_name = "UP_ARGS")]
    up_args: Vec<String>,
}

/// A run's progress on one terminal line (the caller checks it is a terminal).
fn tty_progress() -> frsba_pipeline::orchestrator::ProgressFn {
    frsba_pipeline::orchestrator::ProgressFn(Box::new(|what, done_s, total_s, elapsed_s| {
        eprint!(
            "\r{}   ",
            frsba_study::progress::line(what, done_s, total_s, elapsed_s)
        );
        if done_s >= total_s {
            eprintln!();
        }
    }))
}

/// Seeds done, on a terminal only: pipes and CI stay quiet.
struct TtyProgress {
    started: Instant,
    /// Simulated seconds per seed (Data 1, Data 2 with their precharges, 3 controllers × the
    /// trajectories; the relay, which ends when it has its result, is not counted).
    per_seed_s: f64,
}

impl Progress for TtyProgress {
    fn seed_done(&self, done: usize, total: usize) {
        let line = frsba_study::progress::line(
            &format!("study: seed {done}/{total}"),
            done as f64 * self.per_seed_s,
            total as f64 * self.per_seed_s,
            self.started.elapsed().as_secs_f64(),
        );
        eprint!("\r{line}   ");
        if done == total {
            eprintln!();
        }
    }
}

fn study(args: &StudyArgs) -> Result<()> {
    let configs = args.config.load()?;
    let seeds = args.seeds.unwrap_or(configs.study.comparison.seeds);
    let study_cfg = &configs.study;
    let tracking_s: f64 = study_cfg
        .comparison
        .trajectories
        .iter()
        .filter_map(|n| configs.trajectories.get(n))
        .map(frsba_signal::Trajectory::duration_s)
        .sum();
    let tty = TtyProgress {
        started: Instant::now(),
        per_seed_s: study_cfg.data1.duration_s
            + study_cfg.data2.duration_s
            + 2.0 * identification::PRECHARGE_S
            + 3.0 * tracking_s,
    };
    let quiet = frsba_study::study::Quiet;
    let progress: &dyn Progress = if std::io::stderr().is_terminal() {
        &tty
    } else {
        &quiet
    };
    let created = outputs::timestamp();
    if args.clock == Clock::Realtime && args.transport == Transport::InProcess {
        bail!("--clock realtime needs --transport ipc (in-process runs are lockstep)");
    }
    let result = match args.transport {
        Transport::InProcess => run_study(&configs, seeds, &created, progress)?,
        Transport::Ipc => {
            let spec = frsba_pipeline::runner::IpcRunnerSpec {
                bin_dir: local::own_bin_dir(),
                config_dir: args.config.dir(),
                plant: args.config.plant.clone(),
                sample_hz: configs.study.timing.sample_hz,
                realtime: args.clock == Clock::Realtime,
            };
            run_study_with(&configs, seeds, &created, progress, &|t| spec.start(t))?
        }
    };
    println!("{}", report::table_i(&result));
    println!("{}", report::table_iii(&result, &configs));
    println!("{}", report::table_iv(&result));
    print!("{}", report::claims_text(&result));
    println!(
        "study: {} seeds in {:.1} s wall",
        result.seeds.len(),
        result.wall_s
    );
    let json = StudyJson::new(&result)?;
    if let Some(dir) = &args.out {
        outputs::write_study(dir, &result, &json)?;
        println!("study: wrote {}", dir.display());
    }
    if let Some(path) = &args.json {
        write_json_file(path, &json)?;
    }
    Ok(())
}

fn write_json_file<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        report::create_dir(parent)?;
    }
    report::write_json(path, value)?;
    Ok(())
}

fn run(args: &RunArgs) -> Result<()> {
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
    let model = identification::controller_model(&model_file, &study.prior);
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

/// `process-compose.yaml` of the repository (or of the working directory).
fn default_compose_file() -> PathBuf {
    let here = PathBuf::from("process-compose.yaml");
    if here.is_file() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../process-compose.yaml")
}

fn up(args: &UpArgs) -> Result<ExitCode> {
    use frsba_launch::{StopSignal, Supervisor, Vars, install_signal_handlers};
    // Validate the configuration before any process starts: a bad file is named here.
    let configs = args.config.load()?;
    if configs.trajectories.get(&args.trajectory).is_none() {
        bail!(
            "--trajectory {}: no such trajectory (known: {})",
            args.trajectory,
            configs.trajectories.names().collect::<Vec<_>>().join(", ")
        );
    }
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d > 0.0 && d <= 86_400.0)
    {
        bail!("--duration-s {d}: must be a number of seconds in (0, 86400]");
    }
    let compose = args.compose.clone().unwrap_or_else(default_compose_file);
    let loaded = frsba_launch::load(&compose)?;
    for key in &loaded.ignored {
        eprintln!(
            "frsba up: note: {}:{}: `{}` is process-compose's, ignored by frsba up",
            compose.display(),
            key.line,
            key.field
        );
    }
    // Runs killed before they could clean up (SIGKILL) left their domains in /dev/shm.
    for (stale, files) in frsba_wire::domain::sweep_stale_domains() {
        eprintln!("frsba up: removed {files} files of stale domain {stale} (its owner is gone)");
    }
    // Dropped when `up` returns, after the supervisor has reaped every process of the domain.
    let owned_domain = local::OwnedDomain::new("up");
    let domain = owned_domain.name().to_string();
    let quote = |p: &Path| format!("'{}'", p.display().to_string().replace('\'', "'\\''"));
    let mut job = format!(
        "--controller {} --trajectory {}",
        ControllerKind::from(args.controller).name(),
        args.trajectory
    );
    if let Some(d) = args.duration_s {
        job.push_str(&format!(" --duration-s {d}"));
    }
    if let Some(s) = args.seed {
        job.push_str(&format!(" --seed {s}"));
    }
    let out = args.out.clone().unwrap_or_else(default_run_dir);
    frsba_config::private::create_dir_all(&out)
        .with_context(|| format!("--out {}", out.display()))?;
    let json_path = args.json.clone().unwrap_or_else(|| out.join("run.json"));
    // Progress lines only when someone watches: pipes and CI stay quiet.
    if std::io::stdout().is_terminal() {
        job.push_str(" --progress");
    }
    job.push_str(&format!(" --out {}", quote(&out)));
    job.push_str(&format!(" --json {}", quote(&json_path)));
    // Lockstep chains run fastest on one CPU; real time leaves placement to the scheduler.
    let mut service_args = match args.clock {
        Clock::Lockstep => {
            job.push_str(" --clock lockstep");
            format!("--cpu {}", local::lockstep_cpu())
        }
        Clock::Realtime => {
            job.push_str(" --clock realtime");
            String::new()
        }
    };
    let mut sink_args = String::new();
    if let Some(p) = &args.config.plant {
        service_args.push_str(&format!(" --plant {}", quote(p)));
        sink_args.push_str(&format!("--plant {}", quote(p)));
    }
    let service_args = service_args.trim().to_string();
    let mut vars = Vars::new();
    vars.insert(
        "FRSBA_BIN_DIR".into(),
        local::own_bin_dir().display().to_string(),
    );
    vars.insert(
        "FRSBA_CONFIG".into(),
        args.config.dir().display().to_string(),
    );
    vars.insert("FRSBA_DOMAIN".into(), domain.clone());
    vars.insert("FRSBA_SERVICE_ARGS".into(), service_args);
    vars.insert("FRSBA_JOB_ARGS".into(), job);
    vars.insert("FRSBA_OUT".into(), out.display().to_string());
    vars.insert("FRSBA_SINK_ARGS".into(), sink_args);
    let mut viewer_args = Vec::new();
    if args.spawn_viewer {
        viewer_args.push("--spawn".to_string());
    }
    if let Some(url) = &args.connect_viewer {
        viewer_args.push(format!("--connect {}", quote(Path::new(url))));
    }
    vars.insert("FRSBA_VIEWER_ARGS".into(), viewer_args.join(" "));
    let mut plan = loaded.plan(&vars)?;
    for spec in &args.fault {
        let (process, fault) = spec
            .split_once('=')
            .with_context(|| format!("--fault {spec}: expected PROCESS=FAULT"))?;
        let fault: frsba_pipeline::fault::Fault = fault.parse()?;
        plan.append_args(process, &["--fault".into(), fault.to_string()])
            .map_err(|e| anyhow::anyhow!("--fault {spec}: {e}"))?;
    }
    let stop = StopSignal::new();
    let _guard = install_signal_handlers(&stop).context("install signal handlers")?;
    let log_path = out.join("launcher.log");
    let log = frsba_config::private::create_file(&log_path)
        .with_context(|| format!("cannot create {}", log_path.display()))?;
    let mut supervisor = Supervisor::new(plan)
        .with_stop_signal(stop)
        .with_log_sink(Box::new(Tee(std::io::stdout(), log)));
    let cleanup_domain = domain.clone();
    supervisor.on_all_stopped(Box::new(move || {
        let removed = frsba_pipeline::local::remove_domain_leftovers(&cleanup_domain);
        if removed > 0 {
            eprintln!("frsba up: removed {removed} stale iceoryx2 files of {cleanup_domain}");
        }
    }));
    let report = supervisor.run()?;
    eprintln!("frsba up: {}", report.summary());
    let mut code = u8::try_from(report.exit_code()).unwrap_or(1);
    match report_recording(&out, &json_path) {
        Ok(()) => {}
        Err(e) => {
            eprintln!("frsba up: recording: {e:#}");
            code = code.max(1);
        }
    }
    eprintln!("frsba up: run directory {}", out.display());
    Ok(ExitCode::from(code))
}

/// `runs/<UTC timestamp>/`, e.g. runs/20261212-223005.
fn default_run_dir() -> PathBuf {
    let stamp: String = outputs::timestamp()
        .chars()
        .filter(|c| c.is_ascii_digit() || *c == 'T')
        .map(|c| if c == 'T' { '-' } else { c })
        .collect();
    PathBuf::from("runs").join(stamp)
}

/// Writes every line to both.
struct Tee<A: Write, B: Write>(A, B);

impl<A: Write, B: Write> Write for Tee<A, B> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write_all(buf)?;
        self.1.write_all(buf)?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()?;
        self.1.flush()
    }
}

/// What the run's recording segments hold: printed, and added to the run JSON as `recording`.
fn report_recording(out: &Path, json_path: &Path) -> Result<()> {
    let coverage = frsba_record::replay::coverage(out)?;
    if coverage.segments.is_empty() {
        bail!("no recording.mcap in {}", out.display());
    }
    for w in &coverage.warnings {
        eprintln!("frsba up: {w}");
    }
    for s in &coverage.segments {
        eprintln!(
            "frsba up: recording {}: {} messages{}{}",
            s.file,
            s.messages,
            s.lost
                .map(|l| format!(", {l} lost"))
                .unwrap_or_else(|| ", recorder did not finish it".into()),
            if s.truncated { " (truncated)" } else { "" }
        );
    }
    for g in &coverage.gaps {
        eprintln!(
            "frsba up: recording gap: episode {} samples {}..={} ({} samples) are in no segment",
            g.episode, g.from_seq, g.to_seq, g.samples
        );
    }
    if json_path.is_file() {
        add_to_json_file(json_path, "recording", serde_json::to_value(&coverage)?)?;
    }
    Ok(())
}

/// Add `key` to the JSON object in `path`, every other number kept bit for bit (serde_json's
/// `float_roundtrip`: its default parser reads some numbers one ulp off, and the run JSON's
/// indexes would then differ from `frsba report`'s).
fn add_to_json_file(path: &Path, key: &str, item: serde_json::Value) -> Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let Some(map) = value.as_object_mut() else {
        bail!("{}: not a JSON object", path.display());
    };
    map.insert(key.into(), item);
    write_json_file(path, &value)
}

fn identify(args: &IdentifyArgs) -> Result<()> {
    if frsba_record::reader::is_recording(&args.input) {
        return recordings::identify(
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
fn identified(
    configs: &ConfigSet,
    seed: u64,
) -> Result<(identification::Identification, tuning::RelayTuning)> {
    let plant = plant_with_seed(&configs.plant, seed);
    let bench = identification::valve_bench_of(configs)?;
    let id = identification::identify_plant(configs, &plant, &bench, &outputs::timestamp())?;
    let tuning = tuning::relay_tuning(configs, &plant)?;
    Ok((id, tuning))
}

/// Lockstep over IPC against its floor: wall time per control period over (wake-ups per
/// period × bare hop p50), both measured here, pinned to the same CPU.
fn lockstep_bench(args: &BenchArgs) -> Result<()> {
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
fn t3_pipeline<'a>(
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

fn realtime_bench(args: &BenchArgs) -> Result<()> {
    use frsba_pipeline::orchestrator::Latency;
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
fn realtime_run_with(
    args: &BenchArgs,
    configs: &ConfigSet,
    model: &frsba_control::ControllerModel,
    tuning: &tuning::RelayTuning,
    sinks: Option<&Path>,
) -> Result<(
    frsba_pipeline::orchestrator::RealtimeStats,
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
fn sinks_bench(args: &BenchArgs) -> Result<()> {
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
    let misses = |v: &[frsba_pipeline::orchestrator::RealtimeStats]| {
        v.iter().map(|s| s.deadline_misses).sum::<u64>()
    };
    let pct = |v: &[frsba_pipeline::orchestrator::RealtimeStats],
               f: fn(&frsba_pipeline::orchestrator::Latency) -> f64| {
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

fn ipc_hop(rounds: usize, cpu: Option<usize>, write: Option<&Path>) -> Result<()> {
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
fn hop_samples(rounds: usize, cpu: Option<usize>) -> Result<Vec<f64>> {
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
struct Pong(std::process::Child);

impl Pong {
    /// Run `cmd` (this executable, or taskset in front of it) as `ipc-pong` in `domain`.
    fn start(mut cmd: std::process::Command, domain: &str) -> Result<Self> {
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

fn bench(args: &BenchArgs) -> Result<()> {
    if let Some(runs) = args.repeat_up {
        return bench_repeat::run(args, runs);
    }
    if args.soak {
        return bench_soak::run(args);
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

fn ipc_pong(domain: &str) -> Result<()> {
    let bus = Bus::<ipc::Service>::for_service(domain, "bench-pong")?;
    frsba_pipeline::hop::pong(&bus)?;
    Ok(())
}

/// The identified parameters with their 99.7 % intervals, one per line.
fn print_parameters(json: &IdentifyJson) {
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

/// Library errors often repeat their source in their own message; each cause once.
fn error_text(e: &anyhow::Error) -> String {
    let mut message = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !message.contains(&text) {
            message.push_str(": ");
            message.push_str(&text);
        }
    }
    message
}

fn main() -> ExitCode {
    // Owner-only files and directories, whatever the caller's umask (docs/security.md).
    frsba_config::private::restrict_umask();
    let cli = Cli::parse();
    if let Command::Up(a) = &cli.command {
        return match up(a) {
            Ok(code) => code,
            Err(e) => {
                eprintln!("frsba: error: {}", error_text(&e));
                ExitCode::FAILURE
            }
        };
    }
    let result = match &cli.command {
        Command::Up(_) => unreachable!("handled above"),
        Command::Study(a) => study(a),
        Command::Run(a) => run(a),
        Command::Identify(a) => identify(a),
        Command::Report(a) => recordings::report(
            &a.input,
            a.json.as_deref(),
            a.out.as_deref(),
            a.config.as_deref(),
        ),
        Command::Export(a) => recordings::export(&a.input, &a.csv),
        Command::Bench(a) => bench(a),
        Command::IpcPong { domain } => ipc_pong(domain),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("frsba: error: {}", error_text(&e));
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adding_to_a_json_file_keeps_every_number_bit_for_bit() {
        // Numbers the default parser reads one ulp off (eM and C[u1] of a 120 s T3 run).
        let numbers = [1.6863605411956257_f64, 0.20133563390317638];
        let path = std::env::temp_dir().join(format!("frsba-json-{}.json", std::process::id()));
        write_json_file(&path, &serde_json::json!({ "indexes": numbers })).unwrap();
        add_to_json_file(&path, "recording", serde_json::json!({ "gaps": [] })).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let back: serde_json::Value = serde_json::from_str(&text).unwrap();
        for (i, n) in numbers.iter().enumerate() {
            let read = back["indexes"][i].as_f64().unwrap();
            assert_eq!(read.to_bits(), n.to_bits(), "{n} came back as {read}");
        }
        assert_eq!(back["recording"]["gaps"], serde_json::json!([]));
    }

    /// No Rerun connection unless asked; `--connect-viewer` alone goes to loopback.
    #[test]
    fn up_connects_to_a_viewer_only_when_asked_and_then_on_loopback() {
        let up = |args: &[&str]| match Cli::try_parse_from(["frsba", "up"].iter().chain(args))
            .unwrap()
            .command
        {
            Command::Up(a) => a,
            other => panic!("{other:?}"),
        };
        let plain = up(&[]);
        assert!(plain.connect_viewer.is_none() && !plain.spawn_viewer);
        let url = up(&["--connect-viewer"]).connect_viewer.unwrap();
        assert_eq!(url, "rerun+http://127.0.0.1:9876/proxy");
        let there = up(&["--connect-viewer", "rerun+http://10.0.0.5:9876/proxy"]);
        assert_eq!(
            there.connect_viewer.as_deref(),
            Some("rerun+http://10.0.0.5:9876/proxy")
        );
    }
}
