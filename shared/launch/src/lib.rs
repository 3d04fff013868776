//! The launcher core behind `frsba up`: read the pipeline's `process-compose.yaml` and
//! supervise its processes where process-compose itself is not installed.
//!
//! Why our own supervisor: the services must start in dependency order, wait for each other's
//! `ready` lines, restart per policy and leave no process (and so no iceoryx2 shared memory)
//! behind — on developer machines and in CI, where process-compose may be missing. The file
//! stays process-compose's own format (checked against its schema), so either tool runs it.
//!
//! Pieces, from pure to effectful:
//! - [`compose`]: the serde model of the subset we act on, and [`load`] (YAML with line numbers,
//!   keys checked against process-compose's schema, validation naming file, line and field);
//! - [`subst`]: `${VAR}` / `${VAR:-default}` from a map the caller passes;
//! - [`order`]: topological start order, ties by name, cycles named;
//! - [`policy`]: `availability` as [`RestartPolicy::decide`];
//! - [`plan`]: the enabled processes, substituted, in start order, with the caller's typed
//!   environment ([`Plan::set_env`], [`Plan::unset_env`]): how `frsba up` hands its values to
//!   the programs, without shell words;
//! - [`supervisor`]: spawning, readiness, log forwarding, restarts, reverse-order shutdown,
//!   reaping, hooks.
//!
//! ```no_run
//! use frsba_launch::{Supervisor, Vars, install_signal_handlers, load, StopSignal};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let loaded = load(std::path::Path::new("process-compose.yaml"))?;
//! let vars = Vars::from([("FRSBA_BIN_DIR".to_string(), "target/release".to_string())]);
//! let mut plan = loaded.plan(&vars)?;
//! // Values, not words: every process reads FRSBA_DOMAIN itself; one gets a fault.
//! plan.set_env(None, "FRSBA_DOMAIN", "frsba_1")?;
//! plan.set_env(Some("sensor"), "FRSBA_FAULT", "kill@100")?;
//! let stop = StopSignal::new();
//! let _guard = install_signal_handlers(&stop)?;
//! let mut supervisor = Supervisor::new(plan).with_stop_signal(stop);
//! supervisor.on_all_stopped(Box::new(|| { /* remove shared memory */ }));
//! let report = supervisor.run()?;
//! eprintln!("{}", report.summary());
//! std::process::exit(report.exit_code());
//! # }
//! ```
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod compose;
mod group;
pub mod order;
pub mod plan;
pub mod policy;
mod schema;
pub mod subst;
pub mod supervisor;
mod yaml;

pub use compose::{
    Availability, ComposeError, ComposeFile, Condition, Dependency, ExecProbe, Loaded, Probe,
    ProcessConfig, Shutdown, SourceMap, from_str, load,
};
pub use order::{Cycle, start_order};
pub use plan::{EnvError, Plan, ProbeSpec, ProcessSpec, Program, ShutdownSpec};
pub use policy::{Action, Exit, Restart, RestartPolicy};
pub use schema::{IgnoredKey, UnknownKey};
pub use subst::{SubstError, Vars, substitute};
pub use supervisor::{
    LaunchError, LogSink, ProcessReport, RunEnd, RunReport, SignalGuard, StopSignal, Supervisor,
    SupervisorOptions, install_signal_handlers,
};
