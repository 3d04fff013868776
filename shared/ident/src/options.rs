//! Options of the identification algorithms, as the `[srivc]`, `[valve_fit]` and `[pneumatic]`
//! tables of `config/ident.toml`.
//!
//! Defaults are SPEC §5's values; where SPEC is silent the choice is explained on the field.

use frsba_config::{Invalid, Validate, in_range, non_negative, positive};
use serde::{Deserialize, Serialize};

/// How a sampled signal is taken to move between its samples when it drives a continuous-time
/// system: the state-variable filters of SVF and SRIVC (input and output), and the model's
/// simulation (the input).
///
/// Both the chamber pressure u = Pv and the angle θ are continuous signals that are only
/// sampled. Holding a sample until the next one (ZOH) delays the signal by Ts/2 on average:
/// - on the output θ (against a held input) it biases a1 by about a0·Ts/2 (≈ 1 s⁻¹, 3.5 % at
///   the default truth); see the test `foh_output_removes_half_sample_bias`;
/// - on the input u (against a continuous truth) it biases a0 and b0 by about +7 %; see the
///   test `continuous_input_needs_foh`.
///
/// Linear interpolation (first-order, "triangle" hold) removes both; it is non-causal by one
/// sample inside an interval (the ramp to u_{k+1} starts at t_k), which is fine offline and, in
/// the step simulator, means θ_k is returned once u_k is known (see [`crate::TfSimulator`]).
/// ZOH stays right for signals that really are piecewise constant (a DAC output, a held
/// valve command), and for the crate's exact-recovery tests on ZOH-generated data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SignalHold {
    /// Zero-order hold: the sample is held until the next one.
    Zoh,
    /// First-order hold: linear interpolation between consecutive samples (the default).
    #[default]
    Foh,
}

/// Options of [`crate::identify`] (the `[srivc]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SrivcOptions {
    /// λ of the start filter 1/(s + λ)², rad/s (SPEC §5: ≈ 30).
    pub svf_lambda_rad_s: f64,
    /// Filtered data discarded at the start of the record (filter warm-up and the model's
    /// equilibrium initial condition), s (SPEC §5: 1–2 s).
    pub discard_s: f64,
    /// Maximum number of SRIVC iterations; 0 keeps the state-variable-filter start.
    pub max_iterations: usize,
    /// SRIVC stops when ‖Δθ‖/‖θ‖ < this, θ = [a1, a0, b0, a0·d] (SPEC §5: 1e-7).
    pub tolerance: f64,
    /// Refine by minimizing the simulated output error (what MATLAB tfest does after its IV
    /// start). Recovers noise-free truth to machine precision and is the default.
    pub refine_output_error: bool,
    /// Maximum Levenberg–Marquardt iterations of the output-error refinement.
    pub refine_max_iterations: usize,
    /// The refinement stops when every parameter's relative step is below this.
    pub refine_tolerance: f64,
    /// Newey–West (Bartlett) lag window of the noise-robust covariance, s (SPEC §5: ~1 s).
    pub nw_lag_s: f64,
    /// Half-width of the reported intervals in standard deviations (3 → 99.7 %, the paper's).
    pub interval_sigmas: f64,
    /// Interpolation of the measured output θ (and of the simulated x̂ used as instrument)
    /// inside the filters.
    pub output_hold: SignalHold,
    /// Interpolation of the input u = Pv wherever it drives a continuous-time system: the SVF
    /// and SRIVC filters, the simulation x̂ for the instruments, the output-error simulation and
    /// its Jacobian, the covariance, and the reported fit ([`crate::Identified::input_hold`]
    /// records it; simulate validation data with [`crate::Identified::simulate`] or
    /// [`crate::TfModel::simulate_with`]). FOH (default) for a continuous chamber pressure.
    pub input_hold: SignalHold,
}

impl Default for SrivcOptions {
    fn default() -> Self {
        Self {
            svf_lambda_rad_s: 30.0,
            discard_s: 2.0,
            max_iterations: 30,
            tolerance: 1e-7,
            refine_output_error: true,
            refine_max_iterations: 50,
            refine_tolerance: 1e-10,
            nw_lag_s: 1.0,
            interval_sigmas: 3.0,
            output_hold: SignalHold::Foh,
            input_hold: SignalHold::Foh,
        }
    }
}

impl Validate for SrivcOptions {
    fn validate(&self) -> Result<(), Invalid> {
        positive("svf_lambda_rad_s", self.svf_lambda_rad_s)?;
        non_negative("discard_s", self.discard_s)?;
        in_range("tolerance", self.tolerance, f64::MIN_POSITIVE, 0.1)?;
        in_range(
            "refine_tolerance",
            self.refine_tolerance,
            f64::MIN_POSITIVE,
            0.1,
        )?;
        non_negative("nw_lag_s", self.nw_lag_s)?;
        positive("interval_sigmas", self.interval_sigmas)?;
        Ok(())
    }
}

/// Options of [`crate::fit_valve_curve_with`] (the `[valve_fit]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValveFitOptions {
    /// v has left 0 once it exceeds this (virtual duty, 0..1). Must exceed the noise of v.
    pub zero_threshold: f64,
    /// v has reached 1 once it is at least 1 − this.
    pub full_threshold: f64,
    /// Grid points dropped from each end of the active range before the fit, to keep a
    /// partial-stroke ("ballistic") zone next to u_min or u_sat out of kv and udz.
    pub edge_points: usize,
    /// Fewest points the least-squares fit accepts.
    pub min_fit_points: usize,
}

impl Default for ValveFitOptions {
    fn default() -> Self {
        Self {
            zero_threshold: 0.02,
            full_threshold: 0.02,
            edge_points: 0,
            min_fit_points: 3,
        }
    }
}

/// Options of the pneumatic estimates from the valve bench (the `[pneumatic]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PneumaticOptions {
    /// Half-width, in standard errors, by which each condition's κ widens κ's interval
    /// ([`crate::combine_kappa`]; 3, as the transfer function's intervals).
    pub interval_sigmas: f64,
}

impl Default for PneumaticOptions {
    fn default() -> Self {
        Self {
            interval_sigmas: 3.0,
        }
    }
}

impl Validate for PneumaticOptions {
    fn validate(&self) -> Result<(), Invalid> {
        in_range("interval_sigmas", self.interval_sigmas, 0.0, 10.0)
    }
}

impl Validate for ValveFitOptions {
    fn validate(&self) -> Result<(), Invalid> {
        in_range("zero_threshold", self.zero_threshold, 0.0, 0.5)?;
        in_range("full_threshold", self.full_threshold, 0.0, 0.5)?;
        if self.min_fit_points < 2 {
            return Err(Invalid::new(
                "min_fit_points",
                self.min_fit_points,
                "must be >= 2 (a line has two parameters)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        assert!(SrivcOptions::default().validate().is_ok());
        assert!(ValveFitOptions::default().validate().is_ok());
        assert!(PneumaticOptions::default().validate().is_ok());
    }

    #[test]
    fn bad_values_name_their_field() {
        let opts = SrivcOptions {
            svf_lambda_rad_s: -1.0,
            ..SrivcOptions::default()
        };
        assert_eq!(opts.validate().unwrap_err().field, "svf_lambda_rad_s");
        let opts = SrivcOptions {
            tolerance: 0.0,
            ..SrivcOptions::default()
        };
        assert_eq!(opts.validate().unwrap_err().field, "tolerance");
        let opts = ValveFitOptions {
            min_fit_points: 1,
            ..ValveFitOptions::default()
        };
        assert_eq!(opts.validate().unwrap_err().field, "min_fit_points");
    }

    /// `config/ident.toml` holds both tables, they parse, validate and equal the defaults.
    #[test]
    fn config_file_tables_equal_defaults() {
        #[derive(Deserialize)]
        struct Tables {
            srivc: SrivcOptions,
            valve_fit: ValveFitOptions,
        }
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/ident.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let tables: Tables = toml::from_str(&text).unwrap();
        tables.srivc.validate().unwrap();
        tables.valve_fit.validate().unwrap();
        assert_eq!(tables.srivc, SrivcOptions::default());
        assert_eq!(tables.valve_fit, ValveFitOptions::default());
    }
}
