//! Valve test bench for the valve-compensation identification (SPEC §5, Eq. 8).
//!
//! The paper fits kv and udz from quasi-static experiments: chamber and supply pressure held,
//! duty stepped over a grid, mean flow divided by the fully open flow. [`ValveRig`] is that
//! bench on the simulator: the same valve delay model as the plant ([`crate::valve`]) with the
//! pressures held fixed (supply at its set point, no ripple), so the flow through an open
//! valve is constant and v = mass / full_open_mass is the fraction of time the valve was open.

use frsba_config::Validate;
use frsba_physics::{PA_PA, SP, qme};
use frsba_valve::CoilSchedule;

use crate::PlantError;
use crate::config::PlantConfig;
use crate::valve::ValvePair;

/// Air passed during one window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigFlow {
    /// Mass that actually passed, kg.
    pub mass_kg: f64,
    /// Mass a fully open valve would have passed in the same time, kg.
    pub full_open_mass_kg: f64,
}

impl RigFlow {
    /// The virtual duty v of this window (mass / full-open mass).
    pub fn virtual_duty(&self) -> f64 {
        self.mass_kg / self.full_open_mass_kg
    }
}

/// One valve under quasi-static pressure conditions.
#[derive(Debug, Clone)]
pub struct ValveRig {
    valve: usize,
    valves: ValvePair,
    time_s: f64,
    flow_kg_s: f64,
}

impl ValveRig {
    /// `valve` 0 = charging (supply → chamber held at `chamber_kpa`), 1 = exhaust (chamber at
    /// `chamber_kpa` → atmosphere). The condition must let air flow.
    pub fn new(config: &PlantConfig, valve: usize, chamber_kpa: f64) -> Result<Self, PlantError> {
        config.validate()?;
        if valve > 1 {
            return Err(PlantError::ValveIndex(valve));
        }
        let temperature_k = config.chamber.temperature_k;
        let chamber_pa = SP * chamber_kpa + PA_PA;
        let flow_kg_s = if !chamber_kpa.is_finite() {
            0.0
        } else if valve == 0 {
            let supply_pa = SP * config.supply.pressure_kpa + PA_PA;
            qme(
                supply_pa,
                chamber_pa,
                config.valves.charge_cf_av_m2,
                temperature_k,
            )
        } else {
            qme(
                chamber_pa,
                PA_PA,
                config.valves.exhaust_cf_av_m2,
                temperature_k,
            )
        };
        if flow_kg_s.is_nan() || flow_kg_s <= 0.0 {
            return Err(PlantError::NoFlow { valve, chamber_kpa });
        }
        Ok(Self {
            valve,
            valves: ValvePair::new(config.valves.t_open_s, config.valves.t_close_s),
            time_s: 0.0,
            flow_kg_s,
        })
    }

    /// Flow through the fully open valve at this condition, kg/s.
    pub fn full_open_flow_kg_s(&self) -> f64 {
        self.flow_kg_s
    }

    /// Is the valve under test open now?
    pub fn is_open(&self) -> bool {
        self.valves.open()[self.valve]
    }

    /// Run one window; only the coil of the valve under test matters.
    pub fn advance(&mut self, schedule: &CoilSchedule) -> RigFlow {
        let start = self.time_s;
        let valve = self.valve;
        let mut open_time_s = 0.0;
        self.valves
            .walk(&mut self.time_s, schedule, |t_a, t_b, open| {
                if open[valve] {
                    open_time_s += t_b - t_a;
                }
            });
        RigFlow {
            mass_kg: self.flow_kg_s * open_time_s,
            full_open_mass_kg: self.flow_kg_s * (self.time_s - start),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_valve::PwmGenerator;

    const CARRIER_HZ: f64 = 60.0;
    const SAMPLE_HZ: f64 = 200.0;

    /// Mean v over 3 s (180 carrier periods) after 1 s of warm-up at constant duty.
    fn measure(config: &PlantConfig, valve: usize, chamber_kpa: f64, u: f64) -> f64 {
        let mut rig = ValveRig::new(config, valve, chamber_kpa).unwrap();
        let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
        let mut duty = [0.0; 2];
        duty[valve] = u;
        let (mut mass, mut full) = (0.0, 0.0);
        for k in 0..800 {
            let flow = rig.advance(&pwm.window(k, duty));
            if k >= 200 {
                mass += flow.mass_kg;
                full += flow.full_open_mass_kg;
            }
        }
        mass / full
    }

    /// SPEC §2.4: v = 0 below u_min = t_open/T, u − (t_open − t_close)/T up to
    /// u_sat = 1 − t_close/T, then 1.
    fn characteristic(u: f64, t_open: f64, t_close: f64) -> f64 {
        let period = 1.0 / CARRIER_HZ;
        let (u_min, u_sat) = (t_open / period, 1.0 - t_close / period);
        if u < u_min {
            0.0
        } else if u < u_sat {
            u - (t_open - t_close) / period
        } else {
            1.0
        }
    }

    #[test]
    fn measured_valve_characteristic_is_the_delay_law() {
        let config = PlantConfig::default();
        // 3 ms / 1.5 ms at 60 Hz: u_min = 0.18, udz = 0.09, u_sat = 0.91.
        assert!((characteristic(0.5, 0.003, 0.0015) - 0.41).abs() < 1e-12);
        for (valve, chamber_kpa) in [(0, 20.0), (0, 100.0), (1, 30.0), (1, 120.0)] {
            for i in 0..=101 {
                // 0, 0.005, 0.015, …, 0.995, 1: never exactly on a threshold.
                let u = match i {
                    0 => 0.0,
                    101 => 1.0,
                    _ => 0.005 + 0.01 * f64::from(i - 1),
                };
                let v = measure(&config, valve, chamber_kpa, u);
                let expected = characteristic(u, 0.003, 0.0015);
                assert!(
                    (v - expected).abs() < 1e-9,
                    "valve {valve} P {chamber_kpa} u {u}: v {v} expected {expected}"
                );
            }
        }
    }

    #[test]
    fn characteristic_jumps_at_u_min_and_u_sat() {
        let config = PlantConfig::default();
        let v = |u| measure(&config, 0, 50.0, u);
        assert_eq!(v(0.18 - 1e-6), 0.0);
        assert!((v(0.18 + 1e-6) - (0.09 + 1e-6)).abs() < 1e-9);
        // Just below u_sat the valve still closes for t_open per period: v = 1 − t_open/T.
        assert!((v(0.91 - 1e-6) - (0.82 - 1e-6)).abs() < 1e-9);
        assert_eq!(v(0.91 + 1e-6), 1.0);
    }

    #[test]
    fn other_delays_move_the_thresholds() {
        let mut config = PlantConfig::default();
        config.valves.t_open_s = 0.005;
        config.valves.t_close_s = 0.004;
        for u in [0.2, 0.31, 0.5, 0.75, 0.77] {
            let v = measure(&config, 1, 80.0, u);
            assert!(
                (v - characteristic(u, 0.005, 0.004)).abs() < 1e-9,
                "u {u}: {v}"
            );
        }
    }

    #[test]
    fn full_open_flow_is_eq6_at_the_held_condition() {
        let config = PlantConfig::default();
        let rig = ValveRig::new(&config, 0, 0.0).unwrap();
        // Choked from 250 kPa gauge: 2.9028e-4 kg/s (as frsba-physics checks by hand).
        assert!((rig.full_open_flow_kg_s() - 2.902_8e-4).abs() < 1e-8);
        let rig = ValveRig::new(&config, 1, 50.0).unwrap();
        assert_eq!(
            rig.full_open_flow_kg_s(),
            qme(151_325.0, PA_PA, 3.5e-7, 293.15)
        );
    }

    #[test]
    fn rejects_bad_valve_and_no_flow_conditions() {
        let config = PlantConfig::default();
        assert_eq!(
            ValveRig::new(&config, 2, 50.0).unwrap_err(),
            PlantError::ValveIndex(2)
        );
        assert!(matches!(
            ValveRig::new(&config, 1, 0.0).unwrap_err(),
            PlantError::NoFlow { valve: 1, .. }
        ));
        assert!(matches!(
            ValveRig::new(&config, 0, 260.0).unwrap_err(),
            PlantError::NoFlow { valve: 0, .. }
        ));
        assert!(ValveRig::new(&config, 0, f64::NAN).is_err());
    }
}
