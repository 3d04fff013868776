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
    /// A device of a hardware rig (a serial port, the bridge board, a WT931) failed; the
    /// message names the device and the port.
    #[error("{what}")]
    Device {
        what: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The bare-hop benchmark's partner did not answer.
    #[error("no pong for ping {seq} within 5 s")]
    NoPong { seq: u64 },
}

impl PipelineError {
    /// A device error: `what` names the device and its port.
    pub fn device(
        what: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Self::Device {
            what: what.into(),
            source: Box::new(source),
        }
    }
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

pub use frsba_service::{
    PlacementError, Role, SINK_NICE, ServiceArgs, pin_to_cpu, yield_to_the_chain,
};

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

/// What a process has once it started: its bus, configuration, fault injector, arguments.
#[derive(Debug)]
pub struct Started<'a, A> {
    pub bus: &'a frsba_wire::Bus<iceoryx2::service::ipc::Service>,
    pub configs: &'a frsba_stages::ConfigSet,
    pub faults: fault::Injector,
    pub service: &'a ServiceArgs,
    pub own: &'a A,
}

/// [`frsba_service::start`] for a process that runs from the configuration set: it is loaded
/// (a bad file fails here, by name) before the process joins the domain.
pub fn start<A: clap::Args>(
    name: &'static str,
    role: Role,
    run: impl FnOnce(Started<'_, A>) -> anyhow::Result<()>,
) -> std::process::ExitCode {
    frsba_service::start_with(
        name,
        role,
        |args, _| {
            let configs = frsba_stages::ConfigSet::load(&args.config, args.plant.as_deref())?;
            Ok(match &args.rig {
                Some(rig) => configs.with_rig(rig)?,
                None => configs,
            })
        },
        |joined, configs| {
            run(Started {
                bus: joined.bus,
                configs: &configs,
                faults: joined.faults,
                service: joined.service,
                own: joined.own,
            })
        },
    )
}

/// The source text of this file, for the generator of the Python mirrors
/// (`tools/wire-mirrors`): the process names of [`names`].
#[doc(hidden)]
pub mod source_text {
    pub const LIB: &str = include_str!("lib.rs");
}
