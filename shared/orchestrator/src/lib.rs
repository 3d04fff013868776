//! The orchestrator: the side of the bus that runs experiments on the pipeline — it announces
//! episodes, paces real time, joins what the chain publishes by sample number, and turns it into
//! the study's records (excitation logs, relay results, tracking runs with their indexes). The
//! `ident` service's job, `frsba run --transport ipc` and the cross-process tests drive the
//! pipeline through it ([`runner::IpcRunner`] is the study's `Runner` over iceoryx2).
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod orchestrator;
pub mod runner;

/// Why an experiment on the pipeline stopped.
#[derive(Debug, thiserror::Error)]
pub enum OrchestratorError {
    #[error(transparent)]
    Bus(#[from] frsba_wire::BusError),
    #[error(transparent)]
    Launch(#[from] frsba_pipeline::local::LaunchError),
    #[error(transparent)]
    Placement(#[from] frsba_pipeline::PlacementError),
    #[error(transparent)]
    Config(#[from] frsba_config::ConfigError),
    #[error("episode {episode}: {message}")]
    Episode { episode: u64, message: String },
    #[error("the IPC transport excites with study.toml's data1 or data2 only")]
    ExcitationNotInStudy,
    /// What the study's collectors found wrong with a record (a bench run that never reached
    /// its start pressure, a staircase level without a finite mean).
    #[error(transparent)]
    Study(#[from] Box<frsba_study::StudyError>),
}

/// The study's `Runner` over IPC fails with the orchestrator's error (a study's own error
/// found by its collectors as itself, so it reads as the in-process one does).
impl From<OrchestratorError> for frsba_study::StudyError {
    fn from(e: OrchestratorError) -> Self {
        match e {
            OrchestratorError::Study(e) => *e,
            e => Self::Pipeline(Box::new(e)),
        }
    }
}
