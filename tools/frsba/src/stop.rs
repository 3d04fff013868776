//! `frsba stop`: the emergency stop of a running rig. It publishes a stop request on the run's
//! domain (`frsba/run/stop`); the valve driver closes both valves at once and keeps them
//! closed, whatever the controller sends, until it is restarted — on a bridge rig it also
//! sends the board a STOP, which the board latches until the next HELLO. The command repeats
//! the request for a moment (a publisher reaches a subscriber only once both are connected)
//! and says what it saw of the valves.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use frsba_wire::{Bus, CoilSample, StopSample, topic};
use iceoryx2::service::ipc;

/// The file in a run directory that names the run's iceoryx2 domain (`frsba up` writes it).
pub(crate) const DOMAIN_FILE: &str = "domain";

/// How long the request is repeated, and how long coil schedules are watched.
const REPEAT_FOR: Duration = Duration::from_millis(600);

#[derive(Debug, clap::Args)]
pub(crate) struct StopArgs {
    /// The running run's directory (`frsba up --out DIR`; it names the run's domain).
    #[arg(required_unless_present = "domain")]
    pub(crate) run_dir: Option<PathBuf>,
    /// The run's iceoryx2 domain instead of its directory (as `frsba up` prints it).
    #[arg(long, conflicts_with = "run_dir")]
    pub(crate) domain: Option<String>,
    /// Why, for the valve driver's log (and so the recording).
    #[arg(long, default_value = "frsba stop")]
    pub(crate) reason: String,
}

/// The domain a run directory names.
pub(crate) fn domain_of(run_dir: &Path) -> Result<String> {
    let path = run_dir.join(DOMAIN_FILE);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "{}: cannot read the run's domain (is it a run directory of `frsba up`?)",
            path.display()
        )
    })?;
    let domain = text.trim();
    if domain.is_empty()
        || !domain
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        bail!("{}: `{domain}` is not a domain name", path.display());
    }
    Ok(domain.to_string())
}

pub(crate) fn stop(args: &StopArgs) -> Result<()> {
    let domain = match (&args.domain, &args.run_dir) {
        (Some(d), _) => d.clone(),
        (None, Some(dir)) => domain_of(dir)?,
        (None, None) => bail!("frsba stop: give the run directory or --domain"),
    };
    // A helper node: it must not remove a dead sink's ports (Bus::leaving_dead_nodes).
    let bus = Bus::<ipc::Service>::leaving_dead_nodes(&domain, "stop")
        .with_context(|| format!("domain {domain}"))?;
    let out = bus.outbox::<StopSample>(topic::STOP, &[frsba_pipeline::names::VALVE_DRIVER])?;
    let coils = bus.inbox::<CoilSample>(topic::COILS)?;
    let started = Instant::now();
    let mut closed = None;
    let mut first_off = None;
    let mut streak = 0u32;
    let mut windows = 0u64;
    while started.elapsed() < REPEAT_FOR {
        out.update_connections()?;
        out.send(StopSample::new(&args.reason))?;
        std::thread::sleep(Duration::from_millis(20));
        while let Some(c) = coils.receive()? {
            windows += 1;
            // The driver's stopped windows: both coils off, safety state "fault" (3); the first
            // of ten in a row (the safety core closes single windows for other reasons).
            let off = c.initial_on == [0; 2] && c.n_edges == [0; 2] && c.safety_state == 3;
            streak = if off { streak + 1 } else { 0 };
            if off && streak == 1 {
                first_off = Some((c.header.episode, c.header.seq));
            }
            if streak >= 10 && closed.is_none() {
                closed = first_off;
            }
        }
    }
    match closed {
        Some((episode, k)) => println!(
            "frsba stop: domain {domain}: stop sent; the valve driver's windows are closed \
             (episode {episode}, window {k})"
        ),
        None if windows == 0 => println!(
            "frsba stop: domain {domain}: stop sent; no episode is running (the valve driver \
             keeps the stop until it restarts)"
        ),
        None => bail!(
            "frsba stop: domain {domain}: stop sent, but the valve driver's last {windows} \
             windows were not closed: is its valve driver running?"
        ),
    }
    Ok(())
}
