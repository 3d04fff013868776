//! Signals: multi-sine design with crest-factor minimization, the reference trajectories T1–T4,
//! the performance indexes.
//!
//! Three independent parts, each a pure core with no I/O beyond loading its config:
//!
//! - [`multisine`] designs the excitation of SPEC §4 (Eqs. 1–3): a flat-spectrum sum of
//!   consecutive harmonics whose phases minimize the relative peak factor, scaled to span a
//!   chosen range. The identification experiment uses it for the desired pressure; T4 reuses it
//!   for the desired angle.
//! - [`trajectory`] turns `config/trajectories.toml` into reference signals that are smooth to
//!   the third derivative (the ARC law needs θd, θ̇d, θ̈d and θd⁽³⁾), SPEC §6.
//! - [`metrics`] accumulates the paper's six performance indexes in O(1) per sample, SPEC §8.
//!
//! `Trajectory::sample` and `IndexAccumulator::push` sit on the 200 Hz closed-loop path: they
//! neither allocate nor do I/O, and cost tens of nanoseconds (see `examples/signal_report.rs`).

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod metrics;
pub mod multisine;
pub mod trajectory;

pub use metrics::{DEFAULT_SKIP_S, IndexAccumulator, IndexSample, Indexes};
pub use multisine::{Multisine, MultisineSpec};
pub use trajectory::{
    MultisineTrajectoryConfig, SineConfig, SineShape, StepConfig, StepsConfig, Trajectory,
    TrajectoryConfig, TrajectoryFile, TrajectorySample, TrajectorySet,
};

use frsba_config::{ConfigError, Invalid};

/// Why a signal could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SignalError {
    /// A specification or trajectory config failed validation; the field is named.
    #[error(transparent)]
    Invalid(#[from] Invalid),
    /// A trajectory file could not be read, parsed or validated.
    #[error(transparent)]
    Config(#[from] ConfigError),
}
