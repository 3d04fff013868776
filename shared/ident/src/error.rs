//! The one error type of the crate.
//!
//! Identification runs offline on recorded arrays, so every failure is reported to the caller
//! (who knows which recording it was) instead of being logged here.

use std::path::PathBuf;

/// Why an identification, a valve fit or a model file could not be produced.
#[derive(Debug, thiserror::Error)]
pub enum IdentError {
    /// Input and output records of different lengths.
    #[error("input has {input_len} samples but output has {output_len}")]
    LengthMismatch { input_len: usize, output_len: usize },
    /// Not enough samples left after the discarded warm-up.
    #[error("record too short: {samples} samples, at least {needed} needed")]
    TooShort { samples: usize, needed: usize },
    /// A NaN or infinite sample.
    #[error("{signal}[{index}] = {value} is not finite")]
    NonFinite {
        signal: &'static str,
        index: usize,
        value: f64,
    },
    /// The sample time must be finite and > 0.
    #[error("sample time {ts_s} s must be a finite number > 0")]
    InvalidSampleTime { ts_s: f64 },
    /// The options failed validation.
    #[error("invalid options")]
    Options(#[from] frsba_config::Invalid),
    /// A regression had no unique solution (input not exciting, constant output, ...).
    #[error("{stage}: regression is singular (the data do not excite all parameters)")]
    Singular { stage: &'static str },
    /// The start estimate is not a stable second-order system.
    #[error("{stage}: estimate a1 = {a1}, a0 = {a0} is not stable (both must be > 0)")]
    Unstable {
        stage: &'static str,
        a1: f64,
        a0: f64,
    },
    /// A fit-percentage reference signal has no variance.
    #[error("reference signal is constant: the fit percentage is undefined")]
    ConstantReference,
    /// A valve curve gave nothing to fit.
    #[error("valve curve: {reason}")]
    ValveCurve { reason: String },
    /// Nothing to combine.
    #[error("no valve curves to combine")]
    NoConditions,
    /// A fixed-duty run of the valve bench gave nothing to estimate from.
    #[error("valve bench run: {reason}")]
    FlowRun { reason: String },
    /// A model file that would not pass its own validation.
    #[error("model file: {0}")]
    ModelInvalid(frsba_config::Invalid),
    /// A model file from before the valve bench measured the valves' gains.
    #[error(
        "{}: no [pneumatic] section (each valve's lumped gain κ from the valve bench): the file \
         was written before the bench measured it; identify again (frsba identify --input REC \
         --model FILE, or frsba up) to write one",
        path.display()
    )]
    ModelFileWithoutPneumatic { path: PathBuf },
    /// A model file could not be loaded (names file, field and value).
    #[error(transparent)]
    Config(#[from] frsba_config::ConfigError),
    /// A model file could not be serialized.
    #[error("model file: cannot serialize")]
    Serialize(#[from] toml::ser::Error),
    /// A model file could not be written.
    #[error("{}: cannot write", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}
