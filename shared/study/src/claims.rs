//! The paper's claims (SPEC §8), judged on the means over noise seeds, with the share of single
//! runs in which each holds. A claim that does not hold is reported as such — the comparison
//! controllers are never tuned worse to make one hold.

use frsba_signal::Indexes;
use serde::Serialize;

pub use frsba_stages::ControllerKind;

/// The indexes of the three controllers on one trajectory (one seed, or the means).
#[derive(Debug, Clone, Copy)]
pub struct Triple<'a> {
    pub pid: &'a Indexes,
    pub smc: &'a Indexes,
    pub arc: &'a Indexes,
}

/// A claim: its text, the trajectory it is about and its test.
#[derive(Debug, Clone, Copy)]
pub struct Claim {
    pub text: &'static str,
    /// Only for point-to-point trajectories (qess exists).
    pub steps_only: bool,
    /// Part of what the issue requires to hold, rather than reported only.
    pub required: bool,
    pub test: fn(&Triple) -> bool,
}

fn qess(i: &Indexes) -> (f64, f64) {
    (
        i.l2_qess_deg.unwrap_or(f64::NAN),
        i.qess_max_deg.unwrap_or(f64::NAN),
    )
}

/// "Similar" control effort: within this ratio of each other.
const SIMILAR_RATIO: f64 = 1.5;
/// ARC's chattering "like SMC's": within this ratio.
const LIKE_RATIO: f64 = 1.1;

pub const CLAIMS: [Claim; 9] = [
    Claim {
        text: "ARC < SMC < PID in L2[e]",
        steps_only: false,
        required: true,
        test: |t| t.arc.l2_e_deg < t.smc.l2_e_deg && t.smc.l2_e_deg < t.pid.l2_e_deg,
    },
    Claim {
        text: "ARC < SMC < PID in eM",
        steps_only: false,
        required: true,
        test: |t| t.arc.e_max_deg < t.smc.e_max_deg && t.smc.e_max_deg < t.pid.e_max_deg,
    },
    Claim {
        text: "ARC best in L2[qess]",
        steps_only: true,
        required: true,
        test: |t| qess(t.arc).0 < qess(t.smc).0 && qess(t.arc).0 < qess(t.pid).0,
    },
    Claim {
        text: "ARC best in qessM",
        steps_only: true,
        required: true,
        test: |t| qess(t.arc).1 < qess(t.smc).1 && qess(t.arc).1 < qess(t.pid).1,
    },
    Claim {
        text: "SMC beats PID in qessM",
        steps_only: true,
        required: false,
        test: |t| qess(t.smc).1 < qess(t.pid).1,
    },
    Claim {
        text: "PID beats SMC in L2[qess]",
        steps_only: true,
        required: false,
        test: |t| qess(t.pid).0 < qess(t.smc).0,
    },
    Claim {
        text: "similar L2[u] for all (within 1.5x, each valve)",
        steps_only: false,
        required: false,
        test: |t| {
            (0..2).all(|v| {
                let u = [t.pid.l2_u_pct[v], t.smc.l2_u_pct[v], t.arc.l2_u_pct[v]];
                let max = u.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let min = u.iter().copied().fold(f64::INFINITY, f64::min);
                max <= SIMILAR_RATIO * min
            })
        },
    },
    Claim {
        text: "C[u] largest for PID (each valve)",
        steps_only: false,
        required: false,
        test: |t| (0..2).all(|v| t.pid.c_u[v] > t.smc.c_u[v] && t.pid.c_u[v] > t.arc.c_u[v]),
    },
    Claim {
        text: "ARC's C[u] smallest or like SMC's (within 1.1x, each valve)",
        steps_only: false,
        required: false,
        test: |t| {
            (0..2)
                .all(|v| t.arc.c_u[v] <= LIKE_RATIO * t.smc.c_u[v] && t.arc.c_u[v] <= t.pid.c_u[v])
        },
    },
];

/// A claim judged on one trajectory.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClaimResult {
    pub claim: String,
    pub trajectory: String,
    pub required: bool,
    /// Judged on the means over the seeds.
    pub holds: bool,
    /// Share of single runs (seeds) in which it holds, 0..=1.
    pub share_of_runs: f64,
}

/// Judge every claim on one trajectory: `means` decides, `per_seed` gives the share.
pub fn judge(
    trajectory: &str,
    is_steps: bool,
    means: &Triple,
    per_seed: &[Triple],
) -> Vec<ClaimResult> {
    CLAIMS
        .iter()
        .filter(|c| is_steps || !c.steps_only)
        .map(|c| {
            let held = per_seed.iter().filter(|t| (c.test)(t)).count();
            ClaimResult {
                claim: format!("{} on {trajectory}", c.text),
                trajectory: trajectory.to_string(),
                required: c.required,
                holds: (c.test)(means),
                share_of_runs: if per_seed.is_empty() {
                    0.0
                } else {
                    held as f64 / per_seed.len() as f64
                },
            }
        })
        .collect()
}
