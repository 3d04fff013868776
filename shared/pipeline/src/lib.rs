//! What every service is built from: each service (`services/<name>`) is a loop that blocks on
//! its doorbell, drains its inboxes and runs the same stage core as the in-process rig
//! (`frsba_stages::rig::SimulatedRig`) in the same order, so a lockstep episode over IPC gives
//! exactly the in-process numbers. This crate holds the parts they share: the episode and
//! ordering rules of a loop ([`chain`]), the wire conversions ([`convert`]), the common start-up
//! ([`service_main`]), the shared command-line values ([`args`]), and the launcher of a local
//! pipeline ([`local`]).
//!
//! Lockstep chain of one control period k (the plant simulator is the time master):
//!
//! ```text
//! plant-sim ──Raw(k), Truth(k)──► sensor ──Measurement(k)──► controller ──Command(k)──►
//!     ▲                                                                   valve-driver
//!     └──────────────────────────────Coils(k)─────────────────────────────────┘
//! ```
//!
//! An episode (`frsba/run/episode`) resets every service; data samples carry their episode and
//! are dropped when they belong to another one. Services print `ready` once their ports exist
//! (process-compose's `ready_log_line`).
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod args;
pub mod chain;
pub mod convert;
pub mod hop;
pub mod local;
pub mod testing;

use frsba_wire::fault;

/// Process (and doorbell) names.
pub mod names {
    pub const PLANT_SIM: &str = "plant-sim";
    pub const SENSOR: &str = "sensor";
    pub const CONTROLLER: &str = "controller";
    pub const VALVE_DRIVER: &str = "valve-driver";
    pub const ORCHESTRATOR: &str = "orchestrator";
    pub const RECORDER: &str = "recorder";
    pub const VIEWER: &str = "viewer";
    /// Every process an episode must reach.
    pub const ALL_SERVICES: [&str; 4] = [PLANT_SIM, SENSOR, CONTROLLER, VALVE_DRIVER];
    /// Consumers outside the chain: they poll every topic and never ring or own a doorbell.
    pub const SINKS: [&str; 2] = [RECORDER, VIEWER];
}

/// Why a service or the orchestrator stopped.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Bus(#[from] frsba_wire::BusError),
    /// A service could not run the episode it was sent.
    #[error("episode {episode}")]
    Episode {
        episode: u64,
        #[source]
        source: EpisodeError,
    },
    /// The bare-hop benchmark's partner did not answer.
    #[error("no pong for ping {seq} within 5 s")]
    NoPong { seq: u64 },
}

/// Why a service cannot run an episode: its stage cannot be built from the episode's values,
/// or the episode names a code this build does not know.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    #[error(transparent)]
    Stage(#[from] frsba_stages::StageError),
    #[error(transparent)]
    Code(#[from] frsba_wire::UnknownCode),
}

/// Why this process could not be placed as asked (CPU, priority).
#[derive(Debug, thiserror::Error)]
pub enum PlacementError {
    #[error("cannot pin to cpu {cpu}")]
    Pin {
        cpu: usize,
        #[source]
        source: nix::errno::Errno,
    },
    #[error("cannot lower the priority to nice {nice}")]
    Nice {
        nice: i32,
        #[source]
        source: rustix::io::Errno,
    },
}

/// Command line shared by every service binary.
#[derive(Debug, clap::Parser)]
pub struct ServiceArgs {
    /// Directory holding plant.toml, control.toml, ident.toml, trajectories.toml, study.toml.
    #[arg(
        long,
        env = "FRSBA_CONFIG",
        value_name = "DIR",
        default_value = "config"
    )]
    pub config: std::path::PathBuf,
    /// Plant file replacing <config>/plant.toml.
    #[arg(long, env = "FRSBA_PLANT", value_name = "FILE")]
    pub plant: Option<std::path::PathBuf>,
    /// iceoryx2 domain (resource prefix): every process of one run uses the same one.
    #[arg(long, env = "FRSBA_DOMAIN", default_value = "frsba")]
    pub domain: String,
    /// Pin this process to one CPU. A lockstep chain is sequential: on one CPU each hop is a
    /// same-core wake-up (≈ 4 µs here) instead of an inter-processor one (≈ 30–40 µs).
    #[arg(long, env = "FRSBA_CPU", value_name = "CPU")]
    pub cpu: Option<usize>,
    /// Break this process on purpose, for the fault tests (docs/faults.md): exit-at-start, or
    /// exit@K, kill@K, stop@K at sample K of the tracking episode.
    #[arg(long, env = "FRSBA_FAULT", value_name = "FAULT")]
    pub fault: Option<fault::Fault>,
}

impl ServiceArgs {
    /// The fault injector of this process (inert without `--fault`); an `exit-at-start` fault
    /// ends the process here, before any port exists.
    pub fn injector(&self, service: &str) -> fault::Injector {
        let injector = fault::Injector::for_this_start(self.fault);
        injector.at_start(service);
        injector
    }
}

/// Pin the calling process (all its threads created afterwards) to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> Result<(), PlacementError> {
    let pin = |source| PlacementError::Pin { cpu, source };
    let mut set = nix::sched::CpuSet::new();
    set.set(cpu).map_err(pin)?;
    nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set).map_err(pin)
}

/// How much a sink (recorder, viewer) yields to the control chain: its nice value (0 normal,
/// 19 the lowest). On a shared CPU the chain's processes then always run first, so a sink's
/// bursts (a chunk compressed, a batch logged) cannot push a control period past its deadline;
/// a sink that falls behind loses nothing in lockstep (the publishers wait) and, in real time,
/// drops and counts.
pub const SINK_NICE: i32 = 19;

/// Lower the calling process (and every thread it starts afterwards) to [`SINK_NICE`].
pub fn yield_to_the_chain() -> Result<(), PlacementError> {
    rustix::process::setpriority_process(None, SINK_NICE).map_err(|source| PlacementError::Nice {
        nice: SINK_NICE,
        source,
    })
}

/// A service loop: joins the domain, loads the configuration, runs until SIGINT/SIGTERM.
pub type ServiceLoop = fn(
    &frsba_wire::Bus<iceoryx2::service::ipc::Service>,
    &frsba_stages::ConfigSet,
    &mut fault::Injector,
) -> Result<(), PipelineError>;

/// The whole `main` of a service binary: parse, load, join, run, map the error to an exit code.
pub fn service_main(name: &'static str, run: ServiceLoop) -> std::process::ExitCode {
    service_main_with(name, |bus, configs, faults, _: &NoArgs| {
        run(bus, configs, faults)
    })
}

/// A service without arguments of its own.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct NoArgs {}

/// The command line of a service: the common [`ServiceArgs`] and its own `A`.
#[derive(Debug, clap::Parser)]
struct ServiceCli<A: clap::Args> {
    #[command(flatten)]
    service: ServiceArgs,
    #[command(flatten)]
    own: A,
}

/// [`service_main`] of a chain service with arguments of its own (`A`, e.g. the controller's
/// `--kind`).
pub fn service_main_with<A: clap::Args>(
    name: &'static str,
    run: impl FnOnce(
        &frsba_wire::Bus<iceoryx2::service::ipc::Service>,
        &frsba_stages::ConfigSet,
        &mut fault::Injector,
        &A,
    ) -> Result<(), PipelineError>,
) -> std::process::ExitCode {
    start(name, Role::Chain, |mut s: Started<'_, A>| {
        let result = run(s.bus, s.configs, &mut s.faults, s.own);
        match result {
            // A stop request that came while a send waited at a full queue ends that wait
            // with an error (EINTR): the service was stopping anyway.
            Err(e) if s.bus.termination_requested() => {
                tracing::info!("stop request while sending ({:#})", anyhow::Error::from(e));
                Ok(())
            }
            other => {
                other?;
                tracing::info!("stopped");
                Ok(())
            }
        }
    })
}

/// How a process takes part in a run: its priority, and how it joins the domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A stage of the control chain: stops on SIGINT/SIGTERM ([`frsba_wire::Bus::for_service`]).
    Chain,
    /// A sink (recorder, viewer): yields the CPU to the chain ([`yield_to_the_chain`]) and joins
    /// after its dead predecessor's history ([`frsba_wire::Bus::for_sink`]).
    Sink,
    /// A job that ends by itself (ident): keeps the default signal actions (Ctrl-C ends it) and
    /// ends with its launcher.
    Job,
}

/// What a process has once it started: its bus, configuration, fault injector, arguments.
#[derive(Debug)]
pub struct Started<'a, A> {
    pub bus: &'a frsba_wire::Bus<iceoryx2::service::ipc::Service>,
    pub configs: &'a frsba_stages::ConfigSet,
    pub faults: fault::Injector,
    pub service: &'a ServiceArgs,
    pub own: &'a A,
}

/// The start-up every frsba process shares: the umask, the command line (`frsba-<name>`, the
/// common [`ServiceArgs`] and its own `A`), logging, the CPU, the configuration (a bad file
/// fails here, by name), the fault injector, the domain; then `run`, and its error printed
/// once.
pub fn start<A: clap::Args>(
    name: &'static str,
    role: Role,
    run: impl FnOnce(Started<'_, A>) -> anyhow::Result<()>,
) -> std::process::ExitCode {
    use anyhow::Context as _;
    use clap::{CommandFactory as _, FromArgMatches as _};
    // Owner-only files and directories, whatever the caller's umask (docs/security.md).
    frsba_config::private::restrict_umask();
    // Once per process: clap names a command by a 'static string.
    let binary: &'static str = Box::leak(format!("frsba-{name}").into_boxed_str());
    let matches = ServiceCli::<A>::command()
        .name(binary)
        .bin_name(binary)
        .about(format!("The {name} process of the frsba pipeline"))
        .get_matches();
    let cli = match ServiceCli::<A>::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    let args = &cli.service;
    let mut log = frsba_wire::logging::init(name);
    let result = (|| -> anyhow::Result<()> {
        let faults = args.injector(name);
        let configs = frsba_stages::ConfigSet::load(&args.config, args.plant.as_deref())?;
        if role == Role::Sink {
            // Before any thread starts (a sink's writer threads inherit it).
            yield_to_the_chain()?;
        }
        if let Some(cpu) = args.cpu {
            pin_to_cpu(cpu)?;
        }
        let bus = match role {
            Role::Chain => frsba_wire::Bus::for_service(&args.domain, name),
            Role::Sink => frsba_wire::Bus::for_sink(&args.domain, name),
            Role::Job => frsba_wire::Bus::new(&args.domain, name),
        }
        .with_context(|| format!("cannot join domain {}", args.domain))?;
        if role == Role::Job {
            // A killed launcher takes the job with it (SIGTERM, whose default action ends it).
            frsba_wire::bus::stop_with_parent()
                .context("cannot ask for SIGTERM when the parent dies")?;
        }
        log.publish_to::<iceoryx2::service::ipc::Service>(&args.domain);
        run(Started {
            bus: &bus,
            configs: &configs,
            faults,
            service: args,
            own: &cli.own,
        })
    })();
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
