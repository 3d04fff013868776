//! The command line: every command and its typed arguments.

use anyhow::Result;
use clap::{Args, Parser, Subcommand, ValueEnum};
use frsba_study::ConfigSet;
use std::path::{Path, PathBuf};

#[derive(Debug, Parser)]
#[command(
    name = "frsba",
    version,
    about = "Fiber-reinforced soft bending actuator control with on/off valves (Chen et al., RA-L 2020)"
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// The paper's whole study on the simulated plant: valve compensation, Data 1/Data 2
    /// identification, relay tuning, C1/C2/C3 × T1–T4 over noise seeds; Tables I, III, IV and
    /// the claims.
    Study(StudyArgs),
    /// The whole study on N actuators drawn at random around the plant (docs/sweep.md): the
    /// share of plants on which each claim holds, per-plant fits, the worst plants, the plants
    /// that cannot reach the trajectories or failed identification.
    Sweep(SweepArgs),
    /// One closed-loop run of one controller on one trajectory.
    Run(RunArgs),
    /// Identify θ = b0/(s² + a1 s + a0)·Pv + d from a bench log (CSV with the columns
    /// time_s,pressure_kpa,angle_deg, uniformly sampled), or repeat the pipeline's whole
    /// identification on a recording's valve bench runs, Data 1 and Data 2 (REC.mcap or a run
    /// directory).
    Identify(IdentifyArgs),
    /// The six indexes and the figures of every tracking episode of a recording (REC.mcap or a
    /// run directory), computed as the live run computed them.
    Report(ReportArgs),
    /// One CSV per topic of a recording.
    Export(ExportArgs),
    /// The WT931 inclinometer on its serial port: set it up (content, rate, baud, checked by
    /// measuring its stream), or decode a captured stream or the port into a CSV with the
    /// parser's counters.
    Wt931(crate::wt931::Wt931Args),
    /// Emergency stop of a running rig: the valve driver closes both valves and keeps them
    /// closed until it restarts (on a bridge rig the board latches a STOP too).
    Stop(crate::stop::StopArgs),
    /// The sampled reference of one trajectory (k, t, θd, θ̇d, θ̈d, θd⁽³⁾ at the study's sample
    /// rate) from the Rust core, as CSV or JSON: what a controller in another language tracks.
    Trajectory(crate::trajectory::TrajectoryArgs),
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
pub(crate) struct ConfigArgs {
    /// Directory holding plant.toml, control.toml, ident.toml, trajectories.toml, study.toml.
    #[arg(long, value_name = "DIR")]
    pub(crate) config: Option<PathBuf>,
    /// Plant file replacing <config>/plant.toml.
    #[arg(long, value_name = "FILE")]
    pub(crate) plant: Option<PathBuf>,
}

impl ConfigArgs {
    pub(crate) fn dir(&self) -> PathBuf {
        self.config.clone().unwrap_or_else(default_config_dir)
    }

    pub(crate) fn load(&self) -> Result<ConfigSet> {
        Ok(ConfigSet::load(&self.dir(), self.plant.as_deref())?)
    }
}

pub(crate) use frsba_pipeline::args::Clock;

/// Where the samples of a run travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Transport {
    /// One process: the pure cores called in order (`SimulatedRig`).
    InProcess,
    /// Separate processes (plant-sim, sensor, controller, valve-driver) over iceoryx2, in
    /// lockstep: the plant simulator is the time master and every period completes the chain.
    Ipc,
}

/// `./config` when it exists, else the repository's `config/` (so the binary works from any
/// directory of a checkout).
pub(crate) fn default_config_dir() -> PathBuf {
    let here = PathBuf::from("config");
    if here.join("study.toml").is_file() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

#[derive(Debug, Args)]
pub(crate) struct StudyArgs {
    #[command(flatten)]
    pub(crate) config: ConfigArgs,
    /// Directory for the CSVs, figures and the model file.
    #[arg(long, value_name = "DIR")]
    pub(crate) out: Option<PathBuf>,
    /// Write the study JSON here.
    #[arg(long, value_name = "FILE")]
    pub(crate) json: Option<PathBuf>,
    /// Number of sensor-noise seeds (default: study.toml's comparison.seeds).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub(crate) seeds: Option<u32>,
    /// in-process, or ipc: every experiment through the services over iceoryx2 (one pipeline
    /// per worker thread; in lockstep each on its own CPU).
    #[arg(long, value_enum, default_value = "in-process")]
    pub(crate) transport: Transport,
    /// lockstep, or realtime: the tracking runs paced at 200 Hz (ipc only; identification and
    /// relay tuning stay in lockstep; 20 seeds take ≈ 35 min).
    #[arg(long, value_enum, default_value = "lockstep")]
    pub(crate) clock: Clock,
}

#[derive(Debug, Args)]
pub(crate) struct SweepArgs {
    /// Configuration directory and the base plant (--plant) the family is drawn around.
    #[command(flatten)]
    pub(crate) config: ConfigArgs,
    /// Number of plants drawn.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub(crate) plants: u64,
    /// Seed of the family: plant i is the same for every N.
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub(crate) seed: u64,
    /// Noise seeds of each plant's study.
    #[arg(long, value_name = "K", default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub(crate) seeds: u32,
    /// Write the sweep JSON here.
    #[arg(long, value_name = "FILE")]
    pub(crate) json: Option<PathBuf>,
    /// Write every drawn plant's TOML here (plant-07.toml: rerun with frsba study --plant).
    #[arg(long, value_name = "DIR")]
    pub(crate) out: Option<PathBuf>,
}

pub(crate) use frsba_pipeline::args::Controller as ControllerArg;

#[derive(Debug, Args)]
pub(crate) struct RunArgs {
    #[command(flatten)]
    pub(crate) config: ConfigArgs,
    /// Controller: arc (C3), smc (C2) or pid (C1, relay-tuned first).
    #[arg(long, value_enum, default_value = "arc")]
    pub(crate) controller: ControllerArg,
    /// Trajectory name from trajectories.toml (T1, T2, T3, T4).
    #[arg(long, default_value = "T3")]
    pub(crate) trajectory: String,
    /// Simulated duration, s (default: the trajectory's own).
    #[arg(long, value_name = "S")]
    pub(crate) duration_s: Option<f64>,
    /// Model file to control with; without it the plant is identified first.
    #[arg(long, value_name = "FILE")]
    pub(crate) model: Option<PathBuf>,
    /// Sensor-noise seed (default: study.toml's comparison.first_seed).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// in-process, or ipc: the services as separate processes over iceoryx2.
    #[arg(long, value_enum, default_value = "in-process")]
    pub(crate) transport: Transport,
    /// lockstep (simulated time) or realtime (200 Hz paced; ipc only).
    #[arg(long, value_enum, default_value = "lockstep")]
    pub(crate) clock: Clock,
    /// Directory for run.csv, run.json and the model file used.
    #[arg(long, value_name = "DIR")]
    pub(crate) out: Option<PathBuf>,
    /// Write the run JSON here.
    #[arg(long, value_name = "FILE")]
    pub(crate) json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub(crate) struct UpArgs {
    #[command(flatten)]
    pub(crate) config: ConfigArgs,
    /// The process-compose file to supervise.
    #[arg(long, value_name = "FILE")]
    pub(crate) compose: Option<PathBuf>,
    /// Rig file (config/rigs/*.toml): the devices behind the angle, the valves and the
    /// pressures (default: the simulated rig). A rig of hardware runs without plant-sim, but
    /// for the emulated one (hil.toml), whose devices plant-sim presents on pseudo-terminals.
    #[arg(long, value_name = "FILE")]
    pub(crate) rig: Option<PathBuf>,
    /// Control with this model file instead of identifying the plant first (needed on a
    /// hardware rig: its valve bench and staircase do not run over the pipeline yet).
    #[arg(long, value_name = "FILE")]
    pub(crate) model: Option<PathBuf>,
    /// Controller of the tracking run: arc (C3), smc (C2), pid (C1, relay-tuned first), or
    /// python:MODULE — `python -m MODULE` (e.g. python:frsba.examples.pid) tracks in the
    /// controller's slot while a Rust controller answers the identification; its episodes name
    /// PID, with the relay-tuned gains (docs/python.md). The interpreter is FRSBA_PYTHON, else
    /// target/pyenv/bin/python (tools/setup makes it).
    #[arg(long, default_value = "arc", value_parser = crate::up::parse_up_controller)]
    pub(crate) controller: crate::up::UpController,
    /// Trajectory of the tracking run.
    #[arg(long, default_value = "T3")]
    pub(crate) trajectory: String,
    /// Tracking duration, s (default: the trajectory's own).
    #[arg(long, value_name = "S")]
    pub(crate) duration_s: Option<f64>,
    /// Sensor-noise seed of the simulated plant.
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Run directory: recording.mcap, viewer.rrd, run.json, run.csv, run.png, model.toml and
    /// launcher.log (default: runs/<UTC timestamp>/).
    #[arg(long, value_name = "DIR")]
    pub(crate) out: Option<PathBuf>,
    /// Write the run JSON here (default: <out>/run.json).
    #[arg(long, value_name = "FILE")]
    pub(crate) json: Option<PathBuf>,
    /// Clock of the tracking run (the identification runs in lockstep on the simulated rig, in
    /// real time on a hardware rig).
    #[arg(long, value_enum, default_value = "lockstep")]
    pub(crate) clock: Clock,
    /// Also show the run in a Rerun viewer the viewer service spawns (viewer.rrd is written
    /// either way).
    #[arg(long)]
    pub(crate) spawn_viewer: bool,
    /// Also stream the run to a running Rerun viewer (default URL: Rerun's local proxy).
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = "rerun+http://127.0.0.1:9876/proxy")]
    pub(crate) connect_viewer: Option<String>,
    /// Break one process on purpose (the fault tests, docs/faults.md): PROCESS=FAULT with FAULT
    /// exit-at-start, or exit@K, kill@K, stop@K at sample K of the tracking run. Only that
    /// process's first start gets it in effect: a restart joins the run after sample K.
    #[arg(long, value_name = "PROCESS=FAULT")]
    pub(crate) fault: Vec<String>,
}

#[derive(Debug, Args)]
pub(crate) struct IdentifyArgs {
    /// Bench log (CSV with a header row and the columns time_s,pressure_kpa,angle_deg), or a
    /// recording (an MCAP file or a run directory) of an excitation run.
    #[arg(long, value_name = "FILE")]
    pub(crate) input: PathBuf,
    /// Configuration directory (default for a CSV: config/; for a recording: the files it
    /// holds).
    #[arg(long, value_name = "DIR")]
    pub(crate) config: Option<PathBuf>,
    /// Write the identification JSON here.
    #[arg(long, value_name = "FILE")]
    pub(crate) json: Option<PathBuf>,
    /// Recording only: write the model file (as `frsba up` writes model.toml) here.
    #[arg(long, value_name = "FILE")]
    pub(crate) model: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub(crate) struct ReportArgs {
    /// The recording: an MCAP file, or a run directory (all its segments).
    pub(crate) input: PathBuf,
    /// Write the indexes as JSON here.
    #[arg(long, value_name = "FILE")]
    pub(crate) json: Option<PathBuf>,
    /// Directory for the figures and CSVs (default: report/ beside the recording).
    #[arg(long, value_name = "DIR")]
    pub(crate) out: Option<PathBuf>,
    /// Use this configuration instead of the one the recording holds.
    #[arg(long, value_name = "DIR")]
    pub(crate) config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub(crate) struct ExportArgs {
    /// The recording: an MCAP file, or a run directory (all its segments).
    pub(crate) input: PathBuf,
    /// Directory for the CSVs (one per topic, named after it).
    #[arg(long, value_name = "DIR")]
    pub(crate) csv: PathBuf,
}

#[derive(Debug, Args)]
pub(crate) struct BenchArgs {
    #[command(flatten)]
    pub(crate) config: ConfigArgs,
    /// Simulated seconds per controller.
    #[arg(long, value_name = "S", default_value_t = 300.0)]
    pub(crate) duration_s: f64,
    /// Write the results (JSON) here, e.g. benchmarks/closed-loop.json.
    #[arg(long, value_name = "FILE")]
    pub(crate) write: Option<PathBuf>,
    /// Measure the bare two-process publish + doorbell hop instead (this many round trips).
    #[arg(long, value_name = "ROUNDS")]
    pub(crate) ipc_hop: Option<usize>,
    /// With --ipc-hop: pin both processes to this CPU.
    #[arg(long, value_name = "CPU")]
    pub(crate) cpu: Option<usize>,
    /// ipc: the lockstep pipeline's speed (ARC on T3 over the four services) and, measured
    /// right after on the same CPU, the bare hop that bounds it.
    #[arg(long, value_enum, default_value = "in-process")]
    pub(crate) transport: Transport,
    /// With --transport ipc: realtime runs the pipeline for --duration-s at 200 Hz and, back to
    /// back, a bare 200 Hz timer loop driving the same number of event hops.
    #[arg(long, value_enum, default_value = "lockstep")]
    pub(crate) clock: Clock,
    /// With --transport ipc --clock realtime: instead of the bare-loop baseline, the same run
    /// without and with the recorder and the viewer running, back to back (twice each,
    /// alternating).
    #[arg(long)]
    pub(crate) sinks: bool,
    /// With --sinks: pairs of runs.
    #[arg(long, default_value_t = 4)]
    pub(crate) rounds: usize,
    /// `frsba up` this many times back to back (default 200), a share of the runs beside a busy
    /// core: failures and their messages, wall time per run, what each run left behind.
    #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = "200")]
    pub(crate) repeat_up: Option<usize>,
    /// With --repeat-up: share of the runs beside a core kept busy by a spinning thread.
    #[arg(long, value_name = "SHARE", default_value_t = 0.5)]
    pub(crate) busy_share: f64,
    /// With --repeat-up: pin the spinning thread to this CPU (default: unpinned).
    #[arg(long, value_name = "CPU")]
    pub(crate) busy_cpu: Option<usize>,
    /// With --repeat-up: a run still going after this long is stopped and counted as failed.
    #[arg(long, value_name = "S", default_value_t = 600.0)]
    pub(crate) run_timeout_s: f64,
    /// A real-time soak for --duration-s: one pipeline with the recorder and the viewer,
    /// tracking episodes back to back, its processes' RSS, descriptors, CPU and /dev/shm
    /// sampled, beside the bare 200 Hz hop loop.
    #[arg(long)]
    pub(crate) soak: bool,
    /// With --soak: seconds between two samples of the processes.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub(crate) sample_every_s: f64,
    /// With --soak: seconds per tracking episode (T1..T4 in turn).
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub(crate) episode_s: f64,
    /// Long runs in process: ARC and SMC tracking every trajectory (steps repeated, sine and
    /// multi-sine continued) for --minutes after identifying the plant, L2[e] and eM per
    /// --window-minutes (benchmarks/long-run.json).
    #[arg(long)]
    pub(crate) long_run: bool,
    /// With --long-run: simulated minutes per run.
    #[arg(long, value_name = "MIN", default_value_t = 30.0)]
    pub(crate) minutes: f64,
    /// With --long-run: minutes per window of the indexes.
    #[arg(long, value_name = "MIN", default_value_t = 5.0)]
    pub(crate) window_minutes: f64,
    /// With --repeat-up: arguments for every `frsba up`, after `--` (e.g. `-- --duration-s 5`).
    #[arg(last = true, value_name = "UP_ARGS")]
    pub(crate) up_args: Vec<String>,
}
