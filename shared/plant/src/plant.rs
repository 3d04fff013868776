//! The plant: truth model + valve delays, advanced one control window at a time.
//!
//! Between switching instants (coil edges, valve open/close) the right-hand side is smooth,
//! so [`Plant::advance`] splits each window at every such instant (including transitions
//! still pending from earlier windows) and integrates each smooth segment with RK4 at the
//! largest step ≤ `integrator.max_step_s` that divides it evenly. Nothing allocates.

use frsba_config::Validate;
use frsba_valve::CoilSchedule;
use serde::{Deserialize, Serialize};

use crate::PlantError;
use crate::config::PlantConfig;
use crate::model::{
    ANGLE, HYSTERESIS, MASS_CHARGE, MASS_EXHAUST, MAXWELL, N_STATE, PRESSURE, RATE, StateVector,
    TruthModel,
};
use crate::valve::ValvePair;

/// The true state of the plant at an instant (what no sensor sees exactly).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TruthState {
    /// s.
    pub time_s: f64,
    /// Bending angle, deg.
    pub angle_deg: f64,
    /// Bending rate, deg/s.
    pub rate_dps: f64,
    /// Chamber pressure, kPa gauge.
    pub pressure_kpa: f64,
    /// Supply pressure (with ripple), kPa gauge.
    pub supply_kpa: f64,
    /// Valve positions [charging, exhaust] (a transition due exactly now is not yet applied).
    pub valve_open: [bool; 2],
    /// Dahl hysteresis state h, dimensionless (0 when hysteresis is off).
    pub hysteresis: f64,
    /// Maxwell branch state z, deg (0 when viscoelasticity is off).
    pub maxwell_z: f64,
    /// Instantaneous mass flows [into the chamber, out of it], kg/s.
    pub mass_flow_kg_s: [f64; 2],
    /// Air passed by each valve since the start, kg.
    pub mass_total_kg: [f64; 2],
}

/// The simulated actuator, chamber and valves.
#[derive(Debug, Clone)]
pub struct Plant {
    model: TruthModel,
    valves: ValvePair,
    time_s: f64,
    x: StateVector,
    max_step_s: f64,
    min_segment_s: f64,
    truth: TruthState,
}

impl Plant {
    /// A plant at rest at t = 0: θ = 0, θ̇ = 0, Pv = 0 (atmosphere), valves closed.
    pub fn new(config: &PlantConfig) -> Result<Self, PlantError> {
        config.validate()?;
        let model = TruthModel::new(config);
        let mut plant = Self {
            model,
            valves: ValvePair::new(config.valves.t_open_s, config.valves.t_close_s),
            time_s: 0.0,
            x: [0.0; N_STATE],
            max_step_s: config.integrator.max_step_s,
            min_segment_s: config.integrator.min_segment_s,
            truth: TruthState::default(),
        };
        plant.truth = plant.observe();
        Ok(plant)
    }

    /// The truth at the end of the last window (or at t = 0).
    pub fn state(&self) -> &TruthState {
        &self.truth
    }

    /// The truth model in use (e.g. for an independent reference solution).
    pub fn model(&self) -> &TruthModel {
        &self.model
    }

    /// Integrate over the window of `schedule` (from the plant's time, normally
    /// `schedule.t_start_s`, to `schedule.t_end_s`) and return the truth at its end.
    pub fn advance(&mut self, schedule: &CoilSchedule) -> TruthState {
        let model = &self.model;
        let x = &mut self.x;
        let (max_step_s, min_segment_s) = (self.max_step_s, self.min_segment_s);
        self.valves
            .walk(&mut self.time_s, schedule, |t_a, t_b, open| {
                integrate_segment(model, x, t_a, t_b, open, max_step_s, min_segment_s);
            });
        self.truth = self.observe();
        self.truth
    }

    fn observe(&self) -> TruthState {
        let x = &self.x;
        let open = self.valves.open();
        let supply_kpa = self.model.supply_kpa(self.time_s);
        TruthState {
            time_s: self.time_s,
            angle_deg: x[ANGLE],
            rate_dps: x[RATE],
            pressure_kpa: x[PRESSURE],
            supply_kpa,
            valve_open: open,
            hysteresis: x[HYSTERESIS],
            maxwell_z: x[MAXWELL],
            mass_flow_kg_s: self.model.mass_flows(x[PRESSURE], supply_kpa, open),
            mass_total_kg: [x[MASS_CHARGE], x[MASS_EXHAUST]],
        }
    }
}

/// RK4 over `[t_a, t_b]` in `ceil(len / max_step)` equal steps; shorter than `min_segment_s`:
/// state held.
#[inline]
fn integrate_segment(
    model: &TruthModel,
    x: &mut StateVector,
    t_a: f64,
    t_b: f64,
    open: [bool; 2],
    max_step_s: f64,
    min_segment_s: f64,
) {
    let len = t_b - t_a;
    if len.is_nan() || len <= min_segment_s {
        return;
    }
    let n = (len / max_step_s).ceil().max(1.0);
    let h = len / n;
    let steps = n as u64;
    for i in 0..steps {
        *x = model.rk4_step(t_a + i as f64 * h, x, h, open);
    }
}
