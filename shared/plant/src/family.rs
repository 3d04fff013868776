//! A family of actuators around one plant: the pure, seeded sampler behind `frsba sweep`.
//!
//! The study is tuned on one plant (`config/plant.toml`). To ask how far its claims carry to
//! other actuators, [`draw_plant`] draws a plant from a [`FamilyRange`]: every parameter of the
//! range uniformly and independently between its bounds, everything else (the stiffening's
//! θc, the hysteresis width, the creep time, the volume growth, the integrator, the noise seed)
//! as in the base plant. The default range is the one of `docs/sweep.md`:
//!
//! | parameter | range |
//! |---|---|
//! | a0, a1, b0 | 200–700 s⁻², 10–40 s⁻¹, 200–500 deg/(kPa·s²) |
//! | V0 | 40–100 mL |
//! | Cf·Av, each valve (independent draws) | 2.0–4.0 × 10⁻⁷ m² |
//! | t_open, t_close | 2–5 ms, 1–2.5 ms |
//! | supply | 150–300 kPa gauge |
//! | stiffening cs, hysteresis θh, viscoelastic β | 1–2×, 1–1.5×, 1–2× the base's |
//! | sensor noise (one factor for all three sensors) | 1–3× the base's |
//!
//! "Up to k× the default" is read as a factor between 1 and k: the base plant's effects are the
//! weakest of the family, so it asks how much stronger they can get before a claim breaks (the
//! issue's failing plants had stronger stiffening and slower valves, not weaker ones).
//!
//! Plant `index` of seed `seed` comes from its own ChaCha8 stream (`seed`, stream `index`), so
//! it is the same whatever the number of plants drawn: `--plants 10` is the first ten of
//! `--plants 50`.

use frsba_config::{Invalid, Validate};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{PlantConfig, PlantError};

/// Lower and upper bound of one uniform draw.
pub type Bounds = [f64; 2];

/// The range a family of plants is drawn from: absolute bounds for the linear and pneumatic
/// parameters, factors on the base plant for the nonlinear effects and the noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FamilyRange {
    /// Stiffness a0, s⁻².
    pub a0: Bounds,
    /// Damping a1, s⁻¹.
    pub a1: Bounds,
    /// Pressure gain b0, deg/(kPa·s²).
    pub b0: Bounds,
    /// Effective volume V0 at θ = 0, mL.
    pub volume_ml: Bounds,
    /// Effective orifice area Cf·Av of each valve (two independent draws), m².
    pub cf_av_m2: Bounds,
    /// Coil on → valve open, s.
    pub t_open_s: Bounds,
    /// Coil off → valve closed, s.
    pub t_close_s: Bounds,
    /// Supply set point, kPa gauge.
    pub supply_kpa: Bounds,
    /// Factor on the base's stiffening strength cs.
    pub stiffening_factor: Bounds,
    /// Factor on the base's hysteresis half-width θh.
    pub hysteresis_factor: Bounds,
    /// Factor on the base's viscoelastic branch stiffness β.
    pub viscoelastic_factor: Bounds,
    /// Factor on the base's noise of all three sensors (one draw).
    pub noise_factor: Bounds,
}

impl Default for FamilyRange {
    /// The range of `docs/sweep.md` (issue 10).
    fn default() -> Self {
        Self {
            a0: [200.0, 700.0],
            a1: [10.0, 40.0],
            b0: [200.0, 500.0],
            volume_ml: [40.0, 100.0],
            cf_av_m2: [2.0e-7, 4.0e-7],
            t_open_s: [0.002, 0.005],
            t_close_s: [0.001, 0.0025],
            supply_kpa: [150.0, 300.0],
            stiffening_factor: [1.0, 2.0],
            hysteresis_factor: [1.0, 1.5],
            viscoelastic_factor: [1.0, 2.0],
            noise_factor: [1.0, 3.0],
        }
    }
}

impl FamilyRange {
    fn all(&self) -> [(&'static str, Bounds); 12] {
        [
            ("a0", self.a0),
            ("a1", self.a1),
            ("b0", self.b0),
            ("volume_ml", self.volume_ml),
            ("cf_av_m2", self.cf_av_m2),
            ("t_open_s", self.t_open_s),
            ("t_close_s", self.t_close_s),
            ("supply_kpa", self.supply_kpa),
            ("stiffening_factor", self.stiffening_factor),
            ("hysteresis_factor", self.hysteresis_factor),
            ("viscoelastic_factor", self.viscoelastic_factor),
            ("noise_factor", self.noise_factor),
        ]
    }
}

impl Validate for FamilyRange {
    fn validate(&self) -> Result<(), Invalid> {
        for (field, [lo, hi]) in self.all() {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
                return Err(Invalid::new(
                    field,
                    format!("[{lo}, {hi}]"),
                    "must be finite with 0 <= low <= high",
                ));
            }
        }
        Ok(())
    }
}

/// Where a drawn plant sits in the range: each parameter's position, 0 at the low bound and 1
/// at the high one (for reports: which parameters of a bad plant are near an edge).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangePosition {
    pub a0: f64,
    pub a1: f64,
    pub b0: f64,
    pub volume_ml: f64,
    pub charge_cf_av_m2: f64,
    pub exhaust_cf_av_m2: f64,
    pub t_open_s: f64,
    pub t_close_s: f64,
    pub supply_kpa: f64,
    pub stiffening_factor: f64,
    pub hysteresis_factor: f64,
    pub viscoelastic_factor: f64,
    pub noise_factor: f64,
}

impl RangePosition {
    /// (name, position) of every parameter, in the struct's order.
    pub fn named(&self) -> [(&'static str, f64); 13] {
        [
            ("a0", self.a0),
            ("a1", self.a1),
            ("b0", self.b0),
            ("volume_ml", self.volume_ml),
            ("charge_cf_av_m2", self.charge_cf_av_m2),
            ("exhaust_cf_av_m2", self.exhaust_cf_av_m2),
            ("t_open_s", self.t_open_s),
            ("t_close_s", self.t_close_s),
            ("supply_kpa", self.supply_kpa),
            ("stiffening_factor", self.stiffening_factor),
            ("hysteresis_factor", self.hysteresis_factor),
            ("viscoelastic_factor", self.viscoelastic_factor),
            ("noise_factor", self.noise_factor),
        ]
    }
}

/// One plant of the family: the configuration and where it sits in the range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrawnPlant {
    /// Index in the family (0-based; the stream of the draw).
    pub index: u64,
    pub config: PlantConfig,
    pub position: RangePosition,
}

/// Draw plant `index` of the family of `seed` from `range` around `base` (module docs). Pure:
/// the same arguments give the same plant. The result is validated like a loaded plant file;
/// an error names the field (a range that breaks a rule of the base, e.g. a stiffening factor
/// that makes the spring soft at rest).
pub fn draw_plant(
    base: &PlantConfig,
    range: &FamilyRange,
    seed: u64,
    index: u64,
) -> Result<DrawnPlant, PlantError> {
    range.validate().map_err(|e| e.within("family"))?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    // One uniform number per parameter, always in this order: (value, position in [0, 1)).
    let mut draw = |[lo, hi]: Bounds| {
        let u: f64 = rng.random();
        (lo + (hi - lo) * u, u)
    };
    let mut c = base.clone();
    let (a0, p_a0) = draw(range.a0);
    let (a1, p_a1) = draw(range.a1);
    let (b0, p_b0) = draw(range.b0);
    let (volume_ml, p_v) = draw(range.volume_ml);
    let (charge, p_charge) = draw(range.cf_av_m2);
    let (exhaust, p_exhaust) = draw(range.cf_av_m2);
    let (t_open_s, p_open) = draw(range.t_open_s);
    let (t_close_s, p_close) = draw(range.t_close_s);
    let (supply_kpa, p_supply) = draw(range.supply_kpa);
    let (cs_factor, p_cs) = draw(range.stiffening_factor);
    let (h_factor, p_h) = draw(range.hysteresis_factor);
    let (beta_factor, p_beta) = draw(range.viscoelastic_factor);
    let (noise_factor, p_noise) = draw(range.noise_factor);
    c.actuator.a0 = a0;
    c.actuator.a1 = a1;
    c.actuator.b0 = b0;
    c.chamber.volume_ml = volume_ml;
    c.valves.charge_cf_av_m2 = charge;
    c.valves.exhaust_cf_av_m2 = exhaust;
    c.valves.t_open_s = t_open_s;
    c.valves.t_close_s = t_close_s;
    c.supply.pressure_kpa = supply_kpa;
    c.actuator.stiffening.cs *= cs_factor;
    c.actuator.hysteresis.theta_h_deg *= h_factor;
    c.actuator.viscoelastic.beta *= beta_factor;
    c.sensors.inclinometer.noise_deg *= noise_factor;
    c.sensors.chamber_pressure.noise_kpa *= noise_factor;
    c.sensors.supply_pressure.noise_kpa *= noise_factor;
    c.validate()?;
    Ok(DrawnPlant {
        index,
        config: c,
        position: RangePosition {
            a0: p_a0,
            a1: p_a1,
            b0: p_b0,
            volume_ml: p_v,
            charge_cf_av_m2: p_charge,
            exhaust_cf_av_m2: p_exhaust,
            t_open_s: p_open,
            t_close_s: p_close,
            supply_kpa: p_supply,
            stiffening_factor: p_cs,
            hysteresis_factor: p_h,
            viscoelastic_factor: p_beta,
            noise_factor: p_noise,
        },
    })
}

/// Plants 0..`count` of the family of `seed` ([`draw_plant`] each).
pub fn draw_family(
    base: &PlantConfig,
    range: &FamilyRange,
    seed: u64,
    count: u64,
) -> Result<Vec<DrawnPlant>, PlantError> {
    (0..count)
        .map(|i| draw_plant(base, range, seed, i))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inside(x: f64, [lo, hi]: Bounds) -> bool {
        lo <= x && x <= hi
    }

    #[test]
    fn every_draw_is_a_valid_plant_inside_the_range() {
        let base = PlantConfig::default();
        let range = FamilyRange::default();
        let family = draw_family(&base, &range, 7, 500).unwrap();
        for p in &family {
            let c = &p.config;
            assert!(c.validate().is_ok(), "plant {}", p.index);
            assert!(inside(c.actuator.a0, range.a0));
            assert!(inside(c.actuator.a1, range.a1));
            assert!(inside(c.actuator.b0, range.b0));
            assert!(inside(c.chamber.volume_ml, range.volume_ml));
            assert!(inside(c.valves.charge_cf_av_m2, range.cf_av_m2));
            assert!(inside(c.valves.exhaust_cf_av_m2, range.cf_av_m2));
            assert!(inside(c.valves.t_open_s, range.t_open_s));
            assert!(inside(c.valves.t_close_s, range.t_close_s));
            assert!(inside(c.supply.pressure_kpa, range.supply_kpa));
            let cs = c.actuator.stiffening.cs / base.actuator.stiffening.cs;
            assert!(inside(cs, range.stiffening_factor));
            let h = c.actuator.hysteresis.theta_h_deg / base.actuator.hysteresis.theta_h_deg;
            assert!(inside(h, range.hysteresis_factor));
            let beta = c.actuator.viscoelastic.beta / base.actuator.viscoelastic.beta;
            assert!(inside(beta, range.viscoelastic_factor));
            let n = c.sensors.inclinometer.noise_deg / base.sensors.inclinometer.noise_deg;
            assert!(inside(n, range.noise_factor));
            let np = c.sensors.chamber_pressure.noise_kpa / base.sensors.chamber_pressure.noise_kpa;
            assert!((n - np).abs() < 1e-12, "one noise factor for every sensor");
            for (name, pos) in p.position.named() {
                assert!((0.0..1.0).contains(&pos), "{name} = {pos}");
            }
            // What the family leaves as the base has it.
            assert_eq!(c.chamber.volume_growth, base.chamber.volume_growth);
            assert_eq!(c.integrator, base.integrator);
            assert_eq!(c.noise, base.noise);
        }
        // Uniform draws cover the range: the extremes of 500 draws lie near its ends.
        let a0: Vec<f64> = family.iter().map(|p| p.config.actuator.a0).collect();
        let lo = a0.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = a0.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!(lo < 210.0 && hi > 690.0, "a0 in [{lo}, {hi}]");
        let mean = a0.iter().sum::<f64>() / a0.len() as f64;
        assert!((mean - 450.0).abs() < 20.0, "mean a0 {mean}");
    }

    #[test]
    fn a_plant_depends_on_its_seed_and_index_only() {
        let base = PlantConfig::default();
        let range = FamilyRange::default();
        let ten = draw_family(&base, &range, 3, 10).unwrap();
        let fifty = draw_family(&base, &range, 3, 50).unwrap();
        assert_eq!(
            ten[..],
            fifty[..10],
            "--plants 10 is the first ten of --plants 50"
        );
        assert_eq!(draw_plant(&base, &range, 3, 7).unwrap(), fifty[7]);
        let other = draw_plant(&base, &range, 4, 7).unwrap();
        assert_ne!(other.config, fifty[7].config, "another seed, another plant");
        assert_ne!(fifty[6].config, fifty[7].config);
    }

    #[test]
    fn a_degenerate_range_gives_its_value_and_a_bad_one_is_named() {
        let base = PlantConfig::default();
        let mut range = FamilyRange {
            a0: [333.0, 333.0],
            ..FamilyRange::default()
        };
        assert_eq!(
            draw_plant(&base, &range, 1, 0).unwrap().config.actuator.a0,
            333.0
        );
        range.b0 = [500.0, 200.0];
        let err = draw_plant(&base, &range, 1, 0).unwrap_err().to_string();
        assert!(err.contains("family.b0"), "{err}");
        // A stiffening factor that makes the spring soft at rest breaks the base's own rule.
        let range = FamilyRange {
            stiffening_factor: [3.0, 3.0],
            ..FamilyRange::default()
        };
        let err = draw_plant(&base, &range, 1, 0).unwrap_err().to_string();
        assert!(err.contains("actuator.stiffening.cs"), "{err}");
    }
}
