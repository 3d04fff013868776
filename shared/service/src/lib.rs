//! The start-up every frsba process shares, and nothing else: the common command line
//! ([`ServiceArgs`]), logging, placement on a CPU and under the chain ([`Role`]), the fault
//! injector, joining the run's iceoryx2 domain, one error message at the end ([`start`]). It
//! depends on the wire types only, so a process that needs no stage (the recorder) links no
//! core.
#![cfg_attr(test, allow(clippy::unwrap_used))]

use frsba_wire::fault;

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
#[derive(Debug, clap::Args)]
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
    /// Rig file (config/rigs/*.toml): the device behind the angle, the valves and the
    /// pressures; without it, the simulated rig.
    #[arg(long, env = "FRSBA_RIG", value_name = "FILE")]
    pub rig: Option<std::path::PathBuf>,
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

/// A process that has joined its domain: its bus, fault injector and arguments.
#[derive(Debug)]
pub struct Joined<'a, A> {
    pub bus: &'a frsba_wire::Bus<iceoryx2::service::ipc::Service>,
    pub faults: fault::Injector,
    pub service: &'a ServiceArgs,
    pub own: &'a A,
}

/// The command line of a process: the common [`ServiceArgs`] and its own `A`.
#[derive(Debug, clap::Parser)]
struct ServiceCli<A: clap::Args> {
    #[command(flatten)]
    service: ServiceArgs,
    #[command(flatten)]
    own: A,
}

/// Who a process is: its name (binary `frsba-<name>`), its [`Role`], and what its command line
/// and logging add to the common ones.
#[derive(Debug, Clone, Copy)]
pub struct Process {
    name: &'static str,
    role: Role,
    about: Option<&'static str>,
    after_help: Option<&'static str>,
    log_defaults: &'static str,
}

impl Process {
    pub const fn new(name: &'static str, role: Role) -> Self {
        Self {
            name,
            role,
            about: None,
            after_help: None,
            log_defaults: "",
        }
    }

    /// The one-line description of `--help` (default: "The <name> process of the frsba
    /// pipeline").
    pub const fn about(self, about: &'static str) -> Self {
        Self {
            about: Some(about),
            ..self
        }
    }

    /// Text after the options in `--help`.
    pub const fn after_help(self, text: &'static str) -> Self {
        Self {
            after_help: Some(text),
            ..self
        }
    }

    /// Filter directives the process starts from beside `info`, before `RUST_LOG`
    /// ([`frsba_wire::logging::init_with`]), e.g. to quiet a library's known message.
    pub const fn log_defaults(self, directives: &'static str) -> Self {
        Self {
            log_defaults: directives,
            ..self
        }
    }
}

/// The whole `main` of process `name` (binary `frsba-<name>`) without a preparation step: see
/// [`launch`].
pub fn start<A: clap::Args>(
    name: &'static str,
    role: Role,
    run: impl FnOnce(Joined<'_, A>) -> anyhow::Result<()>,
) -> std::process::ExitCode {
    launch(
        Process::new(name, role),
        |_, _| Ok(()),
        |joined, ()| run(joined),
    )
}

/// [`launch`] with the common command line and logging.
pub fn start_with<A: clap::Args, P>(
    name: &'static str,
    role: Role,
    prepare: impl FnOnce(&ServiceArgs, &A) -> anyhow::Result<P>,
    run: impl FnOnce(Joined<'_, A>, P) -> anyhow::Result<()>,
) -> std::process::ExitCode {
    launch(Process::new(name, role), prepare, run)
}

/// The start-up every frsba process shares: the umask, the command line (`frsba-<name>`: the
/// common [`ServiceArgs`] and its own `A`), logging, the fault injector, `prepare` (what must
/// fail before the process joins anything, e.g. loading the configuration or checking its own
/// arguments), the placement of its [`Role`], the domain; then `run`, and its error printed
/// once, with its causes.
pub fn launch<A: clap::Args, P>(
    process: Process,
    prepare: impl FnOnce(&ServiceArgs, &A) -> anyhow::Result<P>,
    run: impl FnOnce(Joined<'_, A>, P) -> anyhow::Result<()>,
) -> std::process::ExitCode {
    use anyhow::Context as _;
    use clap::{CommandFactory as _, FromArgMatches as _};
    let Process {
        name,
        role,
        about,
        after_help,
        log_defaults,
    } = process;
    // Owner-only files and directories, whatever the caller's umask (docs/security.md).
    frsba_config::private::restrict_umask();
    // Once per process: clap names a command by a 'static string.
    let binary: &'static str = Box::leak(format!("frsba-{name}").into_boxed_str());
    let mut command = ServiceCli::<A>::command()
        .name(binary)
        .bin_name(binary)
        .about(about.map_or_else(
            || format!("The {name} process of the frsba pipeline"),
            str::to_string,
        ));
    if let Some(text) = after_help {
        command = command.after_help(text);
    }
    let matches = command.get_matches();
    let cli = match ServiceCli::<A>::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    let args = &cli.service;
    let mut log = frsba_wire::logging::init_with(name, log_defaults);
    let result = (|| -> anyhow::Result<()> {
        let faults = args.injector(name);
        let prepared = prepare(args, &cli.own)?;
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
        let joined = Joined {
            bus: &bus,
            faults,
            service: args,
            own: &cli.own,
        };
        run(joined, prepared)
    })();
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
