//! Recordings of the frsba pipeline: the MCAP format of the topics, written and read back (the
//! recorder service's loop, which polls the topics into a [`writer::SegmentWriter`], lives with
//! that service, `services/recorder`).
//!
//! - [`schema`] and [`codec`]: every topic as an MCAP channel with a `ros2msg` schema and CDR
//!   messages, so standard tools (Foxglove, ROS 2 bag tools, Rerun, Python `mcap`) decode the
//!   fields.
//! - [`writer`]: one segment file, chunked, compressed, flushed every [`writer::FLUSH_EVERY`].
//! - [`reader`]: a recording back, also one cut short by a crash (every complete chunk).
//! - [`replay`]: the runs rebuilt from a recording — the same rows and indexes as the live
//!   run (`frsba report`), the excitation records (`frsba identify --input REC.mcap`), and what
//!   a run's segments cover (the gap a restarted recorder leaves).
#![cfg_attr(test, allow(clippy::unwrap_used))]

use std::path::PathBuf;

pub mod codec;
pub mod reader;
pub mod replay;
pub mod schema;
pub mod writer;

pub use reader::{End, Recording, Topics};

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{}: cannot write the recording", path.display())]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    #[error("{}: cannot encode a {topic} sample", path.display())]
    Encode {
        path: PathBuf,
        topic: String,
        #[source]
        source: cdr::Error,
    },
    /// A topic the writer has no schema or channel for (a wire topic added without its MCAP
    /// schema).
    #[error("{}: cannot write the recording: {message}", path.display())]
    Write { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Read { path: PathBuf, message: String },
    #[error(transparent)]
    Bus(#[from] frsba_wire::BusError),
}
