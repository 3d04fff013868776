//! The ident service: the job `frsba up` runs on the pipeline — the identification protocol
//! through the running services, then one tracking run ([`job`]), on the orchestrator
//! (`frsba_orchestrator`).
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod job;
