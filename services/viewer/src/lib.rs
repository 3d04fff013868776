//! `frsba-viewer`, the Rerun sink of the pipeline: it subscribes to every topic, maps each
//! sample to rows of time series (one entity subtree per episode, timeline = sample time) and
//! streams them to an .rrd file, a spawned Rerun viewer or a running one, with a blueprint.
//!
//! Cut as everywhere in frsba: a pure core ([`entities`]: what is plotted, [`layout`]: how a
//! subtree's tab is laid out, [`mapping::Mapper`]: samples to columns, [`loss::LossCounter`]) that
//! unit tests drive without Rerun or iceoryx2; thin adapters around it ([`sink`] for Rerun,
//! [`service`] for the iceoryx2 poll loop); a thin `main`. The entity paths are listed in this
//! crate's README.md and in ARCHITECTURE.md ("Viewer (Rerun sink)").
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod cli;
pub mod entities;
pub mod layout;
/// The loss counter the recorder uses too (it lives beside `pub_seq`, in `frsba-wire`).
pub use frsba_wire::loss;
pub mod mapping;
pub mod service;
pub mod sink;
