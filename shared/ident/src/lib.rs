//! System identification for the FRSBA (SPEC §5): from recorded pressure and angle arrays to
//! the model file the controller loads.
//!
//! - [`identify`]: θ = b0/(s² + a1·s + a0)·Pv + d by state-variable-filter least squares,
//!   SRIVC and an output-error refinement, with noise-robust 99.7 % intervals;
//!   [`identify_windows`] and [`ParamBounds`] turn segment estimates into controller bounds.
//! - [`fit_valve_curve`] / [`combine_conditions`]: the valve compensation v = kv(u − udz) of
//!   Eq. 8, its dead zone u_min and saturation u_sat, over several pressure conditions.
//! - [`run_rate`] / [`condition_curve`] / [`combine_kappa`]: the valve bench's measured
//!   pressure records → the lumped pneumatic gain κ = R·T·Cf·Av/(Sp·V) of each valve with its
//!   interval, and the virtual duties v(u) the Eq. 8 fit takes.
//! - [`ModelFile`]: γ1..γ5 with bounds, fit figures and provenance, as TOML.
//!
//! Everything here is offline and pure (arrays in, results out); only [`ModelFile::save`] and
//! [`ModelFile::load`] touch the file system.
#![cfg_attr(test, allow(clippy::unwrap_used))]

mod error;
mod filter;
mod linalg;
mod model_file;
mod options;
mod pneumatic;
mod srivc;
mod tf;
mod valve;

pub use error::IdentError;
pub use model_file::{
    Bounded, DataRanges, Estimate, GammaBounds, ModelFile, ModelMeta, NamedFit, PneumaticEntry,
    TransferFunctionEntry, ValveEntry,
};
pub use options::{PneumaticOptions, SignalHold, SrivcOptions, ValveFitOptions};
pub use pneumatic::{
    ConditionCurve, FlowRun, KappaEstimate, RunRate, Valve, combine_kappa, condition_curve,
    min_run_samples, run_rate, unit_area_flow,
};
pub use srivc::{
    Identified, Interval, Method, ParamBounds, SrivcStop, WhiteNoiseIntervals, identify,
    identify_windows, min_record_samples,
};
pub use tf::{TfModel, TfSimulator, fit_pct};
pub use valve::{
    Spread, ValveCompensation, ValveCurve, combine_conditions, fit_valve_curve,
    fit_valve_curve_with, virtual_duty_points,
};

#[cfg(test)]
mod tests;
